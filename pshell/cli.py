"""Command line: ``pshell run | diagram | energy | sweep | plot-pc | phase | gallery | solve |
buckle | info | demo``.

Single-dash options that pshell does not know (``-pshell_snes_rtol 1e-12``,
``-log_view``) go to PETSc.  Bad input ends with one line
``pshell: error: ...`` (printed by rank 0 only), exit code 2, no traceback
and no output file; a failed solve exits with code 3.  PETSc options are checked
before any work (:func:`pshell.petsc_options.check_petsc_options`): one that PETSc rejects,
or one under pshell's prefixes (``-pshell_``, ``-cont_``, ``-stab_``, ``-path_``)
that the command's solvers do not read, is bad input; any other option left
unused is reported by a warning at the end (as ``-options_left`` would).
The bad inputs and their messages are listed in docs/bad_inputs.md.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys

from pshell.errors import InputError, SolveError
from pshell.options import EIGENSOLVERS
from pshell.petsc_options import is_number

EXIT_INPUT, EXIT_SOLVE = 2, 3


def _rank() -> int:
    from mpi4py import MPI

    return MPI.COMM_WORLD.rank


def _say(msg: str, file=None) -> None:
    # the stream is looked up at the call (sys.stdout by default): a default bound at
    # import would keep whatever stream was current then (a closed pytest capture)
    if _rank() == 0:
        print(msg, file=file or sys.stdout, flush=True)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        _say(f"pshell: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_INPUT)


def split_petsc_args(argv: list[str], known_short: set[str]) -> tuple[list[str], list[str]]:
    """Separate PETSc options (single dash, not ours) and their values."""
    ours, petsc = [], []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if (tok.startswith("-") and not tok.startswith("--") and len(tok) > 2
                and not is_number(tok) and tok not in known_short):
            petsc.append(tok)
            if i + 1 < len(argv) and (not argv[i + 1].startswith("-") or is_number(argv[i + 1])):
                petsc.append(argv[i + 1])
                i += 1
        else:
            ours.append(tok)
        i += 1
    return ours, petsc


def _add_model_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("shell")
    g.add_argument("--slenderness", type=float, default=50.0, help="R/h (default 50)")
    g.add_argument("--lam", type=float, default=1.0, help="E_z/E_m (default 1)")
    g.add_argument("--nu", type=float, default=0.3, help="Poisson ratio (default 0.3)")
    g.add_argument("--poisson-rule", choices=("pressure", "volume"), default=None,
                   help="nu_zm = nu sqrt(lam) ('pressure') or max(nu_zm, nu_mz) = nu "
                        "('volume'); default follows the load control")
    g.add_argument("--fixed-modulus", choices=("meridional", "zonal", "geometric-mean"),
                   default="meridional", help="modulus held at E as lam varies")
    g.add_argument("--polar-axis", type=float, nargs=3, default=(0.0, 0.0, 1.0),
                   metavar=("X", "Y", "Z"))
    g.add_argument("--polar-cap", type=float, default=0.0, metavar="DEG",
                   help="half-angle of isotropic caps at the poles (0: none, the study)")
    g.add_argument("--area-barrier", type=float, default=0.0, metavar="J0",
                   help="area ratio below which the membrane law gets a barrier (0: none)")
    g = p.add_argument_group("mesh")
    g.add_argument("--mesh", choices=("icosphere", "sphere", "spheroid", "file"),
                   default="icosphere")
    g.add_argument("--level", type=int, default=4, help="icosphere level 0..7 (default 4)")
    g.add_argument("--mesh-size", type=float, default=0.1, help="gmsh target size")
    g.add_argument("--axes", type=float, nargs=2, default=(1.0, 1.0), metavar=("A", "C"),
                   help="spheroid semi-axes (equatorial, polar), rescaled to volume 4pi/3")
    g.add_argument("--mesh-file", default="", help="gmsh .msh file (with --mesh file)")
    g.add_argument("--quadrature", type=int, default=3, help="points per triangle: 1, 3, 6")
    g = p.add_argument_group("imperfection")
    g.add_argument("--sigma", type=float, default=0.0, help="log-normal modulus spread")
    g.add_argument("--seed", type=int, default=0)


def _add_output_args(p: argparse.ArgumentParser, shape_of: str) -> None:
    p.add_argument("-o", "--output", required=True, help="result Dataset (.nc)")
    p.add_argument("--shape", default=None,
                   help=f"ParaView file of {shape_of} (default: OUTPUT with .vtu)")


def _output_paths(args) -> tuple[str, str]:
    """The Dataset and shape paths, both checked before any work is done."""
    _check_output(args.output, ".nc")
    shape = args.shape or os.path.splitext(args.output)[0] + ".vtu"
    _check_output(shape, ".vtu")
    return args.output, shape


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pshell", description="Buckling of thin elastic shells.")
    parser.add_argument("-v", "--verbose", action="store_true")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("solve", help="static equilibrium under pressure or volume control")
    _add_model_args(p)
    load = p.add_mutually_exclusive_group(required=True)
    load.add_argument("--pressure", type=float,
                      help="external pressure in units of E (R = 1); negative = internal")
    load.add_argument("--pressure-ratio", type=float, help="external pressure as p / p_ci")
    load.add_argument("--volume-fraction", type=float,
                      help="removed volume fraction dV/V0 = (V0 - V)/V0 (volume control)")
    _add_output_args(p, "the deformed shape")
    p.set_defaults(func=cmd_solve)
    p = sub.add_parser("buckle", help="classical linear buckling under external pressure")
    _add_model_args(p)
    p.add_argument("--nev", type=int, default=40,
                   help="number of modes (extended to whole clusters; default 40)")
    p.add_argument("--cluster-tol", type=float, default=1e-3,
                   help="relative spread of a cluster of nearly equal pressures (default 1e-3)")
    p.add_argument("--eigensolver", choices=EIGENSOLVERS, default=EIGENSOLVERS[0],
                   help="block: block shift-and-invert Rayleigh-Ritz with the shift moved next "
                        "to the lowest pressure (default); krylovschur: SLEPc around p = 0")
    _add_output_args(p, "the modes")
    p.set_defaults(func=cmd_buckle)
    p = sub.add_parser("run", help="continuation of a shell described by a TOML config")
    p.add_argument("config", help="TOML file (sections shell, mesh, imperfection, load, "
                                  "continuation, output; see pshell.config)")
    p.add_argument("-o", "--output", default=None,
                   help="result Dataset (.nc; default: CONFIG with .nc)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config key (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--resume", action="store_true",
                   help="continue from OUT's checkpoint (OUT.ckpt.npz, written every "
                        "continuation.checkpoint_interval or collapse.checkpoint_interval "
                        "seconds) where there is one (else the run starts afresh)")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("diagram", help="bifurcation diagram of a run (no MPI needed)")
    p.add_argument("file", help="Dataset written by pshell run")
    p.add_argument("-x", default=None, help="per-step variable on the x axis (default: "
                                            "dV_over_V0 for volume control, "
                                            "max_deflection_over_h for pressure control)")
    p.add_argument("-y", default="pressure_over_pci",
                   help="per-step variable on the y axis (default pressure_over_pci)")
    p.add_argument("--branch", action="append", default=[], metavar="RUN.nc",
                   help="collapse runs: also draw this equilibrium branch (a volume-control "
                        "pshell run of the same shell; repeatable)")
    p.add_argument("--dV-max", type=float, default=None, metavar="X",
                   help="collapse runs: pressure panel up to dV/V0 = X")
    p.add_argument("-o", "--output", required=True, help="figure (.png, .pdf or .svg)")
    p.set_defaults(func=cmd_diagram)
    p = sub.add_parser("energy", help="U / (E h^5/2 R^1/2) of collapse runs on one plot "
                                      "(no MPI needed)")
    p.add_argument("files", nargs="+", help="collapse Datasets written by pshell run, or one "
                                            "merged sweep of collapse runs (OUT/sweep.nc)")
    p.add_argument("-o", "--output", required=True, help="figure (.png, .pdf or .svg)")
    p.add_argument("--sel", action="append", default=[], metavar="DIM=VALUE",
                   help="a sweep: keep the points with this value of a sweep axis "
                        "(repeatable); one curve per point left")
    p.set_defaults(func=cmd_energy)
    p = sub.add_parser("sweep", help="run or resume a sweep of runs (one mpiexec for all)")
    p.add_argument("spec", help="sweep TOML: base = \"run.toml\" and [axes] mapping "
                                "section.key to lists (see pshell.sweeps.spec)")
    p.add_argument("--ranks-per-run", type=int, default=1, metavar="K",
                   help="ranks of each run; the ranks form size/K groups running points "
                        "side by side (default 1)")
    p.add_argument("--resume", action="store_true",
                   help="run only the points that are missing or failed")
    p.add_argument("--out", default=None,
                   help="output folder (default: beside SPEC, named after it)")
    p.add_argument("--part", default=None, metavar="I/N",
                   help="run only the points with index I mod N (Slurm job arrays)")
    p.add_argument("--merge-only", action="store_true",
                   help="run nothing; merge the point files into OUT/sweep.nc")
    p.add_argument("--no-progress", action="store_true", help="no progress display")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("plot-pc", help="critical pressure against lam and R/h of a sweep")
    p.add_argument("files", nargs="+", help="merged sweep Dataset(s) (OUT/sweep.nc); "
                                            "several are combined over the same axes")
    p.add_argument("-o", "--output", required=True, help="figure (.png, .pdf or .svg)")
    p.add_argument("--sel", action="append", default=[], metavar="DIM=VALUE",
                   help="pick one value of another sweep axis (repeatable)")
    p.set_defaults(func=cmd_plot_pc)
    for name, what, func in (("phase", "phase diagram (final phase, ridge corners N) of a "
                                       "collapse sweep over lam and R/h", cmd_phase),
                             ("gallery", "final shapes of a collapse sweep on the lam x R/h "
                                         "grid", cmd_gallery)):
        p = sub.add_parser(name, help=f"{what} (no MPI needed)")
        p.add_argument("files", nargs="+", help="merged sweep(s) of collapse runs "
                       "(OUT/sweep.nc; the gallery reads the point files beside each); a "
                       "later sweep fills the points an earlier one has missing or failed")
        p.add_argument("-o", "--output", required=True, help="figure (.png, .pdf or .svg)")
        p.add_argument("--sel", action="append", default=[], metavar="DIM=VALUE",
                       help="pick one value of another sweep axis (repeatable)")
        p.set_defaults(func=func)
    p = sub.add_parser("info", help="summarise a result file")
    p.add_argument("file")
    p.set_defaults(func=cmd_info)
    p = sub.add_parser("demo", help="the README's demonstration")
    p.add_argument("--level", type=int, default=4)
    p.add_argument("--out", default="demo-out")
    p.set_defaults(func=cmd_demo)
    return parser


def _check_output(path: str, ext: str) -> None:
    """Reject an output path that cannot be written, before any work is done.

    Checked on rank 0 (the writer) and broadcast, so every rank stops alike.
    """
    from mpi4py import MPI

    err = None
    if MPI.COMM_WORLD.rank == 0:
        err = _output_problem(path, ext)
    err = MPI.COMM_WORLD.bcast(err, root=0)
    if err:
        raise InputError(err)


def _output_problem(path: str, ext: str) -> str | None:
    """Why ``path`` cannot be written (None: it can).

    Permissions are not enough to tell (root may write anywhere ``os.access`` says,
    but not in /proc): the folder is created and a probe file written in it, as the
    atomic writers of :mod:`pshell.io` will, and both are removed again.
    """
    import tempfile

    if not path.endswith(ext):
        return f"output file {path!r} must end in {ext}"
    if os.path.isdir(path):
        return f"output file {path!r} is a directory"
    folder = os.path.dirname(os.path.abspath(path))
    made = []
    probe = folder
    while not os.path.lexists(probe):
        made.append(probe)
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        return f"output folder {folder!r} cannot be created ({probe!r} is not a directory)"
    try:
        try:
            for sub in reversed(made):
                os.mkdir(sub)
        except OSError as exc:
            return f"output folder {folder!r} cannot be created ({exc.strerror or exc})"
        try:
            fd, tmp = tempfile.mkstemp(prefix=".tmp-probe-", suffix=ext, dir=folder)
            os.close(fd)
            os.unlink(tmp)
        except OSError as exc:
            return (f"output file {path!r} cannot be written in {folder!r} "
                    f"({exc.strerror or exc})")
    finally:
        for sub in made:
            try:
                os.rmdir(sub)
            except OSError:
                pass
    return None


def _check_petsc(args, job: str | None) -> None:
    """The PETSc options of the command line, checked for ``job`` (before any work)."""
    from pshell.petsc_options import check_petsc_options

    check_petsc_options(job, getattr(args, "petsc_args", []), args.command)


#: commands whose PETSc solvers are those of a job (the others run none)
SOLVER_COMMANDS = ("solve", "buckle", "run", "sweep", "demo")


def cmd_solve(args) -> int:
    from petsc4py import PETSc

    output, shape = _output_paths(args)
    rule = args.poisson_rule or ("volume" if args.volume_fraction is not None else "pressure")
    shell, mesh, imp = _model_options(args, rule)
    from pshell.jobs.static import LoadOptions, run_static

    pressure = args.pressure
    if args.pressure_ratio is not None:
        pressure = args.pressure_ratio * shell.material.p_classical(shell.slenderness)
    load = LoadOptions(pressure=pressure, dV_over_V0=args.volume_fraction)
    _check_petsc(args, "solve")
    ds, shape_data = run_static(shell, mesh, imp, load, PETSc.COMM_WORLD, shape_path=shape)
    if ds is not None:
        from pshell.io import write_results

        write_results(ds, output, shape_data, shape)
        _say(format_solve(ds))
    return 0


def _model_options(args, rule: str):
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions

    shell = ShellOptions(slenderness=args.slenderness, lam=args.lam, nu=args.nu,
                         poisson_rule=rule, fixed_modulus=args.fixed_modulus,
                         polar_axis=tuple(args.polar_axis), polar_cap=args.polar_cap,
                         area_barrier=args.area_barrier)
    mesh = MeshOptions(kind=args.mesh, level=args.level, size=args.mesh_size,
                       axes=tuple(args.axes), path=args.mesh_file, quadrature=args.quadrature)
    return shell, mesh, ImperfectionOptions(sigma=args.sigma, seed=args.seed)


def cmd_buckle(args) -> int:
    from petsc4py import PETSc

    output, shape = _output_paths(args)
    if not 1 <= args.nev <= 2000:
        raise InputError(f"--nev must be in 1..2000, got {args.nev}")
    if not 0 <= args.cluster_tol < 0.1:
        raise InputError(f"--cluster-tol must be in [0, 0.1), got {args.cluster_tol}")
    shell, mesh, imp = _model_options(args, args.poisson_rule or "pressure")
    _check_petsc(args, "buckle")
    from pshell.jobs.buckle import format_buckle, run_buckle

    ds, shape_data = run_buckle(shell, mesh, imp, args.nev, PETSc.COMM_WORLD,
                                cluster_tol=args.cluster_tol, method=args.eigensolver)
    if ds is not None:
        from pshell.io import write_results

        write_results(ds, output, shape_data, shape)
        _say(format_buckle(ds))
    return 0


def cmd_run(args) -> int:
    from petsc4py import PETSc

    from pshell.config import load_config

    cfg = load_config(args.config, args.set)
    output = args.output or os.path.splitext(args.config)[0] + ".nc"
    _check_output(output, ".nc")
    _check_petsc(args, "collapse" if cfg.control == "collapse" else "continuation")
    # the jobs (and their compiled kernels) only once the input is known to be good
    from pshell.jobs.checkpoint import checkpoint_path
    from pshell.jobs.checkpoint import remove as remove_checkpoint
    from pshell.jobs.run import format_run, run_continuation

    if cfg.control == "collapse":
        return _run_collapse(cfg, output, args)
    ckpt = checkpoint_path(output)
    progress = None if args.no_progress else _Progress(cfg)
    try:
        ds, shapes = run_continuation(cfg, PETSc.COMM_WORLD, progress=progress,
                                      checkpoint=ckpt, resume=args.resume)
    finally:
        if progress is not None:
            progress.close()
    if ds is not None:
        from pshell.io import write_run

        write_run(ds, output, shapes)
        _say(format_run(ds))
        _say(f"wrote {output}" + (f" and {len(shapes)} shape file(s)" if shapes else ""))
    remove_checkpoint(ckpt, PETSc.COMM_WORLD)  # the results are written: nothing to resume
    return 0


def _run_collapse(cfg, output: str, args) -> int:
    from petsc4py import PETSc

    from pshell.io import write_run
    from pshell.jobs.collapse import format_collapse, run_collapse

    bar = None
    show = not args.no_progress and _rank() == 0

    def progress(row, n_jumps):
        nonlocal bar
        if show and bar is None:  # made at the first step: nothing shows before the solve
            from tqdm import tqdm

            bar = tqdm(total=round(cfg.collapse.target * 1000), unit="‰ dV/V0",
                       file=sys.stderr, dynamic_ncols=True)
        if bar is not None:
            bar.n = min(round(row["dV_over_V0"] * 1000), bar.total)
            bar.set_postfix_str(f"dV/V0={row['dV_over_V0']:.4f} p/p_ci="
                                f"{row['pressure_over_pci']:.4f} n_neg={row['n_negative']} "
                                f"dimples={row['n_indentations']} jumps={n_jumps}",
                                refresh=False)
            bar.refresh()

    try:
        ds, shapes = run_collapse(cfg, PETSc.COMM_WORLD, output, resume=args.resume,
                                  progress=progress)
    finally:
        if bar is not None:
            bar.close()
    stopped = None
    if ds is not None:
        write_run(ds, output, shapes)
        _render_shapes(ds, output, shapes)
        _say(format_collapse(ds))
        _say(f"wrote {output} and {len(shapes)} shape file(s)")
        if not ds.attrs["finished"] and ds.attrs["stop_message"] != "max_steps reached":
            stopped = ds.attrs["stop_message"]
    stopped = PETSc.COMM_WORLD.tompi4py().bcast(stopped, root=0)
    if stopped:
        _say(f"pshell: collapse stopped before the target: {stopped} (the states so far are "
             f"in {output}; --resume retries from the last checkpoint)", file=sys.stderr)
        return EXIT_SOLVE
    return 0


def _render_shapes(ds, output: str, shapes) -> None:
    """PNG renders of the saved shapes beside the Dataset (colour: radial
    displacement / h)."""
    from pshell.plots.shapes import render_shape

    stem = os.path.splitext(output)[0]
    h = ds.attrs["thickness"]
    axis = tuple(ds.attrs["shell_polar_axis"])
    for label, shape in shapes:
        render_shape(shape["points"], shape["triangles"],
                     shape["point_data"]["radial_displacement"] / h, f"{stem}_{label}.png",
                     title=f"{label}: R/h = {ds.attrs['shell_slenderness']:g}, "
                           f"lam = {ds.attrs['shell_lam']:g}", axis=axis)


class _Progress:
    """Progress bar on rank 0: steps done, parameter, stability index, events."""

    def __init__(self, cfg):
        self.p_ci = cfg.shell.material.p_classical(cfg.shell.slenderness)
        self.total = cfg.continuation.max_steps
        self.bar = None  # made at the first point: nothing shows before the solve

    def __call__(self, point, branch) -> None:
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, unit="step", file=sys.stderr,
                            disable=_rank() != 0, dynamic_ncols=True)
        steps = sum(1 for p in branch.points if not p.is_event) - 1
        self.bar.n = steps
        self.bar.set_postfix_str(f"p/p_ci={point.observed['pressure'] / self.p_ci:.5f} "
                                 f"dV/V0={point.observed['dV_over_V0']:.5f} "
                                 f"n_neg={point.n_negative} events={len(branch.events)}",
                                 refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def cmd_energy(args) -> int:
    from pshell.plots.collapse import plot_energy_scaling
    from pshell.sweeps.merge import is_sweep

    _check_figure(args.output)
    datasets = [_load(f) for f in args.files]
    sweeps = [f for f, ds in zip(args.files, datasets, strict=True) if is_sweep(ds)]
    if sweeps and len(args.files) > 1:
        raise InputError(f"give one merged sweep alone ({sweeps[0]!r} is a sweep; "
                         f"{len(args.files)} files given)")
    if args.sel and not sweeps:
        raise InputError("--sel picks points of a merged sweep; the files are single runs")
    if sweeps:
        from pshell.plots.phase import check_collapse_sweep
        from pshell.sweeps.collapse import select_points

        check_collapse_sweep(datasets[0], args.files[0])
        datasets = [select_points(datasets[0], args.sel)]
    for f, ds in zip(args.files, datasets, strict=True):
        if not sweeps and ds.attrs.get("control") != "collapse":
            raise InputError(f"{f!r} is not a collapse run (load.control = \"collapse\")")
    _on_root(plot_energy_scaling, datasets, args.output)
    _say(f"wrote {args.output}")
    return 0


def _collapse_grid(args):
    """The collapse sweep(s) of ``args.files`` on the (R/h, lam) grid (checked)."""
    from pshell.plots.phase import check_collapse_sweep, combine_collapse_sweeps, grid

    _check_figure(args.output)
    datasets = [_load(f) for f in args.files]
    for f, ds in zip(args.files, datasets, strict=True):
        check_collapse_sweep(ds, f)
    return grid(combine_collapse_sweeps(datasets, args.files), args.sel)


def cmd_phase(args) -> int:
    from pshell.plots.phase import plot_phase

    ds = _collapse_grid(args)
    _on_root(plot_phase, ds, args.output)
    _say(f"wrote {args.output}")
    return 0


def cmd_gallery(args) -> int:
    from pshell.plots.phase import plot_gallery

    ds = _collapse_grid(args)
    _on_root(plot_gallery, ds, args.output, os.path.dirname(os.path.realpath(args.files[0])))
    _say(f"wrote {args.output}")
    return 0


def cmd_diagram(args) -> int:
    from pshell.plots.diagram import check_axes, default_x, plot_diagram

    _check_figure(args.output)
    ds = _load(args.file)
    if ds.attrs.get("control") == "collapse":
        from pshell.plots.collapse import check_collapse, plot_collapse

        check_collapse(ds)
        branches = [_load(f) for f in args.branch]
        for f, br in zip(args.branch, branches, strict=True):
            if br.attrs.get("control") != "volume" or "n_negative" not in br:
                raise InputError(f"{f!r} is not a volume-control run of pshell run "
                                 f"(--branch wants an equilibrium branch in dV/V0)")
        _on_root(plot_collapse, ds, args.output, branches=branches, dV_max=args.dV_max)
        _say(f"wrote {args.output}")
        return 0
    if args.branch:
        raise InputError("--branch goes with a collapse run (load.control = \"collapse\")")
    if "n_negative" not in ds or "step" not in ds.dims:
        raise InputError(f"{args.file!r} is not a run Dataset (written by pshell run)")
    args.x = args.x or default_x(ds)
    check_axes(ds, args.x, args.y)  # on every rank: only rank 0 draws
    _on_root(plot_diagram, ds, args.output, x=args.x, y=args.y)
    _say(f"wrote {args.output}")
    return 0


def _on_root(fn, *args, **kw):
    """``fn(*args, **kw)`` on rank 0 (None elsewhere); an InputError there is raised
    on every rank, so that all of them stop with exit code 2."""
    from mpi4py import MPI

    out, err = None, None
    if MPI.COMM_WORLD.rank == 0:
        try:
            out = fn(*args, **kw)
        except InputError as exc:
            err = str(exc)
    err = MPI.COMM_WORLD.bcast(err, root=0)
    if err is not None:
        raise InputError(err)
    return out


def _check_figure(path: str) -> None:
    """Reject a figure path that matplotlib will not write or that cannot be written."""
    _check_output(path, os.path.splitext(path)[1] or ".png")
    if os.path.splitext(path)[1] not in (".png", ".pdf", ".svg"):
        raise InputError(f"figure {path!r} must end in .png, .pdf or .svg")


def _load(path: str):
    if not os.path.isfile(path):
        raise InputError(f"file {path!r} does not exist" if not os.path.isdir(path)
                         else f"{path!r} is a directory, not a netCDF file")
    try:
        with open(path, "rb") as fh:
            magic = fh.read(8)
    except OSError as exc:
        raise InputError(f"file {path!r} cannot be read ({exc.strerror})") from None
    if not (magic[:3] == b"CDF" or magic == b"\x89HDF\r\n\x1a\n"):
        raise InputError(f"{path!r} is not a netCDF file (a Dataset written by pshell)")
    import xarray as xr

    try:
        return xr.load_dataset(path)
    except Exception as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise InputError(f"{path!r} is not a readable netCDF file ({first})") from None


def format_solve(ds) -> str:
    """Short human summary of a ``solve`` Dataset."""
    a = ds.attrs
    lines = [f"{a['control']} control, R/h = {a['shell_slenderness']:g}, "
             f"lam = {a['shell_lam']:g}, {a['n_dofs']} dofs on {a['n_ranks']} rank(s)",
             f"  p/p_ci = {float(ds.pressure_over_pci):.6g}   p = {float(ds.pressure):.6e}",
             f"  dV/V0 = {float(ds.dV_over_V0):.6e}   Newton its = {int(ds.newton_its)}",
             f"  w mean/min/max = {float(ds.w_mean):.6e} / {float(ds.w_min):.6e} / "
             f"{float(ds.w_max):.6e}",
             f"  U_membrane = {float(ds.energy_membrane):.6e}   U_bending = "
             f"{float(ds.energy_bending):.6e}",
             f"  aspect ratio (polar/equatorial) = {float(ds.aspect_ratio):.6f}"]
    return "\n".join(lines)


def cmd_sweep(args) -> int:
    from petsc4py import PETSc

    from pshell.sweeps.merge import format_sweep, write_merged
    from pshell.sweeps.run import run_sweep
    from pshell.sweeps.spec import load_sweep, parse_part

    if not os.path.isfile(args.spec):
        raise InputError(f"sweep spec {args.spec!r} does not exist")
    spec = load_sweep(args.spec)
    part = parse_part(args.part)
    out = args.out or spec.default_out()
    kind = "collapse" if spec.points[0].config.control == "collapse" else "continuation"
    _check_petsc(args, None if args.merge_only else kind)
    if args.merge_only:
        if not os.path.isdir(out):
            raise InputError(f"output folder {out!r} does not exist")
        ds = _on_root(write_merged, spec, out)
        if ds is not None:
            _say(format_sweep(ds))
        _say(f"wrote {os.path.join(out, 'sweep.nc')}")
        return 0
    progress = None if args.no_progress else _SweepProgress()
    try:
        ds, failed = run_sweep(spec, PETSc.COMM_WORLD, out, ranks_per_run=args.ranks_per_run,
                               resume=args.resume, part=part, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    if ds is not None:
        _say(format_sweep(ds))
        _say(f"wrote {os.path.join(out, 'sweep.nc')}")
    if failed:
        _say(f"pshell: {failed} point(s) failed (their errors: pshell info "
             f"{os.path.join(out, 'sweep.nc')}); --resume runs them again", file=sys.stderr)
        return EXIT_SOLVE
    return 0


class _SweepProgress:
    """Sweep progress on rank 0: a bar on a terminal, one line per change otherwise."""

    def __init__(self):
        self.tty = sys.stderr.isatty()
        self.bar, self.last = None, None

    def __call__(self, s) -> None:
        eta = "?" if math.isnan(s.eta_s) else _hms(s.eta_s)
        text = (f"done {s.done}, running {s.running}, failed {s.failed}, remaining "
                f"{s.remaining} (of {s.total}; {s.skipped} done before), ETA {eta}")
        if not self.tty:
            key = (s.done, s.failed, s.running)
            if key != self.last:
                print(f"[{_hms(s.elapsed_s)}] {text}", file=sys.stderr, flush=True)
            self.last = key
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=s.total - s.skipped, unit="run", file=sys.stderr,
                            dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}] "
                                       "{postfix}")
        self.bar.n = s.done + s.failed
        self.bar.set_postfix_str(text, refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _hms(seconds: float) -> str:
    m, sec = divmod(int(round(seconds)), 60)
    return f"{m // 60}:{m % 60:02d}:{sec:02d}"


def cmd_plot_pc(args) -> int:
    from pshell.plots.pc import plot_pc, select

    _check_figure(args.output)
    from pshell.sweeps.merge import combine_sweeps, is_sweep

    parts = []
    for path in args.files:
        part = _load(path)
        if not is_sweep(part):
            raise InputError(f"{path!r} is not a merged sweep (OUT/sweep.nc of pshell sweep)")
        if part.attrs.get("sweep_kind") == "collapse":
            raise InputError(f"{path!r} is a sweep of collapse runs: plot-pc draws critical "
                             f"pressures (pshell phase, gallery and energy draw collapses)")
        parts.append(part)
    try:
        ds = combine_sweeps(parts)
    except ValueError as exc:
        raise InputError(str(exc).splitlines()[0]) from None
    ds = select(ds, args.sel)
    _on_root(plot_pc, ds, args.output)
    _say(f"wrote {args.output}")
    return 0


def cmd_info(args) -> int:
    ds = _load(args.file)
    from pshell.sweeps.merge import format_sweep, is_sweep

    if is_sweep(ds):
        _say(format_sweep(ds))
    elif ds.attrs.get("control") == "collapse":
        from pshell.jobs.collapse import format_collapse

        _say(format_collapse(ds))
    elif ds.attrs.get("partial") == 1 and "dV_over_V0" in ds:
        from pshell.jobs.collapse import format_partial

        _say(format_partial(ds))
    elif "n_negative" in ds and "step" in ds.dims:
        from pshell.jobs.run import format_run

        _say(format_run(ds))
    elif "control" in ds.attrs and "w_mean" in ds:
        _say(format_solve(ds))
    elif "mode" in ds.dims and "degree" in ds:
        from pshell.jobs.buckle import format_buckle

        _say(format_buckle(ds))
    elif "pshell_version" in ds.attrs:
        _say(str(ds))
    else:
        raise InputError(f"{args.file!r} is not a result of pshell (a Dataset of pshell "
                         f"solve, buckle, run or sweep)")
    return 0


def cmd_demo(args) -> int:
    from pshell.demo import run_demo

    _check_petsc(args, "continuation")
    run_demo(level=args.level, out=args.out, say=_say)
    return 0


def _no_colorama_reset() -> None:
    """numba initialises colorama, whose exit hook writes a terminal reset code
    to stdout on every rank; keep the output clean (nothing is coloured)."""
    try:
        import colorama.initialise
    except ImportError:
        return
    colorama.initialise.atexit_done = True


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    _no_colorama_reset()
    ours, petsc_args = split_petsc_args(argv, known_short={"-o", "-h", "-v"})
    parser = build_parser()
    args = parser.parse_args(ours)
    import petsc4py

    petsc4py.init([sys.argv[0]] + petsc_args)
    # PETSc's handler turns a closed pipe (``pshell info X | head``) into an error report
    # and MPI_Abort; a command-line tool just stops there
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    if _rank() == 0:
        logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                            format="%(name)s: %(message)s")
    else:
        logging.disable(logging.CRITICAL)  # one reporter: warnings come from rank 0 only
    args.petsc_args = petsc_args
    try:
        if args.command not in SOLVER_COMMANDS:
            _check_petsc(args, None)
        rc = int(args.func(args) or 0)
    except InputError as err:
        _say(f"pshell: error: {err}", file=sys.stderr)
        return EXIT_INPUT
    except SolveError as err:
        _say(f"pshell: solve failed: {err}", file=sys.stderr)
        rc = EXIT_SOLVE
    except OSError as err:
        # pshell's files are read collectively or written by rank 0: rank 0 reports
        _say(f"pshell: error: {err.filename or ''}: {err.strerror or err}", file=sys.stderr)
        return EXIT_INPUT
    _warn_left(petsc_args)
    return rc


def _warn_left(petsc_args: list[str]) -> None:
    """One warning line for the PETSc options that nothing read (``-options_left``)."""
    from pshell.petsc_options import left_options

    left = left_options(petsc_args)
    if left:
        _say(f"pshell: warning: PETSc option{'s' if len(left) > 1 else ''} "
             f"{', '.join('-' + n for n in left)} never used", file=sys.stderr)


def entry() -> None:
    """Console-script entry point."""
    raise SystemExit(main())
