"""Regenerate the stored reference runs of tests/test_reference.py -- only on purpose:

    .venv/bin/python tests/reference/generate.py

Each case pours a small bed (144 spheres, 6 d x 6 d) and taps it a few times through
tapdem.experiment.Run; the per-tap series and the pour record are stored as JSON beside this file,
with the build that made them. Regenerate after a change that is meant to change the physics or
the numbers (say why in the commit message), never to make a failing test pass.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

import tapdem
from tapdem import _buildinfo
from tapdem.experiment import Run, RunOptions
from tapdem.simulation import THESIS_RELAX
from tapdem.runfile import open_run

HERE = Path(__file__).resolve().parent
BASE = tapdem.Scene().replace(n_particles=144, box=(0.12, 0.4, 0.12), msd=True, settle_time=1.5,
                              relaxation_time=0.25, seed=21,
                              **tapdem.THESIS_KNOBS)   # the thesis's p, no other speed knob

#: name -> the scene's changes, the taps, and what the case guards (shown when it fails)
CASES = {
    "periodic_vertical": dict(
        scene=dict(lateral_walls="periodic", tap_direction="vertical"), taps=3,
        guards="the seeded pour and its rest criterion; vertical half-sine taps of the floor; periodic "
               "x and z (wrap, image counters, unwrapped MSD and drift); the pair law with friction in "
               "the fused kernel; the Verlet table and its rebuilds across periodic images"),
    "solid_horizontal": dict(
        scene=dict(lateral_walls="solid", tap_direction="horizontal"), taps=3,
        guards="the four solid lateral walls (wall lists, wall contact histories, fmub and skn1b); "
               "horizontal taps, which move the floor and the walls in x (D7)"),
    "solid_moving_alternating": dict(
        scene=dict(lateral_walls="solid-moving", tap_direction="alternating"), taps=3,
        guards="solid walls moving with the floor in vertical taps (their velocity in the slip "
               "increment); the alternating tap direction, vertical on odd and horizontal on even taps"),
}


def scene_of(name: str) -> tapdem.Scene:
    return BASE.replace(**CASES[name]["scene"])


def run_case(name: str, workdir: Path) -> dict:
    """Run one case and return its record (what the JSON file holds)."""
    scene = scene_of(name)
    path = workdir / f"{name}.h5"
    # the thesis protocol (fixed tpour), whatever RelaxPolicy's default is
    options = RunOptions(relax=THESIS_RELAX, snapshot_every=0, voronoi=False)
    with Run.create(scene, path, options=options, overwrite=True) as run:
        run.run(CASES[name]["taps"])
    with open_run(path) as r:
        series = {k: np.asarray(v).tolist() for k, v in r.series.items() if k != "wall_seconds"}
        pour = {k[5:]: v for k, v in r.provenance.items() if k.startswith("pour_") and k != "pour_wall_seconds"}
    return {"case": name, "namelist": scene.to_namelist_text(), "pour": pour, "series": series}


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        for name in CASES:
            rec = run_case(name, Path(tmp))
            rec["made_by"] = {"tapdem": _buildinfo.VERSION, "git_commit": _buildinfo.GIT_COMMIT,
                              "compiler": _buildinfo.FORTRAN_COMPILER, "march": _buildinfo.MARCH}
            out = HERE / f"{name}.json"
            out.write_text(json.dumps(rec, indent=1) + "\n")
            print(f"{out}: poured nu {rec['pour']['solids_fraction']:.4f}, "
                  f"nu after tap {len(rec['series']['tap'])} {rec['series']['solids_fraction'][-1]:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
