"""The history of the Walton-Braun normal law (docs/model.md §2, decision D1).

The law is driven through load, unload, partial reload, unload below delta_0, reload past
delta_max, separation and a new contact, by the simulation's own force evaluation (both pair
kernels, and the floor contact), so that the record's lifetime, which the callers of the law keep,
is tested too. A slow impact on the floor under gravity, whose rebound stays inside the residual
overlap, checks the same through the integrated motion.
"""

import math

import numpy as np
import pytest

import tapdem
from contact_scenes import KERNELS, R, drive, pair_path, scene

D = 1.0e-5  # overlap unit [m]
#: turning points of the overlap path, in units of D (see the test's docstring)
TURNS = [0.0, 2.0, 1.6, 1.8, 0.4, 2.0, 3.0, 0.5, -0.5, 1.0]
STEPS = 40


def overlap_path():
    """Piecewise linear overlap through TURNS, STEPS points per leg (the turning points included)."""
    legs = [np.linspace(a, b, STEPS + 1)[1:] for a, b in zip(TURNS[:-1], TURNS[1:])]
    return D * np.concatenate(legs), np.repeat(np.arange(len(legs)), STEPS)


def expected_force(delta, leg, k1, e):
    """The force of D1 leg by leg, written out: K1 while loading past delta_max, the K2 line
    k1/e^2 (delta - delta_0) otherwise, the record erased at delta <= 0."""
    k2 = k1 / e**2
    d0_first = 2.0 * D * (1 - e**2)        # delta_max = 2 D after leg 0
    d0_second = 3.0 * D * (1 - e**2)       # delta_max = 3 D after leg 5
    f = np.empty_like(delta)
    for k, (d, g) in enumerate(zip(delta, leg)):
        if g == 0 or g == 5:               # K1: first loading, then past the old delta_max
            f[k] = k1 * d
        elif g in (1, 2, 3, 4):            # the K2 line of delta_max = 2 D, clipped at 0
            f[k] = max(0.0, k2 * (d - d0_first))
        elif g in (6, 7):                  # the K2 line of delta_max = 3 D; no force once separated
            f[k] = max(0.0, k2 * (d - d0_second)) if d > 0 else 0.0
        else:                              # a new contact after separation: K1 from zero
            f[k] = k1 * d if d > 0 else 0.0
    return f


def check_history(f_normal, k1, e):
    delta, leg = overlap_path()
    expected = expected_force(delta, leg, k1, e)
    fmax = k1 * 3 * D
    # leg by leg, so that a failure names the part of the history that is wrong
    names = ["first loading (K1)", "unloading (K2)", "partial reload (K2, elastic)", "unloading below delta_0",
             "reload from inside the residual overlap (K2, then K1 at delta_max)", "loading past delta_max (K1)",
             "unloading from the new delta_max", "separation", "a new contact after separation (K1)"]
    for g, name in enumerate(names):
        sel = leg == g
        np.testing.assert_allclose(f_normal[sel], expected[sel], rtol=0, atol=1e-9 * fmax, err_msg=name)
    # the history is kept while force-separated: leg 3 reaches zero force with delta still > 0
    assert np.any((f_normal == 0) & (delta > 0) & (leg == 3))
    # the partial reload climbs the unloading line, slope k2: elastic, it returns what leg 1 took
    k2 = k1 / e**2
    assert np.all(np.diff(f_normal[leg == 2]) == pytest.approx(k2 * np.diff(delta[leg == 2]), rel=1e-6))


@pytest.mark.parametrize("kernel", KERNELS)
def test_pair_normal_law_history(kernel):
    """Two spheres along a prescribed overlap path (D1): K1 on first loading; the K2 line on
    unloading and on reloading (elastic); zero force but the history kept while 0 < delta <= delta_0;
    K1 again past delta_max, which is raised (delta_0 with it); the record erased only at
    geometric separation, so that the next contact loads on K1 from zero."""
    sc = scene()
    delta, _ = overlap_path()
    f, _ = pair_path(kernel, sc, delta)
    # force on sphere 1 along n = +x is +F_n; equal and opposite on sphere 0
    assert np.array_equal(f[:, 0], -f[:, 1])
    assert np.all(f[:, 1, 1:] == 0.0)
    check_history(f[:, 1, 0], sc.normal_stiffness, sc.restitution)


def test_floor_normal_law_history():
    """The same path for a sphere on the floor: the wall law with skn1b and elastb (D5)."""
    sc = scene(n_particles=1)
    delta, _ = overlap_path()
    x0 = np.array([0.05, 0.05, 0.05])
    sim = tapdem.Simulation(sc, [[0.05, R + 1e-4, 0.05]])
    xs = np.tile(x0, (delta.size, 1, 1))
    xs[:, 0, 1] = R - delta
    vs = np.zeros_like(xs)
    vs[:, 0, 1] = -np.diff(delta, prepend=0.0) / sim.dt
    f, _ = drive(sim, xs, vs)
    check_history(f[:, 0, 1], sc.wall_normal_stiffness, sc.wall_restitution)


def test_rebound_inside_the_residual_overlap_reloads_on_k2():
    """A slow impact on the floor with a small elastb: the sphere leaves the K2 line at delta_0,
    rises less than delta_0 (it never separates geometrically), falls back and bounces on the K2
    line of the first impact, without loss. So after the first unloading the energy
    m v^2/2 + m g y + k2 (delta - delta_0)^2/2, with delta_0 from the largest overlap seen, stays
    constant, and each bounce turns back at delta_max, not beyond it."""
    eb, v0, dt = 0.2, 0.01, 1.0e-6
    sc = scene(n_particles=1, gravity=(0.0, -9.81, 0.0), wall_restitution=eb, time_step=dt)
    m, k1b, g = sc.mass(), sc.wall_normal_stiffness, 9.81
    k2 = k1b / eb**2
    sim = tapdem.Simulation(sc, [[0.05, R + 0.3 * v0 * dt, 0.05]], [[0.0, -v0, 0.0]])
    y, vy = [], []
    for _ in range(4000):                            # 4 ms: the impact and several K2 bounces
        sim.step(1)
        y.append(sim.positions[0, 1])
        vy.append(sim.velocities[0, 1])
    y, vy = np.array(y), np.array(vy)
    delta = R - y
    dmax = delta.max()
    d0 = dmax * (1 - eb**2)
    # loading on K1 about the static overlap m g/k1b, unloading on K2 about delta_0 + m g/k2
    ds1, ds2 = m * g / k1b, m * g / k2
    assert dmax == pytest.approx(ds1 + math.hypot(v0 * math.sqrt(m / k1b), ds1), rel=1e-2)
    a2 = dmax - d0 - ds2
    v_leave = math.sqrt(k2 / m) * math.sqrt(a2**2 - ds2**2)
    assert np.all(delta > 0), "the rebound must stay inside the residual overlap (setup)"
    k_peak = int(np.argmax(delta))
    after = np.arange(delta.size) > k_peak
    free = after & (delta < d0)                       # force-separated flights after the first impact
    lifted = np.flatnonzero(free)
    assert lifted.size > 0 and np.any(np.diff(lifted) > 1), "the sphere should bounce several times (setup)"
    first_free = lifted[0]
    # the sphere leaves the K2 line at delta_0 with the speed of the K2 oscillation there
    assert vy[first_free] == pytest.approx(v_leave, rel=1e-2)
    energy = 0.5 * m * vy**2 + m * g * y + 0.5 * k2 * np.maximum(delta - d0, 0.0) ** 2
    e_ref = energy[first_free]
    scale = 0.5 * m * (eb * v0) ** 2
    later = np.arange(delta.size) >= first_free
    assert np.max(np.abs(energy[later] - e_ref)) < 0.02 * scale
    # the motion along K2 and the flight are conservative: each bounce turns back at delta_max
    assert delta[later].max() == pytest.approx(dmax, rel=1e-3)
