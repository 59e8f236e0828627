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
//! 44   planes       u32      mirror planes of the run that wrote it: bit 0 x = 0, bit 1
//!                            y = 0 (0: none; the rows are the full domain either way)
//! 48   n_fields x { name [u8; 16] (NUL-padded), dtype u8 (0 f32, 1 u32, 2 u8),
//!                   components u8, pad [u8; 2], crc32 u32, offset u64, len_bytes u64 }
//!                   (40 bytes; crc32 is the CRC-32 of the column's bytes, version 2 on)
//! ..   checksum     u64      FNV-1a of every header byte before it
//! ```
//!
//! Version 1 files (no column checksums) stay readable; their columns are not verified.
//!
//! Each column starts on a 4096-byte boundary and holds `n_particles` values in
//! particle **id order**, so particle `k` is at index `k` in every snapshot. A reader maps
//! the file and casts each column to a typed slice (`bytemuck`); numpy can do the same
//! with `np.memmap(path, dtype, offset=offset, shape=(n,))` from `ejecta inspect --json`.
//! Writers write to a temporary name, flush and rename, so a final name never holds a
//! partial file; a write that fails removes its temporary file.

use crate::io::full_domain::{FullDomain, Rows};
use crate::particles::{Dtype, FIELDS, FieldInfo, Particles, gather_into};
use memmap2::Mmap;
use rayon::prelude::*;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// Snapshot magic.
pub const MAGIC: &[u8; 8] = b"EJECTSNP";
/// Format version this build writes; it reads this one and version 1 (the same layout
/// without column checksums).
pub const FORMAT_VERSION: u32 = 2;
/// The first version whose header entries carry a CRC-32 of their column.
const CHECKSUMMED_FROM: u32 = 2;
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

/// CRC-32 (IEEE 802.3, the polynomial of zlib and PNG) of `bytes`; `crc32fast` uses
/// the CPU's carry-less multiply where there is one.
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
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
    /// CRC-32 (IEEE, as zlib's `crc32`) of the column's bytes; `None` in files of
    /// version 1 and in history headers, whose offsets are frame-relative.
    pub crc32: Option<u32>,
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
    /// The mirror planes of the run that wrote the file (bit 0 x = 0, bit 1 y = 0); its
    /// rows hold the full domain (`io::full_domain`).
    pub planes: u8,
}

impl Header {
    /// What the header holds besides its columns, to encode it again.
    pub fn info(&self) -> HeaderInfo {
        let Header { version, n_particles: n, step, time_s, planes, .. } = *self;
        HeaderInfo { version, n, step, time_s, planes }
    }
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

/// Lays out `fields` of `n` particles after a header: each column on a page boundary,
/// without checksums.
pub fn layout(fields: &[(&str, Dtype, u64)]) -> Vec<Column> {
    let mut offset = align_up(header_size(fields.len()) as u64);
    let mut columns = Vec::new();
    for &(name, dtype, len_bytes) in fields {
        columns.push(Column { name: name.to_string(), dtype, components: 1, offset, len_bytes, crc32: None });
        offset = align_up(offset + len_bytes);
    }
    columns
}

fn header_size(n_fields: usize) -> usize {
    FIXED + ENTRY * n_fields + 8
}

/// What a header holds besides its columns.
#[derive(Clone, Copy, Debug, Default)]
pub struct HeaderInfo {
    /// Format version.
    pub version: u32,
    /// Particles (rows).
    pub n: u64,
    /// Solver step (a history: steps between frames).
    pub step: u64,
    /// Simulated time (s).
    pub time_s: f64,
    /// Mirror planes of the run that wrote it.
    pub planes: u8,
}

/// Serializes a header `info` for `columns` (a column without a checksum writes 0
/// there).
pub fn encode_header(magic: &[u8; 8], info: HeaderInfo, columns: &[Column]) -> Vec<u8> {
    let HeaderInfo { version, n, step, time_s, planes } = info;
    let header_len = header_size(columns.len());
    let mut h = Vec::with_capacity(header_len);
    h.extend_from_slice(magic);
    h.extend_from_slice(&version.to_le_bytes());
    h.extend_from_slice(&(header_len as u32).to_le_bytes());
    h.extend_from_slice(&n.to_le_bytes());
    h.extend_from_slice(&step.to_le_bytes());
    h.extend_from_slice(&time_s.to_le_bytes());
    h.extend_from_slice(&(columns.len() as u32).to_le_bytes());
    h.extend_from_slice(&(planes as u32).to_le_bytes());
    for c in columns {
        let mut name = [0u8; NAME_LEN];
        name[..c.name.len()].copy_from_slice(c.name.as_bytes());
        h.extend_from_slice(&name);
        h.push(dtype_code(c.dtype));
        h.push(c.components);
        h.extend_from_slice(&[0u8; 2]);
        h.extend_from_slice(&c.crc32.unwrap_or(0).to_le_bytes());
        h.extend_from_slice(&c.offset.to_le_bytes());
        h.extend_from_slice(&c.len_bytes.to_le_bytes());
    }
    let sum = fnv1a(&h);
    h.extend_from_slice(&sum.to_le_bytes());
    h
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
    if version == 0 || version > FORMAT_VERSION {
        return Err(format!("unsupported format version {version} (this build reads 1 to {FORMAT_VERSION})"));
    }
    let header_len = u32_at(12) as usize;
    let n_fields = u32_at(40) as usize;
    if n_fields > 4096 || header_len != header_size(n_fields) {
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
    let planes = u32_at(44);
    if planes > 3 {
        return Err(format!("unknown mirror planes {planes} (bit 0 is x = 0, bit 1 y = 0)"));
    }
    let mut columns = Vec::with_capacity(n_fields);
    for k in 0..n_fields {
        let e = FIXED + ENTRY * k;
        let raw = &bytes[e..e + NAME_LEN];
        let end = raw.iter().position(|&b| b == 0).unwrap_or(NAME_LEN);
        let name = std::str::from_utf8(&raw[..end]).map_err(|_| format!("field {k}: name is not UTF-8"))?;
        let dtype = dtype_from(bytes[e + NAME_LEN])
            .ok_or_else(|| format!("field '{name}': unknown dtype code {}", bytes[e + NAME_LEN]))?;
        let components = bytes[e + NAME_LEN + 1];
        let crc32 = (version >= CHECKSUMMED_FROM).then(|| u32_at(e + 20));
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
        columns.push(Column { name: name.to_string(), dtype, components, offset, len_bytes, crc32 });
    }
    Ok(Header {
        version,
        n_particles,
        step: u64_at(24),
        time_s: f64::from_le_bytes(bytes[32..40].try_into().expect("8 bytes")),
        columns,
        header_len: header_len as u32,
        planes: planes as u8,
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
    /// Per column: whether its checksum has been compared yet (and matched).
    verified: Vec<std::sync::OnceLock<Result<(), String>>>,
}

/// What `verify` found for one column.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ColumnCheck {
    /// The CRC-32 of the bytes matches the header's.
    Good,
    /// A file of format version 1: no checksum to compare.
    Unchecked,
    /// The bytes differ from what was written.
    Damaged(String),
}

impl Snapshot {
    /// Maps and validates `path`.
    pub fn open(path: &Path) -> Result<Snapshot, SnapshotError> {
        let map = map_file(path)?;
        let header = parse_header(&map, MAGIC, map.len() as u64)
            .map_err(|problem| SnapshotError::Format { path: path.to_owned(), problem })?;
        let verified = header.columns.iter().map(|_| std::sync::OnceLock::new()).collect();
        Ok(Snapshot { path: path.to_owned(), header, map, verified })
    }

    fn raw(&self, c: &Column) -> &[u8] {
        &self.map[c.offset as usize..(c.offset + c.len_bytes) as usize]
    }

    /// The bytes of column `k` once its checksum is found to match (computed on the
    /// first call only).
    fn checked(&self, k: usize) -> Result<&[u8], SnapshotError> {
        let c = &self.header.columns[k];
        let raw = self.raw(c);
        let outcome = self.verified[k].get_or_init(|| match c.crc32 {
            Some(want) if crc32(raw) != want => Err(format!(
                "field '{}': the data do not match their checksum (the file is damaged; `ejecta inspect --verify` checks every column)",
                c.name
            )),
            _ => Ok(()),
        });
        outcome.clone().map(|()| raw).map_err(|problem| SnapshotError::Format { path: self.path.clone(), problem })
    }

    /// Every column compared with its checksum.
    pub fn verify(&self) -> Vec<(&str, ColumnCheck)> {
        let check = |k: usize| match (self.header.columns[k].crc32, self.checked(k)) {
            (None, _) => ColumnCheck::Unchecked,
            (Some(_), Ok(_)) => ColumnCheck::Good,
            (Some(_), Err(e)) => ColumnCheck::Damaged(e.to_string()),
        };
        (0..self.header.columns.len()).map(|k| (self.header.columns[k].name.as_str(), check(k))).collect()
    }

    /// The mapped bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    /// The column called `name`.
    pub fn column(&self, name: &str) -> Result<&Column, SnapshotError> {
        Ok(&self.header.columns[self.index(name)?])
    }

    fn index(&self, name: &str) -> Result<usize, SnapshotError> {
        self.header.columns.iter().position(|c| c.name == name).ok_or_else(|| SnapshotError::Field {
            path: self.path.clone(),
            problem: format!(
                "no field '{name}' (fields: {})",
                self.header.columns.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
            ),
        })
    }

    /// Column `name` as `T`s; with `verify`, only once its checksum matches.
    fn typed<T: bytemuck::Pod>(&self, name: &str, want: Dtype, verify: bool) -> Result<&[T], SnapshotError> {
        let k = self.index(name)?;
        let c = &self.header.columns[k];
        if c.dtype != want {
            return Err(SnapshotError::Field {
                path: self.path.clone(),
                problem: format!("field '{name}' is {}, not {}", c.dtype.name(), want.name()),
            });
        }
        let raw = if verify { self.checked(k)? } else { self.raw(c) };
        bytemuck::try_cast_slice(raw)
            .map_err(|e| SnapshotError::Field { path: self.path.clone(), problem: format!("field '{name}': {e}") })
    }

    /// A `f32` column, zero-copy (a slice into the map), once its checksum matches: the
    /// first call reads the whole column.
    pub fn f32(&self, name: &str) -> Result<&[f32], SnapshotError> {
        self.typed(name, Dtype::F32, true)
    }

    /// A `u32` column, zero-copy, checked as [`Snapshot::f32`].
    pub fn u32(&self, name: &str) -> Result<&[u32], SnapshotError> {
        self.typed(name, Dtype::U32, true)
    }

    /// A `u8` column, zero-copy, checked as [`Snapshot::f32`].
    pub fn u8(&self, name: &str) -> Result<&[u8], SnapshotError> {
        self.typed(name, Dtype::U8, true)
    }

    /// Column `name` of type `dtype` for point reads: a read touches only its page, so
    /// the column is not verified (`inspect --ids` and `track` on a large run read a
    /// few values from many columns; `inspect --verify` checks them all).
    pub fn points<T: bytemuck::Pod>(&self, name: &str, dtype: Dtype) -> Result<&[T], SnapshotError> {
        self.typed(name, dtype, false)
    }

    /// Checks column `name` against its checksum (once; later calls are free).
    pub fn check(&self, name: &str) -> Result<(), SnapshotError> {
        self.checked(self.index(name)?).map(|_| ())
    }

    /// Reads every snapshot field back into a particle store (id order).
    pub fn to_particles(&self) -> Result<Particles, SnapshotError> {
        let all = 0..self.header.n_particles as usize;
        self.to_particles_rows(std::slice::from_ref(&all))
    }

    /// Reads the rows `rows` (ranges within the file's rows, in this order) of every
    /// snapshot field into a particle store: a resume of a run with mirror planes reads
    /// its simulated rows only and never holds the full domain's copy.
    pub fn to_particles_rows(&self, rows: &[std::ops::Range<usize>]) -> Result<Particles, SnapshotError> {
        let n_file = self.header.n_particles as usize;
        assert!(rows.iter().all(|r| r.start <= r.end && r.end <= n_file), "rows within the file's {n_file}");
        let mut p = Particles::zeroed(rows.iter().map(|r| r.len()).sum());
        for f in FIELDS.iter().filter(|f| f.in_snapshot) {
            let k = self.index(f.name)?;
            let src = self.checked(k)?;
            let size = f.dtype.size();
            let mut dst = p.field_bytes_mut(f.name).expect("field table names a field");
            for r in rows {
                let (head, rest) = dst.split_at_mut(r.len() * size);
                head.copy_from_slice(&src[r.start * size..r.end * size]);
                dst = rest;
            }
            self.release(&self.header.columns[k]);
        }
        Ok(p)
    }

    /// Lets the kernel drop this process's mapped pages of column `c`, which a later
    /// read maps again from the file: a whole-state read then holds one column's pages
    /// beside its copy, not the file's (the n_imp = 1e6 resume's peak: 8.1 GiB with the
    /// 5.1 GB file's pages, the run 4.2 GiB). Only an optimisation: a failure is ignored.
    fn release(&self, c: &Column) {
        #[cfg(unix)]
        // SAFETY: the map is a read-only view of a file that does not change while it is
        // mapped (see `map_file`), so a dropped page comes back with the same bytes; no
        // reference into the map is invalidated.
        let _ = unsafe {
            self.map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, c.offset as usize, c.len_bytes as usize)
        };
    }
}

/// The snapshot fields, in table order.
pub fn snapshot_fields() -> impl Iterator<Item = &'static FieldInfo> {
    FIELDS.iter().filter(|f| f.in_snapshot)
}

/// Writes `p` (any order, no mirror planes) as a snapshot of every field in id order at
/// `path`, through `path.tmp`.
pub fn write(path: &Path, p: &Particles, step: u64, time_s: f64) -> Result<(), SnapshotError> {
    write_deferred(path, p, &FullDomain::whole(p.len()), step, time_s, None)?.finish()
}

/// A snapshot whose bytes are written (to `path.tmp`) while another thread waits for
/// them to reach the disk and then renames the file into place: a run goes on with its
/// next steps meanwhile. The sync is about two thirds of a snapshot's time at
/// n_imp = 1e4 (60-79 of 95-110 ms for 52 MB, Zen 3), time the run's two cores would
/// otherwise idle.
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

/// Particles a snapshot's writer gathers, checksums and writes as one piece (256 KiB
/// of a 4-byte column): the pieces of a column go out in parallel, each thread with
/// one buffer of this size.
const WRITE_CHUNK: usize = 1 << 16;

/// [`write`] of the full domain of `p` (its simulated particles, ids `0..n`, and the
/// images of the mirror planes of `domain`; the store's ghosts are left out) and the
/// snapshot fields named in `only` (all without), up to the disk sync and rename,
/// which a [`PendingSnapshot`] completes.
pub fn write_deferred(
    path: &Path,
    p: &Particles,
    domain: &FullDomain,
    step: u64,
    time_s: f64,
    only: Option<&[String]>,
) -> Result<PendingSnapshot, SnapshotError> {
    let io = |source| SnapshotError::Io { path: path.to_owned(), source };
    let rows = domain.rows(p);
    let n = rows.index.len();
    let fields: Vec<(&str, Dtype, u64)> = snapshot_fields()
        .filter(|f| only.is_none_or(|names| names.iter().any(|x| x == f.name)))
        .map(|f| (f.name, f.dtype, (n * f.dtype.size()) as u64))
        .collect();
    let mut columns = layout(&fields);
    let info = HeaderInfo { version: FORMAT_VERSION, n: n as u64, step, time_s, planes: domain.planes().0 };
    let tmp = path.with_extension("ejs.tmp");
    let file = File::create(&tmp).map_err(io)?;
    if let Err(e) = write_file(&file, &mut columns, info, p, &rows) {
        // A partial file is of no use to anyone; on a full disk it holds the space a
        // user needs to recover.
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    let path = path.to_owned();
    Ok(PendingSnapshot(Some(std::thread::spawn(move || {
        let io = |source| SnapshotError::Io { path: path.clone(), source };
        file.sync_all().map_err(io)?;
        std::fs::rename(&tmp, &path).map_err(io)
    }))))
}

/// Writes `columns` of the rows `rows` of `p` into `file`, each at its offset, then the
/// header with the columns' checksums; the gaps between columns read as zeros.
fn write_file(
    file: &File,
    columns: &mut [Column],
    info: HeaderInfo,
    p: &Particles,
    rows: &Rows,
) -> std::io::Result<()> {
    for c in columns.iter_mut() {
        let src = p.field_bytes(&c.name).expect("snapshot fields exist");
        c.crc32 = Some(write_column(file, c, src, rows)?);
    }
    // Empty columns past the last written byte still lie within the file.
    let end = columns.iter().map(|c| c.offset + c.len_bytes).max().unwrap_or(0);
    file.set_len(end)?;
    file.write_all_at(&encode_header(MAGIC, info, columns), 0)
}

/// Writes column `c` of the rows `rows` from the store's bytes `src` into `file` at the
/// column's offset, a [`WRITE_CHUNK`] of rows a piece, the pieces in parallel; returns
/// the CRC-32 of the column (the pieces' checksums combined in row order).
fn write_column(file: &File, c: &Column, src: &[u8], rows: &Rows) -> std::io::Result<u32> {
    let size = c.dtype.size();
    let pieces: Vec<std::io::Result<crc32fast::Hasher>> = rows
        .index
        .par_chunks(WRITE_CHUNK)
        .enumerate()
        .map_init(Vec::new, |buf, (k, chunk)| {
            let at = k * WRITE_CHUNK;
            // In row order: a gather through the rows' store indices; the id of a row
            // is its index, an image's values its source's mirrored.
            let bytes: &[u8] = match c.dtype {
                Dtype::U32 if c.name == "id" => {
                    buf.clear();
                    buf.extend(at as u32..(at + chunk.len()) as u32);
                    bytemuck::cast_slice(buf)
                }
                Dtype::F32 => {
                    let v = gather_into::<f32>(bytemuck::cast_slice(src), chunk, buf);
                    rows.mirror(&c.name, at, v);
                    bytemuck::cast_slice(v)
                }
                Dtype::U32 => bytemuck::cast_slice(gather_into::<u32>(bytemuck::cast_slice(src), chunk, buf)),
                Dtype::U8 => gather_into(src, chunk, buf),
            };
            file.write_all_at(bytes, c.offset + (at * size) as u64)?;
            let mut crc = crc32fast::Hasher::new();
            crc.update(bytes);
            Ok(crc)
        })
        .collect();
    let mut crc = crc32fast::Hasher::new();
    for piece in pieces {
        crc.combine(&piece?);
    }
    Ok(crc.finalize())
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
        let whole = FullDomain::whole(p.len());
        drop(write_deferred(&path, &p, &whole, 3, 1e-6, None).unwrap());
        assert!(!dir.join("a.ejs.tmp").exists());
        // A full disk: the temporary name leads to /dev/full, whose writes fail with
        // ENOSPC. The error names the snapshot, the partial file is gone, the earlier
        // snapshot is untouched.
        let full = dir.join("f.ejs");
        std::os::unix::fs::symlink("/dev/full", dir.join("f.ejs.tmp")).unwrap();
        let err = write_deferred(&full, &p, &whole, 5, 3e-6, None).err().expect("a write to a full disk fails");
        assert!(err.to_string().contains("f.ejs"), "{err}");
        assert!(std::fs::symlink_metadata(dir.join("f.ejs.tmp")).is_err() && !full.exists());
        assert_eq!(Snapshot::open(&path).unwrap().header.n_particles, 500);
        // A non-empty directory under the final name: the rename must fail.
        let blocked = dir.join("b.ejs");
        std::fs::create_dir_all(blocked.join("keep")).unwrap();
        let err = write_deferred(&blocked, &p, &whole, 4, 2e-6, None).unwrap().finish().unwrap_err();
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

    /// A flipped data byte is caught by every reader of its column and by `verify`, and
    /// by no reader of another column; a point read does not verify. A file of version
    /// 1 (no checksums) reads, unchecked.
    #[test]
    fn damaged_columns_are_refused() {
        let dir = std::env::temp_dir().join(format!("ejecta-snap-crc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.ejs");
        write(&path, &sample(300), 1, 0.0).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        let p_col = Snapshot::open(&path).unwrap().column("p").unwrap().clone();
        bytes[p_col.offset as usize + 17] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        let s = Snapshot::open(&path).unwrap();
        let err = s.f32("p").unwrap_err().to_string();
        assert!(err.contains("field 'p'") && err.contains("checksum"), "{err}");
        assert!(s.to_particles().unwrap_err().to_string().contains("field 'p'"));
        assert!(s.f32("x").is_ok() && s.points::<f32>("p", Dtype::F32).is_ok());
        let report = s.verify();
        assert_eq!(report.iter().filter(|(_, c)| matches!(c, ColumnCheck::Damaged(_))).count(), 1);
        assert!(report.iter().all(|(name, c)| (*name == "p") != (*c == ColumnCheck::Good)));
        // The same file written as version 1: zero checksums, a new header checksum.
        let mut cols = s.header.columns.clone();
        cols.iter_mut().for_each(|c| c.crc32 = None);
        let v1 = encode_header(MAGIC, HeaderInfo { version: 1, n: 300, step: 1, ..Default::default() }, &cols);
        bytes[..v1.len()].copy_from_slice(&v1);
        std::fs::write(&path, &bytes).unwrap();
        let s = Snapshot::open(&path).unwrap();
        assert!(s.f32("p").is_ok());
        assert!(s.verify().iter().all(|(_, c)| *c == ColumnCheck::Unchecked));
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
            let info = HeaderInfo { version: FORMAT_VERSION, n: 10, step: 1, ..Default::default() };
            let mut h = encode_header(MAGIC, info, &layout(&fields));
            assert!(parse_header(&h, MAGIC, 1 << 20).is_ok());
            h[pos] ^= 1 << bit;
            assert!(parse_header(&h, MAGIC, 1 << 20).is_err());
        }
    }
}
