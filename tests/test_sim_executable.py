"""The standalone executable tapdem-sim: clear failures (exit status 2, message on stderr naming
the line or the override) and the demo run of inputs/demo.in."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

import tapdem  # noqa: F401  (in an editable install, importing tapdem rebuilds tapdem-sim)

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "inputs" / "demo.in"
APPENDIX_B = REPO.parent / "shared" / "inputs" / "thesis_appendix_b_gamma2.75.in"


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


def run(sim: Path, *args, timeout: float = 60.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([str(sim), *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO, env=env)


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


def test_appendix_b_file_is_read(sim):
    if not APPENDIX_B.is_file():
        pytest.skip(f"thesis Appendix B input not found at {APPENDIX_B}")
    # nothing is simulated (t2move = 0, nrcg = 0); an override of gamma replaces the file's vamp
    proc = run(sim, APPENDIX_B, "t2move=0", "nrcg=0", "gamma=2.5")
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
    assert "usage: tapdem-sim INPUT [name=value ...]" in proc.stderr


def test_overrides_apply_after_the_file_and_its_finis(sim):
    assert re.search(r"^&var finis = 1", demo_text(), re.M)  # the demo ends with finis
    proc = run(sim, DEMO, "nrcg=1", "t2move=0.02", "tpour=0.05", "walls='solid'", "tapdir='horizontal'")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "walls solid, taps horizontal" in out
    assert re.search(r"^\s+settled\s+t\s+0\.02000 s", out, re.M)
    assert len(re.findall(r"^\s+tap \d+ ", out, re.M)) == 1


def test_demo_runs_and_reports_each_tap(sim):
    text = demo_text()
    literal = {m.group(1): m.group(2) for m in re.finditer(r"^&var (\w+(?:\(\d\))?) = (\S+) /", text, re.M)}
    lines = text.splitlines()
    # the legacy layout: two titles, then one commented record per line, each with its unit
    assert all(ln.startswith("&var ") and re.search(r"/\S.*\[.*\]$", ln) for ln in lines[2:]), lines
    assert literal["imsd"] == "1"
    ntaps, tbump, tpour, t2move = int(literal["nrcg"]), float(literal["tbump"]), float(literal["tpour"]), float(
        literal["t2move"]
    )

    proc = run(sim, DEMO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert re.search(rf"^\s+particles {int(literal['np'])}, walls periodic, taps vertical, gamma  3\.000, dt ", out, re.M)
    dt = float(re.search(r"dt\s+(\S+) s", out).group(1))
    assert dt == pytest.approx(tapdem.Scene.from_namelist(DEMO).dt, rel=1e-5)
    taps = re.findall(r"^\s+tap (\d+)\s+t\s+(\S+) s", out, re.M)
    assert [int(k) for k, _ in taps] == list(range(1, ntaps + 1))
    settled = float(re.search(r"^\s+settled\s+t\s+(\S+) s", out, re.M).group(1))
    assert settled == pytest.approx(t2move, abs=dt)
    times = [settled] + [float(t) for _, t in taps]
    for a, b in zip(times, times[1:]):
        assert b - a == pytest.approx(tbump + tpour, abs=2 * dt)
