"""The experiment protocol in the core: the seeded pour, the tap cycle with fixed or at-rest
relaxation, the per-tap record, mid-tap checkpoints, and the fault checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import tapdem
from tapdem import _backend
from tapdem.analysis import bulk_packing
from tapdem.simulation import RelaxPolicy

from conftest import poured_bed, small_scene

SCENE = small_scene(msd=True, relaxation_time=0.2)
D = 0.02


@pytest.fixture(scope="module")
def poured():
    """A poured and settled 144-sphere bed: (pour record, checkpoint arrays, metadata)."""
    return poured_bed(SCENE, 11)


def restored(poured) -> tapdem.Simulation:
    _, arrays, meta = poured
    return tapdem.Simulation.restore(SCENE, arrays, meta)


def same_record(a, b) -> bool:
    da, db = dataclasses.asdict(a), dataclasses.asdict(b)
    da.pop("wall_seconds"), db.pop("wall_seconds")
    return all((x == y) or (np.isnan(x) and np.isnan(y)) for x, y in zip(da.values(), db.values()))


# ----------------------------------------------------------------------------- pour


def test_pour_column_is_random_non_overlapping_and_seeded():
    x, v, r = _backend.pour(SCENE._token, SCENE.total_particles, 7)
    x2, v2, _ = _backend.pour(SCENE._token, SCENE.total_particles, 7)
    x3, _, _ = _backend.pour(SCENE._token, SCENE.total_particles, 8)
    assert np.array_equal(x, x2) and np.array_equal(v, v2)
    assert not np.array_equal(x, x3)
    # no two spheres overlap (minimum image in the periodic x and z)
    d = x[:, None, :] - x[None, :, :]
    for k in (0, 2):
        d[..., k] -= SCENE.box[k] * np.round(d[..., k] / SCENE.box[k])
    dist = np.sqrt((d * d).sum(-1)) + np.eye(len(x)) * 1.0
    assert dist.min() >= 2 * 0.01
    # inside the box, above the floor; the column holds the spheres at solids fraction 0.30
    assert np.all(x[:, 1] >= r) and np.all((x[:, [0, 2]] >= 0) & (x[:, [0, 2]] < 0.12))
    column = (144 * np.pi * D**3 / 6) / (0.30 * 0.12 * 0.12) + D
    assert x[:, 1].max() <= column and x[:, 1].max() > 0.8 * column
    # small random velocities: components within +-0.1 sqrt(g d)
    assert np.abs(v).max() <= 0.1 * np.sqrt(9.81 * D) and np.abs(v).max() > 0.05 * np.sqrt(9.81 * D)


def test_same_seed_same_bed_bit_for_bit():
    beds = []
    for seed in (3, 3, 4):
        sim = tapdem.Simulation(SCENE)
        sim.pour(seed=seed, max_time=0.05)
        beds.append(sim.positions)
    assert np.array_equal(beds[0], beds[1])
    assert not np.array_equal(beds[0], beds[2])


def test_pour_settles_to_rest(poured):
    rec, _, _ = poured
    assert rec.at_rest and 0.2 < rec.time < SCENE.settle_time
    assert 0.55 < rec.solids_fraction < 0.64
    sim = restored(poured)
    assert sim.positions[:, 1].min() > 0.0099  # resting on the floor, not through it
    assert sim.scalars()["max_overlap"] < 1e-3 * D


def test_a_pour_that_cannot_fit_names_ycell():
    with pytest.raises(tapdem.InputError, match=r"pour: 144 spheres need a column 0\.1596 m high at solids "
                                                r"fraction 0\.300, but box\[1\] \(ycell\) is 0\.1000 m"):
        tapdem.Simulation(SCENE.replace(box=(0.12, 0.1, 0.12))).pour()


# ----------------------------------------------------------------------------- taps


def test_chunking_never_changes_a_tap(poured):
    a = restored(poured)
    ra = a.tap()
    pa = a.unwrapped_positions
    b = restored(poured)
    b.begin_tap()
    while not b.advance(997):
        pass
    rb = b.finish()
    assert np.array_equal(pa, b.unwrapped_positions) and same_record(ra, rb)


def test_mid_tap_checkpoint_resumes_bit_for_bit(poured):
    a = restored(poured)
    a.begin_tap(gamma=4.0)
    a.advance(3001)                            # during the floor's motion (3300 steps)
    arrays, meta = a.checkpoint()
    ra = a.finish() if a.advance(10**7) else None
    pa = a.unwrapped_positions
    b = tapdem.Simulation.restore(SCENE, arrays, meta)
    assert b.advance(10**7)
    rb = b.finish()
    assert np.array_equal(pa, b.unwrapped_positions) and same_record(ra, rb)


def test_the_rest_region_is_part_of_a_mid_tap_checkpoint(poured):
    a = restored(poured)
    a.begin_tap(gamma=4.0, relax=RelaxPolicy(mode="rest", rest_region=0.8))
    a.advance(3001)
    arrays, _ = a.checkpoint()
    assert arrays["core/real_scalars"][28] == 0.8             # slot 29 (fortran/checkpoint.f90)
    arrays["core/real_scalars"][28] = 0.0                     # a checkpoint written before the slot existed
    b = tapdem.Simulation.restore(SCENE, arrays, a.checkpoint()[1])
    assert b.checkpoint()[0]["core/real_scalars"][28] == 1.0  # reads as every sphere


def test_fixed_relaxation_lasts_tpour(poured):
    sim = restored(poured)
    rec = sim.tap(relax=tapdem.THESIS_RELAX)
    dt = sim.dt
    assert rec.relax_time == pytest.approx(SCENE.relaxation_time, abs=dt) and rec.at_rest == 0
    assert rec.steps == rec.relax_steps + int(np.ceil(1 / (2 * SCENE.tap_frequency) / dt))
    assert rec.tap == 1 and sim.tap_count == 1 and rec.time == pytest.approx(sim.time)


def test_relaxation_until_rest_stops_early_and_the_bed_is_really_at_rest(poured):
    sim = restored(poured)
    policy = RelaxPolicy(mode="rest", rest_region=1.0)
    rec = sim.tap(relax=policy, relax_time=1.0)
    assert rec.at_rest == 1 and rec.relax_time < 1.0
    assert 0 < rec.rest_ke < policy.rest_ke            # never exactly zero (docs/model.md §2)
    assert rec.max_speed < policy.rest_speed * np.sqrt(9.81 * D)
    # "at rest" means the packing no longer changes: in 0.3 s more nu changes by < 1e-5 and no
    # sphere held by 3 or more contacts moves by 1e-4 d (measured: 2e-5 d). A sphere with fewer is
    # not locked in: alone on the floor (1 contact) or in the groove between two spheres (2) it
    # keeps rolling at ~1 mm/s, since the model has no rolling resistance (measured with seed 11:
    # 4 such spheres, the farthest 0.04 d in 0.3 s). They are left out explicitly, few and slow.
    before = sim.unwrapped_positions
    held = contacts_per_sphere(sim.positions, sim.radii) >= 3
    sim.step(int(0.3 / sim.dt))
    after = sim.unwrapped_positions
    moved = np.linalg.norm(after - before, axis=1)
    assert np.sum(~held) <= 8
    assert moved[held].max() < 1e-4 * D and np.quantile(moved, 0.95) < 1e-4 * D
    assert moved.max() < 0.2 * D
    nu_after = bulk_packing(after, sim.radii, SCENE.box).solids_fraction
    assert nu_after == pytest.approx(rec.solids_fraction, abs=1e-5)


def kicked_state_measure(poured, which: str, region: float) -> float:
    """The poured bed with one sphere given 0.3 m/s sideways, relaxed for one check interval with
    the rest measures over the lowest `region` of the fill height: the largest speed measured,
    / sqrt(g d). `which`: "surface", a sphere in the top fifth below the highest one; "top", the
    sphere whose top sets the fill height."""
    _, arrays, meta = poured
    x, r = arrays["core/positions"], arrays["core/radii"]
    tops = x[1] + r
    top = int(np.argmax(tops))
    surface = [i for i in np.argsort(-x[1]) if i != top and x[1, i] > 0.8 * tops.max() + 0.1 * r[i]]
    assert surface, "the poured bed has spheres in its top fifth"
    arrays = {k: v.copy() for k, v in arrays.items()}
    arrays["core/half_step_velocities"][0, surface[0] if which == "surface" else top] = 0.3
    sim = tapdem.Simulation.restore(SCENE, arrays, meta)
    _backend.begin_pour(1, 0.5, 0.01, 1e-6, 0.05, 3, region, 0.2)    # settle until at rest
    _backend.cycle_advance(int(round(0.01 / sim.dt)))                            # the first check
    return _backend.cycle_state()["rest_speed"]


def test_rest_region_leaves_out_the_surface_but_not_the_sphere_setting_the_fill_height(poured):
    # a sphere moving near the free surface: every sphere's measure sees it (0.3 m/s = 0.68 sqrt(g d),
    # less what it lost in collisions), the bulk region's only what it passed on to the spheres below
    whole = kicked_state_measure(poured, "surface", 1.0)
    bulk = kicked_state_measure(poured, "surface", 0.8)
    assert whole > 0.3 and bulk < whole / 5
    # the sphere whose top sets the fill height sets where nu is measured: it always counts
    assert kicked_state_measure(poured, "top", 0.8) == kicked_state_measure(poured, "top", 1.0) > 0.3


def test_tap_record_matches_the_state(poured):
    sim = restored(poured)
    start = sim.unwrapped_positions
    rec = sim.tap(relax_time=0.5)              # 0.2 s can leave this small bed still bouncing
    end = sim.unwrapped_positions
    d = end - start
    assert [rec.sq_disp_x, rec.sq_disp_y, rec.sq_disp_z] == pytest.approx(np.mean(d * d, axis=0), rel=1e-12)
    assert [rec.drift_x, rec.drift_y, rec.drift_z] == pytest.approx(np.mean(d, axis=0), rel=1e-12, abs=1e-18)
    assert [rec.msd_x, rec.msd_y, rec.msd_z] == pytest.approx(sim.msd_sums, rel=1e-12)
    assert rec.msd_total == pytest.approx(np.linalg.norm(sim.msd_sums))
    # the thesis MSD (sum of squared per-step displacements) is at most the squared path length;
    # during a vertical tap the y component dominates
    assert rec.msd_y > 5 * max(rec.msd_x, rec.msd_z)
    assert rec.fill_height == pytest.approx(np.max(end[:, 1] + sim.radii), rel=1e-15)
    assert rec.coordination == contacts_per_sphere(sim.positions, sim.radii).mean()
    assert 3.0 < rec.coordination < 8.0
    assert 0 < rec.max_overlap < 0.05 and rec.table_rebuilds > 0


def contacts_per_sphere(pos, radii, box=SCENE.box) -> np.ndarray:
    """Contacts of each sphere counted from the positions alone: the spheres it overlaps (nearest
    periodic image in x and z) and the floor y = 0 (the bed at rest after a tap)."""
    d = pos[:, None, :] - pos[None, :, :]
    for k in (0, 2):
        d[..., k] -= box[k] * np.round(d[..., k] / box[k])
    overlap = radii[:, None] + radii[None, :] - np.sqrt((d * d).sum(-1))
    np.fill_diagonal(overlap, -1.0)
    return (overlap > 0).sum(axis=1) + (pos[:, 1] < radii)


def slab_volume_by_quadrature(y, r, top) -> float:
    """Volume of a sphere of centre height y and radius r between the floor and the plane y = top,
    as the integral of its cross-sections pi (r^2 - (s - y)^2) (scipy's adaptive quadrature)."""
    from scipy.integrate import quad

    lo, hi = max(0.0, y - r), min(top, y + r)
    return quad(lambda s: np.pi * (r * r - (s - y) ** 2), lo, hi, epsabs=0, epsrel=1e-13)[0] if hi > lo else 0.0


def test_tap_record_fields_equal_an_independent_computation(poured):
    """Each field of the record against its definition, computed here from the state: the thesis MSD
    (Eq. 2.8) from the positions of every step, the coordination from the overlaps, the kinetic
    energy from the velocities and spins, the bulk solids fraction (D9) by quadrature."""
    sim = restored(poured)
    sim.begin_tap(gamma=0.8, relax_time=0.05)                  # below 1 g: the bed rides the floor
    path = [sim.unwrapped_positions]
    while not sim.advance(1):
        path.append(sim.unwrapped_positions)
    path.append(sim.unwrapped_positions)
    rec = sim.finish()
    steps = np.diff(np.array(path), axis=0)                     # per-step displacements (steps, N, 3)
    assert len(steps) == rec.steps
    msd = np.sum(np.mean(steps**2, axis=1), axis=0)             # running sum of the mean squared step
    np.testing.assert_allclose([rec.msd_x, rec.msd_y, rec.msd_z], msd, rtol=1e-9)
    assert msd[1] > 5 * max(msd[0], msd[2])                     # a vertical tap
    # coordination: both partners of a pair count it, the floor counts once
    pos, radii = sim.positions, sim.radii
    assert rec.coordination == contacts_per_sphere(pos, radii).mean() > 3.0
    # kinetic energy, translational + rotational, I = 2/5 m R^2
    m = SCENE.density * 4 / 3 * np.pi * radii**3
    v, w = sim.velocities, sim.angular_velocities
    translational = 0.5 * np.sum(m * np.sum(v * v, axis=1))
    rotational = 0.5 * np.sum(0.4 * m * radii**2 * np.sum(w * w, axis=1))
    assert rotational > 1e-3 * translational                    # the spins matter at this precision
    assert rec.kinetic_energy == pytest.approx(translational + rotational, rel=1e-12)
    # bulk solids fraction: the sphere volume in the lowest 80 % of the fill height over the box's
    unwrapped = path[-1]
    top = 0.8 * np.max(unwrapped[:, 1] + radii)
    volume = sum(slab_volume_by_quadrature(y, r, top) for y, r in zip(unwrapped[:, 1], radii))
    cut = np.sum(np.abs(unwrapped[:, 1] - top) < radii)
    assert cut > 5                                               # spheres cut by the plane are there
    assert rec.solids_fraction == pytest.approx(volume / (SCENE.box[0] * SCENE.box[2] * top), rel=1e-12)


def test_alternating_taps_and_bulk_movement_window(poured):
    _, arrays, meta = poured
    sim = tapdem.Simulation.restore(SCENE.replace(tap_direction="alternating"), arrays, dict(meta, bulk_window=2))
    hist = [sim.unwrapped_positions]
    recs = []
    for _ in range(3):
        recs.append(sim.tap(relax_time=0.05))
        hist.append(sim.unwrapped_positions)
    assert [r.direction for r in recs] == [1, 2, 1]
    assert np.isnan(recs[0].bulk_movement)
    expected = np.mean(np.linalg.norm(hist[3] - hist[1], axis=1)) / 2
    assert recs[2].bulk_movement == pytest.approx(expected, rel=1e-12)


# ----------------------------------------------------------------------------- faults


def test_a_sphere_leaving_the_box_stops_the_tap_naming_tap_step_and_particle():
    lattice = tapdem.Simulation.on_lattice(SCENE)
    pos = lattice.positions
    vel = np.zeros_like(pos)
    vel[143, 1] = 40.0                         # the top sphere at 40 m/s upwards: out through ycell = 0.4 m
    sim = tapdem.Simulation(SCENE, pos, velocities=vel)
    sim.begin_tap()
    with pytest.raises(tapdem.NumericalError,
                       match=r"numerical blow-up in tap 1, step \d+ of the tap \(step \d+, t = .* s\): "
                             r"particle 143 left the box through the top"):
        sim.advance(10**6)


def test_an_overlap_beyond_the_limit_is_a_fault():
    # a head-on impact at 2 x 40 m/s: the overlap reaches about 0.5 R, far beyond the limit
    # (a start state that overlaps already is refused at set-up, test_simulation.py)
    pos = np.array([[0.06, 0.0105, 0.06], [0.06, 0.0105, 0.06 + 0.0201]])
    vel = np.array([[0.0, 0.0, 40.0], [0.0, 0.0, -40.0]])
    sim = tapdem.Simulation(SCENE.replace(n_particles=2), pos, velocities=vel)
    sim.begin_tap(relax=RelaxPolicy(overlap_limit=0.2, check_interval=1e-9))   # a check every step
    with pytest.raises(tapdem.NumericalError, match=r"tap 1, step \d+ of the tap .*: particles 0 and 1 overlap "
                                                    r"by 0\.\d+ of the smaller radius \(limit 0\.200\)"):
        sim.advance(10**6)


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("kwargs, message", [
    (dict(mode="slow"), "relax: must be 'fixed' or 'rest'"),
    (dict(rest_ke=0.0), "rest_ke: must be a finite number > 0"),
    (dict(rest_speed=float("nan")), "rest_speed: must be a finite number > 0"),
    (dict(check_interval=-1.0), "check_interval: must be a finite number > 0"),
    (dict(rest_checks=0), "rest_checks: must be an integer >= 1"),
    (dict(overlap_limit=2.0), r"overlap_limit: must be in \(0, 1\]"),
    (dict(rest_region=0.0), r"rest_region: must be in \(0, 1\] \(fraction of the fill height"),
    (dict(rest_region=1.5), r"rest_region: must be in \(0, 1\]"),
    (dict(rest_region=True), r"rest_region: must be in \(0, 1\]"),
])
def test_bad_relax_policy(kwargs, message):
    with pytest.raises(tapdem.InputError, match=message):
        RelaxPolicy(**kwargs)


def test_bad_tap_arguments_and_order(poured):
    sim = restored(poured)
    with pytest.raises(tapdem.InputError, match="direction: must be 'vertical', 'horizontal' or 'alternating'"):
        sim.begin_tap(direction="sideways")
    with pytest.raises(tapdem.InputError, match="gamma: must be a finite number >= 0"):
        sim.begin_tap(gamma=-1.0)
    with pytest.raises(tapdem.InputError, match="relax_time: must be >= 0 s"):
        sim.begin_tap(relax_time=float("inf"))
    with pytest.raises(tapdem.StateError, match="no tap or pour is in progress"):
        sim.advance(10)
    sim.begin_tap()
    with pytest.raises(tapdem.StateError, match="a tap or pour is in progress"):
        sim.begin_tap()
    with pytest.raises(tapdem.StateError, match="no finished tap or pour"):
        sim.finish()
    with pytest.raises(tapdem.InputError, match="max_steps: must be an integer >= 1"):
        sim.advance(0)


def test_a_simulation_without_a_bed_says_so():
    sim = tapdem.Simulation(SCENE)
    with pytest.raises(tapdem.StateError, match=r"no bed yet: call pour\(\)"):
        sim.positions
    with pytest.raises(tapdem.InputError, match="seed: must be a 32-bit integer"):
        sim.pour(seed="x")
    with pytest.raises(tapdem.InputError, match="velocities, spins or radii given without positions"):
        tapdem.Simulation(SCENE, velocities=np.zeros((144, 3)))


def test_core_and_python_bulk_solids_fraction_agree(poured):
    sim = restored(poured)
    nu, h = _backend.bulk_solids_fraction(0.8)
    bp = bulk_packing(sim.unwrapped_positions, sim.radii, SCENE.box)
    assert nu == pytest.approx(bp.solids_fraction, rel=1e-13) and h == pytest.approx(bp.fill_height, rel=1e-14)


@pytest.mark.parametrize("lx,lz", [(0.12, 0.12), (0.07, 0.13)])
def test_single_sliced_sphere_core_and_python(lx, lz):
    """One sphere resting on the floor: H = 2R, the plane at 0.8 H = 1.6 R cuts it; nu is the cap
    of height 1.6 R, pi h^2 (3R - h)/3, over the box volume below the plane, Lx Lz h (D9), in a
    square box and in one with Lx != Lz. The second was seen to catch the core's box volume taken
    as Lx Lx h (tapdem-sim's nu; no other test saw it) and Python's."""
    r = 0.01
    scene = SCENE.replace(n_particles=1, box=(lx, SCENE.box[1], lz))
    sim = tapdem.Simulation(scene, np.array([[0.05, r, 0.06]]))
    h = 1.6 * r
    expected = np.pi * h * h * (3 * r - h) / 3 / (lx * lz * h)
    nu, height = _backend.bulk_solids_fraction(0.8)
    assert height == pytest.approx(2 * r, rel=1e-15) and nu == pytest.approx(expected, rel=1e-13)
    assert bulk_packing(sim.positions, sim.radii, scene.box).solids_fraction == pytest.approx(expected, rel=1e-13)


def test_a_tap_that_could_pass_tmax_is_refused():
    """The driver's tmax rule (fortran/driver.f90) for Python as for tapdem-sim: a tap whose motion
    and relaxation bound would end after max_time is refused with a StateError naming tmax, the
    state untouched; a shorter relaxation that fits taps. Alternating taps go vertical, horizontal,
    vertical. Seen to fail with the rule's comparison reversed."""
    scene = tapdem.Scene(n_particles=1, box=(0.12, 0.4, 0.12), max_time=0.3, tap_direction="alternating")
    sim = tapdem.Simulation(scene, [[0.06, 0.0100, 0.06]])
    tbump = 0.5 / scene.tap_frequency
    assert not sim.tap_fits(0.3) and sim.tap_fits(0.05)
    with pytest.raises(tapdem.StateError, match=r"tap 1 would end at t = .* past max_time \(tmax\) = 0\.3"):
        sim.tap(relax=tapdem.THESIS_RELAX, relax_time=0.3)
    assert sim.time == 0.0 and sim.tap_count == 0 and sim.cycle_progress is None
    recs = [sim.tap(relax=tapdem.THESIS_RELAX, relax_time=0.05) for _ in range(3)]
    assert [r.direction for r in recs] == [1, 2, 1]
    assert recs[-1].time == pytest.approx(3 * (tbump + 0.05), abs=3 * sim.dt)
    assert not sim.tap_fits(0.05)      # a fourth would end at 0.33 s


def test_the_pour_column_of_unequal_spheres_has_no_overlap():
    """The random column of a pour (before settling) with radii 6 and 14 mm: every pair at least
    r_i + r_j apart, every sphere inside the box and above the floor. Seen to fail with the
    overlap test taken as 2 r_i (the radius of the sphere being placed) instead of r_i + r_j, which
    no settled-bed test saw."""
    from scipy.spatial.distance import pdist

    scene = tapdem.Scene(n_particles=100, radius=0.014, extra_groups=((200, 0.006),),
                         box=(0.12, 1.2, 0.12), lateral_walls="solid")
    pos, _, radii = _backend.pour(scene._token, scene.total_particles, 7)
    assert sorted(set(np.round(radii, 6))) == [0.006, 0.014]
    gap = pdist(pos) - (radii[:, None] + radii[None, :])[np.triu_indices(len(radii), 1)]
    assert gap.min() >= -1e-12, gap.min()
    assert np.all(pos[:, 1] - radii >= -1e-12)
    for a in (0, 2):
        assert np.all(pos[:, a] - radii >= -1e-12) and np.all(pos[:, a] + radii <= scene.box[a] + 1e-12)
