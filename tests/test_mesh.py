"""Meshes: icospheres, gmsh surfaces, validation, refinement, DMPlex."""

import numpy as np
import pytest

from pshell import mesh as M
from pshell.errors import InputError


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


def test_rejects_non_manifold():
    m = M.icosphere(1)
    # a second sphere glued at one vertex: non-manifold vertex
    p2 = m.points + np.array([2.0, 0, 0])
    far = np.argmax(m.points[:, 0])
    near = np.argmin(p2[:, 0])
    t2 = m.triangles + m.n_points
    t2[t2 == near + m.n_points] = far
    pts = np.vstack([m.points, p2])
    with pytest.raises(InputError, match="non-manifold|sheet"):
        M.validate(pts, np.vstack([m.triangles, t2]))
    # an edge shared by three triangles
    t = np.vstack([m.triangles, [[m.triangles[0, 0], m.triangles[0, 1], 5]]])
    with pytest.raises(InputError):
        M.validate(m.points, t)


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
