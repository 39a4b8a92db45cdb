"""Case evaluation at the public edge: jit once, vmap inside, results as plain Python.

``evaluate_sweep`` is the one compiled entry point for a case: it builds the rotor's power
curve, runs every stage count I = 1..I_max in the chosen mode, the single-battery baseline, and
the per-stage details for the best I and the plotted stage counts — all in one XLA call.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from stagedrone_jax.numerics.checks import concrete, finite_nonnegative, require
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.models import Models, make_propulsion
from stagedrone_jax.system.staging import (
    best_index,
    check_mode,
    check_pack,
    run_stages,
    single_battery_endurance_h,
    sweep_max_endurance,
    sweep_target,
    uniform_durations,
)


def _details(prop, vehicle, counts, endurances_h, max_stages):
    def one(n, e_h):
        dur, active = uniform_durations(e_h, n, max_stages)
        detail, total, status = run_stages(dur, active, vehicle, prop, check=False)
        return detail, total, status

    return jax.vmap(one)(counts, endurances_h)


def _check_sweep_inputs(models: Models, target_h, plot_counts, mode, max_stages) -> None:
    """The inputs of :func:`evaluate_sweep`, checked in Python before the compiled call (so the
    compiled program has no run-time checks and stays in the persistent compilation cache)."""
    check_mode(mode)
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


@functools.partial(jax.jit, static_argnames=("mode", "max_stages"))
def _evaluate_sweep(models: Models, target_h, plot_counts, *, mode: str, max_stages: int):
    prop = make_propulsion(models)
    veh = models.vehicle
    if mode == "target":
        sweep = sweep_target(target_h, veh, prop, max_stages, check=False)
    else:
        sweep = sweep_max_endurance(veh, prop, max_stages)
    e1, s1 = single_battery_endurance_h(veh, prop)
    best = best_index(sweep, mode)
    idx = jnp.concatenate([jnp.maximum(best, 0)[None], plot_counts - 1])
    counts = sweep.stage_counts[idx]
    details, totals, statuses = _details(prop, veh, counts, sweep.endurance_h[idx], max_stages)
    hover_thrust = veh.takeoff_mass_kg * G0 / veh.n_rotors
    p_shaft, rpm, _ = prop.curve(hover_thrust)
    return dict(
        stage_counts=sweep.stage_counts,
        total_battery_mass_kg=sweep.total_battery_mass_kg,
        endurance_h=sweep.endurance_h,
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
    )


def evaluate_sweep(models: Models, target_h, plot_counts, *, mode: str, max_stages: int):
    """Every stage count in one pass. Returns a dict of arrays (see :func:`run_case`).

    The inputs are checked here, in Python, before the one compiled call (ValueError): ``mode``
    "target" or "max_endurance", ``target_h`` [h] finite and >= 0 in target mode,
    ``plot_counts`` whole numbers in 1..``max_stages``, and a pack model that describes real
    packs. :func:`lower_evaluate_sweep` lowers the same program ahead of time."""
    _check_sweep_inputs(models, target_h, plot_counts, mode, max_stages)
    return _evaluate_sweep(models, target_h, plot_counts, mode=mode, max_stages=max_stages)


def lower_evaluate_sweep(models: Models, target_h, plot_counts, *, mode: str, max_stages: int):
    """The checked inputs of :func:`evaluate_sweep`, lowered ahead of time (``.compile()`` it;
    for benchmarks that time compile and run apart)."""
    _check_sweep_inputs(models, target_h, plot_counts, mode, max_stages)
    return _evaluate_sweep.lower(models, target_h, plot_counts, mode=mode, max_stages=max_stages)


@jax.jit
def _evaluate_allocation(models: Models, durations_h):
    prop = make_propulsion(models)
    veh = models.vehicle
    active = jnp.ones(durations_h.shape, bool)
    detail, total, status = run_stages(durations_h, active, veh, prop, check=False)
    e1, s1 = single_battery_endurance_h(veh, prop)
    return dict(detail=detail, total=total, status=status, single_endurance_h=e1, single_status=s1)


def evaluate_allocation(models: Models, durations_h):
    """An explicit allocation (stage durations [h]) and the single-battery baseline.

    ``durations_h`` must be finite and >= 0 and the pack model must describe real packs
    (checked in Python before the compiled call; ValueError)."""
    require(durations_h, finite_nonnegative, "durations_h", "must be finite and >= 0 h")
    check_pack(models.pack)
    return _evaluate_allocation(models, durations_h)


def to_numpy(tree):
    return jax.tree_util.tree_map(np.asarray, tree)
