"""The demonstration run by ``make demo``.

An imperfect isotropic sphere (R/h = 50, sigma = 0.001) traced through its
first instability twice: under pressure control and under volume control
(``examples/pressure.toml`` and ``examples/volume.toml``), with both
bifurcation diagrams drawn and a summary of each run printed.
"""

from __future__ import annotations

import os

from petsc4py import PETSc

from pshell.config import build_config
from pshell.io import write_run
from pshell.jobs.run import format_run, run_continuation
from pshell.plots.diagram import plot_diagram

DEMO_TABLE = {
    "shell": {"slenderness": 50.0, "lam": 1.0},
    "imperfection": {"sigma": 0.001, "seed": 0},
}
#: pressure control: some way down the unstable branch after the collapse;
#: volume control: until the snapped-back branch becomes stable again
DEMO_CONTINUATION = {"pressure": {"max_steps": 45, "max_events": 0},
                     "volume": {"max_steps": 150, "max_events": 2}}


def run_demo(level: int = 4, out: str = "demo-out", say=print) -> None:
    comm = PETSc.COMM_WORLD
    for control in ("pressure", "volume"):
        table = {**DEMO_TABLE, "mesh": {"level": level}, "load": {"control": control},
                 "continuation": DEMO_CONTINUATION[control]}
        cfg = build_config(table)
        ds, shapes = run_continuation(cfg, comm)
        if ds is None:
            continue
        path = os.path.join(out, f"{control}.nc")
        write_run(ds, path, shapes)
        x = "max_deflection_over_h" if control == "pressure" else "dV_over_V0"
        fig = os.path.join(out, f"{control}_diagram.png")
        plot_diagram(ds, fig, x=x)
        say(format_run(ds))
        say(f"  -> {path}, {fig}\n")
    if comm.tompi4py().rank == 0:
        say(f"results, ParaView shapes (.pvd/.vtu) and diagrams in {out}/")
