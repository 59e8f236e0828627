//! Runs with mirror planes as a user meets them: `[symmetry] planes` in the config, the
//! files holding the full domain, resume, the history, and the refusals.

mod common;
use common::{assert_one_line_error, ejecta, ejecta_ok, scratch};
use ejecta::io::history::History;
use ejecta::io::snapshot::{self, Snapshot};
use std::path::{Path, PathBuf};

/// The smoke config with `extra` appended, written into `dir`.
fn smoke_with(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string("configs/smoke.toml").unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("{text}\n{extra}")).unwrap();
    path
}

/// The smoke config turned vertical (90 degrees; the target centred under the impact
/// point, as the set-up puts it), with `extra` appended.
fn vertical_with(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string("configs/smoke.toml").unwrap().replace("angle_deg = 45.0", "angle_deg = 90.0");
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("{text}\n{extra}")).unwrap();
    path
}

fn run(config: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["run", config.to_str().unwrap(), "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    ejecta_ok(&args)
}

fn snapshot_at(run: &Path, k: usize) -> Snapshot {
    Snapshot::open(&run.join("snapshots").join(snapshot::snapshot_name(k))).unwrap()
}

/// The rows of `s` in the order of their positions (z, then y, then x).
fn position_order(s: &Snapshot) -> Vec<usize> {
    let (x, y, z) = (s.f32("x").unwrap(), s.f32("y").unwrap(), s.f32("z").unwrap());
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| (z[a], y[a], x[a]).partial_cmp(&(z[b], y[b], x[b])).unwrap());
    order
}

/// Field `f` of the rows `order` of `s`.
fn in_order(s: &Snapshot, f: &str, order: &[usize]) -> Vec<f32> {
    let v = s.f32(f).unwrap();
    order.iter().map(|&k| v[k]).collect()
}

/// The snapshots compared particle by particle: through 0.8 us, about 75 steps of the
/// smoke impacts (first contact at 0, the jet, the first ejecta). Later the round-off of
/// two summation orders grows in the fragmenting material in tension: on a Zen 5
/// (AVX-512, 16 lanes) the half domain differs from the full one by up to 1.4e-3 of p
/// at 3.8 us, and the full run from its own mirror image by 0.7e-3 at 4.8 us, at
/// scattered particles in tension away from the plane (below 1e-3 on a Zen 3, AVX2).
/// There the log's sums are compared.
const FIRST_SNAPSHOTS: usize = 5;

/// The fields compared, in groups that share one scale: a vector's components are
/// measured against the largest magnitude of any of them (at first contact of a
/// vertical impact vx and vy are round-off beside vz).
const FIELDS: [&[&str]; 7] = [&["x", "y", "z"], &["vx", "vy", "vz"], &["rho"], &["u"], &["p"], &["p_peak"], &["h"]];

/// Every field of the runs `a` and `b` at snapshot `k`, their particles matched by their
/// initial positions: the same but for f32 round-off. The half domain adds a pair's terms
/// in another order than the full one, and the round-off, amplified in the shocked flow,
/// is the difference allowed: 1e-3 of the largest magnitude of the field's group, the
/// bound of a resumed run (`tests/snapshots.rs`).
fn assert_same_particles(a: &Path, b: &Path, k: usize) {
    let (a0, b0) = (snapshot_at(a, 0), snapshot_at(b, 0));
    assert_eq!(a0.header.n_particles, b0.header.n_particles, "the full domain's particle count");
    let (oa, ob) = (position_order(&a0), position_order(&b0));
    for f in ["x", "y", "z"] {
        assert_eq!(in_order(&a0, f, &oa), in_order(&b0, f, &ob), "initial {f}");
    }
    let (sa, sb) = (snapshot_at(a, k), snapshot_at(b, k));
    assert_eq!(sa.header.time_s, sb.header.time_s);
    for group in FIELDS {
        let pairs: Vec<_> = group.iter().map(|f| (in_order(&sa, f, &oa), in_order(&sb, f, &ob))).collect();
        let range = pairs.iter().flat_map(|(va, _)| va).fold(0.0f32, |m, v| m.max(v.abs()));
        for (f, (va, vb)) in group.iter().zip(&pairs) {
            let worst = va.iter().zip(vb).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
            assert!(worst <= 1e-3 * range, "{f} at snapshot {k}: differs by {worst} of {range}");
        }
    }
}

/// The last log row's column `name`.
fn last_log(run: &Path, name: &str) -> f64 {
    let text = std::fs::read_to_string(run.join("log.csv")).unwrap();
    let col = text.lines().next().unwrap().split(',').position(|c| c == name).unwrap();
    text.lines().last().unwrap().split(',').nth(col).unwrap().parse().unwrap()
}

/// A half-domain smoke run writes the full domain: its bodies, its particle count, its
/// ids (the row), and every particle's values those of the full-domain run; its log
/// gives the full domain's energy and ejecta.
#[test]
fn a_half_domain_run_writes_the_full_domain() {
    let dir = scratch("symmetry-half");
    let half_cfg = smoke_with(&dir, "half", "[symmetry]\nplanes = [\"y\"]\n");
    let (full, half) = (dir.join("full"), dir.join("half"));
    ejecta_ok(&["run", "configs/smoke.toml", "--out", full.to_str().unwrap()]);
    run(&half_cfg, &half, &[]);
    let bodies = |r: &Path| std::fs::read_to_string(r.join("bodies.toml")).unwrap();
    assert_eq!(bodies(&full), bodies(&half));
    for k in 1..=FIRST_SNAPSHOTS {
        assert_same_particles(&full, &half, k);
    }
    let last = snapshot::list_snapshots(&half).unwrap().len() - 1;
    let s = snapshot_at(&half, last);
    assert_eq!(s.header.planes, 2);
    assert!(s.u32("id").unwrap().iter().enumerate().all(|(k, &id)| id as usize == k));
    let e = |r: &Path| last_log(r, "e_tot_j");
    assert!((e(&full) - e(&half)).abs() <= 1e-4 * e(&full), "energy {} against {}", e(&half), e(&full));
    let n = |r: &Path| last_log(r, "n_ejecta");
    assert!((n(&full) - n(&half)).abs() <= 0.01 * n(&full), "ejecta {} against {}", n(&half), n(&full));
}

/// A quarter-domain vertical smoke run (planes x and y) writes the full domain too.
#[test]
fn a_quarter_domain_vertical_run_writes_the_full_domain() {
    let dir = scratch("symmetry-quarter");
    let (full_cfg, quarter_cfg) =
        (vertical_with(&dir, "full", ""), vertical_with(&dir, "quarter", "[symmetry]\nplanes = [\"x\", \"y\"]\n"));
    let (full, quarter) = (dir.join("full"), dir.join("quarter"));
    run(&full_cfg, &full, &[]);
    run(&quarter_cfg, &quarter, &[]);
    for k in 1..=FIRST_SNAPSHOTS {
        assert_same_particles(&full, &quarter, k);
    }
    assert_eq!(snapshot_at(&quarter, FIRST_SNAPSHOTS).header.planes, 3);
}

/// A half-domain run stopped between output times resumes to the state of the
/// uninterrupted one, and its history holds full ids of simulated particles.
#[test]
fn a_half_domain_run_resumes_and_keeps_its_history() {
    let dir = scratch("symmetry-resume");
    let cfg = smoke_with(&dir, "half", "[symmetry]\nplanes = [\"y\"]\n");
    let (a, b) = (dir.join("a"), dir.join("b"));
    run(&cfg, &a, &[]);
    run(&cfg, &b, &["--until-us", "2.3"]);
    run(&cfg, &b, &["--resume"]);
    let last = snapshot::list_snapshots(&a).unwrap().len() - 1;
    assert_same_particles(&a, &b, last);
    let (ha, hb) = (History::open(&a.join("history.ejh")).unwrap(), History::open(&b.join("history.ejh")).unwrap());
    assert_eq!(ha.ids(), hb.ids());
    // A frame every step (the default), so one per log row: the stop at 2.3 us adds the
    // step that lands on it, and the resumed history holds that frame too, none lost or
    // doubled at the resume.
    let rows = |r: &Path| std::fs::read_to_string(r.join("log.csv")).unwrap().lines().count() - 1;
    assert_eq!((ha.n_frames(), hb.n_frames()), (rows(&a), rows(&b)));
    assert_eq!(rows(&b), rows(&a) + 1);
    assert!((1..hb.n_frames()).all(|f| hb.frame_time(f).0 > hb.frame_time(f - 1).0));
    // The default history is the lattice plane y = 0, simulated and on the mirror plane.
    let s0 = snapshot_at(&a, 0);
    let y = s0.f32("y").unwrap();
    assert!(!ha.ids().is_empty() && ha.ids().iter().all(|&id| y[id as usize] == 0.0));
    // A history frame is the snapshot's row of that id.
    let (f, k) = (ha.n_frames() - 1, last);
    let (vz, s) = (ha.values(f, "vz").unwrap(), snapshot_at(&a, k));
    assert_eq!(ha.frame_time(f).1, s.header.time_s);
    let vz_snap = s.f32("vz").unwrap();
    assert!(ha.ids().iter().zip(vz).all(|(&id, &v)| vz_snap[id as usize] == v));
}

/// What a run with mirror planes refuses, in one line naming the key and the reason: a
/// plane the set-up is not symmetric about, an unknown or repeated plane, a history id
/// of a mirror image, and a resume of the run under other planes.
#[test]
fn mirror_planes_refuse_what_is_not_symmetric() {
    let dir = scratch("symmetry-refuse");
    let out = dir.join("r");
    let o = out.to_str().unwrap();
    let x = smoke_with(&dir, "x", "[symmetry]\nplanes = [\"x\"]\n");
    let e = ejecta(&["run", x.to_str().unwrap(), "--out", o]);
    assert_one_line_error(&e, &["[symmetry] planes", "not symmetric about the plane x = 0"]);
    assert!(!out.exists(), "nothing written");
    let z = smoke_with(&dir, "z", "[symmetry]\nplanes = [\"z\"]\n");
    assert_one_line_error(&ejecta(&["run", z.to_str().unwrap(), "--out", o]), &["symmetry.planes", "\"z\""]);
    let twice = smoke_with(&dir, "twice", "[symmetry]\nplanes = [\"y\", \"y\"]\n");
    assert_one_line_error(&ejecta(&["run", twice.to_str().unwrap(), "--out", o]), &["symmetry.planes", "twice"]);
    // Full id 4365 is the last row: the image of a target particle off the plane.
    let image = smoke_with(&dir, "image", "[symmetry]\nplanes = [\"y\"]\n[output.history]\nids = [4365]\n");
    assert_one_line_error(&ejecta(&["run", image.to_str().unwrap(), "--out", o]), &["history", "4365", "mirror image"]);
    // A full-domain run resumed under a config with planes: the configs differ.
    ejecta_ok(&["run", "configs/smoke.toml", "--out", o, "--until-us", "0.5"]);
    let half = smoke_with(&dir, "half", "[symmetry]\nplanes = [\"y\"]\n");
    assert_one_line_error(&ejecta(&["run", half.to_str().unwrap(), "--out", o, "--resume"]), &["symmetry.planes"]);
}
