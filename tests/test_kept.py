"""What a repository keeps of an ensemble: append-only series files, at most one checkpoint per
realization, no checkpoint for a finished study, statistics written again from the series; and the
budget of the reproduction data the repository tracks."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import tapdem
from tapdem.ensemble import compact_ensemble, ensemble_spec, open_ensemble, run_ensemble, seed_from_kept
from tapdem.errors import TapdemIOError
from tapdem.experiment import Run
from tapdem.runfile import open_run
from tapdem.seriesfile import SeriesRun, series_path, write_series

ROOT = Path(__file__).resolve().parents[1]
SCENE = tapdem.Scene().replace(n_particles=64, box=(0.08, 0.3, 0.08), msd=True, settle_time=0.5,
                               relaxation_time=0.05, seed=21)
#: the budget of the reproduction data the repository tracks (reproduce/: distinct file contents,
#: as git stores them), stated in the README and docs/reproduce/README.md
BUDGET_MB = 80


def _client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0")
    return cluster, Client(cluster)


def _run(spec, work):
    cluster, client = _client()
    with cluster, client:
        report = run_ensemble(spec, work, client=client)
    assert report.ok, report.failures
    return report


# ---------------------------------------------------------------------- the series file


def _series(n):
    rng = np.random.default_rng(5)
    x = rng.standard_normal(n) * 1e-7
    x[1] = np.nan
    return {"tap": np.arange(1, n + 1, dtype=np.int64), "solids_fraction": 0.6 + rng.random(n) / 7,
            "msd_y": x, "at_rest": (np.arange(n) % 2).astype(np.int64)}


def test_a_series_file_reads_back_bit_for_bit_and_grows_by_appending(tmp_path):
    path = str(tmp_path / "seed1.tsv")
    full = _series(9)
    head = {k: v[:5] for k, v in full.items()}
    prov = {"git_commit": "abc", "pour_solids_fraction": 0.5912345678901234, "option_gamma_steps": (1.5, 2)}
    assert write_series(path, seed=1, namelist="&var np = 64 /\n", provenance=prov, series=head) == "written"
    first = Path(path).read_bytes()
    assert write_series(path, seed=1, namelist="&var np = 64 /\n", provenance=prov, series=head) == "unchanged"
    assert write_series(path, seed=1, namelist="&var np = 64 /\n", provenance=prov, series=full) == "appended 4"
    grown = Path(path).read_bytes()
    assert grown.startswith(first) and len(grown) > len(first)  # the old bytes are untouched: a git delta
    with open_run(path) as r:  # open_run dispatches on the suffix
        assert isinstance(r, SeriesRun) and r.n_taps == 9 and r.seed == 1 and not r.has_checkpoint
        assert r.namelist == "&var np = 64 /\n" and r.provenance == prov
        for k, v in full.items():
            assert r.series[k].dtype == v.dtype
            np.testing.assert_array_equal(r.series[k], v, err_msg=k)  # NaN where NaN, every bit elsewhere
    # a shorter record of the same trajectory leaves the file alone; another trajectory rewrites it
    assert write_series(path, seed=1, namelist="&var np = 64 /\n", provenance=prov, series=head) == "ahead"
    other = dict(full, solids_fraction=full["solids_fraction"] + np.where(np.arange(9) == 2, 1e-9, 0.0))
    assert write_series(path, seed=1, namelist="&var np = 64 /\n", provenance=prov, series=other) == "written"
    with open_run(path) as r:
        np.testing.assert_array_equal(r.series["solids_fraction"], other["solids_fraction"])


def test_a_damaged_series_file_is_refused_with_its_name(tmp_path):
    path = tmp_path / "seed1.tsv"
    write_series(str(path), seed=1, namelist="x", provenance={}, series=_series(3))
    text = path.read_text().splitlines(keepends=True)
    path.write_text("".join(text[:3]) + text[3].replace("\t", "\tx", 1))
    with pytest.raises(TapdemIOError, match="seed1.tsv: damaged series row"):
        open_run(path)
    path.write_text("not a series\n")
    with pytest.raises(TapdemIOError, match="seed1.tsv: not a tapdem series file"):
        open_run(path)


# ---------------------------------------------------------------------- a kept ensemble


@pytest.fixture(scope="module")
def ensemble(tmp_path_factory):
    root = tmp_path_factory.mktemp("kept")
    work = root / "work"
    spec = ensemble_spec(SCENE, realizations=2, taps=2, walls=("periodic",))
    _run(spec, work)
    return root, work, spec


def test_keeping_writes_series_and_one_checkpoint_and_a_continuation_appends(ensemble, tmp_path):
    root, work0, spec = ensemble
    work, kept = tmp_path / "work", tmp_path / "kept"
    shutil.copytree(work0, work)
    sizes = compact_ensemble(work, kept)
    rel = "runs/periodic_vertical_G3"
    assert sorted(sizes) == sorted(f"{rel}/seed{s}.{e}" for s in spec.seeds for e in ("h5", "tsv"))
    assert sorted(p.name for p in (kept / rel).iterdir()) == ["seed21.h5", "seed21.tsv", "seed22.h5", "seed22.tsv"]
    before = (kept / rel / "seed21.tsv").read_bytes()
    with Run.resume(work / rel / "seed21.h5") as run:
        run.run(2)
    sizes = compact_ensemble(work, kept)
    assert sorted(sizes) == [f"{rel}/seed21.h5", f"{rel}/seed21.tsv"]  # only the run that advanced
    after = (kept / rel / "seed21.tsv").read_bytes()
    assert after.startswith(before) and after.count(b"\n") == before.count(b"\n") + 2  # appended, not rewritten
    with open_run(kept / rel / "seed21.tsv") as s, open_run(work / rel / "seed21.h5") as w:
        assert s.n_taps == w.n_taps == 4
        for k in w.series:
            np.testing.assert_array_equal(s.series[k], w.series[k], err_msg=k)
    # the statistics are not kept: they are written again from the series when missing or older
    os.remove(kept / "ensemble.h5")
    ens = open_ensemble(kept)
    assert list(ens["periodic_vertical_G3"].n_taps) == [4, 2]
    assert all(p.endswith(".tsv") for p in ens["periodic_vertical_G3"].runs)


def test_a_finished_study_keeps_no_checkpoint_and_refuses_to_be_continued(ensemble, tmp_path):
    root, work0, spec = ensemble
    kept = tmp_path / "kept"
    compact_ensemble(work0, kept, checkpoints=False)
    rel = kept / "runs" / "periodic_vertical_G3"
    assert sorted(p.name for p in rel.iterdir()) == ["seed21.tsv", "seed22.tsv"]
    ens = open_ensemble(kept)
    assert list(ens["periodic_vertical_G3"].n_taps) == [2, 2]
    # a working directory seeded from it knows the realizations are done: asking for their taps runs nothing
    work = tmp_path / "work"
    copied = seed_from_kept(str(kept), str(work), [spec])
    assert sorted(os.path.basename(p) for p in copied) == ["seed21.tsv", "seed22.tsv"]
    report = _run(spec, work)
    assert {r["how"] for r in report.results} == {"finished before (kept series)"}
    # ... and asking for more is refused with what to do, not a silent new pour
    longer = ensemble_spec(SCENE, realizations=2, taps=3, walls=("periodic",))
    cluster, client = _client()
    with cluster, client:
        report = run_ensemble(longer, work, client=client)
    assert not report.ok
    assert all("without a checkpoint" in m and "cannot be continued to tap 3" in m for _, _, m in report.failures)


def test_unfinished_realizations_of_a_study_keep_their_checkpoint(ensemble, tmp_path):
    root, work0, spec = ensemble
    work, kept = tmp_path / "work", tmp_path / "kept"
    shutil.copytree(work0, work)
    longer = ensemble_spec(SCENE, realizations=2, taps=3, walls=("periodic",))
    from tapdem.ensemble import _merge_manifest

    _merge_manifest(str(work), [longer], "tapdem ensemble ... --taps 3")  # the study asks for 3; both are at 2
    with Run.resume(work / "runs" / "periodic_vertical_G3" / "seed21.h5") as run:
        run.run(1)  # seed 21 finished, seed 22 short
    compact_ensemble(work, kept, checkpoints="unfinished")
    names = sorted(p.name for p in (kept / "runs" / "periodic_vertical_G3").iterdir())
    assert names == ["seed21.tsv", "seed22.h5", "seed22.tsv"]


def test_an_old_kept_ensemble_gets_its_series_files_at_the_next_keep(ensemble, tmp_path):
    root, work0, spec = ensemble
    kept = tmp_path / "kept"
    compact_ensemble(work0, kept)
    for p in kept.rglob("*.tsv"):
        p.unlink()  # as kept before series files existed
    compact_ensemble(work0, kept)
    for p in (kept / "runs" / "periodic_vertical_G3").glob("*.h5"):
        with open_run(p) as a, open_run(series_path(str(p))) as b:
            assert a.n_taps == b.n_taps == 2
            for k in a.series:
                np.testing.assert_array_equal(a.series[k], b.series[k])


# ---------------------------------------------------------------------- the repository's weight


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True, text=True).stdout


@pytest.mark.skipif(not (ROOT / ".git").exists() or shutil.which("git") is None,
                    reason="not a git checkout: the budget is of the files git tracks")
def test_the_tracked_reproduction_data_stay_under_the_budget():
    """The distinct contents of the tracked files under reproduce/ (what a clone of the newest commit
    carries) stay under BUDGET_MB; statistics are not tracked (written again from the series)."""
    rows = [line.split() for line in _git("ls-files", "-s", "--", "reproduce").splitlines()]
    paths = [r[3] for r in rows]
    assert not [p for p in paths if p.endswith("/ensemble.h5")], "statistics are written again, not kept"
    blobs = sorted({r[1] for r in rows})
    out = subprocess.run(["git", "-C", str(ROOT), "cat-file", "--batch-check=%(objectsize)"], input="\n".join(blobs),
                         check=True, capture_output=True, text=True).stdout
    total = sum(int(x) for x in out.split()) / 1e6
    print(f"tracked reproduction data: {total:.1f} MB in {len(blobs)} distinct files (budget {BUDGET_MB} MB)")
    assert total < BUDGET_MB
    # a kept realization is a series file, with at most one compact run file beside it
    h5 = {p[:-3] for p in paths if p.endswith(".h5")}
    tsv = {p[:-4] for p in paths if p.endswith(".tsv")}
    assert h5 <= tsv, sorted(h5 - tsv)[:5]


def test_the_source_archive_carries_no_reproduction_data():
    """meson dist (the sdist of meson-python) archives what git archives: reproduce/ is export-ignore."""
    attrs = (ROOT / ".gitattributes").read_text(encoding="utf-8").split("\n")
    assert "reproduce/** export-ignore" in attrs
    if (ROOT / ".git").exists() and shutil.which("git"):
        listed = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", "HEAD"], check=True,
                                capture_output=True).stdout
        import io
        import tarfile

        names = tarfile.open(fileobj=io.BytesIO(listed)).getnames()
        assert names and not [n for n in names if n.startswith("reproduce/")]


@pytest.mark.parametrize("chapter", ["chapter3", "chapter4", "chapter5"])
def test_the_kept_cases_are_still_the_cases_the_chapter_asks_for(chapter):
    """Every case the repository keeps for a chapter has the identity (scene text with its
    comments, run options, branch source) that `tapdem reproduce` asks for today, so that a
    continuation resumes the kept runs instead of refusing them or starting again. Seen to fail
    when a parameter's namelist comment was reworded (the kept namelists keep the old words)."""
    import json

    from tapdem.ensemble import CaseSpec
    from tapdem.studies.reproduce import bed_specs

    kept = json.loads((ROOT / "reproduce" / chapter / "ensemble.json").read_text())["cases"]
    specs, _, _ = bed_specs(chapter, "thesis", inputs=str(ROOT / "inputs"))
    asked = {c.name: c for sp in specs for c in sp.cases}
    assert set(kept) <= set(asked), sorted(set(kept) - set(asked))
    for name, d in kept.items():
        old, new = CaseSpec.from_json(name, d).identity(), asked[name].identity()
        assert old == new, f"{chapter} {name}: {[k for k in old if old[k] != new[k]]} changed"
