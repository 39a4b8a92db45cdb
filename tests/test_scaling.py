"""Component scaling laws (stagedrone_jax.components.scaling) against the catalogues they were
fitted to, the published reference values (Budinger et al., Aerosp. Sci. Technol. 98 (2020)
105658), closed forms, the circuit motor formula by hand, and finite differences."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.components import scaling
from stagedrone_jax.components.motor import electrical_power_W
from stagedrone_jax.io import catalogue_files as cf

FITS = scaling.load_fits()
MOTOR = scaling.MotorScalingLaw.default()
ESC = scaling.EscScalingLaw.default()
BLADE = scaling.BladeMassModel.default()
FRAME = scaling.FrameModel()


@pytest.fixture(scope="module")
def drone_motors():
    return cf.drone_motor_set(cf.read_droneapp_motors(), cf.read_kde_cwru_motors())


def _band_check(log_ratio, reported_std, median_tol):
    """The law is centred on the data (median log-ratio near 0) and at least 90 % of the points
    lie within two reported standard deviations: a law mis-scaled by the scatter fails."""
    log_ratio = np.asarray(log_ratio)
    assert abs(np.median(log_ratio)) < median_tol, np.median(log_ratio)
    assert np.mean(np.abs(log_ratio) <= 2 * reported_std) >= 0.9


def test_motor_laws_reproduce_catalogue(drone_motors):
    c = drone_motors
    th = FITS["motor"]["theory_exponents"]
    assert len(c) == FITS["motor"]["n"] == 123
    checks = [
        (c.mass_kg, MOTOR.mass_kg(c.torque_nom_Nm), th["mass"]["log_std"]),
        (
            c.resistance_ohm,
            MOTOR.resistance_ohm(c.torque_nom_Nm, c.kt_NmA),
            th["resistance"]["log_std"],
        ),
        (
            c.no_load_current_A,
            MOTOR.no_load_current_A(c.torque_nom_Nm, c.kt_NmA),
            th["no_load_current"]["log_std"],
        ),
    ]
    for data, law, std in checks:
        _band_check(np.log(data / np.asarray(law)), std, median_tol=0.15)
    peak = c.select([f in ("AXI", "SCORPION") for f in c.family])
    _band_check(
        np.log(peak.torque_max_Nm / np.asarray(MOTOR.max_torque_Nm(peak.torque_nom_Nm))),
        th["max_torque"]["log_std"],
        median_tol=0.15,
    )
    # a law off by a factor 1.5 in mass fails the same check
    with pytest.raises(AssertionError):
        _band_check(
            np.log(c.mass_kg / (1.5 * np.asarray(MOTOR.mass_kg(c.torque_nom_Nm)))),
            th["mass"]["log_std"],
            median_tol=0.15,
        )


def test_esc_and_blade_laws_reproduce_catalogue():
    esc = cf.read_escs()
    _band_check(
        np.log(esc.mass_kg / np.asarray(ESC.mass_kg(esc.max_power_W))),
        FITS["esc"]["theory_exponents"]["log_std"],
        median_tol=0.1,
    )
    props = cf.read_propeller_masses()
    rotor = _apc_rotor()
    law = [float(BLADE.rotor_mass_kg(rotor_at(rotor, d / 2))) for d in props.diameter_m]
    _band_check(
        np.log(props.mass_kg / np.array(law)),
        FITS["blade"]["density_x_thickness_ratio"]["log_std"],
        median_tol=0.2,
    )


def _apc_rotor():
    from stagedrone_jax.io.geometry_files import rotor_from_uiuc_file

    return rotor_from_uiuc_file(cf.CATALOGUE_DIR / "apcff_4.2x4_geom.txt", radius_m=1.0, n_blades=2)


def rotor_at(rotor, radius_m):
    import equinox as eqx

    return eqx.tree_at(lambda r: r.radius_m, rotor, jnp.asarray(radius_m, float))


def _close(a, b, path=""):
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert math.isclose(a, b, rel_tol=1e-8, abs_tol=1e-12), (path, a, b)
    else:
        assert a == b, (path, a, b)


def test_shipped_fits_match_a_refit_of_the_shipped_data():
    _close(FITS, cf.fit_scaling_laws())


def test_fitted_references_near_published_ones():
    """Budinger et al. 2020's reference motor (0.575 kg, 0.03 ohm, 85/70 x 2.32 N m at 2.32 N m)
    and ESC (0.115 kg at 3108 W) are independent of our fit; the fits land within 30 %.
    (The no-load current is not: the catalogues' I0 is 1.9x the reference's friction torque
    / Kt, see docs/scaling.md.)"""
    pub, esc_pub = scaling.MotorScalingLaw.budinger2020(), scaling.EscScalingLaw.budinger2020()
    for ours, theirs in [
        (MOTOR.mass_ref_kg, pub.mass_ref_kg),
        (MOTOR.resistance_ref_ohm, pub.resistance_ref_ohm),
        (MOTOR.max_torque_ref_Nm, pub.max_torque_ref_Nm),
        (ESC.mass_ref_kg, esc_pub.mass_ref_kg),
    ]:
        assert abs(math.log(float(ours) / float(theirs))) < math.log(1.3)
    # theory exponents in the defaults, exactly as published
    assert float(MOTOR.mass_exp) == 3 / 3.5 and float(MOTOR.resistance_torque_exp) == -5 / 3.5


def test_in_range_flags_extrapolation():
    lo, hi = FITS["motor"]["validity"]["torque_Nm"]
    assert np.array_equal(
        np.asarray(MOTOR.in_range(jnp.array([lo * 0.5, 1.0, hi * 2]))), [False, True, False]
    )
    assert not bool(MOTOR.in_range(1.0, kt_NmA=1.0))  # Kt far outside the catalogue
    assert bool(ESC.in_range(1000.0)) and not bool(ESC.in_range(1e5))
    assert bool(BLADE.in_range(0.2)) and not bool(BLADE.in_range(1.0))
    assert not bool(scaling.scaled_motor(MOTOR, 100.0, 100.0).in_range)


def test_overlap_rule_closed_form():
    R = 0.3
    # quad: neighbours 90 deg apart, centre distance L sqrt(2) = 2 R -> L = R sqrt(2)
    L4 = float(scaling.arm_length_m(R, 4, clearance=0.0))
    assert L4 == pytest.approx(R * math.sqrt(2), rel=1e-14)
    # hexa: neighbours 60 deg apart -> L = 2 R; with 10 % clearance the discs are 0.2 R apart
    L6 = float(scaling.arm_length_m(R, 6, clearance=0.1))
    assert L6 == pytest.approx(2.2 * R, rel=1e-14)
    a = 2 * math.pi / 6
    centre_distance = math.dist((L6, 0.0), (L6 * math.cos(a), L6 * math.sin(a)))
    assert centre_distance - 2 * R == pytest.approx(0.2 * R, rel=1e-12)
    assert bool(scaling.rotors_fit(L6, R, 6, clearance=0.1))
    assert not bool(scaling.rotors_fit(0.99 * L6, R, 6, clearance=0.1))
    assert float(scaling.rotor_spacing_margin_m(L6, R, 6, 0.1)) == pytest.approx(0.0, abs=1e-15)


def test_arm_tube_and_blade_section_closed_forms():
    F, L = 40.0, 0.5
    d = float(FRAME.arm_outer_diameter_m(F, L))
    k = float(FRAME.diameter_ratio)
    stress = F * L * (d / 2) / (math.pi / 64 * (d**4 - (k * d) ** 4))  # M c / I of a tube
    assert stress == pytest.approx(float(FRAME.max_stress_Pa), rel=1e-12)
    mass = 4 * 1700.0 * math.pi / 4 * (d**2 - (k * d) ** 2) * L
    assert float(FRAME.arms_mass_kg(F, L, 4)) == pytest.approx(mass, rel=1e-12)
    assert float(FRAME.body_mass_kg(0.14)) == pytest.approx(0.347, rel=1e-12)
    # NACA 4-digit area coefficient by quadrature of the thickness form
    x = np.linspace(0, 1, 200001)
    yt = 5 * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1015 * x**4)
    assert scaling.NACA4_AREA_COEFF == pytest.approx(np.trapezoid(2 * yt, x), rel=1e-5)
    # constant chord blade: m = rho k (t/c) c^2 (R - r0)
    R, cR, r0 = 0.4, 0.08, 0.2
    w = np.full(8, (1 - r0) / 8)
    m = float(BLADE.blade_mass_kg(R, np.full(8, cR), w))
    expect = float(BLADE.density_kg_m3) * 0.68508 * float(BLADE.thickness_ratio) * (cR * R) ** 2
    assert m == pytest.approx(expect * R * (1 - r0), rel=1e-4)
    shell = scaling.BladeMassModel(density_kg_m3=1600.0, skin_thickness_m=0.5e-3)
    assert float(shell.blade_mass_kg(R, np.full(8, cR), w)) == pytest.approx(
        1600.0 * 2 * cR * R * 0.5e-3 * R * (1 - r0), rel=1e-12
    )


def test_scaled_motor_power_by_hand():
    T_nom, kv, shaft_W, rpm = 1.2, 380.0, 180.0, 5200.0
    sm = scaling.scaled_motor(MOTOR, T_nom, kv)
    # the laws written out from their published form with the shipped reference values
    ref = FITS["motor"]["reference"]
    kt = 60.0 / (2 * math.pi * kv)
    t, kk = T_nom / ref["torque_ref_Nm"], kt / ref["kt_ref_NmA"]
    R = ref["resistance_ref_ohm"] * t ** (-5 / 3.5) * kk**2
    i0 = ref["no_load_current_ref_A"] * t ** (3 / 3.5) / kk
    assert float(sm.mass_kg) == pytest.approx(ref["mass_ref_kg"] * t ** (3 / 3.5), rel=1e-12)
    omega = rpm * 2 * math.pi / 60
    current = shaft_W / omega / kt + i0
    volts = current * R + omega * kt
    P, flag = electrical_power_W(sm.circuit, shaft_W, 20.0, rpm, 22.2)
    assert float(P) == pytest.approx(volts * current, rel=1e-12)
    assert float(P) == pytest.approx(shaft_W + current**2 * R + omega * kt * i0, rel=1e-12)
    assert not bool(flag)
    assert float(sm.torque_ratio(shaft_W, rpm)) == pytest.approx(
        shaft_W / omega / float(MOTOR.max_torque_Nm(T_nom)), rel=1e-12
    )


def test_matched_kv_rule():
    V, rpm, margin = 22.2, 6000.0, 1.25
    kv = float(scaling.matched_kv_rpm_per_V(V, rpm, margin))
    assert kv * V == pytest.approx(rpm * margin, rel=1e-14)
    sm = scaling.scaled_motor(MOTOR, 1.0, kv)
    assert float(sm.circuit.back_emf_V(rpm)) == pytest.approx(V / margin, rel=1e-12)
    assert float(scaling.kv_from_kt(scaling.kt_from_kv(kv))) == pytest.approx(kv, rel=1e-14)


def test_full_throttle_winding_closes_the_circuit_and_differentiates():
    """Kv with which the pack voltage drives the torque at the speed: V = omega Kt + R (Q/Kt + I0)
    (the DC circuit written out here), for the theory exponents and the catalogue's fitted ones
    (a non-linear equation in Kt); its gradient against central differences in float64."""
    fitted = eqx.tree_at(
        lambda m: (m.resistance_kt_exp, m.current_kt_exp), MOTOR, (jnp.asarray(1.768), -1.208)
    )
    for law in (MOTOR, fitted):
        for T, V, rpm, Q in ((1.0, 22.2, 5000.0, 1.2), (0.3, 22.2, 9000.0, 0.36)):
            kv, ok = scaling.full_throttle_kv_rpm_per_V(law, T, V, rpm, Q)
            assert bool(ok)
            kt = 60.0 / (2.0 * np.pi * float(kv))
            r = float(law.resistance_ohm(T, kt))
            i = Q / kt + float(law.no_load_current_A(T, kt))
            assert rpm * np.pi / 30.0 * kt + i * r == pytest.approx(V, rel=1e-12)
            assert float(kv) * V > rpm  # the no-load speed lies above the operating speed

    def kv_of(x):
        return scaling.full_throttle_kv_rpm_per_V(fitted, x[0], x[1], x[2], x[3])[0]

    x0 = np.array([1.0, 22.2, 5000.0, 1.2])
    grad = np.asarray(jax.grad(kv_of)(jnp.asarray(x0)))
    h = 1e-6 * np.abs(x0)
    fd = [
        (float(kv_of(x0 + h[k] * np.eye(4)[k])) - float(kv_of(x0 - h[k] * np.eye(4)[k])))
        / (2 * h[k])
        for k in range(4)
    ]
    np.testing.assert_allclose(grad, fd, rtol=1e-6)


FLOAT32_WINDING = """
import jax, math
from stagedrone_jax.components import scaling
from stagedrone_jax.system.parts import PartsModel
law = PartsModel.default().motor_law
kv, ok = scaling.full_throttle_kv_rpm_per_V(law, 0.69, 22.2, 4522.7, 0.8394)
print(kv.dtype, bool(ok), float(kv))
"""


def test_the_full_throttle_winding_converges_in_float32():
    """The Python API runs in float32 unless x64 is enabled (JAX's default; the command line
    enables it): a tolerance below float32 rounding once refused a winding that closes (found by
    a design scan run in-process: 'no motor winding drives ...')."""
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-c", FLOAT32_WINDING], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr[-2000:]
    dtype, ok, kv = run.stdout.split()
    assert dtype == "float32" and ok == "True"
    kv64, _ = scaling.full_throttle_kv_rpm_per_V(MOTOR, 0.69, 22.2, 4522.7, 0.8394)
    assert float(kv) == pytest.approx(float(kv64), rel=1e-5)


def _all_laws(x):
    """Every law as one vector function of its inputs (for gradients and transforms)."""
    T, kv, P, R, tc, F, L, n = (x[i] for i in range(8))
    kt = scaling.kt_from_kv(kv)
    sm = scaling.scaled_motor(MOTOR, T, kv)
    chord = jnp.array([0.12, 0.1, 0.08])
    w = jnp.array([0.3, 0.3, 0.25])
    blade = scaling.BladeMassModel(thickness_ratio=tc)
    shell = scaling.BladeMassModel(skin_thickness_m=tc * 0.01)
    shaft, rpm = 150.0 * T, 4000.0 + kv
    power, _ = electrical_power_W(sm.circuit, shaft, 10.0, rpm, 40.0)
    return jnp.stack(
        [
            MOTOR.mass_kg(T),
            MOTOR.resistance_ohm(T, kt),
            MOTOR.no_load_current_A(T, kt),
            MOTOR.max_torque_Nm(T),
            power,
            sm.torque_ratio(shaft, rpm),
            scaling.matched_kv_rpm_per_V(P / 100.0, 5000.0 + kv, 1.2),
            ESC.mass_kg(P),
            blade.blade_mass_kg(R, chord, w),
            shell.blade_mass_kg(R, chord, w),
            FRAME.arms_mass_kg(F, L, n),
            FRAME.frame_mass_kg(F, L, n),
            scaling.arm_length_m(R, n, 0.1),
            scaling.rotor_spacing_margin_m(L, R, n, 0.1),
        ]
    )


X0 = np.array([0.8, 420.0, 900.0, 0.25, 0.12, 35.0, 0.45, 4.0])
_JAC = jax.jit(jax.jacrev(_all_laws))
_JIT = jax.jit(_all_laws)


def test_gradients_match_central_differences():
    J = np.asarray(_JAC(jnp.asarray(X0)))
    for i in range(len(X0)):
        h = 1e-6 * abs(X0[i])
        up, dn = X0.copy(), X0.copy()
        up[i] += h
        dn[i] -= h
        fd = (np.asarray(_all_laws(jnp.asarray(up))) - np.asarray(_all_laws(jnp.asarray(dn)))) / (
            2 * h
        )
        scale = np.maximum(np.abs(np.asarray(_all_laws(jnp.asarray(X0)))) / abs(X0[i]), 1e-12)
        np.testing.assert_allclose(
            J[:, i], fd, rtol=1e-6, atol=1e-7 * scale.max(), err_msg=f"input {i}"
        )
    assert np.any(J != 0, axis=0).all()  # every input moves some law


def test_jit_vmap_plain_agree():
    xs = X0[None, :] * np.array([[1.0], [1.3], [0.7]])
    plain = np.stack([np.asarray(_all_laws(jnp.asarray(x))) for x in xs])
    np.testing.assert_allclose(np.asarray(jax.vmap(_JIT)(jnp.asarray(xs))), plain, rtol=1e-13)
    np.testing.assert_allclose(np.asarray(_JIT(jnp.asarray(xs[1]))), plain[1], rtol=1e-13)
    assert np.all(np.isfinite(plain))


def test_reader_errors_name_file_and_line(tmp_path):
    src = (cf.CATALOGUE_DIR / "esc_droneapp.csv").read_text().splitlines()
    parts = src[3].split(";")
    parts[2] = "heavy"
    src[3] = ";".join(parts)
    bad = tmp_path / "esc.csv"
    bad.write_text("\n".join(src) + "\n")
    with pytest.raises(cf.CatalogueFileError, match=r"esc\.csv:4: column 'm\[g\]'"):
        cf.read_escs(bad)
    motors = (cf.CATALOGUE_DIR / "motors_droneapp.csv").read_text().splitlines()
    motors[5] = motors[5].replace(";", ";-", 6).replace(";-", ";", 5)  # a negative value
    badm = tmp_path / "m.csv"
    badm.write_text("\n".join(motors) + "\n")
    with pytest.raises(cf.CatalogueFileError, match=r"m\.csv:6: column .* must be finite and > 0"):
        cf.read_droneapp_motors(badm)
