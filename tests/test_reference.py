"""Stored reference runs (tests/reference/*.json, made by tests/reference/generate.py), on any build.

Each case is stored twice. NAME.json is the long run: a pour and three taps, its per-tap series and
pour record. NAME.short.json is the short run: the state that pour ended in, to the last bit, and
the first SHORT_STEPS steps of a tap from it. Each file names the build that made it (``made_by``:
compiler and -march, docs/performance.md, "Build choices").

- On a build of the same kind (the same compiler and -march) both are compared **bit-exact**: the
  short run bit for bit; the long run with integers (steps, flags, counts) exact and reals to a
  relative 1e-9 (room for the last digits of libm).
- On a build of another kind the last bit of a contact force can differ, and the bed's chaotic
  dynamics amplify it over a few taps past any tolerance, so the long run cannot be compared.
  The short run is compared to a **tolerance** instead (generate.SHORT_TOL: 1e-9 m on every
  unwrapped position at its end, 1e-6 m/s on every velocity and R times every spin, 1e-6 relative
  on the kinetic and elastic energies every 50 steps), over a horizon short enough to stay below
  chaos: measured on 2026-12-24, a perturbation of 1e-15 of one
  coordinate grows in 400 steps to at most 5.5e-13 m and 9.3e-10 m/s in the three cases (past
  450 steps it jumps by three orders in periodic_vertical, to 2e-12 m and 1.3e-8 m/s), and a build
  with -march=x86-64 against the x86-64-v3 that made the files differed by at most 1.1e-12 m,
  1.9e-9 m/s and 7.3e-10 in the elastic energy; a change of 1 % in one contact parameter
  (friction, wall friction, ratk, skn1b) moves the end state by 3e-6 to 2e-5 m.

Which comparison ran is recorded with each test (``record_property``) and listed at the end of
the pytest output ("reference runs: the comparison that ran", tests/conftest.py). Nothing is
skipped: a case that changed (its namelist text) fails, asking for the files to be regenerated on
purpose, never edited by hand.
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


def this_build() -> dict:
    return build_kind({"compiler": _buildinfo.FORTRAN_COMPILER, "march": _buildinfo.MARCH})


def comparison(stored: dict) -> str:
    """"bit-exact" when this build is of the kind that made ``stored``, else "tolerance"."""
    return "bit-exact" if build_kind(stored["made_by"]) == this_build() else "tolerance"


def describe(kind: dict) -> str:
    return f"{kind['compiler']}, -march={kind['march']}"


def compare_short(name: str, stored: dict, how: str) -> str:
    """Run the short case from its stored start and compare it as ``how`` says; returns what was
    compared, for the record."""
    new = generate.run_short(name, stored["start"])
    if how == "bit-exact":
        for key, ref in stored["samples"].items():
            np.testing.assert_array_equal(new["samples"][key], ref, err_msg=f"short run {name}: {key}")
        for key, ref in stored["end"].items():
            np.testing.assert_array_equal(new["end"][key], ref, err_msg=f"short run {name}: {key} at the end")
        return f"the short run ({stored['steps']} steps) bit for bit"
    tol = generate.SHORT_TOL
    worst = {}
    for key, scale in (("positions", tol["positions"]), ("velocities", tol["velocities"]),
                       ("angular_velocities", tol["velocities"] / generate.BASE.radius)):
        got, ref = np.asarray(new["end"][key]), np.asarray(stored["end"][key])
        worst[key] = float(np.abs(got - ref).max())
        np.testing.assert_allclose(got, ref, rtol=0, atol=scale,
                                   err_msg=f"short run {name}: {key} at the end, beyond the tolerance for another build")
    for key in ("kinetic_energy", "elastic_energy"):
        got, ref = np.asarray(new["samples"][key]), np.asarray(stored["samples"][key])
        worst[key] = float(np.max(np.abs(got - ref) / np.abs(ref)))
        np.testing.assert_allclose(got, ref, rtol=tol["energy"], atol=0,
                                   err_msg=f"short run {name}: {key}, beyond the tolerance for another build")
    return (f"the short run ({stored['steps']} steps) to tolerance (1e-9 m, 1e-6 m/s, 1e-6 in the energies; "
            f"largest differences {worst['positions']:.1e} m, {worst['velocities']:.1e} m/s, "
            f"{max(worst['kinetic_energy'], worst['elastic_energy']):.1e})")


@pytest.mark.parametrize("name", sorted(generate.CASES))
def test_reference_run(name, tmp_path, record_property):
    guards = f"reference run {name!r}, which guards {generate.CASES[name]['guards']}"
    stored = json.loads((HERE / f"{name}.json").read_text())
    short = json.loads((HERE / f"{name}.short.json").read_text())
    assert stored["namelist"] == generate.scene_of(name).to_namelist_text(), f"the case changed: regenerate ({guards})"
    assert short["namelist"] == stored["namelist"], f"the short case changed: regenerate ({guards})"
    assert (short["steps"], short["every"]) == (generate.SHORT_STEPS, generate.SHORT_EVERY), "regenerate the short runs"
    how = comparison(short)
    done = [compare_short(name, short, how)]
    if comparison(stored) == "bit-exact":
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
        done.append(f"the long run (pour and {len(stored['series']['tap'])} taps) to a relative 1e-9")
    else:
        done.append(f"not the long run: it holds for {describe(build_kind(stored['made_by']))}, and over a pour "
                    "and taps the last bits of another build grow past any tolerance")
    line = f"{name}: {how} on {describe(this_build())}: " + "; ".join(done)
    record_property("reference_comparison", line)
    print(line)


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


def test_a_build_of_another_kind_compares_the_short_run_to_tolerance(monkeypatch, record_property):
    """A build of another kind (here: this build told it has another -march than the files') is not
    skipped: it compares the short run to the tolerance, and says so. (Run for real with a build
    of -march=x86-64 against the files of x86-64-v3: every case passed, the largest differences
    1.1e-12 m, 1.9e-9 m/s and 7.3e-10 in the energies.) The tolerance is not so loose that a wrong
    physics passes: the same short run with the wall friction 1 % off fails it."""
    name = "solid_horizontal"
    short = json.loads((HERE / f"{name}.short.json").read_text())
    monkeypatch.setattr(_buildinfo, "MARCH", "not-" + str(short["made_by"]["march"]))
    assert comparison(short) == "tolerance"
    said = compare_short(name, short, "tolerance")
    assert said.startswith("the short run (400 steps) to tolerance"), said
    record_property("reference_comparison", f"{name} (as another build): {said}")
    wrong = generate.scene_of(name).replace(wall_friction=0.303)
    monkeypatch.setattr(generate, "scene_of", lambda n: wrong)
    with pytest.raises(AssertionError, match="beyond the tolerance for another build"):
        compare_short(name, short, "tolerance")
