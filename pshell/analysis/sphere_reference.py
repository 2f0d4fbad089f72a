"""Exact linear buckling pressures of a complete isotropic sphere in pshell's model.

The continuum problem that ``pshell buckle`` discretises, solved exactly per
spherical-harmonic degree ``l`` (derivation: ``docs/deep_shell.md``).  The
model is Koiter's first-approximation shell with pshell's strain measures
(``pshell/shell/kernels.py``):

* membrane strain ``e_ab = (a_a . a_b - A_ab) / 2`` (Green-Lagrange, covariant);
* bending strain ``kappa_ab = B_ab - b_ab`` with ``b_ab = a_ab . n`` (change
  of the covariant second fundamental form, ``n`` the current unit normal);
* isotropic plane-stress energy ``U = 1/2 int (C |e|^2 + D |kappa|^2) dA``,
  ``|e|^2 = nu (tr e)^2 + (1 - nu) e:e`` in the reference metric,
  ``C = E h / (1 - nu^2)``, ``D = E h^3 / (12 (1 - nu^2))``;
* external follower pressure as the potential ``p V``, ``V`` the enclosed volume.

Linear buckling as in :func:`pshell.problems.buckling.linear_buckling`: the
linear prebuckling state is a uniform radial scaling ``x = (1 + alpha) X`` with
``alpha = -q / (2 (1 + nu) (1 + beta))``; the tangent along it is
``K + q G + O(q^2)``.  With the displacement ``u = R (grad psi + w N)``,
``psi = a Y_lm``, ``w = b Y_lm`` (``grad`` on the unit sphere, ``Y_lm``
orthonormal on the unit sphere), ``lambda = l (l + 1)``,
``beta = D / (C R^2) = (h/R)^2 / 12`` and the dimensionless pressure
``q = p R / C``, the second variation is ``C R^2 x^T (K_l + q G_l) x`` for
``x = (a, b)``::

    Km = [[lambda^2 - (1 - nu) lambda, -(1 + nu) lambda], [., 2 (1 + nu)]]
    Kb = T^T Km T,  T = [[2, -1], [0, 1]]          (kappa depends on 2 psi - w)
    K_l = Km + beta Kb
    GN = (1 + nu) [[lambda^2, -2 lambda], [-2 lambda, lambda + 2]]
    MB = [[lambda - 1, -lambda / 2], [-lambda / 2, 1]]
    GV = [[lambda, -lambda], [-lambda, 2]]
    G_l = GV - (2 Km + GN + 2 beta (1 + nu) lambda MB) / (2 (1 + nu) (1 + beta))

``GN`` is the geometric stiffness of the membrane prestress, ``2 Km`` the
change of the material stiffness with the prebuckling stretch (the
``(1 + alpha)^2`` of the Green strain's first variation), ``MB`` the geometric
stiffness of the prebuckling bending moment (``kappa = B - b`` is not zero
under a uniform stretch) and ``GV`` the load stiffness of the follower
pressure (second variation of the volume).  Bifurcation: ``K_l x = q (-G_l) x``.

Toroidal (in-plane, ``u = R N x grad chi``) modes decouple and are scalar;
their pressures are of order ``E h / R``, far above the spheroidal ones.

For ``R/h -> infinity`` the minimum over real ``lambda`` is
``p / p_ci = 1 + c1 h/R + O((h/R)^2)`` with
``c1 = -(3 + nu + nu^2) / sqrt(12 (1 - nu^2))`` (``-1.0259`` for ``nu = 0.3``),
``p_ci = 2 E (h/R)^2 / sqrt(3 (1 - nu^2))`` (Zoelly); see
:func:`first_order_coefficient`.

Only numpy is used.
"""

from __future__ import annotations

import math

import numpy as np

TRANSLATION = np.array([1.0, 1.0]) / math.sqrt(2.0)
"""The ``l = 1`` rigid translation in ``(a, b)``: a null vector of ``K_1`` and ``G_1``."""


def _beta(slenderness: float) -> float:
    if not slenderness > 0.0:
        raise ValueError(f"slenderness R/h must be positive, got {slenderness!r}")
    return 1.0 / (12.0 * slenderness * slenderness)


def _check_nu(nu: float) -> None:
    if not -1.0 < nu < 1.0:
        raise ValueError(f"Poisson ratio must lie in (-1, 1), got {nu!r}")


def _spheroidal(lam: float, beta: float, nu: float, prebuckling_strain: bool,
                load_stiffness: bool, bending_prestress: bool):
    """``(K, G)`` of the spheroidal pencil for a real ``lam = l (l + 1)``."""
    km = np.array([[lam * lam - (1.0 - nu) * lam, -(1.0 + nu) * lam],
                   [-(1.0 + nu) * lam, 2.0 * (1.0 + nu)]])
    t = np.array([[2.0, -1.0], [0.0, 1.0]])
    kb = t.T @ km @ t
    gn = (1.0 + nu) * np.array([[lam * lam, -2.0 * lam], [-2.0 * lam, lam + 2.0]])
    mb = np.array([[lam - 1.0, -0.5 * lam], [-0.5 * lam, 1.0]])
    gv = np.array([[lam, -lam], [-lam, 2.0]])
    k = km + beta * kb
    prestress = gn.copy()
    if prebuckling_strain:
        prestress += 2.0 * km
    if bending_prestress:
        prestress += 2.0 * beta * (1.0 + nu) * lam * mb
    g = -prestress / (2.0 * (1.0 + nu) * (1.0 + beta))
    if load_stiffness:
        g += gv
    return k, g


def pencil(l: int, slenderness: float, nu: float = 0.3, *, family: str = "spheroidal",
           prebuckling_strain: bool = True, load_stiffness: bool = True,
           bending_prestress: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Dimensionless stiffness and load matrices of degree ``l``.

    Parameters
    ----------
    l : int
        Spherical-harmonic degree, ``l >= 0``.
    slenderness : float
        ``R/h``.
    nu : float
        Poisson ratio.
    family : {"spheroidal", "toroidal"}
        Spheroidal: unknowns ``(a, b)`` of ``u = R (a grad Y + b Y N)``, 2 x 2
        matrices.  Toroidal: unknown ``c`` of ``u = R c N x grad Y``, 1 x 1.
    prebuckling_strain, load_stiffness, bending_prestress : bool
        Keep the term ``2 Km`` (material stiffness changed by the prebuckling
        stretch), ``GV`` (follower-pressure load stiffness), ``MB`` (prebuckling
        bending moment).  All three are in pshell's model; switching one off
        shows its share of the result.

    Returns
    -------
    K, G : ndarray
        The second variation of ``U + p V`` along the linear prebuckling path
        is ``C R^2 x^T (K + q G) x + O(q^2)``, ``q = p R / C``,
        ``C = E h / (1 - nu^2)`` (``Y`` orthonormal on the unit sphere).
    """
    _check_nu(nu)
    beta = _beta(slenderness)
    lam = float(l) * (float(l) + 1.0)
    if family == "spheroidal":
        return _spheroidal(lam, beta, nu, prebuckling_strain, load_stiffness,
                           bending_prestress)
    if family != "toroidal":
        raise ValueError(f"family must be 'spheroidal' or 'toroidal', got {family!r}")
    km = 0.5 * (1.0 - nu) * lam * (lam - 2.0)
    k = km + beta * 2.0 * (1.0 - nu) * lam * (lam - 2.0)
    prestress = (1.0 + nu) * lam * lam
    if prebuckling_strain:
        prestress += 2.0 * km
    if bending_prestress:
        prestress += 2.0 * beta * (1.0 + nu) * lam * (lam - 1.0)
    g = -prestress / (2.0 * (1.0 + nu) * (1.0 + beta)) + (lam if load_stiffness else 0.0)
    return np.array([[k]]), np.array([[g]])


def _lowest_positive(k: np.ndarray, g: np.ndarray) -> float:
    """Smallest positive ``q`` with ``K x = q (-G) x`` (``K`` positive definite)."""
    c = np.linalg.cholesky(k)
    ci = np.linalg.inv(c)
    mu = np.linalg.eigvalsh(ci @ (-g) @ ci.T)  # mu = 1 / q
    mu = mu[mu > 1e-14 * max(1.0, float(np.abs(mu).max()))]
    return math.inf if not len(mu) else 1.0 / float(mu.max())


def _reduced(l: int, k: np.ndarray, g: np.ndarray, family: str):
    """Remove what is not a deformation: ``l = 0`` has no tangential part, the
    ``l = 1`` spheroidal translation ``a = b`` lies in the null space of both
    matrices (the quotient is the pure tangential direction ``(1, 0)``), the
    ``l = 1`` toroidal mode is a rigid rotation.  ``None`` if nothing is left."""
    if family == "toroidal":
        return None if l <= 1 else (k, g)
    if l == 0:
        return k[1:, 1:], g[1:, 1:]
    if l == 1:
        return k[:1, :1], g[:1, :1]
    return k, g


def buckling_pressure(l: int, slenderness: float, nu: float = 0.3, E: float = 1.0,
                      R: float = 1.0, *, family: str = "spheroidal", **terms) -> float:
    """Lowest positive linear buckling pressure of degree ``l``.

    Parameters
    ----------
    l : int
        Spherical-harmonic degree (every ``m``: the ``2 l + 1`` modes share it).
    slenderness : float
        ``R/h``.
    nu, E : float
        Poisson ratio and Young's modulus.
    R : float
        Radius; the pressure does not depend on it at fixed ``R/h``.
    family : {"spheroidal", "toroidal"}
        See :func:`pencil`.
    **terms
        ``prebuckling_strain``, ``load_stiffness``, ``bending_prestress``, see
        :func:`pencil`.

    Returns
    -------
    float
        ``p = q C / R`` in the units of ``E`` (``C = E h / (1 - nu^2)``,
        ``h = R / slenderness``), where ``q`` is the smallest positive
        eigenvalue of ``K_l x = q (-G_l) x``; ``inf`` when there is none (the
        ``l = 1`` toroidal rigid rotation, or a degree that does not buckle
        under external pressure).  ``l = 0`` is the uniform mode
        ``q = 2 (1 + nu) (1 + beta)^2 / (1 - 2 beta)`` and ``l = 1`` the
        tangential mode left after removing the rigid translation
        ``q = (1 + nu) (1 + 4 beta) (1 + beta)``; both are of order ``E h / R``.
    """
    l = int(l)
    if l < 0:
        raise ValueError(f"degree must be >= 0, got {l}")
    if family == "toroidal" and l == 0:
        return math.inf
    k, g = pencil(l, slenderness, nu, family=family, **terms)
    red = _reduced(l, k, g, family)
    if red is None:
        return math.inf
    q = _lowest_positive(*red)
    c = E / (slenderness * (1.0 - nu * nu))  # C / R = E (h/R) / (1 - nu^2)
    return q * c


def zoelly(slenderness: float, nu: float = 0.3, E: float = 1.0) -> float:
    """Shallow-shell classical pressure ``p_ci = 2 E (h/R)^2 / sqrt(3 (1 - nu^2))``."""
    return 2.0 * E / (slenderness * slenderness * math.sqrt(3.0 * (1.0 - nu * nu)))


def zoelly_degree(slenderness: float, nu: float = 0.3) -> float:
    """Real degree of the Zoelly minimum, ``l (l + 1) = sqrt(12 (1 - nu^2)) R/h``."""
    lc = math.sqrt(12.0 * (1.0 - nu * nu)) * slenderness
    return 0.5 * (-1.0 + math.sqrt(1.0 + 4.0 * lc))


def critical(slenderness: float, nu: float = 0.3, E: float = 1.0, **terms) -> tuple[int, float]:
    """Critical degree and pressure: the minimum of :func:`buckling_pressure` over ``l``.

    Returns
    -------
    (l, p) : (int, float)
        The degree with the lowest spheroidal pressure and that pressure (units
        of ``E``).  The search covers ``2 <= l <= 3 l_c + 10`` with ``l_c`` from
        :func:`zoelly_degree`; ``l = 0, 1`` are of order ``E h / R`` and never
        critical for ``R/h > 1``.
    """
    top = int(3 * zoelly_degree(slenderness, nu)) + 10
    best = (0, math.inf)
    for l in range(2, top + 1):
        p = buckling_pressure(l, slenderness, nu, E, **terms)
        if p < best[1]:
            best = (l, p)
    return best


def envelope(slenderness: float, nu: float = 0.3, E: float = 1.0, **terms) -> tuple[float, float]:
    """Minimum over a *real* ``lambda = l (l + 1)`` (the smooth envelope).

    Returns ``(lambda_min, p_min)``.  The integer degrees lie above it by at
    most about ``h / (2 R sqrt(12 (1 - nu^2)))`` times ``p_ci``.
    """
    _check_nu(nu)
    beta = _beta(slenderness)
    c = E / (slenderness * (1.0 - nu * nu))

    def p_of(lam):
        return _lowest_positive(*_spheroidal(lam, beta, nu, terms.get("prebuckling_strain", True),
                                             terms.get("load_stiffness", True),
                                             terms.get("bending_prestress", True))) * c

    # golden-section search on log(lambda) around the Zoelly value
    lc = math.sqrt(12.0 * (1.0 - nu * nu)) * slenderness
    lo, hi = math.log(max(lc / 3.0, 6.0)), math.log(3.0 * lc + 12.0)
    r = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - r * (hi - lo), lo + r * (hi - lo)
    f1, f2 = p_of(math.exp(x1)), p_of(math.exp(x2))
    for _ in range(200):
        if hi - lo < 1e-13:
            break
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - r * (hi - lo)
            f1 = p_of(math.exp(x1))
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + r * (hi - lo)
            f2 = p_of(math.exp(x2))
    x = 0.5 * (lo + hi)
    return math.exp(x), p_of(math.exp(x))


def first_order_coefficient(nu: float = 0.3) -> dict[str, float]:
    """``c1`` in ``min_lambda p / p_ci = 1 + c1 h/R + O((h/R)^2)``, split by origin.

    ``c1 = -(3 + nu + nu^2) / sqrt(12 (1 - nu^2))``, the sum of
    ``kinematics = -(1 - nu + nu^2) / s`` (the deep-shell terms of ``Km``,
    ``Kb`` and ``GN``), ``prebuckling_strain = -2 (1 - nu) / s`` (the ``2 Km``
    term) and ``load_stiffness = -4 nu / s`` (``GV``), ``s = sqrt(12 (1 - nu^2))``;
    the prebuckling bending moment enters only at ``O((h/R)^2)``.
    """
    s = math.sqrt(12.0 * (1.0 - nu * nu))
    parts = {"kinematics": -(1.0 - nu + nu * nu) / s,
             "prebuckling_strain": -2.0 * (1.0 - nu) / s,
             "load_stiffness": -4.0 * nu / s}
    parts["total"] = sum(parts.values())
    return parts


def spectrum(slenderness: float, degrees, nu: float = 0.3, **terms) -> np.ndarray:
    """``p_l / p_ci`` for each degree (spheroidal, lowest positive)."""
    pci = zoelly(slenderness, nu)
    return np.array([buckling_pressure(int(d), slenderness, nu, **terms) / pci
                     for d in degrees])
