"""Closure sizing (stagedrone_jax.system.closure): the take-off mass that carries exactly its packs.

The reference is the forward recursion the paper defines (Kim & Son 2025, eqs 1-4;
``staging.run_stages``): a closed take-off mass W_1 is the one whose forward run drops its last
pack at exactly the dry mass. Here W_1 is found for that definition by plain bisection on the
forward run (a different algorithm from the closure's per-stage backward Newton solves), and the
two must agree. Same small case as tests/test_staging.py (the paper's 7 kg quad, 12 stations).
"""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.aero.powercurve import power_curve
from stagedrone_jax.analyses.case import evaluate_sweep
from stagedrone_jax.components.motor import EfficiencyTable
from stagedrone_jax.components.pack import paper_pack_model
from stagedrone_jax.components.rotor import parametric_rotor
from stagedrone_jax.io.polar_files import load_polar
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.closure import closure_stages, sweep_closure
from stagedrone_jax.system.models import Models
from stagedrone_jax.system.staging import StageStatus, run_stages, uniform_durations
from stagedrone_jax.system.vehicle import Propulsion, Vehicle

M_STAGES = 12
MTOW, BUDGET, N_ROT = 7.0, 5.25, 4.0
DRY = MTOW - BUDGET
T_LO = 0.5 * DRY * G0 / N_ROT
T_HI = 1.05 * MTOW * G0 / N_ROT
E_H = 2.5  # the paper's 150 min


def _rotor(radius=0.30):
    return parametric_rotor(radius, 0.07, 25.0, 12.0, n_stations=12)


def _vehicle(mtow=MTOW, budget=BUDGET):
    return Vehicle(jnp.asarray(mtow), jnp.asarray(budget), jnp.asarray(N_ROT))


_curve = jax.jit(lambda rotor, polar: power_curve(rotor, polar, T_LO, T_HI))
_sweep = jax.jit(sweep_closure, static_argnums=3)
_masked = jax.jit(closure_stages)
_run = jax.jit(run_stages, static_argnames=("check",))


@pytest.fixture(scope="module")
def case():
    polar = load_polar("naca0012_ccblade")
    curve = _curve(_rotor(), polar)
    prop = Propulsion(curve, EfficiencyTable.constant(0.8), paper_pack_model(6))
    res = _sweep(E_H, _vehicle(), prop, M_STAGES)
    return types.SimpleNamespace(polar=polar, prop=prop, res=res)


def _final_weight(w1, n, prop):
    """Weight after the last pack is dropped, flying n uniform stages from take-off mass w1."""
    veh = _vehicle(w1, w1 - DRY)
    dur, active = uniform_durations(E_H, n, M_STAGES)
    detail, _, _ = _run(dur, active, veh, prop, check=False)
    return float(detail.weight_kg[n - 1] - detail.pack_mass_kg[n - 1])


def _bisect_takeoff(n, prop):
    lo, hi = DRY, MTOW
    assert _final_weight(lo, n, prop) < DRY < _final_weight(hi, n, prop)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _final_weight(mid, n, prop) < DRY else (lo, mid)
    return 0.5 * (lo + hi)


def test_feasible_counts_exist_and_best_is_lighter_than_the_maximum(case):
    st = np.asarray(case.res.status)
    assert (st == 0).any(), st
    w = np.asarray(case.res.takeoff_mass_kg)[st == 0]
    assert np.all((w > DRY) & (w <= MTOW))


@pytest.mark.parametrize("n", [3, 8])
def test_closed_takeoff_matches_bisection_on_the_forward_recursion(case, n):
    st = int(case.res.status[n - 1])
    assert st == 0, st
    w1 = float(case.res.takeoff_mass_kg[n - 1])
    assert w1 == pytest.approx(_bisect_takeoff(n, case.prop), rel=1e-9)
    # the forward run from the closed mass ends at the dry mass, and its packs are the total
    assert _final_weight(w1, n, case.prop) == pytest.approx(DRY, rel=1e-10)
    assert float(case.res.total_battery_mass_kg[n - 1]) == pytest.approx(w1 - DRY, rel=1e-10)


def test_paired_sweep_equals_masked_form(case):
    for n in (1, 2, 5, 11, 12):
        dur, _ = uniform_durations(E_H, n, M_STAGES)
        w1, total, status = _masked(dur, n, _vehicle(), case.prop)
        assert int(status) == int(case.res.status[n - 1])
        if int(status) & int(StageStatus.NOT_CLOSED) == 0:
            assert float(w1) == pytest.approx(float(case.res.takeoff_mass_kg[n - 1]), rel=1e-12)
            assert float(total) == pytest.approx(
                float(case.res.total_battery_mass_kg[n - 1]), rel=1e-12
            )


def test_one_pack_does_not_close_and_is_flagged_not_nan(case):
    # one 150-min pack on this quad: the pack grows faster than the weight it lifts
    st = int(case.res.status[0])
    assert st & int(StageStatus.NOT_CLOSED)
    assert np.all(np.isfinite(np.asarray(case.res.takeoff_mass_kg)))
    assert np.all(np.isfinite(np.asarray(case.res.total_battery_mass_kg)))


def test_a_maximum_below_the_closed_mass_is_budget_exceeded(case):
    n = 8
    w1 = float(case.res.takeoff_mass_kg[n - 1])
    # the same dry mass with a maximum just under the closed mass: closes, but too heavy
    mtow = w1 - 0.01
    res = _sweep(E_H, _vehicle(mtow, mtow - DRY), case.prop, M_STAGES)
    st = int(res.status[n - 1])
    assert st & int(StageStatus.BUDGET_EXCEEDED) and not st & int(StageStatus.NOT_CLOSED)
    assert float(res.takeoff_mass_kg[n - 1]) == pytest.approx(w1, rel=1e-9)


def test_closure_needs_less_battery_than_the_fixed_takeoff_mass(case):
    from stagedrone_jax.system.staging import sweep_target

    fixed = sweep_target(E_H, _vehicle(), case.prop, M_STAGES, check=False)
    ok = (np.asarray(case.res.status) == 0) & (np.asarray(fixed.status) == 0)
    assert ok.any()
    assert np.all(
        np.asarray(case.res.total_battery_mass_kg)[ok] < np.asarray(fixed.total_battery_mass_kg)[ok]
    )


def _w1(radius, e_h, dry, polar, n=5):
    curve = power_curve(_rotor(radius), polar, T_LO, T_HI)
    prop = Propulsion(curve, EfficiencyTable.constant(0.8), paper_pack_model(6))
    dur, _ = uniform_durations(e_h, n, M_STAGES)
    w1, _, _ = closure_stages(dur, n, _vehicle(MTOW, MTOW - dry), prop)
    return w1


def _w1_fixed_rotor(e_h, dry, prop, n=5):
    dur, _ = uniform_durations(e_h, n, M_STAGES)
    w1, _, _ = closure_stages(dur, n, _vehicle(MTOW, MTOW - dry), prop)
    return w1


_w1_vg = jax.jit(jax.value_and_grad(_w1, argnums=(0, 1, 2)))
_w1_fixed_vg = jax.jit(jax.value_and_grad(_w1_fixed_rotor, argnums=(0, 1)))


def _check_central_differences(f, args, steps):
    value, grads = f(*args)
    for i, h in enumerate(steps):
        up, dn = list(args), list(args)
        up[i] += h
        dn[i] -= h
        fd = (float(f(*up)[0]) - float(f(*dn)[0])) / (2 * h)
        assert float(grads[i]) == pytest.approx(fd, rel=1e-5), i
    return value, grads


def test_gradients_match_central_differences(case):
    """d W_1 / d (endurance, dry mass), implicit through every stage solve, vs central
    differences; signs from physics: a longer mission or a heavier dry vehicle is heavier."""
    w, (d_e, d_dry) = _check_central_differences(
        lambda e, d: _w1_fixed_vg(e, d, case.prop), (E_H, DRY), (1e-5, 1e-6)
    )
    assert float(w) > DRY and float(d_e) > 0 and float(d_dry) > 1.0


@pytest.mark.slow
def test_gradients_through_the_rotor_match_central_differences(case):
    w, grads = _check_central_differences(
        lambda r, e, d: _w1_vg(r, e, d, case.polar), (0.30, E_H, DRY), (1e-5, 1e-5, 1e-6)
    )
    assert float(grads[0]) < 0  # a bigger rotor (lower disk loading) closes lighter


def test_jit_vmap_plain_agree(case):
    dur, _ = uniform_durations(E_H, 6, M_STAGES)
    plain = closure_stages(dur, 6, _vehicle(), case.prop)
    jitted = _masked(dur, 6, _vehicle(), case.prop)
    vm = jax.jit(jax.vmap(closure_stages, in_axes=(None, 0, None, None)))(
        dur, jnp.asarray([6, 6]), _vehicle(), case.prop
    )
    for a, b, c in zip(plain, jitted, vm, strict=True):
        assert float(a) == pytest.approx(float(b), rel=1e-12)
        assert np.allclose(np.asarray(c), float(a), rtol=1e-12)


@pytest.mark.slow
def test_evaluate_sweep_closure_details_end_at_dry_mass(case):
    from stagedrone_jax.aero.bemt import BemtOptions
    from stagedrone_jax.components.atmosphere import Atmosphere

    models = Models(
        rotor=_rotor(),
        polar=case.polar,
        atmosphere=Atmosphere(),
        options=BemtOptions(),
        motor=EfficiencyTable.constant(0.8),
        pack=paper_pack_model(6),
        vehicle=_vehicle(),
    )
    r = evaluate_sweep(
        models, E_H, np.asarray([4]), mode="target", max_stages=M_STAGES, sizing="closure"
    )
    bi = int(r["best_index"])
    n = int(r["stage_counts"][bi])
    d = r["details"]
    assert float(d.weight_kg[0][0]) == pytest.approx(float(r["takeoff_mass_kg"][bi]), rel=1e-12)
    final = float(d.weight_kg[0][n - 1] - d.pack_mass_kg[0][n - 1])
    assert final == pytest.approx(DRY, rel=1e-9)
    assert int(r["detail_status"][0]) == 0
    with pytest.raises(ValueError, match="closure"):
        evaluate_sweep(
            models, E_H, np.asarray([1]), mode="max_endurance", max_stages=4, sizing="closure"
        )
    with pytest.raises(ValueError, match="sizing"):
        evaluate_sweep(models, E_H, np.asarray([1]), mode="target", max_stages=4, sizing="closed")


def test_dry_mass_split_larger_than_the_dry_mass_is_a_config_error(tmp_path):
    from conftest import SMALL_CASE_TOML

    from stagedrone_jax.io.config import ConfigError, load_config

    path = tmp_path / "case.toml"
    ok = SMALL_CASE_TOML.replace(
        "battery_fraction = 0.75", "battery_fraction = 0.75\nframe_kg = 1.0"
    )
    path.write_text(ok.replace("frame_kg = 1.0", "frame_kg = 1.0\npropulsion_kg = 0.5"))
    assert load_config(path).vehicle.frame_kg == 1.0  # 1.5 kg of a 1.75 kg dry mass
    path.write_text(ok.replace("frame_kg = 1.0", "frame_kg = 1.0\npropulsion_kg = 0.8"))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    text = str(info.value)
    assert "vehicle.frame_kg" in text and "1.8" in text and "dry mass = 1.75" in text


@pytest.mark.slow
def test_run_case_reports_takeoff_with_closure_and_ballast_with_fixed_takeoff(tmp_path):
    from conftest import SMALL_CASE_TOML

    from stagedrone_jax.app.case import run_case, summary_table
    from stagedrone_jax.io.config import load_config

    path = tmp_path / "case.toml"
    path.write_text(SMALL_CASE_TOML)
    fixed = run_case(load_config(path))
    path.write_text(SMALL_CASE_TOML.replace("[mission]", '[mission]\nsizing = "closure"'))
    closed = run_case(load_config(path))
    assert fixed["sizing"] == "fixed_takeoff" and closed["sizing"] == "closure"
    # fixed take-off: ballast = budget - packs where feasible, none where infeasible
    for total, ballast, ok in zip(
        fixed["total_battery_mass_kg"], fixed["ballast_kg"], fixed["feasible"], strict=True
    ):
        assert (ballast is None) == (not ok)
        if ok:
            assert ballast == pytest.approx(5.25 - total, abs=1e-5)  # 6 significant digits
    assert "ballast_kg" not in closed and "takeoff_mass_kg" not in fixed
    b = closed["best"]
    assert b["ballast_kg"] == 0.0 and b["takeoff_mass_kg"] < 7.0
    assert b["takeoff_mass_kg"] == pytest.approx(1.75 + b["total_battery_mass_kg"], rel=1e-5)
    assert b["total_battery_mass_kg"] < fixed["best"]["total_battery_mass_kg"]
    rows = closed["best_stages_detail"]
    assert rows[0]["weight_kg"] == pytest.approx(b["takeoff_mass_kg"], rel=1e-5)
    table = summary_table(closed)
    assert "sizing closure" in table and "takeoff_kg" in table
    assert "ballast_kg" in summary_table(fixed)


def test_closure_refused_clearly_where_not_supported_yet(tmp_path):
    """The Monte Carlo runs the fixed take-off model: with closure sizing it says so
    (ConfigError naming mission.sizing) before any work, instead of silently ignoring it.
    optimize takes closure: its problem minimises the closed take-off mass."""
    from conftest import SMALL_CASE_TOML

    from stagedrone_jax.app.case import run_case
    from stagedrone_jax.io.config import ConfigError, load_config
    from stagedrone_jax.io.problem_builders import problem_from_config

    path = tmp_path / "case.toml"
    path.write_text(SMALL_CASE_TOML.replace("[mission]", '[mission]\nsizing = "closure"'))
    cfg = load_config(path)
    with pytest.raises(ConfigError) as info:
        run_case(cfg, samples=8)
    assert info.value.key == "mission.sizing" and "closure" in str(info.value)
    problem = problem_from_config(cfg)
    assert problem.sizing == "closure" and problem.objective_name == "takeoff_mass_kg"
    # given parts: the dry mass is fixed, so the design has the propeller's four variables
    assert problem.design_names == ("radius_m", "solidity", "twist_deg", "pitch_075_deg")
