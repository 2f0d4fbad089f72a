"""Energy along a collapse path: power-law fits, the first energy peak and
Pogorelov's energy scale.

A shell pressed in by removing volume ``ΔV`` stores an elastic energy ``U``
(membrane + bending, plus the work of contact where the shell touches
itself).  Two regimes are read off the curve ``U(x)``, ``x = ΔV / V0``:

* before the first jump a uniformly contracting sphere is a linear spring in
  the volume, so ``U ∝ x^2`` (:func:`quadratic_rise`);
* in the post-buckled regime of a Pogorelov dimple,
  ``U ∝ E h^{5/2} R^{1/2} x^{3/4}`` (:func:`pogorelov_scale`), so the
  exponent of a fit ``U ≈ a x^β`` (:func:`fit_power_law`) over a window of
  ``x`` tests the dimple scaling.

The fits are ordinary least squares in log–log coordinates; ``x`` and ``U``
are dimensionless (or in any consistent units: ``β`` does not depend on them,
the prefactor carries the units of ``U``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class PowerLawFit:
    """Least-squares power law ``U ≈ prefactor * x**beta``.

    Attributes
    ----------
    beta : float
        Exponent ``β`` (slope of ``log U`` against ``log x``).
    beta_stderr : float
        Standard error of ``β`` from the regression residuals,
        ``sqrt(s² / Σ (log x_i − mean log x)²)`` with ``s² = RSS / (n − 2)``.
    prefactor : float
        ``a = exp(intercept)``, in the units of ``U``.
    x_min, x_max : float
        Smallest and largest ``x`` that entered the fit.
    n_points : int
        Number of points that entered the fit (``>= 3``).
    r2 : float
        Coefficient of determination of the fit in log–log coordinates,
        ``1 − RSS / Σ (log U_i − mean log U)²`` (1 when the ``log U`` are all
        equal and fitted exactly).
    """

    beta: float
    beta_stderr: float
    prefactor: float
    x_min: float
    x_max: float
    n_points: int
    r2: float


@dataclass(frozen=True)
class EnergyPeak:
    """The first local maximum of the energy along the path.

    Attributes
    ----------
    x : float
        Abscissa of the peak (e.g. ``ΔV / V0``).
    U : float
        Energy at the peak.
    index : int
        Index of the peak in the path (``len − 1`` when none was found).
    found : bool
        False when the energy has no interior local maximum; then the peak
        stands for the last point of the path.
    """

    x: float
    U: float
    index: int
    found: bool


def _as_pair(x: ArrayLike, U: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``x`` and ``U`` as 1-d float arrays of the same length."""
    xa = np.asarray(x, dtype=np.float64).reshape(-1)
    Ua = np.asarray(U, dtype=np.float64).reshape(-1)
    if xa.shape != Ua.shape:
        raise ValueError(f"x and U must have the same length, got {xa.size} and {Ua.size}")
    return xa, Ua


def _fit_log_log(x: np.ndarray, U: np.ndarray, keep: np.ndarray, where: str) -> PowerLawFit:
    """Fit ``log U = log a + β log x`` over the points ``keep`` (``x, U > 0``)."""
    keep = keep & np.isfinite(x) & np.isfinite(U) & (x > 0) & (U > 0)
    n = int(np.count_nonzero(keep))
    if n < 3:
        raise ValueError(f"the power-law fit needs at least 3 points in {where}, got {n}")
    lx, lU = np.log(x[keep]), np.log(U[keep])
    dx = lx - lx.mean()
    sxx = float(dx @ dx)
    if sxx == 0.0:
        raise ValueError(f"the power-law fit needs at least 2 distinct x in {where}")
    beta = float(dx @ (lU - lU.mean())) / sxx
    intercept = float(lU.mean() - beta * lx.mean())
    resid = lU - (intercept + beta * lx)
    rss = float(resid @ resid)
    dU = lU - lU.mean()
    tss = float(dU @ dU)
    s2 = rss / (n - 2)
    r2 = 1.0 - rss / tss if tss > 0.0 else 1.0
    return PowerLawFit(beta=beta, beta_stderr=math.sqrt(s2 / sxx),
                       prefactor=math.exp(intercept), x_min=float(x[keep].min()),
                       x_max=float(x[keep].max()), n_points=n, r2=r2)


def fit_power_law(x: ArrayLike, U: ArrayLike,
                  window: tuple[float, float] = (0.1, 0.6)) -> PowerLawFit:
    """Fit ``U ≈ a x^β`` by least squares in log–log coordinates.

    Minimises ``Σ_i (log U_i − log a − β log x_i)²`` over the points with
    ``window[0] <= x_i <= window[1]`` and ``U_i > 0`` (and ``x_i > 0``, where
    the logarithm exists; non-finite points are ignored).  With
    ``n`` points, residual sum of squares ``RSS`` and
    ``s² = RSS / (n − 2)``, the standard error of the exponent is
    ``sqrt(s² / Σ_i (log x_i − mean log x)²)``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Abscissae, e.g. the removed volume ``ΔV / V0`` (dimensionless); need
        not be sorted.
    U : array_like, shape (n,)
        Energies (any units; the prefactor carries them).
    window : (float, float)
        Closed interval of ``x`` that enters the fit.

    Returns
    -------
    PowerLawFit

    Raises
    ------
    ValueError
        Fewer than 3 usable points in the window, or all of them at one ``x``.
    """
    xa, Ua = _as_pair(x, U)
    lo, hi = float(window[0]), float(window[1])
    keep = (xa >= lo) & (xa <= hi)
    return _fit_log_log(xa, Ua, keep, f"[{lo:g}, {hi:g}]")


def energy_peak(x: ArrayLike, U: ArrayLike) -> EnergyPeak:
    """The first local maximum of ``U`` along the path.

    The first index ``i`` (``0 < i < n − 1``, in path order, not sorted by
    ``x``) with ``U[i] >= U[i − 1]`` and ``U[i] > U[i + 1]``: the energy just
    before the first jump (snap-through) of a volume-controlled path.  When
    there is none (e.g. a monotone curve), the last point is returned with
    ``found = False``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Abscissae along the path (e.g. ``ΔV / V0``).
    U : array_like, shape (n,)
        Energy along the path.

    Returns
    -------
    EnergyPeak

    Raises
    ------
    ValueError
        Empty input or ``x`` and ``U`` of different lengths.
    """
    xa, Ua = _as_pair(x, U)
    n = Ua.size
    if n == 0:
        raise ValueError("energy_peak needs at least one point, got 0")
    if n >= 3:
        mid = Ua[1:-1]
        hits = np.flatnonzero((mid >= Ua[:-2]) & (mid > Ua[2:]))
        if hits.size:
            i = int(hits[0]) + 1
            return EnergyPeak(x=float(xa[i]), U=float(Ua[i]), index=i, found=True)
    return EnergyPeak(x=float(xa[-1]), U=float(Ua[-1]), index=n - 1, found=False)


def quadratic_rise(x: ArrayLike, U: ArrayLike, x_end: float) -> PowerLawFit:
    """The power law fitted over the rise before the first jump.

    The fit of :func:`fit_power_law` over ``0 < x <= x_end`` (and ``U > 0``).
    For a sphere contracting uniformly, ``U = K (ΔV)² / (2 V0)`` with ``K``
    the bulk stiffness of the shell, so the exponent is 2; use ``x_end`` =
    the ``x`` of :func:`energy_peak` (or the first jump).

    Parameters
    ----------
    x : array_like, shape (n,)
        Abscissae, e.g. ``ΔV / V0``.
    U : array_like, shape (n,)
        Energies.
    x_end : float
        Upper end of the fitted range (inclusive).

    Returns
    -------
    PowerLawFit

    Raises
    ------
    ValueError
        Fewer than 3 usable points in ``(0, x_end]``.
    """
    xa, Ua = _as_pair(x, U)
    keep = (xa > 0) & (xa <= float(x_end))
    return _fit_log_log(xa, Ua, keep, f"(0, {float(x_end):g}]")


def pogorelov_scale(E: float, h: float, R: float) -> float:
    """Pogorelov's energy scale ``E h^{5/2} R^{1/2}``.

    A shell of Young's modulus ``E``, thickness ``h`` and radius ``R`` with an
    inverted (Pogorelov) dimple stores ``U ∝ E h^{5/2} R^{1/2} (ΔV / V0)^{3/4}``;
    dividing ``U`` by this scale gives a dimensionless energy whose curves
    for different ``R / h`` collapse onto one.

    Parameters
    ----------
    E : float
        Young's modulus (e.g. Pa), ``> 0``.
    h : float
        Thickness (e.g. m), ``> 0``.
    R : float
        Radius (same length unit as ``h``), ``> 0``.

    Returns
    -------
    float
        ``E h^{5/2} R^{1/2}``, in units of ``E`` × length³ (J with SI input).

    Raises
    ------
    ValueError
        A non-positive or non-finite argument.
    """
    for name, val in (("E", E), ("h", h), ("R", R)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"pogorelov_scale: {name} must be positive and finite, got {val!r}")
    return float(E) * float(h) ** 2.5 * math.sqrt(float(R))
