"""Spatial sorting of the spheres at the Verlet-table rebuilds (docs/performance.md, "Spatial
sorting"): a memory layout, not physics.

With ``sort=True`` the core puts its slots in the order of the cells of the neighbour grid at every
rebuild, and maps every array that crosses the API back to the original order of the spheres.
These tests start from states whose spheres are listed in a random order (so that the first
rebuild permutes them), with a different random radius for every sphere (so that any array left
unpermuted, or returned without the back-mapping, shows), and compare with the same run unsorted:

- a dilute gas with friction, periodic in x and z, bouncing on the floor: no sphere touches two
  others at once, so no sum changes order and the sorted run must agree to the last bit, through
  collisions, periodic crossings (images) and floor contacts (wall histories);
- a dense small bed struck by the floor: hundreds of lasting contacts whose histories are carried
  through permuting rebuilds; the sums change order, so it agrees to roundoff, and a sorted run
  checkpointed and restored continues bit for bit.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import tapdem
from tapdem import _backend, _buildinfo
from tapdem.errors import InputError

R = tapdem.Scene().radius
#: a small periodic box; friction on both kinds of contact, so spins and tangential histories matter
P40 = tapdem.THESIS_STEPS_PER_COLLISION
GAS = tapdem.Scene(n_particles=48, box=(0.1, 0.2, 0.1), friction=0.3, wall_friction=0.3, steps_per_collision=P40)
BED = tapdem.Scene(n_particles=120, box=(0.08, 0.4, 0.08), friction=0.3, wall_friction=0.3, steps_per_collision=P40)


def _shuffled_gas():
    """48 spheres of radii 0.6R..R on a grid 2.5R apart, listed in a random order, flying at up
    to 3 m/s (about a box width in 3000 steps)."""
    rng = np.random.default_rng(7)
    g = np.array([(ix, iy, iz) for iy in range(3) for iz in range(4) for ix in range(4)], dtype=float)
    pos = np.column_stack([(g[:, 0] + 0.5) * GAS.box[0] / 4, 2 * R + g[:, 1] * 3 * R, (g[:, 2] + 0.5) * GAS.box[2] / 4])
    order = rng.permutation(len(pos))
    vel = rng.uniform(-3.0, 3.0, (len(pos), 3))
    vel[:, 1] -= 1.0                                  # more floor contacts
    spin = rng.uniform(-50.0, 50.0, (len(pos), 3))
    radii = rng.uniform(0.6 * R, R, len(pos))
    return pos[order], vel, spin, radii


def _gas(sort: bool, steps: int = 3000) -> tapdem.Simulation:
    pos, vel, spin, radii = _shuffled_gas()
    sim = tapdem.Simulation(GAS, pos, velocities=vel, angular_velocities=spin, radii=radii, sort=sort)
    sim.step(steps)
    return sim


@pytest.fixture(scope="module")
def bed():
    """(checkpoint arrays, meta) of BED, spheres of radii 0.7R..R listed in a random order, settled
    on the floor for 0.4 s (unsorted): about 200 lasting, tangentially loaded contacts. Its
    accumulated displacement is set to the trigger, so that the first step rebuilds the table (the
    same in every run from it): with sorting on, that rebuild permutes the slots."""
    rng = np.random.default_rng(3)
    pos, radii = _backend.lattice(BED._token, BED.total_particles, 1)
    order = rng.permutation(len(pos))
    sim = tapdem.Simulation(BED, pos[order], radii=rng.uniform(0.7 * R, R, len(pos)))
    sim.step(60000)
    assert sim.scalars()["particle_contacts"] > 150
    arrays, meta = sim.checkpoint()
    sim.close()
    arrays["core/real_scalars"][20] = 0.5 * BED.search_distance      # acc_disp (fortran/checkpoint.f90)
    return arrays, meta


def _continue(arrays, meta, sort: bool, steps: int, gamma: float = 0.5, threads: int = 1) -> tapdem.Simulation:
    """The bed restored, a tap of `gamma` begun and `steps` steps made (the first rebuilds)."""
    sim = tapdem.Simulation.restore(BED, arrays, meta, sort=sort, threads=threads)
    sim.start_tap("vertical", gamma=gamma)
    sim.step(steps)
    return sim


GETTERS = ("positions", "unwrapped_positions", "images", "velocities", "angular_velocities", "radii",
           "forces", "torques")
#: the particle arrays of a checkpoint (in original order)
CK_PARTICLE = ("positions", "images", "half_step_velocities", "half_step_spins", "forces", "torques", "radii")


@pytest.fixture(scope="module")
def gas_runs():
    """{sort: [(getters, checkpoint arrays, sort_state) every 50 steps for 3000 steps]}."""
    out = {}
    for sort in (False, True):
        sim = _gas(sort, 0)
        out[sort] = []
        for _ in range(60):
            sim.step(50)
            out[sort].append(({k: getattr(sim, k) for k in GETTERS}, sim.checkpoint()[0], sim.sort_state()))
        sim.close()
    return out


def _close(got, ref, what, rel=1e-10):
    """Equal up to roundoff: `rel` of the largest magnitude of the reference (exact when it is 0)."""
    np.testing.assert_allclose(got, ref, rtol=0, atol=rel * np.abs(ref).max(), err_msg=what)


def test_every_getter_of_a_sorted_gas_returns_the_spheres_in_original_order(gas_runs):
    """Through rebuilds that permuted the slots, every getter (and the particle arrays of a
    checkpoint) gives the unsorted gas's numbers, sphere by sphere, up to roundoff (FMA makes
    a*b + c*d differ from c*d + a*b in the last bit, and collisions amplify it): positions to
    1e-11 of the box (1e-12 m), the rest to 1e-10 of their largest value; radii and images
    exactly."""
    torqued = 0
    for (ref, ref_ck, ref_st), (got, ck, st) in zip(gas_runs[False], gas_runs[True]):
        assert not ref_st["on"] and ref_st["sorts"] == 0
        for k in GETTERS:
            if "positions" in k:
                np.testing.assert_allclose(got[k], ref[k], rtol=0, atol=1e-11 * GAS.box[0], err_msg=k)
            else:
                _close(got[k], ref[k], k)
        for k in ("images", "radii"):
            np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
        for k in CK_PARTICLE:
            _close(ck["core/" + k], ref_ck["core/" + k], k)
        torqued += np.abs(ref["torques"]).max() > 0
    np.testing.assert_array_equal(got["radii"], _shuffled_gas()[3])
    # the run did what it is meant to exercise: permutations, collisions, periodic crossings
    assert st["on"] and st["sorts"] >= 3, st["sorts"]            # setup and later rebuilds permuted
    assert not np.array_equal(st["slot_particle"], np.arange(GAS.n_particles))
    assert np.array_equal(np.sort(st["slot_particle"]), np.arange(GAS.n_particles))
    assert torqued >= 3 and np.abs(ref["images"]).sum() >= 5


def _pairs(ck: dict) -> dict:
    """The checkpoint's Verlet table as {(i, j): history} in the spheres' original (0-based)
    indices, i < j; the tangential force s is that on sphere i."""
    ids = ck["core/slot_particle"] - 1
    first, partner, hist = ck["core/table_first"], ck["core/table_partner"], ck["core/pair_history"]
    out = {}
    for s in range(len(first) - 1):
        for a in range(first[s] - 1, first[s + 1] - 1):
            i, j = ids[s], ids[partner[a] - 1]
            h = hist[:, a].copy()
            if i > j:
                i, j = j, i
                h[1:4] = -h[1:4]
            out[(int(i), int(j))] = h
    return out


def test_the_table_of_a_sorted_gas_names_the_same_pairs_and_histories(gas_runs):
    """The contact table of the checkpoint, read through slot_particle, is the unsorted one every
    50 steps: the same pairs of spheres with the same histories up to roundoff (the tangential
    force on the sphere of lower index), and the wall histories sphere by sphere."""
    loaded = walled = 0
    for (_, ref_ck, _), (_, ck, _) in zip(gas_runs[False], gas_runs[True]):
        ref, got = _pairs(ref_ck), _pairs(ck)
        assert got.keys() == ref.keys() and len(ref) > 0
        loaded += sum(np.any(h[1:4] != 0) for h in ref.values())
        walled += np.any(ref_ck["core/wall_history"][1:4] != 0)
        for key in ref:
            _close(got[key], ref[key], str(key))
        order = ck["core/slot_particle"] - 1                    # slot s holds sphere order[s]
        wall = np.empty_like(ck["core/wall_history"])
        wall[:, :, order] = ck["core/wall_history"]
        _close(wall, ref_ck["core/wall_history"], "wall_history")
    assert loaded >= 10 and walled >= 3, (loaded, walled)     # tangential forces between spheres and on the floor


def test_a_sorted_tap_agrees_with_the_unsorted_tap(bed):
    """A bed pressed by a gentle tap (Gamma = 0.5), its contact histories carried through a
    rebuild that permuted the slots, is the unsorted bed up to roundoff (the sums over contacts
    change order) over 300 steps: positions to 1e-12 of the box, the rest to 1e-8 of their
    largest value (measured: 6e-15 and 7e-11)."""
    arrays, meta = bed
    plain = _continue(arrays, meta, False, 300)
    ref = {k: getattr(plain, k) for k in GETTERS}
    assert plain.scalars()["particle_contacts"] > 50
    sim = _continue(arrays, meta, True, 300)
    st = sim.sort_state()
    assert st["sorts"] >= 1 and not np.array_equal(st["slot_particle"], np.arange(BED.n_particles))
    assert np.abs(ref["torques"]).max() > 0
    for k in ("positions", "unwrapped_positions"):
        np.testing.assert_allclose(getattr(sim, k), ref[k], rtol=0, atol=1e-12 * BED.box[0], err_msg=k)
    for k in ("images", "radii"):
        np.testing.assert_array_equal(getattr(sim, k), ref[k], err_msg=k)
    for k in ("velocities", "angular_velocities", "forces", "torques"):
        _close(getattr(sim, k), ref[k], k, 1e-8)


@pytest.mark.skipif(_buildinfo.OPENMP != "enabled", reason="this build has no OpenMP")
def test_a_sorted_tap_on_two_threads_agrees_with_one_thread(bed):
    """Sorting and threads together: the threaded rebuild and kernel work on the permuted slots;
    the same bed to roundoff, and the same slot order."""
    arrays, meta = bed
    one = _continue(arrays, meta, True, 300)
    ref = {k: getattr(one, k) for k in GETTERS}
    ref_slots = one.sort_state()["slot_particle"]
    two = _continue(arrays, meta, True, 300, threads=2)
    assert _backend.threads()[1] == 2
    np.testing.assert_array_equal(two.sort_state()["slot_particle"], ref_slots)
    np.testing.assert_allclose(two.positions, ref["positions"], rtol=0, atol=1e-12 * BED.box[0])
    for k in ("velocities", "angular_velocities", "forces", "torques"):
        _close(getattr(two, k), ref[k], k, 1e-8)
    two.close()


def test_a_sorted_run_resumes_bit_for_bit(bed):
    """Sorted, through a tap at Gamma = 3: 2000 steps at once, or 1000, a checkpoint, a restore
    and 1000 more: the same state to the last bit (the checkpoint keeps the core's slot order)."""
    arrays, meta = bed
    sim = _continue(arrays, meta, True, 2000, 3.0)
    whole, sorts = sim.checkpoint()[0], sim.sort_state()["sorts"]
    half = _continue(arrays, meta, True, 1000, 3.0)
    ck, m = half.checkpoint()
    assert not np.array_equal(ck["core/slot_particle"], np.arange(1, BED.n_particles + 1))
    sim = tapdem.Simulation.restore(BED, ck, m, sort=True)
    sim.step(1000)
    assert sorts >= 2 and sim.sort_state()["sorts"] >= 1, sorts   # the second half permuted too
    out = sim.checkpoint()[0]
    assert set(out) == set(whole)
    for k in whole:
        np.testing.assert_array_equal(out[k], whole[k], err_msg=k)


def test_a_velocity_set_through_a_checkpoint_moves_the_right_sphere():
    """After permuting rebuilds, sphere 5's velocity is set in a checkpoint (original order) and
    the state restored: sorted and unsorted go on the same, sphere 5 knocked upwards."""
    out = {}
    for sort in (False, True):
        ck, meta = _gas(sort, 1500).checkpoint()
        ck = {k: np.array(v) for k, v in ck.items()}
        ck["core/half_step_velocities"][:, 5] = (0.0, 4.0, 0.0)
        sim = tapdem.Simulation.restore(GAS, ck, meta, sort=sort)
        y0 = sim.positions[5, 1]
        sim.step(20)
        assert sim.positions[5, 1] - y0 == pytest.approx(4.0 * 20 * sim.dt, rel=1e-2)
        out[sort] = sim.positions
    np.testing.assert_allclose(out[True], out[False], rtol=0, atol=1e-11 * GAS.box[0])


def test_forces_along_a_contact_path_come_back_in_original_order():
    """The contact-path setter (positions, velocities and spins set at each point, then a rebuild)
    acts on the right spheres with sorting on: the forces are the unsorted ones."""
    res = {}
    for sort in (False, True):
        sim = _gas(sort, 1000)
        x, v, w = sim.positions, sim.velocities, sim.angular_velocities
        x2 = x.copy()
        r = sim.radii
        x2[3] = x[8] + (0.0, 0.95 * (r[3] + r[8]), 0.0)  # put sphere 3 onto sphere 8
        xs, vs, ws = np.stack([x, x2]), np.stack([v, v]), np.stack([w, w])
        f, _ = _backend.contact_path(xs, vs, ws)
        res[sort] = f
        sim.close()
    assert np.abs(res[False][1][3]).max() > np.abs(res[False][0][3]).max()
    _close(res[True], res[False], "forces")


def test_a_fault_names_the_original_sphere():
    """An infinite velocity or a NaN position put into sphere k of a sorted checkpoint: the
    integrator's fault messages, under plain step() and in a tap, name sphere k, not the slot that
    holds it."""
    sim = _gas(True, 1500)
    ck, meta = sim.checkpoint()
    slots = sim.sort_state()["slot_particle"]
    k = int(slots[0])                                 # the sphere in slot 0
    assert k != 0
    ck = {key: np.array(v) for key, v in ck.items()}
    bad = {key: np.array(v) for key, v in ck.items()}
    bad["core/half_step_velocities"][1, k] = np.inf
    with pytest.raises(tapdem.NumericalError, match=rf"^numerical blow-up: particle {k} has a NaN or infinite "):
        tapdem.Simulation.restore(GAS, bad, meta, sort=True).step(5)
    ck["core/positions"][1, k] = np.nan
    sim = tapdem.Simulation.restore(GAS, ck, meta, sort=True)
    sim.begin_tap(relax=tapdem.RelaxPolicy(check_interval=1e-9), relax_time=0.01)
    with pytest.raises(tapdem.NumericalError, match=rf"\(step 1501\): particle {k} has a NaN or infinite position$"):
        sim.advance(100)


def test_an_overlap_at_set_up_names_the_original_spheres():
    pos, vel, spin, radii = _shuffled_gas()
    pos[17] = pos[4] + (0.5 * R, 0.0, 0.0)
    with pytest.raises(InputError, match=r"^positions: particles 4 and 17 overlap by "):
        tapdem.Simulation(GAS, pos, radii=radii, sort=True)


@pytest.mark.parametrize("bad", [1, "yes", None, 0.0])
def test_sort_must_be_a_bool(bad):
    with pytest.raises(InputError, match=r"^sort: must be True or False"):
        tapdem.Simulation(GAS, sort=bad)
    with pytest.raises(InputError, match=r"^sort: must be True or False"):
        tapdem.RunOptions(sort=bad)


def test_a_run_records_sort_and_resume_keeps_it(tmp_path):
    scene = GAS.replace(settle_time=0.05, relaxation_time=0.01, seed=3)
    path = tmp_path / "s.h5"
    with tapdem.Run.create(scene, path, options=tapdem.RunOptions(snapshot_every=0, sort=True)) as run:
        assert run.sim.sort and run.sim.sort_state()["on"]
    with tapdem.open_run(path) as r:
        assert r.provenance["option_sort"] == "True"
    with tapdem.Run.resume(path) as run:
        assert run.options.sort and run.sim.sort_state()["on"]
        run.run(1)
        assert run.sim.sort_state()["sorts"] >= 1


def _cli(*args):
    cmd = [sys.executable, "-c", "import sys, tapdem.cli; sys.exit(tapdem.cli.main())", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=dict(os.environ, OMP_NUM_THREADS="1"))


def test_the_command_line_refuses_sort_where_it_does_not_apply(tmp_path):
    res = _cli("bench", "--sort")
    assert res.returncode == 2 and "--sort is an option of --scaling" in res.stderr, res.stderr
    res = _cli("run", "--resume", tmp_path / "x.h5", "--taps", "2", "--sort")
    assert res.returncode == 2 and "--sort" in res.stderr and "Traceback" not in res.stderr, res.stderr


def _asleep_by_sphere(ck: dict) -> np.ndarray:
    """Which spheres (original order) sleep, from a checkpoint: the sleep state is kept by slot."""
    flags = np.zeros(ck["core/positions"].shape[1], dtype=bool)
    flags[ck["core/slot_particle"] - 1] = ck["core/sleep_state"][1] == 1
    return flags


def test_sleeping_spheres_keep_their_state_through_a_sorting_rebuild(bed):
    """The sleep state (docs/model.md sec. 10.1) is per slot: a rebuild that permutes the slots
    must carry it with the spheres. The settled bed with sleeping spheres on; once most of them
    sleep, the next step rebuilds the table, sorted in one run and not in the other: both go on with
    the same spheres asleep, frozen to the last bit."""
    arrays, meta = bed
    scene = BED.replace(sleep_speed=0.05, sleep_time=0.002)
    sim = tapdem.Simulation.restore(scene, arrays, meta, allow=("sleep_speed", "sleep_time"))   # the knob on purpose
    sim.step(8000)
    asleep0 = sim.scalars()["sleeping"]
    assert asleep0 > 60, asleep0
    ck, m = sim.checkpoint()
    sim.close()
    ck["core/real_scalars"][20] = 0.5 * BED.search_distance      # the next step rebuilds the table
    runs = {}
    for sort in (True, False):
        sim = tapdem.Simulation.restore(scene, ck, m, sort=sort)
        sim.step(300)
        runs[sort] = (sim.checkpoint()[0], sim.sort_state()["sorts"], sim.positions)
        sim.close()
    (sorted_ck, sorts, pos_sorted), (plain_ck, _, pos_plain) = runs[True], runs[False]
    assert sorts >= 1                                            # the rebuild did permute the slots
    asleep = _asleep_by_sphere(plain_ck)
    assert asleep.sum() > 60
    np.testing.assert_array_equal(_asleep_by_sphere(sorted_ck), asleep)
    np.testing.assert_array_equal(pos_sorted[asleep], pos_plain[asleep])
    np.testing.assert_array_equal(pos_plain[asleep], np.asarray(ck["core/positions"]).T[asleep])
