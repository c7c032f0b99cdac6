"""Walton's tangential law through reversals, changes of N and turns of the contact plane
(docs/model.md §3, decisions D3 and D4), driven by the simulation's own force evaluation with
both pair kernels.

The expected curves are the exact integrals of dT/ds = k_t0 [1 - d (T - T*)/(mu N - d T*)]^gamma at
constant N (docs/model.md §3.1), written out below for any starting point (T, T*) of a branch:
Mindlin's loading curve, the Masing curve after a reversal, general gamma, with the base clipped
to 1 (D3 amended) and the Coulomb limit.
"""

import numpy as np
import pytest

from contact_scenes import C0, KERNELS, R, drive, pair_path, pair_sim, scene

D = 1.0e-5  # normal overlap [m]: N = k1 D = 2.8 N on first loading


def branch(t0, tstar, mun, d, s, kt0, gamma):
    """T after a slip s >= 0 in direction d (+1/-1) from T = t0 with turning point tstar, constant
    mu N: linear with k_t0 while the base would exceed 1, then
    u^(1-gamma) = u0^(1-gamma) - (1-gamma) k_t0 s/(mu N - d T*),  T = T* + d (mu N - d T*)(1 - u),
    until u = 0 (sliding at T = d mu N)."""
    s = np.asarray(s, dtype=float)
    denom = mun - d * tstar
    u0 = 1.0 - d * (t0 - tstar) / denom
    s_lin = max(d * (tstar - t0), 0.0) / kt0 if u0 > 1 else 0.0
    linear = t0 + d * kt0 * s
    a = 1.0 - gamma
    u = np.maximum(min(u0, 1.0) ** a - a * kt0 * np.maximum(s - s_lin, 0.0) / denom, 0.0) ** (1.0 / a)
    curve = tstar + d * denom * (1.0 - u)
    return np.where(s < s_lin, linear, curve)


def tangential(f):
    """(N, T): the normal force on sphere 1 along n = +x and the tangential spring force S along +y
    (the friction force on sphere 1 is -S)."""
    return f[:, 1, 0], -f[:, 1, 1]


def legs_path(legs, n_steps):
    """Slip increments along y for legs of signed slip lengths; returns (slip (m, 3), leg index)."""
    ds = np.concatenate([np.full(n_steps, length / n_steps) for length in legs])
    slip = np.zeros((ds.size, 3))
    slip[:, 1] = ds
    return slip, np.repeat(np.arange(len(legs)), n_steps)


@pytest.mark.parametrize("gamma", [1.0 / 3.0, 0.45])
@pytest.mark.parametrize("kernel", KERNELS)
def test_branches_at_constant_normal_force(kernel, gamma):
    """Mindlin loading, a reversal (Masing), a second reversal whose T* is the last turning point
    (not the largest |T| so far), a reversal through T = 0 into reverse sliding, and a reversal
    after sliding (T* = -mu N, k_t = k_t0 again) into forward sliding: every leg on its closed form."""
    sc = scene(tangential_exponent=gamma)
    kt0 = sc.tangential_stiffness_ratio * sc.normal_stiffness
    mun = sc.friction * sc.normal_stiffness * D
    s_star = mun / ((1 - gamma) * kt0)                    # full sliding of the first loading
    legs = [0.7 * s_star, -0.5 * s_star, 0.3 * s_star, -3.0 * s_star, 3.5 * s_star]
    n_steps = 1500
    slip, leg = legs_path(legs, n_steps)
    f, _ = pair_path(kernel, sc, np.full(leg.size, D), slip)
    n_force, t = tangential(f)
    assert np.all(n_force == pytest.approx(mun / sc.friction, rel=1e-12))
    t_start, tstar = 0.0, 0.0
    turning = []
    for g, length in enumerate(legs):
        sel = leg == g
        d = 1 if length > 0 else -1
        s = np.cumsum(np.abs(slip[sel, 1]))
        expected = branch(t_start, tstar, mun, d, s, kt0, gamma)
        np.testing.assert_allclose(t[sel], expected, rtol=0, atol=2e-3 * mun, err_msg=f"leg {g}")
        t_start = tstar = t[sel][-1]                    # a reversal makes the current T the turning point
        turning.append(t_start)
    # the setup the legs were chosen for: leg 2 turns back below leg 0's turning point, leg 3
    # crosses zero into sliding, leg 4 slides forward again
    assert 0 < turning[1] < turning[2] < turning[0] < mun
    assert turning[3] == pytest.approx(-mun, rel=1e-12) and turning[4] == pytest.approx(mun, rel=1e-12)
    # the first leg against the closed form from the virgin contact, T* = 0
    assert turning[0] == pytest.approx(branch(0.0, 0.0, mun, 1, 0.7 * s_star, kt0, gamma), rel=2e-3)


@pytest.mark.parametrize("ratio", [1.6, 0.6])
@pytest.mark.parametrize("kernel", KERNELS)
def test_turning_point_scales_with_normal_force_after_a_reversal(kernel, ratio):
    """D3: after a reversal at T1 under N1, N changes to N2 with no slip; T is kept (not scaled),
    T* becomes T1 N2/N1, and the unloading continues on the branch of (T, T1 N2/N1) under mu N2.
    With N2 < N1 the scaled T* lies below T: the base is clipped to 1 and the law is linear with k_t0
    until T reaches T*, then Masing."""
    sc = scene()
    k1, e = sc.normal_stiffness, sc.restitution
    kt0 = sc.tangential_stiffness_ratio * k1
    mu = sc.friction
    # N1 on the K2 line below a first loading to 2 D, so that N can go up and down reversibly
    d0 = 2 * D * (1 - e**2)
    delta1 = d0 + 0.8 * (2 * D - d0)
    delta2 = d0 + ratio * 0.8 * (2 * D - d0) if ratio < 1 else 2 * D * ratio
    n1 = k1 / e**2 * (delta1 - d0)
    s_star = 1.5 * mu * n1 / kt0
    m_load, m_back, m_after = 1000, 50, 1500
    overlap = np.concatenate([np.linspace(0, 2 * D, 20), np.full(m_load + m_back, delta1),
                              [delta2], np.full(m_after, delta2)])
    slip = np.zeros((overlap.size, 3))
    k0 = 20
    slip[k0:k0 + m_load, 1] = 0.4 * s_star / m_load
    slip[k0 + m_load:k0 + m_load + m_back, 1] = -0.05 * s_star / m_back
    k_change = k0 + m_load + m_back
    slip[k_change + 1:, 1] = -2.0 * s_star / m_after
    f, _ = pair_path(kernel, sc, overlap, slip)
    n_force, t = tangential(f)
    assert n_force[k_change - 1] == pytest.approx(n1, rel=1e-9)
    n2 = n_force[k_change]
    assert n2 == pytest.approx(ratio * n1 if ratio < 1 else k1 * delta2, rel=1e-9)
    t1 = t[k0 + m_load - 1]                               # the turning point
    t_c = t[k_change - 1]
    assert 0 < t_c < t1 < mu * min(n1, n2), "setup: a partial reversal, not at the Coulomb limit"
    assert t[k_change] == pytest.approx(t_c, rel=1e-12), "T itself is not scaled when N changes (D3)"
    s = np.cumsum(-slip[k_change + 1:, 1])
    expected = branch(t_c, t1 * n2 / n1, mu * n2, -1, s, kt0, 1.0 / 3.0)
    np.testing.assert_allclose(t[k_change + 1:], expected, rtol=0, atol=2e-3 * mu * n2)
    # what an unscaled T* would give differs by far more than the tolerance
    unscaled = branch(t_c, t1, mu * n2, -1, s, kt0, 1.0 / 3.0)
    assert np.abs(unscaled - expected).max() > 0.02 * mu * n2


@pytest.mark.parametrize("kernel", KERNELS)
def test_stored_force_is_carried_into_the_new_tangent_plane(kernel):
    """D4: when the contact normal turns (the pair rotates by theta about z, no slip), the stored
    force is projected into the new tangent plane with its magnitude kept: the friction force is
    perpendicular to the new normal, as large as before, the normal force is unchanged, and the
    torques are R n x S on both spheres."""
    sc = scene()
    kt0 = sc.tangential_stiffness_ratio * sc.normal_stiffness
    sim = pair_sim(kernel, sc)
    m_load = 200
    angles = np.radians([10.0, 25.0, 40.0])
    xs = np.tile(C0, (m_load + angles.size, 2, 1))
    vs = np.zeros_like(xs)
    # load the contact under N = k1 D along y to half the sliding slip ...
    xs[:m_load, 1, 0] += 2 * R - D
    vs[:m_load, 1, 1] = 0.5 * 1.5 * sc.friction * sc.normal_stiffness * D / kt0 / m_load / sim.dt
    # ... then turn it about z, step by step, without slip
    nrms = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
    xs[m_load:, 1] += (2 * R - D) * nrms
    f, tq = drive(sim, xs, vs)
    s_before = -f[m_load - 1, 1, 1]
    fn = f[m_load - 1, 1, 0]
    assert 0.4 * sc.friction * fn < s_before < sc.friction * fn, "setup: a loaded contact, not sliding"
    for k, (theta, nrm) in enumerate(zip(angles, nrms)):
        fj = f[m_load + k, 1]
        along = fj @ nrm
        tang = fj - along * nrm
        assert along == pytest.approx(fn, rel=1e-9), "the stored force must leave the normal direction"
        assert np.linalg.norm(tang) == pytest.approx(s_before, rel=1e-9), "its magnitude must be kept"
        # S = |S| (-sin, cos, 0); the friction force on sphere 1 is -S
        assert tang == pytest.approx(-s_before * np.array([-np.sin(theta), np.cos(theta), 0.0]), abs=1e-9 * fn)
        for i in range(2):
            assert tq[m_load + k, i] == pytest.approx([0.0, 0.0, R * s_before], abs=1e-9 * R * fn)


def _turning_contact(kernel, n_turn=40, dtheta=np.radians(1.5), twist=0.02):
    """D4's path: a contact loaded along n0 = +x with a slip along (0, 1, 1)/sqrt(2), whose normal
    then turns by dtheta a step about the axis a = (0, sin 30, cos 30) (perpendicular to n0, at an
    angle to the stored force) for n_turn steps at constant overlap, with no velocity (no slip)
    and both spheres spinning about the current normal at `twist` radians a step (a spin about n
    adds no slip; a twist of S by the mean spin would turn S by it). Returns the normals (m, 3),
    the forces and torques (m, 2, 3), the index of the last loading step and the scene."""
    sc = scene()
    kt0 = sc.tangential_stiffness_ratio * sc.normal_stiffness
    sim = pair_sim(kernel, sc)
    m_load = 200
    m = m_load + n_turn
    a = np.array([0.0, np.sin(np.radians(30.0)), np.cos(np.radians(30.0))])
    x0 = np.array([1.0, 0.0, 0.0])
    theta = np.concatenate([np.zeros(m_load), dtheta * np.arange(1, n_turn + 1)])
    nrm = np.cos(theta)[:, None] * x0 + np.sin(theta)[:, None] * np.cross(a, x0)
    xs = np.tile(C0, (m, 2, 1))
    xs[:, 1] += (2 * R - D) * nrm
    nrm = xs[:, 1] - xs[:, 0]                           # the normal as the kernel takes it
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    vs = np.zeros_like(xs)
    slip = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
    vs[:m_load, 1] = 0.5 * 1.5 * sc.friction * sc.normal_stiffness * D / kt0 / m_load / sim.dt * slip
    ws = np.zeros_like(xs)
    ws[m_load:] = (twist / sim.dt) * nrm[m_load:, None, :]
    f, tq = drive(sim, xs, vs, ws)
    return nrm, f, tq, m_load - 1, sc


@pytest.mark.parametrize("kernel", KERNELS)
def test_d4_turning_contact_carries_its_force_into_each_new_plane_with_no_twist(kernel):
    """D4 alone (docs/model.md §3.2 step 2): while the normal of a loaded contact turns step by
    step (40 steps of 1.5 degrees about an axis at an angle to the stored force), with no new
    slip, the stored force S is carried into each new tangent plane by projection, its magnitude
    kept, with no twist about n. After every step, with S = N n - F_1 (the friction force on
    sphere 1 is -S) and N the normal force of the loaded contact:

    - S.n = 0: the force along n is N to 1e-9 of N (the new plane; the rounding of the overlap
      of the turned positions moves N by 1e-12), and S is the rest of F_1;
    - |S| is |S| before the turn to 1e-10 (magnitude kept);
    - no twist: the projection moves S_old along n only and the rescale keeps its direction, so
      S_new lies in the plane of S_old and n_new: (S_old x n_new).S_new = 0, to 1e-10 |S|^2
      (a turn of S_new by phi about n_new gives -sin(phi) |S|^2). The spheres spin about n at
      0.02 rad a step, so a twist by the mean spin about n (Luding's and LIGGGHTS' objective
      rotation, which D4 leaves out) would show as 0.02;
    - S equals the projection-and-rescale iterated in numpy from the last loaded S (1e-10), and
      both torques are R n x S.

    The existing test above turns a force that lies in the plane of the turn, with no spin: there
    a projection and a rigid rotation agree, and no twist can show. Seen to catch, each built
    into both pair kernels (the scalar law of fortran/contact_law.f90 and the fused kernel) on
    2026-12-24: S not carried into the new plane (S.n = 0 fails at the first turn); the
    projection without the rescale (|S| falls by 2.3e-5 a step); a twist of S about n by the
    mean spin times dt (the triple product is 0.02 |S|^2; the test above passes it)."""
    nrm, f, tq, last, sc = _turning_contact(kernel)
    f1 = f[:, 1]
    fn = f1[last] @ nrm[last]
    s_prev = fn * nrm[last] - f1[last]
    smag = np.linalg.norm(s_prev)
    assert 0.4 * sc.friction * fn < smag < sc.friction * fn, "setup: a loaded contact, not sliding"
    assert abs(s_prev[2]) > 0.3 * smag and abs(s_prev[1]) > 0.3 * smag, "setup: S at an angle to the turn"
    expect = s_prev.copy()
    for k in range(last + 1, len(nrm)):
        n = nrm[k]
        along = f1[k] @ n
        assert along == pytest.approx(fn, rel=1e-9, abs=0), f"step {k - last}: S must lie in the new tangent plane"
        s = along * n - f1[k]
        assert np.linalg.norm(s) == pytest.approx(smag, rel=1e-10), f"step {k - last}: |S| must be kept"
        twist = np.cross(s_prev, n) @ s / smag**2
        assert abs(twist) < 1e-10, f"step {k - last}: S turned about n by {twist:.3g} rad (no twist in D4)"
        assert s @ s_prev > 0
        p = expect - (expect @ n) * n
        expect = p * (np.linalg.norm(expect) / np.linalg.norm(p))
        np.testing.assert_allclose(s, expect, rtol=0, atol=1e-10 * smag, err_msg=f"step {k - last}")
        for i in range(2):
            np.testing.assert_allclose(tq[k, i], R * np.cross(n, s), rtol=0, atol=1e-10 * R * smag)
        s_prev = s
    # the turn is real: 60 degrees, S now far from where it was
    assert nrm[-1] @ nrm[last] == pytest.approx(0.5, abs=1e-9)


def random_cycles(rng, n_cycles, s_ref, n_steps):
    """Overlaps and slips of random cycles of N and slip, each on a new contact (the spheres
    separate between cycles, erasing the history). Each contact is loaded to 2 D and unloaded to
    delta_lo on the K2 line (N reversible between delta_0 and 2 D), then: slip forward s1, back s2
    (a turning point T* > 0), forward s3, then the cycle of D3: raise N by r, slip s4, lower N to
    where it was, slip back s4 (the slips drawn in units of s_ref). Returns the overlaps and the slip
    increments along y [m]."""
    e = 0.8
    d0 = 2 * D * (1 - e**2)
    overlap, slip = [], []
    for _ in range(n_cycles):
        s1, s2, s3, s4 = (rng.uniform(0.2, 0.9), rng.uniform(0.05, 0.4), rng.uniform(0.0, 0.2),
                          rng.uniform(0.05, 1.0))
        r = rng.uniform(1.1, 3.0)
        lo = d0 + (2 * D - d0) / r
        legs = [(np.linspace(-0.5 * D, 2 * D, 10), 0.0), ([lo], 0.0), (np.full(n_steps, lo), s1),
                (np.full(n_steps, lo), -s2), (np.full(n_steps, lo), s3), ([2 * D], 0.0),
                (np.full(n_steps, 2 * D), s4), ([lo], 0.0), (np.full(n_steps, lo), -s4)]
        for ov, length in legs:
            ov = np.asarray(ov, dtype=float)
            overlap.append(ov)
            slip.append(np.full(ov.size, length * s_ref / ov.size))
    return np.concatenate(overlap), np.concatenate(slip)


@pytest.mark.parametrize("kernel", KERNELS)
def test_spring_is_never_stiffer_than_kt0(kernel):
    """D3 amended, over 40 random contacts driven through cycles of N and slip (random_cycles):
    the base of Walton's power is clipped to 1, so the tangential force never changes by more
    than k_t0 |ds| in a step (without the clip it does as soon as a rising N has carried the scaled
    T* past T on its branch: k_t > k_t0), and without slip |T| never grows.

    Not asserted: that every closed cycle of N and slip returns no more work (sum S.ds) than it
    took. Walton's law with a constant k_t0 does not have that property, with or without
    the clip: from a new contact, raising N threefold, slipping a = 0.3 s* (s* = 3 mu N_lo/(2 k_t0)),
    lowering N and slipping back returns 1.7e-4 (mu N_lo)^2/k_t0 more than it took (measured with
    both kernels). To leading order in a, W = (k_t0^2 a^3/18) [2/(mu N_hi) - 1/(mu N_lo + T)]: the
    loading under the higher N softens more slowly than the Masing unloading under the lower N,
    and W < 0 once mu N_hi > 2 (mu N_lo + T)."""
    sc = scene()
    kt0 = sc.tangential_stiffness_ratio * sc.normal_stiffness
    assert sc.restitution == 0.8                        # random_cycles' K2 line
    s_ref = 1.5 * sc.friction * sc.normal_stiffness * D / kt0
    rng = np.random.default_rng(12)
    overlap, ds = random_cycles(rng, 40, s_ref, 80)
    slip = np.zeros((ds.size, 3))
    slip[:, 1] = ds
    f, _ = pair_path(kernel, sc, overlap, slip)
    _, t = tangential(f)
    mun = sc.friction * sc.normal_stiffness * D
    assert np.abs(t).max() > 0.5 * mun, "setup: the cycles load the spring"
    t_before = np.concatenate([[0.0], t[:-1]])
    sliding = ds != 0
    step = np.abs(t - t_before)
    assert np.all(step[sliding] <= kt0 * np.abs(ds[sliding]) * (1 + 1e-9) + 1e-12 * mun), "k_t > k_t0"
    # without slip (N changes, separations) |T| can only fall: the Coulomb limit, the erasure
    assert np.all(np.abs(t[~sliding]) <= np.abs(t_before[~sliding]) + 1e-12 * mun)
