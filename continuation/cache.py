"""The factorisation of the Jacobian in hand, and the point it belongs to.

A continuation step factorises ``J`` at its converged point (for the inertia
and the tangent); the next step's first chord iteration, the eigenvalue
monitor and the location of events reuse that factorisation when they start
from the same point.  This object says, explicitly, which point that is:
every factorisation goes through it, so a stale one is never reused.
"""

from __future__ import annotations

from petsc4py import PETSc

from .bordered import BorderedSolver


class FactorizationCache:
    """``J`` and its factorisation (by a :class:`BorderedSolver`), tagged with a point.

    Parameters
    ----------
    problem
        Object with the problem protocol (:mod:`continuation.protocol`).
    solver
        The bordered solver that owns the factorisation.
    J
        The Jacobian matrix (the problem's pattern).
    """

    def __init__(self, problem, solver: BorderedSolver, J: PETSc.Mat):
        self.problem, self.solver, self.J = problem, solver, J
        self.point = None

    def holds(self, point) -> bool:
        """Whether the factorisation in hand is that of ``J`` at ``point``."""
        return point is not None and self.point is point

    def factor(self, w: PETSc.Vec, mu: float, point=None) -> None:
        """Assemble and factorise ``J(w; mu)``; tag it with ``point`` (None: an
        iterate that no later step can reuse).  Raises ``PETSc.Error`` when the
        factorisation fails (the tag is then cleared)."""
        self.point = None
        self.problem.jacobian(w, mu, self.J)
        self.solver.factor(self.J)
        self.point = point

    def tag(self, point) -> None:
        """The factorisation in hand is that at ``point`` (computed at its state)."""
        self.point = point

    def ensure(self, point) -> None:
        """Make the factorisation in hand that of ``J`` at ``point``."""
        if not self.holds(point):
            self.factor(point.w, point.mu, point)

    def invalidate(self) -> None:
        self.point = None
