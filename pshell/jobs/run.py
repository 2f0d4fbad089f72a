"""One continuation run of a shell: the job behind ``pshell run CONFIG.toml``.

Pressure control starts from the unloaded sphere at ``p = 0`` and raises the
external pressure; volume control starts from ``V = V0`` and removes fluid
(the pressure is then an unknown).  Collective over the communicator; the
Dataset (docs/continuation.md) and the shapes are returned on rank 0.

Per-step variables: the continuation parameter (``pressure`` or ``volume``)
and ``arclength``; ``pressure``, ``pressure_over_pci``, ``volume``,
``dV_over_V0``, ``energy_membrane``, ``energy_bending``, ``w_mean``/``w_min``/
``w_max``, ``n_negative``, ``eig`` (eigenvalues of the constrained tangent
nearest 0, ``J x = lam B x`` with ``B`` the identity on displacements), ``newton_its``,
``step_size``, ``tangent_mu``, ``residual_norm``.  Events (dim ``event``):
kind, step, parameter, pressure, ``p/p_ci``, ``dV/V0``, multiplicity, and
the spherical-harmonic degree of the critical mode.  The critical pressure
``p_c`` (first event; attributes ``p_c``, ``p_c_over_pci``,
``p_c_over_pc_stiff``, ``critical_kind``) is what sweeps collect.

``pshell run`` writes a checkpoint (:class:`_RunCheckpoint`, ``OUT.ckpt.npz``) every
``continuation.checkpoint_interval`` seconds; ``--resume`` continues from it to the
Dataset of an uninterrupted run (``stats_resumed`` counts the resumes).
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict

import numpy as np
from petsc4py import PETSc

from continuation import Continuation
from pshell.analysis.modes import classify, critical_degree, degree_spectrum, mode_radial_fields
from pshell.config import RunConfig, with_bounds
from pshell.jobs import checkpoint as ckpts
from pshell.problems.controls import PressureControl, VolumeControl
from pshell.shell.model import build_model, limit_points

log = logging.getLogger(__name__)

UNITS = {"pressure": "E", "volume": "R^3", "energy_membrane": "E R^3",
         "energy_bending": "E R^3", "w_mean": "R", "w_min": "R", "w_max": "R"}


def run_continuation(cfg: RunConfig, comm: PETSc.Comm, progress=None,
                     checkpoint: str | None = None, resume: bool = False):
    """Trace the branch of ``cfg``; ``(dataset, shapes)`` on rank 0, ``(None, None)``
    elsewhere.  ``shapes`` is a list of ``(label, shape dict)`` for
    :func:`pshell.io.write_run`.  ``progress(point, branch)`` is called
    collectively after each point.  ``checkpoint``: the path of the checkpoint,
    written every ``cfg.checkpoint_interval`` seconds (None: none); with ``resume``
    the run goes on from it where it exists (the caller removes it once the
    results are written)."""
    t0 = time.perf_counter()
    model = build_model(cfg.shell, cfg.mesh, cfg.imperfection, comm)
    problem = PressureControl(model) if cfg.control == "pressure" else VolumeControl(model)
    mat = cfg.shell.material
    p_ci = mat.p_classical(cfg.shell.slenderness)
    opts = with_bounds(cfg, p_ci, model.reference_volume)
    mu0 = 0.0 if cfg.control == "pressure" else model.reference_volume
    cont = Continuation(problem, opts)
    ckpt = _RunCheckpoint(checkpoint, cfg, comm) if checkpoint else None
    state, step_shapes = None, []
    if ckpt is not None and resume and ckpts.exists(checkpoint, comm):
        state, step_shapes, wall = ckpt.load()
        t0 -= wall  # the run's clock goes on from the checkpoint's (all sessions)
        log.info("resumed from %s at step %d", checkpoint, state["steps"])
    zero = np.zeros_like(model.local.points)
    w0 = None if state is not None else problem.create_vec()
    for point in cont.steps(w0, mu0, resume=state):
        branch = cont.branch
        if cfg.shapes == "all":
            lim = limit_points(model, problem.asm.local_displacement(point.w))
            step_shapes.append((len(branch.points) - 1, None if lim is None else lim[:, 1]))
        if progress is not None:
            progress(point, branch)
        if ckpt is not None and ckpt.timer.due():
            ckpt.save(cont, step_shapes, time.perf_counter() - t0)
    branch = cont.branch
    if w0 is not None:
        w0.destroy()
    if not branch.points:
        from pshell.errors import SolveError

        raise SolveError("the unloaded state did not converge (first point of the path)")
    events = _event_modes(model, problem, branch, cfg)
    event_shapes = []
    for k, e in enumerate(branch.events):
        if cfg.shapes != "none":
            lim = limit_points(model, problem.asm.local_displacement(e.point.w))
            event_shapes.append((k, None if lim is None else lim[:, 1]))
    ref = limit_points(model, zero)
    cont.destroy()
    wall = time.perf_counter() - t0
    if comm.tompi4py().rank != 0:
        return None, None
    ds = _dataset(branch, cfg, model, problem, p_ci, events, wall)
    shapes = []
    tri = model.global_mesh.triangles
    for label, items in (("event", event_shapes), ("step", step_shapes)):
        for k, disp in items:
            pd = {"displacement": disp,
                  "radial_displacement": np.einsum(
                      "ij,ij->i", disp, ref[:, 0] / np.linalg.norm(ref[:, 0], axis=1)[:, None])}
            if label == "event":
                for j, mode in enumerate(events["mode_shapes"][k]):
                    pd[f"mode_{j:02d}"] = mode
            shapes.append((f"{label}{k:03d}", {"points": ref[:, 0] + disp, "triangles": tri,
                                               "point_data": pd}))
    return ds, shapes


class _RunCheckpoint:
    """The checkpoint of a continuation run (:mod:`pshell.jobs.checkpoint`): the
    :meth:`Continuation.state` (every point's scalars, the events with their states
    and modes, the last two points' states and tangents, the eigenvalue monitor's
    block, the statistics; vectors in the original vertex order) packed into JSON and
    arrays, the wall time so far, and with ``output.shapes = "all"`` the displacement
    of the limit surface at every step so far (``step_<k>``)."""

    def __init__(self, path: str, cfg: RunConfig, comm):
        self.path, self.comm = path, comm
        self.hash, self.n_ranks = ckpts.config_hash(cfg), comm.tompi4py().size
        self.timer = ckpts.Timer(cfg.checkpoint_interval, comm)

    def save(self, cont: Continuation, step_shapes, wall: float) -> None:
        state = cont.state()  # collective
        if self.comm.tompi4py().rank == 0:
            arrays = {}
            meta = {"job": "run", "state": ckpts.pack(state, arrays), "wall_time_s": wall,
                    "step_shapes": [k for k, _ in step_shapes], "config_hash": self.hash,
                    "n_ranks": self.n_ranks, "layout": ckpts.CHECKPOINT_LAYOUT}
            arrays.update({f"step_{k}": disp for k, disp in step_shapes})
            ckpts.write(self.path, meta, arrays)
        self.timer.saved()

    def load(self):
        """``(state, step_shapes, wall_time_s)`` of the checkpoint (collective; the
        state's vectors and the shapes on every rank)."""
        data = ckpts.read(self.path, self.hash, self.n_ranks, self.comm)
        meta = data["meta"]
        state = ckpts.unpack(meta["state"], data)
        shapes = [(k, data[f"step_{k}"]) for k in meta["step_shapes"]]
        return state, shapes, float(meta["wall_time_s"])


def _event_modes(model, problem, branch, cfg):
    """Degree and location of the critical modes, and their limit-surface shapes."""
    l_max = int(2.2 * critical_degree(cfg.shell.slenderness, cfg.shell.material.nu_eff)) + 4
    out = {"degree": [], "fraction": [], "where": [], "mode_shapes": []}
    for ev in branch.events:
        mult = max(ev.multiplicity, 1)
        modes = ev.modes[:mult]
        dirs, dA, fields = mode_radial_fields(model, problem, modes)
        spec, norm2, cap = degree_spectrum(dirs, dA, fields, l_max, model.comm.tompi4py(),
                                           axis=cfg.shell.axis)
        degree, fraction, where = classify(spec, norm2, cap)
        out["degree"].append(int(degree[0]))
        out["fraction"].append(float(fraction[0]))
        out["where"].append(str(where[0]))
        shapes = []
        for v in modes[:4]:  # the first few critical modes go into the shape file
            lim = limit_points(model, problem.asm.local_displacement(v))
            shapes.append(None if lim is None else lim[:, 1])
        out["mode_shapes"].append(shapes)
    return out


def _dataset(branch, cfg: RunConfig, model, problem, p_ci, events, wall):
    from pshell.io import provenance

    mat = cfg.shell.material
    p_stiff = mat.p_stiff(cfg.shell.slenderness)
    ds = branch.to_dataset(parameter_units="E" if cfg.control == "pressure" else "R^3")
    ds = ds.assign(pressure_over_pci=ds["pressure"] / p_ci,
                   max_deflection_over_h=-ds["w_min"] / cfg.shell.thickness)
    ds["pressure_over_pci"].attrs["long_name"] = "pressure / classical pressure p_ci"
    ds["max_deflection_over_h"].attrs["long_name"] = (
        "largest inward radial displacement of the limit surface / h")
    for k, u in UNITS.items():
        if k in ds:
            ds[k].attrs["units"] = u
    if "eig" in ds:
        ds["eig"].attrs["long_name"] = ("eigenvalues nearest 0 of the constrained tangent "
                                        "(J x = lam B x, B = identity on displacements)")
    n_ev = ds.sizes.get("event", len(branch.events))
    ev_p = np.array([e.point.observed["pressure"] for e in branch.events])
    ds["event_pressure_over_pci"] = ("event", ev_p / p_ci if n_ev else np.zeros(0))
    ds["event_degree"] = ("event", np.array(events["degree"], dtype=np.int32))
    ds["event_degree_fraction"] = ("event", np.array(events["fraction"]))
    ds["event_mode_location"] = ("event", np.array(events["where"], dtype=str))
    ds["event_degree"].attrs["long_name"] = "spherical-harmonic degree of the critical mode"
    attrs = {f"shell_{k}": v for k, v in asdict(cfg.shell).items() if k != "material"}
    attrs.update({f"mesh_{k}": v for k, v in asdict(cfg.mesh).items()})
    attrs.update({f"imperfection_{k}": v for k, v in asdict(cfg.imperfection).items()})
    attrs.update({f"continuation_{k}": v for k, v in cfg.table["continuation"].items()})
    attrs.update({
        "control": cfg.control, "parameter": branch.parameter_name, "R": 1.0,
        "thickness": cfg.shell.thickness, "E_m": mat.E_m, "E_z": mat.E_z, "nu_zm": mat.nu_zm,
        "nu_mz": mat.nu_mz, "G": mat.G, "p_ci": p_ci, "p_c_stiff": p_stiff,
        "p_local": mat.p_local(cfg.shell.slenderness),
        "n_vertices": model.local.n_vertices_global, "n_triangles": model.local.n_cells_global,
        "n_dofs": model.n_dofs, "n_ranks": model.comm.tompi4py().size,
        "reference_volume": model.reference_volume, "setup_time_s": model.setup_time,
        "wall_time_s": wall, "limit_surface_radial_error": model.fit_error,
        "n_steps": int(sum(1 for p in branch.points if not p.is_event)) - 1,
    })
    if branch.events:
        first = branch.events[0]
        pc = first.point.observed["pressure"]
        attrs.update({"p_c": pc, "p_c_over_pci": pc / p_ci, "p_c_over_pc_stiff": pc / p_stiff,
                      "critical_kind": first.kind, "critical_multiplicity": first.multiplicity,
                      "critical_degree": events["degree"][0],
                      "critical_dV_over_V0": first.point.observed["dV_over_V0"]})
    else:
        attrs.update({"p_c": np.nan, "p_c_over_pci": np.nan, "p_c_over_pc_stiff": np.nan,
                      "critical_kind": "none"})
    attrs.update(provenance())
    ds.attrs.update({k: (list(v) if isinstance(v, tuple) else v) for k, v in attrs.items()
                     if v is not None})
    ds.attrs["stats_wall_time_s"] = float(ds.attrs.get("stats_wall_time_s", 0.0))
    ds.attrs["stats_resumed"] = int(branch.stats.get("resumed", 0))  # sessions after the first
    return ds


def format_run(ds) -> str:
    """Human summary of a ``run`` Dataset."""
    a = ds.attrs
    lines = [f"{a['control']} control, R/h = {a['shell_slenderness']:g}, lam = "
             f"{a['shell_lam']:g}, sigma = {a['imperfection_sigma']:g} (seed "
             f"{a['imperfection_seed']}), level {a['mesh_level']}, {a['n_dofs']} dofs on "
             f"{a['n_ranks']} rank(s)",
             f"  {a['n_steps']} steps, stopped: {a['stop_message']}; "
             f"{a['stats_newton_iterations']} Newton iterations, {a['stats_factorizations']} "
             f"factorisations, {a['wall_time_s']:.1f} s",
             f"  p/p_ci from {float(ds.pressure_over_pci.min()):.5f} to "
             f"{float(ds.pressure_over_pci.max()):.5f}, dV/V0 up to "
             f"{float(ds.dV_over_V0.max()):.5f}"]
    if ds.sizes.get("event", 0):
        lines.append(f"  {'event':<13} {'step':>5} {'p/p_ci':>10} {'dV/V0':>10} "
                     f"{'mult':>5} {'degree':>6} {'n_neg':>7}")
        for k in range(ds.sizes["event"]):
            lines.append(
                f"  {str(ds.event_kind.values[k]):<13} {int(ds.event_step[k]):5d} "
                f"{float(ds.event_pressure_over_pci[k]):10.6f} "
                f"{float(ds.event_dV_over_V0[k]):10.6f} {int(ds.event_multiplicity[k]):5d} "
                f"{int(ds.event_degree[k]):6d} "
                f"{int(ds.event_n_negative_before[k]):3d}->"
                f"{int(ds.event_n_negative_after[k]):<3d}")
    else:
        lines.append("  no event")
    if np.isfinite(a.get("p_c", np.nan)):
        lines.append(f"  p_c = {a['p_c']:.6e} E:  p_c/p_ci = {a['p_c_over_pci']:.6f}, "
                     f"p_c/p_c,stiff = {a['p_c_over_pc_stiff']:.6f} ({a['critical_kind']})")
    return "\n".join(lines)
