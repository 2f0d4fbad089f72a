"""Linear buckling of perfect spheres: clusters of 2l+1 modes of one degree,
the classical spectrum, and the stability index from inertia."""

import numpy as np
import pytest
from petsc4py import PETSc

from helpers import make_model
from pshell.analysis.modes import analytic_spectrum
from pshell.jobs.buckle import run_buckle
from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
from pshell.problems.buckling import linear_buckling
from pshell.problems.controls import PressureControl
from stability.inertia import inertia

pytestmark = pytest.mark.mpi


@pytest.fixture(scope="module")
def buckled():
    shell = ShellOptions(slenderness=20.0)
    ds, _shape = run_buckle(shell, MeshOptions(level=4), ImperfectionOptions(), nev=40,
                            comm=PETSc.COMM_WORLD)
    return PETSc.COMM_WORLD.tompi4py().bcast(ds, root=0)


def _groups(ds):
    deg = ds.degree.values
    out, start = [], 0
    for i in range(1, len(deg) + 1):
        if i == len(deg) or deg[i] != deg[start]:
            out.append((int(deg[start]), i - start, ds.pressure_over_pci.values[start:i]))
            start = i
    return out


def test_clusters_of_one_degree(buckled):
    groups = _groups(buckled)
    # R/h = 20, nu = 0.3, shallow-shell theory: l = 8 lowest (1.0037), l = 7 (1.0138),
    # l = 9 (1.048); at h/R = 0.05 the deep-shell corrections are ~5 %
    assert [g[0] for g in groups[:3]] == [8, 7, 9]
    for ell, mult, p in groups[:2]:
        assert mult == 2 * ell + 1
        ana = analytic_spectrum(20.0, 0.3, [ell])[0]
        assert abs(p.mean() / ana - 1) < 0.07
    assert np.all(buckled.degree_fraction.values > 0.95)
    # the third degree starts after a clear gap
    assert groups[2][2].min() > 1.04 * groups[1][2].max()


def test_stability_index_from_inertia():
    model = make_model(PETSc.COMM_WORLD, level=4, slenderness=20.0)
    prob = PressureControl(model)
    p_ci = model.shell.material.p_classical(20.0)
    res = linear_buckling(prob, 35, p_ci)
    J = prob.create_matrix()
    w = prob.create_vec()
    prob.jacobian(w, 0.0, J)
    assert inertia(J).index(prob.n_constraints) == 0  # the unloaded sphere is stable
    p = res.pressures
    # just above the first cluster (in the gap to the next one) on the prebuckling path
    gaps = np.nonzero(np.diff(p) > 1e-2 * p[0])[0]
    k = gaps[0] + 1
    assert k == 32  # degrees 8 and 7: 17 + 15 modes
    p_test = 0.5 * (p[k - 1] + p[k])
    w = res.prebuckling.copy()
    w.scale(p_test)
    prob.jacobian(w, p_test, J)
    assert inertia(J).index(prob.n_constraints) == k
