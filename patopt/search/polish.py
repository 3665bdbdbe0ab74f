"""Free-form polish: every blade's deviation optimised from a parameterised pattern.

A family's best pattern has few parameters; freeing all N deviations (each bounded,
``|d_j| <= bound``) can lower the response further. The objective is the largest blade
AF over the engine orders and over a set of perturbations (the zero perturbation gives
the nominal AF; seeded draws give a sample-average approximation of the robust worst
case), made smooth by a log-sum-exp with increasing sharpness ``beta``:

    F_beta(d) = max_i a_i + log(sum_i exp(beta (a_i - max_i a_i))) / beta,

which lies within ``log(count) / beta`` above the max. Its gradient is the softmax-
weighted sum of the blade peaks' exact gradients (:func:`patopt.sensitivities.
peak_gradients`; peaks of negligible weight are skipped), minimised by L-BFGS-B under
the bounds. The polish never returns a pattern worse than its start (in the true max).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..response import forced_response
from ..sensitivities import dynamic_system, peak_gradients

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
    from scipy.optimize import minimize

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


@dataclass(frozen=True)
class FreeSpace:
    """``[pattern] family = "free"``: all N deviations, polished from a start pattern.

    Attributes
    ----------
    start : Pattern
        The start (a family with every parameter given).
    bound : float
        ``|d_j| <= bound``.
    draws : int
        Perturbations of a perturbed or worst-case objective used in the smooth max.
    maxiter : int
        L-BFGS-B iterations per sharpness.
    keep_types : bool
        Keep the start's blade types (only their k values move).
    """

    start: object
    bound: float
    draws: int = 20
    maxiter: int = 40
    keep_types: bool = False
    family: str = "free"
    search: tuple = ()
    fixed: tuple = ()


def parse_free(section, n_blades: int) -> FreeSpace:
    """Validate ``[pattern] family = "free"`` (start, bound, draws, maxiter, keep_types)."""
    from ..config import ConfigError, is_int, is_number
    from ..patterns import make_pattern

    allowed = ("family", "start", "bound", "draws", "maxiter", "keep_types", "resolution")
    for key in section:
        if key not in allowed:
            raise ConfigError(
                f"[pattern] {key}: unknown key for family 'free'; allowed: {', '.join(allowed)}"
            )
    start = section.get("start")
    if not isinstance(start, dict) or "family" not in start:
        raise ConfigError(
            "[pattern] start: family 'free' needs the start pattern as a table, e.g. "
            'start = { family = "pseudo_linear", amplitude = 0.27, levels = 8 }'
        )
    params = {k: v for k, v in start.items() if k != "family"}
    try:
        pattern = make_pattern(start["family"], **params)
        d = pattern.deviations(n_blades)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[pattern] start: {exc}") from None
    bound = section.get("bound", float(np.abs(d).max()))
    if not (is_number(bound) and 0 < bound < 1):
        raise ConfigError(f"[pattern] bound: must be a fraction in (0, 1), got {bound!r}")
    draws = section.get("draws", 20)
    if not is_int(draws, 0):
        raise ConfigError(f"[pattern] draws: must be an integer >= 0, got {draws!r}")
    maxiter = section.get("maxiter", 40)
    if not is_int(maxiter, 1):
        raise ConfigError(f"[pattern] maxiter: must be an integer >= 1, got {maxiter!r}")
    keep = section.get("keep_types", False)
    if not isinstance(keep, bool):
        raise ConfigError(f"[pattern] keep_types: must be true or false, got {keep!r}")
    return FreeSpace(pattern, float(bound), draws, maxiter, keep)


def polish_config(cfg, space: FreeSpace, objective, out, log) -> dict:
    """``patopt run`` for family "free": polish, score, write best.json and a plot."""
    import objectives as obj_mod

    from ..config import ConfigError
    from ..io import write_json_atomic
    from ..patterns import count_blade_types

    model, eos = cfg.model, [int(e) for e in cfg.engine_orders]
    n = model.n_blades
    if isinstance(objective, obj_mod.Nominal):
        pert = np.zeros((1, n))
    elif isinstance(objective, (obj_mod.Perturbed, obj_mod.WorstCase)):
        pert = np.vstack([np.zeros((1, n)), objective.draws(n)[: space.draws]])
    else:
        raise ConfigError(
            "[objective] kind: family 'free' polishes the nominal, perturbed or worst_case "
            f"objective, got {objective.name!r}"
        )
    d0 = space.start.deviations(n)
    log(
        f"patopt run: free polish of {space.start.describe().split(':')[0]} within "
        f"+-{space.bound:g}, smooth max over {len(pert)} perturbation(s) x {len(eos)} EOs"
    )
    res = polish_free(
        model,
        d0,
        eos,
        space.bound,
        perturbations=pert,
        maxiter=space.maxiter,
        keep_types=space.keep_types,
        band=cfg.band,
    )
    before = objective.evaluate(model, d0, eos, cfg.band)
    after = objective.evaluate(model, res.deviations, eos, cfg.band)
    fresh = objective.fresh().evaluate(model, res.deviations, eos, cfg.band)
    nominal = forced_response(model, res.deviations, eos, band=cfg.band).amplification
    result = {
        "family": "free",
        "start": space.start.describe(),
        "description": f"free polish (|d| <= {space.bound:g}) of {space.start.describe()}",
        "bound": space.bound,
        "deviations": res.deviations.tolist(),
        "blade_types": count_blade_types(res.deviations, 1e-4),
        "objective": float(after.value[0]),
        "start_objective": float(before.value[0]),
        "gain_pct": 100 * (1 - float(after.value[0]) / float(before.value[0])),
        "smooth_max_objective": {"start": res.start_value, "polished": res.value},
        "nominal_amplification": {str(e): float(v) for e, v in zip(eos, nominal)},
        "out_of_sample": {"objective": float(fresh.value[0])},
        "evaluations": res.evaluations,
        "engine_orders": eos,
    }
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "best.json", result)
    log(
        f"free polish: objective {result['start_objective']:.4f} -> {result['objective']:.4f}"
        f" ({result['gain_pct']:.1f} % lower; out-of-sample {fresh.value[0]:.4f}); wrote {out}"
    )
    return result
