"""Ensembles on Dask: a real scheduler and two workers on loopback, a worker killed mid-ensemble,
statistics against numpy on the stored per-realization series, resume, branches, bad input."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import t as student_t

import tapdem
from tapdem.ensemble import ensemble_spec, run_ensemble, write_statistics
from tapdem.experiment import Run, RunOptions, gamma_ramp
from tapdem.runfile import open_run

from conftest import CLI_ENV as ENV, run_cli as cli, tapdem_cmd

#: 64 spheres in a 4 d x 4 d periodic box, short relaxations: about 0.15 s a tap, 1 s a pour
SCENE = tapdem.Scene().replace(n_particles=64, box=(0.08, 0.3, 0.08), msd=True, settle_time=1.0,
                               relaxation_time=0.1, seed=11)
RAMP = ["--ramp", "2", "3", "1", "--taps-per-step", "3"]      # Gamma 2, 2, 2, 3, 3, 3, 2, 2, 2
RAMP_GAMMA = [2.0] * 3 + [3.0] * 3 + [2.0] * 3
N_TAPS = 9
REALIZATIONS = 4
CASE = "periodic_vertical_ramp2-3-1x3"
VOLATILE = {"wall_seconds"}


#: loaded by each Dask worker (--preload): once the test arms it, the first worker to reach the
#: first chunk of steps of tap KILL_TAP of a realization SIGKILLs itself, after leaving the run
#: file's path in the victim file (created exclusively: one kill in all)
KILL_PRELOAD = """
import json, os, signal
import tapdem.ensemble
from tapdem.simulation import Simulation
ARM, VICTIM, KILL_TAP = {arm!r}, {victim!r}, {kill_tap}
current = {{}}
def _run_realization(task, real=tapdem.ensemble._run_realization):
    current["path"] = task["path"]
    return real(task)
def _advance(self, *a, real=Simulation.advance, **k):
    done = real(self, *a, **k)
    if self.tap_count + 1 == KILL_TAP and self.cycle_progress is not None and os.path.exists(ARM):
        try:
            fd = os.open(VICTIM, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return done
        os.write(fd, json.dumps({{"pid": os.getpid(), "path": current["path"]}}).encode())
        os.close(fd)
        os.kill(os.getpid(), signal.SIGKILL)
    return done
if not hasattr(tapdem.ensemble, "_test_kill_installed"):   # dask may load a preload twice
    tapdem.ensemble._test_kill_installed = True
    tapdem.ensemble._run_realization, Simulation.advance = _run_realization, _advance
"""
KILL_TAP = 5


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A Dask scheduler and two single-threaded workers (no nanny: a killed worker stays dead),
    each its own process on 127.0.0.1; yields (address, {pid: Popen of a worker}, kill switch):
    the kill switch (ARM, VICTIM) of KILL_PRELOAD."""
    d = tmp_path_factory.mktemp("dask")
    sfile = d / "scheduler.json"
    arm, victim = d / "arm", d / "victim.json"
    preload = d / "kill_preload.py"
    preload.write_text(KILL_PRELOAD.format(arm=str(arm), victim=str(victim), kill_tap=KILL_TAP))
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      "--scheduler-file", str(sfile)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, cwd=d)]
    try:
        t0 = time.monotonic()
        while not sfile.exists() or not sfile.read_text().strip():   # an event, with a generous guard
            assert time.monotonic() - t0 < 120, "the Dask scheduler did not start"
            time.sleep(0.1)
        address = json.loads(sfile.read_text())["address"]
        workers = {}
        for k in range(2):
            p = subprocess.Popen(dask + ["worker", "--scheduler-file", str(sfile), "--nthreads", "1", "--no-nanny",
                                         "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{k}",
                                         "--preload", str(preload)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, cwd=d)
            procs.append(p)
            workers[p.pid] = p
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address, workers, (arm, victim)
    finally:
        for p in reversed(procs):                  # the workers, then the scheduler
            if p.poll() is None:
                p.kill()
            p.wait(timeout=20)


def _n_taps(path: Path) -> int:
    try:
        with open_run(path) as r:
            return r.n_taps
    except (tapdem.TapdemError, OSError):
        return -1


@pytest.fixture(scope="module")
def killed_ensemble(cluster, scene_file, tmp_path_factory):
    """The ramp ensemble over the two workers; the first worker to begin tap KILL_TAP of a
    realization SIGKILLs itself there (KILL_PRELOAD): (out, exit status, stderr, victim)."""
    address, workers, (arm, victim_file) = cluster
    out = tmp_path_factory.mktemp("ens") / "ramp"
    arm.touch()
    try:
        res = subprocess.run(tapdem_cmd("ensemble", scene_file, "--realizations", REALIZATIONS, *RAMP, "--out", out,
                                        "--scheduler", address, "--progress-every", "0.5", "--snapshot-every", 3),
                             capture_output=True, text=True, env=ENV, timeout=600)
    finally:
        arm.unlink()
    victim = json.loads(victim_file.read_text())
    assert workers[victim["pid"]].wait(timeout=60) == -signal.SIGKILL
    return out, res.returncode, res.stderr, (victim["pid"], Path(victim["path"]), KILL_TAP - 1)


def test_a_worker_killed_mid_ensemble_costs_only_its_unfinished_taps(killed_ensemble):
    out, code, stderr, (pid, path, _) = killed_ensemble
    assert code == 0, stderr
    assert "Traceback" not in stderr
    # every realization intact: all taps, the ramp's Gamma per tap, and a readable final checkpoint
    for seed in range(SCENE.seed, SCENE.seed + REALIZATIONS):
        with open_run(out / "runs" / CASE / f"seed{seed}.h5") as r:
            assert r.n_taps == N_TAPS and r.seed == seed
            np.testing.assert_array_equal(r.series["tap"], np.arange(1, N_TAPS + 1))
            np.testing.assert_array_equal(r.series["gamma"], RAMP_GAMMA)
            assert r.checkpoint()[0] == N_TAPS
    # the killed realization was resumed from its checkpoint by the other worker, and the taps
    # it had done were kept: resume is bit for bit, so it equals an uninterrupted run
    with open_run(path) as r:
        assert r.resumes == 1
        seed, series = r.seed, {k: np.array(v) for k, v in r.series.items()}
    ref = path.parent / "reference.h5"
    opts = RunOptions(snapshot_every=3, gamma_steps=gamma_ramp(2, 3, 1, 3))
    with Run.create(SCENE, ref, seed=seed, options=opts) as run:
        run.run(N_TAPS)
    with open_run(ref) as r:
        for name, values in r.series.items():
            if name not in VOLATILE:
                np.testing.assert_array_equal(series[name], values, err_msg=name)
    ref.unlink()
    # progress for the whole ensemble
    assert re.search(rf"realizations {REALIZATIONS}/{REALIZATIONS} done, taps {REALIZATIONS * N_TAPS}/"
                     rf"{REALIZATIONS * N_TAPS}", stderr), stderr
    assert re.search(r"taps \d+/36, [\d.]+ taps/min, ETA ", stderr), stderr


def test_ensemble_statistics_equal_numpy_on_the_stored_series(killed_ensemble):
    out = killed_ensemble[0]
    ens = tapdem.open_ensemble(out)
    assert ens.cases == (CASE,)
    c = ens[CASE]
    assert c.gamma is None and c.kind == "schedule"
    assert c.seeds == tuple(range(SCENE.seed, SCENE.seed + REALIZATIONS))
    np.testing.assert_array_equal(c.taps, np.arange(1, N_TAPS + 1))
    np.testing.assert_array_equal(c.mean["gamma"], RAMP_GAMMA)
    runs = [open_run(p) for p in c.runs]
    try:
        assert [r.seed for r in runs] == list(c.seeds)
        assert set(c.mean) == set(runs[0].series)
        for obs in ("solids_fraction", "msd_x", "msd_y", "msd_z", "fill_height", "coordination"):
            v = np.array([r.series[obs] for r in runs])
            n = len(runs)
            np.testing.assert_array_equal(c.count[obs], np.full(N_TAPS, n))
            np.testing.assert_allclose(c.mean[obs], v.mean(axis=0), rtol=1e-13)
            np.testing.assert_allclose(c.std[obs], v.std(axis=0, ddof=1), rtol=1e-12)
            np.testing.assert_allclose(c.ci95[obs], student_t.ppf(0.975, n - 1) * v.std(axis=0, ddof=1) / np.sqrt(n),
                                       rtol=1e-12)
            np.testing.assert_array_equal(c.values[obs], v)
        pour = np.array([r.provenance["pour_solids_fraction"] for r in runs])
        np.testing.assert_array_equal(c.pour["solids_fraction"], pour)
        # bulk movement needs 10 taps of history: NaN everywhere here, counted as no value
        assert np.all(c.count["bulk_movement"] == 0) and np.all(np.isnan(c.mean["bulk_movement"]))
    finally:
        for r in runs:
            r.close()


def test_statistics_use_only_the_realizations_that_reached_a_tap(killed_ensemble, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(killed_ensemble[0], out)
    longer = out / "runs" / CASE / f"seed{SCENE.seed + 1}.h5"
    shorter = out / "runs" / CASE / f"seed{SCENE.seed + 2}.h5"
    with Run.resume(longer) as run:
        run.options = RunOptions(gamma=2.5)                 # 2 taps past the schedule
        run.run(2)
    shorter.unlink()                                        # as if it had died after tap 5
    with Run.create(SCENE, shorter, seed=SCENE.seed + 2,
                    options=RunOptions(snapshot_every=3, gamma_steps=gamma_ramp(2, 3, 1, 3))) as run:
        run.run(5)
    ens = tapdem.open_ensemble(out, refresh=True)
    c = ens[CASE]
    np.testing.assert_array_equal(c.taps, np.arange(1, N_TAPS + 3))
    np.testing.assert_array_equal(c.n_taps, [N_TAPS, N_TAPS + 2, 5, N_TAPS])
    expect = np.array([4] * 5 + [3] * 4 + [1] * 2)
    np.testing.assert_array_equal(c.count["solids_fraction"], expect)
    with open_run(longer) as r:
        nu_long = np.array(r.series["solids_fraction"])
    np.testing.assert_array_equal(c.mean["solids_fraction"][N_TAPS:], nu_long[N_TAPS:])
    assert np.all(np.isnan(c.std["solids_fraction"][N_TAPS:])) and np.all(np.isnan(c.ci95["solids_fraction"][N_TAPS:]))
    tap7 = np.array([open_run(p).series["solids_fraction"][6] for p in c.runs if open_run(p).n_taps >= 7])
    assert tap7.size == 3
    np.testing.assert_allclose(c.mean["solids_fraction"][6], tap7.mean(), rtol=1e-13)
    np.testing.assert_allclose(c.std["solids_fraction"][6], tap7.std(ddof=1), rtol=1e-12)


def test_branches_over_dask_then_a_rerun_skips_every_finished_tap(cluster, scene_file, tmp_path):
    address, _, _ = cluster
    out = tmp_path / "branches"
    args = ("ensemble", scene_file, "--realizations", 2, "--taps", 3, "--gamma", 3, "--then-gamma", 2, 3.5,
            "--then-taps", 2, "--out", out, "--no-progress", "--snapshot-every", 0)
    res = cli(*args, "--scheduler", address)
    assert res.returncode == 0, res.stderr
    ens = tapdem.open_ensemble(out)
    assert ens.cases == ("periodic_vertical_G3", "periodic_vertical_G3_then_G2", "periodic_vertical_G3_then_G3.5")
    base = ens["periodic_vertical_G3"]
    for name, g in (("periodic_vertical_G3_then_G2", 2.0), ("periodic_vertical_G3_then_G3.5", 3.5)):
        c = ens[name]
        assert c.gamma == g and c.source == base.name and c.source_tap == 3 and c.seeds == base.seeds
        np.testing.assert_array_equal(c.mean["gamma"], [g, g])
        np.testing.assert_array_equal(c.pour["solids_fraction"], base.pour["solids_fraction"])
        for run, src in zip(c.runs, base.runs):
            with open_run(run) as r:
                assert r.provenance["branch_source"] == src and r.provenance["branch_source_tap"] == 3
    # the same command again, on a local cluster this time: nothing to do, no file touched
    stamp = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.glob("runs/*/*.h5")}
    res = cli(*args, "--workers", 1)
    assert res.returncode == 0, res.stderr
    assert {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.glob("runs/*/*.h5")} == stamp
    # one more realization extends every case, the old ones are kept
    more = list(args)
    more[more.index("--realizations") + 1] = 3
    res = cli(*more, "--scheduler", address)
    assert res.returncode == 0, res.stderr
    ens = tapdem.open_ensemble(out)
    assert all(ens[n].seeds == (11, 12, 13) for n in ens.cases)
    assert all(p.read_bytes() == b for p, (_, b) in stamp.items())
    # a lost branch file: --resume runs the ensemble as recorded and branches it again, the same
    lost = out / "runs" / "periodic_vertical_G3_then_G2" / "seed12.h5"
    with open_run(lost) as r:
        before = np.array(r.series["solids_fraction"])
    lost.unlink()
    res = cli("ensemble", "--resume", out, "--no-progress", "--scheduler", address)
    assert res.returncode == 0, res.stderr
    with open_run(lost) as r:
        np.testing.assert_array_equal(r.series["solids_fraction"], before)


@pytest.mark.parametrize("args, message", [
    (["--realizations", "0", "--taps", "2"], "realizations: must be an integer >= 1, got 0"),
    (["--realizations", "2"], "taps: give the number of taps per realization"),
    (["--realizations", "2", "--taps", "2", "--gamma", "-1"], "gamma: must be finite numbers >= 0"),
    (["--realizations", "2", "--ramp", "1", "2", "0.5"], "taps_per_step: a ramp needs the number of taps"),
    (["--realizations", "2", "--ramp", "1", "2", "0.3", "--taps-per-step", "2"], "whole number"),
    (["--realizations", "2", "--ramp", "1", "2", "0.5", "--taps-per-step", "2", "--gamma", "3"],
     "a Gamma ramp replaces gammas"),
    (["--realizations", "2", "--taps", "2", "--then-gamma", "2"], "then_taps: the branches need a number of taps"),
    (["--realizations", "2", "--taps", "2", "--workers", "0"], "workers: must be an integer >= 1"),
    (["--realizations", "2", "--taps", "2", "--workers", "1", "--scheduler", "tcp://127.0.0.1:9"],
     "workers: only for the local cluster"),
])
def test_bad_input_is_one_clear_line(args, message, scene_file, tmp_path):
    res = cli("ensemble", scene_file, "--out", tmp_path / "e", *args, timeout=60)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert message in res.stderr and "Traceback" not in res.stderr


def test_a_changed_case_is_refused_and_missing_statistics_are_named(scene_file, tmp_path):
    out = tmp_path / "e"
    from tapdem.ensemble import _merge_manifest, ensemble_spec

    _merge_manifest(str(out), [ensemble_spec(SCENE, realizations=1, taps=2)], "test")
    res = cli("ensemble", scene_file, "--out", out, "--realizations", 1, "--taps", 2, "--msd", "--relax", "fixed")
    assert res.returncode == 2 and "case periodic_vertical_G3 is already in this ensemble with different options" \
        in res.stderr, res.stderr
    with pytest.raises(tapdem.TapdemIOError, match="tapdem ensemble --stats-only"):
        tapdem.open_ensemble(out)
    write_statistics(out)                         # no run file yet: an empty case, not an error
    c = tapdem.open_ensemble(out)["periodic_vertical_G3"]
    assert c.seeds == () and c.taps.size == 0
    with pytest.raises(KeyError, match="cases: periodic_vertical_G3"):
        tapdem.open_ensemble(out)["nope"]


def test_one_worker_runs_the_realizations_in_realization_major_order(tmp_path):
    """Seed by seed, every case of a seed (of every spec given together) before the next seed: a
    partial ensemble (stopped, or still running) then covers every case with the same realizations,
    as the thesis-bed accuracy study needs (its reference and each knob are specs of their own)."""
    from distributed import Client, LocalCluster

    small = SCENE.replace(settle_time=0.2)
    specs = [ensemble_spec(small, realizations=3, taps=1), ensemble_spec(small, realizations=2, taps=1, walls=("solid",))]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        report = run_ensemble(specs, tmp_path / "ens", client=client)
    assert report.ok, report.failures
    ran = [(r["case"], r["seed"]) for r in sorted(report.results, key=lambda r: r["started"])]
    s1, s2, s3 = specs[0].seeds
    assert ran == [("periodic_vertical_G3", s1), ("solid_vertical_G3", s1), ("periodic_vertical_G3", s2),
                   ("solid_vertical_G3", s2), ("periodic_vertical_G3", s3)], ran


def test_a_paused_local_worker_is_waited_for_not_replaced():
    """A worker of the local cluster stopped by SIGSTOP (a suspended job, Ctrl-Z) sends no
    heartbeat; the scheduler must wait for it instead of closing it after worker-ttl, which would
    lose the tap in progress. The test shortens the default TTL to 1 s: without the local cluster's
    own setting, the worker is closed about 5 s into the pause and its nanny starts another.

    The pause lasts until the scheduler (in this process) has heard nothing from the worker for
    longer than the TTL it would apply (max(worker-ttl, 10 heartbeat intervals) = 5 s) plus two of
    its checks (one every worker-ttl); it fails at once if the worker is gone first, and after 120 s
    if the condition never comes. (It waited a fixed 9 s before: too long on a quick machine, and
    nothing said it was long enough on a loaded one.) Seen to catch, on 2026-12-24, the local
    cluster without its worker-ttl = None: "Worker failed to heartbeat for 5s; attempting
    restart", and after the pause another process answered."""
    import os

    import dask
    import distributed  # noqa: F401  (its configuration defaults, which the next line changes)
    from distributed.scheduler import heartbeat_interval

    from tapdem.ensemble import _local_client

    with dask.config.set({"distributed.scheduler.worker-ttl": "1s"}):
        client, cluster = _local_client(1)
    try:
        client.wait_for_workers(1, timeout=120)
        (address, info), = client.scheduler_info()["workers"].items()
        pid = client.submit(os.getpid, pure=False).result(timeout=60)
        # the silence after which a scheduler with the 1 s TTL closes a worker, and two checks more
        enough = max(1.0, 10 * heartbeat_interval(1)) + 2 * 1.0
        os.kill(pid, signal.SIGSTOP)
        try:
            t0 = time.monotonic()
            while True:
                workers = client.scheduler_info()["workers"]
                assert list(workers) == [address], f"the paused worker was closed {time.monotonic() - t0:.1f} s in"
                if time.time() - workers[address]["last_seen"] > enough:
                    break
                assert time.monotonic() - t0 < 120, "the scheduler's view of the pause never passed its TTL"
                time.sleep(0.2)
        finally:
            os.kill(pid, signal.SIGCONT)
        assert client.submit(os.getpid, pure=False).result(timeout=60) == pid   # the same process
        assert list(client.scheduler_info()["workers"]) == [address]
    finally:
        client.close()
        cluster.close()


def test_a_realization_cut_before_its_first_checkpoint_is_started_again(tmp_path):
    """A run file stopped between its creation and its tap-0 checkpoint holds nothing finished: keeping
    the ensemble leaves it out with a message, and running the ensemble again pours that realization
    anew, as if the file had never been there (not: a resume that fails for ever)."""
    from distributed import Client, LocalCluster

    from tapdem.ensemble import _merge_manifest, compact_ensemble
    from tapdem.runfile import RunWriter

    small = SCENE.replace(settle_time=0.2)
    spec = ensemble_spec(small, realizations=1, taps=1)
    case, seed = spec.cases[0], spec.seeds[0]
    out = tmp_path / "ens"
    _merge_manifest(str(out), [spec], "test")
    path = out / "runs" / case.name / f"seed{seed}.h5"
    path.parent.mkdir(parents=True)
    RunWriter.create(path, namelist=case.namelist, scene_fields={}, provenance={}, seed=seed,
                     series={"tap": np.int64}, snapshot_fields={"x": (np.float64, (2,))}).close()
    with open_run(path) as r:
        assert r.n_taps == 0 and not r.has_checkpoint
    said = []
    assert compact_ensemble(out, tmp_path / "kept", log=said.append) == {}
    assert len(said) == 1 and str(path) in said[0] and "no checkpoint" in said[0]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        report = run_ensemble(spec, out, client=client)
        assert report.ok, report.failures
        assert report.results[0]["how"] == "created again (its file had no checkpoint)"
        fresh = run_ensemble(spec, tmp_path / "fresh", client=client)
        assert fresh.ok, fresh.failures
    with open_run(path) as r, open_run(tmp_path / "fresh" / "runs" / case.name / f"seed{seed}.h5") as f:
        assert r.n_taps == 1 and r.has_checkpoint
        for name in ("solids_fraction", "msd_y"):
            np.testing.assert_array_equal(r.series[name], f.series[name])
    assert list(compact_ensemble(out, tmp_path / "kept")) == [f"runs/{case.name}/seed{seed}.{e}" for e in ("h5", "tsv")]
