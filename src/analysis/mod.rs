//! The paper's analysis (docs/physics.md section 5; Okamoto et al. 2020 sections 2.3, 3-4
//! and Texts S2-S6) on a run's memory-mapped snapshots: projected images and apparent
//! edges ([`image`]), survey-line edge velocities ([`edges`]), ejection velocities,
//! angles, cumulative masses and peak pressures ([`velocities`]); figures in [`plot`].

pub mod edges;
pub mod image;
pub mod plot;
pub mod report;
pub mod resolution;
pub mod surface;
pub mod symmetry;
pub mod velocities;

use crate::config::Config;
use crate::io::snapshot::{self, Snapshot};
use crate::physics::materials::MaterialLibrary;
use crate::run::{BodyRecord, body_records, read_bodies};
use crate::setup::Setup;
use std::path::{Path, PathBuf};

/// What stops an analysis.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// The run directory or one of its files is unusable.
    #[error("{0}")]
    Run(String),
    /// A snapshot problem.
    #[error(transparent)]
    Snapshot(#[from] crate::io::snapshot::SnapshotError),
    /// Nothing to analyse (an empty selection, no ejecta, no edge).
    #[error("{0}")]
    Empty(String),
    /// An output file could not be written.
    #[error("{path}: {message}")]
    Output {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// A run opened for analysis.
pub struct Run {
    /// The run directory.
    pub dir: PathBuf,
    /// Its resolved config.
    pub cfg: Config,
    /// Its setup (bodies, materials, spacing), resolved from the config; its
    /// particles are not built.
    pub setup: Setup,
    /// Its bodies with their id ranges (`RUN/bodies.toml`).
    pub bodies: Vec<BodyRecord>,
    /// `(index, path, time_s)` of every snapshot that opens.
    pub snapshots: Vec<(usize, PathBuf, f64)>,
    /// `(path, why)` of the snapshots that do not.
    pub damaged: Vec<(PathBuf, String)>,
}

impl Run {
    /// Opens `dir` (needs `config.toml` and snapshots).
    pub fn open(dir: &Path, lib: &MaterialLibrary) -> Result<Run, AnalysisError> {
        if !dir.is_dir() {
            return Err(AnalysisError::Run(format!("{}: no such run directory", dir.display())));
        }
        let (cfg, lib) = Config::load(&dir.join("config.toml"), lib).map_err(|e| AnalysisError::Run(e.to_string()))?;
        let setup = Setup::from_config(&cfg, &lib);
        // A run directory without the record (written before it existed) has its
        // bodies counted on the lattice instead.
        let bodies = match read_bodies(dir).map_err(AnalysisError::Run)? {
            Some(b) => b,
            None => body_records(&setup, &setup.count()),
        };
        let (good, damaged) = snapshot::open_all(dir)?;
        let snapshots: Vec<(usize, PathBuf, f64)> =
            good.into_iter().map(|(k, s)| (k, s.path.clone(), s.header.time_s)).collect();
        if snapshots.is_empty() {
            return Err(AnalysisError::Run(format!("{}: the run has no snapshots", dir.display())));
        }
        Ok(Run { dir: dir.to_owned(), cfg, setup, bodies, snapshots, damaged })
    }

    /// The snapshot at `t_us` (within 1 ns); the error lists the times that exist.
    pub fn at(&self, t_us: f64) -> Result<Snapshot, AnalysisError> {
        match self.snapshots.iter().find(|s| (s.2 * 1e6 - t_us).abs() < 1e-3) {
            Some(s) => Ok(Snapshot::open(&s.1)?),
            None => {
                let times: Vec<f64> = self.snapshots.iter().map(|s| s.2 * 1e6).collect();
                let why = snapshot::no_snapshot_at(t_us, &times, &self.damaged);
                Err(AnalysisError::Run(format!("{}: {why}", self.dir.display())))
            }
        }
    }

    /// The last snapshot.
    pub fn last(&self) -> Result<Snapshot, AnalysisError> {
        Ok(Snapshot::open(&self.snapshots.last().expect("non-empty").1)?)
    }

    /// Impact speed (m/s); an error for runs without an `[impact]`.
    pub fn impact_speed(&self) -> Result<f64, AnalysisError> {
        self.setup
            .impact_speed
            .ok_or_else(|| AnalysisError::Run(format!("{}: not an [impact] run (no impact speed)", self.dir.display())))
    }

    /// Number of projectile particles (ids `0..n`) for an impact run.
    pub fn n_projectile(&self) -> usize {
        if self.setup.impact_speed.is_some() { self.bodies[0].count as usize } else { 0 }
    }

    /// `RUN/analysis/`, created.
    pub fn out_dir(&self) -> Result<PathBuf, AnalysisError> {
        let d = self.dir.join("analysis");
        std::fs::create_dir_all(&d).map_err(|e| AnalysisError::Output { path: d.clone(), message: e.to_string() })?;
        Ok(d)
    }
}

/// Largest value and the `q`-quantile of `v` (zeros when empty).
pub fn top_and_quantile(mut v: Vec<f32>, q: f64) -> (f64, f64) {
    v.sort_by(f32::total_cmp);
    match v.last() {
        Some(&top) => (top as f64, v[((v.len() - 1) as f64 * q) as usize] as f64),
        None => (0.0, 0.0),
    }
}

/// Writes a text file, naming it on failure.
pub fn write_text(path: &Path, text: &str) -> Result<(), AnalysisError> {
    std::fs::write(path, text).map_err(|e| AnalysisError::Output { path: path.to_owned(), message: e.to_string() })
}
