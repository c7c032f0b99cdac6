"""The thesis MSD per tap against the bed's solids fraction, case by case, from a kept ensemble:

    python tools/msd_against_nu.py ENSEMBLE CASE_A CASE_B [NU] [AXIS] [FIRST]

ENSEMBLE: an ensemble directory (say reproduce/chapter4); CASE_A, CASE_B: two of its cases (say
periodic_vertical_G3 solid_vertical_G3); NU: the solids fraction to compare them at (default 0.636,
the random close packed level of thesis section 6.3); AXIS: x, y or z (default y); FIRST: the first
tap of each realization that the fits use (default 2, as on the pages: the tap from the poured bed
moves more than the tapped bed after it; 1 takes it in).

Per realization, the straight line of `tapdem.studies.reproduce.msd_against_nu` (MSD per tap against nu
before the tap), as the Chapter 4 page's rows "at equal nu" fit it; printed: the slope per 0.01 of
nu and the MSD at NU, each as mean and 95 % CI over the realizations (Student's t), the range of nu
the fits saw, and A over B at NU beside A over B over the last 10 taps both cases have reached (the
page's ratio at equal taps). Only reads the ensemble. docs/reproduce/README.md, "The solid walls'
MSD and the bed's solids fraction", says what it showed.
"""
import math
import os
import sys

import numpy as np

from tapdem.ensemble import open_ensemble
from tapdem.studies.reproduce import _ci, _msd_mean, _ratio, msd_against_nu


def main(argv) -> int:
    try:
        path, name_a, name_b = argv[:3]
        nu = float(argv[3]) if len(argv) > 3 else 0.636
        axis = argv[4] if len(argv) > 4 else "y"
        first = int(argv[5]) if len(argv) > 5 else 2
        if len(argv) > 6 or axis not in ("x", "y", "z") or first < 1:
            raise ValueError
    except ValueError:
        sys.exit(__doc__)
    if not os.path.isfile(os.path.join(path, "ensemble.json")):
        sys.exit(f"msd_against_nu: {path}: not an ensemble directory (no ensemble.json)")
    ens = open_ensemble(path)
    missing = [n for n in (name_a, name_b) if n not in ens.cases]
    if missing:
        sys.exit(f"msd_against_nu: no case {', '.join(missing)} in {path} (it has {', '.join(ens.cases)})")
    cases = {n: ens[n] for n in (name_a, name_b)}
    j = "xyz".index(axis)
    at = {}
    print(f"| case | realizations | taps | nu before a tap | slope of MSD_{axis} per 0.01 of nu | "
          f"MSD_{axis} per tap x 1e7/d at nu = {nu:g} |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, c in cases.items():
        slopes, values, (lo, hi) = msd_against_nu(c, j, nu, first)
        sm, sci, _ = _ci(slopes * 0.01)
        pm, pci, n = _ci(values)
        at[name] = (pm, pci)
        last = sorted({int(np.min(c.n_taps)), int(np.max(c.n_taps))})
        print(f"| {name} | {n} | {first} to {'-'.join(map(str, last))} | {lo:.4f}-{hi:.4f} | "
              f"{sm:+.2f} ± {sci:.2f} | {pm:.2f} ± {pci:.2f}{'' if lo <= nu <= hi else ' (extrapolated)'} |")
    end = int(min(np.min(c.n_taps) for c in cases.values()))
    tap_ratio = _ratio(*(_msd_mean(c, j, end) for c in cases.values()))
    nu_ratio = _ratio(at[name_a], at[name_b])
    print()
    print(f"MSD_{axis} {name_a} / {name_b}: at taps {max(1, end - 9)}-{end} of each "
          f"{tap_ratio[0]:.3f} ± {tap_ratio[1]:.3f}; at nu = {nu:g} {nu_ratio[0]:.3f} ± {nu_ratio[1]:.3f}")
    return 0 if all(math.isfinite(v) for v in (*tap_ratio, *nu_ratio)) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
