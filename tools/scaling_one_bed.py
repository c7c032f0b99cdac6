#!/usr/bin/env python3
"""Usage: python tools/scaling_one_bed.py N lattice|shuffled

One bed of ``tapdem bench --scaling`` in a fresh process (docs/performance.md, "Spatial sorting"):
the FCC bed of about N spheres, 6 layers high, compressed to about 11 contacts per sphere, in
lattice order or in a seeded random order, sorted in space; 20 steps untimed, then 20 timed (CPU
time of this process). Prints one JSON line: the spheres, the order and the ns per contact-step.
Run it with and without an environment setting (such as GLIBC_TUNABLES=glibc.malloc.hugetlb=1,
huge pages for malloc) in alternation to price that setting without the state that earlier beds
leave in one process."""
import json
import sys
import time

import numpy as np

from tapdem import Simulation
from tapdem.studies.bench import BENCH_BED
from tapdem.analysis.lattices import lattice

n_target, order = int(sys.argv[1]), sys.argv[2]
if order not in ("lattice", "shuffled"):
    sys.exit("scaling_one_bed.py: the order must be lattice or shuffled")
r = BENCH_BED.radius
a = 2.0 * r * np.sqrt(2.0) * (1.0 - 1e-4 / 2.0)          # as tapdem.studies.bench.run_scaling
side = max(2, int(round(np.sqrt(n_target / 12))))
pos, box = lattice("fcc", (side, 3, side), a, offset=(0.0, r, 0.0))
n = len(pos)
scene = BENCH_BED.replace(n_particles=n, box=(float(box[0]), 1.0, float(box[2])))
start = pos if order == "lattice" else pos[np.random.default_rng(1).permutation(n)]
sim = Simulation(scene, start, sort=True)
sim.step(20)
t0 = time.process_time()
sim.step(20)
cpu = time.process_time() - t0
sc = sim.scalars()
print(json.dumps({"particles": n, "order": order,
                  "ns_per_contact_step": cpu / 20 / (sc["particle_contacts"] + sc["wall_contacts"]) * 1e9}))
