"""The thesis's case studies (Ching 2014, Chapters 3, 4 and 5) run by tapdem, and their pages.

``tapdem reproduce chapter4 --bed thesis`` runs the chapter's ensemble on the thesis's own bed
(skipping what is finished) and writes ``docs/reproduce/chapter4.md`` with its figures: the
protocol, what this ensemble reduced against the thesis, ONE table of the thesis's quantities
with tapdem's value, its 95 % confidence interval and a verdict computed from the numbers
(:func:`verdict_value`, :func:`verdict_sign`, :func:`verdict_interval`), and the commands.

Beds and scales of every chapter:

* ``--bed thesis``: the thesis's bed (``inputs/ch*.in``: 3456 spheres, 12 d x 12 d, its contact
  law and protocol) at the scale this 2-core machine allows (:attr:`Chapter.thesis`: 4
  realizations x 60 taps; Chapter 3: 3 x 60, then 60 per branch, and nu after 60 taps at Gamma =
  2, 4, 5 with 2 realizations). ``--realizations``/``--taps``/``--then-taps`` scale it up, to the
  thesis's own numbers (:attr:`Chapter.full`) on a cluster. One ensemble directory per chapter.
* ``--bed small`` (alias ``--reduced``): a 144-sphere bed (6 d x 6 d, about 4 layers), 3
  realizations, 40 taps: a quick check of the machinery, not of the thesis's numbers. Its pages go
  to ``docs/reproduce/small/``; its three chapters share one ensemble directory.

What the repository keeps of a thesis-bed ensemble (``reproduce/<chapter>/``, written by
``--keep``, :func:`tapdem.ensemble.compact_ensemble`): the manifest, the statistics and every run
file compacted (per-tap series and the last checkpoint, no snapshots, compressed), with no path of
the machine it ran on. ``--no-run`` rewrites a page from that alone; a run seeds its working
directory from it, so a later ``--taps 300`` continues the kept runs instead of starting again.
``tapdem reproduce keep CHAPTER ...`` (:func:`keep_main`) keeps working runs made elsewhere.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import math
import os
import sys
import textwrap
from dataclasses import dataclass

import numpy as np

from ..ensemble import StopRule
from ..errors import InputError
from ..experiment import RunOptions
from ..scene import THESIS_KNOBS, Scene
from ..simulation import THESIS_RELAX

__all__ = ["CHAPTERS", "THESIS", "BEDS", "chapter_specs", "bed_specs", "select_cases", "write_page",
           "verdict_value", "verdict_sign", "verdict_same", "verdict_interval", "msd_against_nu", "main", "keep_main",
           "keep_chapter", "advanced_runs", "KEEP_CHAPTERS"]

#: the small bed: 144 spheres of d = 2 cm in a 6 d x 6 d box, 0.4 m tall (4 layers of spheres)
REDUCED_BED = {"n_particles": 144, "box": (0.12, 0.4, 0.12)}

BEDS = ("thesis", "small")

#: where the repository keeps the compact thesis-bed ensembles (one directory per chapter)
KEPT_DIR = "reproduce"


@dataclass(frozen=True)
class Scale:
    realizations: int
    taps: int
    then_taps: int | None = None
    sweep_realizations: int | None = None  #: Chapter 3: realizations per Gamma of the nu(Gamma) sweep
    sweep_taps: int | None = None  #: Chapter 3: taps of the nu(Gamma) sweep (None: as many as the base, ``taps``)


@dataclass(frozen=True)
class Chapter:
    key: str
    title: str
    input: str  #: the scene file under inputs/ (the thesis bed)
    walls: tuple[str, ...]
    directions: tuple[str, ...]
    gamma: float
    then_gammas: tuple[float, ...]
    full: Scale  #: the thesis's own realizations and taps
    reduced: Scale  #: the small bed
    thesis: Scale  #: the thesis bed at what this machine allows (the default of --bed thesis)
    sweep_gammas: tuple[float, ...] = ()  #: thesis bed: nu after N taps at these Gammas too (Fig. 3.1)
    #: what the thesis's text says of its taps per realization, where ``full.taps`` is a lower bound read from it
    taps_said: str = ""


CHAPTERS = {
    "chapter3": Chapter("chapter3", "Chapter 3: relaxation case studies (Gamma = 3, then 2.75 and 3.25)",
                        "ch3_gamma3.in", ("periodic",), ("vertical",), 3.0, (2.75, 3.25),
                        full=Scale(25, 650, 6000, 25), reduced=Scale(3, 40, 20), thesis=Scale(3, 60, 60, 2),
                        sweep_gammas=(2.0, 4.0, 5.0)),
    "chapter4": Chapter("chapter4", "Chapter 4: solid vs. periodic walls", "ch4_periodic.in",
                        ("periodic", "solid", "solid-moving"), ("vertical",), 3.0, (),
                        full=Scale(5, 2527), reduced=Scale(3, 40), thesis=Scale(4, 60),
                        taps_said="≥ 2527 (not stated; Fig. 4.3 shows taps 2526–2527 of realization 1)"),
    "chapter5": Chapter("chapter5", "Chapter 5: horizontal vs. vertical tapping", "ch5_vertical.in",
                        ("solid",), ("vertical", "horizontal", "alternating"), 3.0, (),
                        full=Scale(5, 200), reduced=Scale(3, 40), thesis=Scale(4, 60),
                        taps_said="≥ 200 (not stated; §6.3: the alternating ensemble reaches 0.636 in 200)"),
}

#: the thesis's numbers that the pages compare with (section or table of Ching 2014)
THESIS = {
    # poured nu, Chapter 4 (docs/protocol.md): mean +- the spread over its 5 realizations (thesis_ci)
    "nu0": {"periodic": (0.617, 0.001), "solid": (0.589, 0.001)},
    "realizations": 5,  # Chapters 4 and 5: "three ensembles of five systems" (section 4.1), five per direction (5.1)
    "nu_periodic_50": 0.636,  # section 6.3: "reached a solids fraction of 0.636 in 50 taps"
    "alternating_taps_to_0636": 200,  # section 6.3: the alternating ensemble takes 200 taps
    "alternating_over_periodic": 4.0,  # section 6.3: "4 times as long"
    "alternating_total_less": 0.38,  # section 5.2: "38% less total mean squared displacement"
    "branch_taps": 6000,  # section 3.2: the branches were tapped at least 6000 taps
    "fig31_taps": 650,  # Figure 3.1: nu after 650 taps against Gamma
    "dt": 6.3e-6,  # section 2.8: Eq. 2.10 with p = 40 "works out to be around 6.3 x 10^-6" [s]
    # Table 4.1 and Table 5.1: ensemble average of the MSD per tap x 1e7 / d: (x, y, z, total)
    "msd": {
        "periodic_vertical": (0.66, 26.58, 0.68, 26.60),
        "solid_vertical": (0.69, 19.86, 0.70, 19.88),
        "solid-moving_vertical": (0.65, 19.72, 0.65, 19.74),
        "solid_vertical_ch5": (0.69, 19.72, 0.66, 19.74),
        "solid_horizontal": (8.51, 3.18, 0.68, 9.11),
        "solid_alternating": (5.49, 10.70, 0.67, 12.18),
    },
}

#: the random close packed level the thesis's rises head for (section 6.3: 0.636 in 50 taps)
RCP = 0.636

#: the thesis's protocol, which every chapter runs: the fixed relaxation tpour after each tap, set
#: here and not taken from RelaxPolicy's default, so that a speed knob made default (docs/accuracy.md)
#: changes neither what a page reproduces nor the identity of the kept runs
THESIS_OPTIONS = RunOptions(relax=THESIS_RELAX)


def override_scale(sc, **values):
    """The scale ``sc`` (a frozen dataclass) with each of ``values`` not None put in, each checked to
    be an integer >= 1 (the error names the field): the overrides of ``--realizations``/``--taps``
    for the tube and fig31, and the check of each of the chapters' (:func:`_override`)."""
    for name, v in values.items():
        if v is not None:
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"{name}: must be an integer >= 1, got {v!r}")
            sc = dataclasses.replace(sc, **{name: v})
    return sc


def _override(s: Scale, realizations, taps, then_taps, sweep_taps=None) -> Scale:
    for name, v in (("realizations", realizations), ("taps", taps), ("then_taps", then_taps),
                    ("sweep_taps", sweep_taps)):
        if v is None:
            continue
        replaced = override_scale(s, **{name: v})  # checks v, naming the field
        if name == "then_taps" and s.then_taps is None:
            raise InputError("then_taps: only Chapter 3 has branches (--then-taps)")
        if name == "sweep_taps" and s.sweep_realizations is None:
            raise InputError("sweep_taps: only Chapter 3 on the thesis bed has the nu(Gamma) sweep (--sweep-taps)")
        s = replaced
        if name == "realizations" and s.sweep_realizations is not None:
            s = dataclasses.replace(s, sweep_realizations=v)  # the sweep's seeds 1.. grow with the base's
    return s


#: the chapter whose scene sets, on the thesis bed, the fields that do not change a trajectory
#: (:data:`SHARED_FIELDS`) for every chapter's runs
SHARED_CHAPTER = "chapter4"
#: fields of the scene that change no trajectory: n_taps is tapdem-sim's run length (an ensemble taps
#: as many times as its spec says) and the MSD sums are bookkeeping beside the integration
SHARED_FIELDS = ("n_taps", "msd")


def chapter_scene(ch: Chapter, reduced: bool, inputs: str) -> Scene:
    """The chapter's base scene: the thesis input; reduced: the 144-sphere bed with MSD on (all chapters alike).

    On the thesis bed, :data:`SHARED_FIELDS` come from :data:`SHARED_CHAPTER`'s input, so that the
    cases two chapters have in common are the same runs, namelist for namelist: Chapter 4's solid
    walls are Chapter 5's vertical taps, and Chapter 4's periodic walls are Chapter 3's Gamma = 3
    base (:func:`_seed_from_shared` starts them from the other chapter's kept runs).

    Either bed runs with the thesis's p = 40 and no other speed knob (:data:`THESIS_KNOBS`), whatever
    the input says: the pages reproduce the thesis protocol, with :data:`THESIS_OPTIONS`."""
    if reduced:
        # one scene for all chapters, so that they can share realizations
        return Scene.from_namelist(os.path.join(inputs, "ch4_periodic.in")).replace(**REDUCED_BED, **THESIS_KNOBS)
    scene = Scene.from_namelist(os.path.join(inputs, ch.input)).replace(**THESIS_KNOBS)
    if ch.key != SHARED_CHAPTER:
        shared = Scene.from_namelist(os.path.join(inputs, CHAPTERS[SHARED_CHAPTER].input))
        scene = scene.replace(**{k: getattr(shared, k) for k in SHARED_FIELDS})
    return scene


def chapter_specs(key: str, *, reduced: bool, inputs: str = "inputs", realizations: int | None = None,
                  taps: int | None = None, then_taps: int | None = None, scale: Scale | None = None):
    """(EnsembleSpec, Scale, Scene) of a chapter's main cases: the thesis's (``reduced=False``) or
    the small bed's scale (or ``scale``), with ``realizations``/``taps``/``then_taps`` overriding it."""
    from ..ensemble import ensemble_spec

    ch = _chapter(key)
    sc = _override(scale or (ch.reduced if reduced else ch.full), realizations, taps, then_taps)
    scene = chapter_scene(ch, reduced, inputs)
    spec = ensemble_spec(scene, realizations=sc.realizations, taps=sc.taps, gammas=(ch.gamma,), walls=ch.walls,
                         directions=ch.directions, then_gammas=ch.then_gammas, then_taps=sc.then_taps,
                         options=THESIS_OPTIONS)
    return spec, sc, scene


def bed_specs(key: str, bed: str, *, inputs: str = "inputs", realizations: int | None = None,
              taps: int | None = None, then_taps: int | None = None, sweep_taps: int | None = None):
    """([EnsembleSpec, ...], Scale, Scene) of ``tapdem reproduce KEY --bed BED``.

    The first spec is :func:`chapter_specs` (for the thesis bed: its full-scale cases, seeds and
    namelists at :attr:`Chapter.thesis`'s realizations and taps, or the overrides). Chapter 3 on
    the thesis bed adds the nu(Gamma) sweep: the main case at each of ``sweep_gammas`` with
    ``sweep_realizations`` realizations and as many taps as the Gamma = 3 base, or ``sweep_taps``
    (Fig. 3.1 after 650 taps: the base's own taps are the branch point; it goes on past it as
    Chapter 4's periodic case, the same runs).
    """
    from ..ensemble import ensemble_spec

    if bed not in BEDS:
        raise InputError(f"bed: must be one of {', '.join(BEDS)}, got {bed!r}")
    ch = _chapter(key)
    small = bed == "small"
    spec, sc, scene = chapter_specs(key, reduced=small, inputs=inputs, realizations=realizations, taps=taps,
                                    then_taps=then_taps, scale=ch.reduced if small else ch.thesis)
    if sweep_taps is not None:  # refused where the scale has no sweep (the small bed, Chapters 4 and 5)
        sc = _override(sc, None, None, None, sweep_taps)
    specs = [spec]
    if not small and ch.sweep_gammas:
        specs.append(ensemble_spec(scene, realizations=sc.sweep_realizations, taps=sc.sweep_taps or sc.taps,
                                   gammas=ch.sweep_gammas,
                                   walls=ch.walls, directions=ch.directions, options=THESIS_OPTIONS))
    return specs, sc, scene


def select_cases(specs, cases=None, seeds=None) -> list:
    """The specs of ``tapdem reproduce ... --cases ... --seeds ...``: only the ``cases`` named (and the
    cases their branches start from) and only the ``seeds`` given, each None for all of them. What is
    left out is neither run nor changed; the page still covers every case of the chapter."""
    if cases is None and seeds is None:
        return list(specs)
    by_name = {c.name: c for sp in specs for c in sp.cases}
    all_seeds = sorted({x for sp in specs for x in sp.seeds})
    want = set(by_name)
    if cases is not None:
        unknown = [n for n in cases if n not in by_name]
        if unknown or not cases:
            raise InputError(f"cases: {', '.join(unknown) or 'none given'}: not a case of this chapter; "
                             f"give one or more of {', '.join(by_name)}")
        want = set()
        for name in cases:
            while name:  # a branch needs its source's runs up to the branch point
                want.add(name)
                name = by_name[name].source
    if seeds is not None:
        bad = [x for x in seeds if x not in all_seeds]
        if bad or not seeds:
            raise InputError(f"seeds: {', '.join(map(str, bad)) or 'none given'}: this scale's seeds are "
                             f"{all_seeds[0]}..{all_seeds[-1]} (--realizations sets how many)")
    out = []
    for sp in specs:
        keep_cases = tuple(c for c in sp.cases if c.name in want)
        keep_seeds = tuple(x for x in sp.seeds if seeds is None or x in seeds)
        if keep_cases and keep_seeds:
            out.append(dataclasses.replace(sp, cases=keep_cases, seeds=keep_seeds))
    return out


def _chapter(key: str) -> Chapter:
    try:
        return CHAPTERS[key]
    except KeyError:
        raise InputError(f"chapter: must be one of {', '.join(CHAPTERS)}, got {key!r}") from None


def runs_dir(runs: str, key: str, reduced: bool) -> str:
    return os.path.join(runs, "reduced") if reduced else os.path.join(runs, key)


# ====================================================================== the command


def _bed(args) -> str:
    if args.reduced and args.bed == "thesis":
        raise InputError("--reduced is --bed small; give one of them")
    return "small" if args.reduced else (args.bed or "thesis")


#: kept ensembles beside the chapters' whose cases a chapter may share: the thesis-bed accuracy study
#: (``tapdem study accuracy --thesis-bed``), whose reference is Chapter 4's periodic case
SHARED_ENSEMBLES = ("accuracy",)


def _seed_from_shared(key: str, kept_root: str, work: str, specs) -> list[str]:
    """Copy into ``work`` the run files of the cases that another chapter's kept ensemble, or one of
    :data:`SHARED_ENSEMBLES` (under ``kept_root``), has with the same identity, where ``work`` lacks
    them or has fewer taps (:func:`tapdem.ensemble.seed_from_kept` with ``longer``). Returns the
    copied run files."""
    from ..ensemble import seed_from_kept

    copied = []
    for other in (*CHAPTERS, *SHARED_ENSEMBLES):
        if other != key:
            copied += seed_from_kept(os.path.join(kept_root, other), work, specs, manifest=False, longer=True)
    return copied


def _sweep_taps(args, key: str) -> int | None:
    """``--sweep-taps`` for chapter ``key``: Chapter 3's alone (``all`` and ``census`` run the other
    chapters with it too, which have no nu(Gamma) sweep)."""
    return getattr(args, "sweep_taps", None) if key == "chapter3" else None


#: the chapters whose kept checkpoints carry the bulk-movement window (the positions of the last
#: ``bulk_window`` taps): only Chapter 3's pages read bulk movement (Eq. 3.1, its branch rows).
#: Chapters 4 and 5, the tube and fig31 read none, so a run of theirs that advanced is kept without it, as
#: ``--no-history`` keeps it (half the size of a 3456-sphere checkpoint; the motion still resumes
#: bit for bit): the budget of docs/reproduce/README.md, "What the repository keeps"
WINDOW_CHAPTERS = ("chapter3",)


def keeps_window(key: str, args) -> bool:
    """Whether the kept checkpoints of ``key`` (a chapter, ``"tube"`` or ``"fig31"``) carry the bulk-movement
    window: only the chapters of :data:`WINDOW_CHAPTERS`, and not with ``--no-history``."""
    return not args.no_history and key in WINDOW_CHAPTERS


def run_and_keep(key: str, specs, to_run, work: str, kept: str, args, *, scale, seed: bool = True) -> bool:
    """The run and keep of a study with one ensemble directory (the tube, fig31): unless
    ``--no-run``, the kept runs of ``specs`` copied from ``kept`` into ``work`` (``seed``) and
    ``to_run`` run there, resuming what is there; with ``--keep``, ``work`` compacted into ``kept``
    (with the bulk-movement window as :func:`keeps_window` says for ``key``), a checkpoint kept only
    for a realization short of its case's taps at the study's own ``scale`` (the specs without
    overrides) or at ``specs``'s, whichever is more: a realization that is done keeps its series
    alone, by the rule for a finished study (docs/reproduce/README.md, "What the repository
    keeps"), and a session's shorter ``--taps`` does not finish one.
    Returns whether a realization failed (each failure printed, naming its case and seed)."""
    from ..ensemble import compact_ensemble, run_ensemble, seed_from_kept

    failed = False
    if not args.no_run:
        os.makedirs(work, exist_ok=True)
        if seed:
            for path in seed_from_kept(kept, work, specs):
                print(f"reproduce: resuming the kept run {path}", file=sys.stderr)
        report = run_ensemble(to_run, work, scheduler=args.scheduler, workers=args.workers,
                              progress=lambda p: print(f"reproduce {work}: {p.line()}", file=sys.stderr, flush=True),
                              progress_every=args.progress_every, command=" ".join(["tapdem"] + sys.argv[1:]))
        for case, seed_, message in report.failures:
            print(f"tapdem: error: case {case} seed {seed_}: {message}", file=sys.stderr)
        failed = bool(report.failures)
    if args.keep:
        if not os.path.isdir(work):
            raise InputError(f"--keep: no ensemble under {work} to keep (--runs)")
        full = {c.name: c.taps for sp in scale for c in sp.cases}
        goal = {c.name: max(c.taps, full.get(c.name, 0)) for sp in specs for c in sp.cases}
        sizes = compact_ensemble(work, kept, history=keeps_window(key, args), checkpoints=goal,
                                 log=lambda m: print(f"reproduce: {m}", file=sys.stderr))
        print(f"kept {work} in {kept}: {len(sizes)} run files, {sum(sizes.values()) / 1e6:.1f} MB", file=sys.stderr)
    return failed


def main(args) -> int:
    from ..ensemble import MANIFEST_NAME, compact_ensemble, open_ensemble, run_ensemble, seed_from_kept

    if getattr(args, "to_state", False) and args.chapter in ("tube", "fig31", "census", "keep"):
        raise InputError(f"--to-state: only for the thesis chapters (chapter3, chapter4, chapter5), not {args.chapter}")
    if args.chapter == "census":
        return census_main(args)
    if args.chapter == "keep":
        return keep_main(args)
    if args.chapter == "tube":
        from .tube import main as tube_main
        return tube_main(args)
    if args.chapter == "fig31":
        from .fig31 import main as fig31_main
        return fig31_main(args)
    bed = _bed(args)
    small = bed == "small"
    if args.no_history and not args.keep:
        raise InputError("--no-history: only with --keep")
    if args.keep and small:
        raise InputError("--keep: only the thesis bed's ensembles are kept (--bed thesis)")
    if args.keep and args.no_run and not all(os.path.isdir(runs_dir(args.runs, k, small)) for k in _keys(args)):
        raise InputError(f"--keep --no-run: no ensemble under {args.runs} to keep (--runs)")
    keys = _keys(args)
    if getattr(args, "sweep_taps", None) is not None and "chapter3" not in keys:
        raise InputError("--sweep-taps: only Chapter 3 has the nu(Gamma) sweep (tapdem reproduce chapter3 or all)")
    pages = args.out or (os.path.join("docs", "reproduce", "small") if small else os.path.join("docs", "reproduce"))
    by_dir: dict[str, list] = {}
    kept_of: dict[str, str] = {}
    plans = {}
    for key in keys:
        specs, sc, scene = bed_specs(key, bed, inputs=args.inputs, realizations=args.realizations, taps=args.taps,
                                     then_taps=args.then_taps, sweep_taps=_sweep_taps(args, key))
        work = runs_dir(args.runs, key, small)
        kept = os.path.join(args.kept, key)
        by_dir.setdefault(work, []).extend(select_cases(specs, args.cases, args.seeds))
        kept_of[work] = kept
        plans[key] = (specs, sc, scene, work, kept)
    failed = False
    if not args.no_run:
        for work, specs in by_dir.items():
            os.makedirs(work, exist_ok=True)
            if small:  # the small base scene, for the equivalent tapdem ensemble command
                plans[keys[0]][2].to_namelist(os.path.join(work, "reduced.in"),
                                              title=("tapdem small bed for docs/reproduce/small: 144 spheres, "
                                                     "6 d x 6 d", ""))
            else:
                for path in seed_from_kept(kept_of[work], work, specs):
                    print(f"reproduce: resuming the kept run {path}", file=sys.stderr)
                chapter = os.path.basename(kept_of[work])
                for path in _seed_from_shared(chapter, args.kept, work, specs):
                    print(f"reproduce: resuming {path} from the same case kept by another chapter", file=sys.stderr)

            def show(p, out=work):
                print(f"reproduce {out}: {p.line()}", file=sys.stderr, flush=True)

            report = run_ensemble(specs, work, scheduler=args.scheduler, workers=args.workers,
                                  progress=show, progress_every=args.progress_every,
                                  command=" ".join(["tapdem"] + sys.argv[1:]),
                                  stop=STATE_RULE if args.to_state else None)
            for case, seed, message in report.failures:
                print(f"tapdem: error: case {case} seed {seed}: {message}", file=sys.stderr)
            failed = failed or bool(report.failures)
    if args.keep:
        for key in keys:
            specs, sc, scene, work, kept = plans[key]
            sizes = compact_ensemble(work, kept, history=keeps_window(key, args),
                                     log=lambda m: print(f"reproduce: {m}", file=sys.stderr))
            print(f"kept {work} in {kept}: {len(sizes)} run files, {sum(sizes.values()) / 1e6:.1f} MB",
                  file=sys.stderr)
    if args.no_pages:
        return 4 if failed else 0
    os.makedirs(pages, exist_ok=True)
    ensembles = {}
    for key in keys:
        specs, sc, scene, work, kept = plans[key]
        from_kept = not small and (args.keep or args.no_run) and os.path.isfile(os.path.join(kept, MANIFEST_NAME))
        source = kept if from_kept else work
        ensembles[key] = (open_ensemble(source, refresh=args.no_run and not from_kept), source)
    for key in keys:
        specs, sc, scene, work, kept = plans[key]
        ens, source = ensembles[key]
        others = {k: e for k, (e, _) in ensembles.items() if k != key}
        if key == "chapter5" and "chapter4" not in others and not small:
            others.update(_other_ensemble("chapter4", args, from_kept=source == kept))
        if key == "chapter3" and not small:  # its Fig. 3.1 row at 650 taps (tapdem.studies.fig31)
            others.update(_other_ensemble("fig31", args, from_kept=getattr(args, "fig31_from_kept", source == kept)))
        path = write_page(key, ens, specs, sc, bed=bed, out=pages, source=source, others=others)
        print(path)
    return 4 if failed else 0


#: the chapters ``tapdem reproduce keep`` takes (the thesis bed's; kept in the order given)
KEEP_CHAPTERS = ("chapter3", "chapter4", "chapter5")

#: options of ``tapdem reproduce`` that ``keep`` refuses: it keeps what ran, at the thesis bed's scale
_NOT_WITH_KEEP = (("--realizations", "realizations"), ("--taps", "taps"), ("--then-taps", "then_taps"),
                  ("--cases", "cases"), ("--seeds", "seeds"), ("--scheduler", "scheduler"),
                  ("--workers", "workers"), ("--no-run", "no_run"), ("--keep", "keep"), ("--reduced", "reduced"))


def advanced_runs(work: str, kept: str) -> list[str]:
    """The run files of the working ensemble ``work`` (``runs/CASE/seedN.h5``) with more taps than
    their kept copy in ``kept``, or with none kept."""
    from ..runfile import open_run

    def taps(path):
        with open_run(path) as f:
            return int(f.n_taps)

    out = []
    for path in sorted(glob.glob(os.path.join(work, "runs", "*", "*.h5"))):
        there = os.path.join(kept, os.path.relpath(path, work))
        if not os.path.exists(there) or taps(path) > taps(there):
            out.append(path)
    return out


def keep_chapter(key: str, args) -> int:
    """Keep the working thesis-bed runs of chapter ``key`` (``args.runs``/KEY) in ``args.kept``/KEY.

    The working manifest is made whole (every case and seed of ``tapdem reproduce KEY --bed
    thesis``, run or not; a changed case is refused), the cases it shares with another chapter are
    seeded from that chapter's kept runs (:func:`_seed_from_shared`: the longer run file wins, never
    past a branch point), and then ``tapdem reproduce KEY --bed thesis --no-run --keep`` compacts it
    into the kept directory and rewrites the page. The manifest (with the command recorded) and the
    statistics are rewritten only when that changes what is kept: a case or seed the working
    manifest did not have, or a run file with more taps than the kept one (or none kept); a
    chapter whose runs did not advance leaves its kept directory byte for byte as it was."""
    from ..ensemble import MANIFEST_NAME, merge_manifest, read_manifest, write_statistics

    work = runs_dir(args.runs, key, False)
    os.makedirs(work, exist_ok=True)
    specs = bed_specs(key, "thesis", inputs=args.inputs)[0]
    command = f"tapdem reproduce {key} --bed thesis"
    old = read_manifest(work)["cases"] if os.path.exists(os.path.join(work, MANIFEST_NAME)) else None
    new = merge_manifest(work, specs, command, write=False)["cases"]  # refuses a changed case
    for path in _seed_from_shared(key, args.kept, work, specs):
        print(f"{key}: {path} from the same case kept by another chapter", file=sys.stderr)
    if new != old or advanced_runs(work, os.path.join(args.kept, key)):
        merge_manifest(work, specs, command)
        write_statistics(work)
    return main(argparse.Namespace(**{**vars(args), "chapter": key, "bed": "thesis", "reduced": False,
                                      "no_run": True, "keep": True}))


def keep_main(args) -> int:
    """``tapdem reproduce keep CHAPTER [CHAPTER ...]``: the step that ends a session of thesis-bed
    runs. Each chapter of ``args.keep_chapters`` in turn, in the order given (:func:`keep_chapter`),
    so give the chapter that owns a shared case first (chapter4 before chapter5 and chapter3).
    Returns the largest exit status of the chapters'."""
    if args.bed == "small":
        raise InputError("reproduce keep: only the thesis bed's ensembles are kept (--bed thesis)")
    given = [o for o, k in _NOT_WITH_KEEP if getattr(args, k, None) not in (None, False)]
    if given:
        raise InputError(f"reproduce keep: {given[0]}: not with keep (it keeps the working runs as they are, "
                         f"at the thesis bed's scale; run them first with tapdem reproduce CHAPTER)")
    chapters = list(args.keep_chapters)
    bad = [k for k in chapters if k not in KEEP_CHAPTERS]
    if not chapters or bad:
        raise InputError(f"reproduce keep: give one or more of {', '.join(KEEP_CHAPTERS)}"
                         f"{', got ' + ', '.join(bad) if bad else ''}")
    return max(keep_chapter(k, args) for k in chapters)


def census_main(args) -> int:
    """``tapdem reproduce census``: docs/reproduce/census.md from the chapters' ensembles (the kept ones
    under --kept, else the working ones under --runs); runs nothing."""
    from .census import write_census
    from ..ensemble import MANIFEST_NAME, open_ensemble

    if _bed(args) != "thesis":
        raise InputError("census: only for the thesis bed (--bed thesis)")
    if args.keep or args.cases or args.seeds or args.scheduler:
        raise InputError("census: runs nothing; --keep, --cases, --seeds and --scheduler do not apply")
    rows, sources, ensembles = {}, [], {}
    for key in CHAPTERS:
        kept, work = os.path.join(args.kept, key), runs_dir(args.runs, key, False)
        source = kept if os.path.isfile(os.path.join(kept, MANIFEST_NAME)) else work
        if not os.path.isfile(os.path.join(source, MANIFEST_NAME)):
            raise InputError(f"census: no ensemble of {key} in {kept} or {work}; run tapdem reproduce {key} first")
        ensembles[key] = (open_ensemble(source, refresh=source == work), source)
    fig31 = _other_ensemble("fig31", args, from_kept=os.path.isfile(os.path.join(args.kept, "fig31", MANIFEST_NAME)))
    for key, (ens, source) in ensembles.items():
        specs, sc, scene = bed_specs(key, "thesis", inputs=args.inputs, realizations=args.realizations,
                                     taps=args.taps, then_taps=args.then_taps, sweep_taps=_sweep_taps(args, key))
        others = {**fig31, **{k: e for k, (e, _) in ensembles.items() if k != key}}
        rows[key] = page_rows(key, ens, specs, others)
        sources.append(f"`{_portable(source)}`")
    if fig31:
        sources.append(f"`{_portable(fig31['fig31'].directory)}`")
    out = args.out or os.path.join("docs", "reproduce")
    os.makedirs(out, exist_ok=True)
    tap = _tap_seconds(ensembles["chapter4"][0], list(ensembles["chapter4"][0].cases))
    prov = (f"Generated by `tapdem reproduce census` (tapdem {__import__('tapdem').build_info()['version']}) from the "
            f"ensembles {', '.join(sources)}, with the rows of the chapter pages computed as they compute them. "
            f"Costs at {FULL_TAP_SECONDS:g} s per thesis tap on one idle core (docs/performance.md); the kept "
            f"runs took a median of {tap:.1f} s per tap in the wall clock of a shared 2-core machine.")
    print(write_census(rows, out, tap_seconds=FULL_TAP_SECONDS, provenance=prov))
    return 0


def _keys(args) -> list[str]:
    return list(CHAPTERS) if args.chapter == "all" else [args.chapter]


def _other_ensemble(key: str, args, *, from_kept: bool) -> dict:
    """The ensemble of another chapter (Chapter 5's page compares with Chapter 4's periodic case), if there."""
    from ..ensemble import MANIFEST_NAME, STATISTICS_NAME, open_ensemble

    where = os.path.join(args.kept, key) if from_kept else runs_dir(args.runs, key, False)
    if not os.path.isfile(os.path.join(where, STATISTICS_NAME if not from_kept else MANIFEST_NAME)):
        return {}
    return {key: open_ensemble(where)}


def _portable(path: str) -> str:
    """``path`` as a page shows it: relative to the working directory (the repository root)."""
    from ..ensemble import portable_path

    return portable_path(path)


# ====================================================================== the numbers


#: seconds per tap cycle of the full thesis bed on one idle core, fixed tpour at p = 40
#: (docs/performance.md, record of 2026-12-18 06:42 UTC, commit e9acb70, the AMD EPYC machine;
#: 27.4 s on the Intel Xeon machine with the kernel of 2026-12-12)
FULL_TAP_SECONDS = 31.1

MSD_SCALE = 1e7  # thesis Tables 4.1 / 5.1: MSD per tap x 1e7 / d


def _pm(mean, ci, digits=4):
    if mean is None or not np.isfinite(mean):
        return "n/a"
    if ci is None or not np.isfinite(ci):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {ci:.{digits}f}"


def _ci(values):
    """(mean, 95 % CI half-width (Student t), n) of the finite values."""
    from ..ensemble import statistics

    v = np.asarray(values, dtype=np.float64).reshape(-1, 1)
    if not v.size:
        return np.nan, np.nan, 0
    m, sd, ci, n = statistics(v)
    return float(m[0]), float(ci[0]), int(n[0])


def _start_nu(ens, c):
    """nu per realization at the start of the case: the pour, or the source's nu at the branch point."""
    if c.source:
        src = ens[c.source]
        k = c.source_tap - 1
        return np.array([src.values["solids_fraction"][src.seeds.index(s), k] for s in c.seeds])
    return c.pour["solids_fraction"]


def _msd_last(c, last=10, end=None):
    """Per realization, the mean thesis MSD per tap over the ``last`` taps up to tap ``end``, x 1e7 / d:
    (R, 3). ``end``: by default the taps that every realization of ``c`` has reached, so that every
    realization is averaged over the same taps (:func:`_last10` names them); 0 (a realization still
    at its pour): each realization's own last taps."""
    d = float(c.diameter)
    end = _common_taps(c) if end is None else end
    out = []
    for r in range(len(c.seeds)):
        n = int(c.n_taps[r]) if end == 0 else end
        row = []
        for ax in "xyz":
            v = c.values[f"msd_{ax}"][r, max(0, n - last):n]
            row.append(np.mean(v) / d * MSD_SCALE if v.size and np.all(np.isfinite(v)) else np.nan)
        out.append(row)
    return np.array(out).reshape(-1, 3)


def _at_tap(c, tap: int) -> str:
    """Each realization's nu after ``tap`` taps (every realization has reached it), sorted: the mean of
    a few can hide one ordered bed."""
    v = c.values["solids_fraction"][:, tap - 1]
    return ", ".join(f"{x:.4f}" for x in sorted(v))


def _common_taps(*cases) -> int:
    """The taps that every realization of every case has reached."""
    return int(min((int(np.min(c.n_taps)) if len(c.n_taps) else 0) for c in cases))


def _first_tap(curve, level):
    hits = np.flatnonzero(np.asarray(curve) >= level)
    return int(hits[0]) + 1 if hits.size else None


# ====================================================================== verdicts

AGREES, DISAGREES, NOT_RESOLVED = "agrees", "disagrees", "not resolved"


def _short(n_done, n_needed):
    if n_needed is not None and n_done < n_needed:
        return NOT_RESOLVED, f"{n_done} of the {n_needed} taps it needs"
    return None


def thesis_ci(spread: float, n: int) -> float:
    """The 95 % CI half-width of the thesis's mean over ``n`` realizations whose spread (sample
    standard deviation) it states: ``t(0.975, n - 1) * spread / sqrt(n)``. The thesis's "0.617 ±
    0.001" is such a spread over its 5 realizations, not an uncertainty of the mean."""
    from scipy.stats import t as student_t

    return float(student_t.ppf(0.975, n - 1) * spread / math.sqrt(n))


def verdict_value(thesis: float, mean: float, ci: float, *, tol: float = 0.0, resolution: float,
                  taps: int | None = None, taps_needed: int | None = None) -> tuple[str, str]:
    """(verdict, reason) of a tapdem value ``mean ± ci`` (95 % CI over independent realizations)
    against the thesis's ``thesis ± tol`` (``tol``: the 95 % half-width of the thesis's own value,
    :func:`thesis_ci` of a stated spread, or half its last printed digit).

    The two uncertainties are independent, so the difference's 95 % half-width is
    ``u = sqrt(ci**2 + tol**2)``. *disagrees*: ``|mean - thesis| > u``; *agrees*: ``|mean - thesis|
    <= u`` and ``ci <= resolution`` (tapdem's CI is narrow enough to tell a gap of twice the
    resolution); *not resolved*: fewer taps than the quantity needs, no CI (fewer than 2
    realizations), or the thesis value inside a CI wider than ``resolution``.
    """
    short = _short(taps, taps_needed) if taps is not None else None
    if short:
        return short
    if not (np.isfinite(mean) and np.isfinite(ci)):
        return NOT_RESOLVED, "no confidence interval: fewer than 2 realizations"
    gap = abs(mean - thesis)
    u = math.hypot(ci, tol)
    if gap > u:
        return DISAGREES, f"off by {gap:.3g}, CI ± {ci:.2g}" + (f", thesis ± {tol:.2g}" if tol else "")
    if ci > resolution:
        return NOT_RESOLVED, f"CI ± {ci:.2g} wider than {resolution:.3g}"
    return AGREES, ""


def _not_judged(mean: float, ci: float, taps: int | None, taps_needed: int | None) -> tuple[str, str] | None:
    """*not resolved* with its reason where a difference ``mean ± ci`` cannot be judged: fewer taps
    than it needs, or no CI (fewer than 2 realizations); else None."""
    short = _short(taps, taps_needed) if taps is not None else None
    if short:
        return short
    if not (np.isfinite(mean) and np.isfinite(ci)):
        return NOT_RESOLVED, "no confidence interval: fewer than 2 realizations"
    return None


def verdict_sign(mean: float, ci: float, *, claim: str = ">", resolution: float | None = None,
                 taps: int | None = None, taps_needed: int | None = None) -> tuple[str, str]:
    """(verdict, reason) of the thesis's claim that a difference is ``> 0`` (or ``>= 0``, "as fast or
    faster") against tapdem's ``mean ± ci``.

    ``>``: agrees when the whole CI is above 0, disagrees when it is below, else not resolved.
    ``>=``: disagrees when the whole CI is below 0; agrees when the whole CI is above 0 (more, which
    the claim allows, however wide the CI), or when the CI is no wider than ``resolution`` and its
    lower end not below ``-resolution`` (the same, to the resolution); else not resolved.
    """
    if claim not in (">", ">="):
        raise InputError(f"claim: must be '>' or '>=', got {claim!r}")
    early = _not_judged(mean, ci, taps, taps_needed)
    if early:
        return early
    lo, hi = mean - ci, mean + ci
    if hi < 0:
        return DISAGREES, "the whole CI is below 0"
    if claim == ">":
        return (AGREES, "") if lo > 0 else (NOT_RESOLVED, "the CI includes 0")
    if lo > 0 or (ci <= resolution and lo >= -resolution):
        return AGREES, ""
    return NOT_RESOLVED, f"the CI reaches {lo:.2g}"


def verdict_same(mean: float, ci: float, *, resolution: float, claim: str = "same", taps: int | None = None,
                 taps_needed: int | None = None) -> tuple[str, str]:
    """(verdict, reason) of the thesis's claim that two quantities are the same (``claim="same"``)
    or apart (``"apart"``), against tapdem's difference ``mean ± ci``, to the quantity's
    ``resolution``: *the same* when the whole CI lies within ± resolution, *apart* when it lies
    wholly beyond it (|mean| − ci > resolution); the claim agrees with the one it names, disagrees
    with the other, and neither is not resolved. Symmetric: swapping the two quantities changes
    nothing; moving them past the resolution does."""
    if claim not in ("same", "apart"):
        raise InputError(f"claim: must be 'same' or 'apart', got {claim!r}")
    early = _not_judged(mean, ci, taps, taps_needed)
    if early:
        return early
    if abs(mean) + ci <= resolution:
        found = "same"
    elif abs(mean) - ci > resolution:
        found = "apart"
    else:
        return NOT_RESOLVED, f"the CI reaches across ± {resolution:g}"
    if found == claim:
        return AGREES, ""
    return DISAGREES, ("within" if found == "same" else "beyond") + f" ± {resolution:g}"


def verdict_interval(thesis: float, lo: float, hi: float, *, tol: float, resolution: float) -> tuple[str, str]:
    """(verdict, reason) of a tapdem interval ``[lo, hi]`` (``hi`` may be inf: not reached yet)
    against ``thesis ± tol``: disagrees when they do not overlap, agrees when they do and the
    interval is no wider than ``2 * resolution``, else not resolved."""
    if hi < thesis - tol or lo > thesis + tol:
        return DISAGREES, f"[{lo:.3g}, {hi:.3g}] outside {thesis:g} ± {tol:g}"
    if not np.isfinite(hi):
        return NOT_RESOLVED, "not reached within the taps run"
    if hi - lo > 2 * resolution:
        return NOT_RESOLVED, f"[{lo:.3g}, {hi:.3g}] wider than ± {resolution:g}"
    return AGREES, ""


@dataclass
class Row:
    """One row of a page's table."""

    quantity: str
    thesis: str
    value: str
    realizations: str
    taps: str
    verdict: tuple[str, str]

    def cells(self) -> str:
        kind, why = self.verdict
        v = f"**{kind}**" + (f" ({why})" if why else "")
        return f"| {self.quantity} | {self.thesis} | {self.value} | {self.realizations} | {self.taps} | {v} |"


TABLE_HEAD = ["| quantity | thesis | tapdem ± 95 % CI | realizations | taps | verdict |",
              "| --- | --- | --- | --- | --- | --- |"]

#: resolutions: the CI half-width below which an agreement counts (in the quantity's unit), each at
#: most half the effect its claims are about, so that an effect of that size is resolved:
#: nu: the claims tell random close packing (0.636) from the solid-walled beds' 0.62 at the same taps
#: and the poured states apart (0.589 and 0.617): gaps of 0.015 and more; half of the smallest is 0.0075,
#: and 0.005 is taken
NU_RESOLUTION = 0.005
#: the fraction of the way from the pour to RCP: the claims are that one case is ahead of another
#: (section 4.2: "took longer"); the smallest ahead the pages discuss is 0.2 of the way
RISE_RESOLUTION = 0.1
#: an MSD per tap, relative to the thesis's value: the time-step question alone is a 6 % effect
#: (6.697e-6 s of Eq. 2.10 against the "about 6.3e-6 s" of section 2.8), so 3 %
MSD_RELATIVE_RESOLUTION = 0.03
#: taps before an MSD per tap is judged: the thesis's tables average late taps of long runs (Table 5.1: the
#: last 10 of each; Fig. 4.3: taps 2526-2527), and a bed in its first taps is looser and moves differently;
#: by tap 50 the thesis's periodic ensemble has reached the random close packed 0.636 (section 6.3)
MSD_TAPS_NEEDED = 50
#: a ratio of two MSD: the disputed gap is 0.1 (periodic / solid MSD_y of 1.45 against the thesis's 1.34)
RATIO_RESOLUTION = 0.05
#: a percentage (section 5.2: "38 % less"): 3 points, as an MSD's 3 %
PERCENT_RESOLUTION = 0.03


def _rows_nu0(c, walls: str) -> Row:
    t, spread = THESIS["nu0"][walls]
    tol = thesis_ci(spread, THESIS["realizations"])
    m, ci, n = _ci(c.pour["solids_fraction"])
    return Row(f"poured ν₀, {walls} walls", f"{t:.3f} ± {spread:.3f} (spread of 5; mean ± {tol:.4f})", _pm(m, ci),
               str(n), "pour", verdict_value(t, m, ci, tol=tol, resolution=NU_RESOLUTION))


def _row_nu_at(c, tap: int, thesis: float, what: str) -> Row:
    T = _common_taps(c)
    k = min(tap, T)
    m, ci = (c.mean["solids_fraction"][k - 1], c.ci95["solids_fraction"][k - 1]) if k else (np.nan, np.nan)
    return Row(what, f"{thesis:.3f}", _pm(m, ci) + (f" (at tap {k}; realizations: {_at_tap(c, k)})" if k else ""),
               str(len(c.seeds)), f"{k} of {tap}",
               verdict_value(thesis, m, ci, tol=0.0005, resolution=NU_RESOLUTION, taps=T, taps_needed=tap))


def _progress(c, tap: int, start=None) -> np.ndarray:
    """Per realization, the fraction of the way from its start (default the pour) to RCP made by ``tap``."""
    nu0 = c.pour["solids_fraction"] if start is None else start
    v = c.values["solids_fraction"][:, tap - 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(RCP > nu0, (v - nu0) / (RCP - nu0), np.nan)


def _diff(a: np.ndarray, b: np.ndarray, paired: bool):
    """mean ± CI of a - b: per realization when paired (same pours), else the two CIs in quadrature."""
    if paired:
        m, ci, _ = _ci(a - b)
        return m, ci
    (ma, ca, _), (mb, cb, _) = _ci(a), _ci(b)
    return ma - mb, math.hypot(ca, cb)


def _diff_by_pour(a, va, b, vb):
    """mean ± CI of ``va - vb`` (values per realization of the cases ``a`` and ``b``): paired over the
    seeds both cases have when those share their pours (the same poured bed), else unpaired."""
    common = [s for s in a.seeds if s in b.seeds]
    ia, ib = [a.seeds.index(s) for s in common], [b.seeds.index(s) for s in common]
    if len(common) >= 2 and np.array_equal(a.pour["solids_fraction"][ia], b.pour["solids_fraction"][ib]):
        return _diff(np.asarray(va)[ia], np.asarray(vb)[ib], paired=True)
    return _diff(va, vb, paired=False)


def _same_pours(a, b) -> bool:
    return a.seeds == b.seeds and np.array_equal(a.pour["solids_fraction"], b.pour["solids_fraction"])


def _row_slower(fast, slow, what: str, thesis: str = "> 0 (§4.2, §6.3)", tap_at: int = 50) -> Row:
    """The thesis's claim that ``slow`` rises more slowly than ``fast``: at a stated tap, the
    difference of the fractions of the way from the pour to RCP (0.636)."""
    T = _common_taps(fast, slow)
    k = min(tap_at, T)
    paired = _same_pours(fast, slow)
    if k >= 1:
        m, ci = _diff(_progress(fast, k), _progress(slow, k), paired)
        mf, ms = np.nanmean(_progress(fast, k)), np.nanmean(_progress(slow, k))
        value = f"{_pm(m, ci, 2)} ({mf:.2f} − {ms:.2f}" + (", paired by pour" if paired else "") + ")"
    else:
        m = ci = np.nan
        value = "n/a"
    return Row(what, thesis, value, f"{len(fast.seeds)} + {len(slow.seeds)}", f"at tap {k}",
               verdict_sign(m, ci, claim=">", taps=T, taps_needed=10))


#: the taps the thesis's MSD tables average: Table 5.1 "the last 10 taps" (section 5.2); Table 4.1 does not
#: say ("ensemble averaged mean square displacements per tap"; its Fig. 4.3 shows taps 2526-2527)
THESIS_MSD_TAPS = {"4.1": "not stated, late: Fig. 4.3 shows 2526–2527", "5.1": "its last 10"}


def _last10(*cases, table: str = "5.1") -> str:
    T = _common_taps(*cases)
    said = THESIS_MSD_TAPS[table]
    if T == 0:  # a realization still at its pour: each one's own last taps, up to 10
        return f"each realization's last ≤ 10 (no tap common to all yet; thesis: {said})"
    return f"{max(1, T - 9)}–{T} of each (thesis: {said})"


def _msd_rows(c, thesis_row, label: str, dt_scale: float = 1.0) -> list[Row]:
    """Thesis MSD per tap (Table 4.1 / 5.1) x 1e7 / d, each realization's last 10 taps, then the realizations.
    ``dt_scale``: every cell multiplied by it (the thesis MSD is proportional to dt): 1 on the pages,
    whose one rule compares at Eq. 2.10's dt; another value only for the page's sensitivity line."""
    m = _msd_last(c) * dt_scale
    taps = _last10(c, table="4.1" if "Table 4.1" in label else "5.1")
    rows = []
    means = []
    for j, ax in enumerate("xyz"):
        mean, ci, n = _ci(m[:, j])
        means.append(mean)
        t = thesis_row[j]
        rows.append(Row(f"MSD_{ax} per tap × 10⁷/d, {label}", f"{t:.2f}", _pm(mean, ci, 2), str(n), taps,
                        verdict_value(t, mean, ci, tol=0.005, resolution=MSD_RELATIVE_RESOLUTION * t,
                                      taps=_common_taps(c), taps_needed=MSD_TAPS_NEEDED)))
    total = float(np.sqrt(np.sum(np.square(means))))
    _, tci, n = _ci(np.sqrt(np.sum(m * m, axis=1)))
    t = thesis_row[3]
    rows.append(Row(f"MSD total per tap × 10⁷/d, {label}", f"{t:.2f}", _pm(total, tci, 2), str(n), taps,
                    verdict_value(t, total, tci, tol=0.005, resolution=MSD_RELATIVE_RESOLUTION * t,
                                  taps=_common_taps(c), taps_needed=MSD_TAPS_NEEDED)))
    return rows


def _row_vertical_over_lateral(c, label: str, factor: float = 10.0) -> Row:
    """Fig. 4.3's "the vertical MSD is over a magnitude larger than the horizontal MSD" (section 4.2):
    per realization, its MSD_y per tap over the larger of its MSD_x and MSD_z (each realization's
    last 10 taps, as the MSD rows), minus ``factor``; agrees when the whole CI of that excess is
    above 0 (the pages' one rule for a difference > 0)."""
    m = _msd_last(c)
    r = m[:, 1] / np.maximum(m[:, 0], m[:, 2])
    mean, ci, n = _ci(r)
    return Row(f"MSD_y ÷ the larger lateral MSD per tap, {label} (Fig. 4.3: \"over a magnitude larger\")",
               f"> {factor:g}", _pm(mean, ci, 1), str(n), _last10(c, table="4.1"),
               verdict_sign(mean - factor, ci, claim=">", taps=_common_taps(c), taps_needed=MSD_TAPS_NEEDED))


def _row_alternating_jumps(alt, ax: str) -> Row:
    """Fig. 5.3's "the x and y directions show the alternating taps as larger jumps and smaller jumps"
    (section 5.2): per realization of the alternating ensemble, its MSD per tap along ``ax`` over the
    taps whose direction moves the floor along that axis (horizontal taps for x, vertical for y) over
    the same MSD at the other taps, each realization's last 10 taps (5 of each), minus 1; agrees when
    the whole CI of that excess is above 0 (the one rule for a difference > 0), disagrees when below.
    The thesis does not say which taps make the larger jumps: the axis the floor moves along is read
    as the larger, so that the verdict can fail."""
    along = 2 if ax == "x" else 1   # the series' direction: 1 vertical (the floor in y), 2 horizontal (in x)
    T = _common_taps(alt)
    r = []
    for i in range(len(alt.seeds)):
        m = alt.values[f"msd_{ax}"][i, max(0, T - 10):T]
        d = alt.values["direction"][i, max(0, T - 10):T]
        ok = np.isfinite(m)
        on, off = m[ok & (d == along)], m[ok & (d != along)]
        r.append(on.mean() / off.mean() if on.size and off.size and off.mean() > 0 else np.nan)
    mean, ci, n = _ci(np.array(r))
    taps = "horizontal" if ax == "x" else "vertical"
    return Row(f"MSD_{ax} per tap of the alternating ensemble: at its {taps} taps ÷ at the others, minus 1 "
               "(Fig. 5.3: \"larger jumps and smaller jumps\")", "> 0", _pm(mean - 1, ci, 2), str(n),
               _last10(alt), verdict_sign(mean - 1, ci, claim=">", taps=T, taps_needed=MSD_TAPS_NEEDED))


def _msd_mean(c, j, end=None):
    """mean, CI of component j (0..2 = x, y, z; 3 = total) of the MSD per tap over the realizations
    (the taps as for :func:`_msd_last`)."""
    m = _msd_last(c, end=end)
    v = np.sqrt(np.sum(m * m, axis=1)) if j == 3 else m[:, j]
    mean, ci, _ = _ci(v)
    return mean, ci


def _ratio(a, b):
    """a/b of two (mean, ci) with the CI propagated to first order."""
    (ma, ca), (mb, cb) = a, b
    r = ma / mb
    return r, abs(r) * math.sqrt((ca / ma) ** 2 + (cb / mb) ** 2)


def _row_msd_ratio(what: str, a, b) -> Row:
    """The ratio of two MSD components, both over the same taps (the last 10 that every realization
    of both cases has reached); ``a``, ``b``: (case, its THESIS["msd"] key, component 0..3 = x, y, z, total)."""
    (ca, ka, ja), (cb, kb, jb) = a, b
    ta, tb = THESIS["msd"][ka][ja], THESIS["msd"][kb][jb]
    end = _common_taps(ca, cb)
    r, ci = _ratio(_msd_mean(ca, ja, end), _msd_mean(cb, jb, end))
    return Row(what, f"{ta / tb:.2f} ({ta:.2f} / {tb:.2f})", _pm(r, ci, 2), f"{len(ca.seeds)} + {len(cb.seeds)}",
               _last10(ca, cb, table="4.1" if "Table 4.1" in what else "5.1"),
               verdict_value(round(ta / tb, 2), r, ci, tol=0.005, resolution=RATIO_RESOLUTION,
                             taps=end, taps_needed=MSD_TAPS_NEEDED))


#: the first tap of each realization from which its MSD per tap is fitted against its nu: the first taps
#: after the pour are a transient (the first tap moves the bed about 1 x 10^-7 d more than taps 2-5 in every
#: realization of Chapter 4, docs/reproduce/README.md), and a fit that includes taps 2-10 takes its tight
#: CI from them; from tap 11 on a fit sees the tapped bed only
MSD_FIT_FIRST = 11


def msd_against_nu(c, j: int, nu: float, first: int = MSD_FIT_FIRST):
    """Per realization of ``c``, a straight line fitted to its MSD per tap (component ``j``: 0..2 = x,
    y, z; x 1e7 / d) against its nu before each tap, over its taps ``first``..n: (slopes per unit nu,
    MSD at ``nu``, (lowest, highest) nu the fits saw). A realization with fewer than 3 such taps gives NaN;
    a branch's first tap has no nu before it here and is left out."""
    d = c.diameter
    slopes, at, lo, hi = [], [], np.inf, -np.inf
    for r in range(len(c.seeds)):
        n = int(c.n_taps[r])
        y = c.values[f"msd_{'xyz'[j]}"][r, first - 1:n] / d * MSD_SCALE
        start = np.nan if c.source else c.pour["solids_fraction"][r]  # a branch's is its source's: left out
        before = np.concatenate([[start], c.values["solids_fraction"][r, :max(0, n - 1)]])[first - 1:n]
        ok = np.isfinite(before) & np.isfinite(y)
        y, before = y[ok], before[ok]
        if y.size < 3:
            slopes.append(np.nan)
            at.append(np.nan)
            continue
        b, a = np.polyfit(before, y, 1)
        slopes.append(b)
        at.append(a + b * nu)
        lo, hi = min(lo, before.min()), max(hi, before.max())
    return np.array(slopes), np.array(at), (lo, hi)


def _row_msd_ratio_at_nu(what: str, a, b, nu: float = RCP) -> Row:
    """The ratio of two cases' MSD components at the same nu (:func:`msd_against_nu`), where
    :func:`_row_msd_ratio` compares them at the same taps: the thesis's tables average late taps of
    long runs, when its periodic and solid-walled beds have both reached random close packing (section
    4.2), while a short ensemble's solid-walled bed is still looser at the same tap."""
    (ca, ka, ja), (cb, kb, jb) = a, b
    ta, tb = THESIS["msd"][ka][ja], THESIS["msd"][kb][jb]
    fits = [msd_against_nu(ca, ja, nu), msd_against_nu(cb, jb, nu)]
    (ma, cia, _), (mb, cib, _) = _ci(fits[0][1]), _ci(fits[1][1])
    r, ci = _ratio((ma, cia), (mb, cib))
    out = [f"{c.walls} from ν ≤ {f[2][1]:.3f}" for c, f in zip((ca, cb), fits) if f[2][1] < nu]
    value = (f"{_pm(r, ci, 2)} ({_pm(ma, cia, 2)} / {_pm(mb, cib, 2)} at ν = {nu:g}"
             + (f"; extrapolated: {', '.join(out)}" if out else "") + ")")
    verdict = verdict_value(round(ta / tb, 2), r, ci, tol=0.005, resolution=RATIO_RESOLUTION,
                            taps=_common_taps(ca, cb), taps_needed=MSD_TAPS_NEEDED)
    if out:  # no verdict on an extrapolation, and that is the reason given, however wide the CI
        verdict = (NOT_RESOLVED, f"ν = {nu:g} lies beyond the ν the {' and '.join(c.walls for c, f in zip((ca, cb), fits) if f[2][1] < nu)} "
                                 f"walls reached: an extrapolation")
    n = np.concatenate([ca.n_taps, cb.n_taps]).astype(int)
    taps = (f"{MSD_FIT_FIRST}–{n.min()} of each" if n.size and n.min() == n.max() else
            f"{MSD_FIT_FIRST} to each one's last ({n.min() if n.size else 0}–{n.max() if n.size else 0})")
    return Row(what, f"{ta / tb:.2f} ({ta:.2f} / {tb:.2f})", value, f"{len(ca.seeds)} + {len(cb.seeds)}",
               f"{taps}, fitted against ν before the tap", verdict)


#: matched nu: the window of nu before a tap over which a case's MSD per tap is averaged, and the least
#: taps a realization must have in it (the thesis's tables average 10)
MATCHED_NU_HALF_WIDTH = 0.002
MATCHED_NU_TAPS = 10

#: ``--to-state``: the campaign's rule fixed before its runs (docs/reproduce/README.md, "The campaign
#: to the thesis's state"): a realization has reached the thesis's state once it holds the taps the
#: matched-nu rows average (MATCHED_NU_TAPS taps from MSD_FIT_FIRST on begun at RCP +- the window);
#: --taps is then the bound (300 in the campaign)
STATE_RULE = StopRule(level=RCP, half_width=MATCHED_NU_HALF_WIDTH, taps=MATCHED_NU_TAPS, first=MSD_FIT_FIRST)


def msd_at_nu(c, j: int, nu: float = RCP, half_width: float = MATCHED_NU_HALF_WIDTH,
              least: int = MATCHED_NU_TAPS, first: int = MSD_FIT_FIRST) -> tuple[np.ndarray, np.ndarray]:
    """Per realization of ``c``, the mean MSD per tap (component ``j``: 0..2 = x, y, z, 3 = total;
    x 1e7 / d) over its taps from ``first`` on whose nu before the tap lies within ``nu ± half_width``:
    (means, taps counted). A realization with fewer than ``least`` such taps gives NaN: the case is
    compared at the state the thesis's tables average, not at the same tap, and never beyond it."""
    d = c.diameter
    means, counts = [], []
    for r in range(len(c.seeds)):
        n = int(c.n_taps[r])
        start = np.nan if c.source else c.pour["solids_fraction"][r]
        before = np.concatenate([[start], c.values["solids_fraction"][r, :max(0, n - 1)]])
        comps = [c.values[f"msd_{ax}"][r, :n] / d * MSD_SCALE for ax in "xyz"]
        y = np.sqrt(sum(v * v for v in comps)) if j == 3 else comps[j]
        ok = np.isfinite(before) & np.isfinite(y) & (np.abs(before - nu) <= half_width)
        ok[:first - 1] = False
        counts.append(int(ok.sum()))
        means.append(float(np.mean(y[ok])) if ok.sum() >= least else np.nan)
    return np.array(means), np.array(counts)


def _matched(c, j, nu=RCP):
    v, n = msd_at_nu(c, j, nu)
    m, ci, k = _ci(v[np.isfinite(v)]) if np.isfinite(v).any() else (np.nan, np.nan, 0)
    return m, ci, k, n


def _row_msd_at_nu(c, thesis: float, j: int, label: str, nu: float = RCP, dt_scale: float = 1.0) -> Row:
    """The MSD per tap of ``c`` averaged over the taps at matched nu (:func:`msd_at_nu`) against the thesis's."""
    m, ci, k, n = _matched(c, j, nu)
    m, ci = m * dt_scale, ci * dt_scale
    ax = "xyz"[j] if j < 3 else " total"
    what = (f"MSD{'_' if j < 3 else ''}{ax} per tap × 10⁷/d at matched ν = {nu:g} ± {MATCHED_NU_HALF_WIDTH:g}, "
            f"{label}")
    taps = (f"taps with ν before the tap in the window: {', '.join(str(x) for x in n)} "
            f"(at least {MATCHED_NU_TAPS} each)")
    if k < 2:
        verdict = (NOT_RESOLVED, f"{k} of {len(n)} realizations have {MATCHED_NU_TAPS} taps at ν = {nu:g}: "
                                 "the case has not reached the thesis's state")
    else:
        verdict = verdict_value(thesis, m, ci, tol=0.005, resolution=MSD_RELATIVE_RESOLUTION * thesis)
    return Row(what, f"{thesis:.2f}", _pm(m, ci, 2), f"{k} of {len(n)}", taps, verdict)


def _row_msd_ratio_matched(what: str, a, b, nu: float = RCP) -> Row:
    """The ratio of two cases' MSD components, each averaged over its taps at matched nu."""
    (ca, ka, ja), (cb, kb, jb) = a, b
    ta, tb = THESIS["msd"][ka][ja], THESIS["msd"][kb][jb]
    (ma, cia, na, _), (mb, cib, nb, _) = _matched(ca, ja, nu), _matched(cb, jb, nu)
    if min(na, nb) < 2:
        return Row(what, f"{ta / tb:.2f} ({ta:.2f} / {tb:.2f})", "n/a", f"{na} + {nb} at ν = {nu:g}",
                   f"at matched ν = {nu:g} ± {MATCHED_NU_HALF_WIDTH:g}",
                   (NOT_RESOLVED, f"a case has fewer than 2 realizations with {MATCHED_NU_TAPS} taps at ν = {nu:g}"))
    r, ci = _ratio((ma, cia), (mb, cib))
    return Row(what, f"{ta / tb:.2f} ({ta:.2f} / {tb:.2f})", f"{_pm(r, ci, 2)} ({_pm(ma, cia, 2)} / {_pm(mb, cib, 2)})",
               f"{na} + {nb}", f"at matched ν = {nu:g} ± {MATCHED_NU_HALF_WIDTH:g}",
               verdict_value(round(ta / tb, 2), r, ci, tol=0.005, resolution=RATIO_RESOLUTION))


def _passage(c, level: float, offset: int = 0):
    """(tap, earliest, latest) at which the ensemble mean (its CI band's top, its bottom) first reaches ``level``."""
    m, ci = c.mean["solids_fraction"], c.ci95["solids_fraction"]
    ci = np.where(np.isfinite(ci), ci, np.inf)
    return tuple(None if t is None else t + offset for t in
                 (_first_tap(m, level), _first_tap(m + ci, level), _first_tap(m - ci, level)))


def _row_taps_ratio(per, alt) -> Row:
    """Thesis §6.3: the alternating ensemble takes 4 times the taps of the periodic one to reach 0.636."""
    tp, tp_lo, tp_hi = _passage(per, RCP)
    ta, ta_lo, ta_hi = _passage(alt, RCP)
    Tp, Ta = len(per.taps), len(alt.taps)
    inf = math.inf
    lo = (ta_lo or Ta + 1) / (tp_hi or inf) if tp_lo else 0.0
    hi = (ta_hi or inf) / tp_lo if tp_lo else inf
    value = ("periodic " + (f"tap {tp} ({tp_lo}–{tp_hi or f'>{Tp}'})" if tp else f"not within {Tp} taps")
             + ", alternating " + (f"tap {ta} ({ta_lo}–{ta_hi or f'>{Ta}'})" if ta else f"not within {Ta} taps")
             + (f": ratio {ta / tp:.2f}" if ta and tp else "") + f", band [{lo:.2g}, {hi:.2g}]")
    t = THESIS["alternating_over_periodic"]
    return Row("taps to reach ν = 0.636, alternating (Ch. 5) ÷ periodic vertical (Ch. 4)",
               f"about {t:g} (200 ÷ 50, §6.3)", value, f"{len(alt.seeds)} + {len(per.seeds)}",
               f"{Ta} and {Tp}", verdict_interval(t, lo, hi, tol=1.0, resolution=1.0))


# ====================================================================== figures


def _plt():
    import matplotlib

    if not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _offset(ens, c):
    return c.source_tap if c.source else 0


def figure_nu(ens, names, path, title):
    """nu against tap: one panel per case with every realization and the mean with its 95 % CI,
    and a last panel with the means of all cases."""
    plt = _plt()
    n = len(names)
    fig, axes = plt.subplots(1, n + 1, figsize=(3.6 * (n + 1), 3.4), sharey=True, squeeze=False)
    axes = axes[0]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ranges = []
    for k, name in enumerate(names):
        c = ens[name]
        if not len(c.seeds):
            axes[k].text(0.5, 0.5, "no runs yet", ha="center", va="center", transform=axes[k].transAxes)
            axes[k].set_title(f"{name}\n0 realizations", fontsize=8)
            continue
        off = _offset(ens, c)
        taps = np.concatenate([[0], c.taps]) + off
        start = _start_nu(ens, c)
        vals = np.column_stack([start, c.values["solids_fraction"]])
        ranges += [np.nanmin(vals), np.nanmax(vals)]
        ax = axes[k]
        for r in range(vals.shape[0]):
            ax.plot(taps, vals[r], color=colors[k % len(colors)], alpha=0.35, linewidth=0.8)
        mean = np.concatenate([[np.mean(start)], c.mean["solids_fraction"]])
        ci = np.concatenate([[_ci(start)[1]], c.ci95["solids_fraction"]])
        for a in (ax, axes[-1]):
            a.plot(taps, mean, color=colors[k % len(colors)], linewidth=1.8, label=f"{name} mean")
            a.fill_between(taps, mean - ci, mean + ci, color=colors[k % len(colors)], alpha=0.2, linewidth=0)
        ax.set_title(f"{name}\n{len(c.seeds)} realizations", fontsize=8)
        ax.set_xlabel("tap number")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel(r"bulk solids fraction $\nu$")
    lo, hi = np.nanmin(ranges), np.nanmax(ranges)   # the realizations decide the scale, not the CI bands
    axes[0].set_ylim(lo - 0.15 * (hi - lo) - 1e-3, hi + 0.15 * (hi - lo) + 1e-3)
    axes[-1].set_title("ensemble means, 95 % CI (Student t)", fontsize=8)
    axes[-1].set_xlabel("tap number")
    axes[-1].grid(True, alpha=0.3)
    axes[-1].legend(fontsize=6, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_msd(ens, names, path, title):
    """Ensemble mean thesis MSD per tap (x, y, z) x 1e7 / d against tap, one panel per direction."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), squeeze=False)
    axes = axes[0]
    for k, ax_name in enumerate("xyz"):
        ax = axes[k]
        for name in names:
            c = ens[name]
            d = c.diameter
            m = c.mean[f"msd_{ax_name}"] / d * MSD_SCALE
            ci = c.ci95[f"msd_{ax_name}"] / d * MSD_SCALE
            x = c.taps + _offset(ens, c)
            ax.plot(x, m, linewidth=1, label=name)
            ax.fill_between(x, m - ci, m + ci, alpha=0.2, linewidth=0)
        ax.set_title(f"MSD$_{ax_name}$ per tap", fontsize=9)
        ax.set_xlabel("tap number")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel(r"MSD per tap $\times 10^7 / d$")
    axes[-1].legend(fontsize=6)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_nu_gamma(sweep, path, title):
    """nu after the taps every realization reached against Gamma: each realization and the mean ± 95 % CI."""
    plt = _plt()
    N = min(int(np.min(c.n_taps)) for _, c in sweep)
    fig, ax = plt.subplots(figsize=(4.8, 3.6))
    g = np.array([gg for gg, _ in sweep])
    stats = [_ci(c.values["solids_fraction"][:, N - 1]) for _, c in sweep]
    for gg, c in sweep:
        v = c.values["solids_fraction"][:, N - 1]
        ax.plot(np.full(v.shape, gg), v, "o", color="0.6", markersize=3)
    ax.errorbar(g, [s[0] for s in stats], yerr=[s[1] if np.isfinite(s[1]) else 0 for s in stats], fmt="s-",
                capsize=3, label=f"mean after {N} taps, 95 % CI")
    ax.set_xlabel(r"tap intensity $\Gamma$")
    ax.set_ylabel(rf"bulk solids fraction $\nu$ after {N} taps")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("\n".join(textwrap.wrap(title, 60)), fontsize=9)  # the chapter's title is wider than the axes
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ====================================================================== the rows of each chapter


def _rows_chapter4(ens, names, others, dt_scale: float = 1.0) -> list[Row]:
    per, sol, mov = (ens[n] for n in names)
    rows = [_rows_nu0(per, "periodic"), _rows_nu0(sol, "solid"),
            _row_nu_at(per, 50, THESIS["nu_periodic_50"], "ν after 50 taps, periodic walls (§6.3)"),
            _row_slower(per, sol, "rise to RCP, periodic − solid walls: fraction of the way from ν₀ to 0.636",
                        "> 0 (§4.2, §6.3)"),
            _row_slower(sol, mov, "rise to RCP, solid − solid-moving walls: the same",
                        "> 0 (§4.2; §6.3 finds the effect small)")]
    t = THESIS["msd"]
    for c, key, label in ((per, "periodic_vertical", "periodic"), (sol, "solid_vertical", "solid"),
                          (mov, "solid-moving_vertical", "solid-moving")):
        rows += _msd_rows(c, t[key], f"{label} walls (Table 4.1)", dt_scale)
    for c, label in ((per, "periodic"), (sol, "solid"), (mov, "solid-moving")):
        rows.append(_row_vertical_over_lateral(c, f"{label} walls"))
    rows.append(_row_msd_ratio("MSD_y periodic ÷ solid walls (Table 4.1)", (per, "periodic_vertical", 1),
                               (sol, "solid_vertical", 1)))
    rows.append(_row_msd_ratio("MSD_y periodic ÷ solid-moving walls (Table 4.1)", (per, "periodic_vertical", 1),
                               (mov, "solid-moving_vertical", 1)))
    rows.append(_row_msd_ratio_at_nu(f"MSD_y periodic ÷ solid walls at equal ν = {RCP} (Table 4.1's late taps)",
                                     (per, "periodic_vertical", 1), (sol, "solid_vertical", 1)))
    rows.append(_row_msd_ratio_at_nu(f"MSD_y periodic ÷ solid-moving walls at equal ν = {RCP}",
                                     (per, "periodic_vertical", 1), (mov, "solid-moving_vertical", 1)))
    # the thesis's state: each case over its own taps at nu = 0.636, where Table 4.1's late taps are
    for c, key, label in ((per, "periodic_vertical", "periodic"), (sol, "solid_vertical", "solid"),
                          (mov, "solid-moving_vertical", "solid-moving")):
        rows.append(_row_msd_at_nu(c, t[key][1], 1, f"{label} walls (Table 4.1)", dt_scale=dt_scale))
    rows.append(_row_msd_ratio_matched(f"MSD_y periodic ÷ solid walls at matched ν = {RCP} (Table 4.1)",
                                       (per, "periodic_vertical", 1), (sol, "solid_vertical", 1)))
    rows.append(_row_msd_ratio_matched(f"MSD_y periodic ÷ solid-moving walls at matched ν = {RCP} (Table 4.1)",
                                       (per, "periodic_vertical", 1), (mov, "solid-moving_vertical", 1)))
    return rows


def _rows_chapter5(ens, names, others, dt_scale: float = 1.0) -> list[Row]:
    ver, hor, alt = (ens[n] for n in names)
    t = THESIS["msd"]
    rows = [_rows_nu0(ver, "solid"),
            _row_slower(ver, hor, "densification, vertical − horizontal taps: fraction of the way from ν₀ to 0.636",
                        "> 0 (§6.3)")]
    T = _common_taps(ver, alt)
    k = min(50, T)
    m, ci = _diff(_progress(alt, k), _progress(ver, k), _same_pours(alt, ver)) if k else (np.nan, np.nan)
    rows.append(Row("densification, alternating − vertical taps: the same", "≥ 0, \"as fast or faster\" (§6.3)",
                    _pm(m, ci, 2), f"{len(alt.seeds)} + {len(ver.seeds)}", f"at tap {k}",
                    verdict_sign(m, ci, claim=">=", resolution=RISE_RESOLUTION, taps=T, taps_needed=10)))
    rows.append(_row_alternating_higher(alt, ver))
    rows += _rows_alternating_crossing(alt, ver)
    for c, key, label in ((ver, "solid_vertical_ch5", "vertical"), (hor, "solid_horizontal", "horizontal"),
                          (alt, "solid_alternating", "alternating")):
        rows += _msd_rows(c, t[key], f"{label} taps (Table 5.1)", dt_scale)
    rows += [_row_alternating_jumps(alt, ax) for ax in "xy"]
    rows.append(_row_msd_ratio("MSD_x of horizontal taps ÷ MSD_y of vertical taps (§5.2, Table 5.1)",
                               (hor, "solid_horizontal", 0), (ver, "solid_vertical_ch5", 1)))
    r, rci = _ratio(_msd_mean(alt, 3, T), _msd_mean(ver, 3, T))  # T: the taps both reached
    less = THESIS["alternating_total_less"]
    rows.append(Row("total MSD of alternating taps below vertical ones, 1 − alternating ÷ vertical (§5.2)",
                    f"{100 * less:.0f} % (12.18 vs 19.74)", _pm(100 * (1 - r), 100 * rci, 1) + " %",
                    f"{len(alt.seeds)} + {len(ver.seeds)}", _last10(alt, ver),
                    verdict_value(less, 1 - r, rci, tol=0.005, resolution=PERCENT_RESOLUTION,
                                  taps=T, taps_needed=MSD_TAPS_NEEDED)))
    for c, key, label in ((ver, "solid_vertical_ch5", "vertical"), (hor, "solid_horizontal", "horizontal"),
                          (alt, "solid_alternating", "alternating")):
        rows.append(_row_msd_at_nu(c, t[key][3], 3, f"{label} taps (Table 5.1)", dt_scale=dt_scale))
    per = others.get("chapter4", ens)
    if "periodic_vertical_G3" in per.cases:
        rows.append(_row_taps_ratio(per["periodic_vertical_G3"], alt))
    else:
        rows.append(Row("taps to reach ν = 0.636, alternating ÷ periodic vertical (Ch. 4)", "about 4 (§6.3)", "n/a",
                        "", "", (NOT_RESOLVED, "no Chapter 4 periodic ensemble beside this one")))
    return rows


def _row_alternating_higher(alt, ver) -> Row:
    """§5.2, Fig. 5.2: the alternating ensemble's ν is "slightly higher" than the vertical one's, a
    claim that ν alternating − vertical is > 0 (:func:`verdict_sign`). Its statistic: each pour's
    difference averaged over taps 11 (:data:`MSD_FIT_FIRST`: the taps before are the transient after
    the pour) to the last both reached, paired by pour; a time average converges faster than one
    tap's difference. Not the "as fast or faster" row: a rise that is the same to the resolution is
    not "higher"."""
    T = _common_taps(alt, ver)
    n = f"{len(alt.seeds)} + {len(ver.seeds)}"
    if T < MSD_FIT_FIRST:
        m, ci = np.nan, np.nan
    else:
        span = slice(MSD_FIT_FIRST - 1, T)
        m, ci = _diff(np.mean(alt.values["solids_fraction"][:, span], axis=1),
                      np.mean(ver.values["solids_fraction"][:, span], axis=1), _same_pours(alt, ver))
    return Row("ν, alternating − vertical taps, averaged over taps 11 to the last both reached", "> 0 (§5.2, Fig. "
               "5.2: \"slightly higher\")", _pm(m, ci, 4), n, f"taps {MSD_FIT_FIRST}–{T}",
               verdict_sign(m, ci, claim=">", taps=T, taps_needed=MSD_FIT_FIRST))


def _rows_alternating_crossing(alt, ver) -> list[Row]:
    """§5.2, Fig. 5.2: the vertical and the alternating ensembles "have the same solids fraction …
    around tap number 60, but then the solids fraction of the two ensembles diverges again". Two
    rows, by :func:`verdict_same` at the ν resolution, paired by pour: ν alternating − vertical
    after tap 60 *the same*; and after the last tap both reached, *apart*: that one needs taps
    after 60 to agree, and the thesis's 200 (§6.3) before it can say they stayed together."""
    T = _common_taps(alt, ver)
    paired = _same_pours(alt, ver)
    need = THESIS["alternating_taps_to_0636"]  # the taps the thesis ran its Chapter 5 ensembles to (§6.3)

    def at(k):
        if not k:
            return np.nan, np.nan
        return _diff(alt.values["solids_fraction"][:, k - 1], ver.values["solids_fraction"][:, k - 1], paired)

    n = f"{len(alt.seeds)} + {len(ver.seeds)}"
    m, ci = at(min(60, T))
    rows = [Row("ν, alternating − vertical taps, after tap 60: the same", "0 ± resolution (§5.2, Fig. 5.2: \"the "
                "same solids fraction … around tap number 60\")", _pm(m, ci, 4), n, f"at tap {min(60, T)}",
                verdict_same(m, ci, resolution=NU_RESOLUTION, taps=T, taps_needed=60))]
    m, ci = at(T) if T > 60 else (np.nan, np.nan)
    if T <= 60:
        verdict = (NOT_RESOLVED, f"{T} taps: none after tap 60 yet")
    else:
        verdict = verdict_same(m, ci, resolution=NU_RESOLUTION, claim="apart")
        if verdict[0] == DISAGREES and T < need:
            verdict = (NOT_RESOLVED, f"still together at tap {T}, of the {need} taps it needs to say they stay so")
    rows.append(Row("ν, alternating − vertical taps, after the last tap both reached: apart", "beyond ± resolution "
                    "(§5.2, Fig. 5.2: \"then … diverges again\")", _pm(m, ci, 4), n, f"at tap {T}", verdict))
    return rows


def _rows_chapter3(ens, names, others, dt_scale: float = 1.0) -> list[Row]:
    base, lo, hi = (ens[n] for n in names[:3])
    rows = [_rows_nu0(base, "periodic"),
            _row_nu_at(base, 50, THESIS["nu_periodic_50"], "ν after 50 taps at Γ = 3 (§6.3, the same periodic "
                                                             "ensemble as Chapter 4's)")]
    T = _common_taps(lo, hi)
    if T:
        a = hi.values["solids_fraction"][:, T - 1] - _start_nu(ens, hi)
        b = lo.values["solids_fraction"][:, T - 1] - _start_nu(ens, lo)
        m, ci = _diff(a, b, paired=hi.seeds == lo.seeds)
        value = f"{_pm(m, ci)} (Δν {np.nanmean(a):.4f} at 3.25, {np.nanmean(b):.4f} at 2.75, paired by source)"
    else:
        m = ci = np.nan
        value = "n/a"
    need = THESIS["branch_taps"]
    rows.append(Row("branches: rise of ν at Γ = 3.25 − at Γ = 2.75 from the same Γ = 3 states", "> 0 after "
                    f"{need} taps (§3.2)", value, f"{len(hi.seeds)} + {len(lo.seeds)}", f"{T} of {need}",
                    verdict_sign(m, ci, claim=">", taps=T, taps_needed=need)))
    rows.append(_row_branches_averaged(ens, lo, hi, T))
    rows.append(_row_branches_averaged(ens, lo, hi, T, "bulk_movement"))
    rows.append(_row_branches_ordered(last_ordered_fraction(hi), last_ordered_fraction(lo)))
    sweep = _sweep(ens, names)
    if len(sweep) > 1:
        upper = [(g, c) for g, c in sweep if g >= base.gamma]   # a peak above Γ = 3 needs no lower Γ
        N = _peak_taps(upper)
        if any(g == base.gamma for g, _ in upper) and any(g > base.gamma for g, _ in upper) and N:
            kind, why, value = verdict_peak(upper, base.gamma, N)
            need = THESIS["fig31_taps"]
            short = _short(N, need)
            rows.append(Row("ν(Γ) after N taps peaks above Γ = 3: an interior maximum at some Γ > 3",
                            f"peak above Γ = 3 after {need} taps (§3.1, Fig. 3.1)", value,
                            " + ".join(str(int(np.sum(c.n_taps >= N))) for _, c in upper), f"N = {N} of {need}",
                            short if short else (kind, why)))
    rows.append(_row_fig31(others.get("fig31"), base.gamma))
    planned = [ens[n] for n in names if not ens[n].source and ens[n].gamma is not None]
    if len({c.gamma for c in planned}) > 1 and len(sweep) < 2:  # the sweep is asked for, not run yet
        idle = sorted(c.gamma for c in planned if not len(c.seeds))
        rows.append(Row("ν(Γ) after N taps peaks above Γ = 3 (Fig. 3.1)", f"> 0 after {THESIS['fig31_taps']} taps "
                        "(§3.1, Fig. 3.1)", "n/a", " + ".join(str(len(c.seeds)) for c in planned), "0",
                        (NOT_RESOLVED, "no runs yet at Γ = " + ", ".join(f"{g:g}" for g in idle))))
    return rows


#: the Fig. 3.1 row of the ensemble at tapdem's protocol (tapdem.studies.fig31); the census's claims
#: of Fig. 3.1 name it by this start
FIG31_ROW = "ν(Γ) after 650 taps at tapdem's protocol (p = 20, relaxation until bulk rest) peaks above Γ = 3"


def _row_fig31(ens, base_gamma: float) -> Row:
    """Fig. 3.1's claim, the peak of ν(Γ) after 650 taps above Γ = 3, on the ensemble of
    :mod:`tapdem.studies.fig31` (``tapdem reproduce fig31``: Γ = 3, 4 and 5 at tapdem's protocol),
    by the rule of the 60-tap sweep's row (:func:`verdict_peak`), and only at N = 650: before, it is
    *not resolved* with the taps it has."""
    need = THESIS["fig31_taps"]
    quantity = f"{FIG31_ROW}: an interior maximum at some Γ > 3 (`tapdem reproduce fig31`)"
    thesis = f"peak above Γ = 3 after {need} taps (§3.1, Fig. 3.1)"
    sweep = _sweep(ens, list(ens.cases)) if ens is not None else []
    N = _peak_taps(sweep) if sweep else 0
    if not any(g == base_gamma for g, _ in sweep) or not any(g > base_gamma for g, _ in sweep) or not N:
        from .fig31 import GAMMAS, SCALE

        plan = f"Γ = {', '.join(f'{g:g}' for g in GAMMAS)}, {SCALE.realizations} realizations × {SCALE.taps} taps"
        return Row(quantity, thesis, "n/a", "0", "0", (NOT_RESOLVED, f"no runs yet: tapdem reproduce fig31 runs {plan}"))
    kind, why, value = verdict_peak(sweep, base_gamma, N)
    short = _short(N, need)
    return Row(quantity, thesis, value, " + ".join(str(int(np.sum(c.n_taps >= N))) for _, c in sweep),
               f"N = {N} of {need}", short if short else (kind, why))


def _row_branches_averaged(ens, lo, hi, T: int, what: str = "solids_fraction") -> Row:
    """A branch claim of section 3.2 by a statistic that converges faster than the state after 6000
    taps: per source realization, the mean over the branch's taps of ``what`` at the higher Gamma
    minus at the lower one (paired: both branches start from the same Gamma = 3 state; taps where
    either is NaN, as the bulk movement's first window after the branch point, are left out), then
    its CI over the realizations. ``solids_fraction``: which branch is denser over the taps run (the
    thesis: the 3.25 ensemble "has risen much higher"); ``bulk_movement``: which moves more (the
    thesis: "more bulk movement"). The row states what the direct test costs."""
    from .census import direct_taps, load_claims

    need = THESIS["branch_taps"]
    # the census's direct test of the branch claim: the Γ = 3 base once, then two branches of 25 × 6000
    direct = direct_taps(next(c for c in load_claims() if c["id"] == "3.2-k")["needs"])
    cost = f"direct test: {direct:,} thesis taps, {direct * FULL_TAP_SECONDS / 3600:,.0f} core-hours"
    label, claim, digits = {
        "solids_fraction": ("ν", '"risen much higher"', 4),
        "bulk_movement": ("bulk movement (Eq. 3.1) [m]", '"more bulk movement"', 6)}[what]
    common = [s for s in hi.seeds if s in lo.seeds]
    d = np.zeros(0)
    if T and len(common) >= 2 and what in hi.values:
        ih, il = [hi.seeds.index(s) for s in common], [lo.seeds.index(s) for s in common]
        import warnings

        with warnings.catch_warnings():  # a realization with no tap where both are finite gives NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            d = np.nanmean(hi.values[what][ih, :T] - lo.values[what][il, :T], axis=1)
    if np.isfinite(d).sum() >= 2:
        m, ci, _ = _ci(d)
        value = (f"{_pm(m, ci, digits)} (per source realization: " + ", ".join(f"{x:+.{digits}f}" for x in d)
                 + f"; {cost})")
        verdict = verdict_sign(m, ci, claim=">")
    else:
        value, verdict = f"n/a ({cost})", (NOT_RESOLVED, "fewer than 2 realizations with both branches")
    return Row(f"branches, averaged over their taps: {label} at Γ = 3.25 − at Γ = 2.75, paired by source (a "
               "statistic that converges faster than the state after 6000 taps)", f"> 0 (§3.2: {claim})",
               value, f"{len(common)} pairs", f"1–{T} of each", verdict)


def last_ordered_fraction(case) -> dict[int, tuple[int, float]]:
    """seed -> (tap, ordered fraction) of each realization of ``case`` at its run file's last
    checkpoint: the fraction of all its spheres whose surroundings are crystal-like by
    :class:`tapdem.analysis.order.BondOrder` with its defaults (q6 bonds, thesis §6.3's ordered
    regions). Realizations without a run file or a checkpoint are left out."""
    from ..analysis.order import BondOrder, periodic_axes
    from ..errors import TapdemError
    from ..runfile import open_run

    out = {}
    for seed, path in zip(getattr(case, "seeds", ()), getattr(case, "runs", ())):
        path = os.path.splitext(path)[0] + ".h5"   # a kept run's series file (.tsv) sits beside its .h5
        if not os.path.isfile(path):
            continue
        try:
            with open_run(path) as r:
                ck = r.checkpoint()
                scene = r.scene
        except TapdemError:
            continue
        if ck is None:
            continue
        tap, arrays, _ = ck
        bo = BondOrder().compute(np.asarray(arrays["core/positions"]).T, np.asarray(arrays["core/radii"]), scene.box,
                                 periodic=periodic_axes(scene.lateral_walls))
        out[int(seed)] = (int(tap), bo.fraction())
    return out


def _row_branches_ordered(hi: dict, lo: dict) -> Row:
    """The claim that more Gamma = 3.25 systems settle to an ordered close packed state (section
    3.2), by a statistic that converges faster than a count of ordered systems after 6000 taps: per
    source realization, the ordered fraction (:func:`last_ordered_fraction`) of the 3.25 branch minus
    the 2.75 branch's at the same tap (pairs at different taps are left out), then its CI over the
    pairs. ``hi``, ``lo``: seed -> (tap, fraction)."""
    need = THESIS["branch_taps"]
    common = sorted(s for s in hi if s in lo and hi[s][0] == lo[s][0])
    d = np.array([hi[s][1] - lo[s][1] for s in common])
    taps = sorted({hi[s][0] for s in common})
    if d.size >= 2:
        m, ci, _ = _ci(d)
        value = (f"{_pm(m, ci)} (per source realization: " + ", ".join(f"{x:+.4f}" for x in d)
                 + "; at 3.25: " + ", ".join(f"{hi[s][1]:.4f}" for s in common)
                 + "; at 2.75: " + ", ".join(f"{lo[s][1]:.4f}" for s in common) + ")")
        verdict = verdict_sign(m, ci, claim=">")
    else:
        value, verdict = "n/a", (NOT_RESOLVED, "fewer than 2 realizations with both branches at one tap")
    return Row("branches, at their last tap: ordered fraction (bond order) at Γ = 3.25 − at Γ = 2.75, paired by "
               "source (a statistic that converges faster than the count of ordered systems after 6000 taps)",
               '> 0 (§3.2: "more Γ = 3.25 systems settling to a ordered close packed state")', value,
               f"{len(common)} pairs", f"{'/'.join(map(str, taps)) or 0} of {need}", verdict)


def verdict_peak(sweep, base_gamma: float, N: int) -> tuple[str, str, str]:
    """(verdict, reason, value) of the claim that nu after ``N`` taps, against Gamma, peaks above
    ``base_gamma`` (Fig. 3.1): an *interior* maximum, not a rise that goes on at the highest Gamma swept.

    ``sweep``: (Gamma, case) by Gamma; the realizations that have not reached tap N are left out
    (NaN). The top is the Gamma > base with the highest mean nu after N taps. *agrees*: nu there is above the base's *and* above that of a higher Gamma, both
    differences with their whole 95 % CI above 0 (paired realization by realization where the cases
    share their pours); *disagrees*: every Gamma above the base is below it (whole CI below 0);
    *not resolved* otherwise, and always when the top is the highest Gamma swept (a rise is not a peak).
    """
    at = {g: c.values["solids_fraction"][:, N - 1] for g, c in sweep}
    case = dict(sweep)
    base = case[base_gamma]

    def diff(g1, g2):
        return _diff_by_pour(case[g1], at[g1], case[g2], at[g2])

    above = [g for g, _ in sweep if g > base_gamma]
    top = max(above, key=lambda g: np.nanmean(at[g]))
    m_up, ci_up = diff(top, base_gamma)
    value = (f"top at Γ = {top:g}: {_pm(m_up, ci_up)} above Γ = {base_gamma:g} (ν after {N} taps: "
             + ", ".join(f"Γ = {g:g}: {np.nanmean(at[g]):.4f}" for g, _ in sweep) + ")")
    if not (np.isfinite(m_up) and np.isfinite(ci_up)):
        return NOT_RESOLVED, "no confidence interval: fewer than 2 realizations", value
    if all((lambda m, ci: m + ci < 0)(*diff(g, base_gamma)) for g in above):
        return DISAGREES, f"every Γ above {base_gamma:g} is below it", value
    higher = [g for g in above if g > top]
    if not higher:
        return NOT_RESOLVED, f"ν is highest at the highest Γ swept ({top:g}): a rise, not yet a peak", value
    m_dn, ci_dn = max((diff(top, g) for g in higher), key=lambda mc: mc[0] - mc[1])
    value += f"; {_pm(m_dn, ci_dn)} above the highest Γ beyond it"
    if m_up - ci_up > 0 and m_dn - ci_dn > 0:
        return AGREES, "", value
    return NOT_RESOLVED, "a CI includes 0", value


def _peak_taps(sweep) -> int:
    """N of the Fig. 3.1 row: the taps that at least two realizations of every Gamma of ``sweep``
    reached (all of them where a Gamma has fewer), so that a campaign that takes two realizations per
    Gamma to 650 taps is judged at 650 while the others stay at the branch point."""
    out = []
    for _, c in sweep:
        n = np.sort(np.asarray(c.n_taps, dtype=int))[::-1]
        out.append(int(n[1]) if n.size >= 2 else int(n[0]) if n.size else 0)
    return min(out) if out else 0


def _sweep(ens, names) -> list[tuple[float, object]]:
    """(Gamma, case) of the constant-Gamma cases without a source, by Gamma: the nu(Gamma) sweep when
    there are two Gammas or more (one case per Gamma), else []."""
    cases = [ens[n] for n in names if not ens[n].source and ens[n].gamma is not None and len(ens[n].seeds)]
    if len({c.gamma for c in cases}) != len(cases) or len(cases) < 2:
        return []
    return sorted(((c.gamma, c) for c in cases), key=lambda gc: gc[0])


def _is_msd_cell(r: Row) -> bool:
    return r.quantity.startswith(("MSD_x per tap", "MSD_y per tap", "MSD_z per tap", "MSD total per tap"))


def _dt_sensitivity(rows, scaled, scene) -> str:
    """The page's line on the time step: how many MSD cells agree under the one rule (Eq. 2.10's dt,
    every cell) and how many would were every cell scaled to the thesis's quoted dt instead."""
    cells = [r for r in rows if _is_msd_cell(r)]
    if not cells:
        return ""
    other = [r for r in scaled if _is_msd_cell(r)]
    count = {k: sum(r.verdict[0] == k for r in cells) for k in (AGREES, DISAGREES, NOT_RESOLVED)}
    count2 = {k: sum(r.verdict[0] == k for r in other) for k in (AGREES, DISAGREES, NOT_RESOLVED)}
    return (f"**The time step, one rule for every cell.** Eq. 2.10 with the thesis's own inputs (Appendix B: "
            f"ntcol = {scene.steps_per_collision}, skn1 = {scene.normal_stiffness:g} N/m, e = {scene.restitution:g}, "
            f"spheres of d = {2 * scene.radius * 100:g} cm and density {scene.density:g} kg/m³) gives "
            f"dt = {scene.dt * 1e6:.4g}e-6 s, tapdem's; §2.8 says it \"works out to be around 6.3 × 10⁻⁶\". The "
            "text does not settle which the runs used, so every MSD cell above is compared at Eq. 2.10's dt, "
            f"none scaled: {count[AGREES]} of the {len(cells)} MSD cells agree, {count[DISAGREES]} disagree, "
            f"{count[NOT_RESOLVED]} are not resolved. Were every cell scaled to 6.3e-6 s instead (the thesis "
            f"MSD is proportional to dt; × {THESIS['dt'] / scene.dt:.4f}), {count2[AGREES]} would agree, "
            f"{count2[DISAGREES]} disagree and {count2[NOT_RESOLVED]} be not resolved. Ratios of MSD do not "
            "depend on dt.")


ROWS = {"chapter3": _rows_chapter3, "chapter4": _rows_chapter4, "chapter5": _rows_chapter5}

#: what the verdicts mean, under every table
VERDICT_RULES = (
    "Verdicts are computed from the numbers, by one rule per kind of claim, the same in every cell "
    "(`tapdem.studies.reproduce.verdict_value`, `verdict_sign`, `verdict_interval`, `verdict_peak`). A value: "
    "**disagrees** when |tapdem − thesis| exceeds u = √(CI² + t²), tapdem's 95 % CI and the thesis's own "
    "95 % half-width t combined as the independent uncertainties they are; **agrees** when it does not and "
    "tapdem's CI is no wider than the quantity's resolution; otherwise, or when the ensemble has fewer taps "
    "than the quantity needs, **not resolved**. The thesis's ± is what the thesis says it is: its \"0.617 ± "
    "0.001\" is a spread over its 5 realizations, so t = t(0.975, 4) × 0.001 / √5 = 0.0012; a value it gives "
    "without ± has t = half its last printed digit. Each resolution is at most half the effect its claims are "
    f"about, so that an effect of that size is resolved: ν ± {NU_RESOLUTION} (the claims tell 0.636 from the "
    f"0.62 of the solid-walled beds at the same taps, and 0.589 from 0.617); MSD per tap ± "
    f"{MSD_RELATIVE_RESOLUTION:.0%} of the thesis's value (the time-step question alone is 6 %); ratios of MSD "
    f"± {RATIO_RESOLUTION} (the disputed periodic / solid gap is 0.1); percentages ± {100 * PERCENT_RESOLUTION:.0f} "
    f"points; the fraction of the way to RCP ± {RISE_RESOLUTION} for an \"as fast or faster\" claim. A claim "
    "that a difference is > 0 agrees when its whole CI is above 0, disagrees when it is below; one that it is "
    "≥ 0 (\"as fast or faster\") disagrees when its whole CI is below 0 and agrees when it is wholly above 0, or "
    "no wider than the resolution and not below it. A peak (Fig. "
    "3.1) agrees only as an interior maximum: above Γ = 3 *and* above a higher Γ, both CIs clear of 0; ν "
    "still rising at the highest Γ swept is not resolved, never a peak. Rises are compared as the fraction "
    f"of the way from each realization's pour to ν = {RCP} (the random close packed level the thesis's "
    "periodic ensemble reaches in 50 taps, §6.3) made by the stated tap; realizations that share their pour "
    "(solid and solid-moving walls, the three Chapter 5 directions, the Chapter 3 branches and the Γ sweep) "
    "are compared realization by realization. Every CI is Student's t over independent realizations (one "
    "value per realization: its mean over the stated taps, or its fit); a ratio's CI is propagated to first "
    "order. The MSD per tap grows as a bed densifies, and a short ensemble's solid-walled bed is looser than "
    "its periodic one at the same tap, where the thesis's tables average late taps at which both have reached "
    "random close packing (§4.2): rows *at equal ν* fit each realization's MSD per tap against its ν before "
    f"the tap, from tap {MSD_FIT_FIRST} (the first taps after the pour are a transient), and compare the cases "
    "at the same ν; where that ν lies beyond what a case reached the row says so and gives no verdict (an "
    "extrapolation is not a measurement). Rows *at matched ν* average each realization's MSD per tap over "
    f"its own taps whose ν before the tap lies within {RCP} ± {MATCHED_NU_HALF_WIDTH} (at least "
    f"{MATCHED_NU_TAPS} of them, from tap {MSD_FIT_FIRST}): the thesis's state, not its tap count; a case "
    "that has not reached it is not resolved. The lateral MSD (x, z) does not grow with ν; where walls that move "
    "with the floor slide along their own plane (solid-moving walls, horizontal taps) it is lower than the "
    "thesis's, and the wall friction makes that difference (docs/reproduce/README.md, \"The lateral MSD and the "
    "friction with moving walls\"). tapdem's alternating taps move the bed as the mean of a vertical and a "
    "horizontal tap, component by component, where the thesis's alternating row is not the mean of its own "
    "vertical and horizontal rows (docs/reproduce/README.md, \"The alternating taps' MSD and the mean of the "
    "two directions\").")


# ====================================================================== the page


def _scale_table(scene: Scene, sc: Scale, bed: str, key: str, ens, names) -> list[str]:
    ch = CHAPTERS[key]
    full = ch.full
    layers = scene.total_particles * (2 * scene.radius) ** 2 / (scene.box[0] * scene.box[2])
    cost = _tap_seconds(ens, names)
    swept = _sweep(ens, names)  # (Gamma, case), the base's Gamma included
    sweep = [g for g, _ in swept if g != ch.gamma]

    def taps(s):
        return f"{s.taps}" + (f", then {s.then_taps} at each new Γ" if s.then_taps is not None else "")

    main_names = [n for n in names if not ens[n].source and ens[n].gamma in (None, ch.gamma)]  # not the sweep
    branches = [ens[n] for n in names if ens[n].source]
    # the cases not run yet are named under the table
    main_names = [n for n in main_names if len(ens[n].seeds)] or main_names
    main = [ens[n] for n in main_names]
    got = Scale(min(len(c.seeds) for c in main), _common_taps(*main),
                _common_taps(*branches) if branches else None)

    # the taps every case has reached, and each realization's own where cases were tapped on
    # beyond them (a stop rule, --to-state; a case continued alone): not a single number
    shown = [n for n in main_names if len(ens[n].n_taps)]
    beyond = any(int(np.max(ens[n].n_taps)) > got.taps for n in shown)
    own = "" if not beyond else " (every realization); each realization's taps: " + "; ".join(
        f"{n} {', '.join(str(int(t)) for t in ens[n].n_taps)}" for n in shown)
    rows = [
        "| | thesis | this page |",
        "| --- | --- | --- |",
        f"| spheres | 3456 (d = 2 cm) | {scene.total_particles} (d = {2 * scene.radius * 100:g} cm) |",
        f"| box (x × z) | 12 d × 12 d | {scene.box[0] / (2 * scene.radius):g} d × {scene.box[2] / (2 * scene.radius):g} d "
        f"(about {layers:.0f} layers of spheres) |",
        f"| realizations per case | {full.realizations} | {got.realizations}"
        + ("" if got.realizations == sc.realizations else f" (of the {sc.realizations} asked for)") + " |",
        f"| taps | {ch.taps_said or taps(full)} | {taps(got)}" + ("" if (got.taps, got.then_taps) == (sc.taps, sc.then_taps)
                                                 else f" (of {taps(sc)} asked for)") + own + " |",
    ]
    if sweep:
        n_got = _common_taps(*(c for _, c in swept))
        r_got = min(len(c.seeds) for g, c in swept if g != ch.gamma)
        rows.append(f"| ν(Γ) after N taps (Fig. 3.1) | Γ from its figure, N = 650, {full.sweep_realizations} "
                    f"realizations | Γ = {', '.join(f'{g:g}' for g in sorted(sweep + [ch.gamma]))}, N = {n_got}"
                    + ("" if n_got == sc.taps else f" (of {sc.taps} asked for)") + f", {r_got} realizations"
                    + ("" if r_got == sc.sweep_realizations else f" (of the {sc.sweep_realizations} asked for)")
                    + f" (Γ = {ch.gamma:g}: the base's {got.realizations}) |")
    rows += [
        f"| Γ, f, relaxation | {ch.gamma:g}, 15 Hz, tpour = 0.52 s | {scene.gamma:g}, {scene.tap_frequency:g} Hz, "
        f"tpour = {scene.relaxation_time:g} s (fixed) |",
        f"| wall time per tap, one process | — | {cost:.1f} s (median of this page's taps, as the run files "
        f"record them) |",
    ]
    return rows


def _tap_seconds(ens, names) -> float:
    w = np.concatenate([ens[n].values["wall_seconds"].ravel() for n in names]) if names else np.zeros(0)
    return float(np.nanmedian(w)) if np.any(np.isfinite(w)) else float("nan")


def _flags(key: str, sc: Scale, bed: str) -> str:
    ch = CHAPTERS[key]
    default = ch.reduced if bed == "small" else ch.thesis
    flag = f" --bed {bed}"
    for name in ("realizations", "taps", "then_taps"):
        if getattr(sc, name) != getattr(default, name):
            flag += f" --{name.replace('_', '-')} {getattr(sc, name)}"
    return flag


def _commands(key: str, sc: Scale, bed: str, source: str, tap_seconds: float) -> list[str]:
    ch = CHAPTERS[key]
    full = ch.full
    flag = _flags(key, sc, bed)
    lines = ["```",
             f"tapdem reproduce {key}{flag}            # runs what is missing, then rewrites this page"]
    if bed == "thesis":
        lines += [f"tapdem reproduce {key}{flag} --keep     # ... and keeps the compact state in "
                  f"{KEPT_DIR}/{key}",
                  f"tapdem reproduce {key} --bed thesis --no-run   # rewrites this page from {source} alone"]
    else:
        lines += [f"tapdem reproduce {key}{flag} --no-run   # only rewrites this page from {source}"]
    lines += ["```", ""]
    if bed == "small":
        return lines
    per_case = full.taps + len(ch.then_gammas) * (full.then_taps or 0)
    taps_full = full.realizations * len(ch.walls) * len(ch.directions) * per_case
    if ch.sweep_gammas:
        taps_full += full.sweep_realizations * len(ch.sweep_gammas) * full.taps
    measured = tap_seconds if np.isfinite(tap_seconds) else FULL_TAP_SECONDS
    cmd = f"tapdem reproduce {key} --bed thesis --realizations {full.realizations} --taps {full.taps}"
    if full.then_taps:
        cmd += f" --then-taps {full.then_taps}"
    lines += [
        "The thesis's own scale, continuing these runs (the seeds and the first taps are the same):",
        "",
        "```",
        cmd + " --scheduler tcp://HOST:8786 --keep",
        "```",
        "",
        f"That is {taps_full:,} taps of the 3456-sphere bed"
        + (f" (the Γ sweep at the thesis's {full.sweep_realizations} realizations included)" if ch.sweep_gammas
           else "")
        + f": {taps_full * FULL_TAP_SECONDS / 86400:,.1f} core-days at the {FULL_TAP_SECONDS} s per tap "
        f"measured on one idle core (docs/performance.md), {taps_full * measured / 86400:,.1f} at the "
        f"{measured:.1f} s per tap that this page's runs recorded (the wall clock of their processes, on a "
        "machine they shared with other work). A cluster job: start a Dask scheduler and "
        "single-threaded workers (`OMP_NUM_THREADS=1 dask worker tcp://HOST:8786 --nthreads 1`), or use "
        "the dask-jobqueue recipe of docs/ensembles.md (SLURMCluster, one single-threaded worker per core). "
        f"The realizations resume from {KEPT_DIR}/{key}, so the cluster continues what is kept here.",
    ]
    if ch.then_gammas:
        lines += ["", "Chapter 3's branches start at the Γ = 3 base's last tap (`--taps`), so `--taps` stays at "
                  "the branch point of the kept runs; longer branches are `--then-taps`."]
    return lines


def _provenance(ens, names, source) -> str:
    """The page's first line: the version, the date, the ensemble and the builds that started its runs.

    A run file records the commit of the build that created it (``provenance["git_commit"]``), not of
    the builds that resumed it, so the line names every creating commit of the page's runs, in the
    order the cases and seeds give them (a kept ensemble grows over sessions and builds)."""
    from .. import build_info
    from ..runfile import open_run

    commits = []
    for n in names:
        for r in ens[n].runs:
            if os.path.exists(r):
                with open_run(r) as f:
                    commit = f.provenance.get("git_commit", "unknown")
                if commit not in commits:
                    commits.append(commit)
    short = [f"`{c[:12]}" + ("-dirty`" if c.endswith("-dirty") else "`") for c in commits or ["unknown"]]
    builds = (f"a build of commit {short[0]}" if len(short) == 1 else
              f"builds of commits {', '.join(short[:-1])} and {short[-1]}")
    import time as _t

    return (f"Generated by `tapdem reproduce` (tapdem {build_info()['version']}) on {_t.strftime('%Y-%m-%d')} from the "
            f"ensemble `{_portable(source)}` (its runs started by {builds}). Every number below is "
            "read from that ensemble; nothing is typed in except the thesis's values.")


def page_rows(key: str, ens, specs, others=None, dt_scale: float = 1.0) -> list[Row]:
    """The rows of a chapter's table, as :func:`write_page` writes them (cases without runs are *not
    resolved*); the census (:mod:`tapdem.studies.census`) reads its verdicts from here."""
    from ..ensemble import EnsembleCase, EnsembleSpec

    specs = [specs] if isinstance(specs, EnsembleSpec) else list(specs)
    names = list(dict.fromkeys(c.name for s in specs for c in s.cases))
    missing = [n for n in names if n not in ens.cases or not len(ens[n].seeds)]
    if missing and len(missing) < len(names):
        like = next(ens[n] for n in ens.cases if len(ens[n].seeds))
        ens = _WithMissing(ens, {c.name: EnsembleCase.empty(c, like) for s in specs for c in s.cases
                                 if c.name in missing})
    return ROWS[key](ens, names, others or {}, dt_scale=dt_scale)


class _WithMissing:
    """An ensemble with the chapter's cases that have no runs yet added (:meth:`EnsembleCase.empty`)."""

    def __init__(self, ens, extra: dict):
        self._ens, self._extra = ens, extra
        self.cases = list(dict.fromkeys([*ens.cases, *extra]))

    def __getitem__(self, name):
        return self._extra[name] if name in self._extra else self._ens[name]

    def __getattr__(self, name):
        return getattr(self._ens, name)


def write_page(key: str, ens, specs, sc: Scale, *, bed: str, out: str, source: str, others=None) -> str:
    """Write ``out/<key>.md`` and its figures from the ensemble ``ens``; returns the page's path.

    ``specs``: the chapter's :func:`bed_specs`; ``others``: ensembles of other chapters by key
    (Chapter 5 compares with Chapter 4's periodic case); ``source``: the directory ``ens`` was read
    from, as the page names it.
    """
    from ..ensemble import EnsembleCase, EnsembleSpec

    ch = CHAPTERS[key]
    specs = [specs] if isinstance(specs, EnsembleSpec) else list(specs)
    names = list(dict.fromkeys(c.name for s in specs for c in s.cases))
    missing = [n for n in names if n not in ens.cases or not len(ens[n].seeds)]
    if len(missing) == len(names):
        raise InputError(f"{key}: the ensemble {ens.directory} has no runs of {', '.join(missing)}; "
                         f"run tapdem reproduce {key} --bed {bed} without --no-run")
    if missing:  # the page still has every row: a case without runs is "not resolved", and named as such
        like = next(ens[n] for n in ens.cases if len(ens[n].seeds))  # the series names of the ensemble
        ens = _WithMissing(ens, {c.name: EnsembleCase.empty(c, like) for s in specs for c in s.cases
                                 if c.name in missing})
    with_runs = [n for n in names if n not in missing]
    scene = ens[with_runs[0]].scene  # what ran (the page describes the ensemble, not the request)
    main_names = [c.name for c in specs[0].cases]
    nu_png = figure_nu(ens, main_names, os.path.join(out, f"{key}_nu.png"), ch.title)
    figures = [f"![nu per tap]({os.path.basename(nu_png)})", "",
               "Thin lines: each realization (tap 0 is the poured bed"
               + (", or the source's state at the branch point" if ch.then_gammas else "") +
               "); thick line and band: the ensemble mean and its 95 % confidence interval (Student's t "
               "with n − 1 degrees of freedom, n = realizations that reached the tap).", ""]
    if scene.msd:
        msd_png = figure_msd(ens, main_names, os.path.join(out, f"{key}_msd.png"), ch.title)
        figures += [f"![MSD per tap]({os.path.basename(msd_png)})", "",
                    "The thesis MSD per tap (Eq. 2.8, summed over the tap's time steps) × 10⁷ / d: ensemble "
                    "mean and 95 % CI.", ""]
    sweep = _sweep(ens, names)
    if len(sweep) > 1:
        g_png = figure_nu_gamma(sweep, os.path.join(out, f"{key}_gamma.png"), ch.title)
        figures += [f"![nu after N taps against Gamma]({os.path.basename(g_png)})", "",
                    "ν after the taps every realization reached, against Γ (thesis Fig. 3.1 after 650 taps): "
                    "each realization and the mean with its 95 % CI.", ""]
    fig31 = (others or {}).get("fig31")
    sweep31 = _sweep(fig31, list(fig31.cases)) if fig31 is not None and key == "chapter3" else []
    if len(sweep31) > 1:
        g_png = figure_nu_gamma(sweep31, os.path.join(out, f"{key}_fig31.png"),
                                "Fig. 3.1 at tapdem's protocol (p = 20, relaxation until bulk rest)")
        figures += [f"![nu after N taps against Gamma, tapdem's protocol]({os.path.basename(g_png)})", "",
                    f"The same for the ensemble of `tapdem reproduce fig31` (`{_portable(fig31.directory)}`: Γ = "
                    + ", ".join(f"{g:g}" for g, _ in sweep31) + " at tapdem's protocol, p = 20 and relaxation until "
                    "the bulk is at rest, the same pours at every Γ), after the taps every realization reached: the "
                    "row “" + FIG31_ROW + "” of the table below.", ""]
    what = "on the thesis's bed" if bed == "thesis" else "on a small bed (a quick check)"
    lines = [f"# {ch.title}: tapdem {what}", "", _provenance(ens, names, source), ""]
    lines += ["## Protocol", "", PROTOCOLS[key], ""]
    if bed == "small":
        lines += ["**A small bed, not the thesis's.** What differs from the thesis:", ""]
    else:
        lines += ["The thesis's bed, contact law and protocol (`inputs/" + ch.input + "`); the machine allowed "
                  "fewer realizations and taps than the thesis's. What was reduced:", ""]
        if key != SHARED_CHAPTER:
            shared = CHAPTERS[SHARED_CHAPTER]
            lines[-2] = lines[-2][:-len(" What was reduced:")] + (
                f" The runs take {' and '.join(SHARED_FIELDS)} from `inputs/{shared.input}` (neither changes a "
                f"trajectory), so that a case this chapter shares with {shared.title.split(':')[0]} is the same "
                "run, started from that chapter's kept realizations. What was reduced:")
    lines += _scale_table(scene, sc, bed, key, ens, names) + [""]
    if missing:
        lines += ["**Not run yet:** " + ", ".join(f"`{n}`" for n in missing) + ". Their rows below are *not "
                  "resolved*; `tapdem reproduce " + key + _flags(key, sc, bed) + "` runs them (the other cases' "
                  "runs resume where they are).", ""]
    if bed == "small":
        lines += [_small_note(sc), ""]
    rows = ROWS[key](ens, names, others or {})
    lines += ["## Against the thesis", ""] + TABLE_HEAD + [r.cells() for r in rows]
    lines += ["", VERDICT_RULES, ""]
    dt_line = _dt_sensitivity(rows, ROWS[key](ens, names, others or {}, dt_scale=THESIS["dt"] / scene.dt), scene)
    if dt_line:
        lines += [dt_line, ""]
    lines += ["## Figures", ""] + figures
    lines += ["## Commands", ""] + _commands(key, sc, bed, _portable(source), _tap_seconds(ens, names))
    path = os.path.join(out, f"{key}.md")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines).rstrip() + "\n")
    return path


PROTOCOLS = {
    "chapter3": ("Thesis §3.1: an ensemble of 25 periodic-walled systems is tapped 600–650 times at Γ = 3; the "
                 "last state of each is copied and tapped at Γ = 2.75 and at Γ = 3.25 for at least 6000 taps "
                 "(`Run.branch`, docs/protocol.md). tapdem runs the Γ = 3 case, then two branch cases that start "
                 "from each realization's state after its last Γ = 3 tap. Thesis Fig. 3.1 shows ν after 650 taps "
                 "against Γ; on the thesis bed tapdem also taps the same bed at Γ = 2, 4 and 5."),
    "chapter4": ("Thesis §4.1: three ensembles of five systems, tapped vertically at Γ = 3: periodic walls, solid "
                 "walls that stay still (\"Solid Walls\"), and solid walls that move with the floor (\"Solid Moving "
                 "Walls\")."),
    "chapter5": ("Thesis §5.1: solid walls, Γ = 3; five systems tapped only vertically (the floor in y), five only "
                 "horizontally (floor and walls together in x, same amplitude), five alternately (vertical on odd, "
                 "horizontal on even taps)."),
}


def _small_note(sc: Scale) -> str:
    return ("A 6 d × 6 d box of about 4 layers is a different bed from the thesis's 12 d × 12 d box of about 24 "
            "layers: the floor and (for solid walls) the walls hold a much larger share of the spheres, so "
            "poured and tapped solids fractions are expected to differ from the thesis's, most with solid "
            f"walls; {sc.realizations} realizations give wide confidence intervals; {sc.taps} taps see only the "
            "start of the densification. The verdicts below say what this small bed does, not whether tapdem "
            "reproduces the thesis: that is the thesis-bed pages' question (docs/reproduce/).")
