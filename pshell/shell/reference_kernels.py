"""Reference (numpy) implementation of the shell and volume terms, for tests.

Independent of the numba kernels in how the Hessian is obtained: the energy
density per quadrature point is written as a function of the six "slot"
vectors ``(x, a_1, a_2, a_11, a_22, a_12)``; its slot gradient is analytic
and its slot Hessian comes from a complex-step derivative of that gradient
(exact to round-off, no hand-derived second derivatives).  Element vectors
and matrices then follow from the chain rule with the basis rows, batched
with ``einsum`` over all elements and quadrature points.  Slow (dense
per-element matrices); use only on small meshes.  The area barrier is written
through ``r = |a_1 x a_2|^2 / det A`` in the slots (the numba kernels go
through the strains instead).
"""

from __future__ import annotations

import numpy as np

from pshell.shell.kernels import QD_A, QD_B, QD_CB, QD_CJ, QD_CM, QD_R0


def _barrier_log(r, qd):
    """``L = ln(r0 / r) / 2`` where the barrier acts, else 0 (real or complex ``r``)."""
    r0 = qd[..., QD_R0]
    inside = (r.real < r0) & (qd[..., QD_CJ] > 0.0)
    return 0.5 * np.log(np.where(inside, r0 / np.where(inside, r, 1.0), 1.0))


def _slot_gradient(S: np.ndarray, qd: np.ndarray, wv: np.ndarray) -> np.ndarray:
    """Gradient of the density with respect to the slots.

    ``S`` (..., 6, 3) slot vectors (real or complex), ``qd`` (..., 26),
    ``wv`` (...) volume weight ``p w / 3``.  Returns (..., 6, 3).
    """
    x, a1, a2 = S[..., 0, :], S[..., 1, :], S[..., 2, :]
    Cm = qd[..., QD_CM:QD_CM + 9].reshape(qd.shape[:-1] + (3, 3))
    Cb = qd[..., QD_CB:QD_CB + 9].reshape(qd.shape[:-1] + (3, 3))
    A = qd[..., QD_A:QD_A + 3]
    B = qd[..., QD_B:QD_B + 3]

    def dot(u, v):
        return np.sum(u * v, axis=-1)

    eps = np.stack([0.5 * (dot(a1, a1) - A[..., 0]), 0.5 * (dot(a2, a2) - A[..., 1]),
                    0.5 * (dot(a1, a2) - A[..., 2])], axis=-1)
    v = np.cross(a1, a2)
    j = np.sqrt(dot(v, v))
    n = v / j[..., None]
    ak = S[..., 3:6, :]
    b = np.sum(ak * n[..., None, :], axis=-1)
    kap = B - b
    Nm = np.einsum("...ab,...b->...a", Cm, eps)
    Mb = np.einsum("...ab,...b->...a", Cb, kap)
    c = (ak - b[..., None] * n[..., None, :]) / j[..., None, None]
    cm = np.sum(Mb[..., None] * c, axis=-2)
    g = np.zeros(S.shape, dtype=S.dtype)
    g[..., 0, :] = wv[..., None] * v
    g[..., 1, :] = (Nm[..., 0, None] * a1 + 0.5 * Nm[..., 2, None] * a2 - np.cross(a2, cm)
                    + wv[..., None] * np.cross(a2, x))
    g[..., 2, :] = (Nm[..., 1, None] * a2 + 0.5 * Nm[..., 2, None] * a1 - np.cross(cm, a1)
                    + wv[..., None] * np.cross(x, a1))
    g[..., 3:6, :] = -Mb[..., None] * n[..., None, :]
    # area barrier c L^3, L = ln(r0/r)/2: dW/dr = -3 c L^2 / (2 r)
    det_a0 = A[..., 0] * A[..., 1] - A[..., 2] ** 2
    r = dot(v, v) / det_a0
    L = _barrier_log(r, qd)
    dw = -1.5 * qd[..., QD_CJ] * L * L / r
    g[..., 1, :] += (2.0 * dw / det_a0)[..., None] * (dot(a2, a2)[..., None] * a1
                                                     - dot(a1, a2)[..., None] * a2)
    g[..., 2, :] += (2.0 * dw / det_a0)[..., None] * (dot(a1, a1)[..., None] * a2
                                                     - dot(a1, a2)[..., None] * a1)
    return g


def _slots(x, tables):
    B = tables.basis[tables.etype]  # (ne, nq, 6, nmax)
    return B, np.einsum("eqsi,eik->eqsk", B, x[tables.patches])


def energy_and_volume(x, tables, qd):
    """``(U_membrane, U_bending, V)`` summed over the elements."""
    _B, S = _slots(x, tables)
    a1, a2 = S[..., 1, :], S[..., 2, :]
    A = qd[..., QD_A:QD_A + 3]
    eps = np.stack([0.5 * (np.sum(a1 * a1, -1) - A[..., 0]),
                    0.5 * (np.sum(a2 * a2, -1) - A[..., 1]),
                    0.5 * (np.sum(a1 * a2, -1) - A[..., 2])], axis=-1)
    v = np.cross(a1, a2)
    n = v / np.linalg.norm(v, axis=-1)[..., None]
    kap = qd[..., QD_B:QD_B + 3] - np.sum(S[..., 3:6, :] * n[..., None, :], -1)
    Cm = qd[..., QD_CM:QD_CM + 9].reshape(qd.shape[:-1] + (3, 3))
    Cb = qd[..., QD_CB:QD_CB + 9].reshape(qd.shape[:-1] + (3, 3))
    det_a0 = A[..., 0] * A[..., 1] - A[..., 2] ** 2
    L = _barrier_log(np.sum(v * v, -1) / det_a0, qd)
    um = (0.5 * np.einsum("eqa,eqab,eqb->", eps, Cm, eps)
          + np.sum(qd[..., QD_CJ] * L**3))
    ub = 0.5 * np.einsum("eqa,eqab,eqb->", kap, Cb, kap)
    vol = np.einsum("eqk,eqk,q->", S[..., 0, :], v, tables.weights) / 3.0
    return float(um), float(ub), float(vol)


def gradient(x, tables, qd, pressure: float, n_points: int) -> np.ndarray:
    """Gradient of ``U + pressure V`` with respect to the control points (n, 3)."""
    B, S = _slots(x, tables)
    wv = np.broadcast_to(pressure * tables.weights / 3.0, S.shape[:2])
    g = _slot_gradient(S, qd, wv)
    ge = np.einsum("eqsi,eqsk->eik", B, g)
    valid = np.arange(tables.patches.shape[1])[None, :] < tables.size[:, None]
    out = np.zeros((n_points, 3))
    np.add.at(out, tables.patches[valid], ge[valid])
    return out


def element_hessians(x, tables, qd, pressure: float, h: float = 1e-30) -> np.ndarray:
    """Dense element Hessians (ne, nmax, 3, nmax, 3) of ``U + pressure V``."""
    B, S = _slots(x, tables)
    wv = np.broadcast_to(pressure * tables.weights / 3.0, S.shape[:2])
    Z = np.zeros(S.shape[:2] + (6, 3, 6, 3))
    for t in range(6):
        for b in range(3):
            Sc = S.astype(complex)
            Sc[..., t, b] += 1j * h
            Z[..., :, :, t, b] = _slot_gradient(Sc, qd, wv).imag / h
    return np.einsum("eqsi,eqsatb,eqtj->eiajb", B, Z, B)


def hessian_matvec(x, tables, qd, pressure: float, d: np.ndarray) -> np.ndarray:
    """Hessian of ``U + pressure V`` applied to a direction ``d`` (n, 3)."""
    He = element_hessians(x, tables, qd, pressure)
    valid = np.arange(tables.patches.shape[1])[None, :] < tables.size[:, None]
    de = d[tables.patches] * valid[..., None]
    ye = np.einsum("eiajb,ejb->eia", He, de)
    out = np.zeros_like(d)
    np.add.at(out, tables.patches[valid], ye[valid])
    return out
