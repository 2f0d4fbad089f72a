"""Numba kernels: Koiter shell energy, its gradient and exact Hessian, and the
enclosed volume with its gradient and Hessian, on Loop subdivision patches.

Per quadrature point, with current limit-surface derivatives ``a_1, a_2``
(first) and ``a_11, a_22, a_12`` (second), unit normal ``n``:

* membrane strain (covariant) ``eps = [e11, e22, e12]``,
  ``e_ab = (a_a . a_b - A_ab) / 2``;
* bending strain ``kap_ab = B_ab - a_ab . n`` with ``B_ab = A_ab . N``;
* energy ``U = sum_q (eps^T Cm eps + kap^T Cb kap) / 2`` where the weighted
  stiffness matrices ``Cm = h T^T Q T w dA`` and ``Cb = h^3/12 T^T Q T w dA``
  (``T`` maps covariant components to Voigt components in the material
  frame) are precomputed per quadrature point;
* volume ``V = sum_q w_q x . (a_1 x a_2) / 3``;
* an optional area barrier (``shell.area_barrier``) added to the membrane
  energy: with the area ratio ``J = |a_1 x a_2| / |A_1 x A_2|``,
  ``r = J^2 = det(A + 2 eps) / det A`` and ``r0 = J0^2``, the term
  ``c (ln(J0 / J))^3 = c (ln(r0 / r) / 2)^3`` for ``r < r0`` (zero above, C2
  at ``r0``; ``c`` per quadrature point in ``qd``, 0: none).  It is a convex
  function of ``J`` that grows without bound as ``J -> 0``; its gradient and
  Hessian in ``eps`` are added to the membrane forces and to the membrane
  stiffness (:func:`_area_barrier`).

Derivatives are exact (see ``docs`` in the module body).  The kernels loop
over elements sequentially and scatter straight into the local residual
array or the local CSR value array, so no element matrices are stored.
"""

from __future__ import annotations

import numba
import numpy as np

# Layout of the per-quadrature-point reference data ``qd[e, q, :]``.
QD_CM, QD_CB, QD_A, QD_B, QD_CJ, QD_R0, QD_SIZE = 0, 9, 18, 21, 24, 25, 26

_jit = numba.njit(cache=True, fastmath=False, nogil=True)


@_jit
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@_jit
def _skew(a, out):
    out[0, 0] = 0.0
    out[0, 1] = -a[2]
    out[0, 2] = a[1]
    out[1, 0] = a[2]
    out[1, 1] = 0.0
    out[1, 2] = -a[0]
    out[2, 0] = -a[1]
    out[2, 1] = a[0]
    out[2, 2] = 0.0


@_jit
def _qp_state(B, n, pts, x, s):
    """Fill s[0:6] with x, a1, a2, a11, a22, a12 at one quadrature point."""
    for d in range(6):
        for k in range(3):
            acc = 0.0
            for i in range(n):
                acc += B[d, i] * x[pts[i], k]
            s[d, k] = acc


@_jit
def _strains(s, qd, eps, kap, nrm, c, tmp):
    """Strains, unit normal, j = |a1 x a2| and c_k = P a_k / j; returns j."""
    a1, a2 = s[1], s[2]
    eps[0] = 0.5 * (a1[0] * a1[0] + a1[1] * a1[1] + a1[2] * a1[2] - qd[QD_A])
    eps[1] = 0.5 * (a2[0] * a2[0] + a2[1] * a2[1] + a2[2] * a2[2] - qd[QD_A + 1])
    eps[2] = 0.5 * (a1[0] * a2[0] + a1[1] * a2[1] + a1[2] * a2[2] - qd[QD_A + 2])
    _cross(a1, a2, tmp)
    j = np.sqrt(tmp[0] * tmp[0] + tmp[1] * tmp[1] + tmp[2] * tmp[2])
    for k in range(3):
        nrm[k] = tmp[k] / j
    for m in range(3):
        a = s[3 + m]
        b = a[0] * nrm[0] + a[1] * nrm[1] + a[2] * nrm[2]
        kap[m] = qd[QD_B + m] - b
        for k in range(3):
            c[m, k] = (a[k] - b * nrm[k]) / j
    return j


@_jit
def _resultants(qd, eps, kap, c, nm, mb, cm):
    """Weighted stress resultants ``nm = Cm eps``, ``mb = Cb kap`` and
    ``cm = sum_k mb_k c_k`` at one quadrature point."""
    for a in range(3):
        nm[a] = 0.0
        mb[a] = 0.0
        for b in range(3):
            nm[a] += qd[QD_CM + 3 * a + b] * eps[b]
            mb[a] += qd[QD_CB + 3 * a + b] * kap[b]
    for k in range(3):
        cm[k] = mb[0] * c[0, k] + mb[1] * c[1, k] + mb[2] * c[2, k]


@_jit
def _barrier_state(qd, eps):
    """``(L, r, det A, a11, a22, a12)`` of the area barrier at one point:
    ``a_ab = A_ab + 2 e_ab``, ``r = det a / det A`` (clamped at 1e-30: a patch of zero
    area, a1 parallel to a2, gets a huge, finite barrier) and ``L = ln(r0 / r) / 2``,
    0 where the barrier does not act (``r >= r0`` or ``c == 0``)."""
    a11 = qd[QD_A] + 2.0 * eps[0]
    a22 = qd[QD_A + 1] + 2.0 * eps[1]
    a12 = qd[QD_A + 2] + 2.0 * eps[2]
    det_a0 = qd[QD_A] * qd[QD_A + 1] - qd[QD_A + 2] * qd[QD_A + 2]
    r = max((a11 * a22 - a12 * a12) / det_a0, 1e-30)
    L = 0.0
    if qd[QD_CJ] != 0.0 and r < qd[QD_R0]:
        L = 0.5 * np.log(qd[QD_R0] / r)
    return L, r, det_a0, a11, a22, a12


@numba.njit(cache=True, nogil=True)
def barrier_energy_kernel(x, patches, size, etype, basis, weights, qd):
    """The area barrier's part of the membrane energy over the given elements
    (included in the ``U_membrane`` of :func:`residual_kernel`)."""
    ne = patches.shape[0]
    nq = weights.shape[0]
    s = np.empty((6, 3))
    eps = np.empty(3)
    kap = np.empty(3)
    nrm = np.empty(3)
    c = np.empty((3, 3))
    tmp = np.empty(3)
    total = 0.0
    for e in range(ne):
        for q in range(nq):
            d = qd[e, q]
            if d[QD_CJ] == 0.0:
                continue
            _qp_state(basis[etype[e], q], size[e], patches[e], x, s)
            _strains(s, d, eps, kap, nrm, c, tmp)
            L = _barrier_state(d, eps)[0]
            total += d[QD_CJ] * L * L * L
    return total


@_jit
def _area_barrier(qd, eps, nm, ce):
    """Add the area barrier's force to ``nm`` and its stiffness to ``ce`` (3, 3);
    returns its energy (0 where ``r >= r0`` or ``c == 0``).

    ``r = det a / det A`` with ``a_ab = A_ab + 2 e_ab``:
    ``dr/de = [2 a22, 2 a11, -4 a12] / det A``, ``d2r/de11 de22 = 4 / det A``,
    ``d2r/de12^2 = -8 / det A``.  With ``L = ln(r0 / r) / 2``:
    ``Psi = L^3``, ``Psi' = -3 L^2 / (2 r)``, ``Psi'' = 3 (L + L^2) / (2 r^2)``.
    """
    c = qd[QD_CJ]
    if c == 0.0:
        return 0.0
    L, r, det_a0, a11, a22, a12 = _barrier_state(qd, eps)
    if L == 0.0:
        return 0.0
    d1 = -1.5 * c * L * L / r
    d2 = 1.5 * c * (L + L * L) / (r * r)
    g0 = 2.0 * a22 / det_a0
    g1 = 2.0 * a11 / det_a0
    g2 = -4.0 * a12 / det_a0
    nm[0] += d1 * g0
    nm[1] += d1 * g1
    nm[2] += d1 * g2
    ce[0, 0] += d2 * g0 * g0
    ce[0, 1] += d2 * g0 * g1 + d1 * 4.0 / det_a0
    ce[0, 2] += d2 * g0 * g2
    ce[1, 1] += d2 * g1 * g1
    ce[1, 2] += d2 * g1 * g2
    ce[2, 2] += d2 * g2 * g2 - d1 * 8.0 / det_a0
    ce[1, 0] = ce[0, 1]
    ce[2, 0] = ce[0, 2]
    ce[2, 1] = ce[1, 2]
    return c * L * L * L


@_jit
def _energy_terms(qd, eps, kap):
    um = 0.0
    ub = 0.0
    for a in range(3):
        for b in range(3):
            um += 0.5 * eps[a] * qd[QD_CM + 3 * a + b] * eps[b]
            ub += 0.5 * kap[a] * qd[QD_CB + 3 * a + b] * kap[b]
    return um, ub


@numba.njit(cache=True, nogil=True)
def residual_kernel(x, patches, size, etype, basis, weights, qd, f, g):
    """Accumulate dU/dx into ``f`` and dV/dx into ``g`` (both (npts, 3)).

    Returns ``(U_membrane, U_bending, V)`` summed over the given elements.
    """
    ne = patches.shape[0]
    nq = weights.shape[0]
    s = np.empty((6, 3))
    eps = np.empty(3)
    kap = np.empty(3)
    nrm = np.empty(3)
    c = np.empty((3, 3))
    tmp = np.empty(3)
    nm = np.empty(3)
    mb = np.empty(3)
    g1 = np.empty(3)
    g2 = np.empty(3)
    cm = np.empty(3)
    t1 = np.empty(3)
    t2 = np.empty(3)
    v12 = np.empty(3)
    w2x = np.empty(3)
    wx1 = np.empty(3)
    ce = np.zeros((3, 3))  # the barrier's stiffness, unused by the residual
    um_tot = 0.0
    ub_tot = 0.0
    vol = 0.0
    for e in range(ne):
        n = size[e]
        pts = patches[e]
        for q in range(nq):
            B = basis[etype[e], q]
            d = qd[e, q]
            _qp_state(B, n, pts, x, s)
            _strains(s, d, eps, kap, nrm, c, tmp)
            um, ub = _energy_terms(d, eps, kap)
            _resultants(d, eps, kap, c, nm, mb, cm)
            um_tot += um + _area_barrier(d, eps, nm, ce)
            ub_tot += ub
            _cross(s[2], cm, t1)
            _cross(cm, s[1], t2)
            for k in range(3):
                g1[k] = nm[0] * s[1, k] + 0.5 * nm[2] * s[2, k] - t1[k]
                g2[k] = nm[1] * s[2, k] + 0.5 * nm[2] * s[1, k] - t2[k]
            wv = weights[q] / 3.0
            _cross(s[1], s[2], v12)
            _cross(s[2], s[0], w2x)
            _cross(s[0], s[1], wx1)
            vol += wv * (s[0, 0] * v12[0] + s[0, 1] * v12[1] + s[0, 2] * v12[2])
            for i in range(n):
                dm = mb[0] * B[3, i] + mb[1] * B[4, i] + mb[2] * B[5, i]
                p = pts[i]
                for k in range(3):
                    f[p, k] += B[1, i] * g1[k] + B[2, i] * g2[k] - dm * nrm[k]
                    g[p, k] += wv * (B[0, i] * v12[k] + B[1, i] * w2x[k]
                                     + B[2, i] * wx1[k])
    return um_tot, ub_tot, vol


@_jit
def _material_part(s, d, ce, nrm, c, tmp, ac, Y, Z):
    """Material (constitutive) part of the reduced Hessian; overwrites ``Z``.

    ``ce`` (3, 3) is the membrane stiffness ``d2W/d eps2`` at the point (the
    weighted ``Cm`` plus the area barrier's).

    ``Y[slot, strain, :]`` is the derivative of strain component ``r``
    (e11, e22, e12, kappa_11, kappa_22, kappa_12) with respect to a slot vector.
    """
    a1, a2 = s[1], s[2]
    Y[:] = 0.0
    for k in range(3):
        Y[1, 0, k] = a1[k]
        Y[2, 1, k] = a2[k]
        Y[1, 2, k] = 0.5 * a2[k]
        Y[2, 2, k] = 0.5 * a1[k]
    for m in range(3):
        _cross(a2, c[m], tmp)
        _cross(c[m], a1, ac)
        for k in range(3):
            Y[3 + m, 3 + m, k] = -nrm[k]
            Y[1, 3 + m, k] = -tmp[k]
            Y[2, 3 + m, k] = -ac[k]
    # Material part Z[s, t] = sum_rr' Y[s, r] Cfull[r, r'] Y[t, r'] (Cfull =
    # blockdiag(Cm, Cb)), using the sparsity of Y: slot 0 (position) has no
    # strain; the second-derivative slot 3+m enters only kappa_m, through -n.
    Z[:] = 0.0
    for si in range(1, 3):
        for t in range(si, 3):
            for a in range(3):
                for b in range(3):
                    acc = 0.0
                    for r in range(3):
                        for q in range(3):
                            acc += Y[si, r, a] * ce[r, q] * Y[t, q, b]
                            acc += Y[si, 3 + r, a] * d[QD_CB + 3 * r + q] * Y[t, 3 + q, b]
                    Z[si, t, a, b] = acc
        for m in range(3):
            for a in range(3):
                acc = 0.0
                for r in range(3):
                    acc += Y[si, 3 + r, a] * d[QD_CB + 3 * r + m]
                for b in range(3):
                    Z[si, 3 + m, a, b] = -acc * nrm[b]
    for m in range(3):
        for m2 in range(m, 3):
            cb = d[QD_CB + 3 * m + m2]
            for a in range(3):
                for b in range(3):
                    Z[3 + m, 3 + m2, a, b] = cb * nrm[a] * nrm[b]


@_jit
def qp_reduced_hessian(s, d, wv, Z, eps, kap, nrm, c, tmp, ac, nm, mb, cm, Y,
                       P, Mc, S1, S2, SX, SC, T1, T2, ce):
    """Reduced Hessian ``Z`` (6, 6, 3, 3) of ``U + p V`` at one quadrature point.

    The Hessian block of control points ``I, J`` is
    ``sum_{s,t} B[s, I] B[t, J] Z[s, t]`` with ``B`` the six basis rows
    (value, d/dv, d/dw, d2/dv2, d2/dw2, d2/dvdw), because every strain and
    the volume depend on the control points only through ``x, a_1, a_2,
    a_11, a_22, a_12``.  ``wv`` is ``p w_q / 3``.  ``Z[t, s] = Z[s, t]^T``.
    """
    j = _strains(s, d, eps, kap, nrm, c, tmp)
    a1, a2 = s[1], s[2]
    _resultants(d, eps, kap, c, nm, mb, cm)
    for a in range(3):
        for b in range(3):
            ce[a, b] = d[QD_CM + 3 * a + b]
    _area_barrier(d, eps, nm, ce)
    sm = 0.0
    for m in range(3):
        sm += mb[m] * (s[3 + m, 0] * nrm[0] + s[3 + m, 1] * nrm[1] + s[3 + m, 2] * nrm[2])
    _material_part(s, d, ce, nrm, c, tmp, ac, Y, Z)
    # P = I - n n^T;  Mc = -(n cm^T + cm n^T + (sm/j) P) / j
    for a in range(3):
        for b in range(3):
            P[a, b] = (1.0 if a == b else 0.0) - nrm[a] * nrm[b]
    for a in range(3):
        for b in range(3):
            Mc[a, b] = -(nrm[a] * cm[b] + cm[a] * nrm[b] + sm / j * P[a, b]) / j
    _skew(a1, S1)
    _skew(a2, S2)
    _skew(cm, SC)
    _skew(s[0], SX)
    for a in range(3):
        for b in range(3):
            acc1 = 0.0
            acc2 = 0.0
            for k in range(3):
                acc1 += Mc[a, k] * S2[k, b]
                acc2 += Mc[a, k] * S1[k, b]
            T1[a, b] = acc1
            T2[a, b] = acc2
    # Hessian of sum_k mb_k (a_k . n):  H11 = -[a2] Mc [a2],
    # H12 = -[cm] + [a2] Mc [a1], H22 = -[a1] Mc [a1]; mixed with a_k:
    # mb_k [a2] P / j and -mb_k [a1] P / j.  kappa = B - b enters with minus.
    for a in range(3):
        for b in range(3):
            h11 = 0.0
            h12 = 0.0
            h22 = 0.0
            w1 = 0.0
            w2 = 0.0
            for k in range(3):
                h11 -= S2[a, k] * T1[k, b]
                h12 += S2[a, k] * T2[k, b]
                h22 -= S1[a, k] * T2[k, b]
                w1 += S2[a, k] * P[k, b]
                w2 -= S1[a, k] * P[k, b]
            h12 -= SC[a, b]
            idm = 1.0 if a == b else 0.0
            Z[1, 1, a, b] += nm[0] * idm - h11
            Z[1, 2, a, b] += 0.5 * nm[2] * idm - h12
            Z[2, 2, a, b] += nm[1] * idm - h22
            for m in range(3):
                Z[1, 3 + m, a, b] -= mb[m] * w1 / j
                Z[2, 3 + m, a, b] -= mb[m] * w2 / j
            # volume: x.(a1 x a2) is trilinear in (x, a1, a2)
            Z[0, 1, a, b] -= wv * S2[a, b]
            Z[0, 2, a, b] += wv * S1[a, b]
            Z[1, 2, a, b] -= wv * SX[a, b]
    for si in range(6):
        for t in range(si + 1, 6):
            for a in range(3):
                for b in range(3):
                    Z[t, si, b, a] = Z[si, t, a, b]


@numba.njit(cache=True, nogil=True, fastmath=True)
def tangent_kernel(x, patches, size, etype, basis, weights, qd, pressure,
                   blockpos, vrowptr, vals):
    """Add the Hessian of ``U + pressure * V`` into the CSR value array ``vals``.

    Per element, with ``B_q`` the (6, n) basis rows at quadrature point ``q``
    and ``Z_q`` the reduced Hessian, the element matrix is
    ``K[I, J] = sum_q sum_st B_q[s, I] Z_q[s, t] B_q[t, J]``; it is computed as
    two small matrix products per element (BLAS through ``np.dot``):
    ``W_q = Z_q B_q`` and ``K = [B_1; ...; B_nq]^T [W_1; ...; W_nq]``.

    ``blockpos[e, I, J]`` is the position of the vertex block (patch[I],
    patch[J]) in the vertex-level CSR with row pointer ``vrowptr``; the
    dof-level CSR is its Kronecker expansion with 3x3 blocks (row ``3a+i``
    holds, for each vertex column ``b`` of vertex row ``a``, the columns
    ``3b, 3b+1, 3b+2``).
    """
    ne = patches.shape[0]
    nq = weights.shape[0]
    s = np.empty((6, 3))
    eps = np.empty(3)
    kap = np.empty(3)
    nrm = np.empty(3)
    c = np.empty((3, 3))
    tmp = np.empty(3)
    ac = np.empty(3)
    nm = np.empty(3)
    mb = np.empty(3)
    cm = np.empty(3)
    Y = np.empty((6, 6, 3))
    P = np.empty((3, 3))
    Mc = np.empty((3, 3))
    S1 = np.empty((3, 3))
    S2 = np.empty((3, 3))
    SX = np.empty((3, 3))
    SC = np.empty((3, 3))
    T1 = np.empty((3, 3))
    T2 = np.empty((3, 3))
    Z = np.empty((6, 6, 3, 3))
    Zt = np.empty((54, 6))
    ce = np.empty((3, 3))
    for e in range(ne):
        n = size[e]
        pts = patches[e]
        Bc = np.empty((nq, 6, n))
        Wq = np.empty((nq, 54, n))
        for q in range(nq):
            B = basis[etype[e], q]
            for t in range(6):
                for jj in range(n):
                    Bc[q, t, jj] = B[t, jj]
            _qp_state(B, n, pts, x, s)
            qp_reduced_hessian(s, qd[e, q], pressure * weights[q] / 3.0, Z, eps, kap, nrm,
                               c, tmp, ac, nm, mb, cm, Y, P, Mc, S1, S2, SX, SC, T1, T2, ce)
            for si in range(6):
                for a in range(3):
                    for b in range(3):
                        for t in range(6):
                            Zt[si * 9 + a * 3 + b, t] = Z[si, t, a, b]
            np.dot(Zt, Bc[q], Wq[q])  # W[(s, a, b), J]
        # Ke[I, (a, b, J)]
        Ke = np.dot(Bc.reshape(nq * 6, n).T, Wq.reshape(nq * 6, 9 * n))
        for i in range(n):
            va = pts[i]
            rlen = vrowptr[va + 1] - vrowptr[va]
            for jj in range(n):
                k = blockpos[e, i, jj] - vrowptr[va]
                base = 9 * vrowptr[va] + 3 * k
                for a in range(3):
                    ra = base + a * 3 * rlen
                    for b in range(3):
                        vals[ra + b] += Ke[i, (3 * a + b) * n + jj]
