"""Figures (tapdem.figures): every figure kind plots exactly the data of its file, checked through
the returned Axes, on synthetic run files and a stand-in for the ensemble interface; `tapdem plot`
writes the figure set."""

from __future__ import annotations

import os

import numpy as np
import pytest

import tapdem
from tapdem import figures
from tapdem.analysis.data import ensemble_case, fcc_bed, relaxation_curve
from tapdem.analysis.order import BondOrder
from tapdem.rundata import find_run_plateaus, fit_run, order_per_tap, synthetic_run
from tapdem.errors import InputError
from tapdem.runfile import open_run

plt = pytest.importorskip("matplotlib.pyplot")

R = 0.01
D = 2 * R
KWW = dict(nu_inf=0.65, nu_0=0.60, tau=8.0, beta=0.6)


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def bed(seed):
    """An FCC bed of 4 x 4 cells, 2 cells high, jittered, with a steady drift in x per tap."""
    pos, L = fcc_bed(R, 4, 2)
    rng = np.random.default_rng(seed)
    return pos + rng.normal(0, 0.01 * D, pos.shape), L


def make_run(path, seed=0, gamma=3.0, n_taps=40, drift=0.002):
    pos, L = bed(seed)
    scene = tapdem.Scene().replace(n_particles=len(pos), box=(L, 0.4, L), gamma=gamma)
    taps = np.arange(0, n_taps + 1.0)
    nu = relaxation_curve("kww", taps, 5e-4, seed=seed, **KWW)
    rng = np.random.default_rng(100 + seed)
    snaps = {t: pos + [drift * t, 0, 0] + rng.normal(0, 1e-4, pos.shape) for t in range(0, n_taps + 1, 10)}
    return synthetic_run(path, scene, nu[1:], snaps, nu0=nu[0], seed=seed)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("figs")
    return [make_run(d / f"r{k}.h5", seed=k, drift=0.001 * (k + 1)) for k in range(3)]


def case_of(paths, gamma):
    """An ensemble case (the open_ensemble interface) of these run files."""
    return ensemble_case([curve(p)[1] for p in paths], runs=tuple(paths), gamma=gamma)


def curve(path):
    r = open_run(path)
    return np.concatenate([[0], r.series["tap"]]), np.concatenate([[r.provenance["pour_solids_fraction"]],
                                                                   r.series["solids_fraction"]])


def by_gid(ax, gid):
    return [a for a in ax.get_children() if a.get_gid() == gid]


def test_solids_fraction_against_tap(runs):
    ax = figures.plot_solids_fraction(runs[0])
    line, = by_gid(ax, "realization")
    t, nu = curve(runs[0])
    np.testing.assert_array_equal(line.get_xdata(), t)
    np.testing.assert_array_equal(line.get_ydata(), nu)
    assert "solids fraction" in ax.get_ylabel() and "tap" in ax.get_xlabel()
    ax = figures.plot_solids_fraction(runs)
    assert len(by_gid(ax, "realization")) == 3


def test_ensemble_mean_with_band_and_realizations(runs):
    case = case_of(runs, 3.0)
    ax = figures.plot_ensemble_solids_fraction(case)
    mean, = by_gid(ax, "mean")
    np.testing.assert_allclose(mean.get_ydata(), case.mean["solids_fraction"])
    band, = by_gid(ax, "ci95")
    v = band.get_paths()[0].vertices
    lo = case.mean["solids_fraction"] - case.ci95["solids_fraction"]
    hi = case.mean["solids_fraction"] + case.ci95["solids_fraction"]
    assert v[:, 1].min() == pytest.approx(lo.min()) and v[:, 1].max() == pytest.approx(hi.max())
    reals = by_gid(ax, "realization")
    assert len(reals) == 3
    for line, path in zip(reals, runs):
        np.testing.assert_array_equal(line.get_ydata(), curve(path)[1])
    two = figures.plot_ensemble_solids_fraction({"periodic": case, "solid": case_of(runs[:2], 3.0)},
                                                realizations=False)
    assert len(by_gid(two, "mean")) == 2 and not by_gid(two, "realization")


def test_nu_after_n_taps_against_gamma(runs, tmp_path):
    cases = [case_of(runs, 3.0), case_of(runs[:2], 2.75), case_of(runs[1:], 3.25)]
    ax = figures.plot_nu_vs_gamma(cases, 30)
    mean, = by_gid(ax, "mean")
    np.testing.assert_array_equal(mean.get_xdata(), [2.75, 3.0, 3.25])
    expect = [cases[1].mean["solids_fraction"][30], cases[0].mean["solids_fraction"][30],
              cases[2].mean["solids_fraction"][30]]
    np.testing.assert_allclose(mean.get_ydata(), expect)
    # from run files, grouped by the Gamma of their taps
    other = make_run(tmp_path / "g275.h5", seed=7, gamma=2.75)
    g, m, ci, n = figures.nu_after(list(runs) + [other], 30)
    np.testing.assert_array_equal(g, [2.75, 3.0])
    assert m[0] == pytest.approx(curve(other)[1][30])
    assert m[1] == pytest.approx(np.mean([curve(p)[1][30] for p in runs]))
    assert n.tolist() == [1, 3] and np.isnan(ci[0]) and ci[1] > 0
    with pytest.raises(InputError, match="reaches tap 999"):
        figures.plot_nu_vs_gamma(cases, 999)


def test_local_nu_histogram(runs):
    ax = figures.plot_local_nu_histogram(runs[0])
    r = open_run(runs[0])
    for tap in (0, 40):
        art, = by_gid(ax, f"tap {tap}")
        values, edges = art.get_data()[:2]  # StepPatch: (values, edges, baseline)
        nu = r.snapshot(tap)["local_nu"]
        expect, _ = np.histogram(nu[np.isfinite(nu)], edges, density=True)
        np.testing.assert_allclose(values, expect)


@pytest.mark.parametrize("color", ["local_nu", "x", "structure"])
def test_projection_draws_every_centre(runs, color):
    r = open_run(runs[2])
    ax = figures.plot_projection(r, tap=40, color=color)
    coll, = by_gid(ax, "spheres")
    snap = r.snapshot(40)
    box = np.asarray(r.scene.box)
    pos = snap["positions"].copy()
    pos[:, [0, 2]] = np.mod(pos[:, [0, 2]], box[[0, 2]])  # periodic walls: wrapped into the box
    values = np.ma.filled(coll.get_array().astype(float), np.nan)
    if color == "structure":  # drawn ordered-last: the file's spheres sorted by structure code
        bo = BondOrder().compute(snap["positions"], snap["radii"], box, (True, False, True))
        draw = np.argsort(bo.structure, kind="stable")
        np.testing.assert_array_equal(values, bo.structure[draw])
        assert np.all(np.diff(values) >= 0)
        pos = pos[draw]
    np.testing.assert_allclose(coll.get_offsets(), pos[:, [2, 1]] / D)
    if color == "local_nu":
        np.testing.assert_array_equal(np.isnan(values), np.isnan(snap["local_nu"]))
        np.testing.assert_allclose(values[np.isfinite(values)], snap["local_nu"][np.isfinite(snap["local_nu"])])
    elif color == "x":
        np.testing.assert_allclose(values, pos[:, 0] / D)
    assert ax.get_xlabel() == "z / d" and "y / d" in ax.get_ylabel()


def test_particle_track_and_msd_and_bulk_movement(runs):
    r = open_run(runs[1])
    axs = figures.plot_particle_track(r, particle=5)
    for k, a in enumerate(axs):
        line = a.get_lines()[0]
        np.testing.assert_array_equal(line.get_xdata(), r.snapshot_taps)
        np.testing.assert_allclose(line.get_ydata(), [r.snapshot(t)["positions"][5, k] / D for t in r.snapshot_taps])
    axs = figures.plot_msd(r, taps=[37, 38, 39, 40])
    sums = [np.concatenate([[0], np.cumsum(r.series[f"msd_{c}"][36:40])]) for c in "xyz"]
    for a, expect in zip(axs, sums + [np.sqrt(sums[0] ** 2 + sums[1] ** 2 + sums[2] ** 2)]):
        np.testing.assert_allclose(a.get_lines()[0].get_ydata(), expect)
        assert "m$^2$" in a.get_ylabel()
    with pytest.raises(InputError, match="not in the run"):
        figures.plot_msd(r, taps=[41])
    ax = figures.plot_bulk_movement(r)
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), r.series["bulk_movement"] / D)
    ax = figures.plot_bulk_movement(runs)
    heights = [p.get_height() for p in ax.patches]
    np.testing.assert_allclose(heights, [open_run(p).series["bulk_movement"][-1] / D for p in runs])


def test_final_nu_against_lateral_bulk_movement(runs):
    ax = figures.plot_final_nu_vs_bulk_movement(runs)
    pts, = by_gid(ax, "realizations")
    for k, path in enumerate(runs):
        r = open_run(path)
        a, b = r.snapshot(30)["positions"], r.snapshot(40)["positions"]
        lateral = np.mean(np.hypot(b[:, 0] - a[:, 0], b[:, 2] - a[:, 2])) / 10 / D
        assert pts.get_xdata()[k] == pytest.approx(lateral)
        assert pts.get_ydata()[k] == r.series["solids_fraction"][-1]
    # the drift of run k is 0.001 (k + 1) m per tap: the lateral movement per tap shows it
    np.testing.assert_allclose(pts.get_xdata(), [0.05, 0.10, 0.15], rtol=0.02)


def test_fits_plateaus_and_order_figures(runs):
    fit = fit_run(runs[0])
    ax = figures.plot_fits(fit)
    data, = by_gid(ax, "data")
    np.testing.assert_array_equal(data.get_ydata(), fit.nu)
    for name, f in fit.fits.items():
        lines = by_gid(ax, name)
        assert len(lines) == (1 if f.converged else 0), name
        for line in lines:
            np.testing.assert_allclose(line.get_ydata(), f(line.get_xdata()))
    assert any(line.get_linewidth() > 2 for line in by_gid(ax, fit.best))
    res = find_run_plateaus(runs[0])
    ax = figures.plot_plateaus(res)
    for k, p in enumerate(res.plateaus):
        line, = by_gid(ax, f"plateau {k}")
        np.testing.assert_allclose(line.get_ydata(), [p.level, p.level])
    assert len([a for a in ax.get_children() if str(a.get_gid()).startswith("jump")]) == len(res.jumps)
    s = order_per_tap(runs[0])
    ax = figures.plot_order(s)
    line, = by_gid(ax, "ordered")
    np.testing.assert_array_equal(line.get_xdata(), s.taps)
    np.testing.assert_allclose(line.get_ydata(), s.ordered)
    assert s.ordered.min() > 0.5  # the jittered FCC bed is seen as ordered


def test_figure_inputs_are_checked(tmp_path, runs):
    scene = tapdem.Scene().replace(n_particles=2, box=(0.12, 0.4, 0.12))
    bare = synthetic_run(tmp_path / "bare.h5", scene, np.full(12, 0.6), {5: np.array([[0.03, 0.01, 0.03],
                                                                                      [0.07, 0.01, 0.07]])})
    with pytest.raises(InputError, match="two snapshots"):
        figures.plot_particle_track(bare)
    with pytest.raises(InputError, match="particle must be"):
        figures.plot_particle_track(runs[0], particle=10**6)
    with pytest.raises(InputError, match="color"):
        figures.plot_projection(runs[0], color="speed")
    with pytest.raises(InputError, match="3 panels"):
        figures.plot_particle_track(runs[0], ax=plt.figure().add_subplot())


def test_write_figures_writes_the_set_and_names_what_it_skips(runs, tmp_path, capsys):
    skipped = []
    written = figures.write_figures(runs[0], tmp_path / "out", skipped=skipped)
    names = {p.split("r0_")[-1] for p in map(str, written)}
    assert {"solids_fraction.png", "fits.png", "plateaus.png", "bulk_movement.png", "msd.png",
            "local_nu_histogram.png", "projection_local_nu.png", "projection_x.png", "projection_structure.png",
            "particle_track.png", "order.png"} == names
    assert skipped == []
    # a run without snapshots: the snapshot figures are left out, and the command says so
    r = open_run(runs[0])
    path = synthetic_run(tmp_path / "nosnap.h5", r.scene, r.series["solids_fraction"], {})
    from tapdem.cli import main

    assert main(["plot", path, "--out", str(tmp_path / "cli"), "--pdf"]) == 0
    out, err = capsys.readouterr()
    assert (tmp_path / "cli" / "nosnap_solids_fraction.png").stat().st_size > 1000
    assert (tmp_path / "cli" / "nosnap_msd.pdf").exists()
    assert len(out.split()) == 10  # five figures, PNG and PDF
    assert "skipped snapshot figures: the run has no snapshots" in err


def test_ensemble_directory(runs, tmp_path, monkeypatch, capsys):
    from tapdem.cli import main

    if not hasattr(tapdem, "open_ensemble"):
        assert main(["plot", str(tmp_path)]) == 2
        assert "open_ensemble is missing" in capsys.readouterr().err

    class FakeEnsemble:
        cases = ("g3", "g275")

        def __getitem__(self, name):
            return {"g3": case_of(runs, 3.0), "g275": case_of(runs[:2], 2.75)}[name]

    monkeypatch.setattr(tapdem, "open_ensemble", lambda path: FakeEnsemble(), raising=False)
    written = figures.write_figures(tmp_path, tmp_path / "ens")
    names = [os.path.basename(p) for p in written]
    assert any(n.endswith("_solids_fraction.png") for n in names)
    assert any(n.endswith("_nu_vs_gamma.png") for n in names)
    assert any(n.endswith("g275_bulk_movement.png") for n in names)
    assert main(["fit", str(tmp_path), "--json"]) == 0
    assert "kww" in capsys.readouterr().out
