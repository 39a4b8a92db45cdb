"""Propulsion and frame parts sized for a vehicle's maximum take-off mass (issue 14 item 2).

A designer picks motors, ESCs and a frame for the heaviest configuration the vehicle flies, with
a control margin: at full throttle the rotors must lift ``thrust_to_weight`` times the maximum
take-off weight (2 is the usual multirotor rule: the margin that lets the attitude controller
work at the heaviest weight). From that one operating point:

* the rotor's BEMT gives the torque and speed at full thrust (``aero.bemt.hover_at_thrust``);
* the motor's maximum torque equals that torque, which fixes its nominal rating through the
  scaling law (Budinger et al. 2020; :class:`~stagedrone_jax.components.scaling.MotorScalingLaw`),
  and its winding (Kv) is the one with which the whole pack voltage drives that torque at that
  speed, I R drop included, so the motor reaches the thrust it is sized for at full throttle
  (:func:`~stagedrone_jax.components.scaling.full_throttle_kv_rpm_per_V`); the result is the
  package's circuit motor, so the sweep's electrical power then follows the rotor's actual
  torque and speed;
* the ESC is rated for the motor's electrical power there;
* the blades follow the rotor planform (:class:`~stagedrone_jax.components.scaling.BladeMassModel`);
* the arms are as long as the no-overlap rule asks and sized in bending for the full thrust, the
  body scales with them (:class:`~stagedrone_jax.components.scaling.FrameModel`).

Everything is pure JAX and differentiable (the thrust solve implicitly), so a dry mass built from
these parts can enter a closure or a co-design. Each law's validity flag is carried along.
"""

from __future__ import annotations

import equinox as eqx
from jax import Array

from stagedrone_jax.aero.bemt import BemtOptions, hover_at_thrust
from stagedrone_jax.components.atmosphere import Atmosphere
from stagedrone_jax.components.polar import AbstractPolar
from stagedrone_jax.components.rotor import Rotor
from stagedrone_jax.components.scaling import (
    BladeMassModel,
    EscScalingLaw,
    FrameModel,
    MotorScalingLaw,
    ScaledMotor,
    arm_length_m,
    full_throttle_kv_rpm_per_V,
    rotor_spacing_margin_m,
    scaled_motor,
)
from stagedrone_jax.numerics.units import G0, as_float

__all__ = ["PartsModel", "SizedParts", "size_parts"]


class PartsModel(eqx.Module):
    """The laws and design rules that size the parts.

    Attributes:
        motor_law, esc_law, blades, frame: the scaling laws (fitted defaults:
            :meth:`PartsModel.default`).
        thrust_to_weight: full-throttle thrust / weight at the maximum take-off mass [-].
        clearance: relative gap between neighbouring rotor discs [-].
    """

    motor_law: MotorScalingLaw
    esc_law: EscScalingLaw
    blades: BladeMassModel
    frame: FrameModel
    thrust_to_weight: Array = eqx.field(default=2.0, converter=as_float)
    clearance: Array = eqx.field(default=0.1, converter=as_float)

    @staticmethod
    def default(**rules) -> PartsModel:
        """The catalogue-fitted laws (docs/scaling.md) with the rules given as keywords."""
        return PartsModel(
            MotorScalingLaw.default(),
            EscScalingLaw.default(),
            BladeMassModel.default(),
            FrameModel(),
            **rules,
        )


class SizedParts(eqx.Module):
    """Parts of one vehicle (masses for the whole vehicle unless named per rotor)."""

    motor: ScaledMotor  # one motor; ``motor.circuit`` is the model the sweep uses
    thrust_max_N: Array  # per rotor, at full throttle
    torque_max_Nm: Array  # per rotor, at full throttle
    rpm_max: Array
    esc_power_W: Array  # rating of one ESC
    motors_kg: Array
    escs_kg: Array
    blades_kg: Array
    frame_kg: Array
    arm_length_m: Array
    spacing_margin_m: Array  # >= 0: the rotors fit on the frame
    rotor_status: Array  # RotorStatus of the full-thrust solve (0 = solved)
    winding_converged: Array  # the full-throttle winding equation holds (Kv solve converged)
    motor_in_range: Array
    esc_in_range: Array
    blades_in_range: Array
    frame_in_range: Array

    @property
    def propulsion_kg(self) -> Array:
        """Motors, ESCs and blades [kg]."""
        return self.motors_kg + self.escs_kg + self.blades_kg

    @property
    def parts_kg(self) -> Array:
        """Propulsion and frame [kg]: the dry mass less payload and whatever is not modelled."""
        return self.propulsion_kg + self.frame_kg

    def laws_out_of_range(self) -> list[str]:
        """Names of the laws used outside their catalogue span (host-side: concrete flags)."""
        flags = (
            ("motor", self.motor_in_range),
            ("ESC", self.esc_in_range),
            ("blades", self.blades_in_range),
            ("frame", self.frame_in_range),
        )
        return [name for name, ok in flags if not bool(ok)]

    @property
    def all_in_range(self) -> Array:
        """True where every law was used inside the span of its catalogue."""
        return self.motor_in_range & self.esc_in_range & self.blades_in_range & self.frame_in_range


def size_parts(
    parts: PartsModel,
    rotor: Rotor,
    polar: AbstractPolar,
    max_takeoff_mass_kg,
    n_rotors,
    voltage_V,
    atmosphere: Atmosphere | None = None,
    options: BemtOptions | None = None,
) -> SizedParts:
    """Size motors, ESCs, blades and frame for ``max_takeoff_mass_kg`` [kg] on ``n_rotors``
    rotors and a ``voltage_V`` [V] pack (see the module docstring for the rules). Inputs are not
    checked here (callers check at their edge); a rotor that cannot make the full thrust shows in
    ``rotor_status``."""
    n = as_float(n_rotors)
    thrust = parts.thrust_to_weight * as_float(max_takeoff_mass_kg) * G0 / n
    perf = hover_at_thrust(rotor, polar, thrust, atmosphere, options, check=False)
    law = parts.motor_law
    # the motor's peak torque is the full-throttle torque: invert T_max = T_max_ref (T/T_ref)^e
    torque_nom = law.torque_ref_Nm * (perf.torque_Nm / law.max_torque_ref_Nm) ** (
        1.0 / law.max_torque_exp
    )
    kv, wound = full_throttle_kv_rpm_per_V(law, torque_nom, voltage_V, perf.rpm, perf.torque_Nm)
    motor = scaled_motor(law, torque_nom, kv)
    _, _, p_elec = motor.circuit.operating_point(perf.power_W, perf.rpm)
    arm = arm_length_m(rotor.radius_m, n, parts.clearance)
    frame = parts.frame.frame_mass_kg(thrust, arm, n)
    arms = parts.frame.arms_mass_kg(thrust, arm, n)
    return SizedParts(
        motor=motor,
        thrust_max_N=thrust,
        torque_max_Nm=perf.torque_Nm,
        rpm_max=perf.rpm,
        esc_power_W=p_elec,
        motors_kg=n * motor.mass_kg,
        escs_kg=n * parts.esc_law.mass_kg(p_elec),
        blades_kg=n * parts.blades.rotor_mass_kg(rotor),
        frame_kg=frame,
        arm_length_m=arm,
        spacing_margin_m=rotor_spacing_margin_m(arm, rotor.radius_m, n, parts.clearance),
        rotor_status=perf.status,
        winding_converged=wound,
        motor_in_range=motor.in_range,
        esc_in_range=parts.esc_law.in_range(p_elec),
        blades_in_range=parts.blades.in_range(rotor.radius_m),
        frame_in_range=parts.frame.in_range(arms),
    )
