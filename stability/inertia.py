"""Inertia of symmetric (possibly bordered) matrices from MUMPS LDL^T.

Sylvester's law: the numbers of negative, zero and positive eigenvalues of a
symmetric ``A`` equal those of the block-diagonal ``D`` of ``A = L D L^T``,
which MUMPS reports with its factorisation.  A symmetric bordered matrix
``[[K, C^T], [C, 0]]`` with ``k`` independent constraint rows has ``k``
negative eigenvalues from the border (Haynsworth inertia additivity) plus the
negative eigenvalues of ``K`` restricted to ``C u = 0``; the stability index
is therefore ``n_negative - k``.

In parallel MUMPS must keep the root front (ICNTL(13) = 1): a ScaLAPACK root
does not report its pivots.  Options prefix ``stab_`` (``-stab_pc_...``,
``-stab_mat_mumps_icntl_...``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

DEFAULTS = {
    "ksp_type": "preonly",
    "pc_type": "cholesky",
    "pc_factor_mat_solver_type": "mumps",
    "mat_mumps_icntl_13": "1",
    "mat_mumps_icntl_14": "50",
    "mat_mumps_icntl_24": "1",
}


def apply_defaults(prefix: str) -> None:
    """Write the factorisation defaults under ``prefix`` unless already set."""
    opts = PETSc.Options()
    for key, value in DEFAULTS.items():
        if not opts.hasName(prefix + key):
            opts.setValue(prefix + key, value)


@dataclass(frozen=True)
class Inertia:
    """Counts of negative, zero and positive eigenvalues."""

    negative: int
    zero: int
    positive: int

    def index(self, n_constraints: int) -> int:
        """Stability index ``n_neg = negative - n_constraints`` (0: stable)."""
        return self.negative - n_constraints


class Factorization:
    """A symmetric LDL^T factorisation (MUMPS) kept for solves and inertia.

    Parameters
    ----------
    A
        Symmetric matrix (assembled).
    prefix
        PETSc options prefix of the KSP/PC (default ``stab_``).
    """

    def __init__(self, A: PETSc.Mat, prefix: str = "stab_"):
        apply_defaults(prefix)
        self.ksp = PETSc.KSP().create(comm=A.getComm())
        self.ksp.setOptionsPrefix(prefix)
        self.ksp.setOperators(A)
        self.ksp.setFromOptions()
        self.ksp.setUp()
        pc = self.ksp.getPC()
        self.factor = pc.getFactorMatrix()

    def refactor(self, A: PETSc.Mat) -> None:
        """Factorise new values of ``A``.

        With the same nonzero pattern PETSc keeps the MUMPS analysis (ordering
        and symbolic factorisation) and redoes only the numerical one.
        """
        self.ksp.setOperators(A)
        self.ksp.setUp()
        self.factor = self.ksp.getPC().getFactorMatrix()

    def inertia(self) -> Inertia:
        neg, zero, pos = self.factor.getInertia()
        return Inertia(int(neg), int(zero), int(pos))

    def solve(self, b: PETSc.Vec, x: PETSc.Vec) -> None:
        self.ksp.solve(b, x)

    def solve_columns(self, X: np.ndarray) -> np.ndarray:
        """``A^-1 X`` for the owned rows ``X`` (``n_local x k``) of ``k`` right-hand
        sides at once: one MUMPS solve reads the factors once for all of them,
        several times cheaper per column than ``k`` single solves."""
        comm = self.factor.getComm()
        n_local, n_global = self.factor.getLocalSize()[0], self.factor.getSize()[0]
        size = ((n_local, n_global), (None, X.shape[1]))
        rhs = PETSc.Mat().createDense(size, array=np.asfortranarray(X), comm=comm)
        out = np.zeros((n_local, X.shape[1]), order="F")
        sol = PETSc.Mat().createDense(size, array=out, comm=comm)
        self.factor.matSolve(rhs, sol)
        rhs.destroy()
        sol.destroy()
        return out

    def destroy(self) -> None:
        self.ksp.destroy()


def inertia(A: PETSc.Mat, prefix: str = "stab_") -> Inertia:
    """Inertia of a symmetric matrix from one MUMPS LDL^T factorisation."""
    f = Factorization(A, prefix)
    try:
        return f.inertia()
    finally:
        f.destroy()
