"""Regenerate the stored reference runs of tests/test_reference.py -- only on purpose:

    .venv/bin/python tests/reference/generate.py            # both kinds
    .venv/bin/python tests/reference/generate.py --short    # the short runs only

Each case pours a small bed (144 spheres, 6 d x 6 d) and taps it a few times through
tapdem.experiment.Run; the per-tap series and the pour record are stored as JSON beside this file
(NAME.json), with the build that made them. Its short run (NAME.short.json) starts from the state
the pour ended in, stored in the file to the last bit, and follows the first tap's stroke for
SHORT_STEPS steps: a horizon short enough that a build of another compiler or -march, whose last
bits differ, stays within the stated tolerances (SHORT_TOL; tests/test_reference.py). Regenerate
after a change that is meant to change the physics or the numbers (say why in the commit
message), never to make a failing test pass.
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


#: the short run: steps from the poured state, the first tap begun at step 0, sampled every
#: SHORT_EVERY steps. A perturbation of 1e-15 of one coordinate grows to at most 5.5e-13 m and
#: 9.3e-10 m/s in 400 steps in the three cases (measured 2026-12-24; past 450 steps it jumps by
#: three orders in periodic_vertical, to 2e-12 m and 1.3e-8 m/s), and a build
#: with -march=x86-64 against x86-64-v3 differed by at most 1.1e-12 m, 1.9e-9 m/s, 2.6e-11 in the
#: kinetic and 7.3e-10 in the elastic energy over them (tests/test_reference.py)
SHORT_STEPS = 400
SHORT_EVERY = 50
#: what a build of another kind must meet over the short run: positions (unwrapped) and
#: velocities absolute [m, m/s], the kinetic and elastic energies relative
SHORT_TOL = {"positions": 1e-9, "velocities": 1e-6, "energy": 1e-6}


def short_start(name: str) -> dict:
    """The state the case's pour ends in (the pour of run_case: the case's seed, until at rest):
    positions, velocities, spins and radii as lists."""
    scene = scene_of(name)
    sim = tapdem.Simulation(scene)
    sim.pour(seed=scene.seed)
    out = {"positions": sim.positions.tolist(), "velocities": sim.velocities.tolist(),
           "angular_velocities": sim.angular_velocities.tolist(), "radii": sim.radii.tolist()}
    sim.close()
    return out


def first_direction(scene: tapdem.Scene) -> str:
    return "vertical" if scene.tap_direction == "alternating" else scene.tap_direction


def run_short(name: str, start: dict) -> dict:
    """The short run from ``start``: set up from its positions, velocities and spins (the contact
    histories start afresh, so the bed's contacts reload on K1 and it springs up a little), the
    first tap begun at once, SHORT_STEPS steps. Every SHORT_EVERY steps the kinetic and elastic
    energies and the contact counts; at the end the unwrapped positions, velocities and spins."""
    scene = scene_of(name)
    sim = tapdem.Simulation(scene, start["positions"], start["velocities"], start["angular_velocities"],
                            start["radii"])
    sim.start_tap(first_direction(scene))
    samples = {"kinetic_energy": [], "elastic_energy": [], "particle_contacts": [], "wall_contacts": []}
    for _ in range(SHORT_STEPS // SHORT_EVERY):
        sim.step(SHORT_EVERY)
        sc = sim.scalars()
        for k in samples:
            samples[k].append(int(sc[k]) if k.endswith("contacts") else sc[k])
    end = {"positions": sim.unwrapped_positions.tolist(), "velocities": sim.velocities.tolist(),
           "angular_velocities": sim.angular_velocities.tolist()}
    sim.close()
    return {"samples": samples, "end": end}


def made_by() -> dict:
    return {"tapdem": _buildinfo.VERSION, "git_commit": _buildinfo.GIT_COMMIT,
            "compiler": _buildinfo.FORTRAN_COMPILER, "march": _buildinfo.MARCH}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    short_only = "--short" in argv
    with tempfile.TemporaryDirectory() as tmp:
        for name in CASES:
            if not short_only:
                rec = run_case(name, Path(tmp))
                rec["made_by"] = made_by()
                out = HERE / f"{name}.json"
                out.write_text(json.dumps(rec, indent=1) + "\n")
                print(f"{out}: poured nu {rec['pour']['solids_fraction']:.4f}, "
                      f"nu after tap {len(rec['series']['tap'])} {rec['series']['solids_fraction'][-1]:.4f}")
            start = short_start(name)
            rec = {"case": name, "namelist": scene_of(name).to_namelist_text(), "steps": SHORT_STEPS,
                   "every": SHORT_EVERY, "start": start, **run_short(name, start), "made_by": made_by()}
            out = HERE / f"{name}.short.json"
            out.write_text(json.dumps(rec, separators=(",", ":")) + "\n")
            print(f"{out}: {SHORT_STEPS} steps, contacts {rec['samples']['particle_contacts'][0]} -> "
                  f"{rec['samples']['particle_contacts'][-1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
