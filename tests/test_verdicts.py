"""The pages' verdict rules, claim type by claim type, on constructed inputs: each rule must change its
verdict when the two inputs of a comparison are swapped, or when a value moves past the resolution, and
no rule reads a rise as a peak or gives a verdict on an extrapolation."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from tapdem.ensemble import statistics
from tapdem.studies.reproduce import (AGREES, DISAGREES, MSD_RELATIVE_RESOLUTION, NOT_RESOLVED, NU_RESOLUTION,
                              RATIO_RESOLUTION, THESIS, Row, _dt_sensitivity, _msd_rows, _row_msd_ratio,
                              _row_msd_ratio_at_nu, _row_slower, _rows_chapter3, _row_branches_ordered, _row_vertical_over_lateral,
                              _row_alternating_jumps,
                              last_ordered_fraction, thesis_ci, verdict_peak,
                              verdict_sign, verdict_value)

D = 0.02  # the spheres' diameter [m]: the thesis MSD's unit


def _case(pour, nu, *, seeds=None, msd=None, gamma=3.0, source=None, source_tap=None, walls="periodic"):
    """A synthetic ensemble case, statistics as ensemble.h5's. ``msd``: (R, T, 3) thesis MSD per tap
    in units of 1e-7 d (converted to metres squared as the run files hold it)."""
    nu = np.asarray(nu, dtype=float)
    R, T = nu.shape
    values = {"solids_fraction": nu}
    if msd is not None:
        for j, ax in enumerate("xyz"):
            values[f"msd_{ax}"] = np.asarray(msd, dtype=float)[:, :, j] * D / 1e7
    mean, std, ci, count = statistics(nu)
    return SimpleNamespace(pour={"solids_fraction": np.asarray(pour, dtype=float)}, values=values,
                           mean={"solids_fraction": mean}, ci95={"solids_fraction": ci},
                           seeds=tuple(seeds or range(1, R + 1)), n_taps=np.full(R, T), taps=np.arange(1, T + 1),
                           source=source,
                           source_tap=source_tap, gamma=gamma, walls=walls, diameter=D,
                           scene=SimpleNamespace(dt=6.697e-6, radius=D / 2))


# ---------------------------------------------------------------------- values


def test_the_thesis_spread_becomes_the_ci_of_its_mean():
    assert thesis_ci(0.001, 5) == pytest.approx(2.7764451 * 0.001 / math.sqrt(5), rel=1e-6)


def test_a_value_combines_the_two_uncertainties_in_quadrature_not_by_their_sum():
    # off by 0.0015 with CI 0.0006 and the thesis's 0.001: within their sum (0.0016), outside
    # sqrt(0.0006^2 + 0.001^2) = 0.00117: a rule that adds them would call this an agreement
    assert verdict_value(0.617, 0.6185, 0.0006, tol=0.001, resolution=0.005)[0] == DISAGREES
    assert verdict_value(0.617, 0.6181, 0.0006, tol=0.001, resolution=0.005)[0] == AGREES


@pytest.mark.parametrize("thesis", [0.66, 19.86, 26.58])
def test_an_msd_value_moved_past_the_resolution_changes_its_verdict(thesis):
    res = MSD_RELATIVE_RESOLUTION * thesis
    assert MSD_RELATIVE_RESOLUTION <= 0.03  # half the 6 % time-step effect
    # a CI just inside the resolution agrees, just outside is not resolved
    assert verdict_value(thesis, thesis, 0.99 * res, tol=0.005, resolution=res)[0] == AGREES
    assert verdict_value(thesis, thesis, 1.01 * res, tol=0.005, resolution=res)[0] == NOT_RESOLVED
    # a true 6 % gap, measured with a CI at the resolution, is told apart from the thesis
    assert verdict_value(thesis, 1.06 * thesis, res, tol=0.005, resolution=res)[0] == DISAGREES


def test_the_thesis_spread_of_5_widens_the_comparison_by_its_ci_not_by_itself():
    from tapdem.studies.reproduce import _rows_nu0

    # 0.00123 off with a CI of ~2e-5: within t(0.975, 4) x 0.001 / sqrt(5) = 0.00124, outside the bare 0.001
    pour = 0.617 + 0.00123 + np.array([-1e-5, 0.0, 1e-5, 0.0, 0.0])
    assert _rows_nu0(_case(pour, np.zeros((5, 1))), "periodic").verdict[0] == AGREES
    assert _rows_nu0(_case(pour + 0.0002, np.zeros((5, 1))), "periodic").verdict[0] == DISAGREES


def test_a_poured_nu_a_resolution_away_disagrees_with_the_thesis_mean():
    from tapdem.studies.reproduce import _rows_nu0

    rng = np.random.default_rng(3)
    pour = 0.617 + rng.normal(0, 0.0004, 5)
    pour += 0.617 - pour.mean()
    assert _rows_nu0(_case(pour, np.zeros((5, 1))), "periodic").verdict[0] == AGREES
    assert _rows_nu0(_case(pour + NU_RESOLUTION / 2, np.zeros((5, 1))), "periodic").verdict[0] == DISAGREES


# ---------------------------------------------------------------------- ratios and signs: swapped inputs


def _msd_case(level_y, *, seeds=4, spread=0.002, walls="periodic", taps=60, pour=0.617):
    rng = np.random.default_rng(int(level_y * 100))
    msd = np.empty((seeds, taps, 3))
    msd[:, :, 0] = msd[:, :, 2] = 0.66
    msd[:, :, 1] = level_y * (1 + rng.normal(0, spread, (seeds, 1)))
    nu = np.full((seeds, taps), 0.63)
    return _case(np.full(seeds, pour), nu, msd=msd, walls=walls)


def test_a_ratio_row_changes_its_verdict_when_its_cases_are_swapped_or_the_gap_passes_the_resolution():
    t = THESIS["msd"]
    ratio = t["periodic_vertical"][1] / t["solid_vertical"][1]  # 1.34
    per, sol = _msd_case(26.58), _msd_case(26.58 / ratio, walls="solid")
    row = _row_msd_ratio("r", (per, "periodic_vertical", 1), (sol, "solid_vertical", 1))
    assert row.verdict[0] == AGREES
    swapped = _row_msd_ratio("r", (sol, "periodic_vertical", 1), (per, "solid_vertical", 1))
    assert swapped.verdict[0] == DISAGREES  # 0.75 against 1.34
    # 1.45 against 1.34, the gap the pages argue about: told apart at this resolution
    assert RATIO_RESOLUTION <= 0.05
    far = _msd_case(26.58 / 1.45 * 1.0, walls="solid")
    assert _row_msd_ratio("r", (per, "periodic_vertical", 1), (far, "solid_vertical", 1)).verdict[0] == DISAGREES


def test_a_sign_row_changes_its_verdict_when_its_cases_are_swapped():
    taps = np.arange(1, 61)
    rise = (1 - np.exp(-taps / 12.0)) / (1 - np.exp(-50 / 12.0))
    pour = np.full(4, 0.60) + np.arange(4) * 1e-4
    fast = _case(pour, pour[:, None] + (0.636 - pour[:, None]) * rise)
    slow = _case(pour, pour[:, None] + 0.5 * (0.636 - pour[:, None]) * rise
                 + np.random.default_rng(1).normal(0, 1e-4, (4, 60)))
    assert _row_slower(fast, slow, "rise").verdict[0] == AGREES
    assert _row_slower(slow, fast, "rise").verdict[0] == DISAGREES
    # "as fast or faster": a CI that reaches above 0 and stays within a resolution below it agrees; one
    # wholly below 0 disagrees; one wider than the resolution tells nothing
    assert verdict_sign(-0.03, 0.04, claim=">=", resolution=0.1)[0] == AGREES
    assert verdict_sign(-0.05, 0.04, claim=">=", resolution=0.1)[0] == DISAGREES
    assert verdict_sign(0.0, 0.11, claim=">=", resolution=0.1)[0] == NOT_RESOLVED
    # a CI wholly above 0 is "faster", which the claim allows, however wide; the same CI moved down
    # across 0 by more than the resolution tells nothing, and wholly below 0 disagrees
    assert verdict_sign(0.3, 0.2, claim=">=", resolution=0.1)[0] == AGREES
    assert verdict_sign(0.05, 0.2, claim=">=", resolution=0.1)[0] == NOT_RESOLVED
    assert verdict_sign(-0.3, 0.2, claim=">=", resolution=0.1)[0] == DISAGREES


# ---------------------------------------------------------------------- a peak is not a rise


def _sweep(levels, seeds=3, noise=2e-4, N=60):
    rng = np.random.default_rng(9)
    pour = 0.617 + rng.normal(0, 5e-4, seeds)  # one pour per seed, whatever the Gamma
    out = []
    for g, lv in levels.items():
        nu = pour[:, None] + (lv - 0.617) + rng.normal(0, noise, (seeds, N))
        out.append((g, _case(pour, nu, gamma=g)))
    return out


def test_a_sweep_that_rises_at_every_gamma_is_not_read_as_a_peak():
    rising = _sweep({2.0: 0.630, 3.0: 0.636, 4.0: 0.639, 5.0: 0.641})
    kind, why, value = verdict_peak(rising, 3.0, 60)
    assert kind == NOT_RESOLVED and "not yet a peak" in why and "top at Γ = 5" in value
    peaked = _sweep({2.0: 0.630, 3.0: 0.636, 4.0: 0.641, 5.0: 0.637})
    assert verdict_peak(peaked, 3.0, 60)[0] == AGREES
    falling = _sweep({2.0: 0.640, 3.0: 0.639, 4.0: 0.634, 5.0: 0.630})  # the peak is at or below 3
    assert verdict_peak(falling, 3.0, 60)[0] == DISAGREES
    # the same peak inside the noise: nothing is told
    vague = _sweep({2.0: 0.630, 3.0: 0.636, 4.0: 0.6362, 5.0: 0.6361}, noise=2e-3)
    assert verdict_peak(vague, 3.0, 60)[0] == NOT_RESOLVED


def test_the_chapter3_rows_judge_the_branches_and_the_peak_from_the_cases_given():
    pour = 0.617 + np.arange(3) * 1e-4
    N = 60
    base_nu = pour[:, None] + np.linspace(0.005, 0.019, N)
    base = _case(pour, base_nu, gamma=3.0)
    hi_nu = base_nu[:, -1:] + np.linspace(1e-4, 0.006, 6000)[None, :] + np.arange(3)[:, None] * 1e-5
    lo_nu = base_nu[:, -1:] + np.linspace(1e-4, 0.002, 6000)[None, :] + np.arange(3)[:, None] * 2e-5
    hi = _case(pour, hi_nu, gamma=3.25, source="base", source_tap=N)
    lo = _case(pour, lo_nu, gamma=2.75, source="base", source_tap=N)
    cases = {"base": base, "lo": lo, "hi": hi}
    ens = _Ens(cases)
    rows = _rows_chapter3(ens, ["base", "lo", "hi"], {})
    branch = [r for r in rows if r.quantity.startswith("branches:")][0]
    assert branch.verdict[0] == AGREES and branch.taps == "6000 of 6000"
    averaged = [r for r in rows if r.quantity.startswith("branches, averaged over their taps: ν")][0]
    assert averaged.verdict[0] == AGREES and averaged.realizations == "3 pairs"
    swapped = _rows_chapter3(_Ens({"base": base, "lo": hi, "hi": lo}), ["base", "lo", "hi"], {})
    assert [r for r in swapped if r.quantity.startswith("branches:")][0].verdict[0] == DISAGREES
    assert [r for r in swapped if r.quantity.startswith("branches, averaged over their taps: ν")][0].verdict[0] \
        == DISAGREES
    # the averaged statistic needs no 6000 taps: 60 taps of a clear difference decide it
    short = _rows_chapter3(_Ens({"base": base, "lo": _case(pour, lo_nu[:, :60], gamma=2.75, source="base",
                                                               source_tap=N),
                                 "hi": _case(pour, hi_nu[:, :60] + 0.002, gamma=3.25, source="base",
                                             source_tap=N)}), ["base", "lo", "hi"], {})
    assert [r for r in short if r.quantity.startswith("branches:")][0].verdict[0] == NOT_RESOLVED
    assert [r for r in short if r.quantity.startswith("branches, averaged over their taps: ν")][0].verdict[0] \
        == AGREES


def test_the_peak_row_is_judged_where_two_realizations_of_every_gamma_reached_650_taps():
    """Fig. 3.1's campaign takes two realizations per Γ from the base up to 650 taps while the base's
    third realization, the branches and the Γ = 2 sweep stay at the branch point: the peak row is
    judged after 650 taps over the realizations there (a peak at Γ = 4 agrees), not at the common
    60; with one Γ = 4 realization short of 650 it falls back to the taps both reached (not resolved:
    60 of 650)."""
    from tapdem.studies.reproduce import _peak_taps

    rng = np.random.default_rng(5)
    pour = 0.617 + rng.normal(0, 5e-4, 3)
    T, B = 650, 60
    late = {3.0: 0.640, 4.0: 0.645, 5.0: 0.641}

    def grown(g, seeds, reach):
        t = np.arange(1, T + 1)
        nu = pour[:seeds, None] + (late[g] - 0.617) * (1 - np.exp(-t / 100.0)) + rng.normal(0, 2e-4, (seeds, T))
        for r, n in enumerate(reach):
            nu[r, n:] = np.nan
        c = _case(pour[:seeds], nu, gamma=g)
        c.n_taps = np.array(reach)
        return c

    base = grown(3.0, 3, [T, T, B])
    branch = base.values["solids_fraction"][:, B - 1:B] + np.linspace(1e-4, 0.002, B)[None, :]
    cases = {"base": base,
             "lo": _case(pour, branch, gamma=2.75, source="base", source_tap=B),
             "hi": _case(pour, branch + 1e-3, gamma=3.25, source="base", source_tap=B),
             "g2": _case(pour[:2], pour[:2, None] + np.full((2, B), 0.01), gamma=2.0),
             "g4": grown(4.0, 2, [T, T]), "g5": grown(5.0, 2, [T, T])}
    names = ["base", "lo", "hi", "g2", "g4", "g5"]
    peak = [r for r in _rows_chapter3(_Ens(cases), names, {}) if r.quantity.startswith("ν(Γ) after N taps peaks")][0]
    assert peak.taps == "N = 650 of 650" and peak.realizations == "2 + 2 + 2", peak
    assert peak.verdict[0] == AGREES and "top at Γ = 4" in peak.value, peak
    assert _peak_taps([(3.0, base), (4.0, cases["g4"])]) == T
    cases["g4"] = grown(4.0, 2, [T, 400])
    peak = [r for r in _rows_chapter3(_Ens(cases), names, {}) if r.quantity.startswith("ν(Γ) after N taps peaks")][0]
    assert peak.taps == "N = 400 of 650" and peak.verdict[0] == NOT_RESOLVED, peak


def test_the_fig31_row_judges_the_ensemble_at_tapdems_protocol_by_the_peak_rule_and_only_at_650_taps():
    """``tapdem reproduce fig31``'s row on Chapter 3's page: Γ = 3, 4 and 5 paired by pour. A maximum at
    Γ = 4 clear of both neighbours agrees at 650 taps; the same Gammas with the levels of 4 and 5
    swapped (a rise) are not resolved, never a peak; falling above 3 disagrees; 400 taps of the peak
    are not resolved (400 of 650); no ensemble, or one Γ alone, is not resolved and says what to run."""
    from tapdem.studies.reproduce import FIG31_ROW, _row_fig31

    rng = np.random.default_rng(8)
    pour = 0.60 + rng.normal(0, 5e-4, 2)

    def ens(levels, T=650):
        t = np.arange(1, T + 1)
        out = {}
        for g, late in levels.items():
            nu = pour[:, None] + (late - 0.60) * (1 - np.exp(-t / 80.0)) + rng.normal(0, 2e-4, (2, T))
            out[f"periodic_vertical_G{g:g}"] = _case(pour, nu, gamma=g)
        return _Ens(out)

    peak = _row_fig31(ens({3.0: 0.640, 4.0: 0.645, 5.0: 0.641}), 3.0)
    assert peak.quantity.startswith(FIG31_ROW) and peak.taps == "N = 650 of 650" and peak.realizations == "2 + 2 + 2"
    assert peak.verdict[0] == AGREES and "top at Γ = 4" in peak.value, peak
    rise = _row_fig31(ens({3.0: 0.640, 4.0: 0.641, 5.0: 0.645}), 3.0)
    assert rise.verdict[0] == NOT_RESOLVED and "not yet a peak" in rise.verdict[1], rise
    fall = _row_fig31(ens({3.0: 0.645, 4.0: 0.640, 5.0: 0.636}), 3.0)
    assert fall.verdict[0] == DISAGREES, fall
    early = _row_fig31(ens({3.0: 0.640, 4.0: 0.645, 5.0: 0.641}, T=400), 3.0)
    assert early.verdict == (NOT_RESOLVED, "400 of the 650 taps it needs"), early
    for none in (None, ens({3.0: 0.640})):
        row = _row_fig31(none, 3.0)
        assert row.verdict[0] == NOT_RESOLVED and "tapdem reproduce fig31" in row.verdict[1], row


def test_the_vertical_over_lateral_row_needs_more_than_a_magnitude():
    """Fig. 4.3's "over a magnitude larger": MSD_y 40 times the lateral agrees, 8 times disagrees, 10
    times within the realizations' noise is not resolved, and the larger lateral component is
    the one compared (a bed whose z moves as much as y disagrees though its x is tiny)."""
    def case(y, x, z, spread=0.01):
        yr = y * (1 + spread * np.array([-1.5, -0.5, 0.5, 1.5]))   # the realizations' MSD_y
        msd = np.stack([np.full((4, 60), x), np.repeat(yr[:, None], 60, axis=1), np.full((4, 60), z)], axis=2)
        return _case(np.full(4, 0.6), np.full((4, 60), 0.62), msd=msd)

    assert _row_vertical_over_lateral(case(28.0, 0.7, 0.7), "w").verdict[0] == AGREES
    assert _row_vertical_over_lateral(case(5.6, 0.7, 0.7), "w").verdict[0] == DISAGREES
    assert _row_vertical_over_lateral(case(7.2, 0.7, 0.7, spread=0.3), "w").verdict[0] == NOT_RESOLVED
    assert _row_vertical_over_lateral(case(28.0, 0.1, 7.0), "w").verdict[0] == DISAGREES


def test_the_alternating_jumps_row_reads_each_tap_s_direction():
    """Fig. 5.3's "larger jumps and smaller jumps": MSD_x 12 times larger at the horizontal taps (and
    MSD_y at the vertical ones) agrees; the directions swapped (the larger jumps at the other taps)
    disagrees; no alternation within the realizations' noise is not resolved; and the direction is
    read from each tap, so a realization whose taps start horizontal is judged by its own taps."""
    def case(x_h, x_v, y_h, y_v, *, first=1, spread=0.02):
        T = 60
        direction = np.array([[first if t % 2 == 0 else 3 - first for t in range(T)] for _ in range(4)], float)
        noise = 1 + spread * np.array([-1.5, -0.5, 0.5, 1.5])[:, None]   # the realizations' own levels,
        hor = direction == 2                                              # opposite at the two directions
        x = np.where(hor, x_h * noise, x_v * noise[::-1])
        y = np.where(hor, y_h * noise, y_v * noise[::-1])
        c = _case(np.full(4, 0.6), np.full((4, T), 0.615), msd=np.stack([x, y, np.full((4, T), 0.6)], axis=2))
        c.values["direction"] = direction
        return c

    assert [_row_alternating_jumps(case(8.5, 0.7, 3.0, 20.0), ax).verdict[0] for ax in "xy"] == [AGREES, AGREES]
    assert [_row_alternating_jumps(case(8.5, 0.7, 3.0, 20.0, first=2), ax).verdict[0] for ax in "xy"] \
        == [AGREES, AGREES]
    assert [_row_alternating_jumps(case(0.7, 8.5, 20.0, 3.0), ax).verdict[0] for ax in "xy"] == [DISAGREES, DISAGREES]
    assert _row_alternating_jumps(case(1.0, 1.0, 5.0, 5.0, spread=0.2), "x").verdict[0] == NOT_RESOLVED
    short = case(8.5, 0.7, 3.0, 20.0)
    short.n_taps = np.full(4, 30)
    assert _row_alternating_jumps(short, "x").verdict[0] == NOT_RESOLVED   # fewer taps than the MSD rows need


def test_the_ordered_fraction_row_pairs_the_branches_at_one_tap():
    """The branch claim of section 3.2 by the ordered fraction: a clear excess at 3.25 agrees, the
    two branches swapped disagree, an excess inside the pairs' noise is not resolved, and a pair
    whose branches stopped at different taps is left out (two pairs left are still a CI, one is
    not)."""
    hi = {1: (60, 0.040), 2: (60, 0.045), 3: (60, 0.050)}
    lo = {1: (60, 0.030), 2: (60, 0.034), 3: (60, 0.041)}
    row = _row_branches_ordered(hi, lo)
    assert row.verdict[0] == AGREES and row.realizations == "3 pairs" and row.taps == "60 of 6000"
    assert _row_branches_ordered(lo, hi).verdict[0] == DISAGREES
    noisy = {1: (60, 0.045), 2: (60, 0.030), 3: (60, 0.043)}
    assert _row_branches_ordered(noisy, lo).verdict[0] == NOT_RESOLVED
    uneven = {**lo, 3: (80, 0.041)}
    assert _row_branches_ordered(hi, uneven).realizations == "2 pairs"
    one = _row_branches_ordered(hi, {1: (60, 0.03), 2: (70, 0.03)})
    assert one.verdict[0] == NOT_RESOLVED and one.value == "n/a"


def test_the_ordered_fraction_is_read_from_each_realizations_last_checkpoint(tmp_path):
    """From a run file's last checkpoint: its tap, and the fraction of a poured and tapped bed of 32
    spheres in a periodic box 4 d wide (two square layers: ordered throughout); a realization
    without a run file is left out."""
    import tapdem
    from tapdem.experiment import Run, RunOptions

    sc = tapdem.Scene(n_particles=32, box=(0.08, 0.4, 0.08), lateral_walls="periodic", seed=2)
    path = tmp_path / "seed2.h5"
    with Run.create(sc, path, options=RunOptions(snapshot_every=0)) as run:
        run.run(1)

    class Case:
        seeds = (2, 5)
        runs = (str(path), str(tmp_path / "seed5.h5"))

    got = last_ordered_fraction(Case)
    assert list(got) == [2] and got[2][0] == 1 and got[2][1] == 1.0


class _Ens:
    def __init__(self, cases):
        self._c = cases
        self.cases = tuple(cases)

    def __getitem__(self, k):
        return self._c[k]


# ---------------------------------------------------------------------- equal nu: no verdict on an extrapolation


def _nu_msd_case(walls, nu0, rate, a, b, taps=60, seed=11, noise=1e-3):
    rng = np.random.default_rng(seed)
    pour = nu0 + rng.normal(0, 5e-4, 4)
    nu = pour[:, None] + rate * np.arange(1, taps + 1)
    before = np.concatenate([pour[:, None], nu[:, :-1]], axis=1)
    y = a + b * before + rng.normal(0, noise, nu.shape)
    msd = np.stack([y * 0.03, y, y * 0.03], axis=2)
    return _case(pour, nu, msd=msd, walls=walls)


def test_an_equal_nu_row_gives_no_verdict_beyond_the_nu_a_case_reached():
    per = _nu_msd_case("periodic", 0.617, 4e-4, 10.0, 30.0)  # reaches 0.636
    a_sol, b_sol = -30.0, 80.0
    within = _nu_msd_case("solid", 0.600, 8e-4, a_sol, b_sol, seed=12)  # reaches 0.648: 0.636 inside
    beyond = _nu_msd_case("solid", 0.589, 4e-4, a_sol, b_sol, seed=13)  # ends at 0.613
    r_in = _row_msd_ratio_at_nu("r", (per, "periodic_vertical", 1), (within, "solid_vertical", 1))
    r_out = _row_msd_ratio_at_nu("r", (per, "periodic_vertical", 1), (beyond, "solid_vertical", 1))
    assert r_in.verdict[0] == DISAGREES  # (10 + 30 * 0.636) / (-30 + 80 * 0.636) = 1.39 against 1.34, CI ~1e-4
    assert r_out.verdict[0] == NOT_RESOLVED and "extrapolation" in r_out.verdict[1]
    assert "extrapolated: solid from ν ≤ 0.61" in r_out.value
    # a noisy extrapolation is not resolved for the same reason, not for its CI
    noisy = _nu_msd_case("solid", 0.589, 4e-4, a_sol, b_sol, seed=14, noise=3.0)
    r_noisy = _row_msd_ratio_at_nu("r", (per, "periodic_vertical", 1), (noisy, "solid_vertical", 1))
    assert r_noisy.verdict[0] == NOT_RESOLVED and r_noisy.verdict[1].endswith("an extrapolation"), r_noisy.verdict


# ---------------------------------------------------------------------- one dt rule


def test_every_msd_cell_is_compared_at_one_time_step_and_the_page_says_what_the_other_would_give():
    c = _msd_case(19.86 * 6.697 / 6.3, walls="solid")  # a bed whose MSD is the thesis's at the thesis's dt
    row = THESIS["msd"]["solid_vertical"]
    rows = _msd_rows(c, row, "solid walls")
    assert not [r for r in rows if "thesis's dt" in r.quantity]  # no cell scaled on its own
    scaled = _msd_rows(c, row, "solid walls", dt_scale=6.3e-6 / 6.697e-6)
    y = [r for r in rows if r.quantity.startswith("MSD_y")][0]
    y_scaled = [r for r in scaled if r.quantity.startswith("MSD_y")][0]
    assert y.verdict[0] == DISAGREES and y_scaled.verdict[0] == AGREES
    # the same scale for every case, whatever its walls
    k = 6.3e-6 / 6.697e-6
    for label in ("periodic walls (Table 4.1)", "solid walls (Table 4.1)", "horizontal taps (Table 5.1)"):
        a, b = _msd_rows(c, row, label), _msd_rows(c, row, label, dt_scale=k)
        for ra, rb in zip(a, b):
            assert float(rb.value.split(" ± ")[0]) == pytest.approx(k * float(ra.value.split(" ± ")[0]), abs=0.011)
    line = _dt_sensitivity(rows, scaled, SimpleNamespace(dt=6.697e-6, steps_per_collision=40,
                                                          normal_stiffness=2.8e5, restitution=0.9, radius=0.01,
                                                          density=5026.0))
    n_agree = sum(r.verdict[0] == AGREES for r in rows)
    n_agree_scaled = sum(r.verdict[0] == AGREES for r in scaled)
    assert f"{n_agree} of the 4 MSD cells agree" in line and f"{n_agree_scaled} would agree" in line
    assert isinstance(rows[0], Row)


# ---------------------------------------------------------------------- matched nu: the thesis's state


def test_the_msd_at_matched_nu_averages_only_the_taps_at_that_state():
    from tapdem.studies.reproduce import _row_msd_at_nu, _row_msd_ratio_matched, msd_at_nu

    per = _nu_msd_case("periodic", 0.617, 4e-4, 10.0, 30.0, taps=80)  # passes 0.636 near tap 48
    m, n = msd_at_nu(per, 1, 0.636, half_width=0.002)
    assert (n >= 10).all()
    np.testing.assert_allclose(m, 10.0 + 30.0 * 0.636, atol=0.01)  # the line's value in the window
    slow = _nu_msd_case("solid", 0.589, 4e-4, -30.0, 80.0, taps=60)  # ends at 0.613: never at 0.636
    row = _row_msd_at_nu(slow, 19.86, 1, "solid walls")
    assert row.verdict[0] == NOT_RESOLVED and "has not reached" in row.verdict[1]
    there = _nu_msd_case("solid", 0.600, 4e-4, -29.1, 80.0, taps=120)  # reaches 0.636 near tap 90
    # at nu = 0.636 this bed moves -29.1 + 80 * 0.636 = 21.78: 10 % above 19.86, told apart
    assert _row_msd_at_nu(there, 19.86, 1, "solid walls").verdict[0] == DISAGREES
    ok = _row_msd_ratio_matched("r", (per, "periodic_vertical", 1), (there, "solid_vertical", 1))
    assert ok.value.startswith(f"{(10.0 + 30.0 * 0.636) / 21.78:.2f}")  # 1.33 against 26.58 / 19.86 = 1.34
    assert ok.verdict[0] == AGREES
    swapped = _row_msd_ratio_matched("r", (there, "periodic_vertical", 1), (per, "solid_vertical", 1))
    assert swapped.verdict[0] == DISAGREES and ok.verdict[0] != swapped.verdict[0]


def test_the_chapter5_rows_follow_their_cases_and_the_percent_row_its_resolution():
    from tapdem.studies.reproduce import _rows_chapter5

    rng = np.random.default_rng(21)
    pour = 0.589 + rng.normal(0, 5e-4, 4)
    T = 60
    taps = np.arange(1, T + 1)

    def case(totals_y, frac, gamma=3.0):
        msd = np.empty((4, T, 3))
        msd[:, :, 0], msd[:, :, 2] = totals_y[0], 0.66
        msd[:, :, 1] = totals_y[1] * (1 + rng.normal(0, 0.002, (4, 1)))
        nu = pour[:, None] + frac * (0.636 - pour[:, None]) * taps / 50
        c = _case(pour, nu, msd=msd, gamma=gamma, walls="solid")
        c.values["direction"] = np.tile(np.arange(T) % 2 + 1.0, (4, 1))   # as the alternating taps' series
        return c

    ver = case((0.69, 19.72), 0.6)
    hor = case((8.51, 3.18), 0.3)
    alt = case((5.49, 10.85), 0.6)  # total 12.18 (the table's), 38 % below the vertical taps' 19.74
    per = case((0.66, 26.58), 1.0)
    ens = _Ens({"v": ver, "h": hor, "a": alt})
    rows = {r.quantity: r for r in _rows_chapter5(ens, ["v", "h", "a"], {"chapter4": _Ens({"periodic_vertical_G3": per})})}
    less = [r for q, r in rows.items() if q.startswith("total MSD of alternating taps below vertical")][0]
    assert less.verdict[0] == AGREES
    slower = [r for q, r in rows.items() if q.startswith("densification, vertical − horizontal")][0]
    assert slower.verdict[0] == AGREES
    # the two directions swapped: the vertical taps are now the slow ones, and the alternating taps
    # lie 60 % above the "vertical" ones: both rows turn
    ens2 = _Ens({"v": hor, "h": ver, "a": alt})
    rows2 = {r.quantity: r for r in _rows_chapter5(ens2, ["v", "h", "a"], {"chapter4": _Ens({"periodic_vertical_G3": per})})}
    assert [r for q, r in rows2.items() if q.startswith("densification, vertical − horizontal")][0].verdict[0] == DISAGREES
    assert [r for q, r in rows2.items() if q.startswith("total MSD of alternating taps below")][0].verdict[0] == DISAGREES
    # 5 points off the thesis's 38 %, beyond the 3-point resolution: disagrees
    alt_far = case((5.49, 9.70), 0.6)
    rows3 = {r.quantity: r for r in _rows_chapter5(_Ens({"v": ver, "h": hor, "a": alt_far}), ["v", "h", "a"],
                                                   {"chapter4": _Ens({"periodic_vertical_G3": per})})}
    assert [r for q, r in rows3.items() if q.startswith("total MSD of alternating taps below")][0].verdict[0] == DISAGREES


def test_a_same_or_apart_claim_is_symmetric_and_turns_at_the_resolution():
    """verdict_same: "the same" agrees only when the whole CI of the difference lies within ± the
    resolution, and disagrees when it lies wholly beyond it; "apart" the other way round. Swapping
    the two quantities (the sign of the difference) changes nothing, by design; moving the
    difference past the resolution changes the verdict."""
    from tapdem.studies.reproduce import verdict_same

    r = NU_RESOLUTION
    for sign in (1, -1):
        assert verdict_same(sign * 0.002, 0.002, resolution=r)[0] == AGREES
        assert verdict_same(sign * 0.002, 0.002, resolution=r, claim="apart")[0] == DISAGREES
        assert verdict_same(sign * 0.009, 0.002, resolution=r)[0] == DISAGREES
        assert verdict_same(sign * 0.009, 0.002, resolution=r, claim="apart")[0] == AGREES
        assert verdict_same(sign * 0.005, 0.002, resolution=r)[0] == NOT_RESOLVED  # the CI reaches across
    assert verdict_same(0.0, 0.006, resolution=r)[0] == NOT_RESOLVED  # too wide to tell
    assert verdict_same(0.0, 0.001, resolution=r, taps=30, taps_needed=60)[0] == NOT_RESOLVED


def test_the_alternating_and_vertical_taps_cross_at_tap_60_then_part():
    """§5.2, Fig. 5.2: the same ν after tap 60, apart after the last common tap. Constructed from
    the same pours: alternating ν equal to the vertical one at tap 60 and 0.01 above by tap 200
    agrees on both rows; together to tap 200 disagrees on the second; together only to tap 120 is
    not resolved (of the thesis's 200); 0.01 apart already at tap 60 disagrees on the first."""
    from tapdem.studies.reproduce import _rows_alternating_crossing

    rng = np.random.default_rng(4)
    pour = 0.588 + rng.normal(0, 5e-4, 4)
    t = np.arange(1, 201)
    base = pour[:, None] + 0.03 * (1 - np.exp(-t / 80.0))
    ver = _case(pour, base + rng.normal(0, 3e-4, base.shape), walls="solid")

    def alt(offset, T=200):
        nu = base + offset[None, :] + rng.normal(0, 3e-4, base.shape)
        return _case(pour, nu[:, :T], walls="solid")

    def verdicts(a, v=ver):
        return [r.verdict[0] for r in _rows_alternating_crossing(a, v)]

    parting = np.clip((t - 60) / 140.0, 0, None) * 0.01
    assert verdicts(alt(parting)) == [AGREES, AGREES]
    assert verdicts(alt(np.zeros(200))) == [AGREES, DISAGREES]
    assert verdicts(alt(np.zeros(200), T=120)) == [AGREES, NOT_RESOLVED]
    assert verdicts(alt(np.full(200, 0.01))) == [DISAGREES, AGREES]
    assert verdicts(alt(np.zeros(200), T=60)) == [AGREES, NOT_RESOLVED]


def test_alternating_slightly_higher_is_judged_as_higher_not_as_the_same():
    """§5.2, Fig. 5.2: alternating ν "slightly higher" than vertical, judged on each pour's difference
    averaged over taps 11 to the last both reached (> 0). Constructed from the same pours: 0.002
    above agrees; the two swapped disagrees; the same ν is not resolved, where the "as fast or
    faster" row, which the census used for this claim before, read the same rise as agreeing; and
    fewer than 11 common taps give no verdict."""
    from tapdem.studies.reproduce import _row_alternating_higher

    rng = np.random.default_rng(7)
    pour = 0.588 + rng.normal(0, 5e-4, 4)
    t = np.arange(1, 61)
    base = pour[:, None] + 0.03 * (1 - np.exp(-t / 80.0))

    def case(offset, T=60):
        return _case(pour, (base + offset + rng.normal(0, 3e-4, base.shape))[:, :T], walls="solid")

    ver = case(0.0)
    higher = case(0.002)
    assert _row_alternating_higher(higher, ver).verdict[0] == AGREES
    assert _row_alternating_higher(ver, higher).verdict[0] == DISAGREES
    assert _row_alternating_higher(case(0.0), ver).verdict[0] == NOT_RESOLVED
    assert _row_alternating_higher(case(0.002, T=10), ver).verdict[0] == NOT_RESOLVED
