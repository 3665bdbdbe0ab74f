"""Exact, batched mistuned forced response and amplification factors.

The method, for each pattern of a batch:

1. the model's :class:`~patopt.engine.modal.ModalSystem` (one eigen-decomposition shared by all
   engine orders): poles ``p_m`` in a frequency variable ``z`` (``w^2`` for
   non-rotating models, whose poles are ``lambda_m (1 + i eta)`` with the undamped
   modes; ``w`` for rotating ones), so the response of blade ``r`` is exactly the pole
   sum::

       x_r(z) = sum_m  C[r, m] / (p_m - z),   C[r, m] = right_m[r] * (left_m . f)

2. ``|x_r|^2`` is sampled, in single precision by one batched complex matrix product, at
   five points around every natural frequency of the band (``SAMPLE_OFFSETS``
   half-power widths), at the geometric midpoints between them and at the band edges;
3. every sampled local maximum within ``SEED_MARGIN`` of its row's best seeds a
   safeguarded Newton iteration (in double precision) on ``1/|x|^2``, which is exactly
   quadratic near an isolated resonance, with the analytic derivatives of the modal sum
   (a compiled numba kernel, parallel over rows). A row's peak is the best point found.

No Python loop runs over frequency points or patterns (only over fixed-size chunks of
the batch, to bound memory). ``tests/test_conformance.py`` checks the peaks against a
dense direct solve on a fine grid with local refinement (worst relative error 5e-10) and
against a 30,000-point grid of the modal sum (two resonances within a half-power width
once fooled a sparser seed strategy).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from patopt.engine import kernels
from patopt.engine.checks import as_deviations, as_engine_orders
from patopt.engine.modal import ModalSystem

__all__ = [
    "ForcedResponse",
    "amplification",
    "forced_response",
    "frequency_response",
    "modal_peaks",
]

#: Default band half-padding, in units of the half-power bandwidth ``eta * w``.
BAND_PADDING = 5.0
#: Sample offsets around every natural frequency, in half-power widths (eta * w^2).
SAMPLE_OFFSETS = np.array([-0.5, -0.25, 0.0, 0.25, 0.5])
#: Every sampled local maximum whose |x|^2 is within this fraction of the blade's best
#: sample seeds a Newton refinement.
SEED_MARGIN = 0.3
#: Newton iterations at most; convergence usually takes 3-4.
MAX_NEWTON = 30
#: Newton stops when no seed moves more than this times the half-power width.
NEWTON_TOL = 1e-2
#: :func:`amplification` needs only the largest peak of each pattern and engine order:
#: a row (a blade's response DOF) whose best sample is below this fraction of the best
#: sample of any row of the same pattern and EO is not refined. Newton raises a row's
#: ``|x|^2`` above its best sample by a few per cent (samples every quarter half-power
#: width around every pole); the per-row seeds already assume less than 1 / (1 - 0.3).
#: On 22,000 patterns (62,000 pattern-EO values; the fan, lumped discs of 33 and 40
#: blades, a 3-DOF cyclic sector, a family model; deviations +-0.5 to +-5 %) the AF was
#: bit-identical to :func:`forced_response`'s, with a third (fan) to a fifth (92-blade
#: lumped disc) of the rows refined (``tests/test_engine_amplification.py`` checks a
#: subset).
ROW_MARGIN = 0.5
#: Patterns per chunk at most: bounds the memory of the modal-sum arrays (about 50 MB for
#: a 26-blade lumped disc and 3 EOs); larger chunks amortise fixed costs.
CHUNK = 512
#: Bytes of the two single-precision sampling arrays of one chunk at most (estimated
#: by :func:`_chunk_size`): they grow as N^2 per pattern (2.4 MB at 92 blades, 5.6 MB at
#: 140, 3 EOs), and 512 patterns of them (1.2-2.9 GB, allocated afresh above
#: ``SCRATCH_KEEP_BYTES``) cost 1.2-1.6x the CPU per pattern of these bounded chunks at
#: 92 and 140 blades, and 3.2 GB instead of 0.32 GB at 140 (benchmarks/bench_engine.py
#: --chunks; docs/theory/engine.md). The chunking changes no value (each pattern is
#: computed alone; tests/test_engine_exactness.py).
CHUNK_BYTES = 100 * 10**6


@dataclass(frozen=True)
class ForcedResponse:
    """Peak forced response of a batch of mistuned patterns.

    Shapes are given for a batch input of shape (B, N) and a list of n_eo engine orders;
    for a single (N,) pattern the leading batch axis is dropped and for a single int
    engine order the EO axis is dropped.

    Attributes
    ----------
    amplification : ndarray, shape (B, n_eo)
        Amplification factor: max over blades and band of the mistuned amplitude divided
        by the tuned peak (max over blades and band of the tuned disc, same EO).
    blade_peaks : ndarray, shape (B, N, n_eo)
        Each blade's peak amplitude over the band, divided by the same tuned peak.
    peak_frequency : ndarray, shape (B, n_eo)
        Frequency of the largest blade peak (model frequency unit).
    blade_peak_frequency : ndarray, shape (B, N, n_eo)
        Frequency of each blade's peak.
    tuned_peak : ndarray, shape (n_eo,)
        Tuned peak amplitude (force amplitude 1), the normalisation.
    tuned_peak_frequency : ndarray, shape (n_eo,)
    band : ndarray, shape (B, 2)
        The band searched for each pattern, [low, high] (model frequency unit).
    engine_orders : ndarray of int, shape (n_eo,)
    """

    amplification: np.ndarray
    blade_peaks: np.ndarray
    peak_frequency: np.ndarray
    blade_peak_frequency: np.ndarray
    tuned_peak: np.ndarray
    tuned_peak_frequency: np.ndarray
    band: np.ndarray
    engine_orders: np.ndarray


def _check_band(model, band) -> tuple[float, float] | None:
    if band is None:
        model._check_band_overlap()
        return None
    try:
        lo, hi = (float(v) for v in band)
    except (TypeError, ValueError):
        raise ValueError(f"band must be two numbers [low, high], got {band!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or hi <= lo:
        raise ValueError(f"band must satisfy 0 < low < high, got {band!r}")
    tuned = model.tuned_family_frequencies()
    if not np.any((tuned >= lo) & (tuned <= hi)):
        raise ValueError(
            f"band [{lo:g}, {hi:g}] contains no tuned resonance of the targeted family "
            f"(its frequencies span {tuned.min():g} to {tuned.max():g})"
        )
    return lo, hi


def _band_and_seeds(ms: ModalSystem, band):
    """Per-pattern band in z and the sample points, shape (B, P).

    The default band spans the targeted poles' real parts, padded by ``BAND_PADDING``
    relative half-widths but never past halfway (geometrically) to the neighbouring
    poles; an explicit band samples around every pole with a positive real part.
    """
    eta = ms.loss_factor
    rel = ms.relative_width
    re = ms.poles.real
    n_b, m = re.shape
    if band is None:
        fam = ms.band_modes
        start, stop, _ = fam.indices(m)
        lam_f = re[:, fam]
        pad = (1.0 + BAND_PADDING * eta) ** ms.width_exponent
        s_lo = lam_f[:, 0] / pad
        s_hi = lam_f[:, -1] * pad
        if start > 0:
            below = re[:, start - 1]
            mid = np.sqrt(np.abs(below * lam_f[:, 0]))
            s_lo = np.where(below > 0, np.maximum(s_lo, mid), s_lo)
        if stop < m:
            s_hi = np.minimum(s_hi, np.sqrt(re[:, stop] * lam_f[:, -1]))
    else:
        first = int((re <= 0).sum(axis=1).max())
        lam_f = re[:, first:]
        s_lo = np.full(n_b, float(ms.to_variable(band[0])))
        s_hi = np.full(n_b, float(ms.to_variable(band[1])))
    near = lam_f[:, :, None] * (1.0 + rel * SAMPLE_OFFSETS)[None, None, :]
    mid = np.sqrt(lam_f[:, 1:] * lam_f[:, :-1])
    pts = np.concatenate([near.reshape(n_b, -1), mid, s_lo[:, None], s_hi[:, None]], axis=1)
    pts = np.sort(np.clip(pts, s_lo[:, None], s_hi[:, None]), axis=1)
    return s_lo, s_hi, pts


def _modal_system(model, d, engine_orders) -> ModalSystem:
    """The model's modal system, the batch split over two threads (see below)."""
    if len(d) < 16:
        return model.modal_system(d, engine_orders)
    half = len(d) // 2
    first = _pool().submit(model.modal_system, d[:half], engine_orders)
    second = model.modal_system(d[half:], engine_orders)
    return ModalSystem.concatenate([first.result(), second])


def _pool():
    if "pool" not in _RUNTIME:
        _RUNTIME["pool"] = ThreadPoolExecutor(1, thread_name_prefix="patopt-eig")
    return _RUNTIME["pool"]


def _sampled_response(ms: ModalSystem, pts, band):
    """The response at the sample points, complex64, shape (B, R*E, P).

    Only the modes the samples surround enter (the targeted family for the default
    band, every positive pole for an explicit one): the others add a smooth background
    of relative size about ``eta * lambda / spacing``, which cannot move a seed out of
    its peak's basin, and the Newton refinement sums every mode in double precision.
    For real modes this is a real x complex product: half the work of a complex one.
    """
    n_b, r_n, m = ms.response.shape
    n_e = ms.modal_force.shape[2]
    if band is None:
        first, stop, _ = ms.band_modes.indices(m)
    else:
        first, stop = int((ms.poles.real <= 0).sum(axis=1).max()), m
    g = _buffer("resolvent", (n_b, stop - first, n_e * pts.shape[1]), np.complex64)
    kernels.weighted_resolvent(ms.poles, ms.modal_force, pts, first, stop - first, g)
    resp = ms.response[:, :, first:stop]
    if np.isrealobj(resp):
        a, b = resp.astype(np.float32), g.view(np.float32)
    else:
        a, b = resp.astype(np.complex64), g
    out = _buffer("sampled", a.shape[:2] + b.shape[2:], np.result_type(a, b))
    x = _matmul_two_threads(a, b, out)
    if np.isrealobj(resp):
        x = x.view(np.complex64)
    return x.reshape(n_b, r_n * n_e, pts.shape[1])


def _buffer(name, shape, dtype):
    """A scratch array of this shape, reused across chunks (this thread only).

    The sampling arrays are tens of MB per chunk; allocating them afresh for every
    chunk costs page faults (11-21 % of the engine time on a 26-blade disc). The
    contents are garbage; each chunk overwrites them before use. Arrays above
    ``SCRATCH_KEEP_BYTES`` are not kept, so a long-lived process (a service worker)
    holds at most that much per thread and name after a large job.
    """
    size = int(np.prod(shape))
    if size * np.dtype(dtype).itemsize > SCRATCH_KEEP_BYTES:
        return np.empty(shape, dtype)  # too large to keep between calls
    cache = _SCRATCH.__dict__.setdefault("arrays", {})
    have = cache.get(name)
    if have is None or have.dtype != dtype or have.size < size:
        have = cache[name] = np.empty(size, dtype)
    return have[:size].reshape(shape)


def _matmul_two_threads(a, b, out=None):
    """``a @ b`` for stacks, the two halves of the stack in two threads (BLAS releases the
    GIL and runs single-threaded here, so this uses both cores)."""
    if out is None:
        out = np.empty(a.shape[:2] + b.shape[2:], np.result_type(a, b))
    if len(a) < 16:
        return np.matmul(a, b, out)
    half = len(a) // 2
    first = _pool().submit(np.matmul, a[:half], b[:half], out[:half])
    np.matmul(a[half:], b[half:], out[half:])
    first.result()
    return out


def _peaks_chunk(model, d, engine_orders, band):
    return modal_peaks(_modal_system(model, d, engine_orders), band)


def modal_peaks(ms: ModalSystem, band=None):
    """Every blade's exact peak of a :class:`ModalSystem` over its band (the engine's search).

    Parameters
    ----------
    ms : ModalSystem
        B patterns, E engine orders.
    band : (float, float), optional
        ``[low, high]`` in the frequency ``ms.to_frequency(z)`` (``low == high`` is one
        point); default from ``ms.band_modes`` as :func:`forced_response`.

    Returns
    -------
    peak : ndarray, shape (B, N, E)
        Each blade's peak amplitude (largest over its response DOFs).
    peak_w : ndarray, shape (B, N, E)
        Where it is, in the frequency unit.
    band_w : ndarray, shape (B, 2)
        The band searched.
    """
    b = ms.n_patterns
    n_e = ms.modal_force.shape[2]
    s_lo, s_hi, pts = _band_and_seeds(ms, band)
    # 1. the response at the sorted sample points, in single precision: plenty to
    #    choose seeds (the peaks themselves are computed in double)
    sampled = _sampled_response(ms, pts, band)
    # 2. Newton from every sampled local maximum within SEED_MARGIN of its row's best
    peak2, peak_s = kernels.refine_peaks(
        sampled,
        pts,
        ms.response,
        ms.modal_force,
        ms.poles,
        ms.relative_width,
        s_lo,
        s_hi,
        SEED_MARGIN,
        NEWTON_TOL,
        MAX_NEWTON,
    )
    if ms.n_response == 1:
        peak = np.sqrt(peak2).reshape(b, -1, n_e)
        peak_w = ms.to_frequency(peak_s.reshape(b, -1, n_e))
    else:  # a blade's peak is the largest over its response DOFs
        peak = np.sqrt(peak2).reshape(b, -1, ms.n_response, n_e)
        peak_s = peak_s.reshape(b, -1, ms.n_response, n_e)
        k_dof = peak.argmax(axis=2)[:, :, None, :]
        peak = np.take_along_axis(peak, k_dof, axis=2)[:, :, 0, :]
        peak_w = ms.to_frequency(np.take_along_axis(peak_s, k_dof, axis=2)[:, :, 0, :])
    band_w = ms.to_frequency(np.stack([s_lo, s_hi], axis=1))
    return peak, peak_w, band_w


#: Lazily created runtime helpers: the BLAS thread controller and a one-thread pool.
_RUNTIME = {}
#: Per-thread scratch arrays of the sampling stage (see :func:`_buffer`).
_SCRATCH = threading.local()
#: Scratch arrays larger than this are allocated per chunk, not kept (bytes; a
#: 26-blade lumped disc needs two of about 50 MB).
SCRATCH_KEEP_BYTES = 256 * 2**20


def _single_threaded_blas():
    """Limit BLAS to one thread: for these small matrices OpenBLAS threads cost 30-40 %.

    (numba's kernels use the cores instead.) The user's global setting is restored
    after each call.
    """
    if "controller" not in _RUNTIME:
        from threadpoolctl import ThreadpoolController

        _RUNTIME["controller"] = ThreadpoolController()
    return _RUNTIME["controller"].limit(limits=1, user_api="blas")


def _peaks(model, d, engine_orders, band):
    with _single_threaded_blas():
        return _peaks_serial(model, d, engine_orders, band)


def _chunk_size(n_blades: int, n_eo: int) -> int:
    """Patterns per chunk: ``CHUNK``, fewer where the sampling arrays would pass
    ``CHUNK_BYTES``, at least 16 (the two-thread split's threshold).

    The estimate is for one family of N modes and one response DOF per blade: complex64
    (8 bytes) at about 6 N points per EO, for N response rows and N modes.
    """
    per_pattern = 8 * n_eo * (6 * n_blades) * (2 * n_blades)
    return int(max(16, min(CHUNK, CHUNK_BYTES // per_pattern)))


def _peaks_serial(model, d, engine_orders, band):
    step = _chunk_size(model.n_blades, len(engine_orders))
    out = [
        _peaks_chunk(model, d[i : i + step], engine_orders, band) for i in range(0, len(d), step)
    ]
    return tuple(np.concatenate(parts, axis=0) for parts in zip(*out))


@lru_cache(maxsize=256)
def _tuned_reference(model, engine_orders: tuple, band):
    peaks, freqs, _ = _peaks(model, np.zeros((1, model.n_blades)), np.array(engine_orders), band)
    k = peaks[0].argmax(axis=0)
    e = np.arange(len(engine_orders))
    return peaks[0][k, e], freqs[0][k, e]


def _check_finite(bad: np.ndarray) -> None:
    """Refuse patterns whose response is not finite.

    Parameters
    ----------
    bad : ndarray of bool, shape (B,)
        True for a pattern with a non-finite peak.

    Raises
    ------
    ValueError
        Naming up to five such patterns.
    """
    if bad.any():
        idx = np.flatnonzero(bad)
        raise ValueError(
            f"deviations: the response of pattern {', '.join(map(str, idx[:5]))}"
            f"{' ...' if len(idx) > 5 else ''} is not finite (the mistuned system is "
            "singular or overflows); use smaller deviations"
        )


def forced_response(model, deviations, engine_order, band=None) -> ForcedResponse:
    """Mistuned forced response and amplification factor of a batch of patterns.

    Parameters
    ----------
    model : LumpedDisc, CyclicModel or FamilyModel
        The bladed-disc model (tuned properties, damping, mistuning kind).
    deviations : array_like, shape (N,) or (B, N)
        Blade-alone frequency deviations as fractions (0.02 = +2 %), in slot order.
        Each must be finite and > -1.
    engine_order : int or sequence of int
        Engine order(s) e. Blade j is forced by ``exp(i 2 pi e j / N)`` at the force
        DOFs; a negative e is the other travelling direction and e aliases as e mod N.
        All engine orders share one eigen-decomposition per pattern.
    band : (float, float), optional
        Excitation band [low, high] in the model's frequency unit, used for the mistuned
        patterns and the tuned reference alike. Default: for each pattern, from the
        lowest to the highest natural frequency of the targeted family's N modes,
        widened by ``5 * eta`` (relative) on each side but never past halfway
        (geometrically) to the neighbouring family; the tuned reference uses the same
        rule on the tuned disc. It therefore covers every resonance of the family.

    Returns
    -------
    ForcedResponse
        ``amplification``, ``blade_peaks``, ``peak_frequency`` and the tuned reference.

    Raises
    ------
    ValueError
        Wrong pattern length, non-finite or <= -1 deviations, non-integer engine orders,
        a malformed band or one with no tuned resonance of the family.

    Examples
    --------
    >>> import numpy as np, patopt
    >>> disc = patopt.LumpedDisc(n_blades=26, blade_mass=1.0, disc_mass=1.0,
    ...     blade_stiffness=1.0, disc_stiffness=1.0, coupling_stiffness=0.05,
    ...     loss_factor=0.003)
    >>> res = patopt.forced_response(disc, np.zeros(26), engine_order=[3, 6])
    >>> np.allclose(res.amplification, 1.0)
    True
    """
    if hasattr(model, "order_tracking_response"):  # a speed sweep (models.tracking)
        return model.order_tracking_response(deviations, engine_order, band)
    d, single = as_deviations(deviations, model.n_blades, getattr(model, "deviation_modes", 1))
    eos, single_eo = as_engine_orders(engine_order)
    band = _check_band(model, band)
    tuned, tuned_w = _tuned_reference(model, tuple(int(e) for e in eos), band)
    peaks, peak_w, band_w = _peaks(model, d, eos, band)
    blade_peaks = peaks / tuned[None, None, :]
    _check_finite(~np.isfinite(blade_peaks).all(axis=(1, 2)))
    k = blade_peaks.argmax(axis=1)
    amp = np.take_along_axis(blade_peaks, k[:, None, :], axis=1)[:, 0, :]
    amp_w = np.take_along_axis(peak_w, k[:, None, :], axis=1)[:, 0, :]

    def shape(a, batch_axis=True):
        if single_eo:
            a = a[..., 0]
        if single and batch_axis:
            a = a[0]
        return a

    return ForcedResponse(
        amplification=shape(amp),
        blade_peaks=shape(blade_peaks),
        peak_frequency=shape(amp_w),
        blade_peak_frequency=shape(peak_w),
        tuned_peak=tuned[0] if single_eo else tuned,
        tuned_peak_frequency=tuned_w[0] if single_eo else tuned_w,
        band=band_w[0] if single else band_w,
        engine_orders=eos,
    )


def _amplification_chunk(model, d, engine_orders, band):
    """``max |x|^2`` over the rows of each pattern and EO, shape (B, E) (NaN: not finite)."""
    return _system_peak2(_modal_system(model, d, engine_orders), band)


def _system_peak2(ms, band=None):
    """``max |x|^2`` over the response rows of each pattern and EO of a modal system,
    shape (B, E) (NaN: not finite): the peak search of :func:`amplification` (sampled
    rows within ``ROW_MARGIN`` of the best refined by Newton), for a system built
    elsewhere (e.g. a reduced one, :mod:`patopt.sequencing.screen`)."""
    s_lo, s_hi, pts = _band_and_seeds(ms, band)
    sampled = _sampled_response(ms, pts, band)
    n_b, n_e = ms.poles.shape[0], ms.modal_force.shape[2]
    best = kernels.row_best(sampled).reshape(n_b, -1, n_e)  # rows r * E + e
    top = best.max(axis=1)  # NaN when a row is not finite
    keep = best >= np.float32(1.0 - ROW_MARGIN) * top[:, None, :]
    jobs = np.flatnonzero(keep.reshape(n_b, -1))
    peak2, _ = kernels.refine_rows(
        sampled, pts, ms.response, ms.modal_force, ms.poles, ms.relative_width,
        s_lo, s_hi, SEED_MARGIN, NEWTON_TOL, MAX_NEWTON, jobs,
    )  # fmt: skip
    rows = np.full(best.size, -np.inf)
    rows[jobs] = peak2
    out = rows.reshape(n_b, -1, n_e).max(axis=1)
    out[np.isnan(top)] = np.nan
    return out


def amplification(model, deviations, engine_order, band=None) -> np.ndarray:
    """The amplification factor alone: :func:`forced_response`'s, bit for bit, cheaper.

    Only the rows (blade response DOFs) whose sampled response comes within
    :data:`ROW_MARGIN` of the pattern's best sample are refined by Newton's method
    (the blade peaks of the others are not needed for the largest one); the refined
    rows are seeded and iterated exactly as :func:`forced_response` does.

    Parameters
    ----------
    model : bladed-disc model
    deviations : array_like, shape (N,) or (B, N)
    engine_order : int or sequence of int
    band : (float, float), optional
        As :func:`forced_response`.

    Returns
    -------
    ndarray, shape (B, n_eo)
        The amplification factor; the batch axis is dropped for one (N,) pattern and the
        EO axis for one int engine order, as in :class:`ForcedResponse`.

    Raises
    ------
    ValueError
        As :func:`forced_response`.
    """
    if hasattr(model, "order_tracking_response"):
        return forced_response(model, deviations, engine_order, band).amplification
    d, single = as_deviations(deviations, model.n_blades, getattr(model, "deviation_modes", 1))
    eos, single_eo = as_engine_orders(engine_order)
    band = _check_band(model, band)
    tuned, _ = _tuned_reference(model, tuple(int(e) for e in eos), band)
    step = _chunk_size(model.n_blades, len(eos))
    with _single_threaded_blas():
        parts = [
            _amplification_chunk(model, d[i : i + step], eos, band) for i in range(0, len(d), step)
        ]
        peak2 = np.concatenate(parts)
    amp = np.sqrt(peak2) / tuned[None, :]
    _check_finite(~np.isfinite(amp).all(axis=1))
    if single_eo:
        amp = amp[:, 0]
    return amp[0] if single else amp


def frequency_response(model, deviations, engine_order, frequencies) -> np.ndarray:
    """Blade response amplitudes on a frequency grid (for plots, not for peaks).

    Parameters
    ----------
    model : bladed-disc model
    deviations : array_like, shape (N,)
        One pattern.
    engine_order : int
    frequencies : array_like, shape (F,)
        Model frequency unit.

    Returns
    -------
    ndarray, shape (F, N)
        Blade amplitudes (largest over each blade's response DOFs) for force amplitude 1.
    """
    d, _ = as_deviations(deviations, model.n_blades, getattr(model, "deviation_modes", 1))
    eos, _ = as_engine_orders(engine_order)
    ms = model.modal_system(d[:1], eos[:1])
    coef = kernels.modal_coefficients(ms.response, ms.modal_force)
    z = ms.to_variable(np.asarray(frequencies, dtype=float))
    h = kernels.resolvent(ms.poles, z[None, :], np.complex128)  # (1, m, F)
    x = np.abs(coef[0] @ h[0]).T  # (F, R)
    return x.reshape(len(z), -1, ms.n_response).max(axis=2)
