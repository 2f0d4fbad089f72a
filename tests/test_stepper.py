"""The continuation as an iterator: veto hook, per-branch statistics, and resuming
from a checkpoint to the same branch."""

import pickle

import algebraic as alg
import numpy as np
import pytest
from mpi4py import MPI

from continuation import Continuation, ContinuationOptions

pytestmark = pytest.mark.mpi

OPTS = {"ds": 0.1, "max_steps": 60, "max_events": 2, "n_eigenvalues": 2}


def _same(a, b):
    assert a.sizes == b.sizes
    for name in a.data_vars:
        x, y = a[name].values, b[name].values
        if x.dtype.kind in "fc":
            assert np.allclose(x, y, rtol=1e-10, atol=1e-12, equal_nan=True), name
        else:
            assert np.array_equal(x, y), name


def test_iterator_gives_the_points_of_run():
    prob = alg.truss()
    ref = Continuation(prob, ContinuationOptions(**OPTS)).run(prob.vec([0, 0]), 0.0)
    cont = Continuation(prob, ContinuationOptions(**OPTS))
    seen = [p.mu for p in cont.steps(prob.vec([0, 0]), 0.0)]
    assert cont.branch.stop_reason == ref.stop_reason == "max_events"
    regular = [p.mu for p in ref.points if not p.is_event]
    assert np.allclose(seen, regular, rtol=0, atol=1e-14)


def test_a_veto_shortens_the_steps():
    prob = alg.truss()
    cont = Continuation(prob, ContinuationOptions(**OPTS))
    br = cont.run(prob.vec([0, 0]), 0.0, accept=lambda new, old: new.step_size <= 0.03)
    steps = [p.step_size for p in br.points[1:] if not p.is_event]
    assert steps and max(steps) <= 0.03
    assert br.stats["rejected_steps"] >= 2  # 0.1 -> 0.05 -> 0.025 at the first step


def test_statistics_are_per_branch():
    prob = alg.truss()
    cont = Continuation(prob, ContinuationOptions(**OPTS))
    first = cont.run(prob.vec([0, 0]), 0.0)
    second = cont.run(prob.vec([0, 0]), 0.0)
    fresh = Continuation(prob, ContinuationOptions(**OPTS)).run(prob.vec([0, 0]), 0.0)
    for key in ("factorizations", "newton_iterations", "eigensolves", "rejected_steps"):
        assert second.stats[key] == fresh.stats[key] == first.stats[key], key


@pytest.mark.parametrize("stop_at", [0, 1, 7, 23])
def test_resumed_run_gives_the_same_branch(stop_at):
    # the truss through both limit loads with the eigenvalue monitor and the secant
    # predictor (both carry state from point to point)
    prob = alg.truss()
    opts = ContinuationOptions(predictor="secant", **OPTS)
    ref = Continuation(prob, opts).run(prob.vec([0, 0]), 0.0).to_dataset()
    cont = Continuation(prob, opts)
    it = cont.steps(prob.vec([0, 0]), 0.0)
    for _ in range(stop_at + 1):
        next(it)
    state = cont.state()
    it.close()
    rank = MPI.COMM_WORLD.rank
    blob = MPI.COMM_WORLD.bcast(pickle.dumps(state) if rank == 0 else None, root=0)
    again = Continuation(prob, opts)  # a new run: nothing of the first survives
    for _ in again.steps(None, 0.0, resume=pickle.loads(blob)):
        pass
    out = again.branch
    assert out.stats["resumed"] == 1
    _same(out.to_dataset(), ref)
    assert [e.kind for e in out.events] == ["fold", "fold"]


def test_resume_restores_the_eigenvalue_monitor_exactly():
    # the tracker's block in its own (Fortran) order, so that BLAS rounds as in the
    # uninterrupted run (a C-ordered copy changed a resumed shell run by roundoff: 2e-10
    # relative in t_mu next to a fold), and its call count, which seeds the random block
    # after a reset (a monitor repair)
    prob = alg.truss()
    opts = ContinuationOptions(**OPTS)
    cont = Continuation(prob, opts)
    it = cont.steps(prob.vec([0, 0]), 0.0)
    for _ in range(6):
        next(it)
    state = cont.state()
    block, calls = cont.tracker.block.copy(), cont.tracker._calls
    it.close()
    assert calls == state["tracker_calls"] > 0
    rank = MPI.COMM_WORLD.rank
    blob = MPI.COMM_WORLD.bcast(pickle.dumps(state) if rank == 0 else None, root=0)
    again = Continuation(prob, opts)
    again._restore(pickle.loads(blob))
    assert again.tracker._calls == calls
    assert again.tracker.block.flags.f_contiguous and cont.tracker.block.flags.f_contiguous
    assert np.array_equal(again.tracker.block, block)


def test_state_outside_the_iterator_is_refused():
    cont = Continuation(alg.truss(), ContinuationOptions(**OPTS))
    with pytest.raises(RuntimeError, match="between two yields"):
        cont.state()
