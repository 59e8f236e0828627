//! `ejecta bench`: whole-step throughput and memory of a config, measured.
//!
//! Builds the case, takes `warmup` steps, then `steps` timed steps, and reports
//! particle-steps per second, the pair-loop cost per interacting pair, the pair-loop
//! lane efficiency (interacting pairs / lane slots visited), bytes per particle and the
//! peak resident set size.

use crate::config::Config;
use crate::materials::MaterialLibrary;
use crate::order::Orderer;
use crate::particles::Particles;
use crate::setup::Setup;
use crate::solver::{Solver, StepTimings};
use std::time::Instant;

/// The figures of one benchmark.
#[derive(Clone, Debug)]
pub struct BenchReport {
    /// Particles.
    pub particles: usize,
    /// Timed steps.
    pub steps: u64,
    /// Worker threads.
    pub threads: usize,
    /// Setup (build, sort, first rates), s.
    pub setup_s: f64,
    /// Wall time of the timed steps, s.
    pub wall_s: f64,
    /// Particle-steps per second.
    pub particle_steps_per_s: f64,
    /// Pair-loop wall time per interacting pair, ns.
    pub ns_per_pair: f64,
    /// Interacting neighbours per particle.
    pub pairs_per_particle: f64,
    /// Interacting pairs / lane slots of the pair loop.
    pub lane_efficiency: f64,
    /// Bytes per particle held by the store and the sort buffers.
    pub bytes_per_particle: f64,
    /// Peak resident set size, MiB (VmHWM).
    pub peak_rss_mib: f64,
    /// Time per part over the timed steps, s.
    pub timings: StepTimings,
    /// Writing one snapshot (to the system temp dir), s.
    pub snapshot_write_s: f64,
    /// Snapshot bytes per particle.
    pub snapshot_bytes_per_particle: f64,
}

/// Peak resident set size of this process in MiB, from /proc (0 if unavailable).
pub fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse::<f64>().ok()))
        })
        .map_or(0.0, |kib| kib / 1024.0)
}

fn minus(a: StepTimings, b: StepTimings) -> StepTimings {
    StepTimings {
        sort: a.sort - b.sort,
        neighbours: a.neighbours - b.neighbours,
        rates: a.rates - b.rates,
        eos: a.eos - b.eos,
        integrate: a.integrate - b.integrate,
    }
}

/// Runs the benchmark on the current rayon pool.
pub fn bench(cfg: &Config, lib: &MaterialLibrary, warmup: u64, steps: u64) -> BenchReport {
    let setup = Setup::from_config(cfg, lib);
    let clock = Instant::now();
    let mut s = Solver::new(&setup, &cfg.sph);
    let setup_s = clock.elapsed().as_secs_f64();
    for _ in 0..warmup {
        s.advance(f64::INFINITY).expect("benchmark steps stay finite");
    }
    let before = s.timings;
    let clock = Instant::now();
    for _ in 0..steps {
        s.advance(f64::INFINITY).expect("benchmark steps stay finite");
    }
    let wall_s = clock.elapsed().as_secs_f64();
    let timings = minus(s.timings, before);
    let (pairs, slots) = s.count_pairs();
    let n = s.p.len();
    let store = Particles::bytes_per_particle() + Orderer::bytes_per_particle();
    let snap = std::env::temp_dir().join(format!("ejecta-bench-{}.ejs", std::process::id()));
    let clock = Instant::now();
    crate::snapshot::write(&snap, &s.p, s.step, s.t).expect("temp dir is writable");
    let snapshot_write_s = clock.elapsed().as_secs_f64();
    let snapshot_bytes = std::fs::metadata(&snap).map_or(0, |m| m.len());
    let _ = std::fs::remove_file(&snap);
    let lists = (s.blocks.list.len() + s.blocks.offsets.len()) * 4;
    BenchReport {
        particles: n,
        steps,
        threads: rayon::current_num_threads(),
        setup_s,
        wall_s,
        particle_steps_per_s: (n as f64 * steps as f64) / wall_s,
        ns_per_pair: timings.rates / steps as f64 / pairs as f64 * 1e9,
        pairs_per_particle: pairs as f64 / n as f64,
        lane_efficiency: pairs as f64 / slots as f64,
        bytes_per_particle: store as f64 + lists as f64 / n as f64,
        peak_rss_mib: peak_rss_mib(),
        timings,
        snapshot_write_s,
        snapshot_bytes_per_particle: snapshot_bytes as f64 / n as f64,
    }
}

impl BenchReport {
    /// `name=value` lines.
    pub fn lines(&self) -> Vec<(String, String)> {
        let t = &self.timings;
        let per_step = |x: f64| format!("{:.6}", x / self.steps as f64);
        vec![
            ("particles".into(), self.particles.to_string()),
            ("steps".into(), self.steps.to_string()),
            ("threads".into(), self.threads.to_string()),
            ("setup_s".into(), format!("{:.3}", self.setup_s)),
            ("wall_s".into(), format!("{:.3}", self.wall_s)),
            ("particle_steps_per_s".into(), format!("{:.4e}", self.particle_steps_per_s)),
            ("ns_per_pair".into(), format!("{:.3}", self.ns_per_pair)),
            ("pairs_per_particle".into(), format!("{:.2}", self.pairs_per_particle)),
            ("lane_efficiency".into(), format!("{:.4}", self.lane_efficiency)),
            ("bytes_per_particle".into(), format!("{:.1}", self.bytes_per_particle)),
            ("peak_rss_mib".into(), format!("{:.1}", self.peak_rss_mib)),
            ("step_s".into(), per_step(self.wall_s)),
            ("rates_s_per_step".into(), per_step(t.rates)),
            ("neighbours_s_per_step".into(), per_step(t.neighbours)),
            ("eos_s_per_step".into(), per_step(t.eos)),
            ("sort_s_per_step".into(), per_step(t.sort)),
            ("integrate_s_per_step".into(), per_step(t.integrate)),
            ("snapshot_write_s".into(), format!("{:.3}", self.snapshot_write_s)),
            ("snapshot_bytes_per_particle".into(), format!("{:.1}", self.snapshot_bytes_per_particle)),
        ]
    }
}
