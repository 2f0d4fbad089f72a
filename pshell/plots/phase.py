"""Figures of a sweep of collapse runs: the phase diagram and the gallery of final shapes.

Both are drawn on the plane of the degree of orthotropy ``λ = E_z / E_m``
(logarithmic x axis) and the slenderness ``R/h`` (y axis) from a merged sweep
(``OUT/sweep.nc`` of ``pshell sweep`` with ``load.control = "collapse"``;
:mod:`pshell.sweeps.collapse`):

* :func:`plot_phase`: one marker per point, its shape the final phase (``o``
  single, ``s`` double, ``^`` multiple, ``D`` none; filled, or open when the
  run was *transient*: it had more indentations earlier than at the end),
  ``x`` for failed (red) and missing (grey) points, and beside each finished
  point the number ``N`` of ridge corners of its final state.
* :func:`plot_gallery`: one small 3-D panel per finished point with its final
  shape (read from the point files the sweep names, ``final_points``,
  ``triangles``, ``final_radial_displacement``), coloured by the radial
  displacement over the radius (u/R, comparable across R/h) on one shared
  diverging scale, seen from where its deepest indentation came from (looking
  into it); rows are ``R/h`` (largest on top, as on the phase diagram),
  columns ``λ``.

Other sweep axes must be fixed first (:func:`grid`; ``--sel DIM=VALUE``).
No MPI: rank 0 draws.
"""

from __future__ import annotations

import json
import os

import numpy as np

from pshell.analysis.strain import SVK_SOFTENING_STRETCH, softened
from pshell.errors import InputError

GRID_DIMS = ("slenderness", "lam")
MARKERS = {"single": "o", "double": "s", "multiple": "^", "none": "D"}
COLOURS = {"single": "C0", "double": "C2", "multiple": "C1", "none": "C4"}


def check_collapse_sweep(ds, where: str) -> None:
    """Raise InputError unless ``ds`` is a merged sweep of collapse runs.

    Parameters
    ----------
    ds : xarray.Dataset
        The file's contents.
    where : str
        The file's name, for the message.
    """
    from pshell.sweeps.merge import is_collapse_sweep, is_sweep

    if not is_sweep(ds):
        raise InputError(f"{where!r} is not a merged sweep (OUT/sweep.nc of pshell sweep)")
    if not is_collapse_sweep(ds):
        kind = ds.attrs.get("sweep_kind", "critical_pressure").replace("_", "-")
        raise InputError(f"{where!r} is a sweep of {kind} runs, not of collapse runs "
                         f"(load.control = \"collapse\")")


def model_note(config: dict) -> str:
    """``"caps 10°, J0 = 0.8"`` for the model options a sweep's config sets (the polar
    caps and the area barrier of :mod:`pshell.shell.material` and
    :mod:`pshell.shell.kernels`); empty for the study's model."""
    shell = config.get("shell", {})
    parts = []
    for key, text in (("polar_cap", "caps {:g}°"), ("area_barrier", "J0 = {:g}")):
        value = shell.get(key, 0.0)
        if isinstance(value, int | float) and value > 0:
            parts.append(text.format(value))
    return ", ".join(parts)


def combine_collapse_sweeps(datasets: list, paths: list[str]):
    """One collapse sweep of several, for figures that show more than one model.

    Each point is taken from the first sweep where it is done, else the first where
    it failed (:func:`pshell.sweeps.merge.combine_sweeps`): a later sweep fills the
    cells an earlier one has missing or failed.

    Parameters
    ----------
    datasets : list of xarray.Dataset
        Merged collapse sweeps (checked by :func:`check_collapse_sweep`) over the same
        axes.
    paths : list of str
        Their files: the point files they name are made absolute against each
        file's folder.

    Returns
    -------
    xarray.Dataset
        The combined sweep with ``model_note`` per point: the model options of the
        sweep it came from (:func:`model_note`; "" for the study's model).

    Raises
    ------
    InputError
        Sweeps over different axes.
    """
    import xarray as xr

    from pshell.sweeps.merge import combine_sweeps

    parts = []
    for ds, path in zip(datasets, paths, strict=True):
        folder = os.path.dirname(os.path.realpath(path))     # a link to a sweep.nc works
        files = np.vectorize(lambda f, d=folder: os.path.join(d, f) if f else "",
                             otypes=[object])(ds.point_file.values.astype(str))
        note = model_note(json.loads(ds.attrs.get("config", "{}")))
        parts.append(ds.assign(point_file=(ds.point_file.dims, files.astype(str)),
                               model_note=xr.full_like(ds.point_file, note, dtype=object)
                               .astype(str)))
    try:
        return combine_sweeps(parts)
    except ValueError as exc:
        raise InputError(str(exc).splitlines()[0]) from None


def grid(ds, selections: list[str] = ()):
    """The sweep on the (``slenderness``, ``lam``) grid.

    Parameters
    ----------
    ds : xarray.Dataset
        A merged collapse sweep.
    selections : list of str
        ``DIM=VALUE`` picks of other axes (:func:`pshell.sweeps.collapse.select_points`).

    Returns
    -------
    xarray.Dataset
        With per-point variables on exactly the dims ``(slenderness, lam)``: an
        axis the sweep does not have is added with its fixed value from the
        ``config`` attribute; other axes of one value are dropped.

    Raises
    ------
    InputError
        A bad selection, or another axis with several values left.
    """
    from pshell.sweeps.collapse import select_points

    ds = select_points(ds, list(selections))
    config = json.loads(ds.attrs.get("config", "{}"))
    for dim in GRID_DIMS:
        if dim not in ds.status.dims:
            value = config.get("shell", {}).get(dim)
            if dim in ds.coords and ds[dim].ndim == 0:  # selected by --sel
                value = float(ds[dim].values)
                ds = ds.drop_vars(dim)
            if not isinstance(value, int | float):
                raise InputError(f"the sweep has no {dim} axis and no fixed shell.{dim}")
            ds = ds.expand_dims({dim: [float(value)]})
    extra = [d for d in ds.status.dims if d not in GRID_DIMS]
    many = [d for d in extra if ds.sizes[d] > 1]
    if many:
        raise InputError(f"the figure is drawn over lam and slenderness; pick one value of "
                         f"{', '.join(many)} with --sel DIM=VALUE")
    ds = ds.isel({d: 0 for d in extra}, drop=True)
    return ds.sortby(list(GRID_DIMS)).transpose(*GRID_DIMS, ...)


def _softened(ds) -> np.ndarray:
    """Points whose final state has a softened membrane law (:func:`softened`: the
    convexity where recorded, else the stretch; False where neither is known)."""
    nan = np.full(ds.status.shape, np.nan)
    s = ds.stretch_min_final.values if "stretch_min_final" in ds else nan
    k = ds.membrane_convexity_final.values if "membrane_convexity_final" in ds else nan
    return softened(s, k)


def _notes(ds) -> np.ndarray:
    """The model options of each point (:func:`combine_collapse_sweeps`; "" where none)."""
    if "model_note" not in ds:
        return np.full(ds.status.shape, "", dtype=object)
    return ds.model_note.values.astype(str)


def _setup_axes(ax, lam: np.ndarray, rh: np.ndarray) -> None:
    ax.set_xscale("log")
    ax.set_xticks(lam, [f"{v:g}" for v in lam])
    ax.minorticks_off()
    ax.set_yticks(rh, [f"{v:g}" for v in rh])
    if len(lam) > 1:
        ax.set_xlim(lam.min() / 1.5, lam.max() * 1.5)
    if len(rh) > 1:
        pad = 0.12 * (rh.max() - rh.min())
        ax.set_ylim(rh.min() - pad, rh.max() + pad)
    ax.set_xlabel(r"degree of orthotropy $\lambda = E_z / E_m$")
    ax.set_ylabel("slenderness R/h")
    ax.grid(alpha=0.3)


def _subtitle(ds) -> str:
    config = json.loads(ds.attrs.get("config", "{}"))
    parts = []
    sigma = config.get("imperfection", {}).get("sigma")
    if isinstance(sigma, int | float):
        parts.append(f"σ = {sigma:g}")
    target = config.get("collapse", {}).get("target")
    if isinstance(target, int | float):
        parts.append(f"to ΔV/V0 = {target:g}")
    levels = sorted({int(v) for v in np.ravel(ds.mesh_level.values)})
    parts.append("level " + "/".join(str(v) for v in levels))
    return ", ".join(parts)


def plot_phase(ds, path: str) -> None:
    """Draw the phase diagram of a collapse sweep into ``path`` (atomically).

    Parameters
    ----------
    ds : xarray.Dataset
        A merged collapse sweep on the (``slenderness``, ``lam``) grid
        (:func:`grid`) with ``status``, ``phase``, ``ridge_corners`` and
        ``transient``.
    path : str
        Output image (.png, .pdf or .svg), written under a temporary name and
        renamed.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from pshell.plots.figure import save_figure

    lam = ds.lam.values.astype(float)
    rh = ds.slenderness.values.astype(float)
    status = ds.status.values
    phase = ds.phase.values.astype(str)
    corners = ds.ridge_corners.values
    transient = ds.transient.values
    soft = _softened(ds)
    notes = _notes(ds)
    marked = sorted({n for n, st in zip(notes.ravel(), status.ravel(), strict=True)
                     if n and st == 1})
    fig, ax = plt.subplots(figsize=(max(6.0, 0.8 * len(lam) + 2.5),
                                    max(4.0, 0.7 * len(rh) + 2.0)))
    seen = set()
    for i, j in np.ndindex(status.shape):
        x, y = lam[j], rh[i]
        if status[i, j] != 1:
            failed = status[i, j] == 2
            ax.plot(x, y, "x", ms=9, mew=2, color="C3" if failed else "0.6")
            seen.add("failed" if failed else "missing")
            continue
        name = phase[i, j] if phase[i, j] in MARKERS else "none"
        open_ = bool(transient[i, j] == 1)
        ax.plot(x, y, MARKERS[name], ms=10, mew=1.6, color=COLOURS[name],
                mfc="none" if open_ else COLOURS[name])
        seen.add(name)
        seen.update({"transient"} if open_ else set())
        if soft[i, j]:
            ax.plot(x, y, "o", ms=17, mew=1.2, color="0.35", mfc="none")
            seen.add("softened")
        mark = "*" * (1 + marked.index(notes[i, j])) if notes[i, j] else ""
        if corners[i, j] >= 0 or mark:
            text = f"{int(corners[i, j])}" if corners[i, j] >= 0 else ""
            ax.annotate(text + mark, (x, y), xytext=(8, 4),
                        textcoords="offset points", fontsize=9)
    _setup_axes(ax, lam, rh)
    handles = [Line2D([], [], ls="none", marker=MARKERS[n], ms=8, color=COLOURS[n], label=n)
               for n in MARKERS if n in seen]
    if "transient" in seen:
        handles.append(Line2D([], [], ls="none", marker="o", ms=8, color="k", mfc="none",
                              label="open: transient"))
    if "softened" in seen:
        handles.append(Line2D([], [], ls="none", marker="o", ms=10, mew=1.2, color="0.35",
                              mfc="none", label="ring: membrane law softened\n"
                              f"(convexity < 0; stretch < {SVK_SOFTENING_STRETCH:.2f}\n"
                              "where not recorded)"))
    for n, c in (("failed", "C3"), ("missing", "0.6")):
        if n in seen:
            handles.append(Line2D([], [], ls="none", marker="x", ms=8, mew=2, color=c, label=n))
    for k, note in enumerate(marked):
        handles.append(Line2D([], [], ls="none", label=f"{'*' * (k + 1)}: {note}"))
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0),
              title="phase (label: N)", title_fontsize=8)
    ax.set_title(f"{ds.attrs.get('title', 'pshell sweep')}: final phase\n{_subtitle(ds)}",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, plt, path)


def load_shape(folder: str, point_file: str):
    """The final shape stored in a point file, or None when it has none.

    Returns
    -------
    tuple or None
        ``(points (n, 3), triangles (m, 3), radial displacement / h (n,),
        polar axis (3,), dimple direction (3,) or None)``.
    """
    import xarray as xr

    path = os.path.join(folder, point_file)
    try:
        with xr.open_dataset(path) as p:
            if "final_points" not in p or "triangles" not in p:
                return None
            h = float(p.attrs["thickness"])
            axis = np.asarray(p.attrs.get("shell_polar_axis", (0.0, 0.0, 1.0)), dtype=float)
            d = p.attrs.get("final_dimple_direction")
            d = None if d is None else np.asarray(d, dtype=np.float64).reshape(-1)
            return (p.final_points.values.astype(np.float64), p.triangles.values,
                    p.final_radial_displacement.values.astype(np.float64) / h, axis,
                    d if d is not None and d.shape == (3,) else None)
    except (OSError, KeyError, ValueError):
        return None


def view_of_dimple(q: np.ndarray, colour: np.ndarray,
                   direction: np.ndarray | None = None) -> tuple[float, float]:
    """``(elev, azim)`` of a camera looking at the deepest indentation.

    Parameters
    ----------
    q : ndarray, shape (n, 3)
        The points in the view frame (:func:`pshell.plots.shapes.shape_faces`).
    colour : ndarray, shape (n,)
        The radial displacement (inward < 0).
    direction : ndarray, shape (3,), optional
        Where the indentation came from, in the view frame (the mean reference
        position of its deepest points, ``final_dimple_direction`` of a point
        file): a deep indentation is turned inside the shell, so the camera
        must look into it from where it was.  Without it, the direction of the
        mean of the points below half the smallest value from the centre of
        the bounding box.  A shape without inward displacement is seen from
        ``(20, -60)``.
    """
    d = None
    if direction is not None and np.all(np.isfinite(direction)):
        d = np.asarray(direction, dtype=np.float64)
    elif colour.size and colour.min() < 0:
        centre = 0.5 * (q.min(axis=0) + q.max(axis=0))
        d = q[colour <= 0.5 * colour.min()].mean(axis=0) - centre
    norm = np.linalg.norm(d) if d is not None else 0.0
    if not norm > 0:
        return 20.0, -60.0
    d = d / norm
    return float(np.degrees(np.arcsin(np.clip(d[2], -1, 1)))), float(
        np.degrees(np.arctan2(d[1], d[0])))


def plot_gallery(ds, path: str, folder: str) -> None:
    """Draw the final shapes of a collapse sweep on the (λ, R/h) grid into ``path``.

    Parameters
    ----------
    ds : xarray.Dataset
        A merged collapse sweep on the (``slenderness``, ``lam``) grid
        (:func:`grid`) with ``status``, ``phase``, ``ridge_corners`` and
        ``point_file``.
    path : str
        Output image (.png, .pdf or .svg), written atomically.
    folder : str
        The folder of the merged file: the point files are relative to it.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable

    from pshell.plots.figure import save_figure
    from pshell.plots.shapes import CMAP, draw_shape, shape_faces, symmetric_norm, view_frame

    lam = ds.lam.values.astype(float)
    rh = ds.slenderness.values.astype(float)
    status = ds.status.values
    soft = _softened(ds)
    notes = _notes(ds)
    shapes = {}
    for i, j in np.ndindex(status.shape):
        if status[i, j] == 1:
            got = load_shape(folder, str(ds.point_file.values[i, j]))
            if got is not None:
                pts, tris, c, axis, d = got
                # u/R (not u/h): one colour scale that compares the shells of every R/h
                c = c / rh[i]
                d = None if d is None else view_frame(axis) @ d
                shapes[i, j] = (*shape_faces(pts, tris, c, axis), c, d)
    values = [s[2] for s in shapes.values()]
    norm = symmetric_norm(np.concatenate(values) if values else np.zeros(1))
    nr, nc = len(rh), len(lam)
    size, lm, rm, tm, bm = 1.7, 0.6, 1.3, 1.0, 0.15   # panel and margins, inches
    W, H = max(lm + nc * size + rm, 5.5), bm + nr * size + tm
    fig = plt.figure(figsize=(W, H))
    left, bottom, top = lm / W, bm / H, 1 - tm / H
    w, h = size / W, size / H
    right = left + nc * w
    for i, j in np.ndindex(status.shape):
        rect = [left + j * w, bottom + i * h, w, h]  # R/h ascending upwards
        if (i, j) in shapes:
            q, faces, face_val, c, d = shapes[i, j]
            ax = fig.add_axes(rect, projection="3d")
            elev, azim = view_of_dimple(q, c, d)
            n = int(ds.ridge_corners.values[i, j])
            draw_shape(ax, q, faces, face_val, norm, elev=elev, azim=azim, linewidth=0.05,
                       zoom=1.35)
            label = f"{ds.phase.values[i, j]}, N = {n}"
            if notes[i, j]:
                label += f"\n{notes[i, j]}"
            if soft[i, j]:
                label += f"\nstretch {float(ds.stretch_min_final.values[i, j]):.2f}, softened"
            ax.text2D(0.5, 0.0, label, fontsize=7, ha="center", va="bottom",
                      transform=ax.transAxes)
        else:
            ax = fig.add_axes(rect)
            ax.set_axis_off()
            what = {0: "missing", 1: "no shape", 2: "failed"}[int(status[i, j])]
            ax.text(0.5, 0.5, what, ha="center", va="center", fontsize=8, color="0.5",
                    transform=ax.transAxes)
        if j == 0:
            fig.text(left - 0.01, rect[1] + h / 2, f"R/h = {rh[i]:g}", ha="right",
                     va="center", fontsize=9, rotation=90)
        if i == nr - 1:
            fig.text(rect[0] + w / 2, top + 0.01, f"λ = {lam[j]:g}", ha="center",
                     va="bottom", fontsize=9)
    cax = fig.add_axes([right + 0.25 / W, bottom + 0.15 * (top - bottom), 0.15 / W,
                        0.7 * (top - bottom)])
    fig.colorbar(ScalarMappable(norm=norm, cmap=plt.get_cmap(CMAP)), cax=cax,
                 label="radial displacement / R")
    fig.suptitle(f"{ds.attrs.get('title', 'pshell sweep')}: final shapes\n{_subtitle(ds)}",
                 fontsize=10)
    save_figure(fig, plt, path)
