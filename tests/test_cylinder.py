"""The cylindrical container (docs/model.md §4.1): a vertical tube of radius R about the box's
centre line, its wall contacts under the same law and wall parameters as the flat walls (D5), the
normal radial (from the sphere's centre to the nearest wall point), moving in a tap as the solid
flat walls do.

Analytic answers: a sphere pressed radially against the tube by a load m g rests at the static
overlap m g/skn1b with a radial force; one just touching it rests with no force; a radial impact
rebounds at elastb v_n after the contact time of a flat wall; an impact sliding along the axis
loses mu_b (1 + e_b) v_n of its tangential speed; no sphere leaves the tube over shaken taps.
"""

import math

import numpy as np
import pytest

import tapdem
from contact_scenes import R, scene
from scipy.spatial import cKDTree
from tapdem import _backend
from tapdem.analysis import bulk_packing, voronoi_cell_volumes, voronoi_solids_fraction
from tapdem.errors import InputError

L = 0.1          # box side of contact_scenes.scene [m]
RC = 0.04        # the tube's radius [m]
G = 9.81
AXIS = np.array([L / 2, 0.0, L / 2])


def tube(**changes):
    return scene(**{"n_particles": 1, "container": "cylinder", "container_radius": RC, **changes})


def radial(phi):
    """The outward radial unit vector at azimuth phi (in the x-z plane); exact on the axes."""
    return np.round(np.array([math.cos(phi), 0.0, math.sin(phi)]), 15)


def at_wall(phi, overlap, y=L / 2):
    """Centre of a sphere touching the tube at azimuth phi with the given overlap."""
    return AXIS + [0.0, y, 0.0] + (RC - R + overlap) * radial(phi)


def wall_contact_time(sc):
    return 0.5 * math.pi * (1 + sc.wall_restitution) * math.sqrt(sc.mass() / sc.wall_normal_stiffness)


# ------------------------------------------------------------------------------------ validation

def test_the_cylinder_is_validated_by_name():
    """Each bad tube input fails naming its parameter (and, for positions, the particle).

    Seen to catch: the periodic-walls refusal removed from validate_params (a periodic tube is
    accepted), and the tube's gap without the sphere's radius (R - |rho|: a sphere whose centre
    is R from the axis is accepted at set-up)."""
    with pytest.raises(InputError, match=r"container \(contain\) = 'cylinder' needs solid lateral walls.*'periodic'"):
        tube(lateral_walls="periodic")
    with pytest.raises(InputError, match=r"container_radius \(cylrad\): the cylinder must fit in the box"):
        scene(container="cylinder", container_radius=0.051)
    with pytest.raises(InputError, match=r"container_radius \(cylrad\) with container 'cylinder': must be > the largest sphere radius"):
        scene(container="cylinder")
    with pytest.raises(InputError, match=r"container_radius \(cylrad\): is used only with container"):
        scene(container_radius=0.04)
    with pytest.raises(InputError, match=r"container \(contain\): must be one of 'box', 'cylinder', got 'tube'"):
        scene(container="tube")
    text = scene().to_namelist_text()
    assert "contain" not in text and "cylrad" not in text, "a box scene's text is as before"
    with pytest.raises(InputError, match=r"container \(contain\).*'box' or 'cylinder'"):
        tapdem.Scene.from_namelist_text(text + "&var contain = 'tube' /\n")
    sc = tapdem.Scene.from_namelist_text(text + "&var contain = 'cylinder' /\n&var cylrad = 0.04 /\n")
    assert sc.container == "cylinder" and sc.container_radius == 0.04
    assert sc.cross_section == pytest.approx(math.pi * 0.04**2)
    with pytest.raises(InputError, match=r"positions: particle 0 is outside the cylinder"):
        tapdem.Simulation(tube(), [AXIS + [RC, L / 2, 0.0]])
    with pytest.raises(InputError, match=r"container_radius \(cylrad\) with container 'cylinder': must be > the largest"):
        tube(container_radius=0.999 * R)
    tube(container_radius=1.001 * R)   # a tube just wider than a sphere: a single column


# ------------------------------------------------------------------------------------ statics

@pytest.mark.parametrize("phi", [0.0, 0.7, 2.5, 4.0])
def test_a_sphere_pressed_radially_rests_at_the_static_overlap(phi):
    """Gravity m g along the outward radial u (no floor contact): the sphere rests at overlap
    m g/skn1b, the wall's force on it is -m g u (radial), and it does not move.

    Seen to catch: the normal not normalised (rho/R), the overlap's sign (the gap taken as the
    overlap), the near-wall lists built from the plane x = 0 instead of the tube (no contact),
    and the gap without the sphere's radius."""
    u = radial(phi)
    sc = tube(gravity=tuple(G * u))
    delta = sc.mass() * G / sc.wall_normal_stiffness
    sim = tapdem.Simulation(sc, [at_wall(phi, delta)])
    sim.step(500)
    np.testing.assert_allclose(sim.forces[0], -sc.mass() * G * u, rtol=0, atol=1e-9 * sc.mass() * G)
    np.testing.assert_allclose(sim.positions[0], at_wall(phi, delta), rtol=0, atol=1e-3 * delta)
    assert np.abs(sim.velocities[0]).max() < 1e-9
    assert sim.scalars()["wall_contacts"] == 1


def test_a_sphere_just_touching_the_tube_rests_with_no_force():
    """A sphere 1e-9 m from the wall, no gravity: no force, no motion over 200 steps.

    Seen to catch: the overlap's sign (the gap taken as the overlap: pushed off)."""
    sc = tube()
    pos = at_wall(1.1, -1e-9)
    sim = tapdem.Simulation(sc, [pos])
    sim.step(200)
    assert np.all(sim.forces[0] == 0) and np.all(sim.velocities[0] == 0)
    np.testing.assert_array_equal(sim.positions[0], pos)


def test_a_sphere_on_the_floor_touching_the_tube_stays():
    """Gravity -y: a sphere resting on the floor at the floor's static overlap m g/skn1b, its side
    touching the tube (gap 1e-12 m), stays where it is, the floor's force m g up and the tube's
    none, over 2000 steps.

    Seen to catch: the tube put in the floor's wall slot (CYLINDER_WALL = 1: the floor is not a
    wall any more), and the overlap's sign."""
    sc = tube(gravity=(0.0, -G, 0.0))
    delta = sc.mass() * G / sc.wall_normal_stiffness
    pos = at_wall(2.2, -1e-12, y=R - delta)
    sim = tapdem.Simulation(sc, [pos])
    sim.step(2000)
    np.testing.assert_allclose(sim.positions[0], pos, rtol=0, atol=1e-12)
    assert np.abs(sim.velocities[0]).max() < 1e-9
    np.testing.assert_allclose(sim.forces[0], [0.0, sc.mass() * G, 0.0], rtol=1e-9, atol=1e-9 * sc.mass() * G)
    assert sim.scalars()["wall_contacts"] == 1, "the floor only"


# ------------------------------------------------------------------------------------ impacts

@pytest.mark.parametrize("phi", [math.pi, 0.3, 3.9])
def test_a_radial_impact_on_the_tube_is_a_normal_impact_on_a_flat_wall(phi):
    """The same wall parameters, the same impact speed: a sphere striking the tube radially and
    one striking the flat wall x = 0 of a box normally leave at the same speed (relative 1e-9)
    after the same number of steps in contact: the curved wall's restitution is the flat wall's.

    Seen to catch: the tube's normal not normalised (rho/R instead of rho/|rho|: the force is
    scaled by |rho|/R, the contact lasts longer), the overlap's sign, the near-wall lists from
    the plane x = 0, and the gap without the sphere's radius."""
    v_n = 0.1
    sc_box = scene(n_particles=1)
    x_box = np.array([R + 0.3 * v_n * sc_box.dt, L / 2, L / 2])
    u = radial(phi)
    runs = []
    for sc, x0, n_out in ((sc_box, x_box, np.array([-1.0, 0.0, 0.0])), (tube(), at_wall(phi, -0.3 * v_n * sc_box.dt), u)):
        sim = tapdem.Simulation(sc, [x0], [v_n * n_out])
        touching = 0
        for _ in range(int(3 * wall_contact_time(sc) / sc.dt)):
            sim.step(1)
            touching += bool(np.any(sim.forces[0] != 0))
        runs.append((-(sim.velocities[0] @ n_out), touching))
        sim.close()
    (v_box, t_box), (v_tube, t_tube) = runs
    assert v_tube == pytest.approx(v_box, rel=1e-9)
    assert t_tube == t_box
    assert v_box == pytest.approx(sc_box.wall_restitution * v_n, rel=5e-3)



@pytest.mark.parametrize("phi", [0.3, 3.9])
def test_radial_impact_rebounds_at_the_wall_restitution(phi):
    """No gravity: a radial impact at v_n rebounds at elastb v_n within 5e-3 (not at the particles'
    e), the contact lasting (pi/2)(1 + e_b) sqrt(m/skn1b) within 2 dt, as on a flat wall.

    Seen to catch: the normal not normalised (rho/R), and the overlap's sign."""
    sc = tube()
    u = radial(phi)
    v_n, dt = 0.1, sc.dt
    sim = tapdem.Simulation(sc, [at_wall(phi, -0.3 * v_n * dt)], [v_n * u])
    tc = wall_contact_time(sc)
    touching = 0
    for _ in range(int(3 * tc / dt)):
        sim.step(1)
        touching += bool(np.any(sim.forces[0] != 0))
    v = sim.velocities[0]
    assert -(v @ u) == pytest.approx(sc.wall_restitution * v_n, rel=5e-3)
    assert np.linalg.norm(v - (v @ u) * u) < 1e-9 * v_n, "a radial impact stays radial"
    assert abs(touching * dt - tc) <= 2 * dt


@pytest.mark.parametrize("phi", [0.3, 3.9])
def test_sliding_impact_loses_the_friction_impulse(phi):
    """v_t = 4 v_n along the tube's axis (gross sliding throughout): dv_t = fmub (1 + e_b) v_n
    within 1 %, and the spin R c x J/I with c the outward radial.

    Seen to catch: the normal not normalised (rho/R), the overlap's sign, the near-wall lists
    from the plane x = 0, and the gap without the sphere's radius."""
    sc = tube()
    u = radial(phi)
    v_n, v_t = 0.1, 0.4
    sim = tapdem.Simulation(sc, [at_wall(phi, -0.3 * v_n * sc.dt)], [v_n * u + [0.0, v_t, 0.0]])
    sim.step(int(3 * wall_contact_time(sc) / sc.dt))
    v, w = sim.velocities[0], sim.angular_velocities[0]
    dv = sc.wall_friction * (1 + sc.wall_restitution) * v_n
    assert v_t - v[1] == pytest.approx(dv, rel=1e-2)
    assert -(v @ u) == pytest.approx(sc.wall_restitution * v_n, rel=5e-3)
    w_exp = R * np.cross(u, [0.0, -sc.mass() * dv, 0.0]) / (0.4 * sc.mass() * R**2)
    np.testing.assert_allclose(w, w_exp, rtol=0, atol=1e-2 * np.abs(w_exp).max())


@pytest.mark.parametrize("walls", ["solid-moving", "solid"])
def test_vertical_tap_moves_the_tube_as_the_flat_walls(walls):
    """In a vertical tap a 'solid-moving' tube moves up with the floor and drags a sphere pressed
    against it by fmub m g (v_y = fmub g t at 5 ms); a 'solid' tube stays still.

    At azimuth 0 (the normal exactly +x): in gross sliding at the tap's slip speed the tangential
    law's sideways loading k_t0 ds overshoots the Coulomb circle (k_t0 v dt / (mu m g) ~ 100), so
    the force's direction is unstable to a sideways perturbation, on a flat wall as on the tube;
    at a generic azimuth rounding seeds it (docs/model.md §4.1).

    Seen to catch: the tube's velocity taken as zero (not the lateral walls': a 'solid-moving'
    tube does not drag the sphere), and the normal not normalised."""
    u = radial(0.0)
    sc = tube(gravity=tuple(G * u), lateral_walls=walls)
    sim = tapdem.Simulation(sc, [at_wall(0.0, sc.mass() * G / sc.wall_normal_stiffness)])
    sim.step(200)
    sim.start_tap("vertical")
    n = round(0.005 / sim.dt)
    sim.step(n)
    if walls == "solid":
        assert abs(sim.velocities[0, 1]) < 1e-9
    else:
        assert sim.velocities[0, 1] == pytest.approx(sc.wall_friction * G * n * sim.dt, rel=2e-2)


def test_horizontal_tap_strikes_a_sphere_resting_against_the_tube():
    """A horizontal tap moves the tube along x with the floor, its velocity jumping to v_amp (D7):
    a sphere pressed against its x-low side (azimuth pi, by gravity along -x) is struck and leaves
    at (1 + e_b) v_amp after the contact time, then is decelerated by its weight (at 5 ms).

    Seen to catch: the tube's axis not displaced with the walls (the tube stays while the floor
    moves), the normal not normalised, and the overlap's sign."""
    u = radial(math.pi)
    sc = tube(gravity=tuple(G * u))
    sim = tapdem.Simulation(sc, [at_wall(math.pi, sc.mass() * G / sc.wall_normal_stiffness)])
    sim.step(200)
    sim.start_tap("horizontal")
    n = round(0.005 / sim.dt)
    sim.step(n)
    v_amp = sc.tap_velocity_amplitude
    v_x = (1 + sc.wall_restitution) * v_amp - G * (n * sim.dt - wall_contact_time(sc))
    assert sim.velocities[0, 0] == pytest.approx(v_x, abs=1e-3 * v_amp)
    assert sim.scalars()["wall_x"] > 0


def test_checkpoint_restore_in_the_tube_is_bit_identical():
    """A checkpoint taken in the middle of a tap in the tube, restored, goes on bit for bit.

    Seen to catch only gross errors so far (the tube in the floor's slot, the overlap's sign: the
    run faults); no checkpoint-specific wrong implementation was tried."""
    sc = scene(n_particles=20, gravity=(0.0, -G, 0.0), container="cylinder", container_radius=RC,
               lateral_walls="solid-moving", gamma=3.0, tap_waveform="full-sine", relaxation_time=0.02)
    sim = tapdem.Simulation.on_lattice(sc)
    sim.step(3000)
    sim.begin_tap("horizontal", relax=tapdem.THESIS_RELAX)
    sim.advance(2000)
    arrays, meta = sim.checkpoint()
    sim.advance(3000)
    x_ref = sim.positions.copy()
    sim.close()
    back = tapdem.Simulation.restore(sc, arrays, meta)
    back.advance(3000)
    np.testing.assert_array_equal(back.positions, x_ref)


# ------------------------------------------------------------------------------------ packing in a tube

def column(n, d):
    """n spheres of diameter d stacked on the tube's axis from the floor, touching (pitch d)."""
    return np.array([[L / 2, d / 2 + k * d, L / 2] for k in range(n)])


def test_a_single_column_in_a_narrow_tube_has_the_known_solids_fraction():
    """Spheres of diameter d stacked at pitch d on the axis of a tube of diameter D = 1.05 d fill
    (pi d^3/6)/(pi D^2/4 d) = (2/3)(d/D)^2 of it: the bulk fraction of D9 (the core's and
    tapdem.analysis's, over pi R^2; 5 spheres, the lowest 0.8 of H = 5 d holds 4 whole), and the
    local Voronoi fraction of every sphere but the top one (its cell is open above).

    Seen to catch: the core's bulk fraction over the box's Lx Lz, and the Voronoi cells closed by
    the mirrors' tangent planes but not cut by the tube (a 12-gon prism: 0.5908 instead of
    0.6047)."""
    d, D = 2 * R, 2.1 * R
    sc = scene(n_particles=5, container="cylinder", container_radius=D / 2, box=(L, 0.2, L))
    expected = (2.0 / 3.0) * (d / D) ** 2
    pos = column(5, d)
    sim = tapdem.Simulation(sc, pos)
    sim.step(10)
    np.testing.assert_array_equal(sim.positions, pos)     # no contact: the tube clears the column
    nu, height = _backend.bulk_solids_fraction(0.8)
    assert height == pytest.approx(5 * d, rel=1e-12)
    assert nu == pytest.approx(expected, rel=1e-12)
    bp = bulk_packing(pos, sim.radii, sc.box, area=sc.cross_section)
    assert bp.solids_fraction == pytest.approx(expected, rel=1e-12)
    local = voronoi_solids_fraction(pos, sim.radii, sc.box, periodic=(False, False, False), cylinder=sc.cylinder)
    assert np.isnan(local[-1])
    np.testing.assert_allclose(local[:-1], expected, rtol=1e-9)
    sim.close()


def test_voronoi_cells_cut_by_the_tube_match_a_monte_carlo_count():
    """A random loose packing of 70 spheres in a tube 6 d wide: every measured cell's volume (the
    Voronoi cell of the centres cut by the curved wall) agrees with the count of 1.2 million
    random points of the tube below the free surface (the top sphere's top), nearest to its centre, within 5
    standard errors, and so does their sum over the cells of the spheres within d of the wall.

    Seen to catch: the cells cut by the mirrors' tangent planes only, not by the tube (the wall
    cells too large, up to 9 standard errors)."""
    rng = np.random.default_rng(7)
    d, rc = 0.01, 0.03
    box = (0.1, 0.2, 0.1)
    c = np.array([0.05, 0.0, 0.05])
    pts = []
    while len(pts) < 70:   # random sequential addition, loose
        p = c + [rng.uniform(-rc, rc), rng.uniform(d / 2, 0.07), rng.uniform(-rc, rc)]
        if math.hypot(p[0] - c[0], p[2] - c[2]) <= rc - d / 2 and all(np.linalg.norm(p - q) >= d for q in pts):
            pts.append(p)
    pts = np.array(pts)
    top = float(np.max(pts[:, 1] + d / 2))
    vols = voronoi_cell_volumes(pts, d / 2, box, periodic=(False, False, False), cylinder=(c[0], c[2], rc), top=top)
    measured = ~np.isnan(vols)
    near_wall = np.hypot(pts[:, 0] - c[0], pts[:, 2] - c[2]) > rc - d
    assert np.sum(measured & near_wall) >= 10
    m = 1_200_000
    r = rc * np.sqrt(rng.uniform(0, 1, m))
    a = rng.uniform(0, 2 * np.pi, m)
    q = np.column_stack([c[0] + r * np.cos(a), rng.uniform(0.0, top, m), c[2] + r * np.sin(a)])
    owner = cKDTree(pts).query(q)[1]
    v_point = math.pi * rc**2 * top / m
    counts = np.bincount(owner, minlength=len(pts))
    v_mc = counts * v_point
    err = np.sqrt(counts) * v_point
    got, ref, se = vols[measured], v_mc[measured], err[measured]
    assert np.all(np.abs(got - ref) < 5 * se), np.max(np.abs(got - ref) / se)
    wall = near_wall[measured]
    assert abs(np.sum(got[wall]) / np.sum(ref[wall]) - 1) < 5 * math.sqrt(np.sum(se[wall]**2)) / np.sum(ref[wall])


def test_voronoi_in_a_tube_refuses_periodic_axes_and_a_bad_tube():
    pos = column(3, 2 * R)
    with pytest.raises(ValueError, match="cylinder: a tube has no periodic lateral axis"):
        voronoi_solids_fraction(pos, R, (L, 0.2, L), cylinder=(L / 2, L / 2, RC))
    with pytest.raises(ValueError, match=r"cylinder must be \(x_axis, z_axis, radius\) with radius > 0"):
        voronoi_solids_fraction(pos, R, (L, 0.2, L), periodic=(False, False, False), cylinder=(L / 2, L / 2))


# ------------------------------------------------------------------------------------ a shaken bed

@pytest.mark.parametrize("waveform", ["half-sine", "full-sine"])
def test_no_sphere_leaves_the_tube_over_shaken_taps(waveform):
    """A bed of 40 spheres poured in the tube (from the lattice start, both inside it), tapped vertically and horizontally (the tube moves
    in x with the floor) at Gamma 4: every sphere's centre stays inside R - r + 0.05 r of the
    tube's (moving) axis at every check, and the bed stays in the box.

    Seen to catch: every wrong tube geometry tried (the floor's slot, rho/R, the overlap's sign,
    the axis not displaced, the near-wall lists from the plane x = 0, the gap without the
    sphere's radius)."""
    sc = scene(n_particles=40, gravity=(0.0, -G, 0.0), container="cylinder", container_radius=RC,
               lateral_walls="solid-moving", gamma=4.0, tap_waveform=waveform, box=(0.1, 0.3, 0.1),
               relaxation_time=0.05)
    sim = tapdem.Simulation.on_lattice(sc)
    inside = lambda: np.max(np.hypot(sim.positions[:, 0] - L / 2, sim.positions[:, 2] - L / 2) + sim.radii)  # noqa: E731
    assert inside() <= RC, "the lattice start is inside the tube"
    assert sim.pour().at_rest
    worst = -np.inf

    def check():
        nonlocal worst
        axis_x = L / 2 + sim.scalars()["wall_x"]
        p = sim.positions
        rho = np.hypot(p[:, 0] - axis_x, p[:, 2] - L / 2)
        worst = max(worst, float(np.max(rho + sim.radii - RC)))
        assert np.all(p[:, 1] > 0.0)

    for direction in ("vertical", "horizontal", "vertical"):
        sim.begin_tap(direction, relax=tapdem.THESIS_RELAX)
        while not sim.advance(100):
            check()
        rec = sim.finish()
        assert rec.waveform == (2 if waveform == "full-sine" else 1)
    assert worst < 0.05 * R
    assert worst > -0.5 * R, "the bed did reach the wall"
