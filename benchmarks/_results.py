"""Result files of the benchmarks: JSON rows with the machine they ran on."""

from __future__ import annotations

import json
import os
import platform
import time


def machine_meta(**extra) -> dict:
    """Host, CPU count and date (plus ``extra``) for a result file."""
    return {"machine": platform.node(), **extra, "cpus": os.cpu_count(),
            "date": time.strftime("%Y-%m-%d %H:%M")}


def read_rows(path: str) -> list[dict]:
    """The rows of an earlier result file (empty if there is none), for resuming."""
    if not os.path.exists(path):
        return []
    with open(path) as fh:
        return json.load(fh).get("rows", [])


def write_rows(path: str, rows: list[dict], meta: dict | None = None) -> None:
    """Write ``{"meta": meta, "rows": rows}`` (no meta when None) atomically."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    data = {"rows": rows} if meta is None else {"meta": meta, "rows": rows}
    with open(path + ".tmp", "w") as fh:
        json.dump(data, fh, indent=1)
    os.replace(path + ".tmp", path)
