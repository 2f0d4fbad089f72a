"""Events inside one step, the verified eigenvalue monitor and singular tangents,
on algebraic problems with known answers."""

import math

import algebraic as alg
import numpy as np
import pytest

from continuation import Continuation, ContinuationOptions

pytestmark = pytest.mark.mpi


def _trace(problem, x0, mu0, **kw):
    cont = Continuation(problem, ContinuationOptions(**kw))
    return cont, cont.run(problem.vec(x0), mu0)


def small_snap(a: float) -> alg.DenseProblem:
    """``x^3 - a x - mu = 0`` (energy ``x^4/4 - a x^2/2 - mu x``) with a stiff second
    unknown: a hysteresis loop of width ``4 (a/3)^(3/2)`` in ``mu``, folds at
    ``x = -+sqrt(a/3)``, ``mu = +-(2a/3) sqrt(a/3)``."""
    return alg.DenseProblem(lambda x, mu: np.array([x[0] ** 3 - a * x[0] - mu, 2 * x[1]]),
                            lambda x, mu: np.array([[3 * x[0] ** 2 - a, 0.0], [0.0, 2.0]]),
                            lambda x, mu: np.array([-1.0, 0.0]), 2)


def test_two_folds_inside_one_step_are_both_found():
    # the case: a = 0.003 (a loop 0.06 wide in x), ds = 0.1, ds_max = 0.2
    a = 0.003
    _c, br = _trace(small_snap(a), [-1.0, 0.0], -1.0 + a, ds=0.1, ds_max=0.2,
                    max_steps=40, mu_max=0.5)
    mu_f = 2 * a / 3 * math.sqrt(a / 3)
    assert [e.kind for e in br.events] == ["fold", "fold"]
    assert abs(br.events[0].mu - mu_f) < 1e-7 and abs(br.events[1].mu + mu_f) < 1e-7
    assert [(e.n_negative_before, e.n_negative_after) for e in br.events] == [(0, 1), (1, 0)]
    x = [e.point.observed["x0"] for e in br.events]
    assert np.allclose(x, [-math.sqrt(a / 3), math.sqrt(a / 3)], atol=5e-4)
    steps = [p.step_size for p in br.points if not p.is_event]
    assert max(steps) > 0.1  # the loop lies inside a step, not resolved by short steps


def test_fold_and_branch_point_inside_one_step_are_separated():
    # E = x0^3/3 + mu x0 + (x0 - c) x1^2 / 2: a fold at x0 = 0 (mu = 0) and, on the
    # same path (x1 = 0), a branch point where x0 = c, 0.02 further along
    c = 0.02

    def f(x, mu):
        return np.array([x[0] ** 2 + mu + x[1] ** 2 / 2, (x[0] - c) * x[1]])

    def jac(x, mu):
        return np.array([[2 * x[0], x[1]], [x[1], x[0] - c]])

    prob = alg.DenseProblem(f, jac, lambda x, mu: np.array([1.0, 0.0]), 2)
    # max_index_jump = 2: a user allows index jumps of 2 (they do not halve the step)
    _c, br = _trace(prob, [-1.0, 0.0], -1.0, ds=0.1, ds_max=0.2, max_steps=30, mu_min=-1.5,
                    max_index_jump=2)
    kinds = [(e.kind, e.multiplicity) for e in br.events]
    assert kinds == [("fold", 1), ("branch_point", 1)]
    fold, bp = br.events
    assert abs(fold.mu) < 1e-6 and abs(bp.mu + c * c) < 1e-6
    assert abs(bp.point.observed["x0"] - c) < 1e-4


def eigenvalue_loop(eps: float) -> alg.DenseProblem:
    """``F = J x`` with ``J = diag(mu^2 - eps, 2)``: on the trivial branch an eigenvalue
    dips below 0 between the branch points ``mu = -+sqrt(eps)``; the index is 0 on both
    sides and ``mu`` is monotone (no fold)."""
    return alg.DenseProblem(lambda x, mu: np.array([(mu * mu - eps) * x[0], 2 * x[1]]),
                            lambda x, mu: np.diag([mu * mu - eps, 2.0]),
                            lambda x, mu: np.array([2 * mu * x[0], 0.0]), 2)


@pytest.mark.parametrize("factor", [2.0, 0.0])
def test_an_eigenvalue_loop_between_two_stable_points_is_found(factor):
    # with the step cap (factor 2) the steps shorten towards the dip; without it a
    # step spans the whole dip and the parabola through three points reveals it
    eps = 1e-4
    _c, br = _trace(eigenvalue_loop(eps), [0.0, 0.0], -0.55, ds=0.2, ds_max=0.2,
                    max_steps=12, mu_max=0.5, n_eigenvalues=1, eig_step_factor=factor)
    assert [e.kind for e in br.events] == ["branch_point", "branch_point"]
    r = math.sqrt(eps)
    assert abs(br.events[0].mu + r) < 1e-6 and abs(br.events[1].mu - r) < 1e-6
    assert [(e.n_negative_before, e.n_negative_after) for e in br.events] == [(0, 1), (1, 0)]


def test_step_cap_follows_the_eigenvalue_nearest_zero():
    _c, br = _trace(eigenvalue_loop(1e-4), [0.0, 0.0], -0.55, ds=0.2, ds_max=0.2,
                    max_steps=12, mu_max=0.5, n_eigenvalues=1, eig_step_factor=2.0)
    _c, free = _trace(eigenvalue_loop(1e-4), [0.0, 0.0], -0.55, ds=0.2, ds_max=0.2,
                      max_steps=12, mu_max=0.5, n_eigenvalues=1, eig_step_factor=0.0)
    before = [p.step_size for p in br.points[1:] if not p.is_event and -0.3 < p.mu < -0.01]
    assert min(before) < 0.1 and all(p.step_size == 0.2 for p in free.points[1:3])


def bulk_drop() -> alg.DenseProblem:
    """``F = J x``, ``J = diag(1.0, 1.1, ..., 1.6, 5 - 10 mu)``: an eigenvalue comes down
    from above the tracked block and crosses 0 at ``mu = 0.5``, a direction the
    monitor's warm-started block (exact eigenvectors of the others) never contains."""
    bulk = 1.0 + 0.1 * np.arange(7)

    def jac(x, mu):
        return np.diag(np.append(bulk, 5.0 - 10.0 * mu))

    return alg.DenseProblem(lambda x, mu: jac(x, mu) @ x, jac,
                            lambda x, mu: np.append(np.zeros(7), -10.0 * x[7]), 8)


def test_monitor_is_repaired_where_it_contradicts_the_inertia():
    cont, br = _trace(bulk_drop(), np.zeros(8), 0.0, ds=0.05, ds_max=0.05, max_steps=16,
                      n_eigenvalues=2, eig_step_factor=0.0)
    assert [e.kind for e in br.events] == ["branch_point"]
    assert abs(br.events[0].mu - 0.5) < 1e-6
    for p in br.points:
        if p.is_event:  # located points carry the event's verified eigenpairs instead
            continue
        lam = 5.0 - 10.0 * p.mu
        if p.n_negative and abs(lam) < 1.05:
            # past the crossing the nearest two are 5 - 10 mu and 1.0
            assert np.allclose(p.eigenvalues, [lam, 1.0], atol=1e-5), (p.mu, p.eigenvalues)
        elif p.n_negative and abs(lam) > 1.15:
            # then the negative one leaves the window of the two nearest 0
            assert np.allclose(p.eigenvalues, [1.0, 1.1], atol=1e-5), (p.mu, p.eigenvalues)
        elif not p.n_negative:
            assert np.all(p.eigenvalues > 0)
    assert br.stats["monitor_repairs"] >= 1
    assert max(p.monitor_check for p in br.points) >= 1


def test_verified_event_modes_hold_the_whole_cluster():
    # two crossings 1e-4 apart in mu: one event of multiplicity 2 (cluster_tol) whose
    # modes come from the verified solver, both of them
    def jac(x, mu):
        return np.diag([1 - mu, 1.0001 - mu, 3.0])

    prob = alg.DenseProblem(lambda x, mu: jac(x, mu) @ x, jac, lambda x, mu: np.zeros(3), 3)
    _c, br = _trace(prob, [0.0, 0.0, 0.0], 0.7, ds=0.5, ds_max=0.5, max_steps=2,
                    ds_event=1.0, n_event_modes=0)
    ev = br.events[0]
    assert ev.multiplicity == 2 and len(ev.modes) >= 2
    assert np.all(np.abs(ev.eigenvalues[:2]) < 2e-4)


def test_a_step_of_ds_event_is_accepted_and_a_longer_one_is_not():
    # two eigenvalues cross 0 together at mu = 1: an index jump of 2
    def jac(x, mu):
        return np.diag([1 - mu, 1 - mu])

    prob = alg.DenseProblem(lambda x, mu: jac(x, mu) @ x, jac, lambda x, mu: np.zeros(2), 2)
    _c, br = _trace(prob, [0.0, 0.0], 0.8, ds=0.5, ds_max=0.5, max_steps=2, ds_event=0.3)
    first = [p for p in br.points if not p.is_event][1]
    assert first.step_size == 0.25 and first.n_negative == 2
    _c, br = _trace(prob, [0.0, 0.0], 0.8, ds=0.3, ds_max=0.3, max_steps=2, ds_event=0.3)
    first = [p for p in br.points if not p.is_event][1]
    assert first.step_size == 0.3 and first.n_negative == 2


def test_null_pivots_are_reported_and_a_step_avoids_them():
    prob = alg.pitchfork()
    cont = Continuation(prob, ContinuationOptions(ds=0.5, ds_max=0.5, max_steps=3))
    at = cont.start(prob.vec([0.0, 0.0]), 0.0)  # J = diag(0, 2): singular
    assert at.n_zero == 1
    # from mu = -0.5 the first step of 0.5 would land on the branch point exactly
    br = cont.run(prob.vec([0.0, 0.0]), -0.5)
    first = br.points[1]
    assert first.n_zero == 0 and abs(first.step_size - 0.45) < 1e-12
    assert br.to_dataset()["n_zero_pivots"].values.max() == 0
    assert [e.kind for e in br.events] == ["branch_point"] and abs(br.events[0].mu) < 1e-6
