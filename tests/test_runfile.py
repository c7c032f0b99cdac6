"""Run files (tapdem.runfile): state packing, the write/read round trip, resume, schema checks, and
crash safety against a real SIGKILL of a writer process and readers running alongside a writer.

Nothing here runs the Fortran simulation; the writer subprocesses only use tapdem.runfile.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import zlib
from pathlib import Path

import h5py
import numpy as np
import pytest

from tapdem.errors import InputError, StateError, TapdemIOError
from tapdem.runfile import (
    SCHEMA_VERSION,
    RunWriter,
    SnapshotNotFoundError,
    open_run,
    pack_state,
    unpack_meta,
    unpack_state,
)

N = 40  # particles in the synthetic snapshots

SERIES = {"tap": np.int64, "solids_fraction": np.float64, "msd_x": np.float64, "n_contacts": np.int32}
SNAPSHOT_FIELDS = {
    "positions": (np.float64, (N, 3)),
    "radii": (np.float64, (N,)),
    "cell": (np.int32, (N,)),
}


def make_writer(path, **overrides) -> RunWriter:
    kwargs = dict(
        namelist="tapdem test\n\n&var np = 40 /\n",
        scene_fields={"gamma": 3.0, "box": (0.24, 0.96, 0.24), "extra_groups": ((10, 0.005),), "walls": "periodic",
                      "msd": False, "empty": ()},
        provenance={"tapdem": "0.1.0", "git_commit": "abc123", "hostname": "test", "argv": ("tapdem", "run")},
        seed=12345,
        series=SERIES,
        snapshot_fields=SNAPSHOT_FIELDS,
    )
    kwargs.update(overrides)
    return RunWriter.create(path, **kwargs)


def row(tap: int) -> dict:
    return {"tap": tap, "solids_fraction": 0.6 + 1e-3 * tap, "msd_x": tap**1.5, "n_contacts": 3 * tap}


def snapshot(tap: int) -> dict:
    rng = np.random.default_rng(1000 + tap)
    return {"positions": rng.random((N, 3)), "radii": rng.random(N), "cell": rng.integers(0, 9, N).astype(np.int32)}


def state(tap: int) -> dict:
    """Simulation-like state whose sizes vary with the tap (few hundred kB)."""
    rng = np.random.default_rng(tap)
    n_pairs = int(rng.integers(1000, 12000))
    return {
        "positions": rng.random((1500, 3)),
        "omega": rng.random((1500, 3)).astype(np.float32),
        "pairs": rng.integers(0, 1500, (n_pairs, 2)).astype(np.int32),
        "history": rng.standard_normal((n_pairs, 3)),
        "flags": rng.integers(0, 2, n_pairs).astype(np.int8),
        "alive": rng.random(1500) < 0.9,
        "time": np.float64(0.55 * tap),
        "step": np.int64(1000 * tap),
    }


def meta(tap: int) -> dict:
    return {"tap": tap, "time": 0.55 * tap, "rng": {"state": 2**100 + tap, "inc": 7}}


def assert_same_arrays(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        assert x.dtype == y.dtype, k
        assert x.shape == y.shape, k
        assert x.tobytes() == y.tobytes(), k


# ====================================================================== pack_state


def test_pack_unpack_round_trip_is_exact():
    rng = np.random.default_rng(0)
    f64 = rng.standard_normal((4, 5))
    f64[0, :4] = [np.nan, np.inf, -np.inf, -0.0]
    st = {
        "f64": f64,
        "f32": rng.standard_normal(7).astype(np.float32),
        "f16": np.array([1.5, -2.25, np.nan, 65504.0], dtype=np.float16),
        "c128": rng.standard_normal(3) + 1j * rng.standard_normal(3),
        "c64": np.array([[1 + 2j, -3.5j]], dtype=np.complex64),
        "i8": np.array([-128, 0, 127], dtype=np.int8),
        "i16": np.array([-(2**15), 2**15 - 1], dtype=np.int16),
        "i32": np.arange(6, dtype=np.int32).reshape(2, 3),
        "i64": np.array([-(2**63), 2**63 - 1], dtype=np.int64),
        "u8": np.array([0, 255], dtype=np.uint8),
        "u16": np.array([65535], dtype=np.uint16),
        "u32": np.array([2**32 - 1], dtype=np.uint32),
        "u64": np.array([0, 2**63, 2**64 - 1], dtype=np.uint64),
        "bool": np.array([[True, False], [False, True]]),
        "big_endian_f8": np.arange(3, dtype=">f8"),
        "big_endian_i4": np.arange(3, dtype=">i4"),
        "fortran_order": np.asfortranarray(rng.standard_normal((3, 4))),
        "non_contiguous": rng.standard_normal((6, 6))[::2, 1::2],
        "scalar_f": np.float64(2.5),
        "scalar_i": np.array(7, dtype=np.int32),
        "scalar_b": np.bool_(True),
        "python_int": 3,
        "empty": np.empty(0),
        "empty_2d": np.zeros((3, 0), dtype=np.int64),
    }
    real, integer, layout = pack_state(st, {"tap": 3, "numpy_scalar": np.int64(4), "list": np.arange(2)})
    assert real.dtype == np.float64 and integer.dtype == np.int64 and isinstance(layout, bytes)
    out = unpack_state(real, integer, layout)
    assert list(out) == list(st)
    for k, v in st.items():
        v = np.asarray(v)
        assert out[k].dtype == v.dtype, k
        assert out[k].shape == v.shape, k
        assert np.ascontiguousarray(out[k]).tobytes() == np.ascontiguousarray(v).tobytes(), k
    assert unpack_meta(layout) == {"tap": 3, "numpy_scalar": 4, "list": [0, 1]}
    # the layout is a plain JSON document that lists every array
    doc = json.loads(layout)
    assert [e["name"] for e in doc["arrays"]] == list(st)
    # a uint8 array of the layout (as stored in the file) works too
    assert unpack_state(real, integer, np.frombuffer(layout, np.uint8)).keys() == st.keys()


def test_pack_empty_state():
    real, integer, layout = pack_state({})
    assert real.size == 0 and integer.size == 0
    assert unpack_state(real, integer, layout) == {}
    assert unpack_meta(layout) == {}


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"s": np.array(["a", "b"])}, "dtype"),
        ({"o": np.array([object()])}, "dtype"),
        ({"ld": np.zeros(2, dtype=np.longdouble)}, "dtype"),
        ({"": np.zeros(2)}, "non-empty"),
        ({1: np.zeros(2)}, "non-empty"),
    ],
)
def test_pack_rejects_what_it_cannot_store(bad, match):
    if "ld" in bad and np.dtype(np.longdouble).itemsize <= 8:
        pytest.skip("long double is a plain double here")
    with pytest.raises(InputError, match=match):
        pack_state(bad)


def test_pack_rejects_unserializable_meta():
    with pytest.raises(InputError, match="meta"):
        pack_state({"x": np.zeros(1)}, {"obj": object()})


def test_unpack_detects_damage():
    real, integer, layout = pack_state({"x": np.arange(5.0), "n": np.arange(3)})
    damaged = real.copy()
    damaged[2] += 1.0
    with pytest.raises(TapdemIOError, match="checksum"):
        unpack_state(damaged, integer, layout)
    with pytest.raises(TapdemIOError, match="too short"):
        unpack_state(real[:3], integer, layout)
    with pytest.raises(TapdemIOError, match="JSON"):
        unpack_state(real, integer, layout[:-3])
    with pytest.raises(TapdemIOError, match="tapdem-state"):
        unpack_state(real, integer, b'{"format": "other"}')


# ====================================================================== write / read


def test_create_append_snapshot_checkpoint_read(tmp_path):
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        assert w.n_taps == 0 and w.checkpoint() is None
        w.write_snapshot(0, snapshot(0))
        for tap in range(1, 8):
            w.append_tap(row(tap))
            if tap % 3 == 0:
                w.write_snapshot(tap, {"positions": snapshot(tap)["positions"]})  # radii, cell default
        w.write_checkpoint(7, state(7), meta(7))
        assert w.n_taps == 7
        tap, st, me = w.checkpoint()
        assert tap == 7 and me == meta(7)
        assert_same_arrays(st, state(7))
        assert w.path == str(path)
    assert not list(tmp_path.glob("*tmp*"))  # no temporary file left behind

    with open_run(path) as run:
        assert run.n_taps == 7
        assert list(run.series.keys()) == list(SERIES)
        for name, dt in SERIES.items():
            assert run.series[name].dtype == np.dtype(dt)
            np.testing.assert_array_equal(run.series[name], [row(t)[name] for t in range(1, 8)])
        np.testing.assert_array_equal(run.snapshot_taps, [0, 3, 6])
        assert_same_arrays(run.snapshot(0), snapshot(0))
        s3 = run.snapshot(3)
        np.testing.assert_array_equal(s3["positions"], snapshot(3)["positions"])
        assert np.isnan(s3["radii"]).all() and (s3["cell"] == 0).all() and s3["cell"].dtype == np.int32
        with pytest.raises(SnapshotNotFoundError, match=r"no snapshot at tap 4.*0, 3, 6") as exc:
            run.snapshot(4)
        assert isinstance(exc.value, KeyError) and isinstance(exc.value, TapdemIOError)
        assert run.seed == 12345 and isinstance(run.seed, int)
        assert run.provenance == {
            "tapdem": "0.1.0", "git_commit": "abc123", "hostname": "test", "argv": ("tapdem", "run")
        }
        assert run.namelist == "tapdem test\n\n&var np = 40 /\n"
        assert run.scene_fields == {"gamma": 3.0, "box": (0.24, 0.96, 0.24), "extra_groups": ((10, 0.005),),
                                    "walls": "periodic", "msd": False, "empty": ()}
        assert run.snapshot_fields["positions"] == (np.dtype("float64"), (N, 3))
        tap, st, me = run.checkpoint()
        assert tap == 7 and me == meta(7)
        assert_same_arrays(st, state(7))
        assert run.schema_version == SCHEMA_VERSION and run.resumes == 0
        assert "7 taps" in repr(run)


def test_plain_h5py_view(tmp_path):
    """The layout documented in docs/outputs.md, as seen by plain h5py."""
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        w.append_tap(row(1))
        w.write_checkpoint(1, state(1), meta(1))
        w.write_snapshot(1, snapshot(1))
    with h5py.File(path, "r", swmr=True) as f:
        assert f.attrs["tapdem_schema"] == "tapdem-run"
        assert f.attrs["tapdem_schema_version"] == SCHEMA_VERSION and f.attrs["seed"] == 12345
        assert f["scene"].attrs["gamma"] == 3.0 and f["scene"].attrs["walls"] == "periodic"
        np.testing.assert_array_equal(f["scene"].attrs["box"], [0.24, 0.96, 0.24])
        assert f["provenance"].attrs["git_commit"] == "abc123"
        assert f["scene/namelist"].asstr()[()].startswith("tapdem test")
        assert list(f["series"]) == list(SERIES)  # creation order
        assert f["series/msd_x"][0] == 1.0
        assert f["snapshots/positions"].shape == (1, N, 3) and f["snapshots/positions"].chunks == (1, N, 3)
        assert f["snapshots/positions"].compression == "gzip"
        commit = f["commit"][()]
        assert commit.shape == (2, 10)
        current = commit[np.argmax(commit[:, 0])]
        seq, n_rows, n_snaps, slot, ckpt_tap, n_real, n_int, n_layout, layout_crc = current[:9]
        assert (n_rows, n_snaps, slot, ckpt_tap) == (1, 1, 0, 1)
        g = f["checkpoint/a"]
        assert zlib.crc32(g["layout"][:n_layout].tobytes()) == layout_crc
        st = unpack_state(g["real"][:n_real], g["int"][:n_int], g["layout"][:n_layout])
        assert_same_arrays(st, state(1))
        np.testing.assert_array_equal(g["length"][()], [1, n_real, n_int, n_layout])


def test_scene_property(tmp_path):
    import tapdem

    scene = tapdem.Scene(gamma=2.5, n_particles=144, box=(0.12, 0.4, 0.12))
    with make_writer(tmp_path / "run.h5", namelist=scene.to_namelist_text()) as w:
        pass
    with open_run(w.path) as run:
        assert run.scene == scene


def test_checkpoint_slots_alternate_and_sizes_change(tmp_path):
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        for tap in range(1, 7):
            w.append_tap(row(tap))
            w.write_checkpoint(tap, state(tap), meta(tap))
            with open_run(path) as run:  # a reader in the same process, writer still open
                t, st, me = run.checkpoint()
                assert t == tap and me == meta(tap)
                assert_same_arrays(st, state(tap))
        w.write_checkpoint(6, {"only": np.arange(3)}, {})  # a much smaller state in a grown slot
        assert_same_arrays(w.checkpoint()[1], {"only": np.arange(3)})


def test_reader_checkpoint_after_the_writer_reused_its_slot(tmp_path):
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        w.append_tap(row(1))
        w.write_checkpoint(1, state(1), meta(1))
        run = open_run(path)
        for tap in (2, 3):  # slot b, then slot a again: the reader's commit record is stale
            w.append_tap(row(tap))
            w.write_checkpoint(tap, state(tap), meta(tap))
        assert run.n_taps == 1
        tap, st, me = run.checkpoint()  # detects the reused slot and refreshes
        assert tap == 3 and run.n_taps == 3
        assert_same_arrays(st, state(3))
        run.close()


def test_resume_truncates_rows_and_snapshots(tmp_path):
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        w.write_snapshot(0, snapshot(0))
        for tap in range(1, 11):
            w.append_tap(row(tap))
            if tap % 3 == 0:
                w.write_snapshot(tap, snapshot(tap))
            if tap == 5:
                w.write_checkpoint(5, state(5), meta(5))
    with RunWriter.resume(path) as w:
        assert w.n_taps == 5
        tap, st, me = w.checkpoint()
        assert tap == 5 and me == meta(5)
        assert_same_arrays(st, state(5))
        with pytest.raises(StateError, match="out of order"):
            w.write_snapshot(3, snapshot(3))  # tap 3 is still there
        w.append_tap(row(6))
        w.write_snapshot(6, snapshot(6))
    assert not list(tmp_path.glob("*tmp*"))
    with open_run(path) as run:
        assert run.n_taps == 6 and run.resumes == 1
        np.testing.assert_array_equal(run.series["tap"], np.arange(1, 7))
        np.testing.assert_array_equal(run.snapshot_taps, [0, 3, 6])
        for tap in (0, 3, 6):  # copied by resume (0, 3) or written after it (6)
            assert_same_arrays(run.snapshot(tap), snapshot(tap))
        assert run.provenance["argv"] == ("tapdem", "run") and run.scene_fields["extra_groups"] == ((10, 0.005),)
        assert run.checkpoint()[0] == 5


def test_resume_without_checkpoint_is_refused(tmp_path):
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        w.append_tap(row(1))
    with pytest.raises(TapdemIOError, match=r"run\.h5.*no checkpoint"):
        RunWriter.resume(path)


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "run.h5"
    make_writer(path).close()
    with pytest.raises(TapdemIOError, match=r"run\.h5: file exists"):
        make_writer(path)
    with make_writer(path, seed=1, overwrite=True) as w:
        w.append_tap(row(1))
        with pytest.raises(TapdemIOError, match="open in another process"):
            make_writer(path, overwrite=True)  # a live writer has it
        with pytest.raises(TapdemIOError, match="open in another process"):
            RunWriter.resume(path)
    with open_run(path) as run:
        assert run.seed == 1 and run.n_taps == 1


def test_create_in_a_missing_directory(tmp_path):
    with pytest.raises(TapdemIOError, match=r"nodir/run\.h5: cannot create the run file"):
        make_writer(tmp_path / "nodir" / "run.h5")


def test_bad_rows_snapshots_and_calls(tmp_path):
    with make_writer(tmp_path / "run.h5") as w:
        bad = dict(row(1))
        del bad["msd_x"]
        bad["msdx"] = 1.0
        with pytest.raises(TapdemIOError, match=r"missing 'msd_x'; unknown 'msdx'") as exc:
            w.append_tap(bad)
        assert "run.h5" in str(exc.value)
        with pytest.raises(TapdemIOError, match="n_contacts"):
            w.append_tap({**row(1), "n_contacts": 2.5})
        with pytest.raises(TapdemIOError, match="solids_fraction"):
            w.append_tap({**row(1), "solids_fraction": np.zeros(2)})
        with pytest.raises(TapdemIOError, match="out of range"):
            w.append_tap({**row(1), "n_contacts": 2**40})
        assert w.n_taps == 0
        w.append_tap(row(1))
        with pytest.raises(TapdemIOError, match=r"'positions' must have shape \(40, 3\), got \(40, 2\)"):
            w.write_snapshot(1, {"positions": np.zeros((N, 2))})
        with pytest.raises(TapdemIOError, match="unknown snapshot field.*'velocity'"):
            w.write_snapshot(1, {"velocity": np.zeros((N, 3))})
        with pytest.raises(TapdemIOError, match="cell"):
            w.write_snapshot(1, {"cell": np.zeros(N)})  # float into an int field
        with pytest.raises(StateError, match="out of order"):
            w.write_snapshot(2, {})  # tap 2 has not been finished yet
        with pytest.raises(StateError, match="must equal the number of committed taps"):
            w.write_checkpoint(2, state(2), {})
        with pytest.raises(InputError, match="dtype"):
            w.write_checkpoint(1, {"s": np.array(["x"])}, {})
        assert w.checkpoint() is None and w.n_taps == 1
    with pytest.raises(StateError, match="closed"):
        w.append_tap(row(2))
    with open_run(w.path) as run:
        assert run.n_taps == 1 and len(run.snapshot_taps) == 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(series={"a/b": np.float64}), "without '/'"),
        (dict(series={"s": str}), "not allowed"),
        (dict(snapshot_fields={"tap": (np.int64, (3,))}), "reserved"),
        (dict(snapshot_fields={"x": (np.float64, (0, 3))}), ">= 1"),
        (dict(snapshot_fields={"x": np.float64}), "expected \\(dtype, shape\\)"),
        (dict(scene_fields={"x": None}), "scene_fields 'x'"),
        (dict(provenance={"x": {"nested": 1}}), "provenance 'x'"),
        (dict(seed=1.5), "seed"),
    ],
)
def test_create_validates(tmp_path, kwargs, match):
    with pytest.raises(InputError, match=match):
        make_writer(tmp_path / "run.h5", **kwargs)
    assert not list(tmp_path.iterdir())


def test_reader_errors(tmp_path):
    with pytest.raises(TapdemIOError, match=r"nothere\.h5: no such file"):
        open_run(tmp_path / "nothere.h5")
    junk = tmp_path / "junk.h5"
    junk.write_text("not hdf5")
    with pytest.raises(TapdemIOError, match=r"junk\.h5: not an HDF5 file"):
        open_run(junk)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(TapdemIOError, match=r"other\.h5: not a tapdem run file"):
        open_run(other)
    with pytest.raises(TapdemIOError, match=r"other\.h5: not a tapdem run file"):
        RunWriter.resume(other)


def test_schema_version_check(tmp_path):
    path = tmp_path / "run.h5"
    make_writer(path).close()
    with h5py.File(path, "r+") as f:
        f.attrs["tapdem_schema_version"] = SCHEMA_VERSION + 1
    with pytest.raises(TapdemIOError, match=rf"run\.h5: written with run-file schema version {SCHEMA_VERSION + 1}, "
                                            rf"this tapdem reads versions up to {SCHEMA_VERSION}"):
        open_run(path)
    with h5py.File(path, "r+") as f:
        f.attrs["tapdem_schema_version"] = SCHEMA_VERSION
        f.attrs["tapdem_schema"] = "something-else"
    with pytest.raises(TapdemIOError, match="'something-else'"):
        open_run(path)


def test_damaged_commit_record(tmp_path):
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        w.append_tap(row(1))
        w.append_tap(row(2))
    with h5py.File(path, "r+") as f:
        c = f["commit"][()]
        newest = int(np.argmax(c[:, 0]))
        c[newest, 1] += 5  # torn/damaged: the checksum no longer matches
        f["commit"][...] = c
    with open_run(path) as run:  # falls back to the other (older) copy
        assert run.n_taps == 1
    with h5py.File(path, "r+") as f:
        f["commit"][...] = 0
    with pytest.raises(TapdemIOError, match="no valid commit record"):
        open_run(path)


# ====================================================================== other processes

WRITER_PRELUDE = textwrap.dedent(
    """
    import os, signal, sys
    import numpy as np
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from helpers import make_writer, row, snapshot, state, meta
    from tapdem.runfile import RunWriter
    path = sys.argv[1]
    """
)


@pytest.fixture
def script(tmp_path):
    """Write ``helpers.py`` (this module's data functions) and a writer script into tmp_path."""
    src = Path(__file__).read_text()
    helpers = src.split("# ====================================================================== pack_state")[0]
    (tmp_path / "helpers.py").write_text(helpers)

    def make(name: str, body: str) -> Path:
        p = tmp_path / name
        p.write_text(WRITER_PRELUDE + textwrap.dedent(body))
        return p

    return make


def start(script_path: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(script_path), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def wait_ready(proc: subprocess.Popen) -> None:
    line = proc.stdout.readline()
    if not line.startswith("ready"):
        proc.kill()
        raise AssertionError(f"writer did not start: {line!r} {proc.stderr.read()}")


def check_run(path, *, check_checkpoint=True) -> int:
    """Everything committed is complete and as the writer wrote it; returns n_taps.

    check_checkpoint: True (there must be one and it must be right), False, or "if-any".
    """
    with open_run(path) as run:
        n = run.n_taps
        for name in SERIES:
            assert run.series[name].shape == (n,)
            np.testing.assert_array_equal(run.series[name], [row(t)[name] for t in range(1, n + 1)])
        taps = run.snapshot_taps
        assert np.all(np.diff(taps) > 0) and (taps.size == 0 or taps[-1] <= n)
        for t in taps[-2:]:
            assert_same_arrays(run.snapshot(int(t)), snapshot(int(t)))
        ck = run.checkpoint() if check_checkpoint else None
        if check_checkpoint is True:
            assert ck is not None
        if ck is not None:
            tap, st, me = ck
            assert tap <= run.n_taps  # (checkpoint() refreshes if a live writer reused the slot)
            assert me == meta(tap), (tap, me)
            assert_same_arrays(st, state(tap))
        return n


def test_reader_while_another_process_writes(tmp_path, script):
    """Readers of a file another process has open for writing: at every 50th tap the writer stops
    until the reader has checked the file (no race on the wall clock decides what is seen)."""
    path = tmp_path / "live.h5"
    writer = script(
        "writer.py",
        """
        with make_writer(path) as w:
            w.append_tap(row(1))
            print("ready", flush=True)
            for tap in range(2, 400):
                w.append_tap(row(tap))
                if tap % 50 == 0:
                    w.write_snapshot(tap, snapshot(tap))
                    print("at", tap, flush=True)
                    assert sys.stdin.readline() == "go\\n"
        """,
    )
    proc = subprocess.Popen([sys.executable, str(writer), str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        wait_ready(proc)
        follower = open_run(path)            # one handle kept open across the writer's appends
        for tap in range(50, 400, 50):
            assert proc.stdout.readline() == f"at {tap}\n", proc.stderr.read()
            assert proc.poll() is None       # the writer has the file open
            assert check_run(path, check_checkpoint=False) == tap
            follower.refresh()
            assert follower.n_taps == tap
            np.testing.assert_array_equal(follower.series["tap"], np.arange(1, tap + 1))
            proc.stdin.write("go\n")
            proc.stdin.flush()
        assert proc.wait() == 0, proc.stderr.read()
        follower.refresh()
        assert follower.n_taps == 399
        follower.close()
        assert check_run(path, check_checkpoint=False) == 399
    finally:
        proc.kill()
        proc.wait()


KILL_WRITER = """
    import inspect
    import h5py
    from tapdem.errors import TapdemIOError
    # the writer SIGKILLs itself just before its kill_at-th HDF5 operation (a dataset write or
    # resize, an attribute write, a flush), first saying in which RunWriter method it dies
    kill_at, ops = int(sys.argv[2]), [0]
    def counted(real):
        def op(*a, **k):
            ops[0] += 1
            if ops[0] == kill_at:
                methods = [f.function for f in inspect.stack() if f.function in RUNWRITER_METHODS]
                print("dying in", methods[0] if methods else "?", flush=True)
                os.kill(os.getpid(), signal.SIGKILL)
            return real(*a, **k)
        return op
    RUNWRITER_METHODS = {"append_tap", "write_snapshot", "write_checkpoint", "_commit_now", "resume", "create"}
    for cls, name in ((h5py.Dataset, "__setitem__"), (h5py.Dataset, "resize"),
                      (h5py.AttributeManager, "__setitem__"), (h5py.File, "flush")):
        setattr(cls, name, counted(getattr(cls, name)))
    try:
        w = RunWriter.resume(path)
        print("ready resumed", flush=True)
    except TapdemIOError:  # no file yet (or, outside the test, killed before its first checkpoint)
        w = make_writer(path, overwrite=True)
        w.write_checkpoint(0, state(0), meta(0))
        print("ready created", flush=True)
    tap = w.n_taps
    while True:
        tap += 1
        w.append_tap(row(tap))
        if tap % 2 == 0:
            w.write_snapshot(tap, snapshot(tap))
        if tap % 3 == 0:
            w.write_checkpoint(tap, state(tap), meta(tap))
    """


def test_sigkill_at_seeded_moments(tmp_path, script):
    """A real SIGKILL of a busy writer, five times, each just before a seeded HDF5 operation (in a
    row, a snapshot, a checkpoint or a commit); each new writer resumes the file the last one left."""
    path = tmp_path / "crash.h5"
    writer = script("writer.py", KILL_WRITER)
    kill_at = np.random.default_rng(2026).integers(200, 2000, size=5)
    ck_before = 0
    places = set()
    for trial, k in enumerate(kill_at):
        proc = start(writer, str(path), str(k))
        try:
            out, err = proc.communicate(timeout=300)   # it dies by itself
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == -signal.SIGKILL, err
        lines = out.splitlines()
        assert lines[0] == ("ready resumed" if trial else "ready created"), out + err
        assert lines[-1].startswith("dying in "), out + err
        places.add(lines[-1].split()[-1])
        n = check_run(path)
        with open_run(path) as run:
            ck_tap = run.checkpoint()[0]
        assert ck_before <= ck_tap <= n  # a committed checkpoint is never lost
        ck_before = ck_tap
    assert len(places) >= 2, places     # the seeds put the kills in different parts of the writer
    # resume in this process and carry on
    with RunWriter.resume(path) as w:
        assert w.n_taps == ck_tap
        tap, st, me = w.checkpoint()
        assert tap == ck_tap
        assert_same_arrays(st, state(tap))
        for t in range(ck_tap + 1, ck_tap + 4):
            w.append_tap(row(t))
        w.write_checkpoint(ck_tap + 3, state(ck_tap + 3), meta(ck_tap + 3))
    assert check_run(path) == ck_tap + 3
    with open_run(path) as run:
        assert run.checkpoint()[0] == ck_tap + 3


def test_kill_in_the_middle_of_a_checkpoint_keeps_the_previous_one(tmp_path, script):
    path = tmp_path / "mid.h5"
    writer = script(
        "writer.py",
        """
        w = make_writer(path)
        for tap in range(1, 4):
            w.append_tap(row(tap))
        w.write_checkpoint(3, state(3), meta(3))
        for tap in range(4, 7):
            w.append_tap(row(tap))
        def die(**changes):  # the new slot is written; die before it is committed
            w._f.flush()
            os.kill(os.getpid(), signal.SIGKILL)
        w._commit_now = die
        print("ready", flush=True)
        w.write_checkpoint(6, state(6), meta(6))
        """,
    )
    proc = start(writer, str(path))
    wait_ready(proc)
    assert proc.wait() == -signal.SIGKILL
    assert check_run(path) == 6
    with open_run(path) as run:
        assert run.checkpoint()[0] == 3
    with RunWriter.resume(path) as w:
        assert w.n_taps == 3
        assert_same_arrays(w.checkpoint()[1], state(3))


def test_kill_during_resume_leaves_the_original(tmp_path, script):
    path = tmp_path / "res.h5"
    with make_writer(path) as w:
        for tap in range(1, 6):
            w.append_tap(row(tap))
        w.write_checkpoint(5, state(5), meta(5))
        w.append_tap(row(6))
    writer = script(
        "writer.py",
        """
        def die(*args):  # the copy is complete; die just before the rename
            os.kill(os.getpid(), signal.SIGKILL)
        os.replace = die
        print("ready", flush=True)
        RunWriter.resume(path)
        """,
    )
    proc = start(writer, str(path))
    wait_ready(proc)
    assert proc.wait() == -signal.SIGKILL
    assert check_run(path) == 6  # untouched: the tap after the checkpoint is still there
    assert list(tmp_path.glob("res.h5.resume-tmp*"))  # the abandoned copy, harmless
    with RunWriter.resume(path) as w:
        assert w.n_taps == 5
    assert not list(tmp_path.glob("res.h5.*"))  # the next resume removed it
