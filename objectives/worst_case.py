"""The worst case over a tolerance box, searched rather than sampled."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from objectives.base import Objective, Score, _aggregate
from objectives.response import Perturbed
from patopt.engine.response import forced_response
from patopt.robustness.gradients import dynamic_system, peak_gradients

__all__ = ["WorstCase", "WorstCaseResult", "box_search"]

#: Initial step of the ascent, as a fraction of the range (for the steepest component).
INITIAL_STEP = 0.5
#: A start stops when its step falls below this fraction of the range.
MIN_STEP = 1e-3


@dataclass(frozen=True)
class WorstCaseResult:
    """The searched and the sampled worst case of a batch, per engine order.

    Attributes
    ----------
    worst : ndarray, shape (B, n_eo)
        Largest AF found in the box (>= ``sampled``).
    sampled : ndarray, shape (B, n_eo)
        Largest AF of the draws (what :class:`Perturbed` with ``statistic="max"`` gives).
    perturbation : ndarray, shape (B, n_eo, N)
        The perturbation ``delta`` (fractions, ``|delta_j| <= range``) attaining ``worst``.
    evaluations : ndarray of int, shape (B, n_eo)
        Forced responses (each with its gradient) spent by the search, draws excluded.
    """

    worst: np.ndarray
    sampled: np.ndarray
    perturbation: np.ndarray
    evaluations: np.ndarray


def _value_and_gradient(model, x, eo_index, eos, band):
    """AF of row i at engine order ``eos[eo_index[i]]`` and its exact gradient."""
    res = forced_response(model, x, eos, band=band)
    rows = np.arange(len(x))
    peaks = res.blade_peaks[rows, :, eo_index]  # (M, N)
    blade = peaks.argmax(axis=1)
    freq = res.blade_peak_frequency[rows, blade, eo_index]
    sysm = dynamic_system(model, x, eos)
    grad, *_ = peak_gradients(sysm, rows, blade, eo_index, freq)
    return peaks[rows, blade], grad / res.tuned_peak[eo_index][:, None]


def box_search(model, center, starts, engine_orders, radius, budget, band=None):
    """Maximise every engine order's AF over boxes by projected gradient ascent.

    Each start takes sign-gradient steps ``delta += alpha * radius * sign(g)`` projected
    onto the box ``|delta| <= radius`` (g the exact AF gradient,
    :func:`patopt.sensitivity`; the sign, not g itself, because worst cases sit at or
    near the box's vertices: on the default fan it found higher worst cases than the
    scaled gradient for the same budget); a step that raises the AF is kept and
    ``alpha`` doubles (up to 2), otherwise it is rejected and ``alpha`` shrinks
    fourfold, until ``alpha < MIN_STEP`` or the budget is spent. The AF never decreases
    from a start's value. All patterns, engine orders and starts step together: one
    forced response of the whole batch (every EO) per step.

    Parameters
    ----------
    model : bladed-disc model
    center : ndarray, shape (B, N)
        The patterns the boxes are centred on.
    starts : ndarray, shape (B, E, S, N)
        Start perturbations (inside the box) per pattern and engine order.
    engine_orders : sequence of int, length E
    radius : float or ndarray, shape (B,)
        Half-width of each box (fractions).
    budget : int
        Maximum forced responses per pattern and EO (over its S starts), starts excluded.
    band : (float, float), optional

    Returns
    -------
    value : ndarray, shape (B, E)
        Largest AF reached.
    delta : ndarray, shape (B, E, N)
        Its perturbation.
    evaluations : ndarray of int, shape (B, E)
    """
    eos = [int(e) for e in engine_orders]
    b, n_e, s, n = starts.shape
    m = b * n_e * s
    rad = np.broadcast_to(np.asarray(radius, dtype=float), (b,))
    rad_m = np.repeat(rad, n_e * s)
    eo_index = np.tile(np.repeat(np.arange(n_e), s), b)
    owner = np.repeat(np.arange(b * n_e), s)  # (pattern, EO) of each start
    delta = np.clip(starts.reshape(m, n), -rad_m[:, None], rad_m[:, None])
    base = np.repeat(center, n_e * s, axis=0)
    f, g = _value_and_gradient(model, base + delta, eo_index, eos, band)
    alpha = np.where(rad_m > 0, INITIAL_STEP, 0.0)
    used = np.zeros(b * n_e, dtype=int)
    while True:
        active = (alpha >= MIN_STEP) & (used[owner] + s <= budget)
        if not active.any():
            break
        idx = np.flatnonzero(active)
        r = rad_m[idx, None]
        trial = np.clip(delta[idx] + alpha[idx, None] * r * np.sign(g[idx]), -r, r)
        ft, gt = _value_and_gradient(model, base[idx] + trial, eo_index[idx], eos, band)
        np.add.at(used, owner[idx], 1)
        better = ft > f[idx]
        up, down = idx[better], idx[~better]
        delta[up], f[up], g[up] = trial[better], ft[better], gt[better]
        alpha[up] = np.minimum(2.0 * alpha[up], 2.0)
        alpha[down] *= 0.25
    f = f.reshape(b * n_e, s)
    best = f.argmax(axis=1)
    rows = np.arange(b * n_e)
    return (
        f[rows, best].reshape(b, n_e),
        delta.reshape(b * n_e, s, n)[rows, best].reshape(b, n_e, n),
        used.reshape(b, n_e),
    )


class WorstCase(Objective):
    """Largest AF over the box ``|delta_j| <= range`` around the pattern, searched.

    The draws are exactly those of ``Perturbed(n, range, seed)``; per engine order the
    ``starts`` worst of them start a projected gradient ascent with the exact AF
    gradient (:func:`box_search`), so the result is never below the sampled worst and
    each engine order gets its own worst perturbation. A tied peak (the tuned disc) has
    only one-sided derivatives; the ascent uses the attained peak's and only accepts
    improvements.

    Parameters
    ----------
    range : float
        Tolerance half-width (fraction, >= 0): each blade's deviation may move by up to
        ``range``.
    starts : int
        Draws (the worst ones) that start a search, per pattern and engine order.
    budget : int
        Forced responses (with gradient) per pattern and engine order for the search.
    n : int
        Random draws (as ``Perturbed``).
    seed : int
    name, aggregate : str

    Examples
    --------
    >>> import numpy as np, patopt, objectives
    >>> disc = patopt.LumpedDisc(n_blades=7, blade_mass=1.0, disc_mass=1.0,
    ...     blade_stiffness=1.0, disc_stiffness=1.0, coupling_stiffness=0.05,
    ...     loss_factor=0.003)
    >>> wc = objectives.WorstCase(range=0.005, starts=2, budget=20, n=20)
    >>> score = wc.evaluate(disc, np.zeros(7), engine_orders=[2])
    >>> bool(score.value[0] >= score.components["sampled_worst"][0, 0])
    True
    """

    def __init__(
        self,
        range=0.005,
        starts=4,
        budget=60,
        n=100,
        seed=0,
        name="worst_case",
        aggregate="max",
    ):
        self.range, self.starts, self.budget = float(range), starts, budget
        self.n, self.seed, self.name, self.aggregate = n, seed, name, aggregate
        self._check()
        if not self.range >= 0:
            raise ValueError(f"range must be >= 0, got {range!r}")
        for key, value, low in (("starts", starts, 1), ("budget", budget, 0), ("n", n, 1)):
            if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool)):
                raise ValueError(f"{key} must be an integer >= {low}, got {value!r}")
            if value < low:
                raise ValueError(f"{key} must be an integer >= {low}, got {value!r}")
        if starts > n:
            raise ValueError(f"starts must be <= n (the draws), got starts={starts}, n={n}")
        self.sampler = Perturbed(n=n, range=self.range, seed=seed)

    def draws(self, n_blades):
        """The perturbations, shape (n, N): those of ``Perturbed(n, range, seed)``."""
        return self.sampler.draws(n_blades)

    def search(self, model, deviations, engine_orders, band=None) -> WorstCaseResult:
        """Sample, then search, the worst case of a batch (shape (N,) or (B, N))."""
        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        eos = [int(e) for e in engine_orders]
        b, n_b = d.shape
        delta = self.draws(n_b)
        batch = (d[:, None, :] + delta[None]).reshape(-1, n_b)
        af = forced_response(model, batch, eos, band=band).amplification.reshape(b, self.n, -1)
        sampled = af.max(axis=1)
        top = np.argsort(-af, axis=1, kind="stable")[:, : self.starts]  # (B, S, E)
        starts = delta[np.moveaxis(top, 2, 1)]  # (B, E, S, N)
        worst, pert, used = box_search(model, d, starts, eos, self.range, self.budget, band)
        return WorstCaseResult(np.maximum(worst, sampled), sampled, pert, used)

    def evaluate(self, model, deviations, engine_orders, band=None) -> Score:
        res = self.search(model, deviations, engine_orders, band)
        comps = {self.name: res.worst, "sampled_worst": res.sampled}
        return Score(_aggregate(res.worst, self.aggregate), res.worst, comps)

    def fresh(self, stream: int = 1):
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.sampler = self.sampler.fresh(stream)
        return new
