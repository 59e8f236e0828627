//! `ejecta inspect` and `ejecta track`: a snapshot's or history's header, statistics
//! or particles, and particles' time series.

use anyhow::{Context, Result, bail};
use ejecta::io::history::{self, History};
use ejecta::io::inspect as show;
use ejecta::io::snapshot::{self, Snapshot};
use std::io::Write;
use std::path::Path;

/// `inspect FILE`: the header (or `json`), the statistics, or the particles `ids`; for
/// a run directory, its state.
pub fn inspect(out: &mut impl Write, file: &Path, json: bool, stats: bool, ids: &[u32]) -> Result<()> {
    if file.is_dir() {
        if json || stats || !ids.is_empty() {
            bail!("{} is a run directory: --json, --stats and --ids are for one of its files", file.display());
        }
        return run_state(out, file);
    }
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

/// `inspect --verify FILE|RUN`: each snapshot's columns against their checksums, one line
/// per snapshot (per column for one file), the bytes read and the rate; an error when
/// any column is damaged.
pub fn verify(out: &mut impl Write, path: &Path) -> Result<()> {
    let files: Vec<std::path::PathBuf> = if path.is_dir() {
        let mut files: Vec<_> = snapshot::list_snapshots(path)?.into_iter().map(|(_, p)| p).collect();
        files.extend(Some(path.join(ejecta::run::RESTART_FILE)).filter(|p| p.exists()));
        files
    } else if show::is_history(path) {
        History::open(path)?;
        writeln!(out, "{}: header good; a history's frames carry no checksums", path.display())?;
        return Ok(());
    } else {
        vec![path.to_owned()]
    };
    let start = std::time::Instant::now();
    let (mut bytes, mut damaged) = (0u64, Vec::new());
    for file in &files {
        let s = match Snapshot::open(file) {
            Ok(s) => s,
            Err(e) => {
                writeln!(out, "{}: damaged: {e}", file.display())?;
                damaged.push(file.display().to_string());
                continue;
            }
        };
        let checks = s.verify();
        bytes += s.header.columns.iter().map(|c| c.len_bytes).sum::<u64>();
        let bad: Vec<&str> =
            checks.iter().filter(|(_, c)| matches!(c, snapshot::ColumnCheck::Damaged(_))).map(|(n, _)| *n).collect();
        if files.len() == 1 {
            for (name, check) in &checks {
                writeln!(out, "{name:<10} {}", show::check_word(check))?;
            }
        }
        let unchecked = checks.iter().all(|(_, c)| *c == snapshot::ColumnCheck::Unchecked);
        let state = match (bad.is_empty(), unchecked) {
            (true, true) => "format version 1: no column checksums".to_string(),
            (true, false) => format!("{} columns good", checks.len()),
            (false, _) => format!("damaged columns: {}", bad.join(", ")),
        };
        writeln!(out, "{}: {state}", file.display())?;
        if !bad.is_empty() {
            damaged.push(file.display().to_string());
        }
    }
    let secs = start.elapsed().as_secs_f64();
    writeln!(
        out,
        "verified {} files, {bytes} bytes in {secs:.2} s ({:.2} GB/s)",
        files.len(),
        bytes as f64 / secs.max(1e-9) / 1e9
    )?;
    if !damaged.is_empty() {
        bail!("{} of {} files damaged: {}", damaged.len(), files.len(), damaged.join(", "));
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

/// A run directory's bodies, snapshots (a damaged one named with its problem), log,
/// history and whether it reached its end.
fn run_state(out: &mut impl Write, dir: &Path) -> Result<()> {
    let config = dir.join("config.toml");
    if !config.is_file() {
        bail!("{}: not a run directory (no config.toml)", dir.display());
    }
    let text = std::fs::read_to_string(&config).with_context(|| config.display().to_string())?;
    let table: toml::Table = text.parse().with_context(|| config.display().to_string())?;
    let t_end_us = table.get("run").and_then(|r| r.get("t_end_us")).and_then(toml::Value::as_float);
    writeln!(out, "{}: ejecta run", dir.display())?;
    match ejecta::run::read_bodies(dir).map_err(anyhow::Error::msg)? {
        Some(bodies) => {
            for b in bodies {
                let (first, last) = (b.first_id, b.first_id + b.count.max(1) - 1);
                writeln!(out, "body {}: {}, {} particles, ids {first} to {last}", b.name, b.material, b.count)?;
            }
        }
        None => writeln!(out, "bodies: not recorded (a run older than bodies.toml)")?,
    }
    let planes = table.get("symmetry").and_then(|s| s.get("planes")).and_then(toml::Value::as_array);
    if let Some(planes) = planes.filter(|p| !p.is_empty()) {
        let names: Vec<String> = planes.iter().map(|p| p.to_string()).collect();
        writeln!(out, "mirror planes [{}]: the kept side simulated, the files hold the full domain", names.join(", "))?;
    }
    writeln!(out, "{:>8} {:>12} {:>8} {:>12}  state", "snapshot", "t_us", "step", "bytes")?;
    let mut last_good = None;
    for (k, path) in snapshot::list_snapshots(dir)? {
        let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        match Snapshot::open(&path) {
            Ok(s) => {
                let (t, step) = (s.header.time_s * 1e6, s.header.step);
                writeln!(out, "{k:>8} {t:>12.4} {step:>8} {bytes:>12}  complete")?;
                last_good = Some((k, t));
            }
            Err(e) => writeln!(out, "{k:>8} {:>12} {:>8} {bytes:>12}  damaged: {e}", "-", "-")?,
        }
    }
    let restart = dir.join(ejecta::run::RESTART_FILE);
    if restart.exists() {
        match Snapshot::open(&restart) {
            Ok(s) => writeln!(
                out,
                "restart.ejs: the full state at t = {:.4} us (step {})",
                s.header.time_s * 1e6,
                s.header.step
            )?,
            Err(e) => writeln!(out, "restart.ejs: damaged: {e}")?,
        }
    }
    let rows = std::fs::read_to_string(dir.join("log.csv")).map(|l| l.lines().count().saturating_sub(1)).unwrap_or(0);
    writeln!(out, "log.csv: {rows} rows")?;
    match History::open(&dir.join("history.ejh")) {
        Ok(h) => writeln!(out, "history.ejh: {} particles, {} frames", h.header.n_particles, h.n_frames())?,
        Err(_) if !dir.join("history.ejh").exists() => writeln!(out, "history.ejh: none")?,
        Err(e) => writeln!(out, "history.ejh: damaged: {e}")?,
    }
    // A run writing here holds the directory's lock: a shared lock is refused then.
    let lock = dir.join(ejecta::run::RUN_LOCK);
    let running =
        std::fs::File::open(&lock).is_ok_and(|f| matches!(f.try_lock_shared(), Err(std::fs::TryLockError::WouldBlock)));
    if running {
        let pid = std::fs::read_to_string(&lock).unwrap_or_default();
        writeln!(out, "running now (pid {})", pid.trim())?;
    }
    let state = match (last_good, t_end_us) {
        (Some((_, t)), Some(end)) if t >= end - 1e-6 => format!("finished at t = {t:.4} us"),
        (Some((k, t)), Some(end)) if running => format!("at t = {t:.4} us of {end} (snapshot {k})"),
        (Some((k, t)), Some(end)) => {
            format!("stopped at t = {t:.4} us of {end} (snapshot {k}): `ejecta run CONFIG --out DIR --resume` goes on")
        }
        (None, _) => "no complete snapshot: it cannot be resumed".to_string(),
        (Some((_, t)), None) => format!("last complete snapshot at t = {t:.4} us"),
    };
    writeln!(out, "{state}")?;
    writeln!(out, "disk: {} in all", ejecta::footprint::gb(ejecta::footprint::bytes_under(dir) as f64))?;
    Ok(())
}
