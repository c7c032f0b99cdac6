"""A fixed piece of stepping for an instruction count, the figure by which two builds compare
repeatably on a loaded machine (docs/performance.md, "Contact law stated once"):

    python tools/step_instructions.py WALLS        # once per build, outside valgrind: settles the bed (cached)
    valgrind --tool=callgrind --collect-atstart=no --toggle-collect=__tapdem_api_MOD_api_step \\
        python tools/step_instructions.py WALLS

WALLS is periodic or solid. The bed: the bench bed's parameters (the thesis bed's, p = 40) with
500 spheres in a 12 d x 48 d x 12 d box, settled 0.6 s from a lattice (tapdem.studies.bench.settled_bed,
cached); from its positions at rest, 2000 steps, then one vertical tap and 0.1 s of its fall.
Only the steps are counted (api_step). Prints the step count and a checksum of the positions,
which two builds with the same trajectories print alike.
"""
import os
import sys

os.environ["OMP_NUM_THREADS"] = "1"

from tapdem.studies.bench import BENCH_BED, settled_bed  # noqa: E402
from tapdem.simulation import Simulation  # noqa: E402

if len(sys.argv) != 2 or sys.argv[1] not in ("periodic", "solid"):
    sys.exit(__doc__)
scene = BENCH_BED.replace(n_particles=500, box=(0.12, 0.48, 0.12), lateral_walls=sys.argv[1])
sim = Simulation(scene, settled_bed(scene, log=lambda *a, **k: None), threads=1)
sim.step(2000)
sim.start_tap("vertical")
sim.step(int(round(scene.tap_duration / sim.dt)) + int(round(0.1 / sim.dt)))
print(sys.argv[1], sim.step_count, repr(float(sim.positions.sum())))
