"""Distributed == serial: residuals, tangents, imperfections, solutions.

Collective tests: under ``mpiexec -n 2`` each rank also builds the same model
on COMM_SELF and compares with the distributed one through the original
(serial) vertex numbering.  Serially they compare a model with itself built
twice, which still checks the numbering helpers.
"""

import numpy as np
import pytest
from petsc4py import PETSc

from helpers import get_natural, make_model, set_natural
from pshell.problems.controls import PressureControl, VolumeControl
from pshell.problems.solve import solve_static

pytestmark = pytest.mark.mpi


def _pair(**kw):
    return make_model(PETSc.COMM_WORLD, **kw), make_model(PETSc.COMM_SELF, **kw)


@pytest.mark.parametrize("control", ["pressure", "volume"])
def test_residual_and_tangent_match_serial(control):
    par, ser = _pair(level=3, slenderness=40.0, lam=2.0, sigma=0.01, seed=4)
    cls = PressureControl if control == "pressure" else VolumeControl
    pp, ps = cls(par), cls(ser)
    nv = par.local.n_vertices_global
    rng = np.random.default_rng(11)
    u = 0.01 * rng.standard_normal((nv, 3))
    extra = 1e-3 * rng.standard_normal(pp.n_extra)
    d = rng.standard_normal((nv, 3))
    de = rng.standard_normal(pp.n_extra)
    mu = 2e-4 if control == "pressure" else 0.99 * par.reference_volume
    out = []
    for prob in (pp, ps):
        w, v = prob.create_vec(), prob.create_vec()
        set_natural(prob, w, u, extra)
        set_natural(prob, v, d, de)
        F, Jv, Fm = prob.create_vec(), prob.create_vec(), prob.create_vec()
        prob.residual(w, mu, F)
        J = prob.create_matrix()
        prob.jacobian(w, mu, J)
        J.mult(v, Jv)
        prob.dF_dmu(w, mu, Fm)
        out.append([get_natural(prob, x) for x in (F, Jv, Fm)])
    for (a, ae), (b, be) in zip(out[0], out[1], strict=True):
        scale = max(np.abs(b).max(), np.abs(be).max(), 1e-300)
        assert np.abs(a - b).max() <= 1e-12 * scale
        assert np.abs(ae - be).max() <= 1e-12 * scale


def test_imperfection_field_independent_of_ranks():
    par, ser = _pair(level=2, sigma=0.3, seed=9)
    fp = _qd_by_gid(par)[:, :, 0] / _qd_by_gid(ser)[:, :, 0]
    assert np.allclose(fp, 1.0, rtol=1e-12)
    # sigma = 0 is the perfect shell exactly, whatever the seed
    from pshell.options import ImperfectionOptions

    gid = par.local.cell_gid
    assert np.array_equal(ImperfectionOptions(0.0, 5).factors(gid, par.local.n_cells_global),
                          np.ones(gid.size))
    perfect = make_model(PETSc.COMM_WORLD, level=2, sigma=0.0, seed=1)
    perfect2 = make_model(PETSc.COMM_WORLD, level=2, sigma=0.0, seed=2)
    assert np.array_equal(_qd_by_gid(perfect), _qd_by_gid(perfect2))
    assert np.abs(_qd_by_gid(par)[:, 0, 0] / _qd_by_gid(perfect)[:, 0, 0] - 1).max() > 0.1


def _qd_by_gid(model):
    loc = model.local
    parts = loc.comm.tompi4py().allgather((loc.cell_gid[loc.owned_cells], model.qd))
    out = np.empty((loc.n_cells_global,) + model.qd.shape[1:])
    for g, q in parts:
        out[g] = q
    return out


def test_reference_volume_and_limit_points_match():
    par, ser = _pair(level=3)
    assert abs(par.reference_volume - ser.reference_volume) < 1e-13
    from pshell.shell.model import limit_points

    lp = limit_points(par, np.zeros_like(par.local.points))
    ls = limit_points(ser, np.zeros_like(ser.local.points))
    if par.comm.tompi4py().rank == 0:
        assert np.abs(lp - ls).max() < 1e-14


@pytest.mark.parametrize("lam", [0.25, 4.0])
def test_orthotropic_solution_identical_on_ranks(lam):
    par, ser = _pair(level=3, slenderness=50.0, lam=lam)
    p = 0.1 * par.shell.material.p_classical(50.0)
    res = []
    for m in (par, ser):
        prob = PressureControl(m)
        w, r = solve_static(prob, p)
        assert r.converged
        res.append((get_natural(prob, w)[0], prob.observe(w, p)))
    (ua, oa), (ub, ob) = res
    assert np.abs(ua - ub).max() <= 1e-10 * np.abs(ub).max()
    for k in ("w_mean", "w_min", "w_max", "volume", "energy_membrane", "energy_bending"):
        assert abs(oa[k] - ob[k]) <= 1e-10 * abs(ob[k]), k
