"""The whole case document, :class:`Config`, and the schema tables derived from it.

:class:`Config` lists the sections in file order, each declared with :func:`~.schema.section`
(its description rides in the field metadata). Everything else is derived from the dataclasses:
:data:`SECTIONS` (name -> description), :data:`FIELDS` (every key, as :class:`~.schema.Field`),
``BY_SECTION`` and ``SECTION_CLASSES``. Nothing here restates a default.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from pathlib import Path

from .case_sections import (
    AtmosphereConfig,
    BatteryConfig,
    CaseConfig,
    MissionConfig,
    MotorConfig,
    RotorConfig,
    VehicleConfig,
)
from .option_sections import CalibrationConfig, LossesConfig, OptimizeConfig, UncertaintyConfig
from .schema import Field, fields_of, section, sections_of

__all__ = ["Config", "SECTIONS", "FIELDS", "BY_SECTION", "SECTION_CLASSES"]


@dataclass(frozen=True)
class Config:
    """A whole validated case. ``source_path`` is not part of equality."""

    case: CaseConfig = section("Case identification (labels for reports and figures).")
    vehicle: VehicleConfig = section(
        "Vehicle mass budget. Give exactly one of battery_budget_kg / battery_fraction."
    )
    rotor: RotorConfig = section(
        "Rotor: either parametric (radius, solidity, linear twist, taper, pitch) or from a UIUC "
        "geometry file. Without geometry_file give exactly one of pitch_075_deg / root_pitch_deg."
    )
    atmosphere: AtmosphereConfig = section("Air properties.")
    motor: MotorConfig = section("Motor/ESC model converting shaft power to electrical power.")
    battery: BatteryConfig = section("Battery pack model.")
    mission: MissionConfig = section(
        "Mission: target endurance (or maximise endurance) and the stage sweep."
    )
    calibration: CalibrationConfig = section(
        "Optional: documents any calibration made in this config.", CalibrationConfig()
    )
    losses: LossesConfig = section(
        "Optional loss and hardware options the paper leaves out (ESC, battery resistance and "
        "C-rate, depth of discharge, landing reserve, per-pack release/parachute mass, rack mass, "
        "hotel power). Every key defaults to off: the paper's model exactly. The take-off mass "
        "and battery budget stay fixed as in the paper: the rack mass comes out of the battery "
        "budget and stays on the vehicle; per-pack hardware counts as pack mass and is dropped "
        "with each pack. See stagedrone_jax/losses.py.",
        LossesConfig(),
    )
    uncertainty: UncertaintyConfig = section(
        "Optional Monte Carlo (`stagedrone sweep --samples N` overrides `samples`): motor "
        "efficiency spread, pack-mass fit residuals and airfoil drag scatter, sampled with a "
        "seeded generator and run through the batched model.",
        UncertaintyConfig(),
    )
    optimize: OptimizeConfig = section(
        "Optional settings of `stagedrone optimize` (gradient-based propeller/battery co-design, "
        "stagedrone_jax/codesign.py): stage counts, optimiser, design box, limits and the "
        "proving grid search. Ignored by `stagedrone sweep`.",
        OptimizeConfig(),
    )
    source_path: Path | None = dataclasses.field(default=None, compare=False)


SECTIONS: dict[str, str] = sections_of(Config)
"""TOML table name -> description, in file order."""

SECTION_CLASSES: dict[str, type] = {
    name: cls for name, cls in typing.get_type_hints(Config).items() if name in SECTIONS
}
"""TOML table name -> its frozen dataclass."""

BY_SECTION: dict[str, dict[str, Field]] = {
    name: {f.key: f for f in fields_of(name, cls)} for name, cls in SECTION_CLASSES.items()
}
"""TOML table name -> key -> :class:`~.schema.Field`, in declaration order."""

FIELDS: list[Field] = [f for fields in BY_SECTION.values() for f in fields.values()]
"""Every config key, section by section in file order."""
