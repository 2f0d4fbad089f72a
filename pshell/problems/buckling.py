"""Classical linear buckling of a pressure-loaded shell.

With the linear prebuckling state ``u(p) = p u1`` (``K0 u1 = -dV``, ``K0``
the bordered unloaded tangent), the tangent along the prebuckling path is
``J(p) = K0 + p K_G + O(p^2)``; ``K_G = dJ/dp`` holds the geometric stiffness of
the prebuckling stress and the load stiffness ``H_V`` of the follower
pressure.  It is computed exactly up to O(p1^2) by the central difference
``K_G = (J(p1 u1, p1) - J(-p1 u1, -p1)) / (2 p1)`` (the constant border
rows cancel).  The bifurcation pressures solve ``K0 phi = p (-K_G) phi``,
found by :func:`stability.block.lowest_positive` (default: block
shift-and-invert Rayleigh-Ritz, shift moved next to the lowest pressure) or by
:func:`stability.eigen.eigenpairs` (``method="krylovschur"``: SLEPc around
0).  ``K0`` is positive definite on the constrained space, so the lowest
pressures are the smallest positive eigenvalues; in both methods an inertia
check guarantees whole clusters.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from pshell.options import EIGENSOLVERS
from pshell.problems.controls import PressureControl
from stability.block import lowest_positive
from stability.eigen import EigenResult, eigenpairs
from stability.inertia import Factorization

log = logging.getLogger(__name__)


@dataclass
class BucklingResult:
    pressures: np.ndarray
    modes: list
    cut: bool
    prebuckling: PETSc.Vec  # u1: displacement per unit pressure


def linear_buckling(problem: PressureControl, nev: int, p_scale: float,
                    cluster_tol: float = 1e-6, method: str = "block") -> BucklingResult:
    """Lowest ``nev`` (whole clusters) positive bifurcation pressures and modes.

    Only external pressures (``p > 0``) are returned: orthotropic spheres can
    also bifurcate under internal pressure (negative eigenvalues of the
    pencil), which is not the collapse studied here.  ``method``: one of
    :data:`pshell.options.EIGENSOLVERS`.
    """
    from pshell.errors import InputError

    if method not in EIGENSOLVERS:
        raise InputError(f"eigensolver must be one of {', '.join(EIGENSOLVERS)}, "
                         f"got {method!r}")

    free = problem.model.n_dofs - problem.n_constraints
    if nev > free // 4:
        raise InputError(f"nev = {nev} is too many modes for {problem.model.n_dofs} dofs: "
                         f"at most {free // 4} (a quarter of the unconstrained dofs)")
    w0 = problem.create_vec()
    K0 = problem.create_matrix()
    problem.jacobian(w0, 0.0, K0)
    g = problem.create_vec()
    problem.dF_dmu(w0, 0.0, g)
    g.scale(-1.0)
    u1 = problem.create_vec()
    # a copy is factorised: the block method shifts it in place
    fac = Factorization(K0.copy() if method == "block" else K0, prefix="stab_st_")
    fac.solve(g, u1)
    p1 = 1e-3 * p_scale
    Jp = problem.create_matrix()
    Jm = problem.create_matrix()
    wp = u1.copy()
    wp.scale(p1)
    wm = u1.copy()
    wm.scale(-p1)
    problem.jacobian(wp, p1, Jp)
    problem.jacobian(wm, -p1, Jm)
    # B = -K_G = (Jm - Jp) / (2 p1)
    Jm.axpy(-1.0, Jp, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
    Jm.scale(1.0 / (2.0 * p1))
    if method == "block":
        free = np.zeros(problem.asm.n_owned, bool)
        free[problem.asm.owned_displacement_slice()] = True
        res: EigenResult = lowest_positive(K0, Jm, nev, fac, free=free,
                                           n_constraints=problem.n_constraints,
                                           cluster_tol=cluster_tol, prefix="stab_")
        fac.ksp.getOperators()[0].destroy()
        if not len(res.values):
            log.warning("block eigensolver found no verified cluster: solving with SLEPc")
            fac.destroy()
            method, fac = "krylovschur", Factorization(K0, prefix="stab_st_")
    if method == "krylovschur":
        res = eigenpairs(K0, Jm, nev=nev, target=0.0, hermitian_b=False,
                         cluster_tol=cluster_tol, n_constraints=problem.n_constraints,
                         factorization=fac, above_target=True)
    fac.destroy()
    Jp.destroy()
    Jm.destroy()
    return BucklingResult(pressures=np.asarray(res.values), modes=res.vectors, cut=res.cut,
                          prebuckling=u1)
