"""Parts sized for the maximum take-off mass (stagedrone_jax.system.parts).

The rules are checked against their own definitions computed independently here (the motor's
peak torque is the rotor's full-thrust torque from a separate BEMT call, the winding closes the
DC circuit at full throttle,
the ESC rating is the circuit motor's electrical power by the textbook formula), and the dry
mass's derivative against central differences in float64."""

import jax
import numpy as np
import pytest

from stagedrone_jax.aero.bemt import hover_at_thrust
from stagedrone_jax.components.pack import paper_pack_model
from stagedrone_jax.components.rotor import parametric_rotor
from stagedrone_jax.io.polar_files import load_polar
from stagedrone_jax.numerics.units import G0, RPM_TO_RAD_S
from stagedrone_jax.system.parts import PartsModel, size_parts

MTOW, N_ROT = 7.0, 4.0
V6 = float(paper_pack_model(6).nominal_voltage_V)


def _rotor(radius=0.30):
    return parametric_rotor(radius, 0.07, 25.0, 12.0, n_stations=12)


_size = jax.jit(size_parts)
_thrust = jax.jit(hover_at_thrust, static_argnames=("check",))


@pytest.fixture(scope="module")
def sized():
    polar = load_polar("naca0012_ccblade")
    parts = PartsModel.default()
    return parts, polar, _size(parts, _rotor(), polar, MTOW, N_ROT, V6)


def test_rules_hold_against_their_definitions(sized):
    parts, polar, s = sized
    assert int(s.rotor_status) == 0
    t_max = 2.0 * MTOW * G0 / N_ROT
    assert float(s.thrust_max_N) == pytest.approx(t_max, rel=1e-12)
    perf = _thrust(_rotor(), polar, t_max, check=False)
    assert float(perf.thrust_N) == pytest.approx(t_max, rel=1e-6)
    # the motor's peak torque is the full-thrust torque; its winding lets the whole pack voltage
    # drive that torque at that speed: V = omega / Kv_SI + I R, I = Q Kv_SI + I0 (DC circuit)
    assert float(s.motor.max_torque_Nm) == pytest.approx(float(perf.torque_Nm), rel=1e-9)
    assert bool(s.winding_converged)
    kv = float(s.motor.circuit.kv_rpm_per_V)
    c = s.motor.circuit
    kv_si = kv * RPM_TO_RAD_S
    omega = float(perf.rpm) * RPM_TO_RAD_S
    i = float(perf.torque_Nm) * kv_si + float(c.no_load_current_A)
    assert omega / kv_si + i * float(c.resistance_ohm) == pytest.approx(V6, rel=1e-9)
    assert kv * V6 > float(perf.rpm)  # the no-load speed is above the full-thrust speed
    # ESC rating: P = I (I R + omega / Kv_SI) = I V at full throttle
    p = i * (i * float(c.resistance_ohm) + omega / kv_si)
    assert float(s.esc_power_W) == pytest.approx(p, rel=1e-9)
    assert float(s.esc_power_W) == pytest.approx(i * V6, rel=1e-9)
    # rotors on a quad frame: arm = R (1 + 0.1) / sin(45 deg), exactly touching the clearance
    assert float(s.arm_length_m) == pytest.approx(0.30 * 1.1 * np.sqrt(2.0), rel=1e-12)
    assert float(s.spacing_margin_m) == pytest.approx(0.0, abs=1e-12)
    parts_sum = float(s.motors_kg + s.escs_kg + s.blades_kg + s.frame_kg)
    assert float(s.parts_kg) == pytest.approx(parts_sum, rel=1e-12)
    assert bool(s.all_in_range)


@pytest.mark.slow  # the plain (op-by-op) BEMT call alone takes ~15 s
def test_plain_and_jit_agree(sized):
    parts, polar, s = sized
    plain = size_parts(parts, _rotor(), polar, MTOW, N_ROT, V6)
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(s), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-15)


def _parts_kg(mtow, radius, parts, polar):
    return size_parts(parts, _rotor(radius), polar, mtow, N_ROT, V6).parts_kg


_parts_vg = jax.jit(jax.value_and_grad(_parts_kg, argnums=(0, 1)))


def test_parts_mass_gradients_match_central_differences(sized):
    parts, polar, _ = sized
    value, (d_mtow, d_radius) = _parts_vg(MTOW, 0.30, parts, polar)
    for g, (dm, dr) in ((d_mtow, (1e-4, 0.0)), (d_radius, (0.0, 1e-6))):
        up = float(_parts_vg(MTOW + dm, 0.30 + dr, parts, polar)[0])
        dn = float(_parts_vg(MTOW - dm, 0.30 - dr, parts, polar)[0])
        assert float(g) == pytest.approx((up - dn) / (2 * (dm + dr)), rel=1e-5)
    assert float(d_mtow) > 0  # a heavier vehicle needs bigger motors, ESCs and arms
