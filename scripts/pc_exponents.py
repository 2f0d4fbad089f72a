"""The slenderness exponent of the critical pressure, per lam, from the p_c sweeps.

    python scripts/pc_exponents.py docs/sweeps/lam_rh50.nc docs/sweeps/lam_rh90.nc ... \
        [--out docs/sweeps/pc_exponents.json]

Fits ``p_c = A (R/h)^-n`` (least squares in log-log, over the seed means of every
slenderness in the given merged sweeps) for each lam and writes n, its standard error,
the seed means and counts per slenderness, and the provenance of this script's run.
Prints a table.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys

import numpy as np
import xarray as xr

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def collect(paths: list[str]) -> dict[float, dict[float, list[float]]]:
    """``{lam: {R/h: [p_c of every done seed]}}`` from merged p_c sweeps."""
    out: dict[float, dict[float, list[float]]] = {}
    for path in paths:
        with xr.open_dataset(path) as ds:
            for lam in ds.lam.values:
                for rh in ds.slenderness.values:
                    sel = ds.sel(lam=lam, slenderness=rh)
                    done = sel.status.values == 1
                    vals = sel.p_c.values[done]
                    out.setdefault(float(lam), {}).setdefault(float(rh), []).extend(
                        float(v) for v in vals if np.isfinite(v))
    return out


def fit(by_rh: dict[float, list[float]]) -> dict:
    rh = np.array(sorted(k for k, v in by_rh.items() if v))
    mean = np.array([np.mean(by_rh[k]) for k in rh])
    x, y = np.log(rh), np.log(mean)
    (slope, icpt), cov = np.polyfit(x, y, 1, cov=True) if len(rh) > 2 else (
        np.polyfit(x, y, 1), np.full((2, 2), np.nan))
    return {"n": float(-slope), "n_stderr": float(np.sqrt(cov[0, 0])),
            "slenderness": rh.tolist(), "p_c_mean": mean.tolist(),
            "seeds": [len(by_rh[k]) for k in rh]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweeps", nargs="+")
    ap.add_argument("--out", default="docs/sweeps/pc_exponents.json")
    args = ap.parse_args()
    from pshell.io import _git_commit

    rows = {f"{lam:g}": fit(by_rh) for lam, by_rh in sorted(collect(args.sweeps).items())}
    meta = {"command_line": " ".join(sys.argv), "git_commit": _git_commit(),
            "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores",
            "mpi_ranks": 1, "sweeps": args.sweeps}
    tmp = args.out + ".tmp"
    with open(tmp, "w") as fh:
        json.dump({"meta": meta, "fits": rows}, fh, indent=1)
    os.replace(tmp, args.out)
    print(f"{'lam':>6} {'n':>7} {'+-':>7}  R/h (seeds)")
    for lam, r in rows.items():
        pts = ", ".join(f"{s:g} ({k})" for s, k in zip(r["slenderness"], r["seeds"],
                                                       strict=True))
        print(f"{lam:>6} {r['n']:7.4f} {r['n_stderr']:7.4f}  {pts}")


if __name__ == "__main__":
    main()
