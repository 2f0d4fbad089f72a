"""Bifurcation diagrams of ``pshell run`` Datasets (matplotlib, no MPI).

The path is drawn solid where it is stable (stability index ``n_negative``
= 0) and dashed where it is not; located events are marked (fold: triangle,
branch point: circle) and labelled, next to the marker, with their kind,
multiplicity and critical degree.  An inset magnifies the path :data:`ZOOM`
times around the first event where that shows more than a straight line (its
window is marked on the main axes); there is none where nothing would show.
"""

from __future__ import annotations

import numpy as np

from pshell.errors import InputError

LABELS = {"pressure_over_pci": "p / p_ci", "dV_over_V0": "ΔV / V0",
          "max_deflection_over_h": "largest inward deflection / h",
          "pressure": "p / E", "volume": "V / R³", "w_mean": "mean radial displacement / R",
          "energy_membrane": "membrane energy / (E R³)",
          "energy_bending": "bending energy / (E R³)", "arclength": "pseudo-arc length",
          "n_negative": "stability index"}

#: magnification of the inset around the first event (its window is 1/ZOOM of the path's
#: extent in x and in y)
ZOOM = 8.0
#: the inset is drawn where the path in its window strays from a straight line by more
#: than this fraction of the window
STRAIGHT = 0.02
#: label offsets from the marker, in points, tried in this order (right, left, below,
#: above, then further out) until a label stays inside the axes and clear of the other
#: labels, the markers, the inset and the legend
_OFFSETS = [(7, 2), (-7, 2), (7, -10), (-7, -10), (7, 12), (-7, 12), (7, -22), (-7, -22),
            (7, 24), (-7, 24), (7, -34), (-7, -34), (7, 36), (-7, 36)]


def default_x(ds) -> str:
    """Volume control: the removed volume; pressure control: the largest inward
    deflection (where the fold shows as a turning point)."""
    return "dV_over_V0" if ds.attrs.get("control") == "volume" else "max_deflection_over_h"


def diagram_variables(ds) -> list[str]:
    """Per-step variables that can be put on an axis."""
    return [k for k, v in ds.variables.items() if v.dims == ("step",)]


def check_axes(ds, x: str, y: str) -> None:
    """Raise InputError unless ``x`` and ``y`` are per-step variables of ``ds``."""
    allowed = diagram_variables(ds)
    for name in (x, y):
        if name not in allowed:
            raise InputError(f"{name!r} is not a per-step variable of the run (allowed: "
                             f"{', '.join(sorted(allowed))})")


def plot_diagram(ds, path: str, x: str | None = None, y: str = "pressure_over_pci",
                 title: str | None = None) -> None:
    """Draw the bifurcation diagram of ``ds`` into ``path`` (atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pshell.plots.figure import save_figure

    x = x or default_x(ds)
    check_axes(ds, x, y)
    xv, yv = ds[x].values, ds[y].values
    stable = ds["n_negative"].values == 0
    n_events = ds.sizes.get("event", 0)
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    _draw(ax, ds, xv, yv, stable)
    inset = _zoom_inset(ax, ds, xv, yv, stable) if n_events and len(xv) > 2 else None
    ax.plot([], [], "-", color="C0", label="stable")
    ax.plot([], [], "--", color="C0", label="unstable")
    ax.plot([], [], "v", color="C3", label="fold")
    ax.plot([], [], "o", color="C2", label="branch point")
    ax.set_xlabel(LABELS.get(x, x))
    ax.set_ylabel(LABELS.get(y, y))
    a = ds.attrs
    if title is None and "control" in a:
        title = (f"{a['control']} control, R/h = {a['shell_slenderness']:g}, "
                 f"λ = {a['shell_lam']:g}, σ = {a['imperfection_sigma']:g}, "
                 f"level {a['mesh_level']}")
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    legend = ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    _place_labels(fig, ax, ds, xv, yv, [legend] + ([inset] if inset is not None else []))
    save_figure(fig, plt, path)


def _zoom_target(ds, xv, yv, span_x, span_y) -> int | None:
    """The step of the first event around which a window of 1/ZOOM of the path's
    extent shows more than a straight line (a turn, or branches apart), or None.

    Under volume control the stable and the unstable branch leave a fold of the
    volume tangent to each other (the pressure is the same function of the volume on
    both to second order), so a window there shows one straight line; the inset then
    goes to the next event, or is left out.
    """
    for s in (int(v) for v in ds.event_step.values):
        u = (xv - xv[s]) * ZOOM / span_x
        v = (yv - yv[s]) * ZOOM / span_y
        inside = (np.abs(u) <= 0.5) & (np.abs(v) <= 0.5)
        if inside.sum() < 3:
            continue
        pts = np.column_stack([u[inside], v[inside]])
        pts -= pts.mean(axis=0)
        normal = np.linalg.svd(pts, full_matrices=False)[2][-1]
        if np.abs(pts @ normal).max() > STRAIGHT:
            return s
    return None


def _zoom_inset(ax, ds, xv, yv, stable):
    """An inset magnifying the path :data:`ZOOM` times around the first event where
    that shows something (:func:`_zoom_target`), or None.

    The window is centred on the event, 1/ZOOM of the path's extent wide and
    high, and marked on the main axes; the inset sits in the corner that hides
    the least of the path (:func:`_free_corner`).
    """
    span_x = np.ptp(xv) or 1.0
    span_y = np.ptp(yv) or 1.0
    s = _zoom_target(ds, xv, yv, span_x, span_y)
    if s is None:
        return None
    window = (xv[s] - 0.5 * span_x / ZOOM, xv[s] + 0.5 * span_x / ZOOM,
              yv[s] - 0.5 * span_y / ZOOM, yv[s] + 0.5 * span_y / ZOOM)
    corner = _free_corner(ax, xv, yv, window)
    inset = ax.inset_axes([*corner, 0.38, 0.38])
    _draw(inset, ds, xv, yv, stable)
    inset.set_xlim(*window[:2])
    inset.set_ylim(*window[2:])
    inset.tick_params(labelsize=6)
    inset.ticklabel_format(useOffset=False)
    inset.set_title(f"×{ZOOM:g}", fontsize=7, pad=2)
    ax.indicate_inset_zoom(inset, edgecolor="0.4")
    return inset


def _free_corner(ax, xv, yv, window) -> tuple[float, float]:
    """Lower left corner (axes fraction) of the inset: of the corners other than the
    legend's (lower left), the one covering the fewest points of the path (sampled
    along its segments) and not the zoomed window."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    t = np.linspace(0.0, 1.0, 20)[:, None]
    px = ((xv[:-1] + t * np.diff(xv)).ravel() - x0) / (x1 - x0)
    py = ((yv[:-1] + t * np.diff(yv)).ravel() - y0) / (y1 - y0)
    wx = [(w - x0) / (x1 - x0) for w in window[:2]]
    wy = [(w - y0) / (y1 - y0) for w in window[2:]]
    best = None
    for cx, cy in ((0.58, 0.1), (0.1, 0.56), (0.58, 0.56)):
        lo_x, hi_x, lo_y, hi_y = cx - 0.03, cx + 0.41, cy - 0.03, cy + 0.41
        covered = np.count_nonzero((px > lo_x) & (px < hi_x) & (py > lo_y) & (py < hi_y))
        hides_window = wx[1] > lo_x and wx[0] < hi_x and wy[1] > lo_y and wy[0] < hi_y
        key = (hides_window, covered)
        if best is None or key < best[0]:
            best = (key, (cx, cy))
    return best[1]


def _draw(ax, ds, xv, yv, stable) -> None:
    """The path (solid where stable, dashed where not) and the event markers."""
    start = 0
    for i in range(1, len(xv) + 1):
        if i == len(xv) or stable[i] != stable[start]:
            sl = slice(max(start - 1, 0), i)  # joined at the boundary points
            ax.plot(xv[sl], yv[sl], "-" if stable[start] else "--", color="C0", lw=1.4)
            start = i
    for k in range(ds.sizes.get("event", 0)):
        s = int(ds.event_step[k])
        marker, color = ("v", "C3") if str(ds.event_kind.values[k]) == "fold" else ("o", "C2")
        ax.plot(xv[s], yv[s], marker, color=color, ms=6, zorder=5)


def _event_text(ds, k: int) -> str:
    kind = str(ds.event_kind.values[k])
    mult = int(ds.event_multiplicity[k])
    text = ("fold" if kind == "fold" else "BP") + (f" ×{mult}" if mult > 1 else "")
    if "event_degree" in ds:
        text += f" (ℓ={int(ds.event_degree[k])})"
    return text


def _place_labels(fig, ax, ds, xv, yv, avoid) -> None:
    """Label each event next to its marker (offsets in points, :data:`_OFFSETS`): the
    first offset that keeps the label inside the axes and clear of the earlier labels,
    the other markers, ``avoid`` (legend, inset) and the path; failing that, the one
    that crosses the fewest points of the path."""
    from matplotlib.transforms import Bbox

    renderer = fig.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    t = np.linspace(0.0, 1.0, 20)[:, None]
    path = ax.transData.transform(np.column_stack(
        [(xv[:-1] + t * np.diff(xv)).ravel(), (yv[:-1] + t * np.diff(yv)).ravel()]))
    steps = [int(s) for s in ds.event_step.values]
    markers = []
    for s in steps:
        cx, cy = ax.transData.transform((xv[s], yv[s]))
        markers.append(Bbox.from_extents(cx - 4, cy - 4, cx + 4, cy + 4))
    taken = [a.get_window_extent(renderer) for a in avoid]
    for k, s in enumerate(steps):
        others = taken + [m for j, m in enumerate(markers) if steps[j] != s]
        best = None
        for dx, dy in _OFFSETS:
            ann = ax.annotate(_event_text(ds, k), (xv[s], yv[s]), textcoords="offset points",
                              xytext=(dx, dy), fontsize=8, color=_color(ds, k), zorder=6,
                              ha="left" if dx > 0 else "right", va="center")
            bb = ann.get_window_extent(renderer)
            ann.remove()
            if not (frame.contains(bb.x0, bb.y0) and frame.contains(bb.x1, bb.y1)) or any(
                    bb.overlaps(o) for o in others):
                continue
            crossed = np.count_nonzero((path[:, 0] > bb.x0 - 1) & (path[:, 0] < bb.x1 + 1)
                                       & (path[:, 1] > bb.y0 - 1) & (path[:, 1] < bb.y1 + 1))
            if best is None or crossed < best[0]:
                best = (crossed, (dx, dy), bb)
            if crossed == 0:
                break
        (dx, dy), bb = (_OFFSETS[0], None) if best is None else best[1:]
        ann = ax.annotate(_event_text(ds, k), (xv[s], yv[s]), textcoords="offset points",
                          xytext=(dx, dy), fontsize=8, color=_color(ds, k), zorder=6,
                          ha="left" if dx > 0 else "right", va="center")
        taken.append(bb if bb is not None else ann.get_window_extent(renderer))


def _color(ds, k: int) -> str:
    return "C3" if str(ds.event_kind.values[k]) == "fold" else "C2"
