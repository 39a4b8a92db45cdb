"""Config -> the co-design problem and the calibration model (kept apart from
:mod:`stagedrone_jax.io.builders` so that a sweep does not load the optimisers)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from stagedrone_jax.analyses.calibration import (
    MN7005_KV_RPM_PER_V,
    PARAMETERS,
    PROP_24IN_RADIUS_M,
    CalibrationModel,
)
from stagedrone_jax.analyses.codesign import CodesignProblem, make_problem
from stagedrone_jax.io.builders import build_models, build_models_and_parts, design_from_config
from stagedrone_jax.io.config import ConfigError
from stagedrone_jax.system.parts import PartsModel

__all__ = ["calibration_model_from_config", "problem_from_config"]


def problem_from_config(cfg, **overrides) -> CodesignProblem:
    """The co-design problem of a config (its ``[optimize]`` section; keyword overrides win)."""
    opt = cfg.optimize
    models, _ = build_models_and_parts(cfg)
    if not models.motor.uses_shaft_power:
        raise ConfigError(
            str(cfg.source_path or "<config>"),
            "motor.model",
            f"motor.model = {cfg.motor.model!r} is refused by optimize: its electrical power is "
            "that of the propeller it was measured with, whatever the design, so the design "
            "gradient is zero and every propeller looks as good; use motor.model = 'circuit' "
            "(or 'scaled' with vehicle.parts = 'scaled') to co-design",
        )
    design, shape = design_from_config(cfg)
    v = cfg.vehicle
    scaled = v.parts == "scaled"
    kw = dict(
        mode=cfg.mission.mode,
        target_h=(cfg.mission.endurance_target_min or 0.0) / 60.0,
        max_stages=opt.max_stages,
        max_radius_m=opt.max_radius_m,
        min_radius_m=opt.min_radius_m,
        solidity_range=tuple(opt.solidity_range),
        twist_range_deg=tuple(opt.twist_range_deg),
        pitch_range_deg=tuple(opt.pitch_range_deg),
        max_tip_mach=opt.max_tip_mach,
        sizing=cfg.mission.sizing if cfg.mission.mode == "target" else "fixed_takeoff",
        parts=PartsModel.default(thrust_to_weight=v.thrust_to_weight) if scaled else None,
        fixed_mass_kg=v.payload_kg + v.other_kg if scaled else None,
        scaled_motor=cfg.motor.model == "scaled",
        min_takeoff_mass_kg=opt.min_takeoff_mass_kg,
    )
    kw.update(overrides)
    return make_problem(models, shape, design, **kw)


def calibration_model_from_config(
    cfg, *, motor: str = "constant", radius_m=PROP_24IN_RADIUS_M, kv_rpm_per_V=MN7005_KV_RPM_PER_V
) -> CalibrationModel:
    """The calibration model of a config's parametric rotor, polar, air and pack voltage.

    ``radius_m`` replaces the config's radius (default: the 24 in test propeller, 0.3048 m;
    None keeps the config's). The config's motor efficiency (constant model) and circuit values
    are the start values; unstated circuit values start at :data:`PARAMETERS` defaults."""
    if motor not in ("constant", "circuit"):
        raise ValueError(f"motor must be 'constant' or 'circuit', not {motor!r}")
    models = build_models(cfg)
    design, shape = design_from_config(cfg)
    if radius_m is not None:
        design = eqx.tree_at(lambda d: d.radius_m, design, jnp.asarray(radius_m, float))
    m = cfg.motor
    # build_models already applied rotor.cd_offset to the polar: the model's own offset starts 0
    eta = m.efficiency * m.efficiency_scale if m.model == "constant" else 0.85
    f = lambda x: jnp.asarray(x, float)  # noqa: E731
    return CalibrationModel(
        design=design,
        shape=shape,
        polar=models.polar,
        atmosphere=models.atmosphere,
        options=models.options,
        cd_offset=f(0.0),
        efficiency=f(min(eta, 1.0)),
        kv_rpm_per_V=f(m.kv_rpm_per_V or kv_rpm_per_V),
        resistance_ohm=f(
            PARAMETERS["resistance_ohm"].default if m.resistance_ohm is None else m.resistance_ohm
        ),
        no_load_current_A=f(m.no_load_current_A or PARAMETERS["no_load_current_A"].default),
        voltage_V=f(cfg.battery.nominal_voltage_V),
        motor=motor,
    )
