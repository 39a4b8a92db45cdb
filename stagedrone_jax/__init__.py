"""stagedrone_jax: differentiable, batched design of multirotor UAVs that drop battery packs.

Public API (one concept per module):
- polars: :class:`Polar`, :func:`load_polar`, :func:`default_polar`
- rotors: :class:`Rotor`, :func:`parametric_rotor`, :func:`rotor_from_geometry_file` (APC PE0,
  named columns, UIUC), :func:`rotor_from_uiuc_file`
- hover BEMT: :func:`hover`, :func:`hover_at_thrust`, :class:`Atmosphere`, :class:`BemtOptions`
- power curve: :func:`power_curve`
- motors: :class:`AbstractMotor`, :class:`EfficiencyTable`, :class:`PowerTable`,
  :class:`CircuitMotor`
- packs: :class:`AbstractPackModel`, :class:`PackMassModel`, :func:`paper_pack_model`,
  :func:`fit_catalogue`
- staging: :class:`Vehicle`, :class:`Propulsion`, :func:`run_stages`, :func:`sweep_target`,
  :func:`sweep_max_endurance`, :class:`StageStatus`
- losses and hardware options: :class:`Losses` (all off = the paper's model)
- uncertainty: :func:`monte_carlo`, :func:`sensitivities`
- configs and cases: :func:`load_config`, :func:`build_models`, :func:`run_case`
- scale-out: :func:`sharded_sweep`, :func:`design_mesh`, :func:`initialize_multihost`
"""

from __future__ import annotations

import importlib

#: public name -> (module, attribute); loaded on first use, so that `import stagedrone_jax`
#: (and `stagedrone --version`) does not pay for JAX and every layer up front
_PUBLIC = {
    "AbstractMotor": ("stagedrone_jax.components.motor", "AbstractMotor"),
    "AbstractPackModel": ("stagedrone_jax.components.pack", "AbstractPackModel"),
    "Atmosphere": ("stagedrone_jax.components.atmosphere", "Atmosphere"),
    "battery_mass_at_target": ("stagedrone_jax.analyses.codesign", "battery_mass_at_target"),
    "BemtOptions": ("stagedrone_jax.aero.bemt", "BemtOptions"),
    "BladeMassModel": ("stagedrone_jax.components.scaling", "BladeMassModel"),
    "build_models": ("stagedrone_jax.io.builders", "build_models"),
    "calibrate_fit": ("stagedrone_jax.analyses.calibration", "fit"),
    "calibration_report_markdown": (
        "stagedrone_jax.app.calibration_report",
        "calibration_report_markdown",
    ),
    "CircuitMotor": ("stagedrone_jax.components.motor", "CircuitMotor"),
    "closure_stages": ("stagedrone_jax.system.closure", "closure_stages"),
    "codesign_report_markdown": ("stagedrone_jax.app.codesign_report", "codesign_report_markdown"),
    "ConfigError": ("stagedrone_jax.io.config", "ConfigError"),
    "default_polar": ("stagedrone_jax.io.polar_files", "default_polar"),
    "design_mesh": ("stagedrone_jax.analyses.sharding", "design_mesh"),
    "EfficiencyTable": ("stagedrone_jax.components.motor", "EfficiencyTable"),
    "electrical_power_W": ("stagedrone_jax.components.motor", "electrical_power_W"),
    "endurance_at_budget": ("stagedrone_jax.analyses.codesign", "endurance_at_budget"),
    "EscScalingLaw": ("stagedrone_jax.components.scaling", "EscScalingLaw"),
    "evaluate_sweep": ("stagedrone_jax.analyses.case", "evaluate_sweep"),
    "fit_catalogue": ("stagedrone_jax.io.pack_files", "fit_catalogue"),
    "FrameModel": ("stagedrone_jax.components.scaling", "FrameModel"),
    "hover": ("stagedrone_jax.aero.bemt", "hover"),
    "hover_at_thrust": ("stagedrone_jax.aero.bemt", "hover_at_thrust"),
    "initialize_multihost": ("stagedrone_jax.analyses.sharding", "initialize_multihost"),
    "load_config": ("stagedrone_jax.io.config", "load_config"),
    "load_polar": ("stagedrone_jax.io.polar_files", "load_polar"),
    "Losses": ("stagedrone_jax.components.losses", "Losses"),
    "matched_kv_rpm_per_V": ("stagedrone_jax.components.scaling", "matched_kv_rpm_per_V"),
    "Models": ("stagedrone_jax.system.models", "Models"),
    "monte_carlo": ("stagedrone_jax.analyses.uncertainty", "monte_carlo"),
    "MotorScalingLaw": ("stagedrone_jax.components.scaling", "MotorScalingLaw"),
    "PackMassModel": ("stagedrone_jax.components.pack", "PackMassModel"),
    "paper_pack_model": ("stagedrone_jax.components.pack", "paper_pack_model"),
    "parametric_rotor": ("stagedrone_jax.components.rotor", "parametric_rotor"),
    "Polar": ("stagedrone_jax.components.polar", "Polar"),
    "power_curve": ("stagedrone_jax.aero.powercurve", "power_curve"),
    "PowerCurve": ("stagedrone_jax.aero.powercurve", "PowerCurve"),
    "PowerTable": ("stagedrone_jax.components.motor", "PowerTable"),
    "Propulsion": ("stagedrone_jax.system.vehicle", "Propulsion"),
    "Rotor": ("stagedrone_jax.components.rotor", "Rotor"),
    "rotor_from_geometry_file": ("stagedrone_jax.io.geometry_files", "rotor_from_geometry_file"),
    "rotor_from_uiuc_file": ("stagedrone_jax.io.geometry_files", "rotor_from_uiuc_file"),
    "RotorPerformance": ("stagedrone_jax.aero.bemt", "RotorPerformance"),
    "rotors_fit": ("stagedrone_jax.components.scaling", "rotors_fit"),
    "run_case": ("stagedrone_jax.app.case", "run_case"),
    "run_stages": ("stagedrone_jax.system.staging", "run_stages"),
    "scaled_motor": ("stagedrone_jax.components.scaling", "scaled_motor"),
    "ScaledMotor": ("stagedrone_jax.components.scaling", "ScaledMotor"),
    "sensitivities": ("stagedrone_jax.app.uncertainty_report", "sensitivities"),
    "sharded_sweep": ("stagedrone_jax.analyses.sharding", "sharded_sweep"),
    "StageStatus": ("stagedrone_jax.system.staging", "StageStatus"),
    "sweep_closure": ("stagedrone_jax.system.closure", "sweep_closure"),
    "sweep_max_endurance": ("stagedrone_jax.system.staging", "sweep_max_endurance"),
    "sweep_target": ("stagedrone_jax.system.staging", "sweep_target"),
    "takeoff_mass_for_target": ("stagedrone_jax.analyses.codesign", "takeoff_mass_for_target"),
    "Vehicle": ("stagedrone_jax.system.vehicle", "Vehicle"),
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    try:
        module, attr = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'stagedrone_jax' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))


try:  # one source: the version in pyproject.toml, as installed
    from importlib.metadata import PackageNotFoundError as _NotInstalled
    from importlib.metadata import version as _dist_version

    __version__ = _dist_version("stagedrone_jax")
except _NotInstalled:  # a source tree that was never installed
    __version__ = "0+unknown"
del _NotInstalled, _dist_version
