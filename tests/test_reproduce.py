"""The reproduce pages: every number in a page's tables is the ensemble's, read from the run files."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

import tapdem
from tapdem.ensemble import ensemble_spec, run_ensemble
from tapdem.reproduce import CHAPTERS, Scale, THESIS, chapter_specs, write_page
from tapdem.runfile import open_run

INPUTS = str(Path(__file__).resolve().parents[1] / "inputs")
#: 64 spheres, short pour and relaxations: the page is what is tested here, not the physics
SCENE = tapdem.Scene().replace(n_particles=64, box=(0.08, 0.3, 0.08), msd=True, settle_time=0.5,
                               relaxation_time=0.05, seed=21)


@pytest.fixture(scope="module")
def chapter4(tmp_path_factory):
    """A tiny Chapter 4 ensemble (3 wall types x 2 realizations x 2 taps) on an in-process cluster."""
    from distributed import Client, LocalCluster

    out = tmp_path_factory.mktemp("ch4") / "runs"
    spec = ensemble_spec(SCENE, realizations=2, taps=2, walls=CHAPTERS["chapter4"].walls)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        report = run_ensemble(spec, out, client=client)
    assert report.ok, report.failures
    pages = tmp_path_factory.mktemp("pages")
    page = write_page("chapter4", tapdem.open_ensemble(out), spec, Scale(2, 2), reduced=True, out=str(pages),
                      runs=str(out))
    return out, page


def test_the_msd_table_and_nu_table_hold_the_run_files_numbers(chapter4):
    out, page = chapter4
    text = open(page, encoding="utf-8").read()
    d = 2 * SCENE.radius
    for walls in CHAPTERS["chapter4"].walls:
        runs = sorted((out / "runs" / f"{walls}_vertical_G3").glob("seed*.h5"))
        assert len(runs) == 2
        per_run = []
        nu3 = []
        for p in runs:
            with open_run(p) as r:
                per_run.append([np.mean(r.series[f"msd_{a}"]) / d * 1e7 for a in "xyz"])
                nu3.append(r.series["solids_fraction"][1])
        m = np.mean(per_run, axis=0)
        row = re.search(rf"^\| Γ = 3 \| vertical \| {re.escape(walls)} \| (.+) \| 2 \|$", text, re.M)
        assert row, walls
        cells = [c.split(" ± ")[0] for c in row.group(1).split(" | ")]
        assert cells == [f"{v:.2f}" for v in m] + [f"{np.sqrt(np.sum(m * m)):.2f}"]
        # and the thesis's row beside it, as printed in Table 4.1
        key = {"periodic": "periodic_vertical", "solid": "solid_vertical", "solid-moving": "solid-moving_vertical"}
        t = THESIS["msd"][key[walls]]
        assert f"| thesis | vertical | {walls} | {t[0]:.2f} | {t[1]:.2f} | {t[2]:.2f} | {t[3]:.2f} | 5 |" in text
        nu_row = re.search(rf"^\| {re.escape(walls)}_vertical_G3 \| [^|]+ \| ([0-9.]+) ± ", text, re.M)
        assert nu_row and nu_row.group(1) == f"{np.mean(nu3):.4f}"
    for png in ("chapter4_nu.png", "chapter4_msd.png"):
        assert f"({png})" in text and os.path.getsize(os.path.join(os.path.dirname(page), png)) > 10_000


def test_reduced_and_full_scales_are_the_documented_ones():
    spec, sc, scene = chapter_specs("chapter3", reduced=True, inputs=INPUTS)
    assert scene.total_particles == 144 and scene.box == (0.12, 0.4, 0.12) and scene.msd
    assert [c.name for c in spec.cases] == ["periodic_vertical_G3", "periodic_vertical_G3_then_G2.75",
                                            "periodic_vertical_G3_then_G3.25"]
    assert spec.cases[1].source_tap == sc.taps == 40 and spec.cases[1].taps == 20 and len(spec.seeds) == 3
    spec, sc, scene = chapter_specs("chapter4", reduced=False, inputs=INPUTS)
    assert scene.total_particles == 3456 and scene.box == (0.24, 0.96, 0.24)
    assert sc == Scale(5, 3000) and [c.walls for c in spec.cases] == ["periodic", "solid", "solid-moving"]
    # the reduced chapters share one scene, so that they can share realizations
    texts = {chapter_specs(k, reduced=True, inputs=INPUTS)[0].case("solid_vertical_G3").namelist
             for k in ("chapter4", "chapter5")}
    assert len(texts) == 1
