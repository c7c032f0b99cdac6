"""The table of scene parameters: the one place where a parameter is declared.

Every name the legacy namelist reader knows is one row: its legacy name, the ``Scene`` field it
sets (if any), kind, role, unit, default, rule and doc line. From this table

- the build generates the Fortran side (``tools/gen_param_table.py``, run by meson): the
  ``params_t`` type with its defaults, the namelist group and its legacy variables with their
  defaults, the tables of known names, the copy of each direct value into ``params_t``, the
  choice and flag checks, the getters by legacy name and the simple range checks of
  ``validate_params``;
- ``tapdem.Scene`` takes its fields, defaults and ``FIELDS`` (the namelist write order);
- ``python python/tapdem/_parameters.py --docs docs/inputs.md`` rewrites the variable tables of
  docs/inputs.md (``tests/test_parameters.py`` checks they are up to date).

This module is plain data plus the docs renderer: it imports nothing from tapdem, so the build
can load it before the extension exists. docs/architecture.md says how to add a parameter.

Columns of a row (``Param``):

legacy
    namelist name (at most 8 characters, lower case).
kind
    ``r`` real, ``i`` integer, ``s`` quoted string (one of ``choices``), ``b`` 0/1 flag (a
    ``bool`` in Python, an integer in the namelist).
role
    ``u`` legacy name that tapdem uses, ``x`` tapdem extension, ``g`` ignored legacy name,
    ``z`` ignored legacy name that must be 0.
field
    the ``Scene`` field (and ``params_t`` component) it sets, ``"box[0]"`` for a component of a
    vector field; empty for legacy names that only feed a derived value.
unit, default, doc
    SI unit (ASCII), default (a Python value: it is the default of the Scene field, of the
    ``params_t`` component and of the legacy variable), meaning (docs/inputs.md).
rule
    the allowed values. ``> 0``, ``>= 0``, ``in (0, 1]``, ``in [0, 1)``, ``>= 1`` on a field are
    checked by generated code in ``validate_params`` (in table order, before the hand-written
    rules); ``= 0`` is checked while resolving (the message gives ``why``); any other text is
    documentation of a rule written by hand in ``validate_params`` or ``resolve``.
comment
    the one-line doc of a Scene field (namelist comments written by ``Scene.to_namelist_text``,
    the Scene docstring); on the first row of a field only.
label
    how error messages name the value, by default ``"field (legacy)"``.
derived
    True when ``resolve`` (fortran/namelist_io.f90) computes the field by hand (exclusive pairs,
    groups, ``vamp``, ``tbump``), False when the legacy value is copied as it is.
choices
    for ``s``: ``(word, Fortran constant, code)`` in code order.
removed
    for ``s``: ``(word, why)`` of words that were choices once: the core and ``Scene`` refuse
    each with its own message (``why`` ends the message), not as an unknown word.
field_text, default_text, why
    docs/inputs.md overrides: the "Scene field" and "default" cells, and why a name is ignored
    (roles ``g``, ``z``) or must be 0.
omit
    True for an optional knob that ``Scene.to_namelist_text`` writes only when it differs from its
    default, so that the text of a scene without it stays what it was before the knob existed
    (the stored reference runs and the ensembles compare that text).
protocol
    True for a field of the tap protocol (Gamma, the tap's shape and direction, the relaxation,
    the run's length, the pour): it acts only when the next tap, pour or run begins, so a
    checkpoint may be restored under a scene where it differs (a branch at another Gamma). Every
    other field is recorded in each checkpoint (``scene_record``, docs/protocol.md, "Checkpoints
    and resume"), and a restore under a scene where one differs is refused unless the caller
    names it (``Simulation.restore(..., allow=...)``).
"""

from __future__ import annotations

import re
import sys
from typing import NamedTuple

__all__ = ["Param", "PARAMETERS", "MAX_GROUPS", "SIMPLE_RULES", "row", "scene_fields", "protocol_fields",
           "render_docs"]

MAX_GROUPS = 8  #: particle groups number(k), radius(k)

#: rules checked by generated code in validate_params (anything else is checked by hand)
SIMPLE_RULES = ("> 0", ">= 0", "in (0, 1]", "in [0, 1)", ">= 1")


class Param(NamedTuple):
    legacy: str
    kind: str
    role: str
    field: str = ""
    unit: str = ""
    default: object = 0
    rule: str = ""
    doc: str = ""
    comment: str = ""
    label: str = ""
    derived: bool = False
    choices: tuple = ()
    field_text: str = ""
    default_text: str = ""
    why: str = ""
    omit: bool = False
    protocol: bool = False
    removed: tuple = ()
    #: a speed knob's value in the thesis protocol (None: not a knob); tapdem.THESIS_KNOBS and
    #: tapdem-sim's --thesis-protocol (THESIS_KNOB_RECORDS of the generated Fortran) come from it
    thesis: object = None

    @property
    def field_name(self) -> str:
        """The Scene field without its component index."""
        return self.field.split("[")[0]

    @property
    def component(self) -> int | None:
        """0-based component of a vector field, None for a scalar."""
        m = re.search(r"\[(\d)\]$", self.field)
        return int(m.group(1)) if m else None

    @property
    def message_label(self) -> str:
        return self.label or f"{self.field} ({self.legacy})"

    @property
    def group(self) -> bool:
        """number(k) and radius(k): arrays over the particle groups."""
        return self.legacy in ("number", "radius")


_WALLS = (("periodic", "WALLS_PERIODIC", 0), ("solid", "WALLS_SOLID", 1), ("solid-moving", "WALLS_SOLID_MOVING", 2))
_TAPDIR = (("vertical", "TAP_VERTICAL", 1), ("horizontal", "TAP_HORIZONTAL", 2), ("alternating", "TAP_ALTERNATING", 3))
_LAWPREC = (("double", "LAW_DOUBLE", 0),)
_LAWPREC_REMOVED = (("single", "removed, since it measured no faster than 'double' (docs/model.md sec. 10.2)"),)
_CONTAINER = (("box", "CONTAINER_BOX", 0), ("cylinder", "CONTAINER_CYLINDER", 1))
_TAPWAVE = (("half-sine", "WAVE_HALF_SINE", 1), ("full-sine", "WAVE_FULL_SINE", 2))
_FLOORLAT = (("none", "FLOOR_PLANE", 0), ("square", "FLOOR_SQUARE", 1), ("triangular", "FLOOR_TRIANGULAR", 2))
_POUR = (("column", "POUR_COLUMN", 0), ("grow", "POUR_GROW", 1))
_NB = "number of boundary particles in the {} direction at {}"
_G = "i"  # kind of most ignored names

P = Param
#: Every known name. Scene fields appear in the order of the Scene (and of FIELDS, the namelist
#: write order); the box is declared ycell first so that its checks run in the order y, x, z.
PARAMETERS: tuple[Param, ...] = (
    # ---------------------------------------------------------------- Scene fields
    P("ycell", "r", "u", "box[1]", "m", 0.96, "> 0", "cell height (y is vertical)",
      comment="box extents x, y (vertical), z"),
    P("xcell", "r", "x", "box[0]", "m", 0.24, "> 0", "box width in x; alternative to `xyrat`",
      label="box[0] (xcell = xyrat*ycell)", derived=True, default_text="(`xyrat*ycell` = 0.24)"),
    P("zcell", "r", "x", "box[2]", "m", 0.24, "> 0", "box depth in z; alternative to `zyrat`",
      label="box[2] (zcell = zyrat*ycell)", derived=True, default_text="(`zyrat*ycell` = 0.24)"),
    P("walls", "s", "x", "lateral_walls", "", "periodic", "", "lateral walls: `'periodic'` (in x and z), "
      "`'solid'` (still during vertical taps), `'solid-moving'` (move with the floor during vertical taps); "
      "see docs/model.md §4", comment="periodic | solid | solid-moving", choices=_WALLS),
    P("contain", "s", "x", "container", "", "box", "",
      "the lateral walls' shape: `'box'` (the planes x = 0, x = xcell, z = 0, z = zcell) or `'cylinder'` "
      "(a vertical tube of radius `cylrad` about the axis x = xcell/2, z = zcell/2; needs solid lateral walls, "
      "`walls = 'solid'` or `'solid-moving'`, which say how it moves in a tap); docs/model.md §4.1",
      comment="box | cylinder: the lateral walls' shape", choices=_CONTAINER, omit=True),
    P("cylrad", "r", "x", "container_radius", "m", 0.0,
      "> the largest sphere radius and 2*cylrad <= min(xcell, zcell) with `contain = 'cylinder'`; 0 with `'box'`",
      "inner radius R of the cylindrical container (`contain = 'cylinder'`)",
      comment="inner radius of the cylindrical container (container = cylinder)", omit=True),
    P("floorlat", "s", "x", "floor_lattice", "", "none", "",
      "a rough floor: `'none'` (the plane alone), or a layer of fixed spheres of radius `rfloor` resting on the "
      "floor plane at the sites of a `'square'` or `'triangular'` lattice of pitch `pfloor`, moving with the floor "
      "and met with the floor's contact law (the thesis code's boundary particles, `nxby0`, `nzby0`, `bdry`); "
      "docs/model.md §4.2",
      comment="none | square | triangular: a layer of fixed spheres on the floor", choices=_FLOORLAT, omit=True),
    P("rfloor", "r", "x", "floor_sphere_radius", "m", 0.0,
      "> 0 with a floor lattice; 0 with `floorlat = 'none'`",
      "radius of the fixed spheres of the rough floor (`floorlat`)",
      comment="radius of the fixed floor spheres (floor_lattice)", omit=True),
    P("pfloor", "r", "x", "floor_sphere_pitch", "m", 0.0,
      ">= 2*rfloor and >= rfloor + the largest sphere radius; 0: 2*rfloor (touching)",
      "distance between neighbouring sites of the floor lattice (`floorlat`); 0 means `2*rfloor`, touching spheres; "
      "with periodic walls the lattice must repeat with the box (docs/model.md §4.2)",
      comment="pitch of the floor lattice; 0 = 2*floor_sphere_radius", omit=True),
    P("gravx", "r", "u", "gravity[0]", "m/s^2", 0.0, "", "acceleration of gravity in x",
      comment="gravitational acceleration"),
    P("gravy", "r", "u", "gravity[1]", "m/s^2", -9.81, "", "acceleration of gravity in y"),
    P("gravz", "r", "u", "gravity[2]", "m/s^2", 0.0, "", "acceleration of gravity in z"),
    P("radius", "r", "u", "radius", "m", 0.01, "> 0 in every free group", "particle radius of group k",
      derived=True, field_text="`radius` (k = 1), `extra_groups[k-2][1]` (k ≥ 2)",
      default_text="`radius(1) = 0.01`, others 0"),
    P("number", "i", "u", "n_particles", "", 3456, ">= 1 in every free group (>= 0 in the file)",
      "number of particles in group k", derived=True,
      field_text="`n_particles` (k = 1), `extra_groups[k-2][0]` (k ≥ 2)",
      default_text="`number(1) = 3456`, others 0"),
    P("rho", "r", "x", "density", "kg/m^3", 1200.0, "> 0", "sphere density; alternative to `rmassz`",
      comment="sphere density (legacy: rmassz = density*4*pi/3)",
      label="density (rho, or rmassz = mass of a unit sphere)", derived=True),
    P("skn1", "r", "u", "normal_stiffness", "N/m", 2.8e5, "> 0", "loading stiffness k1, particle–particle",
      comment="loading stiffness k1, particle-particle"),
    P("elast", "r", "u", "restitution", "", 0.9, "in (0, 1]",
      "coefficient of restitution e, particle–particle (`k2 = k1/e^2`)",
      comment="coefficient of restitution e, particle-particle"),
    P("slope", "r", "u", "unloading_slope", "1/m", 1.0e5, ">= 0; > 0 in slope mode",
      "S of the variable unloading stiffness `k2 = k1 + S*F_max`; used only in slope mode (`islope = 1`, "
      "docs/model.md)", comment="S of k2 = k1 + S*Fmax (slope mode only)"),
    P("islope", "b", "x", "slope_mode", "", False, "0 (k2 = k1/e^2) or 1 (k2 = k1 + slope*Fmax)",
      "0: constant `k2 = k1/e^2`; 1: `k2 = k1 + slope*F_max` (docs/model.md)",
      comment="unloading k2 = k1 + S*Fmax instead of k1/e^2"),
    P("ratk", "r", "u", "tangential_stiffness_ratio", "", 0.8, "> 0 if either friction is > 0, else >= 0",
      "ratio of initial tangential to normal stiffness, `k_t0/k1`", comment="k_t0 / k1"),
    P("power", "r", "u", "tangential_exponent", "", 1.0 / 3.0, "in [0, 1)",
      "exponent of Walton's tangential stiffness law", comment="exponent of Walton's tangential stiffness",
      default_text="1/3"),
    P("fmu", "r", "u", "friction", "", 0.1, ">= 0", "coefficient of friction, particle–particle",
      comment="friction coefficient, particle-particle"),
    P("skn1b", "r", "u", "wall_normal_stiffness", "N/m", 2.8e6, "> 0", "loading stiffness k1 of the floor and walls",
      comment="loading stiffness k1 of walls and floor"),
    P("elastb", "r", "u", "wall_restitution", "", 0.9, "in (0, 1]",
      "coefficient of restitution against the floor and walls",
      comment="coefficient of restitution against walls and floor"),
    P("slopeb", "r", "u", "wall_unloading_slope", "1/m", 1.0e5, ">= 0; > 0 in slope mode",
      "S for the floor and walls (slope mode only)", comment="S of walls and floor (slope mode only)"),
    P("fmub", "r", "u", "wall_friction", "", 0.3, ">= 0",
      "friction against the floor and walls (boundary and fixed particles in the thesis)",
      comment="friction coefficient against walls and floor"),
    P("fmuf", "r", "x", "floor_friction", "", -1.0, ">= 0, or -1: the wall friction",
      "friction against the floor alone; -1 (the default): the floor takes `wall_friction`, as in the thesis, "
      "whose `fmub` is the friction of every boundary (the floor, the walls and the fixed particles)",
      comment="friction coefficient against the floor; -1 = wall_friction", omit=True,
      default_text="-1 (`wall_friction`)"),
    P("ntcol", "i", "u", "steps_per_collision", "", 20, ">= 1",
      "number of time steps during a collision, `p` of thesis Eq. 2.10 (and the stability rule, §5); the default "
      "20 is a speed knob priced on the thesis bed (docs/accuracy.md), the thesis used 40",
      comment="p of thesis Eq. 2.10", thesis=40),
    P("dt", "r", "u", "time_step", "s", 0.0, ">= 0",
      "time step; 0 means `dt = pi*e*sqrt(m/(2*k1))/ntcol` (thesis Eq. 2.10) with `m` the mass of the "
      "smallest sphere", comment="time step; 0 = pi*e*sqrt(m/(2*k1))/p",
      label="time_step (dt; 0 = from thesis Eq. 2.10)"),
    P("search", "r", "u", "search_distance", "m", 0.008, "> 0",
      "search distance for near neighbours (Verlet-table skin, thesis §2.4)", comment="Verlet-table skin"),
    P("gamma", "r", "x", "gamma", "", 3.0, ">= 0", "tap intensity `Γ = A (2 pi f)^2 / abs(g)`; alternative to `vamp`",
      comment="tap intensity Gamma (legacy: vamp = Gamma*g/(2*pi*frq))",
      label="gamma (gamma, or vamp = Gamma*g/(2*pi*frq))", derived=True, protocol=True),
    P("frq", "r", "u", "tap_frequency", "Hz", 15.0, "> 0", "frequency f of the bump (tap)",
      comment="frequency f of the half-sine tap", protocol=True),
    P("tbump", "r", "u", "tap_duration", "s", 1.0 / 30.0, "1/(2*frq) within 0.1%",
      "duration of one bump, a half sine: the half period `1/(2f)` whatever `tapwave` (a full-sine tap lasts `2*tbump`)", comment="duration of one tap, 1/(2f)", derived=True,
      default_text="`1/(2*frq)` (1/30)", protocol=True),
    P("tpour", "r", "u", "relaxation_time", "s", 0.52, ">= 0",
      "relaxation time after each tap (\"time for pouring\" in the file's comment)",
      comment="relaxation between taps", protocol=True),
    P("tapdir", "s", "x", "tap_direction", "", "vertical", "",
      "`'vertical'`, `'horizontal'` (floor and solid walls move in x) or `'alternating'` (vertical first)",
      comment="vertical | horizontal | alternating", choices=_TAPDIR, protocol=True),
    P("tapwave", "s", "x", "tap_waveform", "", "half-sine", "",
      "waveform of one tap, peak acceleration `Γ abs(g)` either way: `'half-sine'` (the thesis's, position "
      "`A sin(2 pi f t)` over `1/(2f)`) or `'full-sine'` (one full cycle, position `A (1 - cos(2 pi f t))` "
      "over `1/f`: starts and ends at rest at zero displacement); docs/model.md §5",
      comment="half-sine | full-sine: waveform of one tap", choices=_TAPWAVE, omit=True),
    P("nrcg", "i", "u", "n_taps", "", 100, ">= 0", "number of bumps (taps)", comment="number of taps",
      label="n_taps (nrcg)", protocol=True),
    P("tmax", "r", "u", "max_time", "s", 4800.0, "> 0",
      "maximum simulated time; `tapdem-sim` and `Run.run` stop before a tap that could pass it "
      "(docs/protocol.md, \"One driver\")",
      comment="upper bound on simulated time (tapdem-sim)", protocol=True),  # the comment is part of
    # every kept case's identity (its namelist text): it keeps the words it had when the runs began
    P("t2move", "r", "u", "settle_time", "s", 0.5, ">= 0",
      "time when the floor starts to move: the upper bound of the pour's settling (it ends earlier once "
      "the bed is at rest, docs/protocol.md)", comment="settling time before the first tap (tapdem-sim)",
      protocol=True),
    P("seed", "i", "x", "seed", "", 1, "", "seed of the random pour (and of the jitter of `Simulation.on_lattice`)",
      comment="random seed of the initial configuration", protocol=True),
    P("imsd", "b", "x", "msd", "", False, "0 or 1", "1: accumulate the thesis MSD sums (Eq. 2.8, 2.9; docs/model.md)",
      comment="accumulate the thesis MSD sums (Eq. 2.8)", protocol=True),
    P("sleepv", "r", "x", "sleep_speed", "", 0.0, "in [0, 1)",
      "deactivation of resting spheres (docs/model.md §10.1): a sphere sleeps once its speed and "
      "`R` times its spin, and those of its contact partners, stay below `sleep_speed*sqrt(abs(g)*d_max)` "
      "for `sleep_time`; 0: off", comment="rest threshold of sleeping spheres, fraction of sqrt(g d_max); 0 = off",
      omit=True, thesis=0.0),
    P("sleept", "r", "x", "sleep_time", "s", 0.005, "> 0",
      "how long a sphere stays below the `sleep_speed` threshold before it sleeps (used only when "
      "`sleep_speed > 0`)", comment="time below the sleep threshold before a sphere sleeps", omit=True),
    P("lawprec", "s", "x", "law_precision", "", "double", "",
      "arithmetic of the pair contact laws: `'double'` only. `'single'` was removed, since it measured no "
      "faster (docs/model.md §10.2); it is an error that says so", comment="double: precision of the pair laws",
      choices=_LAWPREC, omit=True, removed=_LAWPREC_REMOVED),
    P("pour", "s", "x", "pour_method", "", "column", "",
      "how a seeded pour makes the bed (docs/protocol.md, \"Pour\"): `'column'` (spheres at random in a column "
      "at solids fraction 0.30, dropped under gravity) or `'grow'` (the thesis code's procedure, Ching 2014 "
      "Appendix B: the same column's spheres placed at random with radii `grow0` of their own, grown at "
      "`draddt` to full size under gravity, then settled); `draddt` in the file does not select it",
      comment="column | grow: how a pour makes the bed", choices=_POUR, omit=True, protocol=True),
    P("grow0", "r", "x", "growth_start", "", 0.5, "in (0, 1]",
      "radii of the spheres when placed, a fraction of their final radii, in the pour `pour = 'grow'`",
      comment="grow pour: starting radii, fraction of the final radii", omit=True, protocol=True),
    P("draddt", "r", "u", "growth_rate", "%/s", 0.0,
      ">= 0; with `pour = 'grow'` > 0 and at most 3/t_c (docs/protocol.md)",
      "rate of increase of particle radii, read as percent of the final radius per second, "
      "`dR/dt = (draddt/100) R_final` (the thesis gives no unit; docs/protocol.md argues it): used only by the pour "
      "`pour = 'grow'`; the thesis file's 50 grows its spheres from `grow0 = 0.5` to full size in 1 s",
      comment="grow pour: radius growth rate, percent of the final radius per second", omit=True, protocol=True),
    # ---------------------------------------------------------------- used legacy names without a field
    P("np", "i", "u", "", "", -1, "= free particles + nb (§3)",
      "total number of particles in the cell: free particles plus the legacy boundary particles (3456 + 1 in "
      "the thesis file); see §3", derived=True, field_text="`total_particles` (derived, read-only)",
      default_text="sum of `number(k)`"),
    P("xyrat", "r", "u", "", "", 0.25, "", "ratio used to compute `xcell`", field_text="`box[0] = xyrat*ycell`"),
    P("zyrat", "r", "u", "", "", 0.25, "", "ratio used to compute `zcell`", field_text="`box[2] = zyrat*ycell`"),
    P("rmassz", "r", "u", "", "kg", 0.0, "", "mass of a sphere of unit radius",
      field_text="`density = rmassz/(4*pi/3)`", default_text="(5026.548, from density 1200)"),
    P("vamp", "r", "u", "", "m/s", 0.0, "needs frq > 0 and nonzero gravity",
      "velocity amplitude of the boundary, `v_amp = Γ g/(2 pi f)` (thesis Eq. B.1)",
      field_text="`gamma = vamp*2*pi*frq/abs(g)`", default_text="(0.31226, from Γ = 3)"),
    P("finis", "r", "u", "", "", 0.0, "", "nonzero: end of input (§1)"),
    P("nxby0", "i", "u", doc=_NB.format("x", "y = 0")),
    P("nzby0", "i", "u", doc=_NB.format("z", "y = 0")),
    P("nxby1", "i", "u", doc=_NB.format("x", "y = ycell")),
    P("nzby1", "i", "u", doc=_NB.format("z", "y = ycell")),
    P("nxbz0", "i", "u", doc=_NB.format("x", "z = 0")),
    P("nybz0", "i", "u", doc=_NB.format("y", "z = 0")),
    P("nxbz1", "i", "u", doc=_NB.format("x", "z = zcell")),
    P("nybz1", "i", "u", doc=_NB.format("y", "z = zcell")),
    P("nybx0", "i", "u", doc=_NB.format("y", "x = 0")),
    P("nzbx0", "i", "u", doc=_NB.format("z", "x = 0")),
    P("nybx1", "i", "u", doc=_NB.format("y", "x = xcell")),
    P("nzbx1", "i", "u", doc=_NB.format("z", "x = xcell")),
    P("nfix", "i", "u", rule="= 0", doc="number of fixed particles (not supported)",
      why="fixed particles are not supported"),
    P("nzcyl", "i", "u", rule="= 0", doc="number of fixed cylinders parallel to the z axis (not supported)",
      why="fixed cylinders are not supported"),
    P("nycyl", "i", "u", rule="= 0", doc="number of fixed cylinders parallel to the y axis (not supported)",
      why="fixed cylinders are not supported"),
    # ---------------------------------------------------------------- ignored legacy names (role g)
    P("bdry", _G, "g", doc="flag for the boundary type (1 cubic, 2 triangular)",
      why="the legacy boundary particles are not read; a lattice of fixed spheres on the floor is `floorlat` (docs/model.md §4.2)"),
    P("ncmax", _G, "g", doc="number of collisions during the entire run",
      why="a run is set by `nrcg`, `tpour` and `tmax`, not by a collision count"),
    P("nout", _G, "g", doc="number of times to print out results",
      why="output is chosen by the caller (Python) or fixed (`tapdem-sim` prints one line per tap)"),
    P("nczero", _G, "g", doc="number of collisions before starting the cumulative averages",
      why="the legacy cumulative averages are not computed; observables are computed on demand"),
    P("nvel", _G, "g", doc="number of intervals for the velocity distribution",
      why="the same: no legacy velocity histogram"),
    P("nyzone", _G, "g", doc="number of y zones", why="the same: no legacy zone averages"),
    P("mzcell", _G, "g", doc="(no comment in the file; legacy cell-grid size)",
      why="the neighbour search chooses its own cells (thesis §2.4)"),
    P("nycell", _G, "g", doc="(no comment in the file; legacy cell-grid size)", why="the same"),
    P("itervm", _G, "g", doc="maximum iterations per time step",
      why="velocity Verlet is explicit: there is no iteration"),
    P("icoord", _G, "g", doc="flag for printing out coordinates", why="output is chosen by the caller"),
    P("itty", _G, "g", doc="flag for tty interaction", why="no interactive mode"),
    P("ixyz", _G, "g", doc="flag to read initial coordinates of fixed and boundary particles",
      why="there are no fixed or boundary particles"),
    P("istart", _G, "g", doc="restart number (rename `d3ds` to `d3ds1000` and set `istart = 1000`)",
      why="no legacy restart files; Python keeps the state"),
    P("dtout", "r", "g", doc="time interval for printing out results", why="output is chosen by the caller"),
    P("dtdump", "r", "g", doc="time interval for dumping", why="the same"),
    P("tzero", "r", "g", doc="time to restart the long-term cumulative average", why="no legacy cumulative averages"),
    P("vseed", "r", "g", doc="seed for random initial particle velocities",
      why="the pour's positions and velocities both come from `seed`"),
    P("tstart", "r", "g", doc="start time", why="every run starts at t = 0"),
    # ---------------------------------------------------------------- ignored legacy names that must be 0 (role z)
    P("vave", "r", "z", unit="m/s", rule="= 0",
      doc="average deviatoric translational velocity (random initial velocities)",
      why="a random initial velocity spread is not supported"),
    P("vxzero", "r", "z", unit="m/s", rule="= 0", doc="initial mean velocity in x",
      why="a mean initial velocity is not supported"),
    P("vyzero", "r", "z", unit="m/s", rule="= 0", doc="initial mean velocity in y",
      why="a mean initial velocity is not supported"),
    P("vzzero", "r", "z", unit="m/s", rule="= 0",
      doc="initial mean velocity in z (the file's comment, \"loading stiffness K1\", is a typo of the original)",
      why="a mean initial velocity is not supported"),
    P("vxby0", "r", "z", unit="m/s", rule="= 0", doc="x velocity of the real boundary at y = 0 (steady shearing "
      "boundary)", why="steady boundary velocities are not supported"),
    P("vxby1", "r", "z", unit="m/s", rule="= 0", doc="x velocity of the real boundary at y = ycell",
      why="steady boundary velocities are not supported"),
    P("vyby0", "r", "z", unit="m/s", rule="= 0", doc="y velocity of the boundary at y = 0",
      why="steady boundary velocities are not supported"),
    P("vyby1", "r", "z", unit="m/s", rule="= 0", doc="y velocity of the boundary at y = ycell",
      why="steady boundary velocities are not supported"),
    P("vyfloor", "r", "z", unit="m/s", rule="= 0", doc="velocity of the floor when moving (steadily)",
      why="a steadily moving floor is not supported"),
)
del P


def row(legacy: str) -> Param:
    """The row of a legacy name."""
    for p in PARAMETERS:
        if p.legacy == legacy:
            return p
    raise KeyError(legacy)


def scene_fields() -> list[tuple[str, list[Param]]]:
    """The Scene fields in order, each with its rows (components in index order)."""
    out: dict[str, list[Param]] = {}
    for p in PARAMETERS:
        if p.field:
            out.setdefault(p.field_name, []).append(p)
    return [(name, sorted(rows, key=lambda r: r.component or 0)) for name, rows in out.items()]


def protocol_fields() -> tuple[str, ...]:
    """The Scene fields of the tap protocol (column ``protocol``): a checkpoint does not record
    them, and a restore may change them (a branch at another Gamma or tap direction)."""
    return tuple(name for name, rows in scene_fields() if rows[0].protocol)


# ------------------------------------------------------------------------------------- docs

_DOC_BEGIN = "<!-- BEGIN parameter tables: generated by `python python/tapdem/_parameters.py --docs docs/inputs.md` -->"
_DOC_END = "<!-- END parameter tables -->"


def _cell_default(p: Param) -> str:
    if p.default_text:
        return p.default_text
    if p.kind == "s":
        return f"`'{p.default}'`"
    if p.kind == "b":
        return str(int(p.default))
    if isinstance(p.default, float) and abs(p.default) >= 1e4:
        mantissa, exponent = f"{p.default:e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    if isinstance(p.default, float) and p.default.is_integer():
        return str(int(p.default))
    return str(p.default)


def _unit(p: Param) -> str:
    return {"": "–", "kg/m^3": "kg/m³", "m/s^2": "m/s²"}.get(p.unit, p.unit)


def _kind(p: Param) -> str:
    return "i" if p.kind == "b" else p.kind


def _rule(p: Param) -> str:
    if p.kind == "s":
        return ", ".join(f"`'{c[0]}'`" for c in p.choices)
    if p.rule == "= 0":
        return "**must be 0**"
    return p.rule.replace("*", "\\*") if p.rule else "any"


def render_docs() -> str:
    """The variable tables of docs/inputs.md §2, between the generated-section markers."""
    def field_cell(p):
        return p.field_text or (f"`{p.field}`" if p.field else "–")

    out = [_DOC_BEGIN, "", "### 2.1 Legacy names used by tapdem (role `u`)", "",
           "| name | Scene field | type | unit | default | rule | meaning (thesis, Appendix B) |",
           "|---|---|---|---|---|---|---|"]
    rows = {r: [p for p in PARAMETERS if p.role == r] for r in "uxgz"}
    for p in rows["u"]:
        name = f"`{p.legacy}(k)`" if p.group else f"`{p.legacy}`"
        out.append(f"| {name} | {field_cell(p)} | {_kind(p)} | {_unit(p)} | {_cell_default(p)} | {_rule(p)} | {p.doc} |")
    out += ["", "`nxby0` ... `nzbx1` and `np` are used only to find the free-particle groups (§3). tapdem's floor",
            "is a plane, not a layer of boundary particles.", "",
            "### 2.2 tapdem extensions (role `x`)", "",
            "| name | Scene field | type | unit | default | rule | meaning |", "|---|---|---|---|---|---|---|"]
    for p in rows["x"]:
        out.append(f"| `{p.legacy}` | {field_cell(p)} | {_kind(p)} | {_unit(p)} | {_cell_default(p)} | {_rule(p)} | {p.doc} |")
    out += ["", "### 2.3 Ignored legacy names (role `g`)", "",
            "Any value is accepted, and the name is listed in `Scene.ignored`. Default 0 (never used).", "",
            "| name | type | thesis meaning | why tapdem ignores it |", "|---|---|---|---|"]
    for p in rows["g"]:
        out.append(f"| `{p.legacy}` | {_kind(p)} | {p.doc} | {p.why} |")
    out += ["", "### 2.4 Ignored legacy names that must be 0 (role `z`)", "",
            "A nonzero value asks for a feature tapdem does not have. It is an error that names the line: \"line",
            "N: vave must be 0: a random initial velocity spread is not supported by tapdem\". The name is listed",
            "in `Scene.ignored` when it is given (as 0).", "",
            "| name | type | unit | thesis meaning | error when nonzero |", "|---|---|---|---|---|"]
    for p in rows["z"]:
        out.append(f"| `{p.legacy}` | {_kind(p)} | {_unit(p)} | {p.doc} | {p.why} |")
    out += ["", _DOC_END]
    return "\n".join(out)


def docs_with_tables(text: str) -> str:
    """``text`` (docs/inputs.md) with its generated section replaced by :func:`render_docs`."""
    i, j = text.find(_DOC_BEGIN), text.find(_DOC_END)
    if i < 0 or j < i:
        raise ValueError("docs/inputs.md has no generated parameter section (markers missing)")
    return text[:i] + render_docs() + text[j + len(_DOC_END):]


def main(argv: list[str]) -> int:
    if len(argv) == 2 and argv[0] == "--docs":
        with open(argv[1], encoding="utf-8") as fh:
            old = fh.read()
        new = docs_with_tables(old)
        if new != old:
            with open(argv[1], "w", encoding="utf-8") as fh:
                fh.write(new)
            print(f"{argv[1]}: parameter tables rewritten")
        else:
            print(f"{argv[1]}: parameter tables up to date")
        return 0
    print("usage: python python/tapdem/_parameters.py --docs docs/inputs.md", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
