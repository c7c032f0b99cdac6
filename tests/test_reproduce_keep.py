"""``tapdem reproduce keep CHAPTER ...``: working thesis-bed runs made elsewhere into the kept form of
docs/reproduce/README.md ("What the repository keeps"), on a tiny constructed run directory: a
64-sphere scene as the chapters' input, 2 realizations of 2 taps."""

from __future__ import annotations

import json
import os
import shutil
from types import SimpleNamespace

import h5py
import pytest

import tapdem
from tapdem import cli
from tapdem.ensemble import run_ensemble
from tapdem.experiment import Run
from tapdem.runfile import open_run
from tapdem.studies.reproduce import bed_specs, select_cases

#: 64 spheres, short pour and relaxations: the keeping is what is tested here, not the physics
SCENE = tapdem.Scene().replace(n_particles=64, box=(0.08, 0.3, 0.08), msd=True, settle_time=0.5,
                               relaxation_time=0.05, seed=21)
CASES = ("periodic_vertical_G3", "solid_vertical_G3")
SEEDS = (21, 22)  # the scene's seed and the next: the realizations of 2


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """The tiny chapters' inputs and a working Chapter 4 directory as a session of runs leaves it:
    two of its cases run to 2 taps (of the 60 the scale asks for), the third not run."""
    from distributed import Client, LocalCluster

    root = tmp_path_factory.mktemp("keep")
    inputs = root / "inputs"
    inputs.mkdir()
    for name in ("ch4_periodic.in", "ch5_vertical.in", "ch3_gamma3.in"):  # the same scene: shared cases
        SCENE.to_namelist(inputs / name, title=("tiny thesis bed", ""))
    specs = select_cases(bed_specs("chapter4", "thesis", inputs=str(inputs), realizations=2, taps=2)[0], CASES)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        report = run_ensemble(specs, root / "runs" / "chapter4", client=client,
                              command="tapdem reproduce chapter4 --bed thesis --realizations 2 --taps 2")
    assert report.ok, report.failures
    return SimpleNamespace(root=root, inputs=inputs, runs=root / "runs")


def _copy(session, tmp_path):
    runs = tmp_path / "runs"
    shutil.copytree(session.runs, runs)
    return runs, tmp_path / "kept", tmp_path / "pages"


def _keep(session, runs, kept, pages, *chapters, extra=()):
    return cli.main(["reproduce", "keep", *chapters, "--inputs", str(session.inputs), "--runs", str(runs),
                     "--kept", str(kept), "--out", str(pages), *extra])


def _files(where):
    return {p.relative_to(where): p.read_bytes() for p in where.rglob("*") if p.is_file()}


def _checkpoints(path) -> int:
    """How many checkpoints the run file holds (a slot with a state in it)."""
    with h5py.File(path, "r") as f:
        return sum(f["checkpoint"][slot]["real"].size > 0 for slot in f["checkpoint"])


def test_keep_writes_the_kept_form_with_one_checkpoint_per_realization(session, tmp_path):
    runs, kept, pages = _copy(session, tmp_path)
    assert _keep(session, runs, kept, pages, "chapter4") == 0
    ch4 = kept / "chapter4"
    # the working manifest was made whole: every case and seed of the chapter, run or not
    for manifest in (runs / "chapter4" / "ensemble.json", ch4 / "ensemble.json"):
        doc = json.loads(manifest.read_text(encoding="utf-8"))
        assert sorted(doc["cases"]) == sorted(("periodic_vertical_G3", "solid_vertical_G3", "solid-moving_vertical_G3"))
        assert all(c["seeds"] == [21, 22, 23, 24] for c in doc["cases"].values())
        assert doc["commands"][-1]["command"] == "tapdem reproduce chapter4 --bed thesis"
    assert str(tmp_path) not in (ch4 / "ensemble.json").read_text(encoding="utf-8")
    # per realization run: its per-tap series as text and one compact checkpoint, no snapshots
    kept_runs = sorted(str(p.relative_to(ch4)) for p in (ch4 / "runs").rglob("*") if p.is_file())
    assert kept_runs == sorted(f"runs/{c}/seed{s}.{e}" for c in CASES for s in SEEDS for e in ("h5", "tsv"))
    for case in CASES:
        for s in SEEDS:
            h5 = ch4 / "runs" / case / f"seed{s}.h5"
            assert _checkpoints(runs / "chapter4" / "runs" / case / f"seed{s}.h5") == 2  # the working file: two
            assert _checkpoints(h5) == 1
            with open_run(h5) as r, open_run(h5.with_suffix(".tsv")) as t:
                assert r.n_taps == t.n_taps == 2 and len(r.snapshot_taps) == 0
            # Chapter 4's pages read no bulk movement: its checkpoints are kept without the window
            with open_run(runs / "chapter4" / "runs" / case / f"seed{s}.h5") as w, open_run(h5) as r:
                assert "python/history" in w.checkpoint()[1] and "python/history" not in r.checkpoint()[1]
    assert (pages / "chapter4.md").exists()


def test_keeping_twice_appends_the_series_and_replaces_only_the_advanced_checkpoint(session, tmp_path):
    runs, kept, pages = _copy(session, tmp_path)
    assert _keep(session, runs, kept, pages, "chapter4") == 0
    ch4, work = kept / "chapter4", runs / "chapter4"
    before, manifest = _files(ch4), (work / "ensemble.json").read_bytes()
    # nothing advanced: neither the kept directory nor the working manifest changes, byte for byte
    assert _keep(session, runs, kept, pages, "chapter4", extra=["--no-pages"]) == 0
    assert _files(ch4) == before and (work / "ensemble.json").read_bytes() == manifest
    # one realization tapped once more, then kept again
    rel = os.path.join("runs", "periodic_vertical_G3", "seed21")
    series = ch4 / f"{rel}.tsv"
    inode = series.stat().st_ino
    with Run.resume(work / f"{rel}.h5") as run:
        run.run(1)
    assert _keep(session, runs, kept, pages, "chapter4", extra=["--no-pages"]) == 0
    after = _files(ch4)
    old, new = before[series.relative_to(ch4)], after[series.relative_to(ch4)]
    assert new.startswith(old) and new.count(b"\n") == old.count(b"\n") + 1  # one line appended
    assert series.stat().st_ino == inode  # the same file, extended, not a new copy
    changed = sorted(str(p) for p in after if after[p] != before.get(p))
    assert changed == sorted([f"{rel}.h5", f"{rel}.tsv", "ensemble.json", "ensemble.h5"])
    assert _checkpoints(ch4 / f"{rel}.h5") == 1
    with open_run(ch4 / f"{rel}.h5") as r:
        assert r.n_taps == 3 and r.checkpoint()[0] == 3
    doc = json.loads((work / "ensemble.json").read_text(encoding="utf-8"))
    assert [c["command"] for c in doc["commands"]].count("tapdem reproduce chapter4 --bed thesis") == 2


def test_keep_seeds_a_later_chapters_shared_case_from_the_one_kept_before(session, tmp_path):
    """Kept in the order given: Chapter 5's vertical taps are Chapter 4's solid walls, so keeping
    chapter4 then chapter5 gives Chapter 5 the same runs, byte for byte, without running them."""
    runs, kept, pages = _copy(session, tmp_path)
    assert _keep(session, runs, kept, pages, "chapter4", "chapter5", extra=["--no-pages"]) == 0
    for s in SEEDS:
        for e in ("h5", "tsv"):
            rel = os.path.join("runs", "solid_vertical_G3", f"seed{s}.{e}")
            assert (kept / "chapter5" / rel).read_bytes() == (kept / "chapter4" / rel).read_bytes()
    assert not (kept / "chapter5" / "runs" / "periodic_vertical_G3").exists()


def test_keep_refuses_what_it_does_not_do(session, tmp_path, capsys):
    runs, kept, pages = _copy(session, tmp_path)
    for extra in (["--taps", "3"], ["--cases", "solid_vertical_G3"], ["--bed", "small"], ["--no-run"]):
        assert _keep(session, runs, kept, pages, "chapter4", extra=extra) == 2
    assert _keep(session, runs, kept, pages) == 2  # no chapter
    assert _keep(session, runs, kept, pages, "all") == 2
    err = capsys.readouterr().err
    assert "--taps: not with keep" in err and "give one or more of chapter3, chapter4, chapter5" in err
    with pytest.raises(SystemExit):
        cli.main(["reproduce", "chapter4", "chapter5"])
    assert not kept.exists()
