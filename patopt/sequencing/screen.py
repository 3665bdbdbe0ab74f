"""A reduced evaluator that screens arrangement candidates; the exact engine confirms.

For the models of :func:`patopt.sequencing.incremental.supports` (a cyclic disc whose
mistuning is the mass of the one blade DOF that is also the force and response DOF: the
:class:`~patopt.models.LumpedDisc`, the :class:`~patopt.models.FanDisc`), a perturbed
pattern ``d + delta`` differs from a *reference* pattern ``r`` only in the blade masses::

    M(d + delta) = M(r) + m_b diag(u(d + delta) - u(r)),   u(d) = (1 + d)^-2 - 1

With the reference's exact modes ``Phi`` (mass-normalised, eigenvalues ``lambda``), the
pattern's modes of the targeted family (the N in-band ones, ``S``) are found by a
Rayleigh-Ritz projection onto the reference's in-band modes, an N x N problem instead of
the 2N x 2N one::

    Lambda_S q = mu (I + Phi_S^T dM Phi_S) q

then corrected to first order by the reference's out-of-band modes ``k`` (the static
residual of the projection: ``psi += sum_k Phi_k mu (Phi_k^T dM psi) / (lambda_k - mu)``).
The out-of-band modes themselves are the reference's (their change only shifts the
smooth background by a fraction of the mass change). The response is then the pole sum
of these modes, searched for its peaks by the engine's own search
(:func:`patopt.engine.response.modal_peaks`' sampling and Newton refinement).

Two references (issue 21, item 5):

- ``"nominal"`` (draw sharing, the default): per order one exact eigen-solve of its
  nominal arranged deviations; each of its perturbation draws (``+-0.5 %``) is then a
  small mass change from it;
- ``"tuned"`` (family-mode reduction): the tuned disc, one eigen-solve for every
  pattern; every pattern is a mass change of a few per cent from it.

The values are approximations: :func:`patopt.sequencing.search` uses them only to choose
which candidates the exact engine evaluates; every value it keeps, caches as exact or
reports is the exact engine's.
"""

from __future__ import annotations

import numpy as np

from patopt.engine.modal import ModalSystem
from patopt.engine.response import _single_threaded_blas, _system_peak2, forced_response
from patopt.sequencing.incremental import _cyclic, supports

__all__ = ["ReducedEvaluator", "ScreenedObjective", "supports", "REFERENCES"]

#: The references a :class:`ReducedEvaluator` can project on.
REFERENCES = ("nominal", "tuned")
#: Patterns per batch of the reduced solve (bounds the memory of the N x N problems).
CHUNK = 256
#: (Not done: searching each draw's peak only on the blades near the nominal's peak.
#: With the blades within half the nominal's best ``|x|^2`` kept, a +-0.5 % draw moved
#: the peak to a blade left out: AF errors up to 0.46 on the fan, 0.33 at 92 blades.)
#: The polish confirms exactly this many of its best neighbours by the reduced values.
CONFIRM_KEEP = 2


class ReducedEvaluator:
    """Amplification factors of perturbed patterns by a reduced modal solve.

    Parameters
    ----------
    model : LumpedDisc, FanDisc or CyclicModel
        A model :func:`supports` accepts (else ``ValueError``).
    engine_orders : list of int
    reference : {"nominal", "tuned"}
        What the modes are projected from (see the module docstring).
    static : bool
        Apply the first-order out-of-band correction of the in-band modes.

    Attributes
    ----------
    n_patterns : int
        Patterns (order x draw) evaluated so far.
    n_fallback : int
        Of them, evaluated by the exact engine because a reduced in-band frequency left
        the family's interval between the out-of-band ones.
    """

    def __init__(self, model, engine_orders, reference="nominal", static=True):
        cyc = _cyclic(model)
        if cyc is None:
            raise ValueError(
                "ReducedEvaluator needs a cyclic model with mass mistuning of one blade DOF "
                "that is also the force and response DOF (a LumpedDisc or a FanDisc)"
            )
        if reference not in REFERENCES:
            raise ValueError(f"reference must be one of {REFERENCES}, got {reference!r}")
        self.model, self.reference, self.static = model, reference, bool(static)
        self.eos = [int(e) for e in engine_orders]
        nb = cyc.n_blades
        self.n = nb
        self.mbb = float(cyc.blade_mass_matrix[cyc.blade_dofs[0], cyc.blade_dofs[0]])
        e = np.array([e % nb for e in self.eos])
        self.force = np.exp(2j * np.pi * (np.outer(np.arange(nb), e) % nb) / nb)  # (N, E)
        self.tuned = np.atleast_1d(forced_response(model, np.zeros(nb), self.eos).tuned_peak)
        self._tuned_ms = None
        self.n_patterns = 0
        self.n_fallback = 0

    @staticmethod
    def values(deviations):
        """``u = (1 + d)^-2 - 1`` (any shape)."""
        return (1.0 + np.asarray(deviations, dtype=float)) ** -2 - 1.0

    def _reference_system(self, nominal):
        """The exact modal system of each reference pattern (B patterns)."""
        if self.reference == "tuned":
            if self._tuned_ms is None:
                self._tuned_ms = self.model.modal_system(np.zeros((1, self.n)), self.eos)
            return self._tuned_ms, np.zeros_like(nominal)
        return self.model.modal_system(nominal, self.eos), nominal

    def amplification(self, nominal, patterns) -> np.ndarray:
        """Reduced AF of each pattern, per engine order.

        Parameters
        ----------
        nominal : ndarray, shape (O, N)
            The arranged nominal deviations of each order (the draw-sharing reference).
        patterns : ndarray, shape (O, P, N)
            The perturbed patterns of each order (its draws), slot order.

        Returns
        -------
        ndarray, shape (O, P, E)
            AF (max over blades and band divided by the tuned peak), approximate.
        """
        nominal = np.atleast_2d(np.asarray(nominal, dtype=float))
        patterns = np.asarray(patterns, dtype=float)
        o, p, n = patterns.shape
        out = np.empty((o, p, len(self.eos)))
        step = max(1, CHUNK // p)
        with _single_threaded_blas():
            for i in range(0, o, step):
                out[i : i + step] = self._chunk(nominal[i : i + step], patterns[i : i + step])
        self.n_patterns += o * p
        return out

    def _chunk(self, nominal, patterns):
        ms0, ref = self._reference_system(nominal)
        o, p, n = patterns.shape
        first, stop, _ = ms0.band_modes.indices(ms0.poles.shape[1])
        idx = np.arange(o) if ms0.poles.shape[0] == o else np.zeros(o, dtype=int)
        lam = ms0.poles.real[idx]  # (O, m)
        phib = ms0.response[idx]  # (O, N, m): modes at the blade DOFs (= response DOFs)
        du = self.mbb * (self.values(patterns) - self.values(ref)[:, None, :])  # (O, P, N)
        mu, psi = self._in_band(lam, phib, du, first, stop)  # (O, P, S), (O, P, N, S)
        m = lam.shape[1]
        poles = np.broadcast_to(lam[:, None, :], (o, p, m)).copy()
        poles[:, :, first:stop] = mu
        resp = np.broadcast_to(phib[:, None], (o, p, n, m)).copy()
        resp[:, :, :, first:stop] = psi
        resp = resp.reshape(o * p, n, m)
        poles = poles.reshape(o * p, m)
        ok = np.ones(o * p, dtype=bool)
        if first > 0:
            ok &= poles[:, first] > poles[:, first - 1]
        if stop < m:
            ok &= poles[:, stop - 1] < poles[:, stop]
        mf = np.swapaxes(resp, 1, 2) @ self.force  # (B, m, E): modes . force
        ms = ModalSystem(
            poles=poles * (1.0 + 1j * ms0.loss_factor),
            response=resp,
            modal_force=mf,
            variable="w2",
            band_modes=ms0.band_modes,
            loss_factor=ms0.loss_factor,
        )
        af = np.sqrt(_system_peak2(ms)) / self.tuned[None, :]
        if not ok.all():  # a reduced frequency left the family: the exact engine there
            bad = np.flatnonzero(~ok)
            flat = patterns.reshape(o * p, n)
            res = forced_response(self.model, flat[bad], self.eos)
            af[bad] = np.asarray(res.amplification).reshape(len(bad), -1)
            self.n_fallback += len(bad)
        return af.reshape(o, p, -1)

    def _in_band(self, lam, phib, du, first, stop):
        """Reduced in-band eigenvalues (O, P, S) and modes at the blade DOFs (O, P, N, S)."""
        ls = lam[:, first:stop]  # (O, S)
        ps = phib[:, :, first:stop]  # (O, N, S)
        # Lambda q = mu (I + Ps^T dM Ps) q: with v = Lambda^1/2 q, the symmetric problem
        # Lambda^-1/2 (I + Ps^T dM Ps) Lambda^-1/2 v = v / mu (no Cholesky)
        mass = np.swapaxes(ps, 1, 2)[:, None] @ (du[..., None] * ps[:, None])  # (O, P, S, S)
        s = ls.shape[1]
        mass[..., np.arange(s), np.arange(s)] += 1.0
        isq = 1.0 / np.sqrt(ls)  # (O, S)
        b = mass * isq[:, None, :, None] * isq[:, None, None, :]
        nu, v = np.linalg.eigh(b)  # ascending nu = 1 / mu: descending mu
        nu, v = nu[..., ::-1], v[..., ::-1]
        mu = 1.0 / nu
        q = v * isq[:, None, :, None] / np.sqrt(nu)[:, :, None, :]  # q^T M q = 1
        psi = ps[:, None] @ q  # (O, P, N, S)
        if self.static:
            psi = psi + self._residual(lam, phib, du, psi, mu, first, stop)
        return mu, psi

    @staticmethod
    def _residual(lam, phib, du, psi, mu, first, stop):
        """First-order out-of-band components of the in-band modes at the blade DOFs."""
        out_idx = np.r_[0:first, stop : lam.shape[1]]
        if not len(out_idx):
            return 0.0
        pk = phib[:, :, out_idx]  # (O, N, K)
        lk = lam[:, out_idx]  # (O, K)
        coup = np.swapaxes(pk, 1, 2)[:, None] @ (du[..., None] * psi)  # (O, P, K, S)
        coef = coup * mu[:, :, None, :] / (lk[:, None, :, None] - mu[:, :, None, :])
        return pk[:, None] @ coef


class ScreenedObjective:
    """An :class:`~patopt.sequencing.search.ArrangementObjective` screened by the
    :class:`ReducedEvaluator` (draw sharing): values of orders for screening, the exact
    value wherever the objective has it, and the exact engine's confirmation.

    Reduced values live in their own cache (:attr:`cache`) and are never written to the
    objective's (exact) cache; :meth:`confirm` evaluates orders exactly.

    Parameters
    ----------
    f : ArrangementObjective
        With perturbation draws (``f.delta`` not None) and no explicit band.
    canonical : callable(orders, symmetries) -> ndarray
        The objective's cache key of orders
        (:func:`patopt.sequencing.search.canonical`).

    Attributes
    ----------
    n_reduced : int
        Distinct orders scored by the reduced evaluator.
    n_pending : int
        Of them, those not (yet) evaluated exactly: with the exact evaluations, the
        distinct orders the search has scored (what its budget counts).
    """

    def __init__(self, f, canonical):
        if f.delta is None:
            raise ValueError("ScreenedObjective: the objective has no perturbation draws")
        self.f, self.canonical = f, canonical
        self.ev = ReducedEvaluator(f.model, f.eos)
        self.cache: dict = {}
        self.n_reduced = 0
        self.n_pending = 0

    def _keys(self, orders):
        return [k.tobytes() for k in self.canonical(orders, self.f.symmetries)]

    def known(self, key) -> bool:
        """Whether an order (canonical key) has a value already (exact or reduced)."""
        return key in self.f.cache or key in self.cache

    def reduced(self, orders) -> np.ndarray:
        """Reduced objective of each order (never the exact one), shape (B,)."""
        f = self.f
        orders = np.atleast_2d(np.asarray(orders))
        d = f.d[orders]  # (B, N)
        pats = d[:, None, :] + f.delta[:, orders].transpose(1, 0, 2)  # (B, P, N)
        af = self.ev.amplification(d, pats)  # (B, P, E)
        return f.aggregate(f.objective._statistic_of(af))

    def __call__(self, orders) -> np.ndarray:
        """Screening value of each order: exact where known, else reduced, shape (B,)."""
        orders = np.atleast_2d(np.asarray(orders))
        keys = self._keys(orders)
        todo = {}
        for k, o in zip(keys, orders):
            if k not in self.f.cache and k not in self.cache and k not in todo:
                todo[k] = o
        if todo:
            for k, v in zip(todo, self.reduced(np.array(list(todo.values())))):
                self.cache[k] = float(v)
            self.n_reduced += len(todo)
            self.n_pending += len(todo)
        return np.array([self.f.cache.get(k, self.cache.get(k)) for k in keys])

    def confirm(self, orders) -> np.ndarray:
        """Exact objective of each order (the exact engine, cached as exact), shape (B,)."""
        orders = np.atleast_2d(np.asarray(orders))
        keys = self._keys(orders)
        new = {k for k in keys if k not in self.f.cache}
        vals = self.f(orders)
        self.n_pending -= sum(k in self.cache for k in new)
        return vals

    def pruned(self, bounds, cur, cands, sign, batch, margin, keep=CONFIRM_KEEP):
        """Values of the polish's ``cands``: the best ``keep`` by the reduced evaluator
        confirmed exactly, the others +inf (minimising ``sign * f``).

        With the incremental ``bounds`` (minimising), the candidates are scored reduced
        best-first by lower bound, in batches, until the next bound is above the lowest
        value found (as :func:`patopt.sequencing.search._pruned` does exactly).
        """
        cands = np.atleast_2d(np.asarray(cands))
        scores = np.full(len(cands), np.inf)
        if bounds is not None and sign > 0:
            lb = bounds(cur, cands)
            lb = np.where(np.isnan(lb), -np.inf, lb)
            order = np.argsort(lb, kind="stable")
            low = np.inf
            for k in range(0, len(order), batch):
                idx = order[k : k + batch]
                if lb[idx[0]] > low * (1.0 + margin):
                    break
                scores[idx] = self(cands[idx])
                low = min(low, float(scores[idx].min()))
        else:
            scores = sign * self(cands)
        best = np.argsort(scores, kind="stable")[:keep]
        best = best[np.isfinite(scores[best])]
        vals = np.full(len(cands), sign * np.inf)
        if len(best):
            vals[best] = self.confirm(cands[best])
        return vals
