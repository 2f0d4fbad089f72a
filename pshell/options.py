"""Model options (frozen, self-validating dataclasses) and PETSc defaults.

All defaults live here.  PETSc solver defaults are written into the options
database only where the user did not give a value, so ``-pshell_ksp_type``,
``-pshell_snes_rtol`` and friends on the command line take precedence.
"""

from __future__ import annotations

import math
import os
import sys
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

MESH_KINDS = ("icosphere", "sphere", "spheroid", "file")


def apply_petsc_defaults(prefix: str) -> None:
    """Put the defaults for ``prefix`` into PETSc's options unless already set."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    for key, value in PETSC_DEFAULTS[prefix].items():
        if not opts.hasName(prefix + key):
            opts.setValue(prefix + key, value)


@dataclass(frozen=True)
class ShellOptions:
    """Shell geometry and material.

    ``slenderness`` is R/h with R = 1 (the target's mean radius for
    spheroids); ``polar_axis`` is the axis of the orthotropy frame.
    """

    slenderness: float = 50.0
    lam: float = 1.0
    E: float = 1.0
    nu: float = 0.3
    poisson_rule: str = "pressure"
    fixed_modulus: str = "meridional"
    polar_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    material: Material = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        validate_slenderness(self.slenderness)
        object.__setattr__(self, "material", Material(
            lam=self.lam, E=self.E, nu=self.nu, poisson_rule=self.poisson_rule,
            fixed_modulus=self.fixed_modulus))
        ax = np.asarray(self.polar_axis, dtype=float)
        if ax.shape != (3,) or not np.isfinite(ax).all() or np.linalg.norm(ax) == 0:
            raise InputError(f"polar_axis must be a non-zero 3-vector, got {self.polar_axis!r}")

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
            if (not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v)
                    or not low <= v <= high):
                raise InputError(f"contact {name} must be a number in [{low:g}, {high:g}], "
                                 f"got {v!r}")


# PETSc options given on the command line ---------------------------------------------

#: options prefixes of pshell's PETSc objects: an option under one of them that no
#: object of the job reads is an input error (:func:`check_petsc_options`)
PREFIXES = ("pshell_", "cont_", "stab_", "path_", "resolve_")

#: the PETSc objects of each job, by options prefix: what :func:`check_petsc_options`
#: sets up (and solves with) in miniature before the job starts
JOB_SOLVERS: dict[str, tuple[str, ...]] = {
    "solve": ("pshell_",),                          # Newton (pshell.problems.solve)
    "buckle": ("stab_st_", "stab_"),                # LDL^T of K0, eigensolvers
    "continuation": ("cont_", "cont_bordered_", "stab_"),  # arc length, eigenvalue monitor
    "collapse": ("path_", "path_nk_"),              # stable path (continuation.stable_path):
                                                    # factorisations, Newton-Krylov GMRES
}

#: options PETSc itself reads only when it finalizes (not "left" at the end of a command)
FINALIZE_OPTIONS = ("options_left", "malloc", "memory_view", "log_", "objects_dump",
                    "checkstack", "help", "version", "info")


def petsc_option_names(petsc_args: list[str]) -> list[tuple[str, str | None]]:
    """``(name, value)`` of the options in a PETSc argument list (names without the dash)."""
    out: list[tuple[str, str | None]] = []
    for tok in petsc_args:
        if tok.startswith("-") and len(tok) > 1 and not is_number(tok):
            out.append((tok.lstrip("-"), None))
        elif out and out[-1][1] is None:
            out[-1] = (out[-1][0], tok)
    return out


def is_number(tok: str) -> bool:
    """Whether a command-line token is a number (a value, not an option: ``-1e-3``)."""
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _petsc_library():
    """The PETSc shared library petsc4py runs on (ctypes), or None where it cannot be
    found (then options cannot be checked for use)."""
    import ctypes

    from petsc4py import PETSc  # noqa: F401 - loads the library

    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "/libpetsc" in ln})
    except OSError:
        return None
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
            lib.PetscOptionsUsed  # noqa: B018 - present in every PETSc >= 3.5
        except (OSError, AttributeError):
            continue
        return lib
    return None


def unused_options(names) -> list[str] | None:
    """The options among ``names`` (without dash) that no PETSc object has read so far
    (as ``-options_left`` reports them); None where this cannot be told."""
    import ctypes

    lib = _petsc_library()
    if lib is None:
        return None
    flag = ctypes.c_int(0)
    out = []
    for name in names:
        flag.value = 0
        if lib.PetscOptionsUsed(None, name.encode(), ctypes.byref(flag)) != 0:
            return None
        if not flag.value:
            out.append(name)
    return out


def petsc_message(err) -> str:
    """The last line of a PETSc error (``Unable to find requested KSP type nonsense``)."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    last = lines[-1] if lines else repr(err)
    if last.startswith("[") and "]" in last:
        last = last.split("]", 1)[1].strip()
    return last or f"PETSc error code {getattr(err, 'ierr', '?')}"


class _Quiet:
    """File descriptors 1 and 2 to /dev/null (monitors and views of the trial solves)."""

    def __enter__(self):
        import ctypes

        sys.stdout.flush()
        sys.stderr.flush()
        self._libc = ctypes.CDLL(None)
        self._saved = [os.dup(1), os.dup(2)]
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.close(null)
        return self

    def __exit__(self, *exc):
        self._libc.fflush(None)
        for fd, saved in zip((1, 2), self._saved, strict=True):
            os.dup2(saved, fd)
            os.close(saved)
        return False


def _tiny_matrix(comm):
    """A small symmetric positive definite diagonal matrix, 16 rows per rank."""
    from petsc4py import PETSc

    n = 16
    A = PETSc.Mat().createAIJ(((n, None), (n, None)), nnz=(1, 0), comm=comm)
    r0, r1 = A.getOwnershipRange()
    for i in range(r0, r1):
        A.setValue(i, i, 1.0 + i)
    A.assemble()
    A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
    A.setOption(PETSc.Mat.Option.SYMMETRY_ETERNAL, True)
    return A


class _TinyProblem:
    """``F(w) = A w - 1``, a problem for :func:`pshell.problems.solve.solve_static`."""

    def __init__(self, A):
        self.A = A

    def create_vec(self):
        return self.A.createVecs("right")

    def create_matrix(self):
        return self.A.duplicate(copy=True)

    def residual(self, w, mu, out):
        self.A.mult(w, out)
        out.shift(-1.0)

    def jacobian(self, w, mu, J):
        from petsc4py import PETSc

        self.A.copy(J, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)


def _try_solvers(prefix: str, A, B) -> None:
    """Set up and solve with the objects that read options under ``prefix``, as the
    jobs make them (raises PETSc.Error or ValueError on bad options)."""
    from petsc4py import PETSc

    from continuation.bordered import BORDERED_DEFAULTS
    from stability.block import BLOCK_DEFAULTS, _option
    from stability.eigen import eigenpairs, verified_nearest
    from stability.inertia import Factorization
    from stability.tracking import NearestTracker

    b = A.createVecs("left")
    b.set(1.0)
    x = b.duplicate()
    if prefix == "pshell_":
        from pshell.problems.solve import solve_static

        w, _res = solve_static(_TinyProblem(A), 0.0, prefix=prefix)
        w.destroy()
    elif prefix.endswith("bordered_"):
        opts = PETSc.Options()
        for key, value in BORDERED_DEFAULTS.items():
            if not opts.hasName(prefix + key):
                opts.setValue(prefix + key, value)
        ksp = PETSc.KSP().create(comm=A.getComm())
        ksp.setOptionsPrefix(prefix)
        ksp.setOperators(A)
        ksp.setFromOptions()
        ksp.solve(b, x)
        ksp.destroy()
    elif prefix == "stab_":
        NearestTracker(1, prefix=prefix)
        for key in BLOCK_DEFAULTS:
            _option(prefix, key)
        fac = Factorization(A, "stab_st_")
        try:
            for res in (verified_nearest(A, B, 1, 0, factorization=fac, prefix=prefix),
                        eigenpairs(A, B, nev=1, hermitian_b=False, n_constraints=0,
                                   factorization=fac, above_target=True, prefix=prefix)):
                for v in res.vectors:
                    v.destroy()
        finally:
            fac.destroy()
    elif prefix == "path_nk_":
        from continuation.stable_path import StablePathOptions, krylov_solver

        fac = Factorization(A, "path_")
        ksp = krylov_solver(A.getComm(), prefix, StablePathOptions().krylov_max_it, fac.solve)
        ksp.setOperators(A)
        ksp.solve(b, x)
        ksp.destroy()
        fac.destroy()
    else:
        fac = Factorization(A, prefix)
        fac.solve(b, x)
        fac.inertia()
        fac.destroy()
    b.destroy()
    x.destroy()


def check_petsc_options(job: str | None, petsc_args: list[str], command: str) -> None:
    """Reject bad PETSc options before the job runs (collective on PETSc.COMM_WORLD).

    The job's PETSc objects (:data:`JOB_SOLVERS`) are set up and solved with once on
    a tiny matrix, with the options given: an option PETSc rejects is an InputError
    carrying PETSc's message, and so is an option under one of pshell's
    :data:`PREFIXES` that none of those objects read (a misspelt or misplaced option,
    which PETSc would ignore silently).  ``job``: a key of :data:`JOB_SOLVERS`, or
    None for a command without PETSc solvers; ``command``: for the messages.
    """
    from petsc4py import PETSc

    given = petsc_option_names(petsc_args)
    ours = [(n, v) for n, v in given if n.startswith(PREFIXES)]
    if not ours:
        return
    prefixes = JOB_SOLVERS.get(job, ()) if job else ()
    if prefixes:
        A = _tiny_matrix(PETSc.COMM_WORLD)
        B = _tiny_matrix(PETSc.COMM_WORLD)
        quiet = not any(n == "help" for n, _ in given)
        try:
            for prefix in prefixes:
                try:
                    if quiet:
                        with _Quiet():
                            _try_solvers(prefix, A, B)
                    else:
                        _try_solvers(prefix, A, B)
                except (PETSc.Error, ValueError) as err:
                    blame = [f"-{n}" + (f" {v}" if v is not None else "") for n, v in ours
                             if n.startswith(prefix)] or [
                        f"-{n}" + (f" {v}" if v is not None else "") for n, v in ours]
                    msg = petsc_message(err) if isinstance(err, PETSc.Error) else str(err)
                    raise InputError(f"PETSc rejects {', '.join(blame)}: {msg}") from None
        finally:
            A.destroy()
            B.destroy()
    left = unused_options([n for n, _ in ours])
    if left:
        names = ", ".join("-" + n for n in left)
        plural = len(left) > 1
        if not prefixes:
            raise InputError(f"PETSc option{'s' if plural else ''} {names} "
                             f"{'are' if plural else 'is'} not read by pshell {command} "
                             f"(it runs no PETSc solver)")
        raise InputError(f"PETSc option{'s' if plural else ''} {names} "
                         f"{'are' if plural else 'is'} not read by any solver of pshell "
                         f"{command} (prefixes {', '.join('-' + p for p in prefixes)}): "
                         f"misspelt, or unused with the solver types chosen")


def left_options(petsc_args: list[str]) -> list[str]:
    """Options given on the command line that no PETSc object read (as
    ``-options_left`` would list them), save those PETSc reads when it finalizes."""
    names = [n for n, _ in petsc_option_names(petsc_args)
             if not n.startswith(FINALIZE_OPTIONS)]
    return unused_options(names) or []
