"""Continuation of shells: configs, paths under both controls, events, ranks."""

import numpy as np
import pytest
from petsc4py import PETSc

from pshell.config import build_config, load_config, parse_override
from pshell.errors import InputError
from pshell.jobs.buckle import run_buckle
from pshell.jobs.run import run_continuation


def _cfg(control="pressure", level=3, sigma=0.001, seed=0, **cont):
    table = {"shell": {"slenderness": 50.0}, "mesh": {"level": level},
             "imperfection": {"sigma": sigma, "seed": seed}, "load": {"control": control},
             "continuation": {"max_steps": 40, **cont}, "output": {"shapes": "events"}}
    return build_config(table)


def _bcast(ds):
    return PETSc.COMM_WORLD.tompi4py().bcast(ds, root=0)


# config ------------------------------------------------------------------------

@pytest.mark.parametrize("table, word", [
    ({"shel": {}}, "unknown config section"),
    ({"shell": {"slendernes": 50}}, "unknown key shell.slendernes"),
    ({"shell": {"lam": "big"}}, "shell.lam must be a number"),
    ({"mesh": {"level": 2.5}}, "mesh.level must be an integer"),
    ({"mesh": {"level": 9}}, "level"),
    ({"load": {"control": "force"}}, "load.control"),
    ({"continuation": {"ds": -1.0}}, "ds"),
    ({"continuation": {"max_dV_over_V0": 1.5}}, "max_dV_over_V0"),
    ({"output": {"shapes": "some"}}, "output.shapes"),
    ({"shell": {"slenderness": 1.0}}, "slenderness"),
    ({"imperfection": {"seed": -1}}, "seed"),
])
def test_bad_config_rejected(table, word):
    with pytest.raises(InputError, match=word):
        build_config(table)


def test_overrides_and_defaults(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[shell]\nslenderness = 70\n[load]\ncontrol = "volume"\n')
    cfg = load_config(str(path), ["shell.lam=2", "continuation.max_steps=7",
                                  "load.control=pressure"])
    assert cfg.shell.slenderness == 70 and cfg.shell.lam == 2.0
    assert cfg.continuation.max_steps == 7 and cfg.control == "pressure"
    assert cfg.shell.poisson_rule == "pressure"  # "auto" follows the control
    assert parse_override("mesh.axes=[1, 2]") == ("mesh", "axes", [1, 2])
    with pytest.raises(InputError, match="section.key=value"):
        parse_override("lam=2")


# shell paths -------------------------------------------------------------------

@pytest.mark.mpi
def test_pressure_control_fold_of_imperfect_sphere():
    ds, _ = run_continuation(_cfg("pressure", max_events=1), PETSc.COMM_WORLD)
    ds = _bcast(ds)
    assert ds.attrs["stop_reason"] == "max_events"
    assert list(ds.event_kind.values) == ["fold"]
    k = int(ds.event_step[0])
    p = ds.pressure_over_pci.values
    # the fold is the maximum of the pressure along the path, located to 1e-6
    assert p[k] >= p.max() * (1 - 1e-6)
    assert abs(float(ds.tangent_mu[k])) < 0.05 * abs(float(ds.tangent_mu[1]))
    assert ds.n_negative.values[:k].max() == 0 and ds.n_negative.values[-1] == 1
    assert 0.9 < ds.attrs["p_c_over_pci"] < 1.1
    assert np.all(ds.residual_norm.values < 1e-8 * ds.attrs["p_ci"])


def test_fold_next_to_a_crossing_is_located_with_long_chord_steps():
    # lam = 2, R/h = 30: a second eigenvalue crosses just after the fold; with the chord
    # corrector's longer steps one step once went from n_neg 0 to 2 past the corner there
    # and the fold's location failed (ds_event = 0.01).  Full Newton takes short steps.
    def cfg(chord):
        table = {"shell": {"slenderness": 30.0, "lam": 2.0}, "mesh": {"level": 4},
                 "imperfection": {"sigma": 0.001, "seed": 0},
                 "continuation": {"max_steps": 60, "max_events": 1, "chord_rate": chord},
                 "output": {"shapes": "none"}}
        return build_config(table)

    chord, _ = run_continuation(cfg(0.5), PETSc.COMM_SELF)
    newton, _ = run_continuation(cfg(0.0), PETSc.COMM_SELF)
    for ds in (chord, newton):
        assert list(ds.event_kind.values) == ["fold"] and bool(ds.event_located[0])
    assert abs(chord.attrs["p_c"] / newton.attrs["p_c"] - 1.0) < 1e-6


@pytest.mark.mpi
def test_volume_control_loses_stability_at_the_pressure_limit():
    pc, _ = run_continuation(_cfg("pressure", max_events=1), PETSc.COMM_WORLD)
    vc, _ = run_continuation(_cfg("volume", max_events=1, max_steps=60), PETSc.COMM_WORLD)
    pc, vc = _bcast(pc), _bcast(vc)
    assert vc.attrs["control"] == "volume" and vc.sizes["event"] == 1
    k = int(vc.event_step[0])
    assert vc.n_negative.values[:k].max() == 0 and vc.n_negative.values[-1] == 1
    assert abs(vc.attrs["p_c"] / pc.attrs["p_c"] - 1) < 0.01
    # the volume keeps decreasing monotonically up to the event
    dv = vc.dV_over_V0.values[:k + 1]
    assert np.all(np.diff(dv) > 0)


@pytest.mark.mpi
def test_perfect_sphere_branch_point_multiplicity_matches_buckle():
    lb, _ = run_buckle(_cfg().shell, _cfg(level=3).mesh, _cfg(sigma=0.0).imperfection, 40,
                       PETSc.COMM_WORLD)
    ds, _ = run_continuation(_cfg("pressure", level=3, sigma=0.0, max_events=1),
                             PETSc.COMM_WORLD)
    lb, ds = _bcast(lb), _bcast(ds)
    assert list(ds.event_kind.values) == ["branch_point"]
    p = lb.pressure_over_pci.values
    lowest = int(np.sum(p <= p[0] * (1 + 1e-3)))
    assert int(ds.event_multiplicity[0]) == lowest
    assert int(ds.event_degree[0]) == int(lb.degree.values[0])
    # nonlinear prebuckling moves the critical pressure by O(h/R) only
    assert abs(float(ds.event_pressure_over_pci[0]) / p[0] - 1) < 0.02


@pytest.mark.mpi
@pytest.mark.parametrize("control", ["pressure", "volume"])
def test_same_path_on_all_ranks(control):
    mpi = PETSc.COMM_WORLD.tompi4py()
    if mpi.size == 1:
        pytest.skip("compares a distributed run with a serial one")
    cfg = _cfg(control, level=2, max_events=1, max_steps=60)
    par, _ = run_continuation(cfg, PETSc.COMM_WORLD)
    ser, _ = run_continuation(cfg, PETSc.COMM_SELF)  # every rank runs the serial case
    checks = None
    if mpi.rank == 0:
        same_len = par.sizes["step"] == ser.sizes["step"]
        checks = {
            "steps": same_len,
            "pressures": same_len and bool(np.allclose(
                par.pressure.values, ser.pressure.values, rtol=1e-8,
                atol=1e-12 * par.attrs["p_ci"])),
            "events": list(par.event_kind.values) == list(ser.event_kind.values),
            "index": same_len and bool(np.array_equal(par.n_negative.values,
                                                      ser.n_negative.values)),
            "multiplicity": bool(np.array_equal(par.event_multiplicity.values,
                                                ser.event_multiplicity.values)),
        }
    checks = mpi.bcast(checks, root=0)  # every rank fails alike (no rank runs ahead)
    assert all(checks.values()), checks


# command line ------------------------------------------------------------------

def _cli(args, cwd):
    from test_cli import run

    return run(args, cwd=cwd)


def test_cli_run_diagram_info(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text('[mesh]\nlevel = 2\n[imperfection]\nsigma = 0.001\n'
                   '[continuation]\nmax_steps = 6\nmax_events = 0\n[output]\nshapes = "all"\n')
    r = _cli(["run", str(cfg), "--set", "continuation.max_steps=4", "--no-progress"], tmp_path)
    assert r.returncode == 0, r.stderr
    import xarray as xr

    ds = xr.load_dataset(tmp_path / "run.nc")
    for v in ("pressure", "volume", "dV_over_V0", "energy_membrane", "energy_bending",
              "n_negative", "eig", "newton_its", "step_size", "arclength", "event_kind"):
        assert v in ds.variables, v
    assert ds.attrs["n_steps"] == 4 and ds.attrs["stop_reason"] == "max_steps"
    assert len(ds.attrs["shape_files"].split()) == 5  # every step, the start included
    assert (tmp_path / "run.pvd").exists()
    fig = tmp_path / "fig.png"
    r = _cli(["diagram", str(tmp_path / "run.nc"), "-o", str(fig)], tmp_path)
    assert r.returncode == 0 and fig.stat().st_size > 1000, r.stderr
    r = _cli(["info", str(tmp_path / "run.nc")], tmp_path)
    assert r.returncode == 0 and "4 steps" in r.stdout
    r = _cli(["diagram", str(tmp_path / "run.nc"), "-x", "nope", "-o", str(fig)], tmp_path)
    assert r.returncode == 2 and "'nope' is not a per-step variable" in r.stderr


@pytest.mark.parametrize("text, word", [
    ("[shell]\nlam = 2\nfoo = 1\n", "unknown key shell.foo"),
    ("[shell\n", "not valid TOML"),
    ('[load]\ncontrol = "force"\n', "load.control"),
    ("[shell]\nslenderness = 50  # \xe9\xff\n", "is not UTF-8 text"),
])
def test_cli_run_rejects_bad_config(tmp_path, text, word):
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(text.encode("latin-1"))
    r = _cli(["run", str(cfg)], tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "bad.nc").exists()
