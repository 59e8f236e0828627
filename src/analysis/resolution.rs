//! `ejecta validate resolution`: the same impact at two or more resolutions, compared
//! as the paper compares them (section 3, Figs. 6-9, S15).
//!
//! From finished runs (the runs themselves take from minutes to hours, so this case
//! reads them rather than starting them): the projected binary images side by side at
//! one time and their normalized cross-correlation with the first run's; the edge
//! velocities per survey line; the fastest ejecta; the count and mass faster than `v_i`,
//! the mass faster than `2 v_i`; the count and mass of target particles faster than
//! `2 v_i`; downstream against upstream ejecta mass; the peak pressure reached in the
//! first 0.4 us against the planar-impact estimate for the normal velocity component;
//! the cumulative mass curves overlaid; and mass, momentum and energy conservation from
//! each run's log.

use crate::analysis::image::Fov;
use crate::analysis::plot::{self, Series, Style};
use crate::analysis::report::{ncc_of, snapshot_edge, survey};
use crate::analysis::velocities::{cumulative_mass, direction_deg};
use crate::analysis::{AnalysisError, Run, top_and_quantile};
use crate::particles::ejecta_speed;
use crate::physics::materials::MaterialLibrary;
use ::image::{GrayImage, Luma};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Survey-line angles and frame times of the edge velocities (the `analyze edges` defaults).
const ANGLES: [f64; 9] = [15.0, 30.0, 45.0, 60.0, 75.0, 90.0, 105.0, 120.0, 135.0];

/// What one run gives.
#[derive(Clone, Debug)]
pub struct RunFigures {
    /// Run directory.
    pub dir: PathBuf,
    /// Particles.
    pub particles: usize,
    /// NCC of its binary image with the first run's.
    pub ncc: f64,
    /// Fastest ejecta over `v_i`.
    pub v_max: f64,
    /// Ejecta particles faster than `v_i`.
    pub n_vi: usize,
    /// Ejecta mass faster than `v_i` and `2 v_i`, over the projectile mass.
    pub m_vi: f64,
    /// See `m_vi`.
    pub m_2vi: f64,
    /// Target particles faster than `2 v_i` (ejecta).
    pub target_2vi: usize,
    /// Their mass over the projectile mass.
    pub m_target_2vi: f64,
    /// Ejecta mass moving downstream (azimuth within 90 degrees of -X) and upstream, over M_p.
    pub downstream: f64,
    /// See `downstream`.
    pub upstream: f64,
    /// Largest `p_peak` by `t = 0.4 us` (Pa) and the 99.9th percentile over the particles
    /// that reached more than 1 GPa.
    pub p_peak: (f64, f64),
    /// Edge velocity per survey line (m/s), `None` where the line has no fit.
    pub edge_v: Vec<Option<f64>>,
    /// Cumulative mass curve `(v/v_i, M(>v)/M_p)` of all ejecta.
    pub cumulative: Vec<(f64, f64)>,
    /// Relative energy drift and momentum change (of the initial momentum) at the
    /// comparison's time, from the log.
    pub conservation: (f64, f64),
}

/// The [`AnalysisError::Output`] of `path`.
fn output(path: &Path) -> impl FnOnce(std::io::Error) -> AnalysisError + '_ {
    move |e| AnalysisError::Output { path: path.to_owned(), message: e.to_string() }
}

/// The frame times of the edge velocities (us): the last 1.0 us up to `t_us` in steps
/// of 0.2 us (2.0-3.0 us at the paper's 3 us), none before the impact.
fn edge_frames(t_us: f64) -> Vec<f64> {
    (0..=5).rev().map(|k| t_us - 0.2 * k as f64).filter(|&t| t >= -1e-9).collect()
}

/// A run's impact: angle from the surface (degrees) and speed (km/s); zeros for a run
/// without one (which [`Run::impact_speed`] refuses).
fn impact_of(run: &Run) -> (f64, f64) {
    run.cfg.impact.as_ref().map_or((0.0, 0.0), |i| (i.angle_deg, i.speed_km_s))
}

/// An impact as a title names it: "45-degree, 3.56 km/s".
fn impact_name((angle_deg, speed_km_s): (f64, f64)) -> String {
    format!("{angle_deg}-degree, {speed_km_s} km/s")
}

/// Measures one run at `t_us` (images and ejecta) with the paper's image settings.
fn measure(run: &Run, t_us: f64, fov: &Fov, gamma: u32, v_min: f64) -> Result<(RunFigures, GrayImage), AnalysisError> {
    let dir = &run.dir;
    let vi = run.impact_speed()?;
    let s = run.at(t_us)?;
    let binary = snapshot_edge(&s, fov, gamma)?.1.processed;
    let e = ejecta_stats(&s, run.n_projectile(), vi, v_min)?;
    if e.cumulative.is_empty() {
        return Err(AnalysisError::Empty(format!("{}: no ejecta at t = {t_us} us", dir.display())));
    }
    let v_max = e.cumulative.first().map_or(0.0, |c| c.0);
    let p_peak = contact_peak(run)?;
    let mut frames = Vec::new();
    for t in edge_frames(t_us) {
        let sf = run.at(t)?;
        frames.push((sf.header.time_s, snapshot_edge(&sf, fov, gamma)?.1));
    }
    let edge_v = survey(&frames, fov, &ANGLES).iter().map(|l| l.fit.map(|f| f.slope)).collect();
    let conservation = log_conservation(&dir.join("log.csv"), t_us)?;
    let fig = RunFigures {
        dir: dir.to_owned(),
        particles: s.header.n_particles as usize,
        ncc: 1.0,
        v_max,
        n_vi: e.faster_than_vi.0,
        m_vi: e.faster_than_vi.1,
        m_2vi: e.m_2vi,
        target_2vi: e.target_2vi.0,
        m_target_2vi: e.target_2vi.1,
        downstream: e.downstream,
        upstream: e.upstream,
        p_peak,
        edge_v,
        cumulative: e.cumulative,
        conservation,
    };
    Ok((fig, binary))
}

/// Energy drift and momentum change (relative to the initial momentum) at the last row
/// of a run's `log.csv` (columns: step, t_us, dt_ns, e_kin, e_int, e_tot, px, py, pz, ...)
/// up to `t_us`, the comparison's time (a run may have gone on past it).
pub fn log_conservation(path: &Path, t_us: f64) -> Result<(f64, f64), AnalysisError> {
    let text = std::fs::read_to_string(path).map_err(output(path))?;
    let header: Vec<&str> = text
        .lines()
        .next()
        .ok_or_else(|| AnalysisError::Run(format!("{}: empty", path.display())))?
        .split(',')
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| AnalysisError::Run(format!("{}: no column {name}", path.display())))
    };
    let (t, e, px, py, pz) = (col("t_us")?, col("e_tot_j")?, col("px")?, col("py")?, col("pz")?);
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect::<Vec<f64>>())
        .filter(|r| r.len() == header.len() && r[t] <= t_us + 1e-6)
        .collect();
    let (first, last) = {
        let none = || AnalysisError::Empty(format!("{}: no rows", path.display()));
        (rows.first().ok_or_else(none)?, rows.last().ok_or_else(none)?)
    };
    let p = |r: &Vec<f64>| [r[px], r[py], r[pz]];
    let (p0, p1) = (p(first), p(last));
    let dp = ((p1[0] - p0[0]).powi(2) + (p1[1] - p0[1]).powi(2) + (p1[2] - p0[2]).powi(2)).sqrt();
    let norm = (p0[0].powi(2) + p0[1].powi(2) + p0[2].powi(2)).sqrt();
    Ok((last[e] / first[e] - 1.0, dp / norm))
}

/// Places binary images side by side with a grey 8-pixel gap.
fn side_by_side(images: &[GrayImage]) -> GrayImage {
    let gap = 8;
    let w: u32 = images.iter().map(|i| i.width()).sum::<u32>() + gap * (images.len() as u32 - 1);
    let h = images.iter().map(|i| i.height()).max().unwrap_or(0);
    let mut out = GrayImage::from_pixel(w, h, Luma([128]));
    let mut x0 = 0;
    for img in images {
        for (x, y, p) in img.enumerate_pixels() {
            out.put_pixel(x0 + x, y, *p);
        }
        x0 += img.width() + gap;
    }
    out
}

/// Compares `runs` (lowest resolution first) at `t_us` and writes `resolution.md` with
/// its figures into `out`. The paper's settings: the default field of view, Gamma = 3,
/// ejecta faster than 0.5 km/s above the surface.
pub fn resolution_report(out: &Path, runs: &[PathBuf], t_us: f64) -> Result<(PathBuf, Vec<RunFigures>), AnalysisError> {
    if runs.len() < 2 {
        return Err(AnalysisError::Run(
            "resolution needs two or more finished runs of one impact: --runs LOW,HIGH".into(),
        ));
    }
    let opened: Vec<Run> =
        runs.iter().map(|dir| Run::open(dir, &MaterialLibrary::builtin())).collect::<Result<_, _>>()?;
    if let Some(other) = opened.iter().find(|r| impact_of(r) != impact_of(&opened[0])) {
        return Err(AnalysisError::Run(format!(
            "resolution compares runs of one impact: {} is {}, {} is {}",
            opened[0].dir.display(),
            impact_name(impact_of(&opened[0])),
            other.dir.display(),
            impact_name(impact_of(other))
        )));
    }
    std::fs::create_dir_all(out).map_err(output(out))?;
    let fov = Fov { x0: -30e-3, x1: 20e-3, z0: 0.0, z1: 31.25e-3, nx: 400, nz: 250 };
    let mut figs = Vec::new();
    let mut images = Vec::new();
    for run in &opened {
        let (f, img) = measure(run, t_us, &fov, 3, 500.0)?;
        figs.push(f);
        images.push(img);
    }
    for k in 1..figs.len() {
        figs[k].ncc = ncc_of(&images[0], &images[k], "resolution images")?;
    }
    let png = out.join("resolution_images.png");
    side_by_side(&images)
        .save(&png)
        .map_err(|e| AnalysisError::Output { path: png.clone(), message: e.to_string() })?;
    let mut md = String::new();
    let _ = writeln!(md, "# Resolution study: the {} impact\n", impact_name(impact_of(&opened[0])));
    let _ = writeln!(
        md,
        "Runs, lowest resolution first, compared at t = {t_us} us with the paper's image settings (field of view \
         X -30..20 mm, Z 0..31.25 mm, 400 x 250 pixels, Gamma = 3, closing then opening) and ejecta = particles \
         above z = 0 faster than 0.5 km/s. Reproduce: `ejecta validate resolution --runs {} --t-us {t_us}`.\n",
        runs.iter().map(|r| r.display().to_string()).collect::<Vec<_>>().join(",")
    );
    let _ = writeln!(
        md,
        "| run | particles | NCC with first | v_max / v_i | ejecta particles > v_i | M(>v_i)/M_p | M(>2v_i)/M_p | target particles > 2 v_i | their mass / M_p | downstream / upstream ejecta mass | p_peak max by 0.4 us (GPa) | p_peak 99.9% (GPa) | energy drift | momentum change |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for f in &figs {
        let _ = writeln!(
            md,
            "| {} | {} | {:.3} | {:.3} | {} | {:.3e} | {:.3e} | {} | {:.2e} | {:.3} / {:.3} = {:.2} | {:.2} | {:.2} | {:+.1e} | {:.1e} |",
            f.dir.display(),
            f.particles,
            f.ncc,
            f.v_max,
            f.n_vi,
            f.m_vi,
            f.m_2vi,
            f.target_2vi,
            f.m_target_2vi,
            f.downstream,
            f.upstream,
            f.downstream / f.upstream,
            f.p_peak.0 / 1e9,
            f.p_peak.1 / 1e9,
            f.conservation.0,
            f.conservation.1
        );
    }
    let _ = writeln!(md, "\n![Binary images, lowest resolution left](resolution_images.png)\n");
    let _ = writeln!(md, "## Edge velocity per survey line (km/s), frames {:.1}-{t_us} us\n", edge_frames(t_us)[0]);
    let _ = writeln!(
        md,
        "| angle (deg) | {} |",
        figs.iter().map(|f| f.particles.to_string()).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(md, "|---|{}", "---|".repeat(figs.len()));
    for (a, angle) in ANGLES.iter().enumerate() {
        let cells: Vec<String> =
            figs.iter().map(|f| f.edge_v[a].map_or("-".into(), |v| format!("{:.2}", v / 1e3))).collect();
        let _ = writeln!(md, "| {angle:.0} | {} |", cells.join(" | "));
    }
    let series: Vec<Series> = figs
        .iter()
        .enumerate()
        .map(|(k, f)| Series {
            label: format!("{} particles", f.particles),
            points: f.cumulative.iter().map(|&(v, m)| (v, m.log10())).collect(),
            style: Style::Line,
            color: k,
        })
        .collect();
    plot::xy(
        &out.join("resolution_cumulative.png"),
        "Cumulative ejecta mass",
        "v_ej / v_i",
        "log10 M(> v_ej) / M_p",
        &series,
    )?;
    let _ = writeln!(md, "\n![Cumulative ejecta mass](resolution_cumulative.png)\n");
    let path = out.join("resolution.md");
    std::fs::write(&path, md).map_err(output(&path))?;
    Ok((path, figs))
}

/// The paper's findings measured on one oblique and one vertical run.
#[derive(Clone, Debug)]
pub struct Findings {
    /// Oblique run: ejecta faster than `v_i` (count, mass over M_p).
    pub faster_than_vi: (usize, f64),
    /// Oblique run: target particles faster than `2 v_i`.
    pub target_2vi: usize,
    /// Oblique run: downstream and upstream ejecta mass over M_p.
    pub down_up: (f64, f64),
    /// Vertical run: ejecta mass per 30-degree azimuth bin over M_p, and its
    /// (max - min)/mean and standard deviation / mean.
    pub azimuth: (Vec<f64>, f64, f64),
    /// Per run (oblique, vertical): largest `p_peak` by 0.4 us, its 99.9th percentile
    /// over particles above 1 GPa, and the planar estimate for `v_i sin(angle)` (Pa).
    pub contact: [Triple; 2],
    /// Per run: time of the snapshot nearest `1.9 t_s` over `t_s`, and the largest and
    /// 99th-percentile pressure of target particles at the root of the ejecta
    /// (`0 < z < 2 h0` above the pre-impact surface).
    pub root: [Triple; 2],
}

/// The ejecta of a snapshot (above z = 0, faster than `v_min`) summed up, masses over
/// the projectile mass (particles `0..n_proj`).
struct EjectaStats {
    /// Count and mass faster than `v_i`.
    faster_than_vi: (usize, f64),
    /// Mass faster than `2 v_i`.
    m_2vi: f64,
    /// Count and mass of the target particles faster than `2 v_i`.
    target_2vi: (usize, f64),
    /// Mass moving downstream (azimuth within 90 degrees of -X) and upstream.
    downstream: f64,
    upstream: f64,
    /// Mass per 30-degree bin of azimuth, from -180 degrees.
    azimuth: [f64; 12],
    /// `(v/v_i, M(>v)/M_p)`, fastest first.
    cumulative: Vec<(f64, f64)>,
}

fn ejecta_stats(
    s: &crate::io::snapshot::Snapshot,
    n_proj: usize,
    vi: f64,
    v_min: f64,
) -> Result<EjectaStats, AnalysisError> {
    let (z, vx, vy, vz, m) = (s.f32("z"), s.f32("vx"), s.f32("vy"), s.f32("vz"), s.f32("m"));
    let (z, vx, vy, vz, m) = (z?, vx?, vy?, vz?, m?);
    let mp: f64 = m[..n_proj].iter().map(|&v| v as f64).sum();
    let mut e = EjectaStats {
        faster_than_vi: (0, 0.0),
        m_2vi: 0.0,
        target_2vi: (0, 0.0),
        downstream: 0.0,
        upstream: 0.0,
        azimuth: [0.0; 12],
        cumulative: Vec::new(),
    };
    let mut speeds = Vec::new();
    for k in 0..z.len() {
        let Some(v) = ejecta_speed(z[k], [vx[k], vy[k], vz[k]], v_min) else {
            continue;
        };
        let mk = m[k] as f64 / mp;
        speeds.push((v, m[k] as f64));
        if v > vi {
            e.faster_than_vi.0 += 1;
            e.faster_than_vi.1 += mk;
        }
        if v > 2.0 * vi {
            e.m_2vi += mk;
            if k >= n_proj {
                e.target_2vi.0 += 1;
                e.target_2vi.1 += mk;
            }
        }
        let (_, phi) = direction_deg(vx[k] as f64, vy[k] as f64, vz[k] as f64);
        if phi.abs() < 90.0 {
            e.downstream += mk
        } else {
            e.upstream += mk
        }
        e.azimuth[(((phi + 180.0) / 30.0) as usize).min(11)] += mk;
    }
    e.cumulative = cumulative_mass(&mut speeds, mp).into_iter().map(|(v, cm)| (v / vi, cm)).collect();
    Ok(e)
}

/// The snapshot of `run` nearest to `t` (s).
fn nearest_snapshot(run: &Run, t: f64) -> &Path {
    &run.snapshots.iter().min_by(|a, b| (a.2 - t).abs().total_cmp(&(b.2 - t).abs())).expect("a run has snapshots").1
}

/// The contact's peak pressure (Pa): the largest `p_peak` at the snapshot nearest
/// 0.4 us, and the 99.9th percentile over the particles above 1 GPa.
fn contact_peak(run: &Run) -> Result<(f64, f64), AnalysisError> {
    let s = crate::io::snapshot::Snapshot::open(nearest_snapshot(run, 0.4e-6))?;
    let peaks: Vec<f32> = s.f32("p_peak")?.iter().copied().filter(|&p| p > 1e9).collect();
    Ok(top_and_quantile(peaks, 0.999))
}

/// `(a, b, c)` figures of one run, as in [`Findings::contact`] and [`Findings::root`].
type Triple = (f64, f64, f64);

/// Contact and root pressures of an impact run.
fn pressures(run: &Run) -> Result<(Triple, Triple), AnalysisError> {
    let vi = run.impact_speed()?;
    let angle = run.cfg.impact.as_ref().map_or(90.0, |i| i.angle_deg);
    let (top, q) = contact_peak(run)?;
    let target = &run.setup.materials[run.setup.bodies[1].mat as usize];
    let rho0 = target.rho0().ok_or_else(|| AnalysisError::Run("the target is not a solid".into()))?;
    let planar = crate::physics::hugoniot::planar_impact(&target.eos, rho0, vi * angle.to_radians().sin())
        .map_err(|e| AnalysisError::Run(format!("the planar-impact estimate: {e}")))?
        .p;
    let ts = 2.0 * run.setup.bodies[0].radius / vi;
    let s = crate::io::snapshot::Snapshot::open(nearest_snapshot(run, 1.9 * ts))?;
    let (z, p) = (s.f32("z")?, s.f32("p")?);
    let h0 = run.setup.h0(run.cfg.sph.eta);
    let n_proj = run.n_projectile();
    let root: Vec<f32> = (n_proj..z.len()).filter(|&k| z[k] > 0.0 && z[k] < 2.0 * h0).map(|k| p[k]).collect();
    let (rmax, r99) = top_and_quantile(root, 0.99);
    Ok(((top, q, planar), (s.header.time_s / ts, rmax, r99)))
}

/// Measures the findings on `oblique` and `vertical` at their last snapshots (ejecta)
/// and writes `findings.md` into `out`.
pub fn findings_report(out: &Path, oblique: &Path, vertical: &Path) -> Result<(PathBuf, Findings), AnalysisError> {
    let lib = MaterialLibrary::builtin();
    let (ob, ve) = (Run::open(oblique, &lib)?, Run::open(vertical, &lib)?);
    let vi = ob.impact_speed()?;
    let v_min = 500.0;
    let s = ob.last()?;
    let t_ob = s.header.time_s;
    let e = ejecta_stats(&s, ob.n_projectile(), vi, v_min)?;
    let (faster_than_vi, target_2vi, down, up) = (e.faster_than_vi, e.target_2vi.0, e.downstream, e.upstream);
    let sv = ve.last()?;
    let t_ve = sv.header.time_s;
    let bins = ejecta_stats(&sv, ve.n_projectile(), ve.impact_speed()?, v_min)?.azimuth.to_vec();
    let mean = bins.iter().sum::<f64>() / 12.0;
    let spread = (bins.iter().copied().fold(f64::MIN, f64::max) - bins.iter().copied().fold(f64::MAX, f64::min)) / mean;
    let sd = (bins.iter().map(|b| (b - mean).powi(2)).sum::<f64>() / 12.0).sqrt() / mean;
    let (c_ob, r_ob) = pressures(&ob)?;
    let (c_ve, r_ve) = pressures(&ve)?;
    let f = Findings {
        faster_than_vi,
        target_2vi,
        down_up: (down, up),
        azimuth: (bins, spread, sd),
        contact: [c_ob, c_ve],
        root: [r_ob, r_ve],
    };
    let mut md = String::new();
    let _ = writeln!(md, "# The paper's findings, measured\n");
    let _ = writeln!(
        md,
        "Oblique run `{}` ({} particles, ejecta at t = {:.2} us) and vertical run `{}` ({} particles, ejecta at \
         t = {:.2} us). Ejecta: particles above z = 0 faster than 0.5 km/s. Reproduce: `ejecta validate findings \
         --runs {},{}`.\n",
        oblique.display(),
        s.header.n_particles,
        t_ob * 1e6,
        vertical.display(),
        sv.header.n_particles,
        t_ve * 1e6,
        oblique.display(),
        vertical.display()
    );
    let _ = writeln!(md, "| finding (paper) | measured |");
    let _ = writeln!(md, "|---|---|");
    let _ = writeln!(
        md,
        "| 45 deg: ejecta faster than v_i exist | {} particles, {:.3e} M_p |",
        f.faster_than_vi.0, f.faster_than_vi.1
    );
    let _ = writeln!(md, "| 45 deg: target particles faster than 2 v_i exist | {} |", f.target_2vi);
    let _ = writeln!(
        md,
        "| 45 deg: downstream against upstream ejecta mass | {:.3} against {:.3} M_p (ratio {:.2}) |",
        down,
        up,
        down / up
    );
    let _ = writeln!(
        md,
        "| 90 deg: azimuthal symmetry (ejecta mass in 12 bins of 30 deg) | (max - min)/mean = {:.3}, sd/mean = {:.3} |",
        f.azimuth.1, f.azimuth.2
    );
    for (name, c) in [("45 deg", f.contact[0]), ("90 deg", f.contact[1])] {
        let _ = writeln!(
            md,
            "| {name}: peak pressure at the contact (by 0.4 us) against the planar estimate for v_i sin(angle) | max {:.2} GPa, 99.9th percentile {:.2} GPa, planar {:.2} GPa (max/planar {:.2}) |",
            c.0 / 1e9,
            c.1 / 1e9,
            c.2 / 1e9,
            c.0 / c.2
        );
    }
    for (name, r) in [("45 deg", f.root[0]), ("90 deg", f.root[1])] {
        let _ = writeln!(
            md,
            "| {name}: pressure at the root of the ejecta (target, 0 < z < 2 h0) at t = {:.2} t_s (paper: > 1 GPa at 45 deg, far lower at 90) | max {:.3} GPa, 99th percentile {:.3} GPa |",
            r.0,
            r.1 / 1e9,
            r.2 / 1e9
        );
    }
    let _ = writeln!(md, "\nEjecta mass per azimuth bin (90 deg, from -180 deg), over M_p:\n");
    let _ = writeln!(md, "{}", f.azimuth.0.iter().map(|b| format!("{b:.3e}")).collect::<Vec<_>>().join(", "));
    let path = out.join("findings.md");
    std::fs::create_dir_all(out).map_err(output(out))?;
    std::fs::write(&path, md).map_err(output(&path))?;
    Ok((path, f))
}

#[cfg(test)]
mod tests {
    use super::{edge_frames, log_conservation};

    /// A run that went on past the comparison's time is read at that time: the energy
    /// and momentum of its last row up to it.
    #[test]
    fn conservation_is_read_at_the_comparison_time() {
        let dir = std::env::temp_dir().join(format!("ejecta-log-conservation-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("log.csv");
        let rows = [
            "step,t_us,dt_ns,e_kin_j,e_int_j,e_tot_j,px,py,pz",
            "0,-0.2,2.0,100.0,0.0,100.0,-4.0,0.0,-3.0",
            "1,2.0,2.0,60.0,40.001,100.001,-4.0,0.0,-3.0",
            "2,3.0,2.0,50.0,50.01,100.01,-4.0,0.0,-2.0",
        ];
        std::fs::write(&log, rows.join("\n")).unwrap();
        let (drift, dp) = log_conservation(&log, 2.0).unwrap();
        assert!((drift - 1e-5).abs() < 1e-12 && dp == 0.0, "at 2.0 us: {drift:e}, {dp:e}");
        let (drift, dp) = log_conservation(&log, 3.0).unwrap();
        assert!((drift - 1e-4).abs() < 1e-12 && (dp - 0.2).abs() < 1e-12, "at 3.0 us: {drift:e}, {dp:e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn edge_frames_are_the_last_microsecond_from_the_impact_on() {
        let close = |a: Vec<f64>, b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
        assert!(close(edge_frames(3.0), &[2.0, 2.2, 2.4, 2.6, 2.8, 3.0]));
        assert!(close(edge_frames(2.0), &[1.0, 1.2, 1.4, 1.6, 1.8, 2.0]));
        assert!(close(edge_frames(0.4), &[0.0, 0.2, 0.4]));
    }
}
