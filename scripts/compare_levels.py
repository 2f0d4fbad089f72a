"""Compare collapse runs (finished Datasets or checkpoint summaries) at given volumes.

    python scripts/compare_levels.py LABEL=RUN.nc [LABEL=RUN.nc ...] --at 0.1 0.2 0.3 \
        [--jumps 3] [--interpolate] [--fit 0.1 0.6] [--out table.json] [--plot fig.png]

For each run and each reduced volume ``x`` (ΔV/V₀) it prints the last stable state
recorded at or below ``x`` (states are not interpolated: a jump may lie between two
records): its ΔV/V₀, p/p_ci, total energy U/(E R³) and smallest principal stretch, and
the smallest stretch of all states up to ``x``; then the first ``--jumps`` jumps
(ΔV/V₀, p/p_ci before and after).  ``--interpolate``: p and U at ``x`` itself, linear
between the two records around it when the later one is no jump's landing (else the
record below, as without it), and each run's relative difference to the first one where
both are at ``x`` itself.
``--fit LO HI``: each run's ``U ∝ (ΔV/V₀)^β`` over that window
(:func:`pshell.analysis.energy.fit_power_law`, the fit of a finished run over its own
window; a run that has not reached ``HI`` is fitted up to its last state, and says so).
``--out`` writes the same numbers as JSON, with the provenance attributes of each file;
``--plot`` draws p/p_ci and U/(E R³) against ΔV/V₀ for the runs (U log–log, the jumps
marked), the figure of a level study.
"""

from __future__ import annotations

import argparse
import json
import math
import os

import numpy as np
import xarray as xr

PROVENANCE = ("git_commit", "command_line", "checkpoint_date_utc", "date_utc", "machine",
              "mpi_ranks", "source", "partial")


def state_at(ds: xr.Dataset, x: float, interpolate: bool = False) -> dict | None:
    """The last record at or below ``x`` and the running smallest stretch; with
    ``interpolate`` p and U linear to ``x`` between it and the next record, unless
    that one landed from a jump (``interpolated`` says which)."""
    dv = ds["dV_over_V0"].values
    idx = np.nonzero(dv <= x + 1e-12)[0]
    if idx.size == 0 or dv.max() < x - 1e-12:
        return None
    i = int(idx[-1])
    smin = ds["stretch_min"].values if "stretch_min" in ds else np.full(dv.shape, np.nan)
    p, u = ds["pressure_over_pci"].values, ds["energy_total"].values
    out = {"dV_over_V0": float(dv[i]), "pressure_over_pci": float(p[i]),
           "energy_total": float(u[i]), "stretch_min": float(smin[i]),
           "stretch_min_so_far": (float(np.nanmin(smin[: i + 1]))
                                  if np.isfinite(smin[: i + 1]).any() else float("nan")),
           "interpolated": False}
    if abs(dv[i] - x) <= 1e-12:
        out["interpolated"] = None      # a record at x itself
    jumped = ds["jumped"].values if "jumped" in ds else np.zeros(dv.shape, dtype=bool)
    if (interpolate and i + 1 < dv.size and dv[i] < x - 1e-12
            and not bool(jumped[i + 1])):
        t = (x - dv[i]) / (dv[i + 1] - dv[i])
        out.update(dV_over_V0=x, pressure_over_pci=float((1 - t) * p[i] + t * p[i + 1]),
                   energy_total=float((1 - t) * u[i] + t * u[i + 1]), interpolated=True,
                   record_spacing=float(dv[i + 1] - dv[i]))
    return out


def jumps(ds: xr.Dataset, n: int) -> list[dict]:
    if "jump_dV_over_V0" not in ds:
        return []
    return [{"dV_over_V0": float(ds["jump_dV_over_V0"][k]),
             "p_before_over_pci": float(ds["jump_pressure_before_over_pci"][k]),
             "p_after_over_pci": float(ds["jump_pressure_after_over_pci"][k])}
            for k in range(min(n, ds.sizes.get("jump", 0)))]


def _rel(a: float, b: float) -> float:
    """``a / b - 1`` (NaN for ``b = 0``)."""
    return a / b - 1.0 if b != 0.0 else math.nan


def plot(curves: dict, path: str) -> None:
    """p/p_ci (the jumps as vertical segments at their volume) and U/(E R^3) (log-log)
    against dV/V0, one colour per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pshell.plots.figure import save_figure

    fig, (ax_p, ax_u) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for k, (label, ds) in enumerate(curves.items()):
        x, p, u = (ds[v].values.astype(float) for v in ("dV_over_V0", "pressure_over_pci",
                                                          "energy_total"))
        if "jumped" in ds:
            # a break before each jump's landing: the dotted segment is the only link
            cut = np.nonzero(ds["jumped"].values)[0]
            x, p, u = (np.insert(v, cut, np.nan) for v in (x, p, u))
        c = f"C{k}"
        ax_p.plot(x, p, color=c, lw=1.0, label=f"{label} (to {np.nanmax(x):.3f})")
        pos = ~(x <= 0)                 # keeps the NaN breaks
        ax_u.loglog(x[pos], u[pos], color=c, lw=1.0, label=label)
        if "jump_dV_over_V0" in ds:
            ax_p.vlines(ds.jump_dV_over_V0.values, ds.jump_pressure_after_over_pci.values,
                        ds.jump_pressure_before_over_pci.values, color=c, lw=0.6, ls=":")
    ax_p.set(xlabel="ΔV/V₀", ylabel="p / p_ci", yscale="log")
    ax_u.set(xlabel="ΔV/V₀", ylabel="U / (E R³)")
    for ax in (ax_p, ax_u):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    save_figure(fig, plt, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=PATH")
    ap.add_argument("--at", type=float, nargs="+", required=True)
    ap.add_argument("--jumps", type=int, default=3)
    ap.add_argument("--interpolate", action="store_true",
                    help="p and U at each --at value (linear between records)")
    ap.add_argument("--fit", type=float, nargs=2, metavar=("LO", "HI"),
                    help="beta of U ~ (dV/V0)^beta over this window, per run")
    ap.add_argument("--out")
    ap.add_argument("--plot", metavar="FIG", help="p and U against dV/V0, one line per run")
    args = ap.parse_args()
    table = {}
    curves = {}
    for item in args.runs:
        label, _, path = item.partition("=")
        with xr.open_dataset(path) as ds:
            ds.load()
        curves[label] = ds
        table[label] = {"file": os.path.relpath(path),
                        "provenance": {k: ds.attrs[k] for k in PROVENANCE if k in ds.attrs},
                        "last_dV_over_V0": float(ds["dV_over_V0"].max()),
                        "at": {f"{x:g}": state_at(ds, x, args.interpolate) for x in args.at},
                        "jumps": jumps(ds, args.jumps)}
        if args.fit:
            from pshell.analysis.energy import fit_power_law

            try:
                fit = fit_power_law(ds["dV_over_V0"].values, ds["energy_total"].values,
                                    window=tuple(args.fit))
            except ValueError as exc:       # too few states in the window
                table[label]["fit"] = {"window": list(args.fit), "error": str(exc)}
            else:
                table[label]["fit"] = {"window": list(args.fit), "beta": fit.beta,
                                       "beta_stderr": fit.beta_stderr, "x_max": fit.x_max,
                                       "n_points": int(fit.n_points)}
    ref = next(iter(table.values()))
    for label, t in table.items():
        print(f"{label}: {t['file']} (to dV/V0 = {t['last_dV_over_V0']:.4f})")
        for x, s in t["at"].items():
            if s is None:
                print(f"  {x:>5}: not reached")
                continue
            how = "state at" if s["interpolated"] is False else "at"
            line = f"  {x:>5}: {how} {s['dV_over_V0']:.4f}  p/p_ci {s['pressure_over_pci']:.5f}"
            line += f"  U {s['energy_total']:.5e}"
            if math.isfinite(s["stretch_min_so_far"]):
                line += (f"  stretch {s['stretch_min']:.4f}"
                         f"  (smallest so far {s['stretch_min_so_far']:.4f})")
            r = ref["at"][x]
            if args.interpolate and t is not ref and r is not None:
                # only states at x itself compare: a state below x may lie across a jump
                if s["interpolated"] is False or r["interpolated"] is False:
                    line += "  (no difference: a state below x, a jump beside it)"
                else:
                    s["p_rel_to_first"] = _rel(s["pressure_over_pci"], r["pressure_over_pci"])
                    s["U_rel_to_first"] = _rel(s["energy_total"], r["energy_total"])
                    line += (f"  p {100 * s['p_rel_to_first']:+.2f} %, U "
                             f"{100 * s['U_rel_to_first']:+.2f} % against the first")
            print(line)
        if "fit" in t:
            f = t["fit"]
            short = ("" if t["last_dV_over_V0"] >= f["window"][1]
                     else f" (only to {t['last_dV_over_V0']:.4f})")
            head = f"  beta over [{f['window'][0]:g}, {f['window'][1]:g}]{short}: "
            print(head + (f"{f['beta']:.4f} +- {f['beta_stderr']:.2g} ({f['n_points']} states)"
                          if "beta" in f else f"no fit ({f['error']})"))
        for k, j in enumerate(t["jumps"], 1):
            print(f"  jump {k}: dV/V0 {j['dV_over_V0']:.5f}  p/p_ci {j['p_before_over_pci']:.4f}"
                  f" -> {j['p_after_over_pci']:.4f}")
    if args.plot:
        plot(curves, args.plot)
    if args.out:
        tmp = args.out + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(table, fh, indent=1, default=str)
        os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
