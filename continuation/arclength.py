"""Keller's pseudo-arc-length continuation of ``F(w; mu) = 0``.

From a converged point ``z_k = (w_k, mu_k)`` with unit tangent ``t_k`` (in the
weighted norm of the problem) a step of length ``ds`` predicts
``z_k + ds t_k`` (or along the secant) and corrects it by Newton's method on

.. math::

    F(w; \\mu) = 0, \\qquad
    \\langle t_{w,k}, w - w_k \\rangle_W + t_{\\mu,k} (\\mu - \\mu_k) / \\mu_s^2 = ds,

each iteration solving the bordered system by block elimination with one
symmetric factorisation of ``J`` (:mod:`continuation.bordered`).  At the
converged point ``J`` is factorised once more: its inertia gives the
stability index and the bordered system ``[[J, F_mu], [t_k^T W, t_mu,k /
mu_s^2]] (t, t_mu) = (0, 1)`` the new tangent, oriented along ``t_k`` by
construction (its inner product with ``t_k`` is positive), so a fold is a sign
change of ``t_mu``.  The step size follows the Newton count (target
``newton_target_it``: ``ds <- ds clip((target / its)^2, 1/2, 2)``) and, with an
eigenvalue monitor, the eigenvalue nearest 0: while it approaches 0 the next
step is at most ``eig_step_factor`` times the arc length at which its linear
extrapolation reaches 0, so a crossing lands inside a step instead of a dip
being stepped over.  It is halved when the corrector fails, when the tangent
turns too much, when the stability index jumps by more than one (see the
options) or when a caller's ``accept`` hook vetoes the step, and it stays in
``[ds_min, ds_max]``.  A converged point on which MUMPS reports null pivots
(a tangent singular to working precision: neither side of a crossing) is
reported and, once per step, avoided by a 10 % shorter step.

The eigenvalue monitor is verified at every point: the number of negative
monitored eigenvalues must account for the inertia's stability index (the
negatives outside the monitored window are counted once, by Sylvester's law).
Where it does not -- an eigenvalue that came from the bulk between two points
and that a warm-started monitor missed -- the monitor is recomputed from fresh
random vectors, then by :func:`stability.eigen.verified_nearest` (whole
clusters, inertia check of the window).

The path is an iterator (:meth:`Continuation.steps`): a caller can stop it,
veto steps and see every point as it comes; :meth:`Continuation.run` consumes
it.  Statistics are per branch.  :meth:`Continuation.state` and ``resume=``
continue a run from a checkpoint.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator

import numpy as np
from petsc4py import PETSc

from stability.eigen import nearest_eigenvalues, verified_nearest
from stability.tracking import NearestTracker, free_rows

from .bordered import BorderedSolver
from .branch import Branch, Event, Point
from .cache import FactorizationCache
from .events import detect_events
from .options import ContinuationOptions

log = logging.getLogger(__name__)

DIVERGENCE = 1e3
#: residual tolerance of the eigenvalues stored per point (a monitor, not a result: events
#: rest on the inertia and compute their own eigenpairs).  Near a fold of an imperfect
#: sphere dozens of eigenvalues approach 0 together and Krylov-Schur separates them slowly;
#: 1e-4 instead of 1e-6 cuts the monitor's cost ~4-fold and moves the stored values by
#: < 1e-3 relative (measured at level 4, R/h = 100), the path not at all.
MONITOR_TOL = 1e-4
#: relative gap in |lam| that closes a cluster of the verified eigensolves (monitor repairs
#: and event modes)
CLUSTER_GAP = 1e-2
#: a step that lands on a singular tangent (MUMPS null pivots) is retried this much shorter
NULL_PIVOT_NUDGE = 0.9


class Continuation:
    """Pseudo-arc-length continuation of a problem (see :mod:`continuation.protocol`).

    Parameters
    ----------
    problem
        Object with the problem protocol.
    options
        Step control, stop criteria and event detection.
    prefix
        PETSc options prefix of the factorisations (``cont_``).
    eig_prefix
        Prefix of the SLEPc solves for eigenvalues (``stab_``).
    force_full_bordered
        Solve every bordered system with the full matrix (tests).
    """

    def __init__(self, problem, options: ContinuationOptions | None = None,
                 prefix: str = "cont_", eig_prefix: str = "stab_",
                 force_full_bordered: bool = False):
        self.problem = problem
        self.opts = options or ContinuationOptions()
        self.solver = BorderedSolver(prefix, force_full=force_full_bordered)
        self.eig_prefix = eig_prefix
        self.J = problem.create_matrix()
        self.F = problem.create_vec()
        self.Fmu = problem.create_vec()
        self.W = problem.create_vec()
        problem.weights(self.W)
        self._tmp = problem.create_vec()
        self.ms = float(problem.mu_scale)
        self.B = problem.stability_b()
        self.cache = FactorizationCache(problem, self.solver, self.J)
        self.n_newton = 0
        self.n_eigensolves = 0
        self.n_rejected = 0
        self.n_monitor_repairs = 0
        self.n_null_pivot_points = 0
        self.last_chord_its = 0
        self.branch: Branch | None = None
        self._outside = 0  # negative eigenvalues verified to lie outside the monitored window
        self._counters0: dict = {}
        self._t0 = 0.0
        self._last: Point | None = None  # the point the iterator yielded last
        self._before: Point | None = None  # and the one before it
        self._steps = 0
        self._switched = False
        self.tracker, self.free = None, None
        if self.opts.n_eigenvalues:
            try:
                self.free = free_rows(self.B, self.J, problem.n_constraints)
                self.tracker = NearestTracker(self.opts.n_eigenvalues, MONITOR_TOL,
                                              prefix=eig_prefix)
            except ValueError as err:
                log.debug("eigenvalue monitor on SLEPc: %s", err)

    # weighted geometry ---------------------------------------------------
    def wdot(self, a: PETSc.Vec, b: PETSc.Vec) -> float:
        self._tmp.pointwiseMult(self.W, a)
        return self._tmp.dot(b)

    def norm(self, dw: PETSc.Vec, dmu: float) -> float:
        return math.sqrt(max(self.wdot(dw, dw), 0.0) + (dmu / self.ms) ** 2)

    def _row(self, tw: PETSc.Vec, tmu: float) -> tuple[PETSc.Vec, float]:
        """``(W t_w, t_mu / mu_s^2)``: the arc-length row for tangent ``t``."""
        c = tw.duplicate()
        c.pointwiseMult(self.W, tw)
        return c, tmu / self.ms**2

    def cosine(self, a: Point, b: Point) -> float:
        """Weighted cosine of the angle between the tangents at two points."""
        return self.wdot(a.tw, b.tw) + a.tmu * b.tmu / self.ms**2

    # Newton corrector ------------------------------------------------------
    def correct(self, w: PETSc.Vec, mu: float, c: PETSc.Vec, d: float,
                g0: float, reuse: bool = False, max_move: float = math.inf
                ) -> tuple[bool, int, float]:
        """Newton on ``F = 0, c.w + d mu = g0`` from ``(w, mu)``; ``w`` in place.

        With ``reuse`` the first iteration keeps the factorisation in hand
        (that of the point the step starts from: a chord step, which saves one
        factorisation per step).  Fails early when a correction is larger than
        the one before (from the third iteration on: Newton is not converging)
        or when the iterate has moved farther than ``max_move`` from the
        start (it is leaving the branch).  Returns ``(converged, iterations, mu)``.
        """
        o = self.opts
        prob = self.problem
        prev = math.inf
        rate = math.inf
        self.last_chord_its = 0
        moved = w.duplicate()
        moved.set(0.0)
        dmoved = 0.0
        for it in range(1, o.newton_max_it + 1):
            prob.residual(w, mu, self.F)
            if not np.isfinite(self.F.norm()):
                return False, it, mu
            prob.dF_dmu(w, mu, self.Fmu)
            fresh = not (reuse and it == 1) and not (it >= 3 and rate <= o.chord_rate)
            if fresh:
                try:
                    self.cache.factor(w, mu)
                except PETSc.Error:
                    return False, it, mu
            elif it > 1:
                self.last_chord_its += 1
            self.n_newton += 1
            g = c.dot(w) + d * mu - g0
            self.F.scale(-1.0)
            dw, dmu = self.solver.solve(self.Fmu, c, d, self.F, -g)
            w.axpy(1.0, dw)
            mu += dmu
            moved.axpy(1.0, dw)
            dmoved += dmu
            nrm = self.norm(dw, dmu)
            dw.destroy()
            log.debug("Newton %d: |dz| = %.3e", it, nrm)
            if not np.isfinite(nrm) or nrm > DIVERGENCE * max(o.ds_max, 1.0) or (
                    it >= 3 and nrm > prev and fresh) or self.norm(moved, dmoved) > max_move:
                moved.destroy()
                return False, it, mu
            if nrm <= o.newton_stol:
                moved.destroy()
                return True, it, mu
            # a chord step that did not contract enough: factorise in the next one
            rate = nrm / prev
            prev = nrm
        moved.destroy()
        return False, o.newton_max_it, mu

    def finish(self, w: PETSc.Vec, mu: float, prev_tw: PETSc.Vec, prev_tmu: float,
               arclength: float, ds: float, its: int, tangent=None) -> Point:
        """Factorise ``J`` at a converged point: inertia, tangent, diagnostics."""
        prob = self.problem
        self.cache.factor(w, mu)
        prob.dF_dmu(w, mu, self.Fmu)
        inertia = self.solver.inertia()
        n_neg = inertia.index(prob.n_constraints)
        if tangent is None:
            c, d = self._row(prev_tw, prev_tmu)
            zero = w.duplicate()
            zero.set(0.0)
            tw, tmu = self.solver.solve(self.Fmu, c, d, zero, 1.0)
            zero.destroy()
            c.destroy()
            nrm = self.norm(tw, tmu)
            tw.scale(1.0 / nrm)
            tmu /= nrm
        else:
            tw, tmu = tangent[0].copy(), float(tangent[1])
        prob.residual(w, mu, self.F)
        pt = Point(w=w, mu=float(mu), tw=tw, tmu=float(tmu), arclength=float(arclength),
                   step_size=float(ds), newton_its=int(its), n_negative=int(n_neg),
                   residual_norm=float(self.F.norm()), observed=prob.observe(w, mu),
                   n_zero=int(inertia.zero))
        self.cache.tag(pt)
        if inertia.zero:
            self.n_null_pivot_points += 1
            log.warning("MUMPS reports %d null pivot(s) at %s = %.8e: the tangent is singular "
                        "to working precision there", inertia.zero,
                        getattr(prob, "parameter_name", "mu"), mu)
        return pt

    def _monitor(self, point: Point) -> None:
        """Eigenvalues nearest 0 at an accepted point (its J is the one factorised),
        checked against the point's inertia (see the module docstring)."""
        nev = self.opts.n_eigenvalues
        if not (nev and self.cache.holds(point)):
            return
        vals = self._monitor_values(nev, fresh=False)
        check = 0
        if not self._accounts_for(vals, point.n_negative):
            self.n_monitor_repairs += 1
            log.info("eigenvalue monitor: %d negative of %s against index %d; recomputing",
                     int(np.sum(vals < 0)), np.array2string(vals, precision=3),
                     point.n_negative)
            check = 1
            vals = self._monitor_values(nev, fresh=True)
            if not self._accounts_for(vals, point.n_negative):
                check = 2
                res = verified_nearest(self.J, self.B, nev, self.problem.n_constraints,
                                       factorization=self.solver.fac, cluster_tol=CLUSTER_GAP,
                                       prefix=self.eig_prefix)
                self.n_eigensolves += 1
                vals = np.sort(np.asarray(res.values)[:nev])
                for v in res.vectors:
                    v.destroy()
                if res.cut:
                    check = 3
                    log.warning("eigenvalue monitor at mu = %.8e not verified", point.mu)
                else:
                    # the window (-r, r) is complete: the other negatives lie below -r
                    inside = int(np.sum(np.abs(res.values) < res.radius))
                    self._outside = point.n_negative - int(np.sum(
                        np.asarray(res.values)[:inside] < 0))
        if check < 2 and len(vals) and np.all(vals < 0):
            self._outside = point.n_negative - len(vals)
        point.eigenvalues = vals
        point.monitor_check = check

    def _accounts_for(self, vals: np.ndarray, n_negative: int) -> bool:
        """Whether the monitored values explain the stability index: as many negative
        ones as the index minus those known to lie outside the window, or only
        negative ones (the window then lies inside the negative part)."""
        neg = int(np.sum(vals < 0))
        if len(vals) and neg == len(vals):
            return n_negative >= neg
        return neg == n_negative - self._outside

    def _monitor_values(self, nev: int, fresh: bool) -> np.ndarray:
        """The ``nev`` eigenvalues nearest 0 at the factorised point, sorted: by the
        tracker, warm-started from the previous block (``fresh``: from random vectors);
        where the block does not converge, by Krylov-Schur (from the tracked vectors'
        sum, or, ``fresh``, from SLEPc's own start)."""
        res = None
        if self.tracker is not None:
            if fresh:
                self.tracker.reset()
            res = self.tracker.solve(self.J, self.B, self.solver.fac, self.free)
        if res is not None and len(res) == nev:
            self.n_eigensolves += 1
        else:
            # the block did not converge in its few iterations (a dense spectrum
            # near 0, which a single-vector Krylov method separates sooner)
            start = (self.tracker.start_vector(self.J)
                     if self.tracker is not None and not fresh else None)
            res = self.eigenvalues(nev, tol=MONITOR_TOL,
                                   initial=[start] if start is not None else None)
            if start is not None:
                start.destroy()
        for v in res.vectors:
            v.destroy()
        return np.sort(np.asarray(res.values))

    def factor_at(self, point: Point) -> None:
        """Make the factorisation in hand that of ``J`` at ``point``."""
        self.cache.ensure(point)

    def verified_modes(self, point: Point, nev: int):
        """Eigenpairs nearest 0 at ``point``, whole clusters, checked by Sylvester's law
        (:func:`stability.eigen.verified_nearest`)."""
        self.cache.ensure(point)
        self.n_eigensolves += 1
        return verified_nearest(self.J, self.B, nev, self.problem.n_constraints,
                                factorization=self.solver.fac, cluster_tol=CLUSTER_GAP,
                                prefix=self.eig_prefix)

    def eigenvalues(self, nev: int, tol: float | None = None, initial: list | None = None):
        """Eigenpairs of ``J x = lam B x`` nearest 0 at the last factorised point
        (``initial``: starting vectors)."""
        self.n_eigensolves += 1
        return nearest_eigenvalues(self.J, self.B, nev, factorization=self.solver.fac,
                                   tol=tol, initial=initial, prefix=self.eig_prefix)

    def point_at(self, a: Point, sigma: float, direction=None) -> Point | None:
        """The corrected point at arc length ``sigma`` from ``a`` (None: no convergence).

        The predictor and the arc-length row follow ``direction = (tw, tmu)``
        (default: the tangent at ``a``).
        """
        tw, tmu = direction if direction is not None else (a.tw, a.tmu)
        w = a.w.copy()
        w.axpy(sigma, tw)
        mu = a.mu + sigma * tmu
        c, d = self._row(tw, tmu)
        g0 = c.dot(a.w) + d * a.mu + sigma
        ok, its, mu = self.correct(w, mu, c, d, g0, reuse=self.cache.holds(a),
                                   max_move=self.opts.max_correction * abs(sigma))
        c.destroy()
        if not ok:
            w.destroy()
            return None
        pt = self.finish(w, mu, tw, tmu, a.arclength + sigma, sigma, its)
        pt.chord_its = self.last_chord_its
        return pt

    # the path --------------------------------------------------------------
    def start(self, w0: PETSc.Vec, mu0: float) -> Point | None:
        """Converge ``F(w; mu0) = 0`` at fixed ``mu0`` from ``w0``."""
        w = w0.copy()
        c = w.duplicate()
        c.set(0.0)
        ok, its, mu = self.correct(w, mu0, c, 1.0, mu0)
        if not ok:
            c.destroy()
            w.destroy()
            return None
        pt = self.finish(w, mu0, c, self.opts.direction * self.ms**2, 0.0, 0.0, its)
        c.destroy()
        return pt

    def run(self, w0: PETSc.Vec, mu0: float, tangent=None, callback=None,
            accept=None) -> Branch:
        """Trace the branch through ``(w0, mu0)``.

        Without ``tangent`` the first point is converged at fixed ``mu0`` and
        the path leaves it with the parameter moving in ``options.direction``;
        with ``tangent = (tw, tmu)`` (a unit vector in the weighted norm),
        ``(w0, mu0)`` must already be a solution and the path leaves it along
        ``tangent`` (branch switching).  ``callback(point, branch)`` is called
        collectively after every accepted point; ``accept`` as in :meth:`steps`.
        """
        for point in self.steps(w0, mu0, tangent=tangent, accept=accept):
            if callback:
                callback(point, self.branch)
        return self.branch

    def steps(self, w0: PETSc.Vec | None, mu0: float, tangent=None, accept=None,
              resume: dict | None = None) -> Iterator[Point]:
        """The path as an iterator: yields every accepted point once it is on
        ``self.branch`` (after the events located inside its step).

        ``accept(candidate, point) -> bool``, called collectively before a step
        from ``point`` to the converged ``candidate`` is accepted, can veto it
        (the step is then halved, as a failed one).  ``resume``: the dict of
        :meth:`state` of an interrupted run; the path goes on from its last
        point as the uninterrupted run would have (``w0``, ``mu0`` and
        ``tangent`` are then ignored).  When the iterator is exhausted
        ``self.branch`` has its stop reason and statistics (per branch).
        """
        o = self.opts
        self._begin()
        if resume is not None:
            branch, point, prev, steps = self._restore(resume)
            self.branch = branch
            self._switched = bool(resume["switched"])
            reason = self._stop_reason(prev, point, branch) if prev is not None else ""
            if reason:
                branch.stop_reason = reason
                self._close(branch)
                return
            ds = self._next_ds(prev, point, point.step_size) if prev is not None else o.ds
        else:
            branch = self.branch = Branch(
                parameter_name=getattr(self.problem, "parameter_name", "mu"))
            if tangent is None:
                point = self.start(w0, mu0)
                if point is None:
                    branch.stop_reason = "start_failed"
                    self._close(branch)
                    return
            else:
                point = self.finish(w0.copy(), mu0, None, 0.0, 0.0, 0.0, 0, tangent=tangent)
            self._monitor(point)
            branch.points.append(point)
            self._switched = tangent is not None
            self._last, self._before, self._steps = point, None, 0
            yield point
            prev, ds, steps = None, o.ds, 0
        while True:
            if steps >= o.max_steps:
                branch.stop_reason = "max_steps"
                break
            new, ds = self._step(point, prev, ds, accept)
            if new is None:
                branch.stop_reason = "step_size"
                break
            steps += 1
            self._monitor(new)
            if o.detect_events and not (steps == 1 and self._switched):
                for q, ev in detect_events(self, point, new, branch, before=prev):
                    if ev is not None:
                        ev.step = len(branch.points)
                        branch.events.append(ev)
                    branch.points.append(q)
            branch.points.append(new)
            self._last, self._before, self._steps = new, point, steps
            yield new
            if prev is not None and not prev.is_event:
                prev.release()
            prev, point = point, new
            reason = self._stop_reason(prev, point, branch)
            if reason:
                branch.stop_reason = reason
                break
            ds = self._next_ds(prev, point, ds)
        self._last = self._before = None
        self._close(branch)

    def _next_ds(self, prev: Point, point: Point, ds: float) -> float:
        """The next step: from the Newton count, capped by the eigenvalue monitor."""
        o = self.opts
        ds = ds * float(np.clip(
            (o.newton_target_it / max(point.newton_its - point.chord_its, 1)) ** 2, 0.5, 2.0))
        if o.eig_step_factor and len(prev.eigenvalues) and len(point.eigenvalues):
            lam_prev = float(np.min(np.abs(prev.eigenvalues)))
            lam = float(np.min(np.abs(point.eigenvalues)))
            width = abs(point.arclength - prev.arclength)
            if lam < lam_prev and width > 0:
                ds = min(ds, o.eig_step_factor * lam * width / (lam_prev - lam))
        return min(o.ds_max, max(o.ds_min, ds))

    def _step(self, point: Point, prev: Point | None, ds: float, accept=None):
        """One accepted step from ``point`` (halving on failure); ``(new, ds)``."""
        o = self.opts
        nudged = False
        while ds >= o.ds_min:
            direction = None
            if o.predictor == "secant" and prev is not None:
                sw = point.w.copy()
                sw.axpy(-1.0, prev.w)
                smu = point.mu - prev.mu
                nrm = self.norm(sw, smu)
                sw.scale(1.0 / nrm)
                direction = (sw, smu / nrm)
            new = self.point_at(point, ds, direction)
            if direction is not None:
                direction[0].destroy()
            if new is None:
                log.info("step %.3e: corrector failed, halving", ds)
                self.n_rejected += 1
                ds /= 2
                continue
            cos = self.cosine(point, new)
            jump = abs(new.n_negative - point.n_negative)
            ok = (cos >= o.min_cos or ds / 2 < o.ds_min) and (
                jump <= o.max_index_jump or ds <= o.ds_event)
            if ok and new.n_zero and not nudged and NULL_PIVOT_NUDGE * ds >= o.ds_min:
                # a singular tangent is on neither side of a crossing: step a little shorter
                new.release()
                nudged = True
                ds *= NULL_PIVOT_NUDGE
                continue
            if ok and accept is not None and not accept(new, point):
                log.info("step %.3e vetoed by the caller", ds)
                ok = False
            if ok:
                return new, ds
            if not (accept is not None and cos >= o.min_cos and jump <= o.max_index_jump):
                log.info("step %.3e rejected: tangent turned (cos %.3f) or index jumped "
                         "by %d", ds, cos, jump)
            new.release()
            self.n_rejected += 1
            ds /= 2
        return None, ds

    def _stop_reason(self, prev: Point, point: Point, branch: Branch) -> str:
        o = self.opts
        if not o.mu_min <= point.mu <= o.mu_max:
            return "parameter_bound"
        if o.max_events and len(branch.events) >= o.max_events:
            return "max_events"
        if o.target_name:
            a = prev.observed.get(o.target_name, np.nan)
            b = point.observed.get(o.target_name, np.nan)
            if (a - o.target_value) * (b - o.target_value) <= 0:
                return "target"
        return ""

    # checkpoints ---------------------------------------------------------
    def state(self) -> dict:
        """What :meth:`steps` needs to go on from the point it yielded last
        (collective; call it between two yields).

        Vectors are converted by the problem's ``gather_natural`` (an array
        in a layout independent of the distribution, on rank 0) so that
        another run, on another distribution, can resume; the dict is complete
        on rank 0 (vector entries are None elsewhere).  It holds the branch's
        scalars and events (with their points' states and modes), the last two
        points' states and tangents (the secant predictor and the step control
        need them), the eigenvalue monitor's block and call count (it seeds the
        random block after a reset), the per-branch statistics
        so far and whether the factorisation in hand is the last point's.
        """
        if self._last is None or self.branch is None:
            raise RuntimeError("Continuation.state() is only defined between two yields "
                               "of Continuation.steps()")
        prob, br = self.problem, self.branch
        nat = prob.gather_natural
        points = [_scalars(p) for p in br.points]
        index = {id(p): i for i, p in enumerate(br.points)}
        events = []
        for ev in br.events:
            events.append({"kind": ev.kind, "step": ev.step, "mu": ev.mu,
                           "multiplicity": ev.multiplicity,
                           "n_negative_before": ev.n_negative_before,
                           "n_negative_after": ev.n_negative_after,
                           "eigenvalues": np.asarray(ev.eigenvalues), "located": ev.located,
                           "point": index[id(ev.point)], "w": nat(ev.point.w),
                           "tw": nat(ev.point.tw), "modes": [nat(m) for m in ev.modes]})
        ends = {}
        for name, p in (("last", self._last), ("before", self._before)):
            ends[name] = None if p is None else {
                "point": index[id(p)], "w": nat(p.w), "tw": nat(p.tw)}
        block = None
        if self.tracker is not None and self.tracker.block is not None:
            v = self.problem.create_vec()
            block = []
            for j in range(self.tracker.block.shape[1]):
                v.getArray()[:] = self.tracker.block[:, j]
                block.append(nat(v))
            v.destroy()
        stats = self._stats_so_far(br)
        # the tracker's call count seeds its random block after a reset (a monitor repair)
        calls = self.tracker._calls if self.tracker is not None else 0
        return {"parameter_name": br.parameter_name, "points": points, "events": events,
                "ends": ends, "steps": self._steps, "switched": self._switched,
                "outside": self._outside, "tracker_block": block, "tracker_calls": calls,
                "factored_last": self.cache.holds(self._last), "stats": stats}

    def _restore(self, state: dict):
        """The branch, last point, point before it and step count of a :meth:`state`."""
        prob = self.problem
        br = Branch(parameter_name=state["parameter_name"])
        br.points = [Point(w=None, tw=None, **sc) for sc in state["points"]]
        for e in state["events"]:
            p = br.points[e["point"]]
            p.w, p.tw = prob.scatter_natural(e["w"]), prob.scatter_natural(e["tw"])
            br.events.append(Event(kind=e["kind"], step=e["step"], mu=e["mu"],
                                   multiplicity=e["multiplicity"],
                                   n_negative_before=e["n_negative_before"],
                                   n_negative_after=e["n_negative_after"], point=p,
                                   eigenvalues=np.asarray(e["eigenvalues"]),
                                   modes=[prob.scatter_natural(m) for m in e["modes"]],
                                   located=bool(e["located"])))
        ends = []
        for name in ("last", "before"):
            end = state["ends"][name]
            if end is None:
                ends.append(None)
                continue
            p = br.points[end["point"]]
            if p.w is None:
                p.w, p.tw = prob.scatter_natural(end["w"]), prob.scatter_natural(end["tw"])
            ends.append(p)
        last, before = ends
        if state["tracker_block"] is not None and self.tracker is not None:
            cols = []
            for arr in state["tracker_block"]:
                v = prob.scatter_natural(arr)
                cols.append(v.getArray(readonly=True).copy())
                v.destroy()
            # Fortran order, as the tracker keeps it (BLAS rounds otherwise in another order)
            self.tracker.block = np.asfortranarray(np.column_stack(cols))
        if self.tracker is not None:
            self.tracker._calls = int(state.get("tracker_calls", 0))
        self._outside = int(state["outside"])
        stats = dict(state["stats"])
        stats["resumed"] = int(stats.get("resumed", 0)) + 1
        br.stats = stats
        if state["factored_last"]:
            self.cache.ensure(last)
        self._last, self._before, self._steps = last, before, int(state["steps"])
        return br, last, before, int(state["steps"])

    def _counters(self) -> dict:
        return {"factorizations": self.solver.n_factorizations,
                "newton_iterations": self.n_newton,
                "bordered_fallbacks": self.solver.n_fallbacks,
                "eigensolves": self.n_eigensolves,
                "rejected_steps": self.n_rejected,
                "monitor_repairs": self.n_monitor_repairs,
                "null_pivot_points": self.n_null_pivot_points}

    def _begin(self) -> None:
        """Counters and clock of a new branch (statistics are per branch)."""
        self._counters0 = self._counters()
        self._t0 = time.perf_counter()
        self._outside = 0
        self._last = self._before = None
        self._steps = 0

    def _stats_so_far(self, branch: Branch) -> dict:
        """The branch's statistics until now: this session's counters since
        :meth:`_begin`, plus those of the sessions before a resume (which
        ``branch.stats`` holds until the branch is closed; empty otherwise)."""
        now, carried = self._counters(), branch.stats
        stats = {k: now[k] - self._counters0.get(k, 0) + carried.get(k, 0) for k in now}
        stats["wall_time_s"] = time.perf_counter() - self._t0 + carried.get("wall_time_s", 0.0)
        if "resumed" in carried:
            stats["resumed"] = carried["resumed"]
        return stats

    def _close(self, branch: Branch) -> Branch:
        branch.stats = self._stats_so_far(branch)
        log.info("continuation stopped: %s", branch.stop_message)
        return branch

    def destroy(self) -> None:
        self.solver.destroy()
        for obj in (self.J, self.F, self.Fmu, self.W, self._tmp):
            obj.destroy()


_SCALARS = ("mu", "tmu", "arclength", "step_size", "newton_its", "n_negative", "residual_norm",
            "observed", "eigenvalues", "is_event", "chord_its", "n_zero", "monitor_check")


def _scalars(p: Point) -> dict:
    """The fields of a point that a checkpoint keeps for every point (no vectors)."""
    out = {k: getattr(p, k) for k in _SCALARS}
    out["observed"] = dict(p.observed)
    out["eigenvalues"] = np.asarray(p.eigenvalues).copy()
    return out
