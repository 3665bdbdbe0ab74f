"""Monte-Carlo statistics of mistuned forced response (thesis 6.4.6 and Appendix A6)."""

from patopt.stats.descriptive import (
    DISTRIBUTIONS,
    Fit,
    chi_square_test,
    exceedance,
    fit_all,
    fit_distribution,
    ks_test,
    moments,
    sturges_bins,
)
from patopt.stats.montecarlo import MonteCarloResult, monte_carlo, random_deviations

__all__ = [
    "DISTRIBUTIONS",
    "Fit",
    "MonteCarloResult",
    "chi_square_test",
    "exceedance",
    "fit_all",
    "fit_distribution",
    "ks_test",
    "moments",
    "monte_carlo",
    "random_deviations",
    "sturges_bins",
]
