//! `ejecta validate symmetry`: one impact run on the full domain and with mirror planes
//! (a half or a quarter of it), compared as the analysis sees them.
//!
//! From finished runs: the normalized cross-correlation of their binary images (the
//! paper's settings) at 2.0-3.0 us, the ejecta mass faster than 1 km/s and than `v_i`
//! at the last snapshot both have, the largest and the 99.9th-percentile pressure of
//! every snapshot from first contact on, and the wall time of each run from its log.
//! Pass: NCC at least 0.99 in every frame, the ejecta masses within 1%, the pressures
//! within 2% at every time.

use crate::analysis::image::{Fov, binarize, edge_from_binary, project};
use crate::analysis::plot::{self, Series, Style};
use crate::analysis::report::{ncc_of, snapshot_edge};
use crate::analysis::{AnalysisError, Run, top_and_quantile};
use crate::io::snapshot::Snapshot;
use crate::particles::ejecta_speed;
use crate::physics::materials::MaterialLibrary;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Frames of the image comparison (us).
const FRAMES_US: [f64; 6] = [2.0, 2.2, 2.4, 2.6, 2.8, 3.0];

/// The pressures of both runs at one snapshot time.
#[derive(Clone, Copy, Debug)]
pub struct PressureAt {
    /// Time (us).
    pub t_us: f64,
    /// Largest `p` over every particle (Pa), per run.
    pub max: [f64; 2],
    /// 99.9th percentile of `p` over every particle (Pa), per run.
    pub q999: [f64; 2],
}

/// One full-domain run against its mirrored twin.
#[derive(Clone, Debug)]
pub struct SymmetryPair {
    /// The full-domain run and the mirrored one.
    pub runs: [PathBuf; 2],
    /// The mirrored run's planes (`["y"]`).
    pub planes: String,
    /// Particles of the full domain in each.
    pub particles: [u64; 2],
    /// Smallest NCC of the binary images over [`FRAMES_US`].
    pub ncc_min: f64,
    /// NCC per frame: the mirrored run against the full one, and the full run's own
    /// halves against each other ([`halves_ncc`]).
    pub ncc: Vec<(f64, f64, f64)>,
    /// Time of the ejecta comparison (us).
    pub t_ejecta_us: f64,
    /// Ejecta mass faster than 1 km/s over the projectile mass, per run.
    pub m_1kms: [f64; 2],
    /// Ejecta mass faster than `v_i` over the projectile mass, per run.
    pub m_vi: [f64; 2],
    /// Per snapshot from `t = 0`.
    pub pressures: Vec<PressureAt>,
    /// Wall time of each run (s), the log's last `wall_s`.
    pub wall_s: [f64; 2],
}

impl SymmetryPair {
    /// Largest relative difference of the largest and of the 99.9th-percentile pressure.
    pub fn worst_pressure(&self) -> (f64, f64) {
        let rel = |v: [f64; 2]| if v[0] > 0.0 { (v[1] / v[0] - 1.0).abs() } else { 0.0 };
        self.pressures.iter().fold((0.0f64, 0.0f64), |(a, b), p| (a.max(rel(p.max)), b.max(rel(p.q999))))
    }

    /// Relative difference of the ejecta masses faster than 1 km/s and than `v_i`.
    pub fn ejecta_difference(&self) -> (f64, f64) {
        let rel = |v: [f64; 2]| v[1] / v[0] - 1.0;
        (rel(self.m_1kms), rel(self.m_vi))
    }

    /// Whether every criterion holds.
    pub fn pass(&self) -> bool {
        let (m, q) = self.worst_pressure();
        let (e1, ev) = self.ejecta_difference();
        self.ncc_min >= 0.99 && e1.abs() <= 0.01 && ev.abs() <= 0.01 && m <= 0.02 && q <= 0.02
    }
}

/// Ejecta mass faster than `v_min` (m/s) of `s` over the projectile mass `mp`.
fn ejecta_mass(s: &Snapshot, v_min: f64, mp: f64) -> Result<f64, AnalysisError> {
    let (z, vx, vy, vz, m) = (s.f32("z")?, s.f32("vx")?, s.f32("vy")?, s.f32("vz")?, s.f32("m")?);
    let mass: f64 =
        (0..z.len()).filter(|&k| ejecta_speed(z[k], [vx[k], vy[k], vz[k]], v_min).is_some()).map(|k| m[k] as f64).sum();
    Ok(mass / mp)
}

/// How far a full-domain run is from its own mirror image about `y = 0` in the
/// binary image: the NCC of the image its side `y >= 0` gives (each particle that
/// started off the plane counted twice, as its image would be) with the one its side
/// `y <= 0` gives, the sides told by the initial `y0`. A run that kept its symmetry
/// exactly gives 1: this is the floor below which no mirrored run can agree with it.
fn halves_ncc(s: &Snapshot, y0: &[f32], fov: &Fov) -> Result<f64, AnalysisError> {
    let (x, z) = (s.f32("x")?, s.f32("z")?);
    let side = |sign: f32| {
        let (mut xs, mut zs) = (Vec::new(), Vec::new());
        for k in (0..x.len()).filter(|&k| sign * y0[k] >= 0.0) {
            let copies = if y0[k] == 0.0 { 1 } else { 2 };
            xs.extend(std::iter::repeat_n(x[k], copies));
            zs.extend(std::iter::repeat_n(z[k], copies));
        }
        let counts = project(&xs, &zs, fov);
        edge_from_binary(binarize(&counts, fov.nx, fov.nz, 3)).processed
    };
    ncc_of(&side(1.0), &side(-1.0), "halves")
}

/// The last `wall_s` of a run's log.
fn wall_time(dir: &Path) -> Result<f64, AnalysisError> {
    let path = dir.join("log.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| AnalysisError::Run(format!("{}: {e}", path.display())))?;
    let last = text.lines().last().and_then(|l| l.rsplit(',').next()).and_then(|v| v.parse().ok());
    last.ok_or_else(|| AnalysisError::Run(format!("{}: no wall time in its last row", path.display())))
}

/// The projectile mass of `run`'s snapshot `s`.
fn projectile_mass(run: &Run, s: &Snapshot) -> Result<f64, AnalysisError> {
    Ok(s.f32("m")?[..run.n_projectile()].iter().map(|&v| v as f64).sum())
}

/// Compares the full-domain run `full` with its mirrored twin `mirrored`.
pub fn compare(full: &Path, mirrored: &Path) -> Result<SymmetryPair, AnalysisError> {
    let lib = MaterialLibrary::builtin();
    let runs = [Run::open(full, &lib)?, Run::open(mirrored, &lib)?];
    if !runs[0].cfg.symmetry.planes.is_empty() || runs[1].cfg.symmetry.planes.is_empty() {
        return Err(AnalysisError::Run(format!(
            "symmetry compares a full-domain run with one with mirror planes: {} has planes {:?}, {} has {:?}",
            full.display(),
            runs[0].cfg.symmetry.planes,
            mirrored.display(),
            runs[1].cfg.symmetry.planes
        )));
    }
    let vi = runs[0].impact_speed()?;
    let fov = Fov::paper();
    let y0 = runs[0].at(runs[0].snapshots[0].2 * 1e6)?.f32("y")?.to_vec();
    let mut ncc = Vec::new();
    for t in FRAMES_US {
        let [a, b] = [&runs[0], &runs[1]].map(|r| r.at(t).and_then(|s| Ok(snapshot_edge(&s, &fov, 3)?.1.processed)));
        ncc.push((t, ncc_of(&a?, &b?, "symmetry images")?, halves_ncc(&runs[0].at(t)?, &y0, &fov)?));
    }
    let ncc_min = ncc.iter().map(|n| n.1).fold(f64::INFINITY, f64::min);
    // Snapshot times both runs have, from first contact on.
    let times: Vec<f64> = runs[0]
        .snapshots
        .iter()
        .map(|s| s.2 * 1e6)
        .filter(|&t| t >= -1e-9 && runs[1].snapshots.iter().any(|s| (s.2 * 1e6 - t).abs() < 1e-3))
        .collect();
    let t_last = *times.last().ok_or_else(|| AnalysisError::Empty("the runs have no common snapshot".into()))?;
    let mut pressures = Vec::new();
    for &t in &times {
        let mut top = [0.0; 2];
        let mut q = [0.0; 2];
        for (k, r) in runs.iter().enumerate() {
            (top[k], q[k]) = top_and_quantile(r.at(t)?.f32("p")?.to_vec(), 0.999);
        }
        pressures.push(PressureAt { t_us: t, max: top, q999: q });
    }
    let (mut m_1kms, mut m_vi) = ([0.0; 2], [0.0; 2]);
    for (k, r) in runs.iter().enumerate() {
        let s = r.at(t_last)?;
        let mp = projectile_mass(r, &s)?;
        m_1kms[k] = ejecta_mass(&s, 1e3, mp)?;
        m_vi[k] = ejecta_mass(&s, vi, mp)?;
    }
    let particles = [&runs[0], &runs[1]].map(|r| r.bodies.iter().map(|b| b.count).sum());
    Ok(SymmetryPair {
        runs: [full.to_owned(), mirrored.to_owned()],
        planes: format!("{:?}", runs[1].cfg.symmetry.planes),
        particles,
        ncc_min,
        ncc,
        t_ejecta_us: t_last,
        m_1kms,
        m_vi,
        pressures,
        wall_s: [wall_time(full)?, wall_time(mirrored)?],
    })
}

/// `symmetry.md` and its pressure plot under `out` for the `(full, mirrored)` pairs of
/// `runs` (given as FULL,MIRRORED[,FULL,MIRRORED...]).
pub fn symmetry_report(out: &Path, runs: &[PathBuf]) -> Result<(PathBuf, Vec<SymmetryPair>), AnalysisError> {
    if runs.is_empty() || !runs.len().is_multiple_of(2) {
        return Err(AnalysisError::Run(
            "symmetry needs pairs of finished runs of one impact, the full domain first: --runs FULL,MIRRORED[,FULL,MIRRORED]"
                .into(),
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| AnalysisError::Output { path: out.to_owned(), message: e.to_string() })?;
    let pairs: Vec<SymmetryPair> = runs.chunks(2).map(|p| compare(&p[0], &p[1])).collect::<Result<_, _>>()?;
    let mut md = String::new();
    let _ = writeln!(md, "# Mirror planes: the full domain against a half or a quarter of it\n");
    let _ = writeln!(
        md,
        "Each impact run on the full domain and with mirror planes (the kept side simulated, the files holding the \
         full domain). Compared: the NCC of the binary images (the paper's settings: X -30..20 mm, Z 0..31.25 mm, \
         400 x 250 pixels, Gamma = 3) at {}-{} us, the ejecta mass (above z = 0, rising) faster than 1 km/s and \
         than v_i at the last snapshot, and the largest and 99.9th-percentile pressure over every particle at \
         every snapshot from t = 0. **Pass: NCC >= 0.99 in every frame, ejecta masses within 1%, pressures within \
         2% at every time.** Reproduce: `ejecta validate symmetry --runs {}`.\n",
        FRAMES_US[0],
        FRAMES_US[FRAMES_US.len() - 1],
        runs.iter().map(|r| r.display().to_string()).collect::<Vec<_>>().join(",")
    );
    let _ = writeln!(
        md,
        "| full run | mirrored run | planes | particles | NCC min | M(>1 km/s)/M_p | | M(>v_i)/M_p | | worst P max | worst P 99.9% | wall time (s) | time ratio | pass |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for p in &pairs {
        let (pm, pq) = p.worst_pressure();
        let (e1, ev) = p.ejecta_difference();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.4} | {:.4e} / {:.4e} | {:+.2}% | {:.4e} / {:.4e} | {:+.2}% | {:.2}% | {:.2}% | {:.1} / {:.1} | {:.2} | {} |",
            p.runs[0].display(),
            p.runs[1].display(),
            p.planes,
            p.particles[1],
            p.ncc_min,
            p.m_1kms[0],
            p.m_1kms[1],
            100.0 * e1,
            p.m_vi[0],
            p.m_vi[1],
            100.0 * ev,
            100.0 * pm,
            100.0 * pq,
            p.wall_s[0],
            p.wall_s[1],
            p.wall_s[1] / p.wall_s[0],
            if p.pass() { "pass" } else { "**fail**" }
        );
    }
    let _ = writeln!(
        md,
        "\nEjecta masses at t = {:.1} us; the full run's value first. Wall times from the runs' logs: one run each, \
         which a shared machine moves by 10% or more; `benches/interleave-runs.sh` gives medians of interleaved runs.\n",
        pairs[0].t_ejecta_us
    );
    let _ = writeln!(
        md,
        "NCC per frame, the mirrored run against the full one and, beside it, the full run's side y >= 0 against \
         its side y <= 0 (each made whole by mirroring): how far the full run is from its own mirror image.\n"
    );
    let _ = writeln!(
        md,
        "| t (us) | {} |",
        pairs.iter().map(|p| format!("{} mirrored / halves", p.planes)).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(md, "|---|{}", "---|".repeat(pairs.len()));
    for (k, t) in FRAMES_US.iter().enumerate() {
        let cells: Vec<String> = pairs.iter().map(|p| format!("{:.4} / {:.4}", p.ncc[k].1, p.ncc[k].2)).collect();
        let _ = writeln!(md, "| {t:.1} | {} |", cells.join(" | "));
    }
    let _ = writeln!(md);
    for (k, p) in pairs.iter().enumerate() {
        let _ = writeln!(md, "## {} against {}\n", p.runs[0].display(), p.runs[1].display());
        let _ = writeln!(md, "| t (us) | P max full (GPa) | mirrored | P 99.9% full (GPa) | mirrored |");
        let _ = writeln!(md, "|---|---|---|---|---|");
        for &PressureAt { t_us: t, max: m, q999: q } in &p.pressures {
            let _ = writeln!(
                md,
                "| {t:.1} | {:.3} | {:.3} | {:.4} | {:.4} |",
                m[0] / 1e9,
                m[1] / 1e9,
                q[0] / 1e9,
                q[1] / 1e9
            );
        }
        let png = format!("symmetry_p_{k}.png");
        let line = |j: usize, label: &str, pick: fn(&PressureAt) -> [f64; 2], color: usize| Series {
            label: label.to_string(),
            points: p.pressures.iter().map(|e| (e.t_us, pick(e)[j] / 1e9)).collect(),
            style: if j == 0 { Style::Line } else { Style::Dashed },
            color,
        };
        let series = [
            line(0, "max, full", |e| e.max, 0),
            line(1, "max, mirrored", |e| e.max, 0),
            line(0, "99.9%, full", |e| e.q999, 1),
            line(1, "99.9%, mirrored", |e| e.q999, 1),
        ];
        plot::xy(&out.join(&png), "Pressure against time", "t (us)", "P (GPa)", &series)?;
        let _ = writeln!(md, "\n![Pressure against time]({png})\n");
    }
    let path = out.join("symmetry.md");
    std::fs::write(&path, md).map_err(|e| AnalysisError::Output { path: path.clone(), message: e.to_string() })?;
    Ok((path, pairs))
}
