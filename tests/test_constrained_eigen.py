"""Eigenvalues of the constrained shell tangents: no spurious values from the
multiplier rows (rigid modes, volume constraint)."""

import numpy as np
import pytest
import scipy.linalg as sla
from petsc4py import PETSc

from helpers import make_model
from pshell.problems.controls import PressureControl, VolumeControl
from stability.eigen import eigenpairs


@pytest.mark.parametrize("cls", [PressureControl, VolumeControl])
def test_constrained_spectrum(cls):
    model = make_model(PETSc.COMM_SELF, level=2, slenderness=20.0, lam=2.0)
    prob = cls(model)
    J = prob.create_matrix()
    w = prob.create_vec()
    mu = model.reference_volume if cls is VolumeControl else 0.0  # unloaded either way
    prob.jacobian(w, mu, J)
    n = model.n_dofs
    res = eigenpairs(J, prob.stability_b(), nev=6, n_constraints=prob.n_constraints,
                     above_target=True)
    A = J.convert("dense").getDenseArray().copy()
    K, C = A[:n, :n], A[n:, :n]
    N = sla.null_space(C)
    ref = np.linalg.eigvalsh(N.T @ K @ N)
    assert np.allclose(res.values[:6], ref[:6], rtol=1e-8)
    assert ref[0] > 1e-6 * ref[-1]  # no zero (rigid) or spurious eigenvalue
