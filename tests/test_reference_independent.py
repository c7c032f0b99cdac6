"""A reference whose numbers come from outside tapdem: four frictionless spheres in a box with
solid walls, stepped by tapdem and by tests/reference/independent_dem.py (numpy, written from
docs/model.md), compared every 0.01 s for 0.15 s.

The trajectory has a drop onto the floor and its bounces, impacts on each of the four lateral
walls, and an oblique collision of two spheres in flight (the test checks that the reference
went through all of them); the wall restitution and stiffness differ from the particle ones, so
a swap of either fails. It guards the normal law with its history, the floor and the four lateral
walls, gravity and the velocity-Verlet step (docs/outputs.md, "Reference runs").

Tolerance: 1e-9 m on positions and 1e-6 m/s on velocities. The two codes add the same forces in
another order and round differently (k2 (delta - delta_0) against k1 (delta - ...)/(1 - ...)),
which leaves them 1.4e-17 m and 2.2e-16 m/s apart after 0.15 s (measured, gfortran -O3
-march=x86-64-v3); a restitution off by 1 % moves a bouncing sphere by about 1e-4 m within a
bounce, a v(-1/2) without its half step moves every sphere by about 5e-6 m.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import tapdem

sys.path.insert(0, str(Path(__file__).resolve().parent / "reference"))
from independent_dem import FewSpheres  # noqa: E402

SCENE = tapdem.Scene().replace(n_particles=4, box=(0.12, 0.4, 0.12), lateral_walls="solid", friction=0.0,
                               wall_friction=0.0, restitution=0.9, wall_restitution=0.7,
                               normal_stiffness=2.8e5, wall_normal_stiffness=2.8e6)
R = SCENE.radius
START = np.array([
    [0.030, 0.030, 0.030],     # dropped from 2 R above the floor
    [0.040, 0.060, 0.090],     # thrown at the wall x = 0, then falls to the floor
    [0.080, 0.150, 0.060],     # these two meet obliquely in flight (impact parameter 0.3 d)
    [0.105, 0.150, 0.066],
])
VELOCITY = np.array([
    [0.0, 0.0, -0.5],          # and drifting onto the wall z = 0
    [-1.0, 0.0, 0.5],          # and onto z = Lz
    [0.5, 0.0, 0.0],
    [-0.5, 0.0, 0.0],
])
SAMPLES, EVERY = 15, 0.01      # compare every 0.01 s, 0.15 s in all
POS_TOL, VEL_TOL = 1e-9, 1e-6


def independent() -> FewSpheres:
    s = SCENE
    dt = tapdem.Simulation(s, START, velocities=VELOCITY).dt
    return FewSpheres(START, VELOCITY, np.full(4, R), box=s.box, density=s.density, gravity=s.gravity,
                      k1=s.normal_stiffness, e=s.restitution, k1_wall=s.wall_normal_stiffness,
                      e_wall=s.wall_restitution, dt=dt)


def test_tapdem_follows_the_independent_trajectory():
    ref = independent()
    sim = tapdem.Simulation(SCENE, START, velocities=VELOCITY)
    steps = int(round(EVERY / sim.dt))
    for k in range(SAMPLES):
        sim.step(steps)
        ref.run(steps)
        where = f"t = {(k + 1) * steps * sim.dt:.3f} s"
        np.testing.assert_allclose(sim.positions, ref.positions, rtol=0, atol=POS_TOL, err_msg=where)
        np.testing.assert_allclose(sim.velocities, ref.velocities, rtol=0, atol=VEL_TOL, err_msg=where)
    events = ref.touched
    # every boundary (floor, x = 0, x = Lx, z = 0, z = Lz) and the pair were hit
    assert {w for kind, _, w in events if kind == "wall"} == {0, 1, 2, 3, 4}, events
    assert ("pair", 2, 3) in events, events


def test_the_independent_code_bounces_with_the_restitution_it_was_given():
    """The reference itself against the closed form of a frictionless impact (model.md sec. 2):
    the sphere dropped from 2 R hits the floor at sqrt(2 g h) and leaves it at e_wall times that,
    to the accuracy of a time step of 1/19 of the contact."""
    ref = independent()
    v_in = np.sqrt(2 * 9.81 * (START[0, 1] - R))
    speeds = []
    for _ in range(int(0.08 / ref.dt)):
        ref.run(1)
        speeds.append(ref.v_half[0][1])
    speeds = np.array(speeds)
    assert -speeds.min() == pytest.approx(v_in, rel=1e-3)
    assert speeds.max() == pytest.approx(SCENE.wall_restitution * v_in, rel=0.02)
