//! A run on disk: the output directory, the resolved config, the step log, and the loop
//! that drives the solver with progress reports.
//!
//! `RUN/config.toml` is the resolved config (every default written out),
//! `RUN/bodies.toml` the bodies with their materials and particle id ranges, `RUN/log.csv`
//! one row per step. An existing run directory is never overwritten unless asked, and
//! then only one this program wrote (`RUN/.ejecta-run`); a run holds the directory's
//! lock (`RUN/.ejecta-lock`, with its pid) while it writes.

use crate::config::Config;
use crate::footprint::{self, Footprint};
use crate::io::full_domain::FullDomain;
use crate::io::history::{self, History, HistoryWriter};
use crate::io::snapshot::{self, Snapshot};
use crate::physics::materials::MaterialLibrary;
use crate::setup::Setup;
use crate::solver::{Diagnostics, NonFinite, Solver, Start};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Set by SIGINT or SIGTERM ([`stop_on_signals`]): the run stops after the step in
/// progress and writes its state as at `--until-us`.
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(sig: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
    // SAFETY: `signal` is async-signal-safe; a second signal then ends the process at
    // once, as without the handler.
    unsafe {
        libc::signal(sig, libc::SIG_DFL);
    }
}

/// Makes SIGINT (Ctrl-C) and SIGTERM stop a run after the step in progress, with the
/// state written for `--resume`, instead of losing everything since the last snapshot.
/// A second signal ends the process at once.
pub fn stop_on_signals() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores an atomic and resets its own disposition.
        unsafe {
            libc::signal(sig, on_stop_signal as *const () as libc::sighandler_t);
        }
    }
}

/// The columns of `log.csv`, in order.
pub const LOG_HEADER: &str = "step,t_us,dt_ns,e_kin_j,e_int_j,e_tot_j,px,py,pz,p_max_gpa,n_ejecta,wall_s";

/// What can go wrong with a run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The output directory exists.
    #[error("output directory {0} already exists (pass --force to replace it)")]
    Exists(PathBuf),
    /// `--force` on a directory this program did not write as a run.
    #[error(
        "{0} is not a run directory written by ejecta (no {RUN_MARKER} in it, and not empty): --force replaces \
         only those; choose another --out"
    )]
    NotARun(PathBuf),
    /// Another run holds the directory's lock.
    #[error("{dir} is in use by another ejecta run (pid {pid}); wait for it to end or choose another --out")]
    Locked {
        /// The run directory.
        dir: PathBuf,
        /// The holder's process id, as it wrote it.
        pid: String,
    },
    /// File system trouble.
    #[error("{path}")]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A snapshot could not be written.
    #[error("{0}")]
    Snapshot(String),
    /// The run cannot be resumed.
    #[error("cannot resume: {0}")]
    Resume(String),
    /// `[output.history] ids` names a particle the setup does not have.
    #[error("[output.history] ids: particle id {id} does not exist (the setup has {count} particles, ids 0 to {})", count - 1)]
    HistoryId {
        /// The offending id.
        id: u32,
        /// Particles in the setup.
        count: usize,
    },
    /// `[output.history] ids` names a mirror image, which a run with mirror planes
    /// does not simulate.
    #[error("[output.history] ids: {0}")]
    HistoryImage(String),
    /// `[symmetry] planes` that the set-up is not symmetric about.
    #[error("[symmetry] planes: {0}")]
    Symmetry(String),
    /// More particles than 32-bit ids can name.
    #[error(
        "the set-up has about {particles:.3e} particles, more than 32-bit particle ids can name ({max:.3e}): use a coarser lattice (a smaller n_imp)"
    )]
    TooManyParticles {
        /// Estimated particles.
        particles: f64,
        /// The most there can be.
        max: f64,
    },
    /// The estimated memory exceeds what the system has available.
    #[error(
        "the run needs about {need} of memory for {particles:.3e} particles and the system has {available} available: use a smaller n_imp, or pass --force-memory to try anyway"
    )]
    Memory {
        /// Estimated need.
        need: String,
        /// Available.
        available: String,
        /// Estimated particles.
        particles: f64,
    },
    /// The estimated output exceeds the free disk.
    #[error(
        "the run writes about {need} ({snapshots} snapshots) and {dir} has {available} free: raise [output] snapshot_interval_us, or pass --force-disk to go on"
    )]
    Disk {
        /// Estimated output.
        need: String,
        /// Snapshots it writes.
        snapshots: usize,
        /// The output directory.
        dir: PathBuf,
        /// Free space.
        available: String,
    },
    /// The solver met a NaN or an infinity. (Not a `#[source]`: the message already
    /// holds it, and error reports print sources after the message.)
    #[error("run stopped: {0}")]
    NonFinite(NonFinite),
}

impl From<NonFinite> for RunError {
    fn from(e: NonFinite) -> Self {
        RunError::NonFinite(e)
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io { path: path.to_owned(), source }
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
    /// Continue from the run directory's last complete snapshot.
    pub resume: bool,
    /// Go on although the estimated output exceeds the free disk.
    pub force_disk: bool,
    /// Go on although the estimated memory exceeds what the system has available.
    pub force_memory: bool,
}

/// The restart file of a run whose snapshots hold some fields only (`[output] fields`):
/// the full state, replaced in one rename each time.
pub const RESTART_FILE: &str = "restart.ejs";

/// Files being written, each complete once its [`snapshot::PendingSnapshot`] finishes.
type Pending = Vec<snapshot::PendingSnapshot>;

/// Writes output `k` (the `[output] fields`), after waiting for the files before it
/// (`pending`) to be complete, and leaves it in `pending` while the run goes on; with
/// `restart` (or without `fields`, when every snapshot is one) the full state too.
fn write_snapshot(
    cfg: &Config,
    out: &Path,
    k: usize,
    (solver, domain): (&Solver, &FullDomain),
    pending: &mut Pending,
    restart: bool,
) -> Result<(), RunError> {
    finish_snapshot(pending)?;
    let snap = |path: &Path, only| {
        snapshot::write_deferred(path, &solver.p, domain, solver.step, solver.t, only)
            .map_err(|e| RunError::Snapshot(e.to_string()))
    };
    let path = out.join("snapshots").join(snapshot::snapshot_name(k));
    pending.push(snap(&path, cfg.output.fields.as_deref())?);
    if restart && cfg.output.fields.is_some() {
        pending.push(snap(&out.join(RESTART_FILE), None)?);
    }
    Ok(())
}

/// Waits for the `pending` files to be complete.
fn finish_snapshot(pending: &mut Pending) -> Result<(), RunError> {
    pending.drain(..).try_for_each(|p| p.finish().map_err(|e| RunError::Snapshot(e.to_string())))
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
    /// Steps taken, from the start of the simulation.
    pub steps: u64,
    /// Steps taken by this call (fewer than `steps` for a resumed run).
    pub steps_run: u64,
    /// Wall time (s).
    pub wall_s: f64,
    /// Diagnostics at the start and at the end.
    pub first: Diagnostics,
    /// Diagnostics at the end.
    pub last: Diagnostics,
    /// Simulated time at the end (s).
    pub t: f64,
    /// Largest EOS pressure over the steps of this call (Pa).
    pub p_max: f64,
    /// Stopped by a signal before its end ([`stop_on_signals`]), its state written.
    pub stopped: bool,
}

struct Log {
    w: BufWriter<File>,
    path: PathBuf,
}

impl Log {
    fn row(&mut self, step: u64, t: f64, dt: f64, d: &Diagnostics, wall: f64) -> Result<(), RunError> {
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

/// The file that marks a directory as a run written by this program: `--force`
/// replaces only such directories (or empty ones).
pub const RUN_MARKER: &str = ".ejecta-run";

/// The run directory's lock file: an advisory lock held while a run writes, with the
/// holder's process id in it.
pub const RUN_LOCK: &str = ".ejecta-lock";

/// The files a run writes at the top of its directory (the snapshots aside): what
/// `--force` removes.
const RUN_FILES: &[&str] = &[
    "config.toml",
    "config.toml.tmp",
    BODIES_FILE,
    RESTART_FILE,
    "restart.ejs.tmp",
    "log.csv",
    "log.csv.tmp",
    "history.ejh",
    RUN_MARKER,
];

/// The run's bodies, in id order: what a reader needs to tell them apart without
/// building the set-up again.
pub const BODIES_FILE: &str = "bodies.toml";

/// One body of a run (`RUN/bodies.toml`): its particles have the ids
/// `first_id .. first_id + count`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyRecord {
    /// The body's name (`projectile` and `target` for an `[impact]`).
    pub name: String,
    /// Its material.
    pub material: String,
    /// Its first particle id.
    pub first_id: u64,
    /// Its particle count.
    pub count: u64,
}

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct BodiesFile {
    body: Vec<BodyRecord>,
}

/// The records of `setup`'s bodies with `counts` particles each.
pub fn body_records(setup: &Setup, counts: &[usize]) -> Vec<BodyRecord> {
    let mut first = 0;
    setup
        .bodies
        .iter()
        .zip(counts)
        .map(|(b, &n)| {
            let r = BodyRecord {
                name: b.name.clone(),
                material: setup.materials[b.mat as usize].name.clone(),
                first_id: first,
                count: n as u64,
            };
            first += n as u64;
            r
        })
        .collect()
}

/// Writes `RUN/bodies.toml`.
fn write_bodies(dir: &Path, bodies: Vec<BodyRecord>) -> Result<(), RunError> {
    let path = dir.join(BODIES_FILE);
    let text = toml::to_string(&BodiesFile { body: bodies }).expect("bodies serialize");
    std::fs::write(&path, format!("# The bodies of this run, in particle id order.\n{text}")).map_err(io(&path))
}

/// The bodies recorded in `RUN/bodies.toml`; `None` where the run has no such file.
pub fn read_bodies(dir: &Path) -> Result<Option<Vec<BodyRecord>>, String> {
    let path = dir.join(BODIES_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let f: BodiesFile = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(Some(f.body))
}

/// The lock of a run directory, held until dropped.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

/// Takes the lock of the run directory `dir` (which must exist), or names its holder.
pub fn lock_run_dir(dir: &Path) -> Result<RunLock, RunError> {
    let path = dir.join(RUN_LOCK);
    let mut file =
        OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io(&path))?;
    match file.try_lock() {
        Ok(()) => {
            file.set_len(0).map_err(io(&path))?;
            write!(file, "{}", std::process::id()).map_err(io(&path))?;
            Ok(RunLock { _file: file })
        }
        Err(std::fs::TryLockError::WouldBlock) => {
            let pid = std::fs::read_to_string(&path).unwrap_or_default().trim().to_string();
            Err(RunError::Locked { dir: dir.to_owned(), pid: if pid.is_empty() { "unknown".into() } else { pid } })
        }
        Err(std::fs::TryLockError::Error(e)) => Err(RunError::Io { path, source: e }),
    }
}

/// Removes what a run writes in `dir` ([`RUN_FILES`] and the snapshot files), leaving
/// anything else where it is.
fn remove_run_files(dir: &Path) -> Result<(), RunError> {
    let gone = |path: PathBuf| match std::fs::remove_file(&path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(RunError::Io { path, source: e }),
        _ => Ok(()),
    };
    for f in RUN_FILES {
        gone(dir.join(f))?;
    }
    let snaps = dir.join("snapshots");
    if snaps.is_dir() {
        for entry in std::fs::read_dir(&snaps).map_err(io(&snaps))? {
            let path = entry.map_err(io(&snaps))?.path();
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with("snap_") && (name.ends_with(".ejs") || name.ends_with(".tmp")) {
                gone(path)?;
            }
        }
    }
    Ok(())
}

/// Creates the run directory, refusing an existing one unless `force`, and then only a
/// run directory ([`RUN_MARKER`]) or an empty one, of which it removes only what a run
/// writes; takes its lock, marks it and writes the resolved config.
pub fn prepare_dir(cfg: &Config, opts: &RunOptions) -> Result<RunLock, RunError> {
    let out = &opts.out;
    let lock = if out.exists() {
        if !opts.force {
            return Err(RunError::Exists(out.clone()));
        }
        let marked = out.join(RUN_MARKER).is_file();
        let empty = out.is_dir() && std::fs::read_dir(out).map_err(io(out))?.next().is_none();
        if !marked && !empty {
            return Err(RunError::NotARun(out.clone()));
        }
        let lock = lock_run_dir(out)?;
        remove_run_files(out)?;
        lock
    } else {
        std::fs::create_dir_all(out).map_err(io(out))?;
        lock_run_dir(out)?
    };
    let snaps = out.join("snapshots");
    std::fs::create_dir_all(&snaps).map_err(io(&snaps))?;
    let marker = out.join(RUN_MARKER);
    std::fs::write(&marker, "a run directory written by ejecta: `ejecta run --force` may replace it\n")
        .map_err(io(&marker))?;
    let path = out.join("config.toml");
    std::fs::write(&path, cfg.to_toml()).map_err(io(&path))?;
    Ok(lock)
}

/// Checks that `opts.out` is a run of `cfg` and returns its last complete snapshot.
fn resume_point(cfg: &Config, lib: &MaterialLibrary, opts: &RunOptions) -> Result<Snapshot, RunError> {
    let saved = opts.out.join("config.toml");
    if !saved.exists() {
        return Err(RunError::Resume(format!("{} is not a run directory (no config.toml)", opts.out.display())));
    }
    let (old, _) = Config::load(&saved, lib).map_err(|e| RunError::Resume(e.to_string()))?;
    // Only the end may change: a later one extends the run.
    let mut same_end = old.clone();
    same_end.run.t_end_us = cfg.run.t_end_us;
    if same_end != *cfg {
        return Err(RunError::Resume(format!(
            "the config differs from the run's {} in {} (run's -> this one's; resume with the same values, \
             or another run.t_end_us only)",
            saved.display(),
            old.differences(cfg).join(", ")
        )));
    }
    let s = if cfg.output.fields.is_some() {
        // The snapshots hold some fields only: the restart file holds the state.
        Snapshot::open(&opts.out.join(RESTART_FILE)).map_err(|e| RunError::Resume(e.to_string()))?
    } else {
        let snaps = snapshot::list_snapshots(&opts.out).map_err(|e| RunError::Resume(e.to_string()))?;
        // The newest snapshot that opens: a damaged last file falls back to the one before.
        let Some(s) = snaps.into_iter().rev().find_map(|(_, path)| Snapshot::open(&path).ok()) else {
            return Err(RunError::Resume(format!("{} has no complete snapshot to resume from", opts.out.display())));
        };
        s
    };
    let t_us = s.header.time_s * 1e6;
    if cfg.run.t_end_us < t_us - 1e-6 {
        return Err(RunError::Resume(format!(
            "run.t_end_us = {} is before the run's last snapshot (t = {t_us:.4} us)",
            cfg.run.t_end_us
        )));
    }
    Ok(s)
}

/// Keeps the header and the rows of `log.csv` up to `step`, through a temporary file.
fn truncate_log(path: &Path, step: u64) -> Result<(), RunError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let mut kept = String::new();
    for (k, line) in text.lines().enumerate() {
        let keep = k == 0 || line.split(',').next().and_then(|s| s.parse::<u64>().ok()).is_some_and(|s| s <= step);
        if keep {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    let tmp = path.with_extension("csv.tmp");
    std::fs::write(&tmp, kept).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Receives a run's progress (a progress bar, a log, or nothing).
pub trait Reporter {
    /// The run directory is ready and the setup resolved; its particles per body
    /// (`domain`, simulated and full), and what the run will hold and write.
    fn start(&mut self, _setup: &Setup, _domain: &FullDomain, _size: &Footprint) {}
    /// After every step.
    fn step(&mut self, _progress: &Progress) {}
}

/// A run directory opened for writing, with the state its next step starts from.
struct Opened {
    _lock: RunLock,
    solver: Solver,
    /// The full domain its files hold.
    domain: FullDomain,
    /// Index of the next snapshot.
    next_out: usize,
    log: Log,
    history: Option<HistoryWriter>,
}

/// Where this call of a run stops (s): the set-up's end, or `--until-us` before it.
fn end_time(setup: &Setup, opts: &RunOptions) -> f64 {
    opts.until_us.map_or(setup.t_end, |u| (u * 1e-6).min(setup.t_end))
}

/// The run's footprint from `t_from` (s) to its end, refused where it cannot fit: more
/// particles than ids, more memory than available or more output than free disk
/// (unless forced).
fn check_footprint(cfg: &Config, setup: &Setup, opts: &RunOptions, t_from: f64) -> Result<Footprint, RunError> {
    let t_end = end_time(setup, opts);
    let f = footprint::estimate(cfg, setup, t_from, t_end);
    if f.particles > footprint::MAX_PARTICLES {
        return Err(RunError::TooManyParticles { particles: f.particles, max: footprint::MAX_PARTICLES });
    }
    if let Some(available) = footprint::available_memory()
        && f.memory > available
        && !opts.force_memory
    {
        let (need, available) = (footprint::gib(f.memory), footprint::gib(available));
        return Err(RunError::Memory { need, available, particles: f.particles });
    }
    if let Some(available) = footprint::available_disk(&opts.out)
        && f.disk > available
        && !opts.force_disk
    {
        let (need, available) = (footprint::gb(f.disk), footprint::gb(available));
        return Err(RunError::Disk { need, snapshots: f.snapshots, dir: opts.out.clone(), available });
    }
    Ok(f)
}

/// Reopens the run in `opts.out` at its last complete snapshot: the log and history are
/// cut back to that snapshot's step and appended to from there.
fn open_resumed(
    cfg: &Config,
    lib: &MaterialLibrary,
    opts: &RunOptions,
    setup: &Setup,
    reporter: &mut dyn Reporter,
) -> Result<Opened, RunError> {
    let (log_path, hist_path) = (opts.out.join("log.csv"), opts.out.join("history.ejh"));
    let snap = resume_point(cfg, lib, opts)?;
    let size = check_footprint(cfg, setup, opts, snap.header.time_s)?;
    let lock = lock_run_dir(&opts.out)?;
    let resume_err = |e: String| RunError::Resume(format!("{}: {e}", snap.path.display()));
    if snap.header.planes != setup.planes.0 {
        let written = crate::solver::Planes(snap.header.planes).names();
        return Err(resume_err(format!(
            "written with mirror planes {written}, the config has {}",
            setup.planes.names()
        )));
    }
    // The snapshot holds the full domain: each body's simulated particles are its first rows.
    let (domain, p) = FullDomain::read_simulated(&snap, setup.planes, &setup.count()).map_err(resume_err)?;
    let (t, step) = (snap.header.time_s, snap.header.step);
    let solver =
        Solver::from_setup(setup, &cfg.sph, Start::Resume { p, t, step }).map_err(|e| resume_err(e.to_string()))?;
    // The next output time after the snapshot (a stop between output times wrote its
    // state under the index of the time it did not reach).
    let interval = cfg.output.snapshot_interval_us * 1e-6;
    let done = (solver.t - setup.t_start) / interval;
    let next_out = if (done - done.round()).abs() < 1e-6 { done.round() as usize + 1 } else { done.ceil() as usize };
    // Checked before anything is changed: the frames to keep, or why the history
    // cannot continue.
    let keep = kept_frames(cfg, &hist_path, solver.step, domain.n_full())?;
    reporter.start(setup, &domain, &size);
    // A new end (the one difference resume_point allows) is the run's from now on.
    let (saved, text) = (opts.out.join("config.toml"), cfg.to_toml());
    if std::fs::read_to_string(&saved).ok().as_deref() != Some(text.as_str()) {
        let tmp = opts.out.join("config.toml.tmp");
        std::fs::write(&tmp, text).map_err(io(&tmp))?;
        std::fs::rename(&tmp, &saved).map_err(io(&saved))?;
    }
    truncate_log(&log_path, solver.step)?;
    let file = OpenOptions::new().append(true).open(&log_path).map_err(io(&log_path))?;
    let history = match keep {
        Some(keep) => {
            Some(HistoryWriter::reopen(&hist_path, keep, &domain).map_err(|e| RunError::Resume(e.to_string()))?)
        }
        None => None,
    };
    Ok(Opened { _lock: lock, solver, domain, next_out, log: Log { w: BufWriter::new(file), path: log_path }, history })
}

/// The history frames a run of `n` particles resumed at `step` keeps (`None` without a
/// history): those up to the step, refused where the history ends too early before it
/// to continue or its ids are not the run's.
fn kept_frames(cfg: &Config, hist_path: &Path, step: u64, n: usize) -> Result<Option<usize>, RunError> {
    let every = cfg.output.history.every_steps;
    if every == 0 {
        return Ok(None);
    }
    let h = History::open(hist_path).map_err(|e| RunError::Resume(e.to_string()))?;
    h.check_ids(n).map_err(|e| RunError::Resume(e.to_string()))?;
    let keep = (0..h.n_frames()).take_while(|&f| h.frame_time(f).0 <= step).count();
    // Frames are at most `every + 2` steps apart (a cycle advances the step count by up
    // to 3): a history that ends earlier before the snapshot has lost frames.
    let last = keep.checked_sub(1).map(|f| h.frame_time(f).0);
    if last.is_none_or(|l| step - l > every + 2) {
        return Err(RunError::Resume(format!(
            "{} ends at step {}, before the snapshot's step {step}: the frames in between are lost",
            hist_path.display(),
            last.map_or("-".to_string(), |l| l.to_string()),
        )));
    }
    Ok(Some(keep))
}

/// Prepares `opts.out` for a new run of `setup`: its config, bodies, log header, first
/// log row and snapshot, and a history with the selected particles.
fn open_fresh(
    cfg: &Config,
    opts: &RunOptions,
    setup: &Setup,
    reporter: &mut dyn Reporter,
    pending: &mut Pending,
    start: Instant,
) -> Result<Opened, RunError> {
    let (log_path, hist_path) = (opts.out.join("log.csv"), opts.out.join("history.ejh"));
    // Checked before the output directory is touched, so that a run that cannot fit or a
    // bad id loses nothing.
    let size = check_footprint(cfg, setup, opts, setup.t_start)?;
    let p0 = setup.build(cfg.sph.eta);
    let domain = FullDomain::of_store(setup.planes, &setup.count(), &p0);
    let count = domain.n_full();
    if let Some(&id) = cfg.output.history.ids.iter().find(|&&id| id as usize >= count) {
        return Err(RunError::HistoryId { id, count });
    }
    // The history's particles by their simulated ids (explicit ids are full ids).
    let every = cfg.output.history.every_steps;
    let selected = match &cfg.output.history.ids {
        ids if ids.is_empty() => history::select(&cfg.output.history, setup, &p0),
        ids => {
            ids.iter().map(|&id| domain.to_simulated(id)).collect::<Result<_, _>>().map_err(RunError::HistoryImage)?
        }
    };
    let lock = prepare_dir(cfg, opts)?;
    write_bodies(&opts.out, body_records(setup, domain.full_counts()))?;
    reporter.start(setup, &domain, &size);
    let history = if every > 0 {
        Some(
            HistoryWriter::create(&hist_path, selected, every, &domain)
                .map_err(|e| RunError::Snapshot(e.to_string()))?,
        )
    } else {
        None
    };
    let solver = Solver::from_setup(setup, &cfg.sph, Start::Initial(p0)).expect("the set-up's own particles");
    let file = File::create(&log_path).map_err(io(&log_path))?;
    let mut log = Log { w: BufWriter::new(file), path: log_path };
    writeln!(log.w, "{LOG_HEADER}").map_err(io(&log.path))?;
    log.row(0, solver.t, 0.0, &solver.diagnostics(), start.elapsed().as_secs_f64())?;
    write_snapshot(cfg, &opts.out, 0, (&solver, &domain), pending, true)?;
    Ok(Opened { _lock: lock, solver, domain, next_out: 1, log, history })
}

/// Runs `cfg` into `opts.out`, reporting to `reporter`: snapshots every
/// `output.snapshot_interval_us` (and at the end), one log row per step.
pub fn run(
    cfg: &Config,
    lib: &MaterialLibrary,
    opts: &RunOptions,
    reporter: &mut dyn Reporter,
) -> Result<RunSummary, RunError> {
    // Stored and compared with every material it uses written inline.
    let cfg = &cfg.self_contained(lib);
    let setup = Setup::from_config(cfg, lib).with_planes(cfg.planes()).map_err(RunError::Symmetry)?;
    let start = Instant::now();
    let every = cfg.output.history.every_steps;
    // The last snapshot written, until it is complete on disk.
    let mut pending = Pending::new();
    let Opened { _lock, mut solver, domain, mut next_out, mut log, mut history } = if opts.resume {
        open_resumed(cfg, lib, opts, &setup, reporter)?
    } else {
        open_fresh(cfg, opts, &setup, reporter, &mut pending, start)?
    };
    // A frame each time the step count reaches or passes a multiple of `every` since
    // `prev` (a two-level cycle advances it by 2 or 3); the first frame always.
    let history_frame = |solver: &Solver, prev: Option<u64>, history: &mut Option<HistoryWriter>| match history {
        Some(h) if prev.is_none_or(|p| solver.step / every > p / every) => {
            h.append(&solver.p, solver.step, solver.t).map_err(|e| RunError::Snapshot(e.to_string()))
        }
        _ => Ok(()),
    };
    if !opts.resume {
        history_frame(&solver, None, &mut history)?;
    }
    let first = solver.diagnostics();
    let step0 = solver.step;
    let interval = cfg.output.snapshot_interval_us * 1e-6;
    let t_end = end_time(&setup, opts);
    let n = solver.real_count();
    let mut last = first;
    let mut p_max = first.p_max;
    let loop_start = Instant::now();
    let mut steps_done = 0u64;
    // Times within a relative 1e-9 of the span count as reached, so round-off cannot
    // add a sliver of a step.
    let eps = 1e-9 * (setup.t_end - setup.t_start).abs();
    let mut wrote_last = true;
    let mut stopped = false;
    while solver.t < t_end - eps {
        let t_out = setup.t_start + next_out as f64 * interval;
        let prev = solver.step;
        let result = solver.advance(t_end.min(t_out) - solver.t);
        steps_done += 1;
        let dt = match result {
            Ok(dt) => dt,
            Err(e) => {
                log.flush()?;
                return Err(e.into());
            }
        };
        last = solver.diagnostics();
        p_max = p_max.max(last.p_max);
        log.row(solver.step, solver.t, dt, &last, start.elapsed().as_secs_f64())?;
        history_frame(&solver, Some(prev), &mut history)?;
        wrote_last = false;
        if solver.t >= t_out - eps {
            log.flush()?;
            if let Some(h) = &mut history {
                h.flush().map_err(|e| RunError::Snapshot(e.to_string()))?;
            }
            let restart = next_out.is_multiple_of(cfg.output.restart_every()) || solver.t >= t_end - eps;
            write_snapshot(cfg, &opts.out, next_out, (&solver, &domain), &mut pending, restart)?;
            next_out += 1;
            wrote_last = true;
        }
        let wall = loop_start.elapsed().as_secs_f64().max(1e-9);
        reporter.step(&Progress {
            step: solver.step,
            t: solver.t,
            t_span: (setup.t_start, t_end),
            dt,
            particle_steps_per_s: (steps_done * n as u64) as f64 / wall,
        });
        if STOP.load(Ordering::SeqCst) {
            stopped = true;
            break;
        }
    }
    if !wrote_last {
        // The end (or --until-us, or a signal) between two output times: keep a
        // resumable state.
        write_snapshot(cfg, &opts.out, next_out, (&solver, &domain), &mut pending, true)?;
    }
    finish_snapshot(&mut pending)?;
    log.flush()?;
    let wall_s = start.elapsed().as_secs_f64();
    Ok(RunSummary {
        particles: n,
        steps: solver.step,
        steps_run: solver.step - step0,
        wall_s,
        first,
        last,
        t: solver.t,
        p_max,
        stopped,
    })
}
