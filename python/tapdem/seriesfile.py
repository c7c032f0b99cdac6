"""A run's per-tap series as an append-only text file: the form in which a repository keeps a run.

A kept realization (docs/reproduce/README.md, "What the repository keeps") is a series file
``seed<S>.tsv`` and, while its campaign may continue, the compact run file ``seed<S>.h5`` beside it
with the one checkpoint to resume from. The series file is text so that a continuation *appends*
its new taps and git stores the difference, where a rewritten HDF5 file is a new copy of the whole.

The format (version 1)::

    # tapdem-series 1 {"seed": 1, "namelist": "...", "provenance": {...}, "dtypes": {"tap": "int64", ...}}
    tap<TAB>solids_fraction<TAB>...
    1<TAB>0.61234567890123<TAB>...

One header line of JSON (the run's seed, namelist and creation provenance, and each column's
dtype), one line of column names, then one line per finished tap. A float is written as Python's
shortest repr that reads back to the same double (``nan`` for NaN), an integer as an integer, so
the file reads back bit for bit. :func:`open_run` opens such a file as a read-only
:class:`SeriesRun` (series, seed, provenance, namelist; no snapshots, no checkpoint).
"""

from __future__ import annotations

import json
import os
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from .errors import TapdemIOError

__all__ = ["SERIES_SUFFIX", "SeriesRun", "series_path", "write_series", "read_series_header"]

SERIES_SUFFIX = ".tsv"
_MAGIC = "# tapdem-series"
_VERSION = 1


def series_path(run_path: str) -> str:
    """The series file beside a run file ``.../seed<S>.h5`` (``.../seed<S>.tsv``)."""
    root, _ = os.path.splitext(os.fspath(run_path))
    return root + SERIES_SUFFIX


def _cell(x: Any, kind: str) -> str:
    if kind == "i":
        return str(int(x))
    return repr(float(x))


def _header(seed: int, namelist: str, provenance: Mapping[str, Any], dtypes: Mapping[str, np.dtype]) -> str:
    from .runfile import _to_jsonable

    doc = {"seed": int(seed), "namelist": namelist,
           "provenance": {k: _to_jsonable(f"provenance {k}", v) for k, v in provenance.items()},
           "dtypes": {k: np.dtype(v).str for k, v in dtypes.items()}}
    return f"{_MAGIC} {_VERSION} {json.dumps(doc, sort_keys=False, allow_nan=True)}\n"


def _rows(series: Mapping[str, np.ndarray], kinds: Mapping[str, str], start: int, stop: int) -> list[str]:
    names = list(series)
    cols = [np.asarray(series[n]) for n in names]
    return ["\t".join(_cell(c[k], kinds[n]) for n, c in zip(names, cols)) + "\n" for k in range(start, stop)]


def read_series_header(path: str) -> dict[str, Any]:
    """The header of a series file: ``seed``, ``namelist``, ``provenance``, ``dtypes``, ``columns``."""
    try:
        with open(path, encoding="utf-8") as fh:
            first = fh.readline()
            names = fh.readline().rstrip("\n").split("\t")
    except FileNotFoundError:
        raise TapdemIOError(f"{path}: no such series file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TapdemIOError(f"{path}: cannot read the series file ({exc})") from None
    if not first.startswith(_MAGIC + " "):
        raise TapdemIOError(f"{path}: not a tapdem series file (its first line does not start with '{_MAGIC}')")
    try:
        version_text, doc_text = first[len(_MAGIC) + 1:].split(" ", 1)
        version = int(version_text)
        doc = json.loads(doc_text)
    except ValueError as exc:
        raise TapdemIOError(f"{path}: damaged series header ({exc})") from None
    if version > _VERSION:
        raise TapdemIOError(f"{path}: series file version {version}; this tapdem reads versions up to {_VERSION}")
    if names != list(doc["dtypes"]):
        raise TapdemIOError(f"{path}: the column line does not match the header's columns")
    doc["columns"] = names
    return doc


def write_series(path: str, *, seed: int, namelist: str, provenance: Mapping[str, Any],
                 series: Mapping[str, np.ndarray]) -> str:
    """Write or extend the series file ``path`` with the rows of ``series`` (every column the same length).

    Returns what was done: ``"unchanged"`` (the file already holds exactly these rows),
    ``"appended N"`` (the file held the first rows, the rest were appended), ``"written"`` (a new
    file, or one whose header or rows differ from these: another trajectory, rewritten whole).
    A file holding *more* rows than ``series`` is left alone (``"ahead"``): the caller keeps the
    longer record of the same trajectory. Appends are flushed and fsynced; a rewrite goes
    through a temporary file.
    """
    from .runfile import _fsync_dir

    dtypes = {k: np.asarray(v).dtype for k, v in series.items()}
    kinds = {k: ("i" if np.issubdtype(dt, np.integer) or dt == np.bool_ else "f") for k, dt in dtypes.items()}
    n = len(next(iter(series.values()))) if series else 0
    head = _header(seed, namelist, provenance, dtypes)
    names_line = "\t".join(series) + "\n"
    if os.path.exists(path):
        with open(path, encoding="utf-8") as fh:
            old_head, old_names = fh.readline(), fh.readline()
            old_rows = fh.readlines()
        if old_head == head and old_names == names_line and all(r.endswith("\n") for r in old_rows):
            k = len(old_rows)
            if k >= n and old_rows[:n] == _rows(series, kinds, 0, n):
                return "ahead" if k > n else "unchanged"
            if k < n and old_rows == _rows(series, kinds, 0, k):
                with open(path, "a", encoding="utf-8") as fh:
                    fh.writelines(_rows(series, kinds, k, n))
                    fh.flush()
                    os.fsync(fh.fileno())
                return f"appended {n - k}"
    tmp = f"{path}.tmp{os.getpid()}"
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(head)
        fh.write(names_line)
        fh.writelines(_rows(series, kinds, 0, n))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(os.path.dirname(os.path.abspath(path)))
    return "written"


class SeriesRun:
    """A series file opened for reading (:func:`tapdem.open_run` on a ``.tsv`` path): a kept run's
    per-tap series, seed, namelist and provenance. It has no snapshot and no checkpoint."""

    def __init__(self, path: str | os.PathLike):
        self._path = os.fspath(path)
        doc = read_series_header(self._path)
        columns = doc["columns"]
        dtypes = {k: np.dtype(v) for k, v in doc["dtypes"].items()}
        try:
            with open(self._path, encoding="utf-8") as fh:
                lines = fh.readlines()[2:]
            cells = [line.rstrip("\n").split("\t") for line in lines if line.strip()]
            if any(len(c) != len(columns) for c in cells):
                raise ValueError("a row has another number of cells than there are columns")
            series = {}
            for j, name in enumerate(columns):
                if np.issubdtype(dtypes[name], np.integer) or dtypes[name] == np.bool_:
                    series[name] = np.array([int(c[j]) for c in cells], dtype=dtypes[name])
                else:
                    series[name] = np.array([float(c[j]) for c in cells], dtype=dtypes[name])
        except ValueError as exc:
            raise TapdemIOError(f"{self._path}: damaged series row ({exc})") from None
        from .runfile import _from_jsonable

        self._series = MappingProxyType(series)
        self._seed = int(doc["seed"])
        self._namelist = str(doc["namelist"])
        self._provenance = {k: _from_jsonable(v) for k, v in doc["provenance"].items()}
        self._open = True

    def close(self) -> None:
        self._open = False

    def __enter__(self) -> "SeriesRun":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<tapdem SeriesRun {self._path!r}: {self.n_taps} taps>"

    @property
    def path(self) -> str:
        return self._path

    @property
    def n_taps(self) -> int:
        return len(next(iter(self._series.values()))) if self._series else 0

    @property
    def has_checkpoint(self) -> bool:
        return False

    def checkpoint(self):
        return None

    @property
    def series(self) -> Mapping[str, np.ndarray]:
        return self._series

    @property
    def snapshot_taps(self) -> np.ndarray:
        return np.zeros(0, dtype=np.int64)

    def snapshot(self, tap: int):
        from .runfile import SnapshotNotFoundError

        raise SnapshotNotFoundError(f"{self._path}: a kept series has no snapshots (asked for tap {tap})")

    @property
    def seed(self) -> int:
        return self._seed

    @property
    def provenance(self) -> dict[str, Any]:
        return dict(self._provenance)

    @property
    def namelist(self) -> str:
        return self._namelist

    @property
    def scene(self):
        from .scene import Scene

        return Scene.from_namelist_text(self._namelist)
