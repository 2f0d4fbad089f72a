"""The collapse of a shell under volume control (matplotlib, no MPI).

Left: the pressure ``p / p_ci`` against the removed volume ``ΔV / V0``, with
the jumps of the path (snap-throughs) marked by vertical dotted lines.
Right: the energy ``U = U_membrane + U_bending + U_contact`` against
``ΔV / V0`` on log–log axes (only points with ``ΔV / V0 > 1e-6``, which leaves
out the unloaded state, and ``U > 0``),
with its three parts as thin lines (contact only where it is positive) and,
when the run carries one, the power-law fit ``U ≈ a (ΔV / V0)^β`` over its
window, labelled with ``β`` and its standard error.
"""

from __future__ import annotations

import math

import numpy as np

from pshell.errors import InputError
from pshell.plots.diagram import LABELS
from pshell.plots.figure import save_figure

REQUIRED = ("dV_over_V0", "pressure_over_pci", "energy_membrane", "energy_bending",
            "energy_contact")
PARTS = (("energy_membrane", "membrane", "C1"), ("energy_bending", "bending", "C2"),
         ("energy_contact", "contact", "C4"))


def check_collapse(ds) -> None:
    """Raise InputError unless ``ds`` has the per-step variables of a collapse run."""
    missing = [k for k in REQUIRED if k not in ds.variables or ds[k].dims != ("step",)]
    if missing:
        where = ds.encoding.get("source") or "the dataset"
        raise InputError(f"{where} is not a collapse run (no {'/'.join(missing)} per step)")


def _finite_attr(attrs, name: str) -> float | None:
    """``attrs[name]`` as a float when present and finite, else None."""
    try:
        val = float(attrs[name])
    except (KeyError, TypeError, ValueError):
        return None
    return val if math.isfinite(val) else None


def energy_fit(attrs) -> tuple[float, float | None, float, float, float] | None:
    """``(beta, stderr, prefactor, x_min, x_max)`` of the run's fit, or None.

    None unless ``energy_beta``, ``energy_fit_prefactor``, ``energy_fit_min``
    and ``energy_fit_max`` are present and finite with
    ``0 < x_min < x_max`` and a positive prefactor; the standard error
    (``energy_beta_stderr``) is None when absent or not finite.
    """
    beta = _finite_attr(attrs, "energy_beta")
    a = _finite_attr(attrs, "energy_fit_prefactor")
    lo = _finite_attr(attrs, "energy_fit_min")
    hi = _finite_attr(attrs, "energy_fit_max")
    if beta is None or a is None or lo is None or hi is None:
        return None
    if not (0 < lo < hi and a > 0):
        return None
    return beta, _finite_attr(attrs, "energy_beta_stderr"), a, lo, hi


def _title(attrs) -> str:
    """A default title from the run's shell parameters (those present)."""
    parts = ["collapse"]
    for key, fmt in (("shell_slenderness", "R/h = {:g}"), ("shell_lam", "λ = {:g}"),
                     ("imperfection_sigma", "σ = {:g}"), ("mesh_level", "level {}")):
        if key in attrs:
            parts.append(fmt.format(attrs[key]))
    return ", ".join(parts)


def _run_curves(ds) -> list[tuple]:
    """``[(x, U, scale, label)]`` of one collapse run."""
    check_collapse(ds)
    if _finite_attr(ds.attrs, "pogorelov_scale") is None:
        where = ds.encoding.get("source") or "a dataset"
        raise InputError(f"{where} has no pogorelov_scale attribute (not a collapse run "
                         f"of pshell run)")
    x = np.asarray(ds["dV_over_V0"].values, dtype=np.float64)
    U = sum(np.asarray(ds[k].values, dtype=np.float64) for k, _, _ in PARTS)
    label = _title(ds.attrs).replace("collapse, ", "")
    fit = energy_fit(ds.attrs)
    if fit is not None:
        label += f", β = {fit[0]:.3f}" + (f" ± {fit[1]:.1g}" if fit[1] is not None else "")
    return [(x, U, float(ds.attrs["pogorelov_scale"]), label)]


_AXIS_NAMES = {"lam": "λ", "slenderness": "R/h"}


def _value(v) -> str:
    return f"{v:g}" if isinstance(v, float | int | np.number) and not isinstance(v, bool) \
        else str(v)


def _sweep_curves(ds) -> list[tuple]:
    """``[(x, U, scale, label)]`` of every finished point of a merged collapse sweep
    (``energy_total`` on its grid ``dV_over_V0``); the label names the point by the
    axes left and gives its fitted ``β``."""
    from pshell.plots.phase import check_collapse_sweep

    check_collapse_sweep(ds, ds.encoding.get("source") or "the dataset")
    x = np.asarray(ds["dV_over_V0"].values, dtype=np.float64)
    dims = list(ds["status"].dims)
    U = ds["energy_total"].transpose(*dims, "dV_over_V0").values
    curves = []
    for idx in np.ndindex(*ds["status"].shape):
        if ds["status"].values[idx] != 1:
            continue
        where = ", ".join(f"{_AXIS_NAMES.get(d, d)} = {_value(ds[d].values[i])}"
                          for d, i in zip(dims, idx, strict=True))
        beta, se = float(ds["beta"].values[idx]), float(ds["beta_stderr"].values[idx])
        label = (where or "the point") + (f", β = {beta:.3f}" if np.isfinite(beta) else "")
        if np.isfinite(beta) and np.isfinite(se):
            label += f" ± {se:.3f}"
        curves.append((x, U[idx], float(ds["pogorelov_scale"].values[idx]), label))
    if not curves:
        raise InputError("the sweep (after --sel) has no finished point to draw")
    return curves


def plot_energy_scaling(datasets, path: str) -> None:
    """Draw ``U / (E h^{5/2} R^{1/2})`` against ``ΔV/V0`` of several collapse runs
    on log–log axes, with Pogorelov's slope 3/4 for reference.

    Parameters
    ----------
    datasets : sequence of xarray.Dataset
        Collapse runs carrying the attribute ``pogorelov_scale``
        (``E h^{5/2} R^{1/2}``, units of ``E R³``); the legend gives each run's
        ``R/h``, mesh level and fitted ``β`` (when present).  A merged sweep of
        collapse runs (``OUT/sweep.nc``, :mod:`pshell.sweeps.collapse`, after
        any selection) gives one curve per finished point: its
        ``energy_total`` on the grid ``dV_over_V0`` over its
        ``pogorelov_scale``, labelled with the point's remaining axis values
        and ``β ± beta_stderr``.
    path : str
        Output image (written atomically; format from the suffix).

    Raises
    ------
    InputError
        A dataset is not a collapse run (or a collapse sweep), has no
        ``pogorelov_scale``, or a sweep has no finished point.
    """
    from pshell.sweeps.merge import is_sweep

    curves, title = [], ""
    for ds in datasets:
        curves += _sweep_curves(ds) if is_sweep(ds) else _run_curves(ds)
        if is_sweep(ds):  # name the sweep and the values picked by a selection
            fixed = [f"{_AXIS_NAMES.get(str(c), c)} = {_value(ds[c].values[()])}"
                     for c in ds.coords if ds[c].ndim == 0]
            title = ", ".join([ds.attrs.get("title", "pshell sweep"), *fixed])

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    anchors = []    # median of U / scale / x^(3/4) over x > 0.1 per run: places the slope
    many = len(curves) > 10
    colours = plt.cm.viridis(np.linspace(0, 0.95, len(curves))) if many else None
    for n, (x, U, scale, label) in enumerate(curves):
        ok = np.isfinite(x) & np.isfinite(U) & (x > 1e-6) & (U > 0)
        ax.plot(x[ok], U[ok] / scale, "-", color=colours[n] if many else f"C{n}", lw=1.3,
                label=label)
        deep = ok & (x > 0.1)
        if np.any(deep):
            anchors.append(float(np.median(U[deep] / scale / x[deep] ** 0.75)))
    if anchors:
        xs = np.geomspace(0.05, 0.9, 20)
        ax.plot(xs, 0.5 * min(anchors) * xs**0.75, "k--", lw=1.0, label="slope 3/4 (Pogorelov)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(LABELS["dV_over_V0"])
    ax.set_ylabel(r"$U / (E\, h^{5/2} R^{1/2})$")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7 if len(curves) <= 10 else 5, loc="lower right",
              ncol=1 if len(curves) <= 12 else 2)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, plt, path)


def plot_collapse(ds, path: str, title: str | None = None, branches=(),
                  dV_max: float | None = None) -> None:
    """Draw the pressure and energy of a collapse run into ``path`` (atomically).

    ``dV_max`` limits the pressure panel to ``ΔV/V0 <= dV_max`` (e.g. the first
    jump); ``branches`` are equilibrium branches of the same shell traced by arc length
    under volume control (Datasets of ``pshell run`` with ``dV_over_V0``,
    ``pressure_over_pci`` and ``n_negative`` per step), drawn under the physical
    path on the pressure panel: stable parts solid, unstable parts dashed.

    Parameters
    ----------
    ds : xarray.Dataset
        A collapse run: dimension ``step`` with ``dV_over_V0`` (removed volume
        over the initial volume, dimensionless), ``pressure_over_pci``
        (pressure over the classical critical pressure) and the energies
        ``energy_membrane``, ``energy_bending``, ``energy_contact`` (units of
        ``E R³``); optionally dimension ``jump`` with ``jump_dV_over_V0`` and
        the attributes ``energy_beta``, ``energy_beta_stderr``,
        ``energy_fit_prefactor``, ``energy_fit_min``, ``energy_fit_max`` of a
        fit ``U ≈ prefactor (ΔV / V0)^β`` over ``[fit_min, fit_max]``.
    path : str
        Output image, written under a temporary name and renamed; the format
        is taken from the suffix (PNG when there is none).
    title : str, optional
        Figure title; by default built from the shell parameters.

    Raises
    ------
    InputError
        ``ds`` lacks the per-step variables of a collapse run, or the suffix
        of ``path`` is not an image format matplotlib writes.
    """
    check_collapse(ds)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.asarray(ds["dV_over_V0"].values, dtype=np.float64)
    p = np.asarray(ds["pressure_over_pci"].values, dtype=np.float64)
    parts = {k: np.asarray(ds[k].values, dtype=np.float64) for k, _, _ in PARTS}
    U = sum(parts.values())
    jumps = np.array([], dtype=np.float64)
    if "jump_dV_over_V0" in ds.variables and ds["jump_dV_over_V0"].dims == ("jump",):
        jumps = np.asarray(ds["jump_dV_over_V0"].values, dtype=np.float64)
        jumps = jumps[np.isfinite(jumps)]

    fig, (axp, axe) = plt.subplots(1, 2, figsize=(11.0, 4.6))

    for n, br in enumerate(branches):
        bx = np.asarray(br["dV_over_V0"].values, dtype=np.float64)
        bp = np.asarray(br["pressure_over_pci"].values, dtype=np.float64)
        unstable = np.asarray(br["n_negative"].values) > 0
        label = "equilibrium branch (arc length)" if n == 0 else None
        axp.plot(bx, np.where(unstable, np.nan, bp), "-", color="0.55", lw=1.0, label=label)
        axp.plot(bx, np.where(unstable, bp, np.nan), "--", color="0.55", lw=1.0,
                 label="unstable part" if n == 0 else None)
    axp.plot(x, p, "-o", color="C0", lw=1.2, ms=2.5, label="physical path" if branches else None)
    for k, xj in enumerate(jumps):
        axp.axvline(xj, ls=":", color="C3", lw=1.0, label="jump" if k == 0 else None)
    axp.set_xlabel(LABELS["dV_over_V0"])
    axp.set_ylabel(LABELS["pressure_over_pci"])
    axp.grid(alpha=0.3)
    if jumps.size or branches:
        axp.legend(fontsize=8, loc="best")
    if dV_max is not None:
        axp.set_xlim(0.0, dV_max)

    ok = np.isfinite(x) & np.isfinite(U) & (x > 1e-6) & (U > 0)
    if np.any(ok):
        axe.plot(x[ok], U[ok], "-o", color="C0", lw=1.4, ms=2.5, label="total")
        for key, name, colour in PARTS:
            part = parts[key]
            pos = ok & np.isfinite(part) & (part > 0)
            if np.any(pos):
                axe.plot(x, np.where(pos, part, np.nan), "-", color=colour, lw=0.8,
                         label=name)
        for xj in jumps[jumps > 0]:
            axe.axvline(xj, ls=":", color="C3", lw=0.8)
        fit = energy_fit(ds.attrs)
        if fit is not None:
            beta, se, a, lo, hi = fit
            xf = np.geomspace(lo, hi, 50)
            text = f"β = {beta:.2f}" + (f" ± {se:.2f}" if se is not None else "")
            axe.plot(xf, a * xf**beta, "--", color="k", lw=1.2, label=text)
        axe.set_xscale("log")
        axe.set_yscale("log")
        axe.legend(fontsize=8, loc="lower right")
    else:
        axe.text(0.5, 0.5, "no points with ΔV/V0 > 0 and U > 0", ha="center", va="center",
                 transform=axe.transAxes, fontsize=9)
    axe.set_xlabel(LABELS["dV_over_V0"])
    axe.set_ylabel("energy / (E R³)")
    axe.grid(alpha=0.3, which="both")

    title = _title(ds.attrs) if title is None else title
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, plt, path)
