"""Keep thesis-bed working ensembles in the repository: the step that ends a session of thesis-bed runs.

Run from the repository root, after copying (or rsyncing) the working run files of each chapter into
``reproduce-runs/CHAPTER/runs/`` (the run files only; they resume bit for bit wherever they are):

    python tools/keep_thesis_runs.py chapter4 chapter5 chapter3

For each chapter: the working manifest is made whole (every case of ``tapdem reproduce CHAPTER --bed
thesis``, run or not), the cases it shares with another chapter are seeded from that chapter's kept
runs (the longer run file wins, never past a branch point), the statistics are rewritten, and then
``tapdem reproduce CHAPTER --bed thesis --no-run --keep`` compacts it into ``reproduce/CHAPTER`` and
rewrites ``docs/reproduce/CHAPTER.md``. Chapters are kept in the order given, so give the chapter that
owns a shared case first (chapter4 before chapter5 and chapter3).

The keep is recorded in the manifest's commands only when it changes what is kept: a case or seed the
working manifest did not have, or a run file with more taps than the kept one (or none kept). Keeping
a chapter whose runs did not advance rewrites neither its manifest nor its statistics (whose
``created`` stamp would change), so ``reproduce/CHAPTER`` stays byte for byte as it was.
"""

from __future__ import annotations

import glob
import os
import sys

from tapdem import cli
from tapdem.ensemble import MANIFEST_NAME, _merge_manifest, read_manifest, write_statistics
from tapdem.studies.reproduce import _seed_from_shared, bed_specs
from tapdem.runfile import open_run


def _taps(path: str) -> int:
    with open_run(path) as f:
        return int(f.n_taps)


def advanced(work: str, kept: str) -> list[str]:
    """The run files of ``work`` (``runs/CASE/seedN.h5``) with more taps than their kept copy in ``kept``."""
    out = []
    for path in sorted(glob.glob(os.path.join(work, "runs", "*", "*.h5"))):
        there = os.path.join(kept, os.path.relpath(path, work))
        if not os.path.exists(there) or _taps(path) > _taps(there):
            out.append(path)
    return out


def keep(key: str, runs: str = "reproduce-runs", kept: str = "reproduce") -> int:
    work = os.path.join(runs, key)
    os.makedirs(work, exist_ok=True)
    specs = bed_specs(key, "thesis")[0]
    command = f"tapdem reproduce {key} --bed thesis"
    old = read_manifest(work)["cases"] if os.path.exists(os.path.join(work, MANIFEST_NAME)) else None
    new = _merge_manifest(work, specs, command, write=False)["cases"]  # refuses a changed case
    for path in _seed_from_shared(key, kept, work, specs):
        print(f"{key}: {path} from the same case kept by another chapter", file=sys.stderr)
    if new != old or advanced(work, os.path.join(kept, key)):
        _merge_manifest(work, specs, command)
        write_statistics(work)
    return cli.main(["reproduce", key, "--bed", "thesis", "--no-run", "--keep"])


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    sys.exit(max(keep(k) for k in sys.argv[1:]))
