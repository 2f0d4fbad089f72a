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


def _random_point(rng, barrier: bool):
    """Quadrature data of one point (reference metric, a positive definite membrane
    stiffness, the barrier with J0 = 0.8 or off) and a current metric a = g^T g."""
    from pshell.shell.kernels import QD_A, QD_CJ, QD_CM, QD_R0, QD_SIZE

    G = rng.standard_normal((3, 2))
    g = (np.eye(3) + 0.35 * rng.standard_normal((3, 3))) @ G
    R = rng.standard_normal((3, 3))
    qd = np.zeros(QD_SIZE)
    qd[QD_A:QD_A + 3] = [G[:, 0] @ G[:, 0], G[:, 1] @ G[:, 1], G[:, 0] @ G[:, 1]]
    qd[QD_CM:QD_CM + 9] = (R @ R.T + 0.5 * np.eye(3)).ravel()
    qd[QD_CJ] = 0.7 if barrier else 0.0
    qd[QD_R0] = 0.8**2
    return qd, G, g


def _metric(g):
    return np.array([g[:, 0] @ g[:, 0], g[:, 1] @ g[:, 1], g[:, 0] @ g[:, 1]])


def _density(qd, a):
    """Membrane energy density of the kernels written on the metrics:
    e^T C e / 2 + c (ln(r0/r)/2)^3 for r = det a / det A < r0, e = (a - A)/2."""
    from pshell.shell.kernels import QD_A, QD_CJ, QD_CM, QD_R0

    A = qd[QD_A:QD_A + 3]
    e = 0.5 * (a - A)
    w = 0.5 * e @ qd[QD_CM:QD_CM + 9].reshape(3, 3) @ e
    r = (a[0] * a[1] - a[2] ** 2) / (A[0] * A[1] - A[2] ** 2)
    if r < qd[QD_R0]:
        w += qd[QD_CJ] * (0.5 * np.log(qd[QD_R0] / r)) ** 3
    return w


def _curvature(qd, base, s0, v, Am):
    """d^2/ds^2 at s = s0 of the density along g(s) = base (I + (s/s0 - 1) v v^T Am): a
    second central difference Richardson-extrapolated from the steps 2e-3 s0 and
    1e-3 s0 (truncation ~h^4; roundoff ~1e-7 relative)."""
    def at(s):
        return _density(qd, _metric(base @ (np.eye(2) + (s / s0 - 1.0) * np.outer(v, Am @ v))))

    def diff(h):
        return (at(s0 + h) - 2.0 * at(s0) + at(s0 - h)) / h**2

    return (4.0 * diff(1e-3 * s0) - diff(2e-3 * s0)) / 3.0


@pytest.mark.parametrize("barrier", [False, True])
def test_membrane_convexity_is_the_curvature_along_the_smallest_stretch(barrier):
    """kappa against a central difference of the energy density along the deformation
    g(s) = g (I + (s/s_1 - 1) v v^T A): the smallest stretch's fibre v (from scipy's
    generalised eigensolver, v^T A v = 1) goes to s, the A-orthogonal fibre keeps its
    stretch; the normaliser is the same difference from the unstressed state."""
    from scipy.linalg import eigh

    from pshell.analysis.strain import membrane_convexity

    rng = np.random.default_rng(11)
    n_on = 0
    for _ in range(100):
        qd, G, g = _random_point(rng, barrier)
        Am, am = G.T @ G, g.T @ g
        ev, vec = eigh(am, Am)
        s1, v = np.sqrt(ev[0]), vec[:, 0]
        d2, d0 = _curvature(qd, g, s1, v, Am), _curvature(qd, G, 1.0, v, Am)
        r = np.linalg.det(am) / np.linalg.det(Am)
        n_on += r < 0.8**2
        got = membrane_convexity(qd, _metric(g))
        assert got == pytest.approx(d2 / d0, rel=1e-6, abs=1e-6)  # roundoff ~1e-7
    assert not barrier or 10 < n_on < 90        # both sides of the onset were met


def test_membrane_convexity_of_uniform_strains():
    """Saint Venant–Kirchhoff alone: (3 s^2 - 1)/2 under a uniaxial stretch s (any
    stiffness), zero at 1/sqrt(3); a barrier onset of J0 >= 1/sqrt(3) keeps the uniaxial
    compression convex."""
    from pshell.analysis.strain import membrane_convexity, softened
    from pshell.shell.kernels import QD_A, QD_CJ, QD_R0

    rng = np.random.default_rng(5)
    qd, _, _ = _random_point(rng, barrier=False)
    qd[QD_A:QD_A + 3] = [1.0, 1.0, 0.0]
    s = np.linspace(0.2, 1.0, 17)      # the smaller stretch (the lateral one is 1)
    a = np.stack([s**2, np.ones_like(s), np.zeros_like(s)], axis=-1)
    np.testing.assert_allclose(membrane_convexity(qd, a), (3 * s**2 - 1) / 2, atol=1e-13)
    qd[QD_CJ], qd[QD_R0] = 0.6, 0.6**2
    assert (membrane_convexity(qd, a) > 0).all()
    assert softened(0.5) and not softened(0.6) and not softened(0.5, 0.1)
    assert softened(0.9, -0.01)


def test_softening_is_judged_per_step():
    """A run resumed across the change records the convexity on its later steps only:
    each step is judged by its convexity where recorded, else by its stretch."""
    from pshell.analysis.strain import softened, softening_note

    nan = np.nan
    np.testing.assert_array_equal(softened([0.5, 0.5, 0.9, nan], [nan, 0.3, -0.1, nan]),
                                  [True, False, True, False])
    assert "below 0.577" in softening_note([0.5, 0.9], [nan, 0.2])
    assert softening_note([0.5, 0.9], [0.3, 0.2]) == ""
    assert "convexity -0.1" in softening_note([0.9, 0.5], [-0.1, nan])
    assert softening_note(0.7) == "" and "below" in softening_note(0.5)


def test_membrane_convexity_from_the_kernels_force_and_stiffness():
    """kappa = [s_1^2 p.(C + K_b).p + (C e + n_b).p] / p.C.p with the barrier's force n_b
    and stiffness K_b from the energy kernel itself (not a re-implementation), at random
    points on both sides of the barrier's onset."""
    from scipy.linalg import eigh

    from pshell.analysis.strain import membrane_convexity
    from pshell.shell.kernels import QD_A, QD_CM, _area_barrier

    rng = np.random.default_rng(23)
    for _ in range(50):
        qd, G, g = _random_point(rng, barrier=True)
        Am, am = G.T @ G, g.T @ g
        ev, vec = eigh(am, Am)
        w = Am @ vec[:, 0]
        p = np.array([w[0] ** 2, w[1] ** 2, w[0] * w[1]])
        C = qd[QD_CM:QD_CM + 9].reshape(3, 3)
        e = 0.5 * (_metric(g) - qd[QD_A:QD_A + 3])
        n, K = C @ e, C.copy()
        _area_barrier(qd, e, n, K)
        want = (ev[0] * p @ K @ p + n @ p) / (p @ C @ p)
        assert membrane_convexity(qd, _metric(g)) == pytest.approx(want, rel=1e-10, abs=1e-12)


@pytest.mark.parametrize("s1", [1e-2, 1e-4])
def test_convexity_and_stretch_of_a_crushed_element(s1):
    """A fibre crushed to s_1 (lateral stretch 1, rotated off the coordinate lines) with
    the barrier on: the stretch and the closed form s_1^2 + (s_1^2 - 1)/2 + 3 c (2L + L^2)
    / (s_1^2 p.C.p), L = ln(r0 / s_1^2)/2, to the metric's round-off (~1e-16 / s_1^2
    relative: measured 1e-12 and 2e-8)."""
    from pshell.analysis.strain import membrane_convexity, principal_stretches
    from pshell.shell.kernels import QD_A, QD_CJ, QD_CM, QD_R0

    qd, _, _ = _random_point(np.random.default_rng(3), barrier=True)
    qd[QD_A:QD_A + 3] = [1.0, 1.0, 0.0]
    t = 0.3
    v = np.array([np.cos(t), np.sin(t)])
    m = np.eye(2) + (s1**2 - 1.0) * np.outer(v, v)
    a = np.array([m[0, 0], m[1, 1], m[0, 1]])
    p = np.array([v[0] ** 2, v[1] ** 2, v[0] * v[1]])
    pCp = p @ qd[QD_CM:QD_CM + 9].reshape(3, 3) @ p
    L = 0.5 * np.log(qd[QD_R0] / s1**2)
    want = s1**2 + 0.5 * (s1**2 - 1.0) + 3.0 * qd[QD_CJ] * (2 * L + L * L) / (s1**2 * pCp)
    assert principal_stretches(qd[QD_A:QD_A + 3], a) == pytest.approx([s1, 1.0], rel=1e-7)
    assert membrane_convexity(qd, a) == pytest.approx(want, rel=1e-7)


def test_convexity_of_equal_stretches_is_the_smallest_over_directions():
    """Equal stretches (a = s^2 A): every direction is principal, and for an anisotropic
    C kappa along the fibre t, s^2 + (s^2 - 1)/2 p.C.[1, 1, 0] / p.C.p (A = I), depends
    on t; membrane_convexity gives its minimum over t (against a fine scan), also where
    round-off splits the stretches by 1e-12."""
    from pshell.analysis.strain import membrane_convexity
    from pshell.shell.kernels import QD_A, QD_CM

    qd, _, _ = _random_point(np.random.default_rng(7), barrier=False)
    qd[QD_A:QD_A + 3] = [1.0, 1.0, 0.0]
    C = np.array([[4.0, 0.3, 0.6], [0.3, 1.0, -0.2], [0.6, -0.2, 0.45]])
    qd[QD_CM:QD_CM + 9] = C.ravel()
    s = 0.6
    t = np.linspace(0.0, np.pi, 20001)
    p = np.stack([np.cos(t) ** 2, np.sin(t) ** 2, np.cos(t) * np.sin(t)], axis=-1)
    scan = s**2 + 0.5 * (s**2 - 1.0) * (p @ C @ [1.0, 1.0, 0.0]) / np.einsum(
        "ti,ij,tj->t", p, C, p)
    assert scan.max() - scan.min() > 0.05 and scan.min() < min(scan[0], scan[10000]) - 0.02
    for a in ([s**2, s**2, 0.0], [s**2 * (1 + 1e-12), s**2, 0.0]):
        got = membrane_convexity(qd, np.array(a))
        # two parabolic refinements of 24 samples: ~2e-7 here, against a spread of
        # kappa over the directions of > 0.05 and a minimum 0.02 below the axes'
        assert got == pytest.approx(scan.min(), abs=1e-6)


@pytest.mark.mpi
@pytest.mark.parametrize("scale", [0.5, 0.7])
def test_convexity_of_a_uniformly_scaled_sphere(comm, scale):
    """A uniform scale s of the isotropic sphere: kappa = s^2 + (s^2 - 1)(1 + nu)/2 at
    every point, so an equibiaxial compression softens below sqrt((1+nu)/(3+nu)) = 0.628,
    before the uniaxial 1/sqrt(3); the barrier (J0 = 0.8, J = s^2) lifts it."""
    from pshell.analysis.strain import convexity_min

    model = make_model(comm, level=2)
    nu = model.shell.nu
    want = scale**2 + (scale**2 - 1.0) * (1.0 + nu) / 2.0
    assert convexity_min(model, (scale - 1.0) * model.local.points) == pytest.approx(
        want, abs=1e-10)
    barred = make_model(comm, level=2, area_barrier=0.8)
    assert convexity_min(barred, (scale - 1.0) * barred.local.points) > want + 0.5
