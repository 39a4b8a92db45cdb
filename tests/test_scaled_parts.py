"""vehicle.parts = 'scaled': the dry mass from parts sized for the take-off mass (issue 14)."""

import pytest
from conftest import REPO, SMALL_CASE_TOML

from stagedrone_jax.io.config import ConfigError, load_config

SCALED = (
    SMALL_CASE_TOML.replace(
        "battery_fraction = 0.75", 'parts = "scaled"\npayload_kg = 0.5\nother_kg = 0.3'
    )
    .replace("efficiency = 0.877", 'model = "scaled"')
    .replace("[mission]", '[mission]\nsizing = "closure"')
)


def _load(tmp_path, text):
    path = tmp_path / "case.toml"
    path.write_text(text)
    return load_config(path)


def test_scaled_parts_config_rules(tmp_path):
    cfg = _load(tmp_path, SCALED)
    assert cfg.vehicle.parts == "scaled" and cfg.vehicle.battery_fraction is None
    with pytest.raises(ValueError, match="sized parts"):
        cfg.vehicle.battery_budget  # noqa: B018 - the budget is the builders' to compute
    # a budget beside scaled parts is a contradiction
    with pytest.raises(ConfigError, match="vehicle.battery_fraction"):
        _load(
            tmp_path, SCALED.replace('parts = "scaled"', 'parts = "scaled"\nbattery_fraction = 0.7')
        )
    # the scaled motor is the one the scaled parts size
    given = SMALL_CASE_TOML.replace("efficiency = 0.877", 'model = "scaled"')
    with pytest.raises(ConfigError, match="motor.model = 'scaled' needs vehicle.parts"):
        _load(tmp_path, given)


# 8 s (slow step: issue 16)
@pytest.mark.slow
def test_parts_heavier_than_the_vehicle_are_a_config_error(tmp_path):
    from stagedrone_jax.io.builders import build_models

    cfg = _load(tmp_path, SCALED.replace("other_kg = 0.3", "other_kg = 6.0"))
    with pytest.raises(ConfigError) as info:
        build_models(cfg)
    assert info.value.key == "vehicle.takeoff_mass_kg" and "nothing for batteries" in str(
        info.value
    )


# 14 s (slow step: issue 16)
@pytest.mark.slow
def test_scaled_parts_make_the_dry_mass_and_the_motor(tmp_path):
    from stagedrone_jax.app.case import run_case
    from stagedrone_jax.components.motor import CircuitMotor
    from stagedrone_jax.io.builders import build_models_and_parts

    cfg = _load(tmp_path, SCALED)
    models, sized = build_models_and_parts(cfg)
    dry = 0.5 + 0.3 + float(sized.motors_kg + sized.escs_kg + sized.blades_kg + sized.frame_kg)
    assert float(models.vehicle.dry_mass_kg) == pytest.approx(dry, rel=1e-12)
    assert isinstance(models.motor, CircuitMotor)
    assert float(models.motor.kv_rpm_per_V) == pytest.approx(
        float(sized.motor.circuit.kv_rpm_per_V), rel=1e-12
    )
    doc = run_case(cfg)
    split = doc["inputs"]["dry_mass_split_kg"]
    assert set(split) == {"payload", "other", "motors", "escs", "blades", "frame"}
    assert sum(split.values()) == pytest.approx(doc["inputs"]["dry_mass_kg"], rel=1e-5)
    best = doc["best"]
    if best["stages"] is not None:  # a closed vehicle lighter than the maximum
        assert best["takeoff_mass_kg"] <= 7.0
        assert best["takeoff_mass_kg"] == pytest.approx(
            doc["inputs"]["dry_mass_kg"] + best["total_battery_mass_kg"], rel=1e-5
        )
    # 150 min does not close on this small quad's scaled parts; 60 min does (the same compiled
    # program: only the target changes)
    short = run_case(_load(tmp_path, SCALED.replace("150.0", "60.0")))
    _check_circuit_hover_columns(short, models)


def _check_circuit_hover_columns(doc, models):
    """Issue 18: with a circuit motor the take-off hover of each closed count carries the motor
    current I = Q Kv_SI + I0 and the throttle (I R + omega / Kv_SI) / V_pack, recomputed here;
    a count that does not close has no take-off mass and no hover figures."""
    import math

    m = models.motor
    kv_si = float(m.kv_rpm_per_V) * math.pi / 30.0
    volts = float(models.pack.nominal_voltage_V)
    cols = doc["takeoff_hover"]
    checked = 0
    for j, w in enumerate(doc["takeoff_mass_kg"]):
        if w is None:
            assert all(cols[c][j] is None for c in cols)
            continue
        omega = cols["hover_rpm"][j] * math.pi / 30.0
        current = cols["hover_shaft_power_per_rotor_W"][j] / omega * kv_si + float(
            m.no_load_current_A
        )
        assert cols["hover_motor_current_A"][j] == pytest.approx(current, rel=1e-4)
        volt = current * float(m.resistance_ohm) + omega / kv_si
        assert cols["hover_throttle"][j] == pytest.approx(volt / volts, rel=1e-4)
        assert cols["hover_motor_power_per_rotor_W"][j] == pytest.approx(volt * current, rel=1e-4)
        assert cols["hover_motor_W_per_kg"][j] == pytest.approx(4 * volt * current / w, rel=1e-4)
        checked += 1
    assert checked >= 1
    if doc["best"]["stages"] is not None:
        h = doc["hover_at_takeoff"]
        k = doc["stage_counts"].index(doc["best"]["stages"])
        assert h["motor_current_A"] == pytest.approx(cols["hover_motor_current_A"][k], rel=1e-5)
        assert 0.0 < h["hover_throttle"] < 1.0
        # the throttle window (ArduPilot's usual hover throttle, 0.2-0.6) is reported as limits
        by = {c["name"]: c for c in doc["constraints"]}
        assert by["hover_throttle_max"]["limit"] == 0.6 and by["hover_throttle_min"]["limit"] == 0.2
        assert by["hover_throttle_max"]["value"] == pytest.approx(h["hover_throttle"], rel=1e-5)
        assert by["hover_throttle_max"]["ok"] == (h["hover_throttle"] <= 0.6)


@pytest.mark.slow  # three closure sweeps with scaled parts: about 15 s
def test_closed_scaled_vehicle_has_an_interior_solidity_optimum():
    """docs/closure_design_scan.md: with blade and motor mass in the model, the closed take-off
    mass at pitch 9 deg is lower at solidity 0.06 than at both 0.04 and 0.10 (the old drift to
    the widest blades does not pay; nor does the thinnest blade)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "closure_design_scan", REPO / "scripts" / "closure_design_scan.py"
    )
    scan = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(scan)
    w = {s: scan._point(s, 9.0)["takeoff_kg"] for s in (0.04, 0.06, 0.10)}
    assert all(v is not None for v in w.values()), w
    assert w[0.06] < w[0.04] and w[0.06] < w[0.10], w
