"""The ensemble's stop rule (tapdem.ensemble.StopRule): a realization stops before its tap count once
it has reached a state, counted on the solids fraction *before* each tap; the count it reads is the
series the run file holds, so a stopped realization stays stopped, and without the rule it is tapped
on to the very series of a run that never stopped. ``tapdem reproduce --to-state`` is the rule of
the campaign to the thesis's state (docs/reproduce/README.md); the campaign's other option,
``--sweep-taps`` (Fig. 3.1), is refused where it has no meaning, as ``--to-state`` is."""

from __future__ import annotations

import numpy as np
import pytest

import tapdem
from tapdem.ensemble import StopRule, ensemble_spec, run_ensemble
from tapdem.errors import InputError
from tapdem.runfile import open_run

from conftest import run_cli as cli

#: 64 spheres in a 4 d x 4 d periodic box, short relaxations (as tests/test_ensemble.py)
SCENE = tapdem.Scene().replace(n_particles=64, box=(0.08, 0.3, 0.08), msd=True, settle_time=0.2,
                               relaxation_time=0.1, seed=11)
TAPS = 7


def test_the_rule_counts_the_solids_fraction_before_each_tap():
    # nu after taps 1..6; before tap k is nu after tap k-1 (tap 1 is the pour's: never counted)
    nu = [0.60, 0.636, 0.62, 0.6361, 0.6379, 0.64]
    rule = StopRule(level=0.636, half_width=0.002, taps=1, first=2)
    # taps 3, 5, 6 begin at 0.636, 0.6361, 0.6379; the last value (after tap 6) begins no tap yet
    assert rule.counted(nu) == 3
    assert StopRule(0.636, 0.002, 3, 2).met(nu) and not StopRule(0.636, 0.002, 4, 2).met(nu)
    assert StopRule(0.636, 0.002, 1, first=4).counted(nu) == 2     # taps 5 and 6
    assert StopRule(0.636, 0.002, 1, first=7).counted(nu) == 0     # tap 7 not run
    assert StopRule(0.64, 0.0001, 1).counted(nu) == 0              # 0.64 is after the last tap
    assert StopRule(0.6, 0.0001, 1).counted(nu) == 1               # 0.60 after tap 1 begins tap 2
    assert StopRule(0.5, 0.4, 1).counted([]) == 0
    assert StopRule.from_json(rule.to_json()) == rule


@pytest.mark.parametrize("kw, word", [
    ({"level": 1.2, "half_width": 0.1, "taps": 1}, "level"),
    ({"level": float("nan"), "half_width": 0.1, "taps": 1}, "level"),
    ({"level": 0.6, "half_width": 0.0, "taps": 1}, "half_width"),
    ({"level": 0.6, "half_width": 0.1, "taps": 0}, "taps"),
    ({"level": 0.6, "half_width": 0.1, "taps": 2, "first": 1}, "first"),
])
def test_a_bad_rule_is_named(kw, word):
    with pytest.raises(InputError, match=word):
        StopRule(**kw)


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def reference(tmp_path_factory, client):
    """The realization run to its tap count without a rule: its solids fraction after each tap."""
    out = tmp_path_factory.mktemp("reference")
    spec = ensemble_spec(SCENE, realizations=1, taps=TAPS)
    report = run_ensemble(spec, out, client=client)
    assert report.ok, report.failures
    with open_run(out / "runs" / spec.cases[0].name / f"seed{spec.seeds[0]}.h5") as f:
        return spec, np.array(f.series["solids_fraction"]), {k: np.array(v) for k, v in f.series.items()}


def _series(out, spec):
    with open_run(out / "runs" / spec.cases[0].name / f"seed{spec.seeds[0]}.h5") as f:
        return {k: np.array(v) for k, v in f.series.items()}


def test_a_realization_stops_at_the_tap_that_meets_the_rule(reference, client, tmp_path):
    """A rule met only by tap 4 (it begins at nu after tap 3, to 1e-12) stops the run after tap 4:
    a rule read on nu after the tap would stop it after tap 3, one that ignored nu would run all 7."""
    spec, nu, _ = reference
    assert len(np.unique(np.round(nu[:4], 9))) == 4   # the taps' nu differ, so the window picks one
    rule = StopRule(level=float(nu[2]), half_width=1e-12, taps=1, first=2)
    seen = []
    report = run_ensemble(spec, tmp_path, client=client, stop=rule, progress=seen.append, progress_every=0.2)
    assert report.ok, report.failures
    assert report.results[0]["taps"] == 4, report.results
    # the progress counts the taps the rule left as not to run, not as run
    assert (seen[-1].taps_done, seen[-1].taps_total, seen[-1].done) == (4, 4, 1), seen[-1]
    assert report.results[0]["how"] == "created, stopped by the rule at tap 4"
    got = _series(tmp_path, spec)
    np.testing.assert_array_equal(got["solids_fraction"], nu[:4])

    # the same rule again: the realization is finished, nothing is tapped
    again = run_ensemble(spec, tmp_path, client=client, stop=rule)
    assert again.results[0]["how"] == "stopped before by the rule" and again.results[0]["taps"] == 4
    # without the rule it is tapped on from its checkpoint, to the very series of the unstopped run
    on = run_ensemble(spec, tmp_path, client=client)
    assert on.results[0]["how"] == "resumed" and on.results[0]["taps"] == TAPS
    full = _series(tmp_path, spec)
    for name in ("solids_fraction", "msd_y", "sq_disp_x", "fill_height"):
        np.testing.assert_array_equal(full[name], reference[2][name], err_msg=name)


def test_a_rule_not_met_leaves_the_tap_count_as_the_bound(reference, client, tmp_path):
    spec, nu, _ = reference
    rule = StopRule(level=float(nu[2]), half_width=1e-12, taps=2, first=2)   # one tap only ever in it
    report = run_ensemble(spec, tmp_path, client=client, stop=rule)
    assert report.ok and report.results[0]["taps"] == TAPS and report.results[0]["how"] == "created"


def test_reproduce_to_state_is_refused_where_it_has_no_meaning(tmp_path):
    r = cli("reproduce", "tube", "--to-state", "--no-run", "--runs", str(tmp_path))
    assert r.returncode != 0 and "--to-state" in r.stderr and "tube" in r.stderr and "Traceback" not in r.stderr


def test_the_campaign_rule_stops_at_the_tap_the_matched_rows_first_have():
    """--to-state stops a realization at the first tap at which the matched-nu rows
    (tapdem.studies.reproduce.msd_at_nu) can average it, and not one tap earlier: a rule with another
    window, another count or taps counted from another first tap stops elsewhere."""
    from types import SimpleNamespace

    from tapdem.studies import reproduce as rp

    n = 60
    nu = np.concatenate([np.linspace(0.60, 0.6345, 20), np.full(6, 0.6355), np.full(4, 0.640), np.full(4, 0.6375),
                         np.linspace(0.641, 0.65, n - 34)])

    def matched(k):
        c = SimpleNamespace(seeds=[1], n_taps=np.array([k]), source=None, diameter=0.02,
                            pour={"solids_fraction": np.array([0.59])},
                            values={"solids_fraction": nu[None, :k],
                                    **{f"msd_{a}": np.ones((1, k)) for a in "xyz"}})
        return bool(np.isfinite(rp.msd_at_nu(c, 1)[0][0]))

    first = next(k for k in range(1, n + 1) if matched(k))
    assert rp.STATE_RULE.met(nu[:first]) and not rp.STATE_RULE.met(nu[:first - 1])
    # tap 21 begins at 0.6345 (after tap 20), taps 22-27 at 0.6355, 28-31 at 0.640 (outside),
    # 32-34 at 0.6375: the tenth tap in the window is tap 34
    assert first == 34


def test_reproduce_sweep_taps_is_refused_outside_chapter_3(tmp_path):
    r = cli("reproduce", "chapter4", "--sweep-taps", "650", "--no-run", "--runs", str(tmp_path))
    assert r.returncode != 0 and "--sweep-taps" in r.stderr and "Chapter 3" in r.stderr and "Traceback" not in r.stderr
