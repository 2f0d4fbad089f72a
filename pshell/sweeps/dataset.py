"""The parts every merged sweep Dataset shares, whatever its runs: the axis coordinates,
the ``status`` flag variable (0 missing, 1 done, 2 failed) and the global attributes
(what the sweep is, its counts, provenance).  :mod:`pshell.sweeps.merge` (critical-pressure
sweeps, and the dispatch) and :mod:`pshell.sweeps.collapse` (collapse sweeps) build on it,
so that neither imports the other's internals.
"""

from __future__ import annotations

import json

import numpy as np

from pshell.sweeps.spec import SweepSpec

STATUS = ("missing", "done", "failed")


def mark_status(attrs: dict, i: int, status, error, floats: dict, ints: dict) -> bool:
    """Enter point ``i``'s state from its file's attributes: status 1 and True when
    it is done; for a failed point status 2, its error, wall time and ranks (and
    False); otherwise False (the point stays missing)."""
    if attrs.get("sweep_status") == "failed":
        status[i] = 2
        error[i] = str(attrs.get("error", ""))
        floats["wall_time_s"][i] = float(attrs.get("wall_time_s", np.nan))
        ints["n_ranks"][i] = int(attrs.get("n_ranks", -1))
        return False
    if attrs.get("sweep_status") != "done":
        return False
    status[i] = 1
    return True


def axis_coords(spec: SweepSpec) -> dict:
    """The coordinates of the sweep axes (each with its ``config_key``)."""
    return {a.name: (a.name, np.array(a.values),
                     {"config_key": a.key, "long_name": f"sweep axis {a.key}"})
            for a in spec.axes}


def status_var(spec: SweepSpec, status: np.ndarray) -> tuple:
    """The ``status`` variable (0 missing, 1 done, 2 failed) on the axes."""
    return ([a.name for a in spec.axes], status.reshape(spec.shape), {
        "long_name": "state of the run", "flag_values": np.arange(3, dtype=np.int8),
        "flag_meanings": " ".join(STATUS)})


def sweep_attrs(spec: SweepSpec, status: np.ndarray) -> dict:
    """The global attributes of a merged sweep: what it is, its counts, provenance."""
    from pshell.io import provenance

    counts = {s: int(np.sum(status == k)) for k, s in enumerate(STATUS)}
    first = dict(spec.points[0].config.table)
    template = {sec: {k: ("<axis>" if f"{sec}.{k}" in {a.key for a in spec.axes} else v)
                      for k, v in keys.items()} for sec, keys in first.items()}
    return {"Conventions": "CF-1.8", "title": f"pshell sweep {spec.name}",
            "sweep_name": spec.name, "sweep_kind": spec.kind,
            "sweep_spec": spec.path, "sweep_base": spec.base_path,
            "sweep_spec_hash": spec.spec_hash,
            "sweep_axes": json.dumps([a.key for a in spec.axes]),
            "sweep_fixed": json.dumps(dict(spec.fixed)),
            "config": json.dumps(template, default=repr),
            "n_points": len(spec.points), "n_done": counts["done"],
            "n_failed": counts["failed"], "n_missing": counts["missing"],
            **{k: v for k, v in provenance().items() if k != "command_line"}}
