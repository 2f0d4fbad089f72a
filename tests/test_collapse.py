"""The collapse job on a small sphere: stable states only, jumps at the
volume-controlled fold, energy never rising at a jump, dataset contents,
kill-and-resume equal to an uninterrupted run, config errors."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr
from petsc4py import PETSc

from pshell.config import build_config
from pshell.errors import InputError
from pshell.jobs.collapse import run_collapse
from pshell.jobs.run import run_continuation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = {"shell": {"slenderness": 30.0}, "mesh": {"level": 2},
         "imperfection": {"sigma": 0.001, "seed": 0}, "load": {"control": "collapse"},
         "collapse": {"target": 0.06, "save_at": [0.03, 0.06]}}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("collapse") / "c.nc")
    cfg = build_config(SMALL)
    ds, shapes = run_collapse(cfg, PETSc.COMM_WORLD, out)
    ds = PETSc.COMM_WORLD.tompi4py().bcast(ds, root=0)
    return ds, shapes


@pytest.mark.mpi
def test_collapse_reaches_target_through_stable_states(small_run):
    ds, _ = small_run
    assert ds.attrs["finished"] == 1
    assert abs(float(ds.dV_over_V0[-1]) - 0.06) < 1e-9
    assert (ds.n_negative.values == 0).all()
    assert (np.diff(ds.dV_over_V0.values) > 0).all()          # volume only ever removed
    assert ds.sizes["jump"] >= 1
    # the energy never rises at a jump, and the first jump drops the pressure sharply
    assert (ds.jump_energy_after.values <= ds.jump_energy_before.values).all()
    assert float(ds.jump_pressure_after_over_pci[0]) < 0.5 * float(
        ds.jump_pressure_before_over_pci[0])
    assert int(ds.jump_n_indentations_after[0]) >= 1 and int(ds.jump_n_indentations_before[0]) == 0
    for name in ("energy_contact", "min_gap_over_h", "contact_area", "ridge_corners", "phase",
                 "newton_its", "factorizations", "stretch_min", "stretch_max"):
        assert name in ds
    # a shallow dimple at R/h = 30: membrane strains of a few percent at most, none at
    # the start (the reference state)
    s_lo, s_hi = ds.stretch_min.values, ds.stretch_max.values
    assert s_lo[0] == pytest.approx(1.0, abs=1e-12) and s_hi[0] == pytest.approx(1.0, abs=1e-12)
    assert (0.9 < s_lo).all() and (s_lo[1:] < 1.0).all() and (s_hi < 1.1).all()
    assert ds.attrs["stretch_min_all"] == pytest.approx(float(s_lo.min()))
    assert ds.attrs["final_phase"] in ("single", "double", "multiple")
    assert (ds.energy_barrier.values == 0.0).all()      # no area barrier in this config


@pytest.mark.mpi
def test_first_jump_is_at_the_volume_controlled_fold(small_run):
    ds, _ = small_run
    table = {k: dict(v) for k, v in SMALL.items() if k != "collapse"}
    table["load"] = {"control": "volume"}
    table["continuation"] = {"max_steps": 80}
    cfg = build_config(table)
    run, _ = run_continuation(cfg, PETSc.COMM_WORLD)
    run = PETSc.COMM_WORLD.tompi4py().bcast(run, root=0)
    p_fold = run.attrs["p_c_over_pci"]
    p_jump = float(ds.jump_pressure_before_over_pci[0])
    assert abs(p_jump / p_fold - 1.0) < 5e-3, (p_jump, p_fold)
    assert abs(float(ds.jump_dV_over_V0[0]) - run.attrs["critical_dV_over_V0"]) < 5e-4


def _cli(args, **kw):
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    return subprocess.Popen([sys.executable, "-m", "pshell", *args], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, **kw)


def _config(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[shell]\nslenderness = 30\n[mesh]\nlevel = 2\n[imperfection]\n'
                    'sigma = 0.001\n[load]\ncontrol = "collapse"\n[collapse]\ntarget = 0.06\n'
                    'save_at = [0.06]\ncheckpoint_interval = 0.2\n')
    return str(path)


def test_kill_and_resume_equals_uninterrupted(tmp_path):
    cfg = _config(tmp_path)
    ref = str(tmp_path / "ref.nc")
    p = _cli(["run", cfg, "-o", ref, "--no-progress"])
    assert p.wait(timeout=600) == 0, p.stderr.read().decode()
    a = xr.load_dataset(ref)
    rnd = random.Random(7)
    for k in range(2):
        out = str(tmp_path / f"k{k}.nc")
        p = _cli(["run", cfg, "-o", out, "--no-progress"])
        time.sleep(rnd.uniform(4.0, 9.0))
        p.send_signal(signal.SIGKILL)
        p.wait()
        for _ in range(6):      # resume (killed again if it was too early to checkpoint)
            q = _cli(["run", cfg, "-o", out, "--no-progress", "--resume"])
            assert q.wait(timeout=600) == 0, q.stderr.read().decode()
            if os.path.exists(out):
                break
        b = xr.load_dataset(out)
        assert b.sizes == a.sizes
        for name in ("dV_over_V0", "pressure", "energy_total", "energy_bending",
                     "jump_dV_over_V0", "jump_energy_after"):
            assert np.allclose(a[name].values, b[name].values, rtol=1e-10, atol=1e-14), name
        assert (a.phase.values == b.phase.values).all()


class _Killed(Exception):
    pass


@pytest.mark.mpi
def test_a_checkpoint_inside_a_jump_resumes_its_descent(small_run, tmp_path, monkeypatch):
    """With a checkpoint due at every chance, the run is stopped right after the
    checkpoint written between two factorisations of its first jump's descent; the
    resumed run starts inside that descent and ends with the records of the
    uninterrupted run."""
    import pshell.jobs.collapse as job
    from pshell.jobs import checkpoint

    ref, _ = small_run
    out = str(tmp_path / "k.nc")
    cfg = build_config(SMALL)
    monkeypatch.setattr(checkpoint.Timer, "due", lambda self: True)
    save = job._save_checkpoint
    inside = []

    def save_then_stop(path, driver, *args):
        save(path, driver, *args)
        if driver.state()["descent"] is not None:
            inside.append(path)
            if len(inside) == 3:
                raise _Killed

    monkeypatch.setattr(job, "_save_checkpoint", save_then_stop)
    with pytest.raises(_Killed):
        run_collapse(cfg, PETSc.COMM_WORLD, out)
    monkeypatch.setattr(job, "_save_checkpoint", save)
    meta = checkpoint.read(inside[-1], checkpoint.config_hash(cfg),
                           PETSc.COMM_WORLD.getSize(), PETSc.COMM_WORLD)["meta"]
    assert meta["descent"] is not None and len(meta["jumps"]) == 0
    ds, _ = run_collapse(cfg, PETSc.COMM_WORLD, out, resume=True)
    ds = PETSc.COMM_WORLD.tompi4py().bcast(ds, root=0)
    assert ds.sizes == ref.sizes
    for name in ("dV_over_V0", "pressure", "energy_total", "jump_dV_over_V0",
                 "jump_energy_after", "jump_factorizations"):
        assert np.allclose(ref[name].values, ds[name].values, rtol=1e-10, atol=1e-14), name
    # the descent went on where it was (a run restarted at the step would have redone
    # the step's tries and the descent's first factorisations)
    assert ds.attrs["stats_factorizations"] == ref.attrs["stats_factorizations"]


@pytest.mark.mpi
@pytest.mark.parametrize("squash", [True, False])
def test_a_failed_collapse_says_when_an_element_has_collapsed(tmp_path, monkeypatch, squash):
    """A collapse whose driver fails (PathError) says in its stop message when the last
    stable state is compressed past the softening stretch 1/sqrt(3) of the membrane law
    (here the sphere flattened onto the plane x = 0: stretch |n_x|, near 0 along a great
    circle), and not otherwise (the reference state)."""
    import pshell.jobs.collapse as job
    from continuation.stable_path import PathError
    from helpers import set_natural

    def fail(driver, rec, problem, model, *args):
        loc = model.local
        mpi = loc.comm.tompi4py()
        X = np.zeros((loc.n_vertices_global, 3))
        X[loc.vertex_gid[loc.owned_vertices]] = loc.points[loc.owned_vertices]
        mpi.Allreduce(X.copy(), X)
        u = np.zeros_like(X)
        if squash:
            u[:, 0] = -X[:, 0]
        set_natural(problem, driver.w, u, np.zeros(problem.n_extra))
        raise PathError("the descent at mu = 1 did not reach a stable state")

    monkeypatch.setattr(job, "_drive", fail)
    cfg = build_config({**SMALL, "mesh": {"level": 1}})
    ds, _ = run_collapse(cfg, PETSc.COMM_WORLD, str(tmp_path / "f.nc"))
    ds = PETSc.COMM_WORLD.tompi4py().bcast(ds, root=0)
    msg = ds.attrs["stop_message"]
    assert msg.startswith("the descent at mu = 1 did not reach a stable state")
    assert ("an element has collapsed" in msg) == squash, msg
    assert ds.attrs["finished"] == 0


def test_info_of_a_checkpoint_summary(tmp_path, capsys):
    """``pshell info`` of the records of a collapse checkpoint (scripts/checkpoint_summary.py)
    prints their summary instead of failing on the missing run attributes."""
    from pshell.cli import main

    out = str(tmp_path / "c.nc")
    cfg = build_config(SMALL)
    run_collapse(cfg, PETSc.COMM_WORLD, out)
    ckpt = str(tmp_path / "c.ckpt.npz")
    part = str(tmp_path / "part.nc")
    done = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "checkpoint_summary.py"),
                           ckpt, part, "--commit", "abc1234", "--command", "test"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    capsys.readouterr()
    assert main(["info", part]) == 0
    text = capsys.readouterr().out
    with np.load(ckpt) as z:
        meta = json.loads(str(z["meta"]))
    rows = meta["rows"]
    assert text.startswith("partial collapse records of c.ckpt.npz (checkpoint of ")
    assert f"code abc1234, {PETSc.COMM_WORLD.getSize()} rank(s))" in text
    assert (f"{len(rows) - 1} volume steps to dV/V0 = {rows[-1]['dV_over_V0']:.4f}, "
            f"{len(meta['jumps'])} jumps, {meta['stats']['factorizations']} factorisations"
            in text)
    assert f"smallest principal stretch {min(r['stretch_min'] for r in rows):.3f}" in text


@pytest.mark.parametrize("key,value,msg", [
    ("target", 1.5, "collapse.target must be in (0, 0.99]"),
    ("jump_method", "magic", "jump_method must be one of"),
    ("save_at", [0.95], "save_at values must be in"),
    ("step", -0.1, "collapse step must be a positive number"),
    ("contact_stiffness", 0.1, "contact stiffness must be a number in"),
])
def test_bad_collapse_keys_are_refused(key, value, msg):
    table = {"load": {"control": "collapse"}, "collapse": {key: value}}
    with pytest.raises(InputError, match=msg.replace("(", r"\(").replace(")", r"\)")
                       .replace("]", r"\]").replace("[", r"\[")):
        build_config(table)


@pytest.mark.mpi
def test_checkpoint_state_is_in_the_original_vertex_order():
    """A mesh is not distributed the same way twice (the owned vertex counts differ
    from run to run), so checkpoints keep states in the original vertex order:
    gather_natural agrees with the test helpers' natural order on any ranks, and
    scatter_natural inverts it."""
    from helpers import get_natural, make_model, set_natural
    from pshell.problems.collapse import CollapseProblem

    model = make_model(PETSc.COMM_WORLD, level=2, slenderness=30.0)
    prob = CollapseProblem(model)
    n = model.local.n_vertices_global
    rng = np.random.default_rng(3)
    u = rng.standard_normal((n, 3))
    extra = rng.standard_normal(prob.n_extra)
    w = prob.create_vec()
    set_natural(prob, w, u, extra)
    arr = prob.gather_natural(w)
    arr = PETSc.COMM_WORLD.tompi4py().bcast(arr, root=0)
    assert np.array_equal(arr[:3 * n].reshape(n, 3), u) and np.array_equal(arr[3 * n:], extra)
    u2, _ = get_natural(prob, w)
    assert np.array_equal(u2, u)
    w2 = prob.scatter_natural(arr if PETSc.COMM_WORLD.rank == 0 else None)
    assert np.array_equal(w2.getArray(), w.getArray())


def test_results_converge_as_the_contact_stiffness_grows(tmp_path):
    """A level-2 collapse into contact (from dV/V0 ~ 0.30) to 0.45, then the end state
    solved again at the same volume with the stiffness kappa doubled four times: the
    state of the run is recovered from its saved limit surface (the pressure to 1e-6,
    in at most 3 Newton iterations), every state stays stable, the elastic energy,
    the pressure and the smallest gap change monotonically, the pressure and gap by
    less and less.  (At level 2 the range delta is 6.9 h; the level-4 study of the
    README shows the same at R/h = 50.)"""
    from dataclasses import replace

    from pshell.problems.collapse import CollapseProblem
    from pshell.shell.model import build_model

    table = {k: dict(v) for k, v in SMALL.items()}
    # the bounds below were set on the state the chord corrector reaches at 0.45 (this
    # level-2 path picks its indentations at its jumps, and the Newton-Krylov path
    # reaches another state, more deeply in contact, and so does the tangent predictor):
    # the run is pinned to it
    table["collapse"] = {"target": 0.45, "save_at": [0.45], "corrector": "chord",
                         "predictor": "secant"}
    cfg = build_config(table)
    comm = PETSc.COMM_SELF
    ds, shapes = run_collapse(cfg, comm, str(tmp_path / "c.nc"))
    assert ds.attrs["contact_onset_dV_over_V0"] < 0.4
    disp = shapes[-1][1]["point_data"]["displacement"]
    model = build_model(cfg.shell, cfg.mesh, cfg.imperfection, comm)
    mu = model.reference_volume * (1.0 - 0.45)
    rows, w = [], None
    for kappa in (1000.0, 2000.0, 4000.0, 8000.0, 16000.0):
        prob = CollapseProblem(model, replace(cfg.collapse.contact, stiffness=kappa))
        w = prob.state_from_limit(disp) if w is None else w
        its, index = prob.solve_at(w, mu)
        obs = prob.observe(w, mu)
        assert index == 0
        if kappa == 1000.0:
            assert its <= 3
            assert abs(obs["pressure"] / float(ds.pressure[-1]) - 1.0) < 1e-6
        rows.append((obs["energy_membrane"] + obs["energy_bending"], obs["pressure"],
                     obs["min_gap_over_h"]))
    rows = np.array(rows)
    diffs = [np.diff(rows[:, k]) for k in range(3)]
    for d in diffs:
        assert (np.sign(d) == np.sign(d[0])).all(), diffs
    # pressure and gap: the last doublings change them less and less (measured at
    # level 2: pressure 1.17, 1.15, 1.00, 0.80 e-6 E; gap 0.067, 0.069, 0.063, 0.054 h);
    # the elastic energy moves by < 1e-4 of itself per doubling (measured 5e-5 to 7e-5)
    for d in diffs[1:]:
        assert abs(d[-1]) < abs(d[-2]) < abs(d[-3]), diffs
    assert (np.abs(diffs[0]) < 1e-4 * rows[0, 0]).all(), diffs


def test_summary_names_the_model_options():
    from pshell.jobs.collapse import model_options_note

    assert model_options_note({}) == ""
    assert model_options_note({"shell_polar_cap": 0.0, "shell_area_barrier": 0.0}) == ""
    assert (model_options_note({"shell_polar_cap": 10.0, "shell_area_barrier": 0.8})
            == ", polar caps 10 deg, area barrier J0 = 0.8")
    assert model_options_note({"shell_area_barrier": 0.7}) == ", area barrier J0 = 0.7"
