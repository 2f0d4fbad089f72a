"""Energy, volume and their derivatives: Taylor tests, invariance, symmetry,
and the numba kernels against the numpy reference."""

import numpy as np
import pytest
from petsc4py import PETSc

from helpers import make_model, set_natural
from pshell.problems.controls import PressureControl, VolumeControl
from pshell.shell import kernels
from pshell.shell import reference_kernels as ref
from pshell.shell.assembly import ShellAssembler


def _local_terms(model, u):
    f = np.zeros_like(u)
    g = np.zeros_like(u)
    t = model.tables
    um, ub, v = kernels.residual_kernel(model.local.points + u, t.patches, t.size, t.etype,
                                        t.basis, t.weights, model.qd, f, g)
    return um, ub, v, f, g


@pytest.fixture(scope="module")
def barrier_model():
    return make_model(PETSc.COMM_SELF, level=2, slenderness=20.0, lam=0.1, sigma=0.1, seed=3,
                      area_barrier=0.9)


@pytest.fixture(scope="module")
def ortho_model():
    return make_model(PETSc.COMM_SELF, level=2, slenderness=20.0, lam=3.0, sigma=0.1, seed=3)


@pytest.mark.parametrize("barrier", [False, True])
def test_numba_matches_numpy_reference(ortho_model, barrier_model, rng, barrier):
    # with the barrier: a sphere shrunk to 0.75 (J = 0.56 < J0 = 0.9) and perturbed, so
    # that the barrier's terms dominate the membrane ones
    m = barrier_model if barrier else ortho_model
    n = m.local.points.shape[0]
    u = 0.03 * rng.standard_normal((n, 3)) - (0.25 * m.local.points if barrier else 0.0)
    x = m.local.points + u
    p = 0.7
    um, ub, v, f, g = _local_terms(m, u)
    rum, rub, rv = ref.energy_and_volume(x, m.tables, m.qd)
    assert np.allclose([um, ub, v], [rum, rub, rv], rtol=1e-12)
    rg = ref.gradient(x, m.tables, m.qd, p, n)
    assert np.abs(f + p * g - rg).max() < 1e-12 * np.abs(rg).max()
    asm = ShellAssembler(m.local, m.tables, m.qd, 0)
    vals = asm.local_tangent_values(u, p)
    import scipy.sparse as sp

    K = sp.csr_matrix((vals, asm.indices, asm.indptr), shape=(3 * n, 3 * n))
    d = rng.standard_normal((n, 3))
    Kd = (K @ d.reshape(-1)).reshape(-1, 3)
    rKd = ref.hessian_matvec(x, m.tables, m.qd, p, d)
    assert np.abs(Kd - rKd).max() < 1e-10 * np.abs(rKd).max()


def _taylor(fun, grad_dot, x0, d, epsilons=(1e-2, 5e-3, 2.5e-3, 1.25e-3)):
    """Remainders |f(x0 + e d) - f(x0) - e <grad, d>| and their observed orders."""
    f0 = fun(x0)
    g0 = grad_dot(x0, d)
    r = [np.max(np.abs(fun(x0 + e * d) - f0 - e * g0)) for e in epsilons]
    return np.log2(np.array(r[:-1]) / np.array(r[1:]))


@pytest.mark.parametrize("term", ["membrane+bending", "bending", "volume"])
def test_taylor_local_terms(ortho_model, rng, term):
    m = ortho_model
    n = m.local.points.shape[0]
    u0 = 0.02 * rng.standard_normal((n, 3))
    d = rng.standard_normal((n, 3))
    asm = ShellAssembler(m.local, m.tables, m.qd, 0)
    import scipy.sparse as sp

    def energy(u):
        um, ub, v, f, g = _local_terms(m, u)
        return {"membrane+bending": um + ub, "bending": ub, "volume": v}[term]

    def gradient(u):
        um, ub, v, f, g = _local_terms(m, u)
        if term == "volume":
            return g
        if term == "bending":
            saved = m.qd[..., kernels.QD_CM:kernels.QD_CM + 9].copy()
            m.qd[..., kernels.QD_CM:kernels.QD_CM + 9] = 0.0
            try:
                return _local_terms(m, u)[3]
            finally:
                m.qd[..., kernels.QD_CM:kernels.QD_CM + 9] = saved
        return f

    def hess_dot(u, dd):
        if term == "volume":
            saved = m.qd[..., :18].copy()
            m.qd[..., :18] = 0.0
            try:
                vals = asm.local_tangent_values(u, 1.0)
            finally:
                m.qd[..., :18] = saved
        elif term == "bending":
            saved = m.qd[..., kernels.QD_CM:kernels.QD_CM + 9].copy()
            m.qd[..., kernels.QD_CM:kernels.QD_CM + 9] = 0.0
            try:
                vals = asm.local_tangent_values(u, 0.0)
            finally:
                m.qd[..., kernels.QD_CM:kernels.QD_CM + 9] = saved
        else:
            vals = asm.local_tangent_values(u, 0.0)
        K = sp.csr_matrix((vals.copy(), asm.indices, asm.indptr), shape=(3 * n, 3 * n))
        return (K @ dd.reshape(-1)).reshape(-1, 3)

    orders_e = _taylor(energy, lambda u, dd: np.sum(gradient(u) * dd), u0, d)
    orders_g = _taylor(gradient, hess_dot, u0, d)
    assert np.all(orders_e > 1.8), orders_e
    assert np.all(orders_g > 1.8), orders_g


@pytest.mark.mpi
@pytest.mark.parametrize("control", ["pressure", "volume"])
def test_taylor_problem_residual_and_tangent(control):
    """Second-order Taylor remainders of the Lagrangian and of the residual of
    the assembled (bordered, distributed) problem: serial and on 2 ranks."""
    model = make_model(level=2, slenderness=30.0, lam=0.5, sigma=0.05, seed=1)
    prob = PressureControl(model) if control == "pressure" else VolumeControl(model)
    rng = np.random.default_rng(7)
    nv = model.local.n_vertices_global
    w0 = prob.create_vec()
    d = prob.create_vec()
    set_natural(prob, w0, 0.02 * rng.standard_normal((nv, 3)),
                rng.standard_normal(prob.n_extra) * 1e-3)
    set_natural(prob, d, rng.standard_normal((nv, 3)), rng.standard_normal(prob.n_extra))
    mu = 0.3 if control == "pressure" else 0.98 * model.reference_volume

    def lagrangian(w):
        obs = prob.observe(w, mu)
        F = prob.create_vec()
        prob.residual(w, mu, F)
        # L = U + p V + mu.C u (pressure control)
        # L = U + s q (V - Vbar) + mu.C u (volume control)
        u_owned, extra = prob.split(w)
        cu = model.comm.tompi4py().allreduce(prob.C @ u_owned)
        lag = obs["energy_membrane"] + obs["energy_bending"] + extra[:6] @ cu
        if control == "pressure":
            lag += mu * obs["volume"]
        else:
            lag += obs["pressure"] * (obs["volume"] - mu)
        return lag

    def residual(w):
        F = prob.create_vec()
        prob.residual(w, mu, F)
        return F

    J = prob.create_matrix()
    eps_list = [1e-2, 5e-3, 2.5e-3]
    F0 = residual(w0)
    L0 = lagrangian(w0)
    prob.jacobian(w0, mu, J)
    Jd = prob.create_vec()
    J.mult(d, Jd)
    rl, rf = [], []
    for e in eps_list:
        we = w0.copy()
        we.axpy(e, d)
        rl.append(abs(lagrangian(we) - L0 - e * F0.dot(d)))
        Fe = residual(we)
        Fe.axpy(-1.0, F0)
        Fe.axpy(-e, Jd)
        rf.append(Fe.norm(PETSc.NormType.INFINITY))
    ol = np.log2(np.array(rl[:-1]) / np.array(rl[1:]))
    of = np.log2(np.array(rf[:-1]) / np.array(rf[1:]))
    assert np.all(ol > 1.8), (rl, ol)
    assert np.all(of > 1.8), (rf, of)
    # the assembled tangent is symmetric
    JT = J.copy()
    JT.transpose()
    JT.axpy(-1.0, J)
    assert JT.norm(PETSc.NormType.INFINITY) < 1e-13 * J.norm(PETSc.NormType.INFINITY)


def test_rigid_rotation_invariance(ortho_model, rng):
    m = ortho_model
    X = m.local.points
    u = 0.05 * rng.standard_normal(X.shape)
    um, ub, v, *_ = _local_terms(m, u)
    a = rng.standard_normal(3)
    a /= np.linalg.norm(a)
    th = 0.9
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    x_rot = (X + u) @ R.T
    shift = np.array([0.3, -0.2, 0.1])
    um2, ub2, v2, *_ = _local_terms(m, x_rot + shift - X)
    assert np.isclose(um2, um, rtol=1e-11) and np.isclose(ub2, ub, rtol=1e-11)
    # x.n dA is invariant under rotations about the origin; under translations
    # only up to the quadrature error of the closed-surface integral of n dA.
    v3 = _local_terms(m, x_rot - X)[2]
    assert np.isclose(v3, v, rtol=1e-13)
    assert np.isclose(v2, v, rtol=1e-5)
    # the reference state has zero energy
    um0, ub0, v0, *_ = _local_terms(m, np.zeros_like(X))
    assert abs(um0) < 1e-28 and abs(ub0) < 1e-28


@pytest.mark.parametrize("shrink", [0.0, 0.35])
def test_taylor_area_barrier(barrier_model, rng, shrink):
    """The membrane energy with the area barrier: gradient and Hessian by Taylor
    remainders, on a sphere shrunk to 0.65 of its size (every point in the barrier,
    J = 0.42 < J0 = 0.9) and on one perturbed by 10 % of R (points on both sides of
    J0, where the barrier must be C2)."""
    import scipy.sparse as sp

    m = barrier_model
    n = m.local.points.shape[0]
    u0 = -shrink * m.local.points + (0.02 if shrink else 0.1) * rng.standard_normal((n, 3))
    d = rng.standard_normal((n, 3))
    asm = ShellAssembler(m.local, m.tables, m.qd, 0)
    x = m.local.points + u0
    geo = m.tables.evaluate(x)
    ratio = (np.linalg.norm(np.cross(geo[:, :, 1], geo[:, :, 2]), axis=-1)
             / np.sqrt(m.qd[..., kernels.QD_A] * m.qd[..., kernels.QD_A + 1]
                       - m.qd[..., kernels.QD_A + 2] ** 2))
    inside = ratio < 0.9
    assert inside.all() if shrink else (0.05 < inside.mean() < 0.95), inside.mean()

    def energy(u):
        um, ub, v, f, g = _local_terms(m, u)
        return um + ub

    def gradient(u):
        return _local_terms(m, u)[3]

    def hess_dot(u, dd):
        vals = asm.local_tangent_values(u, 0.0)
        K = sp.csr_matrix((vals.copy(), asm.indices, asm.indptr), shape=(3 * n, 3 * n))
        return (K @ dd.reshape(-1)).reshape(-1, 3)

    eps = (1e-3, 5e-4, 2.5e-4, 1.25e-4)
    orders_e = _taylor(energy, lambda u, dd: np.sum(gradient(u) * dd), u0, d, eps)
    orders_g = _taylor(gradient, hess_dot, u0, d, eps)
    assert np.all(orders_e > 1.8), orders_e
    assert np.all(orders_g > 1.8), orders_g


def test_area_barrier_is_zero_above_its_onset_and_grows_without_bound(rng):
    """Above J0 the barrier changes nothing (bit for bit); below, the energy of a
    uniformly shrunk sphere follows c (ln(J0/J))^3 summed over the points."""
    plain = make_model(PETSc.COMM_SELF, level=2, slenderness=20.0, lam=0.1)
    barred = make_model(PETSc.COMM_SELF, level=2, slenderness=20.0, lam=0.1,
                        area_barrier=0.5)
    n = plain.local.points.shape[0]
    u = 0.01 * rng.standard_normal((n, 3))
    a, b = _local_terms(plain, u), _local_terms(barred, u)
    assert a[:3] == b[:3] and np.array_equal(a[3], b[3])
    ta = ShellAssembler(plain.local, plain.tables, plain.qd, 0).local_tangent_values(u, 0.3)
    tb = ShellAssembler(barred.local, barred.tables, barred.qd, 0).local_tangent_values(u, 0.3)
    assert np.array_equal(ta, tb)
    asm = ShellAssembler(barred.local, barred.tables, barred.qd, 0)
    for s in (0.6, 0.3, 0.1):
        um_b = _local_terms(barred, (s - 1.0) * barred.local.points)[0]
        um_p = _local_terms(plain, (s - 1.0) * plain.local.points)[0]
        c = barred.qd[..., kernels.QD_CJ]
        # scaling the control points scales the limit surface: J = s^2 at every point
        want = np.sum(c * np.log(0.5 / s**2) ** 3) if s * s < 0.5 else 0.0
        assert um_b - um_p == pytest.approx(want, rel=1e-10), s
        assert asm.barrier_energy((s - 1.0) * barred.local.points) == pytest.approx(
            want, rel=1e-12), s
