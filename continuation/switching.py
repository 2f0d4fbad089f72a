"""Branch switching at a simple branch point along its critical mode.

At a simple branch point ``z* = (w*, mu*)`` the tangent has a null vector
``phi`` (the critical eigenvector) beside the primary tangent.  The bifurcating
branch is left along ``(phi, 0)``: the first predictor is ``z* + ds (phi, 0)``
and the corrector's arc-length equation ``<phi, w - w*>_W = ds`` is a
hyperplane that the primary branch (tangent orthogonal to ``phi``) meets only
at distance O(1/ds), so Newton converges to the new branch.
"""

from __future__ import annotations

from .arclength import Continuation
from .branch import Branch, Event


def switch_branch(cont: Continuation, event: Event, sign: int = 1,
                  callback=None) -> Branch:
    """Trace the branch that bifurcates at ``event`` (kind ``branch_point``).

    ``sign`` (+1 or -1) picks the side of the critical mode.  The mode is the
    event's eigenvector of smallest ``|eigenvalue|``.
    """
    if event.kind != "branch_point" or not event.modes:
        raise ValueError("branch switching needs a located branch point with its modes")
    if sign not in (1, -1):
        raise ValueError(f"sign must be +1 or -1, got {sign!r}")
    phi = event.modes[0].copy()
    phi.scale(sign / cont.norm(phi, 0.0))
    try:
        return cont.run(event.point.w, event.point.mu, tangent=(phi, 0.0),
                        callback=callback)
    finally:
        phi.destroy()
