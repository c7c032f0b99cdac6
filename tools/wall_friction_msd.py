"""Tap a kept solid-wall run further with another wall friction, for the thesis MSD per tap:

    python tools/wall_friction_msd.py RUNFILE FMUB[,FMUB...] [TAPS]        # TAPS: 6 by default

From the checkpoint of RUNFILE (say reproduce/chapter4/runs/solid_vertical_G3/seed1.h5), for each
FMUB in turn, TAPS taps of its scene with `wall_friction` (fmub) = FMUB, on the thesis protocol
(fixed tpour), each value from the same restored state (as tools/price_sleep.py does): per tap the
thesis MSD_y and MSD_x (Eq. 2.8) x 1e7 / d and nu. The run file is only read; give the file's own
value too, for the paired comparison. One thread; about 45 s per tap of the thesis bed. docs/reproduce/README.md, "The solid walls' MSD and the
wall friction", says what it showed.
"""
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from tapdem.runfile import open_run  # noqa: E402
from tapdem.simulation import THESIS_RELAX, Simulation  # noqa: E402

try:
    path, values = sys.argv[1], [float(v) for v in sys.argv[2].split(",")]
    taps = int(sys.argv[3]) if len(sys.argv) > 3 else 6
    if len(sys.argv) > 4 or min(values) < 0 or taps < 1 or not os.path.isfile(path):
        raise ValueError
except (IndexError, ValueError):
    sys.exit(__doc__)
with open_run(path) as r:
    scene = r.scene
    tap, arrays, meta = r.checkpoint()
d = 2 * scene.radius
for fmub in values:
    sim = Simulation.restore(scene.replace(wall_friction=fmub), arrays, meta["simulation"])
    sim.enable_msd(True)
    for k in range(taps):
        t0 = time.perf_counter()
        rec = sim.tap(relax=THESIS_RELAX)
        print(f"fmub {fmub:g}: tap {tap + k + 1}: MSD_y {rec.msd_y * 1e7 / d:.3f}, MSD_x {rec.msd_x * 1e7 / d:.3f}, "
              f"nu {rec.solids_fraction:.5f}, {time.perf_counter() - t0:.0f} s", flush=True)
    sim.close()
