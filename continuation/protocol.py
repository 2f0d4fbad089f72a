"""The problem protocol seen by :mod:`continuation` and :mod:`stability`.

A problem owns a state vector ``w`` (PETSc Vec: unknowns and any Lagrange
multipliers) and a scalar parameter ``mu``; its Jacobian is symmetric.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class Problem(Protocol):
    """Residual, symmetric Jacobian and parameter derivative of ``F(w; mu) = 0``."""

    @property
    def n_constraints(self) -> int:
        """Number of constraint (multiplier) rows of the Jacobian."""

    def create_vec(self):
        """A new zero state vector."""

    def create_matrix(self):
        """A new matrix with the Jacobian's nonzero pattern."""

    def residual(self, w, mu: float, out) -> None:
        """``out = F(w; mu)``."""

    def jacobian(self, w, mu: float, J) -> None:
        """``J = dF/dw (w; mu)``, assembled and symmetric."""

    def dF_dmu(self, w, mu: float, out) -> None:
        """``out = dF/dmu (w; mu)``."""

    def inner(self, a, b) -> float:
        """Weighted inner product of two state vectors (for arc length)."""

    def observe(self, w, mu: float) -> dict[str, float]:
        """Scalar diagnostics of a state."""
