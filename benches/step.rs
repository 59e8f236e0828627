//! Criterion benches of whole-case work on the n_imp = 1e4 oblique impact (635,031
//! particles): the block pair-list build, one full step, and a snapshot's write, column
//! checksums and verification. Run: `cargo bench --bench step`.
//! `ejecta bench` gives the same figures with the per-stage split and memory.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ejecta::config::Config;
use ejecta::io::snapshot::{self, Snapshot};
use ejecta::neighbours::Motion;
use ejecta::physics::materials::MaterialLibrary;
use ejecta::setup::Setup;
use ejecta::solver::Solver;
use std::path::Path;

fn n1e4(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/full/oblique45-v3.56-n1e4.toml");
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
    snapshot_io(c, &s.p);
}

/// A snapshot of the store: written (to the disk, through the page cache and fsync), its
/// CRC-32s alone (the checksums' share of the write), and opened and verified from the
/// page cache (what `inspect --verify` and every full-column reader do).
fn snapshot_io(c: &mut Criterion, p: &ejecta::particles::Particles) {
    let dir = std::env::temp_dir().join(format!("ejecta-bench-snap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary directory");
    let path = dir.join("s.ejs");
    snapshot::write(&path, p, 0, 0.0).expect("the snapshot writes");
    let bytes = std::fs::read(&path).expect("the snapshot reads");
    let mut g = c.benchmark_group("snapshot_n1e4");
    g.sample_size(10);
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.bench_function("write", |b| b.iter(|| snapshot::write(&path, p, 0, 0.0).expect("the snapshot writes")));
    g.bench_function("crc32", |b| b.iter(|| snapshot::crc32(&bytes)));
    g.bench_function("open_and_verify", |b| {
        b.iter(|| Snapshot::open(&path).expect("the snapshot opens").verify().len())
    });
    g.finish();
    std::fs::remove_dir_all(&dir).expect("the temporary directory goes");
}

criterion_group! {
    name = benches;
    // No plots: criterion's plotters backend needs system fonts this project does not install.
    config = Criterion::default().without_plots();
    targets = n1e4
}
criterion_main!(benches);
