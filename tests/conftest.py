"""Helpers that several test files share: the thesis's Appendix B file, the small test bed, a
poured bed's checkpoint, the ``tapdem`` command run in a subprocess, and a scene file written from
a test module's ``SCENE``.

Test modules import the functions (``from conftest import run_cli``: pytest puts ``tests/`` on
``sys.path``); ``scene_file`` is a fixture.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

# libgomp reads this once, when the core's extension is loaded. Its default lets a waiting thread
# spin; on a shared machine a spinning thread can take the core from the one it waits for, and a
# two-thread step then takes milliseconds (tests/test_threads.py). Passive waiting changes no
# result, only how threads wait at a barrier.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

import tapdem  # noqa: E402  (after the environment above)

REPO = Path(__file__).resolve().parents[1]
#: the sample input file of the thesis (Appendix B, the Gamma = 2.75 ensemble of Chapter 3), as printed
APPENDIX_B = REPO / "inputs" / "thesis_appendix_b_gamma2.75.in"


def small_scene(**overrides) -> tapdem.Scene:
    """The thesis scene reduced to 144 spheres in a 6 d x 6 d periodic box 0.4 m high, at the
    thesis's p = 40, settled for 1.5 s: a pour of about a second; ``overrides`` are Scene fields
    (``box`` included)."""
    return tapdem.Scene().replace(**{"n_particles": 144, "box": (0.12, 0.4, 0.12), "settle_time": 1.5,
                                     "steps_per_collision": tapdem.THESIS_STEPS_PER_COLLISION, **overrides})


def poured_bed(scene: tapdem.Scene, seed: int):
    """Pour ``scene`` with ``seed`` until at rest: ``(pour record, checkpoint arrays, metadata)``,
    from which ``tapdem.Simulation.restore(scene, arrays, metadata)`` starts each test afresh."""
    sim = tapdem.Simulation(scene)
    rec = sim.pour(seed=seed)
    arrays, meta = sim.checkpoint()
    return rec, arrays, meta


def tapdem_cmd(*args) -> list[str]:
    """The ``tapdem`` command line run by this interpreter (no installed script needed)."""
    return [sys.executable, "-c", "import sys, tapdem.cli; sys.exit(tapdem.cli.main())", *map(str, args)]


#: environment of the commands: one OpenMP thread (the machines are shared)
CLI_ENV = dict(os.environ, OMP_NUM_THREADS="1")


def run_cli(*args, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``tapdem ARGS...`` to its end; output captured as text."""
    return subprocess.run(tapdem_cmd(*args), capture_output=True, text=True, timeout=timeout, env=CLI_ENV)


@pytest.fixture(scope="module")
def scene_file(request, tmp_path_factory) -> Path:
    """The test module's ``SCENE`` written as a namelist file."""
    path = tmp_path_factory.mktemp("scene") / "small.in"
    request.module.SCENE.to_namelist(path)
    return path


def pytest_terminal_summary(terminalreporter):
    """List the comparison each stored reference run made (tests/test_reference.py records it):
    bit-exact on a build of the kind that made the files, to tolerance on another."""
    lines = [value for rep in terminalreporter.stats.get("passed", []) + terminalreporter.stats.get("failed", [])
             for key, value in getattr(rep, "user_properties", ()) if key == "reference_comparison"]
    if lines:
        terminalreporter.section("reference runs: the comparison that ran")
        for line in lines:
            terminalreporter.line(line)
