"""Spherical-harmonic degree and location of fields on a sphere."""

import numpy as np
from scipy.special import sph_harm

from pshell.analysis.modes import classify, degree_spectrum
from pshell.shell import mesh as M


def _samples(level=4):
    m = M.icosphere(level)
    p = m.points[m.triangles]
    c = p.mean(axis=1)
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    return c / np.linalg.norm(c, axis=1, keepdims=True), area


def test_degree_of_pure_harmonics():
    d, w = _samples()
    pol, az = np.arccos(d[:, 2]), np.arctan2(d[:, 1], d[:, 0])
    fields = np.stack([sph_harm(3, 7, az, pol).real, sph_harm(0, 12, az, pol).real,
                       sph_harm(5, 12, az, pol).imag + 0.3 * sph_harm(2, 4, az, pol).real],
                      axis=1)
    spec, n2, cap = degree_spectrum(d, w, fields, l_max=16)
    deg, frac, where = classify(spec, n2, cap)
    assert list(deg) == [7, 12, 12]
    assert frac[0] > 0.99 and frac[1] > 0.99
    assert 0.7 < frac[2] < 0.99  # the degree-4 admixture is not explained


def test_location_labels():
    d, w = _samples()
    polar_field = np.exp(-((1 - np.abs(d[:, 2])) / 0.05))
    band = np.exp(-(d[:, 2] / 0.1) ** 2)
    spread = np.cos(3 * np.arctan2(d[:, 1], d[:, 0]))
    spec, n2, cap = degree_spectrum(d, w, np.stack([polar_field, band, spread], 1), l_max=8)
    assert list(classify(spec, n2, cap)[2]) == ["polar cap", "equatorial band", "spread"]


def test_location_follows_the_polar_axis():
    # a mode concentrated at the x-poles is a polar-cap mode about the x axis, and an
    # equatorial-band mode about z (where the x-poles lie on the equator)
    d, w = _samples()
    x_cap = np.exp(-((1 - np.abs(d[:, 0])) / 0.05))
    z_cap = np.exp(-((1 - np.abs(d[:, 2])) / 0.05))
    fields = np.stack([x_cap, z_cap], 1)
    spec, n2, cap = degree_spectrum(d, w, fields, l_max=8, axis=(1.0, 0.0, 0.0))
    assert list(classify(spec, n2, cap)[2]) == ["polar cap", "equatorial band"]
    spec_z, n2_z, cap_z = degree_spectrum(d, w, fields, l_max=8)
    assert list(classify(spec_z, n2_z, cap_z)[2]) == ["equatorial band", "polar cap"]
    assert np.allclose(spec, spec_z)  # the degrees do not depend on the axis
    # an axis need not be a unit vector
    assert np.allclose(degree_spectrum(d, w, fields, l_max=8, axis=(3.0, 0.0, 0.0))[2], cap)
