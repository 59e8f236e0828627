//! Snapshots as a user meets them: resume, bad files, zero-copy tracking.

mod common;
use common::{assert_one_line_error, disk_mb, ejecta, ejecta_ok, scratch};
use ejecta::io::snapshot::{self, Snapshot};
use ejecta::particles::{Dtype, Particles};
use std::path::{Path, PathBuf};

fn run_smoke(out: &Path, extra: &[&str]) {
    let mut args = vec!["run", "configs/smoke.toml", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    ejecta_ok(&args);
}

fn last_snapshot(run: &Path) -> PathBuf {
    snapshot::list_snapshots(run).unwrap().pop().unwrap().1
}

/// Two snapshots at one time hold the same state in `fields`, but for f32 round-off: a
/// resumed run re-sorts in another order, so its sums are taken in another order, and
/// the round-off, amplified over ~150 steps of a shocked flow, is the only difference
/// allowed (1e-3 of each field's range).
fn assert_same_state(a: &Snapshot, b: &Snapshot, fields: &[&str]) {
    assert_eq!(a.header.time_s, b.header.time_s);
    for &f in fields {
        let (va, vb) = (a.f32(f).unwrap(), b.f32(f).unwrap());
        let range = va.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let worst = va.iter().zip(vb).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst <= 1e-3 * range, "{f}: differs by {worst} of range {range}");
    }
}

/// A smoke run stopped at 2.3 us (between output times) and resumed ends where the
/// uninterrupted run ends ([`assert_same_state`]).
#[test]
fn resumed_run_matches_uninterrupted() {
    let dir = scratch("resume");
    let (a, b) = (dir.join("a"), dir.join("b"));
    run_smoke(&a, &[]);
    run_smoke(&b, &["--until-us", "2.3"]);
    let stopped = Snapshot::open(&last_snapshot(&b)).unwrap();
    assert!((stopped.header.time_s - 2.3e-6).abs() < 1e-12);
    // A crash in the middle of writing the next snapshot leaves only its temporary
    // file: no final name holds a partial file, and resuming ignores it.
    let partial = b.join("snapshots").join("snap_00013.ejs.tmp");
    std::fs::write(&partial, &std::fs::read(last_snapshot(&b)).unwrap()[..5000]).unwrap();
    assert!(snapshot::list_snapshots(&b).unwrap().iter().all(|(_, p)| Snapshot::open(p).is_ok()));
    run_smoke(&b, &["--resume"]);
    let (sa, sb) = (snapshot::list_snapshots(&a).unwrap(), snapshot::list_snapshots(&b).unwrap());
    assert_eq!(sa.len(), sb.len(), "same output times");
    let (fa, fb) = (Snapshot::open(&sa.last().unwrap().1).unwrap(), Snapshot::open(&sb.last().unwrap().1).unwrap());
    assert_same_state(&fa, &fb, &["x", "z", "vx", "vz", "rho", "u", "p", "p_peak"]);
    // The log continues without gaps or repeats: each row starts where the last ended
    // (a row is a step, or a two-level cycle of two or three fine steps).
    let log = std::fs::read_to_string(b.join("log.csv")).unwrap();
    let rows: Vec<Vec<f64>> =
        log.lines().skip(1).map(|l| l.split(',').take(3).map(|x| x.parse().unwrap()).collect()).collect();
    assert!(rows.windows(2).all(|w| w[1][0] > w[0][0]), "log steps increase");
    for w in rows.windows(2) {
        let (t0, t1, dt) = (w[0][1], w[1][1], w[1][2] * 1e-3);
        assert!(
            (t1 - dt - t0).abs() < 2e-6,
            "row at step {} starts at {} us, the last ended at {t0} us",
            w[1][0],
            t1 - dt
        );
    }
    // The history continues too: one frame per log row, none repeated.
    let h = ejecta::io::history::History::open(&b.join("history.ejh")).unwrap();
    let frames: Vec<u64> = (0..h.n_frames()).map(|k| h.frame_time(k).0).collect();
    assert_eq!(frames, rows.iter().map(|r| r[0] as u64).collect::<Vec<_>>());
    // Resuming the finished run says so and changes nothing; with stderr not a
    // terminal (as here) the run still names its particles when it starts.
    let again = ejecta(&["run", "configs/smoke.toml", "--out", b.to_str().unwrap(), "--resume"]);
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success() && err.contains("4366 particles") && err.contains("nothing to do"), "{err}");
    assert_eq!(std::fs::read_to_string(b.join("log.csv")).unwrap(), log, "the log changed");
}

fn fixture(dir: &Path) -> PathBuf {
    let run = dir.join("run");
    run_smoke(&run, &["--until-us", "-0.1"]);
    last_snapshot(&run)
}

/// Writes `bytes` to `path` with every column's CRC-32 and the header checksum made to
/// match: a file a writer with a bug could produce, which only the value checks catch.
fn write_resealed(path: &Path, mut bytes: Vec<u8>) {
    let h = snapshot::parse_header(&bytes, snapshot::MAGIC, bytes.len() as u64).unwrap();
    let mut cols = h.columns.clone();
    for c in &mut cols {
        c.crc32 = Some(snapshot::crc32(&bytes[c.offset as usize..(c.offset + c.len_bytes) as usize]));
    }
    let header = snapshot::encode_header(snapshot::MAGIC, h.info(), &cols);
    bytes[..header.len()].copy_from_slice(&header);
    std::fs::write(path, bytes).unwrap();
}

fn rewrite_checksum(bytes: &mut [u8]) {
    let n_fields = u32::from_le_bytes(bytes[40..44].try_into().unwrap()) as usize;
    let len = 48 + 40 * n_fields;
    let sum = snapshot::fnv1a(&bytes[..len]);
    bytes[len..len + 8].copy_from_slice(&sum.to_le_bytes());
}

#[test]
fn bad_files_give_one_line_errors_naming_file_and_problem() {
    let dir = scratch("bad_files");
    let good = std::fs::read(fixture(&dir)).unwrap();
    let mut cases: Vec<(&str, Vec<u8>, &str)> = Vec::new();
    let mut b = good.clone();
    b[..8].copy_from_slice(b"NOTASNAP");
    cases.push(("magic", b, "bad magic"));
    let mut b = good.clone();
    b[8..12].copy_from_slice(&99u32.to_le_bytes());
    cases.push(("version", b, "version 99"));
    cases.push(("truncated", good[..good.len() - 100].to_vec(), "past the end"));
    let mut b = good.clone();
    b[48 + 24..48 + 32].copy_from_slice(&(1u64 << 40).to_le_bytes()); // first column's offset
    rewrite_checksum(&mut b);
    cases.push(("offset", b, "past the end"));
    let mut b = good.clone();
    b[25] ^= 0x10; // a bit of the step number
    cases.push(("flipped", b, "checksum"));
    cases.push(("empty", Vec::new(), "empty"));
    for (name, bytes, problem) in cases {
        let path = dir.join(format!("{name}.ejs"));
        std::fs::write(&path, bytes).unwrap();
        let p = path.to_str().unwrap();
        assert_one_line_error(&ejecta(&["inspect", p]), &[p, problem]);
        assert_one_line_error(&ejecta(&["inspect", p, "--json"]), &[p, problem]);
    }
    let d = dir.to_str().unwrap();
    assert_one_line_error(&ejecta(&["inspect", d]), &[d, "directory"]);
    assert_one_line_error(&ejecta(&["inspect", "/nonexistent/s.ejs"]), &["/nonexistent/s.ejs", "No such file"]);
    // A snapshot that opens but lacks what is asked: clear too.
    let good_path = dir.join("good.ejs");
    std::fs::write(&good_path, &good).unwrap();
    let g = good_path.to_str().unwrap();
    assert_one_line_error(&ejecta(&["inspect", g, "--ids", "99999999"]), &[g, "no particle id 99999999"]);
}

#[test]
fn inspect_json_gives_offsets_a_reader_can_use() {
    let dir = scratch("inspect_json");
    let path = fixture(&dir);
    let r = ejecta(&["inspect", path.to_str().unwrap(), "--json"]);
    assert!(r.status.success());
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    for key in ["format_version", "kind", "n_particles", "step", "time_s", "fields"] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    // Read the z column from the offsets alone, as numpy.memmap would.
    let bytes = std::fs::read(&path).unwrap();
    let z = v["fields"].as_array().unwrap().iter().find(|f| f["name"] == "z").unwrap();
    assert_eq!(z["dtype"], "<f4");
    let (off, len) = (z["offset"].as_u64().unwrap() as usize, z["len_bytes"].as_u64().unwrap() as usize);
    let col: Vec<f32> = bytes[off..off + len].chunks(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    assert_eq!(col.as_slice(), Snapshot::open(&path).unwrap().f32("z").unwrap());
}

/// Resident pages of the mapping of `path` in this process (from /proc/self/smaps).
fn mapped_rss_kib(path: &Path) -> Option<u64> {
    let smaps = std::fs::read_to_string("/proc/self/smaps").ok()?;
    let name = path.canonicalize().ok()?.display().to_string();
    let mut inside = false;
    for line in smaps.lines() {
        if line.contains('-') && line.split_whitespace().count() >= 5 && !line.starts_with(char::is_uppercase) {
            inside = line.ends_with(&name);
        } else if inside && line.starts_with("Rss:") {
            return line.split_whitespace().nth(1)?.parse().ok();
        }
    }
    None
}

/// Point reads of a few particles map a few pages, not the file (they do not verify
/// the column, which would read it whole): the process's resident
/// pages of the mapping (Linux maps up to 64 KiB around each fault) stay far below
/// the file size (under a tenth; reading it whole would make it all resident).
#[test]
fn reading_a_few_particles_maps_a_few_pages() {
    let dir = scratch("zero_copy");
    let n = 300_000;
    let mut p = Particles::zeroed(n);
    for k in 0..n {
        p.id[k] = k as u32;
        p.vz[k] = k as f32;
    }
    let path = dir.join("big.ejs");
    snapshot::write(&path, &p, 0, 0.0).unwrap();
    let size_kib = std::fs::metadata(&path).unwrap().len() / 1024;
    let s = Snapshot::open(&path).unwrap();
    let mut sum = 0.0;
    for id in [3usize, 150_000, 299_999] {
        sum += s.points::<f32>("vz", Dtype::F32).unwrap()[id] + s.points::<f32>("p", Dtype::F32).unwrap()[id];
    }
    assert_eq!(sum, 3.0 + 150_000.0 + 299_999.0);
    let Some(rss) = mapped_rss_kib(&path) else {
        panic!("no /proc/self/smaps entry for the mapped snapshot");
    };
    eprintln!("snapshot {size_kib} KiB, resident after reading 6 values: {rss} KiB");
    assert!(rss * 10 < size_kib, "resident {rss} KiB of a {size_kib} KiB file");
}

/// Each history frame at a snapshot's step holds the snapshot's values, for every
/// selected particle; `track --history` prints them; `track` refuses a bad id or field
/// before it prints anything.
#[test]
fn history_frames_agree_with_snapshots() {
    let dir = scratch("history");
    let run = dir.join("run");
    run_smoke(&run, &["--until-us", "1.0"]);
    let h = ejecta::io::history::History::open(&run.join("history.ejh")).unwrap();
    assert!(h.ids().len() > 100, "default selection: the y = 0 plane near the surface");
    let mut checked = 0;
    for (_, path) in snapshot::list_snapshots(&run).unwrap() {
        let s = Snapshot::open(&path).unwrap();
        let k = (0..h.n_frames()).find(|&k| h.frame_time(k).0 == s.header.step).expect("a frame per step");
        for f in ["x", "vz", "p", "rho"] {
            let (hv, sv) = (h.values(k, f).unwrap(), s.f32(f).unwrap());
            for (i, &id) in h.ids().iter().enumerate() {
                assert_eq!(hv[i], sv[id as usize], "{f} of id {id} at step {}", s.header.step);
            }
        }
        checked += 1;
    }
    assert!(checked >= 6);
    let id = h.ids()[7].to_string();
    let r = ejecta(&["track", run.to_str().unwrap(), "--history", "--ids", &id, "--fields", "vz,p"]);
    assert!(r.status.success());
    let text = String::from_utf8(r.stdout).unwrap();
    assert_eq!(text.lines().next().unwrap(), "t_us,step,id,vz,p");
    assert_eq!(text.lines().count(), 1 + h.n_frames());
    let missing = ejecta(&["track", run.to_str().unwrap(), "--history", "--ids", "999999"]);
    assert_one_line_error(&missing, &["history.ejh", "999999", "not in the history selection"]);
    // Across the snapshots, a bad id or field is refused before any line is printed.
    let r = run.to_str().unwrap();
    for (args, needle) in
        [(["--ids", "999999", "--fields", "p"], "no particle id 999999"), (["--ids", "3", "--fields", "q"], "q")]
    {
        let bad = ejecta(&[&["track", r][..], &args].concat());
        assert_one_line_error(&bad, &["snap_00000.ejs", needle]);
        assert!(bad.stdout.is_empty(), "printed before the error: {}", String::from_utf8_lossy(&bad.stdout));
    }
}

/// With `every_steps = 4` the history takes one frame in each run of four steps, also
/// where two-level cycles advance the step count by 2 (or 3).
#[test]
fn history_takes_a_frame_in_every_run_of_every_steps() {
    let dir = scratch("history_every");
    let cfg = dir.join("smoke-every4.toml");
    let text = std::fs::read_to_string("configs/smoke.toml").unwrap() + "\n[output.history]\nevery_steps = 4\n";
    std::fs::write(&cfg, text).unwrap();
    let run = dir.join("run");
    ejecta_ok(&["run", cfg.to_str().unwrap(), "--out", run.to_str().unwrap(), "--until-us", "1.0"]);
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    let steps: Vec<u64> = log.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert!(steps.windows(2).any(|w| w[1] - w[0] == 2), "no two-level cycle was taken");
    let h = ejecta::io::history::History::open(&run.join("history.ejh")).unwrap();
    let runs: Vec<u64> = (0..h.n_frames()).map(|k| h.frame_time(k).0 / 4).collect();
    assert_eq!(runs, (0..=steps.last().unwrap() / 4).collect::<Vec<_>>());
}

/// A minimal reader of the `.vtu` files `export` writes: the named arrays of the raw
/// appended block, by their offsets in the XML header.
fn read_vtu_arrays(path: &Path) -> std::collections::HashMap<String, Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    let marker = b"<AppendedData encoding=\"raw\">\n_";
    let at = bytes.windows(marker.len()).position(|w| w == marker).expect("appended data") + marker.len();
    let xml = String::from_utf8_lossy(&bytes[..at]).to_string();
    let mut out = std::collections::HashMap::new();
    for tag in xml.split("<DataArray").skip(1) {
        let attr = |key: &str| tag.split(&format!("{key}=\"")).nth(1).map(|r| r.split('"').next().unwrap().to_string());
        let (Some(name), Some(off)) = (attr("Name"), attr("offset")) else { continue };
        let off = at + off.parse::<usize>().unwrap();
        let len = u64::from_le_bytes(bytes[off..off + 8].try_into().unwrap()) as usize;
        out.insert(name, bytes[off + 8..off + 8 + len].to_vec());
    }
    out
}

#[test]
fn vtk_export_parses_back_to_the_snapshot_values() {
    let dir = scratch("export");
    let run = dir.join("run");
    run_smoke(&run, &["--until-us", "0.2"]);
    ejecta_ok(&["export", run.to_str().unwrap(), "--format", "vtk"]);
    let pvd = std::fs::read_to_string(run.join("vtk/run.pvd")).unwrap();
    let snaps = snapshot::list_snapshots(&run).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), snaps.len());
    for (k, path) in &snaps {
        let s = Snapshot::open(path).unwrap();
        let arrays = read_vtu_arrays(&run.join(format!("vtk/snap_{k:05}.vtu")));
        for c in s.header.columns.iter().filter(|c| !["x", "y", "z"].contains(&c.name.as_str())) {
            let want = &s.bytes()[c.offset as usize..(c.offset + c.len_bytes) as usize];
            assert_eq!(arrays[&c.name].as_slice(), want, "field {}", c.name);
        }
        let pos: Vec<f32> = arrays["position"].chunks(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
        let (x, y, z) = (s.f32("x").unwrap(), s.f32("y").unwrap(), s.f32("z").unwrap());
        for i in 0..x.len() {
            assert_eq!([pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]], [x[i], y[i], z[i]]);
        }
        assert_eq!(arrays["types"], vec![1u8; x.len()]);
    }
    let bad = ejecta(&["export", run.to_str().unwrap(), "--t-us", "0.33"]);
    assert_one_line_error(&bad, &["no snapshot at t = 0.33 us", "0.200"]);
}

/// `bench --from` times steps from a run's snapshot, and refuses a snapshot of another
/// setup with one line naming both particle counts.
#[test]
fn bench_starts_from_a_snapshot_of_the_same_setup_only() {
    let dir = scratch("bench-from");
    let snap = fixture(&dir);
    let n = Snapshot::open(&snap).unwrap().header.n_particles;
    let s = snap.to_str().unwrap();
    let out = ejecta_ok(&["bench", "configs/smoke.toml", "--steps", "1", "--warmup", "0", "--from", s]);
    assert!(out.lines().any(|l| l == format!("particles={n}")), "{out}");
    let bad = ejecta(&["bench", "configs/verify/planar.toml", "--steps", "1", "--from", s]);
    assert_one_line_error(&bad, &["--from", "snap_", &format!("{n} particles"), "not a state of this config"]);
}

/// A resume from a snapshot whose ids, materials or values are not a state of the
/// set-up (a foreign file, or one written with matching checksums by a writer with a
/// bug) stops with one line naming the snapshot, the particle and the value, instead of
/// indexing out of bounds or running on from a NaN.
#[test]
fn resume_refuses_a_snapshot_with_bad_ids_or_materials() {
    let dir = scratch("resume-bad-state");
    for (case, (field, bytes, needles)) in [
        ("id", 4_000_000_000u32.to_le_bytes().to_vec(), vec!["id 4000000000", "each once"]),
        ("id", 0u32.to_le_bytes().to_vec(), vec!["id 0", "each once"]),
        ("mat", vec![200u8], vec!["material index 200", "indices are 0..1"]),
        // Values no run reaches: a NaN position, a negative mass.
        ("x", f32::NAN.to_le_bytes().to_vec(), vec!["x = NaN", "damaged"]),
        ("m", (-1.0f32).to_le_bytes().to_vec(), vec!["m = -1", "damaged"]),
    ]
    .into_iter()
    .enumerate()
    {
        let run = dir.join(format!("case-{case}"));
        run_smoke(&run, &["--until-us", "-0.1"]);
        let snap = last_snapshot(&run);
        let col = Snapshot::open(&snap).unwrap().column(field).unwrap().clone();
        let mut data = std::fs::read(&snap).unwrap();
        // The last particle's value: a duplicate of particle 0's id, or out of range.
        let at = (col.offset + col.len_bytes) as usize - bytes.len();
        data[at..at + bytes.len()].copy_from_slice(&bytes);
        write_resealed(&snap, data);
        let out = ejecta(&["run", "configs/smoke.toml", "--out", run.to_str().unwrap(), "--resume"]);
        let mut want = vec!["cannot resume", "snap_00001.ejs"];
        want.extend(needles);
        assert_one_line_error(&out, &want);
    }
}

/// One flipped bit in a snapshot's `z` column: every reader of the whole column
/// refuses the file naming it and the field (resume, bench, statistics, the analysis,
/// the export), `inspect --verify` names the column and exits with an error, and the
/// other snapshots and columns stay readable.
#[test]
fn a_damaged_column_is_refused_by_every_reader_of_it() {
    let dir = scratch("damaged-column");
    let run = dir.join("run");
    run_smoke(&run, &["--until-us", "0.6"]);
    let r = run.to_str().unwrap();
    let snap = last_snapshot(&run);
    let s = snap.to_str().unwrap();
    ejecta_ok(&["inspect", "--verify", r]);
    let col = Snapshot::open(&snap).unwrap().column("z").unwrap().clone();
    let mut data = std::fs::read(&snap).unwrap();
    data[col.offset as usize + 4 * 1000 + 2] ^= 0x04;
    std::fs::write(&snap, data).unwrap();
    let damaged = [s, "field 'z'", "checksum"];
    let resume = ejecta(&["run", "configs/smoke.toml", "--out", r, "--resume"]);
    assert_one_line_error(&resume, &["cannot resume", s, "field 'z'", "checksum"]);
    assert_one_line_error(&ejecta(&["bench", "configs/smoke.toml", "--from", s, "--steps", "1"]), &damaged);
    assert_one_line_error(&ejecta(&["inspect", s, "--stats"]), &damaged);
    assert_one_line_error(&ejecta(&["analyze", "peak-pressure", r]), &damaged);
    assert_one_line_error(&ejecta(&["export", r, "--t-us", "0.6"]), &damaged);
    let verify = ejecta(&["inspect", "--verify", s]);
    let text = String::from_utf8_lossy(&verify.stdout);
    assert!(text.lines().any(|l| l.starts_with("z ") && l.ends_with("DAMAGED")), "{text}");
    assert_eq!(text.lines().filter(|l| l.ends_with(" good")).count(), col_count(&snap) - 1, "{text}");
    assert_one_line_error(&verify, &["1 of 1 files damaged", s]);
    let verify_run = ejecta(&["inspect", "--verify", r]);
    assert!(String::from_utf8_lossy(&verify_run.stdout).contains("damaged columns: z"));
    assert_one_line_error(&verify_run, &["1 of ", "files damaged", s]);
    // The damaged snapshot's other columns, and the earlier snapshots, still read.
    ejecta_ok(&["export", r, "--t-us", "0.4"]);
    assert!(Snapshot::open(&snap).unwrap().f32("p").is_ok());
}

fn col_count(snap: &Path) -> usize {
    Snapshot::open(snap).unwrap().header.columns.len()
}

/// A run records its bodies (names, materials, id ranges) in `RUN/bodies.toml`, so
/// that readers need not rebuild the set-up: they cover the snapshot's ids in order,
/// and the projectile's range holds exactly the particles of its material index.
#[test]
fn a_run_records_its_bodies_and_their_id_ranges() {
    let dir = scratch("bodies");
    let run = dir.join("run");
    run_smoke(&run, &["--until-us", "-0.1"]);
    let bodies = ejecta::run::read_bodies(&run).unwrap().expect("bodies.toml");
    let names: Vec<&str> = bodies.iter().map(|b| b.name.as_str()).collect();
    assert_eq!(names, ["projectile", "target"]);
    assert!(bodies.iter().all(|b| b.material == "polycarbonate"));
    let snap = Snapshot::open(&snapshot::list_snapshots(&run).unwrap()[0].1).unwrap();
    assert_eq!(bodies[0].first_id, 0);
    assert_eq!(bodies[1].first_id, bodies[0].count);
    assert_eq!(bodies[0].count + bodies[1].count, snap.header.n_particles);
    // The projectile's ids are the particles that start moving (the target at rest).
    let (id, vz) = (snap.u32("id").unwrap(), snap.f32("vz").unwrap());
    let moving = id.iter().zip(vz).filter(|&(_, &v)| v != 0.0).map(|(&i, _)| i as u64);
    assert!(moving.clone().count() as u64 == bodies[0].count && moving.max().unwrap() < bodies[0].count);
}

/// `inspect RUN` tells a run's state: its bodies, each snapshot (a truncated one named
/// as damaged), and whether it stopped (and can be resumed) or finished.
#[test]
fn inspect_of_a_run_directory_tells_its_state() {
    let dir = scratch("inspect-run");
    let run = dir.join("run");
    run_smoke(&run, &["--until-us", "0.5"]);
    let r = run.to_str().unwrap();
    let state = ejecta_ok(&["inspect", r]);
    assert!(state.contains("body projectile: polycarbonate, 321 particles, ids 0 to 320"), "{state}");
    assert!(state.contains("stopped at t = 0.5000 us of 4.8") && state.contains("--resume"), "{state}");
    assert!(state.contains(&format!("disk: {} MB in all", disk_mb(&run))), "{state}");
    let snaps = snapshot::list_snapshots(&run).unwrap();
    let last = &snaps.last().unwrap().1;
    let bytes = std::fs::read(last).unwrap();
    std::fs::write(last, &bytes[..bytes.len() / 2]).unwrap();
    let state = ejecta_ok(&["inspect", r]);
    assert!(state.contains("damaged") && state.contains("stopped at t = 0.4000 us"), "{state}");
    run_smoke(&run, &["--resume"]);
    assert!(ejecta_ok(&["inspect", r]).contains("finished at t = 4.8000 us"));
    assert_one_line_error(&ejecta(&["inspect", r, "--stats"]), &["run directory", "--stats"]);
    // A finished run extends to a later end (the one config change a resume takes),
    // which becomes the run's; an end before its last snapshot is refused.
    let later = dir.join("later.toml");
    std::fs::write(&later, std::fs::read_to_string("configs/smoke.toml").unwrap().replace("4.8", "5.2")).unwrap();
    ejecta_ok(&["run", later.to_str().unwrap(), "--out", r, "--resume"]);
    assert!(ejecta_ok(&["inspect", r]).contains("finished at t = 5.2000 us"));
    assert_eq!(snapshot::list_snapshots(&run).unwrap().len(), 28, "two more snapshots, at 5.0 and 5.2 us");
    let sooner = ejecta(&["run", "configs/smoke.toml", "--out", r, "--resume"]);
    assert_one_line_error(&sooner, &["cannot resume", "t_end_us = 4.8", "before the run's last snapshot"]);
}

/// One damaged snapshot does not block reading the others: analyze and export at
/// another time work (analyze warns of it); at its own time, or exporting them all,
/// the error names it.
#[test]
fn a_damaged_snapshot_leaves_the_others_readable() {
    let dir = scratch("damaged-one");
    let run = dir.join("run");
    run_smoke(&run, &["--until-us", "1.0"]);
    let r = run.to_str().unwrap();
    let victim = run.join("snapshots").join("snap_00004.ejs");
    let bytes = std::fs::read(&victim).unwrap();
    std::fs::write(&victim, &bytes[..1000]).unwrap();
    let ok = ejecta(&["analyze", "image", r, "--t-us", "1.0", "--gamma", "0"]);
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    assert!(String::from_utf8_lossy(&ok.stderr).contains("warning: left out"), "no warning");
    ejecta_ok(&["export", r, "--t-us", "1.0"]);
    let at_it = ejecta(&["analyze", "image", r, "--t-us", "0.6"]);
    let err = String::from_utf8_lossy(&at_it.stderr);
    let last = err.lines().last().unwrap_or("");
    assert!(
        !at_it.status.success() && last.contains("no snapshot at t = 0.6") && last.contains("snap_00004.ejs"),
        "{err}"
    );
    assert_one_line_error(&ejecta(&["export", r]), &["snap_00004.ejs", "--t-us"]);
}

/// A history cut back (a copy from an earlier stop, a full disk) ends before the
/// snapshot a resume starts from: the resume is refused naming both steps, instead of
/// continuing with a silent gap.
#[test]
fn a_resume_refuses_a_history_that_ends_before_its_snapshot() {
    let dir = scratch("history-gap");
    let run = dir.join("run");
    run_smoke(&run, &["--until-us", "0.2"]);
    let early = std::fs::read(run.join("history.ejh")).unwrap();
    run_smoke(&run, &["--resume"]);
    let hist = run.join("history.ejh");
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    let h = ejecta::io::history::History::open(&hist).unwrap();
    let cut = (h.frames_at + 3 * h.frame_bytes) as usize;
    drop(h);
    std::fs::write(&hist, &early[..cut.min(early.len())]).unwrap();
    let out = ejecta(&["run", "configs/smoke.toml", "--out", run.to_str().unwrap(), "--resume"]);
    assert_one_line_error(&out, &["cannot resume", "history.ejh", "ends at step", "lost"]);
    assert_eq!(std::fs::read_to_string(run.join("log.csv")).unwrap(), log, "the log was touched");
}

/// Lean output (`[output] fields`): the snapshots hold the chosen fields only, the full
/// state goes to RUN/restart.ejs (every restart_interval_us and at a stop), a stopped
/// run resumes from it to the uninterrupted run's end state, and the analysis reads
/// the lean snapshots.
#[test]
fn lean_snapshots_with_a_restart_file_resume_and_analyze() {
    let dir = scratch("lean");
    let fields = "[\"x\", \"y\", \"z\", \"vx\", \"vy\", \"vz\", \"p\", \"p_peak\", \"m\", \"id\", \"mat\"]";
    let cfg = dir.join("lean.toml");
    let smoke = std::fs::read_to_string("configs/smoke.toml").unwrap();
    std::fs::write(&cfg, format!("{smoke}\n[output]\nfields = {fields}\nrestart_interval_us = 1.0\n")).unwrap();
    let c = cfg.to_str().unwrap();
    let (a, b) = (dir.join("a"), dir.join("b"));
    ejecta_ok(&["run", c, "--out", a.to_str().unwrap()]);
    ejecta_ok(&["run", c, "--out", b.to_str().unwrap(), "--until-us", "2.3"]);
    let lean = Snapshot::open(&last_snapshot(&a)).unwrap();
    let names: Vec<&str> = lean.header.columns.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["x", "y", "z", "vx", "vy", "vz", "p", "p_peak", "m", "id", "mat"]);
    let restart = Snapshot::open(&b.join("restart.ejs")).unwrap();
    assert!(
        (restart.header.time_s - 2.3e-6).abs() < 1e-12 && restart.to_particles().is_ok(),
        "a full state at the stop"
    );
    ejecta_ok(&["run", c, "--out", b.to_str().unwrap(), "--resume"]);
    let (fa, fb) = (Snapshot::open(&last_snapshot(&a)).unwrap(), Snapshot::open(&last_snapshot(&b)).unwrap());
    assert_same_state(&fa, &fb, &["x", "z", "vx", "vz", "p", "p_peak"]);
    ejecta_ok(&["analyze", "peak-pressure", a.to_str().unwrap()]);
    assert!(ejecta_ok(&["inspect", b.to_str().unwrap()]).contains("restart.ejs: the full state at t = 4.8000 us"));
}

/// Ctrl-C (SIGINT) stops a run after the step in progress with its state written: exit
/// status 130, one line saying how to continue, a snapshot at the time the log reached,
/// and a resume that goes on from there.
#[test]
fn a_signal_stops_a_run_with_its_state_written() {
    let dir = scratch("signal-stop");
    let run = dir.join("run");
    let r = run.to_str().unwrap();
    let cfg = "configs/oblique45-v3.56-n1e4.toml";
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_ejecta"))
        .args(["run", cfg, "--out", r, "--until-us", "1.0"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Some steps into the run (each a few tens of ms), then the signal.
    let rows = || std::fs::read_to_string(run.join("log.csv")).map_or(0, |t| t.lines().count());
    let waited = std::time::Instant::now();
    while rows() < 12 {
        assert!(waited.elapsed().as_secs() < 120, "the run did not start");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // SAFETY: a signal to the child this test started.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) }, 0);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "{}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr);
    let last = err.lines().last().unwrap();
    assert!(last.contains("stopped by a signal") && last.contains("--resume"), "{last}");
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    let t_log: f64 = log.lines().last().unwrap().split(',').nth(1).unwrap().parse().unwrap();
    assert!(t_log < 1.0, "stopped before the end: t = {t_log}");
    let snap = Snapshot::open(&last_snapshot(&run)).unwrap();
    assert!(
        (snap.header.time_s * 1e6 - t_log).abs() < 1e-6,
        "snapshot at {} us, log at {t_log}",
        snap.header.time_s * 1e6
    );
    let step_log: u64 = log.lines().last().unwrap().split(',').next().unwrap().parse().unwrap();
    assert_eq!(snap.header.step, step_log);
    ejecta_ok(&["run", cfg, "--out", r, "--resume", "--until-us", &format!("{}", t_log + 0.05)]);
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    let steps: Vec<u64> = log.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert!(steps.windows(2).all(|w| w[1] > w[0]), "the log goes on without a gap or repeat");
    assert!(*steps.last().unwrap() > step_log);
}
