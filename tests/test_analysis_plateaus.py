"""Plateau and densification-jump detection (tapdem.analysis.plateaus) on synthetic nu(tap) curves
whose plateaus and jumps are known, and on curves that have none."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tapdem
from tapdem.analysis.plateaus import find_plateaus, noise_level
from tapdem.rundata import find_run_plateaus, synthetic_run
from tapdem.errors import InputError

T = np.arange(0, 500)


def staircase(noise=1e-3, seed=3):
    """Fast rise to 0.64, metastable at 0.64 and 0.67, jumps over 2 taps (tap 150 -> 152) and
    1 tap (tap 330 -> 331), ordered at 0.70: the thesis's picture of Sec. 3.2."""
    nu = 0.60 + 0.04 * (1 - np.exp(-T / 10.0))
    nu = nu + np.interp(T, [150, 152], [0.0, 0.03]) + np.where(T >= 331, 0.03, 0.0)
    return nu + np.random.default_rng(seed).normal(0, noise, T.size)


def test_noise_level_ignores_trend_and_jumps():
    rng = np.random.default_rng(0)
    nu = 0.6 + 1e-4 * T + np.where(T > 250, 0.05, 0) + rng.normal(0, 2e-3, T.size)
    assert noise_level(nu) == pytest.approx(2e-3, rel=0.15)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_staircase_plateaus_and_jumps_are_found(seed):
    res = find_plateaus(T, staircase(seed=seed))
    assert len(res.jumps) == 2, res.summary()
    (a, b) = res.jumps
    assert 148 <= a.start <= 151 and 151 <= a.end <= 153 and a.n_taps <= 4
    assert 328 <= b.start <= 331 and 330 <= b.end <= 332
    for j in res.jumps:
        assert j.rise == pytest.approx(0.03, abs=0.004)
    levels = [p.level for p in res.plateaus]
    for target, (lo, hi) in ((0.64, (20, 150)), (0.67, (152, 330)), (0.70, (331, 499))):
        hits = [p for p in res.plateaus if abs(p.level - target) < 0.002]
        assert hits, (target, levels)
        assert sum(p.n_taps for p in hits) >= 0.8 * (hi - lo)  # the plateau covers its stretch
        assert all(p.start >= lo - 2 and p.end <= hi + 2 for p in hits)  # no plateau crosses a jump


def test_a_smooth_logarithmic_rise_has_no_jump():
    rng = np.random.default_rng(1)
    for nu in (0.60 + 0.01 * np.log1p(T / 2.0), 0.60 + 0.04 * (1 - np.exp(-T / 3.0))):
        res = find_plateaus(T, nu + rng.normal(0, 1e-3, T.size))
        assert res.jumps == (), res.summary()


def test_a_single_tap_spike_is_not_a_jump():
    nu = np.full(T.size, 0.65) + np.random.default_rng(2).normal(0, 5e-4, T.size)
    nu[200] += 0.05
    res = find_plateaus(T, nu)
    assert res.jumps == ()
    assert len(res.plateaus) == 1 and res.plateaus[0].n_taps == T.size


def test_a_slow_ramp_is_not_one_plateau():
    nu = 0.60 + 1e-4 * T + np.random.default_rng(3).normal(0, 5e-4, T.size)  # +0.05 over 500 taps
    res = find_plateaus(T, nu)
    assert res.jumps == ()
    assert all(p.n_taps < 100 for p in res.plateaus)
    assert all(p.drift > 0.001 for p in res.plateaus)  # each reports the rise it contains


def test_thresholds_are_parameters():
    nu = staircase()
    strict = find_plateaus(T, nu, min_rise=0.05)
    assert strict.jumps == () and strict.jump_threshold == 0.05
    assert find_plateaus(T, nu, min_length=400).plateaus == ()
    with pytest.raises(InputError, match="min_length"):
        find_plateaus(T, nu, min_length=0)
    with pytest.raises(InputError, match="concentration"):
        find_plateaus(T, nu, concentration=1.5)
    with pytest.raises(InputError, match="strictly increasing"):
        find_plateaus(T[::-1], nu)
    with pytest.raises(InputError, match="same length"):
        find_plateaus(T, nu[:-1])


def test_run_file_and_command(tmp_path, capsys):
    scene = tapdem.Scene().replace(n_particles=2, box=(0.12, 0.4, 0.12))
    nu = staircase()
    pos = np.array([[0.03, 0.01, 0.03], [0.07, 0.01, 0.07]])
    path = synthetic_run(tmp_path / "stairs.h5", scene, nu[1:], {0: pos}, nu0=nu[0])
    res = find_run_plateaus(path)
    assert len(res.jumps) == 2
    from tapdem.cli import main

    assert main(["plateaus", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [j["start"] for j in out["jumps"]] == [j.start for j in res.jumps]
