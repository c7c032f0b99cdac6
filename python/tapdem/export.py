"""Viewer export: the snapshots of a run file for OVITO and ParaView, one frame per snapshot.

Two formats, each written by a well-kept library:

* **extended XYZ** (``RUN.xyz``, :mod:`ase.io.extxyz`): every frame in one text file, opened
  directly by OVITO. Per sphere: ``pos`` (m), ``radius`` (m), ``local_nu``, ``velo`` (m/s) and
  ``map_shift`` (periodic image counters), which OVITO's XYZ reader maps to its Position, Radius,
  Velocity and Periodic Image properties (``local_nu`` becomes a custom property). The frame's
  comment line holds the box (``Lattice``, ``pbc``) and ``tap``, ``time``, ``solids_fraction``,
  ``gamma``.
* **VTU + PVD** (``RUN_vtu/RUN_<tap>.vtu`` and ``RUN.pvd``, :mod:`meshio`): one VTK unstructured
  grid of vertices per snapshot and a ParaView collection file that lists them with the tap
  number as time; open ``RUN.pvd`` in ParaView. The same per-sphere fields, as point data
  ``radius``, ``local_nu``, ``velocity``, ``image``.

Positions: along periodic axes the centres are wrapped into the box and the image counters
carry the rest, so ``pos + map_shift * box`` is the stored (unwrapped) position; ``wrap=False``
writes the unwrapped positions with zero counters. NaN (local nu not measured, at the free
surface) is written as NaN. See docs/analysis.md.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np

from .errors import InputError

__all__ = ["export_run", "write_extxyz", "write_vtu", "read_pvd", "FORMATS"]

#: formats of :func:`export_run`
FORMATS = ("xyz", "vtu")


def _frames(run, taps, wrap: bool):
    """Per chosen snapshot: (tap, wrapped positions, images, snapshot dict, per-tap info)."""
    scene = run.scene
    box = np.asarray(scene.box, dtype=float)
    periodic = np.array([scene.lateral_walls == "periodic", False, scene.lateral_walls == "periodic"])
    have = run.snapshot_taps
    if len(have) == 0:
        raise InputError(f"{run.path}: the run has no snapshots to export (run it with --snapshot-every K > 0)")
    chosen = have if taps is None else np.asarray(taps, dtype=int).reshape(-1)
    missing = sorted(set(chosen.tolist()) - set(have.tolist()))
    if missing:
        raise InputError(f"taps: no snapshot at {missing}; snapshots exist at {have.tolist()}")
    series_tap = np.asarray(run.series["tap"])
    for tap in chosen:
        snap = run.snapshot(int(tap))
        pos = np.asarray(snap["positions"], dtype=float)
        images = np.zeros(pos.shape, dtype=np.int64)
        if wrap:
            images[:, periodic] = np.floor(pos[:, periodic] / box[periodic]).astype(np.int64)
            pos = pos - images * box
        info = {"tap": int(tap)}
        if tap == 0:
            info["time"] = float(run.provenance.get("pour_time", math.nan))
            info["solids_fraction"] = float(run.provenance.get("pour_solids_fraction", math.nan))
            info["gamma"] = 0.0
        else:
            k = int(np.searchsorted(series_tap, tap))
            if k < series_tap.size and series_tap[k] == tap:
                for name in ("time", "solids_fraction", "gamma"):
                    info[name] = float(run.series[name][k])
        yield int(tap), pos, images, snap, info, box, periodic


def _run(run):
    from .runfile import open_run

    return open_run(run) if isinstance(run, (str, os.PathLike)) else run


def write_extxyz(run, path, taps=None, wrap: bool = True) -> str:
    """Write the snapshots (all, or ``taps``) as one multi-frame extended XYZ file (ase)."""
    import ase.io
    from ase import Atoms

    r = _run(run)
    frames = []
    for tap, pos, images, snap, info, box, periodic in _frames(r, taps, wrap):
        n = pos.shape[0]
        atoms = Atoms(symbols=["X"] * n, positions=pos, cell=np.diag(box), pbc=periodic)
        atoms.new_array("radius", np.asarray(snap["radii"], dtype=float))
        atoms.new_array("local_nu", np.asarray(snap["local_nu"], dtype=float))
        atoms.new_array("velo", np.asarray(snap["velocities"], dtype=float))
        atoms.new_array("map_shift", images.astype(np.int64))
        atoms.info.update(info)
        frames.append(atoms)
    path = os.fspath(path)
    ase.io.write(path, frames, format="extxyz")
    return path


def write_vtu(run, path, taps=None, wrap: bool = True) -> list[str]:
    """Write one VTU per snapshot (meshio) into ``<stem>_vtu/`` beside ``path`` and the ParaView
    collection ``path`` (.pvd) listing them, with the tap as time. Returns [pvd, vtu...]."""
    import meshio

    r = _run(run)
    path = os.fspath(path)
    stem = os.path.splitext(os.path.basename(path))[0]
    sub = f"{stem}_vtu"
    folder = os.path.join(os.path.dirname(os.path.abspath(path)), sub)
    os.makedirs(folder, exist_ok=True)
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    written = []
    for tap, pos, images, snap, info, box, periodic in _frames(r, taps, wrap):
        n = pos.shape[0]
        mesh = meshio.Mesh(pos, [("vertex", np.arange(n).reshape(-1, 1))],
                           point_data={"radius": np.asarray(snap["radii"], dtype=float),
                                       "local_nu": np.asarray(snap["local_nu"], dtype=float),
                                       "velocity": np.asarray(snap["velocities"], dtype=float),
                                       "image": images.astype(np.int32)})
        name = f"{stem}_{tap:06d}.vtu"
        mesh.write(os.path.join(folder, name), binary=True)
        written.append(os.path.join(folder, name))
        ET.SubElement(coll, "DataSet", timestep=str(tap), group="", part="0", file=f"{sub}/{name}")
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="utf-8")
    return [path] + written


def read_pvd(path) -> list[tuple[float, str]]:
    """``(time, file)`` of each data set of a ParaView collection, files as absolute paths."""
    base = os.path.dirname(os.path.abspath(os.fspath(path)))
    root = ET.parse(os.fspath(path)).getroot()
    return [(float(ds.get("timestep")), os.path.join(base, ds.get("file"))) for ds in root.iter("DataSet")]


def export_run(path, out_dir=None, formats=FORMATS, taps=None, wrap: bool = True) -> list[str]:
    """Export a run file for viewers: ``formats`` from :data:`FORMATS` into ``out_dir`` (default:
    beside the file) as ``<stem>.xyz`` and ``<stem>.pvd`` + ``<stem>_vtu/``; the paths written."""
    formats = (formats,) if isinstance(formats, str) else tuple(formats)
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise InputError(f"formats: {bad or 'none'} not allowed; allowed: {', '.join(FORMATS)}")
    r = _run(path)
    stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    out_dir = os.path.dirname(os.path.abspath(os.fspath(path))) if out_dir is None else os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    written = []
    if "xyz" in formats:
        written.append(write_extxyz(r, os.path.join(out_dir, f"{stem}.xyz"), taps, wrap))
    if "vtu" in formats:
        written.extend(write_vtu(r, os.path.join(out_dir, f"{stem}.pvd"), taps, wrap))
    return written
