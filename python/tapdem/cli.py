"""The ``tapdem`` command: thin over the Python API.

    tapdem bench [--repeats N] [--json] [--write docs/performance.md]
"""

from __future__ import annotations

import argparse
import sys

from .errors import TapdemError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tapdem", description="DEM simulation of tapped granular beds")
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("bench", help="particle-steps per second on the settled 3456-sphere thesis bed")
    b.add_argument("--repeats", type=int, default=5, help="timed runs per figure (median reported)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--write", metavar="FILE", help="append a dated record to FILE (docs/performance.md)")
    b.add_argument("--no-cycle", action="store_true", help="skip the full tap-cycle measurement")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "bench":
            from . import bench

            if args.repeats < 1:
                raise SystemExit("tapdem bench: --repeats must be >= 1")
            return bench.main(args)
    except TapdemError as exc:
        print(f"tapdem: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
