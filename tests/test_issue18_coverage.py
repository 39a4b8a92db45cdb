"""Issue 18, "tests that can fail, for what matters": paths no other test exercised.

1. Status bits and their texts, enumerated from the enums themselves (a new bit without a reason
   text, or a text without a bit, fails; no count of bits is written down here).
2. The DC-circuit motor (components/motor.py ``CircuitMotor``) inside the staging recursion,
   against a plain NumPy loop that applies the first-order DC motor model as written by Drela
   (M. Drela, "First-Order DC Electric Motor Model", MIT Aero & Astro, Feb 2007:
   Q = (I - I0) / Kv, V = I R + Omega / Kv, P_elec = V I; Kv in rad/s/V) to the engine's own
   power curve.
3. The circuit motor inside the co-design: the gradient of ``battery_mass_at_target`` with
   respect to the design, the budget and the allocation against central differences (float64).
4. The float32 path: the paper sweep computed with ``jax_enable_x64`` off (a subprocess: the
   test process has x64 on, tests/conftest.py) against the same sweep in float64.

The recursion (eqs 1-4 of Kim & Son, Drones 2025, 9(9), 616) is written here again in NumPy; the
benchmark's plain baseline (benchmarks/plain_numpy.py) covers only a constant motor efficiency.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import subprocess
import sys
import types

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.aero.bemt import FAILURE_BITS, NOTICE_BITS, NOTICE_TEXT, RotorStatus
from stagedrone_jax.components.motor import CircuitMotor
from stagedrone_jax.io.builders import build_models
from stagedrone_jax.io.config import load_config
from stagedrone_jax.system.models import make_propulsion
from stagedrone_jax.system.staging import (
    G0,
    REASONS,
    StageStatus,
    finish_status,
    reason_text,
    sweep_target,
)

REPO = pathlib.Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "paper_7kg.toml"

# ---------------------------------------------------------------------------------------------
# 1. every status bit has its text, every text its bit
# ---------------------------------------------------------------------------------------------


def _bits(flag_enum):
    return [m for m in flag_enum if int(m)]  # OK = 0 is no bit


@pytest.mark.parametrize("flag_enum", [StageStatus, RotorStatus])
def test_status_members_are_distinct_single_bits(flag_enum):
    values = [int(b) for b in _bits(flag_enum)]
    assert values, flag_enum
    assert all(v > 0 and v & (v - 1) == 0 for v in values), values  # one bit each
    assert len(set(values)) == len(values)  # none reused
    assert int(flag_enum(0)) == 0 and flag_enum(0).name == "OK"


def test_every_stage_bit_has_a_reason_and_every_reason_a_bit():
    bits = _bits(StageStatus)
    assert set(REASONS) == set(bits), set(REASONS) ^ set(bits)
    texts = [REASONS[b] for b in bits]
    assert all(t.strip() for t in texts) and len(set(texts)) == len(texts)  # distinct, non-empty
    for b in bits:  # reason_text names exactly that bit's text
        assert reason_text(int(b)) == REASONS[b]
    every = reason_text(sum(int(b) for b in bits))
    assert every.split("; ") == texts  # all of them, in bit order
    assert reason_text(0) == ""


def test_every_rotor_bit_is_a_failure_or_a_notice_and_reaches_the_user():
    """RotorStatus bits are either failures (FAILURE_BITS, NO_THRUST) or notices (NOTICE_BITS),
    never both; each failure bit of a power curve becomes a named StageStatus reason of the sweep
    (finish_status), and each notice bit has a warning text (aero/bemt.py ``NOTICE_TEXT``)."""
    bits = _bits(RotorStatus)
    failure = FAILURE_BITS | int(RotorStatus.NO_THRUST)
    assert failure & NOTICE_BITS == 0
    assert failure | NOTICE_BITS == sum(int(b) for b in bits)  # every bit is classified
    assert set(NOTICE_TEXT) == {b for b in bits if int(b) & NOTICE_BITS}
    texts = list(NOTICE_TEXT.values())
    assert all(t.strip() for t in texts) and len(set(texts)) == len(texts)
    vehicle = types.SimpleNamespace(battery_budget_kg=1.0)  # finish_status reads only these
    for b in bits:
        if not int(b) & failure:
            continue
        prop = types.SimpleNamespace(curve=types.SimpleNamespace(status=jnp.int32(int(b))))
        status = int(finish_status(jnp.int32(0), jnp.asarray(0.5), vehicle, prop))
        want = StageStatus.NO_ROTOR_THRUST if b == RotorStatus.NO_THRUST else None
        want = want or StageStatus.ROTOR_MODEL_FAILED
        assert status == int(want), (b, StageStatus(status))
        assert reason_text(status) == REASONS[want]
    # a notice bit is never read as a failure (it belongs in ``notices``, never in ``status``)
    for b in bits:
        if int(b) & NOTICE_BITS:
            prop = types.SimpleNamespace(curve=types.SimpleNamespace(status=jnp.int32(int(b))))
            assert int(finish_status(jnp.int32(0), jnp.asarray(0.5), vehicle, prop)) == 0, b


# ---------------------------------------------------------------------------------------------
# 2. the circuit motor inside the staging recursion
# ---------------------------------------------------------------------------------------------

#: a motor for the paper's 6S pack: Kv 230 rpm/V as the MN7005 KV230 the paper uses; R and I0 are
#: illustrative values (not from a data sheet), giving an efficiency of 0.84-0.85 at hover
KV_RPM_PER_V, R_OHM, I0_A = 230.0, 0.12, 0.6
N_MAX = 6
_prop = jax.jit(make_propulsion)
_sweep = jax.jit(sweep_target, static_argnums=3)


def _drela_circuit(shaft_power_W, rpm, kv_rpm_per_V, resistance_ohm, no_load_current_A):
    """(current [A], terminal voltage [V], electrical power [W]) by Drela's (2007) model."""
    omega = rpm * 2.0 * math.pi / 60.0  # rad/s
    kv = kv_rpm_per_V * 2.0 * math.pi / 60.0  # rad/s per V
    current = (shaft_power_W / omega) * kv + no_load_current_A  # Q = (I - I0) / Kv
    voltage = current * resistance_ohm + omega / kv
    return current, voltage, voltage * current


def _plain_curve(curve):
    """The engine's power curve as plain NumPy: (shaft power [W], rpm) at a thrust [N]."""
    lo, hi = float(curve.log_thrust_lo), float(curve.log_thrust_hi)
    cp, cn = np.asarray(curve.coef_log_power), np.asarray(curve.coef_log_rpm)

    def at(thrust_N):
        u = min(max((2.0 * math.log(thrust_N) - (lo + hi)) / (hi - lo), -1.0), 1.0)
        cheb = np.polynomial.chebyshev.chebval
        return math.exp(cheb(u, cp)), math.exp(cheb(u, cn))

    return at


def _plain_recursion(models, prop, endurance_h, n_stages, circuit):
    """Eqs 1-4 with the circuit motor: (total pack mass [kg], motor voltage over the pack's)."""
    veh, pack = models.vehicle, prop.pack
    a, b, c = float(pack.a_kg_per_mAh2), float(pack.b_kg_per_mAh), float(pack.c_kg)
    volts = float(pack.nominal_voltage_V)
    n_rot = float(veh.n_rotors)
    curve = _plain_curve(prop.curve)
    weight, total, over_voltage = float(veh.takeoff_mass_kg), 0.0, False
    for _ in range(n_stages):
        thrust = weight * G0 / n_rot
        shaft, rpm = curve(thrust)
        _, v_motor, p_elec = _drela_circuit(shaft, rpm, *circuit)
        over_voltage |= v_motor > volts
        capacity = 1000.0 * p_elec * (endurance_h / n_stages) * n_rot / volts  # mAh
        m = a * capacity**2 + b * capacity + c
        total += m
        weight -= m
    return total, over_voltage


@pytest.fixture(scope="module")
def paper_case():
    models = build_models(load_config(CONFIG))
    # the power curve does not depend on the motor (make_propulsion): built once for the
    # paper's models (the same program as tests/test_benchmark_baseline.py), motors swapped in
    return models, _prop(models)


def _with_motor(tree, circuit):
    return eqx.tree_at(lambda m: m.motor, tree, CircuitMotor(*circuit))


@pytest.mark.slow  # about 5 s: a sweep compile for the circuit motor
def test_circuit_motor_sweep_equals_plain_recursion(paper_case):
    """Three motors of one pytree shape (one compile): the MN7005-class motor (efficiency
    0.84-0.85 at hover), a Kv so low that the back EMF (about 28 V at 2800 rpm) exceeds the 6S
    pack's 22.2 V (MOTOR_LIMIT at every stage), and a lossless one (R = I0 = 0: P_elec =
    P_shaft), which must need less pack than the real one."""
    target_h = 1.5
    totals = {}
    for circuit in [(KV_RPM_PER_V, R_OHM, I0_A), (100.0, R_OHM, I0_A), (KV_RPM_PER_V, 0.0, 0.0)]:
        models, prop = (_with_motor(t, circuit) for t in paper_case)
        assert isinstance(prop.motor, CircuitMotor)
        out = _sweep(jnp.asarray(target_h), models.vehicle, prop, N_MAX)
        totals[circuit] = np.asarray(out.total_battery_mass_kg)
        status = np.asarray(out.status)
        for n in range(1, N_MAX + 1):
            total, over_voltage = _plain_recursion(models, prop, target_h, n, circuit)
            assert totals[circuit][n - 1] == pytest.approx(total, rel=1e-11), (circuit, n)
            motor_bit = bool(status[n - 1] & int(StageStatus.MOTOR_LIMIT))
            assert motor_bit == over_voltage, (circuit, n, StageStatus(int(status[n - 1])))
        assert over_voltage == (circuit[0] == 100.0)  # both outcomes of the voltage check
    real, lossless = totals[(KV_RPM_PER_V, R_OHM, I0_A)], totals[(KV_RPM_PER_V, 0.0, 0.0)]
    assert np.all(real > lossless * 1.05)  # 15 % motor losses cost more than 5 % of pack


# ---------------------------------------------------------------------------------------------
# 3. the circuit motor inside the co-design: AD gradient vs central differences (float64)
# ---------------------------------------------------------------------------------------------

CODESIGN_TARGET_H = 1.5


def _codesign_models():
    """The paper's 7 kg quad with 8 blade stations (as tests/test_codesign.py) and the circuit
    motor; (models, blade shape, design)."""
    from stagedrone_jax.io.builders import design_from_config

    cfg = load_config(CONFIG)
    cfg = dataclasses.replace(cfg, rotor=dataclasses.replace(cfg.rotor, n_stations=8))
    design, shape = design_from_config(cfg)
    return _with_motor(build_models(cfg), (KV_RPM_PER_V, R_OHM, I0_A)), shape, design


def _codesign_objective(p, models, shape):
    """Pack mass [kg] at the target for p = (radius, solidity, twist, pitch, budget, 3 logits)."""
    from stagedrone_jax.analyses import codesign as cd
    from stagedrone_jax.system.design import PropDesign

    d = PropDesign(p[0], p[1], p[2], p[3])
    return cd.battery_mass_at_target(models, shape, d, p[5:], 3, CODESIGN_TARGET_H, p[4])


_codesign_grad = jax.jit(jax.value_and_grad(_codesign_objective))
_codesign_batch = jax.jit(jax.vmap(_codesign_objective, in_axes=(0, None, None)))


@pytest.mark.slow  # two co-design compiles (gradient and batch), about 30 s
def test_circuit_motor_codesign_gradient_matches_central_differences():
    """The rpm the circuit motor reads comes from the power curve's rpm fit, a path the constant
    efficiency never differentiates: every design variable, the budget and the allocation
    logits against central differences, in float64."""
    from stagedrone_jax.analyses import codesign as cd

    assert jnp.zeros(()).dtype == jnp.float64  # tests/conftest.py turns x64 on
    models, shape, design = _codesign_models()
    p0 = jnp.concatenate(
        [
            cd.design_vector(design),
            jnp.array([float(models.vehicle.battery_budget_kg)]),
            jnp.array([0.3, -0.2, 0.1]),
        ]
    )
    value, grad = _codesign_grad(p0, models, shape)
    steps = 1e-5 * jnp.maximum(jnp.abs(p0), 1.0)
    eye = jnp.eye(p0.size) * steps[:, None]
    vals = np.asarray(
        _codesign_batch(jnp.concatenate([p0[None], p0 + eye, p0 - eye]), models, shape)
    )
    n = p0.size
    fd = (vals[1 : n + 1] - vals[n + 1 :]) / (2.0 * np.asarray(steps))
    grad = np.asarray(grad)
    assert vals[0] == pytest.approx(float(value), rel=1e-12)  # batch and gradient agree
    assert 0.0 < float(value) < float(models.vehicle.battery_budget_kg)
    assert np.all(np.isfinite(grad)) and np.all(np.abs(grad[[0, 1, 2, 3, 5, 6]]) > 1e-6)
    np.testing.assert_allclose(grad, fd, rtol=2e-5, atol=1e-6 * np.abs(fd).max())


# ---------------------------------------------------------------------------------------------
# 4. the float32 path
# ---------------------------------------------------------------------------------------------

#: run with x64 off (JAX's default): the paper sweep in float32, as JSON on stdout
_FLOAT32_SWEEP = """
import json, sys
import jax, jax.numpy as jnp, numpy as np
assert not jax.config.jax_enable_x64
from stagedrone_jax.io.builders import build_models
from stagedrone_jax.io.config import load_config
from stagedrone_jax.system.models import make_propulsion
from stagedrone_jax.system.staging import sweep_target
cfg = load_config(sys.argv[1])
m = build_models(cfg)
prop = jax.jit(make_propulsion)(m)
target = jnp.asarray(cfg.mission.target_endurance_min / 60.0)
out = jax.jit(sweep_target, static_argnums=3)(target, m.vehicle, prop, int(sys.argv[2]))
print(json.dumps({
    "dtype": str(out.total_battery_mass_kg.dtype),
    "total_kg": np.asarray(out.total_battery_mass_kg, np.float64).tolist(),
    "status": np.asarray(out.status).tolist(),
    "curve_status": int(prop.curve.status),
    "curve_notices": int(prop.curve.notices),
}))
"""
F32_STAGES = 8
#: float32 vs float64 pack masses: measured 1.2e-7 at most over I = 1..8 (about one float32
#: ulp, 2026-12-17); the bound allows 80 ulps, so a lost digit anywhere in the float32 path
#: (a float64-only constant, an ill-conditioned fit step) fails
F32_RTOL = 1e-5


@pytest.mark.slow  # a fresh process compiles the power curve and the sweep, about 25 s
def test_float32_sweep_agrees_with_float64_and_flags_nothing_extra(paper_case):
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    run = subprocess.run(
        [sys.executable, "-c", _FLOAT32_SWEEP, str(CONFIG), str(F32_STAGES)],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    f32 = json.loads(run.stdout.strip().splitlines()[-1])
    assert f32["dtype"] == "float32"
    models, prop = paper_case
    target_h = load_config(CONFIG).mission.target_endurance_min / 60.0
    out = _sweep(jnp.asarray(target_h), models.vehicle, prop, F32_STAGES)
    assert out.total_battery_mass_kg.dtype == jnp.float64
    np.testing.assert_allclose(
        f32["total_kg"], np.asarray(out.total_battery_mass_kg), rtol=F32_RTOL
    )
    # the same verdicts: no bit more or less, in the sweep and in the power curve
    assert f32["status"] == np.asarray(out.status).tolist()
    assert f32["curve_status"] == int(prop.curve.status) == 0
    assert f32["curve_notices"] == int(prop.curve.notices)
    assert 0 in f32["status"] and any(f32["status"])  # both feasible and infeasible designs
