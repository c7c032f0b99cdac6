"""Scenes and prescribed contact paths shared by the contact-law tests.

Every scene here gives the particles and the walls different values of each contact parameter
(restitution, friction, loading stiffness), and a tangential stiffness ratio other than the thesis's
0.8, so that a law which takes a particle value where a wall value belongs (or a hard-coded ratio)
fails the tests.
"""

import numpy as np

import tapdem
from tapdem import _backend

R = 0.01
KERNELS = ("reference", "fused")
C0 = np.array([0.05, 0.05, 0.05])  #: centre of the first sphere of a pair [m]

#: particle and wall values that differ from each other (docs/model.md §4, D5)
CONTACT = dict(
    restitution=0.8, wall_restitution=0.6,
    friction=0.15, wall_friction=0.35,
    normal_stiffness=2.8e5, wall_normal_stiffness=1.4e6,
    tangential_stiffness_ratio=0.7,
)


def scene(**changes) -> tapdem.Scene:
    """A small box with solid walls and no gravity, at the thesis's p = 40; `changes` override any field."""
    base = dict(CONTACT, gravity=(0.0, 0.0, 0.0), n_particles=2, box=(0.1, 0.1, 0.1), lateral_walls="solid",
                steps_per_collision=tapdem.THESIS_STEPS_PER_COLLISION)
    base.update(changes)
    return tapdem.Scene(**base)


def drive(sim: tapdem.Simulation, xs, vs, ws=None) -> tuple[np.ndarray, np.ndarray]:
    """Forces and torques (m, n, 3) of the simulation's own force evaluation along a path of
    positions xs, half-step velocities vs and spins ws (each (m, n, 3))."""
    xs = np.asarray(xs, dtype=float)
    return _backend.contact_path(xs, vs, np.zeros_like(xs) if ws is None else ws)


def pair_sim(kernel: str, sc: tapdem.Scene) -> tapdem.Simulation:
    """Two spheres of radius R along x, 0.1 mm apart, sphere 0 at C0, under the chosen pair kernel."""
    sim = tapdem.Simulation(sc, [C0, C0 + [2 * R + 1e-4, 0, 0]])
    sim._set_pair_kernel(kernel)
    return sim


def pair_path(kernel: str, sc: tapdem.Scene, overlap, slip=None, frame=(0.0, 0.0, 0.0)):
    """Two spheres of radius R along x (n = +x from sphere 0 to sphere 1) with the prescribed overlaps (m,);
    `slip` (m, 3) are the tangential slip increments of sphere 1's contact point relative to
    sphere 0's, given to sphere 1 as a velocity slip/dt; the normal velocity is the overlap's
    rate; `frame` [m/s] is a velocity added to both spheres (the law sees only their difference).
    Returns (forces, torques), (m, 2, 3) each, under the chosen pair kernel."""
    overlap = np.asarray(overlap, dtype=float)
    m = overlap.size
    sim = pair_sim(kernel, sc)
    dt = sim.dt
    xs = np.zeros((m, 2, 3))
    xs[:, :] = C0
    xs[:, 1, 0] += 2 * R - overlap
    vs = np.zeros((m, 2, 3))
    vs[:, 1, 0] = -np.diff(overlap, prepend=0.0) / dt
    if slip is not None:
        vs[:, 1] += np.asarray(slip, dtype=float) / dt
    vs += np.asarray(frame, dtype=float)
    return drive(sim, xs, vs)
