"""Detection and location of folds and branch points between two points.

Between consecutive points ``a`` and ``b`` of a branch:

* a **fold** (limit point of the parameter) is a sign change of the
  parameter component ``t_mu`` of the consistently oriented tangent;
* a **branch point** is a change of the stability index ``n_negative``
  (eigenvalues of the constrained tangent crossing zero) without a fold.

Both are located on the arc from ``a`` (points ``a + sigma t_a``, corrected)
by a safeguarded regula falsi (Illinois) in ``sigma``: the bracket is kept by
an exact indicator -- the sign of ``t_mu`` for folds, the inertia count for
branch points -- while the secant steps use a smooth test function --
``t_mu`` itself, or the eigenvalue of ``J x = lam B x`` nearest 0.  It stops
when the parameter varies by less than ``locate_tol * mu_scale`` across the
bracket (first-order bound ``width * max|t_mu|``).  The scale is the problem's
``mu_scale`` rather than ``|mu|``: under volume control ``|V| ~ V0`` would be
far too loose a reference for changes of order ``V0 h / R``.

Eigenvalues of a nearly degenerate cluster cross zero close together.
Crossings within ``cluster_tol * mu_scale`` of the first form one
event whose multiplicity is the jump of ``n_negative`` over that window;
further crossings between the window and ``b`` are located as further
events.  Each located event carries the eigenpairs nearest 0 (multiplicity
plus ``n_event_modes``, extended to whole clusters and verified by the
inertia).  Several events inside one step are separated first by splitting
the step (see :func:`detect_events`).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from .branch import Branch, Event, Point

log = logging.getLogger(__name__)

#: a step is halved at most this many times (recursively) to separate its events
MAX_SPLIT = 6


def detect_events(cont, a: Point, b: Point, branch: Branch, before: Point | None = None
                  ) -> list[tuple[Point, Event | None]]:
    """Every fold and branch point between the consecutive points ``a`` and ``b``.

    The step is first split (halved, recursively, at most ``MAX_SPLIT`` times)
    while a piece may hold more than its end points show:

    * ``t_mu`` changes sign while the index does not change by exactly one (a
      fold together with a branch point, or two crossings);
    * ``t_mu`` keeps its sign but the cubic Hermite interpolant of ``mu(s)``
      (values and slopes ``t_mu`` at both ends) turns twice inside: two folds
      (a small snap) inside one step;
    * the index is equal at both ends but the monitored eigenvalue nearest 0
      on either side of it, interpolated by the parabola through the point
      ``before`` and both ends, dips through 0 and back inside: a loop of an
      eigenvalue (two branch points) between two equally stable points.

    Then each piece's events are located as before.  Returns, in order of arc
    length, the points to insert between ``a`` and ``b``: located events (with
    their :class:`Event`) and the points at which the step was split (with
    None; their state vectors are released).
    """
    parts = _partition(cont, a, b, before, 0)
    out: list[tuple[Point, Event | None]] = []
    for lo, hi in zip(parts[:-1], parts[1:], strict=True):
        out.extend(_piece_events(cont, lo, hi))
        if hi is not b:
            out.append((hi, None))
    for p in parts[1:-1]:
        p.release()
    return out


def _partition(cont, a: Point, b: Point, before: Point | None, depth: int) -> list[Point]:
    """``[a, ..., b]``: the step split until no piece is suspect (see detect_events)."""
    o = cont.opts
    width = b.arclength - a.arclength
    resolved = abs(width) * max(abs(a.tmu), abs(b.tmu)) <= o.locate_tol * cont.ms
    if depth >= MAX_SPLIT or resolved or abs(width) <= 2 * o.ds_min or not _suspect(
            a, b, before):
        return [a, b]
    m = cont.point_at(a, width / 2)
    if m is None:
        return [a, b]
    cont._monitor(m)
    log.info("step from mu = %.6e split at mu = %.6e (events may hide inside)", a.mu, m.mu)
    return _partition(cont, a, m, before, depth + 1) + _partition(cont, m, b, a, depth + 1)[1:]


def _suspect(a: Point, b: Point, before: Point | None) -> bool:
    flip = a.tmu * b.tmu < 0
    dn = b.n_negative - a.n_negative
    if flip:
        return abs(dn) != 1
    return _hermite_turns(a, b) or (dn == 0 and _eigenvalue_loop(before, a, b))


def _hermite_turns(a: Point, b: Point) -> bool:
    """Whether ``d mu / ds`` of the cubic Hermite interpolant on ``[a, b]`` has two
    zeros inside (it then changes sign twice: two folds)."""
    L = b.arclength - a.arclength
    ma, mb = a.tmu * L, b.tmu * L  # slopes in t = (s - s_a) / L
    d = b.mu - a.mu
    # d mu / dt = c2 t^2 + c1 t + c0
    c2, c1, c0 = 3 * ma + 3 * mb - 6 * d, 6 * d - 4 * ma - 2 * mb, ma
    if c2 == 0.0:
        return False
    disc = c1 * c1 - 4 * c2 * c0
    if disc <= 0.0:
        return False
    roots = (-c1 + np.array([-1.0, 1.0]) * math.sqrt(disc)) / (2 * c2)
    return bool(np.all((roots > 0.0) & (roots < 1.0)))


def _eigenvalue_loop(before: Point | None, a: Point, b: Point) -> bool:
    """Whether the monitored eigenvalue nearest 0 above (below) the negative (positive)
    ones, on the parabola through ``before``, ``a`` and ``b``, has a minimum below 0
    (a maximum above 0) strictly between ``a`` and ``b``."""
    pts = (before, a, b)
    if before is None or any(len(p.eigenvalues) == 0 for p in pts):
        return False
    negs = [int(np.sum(p.eigenvalues < 0)) for p in pts]
    if len(set(negs)) != 1:
        return False
    s = np.array([p.arclength for p in pts])
    if len(set(s)) != 3:
        return False
    for side in (1.0, -1.0):
        vals = [p.eigenvalues[side * p.eigenvalues > 0] for p in pts]
        if any(len(v) == 0 for v in vals):
            continue
        lam = np.array([side * np.min(side * v) for v in vals])
        c2, c1, c0 = np.polyfit(s, lam, 2)
        if side * c2 <= 0:
            continue
        s_star = -c1 / (2 * c2)
        lo, hi = sorted((a.arclength, b.arclength))
        if lo < s_star < hi and side * (c0 - c1 * c1 / (4 * c2)) < 0:
            return True
    return False


def _piece_events(cont, a: Point, b: Point) -> list[tuple[Point, Event]]:
    """The events between ``a`` and ``b`` once the step is split: a fold (a sign
    change of ``t_mu``), or the branch points of the index change."""
    if a.tmu * b.tmu < 0:
        point, located = _locate(cont, a, b, "fold")
        ev = Event(kind="fold", step=-1, mu=point.mu,
                   multiplicity=max(abs(b.n_negative - a.n_negative), 1),
                   n_negative_before=a.n_negative, n_negative_after=b.n_negative,
                   point=point, eigenvalues=np.zeros(0), located=located)
        _attach_modes(cont, ev)
        return [(point, ev)]
    events = []
    start = a
    while start.n_negative != b.n_negative:
        ev, window = _locate_branch_point(cont, start, b)
        events.append((ev.point, ev))
        if start is not a:
            start.release()
        if window is None:
            break
        start = window
    return events


def _nearest_eig(cont, p: Point) -> float:
    """Eigenvalue nearest 0 at ``p`` (refactorising ``J`` there if needed)."""
    if len(p.eigenvalues):
        return float(p.eigenvalues[np.argmin(np.abs(p.eigenvalues))])
    cont.factor_at(p)
    vals = cont.eigenvalues(1).values
    return float(vals[0]) if len(vals) else math.nan


def _locate(cont, a: Point, b: Point, kind: str) -> tuple[Point, bool]:
    """The point nearest the first zero of the test function of ``kind``
    between ``a`` and ``b`` (a new Point), and whether it met the tolerance."""
    o = cont.opts
    n_a = a.n_negative
    if kind == "fold":
        def test(p):
            return p.tmu

        def after(p):
            return p.tmu * a.tmu < 0
    else:
        def test(p):
            return _nearest_eig(cont, p)

        def after(p):
            return p.n_negative != n_a
    lo, hi = 0.0, b.arclength - a.arclength
    p_lo, p_hi = a, b
    t_hi = test(b)
    t_lo = test(a)
    f_lo, f_hi = t_lo, t_hi
    if not (np.isfinite(f_lo) and np.isfinite(f_hi)) or f_lo * f_hi > 0:
        f_lo, f_hi = -1.0, 1.0  # no usable secant: plain bisection
    side = 0
    located = False
    tried: list[Point] = []
    for _ in range(o.locate_max_it):
        if (hi - lo) * max(abs(p_lo.tmu), abs(p_hi.tmu)) <= o.locate_tol * cont.ms:
            located = True
            break
        width = hi - lo
        s = lo + width * f_lo / (f_lo - f_hi) if f_lo != f_hi else lo + width / 2
        if not lo + 0.01 * width < s < hi - 0.01 * width:
            s = lo + width / 2
        q = cont.point_at(a, s)
        if q is None:
            s = lo + width / 2
            q = cont.point_at(a, s)
            if q is None:
                break
        if q.n_zero:
            # a singular tangent (MUMPS null pivots) belongs to neither side
            tried.append(q)
            s += 0.01 * width * (1 if s < lo + width / 2 else -1)
            q = cont.point_at(a, s)
            if q is None:
                break
        tried.append(q)
        fq = test(q)
        if after(q):
            hi, p_hi, f_hi, t_hi = s, q, fq, fq
            if side == 1:
                f_lo /= 2
            side = 1
        else:
            lo, p_lo, f_lo, t_lo = s, q, fq, fq
            if side == -1:
                f_hi /= 2
            side = -1
    if not located:
        log.warning("%s between mu = %.6e and %.6e not located to tolerance", kind, a.mu, b.mu)
    candidates = [(abs(t), p) for t, p in ((t_lo, p_lo), (t_hi, p_hi))
                  if p is not a and p is not b]
    best = min(candidates, key=lambda c: c[0])[1] if candidates else _copy_point(p_hi)
    for q in tried:
        if q is not best:
            q.release()
    best.is_event = True
    return best, located


def _locate_branch_point(cont, a: Point, b: Point) -> tuple[Event, Point | None]:
    """Locate the first crossing after ``a``; count the cluster in its window.

    Returns the event and the window's end point when further crossings lie
    between it and ``b`` (else None).
    """
    o = cont.opts
    p, located = _locate(cont, a, b, "branch_point")
    sigma_p = p.arclength - a.arclength
    sigma_b = b.arclength - a.arclength
    dsig = o.cluster_tol * cont.ms / max(abs(p.tmu), 1e-300)
    window = None
    n_end = b.n_negative
    if sigma_p + dsig < sigma_b:
        window = cont.point_at(a, sigma_p + dsig)
        if window is not None:
            n_end = window.n_negative
    ev = Event(kind="branch_point", step=-1, mu=p.mu,
               multiplicity=abs(n_end - a.n_negative), n_negative_before=a.n_negative,
               n_negative_after=n_end, point=p, eigenvalues=np.zeros(0), located=located)
    if window is not None and window.n_negative == b.n_negative:
        window.release()
        window = None
    _attach_modes(cont, ev)
    return ev, window


def _copy_point(p: Point) -> Point:
    return Point(w=p.w.copy(), mu=p.mu, tw=p.tw.copy(), tmu=p.tmu, arclength=p.arclength,
                 step_size=p.step_size, newton_its=p.newton_its, n_negative=p.n_negative,
                 residual_norm=p.residual_norm, observed=dict(p.observed),
                 eigenvalues=p.eigenvalues.copy())


def _attach_modes(cont, ev: Event) -> None:
    """Eigenpairs of the tangent nearest 0 at the event point: whole clusters, verified
    by Sylvester's law (:meth:`Continuation.verified_modes`)."""
    res = cont.verified_modes(ev.point, max(ev.multiplicity, 1) + cont.opts.n_event_modes)
    order = np.argsort(np.abs(res.values), kind="stable")
    ev.eigenvalues = np.asarray(res.values)[order]
    ev.modes = [res.vectors[i] for i in order]
    if res.cut:
        log.warning("%s at mu = %.8e: eigenpairs nearest 0 not verified", ev.kind, ev.mu)
    log.info("%s at mu = %.8e (multiplicity %d), eigenvalues nearest 0: %s", ev.kind, ev.mu,
             ev.multiplicity, np.array2string(ev.eigenvalues[:4], precision=3))
