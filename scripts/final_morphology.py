"""The final shapes of a collapse sweep's points classified at several depth thresholds.

    python scripts/final_morphology.py OUT_DIR --config jobs/collapse_study.toml \
        --out OUT_DIR/final_morphology.json [--set KEY=VALUE ...] [--thresholds 1 2 4 8]

Until 35bc930 the collapse recorder counted as an indentation every connected region
deeper than ``2 h`` below the convex hull and larger than ``pi R h`` (the area of one
buckling dimple).  In a deep final state small depressions at the rim passed both limits
and turned a single indentation into "multiple", and a shallow indentation fell into
pieces.  The current rule (:func:`pshell.analysis.morphology.classify`) is a double
threshold (a region deeper than h that is deeper than 2 h somewhere, split only where
its deep parts rise more than 2 h above the saddle between them) with a ripple filter (at
least a tenth of the largest indentation's area).  For every
``OUT_DIR/points/<slug>.nc`` with a final shape this script classifies that shape again
with the thresholds given (in units of h; the area limit stays ``pi R h``), by the
current rule and by the rule before 35bc930 (one threshold, no ripple filter), and lists,
per threshold, the phase and each indentation's area (as a fraction of the reference
surface), depth (in h) and polar angle.  The model (reference limit surface, h, the
orthotropy axis) is built from ``--config`` with the sweep's ``[set]`` overrides and the
slug's ``lam`` and ``slenderness`` at the file's level.  One rank.  The JSON records
commit, date, machine and command.

``--write`` sets the final morphology of each point file (``final_phase``,
``final_n_indentations``, ``final_ridge_corners``: what the merged sweep shows) to the
classification at 2 h with the current :func:`~pshell.analysis.morphology.classify`
keeps the values the run recorded as ``*_recorded`` (once) and adds
``final_morphology_source`` (this script's commit and date).  The per-step counts of the
run (``transient``, ``max_indentations``) are not changed.  Each file is edited as a copy
(netCDF4, append mode) that then replaces it, so an interruption leaves the old file;
one rank.  Point files are found by their names (``lam<L>_slenderness<S>.nc``).
"""

from __future__ import annotations

import argparse
import glob
import itertools
import math
import os
import re
import sys

import numpy as np

#: the classification rules listed: the current one, and the single threshold without a
#: ripple filter that the collapse recorder used before 35bc930
RULES = {"current": {}, "before": {"hysteresis": 1.0, "min_area_fraction": 0.0}}


def _write_final(path: str, mo, source: str) -> None:
    """Set the point file's final morphology attributes in place (the run's values are
    kept once as ``*_recorded``); nothing else in the file changes."""
    import shutil

    from pshell.io import atomic_path

    new = {"final_phase": mo.phase, "final_n_indentations": mo.n_indentations,
           "final_ridge_corners": mo.ridge_corners}
    with atomic_path(path) as tmp:
        shutil.copy2(path, tmp)
        _set_attrs(tmp, new, source)
    print(f"{os.path.basename(path)}: final morphology {mo.phase}, {mo.n_indentations} "
          f"indentation(s), N = {mo.ridge_corners}", flush=True)


def _set_attrs(path: str, new: dict, source: str) -> None:
    import netCDF4

    with netCDF4.Dataset(path, "a") as nc:
        for key, value in new.items():
            if key + "_recorded" not in nc.ncattrs():
                nc.setncattr(key + "_recorded", nc.getncattr(key))
            nc.setncattr(key, value)
        nc.setncattr("final_morphology_source", source)


def main() -> None:
    import petsc4py

    petsc4py.init(sys.argv[:1])
    import xarray as xr
    from petsc4py import PETSc

    from pshell.analysis.morphology import HYSTERESIS, RIPPLE_AREA_FRACTION, classify
    from pshell.config import load_config
    from pshell.io import atomic_path, provenance
    from pshell.shell.model import build_model, limit_points

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir")
    ap.add_argument("--config", required=True)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override of the sweep's [set] (repeatable)")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[1.0, 2.0, 4.0, 8.0],
                    help="depth thresholds in units of h (default 1 2 4 8)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--write", action="store_true",
                    help="set the point files' final morphology to the 2 h classification")
    args = ap.parse_args()
    if PETSc.COMM_WORLD.getSize() > 1:
        print("final_morphology.py runs on one rank", file=sys.stderr)
        sys.exit(2)
    if not args.thresholds or any(not (t > 0 and math.isfinite(t)) for t in args.thresholds):
        print(f"--thresholds must be positive numbers, got {args.thresholds}", file=sys.stderr)
        sys.exit(2)
    prov = provenance()
    results = []
    for path in sorted(glob.glob(os.path.join(args.sweep_dir, "points", "*.nc"))):
        m = re.match(r"lam([0-9.]+)_slenderness([0-9.]+)\.nc$", os.path.basename(path))
        if m is None:
            continue
        lam, rh = float(m.group(1)), float(m.group(2))
        with xr.open_dataset(path) as ds:
            if "final_points" not in ds:
                continue
            level = int(ds.attrs["mesh_level"])
            x, tris = ds["final_points"].values, ds["triangles"].values
            dv = float(ds["dV_over_V0"].values[-1])
        cfg = load_config(args.config, [*args.set, f"shell.lam={lam}",
                                        f"shell.slenderness={rh}", f"mesh.level={level}"])
        model = build_model(cfg.shell, cfg.mesh, cfg.imperfection, PETSc.COMM_WORLD)
        X = limit_points(model, np.zeros_like(model.local.points))[:, 0]
        h = cfg.shell.thickness
        area0 = 4.0 * math.pi     # reference sphere of radius 1
        for (rule, kw), t in itertools.product(RULES.items(), args.thresholds):
            mo = classify(X, x, tris, axis=cfg.shell.axis, threshold=t * h,
                          min_area=math.pi * h, **kw)
            ind = [{"area_fraction": i.area / area0, "depth_over_h": i.depth / h,
                    "polar_angle_deg": i.polar_angle, "location": i.location}
                   for i in mo.indentations]
            results.append({"file": os.path.basename(path), "lam": lam, "slenderness": rh,
                            "dV_over_V0": dv, "rule": rule, "threshold_over_h": t,
                            "phase": mo.phase,
                            "n_indentations": mo.n_indentations,
                            "ridge_corners": mo.ridge_corners, "indentations": ind})
            sizes = ", ".join(f"{i['area_fraction']:.3f}/{i['depth_over_h']:.1f}h"
                              for i in ind)
            print(f"{os.path.basename(path):28s} {rule:7s} threshold {t:4g} h: {mo.phase:8s} "
                  f"{mo.n_indentations:2d}  (area fraction/depth: {sizes})", flush=True)
        if args.write:
            mo = classify(X, x, tris, axis=cfg.shell.axis, threshold=2.0 * h,
                          min_area=math.pi * h)
            _write_final(path, mo, f"scripts/final_morphology.py at {prov['git_commit']}, "
                         f"{prov['date_utc']}: classify at 2 h, min_area pi R h, "
                         f"min_area_fraction {RIPPLE_AREA_FRACTION}, hysteresis {HYSTERESIS}, "
                         "prominence test")
    import json

    with atomic_path(args.out) as tmp, open(tmp, "w") as fh:
        json.dump({"provenance": {**prov, "command": " ".join(sys.argv)},
                   "points": results}, fh, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
