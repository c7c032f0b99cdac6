"""Keep thesis-bed working ensembles in the repository: the end-of-session step of issue 15.

Run from the repository root, after copying (or rsyncing) the working run files of each chapter into
``reproduce-runs/CHAPTER/runs/`` (the run files only; they resume bit for bit wherever they are):

    python tools/keep_thesis_runs.py chapter4 chapter5 chapter3

For each chapter: the working manifest is made whole (every case of ``tapdem reproduce CHAPTER --bed
thesis``, run or not), the cases it shares with another chapter are seeded from that chapter's kept
runs (the longer run file wins, never past a branch point), the statistics are rewritten, and then
``tapdem reproduce CHAPTER --bed thesis --no-run --keep`` compacts it into ``reproduce/CHAPTER`` and
rewrites ``docs/reproduce/CHAPTER.md``. Chapters are kept in the order given, so give the chapter that
owns a shared case first (chapter4 before chapter5 and chapter3).
"""

from __future__ import annotations

import os
import sys

from tapdem import cli
from tapdem.ensemble import _merge_manifest, write_statistics
from tapdem.reproduce import _seed_from_shared, bed_specs


def keep(key: str, runs: str = "reproduce-runs", kept: str = "reproduce") -> int:
    work = os.path.join(runs, key)
    os.makedirs(work, exist_ok=True)
    specs = bed_specs(key, "thesis")[0]
    _merge_manifest(work, specs, f"tapdem reproduce {key} --bed thesis")
    for path in _seed_from_shared(key, kept, work, specs):
        print(f"{key}: {path} from the same case kept by another chapter", file=sys.stderr)
    write_statistics(work)
    return cli.main(["reproduce", key, "--bed", "thesis", "--no-run", "--keep"])


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    sys.exit(max(keep(k) for k in sys.argv[1:]))
