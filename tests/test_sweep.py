"""Sweeps: spec validation, one file per point, failures, kill and resume, merging."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

from conftest import ROOT
from pshell.errors import InputError
from pshell.sweeps.spec import load_sweep, parse_part

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1",
           OPENBLAS_NUM_THREADS="1")

#: the small sweep of the issue, at level 2 (about a second per run) unless
#: PSHELL_SWEEP_TEST_LEVEL says otherwise (4: the jobs/small.toml sweep, ~8 min)
LEVEL = int(os.environ.get("PSHELL_SWEEP_TEST_LEVEL", "2"))
BASE = f"""
[shell]
slenderness = 50
[mesh]
level = {LEVEL}
[imperfection]
sigma = 0.001
[continuation]
max_steps = 100
[output]
shapes = "none"
"""
SMALL = """
base = "base.toml"
[axes]
"shell.lam" = [0.5, 1, 2]
"shell.slenderness" = [30, 50]
"imperfection.seed" = [0, 1]
"""


def _pshell(args, mpi=0, **kw):
    cmd = [sys.executable, "-m", "pshell", *args]
    if mpi:
        cmd = ["mpiexec", "-n", str(mpi), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=ROOT,
                          timeout=600, **kw)


def _write(folder, spec=SMALL, base=BASE, name="small.toml"):
    (folder / "base.toml").write_text(base)
    path = folder / name
    path.write_text(spec)
    return path


# specification ------------------------------------------------------------------

def test_spec_product_order_and_names(tmp_path):
    spec = load_sweep(str(_write(tmp_path)))
    assert [a.name for a in spec.axes] == ["lam", "slenderness", "seed"]
    assert spec.shape == (3, 2, 2) and len(spec.points) == 12
    last = spec.points[-1]
    assert last.slug == "lam2_slenderness50_seed1"
    assert (last.config.shell.lam, last.config.shell.slenderness,
            last.config.imperfection.seed, last.config.mesh.level) == (2.0, 50.0, 1, LEVEL)
    assert spec.points[1].config.imperfection.seed == 1  # the last axis varies fastest
    assert len({p.config_hash for p in spec.points}) == 12
    assert spec.default_out() == str(tmp_path / "small")
    assert parse_part("3/10") == (3, 10)
    unquoted = load_sweep(str(_write(tmp_path, spec="[axes]\nshell.lam = [1, 2]\n",
                                     name="u.toml")))
    assert [p.config.shell.lam for p in unquoted.points] == [1.0, 2.0]
    with pytest.raises(InputError, match="--part"):
        parse_part("10/10")


@pytest.mark.parametrize("spec, word", [
    ('base = "base.toml"\n[axes]\n"shell.lamda" = [1, 2]\n', "unknown key"),
    ('base = "base.toml"\n[axes]\n"shel.lam" = [1, 2]\n', "unknown config section"),
    ('base = "base.toml"\n[axes]\n"shell.lam" = []\n', "is empty"),
    ('base = "base.toml"\n[axes]\n"shell.lam" = [1, -2]\n', "shell.lam = -2.0"),
    ('base = "base.toml"\n[axes]\n"mesh.level" = [2, 2.5]\n', "mesh.level must be an integer"),
    ('base = "base.toml"\n[axes]\n"shell.lam" = [1, 1.0]\n', "repeats a value"),
    ('base = "base.toml"\n[axes]\n"shell.lam" = 1\n', "must be a list"),
    ('base = "base.toml"\n[axes]\n"mesh.axes" = [[1, 1], [1, 2]]\n', "list-valued"),
    ('base = "base.toml"\n[axes]\n', "at least one"),
    ('base = "base.toml"\n', "no \\[axes\\]"),
    ('base = "nothere.toml"\n[axes]\n"shell.lam" = [1]\n', "does not exist"),
    ('bases = "base.toml"\n[axes]\n"shell.lam" = [1]\n', "unknown entry 'bases'"),
    ('[axes]\n"shell.lam" = [1]\n[set]\n"mesh.levl" = 3\n', "unknown key"),
    ('[axes]\n"shell.lam" = [1]\n[set]\n"shell.lam" = 3\n', "both in \\[set\\] and"),
    ('[axes]\n"shell.lam" = [1]\n[set]\n"mesh.level" = 11\n', "base config with \\[set\\]"),
])
def test_bad_spec_rejected(tmp_path, spec, word):
    with pytest.raises(InputError, match=word):
        load_sweep(str(_write(tmp_path, spec=spec)))


def test_bad_spec_fails_before_any_run(tmp_path):
    path = _write(tmp_path, spec=SMALL.replace("[0, 1]", "[0, -1]"))
    r = _pshell(["sweep", str(path)], mpi=2)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("pshell")]
    assert len(lines) == 1 and "imperfection.seed = -1" in lines[0], r.stderr  # rank 0 only
    assert "Traceback" not in r.stderr + r.stdout
    assert not (tmp_path / "small").exists()  # nothing was written


# runs ---------------------------------------------------------------------------

def _merged(folder):
    """The merged Dataset without what only says when it was made."""
    ds = xr.load_dataset(folder / "sweep.nc")
    ds.attrs.pop("date_utc", None)
    return ds.drop_vars("wall_time_s")


def test_killed_sweep_resumed_equals_uninterrupted(tmp_path):
    path = _write(tmp_path)
    whole = tmp_path / "whole"
    r = _pshell(["sweep", str(path), "--out", str(whole), "--no-progress"], mpi=2)
    assert r.returncode == 0, r.stderr
    ref = _merged(whole)
    assert (ref.status.values == 1).all() and np.isfinite(ref.p_c.values).all()
    assert set(ref.event_kind.values.ravel()) <= {"fold", "branch_point"}
    assert ref.attrs["n_done"] == 12 and ref.sizes == {"lam": 3, "slenderness": 2, "seed": 2}

    cut = tmp_path / "cut"
    cmd = ["mpiexec", "-n", "2", sys.executable, "-m", "pshell", "sweep", str(path),
           "--out", str(cut), "--no-progress"]
    proc = subprocess.Popen(cmd, env=ENV, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    points = cut / "points"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if points.is_dir() and len(list(points.glob("[!.]*.nc"))) >= 3:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {f.name: f.stat().st_mtime_ns for f in points.glob("[!.]*.nc")}
    assert 3 <= len(before) < 12, f"the kill came too late: {len(before)} points done"
    assert not (cut / "sweep.nc").exists()

    r = _pshell(["sweep", str(path), "--out", str(cut)], mpi=2)
    assert r.returncode == 2 and "--resume" in r.stderr  # no silent overwrite
    r = _pshell(["sweep", str(path), "--out", str(cut), "--resume", "--no-progress"], mpi=2)
    assert r.returncode == 0, r.stderr
    assert "done 12, failed 0, missing 0" in r.stdout
    after = {f.name: f.stat().st_mtime_ns for f in points.glob("[!.]*.nc")}
    assert len(after) == 12
    assert all(after[k] == v for k, v in before.items())  # finished points not rerun
    xr.testing.assert_identical(_merged(cut), ref)
    assert not list(cut.rglob(".tmp-*"))

    info = _pshell(["info", str(cut / "sweep.nc")])
    assert info.returncode == 0 and "done 12, failed 0, missing 0" in info.stdout
    os.unlink(points / "lam1_slenderness30_seed0.nc")
    r = _pshell(["sweep", str(path), "--out", str(cut), "--merge-only"])
    assert r.returncode == 0, r.stderr
    ds = xr.load_dataset(cut / "sweep.nc")
    miss = ds.sel(lam=1.0, slenderness=30.0, seed=0)
    assert int(miss.status) == 0 and np.isnan(float(miss.p_c))
    assert ds.attrs["n_missing"] == 1 and ds.status.attrs["flag_meanings"] == \
        "missing done failed"
    fig = tmp_path / "pc.png"
    r = _pshell(["plot-pc", str(cut / "sweep.nc"), "-o", str(fig)])
    assert r.returncode == 0 and fig.stat().st_size > 10000, r.stderr


def test_failed_point_recorded_and_rerun(tmp_path):
    (tmp_path / "bad.msh").write_text("not a mesh\n")
    spec = ('[axes]\n"mesh.kind" = ["icosphere", "file"]\n[set]\n"mesh.level" = 1\n'
            '"mesh.path" = "bad.msh"\n"output.shapes" = "none"\n'
            '"continuation.max_steps" = 3\n')
    path = _write(tmp_path, spec=spec, name="fail.toml")
    r = _pshell(["sweep", str(path), "--no-progress"])
    assert r.returncode == 3 and "1 point(s) failed" in r.stderr
    ds = xr.load_dataset(tmp_path / "fail" / "sweep.nc")
    assert list(ds.status.values) == [1, 2]
    assert "could not be read by gmsh" in str(ds.error.values[1])
    assert ds.event_kind.values[0] == "none" and int(ds.n_steps[0]) == 3
    done = tmp_path / "fail" / "points" / "kindicosphere.nc"
    stamp = done.stat().st_mtime_ns
    r = _pshell(["sweep", str(path), "--resume", "--no-progress"])
    assert r.returncode == 3 and done.stat().st_mtime_ns == stamp  # only the failed one ran
    info = _pshell(["info", str(tmp_path / "fail" / "sweep.nc")])
    assert "failed: kind=file: InputError: mesh file" in info.stdout


@pytest.mark.mpi
def test_groups_of_two_ranks_equal_one_rank_runs(tmp_path):
    """Two points on one group of 2 ranks and on two groups of 1 rank agree."""
    from petsc4py import PETSc

    from pshell.sweeps.run import run_sweep

    mpi = PETSc.COMM_WORLD.tompi4py()
    if mpi.size != 2:
        pytest.skip("needs 2 ranks")
    folder = mpi.bcast(tmp_path if mpi.rank == 0 else None, root=0)
    if mpi.rank == 0:
        _write(folder, spec=SMALL.replace("[0.5, 1, 2]", "[0.5, 2]").replace(
            "[30, 50]", "[30]").replace("[0, 1]", "[3]"))
    mpi.Barrier()
    spec = load_sweep(str(folder / "small.toml"))
    one, f1 = run_sweep(spec, PETSc.COMM_WORLD, str(folder / "k1"), ranks_per_run=1)
    two, f2 = run_sweep(spec, PETSc.COMM_WORLD, str(folder / "k2"), ranks_per_run=2)
    assert f1 == f2 == 0
    ok = None
    if mpi.rank == 0:
        ok = (list(one.n_ranks.values.ravel()) == [1, 1]
              and list(two.n_ranks.values.ravel()) == [2, 2]
              and np.allclose(one.p_c.values, two.p_c.values, rtol=1e-7, atol=0)
              and (one.critical_degree.values == two.critical_degree.values).all())
    assert mpi.bcast(ok, root=0)
    with pytest.raises(InputError, match="--ranks-per-run"):
        run_sweep(spec, PETSc.COMM_WORLD, str(folder / "k3"), ranks_per_run=3)


def test_parts_of_a_job_array_complete_each_other(tmp_path):
    spec = ('[axes]\n"imperfection.seed" = [0, 1, 2]\n[set]\n"mesh.level" = 1\n'
            '"output.shapes" = "none"\n"continuation.max_steps" = 3\n'
            '"imperfection.sigma" = 0.01\n')
    path = _write(tmp_path, spec=spec, name="parts.toml")
    r = _pshell(["sweep", str(path), "--part", "1/2", "--no-progress"])
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "parts" / "sweep.nc").exists()  # array tasks do not merge
    assert _pshell(["sweep", str(path), "--merge-only"]).returncode == 0
    ds = xr.load_dataset(tmp_path / "parts" / "sweep.nc")
    assert list(ds.status.values) == [0, 1, 0]  # task 1 of 2 owns index 1 only
    partial = ds
    r = _pshell(["sweep", str(path), "--part", "0/2", "--no-progress"])  # no --resume needed
    assert r.returncode == 0, r.stderr
    assert _pshell(["sweep", str(path), "--merge-only"]).returncode == 0
    ds = xr.load_dataset(tmp_path / "parts" / "sweep.nc")
    assert list(ds.status.values) == [1, 1, 1] and (ds.n_steps.values == 3).all()
    from pshell.sweeps.merge import combine_sweeps

    both = combine_sweeps([partial, ds.isel(seed=[0, 2])])  # done wins over missing
    assert list(both.status.values) == [1, 1, 1] and both.attrs["n_done"] == 3
    np.testing.assert_array_equal(both.p_c_over_pci.values, ds.p_c_over_pci.values)
    r = _pshell(["sweep", str(path), "--part", "2/2"])
    assert r.returncode == 2 and "--part must be I/N" in r.stderr
