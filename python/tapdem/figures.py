"""Figures from run files, one function per figure kind; matplotlib is imported only when drawing.

Each function takes an open run (:func:`tapdem.open_run`) or a path, draws on ``ax`` (a new
figure if None) and returns the Axes, so the plotted data can be checked.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["plot_solids_fraction", "write_figures"]


def _run(run):
    from .runfile import open_run

    return open_run(run) if isinstance(run, (str, os.PathLike)) else run


def _axes(ax):
    if ax is not None:
        return ax
    import matplotlib

    if not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.figure(figsize=(6.4, 4.0)).add_subplot()


def plot_solids_fraction(run, ax=None, label: str | None = None):
    """Bulk solids fraction against tap number (thesis Figs. 3.2-3.4, 4.1, 5.1); the poured
    bed is drawn at tap 0."""
    r = _run(run)
    ax = _axes(ax)
    taps = np.concatenate([[0], r.series["tap"]])
    nu0 = float(r.provenance.get("pour_solids_fraction", np.nan))
    nu = np.concatenate([[nu0], r.series["solids_fraction"]])
    ax.plot(taps, nu, marker="o", markersize=3, linewidth=1, label=label or f"seed {r.seed}")
    ax.set_xlabel("tap number")
    ax.set_ylabel(r"bulk solids fraction $\nu$")
    scene = r.scene
    ax.set_title(f"{scene.total_particles} spheres, {scene.lateral_walls} walls, "
                 f"{scene.tap_direction} taps, $\\Gamma$ = {scene.gamma:g}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return ax


def write_figures(path, out_dir=None, formats=("png",)) -> list[str]:
    """Write every figure of a run file into ``out_dir`` (default: beside the file); the paths."""
    import matplotlib.pyplot as plt

    r = _run(path)
    stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    out_dir = os.path.dirname(os.path.abspath(os.fspath(path))) if out_dir is None else os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    written = []
    ax = plot_solids_fraction(r)
    for fmt in formats:
        name = os.path.join(out_dir, f"{stem}_solids_fraction.{fmt}")
        ax.figure.savefig(name, dpi=120, bbox_inches="tight")
        written.append(name)
    plt.close(ax.figure)
    return written
