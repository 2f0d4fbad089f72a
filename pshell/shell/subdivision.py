"""Loop subdivision: exact limit-surface basis functions of triangle patches.

A triangle ``(v0, v1, v2)`` of a Loop control mesh is evaluated from its
*patch*, the vertices of all triangles that touch it.  When all three
vertices are regular (valence 6) the patch has 12 control points and the
limit surface over the triangle is a quartic box spline (Stam 1998).  When
``v0`` has valence ``N != 6`` (and ``v1``, ``v2`` are regular) the patch has
``N + 6`` points; the surface is evaluated *exactly* by subdividing the patch
locally until the parameter point falls in a regular sub-patch, which is then
evaluated as a box spline.  No approximation is made at extraordinary
vertices.

Parametrisation: a point of the triangle is ``x(v, w)`` with barycentric
coordinates ``(u, v, w) = (1 - v - w, v, w)``; ``v0`` is at ``(0, 0)``,
``v1`` at ``(1, 0)`` and ``v2`` at ``(0, 1)``.

Patch ordering (used for the canonical patches below and for every element
of a mesh, see :func:`patch_order`): ``[v0, r_0 .. r_{N-1}, x, y, z, p, q]``
where ``r`` is the one-ring of ``v0`` counter-clockwise starting at
``r_0 = v1`` (so ``r_1 = v2``); ``x, y, z`` continue the ring of ``v1``
after ``r_{N-1}`` and ``p, q`` the ring of ``v2`` after ``z``.
"""

from __future__ import annotations

from functools import cache

import numpy as np

# Stam's twelve quartic box-spline polynomials (times 12) as coefficients of
# u^a v^b w^c, and the position of each control point on the regular
# triangular lattice, with the evaluated triangle at (0,0), (1,0), (0,1).
_STAM_TERMS: tuple[tuple[tuple[int, int, int, int], ...], ...] = (
    ((1, 4, 0, 0), (2, 3, 1, 0)),
    ((1, 4, 0, 0), (2, 3, 0, 1)),
    ((1, 4, 0, 0), (2, 3, 0, 1), (6, 3, 1, 0), (6, 2, 1, 1), (12, 2, 2, 0),
     (6, 1, 2, 1), (6, 1, 3, 0), (2, 0, 3, 1), (1, 0, 4, 0)),
    ((6, 4, 0, 0), (24, 3, 0, 1), (24, 2, 0, 2), (8, 1, 0, 3), (1, 0, 0, 4),
     (24, 3, 1, 0), (60, 2, 1, 1), (36, 1, 1, 2), (6, 0, 1, 3), (24, 2, 2, 0),
     (36, 1, 2, 1), (12, 0, 2, 2), (8, 1, 3, 0), (6, 0, 3, 1), (1, 0, 4, 0)),
    ((1, 4, 0, 0), (6, 3, 0, 1), (12, 2, 0, 2), (6, 1, 0, 3), (1, 0, 0, 4),
     (2, 3, 1, 0), (6, 2, 1, 1), (6, 1, 1, 2), (2, 0, 1, 3)),
    ((2, 1, 3, 0), (1, 0, 4, 0)),
    ((1, 4, 0, 0), (6, 3, 0, 1), (12, 2, 0, 2), (6, 1, 0, 3), (1, 0, 0, 4),
     (8, 3, 1, 0), (36, 2, 1, 1), (36, 1, 1, 2), (8, 0, 1, 3), (24, 2, 2, 0),
     (60, 1, 2, 1), (24, 0, 2, 2), (24, 1, 3, 0), (24, 0, 3, 1), (6, 0, 4, 0)),
    ((1, 4, 0, 0), (8, 3, 0, 1), (24, 2, 0, 2), (24, 1, 0, 3), (6, 0, 0, 4),
     (6, 3, 1, 0), (36, 2, 1, 1), (60, 1, 1, 2), (24, 0, 1, 3), (12, 2, 2, 0),
     (36, 1, 2, 1), (24, 0, 2, 2), (6, 1, 3, 0), (8, 0, 3, 1), (1, 0, 4, 0)),
    ((2, 1, 0, 3), (1, 0, 0, 4)),
    ((2, 0, 3, 1), (1, 0, 4, 0)),
    ((2, 1, 0, 3), (1, 0, 0, 4), (6, 1, 1, 2), (6, 0, 1, 3), (6, 1, 2, 1),
     (12, 0, 2, 2), (2, 1, 3, 0), (6, 0, 3, 1), (1, 0, 4, 0)),
    ((1, 0, 0, 4), (2, 0, 1, 3)),
)
STAM_LATTICE = np.array(
    [(0, -1), (-1, 0), (1, -1), (0, 0), (-1, 1), (2, -1),
     (1, 0), (0, 1), (-1, 2), (2, 0), (1, 1), (0, 2)], dtype=float)

#: Rows of a basis table: value, d/dv, d/dw, d2/dv2, d2/dw2, d2/dvdw.
N_DERIV = 6


def _monomial_table(v: float, w: float) -> np.ndarray:
    """Values and derivatives of u^a v^b w^c (u = 1-v-w) for all a+b+c = 4.

    Returns an array ``(6, 5, 5)`` indexed by ``[deriv, b, c]`` (a = 4-b-c).
    """
    u = 1.0 - v - w

    def p(x: float, k: int) -> float:
        return x**k if k >= 0 else 0.0

    out = np.zeros((N_DERIV, 5, 5))
    for b in range(5):
        for c in range(5 - b):
            a = 4 - b - c
            f = p(u, a) * p(v, b) * p(w, c)
            # d/dv = d_v - d_u and d/dw = d_w - d_u on the plane u+v+w=1.
            du = a * p(u, a - 1) * p(v, b) * p(w, c)
            dv = b * p(u, a) * p(v, b - 1) * p(w, c)
            dw = c * p(u, a) * p(v, b) * p(w, c - 1)
            duu = a * (a - 1) * p(u, a - 2) * p(v, b) * p(w, c)
            dvv = b * (b - 1) * p(u, a) * p(v, b - 2) * p(w, c)
            dww = c * (c - 1) * p(u, a) * p(v, b) * p(w, c - 2)
            duv = a * b * p(u, a - 1) * p(v, b - 1) * p(w, c)
            duw = a * c * p(u, a - 1) * p(v, b) * p(w, c - 1)
            dvw = b * c * p(u, a) * p(v, b - 1) * p(w, c - 1)
            out[0, b, c] = f
            out[1, b, c] = dv - du
            out[2, b, c] = dw - du
            out[3, b, c] = dvv - 2 * duv + duu
            out[4, b, c] = dww - 2 * duw + duu
            out[5, b, c] = dvw - duv - duw + duu
    return out


def box_spline_basis(v: float, w: float) -> np.ndarray:
    """The 12 regular Loop basis functions at ``(v, w)``, in Stam's order.

    Returns
    -------
    ndarray, shape (6, 12)
        Rows: value, d/dv, d/dw, d2/dv2, d2/dw2, d2/dvdw.
    """
    mono = _monomial_table(v, w)
    out = np.zeros((N_DERIV, 12))
    for i, terms in enumerate(_STAM_TERMS):
        for coef, _a, b, c in terms:
            out[:, i] += coef * mono[:, b, c]
    return out / 12.0


def loop_beta(valence: int) -> float:
    """Loop's vertex weight beta(N) = (5/8 - (3/8 + cos(2 pi/N)/4)^2)/N."""
    c = 0.375 + 0.25 * np.cos(2.0 * np.pi / valence)
    return (0.625 - c * c) / valence


def limit_weight(valence: int) -> float:
    """Weight chi of each neighbour in the limit-position mask.

    The limit point of a vertex is ``(1 - N chi) v + chi * sum(neighbours)``
    with ``chi = 1 / (N + 3 / (8 beta))``.
    """
    return 1.0 / (valence + 3.0 / (8.0 * loop_beta(valence)))


# --------------------------------------------------------------------------
# Canonical patches and their local subdivision
# --------------------------------------------------------------------------

def canonical_patch_triangles(valence: int) -> list[tuple[int, int, int]]:
    """Triangles of the canonical ``N + 6`` patch in :func:`patch_order` order."""
    n = valence
    tris = [(0, 1 + k, 1 + (k + 1) % n) for k in range(n)]
    tris += [(1, n, n + 1), (1, n + 1, n + 2), (1, n + 2, n + 3), (1, n + 3, 2),
             (2, n + 3, n + 4), (2, n + 4, n + 5), (2, n + 5, 3)]
    return tris


def _next_ccw_map(tris: list[tuple[int, int, int]]) -> dict[tuple[int, int], int]:
    nxt: dict[tuple[int, int], int] = {}
    for a, b, c in tris:
        nxt[(a, b)] = c
        nxt[(b, c)] = a
        nxt[(c, a)] = b
    return nxt


def _order_from_map(nxt: dict[tuple[int, int], int], tri: tuple[int, int, int],
                    valence: int) -> list[int]:
    v0, v1, v2 = tri
    ring = [v1]
    for _ in range(valence - 1):
        ring.append(nxt[(v0, ring[-1])])
    x = nxt[(v1, ring[-1])]
    y = nxt[(v1, x)]
    z = nxt[(v1, y)]
    p = nxt[(v2, z)]
    q = nxt[(v2, p)]
    return [v0, *ring, x, y, z, p, q]


def _subdivide_patch(tris: list[tuple[int, int, int]], npts: int):
    """One Loop step on a local patch.

    Returns the subdivision matrix ``S`` (rows: fine points that can be
    computed from the patch, i.e. vertex points of interior vertices and edge
    points of interior edges; NaN rows elsewhere), the fine triangles and the
    fine indices of the old vertices and edge midpoints.
    """
    nxt = _next_ccw_map(tris)
    edges: dict[tuple[int, int], int] = {}
    for a, b, c in tris:
        for e in ((a, b), (b, c), (c, a)):
            key = (min(e), max(e))
            if key not in edges:
                edges[key] = npts + len(edges)
    nfine = npts + len(edges)
    S = np.full((nfine, npts), np.nan)
    neighbours: dict[int, list[int]] = {}
    for a, b in nxt:
        neighbours.setdefault(a, []).append(b)
    for v in range(npts):
        ring = neighbours.get(v, [])
        closed = all((v, b) in nxt and (b, v) in nxt for b in ring)
        if closed and ring:
            n = len(ring)
            beta = loop_beta(n)
            S[v] = 0.0
            S[v, v] = 1.0 - n * beta
            S[v, ring] += beta
    for (a, b), m in edges.items():
        if (a, b) in nxt and (b, a) in nxt:
            S[m] = 0.0
            S[m, [a, b]] = 0.375
            S[m, nxt[(a, b)]] += 0.125
            S[m, nxt[(b, a)]] += 0.125
    fine = []
    for a, b, c in tris:
        ab = edges[(min(a, b), max(a, b))]
        bc = edges[(min(b, c), max(b, c))]
        ca = edges[(min(c, a), max(c, a))]
        fine += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (bc, ca, ab)]
    return S, fine, edges


@cache
def _regular_permutation() -> tuple[int, ...]:
    """Index in Stam's order of each point of the canonical regular patch."""
    tris = canonical_patch_triangles(6)
    nxt = _next_ccw_map(tris)
    pos: dict[int, np.ndarray] = {0: np.zeros(2), 1: np.array([1.0, 0.0]),
                                  2: np.array([0.0, 1.0])}
    rot = np.array([[0.0, -1.0], [1.0, 1.0]])  # 60 degrees on the lattice
    changed = True
    while changed:
        changed = False
        for (a, b), c in nxt.items():
            if a in pos and b in pos and c not in pos:
                pos[c] = pos[a] + rot @ (pos[b] - pos[a])
                changed = True
    perm = []
    for k in range(12):
        d = np.abs(STAM_LATTICE - pos[k]).sum(axis=1)
        perm.append(int(np.argmin(d)))
    assert sorted(perm) == list(range(12))
    return tuple(perm)


def regular_basis(v: float, w: float) -> np.ndarray:
    """Regular-patch basis ``(6, 12)`` in :func:`patch_order` order."""
    return box_spline_basis(v, w)[:, list(_regular_permutation())]


@cache
def _irregular_step(valence: int):
    """Subdivision of the canonical patch and its four child patches.

    Returns ``(child_matrices, child_valence)``: for child ``k`` the matrix
    ``(n_k, N + 6)`` mapping the parent patch to the child's patch (in
    patch order) and the valence of the child's first vertex.
    """
    npts = valence + 6
    tris = canonical_patch_triangles(valence)
    S, fine, edges = _subdivide_patch(tris, npts)
    nxt = _next_ccw_map(fine)

    def e(a: int, b: int) -> int:
        return edges[(min(a, b), max(a, b))]

    children = [((0, e(0, 1), e(0, 2)), valence), ((e(0, 1), 1, e(1, 2)), 6),
                ((e(0, 2), e(1, 2), 2), 6), ((e(1, 2), e(0, 2), e(0, 1)), 6)]
    mats = []
    for tri, val in children:
        order = _order_from_map(nxt, tri, val)
        M = S[order]
        if np.isnan(M).any():
            raise RuntimeError("child patch not contained in the subdivided patch")
        mats.append(M)
    return tuple(mats), tuple(val for _, val in children)


def patch_basis(valence: int, v: float, w: float) -> np.ndarray:
    """Exact limit basis of an ``N + 6`` patch at ``(v, w)``.

    Parameters
    ----------
    valence
        Valence ``N`` of the first vertex; the other two must be regular.
    v, w
        Parameter point, ``v, w >= 0``, ``v + w <= 1``, not ``(0, 0)`` when
        ``N != 6`` (use :func:`limit_weight` for vertex positions).

    Returns
    -------
    ndarray, shape (6, N + 6)
        Rows: value, d/dv, d/dw, d2/dv2, d2/dw2, d2/dvdw.
    """
    if valence == 6:
        return regular_basis(v, w)
    if v == 0.0 and w == 0.0:
        raise ValueError("derivatives at an extraordinary vertex are not defined")
    mats, _ = _irregular_step(valence)
    chain = np.eye(valence + 6)
    s1, s2 = 1.0, 1.0  # scale of first and second derivatives
    while True:
        k, v, w, sign = child_of(v, w)
        chain = mats[k] @ chain
        s1, s2 = 2 * sign * s1, 4 * s2
        if k != 0:
            B = regular_basis(v, w) @ chain
            B[1:3] *= s1
            B[3:6] *= s2
            return B


def child_of(v: float, w: float) -> tuple[int, float, float, float]:
    """Child triangle of one Loop step containing ``(v, w)``.

    Returns ``(k, v', w', sign)``: child 0 at ``v0``, 1 at ``v1``, 2 at ``v2``,
    3 the middle one (rotated by 180 degrees); ``(v', w')`` are its own
    coordinates, ``d/dv = 2 sign d/dv'`` and ``d2/dv2 = 4 d2/dv'2``.
    """
    if v + w <= 0.5:
        return 0, 2 * v, 2 * w, 1.0
    if v >= 0.5:
        return 1, 2 * v - 1, 2 * w, 1.0
    if w >= 0.5:
        return 2, 2 * v, 2 * w - 1, 1.0
    return 3, 1 - 2 * v, 1 - 2 * w, -1.0


def patch_order(next_ccw, v0: np.ndarray, v1: np.ndarray, v2: np.ndarray,
                valence: int) -> np.ndarray:
    """Patch vertex lists of many triangles whose first vertex has valence N.

    Parameters
    ----------
    next_ccw
        Vectorised callable ``(a, b) -> c`` giving, for each directed edge
        ``a -> b`` of the oriented mesh, the third vertex of its triangle.
    v0, v1, v2
        Vertex arrays of the triangles (counter-clockwise, ``v0`` possibly
        extraordinary).
    valence
        Valence of every ``v0``.

    Returns
    -------
    ndarray, shape (n, valence + 6)
    """
    cols = [v0, v1]
    for _ in range(valence - 1):
        cols.append(next_ccw(v0, cols[-1]))
    x = next_ccw(v1, cols[-1])
    y = next_ccw(v1, x)
    z = next_ccw(v1, y)
    p = next_ccw(v2, z)
    q = next_ccw(v2, p)
    return np.stack([*cols, x, y, z, p, q], axis=1)
