"""`tapdem bench --write docs/performance.md` appends its record to the page's "Records" section,
its last section (docs/performance.md); the benchmark itself is never run by the tests."""

from __future__ import annotations

import shutil

import pytest

from tapdem.studies.bench import RECORDS_HEADING, write_record

from conftest import REPO

PAGE = REPO / "docs" / "performance.md"

RESULT = {
    "machine": {"cpu": "test CPU", "cores": 2, "platform": "Linux", "python": "3.11", "tapdem": "0.1.0",
                "commit": "abc1234", "date": "2026-12-17 10:00 UTC", "build": "gcc 12.2.0, -march=x86-64"},
    "particles": 3456, "dt": 6.6969e-6, "repeats": 3,
    "rest_particle_steps_per_s": 8.0e6, "rest_runs": [7.9e6, 8.0e6, 8.1e6],
    "tap_particle_steps_per_s": 1.8e7, "tap_runs": [1.7e7, 1.8e7, 1.9e7],
}


def _sections(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.startswith("## ")]


def test_the_records_are_the_last_section_of_the_page():
    assert _sections(PAGE.read_text(encoding="utf-8"))[-1] == RECORDS_HEADING


def test_a_record_lands_in_the_records_section(tmp_path):
    page = tmp_path / "performance.md"
    shutil.copy(PAGE, page)
    before = page.read_text(encoding="utf-8")
    write_record(RESULT, page, "tapdem bench --repeats 3")
    after = page.read_text(encoding="utf-8")
    assert after.startswith(before)
    added = after[len(before):]
    assert "### 2026-12-17 10:00 UTC" in added and "- build: gcc 12.2.0, -march=x86-64" in added
    assert "| particle-steps/s at rest | 8.000e+06 |" in added
    assert _sections(after) == _sections(before)          # no new section: the record is under Records


def test_a_page_without_records_gets_the_section(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# Performance\n\n## Build choices\n\ntext\n", encoding="utf-8")
    write_record(RESULT, page, "tapdem bench")
    text = page.read_text(encoding="utf-8")
    assert _sections(text) == ["## Build choices", RECORDS_HEADING]
    assert text.index(RECORDS_HEADING) < text.index("### 2026-12-17 10:00 UTC")
    write_record(RESULT, tmp_path / "new.md", "tapdem bench")
    assert _sections((tmp_path / "new.md").read_text(encoding="utf-8")) == [RECORDS_HEADING]


# ---------------------------------------------------------------- taps_per_hour_default (the 1000-taps-per-hour target)

def _tiny(**changes):
    from tapdem import Scene

    return Scene.from_namelist(str(REPO / "inputs" / "ch4_periodic.in")).replace(
        n_particles=24, box=(0.06, 0.3, 0.06), relaxation_time=0.3, **changes)


def _bench_json(tmp_path, monkeypatch, capsys, shipped):
    import json

    from tapdem import cli

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # the settled tiny bed is cached here
    _tiny(steps_per_collision=40, msd=False).to_namelist(str(tmp_path / "bed.in"))
    shipped.to_namelist(str(tmp_path / "shipped.in"))
    assert cli.main(["bench", "--json", "--repeats", "1", "--bed", str(tmp_path / "bed.in"),
                     "--input", str(tmp_path / "shipped.in")]) == 0
    return json.loads(capsys.readouterr().out)


def test_taps_per_hour_default_taps_the_input_file_as_it_is(tmp_path, monkeypatch, capsys):
    # the "shipped" file has another p than the bench bed: its own time step must be the one tapped
    shipped = _tiny(steps_per_collision=30)
    res = _bench_json(tmp_path, monkeypatch, capsys, shipped)
    assert res["taps_per_hour_default"] > 0
    assert res["taps_per_hour_default"] == 3600.0 / res["tap_cycle_default_seconds"]
    dp = res["default_protocol"]
    assert dp["steps_per_collision"] == 30 and dp["dt"] == shipped.dt != res["dt"]
    # RelaxPolicy()'s default, relaxation until the bulk is at rest; the file's imsd = 1
    assert (dp["relax"]["mode"], dp["relax"]["rest_region"]) == ("rest", 0.8) and dp["msd"]
    # at most the whole cycle tbump + tpour at the file's time step (tpour the bound)
    cycle = shipped.tap_duration + shipped.relaxation_time
    assert res["tap_cycle_default_steps"] <= cycle / shipped.dt + 2
    assert res["tap_cycle_default_relax_time"] <= shipped.relaxation_time + shipped.dt
    assert abs(res["tap_cycle_steps"] - cycle / res["dt"]) <= 2     # the bench bed's own cycle, p = 40


def test_taps_per_hour_default_starts_from_the_bench_checkpoint_when_it_fits(tmp_path, monkeypatch, capsys):
    shipped = _tiny(steps_per_collision=40)
    res = _bench_json(tmp_path, monkeypatch, capsys, shipped)
    assert res["default_protocol"]["start"] == "checkpoint" and res["taps_per_hour_default"] > 0
    # from this state the bench's own taps until rest stop early; the default tap, from the very same
    # checkpoint, is the bench's tap until the bulk is at rest (the default RelaxPolicy), not the
    # fixed cycle (on so small a bed every sphere may come to rest at the same step as the bulk)
    assert res["tap_cycle_bulk_rest_reached_rest"] and res["tap_cycle_default_reached_rest"]
    assert res["tap_cycle_bulk_rest_relax_time"] < 0.9 * shipped.relaxation_time
    assert res["tap_cycle_default_relax_time"] == res["tap_cycle_bulk_rest_relax_time"]
    cycle = shipped.tap_duration + shipped.relaxation_time
    assert res["tap_cycle_default_steps"] < 0.9 * cycle / shipped.dt


def test_a_bench_input_of_another_bed_is_refused(tmp_path, monkeypatch, capsys):
    from tapdem import cli

    _tiny().to_namelist(str(tmp_path / "bed.in"))
    _tiny().replace(n_particles=30).to_namelist(str(tmp_path / "other.in"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert cli.main(["bench", "--json", "--bed", str(tmp_path / "bed.in"), "--input", str(tmp_path / "other.in")]) == 2
    assert "--input" in capsys.readouterr().err
    assert cli.main(["bench", "--json", "--input", str(tmp_path / "missing.in")]) == 2
    err = capsys.readouterr().err
    assert "--input" in err and "missing.in" in err


def test_the_record_carries_taps_per_hour_default(tmp_path):
    res = dict(RESULT, taps_per_hour_default=150.0, tap_cycle_default_seconds=24.0, tap_cycle_default_steps=82626,
               tap_cycle_default_relax_time=0.52, tap_cycle_default_reached_rest=False,
               default_protocol={"input": "inputs/ch4_periodic.in", "steps_per_collision": 40,
                                 "relax": {"mode": "fixed", "rest_region": 1.0}})
    write_record(res, tmp_path / "p.md", "tapdem bench")
    row = [r for r in (tmp_path / "p.md").read_text().splitlines() if "taps_per_hour_default" in r]
    assert len(row) == 1 and "`inputs/ch4_periodic.in`" in row[0] and "p = 40, relax fixed;" in row[0]
    assert "24.0 s = 150 taps/hour" in row[0] and "rebuilt" not in row[0]
    # a file of another time step starts from the state, not the checkpoint: the record says so
    res["default_protocol"] = dict(res["default_protocol"], steps_per_collision=20,
                                   start="positions, velocities and spins (contact histories rebuilt: another time step)")
    write_record(res, tmp_path / "q.md", "tapdem bench")
    row = [r for r in (tmp_path / "q.md").read_text().splitlines() if "taps_per_hour_default" in r]
    assert "p = 20, relax fixed;" in row[0] and "the contact histories rebuilt: another time step)" in row[0]


# ---------------------------------------------------------------- LAMMPS's own tap cycle


def _cycle_script(tmp_path):
    import numpy as np

    from tapdem.studies.bench import LAMMPS_CYCLE_RUNS, _lammps_script
    from tapdem.scene import Scene

    scene = Scene(box=(0.06, 0.1, 0.06), n_particles=2)
    pos = np.array([[0.01, 0.01, 0.01], [0.03, 0.01, 0.03]])
    cycle = int(np.ceil((scene.tap_duration + scene.relaxation_time) / scene.dt))
    tap = int(round(scene.tap_duration / scene.dt))
    path = _lammps_script(pos, scene, tmp_path, False, LAMMPS_CYCLE_RUNS, {"tap_steps": tap, "relax_steps": cycle - tap})
    return scene, cycle, tap, path.read_text().splitlines()


def test_the_lammps_cycle_is_tapdems_fixed_cycle(tmp_path):
    """The LAMMPS cycle warms up on a still floor, moves the floor for exactly tapdem's tap steps as
    a half-sine of the tap's amplitude and frequency (the wiggle starts with its fix), then holds it
    still for the rest of tapdem's fixed cycle: the same steps in all."""
    scene, cycle, tap, lines = _cycle_script(tmp_path)
    runs = [int(line.split()[1]) for line in lines if line.startswith("run ")]
    floors = [line for line in lines if line.startswith("fix floor")]
    assert len(runs) == 3 and runs[1] == tap and runs[1] + runs[2] == cycle
    assert len(floors) == 3 and "wiggle" not in floors[0] and "wiggle" not in floors[2]
    w = floors[1].split()
    k = w.index("wiggle")
    assert w[k + 1] == "y" and float(w[k + 2]) == pytest.approx(scene.tap_amplitude, rel=1e-12)
    assert float(w[k + 3]) == pytest.approx(1.0 / scene.tap_frequency, rel=1e-12)
    assert tap * scene.dt == pytest.approx(0.5 / scene.tap_frequency, abs=scene.dt)  # half a period: up and back
    # the moving floor is made (and so starts its motion) right before the tap's run
    i = lines.index(floors[1])
    assert lines[i - 1] == "unfix floor" and lines[i + 1] == f"run {tap}"


@pytest.mark.skipif(shutil.which("lmp") is None, reason="LAMMPS (lmp) is not installed")
def test_lammps_runs_the_cycle(tmp_path):
    import numpy as np

    from tapdem.studies.bench import run_lammps_cycle
    from tapdem.scene import Scene

    scene = Scene(box=(0.06, 0.1, 0.06), n_particles=2)
    pos = np.array([[0.01, 0.0101, 0.01], [0.03, 0.0101, 0.03]])
    cycle = int(np.ceil((scene.tap_duration + scene.relaxation_time) / scene.dt))
    seconds, steps = run_lammps_cycle(pos, scene, tmp_path, cycle, shutil.which("lmp"))
    assert steps == cycle
    assert seconds > 0


# ---------------------------------------------------------------- --set: a knob on the bench bed


def test_set_takes_scene_parameters_by_their_python_names():
    from tapdem.studies.bench import scene_overrides
    from tapdem.errors import InputError

    got = scene_overrides(["lateral_walls=solid", "sleep_speed=0.01", "steps_per_collision=30"])
    assert got == {"lateral_walls": "solid", "sleep_speed": 0.01, "steps_per_collision": 30}
    assert isinstance(got["steps_per_collision"], int) and isinstance(got["sleep_speed"], float)
    for bad, words in ((["nonsense=1"], ("nonsense", "not a scene parameter")),
                       (["sleep_speed"], ("NAME=VALUE",)),
                       (["steps_per_collision=3.5"], ("steps_per_collision", "int")),
                       (["law_precision=single"], ("law_precision", "'single' was removed", "no faster"))):
        with pytest.raises(InputError) as info:
            scene_overrides(bad)
        assert all(w in str(info.value) for w in words), str(info.value)


def test_a_knob_is_timed_on_the_same_settled_bed(tmp_path, monkeypatch, capsys):
    import json

    from tapdem import cli

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    _tiny(steps_per_collision=40, msd=False).to_namelist(str(tmp_path / "bed.in"))
    runs = {}
    for label, extra in (("default", []), ("sleep", ["--set", "sleep_speed=0.01"])):
        assert cli.main(["bench", "--json", "--repeats", "1", "--no-cycle", "--bed", str(tmp_path / "bed.in"),
                         *extra]) == 0
        runs[label] = json.loads(capsys.readouterr().out)
    assert runs["default"]["overrides"] == {} and runs["sleep"]["overrides"] == {"sleep_speed": 0.01}
    assert runs["sleep"]["rest_particle_steps_per_s"] > 0
    assert len(list((tmp_path / "cache" / "tapdem").glob("settled-*.npy"))) == 1   # settled once, without the knob
    assert cli.main(["bench", "--json", "--set", "sleep_speed=0.01", "--compare-lammps"]) == 2
    assert "--set" in capsys.readouterr().err


def test_a_wall_override_is_timed_on_a_bed_settled_with_those_walls(tmp_path, monkeypatch):
    """tapdem bench --set lateral_walls=solid: a bed settled with periodic walls has spheres across
    the place of a solid wall, so it would be timed far from rest. The bench settles with the
    walls of --set (SETTLE_WITH), and times a knob (sleep_speed) on the default's settled bed."""
    import numpy as np

    from tapdem.studies import bench

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    bed = _tiny(steps_per_collision=40, msd=False)
    lines = []
    for overrides in ({}, {"sleep_speed": 0.01}, {"lateral_walls": "solid"}):
        bench.run_bench(repeats=1, rest_steps=50, full_cycle=False, bed=bed, overrides=overrides, log=lines.append)
    files = sorted((tmp_path / "cache").rglob("settled-*.npy"))
    assert len(files) == 2                                  # the knob took the default's bed; the walls their own
    assert any("settled with lateral_walls = solid" in m for m in lines)
    solid = bench.settled_bed(bed.replace(lateral_walls="solid"), log=lines.append)
    periodic = bench.settled_bed(bed, log=lines.append)
    r = bed.radius
    for c in (0, 2):                                        # x and z: within the solid walls, up to an overlap
        assert np.all((solid[:, c] > 0.9 * r) & (solid[:, c] < bed.box[c] - 0.9 * r))
    assert not np.array_equal(solid, periodic)
