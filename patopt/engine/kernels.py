"""Compiled kernels of the peak search (numba, compiled once per machine and cached).

Why numba: the refinement is a short scalar iteration per (pattern, blade, engine
order) over a few dozen modes; NumPy would need large temporaries and index gathers
for it, which cost 5-10x more on this size of problem.
"""

from __future__ import annotations

import os

# GNU OpenMP (numba's threading layer here) spins its idle threads; on a shared,
# oversubscribed machine the spinning steals the cores the other thread needs: at load
# 16 on 2 cores the sequencing engine took twice the wall and CPU time of PASSIVE
# (benchmarks/bench_sequence.py --speed). A user's own setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402
import numpy as np  # noqa: E402


@numba.njit(parallel=True, cache=True)
def _resolvent_into(poles, pts, h):  # pragma: no cover - compiled
    n_b, m = poles.shape
    p_n = pts.shape[1]
    for b in numba.prange(n_b):
        for i in range(m):
            lr = poles[b, i].real
            li = poles[b, i].imag
            for p in range(p_n):
                a = lr - pts[b, p]
                inv = 1.0 / (a * a + li * li)
                h[b, i, p] = complex(a * inv, -li * inv)
    return h


def resolvent(poles, pts, dtype=np.complex64):
    """``1 / (p_m - z_p)``, shape (B, m, P); single precision by default (for sampling).

    Parameters
    ----------
    poles : ndarray, shape (B, m), complex128
        Poles in the frequency variable z.
    pts : ndarray, shape (B, P), float64
        Real points z.
    dtype : numpy dtype
        ``complex64`` (seeding) or ``complex128`` (frequency-response curves).
    """
    h = np.empty((poles.shape[0], poles.shape[1], pts.shape[1]), dtype)
    return _resolvent_into(poles, pts, h)


@numba.njit(parallel=True, cache=True)
def modal_coefficients(resp, modal_force):  # pragma: no cover - compiled
    """``C[b, r*E + e, m] = resp[b, r, m] * modal_force[b, m, e]`` (for the Newton sums).

    Parameters
    ----------
    resp : ndarray, shape (B, R, m), float64 or complex128
    modal_force : ndarray, shape (B, m, E), complex128

    Returns
    -------
    coef : ndarray, shape (B, R*E, m), complex128
    """
    n_b, n_r, m = resp.shape
    n_e = modal_force.shape[2]
    coef = np.empty((n_b, n_r * n_e, m), np.complex128)
    for b in numba.prange(n_b):
        for r in range(n_r):
            for e in range(n_e):
                row = r * n_e + e
                for k in range(m):
                    coef[b, row, k] = resp[b, r, k] * modal_force[b, k, e]
    return coef


@numba.njit(parallel=True, cache=True, fastmath={"contract", "arcp"})
def weighted_resolvent(poles, modal_force, pts, first, count, g):  # pragma: no cover
    """``G[b, k, e*P + p] = modal_force[b, first+k, e] / (poles[b, first+k] - pts[b, p])``.

    The sampling operand for the targeted modes ``first .. first+count-1``, complex64,
    shape (B, count, E*P): the sampled response is then ``response[:, :, modes] @ G``,
    a real x complex product for real modes. ``Re(p) - z`` is formed in double
    precision (z is within a few half-widths of the pole), the rest in single
    precision, the precision of the samples (the peaks are refined in double).
    ``g`` (complex64, shape (B, count, E*P)) receives the result (a reused buffer).
    """
    n_b = poles.shape[0]
    n_e = modal_force.shape[2]
    p_n = pts.shape[1]
    for b in numba.prange(n_b):
        h_re = np.empty(p_n, np.float32)
        h_im = np.empty(p_n, np.float32)
        for k in range(count):
            i = first + k
            lr = poles[b, i].real
            li = np.float32(poles[b, i].imag)
            for p in range(p_n):
                a = np.float32(lr - pts[b, p])
                inv = np.float32(1.0) / (a * a + li * li)
                h_re[p] = a * inv
                h_im[p] = -li * inv
            for e in range(n_e):
                mr = np.float32(modal_force[b, i, e].real)
                mi = np.float32(modal_force[b, i, e].imag)
                base = e * p_n
                for p in range(p_n):
                    g[b, k, base + p] = complex(
                        mr * h_re[p] - mi * h_im[p], mr * h_im[p] + mi * h_re[p]
                    )
    return g


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def _modal_sum(coef, poles, s):  # pragma: no cover - compiled
    """|x|^2, Re(conj(x) x') and |x'|^2 + Re(conj(x) x'') of the pole sum at real z = s.

    In real arithmetic with reassociation allowed, so the sum over modes vectorises
    (the order of a sum of a few dozen terms moves its last bits only; NaN and inf
    still propagate, no ``fastmath`` flag assumes them away).
    """
    x0r = 0.0
    x0i = 0.0
    x1r = 0.0
    x1i = 0.0
    x2r = 0.0
    x2i = 0.0
    for k in range(coef.shape[0]):
        a = poles[k].real - s
        b = poles[k].imag
        inv = 1.0 / (a * a + b * b)
        hr = a * inv
        hi = -b * inv
        cr = coef[k].real
        ci = coef[k].imag
        c1r = cr * hr - ci * hi
        c1i = cr * hi + ci * hr
        c2r = c1r * hr - c1i * hi
        c2i = c1r * hi + c1i * hr
        x0r += c1r
        x0i += c1i
        x1r += c2r
        x1i += c2i
        x2r += c2r * hr - c2i * hi
        x2i += c2r * hi + c2i * hr
    x2r *= 2.0
    x2i *= 2.0
    f = x0r * x0r + x0i * x0i
    g = x0r * x1r + x0i * x1i
    curv = x1r * x1r + x1i * x1i + (x0r * x2r + x0i * x2i)
    return f, g, curv


@numba.njit(cache=True)
def _newton(coef, poles, rel, s, lo, hi, tol, max_iter):  # pragma: no cover - compiled
    """Maximise |x(s)|^2 from seed s by safeguarded Newton on 1/|x|^2.

    ``rel * s`` is the half-power half-width near s (``eta`` for z = w^2).
    """
    f, g, curv = _modal_sum(coef, poles, s)
    trust = rel * s
    for _ in range(max_iter):
        # phi = 1/|x|^2 is exactly quadratic in s near an isolated resonance:
        # phi'' > 0  <=>  4 g^2/f - curv > 0, and the Newton step is g / (4 g^2/f - curv).
        denom = 4.0 * g * g / f - curv if f > 0 else -1.0
        if denom > 0:
            step = g / denom
        else:
            step = trust if g > 0 else -trust
        step = min(max(step, -trust), trust)
        s_new = min(max(s + step, lo), hi)
        f_new, g_new, c_new = _modal_sum(coef, poles, s_new)
        moved = abs(s_new - s)
        if f_new >= f:
            s, f, g, curv = s_new, f_new, g_new, c_new
        else:
            trust *= 0.5
        if moved <= tol * rel * s:
            break
    return s, f


@numba.njit(cache=True)
def _refine_row(
    sampled, pts, resp, modal_force, poles, rel, s_lo, s_hi, margin, tol, max_iter, b, r
):  # pragma: no cover - compiled
    """Peak ``(|x|^2, s)`` of row ``r`` of pattern ``b``: Newton from every sampled local
    maximum within ``margin`` of the row's best (the arguments as :func:`refine_peaks`)."""
    p_n = sampled.shape[2]
    n_e = modal_force.shape[2]
    m = poles.shape[1]
    coef = np.empty(m, np.complex128)
    for k in range(m):
        coef[k] = resp[b, r // n_e, k] * modal_force[b, k, r % n_e]
    row = np.empty(p_n, np.float32)
    best = np.float32(0.0)
    for p in range(p_n):
        v = sampled[b, r, p]
        a2 = v.real * v.real + v.imag * v.imag
        row[p] = a2
        if a2 > best:
            best = a2
    floor = (1.0 - margin) * best
    top_f = -1.0
    top_s = 0.0
    for p in range(p_n):
        v = row[p]
        if v < floor:
            continue
        if p > 0 and row[p - 1] > v:
            continue
        if p < p_n - 1 and row[p + 1] > v:
            continue
        s, f = _newton(coef, poles[b], rel, pts[b, p], s_lo[b], s_hi[b], tol, max_iter)
        if f > top_f:
            top_f = f
            top_s = s
    return top_f, top_s


@numba.njit(parallel=True, cache=True)
def refine_peaks(
    sampled, pts, resp, modal_force, poles, rel, s_lo, s_hi, margin, tol, max_iter
):  # pragma: no cover
    """Peak of every row from its sampled curve.

    Parameters
    ----------
    sampled : ndarray, shape (B, R, P), complex64
        The sampled response ``x`` of row r of pattern b at the sorted points
        ``pts[b]`` (``|x|^2`` is formed here, row by row).
    pts : ndarray, shape (B, P)
        Sample points in ``s = w^2``, ascending per pattern.
    resp : ndarray, shape (B, R / E, m), float64 or complex128
        Right modal vectors at the response DOFs.
    modal_force : ndarray, shape (B, m, E), complex128
        Left vectors dotted with each engine order's force: row ``r`` of ``sampled`` is
        response row ``r // E`` under engine order ``r % E``, whose modal coefficients
        ``resp[b, r // E, k] * modal_force[b, k, r % E]`` are formed here, row by row
        (no (B, R, m) array).
    poles : ndarray, shape (B, m), complex
        Poles in the frequency variable z.
    rel : float
        Relative half-power half-width (``eta`` for z = w^2, ``eta / 2`` for z = w).
    s_lo, s_hi : ndarray, shape (B,)
        Band limits in s.
    margin : float
        A sampled local maximum seeds Newton if ``|x|^2 >= (1 - margin) * row best``.
    tol : float
        Newton stops when a step is below ``tol`` half-power widths.
    max_iter : int

    Returns
    -------
    peak2, peak_s : ndarray, shape (B, R)
        ``|x|^2`` at each row's peak and where it is.
    """
    n_b, n_r = sampled.shape[:2]
    peak2 = np.empty((n_b, n_r))
    peak_s = np.empty((n_b, n_r))
    for job in numba.prange(n_b * n_r):
        b = job // n_r
        r = job % n_r
        top_f, top_s = _refine_row(
            sampled, pts, resp, modal_force, poles, rel, s_lo, s_hi, margin, tol, max_iter, b, r
        )
        peak2[b, r] = top_f
        peak_s[b, r] = top_s
    return peak2, peak_s


@numba.njit(cache=True)
def row_best(sampled):  # pragma: no cover - compiled
    """Largest sampled ``|x|^2`` of every row, shape (B, R), float32 (NaN: a non-finite
    sample in the row).

    Parameters
    ----------
    sampled : ndarray, shape (B, R, P), complex64
        As :func:`refine_peaks`.
    """
    n_b, n_r, p_n = sampled.shape
    out = np.empty((n_b, n_r), np.float32)
    # serial: a few microseconds per pattern, less than a parallel launch costs on a
    # loaded machine (4 ms per call at load 21, profiled)
    for job in range(n_b * n_r):
        b = job // n_r
        r = job % n_r
        best = np.float32(0.0)
        bad = False
        for p in range(p_n):
            v = sampled[b, r, p]
            a2 = v.real * v.real + v.imag * v.imag
            if not np.isfinite(a2):
                bad = True
            if a2 > best:
                best = a2
        out[b, r] = np.float32(np.nan) if bad else best
    return out


@numba.njit(parallel=True, cache=True)
def refine_rows(
    sampled, pts, resp, modal_force, poles, rel, s_lo, s_hi, margin, tol, max_iter, jobs
):  # pragma: no cover
    """:func:`refine_peaks` for the rows ``jobs`` only (flat indices ``b * R + r``).

    Both kernels run :func:`_refine_row` per row, so a row's peak is the one
    :func:`refine_peaks` finds (``tests/test_engine_amplification.py`` checks it bit for
    bit).

    Returns
    -------
    peak2, peak_s : ndarray, shape (J,)
        ``|x|^2`` at each listed row's peak and where it is.
    """
    n_r = sampled.shape[1]
    n_j = len(jobs)
    peak2 = np.empty(n_j)
    peak_s = np.empty(n_j)
    for i in numba.prange(n_j):
        job = jobs[i]
        b = job // n_r
        r = job % n_r
        top_f, top_s = _refine_row(
            sampled, pts, resp, modal_force, poles, rel, s_lo, s_hi, margin, tol, max_iter, b, r
        )
        peak2[i] = top_f
        peak_s[i] = top_s
    return peak2, peak_s
