"""Closed triangle surface meshes: icospheres, gmsh surfaces, validation.

A mesh here is a pair ``(points, triangles)``: ``points`` (n, 3) float,
``triangles`` (m, 3) int, every triangle counter-clockwise seen from outside
(normals point outward).  All functions are serial; distribution over ranks is
done by :mod:`pshell.shell.distributed`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from pshell.errors import InputError
from pshell.shell.subdivision import loop_beta

MAX_VALENCE = 12


@dataclass(frozen=True)
class SurfaceMesh:
    """A closed, oriented, manifold triangle mesh (the control mesh)."""

    points: np.ndarray
    triangles: np.ndarray

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])


def icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """Unit icosahedron, outward counter-clockwise triangles."""
    t = (1.0 + 5.0**0.5) / 2.0
    p = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
                  [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
                  [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
                  [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
                  [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    return p / np.linalg.norm(p, axis=1, keepdims=True), f


def edge_table(tris: np.ndarray, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges and, per triangle corner, the edge opposite.

    Returns ``edges`` (e, 2) with ``edges[:,0] < edges[:,1]`` and ``tri_edges``
    (m, 3): ``tri_edges[t, k]`` is the edge from corner ``k`` to ``k+1``.
    """
    a = tris.reshape(-1)
    b = np.roll(tris, -1, axis=1).reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo.astype(np.int64) * n_points + hi
    uniq, inv = np.unique(key, return_inverse=True)
    edges = np.stack([uniq // n_points, uniq % n_points], axis=1)
    return edges, inv.reshape(-1, 3)


def midpoint_refine(points: np.ndarray, tris: np.ndarray):
    """Split every triangle into four; returns new points, triangles, edges."""
    n = points.shape[0]
    edges, te = edge_table(tris, n)
    mid = 0.5 * (points[edges[:, 0]] + points[edges[:, 1]])
    new_points = np.vstack([points, mid])
    a, b, c = tris.T
    ab, bc, ca = (te[:, 0] + n), (te[:, 1] + n), (te[:, 2] + n)
    new_tris = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
                               np.stack([ca, bc, c], 1), np.stack([bc, ca, ab], 1)])
    return new_points, new_tris, edges


def icosphere(level: int, radius: float = 1.0) -> SurfaceMesh:
    """Icosphere: the icosahedron refined ``level`` times, projected on the sphere.

    Level ``k`` has ``20 * 4**k`` triangles and ``10 * 4**k + 2`` vertices.
    """
    if not isinstance(level, (int, np.integer)) or not 0 <= level <= 7:
        raise InputError(f"icosphere level must be an integer in 0..7, got {level!r}")
    p, f = icosahedron()
    for _ in range(level):
        p, f, _e = midpoint_refine(p, f)
        p /= np.linalg.norm(p, axis=1, keepdims=True)
    return SurfaceMesh(radius * p, f.astype(np.int64))


def loop_refine(mesh: SurfaceMesh) -> SurfaceMesh:
    """One step of Loop subdivision (topology and control points)."""
    p, t = mesh.points, mesh.triangles
    n = p.shape[0]
    edges, te = edge_table(t, n)
    nxt = NextCCW(t, n)
    opp1 = nxt(edges[:, 0], edges[:, 1])
    opp2 = nxt(edges[:, 1], edges[:, 0])
    mid = (0.375 * (p[edges[:, 0]] + p[edges[:, 1]])
           + 0.125 * (p[opp1] + p[opp2]))
    val = np.bincount(edges.ravel(), minlength=n)
    nbr_sum = np.zeros_like(p)
    np.add.at(nbr_sum, edges[:, 0], p[edges[:, 1]])
    np.add.at(nbr_sum, edges[:, 1], p[edges[:, 0]])
    beta = np.array([loop_beta(int(k)) for k in val])
    vert = (1.0 - val * beta)[:, None] * p + beta[:, None] * nbr_sum
    new_p, new_t, _ = midpoint_refine(p, t)
    new_p[:n] = vert
    new_p[n:] = mid
    return SurfaceMesh(new_p, new_t)


class NextCCW:
    """Vectorised map ``(a, b) -> c`` for directed edges of oriented triangles."""

    def __init__(self, tris: np.ndarray, n_points: int):
        a = tris.reshape(-1)
        b = np.roll(tris, -1, axis=1).reshape(-1)
        c = np.roll(tris, -2, axis=1).reshape(-1)
        self.n = int(n_points)
        key = a.astype(np.int64) * self.n + b
        order = np.argsort(key)
        self.keys = key[order]
        self.vals = c[order]

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        key = np.asarray(a, dtype=np.int64) * self.n + np.asarray(b)
        i = np.searchsorted(self.keys, key)
        i = np.minimum(i, self.keys.size - 1)
        if not np.all(self.keys[i] == key):
            raise KeyError("directed edge not in mesh")
        return self.vals[i]


def valences(tris: np.ndarray, n_points: int) -> np.ndarray:
    """Number of triangles at each vertex (= valence on a closed manifold)."""
    return np.bincount(tris.ravel(), minlength=n_points)


def validate(points: np.ndarray, tris: np.ndarray, source: str = "mesh") -> SurfaceMesh:
    """Check a surface mesh and orient it outward.

    Raises :class:`InputError` if the mesh is empty, has degenerate or
    repeated triangles, is open (an edge with one triangle), non-manifold
    (an edge with more than two, or a vertex whose triangles do not form one
    fan), inconsistently oriented, or has a vertex of valence < 3 or
    > ``MAX_VALENCE``.  Unused points are dropped.  If the enclosed signed
    volume is negative every triangle is flipped.
    """
    points = np.asarray(points, dtype=float)
    tris = np.asarray(tris, dtype=np.int64)
    if points.ndim != 2 or points.shape[1] != 3 or tris.ndim != 2 or tris.shape[1] != 3 \
            or tris.shape[0] < 4:
        raise InputError(f"{source}: need a surface of at least 4 triangles with 3-D points")
    if not np.isfinite(points).all():
        raise InputError(f"{source}: point coordinates must be finite numbers")
    if tris.min() < 0 or tris.max() >= points.shape[0]:
        raise InputError(f"{source}: triangle refers to a point that does not exist")
    used = np.unique(tris)
    remap = -np.ones(points.shape[0], dtype=np.int64)
    remap[used] = np.arange(used.size)
    points, tris = points[used], remap[tris]
    n = points.shape[0]
    if (np.diff(np.sort(tris, axis=1), axis=1) == 0).any():
        raise InputError(f"{source}: degenerate triangle (repeated vertex)")
    a = tris.reshape(-1)
    b = np.roll(tris, -1, axis=1).reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    ukey, count = np.unique(lo * n + hi, return_counts=True)
    if (count == 1).any():
        raise InputError(f"{source}: surface is open ({int((count == 1).sum())} boundary "
                         "edges); a closed surface is required")
    if (count > 2).any():
        raise InputError(f"{source}: non-manifold edge shared by more than two triangles")
    dkey = a * n + b
    if np.unique(dkey).size != dkey.size:
        raise InputError(f"{source}: triangles are inconsistently oriented")
    edges = np.stack([ukey // n, ukey % n], axis=1)
    val = valences(tris, n)
    nedge = np.bincount(edges.ravel(), minlength=n)
    if (val != nedge).any():
        raise InputError(f"{source}: non-manifold vertex (its triangles form several fans)")
    if val.min() < 3 or val.max() > MAX_VALENCE:
        raise InputError(f"{source}: vertex valence {int(val.min())}..{int(val.max())} "
                         f"outside the supported 3..{MAX_VALENCE}")
    # every vertex's triangles must form a single fan (no pinched vertices)
    nxt = NextCCW(tris, n)
    first = np.zeros(n, dtype=np.int64)
    first[tris[:, 0]] = tris[:, 1]
    first[tris[:, 1]] = tris[:, 2]
    first[tris[:, 2]] = tris[:, 0]
    cur = first.copy()
    cycle = np.zeros(n, dtype=np.int64)
    verts = np.arange(n)
    for step in range(1, MAX_VALENCE + 1):
        cur = nxt(verts, cur)
        cycle[(cycle == 0) & (cur == first)] = step
    if (cycle != val).any():
        raise InputError(f"{source}: non-manifold (pinched) vertex: its triangles form "
                         "several fans")
    # Components: a single closed sheet is required.
    euler = n - edges.shape[0] + tris.shape[0]
    if euler != 2:
        raise InputError(f"{source}: surface must be one closed sphere-like sheet "
                         f"(Euler characteristic {euler}, expected 2)")
    p0, p1, p2 = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    area2 = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
    if (area2 <= 1e-14 * np.max(np.abs(points)) ** 2).any():
        raise InputError(f"{source}: triangle of zero area")
    vol = np.einsum("ij,ij->i", p0, np.cross(p1, p2)).sum() / 6.0
    if vol < 0:
        tris = tris[:, [0, 2, 1]]
    return SurfaceMesh(points, tris)


def needs_refinement(mesh: SurfaceMesh) -> bool:
    """True if a triangle touches more than one extraordinary vertex."""
    extra = valences(mesh.triangles, mesh.n_points) != 6
    return bool((extra[mesh.triangles].sum(axis=1) > 1).any())


def renumber(mesh: SurfaceMesh) -> SurfaceMesh:
    """Reverse Cuthill-McKee order of the vertices, triangles sorted by vertex.

    Neighbouring vertices get nearby numbers, which keeps the gathers and
    scatters of the assembly kernels in cache.  Deterministic.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    n = mesh.n_points
    edges, _ = edge_table(mesh.triangles, n)
    adj = sp.coo_matrix((np.ones(2 * len(edges)), (np.r_[edges[:, 0], edges[:, 1]],
                                                     np.r_[edges[:, 1], edges[:, 0]])),
                        shape=(n, n)).tocsr()
    perm = reverse_cuthill_mckee(adj, symmetric_mode=True)
    inv = np.empty(n, dtype=np.int64)
    inv[perm] = np.arange(n)
    tris = inv[mesh.triangles]
    order = np.lexsort((tris.max(axis=1), tris.min(axis=1)))
    return SurfaceMesh(mesh.points[perm], tris[order])


def prepare(mesh: SurfaceMesh) -> SurfaceMesh:
    """Loop-refine once where needed (see :func:`needs_refinement`), renumber."""
    if needs_refinement(mesh):
        mesh = loop_refine(mesh)
    return renumber(mesh)


def _gmsh_arrays():
    import gmsh

    gmsh.model.mesh.removeDuplicateNodes()
    tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = np.asarray(coords).reshape(-1, 3)
    types, _etags, enodes = gmsh.model.mesh.getElements(dim=2)
    tris = []
    for ty, nodes in zip(types, enodes, strict=True):
        if ty != 2:
            raise InputError("mesh file: only linear triangles (gmsh type 2) are supported")
        tris.append(np.asarray(nodes, dtype=np.int64).reshape(-1, 3))
    if not tris:
        raise InputError("mesh file: no triangles found")
    index = -np.ones(int(tags.max()) + 1, dtype=np.int64)
    index[np.asarray(tags, dtype=np.int64)] = np.arange(tags.size)
    return coords, index[np.concatenate(tris)]


def _with_gmsh(build):
    """Run ``build(gmsh)`` in a fresh gmsh session and return its triangles."""
    import gmsh

    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 0)
        gmsh.model.add("pshell")
        build(gmsh)
        return _gmsh_arrays()
    finally:
        gmsh.finalize()


def gmsh_spheroid(a: float, c: float, size: float) -> SurfaceMesh:
    """Spheroid with equatorial semi-axis ``a`` and polar (z) semi-axis ``c``.

    Meshed by gmsh (OpenCASCADE sphere scaled along z) with target element
    size ``size``; ``a == c`` gives a sphere.
    """
    for name, val in (("semi-axis a", a), ("semi-axis c", c), ("mesh size", size)):
        if not np.isfinite(val) or val <= 0:
            raise InputError(f"{name} must be a positive number, got {val!r}")
    if size > 0.5 * min(a, c):
        raise InputError(f"mesh size {size} too coarse: must be <= half the smallest "
                         f"semi-axis ({0.5 * min(a, c)})")

    def build(gmsh):
        tag = gmsh.model.occ.addSphere(0, 0, 0, a)
        if c != a:
            gmsh.model.occ.dilate([(3, tag)], 0, 0, 0, 1, 1, c / a)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMin", size)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)

    p, t = _with_gmsh(build)
    return validate(p, t, "gmsh spheroid")


def gmsh_sphere(radius: float, size: float) -> SurfaceMesh:
    """OpenCASCADE sphere of given radius meshed by gmsh."""
    return gmsh_spheroid(radius, radius, size)


def read_mesh(path: str) -> SurfaceMesh:
    """Read a closed triangle surface from a gmsh ``.msh`` file."""
    if not os.path.isfile(path):
        raise InputError(f"mesh file {path!r} does not exist")

    def build(gmsh):
        try:
            gmsh.open(path)
        except Exception as exc:  # gmsh raises a bare Exception on parse errors
            raise InputError(f"mesh file {path!r} could not be read by gmsh: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'parse error'}"
                             ) from None

    try:
        p, t = _with_gmsh(build)
    except InputError as err:
        if str(err).startswith("mesh file:"):
            raise InputError(f"mesh file {path!r}: {str(err)[11:]}") from None
        raise
    return validate(p, t, f"mesh file {path!r}")
