"""Run files as the input of the analyses: the thin loader between the store
(:mod:`tapdem.runfile`) and the pure functions of :mod:`tapdem.analysis`.

:mod:`tapdem.analysis` computes on arrays and never opens a file; this module reads a run file
(a path or an open :class:`tapdem.runfile.RunFile`), hands its arrays to the analysis and returns
the analysis's result. :func:`synthetic_run` writes a complete run file from given data, without
simulating, for tests and examples (docs/analysis.md).
"""

from __future__ import annotations

import math
import os

import numpy as np

from .analysis.fits import RelaxationFit, fit_relaxation
from .analysis.msd import bulk_movement
from .analysis.order import OrderSeries, order_series, periodic_axes
from .analysis.plateaus import PlateauAnalysis, find_plateaus
from .errors import InputError
from .runfile import RunWriter, open_run

__all__ = ["as_run", "run_curve", "fit_run", "find_run_plateaus", "order_per_tap", "synthetic_run"]


def as_run(run):
    """An open run file: ``run`` itself, or :func:`tapdem.open_run` of a path."""
    return open_run(run) if isinstance(run, (str, os.PathLike)) else run


def run_curve(run, start_tap: int = 0):
    """``(run, taps, nu)`` of a run file: the bulk solids fraction of the poured bed (tap 0, when
    the provenance records it) and after every tap, the taps from ``start_tap`` on counted from it,
    NaN values left out."""
    r = as_run(run)
    taps = np.asarray(r.series["tap"], dtype=float)
    nu = np.asarray(r.series["solids_fraction"], dtype=float)
    nu0 = float(r.provenance.get("pour_solids_fraction", math.nan))
    if math.isfinite(nu0):
        taps, nu = np.concatenate([[0.0], taps]), np.concatenate([[nu0], nu])
    keep = (taps >= start_tap) & np.isfinite(nu)
    return r, taps[keep] - start_tap, nu[keep]


def fit_run(run, laws=None, start_tap: int = 0, **kwargs) -> RelaxationFit:
    """:func:`tapdem.analysis.fits.fit_relaxation` on one run file (path or
    :class:`tapdem.runfile.RunFile`): nu of the poured bed (tap 0) and after every tap.
    ``start_tap`` > 0 fits only the taps from there on, counted from it (for a run whose Gamma
    changed at that tap)."""
    if isinstance(start_tap, bool) or not isinstance(start_tap, (int, np.integer)) or start_tap < 0:
        raise InputError(f"start_tap must be an integer >= 0, got {start_tap!r}")
    r, t, nu = run_curve(run, start_tap)
    label = f"{getattr(r, 'path', 'run')}: seed {r.seed}" + (f", taps from {start_tap}" if start_tap else "")
    return fit_relaxation(t, nu, laws=laws, label=label, **kwargs)


def find_run_plateaus(run, **kwargs) -> PlateauAnalysis:
    """:func:`tapdem.analysis.plateaus.find_plateaus` on a run file: nu of the poured bed (tap 0)
    and after every tap."""
    _, t, nu = run_curve(run)
    return find_plateaus(t, nu, **kwargs)


def order_per_tap(run, taps=None, region: float = 0.8, near_diameters: float = 2.0, **order_options) -> OrderSeries:
    """Bond-order analysis (:func:`tapdem.analysis.order.order_series`) of the snapshots of a run
    file (path or RunFile); ``taps`` chooses snapshot taps (default: every snapshot), the other
    arguments are those of ``order_series``."""
    r = as_run(run)
    scene = r.scene
    chosen = r.snapshot_taps if taps is None else np.asarray(taps, dtype=int).reshape(-1)

    def snapshots():
        for tap in chosen:
            snap = r.snapshot(int(tap))
            yield int(tap), snap["positions"], snap["radii"]

    return order_series(snapshots(), scene.box, periodic_axes(scene.lateral_walls), region=region,
                        near_diameters=near_diameters, **order_options)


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
    from .experiment import _scene_fields, snapshot_fields
    from .simulation import SERIES_DTYPES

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
