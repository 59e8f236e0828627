//! Solver verification: conservation on the smoke case, the planar-impact shock state
//! against the Tillotson Hugoniot, and the `run` command as a user drives it.

mod common;
use common::{assert_one_line_error, ejecta, scratch};
use ejecta::config::Config;
use ejecta::hugoniot;
use ejecta::materials::MaterialLibrary;
use ejecta::setup::Setup;
use ejecta::solver::Solver;
use std::path::Path;

fn solver_for(config: &str) -> (Solver, Setup) {
    let (cfg, lib) = Config::load(Path::new(config), &MaterialLibrary::builtin()).unwrap();
    let setup = Setup::from_config(&cfg, &lib);
    (Solver::new(&setup, &cfg.sph), setup)
}

fn run_to_end(s: &mut Solver, t_end: f64) {
    while s.t < t_end * (1.0 - 1e-12) {
        s.advance(t_end - s.t).unwrap();
    }
}

/// The smoke impact to its end (4.8 us). Momentum: the pair forces are antisymmetric and
/// the step is global, so only f32 round-off changes it (bound 1e-4 of |p0|). Energy:
/// the scheme conserves it to the integrator's truncation error (bound 1%).
#[test]
fn smoke_run_conserves_momentum_and_energy() {
    let (mut s, setup) = solver_for("configs/smoke.toml");
    let d0 = s.diagnostics();
    run_to_end(&mut s, setup.t_end);
    let d1 = s.diagnostics();
    let p0 = d0.momentum.iter().map(|v| v * v).sum::<f64>().sqrt();
    let dp = (0..3).map(|k| (d1.momentum[k] - d0.momentum[k]).powi(2)).sum::<f64>().sqrt();
    assert!(dp < 1e-4 * p0, "momentum change {dp:e} of {p0:e}");
    let de = (d1.e_tot() - d0.e_tot()).abs() / d0.e_tot();
    assert!(de < 0.01, "energy drift {de:e}");
    assert_eq!(d1.mass, d0.mass, "mass is carried by particles and never changes");
    // The impact really happened: a third of the kinetic energy became heat.
    assert!(d1.e_int > 0.2 * d0.e_kin, "e_int {} of e_kin0 {}", d1.e_int, d0.e_kin);
}

/// Flyer on target at 2 km/s. By symmetry the shocked target moves at u_p = v/2; its
/// pressure must be the Hugoniot pressure at that u_p. The shocked region of the central
/// column is located from the velocity field alone: the front is where the target moves
/// at u_p/2 (mid-ramp). The plateau measured runs from 2 h0 behind the front (the ramp's
/// half-width is about the kernel support) to 1 h0 below the contact. SPH on a lattice
/// rings behind a planar shock (+-10% in u_p over ~0.3 mm here), so the plateau mean,
/// not a thin slice, is the shocked state.
#[test]
fn planar_impact_matches_hugoniot() {
    let (mut s, setup) = solver_for("configs/planar-pc-v2.toml");
    run_to_end(&mut s, setup.t_end);
    let v = 2000.0;
    let up = v / 2.0;
    let target_ids = setup.count()[0] as u32;
    let p = &s.p;
    let column: Vec<usize> =
        (0..p.len()).filter(|&k| p.id[k] < target_ids && p.x[k].abs() < 3e-4 && p.y[k].abs() < 3e-4).collect();
    let moving: Vec<usize> = column.iter().copied().filter(|&k| -p.vz[k] > 0.5 * up as f32).collect();
    let front = moving.iter().map(|&k| p.z[k]).fold(f32::MAX, f32::min);
    let contact = column.iter().map(|&k| p.z[k]).fold(f32::MIN, f32::max);
    let h0 = p.h0[column[0]];
    let (lo, hi) = (front + 2.0 * h0, contact - h0);
    let mid: Vec<usize> = column.iter().copied().filter(|&k| p.z[k] > lo && p.z[k] < hi).collect();
    assert!(mid.len() >= 20, "only {} particles in the measured region", mid.len());
    let mean = |f: &dyn Fn(usize) -> f64| mid.iter().map(|&k| f(k)).sum::<f64>() / mid.len() as f64;
    let p_sph = mean(&|k| p.p[k] as f64);
    let up_sph = mean(&|k| -p.vz[k] as f64);
    let mat = &setup.materials[0];
    let h = hugoniot::planar_impact(&mat.eos, mat.rho0().unwrap(), v).unwrap();
    eprintln!(
        "planar impact 2 km/s: {} particles measured, u_p {up_sph:.1} m/s (Hugoniot {:.1}), P {:.4} GPa (Hugoniot {:.4})",
        mid.len(),
        h.up,
        p_sph / 1e9,
        h.p / 1e9
    );
    assert!((up_sph / h.up - 1.0).abs() < 0.05, "u_p {up_sph} vs {}", h.up);
    assert!((p_sph / h.p - 1.0).abs() < 0.05, "P {p_sph:e} vs Hugoniot {:e}", h.p);
    // The front has travelled at about U_s (loose: the front is a few h wide).
    let us_sph = -front as f64 / setup.t_end;
    assert!((us_sph / h.us - 1.0).abs() < 0.15, "front speed {us_sph} vs U_s {}", h.us);
}

#[test]
fn run_command_writes_config_and_log_and_guards_output() {
    let dir = scratch("run_command");
    let out = dir.join("smoke");
    let o = out.to_str().unwrap();
    let r = ejecta(&["run", "configs/smoke.toml", "--out", o, "--until-us", "0.3"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    let mut lines = log.lines();
    assert_eq!(lines.next().unwrap(), "step,t_us,dt_ns,e_kin_j,e_int_j,e_tot_j,px,py,pz,p_max_gpa,n_ejecta,wall_s");
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    assert!(rows.len() > 5);
    assert!(rows.iter().all(|r| r.len() == 12));
    assert!((rows.last().unwrap()[1] - 0.3).abs() < 1e-6, "stopped at --until-us");
    assert!(rows.windows(2).all(|w| w[1][0] == w[0][0] + 1.0 && w[1][1] > w[0][1]));
    // The resolved config is a valid config equal to the original after resolution.
    let lib = MaterialLibrary::builtin();
    let (resolved, _) = Config::load(&out.join("config.toml"), &lib).unwrap();
    let (original, _) = Config::load(Path::new("configs/smoke.toml"), &lib).unwrap();
    assert_eq!(resolved, original);
    // An existing run is refused, and left as it was.
    let again = ejecta(&["run", "configs/smoke.toml", "--out", o]);
    assert_one_line_error(&again, &["already exists", "--force"]);
    assert_eq!(std::fs::read_to_string(out.join("log.csv")).unwrap(), log);
    let forced = ejecta(&["run", "configs/smoke.toml", "--out", o, "--until-us", "-0.1", "--force"]);
    assert!(forced.status.success());
}

#[test]
fn bad_configs_give_one_line_errors() {
    let dir = scratch("bad_configs");
    let good = std::fs::read_to_string("configs/smoke.toml").unwrap();
    let cases = [
        ("unknown_key", good.replace("\nn_imp = 300\n", "\nn_imp = 300\nspeed = 3\n"), vec!["unknown field", "speed"]),
        (
            "negative_radius",
            good.replace("projectile_radius_mm = 2.4", "projectile_radius_mm = -2.4"),
            vec!["impact.projectile_radius_mm", "positive"],
        ),
        ("angle_zero", good.replace("angle_deg = 45.0", "angle_deg = 0.0"), vec!["impact.angle_deg", "(0, 90]"]),
        ("angle_120", good.replace("angle_deg = 45.0", "angle_deg = 120.0"), vec!["impact.angle_deg", "120"]),
        ("not_toml", "[run\nt_end_us = 1".to_string(), vec!["not_toml.toml", "line 1"]),
    ];
    for (name, text, needles) in cases {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, text).unwrap();
        let out = dir.join(format!("{name}-run"));
        let r = ejecta(&["run", path.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_one_line_error(&r, &needles);
        assert!(!out.exists(), "{name}: a bad config must not create the run directory");
    }
    let missing = ejecta(&["run", "/nonexistent/config.toml", "--out", dir.join("m").to_str().unwrap()]);
    assert_one_line_error(&missing, &["/nonexistent/config.toml"]);
}
