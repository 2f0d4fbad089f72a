"""Principal stretches of the mid-surface: is a state within the membrane law's range?

The membrane energy of :mod:`pshell.shell.kernels` is quadratic in the
Green–Lagrange strain ``e_ab = (a_ab - A_ab) / 2`` (a Saint Venant–Kirchhoff
law).  With the principal stretches ``s_1, s_2`` of the mid-surface — the
square roots of the eigenvalues of ``A^{-1} a`` (reference metric ``A_ab``,
current ``a_ab = a_a . a_b``) — a uniaxial stretch ``s`` carries the nominal
membrane force ``C s (s^2 - 1) / 2``, which is largest in magnitude at
``s = 1/sqrt(3)`` (:data:`SVK_SOFTENING_STRETCH`) and falls back to zero at
``s = 0``: a surface compressed beyond that *softens*, and a patch of it can
collapse to zero area at a finite energy (its normal is then undefined and the
tangent singular).  Thin-shell buckling keeps the membrane strains small
(order ``h/R`` away from the ridges), so a stretch far from 1 marks a state
outside the law's range: a fold sharper than the elements, which crumple
instead of bending, or a strain concentration of the model itself (at the
poles of a strongly orthotropic sphere, where the material axes are singular,
refinement makes it worse: docs/sweeps.md, "Principal stretches").  The collapse records
``stretch_min`` and ``stretch_max`` per step (:mod:`pshell.jobs.collapse`).

For the 2 x 2 symmetric pencil ``(a, A)`` with ``M = A^{-1} a``:
``s_{1,2}^2 = (M_11 + M_22)/2 -+ sqrt((M_11 - M_22)^2/4 + M_12 M_21)``.

The stretch alone does not decide the softening once the area barrier
(``shell.area_barrier``) is on, nor where the other stretch is far from 1.
:func:`membrane_convexity` does: the second derivative of the membrane energy
density (with the barrier) along a uniaxial change of the smallest stretch,
over its value in the unstressed state.  Along the smaller principal direction
``v`` of the pencil (``v^T A v = 1``) the metric ``a(s) = a + (s^2 - s_1^2) P``,
``P = (A v)(A v)^T``, changes that stretch to ``s`` and keeps the other
principal stretch and direction; the strains move by ``(s^2 - s_1^2) p / 2``
(``p = [P_11, P_22, P_12]``) and the area ratio ``r = det a / det A`` by
``(s^2 - s_1^2) q`` exactly (``P`` has rank one), with
``q = (a_11 P_22 + a_22 P_11 - 2 a_12 P_12) / det A = s_2^2`` (since
``a^{-1} A v = v / s_1^2``).  So, with the membrane stiffness ``C`` and force
``n = C e`` and the barrier ``g(r) = c (ln(r0/r)/2)^3`` (``L = ln(r0/r)/2``),

``kappa = [s_1^2 p.C.p + n.p + 4 s_1^2 g''(r) q^2 + 2 g'(r) q] / p.C.p
        = [s_1^2 p.C.p + n.p + 3 c (2 L + L^2) / s_1^2] / p.C.p``,

the barrier's part being >= 0 in that second form (evaluated so, with
``s_1^2 = r / s_2^2``).  For a crushed element ``s_1^2`` is known from the metric
only to its round-off, ~1e-16 / s_1^2 relative.  For the Saint Venant–Kirchhoff law
alone and a lateral stretch of 1 it is ``(3 s_1^2 - 1) / 2`` for any ``C``: zero at
the softening stretch; under an equibiaxial compression ``s`` of an isotropic
``C`` (Poisson ratio ``nu``) ``s^2 + (s^2 - 1)(1 + nu)/2``.  Where the stretches
are equal every direction is principal, and ``kappa`` is the smallest over a few
of them.  ``kappa < 0`` means the
energy is concave along that path (the law has softened there); ``kappa >= 0``
is necessary for convexity, not sufficient (the barrier, for one, acts on the
area only and is blind to a compression at constant area).
"""

from __future__ import annotations

import math

import numpy as np

#: the uniaxial stretch below which the Saint Venant–Kirchhoff membrane force falls
#: with further compression (its energy is not convex there)
SVK_SOFTENING_STRETCH = 1.0 / math.sqrt(3.0)


def softened(s_min, kappa_min=math.nan):
    """Whether a state's membrane law has softened: ``kappa_min < 0`` where the
    convexity was recorded (:func:`membrane_convexity`), else ``s_min`` below
    :data:`SVK_SOFTENING_STRETCH` (results written before it was recorded); False
    where neither is known (NaN).  Scalars give a bool, arrays (per step, per
    sweep point; broadcast) a bool array."""
    s = np.asarray(s_min, dtype=np.float64)
    k = np.asarray(kappa_min, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        out = np.where(np.isfinite(k), k < 0.0, s < SVK_SOFTENING_STRETCH)
    return bool(out) if out.ndim == 0 else out


def softening_note(stretch, kappa=math.nan) -> str:
    """For summaries: why a state, or any of a run's steps, counts as softened
    (:func:`softened`, judged per entry of ``stretch`` and ``kappa``, so that a run
    resumed across the change is judged by its stretch before and its convexity
    after), or an empty string.  ``(membrane convexity -0.12: the membrane law has
    softened)`` where the convexity decided, else ``(below 0.577: the membrane law
    softens there)``."""
    s = np.atleast_1d(np.asarray(stretch, dtype=np.float64))
    k = np.broadcast_to(np.atleast_1d(np.asarray(kappa, dtype=np.float64)), s.shape)
    soft = np.atleast_1d(softened(s, k))
    if not soft.any():
        return ""
    by_kappa = soft & np.isfinite(k)
    if by_kappa.any():
        return (f" (membrane convexity {float(k[by_kappa].min()):.3g}: the membrane law has "
                "softened)")
    return f" (below {SVK_SOFTENING_STRETCH:.3f}: the membrane law softens there)"


#: relative gap ``(s_2^2 - s_1^2) / s_2^2`` below which the two principal stretches
#: count as equal: the smaller direction is then round-off, and the convexity is the
#: smallest over all directions (:data:`EQUAL_STRETCH_ANGLES` over half a turn, refined
#: by a parabola through the smallest and its neighbours)
EQUAL_STRETCH_GAP = 1e-8
EQUAL_STRETCH_ANGLES = 24


def membrane_convexity(qd: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Curvature of the membrane energy along the smallest principal stretch.

    Parameters
    ----------
    qd : (..., QD_SIZE)
        Quadrature data of :func:`pshell.shell.geometry.quadrature_data`: the
        reference metric, the weighted membrane stiffness ``C`` and the barrier's
        coefficient and onset.
    a : (..., 3)
        Current covariant metric ``[a_11, a_22, a_12]`` at the same points.

    Returns
    -------
    (...)
        ``kappa`` of the module's docstring (dimensionless: 1 in the unstressed
        state; ``(3 s^2 - 1)/2`` for the Saint Venant–Kirchhoff law under a uniaxial
        stretch ``s``; negative where the law has softened).  Where the two
        stretches are equal (:data:`EQUAL_STRETCH_GAP`) every direction is a
        principal one and ``kappa`` is the smallest over them (it depends on the
        direction for an orthotropic ``C``).
    """
    from pshell.shell.kernels import QD_A, QD_CJ, QD_CM, QD_R0

    qd = np.asarray(qd, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    A = qd[..., QD_A:QD_A + 3]
    det_A = A[..., 0] * A[..., 1] - A[..., 2] ** 2
    r = np.maximum((a[..., 0] * a[..., 1] - a[..., 2] ** 2) / det_A, 1e-30)
    s2sq = np.maximum(principal_stretches(A, a)[..., 1] ** 2, 1e-300)
    s1sq = r / s2sq
    C = qd[..., QD_CM:QD_CM + 9].reshape(*qd.shape[:-1], 3, 3)
    eps = 0.5 * (a - A)
    # the barrier's part, 4 s1^2 g'' q^2 + 2 g' q with q = s2^2 (P has rank one and
    # a^{-1} A v = v / s1^2), is 3 c (2 L + L^2) / s1^2 in any principal direction
    c = qd[..., QD_CJ]
    on = (c != 0.0) & (r < qd[..., QD_R0])
    L = np.where(on, 0.5 * np.log(np.where(on, qd[..., QD_R0], 1.0) / np.where(on, r, 1.0)),
                 0.0)
    barrier = 3.0 * c * (2.0 * L + L * L) / s1sq

    def along(v1, v2):
        # v A-normalised; P = (A v)(A v)^T
        norm = np.sqrt(A[..., 0] * v1**2 + 2.0 * A[..., 2] * v1 * v2 + A[..., 1] * v2**2)
        w1 = (A[..., 0] * v1 + A[..., 2] * v2) / norm
        w2 = (A[..., 2] * v1 + A[..., 1] * v2) / norm
        p = np.stack([w1 * w1, w2 * w2, w1 * w2], axis=-1)
        pCp = np.einsum("...i,...ij,...j", p, C, p)
        return (s1sq * pCp + np.einsum("...i,...ij,...j", p, C, eps) + barrier) / pCp

    # v solves (a - s1^2 A) v = 0: a null vector of that 2 x 2 matrix, from its
    # larger row
    m11, m22, m12 = (a[..., k] - s1sq * A[..., k] for k in range(3))
    row1 = np.abs(m11) >= np.abs(m22)
    v1 = np.where(row1, -m12, m22)
    v2 = np.where(row1, m11, -m12)
    equal = (s2sq - s1sq <= EQUAL_STRETCH_GAP * s2sq) | (v1**2 + v2**2 == 0.0)
    kappa = along(np.where(equal, 1.0, v1), np.where(equal, 0.0, v2))
    if equal.any():
        # an A-orthonormal basis (e, f) of the tangent plane, directions cos(t) e +
        # sin(t) f over half a turn (kappa has period pi in t), and a parabola through
        # the smallest sample and its two neighbours for the minimum between samples
        e1 = 1.0 / np.sqrt(A[..., 0])
        f1 = -A[..., 2] / np.sqrt(A[..., 0] * det_A)
        f2 = A[..., 0] / np.sqrt(A[..., 0] * det_A)

        def at(t):
            return along(np.cos(t) * e1 + np.sin(t) * f1, np.sin(t) * f2)

        n = EQUAL_STRETCH_ANGLES
        dt = np.pi / n
        ks = np.stack([at(i * dt) for i in range(n)])
        i0 = np.argmin(ks, axis=0)
        k0, km, kp = (np.take_along_axis(ks, ((i0 + d) % n)[None], axis=0)[0]
                      for d in (0, -1, 1))
        t0 = (i0 + _vertex(km, k0, kp)) * dt
        # once more on a quarter of the spacing: the error of the first vertex
        # (~1e-3 of the range of kappa over t for 24 angles) falls by ~4^4
        h = 0.25 * dt
        k0, km, kp = at(t0), at(t0 - h), at(t0 + h)
        best = np.minimum(np.minimum(k0, ks.min(axis=0)), at(t0 + _vertex(km, k0, kp) * h))
        kappa = np.where(equal, best, kappa)
    return kappa


def _vertex(km, k0, kp):
    """Offset, in sample spacings and within one, of the vertex of the parabola through
    ``(-1, km), (0, k0), (1, kp)`` (0 where it opens downward or is flat)."""
    curv = km - 2.0 * k0 + kp
    shift = np.where(curv > 0.0, 0.5 * (km - kp) / np.where(curv > 0.0, curv, 1.0), 0.0)
    return np.clip(shift, -1.0, 1.0)


def membrane_extremes(model, u_local: np.ndarray) -> tuple[float, float, float]:
    """The smallest and largest principal stretch and the smallest
    :func:`membrane_convexity` over the quadrature points of all cells, from one
    evaluation of the surface (collective; the same on every rank).  The stretches
    are ``(nan, nan)`` when any rank meets a non-finite stretch (a broken state: a
    MIN over NaN would depend on the order of the ranks), the convexity nan when any
    rank meets a non-finite one."""
    from mpi4py import MPI

    from pshell.shell.kernels import QD_A

    a = surface_metric(model.tables.evaluate(model.local.points + u_local))
    s = principal_stretches(model.qd[..., QD_A:QD_A + 3], a)
    k = membrane_convexity(model.qd, a)
    mpi = model.comm.tompi4py()
    lo = hi = kappa = math.nan
    if mpi.allreduce(bool(np.isfinite(s).all()), op=MPI.LAND):
        lo = mpi.allreduce(float(s[..., 0].min()) if s.size else math.inf, op=MPI.MIN)
        hi = mpi.allreduce(float(s[..., 1].max()) if s.size else -math.inf, op=MPI.MAX)
    if mpi.allreduce(bool(np.isfinite(k).all()), op=MPI.LAND):
        kappa = mpi.allreduce(float(k.min()) if k.size else math.inf, op=MPI.MIN)
    return lo, hi, kappa


def convexity_min(model, u_local: np.ndarray) -> float:
    """The smallest :func:`membrane_convexity` over all cells (:func:`membrane_extremes`)."""
    return membrane_extremes(model, u_local)[2]


def principal_stretches(A: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Principal stretches from reference and current metrics.

    Parameters
    ----------
    A, a : (..., 3)
        Covariant metrics ``[g_11, g_22, g_12]`` of the reference and the current
        surface at the same points (``A`` positive definite).

    Returns
    -------
    (..., 2)
        ``s_1 <= s_2`` (dimensionless; 1: no stretch).
    """
    A = np.asarray(A, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    det_A = A[..., 0] * A[..., 1] - A[..., 2] ** 2
    # M = A^{-1} a, A^{-1} = [[A22, -A12], [-A12, A11]] / det A
    m11 = (A[..., 1] * a[..., 0] - A[..., 2] * a[..., 2]) / det_A
    m12 = (A[..., 1] * a[..., 2] - A[..., 2] * a[..., 1]) / det_A
    m21 = (A[..., 0] * a[..., 2] - A[..., 2] * a[..., 0]) / det_A
    m22 = (A[..., 0] * a[..., 1] - A[..., 2] * a[..., 2]) / det_A
    # (s_2^2 - s_1^2)^2 / 4 from the entries of M, not as t^2/4 - det M, whose
    # cancellation would leave sqrt(eps) errors where the two stretches are equal
    disc = np.sqrt(np.clip(0.25 * (m11 - m22) ** 2 + m12 * m21, 0.0, None))
    half = 0.5 * (m11 + m22)
    lo = np.clip(half - disc, 0.0, None)
    hi = np.clip(half + disc, 0.0, None)
    return np.sqrt(np.stack([lo, hi], axis=-1))


def surface_metric(geo: np.ndarray) -> np.ndarray:
    """Covariant metric of a surface from its derivatives.

    Parameters
    ----------
    geo : (..., 6, 3)
        Position and derivatives at points, as
        :meth:`pshell.shell.patches.PatchTables.evaluate` returns them (rows 1 and 2:
        the tangents ``a_1``, ``a_2``; units of length).

    Returns
    -------
    (..., 3)
        ``[a_1.a_1, a_2.a_2, a_1.a_2]`` (length squared).
    """
    a1, a2 = geo[..., 1, :], geo[..., 2, :]
    return np.stack([np.einsum("...i,...i", a1, a1), np.einsum("...i,...i", a2, a2),
                     np.einsum("...i,...i", a1, a2)], axis=-1)


def stretch_range(model, u_local: np.ndarray) -> tuple[float, float]:
    """Smallest and largest principal stretch over the quadrature points of all
    cells (collective over the model's communicator).

    Parameters
    ----------
    model
        :class:`pshell.shell.model.ShellModel`.
    u_local
        Control-point displacements of this rank's local mesh, ``(n_local, 3)``.

    Returns
    -------
    (float, float)
        The smallest ``s_1`` and the largest ``s_2`` (dimensionless), the same on every
        rank; ``(nan, nan)`` when any rank meets a non-finite stretch (a broken state:
        a MIN over NaN would depend on the order of the ranks).
    """
    lo, hi, _ = membrane_extremes(model, u_local)
    return lo, hi
