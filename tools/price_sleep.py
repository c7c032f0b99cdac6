#!/usr/bin/env python3
"""Usage: python tools/price_sleep.py RUN.h5 0,0.01,0.001 [SLEEP_TIME]

Price of the sleeping-sphere knob on the thesis bed (docs/performance.md, "Deactivation of resting
spheres"): one tap cycle (fixed tpour, Gamma = 3) from
one restored state, with sleep off and on at several thresholds; CPU time, nu after the tap, the
mean fraction asleep, and the thesis MSD_y of the tap."""
import json, sys, time
from tapdem import THESIS_RELAX, Simulation
from tapdem.runfile import open_run

path, speeds = sys.argv[1], [float(s) for s in sys.argv[2].split(",")]
sleep_time = float(sys.argv[3]) if len(sys.argv) > 3 else None
with open_run(path) as r:
    tap, arrays, meta = r.checkpoint()
    scene = r.scene
out = {"run": path, "after_tap": tap, "rows": []}
for c in speeds:
    over = {"sleep_speed": c}
    if c and sleep_time:
        over["sleep_time"] = sleep_time
    sc = scene.replace(**over) if c else scene
    sim = Simulation.restore(sc, arrays, meta["simulation"], allow=tuple(over))   # the knob is the point
    t0 = time.process_time()
    rec = sim.tap(relax=THESIS_RELAX)
    cpu = time.process_time() - t0
    row = {"sleep_speed": c, "sleep_time": sc.sleep_time if hasattr(sc, "sleep_time") else None,
           "cpu_seconds": cpu, "nu": rec.solids_fraction, "msd_y": rec.msd_y,
           "asleep_fraction": rec.asleep_fraction, "steps": rec.steps}
    out["rows"].append(row)
    print(json.dumps(row), flush=True)
base = out["rows"][0]
for row in out["rows"][1:]:
    print(f"sleep_speed {row['sleep_speed']}: {base['cpu_seconds'] / row['cpu_seconds']:.2f}x faster, "
          f"nu {row['nu'] - base['nu']:+.2e}, msd_y ratio {row['msd_y'] / base['msd_y']:.4f}, "
          f"asleep {row['asleep_fraction']:.3f}")
