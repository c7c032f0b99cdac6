"""Step the settled bench bed (tapdem bench's, 3456 spheres) on one thread, for a profiler:

    perf record -F 999 -o perf.rest python tools/step_bench_bed.py rest 20000   # 20000 steps at rest
    perf record -F 999 -o perf.tap  python tools/step_bench_bed.py tap 3        # 3 taps, each + 0.1 s of fall
    perf report -i perf.rest --no-children --sort symbol

docs/performance-history.md ("Threads: one realization on several cores (OpenMP)" and "Where the
time of a contact goes") gives the shares of a step that this measured.
"""
import os
import sys

os.environ["OMP_NUM_THREADS"] = "1"

from tapdem.studies.bench import BENCH_BED, settled_bed  # noqa: E402
from tapdem.simulation import Simulation  # noqa: E402

if len(sys.argv) != 3 or sys.argv[1] not in ("rest", "tap"):
    sys.exit(__doc__)
scene = BENCH_BED   # the bench bed: the thesis bed at the thesis's p = 40
sim = Simulation(scene, settled_bed(scene, log=lambda *a, **k: None), threads=1)
sim.step(3000)  # warm-up, as tapdem bench's
if sys.argv[1] == "rest":
    sim.step(int(sys.argv[2]))
else:
    n = int(round(scene.tap_duration / sim.dt))
    for _ in range(int(sys.argv[2])):
        sim.start_tap("vertical")
        sim.step(n)
        sim.step(int(0.1 / sim.dt))
