"""tapdem.studies.bench.rest_fractions: the fraction of spheres at rest through one tap cycle of a settled
bed, and the share of the cycle's particle-steps spent on them (the most that sleeping spheres could
skip, measured on the thesis bed with `tapdem bench --rest-fractions`: docs/performance.md). Here on a small bed."""

from __future__ import annotations

import numpy as np
import pytest

import tapdem
from tapdem.studies.bench import rest_fractions, rest_fractions_table

SCENE = tapdem.Scene(n_particles=144, box=(0.12, 0.4, 0.12), friction=0.1, wall_friction=0.3,
                     relaxation_time=0.12, gamma=3.0)
C = (1e-3, 1e-2, 1e-1)


@pytest.fixture(scope="module")
def settled():
    sim = tapdem.Simulation.on_lattice(SCENE)
    sim.step(90000)                          # 0.6 s: fallen from the lattice and settled
    arrays, meta = sim.checkpoint()
    sim.close()
    return arrays, meta


@pytest.fixture(scope="module")
def result(settled):
    arrays, meta = settled
    return rest_fractions(SCENE, arrays, meta, thresholds=C, log=lambda *a: None)


def _at_rest(sim, c):
    """Independently: speed below c sqrt(g d) and spin below c sqrt(g d) / R."""
    r = sim.radii
    scale = np.sqrt(9.81 * 2 * r)
    speed = np.linalg.norm(sim.velocities, axis=1)
    spin = np.linalg.norm(sim.angular_velocities, axis=1)
    return np.mean((speed < c * scale) & (spin < c * scale / r))


def test_samples_cover_the_cycle_every_hundredth_of_a_second(result):
    t = np.asarray(result["times"])
    assert t[0] == 0.0
    assert np.allclose(np.diff(t)[:-1], result["interval"], rtol=0, atol=1e-9)
    assert abs(result["interval"] - 0.01) < result["dt"]
    assert t[-1] == pytest.approx(SCENE.tap_duration + SCENE.relaxation_time, abs=2 * result["dt"])


def test_settled_bed_rests_and_a_struck_bed_moves(result):
    rest = result["at_rest"]
    assert rest["0.1"][0] > 0.9, "the settled bed should be at rest before the tap"
    # 0.02 s in, the floor carries the whole bed up at ~0.3 m/s, far above 1e-1 sqrt(g d) = 0.044 m/s
    k = int(round(0.02 / result["interval"]))
    assert rest["0.1"][k] < 0.05


def test_fractions_grow_with_the_threshold_and_rest_to_the_end_is_a_subset(result):
    for a, b in zip(["0.001", "0.01"], ["0.01", "0.1"]):
        assert np.all(np.asarray(result["at_rest"][a]) <= np.asarray(result["at_rest"][b]))
        assert result["share"][a] <= result["share"][b]
    for k in result["at_rest"]:
        rest, end = np.asarray(result["at_rest"][k]), np.asarray(result["at_rest_to_the_end"][k])
        assert np.all(end <= rest)
        assert np.all(np.diff(end) >= 0), "at rest until the end can only grow with time"
        assert end[-1] == rest[-1]
        assert np.all(np.asarray(result["slow"][k]) >= rest)    # speed alone is the weaker test
        assert 0.0 <= result["share_to_the_end"][k] <= result["share"][k] <= 1.0


def test_the_last_sample_is_the_state_at_the_end_of_the_cycle(settled, result):
    arrays, meta = settled
    sim = tapdem.Simulation.restore(SCENE, arrays, meta)
    start = sim.step_count
    sim.tap(relax=tapdem.RelaxPolicy())
    assert result["steps"] == sim.step_count - start
    for c in C:
        assert result["at_rest"][str(c)][-1] == _at_rest(sim, c)
    sim.close()


def test_table_lists_samples_and_shares(result):
    text = rest_fractions_table(result, every=5)
    lines = text.splitlines()
    assert lines[-1].startswith("| share of the particle-steps")
    assert len(lines) == 2 + len(range(0, len(result["times"]), 5)) + (1 if (len(result["times"]) - 1) % 5 else 0) + 1
