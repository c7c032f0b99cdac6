"""Friction and spin in impacts, after the oblique-impact checks of the DEM literature (Maw, Barber
& Fawcett 1976; Walton 1993; Chung & Ooi 2011, Granular Matter 13, 643), for the floor and for
pairs, with both pair kernels.

In the gross-sliding regime the friction impulse is mu times the normal impulse J_n = m* (1 + e) v_n
and lies along the contact-point slip, whose direction does not change during the impact (the
spheres' tangential mobility is isotropic); so a solid sphere on a wall gets dv_t = mu (1 + e) v_n
and dw = 5 dv_t/(2R), and a pair the impulses below with its reduced mass m* = m_i m_j/(m_i + m_j).
The slip of a pair is built from R_i w_i + R_j w_j (docs/model.md §3.2 step 3), and the torques
R n x S drive it toward zero (step 9).
"""

import math

import numpy as np
import pytest

import tapdem
from contact_scenes import C0, KERNELS, R, scene


def impact(sim, contact_time, margin=3.0):
    """Step through one impact (contact duration contact_time) and return the final velocities
    and spins, (n, 3) each."""
    sim.step(int(margin * contact_time / sim.dt) + 5)
    return sim.velocities, sim.angular_velocities


def sliding_pair_impact(masses, radii, v, w, e, mu):
    """Velocities and spins after a gross-sliding impact of spheres 0 and 1, n = +x from 0 to 1:
    normal impulse J_n n on sphere 1 (minus on 0), friction impulse -mu J_n u on sphere 1 (plus
    on 0) along the unit slip u of 1's contact point relative to 0's, angular impulses
    R_k n x (mu J_n u) on both. Also the slip after and the gross-sliding margin."""
    nrm = np.array([1.0, 0.0, 0.0])
    m0, m1 = masses
    r0, r1 = radii
    mstar = m0 * m1 / (m0 + m1)
    v_n = -(v[1] - v[0]) @ nrm
    jn = mstar * (1 + e) * v_n
    slip = (v[1] - v[0]) - np.cross(r0 * w[0] + r1 * w[1], nrm)
    slip -= (slip @ nrm) * nrm
    u = slip / np.linalg.norm(slip)
    jt = mu * jn * u
    inertia = [0.4 * m0 * r0**2, 0.4 * m1 * r1**2]
    v_after = np.array([v[0] - (jn * nrm - jt) / m0, v[1] + (jn * nrm - jt) / m1])
    w_after = np.array([w[0] + r0 * np.cross(nrm, jt) / inertia[0], w[1] + r1 * np.cross(nrm, jt) / inertia[1]])
    # change of the slip: mu J_n (1/m0 + 1/m1 + R0^2/I0 + R1^2/I1) = 3.5 mu J_n (1/m0 + 1/m1)
    slip_change = 3.5 * mu * jn * (1 / m0 + 1 / m1)
    return v_after, w_after, np.linalg.norm(slip) / slip_change


def pair_contact_time(sc, masses):
    mstar = masses[0] * masses[1] / sum(masses)
    return 0.5 * math.pi * (1 + sc.restitution) * math.sqrt(mstar / sc.normal_stiffness)


def run_pair(kernel, sc, radii, v, w, v_n):
    """Spheres 0 and 1 along x, about to touch, with velocities v and spins w."""
    gap = 0.3 * v_n * sc.dt
    pos = [C0, C0 + [radii[0] + radii[1] + gap, 0.0, 0.0]]
    sim = tapdem.Simulation(sc, pos, v, w, radii=list(radii))
    sim._set_pair_kernel(kernel)
    masses = [sc.density * 4 / 3 * math.pi * r**3 for r in radii]
    return impact(sim, pair_contact_time(sc, masses)), masses


# ----------------------------------------------------------------------------- the floor


@pytest.mark.parametrize("tan_theta", [2.5, 4.0, 8.0])
def test_oblique_floor_impact_in_gross_sliding(tan_theta):
    """A sphere strikes the floor at incidence tan(theta) = v_t/v_n in the sliding regime
    (tan(theta) > 3.5 mu_b (1 + e_b)): normal restitution e_b, dv_t = mu_b (1 + e_b) v_n against the
    slip, dw = 5 dv_t/(2R) in the sense that reduces the slip."""
    sc = scene(n_particles=1)
    eb, mub = sc.wall_restitution, sc.wall_friction
    v_n = 0.1
    v_t = tan_theta * v_n
    assert tan_theta > 1.2 * 3.5 * mub * (1 + eb), "setup: gross sliding throughout"
    sim = tapdem.Simulation(sc, [[0.05, R + 0.3 * v_n * sc.dt, 0.05]], [[v_t, -v_n, 0.0]])
    tc = 0.5 * math.pi * (1 + eb) * math.sqrt(sc.mass() / sc.wall_normal_stiffness)
    v, w = impact(sim, tc)
    dv_t = mub * (1 + eb) * v_n
    assert v[0, 1] == pytest.approx(eb * v_n, rel=5e-3)
    assert v_t - v[0, 0] == pytest.approx(dv_t, rel=1e-2)
    # contact point at -R y: friction -x gives the torque (-R y) x (-F x) = -R F z
    assert w[0, 2] == pytest.approx(-5 * dv_t / (2 * R), rel=1e-2)
    assert v[0, 2] == 0.0 and w[0, 0] == 0.0 and w[0, 1] == 0.0


@pytest.mark.parametrize("spin", [1.0, -1.0])
def test_spinning_sphere_dropped_on_the_floor(spin):
    """A sphere spinning about z strikes the floor head-on: the contact point slips at R w0, the
    floor's friction drives it toward zero (the torque reduces the spin by 5 dv/(2R)) and throws the
    sphere sideways by dv = mu_b (1 + e_b) v_n against the slip."""
    sc = scene(n_particles=1)
    eb, mub = sc.wall_restitution, sc.wall_friction
    v_n, w0 = 0.1, spin * 60.0
    dv = mub * (1 + eb) * v_n
    assert abs(R * w0) > 1.5 * 3.5 * dv, "setup: gross sliding throughout"
    sim = tapdem.Simulation(sc, [[0.05, R + 0.3 * v_n * sc.dt, 0.05]], [[0.0, -v_n, 0.0]], [[0.0, 0.0, w0]])
    tc = 0.5 * math.pi * (1 + eb) * math.sqrt(sc.mass() / sc.wall_normal_stiffness)
    v, w = impact(sim, tc)
    # contact-point velocity v_x + R w_z = R w0: friction along -sign(w0) x
    assert v[0, 0] == pytest.approx(-spin * dv, rel=1e-2)
    assert w[0, 2] - w0 == pytest.approx(-spin * 5 * dv / (2 * R), rel=1e-2)
    assert abs(v[0, 0] + R * w[0, 2]) < abs(R * w0)
    assert v[0, 1] == pytest.approx(eb * v_n, rel=5e-3)


# ----------------------------------------------------------------------------- pairs


@pytest.mark.parametrize("tan_theta", [2.0, 4.0, 8.0])
@pytest.mark.parametrize("kernel", KERNELS)
def test_oblique_pair_impact_in_gross_sliding(kernel, tan_theta):
    """Two equal spheres meet obliquely (relative v_t along y, v_n along x) in the sliding regime:
    the relative tangential velocity drops by mu (1 + e) v_n, each sphere's spin changes by
    5 mu m* (1 + e) v_n/(2 m R) = 5 mu (1 + e) v_n/(4R), both in the sense that reduces the slip."""
    sc = scene()
    e, mu = sc.restitution, sc.friction
    v_t = 0.1
    v_n = v_t / tan_theta
    v = np.array([[v_n / 2, v_t / 2, 0.0], [-v_n / 2, -v_t / 2, 0.0]])
    w = np.zeros((2, 3))
    (v_out, w_out), masses = run_pair(kernel, sc, (R, R), v, w, v_n)
    v_exp, w_exp, margin = sliding_pair_impact(masses, (R, R), v, w, e, mu)
    assert margin > 1.2, "setup: gross sliding throughout"
    dv_rel = (v_out[1] - v_out[0])[1] - (v[1] - v[0])[1]
    assert dv_rel == pytest.approx(mu * (1 + e) * v_n, rel=1.5e-2)
    assert w_out[:, 2] == pytest.approx(w_exp[:, 2], rel=1.5e-2)
    assert w_exp[0, 2] == pytest.approx(-5 * mu * (1 + e) * v_n / (4 * R), rel=1e-12)
    assert v_out[:, 1] == pytest.approx(v_exp[:, 1], rel=1.5e-2)
    # momentum is exchanged, not created; the spins' angular momentum about the contact too
    assert v_out.sum(axis=0) == pytest.approx(np.zeros(3), abs=1e-15)


@pytest.mark.parametrize("kernel", KERNELS)
def test_equal_and_opposite_spins_do_not_slip(kernel):
    """Head-on impact of spheres spinning at w and -w about z: their contact points move together
    (R w + R (-w) = 0), so no friction acts: the spins are kept and nothing moves sideways. With
    equal spins in the same sense the contact points slip at 2 R w, and the gross-sliding impulse
    follows."""
    sc = scene()
    v_n = 0.05
    v = np.array([[v_n / 2, 0.0, 0.0], [-v_n / 2, 0.0, 0.0]])
    w = np.array([[0.0, 0.0, 20.0], [0.0, 0.0, -20.0]])
    (v_out, w_out), _ = run_pair(kernel, sc, (R, R), v, w, v_n)
    assert np.array_equal(w_out, w)
    assert v_out[:, 1:] == pytest.approx(np.zeros((2, 2)), abs=1e-12 * v_n)
    assert (v_out[1] - v_out[0])[0] == pytest.approx(sc.restitution * v_n, rel=2e-3)

    w_same = np.array([[0.0, 0.0, 20.0], [0.0, 0.0, 20.0]])
    (v_out, w_out), masses = run_pair(kernel, sc, (R, R), v, w_same, v_n)
    v_exp, w_exp, margin = sliding_pair_impact(masses, (R, R), v, w_same, sc.restitution, sc.friction)
    assert margin > 1.2, "setup: gross sliding throughout"
    # slip of 1 relative to 0: -(2 R w z) x x = -2 R w y, so sphere 1 is pushed to +y
    assert v_out[1, 1] > 0
    assert v_out[:, 1] == pytest.approx(v_exp[:, 1], rel=1e-2)
    assert w_out[:, 2] == pytest.approx(w_exp[:, 2], rel=1e-2)


@pytest.mark.parametrize("kernel", KERNELS)
def test_pair_slip_sums_both_spin_terms(kernel):
    """Unequal radii (R and 1.5 R), sphere 0 spinning about z, the pair also sliding along z: the
    slip (v_1 - v_0) - (R_0 w_0 + R_1 w_1) x n sets the direction of the friction impulse. Its y and
    z parts are in the ratio of the spin term to the sliding velocity, which an average
    (R_0 w_0 + R_1 w_1)/2 would halve; the reduced mass is m0 m1/(m0 + m1)."""
    sc = scene()
    radii = (R, 1.5 * R)
    v_n = 0.02
    v = np.array([[v_n / 2, 0.0, 0.0], [-v_n / 2, 0.0, 0.08]])
    w = np.array([[0.0, 0.0, 8.0], [0.0, 0.0, 0.0]])
    (v_out, w_out), masses = run_pair(kernel, sc, radii, v, w, v_n)
    v_exp, w_exp, margin = sliding_pair_impact(masses, radii, v, w, sc.restitution, sc.friction)
    assert margin > 1.2, "setup: gross sliding throughout"
    dv = v_out - v
    dv_exp = v_exp - v
    # the direction of the tangential impulse on sphere 1, and its size (a 45 degree slip here)
    assert math.atan2(dv[1, 1], dv[1, 2]) == pytest.approx(math.atan2(dv_exp[1, 1], dv_exp[1, 2]), abs=0.02)
    assert np.hypot(dv[1, 1], dv[1, 2]) == pytest.approx(np.hypot(dv_exp[1, 1], dv_exp[1, 2]), rel=1.5e-2)
    np.testing.assert_allclose(w_out, w_exp, rtol=0, atol=2e-2 * np.abs(w_exp - w).max())
    # momentum: the spheres' masses differ, the impulses do not
    assert (masses[0] * v_out[0] + masses[1] * v_out[1]) == pytest.approx(masses[0] * v[0] + masses[1] * v[1],
                                                                           abs=1e-15)
