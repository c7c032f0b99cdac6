"""``tapdem study accuracy``: what each speed knob costs in accuracy, measured (docs/accuracy.md).

Knobs studied here:

* steps per collision p (``ntcol``, thesis Eq. 2.10): error of the restitution coefficient and of
  the contact duration for pair and floor impacts (against the exact results of docs/model.md §2),
  the energy drift of an elastic, frictionless bed, the largest overlap in a tapped bed, and the
  compute time per tap;
* the search distance (``search``, the Verlet skin): table rebuilds, pairs in the table and compute
  time during a tap, with an O(N^2) audit at every check that no contact is ever missed.

and, on small ensembles (tapdem.ensemble): ensemble nu after a fixed number of taps at each p against
the p = 80 ensemble, and ensemble nu(tap) and MSD of relaxation until rest against fixed tpour; and,
on the thesis bed, where relaxation until rest (of every sphere, or of the bulk region only:
``RelaxPolicy.rest_region``) ends each tap, against the end of the fixed tpour along the same
trajectory.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..scene import THESIS_KNOBS, Scene
from ..simulation import ALL_AT_REST, THESIS_RELAX, RelaxPolicy, Simulation

__all__ = ["impact", "energy_drift", "tapped_bed", "search_study", "p_ensemble_study", "relax_ensemble_study",
           "rest_stop_study", "write_accuracy_page", "P_VALUES"]

#: the steps-per-collision values of the study, from 10 to twice the thesis's 40
P_VALUES = (10, 15, 20, 30, 40, 60, 80)
#: where within a step the impacts start (fractions of the approach per step)
PHASES = (0.05, 0.2, 0.35, 0.5, 0.65, 0.8, 0.95)
R = 0.01
_FREE = dict(gravity=(0.0, 0.0, 0.0), friction=0.0, wall_friction=0.0)
#: the base of these studies' small beds: the thesis scene at its p = 40 (each knob is priced
#: against the thesis protocol, whatever Scene()'s default p is; the thesis bed itself is
#: tapdem.studies.bench.BENCH_BED)
_THESIS = Scene(**THESIS_KNOBS)


@dataclass(frozen=True)
class Impact:
    p: int
    kind: str  #: "pair" or "floor"
    v0: float
    restitution: float  #: measured
    restitution_exact: float
    duration: float  #: measured force-active contact time [s]
    duration_exact: float  #: (pi/2)(1 + e) sqrt(m*/k1) [s]
    max_overlap: float  #: [m]
    max_overlap_exact: float  #: v0 sqrt(m*/k1) [m]


def _stable(p: int, **changes) -> Scene | None:
    """The scene at p, or None where the validator refuses it (p below the stability limit)."""
    from ..errors import InputError

    try:
        return Scene(**_FREE, **changes).replace(steps_per_collision=p)
    except InputError:
        return None


def impact(p: int, kind: str = "pair", v0: float = 0.3, phase: float = 0.37) -> Impact | None:
    """One head-on pair impact or one floor impact at approach speed v0 with steps per collision p;
    the contact starts at fraction ``phase`` of a step. None when the scene is refused at this p."""
    scene = _stable(p, n_particles=2 if kind == "pair" else 1)
    if scene is None:
        return None
    dt = scene.dt
    if kind == "pair":
        e, k1, mstar = scene.restitution, scene.normal_stiffness, scene.mass() / 2
        pos = np.array([[0.10, 0.5, 0.12], [0.10 + 2 * R + phase * v0 * dt, 0.5, 0.12]])
        vel = np.array([[v0 / 2, 0, 0], [-v0 / 2, 0, 0]])
    else:
        e, k1, mstar = scene.wall_restitution, scene.wall_normal_stiffness, scene.mass()
        pos = np.array([[0.12, R + phase * v0 * dt, 0.12]])
        vel = np.array([[0.0, -v0, 0.0]])
    tc = 0.5 * math.pi * (1 + e) * math.sqrt(mstar / k1)
    sim = Simulation(scene, pos, vel)
    steps_on, max_ov = 0, 0.0
    for _ in range(int(3 * tc / dt) + 5):
        sim.step(1)
        if np.any(sim.forces != 0.0):
            steps_on += 1
        max_ov = max(max_ov, sim.scalars()["max_overlap"])
    v = sim.velocities
    if kind == "pair":
        e_num = (v[1, 0] - v[0, 0]) / v0
    else:
        e_num = v[0, 1] / v0
    sim.close()
    return Impact(p, kind, v0, float(e_num), e, steps_on * dt, tc, max_ov, v0 * math.sqrt(mstar / k1))


def energy_drift(p: int, n_steps: int = 20000) -> float | None:
    """Relative drift |E(end) - E(0)| / E_kin(0) of 64 elastic, frictionless spheres colliding in a
    periodic box without gravity, over n_steps (None where p is refused)."""
    scene = _stable(p, n_particles=64, restitution=1.0, wall_restitution=1.0, box=(0.12, 0.12, 0.12))
    if scene is None:
        return None
    rng = np.random.default_rng(1)
    g = (np.arange(4) + 0.5) * 0.03
    pos = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    vel = rng.normal(0, 0.3, size=(64, 3))
    sim = Simulation(scene, pos, vel)
    s0 = sim.scalars()
    e0 = s0["kinetic_energy"] + s0["elastic_energy"]
    sim.step(n_steps)
    s1 = sim.scalars()
    sim.close()
    return abs(s1["kinetic_energy"] + s1["elastic_energy"] - e0) / s0["kinetic_energy"]


def _small_bed(**changes) -> Scene:
    base = dict(n_particles=144, box=(0.12, 0.6, 0.12), settle_time=1.5, relaxation_time=0.3)
    return _THESIS.replace(**{**base, **changes})


def tapped_bed(p: int, seed: int = 3, taps: int = 2) -> dict | None:
    """A 144-sphere bed poured and tapped at Gamma = 3 with steps per collision p: the largest overlap
    seen (fraction of R), nu after the taps, and compute seconds per tap."""
    from ..errors import InputError

    try:
        scene = _small_bed(steps_per_collision=p)
    except InputError:                          # p below the stability limit: refused up front
        return None
    sim = Simulation(scene)
    sim.pour(seed=seed)
    recs = [sim.tap(relax=THESIS_RELAX) for _ in range(taps)]
    sim.close()
    return {"p": p, "max_overlap": max(r.max_overlap for r in recs), "nu": recs[-1].solids_fraction,
            "seconds_per_tap": float(np.median([r.wall_seconds for r in recs])),
            "steps_per_tap": recs[-1].steps}


def search_study(search: float, seed: int = 3, audit_every: int = 200) -> dict:
    """One Gamma = 3 tap of the 144-sphere bed with Verlet skin `search` [m]: rebuilds, mean pairs in
    the table, compute seconds, and contacts missed by the table (O(N^2) audit every
    `audit_every` steps; must be 0)."""
    scene = _small_bed(search_distance=search)
    sim = Simulation(scene)
    sim.pour(seed=seed)
    sim.begin_tap(relax=THESIS_RELAX)
    missed, audits, pairs, seconds = 0, 0, [], 0.0
    done = False
    while not done:
        t0 = time.perf_counter()
        done = sim.advance(audit_every)
        seconds += time.perf_counter() - t0
        m, _ = sim.check_neighbour_table()
        missed += m
        audits += 1
        pairs.append(sim.scalars()["table_pairs"])
    rec = sim.finish()
    sim.close()
    return {"search": search, "rebuilds": int(rec.table_rebuilds), "pairs": float(np.mean(pairs)),
            "seconds": seconds, "missed": missed, "audits": audits}


def _ensemble(scene: Scene, out: str, realizations: int, taps: int, options=None):
    """One case of ``realizations`` x ``taps``; ``options`` by default the thesis protocol (fixed tpour),
    against which every knob of this study is measured."""
    from ..ensemble import ensemble_spec, open_ensemble, run_ensemble
    from ..experiment import RunOptions

    options = RunOptions(relax=THESIS_RELAX) if options is None else options
    spec = ensemble_spec(scene, realizations=realizations, taps=taps, options=options)
    report = run_ensemble(spec, out, progress_every=1e9)
    if not report.ok:
        raise RuntimeError(f"study ensemble {out}: some realizations failed")
    ens = open_ensemble(out)
    return ens[ens.cases[0]]


def p_ensemble_study(root, ps=(15, 20, 40, 80), realizations: int = 6, taps: int = 10) -> list[dict]:
    """Ensembles of the 144-sphere bed at each p (seeds 1..R, Gamma = 3, tpour = 0.3 s): nu after
    `taps` taps against the p = 80 ensemble, with the 95 % CIs, and the compute time per tap."""
    rows, ref = [], None
    cases = {p: _ensemble(_small_bed(steps_per_collision=p, seed=1), f"{root}/p{p}", realizations, taps)
             for p in sorted(ps, reverse=True)}
    ref = cases[max(ps)]
    for p in sorted(ps):
        c = cases[p]
        nu, ci = c.mean["solids_fraction"][-1], c.ci95["solids_fraction"][-1]
        nu_ref, ci_ref = ref.mean["solids_fraction"][-1], ref.ci95["solids_fraction"][-1]
        rows.append({"p": p, "nu": nu, "ci": ci, "diff": nu - nu_ref, "diff_ci": math.hypot(ci, ci_ref),
                     "seconds_per_tap": float(np.nanmean(c.mean["wall_seconds"])), "n": int(c.count["solids_fraction"][-1])})
    return rows


#: the deeper bed of the bulk-rest ensembles: a quarter of the thesis bed's cross-section (6 d x 6 d),
#: its depth (864 = 3456 / 4 spheres), so that it has a free surface with spheres rolling on it
MID_BED = dict(n_particles=864, box=(0.12, 0.96, 0.12), settle_time=1.5, relaxation_time=0.52)


def relax_ensemble_study(root, realizations: int = 8, taps: int = 15, scene: Scene | None = None,
                         policy: RelaxPolicy | None = None, name: str = "rest") -> dict:
    """Fixed tpour (0.52 s) against relaxation until rest (0.52 s the bound; ``policy``, by default
    every sphere at rest), same seeds: ensemble nu(tap) and thesis MSD_y per tap, whether their
    difference lies within the combined 95 % CI at each tap, and the speed-up in steps and in
    compute time. ``scene``: by default the 144-sphere bed."""
    from ..experiment import RunOptions

    scene = _small_bed(relaxation_time=0.52, seed=1, msd=True) if scene is None else scene
    policy = ALL_AT_REST if policy is None else policy
    fixed = _ensemble(scene, f"{root}/fixed-{name}", realizations, taps)
    rest = _ensemble(scene, f"{root}/{name}", realizations, taps, options=RunOptions(relax=policy))
    out = {"realizations": realizations, "taps": taps}
    for q in ("solids_fraction", "msd_y"):
        d = rest.mean[q] - fixed.mean[q]
        ci = np.hypot(rest.ci95[q], fixed.ci95[q])
        out[q] = {"within": int(np.sum(np.abs(d) <= ci)), "max_abs_diff": float(np.max(np.abs(d))),
                  "fixed_last": float(fixed.mean[q][-1]), "rest_last": float(rest.mean[q][-1]),
                  "fixed_ci_last": float(fixed.ci95[q][-1]), "rest_ci_last": float(rest.ci95[q][-1])}
    out["steps_ratio"] = float(np.nanmean(fixed.mean["steps"]) / np.nanmean(rest.mean["steps"]))
    out["seconds_ratio"] = float(np.nanmean(fixed.mean["wall_seconds"]) / np.nanmean(rest.mean["wall_seconds"]))
    out["rest_fraction"] = float(np.nanmean(rest.mean["at_rest"]))
    out["relax_time_rest"] = float(np.nanmean(rest.mean["relax_time"]))
    return out


def rest_stop_study(taps: int = 6, region: float = 0.8, small: bool = False, log=print) -> list[dict]:
    """Where relaxation until rest ends a tap, and what stopping there leaves out, on the settled
    thesis bed of tapdem bench (``small``: the 144-sphere bed, for a quick look).

    Each tap starts from the end of the previous tap's full fixed tpour, so the taps follow the
    thesis protocol. From the same start it is relaxed (a) until every sphere is at rest and
    (b) until the spheres of the lowest ``region`` of the fill height (and the one setting the fill
    height) are at rest; (b) then goes on to the end of tpour. Because (b) and the fixed relaxation
    are one trajectory, the difference of nu between the stop and the end of tpour, and how far the
    spheres of the measuring region move after the stop, are exactly what that stop leaves out.
    Compute time is process CPU time.
    """
    from ..analysis import bulk_packing
    from .bench import BENCH_BED, settled_bed

    if small:
        scene = _small_bed(relaxation_time=0.52)
        sim = Simulation(scene)
        sim.pour(seed=3)
    else:
        scene = BENCH_BED
        sim = Simulation(scene, settled_bed(scene, log=log))
        sim.step(int(round(0.3 / sim.dt)))
    d = 2.0 * float(np.max(sim.radii))
    rows = []
    for k in range(taps):
        arrays, meta = sim.checkpoint()
        t0 = time.process_time()
        rec_all = sim.tap(relax=ALL_AT_REST)
        cpu_all = time.process_time() - t0
        sim.close()
        sim = Simulation.restore(scene, arrays, meta)
        t0 = time.process_time()
        rec = sim.tap(relax=RelaxPolicy(mode="rest", rest_region=region))
        cpu_bulk = time.process_time() - t0
        stop = sim.unwrapped_positions
        t1 = time.process_time()
        sim.step(max(0, int(round((scene.relaxation_time - rec.relax_time) / sim.dt))))
        cpu_fixed = cpu_bulk + time.process_time() - t1
        end = sim.unwrapped_positions
        bp = bulk_packing(end, sim.radii, scene.box, area=None if scene.container == "box" else scene.cross_section,
                          floor=scene.floor_base)
        low = stop[:, 1] <= 0.8 * bp.fill_height
        moved = np.linalg.norm(end - stop, axis=1)[low] / d
        rows.append({"tap": k + 1, "stop_all": rec_all.relax_time, "rest_all": bool(rec_all.at_rest),
                     "stop_bulk": rec.relax_time, "rest_bulk": bool(rec.at_rest),
                     "dnu_all": rec_all.solids_fraction - bp.solids_fraction,
                     "dnu_bulk": rec.solids_fraction - bp.solids_fraction,
                     "moved_max": float(moved.max()), "cpu_fixed": cpu_fixed, "cpu_all": cpu_all, "cpu_bulk": cpu_bulk})
        log(f"rest stop, tap {k + 1}: every sphere {rec_all.relax_time:.3f} s, bulk {rec.relax_time:.3f} s")
    sim.close()
    return rows


def write_accuracy_page(path, quick: bool = False, log=print, ensembles_dir: str | None = None) -> None:
    """Run the study and write docs/accuracy.md (with its figures beside it in docs/figures/)."""
    from pathlib import Path

    out = Path(path)
    figdir = out.parent / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    ps = (10, 20, 40, 80) if quick else P_VALUES
    phases = (0.1, 0.5, 0.9) if quick else PHASES
    rows = []
    for p in ps:
        for kind in ("pair", "floor"):
            imps = [impact(p, kind, phase=ph) for ph in phases]
            rows.append((p, kind, None if imps[0] is None else imps))
            log(f"p = {p}, {kind}: {'refused' if imps[0] is None else 'done'}")
    drift = {p: energy_drift(p, 4000 if quick else 20000) for p in ps}
    beds = {p: tapped_bed(p, taps=1 if quick else 2) for p in ps}
    searches = (0.002, 0.004, 0.008, 0.016) if not quick else (0.002, 0.008)
    sstudy = [search_study(s) for s in searches]
    lines = [
        "# Accuracy and stability",
        "",
        "Made by `tapdem study accuracy` (python/tapdem/studies/study.py)" + (" in its --quick form" if quick else "")
        + "; regenerate it with that command. Every number is measured by that run, on one core of the "
        "machine it ran on (timings are single runs on a shared machine: compare them within a table).",
        "",
        "The ensemble comparisons (p against p = 80; relaxation until rest against the fixed tpour) use small "
        "ensembles of a 144-sphere bed (an 864-sphere bed for relaxation until the bulk is at rest): they show "
        "the size of the effects at this scale, with their confidence intervals, not the thesis bed's. The thesis "
        "bed's own knob ensembles are the section 'Validation on the thesis bed' below (`tapdem study accuracy "
        "--thesis-bed`).",
        "",
        "## Steps per collision p: impacts",
        "",
        "Head-on pair impact and floor impact at 0.3 m/s, thesis contact law (e = 0.9, k1 = 2.8e5 N/m, "
        "k1b = 2.8e6 N/m). The error depends on where within a step the contact starts, so each impact is "
        "run with the contact starting at several fractions of a step (" + ", ".join(f"{x:g}" for x in phases)
        + ") and the mean and largest |error| are given. The contact duration is counted in whole steps "
        "(steps with a non-zero force), so its error cannot fall below about one step, 1/(1.06 p). "
        "Exact values from docs/model.md §2 (exact binary collision). "
        "'refused': the scene validator rejects that p (below the stability limit). The impact scenes are "
        "frictionless, so their stiffest mode is the normal spring and p = 10 is accepted; with the thesis's "
        "friction the floor's tangential spring is stiffer and p >= 13 is needed (the tapped bed below).",
        "",
        "| p | impact | restitution error, mean / max | contact duration error, mean / max | max overlap error, max |",
        "| --- | --- | --- | --- | --- |",
    ]

    def errs(imps):
        e = np.array([abs(i.restitution - i.restitution_exact) for i in imps])
        d = np.array([abs(i.duration / i.duration_exact - 1) for i in imps])
        o = np.array([abs(i.max_overlap / i.max_overlap_exact - 1) for i in imps])
        return e, d, o

    for p, kind, imps in rows:
        if imps is None:
            lines.append(f"| {p} | {kind} | refused | | |")
        else:
            e, d, o = errs(imps)
            lines.append(f"| {p} | {kind} | {e.mean():.1e} / {e.max():.1e} | {d.mean():.1e} / {d.max():.1e} | "
                         f"{o.max():.1e} |")
    lines += ["", "## Steps per collision p: energy, overlap, cost", "",
              "Energy drift: 64 elastic (e = 1), frictionless spheres colliding in a periodic box without "
              "gravity, |E(end) - E(0)| / KE(0). Tapped bed: 144 spheres (6 d x 6 d, periodic) poured "
              "(seed 3) and tapped at Gamma = 3, tpour = 0.3 s: largest overlap seen at the checks, "
              "compute seconds per tap (one core, median).", "",
              "| p | energy drift | max overlap in the tapped bed (/R) | seconds per tap | steps per tap |",
              "| --- | --- | --- | --- | --- |"]
    for p in ps:
        d, b = drift[p], beds[p]
        if d is None or b is None:
            lines.append(f"| {p} | refused | | | |")
        else:
            lines.append(f"| {p} | {d:.2e} | {b['max_overlap']:.2e} | {b['seconds_per_tap']:.2f} | {b['steps_per_tap']} |")
    lines += ["", "## Search distance (Verlet skin)", "",
              "One Gamma = 3 tap of the poured 144-sphere bed, p = 40. Contacts missed: an O(N^2) search "
              "compared with the table and wall lists every 200 steps of the tap; it must be 0 at every "
              "setting (the trigger rule of thesis 2.4 guarantees it).", "",
              "| search [m] | search / d | rebuilds in the tap | mean pairs in the table | compute seconds | contacts missed (audits) |",
              "| --- | --- | --- | --- | --- | --- |"]
    for s in sstudy:
        lines.append(f"| {s['search']:.3f} | {s['search'] / 0.02:.2f} | {s['rebuilds']} | {s['pairs']:.0f} | "
                     f"{s['seconds']:.2f} | {s['missed']} ({s['audits']}) |")
    # figure: restitution and contact-duration errors against p
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    for kind, mk in (("pair", "o"), ("floor", "s")):
        pts = [(p, errs(imps)) for p, k, imps in rows if k == kind and imps is not None]
        ax[0].loglog([p for p, _ in pts], [e.mean() for _, (e, d, o) in pts], mk + "-", label=f"{kind}, mean")
        ax[0].loglog([p for p, _ in pts], [e.max() for _, (e, d, o) in pts], mk + ":", label=f"{kind}, max")
        ax[1].loglog([p for p, _ in pts], [d.mean() for _, (e, d, o) in pts], mk + "-", label=f"{kind}, mean")
        ax[1].loglog([p for p, _ in pts], [d.max() for _, (e, d, o) in pts], mk + ":", label=f"{kind}, max")
    ax[0].set_ylabel("|e measured - e|")
    ax[1].set_ylabel("|contact duration / exact - 1|")
    for a in ax:
        a.set_xlabel("steps per collision p")
        a.set_xticks(list(ps)); a.set_xticklabels([str(p) for p in ps]); a.minorticks_off()
        a.grid(True, alpha=0.3); a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(figdir / "accuracy_p.png", dpi=110)
    plt.close(fig)
    lines[lines.index("## Steps per collision p: energy, overlap, cost"):
          lines.index("## Steps per collision p: energy, overlap, cost")] = [
        "![restitution and contact-duration errors against p](figures/accuracy_p.png)", ""]
    # ensembles: p against p = 80, and relaxation until rest against fixed tpour
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        root = ensembles_dir or tmp
        log("ensembles over p ...")
        prow = p_ensemble_study(root, ps=(20, 80) if quick else (15, 20, 40, 80),
                                realizations=3 if quick else 6, taps=4 if quick else 10)
        log("ensembles fixed against rest ...")
        rel = relax_ensemble_study(root, realizations=3 if quick else 8, taps=4 if quick else 15)
        log("ensembles fixed against bulk rest, 864 spheres ...")
        mid = _THESIS.replace(**MID_BED, seed=1, msd=True)
        bulk = relax_ensemble_study(root, realizations=2 if quick else 8, taps=3 if quick else 12, scene=mid,
                                    policy=RelaxPolicy(mode="rest", rest_region=0.8), name="bulk")
    lines += ["", "## Steps per collision p: ensembles", "",
              f"Ensembles of the 144-sphere bed (seeds 1-{prow[0]['n']}, Gamma = 3, tpour = 0.3 s) at each p, on a "
              "local Dask cluster of two single-process workers: nu after the last tap, and its difference from "
              "the p = 80 ensemble, each with the half-width of its 95 % confidence interval (Student's t; for the "
              "difference the two half-widths added in quadrature).", "",
              "| p | nu after the last tap | difference from p = 80 | compute seconds per tap |",
              "| --- | --- | --- | --- |"]
    for r in prow:
        lines.append(f"| {r['p']} | {r['nu']:.4f} ± {r['ci']:.4f} | {r['diff']:+.4f} ± {r['diff_ci']:.4f} | "
                     f"{r['seconds_per_tap']:.2f} |")
    sf, my = rel["solids_fraction"], rel["msd_y"]
    lines += ["", "## Relaxation until rest against the fixed tpour", "",
              f"Two ensembles of the 144-sphere bed with the same seeds (1-{rel['realizations']}), "
              f"{rel['taps']} taps at Gamma = 3: the thesis's fixed tpour = 0.52 s, and relaxation until rest "
              "(RelaxPolicy(mode='rest'), 0.52 s the bound).", "",
              "| quantity | fixed | until rest | taps where the difference is within the combined 95 % CI |",
              "| --- | --- | --- | --- |",
              f"| nu after the last tap | {sf['fixed_last']:.4f} ± {sf['fixed_ci_last']:.4f} | "
              f"{sf['rest_last']:.4f} ± {sf['rest_ci_last']:.4f} | {sf['within']} of {rel['taps']} |",
              f"| thesis MSD_y of the last tap x 1e7 / d | {my['fixed_last'] / 0.02 * 1e7:.2f} ± "
              f"{my['fixed_ci_last'] / 0.02 * 1e7:.2f} | {my['rest_last'] / 0.02 * 1e7:.2f} ± "
              f"{my['rest_ci_last'] / 0.02 * 1e7:.2f} | {my['within']} of {rel['taps']} |", "",
              f"Until rest: {100 * rel['rest_fraction']:.0f} % of the relaxations ended at rest, after "
              f"{rel['relax_time_rest']:.3f} s on average; {rel['steps_ratio']:.2f} times fewer steps and "
              f"{rel['seconds_ratio']:.2f} times less compute time per tap than the fixed relaxation."]
    sf, my = bulk["solids_fraction"], bulk["msd_y"]
    lines += ["", "The same comparison for relaxation until the bulk is at rest (RelaxPolicy(mode='rest', "
              "rest_region=0.8): the spheres of the lowest 0.8 of the fill height and the sphere setting it; "
              "docs/protocol.md), on a bed with the thesis bed's depth and a quarter of its cross-section "
              f"(864 spheres, 6 d x 6 d, periodic), seeds 1-{bulk['realizations']}, {bulk['taps']} taps at "
              "Gamma = 3. On the 144-sphere bed the two rest criteria stop at the same step.", "",
              "| quantity | fixed | until the bulk is at rest | taps where the difference is within the combined "
              "95 % CI |", "| --- | --- | --- | --- |",
              f"| nu after the last tap | {sf['fixed_last']:.4f} ± {sf['fixed_ci_last']:.4f} | "
              f"{sf['rest_last']:.4f} ± {sf['rest_ci_last']:.4f} | {sf['within']} of {bulk['taps']} |",
              f"| thesis MSD_y of the last tap x 1e7 / d | {my['fixed_last'] / 0.02 * 1e7:.2f} ± "
              f"{my['fixed_ci_last'] / 0.02 * 1e7:.2f} | {my['rest_last'] / 0.02 * 1e7:.2f} ± "
              f"{my['rest_ci_last'] / 0.02 * 1e7:.2f} | {my['within']} of {bulk['taps']} |", "",
              f"Until the bulk is at rest: {100 * bulk['rest_fraction']:.0f} % of the relaxations ended at rest, "
              f"after {bulk['relax_time_rest']:.3f} s on average; {bulk['steps_ratio']:.2f} times fewer steps and "
              f"{bulk['seconds_ratio']:.2f} times less compute time per tap than the fixed relaxation."]
    log("where relaxation until rest stops, thesis bed ...")
    stops = rest_stop_study(taps=2 if quick else 6, small=quick, log=log)
    n_bed = 144 if quick else 3456
    lines += ["", "## Where relaxation until rest ends a tap", "",
              f"The {n_bed}-sphere {'bed' if quick else 'thesis bed (the settled bed of tapdem bench)'}, "
              f"{len(stops)} consecutive Gamma = 3 taps, each from the end of the previous tap's full fixed "
              "tpour = 0.52 s. From the same start each tap is relaxed until every sphere is at rest "
              "(RelaxPolicy(mode='rest')), and until the bulk is at rest (rest_region = 0.8: the spheres of the "
              "lowest 0.8 of the fill height, where nu is measured, and the sphere setting the fill height); "
              "the second then goes on to the end of tpour. The stop and the fixed relaxation are one "
              "trajectory, so 'nu at the stop - nu at tpour' is exactly what stopping leaves out of the tap. "
              "Relaxation times are from the end of the floor's motion; compute time is CPU time of one "
              "tap cycle.", "",
              "| tap | every sphere: stop [s] | nu at stop - nu at tpour | bulk: stop [s] | nu at stop - nu at "
              "tpour | largest move after the bulk stop (d), measuring region | CPU s: fixed / every sphere / "
              "bulk |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in stops:
        lines.append(f"| {r['tap']} | {r['stop_all']:.3f}{'' if r['rest_all'] else ' (bound)'} | "
                     f"{r['dnu_all']:+.1e} | {r['stop_bulk']:.3f}{'' if r['rest_bulk'] else ' (bound)'} | "
                     f"{r['dnu_bulk']:+.1e} | {r['moved_max']:.3f} | {r['cpu_fixed']:.1f} / {r['cpu_all']:.1f} / "
                     f"{r['cpu_bulk']:.1f} |")
    cf, ca, cb = (sum(r[k] for r in stops) for k in ("cpu_fixed", "cpu_all", "cpu_bulk"))
    lines += ["", f"Taps per hour of CPU time over these taps: {3600 * len(stops) / cf:.0f} fixed, "
              f"{3600 * len(stops) / ca:.0f} until every sphere is at rest (x{cf / ca:.2f}), "
              f"{3600 * len(stops) / cb:.0f} until the bulk is at rest (x{cf / cb:.2f}). The largest |nu at stop "
              f"- nu at tpour| is {max(abs(r['dnu_all']) for r in stops):.1e} (every sphere) and "
              f"{max(abs(r['dnu_bulk']) for r in stops):.1e} (bulk). Whether the later taps' statistics "
              "change (the next tap starts from a bed that has not finished its tpour) is the ensemble "
              "question of the section above, answered there on smaller beds (144 and 864 spheres)."]
    write_generated_part(out, lines)
    log(f"wrote {out}")


def write_generated_part(path, lines: list[str]) -> None:
    """Write ``lines`` as the part of the page ``path`` above :data:`END_MARK`, keeping what follows it."""
    from pathlib import Path

    out = Path(path)
    kept = ""
    if out.exists():
        old = out.read_text()
        if END_MARK in old:
            kept = old.split(END_MARK, 1)[1]
    out.write_text("\n".join(lines) + "\n\n" + END_MARK + kept)


#: docs/accuracy.md below this line is kept as it is when the study regenerates the part above:
#: the section "Validation on the thesis bed", which `tapdem study accuracy --thesis-bed` writes
#: between its own markers (tapdem.studies.study_thesis), and the sections written by hand (the stability
#: section backed by tests/test_stability.py)
END_MARK = "<!-- end of the part generated by tapdem study accuracy -->"
