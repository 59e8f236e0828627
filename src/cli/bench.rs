//! `ejecta bench`: whole-step throughput and memory of a config, `name=value` lines.

use anyhow::{Result, bail};
use ejecta::config::Config;
use ejecta::io::full_domain::FullDomain;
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
    // The config's [symmetry] planes unless --planes names others.
    let (planes, key) = match o.planes.as_slice() {
        [] => (cfg.planes(), "[symmetry] planes"),
        names => (Planes::parse(names).map_err(|e| anyhow::anyhow!("--planes: {e}"))?, "--planes"),
    };
    let setup = Setup::from_config(cfg, lib)
        .with_planes(planes)
        .map_err(|e| anyhow::anyhow!("{key}: {}: {e}", config.display()))?;
    // Refused before a large state is read from --from.
    let tmp = ejecta::bench::snapshot_room(&setup)?;
    let start = match &o.from {
        Some(path) => {
            let snap = Snapshot::open(path)?;
            // A snapshot holds the full domain: the simulated side is each body's first rows.
            let (_, p) = FullDomain::read_simulated(&snap, planes, &setup.count())
                .map_err(|e| anyhow::anyhow!("--from {}: {e}", path.display()))?;
            Some((p, snap.header.time_s, snap.header.step))
        }
        None => None,
    };
    let report =
        ejecta::bench::bench(cfg, &setup, o.warmup, o.steps, start, o.all_pairs, &tmp).map_err(|e| {
            match (&e, &o.from) {
                (ejecta::bench::BenchError::Start(_), Some(f)) => anyhow::anyhow!("--from {}: {e}", f.display()),
                _ => anyhow::anyhow!(e),
            }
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
