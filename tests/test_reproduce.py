"""The reproduce pages: specs of the beds, the verdicts, the kept compact state and pages from it alone."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

import tapdem
from tapdem import cli
from tapdem.ensemble import (compact_ensemble, compact_run, ensemble_spec, open_ensemble, portable_text, seed_from_kept,
                             run_ensemble, statistics)
from tapdem.errors import InputError
from tapdem.experiment import Run
from tapdem.studies.reproduce import (AGREES, CHAPTERS, DISAGREES, NOT_RESOLVED, THESIS, Scale, _row_nu_at, _row_slower,
                              _rows_nu0, _seed_from_shared, bed_specs, chapter_specs, verdict_interval,
                              verdict_sign, verdict_value, write_page)
from tapdem.runfile import open_run

INPUTS = str(Path(__file__).resolve().parents[1] / "inputs")
#: 64 spheres, short pour and relaxations: the machinery is what is tested here, not the physics
SCENE = tapdem.Scene().replace(n_particles=64, box=(0.08, 0.3, 0.08), msd=True, settle_time=0.5,
                               relaxation_time=0.05, seed=21)


def _client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0")
    return cluster, Client(cluster)


@pytest.fixture(scope="module")
def chapter4(tmp_path_factory):
    """A tiny Chapter 4 ensemble (3 wall types x 2 realizations x 3 taps), run with an absolute path in
    its command, and its compact copy."""
    root = tmp_path_factory.mktemp("ch4")
    work = root / "work" / "chapter4"
    spec = ensemble_spec(SCENE, realizations=2, taps=3, walls=CHAPTERS["chapter4"].walls)
    cluster, client = _client()
    with cluster, client:
        report = run_ensemble(spec, work, client=client, command=f"tapdem reproduce chapter4 --runs {root}/work")
    assert report.ok, report.failures
    kept = root / "kept" / "chapter4"
    sizes = compact_ensemble(work, kept)
    return SimpleNamespace(root=root, work=work, kept=kept, spec=spec, sizes=sizes)


# ---------------------------------------------------------------------- the beds


def test_bed_thesis_is_the_full_scale_chapter_at_this_machines_realizations_and_taps():
    # the running thesis-bed ensembles were made by chapter_specs(..., reduced=False) with overrides
    for key in CHAPTERS:
        specs, sc, scene = bed_specs(key, "thesis", inputs=INPUTS, realizations=4, taps=20)
        full, _, _ = chapter_specs(key, reduced=False, inputs=INPUTS, realizations=4, taps=20,
                                   then_taps=sc.then_taps)
        assert specs[0] == full  # names, seeds, namelists, options, taps: all of it
        assert scene.total_particles == 3456 and scene.box == (0.24, 0.96, 0.24)
        assert full.seeds == (1, 2, 3, 4)
        text = tapdem.Scene.from_namelist(os.path.join(INPUTS, CHAPTERS[key].input)).to_namelist_text()
        base = tapdem.Scene.from_namelist_text(text)
        # the thesis protocol's p = 40, whatever the input's ntcol (the default, a speed knob)
        assert base.steps_per_collision != tapdem.THESIS_STEPS_PER_COLLISION  # so that the replace is seen
        base = base.replace(steps_per_collision=tapdem.THESIS_STEPS_PER_COLLISION)
        if key != "chapter4":  # the fields that change no trajectory come from Chapter 4's input
            ch4 = tapdem.Scene.from_namelist(os.path.join(INPUTS, CHAPTERS["chapter4"].input))
            assert (base.n_taps, base.msd) != (ch4.n_taps, ch4.msd)  # so that the replace below is seen
            base = base.replace(n_taps=ch4.n_taps, msd=ch4.msd)
        for c in full.cases:
            expect = base.replace(lateral_walls=c.walls, tap_direction=c.direction, gamma=c.gamma)
            assert c.namelist == expect.to_namelist_text(), c.name
    specs, sc, _ = bed_specs("chapter4", "thesis", inputs=INPUTS)
    assert sc == CHAPTERS["chapter4"].thesis == Scale(4, 60) and len(specs) == 1
    assert [c.name for c in specs[0].cases] == ["periodic_vertical_G3", "solid_vertical_G3",
                                                "solid-moving_vertical_G3"]
    assert all(c.options == tapdem.RunOptions(relax=tapdem.THESIS_RELAX) for c in specs[0].cases)
    specs, sc, _ = bed_specs("chapter5", "thesis", inputs=INPUTS)
    assert [c.name for c in specs[0].cases] == ["solid_vertical_G3", "solid_horizontal_G3", "solid_alternating_G3"]
    assert specs[0].seeds == (1, 2, 3, 4) and {c.taps for c in specs[0].cases} == {60}
    specs, sc, _ = bed_specs("chapter3", "thesis", inputs=INPUTS)
    base, sweep = specs
    assert [(c.name, c.taps, c.source_tap) for c in base.cases] == [
        ("periodic_vertical_G3", 60, None), ("periodic_vertical_G3_then_G2.75", 60, 60),
        ("periodic_vertical_G3_then_G3.25", 60, 60)]
    assert base.seeds == (1, 2, 3)
    assert [(c.name, c.taps) for c in sweep.cases] == [("periodic_vertical_G2", 60), ("periodic_vertical_G4", 60),
                                                       ("periodic_vertical_G5", 60)]
    assert sweep.seeds == (1, 2)
    # --realizations extends the sweep too (the thesis's Fig. 3.1 has as many per Gamma as the base)
    specs, _, _ = bed_specs("chapter3", "thesis", inputs=INPUTS, realizations=25)
    assert specs[0].seeds == specs[1].seeds == tuple(range(1, 26))
    # --then-taps lengthens the branches only; the branch point stays
    specs, _, _ = bed_specs("chapter3", "thesis", inputs=INPUTS, then_taps=300)
    assert [(c.taps, c.source_tap) for c in specs[0].cases[1:]] == [(300, 60), (300, 60)]
    with pytest.raises(InputError, match="then_taps"):
        bed_specs("chapter4", "thesis", inputs=INPUTS, then_taps=10)
    # --sweep-taps lengthens the nu(Gamma) sweep only (Fig. 3.1's 650): the base and its branches,
    # whose identity holds the branch point, are the kept cases still
    specs, sc, _ = bed_specs("chapter3", "thesis", inputs=INPUTS, sweep_taps=650)
    assert specs[0] == bed_specs("chapter3", "thesis", inputs=INPUTS)[0][0] and sc.sweep_taps == 650
    assert [(c.name, c.taps) for c in specs[1].cases] == [("periodic_vertical_G2", 650), ("periodic_vertical_G4", 650),
                                                          ("periodic_vertical_G5", 650)]
    assert [c.identity() for c in specs[1].cases] == [c.identity() for c in sweep.cases]
    for key, bed in (("chapter4", "thesis"), ("chapter3", "small")):
        with pytest.raises(InputError, match="sweep_taps"):
            bed_specs(key, bed, inputs=INPUTS, sweep_taps=650)


def test_bed_small_is_reduced_and_shares_one_scene():
    specs, sc, scene = bed_specs("chapter3", "small", inputs=INPUTS)
    assert scene.total_particles == 144 and scene.box == (0.12, 0.4, 0.12) and scene.msd
    assert len(specs) == 1 and specs[0] == chapter_specs("chapter3", reduced=True, inputs=INPUTS)[0]
    assert specs[0].cases[1].source_tap == sc.taps == 40 and specs[0].cases[1].taps == 20
    texts = {bed_specs(k, "small", inputs=INPUTS)[0][0].case("solid_vertical_G3").namelist
             for k in ("chapter4", "chapter5")}
    assert len(texts) == 1


def test_reduced_is_an_alias_of_bed_small_and_conflicts_are_refused(tmp_path, capsys):
    from tapdem.studies.reproduce import _bed

    parse = cli._parser().parse_args
    assert _bed(parse(["reproduce", "chapter4", "--reduced"])) == "small"
    assert _bed(parse(["reproduce", "chapter4"])) == "thesis"
    assert _bed(parse(["reproduce", "chapter4", "--bed", "small"])) == "small"
    with pytest.raises(InputError, match="--reduced"):
        _bed(parse(["reproduce", "chapter4", "--reduced", "--bed", "thesis"]))
    assert cli.main(["reproduce", "chapter4", "--reduced", "--keep", "--runs", str(tmp_path)]) != 0
    assert "--keep" in capsys.readouterr().err


def test_cases_and_seeds_select_what_runs_with_the_sources_of_branches():
    from tapdem.studies.reproduce import select_cases

    specs = bed_specs("chapter3", "thesis")[0]
    assert select_cases(specs) == list(specs)
    out = select_cases(specs, ("periodic_vertical_G3_then_G3.25",), (2,))
    assert [[c.name for c in sp.cases] for sp in out] == [["periodic_vertical_G3", "periodic_vertical_G3_then_G3.25"]]
    assert [sp.seeds for sp in out] == [(2,)]
    assert [[c.name for c in sp.cases] for sp in select_cases(specs, ("periodic_vertical_G4",))] == [["periodic_vertical_G4"]]
    # the sweep has 2 seeds, the base 3: seed 3 leaves the sweep out
    assert [[c.name for c in sp.cases] for sp in select_cases(specs, seeds=(3,))] == [[c.name for c in specs[0].cases]]
    with pytest.raises(InputError, match="cases: solid_vertical_G3: not a case of this chapter; give one or more of "
                                         "periodic_vertical_G3, "):
        select_cases(specs, ("solid_vertical_G3",))
    with pytest.raises(InputError, match=r"seeds: 4: this scale's seeds are 1\.\.3"):
        select_cases(specs, seeds=(1, 4))


def test_reproduce_runs_only_the_cases_and_seeds_asked_for(tmp_path, capsys):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    SCENE.to_namelist(inputs / "ch4_periodic.in", title=("tiny chapter 4", ""))
    base = ["reproduce", "chapter4", "--inputs", str(inputs), "--runs", str(tmp_path / "runs"),
            "--kept", str(tmp_path / "kept"), "--realizations", "2", "--taps", "1", "--no-pages"]
    assert cli.main(base + ["--cases", "solid_vertical_G3,periodic"]) == 2
    assert "cases: periodic: not a case of this chapter" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()
    assert cli.main(base + ["--cases", "solid-moving_vertical_G3", "--seeds", "22", "--workers", "1"]) == 0
    runs = tmp_path / "runs" / "chapter4" / "runs"
    assert sorted(str(p.relative_to(runs)) for p in runs.rglob("*.h5")) == ["solid-moving_vertical_G3/seed22.h5"]
    with open_run(runs / "solid-moving_vertical_G3" / "seed22.h5") as r:
        assert r.n_taps == 1 and r.seed == 22 and r.scene.lateral_walls == "solid-moving"


# ---------------------------------------------------------------------- verdicts


def test_verdict_value_reaches_each_verdict():
    assert verdict_value(0.617, 0.6175, 0.0010, tol=0.001, resolution=0.005)[0] == AGREES
    # outside the CI widened by the thesis's own +-: disagrees, however few realizations
    assert verdict_value(0.617, 0.6120, 0.0020, tol=0.001, resolution=0.005)[0] == DISAGREES
    # inside, but the CI is wider than the resolution: nothing is told
    assert verdict_value(0.617, 0.6150, 0.0200, tol=0.001, resolution=0.005)[0] == NOT_RESOLVED
    # the thesis's +- counts: 0.0015 off with a CI of 0.0006 agrees only thanks to tol (combined in quadrature)
    assert verdict_value(0.617, 0.6185, 0.0006, tol=0.0015, resolution=0.005)[0] == AGREES
    assert verdict_value(0.617, 0.6185, 0.0006, tol=0.0, resolution=0.005)[0] == DISAGREES
    # too few taps or no CI: not resolved, whatever the numbers
    kind, why = verdict_value(0.636, 0.636, 0.001, resolution=0.005, taps=20, taps_needed=50)
    assert kind == NOT_RESOLVED and "20 of the 50" in why
    assert verdict_value(0.636, 0.636, np.nan, resolution=0.005)[0] == NOT_RESOLVED


def test_verdict_sign_and_interval_reach_each_verdict():
    assert verdict_sign(0.3, 0.1)[0] == AGREES
    assert verdict_sign(-0.3, 0.1)[0] == DISAGREES
    assert verdict_sign(0.05, 0.1)[0] == NOT_RESOLVED
    assert verdict_sign(0.3, 0.1, taps=5, taps_needed=10)[0] == NOT_RESOLVED
    # "as fast or faster": a small difference either way with a narrow CI agrees
    assert verdict_sign(-0.02, 0.05, claim=">=", resolution=0.1)[0] == AGREES
    assert verdict_sign(-0.2, 0.05, claim=">=", resolution=0.1)[0] == DISAGREES
    assert verdict_sign(0.0, 0.3, claim=">=", resolution=0.1)[0] == NOT_RESOLVED
    assert verdict_interval(4.0, 3.5, 4.4, tol=1.0, resolution=1.0)[0] == AGREES
    assert verdict_interval(4.0, 6.0, np.inf, tol=1.0, resolution=1.0)[0] == DISAGREES
    assert verdict_interval(4.0, 1.0, np.inf, tol=1.0, resolution=1.0)[0] == NOT_RESOLVED
    assert verdict_interval(4.0, 1.0, 9.0, tol=1.0, resolution=1.0)[0] == NOT_RESOLVED


def _case(pour, nu, seeds=None):
    """A synthetic ensemble case: pours (R,) and nu (R, T) per realization, statistics as ensemble.h5's."""
    nu = np.asarray(nu, dtype=float)
    mean, std, ci, count = statistics(nu)
    return SimpleNamespace(pour={"solids_fraction": np.asarray(pour, dtype=float)}, values={"solids_fraction": nu},
                           mean={"solids_fraction": mean}, ci95={"solids_fraction": ci},
                           seeds=tuple(seeds or range(1, len(nu) + 1)), n_taps=np.full(len(nu), nu.shape[1]),
                           source=None)


def test_rows_of_synthetic_ensembles_reach_each_verdict():
    rng = np.random.default_rng(5)
    # poured nu0: four realizations around the thesis's 0.617, spread 0.0005
    pour = 0.617 + rng.normal(0, 0.0005, 4)
    assert _rows_nu0(_case(pour, np.zeros((4, 1))), "periodic").verdict[0] == AGREES
    assert _rows_nu0(_case(pour - 0.01, np.zeros((4, 1))), "periodic").verdict[0] == DISAGREES
    assert _rows_nu0(_case([0.60, 0.63], np.zeros((2, 1))), "periodic").verdict[0] == NOT_RESOLVED
    # nu after 50 taps: 60 taps reaching 0.636, or 0.645; only 20 taps done
    taps = np.arange(1, 61)
    curve = 0.617 + 0.019 * (1 - np.exp(-taps / 12.0)) / (1 - np.exp(-50 / 12.0))
    good = _case(pour, curve + rng.normal(0, 2e-4, (4, 60)))
    assert abs(good.mean["solids_fraction"][49] - 0.636) < 1e-3
    assert _row_nu_at(good, 50, THESIS["nu_periodic_50"], "nu50").verdict[0] == AGREES
    high = _case(pour, curve + 0.009 + rng.normal(0, 2e-4, (4, 60)))
    assert _row_nu_at(high, 50, THESIS["nu_periodic_50"], "nu50").verdict[0] == DISAGREES
    short = _case(pour, (curve + rng.normal(0, 2e-4, (4, 60)))[:, :20])
    row = _row_nu_at(short, 50, THESIS["nu_periodic_50"], "nu50")
    assert row.verdict[0] == NOT_RESOLVED and row.taps == "20 of 50"
    # realizations of unequal length: the mean and the listed realizations are all at the common tap
    nu = curve + rng.normal(0, 2e-4, (4, 60))
    uneven = _case(pour, np.where(np.arange(60) < [[60], [45], [30], [30]], nu, np.nan))
    uneven.n_taps = np.array([60, 45, 30, 30])
    row = _row_nu_at(uneven, 50, THESIS["nu_periodic_50"], "nu50")
    assert row.taps == "30 of 50" and row.verdict[0] == NOT_RESOLVED
    assert row.value.endswith(f"(at tap 30; realizations: {', '.join(f'{x:.4f}' for x in sorted(nu[:, 29]))})")
    # the slower rise: solid walls make half the way to 0.636 that periodic walls make, or the same
    solid_pour = 0.589 + rng.normal(0, 0.0005, 4)
    slow = _case(solid_pour, solid_pour[:, None] + 0.5 * (curve - 0.617) / 0.019 * (0.636 - solid_pour[:, None]))
    assert _row_slower(good, slow, "rise").verdict[0] == AGREES
    assert _row_slower(slow, good, "rise").verdict[0] == DISAGREES
    same = _case(solid_pour, solid_pour[:, None] + (curve - 0.617) / 0.019 * (0.636 - solid_pour[:, None])
                 + rng.normal(0, 0.003, (4, 60)))
    assert _row_slower(good, same, "rise").verdict[0] == NOT_RESOLVED


def test_the_msd_ratio_at_equal_nu_follows_lines_fitted_to_each_realization():
    from tapdem.studies.reproduce import _row_msd_ratio_at_nu, msd_against_nu

    rng = np.random.default_rng(11)
    d = 0.02

    def case(walls, nu0, rate, a, b, taps=60):
        # nu rises linearly from each pour; MSD_y per tap (x 1e7 / d) = a + b * (nu before the tap),
        # except the first tap, from the poured bed, which moves 5 more (left out of the fits)
        pour = nu0 + rng.normal(0, 5e-4, 4)
        nu = pour[:, None] + rate * np.arange(1, taps + 1)
        before = np.concatenate([pour[:, None], nu[:, :-1]], axis=1)
        y = a + b * before + rng.normal(0, 1e-3, nu.shape)
        y[:, 0] += 5.0
        msd = y * d / 1e7
        return SimpleNamespace(diameter=d, pour={"solids_fraction": pour},
                               values={"solids_fraction": nu, "msd_x": msd * 0.03, "msd_y": msd, "msd_z": msd * 0.03},
                               seeds=(1, 2, 3, 4), n_taps=np.full(4, taps), source=None, walls=walls)

    per = case("periodic", 0.617, 4e-4, 10.0, 30.0)  # reaches nu = 0.636 within its taps
    sol = case("solid", 0.589, 4e-4, -30.0, 80.0)  # ends at 0.613: 0.636 is an extrapolation
    slopes, at, (lo, hi) = msd_against_nu(sol, 1, 0.636)
    assert np.allclose(slopes, 80.0, rtol=1e-3) and np.allclose(at, -30.0 + 80.0 * 0.636, atol=1e-2)
    assert hi < 0.636 < msd_against_nu(per, 1, 0.636)[2][1]
    row = _row_msd_ratio_at_nu("ratio", (per, "periodic_vertical", 1), (sol, "solid_vertical", 1))
    expected = (10.0 + 30.0 * 0.636) / (-30.0 + 80.0 * 0.636)
    assert row.value.startswith(f"{expected:.2f} ± ") and "extrapolated: solid from ν ≤ 0.61" in row.value
    assert "periodic from" not in row.value and row.taps == "11–60 of each, fitted against ν before the tap"
    # 1.39 against the thesis's 1.34 (26.58 / 19.86), a CI of about 1e-4, but on an extrapolation: no verdict
    assert row.verdict[0] == NOT_RESOLVED and row.verdict[1].endswith("an extrapolation")
    short = case("solid", 0.589, 4e-4, -30.0, 80.0, taps=20)
    assert _row_msd_ratio_at_nu("ratio", (per, "periodic_vertical", 1), (short, "solid_vertical", 1)).verdict[0] == NOT_RESOLVED


# ---------------------------------------------------------------------- compact state


def _series(path):
    with open_run(path) as r:
        return {k: np.array(v) for k, v in r.series.items() if k != "wall_seconds"}


def test_a_compact_run_resumes_bit_for_bit(tmp_path):
    opts = tapdem.RunOptions(bulk_window=2)  # so that the bulk movement is there by tap 3
    straight = tmp_path / "straight.h5"
    with Run.create(SCENE, straight, seed=3, options=opts) as run:
        run.run(4)
    half = tmp_path / "half.h5"
    with Run.create(SCENE, half, seed=3, options=opts) as run:
        run.run(2)
    compact, light = tmp_path / "kept" / "half.h5", tmp_path / "kept" / "light.h5"
    size = compact_run(half, compact)
    assert size == os.path.getsize(compact) < os.path.getsize(half)
    assert compact_run(half, light, history=False) < size
    with open_run(compact) as r, open_run(half) as h:
        assert r.n_taps == 2 and len(r.snapshot_taps) == 0 and len(h.snapshot_taps) == 1
        assert r.namelist == h.namelist and r.seed == h.seed
        (tc, sc, mc), (th, sh, mh) = r.checkpoint(), h.checkpoint()
        assert tc == th == 2 and mc == mh and sc.keys() == sh.keys()
        assert all(np.array_equal(sc[k], sh[k]) for k in sc)
    for path in (compact, light, half):
        with Run.resume(path) as run:
            run.run(2)
    a, b, c = _series(straight), _series(compact), _series(light)
    assert a.keys() == b.keys() == c.keys() and np.isfinite(a["bulk_movement"][2:]).all()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        if k != "bulk_movement":
            np.testing.assert_array_equal(a[k], c[k], err_msg=k)
    # without the history the bulk-movement window starts again at the resume: NaN at tap 3 only
    assert np.isnan(c["bulk_movement"][2]) and c["bulk_movement"][3] == a["bulk_movement"][3]
    # the state after the resumed taps is the one that resuming the full file gives (every array;
    # the unused columns of core/wall_list are not set by the core, so a straight run may differ there)
    with open_run(half) as h, open_run(compact) as c:
        (th, hs, _), (tc, cs, _) = h.checkpoint(), c.checkpoint()
        assert th == tc == 4 and hs.keys() == cs.keys()
        assert all(np.array_equal(hs[k], cs[k]) for k in hs)


def _strings(path):
    """Every string stored in an HDF5 file (attributes, string datasets, checkpoint layouts)."""
    out = []

    def visit(name, obj):
        out.extend(str(v) for v in obj.attrs.values())
        if isinstance(obj, h5py.Dataset):
            if obj.dtype.kind in "OSU":
                out.append(str(obj[()]))
            elif name.endswith("layout") and obj.size:
                out.append(obj[()].tobytes().decode("utf-8", "replace"))

    with h5py.File(path, "r") as f:
        out.extend(str(v) for v in f.attrs.values())
        f.visititems(visit)
    return out


def test_nothing_kept_names_a_path_of_the_machine(tmp_path):
    work = tmp_path / "work"
    spec = ensemble_spec(SCENE.replace(msd=False), realizations=1, taps=2, then_gammas=(3.25,), then_taps=1)
    cluster, client = _client()
    with cluster, client:
        assert run_ensemble(spec, work, client=client, command=f"tapdem ensemble {tmp_path}/x.in --out {work}").ok
    with open_run(work / "runs" / "periodic_vertical_G3_then_G3.25" / "seed21.h5") as r:
        assert r.provenance["branch_source"].startswith(str(tmp_path))  # what is not to be kept
    kept = tmp_path / "kept"
    sizes = compact_ensemble(work, kept)
    assert sorted(sizes) == [f"runs/{c}/seed21.{e}" for c in ("periodic_vertical_G3", "periodic_vertical_G3_then_G3.25")
                             for e in ("h5", "tsv")]
    texts = [(kept / "ensemble.json").read_text()]
    for p in kept.rglob("*.h5"):
        texts += _strings(p)
    texts += [p.read_text() for p in kept.rglob("*.tsv")]
    root = str(tmp_path)
    assert texts and not [t for t in texts if root in t or "/tmp" in t]
    doc = json.loads(texts[0])
    assert doc["commands"][-1]["command"] == f"tapdem ensemble x.in --out {os.path.relpath(work, work)}"
    # ... and what was made relative reads: the branch's source, the runs of the statistics
    with open_run(kept / "runs" / "periodic_vertical_G3_then_G3.25" / "seed21.h5") as r:
        assert r.provenance["branch_source"] == "runs/periodic_vertical_G3/seed21.h5"
        assert os.path.exists(kept / r.provenance["branch_source"])
    ens = open_ensemble(kept)
    assert all(os.path.exists(p) for c in ens for p in c.runs)
    assert portable_text("a tcp://10.0.0.1:8786 b/c /x/y/z.in", start="/x") == "a tcp://10.0.0.1:8786 b/c y/z.in"


def _one_run_ahead(chapter4, tmp_path, taps: int):
    """A copy of the Chapter 4 working ensemble whose periodic seed 21 has run ``taps`` taps further."""
    work = tmp_path / "work"
    shutil.copytree(chapter4.work, work)
    with Run.resume(work / "runs" / "periodic_vertical_G3" / "seed21.h5") as run:
        run.run(taps)
    return work


def test_the_msd_of_realizations_of_unequal_length_is_averaged_over_the_same_taps(chapter4, tmp_path, monkeypatch):
    # one periodic realization two taps ahead of the others: every MSD row averages taps 1-3 of each
    work = _one_run_ahead(chapter4, tmp_path, 2)
    clone = tmp_path / "clone"
    compact_ensemble(work, clone / "reproduce" / "chapter4")
    monkeypatch.chdir(clone)
    assert cli.main(["reproduce", "chapter4", "--bed", "thesis", "--no-run", "--inputs", INPUTS,
                     "--out", "pages", "--runs", "nowhere"]) == 0
    rows = (clone / "pages" / "chapter4.md").read_text(encoding="utf-8").splitlines()
    d = 2 * SCENE.radius
    msd = {}
    for walls in ("periodic", "solid"):
        per_run = []
        for p in sorted((work / "runs" / f"{walls}_vertical_G3").glob("seed*.h5")):
            with open_run(p) as r:
                assert r.n_taps == (5 if p.name == "seed21.h5" and walls == "periodic" else 3)
                per_run.append(np.mean(r.series["msd_y"][:3]) / d * 1e7)
        msd[walls] = per_run
        row = [r for r in rows if r.startswith(f"| MSD_y per tap × 10⁷/d, {walls} walls")]
        assert len(row) == 1 and row[0].split(" | ")[2].split(" ± ")[0] == f"{np.mean(per_run):.2f}"
        assert row[0].split(" | ")[4] == "1–3 of each (thesis: not stated, late: Fig. 4.3 shows 2526–2527)"
    ratio = [r for r in rows if r.startswith("| MSD_y periodic ÷ solid walls (Table 4.1)")]
    assert len(ratio) == 1 and ratio[0].split(" | ")[2].split(" ± ")[0] == f"{np.mean(msd['periodic']) / np.mean(msd['solid']):.2f}"
    assert ratio[0].split(" | ")[4] == "1–3 of each (thesis: not stated, late: Fig. 4.3 shows 2526–2527)"


def test_keeping_again_rewrites_only_the_runs_that_advanced(chapter4, tmp_path):
    kept = tmp_path / "kept"
    shutil.copytree(chapter4.kept, kept)
    with open_run(kept / "runs" / "periodic_vertical_G3" / "seed21.h5") as r:
        assert "python/history" in r.checkpoint()[1]  # kept with the bulk-movement window
    before = {p: p.read_bytes() for p in kept.rglob("*") if p.is_file()}  # runs, manifest, statistics
    assert compact_ensemble(chapter4.work, kept, history=False) == {}  # nothing advanced: nothing rewritten
    assert {p: p.read_bytes() for p in kept.rglob("*") if p.is_file()} == before
    work = _one_run_ahead(chapter4, tmp_path, 1)
    assert list(compact_ensemble(work, kept, history=False)) == [f"runs/periodic_vertical_G3/seed21.{e}"
                                                                  for e in ("h5", "tsv")]
    with open_run(kept / "runs" / "periodic_vertical_G3" / "seed21.h5") as r:
        assert r.n_taps == 4 and "python/history" not in r.checkpoint()[1]


def test_a_working_directory_seeded_from_the_kept_state_continues_it(chapter4, tmp_path):
    work = tmp_path / "chapter4"
    copied = seed_from_kept(str(chapter4.kept), str(work), [chapter4.spec])
    assert len(copied) == 6 and (work / "ensemble.json").exists()
    longer = ensemble_spec(SCENE, realizations=2, taps=4, walls=CHAPTERS["chapter4"].walls)
    cluster, client = _client()
    with cluster, client:
        report = run_ensemble(longer, work, client=client)
    assert report.ok and {r["how"] for r in report.results} == {"resumed"}
    for rel in [r for r in chapter4.sizes if r.endswith(".h5")]:
        kept, full, new = _series(chapter4.kept / rel), _series(chapter4.work / rel), _series(work / rel)
        for k in kept:
            np.testing.assert_array_equal(kept[k], full[k])
            np.testing.assert_array_equal(new[k][:3], full[k], err_msg=k)
        assert len(new["tap"]) == 4


def test_the_thesis_bed_chapters_share_their_common_cases():
    """Chapter 5's vertical taps are Chapter 4's solid walls, and Chapter 3's base is Chapter 4's
    periodic walls: the same namelist, options and source, so the same runs; the other cases differ."""
    specs = {k: {c.name: c for c in bed_specs(k, "thesis", inputs=INPUTS)[0][0].cases} for k in CHAPTERS}
    ch4 = specs["chapter4"]
    assert specs["chapter5"]["solid_vertical_G3"].identity() == ch4["solid_vertical_G3"].identity()
    assert specs["chapter3"]["periodic_vertical_G3"].identity() == ch4["periodic_vertical_G3"].identity()
    assert specs["chapter5"]["solid_horizontal_G3"].identity() != ch4["solid_vertical_G3"].identity()


def test_a_chapter_starts_its_shared_cases_from_another_chapters_kept_runs(chapter4, tmp_path):
    kept_root = str(chapter4.kept.parent)
    # a Chapter 5 of the same scene: its solid vertical case is the kept Chapter 4's solid case
    ch5 = ensemble_spec(SCENE, realizations=2, taps=4, walls=("solid",), directions=("vertical", "horizontal"))
    work = tmp_path / "chapter5"
    copied = _seed_from_shared("chapter5", kept_root, str(work), [ch5])
    assert sorted(os.path.relpath(p, work) for p in copied) == [f"runs/solid_vertical_G3/seed{s}.h5"
                                                                for s in ch5.seeds]
    assert _seed_from_shared("chapter5", kept_root, str(work), [ch5]) == []  # nothing longer to take
    assert _seed_from_shared("chapter4", kept_root, str(work), [ch5]) == []  # not from its own chapter
    # another scene has no common case
    other = ensemble_spec(SCENE.replace(friction=0.2), realizations=2, taps=4, walls=("solid",))
    assert _seed_from_shared("chapter5", kept_root, str(tmp_path / "other"), [other]) == []
    cluster, client = _client()
    with cluster, client:
        report = run_ensemble(ch5, work, client=client)
    assert report.ok, report.failures
    how = {(r["case"], r["seed"]): r["how"] for r in report.results}
    assert {how[("solid_vertical_G3", s)] for s in ch5.seeds} == {"resumed"}
    assert {how[("solid_horizontal_G3", s)] for s in ch5.seeds} == {"created"}
    for s in ch5.seeds:  # the kept taps, continued: the first three are Chapter 4's own, bit for bit
        rel = os.path.join("runs", "solid_vertical_G3", f"seed{s}.h5")
        ch4_series, new = _series(chapter4.work / rel), _series(work / rel)
        assert len(new["tap"]) == 4
        for k in ch4_series:
            np.testing.assert_array_equal(new[k][:3], ch4_series[k], err_msg=k)
    # a base case that branches at tap 2 cannot start from a run at tap 3 (its checkpoint at 2 is gone)
    ch3 = ensemble_spec(SCENE, realizations=2, taps=2, then_gammas=(3.25,), then_taps=1)
    assert _seed_from_shared("chapter3", kept_root, str(tmp_path / "ch3"), [ch3]) == []
    ch3 = ensemble_spec(SCENE, realizations=2, taps=3, then_gammas=(3.25,), then_taps=1)
    assert len(_seed_from_shared("chapter3", kept_root, str(tmp_path / "ch3"), [ch3])) == 2


def test_a_chapter_starts_its_cases_from_the_accuracy_studys_kept_reference(chapter4, tmp_path):
    """The thesis-bed accuracy study's reference is Chapter 4's periodic case: its kept runs
    (reproduce/accuracy) seed Chapter 4 as another chapter's would."""
    root = tmp_path / "kept"
    shutil.copytree(chapter4.kept, root / "accuracy")
    work = tmp_path / "chapter4"
    copied = _seed_from_shared("chapter4", str(root), str(work), [chapter4.spec])
    assert sorted(os.path.relpath(p, work) for p in copied) == sorted(
        os.path.join("runs", c.name, f"seed{s}.h5") for c in chapter4.spec.cases for s in chapter4.spec.seeds)


def test_every_chapter_runs_the_thesis_protocol_whatever_the_defaults(monkeypatch):
    """The chapters name the thesis's fixed relaxation themselves: with RunOptions' default changed
    (as a speed knob made default would), their cases, and so the identity of the kept runs, stay."""
    import tapdem.studies.reproduce as rp
    from tapdem.experiment import RunOptions
    from tapdem.simulation import RelaxPolicy

    before = {(k, bed): [(c.name, c.identity()) for s in rp.bed_specs(k, bed, inputs=INPUTS)[0] for c in s.cases]
              for k in CHAPTERS for bed in ("small", "thesis")}
    assert all(c.options.relax == RelaxPolicy(mode="fixed", rest_region=1.0) for k in CHAPTERS
               for s in rp.bed_specs(k, "thesis", inputs=INPUTS)[0] for c in s.cases)

    class Defaults(RunOptions):  # RunOptions() with another default relaxation
        def __init__(self, **kw):
            kw.setdefault("relax", RelaxPolicy(mode="rest", rest_region=0.5))
            super().__init__(**kw)

    monkeypatch.setattr(rp, "RunOptions", Defaults)
    after = {(k, bed): [(c.name, c.identity()) for s in rp.bed_specs(k, bed, inputs=INPUTS)[0] for c in s.cases]
             for k in CHAPTERS for bed in ("small", "thesis")}
    assert after == before


def test_every_chapter_turns_off_every_speed_knob_its_inputs_turn_on(tmp_path):
    """The chapters run the thesis protocol whatever the scene files say: with every knob of the
    accuracy study switched on in every input (as a knob made default would be), the cases, and so
    the identity of the kept runs, are the same as from the shipped inputs."""
    import tapdem.studies.reproduce as rp
    from tapdem.studies.study_thesis import KNOBS

    on = {name: value for k in KNOBS.values() for name, value in k.scene if name in tapdem.THESIS_KNOBS}
    assert set(on) == set(tapdem.THESIS_KNOBS)  # p, sleeping spheres, single precision
    inputs = tmp_path / "inputs"
    shutil.copytree(INPUTS, inputs)
    for f in inputs.glob("ch[345]_*.in"):
        scene = tapdem.Scene.from_namelist(str(f))
        assert all(getattr(scene, n) != v for n, v in on.items()), f.name  # so that the knobs are seen
        scene.replace(**on).to_namelist(str(f))

    def cases(where):
        return {(k, bed): [(c.name, c.identity()) for s in rp.bed_specs(k, bed, inputs=str(where))[0]
                           for c in s.cases] for k in CHAPTERS for bed in ("small", "thesis")}

    assert cases(inputs) == cases(INPUTS)


def test_no_run_writes_the_page_from_the_kept_state_alone(chapter4, tmp_path, monkeypatch):
    clone = tmp_path / "clone"
    shutil.copytree(chapter4.kept, clone / "reproduce" / "chapter4")
    monkeypatch.chdir(clone)
    assert cli.main(["reproduce", "chapter4", "--bed", "thesis", "--no-run", "--inputs", INPUTS,
                     "--out", "pages", "--runs", "nowhere"]) == 0
    assert not (clone / "nowhere").exists()
    text = (clone / "pages" / "chapter4.md").read_text(encoding="utf-8")
    assert "`reproduce/chapter4`" in text and str(tmp_path) not in text
    for png in ("chapter4_nu.png", "chapter4_msd.png"):
        assert f"({png})" in text and (clone / "pages" / png).stat().st_size > 10_000
    # the table's numbers are the run files'
    d = 2 * SCENE.radius
    rows = [line for line in text.splitlines() if line.startswith("| ") and line.count("|") == 7]
    assert rows[0].startswith("| quantity | thesis | tapdem")
    for walls in CHAPTERS["chapter4"].walls:
        runs = sorted((chapter4.work / "runs" / f"{walls}_vertical_G3").glob("seed*.h5"))
        msd, dts = {ax: [] for ax in "xyz"}, set()
        for p in runs:
            with open_run(p) as r:
                for ax in "xyz":
                    msd[ax].append(np.mean(r.series[f"msd_{ax}"]) / d * 1e7)
                dts.add(r.scene.dt)
        row = [r for r in rows if r.startswith(f"| MSD_y per tap × 10⁷/d, {walls} walls")]
        assert len(row) == 1 and row[0].split(" | ")[2].split(" ± ")[0] == f"{np.mean(msd['y']):.2f}"
        assert row[0].endswith("| **not resolved** (3 of the 50 taps it needs) |")  # 3 taps: no verdict yet
        # one dt rule for every cell: no cell is scaled to the thesis's quoted dt on its own
        assert not [r for r in rows if "thesis's dt" in r]
    pours = []
    for p in sorted((chapter4.work / "runs" / "periodic_vertical_G3").glob("seed*.h5")):
        with open_run(p) as r:
            pours.append(r.provenance["pour_solids_fraction"])
    nu0 = [r for r in rows if r.startswith("| poured ν₀, periodic walls")][0]
    assert nu0.split(" | ")[2].split(" ± ")[0] == f"{np.mean(pours):.4f}"
    # nu after 50 taps with 3 taps done is not resolved, whatever the numbers
    nu50 = [r for r in rows if r.startswith("| ν after 50 taps")][0]
    assert "| 3 of 50 |" in nu50 and "**not resolved** (3 of the 50 taps it needs)" in nu50


def test_chapter3_and_chapter5_pages_hold_their_rows(chapter4, tmp_path):
    """Chapter 3 with its branches and Gamma sweep, Chapter 5 with Chapter 4's periodic case beside it."""
    ch3 = [ensemble_spec(SCENE, realizations=2, taps=2, then_gammas=(2.75, 3.25), then_taps=1),
           ensemble_spec(SCENE, realizations=2, taps=2, gammas=(4.0,))]
    ch5 = [ensemble_spec(SCENE, realizations=2, taps=2, walls=("solid",),
                         directions=("vertical", "horizontal", "alternating"))]
    cluster, client = _client()
    with cluster, client:
        for key, specs in (("chapter3", ch3), ("chapter5", ch5)):
            assert run_ensemble(specs, tmp_path / key, client=client).ok
    pages = tmp_path / "pages"
    pages.mkdir()
    ch4 = open_ensemble(chapter4.kept)
    texts = {}
    for key, specs in (("chapter3", ch3), ("chapter5", ch5)):
        path = write_page(key, open_ensemble(tmp_path / key), specs, Scale(2, 2, 1, 2), bed="thesis", out=str(pages),
                          source=str(tmp_path / key), others={"chapter4": ch4})
        texts[key] = Path(path).read_text(encoding="utf-8")
    t3, t5 = texts["chapter3"], texts["chapter5"]
    assert "(chapter3_gamma.png)" in t3 and (pages / "chapter3_gamma.png").exists()
    sweep = [line for line in t3.splitlines() if line.startswith("| ν(Γ) after N taps peaks above Γ = 3")]
    assert len(sweep) == 1 and "| N = 2 of 650 |" in sweep[0] and "**not resolved**" in sweep[0]
    branch = [line for line in t3.splitlines() if line.startswith("| branches:")]
    assert len(branch) == 1 and "| 1 of 6000 |" in branch[0]
    # the Chapter 6 claim reads Chapter 4's periodic ensemble: its taps are Chapter 4's 3
    ratio = [line for line in t5.splitlines() if line.startswith("| taps to reach ν = 0.636")]
    assert len(ratio) == 1 and "| 2 and 3 |" in ratio[0]
    # the row is the rule applied to these two cases in this order (periodic first): swapped, it differs
    from tapdem.studies.reproduce import _row_taps_ratio

    ens5 = open_ensemble(tmp_path / "chapter5")
    per, alt = ch4["periodic_vertical_G3"], ens5["solid_alternating_G3"]
    assert ratio[0] == _row_taps_ratio(per, alt).cells()
    assert _row_taps_ratio(alt, per).cells() != ratio[0]
    assert len([line for line in t5.splitlines() if line.startswith("| MSD") and " per tap × 10⁷/d, " in line]) == 12


def test_a_shorter_gamma_sweep_is_described_as_run_and_leaves_the_base_scale_alone(tmp_path):
    """Chapter 3 whose Gamma sweep has fewer realizations and taps than its base so far: the scale
    table gives the base's realizations and taps, and the sweep's row the N and realizations it ran."""
    base = ensemble_spec(SCENE, realizations=2, taps=2, then_gammas=(2.75, 3.25), then_taps=1)
    sweep = ensemble_spec(SCENE, realizations=1, taps=1, gammas=(4.0,))
    asked = [base, ensemble_spec(SCENE, realizations=2, taps=2, gammas=(4.0,))]
    cluster, client = _client()
    with cluster, client:
        assert run_ensemble([base, sweep], tmp_path / "chapter3", client=client).ok
    pages = tmp_path / "pages"
    pages.mkdir()
    path = write_page("chapter3", open_ensemble(tmp_path / "chapter3"), asked, Scale(2, 2, 1, 2), bed="thesis",
                      out=str(pages), source=str(tmp_path / "chapter3"))
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    assert "| realizations per case | 25 | 2 |" in lines
    assert [line for line in lines if line.startswith("| taps |")][0].endswith("| 2, then 1 at each new Γ |")
    row = [line for line in lines if line.startswith("| ν(Γ) after N taps (Fig. 3.1) |")]
    assert len(row) == 1 and row[0].endswith("| Γ = 3, 4, N = 1 (of 2 asked for), 1 realizations (of the 2 asked "
                                             "for) (Γ = 3: the base's 2) |")
    peak = [line for line in lines if line.startswith("| ν(Γ) after N taps peaks above Γ = 3")]
    assert len(peak) == 1 and "| N = 1 of 650 |" in peak[0]


def test_a_page_names_the_cases_not_run_yet_and_leaves_their_rows_unresolved(tmp_path):
    """Chapter 3 with only its Gamma = 3 base run: the page is written, says which cases have no runs,
    and every row that needs them is *not resolved*, while the base's rows are judged from its runs."""
    ch3 = [ensemble_spec(SCENE, realizations=2, taps=2, then_gammas=(2.75, 3.25), then_taps=1),
           ensemble_spec(SCENE, realizations=2, taps=2, gammas=(4.0,))]
    base_only = ensemble_spec(SCENE, realizations=2, taps=2)
    assert [c.name for c in base_only.cases] == [ch3[0].cases[0].name]
    cluster, client = _client()
    with cluster, client:
        assert run_ensemble(base_only, tmp_path / "chapter3", client=client).ok
    pages = tmp_path / "pages"
    pages.mkdir()
    path = write_page("chapter3", open_ensemble(tmp_path / "chapter3"), ch3, Scale(2, 2, 1, 2), bed="thesis",
                      out=str(pages), source=str(tmp_path / "chapter3"))
    text = Path(path).read_text(encoding="utf-8")
    idle = [c.name for s in ch3 for c in s.cases][1:]
    assert len(idle) == 3
    note = [line for line in text.splitlines() if line.startswith("**Not run yet:**")]
    assert len(note) == 1 and all(f"`{n}`" in note[0] for n in idle) and f"`{ch3[0].cases[0].name}`" not in note[0]
    branch = [line for line in text.splitlines() if line.startswith("| branches:")]
    assert len(branch) == 1 and "| 0 + 0 |" in branch[0] and "**not resolved**" in branch[0]
    sweep = [line for line in text.splitlines() if line.startswith("| ν(Γ) after N taps")]
    assert len(sweep) == 1 and "no runs yet at Γ = 4" in sweep[0] and "**not resolved**" in sweep[0]
    nu0 = [line for line in text.splitlines() if line.startswith("| poured ν₀")]
    assert len(nu0) == 1 and "| 2 | pour |" in nu0[0]  # the base's two pours are read
    assert (pages / "chapter3_nu.png").exists()


def test_a_page_of_a_chapter_without_any_run_is_refused(tmp_path):
    spec = ensemble_spec(SCENE, realizations=1, taps=1)
    other = ensemble_spec(SCENE.replace(seed=5), realizations=1, taps=1, gammas=(4.0,))
    cluster, client = _client()
    with cluster, client:
        assert run_ensemble(other, tmp_path / "ch", client=client).ok
    with pytest.raises(tapdem.InputError, match="has no runs of"):
        write_page("chapter3", open_ensemble(tmp_path / "ch"), [spec], Scale(1, 1, 1, 1), bed="thesis",
                   out=str(tmp_path), source=str(tmp_path / "ch"))


def test_a_page_names_every_build_that_started_its_runs(chapter4, tmp_path, monkeypatch):
    # a kept ensemble grows over sessions: a run created by another build must not be credited to the
    # first run's build
    clone = tmp_path / "clone"
    shutil.copytree(chapter4.kept, clone / "reproduce" / "chapter4")
    runs = sorted((clone / "reproduce" / "chapter4" / "runs").glob("*/seed*.tsv"))  # what a page reads
    with open_run(runs[0]) as r:
        first = r.provenance["git_commit"]
    other = "0123456789abcdef0123456789abcdef01234567"
    assert first != other

    def set_commit(path, commit):
        head, rest = path.read_text(encoding="utf-8").split("\n", 1)
        hash_, magic, version, doc = head.split(" ", 3)  # "# tapdem-series 1 {json}"
        doc = json.loads(doc)
        doc["provenance"]["git_commit"] = commit
        path.write_text(f"{hash_} {magic} {version} {json.dumps(doc)}\n{rest}", encoding="utf-8")

    set_commit(runs[-1], other)
    with open_run(runs[-1]) as r:
        assert r.provenance["git_commit"] == other
    monkeypatch.chdir(clone)

    def first_line():
        assert cli.main(["reproduce", "chapter4", "--bed", "thesis", "--no-run", "--inputs", INPUTS,
                         "--out", "pages", "--runs", "nowhere"]) == 0
        return (clone / "pages" / "chapter4.md").read_text(encoding="utf-8").splitlines()[2]

    line = first_line()
    shown = f"`{first[:12]}" + ("-dirty`" if first.endswith("-dirty") else "`")  # a build of a dirty tree says so
    assert f"(its runs started by builds of commits {shown} and `{other[:12]}`)" in line
    set_commit(runs[-1], first)
    assert f"(its runs started by a build of commit {shown})" in first_line()


def test_the_scale_table_gives_each_realization_s_taps_where_cases_were_tapped_on():
    """A chapter whose solid-walled case was tapped on toward the thesis's state (--to-state) past
    the taps its periodic case has: the scale table's taps are those every realization reached, and
    then each realization's own, case by case, so that the page does not say 60 of a case tapped
    to 202. Where every realization has the same taps, the one number alone."""
    from tapdem.studies.reproduce import _scale_table

    def case(n_taps):
        return SimpleNamespace(source=None, gamma=3.0, seeds=tuple(range(1, len(n_taps) + 1)),
                               n_taps=np.array(n_taps), values={"wall_seconds": np.full((len(n_taps), 3), 2.0)})

    ens = {"periodic_vertical_G3": case([60, 60]), "solid_vertical_G3": case([202, 80])}
    names = list(ens)
    rows = _scale_table(SCENE, Scale(2, 60), "thesis", "chapter4", ens, names)
    taps = [r for r in rows if r.startswith("| taps |")][0]
    assert taps.endswith("| 60 (every realization); each realization's taps: periodic_vertical_G3 60, 60; "
                         "solid_vertical_G3 202, 80 |")
    ens["solid_vertical_G3"] = case([60, 60])
    taps = [r for r in _scale_table(SCENE, Scale(2, 60), "thesis", "chapter4", ens, names) if r.startswith("| taps |")][0]
    assert taps.endswith("| 60 |")
