"""Orthotropic plane-stress material of the study (Munglani et al.).

Meridional modulus ``E_m``, zonal modulus ``E_z``, degree of orthotropy
``lam = E_z / E_m``.  Poisson ratios ``nu_zm = nu sqrt(lam)`` and
``nu_mz = nu / sqrt(lam)`` satisfy reciprocity ``nu_zm / E_z = nu_mz / E_m``;
the Huber shear modulus is ``G = sqrt(E_z E_m) / (2 (1 + sqrt(nu_zm nu_mz)))``
where ``sqrt(nu_zm nu_mz) = nu`` (with its sign, so that ``lam = 1`` gives the
isotropic ``E / (2 (1 + nu))``).

In the local orthonormal frame (e_m, e_z) and Voigt notation
``[eps_mm, eps_zz, 2 eps_mz]`` the plane-stress stiffness is::

    Q = [[E_m / d, nu_zm E_m / d, 0], [nu_zm E_m / d, E_z / d, 0], [0, 0, G]]

with ``d = 1 - nu_zm nu_mz``.  Units: moduli in units of ``E``.

Isotropic polar caps (an option; the study has none).  The frame (e_m, e_z)
is singular at the poles, where all the stiff meridians of ``lam < 1`` meet:
for a polar-orthotropic plate whose softer modulus runs along the circles the
stresses at the centre grow without bound (Lekhnitskii), and the collapse of
``lam = 0.1`` concentrates its strain at a pole tip as far as the mesh allows
(docs/sweeps.md, "Principal stretches").  A cap of half-angle ``theta_c``
replaces the material around each pole by the isotropic one of the same
geometric-mean modulus ``E_g = sqrt(E_m E_z)`` and Poisson ratio
``nu_eff = sqrt(nu_zm nu_mz)`` (:attr:`Material.Q_isotropic`): it has the
same ``d``, the same off-diagonal ``nu_zm E_m / d = nu_eff E_g / d`` and the
same Huber shear modulus, so only the two diagonal moduli change.  With
``theta`` the angle to the nearer pole the stiffness is
``Q(theta) = w Q + (1 - w) Q_isotropic`` with the smooth step
``w = 3 t^2 - 2 t^3``, ``t = clip(theta / theta_c - 1, 0, 1)``: isotropic up
to ``theta_c``, orthotropic beyond ``2 theta_c`` (:func:`cap_weight`).  A
convex combination of positive definite matrices, it stays positive definite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pshell.errors import InputError

POISSON_RULES = ("pressure", "volume")
FIXED_MODULI = ("meridional", "zonal", "geometric-mean")


def _positive_finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise InputError(f"{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class Material:
    """Orthotropic shell material; validates itself on construction.

    Parameters
    ----------
    lam
        Degree of orthotropy ``E_z / E_m`` (> 0).
    E
        Reference Young's modulus (> 0).
    nu
        Base Poisson ratio; with ``poisson_rule == "volume"`` it is rescaled so
        that ``max(nu_zm, nu_mz) = nu`` (the study's volume-control rule), with
        ``"pressure"`` it is used as is (``nu_zm = nu sqrt(lam)``).
    poisson_rule
        ``"pressure"`` or ``"volume"``.
    fixed_modulus
        Which modulus equals ``E`` as ``lam`` varies: ``"meridional"``
        (``E_m = E``, ``E_z = lam E``; the default), ``"zonal"``
        (``E_z = E``) or ``"geometric-mean"`` (``sqrt(E_m E_z) = E``).
    """

    lam: float = 1.0
    E: float = 1.0
    nu: float = 0.3
    poisson_rule: str = "pressure"
    fixed_modulus: str = "meridional"
    _derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _positive_finite("lam (degree of orthotropy E_z/E_m)", self.lam)
        _positive_finite("Young's modulus E", self.E)
        if self.poisson_rule not in POISSON_RULES:
            raise InputError(f"poisson_rule must be one of {POISSON_RULES}, "
                             f"got {self.poisson_rule!r}")
        if self.fixed_modulus not in FIXED_MODULI:
            raise InputError(f"fixed_modulus must be one of {FIXED_MODULI}, "
                             f"got {self.fixed_modulus!r}")
        if not isinstance(self.nu, (int, float)) or not math.isfinite(self.nu):
            raise InputError(f"Poisson ratio nu must be a finite number, got {self.nu!r}")
        if not -1.0 < self.nu_eff < 1.0:
            bound = 1.0 if self.poisson_rule == "pressure" else math.sqrt(
                max(self.lam, 1.0 / self.lam))
            raise InputError(f"Poisson ratio nu = {self.nu:g} gives a stiffness that is not "
                             f"positive definite: with the {self.poisson_rule!r} rule and "
                             f"lam = {self.lam:g} need {-bound:g} < nu < {bound:g}")
        Q = self.Q
        if np.linalg.eigvalsh(Q).min() <= 0:
            raise InputError("plane-stress stiffness Q is not positive definite "
                             f"(eigenvalues {np.linalg.eigvalsh(Q)})")

    @property
    def nu_eff(self) -> float:
        """The ``nu`` actually used: ``nu_zm = nu_eff sqrt(lam)``."""
        if self.poisson_rule == "volume":
            return self.nu / math.sqrt(max(self.lam, 1.0 / self.lam))
        return float(self.nu)

    @property
    def E_m(self) -> float:
        """Meridional Young's modulus."""
        if self.fixed_modulus == "meridional":
            return float(self.E)
        if self.fixed_modulus == "zonal":
            return self.E / self.lam
        return self.E / math.sqrt(self.lam)

    @property
    def E_z(self) -> float:
        """Zonal Young's modulus ``lam E_m``."""
        return self.lam * self.E_m

    @property
    def nu_zm(self) -> float:
        return self.nu_eff * math.sqrt(self.lam)

    @property
    def nu_mz(self) -> float:
        return self.nu_eff / math.sqrt(self.lam)

    @property
    def G(self) -> float:
        """Huber shear modulus ``sqrt(E_z E_m) / (2 (1 + nu))``."""
        return math.sqrt(self.E_z * self.E_m) / (2.0 * (1.0 + self.nu_eff))

    @property
    def Q(self) -> np.ndarray:
        """Plane-stress stiffness (3, 3) in the (e_m, e_z) frame, Voigt order."""
        d = 1.0 - self.nu_zm * self.nu_mz
        q12 = self.nu_zm * self.E_m / d
        return np.array([[self.E_m / d, q12, 0.0], [q12, self.E_z / d, 0.0],
                         [0.0, 0.0, self.G]])

    @property
    def Q_isotropic(self) -> np.ndarray:
        """Isotropic stiffness (3, 3) of modulus ``sqrt(E_m E_z)`` and Poisson ratio
        ``nu_eff``: the material of an isotropic polar cap (module docstring)."""
        d = 1.0 - self.nu_zm * self.nu_mz
        e_g = math.sqrt(self.E_m * self.E_z)
        return np.array([[e_g / d, self.nu_eff * e_g / d, 0.0],
                         [self.nu_eff * e_g / d, e_g / d, 0.0], [0.0, 0.0, self.G]])

    def stiffness_field(self, points: np.ndarray, axis: np.ndarray,
                        polar_cap: float) -> np.ndarray:
        """Plane-stress stiffness at reference ``points`` (..., 3): (3, 3) without
        caps (``polar_cap == 0``), else (..., 3, 3) blended towards
        :attr:`Q_isotropic` near the poles of ``axis`` (``polar_cap`` in degrees).

        The angle to the nearer pole is that of the position vector from the
        origin (the mesh's centre) to the axis: on a sphere the arc from the pole,
        on a spheroid the geocentric angle."""
        if polar_cap == 0.0:
            return self.Q
        x = np.asarray(points, dtype=float)
        e = np.asarray(axis, dtype=float)
        cos = np.abs(x @ (e / np.linalg.norm(e))) / np.linalg.norm(x, axis=-1)
        theta = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
        w = cap_weight(theta, polar_cap)[..., None, None]
        return w * self.Q + (1.0 - w) * self.Q_isotropic

    def p_classical(self, slenderness: float) -> float:
        """Isotropic classical pressure ``p_ci = 2 E h^2 / (R^2 sqrt(3 (1 - nu^2)))``.

        Uses ``E`` and the base ``nu``, with ``R = 1`` and ``h = 1/slenderness``.
        """
        return 2.0 * self.E / (slenderness**2 * math.sqrt(3.0 * (1.0 - self.nu**2)))

    def p_stiff(self, slenderness: float) -> float:
        """``p_c,stiff = 4 max(E_m, E_z) / sqrt(12 (1 - min(nu_zm, nu_mz)^2)) (h/R)^2``."""
        nmin = min(self.nu_zm, self.nu_mz)
        return 4.0 * max(self.E_m, self.E_z) / (math.sqrt(12.0 * (1.0 - nmin**2))
                                                  * slenderness**2)

    def p_local(self, slenderness: float) -> float:
        """Local shallow-shell estimate.

        ``p = 2 sqrt(E_m E_z) h^2 / (R^2 sqrt(3 (1 - nu_zm nu_mz)))``.
        """
        return 2.0 * math.sqrt(self.E_m * self.E_z) / (
            slenderness**2 * math.sqrt(3.0 * (1.0 - self.nu_zm * self.nu_mz)))


def cap_weight(theta: np.ndarray, polar_cap: float) -> np.ndarray:
    """Weight of the orthotropic stiffness at angle ``theta`` (degrees) from the
    nearer pole: 0 up to ``polar_cap``, 1 from ``2 polar_cap`` on, the C1 step
    ``3 t^2 - 2 t^3`` between (``t = theta / polar_cap - 1``)."""
    t = np.clip(np.asarray(theta, dtype=float) / polar_cap - 1.0, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def validate_slenderness(slenderness: float) -> float:
    """Check ``R/h``: thickness ``h = R / slenderness`` must satisfy ``0 < h < R``."""
    if not isinstance(slenderness, (int, float)) or not math.isfinite(slenderness):
        raise InputError(f"slenderness R/h must be a finite number, got {slenderness!r}")
    if slenderness <= 0:
        raise InputError(f"slenderness R/h = {slenderness:g} gives thickness h <= 0: "
                         "need R/h > 1")
    if slenderness <= 1:
        raise InputError(f"slenderness R/h = {slenderness:g} gives thickness h >= R: "
                         "need R/h > 1")
    return float(slenderness)
