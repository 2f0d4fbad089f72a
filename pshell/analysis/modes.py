"""Mode analysis on (nearly) spherical surfaces: spherical-harmonic degree and
where a mode lives.

A scalar field ``f`` sampled at points ``x_k`` (directions on the unit sphere)
with area weights ``w_k`` is projected on the real orthonormal spherical
harmonics ``Y_lm``: ``c_lm = sum_k w_k f_k Y_lm(x_k)``.  With weights that
integrate exactly enough, this is the least-squares projection (the ``Y_lm``
are orthonormal in the weighted inner product up to the quadrature error).
The degree of a mode is the ``l`` with the largest ``E_l = sum_m c_lm^2``;
its *fraction* is ``E_l / sum_k w_k f_k^2``, the share of the mode it explains.

Where a mode lives is read from the share of ``f^2`` in the two polar caps
(angle to the polar axis, the shell's ``polar_axis``, below 45 degrees or above
135 degrees, 29.3 % of the area):
above 0.6 "polar cap", below 0.1 "equatorial band", otherwise "spread".
Works on distributed samples (each rank passes its own points).
"""

from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI

CAP_COS = np.cos(np.pi / 4)


def degree_spectrum(directions: np.ndarray, weights: np.ndarray, fields: np.ndarray,
                    l_max: int, comm=None, chunk: int = 4000, axis=(0.0, 0.0, 1.0)):
    """Energy per degree of several fields.

    Parameters
    ----------
    directions : (n, 3)
        Unit vectors of the sample points.
    weights : (n,)
        Area weights; rescaled here to sum to 4 pi (the unit sphere), so the
        surface's size does not matter.
    fields : (n, k)
        ``k`` scalar fields.
    l_max
        Highest degree.
    comm
        mpi4py communicator to sum over (None: serial).
    axis : (3,)
        The polar axis of the caps (the shell's ``polar_axis``; need not be a unit
        vector).  The energies per degree do not depend on it.

    Returns
    -------
    spectrum : (k, l_max + 1)
        ``E_l`` of each field.
    norm2 : (k,)
        ``sum w f^2`` of each field.
    cap_share : (k,)
        Share of ``sum w f^2`` in the polar caps.
    """
    fields = np.asarray(fields, dtype=float).reshape(len(weights), -1)
    total = float(np.sum(weights))
    if comm is not None and comm.size > 1:
        total = comm.allreduce(total, op=MPI.SUM)
    weights = np.asarray(weights, dtype=float) * (4.0 * np.pi / total)
    k = fields.shape[1]
    coef = np.zeros((k, (l_max + 1) ** 2))
    for s in range(0, len(weights), chunk):
        sl = slice(s, s + chunk)
        wf = weights[sl, None] * fields[sl]
        # all harmonics of the chunk in one matrix: a single GEMM per chunk
        Y = np.empty((wf.shape[0], (l_max + 1) ** 2))
        for col, y in _real_harmonics(directions[sl], l_max):
            Y[:, col] = y
        coef += wf.T @ Y
    norm2 = (weights[:, None] * fields**2).sum(axis=0)
    ax = np.asarray(axis, dtype=float)
    ax = ax / np.linalg.norm(ax)
    cap = np.abs(directions @ ax) > CAP_COS
    cap2 = (weights[cap, None] * fields[cap] ** 2).sum(axis=0)
    if comm is not None and comm.size > 1:
        coef = comm.allreduce(coef, op=MPI.SUM)
        norm2 = comm.allreduce(norm2, op=MPI.SUM)
        cap2 = comm.allreduce(cap2, op=MPI.SUM)
    spectrum = np.zeros((k, l_max + 1))
    col = 0
    for ell in range(l_max + 1):
        spectrum[:, ell] = (coef[:, col:col + 2 * ell + 1] ** 2).sum(axis=1)
        col += 2 * ell + 1
    return spectrum, norm2, cap2 / np.maximum(norm2, 1e-300)


def _real_harmonics(d: np.ndarray, l_max: int):
    """Yield ``(column, Y)`` for the real orthonormal spherical harmonics.

    Columns are ordered by degree, then ``m = 0, 1 (cos), 1 (sin), 2 (cos), ...``.
    Normalised associated Legendre functions by the standard stable recurrence
    ``P_lm = a_lm (x P_{l-1,m} - b_lm P_{l-2,m})``; the Condon-Shortley phase is
    irrelevant here (only energies per degree are used).
    """
    x = np.clip(d[:, 2], -1.0, 1.0)
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - x * x))
    phi = np.arctan2(d[:, 1], d[:, 0])
    start = [ell * ell for ell in range(l_max + 1)]  # first column of each degree
    p_mm = np.full_like(x, np.sqrt(1.0 / (4.0 * np.pi)))
    for m in range(l_max + 1):
        if m > 0:
            p_mm = p_mm * sin_t * np.sqrt((2.0 * m + 1.0) / (2.0 * m))
        cos_m, sin_m = (np.cos(m * phi), np.sin(m * phi)) if m else (None, None)
        p_prev, p_cur = None, p_mm
        for ell in range(m, l_max + 1):
            if ell == m + 1:
                p_prev, p_cur = p_cur, np.sqrt(2.0 * m + 3.0) * x * p_cur
            elif ell > m + 1:
                a = np.sqrt((4.0 * ell * ell - 1.0) / (ell * ell - m * m))
                b = np.sqrt(((ell - 1.0) ** 2 - m * m) / (4.0 * (ell - 1.0) ** 2 - 1.0))
                p_prev, p_cur = p_cur, a * (x * p_cur - b * p_prev)
            if m == 0:
                yield start[ell], p_cur
            else:
                yield start[ell] + 2 * m - 1, np.sqrt(2.0) * p_cur * cos_m
                yield start[ell] + 2 * m, np.sqrt(2.0) * p_cur * sin_m


def classify(spectrum: np.ndarray, norm2: np.ndarray, cap_share: np.ndarray):
    """Degree, fraction explained and location label of each field."""
    degree = np.argmax(spectrum, axis=1)
    fraction = spectrum[np.arange(len(degree)), degree] / np.maximum(norm2, 1e-300)
    where = np.where(cap_share > 0.6, "polar cap",
                     np.where(cap_share < 0.1, "equatorial band", "spread"))
    return degree, fraction, where


def critical_degree(slenderness: float, nu: float) -> float:
    """Degree of the lowest classical mode, ``l (l + 1) = sqrt(12 (1 - nu^2)) R/h``."""
    lc = math.sqrt(12.0 * (1.0 - nu**2)) * slenderness
    return 0.5 * (-1.0 + math.sqrt(1.0 + 4.0 * lc))


def mode_radial_fields(model, problem, modes):
    """Radial displacement of each mode at the owned quadrature points, unit norm."""
    t = model.tables
    geo0 = t.evaluate(model.local.points)
    xq = geo0[:, :, 0].reshape(-1, 3)
    dirs = xq / np.linalg.norm(xq, axis=1, keepdims=True)
    dA = (np.linalg.norm(np.cross(geo0[:, :, 1], geo0[:, :, 2]), axis=-1)
          * t.weights).reshape(-1)
    if not modes:
        return dirs, dA, np.empty((dirs.shape[0], 0))
    n_points = model.local.points.shape[0]
    # one sparse product evaluates every mode at every quadrature point
    U = np.stack([problem.asm.local_displacement(v) for v in modes], axis=-1)
    uq = (t.evaluation_matrix(n_points) @ U.reshape(n_points, -1)).reshape(-1, 3, len(modes))
    return dirs, dA, np.einsum("iak,ia->ik", uq, dirs)


def analytic_spectrum(slenderness: float, nu: float, degrees) -> np.ndarray:
    """Shallow-shell classical spectrum ``p_l / p_ci = (L/Lc + Lc/L) / 2``."""
    lc = math.sqrt(12.0 * (1.0 - nu**2)) * slenderness
    L = np.asarray(degrees, dtype=float) * (np.asarray(degrees, dtype=float) + 1.0)
    return 0.5 * (L / lc + lc / L)
