"""The legacy namelist reader: the thesis Appendix B file read value for value, the legacy format
variants it accepts, and clear errors (line and parameter named) for bad input.

The Appendix B file is ``inputs/thesis_appendix_b_gamma2.75.in``, transcribed line by line from the
thesis, title lines and comments included.
"""

from __future__ import annotations

import math
import re

import pytest

import tapdem
from tapdem import _backend

from conftest import APPENDIX_B


#: a record of the Appendix B kind: "&var name = value /comment", or "&var name(k) = value /comment"
RECORD = re.compile(r"^\s*&var\s+(\w+)\s*(?:\(\s*(\d+)\s*\))?\s*=\s*([^/]*?)\s*/", re.IGNORECASE)


def _literal(text: str):
    """A Fortran literal as written: int if it is an integer literal, else float."""
    text = text.strip()
    if re.fullmatch(r"[+-]?\d+", text):
        return int(text)
    return float(text.lower().replace("d", "e"))


@pytest.fixture(scope="module")
def appendix_text() -> str:
    if not APPENDIX_B.is_file():
        pytest.skip(f"thesis Appendix B input not found at {APPENDIX_B}")
    return APPENDIX_B.read_text()


@pytest.fixture(scope="module")
def literals(appendix_text) -> dict:
    """{name or (name, k): literal value} from the file's records, by a regex independent of tapdem."""
    out = {}
    for line in appendix_text.splitlines()[2:]:
        if not line.strip():
            continue
        m = RECORD.match(line)
        assert m, f"not a one-record line: {line!r}"
        name, idx, value = m.group(1).lower(), m.group(2), m.group(3)
        out[(name, int(idx)) if idx else name] = _literal(value)
    return out


@pytest.fixture(scope="module")
def scene(appendix_text):
    return tapdem.Scene.from_namelist(APPENDIX_B)


def line_of(text: str, name: str) -> int:
    """1-based number of the line whose record assigns `name` (e.g. "ntcol" or "radius(1)")."""
    for i, line in enumerate(text.splitlines(), start=1):
        if re.match(r"\s*&var\s+" + re.escape(name) + r"\s*=", line, re.IGNORECASE):
            return i
    raise AssertionError(f"{name} not in the file")


def replaced(text: str, name: str, new_line: str) -> tuple[str, int]:
    """The text with the line that assigns `name` replaced by `new_line`, and that line's number."""
    n = line_of(text, name)
    lines = text.splitlines()
    lines[n - 1] = new_line
    return "\n".join(lines) + "\n", n


# ------------------------------------------------------------------------------------------------
# Appendix B, value for value


# legacy name -> (Scene attribute getter); the literal in the file must equal it exactly
DIRECT = {
    "ntcol": lambda s: s.steps_per_collision,
    "nrcg": lambda s: s.n_taps,
    "dt": lambda s: s.time_step,
    "search": lambda s: s.search_distance,
    "ycell": lambda s: s.box[1],
    "skn1": lambda s: s.normal_stiffness,
    "elast": lambda s: s.restitution,
    "slope": lambda s: s.unloading_slope,
    "ratk": lambda s: s.tangential_stiffness_ratio,
    "fmu": lambda s: s.friction,
    "fmub": lambda s: s.wall_friction,
    "power": lambda s: s.tangential_exponent,
    "gravx": lambda s: s.gravity[0],
    "gravy": lambda s: s.gravity[1],
    "gravz": lambda s: s.gravity[2],
    "skn1b": lambda s: s.wall_normal_stiffness,
    "elastb": lambda s: s.wall_restitution,
    "slopeb": lambda s: s.wall_unloading_slope,
    "frq": lambda s: s.tap_frequency,
    "tbump": lambda s: s.tap_duration,
    "tpour": lambda s: s.relaxation_time,
    "tmax": lambda s: s.max_time,
    "t2move": lambda s: s.settle_time,
    "draddt": lambda s: s.growth_rate,  # read as the grow pour's rate; the file's pour stays the column
}
#: used names that map to derived Scene values, checked in test_appendix_b_derived_values
DERIVED = {"xyrat", "zyrat", "rmassz", "vamp", "np", "number", "radius"}
#: used names that describe legacy structure (boundary particles, fixed particles, end of input)
STRUCTURAL = {"nxby0", "nzby0", "nxby1", "nzby1", "nxbz0", "nybz0", "nxbz1", "nybz1", "nybx0", "nzbx0",
              "nybx1", "nzbx1", "nfix", "nzcyl", "nycyl", "finis"}


def test_appendix_b_direct_values_as_written(scene, literals):
    for name, get in DIRECT.items():
        assert get(scene) == literals[name], name
        if isinstance(literals[name], float):  # a real written as a real is a real field
            assert isinstance(get(scene), float), name
    # the spot values of the brief, spelled out
    assert scene.normal_stiffness == 2.8e5
    assert scene.restitution == 0.899999976  # exactly as written, not rounded to 0.9
    assert scene.tap_duration == 0.033333  # as written, not replaced by 1/(2 frq)
    assert scene.relaxation_time == 0.52
    assert scene.steps_per_collision == 40
    assert scene.search_distance == 0.008
    assert scene.n_taps == 10000
    assert scene.wall_friction == 0.3
    assert scene.tangential_exponent == 0.3333333
    assert scene.settle_time == 30.0


def test_appendix_b_derived_values(scene, literals):
    ycell = literals["ycell"]
    assert scene.box == (literals["xyrat"] * ycell, ycell, literals["zyrat"] * ycell)
    assert scene.box[0] == pytest.approx(0.24, rel=1e-15)
    assert scene.density == literals["rmassz"] / (4.0 * math.pi / 3.0)
    assert scene.density == pytest.approx(1199.869, abs=1e-3)
    g = math.sqrt(literals["gravx"] ** 2 + literals["gravy"] ** 2 + literals["gravz"] ** 2)
    assert scene.gamma == pytest.approx(literals["vamp"] * 2.0 * math.pi * literals["frq"] / g, rel=1e-14)
    assert round(scene.gamma, 4) == 2.7508
    # the scene's own v_amp gives back the vamp of the file
    assert scene.tap_velocity_amplitude == pytest.approx(literals["vamp"], rel=1e-14)
    # groups: group 1 is the 3456 free spheres; group 2 is the one legacy boundary particle
    nb = literals["nxby0"] * literals["nzby0"]
    assert nb == 1
    assert scene.n_particles == literals[("number", 1)] == 3456
    assert scene.radius == literals[("radius", 1)] == 0.01
    assert scene.extra_groups == ()
    assert scene.total_particles == literals["np"] - nb
    # not in the file: tapdem's defaults
    assert scene.lateral_walls == "periodic" and scene.tap_direction == "vertical"
    assert scene.slope_mode is False and scene.msd is False and scene.seed == 1


def test_appendix_b_every_used_name_is_checked(literals):
    used = {n for n, _ in _backend.names("u")}
    in_file = {k[0] if isinstance(k, tuple) else k for k in literals}
    assert (in_file & used) - set(DIRECT) - DERIVED - STRUCTURAL == set()
    assert set(DIRECT) | DERIVED <= in_file  # the file really gives all of them


def test_appendix_b_every_name_is_known_and_ignored_ones_are_reported(scene, literals):
    roles = {r: {n for n, _ in _backend.names(r)} for r in "ugzx"}
    # the roles partition the known names
    for a in "ugzx":
        for b in "ugzx":
            if a < b:
                assert roles[a].isdisjoint(roles[b]), (a, b)
    in_file = {k[0] if isinstance(k, tuple) else k for k in literals}
    assert in_file <= roles["u"] | roles["g"] | roles["z"], in_file - roles["u"] - roles["g"] - roles["z"]
    assert in_file.isdisjoint(roles["x"])  # the thesis file uses no tapdem extension
    ignored_in_file = in_file & (roles["g"] | roles["z"])
    assert set(scene.ignored) == ignored_in_file
    assert len(scene.ignored) == len(set(scene.ignored))
    assert {"nvel", "itty", "vseed", "vzzero"} <= set(scene.ignored)
    # ignored names of role z are 0 in the file (a nonzero value would be an error)
    assert all(literals[n] == 0 for n in in_file & roles["z"])


def test_appendix_b_kinds_match_the_literals(literals):
    """Integer variables are written as integer literals in the file, reals as reals or integers."""
    kinds = {n: k for r in "ugz" for n, k in _backend.names(r)}
    for key, value in literals.items():
        name = key[0] if isinstance(key, tuple) else key
        if kinds[name] == "i":
            assert isinstance(value, int), name


def test_appendix_b_line_endings_and_titles_do_not_matter(appendix_text, scene):
    crlf = appendix_text.replace("\n", "\r\n")
    assert tapdem.Scene.from_namelist_text(crlf) == scene
    lines = appendix_text.splitlines()
    # a title line that looks like a record is still a title
    titled = "\n".join(["&var ntcol = 5 /", "&var nonsense = 1 /"] + lines[2:]) + "\n"
    assert tapdem.Scene.from_namelist_text(titled) == scene


# ------------------------------------------------------------------------------------------------
# bad input: one line of Appendix B replaced; the message names the line and the parameter

PARSE_ERRORS = [
    # (name whose line is replaced, new line, fragments the message must contain)
    ("ntcol", "&var ntcoll = 40 /typo", ['unknown variable "ntcoll"']),
    ("np", "&var np = 3.5 /Total number of particles in cell", ["np must be an integer", '"3.5"']),
    ("itty", "&var walls = 3 /walls", ["walls must be a quoted string", '"3"']),
    ("ntcol", "&var ntcol = forty /", ["ntcol must be an integer", '"forty"']),
    ("elast", "&var elast = high /", ["elast must be a number", '"high"']),
    ("ntcol", "&foo ntcol = 40 /", ['unknown group "&foo', "only &var"]),
    ("ntcol", "&var ntcol = 40", ['not closed by "/"']),
    ("number(2)", "&var number(9) = 1 /", ["number(9)", "group index must be in 1..8"]),
    ("ntcol", "&var ntcol(2) = 40 /", ['"ntcol" is a scalar']),
    ("ntcol", "ntcol = 40 /", ['expected a record "&var name = value /"']),
    ("ntcol", "&var = 40 /", ['cannot find the variable name before "="']),
]


@pytest.mark.parametrize("name,new,fragments", PARSE_ERRORS, ids=[c[1] for c in PARSE_ERRORS])
def test_records_that_cannot_be_read(appendix_text, tmp_path, name, new, fragments):
    text, n = replaced(appendix_text, name, new)
    path = tmp_path / "bad.in"
    path.write_text(text)
    with pytest.raises(tapdem.NamelistError) as exc:
        tapdem.Scene.from_namelist(path)
    msg = str(exc.value)
    assert f"line {n}:" in msg
    assert str(path) in msg
    for f in fragments:
        assert f in msg


VALUE_ERRORS = [
    # (name whose line is replaced, new line, fragments); the value's line is appended as "(line N)"
    ("radius(1)", "&var radius(1) = -0.01 /", ["radius (radius(1))", "must be > 0 m", "-1.00000E-02"]),
    ("elast", "&var elast = 0 /", ["restitution (elast)", "(0, 1]", "0.00000E+00"]),
    ("elast", "&var elast = 1.2 /", ["restitution (elast)", "(0, 1]", "1.20000E+00"]),
    ("elastb", "&var elastb = 1.5 /", ["wall_restitution (elastb)", "(0, 1]"]),
    ("ntcol", "&var ntcol = 5 /", ["steps_per_collision (ntcol) = 5", "too small to be stable", "use ntcol >= 13"]),
    ("xyrat", "&var xyrat = 0.03 /", ["box[0] (xcell = xyrat*ycell)", "at least two sphere diameters", "4.00000E-02"]),
    ("zyrat", "&var zyrat = 0.03 /", ["box[2] (zcell = zyrat*ycell)", "at least two sphere diameters"]),
    ("xyrat", "&var xyrat = 0.045 /", ["box[0] (xcell", "with periodic walls", "2*(2*R_max + search_distance)"]),
    ("number(1)", "&var number(1) = 30000 np = 30001 /", ["n_particles (number(k))", "30000 spheres", "do not fit"]),
    # the volume check names the groups and the line of number(1)
    ("radius(1)", "&var radius(1) = 0.02 /", ["n_particles (number(k))", "do not fit in the box"], "number(1)"),
    ("tbump", "&var tbump = 0.05 /", ["tap_duration (tbump)", "1/(2*frq)"]),
    ("tpour", "&var tpour = -1 /", ["relaxation_time (tpour)", ">= 0 s"]),
    ("search", "&var search = 0 /", ["search_distance (search)", "> 0 m"]),
    ("power", "&var power = 1.0 /", ["tangential_exponent (power)", "[0, 1)"]),
    ("fmu", "&var fmu = -0.1 /", ["friction (fmu)", ">= 0"]),
    ("ratk", "&var ratk = 0 /", ["tangential_stiffness_ratio (ratk)", "friction > 0"]),
    ("nrcg", "&var nrcg = -1 /", ["n_taps (nrcg)", ">= 0"]),
    ("tmax", "&var tmax = 0 /", ["max_time (tmax)", "> 0 s"]),
    ("dt", "&var dt = 1.0e-4 /", ["time_step (dt)", "too large to be stable"]),
    ("skn1", "&var skn1 = -2.8e5 /", ["normal_stiffness (skn1)", "> 0 N/m"]),
    ("rmassz", "&var rmassz = 0 /", ["density (rho, or rmassz", "> 0 kg/m^3"]),
    ("vamp", "&var vamp = -0.1 /", ["gamma (gamma, or vamp", ">= 0"]),
    # a box derived from xyrat*ycell names the xyrat line
    ("ycell", "&var ycell = 0.03 /", ["box[0] (xcell = xyrat*ycell)", "two sphere diameters"], "xyrat"),
]


@pytest.mark.parametrize("case", VALUE_ERRORS, ids=[c[1] for c in VALUE_ERRORS])
def test_values_out_of_range(appendix_text, tmp_path, case):
    name, new, fragments = case[:3]
    text, _ = replaced(appendix_text, name, new)
    n = line_of(text, case[3] if len(case) > 3 else name.split()[0])
    path = tmp_path / "bad.in"
    path.write_text(text)
    with pytest.raises(tapdem.InputError) as exc:
        tapdem.Scene.from_namelist(path)
    assert type(exc.value) is tapdem.InputError  # a value error, not a parse error
    msg = str(exc.value)
    assert msg.endswith(f"(line {n})"), msg
    for f in fragments:
        assert f in msg, msg


RESOLVE_ERRORS = [
    # errors found while resolving legacy names into the scene: "line N: ..." names the variable
    ("nfix", "&var nfix = 1 / number of fixed particles", ["nfix must be 0", "fixed particles are not supported"]),
    ("nzcyl", "&var nzcyl = 2 /", ["nzcyl must be 0", "cylinders"]),
    ("vave", "&var vave = 0.1 /", ["vave must be 0", "not supported"]),
    ("vyfloor", "&var vyfloor = 0.5 /", ["vyfloor must be 0", "floor"]),
    ("np", "&var np = 3000 /", ["np = 3000", "nb = 1", "the groups sum to 3457"]),
    # a changed boundary-particle count makes np inconsistent: the message names np and its line
    ("nxby0", "&var nxby0 = 2 /", ["np = 3457", "nb = 2"], "np"),
    ("itty", "&var walls = 'glass' /", ["lateral_walls (walls)", "'glass'", "'solid-moving'"]),
    ("itty", "&var tapdir = 'diagonal' /", ["tap_direction (tapdir)", "'diagonal'"]),
    ("itty", "&var islope = 2 /", ["slope_mode (islope)", "must be 0"]),
    ("itty", "&var imsd = -1 /", ["msd (imsd)", "must be 0 or 1"]),
]


@pytest.mark.parametrize("case", RESOLVE_ERRORS, ids=[c[1] for c in RESOLVE_ERRORS])
def test_unsupported_or_inconsistent_values(appendix_text, case):
    name, new, fragments = case[:3]
    text, n = replaced(appendix_text, name, new)
    if len(case) > 3:
        n = line_of(text, case[3])
    with pytest.raises(tapdem.InputError) as exc:
        tapdem.Scene.from_namelist_text(text)
    assert type(exc.value) is tapdem.InputError
    msg = str(exc.value)
    assert msg.startswith(f"line {n}: ") or msg.endswith(f"(line {n})"), msg
    for f in fragments:
        assert f in msg, msg


def test_too_small_ntcol_suggests_the_minimum_that_works(appendix_text):
    text, _ = replaced(appendix_text, "ntcol", "&var ntcol = 5 /")
    with pytest.raises(tapdem.InputError, match="too small to be stable") as exc:
        tapdem.Scene.from_namelist_text(text)
    pmin = int(re.search(r"use ntcol >= (\d+)", str(exc.value)).group(1))
    assert tapdem.Scene.from_namelist_text(replaced(appendix_text, "ntcol", f"&var ntcol = {pmin} /")[0])
    with pytest.raises(tapdem.InputError, match="too small to be stable"):
        tapdem.Scene.from_namelist_text(replaced(appendix_text, "ntcol", f"&var ntcol = {pmin - 1} /")[0])
    # docs/model.md §6: the stiffest mode is the wall tangential one, omega*dt = pi*e*sqrt(3.5*ratk*k1b/(2*k1))/p
    wdt40 = math.pi * 0.899999976 * math.sqrt(3.5 * 0.8 * 2.8e6 / (2 * 2.8e5)) / 40
    assert pmin == math.ceil(40 * wdt40 / (2 / math.sqrt(6)))


@pytest.mark.parametrize("a,b", [("gamma", "vamp"), ("xcell", "xyrat"), ("zcell", "zyrat"), ("rho", "rmassz")])
def test_exclusive_pairs(appendix_text, a, b):
    value = {"gamma": "3.0", "xcell": "0.24", "zcell": "0.24", "rho": "1200."}[a]
    text, n = replaced(appendix_text, "itty", f"&var {a} = {value} /")
    nb = line_of(text, b)
    with pytest.raises(tapdem.InputError) as exc:
        tapdem.Scene.from_namelist_text(text)
    assert str(exc.value) == f"give either {a} (line {n}) or {b} (line {nb}), not both"


def test_box_height_of_less_than_two_diameters():
    with pytest.raises(tapdem.InputError) as exc:
        read("\n&var xcell = 0.3 zcell = 0.3 /\n&var ycell = 0.03 /\n")
    assert str(exc.value).startswith("box[1] (ycell) must be at least two sphere diameters")
    assert str(exc.value).endswith("(line 5)")


def test_record_not_closed_at_end_of_file(appendix_text):
    text, n = replaced(appendix_text, "finis", "&var finis = 1.")
    with pytest.raises(tapdem.NamelistError, match=rf'^line {n}: record is not closed by "/"'):
        tapdem.Scene.from_namelist_text(text)


def test_record_not_closed_before_the_next_one_names_both_lines(appendix_text):
    text, n = replaced(appendix_text, "ntcol", "&var ntcol = 40 no slash here")
    with pytest.raises(tapdem.NamelistError) as exc:
        tapdem.Scene.from_namelist_text(text)
    assert str(exc.value) == f'line {n}: record is not closed by "/" before the next record starts on line {n + 1}'


def test_missing_file_is_an_input_error(tmp_path):
    missing = tmp_path / "nope.in"
    with pytest.raises(tapdem.InputError, match="cannot read namelist file .*nope.in"):
        tapdem.Scene.from_namelist(missing)


# ------------------------------------------------------------------------------------------------
# legacy format variants the reader accepts

TITLES = "title line one\ntitle line two\n"


def read(body: str) -> tapdem.Scene:
    return tapdem.Scene.from_namelist_text(TITLES + body)


def test_defaults_for_a_text_with_only_titles():
    assert read("") == tapdem.Scene()
    assert read("\n\n\n") == tapdem.Scene()
    assert read("").ignored == ()


def test_several_assignments_in_one_record():
    expected = tapdem.Scene(steps_per_collision=50, n_taps=7, restitution=0.8)
    assert read("&var ntcol = 50, nrcg = 7, elast = 0.8 /comment\n") == expected
    assert read("&var ntcol = 50 nrcg = 7 elast = 0.8 /\n") == expected
    assert read("&var ntcol=50,nrcg=7,elast=0.8/\n") == expected


def test_upper_and_mixed_case_names():
    expected = tapdem.Scene(steps_per_collision=50, normal_stiffness=3e5, lateral_walls="solid")
    assert read("&VAR NTCOL = 50 /\n&Var Skn1 = 3E5 /\n&var WALLS = 'Solid' /\n") == expected


def test_multi_line_record():
    expected = tapdem.Scene(steps_per_collision=50, n_taps=7)
    assert read("&var ntcol = 50,\n    nrcg = 7\n  /end of a record over three lines\n") == expected
    # an error inside a multi-line record names the line where the record starts
    with pytest.raises(tapdem.NamelistError, match=r"^line 4: ntcol must be an integer"):
        read("\n&var nrcg = 7,\n  ntcol = 5.5\n /\n")


def test_blank_lines_and_comment_lines_are_skipped_and_counted():
    assert read("\n\n&var ntcol = 50 /\n\n   \n! comment\n# comment\n&var nrcg = 7 /\n") == tapdem.Scene(
        steps_per_collision=50, n_taps=7
    )
    with pytest.raises(tapdem.NamelistError, match=r"^line 7: np must be an integer"):
        read("\n\n! comment\n\n&var np = 1.5 /\n")


def test_text_after_finis_is_ignored():
    scene = read("&var ntcol = 50 /\n&var finis = 1. /end\nfree text &var\n&var ntcol = 60 /\n&var bogus = 1 /\n")
    assert scene == tapdem.Scene(steps_per_collision=50)
    # finis = 0 does not end the input
    assert read("&var finis = 0. /\n&var ntcol = 60 /\n") == tapdem.Scene(steps_per_collision=60)


def test_the_last_assignment_wins():
    assert read("&var ntcol = 50 /\n&var ntcol = 60 /\n").steps_per_collision == 60


def test_array_assignments_and_fortran_literals():
    scene = read("&var number = 100, 50 radius = 0.01, 0.005 /\n")
    assert scene.n_particles == 100 and scene.radius == 0.01 and scene.extra_groups == ((50, 0.005),)
    assert read("&var number = 2*100 radius = 2*0.01 /\n").groups == ((100, 0.01), (100, 0.01))
    assert read("&var elast = 0.8d0 skn1 = 3.0D+05 ntcol = +50 /\n") == tapdem.Scene(
        restitution=0.8, normal_stiffness=3e5, steps_per_collision=50
    )
    assert read("&var tapdir = \"horizontal\" /\n").tap_direction == "horizontal"


def test_np_defaults_to_the_sum_of_the_groups():
    scene = read("&var number(2) = 10 radius(2) = 0.005 /\n")
    assert scene.groups == ((3456, 0.01), (10, 0.005))
    with pytest.raises(tapdem.InputError, match=r"^line 3: np = 3456 .*nb = 0.*sum to 3466"):
        read("&var np = 3456 number(2) = 10 radius(2) = 0.005 /\n")


def test_boundary_particle_groups_are_not_free_particles():
    # np = free + nb; the trailing groups that hold the nb boundary particles are dropped
    scene = read("&var np = 105 nxby0 = 5 nzby0 = 1 number = 60, 40, 5 radius = 0.01, 0.008, 0.01 /\n")
    assert scene.groups == ((60, 0.01), (40, 0.008))


def test_derived_values_and_their_defaults():
    assert read("&var frq = 10 /\n").tap_duration == 0.05  # tbump defaults to 1/(2 frq)
    assert read("&var ycell = 1.2 /\n").box == (0.25 * 1.2, 1.2, 0.25 * 1.2)  # xyrat, zyrat default 0.25
    assert read("&var xcell = 0.3 zcell = 0.2 /\n").box == (0.3, 0.96, 0.2)
    assert read("&var rho = 2500 /\n").density == 2500.0
    assert read("&var rmassz = 5026 /\n").density == 5026 / (4 * math.pi / 3)
    scene = read("&var vamp = 0.3 frq = 12 gravy = -9.8 /\n")
    assert scene.gamma == pytest.approx(0.3 * 2 * math.pi * 12 / 9.8, rel=1e-14)
    assert scene.tap_velocity_amplitude == pytest.approx(0.3, rel=1e-14)


def test_ignored_names_are_reported_once_in_order_of_appearance():
    scene = read("&var itty = 1 nvel = 20 /\n&var itty = 2 tstart = 50. vzzero = 0 /\n")
    assert scene.ignored == ("itty", "nvel", "tstart", "vzzero")
    assert scene == tapdem.Scene()  # ignored values change nothing
