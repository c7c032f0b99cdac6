"""Stored reference runs (tests/reference/*.json, made by tests/reference/generate.py).

Tolerances (docs/outputs.md, "Reference runs"): the same compiler and flags reproduce a run bit for
bit, so integers (steps, flags, counts) must match exactly and reals to a relative 1e-9 (room for
the last digits of libm). A different compiler, -march or libm can change the last bit of one
contact force, and the bed's chaotic dynamics amplify it over a few taps: then these tests fail
by design, and the references are regenerated on purpose, never edited by hand.

Each file names the build it holds for (``made_by``: compiler and -march, docs/performance.md,
"Build choices"). A build of another kind (say the portable x86-64 baseline, or aarch64) skips
the comparison with a message naming both builds, instead of failing it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent / "reference"
sys.path.insert(0, str(HERE))
import generate  # noqa: E402

from tapdem import _buildinfo  # noqa: E402

RTOL = 1e-9


def build_kind(made_by: dict) -> dict:
    """The parts of a build that decide the last bits of a trajectory."""
    return {"compiler": made_by.get("compiler"), "march": made_by.get("march") or "(compiler default)"}


def skip_unless_same_build(stored: dict, name: str) -> None:
    held = build_kind(stored["made_by"])
    this = build_kind({"compiler": _buildinfo.FORTRAN_COMPILER, "march": _buildinfo.MARCH})
    if held != this:
        pytest.skip(f"reference run {name} holds for a build with {held['compiler']}, -march={held['march']}; "
                    f"this build has {this['compiler']}, -march={this['march']}, whose last bits may differ: "
                    "regenerate with tests/reference/generate.py on a build of this kind to compare")


@pytest.mark.parametrize("name", sorted(generate.CASES))
def test_reference_run(name, tmp_path):
    guards = f"reference run {name!r}, which guards {generate.CASES[name]['guards']}"
    stored = json.loads((HERE / f"{name}.json").read_text())
    skip_unless_same_build(stored, name)
    assert stored["namelist"] == generate.scene_of(name).to_namelist_text(), f"the case changed: regenerate ({guards})"
    new = generate.run_case(name, tmp_path)
    for key, ref in stored["pour"].items():
        assert new["pour"][key] == pytest.approx(ref, rel=RTOL), f"pour {key}: {guards}"
    assert set(new["series"]) == set(stored["series"]), guards
    for key, ref in stored["series"].items():
        got = np.asarray(new["series"][key])
        ref = np.asarray(ref, dtype=got.dtype)
        if np.issubdtype(got.dtype, np.integer):
            np.testing.assert_array_equal(got, ref, err_msg=f"{key}: {guards}")
        else:
            np.testing.assert_allclose(got, ref, rtol=RTOL, atol=0, equal_nan=True, err_msg=f"{key}: {guards}")


def test_references_are_physical():
    """What the stored numbers say: settled pours, looser next to solid walls (the thesis's 0.589
    against 0.617 for periodic walls; in this 6 d box the walls take a larger share), and the tap
    direction visible in the thesis MSD (Eq. 2.8): y dominates vertical taps, x horizontal ones."""
    nu0 = {}
    for name in generate.CASES:
        rec = json.loads((HERE / f"{name}.json").read_text())
        assert rec["pour"]["at_rest"] == 1
        nu0[name] = rec["pour"]["solids_fraction"]
        assert 0.50 < nu0[name] < 0.64, name
        s = rec["series"]
        for direction, mx, my in zip(s["direction"], s["msd_x"], s["msd_y"]):
            if direction == 1:
                assert my > mx, name
            elif "solid" in name:              # solid walls push the bed sideways
                assert mx > my, name
    assert nu0["solid_horizontal"] < nu0["periodic_vertical"] - 0.03


def test_a_build_of_another_kind_is_told_so(monkeypatch):
    """A baseline build meets references made with -march=x86-64-v3: a skip naming both builds."""
    stored = json.loads((HERE / "periodic_vertical.json").read_text())
    monkeypatch.setattr(_buildinfo, "MARCH", "x86-64")
    with pytest.raises(pytest.skip.Exception, match=r"-march=x86-64-v3.*-march=x86-64,"):
        skip_unless_same_build({"made_by": dict(stored["made_by"], march="x86-64-v3")}, "periodic_vertical")
    monkeypatch.setattr(_buildinfo, "MARCH", "x86-64-v3")
    skip_unless_same_build({"made_by": dict(stored["made_by"], compiler=_buildinfo.FORTRAN_COMPILER)}, "x")
