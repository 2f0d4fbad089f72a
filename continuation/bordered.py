"""Solution of the bordered systems of pseudo-arc-length continuation.

Every Newton step and every tangent solves

.. math::

    \\begin{pmatrix} J & f \\\\ c^T & d \\end{pmatrix}
    \\begin{pmatrix} x \\\\ \\xi \\end{pmatrix} =
    \\begin{pmatrix} r \\\\ \\rho \\end{pmatrix},

with ``J`` the symmetric tangent, ``f = dF/dmu`` and ``(c, d)`` the row of the
arc-length equation.  Block elimination uses one symmetric factorisation of
``J`` (MUMPS LDL^T, which also yields the inertia): ``J a = r``, ``J b = f``,
``xi = (rho - c.a) / (d - c.b)``, ``x = a - xi b``.  It fails where the Schur
complement ``d - c.b`` is near zero (relative to ``|d| + |c||b|``) or when the
backward error of the result is large (a singular ``J``); the full bordered
matrix, with one more row and column, is then factorised by MUMPS LU.
PETSc options prefixes: ``cont_`` (LDL^T of ``J``) and ``cont_bordered_``.
"""

from __future__ import annotations

import logging

import numpy as np
from petsc4py import PETSc

from stability.inertia import Factorization, Inertia

log = logging.getLogger(__name__)

SCHUR_TOL = 1e-10
BACKWARD_TOL = 1e-8

BORDERED_DEFAULTS = {
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
    "mat_mumps_icntl_14": "50",
}


class BorderedSolver:
    """Block elimination with one factorisation of ``J``, full-matrix fallback.

    Parameters
    ----------
    prefix
        PETSc options prefix of the factorisation of ``J``.
    force_full
        Always solve with the full bordered matrix (for tests).
    """

    def __init__(self, prefix: str = "cont_", force_full: bool = False):
        self.prefix = prefix
        self.force_full = force_full
        self.fac: Factorization | None = None
        self.J: PETSc.Mat | None = None
        self.J_norm = 0.0
        self.n_factorizations = 0
        self.n_fallbacks = 0

    def factor(self, J: PETSc.Mat) -> None:
        """Factorise the (assembled, symmetric) ``J`` for the next solves."""
        if self.fac is None:
            self.fac = Factorization(J, self.prefix)
        else:
            self.fac.refactor(J)
        self.J = J
        self.J_norm = J.norm(PETSc.NormType.INFINITY)
        self.n_factorizations += 1

    def inertia(self) -> Inertia:
        return self.fac.inertia()

    def solve(self, f: PETSc.Vec, c: PETSc.Vec, d: float, r: PETSc.Vec,
              rho: float) -> tuple[PETSc.Vec, float]:
        """``(x, xi)`` of the bordered system with the current ``J``."""
        if not self.force_full:
            out = self._eliminate(f, c, d, r, rho)
            if out is not None:
                return out
        self.n_fallbacks += 1
        log.info("bordered system: full-matrix LU fallback")
        return _solve_full(self.J, f, c, d, r, rho, self.prefix + "bordered_")

    def _eliminate(self, f, c, d, r, rho):
        # both right-hand sides in one solve (the factors are read once); a failed
        # factorisation sends the system to the full-matrix fallback
        try:
            ab = self.fac.solve_columns(np.column_stack([r.getArray(readonly=True),
                                                         f.getArray(readonly=True)]))
        except PETSc.Error:
            return None
        a = r.duplicate()
        b = f.duplicate()
        a.getArray()[:] = ab[:, 0]
        b.getArray()[:] = ab[:, 1]
        cb, ca = c.dot(b), c.dot(a)
        s = d - cb
        if not (np.isfinite(s) and np.isfinite(ca)) or abs(s) <= SCHUR_TOL * (
                abs(d) + c.norm() * b.norm()):
            return None
        xi = (rho - ca) / s
        a.axpy(-xi, b)
        # backward error of the block solution in the first block row
        res = r.duplicate()
        self.J.mult(a, res)
        res.axpy(xi, f)
        res.axpy(-1.0, r)
        scale = self.J_norm * a.norm(PETSc.NormType.INFINITY) + abs(xi) * f.norm(
            PETSc.NormType.INFINITY) + r.norm(PETSc.NormType.INFINITY)
        err = res.norm(PETSc.NormType.INFINITY)
        for v in (b, res):
            v.destroy()
        if not np.isfinite(err) or err > BACKWARD_TOL * scale:
            a.destroy()
            return None
        return a, float(xi)

    def destroy(self) -> None:
        if self.fac is not None:
            self.fac.destroy()
            self.fac = None


def bordered_matrix(J: PETSc.Mat, f: PETSc.Vec, c: PETSc.Vec, d: float) -> PETSc.Mat:
    """The ``(n + 1) x (n + 1)`` matrix ``[[J, f], [c^T, d]]``.

    The extra row and column belong to the last rank; ``c`` is gathered there
    (the row is dense).
    """
    comm = J.getComm()
    mpi = comm.tompi4py()
    last = mpi.rank == mpi.size - 1
    n = J.getSize()[0]
    rstart, rend = J.getOwnershipRange()
    ai, aj, av = J.getValuesCSR()
    nloc = rend - rstart
    row_nnz = np.diff(ai) + 1
    ia = np.concatenate(([0], np.cumsum(row_nnz))).astype(PETSc.IntType)
    ends = ia[1:] - 1
    mask = np.ones(ia[-1], dtype=bool)
    mask[ends] = False
    ja = np.empty(ia[-1], dtype=PETSc.IntType)
    va = np.empty(ia[-1], dtype=PETSc.ScalarType)
    ja[mask], va[mask] = aj, av
    ja[ends], va[ends] = n, f.getArray(readonly=True)
    c_parts = mpi.gather(np.array(c.getArray(readonly=True)), root=mpi.size - 1)
    if last:
        row = np.concatenate(c_parts + [np.array([d])])
        ia = np.concatenate((ia, [ia[-1] + n + 1])).astype(PETSc.IntType)
        ja = np.concatenate((ja, np.arange(n + 1, dtype=PETSc.IntType)))
        va = np.concatenate((va, row))
    m = nloc + (1 if last else 0)
    return PETSc.Mat().createAIJ(size=((m, n + 1), (m, n + 1)), csr=(ia, ja, va), comm=comm)


def _solve_full(J, f, c, d, r, rho, prefix):
    opts = PETSc.Options()
    for key, value in BORDERED_DEFAULTS.items():
        if not opts.hasName(prefix + key):
            opts.setValue(prefix + key, value)
    A = bordered_matrix(J, f, c, d)
    mpi = J.getComm().tompi4py()
    last = mpi.rank == mpi.size - 1
    rhs, sol = A.createVecs()
    arr = rhs.getArray()
    arr[: r.getLocalSize()] = r.getArray(readonly=True)
    if last:
        arr[-1] = rho
    ksp = PETSc.KSP().create(comm=J.getComm())
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(A)
    ksp.setFromOptions()
    ksp.solve(rhs, sol)
    x = r.duplicate()
    sarr = sol.getArray(readonly=True)
    x.getArray()[:] = sarr[: r.getLocalSize()]
    xi = mpi.bcast(float(sarr[-1]) if last else None, root=mpi.size - 1)
    for obj in (ksp, A, rhs, sol):
        obj.destroy()
    return x, xi
