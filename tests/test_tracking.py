"""Warm-started block tracking of the eigenvalues nearest 0: designed indefinite
constrained spectra, warm starts, validation of B, agreement with SLEPc on the sphere."""

import numpy as np
import pytest
from petsc4py import PETSc
from test_inertia import _dist_matrix

from helpers import make_model
from pshell.problems.controls import PressureControl
from stability.eigen import nearest_eigenvalues
from stability.inertia import Factorization
from stability.tracking import NearestTracker, free_rows

pytestmark = pytest.mark.mpi


def _bordered(lams, m=4, seed=0):
    """``A = [[K, C^T], [C, 0]]`` whose constrained operator (``B = diag(1, 0)``) has
    the eigenvalues ``lams`` (any sign), and that ``B``."""
    rng = np.random.default_rng(seed)
    k = len(lams)
    n = k + m
    C = rng.standard_normal((m, n))
    _, _, vt = np.linalg.svd(C)
    N, Cc = vt[m:].T, vt[:m].T
    S = rng.standard_normal((m, m))
    # the couplings off null(C) must not matter
    K = (N @ np.diag(lams) @ N.T + Cc @ (S @ S.T + np.eye(m)) @ Cc.T
         + N[:, :m] @ S @ Cc.T + Cc @ S.T @ N[:, :m].T)
    A = np.block([[K, C.T], [C, np.zeros((m, m))]])
    B = np.diag(np.r_[np.ones(n), np.zeros(m)])
    return A, B, n, m


def _setup(A, B, m):
    Ad, Bd = _dist_matrix(A), _dist_matrix(B)
    fac = Factorization(Ad, prefix="stab_st_")
    return Ad, Bd, fac, free_rows(Bd, Ad, m)


def _global(v):
    return np.concatenate(PETSc.COMM_WORLD.tompi4py().allgather(v.getArray()))


def test_nearest_values_of_an_indefinite_constrained_operator():
    lams = np.r_[-0.021, 0.03, 0.052, -0.08, 0.11, np.linspace(0.5, 6.0, 90),
                 -np.linspace(0.4, 3.0, 40)]
    A, B, n, m = _bordered(lams)
    Ad, Bd, fac, free = _setup(A, B, m)
    res = NearestTracker(3, tol=1e-9).solve(Ad, Bd, fac, free)
    assert np.allclose(res.values, [-0.021, 0.03, 0.052], rtol=1e-9)
    for lam, v in zip(res.values, res.vectors, strict=True):
        u = _global(v)[:n]
        assert np.abs(A[n:, :n] @ u).max() < 1e-10  # C u = 0, zero multipliers
        assert np.abs(_global(v)[n:]).max() == 0.0
        # K u - lam u lies in range(C^T)
        r = A[:n, :n] @ u - lam * u
        coef = np.linalg.lstsq(A[n:, :n].T, r, rcond=None)[0]
        assert np.linalg.norm(r - A[n:, :n].T @ coef) < 1e-7 * abs(lam)
    fac.destroy()


def test_warm_start_from_the_previous_matrix_saves_solves():
    lams = np.r_[0.01, 0.013, 0.02, 0.035, np.linspace(0.05, 4.0, 150)]
    lams2 = lams * (1.0 - 0.02 * np.linspace(0, 1, len(lams)))  # the next point of a path
    A, B, n, m = _bordered(lams, seed=2)
    A2, _, _, _ = _bordered(lams2, seed=2)
    warm = NearestTracker(3, tol=1e-8)
    Ad, Bd, fac, free = _setup(A, B, m)
    warm.solve(Ad, Bd, fac, free)
    fac.destroy()
    Ad2, Bd2, fac2, free2 = _setup(A2, B, m)
    before = warm.n_solves
    res_warm = warm.solve(Ad2, Bd2, fac2, free2)
    cold = NearestTracker(3, tol=1e-8, seed=5)
    res_cold = cold.solve(Ad2, Bd2, fac2, free2)
    assert np.allclose(res_warm.values, lams2[:3], rtol=1e-8)
    assert np.allclose(res_cold.values, lams2[:3], rtol=1e-8)
    assert warm.n_solves - before < cold.n_solves
    fac2.destroy()


def test_space_smaller_than_the_block_gives_the_exact_values():
    lams = np.array([2.0, -0.5, 1.0])
    A, B, n, m = _bordered(lams, m=2, seed=4)
    Ad, Bd, fac, free = _setup(A, B, m)
    res = NearestTracker(2, tol=1e-10).solve(Ad, Bd, fac, free)
    assert np.allclose(res.values, [-0.5, 1.0], rtol=1e-10)
    fac.destroy()


def test_not_converged_gives_an_empty_result_and_keeps_a_start():
    lams = np.r_[1.0 + 1e-3 * np.arange(40), np.linspace(1.1, 5.0, 100)]  # dense near 1
    A, B, n, m = _bordered(lams, seed=6)
    Ad, Bd, fac, free = _setup(A, B, m)
    opts = PETSc.Options()
    opts["stab_track_max_it"] = 1
    try:
        tracker = NearestTracker(3, tol=1e-10)
    finally:
        opts.delValue("stab_track_max_it")
    res = tracker.solve(Ad, Bd, fac, free)
    assert len(res) == 0
    v = tracker.start_vector(Ad)
    assert v is not None and v.norm() > 0
    # SLEPc from that start finds what the tracker could not in one iteration
    full = nearest_eigenvalues(Ad, Bd, 3, factorization=fac, initial=[v])
    assert np.allclose(np.sort(full.values), lams[:3], rtol=1e-9)
    v.destroy()
    fac.destroy()


@pytest.mark.parametrize("diag, nzero, match", [
    (np.r_[np.ones(6), 0.0, 0.0], 1, "diag"),  # two zero rows, one constraint declared
    (np.r_[np.ones(5), 2.0, 0.0, 0.0], 2, "diag"),  # not the identity on the unknowns
])
def test_b_must_be_diag_one_zero(diag, nzero, match):
    Bd = _dist_matrix(np.diag(diag))
    with pytest.raises(ValueError, match=match):
        free_rows(Bd, Bd, nzero)
    Boff = np.diag(np.r_[np.ones(6), 0.0, 0.0])
    Boff[0, 1] = Boff[1, 0] = 0.5
    with pytest.raises(ValueError, match="diag"):
        free_rows(_dist_matrix(Boff), Bd, 2)


def test_tracker_equals_krylov_schur_on_the_loaded_sphere():
    model = make_model(PETSc.COMM_WORLD, level=3, slenderness=20.0)
    prob = PressureControl(model)
    p = 0.97 * model.shell.material.p_classical(20.0)
    w = prob.create_vec()
    J = prob.create_matrix()
    prob.jacobian(w, p, J)
    B = prob.stability_b()
    fac = Factorization(J, prefix="stab_st_")
    free = free_rows(B, J, prob.n_constraints)
    opts = PETSc.Options()
    opts["stab_track_max_it"] = 100  # a cold start into the sphere's dense clusters
    try:
        tracker = NearestTracker(3, tol=1e-8)
    finally:
        opts.delValue("stab_track_max_it")
    tracked = tracker.solve(J, B, fac, free)
    # the spectrum has exact multiplets (2l + 1 copies), of which a single-vector Krylov
    # method asked for 3 values can miss copies: the reference asks for many more
    ref = nearest_eigenvalues(J, B, 24, factorization=fac)
    nearest = ref.values[np.argsort(np.abs(ref.values), kind="stable")[:3]]
    assert len(tracked) == 3
    assert np.allclose(np.sort(tracked.values), np.sort(nearest), rtol=1e-7)
    fac.destroy()
