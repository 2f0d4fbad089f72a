"""Write the records of a collapse checkpoint (a run still going, or stopped) as a
partial Dataset, so that its numbers can be quoted before the run ends.

    python scripts/checkpoint_summary.py CKPT.npz OUT.nc --commit C --command "..."

The Dataset holds the per-step and per-jump records of the checkpoint and says
where they came from (checkpoint, commit of the code that ran, machine, ranks,
command, date of the checkpoint file).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform

import numpy as np
import xarray as xr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("out")
    ap.add_argument("--commit", required=True)
    ap.add_argument("--command", required=True)
    args = ap.parse_args()
    with np.load(args.checkpoint) as z:
        meta = json.loads(str(z["meta"]))
    rows, jumps = meta["rows"], meta["jumps"]
    # a resumed run's later records may hold variables its first ones lack (NaN there)
    keys = dict.fromkeys(k for r in rows for k in r if k != "phase")
    data = {k: ("step", np.array([r.get(k, np.nan) for r in rows])) for k in keys}
    data["phase"] = ("step", np.array([r["phase"] for r in rows], dtype=str))
    for k in (jumps[0] if jumps else {}):
        data[k] = ("jump", np.array([j[k] for j in jumps], dtype=float))
    ds = xr.Dataset(data, coords={"step": np.arange(len(rows))})
    when = datetime.datetime.fromtimestamp(os.path.getmtime(args.checkpoint),
                                           datetime.UTC)
    ds.attrs.update({"source": os.path.basename(args.checkpoint), "partial": 1,
                     "git_commit": args.commit, "command_line": args.command,
                     "checkpoint_date_utc": when.isoformat(timespec="seconds"),
                     "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores",
                     "mpi_ranks": int(meta["n_ranks"]), "n_jumps": len(jumps),
                     **{f"stats_{k}": v for k, v in meta["stats"].items()}})
    tmp = args.out + ".tmp"
    ds.to_netcdf(tmp)
    os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
