"""Read ejecta runs, snapshots and histories with numpy: columns as numpy.memmap.

numpy is the only dependency (tomllib is in Python's standard library from 3.11).
The layouts are in docs/snapshot-format.md; this module checks the same things the
Rust reader checks (magic, version, header checksum, column bounds) and raises
ValueError naming the file and the problem. Columns are memory maps read where touched,
so they are not checked against their CRC-32 on access: `Snapshot.verify()` does that
(it reads every column, as `ejecta inspect --verify` does).

    import ejecta_io
    run = ejecta_io.Run("runs/o45")
    s = run.at(3.0)                      # the snapshot at t = 3.0 us
    fast = s["vz"] > 1e3                 # columns are numpy arrays in id order
    h = run.history()
    p_of_first = h.field("p")[:, 0]      # pressure of the first selected particle, per frame
"""

import pathlib
import tomllib
import zlib

import numpy as np

SNAPSHOT_MAGIC = b"EJECTSNP"
HISTORY_MAGIC = b"EJECTHST"
FORMAT_VERSION = 2  # reads 1 (no column checksums) and 2 (a CRC-32 per column)
ALIGN = 4096
_FIXED, _ENTRY, _NAME_LEN = 48, 40, 16
_DTYPES = {0: np.dtype("<f4"), 1: np.dtype("<u4"), 2: np.dtype("u1")}


def _fnv1a(data):
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def _align_up(x):
    return -(-x // ALIGN) * ALIGN


def _header(path, magic, file_len):
    """The header of a snapshot or history file as a dict; columns as (name, dtype,
    offset, len_bytes). With `file_len`, columns must lie inside the file (snapshots);
    without, offsets are relative to a frame (histories)."""
    path = pathlib.Path(path)
    with open(path, "rb") as f:
        head = f.read(_FIXED + 8)
        if len(head) < _FIXED + 8:
            raise ValueError(f"{path}: truncated header ({len(head)} bytes)")
        if head[:8] != magic:
            raise ValueError(f"{path}: bad magic {head[:8]!r} (expected {magic!r})")
        version, header_len = np.frombuffer(head[8:16], "<u4")
        if not 1 <= version <= FORMAT_VERSION:
            raise ValueError(f"{path}: unsupported format version {version} (this reader reads 1 to {FORMAT_VERSION})")
        n_fields = int(np.frombuffer(head[40:44], "<u4")[0])
        if n_fields > 4096 or header_len != _FIXED + _ENTRY * n_fields + 8:
            raise ValueError(f"{path}: inconsistent header length {header_len} for {n_fields} fields")
        f.seek(0)
        head = f.read(int(header_len))
    if len(head) < header_len:
        raise ValueError(f"{path}: truncated header")
    if _fnv1a(head[:-8]) != int(np.frombuffer(head[-8:], "<u8")[0]):
        raise ValueError(f"{path}: header checksum mismatch (corrupted header)")
    n, step = (int(v) for v in np.frombuffer(head[16:32], "<u8"))
    time_s = float(np.frombuffer(head[32:40], "<f8")[0])
    columns = []
    for k in range(n_fields):
        e = head[_FIXED + _ENTRY * k : _FIXED + _ENTRY * (k + 1)]
        name = e[:_NAME_LEN].split(b"\0")[0].decode()
        if e[_NAME_LEN] not in _DTYPES:
            raise ValueError(f"{path}: field {name!r}: unknown dtype code {e[_NAME_LEN]}")
        dtype = _DTYPES[e[_NAME_LEN]]
        crc32 = int(np.frombuffer(e[20:24], "<u4")[0]) if version >= 2 else None
        offset, len_bytes = (int(v) for v in np.frombuffer(e[24:40], "<u8"))
        if len_bytes != n * dtype.itemsize * e[_NAME_LEN + 1]:
            raise ValueError(f"{path}: field {name!r}: {len_bytes} bytes for {n} particles")
        if file_len is not None and (offset % ALIGN or offset < header_len or offset + len_bytes > file_len):
            raise ValueError(f"{path}: field {name!r}: column at {offset}+{len_bytes} is not inside the file")
        columns.append((name, dtype, offset, len_bytes, crc32))
    planes = int(np.frombuffer(head[44:48], "<u4")[0])
    return {"n": n, "step": step, "time_s": time_s, "planes": planes, "header_len": int(header_len), "columns": columns}


class Snapshot:
    """A snapshot (.ejs): `s["p"]` is the pressure column, a read-only numpy.memmap of
    `n_particles` values in particle id order (particle k at index k). `planes` is the
    writer's mirror planes (bit 0 x = 0, bit 1 y = 0); the rows hold the full domain
    either way."""

    def __init__(self, path):
        self.path = pathlib.Path(path)
        h = _header(self.path, SNAPSHOT_MAGIC, self.path.stat().st_size)
        self.n_particles, self.step, self.time_s, self.planes = h["n"], h["step"], h["time_s"], h["planes"]
        self.columns = {name: (dtype, offset) for name, dtype, offset, _, _ in h["columns"]}
        self._crc32 = {name: crc for name, _, _, _, crc in h["columns"]}

    @property
    def fields(self):
        """The column names, in file order."""
        return list(self.columns)

    def verify(self, names=None):
        """Compares the columns `names` (all without) with their CRC-32s; raises
        ValueError naming the damaged ones. A version-1 file has none to compare."""
        bad = [name for name in (names or self.fields) if self._crc32[name] is not None
               and zlib.crc32(self[name].view(np.uint8)) != self._crc32[name]]
        if bad:
            raise ValueError(f"{self.path}: the data of {', '.join(bad)} do not match their checksums (damaged)")

    def __getitem__(self, name):
        if name not in self.columns:
            raise KeyError(f"{self.path}: no field {name!r} (fields: {', '.join(self.columns)})")
        dtype, offset = self.columns[name]
        return np.memmap(self.path, dtype=dtype, mode="r", offset=offset, shape=(self.n_particles,))


class History:
    """A particle history (.ejh): `ids` are the selected particles, `field("p")` an
    array of shape (n_frames, n_selected), `steps` and `times_s` per frame. A partial
    last frame (a crash mid-write) is left out, as the Rust reader does."""

    def __init__(self, path):
        self.path = pathlib.Path(path)
        h = _header(self.path, HISTORY_MAGIC, None)
        self.n_selected, self.steps_per_frame = h["n"], h["step"]
        names = [c[0] for c in h["columns"]]
        ids_at = _align_up(h["header_len"])
        frames_at = _align_up(ids_at + 4 * self.n_selected)
        self._frame = np.dtype([("step", "<u8"), ("time_s", "<f8")] + [(f, "<f4", (self.n_selected,)) for f in names])
        expect = 16
        for name, dtype, offset, len_bytes, _ in h["columns"]:
            if dtype != np.dtype("<f4") or offset != expect:
                raise ValueError(f"{self.path}: field {name!r}: frame offset {offset} (expected {expect})")
            expect += len_bytes
        size = self.path.stat().st_size
        if size < frames_at:
            raise ValueError(f"{self.path}: truncated before the first frame")
        self.n_frames = (size - frames_at) // self._frame.itemsize
        self.fields = names
        self.ids = np.memmap(self.path, dtype="<u4", mode="r", offset=ids_at, shape=(self.n_selected,))
        self._frames = np.memmap(self.path, dtype=self._frame, mode="r", offset=frames_at, shape=(self.n_frames,))

    @property
    def steps(self):
        return self._frames["step"]

    @property
    def times_s(self):
        return self._frames["time_s"]

    def field(self, name):
        if name not in self.fields:
            raise KeyError(f"{self.path}: no field {name!r} (fields: {', '.join(self.fields)})")
        return self._frames[name]


class Run:
    """A run directory: its resolved config, bodies, log, snapshots and history."""

    def __init__(self, path):
        self.dir = pathlib.Path(path)
        config = self.dir / "config.toml"
        if not config.is_file():
            raise ValueError(f"{self.dir}: not a run directory (no config.toml)")
        self.config = tomllib.loads(config.read_text())
        bodies = self.dir / "bodies.toml"
        self.bodies = tomllib.loads(bodies.read_text())["body"] if bodies.is_file() else None
        self.snapshot_paths = sorted((self.dir / "snapshots").glob("snap_*.ejs"))

    def snapshots(self):
        """Every snapshot, in time order."""
        return [Snapshot(p) for p in self.snapshot_paths]

    def at(self, t_us):
        """The snapshot at `t_us` (within 1 ns)."""
        for s in self.snapshots():
            if abs(s.time_s * 1e6 - t_us) < 1e-3:
                return s
        raise KeyError(f"{self.dir}: no snapshot at t = {t_us} us")

    def history(self):
        return History(self.dir / "history.ejh")

    def log(self):
        """log.csv as a numpy structured array (one row per step or cycle)."""
        return np.genfromtxt(self.dir / "log.csv", delimiter=",", names=True)

    def body_ids(self, name):
        """The id range of a body (from bodies.toml)."""
        for b in self.bodies or []:
            if b["name"] == name:
                return range(b["first_id"], b["first_id"] + b["count"])
        raise KeyError(f"{self.dir}: no body {name!r} recorded")
