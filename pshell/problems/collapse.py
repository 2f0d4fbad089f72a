"""The volume-controlled shell with self-contact: the problem of the collapse.

State and parameter as in :class:`pshell.problems.controls.VolumeControl`
(``w = (u, mu, q)``, parameter the enclosed volume ``Vbar``, fluid pressure
``p = s q``); the energy adds the self-contact penalty ``E_c(u)`` of
:class:`pshell.shell.contact.SelfContact`:

    L(w; Vbar) = U(u) + E_c(u) + p (V(u) - Vbar) + mu . C u,
    F = dL/dw,   J = d2L/dw2   (symmetric).

Besides the protocol of :mod:`continuation`, the stable-path driver uses
:meth:`energy` (``U + E_c``) and :meth:`refresh` (the contact candidates
were renewed: the matrix pattern must be rebuilt).
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from pshell.options import ContactOptions
from pshell.problems.controls import VolumeControl
from pshell.shell.contact import SelfContact
from pshell.shell.model import ShellModel


class CollapseProblem(VolumeControl):
    """Volume control with self-contact (contact off: exactly VolumeControl)."""

    def __init__(self, model: ShellModel, contact: ContactOptions | None = None):
        super().__init__(model)
        contact = contact or ContactOptions()
        self.contact = SelfContact(model, contact) if contact.enabled else None

    def create_matrix(self) -> PETSc.Mat:
        extra = self.contact.vertex_pairs() if self.contact is not None else None
        return self.asm.create_matrix(extra)

    @property
    def pattern_version(self) -> int:
        return 0 if self.contact is None else self.contact.version

    def refresh(self, w: PETSc.Vec) -> bool:
        """Renew the contact candidates at state ``w``; True when the matrix
        pattern changed (on every rank)."""
        if self.contact is None:
            return False
        return self.contact.update(self.asm.local_displacement(w))

    def residual(self, w: PETSc.Vec, mu: float, out: PETSc.Vec) -> None:
        super().residual(w, mu, out)
        if self.contact is not None:
            self.contact.add_residual(self.asm.local_displacement(w), out)

    def jacobian(self, w: PETSc.Vec, mu: float, J: PETSc.Mat) -> None:
        super().jacobian(w, mu, J)
        if self.contact is not None:
            self.contact.add_tangent(self.asm.local_displacement(w), J)

    def energy(self, w: PETSc.Vec, mu: float) -> float:
        """Stored energy ``U + E_c`` (membrane, bending and contact; E R^3)."""
        u_local, _f, _g, um, ub, _vol = self._terms(w)
        ec = 0.0 if self.contact is None else self.contact.state(u_local).energy
        return float(um + ub + ec)

    def solve_at(self, w: PETSc.Vec, mu: float, tol: float = 1e-9,
                 max_it: int = 40, prefix: str = "resolve_") -> tuple[int, int]:
        """Newton at fixed volume ``mu`` from ``w`` (in place), the contact
        candidates renewed every iteration; returns (iterations, stability index
        of the converged state).  Convergence: weighted norm of the correction
        below ``tol``; raises RuntimeError when it is not reached."""
        import math

        from stability.inertia import Factorization

        F, dw = self.create_vec(), self.create_vec()
        J = fact = None
        version = None
        nrm = math.inf
        try:
            for it in range(1, max_it + 1):
                self.refresh(w)
                if J is None or self.pattern_version != version:
                    for obj in (fact, J):
                        if obj is not None:
                            obj.destroy()
                    J, fact, version = self.create_matrix(), None, self.pattern_version
                self.residual(w, mu, F)
                self.jacobian(w, mu, J)
                if fact is None:
                    fact = Factorization(J, prefix)
                else:
                    fact.refactor(J)
                fact.solve(F, dw)
                w.axpy(-1.0, dw)
                nrm = math.sqrt(max(self.inner(dw, dw), 0.0))
                if nrm < tol:
                    self.jacobian(w, mu, J)
                    fact.refactor(J)
                    return it, fact.inertia().index(self.n_constraints)
                if not math.isfinite(nrm):
                    break
        finally:
            for obj in (fact, J, F, dw):
                if obj is not None:
                    obj.destroy()
        raise RuntimeError(f"Newton did not converge in {max_it} iterations "
                           f"(last correction {nrm:.3g})")

    def state_from_limit(self, disp: np.ndarray) -> PETSc.Vec:
        """The state whose limit-surface displacements are ``disp`` (original vertex
        order, ``(n_vertices, 3)``, e.g. a saved shape), with zero pressure and
        multipliers: control-point displacements from the sparse limit (Loop)
        evaluation ``L u = disp``.  Serial only (``L`` is then square)."""
        import scipy.sparse.linalg as spla

        loc = self.model.local
        own = loc.owned_vertices
        L = self.model.limit_rows.tocsc()
        if L.shape[0] != L.shape[1] or L.shape[0] != loc.n_vertices_global:
            raise ValueError("state_from_limit works on one rank (the limit map is inverted "
                             "serially)")
        u_nat = np.empty_like(disp)
        u_nat[loc.vertex_gid[own]] = spla.splu(L).solve(disp[loc.vertex_gid[own]])
        return self.scatter_natural(np.concatenate([u_nat.reshape(-1),
                                                    np.zeros(self.n_extra)]))

    def observe(self, w: PETSc.Vec, mu: float) -> dict[str, float]:
        out = super().observe(w, mu)
        h = self.model.shell.thickness
        if self.contact is None:
            out.update(energy_contact=0.0, contact_area=0.0, min_gap_over_h=np.inf,
                       n_contact_pairs=0)
            return out
        st = self.contact.state(self.asm.local_displacement(w))
        out.update(energy_contact=st.energy, contact_area=st.area,
                   min_gap_over_h=st.min_distance / h, n_contact_pairs=st.n_active)
        return out
