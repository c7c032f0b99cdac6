"""Relaxation-law fits (tapdem.analysis.fits): parameter recovery with calibrated standard errors,
model selection, weighting by the ensemble's per-tap uncertainty, honest non-convergence, input
errors, and `tapdem fit` on a run file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import tapdem
from tapdem.analysis import fits
from tapdem.analysis.data import ensemble_case, relaxation_curve
from tapdem.analysis.fits import LAWS, fit_ensemble_case, fit_relaxation
from tapdem.rundata import fit_run, synthetic_run
from tapdem.errors import InputError

TAPS = np.arange(0, 601.0)
NOISE = 5e-4  # about the tap-to-tap scatter of nu in a 3456-sphere bed

#: one parameter set per law, chosen so that each curve still rises over the 600 taps
TRUE = {
    "knight": dict(nu_inf=0.66, nu_0=0.60, beta=0.5, tau=2.0),
    "kww": dict(nu_inf=0.65, nu_0=0.60, tau=50.0, beta=0.5),
    "linz": dict(nu_inf=0.66, nu_0=0.60, C=0.5, D=0.5),
    "double_exponential": dict(nu_inf=0.65, A1=0.02, tau1=5.0, A2=0.03, tau2=100.0),
    "power": dict(nu_inf=0.66, nu_0=0.60, tau=5.0, alpha=0.7),
}


def test_laws_start_at_nu0_and_knight_has_the_corrected_sign():
    # D8: the printed Eq. 1.3 would give nu(0) = 2 nu_inf - nu_0; the corrected law starts at nu_0
    for name, p in TRUE.items():
        nu = LAWS[name].evaluate(np.array([0.0, 1e9]), **p)
        nu0 = p.get("nu_0", p["nu_inf"] - p.get("A1", 0) - p.get("A2", 0))
        assert nu[0] == pytest.approx(nu0, abs=1e-12), name
        assert nu[0] < nu[1] <= p["nu_inf"] + 1e-12, name  # rises toward nu_inf
    k = TRUE["knight"]
    t = 7.0
    expected = k["nu_inf"] - (k["nu_inf"] - k["nu_0"]) / (1 + k["beta"] * np.log(1 + t / k["tau"]))
    assert LAWS["knight"].evaluate(t, **k) == pytest.approx(expected, rel=1e-14)


def _linz_by_hand(t, nu_inf, nu_0, C, D):
    # psi(t + 1 + D) - psi(1 + D) = sum_{k=1}^{t} 1/(k + D) for an integer t (digamma recurrence)
    return nu_inf + (nu_0 - nu_inf) / (1 + C * D * sum(1 / (k + D) for k in range(1, int(t) + 1)))


#: each law written out from its paper (thesis Sec. 1.2.2), scalar math only: not through LAWS
BY_HAND = {
    "knight": lambda t, nu_inf, nu_0, beta, tau: nu_inf - (nu_inf - nu_0) / (1 + beta * math.log(1 + t / tau)),
    "kww": lambda t, nu_inf, nu_0, tau, beta: nu_inf - (nu_inf - nu_0) * math.exp(-((t / tau) ** beta)),
    "linz": _linz_by_hand,
    "double_exponential": lambda t, nu_inf, A1, tau1, A2, tau2:
        nu_inf - A1 * math.exp(-t / tau1) - A2 * math.exp(-t / tau2),
    "power": lambda t, nu_inf, nu_0, tau, alpha: nu_inf - (nu_inf - nu_0) * (1 + t / tau) ** (-alpha),
}


@pytest.mark.parametrize("law", list(TRUE))
def test_laws_equal_their_closed_forms_written_out(law):
    t = np.array([0.0, 1.0, 2.0, 7.0, 50.0, 333.0])
    expected = [BY_HAND[law](float(ti), **TRUE[law]) for ti in t]
    np.testing.assert_allclose(LAWS[law].evaluate(t, **TRUE[law]), expected, rtol=1e-12, atol=0)


@pytest.mark.parametrize("law", list(TRUE))
def test_fit_recovers_the_parameters_of_data_made_by_the_closed_form(law):
    rng = np.random.default_rng(17)
    nu = np.array([BY_HAND[law](float(t), **TRUE[law]) for t in TAPS]) + rng.normal(0, NOISE, TAPS.size)
    f = fit_relaxation(TAPS, nu, laws=[law])[law]
    assert f.converged, f.message
    for name, value in TRUE[law].items():
        assert 0 < f.stderr[name] < 0.3 * abs(value), (name, f.stderr[name])     # the data pin it down
        assert abs(f.params[name] - value) < 4 * f.stderr[name], (name, f.params[name], value, f.stderr[name])
    assert np.sqrt(f.rss / f.n) == pytest.approx(NOISE, rel=0.15)


@pytest.mark.parametrize("law", list(TRUE))
def test_fit_recovers_the_generating_parameters(law):
    nu = relaxation_curve(law, TAPS, NOISE, seed=11, **TRUE[law])
    f = fit_relaxation(TAPS, nu, laws=[law])[law]
    assert f.converged, f.message
    assert f.unconstrained == ()
    for name, value in TRUE[law].items():
        err = f.stderr[name]
        assert 0 < err < 0.3 * abs(value), (name, err)  # the data constrain every parameter
        assert abs(f.params[name] - value) < 4 * err, (name, f.params[name], value, err)
    # residuals are the noise: rms close to NOISE, no trend left
    assert np.sqrt(f.rss / f.n) == pytest.approx(NOISE, rel=0.15)
    np.testing.assert_allclose(f.residuals, nu - f(TAPS), atol=1e-15)


@pytest.mark.parametrize("law", ["knight", "double_exponential"])
def test_standard_errors_are_calibrated(law):
    """Over 20 noise realizations the pulls (fit - truth)/stderr have unit spread."""
    t = TAPS[:301]
    pulls = []
    for seed in range(20):
        f = fit_relaxation(t, relaxation_curve(law, t, 1e-3, seed=seed, **TRUE[law]), laws=[law])[law]
        assert f.converged, f.message
        pulls.append([(f.params[k] - v) / f.stderr[k] for k, v in TRUE[law].items()])
    pulls = np.asarray(pulls)
    assert np.all(np.abs(pulls.mean(axis=0)) < 0.7), pulls.mean(axis=0)
    assert np.all((pulls.std(axis=0) > 0.55) & (pulls.std(axis=0) < 1.6)), pulls.std(axis=0)


@pytest.mark.parametrize("law", ["kww", "double_exponential", "power"])
def test_model_selection_picks_the_generating_law(law):
    nu = relaxation_curve(law, TAPS, NOISE, seed=3, **TRUE[law])
    result = fit_relaxation(TAPS, nu)
    assert result.best == law, result.summary()
    assert result.indistinguishable == (law,), result.summary()  # every other law is > 2 worse
    assert result.weights[law] == max(result.weights.values())


@pytest.mark.parametrize("law", ["knight", "linz"])
def test_knight_and_linz_agree_to_first_order_and_separate_at_low_noise(law):
    """Linz's law matches Knight's to first order (thesis 1.2.2): at realistic noise the criterion
    cannot tell them apart, with nearly exact data it picks the generating one."""
    noisy = fit_relaxation(TAPS, relaxation_curve(law, TAPS, NOISE, seed=5, **TRUE[law]))
    assert {"knight", "linz"} <= set(noisy.indistinguishable), noisy.summary()
    assert noisy.best in noisy.indistinguishable
    exact = fit_relaxation(TAPS, relaxation_curve(law, TAPS, 1e-6, seed=5, **TRUE[law]))
    assert exact.best == law and exact.indistinguishable == (law,), exact.summary()


def test_weights_sigma_enter_the_fit_and_its_errors():
    rng = np.random.default_rng(2)
    t = TAPS[:401]
    sigma = np.where(np.arange(t.size) % 2 == 0, 2e-4, 5e-3)  # half the taps are 25 times noisier
    nu = relaxation_curve("kww", t, **TRUE["kww"]) + rng.normal(0, 1, t.size) * sigma
    weighted = fit_relaxation(t, nu, sigma=sigma, laws=["kww"])["kww"]
    plain = fit_relaxation(t, nu, laws=["kww"])["kww"]
    assert weighted.chi2_reduced == pytest.approx(1.0, abs=0.15)
    for name, value in TRUE["kww"].items():
        assert abs(weighted.params[name] - value) < 4 * weighted.stderr[name]
        assert weighted.stderr[name] < 0.5 * plain.stderr[name], name
    # relative weights only: the covariance is rescaled by chi^2/dof
    rel = fit_relaxation(t, nu, sigma=10 * sigma, laws=["kww"], absolute_sigma=False)["kww"]
    assert rel.stderr["tau"] == pytest.approx(weighted.stderr["tau"], rel=0.1)


def fake_case(law="kww", n_real=8, seed=0, taps=TAPS[:301]):
    rng = np.random.default_rng(seed)
    curve = relaxation_curve(law, taps, **TRUE[law])
    case = ensemble_case(curve + rng.normal(0, 3e-3, (n_real, taps.size)), taps, name="fake")
    case.count["solids_fraction"][-20:] = 1  # only one realization got this far: no spread to weigh by
    return case


def test_ensemble_fit_weights_by_the_standard_error_and_drops_single_realization_taps():
    case = fake_case()
    result = fit_ensemble_case(case)
    keep = slice(0, case.taps.size - 20)
    np.testing.assert_array_equal(result.taps, case.taps[keep])
    np.testing.assert_allclose(result.sigma, case.std["solids_fraction"][keep] / np.sqrt(8))
    f = result["kww"]
    assert f.converged
    for name, value in TRUE["kww"].items():
        assert abs(f.params[name] - value) < 4 * f.stderr[name], name
    ci = fit_ensemble_case(case, weights="ci95")
    assert ci.sigma[0] == pytest.approx(case.ci95["solids_fraction"][0] / 1.96)
    with pytest.raises(InputError, match="weights"):
        fit_ensemble_case(case, weights="inverse")


def test_a_law_that_cannot_describe_the_data_says_so():
    t = TAPS[:101]
    result = fit_relaxation(t, 0.6 + 1e-4 * t)  # a straight rise: no saturation in sight
    assert result.best is None
    for f in result.fits.values():
        assert not f.converged
        assert f.message and f.message != "converged"
        assert all(np.isnan(v) for v in f.params.values())
        assert np.isnan(f.aic) and np.all(np.isnan(f(t)))
    assert "not converged" in result.summary()


@pytest.mark.parametrize("kwargs,match", [
    (dict(taps=[0, 1, 2], nu=[0.6, 0.61]), "nu must have the length of taps"),
    (dict(taps=np.arange(10), nu=np.r_[np.full(9, 0.6), np.nan]), "nu must be finite"),
    (dict(taps=np.arange(10), nu=np.full(10, 0.6), sigma=np.r_[np.ones(9), -1]), "sigma must be > 0"),
    (dict(taps=np.arange(10), nu=np.full(10, 0.6), laws=["knight", "hong"]), "laws: unknown"),
    (dict(taps=np.arange(5), nu=np.full(5, 0.6)), "need at least 7 points"),
    (dict(taps=-np.arange(10.0), nu=np.full(10, 0.6)), "taps must be >= 0"),
    (dict(taps=np.arange(10), nu=np.full(10, 0.6), criterion="r2"), "criterion"),
])
def test_bad_input_is_named(kwargs, match):
    with pytest.raises(InputError, match=match):
        fit_relaxation(**kwargs)


@pytest.fixture(scope="module")
def kww_run(tmp_path_factory):
    """A run file whose nu(tap) is a noisy KWW curve (no simulation)."""
    scene = tapdem.Scene().replace(n_particles=4, box=(0.12, 0.4, 0.12))
    taps = np.arange(0, 401.0)
    nu = relaxation_curve("kww", taps, NOISE, seed=8, **TRUE["kww"])
    pos = np.array([[0.02, 0.01, 0.02], [0.06, 0.01, 0.06], [0.02, 0.03, 0.06], [0.06, 0.03, 0.02]])
    path = tmp_path_factory.mktemp("fits") / "kww.h5"
    synthetic_run(path, scene, nu[1:], {0: pos, 400: pos}, nu0=nu[0])
    return path, taps, nu


def test_fit_run_includes_the_poured_bed_at_tap_0(kww_run):
    path, taps, nu = kww_run
    result = fit_run(path)
    np.testing.assert_array_equal(result.taps, taps)
    np.testing.assert_array_equal(result.nu, nu)
    assert result.best == "kww"
    late = fit_run(path, laws=["kww"], start_tap=100)
    assert late.taps[0] == 0 and late.taps.size == 301 and late.nu[0] == nu[100]


def test_tapdem_fit_command_prints_the_fit(kww_run, capsys):
    from tapdem.cli import main

    path, _, _ = kww_run
    assert main(["fit", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["best"] == "kww" and out["n_taps"] == 401
    p = out["fits"]["kww"]
    for name, value in TRUE["kww"].items():
        assert abs(p["params"][name] - value) < 4 * p["stderr"][name]
    assert main(["fit", str(path), "--laws", "knight,kww"]) == 0
    text = capsys.readouterr().out
    assert "best by AIC: kww" in text and "knight" in text and "power" not in text
    assert main(["fit", str(path), "--laws", "knight,hong"]) == 2
    assert "laws: unknown ['hong']" in capsys.readouterr().err


def test_module_example_runs():
    import doctest

    assert doctest.testmod(fits).failed == 0
