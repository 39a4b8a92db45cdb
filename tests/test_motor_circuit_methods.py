"""The circuit motor's torque-side methods (issue 14 review: the DC circuit written once, in
components/motor.py, and used by the winding sizing of components/scaling.py and the
full-throttle point of app/case.py).

Expected values are the first-order DC motor written out here by hand, in the torque constant
Kt = 60 / (2 pi Kv) [N m/A]: I = Q / Kt + I0, V = omega Kt + R I (M. Drela, "First-Order DC
Electric Motor Model", MIT Aero & Astro, 2007: the model of components/motor.py), never the
code's own output."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.components import scaling
from stagedrone_jax.components.motor import (
    NO_CIRCUIT,
    CircuitMotor,
    EfficiencyTable,
    PowerTable,
)

KV, R, I0 = 230.0, 0.12, 0.6  # rpm/V, ohm, A (a 7 kg quad's motor class)
MOTOR = CircuitMotor(kv_rpm_per_V=KV, resistance_ohm=R, no_load_current_A=I0)
KT = 60.0 / (2.0 * math.pi * KV)  # N m/A
V = 22.2  # 6S nominal

RPM = np.array([1500.0, 3000.0, 3800.0, 4500.0])
Q = np.array([0.05, 0.4, 0.8, 1.3])  # N m


def _hand_voltage(q, rpm, kt=KT, r=R, i0=I0):
    return rpm * 2.0 * math.pi / 60.0 * kt + r * (q / kt + i0)


def _hand_full_throttle(volts, rpm, kt=KT, r=R, i0=I0):
    current = (volts - rpm * 2.0 * math.pi / 60.0 * kt) / r
    return current, (current - i0) * kt


def _voltage(m, q, rpm):
    return m.voltage_for_torque_V(q, rpm)


def _line(m, volts, rpm):
    return (
        m.full_throttle_torque_Nm(volts, rpm),
        m.full_throttle_current_A(volts, rpm),
        m.full_throttle_no_load_rpm(volts),
    )


_voltage_jit = jax.jit(_voltage)
_line_jit = jax.jit(_line)


def test_voltage_for_torque_is_the_dc_circuit():
    np.testing.assert_allclose(
        MOTOR.voltage_for_torque_V(Q, RPM), _hand_voltage(Q, RPM), rtol=1e-13
    )
    # not turning: no back-EMF, the winding still carries Q / Kt + I0
    assert float(MOTOR.voltage_for_torque_V(0.5, 0.0)) == pytest.approx(
        R * (0.5 / KT + I0), rel=1e-13
    )


def test_full_throttle_line_is_the_dc_circuit_at_the_whole_voltage():
    torque, current, free = _line(MOTOR, V, RPM)
    i_hand, q_hand = _hand_full_throttle(V, RPM)
    np.testing.assert_allclose(current, i_hand, rtol=1e-13)
    np.testing.assert_allclose(torque, q_hand, rtol=1e-12)
    # no-load speed: I = I0, so omega Kt = V - I0 R; the torque is zero there
    assert float(free) == pytest.approx((V - I0 * R) / KT * 60.0 / (2.0 * math.pi), rel=1e-13)
    assert float(MOTOR.full_throttle_torque_Nm(V, free)) == pytest.approx(0.0, abs=1e-12)
    # the inverse of voltage_for_torque_V: the torque delivered at V needs exactly V
    np.testing.assert_allclose(MOTOR.voltage_for_torque_V(torque, RPM), V, rtol=1e-13)


def test_jit_vmap_and_plain_agree():
    plain_v = _voltage(MOTOR, Q, RPM)
    np.testing.assert_allclose(_voltage_jit(MOTOR, Q, RPM), plain_v, rtol=1e-14)
    np.testing.assert_allclose(
        jax.vmap(_voltage_jit, in_axes=(None, 0, 0))(MOTOR, jnp.asarray(Q), jnp.asarray(RPM)),
        plain_v,
        rtol=1e-14,
    )
    for a, b in zip(_line_jit(MOTOR, V, RPM), _line(MOTOR, V, RPM), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-14)
    # a batch of motors (stacked fields), one rpm each
    kvs = jnp.array([150.0, 230.0, 400.0])
    motors = jax.vmap(lambda kv: CircuitMotor(kv, R, I0))(kvs)
    torque = jax.vmap(lambda m, rpm: _line_jit(m, V, rpm)[0])(motors, jnp.asarray(RPM[:3]))
    kts = 60.0 / (2.0 * math.pi * np.asarray(kvs))
    np.testing.assert_allclose(torque, _hand_full_throttle(V, RPM[:3], kt=kts)[1], rtol=1e-12)


def test_voltage_gradient_matches_central_differences():
    def f(x):
        m = CircuitMotor(kv_rpm_per_V=x[0], resistance_ohm=x[1], no_load_current_A=x[2])
        return m.voltage_for_torque_V(x[3], x[4])

    x0 = np.array([KV, R, I0, 0.8, 3800.0])
    grad = np.asarray(jax.grad(f)(jnp.asarray(x0)))
    h = 1e-6 * np.abs(x0)
    fd = [
        (float(f(x0 + h[k] * np.eye(5)[k])) - float(f(x0 - h[k] * np.eye(5)[k]))) / (2 * h[k])
        for k in range(5)
    ]
    np.testing.assert_allclose(grad, fd, rtol=1e-7)


def test_full_throttle_reason():
    """Only the circuit has a full throttle; a circuit without a finite one says why (the
    message the case report has always shown); the table models' line methods raise."""
    assert MOTOR.full_throttle_reason(V) is None
    assert CircuitMotor(200.0, 0.0, 1.0).full_throttle_reason(V) == (
        "the circuit (Kv 200 rpm/V, R 0 ohm, I0 1 A) at 22.2 V has no finite full-throttle "
        "point (R <= 0, or I0 R >= V)"
    )
    high_i0 = CircuitMotor(200.0, 0.5, 100.0)  # I0 R = 50 V >= 22.2 V
    assert "no finite full-throttle point" in high_i0.full_throttle_reason(V)
    tables = (
        EfficiencyTable.constant(0.877),
        PowerTable(thrust_N=jnp.array([5.0, 20.0]), power_W=jnp.array([40.0, 250.0])),
    )
    for m in tables:
        assert m.full_throttle_reason(V) == NO_CIRCUIT == "no circuit"
        with pytest.raises(NotImplementedError, match="no full throttle"):
            m.full_throttle_torque_Nm(V, 3000.0)


def test_the_sized_winding_delivers_its_torque_at_full_throttle():
    """components/scaling.py sizes Kv so that the whole pack voltage drives Q at rpm: the
    scaled motor's full-throttle torque at that rpm is Q, and the hand-written circuit closes."""
    law = scaling.MotorScalingLaw.budinger2020()
    T_nom, rpm, q = 1.0, 5000.0, 1.2
    kv, ok = scaling.full_throttle_kv_rpm_per_V(law, T_nom, V, rpm, q)
    assert bool(ok)
    circuit = scaling.scaled_motor(law, T_nom, kv).circuit
    kt = 60.0 / (2.0 * math.pi * float(kv))
    r, i0 = float(law.resistance_ohm(T_nom, kt)), float(law.no_load_current_A(T_nom, kt))
    assert _hand_voltage(q, rpm, kt=kt, r=r, i0=i0) == pytest.approx(V, rel=1e-12)
    assert float(circuit.full_throttle_torque_Nm(V, rpm)) == pytest.approx(q, rel=1e-10)
