"""Moments with confidence intervals, distribution fits and goodness of fit (thesis A6).

Pure functions of sample arrays; they know nothing about models or files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.stats as st

__all__ = [
    "DISTRIBUTIONS",
    "Fit",
    "moments",
    "fit_distribution",
    "fit_all",
    "ks_test",
    "chi_square_test",
    "sturges_bins",
    "exceedance",
]

#: The theoretical distributions of the thesis, by name, with their scipy family.
DISTRIBUTIONS = {
    "gaussian": st.norm,
    "rayleigh": st.rayleigh,
    "gamma": st.gamma,
    "beta": st.beta,
    "uniform": st.uniform,
    "weibull": st.weibull_min,
    "gumbel_max": st.gumbel_r,
    "gumbel_min": st.gumbel_l,
}


def moments(x, confidence: float = 0.95) -> dict:
    """First four moments with confidence intervals (thesis eqs. 6-2 to 6-12).

    Parameters
    ----------
    x : array_like, shape (n,)
        Sample, n >= 4.
    confidence : float
        Confidence level ``1 - p`` of the intervals, in (0, 1).

    Returns
    -------
    dict
        ``n``, ``mean``, ``variance`` (n-1 denominator), ``std``, ``skewness`` and
        ``kurtosis`` (excess, both with the thesis' (n-1) normalisation), and the intervals
        ``mean_ci`` (Student t with n-1 dof, eq. 6-7), ``variance_ci`` (chi-square, 6-8),
        ``skewness_ci`` and ``kurtosis_ci`` (Tchebyshev: estimate +- sqrt(D/p), with
        D_a = 6(n-1)/((n+1)(n+3)), D_e = 24n(n-2)(n-3)/((n+1)^2(n+3)(n+5)), eqs. 6-9 to 6-12).
    """
    x = np.asarray(x, dtype=float).ravel()
    n = x.size
    if n < 4:
        raise ValueError(f"moments need at least 4 values, got {n}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    p = 1.0 - confidence
    f = n - 1
    mean = x.mean()
    var = ((x - mean) ** 2).sum() / f
    std = np.sqrt(var)
    if std > 0:
        skew = ((x - mean) ** 3).sum() / (f * std**3)
        kurt = ((x - mean) ** 4).sum() / (f * std**4) - 3.0
    else:
        skew, kurt = 0.0, -3.0
    half = std * st.t.ppf(1 - p / 2, f) / np.sqrt(n)
    d_a = 6.0 * (n - 1) / ((n + 1) * (n + 3))
    d_e = 24.0 * n * (n - 2) * (n - 3) / ((n + 1) ** 2 * (n + 3) * (n + 5))
    return {
        "n": n,
        "mean": mean,
        "variance": var,
        "std": std,
        "skewness": skew,
        "kurtosis": kurt,
        "mean_ci": (mean - half, mean + half),
        "variance_ci": (f * var / st.chi2.ppf(1 - p / 2, f), f * var / st.chi2.ppf(p / 2, f)),
        "skewness_ci": (skew - np.sqrt(d_a / p), skew + np.sqrt(d_a / p)),
        "kurtosis_ci": (kurt - np.sqrt(d_e / p), kurt + np.sqrt(d_e / p)),
    }


@dataclass(frozen=True)
class Fit:
    """A maximum-likelihood fit and its goodness of fit.

    Attributes
    ----------
    name : str
        Key of :data:`DISTRIBUTIONS`.
    params : tuple of float
        scipy's parameters (shapes..., loc, scale).
    ks_statistic : float
        Kolmogorov-Smirnov D.
    ks_lambda : float
        ``D * sqrt(n)``.
    ks_critical : float
        ``lambda_alpha`` of the Kolmogorov distribution (1.63 at alpha = 0.01).
    ks_accept : bool
        ``lambda <= lambda_alpha``.
    chi2_statistic, chi2_critical : float
    chi2_dof : int
        Non-empty bins - 1 - fitted parameters.
    chi2_accept : bool
    log_likelihood : float
    """

    name: str
    params: tuple
    ks_statistic: float
    ks_lambda: float
    ks_critical: float
    ks_accept: bool
    chi2_statistic: float
    chi2_dof: int
    chi2_critical: float
    chi2_accept: bool
    log_likelihood: float

    @property
    def distribution(self):
        """The frozen scipy distribution."""
        return DISTRIBUTIONS[self.name](*self.params)


def sturges_bins(n: int) -> int:
    """Number of histogram bins by Sturges' rule, ``round(1 + 3.3 log10 n)``."""
    return int(round(1 + 3.3 * np.log10(n)))


def ks_test(x, dist, alpha: float = 0.01) -> tuple[float, float, float, bool]:
    """Kolmogorov-Smirnov test of a sample against a frozen distribution.

    Returns
    -------
    D, lambda, lambda_alpha, accept
        ``D = max |F(x) - F_n(x)|``, ``lambda = D sqrt(n)``, the critical value of the
        asymptotic Kolmogorov distribution at significance ``alpha``, and whether
        ``lambda <= lambda_alpha``.
    """
    x = np.sort(np.asarray(x, dtype=float).ravel())
    n = x.size
    cdf = dist.cdf(x)
    i = np.arange(1, n + 1)
    d = max((i / n - cdf).max(), (cdf - (i - 1) / n).max())
    lam = d * np.sqrt(n)
    crit = st.kstwobign.ppf(1 - alpha)
    return float(d), float(lam), float(crit), bool(lam <= crit)


def chi_square_test(x, dist, n_params: int, alpha: float = 0.01, bins: int | None = None):
    """Pearson's chi-square test with equal-width bins (Sturges' rule by default).

    The bins split ``[min x, max x]`` into ``bins`` equal parts; the outer two extend to
    -inf and +inf so the expected probabilities sum to one. Empty bins are dropped, and
    the degrees of freedom are ``non-empty bins - 1 - n_params``.

    Returns
    -------
    statistic, dof, critical, accept, observed, expected
    """
    x = np.asarray(x, dtype=float).ravel()
    n = x.size
    k = sturges_bins(n) if bins is None else int(bins)
    edges = np.linspace(x.min(), x.max(), k + 1)
    observed = np.histogram(x, edges)[0]
    cdf = dist.cdf(edges)
    cdf[0], cdf[-1] = 0.0, 1.0
    expected = n * np.diff(cdf)
    keep = observed > 0
    with np.errstate(divide="ignore"):
        stat = float((((observed - expected) ** 2) / np.maximum(expected, 1e-300))[keep].sum())
    dof = int(keep.sum() - 1 - n_params)
    if dof < 1:
        return stat, dof, float("nan"), False, observed, expected
    crit = float(st.chi2.ppf(1 - alpha, dof))
    return stat, dof, crit, bool(stat <= crit), observed, expected


def fit_distribution(x, name: str, alpha: float = 0.01) -> Fit:
    """Maximum-likelihood fit of one distribution, with KS and chi-square verdicts."""
    if name not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}, got {name!r}")
    x = np.asarray(x, dtype=float).ravel()
    family = DISTRIBUTIONS[name]
    if name == "beta":
        # the MLE of a four-parameter beta needs the support to enclose the data
        span = np.ptp(x) or 1.0
        guess = (2.0, 2.0, x.min() - 0.01 * span, 1.02 * span)
        params = family.fit(x, *guess[:2], loc=guess[2], scale=guess[3])
    else:
        params = family.fit(x)
    dist = family(*params)
    d, lam, crit, ok = ks_test(x, dist, alpha)
    stat, dof, c_crit, c_ok, _, _ = chi_square_test(x, dist, len(params), alpha)
    with np.errstate(divide="ignore"):
        ll = float(np.sum(dist.logpdf(x)))
    return Fit(name, tuple(float(p) for p in params), d, lam, crit, ok, stat, dof, c_crit, c_ok, ll)


def fit_all(x, names=None, alpha: float = 0.01) -> list[Fit]:
    """Fit every named distribution; sorted best first (smallest KS statistic).

    Parameters
    ----------
    x : array_like, shape (n,)
        Sample.
    names : sequence of str, optional
        Keys of :data:`DISTRIBUTIONS` (default: all eight).
    alpha : float
        Significance level of the goodness-of-fit verdicts.

    Returns
    -------
    list of Fit
        Fits that failed to converge are left out.
    """
    names = list(DISTRIBUTIONS) if names is None else list(names)
    fits = []
    for name in names:
        try:
            fits.append(fit_distribution(x, name, alpha))
        except (ValueError, RuntimeError, FloatingPointError):
            continue  # a fit that fails to converge is simply not a candidate
    return sorted(fits, key=lambda f: f.ks_statistic)


def exceedance(x, level: float, confidence: float = 0.95, fit: Fit | None = None) -> dict:
    """Probability that a sample value exceeds ``level``.

    Returns
    -------
    dict
        ``empirical`` (k/n), its exact Clopper-Pearson interval ``ci``, and ``fitted``
        (``1 - F(level)`` of the fit, if given).
    """
    x = np.asarray(x, dtype=float).ravel()
    n = x.size
    k = int((x > level).sum())
    a = 1 - confidence
    lo = 0.0 if k == 0 else float(st.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(st.beta.ppf(1 - a / 2, k + 1, n - k))
    out = {"level": level, "empirical": k / n, "ci": (lo, hi)}
    if fit is not None:
        out["fitted"] = float(fit.distribution.sf(level))
    return out
