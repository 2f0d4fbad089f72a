"""Collapse-run plots and shape pictures: files appear whole, bad input is refused."""

from __future__ import annotations

import os

import numpy as np
import pytest
import xarray as xr

from pshell.errors import InputError
from pshell.plots.collapse import energy_fit, plot_collapse, plot_energy_scaling
from pshell.plots.shapes import render_shape

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def icosphere(levels: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: an icosahedron with each triangle split in 4, ``levels`` times."""
    g = (1.0 + 5.0**0.5) / 2.0
    pts = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
                    [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]],
                   dtype=np.float64)
    tris = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                     [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                     [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                     [8, 6, 7], [9, 8, 1]])
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    for _ in range(levels):
        m = len(tris)
        edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]),
                        axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        mid = pts[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        ids = len(pts) + inv.reshape(-1)
        a, b, c = ids[:m], ids[m:2 * m], ids[2 * m:]
        pts = np.vstack([pts, mid])
        tris = np.vstack([np.stack([tris[:, 0], a, c], axis=1),
                          np.stack([a, tris[:, 1], b], axis=1),
                          np.stack([c, b, tris[:, 2]], axis=1), np.stack([a, b, c], axis=1)])
    return pts, tris


def collapse_dataset(n: int = 50, fit: bool = True, contact: bool = True) -> xr.Dataset:
    """A synthetic collapse run: quadratic rise, a jump at step 20, then x^0.75."""
    x = np.linspace(0.0, 0.5, n)
    jump = 20
    mem = np.where(np.arange(n) < jump, 3.0 * x**2, 0.02 * x**0.75)
    bend = np.where(np.arange(n) < jump, 0.1 * x**2, 0.01 * x**0.75)
    cont = np.where(x > 0.4, 1e-3 * (x - 0.4), 0.0)
    p = x / x[jump]
    p[jump:] = 0.3 * x[jump:] ** -0.25
    data = {"dV_over_V0": ("step", x), "pressure_over_pci": ("step", p),
            "energy_membrane": ("step", mem), "energy_bending": ("step", bend),
            "jump_dV_over_V0": ("jump", np.array([0.5 * (x[jump - 1] + x[jump])]))}
    if contact:
        data["energy_contact"] = ("step", cont)
    attrs = {"shell_slenderness": 100.0, "shell_lam": 1.0}
    if fit:
        attrs.update(energy_beta=0.75, energy_beta_stderr=0.012, energy_fit_min=0.25,
                     energy_fit_max=0.5, energy_fit_prefactor=0.03)
    return xr.Dataset(data, attrs=attrs)


def assert_only_png(folder, name: str) -> None:
    assert sorted(os.listdir(folder)) == [name]
    with open(os.path.join(folder, name), "rb") as fh:
        head = fh.read(8)
    assert head == PNG_SIGNATURE
    assert os.path.getsize(os.path.join(folder, name)) > 1000


def test_plot_collapse_writes_png(tmp_path):
    path = tmp_path / "collapse.png"
    plot_collapse(collapse_dataset(), str(path))
    assert_only_png(tmp_path, "collapse.png")


def test_plot_collapse_without_fit_or_jumps(tmp_path):
    ds = collapse_dataset(fit=False).drop_vars("jump_dV_over_V0")
    ds.attrs["energy_beta"] = float("nan")
    plot_collapse(ds, str(tmp_path / "a.png"), title="no fit")
    assert_only_png(tmp_path, "a.png")


def test_plot_collapse_no_positive_energy(tmp_path):
    ds = collapse_dataset()
    for k in ("energy_membrane", "energy_bending", "energy_contact"):
        ds[k] = ds[k] * 0.0
    plot_collapse(ds, str(tmp_path / "zero.png"))
    assert_only_png(tmp_path, "zero.png")


def test_plot_collapse_refuses_other_runs(tmp_path):
    with pytest.raises(InputError, match="is not a collapse run"):
        plot_collapse(collapse_dataset(contact=False), str(tmp_path / "x.png"))
    assert os.listdir(tmp_path) == []


def test_energy_fit_attributes():
    ds = collapse_dataset()
    assert energy_fit(ds.attrs) == (0.75, 0.012, 0.03, 0.25, 0.5)
    attrs = dict(ds.attrs, energy_beta_stderr=float("nan"))
    assert energy_fit(attrs)[1] is None
    assert energy_fit(dict(ds.attrs, energy_fit_min=float("nan"))) is None
    assert energy_fit({}) is None


def test_render_shape_icosphere(tmp_path):
    pts, tris = icosphere(3)
    assert pts.shape == (642, 3) and tris.shape == (1280, 3)
    render_shape(pts, tris, pts[:, 2], str(tmp_path / "shape.png"), title="icosphere")
    assert_only_png(tmp_path, "shape.png")


def test_render_shape_tilted_axis_and_zero_colour(tmp_path):
    pts, tris = icosphere(2)
    render_shape(1.5 * pts, tris, np.zeros(len(pts)), str(tmp_path / "flat.png"),
                 axis=(1.0, 1.0, 0.0), label="w / h")
    assert_only_png(tmp_path, "flat.png")


def test_render_shape_bad_input(tmp_path):
    pts, tris = icosphere(1)
    with pytest.raises(InputError, match="one value per point"):
        render_shape(pts, tris, np.zeros(3), str(tmp_path / "x.png"))
    with pytest.raises(InputError, match="axis"):
        render_shape(pts, tris, pts[:, 2], str(tmp_path / "x.png"), axis=(0, 0, 0))
    with pytest.raises(InputError, match="indices"):
        render_shape(pts, tris + len(pts), pts[:, 2], str(tmp_path / "x.png"))
    assert os.listdir(tmp_path) == []


def test_energy_scaling_of_several_runs(tmp_path):
    runs = []
    for rh in (30.0, 110.0):
        ds = collapse_dataset()
        ds.attrs.update(shell_slenderness=rh, pogorelov_scale=rh**-2.5)
        runs.append(ds)
    plot_energy_scaling(runs, str(tmp_path / "energy.png"))
    assert_only_png(tmp_path, "energy.png")


def test_energy_scaling_refuses_runs_without_scale(tmp_path):
    with pytest.raises(InputError, match="no pogorelov_scale"):
        plot_energy_scaling([collapse_dataset()], str(tmp_path / "energy.png"))
    with pytest.raises(InputError, match="is not a collapse run"):
        plot_energy_scaling([collapse_dataset(contact=False)], str(tmp_path / "energy.png"))
    assert os.listdir(tmp_path) == []


def test_plot_collapse_with_an_equilibrium_branch(tmp_path):
    x = np.linspace(0.0, 0.05, 40)
    branch = xr.Dataset({"dV_over_V0": ("step", x),
                         "pressure_over_pci": ("step", 1.0 - (x - 0.025) ** 2 * 400),
                         "n_negative": ("step", (x > 0.025).astype(int))},
                        attrs={"control": "volume"})
    plot_collapse(collapse_dataset(), str(tmp_path / "b.png"), branches=[branch], dV_max=0.06)
    assert_only_png(tmp_path, "b.png")
