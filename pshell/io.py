"""Results on disk: xarray Datasets (netCDF4) and ParaView shapes (VTU).

Every writer is atomic: the file is written under a temporary name in the
target folder and renamed into place, so a crash never leaves a half-written
result.  Only rank 0 writes.
"""

from __future__ import annotations

import base64
import datetime
import math
import os
import platform
import sys
import tempfile
from contextlib import contextmanager

import numpy as np


@contextmanager
def atomic_path(path: str):
    """Yield a temporary path beside ``path``; rename onto it on success."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.splitext(path)[1], dir=folder)
    os.close(fd)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def provenance() -> dict[str, str]:
    """Package and library versions and the command line."""
    from petsc4py import PETSc

    from pshell import __version__

    major, minor, sub = PETSc.Sys.getVersion()
    return {"pshell_version": __version__, "petsc_version": f"{major}.{minor}.{sub}",
            "command_line": " ".join(sys.argv), "git_commit": _git_commit(),
            "date_utc": datetime.datetime.now(datetime.UTC).isoformat(
                timespec="seconds"),
            "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores",
            "mpi_ranks": PETSc.COMM_WORLD.getSize()}


def _git_commit() -> str:
    """The commit of the source tree (``"unknown"`` outside a git checkout)."""
    import subprocess

    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return out + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _b64(arr: np.ndarray) -> str:
    raw = np.ascontiguousarray(arr).tobytes()
    head = np.array([len(raw)], dtype=np.uint32).tobytes()
    return base64.b64encode(head + raw).decode("ascii")


_VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.int64): "Int64",
              np.dtype(np.int32): "Int32", np.dtype(np.uint8): "UInt8"}


def _data_array(name: str, arr: np.ndarray) -> str:
    arr = np.asarray(arr)
    ncomp = 1 if arr.ndim == 1 else arr.shape[1]
    return (f'<DataArray type="{_VTK_TYPES[arr.dtype]}" Name="{name}" '
            f'NumberOfComponents="{ncomp}" format="binary">{_b64(arr)}</DataArray>\n')


def write_results(ds, path: str, shape: dict | None = None,
                  shape_path: str | None = None) -> None:
    """Write a Dataset and its shape file so that either both appear or neither.

    Both are written under temporary names first and renamed at the end.
    """
    from contextlib import ExitStack

    with ExitStack() as stack:
        tmp_nc = stack.enter_context(atomic_path(path))
        if shape is not None and shape_path:
            tmp_vtu = stack.enter_context(atomic_path(shape_path))
            write_vtu(tmp_vtu, shape["points"], shape["triangles"],
                      point_data=shape.get("point_data"), cell_data=shape.get("cell_data"),
                      atomic=False)
        ds.to_netcdf(tmp_nc, engine="netcdf4")


def write_run(ds, path: str, shapes: list[tuple[str, dict]]) -> list[str]:
    """Write a run's Dataset with one VTU per shape and a ParaView collection.

    The shapes go to ``<stem>_<label>.vtu`` beside ``path`` and are listed in
    ``<stem>.pvd`` (open that in ParaView to step through them); every file
    is written atomically and the Dataset last, so a complete ``.nc`` means a
    complete run.  Returns the shape file names (also in the attribute
    ``shape_files``).
    """
    stem = os.path.splitext(path)[0]
    names = []
    for label, shape in shapes:
        vtu = f"{stem}_{label}.vtu"
        write_vtu(vtu, shape["points"], shape["triangles"], point_data=shape.get("point_data"))
        names.append(os.path.basename(vtu))
    if names:
        entries = "".join(f'<DataSet timestep="{k}" part="0" file="{n}"/>\n'
                          for k, n in enumerate(names))
        with atomic_path(stem + ".pvd") as tmp, open(tmp, "w") as fh:
            fh.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                     f"<Collection>\n{entries}</Collection>\n</VTKFile>\n")
    ds.attrs["shape_files"] = " ".join(names)
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4")
    return names


def write_vtu(path: str, points: np.ndarray, triangles: np.ndarray,
              point_data: dict[str, np.ndarray] | None = None,
              cell_data: dict[str, np.ndarray] | None = None, atomic: bool = True) -> None:
    """Write a triangle surface as a VTK XML UnstructuredGrid (ParaView)."""
    points = np.asarray(points, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    parts = ['<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="0.1" '
             'byte_order="LittleEndian" header_type="UInt32">\n<UnstructuredGrid>\n'
             f'<Piece NumberOfPoints="{len(points)}" NumberOfCells="{len(tri)}">\n',
             "<Points>\n", _data_array("Points", points), "</Points>\n", "<Cells>\n",
             _data_array("connectivity", tri.reshape(-1)),
             _data_array("offsets", 3 * np.arange(1, len(tri) + 1, dtype=np.int64)),
             _data_array("types", np.full(len(tri), 5, dtype=np.uint8)), "</Cells>\n",
             "<PointData>\n"]
    for name, arr in (point_data or {}).items():
        parts.append(_data_array(name, np.asarray(arr, dtype=np.float64)))
    parts.append("</PointData>\n<CellData>\n")
    for name, arr in (cell_data or {}).items():
        a = np.asarray(arr)
        parts.append(_data_array(name, a.astype(np.float64 if a.dtype.kind == "f"
                                                else np.int64)))
    parts.append("</CellData>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")
    if not atomic:
        with open(path, "w") as fh:
            fh.write("".join(parts))
        return
    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        fh.write("".join(parts))


def read_vtu_array(path: str, name: str, ncomp: int = 3) -> np.ndarray:
    """Read back one float array of a file written by :func:`write_vtu`."""
    import re

    with open(path) as fh:
        text = fh.read()
    m = re.search(rf'Name="{name}"[^>]*>([^<]+)<', text)
    if m is None:
        raise KeyError(f"{path}: no array {name!r}")
    raw = base64.b64decode(m.group(1))
    return np.frombuffer(raw[4:], dtype=np.float64).reshape(-1, ncomp)


def read_vtu_points(path: str) -> np.ndarray:
    """Points of a file written by :func:`write_vtu`."""
    return read_vtu_array(path, "Points")


def spheroid_fit(x: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    """Least-squares spheroid ``rho^2 / a^2 + z^2 / c^2 = 1`` about ``axis``.

    Returns ``(a, c)``: equatorial and polar semi-axes of the best fit.
    """
    z = x @ axis
    rho2 = np.einsum("ij,ij->i", x, x) - z**2
    M = np.stack([rho2, z**2], axis=1)
    coef, *_ = np.linalg.lstsq(M, np.ones(len(x)), rcond=None)
    return float(coef[0] ** -0.5), float(coef[1] ** -0.5)


def total_wall_time(wall_s) -> float:
    """Wall time (s) of a run over all its sessions, from the per-step clock ``wall_s``.

    Runs resumed before the clock was carried over restarted it at each session; the
    last reading of each session then adds up (a run whose clock never restarts gives
    its last reading).  Time while a run was paused (SIGSTOP) counts.
    """
    w = np.asarray(wall_s, dtype=np.float64)
    w = w[np.isfinite(w)]
    if not len(w):
        return math.nan
    return float(w[np.flatnonzero(np.diff(w) < 0)].sum() + w[-1])
