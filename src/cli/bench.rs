//! `ejecta bench`: whole-step throughput and memory of a config, `name=value` lines.

use anyhow::{Context, Result, bail};
use ejecta::config::Config;
use ejecta::io::snapshot::Snapshot;
use ejecta::physics::materials::MaterialLibrary;
use ejecta::setup::Setup;
use ejecta::solver::Planes;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The command's options.
pub struct Options {
    pub steps: u64,
    pub warmup: u64,
    pub json: bool,
    pub record: Option<PathBuf>,
    pub from: Option<PathBuf>,
    pub all_pairs: bool,
    pub planes: Vec<String>,
}

/// Benchmarks `cfg` (read from `config`) and prints the report.
pub fn bench(out: &mut impl Write, config: &Path, cfg: &Config, lib: &MaterialLibrary, o: Options) -> Result<()> {
    if o.steps == 0 {
        bail!("--steps must be at least 1");
    }
    let start = match &o.from {
        Some(path) => {
            let snap = Snapshot::open(path)?;
            let p = snap.to_particles().with_context(|| format!("{}", path.display()))?;
            Some((p, snap.header.time_s, snap.header.step))
        }
        None => None,
    };
    let planes = Planes::parse(&o.planes).map_err(|e| anyhow::anyhow!("--planes: {e}"))?;
    let setup = Setup::from_config(cfg, lib)
        .with_planes(planes)
        .map_err(|e| anyhow::anyhow!("--planes: {}: {e}", config.display()))?;
    let report =
        ejecta::bench::bench(cfg, &setup, o.warmup, o.steps, start, o.all_pairs).map_err(|e| match &o.from {
            Some(f) => anyhow::anyhow!("--from {}: {e}", f.display()),
            None => anyhow::anyhow!(e),
        })?;
    let lines = report.lines();
    if o.json {
        let body: Vec<String> = lines.iter().map(|(k, v)| format!("\"{k}\": {v}")).collect();
        writeln!(out, "{{{}}}", body.join(", "))?;
    } else {
        for (k, v) in lines {
            writeln!(out, "{k}={v}")?;
        }
    }
    if let Some(csv) = o.record {
        let png = ejecta::bench::record(&csv, &config.display().to_string(), &report)?;
        eprintln!("recorded in {}, plot {}", csv.display(), png.display());
    }
    Ok(())
}
