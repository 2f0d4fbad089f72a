"""One static equilibrium of a shell: set-up, Newton solve, Dataset and shape.

This is the job behind ``pshell solve``; it is collective over the
communicator and returns the result Dataset on rank 0 (``None`` elsewhere).
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import asdict, dataclass

import numpy as np
from petsc4py import PETSc

from pshell.errors import InputError, SolveError
from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
from pshell.problems.controls import PressureControl, VolumeControl
from pshell.problems.solve import solve_static
from pshell.shell.model import build_model, limit_points

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoadOptions:
    """Static load: external ``pressure`` (units of E, R = 1, positive inward)
    or removed volume fraction ``dV_over_V0 = (V0 - V) / V0``; exactly one."""

    pressure: float | None = None
    dV_over_V0: float | None = None

    def __post_init__(self) -> None:
        if (self.pressure is None) == (self.dV_over_V0 is None):
            raise InputError("give exactly one of a pressure or a volume fraction")
        if self.pressure is not None and not np.isfinite(self.pressure):
            raise InputError(f"pressure must be a finite number, got {self.pressure!r}")
        if self.dV_over_V0 is not None and not (np.isfinite(self.dV_over_V0)
                                                and -1.0 < self.dV_over_V0 < 1.0):
            raise InputError(f"volume fraction dV/V0 must lie in (-1, 1), "
                             f"got {self.dV_over_V0!r}")

    @property
    def control(self) -> str:
        return "pressure" if self.pressure is not None else "volume"


def run_static(shell: ShellOptions, mesh: MeshOptions, imperfection: ImperfectionOptions,
               load: LoadOptions, comm: PETSc.Comm, shape_path: str | None = None):
    """Solve one equilibrium.

    Returns ``(dataset, shape)`` on rank 0 and ``(None, None)`` elsewhere;
    ``shape`` holds the deformed limit surface for :func:`pshell.io.write_results`.
    """
    import xarray as xr

    from pshell.io import provenance, spheroid_fit

    t0 = time.perf_counter()
    model = build_model(shell, mesh, imperfection, comm)
    if load.control == "pressure":
        problem = PressureControl(model)
        mu = float(load.pressure)
    else:
        problem = VolumeControl(model)
        mu = model.reference_volume * (1.0 - load.dV_over_V0)
    w, res = solve_static(problem, mu)
    if not res.converged:
        raise SolveError(f"Newton did not converge (PETSc reason {res.reason} after "
                         f"{res.iterations} iterations, |F| = {res.residual_norm:.3e})")
    obs = problem.observe(w, mu)
    u_local = problem.asm.local_displacement(w)
    lim = limit_points(model, u_local)
    wall = time.perf_counter() - t0
    mpi = comm.tompi4py()
    if mpi.rank != 0:
        return None, None
    mat = shell.material
    ref, disp = lim[:, 0], lim[:, 1]
    cur = ref + disp
    a, c = spheroid_fit(cur, shell.axis)
    a0, c0 = spheroid_fit(ref, shell.axis)
    p_ci = mat.p_classical(shell.slenderness)
    data = {k: ((), v) for k, v in obs.items()}
    data.update({
        "pressure_over_pci": ((), obs["pressure"] / p_ci),
        "newton_its": ((), res.iterations),
        "semi_axis_equatorial": ((), a), "semi_axis_polar": ((), c),
        "aspect_ratio": ((), (c / a) / (c0 / a0)),
    })
    ds = xr.Dataset(data)
    units = {"pressure": "E", "volume": "R^3", "energy_membrane": "E R^3",
             "energy_bending": "E R^3", "w_mean": "R", "w_min": "R", "w_max": "R",
             "semi_axis_equatorial": "R", "semi_axis_polar": "R"}
    for k, u in units.items():
        ds[k].attrs["units"] = u
    ds["aspect_ratio"].attrs["long_name"] = (
        "polar/equatorial semi-axis ratio of the deformed limit surface, relative to "
        "the reference (> 1: elongated along the polar axis)")
    ds["w_mean"].attrs["long_name"] = "area-weighted mean radial displacement"
    attrs = {f"shell_{k}": v for k, v in asdict(shell).items() if k != "material"}
    attrs.update({f"mesh_{k}": v for k, v in asdict(mesh).items()})
    attrs.update({f"imperfection_{k}": v for k, v in asdict(imperfection).items()})
    attrs.update({
        "control": load.control, "R": 1.0, "thickness": shell.thickness,
        "E_m": mat.E_m, "E_z": mat.E_z, "nu_zm": mat.nu_zm, "nu_mz": mat.nu_mz, "G": mat.G,
        "p_ci": p_ci, "p_c_stiff": mat.p_stiff(shell.slenderness),
        "n_vertices": model.local.n_vertices_global, "n_triangles": model.local.n_cells_global,
        "n_dofs": model.n_dofs, "n_ranks": mpi.size, "limit_surface_radial_error": model.fit_error,
        "reference_volume": model.reference_volume, "wall_time_s": wall,
        "newton_reason": res.reason,
    })
    if load.control == "pressure":
        attrs["load_pressure"] = load.pressure
    else:
        attrs["load_dV_over_V0"] = load.dV_over_V0
    attrs.update(provenance())
    ds.attrs.update({k: (list(v) if isinstance(v, tuple) else v) for k, v in attrs.items()})
    shape = {"points": cur, "triangles": model.global_mesh.triangles,
             "point_data": {"displacement": disp, "reference": ref,
                            "radial_displacement": np.einsum(
                                "ij,ij->i", disp, ref / np.linalg.norm(ref, axis=1)[:, None])}}
    if shape_path:
        ds.attrs["shape_file"] = os.path.basename(shape_path)
    return ds, shape
