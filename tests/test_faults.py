"""The fault checks (docs/protocol.md, "Faults"), each branch reached by a real state: a sphere
launched at the floor or a wall, a NaN or an overflowing position, velocity, spin or torque put
into a checkpoint that is then restored. Each stops the tap with tapdem.NumericalError naming the tap, the step and the
particle, and the process lives on (the next simulation in it runs normally).

The branch that ends a sphere above ycell and the one for an overlap between two spheres are in
tests/test_protocol.py."""

from __future__ import annotations

import re

import numpy as np
import pytest

import tapdem
from tapdem import _backend
from tapdem.simulation import RelaxPolicy

ONE = tapdem.Scene(steps_per_collision=tapdem.THESIS_STEPS_PER_COLLISION).replace(n_particles=1, box=(0.12, 0.4, 0.12))
R = ONE.radius
EVERY_STEP = RelaxPolicy(check_interval=1e-9)   # a check after every step
#: a speed that crosses more than a radius in one step (dt = 6.7e-6 s): no contact force can stop it
FAST = 2000.0
PREFIX = r"numerical blow-up in tap 1, step {step} of the tap \(step {total}, t = [-+.\dE]+ s\): "


def tapped_until_fault(sim: tapdem.Simulation, relax: RelaxPolicy = EVERY_STEP) -> str:
    sim.begin_tap(relax=relax, relax_time=0.01)
    with pytest.raises(tapdem.NumericalError) as info:
        sim.advance(10**6)
    return str(info.value)


def the_process_lives_on() -> None:
    """After a fault, a new simulation in the same process sets up and settles a sphere."""
    sim = tapdem.Simulation(ONE, [[0.06, 2 * R, 0.06]])
    sim.step(2000)
    assert 0.99 * R < sim.positions[0, 1] < 2 * R


def test_a_sphere_shot_through_the_floor():
    sim = tapdem.Simulation(ONE, [[0.06, 1.05 * R, 0.06]], velocities=[[0.0, -FAST, 0.0]])
    msg = tapped_until_fault(sim)
    assert msg.startswith("numerical blow-up in tap 1, step 1 of the tap (step 1, t = 6.69689E-06 s): "
                          "particle 0 fell through the floor (centre at y = "), msg
    y = float(msg.split("y = ")[1].split(" m")[0])
    assert y == pytest.approx(1.05 * R - FAST * sim.dt, rel=1e-4)   # one drift of 2000 m/s from y = 1.05 R
    the_process_lives_on()


@pytest.mark.parametrize("start, velocity, coordinate", [
    ((1.05 * R, 0.05, 0.06), (-FAST, 0.0, 0.0), 0),            # out through x = 0
    ((0.06, 0.05, 0.12 - 1.05 * R), (0.0, 0.0, FAST), 2),       # out through z = zcell
])
def test_a_sphere_shot_through_a_solid_wall(start, velocity, coordinate):
    sim = tapdem.Simulation(ONE.replace(lateral_walls="solid"), [start], velocities=[velocity])
    msg = tapped_until_fault(sim)
    found = re.match(PREFIX.format(step=1, total=1) +
                     rf"particle 0 went through a solid wall \(coordinate {coordinate} = *([-+.\dE]+) m\)$", msg)
    assert found, msg
    assert float(found.group(1)) == pytest.approx(start[coordinate] + velocity[coordinate] * sim.dt, rel=1e-4)
    the_process_lives_on()


def test_periodic_walls_let_the_same_sphere_through():
    """The same shot with periodic walls is no fault: the sphere wraps around (and the floor holds)."""
    sim = tapdem.Simulation(ONE, [(1.05 * R, 0.05, 0.06)], velocities=[(-FAST, 0.0, 0.0)])
    sim.begin_tap(relax=EVERY_STEP, relax_time=0.0)
    while not sim.advance(1000):
        pass
    assert 0 <= sim.positions[0, 0] < 0.12 and sim.images[0, 0] < -5


def test_a_sphere_driven_too_deep_into_the_floor():
    """20 m/s onto the floor: the floor stops it at delta_max = v0 sqrt(m/k1b) = 0.084 R (model.md
    sec. 2), beyond a limit of 0.05 R; at the thesis limit 0.2 R the same impact is no fault."""
    start, v0 = [[0.06, 1.05 * R, 0.06]], [[0.0, -20.0, 0.0]]
    sim = tapdem.Simulation(ONE, start, velocities=v0)
    msg = tapped_until_fault(sim, RelaxPolicy(check_interval=1e-9, overlap_limit=0.05))
    assert "particle 0 overlaps the floor by 0.05" in msg and msg.endswith("of its radius (limit 0.050)"), msg
    m = 4 / 3 * np.pi * R**3 * ONE.density
    assert 20.0 * np.sqrt(m / ONE.wall_normal_stiffness) / R == pytest.approx(0.084, abs=0.001)
    sim = tapdem.Simulation(ONE, start, velocities=v0)
    sim.begin_tap(relax=EVERY_STEP, relax_time=0.01)
    assert not sim.advance(300)                  # through the impact (about 20 steps) without a fault
    assert 0.07 < _backend.cycle_state()["max_overlap"] < 0.09
    assert sim.velocities[0, 1] > 0              # on its way up again


def restored_with(edit) -> tapdem.Simulation:
    """Two touching spheres stepped a little, checkpointed, the checkpoint edited, restored."""
    scene = ONE.replace(n_particles=2)
    sim = tapdem.Simulation(scene, [[0.03, 1.05 * R, 0.06], [0.03 + 2.05 * R, 1.05 * R, 0.06]])
    sim.step(10)
    arrays, meta = sim.checkpoint()
    arrays = {k: np.array(v) for k, v in arrays.items()}
    edit(arrays)
    return tapdem.Simulation.restore(scene, arrays, meta)


@pytest.mark.parametrize("array", ["positions", "half_step_velocities"])
def test_a_nan_in_a_restored_checkpoint(array):
    """A NaN position or velocity stops the tap in the integrator, in the step it is first used
    (a NaN position moves by a finite step: the integrator checks the new positions as well, so
    the cycle's own check never sees it)."""
    def edit(a):
        a["core/" + array][1, 1] = np.nan               # the y of sphere 1 (arrays are (3, N))
    msg = tapped_until_fault(restored_with(edit))
    assert msg == ("numerical blow-up in tap 1, step 1 of the tap (step 11): "
                   "particle 1 has a NaN or infinite position"), msg
    the_process_lives_on()


def test_an_infinite_velocity_stops_the_integrator_in_the_same_step():
    def edit(a):
        a["core/half_step_velocities"][1, 1] = np.inf      # sphere 1 upwards
    msg = tapped_until_fault(restored_with(edit), RelaxPolicy())   # no check due: the integrator's own
    assert msg == ("numerical blow-up in tap 1, step 1 of the tap (step 11): "
                   "particle 1 has a NaN or infinite position"), msg
    with pytest.raises(tapdem.NumericalError, match=r"^numerical blow-up: particle 1 has a NaN or infinite position$"):
        restored_with(edit).step(5)
    the_process_lives_on()


def test_a_nan_velocity_stops_the_integrator_in_the_same_step():
    """gfortran's max passes over a NaN, so the integrator's own check also sums the squared
    displacements: a NaN stops plain step() in the step it appears, not at the next cycle check."""
    def edit(a):
        a["core/half_step_velocities"][0, 1] = np.nan      # sphere 1, x
    sim = restored_with(edit)
    with pytest.raises(tapdem.NumericalError, match=r"^numerical blow-up: particle 1 has a NaN or infinite position$"):
        sim.step(5)
    the_process_lives_on()


PATHS = {
    "one thread": dict(threads=1, sleep_speed=0.0),
    "sleeping spheres": dict(threads=1, sleep_speed=0.02),    # the masked kick of tapdem_sleep
    "two threads": dict(threads=2, sleep_speed=0.0),          # kick_threaded
    "two threads, sleeping": dict(threads=2, sleep_speed=0.02),
}
#: what is put into a restored checkpoint (arrays are (3, N); sphere 1), and how it is named
FAULTS = {
    "NaN position": ("positions", 1, np.nan, "position"),
    "infinite position": ("positions", 0, -np.inf, "position"),
    "NaN spin": ("half_step_spins", 2, np.nan, "spin"),
    "NaN torque": ("torques", 0, np.nan, "spin"),
}


@pytest.mark.parametrize("path", sorted(PATHS))
@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_plain_step_stops_at_a_value_that_is_not_finite(path, fault):
    """Plain step(), no tap and no cycle check: a NaN or infinite position, spin or torque put into
    a checkpoint stops the first step with NumericalError naming the sphere, on every path of the
    kick (one thread, the masked kick of sleeping spheres, the threaded kick), and the process
    lives on. The two spheres do not touch, so nothing but the integrator's own check can see it:
    a NaN position moves by a finite step and a NaN spin of a sphere out of contact makes no
    force. Caught the wrong implementation of 2026-12-23: the per-step check summed only the
    squared displacements (gfortran's max passes over a NaN), so a NaN position, spin or torque
    ran on silently under step() (the sphere kept its NaN and nothing was raised)."""
    opts = PATHS[path]
    if opts["threads"] > 1 and tapdem._buildinfo.OPENMP != "enabled":
        pytest.skip("this build has no OpenMP")
    array, comp, value, what = FAULTS[fault]
    scene = ONE.replace(n_particles=2, friction=0.1, sleep_speed=opts["sleep_speed"])
    sim = tapdem.Simulation(scene, [[0.03, 1.05 * R, 0.06], [0.03 + 2.5 * R, 1.05 * R, 0.06]])
    sim.step(10)
    arrays, meta = sim.checkpoint()
    arrays = {k: np.array(v) for k, v in arrays.items()}
    arrays["core/" + array][comp, 1] = value
    sim = tapdem.Simulation.restore(scene, arrays, meta, threads=opts["threads"])
    with pytest.raises(tapdem.NumericalError,
                       match=rf"^numerical blow-up: particle 1 has a NaN or infinite {what}$"):
        sim.step(5)
    assert sim.step_count == 11, "the fault should stop the first step"
    _backend.set_threads(1)
    the_process_lives_on()


def test_a_step_longer_than_sqrt_huge_is_named():
    """1e300 m/s: the new position (7e294 m) is finite, its square is not."""
    def edit(a):
        a["core/half_step_velocities"][2, 0] = -1e300     # sphere 0 along -z
    msg = tapped_until_fault(restored_with(edit), RelaxPolicy())
    assert msg == ("numerical blow-up in tap 1, step 1 of the tap (step 11): "
                   "particle 0 moved by 6.697E+294 m in one step"), msg
    the_process_lives_on()
