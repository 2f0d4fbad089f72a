"""Pinned regression values: results known to many digits, tested as tight as the
README claims them, so that a physics regression of 0.1 % (far less, mostly) fails.

Unless said otherwise the pinned numbers were computed on 2026-12-15 at commit 6bc4783
(working tree with uncommitted edits of the CLI/config/plots, none in the physics),
serially and on 2 ranks (``mpiexec -n 2``), with the very calls of these tests; the
two agreed to better than 1e-12 relative everywhere.
"""

import math

import numpy as np
import pytest
from petsc4py import PETSc

from helpers import make_model
from pshell.config import build_config
from pshell.jobs.buckle import run_buckle
from pshell.jobs.run import run_continuation
from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
from pshell.problems.controls import PressureControl, VolumeControl
from pshell.problems.solve import solve_static
from pshell.shell.material import Material

NU = 0.3


def _bcast(obj):
    return PETSc.COMM_WORLD.tompi4py().bcast(obj, root=0)


# 1, 2: critical pressure of the imperfect sphere under both controls -----------------

def _sphere_cfg(control, max_steps):
    """The demo sphere (examples/pressure.toml: R/h = 50, lam = 1, sigma = 0.001, seed 0)
    on the level-3 mesh, as tests/test_run.py builds it, stopped at the first event."""
    table = {"shell": {"slenderness": 50.0}, "mesh": {"level": 3},
             "imperfection": {"sigma": 0.001, "seed": 0}, "load": {"control": control},
             "continuation": {"max_steps": max_steps, "max_events": 1},
             "output": {"shapes": "none"}}
    return build_config(table)


# Located fold (limit point of p) of run_continuation(_sphere_cfg("pressure", 40)):
# 18 steps; 1 rank 0.9885699330751067, 2 ranks 0.988569933075127 (2e-14 apart).
P_C_PRESSURE = 0.9885699330751067
# Located fold of V of run_continuation(_sphere_cfg("volume", 60)), pressure there:
# 25 steps; 1 rank 0.9885697609266572, 2 ranks 0.98856976092665 (1e-14 apart).
# It differs from P_C_PRESSURE by 1.74e-7 relative (README: < 1e-6).
P_C_VOLUME = 0.9885697609266572


@pytest.fixture(scope="module")
def pressure_run():
    ds, _ = run_continuation(_sphere_cfg("pressure", 40), PETSc.COMM_WORLD)
    return _bcast(ds)


def _check_fold(ds):
    assert ds.attrs["stop_reason"] == "max_events"
    assert list(ds.event_kind.values) == ["fold"] and bool(ds.event_located[0])
    assert int(ds.event_multiplicity[0]) == 1 and int(ds.event_degree[0]) == 12


@pytest.mark.mpi
def test_pressure_control_critical_pressure_pinned(pressure_run):
    ds = pressure_run
    _check_fold(ds)
    assert ds.attrs["p_c_over_pci"] == pytest.approx(P_C_PRESSURE, rel=1e-6)
    assert float(ds.event_pressure_over_pci[0]) == pytest.approx(P_C_PRESSURE, rel=1e-6)


@pytest.mark.mpi
def test_volume_control_fold_at_the_pressure_limit_pinned(pressure_run):
    """Both controls locate folds of the same equilibrium path: the critical mode
    conserves volume to first order, so the limit point of p and the fold of V coincide
    (README "Volume control, same seeds": to < 1e-6 relative)."""
    vc, _ = run_continuation(_sphere_cfg("volume", 60), PETSc.COMM_WORLD)
    vc = _bcast(vc)
    _check_fold(vc)
    assert vc.attrs["control"] == "volume"
    assert vc.attrs["p_c_over_pci"] == pytest.approx(P_C_VOLUME, rel=1e-6)
    assert vc.attrs["p_c"] == pytest.approx(pressure_run.attrs["p_c"], rel=1e-6)


# 3: volume control at a prescribed volume = pressure control at that pressure ----------

# Pressure control at p = 0.1 p_ci, level 4, R/h = 50 (README "Prebuckling" table:
# w_mean/h = -0.04235 and -0.02867, dV/V0 = 2.5386e-03 and 1.7197e-03); 1 and 2 ranks
# agree to 2e-15 (w_mean) and 1e-12 (dV/V0).
PREBUCKLING = {1.0: (-0.04234655103252456, 0.0025386420576110963),
               4.0: (-0.028667939167902556, 0.001719699809020788)}


@pytest.mark.mpi
@pytest.mark.parametrize("lam", [1.0, 4.0])
def test_volume_control_returns_the_pressure_pinned(lam):
    """README: the volume-controlled solve at the same dV/V0 returns the same pressure
    (to 1e-11).  Measured: 3e-13 .. 3.4e-12 (levels 3 and 4, lam 1 and 4, 0.1 and 0.5 p_ci)."""
    slenderness = 50.0
    model = make_model(PETSc.COMM_WORLD, level=4, slenderness=slenderness, lam=lam)
    p = 0.1 * model.shell.material.p_classical(slenderness)
    pc = PressureControl(model)
    w, res = solve_static(pc, p)
    assert res.converged
    obs = pc.observe(w, p)
    w_h, dv = PREBUCKLING[lam]
    assert obs["w_mean"] * slenderness == pytest.approx(w_h, rel=1e-9)
    assert obs["dV_over_V0"] == pytest.approx(dv, rel=1e-9)
    vc = VolumeControl(model)
    w2, res2 = solve_static(vc, obs["volume"])
    assert res2.converged
    o2 = vc.observe(w2, obs["volume"])
    assert o2["pressure"] == pytest.approx(p, rel=1e-11)
    assert o2["w_mean"] == pytest.approx(obs["w_mean"], rel=1e-11)
    assert o2["volume"] == pytest.approx(obs["volume"], rel=1e-13)


# 4: linear buckling against the stored convergence table ------------------------------

# benchmarks/results/buckling_convergence.json, row R/h = 50, level 4 (README table
# "R/h = 50: lowest p/p_ci per degree", column L4), made by
# benchmarks/buckling_convergence.py with nev = 76; recomputed here 2026-12-15 at
# 6bc4783: the same to 1e-13.  Degree: (lowest p/p_ci, modes of that degree found).
BUCKLE_L4 = {12: (0.9808650946875347, 25), 13: (0.9862987796544046, 27),
             11: (1.0011005484378082, 23), 14: (1.0123265304128697, 21)}


@pytest.mark.mpi
def test_linear_buckling_level4_pinned():
    ds, _ = run_buckle(ShellOptions(slenderness=50.0), MeshOptions(level=4),
                       ImperfectionOptions(), 76, PETSc.COMM_WORLD)
    ds = _bcast(ds)
    deg, p = ds.degree.values, ds.pressure_over_pci.values
    # the lowest cluster: the 25 modes of degree 12, within 1e-3 of each other
    lowest = int(np.sum(p <= p[0] * (1 + 1e-3)))
    assert lowest == 25 and set(deg[:25]) == {12}
    order = list(dict.fromkeys(int(d) for d in deg))
    assert order == [12, 13, 11, 14]  # the order of the shallow-shell spectrum
    for ell, (p_min, count) in BUCKLE_L4.items():
        sel = deg == ell
        assert p[sel].min() == pytest.approx(p_min, rel=1e-4), ell
        assert int(sel.sum()) == count, ell
    # the first three degrees come as whole clusters of 2l+1 modes
    assert all(BUCKLE_L4[ell][1] == 2 * ell + 1 for ell in order[:3])


# 5: p_c,stiff, p_ci and p_local away from lam = 1 --------------------------------------

def _moduli(lam, fixed):
    """(E_m, E_z) with E = 1 (pshell/shell/material.py, ``fixed_modulus``)."""
    e_m = {"meridional": 1.0, "zonal": 1.0 / lam, "geometric-mean": 1.0 / math.sqrt(lam)}[fixed]
    return e_m, lam * e_m


def _poisson(lam, rule):
    """(nu_zm, nu_mz): nu_zm = nu sqrt(lam), nu_mz = nu / sqrt(lam); the volume rule
    scales nu so that max(nu_zm, nu_mz) = nu."""
    nu = NU if rule == "pressure" else NU / math.sqrt(max(lam, 1.0 / lam))
    return nu * math.sqrt(lam), nu / math.sqrt(lam)


@pytest.mark.parametrize("fixed", ["meridional", "zonal", "geometric-mean"])
@pytest.mark.parametrize("rule", ["pressure", "volume"])
@pytest.mark.parametrize("lam", [0.1, 0.25, 4.0, 10.0])
def test_reference_pressures_closed_form(lam, rule, fixed):
    s = 50.0
    m = Material(lam=lam, nu=NU, poisson_rule=rule, fixed_modulus=fixed)
    e_m, e_z = _moduli(lam, fixed)
    nu_zm, nu_mz = _poisson(lam, rule)
    # p_ci = 2 E h^2 / (R^2 sqrt(3 (1 - nu^2))), E = R = 1, h = 1/s, base nu
    p_ci = 2.0 / (s * s * math.sqrt(3.0 * (1.0 - NU * NU)))
    # p_c,stiff = 4 max(E_m, E_z) / sqrt(12 (1 - min(nu_zm, nu_mz)^2)) (h/R)^2
    p_stiff = 4.0 * max(e_m, e_z) / (math.sqrt(12.0 * (1.0 - min(nu_zm, nu_mz) ** 2)) * s * s)
    # p_local = 2 sqrt(E_m E_z) h^2 / (R^2 sqrt(3 (1 - nu_zm nu_mz)))
    p_local = 2.0 * math.sqrt(e_m * e_z) / (s * s * math.sqrt(3.0 * (1.0 - nu_zm * nu_mz)))
    assert m.p_classical(s) == pytest.approx(p_ci, rel=1e-12)
    assert m.p_stiff(s) == pytest.approx(p_stiff, rel=1e-12)
    assert m.p_local(s) == pytest.approx(p_local, rel=1e-12)
    if rule == "pressure" and fixed == "meridional":
        # reduced by hand: p_stiff / p_ci = max(1, lam) sqrt((1 - nu^2)/(1 - nu^2 min(lam, 1/lam)))
        # and p_local / p_ci = sqrt(lam)
        ratio = max(1.0, lam) * math.sqrt((1 - NU**2) / (1 - NU**2 * min(lam, 1 / lam)))
        assert m.p_stiff(s) / m.p_classical(s) == pytest.approx(ratio, rel=1e-12)
        assert m.p_local(s) / m.p_classical(s) == pytest.approx(math.sqrt(lam), rel=1e-12)


@pytest.mark.parametrize("lam, pc_over_pci, pc_over_stiff", [(0.25, 0.41514, 0.43027),
                                                             (4.0, 0.92629, 0.24001)])
def test_p_stiff_matches_the_readme_quotients(lam, pc_over_pci, pc_over_stiff):
    """README "Orthotropic, 5 seeds" quotes p_c/p_ci and p_c/p_c,stiff of the same p_c
    (5 digits each): their quotient is p_c,stiff/p_ci to their rounding (< 3e-5)."""
    m = Material(lam=lam, nu=NU)
    assert m.p_stiff(50.0) / m.p_classical(50.0) == pytest.approx(
        pc_over_pci / pc_over_stiff, rel=5e-5)
