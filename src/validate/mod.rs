//! `ejecta validate`: verification cases with a Markdown report and figures
//! (`docs/validation/` by default).
//!
//! Implemented: **planar** — same-material planar impacts of polycarbonate at 1-5 km/s.
//! By symmetry the shocked material moves at `u_p = v/2` whatever the EOS; the shocked
//! pressure and the shock speed are compared with the Tillotson Hugoniot of the library
//! (pass: within 3%) and with the measured polycarbonate Hugoniot
//! `U_s = 2.33 + 1.57 u_p` km/s (LASL data), whose difference is stated.

pub mod contact;
pub mod noh;

use crate::analysis::plot::{self, Series, Style};
use crate::config::Config;
use crate::particles::Particles;
use crate::physics::hugoniot;
use crate::physics::materials::MaterialLibrary;
use crate::setup::Setup;
use crate::solver::{Planes, Solver, Start};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Why a verification case could not run or write its report.
#[derive(Debug, thiserror::Error)]
pub enum ValidateError {
    /// The case's config.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A material of the case.
    #[error(transparent)]
    Material(#[from] crate::physics::materials::MaterialError),
    /// The reference Hugoniot state.
    #[error(transparent)]
    Hugoniot(#[from] hugoniot::HugoniotError),
    /// The simulation stopped.
    #[error(transparent)]
    NonFinite(#[from] crate::solver::NonFinite),
    /// A plot of the report.
    #[error(transparent)]
    Plot(#[from] crate::analysis::AnalysisError),
    /// A report file or directory.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The case's state is not what its measurement needs.
    #[error("{0}")]
    Case(String),
}

/// The [`ValidateError::Io`] of `path`.
fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ValidateError + '_ {
    move |source| ValidateError::Io { path: path.to_owned(), source }
}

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
/// velocity field alone (`up_expected = v/2` holds by symmetry for any EOS). `h0` is the
/// particles' initial smoothing length.
pub fn measure_planar_shock(
    p: &Particles,
    h0: f32,
    target_ids: u32,
    half_width: f32,
    up_expected: f64,
) -> Option<ShockMeasurement> {
    let column = central_column(p, target_ids, half_width);
    let front = front_z(p, &column, up_expected)? as f32;
    let contact = column.iter().map(|&k| p.z[k]).fold(f32::MIN, f32::max);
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

/// A verification case's config, built into the binary from `configs/verify/` (so that
/// `ejecta validate` runs from any directory), with its material library.
fn case_config(name: &str, text: &str) -> Result<(Config, MaterialLibrary), ValidateError> {
    Ok(Config::parse(text, Path::new(&format!("configs/verify/{name}.toml")), &MaterialLibrary::builtin())?)
}

/// Sets the end time (s) of a case and its single snapshot there.
fn set_end(cfg: &mut Config, t_end: f64) {
    cfg.run.t_end_us = t_end * 1e6;
    cfg.output.snapshot_interval_us = t_end * 1e6;
}

/// `configs/verify/planar.toml` for one case: a target slab 1.6 mm deep under a flyer
/// slab 0.8 mm thick, both `lateral_mm` square, lattice `spacing_mm`, the flyer at
/// `v_km_s` until `t_end` (s).
pub fn planar_config(
    v_km_s: f64,
    spacing_mm: f64,
    lateral_mm: f64,
    t_end: f64,
) -> Result<(Config, MaterialLibrary), ValidateError> {
    let (mut cfg, lib) = case_config("planar", include_str!("../../configs/verify/planar.toml"))?;
    let l = 0.5 * lateral_mm;
    set_end(&mut cfg, t_end);
    cfg.lattice = Some(crate::config::LatticeSection { spacing_mm });
    let [target, flyer] = &mut cfg.bodies[..] else {
        return Err(ValidateError::Case("configs/verify/planar.toml: expected two bodies".into()));
    };
    (target.min_mm, target.max_mm) = (Some([-l, -l, -1.6]), Some([l, l, 0.0]));
    (flyer.min_mm, flyer.max_mm) = (Some([-l, -l, 0.0]), Some([l, l, 0.8]));
    flyer.velocity_km_s = [0.0, 0.0, -v_km_s];
    cfg.validate(&lib)?;
    Ok((cfg, lib))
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

/// A line on stderr as each simulation of a report ends: the reports run for minutes
/// (`validate contact` and `noh` about 15 each) and say how far they have got.
fn progress(case: &str, what: std::fmt::Arguments<'_>, particles: usize, wall_s: f64) {
    eprintln!("{case}: {what} done ({particles} particles, {wall_s:.0} s)");
}

/// Runs one planar case.
pub fn run_planar(v_km_s: f64, spacing_mm: f64, lateral_mm: f64) -> Result<PlanarResult, ValidateError> {
    let lib = MaterialLibrary::builtin();
    let m = lib.get("polycarbonate")?.clone();
    let rho0 = m.rho0().expect("solid");
    let v = v_km_s * 1e3;
    let h = hugoniot::planar_impact(&m.eos, rho0, v)?;
    let t_end = 0.8e-3 / h.us;
    let (cfg, lib) = planar_config(v_km_s, spacing_mm, lateral_mm, t_end)?;
    let setup = Setup::from_config(&cfg, &lib);
    let target_ids = setup.count()[0] as u32;
    let clock = std::time::Instant::now();
    let mut s = Solver::new(&setup, &cfg.sph);
    let half_width = (0.25 * lateral_mm * 1e-3) as f32;
    // U_s: least-squares slope of the front position over every step of the second
    // half (one front position moves in lattice-plane jumps of a/2).
    advance_to(&mut s, 0.5 * t_end)?;
    let (mut ts, mut zs) = (Vec::new(), Vec::new());
    while s.t < t_end * (1.0 - 1e-12) {
        s.advance(t_end - s.t)?;
        if let Some(z) = front_z(&s.p, &central_column(&s.p, target_ids, half_width), 0.5 * v) {
            ts.push(s.t);
            zs.push(z);
        }
    }
    let end = measure_planar_shock(&s.p, s.params.h0, target_ids, half_width, 0.5 * v)
        .ok_or_else(|| ValidateError::Case("no shocked plateau at the end".into()))?;
    let fit = crate::analysis::edges::weighted_fit(&ts, &zs, &vec![1.0; ts.len()])
        .ok_or_else(|| ValidateError::Case("too few steps to fit U_s".into()))?;
    let us = -fit.slope;
    let wall_s = clock.elapsed().as_secs_f64();
    progress("planar", format_args!("{v_km_s} km/s on a = {spacing_mm} mm"), s.p.len(), wall_s);
    Ok(PlanarResult { v, hugoniot: h, end, us, particles: s.p.len(), wall_s })
}

/// The LASL fit of the polycarbonate Hugoniot: `U_s = 2.33 km/s + 1.57 u_p`.
pub fn lasl_us(up: f64) -> f64 {
    2330.0 + 1.57 * up
}

/// Runs the planar cases and writes `planar.md` and `planar.png` into `out`.
/// `quick`: 2 and 4 km/s on a 0.15 mm lattice; otherwise 1-5 km/s on 0.1 mm.
pub fn planar_report(out: &Path, quick: bool) -> Result<(PathBuf, Vec<PlanarResult>), ValidateError> {
    let (speeds, spacing, lateral): (&[f64], f64, f64) =
        if quick { (&[2.0, 4.0], 0.15, 2.4) } else { (&[1.0, 2.0, 3.0, 4.0, 5.0], 0.1, 3.2) };
    std::fs::create_dir_all(out).map_err(io(out))?;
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
        "| v (km/s) | particles | u_p SPH / v/2 | P SPH (GPa) | P Tillotson (GPa) | dP | P Tillotson at u_p SPH | dP at u_p SPH | U_s SPH (km/s) | U_s Tillotson | dU_s | U_s LASL | Tillotson vs LASL | pass | wall (s) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let lib = MaterialLibrary::builtin();
    let m = lib.get("polycarbonate").expect("built in");
    let rho0 = m.rho0().expect("solid");
    // The Hugoniot pressure at the plateau's own particle speed: what the EOS gives the
    // state the plateau's kinematics reached.
    let at_up: Vec<f64> = results
        .iter()
        .map(|r| hugoniot::state_from_particle_velocity(&m.eos, rho0, r.end.up).map_or(f64::NAN, |s| s.p))
        .collect();
    for (r, &p_up) in results.iter().zip(&at_up) {
        let dp = r.end.p / r.hugoniot.p - 1.0;
        let dus = r.us / r.hugoniot.us - 1.0;
        let lasl = lasl_us(r.hugoniot.up);
        let pass = dp.abs() < 0.03 && dus.abs() < 0.03;
        let _ = writeln!(
            md,
            "| {:.0} | {} | {:.4} | {:.3} | {:.3} | {:+.1}% | {:.3} | {:+.1}% | {:.3} | {:.3} | {:+.1}% | {:.3} | {:+.1}% | {} | {:.0} |",
            r.v / 1e3,
            r.particles,
            r.end.up / (0.5 * r.v),
            r.end.p / 1e9,
            r.hugoniot.p / 1e9,
            100.0 * dp,
            p_up / 1e9,
            100.0 * (r.end.p / p_up - 1.0),
            r.us / 1e3,
            r.hugoniot.us / 1e3,
            100.0 * dus,
            lasl / 1e3,
            100.0 * (r.hugoniot.us / lasl - 1.0),
            if pass { "pass" } else { "**fail**" },
            r.wall_s
        );
    }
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
    plot::xy(&png, "Planar impacts: shocked pressure", "u_p (km/s)", "P (GPa)", &series)?;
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
             plateau (post-shock ringing and the width of the ramp). The plateau's particle speed lies up to \
             {:.1}% below v/2; at its own u_p its pressure is within {:.1}% of the Hugoniot (the table's \
             `dP at u_p SPH`).\n",
            results.iter().map(|r| 100.0 * (1.0 - r.end.up / (0.5 * r.v))).fold(0.0, f64::max),
            results.iter().zip(&at_up).map(|(r, p_up)| 100.0 * (r.end.p / p_up - 1.0).abs()).fold(0.0, f64::max)
        );
    }
    let path = out.join("planar.md");
    std::fs::write(&path, md).map_err(io(&path))?;
    Ok((path, results))
}

/// A gas case's config (`configs/verify/sedov.toml` or `noh.toml`: one body of ideal
/// gas, kernel-sum density, asymmetric energy equation) on an FCC lattice `a_m` (m),
/// ending at `t_end` (s).
fn gas_config(name: &str, text: &str, t_end: f64, a_m: f64) -> Result<(Config, MaterialLibrary), ValidateError> {
    let (mut cfg, lib) = case_config(name, text)?;
    set_end(&mut cfg, t_end);
    cfg.lattice = Some(crate::config::LatticeSection { spacing_mm: a_m * 1e3 });
    cfg.validate(&lib)?;
    Ok((cfg, lib))
}

/// Builds a gas case on the kept side of `planes`; `prepare` edits the initial
/// particles (energy deposit, velocities).
fn gas_solver(
    (cfg, lib): (Config, MaterialLibrary),
    planes: Planes,
    prepare: impl FnOnce(&mut Particles),
) -> Result<Solver, ValidateError> {
    let setup = Setup::from_config(&cfg, &lib).with_planes(planes).map_err(ValidateError::Case)?;
    let mut p = setup.build(cfg.sph.eta);
    prepare(&mut p);
    Ok(Solver::from_setup(&setup, &cfg.sph, Start::Initial(p)).expect("the set-up's own particles"))
}

/// Advances `s` to exactly `t` (s).
fn advance_to(s: &mut Solver, t: f64) -> Result<(), ValidateError> {
    while s.t < t * (1.0 - 1e-12) {
        s.advance(t - s.t)?;
    }
    Ok(())
}

/// Radial bins of width `dr` about the origin: per bin the mean radius, density (of
/// `rho`, one value per stored particle: `s.p.rho` or a diagnostic of it), radial
/// velocity and pressure of the simulated particles (empty bins are left out; mirror
/// ghosts, which repeat particles near a plane, are not counted).
pub fn radial_profile(s: &Solver, rho: &[f32], dr: f64, r_max: f64) -> Vec<[f64; 4]> {
    let nb = (r_max / dr).ceil() as usize;
    let mut acc = vec![[0.0f64; 5]; nb];
    let (p, n_real) = (&s.p, s.real_count() as u32);
    // The store holds the ghosts among the simulated particles (Morton order).
    for k in (0..p.len()).filter(|&k| p.id[k] < n_real) {
        let (x, y, z) = (p.x[k] as f64, p.y[k] as f64, p.z[k] as f64);
        let r = (x * x + y * y + z * z).sqrt();
        let b = (r / dr) as usize;
        if b >= nb {
            continue;
        }
        let vr = if r > 0.0 { (x * p.vx[k] as f64 + y * p.vy[k] as f64 + z * p.vz[k] as f64) / r } else { 0.0 };
        let a = &mut acc[b];
        a[0] += 1.0;
        a[1] += r;
        a[2] += rho[k] as f64;
        a[3] += vr;
        a[4] += p.p[k] as f64;
    }
    acc.iter().filter(|a| a[0] > 0.0).map(|a| [a[1] / a[0], a[2] / a[0], a[3] / a[0], a[4] / a[0]]).collect()
}

/// The shock radius of a binned density profile: the middle of the steepest descent
/// beyond the peak. SPH spreads the jump over about `2h` with a symmetric kernel, so the
/// steepest point of the smeared front stays at the jump while the peak falls short of
/// the exact compression (the peak lies inside the shock, a half-peak level outside).
pub fn shock_radius_steepest(profile: &[[f64; 4]]) -> Option<f64> {
    let peak = profile.iter().enumerate().max_by(|a, b| a.1[1].total_cmp(&b.1[1]))?.0;
    profile[peak..]
        .windows(2)
        .map(|w| ((w[1][1] - w[0][1]) / (w[1][0] - w[0][0]), 0.5 * (w[0][0] + w[1][0])))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, r)| r)
}

/// Writes a radial profile `[r, rho, v_r, P]` beside the exact state as CSV.
fn write_profile(
    path: &Path,
    profile: &[[f64; 4]],
    exact: impl Fn(f64) -> (f64, f64, f64),
) -> Result<(), ValidateError> {
    let mut csv = String::from("r_m,rho_sph,v_r_sph,p_sph,rho_exact,v_r_exact,p_exact\n");
    for b in profile {
        let (rho, v, p) = exact(b[0]);
        let _ = writeln!(csv, "{:.5},{:.5e},{:.5e},{:.5e},{:.5e},{:.5e},{:.5e}", b[0], b[1], b[2], b[3], rho, v, p);
    }
    std::fs::write(path, csv).map_err(io(path))
}

/// One measurement time of the Sedov case.
#[derive(Clone, Copy, Debug)]
pub struct SedovPoint {
    /// Time (s).
    pub t: f64,
    /// Self-similar shock radius (m).
    pub r_exact: f64,
    /// SPH shock radius (m), [`shock_radius_steepest`].
    pub r_sph: f64,
    /// Peak binned SPH density over `rho1`.
    pub peak: f64,
}

/// The Sedov run.
#[derive(Clone, Debug)]
pub struct SedovResult {
    /// The three measurement times.
    pub points: Vec<SedovPoint>,
    /// Final radial profile `[r, rho, v_r, P]`.
    pub profile: Vec<[f64; 4]>,
    /// Relative total-energy change over the run.
    pub energy_drift: f64,
    /// Particles.
    pub particles: usize,
    /// Smoothing length of the undisturbed gas (m).
    pub h0: f64,
    /// Wall time (s).
    pub wall_s: f64,
    /// Its formulation.
    pub form: SedovForm,
}

/// The `[sph]` of a Sedov run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SedovForm {
    /// The case's own (`configs/verify/sedov.toml`): kernel-sum density, asymmetric
    /// energy equation.
    Case = 0,
    /// The impact configs' `[sph]`: continuity density in the hybrid form from a
    /// kernel-sum start, the symmetric energy equation.
    Impact = 1,
    /// [`SedovForm::Impact`] with the density re-initialised from the kernel sum every
    /// [`REINIT_STEPS`] steps (`sph.density_reinit_steps`).
    ImpactReinit = 2,
}

impl SedovForm {
    /// The report's description of the formulation.
    pub fn label(self) -> &'static str {
        match self {
            SedovForm::Case => "the case's own formulation",
            SedovForm::Impact => {
                "the impact configs' formulation (`[sph]` defaults: continuity density in the hybrid form from a \
                 kernel-sum start, the symmetric energy equation)"
            }
            SedovForm::ImpactReinit => {
                "the impact configs' formulation with a kernel-sum re-initialisation of the density every 10 steps \
                 (`density_reinit_steps = 10`)"
            }
        }
    }
}

/// Steps between the kernel-sum re-initialisations of the candidates that take them
/// (`sph.density_reinit_steps`) in the contact, Sedov and Noh reports, whose labels say 10.
pub const REINIT_STEPS: u64 = 10;

/// Sedov-Taylor blast: `E = 1 J` in a unit cube of gas (`rho1 = 1 kg/m^3`, cold:
/// `u = 1e-6 J/kg`), deposited with kernel weights `W(r, h0)` over the particles within
/// `2 h0` of the centre; measured when the exact shock is at 0.2, 0.275 and 0.35 m
/// (inside the cube's half-width 0.5 m).
pub fn run_sedov(a_m: f64, form: SedovForm) -> Result<SedovResult, ValidateError> {
    let (e, rho1) = (1.0, 1.0);
    let sedov = crate::physics::analytic::Sedov::new(5.0 / 3.0);
    let time_at = |r: f64| ((r / sedov.xi0).powi(5) * rho1 / e).sqrt();
    let t_end = time_at(0.35);
    let mut case = gas_config("sedov", include_str!("../../configs/verify/sedov.toml"), t_end, a_m)?;
    if form != SedovForm::Case {
        let density_reinit_steps = if form == SedovForm::ImpactReinit { REINIT_STEPS } else { 0 };
        case.0.sph = crate::config::SphSection { density_reinit_steps, ..Default::default() };
    }
    let clock = std::time::Instant::now();
    let mut deposited = Ok(());
    let mut s = gas_solver(case, Planes::NONE, |p| {
        // Built, every particle's h is h0.
        let h0 = p.h[0];
        let w: Vec<f32> = (0..p.len())
            .map(|k| ejecta_kernels::kernel::w((p.x[k].powi(2) + p.y[k].powi(2) + p.z[k].powi(2)).sqrt(), h0))
            .collect();
        let norm: f64 = (0..p.len()).map(|k| (p.m[k] * w[k]) as f64).sum();
        if norm <= 0.0 {
            deposited = Err(ValidateError::Case("no particle within 2 h0 of the centre".into()));
            return;
        }
        for (k, wk) in w.iter().enumerate() {
            p.u[k] += (e * *wk as f64 / norm) as f32;
        }
    })?;
    deposited?;
    let e0 = s.diagnostics().e_tot();
    let h0 = s.params.h0 as f64;
    let mut points = Vec::new();
    let mut profile = Vec::new();
    for r in [0.2, 0.275, 0.35] {
        let t = time_at(r);
        advance_to(&mut s, t)?;
        profile = radial_profile(&s, &s.p.rho, 0.25 * a_m, 0.5);
        let r_sph = shock_radius_steepest(&profile)
            .ok_or_else(|| ValidateError::Case("no shock front in the density profile".into()))?;
        let peak = profile.iter().map(|b| b[1]).fold(0.0, f64::max) / rho1;
        points.push(SedovPoint { t, r_exact: sedov.shock_radius(e, rho1, t), r_sph, peak });
    }
    let energy_drift = s.diagnostics().e_tot() / e0 - 1.0;
    let wall_s = clock.elapsed().as_secs_f64();
    progress("sedov", format_args!("{form:?} formulation on a = {:.0} mm", a_m * 1e3), s.p.len(), wall_s);
    Ok(SedovResult { points, profile, energy_drift, particles: s.p.len(), h0, wall_s, form })
}

/// The Sedov table of `r` (a row per time with pass or fail), its energy change and
/// wall time, into `md`.
fn sedov_table(md: &mut String, r: &SedovResult) {
    let _ = writeln!(md, "| t (ms) | R exact (m) | R SPH (m) | difference | peak rho/rho1 (exact 4) | pass |");
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    for p in &r.points {
        let d = p.r_sph / p.r_exact - 1.0;
        let _ = writeln!(
            md,
            "| {:.2} | {:.4} | {:.4} | {:+.1}% | {:.2} | {} |",
            p.t * 1e3,
            p.r_exact,
            p.r_sph,
            100.0 * d,
            p.peak,
            if d.abs() < 0.03 { "pass" } else { "**fail**" }
        );
    }
    let _ = writeln!(md, "\nTotal energy change over the run: {:+.2e}. Wall time {:.0} s.\n", r.energy_drift, r.wall_s);
}

/// Runs the Sedov case and writes `sedov.md` and its profile plots into `out`.
/// `quick`: lattice a = 40 mm (62,500 particles), otherwise 20 mm (500,000). Runs the
/// case's own formulation, the impact configs' and that with the kernel-sum
/// re-initialisation; returns the three.
pub fn sedov_report(out: &Path, quick: bool) -> Result<(PathBuf, [SedovResult; 3]), ValidateError> {
    let a = if quick { 0.04 } else { 0.02 };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let r = run_sedov(a, SedovForm::Case)?;
    let impact = run_sedov(a, SedovForm::Impact)?;
    let reinit = run_sedov(a, SedovForm::ImpactReinit)?;
    let sedov = crate::physics::analytic::Sedov::new(5.0 / 3.0);
    let mut md = String::new();
    let _ = writeln!(md, "# Sedov-Taylor point blast, 3D, gamma = 5/3\n");
    let _ = writeln!(
        md,
        "E = 1 J deposited with kernel weights within 2 h0 of the centre of a 1 m cube of cold ideal gas \
         (rho1 = 1 kg/m^3, u = 1e-6 J/kg), FCC lattice a = {} mm, {} particles, h0 = {:.1} mm; kernel-sum density \
         and the asymmetric energy equation (`[sph] density = \"summation\"`, `energy_equation = \"asymmetric\"`). \
         The exact solution is integrated in the project (`src/physics/analytic.rs`): xi0 = {:.4} (literature 1.1517). \
         SPH shock radius: the middle of the steepest descent of the density profile (bins of a/4) beyond its peak, where a kernel-smeared jump keeps the position of the exact one (the peak lies inside it, a half-peak level outside). \
         **Pass: within 3% of R = xi0 (E t^2/rho1)^(1/5) at all three times.** Reproduce: `ejecta validate sedov{}`.\n",
        a * 1e3,
        r.particles,
        r.h0 * 1e3,
        sedov.xi0,
        if quick { " --quick" } else { "" }
    );
    sedov_table(&mut md, &r);
    for run in [&impact, &reinit] {
        let _ = writeln!(md, "With {}, the same case and criterion:\n", run.form.label());
        sedov_table(&mut md, run);
    }
    let t = r.points.last().expect("three points").t;
    let exact: Vec<[f64; 4]> = (1..=400)
        .map(|k| {
            let rr = 0.5 * k as f64 / 400.0;
            let (rho, v, p) = sedov.state(1.0, 1.0, t, rr);
            [rr, rho, v, p]
        })
        .collect();
    for (name, col, label) in
        [("rho", 1, "density (kg/m^3)"), ("v", 2, "radial velocity (m/s)"), ("p", 3, "pressure (Pa)")]
    {
        let series = vec![
            Series {
                label: "self-similar".into(),
                points: exact.iter().map(|b| (b[0], b[col])).collect(),
                style: Style::Line,
                color: 0,
            },
            Series {
                label: "SPH (radial bins)".into(),
                points: r.profile.iter().map(|b| (b[0], b[col])).collect(),
                style: Style::Points,
                color: 1,
            },
        ];
        let png = out.join(format!("sedov_{name}.png"));
        let title = format!("Sedov blast at t = {:.1} ms: {label}", t * 1e3);
        plot::xy(&png, &title, "r (m)", label, &series)?;
        let _ = writeln!(md, "![{label}](sedov_{name}.png)\n");
    }
    write_profile(&out.join("sedov_profile.csv"), &r.profile, |rr| sedov.state(1.0, 1.0, t, rr))?;
    let path = out.join("sedov.md");
    std::fs::write(&path, md).map_err(io(&path))?;
    Ok((path, [r, impact, reinit]))
}
