"""Figures from run files and ensembles, one function per figure kind (the thesis figure set).

Each function takes its data (an open run from :func:`tapdem.open_run` or a path; an ensemble
case of :func:`tapdem.open_ensemble`; or an analysis result), draws on ``ax`` (a new figure if
None) and returns the Axes (an array of Axes for the multi-panel figures), so the plotted data
can be checked. matplotlib is imported only when drawing. Lengths are plotted in sphere diameters
d (the mean diameter of the run), as in the thesis. The catalogue, with the thesis figure each
one reproduces, is in docs/analysis.md; :func:`write_figures` writes all that apply to a file.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import numpy as np

from .errors import InputError

__all__ = [
    "plot_solids_fraction",
    "plot_ensemble_solids_fraction",
    "plot_nu_vs_gamma",
    "plot_local_nu_histogram",
    "plot_projection",
    "plot_particle_track",
    "plot_msd",
    "plot_bulk_movement",
    "plot_final_nu_vs_bulk_movement",
    "plot_fits",
    "plot_plateaus",
    "plot_order",
    "plot_bond_order_map",
    "write_figures",
    "write_ensemble_figures",
]

#: colour range of the local solids fraction (thesis Fig. 3.5: blue 0.5 to yellow 0.74)
NU_RANGE = (0.5, 0.74)
#: colours of the structures of tapdem.analysis.order.STRUCTURES
STRUCTURE_COLOURS = ("#bbbbbb", "#2ca02c", "#d62728", "#1f77b4")


# ---------------------------------------------------------------------- helpers


def _run(run):
    from .rundata import as_run

    return as_run(run)


def _runs(runs) -> list:
    if isinstance(runs, (str, os.PathLike)) or hasattr(runs, "series"):
        return [_run(runs)]
    out = [_run(r) for r in runs]
    if not out:
        raise InputError("runs: give at least one run file")
    return out


def _pyplot():
    import matplotlib

    if not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axes(ax, n: int = 1, figsize=(6.4, 4.0), sharex=True):
    """``ax`` as given, or a new figure with ``n`` stacked panels (the array of Axes if n > 1)."""
    if ax is not None:
        if n > 1 and np.size(ax) != n:
            raise InputError(f"ax: this figure has {n} panels; pass {n} Axes or None")
        return ax
    plt = _pyplot()
    if n == 1:
        return plt.figure(figsize=figsize).add_subplot()
    fig, axs = plt.subplots(n, 1, figsize=(figsize[0], 1.9 * n + 0.6), sharex=sharex)
    return np.asarray(axs)


def _diameter(run) -> float:
    """Mean sphere diameter of a run (m): from its first snapshot, else from the scene."""
    taps = run.snapshot_taps
    if len(taps):
        return 2.0 * float(np.mean(run.snapshot(int(taps[0]))["radii"]))
    return 2.0 * float(run.scene.radius)


def _curve(run):
    """Taps (0 = the poured bed) and the bulk solids fraction of one run."""
    taps = np.asarray(run.series["tap"], dtype=float)
    nu = np.asarray(run.series["solids_fraction"], dtype=float)
    nu0 = float(run.provenance.get("pour_solids_fraction", math.nan))
    if math.isfinite(nu0):
        return np.concatenate([[0.0], taps]), np.concatenate([[nu0], nu])
    return taps, nu


def _title(run) -> str:
    s = run.scene
    where = f"{s.lateral_walls} walls" if s.container == "box" else \
        f"a tube of radius {s.container_radius / (2 * s.radius):.3g} d ({s.lateral_walls})"
    return f"{s.total_particles} spheres, {where}, {s.tap_direction} taps, $\\Gamma$ = {s.gamma:g}"


def _snapshot_tap(run, tap):
    taps = run.snapshot_taps
    if len(taps) == 0:
        raise InputError(f"{run.path}: the run has no snapshots (run it with --snapshot-every K > 0)")
    return int(taps[-1]) if tap is None else int(tap)


def _cases(cases) -> list[tuple[object, str]]:
    """``(case, name)`` pairs from one case, a sequence or dict of cases, or an ensemble."""
    if isinstance(cases, Mapping):
        return [(c, str(name)) for name, c in cases.items()]
    if hasattr(cases, "taps") and hasattr(cases, "mean"):
        return [(cases, getattr(cases, "name", None) or "case")]
    if hasattr(cases, "cases") and hasattr(cases, "__getitem__"):  # an Ensemble
        return [(cases[name], str(name)) for name in cases.cases]
    out = [(c, getattr(c, "name", None) or f"case {k + 1}") for k, c in enumerate(cases)]
    if not out:
        raise InputError("cases: give at least one ensemble case")
    return out


def _case_label(case, name: str) -> str:
    g = getattr(case, "gamma", None)
    return f"{name} ($\\Gamma$ = {g:g})" if g is not None else name


# ---------------------------------------------------------------------- nu against tap


def plot_solids_fraction(run, ax=None, label: str | None = None):
    """Bulk solids fraction against tap number of one run, or of several (one line each) (thesis
    Figs. 3.2a-3.4, 4.1, 5.1); the poured bed is drawn at tap 0."""
    runs = _runs(run)
    ax = _axes(ax)
    for r in runs:
        taps, nu = _curve(r)
        line, = ax.plot(taps, nu, marker="o" if len(runs) == 1 else None, markersize=3, linewidth=1,
                        label=label if (label and len(runs) == 1) else f"seed {r.seed}")
        line.set_gid("realization")
    ax.set_xlabel("tap number")
    ax.set_ylabel(r"bulk solids fraction $\nu$")
    ax.set_title(_title(runs[0]), fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8, ncol=1 + len(runs) // 8)
    return ax


def plot_ensemble_solids_fraction(cases, ax=None, realizations: bool = True, obs: str = "solids_fraction"):
    """Ensemble mean of the bulk solids fraction against tap with its 95 % confidence band, and
    each realization as a thin line (thesis Figs. 3.2, 3.4, 4.1-4.2, 5.1-5.2).

    ``cases``: one case of :func:`tapdem.open_ensemble` (``taps``, ``mean``, ``ci95``,
    ``runs``), a sequence or dict of them, or the ensemble itself (every case, one colour each).
    """
    ax = _axes(ax)
    for k, (case, name) in enumerate(_cases(cases)):
        colour = f"C{k}"
        label = _case_label(case, name)
        if realizations:
            for path in getattr(case, "runs", ()):
                try:
                    r = _run(path)
                except Exception:  # a realization that cannot be read is left out of the picture only
                    continue
                t, nu = _curve(r) if obs == "solids_fraction" else (r.series["tap"], r.series[obs])
                line, = ax.plot(t, nu, color=colour, alpha=0.25, linewidth=0.6)
                line.set_gid("realization")
        taps = np.asarray(case.taps, dtype=float)
        mean = np.asarray(case.mean[obs], dtype=float)
        ci = np.asarray(case.ci95[obs], dtype=float)
        band = ax.fill_between(taps, mean - ci, mean + ci, color=colour, alpha=0.25, linewidth=0,
                               label=f"{label}: 95 % CI")
        band.set_gid("ci95")
        line, = ax.plot(taps, mean, color=colour, linewidth=1.6, label=f"{label}: mean")
        line.set_gid("mean")
    ax.set_xlabel("tap number")
    ax.set_ylabel(r"bulk solids fraction $\nu$" if obs == "solids_fraction" else obs)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return ax


def _value_at(taps, values, tap):
    hit = np.flatnonzero(np.asarray(taps) == tap)
    return float(np.asarray(values, dtype=float)[hit[0]]) if hit.size else math.nan


def nu_after(source, n_taps: int):
    """``(gamma, mean, ci95, count)`` of nu after ``n_taps`` taps, one entry per Gamma: from
    ensemble cases (their ``gamma``, ``mean``, ``ci95``, ``count``) or from run files grouped by
    the Gamma of their taps (mean and Student-t 95 % interval over the runs)."""
    from scipy import stats

    items = list(source.values()) if isinstance(source, Mapping) else list(source)
    if not items:
        raise InputError("source: give ensemble cases or run files")
    rows = []
    if all(hasattr(c, "mean") and hasattr(c, "taps") for c in items):
        for c in items:
            if getattr(c, "gamma", None) is None:
                continue  # a schedule has no single Gamma
            rows.append((float(c.gamma), _value_at(c.taps, c.mean["solids_fraction"], n_taps),
                         _value_at(c.taps, c.ci95["solids_fraction"], n_taps),
                         _value_at(c.taps, c.count["solids_fraction"], n_taps)))
    else:
        groups: dict[float, list[float]] = {}
        for r in map(_run, items):
            t, nu = _curve(r)
            if n_taps not in t:
                continue
            gam = r.series["gamma"]
            g = float(gam[n_taps - 1]) if n_taps >= 1 else float(r.scene.gamma)
            groups.setdefault(round(g, 9), []).append(_value_at(t, nu, n_taps))
        for g, vals in groups.items():
            v = np.asarray(vals)
            ci = float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
            rows.append((g, float(v.mean()), ci, float(v.size)))
    rows = sorted(row for row in rows if math.isfinite(row[1]))
    if not rows:
        raise InputError(f"no case or run reaches tap {n_taps} with a single Gamma")
    return tuple(np.array(c) for c in zip(*rows))


def plot_nu_vs_gamma(source, n_taps: int, ax=None):
    """Solids fraction after ``n_taps`` taps against the tap intensity Gamma, with 95 % intervals
    (thesis Fig. 3.1, after 650 taps); ``source`` as for :func:`nu_after`."""
    gamma, mean, ci, count = nu_after(source, n_taps)
    ax = _axes(ax)
    cont = ax.errorbar(gamma, mean, yerr=np.where(np.isfinite(ci), ci, 0.0), marker="s", linestyle="-",
                       capsize=3, label=f"after {n_taps} taps (mean, 95 % CI)")
    cont.lines[0].set_gid("mean")
    for g, m, c in zip(gamma, mean, count):
        ax.annotate(f"n={int(c)}", (g, m), textcoords="offset points", xytext=(4, -10), fontsize=7)
    ax.set_xlabel(r"tap intensity $\Gamma$")
    ax.set_ylabel(rf"bulk solids fraction $\nu$ after {n_taps} taps")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax


# ---------------------------------------------------------------------- snapshots


def plot_local_nu_histogram(run, taps=None, ax=None, bins=None):
    """Distribution of the local (Voronoi) solids fraction at snapshot ``taps`` (default: the
    poured bed and the last snapshot), as densities (thesis Fig. 2.4). Spheres without a measured
    local nu (the free surface) are left out."""
    r = _run(run)
    if taps is None:
        _snapshot_tap(r, None)  # refuses a run without snapshots
        chosen = sorted({int(r.snapshot_taps[0]), int(r.snapshot_taps[-1])})
    else:
        chosen = [int(t) for t in np.atleast_1d(taps)]
    edges = np.linspace(0.3, 0.8, 51) if bins is None else np.asarray(bins, dtype=float)
    ax = _axes(ax)
    for k, tap in enumerate(chosen):
        nu = r.snapshot(tap)["local_nu"]
        nu = nu[np.isfinite(nu)]
        if nu.size == 0:
            raise InputError(f"{r.path}: the snapshot at tap {tap} has no local solids fraction "
                             "(the run was made with --no-voronoi)")
        dens, _ = np.histogram(nu, edges, density=True)
        art = ax.stairs(dens, edges, color=f"C{k}", linewidth=1.4,
                        label=f"tap {tap}: mean {nu.mean():.3f}, s.d. {nu.std(ddof=1) if nu.size > 1 else 0:.3f}")
        art.set_gid(f"tap {tap}")
    ax.set_xlabel(r"local solids fraction $\nu_{local}$ (Voronoi)")
    ax.set_ylabel("probability density")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return ax


def _wrapped(run, positions):
    pos = np.array(positions, dtype=float)
    if run.scene.lateral_walls == "periodic":
        box = np.asarray(run.scene.box, dtype=float)
        pos[:, 0] = np.mod(pos[:, 0], box[0])
        pos[:, 2] = np.mod(pos[:, 2], box[2])
    return pos


def plot_projection(run, tap=None, color: str = "local_nu", ax=None, wrap: bool = True):
    """The y-z projection of the sphere centres at snapshot ``tap`` (default: the last), drawn as
    circles of the sphere size, like an X-ray image (thesis Figs. 3.5-3.9, 3.15).

    ``color``: "local_nu" (the local solids fraction, 0.5 blue to 0.74 yellow as in Fig. 3.5;
    grey where not measured), "x" (depth x/d, Fig. 3.15) or "structure" (the bond-order
    classification of :mod:`tapdem.analysis.order`; ordered spheres are drawn over the
    disordered ones, so the collection's order is that of a stable sort by structure code).
    ``wrap`` puts centres back into a periodic box.
    """
    import matplotlib
    from matplotlib.collections import EllipseCollection
    from matplotlib.colors import BoundaryNorm, ListedColormap

    from .analysis.order import STRUCTURES, BondOrder, periodic_axes

    r = _run(run)
    tap = _snapshot_tap(r, tap)
    snap = r.snapshot(tap)
    d = _diameter(r)
    pos = _wrapped(r, snap["positions"]) if wrap else np.asarray(snap["positions"], dtype=float)
    size = 2.0 * snap["radii"] / d
    if color == "local_nu":
        values = np.ma.masked_invalid(np.asarray(snap["local_nu"], dtype=float))
        cmap, norm = matplotlib.colormaps["viridis"].with_extremes(bad="#dddddd"), None
        clabel = r"local solids fraction $\nu_{local}$"
    elif color == "x":
        values = pos[:, 0] / d
        cmap, norm, clabel = "viridis", None, "x / d"
    elif color == "structure":
        bo = BondOrder().compute(snap["positions"], snap["radii"], r.scene.box, periodic_axes(r.scene.lateral_walls))
        values = bo.structure.astype(float)
        cmap = ListedColormap(STRUCTURE_COLOURS)
        norm = BoundaryNorm(np.arange(len(STRUCTURES) + 1) - 0.5, len(STRUCTURES))
        clabel = "structure"
    else:
        raise InputError(f"color must be 'local_nu', 'x' or 'structure', got {color!r}")
    draw = np.argsort(values, kind="stable") if color == "structure" else np.arange(len(size))
    ax = _axes(ax, figsize=(4.6, 6.0))
    coll = EllipseCollection(size[draw], size[draw], np.zeros(len(size)), units="xy", offsets=pos[draw][:, [2, 1]] / d,
                             offset_transform=ax.transData, edgecolors="k", linewidths=0.2, cmap=cmap, norm=norm)
    coll.set_gid("spheres")
    coll.set_array(values[draw])
    if color == "local_nu":
        coll.set_clim(*NU_RANGE)
    ax.add_collection(coll)
    cb = ax.figure.colorbar(coll, ax=ax, shrink=0.8)
    cb.set_label(clabel)
    if color == "structure":
        cb.set_ticks(range(len(STRUCTURES)))
        cb.set_ticklabels(STRUCTURES)
    box = np.asarray(r.scene.box, dtype=float) / d
    top = float(np.max(pos[:, 1] / d + size / 2))
    ax.set_xlim(min(0.0, float(np.min(pos[:, 2] / d)) - 0.6), max(box[2], float(np.max(pos[:, 2] / d)) + 0.6))
    ax.set_ylim(0.0, top + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("z / d")
    ax.set_ylabel("y / d (height above the floor)")
    ax.set_title(f"after tap {tap}", fontsize=10)
    return ax


def plot_particle_track(run, particle: int = 0, ax=None):
    """Position of one sphere (x, y, z in d, unwrapped) at every snapshot against tap, three
    panels (thesis Fig. 3.11)."""
    r = _run(run)
    taps = r.snapshot_taps
    if len(taps) < 2:
        raise InputError(f"{r.path}: a track needs at least two snapshots, the run has {len(taps)}")
    n = r.snapshot(int(taps[0]))["positions"].shape[0]
    if isinstance(particle, bool) or not isinstance(particle, (int, np.integer)) or not 0 <= particle < n:
        raise InputError(f"particle must be an index in 0..{n - 1}, got {particle!r}")
    d = _diameter(r)
    xyz = np.array([r.snapshot(int(t))["positions"][particle] for t in taps]) / d
    axs = _axes(ax, 3)
    for k, (a, name) in enumerate(zip(axs, "xyz")):
        line, = a.plot(taps, xyz[:, k], marker="o", markersize=3, linewidth=1)
        line.set_gid(name)
        a.set_ylabel(f"{name} / d")
        a.grid(True, alpha=0.3)
    axs[0].set_title(f"sphere {particle}", fontsize=10)
    axs[-1].set_xlabel("tap number")
    return axs


def plot_msd(run, taps=None, ax=None):
    """The thesis MSD (Eq. 2.8) accumulated over the chosen taps (default: the last four, as in
    Fig. 5.3), per direction and total, four panels (thesis Figs. 4.3, 5.3). Only the value at
    the end of each tap is stored, so the curve is a staircase of tap ends, not the time course
    within a tap. Like the thesis MSD it scales with the time step (docs/model.md §9, D10)."""
    r = _run(run)
    all_taps = np.asarray(r.series["tap"])
    if taps is None:
        chosen = all_taps[-4:]
    else:
        chosen = np.asarray(taps, dtype=int).reshape(-1)
        missing = sorted(set(chosen.tolist()) - set(all_taps.tolist()))
        if missing:
            raise InputError(f"taps: {missing} not in the run (taps 1-{r.n_taps})")
    idx = np.searchsorted(all_taps, chosen)
    comps = [np.asarray(r.series[f"msd_{c}"], dtype=float)[idx] for c in "xyz"]
    if not np.all(np.isfinite(comps)):
        raise InputError(f"{r.path}: the run has no thesis MSD (make it with --msd or imsd = 1)")
    cum = [np.concatenate([[0.0], np.cumsum(c)]) for c in comps]
    total = np.sqrt(cum[0] ** 2 + cum[1] ** 2 + cum[2] ** 2)  # the thesis tables' total
    x = np.concatenate([[chosen[0] - 1], chosen])
    axs = _axes(ax, 4)
    for a, values, name in zip(axs, cum + [total], ("x", "y", "z", "total")):
        line, = a.step(x, values, where="post", marker="o", markersize=3)
        line.set_gid(name)
        a.set_ylabel(f"MSD$_{{{name}}}$ (m$^2$)")
        a.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
        a.grid(True, alpha=0.3)
    from matplotlib.ticker import MaxNLocator

    axs[0].set_title(f"thesis MSD (Eq. 2.8) from the start of tap {int(chosen[0])}", fontsize=10)
    axs[-1].set_xlabel("tap number (values at the end of each tap)")
    axs[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    return axs


def plot_bulk_movement(runs, ax=None):
    """Bulk movement per tap (thesis Eq. 3.1, over the run's window of 10 taps) in d per tap.
    One run: against tap. Several runs (e.g. an ensemble case's ``runs``): one bar per
    realization, the value at its last tap (thesis Fig. 3.13, which averages the last 100 taps)."""
    rs = _runs(runs)
    ax = _axes(ax)
    if len(rs) == 1:
        r = rs[0]
        d = _diameter(r)
        line, = ax.plot(r.series["tap"], np.asarray(r.series["bulk_movement"]) / d, marker="o", markersize=3)
        line.set_gid("bulk_movement")
        ax.set_xlabel("tap number")
        ax.set_title(_title(r), fontsize=10)
    else:
        vals = []
        for r in rs:
            bm = np.asarray(r.series["bulk_movement"], dtype=float)
            vals.append(bm[-1] / _diameter(r) if bm.size else math.nan)
        for bar in ax.bar(np.arange(1, len(rs) + 1), vals, color="C0"):
            bar.set_gid("bulk_movement")
        ax.set_xticks(np.arange(1, len(rs) + 1))
        ax.set_xlabel("realization")
    ax.set_ylabel("bulk movement per tap (d / tap)")
    ax.grid(True, alpha=0.3)
    return ax


def final_bulk_movement(run, window: int = 10, components=(0, 2)) -> tuple[float, str]:
    """Bulk movement over the last ``window`` taps, per tap, in d: from the snapshots at the last
    snapshot tap T and T - window (``components``: the axes in the root; (0, 2) is the lateral
    movement of thesis Fig. 3.14), or, without those snapshots, the run's series value (all three
    components). Returns the value and a note on which it is."""
    from .analysis.msd import bulk_movement

    r = _run(run)
    taps = r.snapshot_taps
    d = _diameter(r)
    if len(taps) and int(taps[-1]) - window in set(taps.tolist()):
        t_end = int(taps[-1])
        b = bulk_movement(r.snapshot(t_end)["positions"], r.snapshot(t_end - window)["positions"], components)
        return b / window / d, "snapshots"
    bm = np.asarray(r.series["bulk_movement"], dtype=float)
    return (float(bm[-1]) / d if bm.size else math.nan), "series"


def plot_final_nu_vs_bulk_movement(runs, window: int = 10, ax=None):
    """Final bulk solids fraction of each realization against its lateral bulk movement over the
    last ``window`` taps, sqrt(dx^2 + dz^2)/window/d (thesis Fig. 3.14)."""
    rs = _runs(runs)
    ax = _axes(ax)
    xs, ys, kinds = [], [], set()
    for r in rs:
        b, kind = final_bulk_movement(r, window)
        kinds.add(kind)
        xs.append(b)
        ys.append(float(np.asarray(r.series["solids_fraction"])[-1]) if r.n_taps else math.nan)
    pts, = ax.plot(xs, ys, "o", linestyle="none")
    pts.set_gid("realizations")
    if kinds == {"snapshots"}:
        ax.set_xlabel(rf"lateral bulk movement $\sqrt{{\Delta x^2+\Delta z^2}}$/{window}/d (per tap)")
    else:
        ax.set_xlabel(r"bulk movement per tap (d / tap; the runs' Eq. 3.1 series where snapshots are missing)")
    ax.set_ylabel(r"final bulk solids fraction $\nu$")
    ax.grid(True, alpha=0.3)
    return ax


# ---------------------------------------------------------------------- analyses


def plot_fits(fit, ax=None, laws=None, logx: bool = False):
    """The data of a :class:`tapdem.analysis.fits.RelaxationFit` with every converged law over it;
    the best law is drawn thicker and the legend gives each law's AIC difference."""
    ax = _axes(ax)
    pts = ax.errorbar(fit.taps, fit.nu, yerr=fit.sigma, fmt="o", markersize=2.5, color="0.3", elinewidth=0.6,
                      label="data", zorder=1)
    pts.lines[0].set_gid("data")
    t = np.linspace(float(fit.taps.min()), float(fit.taps.max()), 400)
    if logx:
        t = np.concatenate([[float(fit.taps.min())], np.geomspace(max(1.0, float(fit.taps.min())), float(fit.taps.max()), 400)])
    best = fit.best
    delta = fit.delta
    for k, (name, f) in enumerate(fit.fits.items()):
        if laws is not None and name not in laws:
            continue
        if not f.converged:
            ax.plot([], [], linestyle="none", label=f"{name}: not converged")
            continue
        line, = ax.plot(t, f(t), color=f"C{k}", linewidth=2.4 if name == best else 1.2, zorder=2,
                        label=f"{name}{' (best)' if name == best else ''}: "
                              f"$\\Delta${fit.criterion.upper()} = {delta[name]:.1f}")
        line.set_gid(name)
    if logx:
        ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlabel("tap number")
    ax.set_ylabel(r"bulk solids fraction $\nu$")
    if fit.label:
        ax.set_title(fit.label, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return ax


def plot_plateaus(analysis, ax=None):
    """nu(tap) with the plateaus (their level and band) and the densification jumps of a
    :class:`tapdem.analysis.plateaus.PlateauAnalysis`."""
    ax = _axes(ax)
    line, = ax.plot(analysis.taps, analysis.nu, color="0.3", linewidth=0.8, marker="o", markersize=2)
    line.set_gid("data")
    for k, p in enumerate(analysis.plateaus):
        lvl, = ax.plot([p.start, p.end], [p.level, p.level], color="C0", linewidth=2.5,
                       label="plateau (level, band)" if k == 0 else None)
        lvl.set_gid(f"plateau {k}")
        ax.fill_between([p.start, p.end], p.level - analysis.band / 2, p.level + analysis.band / 2, color="C0",
                        alpha=0.15, linewidth=0)
    for k, j in enumerate(analysis.jumps):
        span = ax.axvspan(j.start, j.end, color="C3", alpha=0.3, label="jump" if k == 0 else None)
        span.set_gid(f"jump {k}")
    ax.set_xlabel("tap number")
    ax.set_ylabel(r"bulk solids fraction $\nu$")
    ax.set_title(f"{len(analysis.plateaus)} plateaus, {len(analysis.jumps)} jumps "
                 f"(noise $\\sigma$ = {analysis.noise:.1e})", fontsize=10)
    ax.grid(True, alpha=0.3)
    if analysis.plateaus or analysis.jumps:
        ax.legend(fontsize=8, loc="lower right")
    return ax


def plot_order(series, ax=None):
    """Ordered fraction (all, FCC, HCP; near the floor, near the walls) per snapshot tap, from
    :func:`tapdem.rundata.order_per_tap` (or a run, analysed here)."""
    from .analysis.order import OrderSeries
    from .rundata import order_per_tap

    s = series if isinstance(series, OrderSeries) else order_per_tap(series)
    ax = _axes(ax)
    for name, style, label in (("ordered", "-", "ordered (all)"), ("fcc", "--", "FCC"), ("hcp", "--", "HCP"),
                               ("floor_ordered", ":", "ordered, within the floor layer"),
                               ("wall_ordered", ":", "ordered, within the wall layer")):
        values = getattr(s, name)
        if not np.any(np.isfinite(values)):
            continue
        line, = ax.plot(s.taps, values, linestyle=style, marker="o", markersize=3, label=label)
        line.set_gid(name)
    ax.set_xlabel("tap number")
    ax.set_ylabel("fraction of spheres (lowest 80 % of the fill height)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"bond-order analysis (floor and wall layers: centres within {s.near:.3g} m)"
                 if math.isfinite(s.near) else "bond-order analysis", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_bond_order_map(bond_order, ax=None):
    """Averaged q4 against averaged q6 of each sphere, coloured by structure, with the perfect
    FCC, HCP and BCC references (a computed :class:`tapdem.analysis.order.BondOrder`)."""
    from .analysis.order import STRUCTURES, reference_values

    bo = bond_order
    ax = _axes(ax, figsize=(5.0, 4.2))
    for code, name in enumerate(STRUCTURES):
        sel = bo.structure == code
        pts, = ax.plot(bo.q4_avg[sel], bo.q6_avg[sel], "o", markersize=3, color=STRUCTURE_COLOURS[code],
                       linestyle="none", label=f"{name} ({int(sel.sum())})")
        pts.set_gid(name)
    refs = reference_values(bo.cutoff, bo.solid_threshold, bo.min_solid_bonds)
    for name, v in refs.items():
        ax.plot(v["q4_avg"], v["q6_avg"], "*", markersize=12, color="k")
        ax.annotate(name.upper(), (v["q4_avg"], v["q6_avg"]), textcoords="offset points", xytext=(5, 3))
    ax.set_xlabel(r"$\bar q_4$")
    ax.set_ylabel(r"$\bar q_6$")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax


# ---------------------------------------------------------------------- writing


def _save(ax, out_dir, stem, kind, formats, written):
    plt = _pyplot()
    fig = np.ravel(ax)[0].figure
    for fmt in formats:
        name = os.path.join(out_dir, f"{stem}_{kind}.{fmt}")
        fig.savefig(name, dpi=120, bbox_inches="tight")
        written.append(name)
    plt.close(fig)


_FORMATS = ("png", "pdf", "svg")


def _check_formats(formats):
    formats = tuple(formats)
    bad = [f for f in formats if f not in _FORMATS]
    if bad or not formats:
        raise InputError(f"formats: {bad or 'none'} not allowed; allowed: {', '.join(_FORMATS)}")
    return formats


def write_figures(path, out_dir=None, formats=("png",), skipped: list | None = None) -> list[str]:
    """Write every figure that applies to a run file into ``out_dir`` (default: beside the file)
    as ``<stem>_<kind>.<format>``; returns the paths. A directory is taken as an ensemble
    (:func:`write_ensemble_figures`). Figures the file has no data for (no snapshots, no MSD, too
    few taps) are left out and, if ``skipped`` is a list, named in it with the reason."""
    from .rundata import find_run_plateaus, fit_run, order_per_tap

    formats = _check_formats(formats)
    if os.path.isdir(os.fspath(path)):
        return write_ensemble_figures(path, out_dir, formats, skipped)
    r = _run(path)
    stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    out_dir = os.path.dirname(os.path.abspath(os.fspath(path))) if out_dir is None else os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    skipped = [] if skipped is None else skipped
    written: list[str] = []

    def attempt(kind, make):
        try:
            ax = make()
        except InputError as exc:
            skipped.append(f"{kind}: {exc}")
            return
        _save(ax, out_dir, stem, kind, formats, written)

    attempt("solids_fraction", lambda: plot_solids_fraction(r))
    attempt("fits", lambda: plot_fits(fit_run(r)))
    attempt("plateaus", lambda: plot_plateaus(find_run_plateaus(r)))
    attempt("bulk_movement", lambda: plot_bulk_movement(r))
    attempt("msd", lambda: plot_msd(r))
    if len(r.snapshot_taps):
        attempt("local_nu_histogram", lambda: plot_local_nu_histogram(r))
        attempt("projection_local_nu", lambda: plot_projection(r, color="local_nu"))
        attempt("projection_x", lambda: plot_projection(r, color="x"))
        attempt("projection_structure", lambda: plot_projection(r, color="structure"))
        attempt("particle_track", lambda: plot_particle_track(r, 0))
        attempt("order", lambda: plot_order(order_per_tap(r)))
    else:
        skipped.append("snapshot figures: the run has no snapshots")
    return written


def write_ensemble_figures(directory, out_dir=None, formats=("png",), skipped: list | None = None,
                           n_taps: int | None = None) -> list[str]:
    """Figures of an ensemble directory (:func:`tapdem.open_ensemble`): nu against tap of every
    case with its band, nu after ``n_taps`` (default: the last tap every case reached) against
    Gamma, and per case the bulk movement and final nu against bulk movement of its realizations."""
    import tapdem

    if not hasattr(tapdem, "open_ensemble"):
        raise InputError(f"{directory}: is a directory, but this tapdem cannot read ensembles yet "
                         "(tapdem.open_ensemble is missing); give a run file")
    formats = _check_formats(formats)
    ens = tapdem.open_ensemble(directory)
    stem = os.path.basename(os.path.normpath(os.fspath(directory)))
    out_dir = os.fspath(directory) if out_dir is None else os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    skipped = [] if skipped is None else skipped
    written: list[str] = []
    pairs = _cases(ens)
    _save(plot_ensemble_solids_fraction(dict((n, c) for c, n in pairs)), out_dir, stem, "solids_fraction",
          formats, written)
    with_gamma = [c for c, _ in pairs if getattr(c, "gamma", None) is not None]
    if len(with_gamma) >= 2:
        n = n_taps if n_taps is not None else int(min(np.max(c.taps) for c in with_gamma))
        try:
            _save(plot_nu_vs_gamma(with_gamma, n), out_dir, stem, "nu_vs_gamma", formats, written)
        except InputError as exc:
            skipped.append(f"nu_vs_gamma: {exc}")
    else:
        skipped.append("nu_vs_gamma: needs at least two cases with a single Gamma each")
    for c, name in pairs:
        name = name.replace(os.sep, "_")
        if len(c.runs) >= 1:
            _save(plot_bulk_movement(c.runs), out_dir, stem, f"{name}_bulk_movement", formats, written)
            _save(plot_final_nu_vs_bulk_movement(c.runs), out_dir, stem, f"{name}_nu_vs_bulk_movement",
                  formats, written)
    return written
