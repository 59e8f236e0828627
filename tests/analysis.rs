//! The analysis subcommands on a smoke run, as a user runs them.

mod common;
use common::{assert_one_line_error, ejecta, scratch};
use std::path::{Path, PathBuf};

fn smoke_run(name: &str) -> PathBuf {
    let dir = scratch(name);
    let run = dir.join("run");
    let r = ejecta(&["run", "configs/smoke.toml", "--out", run.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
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
    let ok = |args: &[&str]| {
        let o = ejecta(args);
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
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
    let v = ok(&["analyze", "edges", r, "--gamma", "0", "--angles", "30,60,90"]);
    assert_eq!(v.lines().next().unwrap(), "angle_deg,v_km_s,v_err_km_s");
    assert_eq!(v.lines().count(), 4);
    assert_files(&run, &["edges_distance.csv", "edge_velocities.csv", "edges_distance.png", "edge_velocities.png"]);
    ok(&["analyze", "velocities", r, "--t-us", "3.0", "--gamma", "0"]);
    assert_files(
        &run,
        &[
            "velocities_t3.00us_edge_particles.csv",
            "velocities_t3.00us_xz.png",
            "cumulative_mass.csv",
            "cumulative_mass.png",
        ],
    );
    ok(&["analyze", "peak-pressure", r]);
    assert_files(&run, &["peak_pressure.csv", "peak_pressure.png"]);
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
}
