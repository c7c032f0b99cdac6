"""The standalone executable tapdem-sim: clear failures (exit status 2, message on stderr naming
the line or the override), the whole protocol (pour, taps, legacy text series) and its restart."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import tapdem  # noqa: F401  (in an editable install, importing tapdem rebuilds tapdem-sim)

from conftest import APPENDIX_B, REPO

DEMO = REPO / "inputs" / "demo.in"


def _find_sim() -> Path | None:
    found = shutil.which("tapdem-sim")
    if found:
        return Path(found)
    builds = sorted(REPO.glob("build/*/tapdem-sim"), key=lambda p: p.stat().st_mtime)
    return builds[-1] if builds else None


@pytest.fixture(scope="module")
def sim() -> Path:
    exe = _find_sim()
    if exe is None:
        pytest.skip("tapdem-sim not found: not on PATH and no build/*/tapdem-sim (build or install tapdem first)")
    return exe


def run(sim: Path, *args, timeout: float = 60.0, cwd=None) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([str(sim), *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd or REPO, env=env)


def error_line(proc: subprocess.CompletedProcess) -> str:
    """The "tapdem-sim: error: ..." line of stderr."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("tapdem-sim: error: ")]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def demo_text() -> str:
    return DEMO.read_text()


def bad_copy(tmp_path: Path, old_prefix: str, new_line: str) -> tuple[Path, int]:
    """demo.in with the line starting with old_prefix replaced; the path and that line's number."""
    lines = demo_text().splitlines()
    (n,) = [i for i, ln in enumerate(lines, start=1) if ln.startswith(old_prefix)]
    lines[n - 1] = new_line
    path = tmp_path / "bad.in"
    path.write_text("\n".join(lines) + "\n")
    return path, n


def test_record_that_cannot_be_read(sim, tmp_path):
    path, n = bad_copy(tmp_path, "&var ntcol", "&var ntcol = forty /steps per collision")
    proc = run(sim, path)
    assert proc.returncode == 2
    assert error_line(proc) == f'tapdem-sim: error: {path}: line {n}: ntcol must be an integer, got "forty"'
    assert "particles" not in proc.stdout  # nothing ran


def test_value_out_of_range(sim, tmp_path):
    path, n = bad_copy(tmp_path, "&var elast ", "&var elast = 1.2 /restitution")
    proc = run(sim, path)
    assert proc.returncode == 2
    msg = error_line(proc)
    assert str(path) in msg and "restitution (elast): must be in (0, 1]" in msg and msg.endswith(f"(line {n})")


def test_unknown_name_in_the_file(sim, tmp_path):
    path, n = bad_copy(tmp_path, "&var seed", "&var sede = 1 /typo")
    proc = run(sim, path)
    assert proc.returncode == 2
    assert f'line {n}: unknown variable "sede"' in error_line(proc)


def test_appendix_b_file_is_read(sim, tmp_path):
    if not APPENDIX_B.is_file():
        pytest.skip(f"thesis Appendix B input not found at {APPENDIX_B}")
    # pour only, no settling and no tap (t2move = 0, nrcg = 0); an override of gamma replaces vamp
    proc = run(sim, APPENDIX_B, "t2move=0", "nrcg=0", "gamma=2.5", "-o", tmp_path / "b")
    assert proc.returncode == 0, proc.stderr
    assert "particles 3456," in proc.stdout and "gamma  2.500" in proc.stdout


def test_override_of_an_unknown_name(sim):
    proc = run(sim, DEMO, "nrcg=1", "bogus=3")
    assert proc.returncode == 2
    assert error_line(proc) == (
        f'tapdem-sim: error: {DEMO}: override 2: unknown variable "bogus" '
        "(docs/inputs.md lists every known name)"
    )


def test_override_that_is_not_name_value(sim):
    proc = run(sim, DEMO, "nrcg")
    assert proc.returncode == 2
    assert 'override "nrcg" is not of the form name=value' in error_line(proc)


def test_override_value_out_of_range_names_the_override(sim):
    proc = run(sim, DEMO, "ntcol=5")
    assert proc.returncode == 2
    msg = error_line(proc)
    assert "steps_per_collision (ntcol) = 5 is too small to be stable" in msg and msg.endswith("(override 1)")


def test_missing_file(sim, tmp_path):
    missing = tmp_path / "no_such_input.in"
    proc = run(sim, missing)
    assert proc.returncode == 2
    msg = error_line(proc)
    assert f"cannot open input file {missing}" in msg and "No such file" in msg


def test_no_arguments_prints_usage(sim):
    proc = run(sim)
    assert proc.returncode == 2
    assert ("usage: tapdem-sim INPUT [-o PREFIX] [--restart FILE] [--relax fixed|rest] [--rest-region F] "
            "[--thesis-protocol] [name=value ...]") in proc.stderr


def test_overrides_apply_after_the_file_and_its_finis(sim, tmp_path):
    assert re.search(r"^&var finis = 1", demo_text(), re.M)  # the demo ends with finis
    proc = run(sim, DEMO, "nrcg=1", "t2move=0.02", "tpour=0.05", "walls='solid'", "tapdir='horizontal'",
               "-o", tmp_path / "o")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "walls solid, taps horizontal" in out
    # a pour cannot be at rest after 0.02 s: the settling ran to its bound t2move
    assert re.search(r"^\s+settled\s+t\s+0\.02000 s", out, re.M)
    assert len(re.findall(r"^\s+tap \d+ ", out, re.M)) == 1


def test_the_relaxation_left_out_is_relaxpolicys_default(sim, tmp_path):
    """tapdem-sim and tapdem.RelaxPolicy() share one default (tapdem_cycle's constants); with
    --relax fixed the at-rest column is over every sphere, as the thesis protocol THESIS_RELAX."""
    default = tapdem.RelaxPolicy()
    expect = {"fixed": "relaxation fixed tpour", "rest": "relaxation until rest (tpour = bound)"}[default.mode]
    if default.mode == "rest" and default.rest_region < 1:
        expect = f"relaxation until rest of the lowest {default.rest_region:.3f} of the fill height (tpour = bound)"
    for args, line in (((), expect), (("--relax", "fixed"), "relaxation fixed tpour")):
        proc = run(sim, DEMO, "nrcg=0", "t2move=0.02", *args, "-o", tmp_path / "o")
        assert proc.returncode == 0, proc.stderr
        assert re.search(rf"^\s+{re.escape(line)}, output ", proc.stdout, re.M), (args, proc.stdout)


def test_thesis_protocol_is_p40_and_a_fixed_tpour_over_the_files_ntcol(sim, tmp_path):
    """--thesis-protocol runs the thesis protocol whatever the file and the defaults say: ntcol = 40
    (over the file's, here the default 20) and a fixed tpour; the same as tapdem.thesis_protocol."""
    text, n = re.subn(r"^&var ntcol = 40 ", "&var ntcol = 20 ", demo_text(), flags=re.M)
    assert n == 1
    path = tmp_path / "p20.in"
    path.write_text(text)
    scene = tapdem.Scene.from_namelist(str(path))
    thesis, options = tapdem.thesis_protocol(scene)
    assert scene.steps_per_collision == 20 and options.relax == tapdem.THESIS_RELAX
    for args, want, relax in (((), scene, "relaxation until rest of the lowest"),
                              (("--thesis-protocol",), thesis, "relaxation fixed tpour, output ")):
        proc = run(sim, path, "nrcg=0", "t2move=0.02", *args, "-o", tmp_path / "o")
        assert proc.returncode == 0, proc.stderr
        dt = float(re.search(r"dt\s+(\S+) s", proc.stdout).group(1))
        assert dt == pytest.approx(want.dt, rel=1e-5), (args, proc.stdout)
        assert relax in proc.stdout, (args, proc.stdout)
    assert thesis.dt == pytest.approx(scene.dt / 2, rel=1e-14)


def test_thesis_protocol_turns_off_every_speed_knob_of_the_file(sim, tmp_path):
    """--thesis-protocol on a file with every knob on (p = 20, sleeping spheres) runs the thesis
    protocol bit for bit as the demo file does (p = 40, no knob) with a fixed
    tpour; the knobs' file at p = 40 without it runs otherwise (so that the comparison sees them:
    sleepv = 0.05, since with 0.01 no sphere of this short run sleeps and the runs are the same)."""
    text = re.sub(r"^&var ntcol = 40 ", "&var ntcol = 20 ", demo_text(), flags=re.M)
    assert "&var finis" in text and "sleepv" not in text and "lawprec" not in text
    knobs = tmp_path / "knobs.in"
    knobs.write_text(text.replace("&var finis", "&var sleepv = 0.05 /\n&var finis"))
    assert (tapdem.thesis_protocol(tapdem.Scene.from_namelist(str(knobs)))[0]
            == tapdem.Scene.from_namelist(str(DEMO)))
    short = ("nrcg=2", "tpour=0.1", "t2move=0.2")
    out = {}
    for name, path, args in (("thesis", knobs, ("--thesis-protocol",)), ("demo", DEMO, ("--relax", "fixed")),
                             ("knobs", knobs, ("ntcol=40", "--relax", "fixed"))):
        proc = run(sim, path, *short, *args, "-o", tmp_path / name)
        assert proc.returncode == 0, proc.stderr
        out[name] = [(tmp_path / f"{name}.{ext}").read_text() for ext in ("taps", "zmsd")]
    assert out["thesis"] == out["demo"]
    assert out["knobs"][0] != out["demo"][0]


TPOUR = 0.2  # shorter relaxations than the demo's 0.52 s keep the tests quick


def taps_table(path: Path) -> np.ndarray:
    return np.loadtxt(path, comments="#", ndmin=2)


@pytest.fixture(scope="module")
def demo_run(sim, tmp_path_factory):
    """tapdem-sim on the demo scene, 3 short taps of the thesis protocol (fixed tpour): (stdout, output prefix)."""
    out = tmp_path_factory.mktemp("demo") / "demo"
    proc = run(sim, DEMO, "nrcg=3", f"tpour={TPOUR}", "--relax", "fixed", "-o", out, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout, out


def test_demo_runs_the_protocol_and_reports_each_tap(demo_run):
    out, prefix = demo_run
    text = demo_text()
    literal = {m.group(1): m.group(2) for m in re.finditer(r"^&var (\w+(?:\(\d\))?) = (\S+) /", text, re.M)}
    lines = text.splitlines()
    # the legacy layout: two titles, then one commented record per line, each with its unit
    assert all(ln.startswith("&var ") and re.search(r"/\S.*\[.*\]$", ln) for ln in lines[2:]), lines
    assert literal["imsd"] == "1"
    tbump, tpour, t2move = float(literal["tbump"]), TPOUR, float(literal["t2move"])
    assert re.search(rf"^\s+particles {int(literal['np'])}, walls periodic, taps vertical, gamma  3\.000, dt ", out, re.M)
    assert "relaxation fixed tpour" in out
    dt = float(re.search(r"dt\s+(\S+) s", out).group(1))
    assert dt == pytest.approx(tapdem.Scene.from_namelist(DEMO).dt, rel=1e-5)
    taps = re.findall(r"^\s+tap (\d+)\s+t\s+(\S+) s", out, re.M)
    assert [int(k) for k, _ in taps] == [1, 2, 3]
    # the pour settles until at rest, at most t2move
    settled = float(re.search(r"^\s+settled\s+t\s+(\S+) s", out, re.M).group(1))
    assert 0.2 < settled <= t2move + dt
    times = [settled] + [float(t) for _, t in taps]
    for a, b in zip(times, times[1:]):
        assert b - a == pytest.approx(tbump + tpour, abs=2 * dt)
    # the per-tap table: one row per tap, at the times printed, nu of a poured-and-tapped bed
    table = taps_table(prefix.with_suffix(".taps"))
    assert table[:, 0].tolist() == [1, 2, 3]
    assert table[:, 1] == pytest.approx([float(t) for _, t in taps], abs=1e-5)
    assert np.all((table[:, 2] > 0.55) & (table[:, 2] < 0.66))
    assert np.all(table[:, 6] == pytest.approx(tpour, abs=dt))  # fixed relaxation
    assert np.all(table[:, 7] == 0)


def test_relaxation_until_the_bulk_is_at_rest(sim, tmp_path):
    out = tmp_path / "bulk"
    proc = run(sim, DEMO, "nrcg=1", "tpour=0.6", "--relax", "rest", "--rest-region", "0.8", "-o", out, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "relaxation until rest of the lowest 0.800 of the fill height (tpour = bound)" in proc.stdout
    row = taps_table(out.with_suffix(".taps"))[0]
    assert row[7] == 1 and row[6] < 0.6                    # at rest before the bound


def test_zmsd_has_the_thesis_columns(demo_run):
    out, prefix = demo_run
    lines = prefix.with_suffix(".zmsd").read_text().splitlines()
    assert len(lines) == 3
    # the thesis format e14.8: "0.84324587E+00 0.41788013E-08 ..." (4 columns)
    for ln in lines:
        cols = ln.split()
        assert len(cols) == 4 and all(re.fullmatch(r"0\.\d{8}E[+-]\d\d", c) for c in cols), ln
    msd = np.array([[float(c) for c in ln.split()] for ln in lines])
    # vertical taps: the vertical MSD dominates the horizontal ones (thesis Table 4.2)
    assert np.all(msd[:, 2] > 3 * msd[:, 1]) and np.all(msd[:, 2] > 3 * msd[:, 3])


def test_restart_continues_bit_for_bit(sim, demo_run, tmp_path):
    _, prefix = demo_run
    part = tmp_path / "part"
    proc = run(sim, DEMO, "nrcg=1", f"tpour={TPOUR}", "--relax", "fixed", "-o", part, timeout=300)
    assert proc.returncode == 0, proc.stderr
    proc = run(sim, DEMO, "nrcg=3", f"tpour={TPOUR}", "--relax", "fixed", "-o", part, "--restart",
               part.with_suffix(".restart"), timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "restarted" in proc.stdout
    whole = prefix.with_suffix(".taps").read_text().splitlines()
    resumed = part.with_suffix(".taps").read_text().splitlines()
    assert resumed == whole  # same header, same three rows to the last printed digit
    assert part.with_suffix(".zmsd").read_text() == prefix.with_suffix(".zmsd").read_text()


def test_a_restart_under_another_scene_is_refused(sim, tmp_path):
    """A restart file records the scene it was written under: restarted with another friction or
    other walls it is refused (exit 2) naming the field and both values; with more taps (nrcg, a
    field of the protocol) it goes on. Caught: no record check (the other friction ran)."""
    short = ("t2move=0.02", "tpour=0.02")
    part = tmp_path / "part"
    proc = run(sim, DEMO, "nrcg=1", *short, "-o", part, timeout=300)
    assert proc.returncode == 0, proc.stderr
    restart = part.with_suffix(".restart")
    for override, named in (("fmu=0.3", "friction (fmu) 1.0E-01 in the checkpoint, 3.0E-01 in this scene"),
                            ("walls='solid'", "lateral_walls (walls) periodic in the checkpoint, solid in this scene")):
        proc = run(sim, DEMO, "nrcg=2", *short, override, "-o", tmp_path / "other", "--restart", restart)
        assert proc.returncode == 2, proc.stdout
        assert error_line(proc) == ("tapdem-sim: error: checkpoint: it was taken under another scene: " + named +
                                    " (a restore that changes them on purpose names their fields in allow)")
    proc = run(sim, DEMO, "nrcg=2", *short, "-o", part, "--restart", restart, timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_restart_file_that_is_not_a_checkpoint(sim, tmp_path):
    bad = tmp_path / "bad.restart"
    bad.write_bytes(b"not a checkpoint at all")
    proc = run(sim, DEMO, "--restart", bad, "-o", tmp_path / "x")
    assert proc.returncode == 2
    assert error_line(proc) == f"tapdem-sim: error: restart: {bad} is not a tapdem checkpoint file"


@pytest.mark.parametrize("args, message", [
    (["--relax", "slow"], 'option --relax: must be fixed or rest, got "slow"'),
    (["--rest-region", "1.5"], 'option --rest-region: must be a number in (0, 1] (a fraction of the fill height), '
                               'got "1.5"'),
    (["--rest-region", "most"], 'option --rest-region: must be a number in (0, 1] (a fraction of the fill height), '
                                'got "most"'),
    (["--frobnicate"], 'unknown option "--frobnicate"'),
    (["--thesis-protocol", "--relax", "rest"], "option --thesis-protocol sets the relaxation (a fixed tpour); "
                                                "not allowed with --relax or --rest-region"),
    (["--rest-region", "0.5", "--thesis-protocol"], "option --thesis-protocol sets the relaxation (a fixed tpour); "
                                                     "not allowed with --relax or --rest-region"),
    (["--thesis-protocol", "NTCOL=30"], "option --thesis-protocol sets ntcol = 40, sleepv = 0; "
                                        "not allowed with an override of ntcol"),
    (["sleepv=0.01", "--thesis-protocol"], "option --thesis-protocol sets ntcol = 40, sleepv = 0; "
                                           "not allowed with an override of sleepv"),
    (["-o"], "option -o needs a value (the output prefix)"),
])
def test_bad_options(sim, args, message):
    proc = run(sim, DEMO, *args)
    assert proc.returncode == 2
    assert error_line(proc) == f"tapdem-sim: error: {message}"


def test_the_removed_single_precision_laws_are_refused_saying_why(sim, tmp_path):
    """lawprec = 'single' (the single-precision pair laws, removed: docs/model.md sec. 10.2) is an
    error that says why, not an unknown word; 'double', the only arithmetic, is still read."""
    proc = run(sim, DEMO, "lawprec='single'")
    assert proc.returncode == 2
    assert error_line(proc) == (f"tapdem-sim: error: {DEMO}: override 1: law_precision (lawprec): 'single' was "
                                "removed, since it measured no faster than 'double' (docs/model.md sec. 10.2)")
    proc = run(sim, DEMO, "lawprec='double'", "nrcg=0", "t2move=0.02", "-o", tmp_path / "d")
    assert proc.returncode == 0, proc.stderr


def test_a_sorted_restart_continues_bit_for_bit(sim, tmp_path):
    """--sort: two taps at once, or one, a restart and one more, give the same restart file to the
    last byte (it keeps the order of the core's slots)."""
    short = ("t2move=0.02", "tpour=0.05")
    whole, part = tmp_path / "whole", tmp_path / "part"
    proc = run(sim, DEMO, "nrcg=2", *short, "--sort", "-o", whole, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "spheres sorted in space at every table rebuild (--sort)" in proc.stdout
    proc = run(sim, DEMO, "nrcg=1", *short, "--sort", "-o", part, timeout=300)
    assert proc.returncode == 0, proc.stderr
    proc = run(sim, DEMO, "nrcg=2", *short, "--sort", "-o", part, "--restart", part.with_suffix(".restart"),
               timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert part.with_suffix(".restart").read_bytes() == whole.with_suffix(".restart").read_bytes()
    assert part.with_suffix(".taps").read_text() == whole.with_suffix(".taps").read_text()


def test_tapdem_sim_and_python_drive_the_same_protocol(sim, tmp_path):
    """One protocol driver (fortran/driver.f90): tapdem-sim and tapdem.Run, given the same
    namelist (the demo, alternating taps, a fixed tpour, a pour ended by its t2move bound and a tmax
    that leaves room for three taps of the five asked), stop before the same tap and give the same
    per-tap series: time, bulk nu and fill height over the same region, kinetic energy, steps,
    relaxation, and the thesis MSD sums. Seen to fail with the driver's alternation rule inverted
    (the directions), with Python's nu measured over 0.85 of the fill height, and with the tmax
    check left out of Run.run (the driver then refuses tap 4: a StateError naming tmax)."""
    t2move, tpour = 0.3, 0.2
    tbump = float(re.search(r"^&var tbump = (\S+) /", demo_text(), re.M).group(1))
    tmax = t2move + 3 * (tbump + tpour) + 0.1
    over = ["nrcg=5", f"tpour={tpour}", f"t2move={t2move}", f"tmax={tmax}", "tapdir=alternating", "imsd=1"]
    out = tmp_path / "demo"
    proc = run(sim, DEMO, *over, "--relax", "fixed", "-o", out, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "stopping before tap 4: tmax reached" in proc.stdout
    table = taps_table(out.with_suffix(".taps"))
    zmsd = taps_table(out.with_suffix(".zmsd"))

    text = demo_text().replace("&var finis", "\n".join(
        f"&var {o.split('=')[0]} = {o.split('=')[1] if o.split('=')[0] != 'tapdir' else repr(o.split('=')[1])} /"
        for o in over) + "\n&var finis")
    scene = tapdem.Scene.from_namelist_text(text)
    assert (scene.max_time, scene.tap_direction, scene.settle_time) == (pytest.approx(tmax), "alternating", t2move)
    with tapdem.Run.create(scene, tmp_path / "py.h5",
                                  options=tapdem.RunOptions(relax=tapdem.THESIS_RELAX)) as exp:
        recs = exp.run(5)
        assert exp.stopped is not None and exp.stopped.startswith("stopping before tap 4: tmax reached")
    assert [r.tap for r in recs] == table[:, 0].astype(int).tolist() == [1, 2, 3]
    assert [r.direction for r in recs] == [1, 2, 1]
    got = np.array([[r.time, r.solids_fraction, r.fill_height, r.kinetic_energy, r.steps, r.relax_time]
                    for r in recs])
    # the text series are printed to f12.6, f9.6, es13.6, es13.6, i8, f9.6
    assert got[:, 0] == pytest.approx(table[:, 1], abs=2e-6)
    assert got[:, 1] == pytest.approx(table[:, 2], abs=2e-6)
    assert got[:, 2] == pytest.approx(table[:, 3], rel=2e-6)
    assert got[:, 3] == pytest.approx(table[:, 4], rel=2e-6)
    assert got[:, 4].tolist() == table[:, 5].tolist()
    assert got[:, 5] == pytest.approx(table[:, 6], abs=2e-6)
    msd = np.array([[r.msd_x, r.msd_y, r.msd_z] for r in recs])
    assert msd == pytest.approx(zmsd[:, 1:4], rel=1e-7)
    assert np.all(msd > 0)
