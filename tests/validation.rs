//! `ejecta validate planar --quick`, the CI version of the planar-impact verification.

mod common;
use common::{ejecta_ok, scratch};

/// At the quick lattice (a = 0.15 mm, seven particles across the shocked plateau) the
/// plateau pressure is 7-11% low (it converges with resolution: -3.6% at 0.1 mm, -2.0%
/// at 0.07 mm; see docs/validation/planar.md), so the bound here is 12%; the shock
/// speed, fitted over many steps, is within 5%.
#[test]
fn quick_planar_validation_writes_its_report_and_agrees_with_the_hugoniot() {
    let dir = scratch("validate_quick");
    let out = ejecta_ok(&["validate", "planar", "--quick", "--out", dir.to_str().unwrap()]);
    let rows: Vec<Vec<f64>> = out.lines().skip(1).map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 2);
    for row in rows {
        let (v, p, ph, us, ush) = (row[0], row[1], row[2], row[3], row[4]);
        assert!((p / ph - 1.0).abs() < 0.12, "{v} km/s: P {p} vs {ph} GPa");
        assert!((us / ush - 1.0).abs() < 0.05, "{v} km/s: U_s {us} vs {ush} km/s");
    }
    let md = std::fs::read_to_string(dir.join("planar.md")).unwrap();
    assert!(md.contains("| v (km/s) |") && md.contains("Pass: P and U_s within 3%"));
    assert!(dir.join("planar.png").metadata().unwrap().len() > 0);
}

/// `validate contact --quick` (a = 0.15 mm): flyers that close a gap of 3a. With the
/// default (kernel-sum) start, the mean of the first two target planes' peaks is within
/// 10% of the material 0.3-0.5 mm deep and nothing reaches 0.1 GPa across the gap, head-on and
/// sliding, at 2, 2.52 and 4.18 km/s (the report's criteria). The depth's peak
/// pressure is left to the report: with the paper's viscosity (alpha = 1) the shock
/// front overshoots the Hugoniot by 10-14% at any resolution (docs/validation/contact.md).
#[test]
fn quick_contact_validation_closes_gaps_without_a_pressure_spike() {
    let dir = scratch("validate_contact");
    let out = ejecta_ok(&["validate", "contact", "--quick", "--out", dir.to_str().unwrap()]);
    let rows = csv_rows(&out, "contact_v_n_km_s");
    assert_eq!(rows.len(), 6);
    for row in rows {
        let (vn, vt, surface, deep, early) = (row[0], row[1], row[5], row[6], row[7]);
        assert!((surface / deep - 1.0).abs() < 0.10, "{vn}/{vt} km/s: surface {surface} against depth {deep} GPa");
        assert!(early < 0.1, "{vn}/{vt} km/s: {early} GPa across the gap");
    }
    let md = std::fs::read_to_string(dir.join("contact.md")).unwrap();
    assert!(md.contains("surface within 10% of depth"));
    assert!(dir.join("contact_profile.png").metadata().unwrap().len() > 0);
}

fn csv_rows(out: &str, header_start: &str) -> Vec<Vec<f64>> {
    let mut lines = out.lines().skip_while(|l| !l.starts_with(header_start));
    assert!(lines.next().is_some(), "no {header_start} block in:\n{out}");
    lines
        .take_while(|l| !l.is_empty() && l.as_bytes()[0].is_ascii_digit())
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect()
}

/// Sedov at the quick lattice (a = 40 mm, h0 = 30 mm): the shock radius within 3% (the
/// criterion of the full case) plus the binning error of the estimator, a/4 over R
/// (5% at R = 0.2 m, 2.9% at 0.35 m); the peak compression can approach but not pass the
/// strong-shock limit 4 (+10% for f32 and summation noise); energy conserved to 2e-3 (the
/// kernel-sum density is not exactly consistent with the P dV work of the energy
/// equation: -5e-4 measured at two resolutions). The same bounds hold for the impact
/// configs' formulation (continuity density in the hybrid form: measured +5.0 to -5.7% in
/// R, peak 1.5-2.0, energy -3.8e-4) and for it with the kernel-sum re-initialisation
/// every 10 steps (+1.8 to +5.1%, peak 1.8-2.4, energy +2.4e-4).
#[test]
fn quick_sedov_blast_follows_the_similarity_solution() {
    let dir = scratch("validate_sedov");
    let out = ejecta_ok(&["validate", "sedov", "--quick", "--out", dir.to_str().unwrap()]);
    let rows = csv_rows(&out, "sedov_t_ms");
    // Three times each of the case's formulation, the impact configs' and theirs with
    // the re-initialisation.
    assert_eq!(rows.iter().map(|r| r[6]).collect::<Vec<_>>(), [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0]);
    for row in rows {
        let (r_exact, r_sph, peak, drift) = (row[1], row[2], row[3], row[4]);
        let bound = 0.03 + 0.25 * 0.04 / r_exact;
        assert!((r_sph / r_exact - 1.0).abs() < bound, "R {r_sph} vs {r_exact} m (bound {bound})");
        assert!(peak > 1.5 && peak < 4.4, "peak compression {peak}");
        assert!(drift.abs() < 2e-3, "energy drift {drift}");
    }
    let md = std::fs::read_to_string(dir.join("sedov.md")).unwrap();
    assert!(md.contains("Pass: within 3%"));
    for f in ["sedov_rho.png", "sedov_v.png", "sedov_p.png", "sedov_profile.csv"] {
        assert!(dir.join(f).metadata().unwrap().len() > 0, "{f}");
    }
}

/// Noh at the quick lattice, in its three formulations (the impact default with
/// conductivity, that with the kernel-sum re-initialisation, and the gas case's own):
/// what SPH must reproduce whatever its resolution. The
/// inflow ahead of the shock is kinematic: density rho0 (1 + t/r)^2 within 3%; the
/// shocked gas is at rest (|v_r| < 0.1 v0); energy is conserved to 1e-3; and the front
/// moves at the Rankine-Hugoniot speed v0/3 within 15% between t = 0.2 and 0.4 s. (The
/// plateau density and the front's offset are resolution-limited: see
/// docs/validation/noh.md.)
#[test]
fn quick_noh_implosion_has_the_exact_inflow_and_shock_speed() {
    let dir = scratch("validate_noh");
    let out = ejecta_ok(&["validate", "noh", "--quick", "--out", dir.to_str().unwrap()]);
    let rows = csv_rows(&out, "noh_t_s");
    assert_eq!(rows.iter().map(|r| r[10]).collect::<Vec<_>>(), [1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 0.0, 0.0, 0.0]);
    for row in &rows {
        let (inflow, inner, drift) = (row[5], row[6], row[7]);
        assert!(inflow < 0.03, "inflow density error {inflow} (form {})", row[10]);
        assert!(inner < 0.1, "shocked gas moving at {inner} v0 (form {})", row[10]);
        assert!(drift.abs() < 1e-3, "energy drift {drift} (form {})", row[10]);
    }
    for run in rows.chunks(3) {
        let speed = (run[2][2] - run[0][2]) / (run[2][0] - run[0][0]);
        assert!((speed * 3.0 - 1.0).abs() < 0.15, "shock speed {speed} m/s against 1/3 (form {})", run[0][10]);
    }
    assert!(dir.join("noh_rho.png").metadata().unwrap().len() > 0);
}

/// What the Noh report's section on the under-dense core measures, at the quick
/// lattice: the cold inflow feels only the viscosity's quadratic term, so each doubling
/// of beta (1, 2, 4 at alpha = 1) heats the gas the shock stops first more. The plateau
/// falls by at least 15% a doubling (measured: 27% and 36%) and the front runs at least
/// 5 points further ahead of t/3 (measured: 11 points each), at t = 0.4 s.
#[test]
fn quick_noh_core_thins_as_the_quadratic_viscosity_grows() {
    use ejecta::validate::noh::{NohCase, NohForm, run_noh};
    let last: Vec<(f64, f64)> = [1.0, 2.0, 4.0]
        .into_iter()
        .map(|beta| {
            let r = run_noh(&NohCase { beta, ..NohCase::new(true) }, NohForm::ImpactConductivity).unwrap();
            let p = r.last();
            (p.plateau.expect("a plateau at the quick case's last time").mean, p.radius_error())
        })
        .collect();
    for w in last.windows(2) {
        let ((rho_weak, ahead_weak), (rho_strong, ahead_strong)) = (w[0], w[1]);
        assert!(rho_strong < 0.85 * rho_weak, "plateau {rho_strong} against {rho_weak} at half the beta");
        assert!(ahead_strong > ahead_weak + 0.05, "front {ahead_strong:+.3} against {ahead_weak:+.3} at half the beta");
    }
}

/// Run outside the repository without --out, validate asks for a directory instead of
/// making a docs/ wherever it runs.
#[test]
fn validate_elsewhere_asks_for_out() {
    let dir = scratch("validate-elsewhere");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ejecta"))
        .args(["validate", "planar", "--quick"])
        .current_dir(&dir)
        .output()
        .unwrap();
    common::assert_one_line_error(&out, &["--out"]);
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "it wrote into {}", dir.display());
}
