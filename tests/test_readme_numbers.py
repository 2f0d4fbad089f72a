"""The numbers of the README and docs/*.md against the result files they quote.

Two kinds of check:

* a fenced block right after ``<!-- check: pshell ARGS -->`` must be what
  ``pshell ARGS`` prints now (for tables printed from committed files, e.g.
  ``pshell info`` of a sweep);
* :data:`CLAIMS`: numbers quoted in the prose, each with the file it comes from and how
  it is formatted there; the formatted value must occur in the README (so a re-run that
  changes a result, or an edit of the README, that leaves them apart fails).

"The README" is README.md followed by every docs/*.md: the numbers may sit on either.
"""

import glob
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, "README.md")
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def _readme() -> str:
    """README.md and docs/*.md (sorted), concatenated."""
    texts = []
    for path in [README, *sorted(glob.glob(os.path.join(ROOT, "docs", "*.md")))]:
        with open(path, encoding="utf-8") as fh:
            texts.append(fh.read())
    return "\n\n".join(texts)


def _blocks():
    text = _readme()
    pat = re.compile(r"<!-- check: pshell (?P<args>[^>]*?) -->\n```[a-z]*\n(?P<body>.*?)```",
                     re.S)
    return [(m["args"].split(), m["body"]) for m in pat.finditer(text)]


def test_the_readme_has_checked_blocks():
    assert len(_blocks()) >= 2


@pytest.mark.parametrize("args,body", _blocks(), ids=lambda x: " ".join(x)
                         if isinstance(x, list) else "")
def test_checked_block_is_what_the_command_prints(args, body):
    out = subprocess.run([sys.executable, "-m", "pshell", *args], capture_output=True,
                         text=True, cwd=ROOT, env=ENV, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == body.strip()


def _open(path):
    return xr.open_dataset(os.path.join(ROOT, path))


def _at(ds, var, x):
    dv = ds.dV_over_V0.values
    return float(ds[var].values[np.argmin(np.abs(dv - x))])


def _wall(ds):
    from pshell.io import total_wall_time

    return total_wall_time(ds.wall_s.values)


def _cost(ds, digits):
    """``N factorisations (n per step), W s`` of a collapse run, as the docs quote it."""
    facts = ds.attrs["stats_factorizations"]
    return (f"{facts:,} factorisations ({facts / ds.attrs['n_steps']:.{digits}f} per step), "
            f"{_wall(ds):,.0f} s")


P4 = "docs/sweeps/phase/points/lam4_slenderness90.nc"
P025 = "docs/sweeps/phase/points/lam0.25_slenderness90.nc"
RH30 = "docs/collapse/rh30_level4.nc"
P110 = "docs/sweeps/phase/points/lam1_slenderness110.nc"
RH50L5 = "docs/collapse/rh50_level5_partial.nc"
RH50 = "docs/collapse/rh50_level4.nc"
L01 = "docs/collapse/rh30_lam0.1_level5_partial.nc"
RH50L6 = "docs/collapse/first_jump/rh50_level6.nc"

#: (file, function of the open dataset giving the text the README quotes)
CLAIMS = [
    (P4, lambda d: f"{d.attrs['n_steps']:,} steps, {d.attrs['n_jumps']} jumps"),
    (P4, lambda d: _cost(d, 2)),
    (P4, lambda d: f"first jump at ΔV/V₀ = {float(d.jump_dV_over_V0[0]):.4f} from "
                   f"{float(d.jump_pressure_before_over_pci[0]):.3f} p_ci"),
    (P4, lambda d: f"to {float(d.jump_pressure_after_over_pci[0]):.3f} p_ci"),
    (P4, lambda d: "p/p_ci = " + ", ".join(f"{_at(d, 'pressure_over_pci', x):.3f}"
                                           for x in (0.1, 0.3, 0.6, 0.9))),
    (P4, lambda d: f"contact from {d.attrs['contact_onset_dV_over_V0']:.3f}"),
    (P4, lambda d: f"gap {np.nanmin(d.min_gap_brute_over_h.values):.2f} h"),
    (P4, lambda d: f"β = {d.attrs['energy_beta']:.3f} ± {d.attrs['energy_beta_stderr']:.3f}"),
    (P025, lambda d: f"{d.attrs['n_steps']:,} steps, {d.attrs['n_jumps']} jumps, "
                     + _cost(d, 2)),
    (P025, lambda d: f"jump at {float(d.jump_dV_over_V0[0]):.4f} from "
                     f"{float(d.jump_pressure_before_over_pci[0]):.3f} p_ci to "
                     f"{float(d.jump_pressure_after_over_pci[0]):.3f} p_ci"),
    (P025, lambda d: "p/p_ci = " + ", ".join(f"{_at(d, 'pressure_over_pci', x):.3f}"
                                             for x in (0.1, 0.3, 0.6))),
    (P025, lambda d: f"contact from {d.attrs['contact_onset_dV_over_V0']:.3f}"),
    (P025, lambda d: f"smallest gap {np.nanmin(d.min_gap_brute_over_h.values):.2f} h"),
    (P025, lambda d: f"β = {d.attrs['energy_beta']:.3f} ± {d.attrs['energy_beta_stderr']:.4f}"),
    (RH30, lambda d: f"{d.attrs['n_steps']} volume steps"),
    (RH30, lambda d: f"{d.attrs['n_jumps']} jumps, {d.attrs['stats_factorizations']:,} "
                     f"factorisations"),
    (RH30, lambda d: f"from p = {float(d.jump_pressure_before_over_pci[0]):.5f} p_ci to "
                     f"{float(d.jump_pressure_after_over_pci[0]):.5f} p_ci"),
    (RH30, lambda d: f"β = {d.attrs['energy_beta']:.3f} ± {d.attrs['energy_beta_stderr']:.4f}"),
    (RH30, lambda d: f"smallest brute-force gap {np.nanmin(d.min_gap_brute_over_h.values):.2f} h"),
    (P110, lambda d: f"{d.attrs['n_steps']:,} steps, {d.attrs['n_jumps']} jumps, "
                     + _cost(d, 1)),
    (P110, lambda d: f"first jump at ΔV/V₀ = {float(d.jump_dV_over_V0[0]):.4f} from "
                     f"{float(d.jump_pressure_before_over_pci[0]):.5f} p_ci\n  to "
                     f"{float(d.jump_pressure_after_over_pci[0]):.5f} p_ci"),
    (P110, lambda d: f"β = {d.attrs['energy_beta']:.3f} ± {d.attrs['energy_beta_stderr']:.3f}; "
                     "energy peak\n  " + f"{d.attrs['energy_peak']:.2e}".replace("e-0", "e-")
                     + " E R³ at "
                     + f"{d.attrs['energy_peak_dV_over_V0']:.4f}; contact from "
                     f"{d.attrs['contact_onset_dV_over_V0']:.3f}; smallest brute-force gap "
                     f"{np.nanmin(d.min_gap_brute_over_h.values):.2f} h"),
    (RH50L5, lambda d: f"its checkpoint's records to {float(d.dV_over_V0[-1]):.4f}"),
    (RH50L5, lambda d: f"first jump at ΔV/V₀ = {float(d.jump_dV_over_V0[0]):.6f} from p = "
                       f"{float(d.jump_pressure_before_over_pci[0]):.5f} p_ci to "
                       f"{float(d.jump_pressure_after_over_pci[0]):.5f} p_ci"),
    (RH50L5, lambda d: f"The jump took {int(d.jump_factorizations[0])} factorisations"),
    (RH50L5, lambda d: f"then no jump at all up to {float(d.dV_over_V0[-1]):.4f} "
                       f"({int((d.dV_over_V0.values > float(d.jump_dV_over_V0[0])).sum())} steps"
                       if d.attrs["n_jumps"] == 1 else "more than one jump"),
    (RH50L5, lambda d: _level_pair(d, 0.06) + " at\n    ΔV/V₀ = 0.06, " + _level_pair(d, 0.09)
                       + " at 0.09"),
    (RH50L5, lambda d: f"(level 5: {float(d.jump_pressure_before_over_pci[0]):.6f} → "
                       f"{float(d.jump_pressure_after_over_pci[0]):.6f} p_ci;"),
    (RH50L6, lambda d: f"level 6: {float(d.jump_pressure_before_over_pci[0]):.6f} → "
                       f"{float(d.jump_pressure_after_over_pci[0]):.6f} p_ci); U after\n    the "
                       f"jump {float(d.jump_energy_after[0]):.4e}".replace("e-0", "e-")),
    (RH50L6, lambda d: f"the jump took {int(d.jump_factorizations[0])} factorisations (level 5: "
                       f"106), the run {d.attrs['stats_factorizations']} factorisations and\n"
                       f"    {d.attrs['wall_time_s']:,.0f} s"),
    (L01, lambda d: f"second jump, at ΔV/V₀ = {float(d.jump_dV_over_V0[1]):.4f}"),
    (L01, lambda d: "(smallest stretch "
                    f"{_at(d, 'stretch_min', float(d.jump_dV_over_V0[1]) - 1e-4):.3f} before it, "
                    f"{_at(d, 'stretch_min', float(d.jump_dV_over_V0[1])):.3f} after)"),
    (L01, lambda d: f"stopped at ΔV/V₀ = {float(d.dV_over_V0[-1]):.4f} (stretch "
                    f"{float(d.stretch_min[-1]):.3f};"),
    (L01, lambda d: f"{_at(d, 'stretch_min', 0.1):.4f} at ΔV/V₀ = 0.1 on level 5"),
    (L01, lambda d: f"{_at(d, 'stretch_min', 0.3):.4f} at 0.30"),
    (L01, lambda d: "Level 5 passes 1/√3 at ΔV/V₀ = "
                    f"{float(d.dV_over_V0[np.argmax(d.stretch_min.values < 3**-0.5)]):.3f}"),
    (L01, lambda d: f"(ΔV/V₀ = {float(d.jump_dV_over_V0[0]):.4f}, "
                    f"{float(d.jump_pressure_before_over_pci[0]):.4f} p_ci on both),\n  down to "
                    f"{float(d.jump_pressure_after_over_pci[0]):.4f} p_ci on level 5"),
    (P110, lambda d: ", ".join(f"{_scaled_energy(d, x):.3f}" for x in (0.06, 0.1, 0.3, 0.6))
                     + f", {_scaled_energy(d, 0.9):.3f} at the same volumes"),
]


def _level_pair(d5, x):
    """``U4 / U5 and p4 / p5 p_ci`` at dV/V0 = x: the level-4 run against ``d5``."""
    with _open(RH50) as d4:
        u4, p4 = _at_interp(d4, "energy_total", x), _at_interp(d4, "pressure_over_pci", x)
    u5, p5 = _at_interp(d5, "energy_total", x), _at_interp(d5, "pressure_over_pci", x)
    return f"{u4:.4e} / {u5:.4e} and {p4:.5f} / {p5:.5f} p_ci".replace("e-0", "e-")


def _at_interp(ds, var, x):
    return float(np.interp(x, ds.dV_over_V0.values, ds[var].values))


def _scaled_energy(ds, x):
    """U / (E h^{5/2} R^{1/2}) at dV/V0 = x (E = R = 1), interpolated."""
    u = (ds.energy_membrane + ds.energy_bending + ds.energy_contact).values
    h = 1.0 / ds.attrs["shell_slenderness"]
    return float(np.interp(x, ds.dV_over_V0.values, u)) / h**2.5


def test_collapse_benchmark_is_the_file():
    import json

    rows = []
    for name in ("collapse.json", "collapse_patient.json", "collapse_descent.json",
                 "collapse_predictor.json", "collapse_l5_ab_2300621.json",
                 "collapse_l5_ab_889e1c2.json", "collapse_l5_ab_7f759ae.json",
                 "collapse_l5_ab_069dc13.json"):
        with open(os.path.join(ROOT, "benchmarks", "results", name)) as fh:
            rows += json.load(fh)["rows"]
    text = _flat(_readme())
    for r in rows:
        # the predictor column exists only in the tables of runs that compare predictors
        cells = [r["corrector"], *([r["predictor"]] if "predictor" in r else []),
                 r["level"], r["dofs"], r["ranks"], f"{r['target']:g}",
                 f"{r['wall_s']:.1f}", r["steps"], r["jumps"], r["newton"],
                 r["factorizations"], f"{r['factorizations_per_step']:.2f}",
                 f"{r['t_fact_s']:.3f}"]
        assert "| " + " | ".join(str(c) for c in cells) + " |" in text, r


def _flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


@pytest.mark.parametrize("k", range(len(CLAIMS)))
def test_quoted_number_is_the_files(k):
    path, fmt = CLAIMS[k]
    with _open(path) as ds:
        want = fmt(ds)
    assert _flat(want) in _flat(_readme()), f"{path}: README should quote {want!r}"


def test_switching_on_the_sphere_is_the_files():
    import json

    with open(os.path.join(ROOT, "docs/switching/sphere_level3.json")) as fh:
        d = json.load(fh)
    ev = d["event"]
    text = _flat(_readme())
    assert f"p = {ev['p_over_pci']:.5f} p_ci, is {ev['multiplicity']}-fold" in text
    fold = d["explicit_mode_0"]["events"][0]["p_over_pci"]
    assert f"reaches a fold at {fold:.5f} p_ci" in text
    assert not math.isnan(fold)


def test_contact_stiffness_table_is_the_files():
    import json

    with open(os.path.join(ROOT, "docs/collapse/contact_convergence_rh50_level4.json")) as fh:
        rows = json.load(fh)["rows"]
    text = _readme()
    assert len(rows) == 7
    for r in rows:
        line = (f"| {r['kappa']:.0f} | {r['energy_elastic'] * 1e4:.4f} | "
                f"{r['energy_contact'] * 1e7:.3f} | {r['pressure_over_pci']:.4f} | "
                f"{r['min_gap_brute_over_h']:.3f} | {r['contact_area']:.2f} | "
                f"{r['newton_its']} | {r['n_negative']} |")
        assert line in text, line


def test_slenderness_exponents_are_the_files():
    import json

    with open(os.path.join(ROOT, "docs/sweeps/pc_exponents.json")) as fh:
        fits = json.load(fh)["fits"]
    text = _readme()
    for lam, r in fits.items():
        row = (f"| {lam} | {r['n']:.4f} ± {r['n_stderr']:.4f} | "
               + ", ".join(f"{x:g}" for x in r["slenderness"]) + " |")
        assert row in text, row
    assert f"({fits['1']['n']:.4f} ± {fits['1']['n_stderr']:.4f} at λ = 1)" in _flat(text)


def _deep_shell_script():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "deep_shell_table", os.path.join(ROOT, "scripts", "deep_shell_table.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_deep_shell_table_is_the_file():
    """docs/deep_shell.md's table is what scripts/deep_shell_table.py renders from
    docs/deep_shell_table.json, the file's exact values are what the reference gives
    now, and the intro's level-5 minima are the file's."""
    import json

    script = _deep_shell_script()
    with open(os.path.join(ROOT, "docs", "deep_shell_table.json")) as fh:
        data = json.load(fh)
    with open(os.path.join(ROOT, "docs", "deep_shell.md"), encoding="utf-8") as fh:
        doc = fh.read()
    shown = doc.split(script.START, 1)[1].split(script.END, 1)[0]
    assert shown.strip() == script.table(data).strip()
    for block in data["exact"]:
        fresh = script.exact_block(block["slenderness"])
        for deg, p in block["p_over_pci"].items():
            assert fresh["p_over_pci"][deg] == pytest.approx(p, rel=1e-12), deg
    lowest = {(r["slenderness"], r["level"]): min(v["min"] for v in r["degrees"].values())
              for r in data["runs"]}
    want = (f"level 5: {lowest[30.0, 5]:.4f} at R/h = 30, {lowest[50.0, 5]:.4f} at 50, "
            f"{lowest[100.0, 5]:.4f} at 100")
    assert want in _flat(doc)


def test_continuation_study_table_is_the_file():
    """docs/continuation.md's table of critical pressures is what
    ``benchmarks/continuation_study.py --summary`` prints from its result file."""
    out = subprocess.run([sys.executable, os.path.join("benchmarks", "continuation_study.py"),
                          "--summary"], capture_output=True, text=True, cwd=ROOT, env=ENV,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    with open(os.path.join(ROOT, "docs", "continuation.md"), encoding="utf-8") as fh:
        doc = fh.read()
    head = out.stdout.splitlines()[0]
    assert head.startswith("control")
    shown = doc.split("```\n" + head + "\n", 1)[1].split("```", 1)[0]
    assert (head + "\n" + shown).strip() == out.stdout.strip()


def test_clean_clone_timing_is_the_file():
    import json

    with open(os.path.join(ROOT, "benchmarks", "results", "clean_clone.json")) as fh:
        d = json.load(fh)
    test, demo = d["rows"]

    def mmss(s):
        return f"{int(s) // 60}:{int(s) % 60:02d}"  # as pytest prints it (truncated)

    want = (f"`make test` took {mmss(test['wall_s'])} on the 2-core development machine "
            f"(a clean clone of {d['meta']['date'][:10]} at commit {d['meta']['git_commit'][:7]}, "
            f"the machine otherwise idle: {test['serial_passed']} serial tests passed and "
            f"{test['serial_skipped']} skipped in {mmss(test['serial_s'])}, "
            f"{test['mpi_passed']} under `mpiexec -n 2` in {mmss(test['mpi_s'])}")
    text = _flat(_readme())
    assert want in text
    assert f"`make demo` took {mmss(demo['wall_s'])}" in text


def test_stretch_table_is_the_file():
    """docs/sweeps.md quotes the principal stretches of every finished point and of the
    failed point's checkpoint as ``scripts/point_stretches.py`` wrote them."""
    import json

    with open(os.path.join(ROOT, "docs", "sweeps", "phase", "stretches.json")) as fh:
        doc = json.load(fh)
    rows = [r for r in doc["results"]
            if r["file"].endswith(".nc") or r["file"] == "lam0.1_slenderness30.ckpt.npz"]
    assert len(rows) >= 9
    text = _flat(_readme())
    for r in rows:
        cells = [f"`{r['file']}`", r["state"], f"{r['stretch_min']:.4f}",
                 f"{r['stretch_max']:.4f}"]
        assert "| " + " | ".join(cells) + " |" in text, r
    assert f"{doc['svk_softening_stretch']:.3f}" == "0.577"
