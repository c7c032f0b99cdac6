"""Simulation: the state of one bed and the stepping of it, all inside the Fortran core.

The core holds one simulation per process (the legacy code's common state); creating a second
:class:`Simulation` retires the first, whose methods then raise :class:`tapdem.StateError`.
Every array property returns a fresh float64 copy with shape (N, 3) or (N,), so nothing a user
holds can dangle when the core reallocates.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from collections import deque
from dataclasses import dataclass

import numpy as np

from . import _backend
from . import _parameters as _table
from .errors import InputError, StateError
from .scene import Scene

__all__ = ["Simulation", "TAP_DIRECTION_CODES", "TAP_WAVEFORM_CODES", "RelaxPolicy", "THESIS_RELAX", "ALL_AT_REST",
           "TapRecord", "PourRecord", "MAX_THREADS", "BULK_REGION", "check_threads", "check_sort", "RESTORE_MAY_CHANGE", "scene_changes"]

#: tap direction name -> core code, from the table of parameters (the choices of tapdir, whose
#: Fortran constants TAP_VERTICAL and TAP_HORIZONTAL are generated from the same rows)
TAP_DIRECTION_CODES = {word: code for word, _, code in _table.row("tapdir").choices if word != "alternating"}
#: the tap-direction choices of the core's protocol driver (fortran/driver.f90), alternating included
_TAP_CHOICE_CODES = {word: code for word, _, code in _table.row("tapdir").choices}
#: the codes of the tap waveforms as TapRecord.waveform records them (1 half-sine, 2 full-sine)
TAP_WAVEFORM_CODES = {word: code for word, _, code in _table.row("tapwave").choices}

#: the largest OpenMP thread count the core accepts (read from the core: tapdem._backend.MAX_THREADS)
MAX_THREADS = _backend.MAX_THREADS
#: the lowest fraction of the fill height over which the bulk solids fraction is measured (D9, the
#: core's driver, fortran/driver.f90; read from the core)
BULK_REGION = _backend.BULK_REGION

#: the Scene fields a checkpoint may be restored under changed without being named in ``allow``:
#: those of the tap protocol (the table of parameters' column ``protocol``), which act only from
#: the next tap, pour or run on. Every other field is in the checkpoint's scene record.
RESTORE_MAY_CHANGE = _table.protocol_fields()


def _check_allow(allow) -> tuple[str, ...]:
    """``allow`` of :meth:`Simulation.restore` as a tuple of Scene field names, or InputError."""
    if isinstance(allow, str):
        allow = (allow,)
    try:
        names = tuple(allow)
    except TypeError:
        raise InputError(f"allow: expected Scene field names, got {allow!r}") from None
    known = {f.name for f in dataclasses.fields(Scene)} - {"ignored"}
    for name in names:
        if not isinstance(name, str) or name not in known:
            raise InputError(f"allow: {name!r} is not a Scene field (say 'wall_friction' or 'friction')")
    return names


def scene_changes(a: Scene, b: Scene) -> tuple[str, ...]:
    """The Scene fields in which ``b`` differs from ``a``, leaving out :data:`RESTORE_MAY_CHANGE`:
    what a restore of a checkpoint of ``a`` under ``b`` has to name in ``allow``."""
    return tuple(f.name for f in dataclasses.fields(Scene) if f.name not in RESTORE_MAY_CHANGE
                 and f.name != "ignored" and getattr(a, f.name) != getattr(b, f.name))


def check_threads(threads) -> int:
    """``threads`` as an int, or InputError: an integer from 1 to :data:`MAX_THREADS`."""
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= MAX_THREADS:
        raise InputError(f"threads: must be an integer from 1 to {MAX_THREADS}, got {threads!r}")
    return int(threads)


def check_sort(sort) -> bool:
    """``sort`` as a bool, or InputError: True or False (spatial sorting, docs/performance.md)."""
    if not isinstance(sort, (bool, np.bool_)):
        raise InputError(f"sort: must be True or False (spatial sorting of the spheres), got {sort!r}")
    return bool(sort)


#: the relaxation, rest criterion and fault limit by default, those of tapdem-sim (fortran/cycle.f90)
_RELAX_DEFAULTS = _backend.codes("relax")


@dataclass(frozen=True)
class RelaxPolicy:
    """How a relaxation ends, and the fault checks made along the way (docs/protocol.md).

    ``mode="fixed"`` relaxes for exactly the given time (the thesis's ``tpour``); ``mode="rest"``
    stops as soon as the bed is at rest, with that time as the upper bound. The bed is at rest when,
    at ``rest_checks`` consecutive checks ``check_interval`` apart, the translational kinetic
    energy is below ``rest_ke * sum_i(m_i |g| d_i)`` and the largest sphere speed below
    ``rest_speed * sqrt(|g| d_max)``. Both are taken over the spheres whose centres lie in the
    lowest ``rest_region`` of the fill height above the floor (the energy scale too): 1 takes every
    sphere; 0.8 takes the region where the bulk solids fraction is measured (D9) and leaves out the
    spheres that roll on the free surface after the packing has stopped changing. Rotation is left
    out on purpose: a sphere spinning about its contact normal feels no torque in the thesis model
    and never stops.

    The default, ``RelaxPolicy()``, is relaxation until the bulk is at rest (``mode="rest"``,
    ``rest_region=0.8``; the constants of fortran/cycle.f90): a speed knob priced on the thesis bed
    against the thesis protocol, with periodic and solid walls, within the ensemble CI of nu and
    MSD_y at every tap (docs/accuracy.md, "Validation on the thesis bed"). The thesis protocol, a
    fixed ``tpour``, is :data:`THESIS_RELAX`: code that means it names it. Every check also stops
    the run with :class:`tapdem.NumericalError` if a position or velocity is not finite, a centre
    is below the floor, outside a solid wall or above ``ycell``, or an overlap exceeds
    ``overlap_limit`` times the smaller radius.
    """

    mode: str = _RELAX_DEFAULTS["mode"]
    rest_ke: float = float(_RELAX_DEFAULTS["rest_ke"])
    rest_speed: float = float(_RELAX_DEFAULTS["rest_speed"])
    check_interval: float = float(_RELAX_DEFAULTS["check_interval"])
    rest_checks: int = int(_RELAX_DEFAULTS["rest_checks"])
    overlap_limit: float = float(_RELAX_DEFAULTS["overlap_limit"])
    rest_region: float = float(_RELAX_DEFAULTS["rest_region"])

    def __post_init__(self):
        if self.mode not in ("fixed", "rest"):
            raise InputError(f"relax: must be 'fixed' or 'rest', got {self.mode!r}")
        for name in ("rest_ke", "rest_speed", "check_interval"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"{name}: must be a finite number > 0, got {value!r}")
        if isinstance(self.rest_checks, bool) or not isinstance(self.rest_checks, int) or self.rest_checks < 1:
            raise InputError(f"rest_checks: must be an integer >= 1, got {self.rest_checks!r}")
        if not (isinstance(self.overlap_limit, (int, float)) and 0 < self.overlap_limit <= 1):
            raise InputError(f"overlap_limit: must be in (0, 1] (fraction of the smaller radius), "
                             f"got {self.overlap_limit!r}")
        if not (isinstance(self.rest_region, (int, float)) and not isinstance(self.rest_region, bool)
                and 0 < self.rest_region <= 1):
            raise InputError(f"rest_region: must be in (0, 1] (fraction of the fill height; 1 = every sphere), "
                             f"got {self.rest_region!r}")


#: the thesis protocol: a fixed relaxation of tpour after every tap (rest_region then decides only
#: the at-rest flag of the records: 1, every sphere)
THESIS_RELAX = RelaxPolicy(mode="fixed", rest_region=1.0)
#: relaxation until every sphere is at rest, tpour the bound: the pour's settling, and the accuracy
#: study's ``rest`` knob
ALL_AT_REST = RelaxPolicy(mode="rest", rest_region=1.0)


@dataclass(frozen=True)
class PourRecord:
    """The poured bed: how the pour went and what it gave."""

    seed: int
    solids_fraction: float  #: bulk solids fraction, lowest 80 % of the fill height (D9)
    fill_height: float  #: [m]
    time: float  #: simulated settling time [s]
    steps: int
    at_rest: bool  #: the rest criterion ended the settling (False: it hit the time bound)
    kinetic_energy: float  #: [J] at the end
    wall_seconds: float


@dataclass(frozen=True)
class TapRecord:
    """Observables of one tap, measured at the end of its relaxation (docs/outputs.md)."""

    tap: int  #: 1-based tap number
    direction: int  #: 1 vertical, 2 horizontal
    gamma: float
    time: float  #: simulated time at the end of the relaxation [s]
    solids_fraction: float
    fill_height: float  #: [m]
    msd_x: float  #: thesis MSD of this tap (Eq. 2.8 summed over the tap's steps) [m^2]; NaN if off
    msd_y: float
    msd_z: float
    msd_total: float  #: sqrt(msd_x^2 + msd_y^2 + msd_z^2) (thesis tables' "total") [m^2]
    sq_disp_x: float  #: ordinary mean squared displacement over the tap (unwrapped) [m^2]
    sq_disp_y: float
    sq_disp_z: float
    drift_x: float  #: mean displacement of the bed over the tap [m]
    drift_y: float
    drift_z: float
    bulk_movement: float  #: thesis Eq. 3.1 per tap over the last `bulk_window` taps [m]; NaN before
    kinetic_energy: float  #: [J], translational + rotational, at the end
    rest_ke: float  #: KE_trans / sum(m |g| d) at the end, over the spheres of the rest region
    max_speed: float  #: [m/s] at the end, largest over every sphere
    steps: int  #: steps of the whole cycle (motion + relaxation)
    relax_steps: int
    relax_time: float  #: [s]
    at_rest: int  #: 1 if the rest criterion ended the relaxation
    max_overlap: float  #: largest overlap / smaller radius seen at the checks
    coordination: float  #: mean contacts per sphere at the end, walls and floor included
    table_rebuilds: int  #: Verlet-table rebuilds during the tap
    wall_seconds: float  #: compute time of the tap in this process [s]
    #: mean fraction of the spheres asleep over the cycle's steps (sleeping spheres, docs/model.md
    #: §10.1; 0 when the scene's sleep_speed is 0)
    asleep_fraction: float = 0.0
    #: the tap's waveform (docs/model.md §5): 1 half-sine (the thesis's), 2 one full cycle; a run
    #: file's series when the scene's waveform is not the half-sine
    waveform: int = 1

    def as_row(self) -> dict:
        return dataclasses.asdict(self)


#: the TapRecord fields that are a run file's series only when the scene asks for what they
#: measure (sleeping spheres: sleep_speed > 0), so that a run without it is written as before
_OPTIONAL_SERIES = ("asleep_fraction", "waveform")
_ALL_SERIES = {
    f.name: (np.int64 if f.type in ("int", int) else np.float64) for f in dataclasses.fields(TapRecord)
}
#: per-tap series names and dtypes (the columns of TapRecord) of a scene with every knob off
SERIES_DTYPES = {k: v for k, v in _ALL_SERIES.items() if k not in _OPTIONAL_SERIES}


def series_dtypes(scene: Scene) -> dict:
    """The per-tap series of a run file of ``scene``: SERIES_DTYPES, plus ``asleep_fraction`` when
    its spheres may sleep (``sleep_speed > 0``) and ``waveform`` when its taps are not the
    thesis's half-sine."""
    out = dict(SERIES_DTYPES)
    if scene.sleep_speed > 0:
        out["asleep_fraction"] = _ALL_SERIES["asleep_fraction"]
    if scene.tap_waveform != "half-sine":
        out["waveform"] = _ALL_SERIES["waveform"]
    return out


class Simulation:
    """One bed of spheres under a :class:`Scene`.

    Parameters
    ----------
    scene : Scene
        Contact law, box, walls and time step.
    positions : array_like, shape (N, 3)
        Sphere centres [m]; y is vertical and the floor is at y = 0. With periodic walls x and z
        are wrapped into the box.
    velocities, angular_velocities : array_like, shape (N, 3), optional
        Full-step values at t = 0 [m/s, rad/s]; zero by default.
    radii : array_like, shape (N,), optional
        Sphere radii [m]; by default ``scene.radii()`` when N equals the scene's particle count,
        otherwise ``scene.radius`` for every sphere (single-group scenes only).
    threads : int, optional
        OpenMP threads of the core's step (1, the default, up to :data:`MAX_THREADS`; more than 1
        needs a build with OpenMP). For a given count every run is the same bit for bit, and so
        is a restore; another count may change the last bits (docs/performance.md, "Threads").
        The count holds for the whole process, as the core's state does.
    sort : bool, optional
        Spatial sorting (off by default): at every Verlet-table rebuild the core puts the spheres
        in the order of the cells of its neighbour grid, so that contact partners are near in
        memory. Every array this class returns or takes stays in the original order of the
        spheres. The physics is the same; the order of the sums over spheres and contacts
        changes, and with it the last bits (docs/performance.md, "Spatial sorting"). A run with
        it on is the same bit for bit from run to run and through a restore with it on. It holds
        for the whole process, as ``threads`` does.

    Notes
    -----
    One call of :meth:`step` runs, for each step, entirely in Fortran::

        v(n+1/2) = v(n-1/2) + (F(n)/m + g) dt        # kick (w likewise with T/I)
        x(n+1)   = x(n) + v(n+1/2) dt                # drift, MSD sums
        t += dt; move floor and walls; wrap periodic positions
        rebuild the Verlet table if the trigger distance is reached
        F(n+1) from the contacts at x(n+1)
    """

    _owner: "Simulation | None" = None

    def __init__(self, scene: Scene, positions=None, velocities=None, angular_velocities=None, radii=None,
                 *, bulk_window: int = 10, threads: int = 1, sort: bool = False):
        if not isinstance(scene, Scene):
            raise InputError(f"scene: expected a tapdem.Scene, got {type(scene).__name__}")
        if isinstance(bulk_window, bool) or not isinstance(bulk_window, (int, np.integer)) or bulk_window < 1:
            raise InputError(f"bulk_window: must be an integer >= 1, got {bulk_window!r}")
        self._threads = check_threads(threads)
        self._sort = check_sort(sort)
        _backend.set_threads(self._threads)
        _backend.set_sort(self._sort)
        self._scene = scene
        self._n = scene.total_particles
        self._ready = False
        self._taps = 0
        self._cycle: dict | None = None
        self._bulk_window = int(bulk_window)
        self._history: deque = deque(maxlen=self._bulk_window + 1)
        self.pour_record: PourRecord | None = None
        if positions is None:
            if velocities is not None or angular_velocities is not None or radii is not None:
                raise InputError("positions: velocities, spins or radii given without positions")
            self._retire_previous()
            Simulation._owner = self
            return
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
            raise InputError(f"positions: expected an array of shape (N, 3) with N >= 1, got {pos.shape}")
        n = pos.shape[0]
        vel = np.zeros((n, 3)) if velocities is None else velocities
        spin = np.zeros((n, 3)) if angular_velocities is None else angular_velocities
        if radii is None:
            if n == scene.total_particles:
                radii = scene.radii()
            elif not scene.extra_groups:
                radii = np.full(n, scene.radius)
            else:
                raise InputError(
                    f"radii: {n} positions but the scene has {scene.total_particles} particles in "
                    f"{len(scene.groups)} groups; pass radii explicitly"
                )
        _backend.setup(scene._token, pos, vel, spin, radii)
        self._n = n
        self._ready = True
        Simulation._owner = self

    def _retire_previous(self) -> None:
        if Simulation._owner is not None and Simulation._owner is not self:
            _backend.release()
            Simulation._owner = None

    @classmethod
    def on_lattice(cls, scene: Scene, seed: int | None = None, *, threads: int = 1,
                   sort: bool = False) -> "Simulation":
        """The scene's spheres on a jittered simple cubic lattice from the floor up, at rest.

        A reproducible loose start for settling runs (the seeded random pour is the experiment
        protocol's job). ``seed`` defaults to ``scene.seed``.
        """
        pos, radii = _backend.lattice(scene._token, scene.total_particles, scene.seed if seed is None else int(seed))
        return cls(scene, pos, radii=radii, threads=threads, sort=sort)

    @property
    def threads(self) -> int:
        """OpenMP threads of the core's step."""
        return self._threads

    @property
    def sort(self) -> bool:
        """Whether the core sorts the spheres in space at its table rebuilds."""
        return self._sort

    def sort_state(self) -> dict:
        """Diagnostic of the spatial sorting: ``on``; ``sorts``, the table rebuilds since set-up or
        restore that changed the order of the core's slots; ``slot_particle``, the (0-based,
        original) index of the sphere held in each slot (``arange(N)`` while unsorted)."""
        self._live()
        on, sorts, ids = _backend.sort_state(self._n)
        return {"on": on, "sorts": sorts, "slot_particle": ids}

    # ------------------------------------------------------------------ ownership

    def _live(self) -> None:
        if Simulation._owner is not self:
            raise StateError(
                "this Simulation is no longer active: the Fortran core holds one simulation per process "
                "and a newer Simulation replaced it"
            )
        if not self._ready:
            raise StateError("this Simulation has no bed yet: call pour() (or give positions)")

    def close(self) -> None:
        """Release the core's memory; the object cannot be used afterwards."""
        if Simulation._owner is self:
            _backend.release()
            Simulation._owner = None

    # ------------------------------------------------------------------ stepping

    def step(self, n: int = 1) -> None:
        """Advance ``n`` velocity-Verlet steps (all in Fortran)."""
        self._live()
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise InputError(f"step: n must be an integer >= 0, got {n!r}")
        _backend.step(int(n))

    def start_tap(self, direction: str = "vertical", gamma: float | None = None) -> None:
        """Begin one half-sine tap of the floor (and walls, per the scene) at the current time.

        The motion lasts 1/(2f); step through it (and the relaxation) with :meth:`step`.
        ``gamma`` defaults to ``scene.gamma``.
        """
        self._live()
        if direction not in TAP_DIRECTION_CODES:
            raise InputError(f"direction: must be 'vertical' or 'horizontal', got {direction!r}")
        g = self._scene.gamma if gamma is None else float(gamma)
        _backend.start_tap(TAP_DIRECTION_CODES[direction], g)

    # ------------------------------------------------------------------ protocol: pour and taps

    def begin_pour(self, seed: int | None = None, relax: RelaxPolicy | None = None,
                   max_time: float | None = None) -> None:
        """Place the spheres for a seeded random pour and begin settling them (see :meth:`pour`)."""
        if Simulation._owner is not self:
            raise StateError("this Simulation is no longer active: a newer Simulation replaced it")
        seed = self._scene.seed if seed is None else seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not -2**31 < seed < 2**31:
            raise InputError(f"seed: must be a 32-bit integer, got {seed!r}")
        relax = ALL_AT_REST if relax is None else relax
        t_max = self._scene.settle_time if max_time is None else float(max_time)
        if not (math.isfinite(t_max) and t_max >= 0):
            raise InputError(f"max_time: settling time bound must be >= 0 s, got {max_time!r}")
        pos, vel, radii = _backend.pour(self._scene._token, self._scene.total_particles, int(seed))
        _backend.setup(self._scene._token, pos, vel, np.zeros_like(vel), radii)
        self._n = pos.shape[0]
        self._ready = True
        Simulation._owner = self
        self._taps = 0
        self._history.clear()
        self._check_relax(relax)
        _backend.begin_pour(1 if relax.mode == "rest" else 0, t_max, relax.check_interval, relax.rest_ke,
                            relax.rest_speed, relax.rest_checks, relax.rest_region, relax.overlap_limit)
        self._cycle = {"label": 0, "direction": 0, "gamma": 0.0, "mode": relax.mode, "wall_seconds": 0.0,
                       "kind": "pour", "seed": int(seed)}

    def pour(self, seed: int | None = None, relax: RelaxPolicy | None = None,
             max_time: float | None = None) -> PourRecord:
        """Seeded random pour: the spheres start at random non-overlapping places in a column of
        solids fraction 0.30 over the whole cross-section, with small random velocities, and
        settle under gravity until at rest (``relax``, default :data:`ALL_AT_REST`: every sphere), at
        most ``max_time`` (default ``scene.settle_time``, the namelist's ``t2move``). With
        ``scene.pour_method == "grow"`` they are placed at ``growth_start`` of their radii and
        grown to full size at ``growth_rate`` (percent of the final radius per second) while
        they settle (docs/protocol.md, "Pour"). The same seed gives the same bed bit for bit.
        ``seed`` defaults to ``scene.seed``.
        """
        self.begin_pour(seed, relax, max_time)
        while not self.advance(100_000):
            pass
        return self.finish()

    def begin_tap(self, direction: str | None = None, gamma: float | None = None,
                  relax: RelaxPolicy | None = None, relax_time: float | None = None) -> None:
        """Begin the next tap: one tap of ``scene.tap_waveform`` (the half-sine or one full cycle,
        docs/model.md §5) of the floor (vertical) or of the floor and walls in x
        (horizontal) of intensity ``gamma`` (default ``scene.gamma``), then a relaxation of
        ``relax_time`` (default ``scene.relaxation_time``, the thesis's ``tpour``) ended by
        ``relax`` (default ``RelaxPolicy()``: until the bulk is at rest, ``relax_time`` the bound;
        :data:`THESIS_RELAX` for the thesis's fixed length).
        ``direction`` defaults to ``scene.tap_direction``;
        "alternating" taps vertically on odd and horizontally on even tap numbers.
        """
        self._live()
        if self._cycle is not None:
            raise StateError("a tap or pour is in progress: advance() it to the end and finish() it first")
        number = self._taps + 1
        direction = self._scene.tap_direction if direction is None else direction
        if direction not in _TAP_CHOICE_CODES:
            raise InputError(f"direction: must be 'vertical', 'horizontal' or 'alternating', got {direction!r}")
        choice = _TAP_CHOICE_CODES[direction]
        g = self._scene.gamma if gamma is None else gamma
        if isinstance(g, bool) or not isinstance(g, (int, float, np.floating)) or not (math.isfinite(g) and g >= 0):
            raise InputError(f"gamma: must be a finite number >= 0, got {gamma!r}")
        relax = RelaxPolicy() if relax is None else relax
        t_relax = self._scene.relaxation_time if relax_time is None else float(relax_time)
        if not (math.isfinite(t_relax) and t_relax >= 0):
            raise InputError(f"relax_time: must be >= 0 s, got {relax_time!r}")
        self._check_relax(relax)
        start = self.unwrapped_positions
        _backend.msd(enable=1 if self._scene.msd else 0)
        sc = _backend.scalars()
        # the core's driver decides the direction of tap `number`, refuses a tap past tmax and
        # restarts the MSD sums (fortran/driver.f90), as it does for tapdem-sim
        _backend.begin_tap(number, choice, float(g), 1 if relax.mode == "rest" else 0, t_relax,
                           relax.check_interval, relax.rest_ke, relax.rest_speed, relax.rest_checks,
                           relax.rest_region, relax.overlap_limit)
        if not self._history:
            self._history.append(start)
        self._cycle = {"label": number, "direction": _backend.tap_rules(choice, number, t_relax)[0],
                       "gamma": float(g), "mode": relax.mode, "wall_seconds": 0.0, "kind": "tap",
                       "start": start, "rebuilds": sc["table_rebuilds"],
                       "asleep_steps": sc["asleep_particle_steps"]}

    def tap_fits(self, relax_time: float | None = None) -> bool:
        """Whether the next tap, with a relaxation (bound) of ``relax_time`` (default
        ``scene.relaxation_time``), ends by ``scene.max_time`` (tmax): the rule by which
        :meth:`begin_tap` refuses a tap and ``tapdem-sim`` and :meth:`tapdem.Run.run` stop."""
        self._live()
        t_relax = self._scene.relaxation_time if relax_time is None else float(relax_time)
        return _backend.tap_rules(1, self._taps + 1, t_relax)[1]

    @staticmethod
    def _check_relax(relax) -> None:
        if not isinstance(relax, RelaxPolicy):
            raise InputError(f"relax: expected a tapdem.RelaxPolicy, got {type(relax).__name__}")

    def advance(self, max_steps: int = 10_000) -> bool:
        """Advance the tap or pour in progress by at most ``max_steps`` steps; True once it is over.

        How the steps are chunked never changes the result.
        """
        self._live()
        if self._cycle is None:
            raise StateError("no tap or pour is in progress: call begin_tap() or begin_pour()")
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise InputError(f"max_steps: must be an integer >= 1, got {max_steps!r}")
        t0 = _time.perf_counter()
        try:
            return _backend.cycle_advance(int(max_steps))
        finally:
            self._cycle["wall_seconds"] += _time.perf_counter() - t0

    @property
    def cycle_progress(self) -> dict | None:
        """The tap or pour in progress: kind, label, steps so far and the relaxation bound; or None."""
        if self._cycle is None:
            return None
        st = _backend.cycle_state()
        return {"kind": self._cycle["kind"], "label": self._cycle["label"], "steps": st["steps"],
                "relax_steps": st["relax_steps"], "relax_max": st["relax_max"],
                "done": st["phase"] == _backend.PHASE_DONE}

    def finish(self) -> "TapRecord | PourRecord":
        """Measure the finished tap or pour and return its record."""
        self._live()
        cyc = self._cycle
        st = _backend.cycle_state() if cyc is not None else None
        if st is None or st["phase"] != _backend.PHASE_DONE:
            raise StateError("finish: no finished tap or pour; advance() it until it returns True")
        sc = _backend.scalars()
        state = _backend.get_state(self._n)
        from .analysis.packing import bulk_packing
        from .analysis.msd import bulk_movement
        pos, radii, vel = state["unwrapped_positions"], state["radii"], state["velocities"]
        # over the container's cross-section: the box's, or the tube's pi R^2 (docs/model.md §4.1),
        # in the region of the core's driver (BULK_REGION, D9)
        # (above a rough floor's fixed layer, docs/model.md §4.2)
        bp = bulk_packing(pos, radii, self._scene.box, fraction=_backend.BULK_REGION,
                          area=None if self._scene.container == "box" else self._scene.cross_section,
                          floor=self._scene.floor_base)
        self._cycle = None
        if cyc["kind"] == "pour":
            rec = PourRecord(seed=cyc["seed"], solids_fraction=bp.solids_fraction, fill_height=bp.fill_height,
                             time=sc["time"], steps=st["steps"], at_rest=st["at_rest"],
                             kinetic_energy=sc["kinetic_energy"], wall_seconds=cyc["wall_seconds"])
            self.pour_record = rec
            return rec
        self._taps = cyc["label"]
        d = pos - cyc["start"]
        sq = np.mean(d * d, axis=0)
        drift = np.mean(d, axis=0)
        if self._scene.msd:
            msd = _backend.msd()[0]
        else:
            msd = np.full(3, np.nan)
        self._history.append(pos)
        if len(self._history) > self._bulk_window:
            bulk = bulk_movement(pos, self._history[0]) / self._bulk_window
        else:
            bulk = math.nan
        return TapRecord(
            tap=cyc["label"], direction=cyc["direction"], gamma=cyc["gamma"], time=sc["time"],
            solids_fraction=bp.solids_fraction, fill_height=bp.fill_height,
            msd_x=float(msd[0]), msd_y=float(msd[1]), msd_z=float(msd[2]),
            msd_total=float(np.sqrt(np.sum(msd * msd))),
            sq_disp_x=float(sq[0]), sq_disp_y=float(sq[1]), sq_disp_z=float(sq[2]),
            drift_x=float(drift[0]), drift_y=float(drift[1]), drift_z=float(drift[2]),
            bulk_movement=float(bulk), kinetic_energy=sc["kinetic_energy"], rest_ke=st["rest_ke"],
            max_speed=float(np.sqrt(np.max(np.sum(vel * vel, axis=1)))),
            steps=st["steps"], relax_steps=st["relax_steps"], relax_time=st["relax_steps"] * sc["dt"],
            at_rest=int(st["at_rest"]), max_overlap=st["max_overlap"],
            coordination=(2.0 * sc["particle_contacts"] + sc["wall_contacts"]) / self._n,
            table_rebuilds=int(sc["table_rebuilds"] - cyc["rebuilds"]), wall_seconds=cyc["wall_seconds"],
            asleep_fraction=(sc["asleep_particle_steps"] - cyc.get("asleep_steps", 0.0)) / (self._n * max(1, st["steps"])),
            waveform=TAP_WAVEFORM_CODES[self._scene.tap_waveform],
        )

    def tap(self, direction: str | None = None, gamma: float | None = None,
            relax: RelaxPolicy | None = None, relax_time: float | None = None) -> TapRecord:
        """One whole tap (see :meth:`begin_tap`); returns its :class:`TapRecord`."""
        self.begin_tap(direction, gamma, relax, relax_time)
        while not self.advance(100_000):
            pass
        return self.finish()

    @property
    def tap_count(self) -> int:
        """Taps finished since the pour (or since the given positions)."""
        return self._taps

    # ------------------------------------------------------------------ checkpoints

    def checkpoint(self) -> tuple[dict[str, np.ndarray], dict]:
        """The complete state: (arrays, metadata). :meth:`restore` continues bit for bit.

        Taken between taps or in the middle of one; the arrays are the core's (contact
        histories and the Verlet table included) plus the tap in progress and the bulk-movement
        history kept in Python.
        """
        self._live()
        arrays = {"core/" + k: v for k, v in _backend.checkpoint_get().items()}
        arrays["python/history"] = np.array(list(self._history)) if self._history else np.zeros((0, self._n, 3))
        meta = {"taps": self._taps, "bulk_window": self._bulk_window, "cycle": None,
                "pour": dataclasses.asdict(self.pour_record) if self.pour_record else None}
        if self._cycle is not None:
            cyc = {k: v for k, v in self._cycle.items() if k != "start"}
            if "start" in self._cycle:
                arrays["python/tap_start"] = self._cycle["start"]
            meta["cycle"] = cyc
        return arrays, meta

    @classmethod
    def restore(cls, scene: Scene, arrays: dict, meta: dict, *, threads: int = 1,
                sort: bool = False, allow: tuple[str, ...] = ()) -> "Simulation":
        """A simulation continuing exactly from :meth:`checkpoint`'s (arrays, metadata), on ``threads``
        threads and with ``sort`` (bit for bit with the run that wrote it when both are the same:
        the checkpoint keeps the core's slot order).

        ``scene`` must be the scene the checkpoint was taken under, but for the fields of the tap
        protocol (:data:`RESTORE_MAY_CHANGE`: Gamma, the tap's frequency, duration and direction,
        the relaxation, the run's length, the pour), which act only from the next tap on: a
        branch at another Gamma restores its source's checkpoint under the changed scene. A
        checkpoint records the other fields (``core/scene_record``), and a scene where one
        differs is refused with :class:`tapdem.InputError` naming each field and both values,
        unless ``allow`` names its Scene field: a restore into a modified scene on purpose
        (``allow=("wall_friction",)`` taps a kept bed on with another wall friction). A scene of
        another time step or sphere count is refused whatever ``allow`` says. A refused restore
        leaves the simulation that was live before it as it was, still usable. Checkpoints
        written before the record existed have none: only their time step and sphere count are
        checked.
        """
        if not isinstance(scene, Scene):
            raise InputError(f"scene: expected a tapdem.Scene, got {type(scene).__name__}")
        allow = _check_allow(allow)
        threads = check_threads(threads)
        sort = check_sort(sort)
        bulk_window = int(meta.get("bulk_window", 10))
        if bulk_window < 1:
            raise InputError(f"bulk_window: must be an integer >= 1, got {bulk_window!r}")
        taps = int(meta["taps"])
        pour = PourRecord(**meta["pour"]) if meta.get("pour") else None
        core = {k[5:]: v for k, v in arrays.items() if k.startswith("core/")}
        if "positions" not in core:
            raise InputError("checkpoint: arrays missing: core/positions")
        n = int(np.asarray(core["positions"]).shape[-1])
        history = [np.array(snap) for snap in np.asarray(arrays.get("python/history", np.zeros((0, n, 3))))]
        cycle = None
        if meta.get("cycle"):
            cycle = dict(meta["cycle"])
            if "python/tap_start" in arrays:
                cycle["start"] = np.array(arrays["python/tap_start"])
        # the core checks the state against the scene before it releases anything: a refused
        # checkpoint leaves the live simulation (and the thread count and sorting it runs with)
        # as they were
        live = Simulation._owner
        before = (_backend.threads()[0], live._sort if live is not None else False)
        try:
            _backend.set_threads(threads)
            _backend.set_sort(sort)
            _backend.checkpoint_set(scene._token, core, allow)
        except BaseException:
            _backend.set_threads(before[0])
            _backend.set_sort(before[1])
            raise
        Simulation._owner = None  # the core now holds the restored state: the live one is retired, not released
        sim = cls(scene, bulk_window=bulk_window, threads=threads, sort=sort)
        sim._n = n
        sim._ready = True
        sim._taps = taps
        for snap in history:
            sim._history.append(snap)
        sim.pour_record = pour
        sim._cycle = cycle
        return sim

    # ------------------------------------------------------------------ state (copies)

    def _state(self) -> dict[str, np.ndarray]:
        self._live()
        return _backend.get_state(self._n)

    @property
    def scene(self) -> Scene:
        return self._scene

    @property
    def n_particles(self) -> int:
        return self._n

    @property
    def positions(self) -> np.ndarray:
        """Sphere centres (N, 3) [m], wrapped into the box in periodic directions."""
        return self._state()["positions"]

    @property
    def unwrapped_positions(self) -> np.ndarray:
        """Sphere centres (N, 3) [m] with periodic image shifts undone."""
        return self._state()["unwrapped_positions"]

    @property
    def images(self) -> np.ndarray:
        """Periodic image counters (N, 3), int."""
        return self._state()["images"]

    @property
    def velocities(self) -> np.ndarray:
        """Full-step velocities (N, 3) [m/s]: v(n-1/2) + a(n) dt/2."""
        return self._state()["velocities"]

    @property
    def angular_velocities(self) -> np.ndarray:
        """Full-step angular velocities (N, 3) [rad/s]."""
        return self._state()["angular_velocities"]

    @property
    def radii(self) -> np.ndarray:
        return self._state()["radii"]

    @property
    def forces(self) -> np.ndarray:
        """Contact forces (N, 3) at the current positions [N] (gravity not included)."""
        self._live()
        return _backend.get_forces(self._n)[0]

    @property
    def torques(self) -> np.ndarray:
        """Contact torques (N, 3) [N m]."""
        self._live()
        return _backend.get_forces(self._n)[1]

    def scalars(self) -> dict[str, float]:
        """Clocks, energies and contact counts in one dict (see ``tapdem._backend.SCALARS``)."""
        self._live()
        return _backend.scalars()

    @property
    def dt(self) -> float:
        """Time step [s]."""
        self._live()
        return _backend.clocks()[1]

    @property
    def time(self) -> float:
        """Simulated time since set-up [s]."""
        self._live()
        return _backend.clocks()[0]

    @property
    def step_count(self) -> int:
        self._live()
        return _backend.clocks()[2]

    @property
    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy at the current full step [J]."""
        return self.scalars()["kinetic_energy"]

    @property
    def elastic_energy(self) -> float:
        """Recoverable elastic energy stored in the contacts [J]."""
        return self.scalars()["elastic_energy"]

    # ------------------------------------------------------------------ MSD (thesis Eq. 2.8)

    @property
    def msd_sums(self) -> np.ndarray:
        """Thesis MSD running sums per direction (x, y, z) [m^2] since the last reset."""
        self._live()
        return _backend.msd()[0]

    @property
    def msd_steps(self) -> int:
        self._live()
        return _backend.msd()[1]

    def enable_msd(self, on: bool = True) -> None:
        """Switch the MSD accumulation inside the integration step on or off."""
        self._live()
        _backend.msd(enable=1 if on else 0)

    def reset_msd(self) -> None:
        self._live()
        _backend.msd(reset=True)

    # ------------------------------------------------------------------ diagnostics

    def check_neighbour_table(self) -> tuple[int, int]:
        """O(N^2) audit: (contacts missing from the Verlet table or wall lists, all contacts)."""
        self._live()
        return _backend.check_table()

    def _set_pair_kernel(self, kernel: str) -> None:
        """Testing aid: ``"fused"`` (the default, fortran/pair_kernel.f90) or ``"reference"`` (the
        pair loop through the scalar kernels of fortran/contact_law.f90). The same physics."""
        if kernel not in ("fused", "reference"):
            raise ValueError(f"pair kernel: must be 'fused' or 'reference', got {kernel!r}")
        self._live()
        _backend.set_kernel(kernel == "fused")

    def _set_wall_kernel(self, kernel: str) -> None:
        """Testing aid: the wall contacts ``"fast"`` (the default: wall by wall, fortran/forces.f90's
        ``wall_forces``) or ``"reference"`` (one ``wall_contact`` per near-wall entry). Bit for bit
        the same."""
        if kernel not in ("fast", "reference"):
            raise ValueError(f"wall kernel: must be 'fast' or 'reference', got {kernel!r}")
        self._live()
        _backend.set_wall_kernel(kernel == "fast")

    def set_threads(self, threads: int) -> None:
        """Change the thread count of a live simulation (``tapdem bench --threads 1 2`` interleaves
        counts on one bed). The last bits may change with the count."""
        self._live()
        self._threads = check_threads(threads)
        _backend.set_threads(self._threads)

    _set_threads = set_threads  #: the name the tests and older tools use

    def _set_inner_list(self, enabled: bool) -> None:
        """Testing aid: the fused kernel measures the gaps of its inner list (default) or of the
        whole Verlet table at every step. Bit for bit the same."""
        self._live()
        _backend.set_inner_list(enabled)

    def _set_full_model(self, full: bool) -> None:
        """Testing aid: evaluate the full model even where the scene makes it zero."""
        self._live()
        _backend.set_shortcuts(not full)
