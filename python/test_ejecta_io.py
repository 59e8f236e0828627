"""ejecta_io against the ejecta binary on a finished run: every header field, offset
and value that `ejecta inspect` and `ejecta track` print must be what the numpy
reader gives, and a damaged header must raise.

    python3 python/test_ejecta_io.py EJECTA_BINARY RUN_DIR SCRATCH_DIR
"""

import json
import shutil
import subprocess
import sys
import pathlib

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import ejecta_io  # noqa: E402


def main(binary, run_dir, scratch):
    ejecta = lambda *args: subprocess.run([binary, *map(str, args)], check=True, capture_output=True, text=True).stdout
    run = ejecta_io.Run(run_dir)
    snaps = run.snapshots()
    assert len(snaps) >= 3, f"{len(snaps)} snapshots"
    n = snaps[0].n_particles
    assert sum(b["count"] for b in run.bodies) == n, "bodies.toml covers the particles"
    log = run.log()
    assert log["step"][-1] == snaps[-1].step, "the log ends at the last snapshot's step"

    for s in (snaps[0], snaps[len(snaps) // 2], snaps[-1]):
        h = json.loads(ejecta("inspect", s.path, "--json"))
        assert (h["n_particles"], h["step"], h["time_s"]) == (s.n_particles, s.step, s.time_s), s.path
        assert [f["name"] for f in h["fields"]] == s.fields
        for f in h["fields"]:
            dtype, offset = s.columns[f["name"]]
            assert np.dtype(f["dtype"]) == dtype and f["offset"] == offset, (f, dtype, offset)
            assert f["len_bytes"] == s.n_particles * dtype.itemsize, f
        # Values as `inspect --ids` prints them (shortest round-trip f32 text).
        ids = [0, 3, n // 2, n - 1]
        rows = ejecta("inspect", s.path, "--ids", ",".join(map(str, ids))).splitlines()
        names = rows[0].split(",")
        for k, row in zip(ids, rows[1:]):
            for name, text in zip(names, row.split(",")):
                want = np.float32(text) if s.columns[name][0].kind == "f" else int(text)
                assert s[name][k] == want, f"{s.path} {name}[{k}]: {s[name][k]} against {text}"
        assert np.array_equal(s["id"], np.arange(n, dtype="<u4")), "id order"

    hist = run.history()
    assert hist.n_frames == len(log), f"{hist.n_frames} frames, {len(log)} log rows"
    assert np.array_equal(hist.steps, log["step"].astype(np.uint64))
    pick = int(hist.ids[len(hist.ids) // 2])
    rows = ejecta("track", run_dir, "--history", "--ids", pick, "--fields", "vz,p").splitlines()
    assert rows[0].split(",")[-2:] == ["vz", "p"], rows[0]
    at = int(np.nonzero(hist.ids == pick)[0][0])
    for frame, row in enumerate(rows[1:]):
        vz, p = row.split(",")[-2:]
        assert hist.field("vz")[frame, at] == np.float32(vz) and hist.field("p")[frame, at] == np.float32(p), row

    # A flipped header byte: the checksum catches it, naming the file.
    bad = pathlib.Path(scratch) / "damaged.ejs"
    shutil.copy(snaps[0].path, bad)
    data = bytearray(bad.read_bytes())
    data[30] ^= 0xFF
    bad.write_bytes(data)
    try:
        ejecta_io.Snapshot(bad)
    except ValueError as e:
        assert "checksum" in str(e) and "damaged.ejs" in str(e), e
    else:
        raise AssertionError("a damaged header was read")
    # A flipped data byte: verify() names the column, as `inspect --verify` does.
    snaps[-1].verify()
    x_at = snaps[-1].columns["x"][1]
    data = bytearray(snaps[-1].path.read_bytes())
    data[x_at + 5] ^= 0x10
    bad.write_bytes(data)
    try:
        ejecta_io.Snapshot(bad).verify()
    except ValueError as e:
        assert "of x do not match" in str(e), e
    else:
        raise AssertionError("a damaged column passed verify()")
    ejecta_io.Snapshot(bad).verify(["y", "p"])
    assert "damaged columns: x" in subprocess.run([binary, "inspect", "--verify", bad], capture_output=True, text=True).stdout
    print(f"ejecta_io agrees with ejecta on {len(snaps)} snapshots and {hist.n_frames} history frames")


if __name__ == "__main__":
    main(*sys.argv[1:])
