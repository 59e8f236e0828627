//! The analysis subcommands on a smoke run, as a user runs them.

mod common;
use common::{assert_one_line_error, ejecta, ejecta_ok, scratch};
use std::path::{Path, PathBuf};

fn smoke_run(name: &str) -> PathBuf {
    let dir = scratch(name);
    let run = dir.join("run");
    ejecta_ok(&["run", "configs/smoke.toml", "--out", run.to_str().unwrap()]);
    run
}

fn assert_files(run: &Path, names: &[&str]) {
    for n in names {
        let p = run.join("analysis").join(n);
        let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{} missing or empty", p.display());
    }
}

#[test]
fn every_subcommand_writes_its_tables_and_figures() {
    let run = smoke_run("analysis_all");
    let r = run.to_str().unwrap();
    // The smoke case is coarse (a = 0.92 mm): its ejecta are a sparse cloud, so Gamma 0.
    let ok = ejecta_ok;
    ok(&["analyze", "image", r, "--t-us", "3.0", "--gamma", "0"]);
    assert_files(
        &run,
        &[
            "image_t3.00us_counts.png",
            "image_t3.00us_counts.csv",
            "image_t3.00us_binary.png",
            "image_t3.00us_processed.png",
            "image_t3.00us_edge.png",
        ],
    );
    // In the paper's camera (0.125 mm pixels) the smoke lattice (0.92 mm) leaves single
    // pixels that the 3x3 opening removes: no line crosses an edge, which is said.
    let none = ejecta(&["analyze", "edges", r, "--gamma", "0", "--angles", "30,60,90"]);
    assert_one_line_error(&none, &["no survey line crosses", "--fov-mm"]);
    // A camera with 0.5 mm pixels sees the smoke's ejecta as a body: every line has a speed.
    let v = ok(&["analyze", "edges", r, "--gamma", "0", "--angles", "30,60,90", "--fov-mm=-120,80,0,125"]);
    assert_eq!(v.lines().next().unwrap(), "angle_deg,v_km_s,v_err_km_s");
    assert_eq!(v.lines().count(), 4);
    for line in v.lines().skip(1) {
        let speed: f64 = line.split(',').nth(1).unwrap().parse().unwrap_or_else(|_| panic!("no speed: {line}"));
        assert!(speed.is_finite() && speed >= 0.0, "{line}");
    }
    assert_files(&run, &["edges_distance.csv", "edge_velocities.csv", "edges_distance.png", "edge_velocities.png"]);
    ok(&["analyze", "velocities", r, "--t-us", "3.0", "--gamma", "0"]);
    assert_files(
        &run,
        &[
            "velocities_t3.00us_edge_particles.csv",
            "velocities_t3.00us_xz.png",
            "velocities_t3.00us_initial_xz.png",
            "cumulative_mass.csv",
            "cumulative_mass.png",
        ],
    );
    ok(&["analyze", "peak-pressure", r]);
    assert_files(&run, &["peak_pressure.csv", "peak_pressure.png"]);
    ok(&["analyze", "surface", r]);
    assert_files(&run, &["surface_peak.csv", "surface_peak.png"]);
    // The 45-degree contact's surface pressure is highest downrange of the impact point,
    // where the projectile slides on; the impact point itself is struck.
    let csv = std::fs::read_to_string(run.join("analysis/surface_peak.csv")).unwrap();
    let rows: Vec<[f64; 3]> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let top = rows.iter().max_by(|a, b| a[1].total_cmp(&b[1])).unwrap();
    assert!(top[0] > 0.0 && top[1] > 1.0, "highest surface peak at s = {} mm, {} GPa", top[0], top[1]);
    let centre = rows.iter().find(|r| r[0].abs() < 1e-6).expect("a bin at the impact point");
    assert!(centre[1] > 0.0 && centre[2] > 0.0, "{centre:?}");
    let a = run.join("analysis/image_t3.00us_processed.png");
    let same = ok(&["analyze", "ncc", a.to_str().unwrap(), a.to_str().unwrap()]);
    assert_eq!(same.trim(), "1.000000");
    let runs = ok(&["analyze", "ncc", r, r, "--t-us", "3.0", "--gamma", "0"]);
    assert_eq!(runs.trim(), "1.000000");
    // The cumulative mass never decreases towards lower speeds within a set.
    let csv = std::fs::read_to_string(run.join("analysis/cumulative_mass.csv")).unwrap();
    let both: Vec<f64> =
        csv.lines().filter(|l| l.starts_with("both,")).map(|l| l.split(',').nth(2).unwrap().parse().unwrap()).collect();
    assert!(both.windows(2).all(|w| w[1] >= w[0]) && !both.is_empty());
}

#[test]
fn bad_requests_give_clear_errors() {
    let run = smoke_run("analysis_errors");
    let r = run.to_str().unwrap();
    assert_one_line_error(
        &ejecta(&["analyze", "image", "/nonexistent/run", "--t-us", "1"]),
        &["/nonexistent/run", "no such run"],
    );
    assert_one_line_error(
        &ejecta(&["analyze", "image", r, "--t-us", "1.1"]),
        &["no snapshot at t = 1.1 us", "1.000", "1.200"],
    );
    assert_one_line_error(
        &ejecta(&["analyze", "image", r, "--t-us", "1.0", "--fov-mm", "100,110,50,60"]),
        &["no pixel", "Gamma"],
    );
    assert_one_line_error(
        &ejecta(&["analyze", "peak-pressure", r, "--v-min-km-s", "1000"]),
        &["no ejecta faster than"],
    );
    assert_one_line_error(&ejecta(&["analyze", "image", r, "--t-us", "1.0", "--fov-mm", "1,0,0,1"]), &["--fov-mm"]);
    // The paper's Gamma = 3 finds no edge in the smoke run: every image reader says which
    // option gives one.
    for args in [
        &["analyze", "image", r, "--t-us", "3.0"][..],
        &["analyze", "velocities", r],
        &["analyze", "ncc", r, r, "--t-us", "3.0"],
    ] {
        assert_one_line_error(&ejecta(args), &["exceeds Gamma = 3", "--gamma"]);
    }
    assert_one_line_error(&ejecta(&["analyze", "edges", r]), &["no survey line crosses", "--gamma", "--fov-mm"]);
    // The surface profile takes the lattice positions from a snapshot before the contact.
    for k in 0..2 {
        std::fs::remove_file(run.join(format!("snapshots/snap_{k:05}.ejs"))).unwrap();
    }
    assert_one_line_error(&ejecta(&["analyze", "surface", r]), &["before the contact", "0.200 us"]);
}

#[test]
fn histories_slices_and_laboratory_frames() {
    let run = smoke_run("analysis_more");
    let r = run.to_str().unwrap();
    let ok = ejecta_ok;
    let h = ejecta::io::history::History::open(&run.join("history.ejh")).unwrap();
    let ids = format!("{},{}", h.ids()[0], h.ids()[h.ids().len() / 2]);
    let out = ok(&["analyze", "histories", r, "--ids", &ids, "--eq1", "1,2.6,1200,0.504"]);
    // Eq. 2 of the paper: 1 GPa for 1.9 t_s (2.57 us) over 0.21 r_p at 1200 kg/m^3: 4.2 km/s.
    let dv: f64 = out.lines().find_map(|l| l.strip_prefix("eq1_dv_km_s=")).unwrap().parse().unwrap();
    assert!((dv - 4.3).abs() < 0.1, "{dv}");
    assert_files(&run, &["histories.csv", "histories_v_p.png", "histories_a.png", "histories_rho.png"]);
    let rows = std::fs::read_to_string(run.join("analysis/histories.csv")).unwrap().lines().count();
    assert_eq!(rows, 1 + 2 * h.n_frames());
    ok(&["analyze", "slice", r, "--t-us", "2.6", "--field", "p", "--zoom-mm", "-10,5,-6,3"]);
    ok(&["analyze", "slice", r, "--t-us", "2.6", "--view", "xy"]);
    assert_files(&run, &["slice_t2.60us_p.png", "slice_t2.60us_xy.png"]);
    assert_one_line_error(
        &ejecta(&["analyze", "histories", r, "--ids", "999999"]),
        &["999999", "not in the history selection"],
    );
    assert_one_line_error(&ejecta(&["analyze", "slice", r, "--t-us", "2.6", "--field", "nope"]), &["no field 'nope'"]);

    // Laboratory frames: a dark disc growing at 6 km/s on a bright background.
    let dir = run.parent().unwrap().join("lab");
    std::fs::create_dir_all(&dir).unwrap();
    let (w, hgt, m_per_px) = (400u32, 250u32, 0.1e-3);
    let bg = image::GrayImage::from_pixel(w, hgt, image::Luma([200u8]));
    bg.save(dir.join("bg.png")).unwrap();
    let times = [2.0, 2.2, 2.4, 2.6, 2.8];
    let mut frames = Vec::new();
    for t in times {
        let radius = 6000.0 * t * 1e-6 / m_per_px;
        let f = image::GrayImage::from_fn(w, hgt, |c, row| {
            let (dx, dy) = (c as f64 + 0.5 - 200.0, row as f64 + 0.5 - 240.0);
            image::Luma([if dx * dx + dy * dy <= radius * radius { 40 } else { 200 }])
        });
        let p = dir.join(format!("f{t}.png"));
        f.save(&p).unwrap();
        frames.push(p.to_str().unwrap().to_string());
    }
    let t_list = times.map(|t| t.to_string()).join(",");
    let d = dir.to_str().unwrap();
    let bgp = dir.join("bg.png");
    let v = ok(&[
        "analyze",
        "edges",
        "--frames",
        &frames.join(","),
        "--background",
        bgp.to_str().unwrap(),
        "--t-us",
        &t_list,
        "--impact-px",
        "200,240",
        "--mm-per-px",
        "0.1",
        "--gamma",
        "19",
        "--angles",
        "45,90",
        "--out",
        d,
        "--compare",
        r,
        "--sph-gamma",
        "0",
        // The compared smoke run in a camera whose pixels its coarse lattice fills.
        "--fov-mm=-120,80,0,125",
    ]);
    for line in v.lines().skip(1) {
        let speed: f64 = line.split(',').nth(1).unwrap().parse().unwrap();
        assert!((speed / 6.0 - 1.0).abs() < 0.03, "{line}");
    }
    for f in ["exp_edge_velocities.csv", "exp_edges_distance.png", "edges_compare.csv", "edges_compare.png"] {
        assert!(dir.join(f).metadata().map(|m| m.len() > 0).unwrap_or(false), "{f}");
    }
}

/// `validate findings` on the smoke impact (45 degrees) given as both runs: the oblique
/// impact throws more ejecta mass downstream than upstream (the paper's finding, and the
/// momentum of the projectile's horizontal component), and the vertical-symmetry
/// figures of a 45-degree run show its asymmetry. Missing runs, and `resolution` given
/// runs of two impacts, are one-line errors.
#[test]
fn findings_on_an_oblique_run() {
    let run = smoke_run("analysis_findings");
    let r = run.to_str().unwrap();
    let out_dir = run.join("validation");
    let out = ejecta_ok(&["validate", "findings", "--runs", &format!("{r},{r}"), "--out", out_dir.to_str().unwrap()]);
    let row: Vec<f64> = out.lines().nth(1).unwrap().split(',').map(|x| x.parse().unwrap()).collect();
    let (down, up, spread) = (row[3], row[4], row[5]);
    assert!(down > up, "downstream {down} against upstream {up} M_p");
    assert!(spread > 0.5, "a 45-degree impact is not azimuthally symmetric: spread {spread}");
    let md = std::fs::read_to_string(out_dir.join("findings.md")).unwrap();
    assert!(md.contains("pressure at the root of the ejecta") && md.contains("planar"));
    let one = ejecta(&["validate", "findings", "--runs", r]);
    assert_one_line_error(&one, &["findings needs --runs OBLIQUE,VERTICAL"]);
    let res = ejecta(&["validate", "resolution", "--runs", r]);
    assert_one_line_error(&res, &["resolution needs two or more finished runs"]);
    // The same run recorded as a 4.18 km/s impact: not a resolution of the first.
    let other = run.with_file_name("run_418");
    std::fs::create_dir_all(other.join("snapshots")).unwrap();
    for f in ["bodies.toml", "log.csv"] {
        std::fs::copy(run.join(f), other.join(f)).unwrap();
    }
    for e in std::fs::read_dir(run.join("snapshots")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), other.join("snapshots").join(e.file_name())).unwrap();
    }
    let cfg = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(cfg.contains("speed_km_s = 3.56"), "{cfg}");
    std::fs::write(other.join("config.toml"), cfg.replace("speed_km_s = 3.56", "speed_km_s = 4.18")).unwrap();
    let o = other.to_str().unwrap();
    let two = ejecta(&["validate", "resolution", "--runs", &format!("{r},{o}"), "--out", out_dir.to_str().unwrap()]);
    assert_one_line_error(
        &two,
        &["resolution compares runs of one impact", "45-degree, 3.56 km/s", "45-degree, 4.18 km/s"],
    );
}
