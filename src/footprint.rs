//! What a run will hold in memory and write to disk, estimated before it starts, and
//! what the machine has: a run that cannot fit is refused before its directory is
//! touched, instead of failing hours later or aborting on an allocation.

use crate::config::Config;
use crate::setup::Setup;
use std::path::Path;

/// Bytes a run holds per particle, at most: 117.9 at n_imp = 1e6 (peak RSS 123.1) to
/// 146.7 at 1e4 late in the run (longer pair lists), measured by `ejecta bench`;
/// docs/performance.md.
pub const HELD_BYTES_PER_PARTICLE: f64 = 150.0;

/// Bytes a run with one and with two mirror planes holds per simulated particle, at
/// most, its ghosts and their index included: 129.9-139.3 (half domain) and 140.5-149.9
/// (quarter, ghosts up to 17% of the particles) over the 26 snapshot states of the
/// n_imp = 1e4 runs, 127.6 at the start of the 1e6 half domain (ghosts 1.6%), measured
/// by `ejecta bench` (docs/performance.md).
pub const HELD_BYTES_PER_SIMULATED_PARTICLE_WITH_PLANES: [f64; 2] = [145.0, 155.0];

/// Bytes a full snapshot takes per particle (19 f32 fields, a u32 id and a u8 material).
pub const SNAPSHOT_BYTES_PER_PARTICLE: f64 = 81.0;

/// The largest particle count: ids are 32-bit.
pub const MAX_PARTICLES: f64 = u32::MAX as f64;

/// A run's estimated size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    /// Particles of the full domain, which its files hold (from the bodies' volumes:
    /// within a few lattice layers of the count).
    pub particles: f64,
    /// Particles it simulates: the full domain's share on the kept side of its mirror
    /// planes (all without).
    pub simulated: f64,
    /// Bytes held while it runs.
    pub memory: f64,
    /// Snapshots it writes, the last at the end.
    pub snapshots: usize,
    /// Bytes of snapshots and history it writes.
    pub disk: f64,
}

/// The footprint of `cfg` with `setup`, from `t_start` or, resumed, from `t_from` (s).
pub fn estimate(cfg: &Config, setup: &Setup, t_from: f64, t_end: f64) -> Footprint {
    let simulated = setup.volume_count();
    let particles = simulated / setup.planes.share();
    let interval = cfg.output.snapshot_interval_us * 1e-6;
    let snapshots = (((t_end - t_from) / interval).max(0.0).ceil() as usize).saturating_add(1);
    // A history frame per step is at most 48 bytes a selected particle; the default
    // selection, one lattice plane near the surface, is about 1e-3 of the particles,
    // over some 1e3 to 1e4 steps: small against the snapshots, and left out.
    // The chosen fields' bytes, and one full restart file beside them.
    let (per_snapshot, restart) = match &cfg.output.fields {
        None => (SNAPSHOT_BYTES_PER_PARTICLE, 0.0),
        Some(names) => {
            let bytes = crate::io::snapshot::snapshot_fields()
                .filter(|f| names.iter().any(|n| n == f.name))
                .map(|f| f.dtype.size() as f64)
                .sum();
            (bytes, SNAPSHOT_BYTES_PER_PARTICLE)
        }
    };
    let disk = (snapshots as f64 * per_snapshot + restart) * particles;
    let held = match setup.planes.0.count_ones() {
        0 => HELD_BYTES_PER_PARTICLE,
        k => HELD_BYTES_PER_SIMULATED_PARTICLE_WITH_PLANES[k as usize - 1],
    };
    Footprint { particles, simulated, memory: simulated * held, snapshots, disk }
}

/// Memory the system can give a new process (bytes): `MemAvailable` of `/proc/meminfo`;
/// `None` where there is no such file.
pub fn available_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// Free bytes for an unprivileged writer on the file system that holds `path` (or its
/// nearest existing ancestor); `None` where it cannot be asked.
pub fn available_disk(path: &Path) -> Option<f64> {
    let mut p = std::fs::canonicalize(path).ok().or_else(|| {
        path.ancestors()
            .skip(1)
            .find_map(|a| std::fs::canonicalize(if a.as_os_str().is_empty() { Path::new(".") } else { a }).ok())
    })?;
    if !p.is_dir() {
        p.pop();
    }
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).ok()?;
    let mut s = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: `c` is a NUL-terminated path and `s` a buffer of the type statvfs fills.
    let rc = unsafe { libc::statvfs(c.as_ptr(), s.as_mut_ptr()) };
    if rc != 0 {
        return None;
    }
    // SAFETY: statvfs returned 0, so it filled `s`.
    let s = unsafe { s.assume_init() };
    Some(s.f_bavail as f64 * s.f_frsize as f64)
}

/// Bytes of the regular files under `dir`, recursively (links not followed; what cannot
/// be read counts as 0): a run directory's disk use.
pub fn bytes_under(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => bytes_under(&e.path()),
            Ok(t) if t.is_file() => e.metadata().map_or(0, |m| m.len()),
            _ => 0,
        })
        .sum()
}

/// Memory for messages, in binary units (`120 MiB`, `9.3 GiB`).
pub fn gib(bytes: f64) -> String {
    let gib = bytes / (1u64 << 30) as f64;
    if gib < 1.0 { format!("{:.0} MiB", gib * 1024.0) } else { format!("{gib:.1} GiB") }
}

/// Disk for messages, in decimal units (`58 MB`, `1.4 GB`).
pub fn gb(bytes: f64) -> String {
    if bytes < 1e9 { format!("{:.0} MB", bytes / 1e6) } else { format!("{:.1} GB", bytes / 1e9) }
}
