"""What a paper case's calibration absorbs: is each calibrated value inside its physical range,
and what does the case give on realistic inputs (issue 18, "calibrations that say what they
absorb")?

The paper cases calibrate one constant motor+ESC efficiency per vehicle so that a figure the paper
reports (a single-battery endurance, a hover power) comes out exactly (scripts/calibrate_cases.py).
That figure then equals the paper *by construction*, and the efficiency absorbs every other gap to
the paper: the pack fit, the rotor assumptions. This module

* says whether a calibrated efficiency is physical (:func:`efficiency_flag`, against
  :data:`~stagedrone_jax.app.case.MOTOR_EFFICIENCY_PEAK`),
* builds the same case on realistic inputs (:func:`realistic_config`): a physical motor+ESC
  efficiency (:data:`REALISTIC_MOTOR_EFFICIENCY`) and packs of the DJI TB60's specific energy
  (the M300's own pack, :data:`TB60_ENERGY_Wh`, :data:`TB60_MASS_kg`). Only values change (the
  pack model stays a :class:`~stagedrone_jax.components.pack.PackMassModel`, the motor a constant
  efficiency), so the rerun re-executes the case's compiled sweep, it does not compile one,
* gives the energy of one pack of the whole budget under a config's pack model
  (:func:`single_pack_energy_Wh`) for the report's comparison.
"""

from __future__ import annotations

import dataclasses

from stagedrone_jax.app.case import MOTOR_EFFICIENCY_PEAK
from stagedrone_jax.components.losses import REALISTIC as REALISTIC_LOSSES
from stagedrone_jax.components.pack import paper_pack_model
from stagedrone_jax.io.builders import build_losses, build_pack, constant_efficiency
from stagedrone_jax.io.config import Config

__all__ = [
    "M300_MAX_FLIGHT_TIME_MIN",
    "PACK_FIXED_MASS_kg",
    "REALISTIC_CELL_SPECIFIC_ENERGY_Wh_kg",
    "REALISTIC_MOTOR_EFFICIENCY",
    "TB60_ENERGY_Wh",
    "TB60_MASS_kg",
    "TB60_SOURCE",
    "efficiency_flag",
    "realistic_config",
    "single_pack_energy_Wh",
]

#: Where the TB60 and M300 figures come from. DJI's M300 RTK specifications (Intelligent Flight
#: Battery: model TB60, 5935 mAh, 52.8 V, LiPo 12S, 274 Wh, net weight about 1.35 kg; aircraft:
#: 6.3 kg with two TB60, max take-off 9 kg, max flight time 55 min). We could not open DJI's
#: page from here; the figures are as quoted, identically, by public documents that cite it
#: (an energy-model reference sheet "Energy reference platform - DJI Matrice 300 RTK", and a
#: drone catalogue entry "2 x 5935 mAh, 52.8 V, 548 Wh total" citing
#: www.dji.com/support/product/matrice-300). 274 Wh / 5.935 Ah = 46.2 V = 12 x 3.85 V: the energy
#: is at the nominal voltage of 12 high-voltage LiPo cells, 52.8 V = 12 x 4.4 V is their charge
#: voltage.
TB60_SOURCE = (
    "DJI Matrice 300 RTK specifications (www.dji.com/support/product/matrice-300): TB60 pack "
    "5935 mAh, 52.8 V, LiPo 12S, 274 Wh, about 1.35 kg; 55 min max flight time with two TB60"
)
TB60_ENERGY_Wh = 274.0
TB60_MASS_kg = 1.35
#: DJI's max flight time of the M300 RTK, two TB60 and no payload [min] (:data:`TB60_SOURCE`).
M300_MAX_FLIGHT_TIME_MIN = 55.0

#: A physical constant motor+ESC efficiency for the realistic rerun. The 21 KDE Direct drone
#: motors of data/catalogues/kde_cwru reach peak motor efficiencies of 0.82-0.91 by their own
#: circuit constants (median 0.88; :data:`~stagedrone_jax.app.case.MOTOR_EFFICIENCY_PEAK` is the
#: best), and the realistic ESC efficiency is 0.95 (components.losses.REALISTIC_SOURCES: the
#: FAST-UAV default, in the measured 0.91-0.97). Motor+ESC at the motors' peaks: 0.88 x 0.95 =
#: 0.84 (median) to 0.91 x 0.95 = 0.865 (best); a hover point sits at or below the peak, so 0.85
#: is if anything generous (tests/test_calibration_labels.py recomputes the bracket).
REALISTIC_MOTOR_EFFICIENCY = 0.85

#: The per-pack mass that does not scale with capacity [kg], kept from the paper's W6 fit (its
#: intercept, 0.033 kg): in the rerun it is carried (and dropped) with every pack, so a stage costs
#: the same fixed mass as in the paper's model and only the energy per kg changes. Without it a
#: constant-specific-energy pack makes every extra stage free and the best stage count is the
#: largest swept.
PACK_FIXED_MASS_kg = float(paper_pack_model(6).c_kg)

#: Specific energy [Wh/kg] of the capacity-dependent part of a rerun pack, chosen so that a pack of
#: the TB60's mass stores the TB60's energy: 274 Wh / (1.35 - 0.033) kg = 208 Wh/kg (the whole
#: TB60: 274 / 1.35 = 203 Wh/kg).
REALISTIC_CELL_SPECIFIC_ENERGY_Wh_kg = TB60_ENERGY_Wh / (TB60_MASS_kg - PACK_FIXED_MASS_kg)


def efficiency_flag(cfg: Config) -> str | None:
    """A one-line Markdown flag when ``cfg``'s constant motor efficiency is above the physical
    range (:data:`MOTOR_EFFICIENCY_PEAK`); None when it is inside (or the motor is not a constant
    efficiency)."""
    if cfg.motor.model != "constant":
        return None
    eta = constant_efficiency(cfg.motor)
    if eta <= MOTOR_EFFICIENCY_PEAK:
        return None
    return (
        f"**Calibrated value outside its physical range:** motor.efficiency = {eta:g} > "
        f"{MOTOR_EFFICIENCY_PEAK:g}, the best peak efficiency of the 21 KDE drone motors of "
        "data/catalogues/kde_cwru (motor alone; with the 0.95 ESC of the realistic losses, "
        f"{MOTOR_EFFICIENCY_PEAK * REALISTIC_LOSSES['esc_efficiency']:.3f}). No motor reaches it: "
        "the value absorbs another model's error."
    )


def efficiency_range_text(cfg: Config) -> str:
    """One sentence: the case's calibrated efficiency and whether it is inside the physical
    range (the flag of :func:`efficiency_flag` when it is not)."""
    flag = efficiency_flag(cfg)
    if flag is not None:
        return flag
    if cfg.motor.model != "constant":
        return f"Motor model {cfg.motor.model!r}: no calibrated constant efficiency."
    eta = constant_efficiency(cfg.motor)
    return (
        f"Calibrated motor.efficiency = {eta:g}: inside the physical range "
        f"(<= {MOTOR_EFFICIENCY_PEAK:g}, the best peak efficiency of the 21 KDE drone motors of "
        "data/catalogues/kde_cwru)."
    )


def realistic_config(cfg: Config) -> Config:
    """``cfg`` on realistic inputs: motor efficiency :data:`REALISTIC_MOTOR_EFFICIENCY` and packs
    of the TB60's specific energy (model ``energy_density`` at
    :data:`REALISTIC_CELL_SPECIFIC_ENERGY_Wh_kg` plus :data:`PACK_FIXED_MASS_kg` per pack, as
    ``[losses] release_mass_kg``); everything else, the sweep size included, unchanged.

    Raises:
        ValueError: ``cfg``'s motor is not a constant efficiency (nothing to replace).
    """
    if cfg.motor.model != "constant":
        raise ValueError(
            f"{cfg.case.name}: motor.model = {cfg.motor.model!r}; the realistic rerun replaces a "
            "constant efficiency"
        )
    return dataclasses.replace(
        cfg,
        case=dataclasses.replace(
            cfg.case,
            name=f"{cfg.case.name}_realistic",
            description=f"{cfg.case.description} -- rerun on realistic inputs (motor efficiency "
            f"{REALISTIC_MOTOR_EFFICIENCY:g}, TB60-class packs)",
        ),
        motor=dataclasses.replace(
            cfg.motor, efficiency=REALISTIC_MOTOR_EFFICIENCY, efficiency_scale=1.0
        ),
        battery=dataclasses.replace(
            cfg.battery,
            model="energy_density",
            energy_density_Wh_kg=REALISTIC_CELL_SPECIFIC_ENERGY_Wh_kg,
        ),
        losses=dataclasses.replace(
            cfg.losses, release_mass_kg=cfg.losses.release_mass_kg + PACK_FIXED_MASS_kg
        ),
    )


def single_pack_energy_Wh(cfg: Config, battery_budget_kg: float) -> float:
    """Nominal energy [Wh] of one pack of the whole ``battery_budget_kg`` under ``cfg``'s pack
    model (less the per-pack hardware of ``[losses]``): what the single-battery endurance flies
    on."""
    pack = build_pack(cfg)
    hardware = float(build_losses(cfg).pack_hardware_kg)
    capacity = pack.capacity_mAh(battery_budget_kg - hardware)
    return float(pack.energy_Wh(capacity))
