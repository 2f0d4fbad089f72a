"""Eigenvalues nearest 0 along a path of slowly changing matrices, by a
warm-started block shift-and-invert Lanczos (Rayleigh-Ritz) iteration.

Problem: ``A x = lam B x`` with ``A`` symmetric (indefinite allowed: past a
fold of a path), ``B = diag(1 on the unknowns, 0 on the constraint rows)``
(``None``: the identity) and ``A`` factorised already (the tangent whose
inertia a continuation step needs).  Wanted: the ``nev`` eigenvalues of
smallest modulus, the signed test functions of a path.

Method.  ``T = A^-1 B`` is self-adjoint in the ``B`` inner product, and on the
constrained space (``x`` zero on the constraint rows and in ``null(C)`` of
the bordered ``A = [[K, C^T], [C, 0]]``) it is the inverse of the constrained
operator, ``mu = 1 / lam``.  A Euclidean-orthonormal basis ``V`` of that space
and ``T V`` (kept: one multi-right-hand-side MUMPS solve per new block, several
times cheaper per vector than single solves) give the Ritz pairs of ``T`` from
the symmetric ``H = V^T T V``; the wanted ones have the largest ``|mu|``.  The
residuals ``r_i = T x_i - mu_i x_i`` cost no solve, and appending them to
``V`` makes the basis a block Krylov space of ``T``.  Convergence
``rho_i = ||r_i|| / |mu_i| <= tol``, the relative residual that SLEPc's
shift-and-invert Krylov-Schur also tests.  The tracked block (``nev`` plus
``guard`` Ritz vectors) is kept between calls: along a path the spectrum near
0 moves little from one point to the next, so the previous block is an
excellent start for all the wanted vectors at once (a single-vector Krylov
method starts from one vector).

A few block iterations suffice while the wanted values are well separated
relative to their change along the path; in a dense spectrum (dozens of values
approaching 0 together before a collapse) a block Krylov space of low degree
cannot separate them, and the caller should hand over to a single-vector
Krylov method (:func:`stability.eigen.nearest_eigenvalues`, started from
:meth:`NearestTracker.start_vector`) once ``max_it`` iterations did not
converge: that is why the default ``max_it`` is small.

Options (prefix ``stab_``): ``-stab_track_guard`` (extra tracked vectors,
default 3), ``-stab_track_max_it`` (block iterations, 8).
"""

from __future__ import annotations

import logging

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from .block import Pencil, orthonormalize
from .eigen import EigenResult
from .inertia import Factorization

log = logging.getLogger(__name__)

TRACK_DEFAULTS = {"track_guard": 3, "track_max_it": 8}


def free_rows(B: PETSc.Mat | None, A: PETSc.Mat, n_constraints: int) -> np.ndarray:
    """Owned rows of the unknowns (a boolean mask over ``A``'s owned rows) if ``B``
    is ``diag(1, 0)`` with ``n_constraints`` zeros, or ``None`` (the identity) for a
    problem without constraints; raises ``ValueError`` otherwise."""
    if B is None:
        if n_constraints:
            raise ValueError("B = None (the identity) but the problem has constraint rows")
        return np.ones(A.getLocalSize()[0], bool)
    d = B.getDiagonal()
    diag = d.getArray().copy()
    d.destroy()
    free = diag != 0.0
    mpi = A.getComm().tompi4py()
    zeros = mpi.allreduce(int(np.sum(~free)))
    # B restricted to its diagonal: B x = x on the free rows needs exactly these entries
    offdiag = B.norm(PETSc.NormType.FROBENIUS) ** 2 - mpi.allreduce(float(diag @ diag))
    ones = mpi.allreduce(bool(np.all(diag[free] == 1.0)), op=MPI.LAND)
    if zeros != n_constraints or not ones or offdiag > 1e-12 * max(1.0, float(np.sum(free))):
        raise ValueError("the tracked eigensolver needs B = diag(1 on the unknowns, "
                         "0 on the constraint rows)")
    return free


class NearestTracker:
    """The ``nev`` eigenpairs of ``A x = lam B x`` nearest 0, warm-started from the
    block of the previous call.

    Parameters
    ----------
    nev
        Number of eigenvalues wanted.
    tol
        Relative residual ``||A^-1 B x - mu x|| / |mu|`` of each wanted pair.
    seed
        Seed of the random block of the first call.
    prefix
        Options prefix of ``-{prefix}track_guard`` and ``-{prefix}track_max_it``.
    """

    def __init__(self, nev: int, tol: float = 1e-6, seed: int = 0, prefix: str = "stab_"):
        if nev < 1:
            raise ValueError(f"nev = {nev}: at least one eigenvalue is needed")
        opts = PETSc.Options(prefix)
        self.nev, self.tol, self.seed = int(nev), float(tol), int(seed)
        self.guard = opts.getInt("track_guard", TRACK_DEFAULTS["track_guard"])
        self.max_it = opts.getInt("track_max_it", TRACK_DEFAULTS["track_max_it"])
        if self.guard < 0 or self.max_it < 1:
            raise ValueError(f"-{prefix}track_guard must be >= 0 and -{prefix}track_max_it "
                             f">= 1 (got {self.guard}, {self.max_it})")
        self.block: np.ndarray | None = None  # owned rows of the tracked Ritz vectors
        self.n_solves = 0
        self._calls = 0

    def reset(self) -> None:
        """Forget the tracked block: the next call starts from random vectors."""
        self.block = None

    def start_vector(self, A: PETSc.Mat) -> PETSc.Vec | None:
        """The sum of the ``nev`` leading tracked vectors, a single starting vector
        rich in all the wanted directions (``None`` before the first call)."""
        if self.block is None:
            return None
        v = A.createVecs("right")
        v.getArray()[:] = self.block[:, :self.nev].sum(axis=1)
        return v

    def solve(self, A: PETSc.Mat, B: PETSc.Mat | None, factorization: Factorization,
              free: np.ndarray) -> EigenResult:
        """Eigenpairs nearest 0 of ``A x = lam B x``, ``factorization`` being that of ``A``.

        ``free``: the owned rows of the unknowns (from :func:`free_rows`).
        Returns the values by increasing ``|lam|`` with unit-norm eigenvectors
        (zero on the constraint rows); an empty result if the iteration did
        not converge within ``max_it`` block iterations.
        """
        P = Pencil(A, B, free, factorization)
        size = self.nev + self.guard
        if self.block is not None and self.block.shape[0] == P.n_local:
            W = self.block
        else:
            rng = np.random.default_rng([self.seed, self._calls, P.mpi.rank])
            W = rng.standard_normal((P.n_local, size))
            W[~P.free] = 0.0
        self._calls += 1
        max_basis = max(8 * size, size + 96)
        V = np.zeros((P.n_local, 0), order="F")
        TV = np.zeros((P.n_local, 0), order="F")
        H = np.zeros((0, 0))
        done = False
        mu = rho = np.zeros(0)
        X = np.zeros((P.n_local, 0))
        for it in range(self.max_it):
            Wn = orthonormalize(P, V, W)
            if Wn.shape[1] == 0:
                # nothing new: the space is invariant under T, its Ritz pairs exact
                done = V.shape[1] > 0
                break
            # B W = W on the basis (zero on the constraint rows)
            TW = P.solve(Wn, Wn)
            H = P.extend_gram(H, V, Wn, TW)
            V = np.asfortranarray(np.hstack([V, Wn]))
            TV = np.asfortranarray(np.hstack([TV, TW]))
            mu_all, Y = P.on_root(_ritz, H)
            track = min(size, len(mu_all))
            mu = mu_all[:track]
            X = np.asfortranarray(V @ Y[:, :track])
            R = TV @ Y[:, :track] - X * mu
            rho = P.norms(R) / np.abs(mu)
            log.debug("track it %d: basis %d, rho_max(wanted) %.3g", it, V.shape[1],
                      rho[:self.nev].max())
            if track >= self.nev and np.all(rho[:self.nev] <= self.tol):
                done = True
                break
            W = R[:, rho > self.tol]
            if V.shape[1] + W.shape[1] > max_basis:
                # restart on the leading Ritz vectors: V Y stays orthonormal, H diagonal
                keep = min(2 * size, len(mu_all))
                V = np.asfortranarray(V @ Y[:, :keep])
                TV = np.asfortranarray(TV @ Y[:, :keep])
                H = np.diag(mu_all[:keep])
        self.n_solves += P.n_solves
        if not done:
            # the block is kept: the best start there is for whatever solver comes next
            log.debug("tracked eigensolver: not converged after %d block iterations", it + 1)
            self.block = X if X.shape[1] else None
            return EigenResult(values=np.zeros(0), vectors=[], residuals=np.zeros(0))
        self.block = X
        n = min(self.nev, len(mu))
        lam = 1.0 / mu[:n]
        vectors = []
        for i in range(n):
            v = A.createVecs("right")
            v.getArray()[:] = X[:, i]
            vectors.append(v)
        log.debug("tracked eigensolver: %d solves in %d block iterations", P.n_solves, it + 1)
        return EigenResult(values=lam, vectors=vectors, residuals=rho[:n].copy())


def _ritz(H: np.ndarray):
    """Eigenpairs of the symmetric ``H`` by decreasing modulus."""
    mu, Y = np.linalg.eigh(0.5 * (H + H.T))
    order = np.argsort(-np.abs(mu), kind="stable")
    return mu[order], Y[:, order]
