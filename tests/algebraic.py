"""Small algebraic problems with known folds and branch points (problem protocol).

Each is the gradient system of an energy ``E(x; mu)`` (symmetric Jacobian),
distributed over PETSc.COMM_WORLD like the shell so that the continuation runs
unchanged in parallel; the functions are evaluated on the gathered state.
"""

from __future__ import annotations

import math

import numpy as np
from petsc4py import PETSc


class DenseProblem:
    """``F(x; mu)``, ``J``, ``F_mu`` from numpy callables on the whole state."""

    parameter_name = "mu"

    def __init__(self, f, jac, fmu, n, n_constraints=0, mu_scale=1.0, weights=None,
                 b_diag=None):
        self.f, self.jac, self.fmu, self.n = f, jac, fmu, n
        self.n_constraints = n_constraints
        self.mu_scale = mu_scale
        self._weights = np.ones(n) if weights is None else np.asarray(weights, float)
        self._b = b_diag
        self.comm = PETSc.COMM_WORLD

    def create_vec(self):
        v = PETSc.Vec().createMPI(self.n, comm=self.comm)
        v.set(0.0)
        return v

    def create_matrix(self):
        A = PETSc.Mat().createAIJ((self.n, self.n), nnz=(self.n, self.n), comm=self.comm)
        A.setUp()
        return A

    def gather(self, v) -> np.ndarray:
        return np.concatenate(self.comm.tompi4py().allgather(v.getArray(readonly=True).copy()))

    def _set(self, out, full):
        lo, hi = out.getOwnershipRange()
        out.getArray()[:] = full[lo:hi]

    def residual(self, w, mu, out):
        self._set(out, self.f(self.gather(w), mu))

    def dF_dmu(self, w, mu, out):
        self._set(out, self.fmu(self.gather(w), mu))

    def jacobian(self, w, mu, J):
        M = self.jac(self.gather(w), mu)
        lo, hi = J.getOwnershipRange()
        J.zeroEntries()
        J.setValues(np.arange(lo, hi, dtype=PETSc.IntType), np.arange(self.n, dtype=PETSc.IntType),
                    M[lo:hi])
        J.assemble()

    def weights(self, out):
        self._set(out, self._weights)

    def inner(self, a, b):
        return float(np.dot(self.gather(a) * self._weights, self.gather(b)))

    def stability_b(self):
        if self._b is None:
            return None
        B = self.create_matrix()
        lo, hi = B.getOwnershipRange()
        for i in range(lo, hi):
            B.setValue(i, i, self._b[i])
        B.assemble()
        return B

    def gather_natural(self, v) -> np.ndarray | None:
        full = self.gather(v)
        return full if self.comm.tompi4py().rank == 0 else None

    def scatter_natural(self, arr):
        return self.vec(self.comm.tompi4py().bcast(arr, root=0))

    def observe(self, w, mu):
        x = self.gather(w)
        return {f"x{i}": float(v) for i, v in enumerate(x)}

    def vec(self, values):
        v = self.create_vec()
        self._set(v, np.asarray(values, float))
        return v


def fold() -> DenseProblem:
    """``x^2 + mu = 0`` padded with a stiff second unknown ``y`` (``2y = 0``):
    energy ``x^3/3 + mu x + y^2``; fold at ``mu = 0``, ``x = 0``."""
    return DenseProblem(lambda x, mu: np.array([x[0] ** 2 + mu, 2 * x[1]]),
                        lambda x, mu: np.array([[2 * x[0], 0.0], [0.0, 2.0]]),
                        lambda x, mu: np.array([1.0, 0.0]), 2)


def pitchfork() -> DenseProblem:
    """``mu x - x^3 = 0`` (energy ``-(mu x^2/2 - x^4/4)``, sign so that
    ``J = 3x^2 - mu``) with a stiff second unknown: branch point at ``mu = 0``,
    nontrivial branches ``x = +-sqrt(mu)``."""
    return DenseProblem(lambda x, mu: np.array([x[0] ** 3 - mu * x[0], 2 * x[1]]),
                        lambda x, mu: np.array([[3 * x[0] ** 2 - mu, 0.0], [0.0, 2.0]]),
                        lambda x, mu: np.array([-x[0], 0.0]), 2)



def transcritical() -> DenseProblem:
    """``x^2 - mu x = 0`` (energy ``x^3/3 - mu x^2/2``, ``J = 2x - mu``) with a stiff
    second unknown: branch point at ``mu = 0``, where the trivial branch ``x = 0``
    (stable for ``mu < 0``) crosses ``x = mu`` (stable for ``mu > 0``); reduced
    equation along ``zeta = (+-1, 0)``: ``b1 = -1``, ``b2 = +-2``, ``b3 = 0``."""
    return DenseProblem(lambda x, mu: np.array([x[0] ** 2 - mu * x[0], 2 * x[1]]),
                        lambda x, mu: np.array([[2 * x[0] - mu, 0.0], [0.0, 2.0]]),
                        lambda x, mu: np.array([-x[0], 0.0]), 2)

def _root(mu: float) -> float:
    return math.sqrt(1.0 - mu) if mu < 1.0 else math.nan


def branch_end() -> DenseProblem:
    """``x = sqrt(1 - mu)`` (energy ``x^2/2 - x sqrt(1 - mu) + y^2``, ``J`` constant)
    with a stiff second unknown: a branch that ends at ``(x, mu) = (0, 1)``; beyond
    it (``mu > 1``) the residual is not finite, and no arc-length step from a point
    closer to the end than the step has a solution."""
    return DenseProblem(lambda x, mu: np.array([x[0] - _root(mu), 2 * x[1]]),
                        lambda x, mu: np.array([[1.0, 0.0], [0.0, 2.0]]),
                        lambda x, mu: np.array([0.5 / _root(mu), 0.0]), 2)


TRUSS = {"a": 1.0, "b": 0.3, "EA": 1.0}


def truss_limit_load(a=TRUSS["a"], b=TRUSS["b"], EA=TRUSS["EA"]) -> float:
    """Limit load of the two-bar (von Mises) truss: with ``y`` the apex height,
    ``P(y) = 2 EA y (1/l - 1/l0)``, ``l = sqrt(a^2 + y^2)``; ``dP/dy = 0`` at
    ``l^3 = a^2 l0``."""
    l0 = np.hypot(a, b)
    ls = (a * a * l0) ** (1.0 / 3.0)
    ys = np.sqrt(ls * ls - a * a)
    return 2 * EA * ys * (1 / ls - 1 / l0)


def truss(a=TRUSS["a"], b=TRUSS["b"], EA=TRUSS["EA"]) -> DenseProblem:
    """Two bars from ``(-a, 0)`` and ``(a, 0)`` to an apex at ``(0, b)``, apex
    displacement ``(u, v)``, downward load ``P`` (the parameter):
    ``E = sum_i EA/(2 l0) (l_i - l0)^2 + P v``."""
    l0 = np.hypot(a, b)
    k = EA / l0

    def geom(x):
        d = np.array([[a + x[0], b + x[1]], [-(a - x[0]), b + x[1]]])  # bar vectors
        ln = np.linalg.norm(d, axis=1)
        return d, ln

    def f(x, P):
        d, ln = geom(x)
        g = (k * (ln - l0) / ln)[:, None] * d
        return g.sum(axis=0) + np.array([0.0, P])

    def jac(x, P):
        d, ln = geom(x)
        H = np.zeros((2, 2))
        for di, li in zip(d, ln, strict=True):
            e = di / li
            H += k * (np.outer(e, e) + (li - l0) / li * (np.eye(2) - np.outer(e, e)))
        return H

    return DenseProblem(f, jac, lambda x, P: np.array([0.0, 1.0]), 2, mu_scale=0.01)


def double_pitchfork() -> DenseProblem:
    """Two equal modes and a constraint: unknowns ``(x1, x2, x3, lam)`` with
    ``E = -mu r^2/2 + r^4/4 + x3^2/2 + x1 x3 / 10``, ``r^2 = x1^2 + x2^2``,
    and the constraint ``x3 = 0`` (multiplier ``lam``).  The constrained
    Hessian at ``x = 0`` is ``-mu I_2``: a double eigenvalue crossing zero at
    ``mu = 0`` (multiplicity 2)."""

    def f(x, mu):
        r2 = x[0] ** 2 + x[1] ** 2
        return np.array([(r2 - mu) * x[0] + x[2] / 10, (r2 - mu) * x[1],
                         x[2] + x[0] / 10 + x[3], x[2]])

    def jac(x, mu):
        r2 = x[0] ** 2 + x[1] ** 2
        return np.array([[r2 - mu + 2 * x[0] ** 2, 2 * x[0] * x[1], 0.1, 0.0],
                         [2 * x[0] * x[1], r2 - mu + 2 * x[1] ** 2, 0.0, 0.0],
                         [0.1, 0.0, 1.0, 1.0],
                         [0.0, 0.0, 1.0, 0.0]])

    return DenseProblem(f, jac, lambda x, mu: np.array([-x[0], -x[1], 0.0, 0.0]), 4,
                        n_constraints=1, weights=[1, 1, 1, 0], b_diag=[1, 1, 1, 0])


class EnergyProblem(DenseProblem):
    """A :class:`DenseProblem` that also knows its stored energy ``E(x)``
    (what the stable-path driver minimises)."""

    def __init__(self, energy, *args, **kw):
        super().__init__(*args, **kw)
        self._energy = energy

    def energy(self, w, mu):
        return float(self._energy(self.gather(w)))


def snap_spring(k=0.5) -> EnergyProblem:
    """A bistable element ``x^4/4 - x^2/2`` in series with a spring ``k`` whose
    far end ``y`` is prescribed (``y = mu``, multiplier ``lam``): unknowns
    ``(x, y, lam)``, ``E = k/2 (y - x)^2 + x^4/4 - x^2/2``.  Equilibria
    ``y = x + (x^3 - x)/k``; for ``k < 1`` stable while ``3 x^2 > 1 - k``: rising
    from the left well the branch ends at the fold ``x* = -sqrt((1 - k)/3)``,
    ``y* = x* + (x*^3 - x*)/k``, and the system snaps to the right well, to
    ``x = -2 x*`` (the other root of ``x + (x^3 - x)/k = y*``)."""

    def energy(x):
        return 0.5 * k * (x[1] - x[0]) ** 2 + x[0] ** 4 / 4 - x[0] ** 2 / 2

    def f(x, mu):
        return np.array([-k * (x[1] - x[0]) + x[0] ** 3 - x[0], k * (x[1] - x[0]) + x[2],
                         x[1] - mu])

    def jac(x, mu):
        return np.array([[k + 3 * x[0] ** 2 - 1, -k, 0.0], [-k, k, 1.0], [0.0, 1.0, 0.0]])

    return EnergyProblem(energy, f, jac, lambda x, mu: np.array([0.0, 0.0, -1.0]), 3,
                         n_constraints=1, weights=[1, 1, 0], b_diag=[1, 1, 0])


def subcritical() -> EnergyProblem:
    """A subcritical pitchfork under a prescribed ``y = mu``: unknowns
    ``(x, y, lam)``, ``E = (1 - y) x^2/2 - x^4/4 + x^6/6 + y^2/2``.  ``x = 0`` is
    stable for ``mu < 1`` and loses stability at the branch point ``mu = 1``;
    there the system jumps to ``x^2 = (1 + sqrt(1 - 4 (1 - mu)))/2 = 1``
    (energy ``-1/12 + 1/2``, below ``1/2`` of ``x = 0``)."""

    def energy(x):
        return (1 - x[1]) * x[0] ** 2 / 2 - x[0] ** 4 / 4 + x[0] ** 6 / 6 + x[1] ** 2 / 2

    def f(x, mu):
        return np.array([(1 - x[1]) * x[0] - x[0] ** 3 + x[0] ** 5,
                         -x[0] ** 2 / 2 + x[1] + x[2], x[1] - mu])

    def jac(x, mu):
        return np.array([[1 - x[1] - 3 * x[0] ** 2 + 5 * x[0] ** 4, -x[0], 0.0],
                         [-x[0], 1.0, 1.0], [0.0, 1.0, 0.0]])

    return EnergyProblem(energy, f, jac, lambda x, mu: np.array([0.0, 0.0, -1.0]), 3,
                         n_constraints=1, weights=[1, 1, 0], b_diag=[1, 1, 0])


def saddle_valley() -> EnergyProblem:
    """A valley that leads to a saddle: unknowns ``(x, z, y, lam)`` with ``y = mu``
    prescribed and ``E = (x - 2)^2/2 + (1 - x) z^2/2 + z^4/4 + y^2/2``.  On the
    line ``z = 0`` (which the gradient keeps) ``E`` is least at ``x = 2``, a saddle
    (``E_zz = -1``); the minima are ``x = 3, z = +-sqrt(2)`` (``E = -1/2 + y^2/2``)."""

    def energy(x):
        return ((x[0] - 2) ** 2 / 2 + (1 - x[0]) * x[1] ** 2 / 2 + x[1] ** 4 / 4
                + x[2] ** 2 / 2)

    def f(x, mu):
        return np.array([x[0] - 2 - x[1] ** 2 / 2, (1 - x[0]) * x[1] + x[1] ** 3,
                         x[2] + x[3], x[2] - mu])

    def jac(x, mu):
        return np.array([[1.0, -x[1], 0.0, 0.0], [-x[1], 1 - x[0] + 3 * x[1] ** 2, 0.0, 0.0],
                         [0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 1.0, 0.0]])

    return EnergyProblem(energy, f, jac, lambda x, mu: np.array([0.0, 0.0, 0.0, -1.0]), 4,
                         n_constraints=1, weights=[1, 1, 1, 0], b_diag=[1, 1, 1, 0])


def newton_cycle() -> EnergyProblem:
    """A one-well energy on which Newton cycles: unknowns ``(x, y, lam)`` with
    ``y = mu`` prescribed and ``E = x^4/4 - x^2 + 2 x + y^2/2``.  The minimum is the
    real root of ``x^3 - 2 x + 2`` (x = -1.7693); Newton from ``x = 0`` goes to
    ``x = 1`` and back to 0 for ever (corrections of length 1)."""

    def energy(x):
        return x[0] ** 4 / 4 - x[0] ** 2 + 2 * x[0] + x[1] ** 2 / 2

    def f(x, mu):
        return np.array([x[0] ** 3 - 2 * x[0] + 2, x[1] + x[2], x[1] - mu])

    def jac(x, mu):
        return np.array([[3 * x[0] ** 2 - 2, 0.0, 0.0], [0.0, 1.0, 1.0], [0.0, 1.0, 0.0]])

    return EnergyProblem(energy, f, jac, lambda x, mu: np.array([0.0, 0.0, -1.0]), 3,
                         n_constraints=1, weights=[1, 1, 0], b_diag=[1, 1, 0])


def soft_valley(eps=1e-4) -> EnergyProblem:
    """A quadratic well with one soft direction: unknowns ``(x, z, y, lam)`` with
    ``y = mu`` prescribed and ``E = (x - 2)^2/2 + eps z^2/2 + y^2/2``; the minimum is
    ``x = 2, z = 0``.  A shifted Newton step ``(J + c B) dw = -F`` shrinks ``z`` only by
    ``c / (eps + c)``: a descent whose shift stays well above ``eps`` crawls (the soft
    modes of a thin shell after a small snap)."""

    def energy(x):
        return (x[0] - 2) ** 2 / 2 + eps * x[1] ** 2 / 2 + x[2] ** 2 / 2

    def f(x, mu):
        return np.array([x[0] - 2, eps * x[1], x[2] + x[3], x[2] - mu])

    def jac(x, mu):
        return np.array([[1.0, 0.0, 0.0, 0.0], [0.0, eps, 0.0, 0.0],
                         [0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 1.0, 0.0]])

    return EnergyProblem(energy, f, jac, lambda x, mu: np.array([0.0, 0.0, 0.0, -1.0]), 4,
                         n_constraints=1, weights=[1, 1, 1, 0], b_diag=[1, 1, 1, 0])
