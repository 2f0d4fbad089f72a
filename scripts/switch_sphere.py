"""Branch switching at the first branch point of the perfect sphere under pressure.

    python scripts/switch_sphere.py [--level 3] [--slenderness 50] \
        [--out docs/switching/sphere_level3.json] [--steps 10]

Builds the run of ``examples/pressure.toml`` on the perfect sphere
(``[imperfection] sigma = 0``) at the given icosphere level, raises the
pressure until the first event, and tries ``continuation.switch_branch``
there.  On the perfect sphere the critical modes come in a cluster (the
``2l + 1`` spherical harmonics of degree ``l``, split by the icosahedral mesh
into small groups), so a refusal with its one-line message is the expected
answer; a simple point gives its normal form and the first ``--steps``
points of the bifurcating branch (both signs).  Writes the JSON with the
provenance of the run (rank 0).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np
import petsc4py


def main() -> None:
    petsc4py.init(sys.argv[:1])
    from petsc4py import PETSc

    sys.path.insert(0, ".")
    from continuation import Continuation, normal_form, switch_branch
    from pshell.analysis.modes import classify, critical_degree, degree_spectrum, mode_radial_fields
    from pshell.config import load_config, with_bounds
    from pshell.io import atomic_path, provenance
    from pshell.problems.controls import PressureControl
    from pshell.shell.model import build_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=3)
    ap.add_argument("--slenderness", type=float, default=50.0)
    ap.add_argument("--out", default="docs/switching/sphere_level3.json")
    ap.add_argument("--steps", type=int, default=10,
                    help="continuation steps on a switched branch")
    args = ap.parse_args()
    comm = PETSc.COMM_WORLD
    t0 = time.perf_counter()
    overrides = [f"mesh.level={args.level}", f"shell.slenderness={args.slenderness}",
                 "imperfection.sigma=0.0", "continuation.max_events=1"]
    cfg = load_config("examples/pressure.toml", overrides)
    model = build_model(cfg.shell, cfg.mesh, cfg.imperfection, comm)
    problem = PressureControl(model)
    p_ci = cfg.shell.material.p_classical(cfg.shell.slenderness)
    opts = with_bounds(cfg, p_ci, model.reference_volume)
    cont = Continuation(problem, opts)
    primary = cont.run(problem.create_vec(), 0.0)
    t_primary = time.perf_counter() - t0
    out: dict = {
        "meta": {**provenance(), "config": "examples/pressure.toml", "overrides": overrides,
                 "n_dofs": int(model.n_dofs), "p_ci": p_ci,
                 "classical_degree": critical_degree(cfg.shell.slenderness,
                                                     cfg.shell.material.nu_eff)},
        "primary": {"n_points": len(primary.points), "stop_reason": primary.stop_reason,
                    "wall_time_s": t_primary},
    }
    if not primary.events:
        out["result"] = "no event on the primary branch"
    else:
        ev = primary.events[0]
        mult = max(ev.multiplicity, 1)
        l_max = int(2.2 * out["meta"]["classical_degree"]) + 4
        dirs, dA, fields = mode_radial_fields(model, problem, ev.modes[:mult + 1])
        spec, norm2, cap = degree_spectrum(dirs, dA, fields, l_max, comm.tompi4py())
        degree, fraction, _ = classify(spec, norm2, cap)
        out["event"] = {
            "kind": ev.kind, "pressure": ev.mu, "p_over_pci": ev.mu / p_ci,
            "multiplicity": ev.multiplicity, "located": bool(ev.located),
            "n_negative": [ev.n_negative_before, ev.n_negative_after],
            "eigenvalues_nearest_0": [float(v) for v in ev.eigenvalues],
            "mode_degrees": [int(d) for d in degree],
            "mode_degree_fractions": [float(f) for f in fraction],
        }
        if ev.kind != "branch_point":
            out["result"] = f"first event is a {ev.kind}, not a branch point"
        else:
            cont.opts = replace(cont.opts, max_steps=args.steps)
            try:
                nf = normal_form(cont, ev)
            except ValueError as err:
                out["result"] = "refused"
                out["message"] = str(err)
                # the way out the message offers: an explicit mode of the cluster
                br = switch_branch(cont, ev, sign=1, mode=ev.modes[0])
                out["explicit_mode_0"] = _summary(br, p_ci)
            else:
                out["normal_form"] = {"kind": nf.kind, "a": nf.a, "b1": nf.b1, "b2": nf.b2,
                                      "b3": nf.b3, "lam": nf.lam, "mu_star": nf.mu_star,
                                      "scaled": list(nf.scaled)}
                nf.destroy()
                out["result"] = "switched"
                out["branches"] = {str(sign): _summary(switch_branch(cont, ev, sign=sign), p_ci)
                                   for sign in (1, -1)}
    out["meta"]["wall_time_s"] = time.perf_counter() - t0
    cont.destroy()
    if comm.tompi4py().rank == 0:
        with atomic_path(args.out) as tmp, open(tmp, "w") as fh:
            json.dump(out, fh, indent=1, default=float)
        print(json.dumps({k: out[k] for k in out if k in ("result", "message", "explicit_mode_0",
                                                            "normal_form")},
                         indent=1, default=float))


def _summary(br, p_ci: float) -> dict:
    """The points of a switched branch (the branch point first)."""
    pts = br.points
    return {"n_points": len(pts), "stop_reason": br.stop_reason,
            "switch_kind": br.stats.get("switch_kind", ""),
            "p_over_pci": [p.mu / p_ci for p in pts],
            "w_min": [p.observed.get("w_min", np.nan) for p in pts],
            "n_negative": [int(p.n_negative) for p in pts],
            "step_size": [p.step_size for p in pts],
            "max_residual_norm": max(p.residual_norm for p in pts),
            "events": [{"kind": e.kind, "p_over_pci": e.mu / p_ci,
                        "multiplicity": e.multiplicity} for e in br.events]}


if __name__ == "__main__":
    main()
