#!/usr/bin/env python3
"""Usage: python tools/msd_time_step.py RUN.h5 TAPS DT1,DT2,...   (DT 0: the scene's own, Eq. 2.10)

How the thesis MSD per tap (Eq. 2.8-2.9) depends on the time step, measured on the thesis bed
(docs/reproduce/README.md, "The thesis MSD and the time step"): the spheres of the last
checkpoint of a run file (a bed at rest after its taps) are set up anew at each time step, with
their positions, velocities and spins and no contact history (a checkpoint restores only at
its own time step), settled for 0.05 s, then tapped TAPS times (the run's scene: fixed tpour, its
Gamma). Prints one JSON line per time step (dt, the MSD per tap of
each tap x 1e7 / d, nu after each tap), then each time step's MSD against the first one's and
against the ratio of the time steps, which the definition predicts for the same motion
(sum over steps of (v dt)^2 = dt x integral of v^2)."""
import json
import sys

import numpy as np

from tapdem import THESIS_RELAX, Simulation
from tapdem.runfile import open_run

path, taps, dts = sys.argv[1], int(sys.argv[2]), [float(s) for s in sys.argv[3].split(",")]
with open_run(path) as r:
    tap, arrays, meta = r.checkpoint()
    scene = r.scene
d = 2.0 * scene.radius
rows = []
at_rest = Simulation.restore(scene, arrays, meta["simulation"])
state = (at_rest.unwrapped_positions, at_rest.velocities, at_rest.angular_velocities)
for dt in dts:
    sc = scene.replace(time_step=dt) if dt else scene
    sim = Simulation(sc, *state)
    sim.step(int(round(0.05 / sc.dt)))
    recs = [sim.tap(relax=THESIS_RELAX) for _ in range(taps)]
    row = {"dt": sc.dt, "after_tap": tap, "steps": [x.steps for x in recs],
           "nu": [x.solids_fraction for x in recs],
           **{f"msd_{k}": [getattr(x, f"msd_{k}") * 1e7 / d for x in recs] for k in ("x", "y", "z")}}
    rows.append(row)
    print(json.dumps(row), flush=True)
base = rows[0]
for row in rows[1:]:
    ratio = {k: float(np.mean(row[f"msd_{k}"]) / np.mean(base[f"msd_{k}"])) for k in ("x", "y", "z")}
    print(f"dt {row['dt']:.4e} against {base['dt']:.4e} (ratio {row['dt'] / base['dt']:.4f}): MSD per tap ratio "
          + ", ".join(f"{k} {v:.4f}" for k, v in ratio.items())
          + f"; nu after the last tap {row['nu'][-1]:.4f} against {base['nu'][-1]:.4f}", flush=True)
