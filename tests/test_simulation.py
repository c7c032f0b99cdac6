"""Setting a Simulation up: the sphere count comes from the positions given, bad start states are
refused with a message naming the array and what is wrong, and a checkpoint is restored only into
the scene it belongs to."""

from __future__ import annotations

import numpy as np
import pytest

import tapdem

R = 0.01
SMALL = tapdem.Scene(box=(0.1, 0.2, 0.1), friction=0.0, wall_friction=0.0,
                     steps_per_collision=tapdem.THESIS_STEPS_PER_COLLISION)   # its own count: 3456
TWO = [[0.03, R, 0.05], [0.07, R, 0.05]]


def test_a_simulation_given_positions_takes_its_count_from_them():
    """The Scene's count (3456, which would not fit in this box) is for pours only."""
    sim = tapdem.Simulation(SMALL, TWO)
    assert sim.n_particles == 2 and np.all(sim.radii == R)
    sim.step(1000)
    # two spheres resting apart on the floor: they stay where they are (a fixed point of the model)
    assert np.allclose(sim.positions[:, [0, 2]], np.array(TWO)[:, [0, 2]], atol=1e-12)
    with pytest.raises(tapdem.InputError, match="3456 spheres .* do not fit"):
        tapdem.Simulation(SMALL).pour()


def bad(**changes):
    args = {"positions": np.array(TWO, dtype=float), "velocities": np.zeros((2, 3)),
            "angular_velocities": np.zeros((2, 3)), "radii": np.full(2, R)}
    for name, (row, col, value) in changes.items():
        args[name][row if col is None else (row, col)] = value
    return args


@pytest.mark.parametrize("args,message", [
    (bad(positions=(1, 0, np.nan)), r"positions: particle 1 has a NaN or infinite value"),
    (bad(positions=(0, 1, np.inf)), r"positions: particle 0 has a NaN or infinite value"),
    (bad(velocities=(1, 2, np.nan)), r"velocities: particle 1 has a NaN or infinite value"),
    (bad(velocities=(0, 0, -np.inf)), r"velocities: particle 0 has a NaN or infinite value"),
    (bad(angular_velocities=(1, 1, np.nan)), r"angular_velocities: particle 1 has a NaN or infinite value"),
    (bad(radii=(0, None, np.nan)), r"radii: particle 0 has radius"),
    (bad(radii=(1, None, np.inf)), r"radii: particle 1 has radius"),
    (bad(positions=(1, 0, 0.03 + 1.5 * R)), r"positions: particles 0 and 1 overlap by  5\.0+E-01 of the smaller radius "
                                            r"\(at most 0\.20 at set-up\)"),
    (bad(positions=(1, 1, 0.7 * R)), r"positions: particle 1 overlaps the floor by  3\.0+E-01 of its radius"),
    (bad(positions=(0, 1, 0.25)), r"positions: particle 0 is above the box \(y =  2\.50+E-01 m > box\[1\]"),
    (bad(positions=(0, 1, -0.001)), r"positions: particle 0 is below the floor"),
])
def test_bad_start_states_are_refused_naming_the_array(args, message):
    with pytest.raises(tapdem.InputError, match=message):
        tapdem.Simulation(SMALL, **args)


def test_overlaps_up_to_the_stated_tolerance_are_accepted():
    pos = np.array(TWO)
    pos[1, 0] = pos[0, 0] + 2 * R * (1 - 0.19 / 2)     # 0.19 R of overlap: allowed
    pos[:, 1] = 0.81 * R                               # 0.19 R into the floor: allowed
    assert tapdem.Simulation(SMALL, pos).scalars()["particle_contacts"] == 1


@pytest.mark.parametrize("name,value,message", [
    ("velocities", np.zeros((3, 3)), r"velocities: expected an array of shape \(2, 3\), got \(3, 3\)"),
    ("angular_velocities", np.zeros((2, 2)), r"angular_velocities: expected an array of shape \(2, 3\)"),
    ("radii", np.full(3, R), r"radii: expected an array of shape \(2,\), got \(3,\)"),
    ("positions", np.zeros((2, 2)), r"positions: expected an array of shape \(N, 3\)"),
])
def test_arrays_of_the_wrong_shape_are_refused(name, value, message):
    args = {"positions": TWO, name: value}
    with pytest.raises(tapdem.InputError, match=message):
        tapdem.Simulation(SMALL, **args)


def test_solid_walls_refuse_a_start_outside_them():
    with pytest.raises(tapdem.InputError, match=r"positions: particle 1 is outside the solid walls"):
        tapdem.Simulation(SMALL.replace(lateral_walls="solid"), [[0.03, R, 0.05], [0.103, R, 0.05]])


@pytest.fixture(scope="module")
def checkpoint():
    # 4 mm apart: one pair in the Verlet table (a checkpoint with an empty table cannot be restored)
    sim = tapdem.Simulation(SMALL, [[0.03, R, 0.05], [0.054, R, 0.05]], velocities=[[0.01, 0, 0], [0, 0, 0]])
    sim.step(500)
    arrays, meta = sim.checkpoint()
    end = sim.positions
    return arrays, meta, end


def test_a_checkpoint_restores_into_its_own_scene(checkpoint):
    arrays, meta, end = checkpoint
    again = tapdem.Simulation.restore(SMALL.replace(seed=5), arrays, meta)   # the seed plays no part
    assert again.n_particles == 2 and np.array_equal(again.positions, end)


@pytest.mark.parametrize("changes,message", [
    (dict(restitution=0.8), r"checkpoint: it was taken with the time step  6\.69\d+E-06 s, but this scene has "
                            r" 5\.95\d+E-06 s: it belongs to another scene"),
    (dict(time_step=1.0e-6), r"time step .* but this scene has  1\.0+E-06 s"),
    (dict(n_particles=100), r"checkpoint: it was taken under a scene of 3456 spheres, but this scene has 100: "
                            r"it belongs to another scene"),
])
def test_a_checkpoint_is_refused_by_another_scene(checkpoint, changes, message):
    arrays, meta, _ = checkpoint
    with pytest.raises(tapdem.InputError, match=message):
        tapdem.Simulation.restore(SMALL.replace(**changes), arrays, meta)


def test_a_checkpoint_of_a_table_without_pairs_restores_and_continues_bit_for_bit():
    """One sphere falling onto the floor (the Verlet table has no pairs; f2py cannot pass an array
    of length 0, so the backend pads it): the restored run lands exactly as the unbroken one."""
    one = SMALL.replace(friction=0.1, wall_friction=0.3)
    start = [[0.05, 0.05, 0.05]]
    whole = tapdem.Simulation(one, start)
    whole.step(8000)                                 # 0.054 s: the sphere falls 1.4 cm, not yet landed
    arrays, meta = whole.checkpoint()
    assert arrays["core/table_partner"].size == 0 and arrays["core/pair_history"].shape == (6, 0)
    whole.step(8000)                                 # lands on the floor (y = R) and rebounds
    end_whole = whole.positions.copy(), whole.velocities.copy()
    whole.close()
    restored = tapdem.Simulation.restore(one, arrays, meta)
    restored.step(8000)
    assert np.array_equal(restored.positions, end_whole[0])
    assert np.array_equal(restored.velocities, end_whole[1])
    assert end_whole[1][0, 1] > 0.5                  # it bounced off the floor: rising at 0.63 m/s
