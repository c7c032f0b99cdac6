"""The ``tapdem`` command: thin over the Python API.

    tapdem run SCENE.in -o RUN.h5 --taps N [--gamma G] [--direction D] [--walls W] [--seed S]
               [--relax fixed|rest] [--snapshot-every K] [--checkpoint-every K] [--msd] [--overwrite]
    tapdem run --resume RUN.h5 --taps M
    tapdem plot RUN.h5 [--out DIR] [--pdf]
    tapdem study accuracy [--out docs/accuracy.md] [--quick]
    tapdem bench [--repeats N] [--json] [--write docs/performance.md]

Exit status: 0 done; 2 bad input or file; 3 numerical blow-up (the last good checkpoint is kept);
128 + signal number after SIGTERM or Ctrl-C (a checkpoint was written first).
"""

from __future__ import annotations

import argparse
import sys
import time

from .errors import TapdemError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tapdem", description="DEM simulation of tapped granular beds")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="pour and tap one realization, writing an HDF5 run file",
                       description="Pour a bed from a namelist scene and tap it, writing every tap's "
                                   "observables, snapshots and checkpoints to RUN.h5 (docs/outputs.md).")
    r.add_argument("scene", nargs="?", help="namelist file of the scene (not with --resume)")
    r.add_argument("-o", "--output", metavar="RUN.h5", help="run file to create")
    r.add_argument("--resume", metavar="RUN.h5", help="continue this run file from its last checkpoint")
    r.add_argument("--taps", type=int, required=True, help="taps to run (more taps, with --resume)")
    r.add_argument("--gamma", type=float, help="tap intensity Gamma (overrides the scene)")
    r.add_argument("--direction", choices=("vertical", "horizontal", "alternating"), help="tap direction")
    r.add_argument("--walls", choices=("periodic", "solid", "solid-moving"), help="lateral walls")
    r.add_argument("--seed", type=int, help="seed of the random pour (overrides the scene)")
    r.add_argument("--relax", choices=("fixed", "rest"), default="fixed",
                   help="relaxation after each tap: fixed tpour, or until at rest (tpour = bound)")
    r.add_argument("--snapshot-every", type=int, default=10, metavar="K", help="snapshot every K taps (0: none)")
    r.add_argument("--checkpoint-every", type=int, default=1, metavar="K", help="checkpoint every K taps")
    r.add_argument("--no-voronoi", action="store_true", help="no local (Voronoi) solids fraction on snapshots")
    r.add_argument("--msd", action="store_true", help="accumulate the thesis MSD (as imsd = 1 in the scene)")
    r.add_argument("--overwrite", action="store_true", help="replace an existing run file")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    pl = sub.add_parser("plot", help="figures of a run file (PNG; PDF with --pdf)")
    pl.add_argument("file", help="run file (HDF5)")
    pl.add_argument("--out", metavar="DIR", help="directory for the figures (default: beside the file)")
    pl.add_argument("--pdf", action="store_true", help="also write PDF")
    st = sub.add_parser("study", help="measured speed-accuracy studies (docs/accuracy.md)")
    st.add_argument("which", choices=("accuracy",), help="the study to run")
    st.add_argument("--out", default="docs/accuracy.md", help="page to write (default docs/accuracy.md)")
    st.add_argument("--quick", action="store_true", help="fewer values and steps (minutes, not tens of minutes)")
    b = sub.add_parser("bench", help="particle-steps per second on the settled 3456-sphere thesis bed")
    b.add_argument("--repeats", type=int, default=5, help="timed runs per figure (median reported)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--write", metavar="FILE", help="append a dated record to FILE (docs/performance.md)")
    b.add_argument("--no-cycle", action="store_true", help="skip the full tap-cycle measurement")
    b.add_argument("--scaling", action="store_true",
                   help="cost per particle-step and memory per sphere from 1e3 to 1e6 spheres (FCC beds)")
    b.add_argument("--compare-lammps", action="store_true",
                   help="also run the same bed in LAMMPS (lmp on PATH) and print the ratios")
    return p


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "run":
            return _run(args, parser)
        if args.command == "plot":
            from .figures import write_figures

            for name in write_figures(args.file, args.out, ("png", "pdf") if args.pdf else ("png",)):
                print(name)
            return 0
        if args.command == "study":
            from .study import write_accuracy_page

            write_accuracy_page(args.out, quick=args.quick, log=lambda m: print(m, file=sys.stderr))
            return 0
        if args.command == "bench":
            from . import bench

            if args.repeats < 1:
                raise SystemExit("tapdem bench: --repeats must be >= 1")
            return bench.main(args)
    except TapdemError as exc:
        from .errors import NumericalError
        from .experiment import RunInterrupted

        if isinstance(exc, RunInterrupted):
            print(f"tapdem: {exc}", file=sys.stderr)
            return 128 + exc.signum
        print(f"tapdem: error: {exc}", file=sys.stderr)
        return 3 if isinstance(exc, NumericalError) else 2
    return 0


def _run(args, parser) -> int:
    from tqdm import tqdm

    from .experiment import Run, RunOptions
    from .scene import Scene
    from .simulation import RelaxPolicy

    if args.taps < 0:
        parser.error("--taps must be >= 0")
    bar = None
    show = not args.no_progress
    # redraw at most every 0.5 s on a terminal, every 30 s into a log file
    interval = 0.5 if sys.stderr.isatty() else 30.0
    last_draw = [0.0]

    def draw(force=False):
        now = time.monotonic()
        if force or now - last_draw[0] >= interval:
            bar.refresh()
            last_draw[0] = now

    def pour_progress(kind, cp):
        nonlocal bar
        if not show:
            return
        if bar is None:
            bar = tqdm(total=cp["relax_max"], desc="pour (steps)", unit="step", unit_scale=True, leave=False,
                       mininterval=interval)
        bar.n = cp["steps"]
        draw()

    if args.resume:
        given = [f"--{k.replace('_', '-')}" for k in ("scene", "output", "gamma", "direction", "walls", "seed",
                                                       "overwrite")
                 if getattr(args, k) not in (None, False)]
        if given:
            parser.error(f"--resume continues a run as it was started; not allowed with it: {', '.join(given)}")
        run = Run.resume(args.resume)
    else:
        if not args.scene or not args.output:
            parser.error("a new run needs SCENE.in and -o RUN.h5 (or --resume RUN.h5)")
        scene = Scene.from_namelist(args.scene)
        changes = {}
        if args.gamma is not None:
            changes["gamma"] = args.gamma
        if args.direction is not None:
            changes["tap_direction"] = args.direction
        if args.walls is not None:
            changes["lateral_walls"] = args.walls
        if args.seed is not None:
            changes["seed"] = args.seed
        if args.msd:
            changes["msd"] = True
        if changes:
            scene = scene.replace(**changes)
        options = RunOptions(relax=RelaxPolicy(mode=args.relax), snapshot_every=args.snapshot_every,
                             checkpoint_every=args.checkpoint_every, voronoi=not args.no_voronoi)
        run = Run.create(scene, args.output, options=options, overwrite=args.overwrite,
                         command=" ".join(["tapdem"] + sys.argv[1:]), progress=pour_progress)
        if bar is not None:
            bar.close()
            bar = None
        pr = run.sim.pour_record
        print(f"poured: nu = {pr.solids_fraction:.4f}, fill height {pr.fill_height:.4f} m, "
              f"{pr.time:.3f} s settled ({'at rest' if pr.at_rest else 'time bound reached'}), "
              f"{pr.wall_seconds:.1f} s wall", file=sys.stderr)
    start = run.n_taps
    if show:
        bar = tqdm(total=args.taps, desc="taps", unit="tap", dynamic_ncols=True, mininterval=interval,
                   bar_format="{l_bar}{bar}| {n:.2f}/{total} [{elapsed}<{remaining}{postfix}]")
    done = [0]

    def progress(rec, fraction):
        if bar is None:
            return
        if rec is None:
            bar.n = done[0] + fraction
            draw()
        else:
            done[0] += 1
            bar.n = done[0]
            bar.set_postfix_str(f"tap {rec.tap}, nu {rec.solids_fraction:.4f}, {rec.wall_seconds:.1f} s/tap",
                                refresh=False)
            draw(force=done[0] == args.taps or sys.stderr.isatty())

    try:
        with run:
            records = run.run(args.taps, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if records:
        last = records[-1]
        print(f"{run.writer.path}: taps {start + 1}-{last.tap} done, nu = {last.solids_fraction:.4f}",
              file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
