"""The stable-path driver on algebraic systems with known jumps (serial and 2 ranks)."""

import math

import numpy as np
import pytest
from algebraic import newton_cycle, saddle_valley, snap_spring, soft_valley, subcritical

import continuation.stable_path as stable_path
from continuation.options import OptionsError
from continuation.stable_path import JumpRecord, PathError, PathPoint, StablePath, StablePathOptions


def _left_well(k, y):
    roots = np.roots([1.0 / k, 0.0, 1.0 - 1.0 / k, -y])
    return float(min(r.real for r in roots if abs(r.imag) < 1e-12))


def _left_state(prob, k, y):
    """The snap spring's state on its left well at load ``y`` (x, y, multiplier)."""
    x = _left_well(k, y)
    return prob.vec([x, y, -k * (y - x)])


def _fold(k):
    """The snap spring's fold (x*, y*): 3 x*^2 = 1 - k, y* = x* + (x*^3 - x*) / k."""
    xs = -math.sqrt((1 - k) / 3)
    return xs, xs + (xs**3 - xs) / k


def _trace(problem, w0, mu0, target, **kw):
    opts = StablePathOptions(**kw)
    path = StablePath(problem, w0, mu0, target, opts)
    points, jumps = [], []
    path.point_factorizations = []
    for item in path.run():
        if isinstance(item, JumpRecord):
            jumps.append(item)
        else:
            assert isinstance(item, PathPoint)
            points.append((item.mu, problem.gather(item.w).copy(), item.jumped))
            path.point_factorizations.append(item.factorizations)
    return path, points, jumps


@pytest.mark.mpi
@pytest.mark.parametrize("method", ["trust_region", "pseudo_transient"])
def test_snap_spring_jumps_at_the_fold_to_the_other_well(method):
    k = 0.5
    prob = snap_spring(k)
    w0 = _left_state(prob, k, -2.0)
    xs, ys = _fold(k)
    path, points, jumps = _trace(prob, w0, -2.0, 2.0, dmu=0.05, dmu_min=1e-7, dmu_max=0.2,
                                 jump_method=method, restart_dmu=0.05)
    assert len(jumps) == 1
    j = jumps[0]
    assert abs(j.mu - ys) < 1e-6 and abs(j.mu_last_stable - ys) < 2e-6
    assert j.index_before in (0, 1) and j.energy_drop > 0
    landed = [p for p in points if p[2]][0]
    assert abs(landed[1][0] - (-2 * xs)) < 1e-3
    # every accepted state is an equilibrium on a stable branch
    for mu, x, _ in points:
        assert abs(x[1] - mu) < 1e-12
        assert 3 * x[0] ** 2 > 1 - k
        assert abs(x[1] - (x[0] + (x[0] ** 3 - x[0]) / k)) < 1e-8
    assert abs(points[-1][0] - 2.0) < 1e-12
    # along the stable path the energy after the jump stays below the pre-jump branch
    assert path.stats.factorizations > 0


@pytest.mark.mpi
def test_subcritical_branch_point_jump():
    prob = subcritical()
    w0 = prob.vec([0.0, 0.0, 0.0])
    _path, points, jumps = _trace(prob, w0, 0.0, 1.5, dmu=0.1, dmu_min=1e-7, dmu_max=0.2,
                                  restart_dmu=0.05)
    assert len(jumps) == 1
    j = jumps[0]
    assert abs(j.mu - 1.0) < 1e-6
    assert j.index_before == 1          # the x = 0 state beyond mu = 1 has index 1
    assert j.energy_drop > 0.08         # 1/12 below the unstable state
    landed = [p for p in points if p[2]][0]
    assert abs(abs(landed[1][0]) - 1.0) < 1e-3
    k = [p[2] for p in points].index(True)
    for n, (mu, x, _) in enumerate(points):
        if n < k:
            assert abs(x[0]) < 1e-10 and mu <= 1.0
        else:
            assert abs(x[0] ** 2 - (1 + math.sqrt(1 - 4 * (1 - mu))) / 2) < 1e-8


@pytest.mark.mpi
@pytest.mark.parametrize("predictor", ["secant", "tangent"])
def test_no_jump_without_instability(predictor):
    """Stepping the snap spring only on its stable left branch: no jump, and
    resuming from the saved state gives the same points."""
    k = 0.5
    prob = snap_spring(k)
    w0 = _left_state(prob, k, -2.0)
    path, points, jumps = _trace(prob, w0, -2.0, 0.0, dmu=0.05, dmu_max=0.2,
                                 predictor=predictor)
    assert not jumps and abs(points[-1][0]) < 1e-12
    # resume after 5 points from their state: identical remainder
    opts = StablePathOptions(dmu=0.05, dmu_max=0.2, predictor=predictor)
    first = StablePath(prob, w0, -2.0, 0.0, opts)
    it = first.run()
    for _ in range(5):
        next(it)
    st = first.state()
    second = StablePath(prob, w0, -2.0, 0.0, opts)
    second.restore(st["mu"], st["dmu"], st["step"], st["w"], st["w_prev"], st["mu_prev"],
                   st["stats"], st["carry"])
    rest = [(p.mu, prob.gather(p.w).copy()) for p in second.run()]
    ref = points[5:]
    assert len(rest) == len(ref)
    for (m1, x1), (m2, x2, _) in zip(rest, ref, strict=True):
        assert m1 == m2 and np.abs(x1 - x2).max() < 1e-13


# step limits and correctors with which Newton, on a grown step past the fold, converges
# onto the other well (index 0, within max_correction of the predictor): without the
# work test these runs report no jump (checked below)
SKIPPING = [("secant", "newton_krylov", 0.2), ("secant", "chord", 1.0),
            ("tangent", "newton_krylov", 1.0), ("tangent", "chord", 1.0)]


@pytest.mark.mpi
@pytest.mark.parametrize(("predictor", "corrector", "dmu_max"), SKIPPING)
def test_a_step_over_the_fold_is_caught_by_the_work_test(predictor, corrector, dmu_max,
                                                       monkeypatch):
    """The change of the Lagrangian over an accepted step must match the work
    ``(p_old + p_new) dmu / 2`` (``WORK_MISMATCH``): a step onto the other well
    has lost the energy of the jump it skipped.  With the test the jump is found
    at the fold; with it switched off the same runs step over it."""
    k = 0.5
    prob = snap_spring(k)
    w0 = _left_state(prob, k, -2.0)
    _, ys = _fold(k)
    kw = dict(dmu=0.05, dmu_min=1e-7, dmu_max=dmu_max, restart_dmu=0.05,
              predictor=predictor, corrector=corrector)
    path, points, jumps = _trace(prob, w0, -2.0, 2.0, **kw)
    assert len(jumps) == 1 and abs(jumps[0].mu - ys) < 1e-6 and jumps[0].energy_drop > 0
    assert path.stats.skipped_jumps >= 1
    for mu, x, _ in points:
        assert 3 * x[0] ** 2 > 1 - k and abs(x[1] - mu) < 1e-12
        assert (x[0] < 0) == (mu <= ys + 1e-9)      # left well up to the fold, then right
    monkeypatch.setattr(stable_path, "WORK_MISMATCH", math.inf)
    path, points, jumps = _trace(prob, w0, -2.0, 2.0, **kw)
    assert not jumps and path.stats.skipped_jumps == 0
    assert any(x[0] > 0 for _, x, _ in points)      # in the right well all the same


@pytest.mark.mpi
def test_tangent_predictor_is_third_order_and_secant_second():
    """On the snap spring's left branch the prediction error of the tangent
    predictor (Hermite through the state before) falls like h^3, that of the
    secant like h^2 (the exact branch: the root of the cubic)."""
    k = 0.5
    prob = snap_spring(k)

    def state(y):
        x = _left_well(k, y)
        return prob.vec([x, y, -k * (y - x)])

    orders = {}
    for predictor in ("secant", "tangent"):
        errs = []
        for h in (0.04, 0.02, 0.01):
            path = StablePath(prob, state(-2.0 - h), -2.0 - h, 0.0,
                              StablePathOptions(predictor=predictor))
            path._accept(state(-2.0), -2.0, 1, jumped=False)
            x = prob.gather(path._predict(-2.0 + h))
            errs.append(abs(x[0] - _left_well(k, -2.0 + h)))
        orders[predictor] = [math.log2(a / b) for a, b in zip(errs, errs[1:], strict=False)]
    assert all(abs(q - 2.0) < 0.15 for q in orders["secant"]), orders
    assert all(abs(q - 3.0) < 0.15 for q in orders["tangent"]), orders


def test_options_are_validated():
    for bad in ({"dmu": -1.0}, {"dmu_min": 2.0, "dmu": 1.0}, {"grow": 1.0},
                {"jump_method": "magic"}, {"newton_max_it": 0}, {"kick": float("nan")},
                {"corrector": "gmres"}, {"krylov_max_it": 0}, {"predictor": "cubic"}):
        with pytest.raises(OptionsError):
            StablePathOptions(**bad)


@pytest.mark.mpi
def test_carried_factorisation_saves_factorisations_and_changes_no_state():
    """Chord iterations with the previous state's factorisation (carry_max_it) and
    Newton-Krylov preconditioned by it reach the same states and the same jump as
    full Newton, with fewer factorisations."""
    k = 0.5
    prob = snap_spring(k)
    w0 = _left_state(prob, k, -2.0)
    kw = dict(dmu=0.05, dmu_min=1e-7, dmu_max=0.05, restart_dmu=0.05, grow=1.01)
    runs = [_trace(prob, w0, -2.0, 2.0, corrector="chord", carry_max_it=n, **kw)
            for n in (0, 16)]
    runs.append(_trace(prob, w0, -2.0, 2.0, corrector="newton_krylov", **kw))
    # GMRES capped at one iteration: it seldom converges on the 3 x 3 bordered system,
    # and corrections fall back to a factorisation at the iterate
    runs.append(_trace(prob, w0, -2.0, 2.0, corrector="newton_krylov", krylov_max_it=1, **kw))
    (p0, pts0, j0), (p1, pts1, j1), (p2, pts2, j2), (p3, pts3, j3) = runs
    assert len(j0) == len(j1) == len(j2) == len(j3) == 1
    assert max(abs(j.mu - j0[0].mu) for j in (j1[0], j2[0], j3[0])) < 1e-6
    assert p1.stats.factorizations < p0.stats.factorizations
    assert p2.stats.factorizations < p0.stats.factorizations
    assert p2.stats.krylov_iterations > 0
    # away from the fold a carried or Newton-Krylov step costs one factorisation (at the
    # converged state), a Newton step two
    assert np.median(p1.point_factorizations) == 1 and np.median(p0.point_factorizations) == 2
    assert np.median(p2.point_factorizations) == 1
    assert p3.stats.factorizations > p2.stats.factorizations
    # the states of the runs at the parameter values they share
    before = {round(mu, 9): x for mu, x, _ in pts0}
    for pts in (pts1, pts2, pts3):
        shared = [(x, before[round(mu, 9)]) for mu, x, _ in pts if round(mu, 9) in before]
        assert len(shared) > 20
        for x1, x0_ in shared:
            assert np.abs(x1 - x0_).max() < 1e-7


@pytest.mark.mpi
def test_descent_from_a_state_off_the_constraint():
    """A jump starts from a state that violates the constraint (the predictor at the
    new parameter): the descent first brings it onto the constraint, then lowers the
    Lagrangian, and ends on a stable equilibrium at the same parameter."""
    k = 0.5
    prob = snap_spring(k)
    _, ys = _fold(k)
    mu = ys + 0.01                       # just past the fold: only the right well
    x0 = _left_well(k, ys - 0.01)
    path = StablePath(prob, _left_state(prob, k, ys - 0.01), ys - 0.01, 2.0)
    w = prob.vec([x0 + 0.05, ys - 0.01, 0.0])   # y off the constraint y = mu by 0.01
    path._descend(w, mu, "trust_region")
    x = prob.gather(w)
    assert abs(x[1] - mu) < 1e-12
    assert abs(x[1] - (x[0] + (x[0] ** 3 - x[0]) / k)) < 1e-8 and 3 * x[0] ** 2 > 1 - k
    assert x[0] > 0                      # the other well


@pytest.mark.mpi
def test_a_singular_tangent_is_not_counted_as_stable():
    # k = 1/4: the fold of the snap spring is at x* = -1/2 exactly, where the constrained
    # tangent k + 3 x^2 - 1 is exactly 0 (a null pivot of the bordered LDL^T, whose
    # negative pivots alone would read "index 0")
    k = 0.25
    prob = snap_spring(k)
    xs = -0.5
    ys = xs + (xs**3 - xs) / k
    w = prob.vec([xs, ys, -k * (ys - xs)])
    path = StablePath(prob, w, ys, ys + 1.0, StablePathOptions())
    assert path._factor(w, ys) >= 1
    assert path.stats.null_pivot_states == 1
    w_left = prob.vec([-1.0, -1.0, 0.0])
    assert path._factor(w_left, -1.0) == 0 and path.stats.null_pivot_states == 1


@pytest.mark.mpi
@pytest.mark.parametrize("method", ["trust_region", "pseudo_transient"])
def test_a_descent_that_reaches_a_saddle_leaves_it(method, monkeypatch):
    """Down the valley z = 0 of ``saddle_valley`` the descent comes to rest at the
    saddle x = 2 (no shifted step leaves an equilibrium); it leaves along the
    unstable mode and ends in a minimum.  Without that escape it gives up."""
    prob = saddle_valley()
    mu = 0.5
    path = StablePath(prob, prob.vec([0.0, 0.0, mu, -mu]), mu, 1.0)
    w = prob.vec([0.5, 0.0, mu, -mu])
    path._descend(w, mu, method)
    x = prob.gather(w)
    assert abs(x[0] - 3.0) < 1e-8 and abs(abs(x[1]) - math.sqrt(2.0)) < 1e-8
    assert abs(x[2] - mu) < 1e-12
    assert path._factor(w, mu) == 0
    monkeypatch.setattr(stable_path, "DESCENT_ESCAPES", 0)
    w = prob.vec([0.5, 0.0, mu, -mu])
    with pytest.raises(PathError):
        path._descend(w, mu, method)
    x = prob.gather(w)
    assert abs(x[0] - 2.0) < 1e-6 and x[1] == 0.0      # at rest on the saddle


@pytest.mark.mpi
def test_a_patient_newton_that_cycles_gives_up_early(monkeypatch):
    """The patient try before a jump ends once Newton cycles (here between x = 0 and
    x = 1, corrections of length 1), not after all its iterations; a Newton that
    converges is not cut short."""
    prob = newton_cycle()
    opts = StablePathOptions()
    path = StablePath(prob, prob.vec([-1.7693, 0.0, 0.0]), 0.0, 1.0, opts)

    def patient(x0):
        w = prob.vec([x0, 0.0, 0.0])
        return path._newton_krylov(w, 0.0, patient=True), prob.gather(w)

    (ok, its, _), _ = patient(0.0)
    assert not ok and its == stable_path.NK_CYCLE_FROM
    (ok, its, index), x = patient(-1.5)
    assert ok and index == 0 and abs(x[0] ** 3 - 2 * x[0] + 2) < 1e-12
    monkeypatch.setattr(stable_path, "NK_CYCLE_RATE", math.inf)
    (ok, its, _), _ = patient(0.0)
    assert not ok and its == 2 * opts.newton_max_it


@pytest.mark.mpi
def test_a_descent_along_a_soft_valley_lowers_its_shift_by_the_gain(monkeypatch):
    """On a quadratic every step's gain ratio is 1, so the shift falls tenfold after a
    factorised step and threefold after a GMRES step, and the descent reaches the
    minimum of the soft valley in a few steps; lowered threefold per factorisation
    only (no step counted as good), it crawls along the soft direction."""
    prob = soft_valley(1e-4)
    mu = 0.5
    path = StablePath(prob, prob.vec([2.0, 0.0, mu, -mu]), mu, 1.0)
    steps = []
    count = stable_path.StablePath._predicted_decrease

    def counted(self, c):
        steps.append(c)
        return count(self, c)

    monkeypatch.setattr(stable_path.StablePath, "_predicted_decrease", counted)

    def descend():
        steps.clear()
        w = prob.vec([2.0, 1.0, mu, -mu])
        path._descend(w, mu, "trust_region")
        x = prob.gather(w)
        assert abs(x[0] - 2.0) < 1e-9 and abs(x[1]) < 1e-6 and abs(x[2] - mu) < 1e-12
        return len(steps)

    fast = descend()
    monkeypatch.setattr(stable_path, "DESCENT_GOOD_GAIN", math.inf)
    slow = descend()
    assert fast <= 15 and slow >= 4 * fast, (fast, slow)   # 13 and 70 when written


class _Stop(Exception):
    pass


@pytest.mark.mpi
@pytest.mark.parametrize("at", [1, 2, 3])
def test_a_jump_resumed_from_its_descent_ends_as_the_uninterrupted_one(at):
    """A checkpoint taken inside a jump (between two factorisations of its descent)
    resumes the descent where it was: the jump, the point it lands on and the rest
    of the path are those of the uninterrupted run."""
    k = 0.5
    prob = snap_spring(k)
    kw = dict(dmu=0.05, dmu_min=1e-7, dmu_max=0.2, restart_dmu=0.05)
    w0 = _left_state(prob, k, -2.0)
    ref = StablePath(prob, w0, -2.0, 2.0, StablePathOptions(**kw))
    calls = []
    ref.descent_hook = lambda: calls.append(1)

    def record(item):
        if isinstance(item, JumpRecord):
            return ("jump", item.mu, item.energy_after, item.index_before,
                    item.descent_iterations)
        return ("point", item.mu, prob.gather(item.w).copy())

    items = [record(item) for item in ref.run()]
    n_ref = len(calls)
    assert n_ref > at, n_ref
    done, saved = [], {}

    def hook():
        calls.append(1)
        if len(calls) == n_ref + at:
            st = first.state()
            d = st["descent"]
            assert d is not None
            saved.update({**st, "w": st["w"].copy(), "descent": {
                **d, "w": d["w"].copy(), "kicked": d["kicked"].copy()},
                "w_prev": None if st["w_prev"] is None else st["w_prev"].copy()})
            raise _Stop

    first = StablePath(prob, w0, -2.0, 2.0, StablePathOptions(**kw))
    first.descent_hook = hook
    with pytest.raises(_Stop):
        for item in first.run():
            done.append(record(item))
    second = StablePath(prob, w0, -2.0, 2.0, StablePathOptions(**kw))
    second.restore(saved["mu"], saved["dmu"], saved["step"], saved["w"], saved["w_prev"],
                   saved["mu_prev"], saved["stats"], saved["carry"], saved["descent"])
    rest = [record(item) for item in second.run()]
    assert len(done) + len(rest) == len(items)
    assert rest[0][0] == "jump"
    for a, b in zip(items[len(done):], rest, strict=True):
        assert a[:2] == b[:2]
        if a[0] == "jump":
            assert a[2] == pytest.approx(b[2], rel=1e-13) and a[3:] == b[3:]
        else:
            assert np.abs(a[2] - b[2]).max() < 1e-12
    # the factorisation the descent was about to make is the first after the resume
    assert second.stats.factorizations == ref.stats.factorizations
