"""Sweeps of collapse runs: points run by run_collapse, the merged Dataset (per-point
results, curves on a common dV/V0 grid, missing points), resume, the phase diagram, the
gallery and the energy plot of a sweep, refusals, and a killed point resumed from its
checkpoint.

The sweep is jobs/phase_small.toml: lam = 0.5 and 2 at R/h = 30, level 2, to dV/V0 = 0.06
(about 10 s serial, and its two points side by side under mpiexec -n 2)."""

import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr
from petsc4py import PETSc

from conftest import ROOT
from pshell.errors import InputError
from pshell.sweeps.spec import load_sweep

SPEC = os.path.join(ROOT, "jobs", "phase_small.toml")
PNG = b"\x89PNG\r\n\x1a\n"
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1",
           OPENBLAS_NUM_THREADS="1")
#: per-point variable of the merged sweep -> attribute of the point file
SCALARS = {"phase": "final_phase", "n_indentations": "final_n_indentations",
           "stretch_min_all": "stretch_min_all", "stretch_min_final": "stretch_min_final",
           "membrane_convexity_final": "membrane_convexity_final",
           "ridge_corners": "final_ridge_corners", "transient": "transient",
           "max_indentations": "max_indentations", "beta": "energy_beta",
           "beta_stderr": "energy_beta_stderr", "energy_peak": "energy_peak",
           "energy_peak_dV_over_V0": "energy_peak_dV_over_V0",
           "first_jump_dV_over_V0": "first_jump_dV_over_V0", "p_c_over_pci": "p_c_over_pci",
           "first_jump_pressure_after_over_pci": "first_jump_pressure_after_over_pci",
           "contact_onset_dV_over_V0": "contact_onset_dV_over_V0",
           "min_gap_brute_over_h_all": "min_gap_brute_over_h_all", "mesh_level": "mesh_level",
           "wall_time_s": "wall_time_s", "n_steps": "n_steps", "n_jumps": "n_jumps"}


def _mpi():
    return PETSc.COMM_WORLD.tompi4py()


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The small collapse sweep, run once (collective): (spec, out folder, merged)."""
    from pshell.sweeps.run import run_sweep

    mpi = _mpi()
    folder = mpi.bcast(str(tmp_path_factory.mktemp("phase")) if mpi.rank == 0 else None,
                       root=0)
    out = os.path.join(folder, "out")
    spec = load_sweep(SPEC)
    ds, failed = run_sweep(spec, PETSc.COMM_WORLD, out)
    assert failed == 0
    return spec, out, mpi.bcast(ds, root=0)


def _on_rank0(check):
    """Run ``check()`` on rank 0 only; every rank fails alike if it raises."""
    mpi = _mpi()
    err = None
    if mpi.rank == 0:
        try:
            check()
        except AssertionError:
            import traceback

            err = traceback.format_exc()
    err = mpi.bcast(err, root=0)
    assert err is None, err


def _merged(out):
    ds = xr.load_dataset(os.path.join(out, "sweep.nc"))
    ds.attrs.pop("date_utc", None)
    return ds


@pytest.mark.mpi
def test_merged_collapse_sweep(sweep):
    spec, out, ds = sweep

    def check():
        assert ds.status.dims == ("lam", "slenderness")
        assert ds.sizes["lam"] == 2 and ds.sizes["slenderness"] == 1
        assert list(ds.lam.values) == [0.5, 2.0] and ds.lam.attrs["config_key"] == "shell.lam"
        assert ds.attrs["sweep_kind"] == "collapse" and ds.attrs["n_done"] == 2
        assert (ds.status.values == 1).all()
        grid = ds.dV_over_V0.values
        # 0.0005 steps below 0.05 (the rise and the first peak), then 0.005 to the target
        want = np.r_[0.0005 * np.arange(1, 100), 0.05, 0.055, 0.06]
        np.testing.assert_allclose(grid, want, atol=1e-12)
        assert ds.energy_total.dims == ("lam", "slenderness", "dV_over_V0")
        assert ds.pressure_over_pci.dims == ("lam", "slenderness", "dV_over_V0")
        names = sorted(os.listdir(os.path.join(out, "points")))
        assert names == ["lam0.5_slenderness30.nc", "lam2_slenderness30.nc"]  # no VTU, no ckpt
        for p in spec.points:
            here = {"lam": p.config.shell.lam, "slenderness": p.config.shell.slenderness}
            m = ds.sel(here)
            run = xr.load_dataset(os.path.join(out, str(m.point_file.values)))
            for var, attr in SCALARS.items():
                got, want = m[var].values[()], run.attrs[attr]
                if isinstance(want, str):
                    assert got == want, var
                else:
                    np.testing.assert_equal(float(got), float(want), err_msg=var)
            assert m.phase.values[()] in ("single", "double", "multiple", "none")
            assert int(m.mesh_level) == 2 and int(m.n_jumps) >= 1
            assert np.isfinite(float(m.p_c_over_pci)) and float(m.p_c_over_pci) > 0.5
            x = run.dV_over_V0.values
            for var in ("energy_total", "pressure_over_pci"):
                y = run[var].values
                assert abs(x[0]) < 1e-12 and abs(x[-1] - 0.06) < 1e-9  # the grid is inside
                np.testing.assert_allclose(m[var].values,
                                           np.interp(np.clip(grid, 0, x[-1]), x, y), rtol=1e-12)
                for g in (0.03, 0.06):  # save_at: the run has a state exactly there
                    k = int(np.argmin(np.abs(x - g)))
                    assert abs(x[k] - g) < 1e-9
                    np.testing.assert_allclose(float(m[var].sel(dV_over_V0=g)), y[k],
                                               rtol=1e-9)
            np.testing.assert_allclose(run.energy_total.values, run.energy_membrane.values
                                       + run.energy_bending.values + run.energy_contact.values,
                                       rtol=1e-12)
            # the final shape, compact
            n = int(run.attrs["n_vertices"])
            assert run.final_points.dims == ("vertex", "xyz") and run.final_points.shape == (n, 3)
            assert run.final_radial_displacement.shape == (n,)
            assert run.triangles.dims == ("face", "corner") and int(run.triangles.max()) == n - 1
            assert run.attrs["final_shape_dV_over_V0"] == 0.06
            assert run.attrs["shape_files"] == "" and run.attrs["sweep_status"] == "done"
            r = np.linalg.norm(run.final_points.values, axis=1)
            assert float(run.final_radial_displacement.min()) < -2 * run.attrs["thickness"]
            assert 0.5 < r.min() < r.max() < 1.5
            np.testing.assert_allclose(np.linalg.norm(run.attrs["final_dimple_direction"]), 1)

    _on_rank0(check)


@pytest.mark.mpi
def test_resuming_a_finished_sweep_runs_nothing(sweep):
    from pshell.sweeps.run import run_sweep

    spec, out, _ = sweep
    mpi = _mpi()
    points = os.path.join(out, "points")
    before = mpi.bcast({f: os.stat(os.path.join(points, f)).st_mtime_ns
                        for f in os.listdir(points)} if mpi.rank == 0 else None, root=0)
    ref = _merged(out) if mpi.rank == 0 else None
    _, failed = run_sweep(spec, PETSc.COMM_WORLD, out, resume=True)
    assert failed == 0

    def check():
        after = {f: os.stat(os.path.join(points, f)).st_mtime_ns for f in os.listdir(points)}
        assert after == before
        xr.testing.assert_identical(_merged(out), ref)

    _on_rank0(check)


def test_removed_point_shows_as_missing(sweep, tmp_path):
    from pshell.sweeps.merge import format_sweep, write_merged

    spec, out, ds = sweep
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    os.unlink(copy / "points" / "lam2_slenderness30.nc")
    m = write_merged(spec, str(copy))
    assert list(m.status.values.ravel()) == [1, 0] and m.attrs["n_missing"] == 1
    gone = m.sel(lam=2.0, slenderness=30.0)
    assert gone.phase.values[()] == "" and int(gone.ridge_corners) == -1
    assert int(gone.n_steps) == -1 and int(gone.transient) == -1
    for var in ("p_c_over_pci", "first_jump_dV_over_V0", "energy_peak", "wall_time_s"):
        assert np.isnan(float(gone[var])), var
    assert np.isnan(gone.energy_total.values).all()
    assert np.isnan(gone.pressure_over_pci.values).all()
    assert int(gone.mesh_level) == 2 and float(gone.p_ci) > 0  # known from the config
    kept = m.sel(lam=0.5, slenderness=30.0)
    ref = ds.sel(lam=0.5, slenderness=30.0)
    np.testing.assert_array_equal(kept.energy_total.values, ref.energy_total.values)
    text = format_sweep(m)
    assert "done 1, failed 0, missing 1" in text
    # the table lists only run points; the missing ones follow, per lam, by R/h
    assert text.splitlines()[-2:] == ["  missing (R/h):", "    lambda 2: 30"]
    assert sum(line.split()[2:3] == ["done"] for line in text.splitlines()) == 1
    from pshell.sweeps.merge import combine_sweeps

    both = combine_sweeps([m, ds])  # the done point of the second fills the missing one
    assert (both.status.values == 1).all() and both.attrs["n_done"] == 2
    assert both.ridge_corners.dtype == ds.ridge_corners.dtype
    np.testing.assert_array_equal(both.energy_total.values, ds.energy_total.values)
    assert list(both.phase.values.ravel()) == list(ds.phase.values.ravel())


def test_collapse_stopped_before_its_target_is_failed(tmp_path):
    from pshell.sweeps.run import run_sweep

    spec = tmp_path / "short.toml"
    spec.write_text(f'base = "{os.path.join(ROOT, "jobs", "collapse_study.toml")}"\n'
                    '[axes]\n"shell.lam" = [1]\n[set]\n"mesh.level" = 1\n'
                    '"shell.slenderness" = 30\n"collapse.target" = 0.06\n'
                    '"collapse.save_at" = [0.06]\n"collapse.max_steps" = 3\n')
    ds, failed = run_sweep(load_sweep(str(spec)), PETSc.COMM_WORLD, str(tmp_path / "out"))
    assert failed == 1 and int(ds.status) == 2
    assert "collapse stopped at dV/V0" in str(ds.error.values[()])
    assert "max_steps" in str(ds.error.values[()]) and np.isnan(float(ds.p_c_over_pci))
    kept = xr.load_dataset(tmp_path / "out" / "points" / "lam1.nc")  # the states so far
    assert kept.attrs["sweep_status"] == "failed" and kept.sizes["step"] == 4


def test_stale_checkpoint_is_not_resumed(tmp_path):
    import json

    from pshell.jobs.checkpoint import CHECKPOINT_LAYOUT, config_hash
    from pshell.sweeps.run import _usable_checkpoint

    point = load_sweep(SPEC).points[0]
    path, ckpt = str(tmp_path / "p.nc"), tmp_path / "p.ckpt.npz"
    assert not _usable_checkpoint(point, path, 1)
    good = config_hash(point.config)
    lay = CHECKPOINT_LAYOUT
    for meta, usable in (({"config_hash": good, "n_ranks": 1, "layout": lay}, True),
                         ({"config_hash": "0" * 16, "n_ranks": 1, "layout": lay}, False),
                         ({"config_hash": good, "n_ranks": 2, "layout": lay}, False),
                         ({"config_hash": good, "n_ranks": 1}, False)):  # partition order
        np.savez(ckpt, meta=np.array(json.dumps(meta)))
        assert _usable_checkpoint(point, path, 1) == usable
        assert ckpt.exists() == usable  # a stale one is removed: the point starts again
    ckpt.write_bytes(b"not a zip file")
    assert not _usable_checkpoint(point, path, 1) and not ckpt.exists()


def test_interpolation_is_nan_outside_the_run():
    from pshell.sweeps.collapse import interpolate

    x = np.array([0.0, 0.01, 0.02, 0.04])
    y = np.array([0.0, 1.0, 4.0, 16.0])
    got = interpolate(x, y, np.array([0.005, 0.02, 0.03, 0.045, 0.04 + 1e-9, -1e-9]))
    np.testing.assert_allclose(got[[0, 1, 2, 4, 5]], [0.5, 4.0, 10.0, 16.0, 0.0])
    assert np.isnan(got[3])  # beyond the run
    assert np.isnan(interpolate(x, y * np.nan, np.array([0.01]))).all()


def _cli(args, capsys):
    """``pshell ARGS`` in this process: (exit code, stdout, stderr)."""
    from pshell.cli import main

    capsys.readouterr()
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def _png(path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(8) == PNG and os.path.getsize(path) > 5000


def test_figures_and_info_of_a_collapse_sweep(sweep, tmp_path, capsys):
    _, out, _ = sweep
    merged = os.path.join(out, "sweep.nc")
    for args in (["phase", merged], ["gallery", merged],
                 ["energy", merged, "--sel", "slenderness=30"],
                 ["energy", merged, "--sel", "slenderness=30", "--sel", "lam=2"]):
        fig = tmp_path / f"{args[0]}{len(args)}.png"
        code, text, err = _cli([*args, "-o", str(fig)], capsys)
        assert code == 0, err
        assert _png(fig) and f"wrote {fig}" in text
    code, text, _ = _cli(["info", merged], capsys)
    assert code == 0 and "collapse sweep phase_small" in text
    rows = [ln.split() for ln in text.splitlines() if ln.split()[:2] in (["0.5", "30"],
                                                                        ["2", "30"])]
    assert len(rows) == 2 and all(r[2] == "done" and r[3] == "single" for r in rows)
    # the smallest stretch of the final state (column after p/p_ci): a shallow dimple
    assert all(0.9 < float(r[-3]) < 1.0 for r in rows) and "!" not in text
    from pshell.sweeps.collapse import format_collapse_sweep

    with xr.open_dataset(merged) as ds:
        soft = ds.load()
    # points that record the membrane convexity are judged by it, not by the stretch
    assert np.all(soft.membrane_convexity_final.values > 0.5)
    soft["stretch_min_final"][0, 0] = 0.3
    assert "!" not in format_collapse_sweep(soft)
    soft["membrane_convexity_final"][0, 0] = -0.2
    text = format_collapse_sweep(soft)
    assert " !0.300 " in text and "membrane convexity below 0" in text
    # points merged before the convexity existed: the stretch below 1/sqrt(3) decides
    assert " !0.300 " in format_collapse_sweep(soft.drop_vars("membrane_convexity_final"))
    # a sweep merged before the variables existed: the column shows "-"
    old = format_collapse_sweep(soft.drop_vars(["stretch_min_final", "membrane_convexity_final"]))
    assert "!" not in old and len(old.splitlines()) == len(text.splitlines()) - 1
    soft_path = os.path.join(out, "soft.nc")    # beside sweep.nc: the point files resolve
    soft.to_netcdf(soft_path)
    for what in ("phase", "gallery"):
        fig = tmp_path / f"soft_{what}.png"
        code, _, err = _cli([what, soft_path, "-o", str(fig)], capsys)
        assert code == 0 and _png(fig), err
    os.unlink(soft_path)


def test_figures_of_two_sweeps_fill_each_others_points(sweep, tmp_path, capsys):
    """A second sweep (another model, in another folder) fills the point the first has
    failed: its point file resolves against its own folder and the cell carries its
    model options; ``--sel DIM=V1,V2`` keeps the axis with those values in that order."""
    import json

    from pshell.plots.phase import combine_collapse_sweeps, grid

    _, out, _ = sweep
    with xr.open_dataset(os.path.join(out, "sweep.nc")) as ds:
        first = ds.load()
    first["status"][:] = [[2], [1]]             # lam = 0.5 failed, lam = 2 done
    second = first.copy(deep=True)
    second["status"][:] = 1
    config = json.loads(second.attrs["config"])
    config["shell"].update(polar_cap=10.0, area_barrier=0.8)
    second.attrs["config"] = json.dumps(config)
    other = tmp_path / "other"
    shutil.copytree(out, other)
    paths = [str(tmp_path / "first.nc"), str(other / "sweep.nc")]
    first.to_netcdf(paths[0])
    second.to_netcdf(paths[1])
    both = grid(combine_collapse_sweeps([first, second], paths))
    assert both.status.values.tolist() == [[1, 1]]
    assert both.model_note.values.tolist() == [["caps 10°, J0 = 0.8", ""]]
    files = both.point_file.values[0]
    assert files[0] == os.path.join(str(other), "points", "lam0.5_slenderness30.nc")
    assert files[1] == os.path.join(str(tmp_path), "points", "lam2_slenderness30.nc")
    # a link to a sweep file (docs/sweeps/phase.nc -> phase/sweep.nc) resolves its point
    # files against the folder of the file it points to
    link = tmp_path / "linked" / "phase.nc"
    link.parent.mkdir()
    link.symlink_to(other / "sweep.nc")
    linked = combine_collapse_sweeps([second], [str(link)]).point_file.values.ravel()
    assert linked.tolist() == [os.path.join(str(other), "points", f"lam{v}_slenderness30.nc")
                               for v in ("0.5", "2")]
    picked = grid(combine_collapse_sweeps([first, second], paths), ["lam=2,0.5"])
    assert picked.lam.values.tolist() == [0.5, 2.0]   # grid sorts the axes
    assert picked.status.dims == ("slenderness", "lam")
    for what in ("phase", "gallery"):
        fig = tmp_path / f"{what}_two.png"
        code, _, err = _cli([what, *paths, "--sel", "lam=0.5,2", "-o", str(fig)], capsys)
        assert code == 0 and _png(fig), err
    code, _, err = _cli(["gallery", *paths, "--sel", "lam=0.5,3", "-o", str(fig)], capsys)
    assert code == 2 and "lam=3: no such value" in err


def test_figures_refuse_other_files(sweep, tmp_path, capsys):
    from pshell.sweeps.merge import write_merged

    _, out, _ = sweep
    (tmp_path / "pc.toml").write_text('[axes]\n"shell.lam" = [1, 2]\n[set]\n'
                                      '"mesh.level" = 1\n')
    write_merged(load_sweep(str(tmp_path / "pc.toml")), str(tmp_path / "pc"))  # all missing
    pc = str(tmp_path / "pc" / "sweep.nc")
    run = os.path.join(out, "points", "lam2_slenderness30.nc")
    merged = os.path.join(out, "sweep.nc")
    fig = str(tmp_path / "x.png")
    cases = [(["phase", pc], "not of collapse runs"), (["phase", run], "not a merged sweep"),
             (["gallery", pc], "not of collapse runs"), (["gallery", run], "not a merged sweep"),
             (["energy", pc], "not of collapse runs"),
             (["energy", run, "--sel", "lam=2"], "--sel picks points of a merged sweep"),
             (["energy", merged, run], "give one merged sweep alone"),
             (["energy", merged, "--sel", "slenderness=31"], "no such value"),
             (["phase", merged, "--sel", "seed=1"], "not an axis"),
             (["plot-pc", merged], "is a sweep of collapse runs")]
    for args, word in cases:
        code, _, err = _cli([*args, "-o", fig], capsys)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1, (args, err)
        assert lines[0].startswith("pshell: error:") and word in lines[0], (args, err)
    assert not os.path.exists(fig)
    r = subprocess.run([sys.executable, "-m", "pshell", "gallery", pc, "-o", fig],
                       capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr and not os.path.exists(fig)


def test_a_sweep_of_one_kind(tmp_path):
    (tmp_path / "mix.toml").write_text('[axes]\n"load.control" = ["pressure", "collapse"]\n')
    with pytest.raises(InputError, match="mix collapse runs"):
        load_sweep(str(tmp_path / "mix.toml"))


def test_killed_point_resumes_from_its_checkpoint(sweep, tmp_path):
    """SIGKILL a sweep inside its collapse point once it has a checkpoint; a plain
    restart is refused, --resume continues from the checkpoint and gives the
    uninterrupted run's states."""
    _, out, _ = sweep
    spec = tmp_path / "kill.toml"
    spec.write_text(f'base = "{os.path.join(ROOT, "jobs", "collapse_study.toml")}"\n'
                    '[axes]\n"shell.lam" = [2]\n"shell.slenderness" = [30]\n[set]\n'
                    '"mesh.level" = 2\n"collapse.target" = 0.06\n'
                    '"collapse.save_at" = [0.03, 0.06]\n"collapse.checkpoint_interval" = 0.2\n')
    cmd = [sys.executable, "-m", "pshell", "sweep", str(spec), "--no-progress"]
    point = tmp_path / "kill" / "points" / "lam2_slenderness30.nc"
    ckpt = point.with_name("lam2_slenderness30.ckpt.npz")
    proc = subprocess.Popen(cmd, env=ENV, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not ckpt.exists():
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert ckpt.exists() and not point.exists(), "the kill came too late"
    r = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and "--resume" in r.stderr  # a checkpoint is not overwritten
    r = subprocess.run([sys.executable, "-m", "pshell", "-v", "sweep", str(spec), "--resume",
                        "--no-progress"], capture_output=True, text=True, env=ENV, cwd=ROOT,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "resumed from" in r.stderr and not ckpt.exists()
    # the same stable state at the target as the uninterrupted run (that the records
    # equal step by step is tests/test_collapse.py's kill-and-resume test)
    a = xr.load_dataset(os.path.join(out, "points", "lam2_slenderness30.nc"))
    b = xr.load_dataset(point)
    assert b.attrs["finished"] == 1 and abs(float(b.dV_over_V0[-1]) - 0.06) < 1e-9
    for name in ("energy_total", "pressure_over_pci"):
        np.testing.assert_allclose(float(b[name][-1]), float(a[name][-1]), rtol=1e-6,
                                   err_msg=name)
    np.testing.assert_allclose(b.final_points.values, a.final_points.values, atol=1e-5)
    assert b.attrs["final_phase"] == a.attrs["final_phase"]
    np.testing.assert_allclose(b.attrs["first_jump_dV_over_V0"], a.attrs["first_jump_dV_over_V0"],
                               atol=1e-6)
    merged = xr.load_dataset(tmp_path / "kill" / "sweep.nc")
    assert (merged.status.values == 1).all() and merged.status.size == 1


def test_committed_phase_points_keep_their_config_hashes():
    """Every point file committed under docs/sweeps/ belongs to its spec's point: keys
    added later (e.g. shell.polar_cap, shell.area_barrier) leave the hashes of configs
    that do not set them as they were, so the sweeps resume from the repository."""
    import glob

    from pshell.sweeps.spec import load_sweep

    root = os.path.join(os.path.dirname(__file__), "..")
    for spec, folder in (("phase.toml", "phase"),
                         ("phase_lam0.1_regularised.toml", "phase_lam0.1_regularised")):
        want = {p.slug: p.config_hash
                for p in load_sweep(os.path.join(root, "jobs", spec)).points}
        files = sorted(glob.glob(os.path.join(root, "docs", "sweeps", folder, "points", "*.nc")))
        assert files, folder
        for f in files:
            with xr.open_dataset(f) as ds:
                got = ds.attrs["sweep_config_hash"]
            assert got == want[os.path.basename(f)[:-3]], f
