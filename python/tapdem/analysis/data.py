"""Synthetic data for tests and examples (the freud ``data`` pattern): relaxation curves from
the laws of :mod:`.fits`, random and crystalline packings, and stand-ins for ensemble cases.
Complete synthetic run files are written by :func:`tapdem.rundata.synthetic_run` (the store).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["relaxation_curve", "random_packing", "fcc_bed", "EnsembleCase", "ensemble_case"]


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


@dataclass
class EnsembleCase:
    """A stand-in with the reading interface of a case of :func:`tapdem.open_ensemble`:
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
