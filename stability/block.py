"""Lowest positive eigenvalues of a definite pencil by block shift-and-invert
Rayleigh-Ritz.

Problem: ``A x = lam B x`` with ``A`` symmetric and positive definite on the
free space, ``B`` symmetric (possibly indefinite) and zero on the constraint
rows.  The bordered form ``A = [[K, C^T], [C, 0]]`` of constrained problems is
the intended case: the free space is ``{(u, 0) : C u = 0}``, on which
``x^T A x = u^T K u > 0``.  Wanted: the ``nev`` smallest positive ``lam``
(whole clusters), e.g. the classical buckling pressures of ``K0 phi = p (-K_G)
phi``, whose spectrum near the lowest value is very dense.

Method (a block Davidson method whose expansion is an exact shift-and-invert
solve).  A basis ``V`` (Euclidean-orthonormal, zero on constraint rows) holds
the search space; Rayleigh-Ritz on the pencil itself, ``(V^T B V) y = mu
(V^T A V) y`` with ``mu = 1 / lam``, gives Ritz values that bound the true
ones from the right side (Cauchy interlacing for a definite pencil: the
``i``-th smallest positive Ritz value is >= the ``i``-th eigenvalue).  Each
iteration applies ``T = (A - sigma B)^-1 B`` to all unconverged Ritz vectors
``x_i`` *at once* (one MUMPS solve with a block of right-hand sides, several
times cheaper per vector than single solves) and appends the orthogonalised
results.  Convergence: ``rho_i = ||T x_i - theta_i x_i|| / (|theta_i|
||x_i||) <= tol`` with ``theta_i = 1 / (lam_i - sigma)``, i.e. the residual
``A x - lam B x`` measured through ``(A - sigma B)^-1``.  Because Rayleigh-
Ritz uses the exact pencil, the shift only sets the speed, never the answer.

Shift strategy: stage 1 iterates with blocks of ``block_stage1_size`` vectors
on the factorisation of ``A`` itself (``sigma = 0``, already there) until the
lowest Ritz value changes by less than ``block_stage1_tol``; then ``sigma`` is
set just below that estimate and ``A - sigma B`` is refactorised *in place*
(same pattern: MUMPS keeps its analysis), so the wanted eigenvalues become the
well separated, dominant ones of ``T``.  When they spread widely (a continuous
spectrum) and the slowest residual would need more than ``SLOW_ITERATIONS``
further iterations, the shift moves into a gap between clusters among the
unconverged ones (at most ``MAX_SHIFTS`` times), never onto a multiple
eigenvalue.  A tracked block that cuts a cluster of Ritz values is widened to
the whole cluster: inside a tight cluster single vectors do not converge.

Clusters and verification: a request for ``nev`` values that cuts a cluster
(relative spread ``cluster_tol``) is extended to the whole cluster, which is
closed when the next Ritz value lies outside it, converged or at least with
its error well inside the gap (``rho^2 <= GAP_SHARE * gap``).  Then
Sylvester's law checks that nothing was missed: with ``s`` in the gap after
the last returned cluster, the number of negative pivots of ``A - s B``
minus the constraint rows counts the eigenvalues in ``(0, s)`` (``A`` being
positive definite on the free space); more than returned means missed
copies, and the iteration goes on with the shift at ``s``.

Options (prefix ``stab_``): ``-stab_block_tol`` (default 1e-6),
``-stab_block_max_it`` (100), ``-stab_block_guard`` (0.25: extra tracked
vectors as a share of ``nev``, at least 8), ``-stab_block_stage1_size`` (12),
``-stab_block_stage1_tol`` (1e-3), ``-stab_block_stage1_max_it`` (40), and the
factorisation options of :mod:`stability.inertia` under ``-stab_st_``.
"""

from __future__ import annotations

import logging

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from .eigen import EigenResult, cluster_bounds
from .inertia import Factorization

log = logging.getLogger(__name__)

BLOCK_DEFAULTS = {"block_tol": 1e-6, "block_max_it": 100, "block_guard": 0.25,
                  "block_stage1_size": 12,
                  "block_stage1_tol": 1e-3, "block_stage1_max_it": 40}
# shift placed this far (relative) below the stage-1 estimate of the lowest value
SHIFT_MARGIN = 2e-3
# the Ritz value after the last cluster only has to show where the gap is: with
# rho^2 below this share of the relative gap its value error is well inside the gap,
# and the inertia check confirms it
GAP_SHARE = 0.1
# re-shift (at most MAX_SHIFTS times) when the slowest wanted residual, at its present
# rate, would need more than SLOW_ITERATIONS further iterations
SLOW_ITERATIONS = 8
MAX_SHIFTS = 6
# a Ritz value within this (relative) distance of a converged one stays converged
LOCK_TOL = 1e-10


def _option(prefix: str, key: str):
    opts = PETSc.Options(prefix)
    default = BLOCK_DEFAULTS[key]
    if isinstance(default, int):
        return opts.getInt(key, default)
    return opts.getReal(key, default)


class Pencil:
    """Distributed block operations on the free rows of ``A``, ``B`` and ``T``."""

    def __init__(self, A: PETSc.Mat, B: PETSc.Mat, free: np.ndarray | None,
                 factorization: Factorization):
        self.A, self.B, self.fac = A, B, factorization
        self.comm = A.getComm()
        self.mpi = self.comm.tompi4py()
        self.n_local, self.n_global = A.getLocalSize()[0], A.getSize()[0]
        self.free = (np.ones(self.n_local, bool) if free is None
                     else np.asarray(free, dtype=bool))
        self.n_solves = 0
        self._constraint_rows()

    def _constraint_rows(self) -> None:
        """``C`` restricted to the owned free columns, from the constraint rows of ``A``.

        Rounding leaves the computed vectors in ``null(C)`` only to ``eps``
        relative to their size; differences of nearly equal vectors (residuals,
        orthogonalised remainders) then leave it by ``eps / |difference|``, and
        on the rigid-body directions ``A`` is singular.  Projecting the new
        basis vectors back keeps the Rayleigh-Ritz problem definite.
        """
        r0, r1 = self.A.getOwnershipRange()
        rows = np.concatenate(self.mpi.allgather(np.arange(r0, r1)[~self.free]))
        owners = np.concatenate(self.mpi.allgather(np.full(int(np.sum(~self.free)),
                                                            self.mpi.rank)))
        C = np.zeros((len(rows), self.n_local))
        for k, (row, owner) in enumerate(zip(rows, owners, strict=True)):
            entries = self.A.getRow(int(row)) if owner == self.mpi.rank else None
            cols, vals = self.mpi.bcast(entries, root=int(owner))
            mine = (cols >= r0) & (cols < r1)
            C[k, cols[mine] - r0] = vals[mine]
        C[:, ~self.free] = 0.0
        self.C = C
        if len(rows):
            G = np.ascontiguousarray(C @ C.T)
            self.mpi.Allreduce(MPI.IN_PLACE, G, op=MPI.SUM)
            self.CG = np.linalg.inv(G)

    def project(self, X: np.ndarray) -> np.ndarray:
        """Euclidean projection of the columns of ``X`` onto ``null(C)``."""
        if len(self.C):
            X -= self.C.T @ (self.CG @ self.gram(self.C.T, X))
        return X

    def dense(self, X: np.ndarray) -> PETSc.Mat:
        X = np.asfortranarray(X)
        return PETSc.Mat().createDense(((self.n_local, self.n_global), (None, X.shape[1])),
                                       array=X, comm=self.comm)

    def product(self, M: PETSc.Mat, X: np.ndarray) -> np.ndarray:
        Xd = self.dense(X)
        Yd = M.matMult(Xd)
        out = np.array(Yd.getDenseArray(), order="F")
        Xd.destroy()
        Yd.destroy()
        out[~self.free] = 0.0
        return out

    def solve(self, X: np.ndarray, BX: np.ndarray | None = None) -> np.ndarray:
        """``(A - sigma B)^-1 B X`` for a block ``X`` (one multi-RHS solve); ``BX``:
        the product ``B X`` if known."""
        out = self.fac.solve_columns(self.product(self.B, X) if BX is None else BX)
        out[~self.free] = 0.0
        self.n_solves += X.shape[1]
        return out

    def extend_gram(self, G: np.ndarray, V: np.ndarray, W: np.ndarray,
                    MW: np.ndarray) -> np.ndarray:
        """The symmetric projection ``[V, W]^T M [V, W]`` from ``G = V^T M V`` and
        ``MW = M W`` (only the new upper blocks are computed)."""
        m, k = V.shape[1], W.shape[1]
        G = np.block([[G, self.gram(V, MW)], [np.zeros((k, m)), self.gram(W, MW)]])
        return np.triu(G) + np.triu(G, 1).T

    def gram(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        g = np.ascontiguousarray(X.T @ Y)
        self.mpi.Allreduce(MPI.IN_PLACE, g, op=MPI.SUM)
        return g

    def norms(self, X: np.ndarray) -> np.ndarray:
        s = np.ascontiguousarray((X * X).sum(axis=0))
        self.mpi.Allreduce(MPI.IN_PLACE, s, op=MPI.SUM)
        return np.sqrt(s)

    def on_root(self, fn, *args):
        """Run a small dense computation on rank 0 and share its result, so
        that every rank takes the same decisions."""
        out = fn(*args) if self.mpi.rank == 0 else None
        return self.mpi.bcast(out, root=0)


def orthonormalize(P: Pencil, V: np.ndarray, W: np.ndarray, drop: float = 1e-12):
    """Columns of ``W`` in ``null(C)``, orthonormalised against ``V`` and each other.

    Two passes of block classical Gram-Schmidt against ``V`` followed by SVQB
    (``W <- W Q L^-1/2`` from ``W^T W = Q L Q^T``), which drops the directions
    whose remainder is below ``sqrt(drop)`` of the (normalised) input: those are
    (nearly) in the span already, and rescaling them would only amplify rounding.
    """

    def svqb(S):
        lam, Q = np.linalg.eigh(0.5 * (S + S.T))
        keep = lam > drop * max(1.0, lam.max(initial=0.0))
        return Q[:, keep] / np.sqrt(lam[keep])

    nrm = P.norms(W)
    W = P.project(W[:, nrm > 0] / nrm[nrm > 0])
    for _ in range(2):
        if V.shape[1]:
            W = P.project(W - V @ P.gram(V, W))
        W = W @ P.on_root(svqb, P.gram(W, W))
    return np.asfortranarray(W)


def _slow(history: list[float], tol: float) -> bool:
    """Whether the worst residual, decreasing as in its last iteration, needs more than
    ``SLOW_ITERATIONS`` iterations to reach ``tol``."""
    now, before = history[-1], history[-2]
    if now <= tol:
        return False
    rate = now / before if before > 0 else 1.0
    return rate >= 1.0 or np.log(tol / now) / np.log(rate) > SLOW_ITERATIONS


def _gap_shift(ritz: np.ndarray, lo: int, hi: int, cluster_tol: float) -> float | None:
    """A shift among the Ritz values ``ritz[lo:hi]``: the middle of the gap between
    clusters nearest to their centre, never on a (multiple) eigenvalue; ``None`` if
    they form one cluster."""
    gap_min = max(cluster_tol, 1e-6)
    k = np.arange(max(lo, 0), min(hi, len(ritz) - 1))
    k = k[(ritz[k + 1] - ritz[k]) > gap_min * ritz[k]]
    if not len(k):
        return None
    centre = 0.5 * (ritz[max(lo, 0)] + ritz[min(hi, len(ritz)) - 1])
    best = k[np.argmin(np.abs(0.5 * (ritz[k] + ritz[k + 1]) - centre))]
    return 0.5 * (ritz[best] + ritz[best + 1])


def _ritz(GA: np.ndarray, GB: np.ndarray):
    """Ritz pairs ``GB y = mu GA y`` sorted by decreasing ``mu`` (``y^T GA y = 1``)."""
    from scipy.linalg import eigh

    GA = 0.5 * (GA + GA.T)
    GB = 0.5 * (GB + GB.T)
    mu, Y = eigh(GB, GA)
    order = np.argsort(-mu, kind="stable")
    return mu[order], Y[:, order]


def lowest_positive(A: PETSc.Mat, B: PETSc.Mat, nev: int, factorization: Factorization,
                    free: np.ndarray | None = None, n_constraints: int = 0,
                    cluster_tol: float = 1e-6, max_extend: int = 3, seed: int = 0,
                    prefix: str = "stab_") -> EigenResult:
    """The ``nev`` smallest positive eigenpairs of ``A x = lam B x`` (whole clusters).

    Parameters
    ----------
    A, B
        Symmetric matrices; ``A`` positive definite on the free space, ``B``
        zero on the constraint rows (see the module docstring).
    nev
        Number of eigenvalues asked for; extended to close the cluster of the
        last one.
    factorization
        A factorisation of a *copy* of ``A`` (for instance the one that also
        solved for the prebuckling state).  Its matrix is shifted in place,
        ``A - sigma B``, and refactorised with the same symbolic analysis;
        afterwards it holds the last shift.
    free
        Owned rows of the free unknowns (``False`` on constraint rows); the
        eigenvectors are zero there.  ``None``: all rows.
    n_constraints
        Number of constraint rows (for the inertia counts).
    cluster_tol
        Relative spread under which eigenvalues count as one cluster.
    max_extend
        Verification rounds (cluster extensions or missed copies) before the
        result is returned flagged ``cut``.
    seed
        Seed of the random starting block.

    Returns
    -------
    EigenResult
        Ascending eigenvalues, unit-norm eigenvectors (Vecs, zero on
        constraint rows), ``residuals`` = ``rho_i`` above, ``cut`` if the last
        cluster could not be verified closed.
    """
    mat = factorization.ksp.getOperators()[0]
    if mat.handle == A.handle:
        raise ValueError("lowest_positive shifts the factorised matrix in place: "
                         "factorise a copy of A")
    tol = _option(prefix, "block_tol")
    max_it = _option(prefix, "block_max_it")
    s1_size = _option(prefix, "block_stage1_size")
    s1_tol = _option(prefix, "block_stage1_tol")
    s1_max = _option(prefix, "block_stage1_max_it")
    P = Pencil(A, B, free, factorization)
    index0 = factorization.inertia().index(n_constraints)
    if index0 != 0:
        raise ValueError(f"A has {index0} negative eigenvalues on the constrained space: "
                         "lowest_positive needs it positive definite")
    sigma = 0.0

    def shift_to(s: float) -> int:
        nonlocal sigma
        for _ in range(3):
            # SUBSET, not SAME: with SAME_NONZERO_PATTERN PETSc 3.18 does not mark the
            # matrix as changed, and the KSP would silently keep the old factorisation
            mat.axpy(-(s - sigma), B, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
            factorization.refactor(mat)
            sigma = s
            inert = factorization.inertia()
            if inert.zero == 0:
                break
            # s is (numerically) an eigenvalue: step off it
            s = sigma * (1.0 + 1e-7)
        return inert.index(n_constraints)

    want = nev
    guard = max(8, int(_option(prefix, "block_guard") * nev))
    rng = np.random.default_rng([seed, P.mpi.rank])

    def random_block(k: int) -> np.ndarray:
        X = rng.standard_normal((P.n_local, k))
        X[~P.free] = 0.0
        return P.solve(np.asfortranarray(X))

    V = np.zeros((P.n_local, 0), order="F")
    BV = np.zeros((P.n_local, 0), order="F")  # B V, kept: the next right-hand sides
    GA = GB = np.zeros((0, 0))
    W = random_block(s1_size)
    lam0_prev = np.inf
    locked = np.zeros(0)  # Ritz values whose vectors have converged
    locked_rho = np.zeros(0)
    rounds = 0
    n_shifts, progress = 0, []  # re-shifts; worst wanted residual since the last shift
    n_conv = 0
    cut, end = True, 0
    lam, X, rho = np.zeros(0), np.zeros((P.n_local, 0)), np.zeros(0)
    Y = np.zeros((0, 0))
    for it in range(max_it):
        # -- extend the basis by W (restarting first if it would grow too large)
        max_basis = max(3 * (want + guard), want + guard + 64)
        if V.shape[1] and V.shape[1] + W.shape[1] > max_basis:
            keep = min(V.shape[1], max(2 * (want + guard), want + guard + 16))

            # V Q is orthonormal when Q is: a Householder QR of the kept Ritz coefficients
            # (whose columns, GA-orthonormal, can be very unequal in length) keeps it so
            Z = P.on_root(lambda Yk: np.linalg.qr(Yk)[0], Y[:, :keep])
            V, BV = np.asfortranarray(V @ Z), np.asfortranarray(BV @ Z)
            GA, GB = Z.T @ GA @ Z, Z.T @ GB @ Z
        Wn = orthonormalize(P, V, W)
        if Wn.shape[1]:
            AW, BW = P.product(A, Wn), P.product(B, Wn)
            GA, GB = P.extend_gram(GA, V, Wn, AW), P.extend_gram(GB, V, Wn, BW)
            V = np.asfortranarray(np.hstack([V, Wn]))
            BV = np.asfortranarray(np.hstack([BV, BW]))
        # -- Rayleigh-Ritz on the pencil
        mu, Y = P.on_root(_ritz, GA, GB)
        n_pos = int(np.sum(mu > 0))
        track = min(want + guard, n_pos)
        if sigma == 0.0 and n_pos:
            track = min(s1_size, n_pos)
            lam0 = 1.0 / mu[0]
            if abs(lam0_prev - lam0) <= s1_tol * lam0 or it >= s1_max:
                # the lowest Ritz value bounds the lowest eigenvalue from above
                shift_to((1.0 - SHIFT_MARGIN) * lam0)
                locked = np.zeros(0)
                track = min(want + guard, n_pos)
            lam0_prev = lam0
        elif n_shifts < MAX_SHIFTS and len(progress) >= 2 and _slow(progress, tol):
            # the wanted values still unconverged are far from the shift compared with
            # their spread (a wide, continuous spectrum): move the shift among them
            new_sigma = _gap_shift(1.0 / mu[:n_pos], n_conv, min(want, track), cluster_tol)
            if new_sigma is not None and abs(new_sigma - sigma) > SHIFT_MARGIN * sigma:
                shift_to(new_sigma)
                n_shifts += 1
            progress = []
        if sigma != 0.0 and n_pos:
            # a tracked set that cuts a cluster of Ritz values cannot converge (inside a
            # tight cluster single vectors are not resolved): track the whole cluster
            ritz = 1.0 / mu[:n_pos]
            _a, e = next(((a, e) for a, e in cluster_bounds(ritz, cluster_tol)
                          if e >= min(want, n_pos)))
            want = max(want, e if e < n_pos else n_pos + guard)
            track = min(want + guard, n_pos)
        lam = 1.0 / mu[:track]
        X = np.asfortranarray(V @ Y[:, :track])
        BX = np.asfortranarray(BV @ Y[:, :track])
        nrm = P.norms(X)
        X /= nrm
        BX /= nrm
        # -- residuals through T of the pairs not yet locked
        rho = np.zeros(track)
        conv = np.zeros(track, bool)
        for j, value in enumerate(locked):
            hit = np.nonzero((np.abs(lam - value) <= LOCK_TOL * abs(value)) & ~conv)[0]
            if len(hit):
                conv[hit[0]] = True
                rho[hit[0]] = locked_rho[j]
        todo = np.nonzero(~conv)[0]
        W = np.zeros((P.n_local, 0))
        if len(todo):
            theta = 1.0 / (lam[todo] - sigma)
            R = P.solve(X[:, todo], BX[:, todo]) - X[:, todo] * theta
            rho[todo] = P.norms(R) / np.abs(theta)
            conv[todo] = rho[todo] <= tol
            W = R[:, rho[todo] > tol]
        locked, locked_rho = lam[conv], rho[conv]
        n_conv = track if conv.all() else int(np.argmin(conv))
        wanted = rho[:min(want, track)]
        if sigma != 0.0 and len(wanted):
            progress.append(float(wanted.max()))
        log.debug("block it %d: sigma %.8g, basis %d, converged %d/%d, lam_0 %.10g",
                  it, sigma, V.shape[1], n_conv, track, lam[0] if track else np.nan)
        # -- whole clusters, then Sylvester's check
        if sigma != 0.0 and n_conv >= min(nev, track) and n_conv > 0:
            clusters = cluster_bounds(lam[:n_conv], cluster_tol)
            start, end = next(((a, e) for a, e in clusters if e >= nev), clusters[-1])
            # the check needs the value after the cluster: converged, or (a cheaper
            # requirement) accurate well inside the gap after the cluster
            ready = end < n_conv
            if not ready and end < track:
                gap = (lam[end] - lam[end - 1]) / lam[end]
                ready = gap > cluster_tol and rho[end] ** 2 <= GAP_SHARE * gap
            if not ready:
                # the cluster may go on among the unconverged Ritz values
                more = int(np.sum(mu[:n_pos] >= 1.0 / (lam[start] * (1.0 + cluster_tol))))
                want = max(want, more + 1, track + 1 if W.shape[1] == 0 else 0)
            else:
                s_check = 0.5 * (lam[end - 1] + lam[end])
                below = shift_to(s_check)
                progress = []
                rounds += 1
                if below == end:
                    cut = False
                    break
                if below < end or rounds > max_extend:
                    end = min(end, below)
                    break
                log.info("inertia: %d eigenvalues below %.10g, %d found: iterating on",
                         below, s_check, end)
                want = below + 1
        deficit = want + guard - V.shape[1] - W.shape[1]
        if deficit > 0:
            # the space is too small for the (extended) request
            W = np.hstack([W, random_block(deficit)])
    else:
        end, cut = min(end, len(lam)), True
        log.warning("block eigensolver: no verified cluster after %d iterations", max_it)
    values = lam[:end]
    vectors = []
    for i in range(end):
        v = A.createVecs("right")
        v.getArray()[:] = X[:, i]
        vectors.append(v)
    log.info("block eigensolver: %d values, %d solves, sigma %.6g, cut %s",
             end, P.n_solves, sigma, cut)
    return EigenResult(values=np.asarray(values), vectors=vectors, cut=cut,
                       residuals=rho[:end].copy())
