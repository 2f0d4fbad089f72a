"""Critical pressures of imperfect spheres by continuation (the README's tables).

Runs ``pshell run``'s job in this process (serially, or on the ranks it was
started with) for every combination of the given levels, lam values, seeds
and controls, each to its first event, and writes one row per run to
``benchmarks/results/continuation_study.json`` (atomically, after every run).  Runs
already there *measured by the present code* are skipped, so the study can be resumed;
rows of other code are dropped and measured again (:mod:`_results`).  Every row records
its commit, date (UTC), machine, ranks and command line, as the study is built up by
several invocations.  ``--summary`` prints the tables.

Usage::

    python benchmarks/continuation_study.py --levels 4 --lams 1 --seeds 0 1 2 3 4
    python benchmarks/continuation_study.py --summary
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OUT = os.path.join(HERE, "results", "continuation_study.json")


def _key(r: dict) -> tuple:
    return (r["level"], r["slenderness"], r["lam"], r["sigma"], r["seed"], r["control"])


def run(args) -> None:
    import petsc4py

    petsc4py.init(sys.argv[:1])
    from petsc4py import PETSc

    sys.path.insert(0, ROOT)
    from _results import machine_meta, read_rows, write_rows

    from pshell.config import build_config
    from pshell.jobs.run import run_continuation

    mpi = PETSc.COMM_WORLD.tompi4py()
    rows = read_rows(args.out) if mpi.rank == 0 else None
    done = mpi.bcast({_key(r) for r in rows} if mpi.rank == 0 else None, root=0)
    for level in args.levels:
        for lam in args.lams:
            for seed in args.seeds:
                for control in args.controls:
                    row = {"level": level, "slenderness": args.slenderness, "lam": lam,
                           "sigma": args.sigma, "seed": seed, "control": control}
                    if _key(row) in done:
                        continue
                    cfg = build_config({
                        "shell": {"slenderness": args.slenderness, "lam": lam},
                        "mesh": {"level": level},
                        "imperfection": {"sigma": args.sigma, "seed": seed},
                        "load": {"control": control},
                        "continuation": {"max_events": 1, "max_steps": 300},
                        "output": {"shapes": "none"}})
                    t0 = time.perf_counter()
                    ds, _ = run_continuation(cfg, PETSc.COMM_WORLD)
                    if mpi.rank != 0:
                        continue
                    a = ds.attrs
                    row.update({
                        "p_c_over_pci": a["p_c_over_pci"],
                        "p_c_over_pc_stiff": a["p_c_over_pc_stiff"],
                        "kind": a["critical_kind"],
                        "multiplicity": int(a.get("critical_multiplicity", 0)),
                        "degree": int(a.get("critical_degree", -1)),
                        "dV_over_V0": a.get("critical_dV_over_V0", float("nan")),
                        "p_last_over_pci": float(ds.pressure_over_pci.values[-1]),
                        "steps": int(a["n_steps"]),
                        "newton": int(a["stats_newton_iterations"]),
                        "factorizations": int(a["stats_factorizations"]),
                        "wall_s": time.perf_counter() - t0, "ranks": mpi.size,
                        "stop_reason": a["stop_reason"]})
                    meta = machine_meta(ranks=mpi.size)
                    row.update({k: meta[k] for k in ("git_commit", "date", "machine",
                                                     "command_line")})
                    print(json.dumps(row), flush=True)
                    rows.append(row)
                    write_rows(args.out, rows, meta)


def summary(path: str) -> None:
    import numpy as np

    with open(path) as fh:
        rows = json.load(fh)["rows"]
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["control"], r["slenderness"], r["lam"], r["level"], r["sigma"]),
                          []).append(r)
    print(f"{'control':8} {'R/h':>4} {'lam':>5} {'lvl':>3} {'sigma':>6} {'seeds':>5} "
          f"{'p_c/p_ci':>9} {'std':>8} {'p_c/p_stiff':>11} {'kind':>5} {'l':>5} {'steps':>5} "
          f"{'wall s':>7}")
    for (control, rh, lam, level, sigma), rs in sorted(groups.items()):
        p = np.array([r["p_c_over_pci"] for r in rs])
        ps = np.array([r["p_c_over_pc_stiff"] for r in rs])
        kinds = {r["kind"] for r in rs}
        degs = sorted({r["degree"] for r in rs})
        print(f"{control:8} {rh:4g} {lam:5g} {level:3d} {sigma:6g} {len(rs):5d} {p.mean():9.5f} "
              f"{p.std(ddof=1) if len(p) > 1 else 0.0:8.5f} {ps.mean():11.5f} "
              f"{'/'.join(sorted(kinds))[:5]:>5} {','.join(map(str, degs)):>5} "
              f"{np.mean([r['steps'] for r in rs]):5.0f} "
              f"{np.mean([r['wall_s'] for r in rs]):7.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[4])
    ap.add_argument("--lams", type=float, nargs="+", default=[1.0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--controls", nargs="+", default=["pressure"])
    ap.add_argument("--slenderness", type=float, default=50.0)
    ap.add_argument("--sigma", type=float, default=0.001)
    ap.add_argument("--summary", action="store_true")
    ap.add_argument("--out", default=OUT, help="result file (default: %(default)s)")
    args = ap.parse_args()
    if args.summary:
        summary(args.out)
    else:
        run(args)


if __name__ == "__main__":
    main()
