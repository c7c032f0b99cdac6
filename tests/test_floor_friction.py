"""The floor's friction apart from the lateral walls' (floor_friction, namelist fmuf).

The thesis's ``fmub`` is the friction of every boundary, the floor's included, so
``floor_friction = -1`` (the default) gives the floor ``wall_friction``; any value >= 0 gives the
floor its own coefficient and leaves the lateral walls at ``wall_friction`` (docs/model.md §4).
"""
import numpy as np
import pytest

import tapdem

R = 0.01
G = 9.81


def _sliding_deceleration(scene, axis_down, slide_axis, v0=0.5):
    """Launch one sphere sliding along ``slide_axis`` while gravity presses it on the boundary
    below it along ``axis_down`` (0: the x-low wall, 1: the floor); the centre's deceleration
    while it slides (its fit over the first third of the time to rolling at mu = 0.1)."""
    m = scene.mass()
    pos = [0.06, 0.06, 0.06]
    pos[axis_down] = R - m * G / scene.wall_normal_stiffness  # the static overlap: no bounce
    vel = [0.0, 0.0, 0.0]
    vel[slide_axis] = v0
    sim = tapdem.Simulation(scene, [pos], [vel])
    t_end = 2 * v0 / (7 * 0.5 * G) * 0.9    # sliding to the end even at mu = 0.5
    t, u = [], []
    while sim.time < t_end:
        sim.step(20)
        t.append(sim.time)
        u.append(sim.velocities[0][slide_axis])
    return -np.polyfit(t, u, 1)[0]


def test_floor_takes_floor_friction_and_walls_keep_theirs():
    """On the floor a sliding sphere decelerates at floor_friction * g; pressed on a lateral
    wall (gravity along -x) at wall_friction * g, whatever floor_friction is; with -1 the floor
    takes wall_friction. Seen to fail with the floor's coefficient applied to every wall (the
    lateral case gives 0.1 g), with wall 1 taken for a lateral wall (the floor gives 0.5 g), and
    with -1 read literally or as 0."""
    floor_scene = tapdem.Scene(n_particles=1, box=(0.12, 0.4, 0.12), lateral_walls="solid",
                               wall_friction=0.5, floor_friction=0.1)
    assert _sliding_deceleration(floor_scene, 1, 0) == pytest.approx(0.1 * G, rel=1e-2)
    assert _sliding_deceleration(floor_scene, 1, 2) == pytest.approx(0.1 * G, rel=1e-2)
    wall_scene = tapdem.Scene(n_particles=1, box=(0.12, 0.4, 0.12), lateral_walls="solid",
                              wall_friction=0.5, floor_friction=0.1, gravity=(-G, 0.0, 0.0))
    assert _sliding_deceleration(wall_scene, 0, 2) == pytest.approx(0.5 * G, rel=1e-2)
    default = tapdem.Scene(n_particles=1, box=(0.12, 0.4, 0.12), lateral_walls="solid",
                           wall_friction=0.5)
    assert default.floor_friction == -1.0
    assert _sliding_deceleration(default, 1, 0) == pytest.approx(0.5 * G, rel=1e-2)


def test_frictionless_walls_on_a_frictional_floor():
    """wall_friction = 0 with floor_friction = 0.3 (the control of the frictionless-wall runs):
    the floor still decelerates a sliding sphere at 0.3 g, the tangential law is on although
    both wall_friction and friction are zero (seen to fail when only those two switch it on)."""
    scene = tapdem.Scene(n_particles=1, box=(0.12, 0.4, 0.12), lateral_walls="solid",
                         friction=0.0, wall_friction=0.0, floor_friction=0.3)
    assert _sliding_deceleration(scene, 1, 0) == pytest.approx(0.3 * G, rel=1e-2)


@pytest.mark.parametrize("value", [-0.5, -2.0])
def test_bad_floor_friction_is_refused(value):
    """A negative floor friction other than -1 is an InputError naming floor_friction (fmuf)."""
    with pytest.raises(tapdem.InputError, match=r"floor_friction \(fmuf\)"):
        tapdem.Simulation(tapdem.Scene(n_particles=1, floor_friction=value), [[0.05, 0.05, 0.05]])


def test_fmuf_in_a_namelist():
    """The namelist name fmuf reaches floor_friction; a file without it keeps the default -1."""
    from pathlib import Path
    demo = (Path(__file__).resolve().parents[1] / "inputs" / "demo.in").read_text()
    with_it = tapdem.Scene.from_namelist_text(
        demo.replace("&var finis", "&var fmuf = 0.2 /floor friction\n&var finis"))
    without = tapdem.Scene.from_namelist_text(demo)
    assert with_it.floor_friction == pytest.approx(0.2)
    assert with_it.wall_friction == without.wall_friction
    assert without.floor_friction == -1.0
