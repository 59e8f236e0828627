//! Solver verification: conservation on the smoke case, the planar-impact shock state
//! against the Tillotson Hugoniot, and the `run` command as a user drives it.

mod common;
use common::{assert_one_line_error, disk_mb, ejecta, ejecta_ok, scratch};
use ejecta::config::Config;
use ejecta::physics::hugoniot;
use ejecta::physics::materials::MaterialLibrary;
use ejecta::setup::Setup;
use ejecta::solver::{Diagnostics, Solver, Start};
use ejecta::validate::measure_planar_shock;
use std::path::Path;

fn solver_for(config: &str) -> (Solver, Setup) {
    let (cfg, lib) = Config::load(Path::new(config), &MaterialLibrary::builtin()).unwrap();
    let setup = Setup::from_config(&cfg, &lib);
    (Solver::new(&setup, &cfg.sph), setup)
}

/// The solver of `config` with global steps only (no two-level cycles).
fn global_solver_for(config: &str) -> (Solver, Setup) {
    let (mut s, setup) = solver_for(config);
    s.params.two_level = false;
    (s, setup)
}

/// Momentum change relative to the initial momentum, and relative energy drift.
fn conservation(d0: &Diagnostics, d1: &Diagnostics) -> (f64, f64) {
    let p0 = d0.momentum.iter().map(|v| v * v).sum::<f64>().sqrt();
    let dp = (0..3).map(|k| (d1.momentum[k] - d0.momentum[k]).powi(2)).sum::<f64>().sqrt();
    (dp / p0, (d1.e_tot() - d0.e_tot()).abs() / d0.e_tot())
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
    let (s, setup) = global_solver_for("configs/smoke.toml");
    run_conserves_momentum_and_energy(s, setup.t_end);
}

/// The same with conductivity and the Balsara switch: the conduction term is
/// antisymmetric in each pair and the switch scales a symmetric viscosity, so the same
/// bounds hold.
#[test]
fn smoke_run_with_conductivity_and_balsara_conserves_momentum_and_energy() {
    let (mut s, setup) = global_solver_for("configs/smoke.toml");
    (s.params.pair.conductivity, s.params.pair.balsara) = (1.0, true);
    run_conserves_momentum_and_energy(s, setup.t_end);
}

fn run_conserves_momentum_and_energy(mut s: Solver, t_end: f64) {
    let d0 = s.diagnostics();
    run_to_end(&mut s, t_end);
    let d1 = s.diagnostics();
    let (dp, de) = conservation(&d0, &d1);
    assert!(dp < 1e-4, "momentum change {dp:e} of |p0|");
    assert!(de < 0.01, "energy drift {de:e}");
    assert_eq!(d1.mass, d0.mass, "mass is carried by particles and never changes");
    // The impact really happened: a third of the kinetic energy became heat.
    assert!(d1.e_int > 0.2 * d0.e_kin, "e_int {} of e_kin0 {}", d1.e_int, d0.e_kin);
}

/// The smoke impact to its end with two-level cycles (the default) against global steps.
/// The cycles must be taken and save force evaluations (5% at least, the least gain a
/// cycle is taken for; 13% measured at this coarse resolution, where blocks are large
/// against the contact zone). Their forces between fine steps, from fast to slow blocks,
/// act on the fast side only, an error of the cycle's truncation order: energy within the same
/// 1% bound, momentum within the global test's 1e-4 of |p0| (3e-5 measured, 5e-5 on
/// the n_imp = 1e4 run). The outcome is the global run's: the heat deposited within
/// 1e-3 (two second-order schemes; 1e-5 measured) and the ejecta count within 2%.
#[test]
fn two_level_cycles_save_work_and_follow_global_steps() {
    let (mut g, setup) = global_solver_for("configs/smoke.toml");
    let (mut s, _) = solver_for("configs/smoke.toml");
    assert!(s.params.two_level, "the default");
    let d0 = s.diagnostics();
    run_to_end(&mut g, setup.t_end);
    let mut calls = 0;
    while s.t < setup.t_end * (1.0 - 1e-12) {
        s.advance(setup.t_end - s.t).unwrap();
        calls += 1;
    }
    assert!(s.step > calls + 20, "{} fine steps in {calls} calls: few cycles", s.step);
    assert!(
        (s.particle_updates as f64) < 0.95 * g.particle_updates as f64,
        "{} force evaluations against {} with global steps",
        s.particle_updates,
        g.particle_updates
    );
    let (d1, dg) = (s.diagnostics(), g.diagnostics());
    let (dp, de) = conservation(&d0, &d1);
    assert!(dp < 1e-4, "momentum change {dp:e} of |p0|");
    assert!(de < 0.01, "energy drift {de:e}");
    assert!((d1.e_int / dg.e_int - 1.0).abs() < 1e-3, "heat {} against {} J", d1.e_int, dg.e_int);
    let ejecta = (d1.n_ejecta as f64, dg.n_ejecta as f64);
    assert!((ejecta.0 / ejecta.1 - 1.0).abs() < 0.02, "ejecta {ejecta:?}");
}

/// Flyer on target at 2 km/s. By symmetry the shocked target moves at u_p = v/2; its
/// pressure must be the Hugoniot pressure at that u_p, within 5%. The plateau of the
/// central column is measured as `measure_planar_shock` documents.
#[test]
fn planar_impact_matches_hugoniot() {
    let (mut s, setup) = solver_for("configs/verify/planar.toml");
    run_to_end(&mut s, setup.t_end);
    let v = 2000.0;
    let target_ids = setup.count()[0] as u32;
    let m = measure_planar_shock(&s.p, s.params.h0, target_ids, 3e-4, v / 2.0).expect("a shocked plateau");
    assert!(m.n >= 20, "only {} particles in the measured region", m.n);
    let (p_sph, up_sph, front) = (m.p, m.up, m.front_z);
    let mat = &setup.materials[0];
    let h = hugoniot::planar_impact(&mat.eos, mat.rho0().unwrap(), v).unwrap();
    eprintln!(
        "planar impact 2 km/s: {} particles measured, u_p {up_sph:.1} m/s (Hugoniot {:.1}), P {:.4} GPa (Hugoniot {:.4})",
        m.n,
        h.up,
        p_sph / 1e9,
        h.p / 1e9
    );
    assert!((up_sph / h.up - 1.0).abs() < 0.05, "u_p {up_sph} vs {}", h.up);
    assert!((p_sph / h.p - 1.0).abs() < 0.05, "P {p_sph:e} vs Hugoniot {:e}", h.p);
    // The front has travelled at about U_s (loose: the front is a few h wide).
    let us_sph = -front / setup.t_end;
    assert!((us_sph / h.us - 1.0).abs() < 0.15, "front speed {us_sph} vs U_s {}", h.us);
}

#[test]
fn run_command_writes_config_and_log_and_guards_output() {
    let dir = scratch("run_command");
    let out = dir.join("smoke");
    let o = out.to_str().unwrap();
    let ran = ejecta(&["run", "configs/smoke.toml", "--out", o, "--until-us", "0.3"]);
    assert!(ran.status.success());
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    let mut lines = log.lines();
    assert_eq!(lines.next().unwrap(), "step,t_us,dt_ns,e_kin_j,e_int_j,e_tot_j,px,py,pz,p_max_gpa,n_ejecta,wall_s");
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    assert!(rows.len() > 5);
    assert!(rows.iter().all(|r| r.len() == 12));
    assert!((rows.last().unwrap()[1] - 0.3).abs() < 1e-6, "stopped at --until-us");
    // A row per step, or per two-level cycle of two or three fine steps.
    assert!(rows.windows(2).all(|w| [1.0, 2.0, 3.0].contains(&(w[1][0] - w[0][0])) && w[1][1] > w[0][1]));
    // The closing summary says what the run did: its snapshots (-0.2, 0, 0.2 and the
    // stop at 0.3 us), disk, the largest pressure and the ejecta of the log.
    let stderr = String::from_utf8_lossy(&ran.stderr);
    let summary = stderr.lines().last().unwrap();
    let p_max = rows.iter().map(|r| r[9]).fold(0.0, f64::max);
    for needle in [
        "run: t = 0.3000 us, 4 snapshots".to_string(),
        format!("{} MB on disk", disk_mb(&out)),
        format!("max P {p_max:.3} GPa"),
        format!("{} ejecta particles", rows.last().unwrap()[10]),
    ] {
        assert!(summary.contains(&needle), "{needle:?} not in {summary:?}");
    }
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

/// `--force` replaces only a run directory this program wrote (or an empty one), and of
/// it only what a run writes; a directory another run holds is refused, naming its pid.
#[test]
fn force_replaces_only_runs_and_a_held_run_is_refused() {
    let dir = scratch("force_and_lock");
    let run = |out: &Path, extra: &[&str]| {
        let mut args = vec!["run", "configs/smoke.toml", "--out", out.to_str().unwrap(), "--until-us", "-0.15"];
        args.extend_from_slice(extra);
        ejecta(&args)
    };
    // A user's directory: refused, and nothing in it touched.
    let thesis = dir.join("thesis");
    std::fs::create_dir_all(&thesis).unwrap();
    std::fs::write(thesis.join("thesis.tex"), "chapter 1").unwrap();
    let r = run(&thesis, &["--force"]);
    assert_one_line_error(&r, &["not a run directory", ".ejecta-run", "--force replaces"]);
    assert_eq!(std::fs::read_to_string(thesis.join("thesis.tex")).unwrap(), "chapter 1");
    assert_eq!(std::fs::read_dir(&thesis).unwrap().count(), 1, "nothing added to a refused directory");
    // An empty directory is taken.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(run(&empty, &["--force"]).status.success());
    // A run directory: its run files replaced, a foreign file beside them kept.
    let out = dir.join("run");
    assert!(run(&out, &[]).status.success());
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    std::fs::write(out.join("snapshots").join("snap_00099.ejs"), "stale").unwrap();
    assert!(run(&out, &["--force"]).status.success());
    assert_eq!(std::fs::read_to_string(out.join("notes.txt")).unwrap(), "mine");
    assert!(!out.join("snapshots").join("snap_00099.ejs").exists(), "a stale snapshot of the old run stays");
    assert!(out.join("log.csv").exists() && out.join(".ejecta-run").exists());
    // Held by another run (here this test, as pid 4242): replace and resume refused.
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    let mut held = std::fs::OpenOptions::new().write(true).open(out.join(".ejecta-lock")).unwrap();
    held.try_lock().unwrap();
    held.set_len(0).unwrap();
    std::io::Write::write_all(&mut held, b"4242").unwrap();
    for extra in [&["--force"][..], &["--resume"][..]] {
        assert_one_line_error(&run(&out, extra), &["in use by another ejecta run", "(pid 4242)"]);
    }
    assert_eq!(std::fs::read_to_string(out.join("log.csv")).unwrap(), log, "the held run's log is kept");
    drop(held);
    assert!(run(&out, &["--force"]).status.success(), "the lock goes with its holder");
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
        (
            "angle_120",
            good.replace("angle_deg = 45.0", "angle_deg = 120.0"),
            vec!["angle_120.toml", "impact.angle_deg", "120"],
        ),
        // Thousands of neighbours per particle: a run that does not end.
        ("eta_huge", format!("{good}\n[sph]\neta = 1e300\n"), vec!["eta_huge.toml", "sph.eta", "[0.8, 3]"]),
        ("cfl_above_one", format!("{good}\n[sph]\nc_cfl = 2.0\n"), vec!["sph.c_cfl", "[0, 1]"]),
        (
            "reinit_summation",
            format!("{good}\n[sph]\ndensity = \"summation\"\ndensity_reinit_steps = 10\n"),
            vec!["sph.density_reinit_steps", "summation"],
        ),
        // Refused before anything is counted or written: ids are 32-bit, and 5e9
        // snapshots fit on no disk.
        ("too_many_particles", good.replace("n_imp = 300", "n_imp = 1e12"), vec!["particles", "32-bit", "n_imp"]),
        (
            "too_many_snapshots",
            format!("{good}\n[output]\nsnapshot_interval_us = 1e-9\n"),
            vec!["snapshots", "free", "snapshot_interval_us", "--force-disk"],
        ),
        ("start_in_contact", good.replace("t_start_us = -0.2", "t_start_us = 1.0"), vec!["run.t_start_us", "<= 0"]),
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
    // A history id past the last particle is refused before `--force` clears the old run.
    let old = dir.join("old-run");
    std::fs::create_dir_all(&old).unwrap();
    std::fs::write(old.join("log.csv"), "kept").unwrap();
    let path = dir.join("bad_history_id.toml");
    std::fs::write(&path, format!("{good}\n[output.history]\nids = [3, 99999999]\n")).unwrap();
    let r = ejecta(&["run", path.to_str().unwrap(), "--out", old.to_str().unwrap(), "--force"]);
    assert_one_line_error(&r, &["[output.history] ids", "99999999", "does not exist"]);
    assert_eq!(std::fs::read_to_string(old.join("log.csv")).unwrap(), "kept");
    let missing = ejecta(&["run", "/nonexistent/config.toml", "--out", dir.join("m").to_str().unwrap()]);
    assert_one_line_error(&missing, &["/nonexistent/config.toml"]);
    // Command-line values that would do nothing or take the machine for minutes.
    let out = dir.join("opts");
    for (flag, value, needles) in [
        ("--until-us", "-5", vec!["--until-us", "after the run's start"]),
        ("--threads", "100000", vec!["--threads", "1024"]),
    ] {
        let o = ejecta(&["run", "configs/smoke.toml", "--out", out.to_str().unwrap(), flag, value]);
        assert_one_line_error(&o, &needles);
        assert!(!out.exists(), "{flag} {value} created the run directory");
    }
}

/// A run stores the materials it uses from a --materials file in its config.toml:
/// analyze reads the run without the file, and the stored config resumes it.
#[test]
fn a_run_keeps_the_materials_it_was_given() {
    let dir = scratch("own_materials");
    let mats = dir.join("m.toml");
    std::fs::write(
        &mats,
        "[[material]]\nname = \"pc-soft\"\neos = \"tillotson\"\nsource = \"test\"\nrho0_kg_m3 = 1194\na = 0.5\nb = 1.0\n\
         A_gpa = 8.0\nB_gpa = 6.0\nE0_mj_kg = 2.0\nalpha = 5.0\nbeta = 5.0\nEiv_mj_kg = 0.28\nEcv_mj_kg = 1.3\n",
    )
    .unwrap();
    let cfg = dir.join("c.toml");
    let smoke = std::fs::read_to_string("configs/smoke.toml").unwrap();
    std::fs::write(&cfg, smoke.replace("target_material = \"polycarbonate\"", "target_material = \"pc-soft\""))
        .unwrap();
    let run = dir.join("run");
    let r = run.to_str().unwrap();
    ejecta_ok(&["--materials", mats.to_str().unwrap(), "run", cfg.to_str().unwrap(), "--out", r, "--until-us", "0.2"]);
    std::fs::remove_file(&mats).unwrap();
    let stored = run.join("config.toml");
    assert!(std::fs::read_to_string(&stored).unwrap().contains("pc-soft"));
    ejecta_ok(&["analyze", "pressure", r]);
    let copy = dir.join("stored.toml");
    std::fs::copy(&stored, &copy).unwrap();
    ejecta_ok(&["run", copy.to_str().unwrap(), "--out", r, "--resume", "--until-us", "0.4"]);
}

/// The smoke impact simulated on the kept side of mirror `planes` (bit 0 x = 0, bit 1
/// y = 0) against the full domain, `steps` steps each with `two_level` as given:
/// the largest difference of each field over the kept particles, as a share of the
/// field's range in the full domain. With global steps each step's length is asserted
/// within `bound` (relative) of the other's.
fn mirror_against_full(angle: f64, planes: u8, steps: usize, two_level: bool, bound: f64) -> Vec<(&'static str, f64)> {
    use ejecta::solver::Planes;
    let text = std::fs::read_to_string("configs/smoke.toml").unwrap().replace("45.0", &format!("{angle:.1}"));
    let (cfg, lib) = Config::parse(&text, Path::new("smoke.toml"), &MaterialLibrary::builtin()).unwrap();
    let full_setup = Setup::from_config(&cfg, &lib);
    let mut half_setup = full_setup.clone();
    half_setup.planes = Planes(planes);
    let (mut full, mut half) = (Solver::new(&full_setup, &cfg.sph), Solver::new(&half_setup, &cfg.sph));
    full.params.two_level = two_level;
    half.params.two_level = two_level;
    assert!(half.ghost_count() > 0);
    // A kept particle's full-domain twin: the one built at the same site.
    let key = |p: &ejecta::particles::Particles, k: usize| [p.x[k], p.y[k], p.z[k]].map(f32::to_bits);
    let built = full_setup.build(cfg.sph.eta);
    let site: std::collections::HashMap<[u32; 3], u32> =
        (0..built.len()).map(|k| (key(&built, k), built.id[k])).collect();
    let kept = half_setup.build(cfg.sph.eta);
    let twin: Vec<u32> = (0..kept.len()).map(|k| site[&key(&kept, k)]).collect();
    if two_level {
        // Each its own cycles (their blocks differ), to the same time.
        let t_end = full.t + steps as f64 * 2e-8;
        for s in [&mut full, &mut half] {
            while s.t < t_end - 1e-15 {
                s.advance(t_end - s.t).unwrap();
            }
        }
    } else {
        for _ in 0..steps {
            let (a, b) = (full.advance(1.0).unwrap(), half.advance(1.0).unwrap());
            // A step is its limiting particle's h / signal or sqrt(h / |a|): the largest
            // signal or |a|, whose round-off is the fields' own.
            assert!((a / b - 1.0).abs() < bound, "steps of {a} and {b} s");
        }
    }
    assert!((full.t / half.t - 1.0).abs() < 1e-6);
    let (f, h) = (&full.p, &half.p);
    let mut at = vec![0usize; f.len()];
    f.id.iter().enumerate().for_each(|(k, &id)| at[id as usize] = k);
    let fields: [(&str, &[f32], &[f32]); 10] = [
        ("x", &f.x, &h.x),
        ("y", &f.y, &h.y),
        ("z", &f.z, &h.z),
        ("vx", &f.vx, &h.vx),
        ("vy", &f.vy, &h.vy),
        ("vz", &f.vz, &h.vz),
        ("rho", &f.rho, &h.rho),
        ("u", &f.u, &h.u),
        ("p", &f.p, &h.p),
        ("h", &f.h, &h.h),
    ];
    fields
        .iter()
        .map(|&(name, fv, hv)| {
            let range = fv.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
            let worst = (0..h.len())
                .filter(|&k| (h.id[k] as usize) < twin.len())
                .map(|k| (fv[at[twin[h.id[k] as usize] as usize]] as f64 - hv[k] as f64).abs())
                .fold(0.0, f64::max);
            (name, worst / range.max(f64::MIN_POSITIVE))
        })
        .collect()
}

/// The half-domain smoke impact (mirror plane y = 0) and the quarter-domain vertical
/// one (planes x = 0 and y = 0) equal the full domain field by field for every kept
/// particle: with global steps to f32 round-off (the same sums in another order) over
/// 100 steps, through the contact at t = 0 to 1.9 us (measured at most 2.3e-6 of a
/// field's range, the step lengths within 1.4e-6 of each other); with two-level steps each run takes the cycles of its own blocks,
/// and the two schedules differ by up to 9e-4 of a range over 40 steps' time (within
/// the resume test's 1e-3, the same kind of difference).
#[test]
fn a_half_and_a_quarter_domain_with_mirror_planes_equal_the_full_domain() {
    for (angle, planes) in [(45.0, 2u8), (90.0, 3)] {
        for (two_level, steps, bound) in [(false, 100, 1e-5), (true, 40, 1e-3)] {
            for (field, d) in mirror_against_full(angle, planes, steps, two_level, bound) {
                assert!(d < bound, "{angle} deg, planes {planes}, two-level {two_level}: {field} differs by {d:e}");
            }
        }
    }
}

/// `bench --planes` simulates the kept side of mirror planes with ghosts beside it, and
/// refuses a set-up that is not its own mirror image, naming the body and why.
#[test]
fn bench_with_mirror_planes_holds_half_the_particles_and_refuses_asymmetry() {
    let lines = |out: &str| -> std::collections::HashMap<String, f64> {
        out.lines().filter_map(|l| l.split_once('=')).map(|(k, v)| (k.to_string(), v.parse().unwrap())).collect()
    };
    let args = |extra: &[&'static str]| {
        [&["bench", "configs/smoke.toml", "--steps", "1", "--warmup", "0"][..], extra].concat()
    };
    let full = lines(&ejecta_ok(&args(&[])));
    let half = lines(&ejecta_ok(&args(&["--planes", "y"])));
    // The kept side: y > 0 and the plane y = 0 once.
    assert!(half["particles"] > 0.5 * full["particles"] && half["particles"] < 0.6 * full["particles"], "{half:?}");
    assert!(full["ghosts"] == 0.0 && half["ghosts"] > 0.0);
    assert_one_line_error(
        &ejecta(&args(&["--planes", "x"])),
        &["--planes", "body 'projectile' is not symmetric about the plane x = 0", "centre"],
    );
    assert_one_line_error(&ejecta(&args(&["--planes", "z"])), &["--planes", "\"x\"", "\"z\""]);
    let vertical = std::fs::read_to_string("configs/smoke.toml").unwrap().replace("45.0", "90.0");
    let dir = scratch("bench_planes");
    let path = dir.join("vertical.toml");
    std::fs::write(&path, vertical).unwrap();
    let p = path.to_str().unwrap();
    let quarter = lines(&ejecta_ok(&["bench", p, "--steps", "1", "--warmup", "0", "--planes", "x,y"]));
    assert!(quarter["particles"] > 0.25 * full["particles"] && quarter["particles"] < 0.33 * full["particles"]);
}

/// A ball expanding freely, `v = G r` from its centre, until its particles are farther
/// apart than the kernel reaches at the `h` clamp: in tension (its pressure floored out
/// of the forces) and without approaching pairs (no viscosity), every particle moves
/// ballistically, and a kernel sum would end at the self term of an isolated
/// particle, `m W(0, h) = m/(pi h^3)`. The continuity density must not end below it,
/// and the interior, held at the clamp, ends on it. Without its floor it reaches zero
/// in a finite time once `h` sits at the clamp (the divergence of the receding cluster
/// grows as its densities fall) and the run stops on a non-finite value: the
/// n_imp = 1e6 run's ejecta at 1.65 us.
#[test]
fn a_freely_expanding_ball_ends_at_the_density_of_isolated_particles() {
    let text = r#"
        [run]
        t_start_us = 0.0
        t_end_us = 4.0
        [lattice]
        spacing_mm = 0.1
        [[body]]
        name = "ball"
        shape = "sphere"
        material = "polycarbonate"
        centre_mm = [0.0, 0.0, 0.0]
        radius_mm = 0.5
    "#;
    let (cfg, lib) = Config::parse(text, Path::new("ball.toml"), &MaterialLibrary::builtin()).unwrap();
    let setup = Setup::from_config(&cfg, &lib);
    let mut p0 = setup.build(cfg.sph.eta);
    // 1 km/s at the surface: the ball grows eight-fold in 3.5 us.
    let g = 2e6f32;
    for k in 0..p0.len() {
        (p0.vx[k], p0.vy[k], p0.vz[k]) = (g * p0.x[k], g * p0.y[k], g * p0.z[k]);
    }
    let mut s = Solver::from_setup(&setup, &cfg.sph, Start::Initial(p0)).unwrap();
    let e0 = s.diagnostics().e_kin;
    run_to_end(&mut s, 3.5e-6);
    let p = &s.p;
    let n = p.len();
    assert!(n > 2000, "{n} particles");
    let h_max = s.params.h_clamp().1;
    // Every particle is isolated, and moved ballistically (no force acted).
    let reach2 = (2.0 * h_max).powi(2);
    for i in 0..n {
        for j in i + 1..n {
            let d2 = (p.x[i] - p.x[j]).powi(2) + (p.y[i] - p.y[j]).powi(2) + (p.z[i] - p.z[j]).powi(2);
            assert!(d2 > reach2, "particles {i} and {j} within 2 h_max");
        }
    }
    let e1 = s.diagnostics().e_kin;
    assert!((e1 / e0 - 1.0).abs() < 1e-6, "kinetic energy {e1} J against {e0} J");
    // The floor holds the interior, whose divergence runs its density to zero once `h`
    // sits at the clamp; the surface particles part from their neighbours earlier,
    // and an isolated particle keeps the density it had.
    let self_term = |k: usize| p.m[k] as f64 / (std::f64::consts::PI * (p.h[k] as f64).powi(3));
    let ratio: Vec<f64> = (0..n).map(|k| p.rho[k] as f64 / self_term(k)).collect();
    for (k, r) in ratio.iter().enumerate() {
        assert!(*r > 1.0 - 1e-6, "rho of particle {k}: {} kg/m^3, {r} m W(0, h)", p.rho[k]);
    }
    let at_floor = (0..n).filter(|&k| p.h[k] == h_max && ratio[k] < 1.0 + 1e-6).count();
    eprintln!("{at_floor} of {n} particles end at the floor");
    assert!(at_floor > n / 4, "{at_floor} of {n} particles at the floor");
}
