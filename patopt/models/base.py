"""The interface every bladed-disc model offers to the response engine.

A model turns a batch of blade frequency deviations into the real, mass-normalised
modal decomposition of the undamped mistuned system. Structural (hysteretic) damping
``K(1 + i*eta)`` shares the undamped eigenvectors, so this decomposition gives the
damped forced response exactly:

    x(w) = sum_m  r_m * (phi_m^T f) / (lambda_m * (1 + i*eta) - w^2)

The public template method :meth:`BladedDiscModel.modal_system` turns these hooks into
the engine's :class:`patopt.engine.modal.ModalSystem` (poles ``lambda (1 + i eta)`` in
``z = w^2``); a model whose modes are complex (a rotating one) overrides
``modal_system`` itself. The engine (:func:`patopt.forced_response`) needs nothing else
from a model.
"""

from __future__ import annotations

import numpy as np

from patopt.engine.modal import ModalSystem

MISTUNING_KINDS = ("mass", "stiffness")


class BladedDiscModel:
    """Base class of the bladed-disc models.

    Subclasses are frozen dataclasses that provide ``n_blades``, ``loss_factor``,
    ``mistuning`` and the private hooks below; they know nothing about optimisers,
    files or the command line.
    """

    n_blades: int
    loss_factor: float
    mistuning: str

    # -- hooks used by the engine ---------------------------------------------------
    def _eig(self, deviations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Undamped mistuned modes.

        Parameters
        ----------
        deviations : ndarray, shape (B, N)

        Returns
        -------
        eigenvalues : ndarray, shape (B, n_modes)
            Squared natural frequencies, ascending.
        modes : ndarray, shape (B, n_dof, n_modes)
            Mass-normalised real mode shapes.
        """
        raise NotImplementedError

    def _force(self, engine_orders: np.ndarray) -> np.ndarray:
        """Force vectors, shape (n_dof, n_eo), complex: blade j gets exp(i*2*pi*e*j/N)."""
        raise NotImplementedError

    def _response(self, modes: np.ndarray) -> np.ndarray:
        """Modal amplitudes at the response DOFs, shape (B, N * n_response, n_modes)."""
        raise NotImplementedError

    @property
    def n_response(self) -> int:
        """Response DOFs per blade (blade peaks take the max over them)."""
        return 1

    def _family_modes(self) -> slice:
        """Indices, in ascending order of frequency, of the targeted family's N modes."""
        raise NotImplementedError

    def _blade_rows(self) -> np.ndarray:
        """Row indices of the mistuned blade DOFs in the modes (for sensitivities)."""
        raise NotImplementedError

    # -- public ---------------------------------------------------------------------
    def modal_system(self, deviations, engine_orders, blade_vectors: bool = False) -> ModalSystem:
        """Pole-residue form of the mistuned system for a batch of patterns.

        Parameters
        ----------
        deviations : ndarray, shape (B, N)
            Blade frequency deviations (fractions), validated.
        engine_orders : ndarray of int, shape (E,)
            Engine orders, already reduced modulo N.
        blade_vectors : bool
            Also return the modal vectors at the mistuned blade DOFs.

        Returns
        -------
        ModalSystem
            ``z = w^2``; poles ``lambda (1 + i eta)`` of the undamped modes ``lambda``
            (structural damping shares the undamped modes, so this is exact).
        """
        d = np.asarray(deviations, dtype=float)
        lam, modes = self._eig(d)
        force = self._force(np.asarray(engine_orders))
        mt = np.swapaxes(modes, 1, 2)
        modal_force = (mt @ force.real) + 1j * (mt @ force.imag)  # (B, m, E)
        eta = self.loss_factor
        right = left = None
        if blade_vectors:
            right = modes[:, self._blade_rows(), :]
            left = np.swapaxes(right, 1, 2)
        return ModalSystem(
            poles=lam + 1j * (lam * eta),
            response=np.ascontiguousarray(self._response(modes)),
            modal_force=np.ascontiguousarray(modal_force),
            variable="w2",
            band_modes=self._family_modes(),
            loss_factor=eta,
            n_response=self.n_response,
            blade_right=right,
            blade_left=left,
        )

    def direct_response(self, deviations, engine_order: int, frequencies) -> np.ndarray:
        """Blade responses by a dense direct solve, for checking the engine.

        Independent of the eigen-decomposition: the dynamic stiffness is assembled and
        solved at every frequency. Slow; used by :func:`patopt.testing.check_model`.

        Parameters
        ----------
        deviations : array_like, shape (N,)
        engine_order : int
        frequencies : array_like, shape (F,)
            Model frequency unit.

        Returns
        -------
        ndarray, shape (F, N * n_response), complex
            Response at every blade's response DOFs for force amplitude 1.
        """
        raise NotImplementedError(f"{type(self).__name__} has no dense direct solve")

    def symmetries(self) -> frozenset:
        """Exact symmetries of the forced response (the conformance kit checks them).

        ``"rotation"``: rotating a pattern rotates the response; ``"reflection"``:
        reflecting a pattern equals negating the engine order (true of a non-rotating
        model whose sector coupling is symmetric).
        """
        return frozenset({"rotation", "reflection"})

    def tuned_family_frequencies(self) -> np.ndarray:
        """Tuned natural frequencies of the targeted family for nodal diameters 0..N//2.

        Returns
        -------
        ndarray, shape (N//2 + 1,)
            In the model's frequency unit (rad/s for lumped and cyclic models, the unit
            of ``tuned_frequencies`` for a :class:`FamilyModel`).
        """
        raise NotImplementedError

    def _check_band_overlap(self) -> None:
        """Raise if the default band cannot isolate the targeted family."""


def freeze(array: np.ndarray) -> np.ndarray:
    """Return a read-only float copy of ``array``."""
    out = np.array(array, dtype=float, copy=True)
    out.setflags(write=False)
    return out


def real_fourier_basis(n_blades: int) -> tuple[np.ndarray, np.ndarray]:
    """Real orthonormal travelling-wave basis of N slots.

    Returns
    -------
    basis : ndarray, shape (N, N)
        Columns: the constant (nodal diameter 0), then cos/sin pairs for nodal diameters
        1..(N-1)//2, then the alternating column (N/2) for even N. It spans, pair by
        pair, the same spaces as the complex basis ``E[j, n] = exp(i*2*pi*j*n/N)/sqrt(N)``.
    nodal_diameter : ndarray of int, shape (N,)
        The nodal diameter of each column.
    """
    n = n_blades
    j = np.arange(n)
    cols = [np.full(n, 1.0 / np.sqrt(n))]
    nds = [0]
    for nd in range(1, (n - 1) // 2 + 1):
        phase = 2.0 * np.pi * nd * j / n
        cols += [np.sqrt(2.0 / n) * np.cos(phase), np.sqrt(2.0 / n) * np.sin(phase)]
        nds += [nd, nd]
    if n % 2 == 0:
        cols.append((-1.0) ** j / np.sqrt(n))
        nds.append(n // 2)
    return np.column_stack(cols), np.array(nds)
