"""Deactivation of resting spheres ("sleep", docs/model.md §10.1): a knob of the scene, off by default.

A sphere whose speed and R times its spin, and those of its contact partners, stay below
c sqrt(|g| d_max) (c = ``sleep_speed``) for ``sleep_time`` sleeps: it is not integrated (its position
stays bit for bit, v = w = 0), and its contacts with other sleeping spheres and the still floor are
not evaluated, their histories kept. It wakes when an awake sphere above the threshold touches it,
when it loses a contact or has none left, and when a boundary moves (a tap). Each test below is
small (one to twelve spheres) and fails on a named wrong implementation (the report of the branch
that added them lists which).
"""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

import tapdem
from tapdem import _buildinfo
from tapdem.errors import InputError
from tapdem.simulation import SERIES_DTYPES, series_dtypes

from conftest import REPO

R = 0.01
#: one sphere or a few in a periodic box, lossy contacts (they settle in a few bounces)
BASE = tapdem.Scene(n_particles=1, box=(0.1, 0.3, 0.1), restitution=0.3, wall_restitution=0.3)
SLEEPY = BASE.replace(sleep_speed=0.01)


def threshold(scene: tapdem.Scene) -> float:
    """c sqrt(|g| d_max) [m/s] for spheres of radius R."""
    return scene.sleep_speed * math.sqrt(scene.g * 2.0 * R)


def state(sim: tapdem.Simulation) -> dict[str, np.ndarray]:
    return sim.checkpoint()[0]


def asleep(sim: tapdem.Simulation) -> np.ndarray:
    """Per sphere: 1 asleep, 0 awake (the checkpoint's sleep state)."""
    return state(sim)["core/sleep_state"][1].copy()


def assert_same_state(a: dict, b: dict, what: str) -> None:
    """Every checkpoint array equal bit for bit; of the wall lists, the entries in use (int
    scalars 15-19 are their lengths; the rest of the array is not written). The record of the
    scene (core/scene_record) is left out: it differs whenever the scenes do."""
    assert a.keys() == b.keys()
    for k in a:
        if k == "core/scene_record":
            continue
        if k == "core/wall_list":
            for w in range(5):
                m = int(a["core/int_scalars"][14 + w])
                assert np.array_equal(a[k][:m, w], b[k][:m, w]), f"{what}: wall list {w} differs"
        else:
            assert np.array_equal(a[k], b[k]), f"{what}: {k} differs"


# ------------------------------------------------------------------------------------------------
# the knob off, its parameters and bad values


def test_off_by_default_and_bit_identical_to_a_scene_without_it():
    """sleep_speed = 0 is the scene without the knob: the same namelist text (the knob is not
    written at its default), and the same state bit for bit after a fall onto the floor and a
    sphere; sleep_time changes nothing while sleep_speed is 0."""
    plain = BASE.replace(n_particles=2)
    off = plain.replace(sleep_speed=0.0)
    assert tapdem.Scene().to_namelist_text() == tapdem.Scene(sleep_speed=0.0).to_namelist_text()
    assert "sleep" not in tapdem.Scene().to_namelist_text()
    assert off.to_namelist_text() == plain.to_namelist_text()
    pos = [[0.05, 0.011, 0.05], [0.053, 0.04, 0.05]]
    out = []
    for scene in (plain, off, plain.replace(sleep_time=0.001)):
        sim = tapdem.Simulation(scene, positions=pos)
        sim.step(40000)                       # 0.09 s: fallen, bounced, piled
        out.append(state(sim))
        assert sim.scalars()["sleeping"] == 0
        sim.close()
    assert_same_state(out[0], out[1], "sleep_speed = 0")
    assert_same_state(out[0], out[2], "sleep_time with sleep_speed = 0")


def test_knob_round_trips_through_the_namelist():
    scene = tapdem.Scene(sleep_speed=0.02, sleep_time=0.01)
    text = scene.to_namelist_text()
    assert "&var sleepv = 0.02 " in text and "&var sleept = 0.01 " in text
    assert tapdem.Scene.from_namelist_text(text) == scene
    assert series_dtypes(tapdem.Scene()) == SERIES_DTYPES and "asleep_fraction" not in SERIES_DTYPES
    assert "asleep_fraction" in series_dtypes(scene)


@pytest.mark.parametrize("kwargs, message", [
    (dict(sleep_speed=1.0), r"sleep_speed \(sleepv\): must be in \[0, 1\)"),
    (dict(sleep_speed=-0.01), r"sleep_speed \(sleepv\): must be in \[0, 1\)"),
    (dict(sleep_time=0.0), r"sleep_time \(sleept\): must be > 0"),
    (dict(sleep_time=-1.0), r"sleep_time \(sleept\): must be > 0"),
    (dict(sleep_speed="fast"), r"sleep_speed: expected a real number"),
])
def test_bad_values_are_refused(kwargs, message):
    with pytest.raises(InputError, match=message):
        tapdem.Scene(**kwargs)


def _sim_exe() -> Path | None:
    import shutil
    found = shutil.which("tapdem-sim")
    return Path(found) if found else None


def test_bad_values_refused_by_tapdem_sim(tmp_path):
    exe = _sim_exe()
    if exe is None:
        pytest.skip("tapdem-sim not on PATH")
    demo = REPO / "inputs" / "demo.in"
    bad = tmp_path / "bad.in"
    lines = demo.read_text().splitlines()
    lines.insert(3, "&var sleepv = 1.5 /sleep threshold")   # after the two title lines and the first record
    bad.write_text("\n".join(lines) + "\n")
    n = 4
    for args, where in (([bad], f"line {n}"), ([demo, "sleept=0"], "override 1")):
        proc = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=30, cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        err = [ln for ln in proc.stderr.splitlines() if ln.startswith("tapdem-sim: error: ")]
        assert len(err) == 1, proc.stderr
        name = "sleep_speed (sleepv)" if where.startswith("line") else "sleep_time (sleept)"
        assert name in err[0] and where in err[0], err[0]


# ------------------------------------------------------------------------------------------------
# one sphere dropped on the floor


def test_dropped_sphere_sleeps_only_after_sleep_time_of_slow_contact():
    """A sphere dropped 2 mm onto the floor bounces, settles and then sleeps: not before it has
    been slow and in contact for sleep_time (the velocity also passes through zero in contact at
    the deepest point of each bounce, which must not put it to sleep), and promptly after. Asleep,
    its position is fixed bit for bit and v = w = 0."""
    scene = SLEEPY
    thr = threshold(scene)
    sim = tapdem.Simulation(scene, positions=[[0.05, R + 0.002, 0.05]])
    chunk = 10
    t_fast = 0.0                  # last sample moving above the threshold
    landings, in_contact, t_sleep = 0, False, None
    while sim.time < 0.2:
        sim.step(chunk)
        y, v = sim.positions[0, 1], sim.velocities[0]
        touching = y < R
        landings += touching and not in_contact
        in_contact = touching
        if sim.scalars()["sleeping"] == 1:
            t_sleep = sim.time
            break
        if np.linalg.norm(v) >= thr:
            t_fast = sim.time
    assert landings >= 3, "setup: the sphere should bounce a few times"
    assert t_sleep is not None, "the sphere never fell asleep"
    slow_for = t_sleep - t_fast
    assert slow_for >= scene.sleep_time - chunk * sim.dt, f"asleep after {slow_for:.5f} s of slow contact"
    assert slow_for <= scene.sleep_time + 200 * sim.dt, f"asleep only after {slow_for:.5f} s of slow contact"
    x0 = sim.positions.copy()
    sim.step(5000)
    assert np.array_equal(sim.positions, x0)
    assert np.all(sim.velocities == 0.0) and np.all(sim.angular_velocities == 0.0)
    assert sim.scalars()["sleeping"] == 1 and sim.kinetic_energy == 0.0
    sim.close()


# ------------------------------------------------------------------------------------------------
# a column of two spheres: the partner rule, kept histories, no evaluation


def _column(scene, spin=0.0):
    """A on the floor, B on A, exactly above (the contact normal is exactly vertical); B spins
    about the vertical at R w = spin."""
    pos = [[0.05, R, 0.05], [0.05, 3 * R, 0.05]]
    return tapdem.Simulation(scene, positions=pos, angular_velocities=[[0, 0, 0], [0, spin / R, 0]])


def test_sphere_under_a_moving_one_does_not_sleep():
    """B spins about the vertical on top of A: the spin slips nothing at their contact (normal
    vertical), so A settles, slow, while B stays above the threshold forever. A must not sleep
    under it, not even for one step (B touching it would wake it at the next: the sum over the steps
    of the spheres asleep tells); without the spin both sleep (the same column, the control)."""
    scene = SLEEPY.replace(n_particles=2)
    sim = _column(scene, spin=20 * threshold(scene))
    sim.step(40000)                           # 0.09 s: settled after about 0.03 s
    assert sim.scalars()["asleep_particle_steps"] == 0, "a sphere slept under a moving one"
    v = sim.velocities
    assert np.linalg.norm(v[0]) < threshold(scene) / 10, "setup: A should be at rest"
    assert R * np.linalg.norm(sim.angular_velocities[1]) > 10 * threshold(scene), "setup: B should spin"
    sim.close()
    sim = _column(scene)
    sim.step(40000)
    assert sim.scalars()["sleeping"] == 2, "the control column should sleep"
    sim.close()


@pytest.mark.parametrize("kernel, inner, threads", [
    ("fused", True, 1), ("fused", False, 1), ("reference", True, 1),
    pytest.param("fused", True, 2, marks=pytest.mark.skipif(_buildinfo.OPENMP != "enabled",
                                                           reason="this build has no OpenMP")),
])
def test_sleeping_pile_keeps_its_histories_and_is_not_evaluated(kernel, inner, threads):
    """Once both spheres of a column sleep, nothing of them changes: positions, the pair and floor
    histories (kept, not erased: a sleeping pair still touches) stay bit for bit, and none of their
    contacts is evaluated, so their forces are zero (a sleeping sphere's force holds only what awake
    partners put on it). A third sphere, C, spins about the vertical on the floor far away and never
    sleeps, so the forces are evaluated at every step. In each pair loop: the fused kernel over its
    inner list and over the whole table, the reference loop, the threaded kernel (p = 10 and a
    shorter sleep_time keep the test short)."""
    scene = SLEEPY.replace(n_particles=3, friction=0.1, wall_friction=0.3, steps_per_collision=10, sleep_time=0.002)
    pos = [[0.05, R, 0.05], [0.05, 3 * R, 0.05], [0.01, R, 0.01]]
    spin = 20 * threshold(scene) / R
    sim = tapdem.Simulation(scene, positions=pos, angular_velocities=[[0, 0, 0], [0, 0, 0], [0, spin, 0]],
                            threads=threads)
    try:
        sim._set_pair_kernel(kernel)
        sim._set_inner_list(inner)
        sim.step(10000)
        assert list(asleep(sim)) == [1, 1, 0]
        a = state(sim)
        assert a["core/pair_history"][0, 0] > 0 and a["core/wall_history"][0, 0, 0] > 0
        sim.step(5000)
        b = state(sim)
        assert a["core/table_partner"].tolist() == [2], "setup: the table should hold the column's pair only"
        assert np.array_equal(a["core/pair_history"], b["core/pair_history"])
        for k in ("positions", "wall_history", "half_step_velocities", "half_step_spins", "sleep_state"):
            assert np.array_equal(a["core/" + k][..., :2], b["core/" + k][..., :2]), k
        assert np.all(sim.forces[:2] == 0.0) and np.all(sim.torques[:2] == 0.0)
        assert sim.forces[2, 1] > 0, "setup: C's floor contact is evaluated"
    finally:
        sim._set_pair_kernel("fused")
        sim._set_inner_list(True)
        sim.close()


# ------------------------------------------------------------------------------------------------
# waking


def _impact(scene, steps_after):
    """A rests on the floor; B falls from 9 cm onto it, 0.3 R off its axis. Returns the samples
    (t, v_A, v_B, A asleep) every 20 steps from t = 0.11 s (before the impact, about 0.135 s)."""
    pos = [[0.05, R, 0.05], [0.05 + 0.3 * R, 0.1, 0.05]]
    sim = tapdem.Simulation(scene, positions=pos)
    sim.step(int(0.11 / sim.dt))
    out = []
    for _ in range(steps_after // 20):
        sim.step(20)
        out.append((sim.time, sim.velocities[0].copy(), sim.velocities[1].copy(), int(asleep(sim)[0])))
    sim.close()
    return out


def test_impact_wakes_the_hit_sphere_and_matches_the_run_without_sleep():
    """A sleeps when B hits it; it wakes at once and is pushed into the floor and sideways. The
    rebound matches the run without sleep: A asleep acts as a fixed body for one step and had v = 0
    instead of its residual oscillation (below the threshold, 4.4e-3 m/s). Measured 10 ms after the
    impact (B at 0.24 m/s): B's velocity differs by 9.2e-5 of B's speed, A's by 1.4e-4 of it. The
    bound, 1e-3 of B's speed for both, leaves a margin of 7 to 10."""
    scene = SLEEPY.replace(n_particles=2)
    on = _impact(scene, 12000)
    off = _impact(scene.replace(sleep_speed=0.0), 12000)
    assert on[0][3] == 1, "setup: A should sleep before the impact"
    hit = next(k for k, s in enumerate(off) if np.linalg.norm(s[1]) > 0.01)   # A moves: B has hit it
    woken = [s for s in on[hit:hit + 5] if s[3] == 0]
    assert woken, "A did not wake when B hit it"
    assert np.linalg.norm(on[hit + 2][1]) > 0.01, "A did not move when hit"
    k = hit + int(0.01 / (20 * scene.dt))
    _, va_on, vb_on, _ = on[k]
    _, va_off, vb_off, _ = off[k]
    size = np.linalg.norm(vb_off)
    assert size > 0.1, "setup: B should be rebounding"
    assert np.linalg.norm(vb_on - vb_off) < 1e-3 * size
    assert np.linalg.norm(va_on - va_off) < 1e-3 * size


def test_support_removed_wakes_the_sphere_and_it_falls():
    """B sleeps on A1 and A2 (solid walls hold them); A1 is taken away (moved 3 R along z in the
    checkpoint, awake, at rest): B has lost a contact but still touches A2, so it wakes and falls
    into the gap. (A sphere that sleeps cannot move: the one taken away is made awake.)"""
    scene = SLEEPY.replace(n_particles=3, box=(4 * R, 0.1, 0.1), lateral_walls="solid")
    pos = [[R, R, 0.05], [3 * R, R, 0.05], [2 * R, R + math.sqrt(3.0) * R + 1e-5, 0.05]]
    sim = tapdem.Simulation(scene, positions=pos)
    sim.step(40000)
    assert sim.scalars()["sleeping"] == 3, "setup: the pyramid should sleep"
    arrays, meta = sim.checkpoint()
    sim.close()
    y0 = arrays["core/positions"][1, 2]
    arrays["core/positions"][2, 0] += 3 * R      # A1 away: B keeps its contact with A2
    arrays["core/sleep_state"][:, 0] = 0          # A1 awake (v = 0: slow, it wakes nothing by touch)
    sim = tapdem.Simulation.restore(scene, arrays, meta)
    sim.step(10)
    assert asleep(sim)[2] == 0, "B did not wake when its support was removed"
    sim.step(40000)                              # 0.09 s: B rolls off A2 into the gap
    assert sim.positions[2, 1] < y0 - 0.5 * R, "B did not fall"
    sim.close()


def _settled_bed():
    """A lone sphere and a column of two on the floor, lossy, settled and asleep. After a tap the
    lone sphere and the column settle at different times: some spheres sleep while others move."""
    scene = tapdem.Scene(n_particles=3, box=(0.1, 0.2, 0.1), restitution=0.3, wall_restitution=0.3,
                         sleep_speed=0.02, relaxation_time=0.15)
    sim = tapdem.Simulation(scene, positions=[[0.02, R, 0.02], [0.07, R, 0.07], [0.07, 3 * R, 0.07]])
    sim.step(int(0.1 / sim.dt))
    return scene, sim


def test_tap_wakes_every_sphere():
    """A bed asleep; the floor starts to move: every sphere is awake in the tap's first step and
    moves with the floor; in the relaxation they sleep again, which the record reports."""
    scene, sim = _settled_bed()
    assert sim.scalars()["sleeping"] == 3, "setup: the bed should sleep"
    sim.begin_tap()
    sim.advance(1)
    assert sim.scalars()["sleeping"] == 0
    sim.advance(200)
    assert np.all(sim.velocities[:, 1] > 0.01), "the spheres should move up with the floor"
    while not sim.advance(20000):
        pass
    rec = sim.finish()
    assert 0.0 < rec.asleep_fraction < 1.0
    sim.close()


def _partial_sleep_checkpoint(scene, sim):
    """Begin a tap and advance it into its relaxation until some spheres sleep and some do not."""
    sim.begin_tap()
    while True:
        assert not sim.advance(200), "setup: no moment with some spheres asleep and some awake"
        n = sim.scalars()["sleeping"]
        if sim.scalars()["tap_in_progress"] == 0 and 0 < n < scene.n_particles:
            return sim.checkpoint()


def _finish(sim):
    while not sim.advance(20000):
        pass
    rec = sim.finish()
    out = state(sim)
    sim.close()
    return {k: v for k, v in rec.as_row().items() if k != "wall_seconds"}, out


def assert_same_record(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k


def test_checkpoint_mid_relaxation_with_spheres_asleep_continues_bit_for_bit():
    scene, sim = _settled_bed()
    arrays, meta = _partial_sleep_checkpoint(scene, sim)
    assert arrays["core/sleep_state"][1].sum() > 0
    rec_a, end_a = _finish(sim)
    rec_b, end_b = _finish(tapdem.Simulation.restore(scene, arrays, meta))
    assert_same_record(rec_a, rec_b)
    assert_same_state(end_a, end_b, "restored mid-relaxation")


def test_checkpoint_without_sleep_state_reads_as_every_sphere_awake():
    """A checkpoint written before the sleep state existed has no sleep_state: it restores with
    every sphere awake (counters 0), as a bed without the knob would be."""
    scene, sim = _settled_bed()
    arrays, meta = sim.checkpoint()
    sim.close()
    del arrays["core/sleep_state"]
    sim = tapdem.Simulation.restore(scene, arrays, meta)
    assert sim.scalars()["sleeping"] == 0
    assert not np.any(state(sim)["core/sleep_state"])
    sim.close()


@pytest.mark.skipif(_buildinfo.OPENMP != "enabled", reason="this build has no OpenMP")
def test_two_threads_with_sleep_are_the_same_run_to_run():
    """The settling of the lone sphere and the column on 2 threads (p = 10, a coarser step, so that
    the test stays short), twice: spheres fall asleep and wake at the same steps, and the end states
    are the same bit for bit."""
    scene = tapdem.Scene(n_particles=3, box=(0.1, 0.2, 0.1), restitution=0.3, wall_restitution=0.3,
                         sleep_speed=0.02, sleep_time=0.002, steps_per_collision=10)
    pos = [[0.02, R + 0.001, 0.02], [0.07, R, 0.07], [0.07, 3 * R + 0.002, 0.07]]
    runs = []
    for _ in range(2):
        sim = tapdem.Simulation(scene, positions=pos, threads=2)
        counts = []
        for _ in range(40):
            sim.step(250)
            counts.append(int(sim.scalars()["sleeping"]))
        runs.append((counts, state(sim)))
        sim.close()
    assert runs[0][0] == runs[1][0]
    assert any(0 < c < 3 for c in runs[0][0]) and runs[0][0][-1] == 3, f"setup: {runs[0][0]}"
    assert_same_state(runs[0][1], runs[1][1], "two threads")
