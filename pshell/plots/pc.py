"""``pshell plot-pc``: the critical pressure of a sweep against lam and R/h.

Left: p_c / p_c,stiff against the degree of orthotropy lam (log axis), one
curve per slenderness R/h, the mean over the seeds with +- one standard
deviation (ddof = 1) as error bars.  Right: p_c (units of E) against R/h on
log-log axes, one curve per lam, with a line of slope -2 (p_c proportional to
(h/R)^2, as every classical estimate) through the geometric mean of the lam
closest to 1.  Only points with ``status == done`` and a finite p_c enter.
"""

from __future__ import annotations

import json

import numpy as np

from pshell.errors import InputError

PLOT_DIMS = ("lam", "slenderness", "seed")


def select(ds, selections: list[str]):
    """Apply ``DIM=VALUE`` selections and check the remaining dimensions."""
    for text in selections:
        if "=" not in text:
            raise InputError(f"--sel expects DIM=VALUE, got {text!r}")
        dim, raw = (t.strip() for t in text.split("=", 1))
        if dim not in ds.status.dims:
            raise InputError(f"--sel {dim!r}: not a sweep axis (axes: "
                             f"{', '.join(ds.status.dims)})")
        coord = ds[dim].values
        value = raw
        if coord.dtype.kind in "iuf":
            try:
                value = float(raw)
            except ValueError:
                raise InputError(f"--sel {dim}: {raw!r} is not a number") from None
        match = [i for i, c in enumerate(coord) if (c == value if coord.dtype.kind != "f"
                                                    else np.isclose(c, value))]
        if not match:
            raise InputError(f"--sel {dim}={raw}: no such value (have "
                             f"{', '.join(str(c) for c in coord)})")
        # an axis the figure draws keeps its dimension, with one value
        ds = ds.isel({dim: match[:1] if dim in PLOT_DIMS else match[0]}, drop=True)
    config = json.loads(ds.attrs.get("config", "{}"))
    for dim, section in (("lam", "shell"), ("slenderness", "shell")):
        if dim not in ds.status.dims:
            value = config.get(section, {}).get(dim)
            if not isinstance(value, int | float):
                raise InputError(f"the sweep has no {dim} axis and no fixed {section}.{dim}")
            ds = ds.expand_dims({dim: [float(value)]})
    if ds.sizes["lam"] < 1:
        raise InputError("the sweep has no lam values")
    extra = [d for d in ds.status.dims if d not in PLOT_DIMS and ds.sizes[d] > 1]
    if extra:
        raise InputError(f"plot-pc draws lam, slenderness and seed; pick one value of "
                         f"{', '.join(extra)} with --sel DIM=VALUE")
    return ds.squeeze([d for d in ds.status.dims if d not in PLOT_DIMS])


def seed_stats(ds, name: str):
    """Mean, standard deviation (NaN for one value) and count over ``seed`` of the
    finished points' ``name``."""
    v = ds[name].where((ds.status == 1) & np.isfinite(ds.p_c))
    if "seed" not in v.dims:
        return v, v * np.nan, np.isfinite(v).astype(int)
    count = np.isfinite(v).sum("seed")
    std = v.std("seed", ddof=1).where(count > 1)
    return v.mean("seed"), std, count


def plot_pc(ds, path: str) -> None:
    """Draw the two panels of the module docstring into ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lam = ds.lam.values.astype(float)
    rh = ds.slenderness.values.astype(float)
    m_s, s_s, n_s = seed_stats(ds, "p_c_over_pc_stiff")
    n_s = n_s.transpose("slenderness", "lam").values if n_s.ndim == 2 else n_s.values
    m_p, s_p, _ = seed_stats(ds, "p_c")
    m_s, s_s = (a.transpose("slenderness", "lam").values for a in (m_s, s_s))
    m_p, s_p = (a.transpose("lam", "slenderness").values for a in (m_p, s_p))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(rh), 1)))
    for k, r in enumerate(rh):
        ok = np.isfinite(m_s[k])
        seeds = int(np.max(n_s[k])) if ok.any() else 0
        ax1.errorbar(lam[ok], m_s[k][ok], yerr=np.nan_to_num(s_s[k][ok]), marker="o",
                     ms=4, capsize=3, color=colors[k],
                     label=f"R/h = {r:g} ({seeds} seed{'s' if seeds != 1 else ''})")
    ax1.set_xscale("log")
    ax1.set_xticks(lam, [f"{v:g}" for v in lam])
    ax1.minorticks_off()
    ax1.set_xlabel(r"degree of orthotropy $\lambda = E_z / E_m$")
    ax1.set_ylabel(r"$p_c / p_{c,\mathrm{stiff}}$")
    ax1.set_title("mean ± std over the seeds")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    colors = plt.cm.plasma(np.linspace(0, 0.85, max(len(lam), 1)))
    for k, lv in enumerate(lam):
        ok = np.isfinite(m_p[k])
        if ok.any():
            ax2.errorbar(rh[ok], m_p[k][ok], yerr=np.nan_to_num(s_p[k][ok]), marker="o",
                         ms=4, capsize=3, color=colors[k], label=rf"$\lambda$ = {lv:g}")
    ref = int(np.argmin(np.abs(np.log(lam))))
    ok = np.isfinite(m_p[ref])
    if ok.any():
        c = np.exp(np.mean(np.log(m_p[ref][ok] * rh[ok] ** 2)))
        x = np.array([rh.min() * 0.9, rh.max() * 1.1])
        ax2.plot(x, c * x**-2.0, "k--", lw=1, label=r"$\propto (R/h)^{-2}$")
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    ax2.set_xticks(rh, [f"{v:g}" for v in rh])
    ax2.minorticks_off()
    ax2.set_xlabel("slenderness R/h")
    ax2.set_ylabel(r"$p_c$ / E")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=7, ncol=2)
    fig.suptitle(ds.attrs.get("title", "pshell sweep"), fontsize=10)
    from pshell.plots.figure import save_figure

    save_figure(fig, plt, path)
