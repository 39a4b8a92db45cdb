"""Case configuration: a declarative, validated TOML schema loaded into plain frozen dataclasses.

Physics code never sees the config format. :func:`load_config` reads a TOML file, checks every
value against :data:`FIELDS` (type, unit, allowed range, choices, cross-field rules) and returns a
:class:`Config` made of frozen dataclasses holding only floats, ints, strings, bools and tuples
(no JAX). A separate builder turns those into model objects.

Every problem found (out-of-range value, missing required field, wrong type, NaN/inf, unknown key
or section with a "did you mean" suggestion, cross-field rule) is collected and reported in a
single :class:`ConfigError`, one line per problem, each line naming the file, the dotted key
(e.g. ``rotor.radius_m``), the offending value and what is allowed.

Path-valued keys (``rotor.airfoil``, ``rotor.geometry_file``, ``motor.table_file``,
``battery.model``) are resolved relative to the config file's directory and stored as absolute
paths; a value that does not look like a path and names no existing file is kept as a builtin
name (the builder checks builtin names).

One source of truth: every key is declared once, as a field of its section dataclass
(:mod:`.case_sections`, :mod:`.option_sections`) made with :func:`.schema.key`, whose default is
the config default and whose metadata holds the unit, doc, bounds, choices and conditions.
:data:`FIELDS` and :data:`SECTIONS` are derived from those dataclasses (:mod:`.document`), and the
loader (:mod:`.loader`, :mod:`.rules`), the TOML writer and commented starter config
(:func:`starter_config_text`, :mod:`.toml_out`) and the reference table in
``docs/config_reference.md`` (:func:`config_reference_markdown`, :mod:`.reference`; regenerate
with ``python -m stagedrone_jax.io.config``) all read them.
"""

from __future__ import annotations

from .case_sections import (
    AtmosphereConfig,
    BatteryConfig,
    CaseConfig,
    MissionConfig,
    MotorConfig,
    RotorConfig,
    VehicleConfig,
)
from .document import FIELDS, SECTIONS, Config
from .errors import ConfigError, ConfigIssue
from .loader import load_config, parse_config
from .option_sections import CalibrationConfig, LossesConfig, OptimizeConfig, UncertaintyConfig
from .reference import config_reference_markdown, write_config_reference
from .schema import REQUIRED, Field
from .toml_out import config_to_toml, starter_config_text, write_starter_config

__all__ = [
    "REQUIRED",
    "SECTIONS",
    "FIELDS",
    "Field",
    "ConfigError",
    "ConfigIssue",
    "CaseConfig",
    "VehicleConfig",
    "RotorConfig",
    "AtmosphereConfig",
    "MotorConfig",
    "BatteryConfig",
    "MissionConfig",
    "CalibrationConfig",
    "OptimizeConfig",
    "LossesConfig",
    "UncertaintyConfig",
    "Config",
    "load_config",
    "parse_config",
    "config_to_toml",
    "starter_config_text",
    "write_starter_config",
    "config_reference_markdown",
    "write_config_reference",
]
