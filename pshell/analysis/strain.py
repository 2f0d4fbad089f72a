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
"""

from __future__ import annotations

import math

import numpy as np

#: the uniaxial stretch below which the Saint Venant–Kirchhoff membrane force falls
#: with further compression (its energy is not convex there)
SVK_SOFTENING_STRETCH = 1.0 / math.sqrt(3.0)


def softening_note(s_min: float) -> str:
    """`` (below 0.577: the membrane law softens there)`` when ``s_min`` is below
    :data:`SVK_SOFTENING_STRETCH`, else an empty string (for summaries)."""
    if s_min < SVK_SOFTENING_STRETCH:
        return f" (below {SVK_SOFTENING_STRETCH:.3f}: the membrane law softens there)"
    return ""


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
    from mpi4py import MPI

    from pshell.shell.kernels import QD_A

    geo = model.tables.evaluate(model.local.points + u_local)
    s = principal_stretches(model.qd[:, :, QD_A:QD_A + 3], surface_metric(geo))
    mpi = model.comm.tompi4py()
    if not mpi.allreduce(bool(np.isfinite(s).all()), op=MPI.LAND):
        return math.nan, math.nan
    lo = float(s[..., 0].min()) if s.size else math.inf
    hi = float(s[..., 1].max()) if s.size else -math.inf
    return mpi.allreduce(lo, op=MPI.MIN), mpi.allreduce(hi, op=MPI.MAX)
