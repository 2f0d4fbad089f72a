"""Loop basis: partition of unity, linear reproduction, limit mask, C1 continuity."""

import numpy as np
import pytest

from pshell.shell import mesh as M
from pshell.shell import subdivision as sd
from pshell.shell.patches import build_patches, limit_matrix

POINTS = [(0.1, 0.2), (0.3, 0.3), (0.6, 0.2), (0.2, 0.7), (0.05, 0.01), (0.45, 0.5)]


@pytest.mark.parametrize("valence", [3, 4, 5, 6, 7, 8, 9, 12])
def test_partition_of_unity(valence):
    for v, w in POINTS:
        B = sd.patch_basis(valence, v, w)
        assert B.shape == (6, valence + 6)
        assert abs(B[0].sum() - 1.0) < 1e-13
        assert np.abs(B[1:].sum(axis=1)).max() < 1e-11


def test_regular_reproduces_linear_fields():
    # Box splines reproduce linear functions of the lattice coordinates.
    pos = sd.STAM_LATTICE
    for v, w in POINTS:
        B = sd.box_spline_basis(v, w)
        assert np.allclose(B[0] @ pos, [v, w], atol=1e-14)
        assert np.allclose(B[1] @ pos, [1, 0], atol=1e-13)
        assert np.allclose(B[2] @ pos, [0, 1], atol=1e-13)
        assert np.allclose(B[3:] @ pos, 0, atol=1e-12)


def test_refinement_consistency():
    # Evaluating a regular patch directly equals one subdivision step followed
    # by evaluation of the child patch that contains the point.
    mats, _ = sd._irregular_step(6)
    for v, w in POINTS:
        k, vv, ww, s = sd.child_of(v, w)
        child = sd.regular_basis(vv, ww) @ mats[k]
        child[1:3] *= 2 * s
        child[3:] *= 4
        assert np.abs(child - sd.regular_basis(v, w)).max() < 1e-13


@pytest.mark.parametrize("valence", [3, 4, 5, 6, 7, 8])
def test_limit_position_mask(valence):
    # Approaching the first vertex, the basis tends to the limit mask
    # (1 - N chi) at the vertex, chi on its ring, 0 elsewhere.
    chi = sd.limit_weight(valence)
    mask = np.zeros(valence + 6)
    mask[0] = 1 - valence * chi
    mask[1:valence + 1] = chi
    eps = 2.0**-24
    B = sd.patch_basis(valence, eps, eps)
    assert np.abs(B[0] - mask).max() < 1e-5
    if valence == 6:
        assert np.abs(sd.regular_basis(0.0, 0.0)[0] - mask).max() < 1e-15
        assert abs(chi - 1 / 12) < 1e-15


def _edge_continuity(mesh, X, s_values=(0.23, 0.5, 0.81)):
    tabs = build_patches(mesh.triangles, mesh.n_points, quadrature=1)
    T = tabs.patches[:, :3]
    corners = {}
    for e, t in enumerate(T):
        for k in range(3):
            a, b = int(t[k]), int(t[(k + 1) % 3])
            corners.setdefault((min(a, b), max(a, b)), []).append(e)
    bary = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])

    def ev(e, a, b, s):
        t = list(T[e])
        vw = (1 - s) * bary[t.index(a)] + s * bary[t.index(b)]
        val = int(tabs.valence_of_type[tabs.etype[e]])
        return sd.patch_basis(val, *vw) @ X[tabs.patches[e, :val + 6]], val

    err_x = err_n = 0.0
    valences_seen = set()
    for (a, b), (e1, e2) in corners.items():
        for s in s_values:
            r1, v1 = ev(e1, a, b, s)
            r2, v2 = ev(e2, a, b, s)
            valences_seen |= {v1, v2}
            n1 = np.cross(r1[1], r1[2])
            n2 = np.cross(r2[1], r2[2])
            err_x = max(err_x, np.abs(r1[0] - r2[0]).max())
            err_n = max(err_n, np.abs(n1 / np.linalg.norm(n1) - n2 / np.linalg.norm(n2)).max())
    return err_x, err_n, valences_seen


def test_c1_continuity_icosphere(rng):
    m = M.prepare(M.icosphere(1))
    X = m.points + 0.05 * rng.standard_normal(m.points.shape)
    ex, en, vals = _edge_continuity(m, X)
    assert 5 in vals
    assert ex < 1e-14 and en < 1e-13


def test_c1_continuity_valence_7(rng):
    # gmsh's unstructured sphere has valence-7 (and -4, -5, -8) vertices.
    m = M.prepare(M.gmsh_sphere(1.0, 0.35))
    vals = M.valences(m.triangles, m.n_points)
    assert (vals == 7).any()
    X = m.points + 0.02 * rng.standard_normal(m.points.shape)
    ex, en, seen = _edge_continuity(m, X, s_values=(0.3, 0.7))
    assert 7 in seen
    assert ex < 1e-13 and en < 1e-12


def test_limit_matrix_rows_sum_to_one():
    m = M.prepare(M.icosphere(2))
    L = limit_matrix(m.triangles, m.n_points)
    assert np.allclose(np.asarray(L.sum(axis=1)).ravel(), 1.0, atol=1e-15)
