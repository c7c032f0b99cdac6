"""``tapdem probe``: the measurements behind the thesis-bed verdicts of docs/reproduce/README.md, each
rerunnable on the kept ensembles and runs (they were ``tools/*.py`` scripts until 2026-12-24).

* ``tapdem probe msd-vs-nu ENSEMBLE CASE_A CASE_B`` (:func:`msd_vs_nu`): two cases' MSD per tap
  fitted against the bed's solids fraction, realization by realization, and their ratio at equal nu
  beside the ratio at equal taps ("The solid walls' MSD and the bed's solids fraction").
* ``tapdem probe scene-msd RUNFILE FIELD VALUE[,VALUE...] [--set FIELD=VALUE ...]`` (:func:`scene_msd`):
  a kept run tapped further from its checkpoint with one scene parameter changed (others held) ("The solid walls' MSD and the wall
  friction", "The lateral MSD and the friction with moving walls").
* ``tapdem probe alternating-msd [ENSEMBLE]`` (:func:`alternating_msd`): Chapter 5's alternating
  taps against the mean of its vertical and horizontal taps ("The alternating taps' MSD and the mean
  of the two directions").
* ``tapdem probe pour SCENE... [--seeds S...] [--methods column grow] [--rate R] [--grow0 F]``
  (:func:`pour_compare`): the poured bed of the column pour against the pour by growing radii, nu0
  and the wall layer ("The pour by growing radii").
* ``tapdem probe rest ENSEMBLE...`` (:func:`rest_at_tap_end`): how many taps end with the bed at
  rest by the case's own rest criterion, per tap direction ("Is the bed at rest when the next tap
  starts?").

Each only reads what it is given: the ensembles and run files are left as they are.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from ..errors import InputError
from .reproduce import THESIS, _ci, _common_taps, _msd_last, _msd_mean, _ratio, msd_against_nu

__all__ = ["msd_vs_nu", "scene_msd", "alternating_msd", "pour_compare", "wall_layer", "rest_at_tap_end",
           "ALTERNATING_CASES", "main"]

#: the Chapter 5 cases :func:`alternating_msd` compares, sharing their pours
ALTERNATING_CASES = ("solid_vertical_G3", "solid_horizontal_G3", "solid_alternating_G3")


def _ensemble(path: str, what: str):
    """The ensemble directory ``path`` (its statistics written again from the series when they are
    missing, as in a fresh clone, or older than a series file)."""
    from ..ensemble import MANIFEST_NAME, open_ensemble

    if not os.path.isfile(os.path.join(path, MANIFEST_NAME)):
        raise InputError(f"probe {what}: {path}: not an ensemble directory (no {MANIFEST_NAME})")
    return open_ensemble(path)


def msd_vs_nu(path: str, name_a: str, name_b: str, *, nu: float = 0.636, axis: str = "y", first: int = 2,
              out=print) -> int:
    """Two cases of the ensemble ``path``: per realization, the straight line of
    :func:`tapdem.studies.reproduce.msd_against_nu` (MSD per tap, component ``axis``, x 1e7 / d,
    against nu before the tap, over taps ``first`` on); printed as a table: the slope per 0.01 of nu
    and the MSD at ``nu``, each as mean and 95 % CI over the realizations (Student's t), the range of
    nu the fits saw, then A over B at ``nu`` beside A over B over the last 10 taps both cases have
    reached. ``first`` is 2 by default (the first tap, from the poured bed, moves more than the
    tapped bed after it), as in the recorded tables; the pages' rows fit from tap 11
    (:data:`tapdem.studies.reproduce.MSD_FIT_FIRST`). Returns 0, or 1 when a ratio is not finite."""
    if axis not in ("x", "y", "z"):
        raise InputError(f"probe msd-vs-nu: axis: must be x, y or z, got {axis!r}")
    if isinstance(first, bool) or not isinstance(first, int) or first < 1:
        raise InputError(f"probe msd-vs-nu: first: must be an integer >= 1, got {first!r}")
    ens = _ensemble(path, "msd-vs-nu")
    missing = [n for n in (name_a, name_b) if n not in ens.cases]
    if missing:
        raise InputError(f"probe msd-vs-nu: no case {', '.join(missing)} in {path} (it has {', '.join(ens.cases)})")
    cases = {n: ens[n] for n in (name_a, name_b)}
    j = "xyz".index(axis)
    at = {}
    out(f"| case | realizations | taps | nu before a tap | slope of MSD_{axis} per 0.01 of nu | "
        f"MSD_{axis} per tap x 1e7/d at nu = {nu:g} |")
    out("| --- | --- | --- | --- | --- | --- |")
    for name, c in cases.items():
        slopes, values, (lo, hi) = msd_against_nu(c, j, nu, first)
        sm, sci, _ = _ci(slopes * 0.01)
        pm, pci, n = _ci(values)
        at[name] = (pm, pci)
        last = sorted({int(np.min(c.n_taps)), int(np.max(c.n_taps))})
        out(f"| {name} | {n} | {first} to {'-'.join(map(str, last))} | {lo:.4f}-{hi:.4f} | "
            f"{sm:+.2f} ± {sci:.2f} | {pm:.2f} ± {pci:.2f}{'' if lo <= nu <= hi else ' (extrapolated)'} |")
    end = int(min(np.min(c.n_taps) for c in cases.values()))
    tap_ratio = _ratio(*(_msd_mean(c, j, end) for c in cases.values()))
    nu_ratio = _ratio(at[name_a], at[name_b])
    out("")
    out(f"MSD_{axis} {name_a} / {name_b}: at taps {max(1, end - 9)}-{end} of each "
        f"{tap_ratio[0]:.3f} ± {tap_ratio[1]:.3f}; at nu = {nu:g} {nu_ratio[0]:.3f} ± {nu_ratio[1]:.3f}")
    return 0 if all(math.isfinite(v) for v in (*tap_ratio, *nu_ratio)) else 1


def scene_msd(path: str, field: str, values, *, taps: int = 6, held: dict | None = None, out=print) -> int:
    """Tap the run file ``path`` further from its checkpoint with the scene field ``field`` (a real
    parameter of :class:`tapdem.Scene`, say wall_friction, friction or tangential_stiffness_ratio)
    set to each of ``values`` in turn, ``taps`` taps each on the thesis protocol (fixed tpour), every
    value from the same restored state; printed per tap: the thesis MSD_x, MSD_y and MSD_z (Eq. 2.8)
    x 1e7 / d, nu and the tap's wall time. ``held`` ({field: value}, real fields) changes other
    fields for every value alike (say wall_friction = 0 while floor_friction varies). One thread;
    the run file is only read. Give the file's own value too, for the paired comparison."""
    from ..runfile import open_run
    from ..simulation import THESIS_RELAX, Simulation

    if isinstance(taps, bool) or not isinstance(taps, int) or taps < 1:
        raise InputError(f"probe scene-msd: taps: must be an integer >= 1, got {taps!r}")
    values = [float(v) for v in values]
    if not values:
        raise InputError("probe scene-msd: give one or more values")
    if not os.path.isfile(path):
        raise InputError(f"probe scene-msd: {path}: no such run file")
    with open_run(path) as r:
        scene = r.scene
        tap, arrays, meta = r.checkpoint()
    held = dict(held or {})
    for name in (field, *held):
        if not isinstance(getattr(scene, name, None), float):
            raise InputError(f"probe scene-msd: {'FIELD' if name == field else '--set'} {name!r} is not a real "
                             f"parameter of the scene (say wall_friction, friction)")
    if field in held:
        raise InputError(f"probe scene-msd: --set {field}: FIELD itself is the one that varies")
    d = 2 * scene.radius
    out(f"{path}: tap {tap}, {field} = {getattr(scene, field):g} in the file"
        + "".join(f"; {k} = {v:g} for every value (the file: {getattr(scene, k):g})" for k, v in held.items()))
    for value in values:
        try:
            changed = scene.replace(**held, **{field: value})
        except InputError as e:
            raise InputError(f"probe scene-msd: {field} = {value:g}: {e}") from None
        allow = (field, *held)     # the changes are the point
        sim = Simulation.restore(changed, arrays, meta["simulation"], allow=allow)
        try:
            sim.enable_msd(True)
            for k in range(taps):
                t0 = time.perf_counter()
                rec = sim.tap(relax=THESIS_RELAX)
                out(f"{field} {value:g}: tap {tap + k + 1}: MSD_x {rec.msd_x * 1e7 / d:.3f}, "
                    f"MSD_y {rec.msd_y * 1e7 / d:.3f}, MSD_z {rec.msd_z * 1e7 / d:.3f}, "
                    f"nu {rec.solids_fraction:.5f}, {time.perf_counter() - t0:.0f} s")
        finally:
            sim.close()
    return 0


def _pm(values, digits: int = 2) -> str:
    m, ci, _ = _ci(values)
    return f"{m:.{digits}f} +- {ci:.{digits}f}"


def alternating_msd(path: str = os.path.join("reproduce", "chapter5"), *, window: int = 10, out=print) -> int:
    """Chapter 5's alternating taps against the mean of its vertical and horizontal taps, from the
    ensemble ``path`` with the cases :data:`ALTERNATING_CASES` sharing their pours, over the last
    ``window`` taps (even, >= 2; Table 5.1's last 10) that every realization has reached.

    Alternating taps are vertical on odd taps and horizontal on even ones, so over an even window
    their MSD per tap is the mean of a vertical and a horizontal tap's if each alternate tap moves
    the bed as a pure one does. Per component (x, y, z) and realization (paired by pour): the
    alternating MSD, the mean of the vertical and horizontal MSD, their difference, and (x and y; the
    z components of the three are too close for it to mean anything) the horizontal weight w that
    the alternating MSD implies, alternating = w * horizontal + (1 - w) * vertical: mean and 95 % CI
    over the realizations (Student's t). The last lines give the same from Table 5.1's values."""
    if isinstance(window, bool) or not isinstance(window, int) or window < 2 or window % 2:
        raise InputError(f"probe alternating-msd: taps: must be an even number >= 2, got {window!r}")
    ens = _ensemble(path, "alternating-msd")
    missing = [n for n in ALTERNATING_CASES if n not in ens.cases or not len(ens[n].seeds)]
    if missing:
        raise InputError(f"probe alternating-msd: {path}: no runs of {', '.join(missing)}")
    vert, hor, alt = (ens[n] for n in ALTERNATING_CASES)
    if not vert.seeds == hor.seeds == alt.seeds:
        raise InputError(f"probe alternating-msd: {path}: the three cases have different seeds "
                         f"({vert.seeds}, {hor.seeds}, {alt.seeds}); they must share their pours")
    end = _common_taps(vert, hor, alt)
    if end < window:
        raise InputError(f"probe alternating-msd: {path}: the cases share {end} taps, fewer than "
                         f"--taps {window}")
    out(f"{path}: seeds {', '.join(map(str, alt.seeds))}, taps {end - window + 1}-{end}, MSD per tap x 1e7/d")
    per_run = [_msd_last(c, last=window, end=end) for c in (vert, hor, alt)]  # (R, 3) each, as the page's rows
    for j, axis in enumerate("xyz"):
        v, h, a = (m[:, j] for m in per_run)
        mix = (v + h) / 2
        line = (f"{axis}: alternating {_pm(a)}, mean of vertical and horizontal {_pm(mix)}, "
                f"difference {_pm(a - mix)}")
        if axis != "z":
            line += f", horizontal weight w {_pm((a - v) / (h - v), 3)}"
        out(line)
    t = THESIS["msd"]
    for i, axis in enumerate("xy"):
        v, h, a = t["solid_vertical_ch5"][i], t["solid_horizontal"][i], t["solid_alternating"][i]
        out(f"Table 5.1, {axis}: alternating {a:.2f}, mean of vertical and horizontal {(v + h) / 2:.2f}, "
            f"horizontal weight w {(a - v) / (h - v):.3f}")
    return 0


def wall_layer(pos: np.ndarray, radii: np.ndarray, box, height: float) -> tuple[float, float]:
    """Centre-based solids fractions over 0 <= y <= height: of the layer within one diameter of the
    lateral planes x = 0, x = xcell, z = 0, z = zcell, and of the core inside it."""
    lx, _, lz = box
    d = 2.0 * float(np.max(radii))
    sel = pos[:, 1] <= height
    p, r = pos[sel], radii[sel]
    dist = np.minimum.reduce([p[:, 0], lx - p[:, 0], p[:, 2], lz - p[:, 2]])
    vol = 4.0 / 3.0 * np.pi * r**3
    area_core = (lx - 2 * d) * (lz - 2 * d)
    return (float(vol[dist < d].sum() / (height * (lx * lz - area_core))),
            float(vol[dist >= d].sum() / (height * area_core)))


def pour_compare(inputs, *, seeds=(1, 2, 3), methods=("column", "grow"), rate: float = 50.0, grow0: float = 0.5,
                 out=print) -> int:
    """For each scene file, seed and pour method, the bed after ``Simulation(scene).pour(seed)``
    (settled until every sphere is at rest, at most the scene's ``t2move``), one JSON line each:
    nu0 (D9, the lowest 0.8 of the fill height, as the pages use), and the centre-based solids
    fraction of the layer within one diameter of the lateral planes (``nu_layer``) and of the core
    inside it (``nu_core``) over the same region (:func:`wall_layer`). With solid walls the layer is
    the wall layer; with periodic walls the planes are not special, so ``nu_layer`` = ``nu_core`` up
    to noise: the control. ``grow``: ``pour_method='grow'`` at ``growth_rate = rate`` (%/s) from
    ``growth_start = grow0``."""
    import json

    import tapdem
    from ..simulation import BULK_REGION

    for m in methods:
        if m not in ("column", "grow"):
            raise InputError(f"probe pour: methods: each must be 'column' or 'grow', got {m!r}")
    bases = {path: tapdem.Scene.from_namelist(path) for path in inputs}
    for seed in seeds:
        for path, base in bases.items():
            for method in methods:
                scene = base.replace(pour_method=method, growth_rate=rate, growth_start=grow0) \
                    if method == "grow" else base
                t0 = time.perf_counter()
                sim = tapdem.Simulation(scene)
                rec = sim.pour(seed=seed)
                wall = time.perf_counter() - t0
                nu_layer, nu_core = wall_layer(sim.positions, sim.radii, scene.box,
                                               BULK_REGION * rec.fill_height)
                sim.close()
                out(json.dumps({"input": path, "walls": scene.lateral_walls, "method": method, "seed": seed,
                                "rate": rate if method == "grow" else None,
                                "grow0": grow0 if method == "grow" else None,
                                "nu0": rec.solids_fraction, "nu_layer": nu_layer, "nu_core": nu_core,
                                "fill_height": rec.fill_height, "settle_time": rec.time, "at_rest": rec.at_rest,
                                "steps": rec.steps, "wall_seconds": wall}))
    return 0


#: the tap directions of the series (docs/outputs.md: ``direction``)
_DIRECTIONS = {1: "vertical", 2: "horizontal"}


def rest_at_tap_end(paths, *, out=print) -> int:
    """How many taps of each case of the ensembles ``paths`` ended with the bed at rest, by the rest
    criterion of the case's own relaxation policy (its ``RelaxPolicy``; docs/protocol.md) applied
    once, to the state at the tap's end: ``rest_ke`` (translational kinetic energy over Σ m|g|d of
    the rest region, at the tap's last check, within ``check_interval`` of its end) at most
    ``RelaxPolicy.rest_ke`` and the fastest sphere at the end (``max_speed``) at most
    ``RelaxPolicy.rest_speed``. A relaxation until rest ends there by construction; a fixed one
    (the thesis's tpour) need not. Per case and tap direction (alternating taps: each direction
    apart): the taps, the share at rest (per realization, then mean ± 95 % CI over them, Student's
    t), and the median and largest ``rest_ke`` and ``max_speed``. Returns 0."""
    from ..ensemble import read_manifest
    from ..experiment import RunOptions

    for path in paths:
        ens = _ensemble(path, "rest")
        manifest = read_manifest(path)["cases"]
        for name in ens.cases:
            c = ens[name]
            if not len(c.seeds) or not {"rest_ke", "max_speed", "direction"} <= set(c.values):
                continue
            relax = RunOptions.from_json(manifest[name]["options"]).relax
            ke, speed, way = (np.asarray(c.values[k], dtype=float) for k in ("rest_ke", "max_speed", "direction"))
            rest = (ke <= relax.rest_ke) & (speed <= relax.rest_speed)
            out(f"{path} {name} (relaxation {relax.mode}; at rest: rest_ke <= {relax.rest_ke:g} and max_speed "
                f"<= {relax.rest_speed:g} m/s at the tap's end)")
            for code in sorted({int(w) for w in way[np.isfinite(way)]}):
                here = way == code
                n = here.sum(axis=1)
                share = np.where(n > 0, (rest & here).sum(axis=1) / np.maximum(n, 1), np.nan)
                m, ci, k = _ci(share[n > 0])
                out(f"  {_DIRECTIONS.get(code, code)}: {int(n.sum())} taps of {k} realizations, at rest "
                    f"{100 * (rest & here).sum() / n.sum():.1f} % (per realization "
                    + ", ".join(f"{100 * x:.0f}" for x in share[n > 0]) + f" %; {100 * m:.1f} +- {100 * ci:.1f} %); "
                    f"rest_ke median {np.median(ke[here]):.2g}, largest {np.max(ke[here]):.2g}; max_speed median "
                    f"{np.median(speed[here]):.2g} m/s, largest {np.max(speed[here]):.2g} m/s")
    return 0


def main(args) -> int:
    """``tapdem probe ...`` (the parsed arguments of :mod:`tapdem.cli`)."""
    def out(line):
        print(line, flush=True)

    if args.probe == "msd-vs-nu":
        return msd_vs_nu(args.ensemble, args.case_a, args.case_b, nu=args.nu, axis=args.axis, first=args.first,
                         out=out)
    if args.probe == "scene-msd":
        return scene_msd(args.run, args.field, args.values, taps=args.taps, held=dict(args.set or ()), out=out)
    if args.probe == "alternating-msd":
        return alternating_msd(args.ensemble, window=args.taps, out=out)
    if args.probe == "rest":
        return rest_at_tap_end(args.ensembles, out=out)
    if args.probe == "pour":
        return pour_compare(args.inputs, seeds=tuple(args.seeds), methods=tuple(args.methods), rate=args.rate,
                            grow0=args.grow0, out=out)
    raise InputError(f"probe: unknown measurement {args.probe!r}")  # pragma: no cover (argparse refuses it)
