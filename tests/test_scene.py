"""tapdem.Scene: thesis defaults, the Fortran defaults agreeing with Python's, exact namelist round
trips, keyword validation, and the derived time step and tap amplitudes (docs/model.md §5, §6, §12)."""

from __future__ import annotations

import dataclasses
import math
import re

import pytest

import tapdem
from tapdem import Scene

from conftest import APPENDIX_B


#: the thesis system (docs/model.md §12) and Appendix B; Gamma = 3 and periodic walls
THESIS = dict(
    n_particles=3456,
    radius=0.01,  # d = 0.02 m
    extra_groups=(),
    box=(0.24, 0.96, 0.24),  # 12 d x 48 d x 12 d
    lateral_walls="periodic",
    gravity=(0.0, -9.81, 0.0),
    density=1200.0,
    normal_stiffness=2.8e5,
    wall_normal_stiffness=2.8e6,
    restitution=0.9,
    wall_restitution=0.9,
    friction=0.1,
    wall_friction=0.3,
    floor_friction=-1.0,  # the floor takes wall_friction, as the thesis's fmub
    tangential_stiffness_ratio=0.8,
    tangential_exponent=1.0 / 3.0,
    unloading_slope=1.0e5,
    wall_unloading_slope=1.0e5,
    slope_mode=False,  # D2: constant k2 = k1/e^2 by default
    steps_per_collision=40,  # the thesis's p; Scene()'s default is the p20 knob (DEFAULTS below)
    time_step=0.0,
    search_distance=0.008,
    gamma=3.0,
    tap_frequency=15.0,
    tap_duration=1.0 / 30.0,  # 1/(2f)
    relaxation_time=0.52,
    tap_direction="vertical",
    n_taps=100,
    max_time=4800.0,
    settle_time=0.5,
    seed=1,
    msd=False,
    sleep_speed=0.0,  # no sleeping spheres: not a thesis feature, off by default
    sleep_time=0.005,
    law_precision="double",  # the thesis's arithmetic, and the only one (docs/model.md §10.2)
    container="box",  # the thesis's box; 'cylinder' is the experiments' tube (docs/model.md §4.1)
    container_radius=0.0,
    floor_lattice="none",
    floor_sphere_radius=0.0,
    floor_sphere_pitch=0.0,
    tap_waveform="half-sine",  # the thesis's tap (D7); 'full-sine' is the experiments' (docs/model.md §5.1)
    pour_method="column",  # tapdem's pour; 'grow' is the thesis code's (docs/protocol.md, "Pour")
    growth_start=0.5,
    growth_rate=0.0,  # draddt: used only by the grow pour
)


#: Scene()'s defaults: the thesis values but for the speed knobs that passed on the thesis bed
#: (docs/accuracy.md; test_study_thesis guards that rule against the kept verdicts)
DEFAULTS = {**THESIS, "steps_per_collision": 20}


def fields(scene: Scene) -> dict:
    return {f.name: getattr(scene, f.name) for f in dataclasses.fields(scene) if f.compare}


def test_defaults_are_the_thesis_values():
    assert fields(Scene()) == DEFAULTS
    assert Scene().ignored == ()
    thesis, options = tapdem.thesis_protocol(Scene())
    assert fields(thesis) == THESIS and tapdem.THESIS_STEPS_PER_COLLISION == 40
    assert options == tapdem.RunOptions(relax=tapdem.THESIS_RELAX)


def test_fortran_defaults_equal_python_defaults():
    from_fortran = Scene.from_namelist_text("only a title\nand a second title line\n")
    assert fields(from_fortran) == fields(Scene())
    assert from_fortran == Scene()


# ------------------------------------------------------------------------------------------------
# round trip through a namelist file


def _appendix_b():
    if not APPENDIX_B.is_file():
        pytest.skip(f"thesis Appendix B input not found at {APPENDIX_B}")
    return Scene.from_namelist(APPENDIX_B)


SCENES = {
    "defaults": lambda: Scene(),
    "appendix_b": _appendix_b,
    "polydisperse": lambda: Scene(
        n_particles=300, radius=0.01, extra_groups=((200, 0.0075), (100, 0.005)), box=(0.2, 0.6, 0.2), seed=7
    ),
    "solid_moving": lambda: Scene(lateral_walls="solid-moving", n_particles=500, box=(0.15, 0.7, 0.15)),
    "horizontal": lambda: Scene(lateral_walls="solid", tap_direction="horizontal", gamma=2.25),
    "alternating": lambda: Scene(lateral_walls="solid", tap_direction="alternating"),
    "slope_mode": lambda: Scene(slope_mode=True, unloading_slope=2.5e4, wall_unloading_slope=7.5e4),
    "msd": lambda: Scene(msd=True, n_taps=3, settle_time=0.3),
    # values with no short decimal form must survive too
    "awkward_reals": lambda: Scene(
        restitution=0.1 / 3, gravity=(0.1, -9.7, 1 / 3), time_step=1e-6, tap_frequency=1 / 0.07,
        tap_duration=0.035, density=math.pi * 1000, friction=0.0, wall_friction=0.0,
        tangential_stiffness_ratio=0.0, max_time=1e9 / 7,
    ),
}


@pytest.mark.parametrize("key", SCENES)
def test_round_trip_is_exact(tmp_path, key):
    scene = SCENES[key]()
    path = tmp_path / "scene.in"
    scene.to_namelist(path)
    back = Scene.from_namelist(path)
    assert fields(back) == fields(scene)
    assert back == scene
    assert back.ignored == ()  # tapdem writes no ignored legacy name


def test_written_file_has_the_legacy_layout(tmp_path):
    path = tmp_path / "scene.in"
    Scene(extra_groups=((10, 0.005),)).to_namelist(path, title=("first title", "second title"))
    lines = path.read_text().splitlines()
    assert lines[:2] == ["first title", "second title"]
    records = [ln for ln in lines[2:] if ln.strip()]
    assert records and all(re.fullmatch(r"&var \w+(\(\d\))? = \S+ /.*", ln) for ln in records), records
    names = [re.match(r"&var (\w+(\(\d\))?)", ln).group(1) for ln in records]
    assert len(names) == len(set(names))
    assert {"np", "number(1)", "radius(1)", "number(2)", "radius(2)", "walls", "imsd"} <= set(names)
    assert "np = 3466 " in path.read_text()


def test_ignored_is_not_compared():
    scene = _appendix_b()
    assert scene.ignored
    assert scene == Scene(**fields(scene))


# ------------------------------------------------------------------------------------------------
# keyword errors: InputError naming the field, and no line of the generated text

BAD = [
    # (keywords, fragment naming the field)
    (dict(box=(0.24, 0.96)), "box"),
    (dict(box=0.24), "box"),
    (dict(gravity=(0.0, -9.81)), "gravity"),
    (dict(n_particles=3.5), "n_particles"),
    (dict(n_particles="many"), "n_particles"),
    (dict(steps_per_collision=40.0), "steps_per_collision"),
    (dict(lateral_walls="glass"), "lateral_walls"),
    (dict(tap_direction="diagonal"), "tap_direction"),
    (dict(restitution="high"), "restitution"),
    (dict(restitution=None), "restitution"),
    (dict(slope_mode="yes"), "slope_mode"),
    (dict(msd=2), "msd"),
    (dict(restitution=math.nan), "restitution"),
    (dict(gamma=math.inf), "gamma"),
    (dict(box=(0.24, math.nan, 0.24)), "box[1]"),
    (dict(gravity=(0.0, -math.inf, 0.0)), "gravity[1]"),
    (dict(seed=2**40), "seed"),
    (dict(extra_groups=((10,),)), "extra_groups"),
    (dict(extra_groups=((10, "small"),)), "extra_groups"),
    (dict(extra_groups=tuple((1, 0.01) for _ in range(8))), "extra_groups"),
    # ranges (checked by the Fortran core)
    (dict(restitution=0.0), "restitution (elast)"),
    (dict(restitution=1.2), "restitution (elast)"),
    (dict(wall_restitution=-0.5), "wall_restitution (elastb)"),
    (dict(radius=-0.01), "radius (radius(1))"),
    (dict(radius=0.0), "radius (radius(1))"),
    (dict(n_particles=0), "n_particles (number(1))"),
    (dict(n_particles=-5), "n_particles"),
    (dict(extra_groups=((0, 0.005),)), "extra_groups[0] count (number(2))"),
    (dict(extra_groups=((10, -0.005),)), "extra_groups[0] radius (radius(2))"),
    (dict(box=(0.03, 0.96, 0.24)), "box[0] (xcell"),
    (dict(box=(0.24, 0.96, 0.045)), "box[2] (zcell"),
    (dict(box=(0.24, 0.03, 0.24)), "box[1] (ycell)"),
    (dict(steps_per_collision=5), "steps_per_collision (ntcol)"),
    (dict(time_step=1e-4), "time_step (dt)"),
    (dict(time_step=-1e-6), "time_step (dt"),
    (dict(friction=-0.1), "friction (fmu)"),
    (dict(tangential_stiffness_ratio=0.0), "tangential_stiffness_ratio (ratk)"),
    (dict(tangential_exponent=1.0), "tangential_exponent (power)"),
    (dict(normal_stiffness=0.0), "normal_stiffness (skn1)"),
    (dict(density=-1.0), "density (rho"),
    (dict(search_distance=0.0), "search_distance (search)"),
    (dict(slope_mode=True, unloading_slope=0.0), "unloading_slope (slope)"),
    (dict(gamma=-1.0), "gamma (gamma"),
    (dict(tap_frequency=0.0), "tap_frequency (frq)"),
    (dict(tap_duration=0.05), "tap_duration (tbump)"),
    (dict(relaxation_time=-1.0), "relaxation_time (tpour)"),
    (dict(n_taps=-1), "n_taps (nrcg)"),
    (dict(max_time=0.0), "max_time (tmax)"),
    (dict(settle_time=-0.1), "settle_time (t2move)"),
]


@pytest.mark.parametrize("kwargs,fragment", BAD, ids=[repr(k) for k, _ in BAD])
def test_keyword_errors_name_the_field(kwargs, fragment):
    with pytest.raises(tapdem.InputError) as exc:
        Scene(**kwargs)
    msg = str(exc.value)
    assert fragment in msg
    assert "line" not in msg and "override" not in msg, msg  # no line of the generated namelist text
    assert not isinstance(exc.value, tapdem.NamelistError)


def test_a_count_that_does_not_fit_is_refused_when_it_is_poured_not_when_the_scene_is_made():
    """The Scene's count is the count of a pour (or lattice): a Simulation given positions uses
    theirs, so a scene whose own count would not fit in its box is still a valid scene."""
    scene = Scene(n_particles=30000)
    for start in (lambda: tapdem.Simulation(scene).pour(), lambda: tapdem.Simulation.on_lattice(scene)):
        with pytest.raises(tapdem.InputError) as exc:
            start()
        assert "n_particles (number(k)): 30000 spheres" in str(exc.value) and "do not fit" in str(exc.value)


def test_input_error_is_a_value_error():
    with pytest.raises(ValueError):
        Scene(restitution=2.0)


def test_the_stability_limit_is_where_the_message_says():
    with pytest.raises(tapdem.InputError) as exc:
        Scene(steps_per_collision=5)
    pmin = int(re.search(r"use ntcol >= (\d+)", str(exc.value)).group(1))
    Scene(steps_per_collision=pmin)
    with pytest.raises(tapdem.InputError, match="too small to be stable"):
        Scene(steps_per_collision=pmin - 1)


def test_numpy_scalars_are_accepted():
    np = pytest.importorskip("numpy")
    scene = Scene(restitution=np.float64(0.8), n_particles=np.int64(100), box=np.array([0.12, 0.5, 0.12]))
    assert scene == Scene(restitution=0.8, n_particles=100, box=(0.12, 0.5, 0.12))
    assert type(scene.restitution) is float and type(scene.n_particles) is int


# ------------------------------------------------------------------------------------------------
# derived quantities


def eq_2_10(e, k1, p, density, radius):
    """Thesis Eq. 2.10 (D6, docs/model.md §6): dt = pi e sqrt(m/(2 k1)) / p."""
    m = density * 4.0 / 3.0 * math.pi * radius**3
    return math.pi * e * math.sqrt(m / (2.0 * k1)) / p


def test_dt_is_thesis_eq_2_10():
    scene = Scene(steps_per_collision=40)
    assert scene.dt == pytest.approx(eq_2_10(0.9, 2.8e5, 40, 1200.0, 0.01), rel=1e-13)
    assert Scene().dt == pytest.approx(2.0 * scene.dt, rel=1e-15)                 # the default p = 20
    # D6 (docs/model.md §6): 6.697e-6 s for the thesis values (the thesis text's "about 6.3e-6" is not used)
    assert scene.dt == pytest.approx(6.697e-6, abs=5e-10)
    for kw in (dict(restitution=0.5), dict(steps_per_collision=80), dict(normal_stiffness=1e6), dict(density=2500.0)):
        s = scene.replace(**kw)
        assert s.dt == pytest.approx(
            eq_2_10(s.restitution, s.normal_stiffness, s.steps_per_collision, s.density, s.radius), rel=1e-13
        ), kw


def test_dt_uses_the_smallest_sphere_and_an_explicit_time_step():
    poly = Scene(n_particles=100, extra_groups=((50, 0.005),), box=(0.2, 0.5, 0.2))
    assert poly.dt == pytest.approx(eq_2_10(0.9, 2.8e5, 20, 1200.0, 0.005), rel=1e-13)
    assert Scene(time_step=5e-6).dt == 5e-6


def test_dt_of_appendix_b():
    scene = _appendix_b()
    # e = 0.899999976, rho = rmassz/(4 pi/3)
    assert scene.dt == pytest.approx(eq_2_10(0.899999976, 2.8e5, 40, 5026 / (4 * math.pi / 3), 0.01), rel=1e-13)


def test_tap_amplitudes():
    scene = Scene()
    w = 2.0 * math.pi * 15.0
    assert scene.tap_velocity_amplitude == pytest.approx(3.0 * 9.81 / w, rel=1e-15)
    assert scene.tap_amplitude == pytest.approx(3.0 * 9.81 / w**2, rel=1e-15)
    # docs/model.md §5: Gamma = 3 gives 0.3123 m/s and 3.31 mm; Gamma = 2.75 gives 0.2862 m/s and 3.04 mm
    assert round(scene.tap_velocity_amplitude, 4) == 0.3123
    assert round(scene.tap_amplitude, 5) == 0.00331
    s275 = scene.replace(gamma=2.75)
    assert round(s275.tap_velocity_amplitude, 4) == 0.2862
    assert round(s275.tap_amplitude, 5) == 0.00304
    # the amplitude over one half-sine matches the velocity amplitude: A = v_amp/(2 pi f)
    other = Scene(gamma=2.0, tap_frequency=10.0, tap_duration=0.05, gravity=(0.0, -9.0, 0.0))
    assert other.tap_velocity_amplitude == pytest.approx(2.0 * 9.0 / (2 * math.pi * 10.0), rel=1e-15)
    assert other.tap_amplitude == pytest.approx(other.tap_velocity_amplitude / (2 * math.pi * 10.0), rel=1e-15)


def test_groups_and_masses():
    scene = Scene(n_particles=100, extra_groups=((50, 0.005), (25, 0.0075)), box=(0.2, 0.5, 0.2))
    assert scene.groups == ((100, 0.01), (50, 0.005), (25, 0.0075))
    assert scene.total_particles == 175
    radii = scene.radii()
    assert radii.shape == (175,) and radii[0] == 0.01 and radii[100] == 0.005 and radii[-1] == 0.0075
    assert scene.mass() == pytest.approx(1200.0 * 4 / 3 * math.pi * 1e-6, rel=1e-15)


# ------------------------------------------------------------------------------------------------
# replace() and immutability


def test_replace_validates_and_copies():
    scene = Scene()
    changed = scene.replace(restitution=0.8, n_particles=216, box=(0.12, 0.5, 0.12))
    assert changed.restitution == 0.8 and changed.n_particles == 216 and changed.box == (0.12, 0.5, 0.12)
    assert scene == Scene()  # the original is untouched
    assert fields(changed) == {**DEFAULTS, "restitution": 0.8, "n_particles": 216, "box": (0.12, 0.5, 0.12)}
    with pytest.raises(tapdem.InputError, match=r"restitution \(elast\)"):
        scene.replace(restitution=2.0)
    with pytest.raises(tapdem.InputError, match="n_particles"):
        scene.replace(n_particles=0)
    with pytest.raises(TypeError):
        scene.replace(no_such_field=1)


def test_scene_is_frozen_and_hashable():
    scene = Scene()
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.restitution = 0.5  # type: ignore[misc]
    assert hash(scene) == hash(Scene())
    assert scene != scene.replace(seed=2)
