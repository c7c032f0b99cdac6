"""Scenes: a validated, frozen description of one tapdem simulation.

A :class:`Scene` holds every parameter of the thesis model and protocol under a descriptive name;
``docs/inputs.md`` maps each one to its legacy namelist name. Validation is done by the Fortran
core (the same code that checks ``tapdem-sim`` input), so a scene built in Python and a namelist
file read by the executable obey exactly the same rules.

Example
-------
>>> import tapdem
>>> scene = tapdem.Scene(restitution=0.8, lateral_walls="solid")
>>> f"{scene.dt:.6e}"
'5.952793e-06'
>>> tapdem.Scene(restitution=1.5)
Traceback (most recent call last):
...
tapdem.errors.InputError: restitution (elast): must be in (0, 1], got  1.50000E+00
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import types
import weakref
from dataclasses import dataclass, field
from typing import Iterable

from . import _backend
from . import _parameters as _table
from .errors import InputError

__all__ = ["Scene", "FIELDS", "LATERAL_WALLS", "TAP_DIRECTIONS", "TAP_WAVEFORMS", "CONTAINERS", "FLOOR_LATTICES", "POUR_METHODS", "THESIS_KNOBS", "THESIS_STEPS_PER_COLLISION"]

#: every scene field that is a speed knob (docs/accuracy.md), at its value in the thesis protocol:
#: p of Eq. 2.10, no sleeping spheres; from the table of parameters' column ``thesis``, as
#: ``tapdem-sim --thesis-protocol`` takes them. ``Scene()`` differs from these only by the knobs
#: that passed on the thesis bed; :func:`tapdem.thesis_protocol` and the runs that mean the thesis
#: protocol (``tapdem reproduce``, the accuracy study's reference, the bench bed) set all of them,
#: so that a knob made default later does not enter them.
THESIS_KNOBS = types.MappingProxyType({p.field: p.thesis for p in _table.PARAMETERS if p.thesis is not None})

#: p of thesis Eq. 2.10 in the thesis protocol (Appendix B: ntcol = 40). ``Scene()``'s default is
#: 20, a speed knob that passed on the thesis bed (docs/accuracy.md, "Validation on the thesis
#: bed"); code that means the thesis's time step names this.
THESIS_STEPS_PER_COLLISION = THESIS_KNOBS["steps_per_collision"]



def _choices(legacy: str) -> tuple[str, ...]:
    return tuple(word for word, _, _ in _table.row(legacy).choices)


#: the words of the string fields, in the order of their core codes (the table's choices)
LATERAL_WALLS = _choices("walls")
TAP_DIRECTIONS = _choices("tapdir")
LAW_PRECISIONS = _choices("lawprec")
TAP_WAVEFORMS = _choices("tapwave")
CONTAINERS = _choices("contain")
FLOOR_LATTICES = _choices("floorlat")
POUR_METHODS = _choices("pour")
_CHOICES = {"lateral_walls": LATERAL_WALLS, "tap_direction": TAP_DIRECTIONS, "law_precision": LAW_PRECISIONS,
            "tap_waveform": TAP_WAVEFORMS, "container": CONTAINERS, "floor_lattice": FLOOR_LATTICES,
            "pour_method": POUR_METHODS}
#: words that were choices once, with why they are gone (the table's ``removed``)
_REMOVED = {f.field_name: dict(f.removed) for f in _table.PARAMETERS if f.removed}


@dataclass(frozen=True)
class _Field:
    """How one Scene field is written to and read from the legacy namelist."""

    name: str  # Scene attribute
    legacy: tuple[str, ...]  # namelist names (one per component for tuples)
    kind: str  # "r" real, "i" integer, "s" string, "b" 0/1 flag
    unit: str
    doc: str
    default: object = None
    omit: bool = False  # written only when it differs from its default (the table's omit)


def _fields_of_table() -> tuple[tuple[_Field, ...], list[tuple]]:
    """FIELDS and the dataclass field specs (name, type, default) of the Scene, from the table."""
    fields, specs = [], []
    types = {"r": float, "i": int, "s": str, "b": bool}
    for name, rows in _table.scene_fields():
        p = rows[0]
        if len(rows) > 1:
            specs.append((name, tuple[float, float, float], field(default=tuple(r.default for r in rows))))
        else:
            specs.append((name, types[p.kind], field(default=p.default)))
        if p.group:
            if p.legacy == "number":  # the groups k >= 2 of number(k) and radius(k)
                specs.append(("extra_groups", tuple[tuple[int, float], ...], field(default=())))
            continue
        doc = next(r.comment for r in rows if r.comment)
        fields.append(_Field(name, tuple(r.legacy for r in rows), p.kind, p.unit, doc,
                             p.default if len(rows) == 1 else None, p.omit))
    return tuple(fields), specs


#: Every Scene field except the particle groups, in namelist order (from the table of parameters).
FIELDS, _SPECS = _fields_of_table()
_FIELD_BY_NAME = {f.name: f for f in FIELDS}


def _real(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or isinstance(value, complex):
        try:
            import numpy as np

            if isinstance(value, np.floating | np.integer):
                return float(value)
        except ImportError:  # pragma: no cover
            pass
        raise InputError(f"{name}: expected a real number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise InputError(f"{name}: must be finite, got {value!r}")
    return out


def _int(name: str, value) -> int:
    import numpy as np

    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name}: expected an integer, got {value!r}")
    out = int(value)
    if abs(out) > 2**31 - 1:
        raise InputError(f"{name}: {out} is out of the 32-bit integer range")
    return out


def _fmt_real(x: float) -> str:
    """Shortest text that reads back as exactly the same double (Fortran accepts Python's repr)."""
    return repr(float(x))


def _scene_from_fields(cls, values: dict) -> "Scene":
    """A scene made again from its field values (pickling and copying, Scene.__reduce__)."""
    return cls(**values)


#: the fields of Scene, generated from the table of parameters (tapdem/_parameters.py)
_SceneFields = dataclasses.make_dataclass("_SceneFields", _SPECS, frozen=True)


@dataclass(frozen=True)
class Scene(_SceneFields):
    """One tapdem scene: box, walls, contact law, time step and tap protocol (SI units).

    The fields, their defaults and their legacy names come from the table of scene parameters
    (``tapdem._parameters``; docs/inputs.md has it in full). The defaults are the thesis values of
    Appendix B with periodic walls and Gamma = 3, except ``steps_per_collision``: 20, a speed knob
    priced on the thesis bed, where the thesis has 40 (:data:`THESIS_STEPS_PER_COLLISION`;
    :func:`tapdem.thesis_protocol` gives the thesis protocol as it was). Invalid values raise
    :class:`tapdem.InputError` naming the field, its legacy name and the allowed range. Use
    :meth:`replace` for a modified copy. ``radius`` and ``n_particles`` are group 1;
    ``extra_groups`` holds groups 2.. as ``(count, radius)`` pairs.
    """

    #: ignored legacy names that the namelist file this scene came from assigned (not compared)
    ignored: tuple[str, ...] = field(default=(), compare=False, repr=False)

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        for name in ("box", "gravity"):
            value = getattr(self, name)
            try:
                items = tuple(value)
            except TypeError:
                raise InputError(f"{name}: expected 3 numbers, got {value!r}") from None
            if len(items) != 3:
                raise InputError(f"{name}: expected 3 numbers, got {len(items)}")
            set_(name, tuple(_real(f"{name}[{i}]", v) for i, v in enumerate(items)))
        for f in FIELDS:
            if f.name in ("box", "gravity"):
                continue
            value = getattr(self, f.name)
            if f.kind == "r":
                set_(f.name, _real(f.name, value))
            elif f.kind == "i":
                set_(f.name, _int(f.name, value))
            elif f.kind == "b":
                if not isinstance(value, (bool, int)) or int(value) not in (0, 1):
                    raise InputError(f"{f.name}: expected True or False, got {value!r}")
                set_(f.name, bool(value))
            else:
                allowed = _CHOICES[f.name]
                why = _REMOVED.get(f.name, {}).get(value) if isinstance(value, str) else None
                if why:
                    raise InputError(f"{f.name} ({f.legacy[0]}): {value!r} was {why}")
                if value not in allowed:
                    raise InputError(
                        f"{f.name} ({f.legacy[0]}): must be one of {', '.join(map(repr, allowed))}, got {value!r}"
                    )
        set_("radius", _real("radius", self.radius))
        set_("n_particles", _int("n_particles", self.n_particles))
        groups = []
        for k, g in enumerate(self.extra_groups, start=2):
            try:
                count, radius = g
            except (TypeError, ValueError):
                raise InputError(f"extra_groups: group {k} must be a (count, radius) pair, got {g!r}") from None
            groups.append((_int(f"extra_groups: count of group {k}", count), _real(f"extra_groups: radius of group {k}", radius)))
            if groups[-1][0] < 1:
                # the core would drop an empty trailing group silently, and the scene would not round-trip
                raise InputError(f"extra_groups[{k - 2}] count (number({k})): must be >= 1, got {groups[-1][0]}")
        if len(groups) + 1 > 8:
            raise InputError(f"extra_groups: at most 7 extra groups (8 in all), got {len(groups)}")
        set_("extra_groups", tuple(groups))
        set_("ignored", tuple(self.ignored))
        try:
            token = _backend.parse(self.to_namelist_text())
        except InputError as exc:
            # the core names the line of the generated text: meaningless for keyword fields
            msg = re.sub(r"\s*\((line|override) \d+\)$", "", str(exc))
            raise type(exc)(re.sub(r"^(line|override) \d+: ", "", msg)) from None
        # the core keeps the parsed scene until this object is gone; calls that act on the scene
        # (a Simulation's pour, set-up, restore) name it by this token
        set_("_token", token)
        weakref.finalize(self, _backend.free, token)
        set_("_dt", _backend.time_step(token))
        # the container's measures, from the core's container module (one definition, in Fortran)
        base, area = _backend.geometry(token)
        set_("_floor_base", base)
        set_("_cross_section", area)

    def __reduce__(self):
        # a copy or an unpickled scene (another process) parses its own text: a token is only
        # valid in the process and for the object that made it
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return (_scene_from_fields, (type(self), values))

    # ------------------------------------------------------------------ derived quantities

    @property
    def groups(self) -> tuple[tuple[int, float], ...]:
        """All free-particle groups as (count, radius [m]) pairs, group 1 first."""
        return ((self.n_particles, self.radius),) + self.extra_groups

    @property
    def total_particles(self) -> int:
        return sum(c for c, _ in self.groups)

    @property
    def dt(self) -> float:
        """Time step [s]: ``time_step``, or thesis Eq. 2.10 with the smallest sphere when it is 0
        (computed by the core once, when the scene is made)."""
        return self._dt

    @property
    def g(self) -> float:
        """Magnitude of gravity [m/s^2]."""
        return math.sqrt(sum(c * c for c in self.gravity))

    @property
    def tap_velocity_amplitude(self) -> float:
        """v_amp = Gamma g / (2 pi f) [m/s] (thesis Eq. B.1; legacy ``vamp``)."""
        return self.gamma * self.g / (2.0 * math.pi * self.tap_frequency)

    @property
    def tap_amplitude(self) -> float:
        """A = Gamma g / (2 pi f)^2 [m] (docs/model.md §5, D7)."""
        return self.gamma * self.g / (2.0 * math.pi * self.tap_frequency) ** 2

    @property
    def cross_section(self) -> float:
        """The container's horizontal cross-section [m^2]: ``box[0]*box[2]``, or ``pi R^2`` for the
        cylinder (``container_radius``; docs/model.md §4.1), as the core's container reckons it
        (computed once, when the scene is made)."""
        return self._cross_section

    @property
    def floor_base(self) -> float:
        """The top of a rough floor's fixed layer above the floor plane, ``2*floor_sphere_radius``
        [m] (0 without a floor lattice): the bottom of the bulk region of D9 and where heights are
        reckoned from (docs/model.md §4.2), as the core's container reckons it (computed once, when
        the scene is made)."""
        return self._floor_base

    @property
    def cylinder(self) -> tuple[float, float, float] | None:
        """The tube at rest, ``(x_axis, z_axis, R)`` [m] (its axis is the box's centre line), for a
        cylindrical container; None for a box (docs/model.md §4.1). The ``cylinder`` argument of
        :func:`tapdem.analysis.voronoi_solids_fraction`."""
        if self.container == "cylinder":
            return (0.5 * self.box[0], 0.5 * self.box[2], self.container_radius)
        return None

    @property
    def tap_motion_time(self) -> float:
        """How long the boundaries move in one tap [s]: ``1/(2f)`` for the half-sine, ``1/f`` for
        the full cycle (docs/model.md §5). ``tap_duration`` (``tbump``) is the half period either way."""
        return (1.0 if self.tap_waveform == "full-sine" else 0.5) / self.tap_frequency

    def radii(self):
        """Radii of all free particles in group order [m] (numpy array)."""
        import numpy as np

        return np.concatenate([np.full(c, r, dtype=np.float64) for c, r in self.groups])

    def mass(self, radius: float | None = None) -> float:
        """Mass of a sphere of the given radius (default group 1) [kg]."""
        r = self.radius if radius is None else radius
        return self.density * 4.0 / 3.0 * math.pi * r**3

    def replace(self, **changes) -> "Scene":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ namelist I/O

    def to_namelist_text(self, title: Iterable[str] = ("tapdem scene", "")) -> str:
        """The scene as a legacy namelist text: two title lines, then one record per line."""
        titles = list(title)[:2]
        titles += [""] * (2 - len(titles))
        lines = [t.replace("\n", " ") for t in titles] + [""]

        def rec(name, value, comment):
            lines.append(f"&var {name} = {value} /{comment}")

        rec("np", self.total_particles, "number of free particles")
        for k, (count, radius) in enumerate(self.groups, start=1):
            rec(f"number({k})", count, f"particles in group {k}")
            rec(f"radius({k})", _fmt_real(radius), f"radius of group {k} [m]")
        for f in FIELDS:
            value = getattr(self, f.name)
            if f.omit and value == f.default:
                continue
            unit = f" [{f.unit}]" if f.unit else ""
            if f.kind == "r" and len(f.legacy) == 3:
                for leg, v in zip(f.legacy, value):
                    rec(leg, _fmt_real(v), f"{f.name}: {f.doc}{unit}")
                continue
            if f.kind == "r":
                text = _fmt_real(value)
            elif f.kind == "b":
                text = str(int(value))
            elif f.kind == "s":
                text = f"'{value}'"
            else:
                text = str(value)
            rec(f.legacy[0], text, f"{f.name}: {f.doc}{unit}")
        return "\n".join(lines) + "\n"

    def to_namelist(self, path: str | os.PathLike, title: Iterable[str] = ("tapdem scene", "")) -> None:
        """Write the scene as a legacy namelist file that :meth:`from_namelist` and tapdem-sim read."""
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(self.to_namelist_text(title))

    @classmethod
    def from_namelist_text(cls, text: str) -> "Scene":
        """Scene from a namelist text (two title lines, then ``&var`` records)."""
        # a text is read as tapdem-sim reads it: its spheres must also fit in its box
        tok = _backend.parse(text, fit=True)
        try:
            ignored = _backend.ignored(tok)
            kwargs = {}
            for f in FIELDS:
                if f.kind == "r" and len(f.legacy) == 3:
                    kwargs[f.name] = tuple(_backend.get_real(tok, leg) for leg in f.legacy)
                elif f.kind == "r":
                    kwargs[f.name] = _backend.get_real(tok, f.legacy[0])
                elif f.kind == "i":
                    kwargs[f.name] = _backend.get_int(tok, f.legacy[0])
                elif f.kind == "b":
                    kwargs[f.name] = bool(_backend.get_int(tok, f.legacy[0]))
                else:
                    kwargs[f.name] = _backend.get_str(tok, f.legacy[0])
            ngroups = _backend.get_int(tok, "ngroups")
            groups = [(_backend.get_int(tok, "number", k), _backend.get_real(tok, "radius", k))
                      for k in range(1, ngroups + 1)]
        finally:
            _backend.free(tok)
        kwargs["n_particles"], kwargs["radius"] = groups[0]
        kwargs["extra_groups"] = tuple(groups[1:])
        return cls(**kwargs, ignored=ignored)

    @classmethod
    def from_namelist(cls, path: str | os.PathLike) -> "Scene":
        """Scene from a legacy namelist file such as the thesis's Appendix B input.

        Errors name the file and the line. Ignored legacy variables found in the file are listed in
        ``scene.ignored``.
        """
        try:
            with open(path, encoding="utf-8", errors="replace") as fh:
                text = fh.read()
        except OSError as exc:
            raise InputError(f"cannot read namelist file {os.fspath(path)}: {exc.strerror}") from None
        try:
            return cls.from_namelist_text(text)
        except InputError as exc:
            raise type(exc)(f"{os.fspath(path)}: {exc}") from None
