"""``tapdem probe``: the measurements behind the thesis-bed verdicts (docs/reproduce/README.md), each on
a tiny run: a 64-sphere Chapter 5 ensemble (solid walls; vertical, horizontal and alternating taps
from the same pours), 2 realizations of 4 taps on the thesis protocol. Their numbers are checked
against the run files' own series, computed here without the study's helpers."""

from __future__ import annotations

import re
import shutil
from types import SimpleNamespace

import numpy as np
import pytest

import tapdem
from tapdem import cli
from tapdem.ensemble import compact_ensemble, ensemble_spec, run_ensemble
from tapdem.experiment import Run
from tapdem.runfile import open_run
from tapdem.studies.reproduce import THESIS_OPTIONS

SCENE = tapdem.Scene().replace(n_particles=64, box=(0.08, 0.3, 0.08), msd=True, settle_time=0.5,
                               relaxation_time=0.05, seed=21)
TAPS = 4


@pytest.fixture(scope="module")
def ch5(tmp_path_factory):
    from distributed import Client, LocalCluster

    root = tmp_path_factory.mktemp("probe")
    spec = ensemble_spec(SCENE, realizations=2, taps=TAPS, walls=("solid",),
                         directions=("vertical", "horizontal", "alternating"), options=THESIS_OPTIONS)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        report = run_ensemble(spec, root / "chapter5", client=client)
    assert report.ok, report.failures
    return SimpleNamespace(path=root / "chapter5", d=2 * SCENE.radius)


def _runs(ch5, case):
    out = []
    for p in sorted((ch5.path / "runs" / case).glob("seed*.h5")):
        with open_run(p) as r:
            out.append(({k: np.asarray(v) for k, v in r.series.items()}, r.provenance["pour_solids_fraction"]))
    assert len(out) == 2
    return out


def _numbers(text):
    return [float(x) for x in re.findall(r"[-+]?\d+\.\d+", text)]


def test_msd_vs_nu_fits_each_realization_and_gives_both_ratios(ch5, capsys):
    a, b = "solid_vertical_G3", "solid_horizontal_G3"
    assert cli.main(["probe", "msd-vs-nu", str(ch5.path), a, b, "--first", "1", "--nu", "0.6"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| case | realizations | taps | nu before a tap | slope of MSD_y per 0.01 of nu")
    at, mean10 = {}, {}
    for name in (a, b):
        per = []
        for series, pour in _runs(ch5, name):
            y = series["msd_y"] / ch5.d * 1e7
            before = np.concatenate([[pour], series["solids_fraction"][:-1]])
            slope, icpt = np.polyfit(before, y, 1)
            per.append((slope * 0.01, icpt + slope * 0.6, np.mean(y[-10:])))
        per = np.array(per)
        at[name], mean10[name] = per[:, 1].mean(), per[:, 2].mean()
        row = [line for line in lines if line.startswith(f"| {name} |")]
        assert len(row) == 1 and row[0].split(" | ")[1:3] == ["2", f"1 to {TAPS}"]
        cells = row[0].split(" | ")
        assert cells[4].split(" ± ")[0] == f"{per[:, 0].mean():+.2f}"
        assert cells[5].split(" ± ")[0] == f"{per[:, 1].mean():.2f}"
    ratio = lines[-1]
    assert ratio.startswith(f"MSD_y {a} / {b}: at taps 1-{TAPS} of each ")
    tap_ratio, nu_ratio = _numbers(ratio.split(": at taps")[1].split(";")[0])[0], _numbers(ratio.split("at nu =")[1])[1]
    assert tap_ratio == pytest.approx(mean10[a] / mean10[b], abs=6e-4)
    assert nu_ratio == pytest.approx(at[a] / at[b], abs=6e-4)


def test_msd_vs_nu_refuses_a_missing_case_or_directory(ch5, tmp_path, capsys):
    assert cli.main(["probe", "msd-vs-nu", str(ch5.path), "solid_vertical_G3", "periodic_vertical_G3"]) == 2
    assert cli.main(["probe", "msd-vs-nu", str(tmp_path), "solid_vertical_G3", "solid_horizontal_G3"]) == 2
    err = capsys.readouterr().err
    assert "no case periodic_vertical_G3" in err and "not an ensemble directory" in err


def test_alternating_msd_against_the_mean_of_the_two_directions(ch5, tmp_path, capsys):
    # the kept form, as a fresh clone has it: the statistics are not kept, and the probe reads it all the same
    clone = tmp_path / "chapter5"
    compact_ensemble(ch5.path, clone)
    (clone / "ensemble.h5").unlink(missing_ok=True)
    assert cli.main(["probe", "alternating-msd", str(clone), "--taps", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"{clone}: seeds 21, 22, taps {TAPS - 1}-{TAPS}, MSD per tap x 1e7/d"
    m = {case: np.array([[np.mean(s[f"msd_{ax}"][TAPS - 2:TAPS]) / ch5.d * 1e7 for ax in "xyz"]
                         for s, _ in _runs(ch5, f"solid_{case}_G3")])
         for case in ("vertical", "horizontal", "alternating")}
    for j, ax in enumerate("xyz"):
        v, h, a = (m[c][:, j] for c in ("vertical", "horizontal", "alternating"))
        line = [x for x in lines if x.startswith(f"{ax}: ")][0]
        nums = _numbers(line)
        assert nums[0] == pytest.approx(a.mean(), abs=0.006) and nums[2] == pytest.approx(((v + h) / 2).mean(), abs=0.006)
        if ax != "z":
            assert nums[6] == pytest.approx(((a - v) / (h - v)).mean(), abs=6e-4)
    assert lines[-1] == "Table 5.1, y: alternating 10.70, mean of vertical and horizontal 11.45, horizontal weight w 0.545"
    assert cli.main(["probe", "alternating-msd", str(clone), "--taps", "3"]) == 2  # odd: not 5 of each
    assert cli.main(["probe", "alternating-msd", str(clone), "--taps", str(TAPS + 2)]) == 2  # more than were run
    assert "an even number" in capsys.readouterr().err


def test_scene_msd_taps_on_from_the_checkpoint_and_leaves_the_file_alone(ch5, tmp_path, capsys):
    path = ch5.path / "runs" / "solid_vertical_G3" / "seed21.h5"
    before = path.read_bytes()
    own = SCENE.wall_friction
    assert cli.main(["probe", "scene-msd", str(path), "wall_friction", f"{own:g},0", "--taps", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert path.read_bytes() == before
    assert lines[0] == f"{path}: tap {TAPS}, wall_friction = {own:g} in the file"
    assert [x.split(": MSD")[0] for x in lines[1:]] == [f"wall_friction {own:g}: tap {TAPS + 1}",
                                                         f"wall_friction 0: tap {TAPS + 1}"]
    # at the file's own value the probe's tap is the run's next tap
    copy = tmp_path / "seed21.h5"
    shutil.copy(path, copy)
    with Run.resume(copy) as run:
        run.run(1)
    with open_run(copy) as r:
        s = {k: np.asarray(v) for k, v in r.series.items()}
    want = (f"MSD_x {s['msd_x'][-1] * 1e7 / ch5.d:.3f}, MSD_y {s['msd_y'][-1] * 1e7 / ch5.d:.3f}, "
            f"MSD_z {s['msd_z'][-1] * 1e7 / ch5.d:.3f}, nu {s['solids_fraction'][-1]:.5f}")
    assert lines[1].split(": ", 2)[2].rsplit(", ", 1)[0] == want
    assert lines[2].split(": ", 2)[2].rsplit(", ", 1)[0] != want  # frictionless walls move the bed otherwise
    for field in ("n_particles", "no_such_field"):
        assert cli.main(["probe", "scene-msd", str(path), field, "1"]) == 2
    assert cli.main(["probe", "scene-msd", str(path), "wall_friction", "-1"]) == 2
    assert "is not a real parameter of the scene" in capsys.readouterr().err


def test_scene_msd_holds_other_fields_with_set(ch5, capsys):
    """--set FIELD=VALUE holds another field for every value: the floor friction varied with the
    walls frictionless. With --set wall_friction=0, floor_friction -1 (the walls' friction, 0) and 0
    give the same tap bit for bit, as does plain wall_friction 0 with the file's floor_friction (-1);
    floor_friction 0.3 with the walls at 0 differs. Seen to fail with --set read but not applied."""
    path = ch5.path / "runs" / "solid_vertical_G3" / "seed21.h5"

    def taps(*args):
        assert cli.main(["probe", "scene-msd", str(path), *args, "--taps", "1"]) == 0
        return [ln.split(": ", 2)[2].rsplit(", ", 1)[0] for ln in capsys.readouterr().out.splitlines()[1:]]

    held = taps("floor_friction", "0,-1,0.3", "--set", "wall_friction=0")   # (a list that starts with "-" needs "--")
    plain = taps("wall_friction", "0")
    assert held[0] == held[1] == plain[0]
    assert held[2] != held[0]
    for bad in (["--set", "n_particles=3"], ["--set", "floor_friction=0"]):
        assert cli.main(["probe", "scene-msd", str(path), "floor_friction", "0", *bad]) == 2
    err = capsys.readouterr().err
    assert "--set 'n_particles' is not a real parameter" in err and "FIELD itself is the one that varies" in err
    with pytest.raises(SystemExit) as exc:       # argparse's own exit, with the usage
        cli.main(["probe", "scene-msd", str(path), "floor_friction", "0", "--set", "wall_friction"])
    assert exc.value.code == 2 and "expected FIELD=VALUE" in capsys.readouterr().err


def test_pour_compares_the_two_pours_and_the_wall_layer(tmp_path, capsys):
    """`tapdem probe pour`: one JSON line per scene, seed and method; nu0 is the pour record's, and
    the core of a solid box is recomputed here from the poured positions. A bad method is refused
    by argparse's choices."""
    import json

    from tapdem.studies.probe import wall_layer

    sc = SCENE.replace(n_particles=48, lateral_walls="solid", settle_time=1.5)
    path = tmp_path / "s.in"
    sc.to_namelist(path)
    assert cli.main(["probe", "pour", str(path), "--seeds", "2", "--methods", "column", "grow", "--rate", "400"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["method"] for r in rows] == ["column", "grow"] and all(r["at_rest"] for r in rows)
    sim = tapdem.Simulation(sc)
    rec = sim.pour(seed=2)
    assert rows[0]["nu0"] == rec.solids_fraction
    pos, rad = sim.positions, sim.radii
    h = 0.8 * rec.fill_height
    d = 2 * rad.max()
    sel = pos[:, 1] <= h
    dist = np.minimum.reduce([pos[sel, 0], sc.box[0] - pos[sel, 0], pos[sel, 2], sc.box[2] - pos[sel, 2]])
    v = 4 / 3 * np.pi * rad[sel] ** 3
    core = v[dist >= d].sum() / (h * (sc.box[0] - 2 * d) * (sc.box[2] - 2 * d))
    assert rows[0]["nu_core"] == pytest.approx(core, rel=1e-12)
    assert wall_layer(pos, rad, sc.box, h)[1] == pytest.approx(core, rel=1e-12)
    with pytest.raises(SystemExit):
        cli.main(["probe", "pour", str(path), "--methods", "shake"])


def _rest_shares(ch5, rest_ke, rest_speed):
    """{(case, direction): % of taps whose end state meets the criterion}, counted from the series."""
    out = {}
    for case in ("vertical", "horizontal", "alternating"):
        runs = _runs(ch5, f"solid_{case}_G3")
        for code, way in ((1, "vertical"), (2, "horizontal")):
            n = sum(int((s["direction"] == code).sum()) for s, _ in runs)
            if n:
                at = sum(int(((s["rest_ke"] <= rest_ke) & (s["max_speed"] <= rest_speed) & (s["direction"] == code)).sum())
                         for s, _ in runs)
                out[(case, way)] = 100 * at / n
    return out


def _printed_shares(text):
    out = {}
    for case in ("vertical", "horizontal", "alternating"):
        block = text.split(f"solid_{case}_G3 (relaxation fixed")[1].split("solid_")[0]
        for line in block.splitlines():
            m = re.match(r"\s+(vertical|horizontal): .* at rest ([\d.]+) %", line)
            if m:
                out[(case, m.group(1))] = float(m.group(2))
    return out


def test_rest_counts_the_taps_that_end_at_rest_by_the_cases_own_criterion(ch5, tmp_path, capsys):
    """The thesis protocol relaxes for a fixed time (here 0.05 s, too short for this bed to settle):
    the share of taps whose end state meets the rest criterion, per direction (the alternating case
    both), is the one counted here from the series with the case's own RelaxPolicy thresholds: the
    same runs under a policy with other thresholds (read from the manifest) give other shares."""
    import json

    relax = THESIS_OPTIONS.relax
    assert cli.main(["probe", "rest", str(ch5.path)]) == 0
    printed = _printed_shares(capsys.readouterr().out)
    assert set(printed) == {("vertical", "vertical"), ("horizontal", "horizontal"), ("alternating", "vertical"),
                            ("alternating", "horizontal")}
    assert printed == pytest.approx(_rest_shares(ch5, relax.rest_ke, relax.rest_speed), abs=0.05)
    # the same runs under a looser policy: any energy, and a rest speed at the median end speed
    speeds = np.concatenate([s["max_speed"] for c in ("vertical", "horizontal", "alternating")
                             for s, _ in _runs(ch5, f"solid_{c}_G3")])
    loose = float(np.median(speeds))
    copy = tmp_path / "chapter5"
    shutil.copytree(ch5.path, copy)
    doc = json.loads((copy / "ensemble.json").read_text(encoding="utf-8"))
    for case in doc["cases"].values():
        case["options"]["relax"].update(rest_ke=1.0, rest_speed=loose)
    (copy / "ensemble.json").write_text(json.dumps(doc), encoding="utf-8")
    assert cli.main(["probe", "rest", str(copy)]) == 0
    printed = _printed_shares(capsys.readouterr().out)
    expected = _rest_shares(ch5, 1.0, loose)
    assert printed == pytest.approx(expected, abs=0.05)
    assert 0 < sum(expected.values()) / len(expected) < 100  # some taps at rest, some not
    assert cli.main(["probe", "rest", str(tmp_path / "nothing")]) == 2
    assert "probe rest" in capsys.readouterr().err
