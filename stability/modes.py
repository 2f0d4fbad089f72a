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
(polar angle below 45 degrees or above 135 degrees, 29.3 % of the area):
above 0.6 "polar cap", below 0.1 "equatorial band", otherwise "spread".
Works on distributed samples (each rank passes its own points).
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI
from scipy.special import sph_harm

CAP_COS = np.cos(np.pi / 4)


def degree_spectrum(directions: np.ndarray, weights: np.ndarray, fields: np.ndarray,
                    l_max: int, comm=None, chunk: int = 20000):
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
    polar = np.arccos(np.clip(directions[:, 2], -1.0, 1.0))
    azim = np.arctan2(directions[:, 1], directions[:, 0])
    for s in range(0, len(weights), chunk):
        sl = slice(s, s + chunk)
        wf = weights[sl, None] * fields[sl]
        col = 0
        for ell in range(l_max + 1):
            for m in range(0, ell + 1):
                y = sph_harm(m, ell, azim[sl], polar[sl])
                if m == 0:
                    coef[:, col] += y.real @ wf
                    col += 1
                else:
                    coef[:, col] += np.sqrt(2.0) * (y.real @ wf)
                    coef[:, col + 1] += np.sqrt(2.0) * (y.imag @ wf)
                    col += 2
    norm2 = (weights[:, None] * fields**2).sum(axis=0)
    cap = np.abs(directions[:, 2]) > CAP_COS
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


def classify(spectrum: np.ndarray, norm2: np.ndarray, cap_share: np.ndarray):
    """Degree, fraction explained and location label of each field."""
    degree = np.argmax(spectrum, axis=1)
    fraction = spectrum[np.arange(len(degree)), degree] / np.maximum(norm2, 1e-300)
    where = np.where(cap_share > 0.6, "polar cap",
                     np.where(cap_share < 0.1, "equatorial band", "spread"))
    return degree, fraction, where
