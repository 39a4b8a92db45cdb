"""Case evaluation at the public edge: jit once, vmap inside, results as plain Python.

``evaluate_sweep`` is the one compiled entry point for a case: it builds the rotor's power
curve, runs every stage count I = 1..I_max in the chosen mode, the single-battery baseline, and
the per-stage details for the best I and the plotted stage counts — all in one XLA call.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from stagedrone_jax.components.motor import electrical_power_W
from stagedrone_jax.numerics.checks import concrete, finite_nonnegative, require
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.closure import closure_stages, sweep_closure
from stagedrone_jax.system.models import Models, make_propulsion
from stagedrone_jax.system.staging import (
    StageDetail,
    best_index,
    check_mode,
    check_pack,
    run_stages,
    single_battery_endurance_h,
    sweep_max_endurance,
    sweep_target,
    uniform_durations,
)

#: how the take-off mass is set: the paper's fixed maximum (unused budget flown as ballast), or
#: solved per stage count from the dry mass up (:mod:`stagedrone_jax.system.closure`)
SIZINGS = ("fixed_takeoff", "closure")


def _details(prop, vehicle, counts, endurances_h, max_stages, takeoffs_kg=None):
    """Per-stage details of ``counts`` (forward recursion). ``takeoffs_kg``: closure sizing, each
    count flown from its own closed take-off mass."""

    def one(n, e_h, w1):
        dur, active = uniform_durations(e_h, n, max_stages)
        veh = vehicle if w1 is None else vehicle.with_takeoff_mass(w1)
        detail, total, status = run_stages(dur, active, veh, prop, check=False)
        return detail, total, status

    if takeoffs_kg is None:
        return jax.vmap(lambda n, e: one(n, e, None))(counts, endurances_h)
    return jax.vmap(one)(counts, endurances_h, takeoffs_kg)


def check_sizing(sizing, mode) -> str:
    """``sizing`` unchanged when it is one of :data:`SIZINGS` and fits ``mode`` (closure needs a
    target endurance); ValueError naming the allowed values otherwise."""
    if not (isinstance(sizing, str) and sizing in SIZINGS):
        raise ValueError(f"sizing = {sizing!r}: allowed {' or '.join(repr(s) for s in SIZINGS)}")
    if sizing == "closure" and mode != "target":
        raise ValueError(
            f"sizing = 'closure' needs mode = 'target' (a target endurance), not {mode!r}"
        )
    return sizing


def _check_sweep_inputs(
    models: Models, target_h, plot_counts, mode, max_stages, sizing="fixed_takeoff"
) -> None:
    """The inputs of :func:`evaluate_sweep`, checked in Python before the compiled call (so the
    compiled program has no run-time checks and stays in the persistent compilation cache)."""
    check_mode(mode)
    check_sizing(sizing, mode)
    if not (isinstance(max_stages, (int, np.integer)) and max_stages >= 1):
        raise ValueError(f"max_stages = {max_stages!r}: must be a whole number >= 1")
    if mode == "target":
        require(target_h, finite_nonnegative, "target_h", "must be finite and >= 0 h")
    counts = concrete(plot_counts)
    if counts is not None:
        ok = (counts == np.round(counts)) & (counts >= 1) & (counts <= max_stages)
        if counts.ndim != 1 or not ok.all():
            raise ValueError(
                f"plot_counts = {counts.tolist()}: stage counts must be a 1-D list of whole "
                f"numbers in 1..max_stages = 1..{max_stages}"
            )
    check_pack(models.pack)


@functools.partial(jax.jit, static_argnames=("mode", "max_stages", "sizing"))
def _evaluate_sweep(
    models: Models, target_h, plot_counts, *, mode: str, max_stages: int, sizing="fixed_takeoff"
):
    prop = make_propulsion(models)
    veh = models.vehicle
    closure = sizing == "closure"
    if closure:
        sweep = sweep_closure(target_h, veh, prop, max_stages)
        takeoff = sweep.takeoff_mass_kg
    elif mode == "target":
        sweep = sweep_target(target_h, veh, prop, max_stages, check=False)
        takeoff = jnp.full(sweep.status.shape, veh.takeoff_mass_kg)
    else:
        sweep = sweep_max_endurance(veh, prop, max_stages)
        takeoff = jnp.full(sweep.status.shape, veh.takeoff_mass_kg)
    e1, s1 = single_battery_endurance_h(veh, prop)
    best = best_index(sweep, mode)
    idx = jnp.concatenate([jnp.maximum(best, 0)[None], plot_counts - 1])
    counts = sweep.stage_counts[idx]
    details, totals, statuses = _details(
        prop, veh, counts, sweep.endurance_h[idx], max_stages, takeoff[idx] if closure else None
    )
    if closure:  # the closed solve's status (NOT_CLOSED, the maximum) is the one that counts
        statuses = statuses | sweep.status[idx]
    w_hover = takeoff[jnp.maximum(best, 0)] if closure else veh.takeoff_mass_kg
    hover_thrust = w_hover * G0 / veh.n_rotors
    p_shaft, rpm, _ = prop.curve(hover_thrust)
    takeoff_hover = _takeoff_hover(prop, takeoff * (G0 / veh.n_rotors))
    return dict(
        stage_counts=sweep.stage_counts,
        total_battery_mass_kg=sweep.total_battery_mass_kg,
        endurance_h=sweep.endurance_h,
        takeoff_mass_kg=takeoff,
        status=sweep.status,
        best_index=best,
        single_endurance_h=e1,
        single_status=s1,
        detail_counts=counts,
        details=details,
        detail_status=statuses,
        hover_shaft_power_W=p_shaft,
        hover_rpm=rpm,
        hover_ct_over_sigma=prop.curve.ct_over_sigma(hover_thrust, rpm),
        curve_notices=prop.curve.notices,
        takeoff_hover=takeoff_hover,
    )


def _takeoff_hover(prop, thrust_N):
    """Per stage count, the hover at take-off: rotor shaft power [W], rpm and the motor's
    electrical input [W] per rotor (ESC output: before the ESC, the pack's resistance and the
    hotel load), and, for a motor model that knows its circuit, the motor current [A] and the
    terminal voltage it needs [V] (NaN otherwise: the JSON writes null)."""
    shaft, rpm, _ = prop.curve(thrust_N)
    volts = prop.pack.nominal_voltage_V
    p_motor, _ = electrical_power_W(prop.motor, shaft, thrust_N, rpm, volts)
    circuit = getattr(prop.motor, "operating_point", None)  # only a circuit model has one
    if circuit is None:
        current = voltage = jnp.full(jnp.shape(thrust_N), jnp.nan)
    else:
        current, voltage, _ = circuit(shaft, rpm)
    return dict(
        shaft_power_W=shaft,
        rpm=rpm,
        motor_power_W=p_motor,
        motor_current_A=current,
        motor_voltage_V=voltage,
    )


def _sweep_plain(models, target_h, plot_counts, *, mode, max_stages, sizing):
    """:func:`_evaluate_sweep` with its details as the tuple of their fields (an output of dicts
    and tuples of arrays, which a stored program rebuilds without the module classes; in the
    order the module's own leaves come, so the compiled program is the same)."""
    out = dict(
        _evaluate_sweep(
            models, target_h, plot_counts, mode=mode, max_stages=max_stages, sizing=sizing
        )
    )
    d = out["details"]
    out["details"] = tuple(getattr(d, f.name) for f in dataclasses.fields(d))
    return out


def evaluate_sweep(
    models: Models,
    target_h,
    plot_counts,
    *,
    mode: str,
    max_stages: int,
    sizing="fixed_takeoff",
    runner=None,
):
    """Every stage count in one pass. Returns a dict of arrays (see :func:`run_case`).

    The inputs are checked here, in Python, before the one compiled call (ValueError): ``mode``
    "target" or "max_endurance", ``target_h`` [h] finite and >= 0 in target mode,
    ``plot_counts`` whole numbers in 1..``max_stages``, and a pack model that describes real
    packs. ``sizing`` "fixed_takeoff" (the paper: take-off mass fixed at the model's, unused
    budget flown as ballast) or "closure" (target mode only: the take-off mass of each stage
    count solved from the dry mass up, the model's take-off mass the maximum;
    :mod:`stagedrone_jax.system.closure`). :func:`lower_evaluate_sweep` lowers the same program
    ahead of time.

    ``runner``: how the compiled program is called, ``runner(name, fn, args, static)`` returning
    ``fn(*args, **static)`` (e.g. :func:`stagedrone_jax.io.program_cache.call`, which keeps the
    traced program on disk); default: a direct call."""
    _check_sweep_inputs(models, target_h, plot_counts, mode, max_stages, sizing)
    if runner is None:
        return _evaluate_sweep(
            models, target_h, plot_counts, mode=mode, max_stages=max_stages, sizing=sizing
        )
    static = dict(mode=mode, max_stages=max_stages, sizing=sizing)
    out = dict(runner("evaluate_sweep", _sweep_plain, (models, target_h, plot_counts), static))
    out["details"] = StageDetail(*out["details"])
    return out


def lower_evaluate_sweep(
    models: Models, target_h, plot_counts, *, mode: str, max_stages: int, sizing="fixed_takeoff"
):
    """The checked inputs of :func:`evaluate_sweep`, lowered ahead of time (``.compile()`` it;
    for benchmarks that time compile and run apart)."""
    _check_sweep_inputs(models, target_h, plot_counts, mode, max_stages, sizing)
    return _evaluate_sweep.lower(
        models, target_h, plot_counts, mode=mode, max_stages=max_stages, sizing=sizing
    )


@functools.partial(jax.jit, static_argnames=("sizing",))
def _evaluate_allocation(models: Models, durations_h, sizing="fixed_takeoff"):
    prop = make_propulsion(models)
    veh = models.vehicle
    active = jnp.ones(durations_h.shape, bool)
    e1, s1 = single_battery_endurance_h(veh, prop)
    if sizing == "closure":
        w1, _, closed_status = closure_stages(durations_h, durations_h.shape[0], veh, prop)
        veh = veh.with_takeoff_mass(w1)
    else:
        w1, closed_status = veh.takeoff_mass_kg, jnp.int32(0)
    detail, total, status = run_stages(durations_h, active, veh, prop, check=False)
    return dict(
        detail=detail,
        total=total,
        status=status | closed_status,
        takeoff_mass_kg=w1,
        single_endurance_h=e1,
        single_status=s1,
    )


def evaluate_allocation(models: Models, durations_h, *, sizing="fixed_takeoff"):
    """An explicit allocation (stage durations [h]) and the single-battery baseline.

    ``durations_h`` must be finite and >= 0 and the pack model must describe real packs
    (checked in Python before the compiled call; ValueError). ``sizing``: as for
    :func:`evaluate_sweep`."""
    check_sizing(sizing, "target")
    require(durations_h, finite_nonnegative, "durations_h", "must be finite and >= 0 h")
    check_pack(models.pack)
    return _evaluate_allocation(models, durations_h, sizing=sizing)


def to_numpy(tree):
    return jax.tree_util.tree_map(np.asarray, tree)
