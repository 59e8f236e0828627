//! The `ejecta analyze` subcommands: each reads a run through the memory-mapped
//! snapshots and writes CSV tables and PNG figures under `RUN/analysis/`.

use super::edges::{edge_distance, weighted_fit};
use super::image::{Edge, Fov, binarize, edge_from_binary, ncc, overlay, project};
use super::plot::{self, Series, Style};
use super::velocities::{component, cumulative_mass, direction_deg, hugoniot_lines};
use super::{AnalysisError, Run, write_text};
use crate::io::snapshot::Snapshot;
use crate::particles::ejecta_speed;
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

/// Why an image at `t_us` has no edge, and the option that gives it one.
pub fn no_edge(t_us: f64, gamma: u32) -> String {
    format!(
        "no pixel of the image at t = {t_us} us exceeds Gamma = {gamma}: a coarse or small run has few particles a \
         pixel, try a lower --gamma (0 keeps every pixel with a particle)"
    )
}

/// `analyze image`: counts (CSV, and a PNG for the eye: white where there is no particle,
/// darker with the count, black at the largest), binary, closed-and-opened and edge PNGs.
pub fn image(run: &Run, t_us: f64, fov: &Fov, gamma: u32) -> Result<Vec<PathBuf>, AnalysisError> {
    let s = run.at(t_us)?;
    let (counts, edge) = snapshot_edge(&s, fov, gamma)?;
    let out = run.out_dir()?;
    let t = tag(t_us);
    let mut files = Vec::new();
    let top = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    let shade: GrayImage = ImageBuffer::from_fn(fov.nx, fov.nz, |c, r| {
        Luma([(255.0 * (1.0 - counts[(r * fov.nx + c) as usize] as f64 / top)).round() as u8])
    });
    let p = out.join(format!("image_{t}_counts.png"));
    shade.save(&p).map_err(|e| AnalysisError::Output { path: p.clone(), message: e.to_string() })?;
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
    let extent = [fov.x0, fov.x1, fov.z0, fov.z1].map(|v| v * 1e3);
    let title = format!("Apparent edge (red) over the projected counts, t = {t_us} us, Gamma = {gamma}");
    plot::raster(&p, &title, &overlay(&counts, fov.nx, fov.nz, scale, &edge), extent)?;
    files.push(p);
    if edge.contour.is_empty() {
        return Err(AnalysisError::Empty(format!("{} (images written to {})", no_edge(t_us, gamma), out.display())));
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
    if lines.iter().all(|l| l.points.is_empty()) {
        let lower = if gamma > 0 { "a lower --gamma, " } else { "" };
        return Err(AnalysisError::Empty(format!(
            "no survey line crosses an apparent edge at any of the times at Gamma = {gamma}: try {lower}other \
             --t-us, or a --fov-mm that holds the ejecta"
        )));
    }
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
    if edge.contour.is_empty() {
        return Err(AnalysisError::Empty(no_edge(t_us, gamma)));
    }
    let on: std::collections::HashSet<(u32, u32)> = edge.contour.iter().copied().collect();
    let (x, y, z) = (s.f32("x")?, s.f32("y")?, s.f32("z")?);
    let (vx, vy, vz) = (s.f32("vx")?, s.f32("vy")?, s.f32("vz")?);
    let (x0, z0) = (s0.f32("x")?, s0.f32("z")?);
    let n_proj = run.n_projectile();
    let mut csv = String::from("id,material,component,x_mm,y_mm,z_mm,v_ej_over_vi,theta_deg,phi_deg,x0_mm,z0_mm\n");
    let (mut xz, mut xy, mut angles, mut origin) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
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
        origin.push((x0[k] as f64 * 1e3, z0[k] as f64 * 1e3, v / vi));
    }
    if xz.is_empty() {
        return Err(AnalysisError::Empty(format!(
            "no particle on the apparent edge at t = {t_us} us: try another --t-us or a --fov-mm that holds the ejecta"
        )));
    }
    let t = tag(t_us);
    let vmax = xz.iter().map(|p| p.2).fold(1.0, f64::max);
    let files = vec![
        out.join(format!("velocities_{t}_edge_particles.csv")),
        out.join(format!("velocities_{t}_xz.png")),
        out.join(format!("velocities_{t}_xy.png")),
        out.join(format!("velocities_{t}_phi_theta.png")),
        out.join(format!("velocities_{t}_initial_xz.png")),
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
    plot::scatter(
        &files[4],
        "Initial positions of edge particles (Fig. S14)",
        "X at t_start (mm)",
        "Z at t_start (mm)",
        &origin,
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
        if let Some(v) = ejecta_speed(z[k], [vx[k], vy[k], vz[k]], v_min) {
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

/// `analyze pressure`: `pressure.csv`: per snapshot, the highest EOS pressure, its 99.9th percentile over
/// the particles and the highest peak pressure so far: the contact pressure of a run
/// against time.
pub fn pressure(run: &Run) -> Result<Vec<PathBuf>, AnalysisError> {
    let mut csv = String::from("t_us,p_max_gpa,p_999_gpa,p_peak_max_gpa\n");
    for (_, path, t) in &run.snapshots {
        let s = Snapshot::open(path)?;
        let (p_max, p_999) = super::top_and_quantile(s.f32("p")?.to_vec(), 0.999);
        let peak = s.f32("p_peak")?.iter().copied().fold(f32::MIN, f32::max);
        let _ = writeln!(csv, "{:.4},{:.5},{:.5},{:.5}", t * 1e6, p_max / 1e9, p_999 / 1e9, peak as f64 / 1e9);
    }
    let path = run.out_dir()?.join("pressure.csv");
    write_text(&path, &csv)?;
    Ok(vec![path])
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
        if let Some(v) = ejecta_speed(z[k], [vx[k], vy[k], vz[k]], v_min)
            && pk[k] > 0.0
        {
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

/// The laboratory pipeline (paper Text S2): `|frame - background|` (8-bit), binarized
/// at `gamma`, closed and opened, largest block, outer contour; survey lines from the
/// impact point at pixel `impact_px` (column, row; continuous, origin at the top-left
/// corner) with square pixels of `m_per_px` metres.
pub fn lab_edges(
    frames: &[(f64, GrayImage)],
    background: &GrayImage,
    impact_px: (f64, f64),
    m_per_px: f64,
    gamma: u32,
    angles: &[f64],
) -> Result<(Fov, Vec<LineResult>), AnalysisError> {
    let (w, h) = background.dimensions();
    let fov = Fov {
        x0: -impact_px.0 * m_per_px,
        x1: (w as f64 - impact_px.0) * m_per_px,
        z0: (impact_px.1 - h as f64) * m_per_px,
        z1: impact_px.1 * m_per_px,
        nx: w,
        nz: h,
    };
    let mut edges = Vec::new();
    for (t, f) in frames {
        if f.dimensions() != (w, h) {
            return Err(AnalysisError::Run(format!(
                "frame at t = {} us is {:?}, the background {:?}",
                t * 1e6,
                f.dimensions(),
                (w, h)
            )));
        }
        let diff: Vec<u32> = f.pixels().zip(background.pixels()).map(|(a, b)| a[0].abs_diff(b[0]) as u32).collect();
        edges.push((*t, edge_from_binary(binarize(&diff, w, h, gamma))));
    }
    let lines = survey(&edges, &fov, angles);
    Ok((fov, lines))
}

/// Experiment against simulation per survey line: CSV and plot `edges_compare.*`.
pub fn write_compare(out: &Path, exp: &[LineResult], sph: &[LineResult]) -> Result<Vec<PathBuf>, AnalysisError> {
    let mut csv = String::from("angle_deg,v_exp_km_s,v_exp_err_km_s,v_sph_km_s,v_sph_err_km_s,sph_over_exp\n");
    let (mut pe, mut ps) = (Vec::new(), Vec::new());
    for (e, s) in exp.iter().zip(sph) {
        let f = |x: Option<super::edges::Fit>| x.map_or((f64::NAN, f64::NAN), |f| (f.slope / 1e3, f.slope_err / 1e3));
        let ((ve, ee), (vs, es)) = (f(e.fit), f(s.fit));
        let _ = writeln!(csv, "{},{ve:.4},{ee:.4},{vs:.4},{es:.4},{:.4}", e.angle, vs / ve);
        if ve.is_finite() {
            pe.push((e.angle, ve));
        }
        if vs.is_finite() {
            ps.push((s.angle, vs));
        }
    }
    let files = vec![out.join("edges_compare.csv"), out.join("edges_compare.png")];
    write_text(&files[0], &csv)?;
    let series = vec![
        Series { label: "experiment".into(), points: pe, style: Style::Points, color: 0 },
        Series { label: "simulation".into(), points: ps, style: Style::Points, color: 1 },
    ];
    plot::xy(
        &files[1],
        "Edge velocities: experiment and simulation",
        "angle from the surface, from -X (deg)",
        "velocity (km/s)",
        &series,
    )?;
    Ok(files)
}

/// Time series of history particles: `|v|`, `|a|`, `p`, `rho` (CSV and two figures).
/// `ids` empty selects the `fastest` history particles that end faster than
/// `2 u_pH(P_peak)` (the post-shock-accelerated ones of Figs. 15 and S16).
pub fn histories(run: &Run, ids: &[u32], fastest: usize) -> Result<(Vec<PathBuf>, Vec<u32>), AnalysisError> {
    let h = crate::io::history::History::open(&run.dir.join("history.ejh"))?;
    if h.n_frames() == 0 {
        return Err(AnalysisError::Empty(format!("{}: no complete frame", h.path.display())));
    }
    h.check_ids(run.bodies.iter().map(|b| b.count as usize).sum())?;
    let chosen: Vec<u32> = if !ids.is_empty() {
        ids.to_vec()
    } else {
        let s = run.last()?;
        let (vx, vy, vz, pk, z) = (s.f32("vx")?, s.f32("vy")?, s.f32("vz")?, s.f32("p_peak")?, s.f32("z")?);
        let target = &run.setup.materials[run.setup.bodies.last().expect("bodies").mat as usize];
        let rho0 = target.rho0().ok_or_else(|| AnalysisError::Run("the last body is a gas: no Hugoniot".into()))?;
        let mut fast: Vec<(f64, u32)> = h
            .ids()
            .iter()
            .filter_map(|&id| {
                let k = id as usize;
                let v = ((vx[k] as f64).powi(2) + (vy[k] as f64).powi(2) + (vz[k] as f64).powi(2)).sqrt();
                let up = crate::physics::hugoniot::state_from_pressure(&target.eos, rho0, pk[k] as f64).ok()?.up;
                (z[k] > 0.0 && v > 2.0 * up).then_some((v, id))
            })
            .collect();
        fast.sort_by(|a, b| b.0.total_cmp(&a.0));
        fast.into_iter().take(fastest).map(|f| f.1).collect()
    };
    if chosen.is_empty() {
        return Err(AnalysisError::Empty(
            "no history particle ends above z = 0 faster than 2 u_pH(P_peak); choose particles with --ids".into(),
        ));
    }
    let idx: Vec<usize> = chosen.iter().map(|&id| h.index_of(id)).collect::<Result<_, _>>()?;
    let mut csv = String::from("t_us,id,v_m_s,a_m_s2,p_gpa,rho_kg_m3\n");
    let mut vs: Vec<Series> = Vec::new();
    let mut ps: Vec<Series> = Vec::new();
    let mut rs: Vec<Series> = Vec::new();
    for (n, (&id, &i)) in chosen.iter().zip(&idx).enumerate() {
        let (mut vser, mut aser) = (Vec::new(), Vec::new());
        let (mut pser, mut rser) = (Vec::new(), Vec::new());
        for k in 0..h.n_frames() {
            let t = h.frame_time(k).1 * 1e6;
            let g = |f: &str| h.values(k, f).map(|c| c[i] as f64);
            let v = (g("vx")?.powi(2) + g("vy")?.powi(2) + g("vz")?.powi(2)).sqrt();
            let a = (g("ax")?.powi(2) + g("ay")?.powi(2) + g("az")?.powi(2)).sqrt();
            let (p, rho) = (g("p")?, g("rho")?);
            let _ = writeln!(csv, "{t:.5},{id},{v:.3},{a:.5e},{:.5},{rho:.2}", p / 1e9);
            vser.push((t, v / 1e3));
            aser.push((t, a.max(1.0).log10()));
            pser.push((t, p / 1e9));
            rser.push((t, rho));
        }
        vs.push(Series { label: format!("id {id}: |v| (km/s)"), points: vser, style: Style::Line, color: n });
        vs.push(Series { label: format!("id {id}: P (GPa)"), points: pser, style: Style::Dashed, color: n });
        ps.push(Series { label: format!("id {id}"), points: aser, style: Style::Line, color: n });
        rs.push(Series { label: format!("id {id}"), points: rser, style: Style::Line, color: n });
    }
    let out = run.out_dir()?;
    let files = vec![
        out.join("histories.csv"),
        out.join("histories_v_p.png"),
        out.join("histories_a.png"),
        out.join("histories_rho.png"),
    ];
    write_text(&files[0], &csv)?;
    plot::xy(&files[1], "Velocity (solid, km/s) and pressure (dashed, GPa)", "t (us)", "|v| (km/s) and P (GPa)", &vs)?;
    plot::xy(&files[2], "Acceleration", "t (us)", "log10 |a| (m/s^2)", &ps)?;
    plot::xy(&files[3], "Density (Fig. S16)", "t (us)", "rho (kg/m^3)", &rs)?;
    Ok((files, chosen))
}

/// Eq. 1 of the paper (Kurosawa et al. 2018): `dv = P_root dt / (rho L)` (m/s).
pub fn eq1_velocity_boost(p_root: f64, dt: f64, rho: f64, l: f64) -> f64 {
    p_root * dt / (rho * l)
}

/// `analyze slice`: the X-Z cross-section (lattice planes within `a/2` of `y = 0`, like
/// the paper's `|Y| < 0.022 mm` at n_imp = 3e6) coloured by `field`, or with
/// `view_xy` the ejecta (`z > 0`, `v_z > 0`) projected on X-Y coloured by `v_ej/v_i`.
pub fn slice(
    run: &Run,
    t_us: f64,
    field: &str,
    zoom: Option<[f64; 4]>,
    view_xy: bool,
) -> Result<PathBuf, AnalysisError> {
    let s = run.at(t_us)?;
    let (x, y, z) = (s.f32("x")?, s.f32("y")?, s.f32("z")?);
    let (vx, vy, vz) = (s.f32("vx")?, s.f32("vy")?, s.f32("vz")?);
    let half = 0.5 * run.setup.spacing * 1.05;
    let inside = |a: f64, b: f64| zoom.is_none_or(|w| a >= w[0] && a <= w[1] && b >= w[2] && b <= w[3]);
    let mut pts = Vec::new();
    let (label, name) = if view_xy {
        let vi = run.impact_speed()?;
        for k in 0..x.len() {
            let (a, b) = (x[k] as f64 * 1e3, y[k] as f64 * 1e3);
            if z[k] > 0.0 && vz[k] > 0.0 && inside(a, b) {
                let v = ((vx[k] as f64).powi(2) + (vy[k] as f64).powi(2) + (vz[k] as f64).powi(2)).sqrt();
                pts.push((a, b, v / vi));
            }
        }
        ("v_ej / v_i".to_string(), format!("slice_{}_xy.png", tag(t_us)))
    } else {
        let col = s.f32(field)?;
        let gpa = field == "p" || field == "p_peak";
        for k in 0..x.len() {
            let (a, b) = (x[k] as f64 * 1e3, z[k] as f64 * 1e3);
            if (y[k] as f64).abs() < half && inside(a, b) {
                pts.push((a, b, if gpa { col[k] as f64 / 1e9 } else { col[k] as f64 }));
            }
        }
        let unit = if gpa {
            "GPa".to_string()
        } else {
            crate::particles::FIELDS.iter().find(|f| f.name == field).map_or("", |f| f.unit).to_string()
        };
        (format!("{field} ({unit})"), format!("slice_{}_{field}.png", tag(t_us)))
    };
    if pts.is_empty() {
        return Err(AnalysisError::Empty(format!("no particle in the slice at t = {t_us} us (check --zoom-mm)")));
    }
    let (lo, hi) = pts.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.2), b.max(p.2)));
    let path = run.out_dir()?.join(name);
    let (xl, yl) = if view_xy { ("X (mm)", "Y (mm)") } else { ("X (mm)", "Z (mm)") };
    plot::scatter(&path, &format!("t = {t_us} us"), xl, yl, &pts, &label, lo, hi.max(lo + 1e-30))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Synthetic laboratory frames: a dark disc expanding at 6 km/s on a bright, noisy
    /// background (+-8 grey levels, independent per frame). The pipeline recovers the
    /// speed on every survey line within 3%.
    #[test]
    fn lab_frames_give_the_disc_speed() {
        let (w, h) = (400u32, 250u32);
        let m_per_px = 0.1e-3;
        let impact = (200.0, 240.0);
        let mut state = 7u64;
        let mut noise = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 33) % 17) as i32 - 8
        };
        let bright = |noise: &mut dyn FnMut() -> i32| GrayImage::from_fn(w, h, |_, _| Luma([(200 + noise()) as u8]));
        let background = bright(&mut noise);
        let speed = 6000.0;
        let times: Vec<f64> = (0..5).map(|k| 1.0e-6 + 0.2e-6 * k as f64).collect();
        let frames: Vec<(f64, GrayImage)> = times
            .iter()
            .map(|&t| {
                let r = speed * t / m_per_px;
                let mut f = bright(&mut noise);
                for (c, row, p) in f.enumerate_pixels_mut() {
                    let (dx, dy) = (c as f64 + 0.5 - impact.0, row as f64 + 0.5 - impact.1);
                    if dx * dx + dy * dy <= r * r {
                        p[0] = (50 + noise()) as u8;
                    }
                }
                (t, f)
            })
            .collect();
        let angles = [15.0, 45.0, 90.0, 135.0, 165.0];
        let (_, lines) = lab_edges(&frames, &background, impact, m_per_px, 19, &angles).unwrap();
        for l in &lines {
            let v = l.fit.expect("a fit on every line").slope;
            assert!((v / speed - 1.0).abs() < 0.03, "line {}: {v} m/s", l.angle);
        }
    }
}
