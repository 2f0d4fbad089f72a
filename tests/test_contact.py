"""Self-contact penalty: C^2 potential, Taylor tests of gradient and Hessian on a
pancaked sphere (active pairs), symmetry, search against brute force, and the
problem with contact (serial and 2 ranks)."""

import math

import numpy as np
import pytest
from petsc4py import PETSc

from helpers import get_natural, make_model, set_natural
from pshell.options import ContactOptions
from pshell.problems.collapse import CollapseProblem
from pshell.shell.contact import brute_force_min_gap, phi_derivatives


def test_potential_is_c2_at_the_range_and_derivatives_match():
    delta, k = 0.3, 2.0
    r = np.array([delta * (1 - 1e-9), delta, delta * 1.5])
    f, f1, f2 = phi_derivatives(r, delta, k)
    assert np.abs(f).max() < 1e-24 and np.abs(f1).max() < 1e-16 and np.abs(f2[1:]).max() == 0
    r = np.linspace(0.05, 0.29, 25)
    e = 1e-6
    fp, _, _ = phi_derivatives(r + e, delta, k)
    fm, _, _ = phi_derivatives(r - e, delta, k)
    _, f1, f2 = phi_derivatives(r, delta, k)
    f1p = phi_derivatives(r + e, delta, k)[1]
    f1m = phi_derivatives(r - e, delta, k)[1]
    assert np.allclose((fp - fm) / (2 * e), f1, rtol=1e-7)
    assert np.allclose((f1p - f1m) / (2 * e), f2, rtol=1e-6)


def _state(problem, squash, rng_seed=7):
    loc = problem.model.local
    mpi = loc.comm.tompi4py()
    n = loc.n_vertices_global
    X = np.zeros((n, 3))
    X[loc.vertex_gid[loc.owned_vertices]] = loc.points[loc.owned_vertices]
    mpi.Allreduce(X.copy(), X)
    u = np.zeros_like(X)
    u[:, 2] = -(1.0 - squash) * X[:, 2]
    rng = np.random.default_rng(rng_seed)
    u += 0.002 * rng.standard_normal(u.shape)
    w = problem.create_vec()
    set_natural(problem, w, u, np.zeros(problem.n_extra))
    return w


@pytest.fixture(scope="module")
def pancake(comm):
    model = make_model(comm, level=2, slenderness=50.0)
    prob = CollapseProblem(model, ContactOptions())
    w = _state(prob, 0.03)
    assert prob.refresh(w)
    return prob, w


def _direction(prob, seed, extra_scale=0.0):
    """A random displacement direction (natural order, so the same on any ranks)."""
    rng = np.random.default_rng(seed)
    dv = prob.create_vec()
    set_natural(prob, dv, rng.standard_normal((prob.model.local.n_vertices_global, 3)) * 1e-3,
                rng.standard_normal(prob.n_extra) * extra_scale)
    return dv


def _assert_second_order(remainder, w, dv):
    """Remainders at eps = 0.1, 0.05, 0.025 along ``dv`` fall like eps^2."""
    errs = []
    for eps in (1e-1, 5e-2, 2.5e-2):
        w1 = w.copy()
        w1.axpy(eps, dv)
        errs.append(remainder(w1, eps))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert (orders > 1.8).all(), (errs, orders)


@pytest.mark.mpi
def test_pancake_has_active_pairs_and_positive_energy(pancake):
    prob, w = pancake
    st = prob.contact.state(prob.asm.local_displacement(w))
    assert st.n_active > 50 and st.energy > 0 and st.area > 0.5
    assert st.min_distance < prob.contact.delta


@pytest.mark.mpi
def test_contact_gradient_taylor(pancake):
    prob, w = pancake
    c = prob.contact
    u0 = prob.asm.local_displacement(w)
    dv = _direction(prob, 3)
    g = prob.create_vec()
    c.add_residual(u0, g)
    slope = g.dot(dv)
    e0 = c.state(u0).energy
    _assert_second_order(lambda w1, eps: abs(
        c.state(prob.asm.local_displacement(w1)).energy - e0 - eps * slope), w, dv)


@pytest.mark.mpi
def test_contact_hessian_taylor_and_symmetry(pancake):
    prob, w = pancake
    c = prob.contact
    u0 = prob.asm.local_displacement(w)
    dv = _direction(prob, 4)
    A = prob.create_matrix()
    A.zeroEntries()
    A.assemble()
    c.add_tangent(u0, A)
    Adv = prob.create_vec()
    A.mult(dv, Adv)
    g0 = prob.create_vec()
    c.add_residual(u0, g0)

    def remainder(w1, eps):
        g1 = prob.create_vec()
        c.add_residual(prob.asm.local_displacement(w1), g1)
        g1.axpy(-1.0, g0)
        g1.axpy(-eps, Adv)
        return g1.norm()

    _assert_second_order(remainder, w, dv)
    At = A.copy()
    At.transpose()
    At.axpy(-1.0, A)
    assert At.norm() <= 1e-12 * A.norm()


@pytest.mark.mpi
def test_full_problem_tangent_taylor_with_contact(pancake):
    prob, w = pancake
    w = w.copy()
    arr = w.getArray()
    if prob.asm.is_last:
        arr[-1] = 1e-4  # some pressure
    mu = prob.V0 * 0.5
    dv = _direction(prob, 5, extra_scale=1e-4)
    J = prob.create_matrix()
    prob.jacobian(w, mu, J)
    F0, F1, Jd = prob.create_vec(), prob.create_vec(), prob.create_vec()
    prob.residual(w, mu, F0)
    J.mult(dv, Jd)

    def remainder(w1, eps):
        prob.residual(w1, mu, F1)
        F1.axpy(-1.0, F0)
        F1.axpy(-eps, Jd)
        return F1.norm()

    _assert_second_order(remainder, w, dv)


@pytest.mark.mpi
def test_search_equals_brute_force(pancake):
    prob, w = pancake
    c = prob.contact
    x = c.positions(prob.asm.local_displacement(w))
    st = c.state(prob.asm.local_displacement(w))
    brute = brute_force_min_gap(c.X, x, c.r_exclusion)
    assert math.isclose(st.min_distance, brute, rel_tol=1e-12)


def test_brute_force_gap_on_two_points_sets():
    X = np.array([[0, 0, 1.0], [0, 0, -1.0], [0.01, 0, 1.0]])
    x = np.array([[0, 0, 0.05], [0, 0, -0.05], [0.01, 0, 1.0]])
    assert math.isclose(brute_force_min_gap(X, x, 0.5), 0.1, rel_tol=1e-12)
    assert brute_force_min_gap(X, x, 5.0) == math.inf
    x[1, 0] = math.nan
    assert math.isnan(brute_force_min_gap(X, x, 0.5))


def test_brute_force_gap_equals_all_pairs_across_chunks():
    """Each pair once (rows against the columns from the row's chunk on): the same
    minimum as all n^2 distances, for chunks smaller than n and the closest pair in
    either order or inside one chunk."""
    from scipy.spatial.distance import cdist

    rng = np.random.default_rng(3)
    X = rng.standard_normal((300, 3))
    for a, b in ((7, 250), (250, 7), (40, 41)):
        x = X + 0.05 * rng.standard_normal(X.shape)
        x[b] = x[a] + 1e-2      # gaps of contact scale (|x|^2 - 2 x.y cancels below)
        far = cdist(X, X) > 0.3
        expect = cdist(x, x)[far].min()
        for chunk in (16, 64, 512):
            assert math.isclose(brute_force_min_gap(X, x, 0.3, chunk=chunk), expect,
                                rel_tol=1e-9)


@pytest.mark.mpi
def test_unloaded_sphere_has_no_contact(comm):
    model = make_model(comm, level=2, slenderness=50.0)
    prob = CollapseProblem(model)
    w = prob.create_vec()
    assert not prob.refresh(w)
    st = prob.contact.state(prob.asm.local_displacement(w))
    assert st.n_active == 0 and st.energy == 0.0 and st.min_distance == math.inf
    _u, _e = get_natural(prob, w)


def test_contact_options_are_validated():
    from pshell.errors import InputError

    for bad in ({"stiffness": 0.5}, {"range_factor": -1.0}, {"exclusion": 1.0},
                {"margin": float("nan")}, {"enabled": 1}):
        with pytest.raises(InputError):
            ContactOptions(**bad)


def test_contact_matrix_pattern_admits_couplings(pancake):
    prob, w = pancake
    A = prob.create_matrix()
    assert A.getInfo()["nz_allocated"] > prob.asm.create_matrix().getInfo()["nz_allocated"]
    A.destroy()
    _ = PETSc


def _sheet_force(spacing_frac, gap_frac, delta=1.0, k=3.0):
    """Normal force per area on one sample above a square sample grid (spacing
    ``spacing_frac * delta``, weights s^2) at gap g, for three lateral positions
    of the sample, relative to the continuum pressure 2 pi k (delta - g)^3."""
    s = spacing_frac * delta
    g = gap_frac * delta
    n = np.arange(-12, 13) * s
    X, Y = np.meshgrid(n, n)
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    exact = 2 * math.pi * k * (delta - g) ** 3
    out = []
    for shift in ((0.0, 0.0), (0.5 * s, 0.5 * s), (0.5 * s, 0.0)):
        d = pts - np.array(shift)
        r = np.sqrt((d**2).sum(1) + g * g)
        _, f1, _ = phi_derivatives(r, delta, k)
        out.append(float((-(f1 * g / r) * s * s).sum()) / exact - 1.0)
    return np.array(out)


@pytest.mark.parametrize("gap_frac", [0.3, 0.6, 0.8, 0.9])
def test_sheet_pressure_of_the_point_sum_matches_the_continuum(gap_frac):
    """The stiffness rule k = kappa p_ci / (2 pi delta^3) rests on the continuum
    sheet pressure 2 pi k (delta - g)^3.  With samples delta/4 apart the point sum
    gives it to 3.5 % wherever the sample sits; with the default delta/2 the
    average over positions is within 3 % but one sample's force ripples by up to
    50 % at g = 0.9 delta (the README says so)."""
    fine = _sheet_force(0.25, gap_frac)
    coarse = _sheet_force(0.5, gap_frac)
    assert np.abs(fine).max() < 0.035, fine
    assert abs(coarse.mean()) < 0.03, coarse
    assert np.abs(coarse).max() < 0.55, coarse


@pytest.mark.mpi
def test_skipped_searches_change_the_pairs_as_a_search_would(comm):
    """Along a walk of small moves and a few large ones, ``update`` rebuilds exactly
    when a pair within ``(1 + margin/2) delta`` is missing from the candidates (the rule
    of a search at every call), and it skips the search after the small moves."""
    from mpi4py import MPI

    model = make_model(comm, level=2, slenderness=50.0)
    prob = CollapseProblem(model, ContactOptions())
    c = prob.contact
    w = _state(prob, 0.03)
    r1 = (1.0 + 0.5 * c.options.margin) * c.delta
    mpi = comm.tompi4py()
    changes, calls = 0, 0
    # (_direction: ~1.7e-3 per sample and unit scale; delta = 0.23, the slack <= 0.029)
    for k, scale in enumerate([0.0] + [1.0] * 4 + [30.0] + [1.0] * 3 + [60.0, 1.0]):
        w.axpy(scale, _direction(prob, 100 + k))
        u = prob.asm.local_displacement(w)
        x = c.positions(u)
        close = c._search(x, r1)
        close = close[(close[:, 0] >= c.offset) & (close[:, 0] < c.offset + c.n_mine)]
        keys = c.pairs[:, 0] * c.w.size + c.pairs[:, 1]
        expect = mpi.allreduce(not np.isin(close[:, 0] * c.w.size + close[:, 1], keys).all(),
                               op=MPI.LOR)
        changed = c.update(u)
        assert changed == expect, (k, scale)
        changes += changed
        calls += 1
    assert changes >= 2 and c.searches < calls - 3
