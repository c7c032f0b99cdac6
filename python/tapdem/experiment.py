"""One realization of the thesis experiment, end to end: pour, tap, observe, store, resume.

A :class:`Run` owns a :class:`~tapdem.Simulation` and the run's HDF5 file
(:mod:`tapdem.runfile`, schema in ``docs/outputs.md``). The loop of :meth:`Run.run`, per tap::

    begin the tap (direction and Gamma from the scene or the run's overrides)
    advance it in chunks of steps; between chunks: progress, and SIGTERM / Ctrl-C
        -> write a checkpoint of the state mid-tap, close the file, raise RunInterrupted
    measure the tap (TapRecord) and append it to the per-tap series
    every `snapshot_every` taps: a snapshot (unwrapped positions, radii, velocities, local nu)
    every `checkpoint_every` taps: a checkpoint of the complete state

A run killed with SIGKILL loses at most the taps since its last checkpoint; :meth:`Run.resume`
continues from that checkpoint bit for bit (10 taps + resume + 10 taps = 20 taps, exactly).
"""

from __future__ import annotations

import dataclasses
import math
import os
import platform
import signal
import socket
import sys
import time as _time

import numpy as np

from . import _buildinfo
from .errors import InputError, StateError, TapdemError
from .runfile import RunWriter, open_run
from .scene import THESIS_KNOBS, Scene
from .simulation import THESIS_RELAX, RelaxPolicy, Simulation, TapRecord, check_sort, check_threads, series_dtypes

__all__ = ["Run", "RunInterrupted", "RunOptions", "gamma_ramp", "provenance", "snapshot_fields", "thesis_protocol"]

#: steps per advance() chunk: the granularity of progress and of the signal check
CHUNK_STEPS = 2000


class RunInterrupted(TapdemError):
    """SIGTERM or SIGINT arrived: a checkpoint was written and the file closed. ``signum`` says which."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


def provenance(seed: int, command: str | None = None) -> dict:
    """What made a run: tapdem version, git commit and build flags of the core, host, seed."""
    return {
        "tapdem_version": _buildinfo.VERSION,
        "git_commit": _buildinfo.GIT_COMMIT,
        "fortran_compiler": _buildinfo.FORTRAN_COMPILER,
        "build_type": _buildinfo.BUILD_TYPE,
        "march": _buildinfo.MARCH,
        "openmp": _buildinfo.OPENMP,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "host": socket.gethostname(),
        "created": _time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": command if command is not None else " ".join(sys.argv),
        "seed": int(seed),
    }


def snapshot_fields(n: int) -> dict:
    """Fields of a snapshot: unwrapped positions, radii, full-step velocities, local (Voronoi) nu."""
    return {
        "positions": (np.float64, (n, 3)),
        "radii": (np.float64, (n,)),
        "velocities": (np.float64, (n, 3)),
        "local_nu": (np.float64, (n,)),
    }


def _scene_fields(scene: Scene) -> dict:
    """Every Scene field by name (the namelist text stays the authority; this is for plain HDF5 tools)."""
    return {f.name: ("" if getattr(scene, f.name) is None else getattr(scene, f.name))
            for f in dataclasses.fields(scene)}


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """Settings of a run that a resume must keep (stored with every checkpoint)."""

    direction: str | None = None  #: None: the scene's tap_direction
    gamma: float | None = None  #: None: the scene's gamma
    relax: RelaxPolicy = RelaxPolicy()
    snapshot_every: int = 10
    checkpoint_every: int = 1
    voronoi: bool = True  #: local nu on snapshots
    bulk_window: int = 10
    #: a Gamma schedule: ((Gamma, taps), ...) in order, tap 1 onwards; None: constant Gamma.
    #: Tap k gets the Gamma of the step that covers it; the run cannot go past the last step.
    gamma_steps: tuple[tuple[float, int], ...] | None = None
    #: OpenMP threads of the core (Simulation's ``threads``): a resume keeps them, and so
    #: continues bit for bit
    threads: int = 1
    #: spatial sorting of the spheres in the core (Simulation's ``sort``; a memory layout that
    #: changes the last bits only): a resume keeps it, and so continues bit for bit
    sort: bool = False

    def __post_init__(self):
        object.__setattr__(self, "threads", check_threads(self.threads))
        object.__setattr__(self, "sort", check_sort(self.sort))
        for name in ("snapshot_every", "checkpoint_every", "bulk_window"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (0 if name == "snapshot_every" else 1):
                allowed = ">= 0 (0 = never)" if name == "snapshot_every" else ">= 1"
                raise InputError(f"{name}: must be an integer {allowed}, got {v!r}")
        if self.direction not in (None, "vertical", "horizontal", "alternating"):
            raise InputError(f"direction: must be vertical, horizontal or alternating, got {self.direction!r}")
        if self.gamma is not None and not (isinstance(self.gamma, (int, float)) and math.isfinite(self.gamma)
                                           and self.gamma >= 0):
            raise InputError(f"gamma: must be a finite number >= 0, got {self.gamma!r}")
        if self.gamma_steps is not None:
            if self.gamma is not None:
                raise InputError("gamma_steps: a Gamma schedule and a constant gamma exclude each other; give one")
            object.__setattr__(self, "gamma_steps", _check_steps(self.gamma_steps))

    @property
    def schedule_taps(self) -> int | None:
        """Taps in the Gamma schedule (None without one)."""
        return None if self.gamma_steps is None else sum(n for _, n in self.gamma_steps)

    def gamma_of_tap(self, tap: int) -> float | None:
        """Gamma of tap number ``tap`` (1-based): the schedule's, else ``gamma`` (None: the scene's)."""
        if self.gamma_steps is None:
            return self.gamma
        end = 0
        for g, n in self.gamma_steps:
            end += n
            if tap <= end:
                return g
        raise InputError(f"taps: the Gamma schedule has {end} taps, tap {tap} is past its end")

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        return d

    @classmethod
    def from_json(cls, d: dict) -> "RunOptions":
        d = dict(d)
        # a file written before a field existed meant that field's default of its day (the fixed
        # tpour, every sphere), whatever RelaxPolicy's defaults are now
        d["relax"] = RelaxPolicy(**{"mode": "fixed", "rest_region": 1.0, **d["relax"]})
        return cls(**d)


def thesis_protocol(scene: Scene, options: RunOptions | None = None) -> tuple[Scene, RunOptions]:
    """``(scene, options)`` on the thesis protocol as it was: every speed knob of the scene at its
    thesis value (:data:`tapdem.THESIS_KNOBS`: p = 40 steps per collision, no sleeping spheres)
    and a fixed relaxation of ``tpour`` after every tap
    (:data:`tapdem.THESIS_RELAX`); everything else as given (``options`` default ``RunOptions()``).
    The defaults differ from it only by the speed knobs that passed on the thesis bed
    (docs/accuracy.md): relaxation until the bulk is at rest and p = 20. This is
    ``--thesis-protocol`` of ``tapdem run``, ``tapdem ensemble`` and ``tapdem-sim``."""
    options = RunOptions() if options is None else options
    return (scene.replace(**THESIS_KNOBS),
            dataclasses.replace(options, relax=THESIS_RELAX))


def _check_steps(steps) -> tuple[tuple[float, int], ...]:
    """Validated ((Gamma, taps), ...) of a schedule."""
    try:
        pairs = [tuple(p) for p in steps]
    except TypeError:
        raise InputError(f"gamma_steps: expected ((Gamma, taps), ...), got {steps!r}") from None
    if not pairs:
        raise InputError("gamma_steps: the schedule needs at least one (Gamma, taps) step")
    out = []
    for k, p in enumerate(pairs):
        if len(p) != 2:
            raise InputError(f"gamma_steps[{k}]: expected a (Gamma, taps) pair, got {p!r}")
        g, n = p
        if isinstance(g, bool) or not isinstance(g, (int, float, np.integer, np.floating)) or not (
                math.isfinite(g) and g >= 0):
            raise InputError(f"gamma_steps[{k}]: Gamma must be a finite number >= 0, got {g!r}")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError(f"gamma_steps[{k}]: taps must be an integer >= 1, got {n!r}")
        out.append((float(g), int(n)))
    return tuple(out)


def gamma_ramp(start: float, stop: float, step: float, taps_per_step: int, *, down: bool = True
               ) -> tuple[tuple[float, int], ...]:
    """A Gamma ramp for :attr:`RunOptions.gamma_steps`: ``start``, ``start + step``, ... ``stop``,
    ``taps_per_step`` taps at each, then (``down``) back to ``start`` with the peak tapped once.

    The protocol of the reversible / irreversible branches (Nowak et al. 1997, thesis section 1.2.3):
    ``gamma_ramp(1, 5, 0.5, 100)`` taps 100 times at 1, 1.5, ... 5, 4.5, ... 1 (17 steps).
    ``stop < start`` ramps down first.
    """
    for name, v in (("start", start), ("stop", stop), ("step", step)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(f"ramp {name}: must be a finite number >= 0, got {v!r}")
    if step <= 0:
        raise InputError(f"ramp step: must be > 0, got {step!r}")
    n = (abs(stop - start)) / step
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise InputError(f"ramp: (stop - start) / step must be a whole number, got ({stop} - {start}) / {step} = {n:g}")
    sign = 1.0 if stop >= start else -1.0
    values = [round(start + sign * k * step, 12) for k in range(int(round(n)) + 1)]
    if down:
        values += values[-2::-1]
    return _check_steps([(g, taps_per_step) for g in values])


class Run:
    """One realization: a simulation and the HDF5 file it writes. Create with :meth:`create`
    (pours the bed) or :meth:`resume`; then :meth:`run` taps; :meth:`close` when done."""

    def __init__(self, sim: Simulation, writer: RunWriter, options: RunOptions):
        self.sim = sim
        self.writer = writer
        self.options = options
        self._stop_signal: int | None = None
        #: why the last :meth:`run` stopped short of its taps (the tmax rule), or None
        self.stopped: str | None = None

    # ------------------------------------------------------------------ construction

    @classmethod
    def create(cls, scene: Scene, path, *, seed: int | None = None, options: RunOptions | None = None,
               overwrite: bool = False, command: str | None = None, progress=None) -> "Run":
        """Pour a new bed (seed, default ``scene.seed``) and create the run file at ``path``.

        The file appears once the pour has settled, with the poured state as snapshot and
        checkpoint at tap 0. ``progress(kind, steps)`` is called between chunks if given.
        """
        if not isinstance(scene, Scene):
            raise InputError(f"scene: expected a tapdem.Scene, got {type(scene).__name__}")
        options = RunOptions() if options is None else options
        path = os.fspath(path)
        if os.path.exists(path) and not overwrite:
            raise InputError(f"{path}: the run file exists; use --resume to continue it or --overwrite")
        seed = scene.seed if seed is None else seed
        sim = Simulation(scene, bulk_window=options.bulk_window, threads=options.threads, sort=options.sort)
        sim.begin_pour(seed)
        while not sim.advance(CHUNK_STEPS):
            if progress is not None:
                progress("pour", sim.cycle_progress)
        pour = sim.finish()
        prov = provenance(seed, command)
        prov.update({f"pour_{k}": (int(v) if isinstance(v, bool) else v)
                     for k, v in dataclasses.asdict(pour).items()})
        return cls._start(sim, path, seed, prov, options, overwrite)

    @classmethod
    def _start(cls, sim: Simulation, path: str, seed: int, prov: dict, options: RunOptions,
               overwrite: bool) -> "Run":
        """Create the run file of a simulation that is ready to tap, with its tap-0 snapshot and checkpoint."""
        scene = sim.scene
        prov.update({f"option_{k}": str(v) for k, v in options.to_json().items()})
        # the tap-0 snapshot (its Voronoi nu takes seconds on the thesis bed) is computed before the
        # file appears, so that only writes lie between the file and its first checkpoint (a file
        # cut there holds nothing finished; an ensemble pours it again: tapdem.ensemble)
        snap0 = cls._snapshot_arrays(sim, options)
        writer = RunWriter.create(path, namelist=scene.to_namelist_text(), scene_fields=_scene_fields(scene),
                                  provenance=prov, seed=int(seed), series=series_dtypes(scene),
                                  snapshot_fields=snapshot_fields(sim.n_particles), overwrite=overwrite)
        run = cls(sim, writer, options)
        writer.write_snapshot(0, snap0)
        run._checkpoint()
        return run

    @classmethod
    def resume(cls, path, *, progress=None, threads: int | None = None) -> "Run":
        """Reopen a run file and continue from its last checkpoint (mid-tap if it was interrupted).

        ``threads``: the core's OpenMP threads from here on; by default those of the run, which
        continue it bit for bit (another count may change the last bits)."""
        path = os.fspath(path)
        writer = RunWriter.resume(path)
        try:
            ck = writer.checkpoint()
            if ck is None:
                raise StateError(f"{path}: the run file has no checkpoint to resume from")
            tap, arrays, meta = ck
            with open_run(path) as reader:
                scene = reader.scene
            options = RunOptions.from_json(meta["options"])
            if threads is not None:
                options = dataclasses.replace(options, threads=threads)
            sim = Simulation.restore(scene, arrays, meta["simulation"], threads=options.threads, sort=options.sort)
        except BaseException:
            writer.close()
            raise
        return cls(sim, writer, options)

    @classmethod
    def branch(cls, source, path, *, gamma: float | None = None, direction: str | None = None,
               options: RunOptions | None = None, overwrite: bool = False, command: str | None = None) -> "Run":
        """Start a new run file at ``path`` from the final state of the run ``source``.

        The thesis's Chapter 3 protocol: tap a bed 650 times at Gamma = 3, then tap copies of it
        at 2.75 and at 3.25. The new run starts from the source's last checkpoint (the state
        after its last checkpointed tap, exactly: contact histories included), with the source's
        scene changed to ``gamma`` and ``direction`` where given, and ``options`` (default: the
        source's, without its Gamma override when ``gamma`` is given).

        The new file counts its own taps from 1 (its tap-0 snapshot is the source's final state;
        "alternating" taps vertically on the new file's odd taps). The simulated time goes on from
        the source's. The bulk-movement window restarts, so ``bulk_movement`` is NaN for the
        first ``bulk_window`` taps of the new file. Its provenance records ``branch_source`` (the
        source's absolute path), ``branch_source_tap`` and ``branch_source_time``, and copies the
        source's ``pour_*`` entries (the pour of this realization); its seed is the source's.

        Raises
        ------
        tapdem.StateError
            The source has no checkpoint, or was interrupted in the middle of a tap (resume it
            first), or ran a Gamma schedule and neither ``gamma`` nor ``options`` is given.
        """
        source = os.fspath(source)
        path = os.fspath(path)
        if os.path.exists(path) and not overwrite:
            raise InputError(f"{path}: the run file exists; resume it or pass overwrite")
        with open_run(source) as src:
            ck = src.checkpoint()
            scene = src.scene
            seed = src.seed
            src_prov = src.provenance
        if ck is None:
            raise StateError(f"{source}: the run file has no checkpoint to branch from")
        tap, arrays, meta = ck
        sim_meta = dict(meta["simulation"])
        if sim_meta.get("cycle"):
            raise StateError(f"{source}: the run stopped in the middle of tap {tap + 1}; "
                             f"finish it first (tapdem run --resume {source} --taps 1)")
        src_options = RunOptions.from_json(meta["options"])
        if options is None:
            if gamma is not None:
                src_options = dataclasses.replace(src_options, gamma=None, gamma_steps=None)
            elif src_options.gamma_steps is not None:
                raise StateError(f"{source}: the run followed a Gamma schedule; give the branch a gamma or options")
            options = src_options
        elif not isinstance(options, RunOptions):
            raise InputError(f"options: expected a tapdem.RunOptions, got {type(options).__name__}")
        changes = {}
        if gamma is not None:
            changes["gamma"] = gamma
        if direction is not None:
            changes["tap_direction"] = direction
        scene = scene.replace(**changes) if changes else scene
        sim_meta.update(taps=0, bulk_window=options.bulk_window)
        arrays = {k: v for k, v in arrays.items() if k != "python/history"}
        sim = Simulation.restore(scene, arrays, sim_meta, threads=options.threads, sort=options.sort)
        prov = provenance(seed, command)
        prov.update({k: v for k, v in src_prov.items() if k.startswith("pour_")})
        prov.update(branch_source=os.path.abspath(source), branch_source_tap=int(tap),
                    branch_source_time=float(meta["time"]))
        return cls._start(sim, path, seed, prov, options, overwrite)

    # ------------------------------------------------------------------ the loop

    @property
    def n_taps(self) -> int:
        """Finished taps stored in the file."""
        return self.writer.n_taps

    def run(self, n_taps: int, progress=None) -> list[TapRecord]:
        """Tap ``n_taps`` more times (a tap interrupted earlier is finished first and counts).

        ``progress(record_or_None, fraction_of_tap)`` is called after each chunk and each tap.
        As ``tapdem-sim`` does, the loop stops before a tap that could pass ``scene.max_time``
        (tmax, with the relaxation at its bound); :attr:`stopped` then says so (else None).
        SIGTERM and SIGINT (Ctrl-C) are caught while this runs: the state is checkpointed, the
        file closed and :class:`RunInterrupted` raised.
        """
        if isinstance(n_taps, bool) or not isinstance(n_taps, (int, np.integer)) or n_taps < 0:
            raise InputError(f"taps: must be an integer >= 0, got {n_taps!r}")
        total = self.options.schedule_taps
        if total is not None:
            last = self.sim.tap_count + int(n_taps)  # a tap in progress counts among n_taps
            if last > total:
                raise InputError(f"taps: the Gamma schedule has {total} taps; {n_taps} more would end at tap {last}")
        records = []
        old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
        in_main = _is_main_thread()
        if in_main:
            for s in old:
                signal.signal(s, self._on_signal)
        try:
            target = self.n_taps + int(n_taps)
            self.stopped = None
            while self.n_taps < target:
                if self.sim.cycle_progress is None:
                    o = self.options
                    if not self.sim.tap_fits():      # the driver's tmax rule, as tapdem-sim's
                        self.stopped = (f"stopping before tap {self.sim.tap_count + 1}: tmax reached (max_time = "
                                        f"{self.sim.scene.max_time:g} s)")
                        break
                    self.sim.begin_tap(o.direction, o.gamma_of_tap(self.sim.tap_count + 1), o.relax)
                while not self.sim.advance(CHUNK_STEPS):
                    if self._stop_signal is not None:
                        self._interrupt()
                    if progress is not None:
                        cp = self.sim.cycle_progress
                        progress(None, min(cp["steps"] / max(1, _expected_steps(self.sim, cp)), 0.99))
                rec = self.sim.finish()
                # the record's fields that are this run's series (series_dtypes)
                names = self.writer.series_names
                self.writer.append_tap({k: v for k, v in rec.as_row().items() if k in names})
                records.append(rec)
                if self.options.snapshot_every and rec.tap % self.options.snapshot_every == 0:
                    self._snapshot(rec.tap)
                if rec.tap % self.options.checkpoint_every == 0 or self.n_taps == target:
                    self._checkpoint()
                if progress is not None:
                    progress(rec, 1.0)
                if self._stop_signal is not None:
                    self._interrupt()
        finally:
            if in_main:
                for s, h in old.items():
                    signal.signal(s, h)
        return records

    def _on_signal(self, signum, frame) -> None:
        self._stop_signal = signum

    def _interrupt(self) -> None:
        signum = self._stop_signal
        self._checkpoint()
        taps = self.n_taps
        cp = self.sim.cycle_progress
        where = f"after tap {taps}" if cp is None else f"{cp['steps']} steps into tap {taps + 1}"
        path = self.writer.path
        self.close()
        raise RunInterrupted(f"interrupted by {signal.Signals(signum).name}: checkpoint written {where} "
                             f"in {path}; continue with: tapdem run --resume {path} --taps N", signum)

    # ------------------------------------------------------------------ storage

    @staticmethod
    def _snapshot_arrays(sim: Simulation, options: RunOptions) -> dict:
        st = sim._state()
        arrays = {"positions": st["unwrapped_positions"], "radii": st["radii"], "velocities": st["velocities"]}
        if options.voronoi:
            from .analysis.packing import voronoi_solids_fraction
            scene = sim.scene
            per = scene.lateral_walls == "periodic"
            arrays["local_nu"] = voronoi_solids_fraction(st["positions"], st["radii"], scene.box,
                                                         periodic=(per, False, per), cylinder=scene.cylinder)
        return arrays

    def _snapshot(self, tap: int) -> None:
        self.writer.write_snapshot(tap, self._snapshot_arrays(self.sim, self.options))

    def _checkpoint(self) -> None:
        arrays, meta = self.sim.checkpoint()
        self.writer.write_checkpoint(self.n_taps, arrays, {"simulation": meta, "options": self.options.to_json(),
                                                            "time": self.sim.time})

    def close(self) -> None:
        self.writer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _expected_steps(sim: Simulation, cp: dict) -> int:
    """Steps of a whole cycle when the relaxation runs to its bound (for progress only)."""
    motion = int(round(sim.scene.tap_motion_time / sim.dt)) if cp["kind"] == "tap" else 0
    return motion + cp["relax_max"]


def _is_main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()
