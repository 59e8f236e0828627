//! A run on disk: the output directory, the resolved config, the step log, and the loop
//! that drives the solver with progress reports.
//!
//! `RUN/config.toml` is the resolved config (every default written out), `RUN/log.csv`
//! one row per step. An existing run directory is never overwritten unless asked.

use crate::config::Config;
use crate::materials::MaterialLibrary;
use crate::setup::Setup;
use crate::solver::{Diagnostics, NonFinite, Solver};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The columns of `log.csv`, in order.
pub const LOG_HEADER: &str =
    "step,t_us,dt_ns,e_kin_j,e_int_j,e_tot_j,px,py,pz,p_max_gpa,n_ejecta,wall_s";

/// What can go wrong with a run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The output directory exists.
    #[error("output directory {0} already exists (pass --force to replace it)")]
    Exists(PathBuf),
    /// File system trouble.
    #[error("{path}: {source}")]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The solver met a NaN or an infinity.
    #[error("run stopped: {0}")]
    NonFinite(#[from] NonFinite),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_owned(),
        source,
    }
}

/// How to run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// The run directory.
    pub out: PathBuf,
    /// Replace an existing run directory.
    pub force: bool,
    /// Stop at this simulated time (us) instead of the config's end.
    pub until_us: Option<f64>,
}

/// Progress after each step, for a progress bar.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Steps done.
    pub step: u64,
    /// Simulated time (s).
    pub t: f64,
    /// Start and end times (s).
    pub t_span: (f64, f64),
    /// Last step (s).
    pub dt: f64,
    /// Particle-steps per wall second so far.
    pub particle_steps_per_s: f64,
}

/// What a finished run measured.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// Particles.
    pub particles: usize,
    /// Steps taken.
    pub steps: u64,
    /// Wall time (s).
    pub wall_s: f64,
    /// Diagnostics at the start and at the end.
    pub first: Diagnostics,
    /// Diagnostics at the end.
    pub last: Diagnostics,
}

struct Log {
    w: BufWriter<File>,
    path: PathBuf,
}

impl Log {
    fn row(
        &mut self,
        step: u64,
        t: f64,
        dt: f64,
        d: &Diagnostics,
        wall: f64,
    ) -> Result<(), RunError> {
        writeln!(
            self.w,
            "{step},{:.6},{:.5},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.6},{},{:.3}",
            t * 1e6,
            dt * 1e9,
            d.e_kin,
            d.e_int,
            d.e_tot(),
            d.momentum[0],
            d.momentum[1],
            d.momentum[2],
            d.p_max / 1e9,
            d.n_ejecta,
            wall
        )
        .map_err(io(&self.path))
    }

    fn flush(&mut self) -> Result<(), RunError> {
        self.w.flush().map_err(io(&self.path))
    }
}

/// Creates the run directory (refusing an existing one unless `force`) and writes the
/// resolved config.
pub fn prepare_dir(cfg: &Config, opts: &RunOptions) -> Result<(), RunError> {
    if opts.out.exists() {
        if !opts.force {
            return Err(RunError::Exists(opts.out.clone()));
        }
        std::fs::remove_dir_all(&opts.out).map_err(io(&opts.out))?;
    }
    std::fs::create_dir_all(&opts.out).map_err(io(&opts.out))?;
    let path = opts.out.join("config.toml");
    std::fs::write(&path, cfg.to_toml()).map_err(io(&path))
}

/// Receives a run's progress (a progress bar, a log, or nothing).
pub trait Reporter {
    /// The run directory is ready and the setup resolved; `counts` per body.
    fn start(&mut self, _setup: &Setup, _counts: &[usize]) {}
    /// After every step.
    fn step(&mut self, _progress: &Progress) {}
}

/// A reporter that reports nothing.
pub struct Quiet;
impl Reporter for Quiet {}

/// Runs `cfg` into `opts.out`, reporting to `reporter`.
pub fn run(
    cfg: &Config,
    lib: &MaterialLibrary,
    opts: &RunOptions,
    reporter: &mut dyn Reporter,
) -> Result<RunSummary, RunError> {
    prepare_dir(cfg, opts)?;
    let setup = Setup::from_config(cfg, lib);
    reporter.start(&setup, &setup.count());
    let start = Instant::now();
    let mut solver = Solver::new(&setup, &cfg.sph);
    let log_path = opts.out.join("log.csv");
    let mut log = Log {
        w: BufWriter::new(File::create(&log_path).map_err(io(&log_path))?),
        path: log_path,
    };
    writeln!(log.w, "{LOG_HEADER}").map_err(io(&log.path))?;
    let first = solver.diagnostics();
    log.row(0, solver.t, 0.0, &first, start.elapsed().as_secs_f64())?;
    let t_end = opts
        .until_us
        .map_or(setup.t_end, |u| (u * 1e-6).min(setup.t_end));
    let n = solver.p.len();
    let mut last = first;
    let loop_start = Instant::now();
    let mut steps_done = 0u64;
    // Stop when within a relative 1e-9 of the end, so round-off cannot add a tiny step.
    while solver.t < t_end - 1e-9 * (t_end - setup.t_start).abs() {
        let result = solver.advance(t_end - solver.t);
        steps_done += 1;
        let dt = match result {
            Ok(dt) => dt,
            Err(e) => {
                log.flush()?;
                return Err(e.into());
            }
        };
        last = solver.diagnostics();
        log.row(
            solver.step,
            solver.t,
            dt,
            &last,
            start.elapsed().as_secs_f64(),
        )?;
        let wall = loop_start.elapsed().as_secs_f64().max(1e-9);
        reporter.step(&Progress {
            step: solver.step,
            t: solver.t,
            t_span: (setup.t_start, t_end),
            dt,
            particle_steps_per_s: (steps_done * n as u64) as f64 / wall,
        });
    }
    log.flush()?;
    Ok(RunSummary {
        particles: n,
        steps: solver.step,
        wall_s: start.elapsed().as_secs_f64(),
        first,
        last,
    })
}
