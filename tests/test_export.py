"""Viewer export (tapdem.export): extended XYZ read back with ase and VTU + PVD read back with
meshio give the stored positions, radii, local nu and velocities of every snapshot; and the whole
chain (`tapdem run` file -> `tapdem export`, `tapdem plot`) on a real simulated run."""

from __future__ import annotations

import os

import numpy as np
import pytest

import tapdem
from tapdem.analysis.data import fcc_bed
from tapdem.rundata import synthetic_run

from conftest import small_scene
from tapdem.errors import InputError
from tapdem.export import export_run, read_pvd
from tapdem.runfile import open_run

ase_io = pytest.importorskip("ase.io")
meshio = pytest.importorskip("meshio")


@pytest.fixture(scope="module")
def drifting_run(tmp_path_factory):
    """Periodic walls; the bed drifts by more than a box length in x, so centres leave the box."""
    pos, L = fcc_bed(0.01, 3, 2)
    scene = tapdem.Scene().replace(n_particles=len(pos), box=(L, 0.4, L))
    rng = np.random.default_rng(0)
    snaps = {t: pos + [0.02 * t, 0.0, -0.01 * t] + rng.normal(0, 1e-3, pos.shape) for t in (0, 5, 10)}
    path = tmp_path_factory.mktemp("export") / "drift.h5"
    return synthetic_run(path, scene, np.linspace(0.6, 0.62, 10), snaps)


def test_extended_xyz_round_trip_through_ase(drifting_run, tmp_path):
    xyz, = export_run(drifting_run, tmp_path, formats="xyz")
    r = open_run(drifting_run)
    frames = ase_io.read(xyz, index=":", format="extxyz")
    assert [a.info["tap"] for a in frames] == r.snapshot_taps.tolist()
    box = np.asarray(r.scene.box)
    for atoms, tap in zip(frames, r.snapshot_taps):
        snap = r.snapshot(int(tap))
        np.testing.assert_allclose(np.diag(atoms.cell.array), box)
        assert atoms.pbc.tolist() == [True, False, True]
        inside = atoms.positions
        assert np.all((inside[:, [0, 2]] >= 0) & (inside[:, [0, 2]] < box[[0, 2]]))  # wrapped for viewing
        np.testing.assert_allclose(inside + atoms.arrays["map_shift"] * box, snap["positions"], atol=1e-8)
        np.testing.assert_allclose(atoms.arrays["radius"], snap["radii"], atol=1e-8)
        np.testing.assert_allclose(atoms.arrays["velo"], snap["velocities"], atol=1e-8)
        np.testing.assert_array_equal(np.isnan(atoms.arrays["local_nu"]), np.isnan(snap["local_nu"]))
        np.testing.assert_allclose(atoms.arrays["local_nu"], snap["local_nu"], atol=1e-8)
    assert np.abs(frames[-1].arrays["map_shift"]).max() >= 1  # the drift really crossed the box


def test_vtu_and_pvd_round_trip_through_meshio(drifting_run, tmp_path):
    written = export_run(drifting_run, tmp_path, formats=("vtu",))
    pvd = written[0]
    assert pvd.endswith("drift.pvd") and len(written) == 4
    r = open_run(drifting_run)
    entries = read_pvd(pvd)
    assert [t for t, _ in entries] == r.snapshot_taps.tolist()
    box = np.asarray(r.scene.box)
    for (tap, name), written_name in zip(entries, written[1:]):
        assert os.path.samefile(name, written_name)
        mesh = meshio.read(name)
        snap = r.snapshot(int(tap))
        img = mesh.point_data["image"]
        np.testing.assert_allclose(mesh.points + img * box, snap["positions"], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(mesh.point_data["radius"], snap["radii"])
        np.testing.assert_array_equal(mesh.point_data["velocity"], snap["velocities"])
        np.testing.assert_array_equal(mesh.point_data["local_nu"], snap["local_nu"])  # NaN included
        assert mesh.cells[0].type == "vertex" and len(mesh.cells[0].data) == len(snap["radii"])


def test_unwrapped_export_and_chosen_taps(drifting_run, tmp_path):
    xyz, pvd, vtu = export_run(drifting_run, tmp_path, taps=[10], wrap=False)
    atoms, = ase_io.read(xyz, index=":")
    snap = open_run(drifting_run).snapshot(10)
    assert not atoms.arrays["map_shift"].any()
    np.testing.assert_allclose(atoms.positions, snap["positions"], atol=1e-8)
    np.testing.assert_array_equal(meshio.read(vtu).points, snap["positions"])
    with pytest.raises(InputError, match="no snapshot at \\[7\\]"):
        export_run(drifting_run, tmp_path, taps=[7])
    with pytest.raises(InputError, match="formats"):
        export_run(drifting_run, tmp_path, formats=("lammps",))


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    """A simulated run: 144 spheres, periodic walls, pour and 3 taps, a snapshot after every tap."""
    scene = small_scene(msd=True, relaxation_time=0.15, seed=2)
    path = tmp_path_factory.mktemp("real") / "real.h5"
    with tapdem.Run.create(scene, path, options=tapdem.RunOptions(snapshot_every=1)) as run:
        run.run(3)
    return path


def test_real_run_exports_and_plots(real_run, tmp_path, capsys):
    from tapdem.cli import main

    assert main(["export", str(real_run), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.split()
    assert os.path.basename(out[0]) == "real.xyz" and os.path.basename(out[1]) == "real.pvd"
    r = open_run(real_run)
    frames = ase_io.read(out[0], index=":")
    assert len(frames) == 4
    last = frames[-1]
    np.testing.assert_allclose(last.positions + last.arrays["map_shift"] * np.asarray(r.scene.box),
                               r.snapshot(3)["positions"], atol=1e-8)
    assert np.isnan(last.arrays["local_nu"]).any() and np.isfinite(last.arrays["local_nu"]).sum() > 50
    assert main(["plot", str(real_run), "--out", str(tmp_path / "figs")]) == 0
    written = capsys.readouterr().out.split()
    assert str(tmp_path / "figs" / "real_solids_fraction.png") in written  # `make demo` relies on it
    assert len(written) >= 10
    assert main(["export", str(real_run), "--taps", "9"]) == 2
    assert "no snapshot at [9]" in capsys.readouterr().err
