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
``newton_target_it``: ``ds <- ds clip((target / its)^2, 1/2, 2)``); it is
halved when the corrector fails, when the tangent turns too much, or when the
stability index jumps by more than one (see the options), and it stays in
``[ds_min, ds_max]``.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np
from petsc4py import PETSc

from stability.eigen import nearest_eigenvalues
from stability.tracking import NearestTracker, free_rows

from .bordered import BorderedSolver
from .branch import Branch, Point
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
        self.n_newton = 0
        self.n_eigensolves = 0
        self.last_chord_its = 0
        self.tracker, self.free = None, None
        if self.opts.n_eigenvalues:
            try:
                self.free = free_rows(self.B, self.J, problem.n_constraints)
                self.tracker = NearestTracker(self.opts.n_eigenvalues, MONITOR_TOL,
                                              prefix=eig_prefix)
            except ValueError as err:
                log.debug("eigenvalue monitor on SLEPc: %s", err)
        self.factored: Point | None = None  # the point whose J is factorised now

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
                prob.jacobian(w, mu, self.J)
                self.factored = None
                try:
                    self.solver.factor(self.J)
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
        prob.jacobian(w, mu, self.J)
        prob.dF_dmu(w, mu, self.Fmu)
        self.solver.factor(self.J)
        n_neg = self.solver.inertia().index(prob.n_constraints)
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
                   residual_norm=float(self.F.norm()), observed=prob.observe(w, mu))
        self.factored = pt
        return pt

    def _monitor(self, point: Point) -> None:
        """Eigenvalues nearest 0 at an accepted point (its J is the one factorised).

        First by :class:`stability.tracking.NearestTracker`, a few block
        iterations from the previous point's block with multi-right-hand-side
        solves (~3x cheaper per vector than single ones at level 5); where the
        spectrum near 0 is too dense for that (approaching a collapse), by
        Krylov-Schur from the sum of the tracked vectors.
        """
        if self.opts.n_eigenvalues and self.factored is point:
            # warm-started from the block of the last point: along a path the spectrum
            # near 0 moves little from one point to the next
            res = (self.tracker.solve(self.J, self.B, self.solver.fac, self.free)
                   if self.tracker is not None else None)
            if res is not None and len(res) == self.opts.n_eigenvalues:
                self.n_eigensolves += 1
            else:
                # the block did not converge in its few iterations (a dense spectrum
                # near 0, which a single-vector Krylov method separates sooner)
                start = self.tracker.start_vector(self.J) if self.tracker else None
                res = self.eigenvalues(self.opts.n_eigenvalues, tol=MONITOR_TOL,
                                       initial=[start] if start is not None else None)
                if start is not None:
                    start.destroy()
            point.eigenvalues = np.sort(res.values)
            for v in res.vectors:
                v.destroy()

    def factor_at(self, point: Point) -> None:
        """Make the factorisation in hand that of ``J`` at ``point``."""
        if self.factored is not point:
            self.problem.jacobian(point.w, point.mu, self.J)
            self.solver.factor(self.J)
            self.factored = point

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
        ok, its, mu = self.correct(w, mu, c, d, g0, reuse=self.factored is a,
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

    def run(self, w0: PETSc.Vec, mu0: float, tangent=None, callback=None) -> Branch:
        """Trace the branch through ``(w0, mu0)``.

        Without ``tangent`` the first point is converged at fixed ``mu0`` and
        the path leaves it with the parameter moving in ``options.direction``;
        with ``tangent = (tw, tmu)`` (a unit vector in the weighted norm),
        ``(w0, mu0)`` must already be a solution and the path leaves it along
        ``tangent`` (branch switching).  ``callback(point, branch)`` is called
        collectively after every accepted point.
        """
        o = self.opts
        t0 = time.perf_counter()
        branch = Branch(parameter_name=getattr(self.problem, "parameter_name", "mu"))
        if tangent is None:
            point = self.start(w0, mu0)
            if point is None:
                branch.stop_reason = "start_failed"
                return self._close(branch, t0)
        else:
            point = self.finish(w0.copy(), mu0, None, 0.0, 0.0, 0.0, 0, tangent=tangent)
        self._monitor(point)
        branch.points.append(point)
        if callback:
            callback(point, branch)
        prev = None
        ds = o.ds
        steps = 0
        while True:
            if steps >= o.max_steps:
                branch.stop_reason = "max_steps"
                break
            new, ds = self._step(point, prev, ds)
            if new is None:
                branch.stop_reason = "step_size"
                break
            steps += 1
            self._monitor(new)
            if o.detect_events and not (steps == 1 and tangent is not None):
                for ev in detect_events(self, point, new, branch):
                    ev.step = len(branch.points)
                    branch.points.append(ev.point)
                    branch.events.append(ev)
            branch.points.append(new)
            if callback:
                callback(new, branch)
            if prev is not None and not prev.is_event:
                prev.release()
            prev, point = point, new
            reason = self._stop_reason(prev, point, branch)
            if reason:
                branch.stop_reason = reason
                break
            ds = min(o.ds_max, max(o.ds_min, ds * float(np.clip(
                (o.newton_target_it / max(point.newton_its - point.chord_its, 1)) ** 2,
                0.5, 2.0))))
        return self._close(branch, t0)

    def _step(self, point: Point, prev: Point | None, ds: float):
        """One accepted step from ``point`` (halving on failure); ``(new, ds)``."""
        o = self.opts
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
            if new is not None:
                cos = self.cosine(point, new)
                jump = abs(new.n_negative - point.n_negative)
                if (cos >= o.min_cos or ds / 2 < o.ds_min) and (
                        jump <= o.max_index_jump or ds / 2 < o.ds_event):
                    return new, ds
                log.info("step %.3e rejected: tangent turned (cos %.3f) or index jumped "
                         "by %d", ds, cos, jump)
                new.release()
            else:
                log.info("step %.3e: corrector failed, halving", ds)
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

    def _close(self, branch: Branch, t0: float) -> Branch:
        branch.stats = {"factorizations": self.solver.n_factorizations,
                        "newton_iterations": self.n_newton,
                        "bordered_fallbacks": self.solver.n_fallbacks,
                        "eigensolves": self.n_eigensolves,
                        "wall_time_s": time.perf_counter() - t0}
        log.info("continuation stopped: %s", branch.stop_message)
        return branch

    def destroy(self) -> None:
        self.solver.destroy()
        for obj in (self.J, self.F, self.Fmu, self.W, self._tmp):
            obj.destroy()
