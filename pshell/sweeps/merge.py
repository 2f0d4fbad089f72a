"""Merging a sweep's point files into one Dataset, and its summary for ``pshell info``.

``OUT/sweep.nc`` has one dimension per sweep axis (named after the config key
without its section: ``lam``, ``slenderness``, ``seed``, ...; the key is the
coordinate's ``config_key`` attribute) and per point:

``status``          0 missing, 1 done, 2 failed (CF ``flag_values`` / ``flag_meanings``)
``p_c``             pressure of the first event (units of E, R = 1); NaN unless done
``p_c_over_pci``    p_c / p_ci,  p_ci = 2 E h^2 / (R^2 sqrt(3 (1 - nu^2)))
``p_c_over_pc_stiff``  p_c / p_c,stiff, p_c,stiff = 4 max(E_m, E_z) (h/R)^2 /
                    sqrt(12 (1 - min(nu_zm, nu_mz)^2))
``p_ci``, ``p_c_stiff``  the two scales (known for every point, run or not)
``event_kind``      kind of the first event (fold, branch_point; none if the run
                    ended without one; "" unless done)
``critical_degree``, ``critical_multiplicity``  of the critical mode (-1 unless done)
``critical_dV_over_V0``  volume change at the first event
``n_steps``, ``wall_time_s``, ``n_ranks``, ``n_dofs``, ``n_newton_iterations``,
``n_factorizations``  cost of the run
``error``           message of a failed point

A sweep of collapse runs has other per-point variables
(:mod:`pshell.sweeps.collapse`); the attribute ``sweep_kind`` says which
(``critical_pressure`` or ``collapse``).

Missing and failed points stay in the Dataset with NaN results: nothing is
dropped.  Only rank 0 calls this.
"""

from __future__ import annotations

import os

import numpy as np

from pshell.sweeps.collapse import format_collapse_sweep, merge_collapse
from pshell.sweeps.dataset import STATUS, axis_coords, mark_status, status_var, sweep_attrs
from pshell.sweeps.points import MERGED, point_path, read_attrs
from pshell.sweeps.spec import SweepSpec

_FLOAT = {"p_c": "E", "p_c_over_pci": "1", "p_c_over_pc_stiff": "1",
          "critical_dV_over_V0": "1", "wall_time_s": "s"}
_INT = ("critical_degree", "critical_multiplicity", "n_steps", "n_ranks", "n_dofs",
        "n_newton_iterations", "n_factorizations")
#: where a variable's value lives in a point file's attributes, when not under its name
_ATTR = {"n_newton_iterations": "stats_newton_iterations",
         "n_factorizations": "stats_factorizations"}
_LONG = {
    "p_c": "critical pressure: pressure of the first event",
    "p_c_over_pci": "critical pressure / classical isotropic buckling pressure p_ci",
    "p_c_over_pc_stiff": "critical pressure / p_c,stiff (stiffer modulus, smaller Poisson "
                         "ratio)",
    "p_ci": "classical buckling pressure 2 E h^2 / (R^2 sqrt(3 (1 - nu^2)))",
    "p_c_stiff": "4 max(E_m, E_z) (h/R)^2 / sqrt(12 (1 - min(nu_zm, nu_mz)^2))",
    "critical_dV_over_V0": "volume change (V0 - V) / V0 at the first event",
    "critical_degree": "spherical-harmonic degree of the critical mode",
    "critical_multiplicity": "multiplicity of the first event",
    "n_steps": "continuation steps of the run",
    "wall_time_s": "wall time of the run",
    "n_ranks": "MPI ranks of the run",
    "n_dofs": "degrees of freedom of the model",
    "n_newton_iterations": "Newton iterations of the run",
    "n_factorizations": "MUMPS factorisations of the run",
    "event_kind": "kind of the first event (fold, branch_point; none: no event)",
    "error": "error message of a failed run",
}


def merge_sweep(spec: SweepSpec, out: str):
    """The merged Dataset of the point files in ``out`` (not written); a sweep of
    collapse runs is merged by :func:`pshell.sweeps.collapse.merge_collapse`."""
    if spec.kind == "collapse":
        return merge_collapse(spec, out)
    import xarray as xr

    shape = spec.shape
    n = len(spec.points)
    status = np.zeros(n, dtype=np.int8)
    floats = {k: np.full(n, np.nan) for k in _FLOAT}
    ints = {k: np.full(n, -1, dtype=np.int32) for k in _INT}
    kind = np.full(n, "", dtype=object)
    error = np.full(n, "", dtype=object)
    p_ci, p_stiff = np.empty(n), np.empty(n)
    for p in spec.points:
        shell = p.config.shell
        p_ci[p.index] = shell.material.p_classical(shell.slenderness)
        p_stiff[p.index] = shell.material.p_stiff(shell.slenderness)
        path = point_path(out, p)
        a = read_attrs(path) if os.path.exists(path) else None
        if a is None or a.get("sweep_config_hash") != p.config_hash:
            continue
        if not mark_status(a, p.index, status, error, floats, ints):
            continue
        for k in _FLOAT:
            floats[k][p.index] = float(a.get(k, np.nan))
        for k in _INT:
            ints[k][p.index] = int(a.get(_ATTR.get(k, k), -1))
        kind[p.index] = str(a.get("critical_kind", "none"))
    dims = [a.name for a in spec.axes]

    def var(values, key, units=None):
        attrs = {"long_name": _LONG[key]}
        if units:
            attrs["units"] = units
        return dims, values.reshape(shape), attrs

    data = {k: var(v, k, _FLOAT[k]) for k, v in floats.items()}
    data.update({k: var(v, k) for k, v in ints.items()})
    data["p_ci"] = var(p_ci, "p_ci", "E")
    data["p_c_stiff"] = var(p_stiff, "p_c_stiff", "E")
    data["event_kind"] = var(kind.astype(str), "event_kind")
    data["error"] = var(error.astype(str), "error")
    data["status"] = status_var(spec, status)
    return xr.Dataset(data, coords=axis_coords(spec), attrs=sweep_attrs(spec, status))


def write_merged(spec: SweepSpec, out: str):
    """Merge and write ``out/sweep.nc`` atomically; the Dataset."""
    from pshell.io import atomic_path

    ds = merge_sweep(spec, out)
    with atomic_path(os.path.join(out, MERGED)) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4")
    return ds


def combine_sweeps(datasets: list):
    """One Dataset of several merged sweeps over the same axes.

    Parameters
    ----------
    datasets : list of xarray.Dataset
        Merged sweeps (``sweep.nc``) of one kind with the same dimensions, any
        coordinate values.

    Returns
    -------
    xarray.Dataset
        On the union of the coordinates (outer join); each point is taken from the
        first Dataset where it is done, else the first where it failed, else missing.
    """
    import xarray as xr

    if len(datasets) == 1:
        return datasets[0]
    dims = [tuple(d.status.dims) for d in datasets]
    if len(set(dims)) != 1:
        raise ValueError(f"sweeps over different axes cannot be combined: {dims}")
    kinds = sorted({d.attrs.get("sweep_kind", "critical_pressure") for d in datasets})
    if len(kinds) > 1:
        raise ValueError(f"sweeps of different kinds cannot be combined: {', '.join(kinds)}")
    first = datasets[0]
    ints = [k for k in first.data_vars if first[k].dtype.kind in "iu"]
    fill = {k: -1 for k in ints}
    fill.update({k: "" for k in first.data_vars if first[k].dtype.kind in "OUS"})
    fill["status"] = 0
    aligned = xr.align(*datasets, join="outer", fill_value=fill)
    ds = aligned[0].copy()
    for rank in (1, 2):  # done first, then failed
        for other in aligned[1:]:
            take = (other.status == rank) & (ds.status != 1) & (ds.status != rank)
            for name in ds.data_vars:
                ds[name] = xr.where(take, other[name], ds[name], keep_attrs=True)
    for k in ints:
        ds[k] = ds[k].astype(first[k].dtype)
    counts = {s: int((ds.status == k).sum()) for k, s in enumerate(STATUS)}
    names = " + ".join(d.attrs.get("sweep_name", "?") for d in datasets)
    ds.attrs.update({"n_points": int(ds.status.size), "n_done": counts["done"],
                     "n_failed": counts["failed"], "n_missing": counts["missing"],
                     "sweep_name": names, "title": f"pshell sweeps {names}"})
    return ds


def is_sweep(ds) -> bool:
    return "status" in ds and "sweep_axes" in ds.attrs


def is_collapse_sweep(ds) -> bool:
    """A merged sweep of collapse runs (``sweep_kind = "collapse"``)."""
    return is_sweep(ds) and ds.attrs.get("sweep_kind") == "collapse"


def format_sweep(ds) -> str:
    """Human summary of a merged sweep: counts, cost, and p_c over the seeds (a
    collapse sweep: :func:`pshell.sweeps.collapse.format_collapse_sweep`)."""
    if is_collapse_sweep(ds):
        return format_collapse_sweep(ds)
    a = ds.attrs
    dims = list(ds["status"].dims)
    lines = [f"sweep {a.get('sweep_name', '?')}: "
             + " x ".join(f"{d} ({ds.sizes[d]})" for d in dims)
             + f" = {a['n_points']} points",
             f"  done {a['n_done']}, failed {a['n_failed']}, missing {a['n_missing']}; "
             f"run time {np.nansum(ds.wall_time_s.values):.0f} s in total, "
             f"{_done_mean(ds, 'wall_time_s'):.1f} s per finished run "
             f"({_done_mean(ds, 'n_steps'):.1f} steps, "
             f"{_done_mean(ds, 'n_factorizations'):.0f} factorisations)"]
    group = [d for d in dims if d != "seed"]
    valid = (ds.status == 1) & np.isfinite(ds.p_c)
    lines.append("  " + " ".join(f"{d:>11}" for d in group)
                 + f" {'n':>3} {'p_c/p_ci':>19} {'p_c/p_c,stiff':>19} {'degree':>7}")
    for idx in np.ndindex(*[ds.sizes[d] for d in group]):
        sel = dict(zip(group, idx, strict=True))
        ok = valid.isel(sel).values.reshape(-1)
        sub = ds.isel(sel)
        vals = " ".join(f"{_fmt(ds[d].values[i]):>11}" for d, i in sel.items())

        def pm(name, sub=sub, ok=ok):
            v = sub[name].values.reshape(-1)[ok]
            if not len(v):
                return f"{'-':>19}"
            if len(v) == 1:
                return f"{v[0]:9.5f}{'':>10}"
            return f"{v.mean():9.5f} ± {v.std(ddof=1):7.5f}"

        deg = sub.critical_degree.values.reshape(-1)[ok]
        deg = "-" if not len(deg) else (f"{deg.min()}" if deg.min() == deg.max()
                                        else f"{deg.min()}-{deg.max()}")
        lines.append(f"  {vals} {int(ok.sum()):3d} {pm('p_c_over_pci')} "
                     f"{pm('p_c_over_pc_stiff')} {deg:>7}")
    failed = np.argwhere(ds.status.values == 2)
    for idx in failed[:10]:
        where = ", ".join(f"{d}={_fmt(ds[d].values[i])}" for d, i in zip(dims, idx, strict=True))
        lines.append(f"  failed: {where}: {ds.error.values[tuple(idx)]}")
    if len(failed) > 10:
        lines.append(f"  ... and {len(failed) - 10} more failed points")
    return "\n".join(lines)


def _done_mean(ds, name: str) -> float:
    v = ds[name].values[ds.status.values == 1]
    return float(v.mean()) if v.size else float("nan")


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float | np.floating) else str(v)
