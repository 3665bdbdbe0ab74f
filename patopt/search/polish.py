"""Free-form polish: every blade's deviation optimised from a parameterised pattern.

A family's best pattern has few parameters; freeing all N deviations (each bounded,
``|d_j| <= bound``) can lower the response further. The objective is the largest blade
AF over the engine orders and over a set of perturbations (the zero perturbation gives
the nominal AF; seeded draws give a sample-average approximation of the robust worst
case), made smooth by a log-sum-exp with increasing sharpness ``beta``:

    F_beta(d) = max_i a_i + log(sum_i exp(beta (a_i - max_i a_i))) / beta,

which lies within ``log(count) / beta`` above the max. Its gradient is the softmax-
weighted sum of the blade peaks' exact gradients (:func:`patopt.robustness.gradients.
peak_gradients`; peaks of negligible weight are skipped), minimised by L-BFGS-B under
the bounds. The polish never returns a pattern worse than its start (in the true max).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from patopt.engine.response import forced_response
from patopt.robustness.gradients import dynamic_system, peak_gradients

__all__ = ["PolishResult", "polish_free", "smooth_max"]

#: Peaks whose softmax weight is below this are left out of the gradient.
WEIGHT_FLOOR = 1e-9


@dataclass
class PolishResult:
    """Outcome of :func:`polish_free`.

    Attributes
    ----------
    deviations : ndarray, shape (N,)
        The polished pattern (fractions).
    start_value, value : float
        The objective (max blade AF over EOs and perturbations) of the start and of the
        polished pattern.
    evaluations : int
        Forced responses (each of the whole perturbation set) spent.
    """

    deviations: np.ndarray
    start_value: float
    value: float
    evaluations: int

    @property
    def gain(self) -> float:
        """Relative reduction of the objective, ``1 - value / start_value``."""
        return 1.0 - self.value / self.start_value


def smooth_max(values, beta):
    """Log-sum-exp smooth max of ``values`` (any shape) and its softmax weights."""
    v = np.asarray(values, dtype=float)
    top = v.max()
    w = np.exp(beta * (v - top))
    total = w.sum()
    return top + np.log(total) / beta, w / total


def _objective(model, eos, perturbations, band):
    count = [0]

    def value_grad(d, beta):
        x = d[None, :] + perturbations
        res = forced_response(model, x, eos, band=band)
        count[0] += 1
        a = res.blade_peaks  # (S, N, E)
        if beta is None:
            return float(a.max()), None
        f, w = smooth_max(a, beta)
        p, k, e = np.nonzero(w > WEIGHT_FLOOR)
        sysm = dynamic_system(model, x, eos)
        g, *_ = peak_gradients(sysm, p, k, e, res.blade_peak_frequency[p, k, e])
        g /= res.tuned_peak[e][:, None]
        return f, (w[p, k, e][:, None] * g).sum(axis=0)

    return value_grad, count


def polish_free(
    model,
    start,
    engine_orders,
    bound,
    *,
    perturbations=None,
    betas=(50.0, 200.0, 1000.0),
    maxiter=40,
    keep_types=False,
    band=None,
) -> PolishResult:
    """Polish a pattern with all N deviations free within ``|d_j| <= bound``.

    Parameters
    ----------
    model : bladed-disc model
    start : array_like, shape (N,)
        The starting pattern (e.g. a family's best), fractions; clipped to the bounds.
    engine_orders : sequence of int
    bound : float
        Largest allowed ``|d_j|`` (fraction, > 0).
    perturbations : ndarray, shape (S, N), optional
        Perturbations whose worst case is minimised (include a zero row to keep the
        nominal AF in the objective). Default: the zero perturbation only (nominal AF).
    betas : sequence of float
        Sharpness continuation of the smooth max (in 1/AF units).
    maxiter : int
        L-BFGS-B iterations per ``beta``.
    keep_types : bool
        Keep the start's blade types: slots with equal start deviations stay equal and
        only the k type values move (the gradient of a type is the sum over its slots).
    band : (float, float), optional

    Returns
    -------
    PolishResult
    """

    if not (np.isfinite(bound) and 0 < bound < 1):
        raise ValueError(f"bound must be a fraction in (0, 1), got {bound!r}")
    d0 = np.clip(np.asarray(start, dtype=float), -bound, bound)
    n = d0.size
    pert = np.zeros((1, n)) if perturbations is None else np.asarray(perturbations, float)
    if pert.ndim != 2 or pert.shape[1] != n:
        raise ValueError(f"perturbations must have shape (S, {n}), got {pert.shape}")
    eos = [int(e) for e in engine_orders]
    fg, count = _objective(model, eos, pert, band)
    start_value, _ = fg(d0, None)
    if keep_types:  # variables: the distinct start values; slot j takes value types[j]
        levels, types = np.unique(d0, return_inverse=True)
    else:
        levels, types = d0.copy(), np.arange(n)
    k = len(levels)

    def reduced(v, beta):
        f, g = fg(v[types], beta)
        return f, np.bincount(types, weights=g, minlength=k)

    v = levels.copy()
    for beta in betas:
        opt = minimize(
            lambda x, b=beta: reduced(x, b),
            v,
            jac=True,
            method="L-BFGS-B",
            bounds=[(-bound, bound)] * k,
            options={"maxiter": maxiter},
        )
        v = np.clip(opt.x, -bound, bound)
    d = v[types]
    value, _ = fg(d, None)
    if value >= start_value:
        d, value = d0, start_value
    return PolishResult(d, float(start_value), float(value), int(count[0]))
