"""Gradient-based propeller / battery co-design, for every stage count at once.

The paper (Kim & Son 2025) sweeps stage counts for one hand-picked propeller and splits the
endurance evenly between packs. Here the propeller (radius, solidity, linear twist, pitch at
0.75 R: a :class:`~stagedrone_jax.system.design.PropDesign`) and the per-stage allocation are free,
and
exact gradients (implicit differentiation through every converged solve) drive an augmented
Lagrangian method (optax Adam on the PHR Lagrangian, multipliers and penalty updated every K
steps; :mod:`~stagedrone_jax.analyses.codesign.optimizer` says why), vmapped over the stage
counts I = 1..I_max and several starting points.

Allocation: the stage durations are the fractions ``softmax(logits)`` (masked to the I active
stages) of the endurance, in both modes; zero logits are the paper's uniform split (eq 3).

Objectives (plain pure functions; ``jax.grad`` / ``jax.jacfwd`` them):

- :func:`battery_mass_at_target` -- total pack mass [kg] for a target endurance, with the
  endurance split by ``softmax(logits)`` over the I active stages (zero logits = the paper's
  uniform split, eq 3);
- :func:`endurance_at_budget` -- the longest hover endurance [h] whose packs (durations
  ``E * softmax(logits)``) weigh exactly the budget: a bracketed root on E, differentiated
  implicitly (any loss model of ``run_stages`` is included automatically);
- :func:`takeoff_mass_for_target` -- the self-consistent take-off mass [kg] for a fixed dry mass
  (payload included) and a target endurance: the lower root of W = dry + packs(W), found by
  Newton steps inside ``lax.custom_root`` (implicit differentiation, not backprop through the
  iterations; the FAST-UAV lesson in the field notes).

The take-off mass is dry + budget: a gradient with respect to the budget keeps the dry mass.

Constraints (each evaluated, reported active or not, and each per-stage entry with its own
multiplier in the augmented Lagrangian): radius <= frame limit (a box bound, kept by
projection), tip Mach <= limit, blade loading C_T/sigma <= the vehicle's stall limit, motor
current / power / thrust limits, every pack's capacity within the pack model's catalogue range,
and (target mode) total packs <= budget (the rack taken out, as the sweep checks it).
A design counts as feasible only when every normalised constraint is within
:data:`FEASIBILITY_TOL` (the sweep's own budget tolerance,
:data:`stagedrone_jax.system.staging.FEASIBILITY_RTOL`) and the staging status is 0
(:func:`is_feasible`) -- the same test for the optimiser, the grid search (:func:`grid_search`)
and ``stagedrone sweep``.
"""

from __future__ import annotations

from stagedrone_jax.analyses.codesign.optimizer import (
    CodesignResult,
    OptimizerSettings,
    OptState,
    allocation_table,
    augmented_lagrangian,
    best_lane,
    best_per_stage_count,
    box_to_design,
    evaluate_lanes,
    evaluate_lanes_and_parts,
    grid_search,
    initial_logits,
    initial_state,
    lane_constraints,
    logits_of_fractions,
    multiplier_update,
    n_multipliers,
    optimize,
    phr_terms,
    simplex_grid,
)
from stagedrone_jax.analyses.codesign.problem import (
    ACTIVE_TOL,
    CONSTRAINT_NAMES,
    DESIGN_NAMES,
    FEASIBILITY_TOL,
    SIZING_MASS_NAME,
    STAGE_CONSTRAINTS,
    CodesignProblem,
    Evaluation,
    allocation_fractions,
    battery_mass_at_target,
    design_of,
    design_propulsion,
    design_vector,
    endurance_at_budget,
    endurance_for_fractions,
    evaluate,
    evaluate_vector,
    evaluate_vector_and_parts,
    evaluate_with,
    is_feasible,
    make_problem,
    parts_status,
    propulsion_for,
    sized_vehicle,
    takeoff_mass_for_target,
    vehicle_with_budget,
)

__all__ = [
    "ACTIVE_TOL",
    "CONSTRAINT_NAMES",
    "CodesignProblem",
    "CodesignResult",
    "DESIGN_NAMES",
    "Evaluation",
    "FEASIBILITY_TOL",
    "OptState",
    "OptimizerSettings",
    "SIZING_MASS_NAME",
    "STAGE_CONSTRAINTS",
    "allocation_fractions",
    "allocation_table",
    "augmented_lagrangian",
    "battery_mass_at_target",
    "best_lane",
    "evaluate_lanes",
    "evaluate_lanes_and_parts",
    "initial_state",
    "best_per_stage_count",
    "box_to_design",
    "design_of",
    "design_propulsion",
    "design_vector",
    "endurance_at_budget",
    "endurance_for_fractions",
    "evaluate",
    "evaluate_vector",
    "evaluate_vector_and_parts",
    "evaluate_with",
    "grid_search",
    "initial_logits",
    "is_feasible",
    "lane_constraints",
    "logits_of_fractions",
    "make_problem",
    "multiplier_update",
    "n_multipliers",
    "optimize",
    "parts_status",
    "phr_terms",
    "propulsion_for",
    "simplex_grid",
    "sized_vehicle",
    "takeoff_mass_for_target",
    "vehicle_with_budget",
]
