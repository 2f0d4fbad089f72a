"""Principal stretches of the mid-surface (pshell.analysis.strain): closed-form metrics,
and on the subdivision sphere under maps with known stretches (serial and 2 ranks)."""

import numpy as np
import pytest

from helpers import make_model
from pshell.analysis.strain import SVK_SOFTENING_STRETCH, principal_stretches, stretch_range


def test_stretches_of_known_metrics():
    A = np.array([[1.0, 1.0, 0.0], [2.0, 0.5, 0.3], [4.0, 9.0, 0.0]])
    # a = F^T A F in the metric sense: identity, a uniform scale by 1.3, and a
    # stretch of 2 along the first (orthogonal) direction of the last metric
    assert np.allclose(principal_stretches(A[0], A[0]), [1.0, 1.0], atol=1e-15)
    assert np.allclose(principal_stretches(A[1], 1.69 * A[1]), [1.3, 1.3], atol=1e-12)
    assert np.allclose(principal_stretches(A[2], [16.0, 9.0, 0.0]), [1.0, 2.0], atol=1e-15)
    # a pure shear of the unit square, x -> x + g y: stretches sqrt of the eigenvalues
    # of [[1, g], [g, 1 + g^2]]
    g = 0.4
    s = principal_stretches([1.0, 1.0, 0.0], [1.0, 1.0 + g * g, g])
    ev = np.linalg.eigvalsh(np.array([[1.0, g], [g, 1.0 + g * g]]))
    assert np.allclose(s, np.sqrt(ev), atol=1e-14)
    assert s[0] * s[1] == pytest.approx(1.0, abs=1e-14)     # area kept
    # a metric of zero area (a_1 parallel to a_2): the smaller stretch is 0
    assert principal_stretches([1.0, 1.0, 0.0], [1.0, 1.0, 1.0])[0] == pytest.approx(0.0, abs=1e-7)
    assert SVK_SOFTENING_STRETCH == pytest.approx(3.0 ** -0.5)


def test_stretches_are_the_generalised_eigenvalues():
    """Random skewed reference metrics and deformations: s^2 are the eigenvalues of the
    pencil (a, A), as scipy's generalised symmetric eigensolver gives them."""
    from scipy.linalg import eigh

    rng = np.random.default_rng(3)
    for _ in range(200):
        G = rng.standard_normal((3, 2))              # reference tangents
        F = np.eye(3) + 0.4 * rng.standard_normal((3, 3))
        g = F @ G
        Am, am = G.T @ G, g.T @ g
        want = np.sqrt(eigh(am, Am, eigvals_only=True))
        got = principal_stretches([Am[0, 0], Am[1, 1], Am[0, 1]],
                                  [am[0, 0], am[1, 1], am[0, 1]])
        np.testing.assert_allclose(got, want, rtol=1e-9)


@pytest.mark.mpi
@pytest.mark.parametrize("a", [0.5, 1.7])
def test_stretches_of_linear_maps_of_the_sphere(comm, a):
    """The limit surface of mapped control points is the mapped limit surface (Loop
    subdivision is affine invariant).  A uniform scale by s stretches every point by
    s; F = diag(a, 1, 1) keeps, at every point, the tangent direction normal to e_x
    (stretch 1, the smaller one for a > 1 and the larger for a < 1), and stretches the
    other by at most a."""
    model = make_model(comm, level=2)
    X = model.local.points
    lo, hi = stretch_range(model, (a - 1.0) * X)
    assert lo == pytest.approx(a, abs=1e-12) and hi == pytest.approx(a, abs=1e-12)
    u = np.zeros_like(X)
    u[:, 0] = (a - 1.0) * X[:, 0]
    lo, hi = stretch_range(model, u)
    if a > 1.0:
        assert lo == pytest.approx(1.0, abs=1e-12)
        assert 0.98 * a < hi <= a + 1e-12      # quadrature points close to x = 0
    else:
        assert hi == pytest.approx(1.0, abs=1e-12)
        assert a - 1e-12 <= lo < 1.02 * a
