"""Tap a kept run further with one scene parameter changed, for the thesis MSD per tap:

    python tools/scene_msd.py RUNFILE FIELD VALUE[,VALUE...] [TAPS]        # TAPS: 6 by default

From the checkpoint of RUNFILE (say reproduce/chapter4/runs/solid_vertical_G3/seed1.h5), for each
VALUE in turn, TAPS taps of its scene with the scene field FIELD (a real parameter of
`tapdem.scene.Scene`, say wall_friction, friction or tangential_stiffness_ratio) set to VALUE, on
the thesis protocol (fixed tpour), each value from the same restored state (as tools/price_sleep.py
does): per tap the thesis MSD_x, MSD_y and MSD_z (Eq. 2.8) x 1e7 / d and nu. The run file is only
read; give the file's own value too, for the paired comparison. One thread; about 45 s per tap of
the thesis bed. docs/reproduce/README.md, "The solid walls' MSD and the wall friction" and "The
lateral MSD and the friction with moving walls", says what it showed.
"""
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from tapdem.errors import InputError  # noqa: E402
from tapdem.runfile import open_run  # noqa: E402
from tapdem.simulation import THESIS_RELAX, Simulation  # noqa: E402

try:
    path, field, values = sys.argv[1], sys.argv[2], [float(v) for v in sys.argv[3].split(",")]
    taps = int(sys.argv[4]) if len(sys.argv) > 4 else 6
    if len(sys.argv) > 5 or taps < 1 or not os.path.isfile(path):
        raise ValueError
except (IndexError, ValueError):
    sys.exit(__doc__)
with open_run(path) as r:
    scene = r.scene
    tap, arrays, meta = r.checkpoint()
if not isinstance(getattr(scene, field, None), float):
    sys.exit(f"scene_msd: FIELD {field!r} is not a real parameter of the scene (say wall_friction, friction)")
d = 2 * scene.radius
print(f"{path}: tap {tap}, {field} = {getattr(scene, field):g} in the file", flush=True)
for value in values:
    try:
        changed = scene.replace(**{field: value})
    except InputError as e:
        sys.exit(f"scene_msd: {field} = {value:g}: {e}")
    sim = Simulation.restore(changed, arrays, meta["simulation"], allow=(field,))   # the change is the point
    sim.enable_msd(True)
    for k in range(taps):
        t0 = time.perf_counter()
        rec = sim.tap(relax=THESIS_RELAX)
        print(f"{field} {value:g}: tap {tap + k + 1}: MSD_x {rec.msd_x * 1e7 / d:.3f}, "
              f"MSD_y {rec.msd_y * 1e7 / d:.3f}, MSD_z {rec.msd_z * 1e7 / d:.3f}, "
              f"nu {rec.solids_fraction:.5f}, {time.perf_counter() - t0:.0f} s", flush=True)
    sim.close()
