"""Meshes: icospheres, gmsh surfaces, validation, refinement, DMPlex."""

import numpy as np
import pytest

from pshell.errors import InputError
from pshell.shell import mesh as M


@pytest.mark.parametrize("level", range(0, 5))
def test_icosphere_counts(level):
    m = M.icosphere(level)
    assert m.n_triangles == 20 * 4**level
    assert m.n_points == 10 * 4**level + 2
    assert np.allclose(np.linalg.norm(m.points, axis=1), 1.0)
    M.validate(m.points, m.triangles)
    val = M.valences(m.triangles, m.n_points)
    assert (val == 5).sum() == 12 and set(np.unique(val)) <= {5, 6}


def test_level0_needs_one_refinement():
    m = M.icosphere(0)
    assert M.needs_refinement(m)
    r = M.prepare(m)
    assert r.n_triangles == 80 and not M.needs_refinement(r)
    assert not M.needs_refinement(M.icosphere(1))


def test_outward_orientation_fixed():
    m = M.icosphere(1)
    flipped = M.validate(m.points, m.triangles[:, [0, 2, 1]])
    p = flipped.points[flipped.triangles]
    vol = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6
    assert vol > 0


def test_rejects_open_mesh():
    m = M.icosphere(1)
    with pytest.raises(InputError, match="open"):
        M.validate(m.points, m.triangles[1:])


def test_rejects_inconsistent_orientation():
    m = M.icosphere(1)
    t = m.triangles.copy()
    t[3] = t[3, [0, 2, 1]]
    with pytest.raises(InputError, match="inconsistently oriented"):
        M.validate(m.points, t)


def _glued_spheres(pinches: int):
    """Two icospheres sharing ``pinches`` vertices (non-manifold, but closed and
    consistently oriented; two pinches keep the Euler characteristic at 2)."""
    m = M.icosphere(1)
    p2 = m.points * 0.5 + np.array([1.5, 0, 0])
    t2 = m.triangles + m.n_points
    pts = np.vstack([m.points, p2])
    for k in range(pinches):
        a, b = k, k + 5  # vertices of the two spheres merged into one
        t2[t2 == b + m.n_points] = a
    return pts, np.vstack([m.triangles, t2])


@pytest.mark.parametrize("pinches", [1, 2])
def test_rejects_pinched_vertices(pinches):
    pts, tris = _glued_spheres(pinches)
    with pytest.raises(InputError, match="non-manifold|sheet"):
        M.validate(pts, tris)


def test_pinch_check_reached():
    # two pinches pass the Euler test; only the fan walk can reject them
    pts, tris = _glued_spheres(2)
    with pytest.raises(InputError, match="pinched"):
        M.validate(pts, tris)


def test_rejects_edge_with_three_triangles():
    m = M.icosphere(1)
    a, b = m.triangles[0, 0], m.triangles[0, 1]
    far = int(np.argmax(np.linalg.norm(m.points - m.points[a], axis=1)))
    extra = np.array([[a, b, far], [b, a, far]])
    with pytest.raises(InputError, match="more than two"):
        M.validate(m.points, np.vstack([m.triangles, extra]))


def test_gmsh_sphere_and_spheroid():
    s = M.gmsh_sphere(1.0, 0.3)
    assert s.n_triangles > 50
    assert np.allclose(np.linalg.norm(s.points, axis=1), 1.0, atol=1e-6)
    e = M.gmsh_spheroid(1.0, 1.5, 0.3)
    r = (e.points[:, 0] ** 2 + e.points[:, 1] ** 2) / 1.0 + e.points[:, 2] ** 2 / 1.5**2
    assert np.allclose(r, 1.0, atol=1e-6)
    M.prepare(e)


def test_read_mesh_errors(tmp_path):
    bad = tmp_path / "bad.msh"
    bad.write_text("$MeshFormat\nthis is not a mesh\n")
    with pytest.raises(InputError, match="bad.msh"):
        M.read_mesh(str(bad))
    with pytest.raises(InputError, match="does not exist"):
        M.read_mesh(str(tmp_path / "missing.msh"))


def test_read_mesh_roundtrip(tmp_path):
    import gmsh

    path = str(tmp_path / "s.msh")
    gmsh.initialize(["-noenv"], readConfigFiles=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("s")
    gmsh.model.occ.addSphere(0, 0, 0, 1)
    gmsh.model.occ.synchronize()
    gmsh.option.setNumber("Mesh.MeshSizeMax", 0.4)
    gmsh.model.mesh.generate(2)
    gmsh.write(path)
    gmsh.finalize()
    m = M.read_mesh(path)
    assert m.n_triangles > 20
