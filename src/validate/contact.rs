//! `ejecta validate contact`: planar flyers that close a gap before they strike.
//!
//! A polycarbonate flyer slab starts with its lowest lattice plane three lattice
//! spacings above the target's top plane (more than the kernel support `2 h0`, so no
//! pair crosses the gap at the start), moving down at `v_n` and, in the sliding cases,
//! sideways at `v_t`. Inviscid theory gives the same normal state with or without the
//! sliding: the Hugoniot state at `u_p = v_n / 2`, internal energy `u_p^2 / 2`.
//! Measured on the target's central column (by the particles' initial positions):
//! the median peak pressure of each of its first two lattice planes and of the material
//! 0.3-0.5 mm deep, the median energy of the first plane at the end, and the highest
//! pressure anywhere while the bodies are still more than one lattice spacing apart.

use super::{ValidateError, io};
use crate::analysis::plot::{self, Series, Style};
use crate::config::{Config, SphSection};
use crate::physics::hugoniot::{self, HugoniotState};
use crate::physics::materials::MaterialLibrary;
use crate::setup::Setup;
use crate::solver::Solver;
use std::fmt::Write as _;
use std::path::Path;

/// One contact case: a flyer at normal speed `v_n` and sideways speed `v_t` (m/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactCase {
    /// Normal (closing) speed (m/s).
    pub v_n: f64,
    /// Sideways speed along x (m/s).
    pub v_t: f64,
}

/// The size of a contact case.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactGeometry {
    /// FCC cube side `a` (m).
    pub spacing: f64,
    /// Side of the target's square face (m).
    pub lateral: f64,
    /// Half-width of the measured central column (m).
    pub column: f64,
    /// Target depth (m).
    pub depth: f64,
    /// Flyer thickness (m).
    pub thickness: f64,
    /// Height of the flyer's lowest lattice plane above the target's top plane, in
    /// lattice spacings: 3 in the report (more than the support 2h0 = 1.51a), 0.5 for
    /// bodies that start in registered contact.
    pub gap: f64,
}

impl ContactGeometry {
    /// The report's size: a = 0.1 mm on a 3.2 mm face.
    pub fn full() -> Self {
        Self { spacing: 0.1e-3, lateral: 3.2e-3, column: 0.5e-3, depth: 1.6e-3, thickness: 0.8e-3, gap: 3.0 }
    }

    /// The CI size: a = 0.15 mm on a 2.4 mm face.
    pub fn quick() -> Self {
        Self { spacing: 0.15e-3, lateral: 2.4e-3, column: 0.4e-3, depth: 1.2e-3, thickness: 0.6e-3, gap: 3.0 }
    }
}

/// What one contact case measured.
#[derive(Clone, Debug)]
pub struct ContactResult {
    /// The case.
    pub case: ContactCase,
    /// The Tillotson Hugoniot state at `u_p = v_n / 2`.
    pub hugoniot: HugoniotState,
    /// The surface: the mean of the first two planes' medians, [`Self::p_first`] and
    /// [`Self::p_second`] (Pa). The two planes peak on either side of the depth, so the
    /// median of their particles pooled ([`Self::p_pooled`]) is one plane's value or the
    /// midpoint as their counts in the column differ by one particle or not.
    pub p_surface: f64,
    /// Median peak pressure of the central column's first target plane (Pa).
    pub p_first: f64,
    /// Median peak pressure of its second plane (Pa).
    pub p_second: f64,
    /// Median peak pressure of the first two planes' particles pooled (Pa).
    pub p_pooled: f64,
    /// Median peak pressure of the column 0.3-0.5 mm deep (Pa).
    pub p_deep: f64,
    /// Median specific energy of the first plane at the end (J/kg).
    pub u_first: f64,
    /// Highest pressure anywhere while the bodies were more than a lattice spacing apart (Pa).
    pub p_early: f64,
    /// Median peak pressure of each lattice plane of the column against its initial
    /// depth below the top plane (m, Pa).
    pub profile: Vec<(f64, f64)>,
    /// Particles.
    pub particles: usize,
    /// Wall time (s).
    pub wall_s: f64,
}

impl ContactResult {
    /// The Hugoniot energy `u_p^2 / 2` (J/kg).
    pub fn u_hugoniot(&self) -> f64 {
        0.5 * self.hugoniot.up * self.hugoniot.up
    }

    /// The checks of the report, each pass or fail: surface against depth within 10%,
    /// depth against the Hugoniot within 5%, and no pressure above 0.1 GPa across the gap.
    pub fn checks(&self) -> [bool; 3] {
        [
            (self.p_surface / self.p_deep - 1.0).abs() < 0.10,
            (self.p_deep / self.hugoniot.p - 1.0).abs() < 0.05,
            self.p_early < 0.1e9,
        ]
    }
}

/// `configs/verify/contact.toml` for one case (the `[sph]` section is set by the
/// caller): target below `z = 0` with its top plane at `-a/4`, the flyer's lowest plane
/// `gap a` above it, long enough in x that its sideways travel keeps the target covered
/// until `t_end` (s).
fn contact_config(
    case: ContactCase,
    g: ContactGeometry,
    t_end: f64,
) -> Result<(Config, MaterialLibrary), ValidateError> {
    let (mut cfg, lib) = super::case_config("contact", include_str!("../../configs/verify/contact.toml"))?;
    let mm = |x: f64| x * 1e3;
    let (a, l) = (g.spacing, 0.5 * g.lateral);
    let top = -0.25 * a;
    let bottom = top + g.gap * a;
    let trail = case.v_t * t_end;
    super::set_end(&mut cfg, t_end);
    cfg.lattice = Some(crate::config::LatticeSection { spacing_mm: mm(a) });
    let [target, flyer] = &mut cfg.bodies[..] else {
        return Err(ValidateError::Case("configs/verify/contact.toml: expected two bodies".into()));
    };
    target.min_mm = Some([mm(-l), mm(-l), mm(-g.depth)]);
    target.max_mm = Some([mm(l), mm(l), 0.0]);
    target.lattice_origin_mm = Some([mm(-l + 0.25 * a), mm(-l + 0.25 * a), mm(top)]);
    flyer.min_mm = Some([mm(-l - trail), mm(-l), mm(bottom - 0.25 * a)]);
    flyer.max_mm = Some([mm(l), mm(l), mm(bottom - 0.25 * a + g.thickness)]);
    // The flyer's origin sits half a cube off in x so that it lands in FCC registry.
    flyer.lattice_origin_mm = Some([mm(-l + 0.75 * a), mm(-l + 0.25 * a), mm(bottom)]);
    flyer.velocity_km_s = [case.v_t * 1e-3, 0.0, -case.v_n * 1e-3];
    cfg.validate(&lib)?;
    Ok((cfg, lib))
}

/// The median of `v` (NaN when empty).
fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// Runs one case with the `[sph]` section `sph`, until the shock is 0.75 mm deep.
pub fn run_contact(case: ContactCase, g: ContactGeometry, sph: &SphSection) -> Result<ContactResult, ValidateError> {
    let lib = MaterialLibrary::builtin();
    let m = lib.get("polycarbonate")?.clone();
    let rho0 = m.rho0().expect("solid");
    let hug = hugoniot::planar_impact(&m.eos, rho0, case.v_n)?;
    let a = g.spacing;
    let t_contact = (g.gap - 0.5) * a / case.v_n;
    let t_end = t_contact + 0.75e-3 / hug.us;
    let (mut cfg, lib) = contact_config(case, g, t_end)?;
    cfg.sph = sph.clone();
    let setup = Setup::from_config(&cfg, &lib);
    let n_target = setup.count()[0];
    let clock = std::time::Instant::now();
    let mut s = Solver::new(&setup, &cfg.sph);
    // Initial positions by id: target ids come first.
    let mut start = vec![[0.0f32; 3]; s.p.len()];
    for k in 0..s.p.len() {
        start[s.p.id[k] as usize] = [s.p.x[k], s.p.y[k], s.p.z[k]];
    }
    let top = (-0.25 * a) as f32;
    let gap = |s: &Solver| {
        let (mut flyer, mut target) = (f32::MAX, f32::MIN);
        for k in 0..s.p.len() {
            if (s.p.id[k] as usize) < n_target {
                target = target.max(s.p.z[k]);
            } else {
                flyer = flyer.min(s.p.z[k]);
            }
        }
        (flyer - target) as f64
    };
    let p_max = |s: &Solver| s.p.p.iter().copied().fold(f32::MIN, f32::max) as f64;
    let mut p_early = p_max(&s);
    while s.t < t_end * (1.0 - 1e-12) {
        s.advance(t_end - s.t)?;
        if gap(&s) > a {
            p_early = p_early.max(p_max(&s));
        }
    }
    // Peak pressures of the column's particles by lattice plane (a/2 apart) below the
    // top plane, and the energies of the first plane.
    let planes = ((g.depth / (0.5 * a)).round() as usize) + 1;
    let (mut by_plane, mut u_first) = (vec![Vec::new(); planes], Vec::new());
    for k in 0..s.p.len() {
        let id = s.p.id[k] as usize;
        let [x, y, z] = start[id];
        if id >= n_target || x.abs() as f64 > g.column || y.abs() as f64 > g.column {
            continue;
        }
        let plane = (((top - z) / (0.5 * a as f32)).round() as usize).min(planes - 1);
        by_plane[plane].push(s.p.p_peak[k] as f64);
        if plane == 0 {
            u_first.push(s.p.u[k] as f64);
        }
    }
    let depth = |plane: usize| plane as f64 * 0.5 * a;
    let deep: Vec<f64> =
        (0..planes).filter(|&k| (0.3e-3..=0.5e-3).contains(&depth(k))).flat_map(|k| by_plane[k].clone()).collect();
    let profile = (0..planes).filter(|&k| !by_plane[k].is_empty()).map(|k| (depth(k), median(by_plane[k].clone())));
    let (p_first, p_second) = (median(by_plane[0].clone()), median(by_plane[1].clone()));
    let wall_s = clock.elapsed().as_secs_f64();
    let what = format_args!("v_n = {:.2}, v_t = {:.2} km/s on a = {:.3} mm", case.v_n / 1e3, case.v_t / 1e3, a * 1e3);
    super::progress("contact", what, s.p.len(), wall_s);
    let pooled: Vec<f64> = by_plane[0].iter().chain(&by_plane[1]).copied().collect();
    Ok(ContactResult {
        case,
        hugoniot: hug,
        p_surface: 0.5 * (p_first + p_second),
        p_first,
        p_second,
        p_pooled: median(pooled),
        p_deep: median(deep),
        u_first: median(u_first),
        p_early,
        profile: profile.collect(),
        particles: s.p.len(),
        wall_s,
    })
}

/// The report's cases: 2, 2.52 and 4.18 km/s, each head-on and sliding at `v_t = v_n`.
pub fn contact_cases() -> Vec<ContactCase> {
    cases_at(&[2.0e3, 2.52e3, 4.18e3])
}

/// The cases beyond the paper's speeds, 10 and 20 km/s, head-on and sliding: where the
/// continuity forms part (the shock compresses 2.2 and 3.0 times).
pub fn fast_cases() -> Vec<ContactCase> {
    cases_at(&[10e3, 20e3])
}

/// Each normal speed head-on and sliding at `v_t = v_n`.
fn cases_at(speeds: &[f64]) -> Vec<ContactCase> {
    speeds.iter().flat_map(|&v| [0.0, v].map(|t| ContactCase { v_n: v, v_t: t })).collect()
}

/// A formulation the report compares: its label and `[sph]` section.
pub struct Formulation {
    /// Label in the tables.
    pub label: &'static str,
    /// The `[sph]` section.
    pub sph: SphSection,
    /// In the table beyond the paper's speeds too (the density formulations).
    pub fast: bool,
}

/// The candidates of the full report, the default first.
pub fn formulations() -> Vec<Formulation> {
    use crate::config::{ContinuityForm, DensityMethod, InitialDensity};
    let d = SphSection::default;
    vec![
        Formulation { label: "default: continuity (hybrid), kernel-sum start", sph: d(), fast: true },
        Formulation {
            label: "continuity (volume), kernel-sum start",
            sph: SphSection { continuity: ContinuityForm::Volume, ..d() },
            fast: true,
        },
        Formulation {
            label: "continuity (standard), kernel-sum start",
            sph: SphSection { continuity: ContinuityForm::Standard, ..d() },
            fast: true,
        },
        Formulation {
            label: "continuity (volume), uniform start",
            sph: SphSection { initial_density: InitialDensity::Uniform, ..d() },
            fast: false,
        },
        Formulation {
            label: "continuity (standard), uniform start",
            sph: SphSection { initial_density: InitialDensity::Uniform, continuity: ContinuityForm::Standard, ..d() },
            fast: false,
        },
        Formulation {
            label: "summation density",
            sph: SphSection { density: DensityMethod::Summation, ..d() },
            fast: true,
        },
        Formulation {
            label: "default with conductivity (alpha_u = 1)",
            sph: SphSection { conductivity: 1.0, ..d() },
            fast: false,
        },
        Formulation { label: "default with the Balsara switch", sph: SphSection { balsara: true, ..d() }, fast: false },
        Formulation {
            label: "default with conductivity and the Balsara switch",
            sph: SphSection { conductivity: 1.0, balsara: true, ..d() },
            fast: false,
        },
        Formulation {
            label: "default with conductivity (alpha_u = 2) and the Balsara switch",
            sph: SphSection { conductivity: 2.0, balsara: true, ..d() },
            fast: false,
        },
        Formulation {
            label: "default with alpha = 2, beta = 4",
            sph: SphSection { alpha: 2.0, beta: 4.0, ..d() },
            fast: false,
        },
        Formulation {
            label: "default with a kernel-sum re-initialisation every 10 steps",
            sph: SphSection { density_reinit_steps: super::REINIT_STEPS, ..d() },
            fast: false,
        },
    ]
}

/// `+x.x%` of `a/b - 1`.
fn pct(a: f64, b: f64) -> String {
    format!("{:+.1}%", 100.0 * (a / b - 1.0))
}

fn verdict(ok: bool) -> &'static str {
    if ok { "pass" } else { "**fail**" }
}

/// Runs the contact cases and writes `contact.md` and `contact_profile.png` into `out`:
/// the default formulation against the criteria, and (not `quick`) every candidate of
/// [`formulations`]. Returns the default's results.
pub fn contact_report(out: &Path, quick: bool) -> Result<(std::path::PathBuf, Vec<ContactResult>), ValidateError> {
    let g = if quick { ContactGeometry::quick() } else { ContactGeometry::full() };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let all = formulations();
    let runs = if quick { &all[..1] } else { &all[..] };
    let default: Vec<ContactResult> =
        contact_cases().into_iter().map(|c| run_contact(c, g, &runs[0].sph)).collect::<Result<_, _>>()?;
    // A candidate that stops (a non-finite value) is reported as such.
    let candidates: Vec<Vec<Result<ContactResult, ValidateError>>> =
        runs[1..].iter().map(|f| contact_cases().into_iter().map(|c| run_contact(c, g, &f.sph)).collect()).collect();
    let mut md = String::new();
    write_intro(&mut md, g, quick);
    write_results(&mut md, runs[0].label, &default);
    if !quick {
        let rows = std::iter::once(default.iter().map(Ok).collect()).chain(candidates.iter().map(|v| as_refs(v)));
        let labels: Vec<&str> = runs.iter().map(|f| f.label).collect();
        let _ = writeln!(md, "\n## Candidates\n");
        write_table(&mut md, &contact_cases(), &labels, rows.collect());
        write_energy_check(&mut md, &runs[1..], &candidates);
        write_findings(&mut md);
        let in_fast: Vec<&Formulation> = all.iter().filter(|f| f.fast).collect();
        let fast: Vec<Vec<Result<ContactResult, ValidateError>>> =
            in_fast.iter().map(|f| fast_cases().into_iter().map(|c| run_contact(c, g, &f.sph)).collect()).collect();
        let _ = writeln!(md, "\n## Beyond the paper's speeds\n");
        let labels: Vec<&str> = in_fast.iter().map(|f| f.label).collect();
        write_table(&mut md, &fast_cases(), &labels, fast.iter().map(|v| as_refs(v)).collect());
        write_fast_findings(&mut md);
        let ran = default.iter().map(|r| (&runs[0].sph, r));
        let known: Vec<(&SphSection, &ContactResult)> = ran
            .chain(runs[1..].iter().zip(&candidates).flat_map(|(f, rs)| rs.iter().flatten().map(move |r| (&f.sph, r))))
            .collect();
        write_sensitivity(&mut md, &known)?;
    }
    plot_profiles(out, g, runs, &default, &candidates)?;
    let _ = writeln!(md, "\n![Peak pressure against initial depth](contact_profile.png)\n");
    let path = out.join("contact.md");
    std::fs::write(&path, md).map_err(io(&path))?;
    Ok((path, default))
}

/// The report's description of the case and its criteria.
fn write_intro(md: &mut String, g: ContactGeometry, quick: bool) {
    let _ = writeln!(md, "# Contacts that close from a gap: planar flyers\n");
    let _ = writeln!(
        md,
        "A polycarbonate flyer ({t} mm thick) strikes a polycarbonate target ({d} mm deep, {l} mm square) after \
         closing a gap: its lowest lattice plane starts {gap}a above the target's top plane (a = {a} mm; the kernel \
         support 2h0 is 1.51a, so no pair crosses the gap at the start). Sliding cases add a sideways speed equal \
         to the normal one; inviscid theory gives them the same normal state. Measured in the target's central \
         column (|x|, |y| < {c} mm of the initial positions), once the shock is 0.75 mm deep: the median peak \
         pressure of each of the first two lattice planes (their mean: surface) and of the planes 0.3-0.5 mm deep \
         (depth), the median \
         energy of the first plane against the Hugoniot energy u_p^2/2, and the highest pressure anywhere while \
         the bodies are more than one lattice spacing apart (early). **Pass: surface within 10% of depth, depth \
         within 5% of the Tillotson Hugoniot, early below 0.1 GPa.** Reproduce: `ejecta validate contact{q}`.\n",
        t = g.thickness * 1e3,
        d = g.depth * 1e3,
        l = g.lateral * 1e3,
        a = g.spacing * 1e3,
        c = g.column * 1e3,
        gap = g.gap,
        q = if quick { " --quick" } else { "" },
    );
}

/// The default formulation's table, with the pass/fail cells of [`ContactResult::checks`].
fn write_results(md: &mut String, label: &str, default: &[ContactResult]) {
    let _ = writeln!(md, "## {}\n", label);
    let _ = writeln!(
        md,
        "| v_n (km/s) | v_t (km/s) | particles | P_H (GPa) | first plane (GPa) | surface (GPa) | depth (GPa) | \
         surface/depth | | depth/P_H | | early (GPa) | | u first / u_H | wall (s) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in default {
        let _ = writeln!(
            md,
            "| {:.2} | {:.2} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {} | {:.3} | {} | {:.2} | {:.1} |",
            r.case.v_n / 1e3,
            r.case.v_t / 1e3,
            r.particles,
            r.hugoniot.p / 1e9,
            r.p_first / 1e9,
            r.p_second / 1e9,
            r.p_surface / 1e9,
            r.p_deep / 1e9,
            pct(r.p_surface, r.p_deep),
            verdict(r.checks()[0]),
            pct(r.p_deep, r.hugoniot.p),
            verdict(r.checks()[1]),
            r.p_early / 1e9,
            verdict(r.checks()[2]),
            r.u_first / r.u_hugoniot(),
            r.wall_s,
        );
    }
}

/// A row of results as references.
fn as_refs(v: &[Result<ContactResult, ValidateError>]) -> Vec<Result<&ContactResult, &ValidateError>> {
    v.iter().map(Result::as_ref).collect()
}

/// Each formulation's figures (`rows`, one per label) per case.
fn write_table(
    md: &mut String,
    cases: &[ContactCase],
    labels: &[&str],
    rows: Vec<Vec<Result<&ContactResult, &ValidateError>>>,
) {
    let _ = writeln!(md, "Each cell: surface/depth, depth/P_H, early (GPa), u first / u_H.\n");
    let head: Vec<String> = cases.iter().map(|c| format!("{:.2} / {:.2}", c.v_n / 1e3, c.v_t / 1e3)).collect();
    let _ = writeln!(md, "| formulation | {} |", head.join(" | "));
    let _ = writeln!(md, "|---|{}", "---|".repeat(head.len()));
    for (label, rs) in labels.iter().zip(rows) {
        let cells: Vec<String> = rs
            .iter()
            .map(|r| match r {
                Ok(r) => format!(
                    "{}, {}, {:.3}, {:.2}",
                    pct(r.p_surface, r.p_deep),
                    pct(r.p_deep, r.hugoniot.p),
                    r.p_early / 1e9,
                    r.u_first / r.u_hugoniot()
                ),
                Err(e) => format!("stopped: {e}"),
            })
            .collect();
        let _ = writeln!(md, "| {} | {} |", label, cells.join(" | "));
    }
}

/// What the table beyond the paper's speeds says.
fn write_fast_findings(md: &mut String) {
    let _ = writeln!(
        md,
        "\nWhat the table says:\n\n\
         - **The volume form over-compresses a strong shock.** Its rate weights each partner by \
         rho_i/rho_j: a particle just behind the front takes the less dense partners ahead at a weight above \
         one, and its density runs ahead of the kernel sum of the positions, by more the stronger the shock. \
         At 10 and 20 km/s its depth ends 19 and 25% above the Hugoniot head-on (23 and 30% sliding), its \
         surface 13 and 38% above the depth. The hybrid form (the default) weights closing pairs, where the \
         shock is, by the partner's mass alone, as the standard form and the kernel sum do: its depth stays \
         within the overshoot it has at the paper's speeds (+10 to +16%), with the standard form and summation \
         density, and its head-on surface within 7% of the depth. Its sliding surface at 20 km/s is 13% above \
         the depth (standard 5%, summation 1%).\n\
         - **The pressure across the gap** reaches 0.6 GPa at 10 km/s and 3-4 GPa at 20 km/s in every form: the \
         flyer closes a large share of a lattice spacing per step (the step follows the sound speed of the \
         material at rest, not the closing speed), so the last step before the bodies are within a spacing \
         already overlaps their kernels. A step limit on closing pairs (dt <= C h / |v_ij|) lowers it (3.9 to \
         2.9 and 0.98 GPa at 20 km/s for C = 0.3 and 0.15) and leaves the volume form's surface against the \
         depth where it is (+38%): the over-compression does not come from it.\n"
    );
}

/// A variant of the head-on 2 km/s case: its label, size, `[sph]` section and what the
/// findings read from it.
struct Variant {
    label: &'static str,
    geometry: ContactGeometry,
    sph: SphSection,
    role: Role,
}

/// What a variant of the sensitivity table stands for in its findings.
#[derive(Clone, Copy, PartialEq)]
enum Role {
    /// The default on a lattice (the report's own lattice is the reference).
    Lattice,
    /// Another linear viscosity coefficient.
    Alpha,
    /// One other parameter of the shock's numerics.
    Numerics,
    /// The default with conductivity.
    Conductivity,
}

/// The variants of the sensitivity table: the default on three lattices, then one
/// parameter changed at a time on the report's lattice.
fn variants() -> Vec<Variant> {
    use Role::*;
    let (g, d) = (ContactGeometry::full(), SphSection::default);
    let on = |spacing: f64| ContactGeometry { spacing, ..g };
    let v = |label, sph, role| Variant { label, geometry: g, sph, role };
    vec![
        Variant { label: "default, a = 0.15 mm", geometry: on(0.15e-3), sph: d(), role: Lattice },
        v("default, a = 0.1 mm (the report's)", d(), Lattice),
        Variant { label: "default, a = 0.07 mm", geometry: on(0.07e-3), sph: d(), role: Lattice },
        v("alpha = 1.5", SphSection { alpha: 1.5, ..d() }, Alpha),
        v("alpha = 2", SphSection { alpha: 2.0, ..d() }, Alpha),
        v("beta = 4", SphSection { beta: 4.0, ..d() }, Numerics),
        v("eta = 1.0 (about 34 neighbours)", SphSection { eta: 1.0, ..d() }, Numerics),
        v("eta = 1.5 (about 113 neighbours)", SphSection { eta: 1.5, ..d() }, Numerics),
        v("C_cfl = 0.1", SphSection { c_cfl: 0.1, ..d() }, Numerics),
        v("one step length for all (no two-level steps)", SphSection { two_level_steps: false, ..d() }, Numerics),
        v("conductivity alpha_u = 1", SphSection { conductivity: 1.0, ..d() }, Conductivity),
    ]
}

/// The sensitivity table of the head-on 2 km/s case: each plane of the surface against
/// the depth, the pooled median, the depth against the Hugoniot, under [`variants`].
/// `known` holds the report's results on its own lattice, each with its `[sph]`
/// section: a variant that one of them already ran is taken from it, not run again.
fn write_sensitivity(md: &mut String, known: &[(&SphSection, &ContactResult)]) -> Result<(), ValidateError> {
    let case = ContactCase { v_n: 2.0e3, v_t: 0.0 };
    let _ = writeln!(md, "\n## What sets the surface and the depth: the head-on 2 km/s case\n");
    let _ = writeln!(
        md,
        "| variant | particles | first plane / depth | second plane / depth | surface / depth | pooled median / depth \
         | depth / P_H | u first / u_H |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for v in variants() {
        let ran =
            known.iter().find(|(sph, r)| v.geometry == ContactGeometry::full() && **sph == v.sph && r.case == case);
        let r = match ran {
            Some((_, r)) => (*r).clone(),
            None => run_contact(case, v.geometry, &v.sph)?,
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {:.2} |",
            v.label,
            r.particles,
            pct(r.p_first, r.p_deep),
            pct(r.p_second, r.p_deep),
            pct(r.p_surface, r.p_deep),
            pct(r.p_pooled, r.p_deep),
            pct(r.p_deep, r.hugoniot.p),
            r.u_first / r.u_hugoniot(),
        );
        rows.push((v, r));
    }
    let with = |role: Role| rows.iter().filter(move |(v, _)| v.role == role);
    let reference = with(Role::Lattice).find(|(v, _)| v.geometry == ContactGeometry::full()).map(|(_, r)| r);
    let cond = with(Role::Conductivity).next().map(|(_, r)| r);
    let (Some(reference), Some(cond)) = (reference, cond) else {
        return Err(ValidateError::Case("the sensitivity table lacks its reference or conductivity row".into()));
    };
    let range = |f: &dyn Fn(&ContactResult) -> f64| {
        let v: Vec<f64> = with(Role::Lattice).map(|(_, r)| f(r)).collect();
        (v.iter().copied().fold(f64::MAX, f64::min), v.iter().copied().fold(f64::MIN, f64::max))
    };
    let span = |(lo, hi): (f64, f64)| format!("{:+.1}% to {:+.1}%", 100.0 * lo, 100.0 * hi);
    let first = range(&|r| r.p_first / r.p_deep - 1.0);
    let second = range(&|r| r.p_second / r.p_deep - 1.0);
    let pooled = range(&|r| r.p_pooled / r.p_deep - 1.0);
    let depth = range(&|r| r.p_deep / r.hugoniot.p - 1.0);
    let by_alpha: Vec<String> = std::iter::once((reference, 1.0))
        .chain(with(Role::Alpha).map(|(v, r)| (r, v.sph.alpha)))
        .map(|(r, alpha)| format!("{} at alpha = {alpha}", pct(r.p_deep, r.hugoniot.p)))
        .collect();
    let shift = with(Role::Numerics)
        .map(|(_, r)| (r.p_deep - reference.p_deep).abs() / reference.hugoniot.p)
        .fold(0.0, f64::max);
    let _ = writeln!(
        md,
        "\nWhat the table says:\n\n\
         - **The surface is two planes on either side of the depth**, the same on every lattice: the first plane \
         {first} against the depth, the second {second}. The first plane carries the wall heat (its energy, \
         last column), which raises its pressure at a given density; the second swings below. Their mean (the \
         surface) follows the depth. The median of their particles pooled ({pooled}) is one plane's value or the \
         midpoint as the two planes' counts in the column differ by a particle or not: the report compares the \
         mean of the two medians. Conductivity (alpha_u = 1) brings the first plane to {cf} of the depth and its \
         energy to {cu:.2} u_H.\n\
         - **The depth's overshoot is the viscosity's**: {depth} against the Hugoniot on the three lattices, \
         {alphas}. The quadratic term (beta), the neighbour \
         count (eta), the step length and the two-level steps move it by {shift:.1} points at most. The front \
         rings at the same amplitude on every lattice, and only the linear term damps it: at the paper's \
         alpha = 1 the running maximum keeps the first swing above the Hugoniot.\n",
        first = span(first),
        second = span(second),
        pooled = span(pooled),
        cf = pct(cond.p_first, cond.p_deep),
        cu = cond.u_first / cond.u_hugoniot(),
        depth = span(depth),
        alphas = by_alpha.join(", "),
        shift = 100.0 * shift,
    );
    Ok(())
}

/// The energy criterion: with conductivity and the Balsara switch both on, the first
/// plane's energy within 1.5 times the Hugoniot energy, for each such candidate.
fn write_energy_check(md: &mut String, runs: &[Formulation], results: &[Vec<Result<ContactResult, ValidateError>>]) {
    let _ = writeln!(
        md,
        "\n**Pass: with conductivity and the Balsara switch both on, the first plane's energy within 1.5 u_H.**\n"
    );
    for (f, rs) in runs.iter().zip(results).filter(|(f, _)| f.sph.conductivity > 0.0 && f.sph.balsara) {
        let ratios: Vec<f64> = rs.iter().filter_map(|r| r.as_ref().ok()).map(|r| r.u_first / r.u_hugoniot()).collect();
        let within = ratios.iter().filter(|&&x| x <= 1.5).count();
        let worst = ratios.iter().copied().fold(f64::MIN, f64::max);
        let _ = writeln!(
            md,
            "- {}: {within} of {} cases within, the largest {worst:.2} u_H: {}",
            f.label,
            rs.len(),
            verdict(within == rs.len())
        );
    }
}

/// What the candidates' table says.
fn write_findings(md: &mut String) {
    let _ = writeln!(
        md,
        "\nWhat the tables say:\n\n\
         - **The closing contact.** With the uniform start a free-surface particle starts at the body density \
         while its own body's kernel sum gives it only 0.5-0.75 of it; when the flyer comes within 2h the \
         continuity equation integrates the new cross-body overlap as compression, so pressure appears across \
         the gap and the first planes end 17-24% above the depth. The kernel-sum start gives the free surface its \
         deficit (zero pressure under the tension floor), which the overlap fills as the bodies meet: no early \
         pressure, and the surface peaks with the depth. Summation density does the same for the surface, but bodies \
         at rest do not stay so: their lattice kernel sum is 0.2% below rho0 (no pressure at the start), and \
         within five steps the particles' movement raises 0.35 GPa, the same in every case.\n\
         - **The continuity forms.** At the paper's speeds the hybrid form (the default) and the standard form \
         agree within 0.1 points in every case: the shock is carried by closing pairs, which both weight by the \
         partner's mass. The volume form's depth is 1.4-3.1 points higher, the start of its over-compression of \
         strong shocks (below).\n\
         - **The depth against the Hugoniot.** In every formulation the peak pressure 0.3-0.5 mm deep overshoots \
         the Hugoniot by 5-17% at the paper's alpha = 1, beta = 2: the shock front rings (particle speed up to \
         1.11 u_p) and the running maximum keeps the first swing; the swings settle about the Hugoniot, as \
         `validate planar` measures on the plateau. The ringing does not shrink with the lattice (a = 0.15 and \
         0.1 mm) or the time step (C_cfl 0.1), and alpha = 2, beta = 4 removes most of it.\n\
         - **The first plane's energy** is 2.2-2.6 times the Hugoniot energy head-on (wall heating, the start-up \
         error of a shock at a wall) and 3.8-4.1 times with sliding (shear heating by the viscosity, which acts on \
         any approaching pair), in every density formulation. Conductivity (alpha_u = 1, Price 2008's \
         v_sig = sqrt(|P_i - P_j| / rhobar)) spreads the wall heat into the planes below; the Balsara switch \
         takes the viscosity off the shear; together they bring the first plane to within about 1.3-1.6 times \
         the Hugoniot energy, each alone only the head-on (conductivity) or part of the sliding excess \
         (Balsara), which in turn lets the sliding surface ring above the depth. With alpha_u = 2 and the \
         switch every first plane is within 1.4 times the Hugoniot energy (the criterion's 1.5), the sliding \
         surfaces 9-10% above the depth.\n\
         - **Kernel-sum re-initialisation** (every 10 steps, the start keeping h0 at the free faces, so that \
         it is the re-initialisation's fixed point) keeps the surface with the depth and no pressure across the \
         gap, like the default; the depth and the first plane's energy stay within 6% of the default's.\n"
    );
}

/// `contact_profile.png`: the peak pressure against initial depth of the head-on
/// 2.52 km/s case, per formulation, with the Hugoniot.
fn plot_profiles(
    out: &Path,
    g: ContactGeometry,
    runs: &[Formulation],
    default: &[ContactResult],
    candidates: &[Vec<Result<ContactResult, ValidateError>>],
) -> Result<(), ValidateError> {
    let at = contact_cases().iter().position(|c| c.v_n == 2.52e3 && c.v_t == 0.0).expect("a 2.52 km/s case");
    let profiles = std::iter::once(Some(&default[at])).chain(candidates.iter().map(|rs| rs[at].as_ref().ok()));
    let mut series: Vec<Series> = profiles
        .zip(runs)
        .enumerate()
        .filter_map(|(k, (r, f))| {
            Some(Series {
                label: f.label.into(),
                points: r?.profile.iter().map(|&(z, p)| (z * 1e3, p / 1e9)).collect(),
                style: if k == 0 { Style::Line } else { Style::Dashed },
                color: k,
            })
        })
        .collect();
    let (r0, depth) = (&default[at], g.depth * 1e3);
    series.push(Series {
        label: "Tillotson Hugoniot".into(),
        points: vec![(0.0, r0.hugoniot.p / 1e9), (depth, r0.hugoniot.p / 1e9)],
        style: Style::Dashed,
        color: 7,
    });
    let png = out.join("contact_profile.png");
    plot::xy(
        &png,
        "Peak pressure by initial depth, 2.52 km/s head-on",
        "depth below the top plane (mm)",
        "median p_peak (GPa)",
        &series,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::InitialDensity;

    /// The head-on quick case at `v_n` in `other` and in the default formulation.
    fn against_default(v_n: f64, other: &SphSection) -> (ContactResult, ContactResult) {
        let (case, g) = (ContactCase { v_n, v_t: 0.0 }, ContactGeometry::quick());
        (run_contact(case, g, other).unwrap(), run_contact(case, g, &SphSection::default()).unwrap())
    }

    /// The uniform start counts the flyer's arriving kernel overlap as compression: the
    /// first planes peak far above the depth and pressure appears across the gap; the
    /// kernel-sum start (the default) has neither, on the same case.
    #[test]
    fn a_uniform_start_doubles_the_contact_pressure_and_the_kernel_sum_start_does_not() {
        let uniform = SphSection { initial_density: InitialDensity::Uniform, ..SphSection::default() };
        let (old, new) = against_default(2.0e3, &uniform);
        assert!(old.p_first / old.p_deep > 1.5, "uniform: first plane {} against depth {}", old.p_first, old.p_deep);
        assert!(old.p_early > 0.2e9, "uniform: {} Pa across the gap", old.p_early);
        assert!((new.p_surface / new.p_deep - 1.0).abs() < 0.10, "surface {} depth {}", new.p_surface, new.p_deep);
        assert!(new.p_early < 0.1e9, "kernel-sum start: {} Pa across the gap", new.p_early);
    }

    /// Behind a strong shock (20 km/s head-on, compression 3) the volume form's partner
    /// weight rho_i/rho_j > 1 over-compresses: the depth ends far above the Hugoniot and
    /// the surface far above the depth. The hybrid form (the default) keeps the depth
    /// within the overshoot the front has at the paper's speeds (10-16%, the report).
    #[test]
    fn the_volume_form_over_compresses_a_strong_shock_and_the_hybrid_form_does_not() {
        use crate::config::ContinuityForm;
        let volume = SphSection { continuity: ContinuityForm::Volume, ..SphSection::default() };
        let (old, new) = against_default(20e3, &volume);
        let p_h = new.hugoniot.p;
        assert!(old.p_deep / p_h > 1.2, "volume: depth {} against P_H {p_h}", old.p_deep);
        assert!(old.p_surface / old.p_deep > 1.2, "volume: surface {} depth {}", old.p_surface, old.p_deep);
        assert!(new.p_deep / p_h < 1.16, "hybrid: depth {} against P_H {p_h}", new.p_deep);
        assert!(new.p_surface / new.p_deep < 1.15, "hybrid: surface {} depth {}", new.p_surface, new.p_deep);
    }
}
