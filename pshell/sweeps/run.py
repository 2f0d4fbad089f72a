"""Running a sweep: one communicator split into groups of K ranks, one file per point.

``run_sweep`` is collective over the communicator it is given (one
``mpiexec`` for the whole sweep).  Its ranks are split into ``G = size / K``
groups of ``K`` consecutive ranks; the points still to run are listed in
their fixed order and group ``g`` takes points ``g, g + G, g + 2G, ...`` of
that list, so the assignment is a pure function of the spec, the files
already present and ``K`` (no queue, no coordinator).  A Slurm job array runs
the same spec with ``--part I/N``: task ``I`` owns the points whose index is
``I`` modulo ``N``.

Each point's result is written by its group's first rank to
``OUT/points/<slug>.nc`` atomically (the run Dataset of ``pshell run`` plus
``sweep_*`` attributes; ParaView shapes beside it as ``output.shapes``
asks).  A point that raises is recorded as a small Dataset with
``sweep_status = "failed"`` and the error message; the other points go on.
With ``resume``, points whose file holds ``done`` for the same config hash
are skipped, everything else runs again; the final merged Dataset is the
same as that of an uninterrupted sweep (apart from wall times).

A collapse point (``load.control = "collapse"``) runs
:func:`pshell.jobs.collapse.run_collapse`, which writes a checkpoint
``OUT/points/<slug>.ckpt.npz`` every ``collapse.checkpoint_interval`` seconds;
a killed sweep resumed with ``resume`` continues a half-done point from it
(when it was written for the same config on the same number of ranks; else the
point starts again).  The point file holds the collapse Dataset and its final
shape (:func:`add_final_shape`), no VTU files; the checkpoint is deleted once
the point is written.  A collapse that stops before its target (a located loss
of stability it cannot leave, ``max_steps``) is recorded as failed, with its
Dataset, and its checkpoint is kept.

Limitation: a point that fails on only some ranks of its group while the
others wait in a collective call cannot be recovered from inside MPI; the
sweep then hangs or aborts and ``--resume`` starts again after it.
"""

from __future__ import annotations

import glob
import json
import logging
import os
import time
from dataclasses import dataclass

import numpy as np

from pshell.errors import InputError
from pshell.sweeps.points import POINTS, point_path, point_status
from pshell.sweeps.spec import SweepPoint, SweepSpec

log = logging.getLogger(__name__)

RUNNING = ".running"
#: a temporary file older than this (s) is left from a killed writer (a write takes < 1 s)
STALE_TMP_S = 600.0


@dataclass(frozen=True)
class SweepProgress:
    """What rank 0 knows of the sweep: counts of this session's points and the ETA."""

    total: int  # points of the spec (this part)
    skipped: int  # already done before this session
    done: int
    failed: int
    running: int
    remaining: int  # not started yet
    elapsed_s: float
    eta_s: float  # nan until a point has finished


class _Monitor:
    """Counts finished and running points from the files (rank 0 only, throttled)."""

    def __init__(self, out, todo, total, skipped, callback, interval=2.0):
        """``interval``: seconds between two looks at the files."""
        self.out, self.todo, self.total, self.skipped = out, todo, total, skipped
        self.callback, self.interval = callback, interval
        self.t0 = time.perf_counter()
        self.last = -np.inf
        self.finished: dict[str, str] = {}

    def poll(self, force: bool = False) -> SweepProgress | None:
        """Count and report (at most every ``interval`` s unless ``force``); a failure to
        look or to report is logged, never raised into the run that called it."""
        try:
            return self._poll(force)
        except Exception:
            log.debug("progress poll failed", exc_info=True)
            return None

    def _poll(self, force: bool) -> SweepProgress | None:
        now = time.perf_counter()
        if self.callback is None or (not force and now - self.last < self.interval):
            return None
        self.last = now
        for p in self.todo:
            if p.slug not in self.finished and os.path.exists(point_path(self.out, p)):
                status = point_status(self.out, p)
                if status in ("done", "failed"):  # else unreadable for now: look again
                    self.finished[p.slug] = status
        running = sum(1 for p in self.todo if p.slug not in self.finished
                      and os.path.exists(os.path.join(self.out, RUNNING, p.slug)))
        n_fin = len(self.finished)
        failed = sum(1 for s in self.finished.values() if s == "failed")
        remaining = len(self.todo) - n_fin - running
        elapsed = now - self.t0
        eta = elapsed / n_fin * (len(self.todo) - n_fin) if n_fin else float("nan")
        state = SweepProgress(total=self.total, skipped=self.skipped, done=n_fin - failed,
                              failed=failed, running=running, remaining=remaining,
                              elapsed_s=elapsed, eta_s=eta)
        self.callback(state)
        return state


def _prepare(spec: SweepSpec, out: str, resume: bool, part: tuple[int, int]):
    """Rank 0: the points to run (or an error message)."""
    mine = [p for p in spec.points if p.index % part[1] == part[0]]
    status = {p.slug: point_status(out, p) for p in mine}
    if not resume:
        present = [p for p in mine if os.path.exists(point_path(out, p))
                   or (p.config.control == "collapse"
                       and os.path.exists(_checkpoint(point_path(out, p))))]
        if present:
            return None, (f"output folder {out!r} already holds {len(present)} of this "
                          f"sweep's point file(s) or checkpoint(s); add --resume to finish "
                          f"that sweep, or choose another --out")
    todo = [p for p in mine if status[p.slug] != "done"]
    os.makedirs(os.path.join(out, POINTS), exist_ok=True)
    os.makedirs(os.path.join(out, RUNNING), exist_ok=True)
    # temporary files of a killed run; young ones may belong to a concurrent array task
    for path in glob.glob(os.path.join(out, POINTS, ".tmp-*")) + glob.glob(
            os.path.join(out, ".tmp-*")):
        if time.time() - os.path.getmtime(path) > STALE_TMP_S:
            os.unlink(path)
    for p in todo:  # a stale failure record or running mark of a point run again
        for path in (point_path(out, p), os.path.join(out, RUNNING, p.slug)):
            if os.path.exists(path):
                os.unlink(path)
    return [p.index for p in todo], len(mine) - len(todo)


def _failure(point: SweepPoint, spec: SweepSpec, error: str, wall: float, n_ranks: int):
    import xarray as xr

    from pshell.io import provenance

    return xr.Dataset(attrs={**_point_attrs(point, spec, "failed"), "error": error,
                             "wall_time_s": wall, "n_ranks": n_ranks, **provenance()})


def _point_attrs(point: SweepPoint, spec: SweepSpec, status: str) -> dict:
    where = {a.key: v for a, v in zip(spec.axes, point.values, strict=True)}
    return {"sweep_status": status, "sweep_config_hash": point.config_hash,
            "sweep_index": point.index, "sweep_slug": point.slug, "sweep_spec": spec.path,
            "sweep_point": json.dumps(where)}


def _run_point(point: SweepPoint, spec: SweepSpec, out: str, group, step_callback) -> str:
    """Run one point on ``group`` (mpi4py communicator); its status."""
    from petsc4py import PETSc

    from pshell.io import write_run
    from pshell.jobs.run import run_continuation

    mark = os.path.join(out, RUNNING, point.slug)
    if group.rank == 0:
        try:
            open(mark, "w").close()
        except OSError:
            log.debug("no running mark for %s", point.slug, exc_info=True)
    t0 = time.perf_counter()
    path = point_path(out, point)
    collapse = point.config.control == "collapse"
    error, ds, shapes = None, None, None
    try:
        if collapse:
            ds, error = _run_collapse(point, path, group, step_callback)
            shapes = []  # the final shape is in the Dataset; no VTU files
        else:
            ds, shapes = run_continuation(point.config, PETSc.Comm(group),
                                          progress=step_callback)
    except Exception as exc:  # a failed point is recorded; the sweep goes on
        log.debug("point %s failed", point.slug, exc_info=True)
        error = f"{type(exc).__name__}: {exc}".splitlines()[0]
    errors = [e for e in group.allgather(error) if e]
    status = "failed" if errors else "done"
    if group.rank == 0:  # no collective call follows: a failure here must not escape
        if not errors:
            try:
                ds.attrs.update(_point_attrs(point, spec, "done"))
                write_run(ds, path, shapes)
                if collapse:
                    _remove(_checkpoint(path))  # the point is complete: no resume needed
            except Exception as exc:
                errors = [f"writing the result failed: {type(exc).__name__}: {exc}"]
                status, ds = "failed", None
        if errors:
            log.warning("point %s failed: %s", point.slug, errors[0])
            try:
                from pshell.io import atomic_path

                if ds is None:
                    ds = _failure(point, spec, errors[0], time.perf_counter() - t0, group.size)
                else:  # a collapse that stopped before its target: keep what it did
                    ds.attrs.update({**_point_attrs(point, spec, "failed"), "error": errors[0]})
                with atomic_path(path) as tmp:
                    ds.to_netcdf(tmp, engine="netcdf4")
            except Exception:
                log.warning("point %s: its failure could not be recorded", point.slug,
                            exc_info=True)
        _remove(mark)  # only the progress count used it
    return status


def _remove(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass  # not there (never made, or gone)


def _checkpoint(path: str) -> str:
    from pshell.jobs.checkpoint import checkpoint_path

    return checkpoint_path(path)


def _usable_checkpoint(point: SweepPoint, path: str, n_ranks: int) -> bool:
    """Group rank 0: whether the point's checkpoint exists and can be resumed (same
    config, same number of ranks); one that cannot is removed, and the point starts
    from the beginning."""
    from pshell.jobs.checkpoint import config_hash, unusable

    ckpt = _checkpoint(path)
    if not os.path.exists(ckpt):
        return False
    why = None
    try:
        with np.load(ckpt) as z:
            meta = json.loads(str(z["meta"]))
        why = unusable(meta, config_hash(point.config), n_ranks)
    except Exception as exc:  # rank 0 alone: must not escape before the group's bcast
        why = f"it cannot be read ({type(exc).__name__}: {exc})"
    if why is None:
        return True
    log.warning("point %s: checkpoint %s not resumed (%s); starting again", point.slug,
                ckpt, why)
    _remove(ckpt)
    return False


def _run_collapse(point: SweepPoint, path: str, group, step_callback):
    """Run a collapse point on ``group`` (collective), resuming from its checkpoint.

    Returns
    -------
    ds : xarray.Dataset or None
        On group rank 0 the collapse Dataset with the final shape added
        (``final_points``, ``final_radial_displacement``, ``triangles``); else None.
    error : str or None
        Why the point is not done (the run stopped before its target), else None.
    """
    from petsc4py import PETSc

    from pshell.jobs.collapse import run_collapse

    resume = group.bcast(_usable_checkpoint(point, path, group.size) if group.rank == 0
                         else None, root=0)
    ds, shapes = run_collapse(point.config, PETSc.Comm(group), out=path, resume=resume,
                              progress=lambda _row, _jumps: step_callback(point, None))
    if group.rank != 0:
        return None, None
    if not ds.attrs.get("finished"):
        x = float(ds.dV_over_V0.values[-1]) if ds.sizes.get("step") else float("nan")
        return ds, (f"collapse stopped at dV/V0 = {x:.4f} before the target "
                    f"{point.config.collapse.target:g}: {ds.attrs.get('stop_message', '?')}")
    add_final_shape(ds, shapes)
    return ds, None


def add_final_shape(ds, shapes) -> None:
    """Store the last saved shape of a collapse run compactly in its Dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        The collapse Dataset (changed in place): gains ``final_points`` (dims
        ``vertex``, ``xyz``; limit-surface positions, units of R, float32),
        ``final_radial_displacement`` (``vertex``; units of R, float32),
        ``triangles`` (``face``, ``corner``; int32 vertex indices), all
        compressed in the file, and the attributes ``final_shape_dV_over_V0``
        and ``final_dimple_direction`` (unit vector: the mean reference
        position of the points displaced inward by more than half the most,
        where the deepest indentation came from; absent without inward
        displacement).
    shapes : list of (str, dict)
        As :func:`pshell.jobs.collapse.run_collapse` returns them: labels
        ``"dV0.90"`` and dicts with ``points``, ``triangles`` and
        ``point_data["radial_displacement"]``; the one of the largest ΔV/V0 is
        stored.
    """
    if not shapes:
        raise ValueError("the collapse run saved no shape")
    label, shape = max(shapes, key=lambda item: float(item[0].removeprefix("dV")))
    ds["final_points"] = (("vertex", "xyz"), np.asarray(shape["points"], dtype=np.float32),
                          {"long_name": "limit-surface positions of the last state",
                           "units": "R"})
    ds["final_radial_displacement"] = (
        "vertex", np.asarray(shape["point_data"]["radial_displacement"], dtype=np.float32),
        {"long_name": "radial displacement of the last state (outward > 0)", "units": "R"})
    ds["triangles"] = (("face", "corner"), np.asarray(shape["triangles"], dtype=np.int32),
                       {"long_name": "vertex indices of the triangles"})
    ds.attrs["final_shape_dV_over_V0"] = float(label.removeprefix("dV"))
    ref = shape["point_data"].get("reference")
    rad = np.asarray(shape["point_data"]["radial_displacement"], dtype=np.float64)
    if ref is not None and rad.size and rad.min() < 0:
        d = np.asarray(ref, dtype=np.float64)[rad <= 0.5 * rad.min()].mean(axis=0)
        if np.linalg.norm(d) > 0:
            ds.attrs["final_dimple_direction"] = d / np.linalg.norm(d)
    for name in ("final_points", "final_radial_displacement", "triangles"):
        ds[name].encoding.update(zlib=True, complevel=4)


def run_sweep(spec: SweepSpec, comm, out: str, ranks_per_run: int = 1, resume: bool = False,
              part: tuple[int, int] = (0, 1), progress=None):
    """Run (or resume) the sweep; collective over ``comm``.

    Parameters
    ----------
    spec : SweepSpec
        The validated sweep.
    comm : petsc4py.PETSc.Comm or mpi4py.MPI.Comm
        All ranks of the sweep.
    out : str
        Output folder (created); points go to ``out/points``.
    ranks_per_run : int
        K, the ranks of each run; ``comm.size`` must be a multiple of K.
    resume : bool
        Run only points that are missing, failed or computed for another config; else
        the folder must hold none of this sweep's point files.
    part : tuple of int
        ``(I, N)``: run only the points with index ``I`` mod ``N`` (job arrays).  With
        ``N > 1`` nothing is merged (the tasks would race; ``--merge-only`` does it).
    progress : callable or None
        Called on rank 0 with a :class:`SweepProgress`, at most every 2 s.

    Returns
    -------
    dataset : xarray.Dataset or None
        On rank 0 the merged Dataset (also written to ``out/sweep.nc``) when ``N = 1``;
        else ``None``.
    n_failed : int
        Points of this session that did not end ``done`` (every rank).
    """
    from pshell.sweeps.merge import write_merged

    mpi = comm.tompi4py() if hasattr(comm, "tompi4py") else comm
    if ranks_per_run < 1 or mpi.size % ranks_per_run:
        raise InputError(f"--ranks-per-run must divide the number of ranks ({mpi.size}), "
                         f"got {ranks_per_run}")
    todo, info = None, None
    if mpi.rank == 0:
        try:
            todo, info = _prepare(spec, out, resume, part)
        except OSError as exc:
            todo, info = None, f"output folder {out!r} cannot be used ({exc.strerror})"
        except Exception as exc:  # every rank must hear of it, or the others wait forever
            todo, info = None, f"output folder {out!r} cannot be used ({exc})"
    todo, info = mpi.bcast((todo, info), root=0)
    if todo is None:
        raise InputError(info)
    n_groups = mpi.size // ranks_per_run
    color = mpi.rank // ranks_per_run
    group = mpi.Split(color, mpi.rank)
    points = [spec.points[i] for i in todo]
    monitor = None
    if mpi.rank == 0:
        total = sum(1 for p in spec.points if p.index % part[1] == part[0])
        monitor = _Monitor(out, points, total, info, progress)
        monitor.poll(force=True)

    def on_step(_point, _branch):
        if monitor is not None:
            monitor.poll()

    try:
        for point in points[color::n_groups]:
            _run_point(point, spec, out, group, on_step)
            on_step(None, None)
    finally:
        group.Free()
    req = mpi.Ibarrier()
    while not req.Test():
        if monitor is not None:
            monitor.poll()
        time.sleep(0.2)
    ds, error, n_failed = None, None, 0
    if mpi.rank == 0:
        monitor.poll(force=True)
        try:
            n_failed = sum(1 for p in points if point_status(out, p) != "done")
            if part[1] == 1:  # array tasks leave the merge to the --merge-only job
                ds = write_merged(spec, out)
        except Exception as exc:
            error = f"merging {out!r} failed: {type(exc).__name__}: {exc}"
    error, n_failed = mpi.bcast((error, n_failed), root=0)
    if error:
        raise OSError(error)
    return ds, n_failed
