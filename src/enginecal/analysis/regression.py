"""Regression statistics of log-linear models: OLS with t-tests, Box–Cox, backward elimination.

The statistics of the combustion-stability analysis (dissertation §4.5), written for any
positive response regressed on its logarithm, ln y = b0 + Σ b_j x_j + ε:

* :func:`fit_ols` — OLS (statsmodels) with coefficients, standard errors, t and p values and
  confidence intervals (the layout of Tables 4-2 and 4-3, t-test eqs. 4-12…4-14) and the
  Shapiro–Wilk test of the residuals (scipy);
* :func:`box_cox_check` — is the log transform appropriate? (eqs. 4-17…4-20: profile-likelihood
  Box–Cox exponent with its interval, the mean–spread power of eq. 4-20, Breusch–Pagan);
* :func:`backward_elimination` — drop the least significant variable while the fit stays
  adequate (Fig. 4-6);
* :func:`normal_probability_points` — the points of a normal probability plot (eq. 4-15);
* :func:`holdout_split` — a reproducible hold-out mask.

The response column defaults to ``cov_imep_pct`` (COV of IMEP [%]), the stability analysis's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["BoxCoxCheck", "EliminationStep", "OLSFit", "backward_elimination", "box_cox_check",
           "fit_ols", "holdout_split", "normal_probability_points"]

RESPONSE = "cov_imep_pct"
"""The default response column (its logarithm is regressed)."""


@dataclass
class OLSFit:
    """OLS of ln(COV_IMEP) on some variables (eq. 4-16; t-test 4-12…4-14; Tables 4-2, 4-3).

    ``coef``/``std_err``/``t``/``p``/``ci_low``/``ci_high`` are keyed by ``const`` and the
    variable names (95 % intervals, or 1 − alpha of the fit). ``normality`` is the Shapiro–Wilk
    test of the residuals (scipy.stats.shapiro): statistic W and p value; ``sigma_ln`` the
    residual standard deviation on the ln scale.
    """

    variables: list[str]
    n: int
    coef: dict[str, float]
    std_err: dict[str, float]
    t: dict[str, float]
    p: dict[str, float]
    ci_low: dict[str, float]
    ci_high: dict[str, float]
    r2: float
    adj_r2: float
    sigma_ln: float
    normality: dict[str, Any]
    residuals: np.ndarray = field(repr=False)
    fitted_ln: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        """Plain-JSON form (residuals left out)."""
        terms = ["const", *self.variables]
        return {
            "variables": list(self.variables), "n": self.n, "r2": self.r2,
            "adj_r2": self.adj_r2, "sigma_ln": self.sigma_ln, "normality": self.normality,
            "terms": [{"term": k, "coef": self.coef[k], "std_err": self.std_err[k],
                       "t": self.t[k], "p": self.p[k], "ci_low": self.ci_low[k],
                       "ci_high": self.ci_high[k]} for k in terms],
        }


def fit_ols(table, variables: Sequence[str], ci_level: float = 0.95,
            response: str = RESPONSE) -> OLSFit:
    """OLS of ln(cov_imep_pct) on ``variables`` with a constant (eqs. 4-5…4-14, 4-16).

    ``table``: a DataFrame (or mapping of columns) with the ``response`` (> 0; default
    cov_imep_pct [%]) and the variables in their public units. Returns an :class:`OLSFit`;
    residual normality by Shapiro–Wilk.
    """
    import statsmodels.api as sm
    from scipy import stats

    y = np.log(np.asarray(table[response], dtype=float))
    variables = list(variables)
    if variables:
        x = np.column_stack([np.asarray(table[v], dtype=float) for v in variables])
        exog = np.column_stack([np.ones(y.size), x])
    else:
        exog = np.ones((y.size, 1))
    res = sm.OLS(y, exog).fit()
    names = ["const", *variables]
    ci = np.asarray(res.conf_int(alpha=1.0 - ci_level))
    resid = np.asarray(res.resid)
    if resid.size >= 3 and np.ptp(resid) > 0:
        w, p_norm = stats.shapiro(resid)
    else:
        w, p_norm = math.nan, math.nan

    def d(vals) -> dict[str, float]:
        return {k: float(v) for k, v in zip(names, np.asarray(vals), strict=True)}

    return OLSFit(
        variables=variables, n=int(y.size), coef=d(res.params), std_err=d(res.bse),
        t=d(res.tvalues), p=d(res.pvalues), ci_low=d(ci[:, 0]), ci_high=d(ci[:, 1]),
        r2=float(res.rsquared), adj_r2=float(res.rsquared_adj),
        sigma_ln=float(np.sqrt(res.scale)),
        normality={"test": "shapiro-wilk", "statistic": float(w), "p_value": float(p_norm)},
        residuals=resid, fitted_ln=np.asarray(res.fittedvalues),
    )


@dataclass
class BoxCoxCheck:
    """Is the log transform of COV appropriate? (dissertation eqs. 4-17…4-20).

    * ``lambda_hat`` and ``lambda_ci``: maximum-likelihood Box–Cox exponent of the linear model
      z(λ) = Xβ + ε on the given variables (profile likelihood with the Jacobian term
      (λ − 1) Σ ln y, interval from the χ²₁ likelihood-ratio bound); ``log_in_ci`` says whether
      λ = 0 (eq. 4-17, ln) lies inside.
    * ``alpha_mean_power`` (with ``alpha_ci``): the exponent α of σ_y ∝ μ^α (eq. 4-20),
      estimated by regressing ln|y − μ̂| on ln μ̂ with μ̂ the fitted COV of the log model;
      ``lambda_variance = 1 − α`` is the variance-stabilising exponent of (4-20) (ln ⇔ α = 1).
    * ``breusch_pagan_p``: Breusch–Pagan test of the log-model residuals against the variables
      (statsmodels): small values mean the ln scale is still heteroscedastic.
    * ``log_appropriate``: λ = 0 inside the interval and Breusch–Pagan p ≥ alpha.
    """

    lambda_hat: float
    lambda_ci: tuple[float, float]
    log_in_ci: bool
    alpha_mean_power: float
    alpha_ci: tuple[float, float]
    lambda_variance: float
    breusch_pagan_p: float
    alpha: float
    log_appropriate: bool
    verdict: str

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def box_cox_check(table, variables: Sequence[str], alpha: float = 0.05,
                  ci_level: float = 0.95, response: str = RESPONSE) -> BoxCoxCheck:
    """Box–Cox check of the log transform of ``response`` (eqs. 4-17…4-20); see
    :class:`BoxCoxCheck`."""
    import statsmodels.api as sm
    from scipy import optimize, special, stats
    from statsmodels.stats.diagnostic import het_breuschpagan

    y = np.asarray(table[response], dtype=float)
    x = np.column_stack([np.ones(y.size)] + [np.asarray(table[v], dtype=float)
                                             for v in variables])
    n = y.size
    sum_ln = float(np.sum(np.log(y)))
    # scale y by its geometric mean for conditioning (λ-independent shift of the likelihood)
    gm = math.exp(sum_ln / n)
    ys = y / gm
    q, _ = np.linalg.qr(x)

    def llf(lam: float) -> float:
        z = special.boxcox(ys, lam)
        r = z - q @ (q.T @ z)
        rss = float(r @ r)
        return -0.5 * n * math.log(max(rss, 1e-300) / n)  # Jacobian vanishes for ys (gm = 1)

    grid = np.linspace(-3.0, 4.0, 141)
    vals = np.array([llf(g) for g in grid])
    i = int(np.argmax(vals))
    lo_b, hi_b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    opt = optimize.minimize_scalar(lambda lam: -llf(lam), bounds=(lo_b, hi_b), method="bounded")
    lam_hat, l_max = float(opt.x), -float(opt.fun)
    cut = 0.5 * float(stats.chi2.ppf(ci_level, 1))

    def g(lam: float) -> float:
        return llf(lam) - (l_max - cut)

    lo = optimize.brentq(g, grid[0], lam_hat) if g(grid[0]) < 0 else -math.inf
    hi = optimize.brentq(g, lam_hat, grid[-1]) if g(grid[-1]) < 0 else math.inf
    log_in = bool(lo <= 0.0 <= hi)

    # (4-20): σ_y ∝ μ^α, from the log model's fitted means
    fit = sm.OLS(np.log(y), x).fit()
    mu = np.exp(np.asarray(fit.fittedvalues))
    absr = np.abs(y - mu)
    keep = absr > 0
    aux = sm.OLS(np.log(absr[keep]), sm.add_constant(np.log(mu[keep]))).fit()
    a_hat = float(aux.params[1])
    a_ci = tuple(float(v) for v in np.asarray(aux.conf_int(alpha=1.0 - ci_level))[1])
    bp_p = float(het_breuschpagan(np.asarray(fit.resid), x)[1]) if x.shape[1] > 1 else math.nan
    homo = not (bp_p < alpha)
    ok = log_in and homo
    if ok:
        verdict = (f"log transform appropriate: λ = {lam_hat:.2f} [{lo:.2f}, {hi:.2f}] contains 0,"
                   f" ln-scale residuals homoscedastic (Breusch–Pagan p = {bp_p:.3f})")
    else:
        why = []
        if not log_in:
            why.append(f"λ = {lam_hat:.2f} [{lo:.2f}, {hi:.2f}] excludes 0")
        if not homo:
            why.append(f"ln-scale residuals heteroscedastic (Breusch–Pagan p = {bp_p:.3g})")
        verdict = "log transform NOT appropriate: " + "; ".join(why)
    return BoxCoxCheck(lambda_hat=lam_hat, lambda_ci=(float(lo), float(hi)), log_in_ci=log_in,
                       alpha_mean_power=a_hat, alpha_ci=(a_ci[0], a_ci[1]),
                       lambda_variance=1.0 - a_hat, breusch_pagan_p=bp_p, alpha=alpha,
                       log_appropriate=ok, verdict=verdict)


@dataclass
class EliminationStep:
    """One step of backward elimination (Fig. 4-6): the fit, the variable tried, the decision.

    ``candidate`` is the least significant variable of ``fit`` (largest p above alpha), None
    when all are significant; ``reduced`` the fit without it; ``accepted`` whether it was
    dropped; ``reason`` one line.
    """

    step: int
    fit: OLSFit
    candidate: str | None
    reduced: OLSFit | None
    accepted: bool
    reason: str

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return {"step": self.step, "variables": list(self.fit.variables),
                "adj_r2": self.fit.adj_r2, "normality_p": self.fit.normality["p_value"],
                "p_values": {v: self.fit.p[v] for v in self.fit.variables},
                "candidate": self.candidate,
                "reduced_adj_r2": None if self.reduced is None else self.reduced.adj_r2,
                "reduced_normality_p": None if self.reduced is None
                else self.reduced.normality["p_value"],
                "accepted": self.accepted, "reason": self.reason}


def backward_elimination(table, variables: Sequence[str], alpha: float = 0.05,
                         adj_r2_tol: float = 0.02, normality_alpha: float = 0.05,
                         response: str = RESPONSE) -> tuple[OLSFit, list[EliminationStep]]:
    """Backward elimination of §4.5.3 (Fig. 4-6) on one CMV position's rows.

    Start from all ``variables``; repeatedly take the variable with the largest p value; if it
    is above ``alpha`` and the fit without it stays adequate — adjusted R² drops by no more
    than ``adj_r2_tol`` and the residuals stay normal (Shapiro–Wilk p ≥ ``normality_alpha``,
    or the current fit already failed that test) — drop it; otherwise stop and keep the current
    equations (the previous ones are the best, §4.5.3). Returns (final fit, steps).
    """
    current = fit_ols(table, variables, response=response)
    steps: list[EliminationStep] = []
    while True:
        k = len(steps) + 1
        if not current.variables:
            steps.append(EliminationStep(k, current, None, None, False, "no variables left"))
            break
        worst = max(current.variables, key=lambda v: current.p[v])
        if not current.p[worst] > alpha:
            steps.append(EliminationStep(k, current, None, None, False,
                                         f"all variables significant (p ≤ {alpha:g})"))
            break
        reduced = fit_ols(table, [v for v in current.variables if v != worst],
                          response=response)
        d_adj = current.adj_r2 - reduced.adj_r2
        was_normal = not current.normality["p_value"] < normality_alpha
        still_normal = not reduced.normality["p_value"] < normality_alpha
        if d_adj > adj_r2_tol:
            steps.append(EliminationStep(
                k, current, worst, reduced, False,
                f"keep {worst} (p = {current.p[worst]:.3g}): adjusted R² would drop by "
                f"{d_adj:.3f} > {adj_r2_tol:g}"))
            break
        if was_normal and not still_normal:
            steps.append(EliminationStep(
                k, current, worst, reduced, False,
                f"keep {worst} (p = {current.p[worst]:.3g}): residuals would fail normality "
                f"(Shapiro–Wilk p = {reduced.normality['p_value']:.3g})"))
            break
        steps.append(EliminationStep(
            k, current, worst, reduced, True,
            f"drop {worst} (p = {current.p[worst]:.3g} > {alpha:g}): adjusted R² "
            f"{current.adj_r2:.3f} → {reduced.adj_r2:.3f}, Shapiro–Wilk p "
            f"{reduced.normality['p_value']:.3g}"))
        current = reduced
    return current, steps


def normal_probability_points(residuals) -> tuple[np.ndarray, np.ndarray]:
    """(ordered residuals r_(i), Φ⁻¹(p_i)) with p_i = (i − 0.5)/N (eq. 4-15)."""
    from scipy import stats

    r = np.sort(np.asarray(residuals, dtype=float))
    p = (np.arange(1, r.size + 1) - 0.5) / r.size
    return r, stats.norm.ppf(p)


def holdout_split(n: int, fraction: float, seed: int) -> np.ndarray:
    """Boolean mask of the held-out rows (reproducible: numpy default_rng(seed))."""
    n_test = max(1, round(fraction * n))
    idx = np.random.default_rng(seed).permutation(n)[:n_test]
    mask = np.zeros(n, dtype=bool)
    mask[idx] = True
    return mask
