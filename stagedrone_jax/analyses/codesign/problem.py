"""The co-design problem: design variables, allocation, objectives and constraints (see
:mod:`stagedrone_jax.analyses.codesign`)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from stagedrone_jax.aero.bemt import RotorStatus
from stagedrone_jax.components.losses import effective_vehicle
from stagedrone_jax.numerics.rootfind import bracketed_root, scalar_tangent_solve
from stagedrone_jax.numerics.status import bit_if, bit_unless
from stagedrone_jax.system.closure import closure_stages
from stagedrone_jax.system.design import BladeShape, PropDesign, with_design
from stagedrone_jax.system.models import Models, make_propulsion
from stagedrone_jax.system.parts import PartsModel, SizedParts, size_parts
from stagedrone_jax.system.staging import (
    FEASIBILITY_RTOL,
    StageStatus,
    endurance_upper_bound_h,
    run_stages,
    single_battery_endurance_h,
)
from stagedrone_jax.system.vehicle import Propulsion, Vehicle

#: Design variables in vector order (units in the names).
DESIGN_NAMES = ("radius_m", "solidity", "twist_deg", "pitch_075_deg")
#: The fifth design variable of a closure problem with scaled parts: the maximum take-off mass
#: the motors, ESCs and frame are sized for (at ``thrust_to_weight`` full-throttle thrust).
SIZING_MASS_NAME = "takeoff_mass_kg"
#: Per-stage constraints (normalised g <= 0 is feasible).
STAGE_CONSTRAINTS = (
    "tip_mach",
    "blade_loading",
    "motor_current",
    "motor_power",
    "motor_thrust",
    "pack_capacity_min",
    "pack_capacity_max",
)
#: Every constraint reported, in order: the radius frame limit, the per-stage ones, the budget.
CONSTRAINT_NAMES = ("radius", *STAGE_CONSTRAINTS, "battery_budget")
ACTIVE_TOL = 1e-3  # a constraint with g >= -ACTIVE_TOL (0.1 % of its limit) is reported active
#: A normalised constraint holds while g <= FEASIBILITY_TOL: the sweep's own tolerance
#: (:data:`stagedrone_jax.system.staging.FEASIBILITY_RTOL`), so that a design the co-design calls
#: feasible re-runs feasibly in ``stagedrone sweep``.
FEASIBILITY_TOL = FEASIBILITY_RTOL


def is_feasible(g, status):
    """The co-design's feasibility test: every normalised constraint ``g`` (last axis) within
    :data:`FEASIBILITY_TOL` and no staging status bit (the bits include the sweep's own budget
    check, :func:`stagedrone_jax.system.staging.exceeds_limit`)."""
    return jnp.all(g <= FEASIBILITY_TOL, axis=-1) & (status == 0)


# --------------------------------------------------------------------------------------------
# Problem definition
# --------------------------------------------------------------------------------------------


class CodesignProblem(eqx.Module):
    """One co-design problem: the models, the fixed blade details, limits and box bounds.

    Attributes:
        models: the case's model PyTrees (its rotor is replaced by each design).
        shape: blade details not designed (blade count, root cut-out, taper, stations).
        baseline: the case's own propeller (the paper's).
        lower, upper: (n_design,) box bounds of (radius_m, solidity, twist_deg, pitch_075_deg)
            and, for a closure problem with scaled parts, the sizing mass ``takeoff_mass_kg``;
            the radius upper bound is the frame limit, the sizing mass's the vehicle's maximum
            take-off mass.
        target_h: target endurance [h] (mode "target").
        max_tip_mach: tip Mach limit [-] (default 0.6).
        objective_scale: objective normaliser (budget [kg], maximum take-off mass [kg] with
            closure, or reference endurance [h]).
        parts: the laws that size motors, ESCs, blades and frame from the design (None: the
            models' parts are given and the dry mass is fixed).
        fixed_mass_kg: payload and the other unmodelled mass [kg] (with ``parts``: dry mass =
            this + the sized parts).
        mode: "target" (least total pack mass) or "max_endurance" (longest endurance).
        max_stages: I_max, the allocation vector length (static).
        sizing: "fixed_takeoff" (the paper: take-off at the maximum, unused budget is ballast)
            or "closure" (target mode: the take-off mass each stage count closes at,
            :func:`~stagedrone_jax.system.closure.closure_stages`; the objective is that mass).
        scaled_motor: fly the sized motors' circuit (``motor.model = 'scaled'``) rather than the
            models' motor.
    """

    models: Models
    shape: BladeShape
    baseline: PropDesign
    lower: Array
    upper: Array
    target_h: Array
    max_tip_mach: Array
    objective_scale: Array
    parts: PartsModel | None = None
    fixed_mass_kg: Array | None = None
    mode: str = eqx.field(static=True, default="target")
    max_stages: int = eqx.field(static=True, default=16)
    sizing: str = eqx.field(static=True, default="fixed_takeoff")
    scaled_motor: bool = eqx.field(static=True, default=False)

    @property
    def sizes_takeoff(self) -> bool:
        """True when the sizing mass is a design variable (closure with scaled parts)."""
        return self.sizing == "closure" and self.parts is not None

    @property
    def design_names(self) -> tuple[str, ...]:
        """The design variables of this problem, in vector order."""
        return DESIGN_NAMES + ((SIZING_MASS_NAME,) if self.sizes_takeoff else ())

    @property
    def objective_name(self) -> str:
        """The objective's name with its unit (as ``optimize.json`` keys it)."""
        if self.mode == "max_endurance":
            return "endurance_min"
        return "takeoff_mass_kg" if self.sizing == "closure" else "total_battery_mass_kg"

    def baseline_vector(self) -> Array:
        """(n_design,) the baseline design; the sizing mass at the maximum take-off mass."""
        vec = design_vector(self.baseline)
        if self.sizes_takeoff:
            vec = jnp.concatenate([vec, self.models.vehicle.takeoff_mass_kg[None]])
        return vec


def design_vector(design: PropDesign) -> Array:
    """(4,) array of the design variables in :data:`DESIGN_NAMES` order."""
    return jnp.stack([jnp.asarray(getattr(design, k), float) for k in DESIGN_NAMES], -1)


def design_of(vec) -> PropDesign:
    """Inverse of :func:`design_vector` (leading axes are kept; entries past the propeller's
    four, such as a sizing mass, are ignored)."""
    vec = jnp.asarray(vec)
    return PropDesign(*(vec[..., i] for i in range(len(DESIGN_NAMES))))


def make_problem(
    models: Models,
    shape: BladeShape,
    baseline: PropDesign,
    *,
    mode: str,
    target_h,
    max_stages: int,
    max_radius_m,
    min_radius_m,
    solidity_range,
    twist_range_deg,
    pitch_range_deg,
    max_tip_mach: float,
    sizing: str = "fixed_takeoff",
    parts: PartsModel | None = None,
    fixed_mass_kg=None,
    scaled_motor: bool = False,
    min_takeoff_mass_kg=None,
) -> CodesignProblem:
    """Build a :class:`CodesignProblem`. Every setting is given: their defaults live in one place,
    the config's ``[optimize]`` section
    (:func:`stagedrone_jax.io.problem_builders.problem_from_config`).
    ``max_radius_m = None`` is the baseline radius (the frame limit), ``min_radius_m = None`` half
    of the limit, ``target_h`` is ignored in max-endurance mode.

    ``sizing = "closure"`` (target mode) minimises the closed take-off mass. With ``parts`` (the
    scaling laws) the dry mass is ``fixed_mass_kg`` plus the parts sized for the design; with
    closure the sizing mass is a fifth design variable between ``min_takeoff_mass_kg`` (None:
    ``fixed_mass_kg``, the payload and other mass) and the models' take-off mass, the maximum.
    ``scaled_motor`` flies the sized motors (needs ``parts``)."""
    if mode not in ("target", "max_endurance"):
        raise ValueError(f"mode must be 'target' or 'max_endurance', not {mode!r}")
    if mode == "target" and target_h is None:
        raise ValueError("target mode needs target_h")
    if sizing not in ("fixed_takeoff", "closure"):
        raise ValueError(f"sizing must be 'fixed_takeoff' or 'closure', not {sizing!r}")
    if sizing == "closure" and mode != "target":
        raise ValueError("closure sizing needs target mode (a target endurance)")
    if (parts is None) != (fixed_mass_kg is None):
        raise ValueError("parts and fixed_mass_kg go together (the dry mass is both)")
    if scaled_motor and parts is None:
        raise ValueError("scaled_motor needs parts (the sized motors)")
    r0 = float(baseline.radius_m)
    r_hi = r0 if max_radius_m is None else float(max_radius_m)
    r_lo = 0.5 * r_hi if min_radius_m is None else float(min_radius_m)
    lo = [r_lo, solidity_range[0], twist_range_deg[0], pitch_range_deg[0]]
    hi = [r_hi, solidity_range[1], twist_range_deg[1], pitch_range_deg[1]]
    veh = models.vehicle
    w_max = float(veh.takeoff_mass_kg)
    if sizing == "closure" and parts is not None:
        # nothing lighter than the payload and the other fixed mass can fly: below that the
        # bound would be the box's, not the physics' (the parts and packs make up the rest)
        w_lo = float(fixed_mass_kg) if min_takeoff_mass_kg is None else float(min_takeoff_mass_kg)
        lo.append(w_lo)
        hi.append(w_max)
    lower = jnp.array(lo, float)
    upper = jnp.array(hi, float)
    if not bool(jnp.all(upper > lower)):
        raise ValueError(f"empty design box: lower {lower.tolist()} upper {upper.tolist()}")
    if sizing == "closure":
        scale = jnp.asarray(w_max, float)
    elif mode == "target":
        scale = jnp.asarray(veh.battery_budget_kg, float)
    else:  # a reference endurance: one pack of the whole budget with the baseline propeller
        scale = _single_endurance_jit(models, baseline, shape)
    return CodesignProblem(
        models=models,
        shape=shape,
        baseline=baseline,
        lower=lower,
        upper=upper,
        target_h=jnp.asarray(0.0 if target_h is None else target_h, float),
        max_tip_mach=jnp.asarray(max_tip_mach, float),
        objective_scale=jnp.asarray(scale, float),
        parts=parts,
        fixed_mass_kg=None if fixed_mass_kg is None else jnp.asarray(fixed_mass_kg, float),
        mode=mode,
        max_stages=int(max_stages),
        sizing=sizing,
        scaled_motor=bool(scaled_motor),
    )


@jax.jit
def _single_endurance_jit(models, design, shape):
    prop = make_propulsion(with_design(models, design, shape))
    return single_battery_endurance_h(models.vehicle, prop)[0]


# --------------------------------------------------------------------------------------------
# Allocation and the staging evaluations
# --------------------------------------------------------------------------------------------


def allocation_fractions(logits, n_stages):
    """(fractions, active): ``softmax`` over the first ``n_stages`` entries, exactly 0 beyond.

    Fractions are strictly positive on active stages, so every pack exists."""
    logits = jnp.asarray(logits)
    active = jnp.arange(logits.shape[-1]) < n_stages
    z = jnp.where(active, logits, -jnp.inf)
    return jax.nn.softmax(z, axis=-1), active


def vehicle_with_budget(vehicle: Vehicle, budget_kg=None) -> Vehicle:
    """``vehicle`` with another battery budget and the same dry mass (None: unchanged)."""
    if budget_kg is None:
        return vehicle
    budget = jnp.asarray(budget_kg, float)
    return eqx.tree_at(
        lambda v: (v.takeoff_mass_kg, v.battery_budget_kg),
        vehicle,
        (vehicle.dry_mass_kg + budget, budget),
    )


def propulsion_for(problem_or_models, design: PropDesign, shape=None, budget_kg=None):
    """(vehicle, propulsion) for one design: the power curve over the thrusts of that vehicle
    (exactly what :func:`stagedrone_jax.system.models.make_propulsion` builds for ``stagedrone
    sweep``)."""
    if isinstance(problem_or_models, CodesignProblem):
        models, shape = problem_or_models.models, problem_or_models.shape
    else:
        models = problem_or_models
    veh = vehicle_with_budget(models.vehicle, budget_kg)
    m = eqx.tree_at(lambda mm: mm.vehicle, with_design(models, design, shape), veh)
    return veh, make_propulsion(m)


def sized_vehicle(problem: CodesignProblem, vec, budget_kg=None):
    """(vehicle, models, sized parts or None) of one design vector: the models with the
    design's rotor and, with ``problem.parts``, the parts sized for the sizing mass (the fifth
    entry of ``vec`` with closure, else the maximum take-off mass), their dry mass
    (``problem.fixed_mass_kg`` + parts) and, with ``problem.scaled_motor``, the sized motors'
    circuit -- what :func:`stagedrone_jax.io.builders.build_models_and_parts` builds for
    ``stagedrone sweep``. ``budget_kg`` replaces the battery budget of given parts only."""
    vec = jnp.asarray(vec)
    models = with_design(problem.models, design_of(vec), problem.shape)
    if problem.parts is None:
        veh = vehicle_with_budget(models.vehicle, budget_kg)
        return veh, eqx.tree_at(lambda mm: mm.vehicle, models, veh), None
    veh0 = models.vehicle
    w_size = vec[..., 4] if problem.sizes_takeoff else veh0.takeoff_mass_kg
    sized = size_parts(
        problem.parts,
        models.rotor,
        models.polar,
        w_size,
        veh0.n_rotors,
        models.pack.nominal_voltage_V,
        models.atmosphere,
        models.options,
    )
    dry = problem.fixed_mass_kg + sized.parts_kg
    veh = eqx.tree_at(
        lambda v: (v.takeoff_mass_kg, v.battery_budget_kg), veh0, (w_size, w_size - dry)
    )
    motor = sized.motor.circuit if problem.scaled_motor else models.motor
    models = eqx.tree_at(lambda mm: (mm.vehicle, mm.motor), models, (veh, motor))
    return veh, models, sized


def design_propulsion(problem: CodesignProblem, vec, budget_kg=None):
    """(vehicle, propulsion, sized parts or None) of one design vector (:func:`sized_vehicle`
    and the power curve over that vehicle's thrusts)."""
    veh, models, sized = sized_vehicle(problem, vec, budget_kg)
    return veh, make_propulsion(models), sized


def parts_status(sized: SizedParts | None):
    """Staging status bits of parts that could not be sized: the full-throttle rotor solve
    failed (ROTOR_MODEL_FAILED) or no winding drives the full-throttle torque from the pack
    voltage (MOTOR_LIMIT); 0 for given parts."""
    if sized is None:
        return jnp.int32(0)
    failed = (sized.rotor_status & int(RotorStatus.NO_THRUST | RotorStatus.RPM_NOT_BRACKETED)) != 0
    return bit_if(failed, StageStatus.ROTOR_MODEL_FAILED) | bit_unless(
        sized.winding_converged, StageStatus.MOTOR_LIMIT
    )


def endurance_for_fractions(fractions, active, vehicle: Vehicle, prop: Propulsion, n_iter=40):
    """Longest endurance [h] whose packs, with durations ``E * fractions``, weigh exactly the
    budget: a bracketed root on E (implicit differentiation), as ``max_endurance_mode`` does for
    the uniform split. Returns (E, bracketed)."""
    e_hi = jax.lax.stop_gradient(endurance_upper_bound_h(vehicle, prop))
    budget = effective_vehicle(vehicle, prop.losses).battery_budget_kg

    def excess(e_h):
        _, total, _ = run_stages(e_h * fractions, active, vehicle, prop, check=False)
        return total - budget

    e_h, ok = bracketed_root(excess, jnp.zeros_like(e_hi), e_hi, n_iter)
    return jnp.where(ok, e_h, 0.0), ok


class Evaluation(eqx.Module):
    """One (design, allocation, stage count) evaluated.

    Attributes:
        objective: total pack mass [kg] (target), closed take-off mass [kg] (closure) or
            endurance [h] (max_endurance).
        total_battery_mass_kg, endurance_h: both figures.
        takeoff_mass_kg: the take-off mass flown (closure: the closed one) [kg].
        dry_mass_kg: the mass without packs (parts sized for the design, when scaled) [kg].
        sizing_mass_kg: the maximum take-off mass the parts are sized for [kg].
        full_throttle_thrust_N: per rotor at full throttle (scaled parts: their sizing thrust;
            given parts: ``motor.max_thrust_N``, inf = unknown).
        limits: (9,) each constraint's limit in :data:`CONSTRAINT_NAMES` order, in its unit
            (the motor's are the design's own motor's when the parts scale).
        durations_h, pack_mass_kg, capacity_mAh: (I_max,) per stage (0 beyond the count).
        stage_g: (I_max, 7) normalised per-stage constraint values (g <= 0 holds).
        g: (9,) normalised constraint values in :data:`CONSTRAINT_NAMES` order (max over stages;
            the budget is the one the sweep checks, the rack taken out).
        tip_mach, ct_over_sigma, current_A, power_W, thrust_N: largest over the stages (per
            motor / rotor).
        status: staging :class:`~stagedrone_jax.system.staging.StageStatus` bits.
        feasible: every constraint holds (g <= :data:`FEASIBILITY_TOL`) and status == 0
            (:func:`is_feasible`).
    """

    objective: Array
    total_battery_mass_kg: Array
    endurance_h: Array
    takeoff_mass_kg: Array
    dry_mass_kg: Array
    sizing_mass_kg: Array
    full_throttle_thrust_N: Array
    limits: Array
    durations_h: Array
    pack_mass_kg: Array
    capacity_mAh: Array
    stage_g: Array
    g: Array
    tip_mach: Array
    ct_over_sigma: Array
    current_A: Array
    power_W: Array
    thrust_N: Array
    status: Array
    feasible: Array


def _ratio(x, limit):
    """x / limit - 1 with an infinite limit giving -1 (finite value and gradient)."""
    finite = jnp.isfinite(limit)
    return jnp.where(finite, x / jnp.where(finite, limit, 1.0) - 1.0, -1.0)


def _ratio_below(x, limit):
    """1 - x / limit (<= 0 where x >= limit), -1 for a limit of 0 (no lower bound: a pack
    model whose data range is unknown); finite value and gradient either way."""
    given = limit > 0
    return jnp.where(given, 1.0 - x / jnp.where(given, limit, 1.0), -1.0)


def evaluate_with(problem: CodesignProblem, design, vehicle, prop, fractions, active, sized=None):
    """Evaluate one allocation given the design's vehicle and propulsion (no BEMT inside) and,
    with scaled parts, the parts sized for it (:func:`design_propulsion`).

    Closure: the take-off mass is solved from the dry mass up
    (:func:`~stagedrone_jax.system.closure.closure_stages`) and the stages are flown from it,
    as ``stagedrone sweep`` evaluates an allocation; the budget constraint is then the closed
    packs against what the sizing mass leaves, i.e. the closed vehicle keeps the full-throttle
    thrust-to-weight its motors were sized for."""
    pack = prop.pack
    w_max = vehicle.takeoff_mass_kg
    closed_status = jnp.int32(0)
    if problem.mode == "target":
        durations = problem.target_h * fractions
        solved = jnp.asarray(True)
    else:
        e_h, solved = endurance_for_fractions(fractions, active, vehicle, prop)
        durations = e_h * fractions
    fly = vehicle
    if problem.sizing == "closure":
        w1, closed_total, closed_status = closure_stages(durations, jnp.sum(active), vehicle, prop)
        fly = vehicle.with_takeoff_mass(w1)
    detail, total, status = run_stages(durations, active, fly, prop, check=False)
    status = status | bit_unless(solved, StageStatus.NO_SOLUTION) | closed_status
    status = status | parts_status(sized)
    n_rot = vehicle.n_rotors
    motor = prop.motor  # the sized motors' circuit when the parts scale
    volts = pack.nominal_voltage_V
    radius = design.radius_m
    mach = (
        detail.rpm * (2.0 * jnp.pi / 60.0) * radius / problem.models.atmosphere.speed_of_sound_m_s
    )
    ct_s = prop.curve.ct_over_sigma(detail.thrust_N, detail.rpm)
    p_motor = detail.electrical_power_W / n_rot
    current = p_motor / volts
    cap = detail.capacity_mAh
    c_lo, c_hi = pack.capacity_range_mAh[0], pack.capacity_range_mAh[1]
    stage_g = jnp.stack(
        [
            mach / problem.max_tip_mach - 1.0,
            ct_s / vehicle.stall_ct_over_sigma - 1.0,
            _ratio(current, motor.max_current_A),
            _ratio(p_motor, motor.max_power_W),
            _ratio(detail.thrust_N, motor.max_thrust_N),
            _ratio_below(cap, c_lo),
            _ratio(cap, c_hi),
        ],
        -1,
    )
    stage_g = jnp.where(active[:, None], stage_g, -1.0)
    g_radius = (radius - problem.upper[0]) / problem.upper[0]  # exactly 0 on the bound
    # the budget the sweep checks: the rack (if any) taken out (components.losses)
    budget = effective_vehicle(vehicle, prop.losses).battery_budget_kg
    g_budget = (closed_total if problem.sizing == "closure" else total) / budget - 1.0
    if problem.mode == "max_endurance":  # the packs are the budget at the endurance root
        g_budget = jnp.minimum(g_budget, 0.0)
    g = jnp.concatenate([g_radius[None], jnp.max(stage_g, 0), g_budget[None]])
    status = (
        status & ~int(StageStatus.BUDGET_EXCEEDED) if problem.mode == "max_endurance" else status
    )
    endurance = jnp.sum(detail.duration_h)
    feasible = is_feasible(g, status)

    def amax(x):
        return jnp.max(jnp.where(active, x, -jnp.inf))

    if problem.sizing == "closure":
        objective = fly.takeoff_mass_kg
    else:
        objective = total if problem.mode == "target" else endurance
    t_full = motor.max_thrust_N if sized is None else sized.thrust_max_N
    f = lambda x: jnp.asarray(x, total.dtype) + jnp.zeros_like(total)  # noqa: E731
    limits = jnp.stack(
        [
            f(problem.upper[0]),
            f(problem.max_tip_mach),
            f(vehicle.stall_ct_over_sigma),
            f(motor.max_current_A),
            f(motor.max_power_W),
            f(motor.max_thrust_N),
            f(c_lo),
            f(c_hi),
            f(budget),
        ]
    )
    return Evaluation(
        objective=objective,
        total_battery_mass_kg=total,
        endurance_h=endurance,
        takeoff_mass_kg=fly.takeoff_mass_kg,
        dry_mass_kg=vehicle.dry_mass_kg,
        sizing_mass_kg=w_max,
        full_throttle_thrust_N=f(t_full),
        limits=limits,
        durations_h=detail.duration_h,
        pack_mass_kg=detail.pack_mass_kg,
        capacity_mAh=cap,
        stage_g=stage_g,
        g=g,
        tip_mach=amax(mach),
        ct_over_sigma=amax(ct_s),
        current_A=amax(current),
        power_W=amax(p_motor),
        thrust_N=amax(detail.thrust_N),
        status=status,
        feasible=feasible,
    )


def evaluate(problem: CodesignProblem, design: PropDesign, logits, n_stages, budget_kg=None):
    """Evaluate a propeller and an allocation (``softmax(logits)`` over ``n_stages`` stages);
    a closure problem with scaled parts sizes them for its maximum take-off mass
    (:func:`evaluate_vector` takes the sizing mass as well)."""
    vec = design_vector(design)
    if problem.sizes_takeoff:
        vec = jnp.concatenate([vec, problem.models.vehicle.takeoff_mass_kg[None]])
    return evaluate_vector(problem, vec, logits, n_stages, budget_kg)


def evaluate_vector(problem: CodesignProblem, vec, logits, n_stages, budget_kg=None):
    """Evaluate a design vector (``problem.design_names`` order) and an allocation."""
    return evaluate_vector_and_parts(problem, vec, logits, n_stages, budget_kg)[0]


def evaluate_vector_and_parts(problem: CodesignProblem, vec, logits, n_stages, budget_kg=None):
    """(:func:`evaluate_vector`, the parts the design is sized for or None): a report needs
    both, and one program computes them once."""
    vehicle, prop, sized = design_propulsion(problem, vec, budget_kg)
    frac, active = allocation_fractions(logits, n_stages)
    return evaluate_with(problem, design_of(vec), vehicle, prop, frac, active, sized), sized


# --------------------------------------------------------------------------------------------
# The three objectives as plain functions
# --------------------------------------------------------------------------------------------


def battery_mass_at_target(
    models: Models,
    shape: BladeShape,
    design: PropDesign,
    logits,
    n_stages,
    target_h,
    budget_kg=None,
):
    """Total pack mass [kg] meeting ``target_h`` [h] with the split ``softmax(logits)`` over
    ``n_stages`` stages (take-off mass = dry + budget; ``budget_kg`` None = the model's)."""
    vehicle, prop = propulsion_for(models, design, shape, budget_kg)
    frac, active = allocation_fractions(logits, n_stages)
    _, total, _ = run_stages(target_h * frac, active, vehicle, prop, check=False)
    return total


def endurance_at_budget(
    models: Models, shape: BladeShape, design: PropDesign, logits, n_stages, budget_kg=None
):
    """Hover endurance [h] when the budget is spent on ``n_stages`` packs whose stage durations
    are the fractions ``softmax(logits)`` of the endurance (zero logits = the paper's uniform
    split; the endurance root is differentiated implicitly)."""
    vehicle, prop = propulsion_for(models, design, shape, budget_kg)
    frac, active = allocation_fractions(logits, n_stages)
    e_h, _ = endurance_for_fractions(frac, active, vehicle, prop)
    return e_h


def _newton_lower_root(g, x0, x_max, n_iter: int):
    """Lower root of a concave, increasing-at-x0 scalar ``g`` with g(x0) < 0: Newton from x0
    (monotone from the left for concave g). Returns (x, converged)."""

    def body(_, x):
        gx, dg = jax.jvp(g, (x,), (jnp.ones_like(x),))
        ok = dg > 0
        step = jnp.where(ok, -gx / jnp.where(ok, dg, 1.0), 0.0)
        return jnp.clip(x + step, x0, x_max)

    x = jax.lax.fori_loop(0, n_iter, body, x0)
    gx = g(x)
    return x, (jnp.abs(gx) <= 1e-9 * jnp.abs(x)) & (x < x_max)


def takeoff_mass_for_target(
    models: Models,
    shape: BladeShape,
    design: PropDesign,
    logits,
    n_stages,
    target_h,
    dry_mass_kg=None,
    *,
    max_takeoff_mass_kg=None,
    n_iter: int = 30,
):
    """Self-consistent take-off mass [kg] carrying exactly the packs it needs for ``target_h``.

    W solves W = dry + sum(packs(W)) (the lower root: the one a growing design reaches first),
    with the split ``softmax(logits)`` over ``n_stages``; ``dry_mass_kg`` (payload included)
    defaults to the model's. The power curve covers the thrusts of vehicles up to
    ``max_takeoff_mass_kg`` (default 2 x the model's take-off mass). Differentiated implicitly
    (``lax.custom_root``). Returns (W [kg], converged): not converged = no weight closes (the
    packs grow faster than the weight they lift, or W would exceed the maximum).
    """
    veh0 = models.vehicle
    dry = veh0.dry_mass_kg if dry_mass_kg is None else jnp.asarray(dry_mass_kg, float)
    w_max = (
        2.0 * veh0.takeoff_mass_kg
        if max_takeoff_mass_kg is None
        else jnp.asarray(max_takeoff_mass_kg, float)
    )
    w_max = jax.lax.stop_gradient(w_max)
    span = veh0.with_takeoff_mass(w_max, dry)
    m = eqx.tree_at(lambda mm: mm.vehicle, with_design(models, design, shape), span)
    prop = make_propulsion(m)
    frac, active = allocation_fractions(logits, n_stages)
    dur = target_h * frac

    def excess(w):
        veh = veh0.with_takeoff_mass(w, dry)
        _, total, _ = run_stages(dur, active, veh, prop, check=False)
        return w - dry - total

    def solve(f, x0):
        x, ok = _newton_lower_root(f, jax.lax.stop_gradient(dry), w_max, n_iter)
        return x, ok.astype(x.dtype)

    w, ok = jax.lax.custom_root(excess, dry, solve, scalar_tangent_solve, has_aux=True)
    return w, jax.lax.stop_gradient(ok) > 0.5
