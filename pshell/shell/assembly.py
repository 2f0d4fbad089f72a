"""Parallel assembly of shell residuals and tangents into PETSc objects.

Global layout: the displacement of global vertex ``g`` is dofs ``3g .. 3g+2``
(vertices numbered contiguously by owner rank); ``n_extra`` border unknowns
(Lagrange multipliers, the fluid pressure) follow at ``3 n_vertices + k`` and
are owned by the last rank.

Each rank assembles only its owned cells.  Element contributions go, inside
the numba kernels, straight into a local CSR matrix over the rank's (owned
and ghost) vertices, whose structure and scatter map are built once; rows of
ghost vertices reach their owners through PETSc (``ADD_VALUES``).  The global
matrix is preallocated exactly: the pattern of rows owned here but touched by
other ranks' cells is exchanged once at set-up.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from pshell.shell import kernels
from pshell.shell.distributed import LocalMesh
from pshell.shell.patches import PatchTables


def _vertex_pattern(tables: PatchTables, n_local: int):
    """Vertex-level CSR of the local tangent and the element scatter map.

    Returns ``vrowptr`` (n_local+1,), ``vcols`` (nnz,) and ``blockpos``
    (ne, nmax, nmax) with the CSR position of each patch vertex pair
    (padding entries point at 0 and are never used by the kernels).
    """
    ne, nmax = tables.patches.shape
    valid = np.arange(nmax)[None, :] < tables.size[:, None]
    pair = (valid[:, :, None] & valid[:, None, :]).reshape(-1)
    rows = np.broadcast_to(tables.patches[:, :, None], (ne, nmax, nmax)).reshape(-1)
    cols = np.broadcast_to(tables.patches[:, None, :], (ne, nmax, nmax)).reshape(-1)
    key = rows[pair].astype(np.int64) * n_local + cols[pair]
    ukey, inv = np.unique(key, return_inverse=True)
    vrows = ukey // n_local
    vcols = ukey % n_local
    vrowptr = np.zeros(n_local + 1, dtype=np.int64)
    vrowptr[1:] = np.cumsum(np.bincount(vrows, minlength=n_local))
    blockpos = np.zeros(ne * nmax * nmax, dtype=np.int64)
    blockpos[pair] = inv
    return vrowptr, vcols, blockpos.reshape(ne, nmax, nmax)


def _expand_dofs(vrowptr: np.ndarray, vcols: np.ndarray, col_map: np.ndarray,
                 extra_cols: np.ndarray | None = None):
    """Dof-level CSR (3x3 blocks) of a vertex CSR, columns mapped by ``col_map``.

    Row ``3a+i`` holds ``3 col_map[b] + j`` for each vertex column ``b`` of row
    ``a`` (then ``extra_cols``).  Returns ``(indptr, indices)``.
    """
    nrow = vrowptr.size - 1
    rowlen = np.diff(vrowptr)
    nextra = 0 if extra_cols is None else extra_cols.size
    lens = np.repeat(3 * rowlen + nextra, 3)
    indptr = np.zeros(3 * nrow + 1, dtype=np.int64)
    indptr[1:] = np.cumsum(lens)
    c3 = (3 * col_map[vcols][:, None] + np.arange(3)[None, :]).reshape(-1)
    # Entries of vertex row a: c3[3*vrowptr[a] : 3*vrowptr[a+1]], once per dof row.
    row_of = np.repeat(np.arange(nrow), 3 * rowlen)
    pos_in_row = np.arange(c3.size) - 3 * vrowptr[row_of]
    indices = np.empty(indptr[-1], dtype=np.int64)
    for i in range(3):
        indices[indptr[3 * row_of + i] + pos_in_row] = c3
        if nextra:
            start = indptr[3 * np.arange(nrow) + i] + 3 * rowlen
            indices[start[:, None] + np.arange(nextra)[None, :]] = extra_cols[None, :]
    return indptr, indices


class ShellAssembler:
    """Residual and tangent assembly of ``U + p V`` over the owned cells.

    Parameters
    ----------
    local
        This rank's part of the mesh.
    tables
        Patches of the owned cells (local vertex indices).
    qd
        Reference quadrature data of the owned cells
        (:func:`pshell.shell.geometry.quadrature_data`).
    n_extra
        Number of border unknowns after the displacements.
    """

    def __init__(self, local: LocalMesh, tables: PatchTables, qd: np.ndarray,
                 n_extra: int):
        self.local = local
        self.tables = tables
        self.qd = np.ascontiguousarray(qd)
        self.comm = local.comm
        mpi = self.comm.tompi4py()
        self.n_extra = int(n_extra)
        self.n_disp = 3 * local.n_vertices_global
        self.n_global = self.n_disp + self.n_extra
        self.is_last = mpi.rank == mpi.size - 1
        v_start, v_end = local.vertex_range
        self.v_start, self.v_end = v_start, v_end
        self.row_start = 3 * v_start
        self.n_owned = 3 * (v_end - v_start) + (self.n_extra if self.is_last else 0)
        nl = local.points.shape[0]
        self.n_local_vertices = nl
        l2g = (3 * local.vertex_global[:, None] + np.arange(3)[None, :]).reshape(-1)
        self.l2g = l2g.astype(PETSc.IntType)
        self.lgmap = PETSc.LGMap().create(self.l2g, comm=self.comm)
        self.vrowptr, self.vcols, self.blockpos = _vertex_pattern(tables, nl)
        self.indptr, self.indices = _expand_dofs(self.vrowptr, self.vcols, np.arange(nl))
        self.indptr = self.indptr.astype(PETSc.IntType)
        self.indices = self.indices.astype(PETSc.IntType)
        self._vals = np.zeros(self.indices.size)
        self._X = local.points.copy()
        vec = self.create_vec()
        is_from = PETSc.IS().createGeneral(self.l2g, comm=self.comm)
        self._xloc = PETSc.Vec().createSeq(3 * nl, comm=PETSc.COMM_SELF)
        self.scatter = PETSc.Scatter().create(vec, is_from, self._xloc, None)
        vec.destroy()

    # ------------------------------------------------------------------ layout
    def create_vec(self) -> PETSc.Vec:
        v = PETSc.Vec().createMPI((self.n_owned, self.n_global), comm=self.comm)
        v.set(0.0)
        return v

    def owned_displacement_slice(self) -> slice:
        """Slice of the owned part of a global Vec holding displacements."""
        return slice(0, 3 * (self.v_end - self.v_start))

    def local_displacement(self, w: PETSc.Vec) -> np.ndarray:
        """Displacements of all local (owned and ghost) vertices, (nv, 3)."""
        self.scatter.scatter(w, self._xloc, addv=PETSc.InsertMode.INSERT,
                             mode=PETSc.ScatterMode.FORWARD)
        return self._xloc.getArray(readonly=True).reshape(-1, 3).copy()

    def add_local(self, out: PETSc.Vec, f_local: np.ndarray) -> None:
        """Add per-local-vertex values (nv, 3) into the global Vec ``out``."""
        self._xloc.setArray(np.ascontiguousarray(f_local).reshape(-1))
        self.scatter.scatter(self._xloc, out, addv=PETSc.InsertMode.ADD,
                             mode=PETSc.ScatterMode.REVERSE)

    # ----------------------------------------------------------------- kernels
    def shell_terms(self, u_local: np.ndarray):
        """Gradients of U and V at displacement ``u_local`` (local arrays).

        Returns ``(dU (nv,3), dV (nv,3), U_membrane, U_bending, V)`` where
        the scalars are summed over all ranks.
        """
        x = self._X + u_local
        f = np.zeros_like(x)
        g = np.zeros_like(x)
        t = self.tables
        um, ub, vol = kernels.residual_kernel(x, t.patches, t.size, t.etype, t.basis,
                                              t.weights, self.qd, f, g)
        arr = np.array([um, ub, vol])
        self.comm.tompi4py().Allreduce(arr.copy(), arr)
        return f, g, float(arr[0]), float(arr[1]), float(arr[2])

    def barrier_energy(self, u_local: np.ndarray) -> float:
        """The area barrier's part of ``U_membrane`` at ``u_local`` (summed over all
        ranks; 0 without a barrier)."""
        t = self.tables
        e = kernels.barrier_energy_kernel(self._X + u_local, t.patches, t.size, t.etype,
                                          t.basis, t.weights, self.qd)
        return float(self.comm.tompi4py().allreduce(e))

    def local_tangent_values(self, u_local: np.ndarray, pressure: float) -> np.ndarray:
        """Values of the local CSR (``indptr``, ``indices``) of d2(U + pV)."""
        x = self._X + u_local
        self._vals[:] = 0.0
        t = self.tables
        kernels.tangent_kernel(x, t.patches, t.size, t.etype, t.basis, t.weights,
                               self.qd, float(pressure), self.blockpos, self.vrowptr,
                               self._vals)
        return self._vals

    # ------------------------------------------------------------------ matrix
    def create_matrix(self, extra: tuple[np.ndarray, np.ndarray] | None = None) -> PETSc.Mat:
        """MPIAIJ matrix with the exact pattern (shell blocks + dense border).

        ``extra``: more couplings, as global vertex numbers ``(rows, cols)``
        found on this rank (any owner), e.g. the self-contact pairs.
        """
        mpi = self.comm.tompi4py()
        loc = self.local
        vg = loc.vertex_global
        vr = np.repeat(np.arange(self.n_local_vertices), np.diff(self.vrowptr))
        grow, gcol = vg[vr], vg[self.vcols]
        owner = loc.vertex_owner[vr]
        if extra is not None and extra[0].size:
            starts = np.array([r[0] for r in mpi.allgather(loc.vertex_range)])
            erow, ecol = np.asarray(extra[0]), np.asarray(extra[1])
            grow = np.concatenate([grow, erow])
            gcol = np.concatenate([gcol, ecol])
            owner = np.concatenate([owner, np.searchsorted(starts, erow, side="right") - 1])
        send = [None] * mpi.size
        for r in range(mpi.size):
            if r != mpi.rank:
                sel = owner == r
                send[r] = (grow[sel], gcol[sel])
        recv = mpi.alltoall(send)
        mine = owner == mpi.rank
        rows = [grow[mine]] + [p[0] for p in recv if p is not None]
        cols = [gcol[mine]] + [p[1] for p in recv if p is not None]
        nvg = loc.n_vertices_global
        key = np.unique(np.concatenate(rows) * nvg + np.concatenate(cols))
        krow = key // nvg - self.v_start
        kcol = key % nvg
        nrow = self.v_end - self.v_start
        vrowptr = np.zeros(nrow + 1, dtype=np.int64)
        vrowptr[1:] = np.cumsum(np.bincount(krow, minlength=nrow))
        extra = self.n_disp + np.arange(self.n_extra)
        indptr, indices = _expand_dofs(vrowptr, kcol, np.arange(nvg), extra)
        if self.is_last and self.n_extra:
            dense = np.arange(self.n_global)
            indices = np.concatenate([indices, np.tile(dense, self.n_extra)])
            indptr = np.concatenate([indptr, indptr[-1] + self.n_global
                                     * np.arange(1, self.n_extra + 1)])
        A = PETSc.Mat().create(comm=self.comm)
        A.setSizes(((self.n_owned, self.n_global), (self.n_owned, self.n_global)))
        A.setType(PETSc.Mat.Type.AIJ)
        A.setPreallocationCSR((indptr.astype(PETSc.IntType), indices.astype(PETSc.IntType)))
        A.setLGMap(self.lgmap, self.lgmap)
        A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
        A.setOption(PETSc.Mat.Option.SYMMETRY_ETERNAL, True)
        return A

    def assemble_tangent(self, A: PETSc.Mat, u_local: np.ndarray, pressure: float,
                         border: list[tuple[int, np.ndarray]] | None = None) -> None:
        """``A = d2(U + pV)`` plus symmetric border columns, assembled.

        ``border`` is a list of ``(k, values)``: global column/row
        ``n_disp + k`` gets ``values`` (the owned displacement entries, in
        owned-dof order) and its transpose.
        """
        A.zeroEntries()
        vals = self.local_tangent_values(u_local, pressure)
        A.setValuesLocalCSR(self.indptr, self.indices, vals, addv=PETSc.InsertMode.ADD)
        if border:
            rows = np.arange(self.row_start, self.row_start + 3 * (self.v_end - self.v_start),
                             dtype=PETSc.IntType)
            for k, values in border:
                col = np.array([self.n_disp + k], dtype=PETSc.IntType)
                A.setValues(rows, col, values.reshape(-1, 1), addv=PETSc.InsertMode.ADD)
                A.setValues(col, rows, values.reshape(1, -1), addv=PETSc.InsertMode.ADD)
        if self.is_last and self.n_extra:
            # explicit zero diagonal on border rows keeps the pattern symmetric
            for k in range(self.n_extra):
                A.setValue(self.n_disp + k, self.n_disp + k, 0.0, addv=PETSc.InsertMode.ADD)
        A.assemble()
