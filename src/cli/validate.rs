//! `ejecta validate`: runs or reads the verification cases and prints their figures.

use super::csv;
use anyhow::{Result, bail};
use ejecta::analysis::resolution::{findings_report, resolution_report};
use ejecta::analysis::symmetry::symmetry_report;
use ejecta::validate::{self, contact};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The repository's report directory.
const REPORTS: &str = "docs/validation";

/// Where the reports go: `out`, or the repository's `docs/validation` when run from
/// the repository; elsewhere `--out` is asked for rather than a `docs/` made wherever
/// the command runs.
pub fn report_dir(out: Option<PathBuf>) -> Result<PathBuf> {
    match out {
        Some(dir) => Ok(dir),
        None if Path::new(REPORTS).is_dir() => Ok(PathBuf::from(REPORTS)),
        None => bail!(
            "give --out DIR for the reports (there is no {REPORTS}/ here: run from the repository for its reports)"
        ),
    }
}

/// The case `case` (or `all` of the simulated ones) with its report under `dir`.
pub fn validate(out: &mut impl Write, case: &str, quick: bool, dir: &Path, runs: &[PathBuf], t_us: f64) -> Result<()> {
    let wrote = |path: PathBuf| eprintln!("wrote {}", path.display());
    match case {
        "resolution" => {
            let (path, figs) = resolution_report(dir, runs, t_us)?;
            csv::write(out, &figs)?;
            wrote(path);
            return Ok(());
        }
        "symmetry" => {
            let (path, pairs) = symmetry_report(dir, runs)?;
            csv::write(out, &pairs)?;
            wrote(path);
            return Ok(());
        }
        "findings" => {
            let [oblique, vertical] = runs else {
                bail!(
                    "findings needs --runs OBLIQUE,VERTICAL (two finished impact runs), got {} directories",
                    runs.len()
                );
            };
            let (path, f) = findings_report(dir, oblique, vertical)?;
            csv::write(out, [&f])?;
            wrote(path);
            return Ok(());
        }
        _ => {}
    }
    let all = case == "all";
    if all || case == "planar" {
        let (path, results) = validate::planar_report(dir, quick)?;
        csv::write(out, &results)?;
        wrote(path);
    }
    if all || case == "contact" {
        let (path, results) = contact::contact_report(dir, quick)?;
        csv::write(out, &results)?;
        wrote(path);
    }
    if all || case == "sedov" {
        let (path, runs) = validate::sedov_report(dir, quick)?;
        csv::write(out, runs.iter().flat_map(|r| r.points.iter().map(move |p| (p, r))))?;
        wrote(path);
    }
    if all || case == "noh" {
        let (path, runs) = validate::noh::noh_report(dir, quick)?;
        csv::write(out, runs.iter().flat_map(|r| r.points.iter().map(move |p| (p, r))))?;
        wrote(path);
    }
    Ok(())
}
