"""Report section: the paper's fixed take-off mass against a vehicle that closes, side by side."""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import numpy as np

from stagedrone_jax._resources import CONFIGS_DIR, PAPER_CASES
from stagedrone_jax.analyses.case import to_numpy
from stagedrone_jax.app.case import stored_sweep
from stagedrone_jax.io.builders import build_models
from stagedrone_jax.io.config import load_config
from stagedrone_jax.io.motor_tables import current_fit_power_table
from stagedrone_jax.system.parts import PartsModel, size_parts

_size_parts = jax.jit(size_parts)

__all__ = ["closure_report_markdown", "parts_report_markdown"]


#: the motors the paper names for its heavier quads (Kim & Son 2025, sec. 3.2), with the
#: T-Motor test propeller nearest each rotor (0.29 m = 22.8 in, 0.38 m = 29.9 in) and its cell
#: count, from the current fits in data/motors/tmotor_current_fits.csv; paper: best I, packs kg
PAPER_MOTORS = {
    "paper_15kg": ("MN701-S kv280", "24x7.2", 6, 20, 11.11),
    "paper_25kg": ("P80 kv120", "30x10.5", 12, 27, 18.65),
}


def _best(models, target_h, max_stages, sizing, plot_counts=(1,)):
    # the case's own plot counts: the fixed-take-off call is then the program the case's sweep
    # compiled already (same shapes), served by the compilation cache
    r = to_numpy(
        stored_sweep(
            models,
            target_h,
            np.asarray(plot_counts),
            mode="target",
            max_stages=max_stages,
            sizing=sizing,
        )
    )
    bi = int(r["best_index"])
    if bi < 0:
        return None
    return {
        "stages": int(r["stage_counts"][bi]),
        "packs_kg": float(r["total_battery_mass_kg"][bi]),
        "takeoff_kg": float(r["takeoff_mass_kg"][bi]),
        "single_min": float(r["single_endurance_h"]) * 60.0,
    }


def closure_report_markdown(
    cases: Sequence[str] = PAPER_CASES, *, config_dir=None, max_stages: int | None = None
) -> str:
    """Markdown section: for each target-mode paper case, the best design with the paper's
    fixed take-off mass (unused budget flown as ballast) and with closure sizing (each stage
    count carries exactly its packs). Every number is computed here."""
    cdir = CONFIGS_DIR if config_dir is None else config_dir
    lines = [
        "## Fixed take-off mass vs a vehicle that closes",
        "",
        "The paper fixes the take-off mass at its maximum; at the best stage count the packs do "
        "not use the whole battery budget and the rest is flown as ballast. With "
        '`mission.sizing = "closure"` the take-off mass of every stage count is solved from '
        "the dry mass up (the vehicle carries exactly its packs; `system/closure.py`), the "
        "configured take-off mass becoming the maximum. Same dry mass, rotor, motor and pack "
        "model in both columns.",
        "",
        "| case | target [min] | dry mass [kg] | fixed: best I | fixed: packs [kg] | "
        "fixed: ballast [kg] | fixed: take-off [kg] | closure: best I | closure: packs [kg] | "
        "closure: take-off [kg] | packs saved [%] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    skipped = []
    for case in cases:
        cfg = load_config(f"{cdir}/{case}.toml")
        if cfg.mission.mode != "target":
            skipped.append(case)
            continue
        models = build_models(cfg)
        n = max_stages or cfg.mission.max_stages
        target_h = cfg.mission.target_endurance_min / 60.0
        plot = [k for k in cfg.mission.plot_stages if 1 <= k <= n] or [1]
        fixed = _best(models, target_h, n, "fixed_takeoff", plot)
        closed = _best(models, target_h, n, "closure", plot)
        budget = cfg.vehicle.battery_budget - cfg.losses.rack_mass_kg

        def cols(b, ballast, budget=budget):
            if b is None:
                return ["none feasible", "-", "-", "-"][: 4 if ballast else 3]
            out = [str(b["stages"]), f"{b['packs_kg']:.3f}"]
            if ballast:
                out.append(f"{budget - b['packs_kg']:.3f}")
            return [*out, f"{b['takeoff_kg']:.3f}"]

        saved = "-"
        if fixed and closed:
            saved = f"{(1.0 - closed['packs_kg'] / fixed['packs_kg']) * 100.0:.1f}"
        row = [
            case,
            f"{cfg.mission.target_endurance_min:g}",
            f"{cfg.vehicle.dry_mass_kg:.3f}",
            *cols(fixed, True),
            *cols(closed, False),
            saved,
        ]
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "Packs: total pack mass at the best stage count (least pack mass meeting the target). "
        "The closed vehicle is lighter than the maximum, so it needs less power and fewer "
        "packs; the fixed-mass answer overstates the battery by the ballast it carries.",
    ]
    if skipped:
        lines += [
            "",
            f"Not shown: {', '.join(skipped)} (max-endurance mode: the packs use the whole "
            "budget by construction, so there is no ballast).",
        ]
    lines += [
        "",
        "The dry mass split into parts by the catalogue scaling laws, and the 15 and 25 kg quads "
        'on the motors the paper names: section "Parts" (`stagedrone reproduce --full`).',
        "",
    ]
    return "\n".join(lines)


def parts_report_markdown(
    cases: Sequence[str] = PAPER_CASES, *, config_dir=None, max_stages: int | None = None
) -> str:
    """Markdown section: the paper cases' dry mass split into parts sized by the scaling laws,
    and the 15 / 25 kg quads on the motors the paper names (fixed and closed)."""
    cdir = CONFIGS_DIR if config_dir is None else config_dir
    lines = [
        "## Parts",
        "",
        *_parts_split(cases, cdir),
        "",
        *_paper_motors(cdir, max_stages),
        "",
    ]
    return "\n".join(lines)


def _paper_motors(cdir, max_stages) -> list[str]:
    """The 15 and 25 kg quads flown on the motors the paper names (measured current fits)
    instead of the 7 kg case's calibrated constant efficiency."""
    lines = [
        "### The 15 and 25 kg quads on the motors the paper names",
        "",
        "The configs fly the 15 and 25 kg quads with the 7 kg case's calibrated motor efficiency "
        "(0.877). Here they fly the motors the paper names, through T-Motor's measured current "
        "fits (I = a T^2 + b T at the test voltage, data/motors/tmotor_current_fits.csv) with the "
        "test propeller nearest the paper's rotor; the rotor model then sets only the thrust "
        "range (the fit is the motor with its own propeller). Same pack model (the paper's W6 "
        "fit, energy at the 6S voltage; for the 12S motor, two 6S packs in series of half the "
        "capacity weigh about what the W6 fit gives for the same energy).",
        "",
        "| case | motor (test propeller, cells) | single battery [min] | fixed: best I "
        "(paper) | fixed: packs [kg] (paper) | gap [%] | closure: best I | closure: packs "
        "[kg] | closure: take-off [kg] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for case, (motor, prop, cells, paper_n, paper_kg) in PAPER_MOTORS.items():
        cfg = load_config(f"{cdir}/{case}.toml")
        base = build_models(cfg)
        table = current_fit_power_table(motor, prop, cells=cells)
        models = eqx.tree_at(lambda m: m.motor, base, table)
        n = max_stages or cfg.mission.max_stages
        target_h = cfg.mission.target_endurance_min / 60.0
        fixed = _best(models, target_h, n, "fixed_takeoff")
        closed = _best(models, target_h, n, "closure")
        if fixed is None:
            f_cols = ["-", f"none feasible ({paper_n})", f"- ({paper_kg:g})", "-"]
        else:
            gap = (fixed["packs_kg"] / paper_kg - 1.0) * 100.0
            f_cols = [
                f"{fixed['single_min']:.1f}",
                f"{fixed['stages']} ({paper_n})",
                f"{fixed['packs_kg']:.3f} ({paper_kg:g})",
                f"{gap:+.1f}",
            ]
        c_cols = (
            ["none feasible", "-", "-"]
            if closed is None
            else [str(closed["stages"]), f"{closed['packs_kg']:.3f}", f"{closed['takeoff_kg']:.3f}"]
        )
        lines.append(
            "| " + " | ".join([case, f"{motor} ({prop}, {cells}S)", *f_cols, *c_cols]) + " |"
        )
    lines += [
        "",
        "The fits are the makers' data as transcribed by a public calculator (ngungbi.github.io, "
        "data/motors/SOURCE.md); a current fit measured with another propeller than the "
        "vehicle's is a stand-in, not the vehicle's motor-propeller pair.",
    ]
    return lines


def _parts_split(cases, cdir) -> list[str]:
    """What the paper's dry mass would have to hold: parts sized for each maximum take-off mass
    by the catalogue scaling laws (``system.parts``), against the dry mass the paper assumes."""
    parts = PartsModel.default()
    lines = [
        "### The dry mass split into parts",
        "",
        "The paper's dry mass is a share of the take-off mass (25 % for the 7, 15 and 25 kg "
        "quads). Sized by the catalogue scaling laws of docs/scaling.md for a full-throttle "
        f"thrust of {float(parts.thrust_to_weight):g} x the take-off weight (the usual control "
        "margin) on each case's own rotor and pack voltage, the parts alone weigh:",
        "",
        "| case | take-off [kg] | dry mass [kg] | motors [kg] (rating N m, Kv) | ESCs [kg] | "
        "blades [kg] | frame [kg] | parts [kg] | left for payload and avionics [kg] | "
        "laws in their data |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in cases:
        cfg = load_config(f"{cdir}/{case}.toml")
        m = build_models(cfg)
        s = _size_parts(
            parts,
            m.rotor,
            m.polar,
            m.vehicle.takeoff_mass_kg,
            m.vehicle.n_rotors,
            m.pack.nominal_voltage_V,
            m.atmosphere,
            m.options,
        )
        dry = cfg.vehicle.dry_mass_kg
        ok = "yes" if bool(s.all_in_range) else "no: " + ", ".join(s.laws_out_of_range())
        if int(s.rotor_status):
            ok += f"; full-thrust solve failed (status {int(s.rotor_status)})"
        lines.append(
            f"| {case} | {cfg.vehicle.takeoff_mass_kg:g} | {dry:.3f} | {float(s.motors_kg):.3f} "
            f"({float(s.motor.torque_nom_Nm):.2f}, {float(s.motor.circuit.kv_rpm_per_V):.0f}) | "
            f"{float(s.escs_kg):.3f} | {float(s.blades_kg):.3f} | {float(s.frame_kg):.3f} | "
            f"{float(s.parts_kg):.3f} | {dry - float(s.parts_kg):.3f} | {ok} |"
        )
    lines += [
        "",
        "A negative remainder means the laws say the parts alone outweigh the paper's dry share. "
        "Scatter of the laws (docs/scaling.md): motor mass about x1.5 (log std 0.39), ESC x1.6, "
        "blades x1.4 for plastic props; solid sections (the default) overstate carbon and "
        "hollow blades, most for the wide blades of the 15 and 25 kg rotors (solidity 0.19 on "
        "two blades). Parts are not yet part of the closure above: it keeps each config's dry "
        "mass and motor.",
    ]
    return lines
