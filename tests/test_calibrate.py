"""Calibration (stagedrone_jax.analyses.calibration): the fit recovers known inputs from data made
by our
own model, its Jacobian matches central finite differences, and the real-table fit reports
residuals. Small sizes: 8 thrust points, 12 stations; each jitted function compiles once."""

import pathlib

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.analyses import calibration as C
from stagedrone_jax.components.motor import EfficiencyTable, electrical_power_W
from stagedrone_jax.components.rotor import parametric_rotor
from stagedrone_jax.io.config import load_config
from stagedrone_jax.io.motor_tables import mn7005_power_table
from stagedrone_jax.io.problem_builders import calibration_model_from_config
from stagedrone_jax.system.design import BladeShape, rotor_of

REPO = pathlib.Path(__file__).resolve().parents[1]

NAMES = ("pitch_075_deg", "efficiency")
TRUE = (12.0, 0.83)
CFG = load_config(REPO / "configs" / "paper_7kg.toml")
TABLE = mn7005_power_table()
# upper part of the measured thrust range (20-46 N per motor), where the model is smooth in pitch
THRUST_N = jnp.linspace(20.0, 46.0, 8)


def _small_model():
    m = calibration_model_from_config(CFG)
    sh = m.shape
    shape = BladeShape(sh.n_blades, sh.root_cutout, sh.taper_ratio, n_stations=12)
    return eqx.tree_at(lambda mm: mm.shape, m, shape)


MODEL = _small_model()


@pytest.fixture(scope="module")
def synthetic_fit():
    """Pitch + efficiency from data made with known values. The start is close to the truth in
    pitch on purpose: the BEMT power is only piecewise smooth in pitch (jumps of ~3 % on a
    ~0.2 deg scale, see the calibrate module notes), so a far start ends in a spurious local
    minimum; the circuit test below recovers motor inputs from a far start."""
    power = C.synthetic_power(MODEL, NAMES, TRUE, THRUST_N)
    start = {"pitch_075_deg": 11.98, "efficiency": 0.95}
    return power, C.fit(MODEL, THRUST_N, power, NAMES, start=start, rtol=1e-12, atol=1e-12)


# 48 s: the synthetic fit this and the next two share (slow step: issue 16)
@pytest.mark.slow
def test_fit_recovers_known_values_from_synthetic_data(synthetic_fit):
    _, f = synthetic_fit
    assert f.converged and f.ok
    assert f.values["pitch_075_deg"] == pytest.approx(TRUE[0], abs=1e-4)
    assert f.values["efficiency"] == pytest.approx(TRUE[1], abs=1e-5)
    assert f.rms_pct < 1e-3
    assert f.start == {"pitch_075_deg": 11.98, "efficiency": 0.95}


@pytest.mark.slow  # ~35 s of compile; the synthetic pitch recovery stays in the default run
def test_circuit_fit_recovers_motor_inputs_from_far_start():
    m = calibration_model_from_config(CFG, motor="circuit")
    m = eqx.tree_at(lambda mm: mm.shape, m, MODEL.shape)
    names, true = ("resistance_ohm", "no_load_current_A"), (0.12, 0.8)
    power = C.synthetic_power(m, names, true, THRUST_N)
    f = C.fit(m, THRUST_N, power, names, start={"resistance_ohm": 0.4, "no_load_current_A": 0.0})
    assert f.converged
    assert f.values["resistance_ohm"] == pytest.approx(true[0], rel=1e-6)
    assert f.values["no_load_current_A"] == pytest.approx(true[1], rel=1e-6)


# shares the synthetic fit (slow step: issue 16)
@pytest.mark.slow
def test_constant_motor_matches_efficiency_table(synthetic_fit):
    """predict's constant-efficiency motor is the package's EfficiencyTable.constant."""
    power, f = synthetic_fit
    shaft = power * TRUE[1]  # synthetic power = shaft / eta
    p_table, _ = electrical_power_W(EfficiencyTable.constant(TRUE[1]), shaft, THRUST_N, f.rpm, 22.2)
    np.testing.assert_allclose(np.asarray(p_table), power, rtol=1e-12)


# shares the synthetic fit (slow step: issue 16)
@pytest.mark.slow
def test_jacobian_matches_central_differences(synthetic_fit):
    power, f = synthetic_fit
    p = np.array([f.values[n] for n in NAMES])
    for k, h in enumerate((1e-5, 1e-6)):
        up, dn = p.copy(), p.copy()
        up[k] += h
        dn[k] -= h
        r_up = np.log(C.synthetic_power(MODEL, NAMES, up, THRUST_N) / power)
        r_dn = np.log(C.synthetic_power(MODEL, NAMES, dn, THRUST_N) / power)
        fd = (r_up - r_dn) / (2 * h)
        np.testing.assert_allclose(f.jacobian[:, k], fd, rtol=1e-5, atol=1e-9)


def test_uncertainty_shrinks_with_noise_and_covers_truth():
    power = C.synthetic_power(MODEL, NAMES, TRUE, THRUST_N, noise_pct=1.0, seed=3)
    f = C.fit(MODEL, THRUST_N, power, NAMES, start={"pitch_075_deg": 11.0, "efficiency": 0.85})
    assert f.converged
    for n, t in zip(NAMES, TRUE, strict=True):
        assert f.std[n] > 0
        assert abs(f.values[n] - t) < 4 * f.std[n]
    # relative noise of 1 %: the residual scale recovers it roughly
    assert 0.3e-2 < f.s_log < 2.5e-2
    assert abs(f.correlation[0, 1]) <= 1.0


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown calibration parameter"):
        C.fit(MODEL, THRUST_N, THRUST_N, ("pitch",))
    with pytest.raises(ValueError, match="needs motor 'circuit'"):
        C.fit(MODEL, THRUST_N, THRUST_N, ("resistance_ohm",))
    with pytest.raises(ValueError, match="need more than"):
        C.fit(MODEL, THRUST_N[:2], THRUST_N[:2], NAMES)


def test_nominal_pitch_of_24x72():
    assert C.nominal_pitch_deg() == pytest.approx(np.degrees(np.arctan(7.2 / (2 * np.pi * 9))))
    assert C.PROP_24IN_RADIUS_M == pytest.approx(0.3048)


def test_model_uses_config_rotor_at_24in():
    d = MODEL.design
    assert float(d.radius_m) == pytest.approx(0.3048)
    assert float(d.solidity) == CFG.rotor.solidity and float(d.twist_deg) == CFG.rotor.twist_deg
    ref = parametric_rotor(0.3048, 0.07, 25.0, float(d.pitch_075_deg), n_stations=12)
    np.testing.assert_allclose(
        np.asarray(rotor_of(MODEL.design, MODEL.shape).theta_rad), np.asarray(ref.theta_rad)
    )


@pytest.mark.slow
def test_real_table_fit_reports_residuals():
    m = calibration_model_from_config(CFG)
    f = C.fit(m, TABLE.thrust_N, TABLE.power_W, NAMES)
    assert f.converged and f.n_points == 20
    assert 0.5 < f.values["efficiency"] <= 1.0
    np.testing.assert_allclose(f.residual_W, f.predicted_W - np.asarray(TABLE.power_W))
    assert f.rms_pct == pytest.approx(np.sqrt(np.mean(f.residual_pct**2)))
    assert f.rms_pct < 10.0
    d = f.to_dict()
    assert len(d["points"]) == 20 and d["parameters"]["efficiency"]["std"] > 0
