"""`tapdem study accuracy --thesis-bed` (each speed knob priced on the thesis bed itself): knob
ensembles against the reference, paired by seed, resumable, kept and rewritable from the kept state.

The whole path runs on a 32-sphere scene of inputs/ch4_periodic.in (2 realizations x 2-3 taps);
the thesis bed itself is the lead's background run."""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import tapdem
from tapdem import THESIS_RELAX, Scene, cli
from tapdem.studies import study_thesis as st
from tapdem.ensemble import compact_ensemble, ensemble_spec, open_ensemble, run_ensemble, seed_from_kept
from tapdem.experiment import RunOptions
from tapdem.runfile import open_run
from tapdem.studies.study import END_MARK, write_generated_part

REPO = Path(__file__).resolve().parents[1]
#: the thesis input at the thesis's p (the reference's: Chapter 4's kept runs are at p = 40)
TINY = Scene.from_namelist(str(REPO / "inputs" / "ch4_periodic.in")).replace(
    n_particles=32, box=(0.08, 0.2, 0.08), settle_time=0.25, relaxation_time=0.06, steps_per_collision=40)
NU, REF = "solids_fraction", "periodic_vertical_G3"
RUN = ("p30", "rest")  #: the knobs run here (one of each kind, neither default); the registry is checked without runs
T_975_1 = math.tan(math.pi * 0.475)  # Student's t quantile 0.975 at 1 degree of freedom (the Cauchy quantile)


def _client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0")
    return cluster, Client(cluster)


def _series(path, name=NU):
    with open_run(path) as r:
        return np.array(r.series[name])


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A kept 'Chapter 4' of the tiny scene (1 realization x 1 tap), then the study: every knob,
    2 realizations x 2 taps through the command line with --keep, then resumed to 3 taps."""
    root = tmp_path_factory.mktemp("study")
    here = os.getcwd()
    os.chdir(root)
    try:
        TINY.to_namelist("tiny.in")
        cluster, client = _client()
        with cluster, client:
            spec4 = ensemble_spec(TINY, realizations=1, taps=1, gammas=(3.0,), walls=("periodic",),
                                  directions=("vertical",), options=RunOptions(relax=THESIS_RELAX))
            assert run_ensemble(spec4, "work4", client=client, command="tapdem reproduce chapter4 --bed thesis").ok
            compact_ensemble("work4", "kept4")
            args = ["study", "accuracy", "--thesis-bed", "--input", "tiny.in", "--realizations", "2", "--taps", "2",
                    "--runs", "runs", "--kept", "kept", "--chapter4", "kept4", "--out", "docs/accuracy.md"]
            assert cli.main(args + ["--knobs", *RUN, "--keep", "--workers", "1"]) == 0
            first = {p.relative_to(root / "kept"): _series(p) for p in (root / "kept" / "runs").rglob("*.tsv")}
            page2 = (root / "docs" / "accuracy.md").read_text(encoding="utf-8")
            res = st.run_study(input="tiny.in", knobs=RUN, realizations=2, taps=3, runs="runs", kept="kept",
                               chapter4="kept4",
                               keep=True, page="docs/accuracy.md", client=client, command="test resume",
                               log=lambda m: 0)
        page3 = (root / "docs" / "accuracy.md").read_text(encoding="utf-8")
    finally:
        os.chdir(here)
    return SimpleNamespace(root=root, first=first, page2=page2, page3=page3, res=res, args=args)


def test_each_knob_is_the_reference_with_one_thing_changed():
    base = TINY.replace(steps_per_collision=25)                  # the reference is p = 40 whatever the file says
    specs, pairs = st.study_specs(base, realizations=3, taps=4)
    ref = specs[0]
    assert [c.name for c in ref.cases] == [REF, "solid_vertical_G3"] and ref.seeds == (1, 2, 3)
    scene = Scene.from_namelist_text(ref.cases[0].namelist)
    assert scene == TINY.replace(steps_per_collision=40) and ref.cases[0].options == RunOptions(relax=THESIS_RELAX)
    assert ref.cases[0].gamma == 3.0 and ref.cases[0].direction == "vertical" and ref.cases[0].taps == 4
    by = {s.cases[0].name: s.cases[0] for s in specs[1:]}
    assert set(by) == {f"{k}_{REF}" for k in st.KNOBS} and all(s.seeds == ref.seeds for s in specs)
    # the knobs on by default (bulk_rest, p20) are priced with solid walls too; the others with periodic ones
    assert [k for k in st.KNOBS if st.KNOBS[k].default] == ["bulk_rest", "p20"]
    assert pairs == {k: {"periodic": (f"{k}_{REF}", REF),
                         **({"solid": (f"{k}_solid_vertical_G3", "solid_vertical_G3")} if st.KNOBS[k].default
                            else {})}
                     for k in st.KNOBS}
    for k, p in (("p20", 20), ("p30", 30)):
        assert Scene.from_namelist_text(by[f"{k}_{REF}"].namelist) == scene.replace(steps_per_collision=p)
        assert by[f"{k}_{REF}"].options == RunOptions(relax=THESIS_RELAX)
    for k, region in (("rest", 1.0), ("bulk_rest", 0.8)):
        assert by[f"{k}_{REF}"].namelist == ref.cases[0].namelist
        assert by[f"{k}_{REF}"].options.relax == st.RelaxPolicy(mode="rest", rest_region=region)
    # a knob marked default is priced with solid walls too, against a solid-wall reference
    knob = st.Knob("p20d", "p = 20, default", (("steps_per_collision", 20),), default=True)
    specs, pairs = st.study_specs(base, [knob, "rest"], realizations=1, taps=1)
    assert [c.name for c in specs[0].cases] == [REF, "solid_vertical_G3"]
    assert pairs["p20d"] == {"periodic": (f"p20d_{REF}", REF), "solid": ("p20d_solid_vertical_G3", "solid_vertical_G3")}
    assert pairs["rest"] == {"periodic": (f"rest_{REF}", REF)}
    assert Scene.from_namelist_text(specs[1].case("p20d_solid_vertical_G3").namelist).lateral_walls == "solid"


def test_the_knobs_ran_with_the_reference_seeds(study):
    ens = open_ensemble(study.root / "kept")
    assert set(ens.cases) == {REF} | {f"{k}_{REF}" for k in RUN}
    for c in ens:
        assert c.seeds == (1, 2) and list(c.n_taps) == [3, 3]
    # same seed: a relaxation knob starts from the reference's very pour; a p knob pours at its own p
    np.testing.assert_array_equal(ens[f"rest_{REF}"].pour[NU], ens[REF].pour[NU])
    np.testing.assert_allclose(ens[f"p30_{REF}"].pour["steps"] / ens[REF].pour["steps"], 0.75, atol=1e-4)
    # p = 30 takes 3/4 of the steps of p = 40 per fixed cycle
    steps = ens[f"p30_{REF}"].mean["steps"] / ens[REF].mean["steps"]
    assert np.allclose(steps, 0.75, atol=1e-3)


def test_the_reference_is_seeded_from_the_kept_chapter4_runs(study):
    kept4 = study.root / "kept4" / "runs"
    seeded = study.root / "kept" / "runs" / REF / "seed1.tsv"  # a finished study: series, no checkpoint
    with open_run(seeded) as r:
        assert r.provenance["command"].startswith("tapdem reproduce chapter4")
    np.testing.assert_array_equal(_series(seeded)[:1], _series(kept4 / REF / "seed1.h5"))
    with open_run(study.root / "kept" / "runs" / REF / "seed2.tsv") as r:
        assert not r.provenance["command"].startswith("tapdem reproduce chapter4")
    assert not (study.root / "runs" / "accuracy" / "runs" / "solid_vertical_G3").exists()
    assert f"`{REF}`: seeds 1 begun by `tapdem reproduce chapter4`" in study.page3


def test_a_kept_case_with_another_identity_is_not_seeded(study, tmp_path):
    kept = tmp_path / "kept"
    shutil.copytree(study.root / "kept4", kept)
    doc = json.loads((kept / "ensemble.json").read_text())
    doc["cases"][REF]["namelist"] = doc["cases"][REF]["namelist"].replace("ntcol = 40", "ntcol = 41")
    (kept / "ensemble.json").write_text(json.dumps(doc))
    specs, _ = st.study_specs(TINY, realizations=1, taps=1)
    assert seed_from_kept(kept, tmp_path / "w", specs[:1], manifest=False) == []
    assert seed_from_kept(study.root / "kept4", tmp_path / "w", specs[:1], manifest=False) == [
        str(tmp_path / "w" / "runs" / REF / "seed1.h5")]
    assert not (tmp_path / "w" / "ensemble.json").exists()


def test_a_later_run_extends_the_realizations(study):
    assert {r["how"] for r in study.res["report"].results} == {"resumed"}
    for rel, before in study.first.items():
        after = _series(study.root / "kept" / rel)
        assert len(before) == 2 and len(after) == 3
        np.testing.assert_array_equal(after[:2], before)


def test_the_paired_difference_and_its_ci_are_computed_seed_by_seed(study):
    root = study.root / "kept" / "runs"
    ens = open_ensemble(study.root / "kept")
    for knob in RUN:
        # the thesis MSD is proportional to dt: a knob that changes it (p30) is compared at the reference's
        at_ref_dt = {NU: 1.0, "msd_y": ens[REF].scene.dt / ens[f"{knob}_{REF}"].scene.dt}
        assert (at_ref_dt["msd_y"] == 1.0) == (knob == "rest")
        for q, scale, digits in ((NU, 1.0, 4), ("msd_y", 1e7 / (2 * TINY.radius), 2)):
            d = np.array([_series(root / f"{knob}_{REF}" / f"seed{s}.tsv", q) * at_ref_dt[q]
                          - _series(root / REF / f"seed{s}.tsv", q) for s in (1, 2)])
            mean, ci = d.mean(axis=0), T_975_1 * d.std(axis=0, ddof=1) / math.sqrt(2)
            got = st.compare(ens, f"{knob}_{REF}", REF)["quantities"][q]
            np.testing.assert_allclose(got["diff"], mean, rtol=1e-12, atol=1e-18)
            np.testing.assert_allclose(got["ci95"], ci, rtol=1e-9, atol=1e-18)
            # and the page prints those numbers, tap by tap
            table = study.page3.split(f"### {knob} against the reference", 1)[1].split("###", 1)[0]
            rows = [r for r in table.splitlines() if r.startswith("| ") and r[2].isdigit()]
            col = 4 if q == NU else 9
            assert [r.split(" | ")[col] for r in rows] == [
                f"{m * scale:+.{digits}f} ± {c * scale:.{digits}f}" for m, c in zip(mean, ci)]


def test_a_realization_in_progress_does_not_cut_the_common_taps():
    """Pairs still short of the required taps are left out once others have them (a begun seed 8
    must not turn 7 x 30 taps into 8 x 5); before any pair has them, every pair counts."""
    def case(reached, T=4):
        v = np.full((len(reached), T), np.nan)
        for i, n in enumerate(reached):
            v[i, :n] = 0.63 + 1e-3 * i + 1e-4 * np.arange(n)
        done = np.isfinite(v)
        return SimpleNamespace(seeds=(1, 2, 3), scene=SimpleNamespace(dt=1e-5),
                               values={"solids_fraction": v, "msd_y": 1e-6 * v,
                                       "wall_seconds": np.where(done, 1.0, np.nan),
                                       "steps": np.where(done, 100.0, np.nan)})

    cmp = st.compare({"k": case([4, 4, 1]), "r": case([4, 4, 2])}, "k", "r", required=(2, 3))
    assert cmp["seeds"] == [1, 2] and cmp["left_out"] == [3]
    assert (cmp["realizations"], cmp["common_taps"]) == (2, 4)
    assert list(cmp["quantities"][NU]["n"]) == [2, 2, 2, 2]
    cmp = st.compare({"k": case([2, 2, 1]), "r": case([2, 2, 2])}, "k", "r", required=(2, 3))
    assert cmp["seeds"] == [1, 2, 3] and cmp["left_out"] == [] and cmp["common_taps"] == 1
    # a realization begun but without a tap (still pouring) does not cut the others' taps to 0
    cmp = st.compare({"k": case([2, 0, 2]), "r": case([2, 2, 2])}, "k", "r", required=(2, 3))
    assert cmp["seeds"] == [1, 3] and cmp["left_out"] == [2] and cmp["common_taps"] == 2


def test_a_knob_that_changes_the_time_step_has_its_msd_compared_at_the_reference_time_step():
    """The thesis MSD per tap (Eq. 2.8) sums (v dt)^2 over the tap's steps: the same motion at twice
    the time step gives twice the MSD. A knob that doubles dt and moves the bed exactly as the
    reference does passes; compared unscaled it would fail on MSD_y at every tap. The page names
    the factor and the unscaled ratio it replaces."""
    rng = np.random.default_rng(7)
    n, t = 8, 30
    nu = 0.62 + 1e-3 * rng.standard_normal((n, t))
    msd = 2.5e-6 * (1 + 0.02 * rng.standard_normal((n, t)))        # the reference's MSD_y per tap

    def case(dt, nu, msd):
        ones = np.ones((n, t))
        return SimpleNamespace(seeds=tuple(range(1, n + 1)), scene=SimpleNamespace(dt=dt),
                               values={NU: nu, "msd_y": msd, "wall_seconds": ones, "steps": ones})

    noise = 1 + 0.02 * rng.standard_normal((n, t))                   # another realization of the same motion
    ens = {"k": case(2e-5, nu + 3e-4 * rng.standard_normal((n, t)), 2.0 * msd * noise), "r": case(1e-5, nu, msd)}
    cmp = st.compare(ens, "k", "r")
    assert cmp["msd_dt_scale"] == 0.5 and cmp["verdict"] == st.PASSES, cmp["reason"]
    np.testing.assert_allclose(cmp["quantities"]["msd_y"]["diff"], np.mean(msd * noise - msd, axis=0), rtol=1e-12)
    mean, sd, count = cmp["msd_unscaled_ratio"]
    assert count == n * t and abs(mean - 2.0) < 0.01 and 0.01 < sd < 0.05
    # unscaled (the same knob with the reference's dt): the MSD_y doubles, and the verdict says so
    ens["k"].scene.dt = 1e-5
    v, why = st.verdict(st.compare(ens, "k", "r"))
    assert v == st.FAILS and "MSD_y" in why and "tap 1:" in why
    # a knob that keeps dt is compared unscaled, and the page then has no scaling note
    same = st.compare({"k": case(1e-5, nu, msd), "r": case(1e-5, nu, msd)}, "k", "r")
    assert same["msd_dt_scale"] == 1.0 and same["msd_unscaled_ratio"] is None
    assert st._dt_note("same", same, None) == ""
    ens["k"].scene.dt = 2e-5
    note = st._dt_note("p20", cmp, ens)
    assert "multiplied by dt_reference / dt_knob = 0.5000" in note and f"mean of {mean:.4f}" in note
    assert "ratio of the time steps is 2.0000" in note


def test_a_knob_whose_only_realization_has_no_tap_yet_gets_its_row_and_no_section():
    """A kept knob case whose realization is still pouring (0 taps) has no tap to compare: the page
    names it not resolved and writes the other knobs' sections (it once raised a TypeError)."""
    n, t = 8, 30
    rng = np.random.default_rng(3)

    def case(values, seeds):
        scene = SimpleNamespace(dt=1e-5, radius=0.01, total_particles=32, box=(0.08, 0.2, 0.08),
                                relaxation_time=0.52, steps_per_collision=40)
        return SimpleNamespace(seeds=seeds, runs=["missing.h5"] * len(seeds), scene=scene, values=values)

    def vals(v):
        ones = np.ones_like(v)
        return {NU: v, "msd_y": 1e-6 * ones, "wall_seconds": ones, "steps": ones}

    class Ens(dict):
        cases = property(lambda self: tuple(self))

    ref = case(vals(0.62 + 1e-4 * rng.standard_normal((n, t))), tuple(range(1, n + 1)))
    ens = Ens({REF: ref, f"p30_{REF}": case(vals(np.full((1, 0), np.nan)), (1,)),     # begun: no tap yet
               f"rest_{REF}": case(vals(ref.values[NU] + 1e-5), ref.seeds)})
    pairs = {"p30": {"periodic": (f"p30_{REF}", REF)}, "rest": {"periodic": (f"rest_{REF}", REF)}}
    text = "\n".join(st.section_lines(ens, pairs, source="kept"))
    assert "| p30 |" in text and "### rest against the reference" in text
    assert "### p30 against the reference" not in text


def test_too_few_realizations_are_not_resolved(study):
    ens = open_ensemble(study.root / "kept")
    cmp = st.compare(ens, f"p30_{REF}", REF)
    assert cmp["realizations"] == 2 and cmp["common_taps"] == 3
    assert cmp["verdict"] == st.NOT_RESOLVED and "needs 8 x 30" in cmp["reason"]
    assert f"| p30 | {st.KNOBS['p30'].description} | periodic | 2 × 3 |" in study.page3


def test_a_knob_that_changes_nothing_passes_with_difference_zero(study, tmp_path):
    same = st.Knob("same", "nothing changed")
    cluster, client = _client()
    with cluster, client:
        res = st.run_study(input=str(study.root / "tiny.in"), knobs=[same], realizations=2, taps=2,
                           runs=str(tmp_path), kept=str(study.root / "kept"), chapter4=None, page=None, client=client,
                           log=lambda m: 0)
    cmp = st.compare(res["ensemble"], f"same_{REF}", REF, required=(2, 2))
    for q in (NU, "msd_y"):
        r = cmp["quantities"][q]
        assert np.all(r["diff"][:2] == 0.0) and np.all(r["ci95"][:2] == 0.0)
    assert cmp["common_taps"] == 2 and cmp["verdict"] == st.PASSES
    assert st.compare(res["ensemble"], f"same_{REF}", REF)["verdict"] == st.NOT_RESOLVED   # 2 x 2 < 8 x 30


def _cmp(diff, ci, msd_diff=None, n=8):
    t = len(diff)
    std = np.asarray(ci, dtype=float) / 2.365 * math.sqrt(n)        # t(0.975, 7) = 2.365
    q = {"diff": np.asarray(diff, float), "ci95": np.asarray(ci, float), "std": std, "n": np.full(t, n),
         "ci_familywise": np.asarray(ci, float) * 2.0}
    m = dict(q, diff=np.asarray(msd_diff if msd_diff is not None else np.zeros(t), float))
    return {"realizations": n, "common_taps": t, "quantities": {NU: q, "msd_y": m}}


def test_the_verdict_reaches_each_outcome():
    t = 30
    assert st.verdict(_cmp([0.001] * t, [0.002] * t))[0] == st.PASSES
    # one tap outside its own 95 % CI but inside the family-wise one: expected once in twenty taps, no price
    assert st.verdict(_cmp([0.001] * 5 + [0.003] + [0.001] * 24, [0.002] * t))[0] == st.PASSES
    assert st.verdict(_cmp([0.001] * t, [0.004] * t))[0] == st.NOT_RESOLVED             # wider than 0.003
    off = [0.001] * t
    off[7] = 0.005                                                                       # beyond 2 x 0.002
    v, why = st.verdict(_cmp(off, [0.002] * t))
    assert v == st.FAILS and "tap 8" in why
    v, why = st.verdict(_cmp([0.0] * t, [0.002] * t, msd_diff=[0.0] * 29 + [1.0]))
    assert v == st.FAILS and "MSD_y" in why and "tap 30" in why
    assert st.verdict(_cmp([0.0] * 29, [0.001] * 29))[0] == st.NOT_RESOLVED             # 29 taps < 30
    assert st.verdict(_cmp([0.0] * t, [0.001] * t, n=7))[0] == st.NOT_RESOLVED          # 7 realizations < 8


def test_no_run_rewrites_the_section_byte_identical_from_the_kept_state(study, tmp_path):
    clone = tmp_path / "clone"
    shutil.copytree(study.root / "kept", clone / "kept")
    shutil.copy(study.root / "tiny.in", clone / "tiny.in")
    (clone / "docs").mkdir()
    # a page with the other sections: they stay as they are
    other = ("# Accuracy and stability\n\nthe study's part\n\n" + END_MARK
             + "\n\n## Stability at the extremes\n\nby hand\n")
    (clone / "docs" / "accuracy.md").write_text(other, encoding="utf-8")
    here = os.getcwd()
    os.chdir(clone)
    try:
        args = ["study", "accuracy", "--thesis-bed", "--input", "tiny.in", "--runs", "nowhere", "--kept", "kept",
                "--out", "docs/accuracy.md", "--no-run", "--knobs", *RUN]
        assert cli.main(args) == 0
        once = (clone / "docs" / "accuracy.md").read_text(encoding="utf-8")
        assert cli.main(args) == 0
        twice = (clone / "docs" / "accuracy.md").read_text(encoding="utf-8")
    finally:
        os.chdir(here)
    assert not (clone / "nowhere").exists() and once == twice
    section = once[once.index(st.BEGIN):once.index(st.END) + len(st.END)]
    assert section == study.page3[study.page3.index(st.BEGIN):study.page3.index(st.END) + len(st.END)]
    assert once.startswith("# Accuracy and stability\n\nthe study's part\n\n" + END_MARK)
    assert once.endswith("\n\n## Stability at the extremes\n\nby hand\n")
    assert str(tmp_path) not in once and "`kept`" in once
    for png in ("accuracy_thesis_bed_nu.png", "accuracy_thesis_bed_msd.png"):
        assert f"(figures/{png})" in once and (clone / "docs" / "figures" / png).stat().st_size > 5000


def test_a_knob_is_priced_with_solid_walls_on_request_and_its_row_stays(study, tmp_path):
    """--solid KNOB: the knob and the reference get solid-wall cases too, paired by seed as the
    periodic ones; once run, the solid row is on the page even when a later --no-run omits --solid."""
    specs, pairs = st.study_specs(TINY, ["rest", "p30"], solid=["rest"], realizations=1, taps=1)
    assert [c.name for c in specs[0].cases] == [REF, "solid_vertical_G3"]
    assert pairs["rest"] == {"periodic": (f"rest_{REF}", REF), "solid": ("rest_solid_vertical_G3", "solid_vertical_G3")}
    assert pairs["p30"] == {"periodic": (f"p30_{REF}", REF)}
    solid = specs[1].case("rest_solid_vertical_G3")
    assert Scene.from_namelist_text(solid.namelist) == TINY.replace(steps_per_collision=40, lateral_walls="solid")
    assert solid.options.relax == st.RelaxPolicy(mode="rest", rest_region=1.0)
    clone = tmp_path / "clone"
    for d in ("kept", "runs", "kept4"):
        shutil.copytree(study.root / d, clone / d)
    shutil.copy(study.root / "tiny.in", clone / "tiny.in")
    here = os.getcwd()
    os.chdir(clone)
    try:
        common = ["study", "accuracy", "--thesis-bed", "--input", "tiny.in", "--realizations", "2", "--taps", "1",
                  "--runs", "runs", "--kept", "kept", "--chapter4", "kept4", "--out", "docs/accuracy.md",
                  "--knobs", "rest"]
        assert cli.main(common + ["--solid", "rest", "--keep", "--workers", "1"]) == 0
        with_solid = (clone / "docs" / "accuracy.md").read_text(encoding="utf-8")
        assert cli.main(common + ["--no-run"]) == 0
        later = (clone / "docs" / "accuracy.md").read_text(encoding="utf-8")
    finally:
        os.chdir(here)
    for seed in (1, 2):
        for case in ("solid_vertical_G3", "rest_solid_vertical_G3"):
            with open_run(clone / "kept" / "runs" / case / f"seed{seed}.tsv") as r:
                assert r.seed == seed and r.n_taps == 1 and r.scene.lateral_walls == "solid"
    rows = [line for line in later.splitlines() if line.startswith("| rest |")]
    assert [r.split(" | ")[2] for r in rows] == ["periodic", "solid"] and "| 2 × 1 |" in rows[1]
    assert later == with_solid


def test_the_two_writers_keep_each_others_sections(tmp_path):
    page = tmp_path / "accuracy.md"
    page.write_text("# A\n\nold\n\n" + END_MARK + "\n\n## By hand\n\ntext\n", encoding="utf-8")
    section = [st.BEGIN, st.HEADING, "", "numbers", st.END]
    page.write_text(st.replace_section(page.read_text(), section), encoding="utf-8")
    write_generated_part(page, ["# A", "", "new"])
    text = page.read_text()
    assert text.startswith("# A\n\nnew\n\n" + END_MARK) and "\n".join(section) in text and text.endswith("text\n")
    page.write_text(st.replace_section(text, [st.BEGIN, st.HEADING, "", "other numbers", st.END]))
    text2 = page.read_text()
    assert "other numbers" in text2 and "\nnumbers" not in text2 and text2.startswith("# A\n\nnew\n\n" + END_MARK)
    assert text2.count(st.BEGIN) == 1 and text2.endswith("## By hand\n\ntext\n")


@pytest.mark.parametrize("extra, option", [
    (["--knobs", "p25"], "--knobs"), (["--knobs", "reference"], "--knobs"), (["--knobs", "p20", "p20"], "--knobs"),
    (["--knobs", "p20", "--solid", "rest"], "--solid"), (["--solid", "p20", "p20"], "--solid"),
    (["--realizations", "0"], "--realizations"), (["--taps", "-3"], "--taps"), (["--workers", "0"], "--workers"),
])
def test_bad_options_are_refused_naming_the_option(tmp_path, capsys, extra, option):
    TINY.to_namelist(str(tmp_path / "tiny.in"))
    assert cli.main(["study", "accuracy", "--thesis-bed", "--input", str(tmp_path / "tiny.in"), "--runs",
                     str(tmp_path / "r"), "--out", str(tmp_path / "a.md")] + extra) == 2
    assert f"error: {option}:" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_thesis_bed_options_need_thesis_bed(capsys):
    assert cli.main(["study", "accuracy", "--knobs", "p20"]) == 2
    assert "--knobs: only with --thesis-bed" in capsys.readouterr().err
    assert cli.main(["study", "accuracy", "--thesis-bed", "--input", "/nonexistent/x.in"]) == 2
    assert "--input" in capsys.readouterr().err


def test_no_run_before_any_run_writes_the_section_without_numbers(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    TINY.to_namelist("tiny.in")
    assert cli.main(["study", "accuracy", "--thesis-bed", "--input", "tiny.in", "--no-run", "--runs", "r",
                     "--kept", "k", "--chapter4", "c4", "--out", "accuracy.md"]) == 0
    text = (tmp_path / "accuracy.md").read_text(encoding="utf-8")
    assert st.HEADING in text and "no study ensemble has run yet" in text and not (tmp_path / "figures").exists()
    for k in st.KNOBS:
        assert f"| {k} | {st.KNOBS[k].description} | periodic | no runs |" in text


def test_the_thesis_protocol_and_the_reference_turn_every_knob_off():
    """Every scene field a knob changes is one of tapdem.THESIS_KNOBS, whose values are the thesis's
    (Appendix B, as transcribed); so tapdem.thesis_protocol, the study's reference and the bench bed
    undo any knob, whichever is made default."""
    from tapdem.studies.bench import BENCH_BED

    appendix = Scene.from_namelist(str(REPO / "inputs" / "thesis_appendix_b_gamma2.75.in"))
    assert {n: getattr(appendix, n) for n in tapdem.THESIS_KNOBS} == dict(tapdem.THESIS_KNOBS)
    assert dict(st.REFERENCE.scene) == dict(tapdem.THESIS_KNOBS)
    assert all(getattr(BENCH_BED, n) == v for n, v in tapdem.THESIS_KNOBS.items())
    thesis, options = tapdem.thesis_protocol(Scene())
    assert options.relax == THESIS_RELAX and all(getattr(thesis, n) == v for n, v in tapdem.THESIS_KNOBS.items())
    for k in st.KNOBS.values():
        # what a knob changes is a knob of THESIS_KNOBS (sleep_time, the sleep knob's parameter, stays)
        assert {n for n, v in k.scene if getattr(thesis, n) != v} <= set(tapdem.THESIS_KNOBS), k.name
        on = thesis.replace(**dict(k.scene))
        assert on != thesis or k.relax is not None, k.name  # the knob is seen
        assert tapdem.thesis_protocol(on) == (thesis, options), k.name


def test_the_defaults_are_the_thesis_protocol_changed_only_by_knobs_that_pass():
    """The rule of the defaults (docs/accuracy.md): a knob is on by default only when its price,
    measured on the thesis bed against the thesis protocol with periodic and with solid walls, lies
    within the ensemble CI: judged here from the kept study (reproduce/accuracy) with the study's
    own verdict. Everything a knob changes is, by default (RelaxPolicy(), Scene() and the thesis
    scenes of inputs/), the reference's value unless a knob on by default sets it."""
    from tapdem import RelaxPolicy

    defaults = [k for k in st.KNOBS.values() if k.default]
    if defaults:
        ens = open_ensemble(REPO / st.KEPT_DIR)
        _, pairs = st.study_specs(Scene.from_namelist(str(REPO / st.INPUT)), [k.name for k in defaults])
        for k in defaults:
            assert set(pairs[k.name]) == {"periodic", "solid"}
            for walls, (kc, rc) in pairs[k.name].items():
                assert kc in ens.cases and len(ens[kc].seeds) and len(ens[rc].seeds), \
                    f"{k.name} is on by default, but its case {kc} or {rc} ({walls} walls) has no kept run"
                v, why = st.verdict(st.compare(ens, kc, rc))
                assert v == st.PASSES, f"{k.name} with {walls} walls is on by default but {v}: {why}"
    relax = [k.relax for k in defaults if k.relax is not None]
    assert len(relax) <= 1 and RelaxPolicy() == (relax[0] if relax else st.REFERENCE.relax)
    assert RunOptions().relax == RelaxPolicy() and st.REFERENCE.relax == THESIS_RELAX and THESIS_RELAX.mode == "fixed"
    ref = dict(st.REFERENCE.scene)
    thesis = Scene.from_namelist(str(REPO / st.INPUT))
    for name in {n for k in st.KNOBS.values() for n, _ in k.scene}:
        on = [v for k in defaults for n, v in k.scene if n == name]
        expected = on[0] if on else ref.get(name, getattr(thesis, name))
        files = sorted((REPO / "inputs").glob("ch[345]_*.in"))
        assert len(files) == 9
        for where, value in [("Scene()", getattr(Scene(), name))] + [
                (f.name, getattr(Scene.from_namelist(str(f)), name)) for f in files]:
            assert value == expected, f"{where}: {name} = {value!r}, but the thesis protocol and the knobs on by " \
                                      f"default give {expected!r}"
