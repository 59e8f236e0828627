//! `ejecta inspect` and `ejecta track`: reading snapshots through the memory map.

use crate::io::history::History;
use crate::io::snapshot::{self, Snapshot, SnapshotError};
use crate::particles::Dtype;
use std::io::Write;
use std::path::Path;

/// `{name, dtype (numpy), components, offset, len_bytes}` of each column.
fn fields_json(columns: &[crate::io::snapshot::Column]) -> Vec<serde_json::Value> {
    columns
        .iter()
        .map(|c| {
            serde_json::json!({
                "name": c.name,
                "dtype": c.dtype.numpy(),
                "components": c.components,
                "offset": c.offset,
                "len_bytes": c.len_bytes,
                "crc32": c.crc32,
            })
        })
        .collect()
}

/// The header as JSON: keys `format_version`, `kind`, `n_particles`, `step`, `time_s`,
/// `header_len`, `planes` (the writer's mirror planes, bit 0 x = 0, bit 1 y = 0; the
/// rows are the full domain either way) and `fields` (`name`, `dtype` as numpy, `components`, `offset`,
/// `len_bytes`), enough for `numpy.memmap` or any other reader.
pub fn header_json(s: &Snapshot) -> serde_json::Value {
    let h = &s.header;
    serde_json::json!({
        "path": s.path.display().to_string(),
        "format_version": h.version,
        "kind": "snapshot",
        "n_particles": h.n_particles,
        "step": h.step,
        "time_s": h.time_s,
        "header_len": h.header_len,
        "planes": h.planes,
        "fields": fields_json(&h.columns),
    })
}

/// One word for a column's check: `good`, `unchecked` (format version 1) or `DAMAGED`.
pub fn check_word(c: &snapshot::ColumnCheck) -> &'static str {
    match c {
        snapshot::ColumnCheck::Good => "good",
        snapshot::ColumnCheck::Unchecked => "unchecked",
        snapshot::ColumnCheck::Damaged(_) => "DAMAGED",
    }
}

/// Human-readable header.
pub fn print_header(out: &mut impl Write, s: &Snapshot) -> std::io::Result<()> {
    let h = &s.header;
    writeln!(out, "{}: ejecta snapshot, format version {}", s.path.display(), h.version)?;
    writeln!(out, "step {}, t = {:.6} us, {} particles", h.step, h.time_s * 1e6, h.n_particles)?;
    if h.planes != 0 {
        let planes = crate::solver::Planes(h.planes).names();
        writeln!(out, "mirror planes {planes}: simulated on their kept side, the rows hold the full domain")?;
    }
    writeln!(out, "{:<10} {:<5} {:>12} {:>14} {:>10}", "field", "type", "offset", "bytes", "crc32")?;
    for c in &h.columns {
        let crc = c.crc32.map_or("-".to_string(), |v| format!("{v:08x}"));
        writeln!(out, "{:<10} {:<5} {:>12} {:>14} {crc:>10}", c.name, c.dtype.name(), c.offset, c.len_bytes)?;
    }
    Ok(())
}

/// Min / max / mean of every field per material (CSV).
pub fn print_stats(out: &mut impl Write, s: &Snapshot) -> Result<(), SnapshotError> {
    let mat = s.u8("mat")?;
    let n_mat = mat.iter().copied().max().map_or(0, |m| m as usize + 1);
    let w = |e: std::io::Error| SnapshotError::Io { path: s.path.clone(), source: e };
    writeln!(out, "field,mat,count,min,max,mean").map_err(w)?;
    for c in &s.header.columns {
        for m in 0..n_mat {
            let (mut lo, mut hi, mut sum, mut cnt) = (f64::MAX, f64::MIN, 0.0, 0u64);
            for k in (0..mat.len()).filter(|&k| mat[k] as usize == m) {
                let v = number(s, &c.name, c.dtype, k)?;
                lo = lo.min(v);
                hi = hi.max(v);
                sum += v;
                cnt += 1;
            }
            if cnt > 0 {
                writeln!(out, "{},{m},{cnt},{lo:e},{hi:e},{:e}", c.name, sum / cnt as f64).map_err(w)?;
            }
        }
    }
    Ok(())
}

/// Every field of the particles `ids` (CSV, one row per particle).
pub fn print_particles(out: &mut impl Write, s: &Snapshot, ids: &[u32]) -> Result<(), SnapshotError> {
    let w = |e: std::io::Error| SnapshotError::Io { path: s.path.clone(), source: e };
    let names: Vec<&str> = s.header.columns.iter().map(|c| c.name.as_str()).collect();
    writeln!(out, "{}", names.join(",")).map_err(w)?;
    for &id in ids {
        check_id(s, id)?;
        let row: Vec<String> = s
            .header
            .columns
            .iter()
            .map(|c| format_value(s, &c.name, c.dtype, id as usize))
            .collect::<Result<_, _>>()?;
        writeln!(out, "{}", row.join(",")).map_err(w)?;
    }
    Ok(())
}

fn check_id(s: &Snapshot, id: u32) -> Result<(), SnapshotError> {
    if id as u64 >= s.header.n_particles {
        return Err(SnapshotError::Field {
            path: s.path.clone(),
            problem: format!("no particle id {id} (ids are 0..{})", s.header.n_particles),
        });
    }
    Ok(())
}

/// Value `k` of a column as `f64`, from the verified column (statistics read them all).
fn number(s: &Snapshot, name: &str, dtype: Dtype, k: usize) -> Result<f64, SnapshotError> {
    Ok(match dtype {
        Dtype::F32 => s.f32(name)?[k] as f64,
        Dtype::U32 => s.u32(name)?[k] as f64,
        Dtype::U8 => s.u8(name)?[k] as f64,
    })
}

/// Value `k` of a column, a point read (see [`Snapshot::points`]).
fn format_value(s: &Snapshot, name: &str, dtype: Dtype, k: usize) -> Result<String, SnapshotError> {
    Ok(match dtype {
        Dtype::F32 => format!("{:e}", s.points::<f32>(name, dtype)?[k]),
        Dtype::U32 => s.points::<u32>(name, dtype)?[k].to_string(),
        Dtype::U8 => s.points::<u8>(name, dtype)?[k].to_string(),
    })
}

/// `t_us,snapshot,id,<fields>` for each particle in every snapshot of `run`, reading
/// only the mapped pages that hold the values asked for.
pub fn track(out: &mut impl Write, run: &Path, ids: &[u32], fields: &[String]) -> Result<usize, SnapshotError> {
    let snaps = snapshot::list_snapshots(run)?;
    if snaps.is_empty() {
        return Err(SnapshotError::Format { path: run.join("snapshots"), problem: "no snapshots".into() });
    }
    let w = |e: std::io::Error| SnapshotError::Io { path: run.to_owned(), source: e };
    // A bad id or field is refused before any line goes out.
    let first = Snapshot::open(&snaps[0].1)?;
    ids.iter().try_for_each(|&id| check_id(&first, id))?;
    fields.iter().try_for_each(|f| first.column(f).map(|_| ()))?;
    writeln!(out, "t_us,snapshot,id,{}", fields.join(",")).map_err(w)?;
    for (k, path) in &snaps {
        let s = Snapshot::open(path)?;
        let cols: Vec<(String, Dtype)> =
            fields.iter().map(|f| s.column(f).map(|c| (c.name.clone(), c.dtype))).collect::<Result<_, _>>()?;
        for &id in ids {
            check_id(&s, id)?;
            let vals: Vec<String> =
                cols.iter().map(|(n, d)| format_value(&s, n, *d, id as usize)).collect::<Result<_, _>>()?;
            writeln!(out, "{:.6},{k},{id},{}", s.header.time_s * 1e6, vals.join(",")).map_err(w)?;
        }
    }
    Ok(snaps.len())
}

/// Whether `path` starts with the history magic (anything else is read as a snapshot,
/// whose reader reports a bad magic).
pub fn is_history(path: &Path) -> bool {
    use std::io::Read;
    let mut m = [0u8; 8];
    std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut m)).is_ok() && &m == crate::io::history::MAGIC
}

/// A history header as JSON: as for snapshots, with `kind = "history"`, the ids'
/// offset, the first frame's offset, `frame_bytes` and `n_frames`; field offsets are
/// relative to the start of a frame (whose first 16 bytes are `step: u64, time_s: f64`).
pub fn history_json(h: &History) -> serde_json::Value {
    serde_json::json!({
        "path": h.path.display().to_string(),
        "format_version": h.header.version,
        "kind": "history",
        "n_particles": h.header.n_particles,
        "every_steps": h.header.step,
        "step": h.n_frames().checked_sub(1).map(|k| h.frame_time(k).0),
        "time_s": h.n_frames().checked_sub(1).map(|k| h.frame_time(k).1),
        "ids_offset": h.ids_offset(),
        "frames_offset": h.frames_at,
        "frame_bytes": h.frame_bytes,
        "n_frames": h.n_frames(),
        "ids": h.ids(),
        "fields": fields_json(&h.header.columns),
    })
}

/// Human-readable history header.
pub fn print_history(out: &mut impl Write, h: &History) -> std::io::Result<()> {
    writeln!(out, "{}: ejecta history, format version {}", h.path.display(), h.header.version)?;
    writeln!(
        out,
        "{} particles, a frame every {} steps, {} complete frames of {} bytes from offset {}",
        h.header.n_particles,
        h.header.step,
        h.n_frames(),
        h.frame_bytes,
        h.frames_at
    )?;
    if let Some(k) = h.n_frames().checked_sub(1) {
        let (step, t) = h.frame_time(k);
        writeln!(out, "last frame: step {step}, t = {:.6} us", t * 1e6)?;
    }
    writeln!(out, "fields: {}", h.header.columns.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", "))
}

/// `t_us,step,id,<fields>` for particles of a history, every frame.
pub fn track_history(out: &mut impl Write, h: &History, ids: &[u32], fields: &[String]) -> Result<(), SnapshotError> {
    let w = |e: std::io::Error| SnapshotError::Io { path: h.path.clone(), source: e };
    let idx: Vec<usize> = ids.iter().map(|&id| h.index_of(id)).collect::<Result<_, _>>()?;
    if let Some(f) = fields.iter().find(|f| !crate::io::history::FIELDS.contains(&f.as_str())) {
        return Err(SnapshotError::Field {
            path: h.path.clone(),
            problem: format!("no field '{f}' in the history (fields: {})", crate::io::history::FIELDS.join(", ")),
        });
    }
    writeln!(out, "t_us,step,id,{}", fields.join(",")).map_err(w)?;
    for k in 0..h.n_frames() {
        let (step, t) = h.frame_time(k);
        let cols: Vec<&[f32]> = fields.iter().map(|f| h.values(k, f)).collect::<Result<_, _>>()?;
        for (&id, &i) in ids.iter().zip(&idx) {
            let vals: Vec<String> = cols.iter().map(|c| format!("{:e}", c[i])).collect();
            writeln!(out, "{:.6},{step},{id},{}", t * 1e6, vals.join(",")).map_err(w)?;
        }
    }
    Ok(())
}
