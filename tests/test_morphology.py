"""Shape classification of deflated shells (pshell.analysis.morphology) on
synthetic icospheres with known dimples."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from pshell.analysis.morphology import (
    Morphology,
    classify,
    hull_depth,
    track_transient,
    vertex_areas,
)

TETRA = [(1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)]


@functools.cache
def icosphere(level: int) -> tuple[np.ndarray, np.ndarray]:
    """Icosahedron subdivided ``level`` times, projected on the unit sphere
    (``10 * 4**level + 2`` vertices, outward-oriented triangles)."""
    t = (1.0 + 5.0 ** 0.5) / 2.0
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]])
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]])
    v = v / np.linalg.norm(v, axis=1)[:, None]
    for _ in range(level):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        edges, inv = np.unique(e, axis=0, return_inverse=True)
        mid = v[edges[:, 0]] + v[edges[:, 1]]
        v = np.vstack([v, mid / np.linalg.norm(mid, axis=1)[:, None]])
        m = inv.reshape(3, -1).T + len(v) - len(edges)     # midpoints of (01, 12, 20)
        a, b, c = f.T
        f = np.vstack([np.c_[a, m[:, 0], m[:, 2]], np.c_[b, m[:, 1], m[:, 0]],
                       np.c_[c, m[:, 2], m[:, 1]], m])
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def unit(c) -> np.ndarray:
    c = np.asarray(c, dtype=float)
    return c / np.linalg.norm(c)


def invert_caps(X: np.ndarray, centres, alpha: float) -> np.ndarray:
    """Mirror the caps ``d . c > cos(alpha)`` through their base planes."""
    x = X.copy()
    d = X / np.linalg.norm(X, axis=1)[:, None]
    for c in map(unit, centres):
        inside = d @ c > np.cos(alpha)
        x[inside] -= 2.0 * (x[inside] @ c - np.cos(alpha))[:, None] * c
    return x


def frame(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = np.cross(c, [0.3, -0.5, 0.8])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(c, e1)


def polygon_dimple(X: np.ndarray, c, n_corners: int, rho: float = 0.6, phi0: float = 0.4,
                   push: float = 0.3) -> np.ndarray:
    """Push in the points whose angular position around ``c`` lies inside a
    regular ``n_corners``-gon of angular circumradius ``rho`` (a circle of
    radius ``rho`` for ``n_corners = 0``): radius scaled by
    ``1 - push * (1 - s^2)``, with ``s`` the polygon's radial coordinate."""
    c = unit(c)
    e1, e2 = frame(c)
    r = np.arccos(np.clip(X @ c, -1.0, 1.0))
    phi = np.arctan2(X @ e2, X @ e1)
    if n_corners:
        w = 2.0 * np.pi / n_corners
        edge = rho * np.cos(np.pi / n_corners) / np.cos(np.mod(phi - phi0, w) - np.pi / n_corners)
    else:
        edge = np.full(len(X), rho)
    s = r / edge
    bump = np.where(s < 1.0, 1.0 - s * s, 0.0)
    return X * (1.0 - push * bump)[:, None]


def angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(unit(a) @ unit(b), -1.0, 1.0))))


# ----------------------------------------------------------------------------- primitives


def test_vertex_areas_sum_to_total_area():
    X, f = icosphere(3)
    x = X * [1.0, 0.7, 1.3]
    total = 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]),
                                 axis=1).sum()
    a = vertex_areas(x, f)
    assert a.shape == (len(x),)
    assert np.all(a > 0)
    assert a.sum() == pytest.approx(total, rel=1e-12)
    assert vertex_areas(X, f).sum() == pytest.approx(4 * np.pi, rel=2e-2)


def test_hull_depth_of_cube_with_interior_points():
    cube = np.array([[i, j, k] for i in (0.0, 1.0) for j in (0.0, 1.0) for k in (0.0, 1.0)])
    d = 0.123
    inner = np.array([[0.5, 0.5, 1.0 - d],      # pushed in by d below the top face
                      [0.5, 0.5, 0.5],          # centre: 0.5 from every face
                      [0.5, 0.0, 0.5]])         # on a face, not a hull vertex
    depth = hull_depth(np.vstack([cube, inner]))
    assert np.all(depth[:8] == 0.0)
    assert depth[8] == pytest.approx(d, abs=1e-12)
    assert depth[9] == pytest.approx(0.5, abs=1e-12)
    assert depth[10] == pytest.approx(0.0, abs=1e-12)


def test_hull_depth_matches_brute_force():
    X, f = icosphere(4)
    rng = np.random.default_rng(3)
    x = invert_caps(X, [(0, 0, 1), (1, 0, 0)], np.radians(40))
    x = x * (1.0 + 2e-3 * rng.standard_normal(len(x)))[:, None]
    from scipy.spatial import ConvexHull

    eq = ConvexHull(x).equations
    brute = np.maximum((-eq[:, 3][None, :] - x @ eq[:, :3].T).min(axis=1), 0.0)
    depth = hull_depth(x)
    np.testing.assert_allclose(depth, brute, rtol=0, atol=1e-12)
    assert depth.max() > 0.2


def test_hull_depth_sphere_is_zero():
    X, _ = icosphere(3)
    np.testing.assert_allclose(hull_depth(X), 0.0, atol=1e-12)


def test_track_transient():
    assert track_transient([0, 1, 3, 2, 1]) == (True, 3)
    assert track_transient([0, 1, 1]) == (False, 1)
    assert track_transient([]) == (False, 0)
    assert track_transient([2]) == (False, 2)


# ----------------------------------------------------------------------------- classify


def test_sphere_has_no_indentation():
    X, f = icosphere(4)
    m = classify(X, X.copy(), f)
    assert isinstance(m, Morphology)
    assert m.phase == "none"
    assert m.n_indentations == 0 and m.indentations == ()
    assert m.ridge_corners == 0
    assert m.elongation == pytest.approx(1.0, abs=1e-2)
    np.testing.assert_allclose(m.principal_axes, 1.0, atol=2e-2)
    assert m.as_dict() == {"n_indentations": 0, "ridge_corners": 0, "phase": "none",
                           "elongation": m.elongation, "depth_max": 0.0,
                           "indentation_area": 0.0}


def test_single_polar_cap():
    X, f = icosphere(4)
    alpha = np.radians(60)
    m = classify(X, invert_caps(X, [(0, 0, 1)], alpha), f)
    assert m.phase == "single" and m.n_indentations == 1
    (dimple,) = m.indentations
    assert dimple.location == "polar"
    assert angle_deg(dimple.centre, (0, 0, 1)) < 3.0
    assert dimple.polar_angle < 3.0
    assert np.linalg.norm(dimple.centre) == pytest.approx(1.0)
    # the hull over the inverted cap is its base plane: the apex lies 1 - cos(alpha) below it
    assert dimple.depth == pytest.approx(1.0 - np.cos(alpha), rel=0.05)
    # the region (depth > threshold) is nearly the whole cap, 2 pi (1 - cos alpha)
    assert 0.8 * 2 * np.pi * (1 - np.cos(alpha)) < dimple.area < 2 * np.pi * (1 - np.cos(alpha))
    assert dimple.n_vertices > 0
    assert dimple.ridge_corners == 0
    d = m.as_dict()
    assert d["n_indentations"] == 1 and d["phase"] == "single"
    assert d["depth_max"] == dimple.depth and d["indentation_area"] == dimple.area


def test_south_pole_is_polar_too():
    X, f = icosphere(3)
    m = classify(X, invert_caps(X, [(0, 0, -1)], np.radians(50)), f)
    assert m.phase == "single"
    assert m.indentations[0].polar_angle > 177.0
    assert m.indentations[0].location == "polar"


def test_axis_is_normalised_and_used():
    X, f = icosphere(3)
    x = invert_caps(X, [(1, 0, 0)], np.radians(50))
    assert classify(X, x, f).indentations[0].location == "equatorial"
    along = classify(X, x, f, axis=(5.0, 0.0, 0.0)).indentations[0]
    assert along.location == "polar" and along.polar_angle < 3.0
    tilted = classify(X, x, f, axis=(1.0, 0.0, 1.0)).indentations[0]
    assert tilted.location == "other" and tilted.polar_angle == pytest.approx(45.0, abs=3.0)


def test_two_opposite_caps_are_double():
    X, f = icosphere(4)
    m = classify(X, invert_caps(X, [(0, 0, 1), (0, 0, -1)], np.radians(50)), f)
    assert m.phase == "double" and m.n_indentations == 2
    assert all(d.location == "polar" for d in m.indentations)
    assert angle_deg(m.indentations[0].centre, m.indentations[1].centre) > 175.0


def test_two_caps_at_right_angle_are_multiple():
    X, f = icosphere(4)
    m = classify(X, invert_caps(X, [(0, 0, 1), (1, 0, 0)], np.radians(40)), f)
    assert m.phase == "multiple" and m.n_indentations == 2
    assert angle_deg(m.indentations[0].centre, m.indentations[1].centre) == pytest.approx(
        90.0, abs=3.0)


def test_three_equatorial_caps():
    X, f = icosphere(4)
    centres = [(np.cos(t), np.sin(t), 0.0) for t in (0.3, 0.3 + 2 * np.pi / 3, 0.3 + 4 * np.pi / 3)]
    m = classify(X, invert_caps(X, centres, np.radians(40)), f)
    assert m.phase == "multiple" and m.n_indentations == 3
    assert all(d.location == "equatorial" for d in m.indentations)
    assert all(abs(d.polar_angle - 90.0) < 3.0 for d in m.indentations)
    found = np.array([d.centre for d in m.indentations])
    for c in centres:
        assert min(angle_deg(c, g) for g in found) < 3.0


def test_four_tetrahedral_caps():
    X, f = icosphere(4)
    m = classify(X, invert_caps(X, TETRA, np.radians(40)), f)
    assert m.phase == "multiple" and m.n_indentations == 4
    areas = [d.area for d in m.indentations]
    assert areas == sorted(areas, reverse=True)
    assert max(areas) / min(areas) < 1.2
    # a tetrahedral arrangement is isotropic: the gyration tensor stays spherical
    assert m.elongation == pytest.approx(1.0, abs=1e-2)


def test_indentations_are_sorted_by_area():
    X, f = icosphere(4)
    x = invert_caps(invert_caps(X, [(0, 0, 1)], np.radians(35)), [(0, 0, -1)], np.radians(55))
    m = classify(X, x, f)
    assert m.n_indentations == 2
    big, small = m.indentations
    assert big.area > small.area
    assert big.centre[2] < 0 < small.centre[2]


def test_ripples_do_not_split_a_cap():
    X, f = icosphere(4)
    rng = np.random.default_rng(7)
    threshold = 0.02
    x = invert_caps(X, [(0, 0, 1)], np.radians(55))
    x = x * (1.0 + 0.2 * threshold * rng.uniform(-1.0, 1.0, len(x)))[:, None]
    m = classify(X, x, f, threshold=threshold)
    assert m.n_indentations == 1 and m.phase == "single"
    assert m.indentations[0].location == "polar"


def test_ripples_alone_are_no_indentation():
    X, f = icosphere(4)
    rng = np.random.default_rng(8)
    x = X * (1.0 + 0.2 * 0.02 * rng.uniform(-1.0, 1.0, len(X)))[:, None]
    assert classify(X, x, f).phase == "none"


def test_tiny_cap_below_min_area_is_ignored():
    X, f = icosphere(4)
    x = invert_caps(X, [(0.2, 0.1, 1.0)], np.radians(12))
    # region depth > 0.005: about a disc of 10 degrees, area ~0.1 < default 0.04 pi
    assert classify(X, x, f, threshold=0.005).n_indentations == 0
    m = classify(X, x, f, threshold=0.005, min_area=0.02)
    assert m.n_indentations == 1
    assert m.indentations[0].area < 0.04 * np.pi


def test_small_caps_beside_a_large_one_are_ripples():
    """Dimple-sized depressions beside a deep indentation (a tenth of its area
    or less) do not make the shape "multiple"; with the fraction switched off they
    are counted, and caps of comparable size always are."""
    X, f = icosphere(4)
    big = invert_caps(X, [(0, 0, -1)], np.radians(55))
    rim = [(np.cos(p), np.sin(p), 0.55) for p in np.linspace(0, 2 * np.pi, 4, endpoint=False)]
    x = invert_caps(big, rim, np.radians(12))
    m = classify(X, x, f, threshold=0.005, min_area=0.02)
    assert m.phase == "single" and m.n_indentations == 1
    m0 = classify(X, x, f, threshold=0.005, min_area=0.02, min_area_fraction=0.0)
    assert m0.n_indentations == 5 and m0.phase == "multiple"
    assert all(i.area < 0.1 * m0.indentations[0].area for i in m0.indentations[1:])
    three = invert_caps(X, [(1, 0, 0), (-0.5, 0.866, 0), (-0.5, -0.866, 0)], np.radians(30))
    assert classify(X, three, f, threshold=0.005, min_area=0.02).n_indentations == 3


def _wells(X, sep, n=2, push=0.1, rho_deg=15.0):
    """``n`` overlapping wells (radius scaled by ``1 - push (1 - s^2)`` inside discs of
    angular radius ``rho``) whose centres lie ``sep rho`` from the north pole."""
    rho = np.radians(rho_deg)
    bump = np.zeros(len(X))
    for k in range(n):
        a = 2 * np.pi * k / n
        c = unit((np.sin(sep * rho) * np.cos(a), np.sin(sep * rho) * np.sin(a),
                  np.cos(sep * rho)))
        s = np.arccos(np.clip(X @ c, -1.0, 1.0)) / rho
        bump = np.maximum(bump, np.where(s < 1.0, 1.0 - s * s, 0.0))
    return X * (1.0 - push * bump)[:, None]


def test_one_dimple_split_by_a_shallow_saddle_is_one_indentation():
    """Two wells whose saddle lies between threshold/2 and the threshold and less than
    the threshold below their bottoms: one indentation (one dimple whose deepest part
    is split); two with a single threshold (hysteresis 1)."""
    X, f = icosphere(5)
    x = _wells(X, 0.6)
    depth = hull_depth(x)
    bottom, saddle = depth.max(), depth[np.argmax(X[:, 2])]   # 0.065 and 0.040
    threshold = 0.05
    assert 0.5 * threshold < saddle < threshold < bottom < saddle + threshold
    one = classify(X, x, f, threshold=threshold, min_area=1e-3)
    assert one.n_indentations == 1 and one.phase == "single"
    assert angle_deg(one.indentations[0].centre, (0, 0, 1)) < 1.0
    two = classify(X, x, f, threshold=threshold, min_area=1e-3, hysteresis=1.0)
    assert two.n_indentations == 2 and two.phase == "multiple"
    # the region of the one is the shallower contour around both
    assert one.indentations[0].area > sum(i.area for i in two.indentations)
    with pytest.raises(ValueError, match="hysteresis"):
        classify(X, x, f, threshold=threshold, hysteresis=1.5)


def test_separate_dimples_joined_below_the_threshold_stay_separate():
    """Wells that rise more than the threshold above the saddle joining them (within
    one region deeper than threshold/2) are separate indentations, each with its own
    rim: two, and three around a pole (multiple, not one dimple with N = 3)."""
    X, f = icosphere(5)
    x = _wells(X, 0.8)
    depth = hull_depth(x)
    bottom, saddle = depth.max(), depth[np.argmax(X[:, 2])]   # 0.065 and 0.021
    threshold = 0.03
    assert 0.5 * threshold < saddle < threshold and bottom - saddle > threshold
    m = classify(X, x, f, threshold=threshold, min_area=1e-3)
    single = classify(X, x, f, threshold=threshold, min_area=1e-3, hysteresis=1.0)
    assert m.n_indentations == 2 and m.phase == "multiple"
    assert [i.area for i in m.indentations] == pytest.approx(
        [i.area for i in single.indentations], rel=1e-12)
    three = classify(X, _wells(X, 1.0, n=3), f, threshold=threshold, min_area=1e-3)
    assert three.n_indentations == 3 and three.phase == "multiple"
    assert all(i.ridge_corners == 0 for i in three.indentations)


def test_a_shallow_ripple_does_not_join_separate_dimples():
    """A ripple just past the threshold in the halo of one of two separate wells meets
    both at a level where it is shallow: it joins the deeper one (the elder rule), and
    the two wells stay two (a pairwise test had joined all three into one)."""
    X, f = icosphere(5)
    c = unit((np.sin(np.radians(26)), 0.0, np.cos(np.radians(26))))
    s = np.arccos(np.clip(X @ c, -1.0, 1.0)) / np.radians(2.5)
    x = _wells(X, 0.8) * (1.0 - 0.03 * np.where(s < 1.0, 1.0 - s * s, 0.0))[:, None]
    depth = hull_depth(x)
    assert 0.03 < depth[np.argmax(X @ c)] < 0.035      # the ripple: just past the threshold
    m = classify(X, x, f, threshold=0.03, min_area=1e-3)
    assert m.n_indentations == 2 and m.phase == "multiple"


def test_a_tiny_spike_in_the_halo_keeps_the_region_whole():
    """A one-vertex spike deeper than the threshold in the shallow halo of one cap is a
    patch too small to be a dimple (below min_area): the region is not split, and the
    cap keeps its area above the lower threshold."""
    X, f = icosphere(4)
    cap = invert_caps(X, [(0, 0, 1)], np.radians(55))
    kw = dict(threshold=0.2, min_area=0.02)
    area = classify(X, cap, f, **kw).indentations[0].area
    depth = hull_depth(cap)
    halo = np.flatnonzero((depth > 0.1) & (depth < 0.2))
    v = halo[np.argmin(depth[halo])]       # where the halo is shallowest
    x = cap.copy()
    x[v] *= 0.4
    assert hull_depth(x)[v] > depth[v] + 0.2    # more than the threshold above its base
    m = classify(X, x, f, **kw)
    assert m.n_indentations == 1
    assert m.indentations[0].area == pytest.approx(area, rel=1e-12)


def test_default_threshold_and_area_scale_with_radius():
    X, f = icosphere(4)
    x = invert_caps(X, [(1, 2, 3)], np.radians(45))
    m1 = classify(X, x, f)
    m3 = classify(3.0 * X, 3.0 * x, f)
    assert m1.n_indentations == m3.n_indentations == 1
    a, b = m1.indentations[0], m3.indentations[0]
    assert b.depth == pytest.approx(3.0 * a.depth, rel=1e-9)
    assert b.area == pytest.approx(9.0 * a.area, rel=1e-9)
    assert b.n_vertices == a.n_vertices
    np.testing.assert_allclose(b.centre, a.centre, atol=1e-12)
    np.testing.assert_allclose(m3.principal_axes, 3.0 * m1.principal_axes, rtol=1e-9)


@pytest.mark.parametrize("n_corners", [3, 4, 5, 6])
def test_polygonal_rim_corners(n_corners):
    X, f = icosphere(5)
    c = unit((0.3, -0.2, 1.0))
    m = classify(X, polygon_dimple(X, c, n_corners), f)
    assert m.n_indentations == 1
    dimple = m.indentations[0]
    assert angle_deg(dimple.centre, c) < 3.0
    assert dimple.ridge_corners == n_corners
    assert m.ridge_corners == n_corners
    assert m.as_dict()["ridge_corners"] == n_corners
    assert dimple.ridge_mode == n_corners


def test_circular_rim_has_no_corners():
    X, f = icosphere(5)
    c = unit((0.3, -0.2, 1.0))
    m = classify(X, polygon_dimple(X, c, 0), f)
    assert m.n_indentations == 1
    assert m.ridge_corners == 0
    assert m.indentations[0].ridge_corners == 0
    assert m.indentations[0].ridge_mode == 0


def spheroid_surface_axes(c: float) -> tuple[float, float]:
    """``sqrt(3 <z^2>)`` and ``sqrt(3 <x^2>)`` over the surface of the spheroid
    with semi-axes ``(1, 1, c)``: with ``z = c u`` its area element is
    ``2 pi sqrt(u^2 + c^2 (1 - u^2)) du``."""
    u, w = np.polynomial.legendre.leggauss(200)
    w = w * np.sqrt(u * u + c * c * (1.0 - u * u))
    return (np.sqrt(3.0 * (w @ (c * c * u * u)) / w.sum()),
            np.sqrt(3.0 * (w @ ((1.0 - u * u) / 2.0)) / w.sum()))


def test_ellipsoid_elongation():
    X, f = icosphere(4)
    m = classify(X, X * [1.0, 1.0, 1.5], f)
    assert m.phase == "none"
    assert m.principal_axes[0] > m.principal_axes[1] == pytest.approx(m.principal_axes[2])
    # the area-weighted surface gyration tensor weights the flanks more than a
    # solid would: its axes are only approximately the semi-axes (1.39, not 1.5)
    big, small = spheroid_surface_axes(1.5)
    np.testing.assert_allclose(m.principal_axes, [big, small, small], rtol=5e-3)
    assert m.elongation == pytest.approx(big / small, rel=5e-3)
    assert 1.35 < m.elongation < 1.5


def test_shape_mismatch_raises():
    X, f = icosphere(2)
    with pytest.raises(ValueError):
        classify(X, X[:-1], f)


def test_the_final_shape_of_lam10_rh30_has_no_corners_from_specks():
    """On a collapse run: the final shape of the phase point lam = 10, R/h = 30 (level 4,
    kept in the repository) is one indentation whose region deeper than h also holds
    small patches deeper than 2 h; their own rims are not the indentation's rim (with
    them r(phi) had six maxima: N = 6 instead of 0)."""
    import math
    import os

    import xarray as xr
    from petsc4py import PETSc

    from pshell.config import load_config
    from pshell.shell.model import build_model, limit_points

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cfg = load_config(os.path.join(root, "jobs", "collapse_study.toml"),
                      ["shell.lam=10", "shell.slenderness=30", "mesh.level=4",
                       "imperfection.sigma=0.001"])
    model = build_model(cfg.shell, cfg.mesh, cfg.imperfection, PETSc.COMM_SELF)
    X = limit_points(model, np.zeros_like(model.local.points))[:, 0]
    with xr.open_dataset(os.path.join(root, "docs", "sweeps", "phase", "points",
                                      "lam10_slenderness30.nc")) as ds:
        x, tris = ds.final_points.values, ds.triangles.values
    h = cfg.shell.thickness
    m = classify(X, x, tris, axis=cfg.shell.axis, threshold=2 * h, min_area=math.pi * h)
    assert m.phase == "single" and m.ridge_corners == 0
    # the specks are there: more than one patch deeper than 2 h inside the region
    from pshell.analysis.morphology import _components, _edges

    depth = hull_depth(x)
    deep = depth > 2 * h
    patches = np.unique(_components(deep, _edges(tris, len(x)), len(x))[deep])
    assert patches.size > 1
