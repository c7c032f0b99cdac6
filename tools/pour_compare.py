"""The poured bed of the column pour against the pour by growing radii (docs/reproduce/README.md,
"The pour by growing radii").

For each scene file, pour method and seed: pour with ``tapdem.Simulation(scene).pour(seed)``
(settled until every sphere is at rest, at most the scene's ``t2move``) and print one JSON line:
the bulk solids fraction nu0 (D9, the lowest 0.8 of the fill height, as the pages use), and the
centre-based solids fraction of the layer within one diameter of the lateral planes x = 0, x =
xcell, z = 0, z = zcell (``nu_layer``) and of the core inside it (``nu_core``), both over the same
lowest 0.8 of the fill height. With solid walls the layer is the wall layer; with periodic walls
the planes are not special, so ``nu_layer`` = ``nu_core`` up to noise: the control.

    python tools/pour_compare.py inputs/ch4_periodic.in inputs/ch4_solid.in --seeds 1 2 3 \\
        --methods column grow --rate 50 --grow0 0.5 [--out pours.jsonl]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

import tapdem
from tapdem import _backend


def wall_layer(pos: np.ndarray, radii: np.ndarray, box, height: float) -> tuple[float, float]:
    """Centre-based solids fractions (layer within one diameter of the lateral planes, core) over
    0 <= y <= height."""
    lx, _, lz = box
    d = 2.0 * float(np.max(radii))
    sel = pos[:, 1] <= height
    p, r = pos[sel], radii[sel]
    dist = np.minimum.reduce([p[:, 0], lx - p[:, 0], p[:, 2], lz - p[:, 2]])
    vol = 4.0 / 3.0 * np.pi * r**3
    area_core = (lx - 2 * d) * (lz - 2 * d)
    v_layer = height * (lx * lz - area_core)
    v_core = height * area_core
    return float(vol[dist < d].sum() / v_layer), float(vol[dist >= d].sum() / v_core)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--methods", nargs="+", default=["column", "grow"], choices=["column", "grow"])
    ap.add_argument("--rate", type=float, default=50.0, help="draddt [%%/s] of the grow pour")
    ap.add_argument("--grow0", type=float, default=0.5, help="starting radii of the grow pour")
    ap.add_argument("--out", help="append the JSON lines to this file too")
    a = ap.parse_args(argv)
    bases = {path: tapdem.Scene.from_namelist(path) for path in a.inputs}
    for seed in a.seeds:
        for path, base in bases.items():
            for method in a.methods:
                scene = base.replace(pour_method=method, growth_rate=a.rate, growth_start=a.grow0) \
                    if method == "grow" else base
                t0 = time.perf_counter()
                sim = tapdem.Simulation(scene)
                rec = sim.pour(seed=seed)
                wall = time.perf_counter() - t0
                nu_layer, nu_core = wall_layer(sim.positions, sim.radii, scene.box,
                                               _backend.BULK_REGION * rec.fill_height)
                row = {"input": path, "walls": scene.lateral_walls, "method": method, "seed": seed,
                       "rate": a.rate if method == "grow" else None,
                       "grow0": a.grow0 if method == "grow" else None,
                       "nu0": rec.solids_fraction, "nu_layer": nu_layer, "nu_core": nu_core,
                       "fill_height": rec.fill_height, "settle_time": rec.time, "at_rest": rec.at_rest,
                       "steps": rec.steps, "wall_seconds": wall}
                line = json.dumps(row)
                print(line, flush=True)
                if a.out:
                    with open(a.out, "a", encoding="utf-8") as fh:
                        fh.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
