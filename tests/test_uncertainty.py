"""Monte Carlo uncertainty and gradient sensitivities (stagedrone_jax.analyses.uncertainty).

Case: the paper's 7 kg quad (Kim & Son 2025) with 12 blade stations, the single-Re CCBlade NACA
0012 table and I = 1..8 (small: compile time dominates). Every Monte Carlo call uses 16 samples so
the compiled function is reused. Checks: seeded, reproducible sampling with the requested
correlation; zero spreads give back the nominal sweep exactly; spreads give ordered quantiles;
elasticities against central finite differences and against an exact identity (motor efficiency
enters only through E / eta); the sweep JSON/CSV/plot outputs with samples.
"""

import csv
import io
import json
import math
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.analyses.case import evaluate_sweep, to_numpy
from stagedrone_jax.analyses.uncertainty import (
    draw_samples,
    elasticity_function,
    monte_carlo,
    rank_by_magnitude,
    scale_motor_efficiency,
)
from stagedrone_jax.app.case import run_case, sweep_csv, write_sweep_outputs
from stagedrone_jax.components.motor import EfficiencyTable, PowerTable
from stagedrone_jax.io.builders import build_models, design_from_config
from stagedrone_jax.io.config import parse_config
from stagedrone_jax.io.serialize import dumps_json

N_MAX = 8
N_MC = 16
CASE = """
[case]
name = "small_7kg"
[vehicle]
takeoff_mass_kg = 7.0
battery_fraction = 0.75
[rotor]
radius_m = 0.30
solidity = 0.07
twist_deg = 25.0
pitch_075_deg = 12.0
n_stations = 12
airfoil = "naca0012_ccblade"
[motor]
efficiency = 0.85
[battery]
cells = 6
[mission]
target_endurance_min = 100.0
max_stages = 8
plot_stages = [1, 2]
"""
ZERO = {
    "motor_efficiency_rel_std": 0.0,
    "battery_residual_std_kg": 0.0,
    "battery_residual_correlation": 0.0,
    "cd_rel_std": 0.0,
}


@pytest.fixture(scope="module")
def cfg():
    return parse_config(tomllib.loads(CASE), source="small.toml")


@pytest.fixture(scope="module")
def models(cfg):
    return build_models(cfg)


@pytest.fixture(scope="module")
def nominal(models):
    r = evaluate_sweep(models, 100.0 / 60.0, np.asarray([1]), mode="target", max_stages=N_MAX)
    return to_numpy(r)


def test_samples_are_seeded_and_correlated():
    sp = {"motor_efficiency_rel_std": 0.03, "cd_rel_std": 0.1, "battery_residual_correlation": 1}
    a = draw_samples(jax.random.PRNGKey(3), 4000, 5, sp, 0.056)
    b = draw_samples(jax.random.PRNGKey(3), 4000, 5, sp, 0.056)
    c = draw_samples(jax.random.PRNGKey(4), 4000, 5, sp, 0.056)
    assert np.array_equal(np.asarray(a["pack_offset_kg"]), np.asarray(b["pack_offset_kg"]))
    assert not np.array_equal(np.asarray(a["motor_factor"]), np.asarray(c["motor_factor"]))
    off = np.asarray(a["pack_offset_kg"])
    assert np.allclose(off, off[:, :1])  # correlation 1: one common offset per sample
    # sample statistics within ~5 standard errors (n = 4000)
    assert abs(np.std(off[:, 0]) - 0.056) < 5 * 0.056 / math.sqrt(2 * 4000)
    assert abs(np.std(np.asarray(a["motor_factor"])) - 0.03) < 5 * 0.03 / math.sqrt(2 * 4000)
    ind = draw_samples(jax.random.PRNGKey(3), 4000, 5, {"battery_residual_correlation": 0}, 0.05)
    corr = np.corrcoef(np.asarray(ind["pack_offset_kg"])[:, 0], ind["pack_offset_kg"][:, 1])
    assert abs(corr[0, 1]) < 5 / math.sqrt(4000)


def test_motor_efficiency_scaling():
    m = EfficiencyTable.constant(0.9)
    assert float(scale_motor_efficiency(m, 1.2).efficiency[0]) == 1.0  # clipped
    assert math.isclose(float(scale_motor_efficiency(m, 1.2, clip=False).efficiency[0]), 1.08)
    t = PowerTable(thrust_N=jnp.asarray([1.0, 2.0]), power_W=jnp.asarray([10.0, 30.0]))
    np.testing.assert_allclose(np.asarray(scale_motor_efficiency(t, 2.0).power_W), [5.0, 15.0])


def test_zero_spread_monte_carlo_is_the_nominal_sweep(models, nominal):
    mc = monte_carlo(
        models, mode="target", target_h=100.0 / 60.0, max_stages=N_MAX, n_samples=N_MC,
        spreads=ZERO,
    )  # fmt: skip
    np.testing.assert_allclose(mc["p50"], nominal["total_battery_mass_kg"], rtol=1e-12)
    np.testing.assert_allclose(mc["p05"], mc["p95"], rtol=1e-12)
    feasible = (nominal["status"] == 0).astype(float)
    np.testing.assert_array_equal(mc["p_meets_target"], feasible)
    assert mc["best_stage_histogram"] == {str(int(nominal["best_index"]) + 1): N_MC}


def test_monte_carlo_bands(models, nominal):
    kw = dict(mode="target", target_h=100.0 / 60.0, max_stages=N_MAX, n_samples=N_MC)
    mc = monte_carlo(models, seed=1, **kw)
    again = monte_carlo(models, seed=1, **kw)
    other = monte_carlo(models, seed=2, **kw)
    assert mc["p50"] == again["p50"]
    assert mc["p50"] != other["p50"]
    p05, p50, p95 = (np.asarray(mc[k]) for k in ("p05", "p50", "p95"))
    assert np.all(p05 < p50) and np.all(p50 < p95)
    # the nominal lies inside the band at every stage count
    nom = nominal["total_battery_mass_kg"]
    assert np.all((p05 < nom) & (nom < p95))
    assert all(0.0 <= p <= 1.0 for p in mc["p_meets_target"])
    assert sum(mc["best_stage_histogram"].values()) == N_MC
    json.dumps(mc, allow_nan=False)


@pytest.fixture(scope="module")
def elasticity(cfg, models):
    design, shape = design_from_config(cfg)
    f, names = elasticity_function(
        models, design, shape, mode="target", target_h=100.0 / 60.0, n_stages=5
    )
    scales = {k: jnp.asarray(1.0) for k in names}
    return jax.jit(f), jax.jit(jax.grad(f))(scales), scales


@pytest.mark.parametrize(
    "name", ["takeoff_mass_kg", "radius_m", "pitch_075_deg", "pack_b", "airfoil_cd"]
)
def test_elasticities_match_central_differences(elasticity, name):
    f, grads, scales = elasticity
    h = 1e-5
    up = {**scales, name: jnp.asarray(1.0 + h)}
    dn = {**scales, name: jnp.asarray(1.0 - h)}
    fd = (float(f(up)) - float(f(dn))) / (2 * h)
    assert abs(fd) > 1e-3
    assert math.isclose(float(grads[name]), fd, rel_tol=1e-5, abs_tol=1e-8), (name, fd)


def test_elasticity_identities(elasticity):
    """Capacity ~ P t / eta: scaling eta is scaling t by 1/eta, exactly; the budget does not
    enter the target-mode total."""
    _, g, _ = elasticity
    assert math.isclose(float(g["motor_efficiency"]), -float(g["target_endurance"]), rel_tol=1e-9)
    assert math.isclose(float(g["esc_efficiency"]), float(g["motor_efficiency"]), rel_tol=1e-9)
    # the budget moves only the power curve's thrust span (t_lo at half the dry weight), which
    # changes the fitted curve by rounding: zero to machine precision
    assert abs(float(g["battery_budget_kg"])) < 1e-10
    assert float(g["takeoff_mass_kg"]) > 0 > float(g["motor_efficiency"])


def test_run_case_with_samples_writes_standard_outputs(cfg, tmp_path):
    doc = run_case(cfg, samples=N_MC, seed=5)
    text = dumps_json(doc)  # allow_nan=False: raises on NaN/Infinity
    mc = json.loads(text)["uncertainty"]
    assert mc["samples"] == N_MC and mc["seed"] == 5
    assert mc["stage_counts"] == list(range(1, N_MAX + 1))
    rows = list(csv.DictReader(io.StringIO(sweep_csv(doc))))
    assert "mc_total_battery_mass_kg_p50" in rows[0] and "mc_p_meets_target" in rows[0]
    assert float(rows[3]["mc_total_battery_mass_kg_p50"]) == mc["p50"][3]
    paths = write_sweep_outputs(doc, tmp_path)
    assert (tmp_path / "uncertainty_bands.png") in paths
    assert (tmp_path / "uncertainty_bands.png").stat().st_size > 1000
    assert "uncertainty" not in run_case(cfg)  # samples default 0: no Monte Carlo block


@pytest.mark.slow
def test_max_endurance_monte_carlo_and_cli(tmp_path):
    from stagedrone_jax.cli import main

    text = CASE.replace("target_endurance_min = 100.0\n", 'mode = "max_endurance"\n')
    path = tmp_path / "c.toml"
    path.write_text(text + "[uncertainty]\ntarget_endurance_min = 60.0\n")
    out = str(tmp_path / "o")
    assert main(["sweep", str(path), "--out", out, "--samples", "16", "--seed", "2"]) == 0
    doc = json.loads((tmp_path / "o" / "sweep.json").read_text())
    mc = doc["uncertainty"]
    assert mc["quantity"] == "endurance_min"
    assert all(p is not None for p in mc["p50"])
    assert mc["p_meets_target"] is not None
    assert main(["sweep", str(path), "--out", str(tmp_path / "p"), "--samples", "-1"]) == 2


def test_sensitivity_ranking_keeps_rounding_ties_in_input_order():
    """Elasticities equal to rounding keep their input order (they were reordered by 1e-16
    changes of the model); clearly larger magnitudes still come first, sign ignored."""
    rows = [
        ("motor_efficiency", "", -0.39812345678901),
        ("target_endurance", "", 0.39812345678903),  # equal to 9 digits, later in input
        ("battery_budget_kg", "", -1.2),
        ("esc_efficiency", "", -0.39812345678900),
        ("takeoff_mass_kg", "", 0.05),
    ]
    names = [r[0] for r in rank_by_magnitude(rows)]
    assert names == [
        "battery_budget_kg",
        "motor_efficiency",
        "target_endurance",
        "esc_efficiency",
        "takeoff_mass_kg",
    ]
    # a plain sort by |e| would put target_endurance (the largest of the three) first
    plain = [r[0] for r in sorted(rows, key=lambda r: -abs(r[2]))]
    assert plain[1] == "target_endurance"
