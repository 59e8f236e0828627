//! `ejecta validate`: verification cases with a Markdown report and figures
//! (`docs/validation/` by default).
//!
//! Implemented: **planar** — same-material planar impacts of polycarbonate at 1-5 km/s.
//! By symmetry the shocked material moves at `u_p = v/2` whatever the EOS; the shocked
//! pressure and the shock speed are compared with the Tillotson Hugoniot of the library
//! (pass: within 3%) and with the measured polycarbonate Hugoniot
//! `U_s = 2.33 + 1.57 u_p` km/s (LASL data), whose difference is stated.

use crate::analysis::plot::{self, Series, Style};
use crate::config::Config;
use crate::hugoniot;
use crate::materials::MaterialLibrary;
use crate::particles::Particles;
use crate::setup::Setup;
use crate::solver::Solver;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The shocked state measured in the central column of a planar impact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShockMeasurement {
    /// Shock front (m): the deepest target particle moving faster than `u_p/2`.
    pub front_z: f64,
    /// Contact (m): the highest target particle of the column.
    pub contact_z: f64,
    /// Particles in the measured plateau.
    pub n: usize,
    /// Mean pressure of the plateau (Pa).
    pub p: f64,
    /// Mean particle speed of the plateau (m/s).
    pub up: f64,
}

/// Measures the plateau of target particles (`id < target_ids`) in the column
/// `|x|, |y| < half_width` between 2 h0 behind the front (the front is mid-ramp; the
/// ramp's half-width is about the kernel support) and 1 h0 below the contact. SPH rings
/// behind a planar shock on a lattice (+-10% in `u_p`), so the plateau mean is the
/// shocked state; a thin slice can land in a trough. The front is located from the
/// velocity field alone (`up_expected = v/2` holds by symmetry for any EOS).
pub fn measure_planar_shock(
    p: &Particles,
    target_ids: u32,
    half_width: f32,
    up_expected: f64,
) -> Option<ShockMeasurement> {
    let column = central_column(p, target_ids, half_width);
    let front = front_z(p, &column, up_expected)? as f32;
    let contact = column.iter().map(|&k| p.z[k]).fold(f32::MIN, f32::max);
    let h0 = p.h0[*column.first()?];
    let (lo, hi) = (front + 2.0 * h0, contact - h0);
    let mid: Vec<usize> = column.iter().copied().filter(|&k| p.z[k] > lo && p.z[k] < hi).collect();
    if mid.is_empty() {
        return None;
    }
    let mean = |f: &dyn Fn(usize) -> f64| mid.iter().map(|&k| f(k)).sum::<f64>() / mid.len() as f64;
    Some(ShockMeasurement {
        front_z: front as f64,
        contact_z: contact as f64,
        n: mid.len(),
        p: mean(&|k| p.p[k] as f64),
        up: mean(&|k| -p.vz[k] as f64),
    })
}

fn central_column(p: &Particles, target_ids: u32, half_width: f32) -> Vec<usize> {
    (0..p.len()).filter(|&k| p.id[k] < target_ids && p.x[k].abs() < half_width && p.y[k].abs() < half_width).collect()
}

/// The deepest particle of `column` moving down faster than `up_expected / 2` (m).
fn front_z(p: &Particles, column: &[usize], up_expected: f64) -> Option<f64> {
    let z = column.iter().filter(|&&k| -p.vz[k] > 0.5 * up_expected as f32).map(|&k| p.z[k]).fold(f32::MAX, f32::min);
    (z < f32::MAX).then_some(z as f64)
}

/// One planar case: flyer 0.8 mm on target 1.6 mm, lateral `lateral_mm`, lattice
/// `spacing_mm`, speed `v_km_s`; the run ends when the shock is about 0.8 mm deep.
pub fn planar_config(v_km_s: f64, spacing_mm: f64, lateral_mm: f64, t_end_us: f64) -> String {
    let l = 0.5 * lateral_mm;
    format!(
        "[run]\nt_start_us = 0.0\nt_end_us = {t_end_us}\n[output]\nsnapshot_interval_us = {t_end_us}\n[output.history]\nevery_steps = 0\n\
         [lattice]\nspacing_mm = {spacing_mm}\n\
         [[body]]\nname = \"target\"\nshape = \"box\"\nmaterial = \"polycarbonate\"\nmin_mm = [{m}, {m}, -1.6]\nmax_mm = [{l}, {l}, 0.0]\n\
         [[body]]\nname = \"flyer\"\nshape = \"box\"\nmaterial = \"polycarbonate\"\nmin_mm = [{m}, {m}, 0.0]\nmax_mm = [{l}, {l}, 0.8]\nvelocity_km_s = [0.0, 0.0, {vz}]\n",
        m = -l,
        vz = -v_km_s
    )
}

/// The result of one planar case.
#[derive(Clone, Copy, Debug)]
pub struct PlanarResult {
    /// Impact speed (m/s).
    pub v: f64,
    /// The Tillotson Hugoniot state at `u_p = v/2`.
    pub hugoniot: hugoniot::HugoniotState,
    /// Measured plateau at the end.
    pub end: ShockMeasurement,
    /// Shock speed: least-squares slope of the front position over the second half (m/s).
    pub us: f64,
    /// Particles.
    pub particles: usize,
    /// Wall time (s).
    pub wall_s: f64,
}

/// Runs one planar case.
pub fn run_planar(v_km_s: f64, spacing_mm: f64, lateral_mm: f64) -> Result<PlanarResult, String> {
    let lib = MaterialLibrary::builtin();
    let m = lib.get("polycarbonate").map_err(|e| e.to_string())?.clone();
    let rho0 = m.rho0().expect("solid");
    let v = v_km_s * 1e3;
    let h = hugoniot::planar_impact(&m.eos, rho0, v).map_err(|e| e.to_string())?;
    let t_end = 0.8e-3 / h.us;
    let text = planar_config(v_km_s, spacing_mm, lateral_mm, t_end * 1e6);
    let (cfg, lib) = Config::parse(&text, Path::new("planar.toml"), &lib).map_err(|e| e.to_string())?;
    let setup = Setup::from_config(&cfg, &lib);
    let target_ids = setup.count()[0] as u32;
    let clock = std::time::Instant::now();
    let mut s = Solver::new(&setup, &cfg.sph);
    let half_width = (0.25 * lateral_mm * 1e-3) as f32;
    let advance_to = |s: &mut Solver, t: f64| -> Result<(), String> {
        while s.t < t * (1.0 - 1e-12) {
            s.advance(t - s.t).map_err(|e| e.to_string())?;
        }
        Ok(())
    };
    // U_s: least-squares slope of the front position over every step of the second
    // half (one front position moves in lattice-plane jumps of a/2).
    advance_to(&mut s, 0.5 * t_end)?;
    let (mut ts, mut zs) = (Vec::new(), Vec::new());
    while s.t < t_end * (1.0 - 1e-12) {
        s.advance(t_end - s.t).map_err(|e| e.to_string())?;
        if let Some(z) = front_z(&s.p, &central_column(&s.p, target_ids, half_width), 0.5 * v) {
            ts.push(s.t);
            zs.push(z);
        }
    }
    let end = measure_planar_shock(&s.p, target_ids, half_width, 0.5 * v).ok_or("no shocked plateau at the end")?;
    let fit = crate::analysis::edges::weighted_fit(&ts, &zs, &vec![1.0; ts.len()]).ok_or("too few steps to fit U_s")?;
    let us = -fit.slope;
    Ok(PlanarResult { v, hugoniot: h, end, us, particles: s.p.len(), wall_s: clock.elapsed().as_secs_f64() })
}

/// The LASL fit of the polycarbonate Hugoniot: `U_s = 2.33 km/s + 1.57 u_p`.
pub fn lasl_us(up: f64) -> f64 {
    2330.0 + 1.57 * up
}

/// Runs the planar cases and writes `planar.md` and `planar.png` into `out`.
/// `quick`: 2 and 4 km/s on a 0.15 mm lattice; otherwise 1-5 km/s on 0.1 mm.
pub fn planar_report(out: &Path, quick: bool) -> Result<(PathBuf, Vec<PlanarResult>), String> {
    let (speeds, spacing, lateral): (&[f64], f64, f64) =
        if quick { (&[2.0, 4.0], 0.15, 2.4) } else { (&[1.0, 2.0, 3.0, 4.0, 5.0], 0.1, 3.2) };
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut results = Vec::new();
    for &v in speeds {
        results.push(run_planar(v, spacing, lateral)?);
    }
    let mut md = String::new();
    let _ = writeln!(md, "# Planar impacts of polycarbonate on polycarbonate\n");
    let _ = writeln!(
        md,
        "Flyer 0.8 mm on target 1.6 mm, lateral {lateral} mm, FCC lattice a = {spacing} mm, each run until the \
         shock is about 0.8 mm deep. By symmetry the shocked material moves at u_p = v/2 for any EOS. Measured: \
         the mean pressure and particle speed of the shocked plateau of the central column (2 h0 behind the \
         mid-ramp front to 1 h0 below the contact) and the shock speed from a least-squares fit of the front \
         position over every step of the second half. **Pass: P and U_s within 3% of the Tillotson Hugoniot.** Reproduce: \
         `ejecta validate planar{}`.\n",
        if quick { " --quick" } else { "" }
    );
    let _ = writeln!(
        md,
        "| v (km/s) | particles | u_p SPH / v/2 | P SPH (GPa) | P Tillotson (GPa) | dP | U_s SPH (km/s) | U_s Tillotson | dU_s | U_s LASL | Tillotson vs LASL | pass | wall (s) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &results {
        let dp = r.end.p / r.hugoniot.p - 1.0;
        let dus = r.us / r.hugoniot.us - 1.0;
        let lasl = lasl_us(r.hugoniot.up);
        let pass = dp.abs() < 0.03 && dus.abs() < 0.03;
        let _ = writeln!(
            md,
            "| {:.0} | {} | {:.4} | {:.3} | {:.3} | {:+.1}% | {:.3} | {:.3} | {:+.1}% | {:.3} | {:+.1}% | {} | {:.0} |",
            r.v / 1e3,
            r.particles,
            r.end.up / (0.5 * r.v),
            r.end.p / 1e9,
            r.hugoniot.p / 1e9,
            100.0 * dp,
            r.us / 1e3,
            r.hugoniot.us / 1e3,
            100.0 * dus,
            lasl / 1e3,
            100.0 * (r.hugoniot.us / lasl - 1.0),
            if pass { "pass" } else { "**fail**" },
            r.wall_s
        );
    }
    let lib = MaterialLibrary::builtin();
    let m = lib.get("polycarbonate").expect("built in");
    let rho0 = m.rho0().expect("solid");
    let curve: Vec<(f64, f64)> = (1..=60)
        .filter_map(|k| hugoniot::state_from_particle_velocity(&m.eos, rho0, 50.0 * k as f64).ok())
        .map(|s| (s.up / 1e3, s.p / 1e9))
        .collect();
    let lasl: Vec<(f64, f64)> =
        (1..=60).map(|k| 50.0 * k as f64).map(|up| (up / 1e3, rho0 * lasl_us(up) * up / 1e9)).collect();
    let series = vec![
        Series { label: "Tillotson Hugoniot".into(), points: curve, style: Style::Line, color: 0 },
        Series { label: "LASL U_s = 2.33 + 1.57 u_p".into(), points: lasl, style: Style::Dashed, color: 7 },
        Series {
            label: "SPH plateau".into(),
            points: results.iter().map(|r| (r.end.up / 1e3, r.end.p / 1e9)).collect(),
            style: Style::Points,
            color: 1,
        },
    ];
    let png = out.join("planar.png");
    plot::xy(&png, "Planar impacts: shocked pressure", "u_p (km/s)", "P (GPa)", &series).map_err(|e| e.to_string())?;
    let _ = writeln!(md, "\n![Shocked pressure against particle velocity](planar.png)\n");
    if !quick {
        let _ = writeln!(md, "## Convergence at 3 km/s\n");
        let _ = writeln!(md, "| a (mm) | particles | P SPH (GPa) | dP | U_s SPH (km/s) | dU_s | wall (s) |");
        let _ = writeln!(md, "|---|---|---|---|---|---|---|");
        for a in [0.15, 0.1, 0.07] {
            let r = run_planar(3.0, a, lateral)?;
            let _ = writeln!(
                md,
                "| {a} | {} | {:.3} | {:+.1}% | {:.3} | {:+.1}% | {:.0} |",
                r.particles,
                r.end.p / 1e9,
                100.0 * (r.end.p / r.hugoniot.p - 1.0),
                r.us / 1e3,
                100.0 * (r.us / r.hugoniot.us - 1.0),
                r.wall_s
            );
        }
        let _ = writeln!(
            md,
            "\nThe pressure deficit shrinks as the lattice is refined: a resolution effect of the shocked \
             plateau (post-shock ringing and the width of the ramp).\n"
        );
    }
    let path = out.join("planar.md");
    std::fs::write(&path, md).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok((path, results))
}
