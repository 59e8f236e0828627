//! A run with a progress bar and one-line summaries on stderr; where stderr is not a
//! terminal (a batch queue, `nohup`, `| tee`), a plain progress line every
//! [`PLAIN_EVERY_S`] seconds instead of the bar.

use anyhow::Result;
use ejecta::config::Config;
use ejecta::footprint::{self, Footprint};
use ejecta::io::full_domain::FullDomain;
use ejecta::physics::materials::MaterialLibrary;
use ejecta::run::{self, RunOptions};
use ejecta::setup::Setup;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

/// Seconds between plain progress lines.
const PLAIN_EVERY_S: f64 = 30.0;

/// Progress bar and one-line summaries on stderr.
struct BarReporter {
    bar: indicatif::ProgressBar,
    out: PathBuf,
    until_us: Option<f64>,
    /// Without a terminal: when the run started and the last plain line was printed.
    plain: Option<(Instant, Instant)>,
    /// The first step's report time and share of the span: the ETA counts from there,
    /// so that a resumed run (which starts part of the way through) and the set-up
    /// before the first step do not enter its rate.
    first: Option<(Instant, f64)>,
}

/// Seconds to the end at the rate since `first` (time, share of the span), with `frac`
/// of the span done now; `NaN` before any progress.
fn eta_s(first: (Instant, f64), frac: f64) -> f64 {
    let (since, done) = (first.0.elapsed().as_secs_f64(), frac - first.1);
    if done > 0.0 { since * (1.0 - frac) / done } else { f64::NAN }
}

impl run::Reporter for BarReporter {
    fn start(&mut self, setup: &Setup, domain: &FullDomain, size: &Footprint) {
        let counts = domain.full_counts();
        let n = domain.n_full();
        let mut bodies: Vec<String> = setup.bodies.iter().zip(counts).map(|(b, c)| format!("{} {c}", b.name)).collect();
        if !setup.planes.is_empty() {
            let simulated = domain.simulated_counts().iter().sum::<usize>();
            bodies
                .push(format!("{simulated} simulated on the kept side of the mirror planes {}", setup.planes.names()));
        }
        let t_end = self.until_us.map_or(setup.t_end * 1e6, |u| u.min(setup.t_end * 1e6));
        let line = format!(
            "{}: {n} particles ({}), lattice a = {:.4} mm, t = {:.3} .. {:.3} us; holds about {}, writes about {} ({} snapshots)",
            self.out.display(),
            bodies.join(", "),
            setup.spacing * 1e3,
            setup.t_start * 1e6,
            t_end,
            footprint::gib(size.memory),
            footprint::gb(size.disk),
            size.snapshots
        );
        if self.plain.is_some() { eprintln!("{line}") } else { self.bar.println(line) }
    }

    fn step(&mut self, pr: &run::Progress) {
        let frac = ((pr.t - pr.t_span.0) / (pr.t_span.1 - pr.t_span.0)).clamp(0.0, 1.0);
        let msg = format!(
            "t = {:.4} us, step {}, dt = {:.2} ns, {:.2e} particle-steps/s",
            pr.t * 1e6,
            pr.step,
            pr.dt * 1e9,
            pr.particle_steps_per_s
        );
        let is_first = self.first.is_none();
        let first = *self.first.get_or_insert((Instant::now(), frac));
        if let Some((started, last)) = &mut self.plain {
            if last.elapsed().as_secs_f64() >= PLAIN_EVERY_S {
                *last = Instant::now();
                let wall = started.elapsed().as_secs_f64();
                let eta = eta_s(first, frac);
                let eta = if eta.is_finite() { format!("{eta:.0} s") } else { "not yet known".to_string() };
                eprintln!("{:5.1}% {msg}, {wall:.0} s elapsed, ETA {eta}", 100.0 * frac);
            }
            return;
        }
        self.bar.set_position((frac * 1e6) as u64);
        if is_first {
            // The bar's own rate then counts from the first step's position.
            self.bar.reset_eta();
        }
        self.bar.set_message(msg);
    }
}

pub fn run_with_progress(cfg: &Config, lib: &MaterialLibrary, opts: RunOptions) -> Result<Finished> {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    let terminal = std::io::stderr().is_terminal();
    let target = if terminal { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() };
    let bar = ProgressBar::with_draw_target(Some(1_000_000), target);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {msg} | {elapsed_precise} ETA {eta_precise}").expect("valid template"),
    );
    let plain = (!terminal).then(|| (Instant::now(), Instant::now()));
    let mut reporter = BarReporter { bar, out: opts.out.clone(), until_us: opts.until_us, plain, first: None };
    run::stop_on_signals();
    let summary = run::run(cfg, lib, &opts, &mut reporter);
    reporter.bar.finish_and_clear();
    let s = summary?;
    if s.steps_run == 0 {
        eprintln!(
            "done: the run is already at its end (step {}), nothing to do; log {}",
            s.steps,
            opts.out.join("log.csv").display()
        );
        return Ok(Finished::AtEnd);
    }
    let drift = (s.last.e_tot() - s.first.e_tot()) / s.first.e_tot();
    eprintln!(
        "done: {} steps in {:.1} s ({:.3e} particle-steps/s), at step {}, energy drift {:+.3e}, log {}",
        s.steps_run,
        s.wall_s,
        (s.steps_run as f64 * s.particles as f64) / s.wall_s,
        s.steps,
        drift,
        opts.out.join("log.csv").display()
    );
    let snapshots = ejecta::io::snapshot::list_snapshots(&opts.out).map_or(0, |l| l.len());
    eprintln!(
        "run: t = {:.4} us, {snapshots} snapshots, {} on disk in {}; max P {:.3} GPa over these steps; {} ejecta \
         particles (above z = 0, rising faster than {} km/s)",
        s.t * 1e6,
        footprint::gb(footprint::bytes_under(&opts.out) as f64),
        opts.out.display(),
        s.p_max * 1e-9,
        s.last.n_ejecta,
        cfg.sph.ejecta_speed_km_s
    );
    Ok(if s.stopped { Finished::Stopped { t_us: s.t * 1e6 } } else { Finished::AtEnd })
}

/// How a run call ended.
pub enum Finished {
    /// At its end or at `--until-us`.
    AtEnd,
    /// Stopped by a signal at `t_us`, its state written for `--resume`.
    Stopped {
        /// Simulated time reached (us).
        t_us: f64,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    /// A run resumed at half its span that took 10 s for the next quarter has 10 s to
    /// go (the share before the resume is not counted as done in those 10 s).
    #[test]
    fn eta_counts_from_the_first_step() {
        let first = (Instant::now() - Duration::from_secs(10), 0.5);
        let eta = eta_s(first, 0.75);
        assert!((eta - 10.0).abs() < 0.1, "ETA {eta} s");
        assert!(eta_s((Instant::now(), 0.5), 0.5).is_nan());
    }
}
