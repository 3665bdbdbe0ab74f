"""A slow, independent reference: dense direct solves on a fine grid, then refinement.

Nothing here calls patopt's eigen-decomposition or its peak finder. The system matrices
are assembled from first principles (springs and masses, or the FMM formulas in the
complex travelling-wave basis) and the damped system ``(K (1 + i eta) - w^2 M) x = f``
is solved directly at every grid frequency.
"""

from __future__ import annotations

import numpy as np

# the golden-section step only: the physics of this reference stays independent
from patopt.testing import _golden_max


def lumped_matrices(n, mb, md, kb, kd, kc, deviations, kind="mass"):
    """Full (2N x 2N) K, M of the lumped disc, DOF order (blade_0, disc_0, blade_1, ...)."""
    d = np.asarray(deviations, dtype=float)
    K = np.zeros((2 * n, 2 * n))
    M = np.zeros((2 * n, 2 * n))

    def spring(i, j, k):
        K[i, i] += k
        K[j, j] += k
        K[i, j] -= k
        K[j, i] -= k

    for j in range(n):
        b, dd = 2 * j, 2 * j + 1
        kbj = kb * (1 + d[j]) ** 2 if kind == "stiffness" else kb
        mbj = mb / (1 + d[j]) ** 2 if kind == "mass" else mb
        spring(b, dd, kbj)
        K[dd, dd] += kd  # to ground
        spring(dd, 2 * ((j + 1) % n) + 1, kc)
        M[b, b] = mbj
        M[dd, dd] = md
    force_dofs = np.arange(0, 2 * n, 2)
    return K, M, force_dofs


def family_matrices(
    n, freqs, deviations, kind="mass", participation=None, amplitude=None, values=None
):
    """Complex FMM matrices in the basis E[j, n] = exp(i 2 pi j n / N)/sqrt(N).

    ``values``: the per-blade u (mass) or s (stiffness), default the exact formulas.
    """
    d = np.asarray(deviations, dtype=float)
    nd = np.minimum(np.arange(n), n - np.arange(n))
    w = np.asarray(freqs, dtype=float)[nd]
    p = np.ones(n) if participation is None else np.asarray(participation)[nd]
    a = np.sqrt(p) if amplitude is None else np.asarray(amplitude)[nd]
    j = np.arange(n)
    E = np.exp(2j * np.pi * np.outer(j, np.arange(n)) / n) / np.sqrt(n)
    W = np.diag(w)
    G = np.diag(np.sqrt(p))
    if kind == "stiffness":
        s = (1 + d) ** 2 - 1 if values is None else values
        K = W @ W + W @ G @ E.conj().T @ np.diag(s) @ E @ G @ W
        M = np.eye(n, dtype=complex)
    else:
        u = (1 + d) ** -2 - 1 if values is None else values
        K = (W @ W).astype(complex)
        M = np.eye(n) + G @ E.conj().T @ np.diag(u) @ E @ G
    return K, M, E @ np.diag(a), a


def _blade_amplitudes(K, M, eta, f, out, w):
    """|out @ x(w)| for a vector of frequencies w; out maps DOFs to blade responses."""
    A = K[None] * (1 + 1j * eta) - (w**2)[:, None, None] * M[None]
    x = np.linalg.solve(A, np.broadcast_to(f, (len(w), len(f)))[..., None])[..., 0]
    return np.abs(x @ out.T)


def dense_peaks(K, M, eta, f, out, band, n_grid=4000, n_refine=60):
    """Peak of each blade's amplitude over ``band`` = (low, high).

    A uniform grid of ``n_grid`` frequencies, then for every blade golden-section
    refinement around its three highest grid local maxima (and the edges).
    """
    lo, hi = band
    w = np.linspace(lo, hi, n_grid)
    amp = _blade_amplitudes(K, M, eta, f, out, w)  # (G, R)
    step = w[1] - w[0]
    peaks = amp.max(axis=0).copy()
    for r in range(amp.shape[1]):
        a = amp[:, r]
        interior = np.flatnonzero((a[1:-1] >= a[:-2]) & (a[1:-1] >= a[2:])) + 1
        cand = interior[np.argsort(-a[interior])[:3]]
        for c in cand:
            x0, x1 = w[c] - step, w[c] + step

            def val(x, r=r):
                return _blade_amplitudes(K, M, eta, f, out[r : r + 1], np.array([x]))[0, 0]

            peaks[r] = max(peaks[r], _golden_max(val, x0, x1, n_refine)[1])
    return peaks


def refined_solve(K, M, eta, f, w, iterations=3):
    """``(K (1 + i eta) - w^2 M) x = f`` to near double precision: one complex LU, then
    iterative refinement with residuals in extended precision (``np.clongdouble``).

    A plain dense solve loses about ``cond * eps`` (1e-6 for an FE sector whose
    eigenvalues span 1e7); the refined one keeps the solution to about 1e-13 and
    serves as the reference for checks tighter than that.
    """
    import scipy.linalg

    # equilibrate (S A S y = S f, x = S y, S = diag(K)^-1/2, exact powers of two): an FE
    # sector mixes DOF kinds (deflections, slopes), and the attainable accuracy is about
    # cond(S A S) times the residual precision
    s = 2.0 ** np.round(-0.5 * np.log2(np.abs(np.diag(K))))
    ks, ms = K * np.outer(s, s), M * np.outer(s, s)
    a = ks * (1 + 1j * eta) - w**2 * ms
    lu = scipy.linalg.lu_factor(a)
    wl = np.longdouble(w)
    a_ext = ks.astype(np.longdouble) * (1 + 1j * np.longdouble(eta)) - wl * wl * ms.astype(
        np.longdouble
    )
    f_ext = (np.asarray(f) * s).astype(np.clongdouble)
    y = scipy.linalg.lu_solve(lu, np.asarray(f) * s).astype(np.clongdouble)
    for _ in range(iterations):
        r = f_ext - a_ext @ y
        y = y + scipy.linalg.lu_solve(lu, r.astype(complex))
    return y * s


def refined_peak(K, M, eta, f, row, w0, step=1e-4):
    """Peak of ``|x[row]|`` near ``w0`` (a parabola in w through three refined solves
    ``step`` half-power half-widths apart; w0 within a small fraction of a width of the
    peak, as the engine's peak frequency is). Returns (peak amplitude, frequency)."""
    h = step * eta * w0 / 2
    ws = w0 + h * np.array([-1.0, 0.0, 1.0])
    y = np.array([abs(complex(refined_solve(K, M, eta, f, w)[row])) ** 2 for w in ws])
    den = y[0] - 2 * y[1] + y[2]
    t = 0.5 * (y[0] - y[2]) / den if den < 0 else 0.0
    peak2 = y[1] - 0.25 * (y[0] - y[2]) * t
    return float(np.sqrt(peak2)), float(w0 + t * h)


def refined_peaks(model, deviations, engine_orders, res):
    """Peak of each pattern and engine order by :func:`refined_peak`, shape (B, E).

    For a cyclic model with ``matrices``, ``_force`` and ``_dof_rows``, at the blade
    and frequency where ``res`` (its forced response) puts each peak.
    """
    rows = model._dof_rows(model.response_dofs)
    ref = np.empty((len(deviations), len(engine_orders)))
    for b in range(len(deviations)):
        k, m = (a[0] for a in model.matrices(deviations[b : b + 1]))
        for e, eo in enumerate(engine_orders):
            f = model._force(np.array([eo]))[:, 0]
            j = res.blade_peaks[b, :, e].argmax()
            w0 = res.blade_peak_frequency[b, j, e]
            ref[b, e] = refined_peak(k, m, model.loss_factor, f, rows[j], w0)[0]
    return ref
