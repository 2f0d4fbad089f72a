"""Linear buckling of perfect orthotropic spheres against the degree of orthotropy.

For each lam and R/h: the lowest bifurcation pressure p_c, scaled by p_ci and
by p_c,stiff, beside the local shallow-shell estimate, and where the first
modes live.  Writes ``benchmarks/results/orthotropic_buckling.json`` and the
figure ``docs/orthotropic_pc.png``.

Usage::

    python benchmarks/orthotropic_buckling.py [--level 5] [--lam ...] [--slenderness 50 100]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from _results import machine_meta, read_rows, write_rows

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=5)
    ap.add_argument("--lam", type=float, nargs="+", default=[0.1, 0.25, 0.5, 1, 2, 4, 10])
    ap.add_argument("--slenderness", type=float, nargs="+", default=[50.0, 100.0])
    ap.add_argument("--nev", type=int, default=8)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "orthotropic_buckling.json"))
    ap.add_argument("--figure", default=os.path.join(ROOT, "docs", "orthotropic_pc.png"))
    args = ap.parse_args()
    import petsc4py

    petsc4py.init(sys.argv[:1])
    from petsc4py import PETSc

    from pshell.jobs.buckle import run_buckle
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions

    rows = [r for r in read_rows(args.out) if r["level"] == args.level]
    done = {(r["slenderness"], r["lam"]) for r in rows}
    for s in args.slenderness:
        for lam in args.lam:
            if (s, lam) in done:
                continue
            t0 = time.perf_counter()
            shell = ShellOptions(slenderness=s, lam=lam)
            ds, _ = run_buckle(shell, MeshOptions(level=args.level), ImperfectionOptions(),
                               args.nev, PETSc.COMM_WORLD)
            if ds is None:
                continue
            mat = shell.material
            pc = float(ds.pressure.values.min())
            first = ds.isel(mode=slice(0, min(5, ds.sizes["mode"])))
            rows.append({
                "slenderness": s, "lam": lam, "level": args.level, "modes": ds.sizes["mode"],
                "p_c": pc, "p_c_over_pci": pc / mat.p_classical(s),
                "p_c_over_pc_stiff": pc / mat.p_stiff(s),
                "p_local_over_pci": mat.p_local(s) / mat.p_classical(s),
                "p_c_over_p_local": pc / mat.p_local(s),
                "first_degree": int(first.degree.values[0]),
                "first_fraction": float(first.degree_fraction.values[0]),
                "first_polar_cap_share": float(first.polar_cap_share.values.mean()),
                "first_location": str(first.location.values[0]),
                "wall_s": time.perf_counter() - t0})
            r = rows[-1]
            print(f"R/h={s:g} lam={lam:g}: p_c/p_ci={r['p_c_over_pci']:.4f} "
                  f"p_c/p_stiff={r['p_c_over_pc_stiff']:.4f} local={r['p_local_over_pci']:.4f} "
                  f"{r['first_location']} ({r['first_polar_cap_share']:.2f}) "
                  f"{r['wall_s']:.0f}s", flush=True)
            write_rows(args.out, rows, machine_meta(ranks=PETSc.COMM_WORLD.getSize()))
    print(table(rows))
    plot(rows, args.figure)


def table(rows) -> str:
    head = (f"{'R/h':>5} {'lam':>6} {'p_c/p_ci':>9} {'p_c/p_stiff':>11} {'local/p_ci':>10} "
            f"{'p_c/local':>9} {'degree':>6} {'cap share':>9} {'first modes':>16}")
    lines = [head]
    for r in sorted(rows, key=lambda r: (r["slenderness"], r["lam"])):
        lines.append(f"{r['slenderness']:5g} {r['lam']:6g} {r['p_c_over_pci']:9.4f} "
                     f"{r['p_c_over_pc_stiff']:11.4f} {r['p_local_over_pci']:10.4f} "
                     f"{r['p_c_over_p_local']:9.4f} {r['first_degree']:6d} "
                     f"{r['first_polar_cap_share']:9.2f} {r['first_location']:>16}")
    return "\n".join(lines)


def plot(rows, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for s in sorted({r["slenderness"] for r in rows}):
        rs = sorted((r for r in rows if r["slenderness"] == s), key=lambda r: r["lam"])
        ax.plot([r["lam"] for r in rs], [r["p_c_over_pc_stiff"] for r in rs], "o-",
                label=f"linear buckling, R/h = {s:g}")
    rs = sorted((r for r in rows if r["slenderness"] == rows[0]["slenderness"]),
                key=lambda r: r["lam"])
    ax.plot([r["lam"] for r in rs],
            [r["p_local_over_pci"] * r["p_c_over_pc_stiff"] / r["p_c_over_pci"] for r in rs],
            "k--", label="local shallow-shell estimate")
    ax.set_xscale("log")
    ax.set_xlabel("degree of orthotropy lam = E_z / E_m")
    ax.set_ylabel("p_c / p_c,stiff")
    ax.set_title(f"perfect orthotropic spheres, icosphere level {rows[0]['level']}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path + ".tmp.png", dpi=120)
    os.replace(path + ".tmp.png", path)
    plt.close(fig)


if __name__ == "__main__":
    main()
