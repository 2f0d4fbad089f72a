"""The command line: results, ParaView shapes, and clean failures on bad input."""

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from conftest import ROOT

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1")


def run(args, mpi=0, cwd=None):
    cmd = [sys.executable, "-m", "pshell", *args]
    if mpi:
        cmd = ["mpiexec", "-n", str(mpi), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=cwd or ROOT,
                          timeout=300)


def test_solve_writes_dataset_and_shape(tmp_path):
    out = tmp_path / "res" / "iso.nc"
    r = run(["solve", "--slenderness", "50", "--lam", "1", "--level", "3",
             "--pressure-ratio", "0.1", "-o", str(out)])
    assert r.returncode == 0, r.stderr
    ds = xr.load_dataset(out)
    for v in ("w_mean", "w_min", "w_max", "pressure", "volume", "dV_over_V0",
              "energy_membrane", "energy_bending"):
        assert v in ds
    for a in ("shell_slenderness", "shell_lam", "mesh_level", "imperfection_sigma",
              "shell_nu", "control", "n_dofs", "petsc_version"):
        assert a in ds.attrs
    assert np.isclose(float(ds.pressure_over_pci), 0.1)
    vtu = out.with_suffix(".vtu")
    from pshell.io import read_vtu_points

    pts = read_vtu_points(str(vtu))
    assert pts.shape == (int(ds.attrs["n_vertices"]), 3)
    assert oct(os.stat(out).st_mode & 0o777) == oct(0o644 & ~_umask())
    assert not [f for f in os.listdir(out.parent) if f.startswith(".tmp")]
    info = run(["info", str(out)])
    assert info.returncode == 0 and "p/p_ci" in info.stdout


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_volume_control_cli_matches_pressure(tmp_path):
    a, b = tmp_path / "p.nc", tmp_path / "v.nc"
    assert run(["solve", "--level", "3", "--pressure-ratio", "0.1", "-o", str(a)]).returncode == 0
    dv = float(xr.load_dataset(a).dV_over_V0)
    r = run(["solve", "--level", "3", "--volume-fraction", repr(dv), "--poisson-rule",
             "pressure", "-o", str(b)])
    assert r.returncode == 0, r.stderr
    assert abs(float(xr.load_dataset(b).pressure_over_pci) / 0.1 - 1) < 5e-3


BAD = [
    (["--lam", "0"], "lam"),
    (["--lam", "-3"], "lam"),
    (["--slenderness", "-10"], "h <= 0"),
    (["--slenderness", "1"], "h >= R"),
    (["--nu", "1.0"], "positive definite"),
    (["--nu", "-1.5"], "positive definite"),
    (["--level", "9"], "level"),
    (["--mesh", "file", "--mesh-file", "MALFORMED"], "mesh file"),
    (["--mesh", "file", "--mesh-file", "OPEN"], "open"),
    (["--quadrature", "4"], "quadrature"),
]


def _bad_files(tmp_path):
    bad = tmp_path / "bad.msh"
    bad.write_text("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\ngarbage\n")
    import gmsh

    open_path = tmp_path / "open.msh"
    gmsh.initialize(["-noenv"], readConfigFiles=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("d")
    gmsh.model.occ.addDisk(0, 0, 0, 1, 1)
    gmsh.model.occ.synchronize()
    gmsh.model.mesh.generate(2)
    gmsh.write(str(open_path))
    gmsh.finalize()
    return {"MALFORMED": str(bad), "OPEN": str(open_path)}


@pytest.mark.parametrize("args, msg", BAD)
def test_bad_input_one_line_error(tmp_path, args, msg):
    files = _bad_files(tmp_path) if "file" in args else {}
    args = [files.get(a, a) for a in args]
    out = tmp_path / "x.nc"
    r = run(["solve", "--level", "2", "--pressure", "1e-5", *args, "-o", str(out)])
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("pshell: error:"), r.stderr
    assert msg in lines[0]
    assert "Traceback" not in r.stderr + r.stdout
    assert not out.exists() and not out.with_suffix(".vtu").exists()
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".tmp")]


@pytest.mark.parametrize("args, msg", [BAD[0], BAD[3], BAD[7]])
def test_bad_input_on_two_ranks(tmp_path, args, msg):
    files = _bad_files(tmp_path) if "file" in args else {}
    args = [files.get(a, a) for a in args]
    out = tmp_path / "x.nc"
    r = run(["solve", "--level", "2", "--pressure", "1e-5", *args, "-o", str(out)], mpi=2)
    assert r.returncode != 0
    errs = [ln for ln in r.stderr.splitlines() if ln.startswith("pshell: error:")]
    assert len(errs) == 1 and msg in errs[0]
    assert "Traceback" not in r.stderr + r.stdout
    assert not out.exists()


def test_two_ranks_same_result(tmp_path):
    a, b = tmp_path / "s.nc", tmp_path / "p.nc"
    base = ["solve", "--level", "3", "--lam", "4", "--pressure-ratio", "0.1"]
    assert run([*base, "-o", str(a)]).returncode == 0
    r = run([*base, "-o", str(b)], mpi=2)
    assert r.returncode == 0, r.stderr
    da, db = xr.load_dataset(a), xr.load_dataset(b)
    assert db.attrs["n_ranks"] == 2
    for v in ("w_mean", "w_min", "w_max", "volume", "energy_membrane", "energy_bending"):
        assert abs(float(da[v]) - float(db[v])) <= 1e-10 * abs(float(da[v])), v


def test_petsc_options_pass_through(tmp_path):
    out = tmp_path / "o.nc"
    r = run(["solve", "--level", "2", "--pressure", "1e-5", "-o", str(out),
             "-pshell_snes_rtol", "1e-3"])
    # one Newton step on this nearly linear problem reduces |F| by far more than 1e3
    assert r.returncode == 0, r.stderr
    assert int(xr.load_dataset(out).newton_its) == 1
    r = run(["solve", "--level", "2", "--pressure", "1e-5", "-o", str(out) + ".2.nc",
             "-pshell_snes_max_it", "1"])
    assert r.returncode == 3 and "did not converge" in r.stderr
    assert not os.path.exists(str(out) + ".2.nc")


@pytest.mark.parametrize("target", ["isdir", "/proc/pshell-x.nc", "shape:/proc/pshell.vtu",
                                    "shape:bad.txt"])
def test_unwritable_output_rejected_before_solving(tmp_path, target):
    out = tmp_path / "r.nc"
    extra = []
    if target == "isdir":
        out = tmp_path / "d.nc"
        out.mkdir()
    elif target.startswith("shape:"):
        extra = ["--shape", target[6:] if target[6] == "/" else str(tmp_path / target[6:])]
    else:
        out = target
    r = run(["solve", "--level", "2", "--pressure", "1e-5", "-o", str(out), *extra])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("pshell: error:")
    assert "Traceback" not in r.stderr
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".vtu") or f.startswith(".tmp")]


def test_petsc_options_with_our_short_letters(tmp_path):
    # -options_left / -vec_type start like -o / -v but belong to PETSc
    out = tmp_path / "o.nc"
    r = run(["solve", "--level", "2", "--pressure", "1e-5", "-o", str(out),
             "-options_left", "0", "-vec_type", "standard"])
    assert r.returncode == 0, r.stderr


def test_three_and_four_ranks_same_result(tmp_path):
    base = ["solve", "--level", "1", "--lam", "2", "--pressure-ratio", "0.1"]
    ref = tmp_path / "s.nc"
    assert run([*base, "-o", str(ref)]).returncode == 0
    da = xr.load_dataset(ref)
    for n in (3, 4):
        out = tmp_path / f"p{n}.nc"
        r = run([*base, "-o", str(out)], mpi=n)
        assert r.returncode == 0, r.stderr
        db = xr.load_dataset(out)
        for v in ("w_mean", "w_min", "w_max", "energy_membrane"):
            assert abs(float(da[v]) - float(db[v])) <= 1e-10 * abs(float(da[v])), (n, v)


def test_buckle_cli_one_and_two_ranks(tmp_path):
    base = ["buckle", "--slenderness", "20", "--level", "2", "--nev", "10"]
    a, b = tmp_path / "b1.nc", tmp_path / "b2.nc"
    r = run([*base, "-o", str(a)])
    assert r.returncode == 0, r.stderr
    assert "degree" in r.stdout and "mult" in r.stdout
    r2 = run([*base, "-o", str(b)], mpi=2)
    assert r2.returncode == 0, r2.stderr
    da, db = xr.load_dataset(a), xr.load_dataset(b)
    for v in ("pressure", "pressure_over_pci", "degree", "degree_fraction"):
        assert v in da
    assert da.sizes["mode"] == db.sizes["mode"] >= 10
    assert np.allclose(da.pressure, db.pressure, rtol=1e-8)
    assert (da.degree.values == db.degree.values).all()
    assert b.with_suffix(".vtu").exists()


def test_buckle_too_many_modes_is_an_input_error(tmp_path):
    out = tmp_path / "b.nc"
    r = run(["buckle", "--level", "1", "--nev", "2000", "-o", str(out)])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "too many modes" in lines[0], r.stderr
    assert not out.exists()


@pytest.mark.mpi
def test_an_os_error_is_one_line_from_rank_0(monkeypatch, capsys):
    """An OSError that passes the input checks (a disk that fills, a file removed
    underneath) ends in one line on rank 0, exit code 2 on every rank."""
    from mpi4py import MPI

    import pshell.cli as cli

    def fail(_args):
        raise OSError(28, "No space left on device", "out.nc")

    monkeypatch.setattr(cli, "cmd_info", fail)
    assert cli.main(["info", "whatever.nc"]) == 2
    err = capsys.readouterr().err.splitlines()
    if MPI.COMM_WORLD.rank == 0:
        assert err == ["pshell: error: out.nc: No space left on device"]
    else:
        assert err == []


def test_a_closed_pipe_ends_the_command_quietly():
    """``pshell info X | head -1``: the reader goes away after one line; PETSc's signal
    handler used to turn the SIGPIPE into an error report and MPI_Abort."""
    merged = os.path.join(ROOT, "docs", "sweeps", "phase", "sweep.nc")
    # the reader is gone before the command starts writing (start-up takes ~1 s), so its
    # first write meets a closed pipe every time, not only when it outruns the reader
    proc = subprocess.Popen([sys.executable, "-m", "pshell", "info", merged],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, cwd=ROOT)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    rc = proc.wait(timeout=300)
    assert rc == -signal.SIGPIPE, (rc, err)
    assert "PETSC ERROR" not in err and "MPI_ABORT" not in err, err
