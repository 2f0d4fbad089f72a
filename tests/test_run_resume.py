"""Checkpointed ``pshell run`` (pressure control): runs SIGKILLed at random moments
(before the first checkpoint too, and again while resuming) and resumed with
``--resume`` give the dataset of an uninterrupted run, on one rank and on two; a
checkpoint of another config or of an older layout is refused with one line."""

import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

from continuation.arclength import MONITOR_TOL
from pshell.config import build_config
from pshell.errors import InputError
from pshell.io import read_vtu_points
from pshell.jobs import checkpoint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: a small imperfect sphere through its fold and the branch point after it (~20 steps,
#: a few seconds); a checkpoint at every step, the shape of every step kept
CONFIG = """\
[shell]
slenderness = 30
[mesh]
level = 2
[imperfection]
sigma = 0.001
[load]
control = "pressure"
[continuation]
max_steps = 30
max_events = 2
checkpoint_interval = 0
[output]
shapes = "all"
"""
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1")


def _start(args, ranks=1):
    """``pshell ARGS`` in a session of its own (so that a kill takes all its ranks)."""
    cmd = [sys.executable, "-m", "pshell", *args]
    if ranks > 1:
        cmd = ["mpiexec", "-n", str(ranks), *cmd]
    return subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)


def _finish(p) -> None:
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err.decode()


def _kill_after(p, delay: float) -> None:
    """SIGKILL the run (every process of its session) after ``delay`` seconds, unless
    it has finished by then."""
    try:
        p.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    p.stderr.close()


def _same(a: xr.Dataset, b: xr.Dataset, stem_a: str, stem_b: str, eig_rtol=1e-10) -> None:
    """Every data variable equal to 1e-10 relative to its largest magnitude (the
    monitored eigenvalues to ``eig_rtol``; at least 1e-14, the residual norms being
    roundoff), and the shape files.  (A value near 0 such as ``tangent_mu`` at a fold
    differs by roundoff relative to itself between two 2-rank runs: 5e-9 was seen.)"""
    assert a.sizes == b.sizes
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        x, y = a[name].values, b[name].values
        if x.dtype.kind in "fc":
            tol = eig_rtol if name == "eig" else 1e-10
            atol = max(tol * float(np.nanmax(np.abs(x), initial=0.0)), 1e-14)
            assert np.allclose(x, y, rtol=tol, atol=atol, equal_nan=True), name
        else:
            assert np.array_equal(x, y), name
    assert a.attrs["shape_files"] == b.attrs["shape_files"].replace(
        os.path.basename(stem_b), os.path.basename(stem_a))
    for name in a.attrs["shape_files"].split():
        other = name.replace(os.path.basename(stem_a), os.path.basename(stem_b))
        pa = read_vtu_points(os.path.join(os.path.dirname(stem_a), name))
        pb = read_vtu_points(os.path.join(os.path.dirname(stem_b), other))
        assert np.allclose(pa, pb, rtol=0, atol=1e-12), name


def _uninterrupted(folder, ranks=1):
    cfg = os.path.join(folder, "run.toml")
    with open(cfg, "w") as fh:
        fh.write(CONFIG)
    out = os.path.join(folder, "ref.nc")
    t0 = time.perf_counter()
    _finish(_start(["run", cfg, "-o", out, "--no-progress"], ranks))
    assert not os.path.exists(checkpoint.checkpoint_path(out))  # removed once written
    return cfg, out, time.perf_counter() - t0


def _killed_and_resumed(cfg, out, delays, ranks=1) -> bool:
    """Start the run, kill it after ``delays[0]``, resume it killed after each further
    delay, then resume it to the end; whether a checkpoint was there at the end."""
    args = ["run", cfg, "-o", out, "--no-progress"]
    for i, delay in enumerate(delays):
        _kill_after(_start(args + (["--resume"] if i else []), ranks), delay)
    had = os.path.exists(checkpoint.checkpoint_path(out))
    # another checkpoint interval: it is not in the config hash (it changes no result)
    _finish(_start(args + ["--resume", "--set", "continuation.checkpoint_interval=600"],
                   ranks))
    assert not os.path.exists(checkpoint.checkpoint_path(out))
    return had


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    folder = str(tmp_path_factory.mktemp("ref"))
    cfg, out, wall = _uninterrupted(folder)
    return cfg, out, wall, xr.load_dataset(out)


def test_killed_runs_resume_to_the_uninterrupted_dataset(reference, tmp_path):
    cfg, ref, wall, a = reference
    assert a.sizes["event"] == 2 and a.attrs["stats_resumed"] == 0
    rnd = random.Random(20240611)
    resumed = 0
    for k in range(10):
        out = str(tmp_path / f"k{k}.nc")
        # the first run is killed while it starts (before any checkpoint: the resume
        # starts afresh); the others at a random moment of the run, a third of them
        # again while resuming
        delays = [0.2 if k == 0 else rnd.uniform(0.0, wall)]
        if k and rnd.random() < 0.3:
            delays.append(rnd.uniform(0.0, wall))
        had = _killed_and_resumed(cfg, out, delays)
        b = xr.load_dataset(out)
        _same(a, b, os.path.splitext(ref)[0], os.path.splitext(out)[0])
        if k == 0:
            assert not had and b.attrs["stats_resumed"] == 0
        if had:
            resumed += 1
            assert b.attrs["stats_resumed"] >= 1
    assert resumed >= 3  # most kills land after the first checkpoint


def test_killed_run_on_two_ranks_resumes_to_the_uninterrupted_dataset(tmp_path):
    # the reference runs on two ranks too.  The monitored eigenvalues (converged to
    # MONITOR_TOL) start from a random block drawn per rank over the owned rows, and a
    # mesh is not distributed the same way twice: two uninterrupted 2-rank runs differ
    # there by ~1e-5 (the path itself to roundoff), a resumed one no more than that
    cfg, ref, wall = _uninterrupted(str(tmp_path), ranks=2)
    out = str(tmp_path / "k.nc")
    had = _killed_and_resumed(cfg, out, [0.6 * wall], ranks=2)
    b = xr.load_dataset(out)
    _same(xr.load_dataset(ref), b, os.path.splitext(ref)[0], os.path.splitext(out)[0],
          eig_rtol=MONITOR_TOL)
    assert had and b.attrs["stats_resumed"] == 1


@pytest.mark.parametrize("meta, word", [
    ({"config_hash": "0" * 16, "n_ranks": 1, "layout": checkpoint.CHECKPOINT_LAYOUT},
     "belongs to another configuration"),
    ({"config_hash": None, "n_ranks": 1}, "partition order"),  # older layout
])
def test_foreign_checkpoint_is_refused_with_one_line(tmp_path, meta, word):
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    out = str(tmp_path / "r.nc")
    if meta["config_hash"] is None:
        meta["config_hash"] = checkpoint.config_hash(build_config(_table()))
    checkpoint.write(checkpoint.checkpoint_path(out), meta, {})
    p = _start(["run", str(cfg), "-o", out, "--no-progress", "--resume"])
    _, err = p.communicate(timeout=300)
    lines = err.decode().strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, lines
    assert lines[0].startswith("pshell: error: checkpoint") and word in lines[0]
    assert os.path.exists(checkpoint.checkpoint_path(out)) and not os.path.exists(out)


def _table(**cont):
    return {"shell": {"slenderness": 30.0}, "mesh": {"level": 2},
            "imperfection": {"sigma": 0.001}, "load": {"control": "pressure"},
            "continuation": {"max_steps": 30, "max_events": 2, "checkpoint_interval": 0.0,
                             **cont},
            "output": {"shapes": "all"}}


def test_checkpoint_interval_is_validated_and_not_hashed():
    with pytest.raises(InputError, match="checkpoint_interval must be a number of seconds"):
        build_config(_table(checkpoint_interval=-1.0))
    assert build_config(_table()).checkpoint_interval == 0.0
    assert build_config({}).checkpoint_interval == 120.0
    assert (checkpoint.config_hash(build_config(_table(checkpoint_interval=7.0)))
            == checkpoint.config_hash(build_config(_table())))
    assert (checkpoint.config_hash(build_config(_table(max_steps=31)))
            != checkpoint.config_hash(build_config(_table())))



def test_a_later_key_at_its_earlier_behaviour_keeps_the_hash():
    # continuation.eig_step_factor came after configs were hashed: at 2.0 (the value the
    # key was introduced with) the hash is that of the table without it, so finished
    # sweep points and checkpoints of older configs keep their hashes; another value
    # is another config
    from pshell.config import hashed_table

    cfg = build_config({})
    assert cfg.table["continuation"]["eig_step_factor"] == 2.0
    assert "eig_step_factor" not in hashed_table(cfg.table)["continuation"]
    other = build_config({"continuation": {"eig_step_factor": 0.0}})
    assert checkpoint.config_hash(other) != checkpoint.config_hash(cfg)


@pytest.mark.mpi
def test_foreign_checkpoint_is_refused_on_every_rank(tmp_path_factory):
    from mpi4py import MPI
    from petsc4py import PETSc

    from pshell.jobs.run import run_continuation

    mpi = MPI.COMM_WORLD
    folder = mpi.bcast(str(tmp_path_factory.mktemp("foreign")) if mpi.rank == 0 else None)
    path = os.path.join(folder, "r.ckpt.npz")
    if mpi.rank == 0:
        checkpoint.write(path, {"config_hash": "0" * 16, "n_ranks": mpi.size,
                                "layout": checkpoint.CHECKPOINT_LAYOUT}, {})
    mpi.barrier()
    with pytest.raises(InputError, match="another configuration"):
        run_continuation(build_config(_table()), PETSc.COMM_WORLD, checkpoint=path,
                         resume=True)


@pytest.mark.parametrize("key, good, bad, msg", [
    ("polar_cap", 10, (-1.0, 31.0, float("nan")), r"must be in \[0, 30\]"),
    ("area_barrier", 0.7, (-0.1, 0.05, 0.96, float("inf")),
     r"must be 0 \(none\) or in \[0.1, 0.95\]"),
])
def test_model_options_are_validated_and_hashed_only_when_set(key, good, bad, msg):
    # shell.polar_cap and shell.area_barrier came after configs were hashed: at 0 they
    # are left out of the hash, so older checkpoints and sweep points stay valid
    from pshell.config import hashed_table

    cfg = build_config({})
    assert cfg.table["shell"][key] == 0.0 and getattr(cfg.shell, key) == 0.0
    assert key not in hashed_table(cfg.table)["shell"]
    other = build_config({"shell": {key: good}})
    assert getattr(other.shell, key) == float(good)
    assert checkpoint.config_hash(other) != checkpoint.config_hash(cfg)
    for value in bad:
        with pytest.raises(InputError, match=rf"shell.{key} .* {msg}"):
            build_config({"shell": {key: value}})
