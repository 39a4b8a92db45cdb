"""Co-design (stagedrone_jax.analyses.codesign): exact gradients vs central finite differences, the
optimiser against a dense grid on a small case, `stagedrone optimize` with resume, and the
optimised config confirmed by `stagedrone sweep` (run_case).

Small case: the paper's 7 kg quad (Kim & Son 2025, sec. 3.1) with 8 blade stations, a 90 min
target and stage counts 1..3 (so the grid can cover the allocation simplex). Every compiled
function is built once at module level.
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.analyses import codesign as cd
from stagedrone_jax.analyses.case import evaluate_allocation, to_numpy
from stagedrone_jax.analyses.design_sweep import sweep_design
from stagedrone_jax.app import optimize as optimize_app
from stagedrone_jax.app.case import run_case
from stagedrone_jax.app.reproduce import CONFIG_DIR
from stagedrone_jax.cli import main
from stagedrone_jax.io.builders import build_models, build_models_and_parts, design_from_config
from stagedrone_jax.io.config import config_to_toml, load_config
from stagedrone_jax.io.problem_builders import problem_from_config
from stagedrone_jax.system.design import PropDesign
from stagedrone_jax.system.staging import exceeds_limit

I_MAX = 4
TARGET_H = 1.5


def _small_cfg(**opt):
    cfg = load_config(CONFIG_DIR / "paper_7kg.toml")
    settings = dict(
        max_stages=3,
        n_starts=2,
        n_steps=40,
        checkpoint_every=10,
        grid_points=4,
        compare_allocation=False,
    )
    settings.update(opt)
    return dataclasses.replace(
        cfg,
        rotor=dataclasses.replace(cfg.rotor, n_stations=8),
        mission=dataclasses.replace(
            cfg.mission, target_endurance_min=TARGET_H * 60, max_stages=20, plot_stages=(1, 2)
        ),
        optimize=dataclasses.replace(cfg.optimize, **settings),
    )


CFG = _small_cfg()
MODELS = build_models(CFG)
DESIGN, SHAPE = design_from_config(CFG)


def _objectives(p):
    """[battery mass at target, endurance at budget, take-off mass, uniform max endurance]
    as functions of p = (radius, solidity, twist, pitch, budget, logits[0:4])."""
    d = PropDesign(p[0], p[1], p[2], p[3])
    budget, z = p[4], p[5:]
    mass = cd.battery_mass_at_target(MODELS, SHAPE, d, z, 3, TARGET_H, budget)
    endurance = cd.endurance_at_budget(MODELS, SHAPE, d, z, 3, budget)
    takeoff, _ = cd.takeoff_mass_for_target(MODELS, SHAPE, d, z, 3, TARGET_H)
    uniform = sweep_design(MODELS, d, SHAPE, mode="max_endurance", max_stages=I_MAX).endurance_h[2]
    return jnp.stack([mass, endurance, takeoff, uniform])


P0 = jnp.concatenate(
    [
        cd.design_vector(DESIGN),
        jnp.array([float(MODELS.vehicle.battery_budget_kg)]),
        jnp.array([0.3, -0.2, 0.1, 0.0]),
    ]
)
_jac = jax.jit(jax.jacrev(_objectives))
_batch = jax.jit(jax.vmap(_objectives))


def _fd_and_ad():
    steps = 1e-5 * jnp.maximum(jnp.abs(P0), 1.0)
    eye = jnp.eye(P0.size) * steps[:, None]
    vals = np.asarray(_batch(jnp.concatenate([P0[None], P0 + eye, P0 - eye])))
    base, plus, minus = vals[0], vals[1 : P0.size + 1], vals[P0.size + 1 :]
    fd = ((plus - minus) / (2 * np.asarray(steps)[:, None])).T  # (4 outputs, 9 inputs)
    return base, fd, np.asarray(_jac(P0))


_FD = {}


def _cached():
    if not _FD:
        _FD["v"] = _fd_and_ad()
    return _FD["v"]


# 32 s with the next, which shares its finite differences (slow step: issue 16)
@pytest.mark.slow
def test_allocation_gradients_match_central_differences():
    """Allocation logits (implicit endurance root and take-off fixed point included)."""
    base, fd, ad = _cached()
    assert np.all(np.isfinite(ad))
    # the objectives really depend on the budget and the allocation (columns 4..7)
    assert np.all(np.abs(ad[:2, 4]) > 1e-3) and np.all(np.abs(ad[:3, 5:8]) > 1e-8)
    cols = slice(5, 9)
    scale = np.abs(fd[:, cols]).max()
    np.testing.assert_allclose(ad[:, cols], fd[:, cols], rtol=2e-5, atol=1e-6 * scale)
    # masked stages beyond the count carry no gradient
    assert np.all(ad[:3, 8] == 0.0)
    # plausible values: packs lighter than the budget, take-off mass above the dry mass
    assert 0 < base[0] < float(MODELS.vehicle.battery_budget_kg)
    assert float(MODELS.vehicle.dry_mass_kg) < base[2] < float(MODELS.vehicle.takeoff_mass_kg)


# Was a strict xfail: the power curve's RPM sample span was stop_gradient'ed, so AD missed how
# the (inexact, stall-stepped) fit moves with its samples. Fixed in powercurve.py.
# shares the 32 s of finite differences above (slow step: issue 16)
@pytest.mark.slow
def test_design_and_budget_gradients_match_central_differences():
    """Radius, solidity, twist, pitch and the budget all move the power curve's samples."""
    _, fd, ad = _cached()
    scale = np.abs(fd[:, :5]).max()
    np.testing.assert_allclose(ad[:, :5], fd[:, :5], rtol=2e-5, atol=1e-6 * scale)


# 11 s (slow step: issue 16)
@pytest.mark.slow
def test_uniform_logits_reproduce_the_paper_split():
    """Zero logits are the uniform allocation: same mass as the existing sweep, and the take-off
    fixed point closes (W = dry + packs(W))."""
    p = P0.at[5:].set(0.0).at[4].set(float(MODELS.vehicle.battery_budget_kg))
    vals = np.asarray(_batch(p[None]))[0]
    sw = jax.jit(lambda d: sweep_design(MODELS, d, SHAPE, TARGET_H, max_stages=I_MAX))(DESIGN)
    np.testing.assert_allclose(vals[0], float(sw.total_battery_mass_kg[2]), rtol=1e-12)
    np.testing.assert_allclose(vals[1], vals[3], rtol=1e-10)  # endurance root, same split
    fractions, active = cd.allocation_fractions(jnp.zeros(I_MAX), 3)
    np.testing.assert_allclose(np.asarray(fractions), [1 / 3, 1 / 3, 1 / 3, 0.0], rtol=1e-15)
    assert np.asarray(active).tolist() == [True, True, True, False]


@pytest.fixture(scope="module")
def optimize_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("opt")
    cfg_path = root / "small.toml"
    cfg_path.write_text(config_to_toml(CFG))
    out = root / "out"
    rc = main(["optimize", str(cfg_path), "--out", str(out), "--no-progress"])
    assert rc == 0
    return cfg_path, out, json.loads((out / "optimize.json").read_text())


def test_optimizer_meets_or_beats_grid_and_baseline(optimize_run):
    _, out, doc = optimize_run
    key = doc["objective"]
    assert key == "total_battery_mass_kg"
    opt, grid, base = doc["optimized"], doc["grid_best"], doc["baseline"]
    assert opt["feasible"] and not any(c["violated"] for c in opt["constraints"].values())
    assert grid[key] is not None
    assert opt[key] <= grid[key]
    assert opt[key] <= base[key]
    assert doc["optimizer_beats_grid"] is True
    ev = doc["evaluations"]
    assert ev["grid_model_evaluations"] > ev["grid_power_curves"] == 4**4
    assert ev["optimizer_value_and_gradient_evaluations"] == 40 * 3 * 2
    assert set(opt["constraints"]) == set(cd.CONSTRAINT_NAMES)
    assert (out / "convergence.png").stat().st_size > 0
    assert abs(sum(opt["durations_min"]) - TARGET_H * 60) < 1e-6
    # the best design's largest constraint violation is within the shared tolerance
    assert max(c["g"] for c in opt["constraints"].values()) <= cd.FEASIBILITY_TOL
    # augmented Lagrangian multipliers: one per constraint but the radius (a box bound), >= 0,
    # and (complementary slackness) a constraint far from its limit carries none
    for name, c in opt["constraints"].items():
        lam = c["multiplier"]
        assert (lam is None) == (name == "radius")
        if lam is not None:
            assert lam >= 0.0
            if c["g"] < -0.05:
                assert lam == 0.0, name


def test_multipliers_of_masked_stages_stay_zero(optimize_run):
    """Every lane of the run (its checkpoint): the multipliers of the stages beyond the lane's
    stage count stay exactly 0, all are >= 0, the penalty never fell below its start."""
    _, out, _ = optimize_run
    with np.load(out / optimize_app.CHECKPOINT_NAME) as z:
        lam, lanes, mu = z["codesign_multipliers"], z["codesign_n_lane"], z["codesign_penalty"]
    i_max, n_s = CFG.optimize.max_stages, len(cd.STAGE_CONSTRAINTS)
    assert lam.shape == (len(lanes), i_max * n_s + 1)
    assert sorted(set(lanes.tolist())) == list(range(1, i_max + 1))
    for row, n in zip(lam, lanes, strict=True):
        stage = row[:-1].reshape(i_max, n_s)
        assert np.all(stage[n:] == 0.0) and np.all(row >= 0.0)
    assert np.all(mu >= cd.OptimizerSettings().mu_start)


def test_optimized_toml_is_confirmed_by_sweep(optimize_run):
    _, out, doc = optimize_run
    cfg = load_config(out / "optimized.toml")
    res = run_case(cfg)
    opt = doc["optimized"]
    assert res["feasible"] == [True]
    assert res["stage_counts"] == [opt["stages"]]
    np.testing.assert_allclose(res["total_battery_mass_kg"][0], opt["total_battery_mass_kg"], 2e-6)
    np.testing.assert_allclose(res["endurance_min"][0], opt["endurance_min"], 2e-6)
    # optimized.toml holds the optimiser's design to the last bit (the JSON's 7 digits once put
    # a budget-active design 3e-9 over its budget in the sweep): the sweep re-evaluates the very
    # design the optimiser called feasible, far inside the shared tolerance
    cfg_path, _, _ = optimize_run
    problem = problem_from_config(load_config(cfg_path))
    with np.load(out / optimize_app.CHECKPOINT_NAME) as z:
        data = {k: z[k] for k in z.files}
    result = optimize_app._result_from(data, "codesign", False)
    dv, zz = optimize_app.per_stage_best(problem, result)
    k = opt["stages"] - 1
    rotor = cfg.rotor
    assert [rotor.radius_m, rotor.solidity, rotor.twist_deg, rotor.pitch_075_deg] == list(dv[k])
    counts = jnp.arange(1, problem.max_stages + 1)
    ev = cd.evaluate_lanes(problem, jnp.asarray(dv), jnp.asarray(zz), counts)
    exact = float(ev.total_battery_mass_kg[k])
    # what run_case computes, before its JSON rounds it to 7 digits
    models, _ = build_models_and_parts(cfg)
    dur_h = np.asarray(cfg.mission.durations_min, float) / 60.0
    swept = to_numpy(evaluate_allocation(models, dur_h, sizing=cfg.mission.sizing))
    np.testing.assert_allclose(float(swept["total"]), exact, rtol=1e-12)
    assert int(swept["status"]) == 0
    budget = float(MODELS.vehicle.battery_budget_kg)
    assert not bool(exceeds_limit(float(swept["total"]), budget))
    assert bool(cd.is_feasible(np.asarray(ev.g)[k], int(np.asarray(ev.status)[k])))


def test_bound_warning_names_the_variable_the_bound_and_the_config_key():
    box = {"radius_m": [0.15, 0.3], "solidity": [0.05, 0.25], "twist_deg": [0.0, 25.0]}
    box["pitch_075_deg"] = [2.0, 25.0]
    design = {"radius_m": 0.3, "solidity": 0.05, "twist_deg": 12.5, "pitch_075_deg": 25.0}
    at = {"radius_m": "upper", "solidity": "lower", "twist_deg": None, "pitch_075_deg": "upper"}
    doc = {"box": box, "optimized": {"design": design, "design_at_bound": at}}
    cfg = dataclasses.replace(
        CFG, optimize=dataclasses.replace(CFG.optimize, max_radius_m=None, min_radius_m=0.15)
    )
    lines = optimize_app.bound_warnings(cfg, doc)
    assert len(lines) == 3 and all(x.startswith("warning: ") for x in lines)
    radius, solidity, pitch = lines
    assert "radius_m = 0.3 " in radius and "upper bound 0.3 " in radius
    assert "rotor.radius_m" in radius and "optimize.max_radius_m unset" in radius
    assert "solidity = 0.05 " in solidity and "lower bound 0.05 " in solidity
    assert "optimize.solidity_range[0]" in solidity
    assert "pitch_075_deg = 25 " in pitch and "optimize.pitch_range_deg[1]" in pitch
    cfg = dataclasses.replace(cfg, optimize=dataclasses.replace(cfg.optimize, max_radius_m=0.3))
    assert "(set by optimize.max_radius_m)" in optimize_app.bound_warnings(cfg, doc)[0]
    doc["optimized"]["design_at_bound"] = dict.fromkeys(at)
    assert optimize_app.bound_warnings(cfg, doc) == []


def test_the_first_chunk_has_the_signature_of_the_rest():
    """One compiled program serves every chunk of a phase: the initial state carries the types a
    chunk returns (no weak types), so the first chunk is not a program of its own. A weakly typed
    inf in it made `stagedrone optimize` trace and compile each phase's chunk twice (about 50 s
    of a cold closure_7kg run)."""
    from stagedrone_jax.analyses.codesign.optimizer import _run_chunk_leaves

    problem = problem_from_config(CFG)
    settings = cd.OptimizerSettings(n_starts=2, n_steps=20, chunk=10)

    def avals(leaves):
        return [(x.shape, x.dtype, x.weak_type) for x in map(jax.typeof, leaves)]

    for fixed in (True, False):
        state, n_lane = cd.initial_state(problem, settings, fixed)
        out, _ = jax.eval_shape(
            lambda p, s, n, fixed=fixed: _run_chunk_leaves(
                p, s, n, settings=settings, fixed_design=fixed, n_steps=10
            ),
            problem,
            state,
            n_lane,
        )
        assert avals(jax.tree_util.tree_leaves(state)) == avals(out)


def test_resume_after_interrupt_gives_the_same_result(optimize_run, tmp_path, monkeypatch, capsys):
    cfg_path, _, doc = optimize_run
    out = tmp_path / "out"
    real_save = optimize_app._save_checkpoint
    calls = []

    def save_then_interrupt(path, data):
        real_save(path, data)
        calls.append(1)
        if len(calls) == 3:  # after the grid and two chunks of steps
            raise KeyboardInterrupt

    monkeypatch.setattr(optimize_app, "_save_checkpoint", save_then_interrupt)
    assert main(["optimize", str(cfg_path), "--out", str(out), "--no-progress"]) == 130
    assert (out / optimize_app.CHECKPOINT_NAME).exists() and not (out / "optimize.json").exists()
    monkeypatch.setattr(optimize_app, "_save_checkpoint", real_save)
    # without --resume an existing checkpoint is not overwritten
    assert main(["optimize", str(cfg_path), "--out", str(out), "--no-progress"]) == 2
    assert main(["optimize", str(cfg_path), "--out", str(out), "--resume", "--no-progress"]) == 0
    again = json.loads((out / "optimize.json").read_text())
    assert again["optimized"] == doc["optimized"]
    assert again["grid_best"] == doc["grid_best"]
    # one console warning per design variable at a box bound, naming the bound
    err = capsys.readouterr().err
    at = {k: v for k, v in again["optimized"]["design_at_bound"].items() if v is not None}
    assert len(again["warnings"]) == len(at)
    for line, (name, which) in zip(again["warnings"], at.items(), strict=True):
        assert line in err and f"optimized {name} = " in line and f"its {which} bound" in line


@pytest.mark.slow  # two optimize runs in fresh processes with an empty cache: about 70 s
def test_a_second_optimize_run_compiles_nothing(tmp_path):
    """The run that traces and stores optimize's programs (io/program_cache) compiles the very
    modules a later run loads, so the second run adds nothing to the compilation cache. Before,
    it compiled them once more (28 s against 8 s on the small case here)."""
    import os
    import subprocess
    import sys

    cfg_path = tmp_path / "small.toml"
    cfg_path.write_text(config_to_toml(CFG))
    cache = tmp_path / "cache"
    env = {**os.environ, "STAGEDRONE_CACHE_DIR": str(cache), "MPLBACKEND": "Agg"}

    def run(k):
        argv = ["optimize", str(cfg_path), "--out", str(tmp_path / f"out{k}"), "--no-progress"]
        cmd = [sys.executable, "-m", "stagedrone_jax", *argv]
        subprocess.run(cmd, env=env, check=True, capture_output=True)
        return sorted(p.name for p in cache.iterdir() if p.is_file())

    first = run(1)
    # one phase (compare_allocation off): one chunk program serves all its chunks (the first
    # chunk was a program of its own before 96d2e35)
    assert len(list((cache / "programs").glob("codesign_chunk-*.prog"))) == 1
    assert run(2) == first
    assert (tmp_path / "out2" / "optimize.json").read_bytes() == (
        tmp_path / "out1" / "optimize.json"
    ).read_bytes()


@pytest.mark.slow
def test_paper_7kg_codesign_confirmed_by_sweep(tmp_path):
    """Full size: the 7 kg case optimised from the paper's propeller, confirmed by the sweep."""
    cfg = load_config(CONFIG_DIR / "paper_7kg.toml")
    doc = optimize_app.codesign_case(
        cfg, tmp_path, max_stages=16, n_steps=150, n_starts=2, grid_points=4
    )
    opt = doc["optimized"]
    assert opt["feasible"] and doc["optimizer_beats_grid"]
    assert opt["total_battery_mass_kg"] <= doc["free_allocation"]["total_battery_mass_kg"]
    res = run_case(load_config(tmp_path / "optimized.toml"))
    assert res["feasible"] == [True]
    np.testing.assert_allclose(res["total_battery_mass_kg"][0], opt["total_battery_mass_kg"], 2e-6)


def test_allocation_grid_needs_a_step_per_stage(tmp_path):
    from stagedrone_jax._resources import CONFIGS_DIR
    from stagedrone_jax.analyses.codesign import simplex_grid
    from stagedrone_jax.io.config import ConfigError, load_config

    assert simplex_grid(3, 3).tolist() == [[1 / 3, 1 / 3, 1 / 3]]
    with pytest.raises(ValueError, match="resolution 2 < 3 stages"):
        simplex_grid(3, 2)  # used to return an empty grid and crash later
    text = (CONFIGS_DIR / "paper_7kg.toml").read_text()
    path = tmp_path / "c.toml"
    path.write_text(text + "\n[optimize]\ngrid_alloc_resolution = 2\n")
    with pytest.raises(ConfigError, match="optimize.grid_alloc_resolution"):
        load_config(path)
