"""A rough floor of fixed spheres (docs/model.md §4.2): a square or triangular lattice of spheres
of radius r_f resting on the floor plane, moving with the floor, met with the floor's contact law
(skn1b, elastb, floor_friction, ratk*skn1b, m* = m); one curved wall per colour of the lattice.

Analytic answers: a sphere in the hollow of four (square) or three (triangular) touching fixed
spheres of its own size rests at the height R + sqrt((R + r_f)^2 - rho^2) - m g / (2 k_b) above
the plane (rho the horizontal distance to each site; the sag is m g/(2 k_b) on both lattices), with
a contact force m g straight up and no contact with the plane; a normal impact on the top of a
fixed sphere is a normal impact on the flat floor (the same speed out, the same steps in contact);
a sliding impact there loses floor_friction (1 + e_b) v_n; across a periodic edge the hollow is the
same; the fixed spheres move with the floor in a tap; a checkpoint restores the rough floor's
contact histories bit for bit, and one without them (written before they existed) restores a
box scene as before.
"""

import math

import numpy as np
import pytest

import tapdem
from contact_scenes import R, scene
from tapdem import _backend
from tapdem.errors import InputError

G = 9.81
L = 0.1


def rough(lattice="square", **changes):
    base = {"n_particles": 1, "floor_lattice": lattice, "floor_sphere_radius": R, "gravity": (0.0, -G, 0.0)}
    base.update(changes)
    return scene(**base)


def sites(sc):
    """The lattice at rest by the rule of docs/model.md §4.2 (solid walls: as many sites as fit,
    centred in the box; periodic: x0 = a/2, z0 = h/2): (a, h, x0, z0, nx, nz, row offset)."""
    a = sc.floor_sphere_pitch or 2 * sc.floor_sphere_radius
    tri = sc.floor_lattice == "triangular"
    h = a * math.sqrt(3) / 2 if tri else a
    off = a / 2 if tri else 0.0
    if sc.lateral_walls == "periodic":
        return a, h, a / 2, h / 2, round(sc.box[0] / a), round(sc.box[2] / h), off
    rf = sc.floor_sphere_radius
    nx = int((sc.box[0] - 2 * rf - off) / a + 1e-9) + 1
    nz = int((sc.box[2] - 2 * rf) / h + 1e-9) + 1
    return a, h, (sc.box[0] - (nx - 1) * a - off) / 2, (sc.box[2] - (nz - 1) * h) / 2, nx, nz, off


def site(sc, i, j):
    a, h, x0, z0, _, _, off = sites(sc)
    return np.array([x0 + (off if j % 2 else 0.0) + i * a, sc.floor_sphere_radius, z0 + j * h])


# ------------------------------------------------------------------------------------ validation

def test_the_rough_floor_is_validated_by_name():
    """Each bad rough-floor input fails naming its parameter and what is allowed.

    Seen to catch: the colour rule dropped (a pitch below r_f + r_max, where a sphere touches two
    sites of one colour and their contact histories mix), and the periodic commensurability check
    dropped (a lattice that does not repeat with the box: a seam of overlapping fixed spheres)."""
    with pytest.raises(InputError, match=r"floor_sphere_radius \(rfloor\) with a floor lattice: must be > 0"):
        scene(floor_lattice="square")
    with pytest.raises(InputError, match=r"floor_sphere_pitch \(pfloor\): must be >= 2\*floor_sphere_radius"):
        rough(floor_sphere_pitch=1.5 * R)
    with pytest.raises(InputError, match=r"must be >= floor_sphere_radius \+ the largest sphere radius"):
        rough(floor_sphere_radius=0.5 * R, floor_sphere_pitch=1.2 * R)
    with pytest.raises(InputError, match=r"with periodic walls: xcell must be a whole multiple of 2\*pitch"):
        rough(lateral_walls="periodic", box=(0.1, 0.1, 0.12))
    with pytest.raises(InputError, match=r"with periodic walls: zcell must be a whole multiple of 4 rows"):
        rough("triangular", lateral_walls="periodic", box=(0.12, 0.1, 0.12))
    with pytest.raises(InputError, match=r"are used only with a floor lattice"):
        scene(floor_sphere_radius=R)
    with pytest.raises(InputError, match=r"floor_lattice \(floorlat\): must be one of 'none', 'square', 'triangular'"):
        scene(floor_lattice="hexagonal")
    text = scene().to_namelist_text()
    assert "floorlat" not in text and "rfloor" not in text, "a scene without a rough floor reads as before"
    sc = tapdem.Scene.from_namelist_text(text + "&var floorlat = 'triangular' /\n&var rfloor = 0.01 /\n")
    assert sc.floor_lattice == "triangular" and sc.floor_sphere_radius == 0.01
    with pytest.raises(InputError, match=r"positions: particle 0 overlaps a fixed sphere of the rough floor"):
        tapdem.Simulation(rough(), [site(rough(), 2, 2) + [0.0, R, 0.0]])


# ------------------------------------------------------------------------------------ statics

def _hollow(sc, corners):
    """Resting centre in the hollow of the given sites (equal spheres R on r_f, all touching)."""
    s = np.array([site(sc, i, j) for i, j in corners])
    c = s.mean(axis=0)
    rho = np.linalg.norm(s[0] - c)
    k = len(corners)
    up = math.sqrt((R + sc.floor_sphere_radius) ** 2 - rho**2)
    cos = up / (R + sc.floor_sphere_radius)
    sag = sc.mass() * G / (k * cos * sc.wall_normal_stiffness) / cos
    return c + [0.0, up - sag, 0.0], sag, k


@pytest.mark.parametrize("lattice, corners, extra", [
    ("square", [(1, 1), (2, 1), (1, 2), (2, 2)], {}),
    ("triangular", [(1, 0), (2, 0), (1, 1)], {}),
    ("square", [(-1, -1), (0, -1), (-1, 0), (0, 0)], {"lateral_walls": "periodic", "box": (0.12, 0.1, 0.12)}),
])
def test_a_sphere_rests_in_a_hollow_of_the_rough_floor(lattice, corners, extra):
    """Gravity -y: a sphere started at the analytic rest point of a hollow (the sag m g/(2 k_b) on
    both lattices) stays there within 1e-3 of the sag over 3000 steps, the contact force m g up,
    touching every site of the hollow and not the plane. The third case is the hollow across the
    periodic corner (x = z = 0), made of the images of four sites.

    Seen to catch: the gap without r_f, the nearest site rounded with the wrong colour offset (a
    hollow misses a sphere: it sinks), the triangular rows without their half-pitch offset, the
    periodic images not reached (the corner's hollow is empty), and the fixed spheres taken as
    frictionless walls in a slot of the lateral walls (they are not active with periodic walls)."""
    sc = rough(lattice, **extra)
    pos, sag, k = _hollow(sc, corners)
    pos = np.where(pos < 0, pos + np.array(sc.box), pos) if extra else pos
    sim = tapdem.Simulation(sc, [pos])
    sim.step(3000)
    np.testing.assert_allclose(sim.positions[0], pos, rtol=0, atol=1e-3 * sag)
    np.testing.assert_allclose(sim.forces[0], [0.0, sc.mass() * G, 0.0], rtol=0, atol=1e-6 * sc.mass() * G)
    assert sim.scalars()["wall_contacts"] == k
    assert pos[1] - R > 0.3 * R, "the plane is out of reach"


# ------------------------------------------------------------------------------------ impacts

def _impact(sc, x0, v0, steps):
    sim = tapdem.Simulation(sc, [x0], [v0])
    touching = 0
    for _ in range(steps):
        sim.step(1)
        touching += bool(np.any(sim.forces[0] != 0))
    v, w = sim.velocities[0].copy(), sim.angular_velocities[0].copy()
    sim.close()
    return v, w, touching


def test_a_normal_impact_on_a_fixed_sphere_is_a_normal_impact_on_the_floor():
    """No gravity: a sphere falling at v_n on the top of a fixed sphere leaves at the speed, after
    the steps in contact, of one falling on the flat floor (relative 1e-9): the floor's law, e_b.

    Seen to catch: the fixed spheres under the particles' law (k1, e) or with the reduced mass of
    two equal spheres (m/2), and the normal from the site to the sphere (a pull, not a push)."""
    v_n = 0.1
    flat = scene(n_particles=1)
    tc = 0.5 * math.pi * (1 + flat.wall_restitution) * math.sqrt(flat.mass() / flat.wall_normal_stiffness)
    steps = int(3 * tc / flat.dt)
    eps = 0.3 * v_n * flat.dt
    v_flat, _, t_flat = _impact(flat, [L / 2, R + eps, L / 2], [0.0, -v_n, 0.0], steps)
    sc = rough(gravity=(0.0, 0.0, 0.0))
    top = site(sc, 2, 2) + [0.0, 2 * R + eps, 0.0]
    v_fix, _, t_fix = _impact(sc, top, [0.0, -v_n, 0.0], steps)
    assert v_fix[1] == pytest.approx(v_flat[1], rel=1e-9) and t_fix == t_flat
    assert v_flat[1] == pytest.approx(flat.wall_restitution * v_n, rel=5e-3)


def test_a_sliding_impact_on_a_fixed_sphere_takes_the_floor_friction():
    """A sphere striking the top of a fixed sphere at v_n with v_t = 4 v_n (gross sliding) loses
    floor_friction (1 + e_b) v_n of v_t within 1 %, floor_friction set apart from wall_friction.
    Slow (v_n = 0.02 m/s), so that the sphere slides only 0.07 mm over the fixed sphere's top while
    they touch: the normal turns by 0.2 % of a radian, and the flat floor's impulse holds.

    Seen to catch: the fixed spheres given the lateral walls' friction (wall_friction) instead of
    the floor's."""
    v_n, v_t = 0.02, 0.08
    sc = rough(gravity=(0.0, 0.0, 0.0), floor_friction=0.12)
    eps = 0.3 * v_n * sc.dt
    top = site(sc, 2, 2) + [0.0, 2 * R + eps, 0.0]
    tc = 0.5 * math.pi * (1 + sc.wall_restitution) * math.sqrt(sc.mass() / sc.wall_normal_stiffness)
    v, _, _ = _impact(sc, top, [v_t, -v_n, 0.0], int(3 * tc / sc.dt))
    assert v_t - v[0] == pytest.approx(0.12 * (1 + sc.wall_restitution) * v_n, rel=1e-2)


# ------------------------------------------------------------------------------------ taps

def test_the_fixed_spheres_move_with_the_floor():
    """A horizontal full-sine tap at Gamma = 0.4 (it starts and ends at rest, so nothing is
    knocked) with periodic walls and no friction anywhere: the sphere in a hollow is carried by the
    fixed spheres' sides, its x following the floor's within 1e-4 of the peak displacement 2A at
    every sampled step, touching all four; a sphere on the flat frictionless floor stays put.

    Seen to catch: the sites not displaced with the floor (floor_u left out of the site), which
    leaves the sphere at rest in the hollow."""
    extra = {"lateral_walls": "periodic", "box": (0.12, 0.1, 0.12), "floor_friction": 0.0, "wall_friction": 0.0,
             "tap_waveform": "full-sine"}
    sc = rough(**extra)
    pos, _, _ = _hollow(sc, [(1, 1), (2, 1), (1, 2), (2, 2)])
    sim = tapdem.Simulation(sc, [pos])
    sim.step(500)
    x0 = sim.positions[0, 0]
    sim.start_tap("horizontal", 0.4)
    peak = 2 * 0.4 * G / (2 * math.pi * sc.tap_frequency) ** 2
    worst, moved = 0.0, 0.0
    for _ in range(40):
        sim.step(int(2 * sc.tap_duration / sc.dt / 40))
        moved = max(moved, abs(sim.scalars()["floor_x"]))
        worst = max(worst, abs((sim.positions[0, 0] - x0) - sim.scalars()["floor_x"]))
        assert sim.scalars()["wall_contacts"] == 4
    assert moved > 0.9 * peak
    assert worst < 1e-4 * peak
    sim.close()
    flat_sc = scene(n_particles=1, gravity=(0.0, -G, 0.0), **extra)
    flat = tapdem.Simulation(flat_sc, [[0.05, R - flat_sc.mass() * G / flat_sc.wall_normal_stiffness, 0.05]])
    flat.start_tap("horizontal", 0.4)
    flat.step(int(sc.tap_duration / sc.dt))
    assert abs(flat.positions[0, 0] - 0.05) < 1e-6 * peak


# ------------------------------------------------------------------------------------ beds, checkpoints

def _bed(lattice):
    sc = tapdem.Scene(n_particles=40, box=(0.08, 0.4, 0.08), lateral_walls="solid", floor_lattice=lattice,
                      floor_sphere_radius=0.008, floor_sphere_pitch=0.018)
    sim = tapdem.Simulation.on_lattice(sc, seed=3)
    sim.pour(seed=3)
    return sc, sim


@pytest.mark.parametrize("lattice", ["square", "triangular"])
def test_a_bed_on_the_rough_floor_checkpoints_and_continues_bit_for_bit(lattice):
    """A poured bed on each lattice and a tap; a checkpoint taken at rest restores under the same
    scene and continues through part of a tap bit for bit against the run that never stopped; its rough-floor lists are
    not empty; no sphere goes below the fixed layer's top minus a sphere radius; the neighbour
    audit finds no missed contact.

    Seen to catch: the rough floor's histories left out of the checkpoint (the continuation
    differs in the last bits at the next contact), and the pour column started on the plane
    (spheres placed inside the fixed layer)."""
    sc, sim = _bed(lattice)
    top = 2 * sc.floor_sphere_radius   # the fixed layer's top: no centre below it (the hollows hold them higher)
    assert sim.positions[:, 1].min() > top
    sim.tap()
    missed, contacts = sim.check_neighbour_table()
    assert missed == 0 and contacts > 0
    arrays, meta = sim.checkpoint()        # at rest: the spheres on the fixed ones hold histories
    assert int(np.asarray(arrays["core/floor_wall_scalars"])[8:].sum()) > 0, "spheres near the rough floor"
    assert np.abs(np.asarray(arrays["core/floor_wall_history"])[0]).max() > 0, "overlaps in the histories"
    sim.start_tap("vertical", 3.0)
    sim.step(2300)
    assert sim.check_neighbour_table()[0] == 0
    x_end, v_end = sim.positions.copy(), sim.velocities.copy()   # (one simulation per process)
    assert x_end[:, 1].min() > top
    twin = tapdem.Simulation.restore(sc, arrays, meta)
    twin.start_tap("vertical", 3.0)
    twin.step(2300)
    np.testing.assert_array_equal(twin.positions, x_end)
    np.testing.assert_array_equal(twin.velocities, v_end)


def test_a_checkpoint_without_rough_floor_arrays_restores_a_box_scene():
    """A box scene's checkpoint without the rough floor's arrays (as every checkpoint written
    before they existed, the kept ensembles' among them) restores and continues bit for bit.

    Seen to catch: the floor arrays made obligatory (the kept runs refused), and the box walls'
    lists read from the floor slots."""
    sc = tapdem.Scene(n_particles=30, box=(0.08, 0.4, 0.08), lateral_walls="solid")
    sim = tapdem.Simulation.on_lattice(sc, seed=2)
    sim.step(3000)
    arrays, meta = sim.checkpoint()
    old = {k: v for k, v in arrays.items() if not k.startswith("core/floor_wall")}
    sim.step(1000)
    x_end = sim.positions.copy()
    twin = tapdem.Simulation.restore(sc, old, meta)
    twin.step(1000)
    np.testing.assert_array_equal(twin.positions, x_end)
    core = {k[5:]: v for k, v in arrays.items() if k.startswith("core/")}
    with pytest.raises(InputError, match=r"floor_wall_list must have shape \(30, 8\)"):
        _backend.checkpoint_set(sc._token, {**core, "floor_wall_list": np.zeros((3, 8), dtype=np.int32)})


def test_the_bulk_region_starts_at_the_top_of_the_fixed_layer():
    """Three touching cubic layers of spheres (radius R) stacked on the sites of a touching square
    floor lattice (r_f = R), periodic, no gravity: the fill height above the layer's top is 6R and
    the region of D9 its lowest 0.8, so nu = [2 (4/3) pi R^3 + pi (0.8R)^2 (3R - 0.8R)/3] /
    (4 R^2 4.8 R), from the core (tapdem-sim's measure) and from tapdem.analysis.bulk_packing with
    floor = Scene.floor_base alike.

    Seen to catch: the region taken from the floor plane (the fixed layer's voids counted into the
    bed: nu over 0 .. 6.4R instead)."""
    sc = rough(lateral_walls="periodic", box=(0.12, 0.1, 0.12), gravity=(0.0, 0.0, 0.0), n_particles=108)
    a, h, x0, z0, nx, nz, _ = sites(sc)
    pos = [[x0 + i * a, (3 + 2 * k) * R, z0 + j * a] for k in range(3) for j in range(nz) for i in range(nx)]
    sim = tapdem.Simulation(sc, pos)
    expect = (2 * 4 / 3 * math.pi * R**3 + math.pi * (0.8 * R) ** 2 * (3 * R - 0.8 * R) / 3) / (4 * R**2 * 4.8 * R)
    nu, height = _backend.bulk_solids_fraction(0.8)
    assert sc.floor_base == 2 * R
    assert height == pytest.approx(6 * R, rel=1e-12)
    assert nu == pytest.approx(expect, rel=1e-12)
    bp = tapdem.analysis.bulk_packing(sim.positions, sim.radii, sc.box, floor=sc.floor_base)
    assert bp.solids_fraction == pytest.approx(expect, rel=1e-12)


def test_a_lattice_start_stands_on_the_fixed_layer_and_a_box_too_low_for_it_is_named():
    """The lattice start's first layer sits on the fixed spheres' tops (2 r_f above the plane), not in
    them; a box tall enough for the layers but not for the layers on the fixed layer is refused,
    naming n_particles and the height from the floor's top (seen to fail with floor_base left out of
    either the positions or the check)."""
    a = 2.04 * R                                     # the lattice start's spacing
    n = 4 * 4 * 3                                    # 4 x 4 sites per layer in a 0.1 m box, 3 layers
    fits = rough(n_particles=n, box=(0.1, 4.0 * a, 0.1))
    sim = tapdem.Simulation.on_lattice(fits, seed=1)
    y = sim.positions[:, 1]
    assert y.min() > 2 * R + 0.5 * a - 0.01 * a and y.max() < 2 * R + 2.5 * a + 0.01 * a
    sim.close()
    tight = 3.0 * a + R                              # room for 3 layers on the plane, not on the fixed layer
    plane = tapdem.Simulation.on_lattice(scene(n_particles=n, box=(0.1, tight, 0.1)), seed=1)
    assert plane.positions[:, 1].max() < tight
    plane.close()
    with pytest.raises(InputError, match=r"n_particles: 48 spheres need 3 lattice layers, up to .* m \(from the floor's top\)"):
        tapdem.Simulation.on_lattice(rough(n_particles=n, box=(0.1, tight, 0.1)), seed=1)
