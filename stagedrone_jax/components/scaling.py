"""Component scaling laws: parts whose mass and ratings follow the design.

Each law is an ``eqx.Module`` of arrays (designs vmap and differentiate through it) with its
reference values fitted to public catalogues by ``scripts/fit_scaling.py`` and shipped in
``stagedrone_jax/data/catalogues/scaling_fits.json`` (loaded by the ``default()`` constructors;
docs/scaling.md gives the fits, their scatter and the figures). Every law has an ``in_range``
method: True where an input lies inside the span of the catalogue the law was checked on, so a
caller can flag extrapolation (a number outside the span is still computed, never NaN).

Laws and sources:

* :class:`MotorScalingLaw` - brushless motor mass, winding resistance, no-load current and
  maximum torque vs the nominal (continuous) torque rating and the torque constant, the scaling
  laws of M. Budinger, A. Reysset, A. Ochotorena, S. Delbecq, "Scaling laws and similarity models
  for the preliminary design of multirotor drones", Aerospace Science and Technology 98 (2020)
  105658 (as coded in SizingLab's droneapp and FAST-UAV sizing codes):
  M = M_ref (T/T_ref)^(3/3.5), R = R_ref (T/T_ref)^(-5/3.5) (Kt/Kt_ref)^2,
  I0 = Tf/Kt with the friction torque Tf = Tf_ref (T/T_ref)^(3/3.5), i.e.
  I0 = I0_ref (T/T_ref)^(3/3.5) (Kt/Kt_ref)^-1, and T_max = T_max_ref (T/T_ref).
  :func:`scaled_motor` turns a rating and a Kv into the package's
  :class:`~stagedrone_jax.components.motor.CircuitMotor`; :func:`matched_kv_rpm_per_V` picks the
  winding for a pack voltage and a required rotor speed.
* :class:`EscScalingLaw` - ESC mass proportional to its rated power (Budinger et al. 2020; the
  droneapp notebook ``05_ScalingLawsESC``: M = M_ref P / P_ref).
* :class:`BladeMassModel` - blade mass from the planform (radius, chord distribution, blade
  count), a section thickness ratio and a material density: a solid NACA 4-digit section of area
  0.685 t c (the integral of the NACA 4-digit thickness form, Abbott & von Doenhoff, "Theory of
  Wing Sections", 1959, sec. 6.4) or a thin shell of skin thickness t_s (area 2 c t_s).
* :class:`FrameModel` and :func:`arm_length_m` / :func:`rotor_spacing_margin_m` - arms as hollow
  tubes sized for the bending moment of the maximum thrust at the arm root, and a body mass
  proportional to the arms mass (FAST-UAV ``structures_multirotor``; Budinger et al. 2020), with
  the arm length from the rotor radius and count by the no-overlap rule.

Units are in the names: torque [N m], torque constant Kt [N m/A], Kv [rpm/V], resistance [ohm],
current [A], power [W], lengths [m], masses [kg], thrust [N], stress [Pa].
"""

from __future__ import annotations

import functools
import json
import math
import pathlib

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from stagedrone_jax._resources import DATA_DIR
from stagedrone_jax.components.motor import CircuitMotor
from stagedrone_jax.components.rotor import Rotor
from stagedrone_jax.numerics.units import RPM_TO_RAD_S
from stagedrone_jax.numerics.units import as_float as _f

__all__ = [
    "FITS_PATH",
    "NACA4_AREA_COEFF",
    "BladeMassModel",
    "EscScalingLaw",
    "FrameModel",
    "MotorScalingLaw",
    "ScaledMotor",
    "arm_length_m",
    "kt_from_kv",
    "kv_from_kt",
    "load_fits",
    "matched_kv_rpm_per_V",
    "rotor_spacing_margin_m",
    "rotors_fit",
    "scaled_motor",
]

#: the fitted reference values written by scripts/fit_scaling.py
FITS_PATH = DATA_DIR / "catalogues" / "scaling_fits.json"

#: area of a NACA 4-digit section / (t c): 10 (0.2969 2/3 - 0.1260/2 - 0.3516/3 + 0.2843/4
#: - 0.1015/5) = 0.68508 (Abbott & von Doenhoff 1959, eq. 6.2 integrated over the chord)
NACA4_AREA_COEFF = 10.0 * (
    0.2969 * 2.0 / 3.0 - 0.1260 / 2.0 - 0.3516 / 3.0 + 0.2843 / 4.0 - 0.1015 / 5.0
)


@functools.lru_cache(maxsize=4)
def _read_fits(path: str) -> dict:
    p = pathlib.Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ValueError(
            f"{p}: cannot read the scaling-law fits ({e}); run scripts/fit_scaling.py"
        ) from e


def load_fits(path=None) -> dict:
    """The fitted reference values (``scaling_fits.json``, read once and cached)."""
    return _read_fits(str(path or FITS_PATH))


def _field():
    return eqx.field(converter=_f)


def _within(x, lo, hi) -> Array:
    x = _f(x)
    return (x >= lo) & (x <= hi)


def kt_from_kv(kv_rpm_per_V) -> Array:
    """Torque constant Kt [N m/A] = 1 / Kv_SI of a speed constant Kv [rpm/V] (ideal machine)."""
    return 1.0 / (_f(kv_rpm_per_V) * RPM_TO_RAD_S)


def kv_from_kt(kt_NmA) -> Array:
    """Speed constant Kv [rpm/V] of a torque constant Kt [N m/A]."""
    return 1.0 / (_f(kt_NmA) * RPM_TO_RAD_S)


# --------------------------------------------------------------------------------------- motor


class MotorScalingLaw(eqx.Module):
    """Brushless motor characteristics vs nominal torque T [N m] and torque constant Kt [N m/A].

    Budinger et al., Aerosp. Sci. Technol. 98 (2020) 105658 (sec. on motors; the same laws in
    FAST-UAV ``motor/estimation/models.py`` and the droneapp notebooks): for geometrically similar
    motors at the same heat-flux limit the continuous torque grows as l^3.5 with the size l, the
    mass as l^3, the friction/iron torque as l^3 and the winding resistance (at a given Kt) as
    l^-5 Kt^2, so

    * mass ``M = mass_ref (T/T_ref)^mass_exp``, theory exponent 3/3.5;
    * resistance ``R = R_ref (T/T_ref)^a (Kt/Kt_ref)^b``, theory a = -5/3.5, b = 2;
    * no-load current ``I0 = I0_ref (T/T_ref)^c (Kt/Kt_ref)^d``, theory c = 3/3.5, d = -1
      (I0 = friction torque / Kt);
    * maximum (peak) torque ``T_max = T_max_ref (T/T_ref)^e``, theory e = 1.

    The exponents are fields (the theory values by default; ``scaling_fits.json`` also holds
    the free-exponent fits as a check) and the reference values are fitted to the drone
    outrunner motors of the droneapp and KDE catalogues (docs/scaling.md). Validity: the
    catalogue span ``torque_min_Nm..torque_max_Nm``, ``kt_min_NmA..kt_max_NmA``
    (:meth:`in_range`).
    """

    torque_ref_Nm: Array = _field()
    kt_ref_NmA: Array = _field()
    mass_ref_kg: Array = _field()
    resistance_ref_ohm: Array = _field()
    no_load_current_ref_A: Array = _field()
    max_torque_ref_Nm: Array = _field()
    mass_exp: Array = eqx.field(default=3.0 / 3.5, converter=_f)
    resistance_torque_exp: Array = eqx.field(default=-5.0 / 3.5, converter=_f)
    resistance_kt_exp: Array = eqx.field(default=2.0, converter=_f)
    current_torque_exp: Array = eqx.field(default=3.0 / 3.5, converter=_f)
    current_kt_exp: Array = eqx.field(default=-1.0, converter=_f)
    max_torque_exp: Array = eqx.field(default=1.0, converter=_f)
    torque_min_Nm: Array = eqx.field(default=0.0, converter=_f)
    torque_max_Nm: Array = eqx.field(default=math.inf, converter=_f)
    kt_min_NmA: Array = eqx.field(default=0.0, converter=_f)
    kt_max_NmA: Array = eqx.field(default=math.inf, converter=_f)

    @staticmethod
    def budinger2020() -> MotorScalingLaw:
        """The published reference motor (droneapp / FAST-UAV inputs, an AXI 5325/16 class
        motor): T_ref 2.32 N m, M_ref 0.575 kg, R_ref 0.03 ohm, Kt_ref 0.03 N m/A, friction
        torque 0.03 N m (I0_ref = 1 A), T_max_ref = 85/70 T_ref. No validity span recorded."""
        return MotorScalingLaw(
            torque_ref_Nm=2.32,
            kt_ref_NmA=0.03,
            mass_ref_kg=0.575,
            resistance_ref_ohm=0.03,
            no_load_current_ref_A=0.03 / 0.03,
            max_torque_ref_Nm=85.0 / 70.0 * 2.32,
        )

    @staticmethod
    def default(fits: dict | None = None) -> MotorScalingLaw:
        """The law with the theory exponents and the reference values fitted to the catalogues
        (``scaling_fits.json``, key ``motor``)."""
        m = (fits or load_fits())["motor"]
        ref = m["reference"]
        return MotorScalingLaw(
            torque_ref_Nm=ref["torque_ref_Nm"],
            kt_ref_NmA=ref["kt_ref_NmA"],
            mass_ref_kg=ref["mass_ref_kg"],
            resistance_ref_ohm=ref["resistance_ref_ohm"],
            no_load_current_ref_A=ref["no_load_current_ref_A"],
            max_torque_ref_Nm=ref["max_torque_ref_Nm"],
            torque_min_Nm=m["validity"]["torque_Nm"][0],
            torque_max_Nm=m["validity"]["torque_Nm"][1],
            kt_min_NmA=m["validity"]["kt_NmA"][0],
            kt_max_NmA=m["validity"]["kt_NmA"][1],
        )

    def _t(self, torque_nom_Nm):
        return _f(torque_nom_Nm) / self.torque_ref_Nm

    def _k(self, kt_NmA):
        return _f(kt_NmA) / self.kt_ref_NmA

    def mass_kg(self, torque_nom_Nm) -> Array:
        """Motor mass [kg] at nominal torque ``torque_nom_Nm`` [N m]."""
        return self.mass_ref_kg * self._t(torque_nom_Nm) ** self.mass_exp

    def resistance_ohm(self, torque_nom_Nm, kt_NmA) -> Array:
        """Winding resistance [ohm] at nominal torque [N m] and torque constant [N m/A]."""
        return (
            self.resistance_ref_ohm
            * self._t(torque_nom_Nm) ** self.resistance_torque_exp
            * self._k(kt_NmA) ** self.resistance_kt_exp
        )

    def no_load_current_A(self, torque_nom_Nm, kt_NmA) -> Array:
        """No-load current [A] at nominal torque [N m] and torque constant [N m/A]."""
        return (
            self.no_load_current_ref_A
            * self._t(torque_nom_Nm) ** self.current_torque_exp
            * self._k(kt_NmA) ** self.current_kt_exp
        )

    def max_torque_Nm(self, torque_nom_Nm) -> Array:
        """Maximum (peak) torque [N m] of a motor of nominal torque ``torque_nom_Nm``."""
        return self.max_torque_ref_Nm * self._t(torque_nom_Nm) ** self.max_torque_exp

    def in_range(self, torque_nom_Nm, kt_NmA=None) -> Array:
        """True where the rating (and Kt, if given) lies inside the fitted catalogue's span."""
        ok = _within(torque_nom_Nm, self.torque_min_Nm, self.torque_max_Nm)
        if kt_NmA is not None:
            ok = ok & _within(kt_NmA, self.kt_min_NmA, self.kt_max_NmA)
        return ok


class ScaledMotor(eqx.Module):
    """A motor sized by :class:`MotorScalingLaw`: its circuit model, mass and torque limit.

    Attributes:
        circuit: the package's :class:`~stagedrone_jax.components.motor.CircuitMotor` (Kv, R, I0;
            ``max_current_A`` = the motor current at the maximum torque, T_max Kv_SI + I0).
        mass_kg: motor mass [kg].
        torque_nom_Nm, max_torque_Nm: nominal and maximum torque [N m].
        in_range: True where rating and Kt lie inside the catalogue span of the law.
    """

    circuit: CircuitMotor
    mass_kg: Array
    torque_nom_Nm: Array
    max_torque_Nm: Array
    in_range: Array

    def torque_Nm(self, shaft_power_W, rpm) -> Array:
        """Shaft torque [N m] at shaft power [W] and speed [rpm] (0 where not turning)."""
        omega = _f(rpm) * RPM_TO_RAD_S
        turning = omega > 0
        return jnp.where(turning, _f(shaft_power_W) / jnp.where(turning, omega, 1.0), 0.0)

    def torque_ratio(self, shaft_power_W, rpm, nominal: bool = False) -> Array:
        """Shaft torque / maximum torque (``nominal``: / nominal torque); <= 1 is within the
        rating (a constraint for the optimiser)."""
        limit = self.torque_nom_Nm if nominal else self.max_torque_Nm
        return self.torque_Nm(shaft_power_W, rpm) / limit


def scaled_motor(law: MotorScalingLaw, torque_nom_Nm, kv_rpm_per_V) -> ScaledMotor:
    """The circuit motor of nominal torque ``torque_nom_Nm`` [N m] wound for ``kv_rpm_per_V``.

    Kt = 1 / (Kv 2 pi / 60); R and I0 from ``law`` at (T_nom, Kt). The returned
    :class:`ScaledMotor` holds a :class:`~stagedrone_jax.components.motor.CircuitMotor` that the
    staging code uses unchanged (its ``max_current_A`` is the motor current at T_max; note that
    :func:`~stagedrone_jax.components.motor.limits_exceeded` compares it with the battery-side
    current P/V, which is at most the motor current, so use :meth:`ScaledMotor.torque_ratio` for
    the torque limit itself).
    """
    kt = kt_from_kv(kv_rpm_per_V)
    R = law.resistance_ohm(torque_nom_Nm, kt)
    i0 = law.no_load_current_A(torque_nom_Nm, kt)
    tmax = law.max_torque_Nm(torque_nom_Nm)
    circuit = CircuitMotor(
        kv_rpm_per_V=_f(kv_rpm_per_V),
        resistance_ohm=R,
        no_load_current_A=i0,
        max_current_A=tmax / kt + i0,
    )
    return ScaledMotor(
        circuit=circuit,
        mass_kg=law.mass_kg(torque_nom_Nm),
        torque_nom_Nm=_f(torque_nom_Nm),
        max_torque_Nm=tmax,
        in_range=law.in_range(torque_nom_Nm, kt),
    )


def full_throttle_kv_rpm_per_V(
    law: MotorScalingLaw, torque_nom_Nm, voltage_V, rpm, torque_Nm, n_newton: int = 8
) -> tuple[Array, Array]:
    """Kv [rpm/V] with which a motor of ``law`` and nominal torque ``torque_nom_Nm`` delivers
    ``torque_Nm`` [N m] at ``rpm`` with the whole ``voltage_V`` [V] across it (full throttle).

    The first-order DC circuit, :meth:`CircuitMotor.voltage_for_torque_V
    <stagedrone_jax.components.motor.CircuitMotor.voltage_for_torque_V>` of the motor wound for
    Kt: V = omega Kt + R(Kt) (Q / Kt + I0(Kt)),
    with R and I0 from the law at (T_nom, Kt). The back-EMF term grows with Kt, the I R term
    too (R ~ Kt^2, I0 ~ 1/Kt for the theory exponents: then the right side is linear in Kt), so
    the root is unique; Newton from the no-load guess V / omega, 8 steps (one for the theory
    exponents). Differentiated by one Newton step from the stopped root (the implicit-function
    derivative, exact at convergence). Returns (Kv, converged): the circuit equation holds to
    1e-9 of V (64 eps in float32). A fixed no-load margin (:func:`matched_kv_rpm_per_V`)
    cannot guarantee this: the I R drop of a small motor at its peak torque can exceed the
    margin, and the sized motor then does not reach the thrust it was sized for.
    """
    volts = _f(voltage_V)
    omega = _f(rpm) * RPM_TO_RAD_S

    def residual_V(kt):
        motor = CircuitMotor(
            kv_rpm_per_V=kv_from_kt(kt),
            resistance_ohm=law.resistance_ohm(torque_nom_Nm, kt),
            no_load_current_A=law.no_load_current_A(torque_nom_Nm, kt),
        )
        return motor.voltage_for_torque_V(torque_Nm, rpm) - volts

    kt = jax.lax.stop_gradient(volts / omega)
    for _ in range(n_newton):
        f, df = jax.jvp(residual_V, (kt,), (jnp.ones_like(kt),))
        kt = jnp.maximum(kt - f / df, 1e-3 * jax.lax.stop_gradient(volts / omega))
        kt = jax.lax.stop_gradient(kt)
    f, df = jax.jvp(residual_V, (kt,), (jnp.ones_like(kt),))
    kt_root = kt - f / jax.lax.stop_gradient(df)  # value: one more step; gradient: -f_theta / f'
    # the residual's terms are of the size of V: their rounding (64 eps, 8e-6 in float32) is
    # the floor of any tolerance
    rtol = max(1e-9, 64.0 * float(jnp.finfo(jnp.result_type(kt_root)).eps))
    converged = jnp.abs(residual_V(jax.lax.stop_gradient(kt_root))) <= rtol * volts
    return kv_from_kt(kt_root), converged


def matched_kv_rpm_per_V(voltage_V, rpm_required, speed_margin=1.2) -> Array:
    """Kv [rpm/V] matched to a pack voltage and the highest rotor speed the design needs.

    Rule: the no-load speed at full throttle, Kv V, equals the highest required rotor speed
    times ``speed_margin`` (>= 1): Kv = rpm_required * speed_margin / voltage_V. The margin is
    the headroom for the I R drop and the ESC: at ``rpm_required`` the back-EMF is
    V / speed_margin, so the circuit can drive a current up to V (1 - 1/speed_margin) / R
    there. 1.2 is a design choice (not from the sources); the terminal-voltage flag of
    :class:`~stagedrone_jax.components.motor.CircuitMotor` says where it is too small.
    """
    return _f(rpm_required) * _f(speed_margin) / _f(voltage_V)


# ----------------------------------------------------------------------------------------- ESC


class EscScalingLaw(eqx.Module):
    """ESC mass [kg] vs its rated (maximum input) power [W]: ``M = mass_ref (P/P_ref)^mass_exp``.

    Budinger et al. 2020 and the droneapp notebook ``05_ScalingLawsESC`` take the mass
    proportional to the rated power (theory exponent 1; reference Turnigy K-Force 70HV,
    0.115 kg at 3108 W); the reference here is fitted to the 74-ESC droneapp catalogue at that
    exponent (docs/scaling.md; the free-exponent fit is in ``scaling_fits.json``). Rate the ESC
    at the motor's maximum electrical power (or pack voltage x maximum current). Validity: the
    catalogue span ``power_min_W..power_max_W``.
    """

    power_ref_W: Array = _field()
    mass_ref_kg: Array = _field()
    mass_exp: Array = eqx.field(default=1.0, converter=_f)
    power_min_W: Array = eqx.field(default=0.0, converter=_f)
    power_max_W: Array = eqx.field(default=math.inf, converter=_f)

    @staticmethod
    def budinger2020() -> EscScalingLaw:
        """The published reference: 0.115 kg at 3108 W, linear."""
        return EscScalingLaw(power_ref_W=3108.0, mass_ref_kg=0.115)

    @staticmethod
    def default(fits: dict | None = None) -> EscScalingLaw:
        """Theory exponent with the reference fitted to the catalogue (key ``esc``)."""
        e = (fits or load_fits())["esc"]
        return EscScalingLaw(
            power_ref_W=e["reference"]["power_ref_W"],
            mass_ref_kg=e["reference"]["mass_ref_kg"],
            power_min_W=e["validity"]["power_W"][0],
            power_max_W=e["validity"]["power_W"][1],
        )

    def mass_kg(self, power_W) -> Array:
        """ESC mass [kg] at rated power ``power_W`` [W]."""
        return self.mass_ref_kg * (_f(power_W) / self.power_ref_W) ** self.mass_exp

    def in_range(self, power_W) -> Array:
        """True where ``power_W`` lies inside the catalogue's span."""
        return _within(power_W, self.power_min_W, self.power_max_W)


# --------------------------------------------------------------------------------------- blade


class BladeMassModel(eqx.Module):
    """Blade mass from the planform, a section thickness ratio and a material density.

    Per blade, m = density * integral_{r0}^{R} A(r) dr with the section area A
    * solid (``skin_thickness_m`` = 0): A = k (t/c) c^2, k = :data:`NACA4_AREA_COEFF` = 0.685,
      the area of a NACA 4-digit section (Abbott & von Doenhoff 1959, sec. 6.4);
    * shell (``skin_thickness_m`` > 0): A = 2 c t_s, a thin skin over both surfaces (perimeter
      taken as 2 c, which underestimates a 12 %-thick section's perimeter by about 2 %), capped
      at the solid area.
    The hub is not included. With the rotor's stations, integral c^2 dr = R^3 sum w (c/R)^2.

    Check (docs/scaling.md): 105 APC thin-electric / multirotor propellers (mass vs diameter,
    APC product data via droneapp); the default ``thickness_ratio`` is the effective value that
    makes the solid model at ``density_kg_m3`` match them on the UIUC-measured APC 4.2x4
    planform. The data scale as D^2.35, not the D^3 of a fixed planform and thickness, so the
    law is only as good as the planform and t/c given to it. Validity: the APC radius span
    ``radius_min_m..radius_max_m``.
    """

    density_kg_m3: Array = eqx.field(default=1400.0, converter=_f)
    thickness_ratio: Array = eqx.field(default=0.12, converter=_f)
    skin_thickness_m: Array = eqx.field(default=0.0, converter=_f)
    area_coeff: Array = eqx.field(default=NACA4_AREA_COEFF, converter=_f)
    radius_min_m: Array = eqx.field(default=0.0, converter=_f)
    radius_max_m: Array = eqx.field(default=math.inf, converter=_f)

    @staticmethod
    def default(fits: dict | None = None) -> BladeMassModel:
        """Solid section, density and effective thickness ratio of the APC check (key
        ``blade``)."""
        b = (fits or load_fits())["blade"]
        return BladeMassModel(
            density_kg_m3=b["reference"]["density_kg_m3"],
            thickness_ratio=b["reference"]["thickness_ratio"],
            radius_min_m=b["validity"]["radius_m"][0],
            radius_max_m=b["validity"]["radius_m"][1],
        )

    def blade_mass_kg(self, radius_m, chord_R, weight_R) -> Array:
        """Mass [kg] of one blade of tip radius ``radius_m`` [m] with chord ``chord_R`` (c/R)
        at stations of radial quadrature weights ``weight_R`` (in r/R; e.g. a Rotor's)."""
        R = _f(radius_m)
        c = _f(chord_R) * R  # vmap over designs for batches
        solid = self.area_coeff * self.thickness_ratio * c**2
        shell = jnp.minimum(2.0 * c * self.skin_thickness_m, solid)
        area = jnp.where(self.skin_thickness_m > 0, shell, solid)
        return self.density_kg_m3 * R * jnp.sum(_f(weight_R) * area, axis=-1)

    def rotor_mass_kg(self, rotor: Rotor) -> Array:
        """Mass [kg] of all blades of ``rotor`` (blade count x :meth:`blade_mass_kg`)."""
        return rotor.n_blades * self.blade_mass_kg(rotor.radius_m, rotor.chord_R, rotor.weight_R)

    def in_range(self, radius_m) -> Array:
        """True where ``radius_m`` lies inside the checked propeller span."""
        return _within(radius_m, self.radius_min_m, self.radius_max_m)


# --------------------------------------------------------------------------------- arms, frame


def arm_length_m(rotor_radius_m, n_arms, clearance=0.1) -> Array:
    """Shortest arm (hub centre to rotor axis) [m] at which ``n_arms`` rotors of radius
    ``rotor_radius_m`` [m] on a circle do not overlap, with a relative ``clearance``.

    Neighbouring rotor axes at distance L from the centre are 2 L sin(pi/n) apart; the discs
    clear each other when that is at least 2 R (1 + clearance), so
    L = R (1 + clearance) / sin(pi / n). With ``clearance`` = 0 this is FAST-UAV's arm length
    (``geometry_multirotor.ArmsGeometry``, "minimum volume allocation").
    """
    return _f(rotor_radius_m) * (1.0 + _f(clearance)) / jnp.sin(jnp.pi / _f(n_arms))


def rotor_spacing_margin_m(arm_length_m, rotor_radius_m, n_arms, clearance=0.1) -> Array:
    """Gap [m] left between neighbouring rotor discs beyond the clearance:
    L sin(pi/n) - R (1 + clearance) (half the tip-to-tip gap). >= 0 means the rotors fit; smooth,
    so usable as an inequality constraint."""
    return _f(arm_length_m) * jnp.sin(jnp.pi / _f(n_arms)) - _f(rotor_radius_m) * (
        1.0 + _f(clearance)
    )


def rotors_fit(arm_length_m, rotor_radius_m, n_arms, clearance=0.1) -> Array:
    """True where the rotors do not overlap (:func:`rotor_spacing_margin_m` >= 0)."""
    return rotor_spacing_margin_m(arm_length_m, rotor_radius_m, n_arms, clearance) >= -1e-12


class FrameModel(eqx.Module):
    """Arms (hollow tubes sized in bending) and body mass.

    Arms (FAST-UAV ``structures_multirotor.ArmsWeight``; Budinger et al. 2020): each arm is a
    cantilever tube loaded by the maximum thrust F of the rotors it carries at its tip; the
    root bending stress 32 F L D_out / (pi (D_out^4 - D_in^4)) equals ``max_stress_Pa`` at
    D_out = (32 F L / (pi sigma (1 - k^4)))^(1/3), k = D_in / D_out = ``diameter_ratio``;
    mass = n_arms rho pi/4 D_out^2 (1 - k^2) L.
    Body: ``body_mass = body_mass_ref_kg (arms_mass / arms_mass_ref_kg)`` (FAST-UAV
    ``BodyWeight``). Defaults: rho 1700 kg/m^3 and sigma = 280 MPa / 4 (a safety factor of 4) from
    the droneapp sizing notebooks (``12-Multicopter_Validator_eCalc``), whose reference quad
    has 0.14 kg of arms and a 0.347 kg body (its total mass counts both). k = 0.9 is a design
    choice. The body law has no catalogue behind it:
    :meth:`in_range` only says whether the arms mass lies between the two reference frames the
    sizing codes use (0.14 kg, droneapp quad; 1.338 kg, FAST-UAV DJI M600 inputs).
    """

    arm_density_kg_m3: Array = eqx.field(default=1700.0, converter=_f)
    max_stress_Pa: Array = eqx.field(default=280e6 / 4.0, converter=_f)
    diameter_ratio: Array = eqx.field(default=0.9, converter=_f)
    arms_mass_ref_kg: Array = eqx.field(default=0.14, converter=_f)
    body_mass_ref_kg: Array = eqx.field(default=0.347, converter=_f)
    arms_mass_min_kg: Array = eqx.field(default=0.14, converter=_f)
    arms_mass_max_kg: Array = eqx.field(default=1.338, converter=_f)

    def arm_outer_diameter_m(self, thrust_max_N, arm_length_m) -> Array:
        """Outer tube diameter [m] for the maximum thrust per arm [N] at arm length [m]."""
        k4 = self.diameter_ratio**4
        return (
            32.0 * _f(thrust_max_N) * _f(arm_length_m) / (jnp.pi * self.max_stress_Pa * (1.0 - k4))
        ) ** (1.0 / 3.0)

    def arms_mass_kg(self, thrust_max_N, arm_length_m, n_arms) -> Array:
        """Mass [kg] of ``n_arms`` arms, each carrying ``thrust_max_N`` [N] at ``arm_length_m``."""
        d = self.arm_outer_diameter_m(thrust_max_N, arm_length_m)
        area = jnp.pi / 4.0 * d**2 * (1.0 - self.diameter_ratio**2)
        return _f(n_arms) * self.arm_density_kg_m3 * area * _f(arm_length_m)

    def body_mass_kg(self, arms_mass_kg) -> Array:
        """Body (centre frame) mass [kg] scaled with the arms mass [kg]."""
        return self.body_mass_ref_kg * _f(arms_mass_kg) / self.arms_mass_ref_kg

    def frame_mass_kg(self, thrust_max_N, arm_length_m, n_arms) -> Array:
        """Arms + body mass [kg]."""
        arms = self.arms_mass_kg(thrust_max_N, arm_length_m, n_arms)
        return arms + self.body_mass_kg(arms)

    def in_range(self, arms_mass_kg) -> Array:
        """True where the arms mass lies between the two reference frames (see class doc)."""
        return _within(arms_mass_kg, self.arms_mass_min_kg, self.arms_mass_max_kg)
