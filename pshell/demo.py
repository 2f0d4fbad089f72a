"""The demonstration run by ``make demo``.

Until continuation lands: an isotropic and two orthotropic spheres (R/h = 50)
under a tenth of the classical pressure, with the analytic membrane values
beside them, and the isotropic case again under volume control at the
removed volume that the pressure-controlled solve produced.
"""

from __future__ import annotations

import os

from petsc4py import PETSc

from .io import write_results
from .options import ImperfectionOptions, MeshOptions, ShellOptions
from .static import LoadOptions, run_static


def run_demo(level: int = 4, out: str = "demo-out", say=print) -> None:
    comm = PETSc.COMM_WORLD
    slender = 50.0
    rows = []
    mesh = MeshOptions(level=level)
    for lam in (1.0, 0.25, 4.0):
        shell = ShellOptions(slenderness=slender, lam=lam)
        p = 0.1 * shell.material.p_classical(slender)
        path = os.path.join(out, f"pressure_lam{lam:g}.nc")
        ds, shape = run_static(shell, mesh, ImperfectionOptions(), LoadOptions(pressure=p),
                               comm, shape_path=path[:-3] + ".vtu")
        if ds is not None:
            write_results(ds, path, shape, path[:-3] + ".vtu")
            rows.append(("pressure", lam, ds))
    if comm.tompi4py().rank == 0:
        dv = float(rows[0][2].dV_over_V0)
    else:
        dv = None
    dv = comm.tompi4py().bcast(dv, root=0)
    shell = ShellOptions(slenderness=slender, lam=1.0)
    path = os.path.join(out, "volume_lam1.nc")
    ds, shape = run_static(shell, mesh, ImperfectionOptions(), LoadOptions(dV_over_V0=dv),
                           comm, shape_path=path[:-3] + ".vtu")
    if ds is not None:
        write_results(ds, path, shape, path[:-3] + ".vtu")
        rows.append(("volume", 1.0, ds))
        say(demo_table(rows, slender))
        plot_prebuckling(out, slender)
        say(f"results, ParaView shapes (.vtu) and prebuckling.png in {out}/")


def demo_table(rows, slender: float) -> str:
    nu, h = 0.3, 1.0 / slender
    head = (f"{'control':9s} {'lam':>5s} {'p/p_ci':>9s} {'w_mean/h':>10s} {'analytic':>10s} "
            f"{'spread':>9s} {'dV/V0':>11s} {'analytic':>11s} {'polar/eq':>9s} {'its':>4s}")
    lines = [f"sphere R/h = {slender:g}, {int(rows[0][2].attrs['n_dofs'])} dofs, "
             f"{rows[0][2].attrs['n_ranks']} rank(s); analytic: membrane theory, isotropic",
             head, "-" * len(head)]
    for control, lam, ds in rows:
        p = float(ds.pressure)
        wm = float(ds.w_mean)
        spread = (float(ds.w_max) - float(ds.w_min)) / abs(wm)
        if lam == 1.0:
            w_an = -p * (1 - nu) / (2 * h)
            an_w, an_v = f"{w_an / h:10.5f}", f"{-3 * w_an:11.4e}"
        else:
            an_w, an_v = f"{'-':>10s}", f"{'-':>11s}"
        lines.append(f"{control:9s} {lam:5.2f} {float(ds.pressure_over_pci):9.5f} "
                     f"{wm / h:10.5f} {an_w} {spread:9.2e} {float(ds.dV_over_V0):11.4e} "
                     f"{an_v} {float(ds.aspect_ratio):9.5f} {int(ds.newton_its):4d}")
    return "\n".join(lines)


def plot_prebuckling(out: str, slender: float) -> str:
    """Radial displacement against polar angle for the pressure-controlled runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .io import atomic_path, read_vtu_array

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for lam, style in ((1.0, "k."), (0.25, "C0."), (4.0, "C3.")):
        path = os.path.join(out, f"pressure_lam{lam:g}.vtu")
        ref = read_vtu_array(path, "reference")
        w = read_vtu_array(path, "radial_displacement", 1)[:, 0]
        theta = np.degrees(np.arccos(np.clip(ref[:, 2] / np.linalg.norm(ref, axis=1), -1, 1)))
        ax.plot(theta, w * slender, style, ms=2, label=f"lam = {lam:g}")
    ax.axhline(-0.1 * 0.4237, color="k", lw=0.8, ls="--", label="isotropic theory")
    ax.set_xlabel("polar angle from the orthotropy axis (degrees)")
    ax.set_ylabel("radial displacement w / h")
    ax.set_title(f"prebuckling at p = 0.1 p_ci, R/h = {slender:g} (limit points of all vertices)")
    ax.legend(markerscale=4, fontsize=8)
    fig.tight_layout()
    target = os.path.join(out, "prebuckling.png")
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return target
