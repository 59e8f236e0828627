//! Memory-mapped snapshot files (`.ejs`): zero-copy reading of particle columns.
//!
//! Layout, all little-endian:
//!
//! ```text
//! 0    magic        8 bytes  "EJECTSNP"
//! 8    version      u32      FORMAT_VERSION
//! 12   header_len   u32      bytes of the header, checksum included
//! 16   n_particles  u64
//! 24   step         u64
//! 32   time_s       f64
//! 40   n_fields     u32
//! 44   reserved     u32
//! 48   n_fields x { name [u8; 16] (NUL-padded), dtype u8 (0 f32, 1 u32, 2 u8),
//!                   components u8, pad [u8; 6], offset u64, len_bytes u64 }   (40 bytes)
//! ..   checksum     u64      FNV-1a of every header byte before it
//! ```
//!
//! Each column starts on a 4096-byte boundary and holds `n_particles` values in
//! particle **id order**, so particle `k` is at index `k` in every snapshot. A reader maps
//! the file and casts each column to a typed slice (`bytemuck`); numpy can do the same
//! with `np.memmap(path, dtype, offset=offset, shape=(n,))` from `ejecta inspect --json`.
//! Writers write to a temporary name, flush and rename, so a final name never holds a
//! partial file.

use crate::particles::{Dtype, FIELDS, FieldInfo, Particles, gather_into};
use memmap2::Mmap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Snapshot magic.
pub const MAGIC: &[u8; 8] = b"EJECTSNP";
/// Format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Column alignment.
pub const ALIGN: u64 = 4096;
const FIXED: usize = 48;
const ENTRY: usize = 40;
const NAME_LEN: usize = 16;

/// What is wrong with a snapshot or history file.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// Cannot open, stat, map or write the file.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The bytes are not a valid file of this format.
    #[error("{path}: {problem}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A field that the file does not have, or of another type.
    #[error("{path}: {problem}")]
    Field {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

/// FNV-1a, 64 bit: a cheap checksum that catches flipped header bytes.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// One column as the header describes it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Column {
    /// Field name.
    pub name: String,
    /// Element type.
    pub dtype: Dtype,
    /// Values per particle (1 for every field written today).
    pub components: u8,
    /// Byte offset in the file.
    pub offset: u64,
    /// Byte length.
    pub len_bytes: u64,
}

/// A parsed header.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// Format version.
    pub version: u32,
    /// Particles.
    pub n_particles: u64,
    /// Solver step.
    pub step: u64,
    /// Simulated time (s).
    pub time_s: f64,
    /// Columns.
    pub columns: Vec<Column>,
    /// Header bytes.
    pub header_len: u32,
}

fn dtype_code(d: Dtype) -> u8 {
    match d {
        Dtype::F32 => 0,
        Dtype::U32 => 1,
        Dtype::U8 => 2,
    }
}

fn dtype_from(code: u8) -> Option<Dtype> {
    match code {
        0 => Some(Dtype::F32),
        1 => Some(Dtype::U32),
        2 => Some(Dtype::U8),
        _ => None,
    }
}

fn align_up(x: u64) -> u64 {
    x.div_ceil(ALIGN) * ALIGN
}

/// Serializes a header for `fields` of `n` particles; returns the bytes and the columns.
pub fn encode_header(
    magic: &[u8; 8],
    n: u64,
    step: u64,
    time_s: f64,
    fields: &[(&str, Dtype, u64)],
) -> (Vec<u8>, Vec<Column>) {
    let header_len = FIXED + ENTRY * fields.len() + 8;
    let mut offset = align_up(header_len as u64);
    let mut columns = Vec::new();
    for &(name, dtype, len_bytes) in fields {
        columns.push(Column { name: name.to_string(), dtype, components: 1, offset, len_bytes });
        offset = align_up(offset + len_bytes);
    }
    let mut h = Vec::with_capacity(header_len);
    h.extend_from_slice(magic);
    h.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    h.extend_from_slice(&(header_len as u32).to_le_bytes());
    h.extend_from_slice(&n.to_le_bytes());
    h.extend_from_slice(&step.to_le_bytes());
    h.extend_from_slice(&time_s.to_le_bytes());
    h.extend_from_slice(&(fields.len() as u32).to_le_bytes());
    h.extend_from_slice(&0u32.to_le_bytes());
    for c in &columns {
        let mut name = [0u8; NAME_LEN];
        name[..c.name.len()].copy_from_slice(c.name.as_bytes());
        h.extend_from_slice(&name);
        h.push(dtype_code(c.dtype));
        h.push(c.components);
        h.extend_from_slice(&[0u8; 6]);
        h.extend_from_slice(&c.offset.to_le_bytes());
        h.extend_from_slice(&c.len_bytes.to_le_bytes());
    }
    let sum = fnv1a(&h);
    h.extend_from_slice(&sum.to_le_bytes());
    (h, columns)
}

/// Parses and checks a snapshot header against the file length. Never panics.
pub fn parse_header(bytes: &[u8], magic: &[u8; 8], file_len: u64) -> Result<Header, String> {
    parse_header_with(bytes, magic, Some(file_len))
}

/// Parses a header; with `file_len`, each column must be page-aligned and inside the
/// file (snapshots); without, offsets are relative to a frame (history files).
pub fn parse_header_with(bytes: &[u8], magic: &[u8; 8], file_len: Option<u64>) -> Result<Header, String> {
    if bytes.is_empty() {
        return Err("empty file".into());
    }
    if bytes.len() < FIXED + 8 {
        return Err(format!("truncated header ({} bytes, need at least {})", bytes.len(), FIXED + 8));
    }
    if &bytes[..8] != magic {
        return Err(format!(
            "bad magic {:?} (expected {:?}: not an ejecta file of this kind)",
            String::from_utf8_lossy(&bytes[..8]),
            String::from_utf8_lossy(magic)
        ));
    }
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
    let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().expect("8 bytes"));
    let version = u32_at(8);
    if version != FORMAT_VERSION {
        return Err(format!("unsupported format version {version} (this build reads {FORMAT_VERSION})"));
    }
    let header_len = u32_at(12) as usize;
    let n_fields = u32_at(40) as usize;
    if n_fields > 4096 || header_len != FIXED + ENTRY * n_fields + 8 {
        return Err(format!("inconsistent header length {header_len} for {n_fields} fields"));
    }
    if bytes.len() < header_len {
        return Err(format!("truncated header ({} of {header_len} bytes)", bytes.len()));
    }
    let sum = u64_at(header_len - 8);
    if fnv1a(&bytes[..header_len - 8]) != sum {
        return Err("header checksum mismatch (corrupted header)".into());
    }
    let n_particles = u64_at(16);
    let mut columns = Vec::with_capacity(n_fields);
    for k in 0..n_fields {
        let e = FIXED + ENTRY * k;
        let raw = &bytes[e..e + NAME_LEN];
        let end = raw.iter().position(|&b| b == 0).unwrap_or(NAME_LEN);
        let name = std::str::from_utf8(&raw[..end]).map_err(|_| format!("field {k}: name is not UTF-8"))?;
        let dtype = dtype_from(bytes[e + NAME_LEN])
            .ok_or_else(|| format!("field '{name}': unknown dtype code {}", bytes[e + NAME_LEN]))?;
        let components = bytes[e + NAME_LEN + 1];
        let offset = u64_at(e + 24);
        let len_bytes = u64_at(e + 32);
        let want = n_particles
            .checked_mul(dtype.size() as u64 * components as u64)
            .ok_or_else(|| format!("field '{name}': size overflows"))?;
        if len_bytes != want {
            return Err(format!("field '{name}': {len_bytes} bytes, expected {want} for {n_particles} particles"));
        }
        if let Some(file_len) = file_len {
            if !offset.is_multiple_of(ALIGN) || offset < header_len as u64 {
                return Err(format!(
                    "field '{name}': offset {offset} is not a {ALIGN}-aligned position after the header"
                ));
            }
            match offset.checked_add(len_bytes) {
                Some(end) if end <= file_len => {}
                _ => {
                    return Err(format!(
                        "field '{name}': column at {offset}+{len_bytes} runs past the end of the file ({file_len} bytes; truncated?)"
                    ));
                }
            }
        }
        columns.push(Column { name: name.to_string(), dtype, components, offset, len_bytes });
    }
    Ok(Header {
        version,
        n_particles,
        step: u64_at(24),
        time_s: f64::from_le_bytes(bytes[32..40].try_into().expect("8 bytes")),
        columns,
        header_len: header_len as u32,
    })
}

/// Maps a file read-only, with errors that name it.
pub fn map_file(path: &Path) -> Result<Mmap, SnapshotError> {
    let io = |source| SnapshotError::Io { path: path.to_owned(), source };
    let meta = std::fs::metadata(path).map_err(io)?;
    if meta.is_dir() {
        return Err(SnapshotError::Format {
            path: path.to_owned(),
            problem: "is a directory, not a snapshot file".into(),
        });
    }
    let file = File::open(path).map_err(io)?;
    if meta.len() == 0 {
        return Err(SnapshotError::Format { path: path.to_owned(), problem: "empty file".into() });
    }
    // SAFETY: the map is read-only and private to this process; ejecta never modifies a
    // file under its final name (writers rename complete files into place), so the
    // mapped bytes do not change while the map lives.
    unsafe { Mmap::map(&file) }.map_err(io)
}

/// A snapshot mapped into memory.
pub struct Snapshot {
    /// The file.
    pub path: PathBuf,
    /// Its header.
    pub header: Header,
    map: Mmap,
}

impl Snapshot {
    /// Maps and validates `path`.
    pub fn open(path: &Path) -> Result<Snapshot, SnapshotError> {
        let map = map_file(path)?;
        let header = parse_header(&map, MAGIC, map.len() as u64)
            .map_err(|problem| SnapshotError::Format { path: path.to_owned(), problem })?;
        Ok(Snapshot { path: path.to_owned(), header, map })
    }

    /// The mapped bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    /// The column called `name`.
    pub fn column(&self, name: &str) -> Result<&Column, SnapshotError> {
        self.header.columns.iter().find(|c| c.name == name).ok_or_else(|| SnapshotError::Field {
            path: self.path.clone(),
            problem: format!(
                "no field '{name}' (fields: {})",
                self.header.columns.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
            ),
        })
    }

    fn typed<T: bytemuck::Pod>(&self, name: &str, want: Dtype) -> Result<&[T], SnapshotError> {
        let c = self.column(name)?;
        if c.dtype != want {
            return Err(SnapshotError::Field {
                path: self.path.clone(),
                problem: format!("field '{name}' is {}, not {}", c.dtype.name(), want.name()),
            });
        }
        let raw = &self.map[c.offset as usize..(c.offset + c.len_bytes) as usize];
        bytemuck::try_cast_slice(raw)
            .map_err(|e| SnapshotError::Field { path: self.path.clone(), problem: format!("field '{name}': {e}") })
    }

    /// A `f32` column, zero-copy (a slice into the map).
    pub fn f32(&self, name: &str) -> Result<&[f32], SnapshotError> {
        self.typed(name, Dtype::F32)
    }

    /// A `u32` column, zero-copy.
    pub fn u32(&self, name: &str) -> Result<&[u32], SnapshotError> {
        self.typed(name, Dtype::U32)
    }

    /// A `u8` column, zero-copy.
    pub fn u8(&self, name: &str) -> Result<&[u8], SnapshotError> {
        self.typed(name, Dtype::U8)
    }

    /// Value `k` of any column as `f64`.
    pub fn value(&self, name: &str, k: usize) -> Result<f64, SnapshotError> {
        let c = self.column(name)?;
        Ok(match c.dtype {
            Dtype::F32 => self.f32(name)?[k] as f64,
            Dtype::U32 => self.u32(name)?[k] as f64,
            Dtype::U8 => self.u8(name)?[k] as f64,
        })
    }

    /// Reads every snapshot field back into a particle store (id order).
    pub fn to_particles(&self) -> Result<Particles, SnapshotError> {
        let n = self.header.n_particles as usize;
        let mut p = Particles::zeroed(n);
        for f in FIELDS.iter().filter(|f| f.in_snapshot) {
            let c = self.column(f.name)?;
            let src = &self.map[c.offset as usize..(c.offset + c.len_bytes) as usize];
            p.field_bytes_mut(f.name).expect("field table names a field").copy_from_slice(src);
        }
        Ok(p)
    }
}

/// The snapshot fields, in table order.
pub fn snapshot_fields() -> impl Iterator<Item = &'static FieldInfo> {
    FIELDS.iter().filter(|f| f.in_snapshot)
}

/// Writes `p` (any order) as a snapshot of every field in id order at `path`, through
/// `path.tmp`.
pub fn write(path: &Path, p: &Particles, step: u64, time_s: f64) -> Result<(), SnapshotError> {
    write_deferred(path, p, step, time_s, None)?.finish()
}

/// A snapshot whose bytes are written (to `path.tmp`) while another thread waits for
/// them to reach the disk and then renames the file into place: a run goes on with its
/// next steps meanwhile. The wait is about half of a snapshot's time at n_imp = 1e4
/// (79 of 164 ms for 54 MB), time the run's two cores would otherwise idle.
/// [`PendingSnapshot::finish`] waits for the rename and reports its error; dropping the
/// handle waits too, so a run that stops on an error still leaves its last snapshot
/// complete.
#[must_use = "the snapshot is complete only once finished"]
pub struct PendingSnapshot(Option<std::thread::JoinHandle<Result<(), SnapshotError>>>);

impl PendingSnapshot {
    /// Waits until the snapshot is on disk under its final name.
    pub fn finish(mut self) -> Result<(), SnapshotError> {
        self.wait()
    }

    fn wait(&mut self) -> Result<(), SnapshotError> {
        self.0.take().map_or(Ok(()), |h| h.join().expect("the snapshot sync thread does not panic"))
    }
}

impl Drop for PendingSnapshot {
    fn drop(&mut self) {
        // An error here is the caller's to see only through `finish`; the file then
        // stays under its temporary name, and the earlier snapshots are untouched.
        let _ = self.wait();
    }
}

/// [`write`] of the snapshot fields named in `only` (all without), up to the disk sync
/// and rename, which a [`PendingSnapshot`] completes.
pub fn write_deferred(
    path: &Path,
    p: &Particles,
    step: u64,
    time_s: f64,
    only: Option<&[String]>,
) -> Result<PendingSnapshot, SnapshotError> {
    let n = p.len();
    let io = |source| SnapshotError::Io { path: path.to_owned(), source };
    // where[id] = storage index
    let mut slot = vec![0u32; n];
    for (k, &id) in p.id.iter().enumerate() {
        slot[id as usize] = k as u32;
    }
    let fields: Vec<(&str, Dtype, u64)> = snapshot_fields()
        .filter(|f| only.is_none_or(|names| names.iter().any(|x| x == f.name)))
        .map(|f| (f.name, f.dtype, (n * f.dtype.size()) as u64))
        .collect();
    let (header, columns) = encode_header(MAGIC, n as u64, step, time_s, &fields);
    let tmp = path.with_extension("ejs.tmp");
    let file = File::create(&tmp).map_err(io)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
    w.write_all(&header).map_err(io)?;
    let mut at = header.len() as u64;
    // One buffer of n words; a column of bytes uses its first n bytes.
    let mut buf = vec![0u32; n];
    for c in &columns {
        w.write_all(&vec![0u8; (c.offset - at) as usize]).map_err(io)?;
        let src = p.field_bytes(&c.name).expect("snapshot fields exist");
        // In id order: a parallel gather through `slot`.
        let bytes: &[u8] = match c.dtype {
            Dtype::F32 | Dtype::U32 => {
                bytemuck::cast_slice(gather_into::<u32>(bytemuck::cast_slice(src), &slot, &mut buf))
            }
            Dtype::U8 => gather_into(src, &slot, &mut buf),
        };
        w.write_all(bytes).map_err(io)?;
        at = c.offset + c.len_bytes;
    }
    let file = w.into_inner().map_err(|e| io(e.into_error()))?;
    let path = path.to_owned();
    Ok(PendingSnapshot(Some(std::thread::spawn(move || {
        let io = |source| SnapshotError::Io { path: path.clone(), source };
        file.sync_all().map_err(io)?;
        std::fs::rename(&tmp, &path).map_err(io)
    }))))
}

/// The snapshots of `run` that open, `(index, snapshot)` in index order, and those that
/// do not, `(path, why)`: one damaged file does not hide the others.
#[allow(clippy::type_complexity)]
pub fn open_all(run: &Path) -> Result<(Vec<(usize, Snapshot)>, Vec<(PathBuf, String)>), SnapshotError> {
    let (mut good, mut damaged) = (Vec::new(), Vec::new());
    for (k, path) in list_snapshots(run)? {
        match Snapshot::open(&path) {
            Ok(s) => good.push((k, s)),
            Err(e) => damaged.push((path, e.to_string())),
        }
    }
    Ok((good, damaged))
}

/// `no snapshot at t = T us` with the times there are and the files that are damaged.
pub fn no_snapshot_at(t_us: f64, times_us: &[f64], damaged: &[(PathBuf, String)]) -> String {
    let list: Vec<String> = times_us.iter().map(|t| format!("{t:.3}")).collect();
    let mut msg = format!("no snapshot at t = {t_us} us (times: {})", list.join(", "));
    for (_, why) in damaged {
        msg.push_str(&format!("; damaged: {why}"));
    }
    msg
}

/// Snapshot file name of output index `k`.
pub fn snapshot_name(k: usize) -> String {
    format!("snap_{k:05}.ejs")
}

/// The complete snapshots of a run directory, sorted by index: `(index, path)`.
/// Temporary files of an interrupted write are ignored.
pub fn list_snapshots(run: &Path) -> Result<Vec<(usize, PathBuf)>, SnapshotError> {
    let dir = run.join("snapshots");
    let rd = std::fs::read_dir(&dir).map_err(|source| SnapshotError::Io { path: dir.clone(), source })?;
    let mut out = Vec::new();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if let Some(k) = name.strip_prefix("snap_").and_then(|s| s.strip_suffix(".ejs")).and_then(|s| s.parse().ok()) {
            out.push((k, e.path()));
        }
    }
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(n: usize) -> Particles {
        let mut p = Particles::zeroed(n);
        for k in 0..n {
            // Stored out of id order, as after a Morton sort.
            let id = (k * 7919) % n;
            p.id[k] = id as u32;
            p.x[k] = id as f32 * 0.5;
            p.vz[k] = -(id as f32);
            p.p_peak[k] = 1e9 + id as f32;
            p.mat[k] = (id % 3) as u8;
        }
        p
    }

    /// A deferred snapshot is complete once its handle is dropped (as when a run stops
    /// on an error), and a failed rename is reported by `finish`, leaving what held
    /// the final name as it was.
    #[test]
    fn deferred_snapshots_complete_or_report() {
        let dir = std::env::temp_dir().join(format!("ejecta-snap-deferred-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (path, p) = (dir.join("a.ejs"), sample(500));
        drop(write_deferred(&path, &p, 3, 1e-6, None).unwrap());
        assert!(!dir.join("a.ejs.tmp").exists());
        assert_eq!(Snapshot::open(&path).unwrap().header.n_particles, 500);
        // A non-empty directory under the final name: the rename must fail.
        let blocked = dir.join("b.ejs");
        std::fs::create_dir_all(blocked.join("keep")).unwrap();
        let err = write_deferred(&blocked, &p, 4, 2e-6, None).unwrap().finish().unwrap_err();
        assert!(err.to_string().contains("b.ejs"), "{err}");
        assert!(blocked.join("keep").is_dir());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn round_trip_every_field_in_id_order() {
        let dir = std::env::temp_dir().join(format!("ejecta-snap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.ejs");
        let n = 1000;
        let p = sample(n);
        write(&path, &p, 42, 1.5e-6).unwrap();
        assert!(!dir.join("s.ejs.tmp").exists());
        let s = Snapshot::open(&path).unwrap();
        assert_eq!((s.header.n_particles, s.header.step, s.header.time_s), (n as u64, 42, 1.5e-6));
        let ids = s.u32("id").unwrap();
        assert_eq!(ids, (0..n as u32).collect::<Vec<_>>().as_slice());
        let back = s.to_particles().unwrap();
        for f in snapshot_fields() {
            // Every column equals the store's field gathered into id order.
            let col = &s.bytes()[s.column(f.name).unwrap().offset as usize..][..n * f.dtype.size()];
            let src = p.field_bytes(f.name).unwrap();
            let sz = f.dtype.size();
            for k in 0..n {
                let id = p.id[k] as usize;
                assert_eq!(&col[id * sz..(id + 1) * sz], &src[k * sz..(k + 1) * sz], "field {}", f.name);
            }
            assert_eq!(back.field_bytes(f.name).unwrap(), col);
        }
        // Zero copy: the slice points into the mapping.
        let x = s.f32("x").unwrap();
        let map = s.bytes().as_ptr_range();
        assert!(map.contains(&(x.as_ptr() as *const u8)));
        assert!((x.as_ptr() as usize).is_multiple_of(ALIGN as usize), "columns are page-aligned");
        assert!(s.f32("id").is_err() && s.f32("nope").is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]
        /// The header parser never panics on arbitrary bytes, and rejects any single
        /// flipped header byte of a valid file.
        #[test]
        fn parser_never_panics(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..600), len in 0u64..1 << 40) {
            let _ = parse_header(&bytes, MAGIC, len);
        }

        #[test]
        fn any_flipped_header_byte_is_caught(pos in 0usize..(FIXED + ENTRY * 3 + 8), bit in 0u8..8) {
            let fields = [("x", Dtype::F32, 40u64), ("id", Dtype::U32, 40), ("mat", Dtype::U8, 10)];
            let (mut h, _) = encode_header(MAGIC, 10, 1, 0.0, &fields);
            assert!(parse_header(&h, MAGIC, 1 << 20).is_ok());
            h[pos] ^= 1 << bit;
            assert!(parse_header(&h, MAGIC, 1 << 20).is_err());
        }
    }
}
