"""Bifurcation diagrams of ``pshell run`` Datasets (matplotlib, no MPI).

The path is drawn solid where it is stable (stability index ``n_negative``
= 0) and dashed where it is not; located events are marked (fold: triangle,
branch point: circle) and labelled with their kind and multiplicity.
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

    from pshell.io import atomic_path

    x = x or default_x(ds)
    check_axes(ds, x, y)
    xv, yv = ds[x].values, ds[y].values
    stable = ds["n_negative"].values == 0
    n_events = ds.sizes.get("event", 0)
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    _draw(ax, ds, xv, yv, stable, labels=True)
    if n_events and len(xv) > 2:
        # the neighbourhood of the events is usually tiny on the scale of the path
        first = max(int(ds.event_step[0]) - 6, 0)
        sl = slice(first, None)
        inset = ax.inset_axes([0.58, 0.1, 0.38, 0.38])
        _draw(inset, ds, xv, yv, stable, labels=False)
        pad_x = 0.05 * (np.ptp(xv[sl]) or abs(xv[first]) or 1.0)
        pad_y = 0.05 * (np.ptp(yv[sl]) or abs(yv[first]) or 1.0)
        inset.set_xlim(xv[sl].min() - pad_x, xv[sl].max() + pad_x)
        inset.set_ylim(yv[sl].min() - pad_y, yv[sl].max() + pad_y)
        inset.tick_params(labelsize=6)
        inset.ticklabel_format(useOffset=False)
        ax.indicate_inset_zoom(inset, edgecolor="0.5")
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
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format=path.rsplit(".", 1)[-1])
    plt.close(fig)


def _draw(ax, ds, xv, yv, stable, labels: bool) -> None:
    """The path (solid where stable, dashed where not) and the events."""
    start = 0
    for i in range(1, len(xv) + 1):
        if i == len(xv) or stable[i] != stable[start]:
            sl = slice(max(start - 1, 0), i)  # joined at the boundary points
            ax.plot(xv[sl], yv[sl], "-" if stable[start] else "--", color="C0", lw=1.4)
            start = i
    for k in range(ds.sizes.get("event", 0)):
        s = int(ds.event_step[k])
        kind = str(ds.event_kind.values[k])
        mult = int(ds.event_multiplicity[k])
        marker, color = ("v", "C3") if kind == "fold" else ("o", "C2")
        ax.plot(xv[s], yv[s], marker, color=color, ms=6, zorder=5)
        if not labels:
            continue
        text = ("fold" if kind == "fold" else "BP") + (f" ×{mult}" if mult > 1 else "")
        if "event_degree" in ds:
            text += f" (ℓ={int(ds.event_degree[k])})"
        ax.annotate(text, (xv[s], yv[s]), textcoords="offset points",
                    xytext=(-70, -14 - 11 * k), fontsize=8, color=color)
