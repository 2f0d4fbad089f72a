"""The problem protocol seen by :mod:`continuation` and :mod:`stability`.

A problem owns a state vector ``w`` (PETSc Vec: unknowns and any Lagrange
multipliers) and a scalar parameter ``mu``; its Jacobian is symmetric.  Arc
length is measured in the weighted norm
``|(w, mu)|^2 = sum_i W_i w_i^2 + (mu / mu_scale)^2`` with the diagonal weights
``W`` of :meth:`Problem.weights`, so that every component is counted in units
of its reference value.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class Problem(Protocol):
    """Residual, symmetric Jacobian and parameter derivative of ``F(w; mu) = 0``."""

    @property
    def n_constraints(self) -> int:
        """Number of constraint (multiplier) rows of the Jacobian."""

    @property
    def mu_scale(self) -> float:
        """Reference magnitude of the parameter (its unit in the arc length)."""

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

    def weights(self, out) -> None:
        """``out = W``, the diagonal arc-length weights of the state (>= 0)."""

    def inner(self, a, b) -> float:
        """Weighted inner product ``sum_i W_i a_i b_i`` of two state vectors."""

    def stability_b(self):
        """``B`` of the stability eigenproblem ``J x = lam B x``: symmetric
        positive semi-definite, zero on the constraint rows (``None``: identity,
        for problems without constraints)."""

    def observe(self, w, mu: float) -> dict[str, float]:
        """Scalar diagnostics of a state."""
