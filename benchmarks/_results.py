"""Result files of the benchmarks: JSON rows with the machine and code they ran on.

Every row carries the git commit of the code that measured it, and the file's ``meta``
the machine, date, command and ranks.  A benchmark that resumes from its earlier file
keeps only the rows of the present code (:func:`read_rows`): a re-run replaces the rows
of older code instead of mixing them into one table.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pshell.io import _git_commit  # noqa: E402


def machine_meta(**extra) -> dict:
    """Host, CPU count, date, code and command line (plus ``extra``, e.g. ranks)."""
    return {"machine": platform.node(), **extra, "cpus": os.cpu_count(),
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "git_commit": _git_commit(), "command_line": " ".join(sys.argv)}


def read_rows(path: str) -> list[dict]:
    """The rows of an earlier result file measured by the present code (empty if there
    is none), for resuming; rows of other code are dropped (and said so on stderr)."""
    if not os.path.exists(path):
        return []
    with open(path) as fh:
        rows = json.load(fh).get("rows", [])
    now = _git_commit()
    kept = [r for r in rows if r.get("git_commit") == now]
    if len(kept) < len(rows):
        print(f"{path}: {len(rows) - len(kept)} row(s) of other code dropped (they are "
              f"measured again)", file=sys.stderr)
    return kept


def write_rows(path: str, rows: list[dict], meta: dict | None = None) -> None:
    """Write ``{"meta": meta, "rows": rows}`` (no meta when None) atomically; rows without
    a ``git_commit`` get the present one."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    now = _git_commit()
    rows = [r if "git_commit" in r else {**r, "git_commit": now} for r in rows]
    data = {"rows": rows} if meta is None else {"meta": meta, "rows": rows}
    with open(path + ".tmp", "w") as fh:
        json.dump(data, fh, indent=1)
    os.replace(path + ".tmp", path)
