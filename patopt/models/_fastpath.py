"""Exact eigen-decomposition of low-rank mistuned systems in the tuned modal basis.

Blade mistuning changes only the blade DOFs: with mass mistuning ``K`` is tuned and
``M(u) = M_t + sum_j u_j Mb_j``; with stiffness mistuning ``M`` is tuned and
``K(s) = K_t + sum_j s_j Kb_j``. The tuned modes ``K_t Phi = M_t Phi Lambda`` are
found once (``Phi^T M_t Phi = I``, ``Phi^T K_t Phi = Lambda``; the caller supplies them,
``CyclicModel`` from the sector at every nodal diameter), and the blade matrix is
factored once, ``Mb = V diag(e) V^T`` on its support. In tuned modal coordinates every
pattern is then a diagonal plus a low-rank update, with ``G_j = diag(sqrt|e|) V^T Phi_j``
(``Phi_j``: rows of blade j's DOFs):

* mass: ``Lambda q = lambda (I + sum_j u_j G_j^T S G_j) q``; with ``psi = Lambda^{1/2} q``
  the standard symmetric problem ``(Lambda^-1 + Gs^T diag(u S) Gs) psi = psi / lambda``,
  ``Gs = G Lambda^{-1/2}``;
* stiffness: ``(Lambda + sum_j s_j G_j^T S G_j) q = lambda q``;

(``S = sign(e)``). No per-pattern Cholesky, inverse or triangular products remain: one
matrix product that forms the update from per-blade tables and one ``eigh`` per pattern,
the same mathematics as the direct path (only rounding differs; stiffness mistuning
refines the targeted modes by a Rayleigh-Ritz step, see :func:`_refine`). Mode shapes
are ``x = (Phi Lambda^{-1/2}) psi / sqrt(mu)`` (mass) or ``Phi q`` (stiffness), so they
can be formed only at the DOFs that are needed (force, response, blades) instead of all
of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TunedBasis", "modal_basis", "eig", "eig_coordinates"]

#: Patterns per inner block: bounds the (block, n, n) temporaries (about 35 MB for
#: 520 DOFs) without losing the batched LAPACK calls.
BLOCK = 16
#: Bytes of one block of mistuned matrices (small reduced models take larger blocks).
BLOCK_BYTES = 36e6
#: Largest table of blade outer products kept per basis (see :func:`_outer_products`).
OUTER_BYTES = 64e6


@dataclass(frozen=True, eq=False)
class TunedBasis:
    """The tuned factorisation shared by every pattern of one model.

    Attributes
    ----------
    kind : {"mass", "stiffness"}
    lam : ndarray, shape (n,)
        Tuned eigenvalues, ascending (rad/s)^2.
    factor : ndarray, shape (N * r, n)
        ``Gs`` (mass) or ``G`` (stiffness): the blade matrix factors in tuned modal
        coordinates, blade by blade.
    sign : ndarray, shape (r,)
        Signs of the blade matrix eigenvalues (all +1 for a semi-definite blade).
    shapes : ndarray, shape (n, n)
        ``Phi Lambda^{-1/2}`` (mass) or ``Phi`` (stiffness): physical DOFs from the
        coordinates that :func:`eig_coordinates` returns.
    flex : ndarray, shape (r,), optional
        Residual flexibility of a reduced basis (see :func:`modal_basis`).
    """

    kind: str
    lam: np.ndarray
    factor: np.ndarray
    sign: np.ndarray
    shapes: np.ndarray
    flex: np.ndarray | None = None
    _cache: dict = field(default_factory=dict, repr=False)


def residual_flexibility(stiffness, mass, phi, lam, blade_matrix, n_blades, kind, shift):
    """Blade-local residual flexibility of the modes outside a reduced basis.

    ``F = root [sum_t phi_t phi_t^T / (lam_t - shift)]_{blade 0} root^T`` over the
    modes ``t`` outside ``phi`` (to first order in ``shift``)
    (times ``shift`` for mass mistuning), diagonalised: ``F = Q diag(f) Q^T``. With the
    truncated modes taken as quasi-static at ``shift`` and their coupling between
    blades neglected, condensing them out (a Schur complement, by Woodbury's identity)
    turns a blade's mistuning value ``v`` into ``v / (1 + v * flex)`` along the
    directions ``Q^T root``, with ``flex = f`` (stiffness) or ``-f`` (mass).

    Returns
    -------
    root : ndarray, shape (r, s)
        The rotated blade factor ``Q^T root``.
    flex : ndarray, shape (r,)
    """
    n = blade_matrix.shape[0]
    support, root, sign = blade_factor(blade_matrix)
    if np.any(sign < 0):
        return root, None  # an indefinite blade matrix: no correction
    rows = support  # blade 0
    rhs = np.zeros((stiffness.shape[0], len(support)))
    rhs[rows, np.arange(len(support))] = 1.0
    # sum over the modes outside phi of phi_t phi_t^T / (lam_t - shift), to first order
    # in the shift (no singular solve when the shift meets a kept eigenvalue):
    # [K^-1 - phi lam^-1 phi^T] + shift [K^-1 M K^-1 - phi lam^-2 phi^T]
    y = np.linalg.solve(stiffness, rhs)
    p = phi[rows]
    x = y[rows] - (p / lam[None, :]) @ p.T
    x += shift * (y.T @ (mass @ y) - (p / lam[None, :] ** 2) @ p.T)
    f_mat = root @ ((x + x.T) / 2) @ root.T
    if kind == "mass":
        f_mat = shift * f_mat
    f, q = np.linalg.eigh(f_mat)
    del n
    return q.T @ root, (f if kind == "stiffness" else -f)


def blade_factor(blade_matrix):
    """``Mb = root^T diag(sign) root`` on its support.

    Returns
    -------
    support : ndarray of int, shape (s,)
        Sector DOFs where the blade matrix is non-zero.
    root : ndarray, shape (r, s)
    sign : ndarray, shape (r,)
    """
    support = np.flatnonzero(np.any(blade_matrix != 0, axis=0))
    e, v = np.linalg.eigh(blade_matrix[np.ix_(support, support)])
    keep = np.abs(e) > 1e-13 * max(np.abs(e).max(), 1e-300)
    e, v = e[keep], v[:, keep]
    return support, np.sqrt(np.abs(e))[:, None] * v.T, np.sign(e)


def modal_basis(
    phi, lam, blade_matrix, n_blades: int, kind: str, root=None, flex=None
) -> TunedBasis:
    """The :class:`TunedBasis` of given tuned modes (all of them, or a reduced set).

    Parameters
    ----------
    phi : ndarray, shape (N*n, m)
        Tuned modes, mass-normalised, stiffness-orthogonal: ``phi^T K phi = diag(lam)``.
    lam : ndarray, shape (m,)
        Their eigenvalues, ascending.
    blade_matrix : ndarray, shape (n, n)
        ``Mb`` (mass mistuning) or ``Kb`` (stiffness mistuning) of one sector.
    n_blades : int
    kind : {"mass", "stiffness"}
    root : ndarray, shape (r, s), optional
        A factor of the blade matrix on its support (default :func:`blade_factor`'s).
    flex : ndarray, shape (r,), optional
        Residual flexibility per factor direction: the mistuning value ``v`` of a blade
        acts as ``v / (1 + v * flex)`` (a reduced model's static correction).
    """
    n = blade_matrix.shape[0]
    support, root0, sign = blade_factor(blade_matrix)
    root = root0 if root is None else root
    rows = np.arange(n_blades)[:, None] * n + support[None, :]  # (N, |support|)
    factor = np.einsum("rs,jsm->jrm", root, phi[rows]).reshape(-1, phi.shape[1])
    if kind == "mass":
        factor = factor / np.sqrt(lam)[None, :]
        shapes = phi / np.sqrt(lam)[None, :]
    else:
        shapes = phi
    return TunedBasis(kind, lam, np.ascontiguousarray(factor), sign, shapes, flex)


def eig_coordinates(basis: TunedBasis, values: np.ndarray, refine: slice | None = None):
    """Mistuned eigenvalues and modal coordinates.

    Parameters
    ----------
    basis : TunedBasis
    values : ndarray, shape (B, N)
        ``u_j = (1 + d_j)^-2 - 1`` (mass) or ``s_j = (1 + d_j)^2 - 1`` (stiffness).
    refine : slice, optional
        Stiffness mistuning: modes (ascending) to refine by a Rayleigh-Ritz step in
        their own span, see :func:`_refine`. Mass mistuning needs none (its targeted
        low modes are the largest eigenvalues of its matrix, so accurate already).

    Returns
    -------
    lam : ndarray, shape (B, n)
        Squared natural frequencies, ascending.
    coords : ndarray, shape (B, n, n)
        Mass-normalised modes are ``basis.shapes @ coords``.
    """
    b, n = values.shape[0], basis.lam.size
    if basis.kind == "mass" or basis.flex is not None:
        refine = None  # (see above; a reduced basis is far coarser than the rounding)
    lam = np.empty((b, n))
    coords = np.empty((b, n, n))
    outer = _outer_products(basis)
    g = basis.factor
    n_r = basis.sign.size
    diag = 1.0 / basis.lam if basis.kind == "mass" else basis.lam
    idx = np.arange(n)
    block = max(BLOCK, int(BLOCK_BYTES // (8 * n * n)))
    for i in range(0, b, block):
        v = values[i : i + block, :, None]
        if basis.flex is not None:
            den = 1.0 + v * basis.flex[None, None, :]
            if den.min() <= 0:
                raise ValueError("deviations too large for the reduced model's static correction")
        series = _flex_series(basis, v[:, :, 0]) if basis.flex is not None else None
        if series is not None:  # sum_p sum_j t_j^(p+1) H_j^(p), see _flex_tables
            a = (series @ _flex_tables(basis)).reshape(len(v), n, n)
        elif outer is None or basis.flex is not None:
            if basis.flex is not None:
                v = v / den
            w = (v * basis.sign[None, None, :]).reshape(len(v), -1)
            a = np.swapaxes(g[None, :, :] * w[:, :, None], 1, 2) @ g
        else:  # one value per blade: sum_j v_j H_j
            a = (v[:, :, 0] @ outer).reshape(len(v), n, n)
        a[:, idx, idx] += diag
        mu, v = np.linalg.eigh(a)
        if basis.kind == "mass":
            if mu[:, 0].min() <= 0:
                raise ValueError("a mistuned mass is not positive definite for these deviations")
            mu, v = mu[:, ::-1], v[:, :, ::-1]
            lam[i : i + block] = 1.0 / mu
            coords[i : i + block] = v / np.sqrt(mu)[:, None, :]
        else:
            if refine is not None:
                w = np.broadcast_to(
                    values[i : i + block, :, None] * basis.sign[None, None, :],
                    (len(v), values.shape[1], n_r),
                ).reshape(len(v), -1)
                _refine(basis, w, mu, v, refine)
            lam[i : i + block] = mu
            coords[i : i + block] = v
    return lam, coords


def _refine(basis: TunedBasis, w, mu, v, modes: slice) -> None:
    """Rayleigh-Ritz in the span of some computed modes, in place (stiffness mistuning).

    A dense ``eigh`` of ``Lambda + G^T diag(w) G`` resolves each eigenvalue to
    ``eps * lambda_max``; for an FE sector (``lambda_max / lambda_min`` about 1e7) its
    closely spaced low modes mix by ``eps * lambda_max / gap``, about 1e-6 within a mode
    family, which moves AFs by up to 2.5e-8. In the span ``V`` of the family the
    projected matrix ``(Lambda^1/2 V)^T (Lambda^1/2 V) + (G V)^T diag(w) (G V)`` is formed
    without that cancellation (the high-mode components of ``V`` are tiny), and its
    small ``eigh`` gives the modes to about 3e-10 (against a refined dense solve). The
    span stays orthogonal to the other modes.

    Parameters
    ----------
    w : ndarray, shape (B, N * r)
        Signed blade values per factor row.
    mu : ndarray, shape (B, n)
        Eigenvalues, ascending (overwritten in ``modes``).
    v : ndarray, shape (B, n, n)
        Eigenvectors (columns; overwritten in ``modes``).
    """
    vt = v[:, :, modes]
    sv = vt * np.sqrt(basis.lam)[None, :, None]
    gv = basis.factor @ vt
    p = np.swapaxes(sv, 1, 2) @ sv + np.swapaxes(gv * w[:, :, None], 1, 2) @ gv
    theta, y = np.linalg.eigh((p + np.swapaxes(p, 1, 2)) / 2)
    mu[:, modes] = theta
    v[:, :, modes] = vt @ y


def _outer_products(basis: TunedBasis):
    """The blade update as a table, ``G^T diag(w) G = v @ table``, or None if too large.

    Without a residual correction every factor direction of blade j carries the same
    value ``v_j``, so the table holds one matrix per blade, ``H_j = G_j^T diag(sign)
    G_j`` (shape (N, n*n)), and one matrix product per block forms every pattern's
    update (the per-pattern products of small operands run BLAS poorly); the
    arithmetic is the same sum in another order. (With ``flex``, see
    :func:`_flex_tables`.)
    """
    cache = basis._cache
    if "outer" not in cache:
        g = basis.factor
        n_r, n = basis.sign.size, g.shape[1]
        n_b = g.shape[0] // n_r
        table = None
        if basis.flex is None and n_b * n * n * 8 <= OUTER_BYTES:
            gb = g.reshape(n_b, n_r, n)
            table = np.einsum("jrm,r,jrn->jmn", gb, basis.sign, gb, optimize=True)
            table = np.ascontiguousarray(table.reshape(n_b, n * n))
        cache["outer"] = table
    return cache["outer"]


#: Relative truncation error allowed in the series of :func:`_flex_series`.
SERIES_TOL = 1e-15
#: Residual flexibilities closer than this (relative to max(1, |f|)) share one series.
GROUP_SPREAD = 0.01
#: Largest |t| the tables are built for (|deviations| up to about 40 %, either kind).
SERIES_RANGE = 2.0


def _flex_groups(basis: TunedBasis):
    """Factor directions grouped by residual flexibility, with each group's series.

    Returns a list of ``(directions, f0, eps, terms)``: the directions' indices, their
    midrange ``f0``, ``eps = flex - f0`` and the number of series terms that keeps the
    tail ``q^P / (1 - q)`` below ``SERIES_TOL`` for ``|t| <= SERIES_RANGE``.
    """
    cache = basis._cache
    if "flex_groups" not in cache:
        order = np.argsort(basis.flex, kind="stable")
        groups, current = [], [order[0]]
        for r in order[1:]:
            lo = basis.flex[current[0]]
            if basis.flex[r] - lo <= GROUP_SPREAD * max(1.0, abs(lo)):
                current.append(r)
            else:
                groups.append(current)
                current = [r]
        groups.append(current)
        out = []
        for g in groups:
            g = np.array(g)
            f = basis.flex[g]
            f0 = 0.5 * (float(f.max()) + float(f.min()))
            eps = f - f0
            q = float(np.abs(eps).max()) * SERIES_RANGE
            terms = 1 if q == 0 else int(np.ceil(np.log(SERIES_TOL * (1 - q)) / np.log(q)))
            out.append((g, f0, eps, max(terms, 1)))
        cache["flex_groups"] = out
    return cache["flex_groups"]


def _flex_tables(basis: TunedBasis):
    """Tables ``H_j^(g,p) = sum_{r in g} sign_r (-eps_r)^p G_jr^T G_jr``, (rows, n*n).

    A reduced model's corrected value of blade j along factor direction r is
    ``v_j / (1 + v_j f_r)``. Within a group of directions of nearly equal flexibility
    (midrange ``f0``, ``eps_r = f_r - f0``), with ``t_j = v_j / (1 + v_j f0)`` this is
    ``t_j / (1 + eps_r t_j) = sum_p (-eps_r)^p t_j^(p+1)``, so the update is
    ``sum_g sum_p sum_j t_j^(p+1) H_j^(g,p)``: a few matrices per blade instead of one
    outer product per blade and direction (2-3x fewer rows on the example sector).
    None when the tables would exceed ``OUTER_BYTES`` or save nothing.
    """
    cache = basis._cache
    if "flex_tables" not in cache:
        g = basis.factor
        n_r, n = basis.sign.size, g.shape[1]
        n_b = g.shape[0] // n_r
        groups = _flex_groups(basis)
        rows = n_b * sum(terms for *_, terms in groups)
        table = None
        if rows < n_b * n_r and rows * n * n * 8 <= OUTER_BYTES:
            gb = g.reshape(n_b, n_r, n)
            parts = []
            for dirs, _, eps, terms in groups:
                for p in range(terms):
                    weight = basis.sign[dirs] * (-eps) ** p
                    parts.append(
                        np.einsum("jrm,r,jrn->jmn", gb[:, dirs], weight, gb[:, dirs], optimize=True)
                    )
            table = np.ascontiguousarray(np.concatenate(parts).reshape(rows, n * n))
        cache["flex_tables"] = table
    return cache["flex_tables"]


def _flex_series(basis: TunedBasis, v: np.ndarray):
    """Series weights ``[t_g, t_g^2, ...]`` per group, shape (B, rows), matching
    :func:`_flex_tables`; None when there are no tables or some ``|t|`` exceeds the
    range they were built for (then the update is formed directly)."""
    if _flex_tables(basis) is None:
        return None
    weights = []
    for _, f0, eps, terms in _flex_groups(basis):
        t = v / (1.0 + v * f0)
        q = float(np.abs(eps).max() * np.abs(t).max()) if t.size else 0.0
        if q > 0 and (q >= 0.5 or q**terms / (1 - q) > SERIES_TOL):
            return None
        weights += [t**p for p in range(1, terms + 1)]
    return np.concatenate(weights, axis=1)


def eig(basis: TunedBasis, values: np.ndarray, refine: slice | None = None):
    """Mistuned eigenvalues (B, n) and mass-normalised mode shapes (B, n, n) at every DOF."""
    lam, coords = eig_coordinates(basis, values, refine)
    return lam, basis.shapes @ coords
