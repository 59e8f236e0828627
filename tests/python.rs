//! The numpy reader a user plots with (python/ejecta_io.py) against the binary on a
//! smoke run: python/test_ejecta_io.py compares every header field, offset and value
//! that `ejecta inspect` and `ejecta track` print with what the reader gives.

mod common;
use common::{ejecta_ok, scratch};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A Python with numpy: `python3` if it has numpy, else a virtual environment under
/// the target directory with numpy installed from PyPI (made once).
fn python_with_numpy() -> PathBuf {
    let has_numpy =
        |py: &Path| Command::new(py).args(["-c", "import numpy"]).output().is_ok_and(|o| o.status.success());
    let system = PathBuf::from("python3");
    if has_numpy(&system) {
        return system;
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("python-venv");
    let py = venv.join("bin").join("python");
    if !has_numpy(&py) {
        let made = Command::new("python3").args(["-m", "venv"]).arg(&venv).status().expect("python3 runs");
        assert!(made.success(), "python3 -m venv {} failed", venv.display());
        let pip = Command::new(&py).args(["-m", "pip", "install", "--quiet", "numpy"]).status().expect("pip runs");
        assert!(pip.success(), "pip install numpy into {} failed (is PyPI reachable?)", venv.display());
    }
    py
}

#[test]
fn the_python_reader_agrees_with_inspect_and_track() {
    let dir = scratch("python-reader");
    let run = dir.join("run");
    ejecta_ok(&["run", "configs/smoke.toml", "--out", run.to_str().unwrap()]);
    let out = Command::new(python_with_numpy())
        .arg("python/test_ejecta_io.py")
        .arg(env!("CARGO_BIN_EXE_ejecta"))
        .arg(&run)
        .arg(&dir)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "python/test_ejecta_io.py failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
