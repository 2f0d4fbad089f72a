"""Benchmark of pressure-controlled continuation to the first event.

For each level: an imperfect isotropic sphere (sigma = 0.001, seed 0, R/h =
100 by default) from p = 0 to its first event (``max_events = 1``), run in
this process on the ranks it was started with, then one MUMPS LDL^T
factorisation of the same (bordered) tangent, timed alone.  Prints a table
and writes ``benchmarks/results/continuation.json``.

Usage::

    mpiexec -n 2 python benchmarks/continuation.py [--levels 5 6] [--slenderness 100]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import petsc4py
from _floor import one_factorization
from _results import machine_meta, write_rows

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def main() -> None:
    petsc4py.init(sys.argv[:1])
    from mpi4py import MPI
    from petsc4py import PETSc

    sys.path.insert(0, ROOT)
    from pshell.config import build_config
    from pshell.jobs.run import run_continuation

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[5, 6])
    ap.add_argument("--slenderness", type=float, default=100.0)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "continuation.json"))
    args = ap.parse_args()
    mpi = MPI.COMM_WORLD
    rows = []
    if mpi.rank == 0:
        print(f"{'level':>5} {'dofs':>7} {'ranks':>5} {'wall s':>7} {'steps':>5} "
              f"{'Newton':>6} {'factor':>6} {'p_c/p_ci':>9} {'t_fact s':>8} "
              f"{'step/fact':>9} {'(its+1)':>7}", flush=True)
    for level in args.levels:
        cfg = build_config({"shell": {"slenderness": args.slenderness},
                            "mesh": {"level": level},
                            "imperfection": {"sigma": 0.001, "seed": 0},
                            "continuation": {"max_events": 1, "max_steps": 200},
                            "output": {"shapes": "none"}})
        mpi.Barrier()
        t0 = time.perf_counter()
        ds, _ = run_continuation(cfg, PETSc.COMM_WORLD)
        wall = mpi.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        t_fact = one_factorization(level, args.slenderness)
        if mpi.rank != 0:
            continue
        a = ds.attrs
        steps = int(a["n_steps"])
        its = int(a["stats_newton_iterations"])
        per_step = wall / max(steps, 1)
        row = {"level": level, "dofs": int(a["n_dofs"]), "ranks": mpi.size,
               "slenderness": args.slenderness, "wall_s": wall, "steps": steps,
               "newton_iterations": its, "factorizations": int(a["stats_factorizations"]),
               "eigensolves": int(a["stats_eigensolves"]), "p_c_over_pci": a["p_c_over_pci"],
               "critical_kind": a["critical_kind"], "factor_s": t_fact,
               "step_over_factor": per_step / t_fact,
               "newton_per_step_plus_one": its / max(steps, 1) + 1.0,
               "setup_s": a["setup_time_s"]}
        rows.append(row)
        print(f"{level:5d} {row['dofs']:7d} {mpi.size:5d} {wall:7.1f} {steps:5d} {its:6d} "
              f"{row['factorizations']:6d} {row['p_c_over_pci']:9.6f} {t_fact:8.2f} "
              f"{row['step_over_factor']:9.2f} {row['newton_per_step_plus_one']:7.2f}",
              flush=True)
    if mpi.rank == 0:
        write_rows(args.out, rows, machine_meta())


if __name__ == "__main__":
    main()
