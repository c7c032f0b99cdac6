"""Perfect crystal lattices in a periodic box (synthetic inputs for the analysis tests).

Conventions are those of tapdem: positions are ``(N, 3)`` arrays in metres, ``y`` (column 1) is
vertical, and the box is ``(Lx, Ly, Lz)``.  Pure numpy; no dependency on the Fortran core.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BASES", "CELLS", "lattice", "touching_radius", "packing_fraction"]

#: Conventional unit cells, fractional coordinates of the basis sites.  The cubic cells have edge
#: ``a``; "hcp" is the orthohexagonal cell (4 sites) of hexagonal close packing with its
#: close-packed layers in the x-z plane, stacked ABAB along y (vertical, like layers on the floor).
BASES = {
    "sc": np.array([[0.0, 0.0, 0.0]]),
    "bcc": np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]]),
    "fcc": np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]]),
    "hcp": np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.5], [0.5, 0.5, 1.0 / 6.0], [0.0, 0.5, 2.0 / 3.0]]),
}

#: Cell edges in units of ``a``: cubic cells (1, 1, 1); hcp (a, c, sqrt(3) a) with the ideal
#: c = sqrt(8/3) a, so that every site has 12 neighbours at distance a.
CELLS = {
    "sc": np.ones(3),
    "bcc": np.ones(3),
    "fcc": np.ones(3),
    "hcp": np.array([1.0, np.sqrt(8.0 / 3.0), np.sqrt(3.0)]),
}

_ALIASES = {"simple cubic": "sc", "simple_cubic": "sc", "cubic": "sc"}


def _kind(kind: str) -> str:
    k = str(kind).strip().lower()
    k = _ALIASES.get(k, k)
    if k not in BASES:
        raise ValueError(f"unknown lattice kind {kind!r}; expected one of {sorted(BASES)}")
    return k


def lattice(kind: str, n_cells, a: float, offset=(0.0, 0.0, 0.0)):
    """Sites of a lattice filling ``n_cells`` conventional cells.

    Parameters
    ----------
    kind : {"sc", "bcc", "fcc", "hcp"}
        Simple cubic (1 site per cell), body-centred cubic (2), face-centred cubic (4) or
        hexagonal close packed (4 per orthohexagonal cell, close-packed layers normal to y).
    n_cells : int or (nx, ny, nz)
        Number of conventional cells along x, y, z.
    a : float
        Cubic cell edge (m); for "hcp" the nearest-neighbour distance (the cell is
        ``a * (1, sqrt(8/3), sqrt(3))``).
    offset : (3,) float
        Added to every site.  Sites are ``offset + a*CELLS[kind]*(cell + basis)``; with the
        default offset a site sits at the origin.

    Returns
    -------
    positions : (n_sites, 3) float array
        Sites ordered cell by cell (x fastest is *not* guaranteed; do not rely on the order).
    box : (3,) float array
        ``a * CELLS[kind] * (nx, ny, nz)``: the box in which the lattice is periodic along every axis.
    """
    k = _kind(kind)
    basis = BASES[k]
    n = np.broadcast_to(np.asarray(n_cells, dtype=int), (3,))
    if np.any(n < 1):
        raise ValueError(f"n_cells must be >= 1, got {n_cells!r}")
    if not a > 0:
        raise ValueError(f"a must be > 0, got {a!r}")
    grid = np.stack(np.meshgrid(*(np.arange(k) for k in n), indexing="ij"), axis=-1).reshape(-1, 3)
    frac = (grid[:, None, :] + basis[None, :, :]).reshape(-1, 3)
    positions = np.asarray(offset, dtype=float) + a * CELLS[k] * frac
    return positions, a * CELLS[k] * n.astype(float)


def touching_radius(kind: str, a: float) -> float:
    """Radius at which nearest neighbours touch: SC a/2, BCC sqrt(3) a/4, FCC a/(2 sqrt 2), HCP a/2."""
    k = _kind(kind)
    return {"sc": a / 2.0, "bcc": np.sqrt(3.0) * a / 4.0, "fcc": a / (2.0 * np.sqrt(2.0)), "hcp": a / 2.0}[k]


def packing_fraction(kind: str) -> float:
    """Packing fraction of touching spheres: SC pi/6, BCC pi sqrt(3)/8, FCC and HCP pi/sqrt(18)."""
    k = _kind(kind)
    return {"sc": np.pi / 6.0, "bcc": np.pi * np.sqrt(3.0) / 8.0, "fcc": np.pi / np.sqrt(18.0),
            "hcp": np.pi / np.sqrt(18.0)}[k]
