"""``tapdem reproduce fig31`` (tapdem.studies.fig31): thesis Fig. 3.1 after 650 taps at tapdem's protocol.
Its cases are Chapter 3's Γ = 3 base scene with only the two validated speed knobs changed, at the
Gammas and scale fixed before the runs; it refuses what it does not do, naming the option."""

from __future__ import annotations

import pytest

import tapdem
from tapdem import cli
from tapdem.studies import fig31
from tapdem.studies.reproduce import CHAPTERS, FIG31_ROW, bed_specs, chapter_scene


def test_fig31_is_chapter3s_scene_with_tapdems_two_knobs_and_nothing_else():
    specs, sc, scene = fig31.fig31_specs()
    thesis = chapter_scene(CHAPTERS["chapter3"], False, "inputs")
    assert scene.steps_per_collision == tapdem.Scene().steps_per_collision == 20 and thesis.steps_per_collision == 40
    assert scene.replace(**{k: getattr(thesis, k) for k in tapdem.THESIS_KNOBS}) == thesis
    assert scene.dt == pytest.approx(thesis.dt * 2)  # Eq. 2.10: dt = t_collision / p
    (spec,) = specs
    assert [c.gamma for c in spec.cases] == [3.0, 4.0, 5.0] and spec.seeds == (1, 2)
    assert {c.walls for c in spec.cases} == {"periodic"} and {c.direction for c in spec.cases} == {"vertical"}
    assert all(c.taps == 650 and c.options.relax.mode == "rest" and c.options.relax.rest_region == 0.8
               for c in spec.cases)
    # the same pours as Chapter 3's base only in seed, not in trajectory: another time step
    base = bed_specs("chapter3", "thesis")[0][0].cases[0]
    assert base.options.relax.mode == "fixed" and spec.cases[0].namelist != base.namelist


def test_fig31_refuses_what_it_does_not_do(capsys, tmp_path):
    for extra in (["--bed", "small"], ["--then-taps", "10"], ["--sweep-taps", "650"], ["--to-state"],
                  ["--taps", "0"]):
        assert cli.main(["reproduce", "fig31", "--runs", str(tmp_path / "runs"), "--kept", str(tmp_path / "kept"),
                         "--no-run", *extra]) == 2, extra
    err = capsys.readouterr().err
    assert "fig31: only on the thesis bed" in err and "--then-taps: only for Chapter 3" in err
    assert "--sweep-taps: only for Chapter 3" in err and "--to-state: only for the thesis chapters" in err
    assert "taps: must be an integer >= 1" in err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "kept").exists()


def _tiny_inputs(tmp_path):
    """A 64-sphere stand-in for the thesis's Chapter 3 and 4 scenes (``--inputs``)."""
    tiny = tapdem.Scene().replace(n_particles=64, box=(0.08, 0.3, 0.08), msd=True, settle_time=0.5,
                                  relaxation_time=0.05, seed=1)
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    for name in ("ch4_periodic.in", "ch3_gamma3.in"):
        tiny.to_namelist(inputs / name, title=("tiny thesis bed", ""))
    return inputs


def test_fig31_runs_resumes_and_keeps_its_ensemble_without_the_window(tmp_path, monkeypatch, capsys):
    """The command on a tiny stand-in for the thesis's scenes (``--inputs``: 64 spheres) and a scale
    of 3 taps: every Γ and seed run to 2 taps (a session's shorter ``--taps``) and kept, each with its
    one checkpoint and no bulk-movement window (no page reads it); then run on to the scale's 3 from
    the kept files alone and kept again: done, each keeps its series and no checkpoint (a finished
    study), and asking for more taps is refused, naming the file."""
    from tapdem.runfile import open_run

    monkeypatch.setattr(fig31, "SCALE", fig31.Scale(2, 3))
    inputs = _tiny_inputs(tmp_path)
    common = ["--inputs", str(inputs), "--kept", str(tmp_path / "kept"), "--workers", "1", "--no-pages"]
    assert cli.main(["reproduce", "fig31", "--taps", "2", "--keep", "--runs", str(tmp_path / "runs"), *common]) == 0
    kept = tmp_path / "kept" / "fig31" / "runs"
    assert sorted(p.name for p in kept.iterdir()) == [f"periodic_vertical_G{g}" for g in (3, 4, 5)]
    for g in (3, 4, 5):
        for s in (1, 2):
            with open_run(kept / f"periodic_vertical_G{g}" / f"seed{s}.h5") as r:
                tap, state, _ = r.checkpoint()
                assert r.n_taps == tap == 2 and "python/history" not in state
                assert r.scene.steps_per_collision == 20
    # a fresh working directory: the runs resume from the kept files
    assert cli.main(["reproduce", "fig31", "--keep", "--runs", str(tmp_path / "runs2"), *common]) == 0
    assert "checkpoint dropped" in capsys.readouterr().err
    for g in (3, 4, 5):
        for s in (1, 2):
            run = kept / f"periodic_vertical_G{g}" / f"seed{s}"
            assert not run.with_suffix(".h5").exists()
            with open_run(run.with_suffix(".tsv")) as t:
                assert t.n_taps == 3
    assert cli.main(["reproduce", "fig31", "--taps", "4", "--runs", str(tmp_path / "runs3"), *common]) == 4
    err = capsys.readouterr().err
    assert "seed 1: kept as finished at tap 3 without a checkpoint" in err and "seed1.tsv" in err, err


def test_fig31_writes_its_row_and_figure_on_the_chapter3_page(tmp_path):
    """End to end on the tiny stand-in: Chapter 3 run and kept at 2 taps, then fig31 run and kept;
    fig31's command rewrites the Chapter 3 page from the kept ensembles, with its row judged at the
    taps it has (2 of 650: not resolved, and it says so) and its figure."""
    inputs = _tiny_inputs(tmp_path)
    where = ["--inputs", str(inputs), "--runs", str(tmp_path / "runs"), "--kept", str(tmp_path / "kept"),
             "--out", str(tmp_path / "pages"), "--workers", "1"]
    assert cli.main(["reproduce", "chapter3", "--realizations", "2", "--taps", "2", "--then-taps", "2",
                     "--sweep-taps", "2", "--keep", *where]) == 0
    page = (tmp_path / "pages" / "chapter3.md").read_text(encoding="utf-8")
    row = [ln for ln in page.splitlines() if ln.startswith("| " + FIG31_ROW)]
    assert len(row) == 1 and "no runs yet" in row[0] and not (tmp_path / "pages" / "chapter3_fig31.png").exists()
    assert cli.main(["reproduce", "fig31", "--taps", "2", "--keep", *where]) == 0
    page = (tmp_path / "pages" / "chapter3.md").read_text(encoding="utf-8")
    row = [ln for ln in page.splitlines() if ln.startswith("| " + FIG31_ROW)]
    assert len(row) == 1 and "| 2 + 2 + 2 | N = 2 of 650 |" in row[0], row
    assert "**not resolved** (2 of the 650 taps it needs)" in row[0], row
    assert (tmp_path / "pages" / "chapter3_fig31.png").stat().st_size > 0
    assert "chapter3_fig31.png" in page and "`tapdem reproduce fig31`" in page
