"""Runs end to end: `tapdem run`, the run file, bit-identical resume, SIGKILL / SIGTERM / Ctrl-C,
numerical faults that keep the last good checkpoint, and every bad-input path of the command."""

from __future__ import annotations

import re
import signal
import subprocess
import sys

import numpy as np
import pytest

import tapdem
from tapdem.experiment import Run, RunOptions
from tapdem.runfile import open_run

from conftest import CLI_ENV, run_cli as cli, small_scene

#: 144 spheres in a 6 d x 6 d periodic box, short relaxations: a tap takes about a second
SCENE = small_scene(msd=True, relaxation_time=0.15, seed=5)
N_TAPS = 20
VOLATILE = {"wall_seconds"}  # compute time: the only series that differs between identical runs


def same_series(a: dict, b: dict, n: int) -> None:
    assert set(a) == set(b)
    for name in a:
        if name in VOLATILE:
            continue
        np.testing.assert_array_equal(a[name][:n], b[name][:n], err_msg=name)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """20 uninterrupted taps: (series, final checkpoint arrays, path)."""
    path = tmp_path_factory.mktemp("ref") / "ref.h5"
    with Run.create(SCENE, path, options=RunOptions(snapshot_every=5)) as run:
        run.run(N_TAPS)
    with open_run(path) as r:
        series = {k: np.array(v) for k, v in r.series.items()}
        tap, arrays, meta = r.checkpoint()
    assert tap == N_TAPS
    return series, arrays, path


def final_positions(path) -> np.ndarray:
    with open_run(path) as r:
        tap, arrays, meta = r.checkpoint()
    return arrays["core/positions"], arrays["core/images"], tap


def test_ten_taps_resume_ten_taps_is_twenty_taps_bit_for_bit(reference, tmp_path):
    series, arrays, _ = reference
    path = tmp_path / "split.h5"
    with Run.create(SCENE, path, options=RunOptions(snapshot_every=5)) as run:
        run.run(10)
    with Run.resume(path) as run:
        assert run.n_taps == 10
        run.run(10)
    with open_run(path) as r:
        assert r.n_taps == N_TAPS
        same_series(series, r.series, N_TAPS)
        np.testing.assert_array_equal(r.snapshot_taps, [0, 5, 10, 15, 20])
    pos, img, tap = final_positions(path)
    assert tap == N_TAPS
    np.testing.assert_array_equal(pos, arrays["core/positions"])
    np.testing.assert_array_equal(img, arrays["core/images"])


def test_run_file_contents(reference):
    series, arrays, path = reference
    with open_run(path) as r:
        assert r.n_taps == N_TAPS and r.seed == 5
        assert r.scene == SCENE
        for name in ("solids_fraction", "fill_height", "msd_x", "msd_y", "msd_z", "sq_disp_y", "bulk_movement",
                     "kinetic_energy", "steps", "relax_time", "max_overlap", "coordination"):
            assert len(r.series[name]) == N_TAPS, name
        np.testing.assert_array_equal(r.series["tap"], np.arange(1, N_TAPS + 1))
        # 0.15 s relaxations leave this small bed still moving (KE ~ 1e-2 m g d per sphere), so nu is
        # only roughly that of a packing here; tests/test_reference.py checks settled values
        assert np.all((r.series["solids_fraction"] > 0.5) & (r.series["solids_fraction"] < 0.68))
        assert np.all(r.series["msd_y"] > r.series["msd_x"])
        prov = r.provenance
        for key in ("tapdem_version", "git_commit", "fortran_compiler", "march", "seed", "pour_solids_fraction"):
            assert key in prov, key
        assert prov["tapdem_version"] == tapdem.__version__
        snap = r.snapshot(20)
        assert snap["positions"].shape == (144, 3) and np.all(snap["radii"] == 0.01)
        # the snapshot holds the unwrapped positions of the final state
        img = arrays["core/images"].T
        np.testing.assert_allclose(snap["positions"], arrays["core/positions"].T + img * np.array(SCENE.box),
                                   rtol=0, atol=1e-15)
        nu = snap["local_nu"]
        measured = nu[np.isfinite(nu)]
        assert 0.5 * 144 < measured.size < 144          # the free surface is not measured
        assert 0.5 < measured.mean() < 0.75
        with pytest.raises(KeyError, match="7"):
            r.snapshot(7)


#: run by the subprocesses that stop themselves: tapdem's command line, with a signal sent to
#: itself at a given moment (no wall clock): "tap K C", after the C-th chunk of steps of tap K
#: (mid-tap); "row K", right after tap K's row is written, before its checkpoint
SELF_SIGNAL = """
import os, signal, sys
import tapdem.cli
from tapdem.runfile import RunWriter
from tapdem.simulation import Simulation
signame, where, tap, chunk = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
del sys.argv[1:5]
state = {"tap": 0, "chunks": 0}
def fire():
    os.kill(os.getpid(), getattr(signal, signame))
begin, advance, append = Simulation.begin_tap, Simulation.advance, RunWriter.append_tap
def begin_tap(self, *a, **k):
    state["tap"], state["chunks"] = self.tap_count + 1, 0
    return begin(self, *a, **k)
def advance_(self, *a, **k):
    done = advance(self, *a, **k)
    state["chunks"] += 1
    if where == "tap" and state["tap"] == tap and state["chunks"] == chunk:
        assert not done, "the tap is shorter than that"
        fire()
    return done
def append_tap(self, row):
    append(self, row)
    if where == "row" and row["tap"] == tap:
        fire()
Simulation.begin_tap, Simulation.advance, RunWriter.append_tap = begin_tap, advance_, append_tap
sys.exit(tapdem.cli.main())
"""


def run_stopping_itself(scene_file, path, signame: str, where: str, tap: int, chunk: int = 0):
    args = ["run", scene_file, "-o", path, "--taps", N_TAPS, "--snapshot-every", 5, "--no-progress"]
    return subprocess.run([sys.executable, "-c", SELF_SIGNAL, signame, where, str(tap), str(chunk), *map(str, args)],
                          capture_output=True, text=True, env=CLI_ENV, timeout=600)


def assert_resumes_to_tap_10(path, checkpoint_tap, series, ref_path) -> None:
    """`tapdem run --resume` from the checkpoint to tap 10 gives the uninterrupted run bit for bit:
    the series and the snapshot of tap 10."""
    res = cli("run", "--resume", path, "--taps", 10 - checkpoint_tap, "--no-progress")
    assert res.returncode == 0, res.stderr
    with open_run(path) as r, open_run(ref_path) as ref:
        assert r.n_taps == 10
        same_series(series, r.series, 10)
        np.testing.assert_array_equal(r.snapshot(10)["positions"], ref.snapshot(10)["positions"])


@pytest.mark.parametrize("where, tap, chunk, taps_done, checkpoint_tap", [
    ("tap", 4, 7, 3, 3),        # in the middle of tap 4 (a tap is about 14 chunks of 2000 steps)
    ("row", 5, 0, 5, 4),        # tap 5 is in the file, its checkpoint is not: the resume redoes it
])
def test_sigkill_at_a_seeded_moment_then_resume(where, tap, chunk, taps_done, checkpoint_tap, reference,
                                                scene_file, tmp_path):
    series, _, ref_path = reference
    path = tmp_path / "killed.h5"
    res = run_stopping_itself(scene_file, path, "SIGKILL", where, tap, chunk)
    assert res.returncode == -signal.SIGKILL, res.stderr
    with open_run(path) as r:                   # readable after the crash
        assert r.n_taps == taps_done            # finished taps: every one is intact
        same_series(series, r.series, taps_done)
        # the taps since the last checkpoint are what a kill may cost
        assert r.checkpoint()[0] == checkpoint_tap
    assert_resumes_to_tap_10(path, checkpoint_tap, series, ref_path)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_ctrl_c_checkpoint_mid_tap_and_exit_cleanly(signum, reference, scene_file, tmp_path):
    series, _, ref_path = reference
    path = tmp_path / "stopped.h5"
    res = run_stopping_itself(scene_file, path, signal.Signals(signum).name, "tap", 3, 5)   # mid tap 3
    assert res.returncode == 128 + signum, res.stderr
    assert f"interrupted by {signal.Signals(signum).name}: checkpoint written" in res.stderr
    assert "Traceback" not in res.stderr
    with open_run(path) as r:
        assert r.n_taps == 2
        ck_tap, _, meta = r.checkpoint()
        assert ck_tap == 2 and meta["simulation"]["cycle"]["label"] == 3     # taken in the middle of tap 3
    assert_resumes_to_tap_10(path, 2, series, ref_path)


def test_a_blow_up_names_the_tap_and_keeps_the_last_good_checkpoint(scene_file, tmp_path):
    path = tmp_path / "blown.h5"
    # 3 good taps, then Gamma = 60 throws the bed out through the top of the box (ycell = 0.4 m)
    with Run.create(SCENE, path) as run:
        run.run(3)
    with Run.resume(path) as run:
        run.options = RunOptions(gamma=60.0)
        with pytest.raises(tapdem.NumericalError, match=r"numerical blow-up in tap 4, step \d+ of the tap .*"
                                                        r"particle \d+ left the box through the top"):
            run.run(2)
    with open_run(path) as r:
        assert r.n_taps == 3
        assert r.checkpoint()[0] == 3
    with Run.resume(path) as run:               # the last good checkpoint still resumes
        run.run(1)
        assert run.n_taps == 4
    # the command line reports it with exit status 3
    res = cli("run", scene_file, "-o", tmp_path / "blown2.h5", "--taps", 2, "--gamma", 60, "--no-progress")
    assert res.returncode == 3, res.stderr
    assert "tapdem: error: numerical blow-up in tap 1" in res.stderr and "Traceback" not in res.stderr


def test_progress_bar_shows_tap_nu_and_seconds_per_tap(scene_file, tmp_path):
    res = cli("run", scene_file, "-o", tmp_path / "p.h5", "--taps", 2)
    assert res.returncode == 0, res.stderr
    assert re.search(r"tap 2, nu 0\.\d{4}, \d+\.\d s/tap", res.stderr), res.stderr
    assert "poured: nu = 0." in res.stderr


def test_the_relaxation_is_recorded_and_left_out_it_is_relaxpolicys_default(scene_file, tmp_path):
    default = tapdem.RelaxPolicy()
    cases = (((), default.mode, default.rest_region if default.mode == "rest" else 1.0),
             (("--relax", "fixed"), "fixed", 1.0),
             (("--relax", "rest"), "rest", default.rest_region),
             (("--relax", "rest", "--rest-region", "0.8"), "rest", 0.8))
    for k, (args, mode, region) in enumerate(cases):
        path = tmp_path / f"run{k}.h5"
        res = cli("run", scene_file, "-o", path, "--taps", 2, *args, "--no-progress")
        assert res.returncode == 0, res.stderr
        with open_run(path) as r:
            assert f"'mode': '{mode}'" in r.provenance["option_relax"], args
            assert f"'rest_region': {region}" in r.provenance["option_relax"], args
            if mode == "fixed":
                assert r.series["relax_time"] == pytest.approx(SCENE.relaxation_time, abs=SCENE.dt)
            else:
                assert np.all(r.series["relax_time"] <= SCENE.relaxation_time + 1e-9)


@pytest.mark.parametrize("args, message", [
    (["run", "missing.in", "-o", "{tmp}/x.h5", "--taps", "1"], "cannot read namelist file missing.in: No such file"),
    (["run", "{scene}", "-o", "{tmp}/x.h5", "--taps", "1", "--gamma", "-1"], "gamma"),
    (["run", "{scene}", "-o", "{tmp}/x.h5", "--taps", "1", "--seed", "99999999999"], "seed"),
    (["run", "{scene}", "-o", "{tmp}/x.h5", "--taps", "1", "--snapshot-every", "-1"], "snapshot_every"),
    (["run", "{scene}", "-o", "{tmp}/x.h5", "--taps", "1", "--checkpoint-every", "0"], "checkpoint_every"),
    (["run", "{scene}", "-o", "{tmp}/x.h5", "--taps", "1", "--relax", "rest", "--rest-region", "0"],
     "rest_region: must be in (0, 1]"),
    (["run", "--resume", "{tmp}/none.h5", "--taps", "1"], "none.h5"),
    (["run", "--resume", "{scene}", "--taps", "1"], "small.in"),
    (["run", "--resume", "{tmp}/x.h5", "--taps", "1", "--gamma", "3"], "not allowed with it: --gamma"),
    (["run", "{scene}", "--taps", "1"], "a new run needs SCENE.in and -o RUN.h5"),
    (["run", "{scene}", "-o", "{tmp}/x.h5", "--taps", "1", "--thesis-protocol", "--relax", "fixed"],
     "--thesis-protocol sets the relaxation (a fixed tpour); not allowed with it: --relax"),
    (["run", "--resume", "{tmp}/x.h5", "--taps", "1", "--thesis-protocol"], "not allowed with it: --thesis-protocol"),
    (["ensemble", "{scene}", "--out", "{tmp}/e", "--realizations", "1", "--taps", "1", "--thesis-protocol",
      "--rest-region", "0.8"], "--thesis-protocol sets the relaxation (a fixed tpour); not allowed with it: "
                               "--rest-region"),
    (["run", "{scene}", "-o", "{tmp}/x.h5", "--taps", "-2"], "--taps must be >= 0"),
])
def test_bad_input_is_one_clear_line(args, message, scene_file, tmp_path):
    args = [a.format(tmp=tmp_path, scene=scene_file) for a in args]
    res = cli(*args, timeout=60)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert message in res.stderr and "Traceback" not in res.stderr


def test_thesis_protocol_runs_p40_and_a_fixed_tpour_over_the_scenes_defaults(tmp_path):
    """tapdem run --thesis-protocol: the run file stores the scene at p = 40 and the fixed tpour,
    whatever the scene file's ntcol and RelaxPolicy()'s default (a run without it keeps both)."""
    p20 = SCENE.replace(steps_per_collision=20, settle_time=0.05)
    p20.to_namelist(str(tmp_path / "p20.in"))
    for extra, (p, relax) in (((), (20, tapdem.RelaxPolicy())),
                              (("--thesis-protocol",), (40, tapdem.THESIS_RELAX))):
        out = tmp_path / f"p{p}.h5"
        res = cli("run", tmp_path / "p20.in", "-o", out, "--taps", "0", "--no-progress", *extra, timeout=120)
        assert res.returncode == 0, res.stderr
        with open_run(out) as r:
            assert r.scene == p20.replace(steps_per_collision=p)
            assert RunOptions.from_json(r.checkpoint()[2]["options"]).relax == relax
    assert tapdem.RelaxPolicy() != tapdem.THESIS_RELAX


def test_an_existing_run_file_is_never_overwritten_silently(reference, scene_file):
    _, _, path = reference
    before = path.read_bytes()
    res = cli("run", scene_file, "-o", path, "--taps", "1", "--no-progress")
    assert res.returncode == 2 and "the run file exists" in res.stderr
    assert path.read_bytes() == before



