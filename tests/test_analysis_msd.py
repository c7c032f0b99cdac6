"""Thesis MSD (Eqs. 2.8-2.9), ordinary MSD and bulk movement (Eq. 3.1) on hand-computable inputs."""

import numpy as np
import pytest

from tapdem.analysis import msd


def test_thesis_msd_uniform_drift():
    k, a, n = 7, 0.003, 5
    x0 = np.random.default_rng(0).uniform(0, 1, (n, 3))
    traj = np.array([x0 + s * np.array([a, 0.0, 0.0]) for s in range(k + 1)])
    np.testing.assert_allclose(msd.thesis_msd(traj), [k * a * a, 0.0, 0.0], rtol=1e-12, atol=1e-30)
    # Eq. 2.9: k steps in 2 taps
    np.testing.assert_allclose(msd.per_tap(msd.thesis_msd(traj), 2), [k * a * a / 2, 0.0, 0.0], rtol=1e-12)


def test_thesis_msd_is_not_the_end_to_end_msd():
    # back-and-forth motion: x = 0, a, 0, a, ...  -> each step contributes a^2; end-to-end is 0
    a = 0.5
    traj = np.zeros((5, 1, 3))
    traj[1::2, 0, 0] = a
    np.testing.assert_allclose(msd.thesis_msd(traj), [4 * a * a, 0, 0])
    assert msd.mean_squared_displacement(traj[0], traj[-1]).total == 0.0


def test_thesis_msd_random_walk_against_double_loop():
    rng = np.random.default_rng(42)
    n_ts, N = 25, 13
    traj = np.cumsum(rng.normal(0.0, 1e-3, (n_ts + 1, N, 3)), axis=0)
    expected = np.zeros(3)
    for i in range(1, n_ts + 1):
        for k in range(3):
            s = 0.0
            for j in range(N):
                s += (traj[i, j, k] - traj[i - 1, j, k]) ** 2
            expected[k] += s / N
    np.testing.assert_allclose(msd.thesis_msd(traj), expected, rtol=1e-12)
    acc = msd.ThesisMSD(traj[0])
    for i in range(1, n_ts + 1):
        acc.update(traj[i])
    assert acc.n_steps == n_ts
    np.testing.assert_allclose(acc.msd, expected, rtol=1e-12)
    np.testing.assert_allclose(acc.per_tap(5), expected / 5, rtol=1e-12)


def test_per_tap_rejects_zero_taps():
    with pytest.raises(ValueError):
        msd.per_tap(np.ones(3), 0)


def test_thesis_total_matches_thesis_table_rows():
    # thesis MSD-per-tap tables, x/y/z/total (periodic, solid, horizontal, alternating)
    rows = [(0.66, 26.58, 0.68, 26.60), (0.69, 19.86, 0.70, 19.88), (0.65, 19.72, 0.65, 19.74),
            (0.69, 19.72, 0.66, 19.74), (8.51, 3.18, 0.68, 9.11)]
    for x, y, z, total in rows:
        assert msd.thesis_msd_total([x, y, z]) == pytest.approx(total, abs=0.011)
        assert x + y + z > total + 1.0  # the plain sum does not reproduce the table
    # the alternating row (5.49/10.70/0.67 -> 12.18) exceeds the norm of the means (12.04): see the
    # docstring (mean of per-realisation norms >= norm of the means)
    assert msd.thesis_msd_total([5.49, 10.70, 0.67]) < 12.18


def test_mean_squared_displacement_hand_values():
    a = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    b = np.array([[1.0, 0.0, 0.0], [1.0, 3.0, 1.0]])
    res = msd.mean_squared_displacement(a, b)
    np.testing.assert_allclose(res.per_direction, [0.5, 2.0, 0.0])
    assert res.total == pytest.approx(2.5)
    with pytest.raises(ValueError):
        msd.mean_squared_displacement(a, b[:1])


def test_unwrap():
    pos = np.array([[0.1, 0.2, 0.3]])
    img = np.array([[1, 0, -2]])
    np.testing.assert_allclose(msd.unwrap(pos, img, (1.0, 5.0, 2.0)), [[1.1, 0.2, -3.7]])


def test_bulk_movement_hand_values():
    before = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    now = np.array([[3.0, 4.0, 0.0], [1.0, 1.0, 2.0]])
    # |dr| = 5 and 1: the mean of the magnitudes, not the rms (which would be sqrt(13))
    assert msd.bulk_movement(now, before) == pytest.approx(3.0)
    # lateral only (x, z): 3 and 1
    assert msd.bulk_movement(now, before, components=(0, 2)) == pytest.approx(2.0)


def test_bulk_movement_per_tap_window():
    # 151 tap snapshots; every particle drifts (0.01, 0, 0.02) per tap, plus a jump at tap 10
    n_taps, N = 150, 4
    step = np.array([0.01, 0.0, 0.02])
    x0 = np.random.default_rng(1).uniform(0, 1, (N, 3))
    snaps = np.array([x0 + t * step for t in range(n_taps + 1)])
    snaps[10:] += np.array([0.0, 1.0, 0.0])
    per = np.sqrt(0.01**2 + 0.02**2)
    # last 100 taps: no jump inside -> 100 * |step| / 100
    assert msd.bulk_movement_per_tap(snaps) == pytest.approx(per, rel=1e-12)
    # window [0, 100] contains the unit jump in y: |(1, 100*0.01... )| / 100
    d = np.array([100 * 0.01, 1.0, 100 * 0.02])
    assert msd.bulk_movement_per_tap(snaps, window=100, tap=100) == pytest.approx(np.linalg.norm(d) / 100)
    assert msd.bulk_movement_per_tap(snaps, window=10, components=(0, 2)) == pytest.approx(per, rel=1e-12)
    with pytest.raises(ValueError):
        msd.bulk_movement_per_tap(snaps, window=200)
