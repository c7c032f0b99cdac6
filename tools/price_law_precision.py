#!/usr/bin/env python3
"""Usage: python tools/price_law_precision.py REPEATS double|single

Speed of the single-precision pair laws (docs/performance-history.md, "Mixed precision for the
pair laws"; docs/model.md sec. 10.2) on the bench bed, as `tapdem bench --no-cycle` times it: the settled
3456-sphere thesis bed (settled in double, from the bench's cache), 3000 warm-up steps, then
REPEATS runs of 2000 steps at rest and REPEATS half-sine taps (each followed by 0.1 s untimed),
with the scene's law_precision set to the second argument. Prints one JSON object: the
particle-steps per second of every run, by wall time and by process CPU time. Run it for both
precisions in turn (interleaved) and compare medians."""
import json
import sys
import time

from tapdem.studies.bench import BENCH_BED, settled_bed
from tapdem.simulation import Simulation

repeats, precision = int(sys.argv[1]), sys.argv[2]
pos = settled_bed(BENCH_BED, log=lambda *a: None)   # the same bed (p = 40) for both precisions
scene = BENCH_BED.replace(law_precision=precision)
n = len(pos)
sim = Simulation(scene, pos, threads=1)
sim.step(3000)
out = {"law_precision": precision, "rest_wall": [], "rest_cpu": [], "tap_wall": [], "tap_cpu": []}


def timed(kind, steps):
    t0, c0 = time.perf_counter(), time.process_time()
    sim.step(steps)
    out[f"{kind}_wall"].append(n * steps / (time.perf_counter() - t0))
    out[f"{kind}_cpu"].append(n * steps / (time.process_time() - c0))


for _ in range(repeats):
    timed("rest", 2000)
tap_steps = int(round(scene.tap_duration / sim.dt))
for _ in range(repeats):
    sim.start_tap("vertical")
    timed("tap", tap_steps)
    sim.step(int(0.1 / sim.dt))
print(json.dumps(out))
