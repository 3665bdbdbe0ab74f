"""Why this order: the slots that matter most and the named pattern the order resembles.

- **Sensitivity**: the derivative of the objective with respect to each slot's deviation
  at the recommended order, by central differences of step :data:`STEP` (the perturbed
  objective keeps its draws, which follow the blades), shape (N,), per unit deviation.
  (2 N deviation sets x the draws: about 24 s of CPU at 92 blades with 20 draws. Forward
  differences would halve it, but where a peak switches within the step, as it does for
  a few slots of a 27-blade disc, they differ from the central ones by up to 40 % of the
  largest sensitivity.)
- **Nearest pattern**: the correlation of the arranged deviations (mean removed) with
  the named intentional patterns: ``alternate`` ((-1)^j, even N), ``harmonic n`` (a
  cosine of n cycles per revolution at the best phase, n = 1..N/2; the amplitude of the
  correlation), and ``linear`` (a ramp over the slots).
"""

from __future__ import annotations

import numpy as np

from patopt.engine.response import amplification

__all__ = ["explain", "pattern_correlations", "STEP"]

#: Central-difference step of the sensitivity (a deviation fraction).
STEP = 1e-4


def pattern_correlations(deviations) -> dict:
    """Correlation of the arranged deviations with each named pattern, by name.

    Parameters
    ----------
    deviations : array_like, shape (N,)
        By slot.

    Returns
    -------
    dict of str to float
        In [-1, 1] (``harmonic n``: in [0, 1], the best phase).
    """
    d = np.asarray(deviations, dtype=float)
    n = len(d)
    x = d - d.mean()
    norm = np.linalg.norm(x)
    if norm == 0:
        return {}
    j = np.arange(n)

    def corr(p):
        p = p - p.mean()
        return float(x @ p / (norm * np.linalg.norm(p)))

    out = {}
    if n % 2 == 0:
        out["alternate"] = corr((-1.0) ** j)
    for h in range(1, n // 2 + 1):
        if 2 * h == n:
            continue  # the alternate pattern
        c, s = corr(np.cos(2 * np.pi * h * j / n)), corr(np.sin(2 * np.pi * h * j / n))
        out[f"harmonic {h}"] = float(np.hypot(c, s))
    out["linear"] = corr(j.astype(float))
    return out


def _objective_of(p, dev_batch, order):
    """The objective of arranged deviations (B, N) with the blades' draws."""
    f = p.f
    if f.delta is None:
        af = amplification(p.model, dev_batch, p.eos, band=p.f.band)
        return f.aggregate(np.atleast_2d(af).reshape(len(dev_batch), -1))
    k = f.delta.shape[0]
    batch = (dev_batch[:, None, :] + f.delta[:, order][None]).reshape(-1, p.n)
    af = amplification(p.model, batch, p.eos, band=p.f.band)  # forced_response's AF
    per = f.objective._statistic_of(af.reshape(len(dev_batch), k, len(p.eos)))
    return f.aggregate(per)


def explain(p, order, serials, top: int = 5) -> dict:
    """The ``why`` block of sequence.json for ``order`` (module docstring).

    Parameters
    ----------
    p : sequencing problem (``patopt.sequencing.search._Problem``)
        Reads ``model``, ``d`` (blade deviations, shape (N,)), ``eos``, ``n`` and ``f``
        (the :class:`~patopt.sequencing.search.ArrangementObjective` and its draws).
    order : ndarray of int, shape (N,)
        Slot j holds blade ``order[j]``.
    serials : sequence of str
        By blade (canonical index).
    top : int
        How many slots ``top_slots`` lists.

    Returns
    -------
    dict
        ``sensitivity`` (by slot, objective per unit deviation), ``top_slots`` (the
        ``top`` largest by magnitude: slot numbered from 1, serial, sensitivity), ``patterns``
        (correlations by name) and ``nearest_pattern`` (name and correlation).
    """
    order = np.asarray(order)
    d = p.d[order]
    eye = np.eye(p.n) * STEP
    vals = _objective_of(p, np.vstack([d + eye, d - eye]), order)
    sens = (vals[: p.n] - vals[p.n :]) / (2 * STEP)
    idx = np.argsort(-np.abs(sens), kind="stable")[:top]
    pats = pattern_correlations(d)
    name = max(pats, key=lambda k: abs(pats[k])) if pats else None
    return {
        "sensitivity": [float(s) for s in sens],
        "top_slots": [
            {"slot": int(j) + 1, "serial": serials[order[j]], "sensitivity": float(sens[j])}
            for j in idx
        ],
        "patterns": pats,
        "nearest_pattern": None if name is None else {"name": name, "correlation": pats[name]},
        "step": STEP,
    }
