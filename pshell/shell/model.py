"""The shell model: control mesh, reference limit surface, material, patches.

:func:`build_model` runs the whole set-up: rank 0 makes and checks the
control mesh, refines it where a triangle touches two extraordinary
vertices, fits the control points so that the limit surface lies on the
target surface, and hands it to DMPlex for distribution; every rank then
builds the patches and the reference quadrature data of its owned cells.
"""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from pshell.errors import InputError
from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
from pshell.shell import mesh as meshmod
from pshell.shell.distributed import LocalMesh, distribute_mesh
from pshell.shell.geometry import Spheroid, fit_control_points, quadrature_data
from pshell.shell.patches import PatchTables, build_patches, limit_matrix

log = logging.getLogger(__name__)


@dataclass
class ShellModel:
    """Everything that defines the discrete shell on this rank."""

    shell: ShellOptions
    mesh_options: MeshOptions
    imperfection: ImperfectionOptions
    target: Spheroid
    local: LocalMesh
    tables: PatchTables
    qd: np.ndarray
    fit_error: float
    global_mesh: meshmod.SurfaceMesh | None  # rank 0 only (for output)
    reference_volume: float
    setup_time: float

    @property
    def comm(self) -> PETSc.Comm:
        return self.local.comm

    @property
    def n_dofs(self) -> int:
        return 3 * self.local.n_vertices_global

    @functools.cached_property
    def limit_rows(self):
        """Rows of the local limit-position operator for the owned vertices
        (complete there: an owned vertex has its whole one-ring locally)."""
        L = limit_matrix(self.local.tris, self.local.points.shape[0])
        return L[np.nonzero(self.local.owned_vertices)[0]]


def _global_mesh(opts: MeshOptions) -> tuple[meshmod.SurfaceMesh, Spheroid]:
    if opts.kind == "icosphere":
        return meshmod.icosphere(opts.level), Spheroid(1.0, 1.0)
    if opts.kind == "sphere":
        return meshmod.gmsh_sphere(1.0, opts.size), Spheroid(1.0, 1.0)
    if opts.kind == "spheroid":
        a, c = opts.axes
        s = (a * a * c) ** (-1.0 / 3.0)
        return meshmod.gmsh_spheroid(a * s, c * s, opts.size), Spheroid(a * s, c * s)
    m = meshmod.read_mesh(opts.path)
    p = m.points / np.linalg.norm(m.points, axis=1, keepdims=True)
    t = p[m.triangles]
    normal = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    if (np.einsum("ij,ij->i", normal, t.sum(axis=1)) <= 0).any():
        raise InputError(f"mesh file {opts.path!r}: the surface is not star-shaped about the "
                         "origin, so its radial projection on the unit sphere folds; centre it")
    return meshmod.SurfaceMesh(p, m.triangles), Spheroid(1.0, 1.0)


def build_model(shell: ShellOptions, mesh_options: MeshOptions,
                imperfection: ImperfectionOptions, comm: PETSc.Comm) -> ShellModel:
    """Set up the distributed shell model (collective)."""
    t0 = time.perf_counter()
    mpi = comm.tompi4py()
    info = None
    gm = None
    X = None
    target = None
    if mpi.rank == 0:
        try:
            gm, target = _global_mesh(mesh_options)
            gm = meshmod.prepare(gm)
            gtab = build_patches(gm.triangles, gm.n_points, quadrature=mesh_options.quadrature)
            X, fit_err = fit_control_points(gm.points, gm.triangles, gtab, target)
            vals = [int(v) for v in gtab.valence_of_type]
            info = ("ok", vals, int(gtab.patches.shape[1]), fit_err, target)
        except Exception as exc:  # broadcast so that every rank stops cleanly
            info = ("error", exc)
    info = mpi.bcast(info, root=0)
    if info[0] == "error":
        raise info[1]
    _, valence_list, nmax, fit_err, target = info
    if mpi.rank == 0:
        log.info("control mesh: %d vertices, %d triangles, limit-surface radial error %.2e",
                 gm.n_points, gm.n_triangles, fit_err)
    local = distribute_mesh(X if mpi.rank == 0 else None,
                            gm.triangles if mpi.rank == 0 else None, comm)
    owned = np.nonzero(local.owned_cells)[0]
    tables = build_patches(local.tris, local.points.shape[0], cells=owned,
                           quadrature=mesh_options.quadrature, nmax=nmax,
                           valence_list=valence_list)
    factors = imperfection.factors(local.cell_gid[owned], local.n_cells_global)
    def stiffness(xq):
        return shell.material.stiffness_field(xq, shell.axis, shell.polar_cap)

    mat = shell.material
    qd = quadrature_data(local.points, tables, stiffness, shell.thickness, factors, shell.axis,
                         barrier_onset=shell.area_barrier,
                         barrier_modulus=min(mat.E_m, mat.E_z))
    model = ShellModel(shell=shell, mesh_options=mesh_options, imperfection=imperfection,
                       target=target, local=local, tables=tables, qd=qd, fit_error=fit_err,
                       global_mesh=gm if mpi.rank == 0 else None, reference_volume=0.0,
                       setup_time=0.0)
    model.reference_volume = reference_volume(model)
    model.setup_time = time.perf_counter() - t0
    return model


def reference_volume(model: ShellModel) -> float:
    """Volume enclosed by the reference limit surface, ``V0 = sum w x.(A1 x A2) / 3``."""
    geo = model.tables.evaluate(model.local.points)
    v = np.einsum("eqk,eqk->eq", geo[:, :, 0], np.cross(geo[:, :, 1], geo[:, :, 2]))
    loc = float((v * model.tables.weights[None, :]).sum() / 3.0)
    return float(model.comm.tompi4py().allreduce(loc))


def radial_displacement(model: ShellModel, u_local: np.ndarray) -> dict[str, float]:
    """Radial displacement of the limit surface, ``w = (x - X) . X / |X|``.

    Evaluated at the quadrature points of the owned cells (area-weighted
    mean) and at the limit points of the owned vertices (which include every
    extraordinary vertex); min and max over both.
    """
    t = model.tables
    X = model.local.points
    geo0 = t.evaluate(X)
    du = t.evaluate(u_local)[:, :, 0]
    Xq = geo0[:, :, 0]
    dA = np.linalg.norm(np.cross(geo0[:, :, 1], geo0[:, :, 2]), axis=-1) * t.weights
    wq = np.einsum("eqk,eqk->eq", du, Xq) / np.linalg.norm(Xq, axis=-1)
    L = model.limit_rows
    Xl = L @ X
    wl = np.einsum("ik,ik->i", L @ u_local, Xl) / np.linalg.norm(Xl, axis=1)
    mpi = model.comm.tompi4py()
    s = np.array([(wq * dA).sum(), dA.sum()])
    s = mpi.allreduce(s)
    lo = min(wq.min(initial=np.inf), wl.min(initial=np.inf))
    hi = max(wq.max(initial=-np.inf), wl.max(initial=-np.inf))
    from mpi4py import MPI

    return {"w_mean": float(s[0] / s[1]), "w_min": float(mpi.allreduce(lo, op=MPI.MIN)),
            "w_max": float(mpi.allreduce(hi, op=MPI.MAX))}


def limit_points(model: ShellModel, u_local: np.ndarray) -> np.ndarray | None:
    """Limit positions of reference and current surface at all vertices on rank 0.

    Returns ``(n_vertices, 2, 3)`` (reference, displacement) in original
    vertex order on rank 0, ``None`` elsewhere.
    """
    from pshell.shell.distributed import gather_natural

    X = model.local.points
    own = model.local.owned_vertices
    vals = np.zeros((X.shape[0], 2, 3))
    vals[own, 0] = model.limit_rows @ X
    vals[own, 1] = model.limit_rows @ u_local
    return gather_natural(model.local, vals)
