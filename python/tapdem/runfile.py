"""Run files: one crash-safe HDF5 file per simulation run (realization).

A run file holds everything about one run: the scene (its namelist text and fields), provenance,
one value per finished tap for every observable ("series"), snapshots of the particles every few
taps, and the latest checkpoint of the full simulation state from which the run can be resumed.
``docs/outputs.md`` documents the schema and how to read a file with plain h5py.

The file survives the writer being killed (SIGKILL, OOM killer, segfault) at any moment, and can be
read by other processes while it is being written:

* the writer opens the file in HDF5 SWMR mode (single writer, multiple readers) after creating every
  group and dataset; afterwards it only resizes and writes existing datasets and flushes at commit
  points, so the file on disk is always a consistent HDF5 file;
* a small ``commit`` record (two checksummed copies, written alternately) says how many series rows
  and snapshots are complete and which of the two checkpoint slots is current; readers trust only
  the commit record, so data written after the last commit is invisible to them;
* a checkpoint is written into the slot that is *not* current and committed afterwards, so a crash
  in the middle of writing a checkpoint leaves the previous one intact;
* files are created, and rewritten on :meth:`RunWriter.resume`, under a temporary name and
  renamed over ``path`` only when complete.

Process crashes are covered; an operating-system crash or power loss is not (the file is flushed to
the page cache at every commit, ``fsync``-ed only at creation, resume and close).

Example
-------
>>> import numpy as np, tempfile, os
>>> from tapdem.runfile import RunWriter, open_run
>>> path = os.path.join(tempfile.mkdtemp(), "run.h5")
>>> w = RunWriter.create(path, namelist="title\\n\\n", scene_fields={"gamma": 3.0},
...                      provenance={"tapdem": "0.1.0"}, seed=7,
...                      series={"solids_fraction": np.float64},
...                      snapshot_fields={"positions": (np.float64, (2, 3))})
>>> w.append_tap({"solids_fraction": 0.61})
>>> w.write_snapshot(1, {"positions": np.zeros((2, 3))})
>>> w.write_checkpoint(1, {"x": np.arange(3.0)}, {"tap": 1})
>>> with open_run(path) as run:          # works while the writer is still open
...     print(run.n_taps, run.series["solids_fraction"], run.snapshot_taps)
1 [0.61] [1]
>>> w.close()
"""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import zlib
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping, NamedTuple

import h5py
import numpy as np

from .errors import InputError, StateError, TapdemError, TapdemIOError

try:  # POSIX advisory locks guard against two writers; best effort elsewhere
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "SCHEMA_NAME",
    "SCHEMA_VERSION",
    "RunWriter",
    "RunFile",
    "SnapshotNotFoundError",
    "open_run",
    "pack_state",
    "unpack_state",
    "unpack_meta",
]

#: Value of the root attribute ``tapdem_schema``.
SCHEMA_NAME = "tapdem-run"
#: Value of the root attribute ``tapdem_schema_version``; readers refuse newer files.
SCHEMA_VERSION = 1

#: HDF5 format bounds: SWMR needs the 1.10 file format (superblock v3); asking for nothing newer
#: keeps the files readable by older HDF5 libraries even when written by HDF5 2.x.
_LIBVER = ("v110", "latest")

_STATE_FORMAT = "tapdem-state"
_STATE_VERSION = 1

_SLOTS = ("a", "b")
_COMMIT_FIELDS = 10  # the 9 fields of _Commit, then a check sum
_COMMIT_SALT = b"tapdem-commit-v1"

_SERIES_CHUNK = 512  # rows per chunk of a per-tap series (4 kB of float64)
_BUFFER_CHUNK = 1 << 16  # elements per chunk of a checkpoint buffer (512 kB of float64)
_LAYOUT_CHUNK = 1 << 14  # bytes per chunk of a checkpoint layout document
_SNAPSHOT_GZIP = 4


class SnapshotNotFoundError(TapdemIOError, KeyError):
    """:meth:`RunFile.snapshot` was asked for a tap that has no snapshot; the message lists those that do."""

    __str__ = TapdemIOError.__str__  # KeyError would show the message in quotes


# ====================================================================== checkpoint state packing


class _ChecksumError(TapdemIOError):
    """A checkpoint buffer does not match the checksum in its layout document."""


def _json_default(obj: Any) -> Any:
    """json.dumps hook: numpy scalars and arrays as plain Python values."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def _crc(buf: np.ndarray, dtype: str) -> int:
    return zlib.crc32(np.ascontiguousarray(buf, dtype=dtype).tobytes())


def pack_state(
    state: Mapping[str, Any], meta: Mapping[str, Any] | None = None
) -> tuple[np.ndarray, np.ndarray, bytes]:
    """Pack a dict of numeric arrays into a float64 buffer, an int64 buffer and a JSON layout.

    This is how a checkpoint is stored: the simulation state is an arbitrary dict of arrays whose
    sizes change from checkpoint to checkpoint, while a file in SWMR mode cannot get new datasets.

    Parameters
    ----------
    state
        ``name -> array`` (anything :func:`numpy.asarray` accepts). Allowed dtypes: floating point
        up to 64 bits, complex up to 128 bits, signed and unsigned integers up to 64 bits, bool;
        any shape, including 0-d and empty arrays, either byte order.
    meta
        A small JSON-serializable dict stored with the layout (e.g. ``{"tap": 10, "time": 1.5}``);
        numpy scalars and arrays are converted to plain numbers and lists.

    Returns
    -------
    real : numpy.ndarray
        float64 values of every floating-point and complex array (float16/32 converted exactly).
    int : numpy.ndarray
        int64 values of every integer and bool array (uint64 stored by bit pattern).
    layout : bytes
        UTF-8 JSON document: name, dtype, shape, buffer, offset and count of each array, the
        buffer lengths and CRC-32 checksums, and ``meta``. See ``docs/outputs.md``.

    Raises
    ------
    tapdem.InputError
        A name is not a non-empty string, an array has an unsupported dtype (strings, objects,
        structured, long double), or ``meta`` is not a JSON-serializable dict.

    Notes
    -----
    :func:`unpack_state` gives back the same names in the same order, the same dtypes and shapes
    and bit-identical values. The only exception: a *signalling* NaN in a float16/float32 array
    comes back as the corresponding quiet NaN (the conversion to float64 quiets it).
    """
    if not isinstance(state, Mapping):
        raise InputError(f"checkpoint state must be a dict of arrays, got {type(state).__name__}")
    entries: list[dict[str, Any]] = []
    reals: list[np.ndarray] = []
    ints: list[np.ndarray] = []
    n_real = n_int = 0
    for name, value in state.items():
        if not isinstance(name, str) or not name:
            raise InputError(f"checkpoint state: array names must be non-empty strings, got {name!r}")
        try:
            arr = np.asarray(value)
        except Exception as exc:  # ragged lists and the like
            raise InputError(f"checkpoint state array {name!r}: not an array ({exc})") from None
        dt = arr.dtype
        flat = np.ascontiguousarray(arr).reshape(-1)
        if dt.kind == "f" and dt.itemsize <= 8:
            buffer, encoding, data = "real", "value", flat.astype(np.float64)
        elif dt.kind == "c" and dt.itemsize <= 16:
            component = np.dtype(f"f{dt.itemsize // 2}")
            native = flat.astype(dt.newbyteorder("="))
            buffer, encoding, data = "real", "complex", native.view(component).astype(np.float64)
        elif dt.kind == "b" or dt.kind == "i" or (dt.kind == "u" and dt.itemsize < 8):
            buffer, encoding, data = "int", "value", flat.astype(np.int64)
        elif dt.kind == "u" and dt.itemsize == 8:
            buffer, encoding, data = "int", "bits", flat.astype(np.uint64).view(np.int64)
        else:
            raise InputError(
                f"checkpoint state array {name!r}: dtype {dt} cannot be stored "
                "(floating point up to 64 bits, complex, integers and bools only)"
            )
        offset = n_real if buffer == "real" else n_int
        entries.append(
            {
                "name": name,
                "dtype": dt.str,
                "shape": list(arr.shape),
                "buffer": buffer,
                "encoding": encoding,
                "offset": offset,
                "count": int(data.size),
            }
        )
        if buffer == "real":
            reals.append(data)
            n_real += data.size
        else:
            ints.append(data)
            n_int += data.size
    real = np.concatenate(reals) if reals else np.empty(0, np.float64)
    integer = np.concatenate(ints) if ints else np.empty(0, np.int64)
    if meta is None:
        meta = {}
    if not isinstance(meta, Mapping):
        raise InputError(f"checkpoint meta must be a dict, got {type(meta).__name__}")
    doc = {
        "format": _STATE_FORMAT,
        "version": _STATE_VERSION,
        "n_real": int(real.size),
        "n_int": int(integer.size),
        "crc32_real": _crc(real, "<f8"),
        "crc32_int": _crc(integer, "<i8"),
        "arrays": entries,
        "meta": dict(meta),
    }
    try:
        text = json.dumps(doc, default=_json_default, separators=(",", ":"))
    except (TypeError, ValueError) as exc:
        raise InputError(f"checkpoint meta is not JSON-serializable: {exc}") from None
    return real, integer, text.encode("utf-8")


def _layout_doc(layout: bytes | np.ndarray) -> dict[str, Any]:
    raw = layout.tobytes() if isinstance(layout, np.ndarray) else bytes(layout)
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise TapdemIOError(f"checkpoint layout is not a valid JSON document ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != _STATE_FORMAT:
        raise TapdemIOError("checkpoint layout is not a tapdem-state document")
    if not isinstance(doc.get("version"), int) or doc["version"] > _STATE_VERSION:
        raise TapdemIOError(
            f"checkpoint layout has version {doc.get('version')!r}; this tapdem reads up to {_STATE_VERSION}"
        )
    return doc


def unpack_meta(layout: bytes | np.ndarray) -> dict[str, Any]:
    """The ``meta`` dict stored in a layout document made by :func:`pack_state`."""
    meta = _layout_doc(layout).get("meta", {})
    return dict(meta) if isinstance(meta, dict) else {}


def unpack_state(real: np.ndarray, integer: np.ndarray, layout: bytes | np.ndarray) -> dict[str, np.ndarray]:
    """Inverse of :func:`pack_state`: the dict of arrays, exactly as it was packed.

    Parameters
    ----------
    real, integer
        The float64 and int64 buffers (at least as long as the layout says; extra elements are
        ignored).
    layout
        The JSON layout document (bytes, or a uint8 array as stored in the file).

    Raises
    ------
    tapdem.TapdemIOError
        The layout is not a tapdem-state document of a known version, the buffers are too short,
        or their checksums do not match (a damaged or half-written checkpoint).
    """
    doc = _layout_doc(layout)
    try:
        n_real, n_int = int(doc["n_real"]), int(doc["n_int"])
        real = np.asarray(real, dtype=np.float64).reshape(-1)
        integer = np.asarray(integer, dtype=np.int64).reshape(-1)
        if real.size < n_real or integer.size < n_int:
            raise TapdemIOError(
                f"checkpoint buffers are too short: real {real.size} < {n_real} or int {integer.size} < {n_int}"
            )
        real, integer = real[:n_real], integer[:n_int]
        if _crc(real, "<f8") != doc["crc32_real"] or _crc(integer, "<i8") != doc["crc32_int"]:
            raise _ChecksumError("checkpoint buffers do not match their checksums (damaged or half-written)")
        out: dict[str, np.ndarray] = {}
        for e in doc["arrays"]:
            dt = np.dtype(e["dtype"])
            shape = tuple(int(s) for s in e["shape"])
            offset, count = int(e["offset"]), int(e["count"])
            buf = real if e["buffer"] == "real" else integer
            if offset < 0 or offset + count > buf.size:
                raise TapdemIOError(f"checkpoint array {e['name']!r} lies outside its buffer")
            data = buf[offset : offset + count]
            if e["encoding"] == "complex":
                component = np.dtype(f"f{dt.itemsize // 2}")
                arr = data.astype(component).view(dt.newbyteorder("=")).astype(dt)
            elif e["encoding"] == "bits":
                arr = data.view(np.uint64).astype(dt)
            else:
                arr = data.astype(dt)
            out[e["name"]] = arr.reshape(shape)
        return out
    except TapdemError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise TapdemIOError(f"checkpoint layout is malformed ({type(exc).__name__}: {exc})") from None


# ====================================================================== small helpers


class _Commit(NamedTuple):
    """One decoded commit record."""

    seq: int
    n_rows: int
    n_snapshots: int
    slot: int  # -1: no checkpoint yet; 0: checkpoint/a; 1: checkpoint/b
    ckpt_tap: int
    real_len: int
    int_len: int
    layout_len: int
    layout_crc: int  # zlib.crc32 of the layout bytes: detects a slot reused after this commit

    def encode(self) -> np.ndarray:
        values = np.array(list(self), dtype="<i8")
        check = zlib.crc32(_COMMIT_SALT + values.tobytes())
        return np.append(values, np.int64(check)).astype("<i8")

    @classmethod
    def decode(cls, row: np.ndarray) -> "_Commit | None":
        values = np.asarray(row, dtype="<i8")
        if values.shape != (_COMMIT_FIELDS,):
            return None
        if zlib.crc32(_COMMIT_SALT + values[:-1].tobytes()) != int(values[-1]):
            return None
        commit = cls(*(int(v) for v in values[: len(cls._fields)]))
        return commit if commit.seq >= 1 else None


def _fresh(ds: h5py.Dataset) -> h5py.Dataset:
    """Drop what this process has cached of ``ds`` (SWMR readers only) and return it.

    Needed because HDF5 shares one metadata cache between all handles of a file in a process: a
    file "reopened" while another handle is still open would otherwise show the older extent and
    chunk index. A handle that shares the file with a writer in this process is always current.
    """
    if ds.file.id.get_intent() & h5py.h5f.ACC_SWMR_READ:
        ds.refresh()
    return ds


def _read_commit(f: h5py.File, path: str) -> _Commit:
    try:
        rows = _fresh(f["commit"])[()]
    except (KeyError, OSError, ValueError) as exc:
        raise TapdemIOError(f"{path}: cannot read the commit record ({exc})") from None
    valid = [c for c in (_Commit.decode(r) for r in np.atleast_2d(rows)) if c is not None]
    if not valid:
        raise TapdemIOError(f"{path}: no valid commit record (the file is damaged)")
    return max(valid, key=lambda c: c.seq)


def _check_name(kind: str, name: Any) -> str:
    if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
        raise InputError(f"{kind} name {name!r}: must be a non-empty string without '/'")
    return name


def _to_jsonable(what: str, value: Any) -> Any:
    """A field value as plain JSON data (str, bool, int, float, nested lists), or InputError."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, str):
        return value
    if isinstance(value, (tuple, list, np.ndarray)):
        return [_to_jsonable(what, v) for v in value]
    raise InputError(f"{what}: unsupported value {value!r} (expected a string, number, bool or a tuple of them)")


def _from_jsonable(value: Any) -> Any:
    """Inverse of :func:`_to_jsonable` with lists turned back into tuples."""
    if isinstance(value, list):
        return tuple(_from_jsonable(v) for v in value)
    return value


def _set_attr(attrs: h5py.AttributeManager, name: str, value: Any) -> None:
    """Store a JSON-able value as a native HDF5 attribute if it has a natural form, else as JSON text."""
    if isinstance(value, list):
        arr = np.asarray(value) if value else np.empty(0)
        if arr.dtype.kind in "biuf":
            attrs[name] = arr
            return
        if arr.dtype.kind == "U" and arr.ndim == 1:
            attrs[name] = np.array(value, dtype=h5py.string_dtype())
            return
        attrs[name] = json.dumps(value)
        return
    if isinstance(value, int) and not isinstance(value, bool) and not -(2**63) <= value < 2**63:
        attrs[name] = str(value)
        return
    attrs[name] = value


def _check_fields(what: str, fields: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(fields, Mapping):
        raise InputError(f"{what} must be a dict, got {type(fields).__name__}")
    out = {}
    for k, v in fields.items():
        if not isinstance(k, str) or not k:
            raise InputError(f"{what}: names must be non-empty strings, got {k!r}")
        out[k] = _to_jsonable(f"{what} {k!r}", v)
    return out


def _numeric_dtype(what: str, dtype: Any) -> np.dtype:
    try:
        dt = np.dtype(dtype)
    except TypeError:
        raise InputError(f"{what}: {dtype!r} is not a numpy dtype") from None
    if dt.kind not in "biuf":
        raise InputError(f"{what}: dtype {dt} is not allowed (bool, integer or floating point only)")
    return dt.newbyteorder("<") if dt.itemsize > 1 else dt


def _fsync_dir(path: str) -> None:
    try:
        fd = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class _Lock:
    """An advisory ``flock`` on a run file, held by a writer for as long as it writes.

    The writer holds a *shared* lock (compatible with h5py readers, which take shared locks
    themselves); :meth:`RunWriter.resume` and ``create(overwrite=True)`` need an *exclusive* lock
    before they replace a file, so they refuse while a live writer (or a reader that opened the
    file with HDF5 file locking) has it open. Best effort: file systems without flock are not
    guarded. The descriptor doubles as the handle used for ``fsync``.
    """

    def __init__(self, path: str, exclusive: bool):
        try:
            self.fd: int | None = os.open(path, os.O_RDONLY)
        except OSError as exc:
            raise TapdemIOError(f"{path}: cannot open ({exc.strerror})") from None
        if fcntl is None:
            return
        try:
            fcntl.flock(self.fd, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                self.release()
                raise TapdemIOError(
                    f"{path}: the file is open in another process (a live RunWriter, or a reader "
                    "that opened it with HDF5 file locking); close it first"
                ) from None
            # ENOLCK, EOPNOTSUPP, ...: no locking on this file system; carry on unguarded

    def fsync(self) -> None:
        if self.fd is not None:
            try:
                os.fsync(self.fd)
            except OSError:
                pass

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing the descriptor drops the flock
            self.fd = None


def _tmp_name(path: str, what: str) -> str:
    return f"{path}.{what}-tmp{os.getpid()}"


def _remove_abandoned_copies(path: str) -> None:
    """Delete ``path.resume-tmp<pid>`` files left by resumes that crashed before their rename.

    Called with the exclusive lock on ``path`` held, so no other resume of it can be running.
    """
    folder, base = os.path.split(os.path.abspath(path))
    prefix = f"{base}.resume-tmp"
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if name.startswith(prefix) and name[len(prefix) :].isdigit():
            _remove(os.path.join(folder, name))


def _remove(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


# ====================================================================== reading


def _open_h5_read(path: str) -> h5py.File:
    """Open ``path`` for SWMR reading, with tapdem errors for the foreseeable failures."""
    if not os.path.exists(path):
        raise TapdemIOError(f"{path}: no such file")
    if os.path.isdir(path):
        raise TapdemIOError(f"{path}: is a directory, not a run file")
    try:
        return h5py.File(path, "r", swmr=True, libver=_LIBVER, locking=False)
    except OSError as exc:
        try:
            is_hdf5 = h5py.is_hdf5(path)
        except OSError:
            is_hdf5 = False
        if not is_hdf5:
            raise TapdemIOError(f"{path}: not an HDF5 file (and so not a tapdem run file)") from None
        raise TapdemIOError(f"{path}: cannot open the HDF5 file for reading ({exc})") from None


def _check_schema(f: h5py.File, path: str) -> int:
    name = f.attrs.get("tapdem_schema")
    if isinstance(name, bytes):
        name = name.decode("utf-8", "replace")
    if name != SCHEMA_NAME:
        raise TapdemIOError(
            f"{path}: not a tapdem run file (root attribute tapdem_schema is {name!r}, expected {SCHEMA_NAME!r})"
        )
    version = f.attrs.get("tapdem_schema_version")
    try:
        version = int(version)
    except (TypeError, ValueError):
        raise TapdemIOError(f"{path}: tapdem run file without a valid tapdem_schema_version ({version!r})") from None
    if version > SCHEMA_VERSION:
        raise TapdemIOError(
            f"{path}: written with run-file schema version {version}, this tapdem reads versions up to "
            f"{SCHEMA_VERSION}; upgrade tapdem to read it"
        )
    if version < 1:
        raise TapdemIOError(f"{path}: invalid run-file schema version {version}")
    return version


def _read_text(ds: h5py.Dataset) -> str:
    value = ds[()]
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def _require_len(ds: h5py.Dataset, n: int, path: str) -> h5py.Dataset:
    """``ds``, checked to hold at least ``n`` entries (it may be being extended by a live writer)."""
    if _fresh(ds).shape[0] < n:
        raise TapdemIOError(
            f"{path}: dataset {ds.name} has {ds.shape[0]} entries but {n} are committed (damaged file)"
        )
    return ds


def _read_prefix(ds: h5py.Dataset, n: int, path: str) -> np.ndarray:
    """The first ``n`` (committed) entries of a dataset."""
    return _require_len(ds, n, path)[:n]


def _read_row(ds: h5py.Dataset, k: int, path: str) -> np.ndarray:
    """Entry ``k`` (committed) of a dataset."""
    return _require_len(ds, k + 1, path)[k]


@dataclass(frozen=True)
class _Layout:
    """The fixed part of a run file: what the datasets are (read from the file or given at creation)."""

    namelist: str
    scene_fields: dict[str, Any]
    provenance: dict[str, Any]
    seed: int
    series: dict[str, np.dtype]
    snapshot_fields: dict[str, tuple[np.dtype, tuple[int, ...]]]
    resumes: int = 0

    @classmethod
    def read(cls, f: h5py.File, path: str) -> "_Layout":
        try:
            series = {name: ds.dtype for name, ds in f["series"].items()}
            snaps = {
                name: (ds.dtype, tuple(ds.shape[1:])) for name, ds in f["snapshots"].items() if name != "tap"
            }
            return cls(
                namelist=_read_text(f["scene/namelist"]),
                scene_fields={k: _from_jsonable(v) for k, v in json.loads(_read_text(f["scene/fields_json"])).items()},
                provenance={
                    k: _from_jsonable(v) for k, v in json.loads(_read_text(f["provenance/fields_json"])).items()
                },
                seed=int(f.attrs["seed"]),
                series=series,
                snapshot_fields=snaps,
                resumes=int(f.attrs.get("resumes", 0)),
            )
        except (KeyError, OSError, ValueError, TypeError) as exc:
            raise TapdemIOError(
                f"{path}: incomplete or damaged tapdem run file ({type(exc).__name__}: {exc})"
            ) from None


#: What a checkpoint is read as: (tap, state, meta).
Checkpoint = tuple[int, dict[str, np.ndarray], dict[str, Any]]


def _read_checkpoint(f: h5py.File, commit: _Commit, path: str) -> Checkpoint | None:
    if commit.slot < 0:
        return None
    try:
        g = f[f"checkpoint/{_SLOTS[commit.slot]}"]
        layout = _read_prefix(g["layout"], commit.layout_len, path)
        if zlib.crc32(layout.tobytes()) != commit.layout_crc:
            raise _ChecksumError(
                f"{path}: checkpoint at tap {commit.ckpt_tap}: the layout in slot {_SLOTS[commit.slot]} does not "
                "match its checksum (overwritten by a newer checkpoint since the commit was read, or damaged)"
            )
        real = _read_prefix(g["real"], commit.real_len, path)
        integer = _read_prefix(g["int"], commit.int_len, path)
    except TapdemError:
        raise
    except (KeyError, OSError, ValueError) as exc:
        raise TapdemIOError(f"{path}: cannot read checkpoint slot {_SLOTS[commit.slot]} ({exc})") from None
    try:
        state = unpack_state(real, integer, layout)
        meta = unpack_meta(layout)
    except _ChecksumError as exc:
        raise _ChecksumError(f"{path}: checkpoint at tap {commit.ckpt_tap}: {exc}") from None
    except TapdemIOError as exc:
        raise TapdemIOError(f"{path}: checkpoint at tap {commit.ckpt_tap}: {exc}") from None
    return commit.ckpt_tap, state, meta


class RunFile:
    """A run file opened for reading; see :func:`open_run`.

    Everything reflects the commit record read at open time (or at the last :meth:`refresh`):
    ``n_taps`` finished taps, their ``series``, the snapshots and the checkpoint committed by then.
    """

    def __init__(self, path: str | os.PathLike):
        self._path = os.fspath(path)
        self._f: h5py.File | None = None
        self._load()

    # ------------------------------------------------------------------ loading

    def _load(self) -> None:
        f = _open_h5_read(self._path)
        try:
            self._schema_version = _check_schema(f, self._path)
            commit = _read_commit(f, self._path)  # before anything else: metadata read later is newer
            layout = _Layout.read(f, self._path)
            try:
                series = {
                    name: _read_prefix(f["series"][name], commit.n_rows, self._path) for name in layout.series
                }
                taps = np.asarray(_read_prefix(f["snapshots/tap"], commit.n_snapshots, self._path), dtype=np.int64)
            except TapdemError:
                raise
            except (KeyError, OSError, ValueError) as exc:
                raise TapdemIOError(f"{self._path}: cannot read the per-tap data ({exc})") from None
        except BaseException:
            f.close()
            raise
        if self._f is not None:
            self._f.close()
        self._f, self._commit, self._layout = f, commit, layout
        self._series = MappingProxyType(series)
        self._snapshot_taps = taps

    def refresh(self) -> None:
        """Re-read the commit record and everything it covers (to follow a run that is still being written).

        The file is reopened, so this also picks up a file replaced by :meth:`RunWriter.resume`
        (after which ``n_taps`` can be smaller than before: the rows after the checkpoint are gone).
        """
        self._require_open()
        self._load()

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> "RunFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._f is None else f"{self.n_taps} taps, {len(self._snapshot_taps)} snapshots"
        return f"<tapdem RunFile {self._path!r}: {state}>"

    def _require_open(self) -> h5py.File:
        if self._f is None:
            raise StateError(f"{self._path}: the run file is closed")
        return self._f

    # ------------------------------------------------------------------ contents

    @property
    def path(self) -> str:
        return self._path

    @property
    def schema_version(self) -> int:
        """Schema version the file was written with."""
        return self._schema_version

    @property
    def n_taps(self) -> int:
        """Number of committed (finished) taps: the length of every series."""
        return self._commit.n_rows

    @property
    def has_checkpoint(self) -> bool:
        """Whether a checkpoint was committed (a run file made by :class:`tapdem.Run` has one from
        tap 0 on, unless it was cut between its creation and that first checkpoint)."""
        return self._commit.slot >= 0

    @property
    def series(self) -> Mapping[str, np.ndarray]:
        """Read-only mapping ``name -> array`` of the per-tap observables (element k is tap k + 1)."""
        return self._series

    @property
    def snapshot_taps(self) -> np.ndarray:
        """Taps at which a snapshot was committed, ascending (a copy)."""
        return self._snapshot_taps.copy()

    @property
    def snapshot_fields(self) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
        """``name -> (dtype, shape)`` of each field of a snapshot."""
        return dict(self._layout.snapshot_fields)

    def snapshot(self, tap: int) -> dict[str, np.ndarray]:
        """The snapshot taken at ``tap``: ``field name -> array``.

        Raises
        ------
        SnapshotNotFoundError
            (a :class:`tapdem.TapdemIOError` and a :class:`KeyError`) if there is no snapshot at
            ``tap``; the message lists the taps that have one.
        """
        f = self._require_open()
        hits = np.flatnonzero(self._snapshot_taps == int(tap))
        if hits.size == 0:
            taps = self._snapshot_taps.tolist()
            listed = ", ".join(map(str, taps[:20])) + (f", ... ({len(taps)} in all)" if len(taps) > 20 else "")
            raise SnapshotNotFoundError(
                f"{self._path}: no snapshot at tap {tap}; snapshots exist at taps: {listed or 'none'}"
            )
        k = int(hits[0])
        try:
            return {name: _read_row(f["snapshots"][name], k, self._path) for name in self._layout.snapshot_fields}
        except (KeyError, OSError, ValueError) as exc:
            raise TapdemIOError(f"{self._path}: cannot read the snapshot at tap {tap} ({exc})") from None

    def checkpoint(self) -> Checkpoint | None:
        """The committed checkpoint as ``(tap, state, meta)``, or None if the run has none yet.

        If a live writer has meanwhile reused the slot (two newer checkpoints were committed since
        the last :meth:`refresh`), the file is refreshed and the newest checkpoint is returned.
        """
        self._require_open()
        for attempt in range(5):
            try:
                return _read_checkpoint(self._f, self._commit, self._path)
            except _ChecksumError:
                if attempt == 4:
                    raise
                self.refresh()
        return None  # pragma: no cover

    @property
    def seed(self) -> int:
        return self._layout.seed

    @property
    def provenance(self) -> dict[str, Any]:
        """The provenance dict given at creation (tuples for sequences)."""
        return dict(self._layout.provenance)

    @property
    def namelist(self) -> str:
        """The scene's full namelist text."""
        return self._layout.namelist

    @property
    def scene_fields(self) -> dict[str, Any]:
        """The scene fields given at creation, with exactly their values (tuples for sequences)."""
        return dict(self._layout.scene_fields)

    @property
    def scene(self):
        """The scene, rebuilt from the stored namelist text (:meth:`tapdem.Scene.from_namelist_text`)."""
        from .scene import Scene

        return Scene.from_namelist_text(self._layout.namelist)

    @property
    def resumes(self) -> int:
        """How many times the run was resumed with :meth:`RunWriter.resume`."""
        return self._layout.resumes


def open_run(path: str | os.PathLike) -> RunFile:
    """Open a run file for reading: complete, still being written, or left behind by a crash.

    A kept series file (``.tsv``, :mod:`tapdem.seriesfile`) opens as a read-only
    :class:`tapdem.seriesfile.SeriesRun`: the same series, seed, namelist and provenance, no
    snapshots and no checkpoint.

    Raises
    ------
    tapdem.TapdemIOError
        No such file, not an HDF5 file, not a tapdem run file, a newer schema version, or damage;
        the message names the file.
    """
    from .seriesfile import SERIES_SUFFIX, SeriesRun

    if os.fspath(path).endswith(SERIES_SUFFIX):
        return SeriesRun(path)  # type: ignore[return-value]
    return RunFile(path)


# ====================================================================== writing


def _build_skeleton(tmp: str, layout: _Layout) -> h5py.File:
    """Create a new file at ``tmp`` with every group, dataset and attribute (no rows yet)."""
    f = h5py.File(tmp, "w", libver=_LIBVER, track_order=True, locking=False)
    try:
        f.attrs["tapdem_schema"] = SCHEMA_NAME
        f.attrs["tapdem_schema_version"] = np.int64(SCHEMA_VERSION)
        f.attrs["seed"] = np.int64(layout.seed)
        f.attrs["resumes"] = np.int64(layout.resumes)

        strdt = h5py.string_dtype("utf-8")
        scene = f.create_group("scene", track_order=True)
        scene.create_dataset("namelist", data=layout.namelist, dtype=strdt)
        scene.create_dataset("fields_json", data=json.dumps(layout.scene_fields), dtype=strdt)
        prov = f.create_group("provenance", track_order=True)
        prov.create_dataset("fields_json", data=json.dumps(layout.provenance), dtype=strdt)
        for what, group, fields in (
            ("scene_fields", scene, layout.scene_fields),
            ("provenance", prov, layout.provenance),
        ):
            for k, v in fields.items():
                try:
                    _set_attr(group.attrs, k, v)
                except (OSError, ValueError, TypeError) as exc:
                    raise InputError(f"{what} {k!r}: cannot be stored as an HDF5 attribute ({exc})") from None

        series = f.create_group("series", track_order=True)
        for name, dt in layout.series.items():
            series.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(_SERIES_CHUNK,), dtype=dt)

        snaps = f.create_group("snapshots", track_order=True)
        snaps.create_dataset("tap", shape=(0,), maxshape=(None,), chunks=(_SERIES_CHUNK,), dtype="<i8")
        for name, (dt, shape) in layout.snapshot_fields.items():
            snaps.create_dataset(
                name,
                shape=(0, *shape),
                maxshape=(None, *shape),
                chunks=(1, *shape),
                dtype=dt,
                compression="gzip",
                compression_opts=_SNAPSHOT_GZIP,
                shuffle=True,
            )

        ckpt = f.create_group("checkpoint", track_order=True)
        for slot in _SLOTS:
            g = ckpt.create_group(slot, track_order=True)
            g.create_dataset("real", shape=(0,), maxshape=(None,), chunks=(_BUFFER_CHUNK,), dtype="<f8")
            g.create_dataset("int", shape=(0,), maxshape=(None,), chunks=(_BUFFER_CHUNK,), dtype="<i8")
            g.create_dataset("layout", shape=(0,), maxshape=(None,), chunks=(_LAYOUT_CHUNK,), dtype="u1")
            g.create_dataset("length", data=np.full(4, -1, dtype="<i8"))
        f.create_dataset("commit", data=np.zeros((2, _COMMIT_FIELDS), dtype="<i8"))
    except BaseException:
        f.close()
        _remove(tmp)
        raise
    return f


class RunWriter:
    """Writes one run file; create it with :meth:`create` or reopen one with :meth:`resume`.

    Every method commits before it returns: when ``append_tap``, ``write_snapshot`` or
    ``write_checkpoint`` has returned, a reader in another process sees the new data, and a crash
    cannot take it away. Not thread-safe; one writer per file (guarded by an advisory lock).
    """

    def __init__(self, f: h5py.File, path: str, layout: _Layout, commit: _Commit, last_snapshot_tap: int, lock: _Lock):
        """Internal: use :meth:`create` or :meth:`resume`."""
        self._f: h5py.File | None = f
        self._path = path
        self._layout = layout
        self._commit = commit
        self._last_snapshot_tap = last_snapshot_tap
        self._lock = lock
        self._series = {name: f["series"][name] for name in layout.series}
        self._snaps = {name: f["snapshots"][name] for name in layout.snapshot_fields}
        self._snap_tap = f["snapshots/tap"]
        self._commit_ds = f["commit"]

    # ------------------------------------------------------------------ opening

    @classmethod
    def create(
        cls,
        path: str | os.PathLike,
        *,
        namelist: str,
        scene_fields: Mapping[str, Any],
        provenance: Mapping[str, Any],
        seed: int,
        series: Mapping[str, Any],
        snapshot_fields: Mapping[str, tuple[Any, tuple[int, ...]]],
        overwrite: bool = False,
    ) -> "RunWriter":
        """Create a new run file, atomically: ``path`` appears only once the file is complete.

        Parameters
        ----------
        path
            The file to create.
        namelist
            Full namelist text of the scene (:meth:`tapdem.Scene.to_namelist_text`).
        scene_fields
            ``name -> value`` (string, number, bool, or tuples of them), stored as attributes of
            ``/scene`` and, exactly, as JSON.
        provenance
            ``name -> value`` as for ``scene_fields`` (version, git commit, host, command line...).
        seed
            Random seed of the run (root attribute ``seed``).
        series
            ``name -> dtype`` of each per-tap observable (bool, integer or floating point).
        snapshot_fields
            ``name -> (dtype, shape)`` of each snapshot array, e.g. ``{"positions": (np.float64, (N, 3))}``.
        overwrite
            Replace an existing file at ``path`` (refused while another process has it open).

        Raises
        ------
        tapdem.TapdemIOError
            ``path`` exists and ``overwrite`` is false, or the file cannot be written.
        tapdem.InputError
            A name, dtype, shape or field value is not allowed.
        """
        path = os.fspath(path)
        if not isinstance(namelist, str):
            raise InputError(f"namelist must be a string (the namelist text), got {type(namelist).__name__}")
        try:
            seed_value = int(seed)
        except (TypeError, ValueError):
            raise InputError(f"seed must be an integer, got {seed!r}") from None
        if seed_value != seed or not -(2**63) <= seed_value < 2**63:
            raise InputError(f"seed must be a 64-bit integer, got {seed!r}")
        if not isinstance(series, Mapping) or not isinstance(snapshot_fields, Mapping):
            raise InputError("series and snapshot_fields must be dicts")
        series_dt = {_check_name("series", k): _numeric_dtype(f"series {k!r}", v) for k, v in series.items()}
        snaps: dict[str, tuple[np.dtype, tuple[int, ...]]] = {}
        for k, spec in snapshot_fields.items():
            _check_name("snapshot field", k)
            if k == "tap":
                raise InputError("snapshot field name 'tap' is reserved (snapshots/tap holds the tap numbers)")
            try:
                dt, shape = spec
                shape = (shape,) if isinstance(shape, (int, np.integer)) else tuple(int(s) for s in shape)
            except (TypeError, ValueError):
                raise InputError(f"snapshot field {k!r}: expected (dtype, shape), got {spec!r}") from None
            if any(s < 1 for s in shape):
                raise InputError(f"snapshot field {k!r}: every dimension of the shape must be >= 1, got {shape}")
            snaps[k] = (_numeric_dtype(f"snapshot field {k!r}", dt), shape)
        layout = _Layout(
            namelist=namelist,
            scene_fields=_check_fields("scene_fields", scene_fields),
            provenance=_check_fields("provenance", provenance),
            seed=seed_value,
            series=series_dt,
            snapshot_fields=snaps,
        )

        guard = None
        if os.path.lexists(path):
            if not overwrite:
                raise TapdemIOError(f"{path}: file exists (pass overwrite=True to replace it)")
            if os.path.isfile(path):
                guard = _Lock(path, exclusive=True)  # refuse to pull a file from under a live writer
        try:
            commit = _Commit(1, n_rows=0, n_snapshots=0, slot=-1, ckpt_tap=0, real_len=0, int_len=0, layout_len=0,
                             layout_crc=0)
            return cls._finish(path, _tmp_name(path, "create"), layout, commit, -1, copy_from=None, overwrite=overwrite)
        finally:
            if guard is not None:
                guard.release()

    @classmethod
    def resume(cls, path: str | os.PathLike) -> "RunWriter":
        """Reopen a run for appending, from its last committed checkpoint.

        Works on a file closed cleanly and on one left by a crashed writer. Series rows after the
        checkpoint's tap and snapshots at later taps are discarded, so ``n_taps`` equals the
        checkpoint tap and the next :meth:`append_tap` writes the row of tap ``checkpoint tap + 1``.

        The file is rewritten (committed data copied to ``path + '.resume-tmp<pid>'``, synced, then
        renamed over ``path``): HDF5 cannot reopen a crashed SWMR file for writing in place, and
        the original stays intact until the atomic rename.

        Raises
        ------
        tapdem.TapdemIOError
            The file cannot be read, has no checkpoint, or is open in another process.
        """
        path = os.fspath(path)
        _open_h5_read(path).close()  # the "no such file" / "not HDF5" errors, before locking
        # Lock first, then read: while we hold the exclusive lock nobody else can replace the file,
        # so what we copy is what we replace.
        guard = _Lock(path, exclusive=True)
        try:
            src = _open_h5_read(path)
        except BaseException:
            guard.release()
            raise
        try:
            if not os.path.samestat(os.fstat(guard.fd), os.stat(path)):
                raise TapdemIOError(f"{path}: the file was replaced while resuming it; try again")
            _check_schema(src, path)
            _remove_abandoned_copies(path)
            commit = _read_commit(src, path)
            if commit.slot < 0:
                raise TapdemIOError(f"{path}: the run has no checkpoint, so it cannot be resumed")
            old = _Layout.read(src, path)
            layout = dataclasses.replace(old, resumes=old.resumes + 1)
            taps = np.asarray(_read_prefix(src["snapshots/tap"], commit.n_snapshots, path), dtype=np.int64)
            n_snaps = int(np.count_nonzero(taps <= commit.ckpt_tap))
            new = commit._replace(seq=1, n_rows=commit.ckpt_tap, n_snapshots=n_snaps, slot=0)
            last = int(taps[n_snaps - 1]) if n_snaps else -1
            tmp = _tmp_name(path, "resume")
            return cls._finish(path, tmp, layout, new, last, copy_from=(src, commit), overwrite=True)
        except TapdemError:
            raise
        except (KeyError, OSError, ValueError) as exc:
            raise TapdemIOError(f"{path}: cannot resume the run ({type(exc).__name__}: {exc})") from None
        finally:
            src.close()
            guard.release()

    @classmethod
    def _finish(
        cls,
        path: str,
        tmp: str,
        layout: _Layout,
        commit: _Commit,
        last_snapshot_tap: int,
        copy_from: tuple[h5py.File, _Commit] | None,
        overwrite: bool,
    ) -> "RunWriter":
        """Build the file at ``tmp`` (copying committed data if resuming), switch on SWMR, rename to ``path``."""
        try:
            f = _build_skeleton(tmp, layout)
        except OSError as exc:
            raise TapdemIOError(f"{path}: cannot create the run file ({exc})") from None
        lock = None
        try:
            if copy_from is not None:
                _copy_committed(copy_from[0], copy_from[1], f, commit, layout, path)
            f["commit"][commit.seq % 2] = commit.encode()
            f.swmr_mode = True  # from here on: only writes into existing datasets
            f.flush()
            lock = _Lock(tmp, exclusive=False)
            lock.fsync()
            if not overwrite and os.path.lexists(path):
                raise TapdemIOError(f"{path}: file exists (pass overwrite=True to replace it)")
            os.replace(tmp, path)
            _fsync_dir(path)
        except BaseException as exc:
            f.close()
            if lock is not None:
                lock.release()
            _remove(tmp)
            if isinstance(exc, OSError) and not isinstance(exc, TapdemError):
                raise TapdemIOError(f"{path}: cannot write the run file ({exc})") from None
            raise
        return cls(f, path, layout, commit, last_snapshot_tap, lock)

    # ------------------------------------------------------------------ state

    @property
    def path(self) -> str:
        return self._path

    @property
    def n_taps(self) -> int:
        """Number of committed series rows (finished taps)."""
        return self._commit.n_rows

    @property
    def n_snapshots(self) -> int:
        return self._commit.n_snapshots

    @property
    def series_names(self) -> tuple[str, ...]:
        return tuple(self._layout.series)

    @property
    def snapshot_fields(self) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
        return dict(self._layout.snapshot_fields)

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._f is None else f"{self.n_taps} taps, {self.n_snapshots} snapshots"
        return f"<tapdem RunWriter {self._path!r}: {state}>"

    def close(self) -> None:
        """Flush, close and fsync the file (idempotent). Committed data is already safe before this."""
        if self._f is None:
            return
        f, self._f = self._f, None
        try:
            f.close()
            self._lock.fsync()
        except OSError as exc:
            raise TapdemIOError(f"{self._path}: error while closing the run file ({exc})") from None
        finally:
            self._lock.release()

    def _require_open(self) -> h5py.File:
        if self._f is None:
            raise StateError(f"{self._path}: the run writer is closed")
        return self._f

    def _commit_now(self, **changes: int) -> None:
        """Flush the data written so far, then write and flush the next commit record."""
        f = self._require_open()
        new = self._commit._replace(seq=self._commit.seq + 1, **changes)
        try:
            f.flush()
            self._commit_ds[new.seq % 2] = new.encode()
            f.flush()
        except OSError as exc:
            raise TapdemIOError(f"{self._path}: cannot commit to the run file ({exc})") from None
        self._commit = new

    # ------------------------------------------------------------------ writing

    def append_tap(self, row: Mapping[str, Any]) -> None:
        """Append the values of one finished tap (row ``n_taps``, i.e. tap ``n_taps + 1``) and commit.

        Parameters
        ----------
        row
            ``series name -> scalar``, with exactly the series names given at creation.

        Raises
        ------
        tapdem.TapdemIOError
            Missing or unknown names (both are listed), or a value that is not a scalar of a
            compatible type (a float for an integer series, an out-of-range integer).
        """
        self._require_open()
        if not isinstance(row, Mapping):
            raise TapdemIOError(f"{self._path}: append_tap expects a dict of series values, got {type(row).__name__}")
        missing = [k for k in self._layout.series if k not in row]
        unknown = [k for k in row if k not in self._layout.series]
        if missing or unknown:
            parts = []
            if missing:
                parts.append(f"missing {', '.join(map(repr, missing))}")
            if unknown:
                parts.append(f"unknown {', '.join(map(repr, unknown))}")
            raise TapdemIOError(
                f"{self._path}: append_tap row does not match the series of this run ({'; '.join(parts)}); "
                f"expected exactly: {', '.join(self._layout.series)}"
            )
        values = {name: self._scalar(name, row[name], dt) for name, dt in self._layout.series.items()}
        n = self._commit.n_rows
        try:
            for name, value in values.items():
                ds = self._series[name]
                ds.resize((n + 1,))
                ds[n] = value
        except OSError as exc:
            raise TapdemIOError(f"{self._path}: cannot write tap {n + 1} ({exc})") from None
        self._commit_now(n_rows=n + 1)

    def _scalar(self, name: str, value: Any, dt: np.dtype) -> np.generic:
        v = np.asarray(value)
        if v.shape != () or v.dtype.kind not in "biuf" or (dt.kind in "biu" and v.dtype.kind == "f"):
            raise TapdemIOError(
                f"{self._path}: series {name!r} ({dt}) needs "
                f"{'a number' if dt.kind == 'f' else 'an integer'} scalar, got {value!r}"
            )
        out = v.astype(dt)
        if dt.kind in "iu" and out != v:
            raise TapdemIOError(f"{self._path}: series {name!r} ({dt}): {value!r} is out of range")
        return out[()]

    def write_snapshot(self, tap: int, arrays: Mapping[str, Any]) -> None:
        """Store a snapshot taken at ``tap`` and commit.

        Parameters
        ----------
        tap
            Must be after the previous snapshot's tap and at most ``n_taps`` (0 = the initial state).
        arrays
            ``field name -> array`` with the shapes given at creation (values are cast to the field
            dtype if that is safe within the same kind). Fields not given are stored as NaN
            (floating point) or 0 (integer and bool).

        Raises
        ------
        tapdem.TapdemIOError
            Unknown field names, a wrong shape or an incompatible dtype (the message says which).
        tapdem.StateError
            ``tap`` is out of order.
        """
        self._require_open()
        tap = int(tap)
        if tap <= self._last_snapshot_tap or tap > self._commit.n_rows:
            raise StateError(
                f"{self._path}: snapshot tap {tap} out of order: must be after the last snapshot "
                f"(tap {self._last_snapshot_tap}) and at most the number of finished taps ({self._commit.n_rows})"
            )
        unknown = [k for k in arrays if k not in self._layout.snapshot_fields]
        if unknown:
            raise TapdemIOError(
                f"{self._path}: unknown snapshot field(s) {', '.join(map(repr, unknown))}; "
                f"this run stores: {', '.join(self._layout.snapshot_fields) or 'none'}"
            )
        data = {}
        for name, (dt, shape) in self._layout.snapshot_fields.items():
            if name not in arrays:
                data[name] = np.full(shape, np.nan if dt.kind == "f" else 0, dtype=dt)
                continue
            a = np.asarray(arrays[name])
            if a.shape != shape:
                raise TapdemIOError(f"{self._path}: snapshot field {name!r} must have shape {shape}, got {a.shape}")
            if not np.can_cast(a.dtype, dt, casting="same_kind"):
                raise TapdemIOError(f"{self._path}: snapshot field {name!r} ({dt}) cannot take {a.dtype} values")
            data[name] = a.astype(dt, copy=False)
        k = self._commit.n_snapshots
        try:
            for name, a in data.items():
                ds = self._snaps[name]
                ds.resize((k + 1, *ds.shape[1:]))
                ds[k] = a
            self._snap_tap.resize((k + 1,))
            self._snap_tap[k] = tap
        except OSError as exc:
            raise TapdemIOError(f"{self._path}: cannot write the snapshot at tap {tap} ({exc})") from None
        self._commit_now(n_snapshots=k + 1)
        self._last_snapshot_tap = tap

    def write_checkpoint(self, tap: int, state: Mapping[str, Any], meta: Mapping[str, Any] | None = None) -> None:
        """Store the full simulation state after ``tap`` taps and commit it (crash-safe).

        The state is packed with :func:`pack_state` into the checkpoint slot that is not current;
        only after that is flushed does the commit record switch slots, so a crash at any moment
        leaves either the previous or the new checkpoint.

        Parameters
        ----------
        tap
            Must equal ``n_taps`` (the checkpoint is the state after the last committed tap).
        state
            ``name -> array`` (see :func:`pack_state` for the allowed dtypes).
        meta
            Small JSON-serializable dict (e.g. ``{"tap": 10, "time": 5.2, "rng": ...}``).

        Raises
        ------
        tapdem.StateError
            ``tap`` is not ``n_taps``.
        tapdem.InputError
            The state or meta cannot be packed.
        """
        self._require_open()
        if int(tap) != self._commit.n_rows:
            raise StateError(
                f"{self._path}: checkpoint tap {tap} must equal the number of committed taps ({self._commit.n_rows})"
            )
        real, integer, layout = pack_state(state, meta)
        target = 1 - self._commit.slot if self._commit.slot >= 0 else 0
        g = self._f[f"checkpoint/{_SLOTS[target]}"]
        try:
            for ds, buf in ((g["real"], real), (g["int"], integer), (g["layout"], np.frombuffer(layout, np.uint8))):
                if ds.shape[0] < buf.size:  # grow only: the slot keeps its largest size
                    ds.resize((buf.size,))
                if buf.size:
                    ds[: buf.size] = buf
            g["length"][...] = np.array([tap, real.size, integer.size, len(layout)], dtype="<i8")
        except OSError as exc:
            raise TapdemIOError(f"{self._path}: cannot write the checkpoint at tap {tap} ({exc})") from None
        self._commit_now(
            slot=target,
            ckpt_tap=int(tap),
            real_len=int(real.size),
            int_len=int(integer.size),
            layout_len=len(layout),
            layout_crc=zlib.crc32(layout),
        )

    def checkpoint(self) -> Checkpoint | None:
        """The last committed checkpoint as ``(tap, state, meta)``, or None."""
        f = self._require_open()
        return _read_checkpoint(f, self._commit, self._path)


def _copy_snapshots(s: h5py.Dataset, d: h5py.Dataset, k: int) -> None:
    """Copy the first ``k`` snapshots (one per chunk) of ``s`` into ``d``.

    The compressed chunks are copied as they are when both datasets store them the same way (fast:
    no gzip round trip); otherwise, one snapshot at a time, decoded and encoded again.
    """
    d.resize((k, *d.shape[1:]))
    same = (s.dtype, s.chunks, s.compression, s.shuffle, s.fletcher32) == (
        d.dtype,
        d.chunks,
        d.compression,
        d.shuffle,
        d.fletcher32,
    )
    if same and s.chunks is not None and s.chunks[0] == 1:
        try:
            for i in range(k):
                offset = (i,) + (0,) * (s.ndim - 1)
                mask, chunk = s.id.read_direct_chunk(offset)
                d.id.write_direct_chunk(offset, chunk, mask)
            return
        except Exception:  # no direct chunk access in this HDF5/h5py: copy the values instead
            pass
    for i in range(k):  # one snapshot at a time: bounded memory
        d[i] = s[i]


def _copy_committed(src: h5py.File, commit: _Commit, dst: h5py.File, new: _Commit, layout: _Layout, path: str) -> None:
    """Copy what ``new`` keeps of the committed data of ``src`` into the fresh skeleton ``dst``."""
    try:
        for name in layout.series:
            data = _read_prefix(src["series"][name], new.n_rows, path)
            dst["series"][name].resize((new.n_rows,))
            if new.n_rows:
                dst["series"][name][:] = data
        k = new.n_snapshots
        dst["snapshots/tap"].resize((k,))
        if k:
            dst["snapshots/tap"][:] = _read_prefix(src["snapshots/tap"], k, path)
        for name in layout.snapshot_fields:
            _copy_snapshots(_require_len(src["snapshots"][name], k, path), dst["snapshots"][name], k)
        g_src = src[f"checkpoint/{_SLOTS[commit.slot]}"]
        g_dst = dst["checkpoint/a"]
        for name, n in (("real", new.real_len), ("int", new.int_len), ("layout", new.layout_len)):
            buf = _read_prefix(g_src[name], n, path)
            g_dst[name].resize((n,))
            if n:
                g_dst[name][:] = buf
        g_dst["length"][...] = np.array([new.ckpt_tap, new.real_len, new.int_len, new.layout_len], dtype="<i8")
        # verify the copy before it replaces the original
        _read_checkpoint(dst, new, path)
    except TapdemError:
        raise
    except (KeyError, OSError, ValueError) as exc:
        raise TapdemIOError(f"{path}: cannot copy the committed data for resuming ({exc})") from None
