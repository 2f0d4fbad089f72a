"""Branch switching at a simple branch point by its normal form.

At a simple branch point ``z* = (w*, mu*)`` of ``F(w; mu) = 0`` the symmetric
tangent ``J`` has a one-dimensional kernel spanned by the critical mode
``zeta`` (the eigenvector of ``J x = lam B x`` whose eigenvalue crosses 0,
normalised ``zeta^T B zeta = 1``); since ``J`` is symmetric ``zeta`` is also the
adjoint null vector.  Writing ``w = w* + s zeta + v`` with ``zeta^T v = 0`` and
``mu = mu* + dmu``, the Lyapunov-Schmidt reduction (Golubitsky & Schaeffer,
*Singularities and Groups in Bifurcation Theory I*, VI.1; the reduced equation
of BifurcationKit's ``get_normal_form`` for a simple branch point) solves the
equations off ``zeta`` for ``v(s, dmu)`` and leaves the scalar equation

.. math::

    g(s, \\delta\\mu) = a\\,\\delta\\mu + b_1 s\\,\\delta\\mu + \\frac{b_2}{2} s^2
        + \\frac{b_3}{6} s^3 + \\dots = 0,

with (``D^k F`` the ``k``-th derivative of ``F`` in ``w`` at ``z*``)

* ``a = zeta^T F_mu`` (0 at a branch point, non-zero at a fold),
* ``psi01``: ``J psi01 = -(F_mu - zeta a / zeta^T zeta)``, ``zeta^T psi01 = 0``
  (the non-critical part of the primary tangent ``(psi01, 1)``),
* ``b1 = zeta^T (dF_mu/dw zeta + D^2F[zeta, psi01])`` (``= d lam/d mu`` along
  the primary branch, for the B-normalised ``zeta``),
* ``b2 = zeta^T D^2F[zeta, zeta]``,
* ``psi20``: ``J psi20 = -(D^2F[zeta, zeta] - zeta b2 / zeta^T zeta)``,
  ``zeta^T psi20 = 0``,
* ``b3 = zeta^T (D^3F[zeta, zeta, zeta] + 3 D^2F[zeta, psi20])``.

``s = 0`` is the primary branch; the bifurcating one is the root of
``g / s``: **transcritical** (``b2 != 0``): ``dmu = -b2 s / (2 b1)``, one
half on each side of ``mu*``, tangent ``(zeta + dmu/ds psi01, dmu/ds)``;
**pitchfork** (``b2 = 0``, ``b3 != 0``): ``dmu = -b3 s^2 / (6 b1)``, both
halves (``s`` of either sign) on the same side, point
``w* + s zeta + s^2/2 psi20 + dmu psi01`` (the predictor with the curvature).

The derivatives come from the problem protocol alone (``F``, ``J``, ``F_mu``)
by central differences with a step ``h zeta`` of weighted norm ``fd_step``:
``D^2F[zeta, x] ~ (J(w*+h zeta) - J(w*-h zeta)) x / 2h``,
``D^3F[zeta, zeta, zeta] ~ (J(w*+h zeta) - 2 J(w*) + J(w*-h zeta)) zeta / h^2``
and ``dF_mu/dw zeta ~ (F_mu(w*+h zeta) - F_mu(w*-h zeta)) / 2h``
(truncation ``O(h^2)``, round-off ``eps |J| / h^2`` at worst): three
Jacobians, two ``F_mu``.

``J`` is singular at ``z*``, so ``psi01`` and ``psi20`` are solutions of the
bordered system ``[[J, zeta], [zeta^T, 0]] (x, xi) = (r, 0)``, which is
non-singular exactly when ``zeta`` spans the kernel (a simple branch point):
its second row makes ``x`` orthogonal to ``zeta`` and ``xi = -zeta^T r /
zeta^T zeta`` removes the component of ``r`` along ``zeta`` (the projection is
exact, not a tolerance).  It is solved by the continuation's
:class:`~continuation.bordered.BorderedSolver` with the factorisation of ``J``
at the event point: block elimination, whose Schur complement ``-zeta^T J^-1
zeta ~ -1/lam`` is large rather than small, and its backward-error check sends
the system to the full bordered LU where the nearly singular ``J`` costs
accuracy.  (A rank-one correction ``J + zeta zeta^T`` would need a second
factorisation; a pseudo-inverse by projection alone would rest on how MUMPS
treats the null pivot.)

At a multiple point (several critical modes, e.g. the ``2l + 1`` modes of
degree ``l`` of a perfect sphere) the reduced equations are a system in
several amplitudes, not implemented here: :func:`normal_form` and
:func:`switch_branch` refuse with a one-line :class:`ValueError` instead of
leaving along an arbitrary vector of the kernel.  ``switch_branch(...,
mode=v)`` leaves along an explicitly chosen mode without a normal form.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from .arclength import Continuation
from .branch import Branch, Event, Point

log = logging.getLogger(__name__)

#: largest |a| relative to the other coefficients before a warning: a clearly non-zero
#: ``zeta^T F_mu`` means the point is not a branch point of the primary branch
A_WARN = 1e-3


@dataclass(frozen=True)
class NormalForm:
    """Reduced equation ``a dmu + b1 s dmu + b2/2 s^2 + b3/6 s^3 = 0`` at a simple
    branch point, and the bifurcating directions.

    ``s`` is the amplitude along ``zeta`` (state units per unit of the
    B-normalised mode), ``dmu = mu - mu`` of the event point (parameter units).

    Attributes
    ----------
    kind
        ``"transcritical"`` or ``"pitchfork"``.
    mu
        Parameter of the located event point.
    lam
        Eigenvalue ``zeta^T J zeta`` at the located point (0 at the exact point);
        the reduced equation there has the extra term ``lam s``.
    mu_star
        Estimate of the exact branch point, ``mu - lam / b1``.
    a, b1, b2, b3
        Coefficients of the reduced equation (units of ``zeta^T F`` per
        ``mu``, per ``s mu``, per ``s^2``, per ``s^3``).
    zeta
        The critical mode, ``zeta^T B zeta = 1`` (a copy owned here).
    psi01, psi20
        Non-critical parts (orthogonal to ``zeta``) of ``dw/dmu`` on the
        primary branch and of ``d^2 w / ds^2`` on the bifurcating one.
    fd_step
        Weighted norm of the finite-difference step ``h zeta``.
    scaled
        ``(|a| mu_s, |b1| s_c mu_s, |b2| s_c^2 / 2, |b3| s_c^3 / 6)``, the
        terms at a unit weighted amplitude ``s_c = 1 / |zeta|_W`` and the
        parameter scale ``mu_s``: what the classification compares.
    directions
        Unit tangents ``(tw, tmu)`` (weighted norm) of the bifurcating branch
        at ``z*`` for ``s > 0`` and ``s < 0``.  Transcritical: ``+-(zeta +
        dmu/ds psi01, dmu/ds)``, one on each side of ``mu*``; pitchfork:
        ``(+-zeta, 0)`` (the parameter moves at second order, see
        :meth:`predict`).
    """

    kind: str
    mu: float
    lam: float
    mu_star: float
    a: float
    b1: float
    b2: float
    b3: float
    zeta: PETSc.Vec
    psi01: PETSc.Vec
    psi20: PETSc.Vec
    fd_step: float
    scaled: tuple[float, float, float, float]
    directions: tuple[tuple[PETSc.Vec, float], tuple[PETSc.Vec, float]]

    @property
    def dmu_ds(self) -> float:
        """Slope ``dmu/ds`` of the bifurcating branch at ``s = 0`` (pitchfork: 0)."""
        return -self.b2 / (2 * self.b1) if self.kind == "transcritical" else 0.0

    @property
    def d2mu_ds2(self) -> float:
        """Curvature ``d^2 mu / ds^2`` of a pitchfork, ``-b3 / (3 b1)`` (transcritical: 0)."""
        return -self.b3 / (3 * self.b1) if self.kind == "pitchfork" else 0.0

    def dmu(self, s: float) -> float:
        """Root ``dmu(s)`` of ``g / s = 0`` at the located point, the term
        ``lam s`` included (transcritical to first, pitchfork to second order
        in ``s``)."""
        if self.kind == "transcritical":
            return -(self.lam + self.b2 * s / 2) / self.b1
        return -(self.lam + self.b3 * s * s / 6) / self.b1

    def predict(self, s: float) -> tuple[PETSc.Vec, float]:
        """``(dw, dmu)`` of the predicted point at amplitude ``s`` from the
        event point: ``dw = s zeta + dmu psi01`` (+ ``s^2/2 psi20`` for a
        pitchfork).  ``dw`` is a new vector."""
        dmu = self.dmu(s)
        dw = self.zeta.copy()
        dw.scale(s)
        dw.axpy(dmu, self.psi01)
        if self.kind == "pitchfork":
            dw.axpy(s * s / 2, self.psi20)
        return dw, dmu

    def destroy(self) -> None:
        for v in (self.zeta, self.psi01, self.psi20, *(d[0] for d in self.directions)):
            v.destroy()


def _cluster_message(mu: float, k: int, eigenvalues, why: str) -> str:
    eig = np.array2string(np.asarray(eigenvalues)[:k + 1], precision=3, separator=", ")
    return (f"branch point at mu = {mu:.6e} is a {k}-fold branch point ({why}, like the "
            f"2l+1 modes of degree l of a perfect sphere; eigenvalues nearest 0: {eig}): "
            f"reduced equations of a cluster of critical modes are not implemented; break the "
            f"symmetry with an imperfection (e.g. [imperfection] sigma > 0) or switch "
            f"along an explicit mode (switch_branch(cont, event, mode=v))")


def _check_event(event: Event) -> None:
    if event.kind != "branch_point" or not event.modes:
        raise ValueError("branch switching needs a located branch point with its modes "
                         f"(got kind {event.kind!r} with {len(event.modes)} modes)")
    if event.multiplicity > 1:
        raise ValueError(_cluster_message(event.mu, event.multiplicity, event.eigenvalues,
                                          f"multiplicity {event.multiplicity}"))


def _b_normalised(cont: Continuation, v: PETSc.Vec) -> PETSc.Vec:
    z = v.copy()
    if cont.B is not None:
        bz = z.duplicate()
        cont.B.mult(z, bz)
        nb = bz.dot(z)
        bz.destroy()
    else:
        nb = z.dot(z)
    z.scale(1.0 / math.sqrt(nb))
    return z


def _project_solve(cont: Continuation, zeta: PETSc.Vec, r: PETSc.Vec) -> PETSc.Vec:
    """``x`` with ``J x = r - zeta (zeta^T r) / zeta^T zeta`` and ``zeta^T x = 0``,
    by the bordered system ``[[J, zeta], [zeta^T, 0]]`` with the factorisation
    in hand (that of ``J`` at the event point)."""
    x, _xi = cont.solver.solve(zeta, zeta, 0.0, r, 0.0)
    x.axpy(-zeta.dot(x) / zeta.dot(zeta), zeta)  # exact orthogonality (round-off only)
    return x


def normal_form(cont: Continuation, event: Event, fd_step: float = 1e-3,
                tol: float = 1e-5) -> NormalForm:
    """Normal form of the simple branch point ``event`` (see the module docstring).

    Parameters
    ----------
    cont
        The continuation that located the event (its problem, weighted norm,
        ``B`` and bordered solver are used; its factorisation is left at the
        event point).
    event
        A located ``branch_point`` with its modes; ``event.modes[0]`` is the
        critical mode.
    fd_step
        Weighted norm of the finite-difference step along ``zeta`` (in the
        units of the arc length: for shells a fraction of the thickness).
    tol
        Relative size below which a scaled coefficient (:attr:`NormalForm.scaled`)
        counts as zero: ``b2`` zero and ``b3`` not gives a pitchfork; ``b1``
        zero, or ``b2`` and ``b3`` both zero, is degenerate (refused).

    Raises
    ------
    ValueError
        At a multiple point (``event.multiplicity > 1``, or a second eigenvalue
        that crosses within ``cluster_tol * mu_scale`` of ``mu``, i.e.
        ``|lam_2| <= cluster_tol mu_s |b1|``) or a degenerate one.
    """
    _check_event(event)
    prob = cont.problem
    pt = event.point
    cont.factor_at(pt)
    zeta = _b_normalised(cont, event.modes[0])
    nz = cont.norm(zeta, 0.0)
    h = fd_step / nz
    work = [prob.create_vec() for _ in range(4)]
    wp, wm, u, fmu = work
    mats = [prob.create_matrix() for _ in range(3)]
    J0, Jp, Jm = mats
    psi01 = psi20 = None
    try:
        prob.jacobian(pt.w, pt.mu, J0)
        J0.mult(zeta, u)
        lam = u.dot(zeta)
        prob.dF_dmu(pt.w, pt.mu, fmu)
        a = fmu.dot(zeta)
        rhs = fmu.copy()
        rhs.scale(-1.0)
        psi01 = _project_solve(cont, zeta, rhs)
        rhs.destroy()
        wp.waxpy(h, zeta, pt.w)
        wm.waxpy(-h, zeta, pt.w)
        prob.jacobian(wp, pt.mu, Jp)
        prob.jacobian(wm, pt.mu, Jm)

        def d2(x: PETSc.Vec) -> PETSc.Vec:
            """``D^2F[zeta, x]`` by the central difference of ``J``."""
            out = x.duplicate()
            Jp.mult(x, out)
            Jm.mult(x, u)
            out.axpy(-1.0, u)
            out.scale(1.0 / (2 * h))
            return out

        # dF_mu/dw zeta (= dJ/dmu zeta, J symmetric) by the central difference of F_mu
        jmu = prob.create_vec()
        prob.dF_dmu(wp, pt.mu, jmu)
        prob.dF_dmu(wm, pt.mu, u)
        jmu.axpy(-1.0, u)
        jmu.scale(1.0 / (2 * h))
        d2zp = d2(psi01)
        b1 = zeta.dot(jmu) + zeta.dot(d2zp)
        d2zz = d2(zeta)
        b2 = zeta.dot(d2zz)
        for v in (jmu, d2zp):
            v.destroy()
        # a second critical eigenvalue crossing within the cluster window of mu
        lams = np.asarray(event.eigenvalues)
        if len(lams) > 1 and cont.opts.cluster_tol > 0 and (
                abs(lams[1]) <= cont.opts.cluster_tol * cont.ms * abs(b1)):
            k = int(np.sum(np.abs(lams) <= cont.opts.cluster_tol * cont.ms * abs(b1)))
            raise ValueError(_cluster_message(
                event.mu, max(k, 2), lams,
                f"multiplicity 1 by the index, but {max(k, 2)} eigenvalues cross within "
                f"cluster_tol of mu"))
        d2zz.scale(-1.0)
        psi20 = _project_solve(cont, zeta, d2zz)
        d2zz.destroy()
        # D^3F[zeta, zeta, zeta] + 3 D^2F[zeta, psi20]
        d3 = zeta.duplicate()
        Jp.mult(zeta, d3)
        Jm.mult(zeta, u)
        d3.axpy(1.0, u)
        J0.mult(zeta, u)
        d3.axpy(-2.0, u)
        d3.scale(1.0 / h**2)
        d2zq = d2(psi20)
        b3 = zeta.dot(d3) + 3 * zeta.dot(d2zq)
        for v in (d3, d2zq):
            v.destroy()
    except BaseException:
        for v in (zeta, psi01, psi20):
            if v is not None:
                v.destroy()
        raise
    finally:
        for obj in work + mats:
            obj.destroy()

    sc, ms = 1.0 / nz, cont.ms
    scaled = (abs(a) * ms, abs(b1) * sc * ms, abs(b2) * sc**2 / 2, abs(b3) * sc**3 / 6)
    big = max(scaled[1:])
    kind = ""
    if big > 0 and scaled[1] > tol * big:
        if scaled[2] > tol * big:
            kind = "transcritical"
        elif scaled[3] > tol * big:
            kind = "pitchfork"
    if not kind:
        for v in (zeta, psi01, psi20):
            v.destroy()
        raise ValueError(
            f"branch point at mu = {event.mu:.6e} is degenerate: scaled b1, b2, b3 = "
            f"{scaled[1]:.3e}, {scaled[2]:.3e}, {scaled[3]:.3e} (b1 ~ 0: no transversal "
            f"crossing; b2 ~ b3 ~ 0: higher order); no normal-form switching")
    if scaled[0] > A_WARN * big:
        log.warning("branch point at mu = %.6e: zeta^T F_mu = %.3e is not small (scaled "
                    "%.3e vs %.3e): a fold rather than a branch point?", event.mu, a,
                    scaled[0], big)
    if kind == "transcritical":
        m = -b2 / (2 * b1)
        tw = zeta.copy()
        tw.axpy(m, psi01)
        tmu = m
    else:
        tw, tmu = zeta.copy(), 0.0
    n = cont.norm(tw, tmu)
    tw.scale(1.0 / n)
    neg = tw.copy()
    neg.scale(-1.0)
    nf = NormalForm(kind=kind, mu=float(pt.mu), lam=float(lam),
                    mu_star=float(pt.mu - lam / b1), a=float(a), b1=float(b1), b2=float(b2),
                    b3=float(b3), zeta=zeta, psi01=psi01, psi20=psi20, fd_step=float(fd_step),
                    scaled=tuple(float(x) for x in scaled),
                    directions=((tw, float(tmu / n)), (neg, float(-tmu / n))))
    log.info("normal form at mu = %.8e: %s, a = %.3e, b1 = %.6e, b2 = %.6e, b3 = %.6e "
             "(lam = %.3e)", nf.mu, kind, a, b1, b2, b3, lam)
    return nf


def _amplitude(cont: Continuation, nf: NormalForm, sign: int, sigma: float) -> float:
    """Amplitude ``s`` (of sign ``sign``) whose predicted point lies at weighted
    distance ``sigma`` from the event point (a few fixed-point sweeps)."""
    s = sign * sigma / cont.norm(nf.zeta, 0.0)
    for _ in range(6):
        dw, dmu = nf.predict(s)
        dist = cont.norm(dw, dmu)
        dw.destroy()
        if not dist > 0:
            break
        s *= sigma / dist
    return s


def _start_point(event: Event, tw: PETSc.Vec, tmu: float) -> Point:
    """The event point as the first point of the new branch (tangent ``(tw, tmu)``)."""
    p = event.point
    return Point(w=p.w.copy(), mu=p.mu, tw=tw.copy(), tmu=float(tmu), arclength=0.0,
                 step_size=0.0, newton_its=0, n_negative=p.n_negative,
                 residual_norm=p.residual_norm, observed=dict(p.observed),
                 eigenvalues=np.asarray(p.eigenvalues).copy())


def switch_branch(cont: Continuation, event: Event, sign: int = 1, callback=None, *,
                  mode: PETSc.Vec | None = None, ds: float | None = None,
                  fd_step: float = 1e-3, tol: float = 1e-5) -> Branch:
    """Trace the branch that bifurcates at the simple branch point ``event``.

    The normal form (:func:`normal_form`) gives the first point: the predictor
    at amplitude ``s`` (of sign ``sign``) whose weighted distance from the
    event point is ``ds`` (transcritical: along the bifurcating tangent;
    pitchfork: with the parameter correction ``dmu = -b3 s^2 / (6 b1)`` and
    the curvature ``s^2/2 psi20``), corrected by Newton with the arc-length row
    of the chord from the event point to the predictor
    (:meth:`Continuation.point_at`, halving ``ds`` down to ``ds_min`` if the
    corrector fails or lands back on the primary branch).  From there
    :meth:`Continuation.run` continues with the tangent of that point.

    Parameters
    ----------
    cont
        The continuation that located ``event`` (its options apply to the new
        branch).
    event
        A located ``branch_point`` of multiplicity 1.
    sign
        +1 or -1: the sign of the amplitude ``s`` along ``event.modes[0]``
        (for a transcritical point the two signs lie on the two sides of
        ``mu*``, see :attr:`NormalForm.dmu_ds`).
    callback
        ``callback(point, branch)`` after every point accepted by
        :meth:`Continuation.run`, from the first point off the branch point.
    mode
        Leave along ``(mode, 0)`` without a normal form (also at a multiple
        point: the choice of the mode in the kernel is then the caller's).
    ds
        Distance of the first point (default ``cont.opts.ds``).
    fd_step, tol
        See :func:`normal_form`.

    Returns
    -------
    Branch
        Its first point is the branch point (arc length 0), the second the
        corrected first point at arc length ``ds``; ``stats`` has
        ``switch_kind`` and, with a normal form, ``switch_b1`` .. ``switch_b3``.

    Raises
    ------
    ValueError
        At a multiple or degenerate point (one-line message), for a bad ``sign``
        or an event that is not a located branch point.
    """
    if sign not in (1, -1):
        raise ValueError(f"sign must be +1 or -1, got {sign!r}")
    o = cont.opts
    sigma = o.ds if ds is None else float(ds)
    if mode is None:
        nf = normal_form(cont, event, fd_step=fd_step, tol=tol)
        tw0, tmu0 = nf.directions[0 if sign > 0 else 1]
    else:
        if event.kind != "branch_point":
            raise ValueError(f"branch switching needs a branch point, got {event.kind!r}")
        nf = None
        tw0 = mode.copy()
        tw0.scale(sign / cont.norm(mode, 0.0))
        tmu0 = 0.0
    start = _start_point(event, tw0, tmu0)
    if nf is None:
        tw0.destroy()
    ref = nf.zeta if nf is not None else start.tw
    first = None
    try:
        while sigma >= o.ds_min:
            if nf is not None:
                s = _amplitude(cont, nf, sign, sigma)
                cw, cmu = nf.predict(s)
            else:
                cw, cmu = start.tw.copy(), 0.0
                cw.scale(sigma)
            n = cont.norm(cw, cmu)
            cw.scale(1.0 / n)
            first = cont.point_at(start, n, (cw, cmu / n))
            if first is not None:
                # the amplitude along the mode must be that of the predictor, not ~0
                # (the corrector fell back onto the primary branch)
                dw = first.w.copy()
                dw.axpy(-1.0, start.w)
                got, want = ref.dot(dw), ref.dot(cw) * n
                dw.destroy()
                if got * want > 0 and abs(got) > 0.5 * abs(want):
                    cw.destroy()
                    sigma = n
                    break
                log.info("switch: first point at ds = %.3e went back to the primary branch",
                         sigma)
                first.release()
                first = None
            cw.destroy()
            log.info("switch: first point at ds = %.3e did not converge, halving", sigma)
            sigma /= 2
        if first is None:
            branch = Branch(parameter_name=getattr(cont.problem, "parameter_name", "mu"))
            branch.points.append(start)
            branch.stop_reason = "start_failed"
        else:
            branch = cont.run(first.w, first.mu, tangent=(first.tw, first.tmu),
                              callback=callback)
            p1 = branch.points[0]
            p1.step_size, p1.newton_its, p1.chord_its = sigma, first.newton_its, first.chord_its
            for p in branch.points:
                p.arclength += sigma
            for ev in branch.events:
                ev.step += 1
            branch.points.insert(0, start)
        branch.stats["switch_kind"] = nf.kind if nf is not None else "explicit_mode"
        if nf is not None:
            branch.stats.update(switch_b1=nf.b1, switch_b2=nf.b2, switch_b3=nf.b3,
                                switch_mu_star=nf.mu_star)
        return branch
    finally:
        if first is not None:
            first.release()
        if nf is not None:
            nf.destroy()
