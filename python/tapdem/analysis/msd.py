"""Mean squared displacement (thesis Sec. 2.6, Eqs. 2.8-2.9) and bulk movement (thesis Eq. 3.1).

Pure numpy.  All displacements must be computed from *unwrapped* positions (D11): along a periodic
axis use ``positions + images * box`` (see :func:`unwrap`), never the wrapped positions.

Two different quantities are called "MSD" (D10):

* the **thesis MSD** (Eq. 2.8) is a running *sum over time steps* of the mean (over particles)
  squared *per-step* displacement, per direction.  For smooth motion a per-step displacement is
  ``v dt``, so this sum scales like ``dt * integral(v^2 dt)``: it depends on the time step and is
  not the mean squared displacement of diffusion theory.  Eq. 2.9 divides it by the number of
  taps.  Use :func:`thesis_msd` on a stored trajectory or :class:`ThesisMSD` to accumulate it
  step by step without storing the trajectory;
* the **ordinary MSD** between two snapshots (e.g. two taps), :func:`mean_squared_displacement`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "MSDResult",
    "ThesisMSD",
    "bulk_movement",
    "bulk_movement_per_tap",
    "mean_squared_displacement",
    "per_tap",
    "thesis_msd",
    "thesis_msd_total",
    "unwrap",
]


def _as_positions(positions, name="positions") -> np.ndarray:
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {pos.shape}")
    if pos.shape[0] == 0:
        raise ValueError(f"{name} is empty")
    return pos


def _pair(pos_a, pos_b):
    a = _as_positions(pos_a, "pos_a")
    b = _as_positions(pos_b, "pos_b")
    if a.shape != b.shape:
        raise ValueError(f"snapshots differ in shape: {a.shape} vs {b.shape}")
    return a, b


def unwrap(positions, images, box) -> np.ndarray:
    """Unwrapped positions ``positions + images * box`` (``images``: integer image counters (N, 3))."""
    pos = _as_positions(positions)
    img = np.asarray(images, dtype=float)
    if img.shape != pos.shape:
        raise ValueError(f"images must have shape {pos.shape}, got {img.shape}")
    return pos + img * np.asarray(box, dtype=float).reshape(1, 3)


def thesis_msd(steps_positions) -> np.ndarray:
    """Thesis Eq. 2.8 per direction from a stored trajectory of unwrapped positions.

    ``MSD_x = sum_{i=1}^{n_ts} (1/N) sum_j [x_j(t_i) - x_j(t_{i-1})]^2``, likewise y and z.

    Parameters
    ----------
    steps_positions : (n_ts + 1, N, 3) array
        Unwrapped positions at the start of the tracking (index 0) and after each time step.

    Returns
    -------
    (3,) array ``(MSD_x, MSD_y, MSD_z)`` in m^2.  Scales with the time step (see module doc).
    """
    traj = np.asarray(steps_positions, dtype=float)
    if traj.ndim != 3 or traj.shape[2] != 3:
        raise ValueError(f"steps_positions must have shape (n_steps+1, N, 3), got {traj.shape}")
    if traj.shape[0] < 1 or traj.shape[1] == 0:
        raise ValueError("steps_positions needs at least one snapshot and one particle")
    d = np.diff(traj, axis=0)
    return np.einsum("sjk,sjk->k", d, d) / traj.shape[1]


def per_tap(msd_sum, n_taps) -> np.ndarray:
    """Thesis Eq. 2.9: the Eq. 2.8 sum divided by the number of taps ``n_taps`` since tracking began."""
    n = float(n_taps)
    if not n > 0:
        raise ValueError(f"n_taps must be > 0, got {n_taps!r}")
    return np.asarray(msd_sum, dtype=float) / n


def thesis_msd_total(msd_xyz) -> np.ndarray:
    """The "total" column of the thesis MSD tables: ``sqrt(MSD_x^2 + MSD_y^2 + MSD_z^2)``.

    Inferred, not stated, in the thesis: five of the six rows of its MSD-per-tap tables (4.1, 5.1)
    satisfy this to the printed precision (e.g. 0.66/26.58/0.68 -> 26.60), while ``x + y + z``
    matches none.  The alternating-tap row (5.49/10.70/0.67, total 12.18 vs 12.04 from the norm)
    is larger, as expected if the norm was taken per realisation before ensemble averaging (the
    mean of norms is >= the norm of means).  The physically additive total is
    ``MSD_x + MSD_y + MSD_z`` (``np.sum``); report which one you use.
    """
    m = np.asarray(msd_xyz, dtype=float)
    return np.sqrt(np.sum(m * m, axis=-1))


class ThesisMSD:
    """Streaming accumulator of thesis Eq. 2.8 (no trajectory storage).

    >>> acc = ThesisMSD(x0)         # unwrapped positions at the start of tracking
    >>> acc.update(x1); acc.update(x2)   # after every time step
    >>> acc.msd, acc.per_tap(n_taps)
    """

    def __init__(self, positions):
        self._last = _as_positions(positions).copy()
        self._sum = np.zeros(3)
        self.n_steps = 0

    def update(self, positions) -> None:
        """Add the step from the previously given positions to ``positions`` (unwrapped)."""
        pos = _as_positions(positions)
        if pos.shape != self._last.shape:
            raise ValueError(f"shape changed from {self._last.shape} to {pos.shape}")
        d = pos - self._last
        self._sum += np.einsum("jk,jk->k", d, d) / pos.shape[0]
        self._last = pos.copy()
        self.n_steps += 1

    @property
    def msd(self) -> np.ndarray:
        """Eq. 2.8 so far, (3,) per direction."""
        return self._sum.copy()

    def per_tap(self, n_taps) -> np.ndarray:
        """Eq. 2.9 so far."""
        return per_tap(self._sum, n_taps)


@dataclass(frozen=True)
class MSDResult:
    """Ordinary mean squared displacement between two snapshots."""

    per_direction: np.ndarray  #: (3,) <dx^2>, <dy^2>, <dz^2> (m^2)
    total: float  #: <|dr|^2> = sum of the three (m^2)


def mean_squared_displacement(pos_a, pos_b) -> MSDResult:
    """Ordinary MSD ``<(r_j(b) - r_j(a))^2>`` over particles between two unwrapped snapshots."""
    a, b = _pair(pos_a, pos_b)
    d = b - a
    per = np.mean(d * d, axis=0)
    return MSDResult(per, float(np.sum(per)))


def bulk_movement(pos_now, pos_before, components=(0, 1, 2)) -> float:
    """Thesis Eq. 3.1 as printed: the mean over particles of the displacement *magnitude*,

    ``(1/N) sum_i [(x_i(T) - x_i(T-100))^2 + (y_i(T) - y_i(T-100))^2 + (z_i(T) - z_i(T-100))^2]^(1/2)``

    between the snapshot after tap ``T - 100`` (``pos_before``) and after tap ``T`` (``pos_now``),
    from unwrapped positions.  Note it is the mean of ``|dr|``, not the root of the mean of
    ``|dr|^2``.  The printed right-hand side has no division by the window although its left-hand
    side reads "Bulk Movement / tap" and the text says "averaged over 100 taps"; for the per-tap
    value use :func:`bulk_movement_per_tap`.  ``components`` selects the axes in the root, e.g.
    ``(0, 2)`` for the lateral movement used on the abscissa of thesis Fig. 3.14.
    """
    a, b = _pair(pos_before, pos_now)
    comp = list(components)
    if not comp or any(c not in (0, 1, 2) for c in comp):
        raise ValueError(f"components must be a non-empty subset of (0, 1, 2), got {components!r}")
    d = (b - a)[:, comp]
    return float(np.mean(np.sqrt(np.sum(d * d, axis=1))))


def bulk_movement_per_tap(tap_positions, window: int = 100, tap: int = -1, components=(0, 1, 2)) -> float:
    """Bulk movement per tap over the ``window`` taps ending at ``tap`` (thesis Eq. 3.1, Fig. 3.13).

    ``tap_positions`` is a sequence of unwrapped snapshots, one per tap, at rest after the tap
    (index ``k`` = after tap ``k``; include the state before the first tap at index 0 if you
    want ``T - window = 0`` to be allowed).  Returns ``bulk_movement(tap_positions[T],
    tap_positions[T - window]) / window`` with ``T = tap`` (default: the last snapshot), i.e. the
    mean displacement magnitude over the last ``window`` taps divided by the number of taps in the
    window.  The thesis uses ``window = 100`` (Fig. 3.13; Fig. 3.14 uses 10 taps).
    """
    traj = np.asarray(tap_positions, dtype=float)
    if traj.ndim != 3 or traj.shape[2] != 3:
        raise ValueError(f"tap_positions must have shape (n_snapshots, N, 3), got {traj.shape}")
    w = int(window)
    if w < 1:
        raise ValueError(f"window must be >= 1, got {window!r}")
    n = traj.shape[0]
    T = tap + n if tap < 0 else tap
    if not 0 <= T < n:
        raise IndexError(f"tap {tap} out of range for {n} snapshots")
    if T - w < 0:
        raise ValueError(f"window {w} reaches before the first snapshot (T = {T})")
    return bulk_movement(traj[T], traj[T - w], components=components) / w
