"""Options of pseudo-arc-length continuation (frozen, self-validating).

Lengths are measured in the weighted norm of the problem,
``|z|^2 = sum_i W_i w_i^2 + (mu / mu_scale)^2`` (see
:class:`continuation.protocol.Problem`), so a step ``ds = 0.1`` moves the state
by about a tenth of the problem's reference scales (for shells: the thickness
``h`` in displacement and the classical pressure in ``p``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


class OptionsError(ValueError):
    """An invalid continuation option (one-line message)."""


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise OptionsError(msg)


@dataclass(frozen=True)
class ContinuationOptions:
    """Step control, Newton corrector, stop criteria and event detection.

    Attributes
    ----------
    ds, ds_min, ds_max
        Initial, smallest and largest step (weighted arc length).  A failed
        step is halved; below ``ds_min`` the run stops (reason ``step_size``).
    max_steps
        Number of continuation steps (located event points not counted).
    direction
        Initial sign of the parameter increment, +1 or -1.
    predictor
        ``tangent`` (exact tangent from the bordered system) or ``secant``
        (through the last two points; the tangent is used for the first step).
    newton_max_it, newton_target_it
        Corrector iterations allowed, and the count the step size aims at:
        after a step with ``k`` iterations ``ds <- ds * clip((target / k)^2, 1/2, 2)``.
    newton_stol
        Convergence: weighted norm of the Newton correction at most this.
    min_cos
        Reject (and halve) a step whose tangent turns by more than
        ``arccos(min_cos)`` from the previous one, so that the corrector
        cannot jump between nearby branches at a sharp corner.
    max_correction
        Reject (and halve) a step whose corrector moves the point farther
        than ``max_correction * ds`` from the predictor (it would have left
        the branch it was on).
    max_index_jump, ds_event
        Reject (and halve) a step across which the stability index changes
        by more than ``max_index_jump`` while the step is longer than
        ``ds_event`` (a step of at most ``ds_event`` is accepted): near a
        sharp corner of an imperfect path a long step can land on a
        neighbouring branch, and a cluster of crossings is better resolved by
        short steps.
    mu_min, mu_max
        Bounds of the parameter; the run stops after the step that leaves them.
    max_events
        Stop after this many events (0: no limit).
    target_name, target_value
        Stop after the step on which the observable ``target_name`` (a key of
        ``problem.observe``) crosses ``target_value`` (empty name: no target).
    detect_events
        Compute the stability index at every point and locate folds and
        branch points.
    locate_tol, locate_max_it
        Events are located until the parameter is known to
        ``locate_tol * mu_scale`` (the problem's reference scale of ``mu``).
    cluster_tol
        Crossings within ``cluster_tol * mu_scale`` of the first one
        form one event (a cluster of nearly equal critical eigenvalues).
    n_eigenvalues
        Eigenvalues of the tangent nearest 0 stored at every point (0: none).
    n_event_modes
        Eigenpairs computed at each located event, beyond its multiplicity.
    eig_step_factor
        With an eigenvalue monitor: while the eigenvalue nearest 0 approaches 0,
        the next step is at most this multiple of the arc length at which its
        linear extrapolation reaches 0 (0: no such cap).  2 puts a predicted
        crossing in the middle of the next step.
    chord_rate
        Chord (Shamanskii) corrector: after the first fresh Newton iteration
        the factorisation is kept while the corrections shrink at least by
        this factor per iteration, and renewed as soon as one does not
        (0: a new factorisation in every iteration but the first).  Chord
        iterations are not counted by the step-size control.
    """

    ds: float = 0.1
    ds_min: float = 1e-6
    ds_max: float = 1.0
    max_steps: int = 100
    direction: int = 1
    predictor: str = "tangent"
    newton_max_it: int = 8
    newton_target_it: int = 4
    newton_stol: float = 1e-9
    min_cos: float = 0.8
    max_correction: float = 0.5
    max_index_jump: int = 1
    ds_event: float = 1e-4
    mu_min: float = -math.inf
    mu_max: float = math.inf
    max_events: int = 0
    target_name: str = ""
    target_value: float = math.nan
    detect_events: bool = True
    locate_tol: float = 1e-6
    locate_max_it: int = 40
    cluster_tol: float = 1e-3
    n_eigenvalues: int = 0
    n_event_modes: int = 2
    chord_rate: float = 0.0
    eig_step_factor: float = 2.0

    def __post_init__(self) -> None:
        pos = ("ds", "ds_min", "ds_max", "newton_stol", "locate_tol", "max_correction",
           "ds_event")
        for name in pos:
            v = getattr(self, name)
            _check(isinstance(v, int | float) and math.isfinite(v) and v > 0,
                   f"continuation {name} must be a positive number, got {v!r}")
        _check(self.ds_min <= self.ds <= self.ds_max,
               f"continuation steps must satisfy ds_min <= ds <= ds_max, got "
               f"{self.ds_min!r} <= {self.ds!r} <= {self.ds_max!r}")
        ints = {"max_steps": 1, "newton_max_it": 1, "newton_target_it": 1,
                "locate_max_it": 1, "max_events": 0, "max_index_jump": 1, "n_eigenvalues": 0,
                "n_event_modes": 0}
        for name, low in ints.items():
            v = getattr(self, name)
            _check(isinstance(v, int) and not isinstance(v, bool) and v >= low,
                   f"continuation {name} must be an integer >= {low}, got {v!r}")
        _check(self.direction in (1, -1),
               f"continuation direction must be +1 or -1, got {self.direction!r}")
        _check(self.predictor in ("tangent", "secant"),
               f"continuation predictor must be 'tangent' or 'secant', got {self.predictor!r}")
        _check(isinstance(self.min_cos, int | float) and -1.0 <= self.min_cos < 1.0,
               f"continuation min_cos must lie in [-1, 1), got {self.min_cos!r}")
        _check(not (math.isnan(self.mu_min) or math.isnan(self.mu_max))
               and self.mu_min < self.mu_max,
               f"continuation bounds must satisfy mu_min < mu_max, got "
               f"{self.mu_min!r}, {self.mu_max!r}")
        _check(isinstance(self.chord_rate, int | float) and not isinstance(self.chord_rate, bool)
               and 0.0 <= self.chord_rate < 1.0,
               f"continuation chord_rate must lie in [0, 1), got {self.chord_rate!r}")
        _check(isinstance(self.eig_step_factor, int | float)
               and not isinstance(self.eig_step_factor, bool)
               and math.isfinite(self.eig_step_factor) and self.eig_step_factor >= 0.0,
               f"continuation eig_step_factor must be a number >= 0, got "
               f"{self.eig_step_factor!r}")
        _check(isinstance(self.cluster_tol, int | float) and 0.0 <= self.cluster_tol < 0.1,
               f"continuation cluster_tol must lie in [0, 0.1), got {self.cluster_tol!r}")
        _check(not self.target_name or math.isfinite(self.target_value),
               f"continuation target '{self.target_name}' needs a finite target_value")
