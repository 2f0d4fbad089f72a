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
