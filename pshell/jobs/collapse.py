"""``pshell run`` with ``load.control = "collapse"``: the physical collapse under volume control.

The enclosed volume is lowered from ``V0`` to ``(1 - target) V0`` along stable
states only (:class:`continuation.stable_path.StablePath` on
:class:`pshell.problems.collapse.CollapseProblem`: inertia-verified minima,
jumps at located losses of stability, self-contact).  The run is cut into
segments that end exactly at the ``save_at`` values of ΔV/V0, where the shape
is saved (VTU for ParaView and a rendered PNG).  Every accepted step records
the pressure, the energies (membrane, bending, contact; ``energy_barrier`` is the
area barrier's part of the membrane energy, 0 without one), the contact area, the
smallest gap (the search's, and every ``gap_check_every`` steps a brute-force
check over all limit points far apart on the shell), and the morphology
(:mod:`pshell.analysis.morphology`: indentations deeper than ``2 h`` below the
convex hull over more than the area ``pi R h`` of a buckling dimple).

Checkpoints (``OUT.ckpt.npz`` beside the output, rank 0, atomic) hold the
driver's state (in the original vertex order: a mesh is not distributed the same
way twice) and every record (the contact candidates are searched again at the
restored state), and are written every ``checkpoint_interval`` seconds at
step boundaries and inside a jump, between two factorisations of its descent
(``meta["descent"]``, with the arrays ``w_descent`` and ``w_kicked``: at level 6 a
jump can take hours); ``--resume`` continues from one on the same number of
ranks (inside the descent where it was) and gives the same records as an
uninterrupted run.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict

import numpy as np
from petsc4py import PETSc

from continuation.stable_path import JumpRecord, PathError, StablePath
from pshell.analysis.strain import (
    SVK_SOFTENING_STRETCH,
    membrane_extremes,
    softened,
    softening_note,
)
from pshell.config import RunConfig
from pshell.io import total_wall_time
from pshell.jobs import checkpoint
from pshell.problems.collapse import CollapseProblem
from pshell.shell.contact import brute_force_min_gap
from pshell.shell.model import build_model, limit_points

log = logging.getLogger(__name__)

STEP_VARS = ("dV_over_V0", "pressure", "pressure_over_pci", "energy_membrane",
             "energy_bending", "energy_contact", "energy_barrier", "energy_total", "w_min",
             "w_max",
             "min_gap_over_h", "min_gap_brute_over_h", "contact_area", "n_contact_pairs",
             "n_negative", "n_indentations", "ridge_corners", "elongation", "depth_max_over_h",
             "stretch_min", "stretch_max", "membrane_convexity", "newton_its", "factorizations",
             "jumped", "wall_s")
JUMP_VARS = ("jump_dV_over_V0", "jump_dV_over_V0_last_stable", "jump_pressure_before_over_pci",
             "jump_pressure_after_over_pci", "jump_energy_before", "jump_energy_after",
             "jump_n_indentations_before", "jump_n_indentations_after", "jump_index_before",
             "jump_factorizations", "jump_step")


class _Recorder:
    """Per-step records, jumps and morphology on rank 0 (plain dicts, JSON-able)."""

    def __init__(self, model, problem, cfg: RunConfig):
        self.model, self.problem, self.cfg = model, problem, cfg
        self.h = cfg.shell.thickness
        self.p_ci = cfg.shell.material.p_classical(cfg.shell.slenderness)
        self.rows: list[dict] = []
        self.jumps: list[dict] = []
        self.phases: list[str] = []
        ref = limit_points(model, np.zeros_like(model.local.points))
        self.X = None if ref is None else ref[:, 0]
        self.tris = model.global_mesh.triangles if model.global_mesh is not None else None
        c = problem.contact
        self.exclusion = c.r_exclusion if c is not None else 4.0 * self.h

    def morphology(self, x):
        from pshell.analysis.morphology import classify

        R = 1.0
        return classify(self.X, x, self.tris, axis=self.cfg.shell.axis,
                        threshold=2.0 * self.h, min_area=math.pi * R * self.h)

    def shape(self, w, u_local=None):
        if u_local is None:
            u_local = self.problem.asm.local_displacement(w)
        lim = limit_points(self.model, u_local)
        return None if lim is None else lim[:, 0] + lim[:, 1]

    def record(self, point, mu, its, facts, jumped, t0, check_gap: bool) -> dict | None:
        obs = self.problem.observe(point, mu)
        u_local = self.problem.asm.local_displacement(point)
        s_min, s_max, kappa = membrane_extremes(self.model, u_local)
        x = self.shape(point, u_local)
        if self.X is None:
            return None
        m = self.morphology(x)
        gap = (brute_force_min_gap(self.X, x, self.exclusion) / self.h if check_gap
               else math.nan)
        row = {"dV_over_V0": obs["dV_over_V0"], "pressure": obs["pressure"],
               "pressure_over_pci": obs["pressure"] / self.p_ci,
               "energy_membrane": obs["energy_membrane"], "energy_bending": obs["energy_bending"],
               "energy_contact": obs["energy_contact"],
               "energy_barrier": (self.problem.asm.barrier_energy(u_local)
                                  if self.cfg.shell.area_barrier > 0.0 else 0.0),
               "energy_total": obs["energy_membrane"] + obs["energy_bending"]
               + obs["energy_contact"], "w_min": obs["w_min"], "w_max": obs["w_max"],
               "min_gap_over_h": obs["min_gap_over_h"], "min_gap_brute_over_h": gap,
               "contact_area": obs["contact_area"], "n_contact_pairs": obs["n_contact_pairs"],
               "n_negative": 0, "n_indentations": m.n_indentations,
               "ridge_corners": m.ridge_corners, "elongation": m.elongation,
               "depth_max_over_h": m.as_dict().get("depth_max", 0.0) / self.h,
               "stretch_min": s_min, "stretch_max": s_max, "membrane_convexity": kappa,
               "newton_its": its, "factorizations": facts, "jumped": bool(jumped),
               "wall_s": time.perf_counter() - t0, "phase": m.phase}
        self.rows.append(row)
        log.info("dV/V0 = %.6f  p/p_ci = %.5f  U = %.4e  contact %.2e  dimples %d (%s)  "
                 "gap %.3g h  stretch %.3f  convexity %.3f  its %d  fact %d",
                 row["dV_over_V0"], row["pressure_over_pci"], row["energy_total"],
                 row["energy_contact"], row["n_indentations"], row["phase"],
                 row["min_gap_over_h"], s_min, kappa, its, facts)
        return row


def _save_checkpoint(path, path_driver, problem, rec, segment, cfg_hash, n_ranks, shapes_at,
                     clock_s):
    """Write the checkpoint (collective; rank 0 writes).  Inside a jump the driver's
    state holds its descent: its two states go in as ``w_descent`` and ``w_kicked``,
    its scalars in ``meta["descent"]``.  ``clock_s``: the run's clock now (the wall
    time so far, over all sessions)."""
    st = path_driver.state()
    w = problem.gather_natural(st["w"])
    wp = problem.gather_natural(st["w_prev"]) if st["w_prev"] is not None else None
    descent, extra = st["descent"], {}
    if descent is not None:
        extra = {"w_descent": problem.gather_natural(descent["w"]),
                 "w_kicked": problem.gather_natural(descent["kicked"])}
        descent = {k: v for k, v in descent.items() if k not in ("w", "kicked")}
    if rec.X is None:
        return
    meta = {"mu": st["mu"], "dmu": st["dmu"], "step": st["step"], "mu_prev": st["mu_prev"],
            "stats": st["stats"], "carry": st["carry"], "descent": descent,
            "clock_s": clock_s,
            "rows": rec.rows, "jumps": rec.jumps, "segment": segment,
            "config_hash": cfg_hash, "n_ranks": n_ranks, "layout": checkpoint.CHECKPOINT_LAYOUT}
    checkpoint.write(path, meta, {"w": w, "w_prev": np.zeros(0) if wp is None else wp,
                                  "has_prev": np.array(wp is not None), **extra,
                                  **{f"shape_{k}": v for k, v in shapes_at.items()}})


def run_collapse(cfg: RunConfig, comm: PETSc.Comm, out: str, resume: bool = False,
                 progress=None):
    """Run the collapse of ``cfg``; ``(dataset, shapes)`` on rank 0, ``(None, None)``
    elsewhere (shapes: ``(label, shape dict)`` for :func:`pshell.io.write_run`;
    PNG renders are written beside ``out``).  ``progress(row, n_jumps)`` is called
    on rank 0 after each step."""
    t0 = time.perf_counter()
    cc = cfg.collapse
    model = build_model(cfg.shell, cfg.mesh, cfg.imperfection, comm)
    problem = CollapseProblem(model, cc.contact)
    V0 = model.reference_volume
    n_ranks = comm.tompi4py().size
    rank0 = comm.tompi4py().rank == 0
    opts = cc.path
    from dataclasses import replace

    opts = replace(opts, dmu=opts.dmu * V0, dmu_min=opts.dmu_min * V0,
                   dmu_max=opts.dmu_max * V0, restart_dmu=opts.restart_dmu * V0)
    w0 = problem.create_vec()
    segments = list(cc.save_at)
    if segments[-1] < cc.target:
        segments.append(cc.target)
    driver = StablePath(problem, w0, V0, V0 * (1.0 - segments[0]), opts)
    rec = _Recorder(model, problem, cfg)
    ckpt = checkpoint.checkpoint_path(out)
    chash = checkpoint.config_hash(cfg)
    seg = 0
    shapes_at: dict[str, np.ndarray] = {}
    if resume and checkpoint.exists(ckpt, comm):
        data = checkpoint.read(ckpt, chash, n_ranks, comm)
        meta = data["meta"]
        w = problem.scatter_natural(data["w"] if rank0 else None)
        wp = (problem.scatter_natural(data["w_prev"] if rank0 else None)
              if bool(data["has_prev"]) else None)
        descent = meta.get("descent")
        if descent is not None:
            descent = {**descent,
                       "w": problem.scatter_natural(data["w_descent"] if rank0 else None),
                       "kicked": problem.scatter_natural(data["w_kicked"] if rank0 else None)}
        driver.restore(meta["mu"], meta["dmu"], meta["step"], w, wp, meta["mu_prev"],
                       meta["stats"], meta.get("carry"), descent)
        rec.rows, rec.jumps = list(meta["rows"]), list(meta["jumps"])
        # the run's clock goes on from where the checkpoint left it (wall_s per step and
        # wall_time_s are totals over all sessions); older checkpoints: the last step's
        if "clock_s" in meta:
            t0 -= meta["clock_s"]
        elif rec.rows:
            t0 -= total_wall_time([r["wall_s"] for r in rec.rows])
        seg = int(meta["segment"])
        if rank0:
            shapes_at.update({k[6:]: v for k, v in data.items() if k.startswith("shape_")})
        driver.target = V0 * (1.0 - segments[seg])
        log.info("resumed from %s at step %d", ckpt, meta["step"])
    else:
        rec.record(driver.w, driver.mu, 0, 0, False, t0, True)
    stop_message = ""
    try:
        seg = _drive(driver, rec, problem, model, cc, segments, seg, shapes_at, ckpt, chash,
                     n_ranks, t0, rank0, progress)
    except PathError as exc:
        stop_message = str(exc)
        u_last = problem.asm.local_displacement(driver.w)
        s_min, _, kappa = membrane_extremes(model, u_last)
        if softened(s_min, kappa):
            # the usual cause of such a failure at these levels: say it where it shows
            why = (f"a membrane convexity of {kappa:.2g} (below 0: the membrane law has "
                   "softened)" if math.isfinite(kappa) else
                   f"no membrane convexity (below {SVK_SOFTENING_STRETCH:.3f} the membrane "
                   "law softens)")
            stop_message += (f"; the last stable state has a principal stretch of {s_min:.2g} "
                             f"and {why}: an element has collapsed, at a fold sharper than "
                             "the mesh or a strain concentration of the model "
                             "(docs/sweeps.md, \"Principal stretches\")")
        log.warning("collapse stopped: %s", stop_message)
    stats = dict(vars(driver.stats))
    wall = time.perf_counter() - t0
    if not rank0:
        return None, None
    finished = driver.done() and seg >= len(segments) and not stop_message
    ds = _dataset(rec, cfg, model, stats, wall, finished)
    ds.attrs["stop_message"] = stop_message or ("target reached" if finished
                                                else "max_steps reached")
    shapes = []
    ref = rec.X
    for label, disp in shapes_at.items():
        pd = {"displacement": disp, "reference": ref,
              "radial_displacement": np.einsum("ij,ij->i", disp, ref / np.linalg.norm(
                  ref, axis=1)[:, None])}
        shapes.append((f"dV{label}", {"points": ref + disp, "triangles": rec.tris,
                                      "point_data": pd}))
    return ds, shapes


def _drive(driver, rec, problem, model, cc, segments, seg, shapes_at, ckpt, chash, n_ranks,
           t0, rank0, progress) -> int:
    """Run the driver through the remaining segments; returns the segment reached."""
    V0 = model.reference_volume
    timer = checkpoint.Timer(cc.checkpoint_interval, model.comm)

    def save():
        _save_checkpoint(ckpt, driver, problem, rec, seg, chash, n_ranks, shapes_at,
                         time.perf_counter() - t0)
        timer.saved()

    def in_descent():
        # a jump can take longer than the interval (hours at level 6): it is saved
        # between its factorisations too
        if timer.due():
            save()

    driver.descent_hook = in_descent
    pending = None
    while True:
        for item in driver.run():
            if isinstance(item, JumpRecord):
                pending = item
                continue
            check = (item.step % cc.gap_check_every == 0)
            row = rec.record(item.w, item.mu, item.newton_its, item.factorizations,
                             item.jumped, t0, check)
            if pending is not None:
                _record_jump(rec, pending, row)
                pending = None
            if rank0 and progress is not None:
                progress(row, len(rec.jumps))
            if timer.due():
                save()
        if not driver.done():
            break   # max_steps
        lim = limit_points(model, problem.asm.local_displacement(driver.w))
        if lim is not None:
            shapes_at[f"{segments[seg]:.2f}"] = lim[:, 1]
        seg += 1
        if seg >= len(segments):
            break
        driver.target = V0 * (1.0 - segments[seg])
        save()
    return seg


def _record_jump(rec, jump: JumpRecord, row_after):
    if row_after is None:
        return
    before = rec.rows[-2] if len(rec.rows) >= 2 else rec.rows[-1]
    rec.jumps.append({
        "jump_dV_over_V0": row_after["dV_over_V0"],
        "jump_dV_over_V0_last_stable": before["dV_over_V0"],
        "jump_pressure_before_over_pci": before["pressure_over_pci"],
        "jump_pressure_after_over_pci": row_after["pressure_over_pci"],
        "jump_energy_before": jump.energy_before, "jump_energy_after": jump.energy_after,
        "jump_n_indentations_before": before["n_indentations"],
        "jump_n_indentations_after": row_after["n_indentations"],
        "jump_index_before": jump.index_before,
        "jump_factorizations": jump.descent_iterations, "jump_step": len(rec.rows) - 1})


def _dataset(rec: _Recorder, cfg: RunConfig, model, stats: dict, wall: float, finished: bool):
    import xarray as xr

    from pshell.analysis.energy import energy_peak, fit_power_law
    from pshell.analysis.morphology import track_transient
    from pshell.io import provenance

    rows = rec.rows
    # records of a checkpoint written before a variable existed read as NaN there
    data = {k: ("step", np.array([r.get(k, math.nan) for r in rows])) for k in STEP_VARS}
    data["phase"] = ("step", np.array([r["phase"] for r in rows], dtype=str))
    for k in JUMP_VARS:
        data[k] = ("jump", np.array([j[k] for j in rec.jumps], dtype=float))
    ds = xr.Dataset(data, coords={"step": np.arange(len(rows))})
    mat = cfg.shell.material
    h, R = cfg.shell.thickness, 1.0
    x = ds.dV_over_V0.values
    U = ds.energy_total.values
    attrs = {f"shell_{k}": v for k, v in asdict(cfg.shell).items() if k != "material"}
    attrs.update({f"mesh_{k}": v for k, v in asdict(cfg.mesh).items()})
    attrs.update({f"imperfection_{k}": v for k, v in asdict(cfg.imperfection).items()})
    attrs.update({f"collapse_{k}": (list(v) if isinstance(v, tuple | list) else v)
                  for k, v in cfg.table["collapse"].items()})
    c = rec.problem.contact
    attrs.update({
        "control": "collapse", "R": R, "thickness": h, "E_m": mat.E_m, "E_z": mat.E_z,
        "nu_zm": mat.nu_zm, "nu_mz": mat.nu_mz, "p_ci": rec.p_ci,
        "n_vertices": model.local.n_vertices_global, "n_dofs": model.n_dofs,
        "n_ranks": model.comm.tompi4py().size, "reference_volume": model.reference_volume,
        "wall_time_s": wall, "finished": int(finished),
        "contact_range": c.delta if c is not None else math.nan,
        "contact_range_over_h": c.delta / h if c is not None else math.nan,
        "contact_k": c.k if c is not None else math.nan,
        "contact_exclusion_radius": c.r_exclusion if c is not None else math.nan,
        "n_jumps": len(rec.jumps), "n_steps": len(rows) - 1,
        "pogorelov_scale": mat.E * h**2.5 * R**0.5,
    })
    attrs.update({f"stats_{k}": v for k, v in stats.items()})
    try:
        fit = fit_power_law(x, U, window=(0.1, 0.6))
        attrs.update(energy_beta=fit.beta, energy_beta_stderr=fit.beta_stderr,
                     energy_fit_prefactor=fit.prefactor, energy_fit_min=fit.x_min,
                     energy_fit_max=fit.x_max, energy_fit_points=fit.n_points)
    except ValueError:
        attrs.update(energy_beta=math.nan, energy_beta_stderr=math.nan)
    if len(rows) > 2:
        pk = energy_peak(x, U)
        attrs.update(energy_peak_found=int(pk.found), energy_peak_dV_over_V0=pk.x,
                     energy_peak=pk.U)
    if rec.jumps:
        j = rec.jumps[0]
        attrs.update(p_c_over_pci=j["jump_pressure_before_over_pci"],
                     p_c=j["jump_pressure_before_over_pci"] * rec.p_ci,
                     first_jump_dV_over_V0=j["jump_dV_over_V0"],
                     first_jump_pressure_after_over_pci=j["jump_pressure_after_over_pci"])
    else:
        attrs.update(p_c_over_pci=math.nan, p_c=math.nan)
    transient, most = track_transient([int(r["n_indentations"]) for r in rows])
    attrs.update(transient=int(transient), max_indentations=most,
                 final_phase=rows[-1]["phase"], final_n_indentations=rows[-1]["n_indentations"],
                 final_ridge_corners=rows[-1]["ridge_corners"],
                 min_gap_brute_over_h_all=float(np.nanmin(ds.min_gap_brute_over_h.values)),
                 stretch_min_all=_nan_extreme(ds.stretch_min.values, np.nanmin),
                 stretch_min_final=float(rows[-1].get("stretch_min", math.nan)),
                 stretch_max_final=float(rows[-1].get("stretch_max", math.nan)),
                 stretch_max_all=_nan_extreme(ds.stretch_max.values, np.nanmax),
                 membrane_convexity_min_all=_nan_extreme(ds.membrane_convexity.values,
                                                         np.nanmin),
                 membrane_convexity_final=float(rows[-1].get("membrane_convexity", math.nan)),
                 contact_onset_dV_over_V0=float(x[np.argmax(ds.contact_area.values > 0)])
                 if (ds.contact_area.values > 0).any() else math.nan)
    attrs.update(provenance())
    ds.attrs.update({k: (int(v) if isinstance(v, bool | np.bool_) else v)
                     for k, v in attrs.items() if v is not None})
    return ds


def _nan_extreme(v: np.ndarray, f) -> float:
    """``f`` (nanmin or nanmax) of ``v``; NaN when every entry is NaN."""
    return float(f(v)) if np.isfinite(v).any() else math.nan


def format_partial(ds) -> str:
    """Human summary of the records of a collapse checkpoint
    (``scripts/checkpoint_summary.py``: a run still going, or stopped)."""
    a = ds.attrs
    x = ds.dV_over_V0.values
    lines = [f"partial collapse records of {a.get('source', '?')} (checkpoint of "
             f"{a.get('checkpoint_date_utc', '?')}, code {a.get('git_commit', '?')}, "
             f"{a.get('mpi_ranks', '?')} rank(s))",
             f"  {len(x) - 1} volume steps to dV/V0 = {float(x[-1]):.4f}, "
             f"{a.get('n_jumps', ds.sizes.get('jump', 0))} jumps, "
             f"{a.get('stats_factorizations', '?')} factorisations"]
    if "jump_dV_over_V0" in ds:
        lines += _jump_lines(ds)
    if "stretch_min" in ds:
        lo = _nan_extreme(ds.stretch_min.values, np.nanmin)
        if math.isfinite(lo):
            lines.append(f"  smallest principal stretch {lo:.3f}{_step_softening(ds)}")
    return "\n".join(lines)


def _step_softening(ds) -> str:
    """:func:`softening_note` over a collapse Dataset's steps (each judged by its
    convexity where recorded, else by its stretch: a run resumed across the change)."""
    kappa = ds.membrane_convexity.values if "membrane_convexity" in ds else math.nan
    return softening_note(ds.stretch_min.values, kappa)


def _jump_lines(ds) -> list[str]:
    """One line per jump of a collapse Dataset (pressures, indentations, energies)."""
    return [f"  jump at dV/V0 = {float(ds.jump_dV_over_V0[k]):.6f}: p/p_ci "
            f"{float(ds.jump_pressure_before_over_pci[k]):.5f} -> "
            f"{float(ds.jump_pressure_after_over_pci[k]):.5f}, indentations "
            f"{int(ds.jump_n_indentations_before[k])} -> "
            f"{int(ds.jump_n_indentations_after[k])}, energy "
            f"{float(ds.jump_energy_before[k]):.4e} -> "
            f"{float(ds.jump_energy_after[k]):.4e}" for k in range(ds.sizes.get("jump", 0))]


def model_options_note(attrs) -> str:
    """``", polar caps 10 deg, area barrier J0 = 0.8"`` for the model options a run set
    (empty for the study's model, and for results written before the options existed)."""
    parts = []
    if float(attrs.get("shell_polar_cap", 0.0)) > 0.0:
        parts.append(f"polar caps {float(attrs['shell_polar_cap']):g} deg")
    if float(attrs.get("shell_area_barrier", 0.0)) > 0.0:
        parts.append(f"area barrier J0 = {float(attrs['shell_area_barrier']):g}")
    return "".join(", " + p for p in parts)


def format_collapse(ds) -> str:
    """Human summary of a collapse Dataset."""
    a = ds.attrs
    lines = [f"collapse, R/h = {a['shell_slenderness']:g}, lam = {a['shell_lam']:g}"
             f"{model_options_note(a)}, "
             f"level {a['mesh_level']}, {a['n_dofs']} dofs on {a['n_ranks']} rank(s)",
             f"  {a['n_steps']} volume steps to dV/V0 = {float(ds.dV_over_V0[-1]):.4f} "
             f"({'finished' if a['finished'] else 'not finished'}), {a['n_jumps']} jumps, "
             f"{a['stats_newton_iterations']} Newton iterations, "
             f"{a['stats_factorizations']} factorisations, "
             f"{max(a['wall_time_s'], total_wall_time(ds.wall_s.values)):.1f} s"]
    lines += _jump_lines(ds)
    lines.append(f"  final: phase {a['final_phase']}, {a['final_n_indentations']} indentation(s), "
                 f"N = {a['final_ridge_corners']}; beta = {a.get('energy_beta', math.nan):.3f} "
                 f"+- {a.get('energy_beta_stderr', math.nan):.3f}; smallest gap "
                 f"{a['min_gap_brute_over_h_all']:.3f} h")
    s_min = a.get("stretch_min_all", math.nan)
    if math.isfinite(s_min):
        note = (_step_softening(ds) if "stretch_min" in ds else
                softening_note(s_min, a.get("membrane_convexity_min_all", math.nan)))
        lines.append(f"  principal stretches {s_min:.3f} to {a['stretch_max_all']:.3f}{note}")
    return "\n".join(lines)
