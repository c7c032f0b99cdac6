"""The speed-accuracy study (tapdem study accuracy): its measurements behave as the numerics say."""

from __future__ import annotations

import pytest

from tapdem.studies import study


def test_impact_errors_shrink_with_steps_per_collision():
    coarse, fine = study.impact(10, "floor"), study.impact(80, "floor")
    assert abs(fine.restitution - 0.9) < 1e-3 < abs(coarse.restitution - 0.9)
    assert abs(fine.max_overlap / fine.max_overlap_exact - 1) < abs(coarse.max_overlap / coarse.max_overlap_exact - 1)
    thesis = study.impact(40, "pair")
    assert thesis.restitution == pytest.approx(0.9, abs=2e-3)
    assert thesis.duration == pytest.approx(thesis.duration_exact, rel=0.02)


def test_refused_p_is_reported_not_run():
    # with friction on the floor the stiffest mode needs p >= 13 (docs/accuracy.md)
    assert study.tapped_bed(12) is None


def test_energy_drift_falls_with_p():
    assert study.energy_drift(80, 3000) < study.energy_drift(13, 3000) < 1e-2


def test_the_smallest_skin_never_misses_a_contact():
    res = study.search_study(0.002, audit_every=500)
    assert res["missed"] == 0 and res["audits"] > 10 and res["rebuilds"] > 0
