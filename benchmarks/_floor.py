"""The floor of every benchmark: one MUMPS LDL^T factorisation of the tangent.

``one_factorization`` times (best of two, slowest rank) the factorisation of
the bordered pressure-control tangent of an imperfect isotropic sphere at
p = 0 on the ranks it is called on.  Run as a script it prints the time in
seconds, so another benchmark can measure it on a chosen number of ranks::

    mpiexec -n 2 python benchmarks/_floor.py --level 4 --slenderness 50
"""

from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def one_factorization(level: int, slenderness: float) -> float:
    """Seconds for one factorisation on ``PETSc.COMM_WORLD`` (every rank)."""
    from mpi4py import MPI
    from petsc4py import PETSc

    sys.path.insert(0, ROOT)
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
    from pshell.problems.controls import PressureControl
    from pshell.shell.model import build_model
    from stability.inertia import Factorization

    model = build_model(ShellOptions(slenderness=slenderness), MeshOptions(level=level),
                        ImperfectionOptions(sigma=0.001), PETSc.COMM_WORLD)
    prob = PressureControl(model)
    J = prob.create_matrix()
    prob.jacobian(prob.create_vec(), 0.0, J)
    best = float("inf")
    for _ in range(2):
        MPI.COMM_WORLD.Barrier()
        t0 = time.perf_counter()
        f = Factorization(J, prefix="bench_")
        MPI.COMM_WORLD.Barrier()
        best = min(best, MPI.COMM_WORLD.allreduce(time.perf_counter() - t0, op=MPI.MAX))
        f.destroy()
    return best


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=4)
    ap.add_argument("--slenderness", type=float, default=50.0)
    args = ap.parse_args()
    import petsc4py

    petsc4py.init(sys.argv[:1])
    from mpi4py import MPI

    t = one_factorization(args.level, args.slenderness)
    if MPI.COMM_WORLD.rank == 0:
        print(f"{t:.6f}")
