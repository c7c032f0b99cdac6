"""Solids fraction of a tapped bed: bulk (thesis Sec. 2.5; docs/model.md §9, D9) and local Voronoi (Eq. 2.7).

Pure numpy/scipy; works on plain arrays, so it can be used on synthetic data and on snapshots
from :class:`tapdem.Simulation` alike.

Conventions (tapdem): ``positions`` is ``(N, 3)`` in metres, ``y`` (column 1) is vertical, the
floor's rest position is ``y = floor`` (0 by default), the box is ``(Lx, Ly, Lz)``.  Along a
periodic lateral axis positions may be unwrapped (D11); they are wrapped into ``[0, L)`` here
where that matters (the Voronoi tessellation).  The particle volume is ``pi d^3/6`` (D8: the
thesis's Eq. 2.7 misprints it as ``pi d^2/3``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection, Voronoi
from scipy.spatial import QhullError

__all__ = [
    "BulkPacking",
    "fill_height",
    "sphere_slab_volume",
    "spherical_cap_volume",
    "bulk_packing",
    "bulk_solids_fraction",
    "voronoi_cell_volumes",
    "voronoi_solids_fraction",
    "TUBE_SIDES",
]

#: sides of the regular polygon of the tube's cross-section area that stands for the circle when a
#: Voronoi cell is cut by a cylindrical wall: radially within ``pi^2/(3 M^2) R`` (2e-7 R) of it
TUBE_SIDES = 4096


def _as_positions(positions) -> np.ndarray:
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {pos.shape}")
    if pos.shape[0] == 0:
        raise ValueError("positions is empty")
    return pos


def _as_radii(radii, n: int) -> np.ndarray:
    r = np.asarray(radii, dtype=float)
    try:
        r = np.broadcast_to(r, (n,))
    except ValueError:
        raise ValueError(f"radii must be a scalar or have shape ({n},), got {r.shape}") from None
    if np.any(~(r > 0)):
        raise ValueError("radii must be > 0")
    return r


def _as_box(box) -> np.ndarray:
    b = np.asarray(box, dtype=float).reshape(-1)
    if b.shape != (3,) or np.any(~(b > 0)):
        raise ValueError(f"box must be three positive lengths (Lx, Ly, Lz), got {box!r}")
    return b


def spherical_cap_volume(radius, h):
    """Volume ``pi h^2 (3R - h)/3`` of the cap of height ``h`` (``0 <= h <= 2R``) of a sphere."""
    radius = np.asarray(radius, dtype=float)
    h = np.clip(np.asarray(h, dtype=float), 0.0, 2.0 * radius)
    return np.pi * h * h * (3.0 * radius - h) / 3.0


def sphere_slab_volume(centres_y, radii, y_lo, y_hi):
    """Volume of each sphere lying between the horizontal planes ``y = y_lo`` and ``y = y_hi``.

    With ``z = y - y_c`` clipped to ``[-R, R]``, the volume is the integral of the cross-section
    ``pi (R^2 - z^2)``: ``pi [R^2 (z_hi - z_lo) - (z_hi^3 - z_lo^3)/3]``.  A sphere cut by one
    plane gives its spherical cap ``pi h^2 (3R - h)/3``, a sphere entirely inside gives
    ``4 pi R^3/3``, a sphere entirely outside gives 0.
    """
    yc = np.asarray(centres_y, dtype=float)
    r = np.asarray(radii, dtype=float)
    z_lo = np.clip(y_lo - yc, -r, r)
    z_hi = np.clip(y_hi - yc, -r, r)
    z_hi = np.maximum(z_hi, z_lo)
    return np.pi * (r * r * (z_hi - z_lo) - (z_hi**3 - z_lo**3) / 3.0)


def fill_height(positions, radii, floor: float = 0.0) -> float:
    """Fill height ``H = max_i(y_i + R_i) - floor`` (D9): highest sphere top above the floor.

    ``floor`` is the floor's *rest* position (0 in tapdem), so measure the bed at rest.
    """
    pos = _as_positions(positions)
    r = _as_radii(radii, pos.shape[0])
    return float(np.max(pos[:, 1] + r) - floor)


@dataclass(frozen=True)
class BulkPacking:
    """Result of :func:`bulk_packing`. Heights are measured from the floor's rest position."""

    solids_fraction: float  #: sphere_volume / box_volume
    fill_height: float  #: H (m): the given height, or max(y + R) - floor
    measure_height: float  #: fraction * H (m): height of the measuring plane above the floor
    sphere_volume: float  #: sphere volume between the floor and the measuring plane (m^3)
    box_volume: float  #: Lx * Lz * measure_height (m^3)


def bulk_packing(positions, radii, box, fraction: float = 0.8, height=None, floor: float = 0.0,
                 area: float | None = None) -> BulkPacking:
    """Bulk solids fraction of the lowest ``fraction`` of the fill height (thesis Sec. 2.5, D9).

    The measured region is the slab ``floor <= y <= floor + fraction*H`` of the full cross-section
    ``Lx * Lz`` (or ``area`` [m^2] if given: ``pi R^2`` of a cylindrical container,
    ``Scene.cross_section``, docs/model.md §4.1), where ``H`` is ``height`` if given, else
    :func:`fill_height`.  Every sphere
    contributes the part of its volume inside the slab: spheres entirely below the measuring plane
    count whole, spheres cut by it contribute their cap ``pi h^2 (3R - h)/3``.  The integration
    interval is clipped at the floor: the part of a sphere below ``y = floor`` (a sphere
    overlapping the floor contact, a tiny volume in a bed at rest) is *not* counted, consistent
    with the box volume, which also starts at the floor.  The lateral extent is not clipped: in
    a periodic box a sphere straddling a lateral face has its other part represented by its
    image, so counting it whole is exact; with solid walls spheres do not cross the walls.
    """
    pos = _as_positions(positions)
    r = _as_radii(radii, pos.shape[0])
    b = _as_box(box)
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    H = fill_height(pos, r, floor) if height is None else float(height)
    if not H > 0:
        raise ValueError(f"fill height must be > 0, got {H!r}")
    hm = fraction * H
    vol = float(np.sum(sphere_slab_volume(pos[:, 1], r, floor, floor + hm)))
    if area is None:
        box_vol = float(b[0] * b[2] * hm)
    else:
        if not (math.isfinite(area) and area > 0):
            raise ValueError(f"area must be > 0, got {area!r}")
        box_vol = float(area * hm)
    return BulkPacking(vol / box_vol, H, hm, vol, box_vol)


def bulk_solids_fraction(positions, radii, box, fraction: float = 0.8, height=None, floor: float = 0.0,
                         area: float | None = None) -> float:
    """Bulk solids fraction (float); see :func:`bulk_packing` for the definition."""
    return bulk_packing(positions, radii, box, fraction=fraction, height=height, floor=floor,
                        area=area).solids_fraction


# ------------------------------------------------------------------------------------------------
# Local (Voronoi) solids fraction
# ------------------------------------------------------------------------------------------------


def _tube_mirrors(pos: np.ndarray, cylinder, margin: float) -> np.ndarray:
    """Mirror images of the centres through tangent planes of the tube ``cylinder = (x_c, z_c, R)``
    that lie within ``margin`` of them: through the plane at the centre's own azimuth (its nearest
    wall point), and through those of 12 fixed azimuths (which close the cells of a tube only a
    few diameters wide).  The bisector of a centre and its mirror is that tangent plane, and the
    tube lies on the centre's side of every tangent plane, so no mirror is nearer than its centre
    to any point inside the tube: the cells of the real centres, cut by the tube, are exact
    whichever mirrors are added (they only close the cells)."""
    xc, zc, rc = cylinder
    dx, dz = pos[:, 0] - xc, pos[:, 2] - zc
    own = np.arctan2(dz, dx)
    phis = [own[:, None], np.broadcast_to(np.arange(12) * (np.pi / 6), (pos.shape[0], 12))]
    extra = []
    for phi in np.concatenate(phis, axis=1).T:
        ux, uz = np.cos(phi), np.sin(phi)
        gap = rc - (dx * ux + dz * uz)  # distance of the centre to the tangent plane at azimuth phi
        sel = gap <= margin
        if np.any(sel):
            p = pos[sel].copy()
            p[:, 0] += 2.0 * gap[sel] * ux[sel]
            p[:, 2] += 2.0 * gap[sel] * uz[sel]
            extra.append(p)
    return np.concatenate(extra, axis=0) if extra else np.empty((0, 3))


def _extend_points(pos: np.ndarray, box: np.ndarray, periodic, floor: float, margin: float, cylinder=None):
    """Add periodic images / wall mirrors / floor mirrors within ``margin`` of the boundaries
    (with ``cylinder``, mirrors through the tube's tangent planes instead of the lateral walls').

    Returns the extended point array (originals first) and the bounds ``lo, hi`` of the region in
    which the extended set is complete (every point that would exist there is present).
    """
    pts = pos
    lo = np.full(3, -np.inf)
    hi = np.full(3, np.inf)
    if cylinder is not None:
        # the cells are cut by the tube itself (_clip_to_tube): exact without a lateral bound
        pts = np.concatenate([pts, _tube_mirrors(pos, cylinder, margin)], axis=0)
    for axis in (0, 2) if cylinder is None else ():
        L = box[axis]
        x = pts[:, axis]
        extra = []
        if periodic[axis]:
            n_rep = int(np.ceil(margin / L))
            for k in range(-n_rep, n_rep + 1):
                if k == 0:
                    continue
                xs = x + k * L
                sel = (xs >= -margin) & (xs <= L + margin)
                if np.any(sel):
                    p = pts[sel].copy()
                    p[:, axis] = xs[sel]
                    extra.append(p)
        else:
            # solid walls at 0 and L: mirror images close the cells exactly at the wall planes
            for plane in (0.0, L):
                xs = 2.0 * plane - x
                sel = np.abs(x - plane) <= margin
                if np.any(sel):
                    p = pts[sel].copy()
                    p[:, axis] = xs[sel]
                    extra.append(p)
        if extra:
            pts = np.concatenate([pts] + extra, axis=0)
        lo[axis], hi[axis] = -margin, L + margin
    # floor: mirror through y = floor (the cells are closed by the floor plane, as by a wall)
    y = pts[:, 1]
    sel = (y - floor) <= margin
    if np.any(sel):
        p = pts[sel].copy()
        p[:, 1] = 2.0 * floor - y[sel]
        pts = np.concatenate([pts, p], axis=0)
    lo[1] = floor - margin
    return pts, lo, hi


def _as_cylinder(cylinder, periodic):
    if cylinder is None:
        return None
    c = tuple(float(v) for v in np.asarray(cylinder, dtype=float).reshape(-1))
    if len(c) != 3 or not all(math.isfinite(v) for v in c) or not c[2] > 0:
        raise ValueError(f"cylinder must be (x_axis, z_axis, radius) with radius > 0, got {cylinder!r}")
    if periodic[0] or periodic[2]:
        raise ValueError("cylinder: a tube has no periodic lateral axis (periodic must be (False, False, False))")
    return c


def _clip_to_tube(v: np.ndarray, hull: ConvexHull, centre: np.ndarray, cylinder) -> float:
    """Volume of the convex cell (vertices ``v``, hull ``hull``, generator ``centre``) inside the
    tube: the cell's own volume if no vertex is outside; else the volume of its intersection with
    the prism over the regular TUBE_SIDES-gon of area ``pi R^2`` (the faces some vertex lies
    beyond), by qhull's half-space intersection about the generator, which lies inside both."""
    xc, zc, rc = cylinder
    dx, dz = v[:, 0] - xc, v[:, 2] - zc
    m = TUBE_SIDES
    rp = rc * math.sqrt(2.0 * math.pi / (m * math.sin(2.0 * math.pi / m)))  # circumradius of equal area
    apothem = rp * math.cos(math.pi / m)
    if np.max(np.hypot(dx, dz)) <= apothem:
        return float(hull.volume)
    phi = (np.arange(m) + 0.5) * (2.0 * np.pi / m)
    ux, uz = np.cos(phi), np.sin(phi)
    beyond = np.any(np.outer(dx, ux) + np.outer(dz, uz) > apothem, axis=0)
    faces = np.zeros((int(np.sum(beyond)), 4))
    faces[:, 0], faces[:, 2] = ux[beyond], uz[beyond]
    faces[:, 3] = -(apothem + ux[beyond] * xc + uz[beyond] * zc)
    hs = HalfspaceIntersection(np.concatenate([hull.equations, faces], axis=0), np.asarray(centre, dtype=float))
    return float(ConvexHull(hs.intersections).volume)


def voronoi_cell_volumes(positions, radii, box, periodic=(True, False, True), floor: float = 0.0,
                         margin=None, top=None, cylinder=None) -> np.ndarray:
    """Volume of each particle's Voronoi cell, NaN where the cell is not measured.

    See :func:`voronoi_solids_fraction` for the construction and the NaN rules.  ``top`` is the
    absolute height of the free surface (default ``max(y + R)``); ``cylinder`` the tube
    ``(x_axis, z_axis, R)`` that bounds the cells instead of the box's lateral walls.
    """
    pos = _as_positions(positions).copy()
    n = pos.shape[0]
    r = _as_radii(radii, n)
    b = _as_box(box)
    periodic = tuple(bool(p) for p in periodic)
    if len(periodic) != 3:
        raise ValueError("periodic must have three entries (x, y, z)")
    if periodic[1]:
        raise ValueError("the vertical axis (y) cannot be periodic: the floor is always solid")
    cyl = _as_cylinder(cylinder, periodic)
    if margin is None:
        margin = 3.0 * 2.0 * float(np.max(r))  # three diameters
    margin = float(margin)
    if not margin > 0:
        raise ValueError(f"margin must be > 0, got {margin!r}")
    for axis in (0, 2):
        if periodic[axis]:
            pos[:, axis] = np.mod(pos[:, axis], b[axis])
    top_y = float(np.max(pos[:, 1] + r)) if top is None else float(top)

    pts, lo, hi = _extend_points(pos, b, periodic, float(floor), margin, cyl)
    if pts.shape[0] < 5:
        raise ValueError("too few points for a 3-D Voronoi tessellation")
    vor = Voronoi(pts)
    tol = 1e-9 * float(np.max(b))

    vols = np.full(n, np.nan)
    for i in range(n):
        region = vor.regions[vor.point_region[i]]
        if len(region) == 0 or -1 in region:
            continue  # unbounded cell (free surface)
        v = vor.vertices[region]
        if np.max(v[:, 1]) > top_y + tol:
            continue  # the cell reaches above the free surface
        # security radius: the cell is exact only if every vertex's empty ball lies in the region
        # where the extended point set is complete
        rad = np.linalg.norm(v - pos[i], axis=1)[:, None]
        if np.any(v - rad < lo - tol) or np.any(v + rad > hi + tol):
            continue  # margin too small for this cell
        try:
            hull = ConvexHull(v)
            vols[i] = hull.volume if cyl is None else _clip_to_tube(v, hull, pos[i], cyl)
        except QhullError:
            continue
    return vols


def voronoi_solids_fraction(positions, radii, box, periodic=(True, False, True), floor: float = 0.0,
                            margin=None, top=None, cylinder=None) -> np.ndarray:
    """Local solids fraction ``nu_i = (pi d_i^3/6) / V_cell,i`` of every particle (thesis Eq. 2.7, D8).

    Construction.  The cells are those of the ordinary (point) Voronoi tessellation of the sphere
    centres, computed by qhull (:class:`scipy.spatial.Voronoi`); each cell volume is the volume of
    the convex hull (:class:`scipy.spatial.ConvexHull`) of its vertices.  With unequal radii this
    is still the plain Voronoi tessellation of the centres, *not* the radical (Laguerre)
    tessellation, so the cell faces are mid-planes regardless of size.  To close the cells at the
    boundaries the centres are extended, within ``margin`` (default three largest diameters) of
    each boundary, by

    * periodic images (shifted by ``+-Lx`` / ``+-Lz``) along a periodic lateral axis (positions
      are first wrapped into ``[0, L)``);
    * mirror images through the wall planes ``0`` and ``L`` along a non-periodic lateral axis;
    * mirror images through the floor plane ``y = floor``, so that the floor closes the bottom
      cells exactly as a wall would (the mirror of the tessellation is the tessellation itself,
      so the floor plane is a union of cell faces).

    In a cylindrical container (``cylinder = (x_axis, z_axis, R)``, ``Scene.cylinder``;
    docs/model.md §4.1) the lateral walls are the tube's: each cell is the Voronoi cell of the
    centres cut by the curved wall.  The centres are mirrored through the tube's tangent planes
    (at their own azimuth and at 12 fixed ones, within ``margin``), which only closes the cells:
    a mirror is never nearer than its centre to a point inside the tube.  A cell with a vertex
    outside is intersected with the prism over the regular ``TUBE_SIDES``-gon (4096 sides) of
    the tube's area, radially within 2e-7 R of the circle; a single column of spheres of
    diameter ``d`` stacked at pitch ``d`` in a tube of diameter ``D`` gets ``(2/3) (d/D)^2``.

    Not measured (``NaN``):

    * particles whose cell is unbounded (the free surface);
    * particles whose cell has a vertex above the free surface ``top`` (default the fill level
      ``max_i(y_i + R_i)``), i.e. cells closed only by the absence of particles above;
    * particles whose cell is not guaranteed exact with the chosen ``margin`` (some vertex's
      empty circumsphere leaves the region in which the images are complete); this does not
      happen for a dense bed and the default margin.

    Centres are assumed to lie above the floor (``y_i > floor``) and, for solid lateral walls,
    inside ``[0, L]``.

    Returns
    -------
    (N,) float array of local solids fractions, NaN for the particles not measured.
    """
    pos = _as_positions(positions)
    r = _as_radii(radii, pos.shape[0])
    vols = voronoi_cell_volumes(pos, r, box, periodic=periodic, floor=floor, margin=margin, top=top,
                                cylinder=cylinder)
    return (4.0 / 3.0) * np.pi * r**3 / vols
