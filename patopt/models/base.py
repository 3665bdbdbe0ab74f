"""The interface every bladed-disc model offers to the response engine.

A model turns a batch of blade frequency deviations into the real, mass-normalised
modal decomposition of the undamped mistuned system. Structural (hysteretic) damping
``K(1 + i*eta)`` shares the undamped eigenvectors, so this decomposition gives the
damped forced response exactly:

    x(w) = sum_m  r_m * (phi_m^T f) / (lambda_m * (1 + i*eta) - w^2)

The engine (:func:`patopt.forced_response`) needs nothing else from a model.
"""

from __future__ import annotations

import numpy as np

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

    # -- public ---------------------------------------------------------------------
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
