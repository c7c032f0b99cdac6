"""OpenMP threads in the core (docs/performance.md, "Threads").

With one thread the core runs its one-thread code (test_reference.py and test_kernel.py hold it to
the stored runs and the reference loop). With more, the pair kernel, the integration and the table
rebuild run on shares of the work: the same physics, every run the same bit for bit for a given
count whatever the shares, and a restore continues bit for bit. Bad counts are refused with an
error naming ``threads``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tapdem
from tapdem import _backend, _buildinfo
from tapdem.errors import InputError
from tapdem.experiment import Run, RunOptions
from tapdem.runfile import open_run

needs_openmp = pytest.mark.skipif(_buildinfo.OPENMP != "enabled", reason="this build has no OpenMP")

#: a small bed with friction on both kinds of contact
SCENE = tapdem.Scene(n_particles=144, box=(0.12, 0.4, 0.12), friction=0.1, wall_friction=0.3,
                     steps_per_collision=tapdem.THESIS_STEPS_PER_COLLISION)


@pytest.fixture(scope="module")
def fallen():
    """(scene, checkpoint arrays, meta) of SCENE fallen from its lattice and struck by the floor:
    hundreds of contacts, loaded tangentially, the floor moving."""
    sim = tapdem.Simulation.on_lattice(SCENE)
    sim.step(60000)                          # 0.4 s: fallen and piled on the floor
    sim.start_tap("vertical")
    sim.step(200)                            # the floor has just struck the bed
    arrays, meta = sim.checkpoint()
    sim.close()
    return SCENE, arrays, meta


def _continue(scene, arrays, meta, threads, steps, msd=None):
    """The checkpoint arrays after `steps` steps on `threads` threads, the threads that ran the
    pair kernel and the table rebuilds so far; with a list `msd`, the MSD sums are appended to it."""
    sim = tapdem.Simulation.restore(scene, arrays, meta, threads=threads)
    if msd is not None:
        sim.enable_msd()
    sim.step(steps)
    out, _ = sim.checkpoint()
    team = _backend.threads()[1]
    rebuilds = sim.scalars()["table_rebuilds"]
    if msd is not None:
        msd.append(sim.msd_sums)
    sim.close()
    return out, team, rebuilds


def _same(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@needs_openmp
def test_two_threads_repeat_bit_for_bit_and_run_on_two_threads(fallen):
    scene, arrays, meta = fallen
    a, team, _ = _continue(scene, arrays, meta, 2, 1500)
    b, _, _ = _continue(scene, arrays, meta, 2, 1500)
    assert team == 2, "the pair kernel should have run on two threads"
    _same(a, b)


@needs_openmp
def test_two_threads_resume_bit_for_bit(fallen):
    """A run on two threads, checkpointed half way and restored, ends as the run without a break."""
    scene, arrays, meta = fallen
    whole, _, _ = _continue(scene, arrays, meta, 2, 1200)
    sim = tapdem.Simulation.restore(scene, arrays, meta, threads=2)
    sim.step(600)
    mid_arrays, mid_meta = sim.checkpoint()
    sim.close()
    rest, _, _ = _continue(scene, mid_arrays, mid_meta, 2, 600)
    _same(whole, rest)


@needs_openmp
def test_how_the_work_is_shared_changes_nothing(fallen):
    """The threads' shares are cut by their measured speeds (docs/performance.md, "Threads"), so
    they differ from run to run; the run must not. Three threads cut the same bed quite otherwise
    than two (and more than 64 steps cut it again, time and again): through rebuilds and the
    floor's stroke, every array ends the same bit for bit."""
    scene, arrays, meta = fallen
    two, _, rebuilds = _continue(scene, arrays, meta, 2, 1500)
    three, team, _ = _continue(scene, arrays, meta, 3, 1500)
    assert team == 3 and rebuilds > 0
    _same(two, three)


def test_one_thread_is_the_default(fallen):
    scene, arrays, meta = fallen
    sim = tapdem.Simulation.restore(scene, arrays, meta)
    assert sim.threads == 1 and _backend.threads()[0] == 1
    sim.step(300)
    default, _ = sim.checkpoint()
    sim.close()
    one, _, _ = _continue(scene, arrays, meta, 1, 300)
    _same(default, one)


CASES = {
    "periodic, tapped": dict(),
    "solid-moving walls": dict(lateral_walls="solid-moving"),
    "slope unloading": dict(slope_mode=True),
    "no friction": dict(friction=0.0, wall_friction=0.0),
}


@needs_openmp
@pytest.mark.parametrize("case", sorted(CASES))
def test_two_threads_agree_with_one_over_a_step(case):
    """The same physics on two threads: from one state, one step gives the forces, torques and
    contact histories of one thread to rounding, and the same contacts and table."""
    scene = SCENE.replace(**CASES[case])
    sim = tapdem.Simulation.on_lattice(scene)
    sim.step(60000)
    sim.start_tap("vertical")
    sim.step(200)
    arrays, meta = sim.checkpoint()
    sim.close()
    one, _, _ = _continue(scene, arrays, meta, 1, 1)
    two, team, _ = _continue(scene, arrays, meta, 2, 1)
    assert team == 2
    hist1, hist2 = one["core/pair_history"], two["core/pair_history"]
    assert (hist1[0] > 0).sum() > 100, "the bed should have many contacts"
    np.testing.assert_array_equal(two["core/positions"], one["core/positions"])
    for key in ("core/forces", "core/torques"):
        scale = max(np.abs(one[key]).max(), 1e-300)
        np.testing.assert_allclose(two[key], one[key], rtol=0, atol=1e-11 * scale, err_msg=key)
    if not CASES[case]:
        assert np.abs(one["core/torques"]).max() > 0
    for row in range(hist1.shape[0]):
        scale = max(np.abs(hist1[row]).max(), 1e-300)
        np.testing.assert_allclose(hist2[row], hist1[row], rtol=0, atol=1e-10 * scale, err_msg=f"history {row}")
    np.testing.assert_array_equal(two["core/pair_direction"], one["core/pair_direction"])
    np.testing.assert_array_equal(two["core/table_partner"], one["core/table_partner"])


@needs_openmp
def test_two_threads_rebuild_the_same_table_and_follow_one(fallen):
    """Through table rebuilds and inner-list remakes during the strike, two threads build the
    same Verlet table as one and stay on its trajectory (to rounding: 1e-9 m); their MSD sums,
    added share by share, agree to rounding."""
    scene, arrays, meta = fallen
    msd = []
    one, _, reb1 = _continue(scene, arrays, meta, 1, 1500, msd)
    two, _, reb2 = _continue(scene, arrays, meta, 2, 1500, msd)
    start = tapdem.Simulation.restore(scene, arrays, meta)
    reb0 = start.scalars()["table_rebuilds"]
    start.close()
    assert reb1 == reb2 and reb1 > reb0, "the table should have been rebuilt during the strike"
    np.testing.assert_array_equal(two["core/table_partner"], one["core/table_partner"])
    np.testing.assert_array_equal(two["core/table_first"], one["core/table_first"])
    np.testing.assert_allclose(two["core/positions"], one["core/positions"], rtol=0, atol=1e-9)
    assert np.all(msd[0] > 0)
    np.testing.assert_allclose(msd[1], msd[0], rtol=1e-12)


#: sleeping spheres on (docs/model.md §10.1): a small poured bed, taps at Gamma = 2 with long
#: enough relaxations (0.18 s) for a quarter of the sphere-steps to be asleep (p = 20, the default)
SLEEPY = tapdem.Scene(n_particles=64, box=(0.08, 0.3, 0.08), friction=0.1, wall_friction=0.3,
                      sleep_speed=0.05, sleep_time=0.002, settle_time=1.0)


@pytest.fixture(scope="module")
def poured_sleepy():
    sim = tapdem.Simulation(SLEEPY)
    sim.pour(seed=1)                           # settles until every sphere is at rest, asleep
    arrays, meta = sim.checkpoint()
    sim.close()
    return arrays, meta


def _asleep(sim) -> np.ndarray:
    """Per sphere (original order): asleep or not (the checkpoint's sleep state is by slot)."""
    ck = sim.checkpoint()[0]
    flags = np.zeros(sim.n_particles, dtype=bool)
    flags[ck["core/slot_particle"] - 1] = ck["core/sleep_state"][1] == 1
    return flags


def _taps_with_sleep(arrays, meta, threads):
    """Two taps of SLEEPY on `threads` threads: the tap records; the sleeping count every 1500
    steps; the spheres that moved in a step although asleep at its start, over 200 single steps
    once 10 or more sleep; the final checkpoint; the threads that ran the pair kernel."""
    sim = tapdem.Simulation.restore(SLEEPY, arrays, meta, threads=threads)
    recs, counts, moved, watched = [], [], [], 0
    for _ in range(2):
        sim.begin_tap(gamma=2.0, relax=tapdem.THESIS_RELAX, relax_time=0.18)
        while not sim.advance(1500):
            counts.append(int(sim.scalars()["sleeping"]))
            if counts[-1] >= 10 and not watched:
                for _ in range(200):
                    was, before = _asleep(sim), sim.positions
                    sim.advance(1)
                    watched += int(was.sum())
                    moved += np.flatnonzero(was & np.any(sim.positions != before, axis=1)).tolist()
        recs.append(sim.finish())
    out = sim.checkpoint()[0]
    team = _backend.threads()[1]
    sim.close()
    return recs, counts, (moved, watched), out, team


@needs_openmp
def test_sleeping_spheres_on_two_and_three_threads_follow_one_thread(poured_sleepy):
    """Sleeping spheres (the masked kick of each thread's share, the pair kernel's threads
    passing over pairs of two sleeping spheres) at 1, 2 and 3 threads, through two taps in which
    spheres wake (every sphere at the floor's stroke) and fall asleep again (a quarter of the
    sphere-steps of each tap are asleep, every sphere by its end):

    - 2 and 3 threads, which cut the shares otherwise, are the same run bit for bit (as without
      sleep: test_how_the_work_is_shared_changes_nothing): every tap record, the sleeping count
      every 1500 steps, every array of the final checkpoint;
    - a sphere asleep at the start of a step does not move in it, to the last bit, on every
      count (over 200 single steps once ten or more sleep);
    - the statistics of 2 threads are those of one thread: nu per tap within 1e-3 (the nu of
      this bed after two taps varies by 0.01 from pour to pour) and the mean fraction asleep per
      tap within 0.02. The code promises agreement to rounding only; here they came out equal.

    Seen to catch, on 2026-12-24, each in the threaded runs only (the one-thread run is
    untouched): the threaded kick integrating sleeping spheres (kick_drift in place of the
    masked kick in kick_threaded), and the threaded masked kick given another share's mask
    (awake_r(1:hi-lo+1) for awake_r(lo:hi)). In both, sleeping spheres, whose contacts are not
    evaluated, fall into their neighbours, and the two-thread run blows up in the second tap or
    the first (NumericalError: a sphere leaves the box through the top)."""
    arrays, meta = poured_sleepy
    runs = {t: _taps_with_sleep(arrays, meta, t) for t in (1, 2, 3)}
    recs1, counts1, _, _, _ = runs[1]
    assert max(counts1) > 20 and min(counts1) == 0, f"setup: spheres should sleep and wake: {counts1}"
    assert all(r.asleep_fraction > 0.1 for r in recs1), [r.asleep_fraction for r in recs1]
    for t, (recs, counts, (moved, watched), _, team) in runs.items():
        assert team == t or t == 1
        assert watched > 2000, f"setup: {watched} sphere-steps asleep watched"
        assert not moved, f"{t} threads: spheres {sorted(set(moved))} moved in a step they began asleep"
    recs2, counts2, _, out2, _ = runs[2]
    recs3, counts3, _, out3, _ = runs[3]
    assert counts2 == counts3
    for a, b in zip(recs2, recs3):
        np.testing.assert_equal({k: v for k, v in a.as_row().items() if k != "wall_seconds"},
                                {k: v for k, v in b.as_row().items() if k != "wall_seconds"})   # NaN == NaN
    _same(out2, out3)
    for a, b in zip(recs1, recs2):
        assert b.solids_fraction == pytest.approx(a.solids_fraction, abs=1e-3)
        assert b.asleep_fraction == pytest.approx(a.asleep_fraction, abs=0.02)
    identical = all(a.solids_fraction == b.solids_fraction for a, b in zip(recs1, recs2))
    print(f"sleeping spheres: 1 and 2 threads {'bit for bit the same' if identical else 'within the tolerances'}")


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2", True, None, 10**6])
def test_bad_thread_counts_are_refused(bad):
    with pytest.raises(InputError, match="threads"):
        tapdem.Simulation(SCENE, threads=bad)
    with pytest.raises(InputError, match="threads"):
        RunOptions(threads=bad)


def test_the_core_refuses_bad_counts_itself():
    for bad in (0, -3, 100000):
        with pytest.raises(InputError, match="threads"):
            _backend.set_threads(bad)
    _backend.set_threads(1)


def _cli(*args):
    cmd = [sys.executable, "-c", "import sys, tapdem.cli; sys.exit(tapdem.cli.main())", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=dict(os.environ, OMP_NUM_THREADS="1"))


@pytest.mark.parametrize("command, bad", [("run", "0"), ("run", "two"), ("bench", "1.5"), ("bench", "5000")])
def test_cli_refuses_bad_thread_counts(command, bad, tmp_path):
    scene = tmp_path / "s.in"
    SCENE.to_namelist(scene)
    args = {"run": ["run", scene, "-o", tmp_path / "x.h5", "--taps", "1", "--threads", bad],
            "bench": ["bench", "--threads", "1", bad]}[command]
    res = _cli(*args)
    assert res.returncode == 2, res.stderr
    assert "threads" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "x.h5").exists()


@needs_openmp
def test_run_records_its_threads_and_resume_keeps_them(tmp_path):
    scene = SCENE.replace(settle_time=0.1, relaxation_time=0.01, seed=3, n_particles=64, box=(0.1, 0.3, 0.1))
    path = tmp_path / "t.h5"
    with Run.create(scene, path, options=RunOptions(snapshot_every=0)) as run:
        assert run.sim.threads == 1
    with open_run(path) as r:
        assert r.provenance["option_threads"] == "1"
    with Run.resume(path, threads=2) as run:
        assert run.sim.threads == 2
        run.run(1)
    with Run.resume(path) as run:
        assert run.sim.threads == 2 and run.options.threads == 2


def _sim_exe():
    found = shutil.which("tapdem-sim")
    if found is None:
        builds = sorted(Path(__file__).resolve().parents[1].glob("build/*/tapdem-sim"))
        found = str(builds[-1]) if builds else None
    if found is None:
        pytest.skip("tapdem-sim not found")
    return found


@needs_openmp
def test_tapdem_sim_threads_repeat_bit_for_bit_and_bad_counts_are_refused(tmp_path):
    exe = _sim_exe()
    demo = Path(__file__).resolve().parents[1] / "inputs" / "demo.in"
    outs = []
    for k in range(2):
        prefix = tmp_path / f"r{k}"
        proc = subprocess.run([exe, str(demo), "nrcg=1", "t2move=0.02", "tpour=0.05", "--threads", "2",
                               "-o", str(prefix)], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        assert "threads 2" in proc.stdout
        outs.append((prefix.with_suffix(".taps").read_text(), prefix.with_suffix(".restart").read_bytes()))
    assert outs[0] == outs[1]
    for bad in ("0", "-1", "2.5", "x", "2000"):
        proc = subprocess.run([exe, str(demo), "--threads", bad, "-o", str(tmp_path / "bad")],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2
        assert "tapdem-sim: error: option --threads: threads must be an integer from 1 to 1024" in proc.stderr
