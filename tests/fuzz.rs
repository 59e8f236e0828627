//! Fuzzing of every input a user hands the program: config text, snapshot bytes (header
//! and data) and history bytes, mutated from valid files. Each case must end, within a
//! time bound, in a result or in a one-line error naming the file; a panic or a hang
//! fails the test with the input that caused it.
//!
//! The suite runs `EJECTA_FUZZ_CASES` cases per input kind (default 64). For a long
//! campaign: `EJECTA_FUZZ_CASES=20000 cargo test --release --test fuzz -- --nocapture`
//! (each test prints the cases it tried and how they ended).

use ejecta::config::Config;
use ejecta::io::history::{History, HistoryWriter};
use ejecta::io::inspect as show;
use ejecta::io::snapshot::{self, Snapshot};
use ejecta::physics::materials::MaterialLibrary;
use ejecta::setup::Setup;
use ejecta::solver::{Solver, Start};
use proptest::prelude::*;
use proptest::test_runner::{Config as RunnerConfig, TestRunner};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// What one case may take (a hang shows as a case far past it).
const BOUND: Duration = Duration::from_secs(20);
/// Set-ups larger than this are left out of the stepping: a valid config of a big run is
/// no error, only slow to step.
const MAX_STEPPED: f64 = 20_000.0;

fn cases() -> u32 {
    std::env::var("EJECTA_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64)
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `f` on another thread and fails, naming `what`, if it panics or takes longer
/// than [`BOUND`]; returns its result.
fn bounded<T: Send + 'static>(what: String, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    match rx.recv_timeout(BOUND) {
        Ok(v) => v,
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => panic!("no answer in {BOUND:?}: {what}"),
        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => panic!("panicked: {what}"),
    }
}

/// An error is clear: one line, naming `file`.
fn assert_clear(msg: &str, file: &str) {
    assert!(!msg.trim().is_empty() && !msg.contains('\n'), "unclear error: {msg:?}");
    assert!(msg.contains(file), "error {msg:?} does not name {file}");
}

/// How the cases ended: accepted, refused with an error, per input kind.
#[derive(Default)]
struct Tally {
    ok: AtomicUsize,
    refused: AtomicUsize,
}

impl Tally {
    fn count<T, E>(&self, r: &Result<T, E>) {
        let c = if r.is_ok() { &self.ok } else { &self.refused };
        c.fetch_add(1, Ordering::Relaxed);
    }

    fn report(&self, kind: &str) {
        let (ok, refused) = (self.ok.load(Ordering::Relaxed), self.refused.load(Ordering::Relaxed));
        eprintln!("fuzz {kind}: {} cases, {ok} accepted, {refused} refused with a clear error", ok + refused);
        assert!(ok + refused > 0);
    }
}

/// Mutations of a byte string: flip, overwrite with a chosen value, cut.
#[derive(Clone, Debug)]
enum Edit {
    Flip(usize, u8),
    Put(usize, Vec<u8>),
    Cut(usize),
}

/// Edits placed anywhere (`len`) or, half of them, in the first `head` bytes.
fn edits(len: usize, head: usize) -> impl Strategy<Value = Vec<Edit>> {
    let pos = prop_oneof![0..head.min(len), 0..len];
    let value = prop_oneof![
        Just(f32::NAN.to_le_bytes().to_vec()),
        Just(f32::INFINITY.to_le_bytes().to_vec()),
        Just((-1.0f32).to_le_bytes().to_vec()),
        Just(1e30f32.to_le_bytes().to_vec()),
        Just(u32::MAX.to_le_bytes().to_vec()),
        Just(u64::MAX.to_le_bytes().to_vec()),
        Just(0u64.to_le_bytes().to_vec()),
        Just(vec![200u8]),
        prop::collection::vec(any::<u8>(), 1..9),
    ];
    let edit = prop_oneof![
        4 => (pos.clone(), 0u8..8).prop_map(|(p, b)| Edit::Flip(p, b)),
        4 => (pos.clone(), value).prop_map(|(p, v)| Edit::Put(p, v)),
        1 => pos.prop_map(Edit::Cut),
    ];
    prop::collection::vec(edit, 1..4)
}

fn apply(bytes: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for e in edits {
        match e {
            Edit::Flip(p, bit) if *p < b.len() => b[*p] ^= 1 << bit,
            Edit::Put(p, v) if *p < b.len() => {
                let end = (*p + v.len()).min(b.len());
                b[*p..end].copy_from_slice(&v[..end - p]);
            }
            Edit::Cut(p) => b.truncate(*p),
            _ => {}
        }
    }
    b
}

/// Makes the checksums of edited bytes match again (header FNV-1a, and for snapshots
/// the columns' CRC-32s), so that the edits reach the checks behind them.
fn reseal(b: &mut [u8], magic: &[u8; 8]) {
    if b.len() < 48 {
        return;
    }
    let n_fields = u32::from_le_bytes(b[40..44].try_into().unwrap()) as usize;
    let len = 48usize.saturating_add(n_fields.saturating_mul(40));
    if n_fields > 4096 || b.len() < len + 8 {
        return;
    }
    if magic == snapshot::MAGIC && u32::from_le_bytes(b[8..12].try_into().unwrap()) >= 2 {
        for k in 0..n_fields {
            let e = 48 + 40 * k;
            let off = u64::from_le_bytes(b[e + 24..e + 32].try_into().unwrap()) as usize;
            let n = u64::from_le_bytes(b[e + 32..e + 40].try_into().unwrap()) as usize;
            if let Some(col) = off.checked_add(n).and_then(|end| b.get(off..end)) {
                let crc = snapshot::crc32(col);
                b[e + 20..e + 24].copy_from_slice(&crc.to_le_bytes());
            }
        }
    }
    let sum = snapshot::fnv1a(&b[..len]);
    b[len..len + 8].copy_from_slice(&sum.to_le_bytes());
}

fn smoke() -> (Config, MaterialLibrary) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/smoke.toml");
    Config::load(&path, &MaterialLibrary::builtin()).unwrap()
}

fn runner() -> TestRunner {
    TestRunner::new(RunnerConfig { cases: cases(), failure_persistence: None, ..RunnerConfig::default() })
}

/// Config text: the smoke config with every key written out (a mirror plane
/// included), values replaced by hostile ones, lines dropped or bytes changed. Parsed,
/// validated, sized; a set-up small enough is built and stepped twice.
#[test]
fn config_text() {
    let (mut cfg, _) = smoke();
    cfg.symmetry.planes = vec!["y".into()];
    let text = cfg.to_toml();
    let lines: Vec<String> = text.lines().map(str::to_string).collect();
    let values = [
        "nan",
        "inf",
        "-inf",
        "-1",
        "0",
        "1e300",
        "1e-300",
        "1e12",
        "\"x\"",
        "[]",
        "true",
        "[nan, 0, 0]",
        "-0.0",
        "4294967296",
        "[1e300, 1e300, 1e300]",
    ];
    let strategy = (
        prop::collection::vec((0..lines.len(), 0..values.len(), 0u8..3), 1..4),
        prop::collection::vec((0..text.len(), any::<u8>()), 0..2),
    );
    let tally = std::sync::Arc::new(Tally::default());
    runner()
        .run(&strategy, |(line_edits, byte_edits)| {
            let mut lines = lines.clone();
            for &(l, v, how) in &line_edits {
                match (how, lines[l].split_once(" = ")) {
                    (0, _) => lines[l].clear(),
                    (_, Some((key, _))) => lines[l] = format!("{key} = {}", values[v]),
                    _ => {}
                }
            }
            let mut bytes = lines.join("\n").into_bytes();
            for &(p, b) in &byte_edits {
                if p < bytes.len() {
                    bytes[p] = b;
                }
            }
            let text = String::from_utf8_lossy(&bytes).to_string();
            let tally = tally.clone();
            bounded(format!("config text:\n{text}"), move || {
                let r = step_config(&text);
                if let Err(e) = &r {
                    assert_clear(e, "fuzz.toml");
                }
                tally.count(&r);
            });
            Ok(())
        })
        .unwrap();
    tally.report("config text");
}

/// What `run` does with a config before its first snapshot: parse, size, build, step.
fn step_config(text: &str) -> Result<(), String> {
    let (cfg, lib) =
        Config::parse(text, Path::new("fuzz.toml"), &MaterialLibrary::builtin()).map_err(|e| e.to_string())?;
    let setup = Setup::from_config(&cfg, &lib)
        .with_planes(cfg.planes())
        .map_err(|e| format!("fuzz.toml: [symmetry] planes: {e}"))?;
    let size = ejecta::footprint::estimate(&cfg, &setup, setup.t_start, cfg.run.t_end_us * 1e-6);
    if size.particles.is_nan() || size.particles > MAX_STEPPED {
        return Ok(());
    }
    let p = setup.build(cfg.sph.eta);
    let mut s = Solver::from_setup(&setup, &cfg.sph, Start::Initial(p)).map_err(|e| format!("fuzz.toml: {e}"))?;
    for _ in 0..2 {
        s.advance(f64::INFINITY).map_err(|e| format!("fuzz.toml: {e}"))?;
    }
    Ok(())
}

/// Snapshot bytes: a valid snapshot of the smoke set-up with edits in the header and the
/// columns, half of them resealed. Every reader: open, verify, each column, the
/// statistics, particles, JSON header, and a resume's state check.
#[test]
fn snapshot_bytes() {
    let dir = scratch("fuzz-snapshot");
    let (cfg, lib) = smoke();
    let setup = Setup::from_config(&cfg, &lib);
    let good = dir.join("good.ejs");
    snapshot::write(&good, &setup.build(cfg.sph.eta), 0, setup.t_start).unwrap();
    let base = std::fs::read(&good).unwrap();
    let (setup, sph) = (std::sync::Arc::new(setup), std::sync::Arc::new(cfg.sph.clone()));
    fuzz_bytes("snapshot bytes", &dir, &base, snapshot::MAGIC, "ejs", move |p| read_snapshot(p, &setup, &sph));
}

/// The cases of one kind of file: `base` with edits (in its first 4096 bytes or
/// anywhere), half of them resealed with `magic`, each written to `dir/caseN.ext` and
/// handed to `read` on a bounded thread; a refusal must be a clear error naming the file.
fn fuzz_bytes(
    kind: &'static str,
    dir: &Path,
    base: &[u8],
    magic: &'static [u8; 8],
    ext: &str,
    read: impl Fn(&Path) -> Result<(), String> + Clone + Send + 'static,
) {
    let tally = std::sync::Arc::new(Tally::default());
    let case = AtomicUsize::new(0);
    runner()
        .run(&(edits(base.len(), 4096), any::<bool>()), |(edits, sealed)| {
            let mut bytes = apply(base, &edits);
            if sealed {
                reseal(&mut bytes, magic);
            }
            let path = dir.join(format!("case{}.{ext}", case.fetch_add(1, Ordering::Relaxed)));
            std::fs::write(&path, &bytes).unwrap();
            let (tally, p, read) = (tally.clone(), path.clone(), read.clone());
            bounded(format!("{kind}: edits {edits:?} sealed {sealed}"), move || {
                let r = read(&p);
                if let Err(e) = &r {
                    assert_clear(e, p.to_str().unwrap());
                }
                tally.count(&r);
            });
            std::fs::remove_file(&path).unwrap();
            Ok(())
        })
        .unwrap();
    tally.report(kind);
}

fn read_snapshot(path: &Path, setup: &Setup, sph: &ejecta::config::SphSection) -> Result<(), String> {
    let s = Snapshot::open(path).map_err(|e| e.to_string())?;
    let _ = s.verify();
    let _ = show::header_json(&s);
    show::print_header(&mut std::io::sink(), &s).map_err(|e| e.to_string())?;
    for c in &s.header.columns {
        let _ = s.f32(&c.name).map(|v| v.iter().sum::<f32>());
    }
    show::print_stats(&mut std::io::sink(), &s).map_err(|e| e.to_string())?;
    let last = (s.header.n_particles.saturating_sub(1)).min(u32::MAX as u64) as u32;
    show::print_particles(&mut std::io::sink(), &s, &[0, last, u32::MAX]).err();
    let p = s.to_particles().map_err(|e| e.to_string())?;
    let t = s.header.time_s;
    Solver::from_setup(setup, sph, Start::Resume { p, t, step: s.header.step })
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}

/// History bytes: a valid three-frame history with edits, half resealed. Every reader:
/// open, the ids against the run's count, each frame's values, `track --history`.
#[test]
fn history_bytes() {
    let dir = scratch("fuzz-history");
    let n = 50usize;
    let mut p = ejecta::particles::Particles::zeroed(n);
    for k in 0..n {
        p.id[k] = k as u32;
        p.vz[k] = k as f32;
    }
    let good = dir.join("good.ejh");
    let mut w =
        HistoryWriter::create(&good, vec![1, 7, 49], 2, &ejecta::io::full_domain::FullDomain::whole(n)).unwrap();
    for f in 0..3u64 {
        w.append(&p, 2 * f, f as f64 * 1e-9).unwrap();
    }
    w.flush().unwrap();
    drop(w);
    let base = std::fs::read(&good).unwrap();
    fuzz_bytes("history bytes", &dir, &base, ejecta::io::history::MAGIC, "ejh", move |p| read_history(p, n));
}

fn read_history(path: &Path, n: usize) -> Result<(), String> {
    let h = History::open(path).map_err(|e| e.to_string())?;
    let _ = show::history_json(&h);
    show::print_history(&mut std::io::sink(), &h).map_err(|e| e.to_string())?;
    h.check_ids(n).map_err(|e| e.to_string())?;
    for k in 0..h.n_frames() {
        let _ = h.frame_time(k);
        for f in ejecta::io::history::FIELDS {
            h.values(k, f).map_err(|e| e.to_string())?;
        }
    }
    let fields: Vec<String> = ["vz", "p"].iter().map(|s| s.to_string()).collect();
    let ids = h.ids().iter().copied().take(2).collect::<Vec<_>>();
    show::track_history(&mut std::io::sink(), &h, &ids, &fields).map_err(|e| e.to_string())?;
    Ok(())
}
