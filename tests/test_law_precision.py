"""The pair laws in single precision (``law_precision = 'single'``, docs/model.md §10.2) against the
default double precision: a clear error for a bad value, the namelist text of a default scene
unchanged, and the same physics to stated tolerances -- one force evaluation of a tapped bed, a
binary collision's restitution, a sphere sliding on a sphere until it rolls, a contact loaded by
slips below float32's resolution (at rest and carried at 2 m/s), and a pair turning with its
tangential force. The energy of
frictionless elastic spheres is checked in both precisions by test_contact_law.py, and the default
path itself bit for bit by test_reference.py.
"""

import math

import numpy as np
import pytest

import tapdem
from tapdem import _backend

import contact_scenes

R = 0.01


def test_a_bad_precision_is_refused_naming_the_parameter():
    with pytest.raises(tapdem.InputError, match=r"law_precision \(lawprec\): must be one of 'double', 'single', got 'half'"):
        tapdem.Scene(law_precision="half")


def test_the_knob_is_written_only_when_single():
    """A default scene's namelist text has no lawprec record (the stored runs compare that text);
    a single-precision scene writes one and reads back."""
    assert "lawprec" not in tapdem.Scene().to_namelist_text()
    text = tapdem.Scene(law_precision="single").to_namelist_text()
    assert "&var lawprec = 'single' /" in text
    assert tapdem.Scene.from_namelist_text(text).law_precision == "single"


def test_single_cube_root_is_within_two_ulp_of_float32():
    """cbrt_array_single against the correctly rounded cube root of the float32 argument, over
    the bases the law takes ((0, 1], D3) and beyond."""
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(0.0, 1.0, 20000), 10.0 ** rng.uniform(-37, 38, 20000), [1.0, 8.0, 0.125]])
    x = x[x >= 2.0**-126].astype(np.float32).astype(np.float64)
    exact = np.cbrt(x.astype(np.longdouble)).astype(np.float32)
    got = _backend.cbrt_single(x).astype(np.float32)
    ulp = np.spacing(exact)
    assert np.max(np.abs(got.astype(np.float64) - exact.astype(np.float64)) / ulp) <= 2.0
    np.testing.assert_array_equal(got[-3:], np.array([1.0, 2.0, 0.5], dtype=np.float32))


def _forces_after_a_step(scene, arrays, meta):
    sim = tapdem.Simulation.restore(scene, arrays, meta, allow=("law_precision",))   # the same state, either law
    sim.step(1)
    out = (sim.forces.copy(), sim.torques.copy())
    sim.close()
    return out


def test_one_force_evaluation_of_a_tapped_bed_agrees_with_double():
    """From the same state of a bed just struck by the floor (many contacts loading, unloading,
    sliding and sticking), one step's forces and torques of the single-precision laws are those of
    the double ones to 2e-6 of the largest (float32 rounds to 6e-8; the errors seen are about
    2.5e-7), and are not the same numbers (the knob is in effect)."""
    base = dict(n_particles=180, box=(0.12, 0.5, 0.12), friction=0.1, wall_friction=0.3)
    double = tapdem.Scene(**base)
    single = tapdem.Scene(**base, law_precision="single")
    sim = tapdem.Simulation.on_lattice(double)
    sim.step(80000)
    sim.start_tap("vertical")
    sim.step(150)
    arrays, meta = sim.checkpoint()
    sim.close()
    fd, td = _forces_after_a_step(double, arrays, meta)
    fs, ts = _forces_after_a_step(single, arrays, meta)
    assert np.count_nonzero(np.abs(td).max(axis=1) > 0) > 100, "setup: many contacts with friction"
    np.testing.assert_allclose(fs, fd, rtol=0, atol=2e-6 * np.abs(fd).max())
    np.testing.assert_allclose(ts, td, rtol=0, atol=2e-6 * np.abs(td).max())
    assert not np.array_equal(fs, fd), "the single-precision laws should not give the double's bits"


@pytest.mark.parametrize("restitution", [0.5, 0.9])
def test_binary_collision_restitution_agrees_with_double(restitution):
    """A head-on collision of two spheres (latching spring, docs/model.md §2): the relative
    velocity after is e times that before, in both precisions, and the two agree to 1e-6."""
    out = {}
    for prec in ("double", "single"):
        scene = tapdem.Scene(gravity=(0.0, 0.0, 0.0), friction=0.0, wall_friction=0.0, n_particles=2,
                             restitution=restitution, law_precision=prec)
        m, k1 = scene.mass(), scene.normal_stiffness
        v0 = 0.3
        pos = np.array([[0.10, 0.5, 0.12], [0.10 + 2 * R + 1e-7, 0.5, 0.12]])
        sim = tapdem.Simulation(scene, pos, [[v0 / 2, 0, 0], [-v0 / 2, 0, 0]])
        sim.step(int(3 * math.pi * math.sqrt(m / 2 / k1) / restitution / scene.dt))
        assert sim.scalars()["particle_contacts"] == 0, "setup: the spheres have separated"
        v = sim.velocities
        out[prec] = (v[1, 0] - v[0, 0]) / v0
        sim.close()
    assert out["double"] == pytest.approx(restitution, abs=3e-3)
    assert out["single"] == pytest.approx(out["double"], abs=1e-6)


def _slide_on_a_big_sphere(prec, v0=0.2):
    """A sphere launched sliding along x over the top of a sphere ten times its radius (a thousand
    times its mass) resting on the floor; returns t, v_x, spin_z, the slip of its contact point
    (v_x + R w_z, nearly along x near the top) every 20 steps, and the rolling time 2 v0/(7 mu g)."""
    big = 10 * R
    scene = tapdem.Scene(n_particles=1, radius=R, extra_groups=((1, big),), lateral_walls="solid",
                         box=(0.45, 0.5, 0.45), law_precision=prec)
    m, g, mu = scene.mass(), 9.81, scene.friction
    yb = big - m * (big / R) ** 3 * g / scene.wall_normal_stiffness      # the big sphere's static overlap
    dx = -0.005                                                          # 5 mm before the top
    y = yb + math.sqrt((big + R - m * g / scene.normal_stiffness) ** 2 - dx**2)
    sim = tapdem.Simulation(scene, [[0.225 + dx, y, 0.225], [0.225, yb, 0.225]], [[v0, 0, 0], [0, 0, 0]])
    t_roll = 2 * v0 / (7 * mu * g)
    rows = []
    while sim.time < 1.6 * t_roll:
        sim.step(20)
        v, w = sim.velocities[0], sim.angular_velocities[0]
        rows.append((sim.time, v[0], w[2], v[0] + w[2] * R))
    sim.close()
    return np.array(rows).T, t_roll


def test_sliding_on_a_sphere_to_rolling_agrees_with_double():
    """Friction on the pair contact (Walton's law, docs/model.md §3.2) brings the slip to zero at
    about 2 v0/(7 mu g), as on a flat floor (the top of the big sphere is nearly flat over the
    1 cm travelled). The single-precision run follows the double one over its 13,000 steps of
    sliding and rolling: velocity and slip to 1e-6 v0, spin to 1e-6 of its largest value."""
    v0 = 0.2
    (t, vx, wz, slip), t_roll = _slide_on_a_big_sphere("double", v0)
    (ts, vxs, wzs, slips), _ = _slide_on_a_big_sphere("single", v0)
    np.testing.assert_array_equal(t, ts)
    k = np.flatnonzero(slip < 0.01 * v0)[0]
    assert t[k] == pytest.approx(t_roll, rel=3e-2)
    assert np.abs(slip[t > 1.2 * t_roll]).max() < 0.01 * v0, "rolling after"
    assert np.abs(vxs - vx).max() < 1e-6 * v0
    assert np.abs(slips - slip).max() < 1e-6 * v0
    assert np.abs(wzs - wz).max() < 1e-6 * np.abs(wz).max()




@pytest.mark.parametrize("frame", [0.0, 2.0])
def test_a_contact_at_rest_still_loads_under_tiny_slips(frame):
    """A pair pressed at a fixed overlap and loaded along y to 0.3 of the slip to full sliding
    (prescribed path, docs/model.md §3.1), then slipping by 1e-15 m per step for 10^4 steps, at
    rest or with both spheres moving at 2 m/s along the slip (a bed carried by a tap: the slip
    rate 1.5e-10 m/s is then 7e-11 of their velocities, and only their difference counts):
    each step adds about 1e-9 of |T|, below float32's resolution of |T| itself (6e-8). The
    tangential force still grows by k_t ds, k_t = k_t0 (1 - T/(mu N))^(1/3) on first loading
    (1.6e-6 N, 9.4e-6 of |T|): in double to 1 %, in single as in double to 5 % (the forces leave
    the kernel as float32, whose ulp at |T| = 0.17 N is 1 % of that growth)."""
    growth, expected = {}, {}
    for prec in ("double", "single"):
        sc = contact_scenes.scene(law_precision=prec)
        delta, n_load, n_creep = 1e-5, 100, 10000
        overlap = np.full(n_load + n_creep, delta)
        overlap[:20] = np.linspace(delta / 20, delta, 20)
        s_star = 1.5 * sc.friction * sc.normal_stiffness * delta / (sc.tangential_stiffness_ratio * sc.normal_stiffness)
        slip = np.zeros((n_load + n_creep, 3))
        slip[20:n_load, 1] = 0.3 * s_star / (n_load - 20)
        slip[n_load:, 1] = 1e-15
        f, _ = contact_scenes.pair_path("fused", sc, overlap, slip, frame=(0.0, frame, 0.0))
        t = -f[:, 1, 1]                      # the tangential force on sphere 1, against its slip
        assert 0.15 < t[n_load - 1] < 0.2, "setup: loaded to about 0.3 s* (|T| = 0.174 N)"
        growth[prec] = t[-1] - t[n_load - 1]
        mu_n, kt0 = sc.friction * sc.normal_stiffness * delta, sc.tangential_stiffness_ratio * sc.normal_stiffness
        expected[prec] = kt0 * (1 - t[n_load - 1] / mu_n) ** (1 / 3) * n_creep * 1e-15
    assert growth["double"] == pytest.approx(expected["double"], rel=0.01)
    assert growth["single"] == pytest.approx(growth["double"], rel=0.05)


def test_a_turning_pair_keeps_its_tangential_force():
    """A pair loaded tangentially along y at a fixed overlap, then turned rigidly through 90 degrees
    in the x-y plane in 1000 steps without slip: the magnitude-preserving projection (docs/model.md
    §3.2 step 2, D4) keeps |T| and turns T into the new tangent plane: double to 1e-12, single to
    5e-6 (the float32 ulp of the 2.8 N normal force is 1.4e-6 of |T| = 0.17 N; a turn that did not
    restore |T| would take 1.2e-6 of it at each of the 1000 steps, 1.2e-3 in all)."""
    delta, n_load, n_turn = 1e-5, 100, 1000
    for prec, tol in (("double", 1e-12), ("single", 5e-6)):
        sc = contact_scenes.scene(law_precision=prec)
        sim = contact_scenes.pair_sim("fused", sc)
        theta = np.concatenate([np.zeros(n_load), np.linspace(0.0, np.pi / 2, n_turn + 1)[1:]])
        n = np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], axis=1)
        xs = np.zeros((theta.size, 2, 3))
        xs[:, 0] = contact_scenes.C0
        xs[:, 1] = contact_scenes.C0 + (2 * R - delta) * n
        vs = np.zeros_like(xs)
        vs[20:n_load, 1, 1] = 1.2e-8 / sim.dt          # 0.3 s* of slip along y: T = 0.41 mu N
        f, _ = contact_scenes.drive(sim, xs, vs)
        sim.close()
        f1 = f[:, 1]
        t = f1 - np.sum(f1 * n, axis=1)[:, None] * n   # the tangential part on sphere 1
        mag = np.linalg.norm(t, axis=1)
        assert 0.05 < mag[n_load - 1] < 0.4, "setup: a loaded, sticking contact"
        np.testing.assert_allclose(mag[n_load:], mag[n_load - 1], rtol=tol)
        assert np.abs(np.sum(t[-1] * [1.0, 0.0, 0.0])) > 0.99 * mag[-1], "T turned with the pair (to along x)"
