"""Distribution of the control mesh over MPI ranks with DMPlex.

Rank 0 holds the prepared global control mesh; it is loaded into an
uninterpolated DMPlex (cells and vertices only), partitioned (PT-Scotch) and
distributed with overlap 1, so that every owned triangle has the full
one-ring of its three vertices, i.e. its whole Loop patch, on the rank.

Numberings kept per rank:

* ``cell_gid`` / ``vertex_gid``: the original (rank-0, serial) numbers of the
  local cells and vertices; used for the imperfection field and for output,
  which are therefore independent of the number of ranks;
* ``vertex_global``: PETSc's contiguous numbering of vertices by owner rank,
  from which the displacement dofs ``3 g + i`` are laid out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc


@dataclass
class LocalMesh:
    """The part of the distributed control mesh a rank sees (with overlap)."""

    comm: PETSc.Comm
    tris: np.ndarray            # (nc, 3) local vertex indices, oriented
    points: np.ndarray          # (nv, 3) reference control points
    cell_gid: np.ndarray        # (nc,) original cell ids
    vertex_gid: np.ndarray      # (nv,) original vertex ids
    owned_cells: np.ndarray     # (nc,) bool
    owned_vertices: np.ndarray  # (nv,) bool
    vertex_owner: np.ndarray    # (nv,) rank owning each vertex
    vertex_global: np.ndarray   # (nv,) PETSc global vertex number
    n_vertices_global: int
    n_cells_global: int
    vertex_range: tuple[int, int]  # half-open range of owned global vertex numbers


def distribute_mesh(points: np.ndarray | None, tris: np.ndarray | None,
                    comm: PETSc.Comm) -> LocalMesh:
    """Distribute a global mesh given on rank 0 (others pass ``None``)."""
    mpi = comm.tompi4py()
    if mpi.rank == 0:
        cells = np.ascontiguousarray(tris, dtype=PETSc.IntType)
        coords = np.ascontiguousarray(points, dtype=PETSc.RealType)
        counts = (cells.shape[0], coords.shape[0])
    else:
        cells = np.zeros((0, 3), dtype=PETSc.IntType)
        coords = np.zeros((0, 3), dtype=PETSc.RealType)
        counts = None
    n_cells, n_verts = mpi.bcast(counts, root=0)
    dm = PETSc.DMPlex().createFromCellList(2, cells, coords, interpolate=False, comm=comm)
    dm.getPartitioner().setType(PETSc.Partitioner.Type.PTSCOTCH)
    sf = dm.distribute(overlap=1) if mpi.size > 1 else None
    c0, c1 = dm.getHeightStratum(0)
    v0, v1 = dm.getDepthStratum(0)
    p_end = dm.getChart()[1]
    if sf is None:
        original = np.arange(p_end)
    else:
        _nroots, ilocal, iremote = sf.getGraph()
        original = np.empty(p_end, dtype=np.int64)
        leaves = np.arange(p_end) if ilocal is None else np.asarray(ilocal)
        original[leaves] = iremote[:, 1]
    tri = np.array([dm.getCone(c) for c in range(c0, c1)], dtype=np.int64).reshape(-1, 3)
    tri -= v0
    points_local = dm.getCoordinatesLocal().getArray().reshape(-1, 3).copy()
    owner = np.full(p_end, mpi.rank, dtype=np.int64)
    if mpi.size > 1:
        _nr, il, ir = dm.getPointSF().getGraph()
        if il is not None and len(il):
            owner[np.asarray(il)] = ir[:, 0]
    num = dm.getVertexNumbering().getIndices()
    vglob = np.where(num < 0, -(num + 1), num).astype(np.int64)
    owned_v = owner[v0:v1] == mpi.rank
    n_owned = int(owned_v.sum())
    start = mpi.exscan(n_owned) or 0  # collective on every rank
    if n_owned and (vglob[owned_v].min() != start or vglob[owned_v].max() != start + n_owned - 1):
        raise RuntimeError("owned vertices are not numbered contiguously")
    return LocalMesh(
        comm=comm, tris=tri, points=points_local,
        cell_gid=original[c0:c1].astype(np.int64),
        vertex_gid=(original[v0:v1] - n_cells).astype(np.int64),
        owned_cells=owner[c0:c1] == mpi.rank,
        owned_vertices=owned_v,
        vertex_owner=owner[v0:v1], vertex_global=vglob,
        n_vertices_global=int(n_verts), n_cells_global=int(n_cells),
        vertex_range=(int(start), int(start) + n_owned))


def gather_natural(local: LocalMesh, values: np.ndarray) -> np.ndarray | None:
    """Gather per-vertex values (owned entries of ``values``, shape (nv, k))
    to rank 0 in the original vertex order; ``None`` on other ranks."""
    mpi = local.comm.tompi4py()
    own = local.owned_vertices
    parts = mpi.gather((local.vertex_gid[own], values[own]), root=0)
    if mpi.rank != 0:
        return None
    out = np.empty((local.n_vertices_global,) + values.shape[1:], dtype=values.dtype)
    for gid, val in parts:
        out[gid] = val
    return out


def allsum(comm: PETSc.Comm, *values: float) -> tuple[float, ...]:
    """Sum scalars over ranks (one reduction)."""
    arr = np.asarray(values, dtype=float)
    out = np.empty_like(arr)
    comm.tompi4py().Allreduce(arr, out, op=MPI.SUM)
    return tuple(float(v) for v in out)
