"""Numerical stability at the extremes of the parameters (docs/accuracy.md, "Stability limits").

Each case either runs stably -- a tap and a relaxation with no NaN, no sphere lost or through the
floor or a wall, overlaps within the fault limit (the core checks all of this every 0.01 s and
raises NumericalError otherwise), and energy bounded by the work the floor put in -- or is refused
up front with a message that names the parameter and says why.
"""

from __future__ import annotations

import numpy as np
import pytest

import tapdem
from tapdem.simulation import RelaxPolicy

from conftest import poured_bed, small_scene

#: 144 spheres, a tall box so that even Gamma = 20 keeps the bed below ycell
BASE = small_scene(box=(0.12, 1.0, 0.12), relaxation_time=0.15)


def energy(s: dict) -> float:
    return s["kinetic_energy"] + s["elastic_energy"] + s["gravitational_energy"]


@pytest.fixture(scope="module")
def poured():
    rec, arrays, meta = poured_bed(BASE, 4)
    assert rec.at_rest
    return arrays, meta


def tap_and_check(sim: tapdem.Simulation, gamma: float | None = None, relax_time: float | None = None):
    """One tap; the energy gained never exceeds the floor's work; the bed stays in the box."""
    s0 = sim.scalars()
    rec = sim.tap(gamma=gamma, relax_time=relax_time)
    s1 = sim.scalars()
    gained = energy(s1) - energy(s0)
    work = s1["boundary_work"] - s0["boundary_work"]
    assert work >= 0
    assert gained <= work * (1 + 2e-3) + 1e-9, (gained, work)
    pos = sim.positions
    r = sim.radii
    assert np.all(np.isfinite(pos)) and np.all(pos[:, 1] > 0.5 * r)
    assert rec.max_overlap < RelaxPolicy().overlap_limit
    return rec, gained, work


@pytest.mark.parametrize("e", [0.05, 0.5, 0.99, 1.0])
def test_restitution_extremes(e, poured):
    scene = BASE.replace(restitution=e, wall_restitution=e)
    # e sets the thesis time step (Eq. 2.10) and a checkpoint keeps its own dt: start from the
    # poured positions instead (contacts reload from zero history within a few steps)
    sim = tapdem.Simulation(scene, tapdem.Simulation.restore(BASE, *poured).positions)
    tap_and_check(sim, relax_time=0.05)


def test_elastic_frictionless_tap_conserves_energy_plus_work(poured):
    scene = BASE.replace(restitution=1.0, wall_restitution=1.0, friction=0.0, wall_friction=0.0)
    sim = tapdem.Simulation(scene, tapdem.Simulation.restore(BASE, *poured).positions)
    _, gained, work = tap_and_check(sim, relax_time=0.05)
    assert gained == pytest.approx(work, rel=1e-3)   # nothing dissipates: E gained = work done


@pytest.mark.parametrize("mu", [0.0, 0.01, 1.0, 10.0])
def test_friction_extremes(mu, poured):
    scene = BASE.replace(friction=mu, wall_friction=mu)
    sim = tapdem.Simulation.restore(scene, *poured, allow=("friction", "wall_friction"))
    tap_and_check(sim)


@pytest.mark.parametrize("gamma", [0.1, 1.0, 10.0, 20.0])
def test_tap_intensity_extremes(gamma, poured):
    # a sphere kicked by the floor can leave at up to ~2 v_amp: at Gamma = 20 (v_amp = 2.1 m/s)
    # it rises ~0.9 m, so ycell must be taller than the 1 m of the other cases
    scene = BASE.replace(box=(0.12, 2.5, 0.12)) if gamma > 10 else BASE
    sim = tapdem.Simulation.restore(scene, *poured, allow=("box",))   # a taller box on purpose
    rec, gained, work = tap_and_check(sim, gamma=gamma, relax_time=0.4 if gamma >= 10 else 0.15)
    if gamma < 1.0:
        # below 1 g the floor never pulls away from the bed: it barely moves
        assert rec.sq_disp_y < (1e-3 * 0.02) ** 2


@pytest.mark.parametrize("factor", [0.01, 100.0])
def test_stiffness_extremes(factor, poured):
    scene = BASE.replace(normal_stiffness=BASE.normal_stiffness * factor,
                         wall_normal_stiffness=BASE.wall_normal_stiffness * factor)
    # from the poured positions: the contacts reload with the new stiffness within a few steps
    sim = tapdem.Simulation(scene, tapdem.Simulation.restore(BASE, *poured).positions)
    tap_and_check(sim, relax_time=0.05)


def test_smallest_accepted_steps_per_collision_is_stable_and_one_less_is_refused():
    p_min = 13   # the stability rule omega*dt <= 2/sqrt(6) for the thesis contacts (docs/model.md)
    scene = BASE.replace(steps_per_collision=p_min)
    sim = tapdem.Simulation(scene)
    assert sim.pour(seed=4, max_time=1.5).at_rest
    tap_and_check(sim, relax_time=0.05)
    with pytest.raises(tapdem.InputError, match=r"steps_per_collision \(ntcol\) = 12 is too small to be stable"):
        BASE.replace(steps_per_collision=p_min - 1)
