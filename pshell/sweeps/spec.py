"""Sweep specification: a base run config and axes whose Cartesian product is run.

A spec is a TOML file::

    base = "run.toml"          # a config as for ``pshell run`` (relative to the spec);
                               # optional: without it every key has its default
    [axes]                     # dotted config keys -> lists of values
    "shell.lam" = [0.5, 1, 2]
    "shell.slenderness" = [30, 50]
    "imperfection.seed" = [0, 1]

    [set]                      # optional: keys fixed for the whole sweep, on top of base
    "mesh.level" = 4

Keys may be quoted (``"shell.lam" = ...``) or not (TOML then reads a nested table, which
is flattened).  A relative ``mesh.path`` is relative to the base config's folder (the
spec's without a base).  Every point's config is built and validated
(:func:`pshell.config.build_config`)
when the spec is read, so an unknown key, an empty axis, a repeated value or a
value a run would reject ends the sweep before any point runs.  Axis values
must be scalars (numbers, strings, booleans); list-valued keys such as
``mesh.axes`` cannot be swept.

The points are numbered in C order of the product (the last axis varies
fastest).  Each point is identified on disk by its axis values (its *slug*,
e.g. ``lam0.5_slenderness30_seed1``) and by a hash of its complete config
table, so a result computed for another base config is never mistaken for
the current one.

A sweep is of one kind: collapse runs (``load.control = "collapse"``,
merged by :mod:`pshell.sweeps.collapse`) or continuation runs to their first
events (the critical-pressure sweeps of :mod:`pshell.sweeps.merge`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
from dataclasses import dataclass

from pshell.config import SCHEMA, RunConfig, build_config, check_key, hashed_table, read_table
from pshell.errors import InputError

SPEC_KEYS = ("base", "axes", "set")


@dataclass(frozen=True)
class Axis:
    """One sweep axis: the config key, the Dataset dimension name and its values."""

    key: str  # "section.key"
    name: str  # dimension name in the merged Dataset (the key without its section)
    values: tuple


@dataclass(frozen=True)
class SweepPoint:
    """One point of the product: its index, axis values, slug and config."""

    index: int
    values: tuple
    slug: str
    config: RunConfig
    config_hash: str


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: axes, fixed keys and every point's config."""

    path: str
    name: str
    base_path: str
    axes: tuple[Axis, ...]
    fixed: tuple[tuple[str, object], ...]
    points: tuple[SweepPoint, ...]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)

    @property
    def kind(self) -> str:
        """``"collapse"`` when the points are collapse runs (``load.control =
        "collapse"``), else ``"critical_pressure"`` (continuation to the first
        events); :func:`load_sweep` refuses a sweep that mixes them."""
        return "collapse" if self.points[0].config.control == "collapse" else \
            "critical_pressure"

    @property
    def spec_hash(self) -> str:
        """Hash of every point's config (equal specs give equal hashes)."""
        return _hash([p.config_hash for p in self.points])

    def default_out(self) -> str:
        """The output folder beside the spec, named after it."""
        return os.path.join(os.path.dirname(os.path.abspath(self.path)), self.name)


def _hash(obj) -> str:
    text = json.dumps(obj, sort_keys=True, default=repr, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _split_key(key: str, where: str) -> tuple[str, str]:
    if not isinstance(key, str) or key.count(".") != 1:
        raise InputError(f"{where} key {key!r} must be 'section.key' (e.g. 'shell.lam')")
    section, name = key.split(".")
    try:
        check_key(section, name)
    except InputError as exc:
        raise InputError(f"{where} key {key!r}: {exc}") from None
    return section, name


def _slug_part(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.12g}"
    return re.sub(r"[^A-Za-z0-9.+-]", "-", str(value))


def _flatten(table, where: str) -> dict:
    """``{"shell": {"lam": v}}`` (TOML's reading of an unquoted ``shell.lam = v``) and
    ``{"shell.lam": v}`` both -> ``{"shell.lam": v}``."""
    if not isinstance(table, dict):
        raise InputError(f"{where} must be a table of 'section.key' = value entries")
    flat = {}
    for key, value in table.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                if isinstance(v, dict):
                    raise InputError(f"{where}: key {key}.{sub} is nested too deeply "
                                     f"(allowed: 'section.key')")
                flat[f"{key}.{sub}"] = v
        else:
            flat[key] = value
    return flat


def _axes(table, where: str) -> list[Axis]:
    table = _flatten(table, f"{where}: [axes]")
    if not table:
        raise InputError(f"{where}: [axes] must be a table of at least one 'section.key' = "
                         f"[values] entry")
    axes = []
    for key, values in table.items():
        section, name = _split_key(key, f"{where}: axis")
        if isinstance(SCHEMA[section][name], list):
            raise InputError(f"{where}: axis {key!r} is list-valued and cannot be swept "
                             f"(allowed: scalar keys)")
        if not isinstance(values, list):
            raise InputError(f"{where}: axis {key!r} must be a list of values, got {values!r}")
        if not values:
            raise InputError(f"{where}: axis {key!r} is empty (give at least one value)")
        for v in values:
            if isinstance(v, dict | list):
                raise InputError(f"{where}: axis {key!r} has a non-scalar value {v!r}")
            if isinstance(v, float) and not math.isfinite(v):
                raise InputError(f"{where}: axis {key!r} has a non-finite value {v!r}")
        if isinstance(SCHEMA[section][name], float):
            if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
                values = [float(v) for v in values]
        parts = [_slug_part(v) for v in values]
        if len(set(parts)) != len(parts):
            raise InputError(f"{where}: axis {key!r} repeats a value ({values!r})")
        axes.append(Axis(key=key, name=name, values=tuple(values)))
    names = [a.name for a in axes]
    return [a if names.count(a.name) == 1 else
            Axis(key=a.key, name=a.key.replace(".", "_"), values=a.values) for a in axes]


def load_sweep(path: str) -> SweepSpec:
    """Read and validate a sweep spec and every point's config.

    Parameters
    ----------
    path : str
        The spec's TOML file.

    Returns
    -------
    SweepSpec
        Axes, fixed keys and the points in C order of the product.

    Raises
    ------
    InputError
        With one line naming what was wrong and what is allowed.
    """
    where = f"sweep spec {path!r}"
    spec = read_table(path)
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise InputError(f"{where}: unknown entry {unknown[0]!r} (allowed: "
                         f"{', '.join(SPEC_KEYS)})")
    if "axes" not in spec:
        raise InputError(f"{where} has no [axes] table (dotted config keys -> lists)")
    spec_dir = os.path.dirname(os.path.abspath(path))
    base_path, base = "", {}
    if "base" in spec:
        if not isinstance(spec["base"], str) or not spec["base"]:
            raise InputError(f"{where}: base must be the path of a run config, got "
                             f"{spec['base']!r}")
        base_path = os.path.normpath(os.path.join(spec_dir, spec["base"]))
        base = read_table(base_path)
    fixed_table = _flatten(spec.get("set", {}), f"{where}: [set]")
    fixed = [(*_split_key(k, f"{where}: set"), v) for k, v in fixed_table.items()]
    axes = _axes(spec["axes"], where)
    both = sorted(set(fixed_table) & {a.key for a in axes})
    if both:
        raise InputError(f"{where}: {both[0]!r} is both in [set] and in [axes] (give it once)")
    base_dir = os.path.dirname(base_path) if base_path else spec_dir
    try:
        build_config(base, fixed, base_dir=base_dir)
    except InputError as exc:
        raise InputError(f"{where}: base config{' ' + repr(base_path) if base_path else ''}"
                         f" with [set]: {exc}") from None
    points = []
    for index, values in enumerate(itertools.product(*(a.values for a in axes))):
        overrides = fixed + [(*a.key.split("."), v) for a, v in zip(axes, values, strict=True)]
        try:
            cfg = build_config(base, overrides, base_dir=base_dir)
        except InputError as exc:
            at = ", ".join(f"{a.key} = {v!r}" for a, v in zip(axes, values, strict=True))
            raise InputError(f"{where}: point {at}: {exc}") from None
        slug = "_".join(f"{a.name}{_slug_part(v)}" for a, v in zip(axes, values, strict=True))
        points.append(SweepPoint(index=index, values=tuple(values), slug=slug, config=cfg,
                                 config_hash=_hash(hashed_table(cfg.table))))
    collapse = {p.config.control == "collapse" for p in points}
    if len(collapse) > 1:
        raise InputError(f"{where}: the points mix collapse runs (load.control = "
                         f"\"collapse\") with continuation runs; a sweep is of one kind")
    name = os.path.splitext(os.path.basename(path))[0]
    return SweepSpec(path=os.path.abspath(path), name=name, base_path=base_path,
                     axes=tuple(axes), fixed=tuple((f"{s}.{k}", v) for s, k, v in fixed),
                     points=tuple(points))


def parse_part(text: str | None) -> tuple[int, int]:
    """``"I/N"`` -> ``(I, N)`` with ``0 <= I < N`` (``None`` -> ``(0, 1)``)."""
    if text is None:
        return 0, 1
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text)
    if not m or not int(m.group(1)) < int(m.group(2)):
        raise InputError(f"--part must be I/N with 0 <= I < N (e.g. 3/10 for the 4th of 10 "
                         f"array tasks), got {text!r}")
    return int(m.group(1)), int(m.group(2))
