//! Particle histories (`history.ejh`): high-cadence frames of a selected particle set,
//! appended during a run and read through a memory map.
//!
//! Layout: a header in the snapshot format with magic `EJECTHST` (`n_particles` is the
//! number of selected particles, `step` the steps between frames, each field's offset
//! relative to the start of a frame), then the selected ids (`u32`, from the next 4096
//! boundary), then frames from the following 4096 boundary. A frame is `step: u64,
//! time_s: f64`, then each field's values for the selected particles in id-list order.
//! A partial last frame (a crash mid-write) is ignored by the reader.

use crate::config::HistorySection;
use crate::io::full_domain::FullDomain;
use crate::io::snapshot::{
    ALIGN, Header, HeaderInfo, SnapshotError, encode_header, layout, map_file, parse_header_with,
};
use crate::particles::{Dtype, Particles};
use crate::setup::Setup;
use memmap2::Mmap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// History magic.
pub const MAGIC: &[u8; 8] = b"EJECTHST";
/// History format version: the snapshot header layout, without column checksums (a
/// history grows by frames; a partial last frame is dropped by every reader).
pub const HISTORY_VERSION: u32 = 1;

/// The fields of a frame: position, velocity, acceleration, density, pressure, energy.
pub const FIELDS: [&str; 12] = ["x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "rho", "p", "u"];

fn align_up(x: u64) -> u64 {
    x.div_ceil(ALIGN) * ALIGN
}

/// The ids of the initial particles `p` (id order, as built) that pass the filters of
/// `cfg` (its `ids` aside).
pub fn select(cfg: &HistorySection, setup: &Setup, p: &Particles) -> Vec<u32> {
    let counts = setup.count();
    let body_range = cfg.body.as_ref().map(|name| {
        let k = setup.bodies.iter().position(|b| &b.name == name).expect("validated body name");
        let start: usize = counts[..k].iter().sum();
        start..start + counts[k]
    });
    let mat = cfg.material.as_ref().map(|m| setup.materials.iter().position(|x| &x.name == m));
    let bbox = cfg.box_mm.map(|b| b.map(|r| r.map(|v| v * 1e-3))).or(cfg.box_layers.map(|b| {
        let layer = 0.5 * setup.spacing;
        b.map(|r| r.map(|v| v * layer))
    }));
    let mut out = Vec::new();
    let mut kept = 0usize;
    for k in 0..p.len() {
        if body_range.as_ref().is_some_and(|r| !r.contains(&k)) {
            continue;
        }
        if let Some(m) = mat
            && m != Some(p.mat[k] as usize)
        {
            continue;
        }
        if let Some(b) = bbox {
            let pos = [p.x[k] as f64, p.y[k] as f64, p.z[k] as f64];
            // A small tolerance so that lattice planes on a box face are inside.
            let tol = 1e-6 * setup.spacing;
            if (0..3).any(|a| pos[a] < b[a][0] - tol || pos[a] > b[a][1] + tol) {
                continue;
            }
        }
        if kept.is_multiple_of(cfg.stride) {
            out.push(p.id[k]);
        }
        kept += 1;
    }
    out
}

/// Appends frames.
pub struct HistoryWriter {
    path: PathBuf,
    file: File,
    /// The selected particles' simulated ids (their full ids are in the file).
    ids: Vec<u32>,
    /// Store index of each of `ids` at the last frame.
    at: Vec<u32>,
    buf: Vec<u8>,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SnapshotError + '_ {
    move |source| SnapshotError::Io { path: path.to_owned(), source }
}

impl HistoryWriter {
    /// Creates `path` with the header and the full ids (`domain`) of the particles with
    /// simulated ids `ids`.
    pub fn create(path: &Path, ids: Vec<u32>, every_steps: u64, domain: &FullDomain) -> Result<Self, SnapshotError> {
        let n = ids.len() as u64;
        let fields: Vec<(&str, Dtype, u64)> = FIELDS.iter().map(|&f| (f, Dtype::F32, 4 * n)).collect();
        let info = HeaderInfo { version: HISTORY_VERSION, n, step: every_steps, ..Default::default() };
        let mut header = encode_header(MAGIC, info, &layout(&fields));
        // Frame-relative offsets: step and time first, then the fields in order.
        let mut off = 16u64;
        let n_fields = FIELDS.len();
        for k in 0..n_fields {
            let e = 48 + 40 * k + 24;
            header[e..e + 8].copy_from_slice(&off.to_le_bytes());
            off += 4 * n;
        }
        let len = header.len() - 8;
        let sum = crate::io::snapshot::fnv1a(&header[..len]);
        header[len..].copy_from_slice(&sum.to_le_bytes());
        let ids_at = align_up(header.len() as u64);
        let frames_at = align_up(ids_at + 4 * n);
        let mut bytes = header;
        bytes.resize(ids_at as usize, 0);
        let full: Vec<u32> = ids.iter().map(|&id| domain.to_full(id)).collect();
        bytes.extend_from_slice(bytemuck::cast_slice(&full));
        bytes.resize(frames_at as usize, 0);
        let mut file = File::create(path).map_err(io(path))?;
        file.write_all(&bytes).map_err(io(path))?;
        Ok(Self { path: path.to_owned(), file, ids, at: Vec::new(), buf: Vec::new() })
    }

    /// Reopens an existing history to append after its first `keep_frames` frames
    /// (dropping later ones, as when a run resumes from an earlier snapshot); its ids
    /// are full ids of `domain`.
    pub fn reopen(path: &Path, keep_frames: usize, domain: &FullDomain) -> Result<Self, SnapshotError> {
        let h = History::open(path)?;
        let bad = |problem: String| SnapshotError::Format { path: path.to_owned(), problem };
        let ids = h.ids().iter().map(|&id| domain.to_simulated(id).map_err(bad)).collect::<Result<_, _>>()?;
        let keep = keep_frames.min(h.n_frames());
        let len = h.frames_at + keep as u64 * h.frame_bytes;
        drop(h);
        let file = OpenOptions::new().write(true).open(path).map_err(io(path))?;
        file.set_len(len).map_err(io(path))?;
        let mut file = file;
        use std::io::Seek;
        file.seek(std::io::SeekFrom::End(0)).map_err(io(path))?;
        Ok(Self { path: path.to_owned(), file, ids, at: Vec::new(), buf: Vec::new() })
    }

    /// Appends the frame of `p` (any storage order) at `step`, `time_s`.
    pub fn append(&mut self, p: &Particles, step: u64, time_s: f64) -> Result<(), SnapshotError> {
        // Where each selected particle sits in the store: found again only when the
        // store was re-sorted since the last frame (a full inverse map per frame cost
        // 1 ms a step at n_imp = 1e4).
        let current = self.at.len() == self.ids.len()
            && self.ids.iter().zip(&self.at).all(|(&id, &k)| p.id.get(k as usize) == Some(&id));
        if !current {
            // Mirror ghosts (ids past the store's count of real particles) are never
            // selected; their slots are left out.
            let slot = crate::particles::slots(&p.id, p.len());
            // A selected id the store does not hold (a damaged id list) is an error here,
            // where it would index past the store.
            let n = p.len();
            self.at = self
                .ids
                .iter()
                .map(|&id| slot.get(id as usize).copied().ok_or_else(|| self.foreign_id(id, n)))
                .collect::<Result<_, _>>()?;
        }
        self.buf.clear();
        self.buf.extend_from_slice(&step.to_le_bytes());
        self.buf.extend_from_slice(&time_s.to_le_bytes());
        for f in FIELDS {
            let col: &[f32] = bytemuck::cast_slice(p.field_bytes(f).expect("history fields exist"));
            for &k in &self.at {
                self.buf.extend_from_slice(&col[k as usize].to_le_bytes());
            }
        }
        self.file.write_all(&self.buf).map_err(io(&self.path))
    }

    fn foreign_id(&self, id: u32, n: usize) -> SnapshotError {
        SnapshotError::Format { path: self.path.clone(), problem: foreign_id_problem(id, n) }
    }

    /// Flushes to the OS.
    pub fn flush(&mut self) -> Result<(), SnapshotError> {
        self.file.flush().map_err(io(&self.path))
    }
}

/// Why a selected id that names no particle of a run of `n` is refused.
fn foreign_id_problem(id: u32, n: usize) -> String {
    format!("selected id {id} is not a particle of the run ({n} particles): the id list is damaged")
}

/// A history file mapped into memory.
pub struct History {
    /// The file.
    pub path: PathBuf,
    /// Its header (`n_particles` = selected particles, `step` = steps per frame).
    pub header: Header,
    /// Offset of the first frame.
    pub frames_at: u64,
    /// Bytes per frame.
    pub frame_bytes: u64,
    ids_at: u64,
    map: Mmap,
}

impl History {
    /// Maps and validates `path`; complete frames only.
    pub fn open(path: &Path) -> Result<History, SnapshotError> {
        let map = map_file(path)?;
        let bad = |problem: String| SnapshotError::Format { path: path.to_owned(), problem };
        let header = parse_header_with(&map, MAGIC, None).map_err(bad)?;
        if header.version != HISTORY_VERSION {
            return Err(bad(format!(
                "unsupported history format version {} (this build reads {HISTORY_VERSION})",
                header.version
            )));
        }
        let n = header.n_particles;
        let mut expect = 16u64;
        for c in &header.columns {
            if c.dtype != Dtype::F32 || c.offset != expect {
                return Err(bad(format!("field '{}': frame offset {} (expected {expect})", c.name, c.offset)));
            }
            expect += c.len_bytes;
        }
        let ids_at = align_up(header.header_len as u64);
        let frames_at = align_up(ids_at + 4 * n);
        if (map.len() as u64) < frames_at {
            return Err(bad(format!("truncated before the first frame ({} of {frames_at} bytes)", map.len())));
        }
        Ok(History { path: path.to_owned(), header, frames_at, frame_bytes: expect, ids_at, map })
    }

    /// Checks that every selected id names one of the run's `n` particles (the id list
    /// carries no checksum).
    pub fn check_ids(&self, n: usize) -> Result<(), SnapshotError> {
        match self.ids().iter().find(|&&id| id as usize >= n) {
            Some(&id) => Err(SnapshotError::Format { path: self.path.clone(), problem: foreign_id_problem(id, n) }),
            None => Ok(()),
        }
    }

    /// Offset of the id list.
    pub fn ids_offset(&self) -> u64 {
        self.ids_at
    }

    /// The selected ids, zero-copy.
    pub fn ids(&self) -> &[u32] {
        let n = self.header.n_particles as usize;
        bytemuck::cast_slice(&self.map[self.ids_at as usize..self.ids_at as usize + 4 * n])
    }

    /// Complete frames in the file.
    pub fn n_frames(&self) -> usize {
        ((self.map.len() as u64 - self.frames_at) / self.frame_bytes) as usize
    }

    fn frame(&self, k: usize) -> &[u8] {
        let at = (self.frames_at + k as u64 * self.frame_bytes) as usize;
        &self.map[at..at + self.frame_bytes as usize]
    }

    /// `(step, time_s)` of frame `k`.
    pub fn frame_time(&self, k: usize) -> (u64, f64) {
        let f = self.frame(k);
        (u64::from_le_bytes(f[..8].try_into().expect("8")), f64::from_le_bytes(f[8..16].try_into().expect("8")))
    }

    /// The values of `field` in frame `k`, in id-list order, zero-copy.
    pub fn values(&self, k: usize, field: &str) -> Result<&[f32], SnapshotError> {
        let c = self.header.columns.iter().find(|c| c.name == field).ok_or_else(|| SnapshotError::Field {
            path: self.path.clone(),
            problem: format!("no field '{field}' in the history (fields: {})", FIELDS.join(", ")),
        })?;
        let f = self.frame(k);
        Ok(bytemuck::cast_slice(&f[c.offset as usize..(c.offset + c.len_bytes) as usize]))
    }

    /// Position of particle `id` in the id list.
    pub fn index_of(&self, id: u32) -> Result<usize, SnapshotError> {
        self.ids().iter().position(|&x| x == id).ok_or_else(|| SnapshotError::Field {
            path: self.path.clone(),
            problem: format!(
                "particle id {id} is not in the history selection ({} particles; `ejecta inspect` lists them with --json)",
                self.ids().len()
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_a_partial_frame_is_ignored() {
        let dir = std::env::temp_dir().join(format!("ejecta-hist-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("h.ejh");
        let n = 50;
        let mut p = Particles::zeroed(n);
        for k in 0..n {
            p.id[k] = (n - 1 - k) as u32; // reversed storage order
        }
        let ids = vec![3u32, 10, 49];
        let mut w = HistoryWriter::create(&path, ids.clone(), 2, &FullDomain::whole(n)).unwrap();
        for step in 0..5u64 {
            for k in 0..n {
                p.vz[k] = p.id[k] as f32 * 10.0 + step as f32;
            }
            w.append(&p, step * 2, step as f64 * 1e-9).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let h = History::open(&path).unwrap();
        assert_eq!(h.ids(), ids.as_slice());
        assert_eq!(h.n_frames(), 5);
        assert_eq!(h.frame_time(3), (6, 3.0 * 1e-9));
        assert_eq!(h.values(4, "vz").unwrap(), &[34.0, 104.0, 494.0]);
        assert!(h.index_of(7).is_err());
        // Cut the file in the middle of the last frame: four complete frames remain.
        let len = std::fs::metadata(&path).unwrap().len();
        let f = OpenOptions::new().write(true).open(&path).unwrap();
        f.set_len(len - h.frame_bytes / 2).unwrap();
        drop(h);
        let h = History::open(&path).unwrap();
        assert_eq!(h.n_frames(), 4);
        assert_eq!(h.values(3, "vz").unwrap(), &[33.0, 103.0, 493.0]);
        drop(h);
        // The ids must name particles of the run: checked on the file, and where a frame
        // is appended from a store that lacks one.
        let e = History::open(&path).unwrap().check_ids(2).unwrap_err().to_string();
        assert!(e.contains("selected id") && e.contains("2 particles") && e.contains("damaged"), "{e}");
        // Reopen keeping two frames, append one.
        let mut w = HistoryWriter::reopen(&path, 2, &FullDomain::whole(n)).unwrap();
        let e = w.append(&Particles::zeroed(2), 98, 0.9).unwrap_err().to_string();
        assert!(e.contains("selected id 3") && e.contains("2 particles"), "{e}");
        w.append(&p, 99, 1.0).unwrap();
        drop(w);
        let h = History::open(&path).unwrap();
        assert_eq!(h.n_frames(), 3);
        assert_eq!(h.frame_time(2), (99, 1.0));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
