"""Inertia from MUMPS LDL^T on matrices with known spectra, bordered ones included."""

import numpy as np
import pytest
from petsc4py import PETSc

from stability.inertia import inertia

pytestmark = pytest.mark.mpi


def _dist_matrix(dense: np.ndarray) -> PETSc.Mat:
    n = dense.shape[0]
    A = PETSc.Mat().createAIJ((n, n), comm=PETSc.COMM_WORLD)
    A.setPreallocationNNZ((n, n))
    r0, r1 = A.getOwnershipRange()
    A.setValues(np.arange(r0, r1, dtype=PETSc.IntType), np.arange(n, dtype=PETSc.IntType),
                dense[r0:r1])
    A.assemble()
    return A


def _spd_with_spectrum(eigs, seed=0):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((len(eigs), len(eigs))))
    return (Q * np.asarray(eigs)) @ Q.T


@pytest.mark.parametrize("eigs", [[1, 2, 3, 4, 5, 6], [-1, 2, -3, 4, 5, 6, -7, 8],
                                  [-0.5] * 5 + [0.25] * 7])
def test_known_inertia(eigs):
    A = _dist_matrix(_spd_with_spectrum(eigs))
    i = inertia(A)
    assert (i.negative, i.zero, i.positive) == (sum(e < 0 for e in eigs), 0,
                                                sum(e > 0 for e in eigs))


@pytest.mark.parametrize("k_neg", [0, 1, 3])
def test_bordered_inertia_and_index(k_neg):
    # K with k_neg negative directions inside the constraint subspace
    rng = np.random.default_rng(k_neg)
    n, m = 30, 4
    C = rng.standard_normal((m, n))
    N = np.linalg.svd(C)[2][m:].T  # basis of null(C)
    R = np.linalg.svd(C)[2][:m].T
    lam = np.r_[-np.arange(1, k_neg + 1), np.arange(1, n - m - k_neg + 1)]
    K = N @ np.diag(lam) @ N.T + R @ R.T * 5.0
    A = np.block([[K, C.T], [C, np.zeros((m, m))]])
    i = inertia(_dist_matrix(A))
    assert i.negative == m + k_neg and i.zero == 0 and i.positive == n - k_neg
    assert i.index(m) == k_neg
