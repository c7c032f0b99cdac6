"""Trace the relaxation after one tap of the settled bench bed with sleeping spheres on:

    python tools/sleep_rest_trace.py [SLEEP_SPEED] [P] [FOLLOW]      # defaults 0.01, 20, none

every 0.01 s after the floor stops: the spheres asleep, the kinetic energy, the spheres above the
rest speed (docs/protocol.md, "Rest": 0.05 sqrt(|g| d)) and above a fifth of it, and the fastest
sphere: its index, height, speed, R |w|, its contacts and how many of those partners sleep. With
FOLLOW (a sphere's index) it then prints that sphere every 0.001 s from 0.30 s to 0.40 s after the
floor stopped, with its energy per unit mass g y + v^2/2 + I w^2/(2 m), which stays constant while
it rolls without slipping and without loss. One thread; one to two minutes. docs/performance.md,
"Deactivation of resting spheres", says what it showed.
"""
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import tapdem  # noqa: E402
from tapdem.studies.bench import BENCH_BED, settled_bed  # noqa: E402

try:
    c = float(sys.argv[1]) if len(sys.argv) > 1 else 0.01
    p = int(sys.argv[2]) if len(sys.argv) > 2 else 20
    follow = int(sys.argv[3]) if len(sys.argv) > 3 else None
    if len(sys.argv) > 4 or (follow is not None and not 0 <= follow < BENCH_BED.total_particles):
        raise ValueError
except ValueError:
    sys.exit(__doc__)
base = BENCH_BED.replace(steps_per_collision=p)
scene = base.replace(sleep_speed=c)
sim = tapdem.Simulation(scene, settled_bed(base, log=lambda *a: None))
sim.step(2000)
check = int(round(0.01 / sim.dt))
sim.start_tap("vertical")
sim.step(int(round(scene.tap_duration / sim.dt)))
v_rest = 0.05 * np.sqrt(scene.g * 2 * scene.radius)
g = scene.g


def partners(i):
    """Spheres touching sphere i (x and z periodic), and how many of them sleep (v = w = 0)."""
    d = sim.positions - sim.positions[i]
    for k in (0, 2):
        d[:, k] -= scene.box[k] * np.round(d[:, k] / scene.box[k])
    r = sim.radii
    touch = np.flatnonzero(np.linalg.norm(d, axis=1) < r + r[i])
    touch = touch[touch != i]
    still = ~(np.any(sim.velocities[touch] != 0, axis=1) | np.any(sim.angular_velocities[touch] != 0, axis=1))
    return len(touch), int(still.sum())


def line(t, i):
    v, w, r = sim.velocities[i], sim.angular_velocities[i], sim.radii[i]
    e = g * sim.positions[i, 1] + 0.5 * v @ v + 0.2 * r * r * (w @ w)  # I / m = 2 r^2 / 5
    nc, asleep = partners(i)
    return (f"t - t_stop = {t:.3f} s: sphere {i} at y = {sim.positions[i, 1] * 1e3:.4f} mm, speed "
            f"{np.linalg.norm(v) * 1e3:.2f} mm/s, R|w| {r * np.linalg.norm(w) * 1e3:.2f} mm/s, {nc} contacts "
            f"({asleep} asleep), energy per mass {e * 1e3:.5f} mJ/kg")


steps = 0     # since the floor stopped
for k in range(50):
    sim.step(check)
    steps += check
    s = sim.scalars()
    speed = np.linalg.norm(sim.velocities, axis=1)
    i = int(np.argmax(speed))
    print(f"t - t_stop = {steps * sim.dt:.2f} s: asleep {int(s['sleeping'])}, KE {s['kinetic_energy']:.3e} J, "
          f"above the rest speed {(speed > v_rest).sum()}, above a fifth of it {(speed > 0.2 * v_rest).sum()}; "
          f"fastest: " + line(steps * sim.dt, i).split(": ", 1)[1], flush=True)
    if follow is not None and k == 29:
        break
if follow is not None:
    sub = max(1, int(round(0.001 / sim.dt)))
    for k in range(100):
        sim.step(sub)
        steps += sub
        print(line(steps * sim.dt, follow), flush=True)
sim.close()
