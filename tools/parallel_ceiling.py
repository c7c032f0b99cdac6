"""The machine's own ceiling for two threads: one single-threaded tapdem process stepping the
settled bench bed at rest, alone and then with a second identical process beside it.

If the two cores were independent, each of the two processes would keep the lone process's rate
(2.0x the work per second in all). Whatever the pair loses (shared physical cores under the
hypervisor, shared caches, memory bandwidth) bounds what any threading of one realization can gain
on this machine, since two processes share nothing but the hardware. docs/performance.md, "Threads".

    python tools/parallel_ceiling.py [--steps 4000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import time


def _rate(steps: int, start, out) -> None:
    import os

    os.environ["OMP_NUM_THREADS"] = "1"
    from tapdem.studies.bench import BENCH_BED, settled_bed
    from tapdem.simulation import Simulation

    scene = BENCH_BED   # the bench bed, p = 40
    pos = settled_bed(scene, log=lambda *a, **k: None)
    sim = Simulation(scene, pos, threads=1)
    sim.step(3000)  # warm-up, as tapdem bench's
    start.wait()
    t0 = time.perf_counter()
    sim.step(steps)
    out.put(len(pos) * steps / (time.perf_counter() - t0))
    sim.close()


def measure(k: int, steps: int) -> list[float]:
    """The at-rest rates of k identical single-threaded processes started together."""
    ctx = mp.get_context("spawn")
    start, out = ctx.Barrier(k), ctx.Queue()
    procs = [ctx.Process(target=_rate, args=(steps, start, out)) for _ in range(k)]
    for p in procs:
        p.start()
    rates = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return rates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    alone, pair = [], []
    for _ in range(a.repeats):  # interleaved, so that a change of the machine's load hits both
        alone.append(measure(1, a.steps)[0])
        pair.append(statistics.mean(measure(2, a.steps)))
    res = {"alone": alone, "pair_each": pair, "alone_median": statistics.median(alone),
           "pair_each_median": statistics.median(pair),
           "ceiling": 2.0 * statistics.median(pair) / statistics.median(alone)}
    print(json.dumps(res))
    print(f"one process alone: {res['alone_median']:.3e} particle-steps/s; each of two together: "
          f"{res['pair_each_median']:.3e}; two processes give {res['ceiling']:.2f}x one")


if __name__ == "__main__":
    main()
