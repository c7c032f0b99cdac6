"""Ensembles of realizations on Dask: realizations x Gamma values x scene variants, resumable.

An ensemble is a directory (schema in ``docs/ensembles.md``)::

    DIR/ensemble.json                 the manifest: every case, its scene, options, taps and seeds
    DIR/runs/<case>/seed<S>.h5        one run file per realization (docs/outputs.md)
    DIR/ensemble.h5                   per case and per tap: mean, std, ci95, count of every series

:func:`compact_ensemble` copies an ensemble directory into a compact one that a repository can
keep: the same manifest and statistics, every run file with its per-tap series and its last
checkpoint but no snapshots, compressed, and no path of the machine it ran on. A compact run
file is a run file: :func:`run_ensemble` resumes it like any other.

:func:`run_ensemble` runs every (case, seed) that is not finished as one Dask task. A task
creates its run file (a pour, or a branch from another case's run) or resumes it from its last
checkpoint, taps it to the case's tap count and returns a small summary. The Fortran core holds
one simulation per process, so a task holds a process-wide lock while it runs: a worker started
with more than one thread still runs one realization at a time. A worker killed mid-run loses
only the tap in progress: Dask gives the task to another worker, which resumes the file.

Reading::

    ens = tapdem.open_ensemble(DIR)
    c = ens["periodic_vertical_G3"]
    c.taps, c.mean["solids_fraction"], c.ci95["solids_fraction"], c.count["solids_fraction"]
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import re
import shutil
import socket
import sys
import threading
import time as _time
import zlib
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from .errors import InputError, StateError, TapdemError, TapdemIOError
from .experiment import Run, RunOptions, gamma_ramp
from .runfile import open_run
from .seriesfile import SERIES_SUFFIX, series_path, write_series
from .scene import LATERAL_WALLS, TAP_DIRECTIONS, Scene

__all__ = [
    "CaseSpec",
    "EnsembleSpec",
    "EnsembleProgress",
    "EnsembleReport",
    "Ensemble",
    "EnsembleCase",
    "ensemble_spec",
    "StopRule",
    "run_ensemble",
    "write_statistics",
    "open_ensemble",
    "read_manifest",
    "merge_manifest",
    "statistics",
    "MANIFEST_NAME",
    "STATISTICS_NAME",
    "compact_run",
    "compact_ensemble",
    "seed_from_kept",
    "portable_path",
    "portable_text",
]

MANIFEST_NAME = "ensemble.json"
STATISTICS_NAME = "ensemble.h5"
RUNS_DIR = "runs"
SCHEMA_NAME = "tapdem-ensemble"
SCHEMA_VERSION = 1
DIRECTIONS = TAP_DIRECTIONS

#: the pour entries of a run's provenance kept per realization in the statistics file
POUR_FIELDS = ("solids_fraction", "fill_height", "time", "steps", "at_rest")

#: the Fortran core holds one simulation per process: one realization at a time per process
_CORE_LOCK = threading.Lock()


# ====================================================================== what to run


@dataclass(frozen=True)
class CaseSpec:
    """One case of an ensemble: a scene, a tap program and a tap count, run once per seed."""

    name: str
    namelist: str  #: full scene text (walls, direction and constant Gamma applied)
    taps: int  #: taps per realization
    walls: str
    direction: str
    gamma: float | None  #: the constant Gamma; None for a schedule
    options: RunOptions  #: run options (the schedule is options.gamma_steps)
    source: str | None = None  #: for a branch: the case whose runs it continues
    source_tap: int | None = None  #: the source's tap count at the branch point

    @property
    def kind(self) -> str:
        return "branch" if self.source else ("schedule" if self.gamma is None else "constant")

    def identity(self) -> dict:
        """What must not change between two runs of the same case into one directory."""
        return {"namelist": self.namelist, "options": self.options.to_json(), "source": self.source,
                "source_tap": self.source_tap}

    def to_json(self) -> dict:
        return {"namelist": self.namelist, "taps": self.taps, "walls": self.walls, "direction": self.direction,
                "gamma": self.gamma, "options": self.options.to_json(), "source": self.source,
                "source_tap": self.source_tap, "kind": self.kind}

    @classmethod
    def from_json(cls, name: str, d: Mapping) -> "CaseSpec":
        return cls(name=name, namelist=d["namelist"], taps=int(d["taps"]), walls=d["walls"],
                   direction=d["direction"], gamma=d["gamma"], options=RunOptions.from_json(d["options"]),
                   source=d.get("source"), source_tap=d.get("source_tap"))


@dataclass(frozen=True)
class EnsembleSpec:
    """Cases x seeds: every case is run once per seed; realizations differ only by the pour seed."""

    cases: tuple[CaseSpec, ...]
    seeds: tuple[int, ...]

    def case(self, name: str) -> CaseSpec:
        for c in self.cases:
            if c.name == name:
                return c
        raise KeyError(name)


@dataclass(frozen=True)
class StopRule:
    """Stop a realization before its case's tap count once it has reached a state: once ``taps`` of
    its taps from tap ``first`` on began with the bulk solids fraction (nu after the tap before) within
    ``level +- half_width``. The case's tap count stays the bound. A realization the rule stopped is
    finished for :func:`run_ensemble` as long as the same rule is given; without it, or with a
    larger bound and a rule it has not met, it is tapped on from its checkpoint.

    Tap 1 never counts (nu before it is the pour's, which the series does not hold)."""

    level: float
    half_width: float
    taps: int
    first: int = 2

    def __post_init__(self):
        for name in ("level", "half_width"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"stop rule: {name} must be a finite number, got {v!r}")
        if not 0.0 < self.level < 1.0:
            raise InputError(f"stop rule: level is a solids fraction, in (0, 1); got {self.level!r}")
        if not 0.0 < self.half_width < 1.0:
            raise InputError(f"stop rule: half_width must be in (0, 1), got {self.half_width!r}")
        _int_param("stop rule: taps", self.taps, 1)
        _int_param("stop rule: first", self.first, 2)

    def counted(self, nu) -> int:
        """How many taps count, given ``nu``: the solids fraction after taps 1..n of a realization."""
        nu = np.asarray(nu, dtype=float)
        before = nu[self.first - 2:-1]  # nu after tap k-1 begins tap k, for k = first..n
        return int(np.count_nonzero(np.abs(before - self.level) <= self.half_width))

    def met(self, nu) -> bool:
        """Whether a realization whose series of nu is ``nu`` has reached the state."""
        return self.counted(nu) >= self.taps

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, d: Mapping) -> "StopRule":
        return cls(**{k: d[k] for k in ("level", "half_width", "taps", "first")})


def _fmt(x: float) -> str:
    return f"{x:g}"


def _int_param(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _choices(name: str, values, allowed, default) -> tuple[str, ...]:
    if values is None:
        return (default,)
    if isinstance(values, str):
        values = (values,)
    values = tuple(values)
    if not values:
        raise InputError(f"{name}: give at least one of {', '.join(allowed)}")
    for v in values:
        if v not in allowed:
            raise InputError(f"{name}: must be one of {', '.join(allowed)}, got {v!r}")
    if len(set(values)) != len(values):
        raise InputError(f"{name}: {values} lists a value twice")
    return values


def _gammas(name: str, values) -> tuple[float, ...]:
    if isinstance(values, (int, float)):
        values = (values,)
    out = []
    for g in values:
        if isinstance(g, bool) or not isinstance(g, (int, float, np.integer, np.floating)) or not (
                math.isfinite(g) and g >= 0):
            raise InputError(f"{name}: must be finite numbers >= 0, got {g!r}")
        out.append(float(g))
    if len({_fmt(g) for g in out}) != len(out):
        raise InputError(f"{name}: {tuple(out)} lists a value twice")
    return tuple(out)


def ensemble_spec(scene: Scene, *, realizations: int, taps: int | None = None, gammas=None, walls=None,
                  directions=None, seed: int | None = None, then_gammas=(), then_taps: int | None = None,
                  ramp: tuple[float, float, float] | None = None, taps_per_step: int | None = None,
                  ramp_down: bool = True, options: RunOptions | None = None) -> EnsembleSpec:
    """The cases of an ensemble: walls x directions x (constant Gammas, or one Gamma ramp).

    Parameters
    ----------
    scene
        The base scene; each case changes only its lateral walls, tap direction and Gamma.
    realizations
        Realizations per case; realization r has the pour seed ``seed + r`` (``seed`` defaults to
        ``scene.seed``), the same in every case.
    taps
        Taps per realization. With a ramp it defaults to the whole ramp, and may be fewer.
    gammas, walls, directions
        The values of each case variable (default: the scene's); cases are their product.
    then_gammas, then_taps
        The Chapter 3 protocol: after its ``taps`` taps, every realization of every constant-Gamma
        case is continued at each of ``then_gammas`` for ``then_taps`` taps, each in a case of its own
        ("<case>_then_G<Gamma>").
    ramp, taps_per_step, ramp_down
        ``(start, stop, step)``: Gamma from start to stop and (``ramp_down``) back, ``taps_per_step``
        taps per value (:func:`tapdem.experiment.gamma_ramp`); instead of ``gammas``.
    options
        Run options of every realization (relaxation, snapshots, ...); its ``gamma`` and
        ``gamma_steps`` must be unset (the cases set Gamma).
    """
    if not isinstance(scene, Scene):
        raise InputError(f"scene: expected a tapdem.Scene, got {type(scene).__name__}")
    realizations = _int_param("realizations", realizations, 1)
    options = RunOptions() if options is None else options
    if not isinstance(options, RunOptions):
        raise InputError(f"options: expected a tapdem.RunOptions, got {type(options).__name__}")
    if options.gamma is not None or options.gamma_steps is not None:
        raise InputError("options: leave gamma and gamma_steps unset; the cases set Gamma (gammas=, ramp=)")
    if options.checkpoint_every != 1:
        raise InputError("options: checkpoint_every must be 1 in an ensemble (a killed worker loses one tap at most)")
    walls = _choices("walls", walls, LATERAL_WALLS, scene.lateral_walls)
    directions = _choices("direction", directions, DIRECTIONS, scene.tap_direction)
    seed0 = scene.seed if seed is None else seed
    seed0 = _int_param("seed", seed0, -(2**31) + 1)
    seeds = tuple(seed0 + r for r in range(realizations))
    if seeds[-1] >= 2**31:
        raise InputError(f"seed: the seeds {seeds[0]}..{seeds[-1]} must stay below 2**31")
    then_gammas = _gammas("then_gammas", then_gammas)
    cases: list[CaseSpec] = []
    if ramp is not None:
        if gammas is not None:
            raise InputError("ramp: a Gamma ramp replaces gammas; give one of them")
        if then_gammas:
            raise InputError("then_gammas: branches continue constant-Gamma cases, not a ramp")
        try:
            start, stop, step = (float(v) for v in ramp)
        except (TypeError, ValueError):
            raise InputError(f"ramp: expected (start, stop, step), got {ramp!r}") from None
        if taps_per_step is None:
            raise InputError("taps_per_step: a ramp needs the number of taps at each Gamma")
        k = _int_param("taps_per_step", taps_per_step, 1)
        steps = gamma_ramp(start, stop, step, k, down=ramp_down)
        total = sum(n for _, n in steps)
        taps = total if taps is None else _int_param("taps", taps, 1)
        if taps > total:
            raise InputError(f"taps: the ramp has {total} taps, got {taps}")
        label = f"ramp{_fmt(start)}-{_fmt(stop)}-{_fmt(step)}x{k}" + ("" if ramp_down else "up")
        opts = dataclasses.replace(options, gamma_steps=steps)
        for w in walls:
            for d in directions:
                sc = scene.replace(lateral_walls=w, tap_direction=d)
                cases.append(CaseSpec(f"{w}_{d}_{label}", sc.to_namelist_text(), taps, w, d, None, opts))
        return EnsembleSpec(tuple(cases), seeds)
    if taps_per_step is not None:
        raise InputError("taps_per_step: only with a ramp")
    if taps is None:
        raise InputError("taps: give the number of taps per realization")
    taps = _int_param("taps", taps, 1)
    gammas = (scene.gamma,) if gammas is None else _gammas("gamma", gammas)
    if not gammas:
        raise InputError("gamma: give at least one value")
    if then_gammas:
        then_taps = _int_param("then_taps", then_taps, 1) if then_taps is not None else None
        if then_taps is None:
            raise InputError("then_taps: the branches need a number of taps")
    elif then_taps is not None:
        raise InputError("then_taps: only with then_gammas")
    for w in walls:
        for d in directions:
            for g in gammas:
                sc = scene.replace(lateral_walls=w, tap_direction=d, gamma=g)
                base = CaseSpec(f"{w}_{d}_G{_fmt(g)}", sc.to_namelist_text(), taps, w, d, g, options)
                cases.append(base)
                for g2 in then_gammas:
                    sc2 = sc.replace(gamma=g2)
                    cases.append(CaseSpec(f"{base.name}_then_G{_fmt(g2)}", sc2.to_namelist_text(), then_taps, w, d,
                                          g2, options, source=base.name, source_tap=taps))
    return EnsembleSpec(tuple(cases), seeds)


# ====================================================================== the manifest


def _run_path(out: str, case: str, seed: int) -> str:
    return os.path.join(out, RUNS_DIR, case, f"seed{seed}.h5")


def _record_path(out: str, case: str, seed: int) -> str | None:
    """The file that holds a realization's series: its run file, or its kept series file
    (``seed<S>.tsv``, :mod:`tapdem.seriesfile`) where that has at least as many taps or is the only
    one; None if neither exists."""
    h5 = _run_path(out, case, seed)
    tsv = series_path(h5)
    have_h5, have_tsv = os.path.exists(h5), os.path.exists(tsv)
    if not have_tsv:
        return h5 if have_h5 else None
    if not have_h5:
        return tsv
    return tsv if _taps_in(tsv, -1) >= _taps_in(h5, -1) else h5


def _write_json_atomic(path: str, doc: dict) -> None:
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=1)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_manifest(out) -> dict:
    """The manifest of the ensemble directory ``out`` (raises TapdemIOError if it has none)."""
    path = os.path.join(os.fspath(out), MANIFEST_NAME)
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except FileNotFoundError:
        raise TapdemIOError(f"{os.fspath(out)}: not an ensemble directory (no {MANIFEST_NAME})") from None
    except (OSError, ValueError) as exc:
        raise TapdemIOError(f"{path}: cannot read the ensemble manifest ({exc})") from None
    if doc.get("schema") != SCHEMA_NAME or int(doc.get("version", 0)) > SCHEMA_VERSION:
        raise TapdemIOError(f"{path}: not a tapdem ensemble manifest of version <= {SCHEMA_VERSION}")
    return doc


def manifest_specs(out) -> list[EnsembleSpec]:
    """The whole ensemble recorded in ``out``: one spec per case, with its latest tap count and its seeds."""
    doc = read_manifest(out)
    return [EnsembleSpec((CaseSpec.from_json(n, c),), tuple(c["seeds"])) for n, c in doc["cases"].items()]


def merge_manifest(out: str, specs: Sequence[EnsembleSpec], command: str, *, write: bool = True) -> dict:
    """The manifest of ``out`` with ``specs`` added and ``command`` recorded (written unless ``write`` is
    false); refuse a changed case (InputError). ``tapdem reproduce keep`` makes a working manifest whole
    with it."""
    path = os.path.join(out, MANIFEST_NAME)
    if os.path.exists(path):
        doc = read_manifest(out)
    else:
        doc = {"schema": SCHEMA_NAME, "version": SCHEMA_VERSION, "cases": {}, "commands": []}
    for spec in specs:
        for c in spec.cases:
            old = doc["cases"].get(c.name)
            if old is not None:
                prev = CaseSpec.from_json(c.name, old)
                if prev.identity() != c.identity():
                    what = [k for k in ("namelist", "options", "source", "source_tap")
                            if prev.identity()[k] != c.identity()[k]]
                    raise InputError(f"{out}: case {c.name} is already in this ensemble with different "
                                     f"{' and '.join(what)}; use a new --out directory")
                seeds = sorted(set(old["seeds"]) | set(spec.seeds))
            else:
                seeds = sorted(spec.seeds)
            entry = c.to_json()
            entry["seeds"] = seeds
            doc["cases"][c.name] = entry
        for c in spec.cases:
            if c.source and c.source not in doc["cases"]:
                raise InputError(f"case {c.name}: its source case {c.source} is not in the ensemble")
    doc["commands"].append({"command": command, "time": _time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    if write:
        os.makedirs(out, exist_ok=True)
        _write_json_atomic(path, doc)
    return doc


_merge_manifest = merge_manifest  #: the name the tests use


# ====================================================================== one realization (on a worker)


def _realization_task(task: dict, *_dependencies) -> dict:
    """Run one realization to its tap count (Dask task; ``_dependencies`` orders a branch after its source)."""
    with _CORE_LOCK:
        return _run_realization(task)


def _run_realization(task: dict) -> dict:
    task = dict(task, started=_time.time())
    t0 = _time.perf_counter()
    path, target, seed = task["path"], int(task["taps"]), int(task["seed"])
    where = f"case {task['case']} seed {seed}"
    rule = StopRule.from_json(task["stop"]) if task.get("stop") else None
    nu = np.zeros(0)  # nu after each tap done so far, for the rule
    os.makedirs(os.path.dirname(path), exist_ok=True)
    again = ""
    kept_series = series_path(path)
    if not os.path.exists(path) and os.path.exists(kept_series):
        with open_run(kept_series) as f:
            if f.namelist != task["namelist"] or f.seed != seed:
                raise InputError(f"{kept_series}: this series file holds another scene or seed than {where}; "
                                 "move it away or use a new --out directory")
            done = f.n_taps
            nu = _nu_series(f, done) if rule is not None else nu
        if done >= target:
            return _summary(task, done, "finished before (kept series)", t0)
        if rule is not None and rule.met(nu):
            return _summary(task, done, "stopped before by the rule (kept series)", t0)
        raise StateError(f"{where}: kept as finished at tap {done} without a checkpoint ({kept_series}), so it "
                         f"cannot be continued to tap {target}; ask for {done} taps or fewer, or remove the file "
                         "to pour the realization again")
    if os.path.exists(path):
        with open_run(path) as f:
            if f.namelist != task["namelist"] or f.seed != seed:
                raise InputError(f"{path}: this run file holds another scene or seed than {where}; "
                                 "move it away or use a new --out directory")
            done = f.n_taps
            cut = done == 0 and not f.has_checkpoint
            nu = _nu_series(f, done) if rule is not None and not cut else nu
        if cut:  # stopped between its creation and its tap-0 checkpoint: nothing in it was finished
            os.remove(path)
            again = " again (its file had no checkpoint)"
        elif done >= target:
            return _summary(task, done, "finished before", t0)
        elif rule is not None and rule.met(nu):
            return _summary(task, done, "stopped before by the rule", t0)
    if os.path.exists(path):
        run = Run.resume(path)
        how = "resumed"
    elif task.get("branch"):
        b = task["branch"]
        with open_run(b["source"]) as src:
            ck = src.checkpoint()
            have = src.n_taps
        if ck is None or ck[0] != b["tap"]:
            raise StateError(f"{where}: cannot branch from {b['source']} at tap {b['tap']}: that run is at tap "
                             f"{have} (checkpoint {None if ck is None else ck[0]}); its state at tap {b['tap']} "
                             "is gone or not there yet")
        run = Run.branch(b["source"], path, gamma=b["gamma"], options=RunOptions.from_json(task["options"]),
                         command=task["command"])
        how = "branched" + again
    else:
        scene = Scene.from_namelist_text(task["namelist"])
        run = Run.create(scene, path, seed=seed, options=RunOptions.from_json(task["options"]),
                         command=task["command"])
        how = "created" + again
    with run:
        if rule is None:
            run.run(target - run.n_taps)
        else:  # tap by tap, each tap's nu joining the series the rule reads
            nu = list(nu)  # read above from a file that is now resumed; empty for a new run or branch
            while run.n_taps < target and not rule.met(nu) and not run.stopped:
                nu.extend(r.solids_fraction for r in run.run(1))
            if rule.met(nu):
                how += f", stopped by the rule at tap {run.n_taps}"
        done = run.n_taps
    if run.stopped:
        raise StateError(f"{where}: {run.stopped} at tap {done} of {target}; raise tmax (max_time) in the scene")
    return _summary(task, done, how, t0)


def _nu_series(f, done: int) -> np.ndarray:
    """The solids fraction after each of the ``done`` taps of the run or series file ``f`` (for a StopRule)."""
    if "solids_fraction" not in f.series:
        raise StateError(f"{f.path}: its series has no solids_fraction, which the stop rule reads")
    return np.array(f.series["solids_fraction"][:done], dtype=float)


def _summary(task: dict, taps: int, how: str, t0: float) -> dict:
    return {"case": task["case"], "seed": task["seed"], "path": task["path"], "taps": int(taps), "how": how,
            "started": task.get("started"),
            "wall_seconds": _time.perf_counter() - t0, "host": socket.gethostname(), "pid": os.getpid(),
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}


# ====================================================================== the driver


@dataclass(frozen=True)
class EnsembleProgress:
    """The whole ensemble at one moment (passed to the ``progress`` callback)."""

    realizations: int
    done: int  #: realizations finished
    failed: int
    taps_total: int
    taps_done: int
    rate: float | None  #: taps per second since the start of this session
    eta: float | None  #: seconds to go at that rate
    elapsed: float

    def line(self) -> str:
        rate = "" if self.rate is None else f", {self.rate * 60:.1f} taps/min"
        eta = "" if self.eta is None else f", ETA {_duration(self.eta)}"
        failed = f", {self.failed} failed" if self.failed else ""
        return (f"realizations {self.done}/{self.realizations} done{failed}, taps {self.taps_done}/{self.taps_total}"
                f"{rate}{eta}, {_duration(self.elapsed)} elapsed")


def _duration(s: float) -> str:
    s = int(round(s))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


@dataclass
class EnsembleReport:
    """What :func:`run_ensemble` did: per realization summaries and failures, the statistics file."""

    out: str
    results: list[dict]
    failures: list[tuple[str, int, str]]  #: (case, seed, message)
    statistics: str | None
    interrupted: bool = False

    @property
    def ok(self) -> bool:
        return not self.failures and not self.interrupted


class EnsembleInterrupted(TapdemError):
    """Ctrl-C or SIGTERM reached the driver: the tasks were cancelled and the statistics written."""


def _tasks(spec: EnsembleSpec, out: str, command: str) -> list[dict]:
    tasks = []
    for seed in spec.seeds:  # realization-major: a partial ensemble covers every case
        for c in spec.cases:
            task = {"case": c.name, "seed": int(seed), "path": _run_path(out, c.name, seed), "taps": c.taps,
                    "namelist": c.namelist, "options": c.options.to_json(), "command": command, "branch": None}
            if c.source:
                task["branch"] = {"source": _run_path(out, c.source, seed), "tap": c.source_tap, "gamma": c.gamma}
            tasks.append(task)
    return tasks


def _local_client(workers: int | None):
    from distributed import Client, LocalCluster
    import logging

    n = workers if workers is not None else len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
        else (os.cpu_count() or 1)
    import dask

    os.environ["OMP_NUM_THREADS"] = "1"  # inherited by the worker processes
    # No time to live for a local worker: a worker paused by SIGSTOP (a suspended job, `kill -STOP`,
    # Ctrl-Z) sends no heartbeat, and after distributed.scheduler.worker-ttl (5 minutes) the
    # scheduler would close it and lose the tap in progress. A local worker that really dies is
    # seen by its nanny at once, so nothing is lost by waiting for a paused one.
    with dask.config.set({"distributed.scheduler.worker-ttl": None}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _remote_client(address: str):
    from distributed import Client

    try:
        return Client(address, timeout="15s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"scheduler: cannot connect to the Dask scheduler at {address} ({exc})") from None


def run_ensemble(spec: EnsembleSpec | Sequence[EnsembleSpec], out, *, scheduler: str | None = None, client=None, workers: int | None = None,
                 progress: Callable[[EnsembleProgress], None] | None = None, progress_every: float = 30.0,
                 command: str | None = None, stop: StopRule | None = None) -> EnsembleReport:
    """Run every realization of ``spec`` into the ensemble directory ``out`` and write its statistics.

    ``spec`` may be a list of specs: their cases are run together (a case named in two of them
    is run once).

    Finished realizations are skipped and unfinished ones resumed, so running the same ensemble
    again after a crash, a Ctrl-C or a lost worker completes it. Each (case, seed) is one Dask task
    on ``client``, or on the scheduler at ``scheduler`` (``tcp://HOST:PORT``), or on a local cluster
    of ``workers`` single-threaded worker processes (default: one per core). A branch case's task
    waits for its source's. ``progress(EnsembleProgress)`` is called every ``progress_every``
    seconds and at the end. Failed realizations are listed in the report; the others complete.
    The statistics (:func:`write_statistics`) are written at the end, also after a failure or an
    interruption (then :class:`EnsembleInterrupted` is raised after writing them).

    ``stop`` (a :class:`StopRule`) ends each realization before its case's tap count once it
    has reached the rule's state; the tap count is then the bound.
    """
    specs = [spec] if isinstance(spec, EnsembleSpec) else list(spec)
    if not specs or not all(isinstance(s, EnsembleSpec) for s in specs):
        raise InputError("spec: expected a tapdem.ensemble.EnsembleSpec (or a list of them)")
    if sum(x is not None for x in (scheduler, client)) > 1:
        raise InputError("scheduler: give a scheduler address or a client, not both")
    if workers is not None and (scheduler is not None or client is not None):
        raise InputError("workers: only for the local cluster (the remote cluster has its own workers)")
    if workers is not None:
        _int_param("workers", workers, 1)
    if stop is not None and not isinstance(stop, StopRule):
        raise InputError(f"stop: expected a tapdem.ensemble.StopRule, got {type(stop).__name__}")
    out = os.path.abspath(os.fspath(out))
    command = command if command is not None else " ".join(sys.argv)
    merge_manifest(out, specs, command, write=False)  # refuse a changed case before starting anything
    tasks: list[dict] = []
    seen: dict[str, dict] = {}
    for sp in specs:
        for task in _tasks(sp, out, command):
            task["stop"] = None if stop is None else stop.to_json()
            if task["path"] in seen:
                if seen[task["path"]]["taps"] != task["taps"]:
                    raise InputError(f"case {task['case']}: asked for with {seen[task['path']]['taps']} and "
                                     f"{task['taps']} taps; give it one tap count")
                continue
            seen[task["path"]] = task
            tasks.append(task)
    # realization-major across the specs too (stable: within a seed, spec order and then case
    # order, so a branch still follows its source): a partial ensemble covers every case
    tasks.sort(key=lambda t: t["seed"])
    cluster = None
    own = client is None
    if client is None:
        client, cluster = (_remote_client(scheduler), None) if scheduler else _local_client(workers)
    results: list[dict] = []
    failures: list[tuple[str, int, str]] = []
    interrupted = False
    futures = []
    try:
        merge_manifest(out, specs, command)
        futures = _submit(client, tasks)
        _watch(futures, tasks, progress, progress_every)
        for task, fut in zip(tasks, futures):
            if fut.status == "finished":
                results.append(fut.result())
            elif fut.status == "error":
                exc = fut.exception()
                failures.append((task["case"], task["seed"], _describe(exc)))
            else:
                failures.append((task["case"], task["seed"], f"task {fut.status}"))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if interrupted and futures:
            try:
                client.cancel(futures)
            except Exception:  # noqa: BLE001 - the cluster may be gone already
                pass
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    stats = write_statistics(out)
    report = EnsembleReport(out, results, failures, stats, interrupted)
    if interrupted:
        raise EnsembleInterrupted(f"interrupted: each running realization lost at most its tap in progress; "
                                  f"statistics of the finished taps in {stats}; run the same command again "
                                  f"to continue")
    return report


def _describe(exc: BaseException) -> str:
    name = type(exc).__name__
    if name == "KilledWorker":
        return ("its worker died repeatedly (KilledWorker: out of memory, killed, or a crash in the core); "
                "the run file keeps every finished tap")
    return f"{name}: {exc}"


def _submit(client, tasks: list[dict]) -> list:
    import uuid

    token = uuid.uuid4().hex[:8]
    by_path = {}
    futures = []
    for task in tasks:
        deps = []
        if task["branch"] is not None and task["branch"]["source"] in by_path:
            deps.append(by_path[task["branch"]["source"]])  # else the source ran in an earlier session
        key = f"tapdem-{task['case']}-seed{task['seed']}-{token}"
        fut = client.submit(_realization_task, task, *deps, key=key, pure=False, retries=0)
        by_path[task["path"]] = fut
        futures.append(fut)
    return futures


def _watch(futures, tasks, progress, every) -> None:
    """Wait for every future, calling ``progress`` every ``every`` seconds."""
    t0 = _time.monotonic()
    first = None
    last_report = -math.inf
    taps_seen = {t["path"]: 0 for t in tasks}
    stopped: dict[str, int] = {}  # path -> the taps a finished realization left of its tap count
    total = sum(int(t["taps"]) for t in tasks)
    while True:
        finished = all(f.done() for f in futures)
        now = _time.monotonic()
        if progress is not None and (finished or now - last_report >= every):
            done = failed = 0
            for task, fut in zip(tasks, futures):
                if fut.status == "finished":
                    done += 1
                    if task["path"] not in stopped:  # a stop rule may end it before its tap count
                        taps = int(fut.result()["taps"])
                        stopped[task["path"]] = int(task["taps"]) - min(taps, int(task["taps"]))
                        taps_seen[task["path"]] = taps
                    continue
                if fut.status == "error":
                    failed += 1
                taps_seen[task["path"]] = _taps_in(task["path"], taps_seen[task["path"]])
            n = sum(min(v, int(t["taps"])) for v, t in zip(taps_seen.values(), tasks))
            left = total - sum(stopped.values())   # the taps still to run: a stopped realization's are not
            if first is None:
                first = (now, n)
            rate = (n - first[1]) / (now - first[0]) if now > first[0] and n > first[1] else None
            eta = (left - n) / rate if rate else (0.0 if n >= left else None)
            progress(EnsembleProgress(len(tasks), done, failed, left, n, rate, eta, now - t0))
            last_report = now
        if finished:
            return
        _time.sleep(min(0.5, every) if progress is not None else 0.5)


def _taps_in(path: str, default: int) -> int:
    if not os.path.exists(path):
        return default
    try:
        with open_run(path) as f:
            return f.n_taps
    except TapdemError:  # being created or replaced right now
        return default


# ====================================================================== statistics


def statistics(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per column of ``values`` (realizations x taps, NaN = no value): mean, std, ci95, count.

    ``count`` is the number of finite values; ``std`` the sample standard deviation (ddof = 1);
    ``ci95`` the half-width of the 95 % confidence interval of the mean from Student's t
    distribution, ``t(0.975, count - 1) * std / sqrt(count)``. std and ci95 are NaN where count < 2,
    the mean where count = 0.
    """
    from scipy.stats import t as student_t

    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise InputError(f"values: expected a 2-D array (realizations x taps), got shape {v.shape}")
    ok = np.isfinite(v)
    count = ok.sum(axis=0).astype(np.int64)
    filled = np.where(ok, v, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = filled.sum(axis=0) / count
        dev = np.where(ok, v - mean, 0.0)
        std = np.sqrt((dev * dev).sum(axis=0) / (count - 1))
        std = np.where(count >= 2, std, np.nan)
        tq = student_t.ppf(0.975, np.maximum(count - 1, 1))
        ci95 = np.where(count >= 2, tq * std / np.sqrt(np.maximum(count, 1)), np.nan)
    mean = np.where(count >= 1, mean, np.nan)
    return mean, std, ci95, count


def _read_realizations(out: str, name: str, case: dict):
    """(seeds, relative paths, series dicts, pour dicts) of the realizations of a case that have a file."""
    seeds, paths, series, pours = [], [], [], []
    for seed in case["seeds"]:
        path = _record_path(out, name, seed)
        if path is None:
            continue
        for attempt in range(3):
            try:
                with open_run(path) as f:
                    s = {k: np.array(v) for k, v in f.series.items()}
                    prov = f.provenance
                break
            except TapdemIOError:
                if attempt == 2:
                    raise
                _time.sleep(0.2)  # replaced by a resume in this very moment
        seeds.append(int(seed))
        paths.append(os.path.relpath(path, out))
        series.append(s)
        pours.append({k: float(prov.get(f"pour_{k}", np.nan)) for k in POUR_FIELDS})
    return seeds, paths, series, pours


def write_statistics(out) -> str:
    """Compute the statistics of every case from its run files and write ``out/ensemble.h5``.

    Per case and per tap k: over the realizations whose run reached tap k and have a finite value
    there, the mean, the standard deviation, the 95 % confidence interval (:func:`statistics`) and
    their count, for every series of the run files. Written under a temporary name and renamed,
    so a reader never sees half a file. Returns the path.
    """
    import h5py

    out = os.path.abspath(os.fspath(out))
    doc = read_manifest(out)
    path = os.path.join(out, STATISTICS_NAME)
    tmp = f"{path}.tmp{os.getpid()}"
    strdt = h5py.string_dtype("utf-8")
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["tapdem_schema"] = SCHEMA_NAME
            f.attrs["tapdem_schema_version"] = np.int64(SCHEMA_VERSION)
            f.attrs["created"] = _time.strftime("%Y-%m-%dT%H:%M:%S%z")
            from . import _buildinfo

            f.attrs["tapdem_version"] = _buildinfo.VERSION
            f.create_dataset("manifest_json", data=json.dumps(doc), dtype=strdt)
            cases = f.create_group("cases", track_order=True)
            for name, case in doc["cases"].items():
                seeds, paths, series, pours = _read_realizations(out, name, case)
                g = cases.create_group(name, track_order=True)
                g.attrs["kind"] = case["kind"]
                g.attrs["walls"] = case["walls"]
                g.attrs["direction"] = case["direction"]
                g.attrs["gamma"] = np.nan if case["gamma"] is None else float(case["gamma"])
                g.attrs["source"] = case["source"] or ""
                g.attrs["source_tap"] = np.int64(-1 if case["source_tap"] is None else case["source_tap"])
                g.attrs["target_taps"] = np.int64(case["taps"])
                steps = case["options"].get("gamma_steps") or []
                g.create_dataset("gamma_steps", data=np.array(steps, dtype=np.float64).reshape(-1, 2))
                n_taps = np.array([len(s["tap"]) if "tap" in s else 0 for s in series], dtype=np.int64)
                t_max = int(n_taps.max()) if n_taps.size else 0
                g.create_dataset("taps", data=np.arange(1, t_max + 1, dtype=np.int64))
                g.create_dataset("seeds", data=np.array(seeds, dtype=np.int64))
                g.create_dataset("runs", data=np.array(paths, dtype=object), dtype=strdt)
                g.create_dataset("n_taps", data=n_taps)
                names = list(series[0]) if series else []
                groups = {k: g.create_group(k, track_order=True) for k in ("mean", "std", "ci95", "count", "values")}
                for obs in names:
                    v = np.full((len(series), t_max), np.nan)
                    for r, s in enumerate(series):
                        v[r, : len(s[obs])] = s[obs]
                    mean, std, ci, count = statistics(v) if series else (np.zeros(0),) * 4
                    groups["mean"].create_dataset(obs, data=mean)
                    groups["std"].create_dataset(obs, data=std)
                    groups["ci95"].create_dataset(obs, data=ci)
                    groups["count"].create_dataset(obs, data=count.astype(np.int64))
                    groups["values"].create_dataset(obs, data=v, **({"compression": "gzip", "shuffle": True}
                                                                     if v.size else {}))
                pg = g.create_group("pour", track_order=True)
                for k in POUR_FIELDS:
                    pg.create_dataset(k, data=np.array([p[k] for p in pours], dtype=np.float64))
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


# ====================================================================== reading


class EnsembleCase:
    """The statistics of one case, read from ``ensemble.h5`` (everything in memory).

    ``taps`` (1..T) aligns every array of ``mean``, ``std``, ``ci95`` (half-width of the 95 %
    confidence interval, Student's t), ``count`` (realizations that reached the tap with a finite
    value) and ``values`` (realizations x taps, NaN past a realization's last tap), one entry per
    series name of :func:`tapdem.open_run`. ``runs`` and ``seeds`` list the realizations (rows of
    ``values``); ``gamma`` is the case's constant Gamma or None for a schedule.
    """

    def __init__(self, name: str, g, root: str):
        self.name = name
        self.kind = str(g.attrs["kind"])
        self.walls = str(g.attrs["walls"])
        self.direction = str(g.attrs["direction"])
        gamma = float(g.attrs["gamma"])
        self.gamma = None if math.isnan(gamma) else gamma
        self.source = str(g.attrs["source"]) or None
        st = int(g.attrs["source_tap"])
        self.source_tap = None if st < 0 else st
        self.target_taps = int(g.attrs["target_taps"])
        steps = np.asarray(g["gamma_steps"][()])
        self.gamma_steps = tuple((float(a), int(b)) for a, b in steps) or None
        self.taps = np.asarray(g["taps"][()], dtype=np.int64)
        self.seeds = tuple(int(s) for s in g["seeds"][()])
        self.runs = tuple(os.path.join(root, p.decode() if isinstance(p, bytes) else str(p)) for p in g["runs"][()])
        self.n_taps = np.asarray(g["n_taps"][()], dtype=np.int64)
        self.mean = {k: np.asarray(v[()]) for k, v in g["mean"].items()}
        self.std = {k: np.asarray(v[()]) for k, v in g["std"].items()}
        self.ci95 = {k: np.asarray(v[()]) for k, v in g["ci95"].items()}
        self.count = {k: np.asarray(v[()]) for k, v in g["count"].items()}
        self.values = {k: np.asarray(v[()]) for k, v in g["values"].items()}
        self.pour = {k: np.asarray(v[()]) for k, v in g["pour"].items()}

    @classmethod
    def empty(cls, spec: CaseSpec, like: "EnsembleCase") -> "EnsembleCase":
        """The case ``spec`` with no realization yet: zero realizations and zero taps, with the
        series names of ``like`` (a case of the same ensemble), so that every table row and figure
        made from it says that it has no runs."""
        self = cls.__new__(cls)
        self.name, self.kind, self.walls, self.direction = spec.name, spec.kind, spec.walls, spec.direction
        self.gamma, self.source, self.source_tap, self.target_taps = spec.gamma, spec.source, spec.source_tap, spec.taps
        self.gamma_steps = tuple((float(a), int(b)) for a, b in (spec.options.gamma_steps or ())) or None
        self.taps = np.zeros(0, dtype=np.int64)
        self.seeds, self.runs = (), ()
        self.n_taps = np.zeros(0, dtype=np.int64)
        self.mean = {k: np.zeros(0) for k in like.mean}
        self.std, self.ci95, self.count = dict(self.mean), dict(self.mean), dict(self.mean)
        self.values = {k: np.zeros((0, 0)) for k in like.values}
        self.pour = {k: np.zeros(0) for k in like.pour}
        self.namelist = spec.namelist
        return self

    @property
    def observables(self) -> tuple[str, ...]:
        return tuple(self.mean)

    @functools.cached_property
    def scene(self) -> Scene:
        """The case's scene (from the namelist text in the manifest), parsed once: a Scene is frozen."""
        return Scene.from_namelist_text(self.namelist)

    @property
    def diameter(self) -> float:
        """d of the case's spheres [m], twice the scene's radius: the thesis MSD's unit (x 1e7 / d)."""
        return 2.0 * self.scene.radius

    def __repr__(self) -> str:
        g = "schedule" if self.gamma is None else f"Gamma {self.gamma:g}"
        return (f"<tapdem EnsembleCase {self.name}: {self.walls} walls, {self.direction} taps, {g}, "
                f"{len(self.seeds)} realizations, taps 1..{len(self.taps)}>")


class Ensemble:
    """An ensemble's statistics: ``ens.cases`` (names in order) and ``ens[name]`` -> :class:`EnsembleCase`."""

    def __init__(self, path: str):
        import h5py

        self.path = path
        self.directory = os.path.dirname(path)
        try:
            f = h5py.File(path, "r")
        except FileNotFoundError:
            raise TapdemIOError(f"{self.directory}: no {STATISTICS_NAME}; write it with "
                                f"tapdem ensemble --stats-only --out {self.directory}") from None
        except OSError as exc:
            raise TapdemIOError(f"{path}: cannot open the ensemble file ({exc})") from None
        with f:
            if f.attrs.get("tapdem_schema") != SCHEMA_NAME:
                raise TapdemIOError(f"{path}: not a tapdem ensemble file")
            version = int(f.attrs.get("tapdem_schema_version", 0))
            if version > SCHEMA_VERSION:
                raise TapdemIOError(f"{path}: written with ensemble schema version {version}, this tapdem reads "
                                    f"versions up to {SCHEMA_VERSION}; upgrade tapdem to read it")
            self.manifest = json.loads(f["manifest_json"][()])
            self._cases = {n: EnsembleCase(n, g, self.directory) for n, g in f["cases"].items()}
        for n, c in self._cases.items():
            c.namelist = self.manifest["cases"][n]["namelist"]
        self.cases = tuple(self._cases)

    def __getitem__(self, name: str) -> EnsembleCase:
        try:
            return self._cases[name]
        except KeyError:
            raise KeyError(f"no case {name!r} in {self.path}; cases: {', '.join(self.cases)}") from None

    def __iter__(self):
        return iter(self._cases.values())

    def __len__(self) -> int:
        return len(self._cases)

    def __repr__(self) -> str:
        return f"<tapdem Ensemble {self.directory}: {len(self.cases)} cases>"


def open_ensemble(path, *, refresh: bool = False) -> Ensemble:
    """Read the statistics of the ensemble directory ``path`` (or of its ``ensemble.h5``).

    ``refresh=True`` first recomputes them from the run files (:func:`write_statistics`), e.g. to
    look at an ensemble that is still running. A kept ensemble (one with series files,
    :func:`compact_ensemble`) gets its statistics written when it has none or when a series file or
    the manifest is newer than them: a repository keeps the series, not the statistics.
    """
    path = os.fspath(path)
    directory = path if os.path.isdir(path) or not path.endswith(".h5") else os.path.dirname(path)
    if refresh or _kept_statistics_stale(directory):
        write_statistics(directory)
    return Ensemble(os.path.join(os.path.abspath(directory), STATISTICS_NAME))


def _kept_statistics_stale(directory: str) -> bool:
    import glob

    manifest = os.path.join(directory, MANIFEST_NAME)
    kept = glob.glob(os.path.join(directory, RUNS_DIR, "*", "*" + SERIES_SUFFIX))
    if not kept or not os.path.isfile(manifest):
        return False
    stats = os.path.join(directory, STATISTICS_NAME)
    if not os.path.isfile(stats):
        return True
    newest = max(os.path.getmtime(p) for p in [manifest, *kept])
    return newest > os.path.getmtime(stats)


# ====================================================================== compact copies (kept in a repository)

#: an absolute path inside a text: a "/" that starts a word (not "tcp://...", not "a/b")
_ABSOLUTE = re.compile(r"(?<![\w.~:/-])(/[^\s'\":,;]+)")
_COMPACT_GZIP = 9


def portable_path(path, start=None) -> str:
    """``path`` relative to ``start`` (default the working directory) when it lies inside it, else its last component."""
    start = os.path.abspath(os.getcwd() if start is None else os.fspath(start))
    p = os.path.abspath(os.fspath(path))
    rel = os.path.relpath(p, start)
    if rel != os.pardir and not rel.startswith(os.pardir + os.sep):
        return rel
    return os.path.basename(p.rstrip(os.sep)) or "."


def portable_text(text: str, start=None) -> str:
    """``text`` with every absolute path in it made :func:`portable_path` (commands, provenance)."""
    return _ABSOLUTE.sub(lambda m: portable_path(m.group(1), start), text)


def compact_run(src, dst, *, root=None, history: bool = True) -> int:
    """Write the compact copy of the run file ``src`` to ``dst`` (atomically); returns its size in bytes.

    The copy is a run file (docs/outputs.md) with the series of the taps up to the last checkpoint,
    that checkpoint, and no snapshots; series and checkpoint are gzip-compressed. Strings of the
    provenance (the command line, a branch's source) are made :func:`portable_text` relative to
    ``root`` (default: the directory of ``src``). Resuming it continues bit for bit from the
    checkpoint, like resuming ``src`` (:meth:`tapdem.Run.resume`); snapshots start again from there.

    ``history=False`` leaves out the positions of the last ``bulk_window`` taps that the checkpoint
    keeps for the bulk movement (Eq. 3.1): about half of a 3456-sphere file. The motion still
    continues bit for bit; ``bulk_movement`` is NaN for the first ``bulk_window`` taps after the
    resume, as after a branch.
    """
    from . import runfile as rf

    src, dst = os.fspath(src), os.fspath(dst)
    root = os.path.dirname(os.path.abspath(src)) if root is None else os.fspath(root)
    f = rf._open_h5_read(src)
    try:
        rf._check_schema(f, src)
        commit = rf._read_commit(f, src)
        if commit.slot < 0:
            raise TapdemIOError(f"{src}: the run has no checkpoint, so it has no compact form")
        layout = rf._Layout.read(f, src)
        prov = {k: portable_text(v, root) if isinstance(v, str) else v for k, v in layout.provenance.items()}
        layout = dataclasses.replace(layout, provenance=prov)
        new = commit._replace(seq=1, n_rows=commit.ckpt_tap, n_snapshots=0, slot=0)
        series = {name: rf._read_prefix(f["series"][name], new.n_rows, src) for name in layout.series}
        g = f[f"checkpoint/{rf._SLOTS[commit.slot]}"]
        buffers = {name: rf._read_prefix(g[name], n, src) for name, n in
                   (("real", commit.real_len), ("int", commit.int_len), ("layout", commit.layout_len))}
        if not history:
            state = rf.unpack_state(buffers["real"], buffers["int"], buffers["layout"])
            state.pop("python/history", None)
            real, integer, doc = rf.pack_state(state, rf.unpack_meta(buffers["layout"]))
            buffers = {"real": real, "int": integer, "layout": np.frombuffer(doc, dtype=np.uint8)}
            new = new._replace(real_len=real.size, int_len=integer.size, layout_len=len(doc),
                               layout_crc=zlib.crc32(doc))
    finally:
        f.close()
    os.makedirs(os.path.dirname(os.path.abspath(dst)), exist_ok=True)
    tmp = f"{dst}.compact-tmp{os.getpid()}"
    out = rf._build_skeleton(tmp, layout)
    try:
        packed = {"compression": "gzip", "compression_opts": _COMPACT_GZIP, "maxshape": (None,)}
        for name, data in series.items():
            del out["series"][name]
            out["series"].create_dataset(name, data=data, chunks=(rf._SERIES_CHUNK,), shuffle=True, **packed)
        slot = out["checkpoint/a"]
        for name, data in buffers.items():  # no byte shuffle here: it loses on the sparse contact histories
            del slot[name]
            slot.create_dataset(name, data=data, chunks=(rf._LAYOUT_CHUNK if name == "layout" else rf._BUFFER_CHUNK,),
                                **packed)
        slot["length"][...] = np.array([new.ckpt_tap, new.real_len, new.int_len, new.layout_len], dtype="<i8")
        out["commit"][new.seq % 2] = new.encode()
        rf._read_checkpoint(out, new, dst)  # the copy checks out before it replaces anything
        out.swmr_mode = True
        out.flush()
        out.close()
        os.replace(tmp, dst)
    except BaseException:
        out.close()
        rf._remove(tmp)
        raise
    return os.path.getsize(dst)


def _keep_series(run_path: str, root: str) -> str:
    """Write or extend the kept series file beside the compact run file ``run_path`` from its series
    (:func:`tapdem.seriesfile.write_series`); returns what was done."""
    with open_run(run_path) as r:
        prov = {k: portable_text(v, root) if isinstance(v, str) else v for k, v in r.provenance.items()}
        return write_series(series_path(run_path), seed=r.seed, namelist=r.namelist, provenance=prov,
                            series={k: np.asarray(v) for k, v in r.series.items()})


def _series_from_run(src: str, dst_series: str, root: str) -> str:
    """The kept series of the run file ``src`` up to its checkpoint, written to ``dst_series`` with no run file."""
    with open_run(src) as r:
        tap = r.checkpoint()[0]
        prov = {k: portable_text(v, root) if isinstance(v, str) else v for k, v in r.provenance.items()}
        return write_series(dst_series, seed=r.seed, namelist=r.namelist, provenance=prov,
                            series={k: np.asarray(v)[:tap] for k, v in r.series.items()})


def _keeps_checkpoint(checkpoints, name: str, case: Mapping, taps: int) -> bool:
    """Whether a kept realization of case ``name`` (its manifest entry ``case``) at ``taps`` taps
    keeps its checkpoint under :func:`compact_ensemble`'s ``checkpoints``."""
    if checkpoints is True or checkpoints is False:
        return checkpoints
    goal = int(case["taps"]) if checkpoints == "unfinished" else checkpoints.get(name)
    return goal is None or taps < int(goal)


def compact_ensemble(src, dst, *, history: bool = True, checkpoints: bool | str | Mapping = True,
                     log=None) -> dict[str, int]:
    """Copy the ensemble directory ``src`` into the compact ensemble directory ``dst``; returns
    ``{file relative to dst: size in bytes}`` of the files written.

    A kept realization is its per-tap series as text, appended to by every keep that advanced it
    (``runs/CASE/seed<S>.tsv``, :mod:`tapdem.seriesfile`), and, with ``checkpoints`` (a campaign
    that may go on), its :func:`compact_run` copy ``seed<S>.h5``: the one checkpoint to resume from,
    replaced when the run advanced. ``checkpoints=False`` keeps a finished study: the series only,
    and every run file of ``dst`` is removed once its series file is there. ``"unfinished"`` keeps a
    checkpoint only for the realizations short of their case's taps (a study cut short goes on
    where it stopped; a finished one carries no checkpoint). A mapping ``{case: taps}`` does the same
    against the taps it gives, where the manifest's hold only the last command's (``--taps 100``
    on the way to 300 must not finish a realization); a case it does not name keeps its checkpoints.

    A run file of ``src`` without a checkpoint (stopped between its creation and its tap-0
    checkpoint: it holds no finished tap, and running the ensemble again starts it over) is left
    out, and ``log(message)`` is told so if given.

    ``dst`` gets the manifest (recorded commands made :func:`portable_text`, relative to ``src``) and
    statistics written from the kept series (:func:`write_statistics`; a repository need not keep
    them, :func:`open_ensemble` writes them again); ``history`` as for :func:`compact_run`. What ``dst``
    had is kept where ``src`` has nothing newer: its cases, seeds and commands are merged with
    ``src``'s, and a kept realization with as many taps as ``src``'s or more is left as it is, byte
    for byte, so that keeping again rewrites only the runs that advanced. When no run advanced and
    the merged manifest is ``dst``'s own, ``dst`` is not touched at all.
    """
    src = os.path.abspath(os.fspath(src))
    dst = os.path.abspath(os.fspath(dst))
    if src == dst:
        raise InputError(f"{src}: compacting an ensemble into itself; give another directory")
    doc = read_manifest(src)
    old = read_manifest(dst) if os.path.exists(os.path.join(dst, MANIFEST_NAME)) else None
    commands = [{**c, "command": portable_text(c["command"], src)} for c in doc["commands"]]
    merged = {"schema": SCHEMA_NAME, "version": SCHEMA_VERSION, "cases": {}, "commands": []}
    if old is not None:
        merged["cases"].update(old["cases"])
        merged["commands"] = [c for c in old["commands"] if c not in commands]
    for name, case in doc["cases"].items():
        seeds = sorted(set(case["seeds"]) | set(merged["cases"].get(name, {}).get("seeds", ())))
        merged["cases"][name] = {**case, "seeds": seeds}
    merged["commands"] = sorted(merged["commands"] + commands, key=lambda c: c.get("time", ""))
    sizes = {}
    for name, case in doc["cases"].items():
        for seed in case["seeds"]:
            path = _run_path(src, name, seed)
            if not os.path.exists(path):
                continue
            target = _run_path(dst, name, seed)
            with open_run(path) as b:
                if not b.has_checkpoint:
                    if log is not None:
                        log(f"{path}: not kept: no checkpoint yet (stopped before its first one; "
                            "running the ensemble again starts it over)")
                    continue
                kept = _record_path(dst, name, seed)
                if kept is not None:
                    with open_run(kept) as a:
                        if a.n_taps >= b.checkpoint()[0] and (a.namelist, a.seed) == (b.namelist, b.seed):
                            continue  # the kept run is as far or ahead on the same trajectory
            keep_ckpt = _keeps_checkpoint(checkpoints, name, case, b.n_taps)
            if keep_ckpt:
                sizes[os.path.relpath(target, dst)] = compact_run(path, target, root=src, history=history)
                how = _keep_series(target, src)
            else:
                how = _series_from_run(path, series_path(target), src)
                if os.path.exists(target):
                    os.remove(target)
                    sizes[os.path.relpath(target, dst)] = 0
                    if log is not None:
                        log(f"{target}: checkpoint dropped (a finished study keeps its series, "
                            f"{os.path.basename(series_path(target))})")
            if how != "unchanged":
                sizes[os.path.relpath(series_path(target), dst)] = os.path.getsize(series_path(target))
    sizes.update(_migrate_kept(dst, merged, checkpoints, log))
    if not sizes and merged == old and os.path.exists(os.path.join(dst, STATISTICS_NAME)):
        return sizes  # nothing advanced: dst stays byte for byte (the statistics carry a created stamp)
    os.makedirs(dst, exist_ok=True)
    _write_json_atomic(os.path.join(dst, MANIFEST_NAME), merged)
    write_statistics(dst)
    return sizes


def _migrate_kept(dst: str, manifest: dict, checkpoints, log) -> dict[str, int]:
    """Give every compact run file of ``dst`` its series file (kept ensembles written before series
    files existed); then remove the run files that ``checkpoints`` does not keep (False: all;
    ``"unfinished"``: those at their case's taps in ``manifest``; a mapping: those at its taps).
    Returns the files written."""
    import glob

    sizes = {}
    for h5 in sorted(glob.glob(os.path.join(dst, RUNS_DIR, "*", "seed*.h5"))):
        tsv = series_path(h5)
        taps = _taps_in(h5, -1)
        if not os.path.exists(tsv) or _taps_in(tsv, -1) < taps:
            _keep_series(h5, dst)
            sizes[os.path.relpath(tsv, dst)] = os.path.getsize(tsv)
        name = os.path.basename(os.path.dirname(h5))
        case = manifest["cases"].get(name)
        if checkpoints is False or (case is not None and not _keeps_checkpoint(checkpoints, name, case, taps)):
            os.remove(h5)
            sizes[os.path.relpath(h5, dst)] = 0
            if log is not None:
                log(f"{h5}: checkpoint dropped (a finished study keeps its series, {os.path.basename(tsv)})")
    return sizes


def seed_from_kept(kept, work, specs, *, manifest: bool = True, longer: bool = False) -> list[str]:
    """Copy into ``work`` every run file of the (compact) ensemble ``kept`` that a case of ``specs``
    needs and ``work`` lacks, so that running ``specs`` into ``work`` resumes them; returns the copied files.

    A case's runs are copied only when ``kept`` records a case of that name with the same identity
    (:meth:`CaseSpec.identity`: scene text, run options, branch source), i.e. the same realizations.
    ``manifest``: also copy ``kept``'s manifest when ``work`` has none (``kept`` is this ensemble's own
    compact copy); False when ``kept`` is another ensemble that shares some cases. ``longer``: also
    replace a run file of ``work`` that has fewer taps than ``kept``'s (the same seed gives the same
    trajectory, so the longer run supersedes the shorter one). A case that a branch of ``specs``
    starts from is not taken past its branch point: a compact run keeps only its last checkpoint,
    and the branch needs the branch point's.
    """
    kept, work = os.fspath(kept), os.fspath(work)
    if not os.path.isfile(os.path.join(kept, MANIFEST_NAME)):
        return []
    recorded = read_manifest(kept)["cases"]
    os.makedirs(work, exist_ok=True)
    if manifest and not os.path.exists(os.path.join(work, MANIFEST_NAME)):
        shutil.copyfile(os.path.join(kept, MANIFEST_NAME), os.path.join(work, MANIFEST_NAME))
    sources = {c.source for spec in specs for c in spec.cases if c.source}

    def taps(path: str) -> int:
        with open_run(path) as r:
            return r.n_taps

    copied = []
    for spec in specs:
        for c in spec.cases:
            old = recorded.get(c.name)
            if old is None or CaseSpec.from_json(c.name, old).identity() != c.identity():
                continue
            for seed in spec.seeds:
                src, dst = _run_path(kept, c.name, seed), _run_path(work, c.name, seed)
                if not os.path.exists(src):
                    # a finished realization kept as its series alone: the work directory learns
                    # that it is done (it cannot be continued: there is no checkpoint)
                    s_src, s_dst = series_path(src), series_path(dst)
                    if os.path.exists(s_src) and not os.path.exists(dst) and (
                            not os.path.exists(s_dst) or (longer and taps(s_dst) < taps(s_src))):
                        os.makedirs(os.path.dirname(s_dst), exist_ok=True)
                        shutil.copyfile(s_src, s_dst)
                        copied.append(s_dst)
                    continue
                if os.path.exists(dst) and (not longer or taps(dst) >= taps(src)):
                    continue
                if c.name in sources and taps(src) > c.taps:
                    continue  # its branches start from its checkpoint at c.taps, which a longer run lacks
                os.makedirs(os.path.dirname(dst), exist_ok=True)
                shutil.copyfile(src, dst)
                copied.append(dst)
    return copied
