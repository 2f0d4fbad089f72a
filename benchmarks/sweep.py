"""Throughput of a sweep: one run on K ranks at a time versus several runs side by side.

Runs ``jobs/small.toml`` (12 runs at level 4) with ``pshell sweep`` under
``mpiexec -n NP`` for every K in ``--ranks-per-run`` (NP / K runs at once),
each into a fresh folder, and times the whole command.  Per K: wall time,
runs per hour, the mean wall time of one run, and the mean number of MUMPS
factorisations per run against the time of one factorisation of the same
tangent on K ranks (``_floor.py``; R/h = 50, the sweep's larger half): the
run's cost over its factorisations says how much goes beyond them.  Prints
a table and writes ``benchmarks/results/sweep.json``.

Usage::

    python benchmarks/sweep.py [--np 2] [--ranks-per-run 2 1]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

from _results import machine_meta, write_rows

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1",
           OPENBLAS_NUM_THREADS="1")


def _mpiexec(n: int, args: list[str]) -> subprocess.CompletedProcess:
    r = subprocess.run(["mpiexec", "-n", str(n), sys.executable, *args], env=ENV, cwd=ROOT,
                       capture_output=True, text=True)
    if r.returncode not in (0, 3):  # 3: a sweep with failed points (reported below)
        raise SystemExit(f"{' '.join(args)} failed ({r.returncode}): {r.stderr[-2000:]}")
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=os.path.join(ROOT, "jobs", "small.toml"))
    ap.add_argument("--np", type=int, default=2)
    ap.add_argument("--ranks-per-run", type=int, nargs="+", default=[2, 1])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "sweep.json"))
    args = ap.parse_args()
    sys.path.insert(0, ROOT)
    import xarray as xr

    from pshell.sweeps.spec import load_sweep

    spec = load_sweep(args.spec)
    level = spec.points[0].config.mesh.level
    rows = []
    print(f"{'runs x ranks':>12} {'wall s':>7} {'runs/h':>7} {'s/run':>6} {'fact/run':>8} "
          f"{'t_fact s':>8} {'run/(fact*t)':>12}")
    for k in args.ranks_per_run:
        floor = _mpiexec(k, ["benchmarks/_floor.py", "--level", str(level),
                             "--slenderness", "50"]).stdout
        t_fact = float(re.findall(r"\d+\.\d+", floor)[-1])  # numba may add escape codes
        folder = tempfile.mkdtemp(prefix="sweep-bench-")
        try:
            t0 = time.perf_counter()
            _mpiexec(args.np, ["-m", "pshell", "sweep", args.spec, "--out", folder,
                               "--ranks-per-run", str(k), "--no-progress"])
            wall = time.perf_counter() - t0
            ds = xr.load_dataset(os.path.join(folder, "sweep.nc"))
        finally:
            shutil.rmtree(folder)
        n = int(ds.attrs["n_done"])
        ds = ds.where(ds.status == 1)  # means over finished runs only
        per_run = float(ds.wall_time_s.mean())
        row = {"runs_at_once": args.np // k, "ranks_per_run": k, "n_runs": n, "wall_s": wall,
               "runs_per_hour": 3600 * n / wall, "run_wall_s": per_run,
               "factorizations_per_run": float(ds.n_factorizations.mean()),
               "factor_s": t_fact,
               "run_over_factorizations": per_run / (float(ds.n_factorizations.mean())
                                                     * t_fact),
               "p_c_over_pci": ds.p_c_over_pci.values.ravel().tolist()}
        if n < len(spec.points):
            print(f"warning: {len(spec.points) - n} run(s) did not finish", file=sys.stderr)
        rows.append(row)
        print(f"{row['runs_at_once']:>5} x {k:<4}  {wall:7.1f} {row['runs_per_hour']:7.1f} "
              f"{per_run:6.1f} {row['factorizations_per_run']:8.1f} {t_fact:8.3f} "
              f"{row['run_over_factorizations']:12.2f}")
    write_rows(args.out, rows, machine_meta(spec=os.path.relpath(args.spec, ROOT),
                                            level=level, np=args.np))


if __name__ == "__main__":
    main()
