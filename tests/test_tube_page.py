"""``tapdem reproduce tube`` (tapdem.studies.tube): its cases, and its two verdicts computed on
constructed ensembles whose answers are known (a ramp whose way down lies above its way up, or
below; ν(t) drawn from the logarithmic law or from the stretched exponential)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import REPO
from tapdem.analysis.fits import KNIGHT, KWW
from tapdem.studies import tube


def test_the_cases_are_knights_tube_at_the_chosen_intensities():
    specs, sc, scene = tube.tube_specs("thesis", inputs=str(REPO / "inputs"))
    assert (scene.container, scene.lateral_walls, scene.tap_waveform) == ("cylinder", "solid-moving", "full-sine")
    assert scene.n_particles == 3456 and 2 * scene.container_radius / (2 * scene.radius) == pytest.approx(9.4)
    assert scene.tap_frequency == pytest.approx(30.0 * math.sqrt(0.002 / 0.02), rel=1e-4)
    # tapdem's protocol, the knobs validated on the thesis bed: p = 20, relaxation until the bulk is at rest
    assert scene.steps_per_collision == 20 and scene.sleep_speed == 0.0
    const, ramp = specs
    for spec in specs:
        assert all(c.options.relax.mode == "rest" and c.options.relax.rest_region == 0.8 for c in spec.cases)
    assert [c.gamma for c in const.cases] == list(tube.GAMMAS)
    assert all(c.taps == sc.taps == 300 for c in const.cases) and len(const.seeds) == sc.realizations == 2
    steps = ramp.cases[0].options.gamma_steps
    gammas = [g for g, _ in steps]
    assert gammas[0] == 1.0 and max(gammas) == 6.0 and gammas[-1] == 1.0 and len(gammas) == 21
    assert all(n == sc.taps_per_step for _, n in steps)
    # the ramp's paired verdicts need a t(0.975, n - 1) short of 12.7: three realizations, seeds 1-3
    assert ramp.seeds == (1, 2, 3) and sc.ramp_realizations == 3
    assert tube.tube_specs("thesis", inputs=str(REPO / "inputs"), realizations=4)[0][1].seeds == (1, 2, 3, 4)
    small, _, sscene = tube.tube_specs("small", inputs=str(REPO / "inputs"))
    assert sscene.n_particles == 150 and sscene.container == "cylinder"
    with pytest.raises(Exception, match="bed"):
        tube.tube_specs("huge", inputs=str(REPO / "inputs"))


def _ramp_case(offset: float, slope_down: float, realizations: int = 3, k: int = 2):
    """A ramp case: Γ 1..6..1 by 0.5, k taps per step; ν = 0.60 + 0.005 Γ on the way up and
    offset + slope_down (Γ - 6) + 0.63 on the way down, each realization shifted by a little noise."""
    steps = tuple((g, k) for g in [1 + 0.5 * i for i in range(11)] + [6 - 0.5 * i for i in range(1, 11)])
    rng = np.random.default_rng(2)
    cols = []
    for i, (g, n) in enumerate(steps):
        v = 0.60 + 0.005 * g if i <= 10 else 0.63 + offset + slope_down * (g - 6)
        cols += [v] * n
    base = np.array(cols)
    values = base[None, :] + rng.normal(0, 2e-4, (realizations, base.size))
    return SimpleNamespace(gamma_steps=steps, values={"solids_fraction": values})


def test_branch_table_pairs_each_gamma_up_and_down():
    case = _ramp_case(offset=0.0, slope_down=-0.002)
    rows = tube.branch_table(case)
    assert [r["gamma"] for r in rows] == [1 + 0.5 * i for i in range(11)]
    r1 = rows[0]                      # Gamma = 1: up at 0.605, down at 0.63 - 0.002 * (1 - 6) = 0.64
    assert r1["up"][0] == pytest.approx(0.605, abs=1e-3) and r1["down"][0] == pytest.approx(0.64, abs=1e-3)
    assert r1["diff"][0] == pytest.approx(0.035, abs=1e-3) and r1["diff"][2] == 3
    assert rows[-1]["tap_down"] is None          # the peak is visited once
    m, ci, n = tube.down_slope(case)
    assert m == pytest.approx(-0.002, abs=2e-4) and n == 3
    m2, _, _ = tube.down_slope(_ramp_case(offset=0.0, slope_down=+0.002))
    assert m2 == pytest.approx(0.002, abs=2e-4)


def _const_case(law, params, taps=300, realizations=4, sigma=1e-4, seed=4):
    t = np.arange(1, taps + 1, dtype=float)
    rng = np.random.default_rng(seed)
    truth = law.evaluate(t, **params)
    values = truth[None, :] + rng.normal(0, sigma, (realizations, taps))
    mean, std = values.mean(0), values.std(0, ddof=1)
    ci = 3.182 * std / math.sqrt(realizations)
    return SimpleNamespace(taps=t.astype(int), seeds=tuple(range(realizations)), values={"solids_fraction": values},
                           mean={"solids_fraction": mean}, std={"solids_fraction": std},
                           ci95={"solids_fraction": ci}, count={"solids_fraction": np.full(taps, realizations)},
                           pour={"solids_fraction": np.full(realizations, params["nu_0"])}, name="c")


class _Ens(dict):
    @property
    def cases(self):
        return tuple(self)


def _page(tmp_path, const_law, const_params, ramp_offset):
    specs, sc, _ = tube.tube_specs("small", inputs=str(REPO / "inputs"))
    ens = _Ens({c.name: _const_case(const_law, const_params, seed=3 + i) for i, c in enumerate(specs[0].cases)})
    ens[specs[1].cases[0].name] = _ramp_case(offset=ramp_offset, slope_down=-0.002)
    path = tube.write_page(ens, ens, specs, sc, bed="small", out=str(tmp_path), source="constructed")
    return open(path).read()


def test_page_verdicts_follow_the_constructed_data(tmp_path):
    """Data from the logarithmic law: the relaxation rows say it is the best law (agrees) or cannot
    be told apart (not resolved), never disagrees; from the stretched exponential: never agrees.
    A way down 0.02 above the way up: every Γ of the branch agrees; 0.05 below: disagrees; the
    slope down −0.002 per unit Γ: agrees. Seen to fail with the branch's down and up swapped and
    with the slope's sign reversed in the verdict."""
    knight = dict(nu_inf=0.66, nu_0=0.60, beta=0.8, tau=3.0)
    text = _page(tmp_path, KNIGHT, knight, ramp_offset=0.02)
    rows = [ln for ln in text.splitlines() if ln.startswith("| ") and ln.count("|") == 10
            and ln.split("|")[1].strip() in ("1.5", "3", "6")]
    assert len(rows) == 3 and all("disagrees" not in r for r in rows), rows
    branch = [ln for ln in text.splitlines() if ln.startswith("| ") and "down ≥ up" not in ln
              and ln.count("|") == 6 and ln.split("|")[1].strip().replace(".", "").isdigit()]
    assert len(branch) == 11
    assert all(r.rstrip().endswith("**agrees** |") for r in branch[:-1]), branch
    assert "falls as Γ rises" in text and text.count("**agrees**.") == 1
    assert "(tube_nu.png)" in text and (tmp_path / "tube_nu.png").stat().st_size > 10_000
    kww = dict(nu_inf=0.66, nu_0=0.60, tau=30.0, beta=0.5)
    text2 = _page(tmp_path, KWW, kww, ramp_offset=-0.05)
    rows2 = [ln for ln in text2.splitlines() if ln.startswith("| ") and ln.count("|") == 10
             and ln.split("|")[1].strip() in ("1.5", "3", "6")]
    assert all("**agrees**" not in r for r in rows2), rows2
    branch2 = [ln for ln in text2.splitlines() if ln.startswith("| ") and ln.count("|") == 6
               and ln.split("|")[1].strip().replace(".", "").isdigit()]
    assert sum("**disagrees**" in r for r in branch2) >= 9, branch2


def test_a_short_relaxation_gets_no_verdict_on_the_laws(tmp_path, monkeypatch):
    """Fewer taps than TAPS_NEEDED: not resolved, whatever law wins (a 12-tap ensemble once read as
    'disagrees'); the same data at 300 taps get a verdict."""
    knight = dict(nu_inf=0.66, nu_0=0.60, beta=0.8, tau=3.0)
    specs, sc, _ = tube.tube_specs("small", inputs=str(REPO / "inputs"))

    def page(taps):
        ens = _Ens({c.name: _const_case(KNIGHT, knight, taps=taps, seed=3 + i) for i, c in enumerate(specs[0].cases)})
        ens[specs[1].cases[0].name] = _ramp_case(offset=0.02, slope_down=-0.002)
        text = open(tube.write_page(ens, ens, specs, sc, bed="small", out=str(tmp_path), source="c")).read()
        return [ln for ln in text.splitlines() if ln.startswith("| ") and ln.count("|") == 10
                and ln.split("|")[1].strip() in ("1.5", "3", "6")]

    short = page(tube.TAPS_NEEDED - 1)
    assert all(f"a verdict on the laws needs {tube.TAPS_NEEDED}" in r for r in short), short
    assert not any(f"needs {tube.TAPS_NEEDED}" in r for r in page(300))


def test_a_campaign_still_running_gets_a_page(tmp_path):
    """One realization of a case 29 taps in, the other not begun (as the thesis-size campaign at the
    end of a session), and the ramp not begun: the page is written, that row not resolved, and no
    fit is attempted on taps that one realization alone has reached. Seen to fail (the page
    stopped with 'need at least 6 points to fit') before the rows took only the taps two
    realizations reached."""
    knight = dict(nu_inf=0.66, nu_0=0.60, beta=0.8, tau=3.0)
    specs, sc, _ = tube.tube_specs("small", inputs=str(REPO / "inputs"))
    one = _const_case(KNIGHT, knight, taps=29, realizations=2, seed=5)
    one.values["solids_fraction"][1] = np.nan
    one.count["solids_fraction"][:] = 1
    one.std["solids_fraction"][:] = np.nan
    ens = _Ens({specs[0].cases[0].name: one})
    text = open(tube.write_page(ens, ens, specs, sc, bed="small", out=str(tmp_path), source="c")).read()
    row = [ln for ln in text.splitlines() if ln.startswith("| 1.5 |")][0]
    assert "0 taps reached by all 2 realizations" in row and "**not resolved**" in row
    assert "not attempted** (no ramp runs)" in text


def test_the_page_names_its_ensemble_without_the_machine_s_paths(tmp_path, monkeypatch):
    """The page says where its numbers came from as the repository sees it (relative to the
    working directory, the repository root), never an absolute path of the machine it ran on."""
    specs, sc, _ = tube.tube_specs("small", inputs=str(REPO / "inputs"))
    ens = _Ens({c.name: _const_case(KNIGHT, dict(nu_inf=0.66, nu_0=0.60, beta=0.8, tau=3.0), seed=3 + i)
                for i, c in enumerate(specs[0].cases)})
    ens[specs[1].cases[0].name] = _ramp_case(offset=0.02, slope_down=-0.002)
    monkeypatch.chdir(tmp_path)
    inside = tmp_path / "reproduce-runs" / "tube"
    text = open(tube.write_page(ens, ens, specs, sc, bed="small", out=str(tmp_path), source=str(inside))).read()
    assert "from `reproduce-runs/tube`" in text and str(tmp_path) not in text
    text = open(tube.write_page(ens, ens, specs, sc, bed="small", out=str(tmp_path),
                                source="/elsewhere/scratch/tube-small")).read()
    assert "/elsewhere" not in text and "from `tube-small`" in text


def test_cases_and_seeds_choose_the_tube_runs_and_the_chapters_knobs_are_refused():
    """``tapdem reproduce tube --seeds 2`` runs the second realization of every case alone (the way
    a campaign gets its second realization's first taps before the first one's last), ``--cases``
    one case; a case that is not the tube's, and Chapter 3's ``--then-taps``/``--sweep-taps``,
    are refused, naming themselves, instead of being ignored (as they were before: the tube's main
    ran every spec whatever --seeds said)."""
    from tapdem.errors import InputError

    specs, _, _ = tube.tube_specs("thesis", inputs=str(REPO / "inputs"))
    none = SimpleNamespace(cases=None, seeds=None, then_taps=None, sweep_taps=None)
    assert tube.run_selection(specs, none) == specs
    two = tube.run_selection(specs, SimpleNamespace(**{**vars(none), "seeds": [2]}))
    assert [sp.seeds for sp in two] == [(2,), (2,)]
    assert [[c.name for c in sp.cases] for sp in two] == [[c.name for c in sp.cases] for sp in specs]
    ramp = specs[1].cases[0].name
    only = tube.run_selection(specs, SimpleNamespace(**{**vars(none), "cases": [ramp]}))
    assert [[c.name for c in sp.cases] for sp in only] == [[ramp]] and only[0].seeds == (1, 2, 3)
    third = tube.run_selection(specs, SimpleNamespace(**{**vars(none), "seeds": [3]}))  # the ramp's alone
    assert [[c.name for c in sp.cases] for sp in third] == [[ramp]] and third[0].seeds == (3,)
    with pytest.raises(InputError, match="cases: solid_vertical_G3: not a case"):
        tube.run_selection(specs, SimpleNamespace(**{**vars(none), "cases": ["solid_vertical_G3"]}))
    with pytest.raises(InputError, match="seeds: 4: "):
        tube.run_selection(specs, SimpleNamespace(**{**vars(none), "seeds": [4]}))
    for flag in ("then_taps", "sweep_taps"):
        with pytest.raises(InputError, match="--" + flag.replace("_", "-") + ": only for Chapter 3"):
            tube.run_selection(specs, SimpleNamespace(**{**vars(none), flag: 600}))


def test_the_laws_are_judged_on_the_taps_every_realization_reached(tmp_path):
    """One realization 150 taps in, the other 60 (the second realization catching up): the row
    gives the 60 both reached (and the longest), ν at tap 60 over both, and no verdict on the laws,
    which need TAPS_NEEDED taps of the ensemble; the longer realization's taps do not count. Seen
    to fail when the tap count was the longest realization's (a verdict given on 60 common taps)."""
    knight = dict(nu_inf=0.66, nu_0=0.60, beta=0.8, tau=3.0)
    specs, sc, _ = tube.tube_specs("small", inputs=str(REPO / "inputs"))
    one = _const_case(KNIGHT, knight, taps=150, realizations=2, seed=5)
    v = one.values["solids_fraction"]
    v[1, 60:] = np.nan
    one.count["solids_fraction"][60:] = 1
    one.std["solids_fraction"][60:] = np.nan
    one.mean["solids_fraction"][60:] = v[0, 60:]
    ens = _Ens({specs[0].cases[0].name: one})
    text = open(tube.write_page(ens, ens, specs, sc, bed="small", out=str(tmp_path), source="c")).read()
    row = [ln for ln in text.splitlines() if ln.startswith("| 1.5 |")][0]
    cells = [x.strip() for x in row.split("|")[1:-1]]
    assert cells[2] == "60 (the longest: 150)"
    assert cells[4].startswith(f"{np.mean(v[:, 59]):.4f} ± ")
    assert f"60 taps: a verdict on the laws needs {tube.TAPS_NEEDED}" in cells[-1]
    assert tube.TAPS_NEEDED > 60


def test_a_relaxation_that_has_not_saturated_says_why_no_law_fits_and_flags_a_tau_beyond_its_taps(tmp_path):
    """ν rising linearly over all 300 taps (no level in sight, as the tube's Γ = 3 at 300 taps):
    every law's ν∞ runs to its bound, and the row names each law with that reason instead of a bare
    'no law converged'. A stretched exponential with τ = 3000 taps fitted over 300: τ is given and
    flagged as beyond the taps fitted, in the row and in the τ-against-Γ line; τ = 30 is not
    flagged. Seen to fail before the rows named the reasons and flagged τ (the page said only 'no
    law converged' and gave τ = 7.05e+03 from 300 taps unmarked)."""
    rising = SimpleNamespace(evaluate=lambda t, nu_0, slope: nu_0 + slope * t)
    text = _page(tmp_path, rising, dict(nu_0=0.59, slope=1e-4), ramp_offset=0.02)
    rows = [ln for ln in text.splitlines() if ln.split("|")[1:2] and ln.split("|")[1].strip() in ("1.5", "3", "6")
            and ln.count("|") == 10]
    assert len(rows) == 3
    for r in rows:
        assert "no law converged: " in r and "ran to the bound of the allowed range" in r, r
        assert all(law in r for law in ("knight", "kww", "power")), r
    text = _page(tmp_path, KWW, dict(nu_inf=0.66, nu_0=0.59, tau=3000.0, beta=0.5), ramp_offset=0.02)
    rows = [ln for ln in text.splitlines() if ln.startswith("| 1.5 |") and ln.count("|") == 10]
    cells = [x.strip() for x in rows[0].split("|")[1:-1]]
    assert cells[5] == "kww" and cells[7].endswith("(beyond the 300 taps fitted)"), cells
    assert 1500 < float(cells[7].split()[0]) < 6000   # poorly fixed by 300 taps, as the flag says
    tau_line = [ln for ln in text.splitlines() if ln.startswith("τ against Γ")][0]
    assert tau_line.count("(beyond the 300 taps fitted)") == 3, tau_line
    text = _page(tmp_path, KWW, dict(nu_inf=0.66, nu_0=0.59, tau=30.0, beta=0.5), ramp_offset=0.02)
    assert "(beyond the" not in text
