"""Static equilibrium by Newton's method (PETSc SNES, options prefix ``pshell_``).

The default linear solver is one MUMPS LDL^T factorisation of the symmetric
(indefinite, bordered) tangent per Newton iteration; everything can be
changed from the command line (``-pshell_snes_rtol``, ``-pshell_ksp_type``...).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from petsc4py import PETSc

from pshell.options import apply_petsc_defaults

log = logging.getLogger(__name__)


@dataclass
class NewtonResult:
    converged: bool
    reason: int
    iterations: int
    residual_norm: float


def solve_static(problem, mu: float, w: PETSc.Vec | None = None,
                 prefix: str = "pshell_") -> tuple[PETSc.Vec, NewtonResult]:
    """Solve ``F(w; mu) = 0`` from the initial guess ``w`` (zero if None)."""
    apply_petsc_defaults(prefix)
    if w is None:
        w = problem.create_vec()
    J = problem.create_matrix()
    F = problem.create_vec()
    snes = PETSc.SNES().create(comm=w.getComm())
    snes.setOptionsPrefix(prefix)

    def residual(_snes, x, f):
        problem.residual(x, mu, f)

    def jacobian(_snes, x, A, P):
        problem.jacobian(x, mu, P)

    snes.setFunction(residual, F)
    snes.setJacobian(jacobian, J, J)
    snes.setFromOptions()
    snes.solve(None, w)
    reason = snes.getConvergedReason()
    res = NewtonResult(converged=reason > 0, reason=int(reason),
                       iterations=int(snes.getIterationNumber()),
                       residual_norm=float(snes.getFunctionNorm()))
    log.info("Newton: reason %d after %d iterations, |F| = %.3e", res.reason,
             res.iterations, res.residual_norm)
    snes.destroy()
    J.destroy()
    F.destroy()
    return w, res
