"""Issue 14 item 4: the rows of sweep.json's ``constraints`` block that the first pass left out:
the thrust-to-weight margin at full throttle, the current per ESC against its rating and the
rotor spacing on the frame. Each value is recomputed here from its definition: the full-throttle
point by a plain bisection of the closed-form DC motor (I = (V - omega / Kv_SI) / R, Q = (I - I0)
/ Kv_SI) against the rotor's BEMT torque, the ESC rating from the motor circuit at the sizing
point, the spacing from the arm geometry."""

import math

import equinox as eqx
import jax
import pytest
from conftest import SMALL_CASE_TOML
from test_scaled_parts import SCALED

from stagedrone_jax.aero.bemt import hover
from stagedrone_jax.app.case import _full_throttle, run_case, summary_table
from stagedrone_jax.components.motor import CircuitMotor
from stagedrone_jax.io.builders import build_models_and_parts
from stagedrone_jax.io.config import load_config

G0 = 9.80665
CLEARANCE = 0.1  # the no-overlap rule's clearance, docs/scaling.md / components/scaling.py
_hover_torque = jax.jit(lambda rot, pol, atm, opt, rpm: hover(rot, pol, rpm, atm, opt).torque_Nm)
_hover_thrust = jax.jit(lambda rot, pol, atm, opt, rpm: hover(rot, pol, rpm, atm, opt).thrust_N)


def _cfg(tmp_path, text):
    path = tmp_path / "case.toml"
    path.write_text(text)
    return load_config(path)


def _rows(doc):
    return {c["name"]: c for c in doc["constraints"]}


def test_given_parts_and_a_constant_efficiency_motor(tmp_path):
    """No circuit and no rating: T/W, ESC and spacing carry no value and say why; the arm the
    no-overlap rule needs, R (1 + 0.1) / sin(pi / 4), is in the spacing row's source."""
    doc = run_case(_cfg(tmp_path, SMALL_CASE_TOML.replace("150.0", "120.0")))
    by = _rows(doc)
    tw = by["thrust_to_weight_full_throttle"]
    assert tw["value"] is None and tw["ok"] is None and not tw["active"]
    assert "cannot be computed" in tw["source"] and "max_thrust_N" in tw["source"]
    esc = by["esc_current_A"]
    assert esc["value"] is None and "given" in esc["source"]
    assert "esc_current_full_throttle_A" not in by
    spacing = by["rotor_spacing_m"]
    assert spacing["value"] is None and spacing["kind"] == "min"
    assert spacing["limit"] == pytest.approx(2 * 0.30 * (1 + CLEARANCE), rel=1e-9)
    assert tw["limit"] == 2.0  # the limits show even where no value is known
    arm = 0.30 * (1 + CLEARANCE) / math.sin(math.pi / 4)
    assert f"{arm:.4g} m" in spacing["source"]
    assert "limits of the best design" in summary_table(doc)


def test_a_rated_maximum_thrust_stands_for_full_throttle(tmp_path):
    """A motor model without a circuit but with motor.max_thrust_N: T/W = n T_max / (m g)."""
    text = SMALL_CASE_TOML.replace("150.0", "120.0").replace(
        "efficiency = 0.877", "efficiency = 0.877\nmax_thrust_N = 30.0"
    )
    doc = run_case(_cfg(tmp_path, text))
    tw = _rows(doc)["thrust_to_weight_full_throttle"]
    value = 4 * 30.0 / (7.0 * G0)  # fixed take-off: 7 kg
    assert tw["value"] == pytest.approx(value, rel=1e-5)
    assert tw["limit"] == 2.0 and tw["ok"] == (value >= 2.0)
    assert "max_thrust_N" in tw["source"]


def test_a_circuit_without_a_finite_full_throttle_says_why(tmp_path):
    models, _ = build_models_and_parts(_cfg(tmp_path, SMALL_CASE_TOML))
    for r_ohm, i0_A in ((0.0, 1.0), (0.5, 100.0)):  # R = 0; I0 R >= V (22.2 V)
        circuit = CircuitMotor(kv_rpm_per_V=200.0, resistance_ohm=r_ohm, no_load_current_A=i0_A)
        why = _full_throttle(eqx.tree_at(lambda m: m.motor, models, circuit))
        assert isinstance(why, str) and "no finite full-throttle point" in why


def _bisect_full_throttle(models):
    """rpm where the closed-form DC motor at V_pack delivers the rotor's BEMT torque."""
    m = models.motor
    kv_si = float(m.kv_rpm_per_V) * math.pi / 30.0
    R, i0 = float(m.resistance_ohm), float(m.no_load_current_A)
    V = float(models.pack.nominal_voltage_V)
    args = (models.rotor, models.polar, models.atmosphere, models.options)

    def excess(rpm):
        current = (V - rpm * math.pi / 30.0 / kv_si) / R
        return (current - i0) / kv_si - float(_hover_torque(*args, rpm))

    lo, hi = 100.0, V * float(m.kv_rpm_per_V)  # below: the motor's torque wins; above: no-load
    assert excess(lo) > 0 > excess(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) > 0 else (lo, mid)
    rpm = 0.5 * (lo + hi)
    return rpm, float(_hover_thrust(*args, rpm)), (V - rpm * math.pi / 30.0 / kv_si) / R


@pytest.mark.slow
def test_scaled_parts_full_throttle_esc_and_spacing(tmp_path):
    cfg = _cfg(tmp_path, SCALED.replace("150.0", "60.0"))
    models, sized = build_models_and_parts(cfg)
    doc = run_case(cfg)
    assert doc["best"]["stages"] is not None
    by = _rows(doc)
    w_kg = doc["best"]["takeoff_mass_kg"]  # the closed vehicle's own take-off mass
    rpm, thrust, current = _bisect_full_throttle(models)
    # the winding lets the whole pack voltage drive the sizing torque: at full throttle the
    # sized motor makes exactly the thrust it was sized for (T/W 2 at the 7 kg maximum)
    assert thrust == pytest.approx(float(sized.thrust_max_N), rel=1e-6)
    assert rpm == pytest.approx(float(sized.rpm_max), rel=1e-6)
    tw = by["thrust_to_weight_full_throttle"]
    assert tw["value"] == pytest.approx(4 * thrust / (w_kg * G0), rel=1e-5)
    assert tw["limit"] == 2.0 and tw["ok"] == (tw["value"] >= 2.0)
    assert f"{rpm:.5g} rpm" in tw["source"]
    # the ESC is rated at the motor's electrical power V_m I at the sizing point (the rotor's
    # torque and speed at 2 x the 7 kg weight), I = Q Kv_SI + I0, V_m = I R + omega / Kv_SI
    m = models.motor
    kv_si = float(m.kv_rpm_per_V) * math.pi / 30.0
    V = float(models.pack.nominal_voltage_V)
    i_s = float(sized.torque_max_Nm) * kv_si + float(m.no_load_current_A)
    p_rated = (i_s * float(m.resistance_ohm) + float(sized.rpm_max) * math.pi / 30.0 / kv_si) * i_s
    esc = by["esc_current_A"]
    assert esc["limit"] == pytest.approx(p_rated / V, rel=1e-5)
    p_hover = doc["hover_at_takeoff"]["motor_power_per_rotor_W"]
    assert esc["value"] == pytest.approx(p_hover / V, rel=1e-5)
    assert esc["ok"] == (esc["value"] <= esc["limit"])
    full = by["esc_current_full_throttle_A"]
    assert full["value"] == pytest.approx(current, rel=1e-5)
    assert full["limit"] == esc["limit"]
    assert full["active"]  # full throttle is the ESC's sizing point
    # the scaled arms are as long as the no-overlap rule asks: the spacing binds
    arm = 0.30 * (1 + CLEARANCE) / math.sin(math.pi / 4)
    spacing = by["rotor_spacing_m"]
    assert spacing["value"] == pytest.approx(2 * arm * math.sin(math.pi / 4), rel=1e-9)
    assert spacing["limit"] == pytest.approx(2 * 0.30 * (1 + CLEARANCE), rel=1e-9)
    assert spacing["ok"] and spacing["active"]
    assert "rotor_spacing_m" in summary_table(doc)
