"""Relaxation laws of the tapping literature (thesis Sec. 1.2.2), fitted to nu(tap) with scipy.

Five laws, each with ``nu(0) = nu_0`` built in (``t`` is the tap number, ``t >= 0``):

========================  ====================================================================
``"knight"``              ``nu_inf - (nu_inf - nu_0) / (1 + beta ln(1 + t/tau))``
                          (Knight et al. 1995, thesis Eq. 1.3 with the sign of D8, docs/model.md §11)
``"kww"``                 ``nu_inf - (nu_inf - nu_0) exp(-(t/tau)^beta)`` (stretched exponential)
``"linz"``                ``nu_inf + (nu_0 - nu_inf) / (1 + C D [psi(t + 1 + D) - psi(1 + D)])``
                          (Linz 1996, thesis Eq. 1.4; psi is the digamma function)
``"double_exponential"``  ``nu_inf - A1 exp(-t/tau1) - A2 exp(-t/tau2)``, ``tau1 < tau2``
                          (Barker & Mehta 1993); ``nu_0 = nu_inf - A1 - A2``
``"power"``               ``nu_inf - (nu_inf - nu_0) (1 + t/tau)^(-alpha)``
                          (Hong et al. 1994, thesis Eq. 1.2, predicts alpha = 2; alpha is free here)
========================  ====================================================================

Fitting: bounded nonlinear least squares (:func:`scipy.optimize.least_squares`, trust-region
reflective) from several starting points per law; the lowest cost wins.  Standard errors come
from the Jacobian at the solution, ``cov = (J^T J)^-1``, scaled by the residual variance
``RSS/(n - k)`` when no ``sigma`` is given (or when ``absolute_sigma=False``).  A fit is reported
as *not converged* (parameters NaN, with a message) when the optimiser fails, a parameter ends on
its bound, or the Jacobian is rank deficient (parameters not identifiable from the data).
Model selection: AIC (``chi^2 + 2k`` with ``sigma``, ``n ln(RSS/n) + 2k`` without); AICc and
BIC are reported as well.  See docs/analysis.md.

>>> import numpy as np
>>> t = np.arange(0, 500.0)
>>> nu = KNIGHT.evaluate(t, nu_inf=0.66, nu_0=0.60, beta=0.5, tau=2.0)
>>> fit = fit_relaxation(t, nu + np.random.default_rng(1).normal(0, 2e-4, t.size))
>>> fit.best in LAWS
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np
from scipy.optimize import least_squares
from scipy.special import digamma

from ..errors import InputError

__all__ = [
    "LAWS",
    "Law",
    "LawFit",
    "RelaxationFit",
    "KNIGHT",
    "KWW",
    "LINZ",
    "DOUBLE_EXPONENTIAL",
    "POWER",
    "fit_relaxation",
    "fit_ensemble_case",
    "ensemble_sigma",
]

#: largest nu a fit may reach (a fit that wants more has not seen the saturation)
_NU_MAX = 1.0
#: relative distance from a bound at which a parameter counts as "on its bound"
_BOUND_TOL = 1e-6
#: singular values of the weighted Jacobian below this fraction of the largest one: not identifiable
_RANK_TOL = 1e-10
#: function evaluations allowed from one starting point (a start that needs more is dropped)
_MAX_NFEV = 500


@dataclass(frozen=True)
class Law:
    """One relaxation law: its name, formula, parameters (with bounds) and model function."""

    name: str
    formula: str
    params: tuple[str, ...]
    meaning: Mapping[str, str]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    func: Callable = field(repr=False)
    grid: Callable = field(repr=False)  #: t -> starting values of the nonlinear parameters
    linear: tuple[int, ...] = (0, 1)  #: parameters in which the law is linear (solved exactly on the grid)

    def evaluate(self, t, *args, **kwargs) -> np.ndarray:
        """The law at taps ``t``, parameters positional (in ``params`` order) or by name."""
        if kwargs:
            missing = [p for p in self.params if p not in kwargs]
            if args or missing:
                raise InputError(f"{self.name}: give every parameter {self.params} by name (missing {missing})")
            args = tuple(kwargs[p] for p in self.params)
        if len(args) != len(self.params):
            raise InputError(f"{self.name}: expected {len(self.params)} parameters {self.params}, got {len(args)}")
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return self.func(np.asarray(t, dtype=float), *map(float, args))


def _knight(t, nu_inf, nu_0, beta, tau):
    return nu_inf - (nu_inf - nu_0) / (1.0 + beta * np.log1p(t / tau))


def _kww(t, nu_inf, nu_0, tau, beta):
    return nu_inf - (nu_inf - nu_0) * np.exp(-np.power(t / tau, beta))


def _linz(t, nu_inf, nu_0, C, D):
    return nu_inf + (nu_0 - nu_inf) / (1.0 + C * D * (digamma(t + 1.0 + D) - digamma(1.0 + D)))


def _double_exponential(t, nu_inf, A1, tau1, A2, tau2):
    return nu_inf - A1 * np.exp(-t / tau1) - A2 * np.exp(-t / tau2)


def _power(t, nu_inf, nu_0, tau, alpha):
    return nu_inf - (nu_inf - nu_0) * np.power(1.0 + t / tau, -alpha)


def _grid(lo: float, hi: float, n: int) -> np.ndarray:
    return np.geomspace(lo, hi, n)


def _span(t) -> float:
    return max(float(np.max(t)), 2.0)


def _grid_knight(t):
    return [(beta, tau) for beta in _grid(1e-2, 1e2, 9) for tau in _grid(1e-2, _span(t), 9)]


def _grid_kww(t):
    return [(tau, beta) for tau in _grid(0.1, 10 * _span(t), 10) for beta in (0.1, 0.2, 0.35, 0.5, 0.7, 1.0, 1.5)]


def _grid_linz(t):
    return [(cd / d, d) for d in _grid(1e-3, 1e4, 9) for cd in _grid(1e-2, 1e2, 9)]


def _grid_double(t):
    taus = _grid(0.1, 10 * _span(t), 10)
    return [(t1, t2) for i, t1 in enumerate(taus) for t2 in taus[i + 1:]]


def _grid_power(t):
    return [(tau, alpha) for tau in _grid(1e-2, _span(t), 9) for alpha in _grid(0.05, 10.0, 9)]


_NU_MEANING = {"nu_inf": "solids fraction approached as t -> infinity", "nu_0": "solids fraction at tap 0"}

KNIGHT = Law(
    "knight", "nu_inf - (nu_inf - nu_0)/(1 + beta*ln(1 + t/tau))", ("nu_inf", "nu_0", "beta", "tau"),
    {**_NU_MEANING, "beta": "strength of the logarithm (dimensionless)", "tau": "time scale (taps)"},
    (0.0, 0.0, 1e-6, 1e-4), (_NU_MAX, _NU_MAX, 1e4, 1e8), _knight, _grid_knight)
KWW = Law(
    "kww", "nu_inf - (nu_inf - nu_0)*exp(-(t/tau)^beta)", ("nu_inf", "nu_0", "tau", "beta"),
    {**_NU_MEANING, "tau": "relaxation time (taps)", "beta": "stretching exponent (dimensionless)"},
    (0.0, 0.0, 1e-4, 1e-3), (_NU_MAX, _NU_MAX, 1e8, 3.0), _kww, _grid_kww)
LINZ = Law(
    "linz", "nu_inf + (nu_0 - nu_inf)/(1 + C*D*[psi(t + 1 + D) - psi(1 + D)])", ("nu_inf", "nu_0", "C", "D"),
    {**_NU_MEANING, "C": "rate constant of the stroboscopic decay law (dimensionless)",
     "D": "shift of the tap count (taps)"},
    (0.0, 0.0, 1e-8, 1e-4), (_NU_MAX, _NU_MAX, 1e4, 1e8), _linz, _grid_linz)
DOUBLE_EXPONENTIAL = Law(
    "double_exponential", "nu_inf - A1*exp(-t/tau1) - A2*exp(-t/tau2)", ("nu_inf", "A1", "tau1", "A2", "tau2"),
    {"nu_inf": _NU_MEANING["nu_inf"], "A1": "amplitude of the fast mode", "tau1": "fast time scale (taps)",
     "A2": "amplitude of the slow mode", "tau2": "slow time scale (taps), tau2 > tau1"},
    (0.0, 0.0, 1e-4, 0.0, 1e-4), (_NU_MAX, 1.0, 1e8, 1.0, 1e8), _double_exponential, _grid_double, (0, 1, 3))
POWER = Law(
    "power", "nu_inf - (nu_inf - nu_0)*(1 + t/tau)^(-alpha)", ("nu_inf", "nu_0", "tau", "alpha"),
    {**_NU_MEANING, "tau": "time scale (taps)", "alpha": "exponent (Hong et al. predict 2)"},
    (0.0, 0.0, 1e-4, 1e-4), (_NU_MAX, _NU_MAX, 1e8, 50.0), _power, _grid_power)

#: name -> Law, in the order of thesis Sec. 1.2.2
LAWS: dict[str, Law] = {law.name: law for law in (KNIGHT, KWW, LINZ, DOUBLE_EXPONENTIAL, POWER)}


@dataclass(frozen=True)
class LawFit:
    """The fit of one law. With ``converged`` false, every number is NaN and ``message`` says why."""

    law: str
    converged: bool
    message: str
    params: dict  #: name -> value (NaN if not converged)
    stderr: dict  #: name -> standard error (NaN if not converged)
    covariance: np.ndarray = field(repr=False)
    residuals: np.ndarray = field(repr=False)  #: data - model at each tap (unweighted)
    n: int = 0  #: data points
    k: int = 0  #: fitted parameters
    rss: float = math.nan  #: sum of squared residuals
    chi2: float = math.nan  #: sum of squared weighted residuals (= rss without sigma)
    aic: float = math.nan
    aicc: float = math.nan
    bic: float = math.nan

    @property
    def chi2_reduced(self) -> float:
        """chi^2/(n - k); about 1 when the law fits and ``sigma`` is right."""
        return self.chi2 / (self.n - self.k) if self.n > self.k else math.nan

    @property
    def formula(self) -> str:
        return LAWS[self.law].formula

    @property
    def unconstrained(self) -> tuple[str, ...]:
        """Parameters whose standard error exceeds their value: the minimum was found, but these
        data do not pin them down (typically nu_inf of a law that has not yet bent over)."""
        return tuple(p for p, v in self.params.items() if self.converged and self.stderr[p] > abs(v))

    def __call__(self, t) -> np.ndarray:
        """The fitted law at taps ``t`` (NaN if the fit did not converge)."""
        if not self.converged:
            return np.full(np.shape(t), np.nan)
        return LAWS[self.law].evaluate(t, **self.params)

    def to_dict(self) -> dict:
        return {"law": self.law, "formula": self.formula, "converged": self.converged, "message": self.message,
                "params": dict(self.params), "stderr": dict(self.stderr), "unconstrained": list(self.unconstrained),
                "n": self.n, "k": self.k,
                "rss": self.rss, "chi2": self.chi2, "chi2_reduced": self.chi2_reduced,
                "aic": self.aic, "aicc": self.aicc, "bic": self.bic}


_CRITERIA = ("aic", "aicc", "bic")


@dataclass(frozen=True)
class RelaxationFit:
    """Every requested law fitted to one nu(tap) curve; ``best`` is the law of smallest criterion."""

    taps: np.ndarray = field(repr=False)
    nu: np.ndarray = field(repr=False)
    sigma: np.ndarray | None = field(repr=False)
    fits: dict  #: law name -> LawFit
    criterion: str = "aic"
    label: str = ""

    def __getitem__(self, law: str) -> LawFit:
        try:
            return self.fits[law]
        except KeyError:
            raise KeyError(f"no fit of law {law!r}; fitted: {sorted(self.fits)}") from None

    @property
    def best(self) -> str | None:
        """Name of the converged law with the smallest ``criterion``; None if none converged."""
        ok = {name: getattr(f, self.criterion) for name, f in self.fits.items() if f.converged}
        return min(ok, key=ok.get) if ok else None

    @property
    def delta(self) -> dict:
        """law -> criterion minus the best one's (0 for the best; NaN if not converged)."""
        best = self.best
        ref = getattr(self.fits[best], self.criterion) if best else math.nan
        return {name: getattr(f, self.criterion) - ref for name, f in self.fits.items()}

    @property
    def weights(self) -> dict:
        """Akaike (or Schwarz) weights exp(-delta/2) normalised over the converged laws."""
        d = {k: v for k, v in self.delta.items() if math.isfinite(v)}
        z = sum(math.exp(-v / 2) for v in d.values())
        return {k: (math.exp(-d[k] / 2) / z if k in d else 0.0) for k in self.fits}

    @property
    def indistinguishable(self) -> tuple[str, ...]:
        """Converged laws within 2 of the best criterion: the data do not decide between them."""
        return tuple(k for k, v in self.delta.items() if math.isfinite(v) and v < 2.0)

    def summary(self) -> str:
        """A plain-text table: per law the parameters with standard errors and the criteria."""
        lines = []
        if self.label:
            lines.append(self.label)
        weighted = "weighted by sigma" if self.sigma is not None else "unweighted"
        lines.append(f"{len(self.taps)} taps ({int(self.taps.min())}-{int(self.taps.max())}), {weighted}; "
                     f"best by {self.criterion.upper()}: {self.best or 'none converged'}")
        delta = self.delta
        for name, f in self.fits.items():
            if not f.converged:
                lines.append(f"  {name:<19s} not converged: {f.message}")
                continue
            ps = ", ".join(f"{p} = {_pm(f.params[p], f.stderr[p])}" for p in LAWS[name].params)
            lines.append(f"  {name:<19s} {ps}")
            lines.append(f"  {'':<19s} AIC {f.aic:.2f}  AICc {f.aicc:.2f}  BIC {f.bic:.2f}  "
                         f"d{self.criterion.upper()} {delta[name]:.2f}  chi2/dof {f.chi2_reduced:.3g}  "
                         f"rms residual {math.sqrt(f.rss / f.n):.2e}")
            if f.unconstrained:
                lines.append(f"  {'':<19s} not constrained by these data (standard error > value): "
                             f"{', '.join(f.unconstrained)}")
        if len(self.indistinguishable) > 1:
            lines.append(f"  within 2 of the best (not distinguished by these data): "
                         f"{', '.join(self.indistinguishable)}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"label": self.label, "criterion": self.criterion, "best": self.best,
                "indistinguishable": list(self.indistinguishable), "n_taps": int(self.taps.size),
                "weighted": self.sigma is not None, "fits": {k: f.to_dict() for k, f in self.fits.items()}}


def _pm(value: float, err: float) -> str:
    if not math.isfinite(err) or err <= 0:
        return f"{value:.5g}"
    digits = max(0, 1 - int(math.floor(math.log10(err))))
    if abs(value) >= 1e5 or digits > 8:
        return f"{value:.4g} +/- {err:.2g}"
    return f"{value:.{digits}f} +/- {err:.{digits}f}"


def _as_1d(name: str, values, n: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a 1-D array of numbers") from None
    if a.ndim != 1:
        raise InputError(f"{name} must be 1-D, got shape {a.shape}")
    if n is not None and a.size != n:
        raise InputError(f"{name} must have the length of taps ({n}), got {a.size}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be finite everywhere ({int(np.sum(~np.isfinite(a)))} NaN or inf values)")
    return a


def _failed(law: Law, message: str, n: int) -> LawFit:
    nan = {p: math.nan for p in law.params}
    k = len(law.params)
    return LawFit(law.name, False, message, nan, dict(nan), np.full((k, k), np.nan), np.full(n, np.nan), n, k)


def _starts(law: Law, t, nu, w, lo, hi, keep: int = 3):
    """Starting points: on a grid of the nonlinear parameters, the linear ones (``law.linear``)
    solved exactly by weighted linear least squares (variable projection); the ``keep`` best."""
    k = len(law.params)
    lin = list(law.linear)
    nonlin = [i for i in range(k) if i not in lin]
    inner_lo, inner_hi = lo + 1e-6 * (1 + np.abs(lo)), hi - 1e-6 * (1 + np.abs(hi))
    found = []
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for g in law.grid(t):
            p = np.zeros(k)
            p[nonlin] = g
            cols = []
            for i in lin:
                q = p.copy()
                q[i] = 1.0
                cols.append(law.func(t, *q))
            a = np.stack(cols, axis=1) * w[:, None]
            if not np.all(np.isfinite(a)):
                continue
            try:
                c = np.linalg.lstsq(a, nu * w, rcond=None)[0]
            except np.linalg.LinAlgError:
                continue
            p[lin] = c
            p = np.clip(p, inner_lo, inner_hi)
            cost = float(np.sum(((law.func(t, *p) - nu) * w) ** 2))
            if math.isfinite(cost):
                found.append((cost, p))
    found.sort(key=lambda cp: cp[0])
    return [p for _, p in found[:keep]]


def _fit_one(law: Law, t, nu, sigma, absolute_sigma: bool) -> LawFit:
    n, k = t.size, len(law.params)
    w = 1.0 / sigma if sigma is not None else np.ones_like(nu)
    lo, hi = np.array(law.lower), np.array(law.upper)

    def resid(p):
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            r = (law.func(t, *p) - nu) * w
        return np.where(np.isfinite(r), r, 1e6)

    best = None
    for x0 in _starts(law, t, nu, w, lo, hi):
        try:
            r = least_squares(resid, x0, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=_MAX_NFEV,
                              xtol=1e-12, ftol=1e-12, gtol=1e-12)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            continue
        if r.status > 0 and np.isfinite(r.cost) and (best is None or r.cost < best.cost):
            best = r
    if best is None:
        return _failed(law, "the optimiser did not converge from any starting point", n)
    p = best.x.copy()
    if law is DOUBLE_EXPONENTIAL and p[2] > p[4]:  # name the fast mode 1
        p = p[[0, 3, 4, 1, 2]]
        best.jac = best.jac[:, [0, 3, 4, 1, 2]]
    with np.errstate(over="ignore", invalid="ignore"):
        model = law.func(t, *p)
    if not np.all(np.isfinite(model)):
        return _failed(law, "the fitted law is not finite at every tap", n)
    on_bound = [name for name, v, a, b in zip(law.params, p, lo, hi)
                if abs(v - a) <= _BOUND_TOL * (1 + abs(a)) or abs(v - b) <= _BOUND_TOL * (1 + abs(b))]
    if on_bound:
        return _failed(law, f"{', '.join(on_bound)} ran to the bound of the allowed range: the law does not "
                            "describe these data with finite parameters", n)
    J = best.jac
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    if s.size < k or s[-1] <= _RANK_TOL * s[0]:
        return _failed(law, "parameters not identifiable from these data (rank-deficient Jacobian)", n)
    cov = (vt.T / s**2) @ vt
    residuals = nu - model
    rss = float(np.sum(residuals**2))
    chi2 = float(np.sum((residuals * w) ** 2))
    dof = n - k
    if sigma is None or not absolute_sigma:
        cov = cov * (chi2 / dof)
    err = np.sqrt(np.diag(cov))
    if not np.all(np.isfinite(err)):
        return _failed(law, "standard errors are not finite", n)
    if sigma is not None:
        aic = chi2 + 2 * k
        bic = chi2 + k * math.log(n)
    else:
        floor = max(rss / n, 1e-300)  # an exact fit would give -inf
        aic = n * math.log(floor) + 2 * k
        bic = n * math.log(floor) + k * math.log(n)
    aicc = aic + 2 * k * (k + 1) / (n - k - 1)
    return LawFit(law.name, True, "converged", dict(zip(law.params, map(float, p))),
                  dict(zip(law.params, map(float, err))), cov, residuals, n, k, rss, chi2, aic, aicc, bic)


def fit_relaxation(taps, nu, sigma=None, laws=None, *, criterion: str = "aic", absolute_sigma: bool = True,
                   label: str = "") -> RelaxationFit:
    """Fit the relaxation laws of thesis Sec. 1.2.2 to a solids fraction curve nu(tap).

    Parameters
    ----------
    taps : (n,) array
        Tap numbers ``t >= 0`` (0 is the poured bed); each law has ``nu(0) = nu_0``.
    nu : (n,) array
        Solids fraction after each tap.
    sigma : (n,) array, optional
        Standard uncertainty of each ``nu`` (e.g. the ensemble's standard error of the mean); the
        residuals are weighted by ``1/sigma``. Without it, every point has equal weight and the
        standard errors are scaled by the residual variance.
    laws : sequence of str, optional
        Subset of :data:`LAWS` (default: all five).
    criterion : {"aic", "aicc", "bic"}
        Information criterion that chooses ``best``.
    absolute_sigma : bool
        With ``sigma``: take it as the true uncertainty (default), or only as relative weights
        (the covariance is then scaled by chi^2/(n - k), as in :func:`scipy.optimize.curve_fit`).

    Returns
    -------
    RelaxationFit
        ``.best`` (a law name or None), ``.fits[name]`` / ``[name]`` -> :class:`LawFit` with
        ``.params``, ``.stderr``, ``.residuals``, ``.aic``, ``.converged``, ``.message``.
    """
    t = _as_1d("taps", taps)
    y = _as_1d("nu", nu, t.size)
    if np.any(t < 0):
        raise InputError("taps must be >= 0 (tap numbers; 0 is the poured bed)")
    if np.unique(t).size != t.size:
        raise InputError("taps must not repeat")
    s = None
    if sigma is not None:
        s = _as_1d("sigma", sigma, t.size)
        if np.any(s <= 0):
            raise InputError(f"sigma must be > 0 everywhere ({int(np.sum(s <= 0))} values are not); "
                             "drop those taps or pass sigma=None")
    if laws is None:
        names = list(LAWS)
    else:
        names = [laws] if isinstance(laws, str) else list(laws)
        unknown = [x for x in names if x not in LAWS]
        if unknown or not names:
            raise InputError(f"laws: unknown {unknown or 'empty list'}; allowed: {', '.join(LAWS)}")
    if criterion not in _CRITERIA:
        raise InputError(f"criterion must be one of {_CRITERIA}, got {criterion!r}")
    k_max = max(len(LAWS[x].params) for x in names)
    if t.size < k_max + 2:
        raise InputError(f"taps: need at least {k_max + 2} points to fit {k_max} parameters, got {t.size}")
    fits = {x: _fit_one(LAWS[x], t, y, s, absolute_sigma) for x in names}
    return RelaxationFit(t, y, s, fits, criterion, label)


def ensemble_sigma(case, obs: str = "solids_fraction", weights: str = "sem"):
    """Taps, mean and per-tap uncertainty of an ensemble case, dropping taps with fewer than two
    realizations (no spread to weigh by).

    ``weights="sem"``: ``std/sqrt(count)``, the standard error of the mean; ``"ci95"``: the half
    width of the 95 % interval divided by 1.96 (the same, up to the t-quantile the ensemble used).
    """
    if weights not in ("sem", "ci95"):
        raise InputError(f"weights must be 'sem' or 'ci95', got {weights!r}")
    taps = np.asarray(case.taps, dtype=float)
    mean = np.asarray(case.mean[obs], dtype=float)
    count = np.asarray(case.count[obs], dtype=float)
    if weights == "sem":
        with np.errstate(invalid="ignore", divide="ignore"):
            sigma = np.asarray(case.std[obs], dtype=float) / np.sqrt(count)
    else:
        sigma = np.asarray(case.ci95[obs], dtype=float) / 1.96
    keep = (count >= 2) & np.isfinite(sigma) & (sigma > 0) & np.isfinite(mean)
    return taps[keep], mean[keep], sigma[keep]


def fit_ensemble_case(case, laws=None, weights: str = "sem", obs: str = "solids_fraction", name: str | None = None,
                      **kwargs) -> RelaxationFit:
    """Fit the ensemble mean of one case (the :func:`tapdem.open_ensemble` interface: ``taps``,
    ``mean``, ``std``, ``ci95``, ``count``), weighted by its per-tap uncertainty
    (:func:`ensemble_sigma`); ``name`` labels the result."""
    t, mean, sigma = ensemble_sigma(case, obs, weights)
    name = name or getattr(case, "name", None) or ""
    label = f"ensemble case {name}".rstrip() + f", weights {weights}"
    return fit_relaxation(t, mean, sigma=sigma, laws=laws, label=label, **kwargs)
