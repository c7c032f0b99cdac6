"""Engine properties: the Verlet table, periodic images, the "compute only what is needed"
shortcuts, the MSD sums inside integ2, tapping kinematics, and the f2py surface."""

import math

import numpy as np
import pytest

import tapdem
from tapdem import _backend, _core

R = 0.01


def small_bed(walls="periodic", n=180, search=0.008, mu=0.1, mub=0.3, **kw):
    scene = tapdem.Scene(
        n_particles=n, box=(0.12, 0.5, 0.12), lateral_walls=walls, search_distance=search,
        friction=mu, wall_friction=mub, **kw,
    )
    return scene


def settled(scene, steps=6000):
    sim = tapdem.Simulation.on_lattice(scene)
    sim.step(steps)
    return sim


@pytest.mark.parametrize("walls,search", [("periodic", 0.008), ("solid-moving", 0.008), ("periodic", 0.001)])
def test_verlet_table_never_misses_a_contact(walls, search):
    """At every step of a pour and a tap, every contact (overlap > 0) is in the Verlet table or the
    wall lists, checked against an O(N^2) search."""
    scene = small_bed(walls=walls, search=search, gamma=6.0)
    sim = tapdem.Simulation.on_lattice(scene)
    seen_contacts = 0
    for _ in range(2500):  # falling and landing
        sim.step(1)
        missed, contacts = sim.check_neighbour_table()
        assert missed == 0
        seen_contacts += contacts
    sim.start_tap("vertical")
    n_tap = int(1.0 / (2 * scene.tap_frequency) / sim.dt) + 500
    for _ in range(n_tap):
        sim.step(1)
        missed, contacts = sim.check_neighbour_table()
        assert missed == 0
        seen_contacts += contacts
    assert seen_contacts > 10000
    assert sim.scalars()["table_rebuilds"] > 3


def test_table_skin_is_respected_at_rebuild():
    """Pairs in the table are exactly those with gap < search at the last rebuild: with a huge
    skin every pair of a small bed is listed."""
    scene = tapdem.Scene(n_particles=20, box=(0.12, 0.5, 0.12), search_distance=0.5, lateral_walls="solid")
    sim = tapdem.Simulation.on_lattice(scene)
    assert sim.scalars()["table_pairs"] == 20 * 19 / 2


def test_pair_across_periodic_boundary_feels_interior_force():
    """Minimum image: a pair straddling x = 0 gets the force of the same pair in the interior."""
    scene = tapdem.Scene(n_particles=2, gravity=(0, 0, 0))
    L = scene.box[0]
    overlap = 3e-5
    d = np.array([2 * R - overlap, 0.0, 0.0])
    interior = np.array([[0.12, 0.3, 0.12], [0.12, 0.3, 0.12] + d])
    across = np.array([[L - 0.004, 0.3, 0.12], [L - 0.004 + d[0] - L, 0.3, 0.12]])
    vel = np.array([[0.01, 0.002, -0.003], [-0.02, 0.0, 0.004]])
    spin = np.array([[1.0, -2.0, 0.5], [0.0, 3.0, 0.0]])
    results = []
    for pos in (interior, across):
        sim = tapdem.Simulation(scene, pos, vel, spin)
        f0 = sim.forces
        sim.step(30)
        rel = sim.unwrapped_positions[1] - sim.unwrapped_positions[0]
        rel[0] -= L * round(rel[0] / L)
        results.append((f0, sim.forces, sim.torques, sim.velocities, rel))
    for a, b in zip(*results):
        assert np.allclose(a, b, rtol=1e-8, atol=1e-12)
    assert np.linalg.norm(results[0][0][0]) == pytest.approx(scene.normal_stiffness * overlap, rel=1e-9)


def test_periodic_images_unwrap_positions():
    """A sphere crossing x = L comes back at x ~ 0 with image +1; unwrapped x keeps increasing."""
    scene = tapdem.Scene(n_particles=1, gravity=(0, 0, 0))
    L = scene.box[0]
    sim = tapdem.Simulation(scene, [[L - 0.001, 0.5, 0.005]], [[1.0, 0.0, -1.0]])
    sim.step(int(0.01 / sim.dt))
    t = sim.time
    assert sim.images[0, 0] == 1 and sim.images[0, 2] == -1
    assert sim.unwrapped_positions[0, 0] == pytest.approx(L - 0.001 + t, rel=1e-9)
    assert 0 <= sim.positions[0, 0] < L


def test_frictionless_shortcut_is_bit_identical():
    """mu = 0 everywhere: skipping the tangential law and rotation changes no bit of the trajectory."""
    scene = small_bed(mu=0.0, mub=0.0, n=120)
    runs = []
    for full in (False, True):
        sim = tapdem.Simulation.on_lattice(scene)
        sim._set_full_model(full)
        sim.step(3000)
        sim.start_tap("vertical")
        sim.step(2000)
        runs.append((sim.positions, sim.velocities))
        sim._set_full_model(False)
    assert np.array_equal(runs[0][0], runs[1][0])
    assert np.array_equal(runs[0][1], runs[1][1])


def test_periodic_walls_skip_wall_contacts_without_changing_the_physics():
    """A column far from the lateral walls moves bit for bit the same with periodic walls (no wall
    contacts evaluated) and with solid walls (wall contacts evaluated, none touching)."""
    base = dict(n_particles=27, box=(0.24, 0.5, 0.24))
    pos = np.array([[0.1 + 0.021 * i, 0.012 + 0.0205 * k, 0.1 + 0.021 * j]
                    for i in range(3) for j in range(3) for k in range(3)])
    pos += np.random.default_rng(3).uniform(-1e-4, 1e-4, pos.shape)
    out = []
    for walls in ("periodic", "solid"):
        sim = tapdem.Simulation(tapdem.Scene(lateral_walls=walls, **base), pos)
        sim.step(4000)
        sim.start_tap("vertical")
        sim.step(1500)
        out.append(sim.positions)
    assert np.array_equal(out[0], out[1])
    assert np.all(out[0][:, 0] > 0.05) and np.all(out[0][:, 0] < 0.19)


def test_msd_sums_are_exactly_the_thesis_definition_and_do_not_perturb():
    """Thesis Eq. 2.8: MSD_x = sum over steps of (1/N) sum_j (x_j(t_i) - x_j(t_i-1))^2, from the
    recorded per-step positions; switching the sums on leaves the trajectory bit-identical."""
    scene = small_bed(n=60, msd=True)
    sim = tapdem.Simulation.on_lattice(scene)
    prev = sim.unwrapped_positions
    hand = np.zeros(3)
    for _ in range(400):
        sim.step(1)
        now = sim.unwrapped_positions
        hand += np.mean((now - prev) ** 2, axis=0)
        prev = now
    assert sim.msd_steps == 400
    assert np.allclose(sim.msd_sums, hand, rtol=1e-9, atol=0)
    with_msd = sim.positions
    sim2 = tapdem.Simulation.on_lattice(scene.replace(msd=False))
    sim2.step(400)
    assert np.array_equal(sim2.positions, with_msd)
    assert np.all(sim2.msd_sums == 0) and sim2.msd_steps == 0


def test_vertical_tap_follows_the_half_sine():
    """D7: floor y = A sin(2 pi f t) for t <= 1/(2f), A = Gamma g/(2 pi f)^2, then back at 0."""
    scene = tapdem.Scene(n_particles=1, gamma=3.0)
    sim = tapdem.Simulation(scene, [[0.1, 0.5, 0.1]])
    sim.start_tap("vertical")
    t0, dt = sim.time, sim.dt
    A, w = scene.tap_amplitude, 2 * math.pi * scene.tap_frequency
    ys = []
    for _ in range(int(0.5 / scene.tap_frequency / dt) + 20):
        sim.step(1)
        s = sim.scalars()
        ys.append((s["time"] - t0, s["floor_y"], s["floor_x"], s["tap_in_progress"]))
    ys = np.array(ys)
    during = ys[:, 0] * w < math.pi
    assert np.allclose(ys[during, 1], A * np.sin(w * ys[during, 0]), rtol=1e-12, atol=1e-15)
    assert np.all(ys[~during, 1] == 0) and np.all(ys[~during, 3] == 0)
    assert np.all(ys[:, 2] == 0)
    assert A == pytest.approx(3 * 9.81 / w**2) and ys[during, 1].max() == pytest.approx(A, rel=1e-3)


def test_horizontal_tap_moves_solid_walls_with_the_floor():
    scene = tapdem.Scene(n_particles=1, lateral_walls="solid")
    sim = tapdem.Simulation(scene, [[0.1, 0.5, 0.1]])
    sim.start_tap("horizontal")
    sim.step(int(0.25 / scene.tap_frequency / sim.dt))
    s = sim.scalars()
    assert s["floor_x"] == pytest.approx(scene.tap_amplitude, rel=1e-3)
    assert s["wall_x"] == s["floor_x"] and s["floor_y"] == 0


def test_f2py_surface_is_float64():
    """docs/architecture.md, "Build and f2py facts" 1: every real of the f2py surface is a C double, not a float."""
    doc = _core.tapdem_api.api_get_state.__doc__
    assert "array('d')" in doc and "array('f')" not in doc
    x = 0.123456789012345678
    scene = tapdem.Scene(restitution=x)
    assert _backend.get_real(scene._token, "elast") == x  # survives only in double precision
    sim = tapdem.Simulation(scene.replace(n_particles=1), [[0.1, 0.3 + 1e-13, 0.1]])
    assert sim.positions.dtype == np.float64
    assert sim.positions[0, 1] == 0.3 + 1e-13
    for name in ("api_setup", "api_tangential_path", "api_get_forces", "api_scalars"):
        assert "'f'" not in getattr(_core.tapdem_api, name).__doc__


def test_errors_are_exceptions_not_process_exits():
    scene = tapdem.Scene(n_particles=1)
    with pytest.raises(tapdem.InputError, match="below the floor"):
        tapdem.Simulation(scene, [[0.1, -0.01, 0.1]])
    with pytest.raises(tapdem.InputError, match="radius"):
        tapdem.Simulation(scene, [[0.1, 0.1, 0.1]], radii=[-1.0])
    with pytest.raises(tapdem.InputError, match="shape"):
        tapdem.Simulation(scene, [[0.1, 0.1]])
    with pytest.raises(tapdem.InputError, match="outside the solid walls"):
        tapdem.Simulation(scene.replace(lateral_walls="solid"), [[0.5, 0.1, 0.1]])
    a = tapdem.Simulation(scene, [[0.1, 0.1, 0.1]])
    b = tapdem.Simulation(scene, [[0.1, 0.1, 0.1]])
    with pytest.raises(tapdem.StateError):
        a.step(1)
    b.start_tap("vertical")
    with pytest.raises(tapdem.StateError, match="already in progress"):
        b.start_tap("vertical")
    with pytest.raises(tapdem.InputError):
        b.step(-1)


def test_contact_histories_survive_table_rebuilds():
    """Two skins give different rebuild schedules; with histories carried over correctly (and pairs
    summed in canonical order) the trajectories of a frictional bed are bit-identical."""
    runs = []
    for search in (0.008, 0.0015):
        scene = small_bed(n=60, search=search, gamma=3.0)
        sim = tapdem.Simulation.on_lattice(scene)
        sim.step(120000)  # the lattice collapses and settles within 0.8 s
        s = sim.scalars()
        # a settled bed with lasting frictional contacts: more pair contacts than spheres (119 measured,
        # the same for both skins; 60 leaves room for a changed trajectory without losing the point)
        assert s["particle_contacts"] > 60
        sim.start_tap("vertical")
        sim.step(6000)
        s = sim.scalars()
        runs.append((sim.positions, sim.angular_velocities, s["table_rebuilds"]))
    assert runs[0][2] != runs[1][2]
    assert np.array_equal(runs[0][0], runs[1][0])
    assert np.array_equal(runs[0][1], runs[1][1])
