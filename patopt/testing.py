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

import weakref

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
import threadpoolctl

from patopt.engine.response import forced_response
from patopt.models.mesh import MeshSectorModel, annular_sector_mesh

__all__ = [
    "CHECKS",
    "check_model",
    "dense_peaks",
    "disc_order",
    "plate_sector",
    "sparse_disc",
    "sparse_exact_response",
    "sparse_reference",
]

CHECKS = ("modal", "tuned", "rotation", "reversal", "aliasing", "batch", "dense")


def plate_sector(n_blades, n_radial, n_circ, *, bricks=False, cls=MeshSectorModel, **settings):
    """The solid steel plate sector of the FE tests and benchmarks: an annulus 0.03-0.3 m,
    6 mm thick, blade from r = 0.18 m (``annular_sector_mesh`` with grading 3), steel
    (200 GPa, 0.3, 7800 kg/m^3), clamped at the hub, forced at the tip, loss factor 0.003,
    stiffness mistuning of families 0 and 1.

    Parameters
    ----------
    n_blades : int
    n_radial, n_circ : int
        Elements of the blade radially and across (one through the thickness).
    bricks : bool
        20-node bricks instead of tetrahedra.
    cls : type
        :class:`~patopt.models.mesh.MeshSectorModel` or a subclass.
    **settings
        Replace or add model settings (e.g. ``families``, ``shape_loads``).
    """
    mesh = annular_sector_mesh(
        0.03, 0.3, 0.006, n_blades, n_radial, n_circ, 1, grading=3.0, blade_radius=0.18,
        bricks=bricks,
    )  # fmt: skip
    base = dict(
        young_modulus=200e9, poisson_ratio=0.3, density=7800.0, low_group="low",
        high_group="high", clamped_group="hub", blade_group="blade",
        force_point=[0.3, 0.0, 0.006], loss_factor=0.003, mistuning="stiffness",
        families=[0, 1],
    )  # fmt: skip
    return cls(mesh=mesh, n_blades=n_blades, **{**base, **settings})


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
#: Column ordering of the sparse LU factorisations (SuperLU ``permc_spec``). On the whole
#: disc of the grillage sector (26 x 5,009 DOFs, ``K - sigma M``) COLAMD factors in 1.5 s
#: with 15x fill where MMD_AT_PLUS_A had not finished after 3 minutes; on the single-beam
#: sector both take 0.3 s (fill 1.7), NATURAL 0.45 s (fill 4.6).
PERMC = "COLAMD"
#: The window of disc modes must reach this many times farther from the shift than the
#: band's farthest point (the series of the modes outside then converges as
#: ``WINDOW_RATIO^-k``).
WINDOW_RATIO = 2.0
#: Relative size of the last series term kept (the modes outside the window).
SERIES_TOL = 1e-15
#: Largest number of series terms (more means a mode inside the window was missed).
MAX_TERMS = 200
#: Largest relative difference allowed between the reference's closed form and a fresh
#: sparse LU solve of the whole disc at its peak (``confirm``). The two agree to 1e-11 on
#: well-conditioned sectors; 3e-6 on the beam blade of 300 elements (its tuned
#: frequencies differ by 1e-7 between solvers); on the 2,500-element beam (0.08 mm
#: elements) the sparse LU's own answer at a resonance is wrong by 80 % (against
#: long-double refinement), which this catches instead of returning a wrong AF.
CONFIRM_TOL = 1e-4


#: SuperLU options of a disc factorisation in :func:`disc_order`'s order: that order kept
#: (``NATURAL``, symmetric mode, diagonal pivots). Measured on the grillage discs (26
#: sectors, ``K - sigma M`` equilibrated, one core): at 52,156 DOFs 1.63 M factor entries
#: and 3.9 ms per solve against COLAMD's 2.39 M and 6.4 ms; at 520,156 DOFs 31.9 M
#: entries, 2.0 s CPU to factor and 81 ms per solve (COLAMD per sector interior instead
#: of minimum degree: 57.7 M, 136 ms; minimum degree with partial pivoting: 398 M).
_SYMMETRIC = dict(diag_pivot_thresh=0.0, options={"SymmetricMode": True})
DISC_LU = dict(permc_spec="NATURAL", **_SYMMETRIC)
#: Largest backward error ``|A x - b| / (|A| |x| + |b|)`` (infinity norms) of a probe
#: solve with a :data:`DISC_LU` factor (no pivoting); beyond it the disc is factored
#: again with :data:`PERMC` and partial pivoting.
LU_BACKWARD_ERROR = 1e-10
#: BLAS threads inside the reference (SuperLU, ARPACK and the dense products). Measured
#: on the 2,006-DOF grillage (a 52,156-DOF disc), one pattern at load 4: 31.1 s wall
#: (23.9 s CPU) with OpenBLAS's default two threads, 7.1 s (4.7 s CPU) with one (ARPACK's
#: many small BLAS calls lose to the threads' overhead).
BLAS_THREADS = 1


def disc_order(sector) -> np.ndarray:
    """A fill-reducing order of the whole disc's DOFs, sector by sector (a nested
    dissection along the ring): every sector's interior (its kept DOFs but the low
    face) in one minimum-degree order of a sector interior, then every low face (the
    separators between neighbouring sectors). Only the sector's sparsity pattern is
    used, so one order serves the tuned and every mistuned disc.

    Parameters
    ----------
    sector : SparseSector

    Returns
    -------
    ndarray of int, shape (N n,)
        Disc DOF indices (``j n + i``), new position -> old index.
    """
    n, nb = sector.n_dofs, sector.n_blades
    low = np.asarray(sector._cache["pos"], dtype=np.int64)
    inner = np.setdiff1d(np.arange(n), low)
    # a sector's interior couples to its own low face and the next sector's (its high
    # face) only: its block of the disc is the sector's own block at those DOFs
    full = sector._cache["keep"][inner]
    pattern = abs(scipy.sparse.csr_array(sector.stiffness)) + abs(
        scipy.sparse.csr_array(sector.mass)
    )
    block = scipy.sparse.csc_array(pattern[full][:, full])
    # a diagonally dominant matrix of the same pattern: the ordering's by-product
    # factorisation never meets a zero pivot
    dominant = block + scipy.sparse.diags_array(np.asarray(abs(block).sum(axis=1)).ravel() + 1.0)
    lu = scipy.sparse.linalg.splu(
        scipy.sparse.csc_array(dominant), permc_spec="MMD_AT_PLUS_A", **_SYMMETRIC
    )
    first = inner[np.argsort(lu.perm_c)]  # SuperLU's perm_c: old index -> new position
    starts = np.arange(nb, dtype=np.int64)[:, None] * n
    return np.concatenate([(starts + first[None, :]).ravel(), (starts + low[None, :]).ravel()])


class _LU:
    """Sparse LU of a whole-disc matrix ``a`` (n, n), in ``order`` (:func:`disc_order`,
    :data:`DISC_LU`) when given and its probe solve is accurate, else SuperLU's COLAMD
    with partial pivoting (:data:`PERMC`). ``solve`` takes (n,) or (n, k)."""

    def __init__(self, a, order=None):
        with _threads():
            self._factor(scipy.sparse.csc_array(a), order)

    def _factor(self, a, order) -> None:
        self.order = None
        if order is not None:
            ap = scipy.sparse.csc_array(a[order][:, order])
            try:
                lu = scipy.sparse.linalg.splu(ap, **DISC_LU)
            except RuntimeError:  # an exactly zero pivot on the diagonal
                lu = None
            if lu is not None and _backward_error(ap, lu) <= LU_BACKWARD_ERROR:
                self.lu, self.order = lu, np.asarray(order)
                return
        self.lu = scipy.sparse.linalg.splu(a, permc_spec=PERMC)

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self.order is None:
            return self.lu.solve(np.ascontiguousarray(b))
        y = self.lu.solve(np.ascontiguousarray(b[self.order]))
        x = np.empty_like(y)
        x[self.order] = y
        return x


def _backward_error(a, lu) -> float:
    """Backward error of ``lu`` on a seeded random probe (the infinity norms)."""
    b = np.random.default_rng(np.random.SeedSequence(22)).standard_normal(a.shape[0])
    x = lu.solve(b.astype(a.dtype))
    norm_a = float(scipy.sparse.linalg.norm(a, np.inf))
    err = np.linalg.norm(a @ x - b, np.inf) / (
        norm_a * np.linalg.norm(x, np.inf) + np.linalg.norm(b, np.inf)
    )
    return float(err) if np.isfinite(err) else np.inf


def _lu(a, order=None):
    return _LU(a, order)


def _equilibration(k) -> np.ndarray:
    """Symmetric diagonal scaling ``D = diag(K)^-1/2`` (n,): the same physics with every
    DOF at unit stiffness, so deflections and rotations (m and rad) no longer differ by
    the element length to some power. On the beam example refined to 600 elements it
    takes the sparse LU's error at a resonance from 4e-5 to 7e-7 (against a solution
    refined with long-double residuals)."""
    diag = np.asarray(k.diagonal(), dtype=float)
    if np.any(diag <= 0):
        return np.ones_like(diag)
    return 1.0 / np.sqrt(diag)


def _scaled(a, scale: np.ndarray):
    d = scipy.sparse.diags_array(scale)
    return scipy.sparse.csc_array(d @ a @ d)


def sparse_disc(model, deviations):
    """The whole mistuned disc of a :class:`~patopt.models.cmm.CMMModel`, sparse.

    Parameters
    ----------
    model : CMMModel
    deviations : array_like, shape (N,) or (N, m)
        Blade frequency deviations; ``(N, m)``: one per cantilevered blade mode (mode
        k of blade j shifts by ``1 + d[j, k]``, the modes above the m-th with the last,
        see :class:`~patopt.models.cmm.CMMModel` ``deviation_modes``).

    Returns
    -------
    stiffness, mass : scipy.sparse.csc_array, shape (N n, N n)
    sector : SparseSector
    """
    sector = model._ops["sector"]
    d = np.asarray(deviations, dtype=float)
    d = d.reshape(model.n_blades, -1) if d.ndim == 2 else d.reshape(-1, 1)
    k = sector.disc(sector.stiffness)
    m = sector.disc(sector.mass)
    bm = model._ops["blade_matrix"]
    v = (1.0 + d) ** -2 - 1.0 if model.mistuning == "mass" else (1.0 + d) ** 2 - 1.0
    change = sector.disc(bm, v[:, -1])
    if d.shape[1] > 1:
        change = change + _blade_mode_change(model, sector, v)
    if model.mistuning == "mass":
        m = m + change
    else:
        k = k + change
    return scipy.sparse.csc_array(k), scipy.sparse.csc_array(m), sector


def _blade_mode_change(model, sector, v):
    """The per-blade-mode part of the mistuning, ``sum_j sum_{k<m} (v_jk - v_jm) p_k
    p_k^T`` on blade j (``p_k = Mbb psi_k``, times ``sqrt(lambda_k)`` for stiffness),
    with the cantilevered blade's modes from a dense ``eigh`` (blades up to 3,000 DOFs;
    the outer products are dense per blade)."""
    blade = np.asarray(model._ops["dofs"]["blade_full"])
    if len(blade) > 3000:
        raise ValueError("per-blade-mode deviations: the reference takes blades <= 3,000 DOFs")
    kbb = sector.stiffness[blade][:, blade].toarray()
    mbb = sector.mass[blade][:, blade].toarray()
    lam, psi = scipy.linalg.eigh(kbb, mbb, subset_by_index=[0, v.shape[1] - 2])
    p = mbb @ psi
    if model.mistuning == "stiffness":
        p = p * np.sqrt(lam)[None, :]
    kept = sector.kept("blade_dofs", blade)
    n, nb = sector.n_dofs, model.n_blades
    rows, cols, vals = [], [], []
    for j in range(nb):
        idx = j * n + kept
        for i in range(p.shape[1]):
            c = v[j, i] - v[j, -1]
            rows.append(np.repeat(idx, len(idx)))
            cols.append(np.tile(idx, len(idx)))
            vals.append(c * np.outer(p[:, i], p[:, i]).ravel())
    return scipy.sparse.csr_array(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nb * n, nb * n)
    )


_sparse_disc = sparse_disc


def _disc_force(model, sector, engine_order: int):
    """The engine-order force on the whole disc (N n,) and the response rows (N r,)."""
    nb, n = model.n_blades, sector.n_dofs
    dofs = model._ops["dofs"]
    f = np.zeros(nb * n, dtype=complex)
    phase = np.exp(2j * np.pi * ((np.arange(nb) * int(engine_order)) % nb) / nb)
    for dof in dofs["force_dofs"]:
        f[np.arange(nb) * n + dof] += phase
    rows = (np.arange(nb)[:, None] * n + dofs["response_dofs"][None, :]).ravel()
    return f, rows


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
    f, rows = _disc_force(model, sector, engine_order)
    scale = _equilibration(k)
    kd = _scaled(k, scale) * (1.0 + 1j * model.loss_factor)
    m = _scaled(m, scale)
    order = _order(model)
    out = []
    with _threads():
        for w in np.atleast_1d(np.asarray(frequencies, dtype=float)):
            out.append((scale * _lu(kd - w**2 * m, order).solve(scale * f))[rows])
    return np.array(out)


def _threads():
    return threadpoolctl.threadpool_limits(BLAS_THREADS, user_api="blas")


def _order(model) -> np.ndarray:
    """:func:`disc_order` of the model's sector (cached per model)."""
    cache = _cache(model)
    if "order" not in cache:
        cache["order"] = disc_order(model._ops["sector"])
    return cache["order"]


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


def _golden_peak(model, deviations, engine_order, band, candidates=None, n_candidates=3):
    """The former reference (``method="golden"``): largest blade amplitude in ``band``
    by a fresh sparse LU per frequency, golden sections around the candidate peaks.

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


def _reach(band, sigma: float, eta: float) -> float:
    """Largest ``|z - sigma|`` over the band, ``z = w^2 / (1 + i eta)`` (at an edge)."""
    z = np.asarray(band, dtype=float) ** 2 / (1.0 + 1j * eta)
    return float(np.abs(z - sigma).max())


class _DiscWindow:
    """The modes of a whole disc (real symmetric sparse ``K``, ``M``) around a band, and
    the modes outside as a power series, from one sparse LU of ``K - sigma M``.

    With structural damping the undamped modes diagonalise the damped disc exactly:
    ``(K (1 + i eta) - w^2 M)^-1 = sum_r phi_r phi_r^T / (lam_r (1 + i eta) - w^2)``. The
    modes nearest ``sigma`` (the middle of the band in ``w^2``) come from shift-invert
    Lanczos with that LU; the others, ``(1 + i eta)^-1 (K - z M)^-1`` on their
    M-orthogonal complement with ``z = w^2 / (1 + i eta)``, are
    ``sum_k (z - sigma)^k [(K - sigma M)^-1 M]^k (K - sigma M)^-1``, which converges in
    the band because every mode outside the window lies at least ``WINDOW_RATIO`` times
    farther from ``sigma`` than any ``z`` of the band. Nothing is truncated: the series
    runs to ``SERIES_TOL``.
    """

    def __init__(self, k, m, band, count: int, eta: float, start=None, order=None):
        lo, hi = (float(v) for v in band)
        self.scale = _equilibration(k)
        k, m = _scaled(k, self.scale), _scaled(m, self.scale)
        self.k, self.m, self.eta = k, m, float(eta)
        self.sigma = 0.5 * (lo**2 + hi**2)
        self.reach = _reach((lo, hi), self.sigma, self.eta)
        self.order = order
        self.lu = _lu(k - self.sigma * m, order)
        n = k.shape[0]
        op = scipy.sparse.linalg.LinearOperator((n, n), matvec=self.lu.solve, dtype=float)
        count = min(int(count), n - 2)
        if start is None:  # Lanczos's start: seeded (ARPACK's own is not)
            start = np.random.default_rng(np.random.SeedSequence(n)).standard_normal(n)
        v0 = np.asarray(start, dtype=float) / self.scale
        while True:
            ncv = min(n - 1, max(2 * count + 1, 20))
            lam, phi = scipy.sparse.linalg.eigsh(
                k, count, m, sigma=self.sigma, OPinv=op, which="LM", ncv=ncv, v0=v0
            )
            self.radius = float(np.abs(lam - self.sigma).max())
            if self.reach * WINDOW_RATIO <= self.radius or count >= n - 2:
                break
            count = min(int(1.5 * count) + 1, n - 2)
        # Rayleigh-Ritz in the Lanczos vectors: exactly M-orthonormal
        kk, mm = phi.T @ (k @ phi), phi.T @ (m @ phi)
        self.lam, q = scipy.linalg.eigh((kk + kk.T) / 2, (mm + mm.T) / 2)
        self.phi = phi @ q

    def start(self) -> np.ndarray:
        """A Lanczos start for a nearby disc (the mistuned one): the sum of this
        window's modes, physical coordinates (n,). Measured on the 1,009-DOF grillage
        disc: 6.0 s CPU for the mistuned window instead of 10.4 s from a random start."""
        return self.scale * self.phi.sum(axis=1)

    def solve(self, f: np.ndarray, w: float) -> np.ndarray:
        """``(K (1 + i eta) - w^2 M)^-1 f`` by a fresh sparse LU (the confirmation)."""
        lu = _lu(self.k * (1.0 + 1j * self.eta) - w**2 * self.m, self.order)
        return self.scale * lu.solve(self.scale * f)

    def project(self, u: np.ndarray) -> np.ndarray:
        """``u`` without its window-mode part, ``(I - Phi Phi^T M) u``."""
        return u - self.phi @ (self.phi.T @ (self.m @ u))

    def response(self, f: np.ndarray, rows: np.ndarray):
        """The closed form of ``x(w)[rows]`` for the force ``f`` (complex, (n,)).

        Returns a function of ``w`` (F,) giving the complex responses, shape (F, R).
        """
        f = self.scale * f
        c = self.phi.T @ f  # modal forces (k,)
        phi_rows = self.scale[rows, None] * self.phi[rows] * c[None, :]
        g = f - self.m @ (self.phi @ c)
        u = self.project(self.lu.solve(np.column_stack([g.real, g.imag])))
        terms, norms = [], []
        for i in range(MAX_TERMS):
            terms.append(self.scale[rows] * (u[rows, 0] + 1j * u[rows, 1]) * self.reach**i)
            norms.append(np.sqrt(max(float(np.sum(u * (self.m @ u))), 0.0)) * self.reach**i)
            if norms[-1] <= SERIES_TOL * max(norms[0], 1e-300):
                break
            if i >= 4 and norms[-1] > 0.9 * norms[-2]:
                raise RuntimeError(
                    "sparse reference: the series of the modes outside the window does not "
                    f"converge (term {i}: ratio {norms[-1] / norms[-2]:.2f}); a disc mode "
                    "inside the window was missed by the Lanczos solve"
                )
            u = self.project(self.lu.solve(self.m @ u))
        else:
            raise RuntimeError(f"sparse reference: no convergence in {MAX_TERMS} terms")
        terms = np.array(terms)  # (T, R), scaled by reach^i
        poles = self.lam * (1.0 + 1j * self.eta)
        self.n_terms = len(terms)

        def x(w):
            w2 = np.asarray(w, dtype=float) ** 2
            modal = (1.0 / (poles[None, :] - w2[:, None])) @ phi_rows.T
            t = (w2 / (1.0 + 1j * self.eta) - self.sigma) / self.reach
            powers = t[:, None] ** np.arange(len(terms))[None, :]
            return modal + (powers @ terms) / (1.0 + 1j * self.eta)

        return x


def _blade_peaks(x, band, centres, eta, n_refine: int = 60):
    """Every response row's peak of ``|x(w)|`` over ``band``: (peaks (R,), at (R,)).

    Sampled around every natural frequency in the band (quarter half-power widths over
    six half-widths on each side) and on a uniform grid, then each row's three highest
    local maxima refined by golden sections (vectorised over the brackets).
    """
    lo, hi = band
    c = centres[(centres > lo) & (centres < hi)]
    near = (c[:, None] * (1.0 + 0.5 * eta * np.linspace(-6.0, 6.0, 49))[None, :]).ravel()
    w = np.unique(np.clip(np.concatenate([near, np.linspace(lo, hi, 2001)]), lo, hi))
    amp = np.abs(x(w))  # (P, R)
    peaks, at = amp.max(axis=0), w[amp.argmax(axis=0)]
    inner = (amp[1:-1] >= amp[:-2]) & (amp[1:-1] >= amp[2:])
    rows, lefts = [], []
    for r in range(amp.shape[1]):
        idx = np.flatnonzero(inner[:, r]) + 1
        for i in idx[np.argsort(-amp[idx, r])[:3]]:
            rows.append(r)
            lefts.append(i)
    if not rows:
        return peaks, at
    rows, lefts = np.array(rows), np.array(lefts)
    a, b = w[lefts - 1], w[lefts + 1]
    gr = (np.sqrt(5.0) - 1.0) / 2.0
    pick = np.arange(len(rows))

    def val(p):
        return np.abs(x(p))[pick, rows]

    c1, c2 = b - gr * (b - a), a + gr * (b - a)
    f1, f2 = val(c1), val(c2)
    for _ in range(n_refine):
        left = f1 > f2
        b = np.where(left, c2, b)
        a = np.where(left, a, c1)
        c2n = np.where(left, c1, a + gr * (b - a))
        c1n = np.where(left, b - gr * (b - a), c2)
        f2n = np.where(left, f1, np.nan)
        f1n = np.where(left, np.nan, f2)
        new = np.where(left, c1n, c2n)
        fv = val(new)
        c1, c2 = c1n, c2n
        f1 = np.where(left, fv, f1n)
        f2 = np.where(left, f2n, fv)
    best_w = np.where(f1 > f2, c1, c2)
    best = np.maximum(f1, f2)
    for r, wv, v in zip(rows, best_w, best, strict=True):
        if v > peaks[r]:
            peaks[r], at[r] = v, wv
    return peaks, at


def _cache(model) -> dict:
    return _CACHE.setdefault(model, {})


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _tuned_band(model, d, engine_order: int):
    band = forced_response(model, np.zeros(model.n_blades), int(engine_order)).band
    return tuple(float(v) for v in np.asarray(band, dtype=float).reshape(-1)[:2])


def _disc_peaks(model, deviations, engine_order: int, band, count: int, confirm: bool) -> dict:
    """Blade peaks of the whole disc by :class:`_DiscWindow` (cached per model: the
    tuned disc per band, the last mistuned pattern)."""
    d = np.asarray(deviations, dtype=float)
    key = ("window", d.tobytes(), tuple(band))
    cache = _cache(model)
    if key not in cache:
        for old in [k for k in cache if k[0] == "window" and k[1].strip(b"\0")]:
            del cache[old]  # keep the tuned windows, one mistuned one
        k, m, _ = _sparse_disc(model, d)
        tuned = [w for kk, w in cache.items() if kk[0] == "window" and not kk[1].strip(b"\0")]
        start = tuned[0].start() if tuned else None
        cache[key] = _DiscWindow(k, m, band, count, model.loss_factor, start, _order(model))
    win = cache[key]
    f, rows = _disc_force(model, model._ops["sector"], engine_order)
    x = win.response(f, rows)
    peaks, at = _blade_peaks(x, band, np.sqrt(np.abs(win.lam)), model.loss_factor)
    out = dict(peaks=peaks, frequencies=at, n_modes=win.lam.size, n_terms=win.n_terms)
    if confirm:
        r = int(np.argmax(peaks))
        exact = abs(win.solve(f, at[r])[rows[r]])
        out["confirm_error"] = abs(peaks[r] / exact - 1.0)
        if out["confirm_error"] > CONFIRM_TOL:
            raise AssertionError(
                f"sparse reference: the closed form {peaks[r]!r} differs from a sparse LU "
                f"solve {exact!r} at {at[r]:g} rad/s by {out['confirm_error']:.1e} (more "
                f"than {CONFIRM_TOL:g}): the disc is too ill-conditioned for a double-"
                "precision reference (a much finer mesh than the physics needs?)"
            )
    return out


def sparse_reference(
    model,
    deviations,
    engine_order: int,
    band=None,
    candidates=None,
    n_candidates: int = 3,
    *,
    method: str = "modes",
    confirm: bool = True,
    details: bool = False,
):
    """Amplification factor of one pattern by the sparse exact reference.

    The whole mistuned disc, assembled sparse from the model's FE sector, blade matrix,
    DOFs and damping only (independent of the model's reduced basis), for checks on big
    sectors where the dense exact model cannot go. ``method="modes"`` (default): one
    sparse LU of ``K - sigma M`` per disc, the disc modes around the band by
    shift-invert Lanczos with it and the modes outside as a convergent power series with
    the same LU (:class:`_DiscWindow`: exact, nothing truncated); every blade's peak of
    that closed form found by sampling and golden sections, and the highest one
    confirmed by a fresh sparse LU solve of ``K (1 + i eta) - w^2 M`` at its frequency
    (``AssertionError`` beyond ``CONFIRM_TOL``). ``method="golden"``: the former
    reference, a sparse LU per frequency and golden sections (minutes on big discs).
    The mistuned peak is normalised by the tuned disc's, found the same way (cached per
    model and band).

    Parameters
    ----------
    model : CMMModel
    deviations : array_like, shape (N,)
    engine_order : int
    band : (float, float), optional
        Excitation band, rad/s (default: the engine's band for this model).
    candidates : (array_like, array_like), optional
        ``method="golden"`` only: tuned and mistuned peak frequency candidates, rad/s.
    n_candidates : int
        ``method="golden"`` only: candidate peaks refined.
    method : {"modes", "golden"}
    confirm : bool
        ``method="modes"``: check the mistuned and tuned peaks by a sparse LU solve.
    details : bool
        Return a dict instead of the AF: ``amplification``, ``blade_peaks`` (N r,
        divided by the tuned peak), ``peak_frequencies`` (N r, rad/s), ``tuned_peak``,
        ``n_modes`` and ``n_terms`` (window modes and series terms of the mistuned disc),
        ``confirm_error`` (largest relative difference of the confirmations).
    """
    d = np.asarray(deviations, dtype=float)
    d = d.reshape(model.n_blades, -1) if d.ndim == 2 else d.ravel()
    given = band is not None
    if band is None:
        band = forced_response(model, d, int(engine_order)).band
    band = tuple(float(v) for v in np.asarray(band, dtype=float).reshape(-1)[:2])
    if method == "golden":
        c0, c1 = (None, None) if candidates is None else candidates
        tuned = _golden_peak(model, np.zeros(model.n_blades), engine_order, band, c0, n_candidates)
        af = _golden_peak(model, d, engine_order, band, c1, n_candidates) / tuned
        return dict(amplification=af, tuned_peak=tuned) if details else af
    if method != "modes":
        raise ValueError(f'method must be "modes" or "golden", got {method!r}')
    # the window: the targeted families' modes and a few more (grown until it reaches
    # WINDOW_RATIO times past the band); the tuned disc in its own default band (as the
    # engine's tuned reference) unless a band is given, cached per model
    count = model.n_blades * len(model.target) + max(4, model.n_blades // 4)
    t_band = band if given else _tuned_band(model, d, engine_order)
    with _threads():
        tuned = _disc_peaks(model, np.zeros(model.n_blades), engine_order, t_band, count, confirm)
        mist = _disc_peaks(model, d, engine_order, band, count, confirm)
    t_peak = float(tuned["peaks"].max())
    af = float(mist["peaks"].max()) / t_peak
    if not details:
        return af
    return dict(
        amplification=af,
        blade_peaks=mist["peaks"] / t_peak,
        peak_frequencies=mist["frequencies"],
        tuned_peak=t_peak,
        n_modes=mist["n_modes"],
        n_terms=mist["n_terms"],
        confirm_error=max(tuned.get("confirm_error", 0.0), mist.get("confirm_error", 0.0)),
    )
