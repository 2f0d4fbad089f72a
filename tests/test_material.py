"""Orthotropic material of the study and its validation."""

import math

import numpy as np
import pytest

from pshell.errors import InputError
from pshell.shell.material import Material, validate_slenderness


def test_isotropic_limit():
    m = Material(lam=1.0, E=2.0, nu=0.3)
    d = 1 - 0.09
    assert np.allclose(m.Q, [[2 / d, 0.6 / d, 0], [0.6 / d, 2 / d, 0], [0, 0, 2 / 2.6]])


def test_orthotropic_rules():
    m = Material(lam=4.0, nu=0.3)
    assert m.E_m == 1.0 and m.E_z == 4.0
    assert math.isclose(m.nu_zm, 0.6) and math.isclose(m.nu_mz, 0.15)
    assert math.isclose(m.nu_zm / m.E_z, m.nu_mz / m.E_m)  # reciprocity
    assert math.isclose(m.G, 2.0 / (2 * (1 + math.sqrt(0.6 * 0.15))))
    assert np.allclose(m.Q, m.Q.T)
    v = Material(lam=4.0, nu=0.3, poisson_rule="volume")
    assert math.isclose(max(v.nu_zm, v.nu_mz), 0.3)
    z = Material(lam=4.0, fixed_modulus="zonal")
    assert z.E_z == 1.0 and z.E_m == 0.25
    g = Material(lam=4.0, fixed_modulus="geometric-mean")
    assert math.isclose(g.E_m * g.E_z, 1.0)


def test_p_stiff_and_local():
    m = Material(lam=1.0)
    assert math.isclose(m.p_local(50), m.p_classical(50))
    assert math.isclose(m.p_stiff(50), m.p_classical(50))


@pytest.mark.parametrize("kw, msg", [
    ({"lam": 0.0}, "lam"), ({"lam": -2.0}, "lam"), ({"lam": float("nan")}, "lam"),
    ({"nu": 1.0}, "not positive definite"), ({"nu": -1.2}, "not positive definite"),
    ({"E": 0.0}, "Young"), ({"poisson_rule": "x"}, "poisson_rule"),
    ({"fixed_modulus": "x"}, "fixed_modulus"),
])
def test_invalid_material(kw, msg):
    with pytest.raises(InputError, match=msg):
        Material(**kw)


@pytest.mark.parametrize("s, msg", [(0.0, "h <= 0"), (-5.0, "h <= 0"), (1.0, "h >= R"),
                                    (0.5, "h >= R")])
def test_invalid_slenderness(s, msg):
    with pytest.raises(InputError, match=msg):
        validate_slenderness(s)


def test_cap_weight_is_a_c1_step():
    from pshell.shell.material import cap_weight

    theta = np.linspace(0.0, 30.0, 3001)
    w = cap_weight(theta, 10.0)
    assert np.all(w[theta <= 10.0] == 0.0) and np.all(w[theta >= 20.0] == 1.0)
    assert math.isclose(float(cap_weight(15.0, 10.0)), 0.5)
    assert np.all(np.diff(w) >= 0.0)
    slope = np.gradient(w, theta)
    assert abs(slope[1000]) < 1e-3 and abs(slope[2000]) < 1e-3   # C1 at both ends
    assert math.isclose(slope.max(), 1.5 / 10.0, rel_tol=1e-3)


@pytest.mark.parametrize("lam", [0.1, 0.25, 4.0, 10.0])
def test_isotropic_cap_material_keeps_poisson_term_and_huber_shear(lam):
    m = Material(lam=lam, nu=0.3, poisson_rule="volume")
    Q, Qi = m.Q, m.Q_isotropic
    assert Qi[0, 1] == pytest.approx(Q[0, 1], rel=1e-14)
    assert Qi[2, 2] == Q[2, 2]
    assert Qi[0, 0] == Qi[1, 1] == pytest.approx(math.sqrt(Q[0, 0] * Q[1, 1]), rel=1e-14)
    # isotropic: the in-plane shear stiffness is (Q11 - Q12) / 2
    assert Qi[2, 2] == pytest.approx((Qi[0, 0] - Qi[0, 1]) / 2, rel=1e-14)
    assert np.allclose(Material(lam=1.0).Q_isotropic, Material(lam=1.0).Q, rtol=1e-15)


def test_stiffness_field_blends_towards_the_poles():
    m = Material(lam=0.1, nu=0.3, poisson_rule="volume")
    axis = np.array([0.0, 0.0, 1.0])
    assert np.array_equal(m.stiffness_field(np.ones((4, 3)), axis, 0.0), m.Q)
    theta = np.radians([0.0, 5.0, 10.0, 15.0, 20.0, 60.0, 90.0, 175.0, 180.0])
    pts = 2.0 * np.stack([np.sin(theta), 0 * theta, np.cos(theta)], axis=-1)
    Qf = m.stiffness_field(pts, axis, 10.0)
    for k in (0, 1, 2, 7, 8):
        assert np.allclose(Qf[k], m.Q_isotropic, rtol=1e-14)
    for k in (4, 5, 6):
        assert np.allclose(Qf[k], m.Q, rtol=1e-14)
    assert np.allclose(Qf[3], 0.5 * (m.Q + m.Q_isotropic), rtol=1e-12)
    assert np.linalg.eigvalsh(Qf).min() > 0.0
