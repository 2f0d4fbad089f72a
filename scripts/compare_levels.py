"""Compare collapse runs (finished Datasets or checkpoint summaries) at given volumes.

    python scripts/compare_levels.py LABEL=RUN.nc [LABEL=RUN.nc ...] --at 0.1 0.2 0.3 \
        [--jumps 3] [--out table.json]

For each run and each reduced volume ``x`` (ΔV/V₀) it prints the last stable state
recorded at or below ``x`` (states are not interpolated: a jump may lie between two
records): its ΔV/V₀, p/p_ci, total energy U/(E R³) and smallest principal stretch, and
the smallest stretch of all states up to ``x``; then the first ``--jumps`` jumps
(ΔV/V₀, p/p_ci before and after).  ``--out`` writes the same numbers as JSON, with the
provenance attributes of each file.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import xarray as xr

PROVENANCE = ("git_commit", "command_line", "checkpoint_date_utc", "date_utc", "machine",
              "mpi_ranks", "source", "partial")


def state_at(ds: xr.Dataset, x: float) -> dict | None:
    """The last record at or below ``x`` and the running smallest stretch."""
    dv = ds["dV_over_V0"].values
    idx = np.nonzero(dv <= x + 1e-12)[0]
    if idx.size == 0 or dv.max() < x - 1e-12:
        return None
    i = int(idx[-1])
    smin = ds["stretch_min"].values if "stretch_min" in ds else np.full(dv.shape, np.nan)
    return {"dV_over_V0": float(dv[i]), "pressure_over_pci": float(ds["pressure_over_pci"][i]),
            "energy_total": float(ds["energy_total"][i]), "stretch_min": float(smin[i]),
            "stretch_min_so_far": (float(np.nanmin(smin[: i + 1]))
                                   if np.isfinite(smin[: i + 1]).any() else float("nan"))}


def jumps(ds: xr.Dataset, n: int) -> list[dict]:
    if "jump_dV_over_V0" not in ds:
        return []
    return [{"dV_over_V0": float(ds["jump_dV_over_V0"][k]),
             "p_before_over_pci": float(ds["jump_pressure_before_over_pci"][k]),
             "p_after_over_pci": float(ds["jump_pressure_after_over_pci"][k])}
            for k in range(min(n, ds.sizes.get("jump", 0)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=PATH")
    ap.add_argument("--at", type=float, nargs="+", required=True)
    ap.add_argument("--jumps", type=int, default=3)
    ap.add_argument("--out")
    args = ap.parse_args()
    table = {}
    for item in args.runs:
        label, _, path = item.partition("=")
        with xr.open_dataset(path) as ds:
            ds.load()
        table[label] = {"file": os.path.relpath(path),
                        "provenance": {k: ds.attrs[k] for k in PROVENANCE if k in ds.attrs},
                        "last_dV_over_V0": float(ds["dV_over_V0"].max()),
                        "at": {f"{x:g}": state_at(ds, x) for x in args.at},
                        "jumps": jumps(ds, args.jumps)}
    for label, t in table.items():
        print(f"{label}: {t['file']} (to dV/V0 = {t['last_dV_over_V0']:.4f})")
        for x, s in t["at"].items():
            if s is None:
                print(f"  {x:>5}: not reached")
                continue
            print(f"  {x:>5}: state at {s['dV_over_V0']:.4f}  p/p_ci {s['pressure_over_pci']:.4f}"
                  f"  U {s['energy_total']:.4e}  stretch {s['stretch_min']:.4f}"
                  f"  (smallest so far {s['stretch_min_so_far']:.4f})")
        for k, j in enumerate(t["jumps"], 1):
            print(f"  jump {k}: dV/V0 {j['dV_over_V0']:.5f}  p/p_ci {j['p_before_over_pci']:.4f}"
                  f" -> {j['p_after_over_pci']:.4f}")
    if args.out:
        tmp = args.out + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(table, fh, indent=1, default=str)
        os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
