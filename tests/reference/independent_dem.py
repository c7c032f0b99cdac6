"""A DEM of a few frictionless spheres, written for tests/test_reference_independent.py from the
equations of docs/model.md alone (no tapdem code is imported or copied):

- the Walton-Braun normal law with its history (model.md sec. 2): loading on k1, unloading and
  reloading on k2 = k1/e^2 through delta_0 = delta_max (1 - k1/k2), the record erased at
  separation (delta <= 0);
- the floor y = 0 and the solid lateral walls x = 0, x = Lx, z = 0, z = Lz with their own k1 and e
  and the reduced mass m* = m (model.md sec. 4);
- gravity and the velocity-Verlet step of docs/architecture.md: v(n+1/2) = v(n-1/2) + (F(n)/m + g)
  dt, x(n+1) = x(n) + v(n+1/2) dt, F(n+1) at x(n+1); v(-1/2) = v(0) - (F(0)/m + g) dt/2.

Every pair and every wall is tested at every step (no neighbour list), in plain Python floats
(for four spheres faster than numpy's per-call overhead).
"""

from __future__ import annotations

import math

import numpy as np


def walton_braun(delta, dmax, k1, e):
    """Normal force magnitude and the new delta_max of a contact of overlap delta > 0."""
    k2 = k1 / e**2
    if delta >= dmax:
        return k1 * delta, delta
    return max(0.0, k2 * (delta - dmax * (1.0 - k1 / k2))), dmax


class FewSpheres:
    """Spheres of radii ``radii`` [m] in a box with a floor and solid lateral walls."""

    #: the floor and the walls: (axis, plane at 0 or at the box length, the direction off the plane)
    WALLS = ((1, False, 1.0), (0, False, 1.0), (0, True, -1.0), (2, False, 1.0), (2, True, -1.0))

    def __init__(self, positions, velocities, radii, *, box, density, gravity, k1, e, k1_wall, e_wall, dt):
        self.x = [list(map(float, p)) for p in positions]
        self.r = [float(r) for r in radii]
        self.m = [density * 4.0 / 3.0 * math.pi * r**3 for r in self.r]
        self.box, self.g, self.dt = [float(b) for b in box], [float(g) for g in gravity], float(dt)
        self.k1, self.e, self.k1_wall, self.e_wall = k1, e, k1_wall, e_wall
        n = len(self.r)
        self.pair_dmax = {}                         # (i, j), i < j -> delta_max, while in contact
        self.wall_dmax = {}                         # (i, wall) -> delta_max
        self.touched = set()                        # every contact made so far: ("pair", i, j), ("wall", i, k)
        self.f = self.forces()
        self.v_half = [[float(v[k]) - (self.f[i][k] / self.m[i] + self.g[k]) * 0.5 * self.dt for k in range(3)]
                       for i, v in enumerate(velocities)]
        assert len(self.v_half) == n

    def forces(self) -> list:
        n = len(self.r)
        f = [[0.0, 0.0, 0.0] for _ in range(n)]
        for i in range(n):
            for j in range(i + 1, n):
                d = [self.x[j][k] - self.x[i][k] for k in range(3)]          # from i to j
                dist = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
                delta = self.r[i] + self.r[j] - dist
                if delta <= 0:
                    self.pair_dmax.pop((i, j), None)                          # separated: history erased
                    continue
                fn, self.pair_dmax[i, j] = walton_braun(delta, self.pair_dmax.get((i, j), 0.0), self.k1, self.e)
                self.touched.add(("pair", i, j))
                for k in range(3):
                    f[j][k] += fn * d[k] / dist
                    f[i][k] -= fn * d[k] / dist
            for w, (axis, far, off) in enumerate(self.WALLS):
                gap = self.box[axis] - self.x[i][axis] if far else self.x[i][axis]
                delta = self.r[i] - gap
                if delta <= 0:
                    self.wall_dmax.pop((i, w), None)
                    continue
                fn, self.wall_dmax[i, w] = walton_braun(delta, self.wall_dmax.get((i, w), 0.0),
                                                        self.k1_wall, self.e_wall)
                self.touched.add(("wall", i, w))
                f[i][axis] += off * fn
        return f

    def run(self, steps: int) -> None:
        n, dt, g = len(self.r), self.dt, self.g
        for _ in range(steps):
            for i in range(n):
                for k in range(3):
                    self.v_half[i][k] += (self.f[i][k] / self.m[i] + g[k]) * dt
                    self.x[i][k] += self.v_half[i][k] * dt
            self.f = self.forces()

    @property
    def positions(self) -> np.ndarray:
        return np.array(self.x)

    @property
    def velocities(self) -> np.ndarray:
        """Full-step velocities v(n) = v(n-1/2) + (F(n)/m + g) dt/2 [m/s]."""
        return np.array([[self.v_half[i][k] + (self.f[i][k] / self.m[i] + self.g[k]) * 0.5 * self.dt
                          for k in range(3)] for i in range(len(self.r))])
