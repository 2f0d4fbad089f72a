"""Checkpoints of the jobs: ``OUT.ckpt.npz`` beside the output, written atomically.

One ``.npz`` file holds the job's arrays and a JSON ``meta`` entry with the
config hash, the number of ranks and the layout tag :data:`CHECKPOINT_LAYOUT`.
States are kept in the original vertex order (``gather_natural``): a mesh is
not distributed the same way twice, so a checkpoint in PETSc's order could not
be resumed by another run.  Used by the collapse job
(:mod:`pshell.jobs.collapse`) and the continuation runs (:mod:`pshell.jobs.run`);
reading is collective and refuses, with one line (:class:`InputError`), a
checkpoint of another config, of an older layout or of another number of ranks.
"""

from __future__ import annotations

import hashlib
import json
import os
import time

import numpy as np

from pshell.config import RunConfig, hashed_table
from pshell.errors import InputError

#: checkpoints keep states in the original vertex order (the distribution of a mesh
#: differs from run to run) and no contact candidates (rebuilt at the restored state)
CHECKPOINT_LAYOUT = "natural"


def checkpoint_path(out: str) -> str:
    return os.path.splitext(out)[0] + ".ckpt.npz"


def config_hash(cfg: RunConfig) -> str:
    """Hash of the complete key table but the keys that do not change a result
    (:func:`pshell.config.hashed_table`): a checkpoint belongs to one config."""
    text = json.dumps(hashed_table(cfg.table), sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def exists(path: str, comm) -> bool:
    """Whether the checkpoint exists (rank 0 looks; collective)."""
    mpi = comm.tompi4py()
    return bool(mpi.bcast(os.path.exists(path) if mpi.rank == 0 else None, root=0))


def write(path: str, meta: dict, arrays: dict) -> None:
    """Write ``arrays`` and ``meta`` (JSON) atomically (one rank: the caller's)."""
    from pshell.io import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays, meta=np.array(json.dumps(meta, default=float)))


def read(path: str, cfg_hash: str, n_ranks: int, comm) -> dict:
    """The checkpoint's arrays and ``meta`` (parsed) on every rank (collective);
    InputError on every rank for one that cannot be read or resumed here."""
    mpi = comm.tompi4py()
    data = None
    if mpi.rank == 0:
        try:
            with np.load(path) as z:
                data = {k: z[k] for k in z.files}
            data["meta"] = json.loads(str(data["meta"]))
        except (OSError, ValueError, KeyError) as exc:
            data = f"checkpoint {path!r} cannot be read ({exc})"
    data = mpi.bcast(data, root=0)
    if isinstance(data, str):
        raise InputError(data)
    why = unusable(data["meta"], cfg_hash, n_ranks)
    if why is not None:
        raise InputError(f"checkpoint {path!r} cannot be resumed: {why} (remove it to start "
                         f"the run again)")
    return data


def unusable(meta: dict, cfg_hash: str, n_ranks: int) -> str | None:
    """Why a checkpoint with ``meta`` cannot be resumed by a run of the config of hash
    ``cfg_hash`` on ``n_ranks`` ranks (None: it can)."""
    if meta.get("layout") != CHECKPOINT_LAYOUT:
        return ("it keeps its state in the partition order of the run that wrote it (older "
                "pshell), which another run cannot reproduce")
    if meta.get("config_hash") != cfg_hash:
        return "it belongs to another configuration"
    if meta.get("n_ranks") != n_ranks:
        return f"it was written on {meta.get('n_ranks')} rank(s), this run has {n_ranks}"
    return None


def remove(path: str, comm) -> None:
    """Remove the checkpoint (rank 0; a missing one is fine)."""
    if comm.tompi4py().rank == 0:
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass


class Timer:
    """When a checkpoint is due: every ``interval`` seconds (0: at every call).
    Rank 0's clock decides (broadcast): the save is collective, and the other
    ranks' clocks run ahead of rank 0's by its time of writing the file."""

    def __init__(self, interval: float, comm):
        self.interval, self.mpi = float(interval), comm.tompi4py()
        self.last = time.perf_counter()

    def due(self) -> bool:
        late = time.perf_counter() - self.last > self.interval
        return bool(self.mpi.bcast(late if self.mpi.rank == 0 else None, root=0))

    def saved(self) -> None:
        self.last = time.perf_counter()


def pack(obj, arrays: dict):
    """``obj`` (dicts, lists, numbers, strings, None, arrays) as JSON-able data: every
    array goes into ``arrays`` under a new key ``a<N>`` and is replaced by
    ``{"__array__": key}``; numpy scalars become Python numbers (floats exactly)."""
    if isinstance(obj, np.ndarray):
        key = f"a{len(arrays)}"
        arrays[key] = obj
        return {"__array__": key}
    if isinstance(obj, dict):
        return {str(k): pack(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [pack(v, arrays) for v in obj]
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    return obj


def unpack(obj, arrays: dict):
    """The inverse of :func:`pack`."""
    if isinstance(obj, dict):
        if set(obj) == {"__array__"}:
            return np.asarray(arrays[obj["__array__"]])
        return {k: unpack(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [unpack(v, arrays) for v in obj]
    return obj
