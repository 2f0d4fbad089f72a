"""Pictures of a deformed closed shell (matplotlib 3-d, no MPI).

:func:`render_shape` draws a triangulated surface coloured by a per-vertex
scalar (typically the radial displacement over the thickness, ``w / h``) in
two orthographic views: along the polar axis from above and from the side,
perpendicular to it.  Each triangle is filled with the mean of its three
vertex values on a diverging colour map centred at zero, so inward (negative)
and outward (positive) displacements have opposite hues of equal strength.
The drawing itself is :func:`draw_shape` (into a given 3-D Axes, on the
triangles :func:`shape_faces` prepares), shared with figures of many panels
such as the gallery of a sweep's final shapes (:mod:`pshell.plots.phase`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pshell.errors import InputError

CMAP = "RdBu_r"


def view_frame(axis: Sequence[float]) -> np.ndarray:
    """Rows ``(e1, e2, a)``: a right-handed orthonormal frame with ``a ∥ axis``."""
    a = np.asarray(axis, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or not np.linalg.norm(a) > 0:
        raise InputError(f"axis must be a non-zero 3-vector, got {axis!r}")
    a = a / np.linalg.norm(a)
    # the coordinate direction least aligned with a seeds e1
    seed = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = seed - (seed @ a) * a
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return np.stack([e1, e2, a])


def _check(points: np.ndarray, tris: np.ndarray, colour: np.ndarray):
    """Validated float points (n, 3), int triangles (m, 3), float colour (n,)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise InputError(f"points must have shape (n, 3), got {p.shape}")
    t = np.asarray(tris)
    if t.ndim != 2 or t.shape[1] != 3 or len(t) == 0 or t.dtype.kind not in "iu":
        raise InputError(f"triangles must be integers of shape (m, 3), got {t.dtype} {t.shape}")
    if t.min() < 0 or t.max() >= len(p):
        raise InputError(f"triangle vertex indices must lie in [0, {len(p) - 1}]")
    c = np.asarray(colour, dtype=np.float64).reshape(-1)
    if c.shape != (len(p),):
        raise InputError(f"colour must have one value per point ({len(p)}), got {c.size}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(c))):
        raise InputError("points and colour must be finite")
    return p, t.astype(np.int64), c


def shape_faces(points: np.ndarray, tris: np.ndarray, colour: np.ndarray,
                axis: Sequence[float] = (0, 0, 1)):
    """The triangles of a surface in the view frame, and their colour values.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Vertex positions.
    tris : ndarray, shape (m, 3)
        Vertex indices of the triangles (integers).
    colour : ndarray, shape (n,)
        Per-vertex scalar.
    axis : sequence of 3 floats
        The polar axis (need not be normalised).

    Returns
    -------
    q : ndarray, shape (n, 3)
        The points in the frame ``(e1, e2, a)`` (:func:`view_frame`).
    faces : ndarray, shape (m, 3, 3)
        The corners of each triangle in that frame.
    face_val : ndarray, shape (m,)
        The mean of the three vertex values of each triangle.

    Raises
    ------
    InputError
        Malformed arrays or a zero axis.
    """
    p, t, c = _check(points, tris, colour)
    q = p @ view_frame(axis).T                # coordinates in (e1, e2, a)
    return q, q[t], c[t].mean(axis=1)


def symmetric_norm(values: np.ndarray):
    """A matplotlib ``Normalize`` with limits ``±max |values|`` (``±1`` when all are 0)."""
    from matplotlib.colors import Normalize

    v = np.asarray(values, dtype=np.float64)
    vmax = float(np.max(np.abs(v))) if v.size else 0.0
    vmax = vmax if vmax > 0 else 1.0
    return Normalize(vmin=-vmax, vmax=vmax)


def draw_shape(ax, q: np.ndarray, faces: np.ndarray, face_val: np.ndarray, norm,
               elev: float = 90.0, azim: float = -90.0, title: str = "",
               cmap: str = CMAP, linewidth: float = 0.15, zoom: float = 1.0) -> None:
    """Draw a triangulated surface into a 3-D matplotlib Axes.

    The triangles are filled with the colour of their value under ``norm``
    on ``cmap``; the three axis limits are equal and centred on the shape (a
    cubic box, orthographic projection, no axis lines), so the shape is not
    distorted.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D
        The Axes to draw into (``projection="3d"``).
    q, faces, face_val : ndarray
        The output of :func:`shape_faces`.
    norm : matplotlib.colors.Normalize
        Maps the triangle values to ``[0, 1]`` (e.g. :func:`symmetric_norm`).
    elev, azim : float
        The view direction (degrees, as ``Axes3D.view_init``): the camera
        looks at the shape from ``(cos elev cos azim, cos elev sin azim,
        sin elev)`` in the frame of ``q``.
    title : str
        Title of the Axes (none when empty).
    cmap : str
        Colour map name.
    linewidth : float
        Width of the triangle edges (drawn in the face colour to hide seams).
    zoom : float
        Magnification of the box in its Axes (``Axes3D.set_box_aspect``).
    """
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    rgba = plt.get_cmap(cmap)(norm(face_val))
    lo, hi = q.min(axis=0), q.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo)) or 1.0
    ax.add_collection3d(Poly3DCollection(faces, facecolors=rgba, edgecolors=rgba,
                                         linewidths=linewidth))
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1), zoom=zoom)
    ax.set_proj_type("ortho")
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)


def render_shape(points: np.ndarray, tris: np.ndarray, colour: np.ndarray, path: str,
                 title: str = "", axis: Sequence[float] = (0, 0, 1),
                 label: str = "radial displacement / h") -> None:
    """Draw a deformed closed surface in two views into a PNG (atomically).

    The points are expressed in a right-handed frame ``(e1, e2, a)`` with
    ``a = axis / |axis|``; view 1 looks down ``−a`` (from above the pole
    ``+a``), view 2 looks along ``e2`` (from the side, ``a`` pointing up).
    Triangle ``k`` with vertices ``(i, j, l)`` gets the value
    ``(c_i + c_j + c_l) / 3``, mapped on a diverging colour map with
    symmetric limits ``±max_k |c̄_k|``.  Both views share equal limits on all
    three axes and a cubic box, so the shape is not distorted.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Deformed vertex positions (any length unit, e.g. units of ``R``).
    tris : ndarray, shape (m, 3)
        Vertex indices of the triangles (integers).
    colour : ndarray, shape (n,)
        Per-vertex scalar, e.g. the radial displacement over the thickness.
    path : str
        Output PNG file; written under a temporary name and renamed.
    title : str
        Figure title (none when empty).
    axis : sequence of 3 floats
        The polar axis of the views (need not be normalised).
    label : str
        Label of the colour bar.

    Raises
    ------
    InputError
        Malformed arrays or a zero axis.
    """
    q, faces, face_val = shape_faces(points, tris, colour, axis)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable

    from pshell.io import atomic_path

    norm = symmetric_norm(face_val)
    fig = plt.figure(figsize=(10.0, 4.8))
    views = (("view along the axis", 90.0, -90.0), ("side view", 0.0, -90.0))
    for k, (name, elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        draw_shape(ax, q, faces, face_val, norm, elev=elev, azim=azim, title=name)
    fig.subplots_adjust(left=0.0, right=0.86, bottom=0.02, top=0.9, wspace=0.0)
    cax = fig.add_axes([0.88, 0.15, 0.02, 0.65])
    fig.colorbar(ScalarMappable(norm=norm, cmap=plt.get_cmap(CMAP)), cax=cax, label=label)
    if title:
        fig.suptitle(title, fontsize=10)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=130, format="png")
    finally:
        plt.close(fig)
