"""Gamma schedules and branches: the Gamma of every tap is recorded and really applied, a schedule
survives a resume, and a branch continues its source's state exactly."""

from __future__ import annotations

import numpy as np
import pytest

import tapdem
from tapdem.experiment import Run, RunOptions, gamma_ramp
from tapdem.runfile import open_run

#: 64 spheres in a 4 d x 4 d periodic box, short relaxations: about 0.15 s a tap
SCENE = tapdem.Scene().replace(n_particles=64, box=(0.08, 0.3, 0.08), msd=True, settle_time=1.0,
                               relaxation_time=0.1, seed=5)
VOLATILE = {"wall_seconds"}


def test_gamma_ramp_goes_up_and_back_with_the_peak_once():
    assert gamma_ramp(1, 2, 0.5, 3) == ((1.0, 3), (1.5, 3), (2.0, 3), (1.5, 3), (1.0, 3))
    assert gamma_ramp(1, 2, 0.5, 3, down=False) == ((1.0, 3), (1.5, 3), (2.0, 3))
    assert gamma_ramp(3, 2, 0.5, 1, down=False) == ((3.0, 1), (2.5, 1), (2.0, 1))
    with pytest.raises(tapdem.InputError, match="whole number"):
        gamma_ramp(1, 2, 0.3, 3)
    with pytest.raises(tapdem.InputError, match=r"ramp step: must be > 0"):
        gamma_ramp(1, 2, 0, 3)
    with pytest.raises(tapdem.InputError, match=r"gamma_steps\[0\]: taps must be an integer >= 1"):
        gamma_ramp(1, 2, 0.5, 0)
    with pytest.raises(tapdem.InputError, match="exclude each other"):
        RunOptions(gamma=3.0, gamma_steps=((1.0, 2),))


def test_schedule_gamma_per_tap_is_recorded_applied_and_survives_a_resume(tmp_path):
    steps = ((0.0, 2), (3.0, 2), (1.5, 1))
    path = tmp_path / "ramp.h5"
    with Run.create(SCENE, path, options=RunOptions(gamma_steps=steps)) as run:
        run.run(3)
    with Run.resume(path) as run:               # the schedule is in the checkpoint's options
        with pytest.raises(tapdem.InputError, match="the Gamma schedule has 5 taps; 3 more would end at tap 6"):
            run.run(3)
        run.run(2)
    with open_run(path) as r:
        s = r.series
        np.testing.assert_array_equal(s["gamma"], [0.0, 0.0, 3.0, 3.0, 1.5])
        np.testing.assert_array_equal(s["tap"], [1, 2, 3, 4, 5])
        # the Gamma was applied, not only written down: a Gamma = 0 "tap" is a relaxation in which
        # the settled bed barely moves, a Gamma = 3 tap lifts it (0.57 mm floor amplitude)
        d = SCENE.radius * 2
        assert np.all(s["sq_disp_y"][:2] < 1e-4 * d * d)
        assert np.all(s["sq_disp_y"][2:4] > 1e-3 * d * d)
        assert np.all(s["msd_y"][2:4] > 100 * s["msd_y"][:2])


def test_branch_continues_the_source_exactly_and_records_its_origin(tmp_path):
    straight, src, same, new = (tmp_path / n for n in ("straight.h5", "src.h5", "same.h5", "new.h5"))
    with Run.create(SCENE, straight) as run:
        run.run(5)
    with Run.create(SCENE, src) as run:
        run.run(3)
    # a branch at the source's own Gamma is the same bed tapped on: taps 4 and 5, bit for bit
    with Run.branch(src, same, gamma=SCENE.gamma) as run:
        run.run(2)
    with open_run(straight) as a, open_run(same) as b:
        for name in a.series:
            if name in VOLATILE or name in ("tap", "bulk_movement"):
                continue
            np.testing.assert_array_equal(a.series[name][3:5], b.series[name], err_msg=name)
        np.testing.assert_array_equal(b.series["tap"], [1, 2])
        assert np.all(np.isnan(b.series["bulk_movement"]))     # the window restarts in a branch
        np.testing.assert_array_equal(a.checkpoint()[1]["core/positions"], b.checkpoint()[1]["core/positions"])
        np.testing.assert_array_equal(a.snapshot(0)["positions"], open_run(src).snapshot(0)["positions"])
    with Run.branch(src, new, gamma=2.75) as run:
        run.run(1)
    with open_run(new) as r, open_run(src) as s:
        assert r.scene == SCENE.replace(gamma=2.75)
        np.testing.assert_array_equal(r.series["gamma"], [2.75])
        prov = r.provenance
        assert prov["branch_source"] == str(src) and prov["branch_source_tap"] == 3
        assert prov["pour_solids_fraction"] == s.provenance["pour_solids_fraction"]
        assert r.seed == s.seed
        # the branch's first snapshot is the source's final state
        ck = s.checkpoint()[1]
        final = ck["core/positions"].T + ck["core/images"].T * np.array(SCENE.box)
        np.testing.assert_allclose(r.snapshot(0)["positions"], final, rtol=0, atol=1e-15)
        assert r.series["time"][0] > s.series["time"][-1]      # simulated time goes on


def test_a_branch_is_refused_from_the_middle_of_a_tap_and_onto_an_existing_file(tmp_path):
    src = tmp_path / "src.h5"
    with Run.create(SCENE, src) as run:
        run.run(1)
        run.sim.begin_tap()
        run.sim.advance(500)
        run._checkpoint()                       # as SIGTERM leaves it: a checkpoint mid-tap
    with pytest.raises(tapdem.StateError, match="middle of tap 2"):
        Run.branch(src, tmp_path / "b.h5", gamma=2.0)
    with pytest.raises(tapdem.InputError, match="the run file exists"):
        Run.branch(src, src, gamma=2.0)
