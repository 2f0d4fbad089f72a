"""Linear buckling job behind ``pshell buckle``: pressures, modes, degrees.

Collective; returns the Dataset (dim ``mode``) and the mode shapes on rank 0.
"""

from __future__ import annotations

import time
from dataclasses import asdict

import numpy as np
from petsc4py import PETSc

from pshell.analysis.modes import (
    classify,
    critical_degree,
    degree_spectrum,
    mode_radial_fields,
)
from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
from pshell.problems.buckling import linear_buckling
from pshell.problems.controls import PressureControl
from pshell.shell.model import build_model, limit_points


def run_buckle(shell: ShellOptions, mesh: MeshOptions, imperfection: ImperfectionOptions,
               nev: int, comm: PETSc.Comm, cluster_tol: float = 1e-3,
               method: str = "block"):
    """Linear buckling of a pressure-loaded shell; ``(dataset, shapes)`` on rank 0.

    ``method``: the eigensolver, see :func:`pshell.problems.buckling.linear_buckling`.
    """
    import xarray as xr

    from pshell.io import provenance

    t0 = time.perf_counter()
    model = build_model(shell, mesh, imperfection, comm)
    problem = PressureControl(model)
    mat = shell.material
    p_ci = mat.p_classical(shell.slenderness)
    res = linear_buckling(problem, nev, p_ci, cluster_tol=cluster_tol, method=method)
    l_max = int(2.2 * critical_degree(shell.slenderness, mat.nu_eff)) + 4
    dirs, dA, fields = mode_radial_fields(model, problem, res.modes)
    spec, norm2, cap = degree_spectrum(dirs, dA, fields, l_max, comm.tompi4py(),
                                       axis=shell.axis)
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
        "share of the radial displacement squared in the polar caps (angle to the polar "
        "axis < 45 or > 135 deg)")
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

