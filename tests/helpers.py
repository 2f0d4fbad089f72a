"""Shared helpers for the tests (collective where they take a comm)."""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
from pshell.shell.model import build_model


def make_model(comm=None, level=2, slenderness=50.0, lam=1.0, sigma=0.0, seed=0,
               quadrature=3, **shell_kw):
    comm = PETSc.COMM_WORLD if comm is None else comm
    return build_model(ShellOptions(slenderness=slenderness, lam=lam, **shell_kw),
                       MeshOptions(level=level, quadrature=quadrature),
                       ImperfectionOptions(sigma=sigma, seed=seed), comm)


def set_natural(problem, w: PETSc.Vec, u_nat: np.ndarray, extra: np.ndarray | None = None):
    """Fill ``w`` from displacements in original vertex order (and border values)."""
    loc = problem.model.local
    own = loc.owned_vertices
    order = np.argsort(loc.vertex_global[own])
    arr = w.getArray()
    sl = problem.asm.owned_displacement_slice()
    arr[sl] = u_nat[loc.vertex_gid[own][order]].reshape(-1)
    if problem.asm.is_last and extra is not None:
        arr[sl.stop:] = extra


def get_natural(problem, w: PETSc.Vec) -> tuple[np.ndarray, np.ndarray]:
    """Displacement part of ``w`` in original vertex order and the border part,
    on every rank."""
    loc = problem.model.local
    own = loc.owned_vertices
    order = np.argsort(loc.vertex_global[own])
    arr = w.getArray(readonly=True)
    sl = problem.asm.owned_displacement_slice()
    gid = loc.vertex_gid[own][order]
    mpi = loc.comm.tompi4py()
    parts = mpi.allgather((gid, arr[sl].reshape(-1, 3)))
    out = np.empty((loc.n_vertices_global, 3))
    for g, v in parts:
        out[g] = v
    extra = mpi.bcast(np.array(arr[sl.stop:]) if problem.asm.is_last else None,
                      root=mpi.size - 1)
    return out, extra
