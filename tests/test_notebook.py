"""examples/analysis.ipynb runs from top to bottom.

Three times: on the committed ``docs/sweeps`` (whatever state the phase sweep is in), on a
made-up merged phase sweep with finished and failed points (so that the plotting of
finished points runs even while no real point is done), and on point files without a
merged ``sweep.nc`` (a fresh clone before the merge).  A cell that raises fails the test.

The kernel is this interpreter (``sys.executable``, the venv's python, so the venv's
packages are used): a kernel spec written into ``tmp_path`` whose argv is
``[sys.executable, "-m", "ipykernel_launcher", ...]``, handed to nbclient through its own
``KernelSpecManager``.  That depends neither on an installed kernel spec nor on which
``python3`` is first on PATH.  The Jupyter/IPython directories point into ``tmp_path`` and
matplotlib runs on Agg, so nothing is written outside it.
"""

import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "examples" / "analysis.ipynb"
SWEEPS = ROOT / "docs" / "sweeps"

# appended to the notebook in memory: draws every figure (Agg draws lazily, so errors of
# drawing, e.g. of log axes, show up only here) and checks the kernel's interpreter
CHECK = f"""
import sys, matplotlib, matplotlib.pyplot as plt
assert matplotlib.get_backend().lower() == "agg", matplotlib.get_backend()
assert sys.executable == {sys.executable!r}, sys.executable
for n in plt.get_fignums():
    plt.figure(n).canvas.draw()
print("figures:", len(plt.get_fignums()))
"""


def _execute(tmp_path, monkeypatch, sweeps=None):
    # scripts/setup.sh installs them (Debian: python3-nbclient, python3-ipykernel)
    import nbclient
    import nbformat
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager

    kernels = tmp_path / "kernels"
    (kernels / "pshell-venv").mkdir(parents=True)
    (kernels / "pshell-venv" / "kernel.json").write_text(json.dumps({
        # -Xfrozen_modules=off: silences the debugger's warning about frozen modules
        "argv": [sys.executable, "-Xfrozen_modules=off", "-m", "ipykernel_launcher",
                 "-f", "{connection_file}"],
        "display_name": "pshell venv", "language": "python"}))
    for var, sub in [("JUPYTER_RUNTIME_DIR", "runtime"), ("JUPYTER_DATA_DIR", "data"),
                     ("JUPYTER_CONFIG_DIR", "config"), ("IPYTHONDIR", "ipython")]:
        monkeypatch.setenv(var, str(tmp_path / sub))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    if sweeps is None:
        monkeypatch.delenv("PSHELL_SWEEPS", raising=False)
    else:
        monkeypatch.setenv("PSHELL_SWEEPS", str(sweeps))

    nb = nbformat.read(NOTEBOOK, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(CHECK))
    km = KernelManager(kernel_name="pshell-venv",
                       kernel_spec_manager=KernelSpecManager(kernel_dirs=[str(kernels)]))
    client = nbclient.NotebookClient(nb, km=km, timeout=120,
                                     resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    return nb


def _text(nb):
    out = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            out.append(o.get("text", ""))
            out.append(o.get("data", {}).get("text/plain", ""))
    return "\n".join(out)


def _copy_pc_sweeps(dest):
    dest.mkdir()
    for f in sorted(SWEEPS.glob("lam_rh*.nc")):
        (dest / f.name).write_bytes(f.read_bytes())


def _fake_phase_sweep():
    """A merged collapse sweep of 3 λ × 2 R/h: four points done, one failed, one missing."""
    import xarray as xr

    lam, rh = [0.25, 1.0, 4.0], [50.0, 90.0]
    grid = np.round(0.005 * np.arange(1, 181), 6)
    status = np.array([[1, 1], [2, 0], [1, 1]], dtype=np.int8)
    phase = np.array([["single", "double"], ["", ""], ["multiple", "single"]], dtype=object)
    done = status == 1
    beta = np.where(done, 0.8, np.nan)
    U = np.where(done[..., None], 1e-5 * grid**0.8, np.nan)
    dims = ("lam", "slenderness")
    return xr.Dataset({
        "status": (dims, status), "phase": (dims, phase),
        "ridge_corners": (dims, np.where(done, [[0, 2], [0, 0], [3, 0]], -1).astype(np.int32)),
        "n_indentations": (dims, np.where(done, [[1, 2], [0, 0], [4, 1]], -1).astype(np.int32)),
        "beta": (dims, beta), "beta_stderr": (dims, beta * 0.01),
        "energy_fit_prefactor": (dims, np.where(done, 1e-5, np.nan)),
        "energy_fit_min": (dims, np.where(done, 0.1, np.nan)),
        "energy_fit_max": (dims, np.where(done, 0.6, np.nan)),
        "wall_time_s": (dims, np.where(done, 100.0, np.nan)),
        "error": (dims, np.array([["", ""], ["diverged", ""], ["", ""]], dtype=object)),
        "energy_total": ((*dims, "dV_over_V0"), U),
        "pressure_over_pci": ((*dims, "dV_over_V0"), U * 0 + 0.3),
    }, coords={"lam": lam, "slenderness": rh, "dV_over_V0": grid},
        attrs={"sweep_kind": "collapse", "n_points": 6, "n_done": 4})


def _fake_point_file(path, lam, rh):
    import xarray as xr

    x = np.linspace(0.0, 0.9, 50)
    xr.Dataset({"dV_over_V0": ("step", x), "energy_total": ("step", 1e-5 * x**0.8),
                "pressure_over_pci": ("step", 0.3 + 0 * x)},
               attrs={"shell_lam": lam, "shell_slenderness": rh, "sweep_status": "done",
                      "final_phase": "single", "final_n_indentations": 1,
                      "final_ridge_corners": 0, "energy_beta": 0.8,
                      "energy_beta_stderr": 0.001, "energy_fit_prefactor": 1e-5,
                      "energy_fit_min": 0.1, "energy_fit_max": 0.6}).to_netcdf(path)


def test_notebook_on_docs_sweeps(tmp_path, monkeypatch):
    nb = _execute(tmp_path, monkeypatch)
    text = _text(nb)
    assert "lam_rh50" in text and "phase sweep from" in text
    assert "figures: 2" in text or "figures: 3" in text  # section 5 needs a done point


def test_notebook_with_finished_points(tmp_path, monkeypatch):
    sweeps = tmp_path / "sweeps"
    _copy_pc_sweeps(sweeps)
    (sweeps / "phase").mkdir()
    _fake_phase_sweep().to_netcdf(sweeps / "phase" / "sweep.nc")
    text = _text(_execute(tmp_path, monkeypatch, sweeps))
    assert "'missing': 1, 'done': 4, 'failed': 1" in text
    assert "figures: 3" in text


def test_notebook_from_point_files(tmp_path, monkeypatch):
    sweeps = tmp_path / "sweeps"
    _copy_pc_sweeps(sweeps)
    (sweeps / "phase" / "points").mkdir(parents=True)
    _fake_point_file(sweeps / "phase" / "points" / "lam4_slenderness90.nc", 4.0, 90.0)
    text = _text(_execute(tmp_path, monkeypatch, sweeps))
    assert "1 point files (no sweep.nc yet)" in text and "'done': 1" in text
    assert "figures: 3" in text


def test_notebook_is_stored_without_outputs():
    nb = json.loads(NOTEBOOK.read_text())
    assert all(not c.get("outputs") and c.get("execution_count") is None
               for c in nb["cells"] if c["cell_type"] == "code")
    assert os.path.getsize(NOTEBOOK) < 100_000
