"""``tapdem reproduce fig31``: thesis Fig. 3.1, ν after 650 taps against Γ, at tapdem's protocol.

Thesis §3.1 starts its branches from "a system that has already been relaxed at an Γ below the Γ
where the peak density occurs", and Fig. 3.1 shows the ensemble's ν after 650 taps against Γ with
its peak above the base's Γ = 3. Chapter 3's page sweeps Γ = 2, 3, 4 and 5 at the thesis protocol
(fixed tpour, p = 40) for as many taps as its base, 60: ν still rises at Γ = 5 there, and a tap of
that protocol costs 31 s on an idle core, so taking the sweep to 650 taps would cost some 35
process-hours.

This ensemble asks the peak question on its own, at tapdem's protocol: p = 20 steps per collision
(Eq. 2.10) and relaxation until the bulk is at rest (tpour the bound), the two speed knobs that
passed against the thesis protocol on the thesis bed, with periodic walls and with solid ones
(docs/accuracy.md, "Validation on the thesis bed"); a tap costs about a third. Only ν enters the
claim, so the time step does not enter its verdict (the thesis MSD, which scales with dt, is not
read here). Fixed before the runs: Γ = 3, 4 and 5 (:data:`GAMMAS`: the base and the two Gammas
above it that the 60-tap sweep reached, so that a maximum at Γ = 4 can show as an interior one),
2 realizations of 650 taps each (:data:`SCALE`), the same pours at every Γ (seeds 1 and 2), on
Chapter 3's scene (the thesis bed, periodic walls, vertical taps) with only the two knobs changed.

Its row on Chapter 3's page (``tapdem.studies.reproduce``, ``_row_fig31``) judges the peak by
the rule of the 60-tap row (``verdict_peak``: an interior maximum, both differences clear of 0,
paired by pour), at N = 650 only. The ensemble is kept in ``reproduce/fig31`` by the rule of
docs/reproduce/README.md ("What the repository keeps"), without the bulk-movement window.
"""

from __future__ import annotations

import argparse
import dataclasses
import os

from ..errors import InputError
from ..experiment import RunOptions
from ..scene import THESIS_KNOBS, Scene
from .reproduce import CHAPTERS, THESIS, chapter_scene, override_scale, run_and_keep, select_cases

__all__ = ["KEY", "GAMMAS", "SCALE", "OPTIONS", "KNOBS", "fig31_scene", "fig31_specs", "main"]

#: the ensemble's key: its working directory under --runs and its kept one under --kept
KEY = "fig31"
#: the Gammas, fixed before the runs: the base's and the two above it of the 60-tap sweep
GAMMAS = (3.0, 4.0, 5.0)


@dataclasses.dataclass(frozen=True)
class Scale:
    realizations: int
    taps: int


#: realizations per Gamma (the same pours at every Gamma) and taps (Fig. 3.1: after 650 taps)
SCALE = Scale(2, THESIS["fig31_taps"])
#: tapdem's default speed knobs, where the chapters take the thesis's (THESIS_KNOBS): p = 20, no sleep
KNOBS = {k: getattr(Scene(), k) for k in THESIS_KNOBS}
#: tapdem's default run options: relaxation until the bulk is at rest, tpour the bound
OPTIONS = RunOptions()


def fig31_scene(inputs: str = "inputs") -> Scene:
    """Chapter 3's scene on the thesis bed (its Γ = 3 base) with tapdem's default speed knobs."""
    return chapter_scene(CHAPTERS["chapter3"], False, inputs).replace(**KNOBS)


def fig31_specs(*, inputs: str = "inputs", realizations: int | None = None, taps: int | None = None):
    """([EnsembleSpec], Scale, Scene): Γ = 3, 4 and 5, periodic walls, vertical taps."""
    from ..ensemble import ensemble_spec

    sc = override_scale(SCALE, realizations=realizations, taps=taps)
    scene = fig31_scene(inputs)
    ch = CHAPTERS["chapter3"]
    spec = ensemble_spec(scene, realizations=sc.realizations, taps=sc.taps, gammas=GAMMAS, walls=ch.walls,
                         directions=ch.directions, options=OPTIONS)
    return [spec], sc, scene


def main(args) -> int:
    """``tapdem reproduce fig31 [--taps N] [--realizations R] [--cases ...] [--seeds ...] [--no-run]
    [--keep] [--no-pages]``: run the ensemble into ``--runs``/fig31 (resuming the kept runs), keep it
    in ``--kept``/fig31, then write Chapter 3's page, whose Fig. 3.1 row it is (from the kept
    ensembles with ``--keep`` or ``--no-run``)."""
    from . import reproduce

    if (args.bed or "thesis") != "thesis" or getattr(args, "reduced", False):
        raise InputError("fig31: only on the thesis bed (--bed thesis): the question is the thesis's Fig. 3.1")
    for flag, name in (("--then-taps", "then_taps"), ("--sweep-taps", "sweep_taps")):
        if getattr(args, name, None) is not None:
            raise InputError(f"{flag}: only for Chapter 3 (chapter3), not fig31 (its taps: --taps)")
    specs, sc, scene = fig31_specs(inputs=args.inputs, realizations=args.realizations, taps=args.taps)
    to_run = select_cases(specs, getattr(args, "cases", None), getattr(args, "seeds", None))
    work, kept = os.path.join(args.runs, KEY), os.path.join(args.kept, KEY)
    failed = run_and_keep(KEY, specs, to_run, work, kept, args, scale=fig31_specs(inputs=args.inputs)[0])
    if args.no_pages:
        return 4 if failed else 0
    # Chapter 3's page from its kept ensemble, with this one's row from what was just kept or run
    page = argparse.Namespace(**{**vars(args), "chapter": "chapter3", "no_run": True, "keep": False, "cases": None,
                                 "seeds": None, "realizations": None, "taps": None,
                                 "fig31_from_kept": bool(args.keep or args.no_run)})
    return max(4 if failed else 0, reproduce.main(page))
