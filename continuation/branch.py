"""Results of continuation: converged points, events, and their Dataset.

A :class:`Branch` keeps the scalars of every converged point (state vectors
only where needed: the last points and the events), the located events, the
reason it stopped and solver statistics.  :meth:`Branch.to_dataset` gives the
xarray Dataset described in docs/continuation.md (dims ``step``, ``mode``, ``event``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STOP_REASONS = {
    "max_steps": "the number of steps reached max_steps",
    "parameter_bound": "the parameter left [mu_min, mu_max]",
    "max_events": "the number of events reached max_events",
    "target": "the target value was reached",
    "step_size": "the corrector failed down to the smallest step ds_min",
    "start_failed": "the first point did not converge",
}


@dataclass
class Point:
    """A converged point ``(w, mu)`` with its unit tangent ``(tw, tmu)``."""

    w: object
    mu: float
    tw: object
    tmu: float
    arclength: float
    step_size: float
    newton_its: int
    n_negative: int
    residual_norm: float
    observed: dict
    eigenvalues: np.ndarray = field(default_factory=lambda: np.zeros(0))
    is_event: bool = False
    chord_its: int = 0  # of newton_its, those that reused an older factorisation
    n_zero: int = 0  # null pivots MUMPS reported in the tangent's LDL^T
    #: how the eigenvalue monitor was obtained: 0 warm-started and consistent with the
    #: inertia, 1 recomputed from fresh vectors, 2 verified by Sylvester's law, 3 unverified
    monitor_check: int = 0

    def release(self) -> None:
        """Free the state vectors (scalars are kept)."""
        for v in (self.w, self.tw):
            if v is not None:
                v.destroy()
        self.w = self.tw = None


@dataclass
class Event:
    """A located fold (limit point) or branch point.

    ``multiplicity`` is the jump of the stability index across it;
    ``eigenvalues``/``modes`` are the eigenpairs of the tangent nearest 0 at
    the located point; ``point`` is the located point itself.
    """

    kind: str
    step: int
    mu: float
    multiplicity: int
    n_negative_before: int
    n_negative_after: int
    point: Point
    eigenvalues: np.ndarray
    modes: list = field(repr=False, default_factory=list)
    located: bool = True


@dataclass
class Branch:
    """A traced branch: points in order of arc length, events, stop reason."""

    parameter_name: str = "mu"
    points: list[Point] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    stop_reason: str = ""
    stats: dict = field(default_factory=dict)

    @property
    def stop_message(self) -> str:
        return STOP_REASONS.get(self.stop_reason, self.stop_reason)

    def to_dataset(self, parameter_units: str = ""):
        """The branch as an xarray Dataset (dims ``step``, ``mode``, ``event``)."""
        import xarray as xr

        pts = self.points
        name = self.parameter_name
        step = np.arange(len(pts))
        data = {
            name: ("step", np.array([p.mu for p in pts])),
            "newton_its": ("step", np.array([p.newton_its for p in pts], dtype=np.int32)),
            "step_size": ("step", np.array([p.step_size for p in pts])),
            "n_negative": ("step", np.array([p.n_negative for p in pts], dtype=np.int32)),
            "tangent_mu": ("step", np.array([p.tmu for p in pts])),
            "residual_norm": ("step", np.array([p.residual_norm for p in pts])),
            "is_event": ("step", np.array([p.is_event for p in pts], dtype=np.int8)),
            "n_zero_pivots": ("step", np.array([p.n_zero for p in pts], dtype=np.int32)),
        }
        keys = [k for k in (pts[0].observed if pts else {}) if k != name]
        for k in keys:
            data[k] = ("step", np.array([p.observed.get(k, np.nan) for p in pts]))
        n_eig = max((len(p.eigenvalues) for p in pts), default=0)
        if n_eig:
            eig = np.full((len(pts), n_eig), np.nan)
            for i, p in enumerate(pts):
                eig[i, :len(p.eigenvalues)] = p.eigenvalues
            data["eig"] = (("step", "mode"), eig)
            data["monitor_check"] = ("step", np.array([p.monitor_check for p in pts],
                                                      dtype=np.int8))
        ev = self.events
        data.update({
            "event_kind": ("event", np.array([e.kind for e in ev], dtype=str)),
            "event_step": ("event", np.array([e.step for e in ev], dtype=np.int32)),
            "event_" + name: ("event", np.array([e.mu for e in ev])),
            "event_multiplicity": ("event", np.array([e.multiplicity for e in ev],
                                                     dtype=np.int32)),
            "event_n_negative_before": ("event", np.array([e.n_negative_before for e in ev],
                                                          dtype=np.int32)),
            "event_n_negative_after": ("event", np.array([e.n_negative_after for e in ev],
                                                         dtype=np.int32)),
            "event_located": ("event", np.array([e.located for e in ev], dtype=np.int8)),
        })
        for k in keys:
            data["event_" + k] = ("event", np.array([e.point.observed.get(k, np.nan)
                                                     for e in ev]))
        arclength = np.array([p.arclength for p in pts])
        ds = xr.Dataset(data, coords={"step": step, "arclength": ("step", arclength)})
        ds[name].attrs.update(long_name="continuation parameter", units=parameter_units)
        ds["event_" + name].attrs["units"] = parameter_units
        ds["arclength"].attrs["long_name"] = "weighted pseudo-arc length"
        ds["n_negative"].attrs["long_name"] = (
            "stability index: negative eigenvalues of the tangent minus constraint rows")
        ds["event_kind"].attrs["long_name"] = "fold (limit point) or branch_point"
        ds["event_step"].attrs["long_name"] = "step index of the located event point"
        ds["is_event"].attrs["long_name"] = "1 where the point is a located event"
        ds["tangent_mu"].attrs["long_name"] = "parameter component of the unit tangent"
        ds["n_zero_pivots"].attrs["long_name"] = (
            "null pivots of the tangent's LDL^T (MUMPS): singular to working precision")
        if "monitor_check" in ds:
            ds["monitor_check"].attrs["long_name"] = (
                "eigenvalue monitor: 0 consistent with the inertia, 1 recomputed from fresh "
                "vectors, 2 verified by Sylvester's law, 3 unverified")
        ds.attrs.update({"stop_reason": self.stop_reason, "stop_message": self.stop_message})
        ds.attrs.update({f"stats_{k}": v for k, v in self.stats.items()})
        return ds
