"""Linear buckling job behind ``pshell buckle``: pressures, modes, degrees.

Collective; returns the Dataset (dim ``mode``) and the mode shapes on rank 0.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict

import numpy as np
from petsc4py import PETSc

from stability.modes import classify, degree_spectrum

from .buckling import linear_buckling
from .model import build_model, limit_points
from .options import ImperfectionOptions, MeshOptions, ShellOptions
from .problems import PressureControl


def critical_degree(slenderness: float, nu: float) -> float:
    """Degree of the lowest classical mode, ``l (l + 1) = sqrt(12 (1 - nu^2)) R/h``."""
    lc = math.sqrt(12.0 * (1.0 - nu**2)) * slenderness
    return 0.5 * (-1.0 + math.sqrt(1.0 + 4.0 * lc))


def mode_radial_fields(model, problem, modes):
    """Radial displacement of each mode at the owned quadrature points, unit norm."""
    t = model.tables
    geo0 = t.evaluate(model.local.points)
    xq = geo0[:, :, 0].reshape(-1, 3)
    dirs = xq / np.linalg.norm(xq, axis=1, keepdims=True)
    dA = (np.linalg.norm(np.cross(geo0[:, :, 1], geo0[:, :, 2]), axis=-1)
          * t.weights).reshape(-1)
    if not modes:
        return dirs, dA, np.empty((dirs.shape[0], 0))
    n_points = model.local.points.shape[0]
    # one sparse product evaluates every mode at every quadrature point
    U = np.stack([problem.asm.local_displacement(v) for v in modes], axis=-1)
    uq = (t.evaluation_matrix(n_points) @ U.reshape(n_points, -1)).reshape(-1, 3, len(modes))
    return dirs, dA, np.einsum("iak,ia->ik", uq, dirs)


def analytic_spectrum(slenderness: float, nu: float, degrees) -> np.ndarray:
    """Shallow-shell classical spectrum ``p_l / p_ci = (L/Lc + Lc/L) / 2``."""
    lc = math.sqrt(12.0 * (1.0 - nu**2)) * slenderness
    L = np.asarray(degrees, dtype=float) * (np.asarray(degrees, dtype=float) + 1.0)
    return 0.5 * (L / lc + lc / L)


def run_buckle(shell: ShellOptions, mesh: MeshOptions, imperfection: ImperfectionOptions,
               nev: int, comm: PETSc.Comm, cluster_tol: float = 1e-3,
               method: str = "block"):
    """Linear buckling of a pressure-loaded shell; ``(dataset, shapes)`` on rank 0.

    ``method``: the eigensolver, see :func:`pshell.buckling.linear_buckling`.
    """
    import xarray as xr

    from .io import provenance

    t0 = time.perf_counter()
    model = build_model(shell, mesh, imperfection, comm)
    problem = PressureControl(model)
    mat = shell.material
    p_ci = mat.p_classical(shell.slenderness)
    res = linear_buckling(problem, nev, p_ci, cluster_tol=cluster_tol, method=method)
    l_max = int(2.2 * critical_degree(shell.slenderness, mat.nu_eff)) + 4
    dirs, dA, fields = mode_radial_fields(model, problem, res.modes)
    spec, norm2, cap = degree_spectrum(dirs, dA, fields, l_max, comm.tompi4py())
    degree, fraction, where = classify(spec, norm2, cap)
    shapes = []
    for v in res.modes:
        lim = limit_points(model, problem.asm.local_displacement(v))
        shapes.append(None if lim is None else lim[:, 1])
    ref = limit_points(model, np.zeros_like(model.local.points))  # collective
    wall = time.perf_counter() - t0
    if comm.tompi4py().rank != 0:
        return None, None
    p = res.pressures
    ds = xr.Dataset(
        {"pressure": ("mode", p), "pressure_over_pci": ("mode", p / p_ci),
         "pressure_over_pc_stiff": ("mode", p / mat.p_stiff(shell.slenderness)),
         "degree": ("mode", degree.astype(np.int32)),
         "degree_fraction": ("mode", fraction), "polar_cap_share": ("mode", cap),
         "location": ("mode", where.astype(str))},
        coords={"mode": np.arange(len(p))})
    ds["pressure"].attrs["units"] = "E"
    ds["degree_fraction"].attrs["long_name"] = (
        "share of the radial displacement explained by spherical harmonics of that degree")
    ds["polar_cap_share"].attrs["long_name"] = (
        "share of the radial displacement squared in the polar caps (theta < 45 or > 135 deg)")
    attrs = {f"shell_{k}": v for k, v in asdict(shell).items() if k != "material"}
    attrs.update({f"mesh_{k}": v for k, v in asdict(mesh).items()})
    attrs.update({f"imperfection_{k}": v for k, v in asdict(imperfection).items()})
    attrs.update({"p_ci": p_ci, "p_c_stiff": mat.p_stiff(shell.slenderness),
                  "p_local": mat.p_local(shell.slenderness), "E_m": mat.E_m, "E_z": mat.E_z,
                  "nu_zm": mat.nu_zm, "nu_mz": mat.nu_mz, "G": mat.G, "nev_requested": nev,
                  "cluster_cut": int(res.cut), "cluster_tol": cluster_tol,
                  "eigensolver": method,
                  "n_dofs": model.n_dofs, "n_ranks": comm.tompi4py().size,
                  "limit_surface_radial_error": model.fit_error, "wall_time_s": wall,
                  "l_max": l_max})
    attrs.update(provenance())
    ds.attrs.update({k: (list(v) if isinstance(v, tuple) else v) for k, v in attrs.items()})
    pd = {f"mode_{k:03d}": s for k, s in enumerate(shapes)}
    shape = {"points": ref[:, 0], "triangles": model.global_mesh.triangles, "point_data": pd}
    return ds, shape


def format_buckle(ds) -> str:
    """Table of the modes grouped by degree (consecutive runs of one degree)."""
    p = ds.pressure_over_pci.values
    deg = ds.degree.values
    lines = [f"linear buckling, R/h = {ds.attrs['shell_slenderness']:g}, lam = "
             f"{ds.attrs['shell_lam']:g}, {ds.attrs['n_dofs']} dofs, {len(p)} modes"
             + ("  (last cluster CUT)" if ds.attrs["cluster_cut"] else ""),
             f"{'degree':>6} {'mult':>5} {'min p/p_ci':>11} {'max p/p_ci':>11} "
             f"{'fraction':>9} {'where':>16}"]
    start = 0
    for i in range(1, len(p) + 1):
        if i == len(p) or deg[i] != deg[start]:
            sl = slice(start, i)
            loc = ds.location.values[sl]
            common = max(set(loc), key=list(loc).count)
            lines.append(f"{int(deg[start]):6d} {i - start:5d} {p[sl].min():11.5f} "
                         f"{p[sl].max():11.5f} {ds.degree_fraction.values[sl].mean():9.3f} "
                         f"{common:>16}")
            start = i
    return "\n".join(lines)

