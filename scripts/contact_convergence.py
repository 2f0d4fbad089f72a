"""Does a collapsed state converge as the contact stiffness grows?

    python scripts/contact_convergence.py SHAPE.vtu OUT.json --level 4 \
        [--slenderness 50] [--dV 0.9] [--kappa 250 500 1000 ...]

Takes a shape saved by a collapse run of ``examples/collapse.toml`` (the VTU of
``save_at``: limit-surface displacements in the original vertex order), recovers
the control-point displacements by solving ``L u = d`` with the sparse limit
(Loop) evaluation matrix ``L`` (serial), and solves the equilibrium at the same
volume (``dV/V0`` of the shape) again, first at the run's own contact
stiffness ``kappa = 1000`` (``k = kappa p_ci / (2 pi delta^3)``: the state of the
run, which checks the recovery), then with ``kappa`` raised step by step and
lowered step by step from it, each solve starting from the previous one (Newton
with MUMPS, contact candidates renewed every iteration).  Writes per ``kappa``
the energies (membrane, bending, contact), the pressure, the smallest gap
(search and brute force), the contact area and the stability index, with the
provenance of the run.

With the cubic penalty the sheets sit where ``2 pi k (delta - g)^3`` carries the
contact pressure, so ``delta - g`` falls like ``kappa^(-1/3)``, and the elastic
energy and the pressure converge at that rate or faster; the JSON records the
observed rates of the successive differences (per doubling of ``kappa``).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

import numpy as np
import petsc4py


def main() -> None:
    petsc4py.init(sys.argv[:1])
    from petsc4py import PETSc

    sys.path.insert(0, ".")
    from pshell.config import load_config
    from pshell.io import atomic_path, provenance, read_vtu_array
    from pshell.jobs.collapse import _Recorder
    from pshell.problems.collapse import CollapseProblem
    from pshell.shell.contact import brute_force_min_gap
    from pshell.shell.model import build_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("shape")
    ap.add_argument("out")
    ap.add_argument("--level", type=int, required=True)
    ap.add_argument("--slenderness", type=float, default=50.0)
    ap.add_argument("--dV", type=float, default=0.9)
    ap.add_argument("--kappa", type=float, nargs="+",
                    default=[250.0, 500.0, 2000.0, 4000.0, 8000.0, 16000.0])
    args = ap.parse_args()
    comm = PETSc.COMM_WORLD
    cfg = load_config("examples/collapse.toml", [f"mesh.level={args.level}",
                                                 f"shell.slenderness={args.slenderness}"])
    base_kappa = cfg.collapse.contact.stiffness
    model = build_model(cfg.shell, cfg.mesh, cfg.imperfection, comm)
    h = cfg.shell.thickness
    p_ci = cfg.shell.material.p_classical(cfg.shell.slenderness)
    mu = model.reference_volume * (1.0 - args.dV)
    disp = read_vtu_array(args.shape, "displacement")

    def solve(kappa, w):
        problem = CollapseProblem(model, replace(cfg.collapse.contact, stiffness=kappa))
        if w is None:
            w = problem.state_from_limit(disp)
        its, index = problem.solve_at(w, mu)
        obs = problem.observe(w, mu)
        rec = _Recorder(model, problem, cfg)
        x = rec.shape(w)
        c = problem.contact
        row = {"kappa": kappa, "newton_its": its, "n_negative": index,
               "dV_over_V0": obs["dV_over_V0"], "pressure_over_pci": obs["pressure"] / p_ci,
               "energy_membrane": obs["energy_membrane"], "energy_bending": obs["energy_bending"],
               "energy_contact": obs["energy_contact"],
               "energy_elastic": obs["energy_membrane"] + obs["energy_bending"],
               "min_gap_over_h": obs["min_gap_over_h"],
               "min_gap_brute_over_h": brute_force_min_gap(rec.X, x, rec.exclusion) / h,
               "contact_area": obs["contact_area"], "n_contact_pairs": obs["n_contact_pairs"],
               "contact_range_over_h": c.delta / h,
               "limit_displacement_change_over_h": float(np.abs(x - rec.X - disp).max() / h)}
        print(" ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in row.items()), flush=True)
        return row, w

    base_row, w_base = solve(base_kappa, None)
    rows = [base_row]
    for direction in (sorted(k for k in args.kappa if k > base_kappa),
                      sorted((k for k in args.kappa if k < base_kappa), reverse=True)):
        w = w_base.copy()
        for kappa in direction:
            row, w = solve(kappa, w)
            rows.append(row)
    rows.sort(key=lambda r: r["kappa"])
    # observed rates of the successive differences (kappa doubles between rows)
    rates = {}
    for name in ("energy_elastic", "pressure_over_pci", "min_gap_over_h", "contact_area"):
        v = np.array([r[name] for r in rows])
        d = np.abs(np.diff(v))
        rates[name] = [float(np.log2(d[i] / d[i + 1])) if d[i + 1] > 0 else None
                       for i in range(len(d) - 1)]
    out = {"meta": {**provenance(), "shape": args.shape, "level": args.level,
                    "slenderness": args.slenderness, "dV_over_V0": args.dV},
           "rows": rows, "observed_rates_per_doubling": rates}
    with atomic_path(args.out) as tmp, open(tmp, "w") as fh:
        json.dump(out, fh, indent=1, default=float)
    print(json.dumps(rates))


if __name__ == "__main__":
    main()
