"""Runs in the cylindrical container (docs/model.md §4.1) as for a box: `tapdem run`'s Run (pour,
taps, snapshots with the local Voronoi fraction, checkpoints, resume bit for bit), the run file's
scene, the bulk fraction over pi R^2, MSD and bulk movement, `tapdem export`, `tapdem plot`, and
an ensemble on Dask."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tapdem
from tapdem.analysis import bulk_movement, bulk_packing
from tapdem.experiment import Run, RunOptions
from tapdem.runfile import open_run

#: 80 thesis spheres (d = 2 cm) in a tube 9 cm wide (4.5 d), short relaxations
SCENE = tapdem.Scene().replace(n_particles=80, container="cylinder", container_radius=0.045, box=(0.1, 0.4, 0.1),
                               lateral_walls="solid", settle_time=1.0, relaxation_time=0.12, msd=True, seed=4)
N_TAPS = 4
VOLATILE = {"wall_seconds"}


def outside(positions, radii, scene) -> float:
    """Largest distance of a sphere's surface beyond the tube at rest [m] (<= 0: all inside)."""
    xc, zc, rc = scene.cylinder
    return float(np.max(np.hypot(positions[:, 0] - xc, positions[:, 2] - zc) + radii - rc))


@pytest.fixture(scope="module")
def tube_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("tube") / "tube.h5"
    with Run.create(SCENE, path, options=RunOptions(snapshot_every=2)) as run:
        run.run(N_TAPS)
    return path


def test_a_run_in_the_tube_resumes_bit_for_bit_and_keeps_its_scene(tube_run, tmp_path):
    """Two taps, resume, two taps: the series and the final state of four uninterrupted taps, bit
    for bit; the run file's scene is the tube's. No wrong implementation was tried against it."""
    path = tmp_path / "split.h5"
    with Run.create(SCENE, path, options=RunOptions(snapshot_every=2)) as run:
        run.run(2)
    with Run.resume(path) as run:
        run.run(2)
    with open_run(tube_run) as a, open_run(path) as b:
        assert a.scene == SCENE and b.scene.container == "cylinder" and b.scene.container_radius == 0.045
        assert set(a.series) == set(b.series)
        for name in a.series:
            if name not in VOLATILE:
                np.testing.assert_array_equal(a.series[name], b.series[name], err_msg=name)
        ta, arr_a, _ = a.checkpoint()
        tb, arr_b, _ = b.checkpoint()
        assert ta == tb == N_TAPS
        np.testing.assert_array_equal(arr_a["core/positions"], arr_b["core/positions"])


def test_the_run_measures_the_bed_over_the_tube(tube_run):
    """Every snapshot inside the tube; the series' bulk fraction is D9 over pi R^2 (not the box's
    Lx Lz); the local Voronoi fraction is measured next to the curved wall too and lies between a
    loose and the densest packing; the thesis MSD is recorded, and the bulk movement between
    snapshots is measured.

    Seen to catch: the taps' bulk fraction over the box's Lx Lz (Simulation.finish without the
    tube's area)."""
    with open_run(tube_run) as r:
        taps = list(r.snapshot_taps)
        assert taps == [0, 2, 4]
        nu = dict(zip(np.asarray(r.series["tap"]).tolist(), np.asarray(r.series["solids_fraction"]).tolist()))
        for tap in taps:
            snap = r.snapshot(tap)
            pos, radii = np.asarray(snap["positions"]), np.asarray(snap["radii"])
            assert outside(pos, radii, SCENE) < 0.01 * SCENE.radius
            local = np.asarray(snap["local_nu"])
            rho = np.hypot(pos[:, 0] - 0.05, pos[:, 2] - 0.05)
            at_wall = np.isfinite(local) & (rho > SCENE.container_radius - 1.5 * SCENE.radius)
            assert np.isfinite(local).sum() > 30 and at_wall.sum() > 10
            assert np.all((local[np.isfinite(local)] > 0.3) & (local[np.isfinite(local)] < 0.7405))
            if tap:
                bp = bulk_packing(pos, radii, SCENE.box, area=math.pi * SCENE.container_radius**2)
                assert nu[tap] == pytest.approx(bp.solids_fraction, rel=1e-9)
                assert 0.45 < nu[tap] < 0.65
        msd = [name for name in r.series if "msd" in name]
        assert msd and all(np.all(np.isfinite(np.asarray(r.series[name], dtype=float))) for name in msd)
        assert np.all(np.isnan(np.asarray(r.series["bulk_movement"])))   # its window (10 taps) is not full yet
        moved = bulk_movement(np.asarray(r.snapshot(4)["positions"]), np.asarray(r.snapshot(2)["positions"]))
        assert 0 < moved < SCENE.radius


def test_a_tube_run_exports_and_plots(tube_run, tmp_path, capsys):
    """`tapdem export` (extended XYZ, VTU + PVD) and `tapdem plot` (the figure set) on a tube run.
    No wrong implementation was tried against it: it shows the commands run."""
    from tapdem.cli import main

    assert main(["export", str(tube_run), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.split()
    assert [p.rsplit(".", 1)[-1] for p in out[:2]] == ["xyz", "pvd"]
    assert main(["plot", str(tube_run), "--out", str(tmp_path / "figs")]) == 0
    written = capsys.readouterr().out.split()
    assert str(tmp_path / "figs" / "tube_solids_fraction.png") in written and len(written) >= 10


def test_an_ensemble_in_the_tube(tmp_path):
    """Two realizations of one tap on Dask, and their statistics.

    Seen to catch: the pour column's height reckoned over pi R^2 (as in the box, over the whole
    cross-section): in this tube 4.5 d wide the random addition jammed ("no free place found for
    sphere 79") for the seed 5; it is reckoned over the disc open to the centres now."""
    from distributed import Client, LocalCluster
    from tapdem.ensemble import ensemble_spec, run_ensemble, write_statistics

    spec = ensemble_spec(SCENE.replace(settle_time=0.4, relaxation_time=0.08), realizations=2, taps=1)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        report = run_ensemble(spec, tmp_path / "ens", client=client)
    assert report.ok, report.failures
    assert {r["case"] for r in report.results} == {"solid_vertical_G3"}
    assert write_statistics(tmp_path / "ens")


@pytest.mark.parametrize("floor", ["plane", "rough"])
def test_a_tube_run_killed_mid_tap_resumes_to_the_uninterrupted_run(floor, tmp_path):
    """`tapdem run` in the tube (and in the tube on a rough floor of fixed spheres, docs/model.md
    §4.2) SIGKILLs itself in the middle of tap 3; the file keeps taps 1-2 and their checkpoint,
    and `tapdem run --resume` to tap 4 gives the run that was never stopped, bit for bit (the
    series and the last snapshot's positions)."""
    import signal
    import subprocess
    import sys

    from conftest import CLI_ENV, run_cli
    from test_run import SELF_SIGNAL

    sc = SCENE if floor == "plane" else SCENE.replace(floor_lattice="square", floor_sphere_radius=0.008,
                                                       floor_sphere_pitch=0.02)
    scene_file = tmp_path / "tube.in"
    sc.to_namelist(scene_file)
    ref, killed = tmp_path / "ref.h5", tmp_path / "killed.h5"
    args = ["--taps", "4", "--snapshot-every", "2", "--no-progress"]
    assert run_cli("run", scene_file, "-o", ref, *args).returncode == 0
    res = subprocess.run([sys.executable, "-c", SELF_SIGNAL, "SIGKILL", "tap", "3", "2", "run", str(scene_file), "-o",
                          str(killed), *args], capture_output=True, text=True, env=CLI_ENV, timeout=600)
    assert res.returncode == -signal.SIGKILL, res.stderr
    with open_run(killed) as r:
        assert r.n_taps == 2 and r.checkpoint()[0] == 2
    res = run_cli("run", "--resume", killed, "--taps", "2", "--no-progress")
    assert res.returncode == 0, res.stderr
    with open_run(ref) as a, open_run(killed) as b:
        assert a.n_taps == b.n_taps == 4
        for name in a.series:
            if name not in VOLATILE:
                np.testing.assert_array_equal(a.series[name], b.series[name], err_msg=name)
        np.testing.assert_array_equal(a.snapshot(4)["positions"], b.snapshot(4)["positions"])
        if floor == "rough":
            assert b.scene.floor_lattice == "square"
