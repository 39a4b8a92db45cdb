"""Cross-field rules: checks that need several validated values (masses, mission, losses, optimize).

Each rule skips keys that already failed their own check (``bad``) and reports through ``add(key,
message)``, so every problem is listed once.
"""

from __future__ import annotations

import math
from typing import Any

from .document import BY_SECTION
from .formatting import fmt_value

__all__ = ["cross_checks"]


def cross_checks(
    values: dict[str, dict[str, Any]],
    bad: dict[str, set[str]],
    add: Any,
) -> None:
    """Cross-field rules that need several validated values."""
    v, m, b = values["vehicle"], values["mission"], values["battery"]

    # Vehicle mass budget.
    if {"takeoff_mass_kg", "battery_budget_kg", "battery_fraction"}.isdisjoint(bad["vehicle"]):
        takeoff = v["takeoff_mass_kg"]
        budget = v["battery_budget_kg"]
        if budget is not None and budget >= takeoff:
            add(
                "vehicle.battery_budget_kg",
                f"vehicle.battery_budget_kg = {fmt_value(budget)} is out of range: allowed "
                f"(0, vehicle.takeoff_mass_kg = {fmt_value(takeoff)}) kg (dry mass must be > 0)",
            )
        elif budget is not None or v["battery_fraction"] is not None:
            if budget is None:
                budget = v["battery_fraction"] * takeoff
            dry = takeoff - budget
            payload = v.get("payload_kg")  # absent when it failed its own check
            if "payload_kg" not in bad["vehicle"] and payload >= dry:
                add(
                    "vehicle.payload_kg",
                    f"vehicle.payload_kg = {fmt_value(payload)} is out of range: allowed "
                    f"[0, dry mass = {dry:g}) kg (the payload is part of the dry mass "
                    "takeoff_mass_kg - battery budget)",
                )
            parts = ("payload_kg", "frame_kg", "propulsion_kg")
            if not set(parts) & bad["vehicle"] and payload < dry:
                split = sum(v.get(k) or 0.0 for k in parts)
                if split > dry * (1.0 + 1e-9):
                    key_ = "frame_kg" if v.get("frame_kg") is not None else "propulsion_kg"
                    add(
                        f"vehicle.{key_}",
                        f"vehicle.payload_kg + vehicle.frame_kg + vehicle.propulsion_kg = "
                        f"{split:g} kg is out of range: allowed <= dry mass = {dry:g} kg "
                        "(takeoff_mass_kg - battery budget)",
                    )

    # A scaled motor is the one the scaled parts size.
    mo = values["motor"]
    if (
        "model" not in bad["motor"]
        and "parts" not in bad["vehicle"]
        and mo["model"] == "scaled"
        and v["parts"] != "scaled"
    ):
        add(
            "motor.model",
            f"motor.model = 'scaled' needs vehicle.parts = 'scaled' (the motor is the one the "
            f"parts sizing picks), not vehicle.parts = {fmt_value(v['parts'])}",
        )

    # Battery model 'paper' has fits only for some cell counts.
    if {"cells", "model"}.isdisjoint(bad["battery"]) and b["model"] == "paper":
        if b["cells"] not in (3, 4, 6):
            add(
                "battery.cells",
                f"battery.cells = {b['cells']} is not allowed with battery.model = 'paper': the "
                "paper's fits exist for cells in {3, 4, 6}; use model = 'energy_density' or a "
                "fitted JSON file",
            )

    # Mission.
    if not {"mode", "target_endurance_min", "durations_min", "max_stages"} & bad["mission"]:
        if m["mode"] == "target":
            durations = m["durations_min"]
            target = m["target_endurance_min"]
            if durations is None and target is None:
                f = BY_SECTION["mission"]["target_endurance_min"]
                add(
                    f.dotted,
                    f"{f.dotted} is required when mission.mode = 'target' (unless "
                    f"mission.durations_min is given) but missing: expected a number "
                    f"({f.allowed_text()})",
                )
            if durations is not None:
                if not durations:
                    add("mission.durations_min", "mission.durations_min = [] must not be empty")
                elif len(durations) > m["max_stages"]:
                    add(
                        "mission.durations_min",
                        f"mission.durations_min has {len(durations)} entries: allowed at most "
                        f"mission.max_stages = {m['max_stages']}",
                    )
                elif target is not None and not math.isclose(
                    target, math.fsum(durations), rel_tol=1e-6, abs_tol=1e-9
                ):
                    add(
                        "mission.target_endurance_min",
                        f"mission.target_endurance_min = {fmt_value(target)} disagrees with "
                        f"sum(mission.durations_min) = {math.fsum(durations):g}; give one of "
                        "them, or make them agree",
                    )
    _losses_checks(values, bad, add)
    _optimize_checks(values, bad, add)
    if not {"max_stages", "plot_stages"} & bad["mission"]:
        max_stages = m["max_stages"]
        plot = m["plot_stages"]
        if plot == BY_SECTION["mission"]["plot_stages"].default:
            m["plot_stages"] = tuple(n for n in plot if n <= max_stages)
        else:
            for i, n in enumerate(plot):
                if n > max_stages:
                    add(
                        "mission.plot_stages",
                        f"mission.plot_stages[{i}] = {n} is out of range: allowed "
                        f"[1, mission.max_stages = {max_stages}]",
                    )


def _optimize_checks(values: dict[str, dict[str, Any]], bad: dict[str, set[str]], add: Any) -> None:
    """Cross-field rules of ``[optimize]``: ranges are [low, high] with low < high; the radius
    bounds are ordered."""
    o = values["optimize"]
    for key in ("solidity_range", "twist_range_deg", "pitch_range_deg"):
        if key in bad["optimize"]:
            continue
        r = o[key]
        if len(r) != 2 or not r[0] < r[1]:
            add(
                f"optimize.{key}",
                f"optimize.{key} = {fmt_value(r)} is not allowed: expected [low, high] with "
                "low < high",
            )
    if not {"max_radius_m", "min_radius_m"} & bad["optimize"]:
        lo, hi = o["min_radius_m"], o["max_radius_m"]
        r = values["rotor"].get("radius_m")
        top = hi if hi is not None else r
        if lo is not None and top is not None and not lo < top:
            add(
                "optimize.min_radius_m",
                f"optimize.min_radius_m = {fmt_value(lo)} is out of range: allowed "
                f"< the frame limit {top:g} m (optimize.max_radius_m, else rotor.radius_m)",
            )
    w = o.get("min_takeoff_mass_kg")
    w_max = values["vehicle"].get("takeoff_mass_kg")
    if "min_takeoff_mass_kg" not in bad["optimize"] and w is not None and w_max is not None:
        if not w < w_max:
            add(
                "optimize.min_takeoff_mass_kg",
                f"optimize.min_takeoff_mass_kg = {fmt_value(w)} is out of range: allowed "
                f"< vehicle.takeoff_mass_kg = {w_max:g} kg (the maximum take-off mass)",
            )


def _losses_checks(values: dict[str, dict[str, Any]], bad: dict[str, set[str]], add: Any) -> None:
    """Cross-field rules of ``[losses]``: the ESC table keys go together; rack < budget."""
    lo, v = values["losses"], values["vehicle"]
    keys = ("esc_load_fraction", "esc_efficiency_table", "esc_rated_current_A")
    if not set(keys) & bad["losses"]:
        given = [k for k in keys if lo.get(k) is not None]
        if given and len(given) < len(keys):
            missing = ", ".join(f"losses.{k}" for k in keys if k not in given)
            add(
                f"losses.{given[0]}",
                f"losses.{given[0]} is given but {missing} is missing: an ESC efficiency table "
                "needs esc_load_fraction, esc_efficiency_table and esc_rated_current_A",
            )
        elif given:
            knots, eff = lo["esc_load_fraction"], lo["esc_efficiency_table"]
            if len(knots) != len(eff) or len(knots) < 2:
                add(
                    "losses.esc_efficiency_table",
                    f"losses.esc_efficiency_table has {len(eff)} entries and "
                    f"losses.esc_load_fraction {len(knots)}: they must have equal lengths >= 2",
                )
            elif any(b <= a for a, b in zip(knots, knots[1:], strict=False)):
                add(
                    "losses.esc_load_fraction",
                    f"losses.esc_load_fraction = {fmt_value(list(knots))} must be strictly "
                    "increasing",
                )
            if "esc_efficiency" not in bad["losses"] and lo["esc_efficiency"] != 1.0:
                add(
                    "losses.esc_efficiency",
                    f"losses.esc_efficiency = {fmt_value(lo['esc_efficiency'])} and "
                    "losses.esc_efficiency_table are both given: give one of them",
                )
    rack = lo.get("rack_mass_kg", 0.0)
    if (
        "rack_mass_kg" not in bad["losses"]
        and rack
        and not ({"takeoff_mass_kg", "battery_budget_kg", "battery_fraction"} & bad["vehicle"])
    ):
        budget = v.get("battery_budget_kg")
        if budget is None and v.get("battery_fraction") is not None:
            budget = v["battery_fraction"] * v["takeoff_mass_kg"]
        if budget is not None and rack >= budget:
            add(
                "losses.rack_mass_kg",
                f"losses.rack_mass_kg = {fmt_value(rack)} is out of range: allowed [0, battery "
                f"budget = {budget:g}) kg (the rack comes out of the battery budget)",
            )
