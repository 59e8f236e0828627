//! The peak pressure along the target's surface: for the target particles of the two
//! lattice planes under the flat face, on the line through the impact point in the
//! trajectory's plane (`y = 0`), the highest `p_peak` per lattice spacing of distance
//! downrange (radially from the impact point when the impact is vertical). It shows
//! where on the surface the contact's highest pressures arise and how they move with
//! the lattice (docs/validation/contact-impacts.md).

use super::plot::{self, Series, Style};
use super::{AnalysisError, Run, write_text};
use crate::io::snapshot::Snapshot;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::PathBuf;

/// The planes measured: the target's top lattice plane (`a/4` below its flat face) and
/// the one below it.
const PLANES: usize = 2;

/// A target particle of the measured line: its plane and its distance bin.
#[derive(Clone, Copy)]
struct Site {
    plane: usize,
    bin: usize,
}

/// The line's particles in the run's first snapshot, which must precede the contact so
/// that the positions are the lattice's. Returns the sites by id and the bin count:
/// bin `k + n` (`k = -n..=n`, `n a` the target's radius) holds the top plane's site at
/// `s = k a` and the second plane's at `(k + 1/2) a`, the line's sites of each plane
/// lying one spacing `a` apart.
fn line_sites(run: &Run, first: &Snapshot) -> Result<(HashMap<u32, Site>, usize), AnalysisError> {
    let dir = run.setup.impact_direction.ok_or_else(|| {
        AnalysisError::Run(format!("{}: not an [impact] run (no impact direction)", run.dir.display()))
    })?;
    if first.header.time_s > 0.0 {
        return Err(AnalysisError::Run(format!(
            "{}: the surface profile needs a snapshot from before the contact (t <= 0) for the lattice positions; \
             the first is at {:.3} us",
            run.dir.display(),
            first.header.time_s * 1e6
        )));
    }
    let a = run.setup.spacing as f32;
    let target = &run.bodies[1];
    let ids = target.first_id as u32..(target.first_id + target.count) as u32;
    // The target's lattice origin is a site of its top plane.
    let (top, n) = (run.setup.bodies[1].origin.z as f32, (run.setup.bodies[1].radius / run.setup.spacing).ceil());
    let (x, y, z, id) = (first.f32("x")?, first.f32("y")?, first.f32("z")?, first.u32("id")?);
    // Downrange is the trajectory's horizontal direction; a vertical impact has none.
    let downrange = if dir.x == 0.0 { 0.0 } else { dir.x.signum() as f32 };
    let mut sites = HashMap::new();
    for k in 0..id.len() {
        let depth = (top - z[k]) / (0.5 * a);
        let plane = depth.round();
        if !ids.contains(&id[k]) || y[k].abs() > 0.125 * a || (depth - plane).abs() > 0.25 || plane < 0.0 {
            continue;
        }
        let s = if downrange == 0.0 { x[k].abs() } else { x[k] * downrange };
        let bin = (s / a + 0.25).floor() as f64 + n;
        if (plane as usize) < PLANES && (0.0..=2.0 * n).contains(&bin) {
            sites.insert(id[k], Site { plane: plane as usize, bin: bin as usize });
        }
    }
    if sites.is_empty() {
        return Err(AnalysisError::Empty(format!(
            "{}: no target particle on the surface line in the first snapshot",
            run.dir.display()
        )));
    }
    Ok((sites, 2 * n as usize + 1))
}

/// `surface_peak.csv` and `.png`: at the last snapshot, the highest `p_peak` of each
/// plane's particles per bin of distance from the impact point (downrange positive).
pub fn surface_peak(run: &Run) -> Result<Vec<PathBuf>, AnalysisError> {
    let first = Snapshot::open(&run.snapshots[0].1)?;
    let (sites, nb) = line_sites(run, &first)?;
    let last = run.last()?;
    let (id, peak) = (last.u32("id")?, last.f32("p_peak")?);
    let mut top = vec![[0.0f64; PLANES]; nb];
    for (k, i) in id.iter().enumerate() {
        if let Some(s) = sites.get(i) {
            top[s.bin][s.plane] = top[s.bin][s.plane].max(peak[k] as f64 / 1e9);
        }
    }
    let a_mm = run.setup.spacing * 1e3;
    let t_us = last.header.time_s * 1e6;
    let s_mm = |b: usize| (b as f64 - (nb / 2) as f64) * a_mm;
    // The bins the contact's pressure has reached.
    let hit = |b: &[f64; PLANES]| b.iter().any(|&p| p > 0.0);
    let reached = match (top.iter().position(hit), top.iter().rposition(hit)) {
        (Some(lo), Some(hi)) => lo..hi + 1,
        _ => 0..0,
    };
    let mut csv = String::from("s_mm,top_plane_p_peak_gpa,second_plane_p_peak_gpa\n");
    for b in reached.clone() {
        let _ = writeln!(csv, "{:.4},{:.5},{:.5}", s_mm(b), top[b][0], top[b][1]);
    }
    let dir = run.out_dir()?;
    let files = vec![dir.join("surface_peak.csv"), dir.join("surface_peak.png")];
    write_text(&files[0], &csv)?;
    let series: Vec<Series> = ["top plane", "second plane"]
        .iter()
        .enumerate()
        .map(|(j, label)| Series {
            label: label.to_string(),
            points: reached.clone().map(|b| (s_mm(b), top[b][j])).collect(),
            style: Style::Line,
            color: j,
        })
        .collect();
    plot::xy(
        &files[1],
        &format!("Peak pressure along the target's surface by {t_us:.2} us"),
        "distance from the impact point, downrange positive (mm)",
        "p_peak (GPa)",
        &series,
    )?;
    Ok(files)
}
