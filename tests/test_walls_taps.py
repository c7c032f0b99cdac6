"""The solid lateral walls and the tap's boundary motion, seen through a sphere's response
(docs/model.md §4-5, decisions D5 and D7).

Each lateral wall (x = 0, x = L, z = 0, z = L) is struck obliquely: normal restitution elastb,
contact time from skn1b, friction impulse fmub (1 + elastb) v_n. The tap's waveform is checked by
what it does to a sphere, not by reading it back: a sphere resting on the floor is launched by the
velocity jump v_amp of D7 at the start of a vertical tap; a horizontal tap drags a sphere resting on
the floor by friction; solid-moving walls drag a sphere pressed against them in a vertical tap, and
in a horizontal tap the walls move with the floor (a sphere pressed against x = 0 is launched, one
pressed against z = 0 or z = L is dragged). The scenes give particles and walls different values.
"""

import math

import numpy as np
import pytest

import tapdem
from contact_scenes import R, scene

L = 0.1  # box side of contact_scenes.scene [m]
G = 9.81
#: lateral walls: (axis, side); the outward normal (centre to contact point) is side * e_axis
WALLS = {"x=0": (0, -1), "x=L": (0, 1), "z=0": (2, -1), "z=L": (2, 1)}


def against(wall, overlap):
    """Centre of a sphere touching `wall` with the given overlap, elsewhere at the box centre."""
    axis, side = WALLS[wall]
    pos = np.full(3, L / 2)
    pos[axis] = R - overlap if side < 0 else L - R + overlap
    return pos


def outward(wall):
    axis, side = WALLS[wall]
    out = np.zeros(3)
    out[axis] = side
    return out


def sliding_response(sc, c_out, direction, t):
    """Velocity and spin at time t of a sphere pressed by its weight m g against a wall whose
    contact point slides past it along `direction` (gross sliding): friction mu_b m g along
    `direction`, torque R c_out x F with c_out the centre-to-contact unit vector."""
    a = sc.wall_friction * G * np.asarray(direction, dtype=float)
    return a * t, R * np.cross(c_out, a) * t / (0.4 * R**2)


@pytest.mark.parametrize("wall", sorted(WALLS))
def test_oblique_impact_on_each_lateral_wall(wall):
    """No gravity; the sphere strikes the wall at v_n with v_t = 4 v_n along y (sliding):
    normal restitution elastb within 5e-3, contact time (pi/2)(1 + e_b) sqrt(m/skn1b) within 2 dt,
    dv_t = fmub (1 + e_b) v_n against the slip and dw = R c x J/I."""
    sc = scene(n_particles=1)
    eb, mub, dt = sc.wall_restitution, sc.wall_friction, sc.dt
    out = outward(wall)
    v_n, v_t = 0.1, 0.4
    pos = against(wall, -0.3 * v_n * dt)
    vel = v_n * out + [0.0, v_t, 0.0]
    sim = tapdem.Simulation(sc, [pos], [vel])
    tc = wall_contact_time(sc)
    touching = 0
    for _ in range(int(3 * tc / dt)):
        sim.step(1)
        touching += bool(np.any(sim.forces[0] != 0))
    v, w = sim.velocities[0], sim.angular_velocities[0]
    assert -(v @ out) == pytest.approx(eb * v_n, rel=5e-3)
    assert abs(touching * dt - tc) <= 2 * dt
    dv = mub * (1 + eb) * v_n
    assert v_t - v[1] == pytest.approx(dv, rel=1e-2)
    w_exp = R * np.cross(out, [0.0, -sc.mass() * dv, 0.0]) / (0.4 * sc.mass() * R**2)
    np.testing.assert_allclose(w, w_exp, rtol=0, atol=1e-2 * np.abs(w_exp).max())


def resting_on_floor(sc):
    """A sphere at rest on the floor at its static overlap m g/skn1b (no bounce)."""
    return [[L / 2, R - sc.mass() * G / sc.wall_normal_stiffness, L / 2]]


def v_amp(sc):
    return sc.gamma * G / (2 * math.pi * sc.tap_frequency)     # D7, thesis Eq. B.1


@pytest.mark.parametrize("walls", ["periodic", "solid"])
def test_vertical_tap_launches_a_resting_sphere(walls):
    """D7: the floor's velocity jumps to v_amp at the start of the tap; a sphere resting on it is
    struck at v_amp and leaves at (1 + e_b) v_amp after the contact time t_c, then flies freely: at
    t = 10 ms after the start its velocity is (1 + e_b) v_amp - g (t - t_c) (the floor is then below
    it)."""
    sc = scene(n_particles=1, gravity=(0.0, -G, 0.0), lateral_walls=walls)
    pos = resting_on_floor(sc)
    sim = tapdem.Simulation(sc, pos)
    sim.step(200)
    assert abs(sim.velocities[0, 1]) < 1e-3, "setup: the sphere rests on the floor"
    y0 = sim.positions[0, 1]
    sim.start_tap("vertical")
    t = 0.01
    sim.step(round(t / sim.dt))
    t = round(t / sim.dt) * sim.dt
    v_up = (1 + sc.wall_restitution) * v_amp(sc)
    assert sim.velocities[0, 1] == pytest.approx(v_up - G * (t - wall_contact_time(sc)), abs=1e-3 * v_amp(sc))
    assert sim.positions[0, 1] - y0 == pytest.approx(v_up * t - 0.5 * G * t**2, rel=1e-2)


def wall_contact_time(sc):
    """Force-active duration of a wall impact, (pi/2)(1 + e_b) sqrt(m/skn1b) (docs/model.md §2)."""
    return 0.5 * math.pi * (1 + sc.wall_restitution) * math.sqrt(sc.mass() / sc.wall_normal_stiffness)


def test_horizontal_tap_drags_a_resting_sphere_by_friction():
    """A horizontal tap moves the floor along x at v_amp cos(2 pi f t): the floor slides under a
    sphere resting on it, whose contact point is dragged by fmub m g: v_x = fmub g t and
    w_z = 5 fmub g t/(2R) (checked at 2 and 5 ms), until the contact point, at 3.5 fmub g t, has
    caught up with the floor: v_amp cos(2 pi f t1) = 3.5 fmub g t1. The floor then decelerates faster
    than friction can follow, the slip reverses, and v_x is largest, fmub g t1, at t1."""
    sc = scene(n_particles=1, gravity=(0.0, -G, 0.0))
    sim = tapdem.Simulation(sc, resting_on_floor(sc))
    sim.step(200)
    sim.start_tap("horizontal")
    dt = sim.dt
    omega = 2 * math.pi * sc.tap_frequency
    a_cp = 3.5 * sc.wall_friction * G                      # the contact point's acceleration
    vx, wz = [], []
    for _ in range(round(0.02 / dt)):
        sim.step(1)
        vx.append(sim.velocities[0, 0])
        wz.append(sim.angular_velocities[0, 2])
    vx, wz = np.array(vx), np.array(wz)
    t = dt * np.arange(1, vx.size + 1)
    for tk in (0.002, 0.005):
        k = round(tk / dt) - 1
        v_exp, w_exp = sliding_response(sc, np.array([0.0, -1.0, 0.0]), [1.0, 0.0, 0.0], t[k])
        assert v_amp(sc) * math.cos(omega * t[k]) > 1.5 * a_cp * t[k], "setup: the slip is still open"
        assert vx[k] == pytest.approx(v_exp[0], rel=2e-2)
        assert wz[k] == pytest.approx(w_exp[2], rel=2e-2)
    lo, hi = 0.0, 0.5 / sc.tap_frequency                   # t1 by bisection
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if v_amp(sc) * math.cos(omega * mid) > a_cp * mid else (lo, mid)
    t1 = 0.5 * (lo + hi)
    k = int(np.argmax(vx))
    assert t[k] == pytest.approx(t1, rel=2e-2)
    assert vx[k] == pytest.approx(sc.wall_friction * G * t1, rel=2e-2)


def tap_pressed_sphere(wall, walls, direction, duration=0.005):
    """A sphere held against `wall` by gravity G toward it (at its static overlap, away from the
    floor), `duration` [s] into a tap in `direction`: (scene, simulation, time since the start)."""
    sc = scene(n_particles=1, gravity=tuple(G * outward(wall)), lateral_walls=walls)
    sim = tapdem.Simulation(sc, [against(wall, sc.mass() * G / sc.wall_normal_stiffness)])
    sim.step(200)
    sim.start_tap(direction)
    n = round(duration / sim.dt)
    sim.step(n)
    return sc, sim, n * sim.dt


def assert_dragged(sc, sim, wall, direction, t):
    """The sphere of tap_pressed_sphere has the velocity and spin of sliding_response."""
    v_exp, w_exp = sliding_response(sc, outward(wall), direction, t)
    np.testing.assert_allclose(sim.velocities[0], v_exp, rtol=0, atol=2e-2 * np.abs(v_exp).max())
    np.testing.assert_allclose(sim.angular_velocities[0], w_exp, rtol=0, atol=2e-2 * np.abs(w_exp).max())


@pytest.mark.parametrize("wall", sorted(WALLS))
@pytest.mark.parametrize("walls", ["solid-moving", "solid"])
def test_vertical_tap_moves_solid_moving_walls(wall, walls):
    """In a vertical tap solid-moving walls move with the floor (in y, v_amp cos(2 pi f t)): a
    sphere pressed against one by gravity toward it is dragged up by fmub m g (v_y = fmub g t and
    the spin of sliding_response, at 5 ms). Still solid walls leave it where it is."""
    sc, sim, t = tap_pressed_sphere(wall, walls, "vertical")
    if walls == "solid":
        assert np.abs(sim.velocities[0, 1:]).max() < 1e-9 and np.abs(sim.angular_velocities[0]).max() < 1e-9
        return
    assert_dragged(sc, sim, wall, [0.0, 1.0, 0.0], t)


@pytest.mark.parametrize("walls", ["solid-moving", "solid"])
@pytest.mark.parametrize("wall", ["z=0", "z=L", "x=0"])
def test_horizontal_tap_moves_the_solid_walls_with_the_floor(wall, walls):
    """In a horizontal tap the solid walls of either kind move along x with the floor: a sphere
    pressed against z = 0 or z = L is dragged along x by fmub m g; one pressed against x = 0 is
    struck by the wall at v_amp and leaves at (1 + e_b) v_amp, then decelerated by its weight."""
    sc, sim, t = tap_pressed_sphere(wall, walls, "horizontal")
    if wall == "x=0":
        v_x = (1 + sc.wall_restitution) * v_amp(sc) - G * (t - wall_contact_time(sc))
        assert sim.velocities[0, 0] == pytest.approx(v_x, abs=1e-3 * v_amp(sc))
        return
    assert_dragged(sc, sim, wall, [1.0, 0.0, 0.0], t)
