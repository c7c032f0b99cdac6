"""Analytic checks of the contact kernels (docs/model.md §2-3).

Every expectation is derived from docs/model.md, not from tapdem's own output: binary collisions of
the latching spring (§2), sliding to rolling on the floor, energy conservation with e = 1 and
mu = 0, and the closed-form Mindlin curves of Walton's tangential law (§3.1).
"""

import math

import numpy as np
import pytest

import tapdem
from tapdem import _backend

R = 0.01
#: thesis scene without gravity or friction: pure normal collisions
FREE = dict(gravity=(0.0, 0.0, 0.0), friction=0.0, wall_friction=0.0, n_particles=2)


def run_collision(scene, pos, vel, watch, n_steps):
    """Step one at a time; return (velocities of particle `watch` per step, force on it per step,
    overlap per step via the callback)."""
    sim = tapdem.Simulation(scene, pos, vel)
    v, f, p = [], [], []
    for _ in range(n_steps):
        sim.step(1)
        v.append(sim.velocities[watch].copy())
        f.append(sim.forces[watch].copy())
        p.append(sim.positions.copy())
    return sim, np.array(v), np.array(f), np.array(p)


def contact_window(force_norm):
    on = np.flatnonzero(force_norm > 0)
    assert on.size > 0, "no contact happened"
    # a single contact: the force is non-zero on one contiguous run of steps
    assert np.all(np.diff(on) == 1), "the force switched off and on again"
    return on[0], on[-1]


@pytest.mark.parametrize("v0", [0.05, 0.3, 1.0])
@pytest.mark.parametrize("gap_fraction", [0.13, 0.61])
def test_head_on_restitution_equals_e(v0, gap_fraction):
    """Head-on pair collision at Scene()'s p = 20 (FREE sets no steps_per_collision): e_num = e
    within 2e-3, t_c = (pi/2)(1+e) sqrt(m*/k1) within 2 dt, delta_max = v0 sqrt(m*/k1) within 1%.
    At p = 20 a pair's e_num lies in [0.8988, 0.9006] for any onset phase (docs/model.md §2), inside
    the tolerance; measured here, 4.9e-4 and 1.7e-4 off e at the two phases, delta_max 8e-4 off,
    t_c 0.1 dt off."""
    scene = tapdem.Scene(**FREE)
    e, k1 = scene.restitution, scene.normal_stiffness
    mstar = scene.mass() / 2
    dt = scene.dt
    gap = gap_fraction * v0 * dt  # contact onset at a chosen phase within a step
    pos = np.array([[0.10, 0.5, 0.12], [0.10 + 2 * R + gap, 0.5, 0.12]])
    vel = np.array([[v0 / 2, 0, 0], [-v0 / 2, 0, 0]])
    tc = 0.5 * math.pi * (1 + e) * math.sqrt(mstar / k1)
    n = int(2.5 * tc / dt) + 5
    sim, v, f, p = run_collision(scene, pos, vel, 1, n)
    first, last = contact_window(np.linalg.norm(f, axis=1))
    rel_after = v[-1, 0] - sim.velocities[0, 0]
    assert abs(rel_after / v0 - e) <= 2e-3
    duration = (last - first + 1) * dt
    assert abs(duration - tc) <= 2 * dt
    overlap = 2 * R - (p[:, 1, 0] - p[:, 0, 0])
    dmax = v0 * math.sqrt(mstar / k1)
    assert overlap.max() == pytest.approx(dmax, rel=1e-2)
    # momentum is conserved exactly by the pair force (Newton's third law in the loop)
    assert sim.velocities.sum(axis=0) == pytest.approx(np.zeros(3), abs=1e-15)


@pytest.mark.parametrize("v0", [0.05, 0.3, 1.0])
def test_floor_impact_restitution_equals_wall_e(v0):
    """Sphere on the floor at Scene()'s p = 20: wall law with skn1b, elastb and m* = m (D5): e within
    5e-3, t_c within 2 dt, delta_max within 1%, for a sphere that starts 0.37 v0 dt above its
    contact (measured: e 2.1e-3 off, delta_max 4.2e-3 off, t_c 0.44 dt off). At p = 20
    the wall's e_num spans [0.8902, 0.9109] over the onset phases (docs/model.md §2): 5e-3 holds
    for this phase, not for every one."""
    scene = tapdem.Scene(**FREE)
    eb, k1b, m, dt = scene.wall_restitution, scene.wall_normal_stiffness, scene.mass(), scene.dt
    pos = np.array([[0.12, R + 0.37 * v0 * dt, 0.12]])
    vel = np.array([[0.0, -v0, 0.0]])
    tc = 0.5 * math.pi * (1 + eb) * math.sqrt(m / k1b)
    n = int(2.5 * tc / dt) + 5
    sim, v, f, p = run_collision(scene, pos, vel, 0, n)
    first, last = contact_window(np.linalg.norm(f, axis=1))
    assert abs(v[-1, 1] / v0 - eb) <= 5e-3
    assert abs((last - first + 1) * dt - tc) <= 2 * dt
    assert (R - p[:, 0, 1]).max() == pytest.approx(v0 * math.sqrt(m / k1b), rel=1e-2)


def test_restitution_converges_with_steps_per_collision():
    """The error of e shrinks as p grows (docs/model.md §2, "Accuracy of the integrated collision"): p = 160 is within 2e-4."""
    errors = []
    for p in (20, 160):
        scene = tapdem.Scene(**FREE, steps_per_collision=p)
        dt = scene.dt
        pos = np.array([[0.12, R + 0.29 * 0.3 * dt, 0.12]])
        tc = 0.5 * math.pi * 1.9 * math.sqrt(scene.mass() / scene.wall_normal_stiffness)
        sim = tapdem.Simulation(scene, pos, [[0.0, -0.3, 0.0]])
        sim.step(int(3 * tc / dt))
        errors.append(abs(sim.velocities[0, 1] / 0.3 - 0.9))
    assert errors[1] <= 2e-4
    assert errors[1] < errors[0]


def test_slope_mode_gives_velocity_dependent_restitution():
    """D2: with k2 = k1 + S*F_max the restitution is sqrt(k1/k2) with F_max = v0 sqrt(m* k1)."""
    scene = tapdem.Scene(**FREE, slope_mode=True, unloading_slope=1.0e5, steps_per_collision=80)
    v0 = 0.3
    m = scene.mass()
    k1 = scene.normal_stiffness
    pos = np.array([[0.10, 0.5, 0.12], [0.10 + 2 * R + 1e-7, 0.5, 0.12]])
    sim = tapdem.Simulation(scene, pos, [[v0 / 2, 0, 0], [-v0 / 2, 0, 0]])
    sim.step(int(3 * math.pi * math.sqrt(m / 2 / k1) / scene.dt))
    fmax = v0 * math.sqrt(m / 2 * k1)
    e_expected = math.sqrt(k1 / (k1 + 1.0e5 * fmax))
    v = sim.velocities
    assert (v[1, 0] - v[0, 0]) / v0 == pytest.approx(e_expected, abs=3e-3)


@pytest.mark.parametrize("v0", [0.2, 0.5])
def test_sliding_sphere_reaches_rolling(v0):
    """A sphere launched sliding on the floor rolls at 5/7 v0 after 2 v0/(7 mu g)."""
    scene = tapdem.Scene(n_particles=1)
    m, g, mu = scene.mass(), 9.81, scene.wall_friction
    y0 = R - m * g / scene.wall_normal_stiffness  # static overlap: no bounce
    sim = tapdem.Simulation(scene, [[0.05, y0, 0.12]], [[v0, 0.0, 0.0]])
    t_roll = 2 * v0 / (7 * mu * g)
    chunk = 20
    t, slip, vx = [], [], []
    while sim.time < 1.6 * t_roll:
        sim.step(chunk)
        v, w = sim.velocities[0], sim.angular_velocities[0]
        t.append(sim.time)
        vx.append(v[0])
        slip.append(v[0] + w[2] * R)  # contact-point velocity along x
    t, slip, vx = map(np.array, (t, slip, vx))
    # while sliding, the centre decelerates at mu*g
    early = t < 0.5 * t_roll
    slope = np.polyfit(t[early], vx[early], 1)[0]
    assert slope == pytest.approx(-mu * g, rel=1e-2)
    k = np.flatnonzero(slip < 0.01 * v0)[0]
    assert t[k] == pytest.approx(t_roll, rel=3e-2)
    assert vx[-1] == pytest.approx(5 / 7 * v0, rel=1e-2)
    assert abs(slip[-1]) < 0.01 * v0


def test_energy_conserved_with_e1_mu0():
    """Frictionless spheres with e = 1 and no gravity conserve KE + elastic energy over 1e4 steps."""
    scene = tapdem.Scene(
        gravity=(0.0, 0.0, 0.0), friction=0.0, wall_friction=0.0, restitution=1.0,
        wall_restitution=1.0, n_particles=125, box=(0.12, 0.6, 0.12),
    )
    rng = np.random.default_rng(7)
    grid = (np.stack(np.meshgrid(np.arange(5), np.arange(5), np.arange(5), indexing="ij"), -1).reshape(-1, 3) + 0.5)
    pos = grid * 0.024 + np.array([0.0, 0.012, 0.0])
    vel = rng.normal(0.0, 0.3, size=pos.shape)
    vel -= vel.mean(axis=0)
    sim = tapdem.Simulation(scene, pos, vel)
    e0 = sim.kinetic_energy + sim.elastic_energy
    energies, contacts = [], 0
    for _ in range(100):
        sim.step(100)
        s = sim.scalars()
        energies.append(s["kinetic_energy"] + s["elastic_energy"])
        contacts += s["particle_contacts"] + s["wall_contacts"]
    energies = np.array(energies)
    assert contacts > 30, "the test needs collisions"   # 147 contacts seen at the 100 samples (measured)
    assert np.max(np.abs(energies - e0)) / e0 < 1e-3
    assert abs(energies[-1] - e0) / e0 < 1e-3


# ----------------------------------------------------------------------------- tangential law


def mindlin_loading(s, mu_n, kt0):
    s_star = 1.5 * mu_n / kt0
    return mu_n * (1 - (1 - np.minimum(s, s_star) / s_star) ** 1.5)


def test_tangential_first_loading_follows_mindlin():
    """Constant N: T(s) = mu N [1 - (1 - s/s*)^(3/2)], s* = 3 mu N/(2 k_t0), then full sliding."""
    mu, n_force, kt0 = 0.1, 10.0, 2.24e5
    s_star = 1.5 * mu * n_force / kt0
    m = 4000
    ds = np.zeros((m, 3))
    ds[:, 0] = 1.25 * s_star / m
    s = _backend.tangential_path(ds, np.full(m, n_force), mu, kt0, 1.0 / 3.0)
    path = np.cumsum(ds[:, 0])
    expected = mindlin_loading(path, mu * n_force, kt0)
    loading = path < 0.95 * s_star
    assert np.allclose(s[loading, 0], expected[loading], rtol=2e-3, atol=1e-4 * mu * n_force)
    assert np.all(s[path > s_star, 0] == pytest.approx(mu * n_force, rel=1e-12))
    assert np.all(s[:, 1:] == 0.0)


def test_tangential_unloading_follows_masing_curve():
    """After a reversal at T*: T = T* - (mu N + T*)[1 - (1 - s'/s*')^(3/2)], s*' = 3(mu N + T*)/(2 k_t0)."""
    mu, n_force, kt0 = 0.1, 10.0, 2.24e5
    mun = mu * n_force
    s_star = 1.5 * mun / kt0
    m1, m2 = 2000, 6000
    ds = np.zeros((m1 + m2, 3))
    ds[:m1, 0] = 0.6 * s_star / m1
    s2_star_guess = 3 * mun / kt0
    ds[m1:, 0] = -1.2 * s2_star_guess / m2
    s = _backend.tangential_path(ds, np.full(m1 + m2, n_force), mu, kt0, 1.0 / 3.0)
    t_star = s[m1 - 1, 0]
    assert t_star == pytest.approx(mindlin_loading(0.6 * s_star, mun, kt0), rel=2e-3)
    back = np.cumsum(-ds[m1:, 0])
    s2 = 1.5 * (mun + t_star) / kt0
    expected = t_star - (mun + t_star) * (1 - (1 - np.minimum(back, s2) / s2) ** 1.5)
    inside = back < 0.95 * s2
    assert np.allclose(s[m1:][inside, 0], expected[inside], rtol=0, atol=3e-3 * mun)
    assert s[-1, 0] == pytest.approx(-mun, rel=1e-12)  # full reverse sliding


def test_tangential_turning_point_scales_with_normal_force():
    """D3: T* scales with N/N_old, T itself is only clamped to mu N."""
    mu, kt0 = 0.1, 2.24e5
    ds = np.zeros((3, 3))
    ds[0, 0] = 1e-7
    ds[1, 0] = 1e-7
    ds[2, 0] = 1e-7
    s = _backend.tangential_path(ds, np.array([10.0, 10.0, 0.5]), mu, kt0, 1.0 / 3.0)
    # third increment under N = 0.5 N: |T| was above mu N and is clamped to it
    assert s[2, 0] == pytest.approx(mu * 0.5, rel=1e-12)
    # a sideways slip is loaded with the initial stiffness k_t0 (docs/model.md §3.2 step 7)
    ds2 = np.array([[1e-8, 0, 0], [0, 0, 1e-8]])
    s2 = _backend.tangential_path(ds2, np.array([10.0, 10.0]), mu, kt0, 1.0 / 3.0)
    assert s2[1, 2] == pytest.approx(kt0 * 1e-8, rel=1e-12)
