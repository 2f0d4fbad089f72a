"""Every bad input of docs/bad_inputs.md ends in the one line the table gives.

The table is the test's input: each row's command is run (in a folder of its own
holding the files of :func:`make_files`), and must exit with code 2 on every rank,
print exactly the row's message as its only line (rank 0 only under ``mpiexec``),
show no traceback and write nothing.  Rows whose ranks column says ``1, 2`` are run
on two ranks too.  All commands are started side by side once per session (they fail
before any solve, so the whole table takes seconds).

``python tests/test_bad_inputs.py --write`` runs the table and writes the messages
the code prints into its message column (after a change of wording).
"""

from __future__ import annotations

import atexit
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "bad_inputs.md")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1",
           NUMBA_CACHE_DIR=os.environ.get("NUMBA_CACHE_DIR",
                                          os.path.join(ROOT, ".venv", "numba-cache")))
#: rows whose message names an OS error that differs for a user other than root (the
#: test compares them up to the reason in parentheses there)
ROOT_ONLY_REASON = {"/proc/forbidden/a.nc"}


_NETCDF: dict = {}  # name -> template file of the netCDF files of make_files
_NETCDF_LOCK = threading.Lock()


def parse_table(path: str = DOC) -> list[dict]:
    """The rows of the table: number, input, command, message, exit code, ranks."""
    rows = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
            if len(cells) != 6 or not cells[0].isdigit():
                continue
            num, what, cmd, msg, code, ranks = cells
            rows.append({"n": int(num), "input": what, "command": cmd.strip("`"),
                         "message": msg.strip("`"), "exit": int(code),
                         "ranks": [int(r) for r in ranks.split(",")]})
    return rows


def make_files(d: str) -> None:
    """The files the commands of the table name (in the row's folder)."""
    import numpy as np
    import xarray as xr

    def text(name, body, mode="w"):
        with open(os.path.join(d, name), mode) as fh:
            fh.write(body)

    text("good.toml", "[shell]\nslenderness = 50\n[mesh]\nlevel = 1\n"
                      "[continuation]\nmax_steps = 2\n")
    text("latin1.toml", "[shell]\nslenderness = 50  # \xe9\xff\n".encode("latin-1"), "wb")
    text("syntax.toml", "[shell\nlam = 2\n")
    text("section.toml", "[shel]\nlam = 2\n")
    text("key.toml", "[shell]\nlamb = 2\n")
    text("notnetcdf.nc", "this is not a netCDF file\n")
    text("sweep_key.toml", 'base = "good.toml"\n[axes]\n"shell.lamb" = [1, 2]\n')
    text("sweep_empty.toml", 'base = "good.toml"\n[axes]\n"shell.lam" = []\n')
    text("sweep.toml", 'base = "good.toml"\n[axes]\n"shell.lam" = [1, 2]\n')
    os.mkdir(os.path.join(d, "adir.nc"))
    with _NETCDF_LOCK:  # the netCDF library is not thread-safe: written once, copied
        if not _NETCDF:
            _NETCDF.update({
                "foreign.nc": xr.Dataset({"a": ("x", np.arange(3.0))}),
                # the shape of a run Dataset (pshell run) and of a critical-pressure sweep
                "run.nc": xr.Dataset({"n_negative": ("step", np.zeros(3, np.int32)),
                                      "pressure_over_pci": ("step", np.linspace(0, 1, 3))},
                                     attrs={"pshell_version": "0", "control": "pressure"}),
                "pcsweep.nc": xr.Dataset({"status": ("lam", np.array(["done", "done"]))},
                                         coords={"lam": [1.0, 2.0]},
                                         attrs={"pshell_version": "0", "sweep_axes": "lam",
                                                "sweep_kind": "critical_pressure"})})
            tmpl = tempfile.mkdtemp(prefix="bad_inputs_nc_")
            atexit.register(shutil.rmtree, tmpl, True)
            for name, ds in list(_NETCDF.items()):
                ds.to_netcdf(os.path.join(tmpl, name))
                _NETCDF[name] = os.path.join(tmpl, name)
    for name, path in _NETCDF.items():
        shutil.copy(path, os.path.join(d, name))


def _tree(d: str) -> set[str]:
    out = set()
    for root, dirs, files in os.walk(d):
        for name in dirs + files:
            out.add(os.path.relpath(os.path.join(root, name), d))
    return out


def run_row(row: dict, ranks: int, base: str) -> dict:
    """Run one row's command in a fresh folder; the outcome, per rank."""
    d = tempfile.mkdtemp(prefix=f"row{row['n']:02d}_n{ranks}_", dir=base)
    make_files(d)
    before = _tree(d)
    argv = shlex.split(row["command"])
    assert argv[0] == "pshell", row
    cmd = [sys.executable, "-m", "pshell", *argv[1:]]
    codes = os.path.join(base, f"codes_{row['n']:02d}_n{ranks}")
    os.mkdir(codes)
    if ranks > 1:
        # each rank's exit code into a file of its own (the wrapper exits 0, so that
        # mpiexec waits for every rank)
        wrap = ('"$@"; rc=$?; echo $rc > "$CODES/rank${OMPI_COMM_WORLD_RANK:-$PMI_RANK}";'
                ' exit 0')
        cmd = ["mpiexec", "-n", str(ranks), "sh", "-c", wrap, "sh", *cmd]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=d, timeout=300,
                       env=dict(ENV, CODES=codes))
    if ranks > 1:
        rc = [int(open(os.path.join(codes, f)).read()) for f in sorted(os.listdir(codes))]
    else:
        rc = [r.returncode]
    written = sorted(_tree(d) - before)
    out = {"rc": rc, "stdout": r.stdout, "stderr": r.stderr, "written": written, "dir": d}
    shutil.rmtree(d, ignore_errors=True)
    return out


def own_lines(stderr: str) -> list[str]:
    """stderr without mpiexec's trailer (from its first line of dashes on)."""
    lines = []
    for ln in stderr.splitlines():
        if re.fullmatch(r"-{20,}", ln.strip()):
            break
        if ln.strip():
            lines.append(ln)
    return lines


def message_of(result: dict) -> str:
    """The printed line, with the row's folder written ``TMP``."""
    lines = own_lines(result["stderr"])
    return lines[0].replace(result["dir"], "TMP") if lines else ""


ROWS = parse_table()
CASES = [(row, n) for row in ROWS for n in row["ranks"]]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """Every command of the table, run side by side once."""
    base = str(tmp_path_factory.mktemp("bad_inputs"))
    with ThreadPoolExecutor(max_workers=6) as pool:
        futures = {(row["n"], n): pool.submit(run_row, row, n, base) for row, n in CASES}
        return {k: f.result() for k, f in futures.items()}


def test_table_is_large_and_numbered():
    assert len(ROWS) >= 25
    assert [r["n"] for r in ROWS] == list(range(1, len(ROWS) + 1))
    assert len({r["command"] for r in ROWS}) == len(ROWS)
    assert all(r["message"].startswith("pshell: error: ") for r in ROWS)


@pytest.mark.parametrize("row, ranks", CASES,
                         ids=[f"{row['n']:02d}-n{n}" for row, n in CASES])
def test_bad_input(results, row, ranks):
    res = results[(row["n"], ranks)]
    text = res["stdout"] + res["stderr"]
    assert res["rc"] == [row["exit"]] * ranks, (res["rc"], text)
    lines = own_lines(res["stderr"])
    assert len(lines) == 1, text
    assert not res["stdout"].strip(), text
    assert text.count("pshell: error:") == 1, text
    assert "Traceback" not in text and "PETSC ERROR" not in text, text
    got, want = message_of(res), row["message"]
    if any(p in row["command"] for p in ROOT_ONLY_REASON) and os.geteuid() != 0:
        got, want = got.split(" (")[0], want.split(" (")[0]
    assert got == want
    assert not res["written"], res["written"]


def _good_run(args: list[str], tmp_path, ranks: int = 1):
    make_files(str(tmp_path))
    cmd = [sys.executable, "-m", "pshell", *args]
    if ranks > 1:
        cmd = ["mpiexec", "-n", str(ranks), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300,
                          env=ENV)


def test_good_petsc_options_pass_and_unused_ones_are_a_warning(tmp_path):
    # options the run's solvers read pass the check (and the trial solves print
    # nothing); an option of no prefix of pshell's that nothing read is a warning
    r = _good_run(["run", "good.toml", "-o", "out.nc", "--no-progress",
                   "-cont_ksp_type", "preonly", "-cont_pc_type", "cholesky",
                   "-stab_track_guard", "2", "-stab_eps_tol", "1e-9",
                   "-foo_bar", "3"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out.nc").exists()
    assert r.stderr.strip().splitlines() == ["pshell: warning: PETSc option -foo_bar never used"]
    assert "Residual norms" not in r.stdout


def test_unused_option_warning_once_on_two_ranks(tmp_path):
    r = _good_run(["solve", "--level", "1", "--pressure", "1e-5", "-o", "out.nc",
                   "-pshell_snes_rtol", "1e-8", "-foo_bar", "3", "-options_left", "0"],
                  tmp_path, ranks=2)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("pshell: warning: PETSc option -foo_bar never used") == 1, r.stderr
    assert "options_left" not in r.stderr and "snes_rtol" not in r.stderr


@pytest.mark.mpi
def test_observables_are_the_keys_of_observe():
    """``continuation.target`` is checked against OBSERVABLES: the keys of observe."""
    from helpers import make_model
    from pshell.problems.controls import OBSERVABLES, PressureControl, VolumeControl

    model = make_model(level=0)
    for control in (PressureControl, VolumeControl):
        problem = control(model)
        w = problem.create_vec()
        assert sorted(problem.observe(w, problem.V0)) == sorted(OBSERVABLES)
        w.destroy()


def write_table(path: str = DOC) -> None:
    """Fill the message column of the table with what the code prints (1 rank)."""
    base = tempfile.mkdtemp(prefix="bad_inputs_")
    try:
        with ThreadPoolExecutor(max_workers=6) as pool:
            res = dict(zip([r["n"] for r in ROWS],
                           pool.map(lambda r: run_row(r, 1, base), ROWS), strict=True))
    finally:
        shutil.rmtree(base, ignore_errors=True)
    out = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
            if len(cells) == 6 and cells[0].isdigit():
                r = res[int(cells[0])]
                cells[3] = f"`{message_of(r)}`"
                cells[4] = str(r["rc"][0])
                line = "| " + " | ".join(cells) + " |\n"
            out.append(line)
    with open(path, "w", encoding="utf-8") as fh:
        fh.writelines(out)


if __name__ == "__main__" and "--write" in sys.argv:
    write_table()
