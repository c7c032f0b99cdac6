"""The pour by growing radii (``pour_method = 'grow'``, namelist ``pour = 'grow'``; docs/protocol.md,
"Pour"): spheres placed at random in the column pour's column at ``growth_start`` of their radii,
grown at ``growth_rate`` (``draddt``, percent of the final radius per second) under gravity, then
settled until at rest. Each test names the wrong implementation it was seen to fail on (planted,
seen to fail, removed)."""

from __future__ import annotations

import numpy as np
import pytest

import tapdem
from tapdem import _backend
from tapdem.errors import InputError, StateError

from conftest import APPENDIX_B, REPO, small_scene

#: the thesis file's draddt = 50 (%/s): from half size to full size in 1 s
RATE = 50.0


def grow_scene(**kw) -> tapdem.Scene:
    return small_scene(**{"pour_method": "grow", "growth_rate": RATE, "settle_time": 3.0, **kw})


def all_pairs(pos: np.ndarray, radii: np.ndarray, box, periodic: bool = True):
    """Overlap of every pair i < j (minimum image in x and z when periodic) [m]."""
    d = pos[:, None, :] - pos[None, :, :]
    if periodic:
        for a in (0, 2):
            d[..., a] -= box[a] * np.round(d[..., a] / box[a])
    dist = np.sqrt((d * d).sum(-1))
    i, j = np.triu_indices(len(pos), 1)
    return (radii[i] + radii[j]) - dist[i, j], i, j


@pytest.fixture(scope="module")
def grown():
    """A grow pour of the small bed with spheres of two sizes (8 and 12 mm) and slot sorting on,
    settled: (scene, pour record, state arrays)."""
    scene = grow_scene(n_particles=72, radius=0.012, extra_groups=((100, 0.008),))
    sim = tapdem.Simulation(scene, sort=True)
    rec = sim.pour(seed=5)
    return scene, rec, {"pos": sim.positions, "vel": sim.velocities, "radii": sim.radii}


def test_the_grown_radii_are_the_scenes_radii_exactly(grown):
    """After the pour every sphere has exactly its group's radius (bit for bit), in the caller's
    order, with two sizes and the slots sorted. Seen to fail with the final radius looked up by
    slot (grow_final(i)) instead of by particle (grow_final(slot_id(i))): with sorting on, the
    spheres' radii jumped at a sorting rebuild and the pour blew up."""
    scene, rec, st = grown
    assert rec.at_rest
    assert np.array_equal(st["radii"], scene.radii())


def test_the_grown_bed_has_no_overlap_beyond_its_weight(grown):
    """The settled grown bed: no pair overlaps by more than 0.2 % of the smaller radius and no
    sphere sinks into the floor by more (a bed at rest under its weight overlaps by ~1e-4 R), and
    no sphere is outside the box. Seen to fail with the radii kept at their starting size and set
    to full size at once when the growth ends (overlaps beyond the radius: the overlap fault)."""
    scene, rec, st = grown
    ov, i, j = all_pairs(st["pos"], st["radii"], scene.box)
    rmin = np.minimum(st["radii"][i], st["radii"][j])
    assert (ov / rmin).max() < 2e-3, (ov / rmin).max()
    assert ((st["radii"] - st["pos"][:, 1]) / st["radii"]).max() < 2e-3
    assert np.all(st["pos"][:, 1] < scene.box[1])


def test_the_growth_follows_the_rate_and_the_masses_are_the_final_spheres():
    """While the radii grow, every radius is R * (growth_start + growth_rate/100 * t) at the
    simulated time t of the state, to rounding, and it never passes R; the kinetic energy the core
    reports is that of the final masses. Seen to fail with draddt taken in 1/s (no 1/100: the
    radii reached R within 0.01 s), with the radius set from the time before the clock step (one
    step late), and with the masses left at the starting spheres'."""
    scene = grow_scene(growth_rate=200.0)
    sim = tapdem.Simulation(scene)
    sim.begin_pour(seed=2)
    R = scene.radii()
    assert np.array_equal(sim.radii, 0.5 * R)
    seen = 0
    while sim.time < 0.3:
        sim.advance(3000)
        s = min(1.0, 0.5 + 2.0 * sim.time)
        np.testing.assert_allclose(sim.radii, R * s, rtol=1e-12, atol=0)
        assert np.all(sim.radii <= R)
        m = scene.density * 4.0 / 3.0 * np.pi * R**3
        v = sim.velocities
        ke_trans = 0.5 * np.sum(m * np.sum(v * v, axis=1))
        assert ke_trans <= 1.05 * sim.kinetic_energy    # the starting masses: 8 times less
        seen += s < 1.0
    assert seen >= 10 and np.array_equal(sim.radii, R)
    while not sim.advance(100_000):
        pass
    sim.finish()
    assert np.array_equal(sim.radii, R)


def test_no_contact_is_missed_while_the_radii_grow():
    """At every 40th step of a growth from a tenth of the radii, the core's contact count equals
    the count of overlapping pairs found over all pairs: the Verlet table is rebuilt in time
    although the gaps close by growth as well as by motion. Without gravity the spheres start at
    rest (the pour's speeds scale with sqrt(|g| d)), so only the growth closes the gaps until the
    first contacts. Seen to fail with the growth left out of the rebuild trigger (d_max of the
    step's displacements only): no rebuild, contacts missed, then the overlap fault."""
    scene = grow_scene(growth_rate=1000.0, growth_start=0.1, search_distance=0.002, gravity=(0.0, 0.0, 0.0))
    sim = tapdem.Simulation(scene)
    sim.begin_pour(seed=4)
    checked = touching = 0
    while sim.time < 0.09:
        sim.advance(40)
        ov, _, _ = all_pairs(sim.positions, sim.radii, scene.box)
        assert int(_backend.scalars()["particle_contacts"]) == int((ov > 0).sum()), sim.time
        checked += 1
        touching += int((ov > 0).sum())
    assert checked > 300 and touching > 100


def test_the_start_is_random_non_overlapping_at_the_starting_radii_in_the_column():
    """Right after begin_pour the radii are growth_start of the final ones, no two spheres overlap,
    every centre lies in the column pour's column (solids fraction 0.30 at full size), and at full
    size many pairs would overlap (the growth has work to do). Seen to fail with the placement
    done at the final radii (then scaled), and with the centres drawn over the whole cell height."""
    scene = grow_scene(growth_start=0.4)
    sim = tapdem.Simulation(scene)
    sim.begin_pour(seed=8)
    R = scene.radii()
    assert np.array_equal(sim.radii, 0.4 * R)
    ov, _, _ = all_pairs(sim.positions, sim.radii, scene.box)
    assert ov.max() <= 1e-12
    height = scene.total_particles * 4 / 3 * np.pi * 0.01**3 / (0.30 * scene.box[0] * scene.box[2]) + 0.02
    assert sim.positions[:, 1].max() <= height
    ov_full, _, _ = all_pairs(sim.positions, R, scene.box)
    assert (ov_full > 0).sum() >= 10


def test_same_seed_same_grown_bed_bit_for_bit_and_no_growth_leaks_into_the_next_pour():
    """The same seed gives the same grown bed twice, bit for bit, even after a grow pour left
    mid-growth; and a column pour after a grow pour left mid-growth is the clean column pour, bit
    for bit. Seen to fail with the growth state not reset at set-up (grow_on left on by the
    interrupted pour: the column pour's radii were grown)."""
    def settled(scene, seed):
        sim = tapdem.Simulation(scene)
        sim.pour(seed=seed)
        return sim.positions, sim.velocities, sim.radii

    def interrupted():
        sim = tapdem.Simulation(grow_scene())
        sim.begin_pour(seed=6)
        sim.advance(2000)

    scene = grow_scene()
    a = settled(scene, 6)
    interrupted()
    b = settled(scene, 6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    column = small_scene()
    c = settled(column, 6)
    interrupted()
    d = settled(column, 6)
    assert all(np.array_equal(x, y) for x, y in zip(c, d))


def test_grow_with_no_growth_is_the_column_pour_bit_for_bit():
    """growth_start = 1 places and settles the spheres exactly as the column pour does: the same
    random column, masses, steps and bed, bit for bit (the grow pour differs from the column pour
    by the radii alone). Seen to fail with the grow pour's centres drawn over the whole cell height
    instead of the column's."""
    col = tapdem.Simulation(small_scene())
    rc = col.pour(seed=9)
    pc, vc = col.positions, col.velocities
    gro = tapdem.Simulation(grow_scene(growth_start=1.0))
    rg = gro.pour(seed=9)
    assert rc.steps == rg.steps and rc.solids_fraction == rg.solids_fraction
    assert np.array_equal(pc, gro.positions) and np.array_equal(vc, gro.velocities)


def test_no_checkpoint_while_the_radii_grow():
    """A checkpoint in the growth is refused with a StateError that says why (the growth is not in
    the saved state); once the radii are grown it is taken. Seen to fail with the check left out
    of the Python path (api_checkpoint_size): the checkpoint of the half-grown bed was taken."""
    sim = tapdem.Simulation(grow_scene())
    sim.begin_pour(seed=1)
    sim.advance(1000)
    with pytest.raises(StateError, match="radii of a pour grow"):
        sim.checkpoint()
    while not sim.advance(100_000):
        pass
    sim.finish()
    arrays, meta = sim.checkpoint()
    back = tapdem.Simulation.restore(sim.scene, arrays, meta)
    assert np.array_equal(back.radii, sim.scene.radii())


# ------------------------------------------------------------------ the defaults and the files


def test_the_column_pour_stays_the_default_and_no_file_changes_its_text():
    """The default pour is the column, and no scene of inputs/ writes the new names (so the kept
    ensembles' identity, the namelist text, is unchanged); the thesis file's draddt = 50. is read
    as the growth rate but does not select the grow pour. Seen to fail with the rows not omitted
    (every scene's text gained `pour`, `grow0`, `draddt`) and with a nonzero draddt selecting the
    grow pour."""
    assert tapdem.Scene().pour_method == "column"
    for path in sorted((REPO / "inputs").glob("*.in")):
        scene = tapdem.Scene.from_namelist(path)
        text = scene.to_namelist_text()
        if path != APPENDIX_B:
            assert scene.pour_method == "column" and scene.growth_rate == 0.0, path
            assert all(f"&var {k} " not in text for k in ("pour", "grow0", "draddt")), path
    appendix = tapdem.Scene.from_namelist(APPENDIX_B)
    assert appendix.pour_method == "column" and appendix.growth_rate == 50.0
    assert "draddt" not in appendix.ignored
    grow = appendix.replace(pour_method="grow")
    assert tapdem.Scene.from_namelist_text(grow.to_namelist_text()) == grow


@pytest.mark.parametrize("kw, words", [
    ({"growth_rate": 0.0}, ["growth_rate (draddt)", "must be > 0"]),
    ({"growth_rate": -5.0}, ["growth_rate (draddt)", "must be >= 0"]),
    ({"growth_rate": 1.0e6}, ["growth_rate (draddt)", "too fast", "draddt <="]),
    ({"growth_start": 0.0}, ["grow0", "(0, 1]"]),
    ({"growth_start": 1.5}, ["grow0", "(0, 1]"]),
    ({"sleep_speed": 0.01}, ["sleep_speed (sleepv) = 0"]),
])
def test_bad_grow_values_are_refused_with_the_name(kw, words):
    """Each bad value of the grow pour is an InputError when the scene is made, whose message names
    the parameter and what is allowed. Seen to fail with the rate limit left out (the scene was
    accepted) and with a negative draddt accepted under the column pour."""
    kw = dict(kw)
    method = "column" if kw.get("growth_rate", 1.0) < 0 else "grow"
    with pytest.raises(InputError) as e:
        small_scene(pour_method=method, **{"growth_rate": RATE, **kw})
    assert all(w in str(e.value) for w in words), str(e.value)


def test_an_unknown_pour_and_a_settling_too_short_for_the_growth_are_refused():
    """`pour_method = 'sideways'` names the choices; a settle_time (t2move) shorter than the growth
    is refused when the pour begins, naming t2move and draddt. Seen to fail without the settling
    check: the pour ended with the radii half grown."""
    with pytest.raises(InputError, match="column"):
        small_scene(pour_method="sideways")
    sim = tapdem.Simulation(grow_scene(settle_time=0.5))
    with pytest.raises(InputError, match=r"t2move.*draddt|draddt.*t2move"):
        sim.begin_pour(seed=1)


def test_tapdem_sim_refuses_a_grow_pour_without_a_rate(tmp_path):
    """tapdem-sim exits with status 2 and a message naming draddt for `pour=grow` without a rate;
    with `draddt=50` but `t2move` shorter than the growth, status 2 and a message naming t2move.
    Seen to fail without the settling check in the driver (tapdem-sim settled for 0.01 s, ended
    the pour with the radii half grown, and failed only on writing its restart file)."""
    import test_sim_executable as tse

    exe = tse._find_sim()
    if exe is None:
        pytest.skip("tapdem-sim not found")
    proc = tse.run(exe, tse.DEMO, "nrcg=0", "t2move=0.01", "pour='grow'", "-o", tmp_path / "a")
    assert proc.returncode == 2 and "draddt" in tse.error_line(proc), proc.stderr
    proc = tse.run(exe, tse.DEMO, "nrcg=0", "t2move=0.01", "pour='grow'", "draddt=50", "-o", tmp_path / "b")
    assert proc.returncode == 2 and "t2move" in tse.error_line(proc), proc.stderr
