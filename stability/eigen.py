"""Eigenpairs of symmetric pencils with SLEPc (Krylov-Schur, shift-and-invert).

Solves ``A x = lam B x`` for the eigenvalues closest to a target (default 0)
with the spectral transformation ``(A - sigma B)^-1 B`` factorised once by
MUMPS LDL^T.  ``B`` may be singular: with ``B = diag(1 on unknowns, 0 on
multiplier rows)`` the infinite eigenvalues of the constraint rows map to 0
under shift-and-invert and are never among the wanted ones, so only the
constrained spectrum is returned.  Options prefix ``stab_`` (``-stab_eps_nev``,
``-stab_eps_tol``, ``-stab_st_ksp_type``, ``-stab_st_pc_factor_mat_solver_type``).

Clusters: a request for ``nev`` eigenvalues that would cut through a cluster
of nearly equal ones (relative spread ``cluster_tol``) is extended to the
whole cluster; if the extension does not close the cluster after
``max_extend`` rounds the result says so (``cut = True``).  Krylov methods
can miss copies of (nearly) repeated eigenvalues, so when the number of
constraint rows is given the result is *verified* by Sylvester's law: the
inertia of ``A - sigma B`` with ``sigma`` in the gap after the last returned
cluster counts the eigenvalues below ``sigma`` (for ``A`` positive definite
on the constrained space, or ``B`` positive semi-definite); missing copies
trigger a solve with a larger subspace.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc
from slepc4py import SLEPc

from .inertia import DEFAULTS as FACTOR_DEFAULTS
from .inertia import inertia

EPS_DEFAULTS = {"eps_type": "krylovschur", "eps_tol": "1e-10", "eps_max_it": "500"}


def _apply_defaults(prefix: str) -> None:
    opts = PETSc.Options()
    for key, value in EPS_DEFAULTS.items():
        if not opts.hasName(prefix + key):
            opts.setValue(prefix + key, value)
    for key, value in FACTOR_DEFAULTS.items():
        if not opts.hasName(prefix + "st_" + key):
            opts.setValue(prefix + "st_" + key, value)


@dataclass
class EigenResult:
    """Eigenvalues (ascending distance to the target) and eigenvectors."""

    values: np.ndarray
    vectors: list = field(repr=False)
    cut: bool = False
    residuals: np.ndarray | None = None
    radius: float = float("nan")  # verified: every eigenvalue in (-radius, radius) is here

    def __len__(self) -> int:
        return len(self.values)


def cluster_bounds(values: np.ndarray, tol: float) -> list[tuple[int, int]]:
    """Split sorted ``values`` into clusters of relative spread ``<= tol``.

    Consecutive values join a cluster while each differs from the cluster's
    first by at most ``tol * |first|``.  Returns half-open index ranges.
    """
    out = []
    start = 0
    for i in range(1, len(values) + 1):
        if i == len(values) or abs(values[i] - values[start]) > tol * abs(values[start]):
            out.append((start, i))
            start = i
    return out


def count_below(A: PETSc.Mat, B: PETSc.Mat | None, sigma: float, n_constraints: int,
                prefix: str = "stab_") -> int:
    """Number of eigenvalues of ``A x = lam B x`` below ``sigma`` (Sylvester)."""
    M = A.copy()
    if sigma != 0.0:
        if B is None:
            M.shift(-sigma)
        else:
            M.axpy(-sigma, B, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
    try:
        return inertia(M, prefix + "count_").negative - n_constraints
    finally:
        M.destroy()


def eigenpairs(A: PETSc.Mat, B: PETSc.Mat | None = None, nev: int = 6,
               target: float = 0.0, hermitian_b: bool = True, cluster_tol: float = 1e-6,
               max_extend: int = 3, n_constraints: int | None = None,
               factorization=None, above_target: bool = False,
               prefix: str = "stab_") -> EigenResult:
    """The ``nev`` eigenpairs of ``A x = lam B x`` closest to ``target``.

    Parameters
    ----------
    A, B
        Symmetric matrices; ``B = None`` is the standard problem.
    hermitian_b
        ``B`` positive semi-definite (problem type GHEP with purification);
        otherwise the pencil is treated as generalized non-Hermitian (GNHEP),
        e.g. ``B = -K_G`` in linear buckling.
    cluster_tol
        Relative spread under which eigenvalues count as one cluster.
    n_constraints
        Number of constraint rows; enables the inertia check (see module
        docstring).  The wanted eigenvalues must lie above ``target``.
    factorization
        A :class:`stability.inertia.Factorization` of ``A`` to reuse as the
        shift-and-invert solver when ``target == 0`` (saves one factorisation).
    above_target
        Keep only eigenvalues above the target (e.g. buckling under external,
        not internal, pressure); the inertia check then counts the eigenvalues
        in ``(target, sigma)``.
    """
    _apply_defaults(prefix)
    want = nev
    ncv_factor = 2
    res = None
    for _round in range(max_extend + 1):
        extra = max(4, want // 4)
        # a generous subspace: Krylov methods find copies of (nearly) repeated
        # eigenvalues only through rounding, and more slowly the smaller it is
        res = _solve(A, B, want + extra, (3 * (want + extra) + 16) * ncv_factor // 2,
                     target, hermitian_b, prefix,
                     factorization if target == 0.0 else None)
        if above_target:
            keep = np.nonzero(res.values > target)[0]
            res.values = res.values[keep]
            res.vectors = [res.vectors[i] for i in keep]
            res.residuals = res.residuals[keep]
        elif n_constraints is not None and len(res.values) and not (
                np.all(res.values > target) or np.all(res.values < target)):
            raise ValueError("the inertia check needs all wanted eigenvalues on one side "
                             "of the target: use above_target=True")
        vals = res.values
        if len(vals) <= want:
            want = want + extra
            ncv_factor *= 2
            continue
        # ordered by value: all wanted eigenvalues lie on one side of the target
        clusters = cluster_bounds(vals, cluster_tol)
        end = next(e for s, e in clusters if e >= want)
        if end == len(vals):
            want = end + max(4, end // 2)
            continue
        if n_constraints is not None:
            sigma = 0.5 * (vals[end - 1] + vals[end])
            below = count_below(A, B, sigma, n_constraints, prefix)
            if factorization is not None and target == 0.0:
                below -= factorization.inertia().index(n_constraints)
            else:
                below -= count_below(A, B, target, n_constraints, prefix)
            if below > end:
                # missed copies of a (nearly) repeated eigenvalue: larger subspace
                want = max(want, below)
                ncv_factor *= 2
                continue
            if below < end:
                # more values than eigenvalues below sigma: some are spurious
                res.values, res.vectors = vals[:below], res.vectors[:below]
                res.residuals, res.cut = res.residuals[:below], True
                return res
        res.values = vals[:end]
        res.vectors = res.vectors[:end]
        res.residuals = res.residuals[:end]
        res.cut = False
        return res
    # rounds exhausted: never return unverified values when a check was asked for
    res.cut = True
    if n_constraints is not None:
        res.values, res.vectors, res.residuals = res.values[:0], [], res.residuals[:0]
    return res


def nearest_eigenvalues(A: PETSc.Mat, B: PETSc.Mat | None, nev: int,
                        factorization=None, tol: float | None = None,
                        initial: list | None = None, prefix: str = "stab_") -> EigenResult:
    """The ``nev`` eigenpairs of the symmetric pencil ``A x = lam B x`` nearest 0.

    A plain shift-and-invert Krylov-Schur solve around 0 (``B`` positive
    semi-definite, zero on constraint rows), without cluster extension or
    inertia check: the cheap signed test function of continuation, whose
    bracketing decisions rest on the inertia instead.  ``factorization`` (of
    ``A``) is reused; ``tol`` overrides the EPS tolerance; ``initial``: vectors
    to start from (e.g. the eigenvectors at the previous point of a path, which
    cuts the iterations several-fold when the spectrum near 0 is dense).
    """
    _apply_defaults(prefix)
    res = _solve(A, B, nev, max(2 * nev + 8, 16), 0.0, True, prefix, factorization, tol,
                 initial)
    keep = min(nev, len(res.values))
    res.values, res.vectors = res.values[:keep], res.vectors[:keep]
    res.residuals = res.residuals[:keep]
    return res


class _FactorSolve:
    """Python PC context: ``y = A^-1 x`` by a kept factorisation."""

    def __init__(self, factorization):
        self.factorization = factorization

    def apply(self, _pc, x, y):
        self.factorization.solve(x, y)


def _solve(A, B, nev, ncv, target, hermitian_b, prefix, factorization=None,
           tol=None, initial=None) -> EigenResult:
    eps = SLEPc.EPS().create(comm=A.getComm())
    eps.setOptionsPrefix(prefix)
    eps.setOperators(A, B)
    if B is None:
        eps.setProblemType(SLEPc.EPS.ProblemType.HEP)
    elif hermitian_b:
        eps.setProblemType(SLEPc.EPS.ProblemType.GHEP)
        eps.setPurify(True)
    else:
        eps.setProblemType(SLEPc.EPS.ProblemType.GNHEP)
    eps.setDimensions(nev=nev, ncv=ncv)
    eps.setTarget(target)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    if factorization is not None:
        st.setMatMode(SLEPc.ST.MatMode.INPLACE)
    eps.setFromOptions()
    if factorization is not None:
        # sigma = 0: the operator is A itself, already factorised.  The solves go
        # through a Python PC that applies that factorisation; handing SLEPc the
        # factorisation's own KSP instead makes it set the KSP up again, which
        # refactorises and keeps the old MUMPS instance alive.
        ksp = st.getKSP()
        ksp.setType(PETSc.KSP.Type.PREONLY)
        pc = ksp.getPC()
        pc.setType(PETSc.PC.Type.PYTHON)
        pc.setPythonContext(_FactorSolve(factorization))
    if tol is not None:
        eps.setTolerances(tol=tol)
    if initial:
        eps.setInitialSpace(list(initial))
    eps.solve()
    n = eps.getConverged()
    vals, vecs, resid = [], [], []
    for i in range(n):
        v = A.createVecs("right")
        lam = eps.getEigenpair(i, v)
        vals.append(lam.real)
        resid.append(eps.computeError(i))
        vecs.append(v)
    eps.destroy()
    order = np.argsort(np.abs(np.asarray(vals) - target), kind="stable")
    vals = np.asarray(vals)[order]
    return EigenResult(values=vals, vectors=[vecs[i] for i in order],
                       residuals=np.asarray(resid)[order])


def verified_nearest(A: PETSc.Mat, B: PETSc.Mat | None, nev: int, n_constraints: int,
                     factorization=None, cluster_tol: float = 1e-3, tol: float = 1e-8,
                     max_rounds: int = 4, prefix: str = "stab_") -> EigenResult:
    """The eigenpairs of ``A x = lam B x`` nearest 0, whole clusters, verified.

    ``A`` symmetric and possibly indefinite (a tangent past a fold), ``B``
    positive semi-definite and zero on the ``n_constraints`` constraint rows.
    At least ``nev`` pairs by increasing ``|lam|``; the set is extended until
    the next ``|lam|`` lies outside the last cluster (relative gap in ``|lam|``
    above ``cluster_tol``), so no cluster of nearly equal magnitudes is cut.
    Then Sylvester's law checks that nothing nearer 0 was missed: with ``r``
    in that gap, ``count(lam < r) - count(lam < -r)`` (the inertias of
    ``A - r B`` and ``A + r B``, two factorisations) is the number of
    eigenvalues in ``(-r, r)``; more than returned means missed copies, and
    the solve is repeated with a larger subspace.  ``res.cut`` is True when
    ``max_rounds`` did not settle it.  ``r`` is kept as ``res.radius``: the
    inertia then places the other negative eigenvalues below ``-r``.
    """
    _apply_defaults(prefix)
    want = int(nev)
    res = None
    for _round in range(max_rounds):
        extra = max(4, want // 2)
        res = _solve(A, B, want + extra, max(2 * (want + extra) + 8, 16), 0.0, True, prefix,
                     factorization, tol)
        mags = np.abs(res.values)
        end = next((i for i in range(want, len(mags))
                    if mags[i] - mags[i - 1] > cluster_tol * mags[i]), None)
        if end is not None:
            r = 0.5 * (mags[end - 1] + mags[end])
        elif 0 < len(mags) < want + extra:
            # fewer converged than asked (a small problem: perhaps its whole spectrum);
            # the inertia says whether anything lies between them and twice the largest
            end, r = len(mags), 2.0 * mags[-1]
        else:
            want = max(want + extra, len(mags) + 1)
            _drop(res.vectors)
            continue
        inside = (count_below(A, B, r, n_constraints, prefix)
                  - count_below(A, B, -r, n_constraints, prefix))
        if inside > end:
            want = inside
            _drop(res.vectors)
            continue
        _drop(res.vectors[end:])
        res.values, res.vectors = res.values[:end], res.vectors[:end]
        res.residuals, res.cut = res.residuals[:end], inside != end
        res.radius = float(r)
        return res
    res.cut = True
    res.radius = float("nan")
    return res


def _drop(vectors: list) -> None:
    for v in vectors:
        v.destroy()
