"""pshell's linear buckling pressures per degree against the exact sphere reference.

    python scripts/deep_shell_table.py [--slenderness 30 50 100] [--levels 4 5 6]
                                       [--table-only]

For each R/h and icosphere level, runs the ``pshell buckle`` job (perfect
isotropic sphere, nu = 0.3, serial, default block eigensolver) for the
lowest four degrees of the exact spectrum
(:mod:`pshell.analysis.sphere_reference`), groups the pressures by the degree
that :mod:`pshell.analysis.modes` assigns, and writes
``docs/deep_shell_table.json`` (resumable: a (R/h, level) pair already there
is not run again; provenance of the table and of every run) and the markdown
table between the ``deep_shell_table`` markers of ``docs/deep_shell.md``.

Per degree the table gives the exact p_l/p_ci, pshell's cluster mean at each
level (mean of the 2l + 1 modes of that degree; ``*``: fewer were found, the
minimum is shown) and the observed order ``log2(err_L / err_L+1)`` of the error
against the exact value, per level step (mesh size halves per level).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
OUT = os.path.join(ROOT, "docs", "deep_shell_table.json")
DOC = os.path.join(ROOT, "docs", "deep_shell.md")
START, END = "<!-- deep_shell_table:start -->", "<!-- deep_shell_table:end -->"
NU = 0.3
N_DEGREES = 4


def lowest_degrees(s: float, n: int = N_DEGREES) -> list[int]:
    from pshell.analysis import sphere_reference as ref

    lc = ref.zoelly_degree(s, NU)
    cand = range(2, int(3 * lc) + 10)
    return sorted(cand, key=lambda d: ref.buckling_pressure(d, s, NU))[:n]


def exact_block(s: float) -> dict:
    from pshell.analysis import sphere_reference as ref

    pci = ref.zoelly(s, NU)
    lcrit, pcrit = ref.critical(s, NU)
    lam_env, p_env = ref.envelope(s, NU)
    degrees = range(2, int(2 * ref.zoelly_degree(s, NU)) + 4)
    terms = {}
    for name in ("prebuckling_strain", "load_stiffness", "bending_prestress"):
        lt, pt = ref.critical(s, NU, **{name: False})
        terms[f"without_{name}"] = {"l": lt, "p_over_pci": pt / pci}
    return {"slenderness": s, "nu": NU, "p_ci": pci, "critical_l": lcrit,
            "critical_p_over_pci": pcrit / pci,
            "envelope_lambda": lam_env, "envelope_p_over_pci": p_env / pci,
            "first_order": 1.0 + ref.first_order_coefficient(NU)["total"] / s,
            "zoelly_degree": ref.zoelly_degree(s, NU),
            "p_over_pci": {str(d): ref.buckling_pressure(d, s, NU) / pci for d in degrees},
            "critical_with_terms_off": terms}


def run_one(s: float, level: int) -> dict:
    from petsc4py import PETSc

    from pshell.jobs.buckle import run_buckle
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions

    degs = lowest_degrees(s)
    nev = sum(2 * d + 1 for d in degs)
    t0 = time.perf_counter()
    ds, _ = run_buckle(ShellOptions(slenderness=s), MeshOptions(level=level),
                       ImperfectionOptions(), nev, PETSc.COMM_WORLD)
    wall = time.perf_counter() - t0
    per = {}
    for d, p, f in zip(ds.degree.values, ds.pressure_over_pci.values,
                       ds.degree_fraction.values, strict=True):
        per.setdefault(str(int(d)), []).append((float(p), float(f)))
    degrees = {}
    for d, v in per.items():
        ps = sorted(x[0] for x in v)
        degrees[d] = {"count": len(ps), "complete": len(ps) == 2 * int(d) + 1,
                      "min": ps[0], "max": ps[-1], "mean": sum(ps) / len(ps),
                      "min_fraction": min(x[1] for x in v), "values": ps}
    keep = ("pshell_version", "petsc_version", "git_commit", "date_utc", "machine",
            "mpi_ranks", "eigensolver", "cluster_tol", "cluster_cut", "n_dofs",
            "limit_surface_radial_error", "mesh_quadrature")
    return {"slenderness": s, "level": level, "nev": nev, "modes": int(len(ds.mode)),
            "wall_s": wall, "degrees": degrees,
            "attrs": {k: (ds.attrs[k].item() if hasattr(ds.attrs[k], "item") else ds.attrs[k])
                      for k in keep if k in ds.attrs}}


def _cell(run: dict | None, d: int) -> tuple[str, float | None]:
    if run is None or str(d) not in run["degrees"]:
        return "–", None
    c = run["degrees"][str(d)]
    if c["complete"]:
        return f"{c['mean']:.5f}", c["mean"]
    return f"{c['min']:.5f}*", None


def table(data: dict) -> str:
    lines = []
    levels = sorted({r["level"] for r in data["runs"]})
    for ex in data["exact"]:
        s = ex["slenderness"]
        runs = {r["level"]: r for r in data["runs"] if r["slenderness"] == s}
        lines.append(f"**R/h = {s:g}** (exact critical l = {ex['critical_l']}, "
                     f"p/p_ci = {ex['critical_p_over_pci']:.5f}; envelope "
                     f"{ex['envelope_p_over_pci']:.5f}; 1 + c1 h/R = {ex['first_order']:.5f})")
        lines.append("")
        head = "| l | exact | " + " | ".join(f"level {lv}" for lv in levels)
        head += " | last − exact | " + " | ".join(
            f"order {a}→{b}" for a, b in zip(levels, levels[1:], strict=False)) + " |"
        lines.append(head)
        lines.append("|" + "---|" * (head.count("|") - 1))
        for d in sorted(lowest_degrees(s)):
            e = ex["p_over_pci"][str(d)]
            pairs = [_cell(runs.get(lv), d) for lv in levels]
            cells = [c for c, _ in pairs]
            vals = [v for _, v in pairs]
            errs = [None if v is None else v - e for v in vals]
            last = next((x for x in reversed(errs) if x is not None), None)
            orders = []
            for a, b in zip(errs, errs[1:], strict=False):
                ok = a is not None and b is not None and a * b > 0
                orders.append(f"{math.log2(a / b):.2f}" if ok else "–")
            lines.append(f"| {d} | {e:.5f} | " + " | ".join(cells)
                         + f" | {'–' if last is None else f'{last:+.1e}'} | "
                         + " | ".join(orders) + " |")
        lines.append("")
    lines.append("Cluster mean of the 2l + 1 modes pshell assigns to degree l (`*`: fewer "
                 "found, minimum shown); order = log2 of the error ratio per level.")
    return "\n".join(lines)


def write(data: dict, out: str, doc_path: str) -> None:
    from pshell.io import atomic_path

    with atomic_path(out) as tmp, open(tmp, "w") as fh:
        json.dump(data, fh, indent=1)
    if os.path.exists(doc_path):
        with open(doc_path) as fh:
            doc = fh.read()
        if START in doc and END in doc:
            head, rest = doc.split(START, 1)
            _, tail = rest.split(END, 1)
            with atomic_path(doc_path) as tmp, open(tmp, "w") as fh:
                fh.write(head + START + "\n" + table(data) + "\n" + END + tail)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slenderness", type=float, nargs="+", default=[30.0, 50.0, 100.0])
    ap.add_argument("--levels", type=int, nargs="+", default=[4, 5, 6])
    ap.add_argument("--table-only", action="store_true",
                    help="no runs: rewrite the table from the JSON")
    ap.add_argument("--out", default=OUT, help="JSON result (default: %(default)s)")
    ap.add_argument("--doc", default=DOC, help="markdown file with the table markers")
    args = ap.parse_args()
    import petsc4py

    petsc4py.init(sys.argv[:1])
    from pshell.io import provenance

    data = {"runs": []}
    if os.path.exists(args.out):
        with open(args.out) as fh:
            data = json.load(fh)
    data["provenance"] = provenance()
    data["reference"] = ("pshell.analysis.sphere_reference: exact linear buckling of the "
                         "complete sphere in pshell's continuum model (docs/deep_shell.md)")
    data["exact"] = [exact_block(s) for s in sorted(set(args.slenderness) | {
        r["slenderness"] for r in data["runs"]})]
    write(data, args.out, args.doc)
    if not args.table_only:
        for level in sorted(args.levels):
            for s in args.slenderness:
                if any(r["slenderness"] == s and r["level"] == level for r in data["runs"]):
                    continue
                row = run_one(s, level)
                data["runs"].append(row)
                data["runs"].sort(key=lambda r: (r["slenderness"], r["level"]))
                print(f"R/h = {s:g}, level {level}: {row['modes']} modes, "
                      f"{row['attrs'].get('n_dofs')} dofs, {row['wall_s']:.0f} s", flush=True)
                write(data, args.out, args.doc)
    print(table(data))


if __name__ == "__main__":
    main()
