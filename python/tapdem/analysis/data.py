"""Synthetic data for tests and examples (the freud ``data`` pattern): relaxation curves from
the laws of :mod:`.fits`, random and crystalline packings, and complete run files written with
the schema of :class:`tapdem.Run` without simulating anything.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["relaxation_curve", "random_packing", "fcc_bed", "synthetic_run", "EnsembleCase", "ensemble_case"]


def relaxation_curve(law: str, taps, noise: float = 0.0, seed: int = 0, **params) -> np.ndarray:
    """``law`` (a name of :data:`tapdem.analysis.fits.LAWS`) at ``taps`` with the given
    parameters, plus Gaussian noise of standard deviation ``noise``."""
    from .fits import LAWS

    if law not in LAWS:
        raise InputError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
    nu = LAWS[law].evaluate(taps, **params)
    return nu + np.random.default_rng(seed).normal(0.0, noise, nu.shape) if noise else nu


def random_packing(n: int, radius: float, box, seed: int = 0, height: float | None = None) -> np.ndarray:
    """``n`` non-overlapping spheres placed by random sequential addition in ``box`` (periodic in
    x and z, floor at y = 0, centres up to ``height``): a disordered reference packing."""
    b = np.asarray(box, dtype=float)
    top = float(height) if height is not None else b[1] - radius
    rng = np.random.default_rng(seed)
    placed = np.empty((0, 3))
    tries = 0
    while placed.shape[0] < n:
        tries += 1
        if tries > 200 * n:
            raise InputError(f"random_packing: could not place {n} spheres of radius {radius} below {top} m")
        p = np.array([rng.uniform(0, b[0]), rng.uniform(radius, top), rng.uniform(0, b[2])])
        if placed.shape[0]:
            d = placed - p
            d[:, [0, 2]] -= b[[0, 2]] * np.round(d[:, [0, 2]] / b[[0, 2]])
            if np.min(np.einsum("ij,ij->i", d, d)) < (2 * radius) ** 2:
                continue
        placed = np.vstack([placed, p])
    return placed


def fcc_bed(radius: float, cells_xz: int, cells_y: int):
    """Touching spheres on an FCC lattice resting on the floor (y = radius for the lowest layer),
    periodic in x and z. Returns ``(positions, box_xz)``, the lateral box edge being
    ``cells_xz * 2 sqrt(2) radius``."""
    from .lattices import lattice

    a = 2.0 * np.sqrt(2.0) * radius
    pos, box = lattice("fcc", (cells_xz, cells_y, cells_xz), a, offset=(0.0, radius, 0.0))
    return pos, float(box[0])


def synthetic_run(path, scene, nu, snapshots: dict, nu0: float | None = None, local_nu=None, seed: int = 0,
                  overwrite: bool = False):
    """Write a run file with the schema of :class:`tapdem.Run` (series of every
    :class:`tapdem.TapRecord` field, snapshots of positions, radii, velocities, local nu) from
    given data, without simulating.

    Parameters
    ----------
    path : path of the file to create
    scene : tapdem.Scene (stored as the run's scene)
    nu : (n_taps,) array, the bulk solids fraction after taps 1..n_taps
    snapshots : dict tap -> (N, 3) unwrapped positions (tap 0 is the poured bed); may be empty
        (then N is ``scene.total_particles``)
    nu0 : solids fraction of the poured bed (provenance ``pour_solids_fraction``)
    local_nu : dict tap -> (N,) local solids fraction (default: a seeded draw, NaN in the top layer)

    The other series are deterministic functions of the tap number and the seed (they are
    read back by the tests, not interpreted); ``bulk_movement`` is Eq. 3.1 over 10 taps between
    consecutive snapshots 10 taps apart, NaN otherwise.
    """
    from ..analysis.msd import bulk_movement
    from ..experiment import _scene_fields, snapshot_fields
    from ..runfile import RunWriter
    from ..simulation import SERIES_DTYPES

    nu = np.asarray(nu, dtype=float)
    n_taps = nu.size
    taps_snap = sorted(int(t) for t in snapshots)
    n = np.asarray(snapshots[taps_snap[0]]).shape[0] if taps_snap else scene.total_particles
    rng = np.random.default_rng(seed)
    radii = np.full(n, scene.radius)
    prov = {"tapdem_version": "synthetic", "pour_solids_fraction": float(nu[0] if nu0 is None else nu0),
            "pour_time": 0.5, "pour_seed": int(seed)}
    writer = RunWriter.create(os.fspath(path), namelist=scene.to_namelist_text(), scene_fields=_scene_fields(scene),
                              provenance=prov, seed=int(seed), series=SERIES_DTYPES,
                              snapshot_fields=snapshot_fields(n), overwrite=overwrite)
    period = scene.tap_duration + scene.relaxation_time
    try:
        def snap(tap):
            pos = np.asarray(snapshots[tap], dtype=float)
            ln = local_nu[tap] if local_nu is not None else np.where(
                pos[:, 1] > np.max(pos[:, 1]) - 2 * scene.radius, np.nan, rng.uniform(0.55, 0.72, n))
            writer.write_snapshot(tap, {"positions": pos, "radii": radii,
                                        "velocities": rng.normal(0, 1e-4, (n, 3)), "local_nu": ln})

        if 0 in snapshots:
            snap(0)
        for k in range(n_taps):
            tap = k + 1
            row = {name: 0.0 for name in SERIES_DTYPES}
            sq = 1e-8 * (1.0 + 0.1 * np.sin(tap)) * np.array([0.03, 1.0, 0.03])
            bm = np.nan
            if tap in snapshots and tap - 10 in snapshots:
                bm = bulk_movement(snapshots[tap], snapshots[tap - 10]) / 10
            row.update(tap=tap, direction=1, gamma=scene.gamma, time=tap * period, solids_fraction=float(nu[k]),
                       fill_height=float(12.57 * 2 * scene.radius / nu[k]), msd_x=sq[0], msd_y=sq[1], msd_z=sq[2],
                       msd_total=float(np.linalg.norm(sq)), sq_disp_x=sq[0] / 10, sq_disp_y=sq[1] / 10,
                       sq_disp_z=sq[2] / 10, bulk_movement=bm, kinetic_energy=1e-9, rest_ke=1e-7, max_speed=1e-3,
                       steps=7000, relax_steps=2000, relax_time=scene.relaxation_time, at_rest=0,
                       max_overlap=1e-3, coordination=5.5, table_rebuilds=3, wall_seconds=0.1)
            writer.append_tap({name: (int(v) if SERIES_DTYPES[name] == np.int64 else float(v))
                               for name, v in row.items()})
            if tap in snapshots:
                snap(tap)
    finally:
        writer.close()
    return os.fspath(path)



@dataclass
class EnsembleCase:
    """A stand-in with the reading interface of a case of :func:`tapdem.open_ensemble` (issue 4):
    ``taps`` and, per observable, ``mean``, ``std``, ``ci95`` (half width of the 95 % interval)
    and ``count`` (realizations that reached each tap), plus ``runs`` and ``gamma``."""

    taps: np.ndarray
    mean: dict
    std: dict
    ci95: dict
    count: dict
    runs: tuple = ()
    gamma: float | None = None
    name: str | None = None


def ensemble_case(curves, taps=None, obs: str = "solids_fraction", runs=(), gamma=None, name=None) -> EnsembleCase:
    """An :class:`EnsembleCase` from the curves of its realizations, ``(n_realizations, n_taps)``:
    mean, sample standard deviation and Student-t 95 % half width per tap."""
    from scipy import stats

    c = np.asarray(curves, dtype=float)
    if c.ndim != 2 or c.shape[0] < 2:
        raise InputError(f"curves must have shape (n_realizations >= 2, n_taps), got {c.shape}")
    n = c.shape[0]
    t = np.arange(c.shape[1]) if taps is None else np.asarray(taps)
    std = c.std(axis=0, ddof=1)
    ci = stats.t.ppf(0.975, n - 1) * std / np.sqrt(n)
    return EnsembleCase(t, {obs: c.mean(axis=0)}, {obs: std}, {obs: ci}, {obs: np.full(c.shape[1], n)},
                        tuple(runs), gamma, name)
