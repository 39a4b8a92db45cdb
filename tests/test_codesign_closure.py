"""The co-design of a vehicle that closes (issue 14 item 5): closure sizing with scaled parts,
the sizing mass (the maximum take-off mass the motors, ESCs and frame are sized for) as a
fifth design variable, gradients through the closure and the parts against central
differences, the optimiser's result re-run by `stagedrone sweep`, and the clear refusals.

The case is configs/closure_7kg.toml with fewer stations and stage counts (every compiled
function is built once at module level)."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.analyses import codesign as cd
from stagedrone_jax.analyses.case import evaluate_allocation, to_numpy
from stagedrone_jax.app import optimize as optimize_app
from stagedrone_jax.app.case import run_case
from stagedrone_jax.app.reproduce import CONFIG_DIR
from stagedrone_jax.cli import main
from stagedrone_jax.io.builders import build_models_and_parts
from stagedrone_jax.io.config import ConfigError, config_to_toml, load_config, parse_config
from stagedrone_jax.io.problem_builders import problem_from_config
from stagedrone_jax.numerics.units import G0

N_MAX = 4


def _cfg(**opt):
    cfg = load_config(CONFIG_DIR / "closure_7kg.toml")
    settings = dict(
        max_stages=N_MAX, n_starts=1, n_steps=40, grid_points=2, compare_allocation=False
    )
    settings.update(opt)
    return dataclasses.replace(
        cfg,
        rotor=dataclasses.replace(cfg.rotor, n_stations=8, solidity=0.06, pitch_075_deg=9.0),
        mission=dataclasses.replace(cfg.mission, max_stages=8),
        optimize=dataclasses.replace(cfg.optimize, **settings),
    )


def test_min_takeoff_mass_must_lie_below_the_maximum(tmp_path):
    text = (CONFIG_DIR / "closure_7kg.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("[optimize]", "[optimize]\nmin_takeoff_mass_kg = 7.5"))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == "optimize.min_takeoff_mass_kg"
    assert "< vehicle.takeoff_mass_kg = 7 kg" in str(info.value)


def test_a_power_table_motor_is_refused_by_optimize(tmp_path):
    """A measured power table gives its own propeller's power whatever the design: the design
    gradient is zero, so optimize refuses it, naming the key, before any work."""
    from conftest import SMALL_CASE_TOML

    from stagedrone_jax.io.motor_tables import MN7005_POWER_TABLE

    toml = SMALL_CASE_TOML.replace(
        "[motor]\nefficiency = 0.877",
        f'[motor]\nmodel = "power_table"\ntable_file = "{MN7005_POWER_TABLE}"',
    )
    path = tmp_path / "table.toml"
    path.write_text(toml)
    cfg = load_config(path)
    with pytest.raises(ConfigError) as info:
        problem_from_config(cfg)
    assert info.value.key == "motor.model"
    assert "gradient is zero" in str(info.value)


@pytest.mark.slow
def test_closure_problem_matches_the_sweeps_vehicle_and_its_gradients_central_differences():
    """The problem's vehicle at the baseline is the one `stagedrone sweep` builds from the
    config (dry mass, motor winding), its closed take-off mass solves W = dry + packs(W) as
    a forward recursion flown from it confirms, and the gradients of the closed take-off mass
    and of a constraint with respect to all five design variables (the sizing mass included)
    match central differences in float64."""
    cfg = _cfg()
    problem = problem_from_config(cfg)
    assert problem.design_names[-1] == "takeoff_mass_kg"
    models, sized = build_models_and_parts(cfg)
    veh, mod, sized_p = cd.sized_vehicle(problem, problem.baseline_vector())
    np.testing.assert_allclose(float(veh.dry_mass_kg), float(models.vehicle.dry_mass_kg), 1e-12)
    np.testing.assert_allclose(
        float(mod.motor.kv_rpm_per_V), float(models.motor.kv_rpm_per_V), rtol=1e-12
    )
    f = jax.jit(lambda v: cd.evaluate_vector(problem, v, jnp.zeros(N_MAX), 3))
    v0 = problem.baseline_vector().at[4].set(5.5)
    ev = f(v0)
    # the closed mass carries exactly its packs (the recursion flown from it)
    w1 = float(ev.takeoff_mass_kg)
    np.testing.assert_allclose(w1, float(ev.dry_mass_kg) + float(ev.total_battery_mass_kg), 1e-10)
    assert w1 < 5.5 and float(ev.sizing_mass_kg) == 5.5
    # full-throttle thrust-to-weight from its definition: n T_max / (W1 g), T_max sized at 5.5 kg
    tw = 4 * float(ev.full_throttle_thrust_N) / (w1 * G0)
    np.testing.assert_allclose(tw, 2.0 * 5.5 / w1, rtol=1e-12)

    def pick(v):
        e = cd.evaluate_vector(problem, v, jnp.zeros(N_MAX), 3)
        return jnp.stack([e.objective, e.g[-1], e.stage_g[0, 0]])

    jac = np.asarray(jax.jit(jax.jacfwd(pick))(v0))
    fp = jax.jit(pick)
    h = 1e-5 * np.maximum(1.0, np.abs(np.asarray(v0)))
    fd = np.stack(
        [
            (np.asarray(fp(v0.at[i].add(h[i]))) - np.asarray(fp(v0.at[i].add(-h[i])))) / (2 * h[i])
            for i in range(5)
        ],
        -1,
    )
    np.testing.assert_allclose(jac, fd, rtol=2e-5, atol=1e-8)
    assert abs(jac[0, 4]) > 1e-3  # the sizing mass moves the closed mass (heavier parts)


@pytest.fixture(scope="module")
def closure_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("closure_opt")
    cfg_path = root / "closure.toml"
    cfg_path.write_text(config_to_toml(_cfg()))
    out = root / "out"
    rc = main(["optimize", str(cfg_path), "--out", str(out), "--no-progress"])
    assert rc == 0
    return cfg_path, out, json.loads((out / "optimize.json").read_text())


def _written_cfg(out):
    return out.parent / "closure.toml"


@pytest.mark.slow
def test_closure_codesign_result_reruns_in_sweep_and_reports_the_parts(closure_run):
    """The optimised closed vehicle: feasible, lighter than the baseline propeller's, every
    reported figure consistent with its definition, and `stagedrone sweep` of optimized.toml
    (the sizing mass becoming vehicle.takeoff_mass_kg) closes at the same take-off mass."""
    _, out, doc = closure_run
    assert doc["objective"] == "takeoff_mass_kg" and doc["sizing"] == "closure"
    assert doc["parts"] == "scaled"
    best = doc["optimized"]
    assert best["feasible"]
    base = doc["baseline"]
    if base["feasible"]:
        assert best["takeoff_mass_kg"] <= base["takeoff_mass_kg"] * (1 + 1e-9)
    # the take-off mass is the dry mass and the packs
    assert best["takeoff_mass_kg"] == pytest.approx(
        best["dry_mass_kg"] + best["total_battery_mass_kg"], rel=1e-6
    )
    # the dry mass is payload 0.5 + other 0.3 + the parts
    assert best["dry_mass_kg"] == pytest.approx(0.8 + best["parts"]["parts_kg"], rel=1e-6)
    parts = best["parts"]
    assert parts["parts_kg"] == pytest.approx(
        parts["motors_kg"] + parts["escs_kg"] + parts["blades_kg"] + parts["frame_kg"], rel=1e-6
    )
    # the closed vehicle keeps the control margin its motors were sized for
    assert best["thrust_to_weight_full_throttle"] >= 2.0 * (1 - 1e-9)
    assert best["thrust_to_weight_full_throttle"] == pytest.approx(
        2.0 * best["design"]["takeoff_mass_kg"] / best["takeoff_mass_kg"], rel=1e-6
    )
    budget = best["constraints"]["battery_budget"]
    assert budget["limit"] == pytest.approx(
        best["design"]["takeoff_mass_kg"] - best["dry_mass_kg"], rel=1e-6
    )
    # re-run the written config in the sweep: same closed take-off mass, feasible
    cfg = load_config(out / "optimized.toml")
    assert cfg.vehicle.takeoff_mass_kg == pytest.approx(best["design"]["takeoff_mass_kg"], 1e-6)
    res = run_case(cfg)
    assert res["feasible"] == [True]
    assert res["stage_counts"] == [best["stages"]]
    assert res["takeoff_mass_kg"][0] == pytest.approx(best["takeoff_mass_kg"], rel=2e-6)
    # before the JSON's rounding: the sweep's closed mass is the optimiser's to 1e-12
    problem = problem_from_config(load_config(_written_cfg(out)))
    with np.load(out / optimize_app.CHECKPOINT_NAME) as z:
        data = {k: z[k] for k in z.files}
    result = optimize_app._result_from(data, "codesign", False)
    dv, zz = optimize_app.per_stage_best(problem, result)
    k = best["stages"] - 1
    counts = jnp.arange(1, problem.max_stages + 1)
    ev = cd.evaluate_lanes(problem, jnp.asarray(dv), jnp.asarray(zz), counts)
    models, _ = build_models_and_parts(cfg)
    dur_h = np.asarray(cfg.mission.durations_min, float) / 60.0
    swept = to_numpy(evaluate_allocation(models, dur_h, sizing="closure"))
    assert int(swept["status"]) == 0
    np.testing.assert_allclose(
        float(swept["takeoff_mass_kg"]), float(ev.takeoff_mass_kg[k]), rtol=1e-12
    )


@pytest.mark.slow
def test_closure_codesign_is_reproducible_after_resume(closure_run, tmp_path):
    """A second run into the same folder with --resume does nothing; the checkpoint's design
    arrays carry the five variables (a damaged shape is reported, not used)."""
    cfg_path, out, doc = closure_run
    import numpy as _np

    data = dict(_np.load(out / "optimize_checkpoint.npz"))
    assert data["codesign_best_design"].shape[1] == 5
    assert math.isfinite(float(data["codesign_best_obj"].min()))
    rc = main(["optimize", str(cfg_path), "--out", str(out), "--resume", "--no-progress"])
    assert rc == 0
    assert json.loads((out / "optimize.json").read_text()) == doc


def test_optimized_config_at_the_sizing_mass_lower_bound_is_a_valid_config(tmp_path):
    """A sizing mass that ends at optimize.min_takeoff_mass_kg becomes vehicle.takeoff_mass_kg
    of optimized.toml; the bound, no longer below the maximum, is dropped so that the written
    config loads (min_takeoff_mass_kg must be < vehicle.takeoff_mass_kg)."""
    cfg = _cfg(min_takeoff_mass_kg=3.0)
    out = optimize_app.optimized_config(cfg, [0.25, 0.06, 20.0, 9.0, 3.0], [30.0, 30.0])
    assert out.vehicle.takeoff_mass_kg == 3.0 and out.optimize.min_takeoff_mass_kg is None
    path = tmp_path / "opt.toml"
    path.write_text(config_to_toml(out))
    again = load_config(path)
    assert again.vehicle.takeoff_mass_kg == 3.0 and again.mission.durations_min == (30.0, 30.0)
    inside = optimize_app.optimized_config(cfg, [0.25, 0.06, 20.0, 9.0, 4.0], [30.0, 30.0])
    assert inside.optimize.min_takeoff_mass_kg == 3.0


def test_closure_toml_parses_with_its_optimize_section():
    import tomllib

    cfg = parse_config(tomllib.loads((CONFIG_DIR / "closure_7kg.toml").read_text()))
    assert cfg.mission.sizing == "closure" and cfg.vehicle.parts == "scaled"
    assert cfg.optimize.min_takeoff_mass_kg is None


def test_laws_out_of_range_names_each_flag_that_is_false():
    """One list of law names serves optimize.json, its warning and the report's Parts table."""
    import types

    from stagedrone_jax.system.parts import SizedParts

    flags = dict(motor_in_range=True, esc_in_range=False, blades_in_range=True)
    s = types.SimpleNamespace(**flags, frame_in_range=np.bool_(False))
    assert SizedParts.laws_out_of_range(s) == ["ESC", "frame"]
    doc = {"optimized": {"parts": {"laws_out_of_range": ["ESC", "frame"]}}}
    (line,) = optimize_app.parts_warnings(doc)
    assert "scaling laws for ESC, frame" in line
    assert optimize_app.parts_warnings({"optimized": {"parts": {"laws_out_of_range": []}}}) == []


# 44 s: three programs of the closure problem compiled (slow step: issue 16)
@pytest.mark.slow
def test_lanes_and_parts_in_one_program_match_the_two_they_replace():
    """`stagedrone optimize` reports each lane's evaluation and sized parts from one program
    (evaluate_lanes_and_parts): the same values as evaluate_lanes and as sizing the parts on
    their own (sized_vehicle), and None for a problem with given parts."""
    problem = problem_from_config(_cfg())
    dv = jnp.asarray([problem.baseline_vector(), 0.5 * (problem.lower + problem.upper)])
    zz = jnp.zeros((2, N_MAX))
    counts = jnp.asarray([1, 3])
    evs, sized = cd.evaluate_lanes_and_parts(problem, dv, zz, counts)
    ref = cd.evaluate_lanes(problem, dv, zz, counts)
    for a, b in zip(jax.tree_util.tree_leaves(evs), jax.tree_util.tree_leaves(ref), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=0)
    alone = jax.jit(jax.vmap(lambda v: cd.sized_vehicle(problem, v)[2]))(dv)
    for field in ("parts_kg", "motors_kg", "frame_kg", "esc_power_W", "rpm_max"):
        np.testing.assert_allclose(
            np.asarray(getattr(sized, field)), np.asarray(getattr(alone, field)), rtol=1e-13
        )
    assert np.all(np.asarray(sized.parts_kg) > 0)
    given = dataclasses.replace(problem, parts=None)
    assert cd.evaluate_lanes_and_parts(given, dv[:, :4], zz, counts)[1] is None
