"""Model options (frozen, self-validating dataclasses) and PETSc defaults.

All defaults live here.  PETSc solver defaults are written into the options
database only where the user did not give a value, so ``-pshell_ksp_type``,
``-pshell_snes_rtol`` and friends on the command line take precedence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pshell.errors import InputError
from pshell.shell.material import Material, validate_slenderness

#: eigensolvers of linear buckling (``pshell buckle --eigensolver``; the first is the default)
EIGENSOLVERS = ("block", "krylovschur")

#: Newton solver of static equilibria: MUMPS LDL^T (symmetric indefinite).
PETSC_DEFAULTS: dict[str, dict[str, str]] = {
    "pshell_": {
        "snes_type": "newtonls",
        "snes_linesearch_type": "basic",
        "snes_rtol": "1e-10",
        "snes_atol": "1e-16",
        "snes_stol": "0",
        "snes_max_it": "40",
        "ksp_type": "preonly",
        "pc_type": "cholesky",
        "pc_factor_mat_solver_type": "mumps",
        "mat_mumps_icntl_13": "1",
        "mat_mumps_icntl_14": "50",
    },
}

#: largest half-angle of the isotropic polar caps (degrees): the orthotropic shell then
#: keeps the belt within 30 degrees of the equator
MAX_POLAR_CAP = 30.0
#: largest onset of the area barrier: at J0 near 1 it would act on the small strains of
#: buckling itself
MAX_AREA_BARRIER = 0.95
#: smallest onset: below it the barrier would act only on patches already crushed
MIN_AREA_BARRIER = 0.1
MESH_KINDS = ("icosphere", "sphere", "spheroid", "file")


def apply_petsc_defaults(prefix: str) -> None:
    """Put the defaults for ``prefix`` into PETSc's options unless already set."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    for key, value in PETSC_DEFAULTS[prefix].items():
        if not opts.hasName(prefix + key):
            opts.setValue(prefix + key, value)


def _is_number(v) -> bool:
    """A finite int or float, not a bool."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class ShellOptions:
    """Shell geometry and material.

    ``slenderness`` is R/h with R = 1 (the target's mean radius for
    spheroids); ``polar_axis`` is the axis of the orthotropy frame;
    ``polar_cap`` (degrees, in [0, 30]; 0: none, as in the study) the half-angle of
    the isotropic caps at its poles (:mod:`pshell.shell.material`);
    ``area_barrier`` the area ratio ``J0`` in [0.1, 0.95] below which the membrane
    energy gets the barrier ``c (ln(J0/J))^3``, ``c = min(E_m, E_z) h`` per unit
    reference area (0: none, the plain Saint Venant–Kirchhoff law of the study;
    :mod:`pshell.shell.kernels`).
    """

    slenderness: float = 50.0
    lam: float = 1.0
    E: float = 1.0
    nu: float = 0.3
    poisson_rule: str = "pressure"
    fixed_modulus: str = "meridional"
    polar_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    polar_cap: float = 0.0
    area_barrier: float = 0.0
    material: Material = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        validate_slenderness(self.slenderness)
        object.__setattr__(self, "material", Material(
            lam=self.lam, E=self.E, nu=self.nu, poisson_rule=self.poisson_rule,
            fixed_modulus=self.fixed_modulus))
        ax = np.asarray(self.polar_axis, dtype=float)
        if ax.shape != (3,) or not np.isfinite(ax).all() or np.linalg.norm(ax) == 0:
            raise InputError(f"polar_axis must be a non-zero 3-vector, got {self.polar_axis!r}")
        cap = self.polar_cap
        if not (_is_number(cap) and 0.0 <= cap <= MAX_POLAR_CAP):
            raise InputError(f"shell.polar_cap (half-angle of the isotropic polar caps, "
                             f"degrees) must be in [0, {MAX_POLAR_CAP:g}], got {cap!r}")
        object.__setattr__(self, "polar_cap", float(cap))
        j0 = self.area_barrier
        if not (_is_number(j0) and (j0 == 0.0 or MIN_AREA_BARRIER <= j0 <= MAX_AREA_BARRIER)):
            raise InputError(f"shell.area_barrier (area ratio below which the membrane law "
                             f"gets a barrier) must be 0 (none) or in [{MIN_AREA_BARRIER:g}, "
                             f"{MAX_AREA_BARRIER:g}], got {j0!r}")
        object.__setattr__(self, "area_barrier", float(j0))

    @property
    def thickness(self) -> float:
        return 1.0 / self.slenderness

    @property
    def axis(self) -> np.ndarray:
        ax = np.asarray(self.polar_axis, dtype=float)
        return ax / np.linalg.norm(ax)


@dataclass(frozen=True)
class MeshOptions:
    """Control mesh.

    ``kind``: ``icosphere`` (``level`` 0-7), ``sphere`` / ``spheroid`` meshed
    by gmsh with target ``size`` (spheroid semi-axes ``axes = (a, c)``,
    rescaled to equal-volume radius 1), or ``file`` (a gmsh ``.msh`` at
    ``path`` whose points are projected radially on the unit sphere).
    ``quadrature`` is the number of points per triangle (1, 3 or 6).
    """

    kind: str = "icosphere"
    level: int = 4
    size: float = 0.1
    axes: tuple[float, float] = (1.0, 1.0)
    path: str = ""
    quadrature: int = 3

    def __post_init__(self) -> None:
        if self.kind not in MESH_KINDS:
            raise InputError(f"mesh kind must be one of {MESH_KINDS}, got {self.kind!r}")
        if self.kind == "icosphere" and (not isinstance(self.level, int)
                                         or not 0 <= self.level <= 7):
            raise InputError(f"mesh level must be an integer in 0..7, got {self.level!r}")
        if self.kind in ("sphere", "spheroid") and (
                not math.isfinite(self.size) or not 0.02 <= self.size <= 0.5):
            raise InputError(f"mesh size must be in [0.02, 0.5] (R = 1), got {self.size!r}")
        if self.kind == "spheroid" and (len(self.axes) != 2 or min(self.axes) <= 0):
            raise InputError(f"spheroid axes must be two positive numbers, got {self.axes!r}")
        if self.kind == "file" and not self.path:
            raise InputError("mesh kind 'file' needs a path")
        if self.quadrature not in (1, 3, 6):
            raise InputError(f"quadrature must be 1, 3 or 6 points, got {self.quadrature!r}")


@dataclass(frozen=True)
class ImperfectionOptions:
    """Log-normal element moduli: ``log X_e ~ N(0, sigma^2)`` keyed by (seed, cell id)."""

    sigma: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not math.isfinite(self.sigma) or self.sigma < 0:
            raise InputError(f"imperfection sigma must be >= 0, got {self.sigma!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"imperfection seed must be a non-negative integer, "
                             f"got {self.seed!r}")

    def factors(self, cell_gid: np.ndarray, n_cells_global: int) -> np.ndarray:
        """Modulus factors ``X_e`` of the cells with original ids ``cell_gid``.

        The whole field is drawn from ``numpy.random.default_rng(seed)`` in
        original cell order, so any distribution over ranks sees the same
        values; ``sigma == 0`` gives exactly 1.
        """
        if self.sigma == 0.0:
            return np.ones(cell_gid.size)
        z = np.random.default_rng(self.seed).standard_normal(n_cells_global)
        return np.exp(self.sigma * z[cell_gid])


@dataclass(frozen=True)
class ContactOptions:
    """Self-contact penalty (:mod:`pshell.shell.contact`).

    ``stiffness``: dimensionless ``kappa`` in ``k = kappa p_ci / (2 pi delta^3)``
    (the sheets carry ``p_ci`` at a gap ``delta (1 - kappa^(-1/3))``);
    ``range_factor``: ``delta = max(h, range_factor * sample spacing)``;
    ``exclusion``: pairs closer than ``exclusion * delta`` in the reference
    configuration never interact; ``margin``: candidate pairs are kept within
    ``(1 + margin) delta``; ``enabled``: False switches contact off.
    """

    enabled: bool = True
    stiffness: float = 1000.0
    range_factor: float = 2.0
    exclusion: float = 4.0
    margin: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise InputError(f"contact enabled must be true or false, got {self.enabled!r}")
        for name, low, high in (("stiffness", 1.0, 1e9), ("range_factor", 0.5, 10.0),
                                ("exclusion", 1.5, 100.0), ("margin", 0.05, 5.0)):
            v = getattr(self, name)
            if not (_is_number(v) and low <= v <= high):
                raise InputError(f"contact {name} must be a number in [{low:g}, {high:g}], "
                                 f"got {v!r}")
