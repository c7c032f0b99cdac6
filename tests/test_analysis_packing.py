"""Bulk and Voronoi solids fraction (tapdem.analysis.packing) on analytically known inputs."""

import numpy as np
import pytest

from tapdem.analysis import lattices, packing

trapezoid = getattr(np, "trapezoid", None) or np.trapz

NU_SC = np.pi / 6.0  # 0.5236
NU_BCC = np.pi * np.sqrt(3.0) / 8.0  # 0.6802
NU_FCC = np.pi / np.sqrt(18.0)  # 0.7405


# ------------------------------------------------------------------ spherical cap


@pytest.mark.parametrize("h_over_r", [1.0 / 3.0, 1.0, 1.7])
def test_cap_volume_against_numerical_integration(h_over_r):
    R = 0.01
    h = h_over_r * R
    z = np.linspace(-R, -R + h, 200001)
    numeric = trapezoid(np.pi * (R * R - z * z), z)
    assert packing.spherical_cap_volume(R, h) == pytest.approx(numeric, rel=1e-9)
    # the same cap as the part of a sphere centred at y = 0.3 below the plane y = 0.3 - R + h
    yc = 0.3
    slab = packing.sphere_slab_volume(np.array([yc]), np.array([R]), 0.0, yc - R + h)[0]
    assert slab == pytest.approx(numeric, rel=1e-9)


def test_cap_volume_limits():
    R = 0.5
    assert packing.spherical_cap_volume(R, R) == pytest.approx(2.0 / 3.0 * np.pi * R**3, rel=1e-14)
    assert packing.spherical_cap_volume(R, 2 * R) == pytest.approx(4.0 / 3.0 * np.pi * R**3, rel=1e-14)
    assert packing.spherical_cap_volume(R, 0.0) == 0.0


# ------------------------------------------------------------------ fill height, bulk fraction


def test_fill_height():
    pos = np.array([[0.0, 0.1, 0.0], [0.0, 0.3, 0.0], [0.0, 0.25, 0.0]])
    r = np.array([0.01, 0.01, 0.08])
    assert packing.fill_height(pos, r) == pytest.approx(0.33)


def test_bulk_sc_tangent_to_floor_exact_plane():
    a = 0.02  # d = a, touching
    pos, box = lattices.lattice("sc", (4, 6, 4), a, offset=(a / 2, a / 2, a / 2))
    R = a / 2
    res = packing.bulk_packing(pos, R, box, fraction=0.5)
    assert res.fill_height == pytest.approx(6 * a)
    assert res.measure_height == pytest.approx(3 * a)
    assert res.box_volume == pytest.approx(box[0] * box[2] * 3 * a)
    assert res.solids_fraction == pytest.approx(NU_SC, rel=1e-12)
    assert res.sphere_volume == pytest.approx(16 * 3 * np.pi * a**3 / 6, rel=1e-12)


def test_bulk_sc_default_fraction_cut_layer_hand_cap_sum():
    # H = 6a, plane at 4.8a: 4 whole layers + the layer centred at 4.5a cut with a cap h = 0.8a
    a = 1.0
    pos, box = lattices.lattice("sc", (3, 6, 3), a, offset=(0.0, a / 2, 0.0))
    R = a / 2
    h = 0.8 * a
    per_column = 4 * (4.0 / 3.0) * np.pi * R**3 + np.pi * h * h * (3 * R - h) / 3.0
    expected = per_column / (a * a * 4.8 * a)
    assert packing.bulk_solids_fraction(pos, R, box) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("kind,nu", [("fcc", NU_FCC), ("bcc", NU_BCC), ("sc", NU_SC)])
def test_bulk_lattice_with_layer_on_floor(kind, nu):
    # Lattice planes at y = k*a/2 (SC: k*a) with the lowest plane on the floor: the floor cuts
    # those spheres in half and the layer below would not reach y > 0 (R < a/2), so the slab
    # [0, m*a] has exactly the density of the infinite crystal.
    a = 0.03
    pos, box = lattices.lattice(kind, (3, 5, 3), a, offset=(a / 4, 0.0, a / 4))
    R = lattices.touching_radius(kind, a)
    H = packing.fill_height(pos, R)
    assert H == pytest.approx(pos[:, 1].max() + R)
    got = packing.bulk_solids_fraction(pos, R, box, fraction=3 * a / H)
    assert got == pytest.approx(nu, rel=1e-12)
    got2 = packing.bulk_solids_fraction(pos, R, box, fraction=0.75, height=4 * a)
    assert got2 == pytest.approx(nu, rel=1e-12)


def test_bulk_generic_plane_against_grid_integration():
    rng = np.random.default_rng(7)
    n = 60
    box = np.array([0.1, 0.5, 0.08])
    r = rng.uniform(0.004, 0.012, n)
    pos = np.column_stack([rng.uniform(0, box[0], n), rng.uniform(0.0, 0.2, n), rng.uniform(0, box[2], n)])
    pos[0, 1] = 0.3 * r[0]  # a sphere through the floor: its part below y = 0 is not counted
    res = packing.bulk_packing(pos, r, box, fraction=0.63)
    hm = res.measure_height
    y = np.linspace(0.0, hm, 400001)
    area = np.clip(r[None, :] ** 2 - (y[:, None] - pos[None, :, 1]) ** 2, 0.0, None).sum(axis=1) * np.pi
    vol = trapezoid(area, y)
    assert res.fill_height == pytest.approx(np.max(pos[:, 1] + r))
    assert res.sphere_volume == pytest.approx(vol, rel=1e-7)
    assert res.solids_fraction == pytest.approx(vol / (box[0] * box[2] * hm), rel=1e-7)


def test_bulk_rejects_bad_input():
    pos = np.zeros((2, 3)) + 0.5
    with pytest.raises(ValueError):
        packing.bulk_solids_fraction(pos, 0.1, (1, 1, 1), fraction=0.0)
    with pytest.raises(ValueError):
        packing.bulk_solids_fraction(pos, 0.1, (1, 1))
    with pytest.raises(ValueError):
        packing.bulk_solids_fraction(pos, [0.1, 0.1, 0.1], (1, 1, 1))


# ------------------------------------------------------------------ Voronoi


def _top_layer(pos):
    return np.isclose(pos[:, 1], pos[:, 1].max())


def test_voronoi_sc_floor_closes_cells_exactly():
    # centres at y = a/2 + k a: the floor mirror continues the lattice, so every cell is a cube
    a = 0.02
    pos, box = lattices.lattice("sc", (4, 5, 4), a, offset=(0.3 * a, a / 2, 0.7 * a))
    nu = packing.voronoi_solids_fraction(pos, a / 2, box)
    top = _top_layer(pos)
    assert np.all(np.isnan(nu[top]))
    assert not np.any(np.isnan(nu[~top]))
    np.testing.assert_allclose(nu[~top], NU_SC, rtol=1e-9)


def test_voronoi_sc_solid_lateral_walls():
    a = 1.0
    pos, box = lattices.lattice("sc", (3, 4, 3), a, offset=(a / 2, a / 2, a / 2))
    nu = packing.voronoi_solids_fraction(pos, a / 2, box, periodic=(False, False, False))
    top = _top_layer(pos)
    assert np.all(np.isnan(nu[top]))
    np.testing.assert_allclose(nu[~top], NU_SC, rtol=1e-9)


@pytest.mark.parametrize("periodic", [True, False], ids=["periodic", "solid"])
def test_voronoi_random_in_a_box_with_lx_ne_lz(periodic):
    """Random centres in a 1.0 x 0.6 box (x by z), periodic in x and z or between solid walls:
    each measured cell's volume equals the volume of the grid points whose nearest centre it is
    (minimum images with each axis's own period; with walls, none), so the images across the z
    faces (or the mirrors at z = Lz) must use Lz. Seen to fail with the lateral images of both axes
    taken with Lx (a lattice test cannot: a lattice is commensurate with both periods)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(5)
    n, lx, lz = 80, 1.0, 0.6
    box = np.array([lx, 1.0, lz])
    pos = np.column_stack([rng.uniform(0, lx, n), rng.uniform(0.05, 0.6, n), rng.uniform(0, lz, n)])
    r = np.full(n, 0.04)
    per = (periodic, False, periodic)
    vols = packing.voronoi_cell_volumes(pos, r, box, periodic=per, margin=0.6)
    ok = ~np.isnan(vols)
    assert ok.sum() >= 20
    h = 0.01
    gx, gz = (np.arange(int(lx / h)) + 0.5) * h, (np.arange(int(lz / h)) + 0.5) * h
    top = np.max(pos[:, 1] + r)
    gy = (np.arange(int(np.ceil(top / h))) + 0.5) * h
    X, Y, Z = np.meshgrid(gx, gy, gz, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    tree = cKDTree(pos, boxsize=[lx, 1e6, lz]) if periodic else cKDTree(pos)
    _, owner = tree.query(pts)
    counts = np.bincount(owner, minlength=n) * h**3
    np.testing.assert_allclose(vols[ok], counts[ok], rtol=0.04, atol=3e-4)


@pytest.mark.parametrize("kind,nu_exact", [("fcc", NU_FCC), ("bcc", NU_BCC), ("sc", NU_SC)])
def test_voronoi_lattice_bulk_value(kind, nu_exact):
    a = 0.02
    y0 = 0.5 * a
    pos, box = lattices.lattice(kind, (3, 5, 3), a, offset=(0.1 * a, y0, 0.2 * a))
    R = lattices.touching_radius(kind, a)
    nu = packing.voronoi_solids_fraction(pos, R, box)
    ytop = pos[:, 1].max()
    bulk = (pos[:, 1] >= y0 + 1.5 * a - 1e-12) & (pos[:, 1] <= ytop - 1.5 * a + 1e-12)
    assert bulk.sum() >= 4 * len(pos) // 10 // 2
    assert not np.any(np.isnan(nu[bulk]))
    np.testing.assert_allclose(nu[bulk], nu_exact, rtol=1e-9)
    assert np.all(np.isnan(nu[_top_layer(pos)]))  # free surface: not measured
    # unwrapped positions (one image away) give the same answer
    shifted = pos.copy()
    shifted[::3, 0] += box[0]
    shifted[1::3, 2] -= 2 * box[2]
    np.testing.assert_array_equal(np.isnan(packing.voronoi_solids_fraction(shifted, R, box)), np.isnan(nu))
    np.testing.assert_allclose(packing.voronoi_solids_fraction(shifted, R, box)[bulk], nu_exact, rtol=1e-9)


def test_voronoi_unequal_radii_is_plain_voronoi():
    # plain (not radical) tessellation: the cells stay cubes whatever the radii
    a = 1.0
    pos, box = lattices.lattice("sc", (4, 4, 4), a, offset=(0.0, a / 2, 0.0))
    r = np.where(np.arange(len(pos)) % 2 == 0, 0.5, 0.3)
    nu = packing.voronoi_solids_fraction(pos, r, box)
    ok = ~_top_layer(pos)
    np.testing.assert_allclose(nu[ok], 4.0 / 3.0 * np.pi * r[ok] ** 3 / a**3, rtol=1e-9)


def test_voronoi_random_against_nearest_centre_grid():
    # independent check: cell volume = volume of the grid points (x, z periodic, y >= floor)
    # whose nearest centre (minimum image) is the particle
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    n = 120
    box = np.array([1.0, 1.0, 1.0])
    pos = np.column_stack([rng.uniform(0, 1, n), rng.uniform(0.05, 0.9, n), rng.uniform(0, 1, n)])
    r = np.full(n, 0.05)
    vols = packing.voronoi_cell_volumes(pos, r, box, margin=1.0)  # sparse: images of the whole box
    ok = ~np.isnan(vols)
    assert ok.sum() >= 30
    # the default margin (3 diameters) is too small for some of these sparse cells: those are
    # NaN, never wrong
    v_default = packing.voronoi_cell_volumes(pos, r, box)
    ok_d = ~np.isnan(v_default)
    np.testing.assert_allclose(v_default[ok_d], vols[ok_d], rtol=1e-9)
    top = np.max(pos[:, 1] + r)
    m = 100
    g = (np.arange(m) + 0.5) / m
    my = int(np.ceil(top * m))
    gy = (np.arange(my) + 0.5) / m
    X, Y, Z = np.meshgrid(g, gy, g, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    tree = cKDTree(pos, boxsize=[1.0, 1e6, 1.0])
    _, owner = tree.query(pts)
    counts = np.bincount(owner, minlength=n) / m**3
    np.testing.assert_allclose(vols[ok], counts[ok], rtol=0.03, atol=2e-4)
    nu = packing.voronoi_solids_fraction(pos, r, box, margin=1.0)
    np.testing.assert_allclose(nu[ok], 4.0 / 3.0 * np.pi * 0.05**3 / vols[ok], rtol=1e-12)


def test_voronoi_rejects_periodic_y():
    pos, box = lattices.lattice("sc", 3, 1.0, offset=(0, 0.5, 0))
    with pytest.raises(ValueError):
        packing.voronoi_solids_fraction(pos, 0.5, box, periodic=(True, True, True))


# ------------------------------------------------------------------ lattices


@pytest.mark.parametrize("kind,per_cell", [("sc", 1), ("bcc", 2), ("fcc", 4)])
def test_lattice_counts_and_nearest_neighbour(kind, per_cell):
    from scipy.spatial import cKDTree

    a = 0.7
    pos, box = lattices.lattice(kind, (2, 3, 4), a, offset=(0.01, 0.02, 0.03))
    assert pos.shape == (24 * per_cell, 3)
    np.testing.assert_allclose(box, [1.4, 2.1, 2.8])
    wrapped = np.mod(pos, box)
    d, _ = cKDTree(wrapped, boxsize=box).query(wrapped, k=2)
    np.testing.assert_allclose(d[:, 1], 2 * lattices.touching_radius(kind, a), rtol=1e-12)
    assert lattices.packing_fraction(kind) == pytest.approx(
        per_cell * 4.0 / 3.0 * np.pi * lattices.touching_radius(kind, a) ** 3 / a**3, rel=1e-12)
