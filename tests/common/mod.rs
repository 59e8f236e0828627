//! Helpers shared by the integration tests that drive the `ejecta` binary.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the binary with `args`.
pub fn ejecta(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ejecta")).args(args).output().expect("binary runs")
}

/// Runs the binary, asserts success, and returns its standard output.
pub fn ejecta_ok(args: &[&str]) -> String {
    let out = ejecta(args);
    assert!(out.status.success(), "{args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Asserts failure with exactly one stderr line containing every `needle`.
pub fn assert_one_line_error(out: &Output, needles: &[&str]) {
    assert!(!out.status.success(), "expected failure, got success");
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got: {err}");
    for n in needles {
        assert!(lines[0].contains(n), "error line {:?} lacks {:?}", lines[0], n);
    }
}

/// A fresh scratch directory under the target dir, removed first if it exists.
pub fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Bytes of the files under `dir`, recursively, as a run's disk use in MB (rounded).
pub fn disk_mb(dir: &Path) -> f64 {
    fn bytes(dir: &Path) -> u64 {
        let sizes = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| if e.file_type().unwrap().is_dir() { bytes(&e.path()) } else { e.metadata().unwrap().len() });
        sizes.sum()
    }
    (bytes(dir) as f64 / 1e6).round()
}
