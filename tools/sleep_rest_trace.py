"""Trace the relaxation after one tap of the settled bench bed with sleeping spheres on:

    python tools/sleep_rest_trace.py [SLEEP_SPEED] [P]      # defaults 0.01 and 20

every 0.01 s after the floor stops, the spheres asleep, the kinetic energy, the fastest sphere
(its speed and height) and the spheres above the rest speed (docs/protocol.md, "Rest": 0.05
sqrt(|g| d)) and above a fifth of it. One thread; about a minute. docs/performance.md,
"Deactivation of resting spheres", says what it showed.
"""
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import tapdem  # noqa: E402
from tapdem.bench import BENCH_BED, settled_bed  # noqa: E402

try:
    c = float(sys.argv[1]) if len(sys.argv) > 1 else 0.01
    p = int(sys.argv[2]) if len(sys.argv) > 2 else 20
except ValueError:
    sys.exit(__doc__)
base = BENCH_BED.replace(steps_per_collision=p)
scene = base.replace(sleep_speed=c)
sim = tapdem.Simulation(scene, settled_bed(base, log=lambda *a: None))
sim.step(2000)
check = int(round(0.01 / sim.dt))
sim.start_tap("vertical")
sim.step(int(round(scene.tap_duration / sim.dt)))
v_rest = 0.05 * np.sqrt(9.81 * 2 * scene.radius)
for k in range(50):
    sim.step(check)
    s = sim.scalars()
    speed = np.linalg.norm(sim.velocities, axis=1)
    i = int(np.argmax(speed))
    print(f"t - t_stop = {(k + 1) * 0.01:.2f} s: asleep {int(s['sleeping'])}, KE {s['kinetic_energy']:.3e} J, "
          f"fastest {speed[i] * 1e3:.2f} mm/s at y = {sim.positions[i, 1]:.3f} m, "
          f"above the rest speed {(speed > v_rest).sum()}, above a fifth of it {(speed > 0.2 * v_rest).sum()}")
sim.close()
