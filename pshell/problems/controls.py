"""Pressure- and volume-controlled shell problems (the problem protocol).

Total potential of the shell under external pressure ``p`` (positive
inward): ``Pi(u) = U(u) + p V(u)``, conservative, so the tangent is
symmetric.  The six rigid-body modes are removed with Lagrange multipliers
``mu`` for ``C u = 0``: zero mean translation and zero mean infinitesimal
rotation ``sum_a X_a x u_a`` of the control points.  These constraints do
no work on a self-equilibrated load, so the shell is not stressed by them
(the multipliers vanish at equilibrium).

* :class:`PressureControl`: state ``w = (u, mu)``, parameter ``p``;
  ``F = (dU + p dV + C^T mu, C u)``, ``J = [[K + p H_V, C^T], [C, 0]]``.
* :class:`VolumeControl`: state ``w = (u, mu, q)``, parameter the enclosed
  volume ``Vbar``; the fluid pressure ``p = s q`` (scale ``s = E h``) is the
  multiplier of ``s (V(u) - Vbar) = 0``:
  ``F = (dU + p dV + C^T mu, C u, s (V - Vbar))``,
  ``J = [[K + p H_V, C^T, s dV], [C, 0, 0], [s dV^T, 0, 0]]``.

Rows of the constraints are scaled by ``alpha = E h`` so that border and
stiffness entries are of comparable size for the LDL^T pivoting.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from pshell.shell.assembly import ShellAssembler
from pshell.shell.model import ShellModel, radial_displacement

N_RIGID = 6

#: the keys of :meth:`_ShellProblem.observe` (both controls): what a continuation can be
#: stopped on (``continuation.target``, checked by :mod:`pshell.config`)
OBSERVABLES = ("pressure", "volume", "dV_over_V0", "energy_membrane", "energy_bending",
               "w_mean", "w_min", "w_max", "rigid_multiplier_norm")


class _ShellProblem:
    """Common part: assembler, rigid-body constraints, diagnostics."""

    n_extra = N_RIGID

    def __init__(self, model: ShellModel):
        self.model = model
        self.asm = ShellAssembler(model.local, model.tables, model.qd, self.n_extra)
        self.alpha = model.shell.E * model.shell.thickness
        self.C = self._rigid_rows()
        self._last_terms = None
        self.V0 = model.reference_volume

    # protocol ---------------------------------------------------------
    @property
    def n_constraints(self) -> int:
        return self.n_extra

    def create_vec(self) -> PETSc.Vec:
        return self.asm.create_vec()

    def create_matrix(self) -> PETSc.Mat:
        return self.asm.create_matrix()

    # partition-independent state -----------------------------------------
    def _natural_index(self) -> np.ndarray:
        """Original (serial) vertex numbers of this rank's owned displacement block,
        in the block's order (owned vertices sorted by PETSc global number)."""
        loc = self.model.local
        own = loc.owned_vertices
        return loc.vertex_gid[own][np.argsort(loc.vertex_global[own])]

    def gather_natural(self, w: PETSc.Vec) -> np.ndarray | None:
        """``w`` in the original vertex order on rank 0 (None elsewhere):
        ``3 n_vertices`` displacement entries, then the border entries.  The
        distribution of a mesh is not reproducible from run to run, so a state
        kept across runs (a checkpoint) is kept in this order."""
        from pshell.shell.distributed import gather_natural

        loc = self.model.local
        own = loc.owned_vertices
        arr = w.getArray(readonly=True)
        sl = self.asm.owned_displacement_slice()
        vals = np.zeros((loc.points.shape[0], 3))
        vals[np.flatnonzero(own)[np.argsort(loc.vertex_global[own])]] = arr[sl].reshape(-1, 3)
        u = gather_natural(loc, vals)
        # the border entries live on the last rank
        mpi = w.getComm().tompi4py()
        parts = mpi.gather(arr[sl.stop:].copy() if self.asm.is_last else None, root=0)
        if u is None:
            return None
        return np.concatenate([u.reshape(-1), parts[-1]])

    def scatter_natural(self, arr: np.ndarray | None) -> PETSc.Vec:
        """A new state vector from :meth:`gather_natural`'s array (given on rank 0)."""
        w = self.create_vec()
        mpi = w.getComm().tompi4py()
        arr = mpi.bcast(arr, root=0)
        n = self.model.local.n_vertices_global
        if arr.size != 3 * n + self.n_extra:
            raise ValueError(f"a state of {arr.size} entries does not fit {3 * n} displacement "
                             f"and {self.n_extra} border entries")
        out = w.getArray()
        sl = self.asm.owned_displacement_slice()
        out[sl] = arr[:3 * n].reshape(n, 3)[self._natural_index()].reshape(-1)
        if self.asm.is_last:
            out[sl.stop:] = arr[3 * n:]
        return w

    @property
    def p_ref(self) -> float:
        """Reference pressure: the classical buckling pressure p_ci."""
        return self.model.shell.material.p_classical(self.model.shell.slenderness)

    def weights(self, out: PETSc.Vec) -> None:
        """Arc-length weights: the root-mean-square control-point displacement
        in units of h (``1 / (n_vertices h^2)``, so that step sizes do not
        depend on the mesh); the rigid multipliers not at all (they vanish on
        every equilibrium)."""
        out.set(0.0)
        n = self.model.local.n_vertices_global
        out.getArray()[self.asm.owned_displacement_slice()] = 1.0 / (
            n * self.model.shell.thickness**2)

    def inner(self, a: PETSc.Vec, b: PETSc.Vec) -> float:
        """Weighted inner product ``sum_i W_i a_i b_i`` (see :meth:`weights`)."""
        W = self.create_vec()
        self.weights(W)
        W.pointwiseMult(W, a)
        out = W.dot(b)
        W.destroy()
        return float(out)

    def stability_b(self) -> PETSc.Mat:
        """``B = diag(1 on displacement rows, 0 on multiplier rows)``."""
        n_owned = self.asm.n_owned
        size = (n_owned, self.asm.n_global)
        B = PETSc.Mat().createAIJ((size, size), comm=self.model.comm)
        B.setPreallocationNNZ((1, 0))
        r0, _r1 = B.getOwnershipRange()
        diag = np.zeros(n_owned)
        diag[self.asm.owned_displacement_slice()] = 1.0
        rows = np.arange(r0, r0 + n_owned, dtype=PETSc.IntType)
        B.setValuesCSR(np.arange(n_owned + 1, dtype=PETSc.IntType), rows, diag)
        B.assemble()
        return B

    # helpers ----------------------------------------------------------
    def _rigid_rows(self) -> np.ndarray:
        """Rows of ``alpha * C`` (6, owned displacement dofs), unit-normalised."""
        loc = self.model.local
        X = loc.points[loc.owned_vertices]
        rows = np.zeros((N_RIGID, X.shape[0], 3))
        for k in range(3):
            rows[k, :, k] = 1.0
            e = np.zeros(3)
            e[k] = 1.0
            rows[3 + k] = np.cross(e, X)
        rows = rows.reshape(N_RIGID, -1)
        norms = self.model.comm.tompi4py().allreduce((rows**2).sum(axis=1))
        return self.alpha * rows / np.sqrt(norms)[:, None]

    def split(self, w: PETSc.Vec):
        """Owned displacement dofs and the border unknowns (on every rank)."""
        arr = w.getArray(readonly=True)
        sl = self.asm.owned_displacement_slice()
        mpi = self.model.comm.tompi4py()
        extra = arr[sl.stop:] if self.asm.is_last else None
        extra = mpi.bcast(None if extra is None else np.array(extra), root=mpi.size - 1)
        return arr[sl], extra

    def _terms(self, w: PETSc.Vec):
        u_local = self.asm.local_displacement(w)
        return (u_local,) + self.asm.shell_terms(u_local)

    def _fill(self, out: PETSc.Vec, f_local, u_owned, mu, extra_tail=()):
        out.set(0.0)
        self.asm.add_local(out, f_local)
        arr = out.getArray()
        sl = self.asm.owned_displacement_slice()
        arr[sl] += self.C.T @ mu
        cu = self.model.comm.tompi4py().allreduce(self.C @ u_owned)
        if self.asm.is_last:
            arr[sl.stop:sl.stop + N_RIGID] = cu
            for k, v in enumerate(extra_tail):
                arr[sl.stop + N_RIGID + k] = v

    def observe(self, w: PETSc.Vec, mu: float) -> dict[str, float]:
        """Scalar diagnostics of state ``w`` at parameter ``mu`` (keys: :data:`OBSERVABLES`)."""
        u_local, _f, _g, um, ub, vol = self._terms(w)
        p = self.pressure(w, mu)
        out = {"pressure": p, "volume": vol, "dV_over_V0": (self.V0 - vol) / self.V0,
               "energy_membrane": um, "energy_bending": ub}
        out.update(radial_displacement(self.model, u_local))
        _u, extra = self.split(w)
        out["rigid_multiplier_norm"] = float(np.linalg.norm(extra[:N_RIGID]))
        return out


class PressureControl(_ShellProblem):
    """External pressure ``p`` is the parameter."""

    n_extra = N_RIGID
    parameter_name = "pressure"

    @property
    def mu_scale(self) -> float:
        return self.p_ref

    def pressure(self, w: PETSc.Vec, mu: float) -> float:
        return float(mu)

    def residual(self, w: PETSc.Vec, mu: float, out: PETSc.Vec) -> None:
        u_local, f, g, _um, _ub, _v = self._terms(w)
        u_owned, extra = self.split(w)
        self._fill(out, f + mu * g, u_owned, extra[:N_RIGID])

    def jacobian(self, w: PETSc.Vec, mu: float, J: PETSc.Mat) -> None:
        u_local = self.asm.local_displacement(w)
        border = [(k, self.C[k]) for k in range(N_RIGID)]
        self.asm.assemble_tangent(J, u_local, mu, border)

    def dF_dmu(self, w: PETSc.Vec, mu: float, out: PETSc.Vec) -> None:
        _u, _f, g, *_ = self._terms(w)
        out.set(0.0)
        self.asm.add_local(out, g)


class VolumeControl(_ShellProblem):
    """Enclosed volume ``Vbar`` is the parameter; the pressure is a multiplier."""

    n_extra = N_RIGID + 1
    parameter_name = "volume"

    def __init__(self, model: ShellModel):
        super().__init__(model)
        self.s = self.alpha

    @property
    def mu_scale(self) -> float:
        """Volume unit of the arc length: ``V0 h / R`` (the removed volume at
        the classical pressure is about ``1.27 V0 h / R``)."""
        return self.V0 * self.model.shell.thickness

    def weights(self, out: PETSc.Vec) -> None:
        """As for pressure control, and the fluid pressure ``p = s q`` in units
        of ``p_ci``."""
        super().weights(out)
        arr = out.getArray()  # on every rank: PETSc's cached norms follow the state
        if self.asm.is_last:
            arr[self.asm.owned_displacement_slice().stop + N_RIGID] = (self.s / self.p_ref) ** 2

    def pressure(self, w: PETSc.Vec, mu: float) -> float:
        _u, extra = self.split(w)
        return float(self.s * extra[N_RIGID])

    def residual(self, w: PETSc.Vec, mu: float, out: PETSc.Vec) -> None:
        u_local, f, g, _um, _ub, vol = self._terms(w)
        u_owned, extra = self.split(w)
        p = self.s * extra[N_RIGID]
        self._fill(out, f + p * g, u_owned, extra[:N_RIGID],
                   extra_tail=(self.s * (vol - mu),))

    def jacobian(self, w: PETSc.Vec, mu: float, J: PETSc.Mat) -> None:
        u_local, _f, g, *_ = self._terms(w)
        _u, extra = self.split(w)
        p = self.s * extra[N_RIGID]
        gv = self.asm.create_vec()
        self.asm.add_local(gv, g)
        sl = self.asm.owned_displacement_slice()
        g_owned = gv.getArray(readonly=True)[sl].copy()
        gv.destroy()
        border = [(k, self.C[k]) for k in range(N_RIGID)] + [(N_RIGID, self.s * g_owned)]
        self.asm.assemble_tangent(J, u_local, p, border)

    def dF_dmu(self, w: PETSc.Vec, mu: float, out: PETSc.Vec) -> None:
        out.set(0.0)
        arr = out.getArray()  # on every rank: PETSc's cached norms follow the state
        if self.asm.is_last:
            arr[self.asm.owned_displacement_slice().stop + N_RIGID] = -self.s
