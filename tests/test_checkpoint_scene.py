"""A checkpoint belongs to the scene it was taken under (docs/protocol.md, "Checkpoints, resume,
signals"): it records every scene field but those of the tap protocol (``core/scene_record``), and
``Simulation.restore`` under a scene where one differs is refused with an InputError naming the
field and both values, unless ``allow`` names it. A refused restore leaves the live simulation as
it was. The protocol fields (Gamma, the tap direction, the relaxation, ...) may differ: a resume
and a branch restore as before.

Each test below names the wrong implementation it was seen to catch; docs/model.md §13,
"Checkpoints, threads and faults (2026-12-24)", lists them.
"""

from __future__ import annotations

import numpy as np
import pytest

import tapdem
from tapdem import _backend
from tapdem.experiment import Run, RunOptions
from tapdem.runfile import open_run
from tapdem.simulation import RESTORE_MAY_CHANGE, scene_changes

R = 0.01
#: three spheres in a periodic box: a column of two on the floor and one rolling beside it, with
#: friction on both kinds of contact, so that the checkpoint holds pair and wall histories
SCENE = tapdem.Scene(n_particles=3, box=(0.1, 0.2, 0.1), friction=0.1, wall_friction=0.3,
                     steps_per_collision=tapdem.THESIS_STEPS_PER_COLLISION)
START = [[0.05, R, 0.05], [0.05, 3 * R + 1e-6, 0.05], [0.02, R, 0.02]]


@pytest.fixture(scope="module")
def checkpoint():
    sim = tapdem.Simulation(SCENE, START, velocities=[[0, 0, 0], [0, 0, 0], [0.05, 0, 0]])
    sim.step(3000)                                   # the column loaded, the third sphere rolling
    arrays, meta = sim.checkpoint()
    sim.close()
    assert arrays["core/pair_history"][0].max() > 0, "setup: a pair in contact"
    return arrays, meta


def _live(checkpoint):
    """A live simulation restored into its own scene, and a copy of its state."""
    arrays, meta = checkpoint
    sim = tapdem.Simulation.restore(SCENE, arrays, meta)
    sim.step(7)
    return sim, sim.checkpoint()[0]


def _assert_intact(sim, before):
    """The live simulation is still the live one, its state is bit for bit what it was, and it
    steps on as a simulation never disturbed does."""
    after = sim.checkpoint()[0]
    assert after.keys() == before.keys()
    for k in before:
        np.testing.assert_array_equal(after[k], before[k], err_msg=k)
    assert _backend.threads()[0] == sim.threads
    sim.step(50)
    moved = sim.checkpoint()[0]
    fresh = tapdem.Simulation.restore(SCENE, before, {"taps": 0})
    fresh.step(50)
    for k in ("core/positions", "core/half_step_velocities", "core/pair_history", "core/wall_history"):
        np.testing.assert_array_equal(fresh.checkpoint()[0][k], moved[k], err_msg=k)
    fresh.close()


#: one change of each kind, and how the refusal names it (with both values)
REFUSED = {
    "box": (dict(box=(0.1, 0.25, 0.1)), r"box\[1\] \(ycell\) 2\.0E-01 in the checkpoint, 2\.5E-01 in this scene"),
    "lateral walls": (dict(lateral_walls="solid"), r"lateral_walls \(walls\) periodic in the checkpoint, solid in "),
    "friction": (dict(friction=0.3), r"friction \(fmu\) 1\.0E-01 in the checkpoint, 3\.0E-01 in this scene"),
    "wall friction": (dict(wall_friction=0.5), r"wall_friction \(fmub\) 3\.0E-01 in the checkpoint, 5\.0E-01 in"),
    "tangential stiffness": (dict(tangential_stiffness_ratio=0.7), r"tangential_stiffness_ratio \(ratk\) 8\.0E-01 in"),
    "tangential exponent": (dict(tangential_exponent=0.4), r"tangential_exponent \(power\) 3\.333333333333333E-01 "
                                                           r"in the checkpoint, 4\.0E-01 in this scene"),
    "wall stiffness": (dict(wall_normal_stiffness=1.4e6), r"wall_normal_stiffness \(skn1b\) 2\.8E\+06 in the check"),
    "wall restitution": (dict(wall_restitution=0.6), r"wall_restitution \(elastb\) 9\.0E-01 in the checkpoint"),
    "slope mode": (dict(slope_mode=True), r"slope_mode \(islope\) 0 in the checkpoint, 1 in this scene"),
    "gravity": (dict(gravity=(0.0, -9.0, 0.0)), r"gravity\[1\] \(gravy\) -9\.81E\+00 in the checkpoint, -9\.0E\+00"),
    "search distance": (dict(search_distance=0.01), r"search_distance \(search\) 8\.0E-03 in the checkpoint"),
    "sleeping spheres": (dict(sleep_speed=0.02), r"sleep_speed \(sleepv\) 0\.0E\+00 in the checkpoint, 2\.0E-02"),
    # the contact parameters in the time step (thesis Eq. 2.10): refused for dt first, named after
    "stiffness": (dict(normal_stiffness=3.0e5), r"it was taken with the time step .* it belongs to another scene "
                                                r"\(normal_stiffness \(skn1\) 2\.8E\+05 in the checkpoint, 3\.0E\+05"),
    "restitution": (dict(restitution=0.8), r"time step .* \(restitution \(elast\) 9\.0E-01 in the checkpoint, "
                                           r"8\.0E-01 in this scene\)"),
    "radius": (dict(radius=0.011), r"time step .* \(radius \(radius\(1\)\) 1\.0E-02 in the checkpoint, 1\.1E-02"),
    "steps per collision": (dict(steps_per_collision=20), r"time step .* \(steps_per_collision \(ntcol\) 40 in"),
    "n": (dict(n_particles=4), r"taken under a scene of 3 spheres, but this scene has 4: it belongs to another scene "
                               r"\(n_particles \(number\(1\)\) 3 in the checkpoint, 4 in this scene\)"),
    "particle groups": (dict(n_particles=2, extra_groups=((1, 0.01),)),
                        r"extra_groups \(the number of particle groups\) 1 in the checkpoint, 2 in this scene"),
}


@pytest.mark.parametrize("kind", sorted(REFUSED))
def test_a_checkpoint_is_refused_by_a_scene_that_differs_and_the_live_simulation_is_intact(checkpoint, kind):
    """Each kind of change is refused with tapdem.InputError naming the field (Scene and legacy
    name) and both values; the live simulation is untouched: same state bit for bit, same thread
    count, and it steps on exactly as an undisturbed copy. Caught: no record check at all (the
    state of another friction, walls or box was restored silently: every case but those of the
    time step and the count, whose messages lacked the field); the Python restore releasing the
    live simulation before the core's check (StateError in _assert_intact: "no longer active")."""
    changes, message = REFUSED[kind]
    arrays, meta = checkpoint
    sim, before = _live(checkpoint)
    with pytest.raises(tapdem.InputError, match=message) as info:
        tapdem.Simulation.restore(SCENE.replace(**changes), arrays, meta, threads=2 if kind == "friction" else 1)
    assert isinstance(info.value, tapdem.TapdemError)
    _assert_intact(sim, before)
    sim.close()


def test_every_difference_is_named_in_one_message(checkpoint):
    arrays, meta = checkpoint
    with pytest.raises(tapdem.InputError) as info:
        tapdem.Simulation.restore(SCENE.replace(friction=0.2, wall_friction=0.1, lateral_walls="solid-moving"),
                                  arrays, meta)
    msg = str(info.value)
    assert msg.startswith("checkpoint: it was taken under another scene: lateral_walls (walls) periodic in the "
                          "checkpoint, solid-moving in this scene; friction (fmu) 1.0E-01 in the checkpoint, "
                          "2.0E-01 in this scene; wall_friction (fmub) 3.0E-01 in the checkpoint, 1.0E-01 in "
                          "this scene"), msg
    assert "allow" in msg


@pytest.mark.parametrize("changes", [dict(gamma=2.75), dict(tap_direction="horizontal"),
                                     dict(relaxation_time=0.1, n_taps=7, max_time=9.0, settle_time=0.2),
                                     dict(tap_frequency=20.0, tap_duration=0.025), dict(seed=9, msd=True)])
def test_the_protocol_may_differ_and_the_run_goes_on_bit_for_bit(checkpoint, changes):
    """The fields of the tap protocol act from the next tap on: a restore under a scene where they
    differ is accepted, and stepping goes on exactly as under the scene itself. Caught: a record
    that also held gamma (a branch at another Gamma refused)."""
    arrays, meta = checkpoint
    assert set(changes) <= set(RESTORE_MAY_CHANGE)
    a = tapdem.Simulation.restore(SCENE.replace(**changes), arrays, meta)
    a.step(100)
    got = a.checkpoint()[0]["core/positions"]
    b = tapdem.Simulation.restore(SCENE, arrays, meta)
    b.step(100)
    np.testing.assert_array_equal(got, b.positions.T)
    b.close()


def test_the_protocol_fields_are_those_of_the_table():
    assert set(RESTORE_MAY_CHANGE) == {"gamma", "tap_frequency", "tap_duration", "relaxation_time",
                                       "tap_direction", "n_taps", "max_time", "settle_time", "seed", "msd",
                                       "pour_method", "growth_start", "growth_rate"}


def test_allow_names_a_deliberate_change(checkpoint):
    """allow=("wall_friction",) restores under another wall friction (tapdem probe scene-msd does), and
    the next checkpoint records the scene the run now has. allow does not lift the other fields,
    nor the time step; an unknown name is refused. Caught: allow ignored (the deliberate restore
    refused)."""
    arrays, meta = checkpoint
    changed = SCENE.replace(wall_friction=0.5)
    sim = tapdem.Simulation.restore(changed, arrays, meta, allow=("wall_friction",))
    sim.step(10)
    again, meta2 = sim.checkpoint()
    assert "fmub=5.0E-01" in _backend.scene_record_text({"scene_record": again["core/scene_record"]})
    tapdem.Simulation.restore(changed, again, meta2).close()           # its own scene now
    with pytest.raises(tapdem.InputError, match=r"wall_friction \(fmub\) 5\.0E-01 in the checkpoint, 3\.0E-01"):
        tapdem.Simulation.restore(SCENE, again, meta2)
    with pytest.raises(tapdem.InputError, match=r"friction \(fmu\) 1\.0E-01 in the checkpoint, 2\.0E-01") as info:
        tapdem.Simulation.restore(changed.replace(friction=0.2), arrays, meta, allow=("wall_friction",))
    assert "fmub" not in str(info.value)
    with pytest.raises(tapdem.InputError, match="time step"):
        tapdem.Simulation.restore(SCENE.replace(restitution=0.8), arrays, meta, allow=("restitution",))
    with pytest.raises(tapdem.InputError, match=r"allow: 'wall_frction' is not a Scene field"):
        tapdem.Simulation.restore(changed, arrays, meta, allow=("wall_frction",))
    assert scene_changes(SCENE, changed.replace(gamma=1.0)) == ("wall_friction",)


def test_a_checkpoint_without_a_record_is_checked_for_its_time_step_and_count_only(checkpoint):
    """Checkpoints written before the record existed (no core/scene_record) restore as they did."""
    arrays, meta = checkpoint
    old = {k: v for k, v in arrays.items() if k != "core/scene_record"}
    tapdem.Simulation.restore(SCENE.replace(friction=0.3), old, meta).close()
    with pytest.raises(tapdem.InputError, match="time step"):
        tapdem.Simulation.restore(SCENE.replace(restitution=0.8), old, meta)


def test_a_resume_and_branches_at_another_gamma_and_direction_still_restore(tmp_path):
    """The legitimate restores: a run resumed (its own scene), branched at another Gamma and in
    another tap direction; each goes on and records the scene it runs under. Caught: a record that
    also held gamma and tap_direction (both branches refused)."""
    scene = tapdem.Scene(n_particles=8, box=(0.06, 0.2, 0.06), settle_time=0.3, relaxation_time=0.05,
                         steps_per_collision=tapdem.THESIS_STEPS_PER_COLLISION)
    src = tmp_path / "src.h5"
    opts = RunOptions(snapshot_every=0, voronoi=False)
    with Run.create(scene, src, options=opts) as run:
        run.run(1)
    with Run.resume(src) as run:
        run.run(1)
    for name, kw in (("g.h5", dict(gamma=2.0)), ("h.h5", dict(direction="horizontal"))):
        with Run.branch(src, tmp_path / name, **kw) as run:
            run.run(1)
        with open_run(tmp_path / name) as r:
            assert r.n_taps == 1
            rec = _backend.scene_record_text({"scene_record": r.checkpoint()[1]["core/scene_record"]})
            assert rec.startswith("ngroups=1 number(1)=8 radius(1)=1.0E-02 ycell=2.0E-01"), rec
