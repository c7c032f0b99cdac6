"""``tapdem reproduce tube``: tapdem beside the tube experiments the thesis measures itself
against (Ching 2014 §1.2: Knight et al. 1995, Nowak et al. 1997).

The geometry is Knight's as the thesis gives it: a tube 9.4 sphere diameters wide holding a bed
about 43.5 diameters deep (3456 spheres: the thesis bed's count fills the tube to 43.5 d at
ν ≈ 0.60). The spheres, their contact law and its time step are the thesis's (d = 2 cm,
Appendix B). The taps are the experiments' full sine
cycles (Nowak et al. 1997: 30 Hz for 1–3 mm beads), at a frequency scaled to these spheres so
that the tap period in units of a sphere's fall time sqrt(d/g) is the experiment's with 2 mm
beads: f = 30 Hz × sqrt(2 mm / 20 mm) = 9.49 Hz (inputs/knight_tube.in). The tube moves with its
floor (solid-moving walls), as a shaken tube does.

The runs use tapdem's own protocol, not the thesis's: p = 20 steps per collision (Eq. 2.10) and
relaxation until the bulk is at rest (bounded by tpour), the two speed knobs that passed against
the thesis protocol on the thesis bed with solid walls (docs/accuracy.md, "Validation on the
thesis bed"). No number of the thesis is compared on this page, so its time step does not enter a
verdict. The two knobs cut the cost of a tap: the first taps of the thesis-size tube at Gamma =
1.5 took a median of 19 s on a shared core (docs/reproduce/README.md, "Beside the tube
experiments"), where the fixed relaxation at p = 40 had been estimated at about 35 s.

Two ensembles, their values fixed before any run:

* relaxation at constant Γ = 1.5, 3 and 6 (:data:`GAMMAS`, across the tapped-column range), each
  fitted with the logarithmic law (thesis Eq. 1.3 as docs/model.md D8 writes it), the stretched
  exponential and the power law, the laws ranked by AIC (:mod:`tapdem.analysis.fits`);
* the reversible branch: Γ ramped up from 1 to 6 in steps of 0.5 and back down (:data:`RAMP`), ν at
  the end of each step compared on the way down against the way up, realization by realization.

The page compares in shape, by the rules of the thesis pages (docs/reproduce/README.md): each
experimental claim is stated from the thesis's own summary of it; no number of the experiments is
compared, since the thesis gives none.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from ..errors import InputError
from ..experiment import RunOptions
from ..scene import Scene
from .reproduce import _ci, _pm, _portable, override_scale, run_and_keep, select_cases  # the thesis pages' mean ± CI and its printing; a path as a page shows it

__all__ = ["TUBE_INPUT", "GAMMAS", "RAMP", "SCALES", "tube_scene", "tube_specs", "branch_table", "down_slope",
           "write_page", "figure_tube", "run_selection", "main"]

#: the scene file under inputs/ (Knight's tube with the thesis's spheres)
TUBE_INPUT = "knight_tube.in"
#: the constant intensities of the relaxation ensembles, chosen before the runs
GAMMAS = (1.5, 3.0, 6.0)
#: the ramp of the reversible branch: (start, stop, step), up and back down
RAMP = (1.0, 6.0, 0.5)
#: the taps a relaxation row needs for a verdict on the laws (Knight's claims are about a relaxation
#: over hundreds of taps; the thesis-size scale runs 300)
TAPS_NEEDED = 100
#: the small bed: a tube 6 d wide, 150 spheres (a quick check of the whole page)
SMALL_TUBE = {"n_particles": 150, "box": (0.12, 0.9, 0.12), "container_radius": 0.06}


@dataclasses.dataclass(frozen=True)
class Scale:
    realizations: int  #: realizations at each constant Gamma
    taps: int  #: taps per realization at each constant Gamma
    taps_per_step: int  #: taps at each Gamma of the ramp
    ramp_realizations: int  #: realizations of the ramp


#: the page's scale per bed: the thesis bed size as the issue of record asks (>= 2 x >= 300), and
#: the small bed. The ramp takes 3 realizations on the thesis bed (decided on 2026-12-25, before
#: the first realization's way down was run): its verdicts are paired differences over the
#: realizations, whose 95 % CI is t(0.975, n - 1) s / sqrt(n), 9.0 s with two (t = 12.7) and 2.5 s
#: with three (t = 4.30), so that two realizations could not resolve a difference of a few times
#: their spread; the fits at constant Gamma rank laws on the ensemble mean and keep 2.
SCALES = {"thesis": Scale(2, 300, 10, 3), "small": Scale(2, 12, 2, 2)}

#: the runs' options: tapdem's default relaxation, until the bulk is at rest (tpour the bound)
TUBE_OPTIONS = RunOptions()


def tube_scene(bed: str, inputs: str = "inputs") -> Scene:
    """The tube's scene (inputs/knight_tube.in, p = 20 as the file says: tapdem's protocol, not the
    thesis's); the small bed: 150 spheres in a tube 6 d wide."""
    if bed not in SCALES:
        raise InputError(f"bed: must be one of {', '.join(SCALES)}, got {bed!r}")
    scene = Scene.from_namelist(os.path.join(inputs, TUBE_INPUT))
    if scene.container != "cylinder":
        raise InputError(f"{os.path.join(inputs, TUBE_INPUT)}: contain must be 'cylinder' for the tube page")
    return scene.replace(**SMALL_TUBE) if bed == "small" else scene


def tube_specs(bed: str, *, inputs: str = "inputs", realizations: int | None = None, taps: int | None = None):
    """([constant-Gamma EnsembleSpec, ramp EnsembleSpec], Scale, Scene) of the page."""
    from ..ensemble import ensemble_spec

    if bed not in SCALES:
        raise InputError(f"bed: must be one of {', '.join(SCALES)}, got {bed!r}")
    sc = override_scale(SCALES[bed], realizations=realizations, ramp_realizations=realizations, taps=taps)
    scene = tube_scene(bed, inputs)
    const = ensemble_spec(scene, realizations=sc.realizations, taps=sc.taps, gammas=GAMMAS,
                          walls=(scene.lateral_walls,), directions=("vertical",), options=TUBE_OPTIONS)
    ramp = ensemble_spec(scene, realizations=sc.ramp_realizations, ramp=RAMP, taps_per_step=sc.taps_per_step,
                         walls=(scene.lateral_walls,), directions=("vertical",), options=TUBE_OPTIONS)
    return [const, ramp], sc, scene


# ====================================================================== the analysis


def _step_ends(case):
    """(ν of the ramp case, realizations x taps; [(Γ, the step's last tap), ...]; index of the top step)."""
    nu = np.asarray(case.values.get("solids_fraction", np.zeros((0, 0))), dtype=float)
    ends, t = [], 0
    for g, n in case.gamma_steps or ():
        t += n
        ends.append((g, t))
    peak = max(range(len(ends)), key=lambda k: ends[k][0]) if ends else -1
    return nu, ends, peak


def branch_table(case) -> list[dict]:
    """The ramp case's ν at the end of each step: for each Γ visited on the way up and again on the
    way down, per realization the bulk ν after the step's last tap; the paired difference down − up
    with its 95 % CI over the realizations (Student's t)."""
    nu, ends, peak = _step_ends(case)
    rows = []
    for k in range(peak + 1):
        g, t_up = ends[k]
        down = [e for e in ends[peak + 1:] if abs(e[0] - g) < 1e-9]
        up = nu[:, t_up - 1] if nu.shape[1] >= t_up else np.full(nu.shape[0], np.nan)
        if down and nu.shape[1] >= down[0][1]:
            dn = nu[:, down[0][1] - 1]
        else:
            dn = np.full(nu.shape[0], np.nan)
        rows.append({"gamma": g, "up": _ci(up), "down": _ci(dn), "diff": _ci(dn - up),
                     "tap_up": t_up, "tap_down": down[0][1] if down else None})
    return rows


def down_slope(case) -> tuple[float, float, int]:
    """dν/dΓ on the way down (the reversible branch): per realization the least-squares slope of ν
    at the end of each step of the way down against its Γ (the peak's step included), then mean ±
    95 % CI over the realizations."""
    nu, ends, peak = _step_ends(case)
    if not ends:
        return math.nan, math.nan, 0
    down = [(g, t) for g, t in ends[peak:] if t <= nu.shape[1]]
    if len(down) < 3:
        return math.nan, math.nan, 0
    g = np.array([d[0] for d in down])
    slopes = [np.polyfit(g, nu[r, [d[1] - 1 for d in down]], 1)[0] for r in range(nu.shape[0])
              if np.all(np.isfinite(nu[r, [d[1] - 1 for d in down]]))]
    return _ci(slopes)


def write_page(const_ens, ramp_ens, specs, sc, *, bed: str, out: str, source: str) -> str:
    """Write docs/reproduce/tube.md (or the small bed's) from the two ensembles; returns its path."""
    from ..analysis.fits import ensemble_sigma, fit_relaxation
    from .reproduce import NU_RESOLUTION, verdict_sign

    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "tube.md")
    const_cases = [c.name for c in specs[0].cases]
    ramp_name = specs[1].cases[0].name
    lines = ["# Tapdem beside the tube experiments (Knight et al. 1995; Nowak et al. 1997)", "",
             f"Generated by `tapdem reproduce tube{' --bed small' if bed == 'small' else ''}` from `{_portable(source)}`. "
             "What is modelled and why: `tapdem.studies.tube` (Knight's tube, 9.4 d wide, bed about 43.5 d; "
             "the thesis's spheres; full sine taps at 9.49 Hz, the experiments' 30 Hz scaled by "
             "sqrt(d) to these spheres; the tube moving with its floor). Every tap used tapdem's protocol, not "
             "the thesis's: p = 20 steps per collision and relaxation until the bulk is at rest, tpour the bound, "
             "the two knobs validated against the thesis protocol on the thesis bed with solid walls "
             "(docs/accuracy.md, \"Validation on the thesis bed\"); no thesis number is compared here.", "",
             "## The claims, from the thesis's summary (§1.2.2, §1.2.3)", "",
             "- Knight et al. 1995: the relaxation under discrete taps from the initial to an equilibrium state; "
             "the stretched exponential (KWW) fit well, the power law did not, and the logarithmic law "
             "(Eq. 1.3) fit better than the stretched exponential.",
             "- Nowak et al. 1997: from a loose bed, ν rises with Γ up to the densest state (the irreversible "
             "branch); decreasing Γ from there ν stays the same or increases (the reversible branch), and on "
             "the reversible branch ν falls as Γ rises.",
             "- The experiments' numbers are not in the thesis; none is compared here.", "",
             f"Scale: {sc.realizations} realizations × {sc.taps} taps at each Γ of {', '.join(map(str, GAMMAS))}; "
             f"the ramp Γ = {RAMP[0]:g} → {RAMP[1]:g} → {RAMP[0]:g} in steps of {RAMP[2]:g}, "
             f"{sc.taps_per_step} taps per step, {sc.ramp_realizations} realizations.", ""]
    lines += ["## Relaxation at constant Γ", "",
              "The ensemble mean ν(t) is fitted with the logarithmic law (`knight`, thesis Eq. 1.3 as docs/model.md "
              "D8 writes it), the stretched exponential (`kww`) and the power law (`power`), weighted by one pooled "
              "standard error (with 2–3 realizations a per-tap spread is too noisy to weigh taps by), and ranked "
              "by AIC; laws within ΔAIC < 2 of the best cannot be told apart (not resolved). A law whose fit does not "
              "converge gets no rank, and the row says why in the fit's words: where ν still rises at the last tap, "
              "the taps run do not fix the level a law approaches (ν∞ runs to the bound of its allowed range, 1). "
              "A τ beyond the taps fitted is flagged: it is the law's extrapolation, not a time the runs measured.", "",
              "| Γ | realizations | taps reached by all | ν after the pour | ν at the last of them | best law (AIC) | ΔAIC of the others | "
              "τ of the best law | verdict: log law best |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    taus = []
    curves = {}   # Gamma -> (the fitted taps, the best law's fit or None, its name): the figure's
    for name in const_cases:
        c = const_ens[name] if name in const_ens.cases else None
        g = next(cs.gamma for cs in specs[0].cases if cs.name == name)
        if c is None or c.taps.size < 10:
            lines.append(f"| {g:g} | {0 if c is None else len(c.seeds)} | {0 if c is None else c.taps.size} | — | — | "
                         "— | — | — | **not resolved** (fewer than 10 taps) |")
            continue
        nu = c.values["solids_fraction"]
        pour = _ci(c.pour.get("solids_fraction", np.full(nu.shape[0], np.nan)))
        # the taps every realization has reached (a campaign still running has one realization
        # ahead): the fit, the last tap's ν and the verdict's tap count are all taken over them
        common = _taps_reached_by_all(nu)
        taps_cell = f"{common}" + (f" (the longest: {c.taps.size})" if c.taps.size > common else "")
        last = _ci(nu[:, common - 1]) if common else (math.nan, math.nan)
        # the ensemble mean weighted by one pooled standard error (the rms over taps of the per-tap
        # ones): with 2-3 realizations a per-tap spread is itself too noisy to weigh taps by
        t, mean, sem = ensemble_sigma(c)
        if common:
            inside = t <= c.taps[common - 1]
            t, mean, sem = t[inside], mean[inside], sem[inside]
        if common < 10 or t.size < 10:   # a campaign still running
            lines.append(f"| {g:g} | {len(c.seeds)} | {taps_cell} | {_pm(*pour[:2])} | {_pm(*last[:2])} | — | — | "
                         f"— | **not resolved** ({common} taps reached by all {len(c.seeds)} realizations; "
                         "a fit needs 10) |")
            continue
        fit = fit_relaxation(t, mean, sigma=np.full(t.size, math.sqrt(float(np.mean(sem * sem)))),
                             laws=("knight", "kww", "power"), label=f"tube case {name}")
        best = fit.best
        delta = fit.delta
        others = ", ".join(f"{k} +{v:.1f}" for k, v in sorted(delta.items(), key=lambda kv: kv[1]) if k != best
                           and np.isfinite(v))
        tau = fit[best].params.get("tau", math.nan) if best else math.nan
        if not np.isfinite(tau):
            tau = math.nan
        span = float(t.max())   # the last tap fitted
        taus.append((g, tau, best, span))
        curves[g] = (t, fit[best] if best else None, best)
        if best is None:
            verdict = f"**not resolved** (no law converged: {_why_not(fit)})"
        elif common < TAPS_NEEDED:
            verdict = f"**not resolved** ({common} taps: a verdict on the laws needs {TAPS_NEEDED})"
        elif not fit["knight"].converged:
            # why, in the fit's own words (at a few hundred taps: nu_inf run to its bound, no saturation yet)
            why = _reason(fit["knight"])
            verdict = "**not resolved** (the log law did not converge" + (f": {why})" if why else ")")
        elif len(fit.indistinguishable) > 1 and "knight" in fit.indistinguishable:
            verdict = f"**not resolved** (within ΔAIC < 2: {', '.join(fit.indistinguishable)})"
        else:
            verdict = "**agrees**" if best == "knight" else f"**disagrees** ({best} by ΔAIC {delta['knight']:.1f})"
        lines.append(f"| {g:g} | {len(c.seeds)} | {taps_cell} | {_pm(*pour[:2])} | {_pm(*last[:2])} | {best or '—'} | "
                     f"{others or '—'} | {_tau_cell(tau, span)} | {verdict} |")
    shown = [(g, tau_, b, last) for g, tau_, b, last in taus if b is not None and np.isfinite(tau_)]
    lines += ["", "τ against Γ (the best law's τ, in taps): " +
              (", ".join(f"Γ = {g:g}: {_tau_cell(tau_, last)} ({b})" for g, tau_, b, last in shown)
               if shown else "—") + ".", ""]
    rows = branch_table(ramp_ens[ramp_name]) if ramp_name in ramp_ens.cases else []
    png = figure_tube(const_ens, [(c.name, c.gamma) for c in specs[0].cases], curves, rows,
                      os.path.join(out, "tube_nu.png"))
    lines += [f"![nu per tap in the tube, and the reversible branch]({os.path.basename(png)})", "",
              "One panel per Γ: thin lines, each realization (tap 0 is the poured bed); thick line and band, the "
              "ensemble mean and its 95 % CI (Student's t) over the taps every realization reached; dashed, the "
              "best law fitted to that mean. Last panel: ν at the end of each step of the ramp against Γ, up and "
              "down, mean ± 95 % CI over the realizations that reached it.", ""]
    lines += ["## The reversible branch", "",
              "ν at the end of each step of the ramp, on the way up and on the way down, mean ± 95 % CI over the "
              "realizations; down − up paired by realization. The claim \"stays the same or increases\" is "
              "`verdict_sign(..., claim='>=')` of the thesis pages: it disagrees where the whole CI of down − up "
              f"is below 0, agrees where it is wholly above 0 (ν increased), or no wider than ±{NU_RESOLUTION} "
              "(their ν resolution) and not below it (ν stayed the same), else it is not resolved.", "",
              "| Γ | ν up | ν down | down − up | verdict: down ≥ up |", "| --- | --- | --- | --- | --- |"]
    if ramp_name in ramp_ens.cases:
        case = ramp_ens[ramp_name]
        for r in branch_table(case):
            m, ci, n = r["diff"]
            v = ("— (the top of the ramp)" if r["tap_down"] is None else "**not resolved** (not reached)") if n == 0 else \
                "**" + verdict_sign(m, ci, claim=">=", resolution=NU_RESOLUTION)[0] + "**"
            lines.append(f"| {r['gamma']:g} | {_pm(*r['up'][:2])} | {_pm(*r['down'][:2])} | {_pm(m, ci)} | {v} |")
        m, ci, n = down_slope(case)
        v = "not resolved (fewer than 3 steps down)" if n == 0 else verdict_sign(-m, ci, claim=">")[0]
        lines += ["", f"On the way down ν falls as Γ rises (the reversible branch's slope dν/dΓ < 0): slope "
                      f"{_pm(m, ci)} per unit Γ over {n} realizations: **{v}**."]
    else:
        lines.append("| — | — | — | — | **not attempted** (no ramp runs) |")
    lines.append("")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
    return path


def _reason(law_fit) -> str:
    """Why a law's fit did not converge, in the fit's own words: the first clause of its
    :class:`~tapdem.analysis.fits.LawFit` message."""
    return law_fit.message.split(":")[0].strip()


def _why_not(fit) -> str:
    """:func:`_reason` for each law of ``fit`` (a :class:`~tapdem.analysis.fits.RelaxationFit`),
    laws with the same reason named together."""
    reasons: dict[str, list[str]] = {}
    for law, law_fit in fit.fits.items():
        reasons.setdefault(_reason(law_fit), []).append(law)
    return "; ".join(f"{', '.join(names)}: {why}" for why, names in reasons.items())


def _tau_cell(tau: float, span: float) -> str:
    """A fitted τ as the page gives it: flagged when it lies beyond ``span``, the last tap fitted,
    where no run measured the relaxation it describes."""
    if not np.isfinite(tau):
        return "—"
    return f"{tau:.3g}" + (f" (beyond the {span:g} taps fitted)" if tau > span else "")


def _taps_reached_by_all(nu) -> int:
    """How many taps, from the first, every realization (a row of ``nu``) has reached."""
    every = np.all(np.isfinite(nu), axis=0)
    return int(every.size if every.all() else np.argmax(~every))


def figure_tube(const_ens, cases, curves, rows, path) -> str:
    """ν against tap at each constant Γ (each realization, the mean with its 95 % CI over the taps
    every realization reached, the best law's fit) and the ramp's ν at each step's end against Γ,
    up and down; ``cases`` are (name, Γ), ``curves`` Γ -> (taps, LawFit or None, law name) and
    ``rows`` :func:`branch_table`'s."""
    from .reproduce import _plt

    plt = _plt()
    fig, axes = plt.subplots(1, len(cases) + 1, figsize=(3.4 * (len(cases) + 1), 3.3), squeeze=False)
    axes = axes[0]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (name, g) in enumerate(cases):
        ax, col = axes[k], colors[k % len(colors)]
        ax.set_title(f"Γ = {g:g}", fontsize=9)
        ax.set_xlabel("tap number")
        ax.grid(True, alpha=0.3)
        c = const_ens[name] if name in const_ens.cases else None
        if c is None or not len(c.seeds):
            ax.text(0.5, 0.5, "no runs yet", ha="center", va="center", transform=ax.transAxes)
            continue
        nu = np.asarray(c.values["solids_fraction"], dtype=float)
        pour = np.asarray(c.pour.get("solids_fraction", np.full(nu.shape[0], np.nan)), dtype=float)
        taps = np.concatenate([[0], np.asarray(c.taps, dtype=float)])
        vals = np.column_stack([pour, nu])
        for r in range(vals.shape[0]):
            ax.plot(taps, vals[r], color=col, alpha=0.35, linewidth=0.8)
        lo, hi = np.nanmin(vals), np.nanmax(vals)   # the realizations set the scale, not the CI band
        ax.set_ylim(lo - 0.1 * (hi - lo) - 1e-3, hi + 0.1 * (hi - lo) + 1e-3)
        n = _taps_reached_by_all(nu)
        if n and vals.shape[0] > 1:   # the pour (tap 0), then the ensemble's statistics over those taps
            mean = np.concatenate([[np.mean(pour)], c.mean["solids_fraction"][:n]])
            ci = np.concatenate([[_ci(pour)[1]], c.ci95["solids_fraction"][:n]])
            ax.plot(taps[:n + 1], mean, color=col, linewidth=1.8, label="mean")
            ax.fill_between(taps[:n + 1], mean - ci, mean + ci, color=col, alpha=0.2, linewidth=0)
        t, fit, law = curves.get(g, (None, None, None))
        if fit is not None and t is not None and t.size:
            ax.plot(t, fit(t), color="k", linestyle="--", linewidth=1, label=f"{law} fit")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, loc="lower right")
    axes[0].set_ylabel(r"bulk solids fraction $\nu$")
    ax = axes[-1]
    for key, style, label in (("up", "o-", "Γ rising"), ("down", "s--", "Γ falling")):
        pts = [(r["gamma"], r[key][0], r[key][1]) for r in rows if np.isfinite(r[key][0])]
        if pts:
            g, m, ci = (np.array(v) for v in zip(*pts))
            ax.errorbar(g, m, yerr=np.where(np.isfinite(ci), ci, 0.0), fmt=style, markersize=3, capsize=2,
                        linewidth=1, label=label)
    if not rows:
        ax.text(0.5, 0.5, "no ramp runs yet", ha="center", va="center", transform=ax.transAxes)
    ax.set_title("the ramp: ν at each step's end", fontsize=9)
    ax.set_xlabel("Γ")
    ax.grid(True, alpha=0.3)
    if rows:
        ax.legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_selection(specs, args) -> list:
    """The specs ``tapdem reproduce tube`` runs: all of them, or only the ``--cases`` and ``--seeds``
    given (as for the thesis chapters, tapdem.studies.reproduce.select_cases; the page still covers
    every case). The chapters' own knobs are refused, naming themselves: the tube has no branches
    (``--then-taps``) and no Γ sweep apart from its cases (``--sweep-taps``); ``--to-state`` is
    refused before (tapdem.studies.reproduce.main)."""
    for flag, name in (("--then-taps", "then_taps"), ("--sweep-taps", "sweep_taps")):
        if getattr(args, name, None) is not None:
            raise InputError(f"{flag}: only for Chapter 3 (chapter3), not the tube")
    return select_cases(specs, getattr(args, "cases", None), getattr(args, "seeds", None))


def main(args) -> int:
    """``tapdem reproduce tube [--bed small] [--realizations R] [--taps N] [--cases ...] [--seeds ...]
    [--no-run] [--keep]``."""
    from ..ensemble import MANIFEST_NAME, open_ensemble

    bed = "small" if getattr(args, "reduced", False) else (args.bed or "thesis")
    specs, sc, scene = tube_specs(bed, inputs=args.inputs, realizations=args.realizations, taps=args.taps)
    to_run = run_selection(specs, args)
    work = os.path.join(args.runs, "tube" if bed == "thesis" else "tube-small")
    kept = os.path.join(args.kept, "tube")
    if args.keep and bed != "thesis":
        raise InputError("--keep: only the thesis-size tube is kept (--bed thesis)")
    failed = run_and_keep("tube", specs, to_run, work, kept, args, scale=tube_specs(bed, inputs=args.inputs)[0],
                          seed=bed == "thesis")
    if args.no_pages:
        return 4 if failed else 0
    from_kept = bed == "thesis" and (args.keep or args.no_run) and os.path.isfile(os.path.join(kept, MANIFEST_NAME))
    source = kept if from_kept else work
    ens = open_ensemble(source, refresh=args.no_run and not from_kept)
    out = args.out or (os.path.join("docs", "reproduce") if bed == "thesis" else os.path.join("docs", "reproduce", "small"))
    print(write_page(ens, ens, specs, sc, bed=bed, out=out, source=source))
    return 4 if failed else 0
