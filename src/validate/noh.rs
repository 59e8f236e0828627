//! The Noh implosion (docs/validation/noh.md): a ball of cold ideal gas streaming at
//! `v0` towards its centre, simulated in the quarter `x, y >= 0` (the case is its own
//! mirror image about both planes) and measured against the exact solution
//! ([`crate::physics::analytic::Noh`]) in the gas case's own formulation and in the
//! impact configs' with conductivity.

use super::{
    ValidateError, advance_to, gas_config, gas_solver, io, radial_profile, shock_radius_steepest, write_profile,
};
use crate::analysis::plot::{self, Series, Style};
use crate::physics::analytic::Noh;
use crate::solver::{Planes, Solver};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The exact case: gamma = 5/3, rho0 = 1 kg/m^3, v0 = 1 m/s.
const NOH: Noh = Noh { gamma: 5.0 / 3.0, rho0: 1.0, v0: 1.0 };

/// The wall-heating zone about the centre, in smoothing lengths of the shocked gas: the
/// plateau is measured outside `3 x 2h`.
const WALL_ZONE_H: f64 = 6.0;

/// Lattice, ball and measurement times of a Noh run.
#[derive(Clone, Copy, Debug)]
pub struct NohCase {
    /// FCC lattice spacing (m).
    pub a_m: f64,
    /// Radius of the ball (m): its free edge, at `radius - v0 t`, must stay well outside
    /// the shock at `t/3`.
    pub radius_m: f64,
    /// The measurement times (s).
    pub times: [f64; 3],
    /// The viscosity's quadratic coefficient `beta` (2, the paper's).
    pub beta: f64,
}

/// The finer lattices of the report's convergence section (m): the impact default with
/// conductivity on a = 28 and 20 mm, 2.9 and 7.9 times the particles of 40 mm.
const REFINED_A_M: [f64; 2] = [0.028, 0.02];

/// The viscosity's quadratic coefficients of the report's section on the under-dense
/// core, beside the paper's 2: the impact default with conductivity on the report's
/// lattice.
const SCANNED_BETA: [f64; 2] = [1.0, 4.0];

impl NohCase {
    /// The report's case: a = 40 mm, radius 1.5 m, t = 0.4, 0.6, 0.8 s (the shock at
    /// 0.13-0.27 m, 13-27 compressed spacings); `quick`: a = 60 mm, radius 1 m,
    /// t = 0.2, 0.3, 0.4 s.
    pub fn new(quick: bool) -> Self {
        if quick {
            NohCase { a_m: 0.06, radius_m: 1.0, times: [0.2, 0.3, 0.4], beta: 2.0 }
        } else {
            NohCase { a_m: 0.04, radius_m: 1.5, times: [0.4, 0.6, 0.8], beta: 2.0 }
        }
    }
}

/// The `[sph]` of a Noh run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NohForm {
    /// The gas case's own (`configs/verify/noh.toml`): kernel-sum density, asymmetric
    /// energy equation, no conductivity.
    Case = 0,
    /// The impact configs' `[sph]` (continuity density in the hybrid form from a
    /// kernel-sum start, symmetric energy equation) with conductivity `alpha_u = 1`.
    ImpactConductivity = 1,
    /// [`NohForm::ImpactConductivity`] with the density re-initialised from the kernel
    /// sum every [`super::REINIT_STEPS`] steps.
    ImpactReinit = 2,
}

impl NohForm {
    /// The report's name of the formulation.
    pub fn label(self) -> &'static str {
        match self {
            NohForm::Case => "kernel-sum density, asymmetric energy equation",
            NohForm::ImpactConductivity => {
                "impact default (continuity density in the hybrid form, kernel-sum start) with conductivity alpha_u = 1"
            }
            NohForm::ImpactReinit => {
                "impact default with conductivity alpha_u = 1 and a kernel-sum re-initialisation every 10 steps"
            }
        }
    }
}

/// One measurement time of a Noh run.
#[derive(Clone, Copy, Debug)]
pub struct NohPoint {
    /// Time (s).
    pub t: f64,
    /// Exact shock radius `t/3` (m).
    pub r_exact: f64,
    /// SPH shock radius (m), [`shock_radius_steepest`].
    pub r_sph: f64,
    /// Smoothing length of gas at the exact plateau density, `h0 (rho0/64)^(1/3)` (m).
    pub h_shocked: f64,
    /// The SPH density of the bins between `3 x 2 h_shocked` (outside the
    /// wall-heating zone) and `0.75 r_exact` (exact 64): their mean, lowest and highest;
    /// none while the zone reaches that far.
    pub plateau: Option<Plateau>,
    /// Highest binned SPH density (just behind the front).
    pub peak: f64,
    /// Largest deviation of the binned inflow density from `rho0 (1 + t/r)^2`, over
    /// `R_sph + 4 h0 < r < R_edge - 0.2 m` (a kinematic result SPH must reproduce, out
    /// of the smeared front's reach and the free edge's kernel-sum deficit, the edge at
    /// `R_edge = radius - t`).
    pub inflow_error: f64,
    /// Largest `|v_r|/v0` of the bins inside `0.75 r_exact` (exact: at rest).
    pub inner_speed: f64,
}

impl NohPoint {
    /// The shock radius off `t/3` (relative).
    pub fn radius_error(&self) -> f64 {
        self.r_sph / self.r_exact - 1.0
    }

    /// Pass: the shock radius within 5% of `t/3` and every plateau bin within 5% of 64.
    pub fn passes(&self) -> bool {
        let off = |rho: f64| (rho / NOH.plateau() - 1.0).abs();
        self.radius_error().abs() < 0.05 && self.plateau.is_some_and(|p| off(p.lowest) < 0.05 && off(p.highest) < 0.05)
    }
}

/// The binned SPH density over a plateau window.
#[derive(Clone, Copy, Debug)]
pub struct Plateau {
    /// Mean of the bins.
    pub mean: f64,
    /// Lowest bin.
    pub lowest: f64,
    /// Highest bin.
    pub highest: f64,
}

/// `mean (lowest-highest)`, as the report's tables give it.
impl std::fmt::Display for Plateau {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.1} ({:.1}-{:.1})", self.mean, self.lowest, self.highest)
    }
}

impl Plateau {
    /// The plateau of `bins`, none if there are none.
    fn of(bins: &[f64]) -> Option<Plateau> {
        let mean = bins.iter().sum::<f64>() / bins.len() as f64;
        let (lowest, highest) = bins.iter().fold((f64::MAX, f64::MIN), |(l, h), &b| (l.min(b), h.max(b)));
        (!bins.is_empty()).then_some(Plateau { mean, lowest, highest })
    }
}

/// A Noh run.
#[derive(Clone, Debug)]
pub struct NohResult {
    /// Its formulation.
    pub form: NohForm,
    /// Its FCC lattice spacing (m).
    pub a_m: f64,
    /// Its viscosity's quadratic coefficient.
    pub beta: f64,
    /// The three measurement times.
    pub points: Vec<NohPoint>,
    /// Final radial profile `[r, rho, v_r, P]`.
    pub profile: Vec<[f64; 4]>,
    /// With a continuity density, the plateau at the last time of the density that the
    /// kernel sum of the positions gives ([`Solver::kernel_sum_density`]).
    pub kernel_sum_plateau: Option<Plateau>,
    /// Relative total-energy change over the run.
    pub energy_drift: f64,
    /// Simulated particles (the quarter).
    pub particles: usize,
    /// Wall time (s).
    pub wall_s: f64,
}

impl NohResult {
    /// The measurement at the last time.
    pub fn last(&self) -> NohPoint {
        self.points[self.points.len() - 1]
    }

    /// The jump across the SPH front at the last time: the front's speed `D` between the
    /// first and last times, the inflow density `rho1 = rho0 (1 + v0 t / R_sph)^2` where
    /// the front is (ahead of or behind the exact one), and the post-shock density that
    /// mass conservation across the moving front implies, `rho1 (1 + v0 / D)`.
    pub fn front_jump(&self) -> (f64, f64, f64) {
        let (first, last) = (self.points[0], self.last());
        let speed = (last.r_sph - first.r_sph) / (last.t - first.t);
        let rho1 = NOH.rho0 * (1.0 + NOH.v0 * last.t / last.r_sph).powi(2);
        (speed, rho1, rho1 * (1.0 + NOH.v0 / speed))
    }
}

/// The plateau of a radial profile: its density bins between `lo` (outside the
/// wall-heating zone) and `0.75 r_exact`.
fn plateau_bins(profile: &[[f64; 4]], lo: f64, r_exact: f64) -> Option<Plateau> {
    let inner: Vec<f64> = profile.iter().filter(|b| b[0] > lo && b[0] < 0.75 * r_exact).map(|b| b[1]).collect();
    Plateau::of(&inner)
}

/// The measurements of `s` at its time `t`.
fn measure(s: &Solver, case: &NohCase, t: f64) -> Result<(NohPoint, Vec<[f64; 4]>), ValidateError> {
    let r_exact = NOH.shock_radius(t);
    let profile = radial_profile(s, &s.p.rho, 0.25 * case.a_m, case.radius_m);
    // The gas that the shock stopped first is hot and under-dense, its h large: the
    // zone is measured in the h of the exact plateau, h0 (rho0 / 64)^(1/3).
    let h_shocked = s.params.h0 as f64 * (NOH.rho0 / NOH.plateau()).cbrt();
    let plateau = plateau_bins(&profile, WALL_ZONE_H * h_shocked, r_exact);
    let r_sph = shock_radius_steepest(&profile)
        .ok_or_else(|| ValidateError::Case("no shock front in the density profile".into()))?;
    let peak = profile.iter().map(|b| b[1]).fold(0.0, f64::max);
    // The inflow beyond two kernel supports of the undisturbed gas from the front, and
    // 0.2 m inside the free edge.
    let (front, edge) = (r_sph + 4.0 * s.params.h0 as f64, case.radius_m - NOH.v0 * t - 0.2);
    let inflow_error = profile
        .iter()
        .filter(|b| b[0] > front && b[0] < edge)
        .map(|b| (b[1] / NOH.state(t, b[0]).0 - 1.0).abs())
        .fold(0.0, f64::max);
    let inner_speed = profile.iter().filter(|b| b[0] < 0.75 * r_exact).map(|b| b[2].abs() / NOH.v0).fold(0.0, f64::max);
    Ok((NohPoint { t, r_exact, r_sph, h_shocked, plateau, peak, inflow_error, inner_speed }, profile))
}

/// Noh implosion: the ball of `case` streaming at `v0` towards its centre, measured at
/// `case.times`. `h` may shrink to `h0/5` (the plateau is compressed 64-fold, `h`
/// 4-fold).
pub fn run_noh(case: &NohCase, form: NohForm) -> Result<NohResult, ValidateError> {
    let t_end = case.times[2];
    let mut cfg = gas_config("noh", include_str!("../../configs/verify/noh.toml"), t_end, case.a_m)?;
    cfg.0.bodies[0].radius_mm = Some(case.radius_m * 1e3);
    if form != NohForm::Case {
        let h_min_factor = cfg.0.sph.h_min_factor;
        cfg.0.sph = crate::config::SphSection { conductivity: 1.0, h_min_factor, ..Default::default() };
        if form == NohForm::ImpactReinit {
            cfg.0.sph.density_reinit_steps = super::REINIT_STEPS;
        }
    }
    cfg.0.sph.beta = case.beta;
    cfg.0.validate(&cfg.1)?;
    let clock = std::time::Instant::now();
    let mut s = gas_solver(cfg, Planes(3), |p| {
        for k in 0..p.len() {
            let r = (p.x[k].powi(2) + p.y[k].powi(2) + p.z[k].powi(2)).sqrt();
            if r > 0.0 {
                let f = -(NOH.v0 as f32) / r;
                (p.vx[k], p.vy[k], p.vz[k]) = (f * p.x[k], f * p.y[k], f * p.z[k]);
            }
        }
    })?;
    let e0 = s.diagnostics().e_tot();
    let mut points = Vec::new();
    let mut profile = Vec::new();
    for t in case.times {
        advance_to(&mut s, t)?;
        let (point, prof) = measure(&s, case, t)?;
        points.push(point);
        profile = prof;
    }
    // What the positions imply, on the last time's plateau bins.
    let kernel_sum_plateau = match form {
        NohForm::Case => None,
        _ => {
            let sums = s.kernel_sum_density().to_vec();
            let last = points[points.len() - 1];
            let profile = radial_profile(&s, &sums, 0.25 * case.a_m, case.radius_m);
            plateau_bins(&profile, WALL_ZONE_H * last.h_shocked, last.r_exact)
        }
    };
    let energy_drift = s.diagnostics().e_tot() / e0 - 1.0;
    let wall_s = clock.elapsed().as_secs_f64();
    super::progress(
        "noh",
        format_args!("{form:?} formulation on a = {:.0} mm, beta = {}", case.a_m * 1e3, case.beta),
        s.real_count(),
        wall_s,
    );
    let (a_m, beta, particles) = (case.a_m, case.beta, s.real_count());
    Ok(NohResult { form, a_m, beta, points, profile, kernel_sum_plateau, energy_drift, particles, wall_s })
}

/// The table of one run into `md`.
fn noh_table(md: &mut String, r: &NohResult) {
    let _ = writeln!(md, "\n## {}\n", r.form.label());
    let _ = writeln!(
        md,
        "| t (s) | R exact t/3 (m) | R SPH (m) | difference | h shocked (mm) | plateau rho (r > {:.0} h): mean (bins) | vs 64 | peak rho | inflow rho error | max inner abs(v_r)/v0 | pass |",
        WALL_ZONE_H
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    for p in &r.points {
        let pct = |rho: f64| 100.0 * (rho / NOH.plateau() - 1.0);
        let (plateau, off) = match p.plateau {
            Some(q) => {
                (q.to_string(), format!("{:+.1}% ({:+.1}% to {:+.1}%)", pct(q.mean), pct(q.lowest), pct(q.highest)))
            }
            None => ("zone reaches 0.75 R".into(), "-".into()),
        };
        let _ = writeln!(
            md,
            "| {:.2} | {:.4} | {:.4} | {:+.1}% | {:.1} | {} | {} | {:.1} | {:.1}% | {:.3} | {} |",
            p.t,
            p.r_exact,
            p.r_sph,
            100.0 * p.radius_error(),
            p.h_shocked * 1e3,
            plateau,
            off,
            p.peak,
            100.0 * p.inflow_error,
            p.inner_speed,
            if p.passes() { "pass" } else { "**fail**" }
        );
    }
    let last = r.last();
    let (speed, rho1, rho2) = r.front_jump();
    let exact = NOH.shock_radius(1.0);
    let _ = writeln!(
        md,
        "\n{} simulated particles (a quarter). Shock speed from the SPH radii at {:.1} and {:.1} s: {:.4} m/s \
         against the exact {:.4} m/s ({:+.1}%). Mass conservation across the moving front, rho2 = rho1 (1 + v0/D) \
         with the inflow density rho0 (1 + t/r)^2 = {:.1} at the SPH front, implies a post-shock density of {:.1}. \
         Total energy change over the run: {:+.2e}. Wall time {:.0} s.",
        r.particles,
        r.points[0].t,
        last.t,
        speed,
        exact,
        100.0 * (speed / exact - 1.0),
        rho1,
        rho2,
        r.energy_drift,
        r.wall_s
    );
    if let Some(q) = r.kernel_sum_plateau {
        let own = last.plateau.map_or(f64::NAN, |p| p.mean);
        let _ = writeln!(
            md,
            "At t = {:.1} s the kernel sum of the positions (`Solver::kernel_sum_density`) gives the same plateau bins \
             a mean density of {}, {:.3} times the continuity density's.",
            last.t,
            q,
            q.mean / own
        );
    }
    // The wall heating: the specific energy of the innermost bin and of the densest one,
    // against the exact v0^2/2.
    if let (Some(centre), Some(front)) = (r.profile.first(), r.profile.iter().max_by(|a, b| a[1].total_cmp(&b[1]))) {
        let _ = writeln!(
            md,
            "At t = {:.1} s the innermost bin (r = {:.3} m) has rho = {:.1} and u = {:.2} J/kg, the densest bin \
             (r = {:.3} m) rho = {:.1} and u = {:.2} J/kg, against the exact u = v0^2/2 = 0.5 J/kg.",
            last.t,
            centre[0],
            centre[1],
            bin_energy(centre),
            front[0],
            front[1],
            bin_energy(front)
        );
    }
}

/// The convergence section: the impact default with conductivity on the report's lattice
/// and the finer ones, at the last time.
fn convergence_table(md: &mut String, runs: &[&NohResult]) {
    let _ = writeln!(md, "\n## Convergence: {}, the lattice refined\n", NohForm::ImpactConductivity.label());
    let _ = writeln!(
        md,
        "At the last time. The front's post-shock density is what mass conservation across the SPH front implies \
         (rho1 (1 + v0/D), the inflow density rho1 at the SPH radius, D the front's speed between the first and \
         last times): a front ahead of t/3 meets thinner inflow, and the gas behind it is that much less dense.\n"
    );
    last_time_table(md, "a (mm)", |r| format!("{:.0}", r.a_m * 1e3), runs);
}

/// The section on the under-dense core: the impact default with conductivity on the
/// report's lattice for each quadratic coefficient of `runs`, at the last time.
fn beta_table(md: &mut String, runs: &[&NohResult]) {
    let _ = writeln!(md, "\n## What sets the under-dense core: the viscosity's quadratic term\n");
    let _ = writeln!(
        md,
        "Runs of the {} on the report's lattice, the quadratic coefficient beta varied at alpha = 1, at the last \
         time. The cold inflow has no sound speed, so the linear term leaves it alone and the quadratic one acts \
         on every pair the convergence closes, ahead of the shock as well as in it, with mu about h v0 / r: most \
         on the gas nearest the centre, the gas the shock stops first. That gas ends hotter and less dense than \
         v0^2/2 and 64 at the common pressure, and its excess volume pushes the front ahead of t/3.\n",
        NohForm::ImpactConductivity.label()
    );
    last_time_table(md, "beta", |r| format!("{}", r.beta), runs);
}

/// The specific energy `u = P / ((gamma - 1) rho)` of a profile bin `[r, rho, v_r, P]`.
fn bin_energy(b: &[f64; 4]) -> f64 {
    b[3] / ((NOH.gamma - 1.0) * b[1])
}

/// A row for each of `runs` at its last time, the first cell `what` of the run.
fn last_time_table(md: &mut String, header: &str, what: impl Fn(&NohResult) -> String, runs: &[&NohResult]) {
    let _ = writeln!(
        md,
        "| {header} | particles | R SPH vs t/3 | plateau rho: mean (bins) | vs 64 | innermost bin: rho, u (J/kg) | densest bin | front's post-shock density | pass | wall (s) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    for r in runs {
        let p = r.last();
        let (mean, off) = p.plateau.map_or(("-".into(), "-".into()), |q| {
            (q.to_string(), format!("{:+.1}%", 100.0 * (q.mean / NOH.plateau() - 1.0)))
        });
        let centre = r.profile.first().map_or("-".into(), |b| format!("{:.1}, {:.2}", b[1], bin_energy(b)));
        let _ = writeln!(
            md,
            "| {} | {} | {:+.1}% | {} | {} | {} | {:.1} | {:.1} | {} | {:.0} |",
            what(r),
            r.particles,
            100.0 * p.radius_error(),
            mean,
            off,
            centre,
            p.peak,
            r.front_jump().2,
            if p.passes() { "pass" } else { "**fail**" },
            r.wall_s
        );
    }
}

/// Runs the Noh case in its three formulations (the impact default first) and, unless
/// `quick`, the impact default on the finer lattices [`REFINED_A_M`] and with the
/// quadratic coefficients [`SCANNED_BETA`]; writes `noh.md`,
/// `noh_profile.csv` (the impact default's), `noh_rho.png` (the last time of each
/// formulation) and `noh_rho_convergence.png` (of each lattice) into `out`.
pub fn noh_report(out: &Path, quick: bool) -> Result<(PathBuf, Vec<NohResult>), ValidateError> {
    let case = NohCase::new(quick);
    std::fs::create_dir_all(out).map_err(io(out))?;
    let runs = [NohForm::ImpactConductivity, NohForm::ImpactReinit, NohForm::Case]
        .into_iter()
        .map(|form| run_noh(&case, form))
        .collect::<Result<Vec<_>, _>>()?;
    let mut md = String::new();
    let _ = writeln!(md, "# Noh implosion, 3D, gamma = 5/3\n");
    let _ = writeln!(
        md,
        "A ball of cold ideal gas (radius {} m, rho0 = 1 kg/m^3, u = 1e-6 J/kg) streaming radially inward at \
         1 m/s; FCC lattice a = {} mm, simulated in the quarter x, y >= 0 with mirror planes; alpha = 1, beta = 2. \
         Exact: a shock moving out at t/3 with density 64 behind it and rho0 (1 + t/r)^2 ahead of it. \
         Plateau: mean SPH density of the radial bins between 3 x 2h of the shocked gas (outside the \
         wall-heating zone, where the gas that the shock stopped first is over-heated and under-dense) and \
         three quarters of the exact shock radius; shock radius at the steepest descent of the density profile. \
         **Pass: every plateau bin within 5% of 64 and shock radius within 5% of t/3.** Reproduce: `ejecta validate noh{}`.",
        case.radius_m,
        case.a_m * 1e3,
        if quick { " --quick" } else { "" }
    );
    for r in &runs {
        noh_table(&mut md, r);
    }
    // The quick report keeps to its one lattice and viscosity.
    let variants = |cases: Vec<NohCase>| -> Result<Vec<NohResult>, ValidateError> {
        if quick {
            return Ok(Vec::new());
        }
        cases.iter().map(|c| run_noh(c, NohForm::ImpactConductivity)).collect()
    };
    let scanned = variants(SCANNED_BETA.iter().map(|&beta| NohCase { beta, ..case }).collect())?;
    let refined = variants(REFINED_A_M.iter().map(|&a_m| NohCase { a_m, ..case }).collect())?;
    let t = case.times[2];
    write_profile(&out.join("noh_profile.csv"), &runs[0].profile, |rr| NOH.state(t, rr))?;
    let r_max = 2.0 * NOH.shock_radius(t);
    let exact: Vec<(f64, f64)> =
        (1..=400).map(|k| r_max * k as f64 / 400.0).map(|rr| (rr, NOH.state(t, rr).0)).collect();
    let profile_points = |r: &NohResult| r.profile.iter().filter(|b| b[0] < r_max).map(|b| (b[0], b[1])).collect();
    let exact = Series { label: "exact".into(), points: exact, style: Style::Line, color: 0 };
    let mut series = vec![exact.clone()];
    for (k, r) in runs.iter().enumerate() {
        series.push(Series {
            label: r.form.label().split(" (").next().unwrap_or_default().into(),
            points: profile_points(r),
            style: Style::Points,
            color: k + 1,
        });
    }
    let title = format!("Noh implosion at t = {t:.2} s: density");
    plot::xy(&out.join("noh_rho.png"), &title, "r (m)", "density (kg/m^3)", &series)?;
    let _ =
        writeln!(md, "\nThe profile of the impact default's run is in `noh_profile.csv`.\n\n![density](noh_rho.png)\n");
    if !refined.is_empty() {
        let rows: Vec<&NohResult> = std::iter::once(&runs[0]).chain(&refined).collect();
        convergence_table(&mut md, &rows);
        // The impact default on each lattice, beside the exact profile.
        let mut by_a = vec![exact];
        for (k, r) in rows.iter().enumerate() {
            let label = format!("a = {:.0} mm", r.a_m * 1e3);
            by_a.push(Series { label, points: profile_points(r), style: Style::Points, color: k + 1 });
        }
        let title = format!("Noh implosion at t = {t:.2} s: the impact default with conductivity, lattice refined");
        plot::xy(&out.join("noh_rho_convergence.png"), &title, "r (m)", "density (kg/m^3)", &by_a)?;
        let _ = writeln!(md, "\n![density on three lattices](noh_rho_convergence.png)\n");
    }
    if !scanned.is_empty() {
        let mut rows: Vec<&NohResult> = std::iter::once(&runs[0]).chain(&scanned).collect();
        rows.sort_by(|a, b| a.beta.total_cmp(&b.beta));
        beta_table(&mut md, &rows);
    }
    let path = out.join("noh.md");
    std::fs::write(&path, md).map_err(io(&path))?;
    Ok((path, runs))
}
