//! A run with a progress bar and one-line summaries on stderr.

use anyhow::Result;
use ejecta::config::Config;
use ejecta::physics::materials::MaterialLibrary;
use ejecta::run::{self, RunOptions};
use ejecta::setup::Setup;
use std::path::PathBuf;

/// Progress bar and one-line summaries on stderr.
struct BarReporter {
    bar: indicatif::ProgressBar,
    out: PathBuf,
    until_us: Option<f64>,
}

impl run::Reporter for BarReporter {
    fn start(&mut self, setup: &Setup, counts: &[usize]) {
        let n: usize = counts.iter().sum();
        let bodies: Vec<String> = setup.bodies.iter().zip(counts).map(|(b, c)| format!("{} {c}", b.name)).collect();
        let t_end = self.until_us.map_or(setup.t_end * 1e6, |u| u.min(setup.t_end * 1e6));
        self.bar.println(format!(
            "{}: {n} particles ({}), lattice a = {:.4} mm, t = {} .. {} us",
            self.out.display(),
            bodies.join(", "),
            setup.spacing * 1e3,
            setup.t_start * 1e6,
            t_end
        ));
    }

    fn step(&mut self, pr: &run::Progress) {
        let frac = (pr.t - pr.t_span.0) / (pr.t_span.1 - pr.t_span.0);
        self.bar.set_position((frac.clamp(0.0, 1.0) * 1e6) as u64);
        self.bar.set_message(format!(
            "t = {:.4} us, step {}, dt = {:.2} ns, {:.2e} particle-steps/s",
            pr.t * 1e6,
            pr.step,
            pr.dt * 1e9,
            pr.particle_steps_per_s
        ));
    }
}

pub fn run_with_progress(cfg: &Config, lib: &MaterialLibrary, opts: RunOptions) -> Result<()> {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    let bar = ProgressBar::with_draw_target(Some(1_000_000), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {msg} | {elapsed_precise} ETA {eta_precise}").expect("valid template"),
    );
    let mut reporter = BarReporter { bar, out: opts.out.clone(), until_us: opts.until_us };
    let summary = run::run(cfg, lib, &opts, &mut reporter);
    reporter.bar.finish_and_clear();
    let s = summary?;
    let drift = (s.last.e_tot() - s.first.e_tot()) / s.first.e_tot();
    eprintln!(
        "done: {} steps in {:.1} s ({:.3e} particle-steps/s), energy drift {:+.3e}, log {}",
        s.steps,
        s.wall_s,
        (s.steps as f64 * s.particles as f64) / s.wall_s,
        drift,
        opts.out.join("log.csv").display()
    );
    Ok(())
}
