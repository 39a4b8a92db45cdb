"""The models bundle a case is made of, and the propulsion chain it implies."""

from __future__ import annotations

import equinox as eqx

from stagedrone_jax.aero.bemt import BemtOptions
from stagedrone_jax.aero.powercurve import power_curve
from stagedrone_jax.components.atmosphere import Atmosphere
from stagedrone_jax.components.losses import Losses
from stagedrone_jax.components.motor import AbstractMotor
from stagedrone_jax.components.pack import AbstractPackModel
from stagedrone_jax.components.polar import AbstractPolar
from stagedrone_jax.components.rotor import Rotor
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.vehicle import Propulsion, Vehicle

__all__ = ["Models", "make_propulsion"]


class Models(eqx.Module):
    """Everything a case needs, as PyTrees (rotor, polar, motor, pack, vehicle, air, and the
    loss/hardware options, all off by default)."""

    rotor: Rotor
    polar: AbstractPolar
    atmosphere: Atmosphere
    options: BemtOptions
    vehicle: Vehicle
    motor: AbstractMotor
    pack: AbstractPackModel
    losses: Losses = eqx.field(default_factory=Losses.off)


def make_propulsion(models: Models, n_samples: int = 24, degree: int = 10) -> Propulsion:
    """Power curve over the thrusts a mission needs (half the dry weight to 105 % of take-off)."""
    veh = models.vehicle
    t_lo = 0.5 * veh.dry_mass_kg * G0 / veh.n_rotors
    t_hi = 1.05 * veh.takeoff_mass_kg * G0 / veh.n_rotors
    curve = power_curve(
        models.rotor,
        models.polar,
        t_lo,
        t_hi,
        models.atmosphere,
        models.options,
        n_samples=n_samples,
        degree=degree,
        check=False,  # the bounds follow from the vehicle; no host callback in case programs
    )
    return Propulsion(curve=curve, motor=models.motor, pack=models.pack, losses=models.losses)
