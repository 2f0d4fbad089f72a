"""Power-law fits of the energy, the first energy peak and Pogorelov's scale."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pshell.analysis.energy import (
    EnergyPeak,
    PowerLawFit,
    energy_peak,
    fit_power_law,
    pogorelov_scale,
    quadratic_rise,
)


@pytest.mark.parametrize("beta, a", [(0.75, 2.5), (2.0, 1e-3), (-1.5, 7.0), (0.0, 3.0)])
def test_exact_power_law(beta, a):
    x = np.geomspace(0.12, 0.58, 17)
    fit = fit_power_law(x, a * x**beta)
    assert isinstance(fit, PowerLawFit)
    assert fit.beta == pytest.approx(beta, abs=1e-12)
    assert fit.prefactor == pytest.approx(a, rel=1e-12)
    assert fit.beta_stderr < 1e-12
    assert fit.n_points == 17
    assert fit.x_min == pytest.approx(0.12) and fit.x_max == pytest.approx(0.58)
    assert fit.r2 == pytest.approx(1.0, abs=1e-12)


def test_stderr_matches_regression_formula(rng):
    x = np.linspace(0.1, 0.6, 12)
    U = 0.4 * x**0.75 * np.exp(0.05 * rng.standard_normal(x.size))
    fit = fit_power_law(x, U)
    lx, lU = np.log(x), np.log(U)
    slope, intercept = np.polyfit(lx, lU, 1)
    rss = np.sum((lU - intercept - slope * lx) ** 2)
    se = math.sqrt(rss / (x.size - 2) / np.sum((lx - lx.mean()) ** 2))
    assert fit.beta == pytest.approx(slope, rel=1e-10)
    assert fit.prefactor == pytest.approx(math.exp(intercept), rel=1e-10)
    assert fit.beta_stderr == pytest.approx(se, rel=1e-10)
    assert 0.0 < fit.r2 < 1.0


def test_noisy_coverage():
    """β ± 2 se covers the truth in about 95 % of noisy samples (t with 18 dof: 94 %)."""
    beta, n_seeds, hits, within3 = 0.75, 200, 0, 0
    x = np.linspace(0.1, 0.6, 20)
    for seed in range(n_seeds):
        rng = np.random.default_rng(seed)
        U = 1.3 * x**beta * np.exp(0.1 * rng.standard_normal(x.size))
        fit = fit_power_law(x, U)
        z = abs(fit.beta - beta) / fit.beta_stderr
        hits += z <= 2.0
        within3 += z <= 3.0
    assert hits >= 0.9 * n_seeds
    assert within3 >= 0.98 * n_seeds


def test_window_ignores_outside_points():
    x = np.arange(101) / 100.0
    U = np.where((x >= 0.1) & (x <= 0.6), 2.0 * x**0.75, 5.0 * x**3 + 1.0)
    U[0] = 0.0
    fit = fit_power_law(x, U)
    assert fit.beta == pytest.approx(0.75, abs=1e-12)
    assert fit.prefactor == pytest.approx(2.0, rel=1e-12)
    assert fit.n_points == 51
    assert fit.x_min == pytest.approx(0.1) and fit.x_max == pytest.approx(0.6)
    narrow = fit_power_law(x, 4.0 * x**1.5, window=(0.3, 0.4))
    assert narrow.n_points == 11 and narrow.beta == pytest.approx(1.5, abs=1e-12)


def test_nonpositive_energy_ignored():
    x = np.linspace(0.1, 0.6, 10)
    U = 3.0 * x**0.8
    U[[2, 5]] = [0.0, -1.0]
    fit = fit_power_law(x, U)
    assert fit.n_points == 8
    assert fit.beta == pytest.approx(0.8, abs=1e-12)


def test_unsorted_input(rng):
    x = np.linspace(0.1, 0.6, 15)
    U = 0.5 * x**0.75 * np.exp(0.02 * rng.standard_normal(x.size))
    perm = rng.permutation(x.size)
    a, b = fit_power_law(x, U), fit_power_law(x[perm], U[perm])
    assert b.beta == pytest.approx(a.beta, rel=1e-12)
    assert b.beta_stderr == pytest.approx(a.beta_stderr, rel=1e-9)
    assert b.prefactor == pytest.approx(a.prefactor, rel=1e-12)
    assert (b.x_min, b.x_max) == (a.x_min, a.x_max)


def test_too_few_points():
    x = np.array([0.05, 0.2, 0.5, 0.9])
    with pytest.raises(ValueError, match=r"needs at least 3 points in \[0.1, 0.6\], got 2"):
        fit_power_law(x, x**2)
    with pytest.raises(ValueError, match="got 0"):
        fit_power_law(x, x**2, window=(2.0, 3.0))


def test_length_mismatch():
    with pytest.raises(ValueError, match="same length"):
        fit_power_law([0.1, 0.2, 0.3], [1.0, 2.0])


def test_energy_peak_finds_jump():
    x = np.linspace(0.0, 0.1, 41)
    U = 50.0 * x**2
    U[25:] = U[25:] * 0.3          # the energy drops at a jump after step 24
    peak = energy_peak(x, U)
    assert isinstance(peak, EnergyPeak)
    assert peak.found and peak.index == 24
    assert peak.x == pytest.approx(x[24]) and peak.U == pytest.approx(U[24])


def test_energy_peak_plateau_then_drop():
    U = np.array([0.0, 1.0, 2.0, 2.0, 1.0, 3.0])
    peak = energy_peak(np.arange(6.0), U)
    assert peak.found and peak.index == 3


def test_energy_peak_monotone():
    x = np.linspace(0.0, 1.0, 10)
    peak = energy_peak(x, x**2)
    assert not peak.found
    assert peak.index == 9 and peak.x == 1.0 and peak.U == 1.0
    assert not energy_peak([0.0, 1.0], [0.0, 1.0]).found
    with pytest.raises(ValueError):
        energy_peak([], [])


def test_quadratic_rise():
    x = np.linspace(0.0, 0.05, 26)
    U = 7.0 * x**2
    U[20:] = 0.2 * U[20:]
    peak = energy_peak(x, U)
    fit = quadratic_rise(x, U, peak.x)
    assert fit.beta == pytest.approx(2.0, abs=1e-12)
    assert fit.prefactor == pytest.approx(7.0, rel=1e-10)
    assert fit.n_points == 19           # x = 0 is left out
    with pytest.raises(ValueError, match=r"\(0, 0.003\], got 1"):
        quadratic_rise(x, U, 0.003)


def test_pogorelov_scale():
    assert pogorelov_scale(2.0, 0.01, 4.0) == pytest.approx(2.0 * 1e-5 * 2.0, rel=1e-14)
    assert pogorelov_scale(1.0, 1.0, 1.0) == 1.0
    with pytest.raises(ValueError, match="h must be positive"):
        pogorelov_scale(1.0, 0.0, 1.0)
