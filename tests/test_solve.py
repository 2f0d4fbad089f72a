"""Static solutions against membrane theory; rigid-body constraints."""

import numpy as np
import pytest
from petsc4py import PETSc

from helpers import make_model
from pshell.problems.controls import PressureControl, VolumeControl
from pshell.problems.solve import solve_static

NU = 0.3


def _w_theory(p, slenderness):
    return -p * (1 - NU) / (2 * (1.0 / slenderness))


@pytest.mark.mpi
@pytest.mark.parametrize("level, sign", [(4, 1.0), (4, -1.0), (5, 1.0)])
def test_isotropic_uniform_contraction(level, sign):
    """R/h = 50, p = +-0.1 p_ci: w_mean within 0.5 % of -pR^2(1-nu)/(2Eh), spread < 1 %."""
    tol = 5e-3
    model = make_model(PETSc.COMM_WORLD, level=level, slenderness=50.0)
    p = sign * 0.1 * model.shell.material.p_classical(50.0)
    prob = PressureControl(model)
    w, res = solve_static(prob, p)
    assert res.converged
    obs = prob.observe(w, p)
    wt = _w_theory(p, 50.0)
    assert abs(obs["w_mean"] / wt - 1) < tol
    assert (obs["w_max"] - obs["w_min"]) < 0.01 * abs(obs["w_mean"])
    # constraint forces vanish: the rigid-body multipliers carry no load
    assert obs["rigid_multiplier_norm"] < 1e-12 * abs(p)
    # volume control at the resulting volume returns the same pressure
    vp = VolumeControl(model)
    w2, res2 = solve_static(vp, obs["volume"])
    assert res2.converged
    o2 = vp.observe(w2, obs["volume"])
    assert abs(o2["pressure"] / p - 1) < 5e-3
    assert abs(o2["w_mean"] / obs["w_mean"] - 1) < 1e-6


@pytest.mark.parametrize("lam, prolate", [(0.25, True), (4.0, False)])
def test_orthotropic_spheroid(lam, prolate):
    """Equal biaxial membrane stress on a sphere strains the soft direction more:
    lam < 1 (soft zonal) elongates the shell along the polar axis, lam > 1 flattens it."""
    from pshell.io import spheroid_fit
    from pshell.shell.model import limit_points

    model = make_model(PETSc.COMM_SELF, level=3, slenderness=50.0, lam=lam)
    p = 0.1 * model.shell.material.p_classical(50.0)
    prob = PressureControl(model)
    w, res = solve_static(prob, p)
    assert res.converged
    lim = limit_points(model, prob.asm.local_displacement(w))
    a0, c0 = spheroid_fit(lim[:, 0], model.shell.axis)
    a, c = spheroid_fit(lim[:, 0] + lim[:, 1], model.shell.axis)
    aspect = (c / a) / (c0 / a0)
    assert (aspect > 1.0 + 1e-4) if prolate else (aspect < 1.0 - 1e-4)


def test_constraint_forces_small_on_unstructured_mesh():
    """On an unsymmetric (gmsh) mesh the discrete pressure resultant is zero only up
    to the quadrature error of the closed-surface integral of n dA; the rigid-body
    multipliers absorb it and stay a tiny fraction of the load."""
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
    from pshell.shell.model import build_model

    shell = ShellOptions(slenderness=50.0)
    model = build_model(shell, MeshOptions(kind="sphere", size=0.2), ImperfectionOptions(),
                        PETSc.COMM_WORLD)
    p = 0.1 * shell.material.p_classical(50.0)
    prob = PressureControl(model)
    w, res = solve_static(prob, p)
    assert res.converged
    obs = prob.observe(w, p)
    g = prob.create_vec()
    prob.dF_dmu(w, p, g)
    _u, mu = prob.split(w)
    # |C^T mu| against the pressure load |p dV| (rows of C have norm alpha)
    ratio = prob.alpha * np.linalg.norm(mu) / (p * g.norm())
    assert 0 < ratio < 1e-5
    assert abs(obs["w_mean"] / _w_theory(p, 50.0) - 1) < 5e-3


def test_rigid_modes_removed_without_stress():
    """The unloaded constrained tangent has no zero eigenvalue and its spectrum
    is exactly the non-zero spectrum of the unconstrained stiffness."""
    import scipy.linalg as sla

    model = make_model(PETSc.COMM_SELF, level=1, slenderness=20.0, lam=2.0)
    prob = PressureControl(model)
    J = prob.create_matrix()
    w = prob.create_vec()
    prob.jacobian(w, 0.0, J)
    A = J.convert("dense").getDenseArray().copy()
    n = model.n_dofs
    K, C = A[:n, :n], A[n:, :n]
    ev_bordered = np.linalg.eigvalsh(A)
    assert (ev_bordered < 0).sum() == 6  # inertia of a bordered SPD matrix
    assert np.abs(ev_bordered).min() > 1e-6 * np.abs(ev_bordered).max()
    ev_K = np.linalg.eigvalsh(K)
    scale = ev_K.max()
    assert np.abs(ev_K[:6]).max() < 1e-10 * scale  # the six rigid modes
    Nc = sla.null_space(C)
    ev_c = np.linalg.eigvalsh(Nc.T @ K @ Nc)
    assert ev_c.min() > 1e-8 * scale
    assert np.allclose(ev_c, ev_K[6:], rtol=1e-8, atol=1e-12 * scale)
