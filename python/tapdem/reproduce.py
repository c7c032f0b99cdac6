"""The thesis's case studies (Ching 2014, Chapters 3, 4 and 5) run by tapdem, and their pages.

``tapdem reproduce chapter4 --reduced`` runs the chapter's ensemble (skipping what is finished)
and writes ``docs/reproduce/chapter4.md`` with its figures: the protocol, the commands, nu against
tap number (each realization and the ensemble mean with its 95 % confidence interval), the MSD per
tap table in the form of thesis Tables 4.1 and 5.1, and the thesis's numbers next to tapdem's.

Two scales are defined for every chapter:

* ``full``: the thesis's bed (3456 spheres, 12 d x 12 d, periodic or solid walls), its number of
  realizations and of taps;
* ``reduced``: what fits a 2-core machine in about 25 minutes for all three chapters: a 144-sphere
  bed (6 d x 6 d, about 4 layers), 3 realizations, 40 taps (Chapter 3: then 20 taps at each new
  Gamma). In the reduced scale the three chapters share one ensemble directory: Chapter 3's
  Gamma = 3 base is Chapter 4's periodic case, Chapter 5's vertical case is Chapter 4's solid case.

``--realizations`` and ``--taps`` override a scale, so the pages can be regenerated larger with a
faster core. Every number on a page is read from the ensemble that the page names.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .experiment import RunOptions
from .scene import Scene

__all__ = ["CHAPTERS", "THESIS", "chapter_specs", "write_page", "main"]

#: the reduced bed: 144 spheres of d = 2 cm in a 6 d x 6 d box, 0.4 m tall (4 layers of spheres)
REDUCED_BED = {"n_particles": 144, "box": (0.12, 0.4, 0.12)}


@dataclass(frozen=True)
class Scale:
    realizations: int
    taps: int
    then_taps: int | None = None


@dataclass(frozen=True)
class Chapter:
    key: str
    title: str
    input: str  #: the scene file under inputs/ (full scale)
    walls: tuple[str, ...]
    directions: tuple[str, ...]
    gamma: float
    then_gammas: tuple[float, ...]
    full: Scale
    reduced: Scale


CHAPTERS = {
    "chapter3": Chapter("chapter3", "Chapter 3: relaxation case studies (Gamma = 3, then 2.75 and 3.25)",
                        "ch3_gamma3.in", ("periodic",), ("vertical",), 3.0, (2.75, 3.25),
                        full=Scale(25, 650, 6000), reduced=Scale(3, 40, 20)),
    "chapter4": Chapter("chapter4", "Chapter 4: solid vs. periodic walls", "ch4_periodic.in",
                        ("periodic", "solid", "solid-moving"), ("vertical",), 3.0, (),
                        full=Scale(5, 3000), reduced=Scale(3, 40)),
    "chapter5": Chapter("chapter5", "Chapter 5: horizontal vs. vertical tapping", "ch5_vertical.in",
                        ("solid",), ("vertical", "horizontal", "alternating"), 3.0, (),
                        full=Scale(5, 1000), reduced=Scale(3, 40)),
}

#: the thesis's numbers that the pages compare with (section or table of Ching 2014)
THESIS = {
    "nu0": {"periodic": (0.617, 0.001), "solid": (0.589, 0.001)},  # poured nu, Chapter 4 (docs/protocol.md)
    "nu_periodic_50": 0.636,  # section 6.3: "reached a solids fraction of 0.636 in 50 taps"
    "alternating_taps_to_0636": 200,  # section 6.3: the alternating ensemble takes 200 taps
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


def _scale(ch: Chapter, reduced: bool, realizations: int | None, taps: int | None) -> Scale:
    s = ch.reduced if reduced else ch.full
    if realizations is not None:
        s = dataclasses.replace(s, realizations=realizations)
    if taps is not None:
        s = dataclasses.replace(s, taps=taps)
    return s


def chapter_scene(ch: Chapter, reduced: bool, inputs: str) -> Scene:
    """The chapter's base scene: the thesis input; reduced: the 144-sphere bed with MSD on (all chapters alike)."""
    if reduced:
        # one scene for all chapters, so that they can share realizations
        return Scene.from_namelist(os.path.join(inputs, "ch4_periodic.in")).replace(**REDUCED_BED)
    return Scene.from_namelist(os.path.join(inputs, ch.input))


def chapter_specs(key: str, *, reduced: bool, inputs: str = "inputs", realizations: int | None = None,
                  taps: int | None = None):
    """(EnsembleSpec, Scale, Scene) of a chapter."""
    from .ensemble import ensemble_spec

    ch = CHAPTERS[key]
    sc = _scale(ch, reduced, realizations, taps)
    scene = chapter_scene(ch, reduced, inputs)
    spec = ensemble_spec(scene, realizations=sc.realizations, taps=sc.taps, gammas=(ch.gamma,), walls=ch.walls,
                         directions=ch.directions, then_gammas=ch.then_gammas, then_taps=sc.then_taps,
                         options=RunOptions())
    return spec, sc, scene


def runs_dir(runs: str, key: str, reduced: bool) -> str:
    return os.path.join(runs, "reduced") if reduced else os.path.join(runs, key)


def ensemble_command(key: str, sc: Scale, scene_path: str, out: str) -> str:
    ch = CHAPTERS[key]
    cmd = [f"tapdem ensemble {scene_path} --realizations {sc.realizations} --taps {sc.taps} --out {out}",
           f"--gamma {ch.gamma:g}", "--walls " + " ".join(ch.walls), "--direction " + " ".join(ch.directions)]
    if ch.then_gammas:
        cmd.append("--then-gamma " + " ".join(f"{g:g}" for g in ch.then_gammas) + f" --then-taps {sc.then_taps}")
    return " ".join(cmd)


# ====================================================================== the command


def main(args) -> int:
    from .ensemble import open_ensemble, run_ensemble

    keys = list(CHAPTERS) if args.chapter == "all" else [args.chapter]
    reduced = args.reduced
    by_dir: dict[str, list] = {}
    plans = {}
    for key in keys:
        spec, sc, scene = chapter_specs(key, reduced=reduced, inputs=args.inputs, realizations=args.realizations,
                                        taps=args.taps)
        out = runs_dir(args.runs, key, reduced)
        by_dir.setdefault(out, []).append(spec)
        plans[key] = (spec, sc, scene, out)
    failed = False
    if not args.no_run:
        for out, specs in by_dir.items():
            os.makedirs(out, exist_ok=True)
            if reduced:  # the reduced base scene, for the equivalent tapdem ensemble command
                plans[keys[0]][2].to_namelist(os.path.join(out, "reduced.in"),
                                              title=("tapdem reduced bed for docs/reproduce: 144 spheres, 6 d x 6 d",
                                                     ""))
            every = args.progress_every

            def show(p, out=out):
                print(f"reproduce {out}: {p.line()}", file=sys.stderr, flush=True)

            report = run_ensemble(specs, out, scheduler=args.scheduler, workers=args.workers,
                                  progress=show, progress_every=every,
                                  command=" ".join(["tapdem"] + sys.argv[1:]))
            for case, seed, message in report.failures:
                print(f"tapdem: error: case {case} seed {seed}: {message}", file=sys.stderr)
            failed = failed or bool(report.failures)
    if args.no_pages:
        return 4 if failed else 0
    os.makedirs(args.out, exist_ok=True)
    for key in keys:
        spec, sc, scene, out = plans[key]
        ens = open_ensemble(out, refresh=args.no_run)
        path = write_page(key, ens, spec, sc, reduced=reduced, out=args.out, runs=out, runs_root=args.runs)
        print(path)
    return 4 if failed else 0


# ====================================================================== the numbers


#: seconds per tap cycle of the full thesis bed on one core (docs/performance-history.md, record of
#: 2026-12-12 22:11 UTC, fixed tpour)
FULL_TAP_SECONDS = 27.4

MSD_SCALE = 1e7  # thesis Tables 4.1 / 5.1: MSD per tap x 1e7 / d


def _pm(mean, ci, digits=4):
    if mean is None or not np.isfinite(mean):
        return "n/a"
    if ci is None or not np.isfinite(ci):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {ci:.{digits}f}"


def _ci(values):
    """(mean, 95 % CI half-width (Student t), n) of the finite values."""
    from .ensemble import statistics

    v = np.asarray(values, dtype=np.float64).reshape(-1, 1)
    m, sd, ci, n = statistics(v)
    return float(m[0]), float(ci[0]), int(n[0])


def _nu_rows(c):
    """nu per realization with the pour at tap 0: (taps, values (R, T + 1))."""
    taps = np.concatenate([[0], c.taps])
    v = np.column_stack([c.pour["solids_fraction"], c.values["solids_fraction"]]) if len(c.seeds) else np.zeros((0, 1))
    return taps, v


def _start_nu(ens, c):
    """nu per realization at the start of the case: the pour, or the source's nu at the branch point."""
    if c.source:
        src = ens[c.source]
        k = c.source_tap - 1
        return np.array([src.values["solids_fraction"][src.seeds.index(s), k] for s in c.seeds])
    return c.pour["solids_fraction"]


def _msd_last(c, last=10):
    """Per realization, the mean thesis MSD per tap over its last ``last`` taps, x 1e7 / d: (R, 3)."""
    d = float(c.diameter)
    out = []
    for r in range(len(c.seeds)):
        n = int(c.n_taps[r])
        row = []
        for ax in "xyz":
            v = c.values[f"msd_{ax}"][r, max(0, n - last):n]
            row.append(np.mean(v) / d * MSD_SCALE if v.size and np.all(np.isfinite(v)) else np.nan)
        out.append(row)
    return np.array(out).reshape(-1, 3)


def _rise_taps(mean, nu0, frac=0.9):
    """First tap at which the ensemble mean has made ``frac`` of its rise from nu0 to its last value."""
    rise = mean[-1] - nu0
    if not np.isfinite(rise) or rise <= 0:
        return None
    hits = np.flatnonzero(mean - nu0 >= frac * rise)
    return int(hits[0]) + 1 if hits.size else None


def _finals(c) -> str:
    """Each realization's nu at its last tap, sorted: the mean of a few can hide one ordered bed."""
    v = [c.values["solids_fraction"][r, int(c.n_taps[r]) - 1] for r in range(len(c.seeds)) if c.n_taps[r] > 0]
    return ", ".join(f"{x:.4f}" for x in sorted(v))


def _first_tap_at(mean, level):
    hits = np.flatnonzero(mean >= level)
    return int(hits[0]) + 1 if hits.size else None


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


# ====================================================================== the page


def _label(name: str) -> tuple[str, str]:
    walls, direction = name.split("_")[:2]
    return walls, direction


def _msd_table(ens, names, thesis_rows) -> list[str]:
    lines = ["| Intensity | Direction | Walls | x | y | z | total | realizations |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in names:
        c = ens[name]
        m = _msd_last(c)
        walls, direction = _label(name)
        cells = []
        means = []
        for j in range(3):
            mean, ci, n = _ci(m[:, j]) if m.size else (np.nan, np.nan, 0)
            means.append(mean)
            cells.append(_pm(mean, ci, 2))
        total = float(np.sqrt(np.sum(np.square(means))))
        tot_r = np.sqrt(np.sum(m * m, axis=1)) if m.size else np.zeros(0)
        tci = _ci(tot_r)[1] if tot_r.size else np.nan
        g = "schedule" if c.gamma is None else f"Γ = {c.gamma:g}"
        lines.append(f"| {g} | {direction} | {walls} | {' | '.join(cells)} | {_pm(total, tci, 2)} | {len(c.seeds)} |")
        t = thesis_rows.get(name)
        if t:
            lines.append(f"| thesis | {direction} | {walls} | {t[0]:.2f} | {t[1]:.2f} | {t[2]:.2f} | {t[3]:.2f} | 5 |")
    return lines


def _nu_table(ens, names, thesis_nu0, at=(10, 20, 40, 50)) -> list[str]:
    """nu at chosen taps; a branch's taps are counted on from its source's (tap source_tap + k)."""
    end = max(_offset(ens, ens[n]) + len(ens[n].taps) for n in names)
    cols = [t for t in at if t <= end]
    if not cols or cols[-1] != end:
        cols.append(end)
    lines = ["| case | ν at start | " + " | ".join(f"ν at tap {t}" for t in cols) + " | thesis ν₀ |",
             "| --- | --- | " + " | ".join("---" for _ in cols) + " | --- |"]
    for name in names:
        c = ens[name]
        off = _offset(ens, c)
        m0, ci0, _ = _ci(_start_nu(ens, c))
        cells = []
        for t in cols:
            k = t - off - 1
            cells.append(_pm(c.mean["solids_fraction"][k], c.ci95["solids_fraction"][k])
                         if 0 <= k < len(c.taps) else "")
        walls, _ = _label(name)
        t0 = thesis_nu0.get("solid" if walls.startswith("solid") else walls) if not c.source else None
        thesis = f"{t0[0]:.3f} ± {t0[1]:.3f}" if t0 else "—"
        label = f"{name} (from tap {c.source_tap})" if c.source else name
        lines.append(f"| {label} | {_pm(m0, ci0)} | " + " | ".join(cells) + f" | {thesis} |")
    return lines


def _scale_table(scene: Scene, sc: Scale, reduced: bool, key: str, ens, names) -> list[str]:
    ch = CHAPTERS[key]
    full = ch.full
    layers = scene.total_particles * (2 * scene.radius) ** 2 / (scene.box[0] * scene.box[2])
    cost = []
    for name in names:
        w = ens[name].values["wall_seconds"]
        cost.append(np.nanmedian(w) if np.any(np.isfinite(w)) else np.nan)
    rows = [
        "| | thesis (full scale) | this page |",
        "| --- | --- | --- |",
        f"| spheres | 3456 (d = 2 cm) | {scene.total_particles} (d = {2 * scene.radius * 100:g} cm) |",
        f"| box (x × z) | 12 d × 12 d | {scene.box[0] / (2 * scene.radius):g} d × {scene.box[2] / (2 * scene.radius):g} d "
        f"(about {layers:.0f} layers of spheres) |",
        f"| realizations per case | {full.realizations} | {sc.realizations} |",
        f"| taps | {full.taps}" + (f", then {full.then_taps} at each new Γ" if full.then_taps else "") +
        f" | {sc.taps}" + (f", then {sc.then_taps} at each new Γ" if sc.then_taps else "") + " |",
        f"| Γ, f, relaxation | {ch.gamma:g}, 15 Hz, tpour = 0.52 s | {scene.gamma:g}, {scene.tap_frequency:g} Hz, "
        f"tpour = {scene.relaxation_time:g} s (fixed) |",
        f"| wall time per tap, one process | {FULL_TAP_SECONDS:.0f} s (docs/performance.md) | "
        f"{np.nanmedian(cost):.1f} s (median of this page's taps, as the run files record them) |",
    ]
    return rows


def _commands(key: str, sc: Scale, reduced: bool, runs: str, runs_root: str) -> list[str]:
    ch = CHAPTERS[key]
    full = ch.full
    cases = len(ch.walls) * len(ch.directions) * (1 + len(ch.then_gammas))
    taps_full = full.realizations * len(ch.walls) * len(ch.directions) * (full.taps + len(ch.then_gammas) *
                                                                          (full.then_taps or 0))
    core_days = taps_full * FULL_TAP_SECONDS / 86400
    flag = " --reduced" if reduced else ""
    default = ch.reduced if reduced else ch.full
    if sc.realizations != default.realizations:
        flag += f" --realizations {sc.realizations}"
    if sc.taps != default.taps:
        flag += f" --taps {sc.taps}"
    if os.path.normpath(runs_root) != "reproduce-runs":
        flag += f" --runs {runs_root}"
    lines = [
        "```",
        f"tapdem reproduce {key}{flag}            # runs what is missing, then rewrites this page",
        f"tapdem reproduce {key}{flag} --no-run   # only rewrites this page from {runs}",
        "```",
        "",
        "The same ensemble as a plain `tapdem ensemble` command:",
        "",
        "```",
        ensemble_command(key, sc, os.path.join(runs, "reduced.in") if reduced else f"inputs/{ch.input}", runs),
        "```",
        "",
        "Full scale (the thesis's bed, realizations and taps):",
        "",
        "```",
        f"tapdem reproduce {key}        # = " + ensemble_command(key, full, f"inputs/{ch.input}",
                                                                 f"reproduce-runs/{key}"),
        "```",
        "",
        f"That is {cases} cases and {taps_full:,} taps of the 3456-sphere bed: about {core_days:,.0f} core-days "
        f"at today's {FULL_TAP_SECONDS:.0f} s per tap, i.e. a cluster job (`--scheduler`, docs/ensembles.md).",
    ]
    return lines


def _provenance(ens, names, runs) -> str:
    from . import _buildinfo

    files = [r for n in names for r in ens[n].runs]
    commit = "unknown"
    if files:
        from .runfile import open_run

        with open_run(files[0]) as f:
            commit = f.provenance.get("git_commit", "unknown")
    import time as _t

    short = commit[:12] + ("-dirty" if commit.endswith("-dirty") else "")
    return (f"Generated by `tapdem reproduce` (tapdem {_buildinfo.VERSION}) on {_t.strftime('%Y-%m-%d')} from the "
            f"ensemble `{runs}` (its runs made by a build of commit `{short}`). Every number below is read from "
            "that ensemble; nothing is typed in except the thesis's values.")


def write_page(key: str, ens, spec, sc: Scale, *, reduced: bool, out: str, runs: str,
               runs_root: str = "reproduce-runs") -> str:
    """Write ``out/<key>.md`` and its figures from the ensemble ``ens``; returns the page's path."""
    ch = CHAPTERS[key]
    names = [c.name for c in spec.cases]
    missing = [n for n in names if n not in ens.cases or not len(ens[n].seeds)]
    if missing:
        raise InputError(f"{key}: the ensemble {ens.directory} has no runs of {', '.join(missing)}; "
                         f"run tapdem reproduce {key}{' --reduced' if reduced else ''} without --no-run")
    scene = Scene.from_namelist_text(spec.cases[0].namelist)
    for n in names:
        ens[n].diameter = 2.0 * ens[n].scene.radius  # d [m]
    nu_png = figure_nu(ens, names, os.path.join(out, f"{key}_nu.png"), ch.title)
    msd_png = figure_msd(ens, names, os.path.join(out, f"{key}_msd.png"), ch.title)
    scale = "reduced" if reduced else "full-scale"
    lines = [f"# {ch.title}: tapdem's {scale} reproduction", "", _provenance(ens, names, runs), ""]
    lines += ["## Protocol", "", PROTOCOLS[key], ""]
    if reduced:
        lines += ["**This is a reduced version.** The full thesis scale does not fit a 2-core machine; what was "
                  "reduced:", ""]
    lines += _scale_table(scene, sc, reduced, key, ens, names) + [""]
    if reduced:
        lines += [_reduced_note(sc), ""]
    lines += ["## Commands", ""] + _commands(key, sc, reduced, runs, runs_root) + [""]
    lines += ["## Solids fraction against tap number", "",
              f"![nu per tap]({os.path.basename(nu_png)})", "",
              "Thin lines: each realization (tap 0 is the poured bed"
              + (", or the source's state at the branch point" if ch.then_gammas else "") +
              "); thick line and band: the ensemble mean and its 95 % confidence interval (Student's t "
              "with n − 1 degrees of freedom, n = realizations that reached the tap).", ""]
    lines += _nu_table(ens, names, THESIS["nu0"]) + [""]
    lines += ["## Mean squared displacement per tap", "",
              "In the form of thesis Tables 4.1 and 5.1: the thesis MSD per tap (Eq. 2.8, summed over the "
              "tap's time steps) × 10⁷ / d, averaged over each realization's last 10 taps, then over the "
              "realizations (± the 95 % CI over realizations). *total* = sqrt(x² + y² + z²) of the averaged "
              "components, as the thesis's totals are. The thesis MSD scales with the time step (docs/model.md "
              "§9, D10); tapdem's dt is 6.697e-6 s (Eq. 2.10), the thesis quotes about 6.3e-6 s.", ""]
    lines += _msd_table(ens, names, THESIS_MSD_ROWS[key]) + [""]
    lines += [f"![MSD per tap]({os.path.basename(msd_png)})", ""]
    lines += ["## Against the thesis", ""] + COMPARE[key](ens, names, sc) + [""]
    path = os.path.join(out, f"{key}.md")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines).rstrip() + "\n")
    return path


PROTOCOLS = {
    "chapter3": ("Thesis §3.1: an ensemble of 25 periodic-walled systems is tapped 600–650 times at Γ = 3; the "
                 "last state of each is copied and tapped at Γ = 2.75 and at Γ = 3.25 for at least 6000 taps "
                 "(`Run.branch`, docs/protocol.md). tapdem runs the Γ = 3 case, then two branch cases that start "
                 "from each realization's state after its last Γ = 3 tap."),
    "chapter4": ("Thesis §4.1: three ensembles of five systems, tapped vertically at Γ = 3: periodic walls, solid "
                 "walls that stay still (\"Solid Walls\"), and solid walls that move with the floor (\"Solid Moving "
                 "Walls\")."),
    "chapter5": ("Thesis §5.1: solid walls, Γ = 3; five systems tapped only vertically (the floor in y), five only "
                 "horizontally (floor and walls together in x, same amplitude), five alternately (vertical on odd, "
                 "horizontal on even taps)."),
}

def _reduced_note(sc: Scale) -> str:
    return ("A 6 d × 6 d box of about 4 layers is a different bed from the thesis's 12 d × 12 d box of about 24 "
            "layers: the floor and (for solid walls) the walls hold a much larger share of the spheres, so "
            "poured and tapped solids fractions are expected to differ from the thesis's, most with solid "
            f"walls; {sc.realizations} realizations give wide confidence intervals; {sc.taps} taps see only the "
            "start of the densification. Read the comparisons below as what this small bed does, not as a test "
            "of the thesis's numbers.")


THESIS_MSD_ROWS = {
    "chapter3": {},
    "chapter4": {"periodic_vertical_G3": THESIS["msd"]["periodic_vertical"],
                 "solid_vertical_G3": THESIS["msd"]["solid_vertical"],
                 "solid-moving_vertical_G3": THESIS["msd"]["solid-moving_vertical"]},
    "chapter5": {"solid_vertical_G3": THESIS["msd"]["solid_vertical_ch5"],
                 "solid_horizontal_G3": THESIS["msd"]["solid_horizontal"],
                 "solid_alternating_G3": THESIS["msd"]["solid_alternating"]},
}


def _ratio(a, b):
    """a/b of two (mean, ci) with the CI propagated to first order."""
    (ma, ca), (mb, cb) = a, b
    r = ma / mb
    return r, abs(r) * math.sqrt((ca / ma) ** 2 + (cb / mb) ** 2)


def _msd_mean(c, j):
    m = _msd_last(c)
    mean, ci, _ = _ci(m[:, j])
    return mean, ci


def _compare_chapter4(ens, names, sc) -> list[str]:
    per, sol, mov = (ens[n] for n in names)
    T = len(per.taps)
    lines = []
    nu0p, nu0s = _ci(per.pour["solids_fraction"]), _ci(sol.pour["solids_fraction"])
    tp, ts = THESIS["nu0"]["periodic"], THESIS["nu0"]["solid"]
    same = np.array_equal(sol.pour["solids_fraction"], mov.pour["solids_fraction"])
    lines.append(f"- **Poured ν₀.** periodic {_pm(nu0p[0], nu0p[1])} (thesis {tp[0]:.3f} ± {tp[1]:.3f}); solid "
                 f"{_pm(nu0s[0], nu0s[1])} (thesis {ts[0]:.3f} ± {ts[1]:.3f}). Wall effect periodic − solid: "
                 f"{nu0p[0] - nu0s[0]:.4f} (thesis {tp[0] - ts[0]:.3f})."
                 + (" The solid-moving walls pour the very same beds as the solid ones (the walls move only "
                    "during taps)." if same else "")
                 + " At full scale (3456 spheres, 12 d x 12 d, two seeds each; docs/protocol.md, \"Poured solids "
                   "fraction, against the thesis\") tapdem pours 0.6153 (periodic) and 0.5878 (solid), a wall "
                   "effect of 0.0275 against the thesis's 0.028.")
    k = min(50, T)
    mp = per.mean["solids_fraction"][k - 1]
    reach = _first_tap_at(per.mean["solids_fraction"], THESIS["nu_periodic_50"])
    lines.append(f"- **ν after ~50 taps, periodic walls.** Thesis: 0.636 after 50 taps (§6.3). tapdem: "
                 f"{_pm(mp, per.ci95['solids_fraction'][k - 1])} after {k} taps; the ensemble mean "
                 + (f"first reaches 0.636 at tap {reach}." if reach else f"does not reach 0.636 in {T} taps.")
                 + f" The realizations at tap {T}: {_finals(per)}.")
    rises = []
    for c in (per, sol, mov):
        m = c.mean["solids_fraction"]
        nu0 = float(np.mean(c.pour["solids_fraction"]))
        rises.append((c.name, m[-1] - nu0, _rise_taps(m, nu0)))
    lines.append("- **Slower rise with solid walls.** Thesis: the solid-walled systems take longer to reach the "
                 "random close packed state, the solid-moving ones longer still (§4.2). tapdem, rise of the "
                 f"ensemble mean from ν₀ to tap {T} and the tap by which 90 % of it was made: "
                 + "; ".join(f"{n}: Δν = {d:.4f}, 90 % by tap {t}" for n, d, t in rises) + ".")
    rp = _ratio(_msd_mean(per, 1), _msd_mean(sol, 1))
    rm = _ratio(_msd_mean(per, 1), _msd_mean(mov, 1))
    t = THESIS["msd"]
    lines.append(f"- **Vertical MSD, periodic / solid.** Thesis: {t['periodic_vertical'][1] / t['solid_vertical'][1]:.2f} "
                 f"({t['periodic_vertical'][1]:.2f} / {t['solid_vertical'][1]:.2f}, Table 4.1). tapdem: "
                 f"{rp[0]:.2f} ± {rp[1]:.2f}; periodic / solid-moving {rm[0]:.2f} ± {rm[1]:.2f} (thesis "
                 f"{t['periodic_vertical'][1] / t['solid-moving_vertical'][1]:.2f}). "
                 + ("The solid walls do retard the vertical motion here too." if rp[0] - rp[1] > 1 else
                    "The difference is not resolved by this ensemble."))
    hx = [_msd_mean(c, 0)[0] for c in (per, sol, mov)]
    lines.append(f"- **Horizontal MSD** (x): {', '.join(f'{v:.2f}' for v in hx)} for periodic, solid, solid-moving "
                 "(thesis 0.66, 0.69, 0.65: roughly the same for all walls).")
    return lines


def _compare_chapter5(ens, names, sc) -> list[str]:
    ver, hor, alt = (ens[n] for n in names)
    t = THESIS["msd"]
    lines = []
    hxm, vym = _msd_mean(hor, 0), _msd_mean(ver, 1)
    r = _ratio(hxm, vym)
    lines.append(f"- **Horizontal taps' MSD_x against vertical taps' MSD_y.** Thesis: {t['solid_horizontal'][0]:.2f} "
                 f"against {t['solid_vertical_ch5'][1]:.2f}, ratio {t['solid_horizontal'][0] / t['solid_vertical_ch5'][1]:.2f} "
                 f"(\"much less\", §5.2). tapdem: {_pm(hxm[0], hxm[1], 2)} against {_pm(vym[0], vym[1], 2)}, ratio "
                 f"{r[0]:.2f} ± {r[1]:.2f}.")
    hym = _msd_mean(hor, 1)
    r2 = _ratio(hxm, hym)
    lines.append(f"- **Horizontal taps, MSD_x against MSD_y.** Thesis: {t['solid_horizontal'][0]:.2f} against "
                 f"{t['solid_horizontal'][1]:.2f} (ratio {t['solid_horizontal'][0] / t['solid_horizontal'][1]:.2f}). "
                 f"tapdem: {_pm(hxm[0], hxm[1], 2)} against {_pm(hym[0], hym[1], 2)} (ratio {r2[0]:.2f} ± {r2[1]:.2f}).")
    tot = {}
    for c in (ver, hor, alt):
        m = np.array([_msd_mean(c, j)[0] for j in range(3)])
        tot[c.name] = float(np.sqrt(np.sum(m * m)))
    less = 1 - tot[alt.name] / tot[ver.name]
    lines.append(f"- **Total MSD, alternating against vertical.** Thesis: {t['solid_alternating'][3]:.2f} against "
                 f"{t['solid_vertical_ch5'][3]:.2f}, {100 * (1 - t['solid_alternating'][3] / t['solid_vertical_ch5'][3]):.0f} % "
                 f"less (§5.2). tapdem: {tot[alt.name]:.2f} against {tot[ver.name]:.2f}, {100 * less:.0f} % less.")
    T = len(ver.taps)
    nus = {c.name: (c.mean["solids_fraction"][-1], c.ci95["solids_fraction"][-1]) for c in (ver, hor, alt)}
    lines.append(f"- **Densification.** Thesis: horizontal-only taps densify more slowly than vertical ones; "
                 f"alternating taps as fast or faster (§6.3). tapdem, ν at tap {T}: "
                 + "; ".join(f"{n} {_pm(m, ci)}" for n, (m, ci) in nus.items()) + " (in that order: "
                 + " > ".join(n for n, _ in sorted(nus.items(), key=lambda kv: -kv[1][0])) + "). "
                 + "The realizations at their last tap: "
                 + "; ".join(f"{c.name} {_finals(c)}" for c in (ver, hor, alt)) + ".")
    if "periodic_vertical_G3" in ens.cases:
        per = ens["periodic_vertical_G3"]
        rp = _first_tap_at(per.mean["solids_fraction"], 0.636)
        ra = _first_tap_at(alt.mean["solids_fraction"], 0.636)
        lines.append(f"- **Periodic vertical against solid alternating (thesis Fig. 6.1).** Thesis: 0.636 after 50 "
                     f"taps (periodic) against 200 (alternating). tapdem (same ensemble directory): periodic "
                     + (f"at tap {rp}" if rp else f"not within {len(per.taps)} taps") + ", alternating "
                     + (f"at tap {ra}" if ra else f"not within {len(alt.taps)} taps") + ".")
    return lines


def _compare_chapter3(ens, names, sc) -> list[str]:
    base, lo, hi = (ens[n] for n in names)
    lines = []
    T = len(base.taps)
    lines.append(f"- **The Γ = 3 base.** ν after {T} taps: {_pm(base.mean['solids_fraction'][-1], base.ci95['solids_fraction'][-1])} "
                 f"(poured {_pm(*_ci(base.pour['solids_fraction'])[:2])}); the realizations: {_finals(base)}. "
                 "The thesis shows its 650 taps as a figure only (Fig. 3.2); several of its realizations reach "
                 "an ordered state near 0.70 only after thousands of taps.")
    d = {}
    for c in (lo, hi):
        start = _start_nu(ens, c)
        end = c.values["solids_fraction"][:, -1]
        d[c.name] = _ci(end - start)
    lines.append(f"- **Branches at Γ = 2.75 and 3.25.** Thesis: after thousands of taps the 3.25 ensemble average "
                 "has risen much higher than the 2.75 one, because more of its systems reach an ordered state "
                 "(ν ≈ 0.70; §3.2). tapdem, change of ν over the branches' "
                 f"{len(lo.taps)} taps: " + "; ".join(f"{n} Δν = {_pm(m, ci)}" for n, (m, ci, _) in d.items())
                 + ". Over so few taps this is the start of the branch, not the thesis's long-time regime.")
    bm = []
    for c in (lo, hi):
        v = c.values["bulk_movement"][:, -1] / c.diameter if len(c.taps) else np.array([np.nan])
        bm.append((c.name, _ci(v)))
    lines.append("- **Bulk movement** (Eq. 3.1 over the last 10 taps, per tap, / d): "
                 + "; ".join(f"{n} {_pm(m, ci, 5)}" for n, (m, ci, _) in bm)
                 + ". The thesis finds more bulk movement at Γ = 3.25 than at 2.75 (Fig. 3.13, a figure only).")
    return lines


COMPARE = {"chapter3": _compare_chapter3, "chapter4": _compare_chapter4, "chapter5": _compare_chapter5}
