//! `ejecta bench`: whole-step throughput and memory of a config, measured.
//!
//! Builds the case, takes `warmup` steps, then `steps` timed steps, and reports
//! particle-steps per second, the pair-loop cost per interacting pair, the pair-loop
//! lane efficiency (interacting pairs / lane slots visited), bytes per particle and the
//! peak resident set size.

use crate::config::Config;
use crate::order::Orderer;
use crate::particles::Particles;
use crate::setup::Setup;
use crate::solver::{NonFinite, Solver, Start, StartError, StepTimings};
use std::path::PathBuf;
use std::time::Instant;

/// Why a benchmark did not finish.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The state to start from is not one of the config's.
    #[error(transparent)]
    Start(#[from] StartError),
    /// A step gave a non-finite value.
    #[error(transparent)]
    Step(#[from] NonFinite),
    /// The temporary directory cannot hold the snapshot whose write is measured.
    #[error(
        "the benchmark writes a snapshot of about {need} into {} ({free} free): point TMPDIR at a directory with room for it",
        dir.display()
    )]
    NoRoom {
        /// The directory.
        dir: PathBuf,
        /// The snapshot's size, formatted.
        need: String,
        /// The free space, formatted.
        free: String,
    },
    /// The snapshot's write failed.
    #[error("the benchmark's snapshot: {0}")]
    Snapshot(String),
}

/// The figures of one benchmark.
#[derive(Clone, Debug)]
pub struct BenchReport {
    /// Particles of the simulated domain.
    pub particles: usize,
    /// Mirror ghosts held beside them at the end (0 without mirror planes).
    pub ghosts: usize,
    /// Timed steps.
    pub steps: u64,
    /// Worker threads.
    pub threads: usize,
    /// Setup (build, sort, first rates), s.
    pub setup_s: f64,
    /// Wall time of the timed steps, s.
    pub wall_s: f64,
    /// Particle-steps per second: particles times fine steps over the wall time (in a
    /// two-level cycle a slow particle's step spans two or three fine steps).
    pub particle_steps_per_s: f64,
    /// Force evaluations (a particle's rates) per second.
    pub updates_per_s: f64,
    /// Simulated time of the timed steps, ns.
    pub simulated_ns: f64,
    /// Pair-loop wall time per interacting pair (each pair is evaluated once, for both
    /// particles) and full pass, ns; a cycle's partial passes count as the share of
    /// the particles they evaluate.
    pub ns_per_pair: f64,
    /// Interacting neighbours per particle (twice the pairs per particle).
    pub pairs_per_particle: f64,
    /// Interacting pairs / lane slots of the pair loop.
    pub lane_efficiency: f64,
    /// Share of the rate passes' kernel calls skipped because both blocks were still
    /// (at rest, zero pressure): early in an impact most of the work, which makes a
    /// state there cheap and its throughput no guide to a later one.
    pub still_call_share: f64,
    /// Pair lists built per step (a list is kept while its skins hold).
    pub list_builds_per_step: f64,
    /// Block pairs in the list at the end, per block.
    pub block_pairs_per_block: f64,
    /// Bytes per particle held by the store, the sort buffers, the pair list and vector
    /// boxes, the pair loop's buffers (rows of partner sums, the blocks' stillness) and,
    /// with mirror planes, the index of the ghosts.
    pub bytes_per_particle: f64,
    /// Peak resident set size, MiB (VmHWM).
    pub peak_rss_mib: f64,
    /// Time per part over the timed steps, s.
    pub timings: StepTimings,
    /// Writing one snapshot (to the system temp dir) up to the point where a run goes
    /// on with its steps (gathering, checksums, the writes into the page cache), s.
    pub snapshot_write_s: f64,
    /// The same snapshot's disk sync and rename, which a run leaves to another thread, s.
    pub snapshot_sync_s: f64,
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
        mirror: a.mirror - b.mirror,
    }
}

/// The temporary directory, where the benchmark writes the full-domain snapshot whose
/// write it times (5.1 GB at 1e6), or why it has no room for it.
pub fn snapshot_room(setup: &Setup) -> Result<PathBuf, BenchError> {
    let dir = std::env::temp_dir();
    let need = setup.volume_count() / setup.planes.share() * crate::footprint::SNAPSHOT_BYTES_PER_PARTICLE;
    room_for_snapshot(&dir, need, crate::footprint::available_disk(&dir))?;
    Ok(dir)
}

/// Whether `free` bytes in `dir` hold a snapshot of `need` bytes (`free` unknown: the
/// write itself will tell).
fn room_for_snapshot(dir: &std::path::Path, need: f64, free: Option<f64>) -> Result<(), BenchError> {
    match free {
        Some(free) if free < need => Err(BenchError::NoRoom {
            dir: dir.to_owned(),
            need: crate::footprint::gb(need),
            free: crate::footprint::gb(free),
        }),
        _ => Ok(()),
    }
}

/// Runs the benchmark on the current rayon pool, from the initial state of `setup` (of
/// `cfg`, possibly with mirror planes) or from `start` (particles, time in s and step of
/// a snapshot of a run of `cfg`); with `all_pairs`, the pairs of still blocks are
/// evaluated too ([`Solver::skip_still`]). The timed snapshot goes into `tmp`, the
/// directory [`snapshot_room`] gives.
pub fn bench(
    cfg: &Config,
    setup: &Setup,
    warmup: u64,
    steps: u64,
    start: Option<(Particles, f64, u64)>,
    all_pairs: bool,
    tmp: &std::path::Path,
) -> Result<BenchReport, BenchError> {
    let clock = Instant::now();
    let mut s = match start {
        None => Solver::new(setup, &cfg.sph),
        Some((p, t, step)) => Solver::from_setup(setup, &cfg.sph, Start::Resume { p, t, step })?,
    };
    let setup_s = clock.elapsed().as_secs_f64();
    s.skip_still = !all_pairs;
    // Steps are fine steps: a two-level cycle takes two or three.
    let run = |s: &mut Solver, n: u64| -> Result<(), NonFinite> {
        let end = s.step + n;
        while s.step < end {
            s.advance(f64::INFINITY)?;
        }
        Ok(())
    };
    run(&mut s, warmup)?;
    let (before, step0, t0, updates0, builds0) = (s.timings, s.step, s.t, s.particle_updates, s.blocks.builds);
    let (calls0, still0) = (s.kernel_calls, s.still_calls);
    let clock = Instant::now();
    run(&mut s, steps)?;
    let wall_s = clock.elapsed().as_secs_f64();
    let steps = s.step - step0;
    let timings = minus(s.timings, before);
    let (pairs, slots) = s.count_pairs();
    // Per particle of the simulated domain: with mirror planes the ghosts are held too.
    let (n, stored) = (s.real_count(), s.p.len());
    // A sort's buffers take the place of the step scratch it frees.
    let sorting = Orderer::bytes_per_particle().saturating_sub(Particles::step_scratch_bytes_per_particle());
    let store = Particles::bytes_per_particle() + sorting;
    let snap = tmp.join(format!("ejecta-bench-{}.ejs", std::process::id()));
    let clock = Instant::now();
    let domain = crate::io::full_domain::FullDomain::of_store(s.planes(), &[n], &s.p);
    let pending = crate::io::snapshot::write_deferred(&snap, &s.p, &domain, s.step, s.t, None);
    let snapshot_write_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    pending.and_then(|w| w.finish()).map_err(|e| BenchError::Snapshot(e.to_string()))?;
    let snapshot_sync_s = clock.elapsed().as_secs_f64();
    let snapshot_bytes = std::fs::metadata(&snap).map_or(0, |m| m.len());
    let _ = std::fs::remove_file(&snap);
    let blocks = s.blocks.bytes();
    Ok(BenchReport {
        particles: n,
        ghosts: s.ghost_count(),
        steps,
        threads: rayon::current_num_threads(),
        setup_s,
        wall_s,
        particle_steps_per_s: (n as f64 * steps as f64) / wall_s,
        updates_per_s: (s.particle_updates - updates0) as f64 / wall_s,
        simulated_ns: (s.t - t0) * 1e9,
        // Passes counted as force evaluations over particles: a cycle's partial passes
        // evaluate only its fast blocks (without cycles, one per step).
        ns_per_pair: timings.rates / ((s.particle_updates - updates0) as f64 / n as f64) / pairs as f64 * 1e9,
        pairs_per_particle: 2.0 * pairs as f64 / n as f64,
        lane_efficiency: pairs as f64 / slots as f64,
        still_call_share: (s.still_calls - still0) as f64 / (s.kernel_calls - calls0).max(1) as f64,
        list_builds_per_step: (s.blocks.builds - builds0) as f64 / steps as f64,
        block_pairs_per_block: s.blocks.list.len() as f64 / s.blocks.n_blocks() as f64,
        bytes_per_particle: (store * stored + blocks + s.pair_loop_bytes() + s.mirror_bytes()) as f64 / n as f64,
        peak_rss_mib: peak_rss_mib(),
        timings,
        snapshot_write_s,
        snapshot_sync_s,
        snapshot_bytes_per_particle: snapshot_bytes as f64 / n as f64,
    })
}

impl BenchReport {
    /// `name=value` lines.
    pub fn lines(&self) -> Vec<(String, String)> {
        let t = &self.timings;
        let per_step = |x: f64| format!("{:.6}", x / self.steps as f64);
        vec![
            ("particles".into(), self.particles.to_string()),
            ("ghosts".into(), self.ghosts.to_string()),
            ("steps".into(), self.steps.to_string()),
            ("threads".into(), self.threads.to_string()),
            ("setup_s".into(), format!("{:.3}", self.setup_s)),
            ("wall_s".into(), format!("{:.3}", self.wall_s)),
            ("particle_steps_per_s".into(), format!("{:.4e}", self.particle_steps_per_s)),
            ("updates_per_s".into(), format!("{:.4e}", self.updates_per_s)),
            ("simulated_ns".into(), format!("{:.3}", self.simulated_ns)),
            ("ns_per_pair".into(), format!("{:.3}", self.ns_per_pair)),
            ("pairs_per_particle".into(), format!("{:.2}", self.pairs_per_particle)),
            ("lane_efficiency".into(), format!("{:.4}", self.lane_efficiency)),
            ("still_call_share".into(), format!("{:.4}", self.still_call_share)),
            ("list_builds_per_step".into(), format!("{:.3}", self.list_builds_per_step)),
            ("block_pairs_per_block".into(), format!("{:.2}", self.block_pairs_per_block)),
            ("bytes_per_particle".into(), format!("{:.1}", self.bytes_per_particle)),
            ("peak_rss_mib".into(), format!("{:.1}", self.peak_rss_mib)),
            ("step_s".into(), per_step(self.wall_s)),
            ("rates_s_per_step".into(), per_step(t.rates)),
            ("neighbours_s_per_step".into(), per_step(t.neighbours)),
            ("eos_s_per_step".into(), per_step(t.eos)),
            ("sort_s_per_step".into(), per_step(t.sort)),
            ("integrate_s_per_step".into(), per_step(t.integrate)),
            ("mirror_s_per_step".into(), per_step(t.mirror)),
            ("snapshot_write_s".into(), format!("{:.3}", self.snapshot_write_s)),
            ("snapshot_sync_s".into(), format!("{:.3}", self.snapshot_sync_s)),
            ("snapshot_bytes_per_particle".into(), format!("{:.1}", self.snapshot_bytes_per_particle)),
        ]
    }
}

/// Header of the CSV that `ejecta bench --record` appends to.
pub const RECORD_HEADER: &str = "config,particles,threads,steps,step_s,particle_steps_per_s,ns_per_pair,\
bytes_per_particle,peak_rss_mib,still_call_share";

/// Appends `r` to `csv` (creating it with a header; an earlier row of the same config
/// and thread count is replaced) and redraws `csv` with extension
/// `.png`: wall time per step against particle count, one series per thread count.
pub fn record(
    csv: &std::path::Path,
    config: &str,
    r: &BenchReport,
) -> Result<std::path::PathBuf, crate::analysis::AnalysisError> {
    use crate::analysis::AnalysisError;
    use crate::analysis::plot::{self, Series, Style};
    let io = |e: std::io::Error| AnalysisError::Output { path: csv.to_owned(), message: e.to_string() };
    let text = if csv.exists() { std::fs::read_to_string(csv).map_err(io)? } else { format!("{RECORD_HEADER}\n") };
    if !text.starts_with(RECORD_HEADER) {
        return Err(AnalysisError::Run(format!("{}: not a bench record (header differs)", csv.display())));
    }
    // The latest measurement of a case (config and thread count) replaces earlier ones.
    let threads = r.threads.to_string();
    let mut text: String = text
        .lines()
        .filter(|l| {
            let f: Vec<&str> = l.split(',').collect();
            !(f.first() == Some(&config) && f.get(2) == Some(&threads.as_str()))
        })
        .flat_map(|l| [l, "\n"])
        .collect();
    text.push_str(&format!(
        "{config},{},{},{},{:.6},{:.4e},{:.3},{:.1},{:.1},{:.4}\n",
        r.particles,
        r.threads,
        r.steps,
        r.wall_s / r.steps as f64,
        r.particle_steps_per_s,
        r.ns_per_pair,
        r.bytes_per_particle,
        r.peak_rss_mib,
        r.still_call_share
    ));
    std::fs::write(csv, &text).map_err(io)?;
    let mut by_threads: std::collections::BTreeMap<usize, Vec<(f64, f64)>> = Default::default();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if let (Some(n), Some(t), Some(s)) = (f.get(1), f.get(2), f.get(4))
            && let (Ok(n), Ok(t), Ok(s)) = (n.parse::<f64>(), t.parse::<usize>(), s.parse::<f64>())
        {
            by_threads.entry(t).or_default().push((n.log10(), s.log10()));
        }
    }
    let series: Vec<Series> = by_threads
        .into_iter()
        .enumerate()
        .flat_map(|(k, (t, mut pts))| {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            [
                Series { label: format!("{t} thread(s)"), points: pts.clone(), style: Style::Line, color: k },
                Series { label: String::new(), points: pts, style: Style::Points, color: k },
            ]
        })
        .collect();
    let png = csv.with_extension("png");
    plot::xy(
        &png,
        "Wall time per step against particle count",
        "log10 particles",
        "log10 wall time per step (s)",
        &series,
    )?;
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A temporary directory with less room than the snapshot is refused with both sizes
    /// and the remedy; with room, or where the free space is unknown, the benchmark goes on.
    #[test]
    fn a_snapshot_that_does_not_fit_is_refused_before_the_benchmark() {
        let dir = std::path::Path::new("/tmp/small");
        let err = room_for_snapshot(dir, 5.1e9, Some(3.3e9)).unwrap_err().to_string();
        for part in ["5.1 GB", "/tmp/small", "3.3 GB free", "TMPDIR"] {
            assert!(err.contains(part), "{err} lacks {part}");
        }
        assert!(room_for_snapshot(dir, 5.1e9, Some(5.2e9)).is_ok());
        assert!(room_for_snapshot(dir, 5.1e9, None).is_ok());
    }

    fn report(particles: usize, threads: usize, step_s: f64) -> BenchReport {
        BenchReport {
            particles,
            ghosts: 0,
            steps: 1,
            threads,
            setup_s: 0.0,
            wall_s: step_s,
            particle_steps_per_s: particles as f64 / step_s,
            updates_per_s: particles as f64 / step_s,
            simulated_ns: 1.0,
            ns_per_pair: 1.0,
            pairs_per_particle: 50.0,
            lane_efficiency: 0.2,
            still_call_share: 0.0,
            list_builds_per_step: 1.0,
            block_pairs_per_block: 14.0,
            bytes_per_particle: 140.0,
            peak_rss_mib: 1.0,
            timings: StepTimings::default(),
            snapshot_write_s: 0.0,
            snapshot_sync_s: 0.0,
            snapshot_bytes_per_particle: 85.0,
        }
    }

    /// A new measurement of a case replaces the old row; other cases are kept.
    #[test]
    fn record_keeps_the_latest_row_per_config_and_thread_count() {
        let dir = std::env::temp_dir().join(format!("ejecta-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("scaling.csv");
        record(&csv, "a.toml", &report(1000, 2, 0.5)).unwrap();
        record(&csv, "a.toml", &report(1000, 1, 0.9)).unwrap();
        record(&csv, "b.toml", &report(9000, 2, 4.0)).unwrap();
        record(&csv, "a.toml", &report(1000, 2, 0.25)).unwrap();
        let text = std::fs::read_to_string(&csv).unwrap();
        let rows: Vec<&str> = text.lines().skip(1).collect();
        assert_eq!(rows.len(), 3, "{text}");
        assert!(rows.iter().any(|r| r.starts_with("a.toml,1000,2,1,0.250000,")), "{text}");
        assert!(!text.contains("0.500000"), "{text}");
        assert!(dir.join("scaling.png").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
