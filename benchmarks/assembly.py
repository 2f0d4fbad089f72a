"""Assembly benchmark: residual and tangent assembly against one MUMPS LDL^T
factorisation of the same (bordered, pressure-controlled) tangent, and one solve with it
(the unit of a GMRES iteration of the Newton-Krylov corrector).

Usage::

    python benchmarks/assembly.py [--levels 4 5 6] [--ranks 1 2] [--repeat 5]

Each (level, ranks) case runs in its own ``mpiexec`` process (so that peak
memory is per case); the table is printed and written to
``benchmarks/results/assembly.json``.  Times are medians over repeats, in
seconds, of the slowest rank; memory is the peak resident set summed over
ranks.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

from _results import machine_meta, write_rows

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def worker(level: int, repeat: int, quadrature: int) -> dict:
    import resource

    import petsc4py

    petsc4py.init(sys.argv[:1])
    import numpy as np
    from petsc4py import PETSc

    sys.path.insert(0, ROOT)
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
    from pshell.problems.controls import PressureControl
    from pshell.shell.model import build_model

    comm = PETSc.COMM_WORLD
    mpi = comm.tompi4py()

    def timed(fun, n):
        ts = []
        for _ in range(n):
            mpi.Barrier()
            t0 = time.perf_counter()
            fun()
            mpi.Barrier()
            ts.append(mpi.allreduce(time.perf_counter() - t0, op=__import__("mpi4py").MPI.MAX))
        return float(np.median(ts))

    t0 = time.perf_counter()
    shell = ShellOptions(slenderness=100.0)
    model = build_model(shell, MeshOptions(level=level, quadrature=quadrature),
                        ImperfectionOptions(), comm)
    prob = PressureControl(model)
    J = prob.create_matrix()
    setup = time.perf_counter() - t0
    p = 0.1 * shell.material.p_classical(100.0)
    w, F = prob.create_vec(), prob.create_vec()
    prob.residual(w, p, F)  # JIT warm-up (numba cache)
    prob.jacobian(w, p, J)
    t_res = timed(lambda: prob.residual(w, p, F), repeat)
    t_tan = timed(lambda: prob.jacobian(w, p, J), max(3, repeat // 2))
    u_local = prob.asm.local_displacement(w)
    t_kernel = timed(lambda: prob.asm.local_tangent_values(u_local, p), max(3, repeat // 2))

    def factor():
        ksp = PETSc.KSP().create(comm=comm)
        ksp.setOperators(J)
        ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("cholesky")
        pc.setFactorSolverType("mumps")
        pc.setFactorSetUpSolverType()
        Fm = pc.getFactorMatrix()
        Fm.setMumpsIcntl(13, 1)
        Fm.setMumpsIcntl(14, 50)
        ksp.setUp()
        factor.ksp = ksp

    t_fac = timed(factor, 2)
    ksp = factor.ksp
    # numeric refactorisation only (same pattern, new values), as in Newton
    def refactor():
        prob.jacobian(w, p, J)
        ksp.setOperators(J)
        ksp.setUp()

    t_refac = timed(refactor, 2) - t_tan
    x = w.duplicate()
    F.setRandom()
    t_solve = timed(lambda: ksp.solve(F, x), max(10, 2 * repeat))
    mem = mpi.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) / 1024.0
    return {"level": level, "ranks": mpi.size, "dofs": model.n_dofs,
            "quadrature": quadrature, "setup_s": setup, "residual_s": t_res,
            "tangent_s": t_tan, "tangent_kernel_s": t_kernel, "factor_s": t_fac,
            "refactor_numeric_s": t_refac, "solve_s": t_solve, "peak_memory_MiB": mem}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[4, 5, 6])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quadrature", type=int, default=3)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "assembly.json"))
    args = ap.parse_args()
    if args.worker:
        res = worker(args.levels[0], args.repeat, args.quadrature)
        from mpi4py import MPI

        if MPI.COMM_WORLD.rank == 0:
            print("RESULT " + json.dumps(res), flush=True)
        return
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1")
    rows = []
    for level in args.levels:
        for ranks in args.ranks:
            cmd = ["mpiexec", "-n", str(ranks), sys.executable, os.path.abspath(__file__),
                   "--worker", "--levels", str(level), "--repeat", str(args.repeat),
                   "--quadrature", str(args.quadrature)]
            out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
            line = [ln[ln.index("RESULT "):] for ln in out.stdout.splitlines()
                    if "RESULT " in ln][-1]
            rows.append(json.JSONDecoder().raw_decode(line[7:])[0])
            print_row(rows[-1], header=len(rows) == 1)
    by = {(r["level"], r["ranks"]): r for r in rows}
    for level in args.levels:
        if (level, 1) in by and (level, 2) in by:
            s = by[(level, 1)]["tangent_s"] / by[(level, 2)]["tangent_s"]
            sr = by[(level, 1)]["residual_s"] / by[(level, 2)]["residual_s"]
            print(f"level {level}: 2-rank speed-up  tangent {s:.2f}x  residual {sr:.2f}x")
    write_rows(args.out, rows, machine_meta(
        processor=platform.processor() or platform.machine(), python=platform.python_version()))
    print(f"wrote {args.out}")


def print_row(r: dict, header: bool) -> None:
    if header:
        print(f"{'level':>5} {'ranks':>5} {'dofs':>8} {'residual':>9} {'tangent':>8} "
              f"{'(kernel)':>9} {'factor':>8} {'refactor':>9} {'solve':>7} {'tan/fac':>8} "
              f"{'res/fac':>8} {'refac/solve':>11} {'mem MiB':>8}")
    print(f"{r['level']:5d} {r['ranks']:5d} {r['dofs']:8d} {r['residual_s']:9.3f} "
          f"{r['tangent_s']:8.3f} {r['tangent_kernel_s']:9.3f} {r['factor_s']:8.3f} "
          f"{r['refactor_numeric_s']:9.3f} {r['solve_s']:7.4f} "
          f"{r['tangent_s'] / r['factor_s']:8.3f} {r['residual_s'] / r['factor_s']:8.3f} "
          f"{r['refactor_numeric_s'] / r['solve_s']:11.1f} {r['peak_memory_MiB']:8.0f}",
          flush=True)


if __name__ == "__main__":
    main()
