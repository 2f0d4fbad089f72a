"""Reference geometry: target surfaces, fitted control points, material frames.

The limit surface of a Loop control mesh lies inside the polyhedron of its
vertices, so control points placed on a sphere give a limit surface that is
too small (p_c ~ R^-2: a 1 % radius error is a 2 % pressure error).  We fit
the control points ``X`` so that the limit surface lies on the target: with
``L`` the limit-position operator at vertices and ``B`` the evaluation at
quadrature points, a few fixed-point iterations of the linear least-squares
problem ``min |L X - pi(L X)|^2 + |B X - pi(B X)|^2`` (``pi`` the radial
projection on the target) converge to a limit surface whose radial error at
quadrature points is reported by :func:`fit_control_points`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from pshell.errors import InputError
from pshell.shell.patches import PatchTables, limit_matrix


@dataclass(frozen=True)
class Spheroid:
    """Spheroid ``(x^2 + y^2) / a^2 + z^2 / c^2 = 1`` (a sphere when ``a == c``)."""

    a: float = 1.0
    c: float = 1.0

    def __post_init__(self) -> None:
        for name in ("a", "c"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise InputError(f"spheroid semi-axis {name} must be positive, got {v!r}")

    def radial_scale(self, x: np.ndarray) -> np.ndarray:
        """``rho(x)`` such that ``x / rho`` lies on the surface (radial projection)."""
        return np.sqrt((x[..., 0] ** 2 + x[..., 1] ** 2) / self.a**2
                       + x[..., 2] ** 2 / self.c**2)

    def project(self, x: np.ndarray) -> np.ndarray:
        return x / self.radial_scale(x)[..., None]

    def radial_error(self, x: np.ndarray) -> np.ndarray:
        """Signed radial distance of ``x`` from the surface (along the ray)."""
        r = np.linalg.norm(x, axis=-1)
        return r - r / self.radial_scale(x)

    @property
    def volume(self) -> float:
        return 4.0 / 3.0 * np.pi * self.a**2 * self.c

    @property
    def size(self) -> float:
        """Mean radius ``(a^2 c)^(1/3)`` (radius of the sphere of equal volume)."""
        return float((self.a**2 * self.c) ** (1.0 / 3.0))


def fit_control_points(points: np.ndarray, tris: np.ndarray, tables: PatchTables,
                       target: Spheroid, iterations: int = 8):
    """Control points whose limit surface lies on ``target``.

    Returns
    -------
    X : (n, 3)
        Fitted control points.
    max_error : float
        Maximal radial error of the limit surface at quadrature points and at
        vertex limit points, relative to the target's mean radius.
    """
    n = points.shape[0]
    L = limit_matrix(tris, n)
    B = tables.evaluation_matrix(n)
    A = (L.T @ L + B.T @ B).tocsr()
    X = target.project(points)
    import inspect

    tol_kw = "rtol" if "rtol" in inspect.signature(spla.cg).parameters else "tol"
    for _ in range(iterations):
        rhs = L.T @ target.project(L @ X) + B.T @ target.project(B @ X)
        X_new = np.empty_like(X)
        for k in range(3):
            X_new[:, k], info = spla.cg(A, rhs[:, k], x0=X[:, k], atol=0.0, maxiter=2000,
                                        **{tol_kw: 1e-13})
            if info < 0:
                raise RuntimeError("reference-geometry fit: CG breakdown")
        X = X_new
    err = np.concatenate([target.radial_error(L @ X), target.radial_error(B @ X)])
    return X, float(np.abs(err).max() / target.size)


def material_frames(xq: np.ndarray, normal: np.ndarray, axis: np.ndarray):
    """Meridional and zonal unit vectors at points ``xq`` with unit normals.

    ``e_z`` is ``axis x X`` projected on the tangent plane and normalised,
    ``e_m = N x e_z``.  At the poles (``axis x X = 0``) the frame is singular,
    as in the study; there an arbitrary tangent direction is used.
    """
    ez = np.cross(axis, xq)
    ez -= np.einsum("...k,...k->...", ez, normal)[..., None] * normal
    nz = np.linalg.norm(ez, axis=-1)
    bad = nz < 1e-12 * np.linalg.norm(xq, axis=-1)
    if bad.any():
        alt = np.cross(normal[bad], np.array([1.0, 0.0, 0.0]))
        alt2 = np.cross(normal[bad], np.array([0.0, 1.0, 0.0]))
        use2 = np.linalg.norm(alt, axis=-1) < 0.1
        alt[use2] = alt2[use2]
        ez[bad] = alt
        nz = np.linalg.norm(ez, axis=-1)
    ez /= nz[..., None]
    em = np.cross(normal, ez)
    return em, ez


def voigt_transform(A1: np.ndarray, A2: np.ndarray, em: np.ndarray,
                    ez: np.ndarray) -> np.ndarray:
    """Matrix ``T`` (..., 3, 3) mapping covariant ``[e11, e22, e12]`` to
    Voigt ``[e_mm, e_zz, 2 e_mz]`` in the orthonormal frame (e_m, e_z).

    With contravariant base vectors ``A^a`` and ``t_ia = e_i . A^a``:
    ``e_ij = t_ia t_jb e_ab``.
    """
    g11 = np.einsum("...k,...k->...", A1, A1)
    g22 = np.einsum("...k,...k->...", A2, A2)
    g12 = np.einsum("...k,...k->...", A1, A2)
    det = g11 * g22 - g12**2
    Ac1 = (g22[..., None] * A1 - g12[..., None] * A2) / det[..., None]
    Ac2 = (g11[..., None] * A2 - g12[..., None] * A1) / det[..., None]
    t11 = np.einsum("...k,...k->...", em, Ac1)
    t12 = np.einsum("...k,...k->...", em, Ac2)
    t21 = np.einsum("...k,...k->...", ez, Ac1)
    t22 = np.einsum("...k,...k->...", ez, Ac2)
    T = np.empty(A1.shape[:-1] + (3, 3))
    T[..., 0, :] = np.stack([t11**2, t12**2, 2 * t11 * t12], -1)
    T[..., 1, :] = np.stack([t21**2, t22**2, 2 * t21 * t22], -1)
    T[..., 2, :] = np.stack([2 * t11 * t21, 2 * t12 * t22, 2 * (t11 * t22 + t12 * t21)], -1)
    return T


def quadrature_data(X: np.ndarray, tables: PatchTables, Q: np.ndarray,
                    thickness: float, factor: np.ndarray,
                    axis: np.ndarray, barrier_onset: float = 0.0,
                    barrier_modulus: float = 0.0) -> np.ndarray:
    """Per-quadrature-point reference data for :mod:`pshell.shell.kernels`.

    Parameters
    ----------
    X : (n, 3)
        Reference control points.
    Q : (3, 3) or callable
        Plane-stress stiffness in the (e_m, e_z) frame, or a function of the
        reference quadrature points (ne, nq, 3) that returns it per point
        (:meth:`pshell.shell.material.Material.stiffness_field`).
    thickness
        Shell thickness ``h``.
    factor : (ne,)
        Per-element modulus factor (imperfection field; 1 for a perfect shell).
    axis : (3,)
        Unit polar axis of the orthotropy.
    barrier_onset, barrier_modulus
        Area ratio ``J0`` below which the area barrier of
        :mod:`pshell.shell.kernels` acts, and its modulus ``E_J``: the
        barrier's ``c = E_J h w dA`` (times the element's factor);
        ``barrier_onset = 0``: no barrier.

    Returns
    -------
    (ne, nq, 26)
        ``[Cm (9), Cb (9), A_ab (3), B_ab (3), c, r0]`` with ``Cm = h T^T Q T w dA``
        and ``Cb = h^3/12 T^T Q T w dA`` (``w`` the quadrature weight and
        ``dA = |A_1 x A_2|``), ``A_ab = A_a . A_b`` and ``B_ab = A_a,b . N``
        in the order (11, 22, 12), and the area barrier's weight ``c`` and
        threshold ``r0 = J0^2``.
    """
    from pshell.shell.kernels import QD_A, QD_B, QD_CB, QD_CJ, QD_CM, QD_R0, QD_SIZE

    geo = tables.evaluate(X)
    xq, A1, A2 = geo[:, :, 0], geo[:, :, 1], geo[:, :, 2]
    cr = np.cross(A1, A2)
    j0 = np.linalg.norm(cr, axis=-1)
    N = cr / j0[..., None]
    em, ez = material_frames(xq, N, np.asarray(axis, dtype=float))
    T = voigt_transform(A1, A2, em, ez)
    Qq = Q(xq) if callable(Q) else Q
    TQT = np.einsum("...ia,...ij,...jb->...ab", T, Qq, T)
    scale = (tables.weights[None, :] * j0) * np.asarray(factor)[:, None]
    ne, nq = j0.shape
    qd = np.empty((ne, nq, QD_SIZE))
    qd[..., QD_CM:QD_CM + 9] = (thickness * scale[..., None, None] * TQT).reshape(ne, nq, 9)
    qd[..., QD_CB:QD_CB + 9] = (thickness**3 / 12.0 * scale[..., None, None]
                                * TQT).reshape(ne, nq, 9)
    qd[..., QD_A] = np.einsum("...k,...k->...", A1, A1)
    qd[..., QD_A + 1] = np.einsum("...k,...k->...", A2, A2)
    qd[..., QD_A + 2] = np.einsum("...k,...k->...", A1, A2)
    for m in range(3):
        qd[..., QD_B + m] = np.einsum("...k,...k->...", geo[:, :, 3 + m], N)
    qd[..., QD_CJ] = barrier_modulus * thickness * scale if barrier_onset > 0.0 else 0.0
    qd[..., QD_R0] = barrier_onset**2
    return qd
