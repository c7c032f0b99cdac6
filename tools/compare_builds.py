"""Two builds of tapdem in one process, stepping the same bed in alternating bursts: the step rate
of each burst and the ratio of the two builds, both under the same load of the machine
(docs/performance-history.md, "Wall contacts").

    python tools/compare_builds.py OLD NEW [--walls solid] [--bursts 80] [--burst-steps 500] [--tap vertical]
                                   [--set sleep_speed=0.01 ...] [--new-set NAME=VALUE ...]

OLD and NEW are directories that each hold an installed ``tapdem`` package (a venv's
site-packages, or a copy of one taken before a change). Each is loaded under its own name, with
its own Fortran core. The bed is the thesis bed (3456 spheres, 12 d x 12 d, p = 40) settled with
the given lateral walls and the ``--set`` scene fields (``tapdem.studies.bench.settled_bed``, cached),
after 3000 steps of warm-up with the NEW build; its checkpoint is restored into both. With ``--tap`` a tap starts at the first
burst. The bursts alternate (old, new), (new, old), ... on one thread. The JSON printed holds the
median rate of each build, the median and quartiles of the per-burst ratios new / old (the
figure to quote: the bed's rate changes during a tap, the two builds' ratio does not), each
build's total seconds over all its bursts and their ratio old / new (with ``--tap`` and bursts
that add up to a tap cycle, the paired time of that cycle), and whether both builds end with the
same positions bit for bit. ``--new-set`` gives scene fields for
the NEW side only, so that OLD = NEW prices a knob in one process (e.g. ``--new-set
sleep_speed=0.01``; the knob must keep the time step, so that the checkpoint fits).
"""
import argparse
import importlib
import json
import os
import shutil
import statistics
import sys
import tempfile
import time

os.environ["OMP_NUM_THREADS"] = "1"


def _load(site, name, into):
    shutil.copytree(os.path.join(site, "tapdem"), os.path.join(into, name))
    return importlib.import_module(name)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--walls", default="solid", choices=("periodic", "solid", "solid-moving"))
    ap.add_argument("--bursts", type=int, default=80)
    ap.add_argument("--burst-steps", type=int, default=500)
    ap.add_argument("--tap", choices=("vertical", "horizontal"))
    ap.add_argument("--set", nargs="+", default=[], metavar="NAME=VALUE",
                    help="scene fields over the bench bed's, e.g. sleep_speed=0.01 (as tapdem bench --set)")
    ap.add_argument("--new-set", nargs="+", default=[], metavar="NAME=VALUE",
                    help="scene fields for the NEW side only (a knob priced against OLD = NEW)")
    args = ap.parse_args()
    from tapdem.studies.bench import scene_overrides   # as tapdem bench --set reads them
    from tapdem.errors import InputError

    def parse(option, items):
        try:
            return scene_overrides(items)
        except InputError as e:
            ap.error(f"{option}: " + str(e).removeprefix("--set: "))

    fields = {"lateral_walls": args.walls, "steps_per_collision": 40}   # the bench bed: the thesis's p
    fields.update(parse("--set", args.set))
    new_fields = {**fields, **parse("--new-set", args.new_set)}
    tmp = tempfile.mkdtemp(prefix="tapdem-builds-")
    sys.path.insert(0, tmp)
    try:
        pkgs = {"old": _load(args.old, "tapdem_old", tmp), "new": _load(args.new, "tapdem_new", tmp)}
        new = pkgs["new"]
        scene = new.Scene(**fields)
        bed = importlib.import_module("tapdem_new.studies.bench").settled_bed(scene, log=lambda *a: print(*a, file=sys.stderr))
        sim = new.Simulation(scene, bed)
        sim.step(3000)
        arrays, meta = sim.checkpoint()
        sim.close()
        sims = {}
        # the new build's scene may differ by --new-set on purpose (the old build may not know allow)
        new_only = tuple(k for k, v in new_fields.items() if fields.get(k, object()) != v)
        for name, pkg in pkgs.items():
            extra = {"allow": new_only} if name == "new" and new_only else {}
            sims[name] = pkg.Simulation.restore(pkg.Scene(**(new_fields if name == "new" else fields)), arrays, meta,
                                                **extra)
            if args.tap:
                sims[name].start_tap(args.tap)
        n = sims["new"].n_particles
        rates = {name: [] for name in sims}
        seconds = {name: 0.0 for name in sims}
        for b in range(args.bursts):
            for name in (("old", "new") if b % 2 == 0 else ("new", "old")):
                t0 = time.perf_counter()
                sims[name].step(args.burst_steps)
                took = time.perf_counter() - t0
                seconds[name] += took
                rates[name].append(n * args.burst_steps / took)
        ratios = [a / b for a, b in zip(rates["new"], rates["old"])]
        print(json.dumps({
            "scene": {k: v for k, v in fields.items() if k != "lateral_walls"},
            "new_only": {k: v for k, v in new_fields.items() if fields.get(k, object()) != v},
            "walls": args.walls, "tap": args.tap, "bursts": args.bursts, "burst_steps": args.burst_steps,
            "median_rate": {name: statistics.median(r) for name, r in rates.items()},
            "median_ratio_new_over_old": statistics.median(ratios),
            "ratio_quartiles": statistics.quantiles(ratios, n=4),
            "total_seconds": seconds,
            "total_ratio_old_over_new": seconds["old"] / seconds["new"],
            "same_positions": bool((sims["old"].positions == sims["new"].positions).all()),
        }, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
