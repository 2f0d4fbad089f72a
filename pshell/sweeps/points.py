"""Where a sweep keeps its files: one result file per point and the merged dataset."""

import os

from pshell.sweeps.spec import SweepPoint

POINTS = "points"
MERGED = "sweep.nc"


def point_path(out: str, point: SweepPoint) -> str:
    """The result file of ``point`` in the output folder ``out``."""
    return os.path.join(out, POINTS, point.slug + ".nc")


def point_status(out: str, point: SweepPoint) -> str:
    """``"done"``, ``"failed"`` or ``"missing"`` (no file, or one for another config)."""
    path = point_path(out, point)
    if not os.path.exists(path):
        return "missing"
    attrs = read_attrs(path)
    if attrs is None or attrs.get("sweep_config_hash") != point.config_hash:
        return "missing"
    return str(attrs.get("sweep_status", "missing"))


def read_attrs(path: str) -> dict | None:
    """The global attributes of a netCDF file (``None`` if unreadable)."""
    import netCDF4

    try:
        with netCDF4.Dataset(path) as nc:
            return {k: nc.getncattr(k) for k in nc.ncattrs()}
    except OSError:
        return None
