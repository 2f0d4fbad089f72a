"""Self-contact of the mid-surface: a smooth penalty between far-apart surface points.

The limit surface is sampled at the quadrature points ``x_i`` of the owned
cells, each carrying its reference area ``w_i`` (``|A_1 x A_2|`` times the
quadrature weight).  Two samples interact when they are far apart on the
shell, ``|X_i - X_j| > r_ex`` in the reference configuration, and closer than
the contact range ``delta`` now.  The energy is the double sum

    E_c = sum_{i<j} w_i w_j phi(|x_i - x_j|),
    phi(r) = k (delta - r)^3 / r   for r < delta,   0 beyond,

which is C^2 at ``r = delta`` (phi, phi', phi'' vanish there).  As a quadrature
of ``1/2 int int phi dA dA'`` it gives, between two parallel sheets at gap
``g``, the pressure ``P(g) = 2 pi g phi(g) = 2 pi k (delta - g)^3``: zero at
``g = delta``, rising smoothly, ``2 pi k delta^3`` at contact.

Choices (the defaults of :class:`pshell.options.ContactOptions`):

* ``delta = max(h, range_factor * s)``, ``s = sqrt(A / n_samples)`` the sample
  spacing: mid-surfaces closer than the thickness ``h`` (each face offset by
  ``h/2``) interpenetrate, and a point-pair quadrature of a sheet potential
  is only smooth when its range covers a few samples, so on coarse meshes the
  contact is felt from ``delta > h`` on (recorded as ``contact_range``).
* ``k = stiffness * p_ci / (2 pi delta^3)``: the sheets carry a contact
  pressure ``p_ci`` at ``g = delta (1 - stiffness^(-1/3))`` (0.9 delta for the
  default 1000).  ``p_ci = 4 sqrt(D C) / R^2`` is the shell's own pressure
  scale from its bending (``D = E h^3 / 12(1 - nu^2)``) and membrane
  (``C = E h``) stiffness, so the penalty is stiff against the loads that
  press the sheets together and no stiffer.
* ``r_ex = exclusion * delta``: neighbours on the shell never interact.

The search gathers the current sample positions on every rank and builds a
KD-tree (scipy ``cKDTree``, O(n log n); 245,760 samples at level 6).  It
keeps *candidate* pairs within ``(1 + margin) delta``; the tangent's nonzero
pattern admits the couplings of all candidates and is rebuilt only when a
pair comes within ``(1 + margin/2) delta`` that is not a candidate
(:meth:`SelfContact.update`).  That check is skipped while no sample has moved
by more than half the slack that its last search left (Verlet lists): a pair
that was no candidate and farther apart than ``d`` then cannot have come within
``r1 = (1 + margin/2) delta`` before a sample moved by ``(d - r1) / 2``, so the
skip gives what the search would.  Within a Newton solve or a descent the
samples move by a small fraction of ``delta``, and the search (a tenth of a
ridge snap's time at level 4) is made once.  Each rank evaluates the candidate
pairs whose first sample it owns; sums over ranks differ from serial ones by
round-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from petsc4py import PETSc
from scipy.spatial import cKDTree

from pshell.options import ContactOptions


def _allgather_rows(mpi, a: np.ndarray) -> np.ndarray:
    """Concatenate the rows of ``a`` over ranks (rank order) on every rank."""
    parts = mpi.allgather(np.ascontiguousarray(a))
    return np.concatenate(parts, axis=0)


def phi_derivatives(r: np.ndarray, delta: float, k: float):
    """``phi(r)``, ``phi'(r)``, ``phi''(r)`` of ``k (delta - r)^3 / r`` (0 beyond delta)."""
    a = np.clip(delta - r, 0.0, None)
    inv = 1.0 / r
    f = k * a**3 * inv
    f1 = -k * (3.0 * a**2 * inv + a**3 * inv**2)
    f2 = k * (6.0 * a * inv + 6.0 * a**2 * inv**2 + 2.0 * a**3 * inv**3)
    return f, f1, f2


@dataclass(frozen=True)
class ContactState:
    """Per-state contact diagnostics (summed over ranks)."""

    energy: float
    area: float          # reference area of the samples with an active pair
    min_distance: float  # smallest distance of a candidate pair (inf: none)
    n_active: int        # pairs closer than delta


class SelfContact:
    """Self-contact penalty of a distributed shell (see the module docstring).

    Parameters
    ----------
    model
        The :class:`pshell.shell.model.ShellModel`.
    options
        :class:`pshell.options.ContactOptions`.
    """

    def __init__(self, model, options: ContactOptions):
        self.options = options
        loc, t = model.local, model.tables
        self.mpi = model.comm.tompi4py()
        n_local = loc.points.shape[0]
        S = t.evaluation_matrix(n_local).tocsr()
        S.sum_duplicates()
        # columns: PETSc global vertex numbers (the dof layout 3 g + i)
        self.S_local = S
        geo0 = t.evaluate(loc.points)
        area = (np.linalg.norm(np.cross(geo0[:, :, 1], geo0[:, :, 2]), axis=-1)
                * t.weights[None, :]).reshape(-1)
        Sg = sp.csr_matrix((S.data, loc.vertex_global[S.indices], S.indptr),
                           shape=(S.shape[0], loc.n_vertices_global))
        counts = self.mpi.allgather(S.shape[0])
        self.offset = int(np.sum(counts[:self.mpi.rank]))
        self.n_mine = S.shape[0]
        self.S_all = sp.vstack([sp.csr_matrix(
            (d, i, p), shape=(c, loc.n_vertices_global)) for (d, i, p), c in zip(
                self.mpi.allgather((Sg.data, Sg.indices, Sg.indptr)), counts,
                strict=True)]).tocsr()
        self.w = _allgather_rows(self.mpi, area)
        self.X = _allgather_rows(self.mpi, geo0[:, :, 0].reshape(-1, 3))
        h = model.shell.thickness
        spacing = math.sqrt(self.w.sum() / self.w.size)
        self.spacing = spacing
        self.delta = max(h, options.range_factor * spacing)
        self.r_exclusion = options.exclusion * self.delta
        p_ci = model.shell.material.p_classical(model.shell.slenderness)
        self.k = options.stiffness * p_ci / (2.0 * math.pi * self.delta**3)
        self._Xlocal = loc.points
        self.pairs = np.zeros((0, 2), dtype=np.int64)   # candidates, first sample mine
        self.version = 0
        self._x_ref: np.ndarray | None = None   # positions at the last search
        self._slack = 0.0       # a sample may move by less than this without a search
        self.searches = 0       # searches made (the checks that were not skipped)

    # ------------------------------------------------------------ positions
    def positions(self, u_local: np.ndarray) -> np.ndarray:
        """Current positions of all samples (every rank), ``(n_samples, 3)``."""
        return _allgather_rows(self.mpi, self.S_local @ (self._Xlocal + u_local))

    def _search(self, x: np.ndarray, radius: float) -> np.ndarray:
        """Pairs ``(i, j)``, ``i < j``, closer than ``radius`` now and farther
        than ``r_exclusion`` in the reference configuration."""
        pairs = cKDTree(x).query_pairs(radius, output_type="ndarray").astype(np.int64)
        if pairs.size == 0:
            return np.zeros((0, 2), dtype=np.int64)
        d_ref = np.linalg.norm(self.X[pairs[:, 0]] - self.X[pairs[:, 1]], axis=1)
        pairs = pairs[d_ref > self.r_exclusion]
        order = np.lexsort((pairs[:, 1], pairs[:, 0]))
        return pairs[order]

    def update(self, u_local: np.ndarray) -> bool:
        """Refresh the candidate pairs if a pair within ``r1 = (1 + margin/2) delta``
        is missing from them; returns True (on every rank) when they changed,
        i.e. when the matrix pattern must be rebuilt.

        The search covers ``r2 = (1 + margin) delta``: the non-candidate pairs it
        finds, all farther than ``r1``, give the slack ``(d_min - r1) / 2`` (at
        most ``(r2 - r1) / 2``) by which every sample may move before the next
        search (the positions are the same on every rank, so is the skip)."""
        x = self.positions(u_local)
        if (self._x_ref is not None
                and np.einsum("ij,ij->i", x - self._x_ref, x - self._x_ref).max()
                < self._slack**2):
            return False
        self.searches += 1
        r1 = (1.0 + 0.5 * self.options.margin) * self.delta
        r2 = (1.0 + self.options.margin) * self.delta
        near = self._search(x, r2)
        mine = near[(near[:, 0] >= self.offset) & (near[:, 0] < self.offset + self.n_mine)]
        dist = np.linalg.norm(x[mine[:, 0]] - x[mine[:, 1]], axis=1)
        key_c = self.pairs[:, 0] * self.w.size + self.pairs[:, 1]
        other = ~np.isin(mine[:, 0] * self.w.size + mine[:, 1], key_c)
        missing = bool((dist[other] <= r1).any())
        self._x_ref = x
        if not self.mpi.allreduce(missing, op=_lor()):
            d_min = self.mpi.allreduce(float(dist[other].min()) if other.any() else r2,
                                       op=_min())
            self._slack = 0.5 * (min(d_min, r2) - r1)
            return False
        self.pairs = mine
        self._slack = 0.5 * (r2 - r1)
        self.version += 1
        return True

    def set_pairs(self, pairs: np.ndarray) -> None:
        """Restore candidate pairs (all ranks' pairs; this rank keeps its own)."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        sel = (pairs[:, 0] >= self.offset) & (pairs[:, 0] < self.offset + self.n_mine)
        self.pairs = pairs[sel]
        self._x_ref = None
        self.version += 1

    def all_pairs(self) -> np.ndarray:
        """Candidate pairs of every rank (on every rank)."""
        return _allgather_rows(self.mpi, self.pairs)

    # ------------------------------------------------------------ pattern
    def vertex_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Global vertex pairs ``(a, b)`` (both orders) that the candidate pairs couple."""
        if self.pairs.size == 0:
            e = np.zeros(0, dtype=np.int64)
            return e, e
        Pi = self.S_all[self.pairs[:, 0]]
        Pj = self.S_all[self.pairs[:, 1]]
        Pi.data[:] = 1.0
        Pj.data[:] = 1.0
        M = (Pi.T @ Pj).tocoo()
        rows = np.concatenate([M.row, M.col]).astype(np.int64)
        cols = np.concatenate([M.col, M.row]).astype(np.int64)
        return rows, cols

    # ------------------------------------------------------------ evaluation
    def _active(self, x: np.ndarray):
        p = self.pairs
        d = x[p[:, 0]] - x[p[:, 1]]
        r = np.linalg.norm(d, axis=1)
        act = r < self.delta
        return p[act], d[act], r[act], (r.min() if r.size else math.inf)

    def state(self, u_local: np.ndarray) -> ContactState:
        """Energy, contact area, smallest candidate distance and active pairs."""
        x = self.positions(u_local)
        p, _d, r, rmin = self._active(x)
        f, _f1, _f2 = phi_derivatives(r, self.delta, self.k)
        energy = float((self.w[p[:, 0]] * self.w[p[:, 1]] * f).sum())
        from mpi4py import MPI

        touched = np.zeros(self.w.size, dtype=np.int8)
        touched[p.ravel()] = 1
        self.mpi.Allreduce(MPI.IN_PLACE, touched, op=MPI.MAX)
        touched = touched.astype(bool)

        return ContactState(
            energy=float(self.mpi.allreduce(energy)),
            area=float(self.w[touched].sum()),
            min_distance=float(self.mpi.allreduce(rmin, op=MPI.MIN)),
            n_active=int(self.mpi.allreduce(len(r))))

    def add_residual(self, u_local: np.ndarray, out: PETSc.Vec) -> float:
        """``out += dE_c/du`` (global Vec, assembled here); returns ``E_c`` (all ranks)."""
        x = self.positions(u_local)
        p, d, r, _ = self._active(x)
        f, f1, _f2 = phi_derivatives(r, self.delta, self.k)
        c = self.w[p[:, 0]] * self.w[p[:, 1]]
        energy = float((c * f).sum())
        if r.size:
            force = (c * f1 / r)[:, None] * d
            ids, inv = np.unique(p.ravel(), return_inverse=True)
            g = np.zeros((ids.size, 3))
            np.add.at(g, inv.reshape(-1, 2)[:, 0], force)
            np.add.at(g, inv.reshape(-1, 2)[:, 1], -force)
            fv = (self.S_all[ids].T @ g)
            rows = np.nonzero(np.abs(fv).sum(axis=1))[0]
            dofs = (3 * rows[:, None] + np.arange(3)[None, :]).reshape(-1)
            out.setValues(dofs.astype(PETSc.IntType), fv[rows].reshape(-1),
                          addv=PETSc.InsertMode.ADD)
        out.assemblyBegin()
        out.assemblyEnd()
        return float(self.mpi.allreduce(energy))

    def add_tangent(self, u_local: np.ndarray, A: PETSc.Mat) -> None:
        """``A += d2E_c/du2`` (exact, symmetric) and assemble ``A``."""
        x = self.positions(u_local)
        p, d, r, _ = self._active(x)
        if r.size:
            _f, f1, f2 = phi_derivatives(r, self.delta, self.k)
            c = self.w[p[:, 0]] * self.w[p[:, 1]]
            n = d / r[:, None]
            nn = n[:, :, None] * n[:, None, :]
            H = (c * f2)[:, None, None] * nn + (c * f1 / r)[:, None, None] * (
                np.eye(3)[None] - nn)
            ids, inv = np.unique(p.ravel(), return_inverse=True)
            inv = inv.reshape(-1, 2)
            m = ids.size
            # blocks (i,i) and (j,j) get +H, (i,j) and (j,i) get -H
            bi = np.concatenate([inv[:, 0], inv[:, 1], inv[:, 0], inv[:, 1]])
            bj = np.concatenate([inv[:, 0], inv[:, 1], inv[:, 1], inv[:, 0]])
            blocks = np.concatenate([H, H, -H, -H])
            rr = (3 * bi[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
            cc = (3 * bj[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
            Hs = sp.csr_matrix((blocks.reshape(-1), (rr.reshape(-1), cc.reshape(-1))),
                               shape=(3 * m, 3 * m))
            S3 = sp.kron(self.S_all[ids], sp.identity(3), format="csr")
            Jc = (S3.T @ Hs @ S3).tocsr()
            Jc.sum_duplicates()
            rows = np.nonzero(np.diff(Jc.indptr))[0]
            sub = Jc[rows]
            A.setValuesIJV(sub.indptr.astype(PETSc.IntType), sub.indices.astype(PETSc.IntType),
                           sub.data, addv=PETSc.InsertMode.ADD,
                           rowmap=rows.astype(PETSc.IntType))
        A.assemble()


def _lor():
    from mpi4py import MPI

    return MPI.LOR


def _min():
    from mpi4py import MPI

    return MPI.MIN


def brute_force_min_gap(X: np.ndarray, x: np.ndarray, exclusion: float,
                        chunk: int = 512) -> float:
    """Smallest ``|x_a - x_b|`` over point pairs with ``|X_a - X_b| > exclusion``.

    An independent check of the contact search: plain pairwise distances in
    chunks of rows ``a`` against the columns ``b >= a`` (each pair once: O(n^2 / 2)
    work, O(chunk n) memory), no tree.  ``X``, ``x``: reference and current
    points, ``(n, 3)``.  NaN when a current point is not finite (a broken state must
    not read as "no contact").
    """
    if not np.isfinite(x).all():
        return math.nan
    best = math.inf
    n = x.shape[0]
    sq, SQ = (x**2).sum(1), (X**2).sum(1)
    for a in range(0, n, chunk):
        rows, cols = slice(a, a + chunk), slice(a, None)
        far = SQ[rows, None] + SQ[None, cols] - 2.0 * (X[rows] @ X[cols].T) > exclusion**2
        d2 = sq[rows, None] + sq[None, cols] - 2.0 * (x[rows] @ x[cols].T)
        best = min(best, float(np.min(d2, where=far, initial=math.inf)))
    return math.sqrt(max(best, 0.0)) if best < math.inf else math.inf
