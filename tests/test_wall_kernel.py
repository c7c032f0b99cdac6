"""The default wall path (fortran/forces.f90's ``wall_forces``: wall by wall, each wall's frame
once) against the reference loop of one ``wall_contact`` per near-wall entry: the same
trajectory bit for bit, every checkpoint array, with solid and solid-moving walls, vertical and
horizontal taps, constant and slope unloading, frictionless walls, and sleeping spheres.

Both paths evaluate each contact through the same scalar laws (fortran/contact_law.f90); what
the default path changes is how each entry's overlap, normal and wall velocity are found. An
error there (a wall's side, axis or velocity) changes the forces of the spheres at that wall.
"""

import numpy as np
import pytest

import tapdem
from tapdem.simulation import scene_changes


def _scene(**kw):
    base = dict(n_particles=180, box=(0.12, 0.5, 0.12), friction=0.1, wall_friction=0.3,
                lateral_walls="solid")
    base.update(kw)
    return tapdem.Scene(**base)


CASES = {
    "solid walls, vertical tap": (dict(), "vertical"),
    "solid walls, horizontal tap": (dict(), "horizontal"),
    "solid-moving walls, vertical tap": (dict(lateral_walls="solid-moving"), "vertical"),
    "solid-moving walls, horizontal tap": (dict(lateral_walls="solid-moving", gamma=6.0), "horizontal"),
    "slope unloading": (dict(slope_mode=True), "vertical"),
    "frictionless": (dict(friction=0.0, wall_friction=0.0), "vertical"),
    "sleeping spheres": (dict(sleep_speed=0.02), None),
}

_BED = []


def _bed(changes):
    """The case's scene and a checkpoint of the bed fallen from the lattice and settling (0.54 s;
    about 110 wall contacts, 80 of them on the lateral walls), settled once under the base scene
    through the reference wall loop."""
    if not _BED:
        sim = tapdem.Simulation.on_lattice(_scene())
        sim._set_wall_kernel("reference")     # the bed does not depend on the path under test
        sim.step(80000)
        sim._set_wall_kernel("fast")
        _BED.append(sim.checkpoint())
        sim.close()
    return _scene(**changes), _BED[0]


def _run(scene, arrays, meta, kernel, direction, steps):
    # the case's changes to the base scene the bed settled under, on purpose
    sim = tapdem.Simulation.restore(scene, arrays, meta, allow=scene_changes(_scene(), scene))
    sim._set_wall_kernel(kernel)
    if direction is not None:
        sim.start_tap(direction)
    sim.step(steps)
    out, _ = sim.checkpoint()
    scalars = sim.scalars()
    sim._set_wall_kernel("fast")                # the default, for whatever runs next
    sim.close()
    return out, scalars


@pytest.mark.parametrize("case", list(CASES))
def test_wall_path_is_the_reference_loop_bit_for_bit(case):
    changes, direction = CASES[case]
    scene, (arrays, meta) = _bed(changes)
    steps = 3000
    fast, sc_fast = _run(scene, arrays, meta, "fast", direction, steps)
    ref, sc_ref = _run(scene, arrays, meta, "reference", direction, steps)

    start = arrays["core/wall_history"]
    wall_touching = start[0] > 0                          # delta_max > 0: in contact with a wall
    assert wall_touching[0].sum() >= 20, "the bed should press on the floor"
    assert wall_touching[1:].sum(axis=1).min() >= 10, "and on each lateral wall"
    if changes.get("wall_friction", 0.3) > 0:
        assert np.count_nonzero(np.abs(start[1:4]).max(axis=0)) >= 80, "the walls' tangential forces should be loaded"
    if direction is not None:
        assert sc_ref["boundary_work"] != 0.0                # the moving boundary did work
    if changes.get("sleep_speed"):
        assert ref["core/sleep_state"][1].sum() > 0, "some spheres should be asleep"
    assert set(fast) == set(ref)
    for key in ref:
        assert np.array_equal(fast[key], ref[key]), key
    assert sc_fast == sc_ref


def test_wall_kernel_choice_is_checked():
    sim = tapdem.Simulation.on_lattice(_scene(n_particles=20))
    with pytest.raises(ValueError, match="wall kernel"):
        sim._set_wall_kernel("fused")
    sim.close()
