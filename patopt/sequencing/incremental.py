"""Incremental response of blade arrangements under moves: low-rank updates, exact bounds.

For a cyclic model whose mistuning is the mass of one blade DOF (the lumped disc and the
default fan: mass mistuning, force and response on that DOF), the blade response at a
frequency ``z = w^2`` is the solution of an N x N system on the blade DOFs alone::

    A(z; u) x = f_e,   A(z; u) = G0(z)^-1 - z m_b diag(u),   u_j = (1 + d_j)^-2 - 1

where ``G0(z) = P^T (K (1 + i eta) - z M0)^-1 P`` is the *tuned* receptance at the blade
DOFs (circulant: its eigenvalues are sums over the tuned modes of each nodal diameter)
and ``f_e`` the engine-order force. This is exact (the same pole sum as the engine's
modal form, condensed by the Woodbury identity onto the mistuned DOFs).

A move (a swap of two blades, a segment reversal) changes ``u`` in r slots: a rank-r
change of ``A``. With ``B = A^-1`` kept at a few *anchor* frequencies (the blades' peak
frequencies of the current order), the response of the moved order there is::

    x' = x - B[:, S] (I + diag(du) B[S, S])^-1 (du * x[S]),   du = -z m_b (u'_S - u_S)

in O(N r) per anchor instead of a new eigen-decomposition. The largest ``|x'|`` over
the anchors is a **lower bound** of the moved order's peak (the peak is the maximum over
the band), so it can prune a candidate exactly: a candidate whose bound is already worse
than the best exact value cannot be the best. :meth:`SwapEvaluator.refine` moves the
anchors to the moved order's peaks (Newton on ``1/|x|^2`` with the analytic derivatives
of ``A``), which gives the peak itself whenever it stays in its anchor's resonance.

The search uses the bounds only to choose what to evaluate; every value it reports is
the exact engine's (:func:`patopt.forced_response`).
"""

from __future__ import annotations

import numba
import numpy as np

from patopt.engine.response import _single_threaded_blas, forced_response
from patopt.models.cyclic import CyclicModel, CyclicWrapper

__all__ = ["SwapEvaluator", "OrderBounds", "supports"]

#: Anchor frequencies kept per pattern and engine order (the highest blade peaks).
N_ANCHORS = 3
#: Memory of the states :class:`OrderBounds` keeps (bytes).
KEEP_BYTES = 320 * 2**20
#: :meth:`SwapEvaluator.estimate` trusts its quadratic model only for a peak within this
#: many half-power widths of the anchor (farther, the anchor's own value is the estimate).
ESTIMATE_REACH = 0.5
#: Newton steps of :meth:`SwapEvaluator.refine`.
REFINE_STEPS = 12


def _cyclic(model):
    """The model's :class:`CyclicModel` when the condensed form applies, else None."""
    cyc = model.cyclic if isinstance(model, CyclicWrapper) else model
    if not isinstance(cyc, CyclicModel):
        return None
    if cyc.mistuning != "mass" or cyc.rotating or cyc._uses_fast_path():
        return None
    if getattr(cyc, "_speed_terms", None):
        return None
    b = np.asarray(cyc.blade_dofs)
    if len(b) != 1 or list(cyc.force_dofs) != list(b) or list(cyc.response_dofs) != list(b):
        return None
    mb = np.asarray(cyc.blade_mass_matrix)
    if np.count_nonzero(mb) != 1 or mb[b[0], b[0]] <= 0:
        return None
    if not cyc._mass_is_diagonal():
        return None
    return cyc


def supports(model) -> bool:
    """Whether :class:`SwapEvaluator` applies to the model (see the module docstring)."""
    return _cyclic(model) is not None


class SwapEvaluator:
    """Blade responses of orders near a current order by low-rank updates.

    Parameters
    ----------
    model : LumpedDisc, FanDisc or CyclicModel
        Mass mistuning of one blade DOF that is also the force and response DOF
        (:func:`supports`).
    engine_orders : list of int
    n_anchors : int
        Anchor frequencies per pattern and engine order.
    """

    def __init__(self, model, engine_orders, n_anchors=N_ANCHORS):
        cyc = _cyclic(model)
        if cyc is None:
            raise ValueError(
                "SwapEvaluator needs a cyclic model with mass mistuning of one blade DOF "
                "that is also the force and response DOF (a LumpedDisc or a FanDisc)"
            )
        self.model = model
        n, nb = cyc.n_sector_dofs, cyc.n_blades
        b = int(cyc.blade_dofs[0])
        phi, lam = cyc._tuned_modes()
        pb = phi[np.arange(nb) * n + b]  # (N, m): tuned modes at the blade DOFs
        self.n = nb
        self.w0 = pb * pb[0][None, :]  # G0[j, 0] = sum_m w0[j, m] / (lam_m (1 + i eta) - z)
        self.poles = lam * (1.0 + 1j * cyc.loss_factor)
        self.mbb = float(cyc.blade_mass_matrix[b, b])
        self.eos = [int(e) for e in engine_orders]
        j = np.arange(nb)
        e = np.array([e % nb for e in self.eos])
        self.force = np.exp(2j * np.pi * (np.outer(j, e) % nb) / nb)  # (N, E)
        self.tuned = np.atleast_1d(
            forced_response(model, np.zeros(nb), self.eos).tuned_peak
        )  # (E,)
        self.n_anchors = int(n_anchors)
        self._circ = (j[:, None] - j[None, :]) % nb

    # -- the condensed system -------------------------------------------------------
    def _columns(self, z, order=0):
        """First column of ``G0(z)^-1`` (and its z-derivatives), shape z.shape + (N,)."""
        r = 1.0 / (self.poles - z[..., None])  # (..., m)
        g = np.fft.fft(r @ self.w0.T, axis=-1)  # circulant eigenvalues of G0
        out = [np.fft.ifft(1.0 / g, axis=-1)]
        if order >= 1:
            g1 = np.fft.fft((r * r) @ self.w0.T, axis=-1)
            out.append(np.fft.ifft(-g1 / g**2, axis=-1))
        if order >= 2:
            g2 = np.fft.fft(2.0 * (r * r * r) @ self.w0.T, axis=-1)
            out.append(np.fft.ifft(2.0 * g1**2 / g**3 - g2 / g**2, axis=-1))
        return out

    def matrix(self, z, u):
        """``A(z; u)``, shape z.shape + (N, N); ``u`` broadcasts to z.shape + (N,)."""
        z = np.asarray(z, dtype=float)
        a = self._columns(z)[0][..., self._circ]
        idx = np.arange(self.n)
        a[..., idx, idx] -= z[..., None] * self.mbb * np.asarray(u)
        return a

    @staticmethod
    def values(deviations):
        """``u = (1 + d)^-2 - 1`` of deviations (any shape)."""
        return (1.0 + np.asarray(deviations, dtype=float)) ** -2 - 1.0

    def response(self, z, deviations):
        """Blade responses ``|x|`` at z (absolute, force amplitude 1), direct solve.

        Parameters
        ----------
        z : ndarray, shape (P, E, K)
            ``w^2`` per pattern, engine order and anchor.
        deviations : ndarray, shape (P, N)

        Returns
        -------
        ndarray, shape (P, E, K, N) complex
        """
        u = self.values(deviations)[:, None, None, :]
        a = self.matrix(z, u)
        f = np.broadcast_to(self.force.T[None, :, None, :], a.shape[:-1])
        return np.linalg.solve(a, f[..., None])[..., 0]

    # -- state at anchors -------------------------------------------------------------
    def state(self, deviations):
        """Anchors and inverses of patterns ``deviations`` (P, N) from the exact engine.

        Returns
        -------
        dict
            ``z`` (P, E, K) anchors, ``inv`` (P, E, K, N, N) ``A^-1`` there, ``x``
            (P, E, K, N) responses, ``u`` (P, N), ``af`` (P, E) the engine's AF.
        """
        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        res = forced_response(self.model, d, self.eos)
        bw = np.asarray(res.blade_peak_frequency).reshape(len(d), self.n, len(self.eos))
        bp = np.asarray(res.blade_peaks).reshape(len(d), self.n, len(self.eos))
        k = min(self.n_anchors, self.n)
        top = np.argsort(-bp, axis=1, kind="stable")[:, :k, :]  # (P, K, E)
        z = np.take_along_axis(bw, top, axis=1).transpose(0, 2, 1) ** 2  # (P, E, K)
        return self._at(z, d, np.asarray(res.amplification).reshape(len(d), -1))

    def _at(self, z, d, af=None):
        u = self.values(d)
        with _single_threaded_blas():  # threaded OpenBLAS: 10 x slower on these sizes
            inv = np.linalg.inv(self.matrix(z, u[:, None, None, :]))
            x = inv @ self.force.T[None, :, None, :, None]
        return {"z": z, "inv": inv, "x": x[..., 0], "u": u, "af": af}

    def bounds(self, st, slots, new_deviations):
        """Lower bounds of the AF of moved patterns, from the anchors of ``st``.

        Parameters
        ----------
        st : dict
            :meth:`state` of P patterns.
        slots : ndarray of int, shape (C, R)
            The slots each of C candidate moves changes (repeat a slot to pad: a slot
            whose value does not change adds nothing).
        new_deviations : ndarray, shape (C, P, R)
            The deviations the moved patterns have in those slots.

        Returns
        -------
        ndarray, shape (C, P, E)
            ``max |x'|`` over blades and anchors divided by the tuned peak: at most the
            moved pattern's AF (equal when its peak is at an anchor).
        """
        s = np.atleast_2d(np.asarray(slots))
        if s.shape[1] == 2:  # swaps: compiled, without the (C, P, E, K, N) responses
            du = self._slot_changes(st, s, new_deviations)
            zz = -st["z"] * self.mbb
            peak = _swap_peaks(self._inv_t(st), st["x"], zz, s, np.ascontiguousarray(du))
            return peak / self.tuned[None, None, :]
        x = self._moved(st, s, new_deviations)
        return np.abs(x).max(axis=(-1, -2)) / self.tuned[None, None, :]

    @staticmethod
    def _inv_t(st):
        """Columns of ``A^-1`` as contiguous rows (kept in the state)."""
        if st.get("inv_t") is None:
            st["inv_t"] = np.ascontiguousarray(np.swapaxes(st["inv"], -1, -2))
        return st["inv_t"]

    def _slot_changes(self, st, s, new_deviations):
        """``du`` of each candidate, draw and moved slot, shape (C, P, R); a repeated slot
        (padding) changes nothing."""
        p_idx = np.arange(st["z"].shape[0])[None, :, None]
        du = self.values(new_deviations) - st["u"][p_idx, s[:, None, :]]  # (C, P, R)
        first = np.ones_like(s, dtype=bool)
        for k in range(1, s.shape[1]):
            first[:, k] = ~(s[:, :k] == s[:, k : k + 1]).any(axis=1)
        return du * first[:, None, :]

    def _moved(self, st, slots, new_deviations, chunk=64):
        """Responses at the anchors of every candidate move, shape (C, P, E, K, N).

        Rank 2 (a swap) by the closed-form 2 x 2 inverse; larger ranks by a batched solve.
        """
        s = np.asarray(slots)
        c, r = s.shape
        z, x = st["z"], st["x"]  # (P, E, K), (P, E, K, N)
        inv_t = st.get("inv_t")
        if inv_t is None:  # columns of A^-1 as contiguous rows
            inv_t = st["inv_t"] = np.ascontiguousarray(np.swapaxes(st["inv"], -1, -2))
        p_idx = np.arange(z.shape[0])[None, :, None]
        du = self.values(new_deviations) - st["u"][p_idx, s[:, None, :]]  # (C, P, R)
        first = np.ones_like(s, dtype=bool)
        for k in range(1, r):
            first[:, k] = ~(s[:, :k] == s[:, k : k + 1]).any(axis=1)
        du = du * first[:, None, :]
        out = np.empty((c, *x.shape), dtype=complex)
        zz = -z[None, ..., None] * self.mbb
        for i in range(0, c, chunk):
            sc = s[i : i + chunk]
            dd = zz * du[i : i + chunk, :, None, None, :]  # (c, P, E, K, R)
            cols = np.moveaxis(inv_t[..., sc, :], 3, 0)  # (c, P, E, K, R, N)
            b_ss = np.take_along_axis(
                cols,
                np.broadcast_to(sc[:, None, None, None, None, :], cols.shape[:-1] + (r,)),
                axis=-1,
            )  # (c, P, E, K, R(col), R(row)): B[row, col]
            xs = np.take_along_axis(
                np.broadcast_to(x[None], (len(sc), *x.shape)),
                np.broadcast_to(sc[:, None, None, None, :], dd.shape),
                axis=-1,
            )
            rhs = dd * xs
            if r == 2:
                m00 = 1.0 + dd[..., 0] * b_ss[..., 0, 0]
                m01 = dd[..., 0] * b_ss[..., 1, 0]
                m10 = dd[..., 1] * b_ss[..., 0, 1]
                m11 = 1.0 + dd[..., 1] * b_ss[..., 1, 1]
                det = m00 * m11 - m01 * m10
                y0 = (m11 * rhs[..., 0] - m01 * rhs[..., 1]) / det
                y1 = (m00 * rhs[..., 1] - m10 * rhs[..., 0]) / det
                corr = cols[..., 0, :] * y0[..., None] + cols[..., 1, :] * y1[..., None]
            else:
                m = np.eye(r) + dd[..., :, None] * np.swapaxes(b_ss, -1, -2)
                y = np.linalg.solve(m, rhs[..., None])[..., 0]
                corr = np.einsum("...rn,...r->...n", cols, y)
            out[i : i + chunk] = x[None] - corr
        return out

    def estimate(self, st, slots, new_deviations, chunk=None):
        """Second-order estimates of the AF of moved patterns, from the anchors of ``st``.

        At each anchor the moved response ``x'`` and its first two z-derivatives come
        from the Woodbury form of the moved inverse (no new solve); each blade's peak
        is then the minimum of the quadratic model of ``1/|x'|^2`` (one Newton step,
        exact for an isolated resonance), the step clipped to one half-power width.

        Parameters
        ----------
        st : dict
            :meth:`state` of P patterns.
        slots : ndarray of int, shape (C, R)
            As :meth:`bounds`.
        new_deviations : ndarray, shape (C, P, R)

        Returns
        -------
        af : ndarray, shape (C, P, E)
            Estimated AF (max over blades and anchors, divided by the tuned peak); not
            a bound: the search confirms every value it keeps with the exact engine.
        """
        s = np.atleast_2d(np.asarray(slots))
        if chunk is None:
            size = int(np.prod(st["x"].shape))
            chunk = max(1, int(2**21 // max(size, 1)))
        with _single_threaded_blas():  # threaded OpenBLAS is 10 x slower on these sizes
            out = [
                self._estimate(st, s[i : i + chunk], np.asarray(new_deviations)[i : i + chunk])
                for i in range(0, len(s), chunk)
            ]
        return np.concatenate(out, axis=0)

    def _derivative_columns(self, st):
        if "h1" not in st:
            _, h1, h2 = self._columns(st["z"], order=2)
            st["fh1"], st["fh2"] = np.fft.fft(h1, axis=-1), np.fft.fft(h2, axis=-1)
            st["h1"] = True
        return st["fh1"], st["fh2"]

    def _estimate(self, st, s, new_deviations):
        # layout (P, E, K, C, N): the candidates inside, so B w is one product per anchor
        c, r = s.shape
        z, x = st["z"], st["x"]  # (P, E, K), (P, E, K, N)
        inv_t = st.get("inv_t")
        if inv_t is None:  # B^T, contiguous: (B w)^T = w^T B^T
            inv_t = st["inv_t"] = np.ascontiguousarray(np.swapaxes(st["inv"], -1, -2))
        fh1, fh2 = self._derivative_columns(st)
        p_idx = np.arange(z.shape[0])[:, None, None]
        first = np.ones_like(s, dtype=bool)
        for k in range(1, r):
            first[:, k] = ~(s[:, :k] == s[:, k : k + 1]).any(axis=1)
        vals = self.values(np.swapaxes(new_deviations, 0, 1))  # (P, C, R)
        du = (vals - st["u"][p_idx, s[None]]) * first[None]  # (P, C, R)
        u_new = np.repeat(st["u"][:, None, :], c, axis=1)  # (P, C, N)
        for k in range(r):
            u_new[:, np.arange(c), s[:, k]] = np.where(
                first[None, :, k], vals[..., k], u_new[:, np.arange(c), s[:, k]]
            )
        dd = -(z * self.mbb)[..., None, None] * du[:, None, None]  # (P, E, K, C, R)
        rows = [inv_t[..., s[:, k], :] for k in range(r)]  # B[:, s_k]^T: (P, E, K, C, N)
        cidx = np.arange(c)
        b_ss = [[rows[j][..., cidx, s[:, i]] for j in range(r)] for i in range(r)]  # B[s_i, s_j]
        mat = np.empty((*dd.shape, r), dtype=complex)
        for i in range(r):
            for j in range(r):
                mat[..., i, j] = (i == j) + dd[..., i] * b_ss[i][j]
        m_inv = np.linalg.inv(mat) if r > 2 else None
        if r == 2:
            det = mat[..., 0, 0] * mat[..., 1, 1] - mat[..., 0, 1] * mat[..., 1, 0]
            m_inv = np.empty_like(mat)
            m_inv[..., 0, 0], m_inv[..., 1, 1] = mat[..., 1, 1] / det, mat[..., 0, 0] / det
            m_inv[..., 0, 1], m_inv[..., 1, 0] = -mat[..., 0, 1] / det, -mat[..., 1, 0] / det

        def moved(bw):  # B' w from B w (P, E, K, C, N)
            rhs = [dd[..., k] * bw[..., cidx, s[:, k]] for k in range(r)]
            out = bw.copy()
            for i in range(r):
                y = sum(m_inv[..., i, j] * rhs[j] for j in range(r))
                out -= rows[i] * y[..., None]
            return out

        def circ(fh, v):
            return np.fft.ifft(fh[..., None, :] * np.fft.fft(v, axis=-1), axis=-1)

        uu = self.mbb * u_new[:, None, None]  # (P, 1, 1, C, N)
        x0 = moved(np.repeat(x[..., None, :], c, axis=-2))
        x1 = -moved(np.matmul(circ(fh1, x0) - uu * x0, inv_t))
        a2 = circ(fh2, x0) + 2.0 * (circ(fh1, x1) - uu * x1)
        x2 = -moved(np.matmul(a2, inv_t))
        sq = (x0 * x0.conj()).real
        s1 = 2.0 * (x0.conj() * x1).real
        s2 = 2.0 * ((x0.conj() * x2).real + (x1 * x1.conj()).real)
        # F = 1/s: F' = -s1/s^2, F'' = (2 s1^2 - s s2)/s^3; the quadratic model's minimum
        f1 = -s1 / sq**2
        f2 = (2.0 * s1**2 - sq * s2) / sq**3
        half = (np.abs(self.poles.imag).min() / np.abs(self.poles.real).min()) * z
        # trusted only where the peak is in the anchor's resonance: a convex model whose
        # step stays within ESTIMATE_REACH half-power widths; elsewhere the anchor value
        step = -f1 / np.where(f2 > 0, f2, 1.0)
        fq = 1.0 / sq + 0.5 * f1 * step
        ok = (f2 > 0) & (np.abs(step) <= ESTIMATE_REACH * half[..., None, None]) & (fq > 0)
        peak2 = np.maximum(np.where(ok, 1.0 / np.where(ok, fq, 1.0), sq), sq)
        af = np.sqrt(peak2.max(axis=(-1, 2)))  # (P, E, C)
        return np.moveaxis(af, -1, 0) / self.tuned[None, None, :]

    def update(self, st, slots, new_deviations):
        """The state after one move (rank-r update of every stored inverse, no solve).

        ``slots`` (R,) and ``new_deviations`` (P, R) as one candidate of :meth:`bounds`.
        """
        s = np.asarray(slots)
        u_new = st["u"].copy()
        keep = np.ones(len(s), bool)
        for k in range(1, len(s)):
            keep[k] = s[k] not in s[:k]
        s, nd = s[keep], np.asarray(new_deviations)[:, keep]
        u_new[:, s] = self.values(nd)
        du = u_new[:, s] - st["u"][:, s]  # (P, R)
        z, inv = st["z"], st["inv"]
        dd = -z[..., None] * self.mbb * du[:, None, None, :]  # (P, E, K, R)
        rows = inv[..., s, :]  # (P, E, K, R, N)
        m = np.eye(len(s)) + dd[..., :, None] * inv[..., s, :][..., :, s]
        with _single_threaded_blas():
            corr = np.linalg.solve(m, dd[..., :, None] * rows)  # (P, E, K, R, N)
        inv, x = _low_rank_update(inv, s, corr, np.ascontiguousarray(self.force.T))
        out = {"z": z, "inv": inv, "x": x, "u": u_new, "af": None}
        if "h1" in st:  # the same anchors: the same derivative columns
            out.update(h1=True, fh1=st["fh1"], fh2=st["fh2"])
        return out

    # -- peak refinement ----------------------------------------------------------------
    def refine(self, z, deviations, steps=REFINE_STEPS):
        """Each anchor moved to its blade's nearest peak by Newton on ``1/|x|^2``.

        Parameters
        ----------
        z : ndarray, shape (P, E, K)
            Starting frequencies (``w^2``).
        deviations : ndarray, shape (P, N)

        Returns
        -------
        af : ndarray, shape (P, E)
            The largest refined peak over anchors and blades, divided by the tuned peak
            (a lower bound of the AF; equal when the peak is in an anchor's resonance).
        z : ndarray, shape (P, E, K)
            The refined frequencies.
        """
        z = np.array(z, dtype=float)
        u = self.values(deviations)[:, None, None, :]
        f = self.force.T[None, :, None, :, None]
        half = np.abs(self.poles.imag).min()
        blade = None
        for _ in range(steps):
            h0, h1, h2 = self._columns(z, order=2)
            a = h0[..., self._circ]
            idx = np.arange(self.n)
            a[..., idx, idx] -= z[..., None] * self.mbb * u
            a1 = h1[..., self._circ]
            a1[..., idx, idx] -= self.mbb * u
            a2 = h2[..., self._circ]
            lu_x = np.linalg.solve(a, np.broadcast_to(f, a.shape[:-1] + (1,)))
            x1 = -np.linalg.solve(a, a1 @ lu_x)
            x2 = -np.linalg.solve(a, a2 @ lu_x + 2.0 * (a1 @ x1))
            x, x1, x2 = lu_x[..., 0], x1[..., 0], x2[..., 0]
            if blade is None:
                blade = np.abs(x).argmax(axis=-1)[..., None]
            xb, x1b, x2b = (np.take_along_axis(v, blade, axis=-1)[..., 0] for v in (x, x1, x2))
            s = np.abs(xb) ** 2
            s1 = 2.0 * np.real(np.conj(xb) * x1b)
            s2 = 2.0 * np.real(np.conj(xb) * x2b + np.abs(x1b) ** 2)
            # Newton on 1/s: F' = -s1/s^2, F'' = (2 s1^2 - s s2)/s^3
            den = 2.0 * s1**2 - s * s2
            step = np.where(den > 0, s * s1 / np.where(den > 0, den, 1.0), np.sign(s1) * half)
            step = np.clip(step, -half, half)
            z = z + step
            if np.all(np.abs(step) <= 1e-13 * np.abs(z)):
                break
        x = self.response(z, deviations)
        peak = np.abs(x).max(axis=(-1, -2))
        return peak / self.tuned[None, :], z


@numba.njit(parallel=True, cache=True)
def _low_rank_update(inv, slots, corr, force_t):  # pragma: no cover - compiled
    """``inv - inv[..., :, slots] @ corr`` and its responses to the forces, in one pass.

    ``inv`` (P, E, K, N, N), ``slots`` (R,), ``corr`` (P, E, K, R, N), ``force_t`` (E, N).
    Returns the updated inverses and ``x = inv' @ force_e``, shape (P, E, K, N): the
    rank-R Woodbury update of :meth:`SwapEvaluator.update` without the (P, E, K, N, N)
    temporaries (at 92 blades they cost most of its time).
    """
    n_p, n_e, n_k, n, _ = inv.shape
    r = len(slots)
    out = np.empty_like(inv)
    x = np.empty((n_p, n_e, n_k, n), inv.dtype)
    for job in numba.prange(n_p * n_e * n_k):
        p = job // (n_e * n_k)
        e = (job // n_k) % n_e
        k = job % n_k
        for i in range(n):
            acc = 0j
            for j in range(n):
                v = inv[p, e, k, i, j]
                for q in range(r):
                    v -= inv[p, e, k, i, slots[q]] * corr[p, e, k, q, j]
                out[p, e, k, i, j] = v
                acc += v * force_t[e, j]
            x[p, e, k, i] = acc
    return out, x


@numba.njit(parallel=True, cache=True)
def _swap_peaks(inv_t, x, zz, slots, du):  # pragma: no cover - compiled
    """``max |x'|`` over anchors and blades of every swap, shape (C, P, E).

    The rank-2 branch of :meth:`SwapEvaluator._moved` (the closed-form 2 x 2 inverse),
    one (candidate, draw, EO) per job, the moved responses never stored.
    ``inv_t`` (P, E, K, N, N): ``inv_t[..., j, :]`` is column j of ``A^-1``; ``x``
    (P, E, K, N) the responses; ``zz`` (P, E, K) ``-z m_b``; ``slots`` (C, 2);
    ``du`` (C, P, 2) the changes of ``u`` there.
    """
    n_c = slots.shape[0]
    n_p, n_e, n_k, n = x.shape
    out = np.empty((n_c, n_p, n_e))
    for job in numba.prange(n_c * n_p * n_e):
        c = job // (n_p * n_e)
        p = (job // n_e) % n_p
        e = job % n_e
        s0 = slots[c, 0]
        s1 = slots[c, 1]
        top = 0.0
        for k in range(n_k):
            col0 = inv_t[p, e, k, s0]
            col1 = inv_t[p, e, k, s1]
            dd0 = zz[p, e, k] * du[c, p, 0]
            dd1 = zz[p, e, k] * du[c, p, 1]
            rhs0 = dd0 * x[p, e, k, s0]
            rhs1 = dd1 * x[p, e, k, s1]
            m00 = 1.0 + dd0 * col0[s0]
            m01 = dd0 * col1[s0]
            m10 = dd1 * col0[s1]
            m11 = 1.0 + dd1 * col1[s1]
            det = m00 * m11 - m01 * m10
            y0 = (m11 * rhs0 - m01 * rhs1) / det
            y1 = (m00 * rhs1 - m10 * rhs0) / det
            for j in range(n):
                v = x[p, e, k, j] - (col0[j] * y0 + col1[j] * y1)
                a2 = v.real * v.real + v.imag * v.imag
                if a2 > top:
                    top = a2
        out[c, p, e] = np.sqrt(top)
    return out


class OrderBounds:
    """Lower bounds of an arrangement objective for orders near a current order.

    The objective (:class:`patopt.sequencing.search.ArrangementObjective`) is a monotone
    statistic (mean, max, quantile) over draws of the AF per engine order, aggregated
    (max or mean) over engine orders: a lower bound of every AF gives a lower bound of
    the objective. A state (anchors, inverses) is kept per current order; the state of
    an order reached by a small move from a kept one is its rank-r update (refreshed
    from the exact engine after ``refresh`` updates).

    Parameters
    ----------
    f : ArrangementObjective
    max_rank : int
        Candidates that change more slots get no bound (NaN).
    refresh : int
    """

    def __init__(self, f, max_rank=8, refresh=8, keep=64):
        self.f = f
        self.ev = SwapEvaluator(f.model, f.eos)
        self.max_rank, self.refresh, self.keep = int(max_rank), int(refresh), int(keep)
        self.states: dict = {}
        self.n_bounds = 0
        self.n_estimates = 0

    def patterns(self, orders):
        """The deviations of each draw of each order, shape (C, P, N)."""
        orders = np.atleast_2d(orders)
        d = self.f.d[orders]
        if self.f.delta is None:
            return d[:, None, :]
        return d[:, None, :] + self.f.delta[:, orders].transpose(1, 0, 2)

    def state(self, order, parent=None):
        """The kept state of ``order`` (from ``parent``'s by an update when small)."""
        order = np.asarray(order)
        key = order.tobytes()
        if key in self.states:
            return self.states[key]
        st = None
        if parent is not None and parent.tobytes() in self.states:
            ps = self.states[parent.tobytes()]
            s = np.flatnonzero(order != parent)
            if ps["age"] < self.refresh and 0 < len(s) <= self.max_rank:
                st = self.ev.update(ps, s, self.patterns(order)[0][:, s])
                st["age"] = ps["age"] + 1
        if st is None:
            st = self.ev.state(self.patterns(order)[0])
            st["age"] = 0
        self._keep(key, st)
        return st

    def value(self, st) -> float:
        """The exact objective of a state made by the engine (``st["af"]``)."""
        f = self.f
        af = st["af"][None]  # (1, P, E)
        per_eo = f.objective._statistic_of(af) if f.delta is not None else af[:, 0, :]
        return float(f.aggregate(per_eo)[0])

    def fresh(self, orders) -> np.ndarray:
        """The states of ``orders`` (O, N) from one exact engine call (new anchors at
        their own peaks), kept; returns their exact objective values, shape (O,)."""
        orders = np.atleast_2d(np.asarray(orders))
        pats = self.patterns(orders)  # (O, P, N)
        o, n_p = pats.shape[:2]
        big = self.ev.state(pats.reshape(o * n_p, -1))
        out = np.empty(o)
        for i in range(o):
            part = slice(i * n_p, (i + 1) * n_p)
            st = {k: big[k][part] for k in ("z", "inv", "x", "u", "af")}
            st["age"] = 0
            self._keep(orders[i].tobytes(), st)
            out[i] = self.value(st)
        return out

    def _keep(self, key, st):
        size = st["inv"].nbytes + st["x"].nbytes
        self.states.pop(key, None)
        while self.states and (
            len(self.states) >= self.keep or size * len(self.states) > KEEP_BYTES
        ):
            self.states.pop(next(iter(self.states)))
        self.states[key] = st

    def _moved(self, cur, cands):
        """``(cands (C, N), moved slots (C, N) bool, rank (C,), usable indices, NaN out)``:
        a candidate is usable when it moves between 1 and ``max_rank`` slots."""
        cands = np.atleast_2d(np.asarray(cands))
        diff = cands != np.asarray(cur)[None, :]
        rank = diff.sum(axis=1)
        ok = np.flatnonzero((rank > 0) & (rank <= self.max_rank))
        return cands, diff, rank, ok, np.full(len(cands), np.nan)

    def estimate(self, cur, cands) -> np.ndarray:
        """Estimated objective of ``cands`` (C, N) near ``cur`` (:meth:`SwapEvaluator.estimate`
        at the kept state of ``cur``), shape (C,); NaN beyond ``max_rank`` moved slots."""
        cands, diff, rank, ok, out = self._moved(cur, cands)
        if not len(ok):
            return out
        st = self.state(cur)
        f = self.f
        for r in np.unique(rank[ok]):
            grp = ok[rank[ok] == r]
            slots = np.nonzero(diff[grp])[1].reshape(len(grp), r)  # row-major: per row
            new = np.take_along_axis(self.patterns(cands[grp]), slots[:, None, :], axis=2)
            af = self.ev.estimate(st, slots, new)  # (C, P, E)
            per_eo = f.objective._statistic_of(af) if f.delta is not None else af[:, 0, :]
            out[grp] = f.aggregate(per_eo)
        self.n_estimates += len(ok)
        return out

    def _group(self, st, cands, diff, r):
        slots = np.empty((len(cands), r), dtype=int)
        for i in range(len(cands)):
            sl = np.flatnonzero(diff[i])
            slots[i] = np.concatenate([sl, np.full(r - len(sl), sl[0])])
        new = np.take_along_axis(self.patterns(cands), slots[:, None, :], axis=2)
        lb = self.ev.bounds(st, slots, new)  # (C, P, E)
        self.n_bounds += len(cands)
        f = self.f
        lb = f.objective._statistic_of(lb) if f.delta is not None else lb[:, 0, :]
        return f.aggregate(lb)

    def __call__(self, cur, cands) -> np.ndarray:
        """Lower bounds of the objective of ``cands`` (C, N) near ``cur``, shape (C,).

        NaN for a candidate that changes more than ``max_rank`` slots (or none).
        """
        cands, diff, rank, ok, out = self._moved(cur, cands)
        if not len(ok):
            return out
        st = self.state(cur)
        for grp in (ok[rank[ok] == 2], ok[rank[ok] > 2]):  # swaps by the closed form
            if len(grp):
                out[grp] = self._group(st, cands[grp], diff[grp], int(rank[grp].max()))
        return out
