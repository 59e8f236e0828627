//! Criterion benches of whole-case work on the n_imp = 1e4 oblique impact (635,031
//! particles): the block pair-list build and one full step. Run: `cargo bench --bench step`.
//! `ejecta bench` gives the same figures with the per-stage split and memory.

use criterion::{Criterion, criterion_group, criterion_main};
use ejecta::config::Config;
use ejecta::neighbours::Motion;
use ejecta::physics::materials::MaterialLibrary;
use ejecta::setup::Setup;
use ejecta::solver::Solver;
use std::path::Path;

fn n1e4(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/oblique45-v3.56-n1e4.toml");
    let (cfg, lib) = Config::load(&path, &MaterialLibrary::builtin()).expect("the shipped config parses");
    let mut s = Solver::new(&Setup::from_config(&cfg, &lib), &cfg.sph);
    let mut g = c.benchmark_group("n1e4");
    g.sample_size(10);
    g.bench_function("pair_list_build", |b| {
        let v = [&s.p.vx[..], &s.p.vy, &s.p.vz];
        b.iter(|| s.blocks.rebuild_list(&s.p.x, &s.p.y, &s.p.z, &s.p.h, Motion { v, horizon: 2e-8 }));
    });
    g.bench_function("step", |b| {
        b.iter(|| s.advance(f64::INFINITY).expect("the benchmark steps stay finite"));
    });
    g.finish();
}

criterion_group! {
    name = benches;
    // No plots: criterion's plotters backend needs system fonts this project does not install.
    config = Criterion::default().without_plots();
    targets = n1e4
}
criterion_main!(benches);
