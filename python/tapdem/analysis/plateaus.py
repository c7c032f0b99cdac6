"""Metastable plateaus and large-scale densification jumps in nu(tap) (thesis Sec. 3.2).

The thesis sees beds stall on metastable plateaus (nu about 0.66-0.68) and leave them by
"large scale densification ... a sharp rise in the solids fraction over the course of 1-4 taps".
:func:`find_plateaus` finds both in one curve; every threshold is a parameter (docs/analysis.md).

Method
------
1. **Noise** ``sigma``: the tap-to-tap scatter, ``1.4826 * MAD(diff(nu)) / sqrt(2)``. First
   differences remove a slow trend and the median ignores the few jumps.
2. **Jumps.** Levels are medians over ``hold`` taps: ``before(i)`` of the taps ending at ``i``,
   ``after(j)`` of the taps starting at ``j``. A jump from tap ``i`` to ``i + k``
   (``1 <= k <= max_jump_taps``) needs
   ``rise = after(i + k) - before(i) >= max(min_rise, n_sigma_jump * sigma * sqrt(2))``, and a
   rise concentrated in those taps: ``rise >= concentration * wide``, where ``wide`` is the same
   rise measured ``context`` taps further out on both sides (a steady ramp of densification fails
   this; a step passes). Overlapping candidates are one jump, located by the shortest window that
   holds 90 % of the group's largest rise. A jump
   needs ``hold + context`` taps on each side, so none is found in the first and last few taps.
3. **Plateaus.** On the running median of ``smooth`` taps, a plateau is a stretch of at least
   ``min_length`` taps, not crossing a jump, whose range (max - min) stays within
   ``band = max(min_band, n_sigma_band * sigma)``; stretches are grown greedily from the left.
   A slow steady rise therefore shows as consecutive plateaus with no jump between them; each
   plateau reports its ``drift`` (the rise of the fitted line across it) to tell the two apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import median_filter

from ..errors import InputError

__all__ = ["Plateau", "Jump", "PlateauAnalysis", "find_plateaus", "noise_level"]


@dataclass(frozen=True)
class Plateau:
    start: int  #: first tap of the plateau
    end: int  #: last tap of the plateau
    level: float  #: mean nu over the plateau
    spread: float  #: standard deviation of nu over the plateau
    drift: float  #: rise of the least-squares line across the plateau (slope * (end - start))

    @property
    def n_taps(self) -> int:
        return self.end - self.start + 1


@dataclass(frozen=True)
class Jump:
    start: int  #: last tap before the rise
    end: int  #: tap at which the rise is complete
    rise: float  #: after(end) - before(start)
    before: float  #: level before (median of ``hold`` taps)
    after: float  #: level after

    @property
    def n_taps(self) -> int:
        return self.end - self.start


@dataclass(frozen=True)
class PlateauAnalysis:
    taps: np.ndarray = field(repr=False)
    nu: np.ndarray = field(repr=False)
    noise: float  #: estimated tap-to-tap noise sigma
    band: float  #: plateau band used
    jump_threshold: float  #: minimum rise of a jump used
    plateaus: tuple[Plateau, ...]
    jumps: tuple[Jump, ...]
    parameters: dict

    def summary(self) -> str:
        lines = [f"noise sigma {self.noise:.2e}; plateau band {self.band:.4f}; jump threshold {self.jump_threshold:.4f}"]
        for p in self.plateaus:
            lines.append(f"  plateau taps {p.start}-{p.end} ({p.n_taps}): nu = {p.level:.4f} +/- {p.spread:.4f}, "
                         f"drift {p.drift:+.4f}")
        for j in self.jumps:
            lines.append(f"  jump    taps {j.start}-{j.end} ({j.n_taps} taps): {j.before:.4f} -> {j.after:.4f} "
                         f"(+{j.rise:.4f})")
        if not self.plateaus and not self.jumps:
            lines.append("  no plateau and no jump")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"noise": self.noise, "band": self.band, "jump_threshold": self.jump_threshold,
                "parameters": dict(self.parameters),
                "plateaus": [dict(start=p.start, end=p.end, level=p.level, spread=p.spread, drift=p.drift)
                             for p in self.plateaus],
                "jumps": [dict(start=j.start, end=j.end, rise=j.rise, before=j.before, after=j.after)
                          for j in self.jumps]}


def noise_level(nu) -> float:
    """Robust tap-to-tap noise: 1.4826 MAD of the first differences / sqrt(2)."""
    d = np.diff(np.asarray(nu, dtype=float))
    if d.size == 0:
        return math.nan
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def _levels(nu, hold):
    n = nu.size
    before = np.full(n, np.nan)
    after = np.full(n, np.nan)
    for i in range(hold - 1, n):
        before[i] = np.median(nu[i - hold + 1:i + 1])
    for j in range(0, n - hold + 1):
        after[j] = np.median(nu[j:j + hold])
    return before, after


def _positive(name, value, integer=False, allow_zero=False):
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool) if integer else \
        isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        kind = "an integer" if integer else "a finite number"
        raise InputError(f"{name} must be {kind} {'>= 0' if allow_zero else '> 0'}, got {value!r}")


def find_plateaus(taps, nu, *, min_length: int = 20, min_band: float = 0.004, n_sigma_band: float = 4.0,
                  smooth: int = 5, min_rise: float = 0.005, n_sigma_jump: float = 5.0, max_jump_taps: int = 4,
                  hold: int = 3, context: int = 5, concentration: float = 0.5) -> PlateauAnalysis:
    """Plateaus and densification jumps of nu(tap); parameters as in the module docstring.

    Parameters
    ----------
    taps, nu : (n,) arrays
        Tap numbers (strictly increasing) and the solids fraction after each.
    min_length : int
        Shortest plateau (taps).
    min_band, n_sigma_band : float
        Plateau band = max(min_band, n_sigma_band * sigma): allowed range of the smoothed nu.
    smooth : int
        Running-median width (taps) for the plateau test (1 = none).
    min_rise, n_sigma_jump : float
        A jump rises at least max(min_rise, n_sigma_jump * sigma * sqrt(2)).
    max_jump_taps : int
        Longest rise that counts as a jump (the thesis: 1-4 taps).
    hold : int
        Taps in the median levels before and after a jump.
    context : int
        Taps further out on each side for the concentration test.
    concentration : float
        Fraction of the wider rise that must happen within the jump (0 < value <= 1).
    """
    t = np.asarray(taps, dtype=float)
    y = np.asarray(nu, dtype=float)
    if t.ndim != 1 or y.shape != t.shape:
        raise InputError(f"taps and nu must be 1-D arrays of the same length, got {t.shape} and {y.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise InputError("taps and nu must be finite (drop the NaN taps first)")
    if t.size and np.any(np.diff(t) <= 0):
        raise InputError("taps must be strictly increasing")
    for name, v in (("min_length", min_length), ("smooth", smooth), ("max_jump_taps", max_jump_taps),
                    ("hold", hold)):
        _positive(name, v, integer=True)
    _positive("context", context, integer=True, allow_zero=True)
    for name, v in (("min_band", min_band), ("n_sigma_band", n_sigma_band), ("min_rise", min_rise),
                    ("n_sigma_jump", n_sigma_jump)):
        _positive(name, v, allow_zero=True)
    if not (isinstance(concentration, (int, float)) and 0 < concentration <= 1):
        raise InputError(f"concentration must be in (0, 1], got {concentration!r}")
    params = dict(min_length=min_length, min_band=min_band, n_sigma_band=n_sigma_band, smooth=smooth,
                  min_rise=min_rise, n_sigma_jump=n_sigma_jump, max_jump_taps=max_jump_taps, hold=hold,
                  context=context, concentration=concentration)
    n = y.size
    sigma = noise_level(y) if n >= 3 else math.nan
    s = 0.0 if not math.isfinite(sigma) else sigma
    band = max(min_band, n_sigma_band * s)
    thr = max(min_rise, n_sigma_jump * s * math.sqrt(2.0))

    # ---- jumps
    jumps: list[Jump] = []
    if n >= 2 * hold + 1:
        before, after = _levels(y, hold)
        cands = []  # (i, k, rise) meeting both criteria
        for i in range(hold - 1 + context, n):
            for k in range(1, max_jump_taps + 1):
                j = i + k
                if j + context > n - hold:
                    break
                rise = after[j] - before[i]
                wide = after[j + context] - before[i - context]
                if rise >= thr and rise >= concentration * wide:
                    cands.append((i, k, float(rise)))
        groups: list[list[tuple[int, int, float]]] = []
        for c in cands:  # ordered by i: overlapping windows form one jump
            if groups and c[0] <= max(g[0] + g[1] for g in groups[-1]):
                groups[-1].append(c)
            else:
                groups.append([c])
        for g in groups:
            top = max(c[2] for c in g)
            # the shortest window that holds 90 % of the largest rise locates the jump
            i, k, rise = min((c for c in g if c[2] >= 0.9 * top), key=lambda c: (c[1], -c[2]))
            jumps.append(Jump(int(t[i]), int(t[i + k]), rise, float(before[i]), float(after[i + k])))

    # ---- plateaus, between the jumps
    plateaus: list[Plateau] = []
    if n >= min_length:
        sm = median_filter(y, size=smooth, mode="nearest") if smooth > 1 else y
        # a plateau may not contain the inside of a jump (start < tap <= end)
        blocked = np.zeros(n, dtype=bool)
        for jp in jumps:
            blocked |= (t > jp.start) & (t < jp.end)
        cut = np.zeros(n, dtype=bool)  # cut[i]: taps i-1 and i lie on different sides of a jump
        for jp in jumps:
            cut |= (t > jp.start) & (np.concatenate([[-np.inf], t[:-1]]) <= jp.start)
        start = 0
        while start <= n - min_length:
            if blocked[start]:
                start += 1
                continue
            lo = hi = sm[start]
            end = start
            while end + 1 < n and not blocked[end + 1] and not cut[end + 1]:
                lo2, hi2 = min(lo, sm[end + 1]), max(hi, sm[end + 1])
                if hi2 - lo2 > band:
                    break
                lo, hi, end = lo2, hi2, end + 1
            if end - start + 1 >= min_length:
                seg, ts = y[start:end + 1], t[start:end + 1]
                slope = np.polyfit(ts, seg, 1)[0]
                plateaus.append(Plateau(int(t[start]), int(t[end]), float(np.mean(seg)), float(np.std(seg)),
                                        float(slope * (ts[-1] - ts[0]))))
                start = end + 1
            else:
                start += 1
    return PlateauAnalysis(t, y, sigma, band, thr, tuple(plateaus), tuple(jumps), params)
