"""Chapter 5's alternating taps against the mean of its vertical and horizontal taps, from a kept ensemble:

    python tools/alternating_msd.py [ENSEMBLE] [TAPS]

ENSEMBLE: a Chapter 5 ensemble directory with the cases solid_vertical_G3, solid_horizontal_G3 and
solid_alternating_G3 sharing their pours (default reproduce/chapter5); TAPS: how many of the last
taps all realizations have reached to average (default 10, as Table 5.1: its last 10).

Alternating taps are vertical on odd taps and horizontal on even ones, so over an even window
their MSD per tap is the mean of a vertical and a horizontal tap's if each alternate tap moves the
bed as a pure one does. Per component (x, y, z) and realization (paired by pour) this prints the
alternating MSD, the mean of the vertical and horizontal MSD, their difference, and the horizontal
weight w that the alternating MSD implies, alternating = w * horizontal + (1 - w) * vertical (x and
y; the z components of the three are too close for w to mean anything): mean and 95 % CI over the
realizations (Student's t). The last lines give the same from Table 5.1's values. Only reads the
ensemble. docs/reproduce/README.md, "The alternating taps' MSD and the mean of the two directions",
says what it showed.
"""
import os
import sys

import numpy as np

from tapdem.ensemble import open_ensemble
from tapdem.studies.reproduce import THESIS, _ci, _common_taps, _msd_last

CASES = ("solid_vertical_G3", "solid_horizontal_G3", "solid_alternating_G3")


def main(argv) -> int:
    try:
        path = argv[0] if argv else os.path.join("reproduce", "chapter5")
        window = int(argv[1]) if len(argv) > 1 else 10
        if len(argv) > 2 or window < 2 or window % 2:
            raise ValueError
    except ValueError:
        sys.exit(__doc__ + "\nalternating_msd: TAPS must be an even number >= 2")
    if not os.path.isfile(os.path.join(path, "ensemble.h5")):
        sys.exit(f"alternating_msd: {path}: not an ensemble directory (no ensemble.h5)")
    ens = open_ensemble(path)
    missing = [n for n in CASES if n not in ens.cases or not len(ens[n].seeds)]
    if missing:
        sys.exit(f"alternating_msd: {path}: no runs of {', '.join(missing)}")
    vert, hor, alt = (ens[n] for n in CASES)
    if not vert.seeds == hor.seeds == alt.seeds:
        sys.exit(f"alternating_msd: {path}: the three cases have different seeds "
                 f"({vert.seeds}, {hor.seeds}, {alt.seeds}); they must share their pours")
    end = _common_taps(vert, hor, alt)
    if end < window:
        sys.exit(f"alternating_msd: {path}: the cases share {end} taps, fewer than TAPS = {window}")
    print(f"{path}: seeds {', '.join(map(str, alt.seeds))}, taps {end - window + 1}-{end}, MSD per tap x 1e7/d")
    per_run = [_msd_last(c, last=window, end=end) for c in (vert, hor, alt)]  # (R, 3) each, as the page's rows
    for j, axis in enumerate("xyz"):
        v, h, a = (m[:, j] for m in per_run)
        mix = (v + h) / 2
        line = (f"{axis}: alternating {_pm(a)}, mean of vertical and horizontal {_pm(mix)}, "
                f"difference {_pm(a - mix)}")
        if axis != "z":
            line += f", horizontal weight w {_pm((a - v) / (h - v), 3)}"
        print(line)
    t = THESIS["msd"]
    for i, axis in enumerate("xy"):
        v, h, a = t["solid_vertical_ch5"][i], t["solid_horizontal"][i], t["solid_alternating"][i]
        print(f"Table 5.1, {axis}: alternating {a:.2f}, mean of vertical and horizontal {(v + h) / 2:.2f}, "
              f"horizontal weight w {(a - v) / (h - v):.3f}")
    return 0


def _pm(values, digits: int = 2) -> str:
    m, ci, _ = _ci(values)
    return f"{m:.{digits}f} +- {ci:.{digits}f}"


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
