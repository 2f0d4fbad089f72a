"""Run configuration: a TOML file validated completely before anything runs.

Sections and keys (every key optional; unknown sections or keys are errors)::

    [shell]          slenderness = 50.0      R/h (R = 1), in [5, 10000]
                     lam = 1.0               E_z / E_m, in [0.01, 100]
                     nu = 0.3                Poisson ratio
                     poisson_rule = "auto"   "pressure" (nu_zm = nu sqrt(lam)),
                                             "volume" (max(nu_zm, nu_mz) = nu) or
                                             "auto" (follows load.control)
                     fixed_modulus = "meridional"   or "zonal", "geometric-mean"
                     polar_axis = [0, 0, 1]  axis of the orthotropy frame
                     polar_cap = 0.0         half-angle (degrees, 0..30) of isotropic
                                             caps at its poles (0: none, the study)
                     area_barrier = 0.0      area ratio J0 (0.1..0.95) below which the
                                             membrane law gets a barrier (0: none)
    [mesh]           kind = "icosphere"      or "sphere", "spheroid", "file"
                     level = 4               icosphere level 0..7
                     size = 0.1              gmsh target size (sphere, spheroid)
                     axes = [1, 1]           spheroid semi-axes (equatorial, polar)
                     path = ""               gmsh .msh file (kind = "file"),
                                             relative to the config file
                     quadrature = 3          points per triangle: 1, 3 or 6
    [imperfection]   sigma = 0.0             log-normal spread of element moduli
                     seed = 0                random seed (non-negative integer)
    [load]           control = "pressure"    or "volume" (fluid removed from inside)
    [continuation]   max_steps = 60          continuation steps
                     max_events = 1          stop after this many events (0: none)
                     max_pressure_ratio = 2.0   pressure control: stop when
                                             |p| / p_ci exceeds it
                     max_dV_over_V0 = 0.2    volume control: stop when |dV/V0|
                                             exceeds it
                     target = ""             stop when this observable crosses
                     target_value = nan      the value: one of pshell.problems.
                                             controls.OBSERVABLES (e.g. "dV_over_V0",
                                             "pressure", "w_min")
                     checkpoint_interval = 120.0   seconds between the checkpoints
                                             of pshell run (0: at every step;
                                             pshell.jobs.run); not in the config
                                             hash (it changes no result)
                     ds = 0.05, ds_min = 1e-5, ds_max = 0.1   steps in the
                                             weighted arc length (RMS displacement
                                             / h, p / p_ci, dV / (V0 h / R))
                     n_eigenvalues = 3       eigenvalues of the tangent nearest 0
                                             stored per step
                     chord_rate = 0.5        keep a factorisation in the corrector
                                             while corrections shrink by this
                                             factor (0: full Newton)
                     and every other field of continuation.ContinuationOptions:
                     predictor, newton_max_it, newton_target_it, newton_stol,
                     min_cos, max_correction, max_index_jump, ds_event,
                     locate_tol, locate_max_it, cluster_tol, n_event_modes
    [collapse]       (load.control = "collapse": the stable volume-controlled path,
                     pshell.jobs.collapse)
                     target = 0.9            final dV/V0, in (0, 0.99]
                     step = 0.002, step_min = 1e-4, step_max = 0.02   volume steps
                                             in dV/V0 (first, smallest, largest)
                     restart_step = 0.001    first step after a jump
                     grow = 1.6              step growth after an easy step
                     newton_max_it = 12, newton_target_it = 4, newton_stol = 1e-8
                     predictor = "tangent"   the branch tangent with the Hermite
                                             term, or "secant" (continuation.
                                             stable_path)
                     corrector = "newton_krylov"   Newton with GMRES preconditioned
                                             by the factorisation in hand, or
                                             "chord" (continuation.stable_path)
                     krylov_max_it = 30      GMRES iterations before a new
                                             factorisation (newton_krylov)
                     chord_rate = 0.5        keep the factorisation while corrections
                                             shrink by this factor (0: full Newton;
                                             chord)
                     carry_max_it = 16       chord iterations with the previous
                                             state's factorisation before a new one
                                             (0: none; chord)
                     max_correction = 2.0    largest corrector move (RMS / h)
                     jump_method = "trust_region"   or "pseudo_transient"
                     kick = 0.05             kick along the unstable mode (RMS / h)
                     descent_max_it = 400    factorisations of one jump at most
                     contact = true          self-contact penalty on/off
                     contact_stiffness = 1000.0, contact_range = 2.0,
                     contact_exclusion = 4.0, contact_margin = 0.5
                                             (pshell.options.ContactOptions)
                     save_at = [0.1, 0.3, 0.6, 0.9]   dV/V0 of the saved shapes
                                             (increasing, in (0, target])
                     checkpoint_interval = 120.0   seconds between checkpoints
                     max_steps = 5000        accepted volume steps at most
                     gap_check_every = 1     brute-force gap check every n steps
    [output]         shapes = "events"       ParaView files of the shape at the
                                             events, at "all" steps, or "none"

``--set section.key=value`` overrides a key (the value is read as TOML, and as
a plain string if that fails).
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, fields, replace

from continuation import ContinuationOptions, OptionsError
from continuation.stable_path import StablePathOptions
from pshell.errors import InputError
from pshell.options import ContactOptions, ImperfectionOptions, MeshOptions, ShellOptions

CONT_FIELDS = {f.name for f in fields(ContinuationOptions)} - {
    "mu_min", "mu_max", "direction", "target_name", "target_value", "detect_events"}

#: pshell's own defaults for the continuation of shells (others: the dataclass's)
CONT_DEFAULTS = {"max_steps": 60, "max_events": 1, "ds": 0.05, "ds_min": 1e-5,
                 "ds_max": 0.1, "n_eigenvalues": 3, "chord_rate": 0.5}

SCHEMA: dict[str, dict[str, object]] = {
    "shell": {"slenderness": 50.0, "lam": 1.0, "nu": 0.3, "poisson_rule": "auto",
              "fixed_modulus": "meridional", "polar_axis": [0.0, 0.0, 1.0],
              "polar_cap": 0.0, "area_barrier": 0.0},
    "mesh": {"kind": "icosphere", "level": 4, "size": 0.1, "axes": [1.0, 1.0], "path": "",
             "quadrature": 3},
    "imperfection": {"sigma": 0.0, "seed": 0},
    "load": {"control": "pressure"},
    "continuation": {**{k: getattr(ContinuationOptions(), k) for k in sorted(CONT_FIELDS)},
                     **CONT_DEFAULTS, "max_pressure_ratio": 2.0, "max_dV_over_V0": 0.2,
                     "target": "", "target_value": math.nan, "checkpoint_interval": 120.0},
    "collapse": {"target": 0.9, "step": 0.002, "step_min": 1e-4, "step_max": 0.02,
                 "restart_step": 0.001, "grow": 1.6, "newton_max_it": 12,
                 "newton_target_it": 4, "newton_stol": 1e-8, "predictor": "tangent",
                 "corrector": "newton_krylov",
                 "krylov_max_it": 30, "chord_rate": 0.5, "carry_max_it": 16, "max_correction": 2.0,
                 "jump_method": "trust_region", "kick": 0.05, "descent_max_it": 400,
                 "contact": True, "contact_stiffness": 1000.0, "contact_range": 2.0,
                 "contact_exclusion": 4.0, "contact_margin": 0.5,
                 "save_at": (0.1, 0.3, 0.6, 0.9), "checkpoint_interval": 120.0,
                 "max_steps": 5000, "gap_check_every": 1},
    "output": {"shapes": "events"},
}

#: keys that change no result (how often a checkpoint is written): left out of the config
#: hashes of checkpoints and sweep points, so that a run may be resumed with another value
#: (and the hashes of configs written before the key existed stay as they were)
UNHASHED = {("continuation", "checkpoint_interval")}
#: keys added after configs were first hashed, with the value that reproduces what came
#: before them: at that value they are left out of the hash, so that the checkpoints and
#: finished sweep points of older configs keep their hashes (the code version that made a
#: result is recorded by its provenance, not by the hash)
LATER_KEYS = {("continuation", "eig_step_factor"): 2.0,
              ("collapse", "corrector"): "chord", ("collapse", "krylov_max_it"): 30,
              ("collapse", "predictor"): "secant", ("shell", "polar_cap"): 0.0,
              ("shell", "area_barrier"): 0.0}

SHAPES = ("events", "all", "none")
#: documented ranges of the shell (module docstring): R/h and the degree of orthotropy
SLENDERNESS_RANGE = (5.0, 10000.0)
LAM_RANGE = (0.01, 100.0)
CONTROLS = ("pressure", "volume", "collapse")


@dataclass(frozen=True)
class RunConfig:
    """A validated run: model options, control, continuation and output."""

    shell: ShellOptions
    mesh: MeshOptions
    imperfection: ImperfectionOptions
    control: str
    continuation: ContinuationOptions
    collapse: CollapseConfig
    max_pressure_ratio: float
    max_dV_over_V0: float
    shapes: str
    table: dict  # the complete key table, for the Dataset's attributes
    checkpoint_interval: float = 120.0  # seconds between checkpoints of pshell run


def _show(value) -> str:
    """A value as TOML spells it (``true``, not ``True``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return repr(value)


def _typed(section: str, key: str, value, default):
    """``value`` checked against the type of ``default``."""
    where = f"{section}.{key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{where} must be true or false, got {_show(value)}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where} must be an integer, got {_show(value)}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"{where} must be a number, got {_show(value)}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(f"{where} must be a string, got {_show(value)}")
        return value
    if isinstance(default, tuple):  # a list of any length
        if (not isinstance(value, list) or not value
                or not all(isinstance(v, int | float) and not isinstance(v, bool)
                           for v in value)):
            raise InputError(f"{where} must be a non-empty list of numbers, got {_show(value)}")
        return [float(v) for v in value]
    if isinstance(default, list):
        if (not isinstance(value, list) or len(value) != len(default)
                or not all(isinstance(v, int | float) and not isinstance(v, bool)
                           for v in value)):
            raise InputError(f"{where} must be a list of {len(default)} numbers, "
                             f"got {_show(value)}")
        return [float(v) for v in value]
    raise AssertionError(where)


def hashed_table(table: dict) -> dict:
    """The key table without the :data:`UNHASHED` keys and the :data:`LATER_KEYS` at
    their values (what a config hash covers)."""
    def kept(s, k, v):
        return (s, k) not in UNHASHED and not (
            (s, k) in LATER_KEYS and v == LATER_KEYS[(s, k)])

    return {s: {k: v for k, v in keys.items() if kept(s, k, v)} for s, keys in table.items()}


def parse_override(text: str) -> tuple[str, str, object]:
    """``section.key=value`` -> ``(section, key, value)``."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise InputError(f"--set expects section.key=value, got {text!r}")
    name, raw = text.split("=", 1)
    section, key = name.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return section, key, value


def read_table(path: str) -> dict:
    """The TOML file as a dict (one-line errors for missing/unreadable files)."""
    if not os.path.isfile(path):
        raise InputError(f"config file {path!r} does not exist")
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"config file {path!r} is not valid TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"config file {path!r} is not UTF-8 text (byte {exc.start}: "
                         f"{exc.reason}); TOML files must be UTF-8") from None
    except OSError as exc:
        raise InputError(f"config file {path!r} cannot be read ({exc.strerror})") from None


def check_key(section: str, key: str | None = None) -> None:
    """Raise InputError unless ``[section]`` (and ``section.key``) is in :data:`SCHEMA`."""
    if section not in SCHEMA:
        raise InputError(f"unknown config section [{section}] (allowed: "
                         f"{', '.join(SCHEMA)})")
    if key is not None and key not in SCHEMA[section]:
        raise InputError(f"unknown key {section}.{key} (allowed: "
                         f"{', '.join(sorted(SCHEMA[section]))})")


def merge(table: dict, overrides=()) -> dict:
    """Defaults, the file's table and the overrides, checked key by key."""
    full = {s: dict(keys) for s, keys in SCHEMA.items()}
    items = []
    for section, keys in table.items():
        check_key(section)
        if not isinstance(keys, dict):
            raise InputError(f"config entry {section!r} must be a [section]")
        items += [(section, k, v) for k, v in keys.items()]
    items += list(overrides)
    for section, key, value in items:
        check_key(section, key)
        full[section][key] = _typed(section, key, value, SCHEMA[section][key])
    return full


def build_config(table: dict, overrides=(), base_dir: str = ".") -> RunConfig:
    """Validate a complete table into a :class:`RunConfig` (raises InputError)."""
    t = merge(table, overrides)
    s, m, i, load, c = (t[k] for k in ("shell", "mesh", "imperfection", "load",
                                       "continuation"))
    if load["control"] not in CONTROLS:
        raise InputError(f"load.control must be one of {CONTROLS}, got {load['control']!r}")
    for key, (low, high), what in (("slenderness", SLENDERNESS_RANGE, "R/h"),
                                   ("lam", LAM_RANGE, "E_z/E_m")):
        if not (math.isfinite(s[key]) and low <= s[key] <= high):
            raise InputError(f"shell.{key} ({what}) must be in [{low:g}, {high:g}], "
                             f"got {s[key]:g}")
    rule = s["poisson_rule"]
    if rule == "auto":
        rule = "pressure" if load["control"] == "pressure" else "volume"
    if rule not in ("pressure", "volume"):
        raise InputError(f"shell.poisson_rule must be 'auto', 'pressure' or 'volume', "
                         f"got {s['poisson_rule']!r}")
    shell = ShellOptions(slenderness=s["slenderness"], lam=s["lam"], nu=s["nu"],
                         poisson_rule=rule, fixed_modulus=s["fixed_modulus"],
                         polar_axis=tuple(s["polar_axis"]), polar_cap=s["polar_cap"],
                         area_barrier=s["area_barrier"])
    path = m["path"]
    if path and not os.path.isabs(path):
        path = os.path.join(base_dir, path)
    if m["kind"] == "file" and path and not os.path.isfile(path):
        raise InputError(f"mesh file {path!r} does not exist (mesh.path, relative to the "
                         f"config file)")
    mesh = MeshOptions(kind=m["kind"], level=m["level"], size=m["size"], axes=tuple(m["axes"]),
                       path=path, quadrature=m["quadrature"])
    imp = ImperfectionOptions(sigma=i["sigma"], seed=i["seed"])
    for key in ("max_pressure_ratio", "max_dV_over_V0"):
        if not (math.isfinite(c[key]) and c[key] > 0):
            raise InputError(f"continuation.{key} must be a positive number, got {c[key]!r}")
    if c["max_dV_over_V0"] >= 1:
        raise InputError(f"continuation.max_dV_over_V0 must be below 1, got "
                         f"{c['max_dV_over_V0']!r}")
    if not (math.isfinite(c["checkpoint_interval"]) and c["checkpoint_interval"] >= 0):
        raise InputError(f"continuation.checkpoint_interval must be a number of seconds >= 0, "
                         f"got {c['checkpoint_interval']!r}")
    if t["output"]["shapes"] not in SHAPES:
        raise InputError(f"output.shapes must be one of {SHAPES}, got "
                         f"{t['output']['shapes']!r}")
    _check_target(c)
    try:
        cont = ContinuationOptions(**{k: c[k] for k in CONT_FIELDS},
                                   target_name=c["target"], target_value=c["target_value"])
    except OptionsError as exc:
        raise InputError(str(exc)) from None
    return RunConfig(shell=shell, mesh=mesh, imperfection=imp, control=load["control"],
                     continuation=cont, collapse=collapse_config(t["collapse"]),
                     max_pressure_ratio=c["max_pressure_ratio"],
                     max_dV_over_V0=c["max_dV_over_V0"], shapes=t["output"]["shapes"],
                     table=t, checkpoint_interval=c["checkpoint_interval"])


def _check_target(c: dict) -> None:
    """``continuation.target`` must name an observable of the shell problems."""
    if c["target"]:
        from pshell.problems.controls import OBSERVABLES

        if c["target"] not in OBSERVABLES:
            raise InputError(f"continuation.target must be one of "
                             f"{', '.join(OBSERVABLES)}, got {c['target']!r}")
    if not c["target"] and not math.isnan(c["target_value"]):
        raise InputError(f"continuation.target_value = {c['target_value']:g} needs "
                         f"continuation.target (the observable that stops the run)")


@dataclass(frozen=True)
class CollapseConfig:
    """The ``[collapse]`` section, validated: the driver's and contact options
    (ΔV/V0 steps, converted to volumes by the job) and the job's own keys."""

    target: float
    path: StablePathOptions     # steps in units of dV/V0 (the job scales them by V0)
    contact: ContactOptions
    save_at: tuple[float, ...]
    checkpoint_interval: float
    gap_check_every: int


def collapse_config(c: dict) -> CollapseConfig:
    """Validate the ``[collapse]`` keys (raises InputError)."""
    if not (isinstance(c["target"], float) and 0.0 < c["target"] <= 0.99):
        raise InputError(f"collapse.target must be in (0, 0.99], got {c['target']!r}")
    save = tuple(c["save_at"])
    if any(b <= a for a, b in zip(save, save[1:], strict=False)):
        raise InputError(f"collapse.save_at must be increasing, got {_show(list(save))}")
    if any(not 0.0 < v <= c["target"] for v in save):
        raise InputError(f"collapse.save_at values must be in (0, target = {c['target']:g}], "
                         f"got {list(c['save_at'])!r}")
    if not (math.isfinite(c["checkpoint_interval"]) and c["checkpoint_interval"] > 0):
        raise InputError(f"collapse.checkpoint_interval must be a positive number of seconds, "
                         f"got {c['checkpoint_interval']!r}")
    if c["gap_check_every"] < 1:
        raise InputError(f"collapse.gap_check_every must be an integer >= 1, got "
                         f"{c['gap_check_every']!r}")
    try:
        path = StablePathOptions(
            dmu=c["step"], dmu_min=c["step_min"], dmu_max=c["step_max"], grow=c["grow"],
            newton_max_it=c["newton_max_it"], newton_target_it=c["newton_target_it"],
            newton_stol=c["newton_stol"], predictor=c["predictor"], corrector=c["corrector"],
            krylov_max_it=c["krylov_max_it"], chord_rate=c["chord_rate"],
            carry_max_it=c["carry_max_it"], max_correction=c["max_correction"], kick=c["kick"],
            descent_max_it=c["descent_max_it"], jump_method=c["jump_method"],
            restart_dmu=c["restart_step"], max_steps=c["max_steps"])
    except OptionsError as exc:
        raise InputError(str(exc).replace("dmu", "step")) from None
    contact = ContactOptions(enabled=c["contact"], stiffness=c["contact_stiffness"],
                             range_factor=c["contact_range"],
                             exclusion=c["contact_exclusion"], margin=c["contact_margin"])
    return CollapseConfig(target=c["target"], path=path, contact=contact, save_at=save,
                          checkpoint_interval=c["checkpoint_interval"],
                          gap_check_every=c["gap_check_every"])


def load_config(path: str, overrides: list[str] = ()) -> RunConfig:
    """Read, merge and validate a config file with ``--set`` overrides."""
    table = read_table(path)
    return build_config(table, [parse_override(o) for o in overrides],
                        base_dir=os.path.dirname(os.path.abspath(path)))


def with_bounds(cfg: RunConfig, p_ci: float, V0: float) -> ContinuationOptions:
    """The continuation options with the parameter bounds and direction of the
    control (pressure from 0 upward; volume from V0 downward)."""
    if cfg.control == "pressure":
        r = cfg.max_pressure_ratio * p_ci
        return replace(cfg.continuation, mu_min=-r, mu_max=r, direction=1)
    d = cfg.max_dV_over_V0 * V0
    return replace(cfg.continuation, mu_min=V0 - d, mu_max=V0 + d, direction=-1)
