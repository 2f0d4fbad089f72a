"""Benchmark of the collapse (stable volume-controlled path with jumps and contact).

For each level: the imperfect isotropic sphere of ``examples/collapse.toml``
(sigma = 0.001, seed 0; R/h = 110 by default) from V0 to the target ΔV/V0 (0.9
by default), run in this process on the ranks it was started with, then one
MUMPS LDL^T factorisation of the same bordered tangent, timed alone.  Prints a
table (wall time, volume steps, jumps, Newton iterations, factorisations, per
step and against the floor) and writes ``benchmarks/results/collapse.json``
(rows of earlier levels are kept unless re-run; every row records the commit).

Usage::

    mpiexec -n 2 python benchmarks/collapse.py [--levels 5 6] [--slenderness 110]
        [--target 0.9] [--corrector newton_krylov chord] [--predictor secant tangent]
        [--set collapse.step_min=1e-3 ...] [--resume]

Each corrector (``collapse.corrector``) and predictor (``collapse.predictor``) runs in
turn at every level; a row is kept per (level, R/h, target, corrector, predictor, ranks,
overrides).  ``--set`` adds config overrides (recorded in the row and in the names of the
run's files); ``--resume`` goes on from the run's checkpoint (a collapse to 0.9 at level 5
takes hours: it can span sessions, and its wall time is the total over them).
"""

from __future__ import annotations

import argparse
import os
import sys

import petsc4py
from _floor import one_factorization
from _results import machine_meta, read_rows, write_rows

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def main() -> None:
    petsc4py.init(sys.argv[:1])
    from mpi4py import MPI
    from petsc4py import PETSc

    sys.path.insert(0, ROOT)
    from pshell.config import load_config
    from pshell.io import provenance
    from pshell.jobs.collapse import run_collapse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[5, 6])
    ap.add_argument("--slenderness", type=float, default=110.0)
    ap.add_argument("--target", type=float, default=0.9)
    ap.add_argument("--corrector", nargs="+", default=["newton_krylov"],
                    choices=["newton_krylov", "chord"])
    ap.add_argument("--predictor", nargs="+", default=["tangent"],
                    choices=["secant", "tangent"])
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="SECTION.KEY=VALUE", help="config override (repeatable)")
    ap.add_argument("--resume", action="store_true",
                    help="go on from the run's checkpoint")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "collapse.json"))
    args = ap.parse_args()
    mpi = MPI.COMM_WORLD

    def key(r):
        # rows written before an option existed ran with what was then the only choice
        return (r["level"], r["slenderness"], r["target"], r.get("corrector", "chord"),
                r.get("predictor", "secant"), r["ranks"], tuple(r.get("set", ())))

    runs = [(lv, c, p) for lv in args.levels for c in args.corrector for p in args.predictor]
    done = {(lv, args.slenderness, args.target, c, p, mpi.size, tuple(args.overrides))
            for lv, c, p in runs}
    tag = "".join("_" + o.replace("collapse.", "").replace("=", "") for o in args.overrides)
    rows = [r for r in read_rows(args.out) if key(r) not in done]
    head = (f"{'corrector':>13} {'predictor':>9} {'level':>5} {'dofs':>7} {'ranks':>5} {'R/h':>5} "
            f"{'target':>6} {'wall s':>8} {'steps':>5} {'jumps':>5} {'Newton':>6} "
            f"{'factor':>6} {'fact/step':>9} "
            f"{'t_fact s':>8} {'wall/fact':>9} {'reached':>7}")
    if mpi.rank == 0:
        print(head, flush=True)
    for level, corrector, predictor in runs:
        cfg = load_config(os.path.join(ROOT, "examples", "collapse.toml"), [
            f"mesh.level={level}", f"shell.slenderness={args.slenderness}",
            f"collapse.target={args.target}", f"collapse.save_at=[{args.target}]",
            f'collapse.corrector="{corrector}"', f'collapse.predictor="{predictor}"',
            *args.overrides])
        # the run's checkpoint (per-step records) goes beside it, one name per target, so
        # that a run to another target does not overwrite a kept one
        out = os.path.join(HERE, "results",
                           f"collapse_level{level}_{corrector}_{predictor}_to{args.target:g}{tag}.nc")
        ds, _ = run_collapse(cfg, PETSc.COMM_WORLD, out, resume=args.resume)
        t_fact = one_factorization(level, args.slenderness)
        if mpi.rank == 0:
            a = ds.attrs
            steps = int(a["n_steps"])
            row = {"corrector": corrector, "predictor": predictor, "level": level,
                   "dofs": int(a["n_dofs"]), "ranks": mpi.size,
                   "slenderness": args.slenderness, "target": args.target,
                   "wall_s": float(a["wall_time_s"]), "steps": steps,
                   "jumps": int(a["n_jumps"]), "newton": int(a["stats_newton_iterations"]),
                   "factorizations": int(a["stats_factorizations"]),
                   "factorizations_per_step": a["stats_factorizations"] / max(steps, 1),
                   "t_fact_s": t_fact, "wall_over_fact": a["wall_time_s"] / t_fact,
                   "reached_dV_over_V0": float(ds.dV_over_V0[-1]),
                   "krylov": int(a.get("stats_krylov_iterations", 0)),
                   "first_jump_p_over_pci": float(a["p_c_over_pci"]),
                   "set": list(args.overrides), "commit": provenance()["git_commit"]}
            rows.append(row)
            print(f"{corrector:>13} {predictor:>9} {level:5d} {row['dofs']:7d} {mpi.size:5d} "
                  f"{args.slenderness:5.0f} {args.target:6.2f} {row['wall_s']:8.1f} "
                  f"{steps:5d} {row['jumps']:5d} "
                  f"{row['newton']:6d} {row['factorizations']:6d} "
                  f"{row['factorizations_per_step']:9.2f} {t_fact:8.3f} "
                  f"{row['wall_over_fact']:9.1f} {row['reached_dV_over_V0']:7.4f}", flush=True)
            write_rows(args.out, rows, machine_meta(ranks=mpi.size))


if __name__ == "__main__":
    main()
