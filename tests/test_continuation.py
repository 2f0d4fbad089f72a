"""Pseudo-arc-length continuation on algebraic problems with known answers."""

import math

import algebraic as alg
import numpy as np
import pytest

from continuation import Continuation, ContinuationOptions, OptionsError, switch_branch

pytestmark = pytest.mark.mpi


def _trace(problem, x0, mu0, **kw):
    cont = Continuation(problem, ContinuationOptions(**kw))
    return cont, cont.run(problem.vec(x0), mu0)


def _on_curve(branch, residual):
    return max(abs(residual(p)) for p in branch.points)


@pytest.mark.parametrize("x0", [1.0, -1.0])
def test_fold_both_directions(x0):
    # x^2 + mu = 0 from x = +-1 (mu = -1), parameter first increasing: through
    # the fold at mu = 0 and back down the other half of the parabola
    _cont, br = _trace(alg.fold(), [x0, 0.0], -1.0, ds=0.1, max_steps=60, mu_min=-1.5)
    assert br.stop_reason == "parameter_bound"
    assert [e.kind for e in br.events] == ["fold"]
    ev = br.events[0]
    assert abs(ev.mu) <= 1e-6 and ev.located
    assert ev.multiplicity == 1
    assert np.sign(br.points[-1].observed["x0"]) == -np.sign(x0)
    assert _on_curve(br, lambda p: p.observed["x0"] ** 2 + p.mu) < 1e-9
    # the half with J > 0 (x > 0) is stable; the fold's critical mode is x
    n = [p.n_negative for p in br.points]
    assert n[0] == (0 if x0 > 0 else 1) and n[-1] == 1 - n[0]
    assert abs(ev.eigenvalues[0]) < 1e-4 and abs(ev.eigenvalues[1] - 2.0) < 1e-8
    mode = ev.modes[0].getArray()
    full = np.concatenate(ev.modes[0].getComm().tompi4py().allgather(mode))
    assert abs(full[0]) > 0.999 * np.linalg.norm(full)


def test_truss_limit_load_and_snap_through():
    P_star = alg.truss_limit_load()
    _cont, br = _trace(alg.truss(), [0.0, 0.0], 0.0, ds=0.1, max_steps=300, max_events=2)
    assert br.stop_reason == "max_events"
    kinds = [e.kind for e in br.events]
    assert kinds == ["fold", "fold"]
    first, second = br.events
    assert abs(first.mu / P_star - 1) < 1e-6
    assert abs(second.mu / P_star + 1) < 1e-6  # the inverted truss, by symmetry
    assert (first.n_negative_before, first.n_negative_after) == (0, 1)
    # apex height at the limit load: l^3 = a^2 l0
    a, b = alg.TRUSS["a"], alg.TRUSS["b"]
    ys = math.sqrt((a * a * math.hypot(a, b)) ** (2 / 3) - a * a)
    assert abs(b + first.point.observed["x1"] - ys) < 1e-3
    assert abs(b + second.point.observed["x1"] + ys) < 1e-3


def test_pitchfork_branch_point_and_switch():
    prob = alg.pitchfork()
    cont, br = _trace(prob, [0.0, 0.0], -0.97, ds=0.1, max_steps=30, mu_max=0.5)
    assert [e.kind for e in br.events] == ["branch_point"]
    ev = br.events[0]
    assert abs(ev.mu) <= 1e-6 and ev.multiplicity == 1
    assert (ev.n_negative_before, ev.n_negative_after) == (0, 1)
    sides = []
    for sign in (1, -1):
        new = switch_branch(cont, ev, sign=sign)
        x = np.array([p.observed["x0"] for p in new.points[1:]])
        mu = np.array([p.mu for p in new.points[1:]])
        assert len(x) >= 5 and len(set(np.sign(x))) == 1
        sides.append(np.sign(x[0]))
        assert np.allclose(x**2, mu, atol=1e-9)  # on x^2 = mu, not back on x = 0
        assert all(p.n_negative == 0 for p in new.points[1:])  # supercritical: stable
    assert sides[0] == -sides[1]  # the two signs of the mode: the two halves


def test_double_eigenvalue_with_constraint():
    prob = alg.double_pitchfork()
    _cont, br = _trace(prob, [0.0, 0.0, 0.0, 0.0], -0.93, ds=0.1, max_steps=20, mu_max=0.6)
    assert [e.kind for e in br.events] == ["branch_point"]
    ev = br.events[0]
    assert ev.multiplicity == 2 and abs(ev.mu) <= 1e-6
    assert np.all(np.abs(ev.eigenvalues[:2]) < 1e-5)
    assert br.points[0].n_negative == 0 and br.points[-1].n_negative == 2


def test_cluster_split_into_events():
    # two crossings 5 % apart are two events; within cluster_tol they are one
    def f(x, mu):
        return np.array([(1 - mu) * x[0], (1.05 - mu) * x[1]])

    def jac(x, mu):
        return np.diag([1 - mu, 1.05 - mu])

    prob = alg.DenseProblem(f, jac, lambda x, mu: np.zeros(2), 2)
    for tol, mults in ((1e-3, [1, 1]), (0.08, [2])):
        _c, br = _trace(prob, [0.0, 0.0], 0.63, ds=0.5, ds_max=0.5, max_steps=3,
                        cluster_tol=tol, ds_event=1.0)
        assert [e.multiplicity for e in br.events] == mults
        assert abs(br.events[0].mu - 1.0) < 1e-6
        if len(mults) == 2:
            assert abs(br.events[1].mu - 1.05) < 1e-6 * 1.05


def test_full_bordered_matrix_gives_same_path():
    paths = []
    for full in (False, True):
        prob = alg.truss()
        cont = Continuation(prob, ContinuationOptions(ds=0.1, max_steps=25),
                            force_full_bordered=full)
        br = cont.run(prob.vec([0.0, 0.0]), 0.0)
        paths.append(np.array([p.mu for p in br.points]))
        if full:
            assert cont.solver.n_fallbacks > 0
    assert paths[0].shape == paths[1].shape
    assert np.allclose(paths[0], paths[1], rtol=1e-10, atol=1e-14)


def test_secant_predictor_traces_the_same_curve():
    _c, br = _trace(alg.fold(), [1.0, 0.0], -1.0, ds=0.1, max_steps=60, mu_min=-1.5,
                    predictor="secant")
    assert [e.kind for e in br.events] == ["fold"] and abs(br.events[0].mu) < 1e-6
    assert _on_curve(br, lambda p: p.observed["x0"] ** 2 + p.mu) < 1e-9


def test_gives_up_with_reason_and_keeps_points():
    # x = sqrt(1 - mu) ends at mu = 1: once the end is closer than the step, the
    # corrector fails (no solution on the arc-length plane; beyond the end a residual
    # that is not finite) at every step size down to ds_min, and the run stops there
    # with its converged points
    prob = alg.branch_end()
    cont = Continuation(prob, ContinuationOptions(ds=0.1, ds_min=1e-3, max_steps=200,
                                                  newton_target_it=6))
    attempts = []   # (step size, converged) of every corrector run
    point_at = cont.point_at

    def recorded(a, sigma, direction=None):
        new = point_at(a, sigma, direction)
        attempts.append((sigma, new is not None))
        return new

    cont.point_at = recorded
    br = cont.run(prob.vec([1.0, 0.0]), 0.0)
    assert br.stop_reason == "step_size"
    assert len(br.points) > 10 and all(p.mu < 1.0 for p in br.points)
    assert _on_curve(br, lambda p: p.observed["x0"] - math.sqrt(1.0 - p.mu)) < 1e-9
    last = max(i for i, (_, ok) in enumerate(attempts) if ok)
    failed = [s for s, _ok in attempts[last + 1:]]
    assert len(failed) >= 2 and not any(ok for _, ok in attempts[last + 1:])
    # halved after each failure; the next step, half the last attempted, is below ds_min
    assert np.allclose(np.array(failed[1:]), np.array(failed[:-1]) / 2, rtol=1e-12)
    assert failed[-1] >= 1e-3 > failed[-1] / 2
    assert br.stats["rejected_steps"] >= len(failed)
    ds = br.to_dataset()
    assert ds.attrs["stop_reason"] == br.stop_reason and ds.sizes["step"] == len(br.points)


def test_target_stop_and_dataset():
    _c, br = _trace(alg.truss(), [0.0, 0.0], 0.0, ds=0.1, max_steps=300, target_name="x1",
                    target_value=-0.35, n_eigenvalues=2)
    assert br.stop_reason == "target"
    assert br.points[-2].observed["x1"] > -0.35 >= br.points[-1].observed["x1"]
    ds = br.to_dataset()
    assert ds["eig"].dims == ("step", "mode") and ds["eig"].shape == (len(br.points), 2)
    assert list(ds.event_kind.values) == ["fold"]
    assert int(ds.event_step[0]) == int(np.nonzero(ds.is_event.values)[0][0])
    # eigenvalues of J along the path: one crosses zero at the fold
    lo = ds["eig"].min("mode").values
    step = int(ds.event_step[0])
    assert np.all(lo[:step - 1] > 0) and np.all(lo[step + 2:] < 0)


@pytest.mark.parametrize("kw, word", [
    ({"ds": 0.0}, "ds"), ({"ds": 2.0}, "ds_max"), ({"max_steps": 0}, "max_steps"),
    ({"direction": 0}, "direction"), ({"predictor": "cubic"}, "predictor"),
    ({"mu_min": 1.0, "mu_max": 0.0}, "mu_min"), ({"target_name": "x"}, "target_value"),
    ({"cluster_tol": 0.5}, "cluster_tol"), ({"n_eigenvalues": 1.5}, "n_eigenvalues"),
])
def test_options_are_validated(kw, word):
    with pytest.raises(OptionsError, match=word):
        ContinuationOptions(**kw)


def test_chord_corrector_finds_the_same_limit_loads_with_fewer_factorisations():
    P_star = alg.truss_limit_load()
    runs = {}
    for rate in (0.0, 0.5):
        cont, br = _trace(alg.truss(), [0.0, 0.0], 0.0, ds=0.1, max_steps=300, max_events=2,
                          chord_rate=rate)
        assert [e.kind for e in br.events] == ["fold", "fold"]
        assert abs(br.events[0].mu / P_star - 1) < 1e-6
        assert abs(br.events[1].mu / P_star + 1) < 1e-6
        runs[rate] = (br.stats["factorizations"], br.stats["newton_iterations"],
                      sum(p.chord_its for p in br.points))
    assert runs[0.0][2] == 0 < runs[0.5][2]
    assert runs[0.5][0] < runs[0.0][0]


def test_chord_rate_is_validated():
    with pytest.raises(OptionsError, match="chord_rate"):
        ContinuationOptions(chord_rate=1.0)
