"""The modal protocol: what every model gives the response engine.

A model turns a batch of deviations into a :class:`ModalSystem`, the pole-residue form
of its forced response in a frequency variable ``z``::

    x_r(z) = sum_m  response[b, r, m] * modal_force[b, m, e] / (poles[b, m] - z)

- non-rotating models with structural damping ``K (1 + i eta)``: ``z = w^2``
  (``variable = "w2"``), ``poles = lambda (1 + i eta)`` with the undamped eigenvalues
  ``lambda`` and the real mass-normalised modes as both right and left vectors;
- gyroscopic (rotating) models: ``z = w`` (``variable = "w"``), the 2n complex poles of
  the state-space problem, right vectors at the response DOFs and left vectors (from the
  inverse of the right-vector matrix) dotted with the force.

The engine (:func:`patopt.forced_response`) needs nothing else from a model: it samples
``|x_r|^2`` around the poles of the targeted modes and refines each peak by Newton's
method on the analytic derivatives of the pole sum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ModalSystem", "VARIABLES"]

#: Frequency variables: ``z = w^2`` or ``z = w`` (w in the model's frequency unit).
VARIABLES = ("w2", "w")


@dataclass(frozen=True, eq=False)
class ModalSystem:
    """Pole-residue form of a batch of B mistuned systems.

    Attributes
    ----------
    poles : ndarray, shape (B, m), complex
        Poles in the frequency variable ``z``, sorted by real part (ascending) within
        each pattern. Their imaginary part is the half-power half-width in ``z``.
    response : ndarray, shape (B, R, m), float or complex
        Right modal vectors at the response DOFs, ``R = n_blades * n_response`` (blade
        by blade, then that blade's response DOFs).
    modal_force : ndarray, shape (B, m, E), complex
        Left modal vectors dotted with each engine order's force vector.
    variable : {"w2", "w"}
        The frequency variable ``z``.
    band_modes : slice
        The modes (indices into the sorted poles) that the default excitation band
        targets: one family's N modes, or the positive-frequency poles of several.
    loss_factor : float
        The structural loss factor ``eta`` (sets sample spacing and band padding).
    n_response : int
        Response DOFs per blade; a blade's peak is the largest over them.
    blade_right, blade_left : ndarray, optional
        Right vectors at the mistuned blade DOFs, shape (B, N * n_b, m), and left
        vectors there, shape (B, m, N * n_b), for sensitivities (only when asked for).
    """

    poles: np.ndarray
    response: np.ndarray
    modal_force: np.ndarray
    variable: str
    band_modes: slice
    loss_factor: float
    n_response: int = 1
    blade_right: np.ndarray | None = None
    blade_left: np.ndarray | None = None

    @property
    def n_patterns(self) -> int:
        """B."""
        return self.poles.shape[0]

    def to_frequency(self, z):
        """Frequency ``w`` from the variable ``z``."""
        return np.sqrt(z) if self.variable == "w2" else z

    def to_variable(self, w):
        """The variable ``z`` from a frequency ``w``."""
        return np.asarray(w, dtype=float) ** 2 if self.variable == "w2" else np.asarray(w)

    @property
    def width_exponent(self) -> int:
        """2 for ``z = w^2`` (a relative change of w by ``eps`` moves z by ``2 eps``), else 1."""
        return 2 if self.variable == "w2" else 1

    @property
    def relative_width(self) -> float:
        """Half-power half-width relative to z: ``eta`` for z = w^2, ``eta / 2`` for z = w."""
        return self.loss_factor if self.variable == "w2" else self.loss_factor / 2.0

    @classmethod
    def concatenate(cls, parts) -> ModalSystem:
        """One system from batches of the same model (along the pattern axis)."""
        first = parts[0]
        if len(parts) == 1:
            return first

        def cat(name):
            arrays = [getattr(p, name) for p in parts]
            return None if arrays[0] is None else np.concatenate(arrays, axis=0)

        return cls(
            poles=cat("poles"),
            response=cat("response"),
            modal_force=cat("modal_force"),
            variable=first.variable,
            band_modes=first.band_modes,
            loss_factor=first.loss_factor,
            n_response=first.n_response,
            blade_right=cat("blade_right"),
            blade_left=cat("blade_left"),
        )

    def check(self) -> None:
        """Raise ``ValueError`` if the arrays do not fit together (for new models)."""
        b, m = self.poles.shape
        if self.variable not in VARIABLES:
            raise ValueError(f"variable must be one of {VARIABLES}, got {self.variable!r}")
        if self.response.shape[0] != b or self.response.shape[2] != m:
            raise ValueError(f"response must have shape ({b}, R, {m}), got {self.response.shape}")
        if self.modal_force.shape[:2] != (b, m):
            raise ValueError(
                f"modal_force must have shape ({b}, {m}, E), got {self.modal_force.shape}"
            )
        if self.response.shape[1] % self.n_response:
            raise ValueError("response rows must be n_blades * n_response")
        if np.any(np.diff(self.poles.real, axis=1) < 0):
            raise ValueError("poles must be sorted by real part within each pattern")
        fam = range(m)[self.band_modes]
        if len(fam) == 0:
            raise ValueError("band_modes selects no mode")
        if np.any(self.poles.real[:, list(fam)] <= 0) or np.any(self.poles.imag[:, list(fam)] <= 0):
            raise ValueError("the targeted poles must have positive real and imaginary parts")

    def coefficients(self) -> np.ndarray:
        """``C[b, r*E + e, m] = response[b, r, m] * modal_force[b, m, e]``, complex."""
        c = self.response[:, :, None, :] * np.swapaxes(self.modal_force, 1, 2)[:, None, :, :]
        return c.reshape(self.n_patterns, -1, self.poles.shape[1])
