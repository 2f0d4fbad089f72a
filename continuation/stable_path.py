"""The physical quasi-static path: a parameter stepped along stable minima, with jumps.

A slowly driven conservative system does not follow an unstable equilibrium
branch.  :class:`StablePath` moves the parameter ``mu`` monotonically from
``mu0`` towards ``target`` and keeps, at every accepted value, an equilibrium
``F(w; mu) = 0`` that is a *local minimum* on the constraint set: stability
index 0 of the constrained tangent, read from the inertia of a MUMPS
``LDL^T`` factorisation at (or, for the chord corrector, within the last
Newton correction of) the state (Haynsworth: ``n_negative - n_constraints``).

Step (natural-parameter continuation).  Predictor: the secant through the
last two accepted states (the last state after a jump), Newton corrector at
the new ``mu``: by default Newton-Krylov, each correction ``J(w) dw = F`` by
GMRES preconditioned with the factorisation in hand (so that a step costs one
factorisation, at the converged state, where its inertia is needed anyway),
or chord iterations with the carried factorisation and then Newton
(``corrector = "chord"``).  The step is accepted when Newton converges within
``newton_max_it`` iterations, the corrector moves the state by at most
``max_correction`` (weighted norm) and the index is 0; it then grows by
``grow`` when Newton needed at most ``newton_target_it`` iterations.  Any
other outcome halves it (a quarter on a failure).  A jump is tied to the loss
of stability, never to a corrector failure: only when the step cannot be
shortened (``dmu_min``) is the stable state taken to have ended within
``dmu_min`` of the last accepted one, and the system leaves it.  The
Newton-Krylov try at the shortest step is *patient* (twice the iterations, no
test for growing corrections; it ends when Newton cycles: ``NK_CYCLE_RATE``).

Jump.  At the new ``mu`` the driver (1) finds the most negative curvature
direction ``v`` of the constrained tangent at the start state by inverse
iteration with ``J + c B`` (``c >= 0`` just large enough for index 0;
``B = diag(1, 0 on multiplier rows)``), (2) kicks the state by ``kick`` along
``±v`` (the sign of lower energy) and (3) descends by a shifted (Levenberg-
Marquardt / trust-region) Newton method on the Lagrangian
``L = E + sum_k lambda_k g_k`` restricted to the constraints:
``(J + c B) dw = -F``, ``c`` raised fourfold when a step would raise ``L`` or
``J + c B`` is not positive on the constraint space, lowered after an accepted
step — tenfold after a factorised step whose gain ratio (actual over predicted
decrease of ``L``) is at least ``DESCENT_GOOD_GAIN``, threefold after any other
factorised step and after a GMRES step of good gain, but never below the shift
the last indefinite ``J + c B`` called for (a floor that falls threefold per
factorisation) — and set to 0 once tiny, so that the last iterations are plain
Newton.  After each factorisation up to ``DESCENT_REUSE`` more steps use
it: with the chord corrector as the step itself, with the Newton-Krylov
corrector as the preconditioner of GMRES for the shifted Newton step at the
current state (``DESCENT_KRYLOV_REUSE`` steps).  A descent that comes to rest
at an equilibrium whose tangent is not positive (a saddle, or a singular
tangent: no shifted step leaves it, its gradient vanishes) is kicked along its
most negative curvature direction as the jump was, up to ``DESCENT_ESCAPES``
times.  It ends at a converged state of index 0 — a new minimum at the same
``mu`` — or gives up after ``descent_max_it`` factorisations (or once the shift
exceeds ``DESCENT_MAX_SHIFT`` times the mean diagonal).  The
energy before the jump is that of the last stable state carried to the new
``mu`` to first order (``dL/dmu = <w, dF/dmu>`` on the multiplier rows); the
energy after must not be higher (``JumpRecord.energy_drop >= 0``).  When the
descent lands back next to the old state (moved less than ``jump_min_move``)
or with an energy drop below ``1e-6`` of the energy (a slide along a nearly
free direction, such as a dimple moving on a nearly perfect sphere), there
was no instability after all, and the state is accepted as a step.
Before each factorisation of a descent :attr:`StablePath.descent_hook` is called, so
that a job can checkpoint inside a jump (:meth:`StablePath.state` then holds the
descent, and :meth:`StablePath.restore` with it goes on where the descent was).

The backward-Euler pseudo-dynamics of the study,
``(B / dt + J) dw = -F`` with ``dt`` growing as the residual falls, is the same
linear algebra with ``c = 1/dt`` set by the residual instead of by the energy:
``jump_method = "pseudo_transient"`` selects it (no energy-based rejection;
switched evolution relaxation ``c_new = c r_new / r_old``, so ``dt`` grows as
the residual falls and shrinks while the system accelerates off the fold).

Problem protocol beyond :mod:`continuation.protocol`: ``energy(w, mu)``, and
optionally ``refresh(w) -> bool`` (the matrix pattern changed, e.g. new
contact pairs: ``create_matrix`` is called again) and ``pattern_version``.
Nothing here knows of shells.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from stability.inertia import Factorization

from .options import _check

log = logging.getLogger(__name__)

JUMP_METHODS = ("trust_region", "pseudo_transient")
CORRECTORS = ("newton_krylov", "chord")
PREDICTORS = ("secant", "tangent")
#: relative tolerance of the GMRES solves of the Newton-Krylov corrector (preconditioned
#: residual); -path_nk_ksp_rtol.  Along the nearly free mode of a dimple on a thin sphere
#: (R/h = 110, level 5, just after the first jump) the error a correction keeps is its
#: residual over that mode's tiny curvature: at 1e-4 Newton's corrections went up and
#: down (1e-2, 5e-3, 2e-4, 2e-3, 2e-4, 1e-2, ...) until the patient try, and four steps
#: took 137 s; at 1e-6, 1e-7 and 1e-9 they converged in 4-7 iterations, in 79, 66 and 75 s
NK_RTOL = 1e-7
#: contraction below which a Newton-Krylov iteration is taken to be in Newton's fast
#: regime, where the error left is estimated from the last two corrections
NK_FAST = 0.1
#: first iteration at which growing corrections end a Newton-Krylov correction (past
#: a fold Newton wanders); one later than for the chord corrector: along the nearly
#: free mode of a sliding dimple the third correction is often the largest, and the
#: fourth converges (an iteration here costs an assembly and a few solves)
NK_WANDER = 4
#: new factorisations within one Newton-Krylov correction that still let the step grow.
#: After the first jump at level 5, R/h = 110, nearly every step needed one (GMRES with
#: the factorisation of the last state failed at the second iterate), so that steps that
#: might only grow without one stayed at 1e-4 in dV/V0 for hundreds of steps
NK_GROW_REFRESHES = 1
#: largest mismatch, relative to the work of the step, between the change of the
#: Lagrangian over a step and its trapezoidal work ``(p_old + p_new) dmu / 2``
#: (``p = dL/dmu``).  Along one branch the mismatch is ``dmu^3 (d^3 L/dmu^3) / 12`` (and
#: stays small up to a fold, where ``p`` has a square-root singularity); a step whose
#: Newton converged past a fold onto another stable branch has lost the energy of the
#: jump it skipped, and is rejected (shorter steps then find the fold and the jump)
WORK_MISMATCH = 0.25
#: Newton-Krylov iterations above ``newton_target_it`` that still let the step grow: an
#: iteration is an assembly and a few solves, not a factorisation, and the fewer, longer
#: steps pay for it (each step ends with a factorisation)
NK_GROW_SLACK = 1
#: the chord corrector keeps a factorisation only once corrections are below this
#: (weighted norm): with a dimple that can slide on a nearly perfect sphere, chord
#: iterations from a correction of 1e-3 needed 11 iterations where Newton needed 4
CHORD_BELOW = 1e-4
#: a carried factorisation (previous accepted state) is given up once a correction
#: shrinks by less than this factor: the solves are ~1/40 of a factorisation, so a
#: slow linear rate still pays, a stall does not
CARRY_RATE = 0.8
#: steps of a descent taken with one factorisation after the one it was made for
#: (each still has to lower the Lagrangian): a solve and two kernel evaluations cost
#: ~1/20 of a factorisation
DESCENT_REUSE = 4
#: steps of a descent with the Newton-Krylov corrector taken after each factorisation,
#: each the shifted Newton step at the current state by GMRES preconditioned with that
#: factorisation (an assembly and a few solves instead of a factorisation)
DESCENT_KRYLOV_REUSE = 16
#: GMRES tolerance and iterations of those steps: a descent step need not be exact (it
#: is judged by the Lagrangian), and at level 5 a GMRES iteration costs ~1/30 of a
#: factorisation, so one that needs more than this is better replaced by a factorisation
DESCENT_NK_RTOL = 1e-2
DESCENT_NK_MAX_IT = 15
#: step fractions tried along a shifted-Newton direction that raised the Lagrangian
BACKTRACK = (0.5, 0.25)
#: gain ratio (actual over predicted decrease of the Lagrangian) from which the quadratic
#: model of a descent step is taken to be good: the shift is then lowered after the step
#: by ``DESCENT_GOOD_LOWER`` when it was factorised and by 3 after a GMRES step (a poorer
#: step lowers it by 3 after a factorised step only).  In a ridge snap at level 4,
#: R/h = 110, every step had a gain near 1 while the shift, lowered only after each
#: factorisation, crept down by 3 per 17 steps: 90 steps, each an assembly.  No lowering
#: goes below the shift that the last indefinite ``J + c B`` called for (a floor that
#: falls by 3 per factorised step): without it the tenfold lowering went below the
#: negative curvature left near the saddle, and each such step cost 2-3 factorisations
#: (the first jump of a level-4 run: 52 factorisations instead of 33)
DESCENT_GOOD_GAIN = 0.75
DESCENT_GOOD_LOWER = 10.0
#: relative change of the Lagrangian below which it cannot judge a descent step (its
#: round-off: near a minimum of a thin shell L = 6.7e-7 E R^3 changed by 5e-19 on a step
#: of 5e-9 h, which a level-5 descent rejected and retried with ever larger shifts, over
#: and over); there a step is accepted when it lowers the residual
L_RESOLUTION = 1e-11
#: equilibria of index > 0 a descent may reach and leave along their unstable mode
#: before it gives up (a strongly orthotropic shell, lam = 0.1 at R/h = 30, reached a
#: singular one at dV/V0 = 0.438 and, without leaving, spent its 400 factorisations on it)
DESCENT_ESCAPES = 3
#: shift (in units of the mean diagonal) beyond which a descent gives up: its steps are
#: then ~1e-8 of a gradient step, and only round-off decides on them
DESCENT_MAX_SHIFT = 1e8
#: a patient Newton-Krylov try ends from this iteration on once the larger of its last
#: two corrections is above this fraction of the larger of the two before them.  At
#: level 4, R/h = 110, after the first jump, patient tries that failed after all their
#: iterations alternated between corrections of ~3e-3 and ~3e-2 from the fourth on
NK_CYCLE_FROM = 8
NK_CYCLE_RATE = 0.9


@dataclass(frozen=True)
class StablePathOptions:
    """Options of :class:`StablePath` (``mu`` in the problem's units).

    Parameters
    ----------
    dmu, dmu_min, dmu_max
        First, smallest and largest parameter step (> 0; the direction comes
        from ``target - mu0``).
    grow
        Step growth after an easy step (> 1).
    newton_max_it, newton_target_it, newton_stol
        Corrector limits; convergence when the weighted norm of the
        correction is below ``newton_stol``.
    predictor
        ``"tangent"`` (default): the branch tangent ``dw/dmu = -J^{-1} dF/dmu``
        at the last state (one solve with its factorisation), with the
        quadratic term that makes the prediction pass through the state before
        it (Hermite; the tangent alone after a jump): error O(dmu^3).
        ``"secant"``: the secant through the last two accepted states (the last
        state after a jump): error O(dmu^2).  On the level-5 sphere at
        R/h = 110 after its first jump the tangent took 10 steps and 53 s where
        the secant took 16 and 101 s (docs/collapse.md, "Speed").
    corrector
        ``"newton_krylov"`` (default): Newton with the tangent assembled at every
        iterate and solved by GMRES preconditioned with the factorisation in hand
        (that of the last accepted state, or of the last rejected trial); a new
        factorisation only when GMRES does not converge in ``krylov_max_it``
        iterations, and one at the converged state, for its inertia, which is
        carried to the next step.  ``"chord"``: chord iterations with the carried
        factorisation (``carry_max_it``), then Newton with ``chord_rate``.
    krylov_max_it
        GMRES iterations of one Newton-Krylov correction before the
        preconditioner is renewed (a factorisation at the iterate).
    chord_rate
        Keep the factorisation while corrections shrink at least by this factor
        and are below ``CHORD_BELOW``; 0: full Newton.
    carry_max_it
        Chord iterations with the factorisation of the previous accepted state
        before any new one (0: none; ``corrector = "chord"`` only).  When they
        converge the step costs one factorisation, at the converged state, which
        gives its inertia and is carried to the next step.
    max_correction
        Largest weighted distance between predictor and converged state.
    kick
        Size of the kick along the unstable mode at a jump (weighted norm).
    descent_max_it
        Most factorisations of one descent.
    jump_min_move
        Weighted distance below which a descent is not counted as a jump.
    jump_method
        ``"trust_region"`` (default) or ``"pseudo_transient"``.
    restart_dmu
        Step after a jump (the secant is not valid across it).
    max_steps
        Most accepted steps.
    """

    dmu: float = 1.0
    dmu_min: float = 1e-4
    dmu_max: float = 100.0
    grow: float = 1.6
    newton_max_it: int = 8
    newton_target_it: int = 3
    newton_stol: float = 1e-9
    predictor: str = "tangent"
    corrector: str = "newton_krylov"
    krylov_max_it: int = 30
    chord_rate: float = 0.5
    carry_max_it: int = 16
    max_correction: float = 2.0
    kick: float = 0.05
    descent_max_it: int = 400
    jump_min_move: float = 0.05
    jump_method: str = "trust_region"
    restart_dmu: float = 0.5
    max_steps: int = 100000

    def __post_init__(self) -> None:
        for name in ("dmu", "dmu_min", "dmu_max", "newton_stol", "max_correction", "kick",
                     "jump_min_move", "restart_dmu"):
            v = getattr(self, name)
            _check(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                   and v > 0, f"collapse {name} must be a positive number, got {v!r}")
        _check(self.dmu_min <= self.dmu <= self.dmu_max,
               f"collapse steps must satisfy dmu_min <= dmu <= dmu_max, got "
               f"{self.dmu_min!r}, {self.dmu!r}, {self.dmu_max!r}")
        _check(isinstance(self.chord_rate, int | float) and 0.0 <= self.chord_rate < 1.0,
               f"collapse chord_rate must be in [0, 1), got {self.chord_rate!r}")
        _check(isinstance(self.grow, int | float) and 1.0 < self.grow <= 4.0,
               f"collapse grow must be in (1, 4], got {self.grow!r}")
        for name, low in (("newton_max_it", 1), ("newton_target_it", 1), ("descent_max_it", 1),
                          ("max_steps", 1), ("carry_max_it", 0), ("krylov_max_it", 1)):
            v = getattr(self, name)
            _check(isinstance(v, int) and not isinstance(v, bool) and v >= low,
                   f"collapse {name} must be an integer >= {low}, got {v!r}")
        _check(self.jump_method in JUMP_METHODS,
               f"collapse jump_method must be one of {', '.join(JUMP_METHODS)}, "
               f"got {self.jump_method!r}")
        _check(self.predictor in PREDICTORS,
               f"collapse predictor must be one of {', '.join(PREDICTORS)}, "
               f"got {self.predictor!r}")
        _check(self.corrector in CORRECTORS,
               f"collapse corrector must be one of {', '.join(CORRECTORS)}, "
               f"got {self.corrector!r}")


@dataclass
class PathStats:
    """Work counters of a path (cumulative)."""

    factorizations: int = 0
    newton_iterations: int = 0
    rejected_steps: int = 0
    skipped_jumps: int = 0      # steps rejected by the work test (WORK_MISMATCH)
    descent_iterations: int = 0
    krylov_iterations: int = 0      # GMRES iterations of the Newton-Krylov corrector
    pattern_rebuilds: int = 0
    null_pivot_states: int = 0  # factorisations with MUMPS null pivots (singular tangents)


@dataclass
class PathPoint:
    """An accepted stable state (``w`` is the driver's vector: copy to keep)."""

    step: int
    mu: float
    w: PETSc.Vec
    newton_its: int
    factorizations: int     # spent since the previous accepted point
    energy: float
    jumped: bool            # reached by a jump


@dataclass
class JumpRecord:
    """A jump at fixed ``mu`` from the end of a stable branch to a new minimum."""

    mu: float
    mu_last_stable: float
    energy_before: float
    energy_after: float
    index_before: int
    distance: float
    descent_iterations: int
    w_before: PETSc.Vec = field(repr=False)

    @property
    def energy_drop(self) -> float:
        return self.energy_before - self.energy_after


class _SolvePC:
    """PETSc python PC applying ``solve(x, y)`` (a factorisation's solve)."""

    def __init__(self, solve):
        self.solve = solve

    def apply(self, pc: PETSc.PC, x: PETSc.Vec, y: PETSc.Vec) -> None:
        self.solve(x, y)


def krylov_solver(comm, prefix: str, max_it: int, solve) -> PETSc.KSP:
    """The GMRES of the Newton-Krylov corrector: restart ``max_it``, at most ``max_it``
    iterations, relative tolerance :data:`NK_RTOL`, preconditioned by ``solve(x, y)``;
    options prefix ``prefix`` (``-path_nk_ksp_rtol``, ...), read last."""
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setType(PETSc.KSP.Type.GMRES)
    ksp.setGMRESRestart(max_it)
    ksp.setTolerances(rtol=NK_RTOL, atol=0.0, max_it=max_it)
    pc = ksp.getPC()
    pc.setType(PETSc.PC.Type.PYTHON)
    pc.setPythonContext(_SolvePC(solve))
    ksp.setFromOptions()
    return ksp


class PathError(RuntimeError):
    """The driver could not continue (with the reason)."""


class StablePath:
    """Step ``mu`` from ``mu0`` to ``target`` through stable states (module docstring).

    Parameters
    ----------
    problem
        The problem (protocol of :mod:`continuation.protocol` plus ``energy``).
    w0
        A stable equilibrium at ``mu0`` (copied).
    mu0, target
        Start and end of the parameter.
    options
        :class:`StablePathOptions`.
    prefix
        PETSc options prefix of the factorisations (``path_``).
    """

    def __init__(self, problem, w0: PETSc.Vec, mu0: float, target: float,
                 options: StablePathOptions | None = None, prefix: str = "path_"):
        self.prob = problem
        self.opts = options or StablePathOptions()
        self.prefix = prefix
        self.target = float(target)
        self.sign = 1.0 if target >= mu0 else -1.0
        self.w = w0.copy()
        self.mu = float(mu0)
        self.w_prev: PETSc.Vec | None = None
        self.mu_prev: float | None = None
        self.dmu = self.opts.dmu
        self.step = 0
        self.stats = PathStats()
        self.F = problem.create_vec()
        self.dw = problem.create_vec()
        B = problem.stability_b()
        self.bdiag = B.getDiagonal()
        B.destroy()
        self.mult_mask = self.bdiag.duplicate()
        self.mult_mask.set(1.0)
        self.mult_mask.axpy(-1.0, self.bdiag)
        self._J: PETSc.Mat | None = None
        self._fact: Factorization | None = None
        self._Jk: PETSc.Mat | None = None   # tangent at the Newton-Krylov iterate
        self._nk: PETSc.KSP | None = None
        self._nk_refreshes = 0
        self._newton_factorizations = 0
        self._carry: str | None = None
        self._carry_skip = self._carry_stalls = 0
        self._version = None
        self._tangent: PETSc.Vec | None = None     # dw/dmu at the accepted state
        self._work_ref: tuple[float, float] | None = None   # (L, dL/dmu) there
        #: called between the factorisations of a descent (no arguments): a job writes
        #: a checkpoint there when one is due (:meth:`state` then holds the descent)
        self.descent_hook = None
        self._descent: dict | None = None   # the jump in progress (see :meth:`state`)
        self._resume: dict | None = None    # a jump to go on with (see :meth:`restore`)
        self._step_f0 = 0
        self._refresh(self.w)

    # ------------------------------------------------------------ state
    def state(self) -> dict:
        """The driver's state for a checkpoint (Vecs are the driver's own).

        ``"descent"`` is None between steps; inside a jump (when
        :attr:`descent_hook` is called) it holds the jump's descent just before a
        factorisation: ``"w"`` and ``"kicked"`` (the state and the kicked start,
        Vecs), the jump's ``mu``, ``index_before``, ``phase`` (0: the chosen
        method, 1: the other one after it failed), ``f0`` and the descent's
        scalars (``"loop"``)."""
        st = {"mu": self.mu, "dmu": self.dmu, "step": self.step, "w": self.w,
              "w_prev": self.w_prev, "mu_prev": self.mu_prev,
              "stats": dict(vars(self.stats)),
              "carry": {"skip": self._carry_skip, "stalls": self._carry_stalls},
              "descent": None}
        if self._descent is not None and "loop" in self._descent:
            st["descent"] = dict(self._descent)
        return st

    def restore(self, mu: float, dmu: float, step: int, w: PETSc.Vec,
                w_prev: PETSc.Vec | None, mu_prev: float | None, stats: dict,
                carry: dict | None = None, descent: dict | None = None) -> None:
        """Resume from :meth:`state` values (vectors are copied).

        The factorisation that the uninterrupted run had in hand is not kept: the
        first step after a resume factorises once more (one more in ``stats`` and in
        that step's count), and otherwise does what the uninterrupted run does.
        With ``descent`` (:meth:`state` inside a jump) :meth:`run` first finishes
        that jump from the factorisation it was about to make, which it makes
        anyway: the jump goes on as the uninterrupted one did."""
        if descent is not None:
            descent = {**descent, "w": descent["w"].copy(),
                       "kicked": descent["kicked"].copy()}
        self._resume = descent
        carry = carry or {}
        self._carry_skip = int(carry.get("skip", 0))
        self._carry_stalls = int(carry.get("stalls", 0))
        self.mu, self.dmu, self.step = float(mu), float(dmu), int(step)
        self.w = w.copy()
        self.w_prev = None if w_prev is None else w_prev.copy()
        self.mu_prev = None if mu_prev is None else float(mu_prev)
        self.stats = PathStats(**stats)
        self._version = None
        self._refresh(self.w, force=True)
        self._carry = "near" if self.step > 0 else None
        self._forget_state()

    def done(self) -> bool:
        return self.sign * (self.target - self.mu) <= 1e-12 * max(1.0, abs(self.target))

    # ------------------------------------------------------------ linear algebra
    def _refresh(self, w: PETSc.Vec, force: bool = False) -> None:
        """Renew the problem's pattern-dependent data; new matrix when it changed."""
        refresh = getattr(self.prob, "refresh", None)
        changed = bool(refresh(w)) if refresh is not None else False
        version = getattr(self.prob, "pattern_version", 0)
        if self._J is None or changed or force or version != self._version:
            if self._J is not None:
                self.stats.pattern_rebuilds += 1
                self._J.destroy()
            if self._fact is not None:
                self._fact.destroy()
                self._fact = None
            if self._Jk is not None:
                self._Jk.destroy()
                self._Jk = None
            self._J = self.prob.create_matrix()
            self._version = version

    def _factor(self, w: PETSc.Vec, mu: float, shift: float = 0.0) -> int:
        """Assemble ``J(w) + shift B``, factorise; returns the stability index.

        Null pivots (a tangent singular to working precision) count as negative
        ones: a singular tangent does not verify a minimum, so such a state is
        never accepted as stable (the driver shortens the step or descends)."""
        self.prob.jacobian(w, mu, self._J)
        self._add_shift(self._J, shift)
        if self._fact is None:
            self._fact = Factorization(self._J, self.prefix)
        else:
            self._fact.refactor(self._J)
        self.stats.factorizations += 1
        inertia = self._fact.inertia()
        if inertia.zero:
            self.stats.null_pivot_states += 1
            log.warning("MUMPS reports %d null pivot(s) at mu = %.10g (shift %.3g): a singular "
                        "tangent, not counted as stable", inertia.zero, mu, shift)
        return inertia.index(self.prob.n_constraints) + inertia.zero

    def _add_shift(self, A: PETSc.Mat, shift: float) -> None:
        """``A += shift B`` (``B = diag(1 on displacement rows, 0 on multiplier rows)``)."""
        if shift:
            d = self.bdiag.copy()
            d.scale(shift)
            A.setDiagonal(d, addv=PETSc.InsertMode.ADD)
            d.destroy()

    def norm(self, v: PETSc.Vec) -> float:
        return math.sqrt(max(self.prob.inner(v, v), 0.0))

    def distance(self, a: PETSc.Vec, b: PETSc.Vec) -> float:
        """The weighted norm of ``a - b``."""
        d = a.copy()
        d.axpy(-1.0, b)
        val = self.norm(d)
        d.destroy()
        return val

    def lagrangian(self, w: PETSc.Vec, mu: float) -> float:
        """``L = E + sum over multiplier rows of w_k F_k`` (F evaluated into self.F)."""
        self.prob.residual(w, mu, self.F)
        tmp = self.F.copy()
        tmp.pointwiseMult(tmp, self.mult_mask)
        val = self.prob.energy(w, mu) + tmp.dot(w)
        tmp.destroy()
        return float(val)

    def _dL_dmu(self, w: PETSc.Vec, mu: float) -> float:
        g = self.prob.create_vec()
        self.prob.dF_dmu(w, mu, g)
        g.pointwiseMult(g, self.mult_mask)
        val = g.dot(w)
        g.destroy()
        return float(val)

    # ------------------------------------------------------------ Newton
    def _newton(self, w: PETSc.Vec, mu: float) -> tuple[bool, int, int]:
        """Newton at fixed ``mu`` in place; returns (converged, iterations, index).

        Chord iterations: the factorisation is kept while the corrections shrink
        at least by ``chord_rate`` per iteration; the index is that of the last
        factorisation (at most a few corrections away from the converged state)."""
        o = self.opts
        index = -1
        prev = first = None
        refactor = True
        f0 = self.stats.factorizations
        for it in range(1, o.newton_max_it + 1):
            self.prob.residual(w, mu, self.F)
            if not math.isfinite(self.F.norm()):
                return False, it, index
            if refactor:
                index = self._factor(w, mu)
                self._newton_factorizations = self.stats.factorizations - f0
            self._fact.solve(self.F, self.dw)
            w.axpy(-1.0, self.dw)
            self.stats.newton_iterations += 1
            nrm = self.norm(self.dw)
            log.debug("Newton %d (%s): |dw| = %.3e", it, "new" if refactor else "chord", nrm)
            if not math.isfinite(nrm) or nrm > o.max_correction:
                return False, it, index
            # past a fold Newton wanders (from the third iteration on, corrections growing
            # and larger than the first, for all the iterations left): a shorter step is
            # cheaper.  Along the soft modes of a dented sphere the second correction is
            # often ten times the first, and the third smaller again: that converges
            if first is None:
                first = nrm
            elif it >= 3 and nrm > first and nrm > prev:
                return False, it, index
            if nrm <= o.newton_stol:
                return True, it, index
            # chord only in the quadratic regime (corrections below CHORD_BELOW): far from
            # it the tangent changes too fast along the soft modes of a dented sphere
            limit = CHORD_BELOW if prev is None else min(o.chord_rate * prev, CHORD_BELOW)
            refactor = o.chord_rate == 0.0 or nrm > limit
            prev = nrm
        return False, o.newton_max_it, index

    def _carried(self, w: PETSc.Vec, mu: float) -> tuple[bool, int, int]:
        """Chord iterations in place with the carried factorisation of the last
        accepted state; on convergence one factorisation at the converged state
        gives the index.  Returns (converged, iterations, index); on a stall the
        state is left where the iterations got to when they made progress."""
        o = self.opts
        start = w.copy()
        first = prev = None
        for it in range(1, o.carry_max_it + 1):
            self.prob.residual(w, mu, self.F)
            if not math.isfinite(self.F.norm()):
                first = None    # back to the start
                break
            self._fact.solve(self.F, self.dw)
            w.axpy(-1.0, self.dw)
            self.stats.newton_iterations += 1
            nrm = self.norm(self.dw)
            log.debug("carried chord %d: |dw| = %.3e", it, nrm)
            if not math.isfinite(nrm) or nrm > o.max_correction:
                first = None
                break
            # linear convergence at rate rho leaves an error of about nrm rho / (1 - rho)
            # (one ratio can be that of the stiff part alone: the estimate is trusted
            # only within a decade of the tolerance)
            rho = nrm / prev if prev else 1.0
            if nrm <= o.newton_stol or (rho < CARRY_RATE and nrm <= 10.0 * o.newton_stol
                                        and nrm * rho / (1.0 - rho) <= o.newton_stol):
                start.destroy()
                index = self._factor(w, mu)
                self._newton_factorizations = 1
                return True, it, index
            if first is None:
                first = nrm
            elif nrm > CARRY_RATE * prev:
                break
            prev = nrm
        if first is None or not nrm < first:
            start.copy(w)
        start.destroy()
        return False, o.carry_max_it, -1

    def _krylov(self) -> PETSc.KSP:
        """GMRES preconditioned by the factorisation in hand (options prefix
        ``<prefix>nk_``: ``-path_nk_ksp_rtol``, ``-path_nk_ksp_max_it``)."""
        if self._nk is None:
            self._nk = krylov_solver(self.F.getComm(), self.prefix + "nk_",
                                     self.opts.krylov_max_it,
                                     lambda x, y: self._fact.solve(x, y))
        return self._nk

    def _newton_krylov(self, w: PETSc.Vec, mu: float,
                       patient: bool = False) -> tuple[bool, int, int]:
        """Newton at fixed ``mu`` in place, the corrections by GMRES on the tangent at
        the iterate preconditioned with the factorisation in hand; returns
        (converged, iterations, index).

        GMRES converges in a few iterations wherever the factorised tangent is
        near (the preconditioned operator is the identity plus a low-rank part
        from the soft modes, which is what stalls chord iterations).  When it does
        not converge in ``krylov_max_it`` iterations the tangent is factorised at
        the iterate and the correction solved with it.  The index is that of a
        factorisation at the converged state (carried to the next step).
        ``patient``: twice ``newton_max_it`` iterations and no test for growing
        corrections, but an end once Newton cycles (``NK_CYCLE_RATE``; the last try
        before a jump)."""
        o = self.opts
        max_it = 2 * o.newton_max_it if patient else o.newton_max_it
        wander = max_it + 1 if patient else NK_WANDER
        if self._Jk is None:
            self._Jk = self.prob.create_matrix()
        ksp = self._krylov()
        self._nk_refreshes = 0
        prev = first = None
        hist: list[float] = []
        for it in range(1, max_it + 1):
            self.prob.residual(w, mu, self.F)
            if not math.isfinite(self.F.norm()):
                return False, it, -1
            solved = False
            if self._fact is not None:
                self.prob.jacobian(w, mu, self._Jk)
                ksp.setOperators(self._Jk)
                self.dw.set(0.0)
                ksp.solve(self.F, self.dw)
                self.stats.krylov_iterations += ksp.getIterationNumber()
                solved = ksp.getConvergedReason() > 0
            if not solved:
                self._nk_refreshes += 1
                self._factor(w, mu)
                self._fact.solve(self.F, self.dw)
            w.axpy(-1.0, self.dw)
            self.stats.newton_iterations += 1
            nrm = self.norm(self.dw)
            log.debug("Newton-Krylov %d (%s): |dw| = %.3e", it,
                      f"{ksp.getIterationNumber()} GMRES" if solved else "factorised", nrm)
            if not math.isfinite(nrm) or nrm > o.max_correction:
                return False, it, -1
            if first is None:
                first = nrm
            elif it >= wander and nrm > first and nrm > prev:
                return False, it, -1
            hist.append(nrm)
            if (patient and it >= NK_CYCLE_FROM
                    and max(hist[-2:]) > NK_CYCLE_RATE * max(hist[-4:-2])):
                # the larger of two corrections did not fall over two iterations:
                # Newton cycles (between two points near a lost minimum) or stalls
                log.debug("Newton-Krylov cycles: %s", ", ".join(f"{x:.2e}" for x in hist[-4:]))
                return False, it, -1
            # past the first iterations Newton contracts fast: the error left after a
            # correction is about nrm rho / (1 - rho) (rho = nrm / prev < NK_FAST),
            # which saves the last iteration, whose correction would be ~1e-11
            rho = nrm / prev if prev else 1.0
            if nrm <= o.newton_stol or (rho < NK_FAST and nrm * rho / (1.0 - rho)
                                        <= o.newton_stol):
                index = self._factor(w, mu)
                self._newton_factorizations = self._nk_refreshes + 1
                return True, it, index
            prev = nrm
        return False, max_it, -1

    def _correct(self, w: PETSc.Vec, mu: float,
                 patient: bool = False) -> tuple[bool, int, int, bool]:
        """The corrector: Newton-Krylov, or carried chord iterations first and
        Newton when they stall.  Returns (converged, iterations, index, carried).
        ``patient``: the Newton-Krylov try before a jump (:meth:`_newton_krylov`)."""
        if self.opts.corrector == "newton_krylov":
            if self._carry is not None:
                # as for the chord: the preconditioner of the first trial after an
                # accepted state is a factorisation at that state, so that a resumed
                # run repeats the uninterrupted one
                self._factor_state()
            self._carry = None
            ok, its, index = self._newton_krylov(w, mu, patient=patient)
            return ok, its, index, True
        if self._carry_skip > 0:
            self._carry_skip -= 1
        elif self.opts.carry_max_it and self._carry:
            self._factor_state()
            self._carry = None
            ok, its, index = self._carried(w, mu)
            if ok:
                self._carry_stalls = 0
                return ok, its, index, True
            # along a nearly free mode (a dimple sliding on a nearly perfect sphere) the
            # old tangent is useless: try it again only after 1, 2, 4, ... <= 16 steps
            self._carry_skip = min(2 ** self._carry_stalls, 16)
            self._carry_stalls += 1
            log.debug("carried factorisation stalled at mu = %.10g (next try in %d steps)",
                      mu, self._carry_skip)
        self._carry = None
        ok, its, index = self._newton(w, mu)
        return ok, its, index, False

    def _factor_state(self) -> None:
        """Make the factorisation in hand that of the accepted state.

        The last factorisation may be one correction away from the state (Newton,
        descent) or gone (new contact pattern, resume): it is redone at the state, so
        that a resumed run repeats the uninterrupted one."""
        if self._carry != "exact" or self._fact is None:
            self._factor(self.w, self.mu)
            self._carry = "exact"

    def _forget_state(self) -> None:
        """Drop what was computed at the accepted state (a new one, or a resume)."""
        if self._tangent is not None:
            self._tangent.destroy()
        self._tangent = None
        self._work_ref = None

    def _branch_tangent(self) -> PETSc.Vec:
        """``dw/dmu = -J^{-1} dF/dmu`` at the accepted state (one solve with its
        factorisation; kept for the retries of the step)."""
        if self._tangent is None:
            self._factor_state()
            g = self.prob.create_vec()
            self.prob.dF_dmu(self.w, self.mu, g)
            self._tangent = g.duplicate()
            self._fact.solve(g, self._tangent)
            self._tangent.scale(-1.0)
            g.destroy()
        return self._tangent

    def _predict(self, mu_new: float) -> PETSc.Vec:
        """The predictor at ``mu_new`` (``predictor`` option)."""
        w = self.w.copy()
        h = mu_new - self.mu
        secant = self.w_prev is not None and self.mu_prev is not None and self.mu != self.mu_prev
        if self.opts.predictor == "tangent":
            t = self._branch_tangent()
            w.axpy(h, t)
            if secant:
                # w + h t + a h^2 through the state before: a = (w_prev - w - d t) / d^2
                d = self.mu_prev - self.mu
                r = (h / d) ** 2
                w.axpy(r, self.w_prev)
                w.axpy(-r, self.w)
                w.axpy(-r * d, t)
        elif secant:
            w.axpy(h / (self.mu - self.mu_prev), self.w)
            w.axpy(-h / (self.mu - self.mu_prev), self.w_prev)
        return w

    def _skips_jump(self, w: PETSc.Vec, mu: float) -> bool:
        """Whether the converged state ``w`` at ``mu`` fails the work test
        (:data:`WORK_MISMATCH`): a step onto another branch, over a jump.

        Judged only above the round-off of the Lagrangian (:data:`L_RESOLUTION`)."""
        if self._work_ref is None:
            self._work_ref = (self.lagrangian(self.w, self.mu), self._dL_dmu(self.w, self.mu))
        L0, p0 = self._work_ref
        L1, p1 = self.lagrangian(w, mu), self._dL_dmu(w, mu)
        work = 0.5 * (p0 + p1) * (mu - self.mu)
        mismatch = abs(L1 - L0 - work)
        floor = L_RESOLUTION * max(abs(L0), abs(L1))
        if mismatch <= max(WORK_MISMATCH * abs(work), floor):
            return False
        self.stats.skipped_jumps += 1
        log.info("step to mu = %.10g rejected: the Lagrangian changed by %.6g, the work was "
                 "%.6g (a jump skipped)", mu, L1 - L0, work)
        return True

    # ------------------------------------------------------------ the path
    def run(self) -> Iterator[PathPoint | JumpRecord]:
        """Yield every accepted point and every jump (a jump is followed by the
        point it lands on) until ``target`` or ``max_steps``."""
        o = self.opts
        if self._resume is not None:
            res, self._resume = self._resume, None
            self._step_f0 = res["f0"]
            yield from self._jump_items(None, res["mu"], res)
        while not self.done() and self.step < o.max_steps:
            f0 = self._step_f0 = self.stats.factorizations
            while True:
                mu_new = self.mu + self.sign * self.dmu
                if self.sign * (mu_new - self.target) > 0:
                    mu_new = self.target
                w = self._predict(mu_new)
                self._refresh(w)
                w_pred = w.copy()
                # the try at the shortest step is the last before a jump.  A corrector
                # failure there is no instability yet: along the nearly free modes of a
                # thin shell Newton's corrections can grow for a while and still
                # converge, so the Newton-Krylov try is patient (a few assemblies and
                # solves instead of a descent that would come back: at level 5,
                # R/h = 110 those cost 35 factorisations each).  It is patient from its
                # first iteration: a normal try first would repeat those iterations
                last = not (self.dmu > o.dmu_min * (1.0 + 1e-9)
                            and abs(mu_new - self.mu) > o.dmu_min)
                ok, its, index, carried = self._correct(w, mu_new, patient=last)
                if ok:
                    # new contact candidates at the converged state: its residual and
                    # index were those of the old pattern, so it is corrected again
                    if self._refresh_changed(w):
                        ok, its, index = self._newton(w, mu_new)
                        carried = False
                far = self.distance(w, w_pred) > o.max_correction
                skipped = ok and index == 0 and not far and self._skips_jump(w, mu_new)
                if ok and index == 0 and not far and not skipped:
                    log.info("step %d: mu = %.10g, %d Newton iterations, %d factorisations",
                             self.step + 1, mu_new, its, self.stats.factorizations - f0)
                    w_pred.destroy()
                    self._accept(w, mu_new, its, jumped=False, carried=carried)
                    yield self._point(its, f0, False)
                    break
                self.stats.rejected_steps += 1
                log.info("rejected mu = %.10g (converged %s, index %d, far %s, skipped jump "
                         "%s), dmu %.3g", mu_new, ok, index, far, skipped, self.dmu)
                if not last:
                    self.dmu = max(self.dmu * (0.5 if ok else 0.25), o.dmu_min)
                    w.destroy()
                    w_pred.destroy()
                    continue
                start = w if (ok and index > 0 and not far and not skipped) else w_pred
                yield from self._jump_items(start, mu_new)
                w.destroy()
                w_pred.destroy()
                break

    def _jump_items(self, start: PETSc.Vec | None, mu: float, resume: dict | None = None):
        """The jump at ``mu`` and the point it lands on (the point alone when the
        descent came back)."""
        jump = self._jump(start, mu, resume)
        if jump is None:       # no instability: the descent came back
            yield self._point(0, self._step_f0, False)
            return
        yield jump
        yield self._point(jump.descent_iterations, self._step_f0, True)

    def _accept(self, w: PETSc.Vec, mu: float, its: int, jumped: bool,
                carried: bool = False) -> None:
        o = self.opts
        # every path to here ends with a factorisation at the accepted state (carried
        # chord) or within the last Newton correction of it
        self._carry = "exact" if carried else "near"
        self._forget_state()
        if self.w_prev is not None:
            self.w_prev.destroy()
        self.w_prev, self.mu_prev = (None, None) if jumped else (self.w, self.mu)
        if jumped:
            self.w.destroy()
        self.w, self.mu = w, mu
        self.step += 1
        if jumped:
            self.dmu = max(min(o.restart_dmu, o.dmu_max), o.dmu_min)
        elif carried and o.corrector == "newton_krylov":
            if (its <= o.newton_target_it + NK_GROW_SLACK
                    and self._nk_refreshes <= NK_GROW_REFRESHES):
                self.dmu = min(self.dmu * o.grow, o.dmu_max)
            elif (its > o.newton_target_it + NK_GROW_SLACK
                  or self._nk_refreshes > NK_GROW_REFRESHES):
                self.dmu = max(self.dmu * 0.7, o.dmu_min)
        elif carried:
            if its <= o.carry_max_it // 2:
                self.dmu = min(self.dmu * o.grow, o.dmu_max)
        else:
            # work of the corrector: iterations for full Newton, factorisations
            # (one fewer than the target) for the chord corrector, whose extra solves
            # are cheap
            work, target = ((its, o.newton_target_it) if o.chord_rate == 0.0
                            else (self._newton_factorizations, max(o.newton_target_it - 1, 1)))
            if work <= target and its <= o.newton_max_it - 2:
                self.dmu = min(self.dmu * o.grow, o.dmu_max)
            elif work > target + 1:
                self.dmu = max(self.dmu * 0.7, o.dmu_min)

    def _point(self, its: int, f0: int, jumped: bool) -> PathPoint:
        return PathPoint(step=self.step, mu=self.mu, w=self.w, newton_its=its,
                         factorizations=self.stats.factorizations - f0,
                         energy=self.prob.energy(self.w, self.mu), jumped=jumped)

    # ------------------------------------------------------------ jumps
    def _positive_shift(self, w: PETSc.Vec, mu: float) -> tuple[float, int]:
        """Smallest ``c`` of ``0, c0, 4 c0, ...`` with index 0 of ``J + c B``;
        returns (c, index of J itself)."""
        index0 = self._factor(w, mu)
        if index0 == 0:
            return 0.0, 0
        c = self._shift_scale(w, mu) * 1e-4
        while self._factor(w, mu, c) > 0:
            c *= 4.0
        return c, index0

    def _shift_scale(self, w: PETSc.Vec, mu: float) -> float:
        """Mean diagonal of the tangent on the displacement (B) rows."""
        d = self._J.getDiagonal()
        d.pointwiseMult(d, self.bdiag)
        val = abs(d.sum()) / max(self.bdiag.sum(), 1.0)
        d.destroy()
        return float(val) or 1.0

    def _lowest_mode(self, w: PETSc.Vec, mu: float, iters: int = 30) -> tuple[PETSc.Vec, int]:
        """Most negative curvature direction on the constraint space (inverse
        iteration with the factorised ``J + c B``) and the index of ``J``."""
        c, index0 = self._positive_shift(w, mu)
        rng = np.random.default_rng(20240915)
        v = self.prob.create_vec()
        lo, hi = v.getOwnershipRange()
        v.setArray(rng.standard_normal(v.getSize())[lo:hi])
        v.pointwiseMult(v, self.bdiag)
        x = v.duplicate()
        for _ in range(iters):
            v.pointwiseMult(v, self.bdiag)
            self._fact.solve(v, x)
            nrm = self.norm(x)
            x.scale(1.0 / nrm)
            x.copy(v)
        x.destroy()
        v.scale(1.0 / self.norm(v))
        return v, index0

    def _leave(self, w: PETSc.Vec, mu: float) -> int:
        """Kick ``w`` (in place) by ``kick`` along its most negative curvature
        direction, with the sign that gives the lower Lagrangian; returns the
        index of the tangent at ``w``."""
        v, index = self._lowest_mode(w, mu)
        best = None
        for sgn in (1.0, -1.0):
            t = w.copy()
            t.axpy(sgn * self.opts.kick, v)
            L = self.lagrangian(t, mu)
            if best is None or L < best[0]:
                if best is not None:
                    best[1].destroy()
                best = (L, t)
            else:
                t.destroy()
        best[1].copy(w)
        best[1].destroy()
        v.destroy()
        return index

    def _jump(self, start: PETSc.Vec | None, mu: float,
              resume: dict | None = None) -> JumpRecord | None:
        """Kick ``start`` along its most negative curvature and descend at ``mu``
        (module docstring); ``resume``: go on with the descent of :meth:`state`."""
        o = self.opts
        e_before = (self.prob.energy(self.w, self.mu)
                    + (mu - self.mu) * self._dL_dmu(self.w, self.mu))
        other = [m for m in JUMP_METHODS if m != o.jump_method][0]
        if resume is None:
            w = start.copy()
            index_before = self._leave(w, mu)
            kicked = w.copy()
            phase, loop = 0, None
        else:
            w, kicked = resume["w"], resume["kicked"]
            index_before, phase, loop = resume["index_before"], resume["phase"], resume["loop"]
        self._descent = {"mu": mu, "w": w, "kicked": kicked, "index_before": index_before,
                         "phase": phase, "f0": self._step_f0}
        try:
            if phase == 0:
                try:
                    its = self._descend(w, mu, o.jump_method, loop)
                except PathError as exc:
                    log.warning("%s; trying %s from the same kick", exc, other)
                    kicked.copy(w)
                    self._descent = {**self._descent, "phase": 1}
                    self._descent.pop("loop", None)
                    its = o.descent_max_it + self._descend(w, mu, other)
            else:
                its = o.descent_max_it + self._descend(w, mu, other, loop)
        finally:
            self._descent = None
        kicked.destroy()
        log.info("jump at mu = %.10g: %d factorisations", mu, its)
        dist = self.distance(w, self.w)
        e_after = self.prob.energy(w, mu)
        if dist < o.jump_min_move or e_before - e_after <= 1e-6 * abs(e_before):
            log.info("descent at mu = %.8g came back (distance %.3g, energy drop %.3g): "
                     "a step, not a jump", mu, dist, e_before - e_after)
            # the step control reads the work of a corrector: one above the target keeps
            # the step (the count of the last Newton correction is not this step's)
            self._newton_factorizations = max(o.newton_target_it - 1, 1) + 1
            self._accept(w, mu, o.newton_target_it + 1, jumped=False)
            return None
        rec = JumpRecord(mu=mu, mu_last_stable=self.mu, energy_before=e_before,
                         energy_after=e_after, index_before=index_before,
                         distance=dist, descent_iterations=its, w_before=self.w.copy())
        self._accept(w, mu, 0, jumped=True)
        if rec.energy_drop < 0:
            log.warning("energy rose by %.3g at the jump at mu = %.8g", -rec.energy_drop, mu)
        return rec

    def _descend(self, w: PETSc.Vec, mu: float, method: str,
                 resume: dict | None = None) -> int:
        """Shifted Newton (or pseudo-transient) descent at fixed ``mu``, in place,
        to a converged state of index 0; returns the factorisations used.  When
        the chosen method fails, the jump tries the other one from the same kick.

        After an accepted step the same factorisation is tried again (up to
        ``DESCENT_REUSE`` times): a step it gives is taken under the same rule
        (``L`` falls; for pseudo-transient the residual falls), otherwise the
        tangent is factorised anew at the current state.

        Before each factorisation :attr:`descent_hook` is called with the loop's
        scalars in :meth:`state`; ``resume`` (those scalars) goes on from there."""
        o = self.opts
        pt = method == "pseudo_transient"
        self._refresh(w)
        krylov = o.corrector == "newton_krylov"
        max_reuse = DESCENT_KRYLOV_REUSE if krylov else DESCENT_REUSE
        if resume is None:
            self.prob.jacobian(w, mu, self._J)
            scale = self._shift_scale(w, mu)
            facts = self._feasible(w, mu, scale)
            c = scale * 1e-2
            L = self.lagrangian(w, mu)
            r_old = self.F.norm()
            at_rest = False     # an equilibrium of the shifted steps, checked with c = 0
            escapes = 0
            c_floor = 0.0   # the shift last needed for a positive J + c B, decaying
        else:
            scale, facts, c, L, r_old = (resume[k] for k in ("scale", "facts", "c", "L",
                                                             "r_old"))
            at_rest, escapes, c_floor = resume["at_rest"], resume["escapes"], resume["c_floor"]
        c_min = scale * 1e-9
        trial = w.duplicate()
        reuse = 0       # steps taken with the current factorisation since it was made
        while True:
            if self._refresh_changed(w):
                L = self.lagrangian(w, mu)
                reuse = 0
            self.prob.residual(w, mu, self.F)
            if self._fact is None:
                reuse = 0
            if reuse == 0:
                if self._descent is not None and self.descent_hook is not None:
                    self._descent["loop"] = {
                        "scale": scale, "facts": facts, "c": c, "L": L, "r_old": r_old,
                        "at_rest": at_rest, "escapes": escapes, "c_floor": c_floor}
                    self.descent_hook()
                if facts >= o.descent_max_it or c > DESCENT_MAX_SHIFT * scale:
                    break
                facts += 1
                self.stats.descent_iterations += 1
                index = self._factor(w, mu, c)
                if index > 0 and at_rest:
                    # an equilibrium that is no minimum (a saddle, or a singular
                    # tangent): its gradient vanishes, so no shifted step leaves it;
                    # it is left as the jump left its start
                    if escapes == DESCENT_ESCAPES:
                        break
                    escapes += 1
                    f_before = self.stats.factorizations
                    self._leave(w, mu)
                    facts += self.stats.factorizations - f_before
                    log.info("descent at mu = %.10g reached an equilibrium of index %d: "
                             "kicked along its unstable mode (%d of %d)", mu, index, escapes,
                             DESCENT_ESCAPES)
                    self.prob.residual(w, mu, self.F)
                    L, r_old = self.lagrangian(w, mu), self.F.norm()
                    c, at_rest, c_floor = scale * 1e-2, False, 0.0
                    continue
                if index > 0:
                    c = max(4.0 * c, scale * 1e-6)
                    c_floor = c
                    continue
            if reuse and krylov:
                if not self._shifted_krylov(w, mu, c):
                    reuse = 0   # the factorisation no longer preconditions: a new one
                    continue
            else:
                self._fact.solve(self.F, self.dw)
            pred = 0.0 if pt else self._predicted_decrease(c)   # judged by L only
            w.copy(trial)
            trial.axpy(-1.0, self.dw)
            step = self.norm(self.dw)
            L_new = self.lagrangian(trial, mu)
            r_new = self.F.norm()
            accept = (pt and r_new <= (1.0 if reuse else 10.0) * r_old) or (
                not pt and (L_new <= L + 1e-13 * abs(L) + 1e-300
                            or (abs(L_new - L) <= L_RESOLUTION * abs(L) and r_new < r_old)))
            log.debug("descent: %d factorisations, reuse %d, c = %.3g, |dw| = %.3e, "
                      "dL = %.3e, accept %s", facts, reuse, c, step, L_new - L, accept)
            if step <= o.newton_stol and reuse == 0:
                trial.copy(w)
                if c == 0.0:
                    trial.destroy()
                    return facts
                c, at_rest = 0.0, True   # an equilibrium: verify it with the unshifted tangent
                continue
            if not accept and not pt and reuse == 0:
                # backtrack along the same direction before a larger shift: a
                # Lagrangian costs ~1/20 of the factorisation a new shift needs
                for alpha in BACKTRACK:
                    w.copy(trial)
                    trial.axpy(-alpha, self.dw)
                    L_new = self.lagrangian(trial, mu)
                    if L_new <= L + 1e-13 * abs(L) + 1e-300:
                        accept = True
                        r_new = self.F.norm()
                        break
                if accept:
                    trial.copy(w)
                    L, r_old = L_new, r_new
                    reuse = 1
                    continue
            if not accept or step <= o.newton_stol:
                if reuse:   # the old factorisation no longer serves: a new one here
                    reuse = 0
                    continue
                c = max(4.0 * c, scale * 1e-6)
                continue
            trial.copy(w)
            good = pred > 0.0 and L - L_new >= DESCENT_GOOD_GAIN * pred
            L, at_rest = L_new, False
            if pt:
                if reuse == 0:  # switched evolution relaxation: dt = 1/c grows as r falls
                    c = min(c * max(r_new / max(r_old, 1e-300), 0.1), 1e3 * scale)
            elif reuse == 0:
                c_floor /= 3.0
                c = max(c / (DESCENT_GOOD_LOWER if good else 3.0), c_floor)
            elif good:
                # after a GMRES step only when the model was good: lowering the shift
                # after every GMRES step halved their iterations in the small snaps of a
                # level-4 run (R/h = 110) but cost the first jump 28 more factorisations
                # at level 5 (benchmarks/results/collapse_l5_ab_*.json)
                c = max(c / 3.0, c_floor)
            if c < c_min:
                c = 0.0
            r_old = r_new
            reuse = 0 if reuse >= max_reuse else reuse + 1
        trial.destroy()
        raise PathError(f"the descent at mu = {mu:.10g} did not reach a stable state in "
                        f"{o.descent_max_it} factorisations")

    def _predicted_decrease(self, c: float) -> float:
        """Decrease of the quadratic model of the Lagrangian over the step ``-dw``,
        ``F.dw - dw.J dw / 2 = (F.dw + c dw.B dw) / 2`` for ``(J + c B) dw = F``
        (``self.F`` = F(w), ``self.dw`` the step; exact for a factorised step, to the
        GMRES tolerance otherwise)."""
        bdw = self.dw.copy()
        bdw.pointwiseMult(bdw, self.bdiag)
        val = 0.5 * (self.F.dot(self.dw) + c * bdw.dot(self.dw))
        bdw.destroy()
        return float(val)

    def _shifted_krylov(self, w: PETSc.Vec, mu: float, c: float) -> bool:
        """The shifted Newton step ``(J(w) + c B) dw = F`` into ``self.dw`` by GMRES
        preconditioned with the factorisation in hand (made at an earlier state of
        the descent); ``self.F`` must hold ``F(w)``.  True when GMRES converged."""
        if self._Jk is None:
            self._Jk = self.prob.create_matrix()
        self.prob.jacobian(w, mu, self._Jk)
        self._add_shift(self._Jk, c)
        ksp = self._krylov()
        rtol, atol, dtol, max_it = ksp.getTolerances()
        ksp.setTolerances(rtol=max(rtol, DESCENT_NK_RTOL), max_it=min(max_it, DESCENT_NK_MAX_IT))
        ksp.setOperators(self._Jk)
        self.dw.set(0.0)
        try:
            ksp.solve(self.F, self.dw)
        finally:
            ksp.setTolerances(rtol=rtol, atol=atol, divtol=dtol, max_it=max_it)
        self.stats.krylov_iterations += ksp.getIterationNumber()
        return ksp.getConvergedReason() > 0

    def _feasible(self, w: PETSc.Vec, mu: float, scale: float, steps: int = 2) -> int:
        """Bring the start of a descent onto the constraints (in place); returns the
        factorisations used.  A jump starts from a state that violates them (the
        predictor, or the old state, at the new ``mu``), and there the Lagrangian is
        no merit function: the multiplier part of a shifted step grows like the
        shift times the violation, so every step raises ``L`` and a larger shift
        makes it worse.  Steps with the large shift ``c = scale`` (a short move of
        the displacements, which satisfies the linearised constraints) are taken
        without test until the constraint residual is second-order small; all with
        one factorisation, at the start (the steps barely change the tangent)."""
        g = w.duplicate()
        facts = 0
        try:
            for _ in range(steps):
                self.prob.residual(w, mu, self.F)
                self.F.copy(g)
                g.pointwiseMult(g, self.mult_mask)
                if g.norm() <= 1e-12 * max(self.F.norm(), 1e-300):
                    break
                if facts == 0:
                    # later steps are chord steps with this factorisation: with the
                    # large shift they move the state too little to change the tangent
                    self._factor(w, mu, scale)
                    facts += 1
                    self.stats.descent_iterations += 1
                self._fact.solve(self.F, self.dw)
                w.axpy(-1.0, self.dw)
        finally:
            g.destroy()
        return facts

    def _refresh_changed(self, w: PETSc.Vec) -> bool:
        before = self._version
        self._refresh(w)
        return self._version != before
