"""Ordered-structure detection: Steinhardt bond-order parameters and crystal-like surroundings.

For each sphere (freud, :mod:`freud.order`; thesis Sec. 6.3 "ordered regions from the floor and
the walls"):

1. **Neighbours**: every sphere whose centre lies closer than ``cutoff * (R_i + R_j)`` (default
   ``cutoff = 1.2``: touching neighbours and the gaps of a loose packing, but not the second shell
   of FCC/HCP at sqrt(2) d; it does take in the second shell of BCC at 1.155 d, so that BCC has
   its usual 8 + 6 neighbours), with periodic images along the periodic axes only.
2. **Bond order**: ``q4``, ``q6`` (Steinhardt, Nelson & Ronchetti 1983), the normalised ``w6``, and
   the Lechner-Dellago (2008) averages ``q4_avg``, ``q6_avg`` over the sphere and its neighbours.
3. **Ordered**: a bond i-j is solid-like when the normalised product of the q6 vectors
   ``Re sum_m q6m(i) q6m*(j) / (|q6(i)| |q6(j)|)`` exceeds ``solid_threshold`` (0.7); a sphere is
   ordered when it has at least ``min_solid_bonds`` (7) solid-like bonds (ten Wolde, Ruiz-Montero
   & Frenkel 1996; :class:`freud.order.SolidLiquid`).
4. **Structure** of an ordered sphere: the nearest of the perfect FCC, HCP and BCC references in
   the (q4_avg, q6_avg) plane, with q6_avg differences divided by 4 (disorder lowers q6_avg far
   more than q4_avg), the references computed with this same neighbour rule on touching lattices
   (:func:`reference_values`). Everything else is "disordered".

Ordered clusters are the connected groups of ordered spheres joined by solid-like bonds.

Conventions as everywhere in tapdem: ``positions`` (N, 3) in metres, unwrapped is fine (periodic
axes are wrapped here), ``y`` vertical with the floor at ``y = 0``, box ``(Lx, Ly, Lz)`` with
solid walls at 0 and L.  See docs/analysis.md.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, StateError

__all__ = ["STRUCTURES", "BondOrder", "OrderSeries", "order_series", "reference_values", "periodic_axes"]

#: structure codes: ``BondOrder.structure == STRUCTURES.index(name)``
STRUCTURES = ("disordered", "fcc", "hcp", "bcc")

#: the FCC/HCP second neighbour shell sits at sqrt(2) d: a cutoff beyond it mixes shells
_CUTOFF_MAX = 1.41
#: distances to the references count q6_avg differences divided by this: positional disorder
#: lowers q6_avg 3-4 times more than q4_avg (measured: FCC jittered by 6 % of d in every
#: coordinate moves by -0.013 in q4_avg and -0.081 in q6_avg), so q4_avg separates FCC from HCP
_Q6_SCALE = 4.0


def periodic_axes(lateral_walls: str) -> tuple[bool, bool, bool]:
    """Periodic axes of a tapdem box: x and z with periodic lateral walls; y (vertical) never."""
    if lateral_walls not in ("periodic", "solid", "solid-moving"):
        raise InputError(f"lateral_walls must be 'periodic', 'solid' or 'solid-moving', got {lateral_walls!r}")
    p = lateral_walls == "periodic"
    return (p, False, p)


def _freud():
    try:
        import freud
    except ImportError:  # pragma: no cover - a declared dependency
        raise InputError("the order analysis needs freud (pip install freud-analysis)") from None
    return freud


def _check(positions, radii, box, periodic):
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] == 0:
        raise InputError(f"positions must have shape (N, 3) with N >= 1, got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise InputError("positions must be finite")
    try:
        r = np.broadcast_to(np.asarray(radii, dtype=float), (pos.shape[0],)).copy()
    except ValueError:
        raise InputError(f"radii must be a scalar or have shape ({pos.shape[0]},), got {np.shape(radii)}") from None
    if not np.all(r > 0):
        raise InputError("radii must be > 0")
    b = np.asarray(box, dtype=float).reshape(-1)
    if b.shape != (3,) or not np.all(b > 0):
        raise InputError(f"box must be three positive lengths (Lx, Ly, Lz), got {box!r}")
    per = tuple(bool(x) for x in np.broadcast_to(np.asarray(periodic, dtype=bool), (3,)))
    return pos, r, b, per


class BondOrder:
    """Steinhardt order and structure of every sphere's surroundings (freud pattern: parameters
    here, data in :meth:`compute`, results as properties).

    Parameters
    ----------
    cutoff : float
        Neighbours are closer than ``cutoff * (R_i + R_j)``; 1 < cutoff < 1.41.
    solid_threshold : float
        Normalised q6 product above which a bond is solid-like (0 < value < 1).
    min_solid_bonds : int
        Solid-like bonds a sphere needs to count as ordered.

    >>> from tapdem.analysis.lattices import lattice
    >>> pos, box = lattice("fcc", 3, 1.0)
    >>> bo = BondOrder().compute(pos, 0.5 / 2**0.5, box, periodic=True)
    >>> round(float(bo.q6[0]), 4), bo.structure_names[0]
    (0.5745, 'fcc')
    """

    def __init__(self, cutoff: float = 1.2, solid_threshold: float = 0.7, min_solid_bonds: int = 7):
        if not (isinstance(cutoff, (int, float)) and 1.0 < cutoff < _CUTOFF_MAX):
            raise InputError(f"cutoff must be a number in (1, {_CUTOFF_MAX}) (in units of R_i + R_j; at sqrt(2) "
                             f"the second FCC/HCP shell enters), got {cutoff!r}")
        if not (isinstance(solid_threshold, (int, float)) and 0.0 < solid_threshold < 1.0):
            raise InputError(f"solid_threshold must be in (0, 1), got {solid_threshold!r}")
        if isinstance(min_solid_bonds, bool) or not isinstance(min_solid_bonds, (int, np.integer)) \
                or not 1 <= min_solid_bonds <= 14:
            raise InputError(f"min_solid_bonds must be an integer in 1..14, got {min_solid_bonds!r}")
        self.cutoff = float(cutoff)
        self.solid_threshold = float(solid_threshold)
        self.min_solid_bonds = int(min_solid_bonds)
        self._r = None

    def __repr__(self) -> str:
        return (f"BondOrder(cutoff={self.cutoff}, solid_threshold={self.solid_threshold}, "
                f"min_solid_bonds={self.min_solid_bonds})")

    # ------------------------------------------------------------------ compute

    def compute(self, positions, radii, box, periodic=(True, False, True)) -> "BondOrder":
        """Analyse one configuration; returns self.

        Parameters
        ----------
        positions : (N, 3) array (m), unwrapped or wrapped
        radii : float or (N,) array (m)
        box : (Lx, Ly, Lz) (m)
        periodic : bool or 3 bools
            Periodic axes (:func:`periodic_axes`); a non-periodic axis has no images.
        """
        pos, r, b, per = _check(positions, radii, box, periodic)
        res = _analyse(pos, r, b, per, self.cutoff, self.solid_threshold, self.min_solid_bonds)
        ordered = res["ordered"]
        structure = np.zeros(pos.shape[0], dtype=np.int8)
        if np.any(ordered):
            refs = _references(self.cutoff, self.solid_threshold, self.min_solid_bonds)
            names = STRUCTURES[1:]
            ref = np.array([[refs[k]["q4_avg"], refs[k]["q6_avg"]] for k in names])
            qa = np.stack([res["q4_avg"], res["q6_avg"]], axis=1)[ordered]
            d = (qa[:, None, :] - ref[None, :, :]) / np.array([1.0, _Q6_SCALE])
            structure[ordered] = 1 + np.argmin(np.einsum("ijk,ijk->ij", d, d), axis=1)
        res["structure"] = structure
        self._r = res
        return self

    # ------------------------------------------------------------------ results

    def _get(self, name):
        if self._r is None:
            raise StateError(f"BondOrder.{name}: call compute() first")
        return self._r[name]

    neighbor_counts = property(lambda self: self._get("neighbor_counts"), doc="neighbours of each sphere")
    q4 = property(lambda self: self._get("q4"), doc="Steinhardt q4 of each sphere (NaN without neighbours)")
    q6 = property(lambda self: self._get("q6"), doc="Steinhardt q6 of each sphere (NaN without neighbours)")
    w6 = property(lambda self: self._get("w6"), doc="normalised w6 of each sphere")
    q4_avg = property(lambda self: self._get("q4_avg"), doc="Lechner-Dellago averaged q4")
    q6_avg = property(lambda self: self._get("q6_avg"), doc="Lechner-Dellago averaged q6")
    solid_bonds = property(lambda self: self._get("solid_bonds"), doc="solid-like bonds of each sphere")
    ordered = property(lambda self: self._get("ordered"), doc="True where the surroundings are crystal-like")
    structure = property(lambda self: self._get("structure"), doc="structure code (index into STRUCTURES)")
    cluster = property(lambda self: self._get("cluster"),
                       doc="ordered-cluster index (0 = largest), -1 for disordered spheres")

    @property
    def structure_names(self) -> np.ndarray:
        """Structure of each sphere as a name from :data:`STRUCTURES`."""
        return np.asarray(STRUCTURES, dtype=object)[self.structure]

    @property
    def cluster_sizes(self) -> np.ndarray:
        """Sizes of the ordered clusters, largest first."""
        c = self.cluster
        return np.bincount(c[c >= 0]) if np.any(c >= 0) else np.zeros(0, dtype=int)

    def fraction(self, structure: str = "ordered", mask=None) -> float:
        """Fraction of the spheres (of those selected by ``mask``) that are ``structure``
        ("ordered" or one of :data:`STRUCTURES`); NaN if ``mask`` selects none."""
        sel = np.ones(self.structure.size, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if sel.shape != self.structure.shape:
            raise InputError(f"mask must have shape {self.structure.shape}, got {sel.shape}")
        if structure == "ordered":
            hit = self.ordered
        elif structure in STRUCTURES:
            hit = self.structure == STRUCTURES.index(structure)
        else:
            raise InputError(f"structure must be 'ordered' or one of {STRUCTURES}, got {structure!r}")
        n = int(sel.sum())
        return float(np.sum(hit & sel)) / n if n else math.nan

    def profile(self, axis: str = "height", bin_width: float | None = None, mask=None):
        """Ordered fraction against the height above the floor (``axis="height"``) or against the
        distance from the nearest lateral wall (``axis="wall"``; solid walls at 0 and L in x and z).

        Returns ``(bin_centres, fraction, count)``; ``bin_width`` defaults to one mean diameter.
        """
        pos, r = self._get("positions"), self._get("radii")
        d = bin_width if bin_width is not None else 2.0 * float(np.mean(r))
        if not d > 0:
            raise InputError(f"bin_width must be > 0, got {bin_width!r}")
        coord = distance_from(pos, self._get("box"), axis)
        sel = np.ones(len(coord), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        edges = np.arange(0.0, float(coord[sel].max()) + d, d) if np.any(sel) else np.array([0.0, d])
        if edges.size < 2:
            edges = np.array([0.0, d])
        n, _ = np.histogram(coord[sel], edges)
        k, _ = np.histogram(coord[sel & self.ordered], edges)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(n > 0, k / np.maximum(n, 1), np.nan)
        return 0.5 * (edges[1:] + edges[:-1]), frac, n


def distance_from(positions, box, axis: str) -> np.ndarray:
    """Height above the floor (``"height"``: y) or distance from the nearest lateral wall
    (``"wall"``: min(x, Lx - x, z, Lz - z), positions wrapped into the box) of each centre."""
    pos = np.asarray(positions, dtype=float)
    b = np.asarray(box, dtype=float)
    if axis == "height":
        return pos[:, 1].copy()
    if axis == "wall":
        x = np.mod(pos[:, 0], b[0])
        z = np.mod(pos[:, 2], b[2])
        return np.minimum.reduce([x, b[0] - x, z, b[2] - z])
    raise InputError(f"axis must be 'height' or 'wall', got {axis!r}")


def _analyse(pos, r, b, per, cutoff, solid_threshold, min_solid_bonds) -> dict:
    """Neighbours, Steinhardt parameters, solid-like bonds and ordered clusters (freud)."""
    freud = _freud()
    r_max = cutoff * 2.0 * float(r.max())
    for axis in range(3):
        if per[axis] and r_max >= b[axis] / 2:
            raise InputError(f"box: the periodic length along {'xyz'[axis]} ({b[axis]:g} m) must exceed "
                             f"twice the neighbour cutoff ({2 * r_max:g} m)")
    # freud's box is centred on the origin and its pair queries need a periodic box: a
    # non-periodic axis becomes periodic with a gap of more than r_max beyond the outermost
    # centres, so that no sphere sees an image across it
    lengths = b.copy()
    centre = b / 2
    p = pos.copy()
    for axis in range(3):
        if per[axis]:
            p[:, axis] = np.mod(p[:, axis], b[axis])
        else:
            lo, hi = float(p[:, axis].min()), float(p[:, axis].max())
            lengths[axis] = max(b[axis], hi - lo) + 4 * r_max
            centre[axis] = (lo + hi) / 2
    fbox = freud.box.Box(*lengths)
    pts = p - centre
    nl = freud.locality.AABBQuery(fbox, pts).query(pts, {"r_max": r_max, "exclude_ii": True}).toNeighborList()
    nl.filter(nl.distances < cutoff * (r[nl.query_point_indices] + r[nl.point_indices]))
    system = (fbox, pts)
    q46 = freud.order.Steinhardt([4, 6])
    q46.compute(system, neighbors=nl)
    w6 = freud.order.Steinhardt(6, wl=True, wl_normalize=True)
    w6.compute(system, neighbors=nl)
    avg = freud.order.Steinhardt([4, 6], average=True)
    avg.compute(system, neighbors=nl)
    sl = freud.order.SolidLiquid(6, q_threshold=solid_threshold, solid_threshold=min_solid_bonds)
    sl.compute(system, neighbors=nl)
    counts = np.asarray(nl.neighbor_counts)
    solid = np.asarray(sl.num_connections, dtype=int)
    ordered = (solid >= min_solid_bonds) & (counts > 0)
    cluster = np.asarray(sl.cluster_idx, dtype=np.int64).copy()
    cluster[~ordered] = -1
    q = np.asarray(q46.particle_order, dtype=float)
    qa = np.asarray(avg.particle_order, dtype=float)
    return {"positions": pos, "radii": r, "box": b, "periodic": per, "neighbor_counts": counts,
            "q4": q[:, 0], "q6": q[:, 1], "w6": np.asarray(w6.particle_order, dtype=float),
            "q4_avg": qa[:, 0], "q6_avg": qa[:, 1], "solid_bonds": solid, "ordered": ordered,
            "cluster": _relabel(cluster)}


def _relabel(cluster: np.ndarray) -> np.ndarray:
    """Renumber cluster ids 0, 1, ... by decreasing size; -1 stays -1."""
    out = np.full_like(cluster, -1)
    ids = cluster[cluster >= 0]
    if ids.size == 0:
        return out
    uniq, counts = np.unique(ids, return_counts=True)
    order = uniq[np.argsort(-counts, kind="stable")]
    new = {int(old): k for k, old in enumerate(order)}
    sel = cluster >= 0
    out[sel] = [new[int(c)] for c in cluster[sel]]
    return out


@functools.lru_cache(maxsize=16)
def _references(cutoff: float, solid_threshold: float, min_solid_bonds: int) -> dict:
    from .lattices import lattice, touching_radius

    refs = {}
    for kind, cells in (("fcc", 3), ("hcp", (4, 3, 3)), ("bcc", 4)):
        pos, box = lattice(kind, cells, 1.0)
        radii = np.full(pos.shape[0], touching_radius(kind, 1.0))
        res = _analyse(pos, radii, box, (True, True, True), cutoff, solid_threshold, min_solid_bonds)
        refs[kind] = {name: float(np.mean(res[name])) for name in ("q4", "q6", "w6", "q4_avg", "q6_avg")}
        refs[kind]["neighbours"] = float(np.mean(res["neighbor_counts"]))
    return refs


def reference_values(cutoff: float = 1.2, solid_threshold: float = 0.7, min_solid_bonds: int = 7) -> dict:
    """``{"fcc"|"hcp"|"bcc": {"q4", "q6", "w6", "q4_avg", "q6_avg", "neighbours"}}`` of perfect
    touching lattices under this neighbour rule (the classification's references)."""
    BondOrder(cutoff, solid_threshold, min_solid_bonds)  # validates
    return {k: dict(v) for k, v in _references(float(cutoff), float(solid_threshold), int(min_solid_bonds)).items()}


# ====================================================================== per tap


@dataclass(frozen=True)
class OrderSeries:
    """Ordered-structure summary of every snapshot of a run (one element per snapshot tap).

    Fractions are over the spheres whose centre lies in the measured region, the lowest
    ``region`` (0.8) of the fill height (as for the bulk solids fraction, D9), which leaves out
    the free surface where every sphere lacks neighbours above it.
    """

    taps: np.ndarray
    ordered: np.ndarray  #: fraction of ordered spheres
    fcc: np.ndarray
    hcp: np.ndarray
    bcc: np.ndarray
    largest_cluster: np.ndarray  #: spheres in the largest ordered cluster / spheres in the region
    floor_ordered: np.ndarray  #: ordered fraction of the spheres within ``near`` of the floor
    wall_ordered: np.ndarray  #: ordered fraction within ``near`` of a solid lateral wall (NaN if periodic)
    interior_ordered: np.ndarray  #: ordered fraction of the rest of the region
    ordered_height: np.ndarray  #: mean height of the ordered spheres above the floor (m)
    near: float  #: width of the floor and wall layers (m)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def order_series(snapshots, box, periodic, region: float = 0.8, near_diameters: float = 2.0,
                 **order_options) -> OrderSeries:
    """Bond-order analysis of a sequence of snapshots of one bed.

    Parameters
    ----------
    snapshots : iterable of (tap, positions, radii)
        The tap number, the (N, 3) sphere centres (m) and the (N,) radii (m) of each snapshot.
    box : (3,) array
        Box edges (m), as :attr:`tapdem.Scene.box`.
    periodic : (3,) bool
        Periodic axes (:func:`periodic_axes`); with periodic lateral walls no wall layer exists.
    region : float
        Fraction of the fill height (max(y + R)) whose spheres are counted (0 < region <= 1).
    near_diameters : float
        Width of the floor and wall layers, in mean diameters.
    **order_options
        Passed to :class:`BondOrder` (cutoff, solid_threshold, min_solid_bonds).

    A run file's snapshots are analysed by :func:`tapdem.rundata.order_per_tap`.
    """
    if not 0 < region <= 1:
        raise InputError(f"region must be in (0, 1], got {region!r}")
    if not near_diameters > 0:
        raise InputError(f"near_diameters must be > 0, got {near_diameters!r}")
    per = tuple(bool(p) for p in periodic)
    bo = BondOrder(**order_options)
    rows = []
    near = math.nan
    for tap, pos, rad in snapshots:
        pos = np.asarray(pos, dtype=float)
        rad = np.asarray(rad, dtype=float)
        bo.compute(pos, rad, box, per)
        near = near_diameters * 2.0 * float(np.mean(rad))
        top = float(np.max(pos[:, 1] + rad))
        in_region = pos[:, 1] < region * top
        floor = in_region & (pos[:, 1] < near)
        if per[0]:
            wall = np.zeros_like(in_region)
        else:
            wall = in_region & (distance_from(pos, box, "wall") < near) & ~floor
        interior = in_region & ~floor & ~wall
        sizes = [np.sum((bo.cluster == c) & in_region) for c in range(bo.cluster_sizes.size)]
        n_region = max(int(in_region.sum()), 1)
        ordered = bo.ordered & in_region
        rows.append((int(tap), bo.fraction("ordered", in_region), bo.fraction("fcc", in_region),
                     bo.fraction("hcp", in_region), bo.fraction("bcc", in_region),
                     (max(sizes) if sizes else 0) / n_region, bo.fraction("ordered", floor),
                     bo.fraction("ordered", wall) if not per[0] else math.nan,
                     bo.fraction("ordered", interior),
                     float(np.mean(pos[ordered, 1])) if np.any(ordered) else math.nan))
    cols = list(zip(*rows)) if rows else [[]] * 10
    arr = [np.asarray(c, dtype=float) for c in cols]
    return OrderSeries(np.asarray(cols[0], dtype=np.int64), *arr[1:], near=near)
