"""Tests that see what the gross-sliding wall tests and the square boxes do not (docs/model.md §4,
§5, §8, decisions D5, D7, D11): the walls' sticking stiffness, the moving walls' speed, a periodic
box with Lx != Lz, and spheres of unequal radii at the walls.

- **Sticking stiffness.** In gross sliding a wall's friction force is fmub N whatever its
  tangential spring, so a wall contact that took the pair's k_t0 (ratk skn1) or the pair's skn1
  passed every earlier test. Here a sphere held against a wall by gravity is given a tangential
  velocity far below sliding (the spring's force stays below 1e-3 fmub N): its contact point
  oscillates on the spring k_t0b = ratk skn1b (docs/model.md §4) at
  omega^2 = k_t0b (1/m + R^2/I) = 3.5 k_t0b/m (the contact point moves at v + w x R c, and a
  tangential force F at it changes that velocity at F/m + R^2 F/I).
- **Moving walls' speed.** A sphere pressed against a wall whose contact point starts with the
  wall's velocity sticks to it through a gentle tap (the force needed is below fmub N); its centre
  then moves at exactly the wall's velocity / 3.5, so the wall's waveform is read off the sphere.
- **A periodic box with Lx != Lz.** Every other box is square, where a z image taken with the x
  period is the right one. Here Lx = 0.07 m and Lz = 0.13 m.
- **Unequal spheres.** Each sphere meets a wall at its own radius, rests at its own static overlap
  m_i g/skn1b and turns about its own lever arm R_i.

Every scene gives the particles and the walls different values of each contact parameter
(tests/contact_scenes.py; skn1 = 2.8e5 and skn1b = 1.4e6 N/m, ratk = 0.7 for both). Each test's
docstring names the wrong implementations it was seen to fail on (docs/model.md §13, "Walls and
boxes").
"""

import math

import numpy as np
import pytest

import tapdem
from contact_scenes import KERNELS, R, scene
from test_walls_taps import WALLS, against, outward, wall_contact_time

L = 0.1  # box side of contact_scenes.scene [m]
G = 9.81
#: the floor and the lateral walls: the centre-to-contact unit vector c of a sphere touching each
TOUCH = {"floor": np.array([0.0, -1.0, 0.0]), **{w: outward(w) for w in WALLS}}
#: unequal radii [m]: their mean is R, so a wall law taking the mean radius errs on two of them
RADII = (0.006, 0.010, 0.014)


def touching(sc, wall, radius, along, g_n):
    """Centre of a sphere of `radius` touching `wall` at its static overlap under the normal load
    m g_n (first loading, on skn1b), at `along` [m] on the wall's other lateral axis and at the
    box's mid-height (the floor: at `along` in z, the box's centre in x)."""
    delta = sc.mass(radius) * g_n / sc.wall_normal_stiffness
    pos = np.array([L / 2, L / 2, L / 2])
    if wall == "floor":
        pos[1] = radius - delta
        pos[2] = along
        return pos
    axis, side = WALLS[wall]
    pos[2 - axis] = along
    pos[axis] = radius - delta if side < 0 else L - radius + delta
    return pos


def tangent(wall):
    """A direction in the wall's plane: x for the floor, y (up) for a lateral wall."""
    return np.array([1.0, 0.0, 0.0]) if wall == "floor" else np.array([0.0, 1.0, 0.0])


def radius_scene(radii, **changes):
    """A scene of len(radii) groups of one sphere each (dt from the smallest)."""
    return scene(n_particles=1, radius=radii[0], extra_groups=tuple((1, r) for r in radii[1:]), **changes)


# ----------------------------------------------------------------------------- sticking stiffness


def sticking_oscillation(wall, radii, load=1e-3, periods=8):
    """Spheres of `radii` pressed against `wall` by gravity G toward it (nothing else touches
    them), given a tangential velocity v0 whose spring force k v0/omega is `load` fmub m g.
    Returns, per sphere, the measured angular frequency and amplitude of its tangential force
    and the expected ones (leapfrog's frequency (2/dt) asin(omega dt/2), omega^2 = 3.5 k_t0b/m)."""
    c = TOUCH[wall]
    sc = radius_scene(radii, gravity=tuple(G * c))
    e = tangent(wall)
    k = sc.tangential_stiffness_ratio * sc.wall_normal_stiffness            # k_t0b = ratk skn1b (§4)
    masses = np.array([sc.mass(r) for r in radii])
    omega = np.sqrt(3.5 * k / masses)
    v0 = load * sc.wall_friction * masses * G / np.sqrt(k * masses / 3.5)
    pos = [touching(sc, wall, r, 0.02 + 0.03 * i, G) for i, r in enumerate(radii)]
    sim = tapdem.Simulation(sc, pos, v0[:, None] * e)
    dt = sim.dt
    steps = int(periods * 2 * math.pi / omega.min() / dt)
    f = np.empty((steps, len(radii)))
    for n in range(steps):
        sim.step(1)
        f[n] = sim.forces @ e
    t = dt * np.arange(1, steps + 1)
    measured, amplitude = [], []
    for i in range(len(radii)):
        fi = f[:, i]
        k0 = np.nonzero(fi[:-1] * fi[1:] < 0)[0]
        tz = t[k0] - fi[k0] * dt / (fi[k0 + 1] - fi[k0])                   # interpolated zero crossings
        assert tz.size >= 2 * periods - 1, "setup: the force should oscillate"
        measured.append(math.pi / np.polyfit(np.arange(tz.size), tz, 1)[0])
        amplitude.append(np.abs(fi).max())
    expected = 2 / dt * np.arcsin(omega * dt / 2)
    return np.array(measured), expected, np.array(amplitude), k * v0 / omega


@pytest.mark.parametrize("wall", sorted(TOUCH))
def test_wall_sticking_stiffness_is_ratk_skn1b(wall):
    """A sphere resting on the floor (or pressed against a lateral wall by gravity toward it) and
    given a tangential velocity v0 far below sliding rocks on the wall's tangential spring: its
    tangential force oscillates at omega^2 = 3.5 k_t0b/m, k_t0b = ratk skn1b, within 2e-3 (the
    spring softens by less than 1e-3 at 1e-3 fmub N, docs/model.md §3.1), with amplitude
    k_t0b v0/omega within 2 %. The particles' skn1 is a fifth of skn1b.

    Seen to fail on: the wall contact with the pair's k_t0 = ratk skn1, with the pair's skn1, with
    skn1b (no ratk), and with the thesis's ratio 0.8 hard-coded for the walls."""
    measured, expected, amplitude, amp_expected = sticking_oscillation(wall, (R,))
    assert measured[0] == pytest.approx(expected[0], rel=2e-3)
    assert amplitude[0] == pytest.approx(amp_expected[0], rel=2e-2)


# ----------------------------------------------------------------------------- moving walls' speed

#: (wall, walls, tap): the boundary whose tangential motion each tap gives: solid-moving lateral
#: walls in y in a vertical tap, the z walls (either kind) and the floor in x in a horizontal tap
MOVING = [(w, "solid-moving", "vertical") for w in sorted(WALLS)] + \
         [("z=0", "solid", "horizontal"), ("z=L", "solid", "horizontal"), ("floor", "solid", "horizontal")]


@pytest.mark.parametrize("wall, walls, tap", MOVING)
def test_moving_wall_follows_the_floors_waveform(wall, walls, tap):
    """The moving boundaries follow the half-sine of docs/model.md §5: X(t) = A sin(2 pi f t),
    V(t) = v_amp cos(2 pi f t), A = Gamma g/(2 pi f)^2, v_amp = 2 pi f A. A sphere pressed against
    the boundary by gravity G toward it starts the tap with its contact point at the boundary's
    velocity v_amp (centre v_amp/3.5 along the motion, spin 2.5 v_amp/(3.5 R) about c x e): a
    tangential force F at the contact point changes its velocity 3.5 times as fast as the
    centre's, so while the contact sticks the centre moves at V(t)/3.5 and has moved by
    X(t)/3.5. At Gamma = 0.6 the force it needs, m Gamma g/3.5 at most, is below fmub m g, and the
    contact sticks through the tap: checked at every step within 1e-3 of v_amp/3.5 and A/3.5,
    and the spin at V(t) 2.5/(3.5 R). The scalars' floor and wall displacements are X(t) too.

    Seen to fail on: solid-moving walls moving at half the floor's speed in a vertical tap; solid
    walls at half speed in a horizontal tap; walls whose displacement is A (1 - cos) (velocity
    v_amp sin), in a vertical tap and in a horizontal one."""
    c = TOUCH[wall]
    e = np.array([0.0, 1.0, 0.0]) if tap == "vertical" else np.array([1.0, 0.0, 0.0])
    sc = scene(n_particles=1, gravity=tuple(G * c), lateral_walls=walls)
    gamma = 0.6
    omega = 2 * math.pi * sc.tap_frequency
    vamp = gamma * G / omega                                                # thesis Eq. B.1
    amp = vamp / omega
    assert sc.mass() * gamma * G / 3.5 < 0.7 * sc.wall_friction * sc.mass() * G, "setup: the contact sticks"
    axis_w = np.cross(c, e)                                                 # (c x e) x c = e
    pos = touching(sc, wall, R, L / 2, G)
    sim = tapdem.Simulation(sc, [pos], [vamp / 3.5 * e], [2.5 / 3.5 * vamp / R * axis_w])
    sim.start_tap(tap, gamma=gamma)
    dt = sim.dt
    steps = int(0.5 / sc.tap_frequency / dt) - 1                            # inside the half-sine
    v, x, w, disp = (np.empty(steps) for _ in range(4))
    key = "floor_y" if tap == "vertical" else "wall_x"
    for n in range(steps):
        sim.step(1)
        v[n] = sim.velocities[0] @ e
        x[n] = (sim.positions[0] - pos) @ e
        w[n] = sim.angular_velocities[0] @ axis_w
        disp[n] = sim.scalars()[key]
    t = dt * np.arange(1, steps + 1)
    np.testing.assert_allclose(v, vamp * np.cos(omega * t) / 3.5, rtol=0, atol=1e-3 * vamp / 3.5)
    np.testing.assert_allclose(x, amp * np.sin(omega * t) / 3.5, rtol=0, atol=1e-3 * amp / 3.5)
    np.testing.assert_allclose(w, 2.5 * vamp * np.cos(omega * t) / (3.5 * R), rtol=0, atol=1e-3 * vamp / R)
    np.testing.assert_allclose(disp, amp * np.sin(omega * t), rtol=0, atol=1e-9 * amp)
    if tap == "horizontal":
        assert sim.scalars()["floor_x"] == sim.scalars()["wall_x"]


# ----------------------------------------------------------------------------- periodic Lx != Lz

LX, LY, LZ = 0.07, 0.1, 0.13
#: the unit vector from the box's origin corner across which each pair meets
ACROSS = {"x": np.array([1.0, 0.0, 0.0]), "z": np.array([0.0, 0.0, 1.0]),
          "corner": np.array([LX, 0.0, LZ]) / math.hypot(LX, LZ)}


def periodic_scene(**changes):
    return scene(lateral_walls="periodic", box=(LX, LY, LZ), **changes)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("face", sorted(ACROSS))
def test_pair_across_a_periodic_face_of_a_box_with_lx_ne_lz(face, kernel):
    """In a periodic box of 0.07 m x 0.13 m (x, z) two spheres approach each other head-on
    across the x = 0 face, the z = 0 face, or the corner (along the diagonal (Lx, 0, Lz)): sphere
    0 just inside the origin's side, sphere 1 just inside the far face(s), 2 search distances
    apart across the face (not in the first Verlet table). They meet at the face: the table
    finds them (no contact missed, one contact) and they rebound as a pair does, relative
    velocity reversed with e within 5e-3, contact time (pi/2)(1 + e) sqrt(m*/skn1) with
    m* = m/2 within 2 dt. Without the right period for each axis they pass each other untouched.

    Seen to fail on: the z minimum image taken with the x period (both kernels and the table);
    the x minimum image with the z period; the z wrap done with the x period; the cell grid's z
    neighbours wrapped with the x cell count (the table misses the pair)."""
    sc = periodic_scene()
    e = ACROSS[face]
    gap, u = 2 * sc.search_distance, 0.2
    far = np.array([LX if e[0] else LX / 2, LY / 2, LZ if e[2] else LZ / 2])
    near = np.array([0.0 if e[0] else LX / 2, LY / 2, 0.0 if e[2] else LZ / 2])
    sim = tapdem.Simulation(sc, [near + (R + gap / 2) * e, far - (R + gap / 2) * e], [-u * e, u * e])
    sim._set_pair_kernel(kernel)
    dt = sim.dt
    steps_touching, checks = 0, set()
    for _ in range(int((gap / (2 * u) + 1e-3) / dt)):
        sim.step(1)
        if np.any(sim.forces != 0):
            steps_touching += 1
            checks.add(sim.check_neighbour_table())
    assert checks == {(0, 1)}, "(missed, contacts) during the contact"
    v = sim.velocities
    assert v[1] @ e - v[0] @ e == pytest.approx(-sc.restitution * 2 * u, rel=5e-3)
    np.testing.assert_allclose(v[0] + v[1], 0.0, atol=1e-12)
    tc = 0.5 * math.pi * (1 + sc.restitution) * math.sqrt(sc.mass() / 2 / sc.normal_stiffness)
    assert abs(steps_touching * dt - tc) <= 2 * dt
    sim._set_pair_kernel("fused")


@pytest.mark.parametrize("axis", [0, 2], ids=["x", "z"])
def test_periodic_wrap_uses_each_axis_period(axis):
    """A sphere moving along x (or z) at u crosses the far face and comes back at x - Lx (z - Lz),
    its image counter +1; moving the other way it crosses the near face and comes back at x + Lx
    (z + Lz), counter -1; the unwrapped position is the straight line x0 + u t.

    Seen to fail on: the z wrap done with the x period."""
    period = (LX, LY, LZ)[axis]
    sc = periodic_scene(n_particles=2)
    u = 0.5
    e = np.zeros(3)
    e[axis] = 1.0
    start = np.array([[LX / 2, 0.3 * LY, LZ / 2], [LX / 2, 0.7 * LY, LZ / 2]])
    start[0, axis] = period - 0.002
    start[1, axis] = 0.002
    sim = tapdem.Simulation(sc, start, [u * e, -u * e])
    n = round(0.01 / sim.dt)
    sim.step(n)
    t = n * sim.dt
    unwrapped = start + np.array([u * e, -u * e]) * t
    np.testing.assert_allclose(sim.unwrapped_positions, unwrapped, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.positions[:, axis], [unwrapped[0, axis] - period, unwrapped[1, axis] + period],
                               rtol=0, atol=1e-12)
    assert list(sim.images[:, axis]) == [1, -1]


# ----------------------------------------------------------------------------- unequal spheres


@pytest.mark.parametrize("wall", sorted(WALLS))
def test_unequal_spheres_rest_at_their_own_overlaps(wall):
    """Spheres of radii 6, 10 and 14 mm resting on the floor and pressed against a lateral wall by
    gravity (0.6 G toward the wall, 0.8 G down), placed at their static overlaps of first loading,
    delta = m_i g_n/skn1b on each (docs/model.md §2, §4): at set-up the contact forces balance
    each sphere's weight within 1e-6 m_i g, and after 2000 steps no sphere has moved by 1e-3 of
    the smallest overlap.

    Seen to fail on: the wall overlap computed with the mean radius, or with group 1's radius."""
    c = outward(wall)
    g = np.array([0.0, -0.8 * G, 0.0]) + 0.6 * G * c
    sc = radius_scene(RADII, gravity=tuple(g))
    kb = sc.wall_normal_stiffness
    masses = np.array([sc.mass(r) for r in RADII])
    pos = np.array([touching(sc, wall, r, 0.02 + 0.03 * i, 0.6 * G) for i, r in enumerate(RADII)])
    pos[:, 1] = np.array(RADII) - masses * 0.8 * G / kb
    sim = tapdem.Simulation(sc, pos)
    np.testing.assert_allclose(sim.forces, -masses[:, None] * g, rtol=0, atol=1e-6 * masses.min() * G)
    sim.step(2000)
    smallest = masses.min() * 0.6 * G / kb
    np.testing.assert_allclose(sim.positions, pos, rtol=0, atol=1e-3 * smallest)


def distance_to(wall, x):
    """Distances (n,) of the centres x (n, 3) from `wall` (at rest)."""
    if wall == "floor":
        return x[:, 1]
    axis, side = WALLS[wall]
    return x[:, axis] if side < 0 else L - x[:, axis]


@pytest.mark.parametrize("wall", sorted(TOUCH))
def test_unequal_spheres_meet_a_wall_at_their_own_radius(wall):
    """No gravity; spheres of radii 6, 10 and 14 mm move toward the floor or a lateral wall at
    0.2 m/s from a gap of 1.5 search distances (not in the first near-wall list). Each is first
    pushed at the step its centre comes within R_i of the wall (the step before, it was at
    >= R_i), and it leaves at e_b times its speed after the contact time
    (pi/2)(1 + e_b) sqrt(m_i/skn1b) (within 2 dt).

    Seen to fail on: the wall overlap computed with the mean radius, or with group 1's radius;
    the near-wall list built with the gaps of the smallest sphere (the largest is missed until a
    later rebuild)."""
    c = TOUCH[wall]
    sc = radius_scene(RADII)
    u, gap = 0.2, 1.5 * sc.search_distance
    pos = np.array([touching(sc, wall, r, 0.02 + 0.03 * i, 0.0) for i, r in enumerate(RADII)]) - gap * c
    sim = tapdem.Simulation(sc, pos, np.tile(u * c, (3, 1)))
    dt = sim.dt
    sim.step(int((gap - 1e-3) / u / dt))
    first = [None] * 3
    prev = distance_to(wall, sim.positions)
    touch_steps = np.zeros(3, dtype=int)
    for _ in range(int((1e-3 / u + 3 * wall_contact_time(radius_scene((RADII[-1],)))) / dt)):
        sim.step(1)
        d = distance_to(wall, sim.positions)
        pushed = np.linalg.norm(sim.forces, axis=1) > 0
        touch_steps += pushed
        for i in range(3):
            if pushed[i] and first[i] is None:
                first[i] = (prev[i], d[i])
        prev = d
    for i, r in enumerate(RADII):
        assert first[i] is not None, f"sphere {i} never touched the wall"
        assert first[i][0] >= r > first[i][1], f"sphere {i} (R = {r}) first pushed between {first[i]}"
        tc = wall_contact_time(radius_scene((r,)))
        assert abs(touch_steps[i] * dt - tc) <= 2 * dt
    np.testing.assert_allclose(sim.velocities @ c, -sc.wall_restitution * u, rtol=5e-3)


@pytest.mark.parametrize("wall", ["floor", "x=L", "z=0"])
def test_unequal_spheres_rock_on_their_own_lever_arms(wall):
    """Spheres of radii 6, 10 and 14 mm, each pressed alone against the wall by gravity, rock on
    the wall's tangential spring as in test_wall_sticking_stiffness_is_ratk_skn1b, each at
    omega_i^2 = 3.5 k_t0b/m_i (within 2e-3): the 3.5 = 1 + m_i R_i^2/I_i holds only if the slip
    and the torque both use the sphere's own R_i.

    Seen to fail on: the wall contact's lever arm (slip and torque) the mean radius."""
    measured, expected, amplitude, amp_expected = sticking_oscillation(wall, RADII)
    np.testing.assert_allclose(measured, expected, rtol=2e-3)
    np.testing.assert_allclose(amplitude, amp_expected, rtol=2e-2)
