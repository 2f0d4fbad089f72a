"""The PETSc options given on the command line, checked before any work.

``pshell CMD ... -pshell_snes_type X -stab_eps_nev 20``: each option under one of pshell's
prefixes (:data:`PREFIXES`) must be read by a PETSc object of the job, and PETSc must accept
its value.  :func:`check_petsc_options` sets up those objects (:data:`JOB_SOLVERS`) on a
tiny diagonal problem under the user's options, so that a bad type or value fails here, in
one line, before the mesh is built; :func:`left_options` reports, after the job, the
options nothing read (as ``-options_left`` does).  Kept apart from :mod:`pshell.options`
(the model's option dataclasses), which the shell model imports: this module sets up the
solvers of :mod:`pshell.problems`, :mod:`continuation` and :mod:`stability`.
"""

from __future__ import annotations

import os
import sys

from pshell.errors import InputError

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
