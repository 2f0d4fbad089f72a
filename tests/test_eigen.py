"""SLEPc eigenpairs: standard, constrained (singular B) and clusters."""

import numpy as np
import pytest
from petsc4py import PETSc
from test_inertia import _dist_matrix, _spd_with_spectrum

from stability.eigen import cluster_bounds, eigenpairs

pytestmark = pytest.mark.mpi


def test_smallest_of_known_spectrum():
    eigs = np.r_[0.5, 1.0, 1.5, np.linspace(3, 9, 37)]
    res = eigenpairs(_dist_matrix(_spd_with_spectrum(eigs, 1)), nev=3)
    assert np.allclose(res.values, [0.5, 1.0, 1.5], rtol=1e-9) and not res.cut


def test_cluster_not_cut():
    eigs = np.r_[1.0, 2.0, 2.0 * (1 + 1e-9), 2.0 * (1 - 1e-9), 2.0, 5.0 + np.arange(30)]
    res = eigenpairs(_dist_matrix(_spd_with_spectrum(eigs, 2)), nev=2, n_constraints=0,
                     above_target=True)
    assert len(res) == 5 and not res.cut
    assert np.allclose(res.values, np.sort(eigs)[:5], rtol=1e-8)


def test_constrained_spectrum_without_spurious_values():
    rng = np.random.default_rng(3)
    n, m = 40, 5
    C = rng.standard_normal((m, n))
    K = _spd_with_spectrum(np.linspace(1, 10, n), 4)
    A = np.block([[K, C.T], [C, np.zeros((m, m))]])
    B = np.diag(np.r_[np.ones(n), np.zeros(m)])
    N = np.linalg.svd(C)[2][m:].T
    ref = np.linalg.eigvalsh(N.T @ K @ N)
    res = eigenpairs(_dist_matrix(A), _dist_matrix(B), nev=4, n_constraints=m, above_target=True)
    assert np.allclose(res.values[:4], ref[:4], rtol=1e-8)
    for v in res.vectors:  # eigenvectors satisfy the constraints
        arr = v.getArray()
        full = np.concatenate(PETSc.COMM_WORLD.tompi4py().allgather(arr))
        assert np.abs(C @ full[:n]).max() < 1e-8 * np.abs(full[:n]).max()


def test_cluster_bounds():
    assert cluster_bounds(np.array([1, 1.0000001, 2, 3, 3]), 1e-6) == [(0, 2), (2, 3), (3, 5)]


def test_pencil_positive_side_only():
    # K0 phi = p B phi with B indefinite: eigenvalues of both signs; keep p > 0
    rng = np.random.default_rng(5)
    n = 30
    A = _spd_with_spectrum(np.linspace(1, 3, n), 6)
    B = rng.standard_normal((n, n))
    B = B + B.T
    L = np.linalg.cholesky(A)
    ev = np.linalg.eigvalsh(np.linalg.solve(L, np.linalg.solve(L, B).T))  # eig of L^-1 B L^-T
    lam = np.sort(1.0 / ev[ev > 0])  # pencil eigenvalues A x = lam B x, positive side
    res = eigenpairs(_dist_matrix(A), _dist_matrix(B), nev=3, hermitian_b=False,
                     n_constraints=0, above_target=True)
    assert np.all(res.values > 0)
    assert np.allclose(res.values[:3], lam[:3], rtol=1e-8)
