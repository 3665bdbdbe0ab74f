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

from patopt.engine.response import forced_response

__all__ = ["CHECKS", "check_model", "dense_peaks"]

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
