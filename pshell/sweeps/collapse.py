"""Merging a sweep of collapse runs (``load.control = "collapse"``) and its summary.

Each point file (``OUT/points/<slug>.nc``) holds the Dataset of
:func:`pshell.jobs.collapse.run_collapse` and the final shape
(:func:`pshell.sweeps.run.add_final_shape`).  ``OUT/sweep.nc`` has one
dimension per sweep axis (``lam``, ``slenderness``, ...) and per point:

``status``                 0 missing, 1 done, 2 failed (CF flags, as for p_c sweeps)
``phase``                  final phase: single, double, multiple or none ("" unless done)
``n_indentations``         indentations of the final state
``ridge_corners``          ridge corners N of the final state's largest indentation
``transient``              1 when more indentations were seen earlier than at the end
``max_indentations``       the most indentations of any state (both from the run's
                           per-step records, by the morphology rule of the run's code; a
                           point's final morphology may have been rewritten since by
                           ``scripts/final_morphology.py --write``, see its
                           ``final_morphology_source``)
``beta``, ``beta_stderr``  U ∝ (ΔV/V0)^β over the run's fit window, with its error
``energy_fit_prefactor``, ``energy_fit_min``, ``energy_fit_max``  the rest of that fit
``energy_peak``, ``energy_peak_dV_over_V0``  the first energy peak
``first_jump_dV_over_V0``  ΔV/V0 after the first jump
``p_c_over_pci``           p/p_ci of the last stable state before the first jump
``first_jump_pressure_after_over_pci``  p/p_ci after it
``contact_onset_dV_over_V0``  first state with self-contact
``min_gap_brute_over_h_all``  smallest brute-force gap of the run / h
``stretch_min_all``        smallest principal stretch over the steps that recorded it
                           (NaN for points run before it was; a point resumed from an
                           older checkpoint has it for its later steps only;
                           :mod:`pshell.analysis.strain`)
``stretch_min_final``      smallest principal stretch of the final state (for points run
                           before, added from their final shape by
                           ``scripts/point_stretches.py --write``)
``membrane_convexity_final``  the smallest membrane convexity of the final state
                           (:func:`pshell.analysis.strain.membrane_convexity`; below 0:
                           the membrane law has softened; NaN for points run before it
                           was recorded, which are judged by their stretch)
``final_dV_over_V0``, ``final_pressure_over_pci``  the last state
``contact_range_over_h``   range of the contact penalty / h (mesh dependent)
``mesh_level``, ``p_ci``, ``pogorelov_scale``  known for every point (from its config)
``n_steps``, ``n_jumps``, ``n_newton_iterations``, ``n_factorizations``,
``n_ranks``, ``n_dofs``, ``wall_time_s``  cost (``wall_time_s`` over all sessions of a
                           resumed point, pauses included)
``error``                  why a failed point failed
``point_file``             the point's file, relative to the merged file's folder

and on the common grid ``dV_over_V0`` (:func:`dv_grid`: steps of
:data:`FINE_STEP` up to :data:`FINE_TOP`, then :data:`GRID_STEP` up to the
largest target of the sweep) the curves ``energy_total``
(U = membrane + bending + contact) and ``pressure_over_pci``, linearly
interpolated from each run's steps, NaN outside its range and for points
that are not done.  Jumps are at (nearly) fixed volume, so the interpolation
joins the states on both sides of a jump across a step of ``step_min``.
Missing and failed points stay in the Dataset with NaN results.
"""

from __future__ import annotations

import math
import os

import numpy as np

from pshell.analysis.strain import SVK_SOFTENING_STRETCH
from pshell.analysis.strain import softened as softened_state
from pshell.errors import InputError
from pshell.io import total_wall_time
from pshell.sweeps.dataset import axis_coords, mark_status, status_var, sweep_attrs
from pshell.sweeps.points import POINTS, point_path
from pshell.sweeps.spec import SweepSpec

#: spacing of the common ΔV/V0 grid of the merged curves
GRID_STEP = 0.005
#: finer spacing below :data:`FINE_TOP`: the quadratic rise and the first energy peak
#: (ΔV/V0 ≈ 0.01-0.04) must show on the log-log energy plots
FINE_STEP = 0.0005
FINE_TOP = 0.05
#: the phases of :func:`pshell.analysis.morphology.classify`
PHASES = ("single", "double", "multiple", "none")

#: float results: name -> (attribute of the point file, units, long name)
FLOATS = {
    "beta": ("energy_beta", "1", "exponent of U ∝ (dV/V0)^beta over the fit window"),
    "beta_stderr": ("energy_beta_stderr", "1", "standard error of beta (regression)"),
    "energy_fit_prefactor": ("energy_fit_prefactor", "E R3", "prefactor of the energy fit"),
    "energy_fit_min": ("energy_fit_min", "1", "smallest dV/V0 of the energy fit"),
    "energy_fit_max": ("energy_fit_max", "1", "largest dV/V0 of the energy fit"),
    "energy_peak": ("energy_peak", "E R3", "energy at its first peak"),
    "energy_peak_dV_over_V0": ("energy_peak_dV_over_V0", "1", "dV/V0 of the first energy peak"),
    "first_jump_dV_over_V0": ("first_jump_dV_over_V0", "1", "dV/V0 after the first jump"),
    "p_c_over_pci": ("p_c_over_pci", "1",
                     "p / p_ci of the last stable state before the first jump"),
    "first_jump_pressure_after_over_pci": ("first_jump_pressure_after_over_pci", "1",
                                           "p / p_ci after the first jump"),
    "contact_onset_dV_over_V0": ("contact_onset_dV_over_V0", "1",
                                 "dV/V0 of the first state with self-contact"),
    "min_gap_brute_over_h_all": ("min_gap_brute_over_h_all", "1",
                                 "smallest brute-force gap of the run / h"),
    "stretch_min_all": ("stretch_min_all", "1",
                        "smallest principal stretch of the mid-surface over the run"),
    "stretch_min_final": ("stretch_min_final", "1",
                          "smallest principal stretch of the mid-surface, final state"),
    "membrane_convexity_final": ("membrane_convexity_final", "1",
                                 "smallest membrane convexity (below 0: softened), "
                                 "final state"),
    "contact_range_over_h": ("contact_range_over_h", "1", "contact penalty range / h"),
    "wall_time_s": ("wall_time_s", "s", "wall time of the run, all its sessions"),
}
#: integer results (-1 unless done): name -> (attribute, long name)
INTS = {
    "n_indentations": ("final_n_indentations", "indentations of the final state"),
    "ridge_corners": ("final_ridge_corners", "ridge corners N of the final state"),
    "transient": ("transient", "1: more indentations earlier than at the end (the run's "
                  "per-step morphology, by the rule of its code)"),
    "max_indentations": ("max_indentations", "most indentations of any state (the run's "
                         "per-step morphology, by the rule of its code)"),
    "n_steps": ("n_steps", "volume steps of the run"),
    "n_jumps": ("n_jumps", "jumps of the run"),
    "n_newton_iterations": ("stats_newton_iterations", "Newton iterations of the run"),
    "n_factorizations": ("stats_factorizations", "MUMPS factorisations of the run"),
    "n_ranks": ("n_ranks", "MPI ranks of the run"),
    "n_dofs": ("n_dofs", "degrees of freedom of the model"),
}
#: curves on the common grid: name -> (per-step variable, units, long name)
CURVES = {
    "energy_total": ("energy_total", "E R3", "U = membrane + bending + contact energy"),
    "pressure_over_pci": ("pressure_over_pci", "1", "pressure / p_ci"),
}


def dv_grid(spec: SweepSpec) -> np.ndarray:
    """The common ΔV/V0 grid: ``FINE_STEP, 2 FINE_STEP, ...`` below ``FINE_TOP``, then
    ``FINE_TOP, FINE_TOP + GRID_STEP, ...`` up to the largest target of the sweep's
    points (included, rounded up to the grid)."""
    top = max(p.config.collapse.target for p in spec.points)
    fine = FINE_STEP * np.arange(1, round(FINE_TOP / FINE_STEP))
    fine = fine[fine < top + FINE_STEP - 1e-9]
    if fine.size and fine[-1] >= top - 1e-12:
        return np.round(fine, 12)
    n = max(0, math.ceil((top - FINE_TOP) / GRID_STEP - 1e-9))
    coarse = FINE_TOP + GRID_STEP * np.arange(0, n + 1)
    return np.round(np.concatenate([fine, coarse]), 12)


def _read_point(path: str):
    """The attributes, the last ΔV/V0 and the curves of a point file (None if
    unreadable)."""
    import netCDF4

    try:
        with netCDF4.Dataset(path) as nc:
            attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
            if "wall_s" in nc.variables:
                attrs["wall_time_s"] = max(float(attrs.get("wall_time_s", 0.0)), total_wall_time(
                    np.asarray(nc.variables["wall_s"][:], dtype=np.float64)))
            curves = {}
            if attrs.get("sweep_status") == "done":
                x = np.asarray(nc.variables["dV_over_V0"][:], dtype=np.float64)
                curves = {k: np.asarray(nc.variables[v][:], dtype=np.float64)
                          for k, (v, _, _) in CURVES.items()}
                curves["dV_over_V0"] = x
            return attrs, curves
    except (OSError, KeyError):
        return None


#: grid points this close (in ΔV/V0) outside a run's range take its end values: a run
#: ends at its target only to the accuracy of the volume constraint
END_TOL = 1e-6


def interpolate(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``y(x)`` linearly interpolated onto ``grid``; NaN outside ``[min x, max x]``
    (widened by :data:`END_TOL`, where the end values are taken)."""
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return np.full(grid.shape, np.nan)
    order = np.argsort(x[ok], kind="stable")
    xs, ys = x[ok][order], y[ok][order]
    g = np.asarray(grid, dtype=np.float64)
    inside = (g >= xs[0] - END_TOL) & (g <= xs[-1] + END_TOL)
    return np.where(inside, np.interp(np.clip(g, xs[0], xs[-1]), xs, ys), np.nan)


def merge_collapse(spec: SweepSpec, out: str):
    """The merged Dataset of a collapse sweep's point files in ``out`` (not written).

    Parameters
    ----------
    spec : SweepSpec
        A validated sweep whose points are collapse runs.
    out : str
        Its output folder (point files in ``out/points``).

    Returns
    -------
    xarray.Dataset
        The variables of the module docstring on the sweep axes and the grid
        ``dV_over_V0``.
    """
    import xarray as xr

    n = len(spec.points)
    grid = dv_grid(spec)
    status = np.zeros(n, dtype=np.int8)
    floats = {k: np.full(n, np.nan) for k in (*FLOATS, "final_dV_over_V0",
                                               "final_pressure_over_pci")}
    ints = {k: np.full(n, -1, dtype=np.int32) for k in INTS}
    phase = np.full(n, "", dtype=object)
    error = np.full(n, "", dtype=object)
    files = np.full(n, "", dtype=object)
    curves = {k: np.full((n, len(grid)), np.nan) for k in CURVES}
    p_ci, scale = np.empty(n), np.empty(n)
    level = np.empty(n, dtype=np.int32)
    for p in spec.points:
        shell = p.config.shell
        mat = shell.material
        p_ci[p.index] = mat.p_classical(shell.slenderness)
        scale[p.index] = mat.E * shell.thickness**2.5  # E h^5/2 R^1/2 with R = 1
        level[p.index] = p.config.mesh.level
        files[p.index] = os.path.join(POINTS, p.slug + ".nc")
        path = point_path(out, p)
        got = _read_point(path) if os.path.exists(path) else None
        if got is None or got[0].get("sweep_config_hash") != p.config_hash:
            continue
        a, c = got
        if not mark_status(a, p.index, status, error, floats, ints):
            continue
        for k, (attr, _, _) in FLOATS.items():
            floats[k][p.index] = float(a.get(attr, np.nan))
        for k, (attr, _) in INTS.items():
            ints[k][p.index] = int(a.get(attr, -1))
        phase[p.index] = str(a.get("final_phase", ""))
        x = c["dV_over_V0"]
        last = int(np.argmax(x)) if len(x) else None
        if last is not None:
            floats["final_dV_over_V0"][p.index] = x[last]
            floats["final_pressure_over_pci"][p.index] = c["pressure_over_pci"][last]
        for k in CURVES:
            curves[k][p.index] = interpolate(x, c[k], grid)
    dims = [a.name for a in spec.axes]
    shape = spec.shape

    def var(values, long_name, units=None):
        attrs = {"long_name": long_name, **({"units": units} if units else {})}
        return dims, values.reshape(shape), attrs

    data = {k: var(floats[k], long, units) for k, (_, units, long) in FLOATS.items()}
    data["final_dV_over_V0"] = var(floats["final_dV_over_V0"], "dV/V0 of the last state", "1")
    data["final_pressure_over_pci"] = var(floats["final_pressure_over_pci"],
                                          "p / p_ci of the last state", "1")
    data.update({k: var(ints[k], long) for k, (_, long) in INTS.items()})
    data["mesh_level"] = var(level, "icosphere level of the mesh")
    data["p_ci"] = var(p_ci, "classical buckling pressure of the isotropic sphere", "E")
    data["pogorelov_scale"] = var(scale, "Pogorelov's energy scale E h^5/2 R^1/2", "E R3")
    data["phase"] = var(phase.astype(str), "final phase: " + ", ".join(PHASES))
    data["error"] = var(error.astype(str), "error message of a failed run")
    data["point_file"] = var(files.astype(str), "point file, relative to this file's folder")
    data["status"] = status_var(spec, status)
    for k, (_, units, long) in CURVES.items():
        data[k] = ([*dims, "dV_over_V0"], curves[k].reshape(*shape, len(grid)),
                   {"long_name": long, "units": units})
    coords = axis_coords(spec)
    coords["dV_over_V0"] = ("dV_over_V0", grid, {
        "long_name": "removed volume (V0 - V) / V0 (common grid of the curves)",
        "units": "1"})
    attrs = sweep_attrs(spec, status)
    attrs["dV_over_V0_grid_step"] = GRID_STEP  # above dV_over_V0_grid_fine_top
    attrs["dV_over_V0_grid_fine_step"] = FINE_STEP
    attrs["dV_over_V0_grid_fine_top"] = FINE_TOP
    return xr.Dataset(data, coords=coords, attrs=attrs)


def select_points(ds, selections: list[str]):
    """Apply ``DIM=VALUE`` selections (``xarray`` ``.sel`` of sweep axes; a float
    axis matches to a relative 1e-9) and drop the selected dimensions;
    ``DIM=V1,V2,...`` keeps the dimension with those values, in that order.

    Raises
    ------
    InputError
        Malformed text, an unknown axis or a value the axis does not have.
    """
    for text in selections:
        if "=" not in text:
            raise InputError(f"--sel expects DIM=VALUE, got {text!r}")
        dim, raw = (t.strip() for t in text.split("=", 1))
        axes = [d for d in ds.status.dims]
        if dim not in axes:
            raise InputError(f"--sel {dim!r}: not an axis of the sweep (axes: "
                             f"{', '.join(axes) or 'none left'})")
        coord = ds[dim].values
        picks = [_match_value(dim, coord, v.strip()) for v in raw.split(",")]
        ds = ds.isel({dim: picks if "," in raw else picks[0]})
    return ds


def _match_value(dim: str, coord: np.ndarray, raw: str) -> int:
    """Index of the value ``raw`` on the axis ``dim`` (InputError when it has none)."""
    if coord.dtype.kind in "iuf":
        try:
            value = float(raw)
        except ValueError:
            raise InputError(f"--sel {dim}: {raw!r} is not a number") from None
        match = np.flatnonzero(np.isclose(coord.astype(float), value, rtol=1e-9, atol=0))
    elif coord.dtype.kind == "b":
        match = np.flatnonzero(coord == (raw.lower() in ("1", "true", "yes")))
    else:
        match = np.flatnonzero(coord.astype(str) == raw)
    if not len(match):
        raise InputError(f"--sel {dim}={raw}: no such value (have "
                         f"{', '.join(_fmt(c) for c in coord)})")
    return int(match[0])


def format_collapse_sweep(ds) -> str:
    """Human summary of a merged collapse sweep: counts, cost, a table of the points
    that ran (done or failed; ``most`` = the most indentations seen on the way, ``peak
    U/ER³ @ dV/V0`` the first energy peak, in units of E R³, and where it is) and
    the missing points in one list per value of the first axis (a 40-point diagram
    that is mostly to do stays readable)."""
    a = ds.attrs
    dims = list(ds["status"].dims)
    done = ds.status.values == 1
    wall = ds.wall_time_s.values
    lines = [f"collapse sweep {a.get('sweep_name', '?')}: "
             + " x ".join(f"{d} ({ds.sizes[d]})" for d in dims)
             + f" = {a['n_points']} points",
             f"  done {a['n_done']}, failed {a['n_failed']}, missing {a['n_missing']}; "
             f"run time {np.nansum(wall):.0f} s in total"
             + (f", {np.mean(wall[done]):.0f} s per finished run" if done.any() else "")]
    head = " ".join(f"{_label(d):>11}" for d in dims)
    lines.append(f"  {head} {'status':>7} {'phase':>8} {'N':>3} {'most':>4} {'beta':>17} "
                 f"{'peak U/ER³ @ dV/V0':>19} {'1st jump dV/V0':>14} {'p/p_ci':>8} "
                 f"{'stretch':>8} {'level':>5} {'wall s':>7}")
    names = ("status", "phase", "ridge_corners", "max_indentations", "beta", "beta_stderr",
             "energy_peak", "energy_peak_dV_over_V0", "first_jump_dV_over_V0",
             "p_c_over_pci", "stretch_min_final", "mesh_level", "wall_time_s",
             "membrane_convexity_final")
    softened = False
    # a sweep merged before a variable existed shows "-" there
    v = {k: ds[k].values if k in ds else np.full(ds.status.shape, np.nan) for k in names}
    missing: dict[str, list[str]] = {}
    for idx in np.ndindex(*ds.status.shape):
        st = int(v["status"][idx])
        if st == 0:
            rest = ", ".join(f"{_fmt(ds[d].values[i])}"
                             for d, i in zip(dims[1:], idx[1:], strict=True))
            missing.setdefault(f"{_label(dims[0])} {_fmt(ds[dims[0]].values[idx[0]])}",
                               []).append(rest)
            continue
        where = " ".join(f"{_fmt(ds[d].values[i]):>11}" for d, i in zip(dims, idx, strict=True))
        row = f"  {where} {('missing', 'done', 'failed')[st]:>7}"
        if st == 1:
            n = int(v["ridge_corners"][idx])
            beta = (f"{v['beta'][idx]:.3f} ± {v['beta_stderr'][idx]:.3f}"
                    if np.isfinite(v["beta"][idx]) else "-")
            most = v["max_indentations"][idx]
            most = int(most) if np.isfinite(most) and most >= 0 else "-"
            s_min = v["stretch_min_final"][idx]
            soft = softened_state(s_min, v["membrane_convexity_final"][idx])
            softened |= soft
            peak = (f"{v['energy_peak'][idx]:.3e} @ {v['energy_peak_dV_over_V0'][idx]:.4f}"
                    if np.isfinite(v["energy_peak"][idx]) else "-")
            row += (f" {v['phase'][idx]:>8} {n if n >= 0 else '-':>3} {most:>4} {beta:>17} "
                    f"{peak:>19} {_num(v['first_jump_dV_over_V0'][idx], '.5f'):>14} "
                    f"{_num(v['p_c_over_pci'][idx], '.4f'):>8} "
                    f"{('!' if soft else '') + _num(s_min, '.3f'):>8}")
        else:
            row += f" {'-':>8} {'-':>3} {'-':>4} {'-':>17} {'-':>19} {'-':>14} {'-':>8} {'-':>8}"
        row += f" {int(v['mesh_level'][idx]):>5} {_num(v['wall_time_s'][idx], '.0f'):>7}"
        lines.append(row)
    if softened:
        lines.append(f"  ! final state softened: membrane convexity below 0 (smallest principal "
                     f"stretch below {SVK_SOFTENING_STRETCH:.3f} where the convexity was not "
                     "recorded; docs/sweeps.md, \"Principal stretches\")")
    if missing:
        lines.append(f"  missing ({', '.join(_label(d) for d in dims[1:]) or 'point'}):")
        lines += [f"    {k}: {', '.join(r for r in rest if r) or 'all'}"
                  for k, rest in missing.items()]
    failed = np.argwhere(ds.status.values == 2)
    for idx in failed[:10]:
        where = ", ".join(f"{d}={_fmt(ds[d].values[i])}" for d, i in zip(dims, idx, strict=True))
        lines.append(f"  failed: {where}: {ds.error.values[tuple(idx)]}")
    if len(failed) > 10:
        lines.append(f"  ... and {len(failed) - 10} more failed points")
    return "\n".join(lines)


def _label(dim: str) -> str:
    return {"lam": "lambda", "slenderness": "R/h"}.get(dim, dim)


def _num(x, spec: str) -> str:
    return format(float(x), spec) if np.isfinite(x) else "-"


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float | np.floating) else str(v)
