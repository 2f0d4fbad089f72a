"""Shape of a collapsing (deflated) closed shell: dimples, ridge corners, phase.

The limit surface ``x`` of the current state is compared with its convex hull.
A vertex whose distance below the hull (its *depth*, a length in the units of
the coordinates) exceeds half a threshold is *indented*; the connected components of
the indented vertices on the mesh edge graph that exceed the threshold somewhere and
whose reference area reaches a minimum and a tenth of the largest one's are the
*indentations* (dimples; smaller regions are ripples).  For each one this module reports the
area-weighted centre (a unit direction on the reference sphere), its polar
angle to the orthotropy axis, its depth and area, and the number ``N`` of
ridge corners of its rim: a polygonal dimple (the ``N``-gon of a buckled
spherical shell) has a rim whose angular radius ``r(phi)`` around the centre has
``N`` maxima, one at each corner.  The shell as a whole gets a phase label
("none", "single", "double" for two opposite dimples, "multiple") and the
principal semi-axes of its area-weighted gyration tensor.

Everything is vectorised over vertices and triangles (loops run over a handful
of indentations or over the levels of a spatial hierarchy only), for meshes of
a few thousand to ~40,000 vertices classified at every continuation step.
Pure numpy/scipy, serial: gather the surface on one rank first.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull

__all__ = ["Indentation", "Morphology", "vertex_areas", "hull_depth", "classify",
           "track_transient"]

N_BINS = 72
"""Azimuthal bins of the rim radius signal ``r(phi)`` (5 degrees each)."""

MODES = range(2, 13)
"""Angular Fourier modes ``m`` searched for the dominant rim mode."""

POLAR_DEG = 30.0
"""Half-width (degrees) of the "polar" and "equatorial" location bands."""

OPPOSITE_DEG = 150.0
"""Two dimples whose centres are more than this apart (degrees) are a "double"."""

_MORTON_BITS = 10          # bits per axis of the Morton code (30-bit codes)
_BIG_FACET = 4.0           # hull facets with a radius above this times the median: brute force
_LEAF_POINTS = 4.0         # stop refining the hierarchy at this many points per block
_CHUNK = 4096              # rows per block of the brute-force product


@dataclass(frozen=True)
class Indentation:
    """One dimple of the current surface.

    Attributes
    ----------
    centre : (3,) ndarray
        Unit direction (on the reference sphere) of the area-weighted centre
        ``c = sum_k A_k d_k / |sum_k A_k d_k|`` with ``d_k = X_k / |X_k|``.
    polar_angle : float
        Angle in degrees (0..180) between ``centre`` and the orthotropy axis.
    location : str
        "polar" (polar angle below 30 or above 150 degrees), "equatorial"
        (within 30 degrees of 90), otherwise "other".
    depth : float
        Largest depth below the convex hull (length unit of the coordinates).
    area : float
        Reference area of the region (sum of the reference vertex areas).
    n_vertices : int
        Number of indented vertices in the region.
    ridge_corners : int
        Number ``N`` of corners of the rim polygon, 0 if none is detected
        (circular rim, or fewer than 3 corners).
    ridge_mode : int
        Dominant angular Fourier mode (2..12) of the rim radius, 0 if none.
    """

    centre: np.ndarray
    polar_angle: float
    location: str
    depth: float
    area: float
    n_vertices: int
    ridge_corners: int
    ridge_mode: int


@dataclass(frozen=True)
class Morphology:
    """Shape classification of one state.

    Attributes
    ----------
    indentations : tuple of Indentation
        Sorted by area, largest first.
    phase : str
        "none" (no dimple), "single", "double" (two dimples whose centres are
        more than 150 degrees apart: the biconcave, red-blood-cell shape) or
        "multiple" (two not opposite, or three and more).
    n_indentations : int
        ``len(indentations)``.
    ridge_corners : int
        ``N`` of the largest indentation, 0 if there is none.
    principal_axes : (3,) ndarray
        Semi-axis-like lengths ``sqrt(3 lambda_i)`` of the area-weighted
        gyration tensor of the current surface, sorted descending (length
        unit of the coordinates); see :func:`classify`.
    elongation : float
        ``principal_axes[0] / principal_axes[2]`` (1 for a sphere).
    """

    indentations: tuple[Indentation, ...]
    phase: str
    n_indentations: int
    ridge_corners: int
    principal_axes: np.ndarray
    elongation: float

    def as_dict(self) -> dict:
        """Flat scalars for a dataset.

        Returns
        -------
        dict
            ``n_indentations``, ``ridge_corners``, ``phase``, ``elongation``,
            ``depth_max`` (largest depth of all indentations, 0 if none) and
            ``indentation_area`` (total reference area of all indentations).
        """
        return {
            "n_indentations": int(self.n_indentations),
            "ridge_corners": int(self.ridge_corners),
            "phase": self.phase,
            "elongation": float(self.elongation),
            "depth_max": float(max((d.depth for d in self.indentations), default=0.0)),
            "indentation_area": float(sum(d.area for d in self.indentations)),
        }


def vertex_areas(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Barycentric vertex areas.

    ``A_k = sum_{t ni k} |T_t| / 3``: each triangle gives a third of its area
    ``|T_t| = |(x_1 - x_0) x (x_2 - x_0)| / 2`` to each of its vertices, so the
    areas sum to the total surface area (length unit squared).

    Parameters
    ----------
    points : (n, 3)
        Vertex coordinates.
    tris : (m, 3) int
        Triangles.

    Returns
    -------
    (n,) ndarray
    """
    points = np.asarray(points, dtype=float)
    tris = np.asarray(tris, dtype=np.intp)
    p0, p1, p2 = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    third = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1) / 6.0
    return np.bincount(tris.ravel(), weights=np.repeat(third, 3), minlength=len(points))


def _spread_bits(v: np.ndarray) -> np.ndarray:
    """Spread the low 10 bits of ``v`` to every third bit (Morton interleave)."""
    v = v.astype(np.uint64) & np.uint64(0x3FF)
    for shift, mask in ((16, 0x030000FF), (8, 0x0300F00F), (4, 0x030C30C3), (2, 0x09249249)):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def _ragged_arange(counts: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(c)`` for each ``c`` in ``counts``."""
    total = int(counts.sum())
    return np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)


def _segment_min(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Minimum of consecutive segments of ``values`` of lengths ``counts`` (inf if empty)."""
    out = np.full(len(counts), np.inf)
    nonempty = counts > 0
    if values.size:
        starts = np.cumsum(counts) - counts
        out[nonempty] = np.minimum.reduceat(values, starts[nonempty])
    return out


def hull_depth(x: np.ndarray) -> np.ndarray:
    """Depth of each point below the convex hull of all the points.

    With the hull facets ``f`` written as ``n_f . y <= b_f`` (outward unit
    normals ``n_f``, offsets ``b_f``), the depth of a point is

        depth(x) = min_f (b_f - n_f . x) >= 0,

    its distance to the hull's boundary (0 for points on the hull), in the
    length unit of the coordinates.

    The minimum is exact but not taken over every facet.  Facets much larger
    than the median (the "lids" spanning dimples, a few hundred) are done by
    brute force.  The rest are pruned on an octree of the interior points
    (Morton-code blocks refined level by level): a facet is kept for a block of
    centre ``c`` and radius ``rho`` only if it can be the minimiser for some
    point of the block, i.e. if both ``b_f - n_f . c <= U + rho`` and
    ``|c_f - c| <= U + rho + rho_f`` hold, where ``U`` bounds the depth of every
    point of the block from above and ``c_f``, ``rho_f`` is the facet's
    bounding sphere (the nearest boundary point lies on a minimising facet, at
    distance ``depth <= U``).

    Parameters
    ----------
    x : (n, 3)
        Points (not all coplanar).

    Returns
    -------
    (n,) ndarray
        Depths, 0 on the hull.
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    hull = ConvexHull(x)
    normal = np.ascontiguousarray(hull.equations[:, :3])
    offset = -hull.equations[:, 3]
    depth = np.zeros(n)
    inside = np.ones(n, dtype=bool)
    inside[hull.vertices] = False
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return depth
    corners = x[hull.simplices]
    fc = corners.mean(axis=1)
    frad = np.sqrt(((corners - fc[:, None, :]) ** 2).sum(axis=2).max(axis=1))
    big = frad > _BIG_FACET * np.median(frad)
    scale = float(np.ptp(x, axis=0).max())
    eps = 1e-12 * scale

    p = x[idx]
    # brute force over the big facets: an upper bound of the depth of every point
    upper = np.full(len(p), np.inf)
    if big.any():
        planes = np.vstack([-normal[big].T, offset[big][None, :]])     # (4, F_big)
        aug = np.hstack([p, np.ones((len(p), 1))])
        for s in range(0, len(p), _CHUNK):
            upper[s:s + _CHUNK] = (aug[s:s + _CHUNK] @ planes).min(axis=1)

    # octree of the interior points (Morton order)
    lo = p.min(axis=0)
    ext = max(float(np.ptp(p, axis=0).max()), eps, 1e-300)
    top = (1 << _MORTON_BITS) - 1
    q = np.minimum(((p - lo) / ext * (top + 1)).astype(np.int64), top)
    code = (_spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1))
            | (_spread_bits(q[:, 2]) << np.uint64(2)))
    order = np.argsort(code, kind="stable")
    p, code, idx, upper = p[order], code[order], idx[order], upper[order]
    m = len(p)
    px, py, pz = p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy()
    nx, ny, nz = normal[:, 0].copy(), normal[:, 1].copy(), normal[:, 2].copy()
    cx, cy, cz = fc[:, 0].copy(), fc[:, 1].copy(), fc[:, 2].copy()

    block_of_point = np.zeros(m, dtype=np.intp)
    cand = np.flatnonzero(~big)                      # candidate facets, grouped by block
    ccount = np.array([cand.size])
    for level in range(1, _MORTON_BITS + 1):
        key = code >> np.uint64(3 * (_MORTON_BITS - level))
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        nb = len(starts)
        counts = np.diff(np.r_[starts, m])
        block = np.repeat(np.arange(nb), counts)
        bx = np.add.reduceat(px, starts) / counts
        by = np.add.reduceat(py, starts) / counts
        bz = np.add.reduceat(pz, starts) / counts
        brad = np.sqrt(np.maximum.reduceat((px - bx[block]) ** 2 + (py - by[block]) ** 2
                                           + (pz - bz[block]) ** 2, starts))
        parent = block_of_point[starts]
        rep = ccount[parent]
        fac = cand[np.repeat(np.cumsum(ccount)[parent] - rep, rep) + _ragged_arange(rep)]
        ex, ey, ez = np.repeat(bx, rep), np.repeat(by, rep), np.repeat(bz, rep)
        dist = offset[fac] - (nx[fac] * ex + ny[fac] * ey + nz[fac] * ez)
        bound = np.minimum(_segment_min(dist, rep) + brad,
                           np.maximum.reduceat(upper, starts)) + brad + eps
        bound_pair = np.repeat(bound, rep)
        reach = bound_pair + frad[fac]
        keep = ((dist <= bound_pair)
                & ((cx[fac] - ex) ** 2 + (cy[fac] - ey) ** 2 + (cz[fac] - ez) ** 2
                   <= reach * reach))
        cand = fac[keep]
        ccount = np.bincount(np.repeat(np.arange(nb), rep)[keep], minlength=nb)
        block_of_point = block
        if m <= _LEAF_POINTS * nb:
            break
    rep = ccount[block_of_point]
    pt = np.repeat(np.arange(m), rep)
    fac = cand[np.repeat(np.cumsum(ccount)[block_of_point] - rep, rep) + _ragged_arange(rep)]
    dist = offset[fac] - (nx[fac] * px[pt] + ny[fac] * py[pt] + nz[fac] * pz[pt])
    depth[idx] = np.maximum(np.minimum(_segment_min(dist, rep), upper), 0.0)
    return depth


def _edges(tris: np.ndarray, n: int) -> np.ndarray:
    """Unique undirected edges ``(E, 2)`` (``i < j``) of a triangle mesh."""
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    e.sort(axis=1)
    key = np.unique(e[:, 0].astype(np.int64) * n + e[:, 1])
    return np.column_stack([key // n, key % n])


def _tangent_frame(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal ``e1, e2`` with ``e1 x e2 = c`` for a unit vector ``c``."""
    a = np.zeros(3)
    a[int(np.argmin(np.abs(c)))] = 1.0
    e1 = a - (a @ c) * c
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(c, e1)


def _rim(dirs: np.ndarray, centre: np.ndarray, corner_prominence: float,
         mode_amplitude: float) -> tuple[int, int]:
    """Ridge corners and dominant angular mode of a rim.

    ``dirs`` are unit directions of points on the rim.  Their azimuth
    ``phi`` around ``centre`` and angular radius ``r = arccos(d . c)`` give the
    rim radius ``r(phi)``: the largest ``r`` in each of 72 azimuthal bins,
    empty bins interpolated periodically.  ``N`` is the number of peaks of
    prominence at least ``corner_prominence * mean(r)`` of the periodic signal
    (counted in the middle copy of three), 0 below 3; the mode is the ``m`` in
    2..12 with the largest ``|sum_k r_k exp(-i m phi_k)|`` if that reaches
    ``mode_amplitude * mean(r) * 72 / 2``, else 0.
    """
    e1, e2 = _tangent_frame(centre)
    phi = np.mod(np.arctan2(dirs @ e2, dirs @ e1), 2.0 * np.pi)
    r = np.arccos(np.clip(dirs @ centre, -1.0, 1.0))
    width = 2.0 * np.pi / N_BINS
    bins = np.minimum((phi / width).astype(np.intp), N_BINS - 1)
    signal = np.full(N_BINS, -np.inf)
    np.maximum.at(signal, bins, r)
    filled = np.isfinite(signal)
    if filled.sum() < 3:
        return 0, 0
    phic = (np.arange(N_BINS) + 0.5) * width
    if not filled.all():
        signal[~filled] = np.interp(phic[~filled], phic[filled], signal[filled],
                                    period=2.0 * np.pi)
    mean = float(signal.mean())
    if mean <= 0.0:
        return 0, 0
    peaks, _ = find_peaks(np.tile(signal, 3), prominence=corner_prominence * mean)
    corners = int(np.count_nonzero((peaks >= N_BINS) & (peaks < 2 * N_BINS)))
    if corners < 3:
        corners = 0
    amp = np.abs(np.fft.fft(signal)[MODES.start:MODES.stop])     # |sum r_k e^{-i m phi_k}|
    best = int(np.argmax(amp))
    mode = MODES.start + best if amp[best] >= mode_amplitude * mean * N_BINS / 2 else 0
    return corners, mode


def _location(polar_angle: float) -> str:
    if polar_angle < POLAR_DEG or polar_angle > 180.0 - POLAR_DEG:
        return "polar"
    if abs(polar_angle - 90.0) < POLAR_DEG:
        return "equatorial"
    return "other"


#: an indented region smaller than this fraction of the largest one is a ripple, not an
#: indentation.  In the deep states at dV/V0 = 0.9 (level 4, R/h = 110) the rim of the one
#: large indentation (44-45 % of the surface, 13-16 h deep) carries two to six depressions
#: of 0.2-0.6 % of the surface, 2.6-4.2 h deep: past the depth threshold 2 h and the area
#: pi R h, they had made "multiple" of a single indentation.  The study's multiple phase
#: is 3-6 dimples of comparable size
RIPPLE_AREA_FRACTION = 0.1
#: an indentation is a connected region deeper than this fraction of the threshold that
#: is deeper than the threshold somewhere
HYSTERESIS = 0.5
#: levels from the lower threshold up to (not including) the threshold on which the deep
#: patches of one region are grouped (the saddles to (1 - HYSTERESIS) threshold /
#: SADDLE_LEVELS, rounded down)
SADDLE_LEVELS = 8


def _components(mask: np.ndarray, edges: np.ndarray, n: int) -> np.ndarray:
    """Labels of the connected components of the ``mask`` vertices on the edge graph
    (every other vertex is a component of its own)."""
    both = mask[edges[:, 0]] & mask[edges[:, 1]]
    graph = coo_matrix((np.ones(int(both.sum()), dtype=np.int8),
                        (edges[both, 0], edges[both, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _root(group: list[int], k: int) -> int:
    while group[k] != k:
        k = group[k]
    return k


def _regions(depth: np.ndarray, edges: np.ndarray, n: int, threshold: float, low: float,
             deep: np.ndarray, plab: np.ndarray, parea: np.ndarray,
             min_area: float) -> tuple[np.ndarray, np.ndarray]:
    """The indented vertices and their region labels (double threshold with a
    prominence test).

    A region is a component of ``depth > low``.  When it holds several *patches*
    (components of ``depth > threshold``) they are grouped by the elder rule of
    persistence, on a ladder of :data:`SADDLE_LEVELS` levels from ``threshold`` down
    to ``low``: where groups first meet, at a level ``t``, each group but the deepest
    joins the deepest one unless its own bottom lies more than ``threshold`` below
    ``t``; a group that stands out so stays separate at every lower level.  Joined
    patches are one dimple whose deepest part is split.  When at least two groups
    with a patch area of at least ``min_area`` stay separate, the region keeps only
    its patches (separate dimples, each its own indentation, measured above
    ``threshold``; groups below ``min_area`` go with them and are dropped later);
    otherwise the whole region is one indentation (measured above ``low``).  ``deep``,
    ``plab``, ``parea``: the vertices deeper than ``threshold``, their patch labels and
    the reference area of each patch label (the caller's, who needs them for the rim)."""
    indented = depth > low
    labels = _components(indented, edges, n)
    pid, first = np.unique(plab[deep], return_index=True)
    if pid.size < 2:
        return indented, labels
    rep = np.flatnonzero(deep)[first]     # a vertex of each patch
    region = labels[rep]
    if np.unique(region).size == region.size:
        return indented, labels
    peak = np.full(n, -np.inf)
    np.maximum.at(peak, plab[deep], depth[deep])
    peak = peak[pid]
    parea = parea[pid]
    levels = np.linspace(low, threshold, SADDLE_LEVELS + 1)[:-1]      # low .. below threshold
    ladder = np.array([_components(depth > t, edges, n)[rep] for t in levels])
    new_labels = labels.copy()
    for r in np.unique(region):
        idx = np.flatnonzero(region == r)
        if idx.size < 2:
            continue
        group = list(range(idx.size))     # union-find over the region's few patches
        for j in range(len(levels) - 1, -1, -1):      # from the deepest level up
            roots = np.array([_root(group, k) for k in range(idx.size)])
            for c in np.unique(ladder[j, idx]):
                gs = np.unique(roots[ladder[j, idx] == c])
                if gs.size < 2:
                    continue
                eldest = gs[np.argmax(peak[idx[gs]])]
                for g in gs:
                    if g != eldest and peak[idx[g]] - levels[j] < threshold:
                        group[g] = eldest
        roots = np.array([_root(group, k) for k in range(idx.size)])
        gsum = np.bincount(roots, weights=parea[idx], minlength=idx.size)
        if np.count_nonzero(gsum >= min_area) < 2:
            continue
        in_region = labels == r
        indented[in_region & ~deep] = False
        for k, patch in enumerate(pid[idx]):
            new_labels[plab == patch] = n + pid[idx[roots[k]]]
    return indented, new_labels


def classify(X_ref: np.ndarray, x: np.ndarray, tris: np.ndarray,
             axis: Sequence[float] = (0.0, 0.0, 1.0), threshold: float | None = None,
             min_area: float | None = None, corner_prominence: float = 0.04,
             mode_amplitude: float = 0.02,
             min_area_fraction: float = RIPPLE_AREA_FRACTION,
             hysteresis: float = HYSTERESIS) -> Morphology:
    """Classify the shape of a (collapsing) closed shell.

    1. ``depth = hull_depth(x)``; a vertex is indented if ``depth > hysteresis *
       threshold`` (a double threshold, as in edge detection).
    2. Connected components of the indented vertices on the mesh edge graph;
       those that are deeper than ``threshold`` somewhere, with reference area
       ``sum_k A_k >= min_area`` and at least ``min_area_fraction`` of the
       largest one's area, are indentations (smaller ones are ripples).  The
       lower threshold keeps one indentation in one piece where its deepest
       part is split (at R/h = 30 the final dimple is only ~3 h deep, and the
       region below 2 h fell into two or three pieces); a component whose deep
       parts stand more than ``threshold`` above the saddles joining them is
       split into them (:func:`_regions`: separate dimples).
    3. Per indentation: centre ``c`` = normalised area-weighted mean of the
       reference directions ``d_k = X_k / |X_k|`` (the deepest vertex's
       direction if that mean nearly vanishes), polar angle
       ``arccos(c . a)`` to the unit axis ``a``, largest depth and area.
    4. Ridge corners from the rim.  The rim is the contour ``depth =
       threshold`` of the region's deep parts of at least ``min_area``: on each
       edge from a vertex ``i``
       deeper than ``threshold`` to a neighbour ``j`` that is not, it is crossed at
       ``d_i + t (d_j - d_i)``, ``t = (depth_i - threshold) / (depth_i -
       depth_j)`` (normalised).  These crossing points, rather than the
       boundary vertices themselves, make ``r(phi)`` smooth to well below a
       mesh spacing, so that mesh steps do not show up as corners.  See
       :func:`_rim` and the ``corner_prominence`` and ``mode_amplitude``
       parameters.
    5. Phase from the number of indentations and, for two, the angle between
       their centres.
    6. Principal axes: with current vertex areas ``a_k``, centroid
       ``x0 = sum a_k x_k / sum a_k`` and gyration tensor
       ``G = sum a_k (x_k - x0)(x_k - x0)^T / sum a_k``, the lengths
       ``sqrt(3 lambda_i)`` of its eigenvalues.  A sphere surface of radius
       ``R`` has ``lambda_i = R^2 / 3``, so it gives ``(R, R, R)``; for an
       ellipsoid surface they are only approximately its semi-axes.

    Parameters
    ----------
    X_ref : (n, 3)
        Reference limit points, on or near a sphere centred at the origin.
    x : (n, 3)
        Current limit points, same vertex order.
    tris : (m, 3) int
        Triangles of the closed, oriented surface.
    axis : (3,)
        Orthotropy (polar) axis; normalised here.
    threshold : float, optional
        Depth (length unit) beyond which a vertex is indented.  Default
        ``0.02 R`` with ``R = mean |X_ref|``; callers that know the thickness
        ``h`` should pass a thickness-based value (e.g. ``2 h``).
    min_area : float, optional
        Smallest reference area (length unit squared) of an indentation.
        Default ``0.01 * 4 pi R^2``; callers should pass a thickness-based
        value (e.g. the area ``pi R h`` of a disc of the buckling length
        ``sqrt(R h)``).
    min_area_fraction : float
        Smallest area of an indentation as a fraction of the largest one's
        (default :data:`RIPPLE_AREA_FRACTION`; 0: none).
    hysteresis : float
        The region of an indentation is where the depth exceeds this fraction
        of ``threshold`` (default :data:`HYSTERESIS`; 1: a single threshold).
    corner_prominence : float
        Smallest prominence of a rim-radius peak counted as a ridge corner, as
        a fraction of the mean rim radius.
    mode_amplitude : float
        Smallest Fourier amplitude of the dominant rim mode, as a fraction of
        ``mean(r) * 72 / 2`` (the amplitude of a relative modulation of 1).

    Returns
    -------
    Morphology
    """
    X_ref = np.asarray(X_ref, dtype=float)
    x = np.asarray(x, dtype=float)
    tris = np.asarray(tris, dtype=np.intp)
    n = len(X_ref)
    if x.shape != X_ref.shape:
        raise ValueError(f"X_ref {X_ref.shape} and x {x.shape} differ in shape")
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    radius = np.linalg.norm(X_ref, axis=1)
    R = float(radius.mean())
    dirs = X_ref / radius[:, None]
    if threshold is None:
        threshold = 0.02 * R
    if min_area is None:
        min_area = 0.01 * 4.0 * math.pi * R * R

    if not 0.0 < hysteresis <= 1.0:
        raise ValueError(f"hysteresis must be in (0, 1], got {hysteresis!r}")
    area_ref = vertex_areas(X_ref, tris)
    depth = hull_depth(x)
    edges = _edges(tris, n)
    deep = depth > threshold
    plab = _components(deep, edges, n)
    parea = np.bincount(plab[deep], weights=area_ref[deep], minlength=n)
    indented, labels = _regions(depth, edges, n, threshold, hysteresis * threshold,
                                deep, plab, parea, min_area)
    members = np.flatnonzero(indented)
    lab = labels[members]
    comp_area = np.bincount(lab, weights=area_ref[members], minlength=n)
    # (a component with a deep vertex has members: no test of membership is needed)
    comp_deep = np.bincount(lab, weights=deep[members], minlength=n) > 0
    kept = np.flatnonzero((comp_area >= min_area) & comp_deep)
    if kept.size:
        kept = kept[comp_area[kept] >= min_area_fraction * comp_area[kept].max()]
    kept = kept[np.argsort(-comp_area[kept], kind="stable")]

    # rim: the depth = threshold contour (of the deep parts of each region; the low
    # contour follows the facets of the hull where the depth is shallow), crossed on
    # each edge from a deep vertex i to a neighbour j that is not at i + t (j - i)
    # (only of deep patches of at least min_area: specks deeper than the threshold in a
    # region's shallow halo would add their own small rims, as corners, to r(phi))
    deep &= parea[plab] >= min_area
    mixed = edges[deep[edges[:, 0]] != deep[edges[:, 1]]]
    inner_first = deep[mixed[:, 0]]
    ri = np.where(inner_first, mixed[:, 0], mixed[:, 1])
    rj = np.where(inner_first, mixed[:, 1], mixed[:, 0])
    t = (depth[ri] - threshold) / (depth[ri] - depth[rj])
    cross = dirs[ri] + t[:, None] * (dirs[rj] - dirs[ri])
    cross /= np.linalg.norm(cross, axis=1)[:, None]
    rim_order = np.argsort(labels[ri], kind="stable")
    cross, rim_lab = cross[rim_order], labels[ri][rim_order]
    rim_first = np.searchsorted(rim_lab, kept, side="left")
    rim_last = np.searchsorted(rim_lab, kept, side="right")

    order = np.argsort(lab, kind="stable")
    sorted_members, sorted_lab = members[order], lab[order]
    first = np.searchsorted(sorted_lab, kept, side="left")
    last = np.searchsorted(sorted_lab, kept, side="right")
    found = []
    for k, (i0, i1) in enumerate(zip(first, last, strict=True)):
        v = sorted_members[i0:i1]
        w = area_ref[v]
        mean = w @ dirs[v]
        norm = float(np.linalg.norm(mean))
        if norm > 1e-9 * float(w.sum()):
            c = mean / norm
        else:
            c = dirs[v[int(np.argmax(depth[v]))]].copy()
        polar = math.degrees(math.acos(float(np.clip(c @ a, -1.0, 1.0))))
        rim_dirs = cross[rim_first[k]:rim_last[k]]
        corners, mode = (_rim(rim_dirs, c, corner_prominence, mode_amplitude)
                         if len(rim_dirs) else (0, 0))
        found.append(Indentation(centre=c, polar_angle=polar, location=_location(polar),
                                 depth=float(depth[v].max()), area=float(comp_area[kept[k]]),
                                 n_vertices=int(v.size), ridge_corners=corners,
                                 ridge_mode=mode))

    count = len(found)
    if count == 0:
        phase = "none"
    elif count == 1:
        phase = "single"
    elif count == 2 and (math.degrees(math.acos(float(np.clip(
            found[0].centre @ found[1].centre, -1.0, 1.0)))) > OPPOSITE_DEG):
        phase = "double"
    else:
        phase = "multiple"

    area_cur = vertex_areas(x, tris)
    wsum = float(area_cur.sum())
    x0 = area_cur @ x / wsum
    dx = x - x0
    gyration = (dx * area_cur[:, None]).T @ dx / wsum
    lam = np.clip(np.linalg.eigvalsh(gyration)[::-1], 0.0, None)
    axes = np.sqrt(3.0 * lam)
    elongation = float(axes[0] / axes[2]) if axes[2] > 0 else math.inf

    return Morphology(indentations=tuple(found), phase=phase, n_indentations=count,
                      ridge_corners=found[0].ridge_corners if found else 0,
                      principal_axes=axes, elongation=elongation)


def track_transient(counts: Sequence[int]) -> tuple[bool, int]:
    """Whether the number of indentations went down during a run.

    Parameters
    ----------
    counts : sequence of int
        Number of indentations at each step.

    Returns
    -------
    transient : bool
        True when some earlier step had more indentations than the last one
        (dimples merged or popped back).
    most : int
        ``max(counts)``, 0 for an empty sequence.
    """
    c = np.asarray(counts, dtype=np.int64)
    if c.size == 0:
        return False, 0
    return bool(c[:-1].size and c[:-1].max() > c[-1]), int(c.max())
