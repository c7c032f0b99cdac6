"""Consecutive tap cycles of the default protocol with and without sleeping spheres:

    python tools/sleep_default_taps.py [TAPS] [SLEEP_SPEED]      # defaults 8 and 0.01

From the settled bench bed (the thesis bed), TAPS cycles of ``inputs/ch4_periodic.in`` as
``tapdem run`` taps it by default (p = 20, relaxation until the bulk is at rest, tpour the bound),
once as shipped and once with ``sleep_speed = SLEEP_SPEED``, from the same start. Per tap: when
the relaxation ended, whether it reached rest, the CPU time and nu; then the medians. One thread,
about three minutes; run it from the repository root, with nothing else on the core, for its CPU
times to be comparable. docs/performance.md, "Deactivation of resting spheres", says what it
showed.
"""
import os
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import tapdem  # noqa: E402
from tapdem.studies.bench import BENCH_BED, DEFAULT_INPUT, default_protocol, settled_bed  # noqa: E402

try:
    taps = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    c = float(sys.argv[2]) if len(sys.argv) > 2 else 0.01
    if taps < 1 or not 0.0 < c < 1.0:
        raise ValueError
except ValueError:
    sys.exit(__doc__)
scene, options = default_protocol(DEFAULT_INPUT)
pos = settled_bed(BENCH_BED.replace(steps_per_collision=scene.steps_per_collision), log=lambda *a: None)
for label, s in (("as shipped", scene), (f"sleep_speed = {c:g}", scene.replace(sleep_speed=c))):
    sim = tapdem.Simulation(s, pos)
    sim.step(2000)
    cpu, relax = [], []
    print(f"{label}:")
    for k in range(taps):
        t0 = time.process_time()
        rec = sim.tap(direction=options.direction, gamma=options.gamma, relax=options.relax)
        cpu.append(time.process_time() - t0)
        relax.append(rec.relax_time)
        print(f"  tap {k + 1}: relaxed {rec.relax_time:.3f} s ({'at rest' if rec.at_rest else 'tpour reached'}), "
              f"{cpu[-1]:.1f} s CPU, nu {rec.solids_fraction:.5f}", flush=True)
    print(f"  median: relaxed {statistics.median(relax):.3f} s, {statistics.median(cpu):.1f} s CPU = "
          f"{3600 / statistics.median(cpu):.0f} taps per CPU-hour; mean {statistics.fmean(cpu):.1f} s")
    sim.close()
