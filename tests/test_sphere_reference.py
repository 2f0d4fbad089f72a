"""The exact sphere buckling reference (:mod:`pshell.analysis.sphere_reference`).

The independent check evaluates pshell's *nonlinear* energy functional
(Green membrane strain, ``kappa = B - a_ab . n`` with the current unit normal,
isotropic plane stress, ``p V`` with ``V = 1/3 int x . (a_1 x a_2)``) by
Gauss quadrature on axisymmetric (m = 0) configurations built from Legendre
polynomials, and forms the pencil as ``pshell buckle`` does: the linear
prebuckling scaling from the l = 0 energy, finite-difference Hessians in the
mode amplitudes and the central difference of the tangent along the path.
"""

import math

import numpy as np
import pytest
from numpy.polynomial import legendre

from pshell.analysis import sphere_reference as ref

# ---------------------------------------------------------------- energy check


class AxisymmetricSphere:
    """``U + p V`` of ``x = R [(1 + alpha + b Y) N + a Y' e_theta + c Y' e_phi]``.

    ``Y = sqrt((2l + 1) / 4 pi) P_l(cos theta)`` (orthonormal on the unit
    sphere), so ``(a, b)`` is the spheroidal and ``c`` the toroidal amplitude
    of :func:`pshell.analysis.sphere_reference.pencil`.
    """

    def __init__(self, l, slenderness, nu, E=2.5, R=1.7, n_quad=None):
        self.R, self.nu = R, nu
        h = R / slenderness
        self.C = E * h / (1 - nu * nu)
        self.D = E * h**3 / (12 * (1 - nu * nu))
        n_quad = n_quad or 8 * l + 80
        x, w = legendre.leggauss(n_quad)
        th = 0.5 * np.pi * (x + 1)
        self.w = 0.5 * np.pi * w
        s, c = np.sin(th), np.cos(th)
        P = [legendre.Legendre.basis(l).deriv(k)(c) for k in range(4)]
        k = math.sqrt((2 * l + 1) / (4 * np.pi))
        # derivatives in theta of Y(theta) = k P_l(cos theta), d/dtheta = -sin d/dx
        self.Y = k * np.array([P[0], -s * P[1], -c * P[1] + s * s * P[2],
                               s * P[1] + 3 * s * c * P[2] - s**3 * P[3]])
        self.N = np.stack([s, 0 * s, c], axis=1)
        self.Et = np.stack([c, 0 * s, -s], axis=1)
        self.F = np.tile([0.0, 1.0, 0.0], (len(th), 1))
        self.Q = np.array([[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu) / 2]])
        self.ref = self._geometry(0.0, 0.0, 0.0, 0.0)

    def _geometry(self, alpha, a, b, c):
        Y = self.Y
        fN = [1 + alpha + b * Y[0], b * Y[1], b * Y[2]]
        ft = [a * Y[1], a * Y[2], a * Y[3]]
        ff = [c * Y[1], c * Y[2], c * Y[3]]
        # N' = e_theta, e_theta' = -N, e_phi' = 0 (in the meridian phi = 0)
        gN, gE = fN[1] - ft[0], fN[0] + ft[1]
        gN1, gE1 = fN[2] - ft[1], fN[1] + ft[2]
        R = self.R
        x = R * (fN[0][:, None] * self.N + ft[0][:, None] * self.Et + ff[0][:, None] * self.F)
        x1 = R * (gN[:, None] * self.N + gE[:, None] * self.Et + ff[1][:, None] * self.F)
        x11 = R * ((gN1 - gE)[:, None] * self.N + (gN + gE1)[:, None] * self.Et
                   + ff[2][:, None] * self.F)
        ez = np.array([0.0, 0.0, 1.0])
        x2 = np.cross(ez, x)
        x22 = np.cross(ez, x2)
        x12 = np.cross(ez, x1)
        return x, (x1, x2), (x11, x22, x12)

    def energy(self, p, alpha=0.0, a=0.0, b=0.0, c=0.0):
        x, (a1, a2), (a11, a22, a12) = self._geometry(alpha, a, b, c)
        X, (A1, A2), (A11, A22, A12) = self.ref
        cr = np.cross(a1, a2)
        n = cr / np.linalg.norm(cr, axis=1, keepdims=True)
        Cr = np.cross(A1, A2)
        Nr = Cr / np.linalg.norm(Cr, axis=1, keepdims=True)

        def dot(u, v):
            return np.einsum("ik,ik->i", u, v)

        g11, g22, g12 = dot(A1, A1), dot(A2, A2), dot(A1, A2)
        e = [0.5 * (dot(a1, a1) - g11), 0.5 * (dot(a2, a2) - g22), 0.5 * (dot(a1, a2) - g12)]
        k = [dot(A11, Nr) - dot(a11, n), dot(A22, Nr) - dot(a22, n), dot(A12, Nr) - dot(a12, n)]
        # components in the orthonormal reference frame (A1/|A1|, A2/|A2|), Voigt
        s1, s2 = np.sqrt(g11), np.sqrt(g22)
        ev = np.stack([e[0] / g11, e[1] / g22, 2 * e[2] / (s1 * s2)], axis=1)
        kv = np.stack([k[0] / g11, k[1] / g22, 2 * k[2] / (s1 * s2)], axis=1)
        W = 0.5 * (self.C * np.einsum("ia,ab,ib->i", ev, self.Q, ev)
                   + self.D * np.einsum("ia,ab,ib->i", kv, self.Q, kv))
        dA = np.linalg.norm(Cr, axis=1)
        U = 2 * np.pi * np.sum(self.w * W * dA)
        V = 2 * np.pi / 3 * np.sum(self.w * dot(x, cr))
        return U + p * V

    def hessian(self, p, alpha, t=5e-6):
        """Central-difference Hessian in ``(a, b, c)`` at ``(alpha, p)``."""
        H = np.zeros((3, 3))
        names = ("a", "b", "c")
        for i in range(3):
            for j in range(i, 3):
                acc = 0.0
                for si, sj, sign in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)):
                    amp = dict.fromkeys(names, 0.0)
                    amp[names[i]] += si * t
                    amp[names[j]] += sj * t
                    acc += sign * self.energy(p, alpha, **amp)
                H[i, j] = H[j, i] = acc / (4 * t * t)
        return H

    def pencil(self, q1=1e-4, t=1e-4):
        """``(K, G, alpha')`` as pshell forms them, in units of ``C R^2``."""
        # linear prebuckling: d2U/dalpha2 alpha' = -dV/dalpha, by differences
        d2 = (self.energy(0, t) - 2 * self.energy(0, 0) + self.energy(0, -t)) / t**2
        dv = (self.energy(1, t) - self.energy(0, t) - self.energy(1, -t)
              + self.energy(0, -t)) / (2 * t)
        ap = -dv / d2  # d alpha / d p
        p1 = q1 * self.C / self.R
        K = self.hessian(0.0, 0.0)
        G = (self.hessian(p1, ap * p1) - self.hessian(-p1, -ap * p1)) / (2 * q1)
        scale = self.C * self.R**2
        return K / scale, G / scale, ap


CASES = [(2, 8.0, 0.3), (3, 8.0, 0.3), (7, 8.0, 0.3), (5, 40.0, 0.1), (12, 40.0, -0.2)]


@pytest.mark.parametrize(("l", "slenderness", "nu"), CASES)
def test_pencil_matches_energy_functional(l, slenderness, nu):
    sph = AxisymmetricSphere(l, slenderness, nu)
    K, G, ap = sph.pencil()
    C, D, R = sph.C, sph.D, sph.R
    assert ap == pytest.approx(-R / (2 * (1 + nu) * (C + D / R**2)), rel=1e-7)
    Ks, Gs = ref.pencil(l, slenderness, nu)
    Kt, Gt = ref.pencil(l, slenderness, nu, family="toroidal")
    scale_k, scale_g = np.abs(Ks).max(), np.abs(Gs).max()
    np.testing.assert_allclose(K[:2, :2], Ks, rtol=0, atol=2e-6 * scale_k)
    np.testing.assert_allclose(G[:2, :2], Gs, rtol=0, atol=2e-6 * scale_g)
    assert K[2, 2] == pytest.approx(Kt[0, 0], rel=2e-6)
    assert G[2, 2] == pytest.approx(Gt[0, 0], rel=2e-6, abs=2e-6 * scale_g)
    # spheroidal and toroidal modes decouple
    assert np.abs(K[:2, 2]).max() < 1e-6 * scale_k
    assert np.abs(G[:2, 2]).max() < 1e-6 * scale_g


def test_pencil_terms_from_energy_functional():
    """The prebuckling-bending term is O(beta) and visible at R/h = 3."""
    l, s, nu = 4, 3.0, 0.3
    sph = AxisymmetricSphere(l, s, nu)
    K, G, _ = sph.pencil()
    _, g_off = ref.pencil(l, s, nu, bending_prestress=False)
    _, g_on = ref.pencil(l, s, nu)
    np.testing.assert_allclose(G[:2, :2], g_on, atol=2e-6 * np.abs(g_on).max())
    assert np.abs(g_on - g_off).max() > 100 * 2e-6 * np.abs(g_on).max()


def test_eigenvalue_from_energy_functional():
    l, s, nu = 6, 15.0, 0.3
    sph = AxisymmetricSphere(l, s, nu)
    K, G, _ = sph.pencil()
    mu = np.linalg.eigvals(np.linalg.solve(K[:2, :2], -G[:2, :2])).real
    q = 1 / mu[mu > 0].max()
    p = q * sph.C / sph.R
    E = 2.5
    assert p == pytest.approx(ref.buckling_pressure(l, s, nu, E=E, R=sph.R), rel=1e-6)


def test_quadrature_converged():
    a = AxisymmetricSphere(9, 30.0, 0.3, n_quad=90)
    b = AxisymmetricSphere(9, 30.0, 0.3, n_quad=200)
    for kw in ({"a": 0.01, "b": 0.02}, {"b": 0.03, "c": 0.01, "alpha": -0.002}):
        assert a.energy(0.3, **kw) == pytest.approx(b.energy(0.3, **kw), rel=1e-12)


# ---------------------------------------------------------------- the formulas


@pytest.mark.parametrize("l", [2, 5, 9, 30])
def test_matrices_symmetric_and_k_positive(l):
    for s in (10.0, 100.0):
        K, G = ref.pencil(l, s, 0.3)
        np.testing.assert_array_equal(K, K.T)
        np.testing.assert_array_equal(G, G.T)
        assert np.all(np.linalg.eigvalsh(K) > 0)


def test_units_and_scaling():
    p = ref.buckling_pressure(9, 30.0)
    assert ref.buckling_pressure(9, 30.0, E=3.0) == pytest.approx(3 * p, rel=1e-14)
    assert ref.buckling_pressure(9, 30.0, R=7.0) == pytest.approx(p, rel=1e-14)
    l, pc = ref.critical(30.0)
    assert l == 9 and pc == pytest.approx(p)


def test_degree_zero_and_one():
    s, nu = 30.0, 0.3
    beta = 1 / (12 * s * s)
    cr = 1 / (s * (1 - nu * nu))  # C / R for E = 1
    q0 = 2 * (1 + nu) * (1 + beta) ** 2 / (1 - 2 * beta)
    assert ref.buckling_pressure(0, s, nu) == pytest.approx(q0 * cr, rel=1e-12)
    K, G = ref.pencil(1, s, nu)
    # the rigid translation a = b: no stiffness and no load stiffness
    np.testing.assert_allclose(K @ ref.TRANSLATION, 0, atol=1e-12)
    np.testing.assert_allclose(G @ ref.TRANSLATION, 0, atol=1e-12)
    q1 = (1 + nu) * (1 + 4 * beta) * (1 + beta)
    p1 = ref.buckling_pressure(1, s, nu)
    assert math.isfinite(p1) and p1 == pytest.approx(q1 * cr, rel=1e-12)
    # both are membrane-type (order E h / R), far above the critical pressure
    assert min(ref.buckling_pressure(0, s, nu), p1) > 10 * ref.zoelly(s, nu)
    # the toroidal l = 1 mode is a rigid rotation: no stiffness, no load stiffness
    Kt, Gt = ref.pencil(1, s, nu, family="toroidal")
    assert Kt[0, 0] == 0 and abs(Gt[0, 0]) < 1e-14
    assert ref.buckling_pressure(1, s, nu, family="toroidal") == math.inf
    assert ref.buckling_pressure(0, s, nu, family="toroidal") == math.inf
    with pytest.raises(ValueError):
        ref.buckling_pressure(-1, s, nu)


def test_toroidal_modes_far_above():
    s = 50.0
    lc, pc = ref.critical(s)
    for l in range(2, 40):
        assert ref.buckling_pressure(l, s, family="toroidal") > 20 * pc


@pytest.mark.parametrize("nu", [0.0, 0.3, 0.45])
def test_zoelly_limit_and_first_order_term(nu):
    c1 = ref.first_order_coefficient(nu)["total"]
    assert c1 == pytest.approx(-(3 + nu + nu * nu) / math.sqrt(12 * (1 - nu * nu)))
    prev = None
    for s in (1e3, 1e4, 1e5):
        lam, p = ref.envelope(s, nu)
        r = p / ref.zoelly(s, nu)
        dev = abs((r - 1) * s - c1)
        assert dev < 30 / s  # O(h/R) remainder of the slope
        if prev is not None:
            assert dev < 0.2 * prev
        prev = dev
        assert lam == pytest.approx(math.sqrt(12 * (1 - nu * nu)) * s, rel=5 / math.sqrt(s))
        # integer degrees: above the envelope by at most 1 / (2 lambda_c)
        l, pl = ref.critical(s, nu)
        rl = pl / ref.zoelly(s, nu)
        assert r - 1e-12 <= rl <= r + 1.02 / (2 * math.sqrt(12 * (1 - nu * nu)) * s)
        assert abs(l - ref.zoelly_degree(s, nu)) < 1.0


def test_first_order_parts():
    nu, s = 0.3, 1e4
    parts = ref.first_order_coefficient(nu)
    assert parts["total"] == pytest.approx(-1.02586, abs=1e-5)
    pci = ref.zoelly(s, nu)
    for name in ("prebuckling_strain", "load_stiffness"):
        _, p = ref.envelope(s, nu, **{name: False})
        assert (p / pci - 1) * s == pytest.approx(parts["total"] - parts[name], abs=5e-3)
    _, p = ref.envelope(s, nu, prebuckling_strain=False, load_stiffness=False)
    assert (p / pci - 1) * s == pytest.approx(parts["kinematics"], abs=5e-3)


def test_known_values():
    """The exact critical ratios at R/h = 30, 50, 100 (nu = 0.3)."""
    expect = {30.0: (9, 0.967957), 50.0: (12, 0.980251), 100.0: (18, 0.990561)}
    for s, (l, r) in expect.items():
        lc, p = ref.critical(s)
        assert lc == l
        assert p / ref.zoelly(s) == pytest.approx(r, abs=1e-6)


# ------------------------------------------------------------- against pshell


@pytest.mark.slow
def test_pshell_buckle_close_to_exact():
    from petsc4py import PETSc

    from pshell.jobs.buckle import run_buckle
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions

    s = 20.0
    ds, _ = run_buckle(ShellOptions(slenderness=s), MeshOptions(level=4),
                       ImperfectionOptions(), nev=40, comm=PETSc.COMM_WORLD)
    ds = PETSc.COMM_WORLD.tompi4py().bcast(ds, root=0)
    pci = ref.zoelly(s)
    deg, p = ds.degree.values, ds.pressure_over_pci.values
    checked = 0
    for l in set(deg.tolist()):
        vals = p[deg == l]
        if len(vals) == 2 * l + 1:
            exact = ref.buckling_pressure(l, s) / pci
            # the discrete pressures lie above (Rayleigh-Ritz) and within 0.2 %
            assert exact < vals.mean() < exact * 1.002
            checked += 1
    assert checked >= 2
