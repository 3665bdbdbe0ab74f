"""Monte-Carlo forced response of random mistuning over tolerance ranges."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from patopt.engine.checks import as_engine_orders
from patopt.engine.response import forced_response

__all__ = ["MonteCarloResult", "random_deviations", "monte_carlo", "evaluate_batch"]

DISTRIBUTION_KINDS = ("uniform", "normal")


def random_deviations(
    n_samples: int, n_blades: int, tolerance: float, seed: int, distribution: str = "uniform"
) -> np.ndarray:
    """Seeded random mistuning patterns.

    The unit draws come from ``SeedSequence(seed)`` alone and are scaled by the range,
    so every range sees the same underlying draws (common random numbers: curves over
    the range are smooth and a range's numbers do not depend on which others are run).

    Parameters
    ----------
    n_samples, n_blades : int
    tolerance : float
        The range A: ``uniform`` draws ``U(-A, A)``; ``normal`` draws ``N(0, (A/3)^2)``
        (so +-A holds 99.7 % of blades).
    seed : int
    distribution : {"uniform", "normal"}

    Returns
    -------
    ndarray, shape (n_samples, n_blades)
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    if distribution == "uniform":
        return tolerance * rng.uniform(-1.0, 1.0, (n_samples, n_blades))
    if distribution == "normal":
        return (tolerance / 3.0) * rng.standard_normal((n_samples, n_blades))
    raise ValueError(f"distribution must be one of {DISTRIBUTION_KINDS}, got {distribution!r}")


def evaluate_batch(model, deviations, engine_orders, band=None) -> np.ndarray:
    """Blade AFs of a batch, shape (B, N, n_eo): the unit of work sent to workers."""
    return forced_response(model, deviations, list(engine_orders), band=band).blade_peaks


@dataclass(frozen=True)
class MonteCarloResult:
    """Blade amplification factors of random discs.

    Attributes
    ----------
    ranges : ndarray, shape (R,)
    engine_orders : ndarray, shape (E,)
    blade_af : ndarray, shape (R, E, n_samples, N)
        Every blade's AF (peak / tuned peak) of every disc.
    """

    ranges: np.ndarray
    engine_orders: np.ndarray
    blade_af: np.ndarray

    @property
    def disc_max(self) -> np.ndarray:
        """Per-disc max blade AF, shape (R, E, n_samples)."""
        return self.blade_af.max(axis=3)

    @property
    def disc_mean(self) -> np.ndarray:
        """Per-disc mean blade AF, shape (R, E, n_samples)."""
        return self.blade_af.mean(axis=3)

    @property
    def disc_min(self) -> np.ndarray:
        """Per-disc min blade AF, shape (R, E, n_samples)."""
        return self.blade_af.min(axis=3)


def monte_carlo(
    model,
    ranges,
    engine_orders,
    n_samples: int,
    seed: int,
    distribution: str = "uniform",
    band=None,
    batch_size: int = 500,
    map_batches=None,
    progress=None,
    runner=None,
) -> MonteCarloResult:
    """Forced response of ``n_samples`` random discs per tolerance range.

    Parameters
    ----------
    model : bladed-disc model
    ranges : sequence of float
        Tolerance ranges A (fractions), each in (0, 1).
    engine_orders : sequence of int
    n_samples : int
        Discs per range.
    seed : int
        Base seed of the draws (see :func:`random_deviations`).
    distribution : {"uniform", "normal"}
    band : (float, float), optional
    batch_size : int
        Patterns per work unit. The numbers do not depend on it.
    map_batches : callable, optional
        ``map_batches(list_of_deviation_batches) -> list_of_blade_af_batches`` (in
        order); how batches are run (serially by default, or on a Dask cluster).
    progress : callable, optional
        Called as ``progress(done_ranges, total_ranges)``.
    runner : patopt.search.runners.Runner, optional
        Where the batches run (serial, local processes, Dask); the batches are the same
        whatever the runner, so the numbers are too. Used when ``map_batches`` is None.

    Returns
    -------
    MonteCarloResult
    """
    ranges = np.asarray(ranges, dtype=float)
    eos, _ = as_engine_orders(list(np.ravel(np.asarray(engine_orders, dtype=object))))
    unit = random_deviations(n_samples, model.n_blades, 1.0, seed, distribution)
    if map_batches is None and runner is not None:

        def map_batches(batches):
            return runner.map(evaluate_batch, [(model, b, eos, band) for b in batches])

    elif map_batches is None:

        def map_batches(batches):
            return [evaluate_batch(model, b, eos, band) for b in batches]

    out = np.empty((len(ranges), len(eos), n_samples, model.n_blades))
    for i, r in enumerate(ranges):
        d = r * unit
        batches = [d[k : k + batch_size] for k in range(0, n_samples, batch_size)]
        peaks = np.concatenate(map_batches(batches), axis=0)  # (n, N, E)
        out[i] = np.moveaxis(peaks, 2, 0)
        if progress is not None:
            progress(i + 1, len(ranges))
    return MonteCarloResult(ranges=ranges, engine_orders=eos, blade_af=out)
