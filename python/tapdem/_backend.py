"""The only module that imports the compiled extension ``tapdem._core``.

It checks dtypes and memory order on the way in, copies results on the way out, and turns the
core's status codes into exceptions. The codes and slot names it shares with the core (status
codes, the slots of ``api_scalars`` and ``api_cycle_state``, the phases) are read from the core
(:func:`codes`), never copied by hand. A scene lives in the core as a parsed, validated copy
named by a token (slot, serial) that every call acting on a scene takes: :func:`parse` makes one,
:func:`free` forgets it, and a call with a freed token is refused.
"""

from __future__ import annotations

import re

import numpy as np

from . import _core
from .errors import (
    InputError,
    NamelistError,
    NumericalError,
    StateError,
    TapdemError,
    TapdemIOError,
    TapdemMemoryError,
)

_api = _core.tapdem_api



def codes(which: str) -> dict[str, str]:
    """The codes or slots that the core shares with Python, by name (fortran/api.f90, api_codes).

    ``which``: ``"errors"``, ``"scalars"``, ``"cycle_real"``, ``"cycle_int"``, ``"phases"``,
    ``"directions"``, ``"relax"``. Values are the text of the code or 1-based slot.
    """
    text = _api.api_codes(which)
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    return dict(re.findall(r"(\w+)=\s*(\S+)", str(text)))


def _slots(which: str) -> tuple[str, ...]:
    named = {int(v): k for k, v in codes(which).items()}
    return tuple(named[i] for i in range(1, len(named) + 1))


#: status name of fortran/errors.f90 -> exception class; the codes are read from the core
_ERROR_CLASSES = {
    "parse": NamelistError,
    "value": InputError,
    "state": StateError,
    "numeric": NumericalError,
    "io": TapdemIOError,
    "alloc": TapdemMemoryError,
}
#: status code -> exception class
_ERRORS = {int(code): _ERROR_CLASSES[name] for name, code in codes("errors").items() if name != "ok"}
#: the phase code of a finished cycle (fortran/cycle.f90)
PHASE_DONE = int(codes("phases")["done"])


def error_message() -> str:
    """Message of the last failure in the core."""
    msg = _api.api_error_message()
    if isinstance(msg, bytes):
        msg = msg.decode("utf-8", "replace")
    return str(msg).strip()


def check(ierr) -> None:
    """Raise the exception that matches a core status code (0 = success)."""
    code = int(ierr)
    if code != 0:
        raise _ERRORS.get(code, TapdemError)(error_message())


def _text(value) -> str:
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return str(value).strip()


# ----------------------------------------------------------------------------- scene parameters


Token = tuple[int, int]


def parse(text: str, fit: bool = False) -> Token:
    """Parse and validate a namelist text; returns the token of the scene kept in the core.

    ``fit``: also check that the scene's spheres fit in its box (as for a namelist file, whose
    count is poured); a Scene is checked for that when it is poured.
    """
    if "\0" in text:
        raise NamelistError("namelist text contains a NUL character")
    slot, serial, ierr = _api.api_scene_parse(text, int(bool(fit)))
    check(ierr)
    return int(slot), int(serial)


def free(token: Token) -> None:
    """Forget a scene kept in the core (its token is refused afterwards)."""
    _api.api_scene_free(*token)


def ignored(token: Token) -> tuple[str, ...]:
    """The ignored legacy names (roles g and z) that the text of a scene assigned."""
    names_, ierr = _api.api_scene_ignored(*token)
    check(ierr)
    return tuple(_text(names_).split())


def get_real(token: Token, name: str, k: int = 0) -> float:
    value, ierr = _api.api_get_real(*token, name, k)
    check(ierr)
    return float(value)


def get_int(token: Token, name: str, k: int = 0) -> int:
    value, ierr = _api.api_get_int(*token, name, k)
    check(ierr)
    return int(value)


def get_str(token: Token, name: str) -> str:
    value, ierr = _api.api_get_str(*token, name)
    check(ierr)
    return _text(value)


def names(role: str) -> list[tuple[str, str]]:
    """Known namelist names of a role as (name, kind) pairs.

    role: ``"u"`` used legacy names, ``"g"`` ignored legacy names, ``"z"`` ignored legacy names that
    must be 0, ``"x"`` tapdem extensions; kind is ``"i"``, ``"r"`` or ``"s"``.
    """
    out = []
    for item in _text(_api.api_names(role)).split():
        name, _, kind = item.partition(":")
        out.append((name, kind))
    return out


def time_step(token: Token) -> float:
    """Time step of a scene [s]."""
    value, ierr = _api.api_time_step(*token)
    check(ierr)
    return float(value)


def geometry(token: Token) -> tuple[float, float]:
    """(the top of a rough floor's fixed layer above the floor plane [m], the container's
    horizontal cross-section [m^2]) of a scene, from the core's container (fortran/container.f90)."""
    base, area, ierr = _api.api_geometry(*token)
    check(ierr)
    return float(base), float(area)


def stability(token: Token) -> tuple[float, str, float]:
    """(omega*dt of the stiffest contact mode, its name, the accepted limit) of a scene."""
    wdt, which, limit, ierr = _api.api_stability(*token)
    check(ierr)
    return float(wdt), _text(which), float(limit)


# ----------------------------------------------------------------------------- simulation state


def _f64_3n(a, name: str, n: int) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != (n, 3):
        raise InputError(f"{name}: expected an array of shape ({n}, 3), got {arr.shape}")
    # (n, 3) C order is exactly Fortran's (3, n): pass the transpose, no copy
    return np.ascontiguousarray(arr).T


def lattice(token: Token, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    xo, ro, ierr = _api.api_lattice(*token, n, seed)
    check(ierr)
    return np.array(xo.T), np.array(ro)


def setup(token: Token, positions, velocities, angular_velocities, radii) -> None:
    """Set a simulation of a scene up from (N, 3) positions, velocities, spins and (N,) radii."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
        raise InputError(f"positions: expected an array of shape (N, 3) with N >= 1, got {pos.shape}")
    n = pos.shape[0]
    x0 = _f64_3n(pos, "positions", n)
    v0 = _f64_3n(velocities, "velocities", n)
    w0 = _f64_3n(angular_velocities, "angular_velocities", n)
    r0 = np.ascontiguousarray(np.asarray(radii, dtype=np.float64))
    if r0.shape != (n,):
        raise InputError(f"radii: expected an array of shape ({n},), got {r0.shape}")
    check(_api.api_setup(*token, x0, v0, w0, r0))


def step(nsteps: int) -> None:
    check(_api.api_step(int(nsteps)))


def get_state(n: int) -> dict[str, np.ndarray]:
    xo, xu, vo, wo, io, ro, ierr = _api.api_get_state(n)
    check(ierr)
    return {
        "positions": np.array(xo.T),
        "unwrapped_positions": np.array(xu.T),
        "velocities": np.array(vo.T),
        "angular_velocities": np.array(wo.T),
        "images": np.array(io.T),
        "radii": np.array(ro),
    }


def get_forces(n: int) -> tuple[np.ndarray, np.ndarray]:
    fo, to, ierr = _api.api_get_forces(n)
    check(ierr)
    return np.array(fo.T), np.array(to.T)


#: the names of the slots of api_scalars, in slot order (from the core)
SCALARS = _slots("scalars")


def scalars() -> dict[str, float]:
    out, ierr = _api.api_scalars()
    check(ierr)
    return dict(zip(SCALARS, (float(v) for v in out)))


def clocks() -> tuple[float, float, int]:
    """(time [s], dt [s], steps) without computing any observable."""
    t, dt, steps, ierr = _api.api_clocks()
    check(ierr)
    return float(t), float(dt), int(steps)


def start_tap(direction: int, gamma: float) -> None:
    check(_api.api_start_tap(int(direction), float(gamma)))


def msd(enable: int = -1, reset: bool = False) -> tuple[np.ndarray, int]:
    sums, steps = _api.api_msd(int(enable), int(bool(reset)))
    return np.array(sums), int(steps)


def set_shortcuts(enabled: bool) -> None:
    _api.api_set_shortcuts(int(bool(enabled)))


def set_kernel(fused: bool) -> None:
    _api.api_set_kernel(int(bool(fused)))


def set_wall_kernel(fast: bool) -> None:
    _api.api_set_wall_kernel(int(bool(fast)))


def set_threads(threads: int) -> None:
    """OpenMP threads of the core (1 .. MAX_THREADS; above 1 only in a build with OpenMP)."""
    check(_api.api_set_threads(int(threads)))


def set_sort(enabled: bool) -> None:
    """Spatial sorting of the spheres at the table rebuilds (a memory layout; off by default)."""
    check(_api.api_set_sort(1 if enabled else 0))


def sort_state(n: int) -> tuple[bool, int, np.ndarray]:
    """(sorting on, rebuilds that permuted the slots since set-up or restore, the 0-based particle
    held in each slot)."""
    on, sorts, ids, ierr = _api.api_sort_state(n)
    check(ierr)
    return bool(on), int(sorts), np.array(ids, dtype=np.int64)


def threads() -> tuple[int, int]:
    """(threads set, threads that ran the last threaded pair kernel; 0 if none has run)."""
    requested, team = _api.api_threads()
    return int(requested), int(team)


def set_inner_list(enabled: bool) -> None:
    _api.api_set_inner_list(int(bool(enabled)))


def inner_list_stats() -> tuple[int, int]:
    """(length of the fused kernel's inner list, -1 if none is in use; lists made so far)."""
    length, made = _api.api_inner_list_stats()
    return int(length), int(made)


def cbrt(values: np.ndarray) -> np.ndarray:
    """The pair kernel's cube root (valid on [2**-126, 2**127]), for its test against libm."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    return _api.api_cbrt(values)


def check_table() -> tuple[int, int]:
    missed, contacts, ierr = _api.api_check_table()
    check(ierr)
    return int(missed), int(contacts)


def tangential_path(ds, fn, mu: float, kt0: float, gexp: float) -> np.ndarray:
    """Drive the tangential kernel along slip increments ds (m, 3) under normal forces fn (m,)."""
    ds = np.asarray(ds, dtype=np.float64)
    fn = np.ascontiguousarray(np.asarray(fn, dtype=np.float64))
    if ds.ndim != 2 or ds.shape[1] != 3 or fn.shape != (ds.shape[0],):
        raise InputError("tangential_path: ds must be (m, 3) and fn (m,)")
    s_out = _api.api_tangential_path(np.ascontiguousarray(ds).T, fn, float(mu), float(kt0), float(gexp))
    return np.array(s_out.T)


def contact_path(xs, vs, ws) -> tuple[np.ndarray, np.ndarray]:
    """Set positions, half-step velocities and spins to xs[k], vs[k], ws[k] (each (m, n, 3)) and
    evaluate the live simulation's forces at each k; returns forces and torques, (m, n, 3) each."""
    arrs = [np.ascontiguousarray(np.asarray(a, dtype=np.float64)) for a in (xs, vs, ws)]
    if arrs[0].ndim != 3 or arrs[0].shape[2] != 3 or any(a.shape != arrs[0].shape for a in arrs):
        raise InputError("contact_path: xs, vs and ws must all be (m, n, 3)")
    fo, to, ierr = _api.api_contact_path(*(a.T for a in arrs))
    check(ierr)
    return np.array(fo.T), np.array(to.T)


def release() -> None:
    _api.api_release()


# ----------------------------------------------------------------------------- protocol


def pour(token: Token, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random pour column of a scene: positions (n, 3), velocities (n, 3), radii (n,)."""
    xo, vo, ro, ierr = _api.api_pour(*token, n, int(seed))
    check(ierr)
    return np.array(xo.T), np.array(vo.T), np.array(ro)


def begin_tap(number: int, choice: int, gamma: float, mode: int, t_relax: float, t_check: float,
              rest_ke: float, rest_speed: float, rest_needed: int, rest_region: float,
              overlap_limit: float) -> None:
    """Begin tap ``number`` through the core's protocol driver (fortran/driver.f90): ``choice`` 1
    vertical, 2 horizontal, 3 alternating; refused (StateError naming tmax) past ``max_time``."""
    check(_api.api_begin_tap(int(number), int(choice), float(gamma), int(mode), float(t_relax),
                             float(t_check), float(rest_ke), float(rest_speed), int(rest_needed),
                             float(rest_region), float(overlap_limit)))


def begin_pour(mode: int, t_settle: float, t_check: float, rest_ke: float, rest_speed: float,
               rest_needed: int, rest_region: float, overlap_limit: float) -> None:
    """Begin the settling of a pour through the driver: at most ``t_settle`` and ``max_time``."""
    check(_api.api_begin_pour(int(mode), float(t_settle), float(t_check), float(rest_ke), float(rest_speed),
                              int(rest_needed), float(rest_region), float(overlap_limit)))


def tap_rules(choice: int, number: int, t_relax: float) -> tuple[int, bool, float]:
    """The driver's rules: (direction of tap ``number`` for ``choice``, 0 if unknown; whether a tap
    with relaxation bound ``t_relax`` begun now ends by ``max_time``; the latest time it ends)."""
    direction, fits, t_end = _api.api_tap_rules(int(choice), int(number), float(t_relax))
    return int(direction), bool(fits), float(t_end)


#: the region of the bulk solids fraction, a fraction of the fill height (D9; fortran/driver.f90)
BULK_REGION = float(codes("driver")["bulk_region"])


def cycle_advance(max_steps: int) -> bool:
    done, ierr = _api.api_cycle_advance(int(max_steps))
    check(ierr)
    return bool(done)


#: the slots of api_cycle_state (from the core)
_CYCLE_REAL = _slots("cycle_real")
_CYCLE_INT = _slots("cycle_int")


def cycle_state() -> dict[str, float]:
    """The record of the cycle in progress: largest overlap / smaller radius, rest measures, phase
    (:data:`PHASE_DONE` once over), label, steps, relaxation steps and bound, at rest."""
    rs, is_ = _api.api_cycle_state()
    out = {name: float(v) for name, v in zip(_CYCLE_REAL, rs)}
    out.update({name: int(v) for name, v in zip(_CYCLE_INT, is_)})
    out["at_rest"] = bool(out["at_rest"])
    return out


#: the checkpoint arrays, in the order of api_checkpoint_get / api_checkpoint_set, and the dtype of
#: each: both read from the core (CHECKPOINT_ARRAYS of fortran/api.f90), never listed here
_CHECKPOINT_KINDS = {name: {"r": np.float64, "i": np.int32, "l": np.int64}[kind]
                     for name, kind in codes("checkpoint").items()}
CHECKPOINT_ARRAYS = tuple(_CHECKPOINT_KINDS)
#: the limits the core enforces (api_codes('limits')): the largest OpenMP thread count
MAX_THREADS = int(codes("limits")["max_threads"])
#: the checkpoint's record of the scene it was taken under: the ASCII text "name=value ..." of every
#: scene field but those of the tap protocol (fortran/checkpoint.f90, scene_record), as uint8
SCENE_RECORD = "scene_record"
#: arrays a checkpoint written before they existed lacks, read as this (sleep_state: every sphere
#: awake, counters 0; scene_record: none, so that only the time step and sphere count are checked)
_CHECKPOINT_OPTIONAL = ("sleep_state", SCENE_RECORD, "floor_wall_list", "floor_wall_history", "floor_wall_direction",
                        "floor_wall_scalars")
#: the shapes of the optional arrays a checkpoint lacks, for N spheres (the rough floor's wall slots,
#: fortran/checkpoint.f90: 8 slots, 16 scalars; absent means no rough floor)
_CHECKPOINT_DEFAULT_SHAPES = {"sleep_state": lambda n: (3, n), "floor_wall_list": lambda n: (n, 8),
                              "floor_wall_history": lambda n: (6, 8, n), "floor_wall_direction": lambda n: (8, n),
                              "floor_wall_scalars": lambda n: (16,)}
#: checkpoint format 1 (fortran/checkpoint.f90) had no slot_particle: its slots are the identity
_CHECKPOINT_V1_MISSING = {"slot_particle"}


def checkpoint_get() -> dict[str, np.ndarray]:
    """The complete core state as named arrays (Fortran index order, see fortran/checkpoint.f90).

    The particle arrays are in the particles' original order; the contact data index the core's
    slots, and ``slot_particle[s]`` is the (1-based) particle in slot s (spatial sorting).
    ``scene_record`` is the record of the scene (uint8 ASCII; :func:`scene_record_text`)."""
    n, npr, _, _, nrec, ierr = _api.api_checkpoint_size()
    check(ierr)
    out = _api.api_checkpoint_get(n, npr, nrec)
    check(out[-1])
    arrays = {name: np.array(a, order="C") for name, a in zip(CHECKPOINT_ARRAYS, out[:-2])}
    arrays[SCENE_RECORD] = np.asarray(out[-2], dtype=np.uint8)
    return arrays


def scene_record_text(state: dict) -> str:
    """The scene record of a checkpoint as text ('' if it has none)."""
    rec = state.get(SCENE_RECORD)
    return "" if rec is None else bytes(np.asarray(rec, dtype=np.uint8)).decode("ascii", "replace")


def checkpoint_set(token: Token, state: dict, allow: tuple[str, ...] = ()) -> None:
    """Restore a state of :func:`checkpoint_get` under a scene: refused (InputError) if it belongs to
    another, one with another time step, sphere count, or value of a field in its scene record
    that ``allow`` (Scene field names) does not name. A refused state leaves the core's
    simulation as it was."""
    state = dict(state)
    missing = [k for k in CHECKPOINT_ARRAYS if k not in state and k not in _CHECKPOINT_OPTIONAL]
    if set(missing) == _CHECKPOINT_V1_MISSING and "int_scalars" in state and int(np.asarray(state["int_scalars"])[0]) == 1:
        state["slot_particle"] = np.arange(1, np.asarray(state["positions"]).shape[-1] + 1)  # format 1: identity
        missing = []
    if missing:
        raise InputError(f"checkpoint: arrays missing: {', '.join(missing)}")
    n_pos = np.shape(state["positions"])[-1] if np.ndim(state["positions"]) == 2 else 0
    arg = {}
    for name, dtype in _CHECKPOINT_KINDS.items():
        a = np.asarray(state[name]) if name in state else np.zeros(_CHECKPOINT_DEFAULT_SHAPES[name](n_pos), dtype=dtype)
        arg[name] = np.asfortranarray(a.astype(dtype))
    n = arg["positions"].shape[1] if arg["positions"].ndim == 2 else -1
    if arg["positions"].shape != (3, n) or arg["table_partner"].ndim != 1:
        raise InputError("checkpoint: positions must have shape (3, N)")
    npairs = arg["table_partner"].shape[0]
    if npairs == 0:  # f2py cannot pass arrays of length 0: one unused entry (api_checkpoint_set)
        for name, shape in (("table_partner", (1,)), ("pair_history", (6, 1)), ("pair_direction", (1,))):
            if arg[name].size != 0:
                raise InputError(f"checkpoint: {name} has entries but the table has no pairs")
            arg[name] = np.zeros(shape, dtype=arg[name].dtype, order="F")
    for name, shape in _CHECKPOINT_DEFAULT_SHAPES.items():
        if arg[name].shape != shape(n):
            raise InputError(f"checkpoint: {name} must have shape {shape(n)} for N = {n} spheres, got {arg[name].shape}")
    args = [arg[name] for name in CHECKPOINT_ARRAYS]
    rec = np.asarray(state.get(SCENE_RECORD, np.zeros(0, dtype=np.uint8)))
    if rec.ndim != 1 or (rec.size and not np.issubdtype(rec.dtype, np.integer)):
        raise InputError("checkpoint: scene_record must be a 1-d array of character codes")
    codes_ = np.zeros(max(rec.size, 1), dtype=np.int32)  # (one unused entry for a checkpoint without one)
    codes_[:rec.size] = rec
    allow_text = " ".join(allow)
    check(_api.api_checkpoint_set(*token, npairs, *args, int(rec.size), codes_, allow_text))


def bulk_solids_fraction(fraction: float = 0.8) -> tuple[float, float]:
    """(nu, fill height [m]) computed in the core, as tapdem-sim reports it."""
    nu, h, ierr = _api.api_bulk_solids_fraction(float(fraction))
    check(ierr)
    return float(nu), float(h)
