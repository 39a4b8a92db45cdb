"""Writing TOML: a :class:`~.document.Config` back to a file, and the commented starter config.

Both are generated from the schema: every key, its doc, type, unit, allowed range and default come
from the section dataclasses (:data:`~.document.BY_SECTION`).
"""

from __future__ import annotations

import hashlib
import json
import os
import textwrap
from pathlib import Path
from typing import Any

from stagedrone_jax.components.loss_values import REALISTIC
from stagedrone_jax.io.writer import atomic_write_text

from .document import BY_SECTION, SECTIONS, Config
from .formatting import condition_holds, condition_text, toml_value
from .schema import REQUIRED

__all__ = ["config_sha256", "config_to_toml", "starter_config_text", "write_starter_config"]


def config_to_toml(config: Config) -> str:
    """Serialise a :class:`Config` as TOML that :func:`load_config` reads back to an equal config.

    Keys that are ``None`` or not meaningful for the chosen models are left out; paths are written
    as the absolute paths stored in the config. Every string is a TOML basic string with control
    characters escaped, and the header comment names the source file in the same escaped form,
    so a path or name with a newline cannot break the file.
    """
    src = ""
    if config.source_path is not None:
        src = " from " + toml_value(str(config.source_path))[1:-1]  # escaped, one line
    lines = [f"# stagedrone_jax case config{src} (written by config_to_toml)"]
    for sec in SECTIONS:
        obj = getattr(config, sec)
        sec_vals = {f.key: getattr(obj, f.key) for f in BY_SECTION[sec].values()}
        lines.append("")
        lines.append(f"[{sec}]")
        for f in BY_SECTION[sec].values():
            value = sec_vals[f.key]
            if value is None:
                continue
            if f.when is not None and not condition_holds(f.when, sec_vals):
                continue
            lines.append(f"{f.key} = {toml_value(value)}")
    return "\n".join(lines) + "\n"


def config_sha256(config: Config, extra: dict[str, Any] | None = None) -> str:
    """SHA-256 (hex) of everything in ``config`` that determines a result: its TOML form without
    the header comment (which names the source file), plus the run options in ``extra`` (e.g.
    the ``--samples`` and ``--seed`` of a sweep). Data files enter by their resolved path, not
    their contents. Used as the config hash of an output manifest."""
    text = config_to_toml(config).split("\n", 1)[1]
    if extra:
        text += json.dumps(extra, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# Values used (uncommented) in the starter config besides the defaults: a 7 kg quadrotor.
_STARTER_VALUES: dict[str, Any] = {
    "case.name": "starter_7kg_quad",
    "case.description": "Starter case: a 7 kg quadrotor; edit to describe your vehicle.",
    "vehicle.takeoff_mass_kg": 7.0,
    "vehicle.battery_fraction": 0.75,
    "rotor.radius_m": 0.30,
    "rotor.solidity": 0.07,
    "rotor.twist_deg": 25.0,
    "rotor.pitch_075_deg": 12.0,
    "battery.cells": 6,
    "mission.target_endurance_min": 70.0,  # feasible with the realistic losses, 0.8 motor eff.
    # the realistic loss and hardware set (components/loss_values.py, docs/realistic_losses.md):
    # a new vehicle is not sized on the paper's loss-free model
    **{f"losses.{k}": v for k, v in REALISTIC.items()},
}

# Example values shown commented out in the starter config.
_STARTER_COMMENTED: dict[str, Any] = {
    "vehicle.battery_budget_kg": 5.25,
    "vehicle.frame_kg": 1.0,
    "vehicle.propulsion_kg": 0.6,
    "rotor.root_pitch_deg": 20.0,
    "rotor.geometry_file": "my_prop_geometry.txt",
    "rotor.section_1_r_over_R": 0.2,
    "rotor.section_1_airfoil": "naca0012",
    "rotor.section_2_r_over_R": 0.7,
    "rotor.section_2_airfoil": "clarky_xfoil",
    "rotor.section_3_r_over_R": 0.85,
    "rotor.section_3_airfoil": "naca0012_xfoil",
    "rotor.section_4_r_over_R": 0.95,
    "rotor.section_4_airfoil": "naca0012_ccblade",
    "motor.table_file": "tmotor_mn7005_kv230_p24x7.2_6s",
    "motor.kv_rpm_per_V": 230.0,
    "motor.resistance_ohm": 0.1,
    "motor.max_current_A": 30.0,
    "motor.max_power_W": 700.0,
    "motor.max_thrust_N": 40.0,
    "mission.durations_min": [60.0, 50.0, 40.0],
    "optimize.min_takeoff_mass_kg": 2.0,
    "losses.esc_load_fraction": [0.1, 0.5, 1.0],
    "losses.esc_efficiency_table": [0.85, 0.93, 0.95],
    "losses.esc_rated_current_A": 40.0,
    "losses.max_c_rate": 25.0,
    "uncertainty.battery_residual_std_kg": 0.056,
    "uncertainty.target_endurance_min": 30.0,
}


def _wrap_comment(text: str, indent: str = "# ") -> list[str]:
    return textwrap.wrap(text, width=98, initial_indent=indent, subsequent_indent=indent)


#: what the starter says of its [losses] section (both forms)
_LOSSES_NOTE = (
    "The [losses] section has the realistic loss and hardware set ON (ESC efficiency, pack "
    "resistance, usable capacity, landing reserve, release and parachute mass per pack, the "
    "pack rack, avionics power; values and sources in docs/realistic_losses.md). The paper's "
    "model has them all off: set a key to its default to switch that loss off."
)


def starter_config_text(minimal: bool = False) -> str:
    """A fully commented starter TOML generated from the schema.

    Every key appears with its type, unit, allowed range and doc as comments; active values are
    the defaults plus example values for a 7 kg quadrotor and the realistic loss set
    (:data:`~stagedrone_jax.components.loss_values.REALISTIC`); keys that do not apply to those
    choices are shown commented out. ``minimal``: only the keys the starter sets (the same
    vehicle and losses), one line each with its unit, for a user who knows the reference.
    """
    if minimal:
        return _minimal_starter_text()
    lines = [
        "# stagedrone_jax case configuration (starter, generated from the schema).",
        "# Units are in the key names; every key is documented below with its type, unit,",
        "# allowed range and default. Relative paths are relative to this file.",
        "# Full reference: docs/config_reference.md.",
        *_wrap_comment(_LOSSES_NOTE),
    ]
    active: dict[str, dict[str, Any]] = {}
    for sec, fields in BY_SECTION.items():
        active[sec] = {}
        for f in fields.values():
            if f.dotted in _STARTER_VALUES:
                active[sec][f.key] = _STARTER_VALUES[f.dotted]
            elif f.default is not REQUIRED:
                active[sec][f.key] = f.default
    for sec, fields in BY_SECTION.items():
        lines.append("")
        lines.extend(_wrap_comment(SECTIONS[sec]))
        lines.append(f"[{sec}]")
        for f in fields.values():
            value = active[sec].get(f.key)
            relevant = f.when is None or condition_holds(f.when, active[sec])
            lines.extend(_wrap_comment(f.doc))
            meta = f"{f.type}"
            if f.unit:
                meta += ", dimensionless" if f.unit == "-" else f", unit {f.unit}"
            meta += f"; {f.requirement_text()}; allowed: {f.allowed_text()}"
            if f.when is not None:
                meta += f"; only used {condition_text(f.when)}"
            lines.extend(_wrap_comment(meta, "#   "))
            if value is not None and relevant:
                lines.append(f"{f.key} = {toml_value(value)}")
            else:
                example = _STARTER_COMMENTED.get(f.dotted, value)
                if example is None:  # an optional key without an example: shown empty
                    example = ""
                lines.append(f"# {f.key} = {toml_value(example)}")
    return "\n".join(lines) + "\n"


def _minimal_starter_text() -> str:
    lines = [
        "# stagedrone_jax case configuration (minimal starter: a 7 kg quadrotor).",
        "# Only the keys set here; every other key takes its default. `stagedrone init` writes",
        "# the fully commented form; all keys: docs/config_reference.md.",
        *_wrap_comment(_LOSSES_NOTE),
    ]
    for sec, fields in BY_SECTION.items():
        chosen = [f for f in fields.values() if f.dotted in _STARTER_VALUES]
        if not chosen:
            continue
        lines += ["", f"[{sec}]"]
        for f in chosen:  # the allowed text carries the unit
            lines.append(f"{f.key} = {toml_value(_STARTER_VALUES[f.dotted])}  # {f.allowed_text()}")
    return "\n".join(lines) + "\n"


def write_starter_config(
    path: str | os.PathLike[str], force: bool = False, minimal: bool = False
) -> Path:
    """Write :func:`starter_config_text` (``minimal``: the short form) to ``path`` atomically;
    returns the path.

    Raises:
        FileExistsError: when ``path`` exists and ``force`` is false.
    """
    p = Path(path)
    if p.exists() and not force:
        raise FileExistsError(f"{p} already exists; pass force=True (--force) to overwrite it")
    atomic_write_text(p, starter_config_text(minimal))
    return p
