"""Block shift-and-invert Rayleigh-Ritz: lowest positive eigenvalues of constrained,
indefinite pencils with designed spectra, clusters, and agreement with SLEPc."""

import numpy as np
import pytest
from petsc4py import PETSc
from test_inertia import _dist_matrix

from helpers import make_model
from pshell.problems.buckling import linear_buckling
from pshell.problems.controls import PressureControl
from stability.block import BLOCK_DEFAULTS, lowest_positive
from stability.inertia import Factorization

pytestmark = pytest.mark.mpi


def _pencil(lams, n_inf=20, m=5, seed=0):
    """Bordered ``A = [[K, C^T], [C, 0]]`` and ``B`` (zero border) whose constrained pencil
    has the eigenvalues ``lams`` (any sign) plus ``n_inf`` infinite ones."""
    rng = np.random.default_rng(seed)
    k = len(lams) + n_inf
    n = k + m
    C = rng.standard_normal((m, n))
    _, _, vt = np.linalg.svd(C)
    N, Cc = vt[m:].T, vt[:m].T  # orthonormal bases of null(C) and its complement
    a = rng.uniform(1.0, 4.0, k)  # K > 0 on null(C)
    b = np.r_[a[:len(lams)] / np.asarray(lams, float), np.zeros(n_inf)]
    S = rng.standard_normal((m, m))
    K = N @ np.diag(a) @ N.T + Cc @ (S @ S.T + np.eye(m)) @ Cc.T
    Bu = N @ np.diag(b) @ N.T + Cc @ (S + S.T) @ Cc.T  # B off null(C) must not matter
    A = np.block([[K, C.T], [C, np.zeros((m, m))]])
    B = np.zeros_like(A)
    B[:n, :n] = Bu
    return A, B, n, m


def _solve(A, B, n, m, nev, **kw):
    Ad, Bd = _dist_matrix(A), _dist_matrix(B)
    r0, r1 = Ad.getOwnershipRange()
    fac = Factorization(Ad.copy(), prefix="stab_st_")
    res = lowest_positive(Ad, Bd, nev, fac, free=np.arange(r0, r1) < n, n_constraints=m, **kw)
    fac.destroy()
    return res, (r0, r1)


def test_designed_spectrum_with_negative_and_infinite_values():
    lams = np.r_[0.3, 0.5, 0.8, 1.1, 1.6, -0.2, -0.45, np.linspace(2.0, 9.0, 150)]
    A, B, n, m = _pencil(lams)
    res, (r0, r1) = _solve(A, B, n, m, nev=4)
    assert not res.cut
    assert np.allclose(res.values, [0.3, 0.5, 0.8, 1.1], rtol=1e-10)
    comm = PETSc.COMM_WORLD.tompi4py()
    for lam, v in zip(res.values, res.vectors, strict=True):
        x = np.concatenate(comm.allgather(v.getArray()))
        u = x[:n]
        assert np.abs(A[n:, :n] @ u).max() < 1e-10  # C u = 0
        # K u - lam B u lies in range(C^T) (the multipliers absorb it), up to the
        # tolerance on (A - sigma B)^-1 (A x - lam B x): ||r|| <= tol ||A - sigma B|| ||x||
        r = A[:n, :n] @ u - lam * B[:n, :n] @ u
        coef = np.linalg.lstsq(A[n:, :n].T, r, rcond=None)[0]
        bound = BLOCK_DEFAULTS["block_tol"] * np.linalg.norm(A - lam * B, 2)
        assert np.linalg.norm(r - A[n:, :n].T @ coef) <= bound * np.linalg.norm(u)


def test_request_cutting_a_cluster_returns_the_whole_cluster():
    c = 2.0 * (1.0 + np.array([0.0, 1e-9, -1e-9, 0.0, 0.0, 3e-9]))  # six "equal" values
    lams = np.r_[1.0, c, 2.5, 2.6, np.linspace(3.0, 12.0, 120)]
    A, B, n, m = _pencil(lams, seed=3)
    res, _ = _solve(A, B, n, m, nev=3, cluster_tol=1e-6)
    assert len(res) == 7 and not res.cut
    assert np.allclose(res.values, np.sort(lams)[:7], rtol=1e-10)


def test_factorisation_of_a_itself_is_refused():
    A, B, n, m = _pencil(np.r_[1.0, 2.0, np.linspace(3, 5, 40)])
    Ad, Bd = _dist_matrix(A), _dist_matrix(B)
    fac = Factorization(Ad, prefix="stab_st_")
    with pytest.raises(ValueError, match="copy"):
        lowest_positive(Ad, Bd, 2, fac, n_constraints=m)
    fac.destroy()


def test_indefinite_a_is_refused():
    A, B, n, m = _pencil(np.r_[1.0, 2.0, np.linspace(3, 5, 40)])
    A[0, 0] = -1e3  # K no longer positive on null(C)
    Ad, Bd = _dist_matrix(A), _dist_matrix(B)
    fac = Factorization(Ad.copy(), prefix="stab_st_")
    with pytest.raises(ValueError, match="positive definite"):
        lowest_positive(Ad, Bd, 2, fac, n_constraints=m)
    fac.destroy()


def test_block_equals_krylov_schur_on_the_sphere():
    model = make_model(PETSc.COMM_WORLD, level=3, slenderness=20.0)
    prob = PressureControl(model)
    p_ci = model.shell.material.p_classical(20.0)
    a = linear_buckling(prob, 20, p_ci, cluster_tol=1e-3, method="block")
    b = linear_buckling(prob, 20, p_ci, cluster_tol=1e-3, method="krylovschur")
    assert not a.cut and not b.cut
    assert len(a.pressures) == len(b.pressures) >= 20
    assert np.allclose(a.pressures, b.pressures, rtol=1e-9)


def test_wide_continuous_spectrum():
    # the wanted values spread over 20 % with more just above: the shift has to move
    lams = np.r_[np.linspace(1.0, 1.2, 40), np.linspace(1.205, 3.0, 150)]
    A, B, n, m = _pencil(lams, seed=7)
    res, _ = _solve(A, B, n, m, nev=40)
    assert len(res) == 40 and not res.cut
    assert np.allclose(res.values, lams[:40], rtol=1e-10)


def test_few_values_asked_inside_a_large_tight_cluster():
    # 30 values within 3e-4: a tracked block of a few vectors cannot resolve them one by
    # one, so the solver has to track the whole cluster
    lams = np.r_[1.0 + 1e-5 * np.arange(30), np.linspace(1.05, 5.0, 100)]
    A, B, n, m = _pencil(lams, seed=11)
    res, _ = _solve(A, B, n, m, nev=3, cluster_tol=1e-3)
    assert len(res) == 30 and not res.cut
    assert np.allclose(res.values, lams[:30], rtol=1e-10)
