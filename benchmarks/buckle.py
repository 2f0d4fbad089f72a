"""Benchmark of ``pshell buckle`` against one factorisation of the same tangent.

Runs ``pshell buckle --slenderness 100 --level L --nev 40`` on 1 and 2 ranks
(wall time of the whole command, set-up included) and, in a separate process,
times one MUMPS LDL^T factorisation of the bordered unloaded tangent on the
same number of ranks.  Prints a table, writes ``benchmarks/results/buckle.json``.

Usage::

    python benchmarks/buckle.py [--level 6] [--ranks 1 2] [--nev 40] [--eigensolver block]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from _results import machine_meta, write_rows

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", OPENBLAS_NUM_THREADS="1",
           OMP_NUM_THREADS="1")


def factor_worker(level: int, slenderness: float) -> None:
    import petsc4py

    petsc4py.init(sys.argv[:1])
    from mpi4py import MPI
    from petsc4py import PETSc

    sys.path.insert(0, ROOT)
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
    from pshell.problems.controls import PressureControl
    from pshell.shell.model import build_model
    from stability.inertia import Factorization

    model = build_model(ShellOptions(slenderness=slenderness), MeshOptions(level=level),
                        ImperfectionOptions(), PETSc.COMM_WORLD)
    prob = PressureControl(model)
    J = prob.create_matrix()
    prob.jacobian(prob.create_vec(), 0.0, J)
    MPI.COMM_WORLD.Barrier()
    t0 = time.perf_counter()
    f = Factorization(J, prefix="bench_")
    MPI.COMM_WORLD.Barrier()
    t = MPI.COMM_WORLD.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    f.destroy()
    if MPI.COMM_WORLD.rank == 0:
        print("RESULT " + json.dumps({"factor_s": t, "dofs": model.n_dofs}), flush=True)


def _result(stdout: str) -> dict:
    line = [ln[ln.index("RESULT "):] for ln in stdout.splitlines() if "RESULT " in ln][-1]
    return json.JSONDecoder().raw_decode(line[7:])[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=6)
    ap.add_argument("--slenderness", type=float, default=100.0)
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--nev", type=int, default=40)
    sys.path.insert(0, ROOT)
    from pshell.options import EIGENSOLVERS

    ap.add_argument("--eigensolver", choices=EIGENSOLVERS, default=EIGENSOLVERS[0])
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "buckle.json"))
    args = ap.parse_args()
    if args.worker:
        factor_worker(args.level, args.slenderness)
        return
    rows = []
    print(f"{'ranks':>5} {'dofs':>8} {'modes':>6} {'buckle s':>9} {'factor s':>9} "
          f"{'ratio':>6} {'p_1/p_ci':>10} cut")
    for n in args.ranks:
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "b.nc")
            cmd = ["mpiexec", "-n", str(n), sys.executable, "-m", "pshell", "buckle",
                   "--slenderness", str(args.slenderness), "--level", str(args.level),
                   "--nev", str(args.nev), "--eigensolver", args.eigensolver, "-o", out]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, env=ENV, cwd=ROOT, capture_output=True)
            wall = time.perf_counter() - t0
            import xarray as xr

            ds = xr.load_dataset(out)
            modes = ds.sizes["mode"]
            p_low, cut = float(ds.pressure_over_pci[0]), int(ds.attrs["cluster_cut"])
        fac = _result(subprocess.run(
            ["mpiexec", "-n", str(n), sys.executable, os.path.abspath(__file__), "--worker",
             "--level", str(args.level), "--slenderness", str(args.slenderness)],
            check=True, env=ENV, capture_output=True, text=True).stdout)
        rows.append({"ranks": n, "level": args.level, "slenderness": args.slenderness,
                     "nev": args.nev, "eigensolver": args.eigensolver, "modes": modes,
                     "dofs": fac["dofs"], "buckle_s": wall,
                     "factor_s": fac["factor_s"], "ratio": wall / fac["factor_s"],
                     "p_low_over_pci": p_low, "cluster_cut": cut})
        r = rows[-1]
        print(f"{n:5d} {r['dofs']:8d} {modes:6d} {wall:9.1f} {r['factor_s']:9.2f} "
              f"{r['ratio']:6.1f} {p_low:10.6f} {cut:3d}", flush=True)
    write_rows(args.out, rows, machine_meta())


if __name__ == "__main__":
    main()
