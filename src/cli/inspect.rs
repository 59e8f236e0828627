//! `ejecta inspect` and `ejecta track`: a snapshot's or history's header, statistics
//! or particles, and particles' time series.

use anyhow::{Result, bail};
use ejecta::io::history::{self, History};
use ejecta::io::inspect as show;
use ejecta::io::snapshot::Snapshot;
use std::io::Write;
use std::path::Path;

/// `inspect FILE`: the header (or `json`), the statistics, or the particles `ids`.
pub fn inspect(out: &mut impl Write, file: &Path, json: bool, stats: bool, ids: &[u32]) -> Result<()> {
    if show::is_history(file) {
        let h = History::open(file)?;
        if json {
            writeln!(out, "{}", serde_json::to_string_pretty(&show::history_json(&h))?)?;
        } else if stats {
            bail!("{}: --stats is for snapshots; a history has per-frame values (use track --history)", file.display());
        } else if !ids.is_empty() {
            let fields: Vec<String> = history::FIELDS.iter().map(|s| s.to_string()).collect();
            show::track_history(out, &h, ids, &fields)?;
        } else {
            show::print_history(out, &h)?;
        }
        return Ok(());
    }
    let snap = Snapshot::open(file)?;
    if json {
        writeln!(out, "{}", serde_json::to_string_pretty(&show::header_json(&snap))?)?;
    } else if stats {
        show::print_stats(out, &snap)?;
    } else if !ids.is_empty() {
        show::print_particles(out, &snap, ids)?;
    } else {
        show::print_header(out, &snap)?;
    }
    Ok(())
}

/// `track RUN`: the `fields` of the particles `ids` across the snapshots, or every
/// frame of the history.
pub fn track(out: &mut impl Write, run: &Path, ids: &[u32], fields: &[String], from_history: bool) -> Result<()> {
    if from_history {
        show::track_history(out, &History::open(&run.join("history.ejh"))?, ids, fields)?;
    } else {
        show::track(out, run, ids, fields)?;
    }
    Ok(())
}
