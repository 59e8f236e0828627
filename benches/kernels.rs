//! Criterion micro-benchmarks: each SIMD kernel against its scalar twin on the same
//! inputs, plus Morton encode + sort and the core's f32 FMA peak (the pair kernel's
//! share of it). Run: `cargo bench --bench kernels`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ejecta::order::radix_sort;
use ejecta::physics::materials::MaterialLibrary;
use ejecta_kernels::eos::Eos;
use ejecta_kernels::kernel::{grad_factor, grad_factor_simd};
use ejecta_kernels::morton::{MAX_COORD, keys_from_positions};
use ejecta_kernels::pair::{PairLanes, PairParticle, PairRates, PairSums, accumulate_pair, accumulate_pair_simd};
use ejecta_kernels::simd::{LANES, Vf, load, tail_mask};
use std::hint::black_box;

const N: usize = 4096;

fn inputs() -> (Vec<f32>, Vec<f32>) {
    let r: Vec<f32> = (0..N).map(|k| (k as f32 * 0.618).fract() * 2.2).collect();
    let h: Vec<f32> = (0..N).map(|k| 0.9 + (k as f32 * 0.414).fract() * 0.2).collect();
    (r, h)
}

fn kernel(c: &mut Criterion) {
    let (r, h) = inputs();
    let mut g = c.benchmark_group("grad_factor_4096");
    g.bench_function("scalar", |b| {
        b.iter(|| black_box(r.iter().zip(&h).map(|(&r, &h)| grad_factor(r, h)).sum::<f32>()))
    });
    g.bench_function("simd", |b| {
        b.iter(|| {
            let mut acc = Vf::ZERO;
            for s in (0..N).step_by(LANES) {
                acc += grad_factor_simd(load(&r, s, 0.0), load(&h, s, 1.0));
            }
            black_box(acc.to_array().iter().sum::<f32>())
        })
    });
    g.finish();
}

fn tillotson(c: &mut Criterion) {
    let Eos::Tillotson(t) = MaterialLibrary::builtin().get("polycarbonate").unwrap().eos else { unreachable!() };
    let rho: Vec<f32> = (0..N).map(|k| 600.0 + (k as f32 * 0.618).fract() * 1800.0).collect();
    let u: Vec<f32> = (0..N).map(|k| (k as f32 * 0.414).fract() * 3e6).collect();
    let mut g = c.benchmark_group("tillotson_p_c_4096");
    g.bench_function("scalar_f64", |b| {
        b.iter(|| black_box(rho.iter().zip(&u).map(|(&r, &e)| t.pressure_and_c2(r as f64, e as f64).1).sum::<f64>()))
    });
    g.bench_function("simd", |b| {
        b.iter(|| {
            let mut acc = Vf::ZERO;
            for s in (0..N).step_by(LANES) {
                acc += t.pressure_and_sound_speed_simd(load(&rho, s, 1194.0), load(&u, s, 0.0)).1;
            }
            black_box(acc.to_array().iter().sum::<f32>())
        })
    });
    g.finish();
}

/// One i-vector of LANES particles against 128 neighbours, all within reach.
fn pair(c: &mut Criterion) {
    let part = |k: usize| PairParticle {
        x: (k as f32 * 0.618).fract() * 1e-4,
        y: (k as f32 * 0.414).fract() * 1e-4,
        z: (k as f32 * 0.732).fract() * 1e-4,
        vx: (k as f32 * 0.3).sin() * 1e3,
        vy: (k as f32 * 0.7).cos() * 1e3,
        vz: -(k as f32 * 0.2).sin() * 1e3,
        h: 1e-4,
        m: 1e-9,
        rho: 1200.0 + k as f32,
        p_rho2: 1e9 / (1200.0f32 * 1200.0),
        c: 3000.0,
        u: 1e5,
        balsara: 1.0,
    };
    let is: Vec<PairParticle> = (0..LANES).map(part).collect();
    let js: Vec<PairParticle> = (100..228).map(part).collect();
    let visc = ejecta::solver::Params::from_config(&ejecta::config::SphSection::default(), 1.0).pair;
    // Both sides of each of the LANES x 128 pairs: the scalar reference evaluates every
    // pair twice (i from j, j from i), the symmetric SIMD kernel once, with the partner
    // sums of each j reduced once per j (as the pair loop does).
    let mut g = c.benchmark_group(format!("pair_{LANES}x128"));
    g.bench_function("scalar", |b| {
        b.iter(|| {
            let mut s = 0.0;
            for j in &js {
                let mut acc_j = PairRates::default();
                for i in &is {
                    let mut acc = PairRates::default();
                    accumulate_pair(i, j, visc, &mut acc);
                    accumulate_pair(j, i, visc, &mut acc_j);
                    s += acc.ax;
                }
                s += acc_j.ax;
            }
            black_box(s)
        })
    });
    // As the pair loop takes them: the partners in vectors with their factors, each
    // broadcast from its lane.
    let lanes_of = |ps: &[PairParticle]| {
        let mut v = PairLanes::default();
        let at = |f: fn(&PairParticle) -> f32| Vf::new(std::array::from_fn(|k| ps.get(k).map_or(1.0, f)));
        (v.x, v.y, v.z, v.vx, v.vy, v.vz) =
            (at(|p| p.x), at(|p| p.y), at(|p| p.z), at(|p| p.vx), at(|p| p.vy), at(|p| p.vz));
        (v.h, v.m, v.rho, v.p_rho2, v.c) = (at(|p| p.h), at(|p| p.m), at(|p| p.rho), at(|p| p.p_rho2), at(|p| p.c));
        v.with_factors(visc)
    };
    let iv = lanes_of(&is);
    let jvs: Vec<(usize, PairLanes)> = js.chunks(LANES).map(|c| (c.len(), lanes_of(c))).collect();
    g.bench_function("simd", |b| {
        b.iter(|| {
            let mut acc = PairSums::default();
            let mut s = 0.0;
            for (n, jv) in &jvs {
                for k in 0..*n {
                    let mut acc_j = PairSums::default();
                    accumulate_pair_simd::<true, false>(&iv, &jv.lane(k), tail_mask(LANES), visc, &mut acc, &mut acc_j);
                    s += acc_j.rates_of_one(jv.rho.as_array()[k], jv.p_rho2.as_array()[k], visc).ax;
                }
            }
            black_box(acc.ax.to_array().iter().sum::<f32>() + s)
        })
    });
    g.finish();
}

/// One core's f32 FMA peak: twelve independent chains of `LANES`-wide FMAs (enough to
/// cover the FMA latency on the machines measured), counted as two flops each; the
/// throughput line reads in GFLOP/s (`Gelem/s`). The symmetric pair kernel does 72
/// flops a pair on the default path (an FMA as two; its square root and three
/// divisions as one each; its compares, selects, maxima and the partner reductions
/// not at all), so its share of the peak is `72 LANES 128 / (time of pair_..x128/simd)`
/// over this.
fn fma_peak(c: &mut Criterion) {
    const CHAINS: usize = 12;
    const STEPS: usize = 10_000;
    let mut g = c.benchmark_group("fma_peak");
    g.throughput(Throughput::Elements((2 * LANES * CHAINS * STEPS) as u64));
    g.bench_function("f32_chains", |b| {
        let (m, a) = (Vf::splat(0.999_999), Vf::splat(1e-7));
        b.iter(|| {
            let mut x = [Vf::ONE; CHAINS];
            for _ in 0..STEPS {
                for v in &mut x {
                    *v = v.mul_add(m, a);
                }
            }
            black_box(x.iter().fold(Vf::ZERO, |s, &v| s + v).to_array()[0])
        })
    });
    g.finish();
}

fn morton(c: &mut Criterion) {
    let n = 1_000_000;
    let x: Vec<f32> = (0..n).map(|k| (k as f32 * 0.618).fract()).collect();
    let y: Vec<f32> = (0..n).map(|k| (k as f32 * 0.414).fract()).collect();
    let z: Vec<f32> = (0..n).map(|k| (k as f32 * 0.732).fract()).collect();
    let mut g = c.benchmark_group("morton_1e6");
    g.sample_size(10);
    g.bench_function("encode_and_radix_sort", |b| {
        let mut keys = vec![0u64; n];
        let (mut kt, mut vals, mut vt) = (Vec::new(), Vec::new(), Vec::new());
        b.iter(|| {
            keys_from_positions(&x, &y, &z, [0.0; 3], MAX_COORD as f32, &mut keys);
            vals.clear();
            vals.extend(0..n as u32);
            radix_sort(&mut keys, &mut vals, &mut kt, &mut vt, 63);
            black_box(vals[0])
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .without_plots()
        .measurement_time(std::time::Duration::from_secs(2))
        .warm_up_time(std::time::Duration::from_millis(500));
    targets = kernel, tillotson, pair, fma_peak, morton
}
criterion_main!(benches);
