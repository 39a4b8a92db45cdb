"""One case end to end: config -> evaluated arrays -> a JSON-able document, table, CSV, figures."""

from __future__ import annotations

import csv
import io
import math
import pathlib

import equinox as eqx
import jax
import numpy as np

from stagedrone_jax.aero.bemt import FAILURE_BITS, NOTICE_TEXT, hover
from stagedrone_jax.analyses.case import evaluate_allocation, evaluate_sweep, to_numpy
from stagedrone_jax.analyses.uncertainty import monte_carlo
from stagedrone_jax.app.plots import plot_case
from stagedrone_jax.components.motor import NO_CIRCUIT
from stagedrone_jax.components.scaling import FrameModel, arm_length_m
from stagedrone_jax.io import program_cache
from stagedrone_jax.io.builders import build_models_and_parts, build_spreads
from stagedrone_jax.io.config import Config, ConfigError, LossesConfig
from stagedrone_jax.io.serialize import dumps_json
from stagedrone_jax.io.serialize import num as _num
from stagedrone_jax.io.writer import atomic_write_text
from stagedrone_jax.numerics.rootfind import illinois
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.parts import PartsModel
from stagedrone_jax.system.staging import StageStatus, reason_text


def _stage_rows(detail, k, n, dry_mass_kg=None):
    """Rows of stage values of lane ``k`` (its first ``n`` stages). A stage that would start
    below the dry mass (only an infeasible design does that) keeps its times, and its masses
    and powers are null: a vehicle lighter than its own structure has no such values."""
    rows = []
    t0 = 0.0
    for i in range(n):
        dur_min = float(detail.duration_h[k][i]) * 60.0
        weight = float(detail.weight_kg[k][i])
        row = {
            "stage": i + 1,
            "start_min": _num(t0),
            "duration_min": _num(dur_min),
            "weight_kg": _num(weight),
            "pack_mass_kg": _num(detail.pack_mass_kg[k][i]),
            "capacity_mAh": _num(detail.capacity_mAh[k][i]),
            "power_W": _num(detail.electrical_power_W[k][i]),
            "shaft_power_per_rotor_W": _num(detail.shaft_power_W[k][i]),
            "rpm": _num(detail.rpm[k][i]),
        }
        if dry_mass_kg is not None and weight < dry_mass_kg - 1e-9:
            row.update({key: None for key in list(row)[3:]})
            row["note"] = "starts below the dry mass (infeasible)"
        rows.append(row)
        t0 += dur_min
    return rows


def run_case(cfg: Config, *, samples: int | None = None, seed: int | None = None) -> dict:
    """Evaluate a case and return the ``sweep.json`` document (standard JSON types only).

    ``samples`` > 0 (default: the config's ``uncertainty.samples``) adds a Monte Carlo block
    ``doc["uncertainty"]`` (see :mod:`stagedrone_jax.analyses.uncertainty`); ``seed`` overrides
    ``uncertainty.seed``."""
    mission = cfg.mission
    closure = mission.mode == "target" and mission.sizing == "closure"
    n_mc = cfg.uncertainty.samples if samples is None else samples
    if n_mc and n_mc > 0 and closure:  # before any work
        raise ConfigError(
            str(cfg.source_path or "<config>"),
            "mission.sizing",
            "mission.sizing = 'closure' has no Monte Carlo yet (uncertainty.samples / --samples "
            "run the fixed take-off model); use sizing = 'fixed_takeoff' for the bands",
        )
    models, sized = build_models_and_parts(cfg)
    budget_kg = float(models.vehicle.battery_budget_kg)
    dry_kg = float(models.vehicle.dry_mass_kg)
    base = {
        "case": cfg.case.name,
        "description": cfg.case.description,
        "mode": mission.mode,
        "units": {"mass": "kg", "endurance": "min", "power": "W (electrical, whole vehicle)"},
        "inputs": {
            "takeoff_mass_kg": cfg.vehicle.takeoff_mass_kg,
            "battery_budget_kg": _num(budget_kg),
            "dry_mass_kg": _num(dry_kg),
            "dry_mass_split_kg": _dry_split(cfg.vehicle, dry_kg, sized),
            "n_rotors": cfg.vehicle.n_rotors,
            "cells": cfg.battery.cells,
            "nominal_voltage_V": _num(float(models.pack.nominal_voltage_V)),
        },
    }
    if mission.mode == "target":
        base["sizing"] = mission.sizing
    if mission.durations_min:
        dur_h = np.asarray(mission.durations_min, float) / 60.0
        r = to_numpy(evaluate_allocation(models, dur_h, sizing=mission.sizing))
        n = len(dur_h)
        d = r["detail"]
        one = jax.tree_util.tree_map(lambda x: np.asarray(x)[None], d)
        status = int(r["status"])
        e1 = float(r["single_endurance_h"]) * 60.0
        total = float(r["total"])
        base.update(
            mode="allocation",
            stage_counts=[n],
            total_battery_mass_kg=[_num(total)],
            endurance_min=[_num(dur_h.sum() * 60.0)],
            feasible=[status == 0],
            infeasible_reason=[reason_text(status) or None],
            best={
                "stages": n if status == 0 else None,
                "total_battery_mass_kg": _num(total),
                "endurance_min": _num(dur_h.sum() * 60.0),
                "takeoff_mass_kg": _num(float(r["takeoff_mass_kg"])) if status == 0 else None,
                **_ballast(budget_kg - cfg.losses.rack_mass_kg, total, status == 0, closure),
            },
            single_battery={
                "battery_mass_kg": _num(budget_kg),
                "endurance_min": _num(e1),
            },
            improvement_pct=_num((dur_h.sum() * 60.0 / e1 - 1.0) * 100.0),
            best_stages_detail=_stage_rows(one, 0, n),
            power_vs_time={str(n): _stage_rows(one, 0, n)},
        )
        if closure:
            ok = (status & int(StageStatus.NOT_CLOSED)) == 0
            base["takeoff_mass_kg"] = [_num(float(r["takeoff_mass_kg"])) if ok else None]
        else:
            base["ballast_kg"] = [base["best"]["ballast_kg"]]
        return base
    target_h = (mission.target_endurance_min or 0.0) / 60.0
    plot = [s for s in mission.plot_stages if 1 <= s <= mission.max_stages] or [1]
    r = to_numpy(
        stored_sweep(
            models,
            target_h,
            np.asarray(plot),
            mode=mission.mode,
            max_stages=mission.max_stages,
            sizing=mission.sizing if mission.mode == "target" else "fixed_takeoff",
        )
    )
    status = r["status"].astype(int)
    feasible = status == 0
    # a count whose mass does not close has no take-off mass and no pack total to show
    closed = (status & int(StageStatus.NOT_CLOSED)) == 0
    e_min = r["endurance_h"] * 60.0
    total = r["total_battery_mass_kg"]
    e1 = float(r["single_endurance_h"]) * 60.0
    bi = int(r["best_index"])
    best = None
    if bi >= 0:
        best = {
            "stages": int(r["stage_counts"][bi]),
            "total_battery_mass_kg": _num(total[bi]),
            "endurance_min": _num(e_min[bi]),
            "takeoff_mass_kg": _num(r["takeoff_mass_kg"][bi]),
        }
        if mission.mode == "target":
            best.update(_ballast(budget_kg - cfg.losses.rack_mass_kg, total[bi], True, closure))
        e_best = target_h * 60.0 if mission.mode == "target" else float(e_min[bi])
        improvement = (e_best / e1 - 1.0) * 100.0
        if mission.mode == "target" and e1 >= target_h * 60.0:
            # one pack of the whole budget already meets the target: its endurance is no
            # comparison (it would read as a negative "improvement")
            improvement = float("nan")
    else:
        best = {
            "stages": None,
            "total_battery_mass_kg": None,
            "endurance_min": None,
            "takeoff_mass_kg": None,
        }
        improvement = float("nan")
    details = r["details"]
    counts = r["detail_counts"].astype(int)
    base.update(
        stage_counts=r["stage_counts"].astype(int).tolist(),
        total_battery_mass_kg=[
            _num(v) if f or (mission.mode == "target" and o) else None
            for v, f, o in zip(total, feasible, closed, strict=True)
        ],
        endurance_min=[
            _num(v) if f or mission.mode == "target" else None
            for v, f in zip(e_min, feasible, strict=True)
        ],
        feasible=feasible.tolist(),
        infeasible_reason=[reason_text(s) or None for s in status],
        best=best,
        single_battery={
            "battery_mass_kg": _num(budget_kg),
            "endurance_min": _num(e1),
            "infeasible_reason": reason_text(int(r["single_status"])) or None,
        },
        improvement_pct=_num(improvement),
        best_stages_detail=_stage_rows(details, 0, int(counts[0])) if bi >= 0 else [],
        power_vs_time={
            str(int(c)): _stage_rows(details, k + 1, int(c), dry_kg + cfg.losses.rack_mass_kg)
            for k, c in enumerate(counts[1:])
        },
        hover_at_takeoff=_hover_summary(cfg, models, r, bi),
        constraints=_constraints(cfg, models, r, bi, sized),
    )
    base["warnings"] = _design_warnings(cfg, models, r, bi, int(counts[0]))
    dl = base["hover_at_takeoff"]["disk_loading_N_m2"]
    if dl is not None and not DISK_LOADING_N_M2[0] <= dl <= DISK_LOADING_N_M2[1]:
        base["warnings"].append(
            f"disk loading {dl:.4g} N/m^2 at take-off is outside {DISK_LOADING_N_M2[0]:g}-"
            f"{DISK_LOADING_N_M2[1]:g} N/m^2, the span of multirotors that fly (rotor.radius_m "
            f"= {float(models.rotor.radius_m):g} m for {cfg.vehicle.n_rotors} rotors lifting "
            f"{cfg.vehicle.takeoff_mass_kg:g} kg): check the units of the radius and the mass"
        )
    if cfg.vehicle.parts == "given":  # scaled parts size the frame for the rotors themselves
        frame = frame_size_warning(
            cfg.vehicle.n_rotors, float(models.rotor.radius_m), cfg.vehicle.takeoff_mass_kg
        )
        if frame:
            base["warnings"].append(frame)
    if mission.mode == "target":
        base["target_endurance_min"] = mission.target_endurance_min
        if closure:
            # each count's own solved take-off mass (null where it does not close)
            base["takeoff_mass_kg"] = [
                _num(w) if o else None for w, o in zip(r["takeoff_mass_kg"], closed, strict=True)
            ]
        else:
            # the paper's sizing flies the budget the packs do not use as dead mass
            base["ballast_kg"] = [
                _num(budget_kg - cfg.losses.rack_mass_kg - t) if f else None
                for t, f in zip(total, feasible, strict=True)
            ]
    w_counts = base.get("takeoff_mass_kg") or [_num(w) for w in r["takeoff_mass_kg"]]
    base["takeoff_hover"] = _takeoff_hover_columns(cfg, models, r, w_counts)
    if _has_losses(cfg):
        base["losses"] = {k: v for k, v in vars(cfg.losses).items() if v is not None}
    if n_mc and n_mc > 0:
        base["uncertainty"] = _monte_carlo_block(cfg, models, target_h, n_mc, seed)
    return base


def _quick_runner(name, fn, args, static):
    return program_cache.call(name, fn, args, static, quick_compile=True)


def stored_sweep(models, target_h, plot_counts, **kwargs):
    """:func:`~stagedrone_jax.analyses.case.evaluate_sweep` through the traced programs kept on
    disk (:mod:`stagedrone_jax.io.program_cache`): how every sweep of the commands runs.

    A target-mode sweep of one design runs for milliseconds and compiles for seconds, so it is
    compiled for compile speed (``quick_compile``; its values agree with the optimised
    program's to 1e-13). A max-endurance sweep optimises every stage count's allocation and runs
    for 0.3-1 s, which the unoptimised program would make 2-4x longer: compiled as usual."""
    quick = kwargs.get("mode") == "target"
    runner = _quick_runner if quick else program_cache.call
    return evaluate_sweep(models, target_h, plot_counts, runner=runner, **kwargs)


#: what each rotor notice bit means, as a warning
#: the highest peak efficiency of a drone BLDC motor we can back with data: the best of the 21
#: KDE Direct motors (CWRU-VTOL/MotorDatabase tables, copied in data/catalogues/kde_cwru) by their
#: own circuit constants, eta_max = (1 - sqrt(I0 R / V))^2 with the listed I0 at 10 V and the
#: no-load current taken proportional to speed (so eta_max does not depend on the voltage):
#: 0.82-0.91 (KDE3510XF-475: I0 0.2 A, R 0.105 ohm); tests/test_warnings.py recomputes it
MOTOR_EFFICIENCY_PEAK = 0.91

#: disk loadings [N/m^2] of multirotors that fly: about 40 for large-rotor heavy lifters (a
#: 25 kg quad on 0.38 m rotors: 540 N over 4 x 0.45 m^2) to a few hundred for small racers
#: (5 in props: ~200); the bounds are a decade outside that, to catch a unit slip (a radius
#: in inches or cm, a mass in g), not to judge a design
DISK_LOADING_N_M2 = (5.0, 2000.0)


#: a frame heavier than this fraction of the take-off mass, for rotors that must not overlap,
#: means a rotor too large for the vehicle: the bound is set to catch a unit slip (a radius in
#: inches or cm), not to judge a design, like DISK_LOADING_N_M2
FRAME_SHARE_LIMIT = 0.5


# The report's checks below evaluate a handful of component methods once each. Called
# eagerly, every array operation inside is dispatched (and looked up in the compilation cache)
# on its own: some 30 of them, a tenth of a warm sweep's wall time. Each wrapper is one program.


@eqx.filter_jit
def _outside_data(pack, capacity_mAh):
    return pack.outside_data(capacity_mAh)


@eqx.filter_jit
def _implied_efficiency_exceeds_one(motor, shaft_power_W, thrust_N, rpm, voltage_V):
    return motor.implied_efficiency_exceeds_one(shaft_power_W, thrust_N, rpm, voltage_V)


@eqx.filter_jit
def _solidity(rotor):
    return rotor.solidity


_arm_length_m = jax.jit(arm_length_m)


@jax.jit
def _frame_mass_kg(thrust_max_N, arm_m, n_arms):
    return FrameModel().frame_mass_kg(thrust_max_N, arm_m, n_arms)


def frame_size_warning(n_rotors: int, radius_m: float, takeoff_mass_kg: float) -> str | None:
    """The rotor-to-frame sanity notice: ``n_rotors`` rotors of ``radius_m`` [m] need arms of
    at least L = R (1 + 0.1) / sin(pi / n) (no overlap, 10 % clearance), and arms in bending at a
    thrust-to-weight of 2 plus the body scaled with them (components/scaling.py ``FrameModel``,
    Budinger et al. 2020 / FAST-UAV) weigh a frame mass; above :data:`FRAME_SHARE_LIMIT` of the
    take-off mass [kg] the message says so (None otherwise)."""
    arm = float(_arm_length_m(radius_m, n_rotors))
    thrust_max = 2.0 * takeoff_mass_kg * G0 / n_rotors
    frame_kg = float(_frame_mass_kg(thrust_max, arm, n_rotors))
    if frame_kg <= FRAME_SHARE_LIMIT * takeoff_mass_kg:
        return None
    return (
        f"rotor.radius_m = {radius_m:g} m is large for a {takeoff_mass_kg:g} kg vehicle: "
        f"{n_rotors} rotors that do not overlap need arms of at least {arm:.3g} m, and a frame "
        f"of that size (arms sized in bending at thrust-to-weight 2, docs/scaling.md) would "
        f"weigh about {frame_kg:.3g} kg, more than {FRAME_SHARE_LIMIT:.0%} of the take-off "
        "mass: check the units of the radius"
    )


#: hover throttle window: ArduPilot's documentation gives the learnt hover throttle
#: (MOT_THST_HOVER) as "usually between 0.2 and 0.6" (ArduPilot/ardupilot_wiki,
#: copter/source/docs/ac_throttlemid.rst); above it the control margin is small, below it the
#: motors are oversized
HOVER_THROTTLE_WINDOW = (0.2, 0.6)
#: a limit within this fraction of the value counts as active (binding)
ACTIVE_REL = 0.01


def _tip_mach(rpm, radius_m: float, sound_m_s: float):
    """Blade tip Mach number at ``rpm`` (scalars or numpy arrays)."""
    return rpm * math.pi / 30.0 * radius_m / sound_m_s


def _figure_of_merit(thrust_N: float, shaft_W: float, rho: float, area_m2: float) -> float:
    """Ideal induced power T^1.5 / sqrt(2 rho A) over the shaft power (momentum theory)."""
    return thrust_N**1.5 / math.sqrt(2.0 * rho * area_m2) / shaft_W


def _limit(name, value, limit, kind, source) -> dict:
    """One physical limit of the best design: ``kind`` "max" (value <= limit holds) or "min";
    ``active`` when the value is within 1 % of the limit or beyond it. Without a value or a
    finite limit: reported, neither holding nor binding (``ok`` None)."""
    has_limit = limit is not None and math.isfinite(limit)
    known = value is not None and has_limit
    ok = (value <= limit if kind == "max" else value >= limit) if known else None
    near = known and abs(value - limit) <= ACTIVE_REL * abs(limit)
    return {
        "name": name,
        "value": None if value is None else _num(value),
        "limit": _num(limit) if has_limit else None,  # shown even when no value is known
        "kind": kind,
        "ok": None if ok is None else bool(ok),
        "active": bool(near or ok is False),
        "source": source,
    }


@jax.jit
def _full_throttle_solve(rotor, polar, atmosphere, options, motor, volts):
    """The full-throttle operating point of a rotor on a motor with a full-throttle line
    (:func:`_full_throttle`; module-level jit: compiled once per process, on first use)."""

    def excess_Nm(rpm):
        rotor_Nm = hover(rotor, polar, rpm, atmosphere, options, check=False).torque_Nm
        return motor.full_throttle_torque_Nm(volts, rpm) - rotor_Nm

    # the motor's torque falls linearly to 0 at its no-load speed Kv (V - I0 R), where the
    # rotor still needs torque; at 5 % of it the motor is near its stall torque
    rpm_free = motor.full_throttle_no_load_rpm(volts)
    rpm, bracketed = illinois(excess_Nm, 0.05 * rpm_free, rpm_free, 60)
    perf = hover(rotor, polar, rpm, atmosphere, options, check=False)
    return {
        "rpm": rpm,
        "thrust_N": perf.thrust_N,
        "torque_Nm": perf.torque_Nm,
        "motor_torque_Nm": motor.full_throttle_torque_Nm(volts, rpm),
        "current_A": motor.full_throttle_current_A(volts, rpm),
        "status": perf.status,
        "bracketed": bracketed,
    }


def _full_throttle(models) -> dict | str:
    """The full-throttle hover point of one rotor on a circuit motor (Kv, R, I0), or the reason
    there is none (a string: ``"no circuit"`` for a motor model without a circuit).

    Full throttle: the ESC passes the whole nominal pack voltage, V_m = V_pack (an ideal ESC, no
    pack sag, as the package's throttle = V_m / V_pack). The first-order DC circuit
    (components/motor.py ``CircuitMotor.full_throttle_current_A`` / ``full_throttle_torque_Nm``)
    then gives the current I = (V - omega / Kv_SI) / R and
    the shaft torque Q_m = (I - I0) / Kv_SI, falling linearly with speed; the rotor's BEMT torque
    (aero/bemt.py ``hover``) rises with it. The rotor runs where they are equal: one root on
    (0.05, 1) x the no-load speed, found by Illinois (numerics/rootfind.py). Returns rpm, thrust
    per rotor [N], rotor and motor torque [N m], current per motor [A], the BEMT status and
    whether the root was bracketed; a solve that did not close (torques apart by more than
    1e-6 relative, sqrt(eps) in float32) or a failed rotor is a reason, never a number. Whether
    the motor has a full throttle at all, and why not, is the motor's own
    ``full_throttle_reason``."""
    motor = models.motor
    reason = motor.full_throttle_reason(models.pack.nominal_voltage_V)
    if reason is not None:
        return reason
    out = _full_throttle_solve(
        models.rotor,
        models.polar,
        models.atmosphere,
        models.options,
        motor,
        models.pack.nominal_voltage_V,
    )
    rtol = max(1e-6, math.sqrt(float(np.finfo(np.asarray(out["torque_Nm"]).dtype).eps)))
    out = {k: np.asarray(v).item() for k, v in out.items()}
    q = out["torque_Nm"]
    converged = out["bracketed"] and abs(out["motor_torque_Nm"] - q) <= rtol * max(abs(q), 1e-12)
    if not converged or int(out["status"]) & int(FAILURE_BITS) or not out["thrust_N"] > 0:
        return (
            f"the full-throttle solve failed (bracketed {bool(out['bracketed'])}, rotor status "
            f"{int(out['status'])}, torque {out['motor_torque_Nm']:.4g} vs {q:.4g} N m)"
        )
    return out


def _thrust_to_weight_row(cfg, models, takeoff_kg: float, point) -> dict:
    """Full-throttle thrust of all rotors / take-off weight, against ``vehicle.thrust_to_weight``
    (default 2: the control margin the scaled parts are sized for, system/parts.py; a T/W of 2
    leaves half the thrust for control at hover, the figure of heavy-lift multirotors, e.g.
    https://fpvhandbook.com/fundamentals/physics-of-flight: "Cinematic / heavy 2 - 3").
    A circuit motor: :func:`_full_throttle`; another motor model: ``motor.max_thrust_N`` when
    given, else no value (the model has no full throttle). ``point``: :func:`_full_throttle`."""
    n_rot = int(cfg.vehicle.n_rotors)
    weight_N = takeoff_kg * G0
    limit = float(cfg.vehicle.thrust_to_weight)
    cite = f"vehicle.thrust_to_weight (default {limit:g}, the usual multirotor control margin)"
    if isinstance(point, dict):
        motor = models.motor
        i_max = float(motor.max_current_A)
        over = (
            f"; above the motor's current limit {i_max:.4g} A"
            if math.isfinite(i_max) and point["current_A"] > i_max
            else ""
        )
        return _limit(
            "thrust_to_weight_full_throttle",
            n_rot * point["thrust_N"] / weight_N,
            limit,
            "min",
            f"{cite}; weight at the take-off mass {takeoff_kg:.4g} kg; full throttle of the "
            "circuit motor at the nominal "
            f"{float(models.pack.nominal_voltage_V):.4g} V (V_m = V_pack): the rotor's BEMT "
            f"torque equals the motor's at {point['rpm']:.5g} rpm, {point['thrust_N']:.5g} N per "
            f"rotor, {point['current_A']:.4g} A per motor{over}",
        )
    t_max = float(models.motor.max_thrust_N)
    if point == NO_CIRCUIT and math.isfinite(t_max):
        return _limit(
            "thrust_to_weight_full_throttle",
            n_rot * t_max / weight_N,
            limit,
            "min",
            f"{cite}; weight at the take-off mass {takeoff_kg:.4g} kg; motor.max_thrust_N = "
            f"{t_max:g} N per rotor (this motor model has no "
            "circuit: its rated maximum thrust stands for full throttle)",
        )
    why = (
        f"motor.model has no circuit (Kv, R, I0) and motor.max_thrust_N is not set: the "
        f"full-throttle thrust cannot be computed; {cite}"
        if point == NO_CIRCUIT
        else f"{point}; {cite}"
    )
    return _limit("thrust_to_weight_full_throttle", None, limit, "min", why)


def _esc_current_rows(models, sized, p_motor_W: float, full_throttle) -> list[dict]:
    """The current per ESC against its rating: at the take-off hover and, with a circuit motor,
    at full throttle (:func:`_full_throttle`). The scaled ESC is rated for the motor's
    electrical power at the full-throttle thrust it is sized for (system/parts.py
    ``size_parts``: ``esc_power_W``); currents are power / nominal pack voltage (the
    battery-side current of an ideal ESC, as the motor's current limit here; at full throttle,
    V_m = V_pack, that is the motor current itself)."""
    volts = float(models.pack.nominal_voltage_V)
    if sized is None:
        return [
            _limit(
                "esc_current_A",
                None,
                None,
                "max",
                "vehicle.parts = 'given': no ESC rating is known (the scaled parts rate it)",
            )
        ]
    rating_W = float(sized.esc_power_W)
    rated = (
        f"ESC rated {rating_W:.4g} W (system/parts.py: the motor's electrical power at the "
        f"full-throttle thrust it is sized for) / {volts:.4g} V"
    )
    rows = [
        _limit(
            "esc_current_A",
            p_motor_W / volts,
            rating_W / volts,
            "max",
            f"{rated}; value: take-off hover motor power / V",
        )
    ]
    if isinstance(full_throttle, dict):
        rows.append(
            _limit(
                "esc_current_full_throttle_A",
                full_throttle["current_A"],
                rating_W / volts,
                "max",
                f"{rated}; value: the motor current at full throttle "
                f"({full_throttle['rpm']:.5g} rpm, V_m = V_pack)",
            )
        )
    return rows


def _rotor_spacing_row(cfg, models, sized) -> dict:
    """Adjacent rotor centres 2 L sin(pi/n) against 2 R (1 + clearance): the no-overlap rule of
    components/scaling.py (``arm_length_m``, ``rotor_spacing_margin_m``; FAST-UAV's arm length
    at zero clearance) with the clearance the scaled parts use (system/parts.py ``PartsModel``,
    default 0.1). The arm length is known for scaled parts only; for given parts the source
    gives the arm length the rule needs."""
    n_rot = int(cfg.vehicle.n_rotors)
    radius = float(models.rotor.radius_m)
    clearance = float(PartsModel.default().clearance)
    need_m = 2.0 * radius * (1.0 + clearance)
    rule = (
        f"no overlap with {clearance:.0%} clearance, 2 R (1 + {clearance:g}) = {need_m:.4g} m "
        "(components/scaling.py arm_length_m)"
    )
    if sized is None:
        arm = float(_arm_length_m(radius, n_rot, clearance))
        return _limit(
            "rotor_spacing_m",
            None,
            need_m,
            "min",
            f"vehicle.parts = 'given': the arm length is not known; {n_rot} rotors of R = "
            f"{radius:g} m need arms (hub to rotor axis) of at least R (1 + {clearance:g}) / "
            f"sin(pi / {n_rot}) = {arm:.4g} m; {rule}",
        )
    arm = float(sized.arm_length_m)
    return _limit(
        "rotor_spacing_m",
        2.0 * arm * math.sin(math.pi / n_rot),
        need_m,
        "min",
        f"2 L sin(pi / {n_rot}) with the scaled frame's arm L = {arm:.4g} m (sized by the "
        f"rule, so it binds); {rule}",
    )


def _constraints(cfg, models, r, bi: int, sized=None) -> list[dict]:
    """The best design's physical limits, each with its value, limit and whether it holds and
    binds (issue 14 item 4), over its stages (the first, heaviest, stage sets most):
    tip Mach (``optimize.max_tip_mach``), blade loading C_T/sigma against the model's stall
    flag and against the polar's own maximum lift (C_T/sigma = cl_mean / 6, blade-element
    theory for a uniform lift coefficient: Leishman, Principles of Helicopter Aerodynamics,
    2nd ed., ch. 3), the motor's current, power and thrust limits, the pack C-rate
    (``losses.max_c_rate``), the pack capacities against the pack model's data, the hover
    throttle (circuit motors) against :data:`HOVER_THROTTLE_WINDOW`, the blade aspect ratio
    (reported; no limit is cited), the thrust-to-weight margin at full throttle
    (:func:`_thrust_to_weight_row`), the current per ESC against its rating
    (:func:`_esc_current_rows`) and the rotor spacing on the frame (:func:`_rotor_spacing_row`).
    ``sized``: the :class:`~stagedrone_jax.system.parts.SizedParts` of ``vehicle.parts =
    'scaled'`` (rebuilt from ``cfg`` when not given)."""
    if bi < 0:
        return []
    if sized is None and cfg.vehicle.parts == "scaled":
        sized = build_models_and_parts(cfg)[1]
    d = r["details"]
    n = int(r["stage_counts"][bi])
    thrust = np.asarray(d.thrust_N[0][:n], float)
    rpm = np.asarray(d.rpm[0][:n], float)
    p_elec = np.asarray(d.electrical_power_W[0][:n], float)
    cap = np.asarray(d.capacity_mAh[0][:n], float)
    rot = models.rotor
    radius = float(rot.radius_m)
    sigma = float(_solidity(rot))
    atm = models.atmosphere
    rho, a_sound = float(atm.density_kg_m3), float(atm.speed_of_sound_m_s)
    omega = rpm * math.pi / 30.0
    area = math.pi * radius**2
    ct_s = thrust / (rho * area * (omega * radius) ** 2) / sigma
    volts = float(models.pack.nominal_voltage_V)
    out = [
        _limit(
            "tip_mach",
            float(np.max(_tip_mach(rpm, radius, a_sound))),
            float(cfg.optimize.max_tip_mach),
            "max",
            "optimize.max_tip_mach",
        ),
        _limit(
            "blade_loading_ct_over_sigma",
            float(np.max(ct_s)),
            float(models.vehicle.stall_ct_over_sigma),
            "max",
            "the model's stall flag (vehicle stall_ct_over_sigma)",
        ),
    ]
    # the polar's own maximum lift at the Reynolds number of the 0.75 R station in hover
    chord = sigma * math.pi * radius / float(rot.n_blades)
    re75 = rho * 0.75 * float(omega[0]) * radius * chord / float(atm.viscosity_Pa_s)
    pol = models.polar.polar_at(0.75)  # the section at 0.75 R (a plain Polar: itself)
    cl = np.asarray(pol.cl, float)
    row = int(
        np.clip(
            round((math.log10(re75) - float(pol.log10_re_min)) / float(pol.dlog10_re)),
            0,
            cl.shape[0] - 1,
        )
    )
    alpha = -math.pi + np.arange(cl.shape[1]) * 2.0 * math.pi / cl.shape[1]
    data = (alpha >= float(pol.alpha_data_lo_rad)) & (alpha <= float(pol.alpha_data_hi_rad))
    data &= np.abs(alpha) <= math.radians(30.0)  # the attached-flow peak, not the post-stall
    cl_max = float(np.max(cl[row][data])) if data.any() else None
    out.append(
        _limit(
            "blade_loading_vs_polar_cl_max",
            float(np.max(ct_s)),
            None if cl_max is None else cl_max / 6.0,
            "max",
            f"polar cl_max {cl_max:.3g} at Re {re75:.3g} (0.75 R) / 6"
            if cl_max is not None
            else "polar",
        )
    )
    motor = models.motor
    th = r["takeoff_hover"]
    k = max(bi, 0)
    p_motor = float(th["motor_power_W"][k])  # the motor's input at take-off: the heaviest stage
    out += [
        _limit(
            "battery_current_per_motor_A",
            p_motor / volts,
            float(motor.max_current_A),
            "max",
            "motor.max_current_A (P / V at the motor's input, as the model's limit flag)",
        ),
        _limit("motor_power_W", p_motor, float(motor.max_power_W), "max", "motor.max_power_W"),
        _limit(
            "motor_thrust_N",
            float(np.max(thrust)),
            float(motor.max_thrust_N),
            "max",
            "motor.max_thrust_N",
        ),
    ]
    c_rate = (p_elec / volts) / np.where(cap > 0, cap / 1000.0, np.inf)
    out.append(
        _limit(
            "pack_c_rate_per_h",
            float(np.max(c_rate)),
            float(models.losses.max_c_rate_per_h),
            "max",
            "losses.max_c_rate",
        )
    )
    lo, hi = (float(x) for x in np.asarray(models.pack.capacity_range_mAh, float))
    out.append(
        _limit(
            "pack_capacity_min_mAh",
            float(np.min(cap)),
            lo if lo > 0 else None,
            "min",
            "the pack model's data",
        )
    )
    out.append(
        _limit(
            "pack_capacity_max_mAh",
            float(np.max(cap)),
            hi if math.isfinite(hi) and hi > 0 else None,
            "max",
            "the pack model's data",
        )
    )
    throttle = float(th["motor_voltage_V"][k]) / volts
    if math.isfinite(throttle):
        t_lo, t_hi = HOVER_THROTTLE_WINDOW
        for kind, limit in (("max", t_hi), ("min", t_lo)):
            out.append(
                _limit(
                    f"hover_throttle_{kind}",
                    throttle,
                    limit,
                    kind,
                    f"ArduPilot's usual hover throttle, {t_lo:g}-{t_hi:g}",
                )
            )
    aspect = float(rot.n_blades) * (1.0 - float(rot.root_cutout)) / (math.pi * sigma)
    out.append(
        _limit(
            "blade_aspect_ratio",
            aspect,
            None,
            "min",
            "(1 - r0) R / mean chord; reported, no cited limit",
        )
    )
    full = _full_throttle(models)
    out.append(_thrust_to_weight_row(cfg, models, float(r["takeoff_mass_kg"][bi]), full))
    out += _esc_current_rows(models, sized, p_motor, full)
    out.append(_rotor_spacing_row(cfg, models, sized))
    return out


def _hover_summary(cfg, models, r, bi: int) -> dict:
    """The hover point at take-off (the best design's take-off mass with closure sizing) in the
    quantities a propulsion calculator reports: per-rotor thrust, shaft power and speed, blade
    loading, disk loading, tip Mach, figure of merit (ideal induced power T^1.5 / sqrt(2 rho A)
    over shaft power, momentum theory), and, for the best design, the electrical power, the
    power loading [g/W], the battery current and the packs' energy per kg."""
    n_rot = cfg.vehicle.n_rotors
    radius = float(models.rotor.radius_m)
    rho = float(models.atmosphere.density_kg_m3)
    area = math.pi * radius**2
    w = float(r["takeoff_mass_kg"][max(bi, 0)])
    thrust = w * G0 / n_rot
    shaft = float(r["hover_shaft_power_W"])
    rpm = float(r["hover_rpm"])
    out = {
        "takeoff_mass_kg": _num(w),
        "thrust_per_rotor_N": _num(thrust),
        "shaft_power_per_rotor_W": _num(shaft),
        "rpm": _num(rpm),
        "ct_over_sigma": _num(r["hover_ct_over_sigma"]),
        "disk_loading_N_m2": _num(thrust / area),
        "tip_mach": _num(_tip_mach(rpm, radius, float(models.atmosphere.speed_of_sound_m_s))),
        "figure_of_merit": _num(_figure_of_merit(thrust, shaft, rho, area)) if shaft > 0 else None,
    }
    th = r["takeoff_hover"]
    k = max(bi, 0)
    volts = float(models.pack.nominal_voltage_V)
    out.update(
        motor_power_per_rotor_W=_num(th["motor_power_W"][k]),
        motor_current_A=_num(th["motor_current_A"][k]),
        hover_throttle=_num(th["motor_voltage_V"][k] / volts),
    )
    if bi >= 0:
        d = r["details"]
        p_elec = float(d.electrical_power_W[0][0])  # the best design's first stage: take-off
        n = int(r["stage_counts"][bi])
        cap = np.asarray(d.capacity_mAh[0][:n])
        packs = np.asarray(d.pack_mass_kg[0][:n])
        energy = float(cap.sum()) * volts / 1000.0
        usable = energy * float(cfg.losses.usable_fraction)
        out.update(
            electrical_power_W=_num(p_elec),
            power_per_mass_W_per_kg=_num(p_elec / w),
            power_loading_g_per_W=_num(w * 1000.0 / p_elec) if p_elec > 0 else None,
            battery_current_A=_num(p_elec / volts),
            packs_energy_Wh=_num(energy),
            packs_specific_energy_Wh_kg=_num(energy / float(packs.sum()))
            if packs.sum() > 0
            else None,
            packs_usable_specific_energy_Wh_kg=_num(usable / float(packs.sum()))
            if packs.sum() > 0
            else None,
        )
    return out


#: per stage count, the hover at take-off (sweep.csv columns; the rotor and motor alone: per
#: rotor, at the motor's input, before the ESC, the pack's resistance and the hotel load)
TAKEOFF_HOVER_COLUMNS = (
    "hover_rpm",
    "hover_tip_mach",
    "hover_figure_of_merit",
    "hover_shaft_power_per_rotor_W",
    "hover_motor_power_per_rotor_W",
    "hover_motor_W_per_kg",
    "hover_motor_g_per_W",
    "hover_motor_current_A",
    "hover_throttle",
)


def _takeoff_hover_columns(cfg, models, r, takeoff_kg) -> dict[str, list]:
    """The :data:`TAKEOFF_HOVER_COLUMNS` per stage count (null where the count has no take-off
    mass, or the motor model does not know its current and voltage): figure of merit T^1.5 /
    sqrt(2 rho A) / P_shaft (momentum theory); W/kg and g/W of the whole vehicle's motor input
    power; throttle = the motor terminal voltage over the nominal pack voltage (an ideal ESC's
    duty cycle)."""
    th = r["takeoff_hover"]
    n_rot = cfg.vehicle.n_rotors
    radius = float(models.rotor.radius_m)
    area = math.pi * radius**2
    rho = float(models.atmosphere.density_kg_m3)
    a_sound = float(models.atmosphere.speed_of_sound_m_s)
    volts = float(models.pack.nominal_voltage_V)
    cols: dict[str, list] = {c: [] for c in TAKEOFF_HOVER_COLUMNS}
    for j, w in enumerate(takeoff_kg):
        shaft = float(th["shaft_power_W"][j])
        rpm = float(th["rpm"][j])
        p_m = float(th["motor_power_W"][j])
        ok = w is not None and shaft > 0 and p_m > 0
        thrust = w * G0 / n_rot if ok else 0.0
        vals = {
            "hover_rpm": rpm,
            "hover_tip_mach": _tip_mach(rpm, radius, a_sound),
            "hover_figure_of_merit": _figure_of_merit(thrust, shaft, rho, area) if ok else None,
            "hover_shaft_power_per_rotor_W": shaft,
            "hover_motor_power_per_rotor_W": p_m,
            "hover_motor_W_per_kg": n_rot * p_m / w if ok else None,
            "hover_motor_g_per_W": w * 1000.0 / (n_rot * p_m) if ok else None,
            "hover_motor_current_A": float(th["motor_current_A"][j]),
            "hover_throttle": float(th["motor_voltage_V"][j]) / volts,
        }
        for c in TAKEOFF_HOVER_COLUMNS:
            v = vals[c] if ok else None
            cols[c].append(None if v is None else _num(v))
    return cols


def _design_warnings(cfg, models, r, bi: int, n_best: int) -> list[str]:
    """What the answer should not be trusted for without a look: the best stage count at the
    end of the sweep, the best design's packs outside the data of the pack model, a motor model
    implying an efficiency above 1, and a single pack that already meets the target."""
    out = []
    max_stages = cfg.mission.max_stages
    if bi < 0:
        return out
    n = int(r["stage_counts"][bi])
    if n == max_stages and max_stages > 1:
        out.append(
            f"the best stage count is the largest swept (I = {n} = mission.max_stages): the "
            "optimum may lie beyond it; raise mission.max_stages"
        )
    e1 = float(r["single_endurance_h"]) * 60.0
    target = cfg.mission.target_endurance_min
    if cfg.mission.mode == "target" and e1 >= target:
        total = np.asarray(r["total_battery_mass_kg"])
        one = (
            f"; one pack for the target weighs {float(total[0]):.3f} kg, the best ({n} packs) "
            f"{float(total[bi]):.3f} kg"
            if int(r["status"][0]) == 0
            else ""
        )
        out.append(
            f"one pack of the whole battery budget already flies {e1:.1f} min, at least the "
            f"target {target:g} min: staging saves pack mass here, not endurance (no "
            f"improvement is reported){one}"
        )
    d = r["details"]
    cap = np.asarray(d.capacity_mAh[0][:n_best])
    outside = np.asarray(_outside_data(models.pack, cap))
    if outside.any():
        lo, hi = (float(v) for v in np.asarray(models.pack.capacity_range_mAh))
        out.append(
            f"{int(outside.sum())} of {n_best} packs of the best design lie outside the pack "
            f"model's data ({lo:.0f}-{hi:.0f} mAh; capacities {cap.min():.0f}-{cap.max():.0f} "
            "mAh): their masses are extrapolated"
        )
    notices = int(r.get("curve_notices", 0))
    if notices:
        what = "; ".join(text for bit, text in NOTICE_TEXT.items() if notices & int(bit))
        out.append(
            f"the rotor model ran outside its polar's data at some thrusts of the power curve "
            f"(half the dry weight to 105 % of take-off): {what}; `stagedrone rotor` shows where"
        )
    motor = models.motor
    eta = getattr(motor, "efficiency", None)
    # a table's efficiencies (a circuit motor's `efficiency` is a method); numpy, not a JAX op
    tabled = motor.has_efficiency and eta is not None
    eta_max = float(np.max(np.asarray(eta))) if tabled else None
    if eta_max is not None and eta_max > MOTOR_EFFICIENCY_PEAK:
        out.append(
            f"motor efficiency {eta_max:.3g} is above {MOTOR_EFFICIENCY_PEAK:g}, the "
            "highest peak efficiency of 21 KDE drone motors by their own circuit constants "
            "(stagedrone_jax/data/catalogues/kde_cwru): a calibration that needs it is making up "
            "for another model's error (the pack energy, the rotor)"
        )
    volts = float(models.pack.nominal_voltage_V)
    over = np.asarray(
        _implied_efficiency_exceeds_one(
            motor,
            np.asarray(d.shaft_power_W[0][:n_best]),
            np.asarray(d.thrust_N[0][:n_best]),
            np.asarray(d.rpm[0][:n_best]),
            np.asarray(volts),  # an array: traced, not a static of the program
        )
    )
    if over.any():
        out.append(
            f"the motor model draws less electrical power than the rotor's shaft power at "
            f"{int(over.sum())} of {n_best} stages (an implied efficiency above 1): the motor "
            "table and the rotor model disagree (a table measured with another propeller?)"
        )
    return out


def _dry_split(vehicle, dry_kg: float, sized) -> dict:
    """The dry mass as the config splits it [kg]: payload, frame, propulsion and the rest; with
    scaled parts, the sized motors, ESCs, blades and frame."""
    if sized is not None:
        parts = {
            "payload": vehicle.payload_kg,
            "other": vehicle.other_kg,
            "motors": float(sized.motors_kg),
            "escs": float(sized.escs_kg),
            "blades": float(sized.blades_kg),
            "frame": float(sized.frame_kg),
        }
        return {k: _num(v) for k, v in parts.items()}
    parts = {"payload": vehicle.payload_kg, "frame": vehicle.frame_kg}
    parts["propulsion"] = vehicle.propulsion_kg
    given = sum(v for v in parts.values() if v is not None)
    parts["other"] = dry_kg - given
    return {k: (None if v is None else _num(v)) for k, v in parts.items()}


def _ballast(usable_budget_kg: float, total_kg, feasible: bool, closure: bool) -> dict:
    """The best design's unused battery budget [kg] (``usable_budget_kg``: the budget less the
    pack rack): 0 by construction with closure sizing, dead mass flown with the paper's fixed
    take-off mass."""
    if closure:
        return {"ballast_kg": 0.0}
    return {"ballast_kg": _num(usable_budget_kg - float(total_kg)) if feasible else None}


def _has_losses(cfg) -> bool:
    return cfg.losses != LossesConfig()


def _monte_carlo_block(cfg, models, target_h, n_samples, seed):
    mission = cfg.mission
    target_min = (
        mission.target_endurance_min
        if mission.mode == "target"
        else cfg.uncertainty.target_endurance_min
    )
    try:
        mc = monte_carlo(
            models,
            mode=mission.mode,
            target_h=target_h,
            max_stages=mission.max_stages,
            n_samples=int(n_samples),
            seed=cfg.uncertainty.seed if seed is None else int(seed),
            spreads=build_spreads(cfg),
            target_min=target_min,
            runner=program_cache.call,
        )
    except ValueError as exc:
        raise ConfigError(
            str(cfg.source_path or "<config>"), "uncertainty.motor_efficiency_rel_std", str(exc)
        ) from None
    for key in ("mean", "std", "p05", "p50", "p95"):
        mc[key] = [None if v is None else _num(v) for v in mc[key]]
    mc["spreads"] = {k: (None if v is None else _num(v)) for k, v in mc["spreads"].items()}
    mc["feasible_fraction"] = [_num(v) for v in mc["feasible_fraction"]]
    if mc["p_meets_target"] is not None:
        mc["p_meets_target"] = [_num(v) for v in mc["p_meets_target"]]
    return mc


# ------------------------------------------------------------------------------------------
# Writing
# ------------------------------------------------------------------------------------------


def sweep_csv(doc) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head = ["stages", "total_battery_mass_kg", "endurance_min", "feasible", "reason"]
    mc = doc.get("uncertainty")
    mc_cols = ["p05", "p50", "p95", "feasible_fraction", "p_meets_target"]
    mc_index = {}
    if mc:
        q = mc["quantity"]
        head += [f"mc_{q}_p05", f"mc_{q}_p50", f"mc_{q}_p95", "mc_feasible_fraction"]
        head += ["mc_p_meets_target"]
        mc_index = {c: j for j, c in enumerate(mc["stage_counts"])}
    extra = [k for k in ("takeoff_mass_kg", "ballast_kg") if k in doc]
    head[3:3] = extra
    hover = doc.get("takeoff_hover") or {}
    head += list(hover)
    w.writerow(head)
    for j, row in enumerate(
        zip(
            doc["stage_counts"],
            doc["total_battery_mass_kg"],
            doc["endurance_min"],
            *(doc[k] for k in extra),
            doc["feasible"],
            doc["infeasible_reason"],
            strict=True,
        )
    ):
        row = list(row)
        if mc:
            m = mc_index.get(row[0])
            for c in mc_cols:
                vals = mc.get(c)
                row.append(None if m is None or vals is None else vals[m])
        row += [vals[j] for vals in hover.values()]
        w.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def summary_table(doc, max_rows: int = 12) -> str:
    """Text table for the terminal: selected stage counts and the best."""
    counts = doc["stage_counts"]
    picks = sorted(
        {1, 2, 3, 5, 10, 20, 50, 100, 200, 500, counts[-1]}
        | ({doc["best"]["stages"]} if doc["best"]["stages"] else set())
    )
    picks = [p for p in picks if p in counts][:max_rows]
    sizing = f"  sizing {doc['sizing']}" if "sizing" in doc else ""
    extra = [k for k in ("takeoff_mass_kg", "ballast_kg") if k in doc]
    titles = {"takeoff_mass_kg": "takeoff_kg", "ballast_kg": "ballast_kg"}
    lines = [
        f"case {doc['case']}  mode {doc['mode']}{sizing}",
        f"{'stages':>7} {'battery_kg':>11} {'endurance_min':>14}"
        + "".join(f" {titles[k]:>11}" for k in extra)
        + "  status",
    ]

    def kg(v):
        return "-" if v is None else f"{v:.3f}"

    for p in picks:
        i = counts.index(p)
        e = doc["endurance_min"][i]
        reason = doc["infeasible_reason"][i] or "feasible"
        mark = "  <- best" if p == doc["best"]["stages"] else ""
        es = "-" if e is None else f"{e:.1f}"
        cols = "".join(f" {kg(doc[k][i]):>11}" for k in extra)
        lines.append(
            f"{p:>7} {kg(doc['total_battery_mass_kg'][i]):>11} {es:>14}{cols}  {reason}{mark}"
        )
    sb = doc["single_battery"]
    sb_mass = "-" if sb.get("battery_mass_kg") is None else f"{sb['battery_mass_kg']:.3f}"
    sb_end = "-" if sb.get("endurance_min") is None else f"{sb['endurance_min']:.1f}"
    sb_text = f"single battery: {sb_mass} kg, {sb_end} min"
    if sb.get("infeasible_reason"):
        sb_text += f" (infeasible: {sb['infeasible_reason']})"
    if doc["best"]["stages"] is None:
        lines.append(f"{sb_text}; no feasible stage count")
    elif doc["improvement_pct"] is not None:
        lines.append(f"{sb_text}; improvement {doc['improvement_pct']:.1f} %")
    else:
        lines.append(sb_text)
    split = doc["inputs"].get("dry_mass_split_kg") or {}
    named = {k: v for k, v in split.items() if v is not None and k != "other"}
    if "motors" in split or set(named) - {"payload"}:
        parts = " + ".join(f"{k} {v:.3f}" for k, v in split.items() if v is not None)
        lines.append(f"dry mass {doc['inputs']['dry_mass_kg']:.3f} kg = {parts}")
    h = doc.get("hover_at_takeoff") or {}
    if h.get("electrical_power_W") is not None:
        lines.append(
            f"hover at take-off ({h['takeoff_mass_kg']:.3f} kg): {h['thrust_per_rotor_N']:.2f} N "
            f"per rotor, {h['rpm']:.0f} rpm, tip Mach {h['tip_mach']:.2f}, FM "
            f"{h['figure_of_merit']:.2f}, {h['electrical_power_W']:.0f} W electrical "
            f"({h['power_per_mass_W_per_kg']:.1f} W/kg, {h['power_loading_g_per_W']:.1f} g/W), "
            f"battery {h['battery_current_A']:.1f} A"
            + (
                ""
                if h.get("motor_current_A") is None
                else f", motor {h['motor_current_A']:.1f} A at throttle {h['hover_throttle']:.2f}"
            )
            + (
                ""
                if h.get("packs_specific_energy_Wh_kg") is None
                else f"; packs {h['packs_specific_energy_Wh_kg']:.0f} Wh/kg "
                f"({h['packs_usable_specific_energy_Wh_kg']:.0f} usable)"
            )
        )
    limits = doc.get("constraints") or []
    if limits:
        binding = [c for c in limits if c["active"]]
        text = "; ".join(
            f"{c['name']} {c['value']:.4g} vs {c['kind']} {c['limit']:.4g}"
            + ("" if c["ok"] else " (violated)")
            for c in binding
        )
        checked = sum(c["ok"] is not None for c in limits)
        lines.append(
            f"limits of the best design: {checked} checked, "
            + (f"active: {text}" if binding else "none active")
            + " (sweep.json: constraints)"
        )
    lines += [f"warning: {w}" for w in doc.get("warnings", [])]
    return "\n".join(lines)


def write_sweep_outputs(doc, out_dir, figures=None) -> list[pathlib.Path]:
    """sweep.json, sweep.csv and the figures; ``figures``: a started
    :class:`~.figure_worker.FigureWorker` to draw them (None: drawn here)."""
    out_dir = pathlib.Path(out_dir)
    text = dumps_json(doc)
    atomic_write_text(out_dir / "sweep.json", text)
    atomic_write_text(out_dir / "sweep.csv", sweep_csv(doc))
    drawn = plot_case(doc, out_dir) if figures is None else figures.plot_case(doc, text, out_dir)
    return [out_dir / "sweep.json", out_dir / "sweep.csv", *drawn]
