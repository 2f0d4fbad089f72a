"""Branch switching by the normal form at simple branch points (algebraic problems)."""

import dataclasses

import algebraic as alg
import numpy as np
import pytest

from continuation import Continuation, ContinuationOptions, normal_form, switch_branch

pytestmark = pytest.mark.mpi

DS = 0.1


def _primary(problem, x0, mu0, **kw):
    """The trivial branch through its first branch point, and that event."""
    opts = dict(ds=DS, ds_max=DS, max_steps=30, mu_min=-1.0, mu_max=1.0, max_events=1)
    opts.update(kw)
    cont = Continuation(problem, ContinuationOptions(**opts))
    br = cont.run(problem.vec(x0), mu0)
    assert [e.kind for e in br.events] == ["branch_point"]
    return cont, br.events[0]


def _full(problem, v):
    return problem.gather(v)


def _x_mu(branch):
    pts = branch.points[1:]  # off the branch point
    return (np.array([p.observed["x0"] for p in pts]), np.array([p.mu for p in pts]))


def test_transcritical_normal_form_coefficients():
    # x^2 - mu x: along zeta = (z, 0), z = +-1, g = -s dmu + z s^2 (b1 = -1, b2 = 2z)
    prob = alg.transcritical()
    cont, ev = _primary(prob, [0.0, 0.0], -0.97)
    assert ev.multiplicity == 1 and abs(ev.mu) < 1e-6
    nf = normal_form(cont, ev)
    z = _full(prob, nf.zeta)
    assert abs(abs(z[0]) - 1) < 1e-12 and abs(z[1]) < 1e-12
    zs = np.sign(z[0])
    assert nf.kind == "transcritical"
    assert abs(nf.a) < 1e-12
    assert abs(nf.b1 + 1) < 1e-8
    assert abs(nf.b2 * zs - 2) < 1e-8
    assert abs(nf.b3) < 1e-8
    assert abs(nf.dmu_ds * zs - 1) < 1e-8  # the branch x = mu
    assert abs(nf.mu_star) < 1e-12  # the located point corrected by lam / b1
    for sign, (tw, tmu) in zip((1, -1), nf.directions, strict=True):
        t = _full(prob, tw)
        assert abs(cont.norm(tw, tmu) - 1) < 1e-12
        # tangent of x = mu, sign of s along zeta
        assert np.allclose([t[0], t[1], tmu], sign * zs * np.array([1, 0, 1]) / np.sqrt(2),
                           atol=1e-8)
    nf.destroy()


def test_transcritical_switch_traces_both_sides():
    prob = alg.transcritical()
    cont, ev = _primary(prob, [0.0, 0.0], -0.97)
    sides = []
    for sign in (1, -1):
        br = switch_branch(cont, ev, sign=sign)
        x, mu = _x_mu(br)
        assert len(x) >= 10
        assert br.points[0].mu == ev.point.mu  # the branch starts at the branch point
        assert np.allclose(x, mu, atol=1e-9)  # on x = mu, not back on x = 0
        assert max(p.residual_norm for p in br.points) < 1e-9
        # the first point at the full step ds, and no step shrinking after it
        first = br.points[1]
        assert abs(first.step_size - DS) < 1e-12
        assert abs(np.hypot(x[0], mu[0] - ev.mu) - DS) < 1e-6
        assert min(p.step_size for p in br.points[1:]) >= DS / 2
        side = np.sign(mu - ev.mu)
        assert len(set(side)) == 1
        sides.append(side[0])
        # exchange of stability: x = mu is stable above mu* and unstable below
        assert all(p.n_negative == (0 if side[0] > 0 else 1) for p in br.points[1:])
    assert sorted(sides) == [-1, 1]  # one half on each side of mu*


def test_pitchfork_normal_form_and_both_halves():
    # x^3 - mu x: g = -s dmu + s^3 (b1 = -1, b2 = 0, b3 = 6): x = +-sqrt(mu)
    prob = alg.pitchfork()
    cont, ev = _primary(prob, [0.0, 0.0], -0.97)
    nf = normal_form(cont, ev)
    assert nf.kind == "pitchfork"
    assert abs(nf.b2) < 1e-10
    assert abs(nf.b3 / nf.b1 + 6) < 1e-7
    assert abs(nf.d2mu_ds2 - 2) < 1e-7  # mu = s^2
    tw, tmu = nf.directions[0]
    assert tmu == 0.0 and abs(cont.norm(tw, tmu) - 1) < 1e-12
    nf.destroy()
    signs = []
    for sign in (1, -1):
        br = switch_branch(cont, ev, sign=sign)
        x, mu = _x_mu(br)
        assert len(x) >= 10 and len(set(np.sign(x))) == 1
        signs.append(np.sign(x[0]))
        assert np.allclose(x**2, mu, atol=1e-9)
        assert np.all(mu > ev.mu)  # supercritical: both halves above mu*
        assert all(p.n_negative == 0 for p in br.points[1:])
        # the predictor with the curvature is close: the first point converges fast
        assert abs(br.points[1].step_size - DS) < 1e-12 and br.points[1].newton_its <= 3
        assert br.stats["switch_kind"] == "pitchfork"
    assert signs[0] == -signs[1]


def test_two_fold_point_is_refused_in_one_line():
    prob = alg.double_pitchfork()
    cont, ev = _primary(prob, [0.0] * 4, -0.93, mu_max=0.6)
    assert ev.multiplicity == 2
    for call in (lambda: normal_form(cont, ev), lambda: switch_branch(cont, ev, sign=1)):
        with pytest.raises(ValueError) as err:
            call()
        msg = str(err.value)
        assert "\n" not in msg
        for word in ("2-fold branch point", "not implemented", "imperfection", "mode"):
            assert word in msg
    # the same cluster reported as a simple event: refused by its eigenvalues
    with pytest.raises(ValueError, match="2-fold branch point.*cluster_tol"):
        normal_form(cont, dataclasses.replace(ev, multiplicity=1))
    # an explicit mode is the caller's choice: the circle of branches r^2 = mu
    br = switch_branch(cont, ev, sign=1, mode=ev.modes[0])
    pts = br.points[1:]
    assert len(pts) >= 5 and br.stats["switch_kind"] == "explicit_mode"
    r2 = np.array([p.observed["x0"] ** 2 + p.observed["x1"] ** 2 for p in pts])
    assert np.allclose(r2, [p.mu for p in pts], atol=1e-9)


def test_degenerate_point_is_refused():
    # F linear in x (two modes far apart): b2 = b3 = 0, no bifurcating branch
    def f(x, mu):
        return np.array([(mu - 0.5) * x[0], (2.0 - mu) * x[1]])

    prob = alg.DenseProblem(f, lambda x, mu: np.diag([mu - 0.5, 2.0 - mu]),
                            lambda x, mu: np.array([x[0], -x[1]]), 2)
    cont, ev = _primary(prob, [0.0, 0.0], 0.03)
    with pytest.raises(ValueError, match="degenerate"):
        switch_branch(cont, ev)
    with pytest.raises(ValueError, match="sign"):
        switch_branch(cont, ev, sign=0)
