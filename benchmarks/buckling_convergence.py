"""Mesh convergence of the linear buckling pressures of perfect isotropic spheres.

For each slenderness and icosphere level the lowest ``nev`` modes are computed
(whole clusters); per spherical-harmonic degree the lowest p/p_ci is tabulated
beside the shallow-shell value, with the observed convergence order from three
successive levels and the Richardson extrapolation.  Writes
``benchmarks/results/buckling_convergence.json`` (after every run, atomically).

Usage::

    python benchmarks/buckling_convergence.py [--slenderness 50 100] [--levels 4 5 6]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

from _results import machine_meta, read_rows, write_rows

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

NEV = {50.0: 76, 100.0: 112}  # three lowest clusters: 25+27+23 and 37+35+39 modes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slenderness", type=float, nargs="+", default=[50.0, 100.0])
    ap.add_argument("--levels", type=int, nargs="+", default=[4, 5, 6])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "buckling_convergence.json"))
    args = ap.parse_args()
    import petsc4py

    petsc4py.init(sys.argv[:1])
    from petsc4py import PETSc

    from pshell.analysis.modes import analytic_spectrum
    from pshell.jobs.buckle import run_buckle
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions

    rows = read_rows(args.out)
    done = {(r["slenderness"], r["level"]) for r in rows}
    for s in args.slenderness:
        for level in args.levels:
            if (s, level) in done:
                continue
            t0 = time.perf_counter()
            ds, _ = run_buckle(ShellOptions(slenderness=s), MeshOptions(level=level),
                               ImperfectionOptions(), NEV.get(s, 60), PETSc.COMM_WORLD)
            wall = time.perf_counter() - t0
            if ds is None:
                continue
            per_degree = {}
            for d, p in zip(ds.degree.values, ds.pressure_over_pci.values, strict=True):
                d = int(d)
                per_degree.setdefault(d, []).append(float(p))
            rows.append({"slenderness": s, "level": level, "dofs": int(ds.attrs["n_dofs"]),
                         "wall_s": wall, "modes": len(ds.mode),
                         "degrees": {str(d): {"min": min(v), "count": len(v)}
                                     for d, v in per_degree.items()}})
            print(f"R/h={s:g} level {level}: {len(ds.mode)} modes in {wall:.0f} s; lowest "
                  f"{ds.pressure_over_pci.values.min():.5f} (degree "
                  f"{int(ds.degree.values[0])})", flush=True)
            write_rows(args.out, rows, machine_meta(ranks=PETSc.COMM_WORLD.getSize()))
    print(table(rows, analytic_spectrum))


def table(rows, analytic_spectrum) -> str:
    out = []
    for s in sorted({r["slenderness"] for r in rows}):
        rs = sorted((r for r in rows if r["slenderness"] == s), key=lambda r: r["level"])
        degrees = sorted({int(d) for r in rs for d in r["degrees"]},
                         key=lambda d: analytic_spectrum(s, 0.3, [d])[0])[:4]
        out.append(f"R/h = {s:g}: lowest p/p_ci per degree (count of modes found)")
        out.append(f"{'degree':>6} {'theory':>8} " + " ".join(
            f"{'L' + str(r['level']):>13}" for r in rs) + f" {'order':>6} {'Richardson':>10}")
        for d in degrees:
            vals = [r["degrees"].get(str(d)) for r in rs]
            cells = [f"{v['min']:8.5f} ({v['count']:2d})" if v else f"{'-':>13}" for v in vals]
            order = rich = ""
            v3 = [v["min"] for v in vals[-3:] if v]
            if len(v3) == 3 and (v3[1] - v3[0]) * (v3[2] - v3[1]) > 0:
                ratio = (v3[1] - v3[0]) / (v3[2] - v3[1])
                q = math.log2(ratio)
                order = f"{q:6.2f}"
                rich = f"{v3[2] + (v3[2] - v3[1]) / (2**q - 1):10.5f}"
            out.append(f"{d:6d} {analytic_spectrum(s, 0.3, [d])[0]:8.5f} " + " ".join(cells)
                       + f" {order:>6} {rich:>10}")
    return "\n".join(out)


if __name__ == "__main__":
    main()
