"""Reference geometry: the fitted limit surface lies on the target."""

import numpy as np
import pytest

from pshell.shell import mesh as M
from pshell.shell.geometry import Spheroid, fit_control_points, material_frames, voigt_transform
from pshell.shell.patches import build_patches


def _fit(mesh, target):
    m = M.prepare(mesh)
    tabs = build_patches(m.triangles, m.n_points, quadrature=3)
    return m, tabs, fit_control_points(m.points, m.triangles, tabs, target)


def test_sphere_fit_error_falls_with_refinement():
    errs = [_fit(M.icosphere(k), Spheroid())[2][1] for k in (2, 3, 4)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 5e-5
    assert np.log2(errs[1] / errs[2]) > 1.8  # observed order ~2 in the mesh size
    # unfitted control points on the sphere give a limit surface ~1 % too small
    m = M.prepare(M.icosphere(2))
    tabs = build_patches(m.triangles, m.n_points, quadrature=3)
    r = np.linalg.norm(tabs.evaluate(m.points)[:, :, 0], axis=-1)
    assert 1 - r.min() > 10 * errs[0]


def test_spheroid_fit():
    target = Spheroid(0.8, 1.4)
    _m, tabs, (X, err) = _fit(M.gmsh_spheroid(0.8, 1.4, 0.15), target)
    assert err < 2e-4
    xq = tabs.evaluate(X)[:, :, 0].reshape(-1, 3)
    assert np.abs(target.radial_error(xq)).max() < 2e-4


def test_reference_volume_converges():
    from petsc4py import PETSc

    from helpers import make_model

    v = [make_model(PETSc.COMM_SELF, level=k).reference_volume for k in (2, 3, 4)]
    e = np.abs(np.array(v) - 4 * np.pi / 3)
    assert e[0] > e[1] > e[2] and e[2] < 1e-4


def test_material_frame_orthonormal(rng):
    x = rng.standard_normal((50, 3))
    n = x / np.linalg.norm(x, axis=1, keepdims=True)
    em, ez = material_frames(n, n, np.array([0.0, 0.0, 1.0]))
    assert np.allclose(np.einsum("ij,ij->i", em, ez), 0)
    assert np.allclose(np.einsum("ij,ij->i", ez, n), 0)
    assert np.allclose(np.linalg.norm(em, axis=1), 1) and np.allclose(ez[:, 2], 0)
    # e_m points along meridians: towards the north pole (e_m . z > 0)
    assert (em[:, 2] >= -1e-12).all()


@pytest.mark.parametrize("seed", [0, 1])
def test_voigt_transform_matches_tensor_rotation(seed):
    r = np.random.default_rng(seed)
    A1, A2 = r.standard_normal(3), r.standard_normal(3)
    N = np.cross(A1, A2)
    N /= np.linalg.norm(N)
    em = A1 / np.linalg.norm(A1)
    ez = np.cross(N, em)
    eps_cov = r.standard_normal(3)  # e11, e22, e12
    E = np.array([[eps_cov[0], eps_cov[2]], [eps_cov[2], eps_cov[1]]])
    G = np.array([[A1 @ A1, A1 @ A2], [A1 @ A2, A2 @ A2]])
    Gi = np.linalg.inv(G)
    Ac = Gi @ np.stack([A1, A2])  # contravariant base vectors
    t = np.array([[em @ Ac[0], em @ Ac[1]], [ez @ Ac[0], ez @ Ac[1]]])
    loc = t @ E @ t.T
    T = voigt_transform(A1, A2, em, ez)
    assert np.allclose(T @ eps_cov, [loc[0, 0], loc[1, 1], 2 * loc[0, 1]])


def _global_qd(model):
    """Quadrature data and reference quadrature points of all cells, by global cell
    id (the partition differs from build to build)."""
    from mpi4py import MPI

    mpi = MPI.COMM_WORLD
    owned = np.nonzero(model.local.owned_cells)[0]
    xq = model.tables.evaluate(model.local.points)[:, :, 0]
    parts = mpi.allgather((model.local.cell_gid[owned], model.qd, xq))
    gid = np.concatenate([p[0] for p in parts])
    order = np.argsort(gid)
    return (np.concatenate([p[1] for p in parts])[order],
            np.concatenate([p[2] for p in parts])[order])


@pytest.mark.mpi
def test_polar_caps_change_the_stiffness_only_near_the_poles():
    from helpers import make_model
    from pshell.shell.kernels import QD_CM

    plain, xq = _global_qd(make_model(level=2, lam=0.1, poisson_rule="volume"))
    capped, xq_c = _global_qd(make_model(level=2, lam=0.1, poisson_rule="volume",
                                         polar_cap=15.0))
    assert np.allclose(xq, xq_c, rtol=0.0, atol=1e-14)
    # isotropic already: the cap changes nothing but rounding
    assert np.allclose(_global_qd(make_model(level=2, lam=1.0, poisson_rule="volume",
                                             polar_cap=15.0))[0],
                       _global_qd(make_model(level=2, lam=1.0, poisson_rule="volume"))[0],
                       rtol=1e-14, atol=1e-17)
    theta = np.degrees(np.arccos(np.abs(xq[..., 2]) / np.linalg.norm(xq, axis=-1)))
    far, near = theta >= 30.0, theta <= 15.0
    assert far.any() and near.any()
    assert np.array_equal(capped[far], plain[far])
    # in the cap the membrane stiffness is isotropic: its (e_m, e_z) diagonal is the
    # geometric mean of the orthotropic one, so Cm differs wherever the frame matters
    cm_c, cm_p = capped[near][:, QD_CM:QD_CM + 9], plain[near][:, QD_CM:QD_CM + 9]
    assert np.abs(cm_c - cm_p).max() > 0.1 * np.abs(cm_p).max()


def test_isotropic_cap_stiffness_does_not_depend_on_the_frame():
    from pshell.shell.material import Material

    Qi = Material(lam=0.1, poisson_rule="volume").Q_isotropic
    for angle in (0.3, 0.7, 2.0):
        c, s = np.cos(angle), np.sin(angle)
        T = np.array([[c * c, s * s, c * s], [s * s, c * c, -c * s],
                      [-2 * c * s, 2 * c * s, c * c - s * s]])
        assert np.allclose(T.T @ Qi @ T, Qi, rtol=1e-13, atol=1e-14)
