"""Principal stretches and membrane convexity of the states kept by a collapse sweep's
points, for points run before the collapse recorded them per step.

    python scripts/point_stretches.py OUT_DIR --config jobs/collapse_study.toml \
        --out OUT_DIR/stretches.json [--set KEY=VALUE ...]

For every ``OUT_DIR/points/<slug>.nc`` that holds a final shape, and every
``<slug>.ckpt.npz`` (its last accepted state ``w``, a descent's state ``w_descent`` and
its saved shapes), the smallest and largest principal stretch of the mid-surface over
all quadrature points and the smallest membrane convexity
(:func:`pshell.analysis.strain.membrane_extremes`, below 0 where the
membrane law has softened).  The model is built from ``--config`` and the ``--set``
overrides of the sweep's ``[set]`` (e.g. ``shell.area_barrier=0.8``) with the slug's
``lam`` and ``slenderness`` and the level in the file (level 4 for checkpoints, the
sweep's level).  One rank (shapes are turned
back into states serially).  The JSON records commit, date, machine and command.

``--write`` also adds ``stretch_min_final`` and ``stretch_max_final`` (with
``stretch_source``, this script's commit and date) and ``membrane_convexity_final``
(with ``convexity_source``) to the point files that lack them, so that the merged sweep
shows them for every finished point (a point run with the current code has them from
its own records).  The attributes are added in place with
netCDF4 (append mode), so nothing else in the file changes; one rank only.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import sys

import numpy as np


def _model(config: str, sets: list[str], lam: float, slenderness: float, level: int):
    from petsc4py import PETSc

    from pshell.config import load_config
    from pshell.problems.collapse import CollapseProblem
    from pshell.shell.model import build_model

    cfg = load_config(config, [*sets, f"shell.lam={lam}", f"shell.slenderness={slenderness}",
                               f"mesh.level={level}"])
    model = build_model(cfg.shell, cfg.mesh, cfg.imperfection, PETSc.COMM_WORLD)
    return model, CollapseProblem(model, cfg.collapse.contact)


def _add_attrs(path: str, attrs: dict) -> None:
    """Add global attributes to a netCDF file in place (nothing else is rewritten)."""
    import netCDF4

    with netCDF4.Dataset(path, "a") as nc:
        for key, value in attrs.items():
            nc.setncattr(key, value)


def main() -> None:
    import petsc4py

    petsc4py.init(sys.argv[:1])
    import xarray as xr

    from pshell.analysis.strain import SVK_SOFTENING_STRETCH, membrane_extremes
    from pshell.io import atomic_path, provenance
    from pshell.shell.model import limit_points

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir")
    ap.add_argument("--config", required=True)
    ap.add_argument("--level", type=int, default=4, help="mesh level of the checkpoints")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override of the sweep's [set] (repeatable)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--write", action="store_true",
                    help="add the final state's stretches to point files that lack them")
    args = ap.parse_args()
    from petsc4py import PETSc

    if PETSc.COMM_WORLD.getSize() > 1:
        # the limit map is inverted serially, and every rank would print and write
        print("point_stretches.py runs on one rank", file=sys.stderr)
        sys.exit(2)
    prov = provenance()
    results = []
    files = sorted(glob.glob(os.path.join(args.sweep_dir, "points", "*.nc"))
                   + glob.glob(os.path.join(args.sweep_dir, "points", "*.ckpt.npz")))
    for path in files:
        name = os.path.basename(path)
        m = re.match(r"lam([0-9.]+)_slenderness([0-9.]+)\.(nc|ckpt\.npz)$", name)
        if m is None:
            continue
        lam, rh = float(m.group(1)), float(m.group(2))
        states = {}
        has = set()     # attributes the point file has already (checkpoints: not written)
        if name.endswith(".nc"):
            with xr.open_dataset(path) as ds:
                if "final_points" not in ds:
                    continue
                level = int(ds.attrs["mesh_level"])
                model, prob = _model(args.config, args.set, lam, rh, level)
                # limit positions of the reference surface, original vertex order
                ref = limit_points(model, np.zeros_like(model.local.points))[:, 0]
                disp = ds["final_points"].values - ref
                dv = float(ds["dV_over_V0"].values[-1])
                states[f"final, dV/V0 = {dv:.4f}"] = prob.state_from_limit(disp)
                has = set(ds.attrs)
        else:
            model, prob = _model(args.config, args.set, lam, rh, args.level)
            with np.load(path) as z:
                meta = json.loads(str(z["meta"]))
                dv = meta["rows"][-1]["dV_over_V0"]
                for key in sorted(z.files):
                    if key.startswith("shape_"):
                        states[f"saved shape, dV/V0 = {key[6:]}"] = prob.state_from_limit(z[key])
                if meta.get("layout") == "natural":
                    states[f"last accepted state, dV/V0 = {dv:.4f}"] = prob.scatter_natural(
                        z["w"])
                    if "w_descent" in z.files:
                        states["inside a descent from it"] = prob.scatter_natural(
                            z["w_descent"])
                else:   # older checkpoints: states in their run's partition order
                    print(f"{name}: only its saved shapes are read (its states are in the "
                          "partition order of the run that wrote it)", flush=True)
        for what, w in states.items():
            u = prob.asm.local_displacement(w)
            lo, hi, kappa = membrane_extremes(model, u)
            results.append({"file": name, "lam": lam, "slenderness": rh, "state": what,
                            "stretch_min": lo, "stretch_max": hi,
                            "below_svk_softening": bool(lo < SVK_SOFTENING_STRETCH),
                            "membrane_convexity_min": kappa,
                            "convexity_below_zero": bool(kappa < 0.0)})
            print(f"{name:34s} {what:42s} stretch {lo:.4f} .. {hi:.4f}  "
                  f"convexity {kappa:.4f}", flush=True)
            if not (args.write and what.startswith("final") and name.endswith(".nc")):
                continue
            source = f"scripts/point_stretches.py at {prov['git_commit']}, {prov['date_utc']}"
            add = {}
            if "stretch_min_final" not in has:
                add.update(stretch_min_final=lo, stretch_max_final=hi, stretch_source=source)
            if "membrane_convexity_final" not in has:
                add.update(membrane_convexity_final=kappa, convexity_source=source)
            if add:
                _add_attrs(path, add)
    doc = {"what": __doc__.splitlines()[0], "svk_softening_stretch": SVK_SOFTENING_STRETCH,
           "command": " ".join(["python"] + sys.argv), "results": results, **prov}
    with atomic_path(args.out) as tmp, open(tmp, "w") as fh:
        json.dump(doc, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
