//! The `ejecta analyze` subcommands: each reads a run through the memory-mapped
//! snapshots and writes CSV tables and PNG figures under `RUN/analysis/`.

use super::edges::{edge_distance, weighted_fit};
use super::image::{Edge, Fov, binarize, edge_from_binary, ncc, overlay, project};
use super::plot::{self, Series, Style};
use super::velocities::{component, cumulative_mass, direction_deg, hugoniot_lines};
use super::{AnalysisError, Run, write_text};
use crate::snapshot::Snapshot;
use ::image::{GrayImage, ImageBuffer, Luma};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn save_gray(img: &GrayImage, path: &Path) -> Result<(), AnalysisError> {
    img.save(path).map_err(|e| AnalysisError::Output { path: path.to_owned(), message: e.to_string() })
}

fn tag(t_us: f64) -> String {
    format!("t{:.2}us", t_us)
}

/// The edge of a snapshot's projected image.
pub fn snapshot_edge(s: &Snapshot, fov: &Fov, gamma: u32) -> Result<(Vec<u32>, Edge), AnalysisError> {
    let counts = project(s.f32("x")?, s.f32("z")?, fov);
    let edge = edge_from_binary(binarize(&counts, fov.nx, fov.nz, gamma));
    Ok((counts, edge))
}

/// `analyze image`: counts (16-bit PNG and CSV), binary, closed-and-opened and edge PNGs.
pub fn image(run: &Run, t_us: f64, fov: &Fov, gamma: u32) -> Result<Vec<PathBuf>, AnalysisError> {
    let s = run.at(t_us)?;
    let (counts, edge) = snapshot_edge(&s, fov, gamma)?;
    let out = run.out_dir()?;
    let t = tag(t_us);
    let mut files = Vec::new();
    let c16: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_fn(fov.nx, fov.nz, |c, r| Luma([counts[(r * fov.nx + c) as usize].min(65535) as u16]));
    let p = out.join(format!("image_{t}_counts.png"));
    c16.save(&p).map_err(|e| AnalysisError::Output { path: p.clone(), message: e.to_string() })?;
    files.push(p);
    let mut csv = String::from("column,row,x_mm,z_mm,count\n");
    for r in 0..fov.nz {
        for c in 0..fov.nx {
            let n = counts[(r * fov.nx + c) as usize];
            if n > 0 {
                let (x, z) = fov.centre(c as f64, r as f64);
                let _ = writeln!(csv, "{c},{r},{:.4},{:.4},{n}", x * 1e3, z * 1e3);
            }
        }
    }
    let p = out.join(format!("image_{t}_counts.csv"));
    write_text(&p, &csv)?;
    files.push(p);
    for (name, img) in [("binary", &edge.binary), ("processed", &edge.processed), ("block", &edge.block)] {
        let p = out.join(format!("image_{t}_{name}.png"));
        save_gray(img, &p)?;
        files.push(p);
    }
    let scale = (gamma * 4).max(8);
    let p = out.join(format!("image_{t}_edge.png"));
    overlay(&counts, fov.nx, fov.nz, scale, &edge)
        .save(&p)
        .map_err(|e| AnalysisError::Output { path: p.clone(), message: e.to_string() })?;
    files.push(p);
    if edge.contour.is_empty() {
        return Err(AnalysisError::Empty(format!(
            "no pixel of the image at t = {t_us} us exceeds Gamma = {gamma} (images written to {})",
            out.display()
        )));
    }
    Ok(files)
}

/// One survey line's measurements and fit.
#[derive(Clone, Debug)]
pub struct LineResult {
    /// Angle from the surface (degrees).
    pub angle: f64,
    /// `(t_s, distance_m, sigma_m)` per frame with a crossing.
    pub points: Vec<(f64, f64, f64)>,
    /// Fitted velocity.
    pub fit: Option<super::edges::Fit>,
}

/// Survey-line distances and velocities over frames `(t_s, edge)`.
pub fn survey(frames: &[(f64, Edge)], fov: &Fov, angles: &[f64]) -> Vec<LineResult> {
    angles
        .iter()
        .map(|&a| {
            let points: Vec<(f64, f64, f64)> =
                frames.iter().filter_map(|(t, e)| edge_distance(e, fov, a).map(|(d, s)| (*t, d, s))).collect();
            let (t, d, s): (Vec<f64>, Vec<f64>, Vec<f64>) = (
                points.iter().map(|p| p.0).collect(),
                points.iter().map(|p| p.1).collect(),
                points.iter().map(|p| p.2).collect(),
            );
            let fit = if points.len() >= 2 { weighted_fit(&t, &d, &s) } else { None };
            LineResult { angle: a, points, fit }
        })
        .collect()
}

/// Writes `edges_distance.csv`, `edge_velocities.csv` and their plots with `prefix`.
pub fn write_survey(out: &Path, prefix: &str, lines: &[LineResult]) -> Result<Vec<PathBuf>, AnalysisError> {
    let mut dist = String::from("angle_deg,t_us,distance_mm,uncertainty_mm\n");
    let mut vel = String::from("angle_deg,v_km_s,v_err_km_s,frames\n");
    let mut series = Vec::new();
    let mut vpts = Vec::new();
    for (k, l) in lines.iter().enumerate() {
        for &(t, d, s) in &l.points {
            let _ = writeln!(dist, "{},{:.4},{:.4},{:.4}", l.angle, t * 1e6, d * 1e3, s * 1e3);
        }
        series.push(Series {
            label: format!("{} deg", l.angle),
            points: l.points.iter().map(|p| (p.0 * 1e6, p.1 * 1e3)).collect(),
            style: Style::Points,
            color: k,
        });
        if let Some(f) = l.fit {
            let _ = writeln!(vel, "{},{:.5},{:.5},{}", l.angle, f.slope / 1e3, f.slope_err / 1e3, f.n);
            let ts: Vec<f64> = l.points.iter().map(|p| p.0).collect();
            let (t0, t1) = (ts[0], ts[ts.len() - 1]);
            series.push(Series {
                label: format!("fit {} deg: {:.2} km/s", l.angle, f.slope / 1e3),
                points: vec![
                    (t0 * 1e6, (f.intercept + f.slope * t0) * 1e3),
                    (t1 * 1e6, (f.intercept + f.slope * t1) * 1e3),
                ],
                style: Style::Dashed,
                color: k,
            });
            vpts.push((l.angle, f.slope / 1e3, f.slope_err / 1e3));
        } else {
            let _ = writeln!(vel, "{},,,{}", l.angle, l.points.len());
        }
    }
    let files = [
        out.join(format!("{prefix}edges_distance.csv")),
        out.join(format!("{prefix}edge_velocities.csv")),
        out.join(format!("{prefix}edges_distance.png")),
        out.join(format!("{prefix}edge_velocities.png")),
    ];
    write_text(&files[0], &dist)?;
    write_text(&files[1], &vel)?;
    plot::xy(&files[2], "Apparent edge along survey lines", "t (us)", "distance from impact point (mm)", &series)?;
    let mut vseries = vec![Series {
        label: "edge velocity".into(),
        points: vpts.iter().map(|p| (p.0, p.1)).collect(),
        style: Style::Points,
        color: 0,
    }];
    for (k, &(a, v, e)) in vpts.iter().enumerate() {
        vseries.push(Series {
            label: if k == 0 { "+-1 standard error".into() } else { String::new() },
            points: vec![(a, v - e), (a, v + e)],
            style: Style::Line,
            color: 1,
        });
    }
    plot::xy(
        &files[3],
        "Edge velocity per survey line",
        "angle from the surface, from -X (deg)",
        "velocity (km/s)",
        &vseries,
    )?;
    Ok(files.to_vec())
}

/// `analyze edges` on a run's snapshots.
pub fn edges(
    run: &Run,
    angles: &[f64],
    t_us: &[f64],
    fov: &Fov,
    gamma: u32,
) -> Result<(Vec<PathBuf>, Vec<LineResult>), AnalysisError> {
    if t_us.len() < 2 {
        return Err(AnalysisError::Empty("edges needs at least two times (--t-us); the paper fits five".into()));
    }
    let mut frames = Vec::new();
    for &t in t_us {
        let s = run.at(t)?;
        frames.push((s.header.time_s, snapshot_edge(&s, fov, gamma)?.1));
    }
    let lines = survey(&frames, fov, angles);
    Ok((write_survey(&run.out_dir()?, "", &lines)?, lines))
}

/// Binary image of a PNG (grey > 127 is white), for `ncc`.
pub fn load_binary(path: &Path) -> Result<GrayImage, AnalysisError> {
    let img = ::image::open(path).map_err(|e| AnalysisError::Run(format!("{}: {e}", path.display())))?.to_luma8();
    Ok(GrayImage::from_fn(img.width(), img.height(), |c, r| Luma([if img.get_pixel(c, r)[0] > 127 { 255 } else { 0 }])))
}

/// `analyze ncc` of two binary images.
pub fn ncc_of(a: &GrayImage, b: &GrayImage, what: &str) -> Result<f64, AnalysisError> {
    if a.dimensions() != b.dimensions() {
        return Err(AnalysisError::Run(format!("{what}: sizes differ ({:?} vs {:?})", a.dimensions(), b.dimensions())));
    }
    ncc(a, b).ok_or_else(|| AnalysisError::Empty(format!("{what}: an image has no white pixel")))
}

/// `analyze velocities`: the edge particles at `t_us` with `v_ej/v_i`, `theta`, `phi`,
/// material, component and initial position, and the cumulative ejecta mass at the end.
pub fn velocities(run: &Run, t_us: f64, fov: &Fov, gamma: u32, v_min: f64) -> Result<Vec<PathBuf>, AnalysisError> {
    let vi = run.impact_speed()?;
    let out = run.out_dir()?;
    let s = run.at(t_us)?;
    let s0 = Snapshot::open(&run.snapshots[0].1)?;
    let (_, edge) = snapshot_edge(&s, fov, gamma)?;
    let on: std::collections::HashSet<(u32, u32)> = edge.contour.iter().copied().collect();
    let (x, y, z) = (s.f32("x")?, s.f32("y")?, s.f32("z")?);
    let (vx, vy, vz) = (s.f32("vx")?, s.f32("vy")?, s.f32("vz")?);
    let (x0, z0) = (s0.f32("x")?, s0.f32("z")?);
    let n_proj = run.n_projectile();
    let mut csv = String::from("id,material,component,x_mm,y_mm,z_mm,v_ej_over_vi,theta_deg,phi_deg,x0_mm,z0_mm\n");
    let (mut xz, mut xy, mut angles) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..x.len() {
        let Some(px) = fov.pixel(x[k] as f64, z[k] as f64) else { continue };
        if !on.contains(&px) {
            continue;
        }
        let v = ((vx[k] as f64).powi(2) + (vy[k] as f64).powi(2) + (vz[k] as f64).powi(2)).sqrt();
        let (th, ph) = direction_deg(vx[k] as f64, vy[k] as f64, vz[k] as f64);
        let mat = if k < n_proj { "projectile" } else { "target" };
        let _ = writeln!(
            csv,
            "{k},{mat},{},{:.4},{:.4},{:.4},{:.4},{:.2},{:.2},{:.4},{:.4}",
            component(x[k] as f64),
            x[k] * 1e3,
            y[k] * 1e3,
            z[k] * 1e3,
            v / vi,
            th,
            ph,
            x0[k] * 1e3,
            z0[k] * 1e3
        );
        xz.push((x[k] as f64 * 1e3, z[k] as f64 * 1e3, v / vi));
        xy.push((x[k] as f64 * 1e3, y[k] as f64 * 1e3, v / vi));
        angles.push((ph, th, v / vi));
    }
    if xz.is_empty() {
        return Err(AnalysisError::Empty(format!("no particle on the apparent edge at t = {t_us} us")));
    }
    let t = tag(t_us);
    let vmax = xz.iter().map(|p| p.2).fold(1.0, f64::max);
    let files = vec![
        out.join(format!("velocities_{t}_edge_particles.csv")),
        out.join(format!("velocities_{t}_xz.png")),
        out.join(format!("velocities_{t}_xy.png")),
        out.join(format!("velocities_{t}_phi_theta.png")),
    ];
    write_text(&files[0], &csv)?;
    plot::scatter(
        &files[1],
        &format!("Edge particles at {t_us} us (X-Z)"),
        "X (mm)",
        "Z (mm)",
        &xz,
        "v_ej / v_i",
        0.0,
        vmax,
    )?;
    plot::scatter(
        &files[2],
        &format!("Edge particles at {t_us} us (X-Y)"),
        "X (mm)",
        "Y (mm)",
        &xy,
        "v_ej / v_i",
        0.0,
        vmax,
    )?;
    plot::scatter(
        &files[3],
        "Ejection direction of edge particles",
        "azimuth phi (deg)",
        "elevation theta (deg)",
        &angles,
        "v_ej / v_i",
        0.0,
        vmax,
    )?;
    let mut all = files;
    all.extend(cumulative(run, v_min)?);
    Ok(all)
}

/// The cumulative ejecta mass above `v_ej`, normalized by the projectile mass, for
/// target, projectile and both, at the end of the run (Fig. S15).
pub fn cumulative(run: &Run, v_min: f64) -> Result<Vec<PathBuf>, AnalysisError> {
    let vi = run.impact_speed()?;
    let s = run.last()?;
    let (z, vx, vy, vz, m) = (s.f32("z")?, s.f32("vx")?, s.f32("vy")?, s.f32("vz")?, s.f32("m")?);
    let n_proj = run.n_projectile();
    let m_proj: f64 = m[..n_proj].iter().map(|&v| v as f64).sum();
    let (mut target, mut proj, mut both) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..z.len() {
        let v = ((vx[k] as f64).powi(2) + (vy[k] as f64).powi(2) + (vz[k] as f64).powi(2)).sqrt();
        if z[k] > 0.0 && v > v_min {
            let e = (v, m[k] as f64);
            both.push(e);
            if k < n_proj { proj.push(e) } else { target.push(e) }
        }
    }
    if both.is_empty() {
        return Err(AnalysisError::Empty(format!("no ejecta faster than {v_min} m/s above z = 0 at the end")));
    }
    let out = run.out_dir()?;
    let mut csv = String::from("set,v_ej_km_s,cumulative_mass_over_mp\n");
    let mut series = Vec::new();
    for (k, (name, set)) in
        [("target", &mut target), ("projectile", &mut proj), ("both", &mut both)].into_iter().enumerate()
    {
        let c = cumulative_mass(set, m_proj);
        for &(v, cm) in &c {
            let _ = writeln!(csv, "{name},{:.5},{:.6e}", v / 1e3, cm);
        }
        series.push(Series {
            label: name.into(),
            points: c.iter().map(|&(v, cm)| (v / 1e3, cm.log10())).collect(),
            style: Style::Line,
            color: k,
        });
    }
    let y_lo = series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).fold(0.0, f64::min);
    for (k, v) in [vi, 2.0 * vi].into_iter().enumerate() {
        series.push(Series {
            label: if k == 0 { "v_i".into() } else { "2 v_i".into() },
            points: vec![(v / 1e3, y_lo), (v / 1e3, 0.0)],
            style: Style::Dashed,
            color: 7,
        });
    }
    let files = vec![out.join("cumulative_mass.csv"), out.join("cumulative_mass.png")];
    write_text(&files[0], &csv)?;
    plot::xy(
        &files[1],
        &format!("Cumulative ejecta mass at {:.2} us", s.header.time_s * 1e6),
        "v_ej (km/s)",
        "log10 M(> v_ej) / M_p",
        &series,
    )?;
    Ok(files)
}

/// `analyze peak-pressure`: ejection velocity against peak pressure of the ejecta at the
/// end, with `v_i`, `sqrt(2) u_pH(P)` and `2 u_pH(P)` from the Hugoniot (Fig. 14).
pub fn peak_pressure(run: &Run, v_min: f64) -> Result<Vec<PathBuf>, AnalysisError> {
    let vi = run.impact_speed()?;
    let s = run.last()?;
    let (z, vx, vy, vz, pk) = (s.f32("z")?, s.f32("vx")?, s.f32("vy")?, s.f32("vz")?, s.f32("p_peak")?);
    let n_proj = run.n_projectile();
    let mut csv = String::from("id,material,p_peak_gpa,v_ej_km_s\n");
    let (mut tgt, mut prj) = (Vec::new(), Vec::new());
    for k in 0..z.len() {
        let v = ((vx[k] as f64).powi(2) + (vy[k] as f64).powi(2) + (vz[k] as f64).powi(2)).sqrt();
        if z[k] > 0.0 && v > v_min && pk[k] > 0.0 {
            let mat = if k < n_proj { "projectile" } else { "target" };
            let _ = writeln!(csv, "{k},{mat},{:.5},{:.5}", pk[k] / 1e9, v / 1e3);
            let pt = ((pk[k] as f64 / 1e9).log10(), v / 1e3);
            if k < n_proj { prj.push(pt) } else { tgt.push(pt) }
        }
    }
    if tgt.is_empty() && prj.is_empty() {
        return Err(AnalysisError::Empty(format!("no ejecta faster than {v_min} m/s with a positive peak pressure")));
    }
    let target = &run.setup.materials[run.setup.bodies.last().expect("impact bodies").mat as usize];
    let rho0 = target.rho0().expect("impact materials are solids");
    let p_max = tgt.iter().chain(&prj).map(|p| p.0).fold(f64::MIN, f64::max);
    let p_min = tgt.iter().chain(&prj).map(|p| p.0).fold(f64::MAX, f64::min);
    let grid: Vec<f64> = (0..=60).map(|k| 10f64.powf(p_min + (p_max - p_min) * k as f64 / 60.0) * 1e9).collect();
    let lines = hugoniot_lines(&target.eos, rho0, &grid);
    let series = vec![
        Series { label: "target".into(), points: tgt, style: Style::Points, color: 1 },
        Series { label: "projectile".into(), points: prj, style: Style::Points, color: 2 },
        Series {
            label: "v_i".into(),
            points: vec![(p_min, vi / 1e3), (p_max, vi / 1e3)],
            style: Style::Dashed,
            color: 7,
        },
        Series {
            label: "sqrt(2) u_pH(P)".into(),
            points: lines.iter().map(|l| ((l.0 / 1e9).log10(), l.1 / 1e3)).collect(),
            style: Style::Line,
            color: 0,
        },
        Series {
            label: "2 u_pH(P)".into(),
            points: lines.iter().map(|l| ((l.0 / 1e9).log10(), l.2 / 1e3)).collect(),
            style: Style::Dashed,
            color: 0,
        },
    ];
    let out = run.out_dir()?;
    let files = vec![out.join("peak_pressure.csv"), out.join("peak_pressure.png")];
    write_text(&files[0], &csv)?;
    plot::xy(
        &files[1],
        "Ejection velocity against peak pressure",
        "log10 peak pressure (GPa)",
        "v_ej (km/s)",
        &series,
    )?;
    Ok(files)
}
