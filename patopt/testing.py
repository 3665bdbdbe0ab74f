"""The conformance kit: the invariants every bladed-disc model must satisfy.

A new model is one class plus one test line::

    from patopt.testing import check_model

    def test_my_model_conforms():
        check_model(MyDisc(...))

:func:`check_model` runs, on seeded random patterns:

``modal``
    the model's :class:`~patopt.engine.modal.ModalSystem` is well formed (shapes, sorted
    poles, a non-empty targeted band) and its pole sum equals the model's dense direct
    solve (:meth:`direct_response`) at sampled frequencies;
``tuned``
    the tuned disc has AF = 1 and every blade responds alike, for several engine orders;
``rotation``
    rotating a pattern rotates the blade peaks and leaves AF unchanged;
``reversal``
    reflecting a pattern and negating the engine orders leaves AF unchanged; only where
    ``model.symmetries()`` holds ``"reflection"`` (a rotating model breaks it: the kit
    then checks nothing and reports the tag);
``aliasing``
    engine orders ``e`` and ``e + k N`` give the same AF;
``batch``
    a batch equals its patterns evaluated one by one, with the documented shapes;
``dense``
    the engine's blade peaks agree with a fine-grid search of the dense direct solve,
    refined by golden sections (independent of the engine's peak search).

Every check raises ``AssertionError`` naming the model, the check and the numbers.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from patopt.engine.response import forced_response

__all__ = [
    "CHECKS",
    "check_model",
    "dense_peaks",
    "sparse_disc",
    "sparse_exact_response",
    "sparse_reference",
]

CHECKS = ("modal", "tuned", "rotation", "reversal", "aliasing", "batch", "dense")


def _fail(model, check, message):
    raise AssertionError(f"{type(model).__name__} fails {check!r}: {message}")


def _close(model, check, a, b, rtol, atol=0.0):
    a, b = np.asarray(a), np.asarray(b)
    err = np.abs(a - b) - atol - rtol * np.abs(b)
    if np.any(err > 0):
        k = np.unravel_index(np.argmax(err), err.shape) if err.ndim else ()
        _fail(model, check, f"{a[k]!r} != {b[k]!r} (rtol {rtol:g}, atol {atol:g}) at {k}")


def dense_peaks(amplitude, band, n_grid=3000, n_refine=50):
    """Peak of every column of ``amplitude(w) -> (F, R)`` over ``band`` = (low, high).

    A uniform grid, then golden-section refinement around each column's three highest
    grid local maxima. Knows nothing of poles or modes.

    Returns
    -------
    ndarray, shape (R,)
    """
    lo, hi = band
    w = np.linspace(lo, hi, n_grid)
    amp = amplitude(w)
    step = w[1] - w[0]
    peaks = amp.max(axis=0).copy()
    gr = (np.sqrt(5.0) - 1.0) / 2.0
    for r in range(amp.shape[1]):
        a = amp[:, r]
        interior = np.flatnonzero((a[1:-1] >= a[:-2]) & (a[1:-1] >= a[2:])) + 1
        for c in interior[np.argsort(-a[interior])[:3]]:
            x0, x1 = max(w[c] - step, lo), min(w[c] + step, hi)
            c1, c2 = x1 - gr * (x1 - x0), x0 + gr * (x1 - x0)
            f1, f2 = amplitude(np.array([c1, c2]))[:, r]
            for _ in range(n_refine):
                if f1 > f2:
                    x1, c2, f2 = c2, c1, f1
                    c1 = x1 - gr * (x1 - x0)
                    f1 = amplitude(np.array([c1]))[0, r]
                else:
                    x0, c1, f1 = c1, c2, f2
                    c2 = x0 + gr * (x1 - x0)
                    f2 = amplitude(np.array([c2]))[0, r]
            peaks[r] = max(peaks[r], f1, f2)
    return peaks


def check_model(
    model,
    *,
    engine_orders=(1, 2, 3),
    amplitude: float = 0.05,
    seed: int = 0,
    checks=CHECKS,
    rtol: float = 1e-6,
    band=None,
) -> dict:
    """Run the conformance checks on a model; raise ``AssertionError`` on a failure.

    Parameters
    ----------
    model : bladed-disc model
    engine_orders : sequence of int
        Engine orders to check (small, distinct modulo N).
    amplitude : float
        Random patterns are ``U(-amplitude, amplitude)``.
    seed : int
    checks : sequence of str
        A subset of :data:`CHECKS`.
    rtol : float
        Tolerance against the dense direct solve (the invariants use 1e-9).
    band : (float, float), optional
        An explicit excitation band, for models whose default band needs one.

    Returns
    -------
    dict
        Check name -> ``"passed"`` or ``"not a symmetry (tag: ...)"``.
    """
    unknown = set(checks) - set(CHECKS)
    if unknown:
        raise ValueError(f"checks must be among {CHECKS}, got {sorted(unknown)}")
    n = model.n_blades
    rng = np.random.default_rng(np.random.SeedSequence([seed, n]))
    d = rng.uniform(-amplitude, amplitude, n)
    eos = [int(e) for e in engine_orders]
    report = {}

    def fr(dev, e):
        return forced_response(model, dev, e, band=band)

    if "modal" in checks:
        report["modal"] = _check_modal(model, fr, d, eos)
    if "tuned" in checks:
        tuned_eos = sorted({0, 1, 2, n // 2, n + 1, -2} | set(eos))
        res = fr(np.zeros(n), tuned_eos)
        _close(model, "tuned", res.amplification, np.ones_like(res.amplification), 0, 1e-9)
        _close(model, "tuned", res.blade_peaks, np.ones_like(res.blade_peaks), 0, 1e-9)
        report["tuned"] = "passed"
    base = fr(d, eos)
    for name, check in (
        ("rotation", _check_rotation),
        ("reversal", _check_reversal),
        ("aliasing", _check_aliasing),
        ("batch", _check_batch),
    ):
        if name in checks:
            report[name] = check(model, fr, d, eos, base)
    if "dense" in checks:
        report["dense"] = _check_dense(model, fr, d, eos, rtol)
    return report


def _check_modal(model, fr, d, eos) -> str:
    n = model.n_blades
    ms = model.modal_system(d[None, :], np.array([e % n for e in eos]))
    try:
        ms.check()
    except ValueError as exc:
        _fail(model, "modal", str(exc))
    res = fr(d, eos[0])
    w = np.linspace(*res.band, 7)
    z = ms.to_variable(w)
    coef = ms.coefficients()[0].reshape(-1, len(eos), ms.poles.shape[1])[:, 0, :]
    pole_sum = coef @ (1.0 / (ms.poles[0][:, None] - z[None, :]))
    direct = model.direct_response(d, eos[0], w).T
    _close(model, "modal", np.abs(pole_sum), np.abs(direct), 1e-8, 1e-12 * np.abs(direct).max())
    return "passed"


def _check_rotation(model, fr, d, eos, base) -> str:
    n = model.n_blades
    for k in (1, n // 2, n - 1):
        rot = fr(np.roll(d, k), eos)
        _close(model, "rotation", rot.amplification, base.amplification, 1e-9)
        _close(model, "rotation", rot.blade_peaks, np.roll(base.blade_peaks, k, axis=0), 1e-8)
    return "passed"


def _check_reversal(model, fr, d, eos, base) -> str:
    if "reflection" not in model.symmetries():
        return "not a symmetry (tag: no 'reflection' in symmetries())"
    rev = fr(d[::-1], [-e for e in eos])
    _close(model, "reversal", rev.amplification, base.amplification, 1e-9)
    return "passed"


def _check_aliasing(model, fr, d, eos, base) -> str:
    n = model.n_blades
    ali = fr(d, [e + n * (1 + i % 2) * (-1) ** i for i, e in enumerate(eos)])
    _close(model, "aliasing", ali.amplification, base.amplification, 1e-9)
    return "passed"


def _check_batch(model, fr, d, eos, base) -> str:
    n = model.n_blades
    batch = fr(np.stack([d, np.roll(d, 2), -d]), eos)
    if batch.amplification.shape != (3, len(eos)) or batch.blade_peaks.shape != (3, n, len(eos)):
        _fail(model, "batch", f"shapes {batch.amplification.shape}, {batch.blade_peaks.shape}")
    single = fr(-d, eos[-1])
    _close(model, "batch", single.amplification, batch.amplification[2, -1], 1e-12)
    return "passed"


def _check_dense(model, fr, d, eos, rtol) -> str:
    n = model.n_blades
    e = eos[0]
    res, tuned = fr(d, e), fr(np.zeros(n), e)
    nr = len(res.blade_peaks) and model.modal_system(d[None], np.array([e % n])).n_response

    def amp_of(dev):
        return lambda w: np.abs(model.direct_response(dev, e, w)).reshape(len(w), n, nr).max(axis=2)

    tuned_ref = dense_peaks(amp_of(np.zeros(n)), tuned.band).max()
    ref = dense_peaks(amp_of(d), res.band) / tuned_ref
    _close(model, "dense", res.blade_peaks, ref, rtol)
    _close(model, "dense", res.tuned_peak, tuned_ref, rtol)
    return "passed"


# -- the exact reference at scale ------------------------------------------------------
def sparse_disc(model, deviations):
    """The whole mistuned disc of a :class:`~patopt.models.cmm.CMMModel`, sparse.

    Parameters
    ----------
    model : CMMModel
    deviations : array_like, shape (N,)

    Returns
    -------
    stiffness, mass : scipy.sparse.csc_array, shape (N n, N n)
    sector : SparseSector
    """
    sector = model._ops["sector"]
    d = np.asarray(deviations, dtype=float).ravel()
    k = sector.disc(sector.stiffness)
    m = sector.disc(sector.mass)
    bm = model._ops["blade_matrix"]
    if model.mistuning == "mass":
        m = m + sector.disc(bm, (1.0 + d) ** -2 - 1.0)
    else:
        k = k + sector.disc(bm, (1.0 + d) ** 2 - 1.0)
    return scipy.sparse.csc_array(k), scipy.sparse.csc_array(m), sector


_sparse_disc = sparse_disc


def sparse_exact_response(model, deviations, engine_order: int, frequencies) -> np.ndarray:
    """Blade responses of the whole mistuned disc by sparse LU, no eigenvectors.

    ``x(w) = (K (1 + i eta) - w^2 M)^-1 f`` with the disc assembled sparse from the
    model's FE sector (one sparse LU per frequency).

    Parameters
    ----------
    model : CMMModel
    deviations : array_like, shape (N,)
    engine_order : int
    frequencies : array_like, shape (F,), rad/s

    Returns
    -------
    ndarray, shape (F, N * n_response), complex
    """
    k, m, sector = _sparse_disc(model, deviations)
    nb, n = model.n_blades, sector.n_dofs
    dofs = model._ops["dofs"]
    f = np.zeros(nb * n, dtype=complex)
    phase = np.exp(2j * np.pi * ((np.arange(nb) * int(engine_order)) % nb) / nb)
    for dof in dofs["force_dofs"]:
        f[np.arange(nb) * n + dof] += phase
    rows = (np.arange(nb)[:, None] * n + dofs["response_dofs"][None, :]).ravel()
    kd = k * (1.0 + 1j * model.loss_factor)
    out = []
    for w in np.atleast_1d(np.asarray(frequencies, dtype=float)):
        lu = scipy.sparse.linalg.splu(scipy.sparse.csc_array(kd - w**2 * m))
        out.append(lu.solve(f)[rows])
    return np.array(out)


def _golden_max(fn, lo, hi, n_iter=40):
    """Maximum of a unimodal ``fn`` on [lo, hi] by golden sections: (argmax, max)."""
    gr = (np.sqrt(5.0) - 1.0) / 2.0
    c1, c2 = hi - gr * (hi - lo), lo + gr * (hi - lo)
    f1, f2 = fn(c1), fn(c2)
    for _ in range(n_iter):
        if f1 > f2:
            hi, c2, f2 = c2, c1, f1
            c1 = hi - gr * (hi - lo)
            f1 = fn(c1)
        else:
            lo, c1, f1 = c1, c2, f2
            c2 = lo + gr * (hi - lo)
            f2 = fn(c2)
    return (c1, f1) if f1 > f2 else (c2, f2)


def _sparse_peak(model, deviations, engine_order, band, candidates=None, n_candidates=3):
    """Largest blade response amplitude in ``band`` by sparse LU, refined at the peaks.

    The mistuned natural frequencies in the band (shift-invert Lanczos on the sparse
    disc, one factorisation; or ``candidates``, rad/s) are the candidate peaks; the
    response is solved there, and the ``n_candidates`` largest are refined by golden
    sections within ``w (1 +- eta)`` (a half-power width on each side, twice).
    """
    lo, hi = band
    if candidates is None:
        k, m, _ = _sparse_disc(model, deviations)
        count = min(model.n_blades * (len(model.target) + 2), k.shape[0] - 2)
        sigma = (0.5 * (lo + hi)) ** 2
        lam = scipy.sparse.linalg.eigsh(k, count, m, sigma=sigma, return_eigenvectors=False)
        candidates = np.sqrt(lam[lam > 0])
    w = np.sort(np.asarray(candidates, dtype=float))
    w = w[(w >= lo) & (w <= hi)]
    eta = model.loss_factor

    def amp(x):
        return np.abs(sparse_exact_response(model, deviations, engine_order, [x])[0]).max()

    cand = np.concatenate([w, [lo, hi]])
    vals = np.array([amp(x) for x in cand])
    best = float(vals.max())
    for i in np.argsort(-vals)[:n_candidates]:
        x0 = cand[i]
        a, b = max(lo, x0 * (1 - eta)), min(hi, x0 * (1 + eta))
        best = max(best, _golden_max(amp, a, b, n_iter=30)[1])
    return best


def sparse_reference(
    model, deviations, engine_order: int, band=None, candidates=None, n_candidates: int = 3
) -> float:
    """Amplification factor of one pattern by the sparse exact reference.

    The whole mistuned disc by sparse LU (:func:`sparse_exact_response`) at the
    mistuned resonances in the band, refined at the peaks; normalised by the tuned
    disc's peak found the same way. Independent of the model's reduced basis: only its
    FE sector, blade matrix, DOFs and damping are used. For checks on big sectors where
    the dense exact model cannot go.

    Parameters
    ----------
    model : CMMModel
    deviations : array_like, shape (N,)
    engine_order : int
    band : (float, float), optional
        Excitation band, rad/s (default: the engine's band for this model).
    candidates : (array_like, array_like), optional
        Tuned and mistuned peak frequency candidates, rad/s, instead of a Lanczos solve
        of the whole disc (on very big discs; only where to look: the amplitudes and the
        refined peaks are the sparse solve's).
    n_candidates : int
        Candidate peaks refined.
    """
    d = np.asarray(deviations, dtype=float).ravel()
    if band is None:
        band = forced_response(model, d, int(engine_order)).band
    c0, c1 = (None, None) if candidates is None else candidates
    tuned = _sparse_peak(model, np.zeros_like(d), engine_order, band, c0, n_candidates)
    return _sparse_peak(model, d, engine_order, band, c1, n_candidates) / tuned
