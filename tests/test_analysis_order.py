"""Ordered-structure detection (tapdem.analysis.order): Steinhardt q4, q6, w6 of perfect lattices
against an independent computation and the textbook values, rotation invariance, the neighbour
rule along periodic and non-periodic axes, the FCC / HCP / BCC / disordered classification, and
where a run's ordered spheres sit (`order_per_tap`, `tapdem order`)."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from scipy.special import sph_harm_y
from scipy.spatial.transform import Rotation

import tapdem
from tapdem.analysis.data import fcc_bed, random_packing
from tapdem.analysis.lattices import lattice, touching_radius
from tapdem.analysis.order import STRUCTURES, BondOrder, periodic_axes, reference_values
from tapdem.rundata import order_per_tap, synthetic_run

from conftest import small_scene
from tapdem.errors import InputError, StateError

#: q4, q6 and normalised w6 of the perfect lattices (Steinhardt, Nelson & Ronchetti 1983; BCC with
#: its 8 + 6 neighbours): geometric constants, also recomputed independently below
TEXTBOOK = {"fcc": (0.19094, 0.57452, -0.013161), "hcp": (0.09722, 0.48476, -0.012442),
            "bcc": (0.03637, 0.51069, 0.013161)}


def shell(kind: str) -> np.ndarray:
    """The ideal neighbour vectors, built from geometry alone (not from the lattice generator)."""
    if kind == "fcc":
        return np.array([v for v in itertools.product((-1, 0, 1), repeat=3) if sum(map(abs, v)) == 2], float)
    if kind == "bcc":
        first = list(itertools.product((-1, 1), repeat=3))
        second = [v for v in itertools.product((-2, 0, 2), repeat=3) if sum(map(abs, v)) == 2]
        return np.array(first + second, float)
    # hcp: six in the layer, three above and three below, with the same in-plane offsets
    ang = np.deg2rad(np.arange(0, 360, 60))
    layer = np.stack([np.cos(ang), np.zeros(6), np.sin(ang)], axis=1)
    off = np.deg2rad([30, 150, 270])
    h = np.sqrt(2.0 / 3.0)
    up = np.stack([np.cos(off) / np.sqrt(3), np.full(3, h), np.sin(off) / np.sqrt(3)], axis=1)
    down = up * [1, -1, 1]
    return np.vstack([layer, up, down])


def q_of(vectors: np.ndarray, l: int) -> float:
    r = np.linalg.norm(vectors, axis=1)
    theta = np.arccos(vectors[:, 2] / r)
    phi = np.arctan2(vectors[:, 1], vectors[:, 0])
    qlm = np.array([np.mean(sph_harm_y(l, m, theta, phi)) for m in range(-l, l + 1)])
    return float(np.sqrt(4 * np.pi / (2 * l + 1) * np.sum(np.abs(qlm) ** 2)))


def perfect(kind, cells=4):
    pos, box = lattice(kind, cells, 1.0)
    return pos, touching_radius(kind, 1.0), box


@pytest.mark.parametrize("kind", ["fcc", "hcp", "bcc"])
def test_perfect_lattices_give_the_textbook_bond_order(kind):
    pos, radius, box = perfect(kind)
    bo = BondOrder().compute(pos, radius, box, periodic=True)
    assert np.all(bo.neighbor_counts == (14 if kind == "bcc" else 12))
    q4, q6, w6 = TEXTBOOK[kind]
    vec = shell(kind)
    assert q_of(vec, 4) == pytest.approx(q4, abs=2e-5) and q_of(vec, 6) == pytest.approx(q6, abs=2e-5)
    np.testing.assert_allclose(bo.q4, q_of(vec, 4), atol=2e-6)
    np.testing.assert_allclose(bo.q6, q_of(vec, 6), atol=2e-6)
    np.testing.assert_allclose(bo.w6, w6, atol=2e-6)
    np.testing.assert_allclose(bo.q6_avg, bo.q6, atol=2e-6)  # every site alike: the average changes nothing
    assert set(bo.structure_names) == {kind}
    assert bo.fraction(kind) == 1.0 and bo.fraction("ordered") == 1.0
    assert bo.cluster_sizes.tolist() == [len(pos)]  # one crystal
    ref = reference_values()[kind]
    assert ref["q6"] == pytest.approx(q_of(vec, 6), abs=2e-6)


def test_bond_order_is_rotation_invariant_in_an_open_cluster():
    """A randomly rotated FCC block with no periodic axis: the spheres with a full shell keep the
    FCC values; those on the faces have fewer neighbours."""
    pos, radius, _ = perfect("fcc", cells=5)
    pos = Rotation.random(random_state=4).apply(pos - pos.mean(axis=0)) + 10.0
    bo = BondOrder().compute(pos, radius, (30.0, 30.0, 30.0), periodic=False)
    full = bo.neighbor_counts == 12
    assert 0.3 < full.mean() < 0.9
    np.testing.assert_allclose(bo.q6[full], TEXTBOOK["fcc"][1], atol=2e-5)
    np.testing.assert_allclose(bo.w6[full], TEXTBOOK["fcc"][2], atol=2e-5)
    assert set(bo.structure_names[full]) == {"fcc"}


def test_neighbours_see_images_only_along_periodic_axes():
    pos, radius, box = perfect("fcc")
    slab = BondOrder().compute(pos, radius, box, periodic=(True, False, True))
    y = pos[:, 1]
    faces = (y == y.min()) | (y == y.max())
    assert np.all(slab.neighbor_counts[~faces] == 12)
    assert np.all(slab.neighbor_counts[faces] < 12)  # no images across y
    # unwrapped positions (shifted by whole boxes) give the same result along periodic axes
    shifted = pos + np.array([3 * box[0], 0.0, -2 * box[2]])
    again = BondOrder().compute(shifted, radius, box, periodic=(True, False, True))
    np.testing.assert_array_equal(again.neighbor_counts, slab.neighbor_counts)
    np.testing.assert_allclose(again.q6, slab.q6, atol=1e-6)


@pytest.mark.parametrize("kind,jitter", [("fcc", 0.06), ("hcp", 0.06), ("bcc", 0.02)])
def test_classification_survives_disorder(kind, jitter):
    """Every coordinate jittered by ``jitter`` d (rms): disorder lowers q6_avg far more than q4_avg,
    and the classification must not drift from FCC to HCP with it (docs/analysis.md)."""
    pos, radius, box = perfect(kind)
    rng = np.random.default_rng(1)
    bo = BondOrder().compute(pos + rng.normal(0, jitter * 2 * radius, pos.shape), radius, box, periodic=True)
    assert bo.fraction(kind) > 0.97, {k: bo.fraction(k) for k in STRUCTURES}


def test_a_poured_bed_is_disordered():
    """A real random packing (the seeded DEM pour of 144 spheres, nu about 0.59, some 8 neighbours
    each) is not mistaken for a crystal."""
    scene = small_scene()
    sim = tapdem.Simulation(scene)
    sim.pour(seed=4)
    pos, radii = sim.positions, sim.radii
    bo = BondOrder().compute(pos, radii, scene.box, periodic_axes(scene.lateral_walls))
    below = pos[:, 1] < 0.8 * np.max(pos[:, 1] + radii)
    assert np.mean(bo.neighbor_counts[below]) > 7  # dense enough that order would be possible
    assert bo.fraction("ordered", below) < 0.1
    assert np.all(bo.cluster[~bo.ordered] == -1)


def test_parameters_and_order_of_calls_are_checked():
    with pytest.raises(InputError, match="cutoff"):
        BondOrder(cutoff=1.5)
    with pytest.raises(InputError, match="solid_threshold"):
        BondOrder(solid_threshold=1.2)
    with pytest.raises(InputError, match="min_solid_bonds"):
        BondOrder(min_solid_bonds=0)
    with pytest.raises(StateError, match="compute"):
        BondOrder().q6
    pos, radius, box = perfect("fcc", 2)
    with pytest.raises(InputError, match="twice the neighbour cutoff"):
        BondOrder().compute(pos, 2 * radius, box / 2, periodic=True)
    with pytest.raises(InputError, match="positions"):
        BondOrder().compute(pos[:, :2], radius, box)
    with pytest.raises(InputError, match="lateral_walls"):
        periodic_axes("open")


def layered_bed(radius=0.01, crystal_cells=2, seed=0):
    """FCC crystal (4 layers) on the floor, disordered spheres above it, periodic 4 x 4 cells."""
    crystal, L = fcc_bed(radius, 4, crystal_cells)
    top = crystal[:, 1].max() + 2 * radius
    loose = random_packing(180, radius, (L, 0.6, L), seed=seed, height=0.25)
    loose[:, 1] = top + (loose[:, 1] - radius)
    return np.vstack([crystal, loose]), L, crystal.shape[0]


def test_profile_puts_the_crystal_at_the_floor():
    pos, L, n_crystal = layered_bed()
    bo = BondOrder().compute(pos, 0.01, (L, 0.6, L), periodic_axes("periodic"))
    assert bo.fraction("fcc", np.arange(len(pos)) < n_crystal) > 0.9
    assert bo.fraction("ordered", np.arange(len(pos)) >= n_crystal + 20) < 0.1
    centres, frac, count = bo.profile("height")
    assert count.sum() == len(pos)
    assert frac[0] > 0.9 and np.nanmean(frac[centres > 0.1]) < 0.1


@pytest.fixture(scope="module")
def crystallising_run(tmp_path_factory):
    """A run file: disordered at tap 0, an FCC crystal grown on the floor by tap 10."""
    pos, L, _ = layered_bed(seed=1)
    loose = random_packing(len(pos), 0.01, (L, 0.6, L), seed=3, height=0.55)
    scene = tapdem.Scene().replace(n_particles=len(pos), box=(L, 0.6, L))
    path = tmp_path_factory.mktemp("order") / "crystal.h5"
    synthetic_run(path, scene, np.linspace(0.6, 0.66, 10), {0: loose, 10: pos})
    return path


def test_order_per_tap_finds_ordered_regions_growing_from_the_floor(crystallising_run):
    s = order_per_tap(crystallising_run)
    assert s.taps.tolist() == [0, 10]
    assert s.ordered[0] < 0.05 and s.ordered[1] > 0.3
    assert s.floor_ordered[1] > 0.9 and s.interior_ordered[1] < s.floor_ordered[1]
    assert np.isnan(s.wall_ordered).all()  # periodic walls: no wall layer
    assert s.ordered_height[1] < 0.05  # the ordered spheres sit in the lowest few diameters
    assert s.fcc[1] > s.hcp[1] and s.largest_cluster[1] > 0.3


def test_tapdem_order_command(crystallising_run, capsys):
    from tapdem.cli import main

    assert main(["order", str(crystallising_run), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["taps"] == [0, 10]
    assert out["ordered"][1] == pytest.approx(order_per_tap(crystallising_run).ordered[1])
    assert main(["order", str(crystallising_run), "--taps", "5"]) == 2
    assert "no snapshot at tap 5" in capsys.readouterr().err


def test_module_example_runs():
    import doctest

    from tapdem.analysis import order

    assert doctest.testmod(order).failed == 0
