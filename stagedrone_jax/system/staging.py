"""The staged-battery sizing recursion (Kim & Son 2025, eqs 1-4), batched over stage counts.

For a vehicle starting at take-off mass W_1 with I packs and stage durations t_i [h]:

    T_i = W_i g / M_n                          thrust per rotor
    p_i = P_shaft(T_i)                          BEMT shaft power per rotor (RPM solved)
    P_i = p_i / eta_motor(T_i)                  electrical power per motor (or a motor model)
    C_i = 1000 P_i t_i M_n / V      [mAh]       pack capacity for stage i (eq 2)
    m_i = W_pack(C_i)               [kg]        pack mass model (eqs 11-13)
    W_{i+1} = W_i - m_i                          drop the pack (eq 4)

Modes:
- target: given E_target, uniform t_i = E/I (eq 3) or any allocation; report the total pack mass
  and feasibility against the battery budget.
- max endurance: given the budget, the longest E whose packs just fit (root of
  total_mass(E) = budget, by bracketed solve with implicit differentiation).

Every stage count I = 1..I_max is evaluated in one pass. The plain form is a ``lax.scan`` of
fixed length I_max whose stages beyond I carry zero duration and zero pack mass, vmapped over I;
the target-mode sweep instead pairs I with I_max - I in one scan of I_max real stages (half the
steps, no masked work; :func:`sweep_target`). Feasibility is a bit-flag status next to each
value (batched code never raises).
"""

from __future__ import annotations

import enum

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from stagedrone_jax.aero.bemt import FAILURE_BITS, RotorStatus
from stagedrone_jax.components.losses import effective_vehicle, single_pack_battery, stage_battery
from stagedrone_jax.components.motor import electrical_power_W
from stagedrone_jax.components.pack import pack_model_problem
from stagedrone_jax.numerics.checks import finite_nonnegative, require
from stagedrone_jax.numerics.rootfind import bracketed_root
from stagedrone_jax.numerics.status import bit_if, bit_unless
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.vehicle import Propulsion, Vehicle

#: the two sizing modes (every ``mode`` argument of the package takes one of these)
MODES = ("target", "max_endurance")


def check_mode(mode) -> str:
    """``mode`` unchanged when it is one of :data:`MODES`; ValueError naming the allowed values
    otherwise (a misspelt mode must not silently run the other one)."""
    if not (isinstance(mode, str) and mode in MODES):
        raise ValueError(f"mode = {mode!r}: allowed {' or '.join(repr(m) for m in MODES)}")
    return mode


def check_pack(pack) -> None:
    """ValueError when a pack model cannot describe real packs
    (:func:`~stagedrone_jax.components.pack.pack_model_problem`; traced models pass)."""
    problem = pack_model_problem(pack)
    if problem is not None:
        raise ValueError(f"pack model: {problem}")


def _check_endurance(endurance_h, what="endurance_h"):
    return require(endurance_h, finite_nonnegative, what, "must be finite and >= 0 h")


class StageStatus(enum.IntFlag):
    """Why a staged design is infeasible (0 = feasible). Bits combine."""

    OK = 0
    BUDGET_EXCEEDED = 1  # packs heavier than the battery budget
    BELOW_DRY_MASS = 2  # the vehicle would weigh less than its dry mass before the last stage
    MOTOR_LIMIT = 4  # motor current / power / thrust limit exceeded at some stage
    STALL = 8  # blade loading C_T/sigma above the stall limit at some stage
    THRUST_OUT_OF_RANGE = 16  # a stage's thrust outside the rotor's sampled thrust range
    NO_SOLUTION = 32  # max-endurance root not bracketed (pack overhead alone exceeds budget)
    BATTERY_POWER_LIMIT = 64  # pack cannot deliver the power: V^2 < 4 R P under load (losses)
    C_RATE_EXCEEDED = 128  # battery current above the max continuous C-rate at some stage
    NO_ROTOR_THRUST = 256  # the rotor makes no thrust at any speed (e.g. zero or negative pitch)
    ROTOR_MODEL_FAILED = 512  # the rotor model failed: an inflow or rpm solve not bracketed or
    # not converged, or thrust not rising with rpm over the sampled range
    NOT_CLOSED = 1024  # closure sizing: no take-off mass carries its own packs (system.closure)
    PACK_FIT_PAST_PEAK = 2048  # a pack's capacity at or past the mass fit's turning point
    PACK_IMPLAUSIBLE = 4096  # a pack storing more Wh/kg than its chemistry allows (or mass <= 0)


REASONS = {
    StageStatus.BUDGET_EXCEEDED: "battery budget exceeded",
    StageStatus.BELOW_DRY_MASS: "weight would drop below dry mass",
    StageStatus.MOTOR_LIMIT: "motor limit exceeded",
    StageStatus.STALL: "rotor stall (blade loading above limit)",
    StageStatus.THRUST_OUT_OF_RANGE: "thrust outside rotor range",
    StageStatus.NO_SOLUTION: "pack overhead alone exceeds the budget",
    StageStatus.BATTERY_POWER_LIMIT: "battery cannot deliver the power (voltage sag)",
    StageStatus.C_RATE_EXCEEDED: "battery C-rate above the limit",
    StageStatus.NO_ROTOR_THRUST: "rotor makes no thrust",
    StageStatus.ROTOR_MODEL_FAILED: "rotor model failed (inflow or rpm solve not bracketed or "
    "not converged, or thrust not rising with rpm)",
    StageStatus.NOT_CLOSED: "mass does not close (no take-off mass up to the maximum carries "
    "its own packs)",
    StageStatus.PACK_FIT_PAST_PEAK: "pack capacity past the mass fit's turning point (the fit "
    "says a bigger pack weighs less)",
    StageStatus.PACK_IMPLAUSIBLE: "pack specific energy above its chemistry's bound",
}


def reason_text(status: int) -> str:
    """Human-readable reasons for a status value ('' when feasible)."""
    status = int(status)
    return "; ".join(text for bit, text in REASONS.items() if status & int(bit))


class StageDetail(eqx.Module):
    """Per-stage values (arrays over stages; stages beyond the count have zero duration)."""

    weight_kg: Array
    thrust_N: Array
    shaft_power_W: Array  # per rotor
    electrical_power_W: Array  # whole vehicle
    rpm: Array
    capacity_mAh: Array
    pack_mass_kg: Array
    duration_h: Array
    status: Array


def stage_step(
    weight, t_h, on, is_last, offset, vehicle: Vehicle, prop: Propulsion, g, has_offsets: bool
):
    """One stage of the recursion at ``weight`` [kg] for ``t_h`` hours: (next weight, detail).

    ``vehicle`` has the rack already taken out of the budget (:func:`effective_vehicle`); ``on``
    False makes the stage empty (zero capacity, mass and status); ``offset`` [kg] is added to the
    fitted pack mass only when ``has_offsets``. The single definition of a stage shared by
    :func:`run_stages` and the paired sweep of :func:`sweep_target`."""
    losses = prop.losses
    n_rot = vehicle.n_rotors
    volts = prop.pack.nominal_voltage_V
    thrust = weight * (g / n_rot)
    log_t, log_p, log_n, in_range = prop.curve.log_eval(thrust)
    shaft, rpm = jnp.exp(log_p), jnp.exp(log_n)  # rpm: only a circuit motor and details use it
    p_elec, limit = electrical_power_W(prop.motor, shaft, thrust, rpm, volts)
    bat = stage_battery(losses, p_elec, t_h, is_last, n_rot, volts, prop.pack.cells)
    capacity = jnp.where(on, bat["capacity_mAh"], 0.0)
    fitted = prop.pack.mass_kg(capacity)
    if has_offsets:
        fitted = jnp.maximum(fitted + offset, 0.5 * fitted)
    pack = jnp.where(on, fitted + losses.pack_hardware_kg, 0.0)
    stall = prop.curve.loading_exceeds_log(log_t, log_n, vehicle.stall_ct_over_sigma)
    status = (
        bit_if(limit, StageStatus.MOTOR_LIMIT)
        | bit_if(stall, StageStatus.STALL)
        | bit_unless(in_range, StageStatus.THRUST_OUT_OF_RANGE)
        | bit_if(weight < vehicle.dry_mass_kg - 1e-9, StageStatus.BELOW_DRY_MASS)
        | bit_unless(bat["power_ok"], StageStatus.BATTERY_POWER_LIMIT)
        | bit_unless(bat["c_rate_ok"], StageStatus.C_RATE_EXCEEDED)
        | _pack_bits(prop.pack, capacity)
    )
    status = jnp.where(on, status, 0)
    out = StageDetail(
        weight_kg=weight,
        thrust_N=thrust,
        shaft_power_W=shaft,
        electrical_power_W=bat["battery_power_W"],
        rpm=rpm,
        capacity_mAh=capacity,
        pack_mass_kg=pack,
        duration_h=jnp.where(on, t_h, 0.0),
        status=status.astype(jnp.int32),
    )
    return weight - pack, out


def _pack_bits(pack, capacity_mAh):
    """The pack model used where it cannot hold: past its fit's turning point, or implying a
    specific energy no pack of its chemistry has (:class:`~stagedrone_jax.components.pack.
    AbstractPackModel`; a capacity of 0, an unused stage, is never flagged)."""
    return bit_if(pack.past_turning_point(capacity_mAh), StageStatus.PACK_FIT_PAST_PEAK) | bit_if(
        pack.implausible_specific_energy(capacity_mAh), StageStatus.PACK_IMPLAUSIBLE
    )


#: power-curve bits that mean the rotor model itself failed (not the design)
_ROTOR_SOLVE_BITS = FAILURE_BITS  # bracket failures, thrust not monotone, residual not converged


#: Relative tolerance of "within the limit", shared by the sweep's budget check (below) and the
#: co-design's feasibility test (:mod:`stagedrone_jax.analyses.codesign`): a value is within its
#: limit while value <= limit * (1 + FEASIBILITY_RTOL), a normalised constraint g = value / limit
#: - 1 while g <= FEASIBILITY_RTOL. 1e-9 only absorbs the rounding of sums over stages (1e-16 per
#: operation); a design 1e-9 over its budget is over it in both, so an optimiser result re-runs
#: feasibly in the sweep.
FEASIBILITY_RTOL = 1e-9


def exceeds_limit(value, limit):
    """``value > limit * (1 + FEASIBILITY_RTOL)``: the one "over the limit" test."""
    return value > limit * (1.0 + FEASIBILITY_RTOL)


def finish_status(stage_status, total, vehicle: Vehicle, prop: Propulsion):
    """Whole-sweep status: the stages' bits, the budget (rack excluded) and the curve's range."""
    over = exceeds_limit(total, vehicle.battery_budget_kg)
    status = jnp.asarray(stage_status, jnp.int32) | bit_if(over, StageStatus.BUDGET_EXCEEDED)
    curve = prop.curve.status
    no_thrust = curve & int(RotorStatus.NO_THRUST)
    status = status | bit_if(no_thrust, StageStatus.NO_ROTOR_THRUST)
    status = status | bit_if(curve & _ROTOR_SOLVE_BITS, StageStatus.ROTOR_MODEL_FAILED)
    return status.astype(jnp.int32)


def run_stages(
    durations_h,
    active,
    vehicle: Vehicle,
    prop: Propulsion,
    g: float = G0,
    pack_offset_kg=None,
    *,
    details: bool = True,
    check: bool = True,
):
    """Run the recursion over a fixed-length stage vector.

    Args:
        durations_h: (n,) stage durations [h] (ignored where not ``active``).
        active: (n,) bool, which stages exist.
        pack_offset_kg: optional (n,) mass added to the pack of each stage position [kg] (Monte
            Carlo residuals of the pack model; a pack never weighs less than half its fit).
        details: False keeps only running sums in the scan carry and returns ``None`` for the
            details: O(1) instead of O(n) memory per call, which is what keeps vmapped sweeps
            over stage counts and designs from being memory-bound (benchmarks/NOTES.md).
        check: check the inputs (default): the active durations must be finite and >= 0, and a
            pack model known now must describe real packs. ValueError for values known now; for
            traced durations a run-time error of the compiled code
            (:mod:`stagedrone_jax.numerics.checks`). ``check=False`` is for callers that checked
            at their own edge.
    Returns:
        (StageDetail or None, total_pack_mass_kg, status). With ``prop.losses`` the pack masses
        include the per-pack hardware and the budget excludes the rack
        (:mod:`stagedrone_jax.components.losses`).
    """
    if check:
        check_pack(prop.pack)
        durations_h = require(
            durations_h,
            lambda xp, d: finite_nonnegative(xp, d) | ~xp.asarray(active, bool),
            "durations_h",
            "every active stage needs a finite duration >= 0 h",
        )
    vehicle = effective_vehicle(vehicle, prop.losses)
    active = jnp.asarray(active)
    last = active & ~jnp.concatenate([active[1:], jnp.zeros((1,), bool)])
    offsets = jnp.zeros(jnp.shape(active)) if pack_offset_kg is None else pack_offset_kg
    has_offsets = pack_offset_kg is not None

    def step(weight, xs):
        t_h, on, is_last, offset = xs
        return stage_step(weight, t_h, on, is_last, offset, vehicle, prop, g, has_offsets)

    w0 = jnp.asarray(vehicle.takeoff_mass_kg)
    xs = (durations_h, active, last, offsets)
    if details:
        _, detail = jax.lax.scan(step, w0, xs)
        total = jnp.sum(detail.pack_mass_kg)
        stage_status = jnp.bitwise_or.reduce(detail.status)
    else:

        def step_sum(carry, x):
            weight, tot, st = carry
            weight, out = step(weight, x)
            return (weight, tot + out.pack_mass_kg, st | out.status), None

        init = (w0, jnp.zeros_like(w0 * durations_h[0]), jnp.zeros((), jnp.int32))
        (_, total, stage_status), _ = jax.lax.scan(step_sum, init, xs)
        detail = None
    return detail, total, finish_status(stage_status, total, vehicle, prop)


def _paired_sweep_target(endurance_h, vehicle, prop, max_stages: int, pack_offset_kg=None):
    """(total, status) for I = 1..max_stages, two stage counts per scan (optimisation C of
    benchmarks/NOTES.md).

    Lane pair (a, M - a), a = 0..M//2, runs the a stages of count a then, from take-off mass
    again, the M - a stages of count M - a: every one of the M scan steps is a real stage, where
    the masked form (:func:`target_mode` vmapped over I) spends half its steps on empty stages.
    Each lane's stages, pack offsets and sums are those of :func:`run_stages` in the same order,
    so the results agree with the masked form to rounding (tests/test_staging.py)."""
    veh = effective_vehicle(vehicle, prop.losses)
    M = max_stages
    w0 = jnp.asarray(veh.takeoff_mass_kg)
    has_offsets = pack_offset_kg is not None
    offsets = jnp.zeros((M,)) if pack_offset_kg is None else jnp.asarray(pack_offset_kg)
    zero = jnp.zeros_like(w0 * endurance_h)
    steps = jnp.arange(M)

    def pair(na, nb):
        t_a = endurance_h / jnp.maximum(na, 1)
        t_b = endurance_h / nb

        def step(carry, k):
            # one running (total, status) pair: where lane B starts (k == na) lane A's sums are
            # parked in (tot_a, st_a) and the running pair restarts from zero. Each stage's pack
            # mass and status then feed one sum each (two per-lane sums made XLA compute them
            # twice), added in the masked form's order.
            w, tot, st, tot_a, st_a = carry
            start_b = k == na
            w = jnp.where(start_b, w0, w)  # lane B starts again from take-off mass
            tot_a = jnp.where(start_b, tot, tot_a)
            st_a = jnp.where(start_b, st, st_a)
            tot = jnp.where(start_b, 0.0, tot)
            st = jnp.where(start_b, 0, st)
            in_a = k < na
            pos = jnp.where(in_a, k, k - na)
            is_last = (k == na - 1) | (k == M - 1)
            t_h = jnp.where(in_a, t_a, t_b)
            w_next, out = stage_step(
                w, t_h, True, is_last, offsets[pos], veh, prop, G0, has_offsets
            )
            return (w_next, tot + out.pack_mass_kg, st | out.status, tot_a, st_a), None

        none = jnp.zeros((), jnp.int32)
        init = (w0, zero, none, zero, none)
        (_, tot_b, st_b, tot_a, st_a), _ = jax.lax.scan(step, init, steps)
        return tot_a, st_a, tot_b, st_b

    a = jnp.arange(0, M // 2 + 1)
    b = M - a
    tot_a, st_a, tot_b, st_b = jax.vmap(pair)(a, b)
    # lane A of a = 0 is empty; for even M the middle pair has a = b (written twice, same value)
    total = jnp.zeros((M,), tot_b.dtype).at[b - 1].set(tot_b).at[a[1:] - 1].set(tot_a[1:])
    stage_status = jnp.zeros((M,), jnp.int32).at[b - 1].set(st_b).at[a[1:] - 1].set(st_a[1:])
    return total, finish_status(stage_status, total, veh, prop)


def uniform_durations(endurance_h, n_stages, max_stages: int):
    """(durations, active) for ``n_stages`` equal stages (eq 3) in a vector of ``max_stages``."""
    idx = jnp.arange(max_stages)
    active = idx < n_stages
    return jnp.where(active, endurance_h / n_stages, 0.0), active


def target_mode(
    endurance_h, n_stages, vehicle, prop, max_stages: int, pack_offset_kg=None, *, check=True
):
    """Total pack mass [kg] and status for ``n_stages`` uniform stages meeting ``endurance_h``.

    ``check``: as for :func:`run_stages` (``endurance_h`` finite and >= 0)."""
    if check:
        check_pack(prop.pack)
        endurance_h = _check_endurance(endurance_h)
    durations, active = uniform_durations(endurance_h, n_stages, max_stages)
    _, total, status = run_stages(
        durations, active, vehicle, prop, pack_offset_kg=pack_offset_kg, details=False, check=False
    )
    return total, status


def single_battery_endurance_h(vehicle: Vehicle, prop: Propulsion):
    """Hover endurance [h] with one pack of the whole budget (eq 1), and its status.

    With losses: the pack is the budget less the rack and one pack's hardware, flown at take-off
    power through the ESC, the pack resistance, usable fraction and reserve."""
    losses = prop.losses
    vehicle = effective_vehicle(vehicle, losses)
    capacity = prop.pack.capacity_mAh(vehicle.battery_budget_kg - losses.pack_hardware_kg)
    thrust = vehicle.takeoff_mass_kg * G0 / vehicle.n_rotors
    shaft, rpm, in_range = prop.curve(thrust)
    volts = prop.pack.nominal_voltage_V
    p_elec, limit = electrical_power_W(prop.motor, shaft, thrust, rpm, volts)
    endurance, power_ok, c_rate_ok = single_pack_battery(
        losses, capacity, p_elec, vehicle.n_rotors, volts, prop.pack.cells
    )
    status = (
        bit_if(limit, StageStatus.MOTOR_LIMIT)
        | bit_unless(in_range, StageStatus.THRUST_OUT_OF_RANGE)
        | bit_unless(power_ok, StageStatus.BATTERY_POWER_LIMIT)
        | bit_unless(c_rate_ok, StageStatus.C_RATE_EXCEEDED)
        | _pack_bits(prop.pack, capacity)
    )
    return endurance, status


def endurance_upper_bound_h(vehicle: Vehicle, prop: Propulsion):
    """An endurance no allocation can exceed: all the budget at the linear-term capacity
    (m >= b C for a pack model with a, c >= 0) flown at dry-mass power.

    With losses: budget less rack and one pack's hardware, usable fraction, hotel power and the
    best ESC efficiency (resistance and reserve only lower the endurance further)."""
    losses = prop.losses
    vehicle = effective_vehicle(vehicle, losses)
    volts = prop.pack.nominal_voltage_V
    cap = (vehicle.battery_budget_kg - losses.pack_hardware_kg) / prop.pack.b_kg_per_mAh
    thrust = vehicle.dry_mass_kg * G0 / vehicle.n_rotors
    shaft, rpm, _ = prop.curve(thrust)
    p_elec, _ = electrical_power_W(prop.motor, shaft, thrust, rpm, volts)
    p_min = p_elec / jnp.max(losses.esc_efficiency) + losses.hotel_power_W / vehicle.n_rotors
    return 1.05 * (cap * losses.usable_fraction) * volts / (1000.0 * p_min * vehicle.n_rotors)


def max_endurance_mode(
    n_stages, vehicle, prop, max_stages: int, n_iter: int = 40, pack_offset_kg=None
):
    """Longest endurance [h] whose ``n_stages`` uniform packs weigh exactly the budget (less the
    rack when ``prop.losses`` has one)."""
    e_hi = jax.lax.stop_gradient(endurance_upper_bound_h(vehicle, prop))
    budget = effective_vehicle(vehicle, prop.losses).battery_budget_kg

    def excess(e_h):
        total, _ = target_mode(
            e_h, n_stages, vehicle, prop, max_stages, pack_offset_kg, check=False
        )
        return total - budget

    e_h, ok = bracketed_root(excess, jnp.zeros_like(e_hi), e_hi, n_iter)
    _, status = target_mode(e_h, n_stages, vehicle, prop, max_stages, pack_offset_kg, check=False)
    status = status & ~int(StageStatus.BUDGET_EXCEEDED)  # at the root the budget is met
    status = status | bit_unless(ok, StageStatus.NO_SOLUTION)
    e_h = jnp.where(ok, e_h, 0.0)
    return e_h, status.astype(jnp.int32)


class SweepResult(eqx.Module):
    """One value per stage count I = 1..I_max (``takeoff_mass_kg``: each count's own take-off
    mass with closure sizing, :mod:`stagedrone_jax.system.closure`; None where it is the
    vehicle's)."""

    stage_counts: Array
    total_battery_mass_kg: Array
    endurance_h: Array
    status: Array
    takeoff_mass_kg: Array | None = None

    @property
    def feasible(self) -> Array:
        return self.status == 0


def sweep_target(
    endurance_h,
    vehicle,
    prop,
    max_stages: int,
    pack_offset_kg=None,
    *,
    paired: bool = True,
    check: bool = True,
) -> SweepResult:
    """Target mode for every I = 1..max_stages in one pass.

    ``paired`` (default) runs two stage counts per scan with no empty stages
    (:func:`_paired_sweep_target`, ~2-5x faster); ``paired=False`` is the plain masked form,
    :func:`target_mode` vmapped over I (the reference the tests compare against). ``check``: as
    for :func:`run_stages` (``endurance_h`` finite and >= 0)."""
    if check:
        check_pack(prop.pack)
        endurance_h = _check_endurance(endurance_h)
    counts = jnp.arange(1, max_stages + 1)
    if paired:
        total, status = _paired_sweep_target(endurance_h, vehicle, prop, max_stages, pack_offset_kg)
    else:
        total, status = jax.vmap(
            lambda n: target_mode(
                endurance_h, n, vehicle, prop, max_stages, pack_offset_kg, check=False
            )
        )(counts)
    return SweepResult(counts, total, jnp.full(total.shape, endurance_h), status)


def sweep_max_endurance(
    vehicle, prop, max_stages: int, n_iter: int = 40, pack_offset_kg=None
) -> SweepResult:
    """Max-endurance mode for every I = 1..max_stages in one vmapped pass.

    Raises ValueError for a pack model (known now) that cannot describe real packs."""
    check_pack(prop.pack)
    counts = jnp.arange(1, max_stages + 1)
    e_h, status = jax.vmap(
        lambda n: max_endurance_mode(n, vehicle, prop, max_stages, n_iter, pack_offset_kg)
    )(counts)
    budget = effective_vehicle(vehicle, prop.losses).battery_budget_kg
    total = jnp.full(e_h.shape, budget, dtype=e_h.dtype)
    return SweepResult(counts, total, e_h, status)


def best_index(result: SweepResult, mode: str) -> Array:
    """Index of the best feasible stage count (-1 when none is feasible).

    target: least total pack mass; max_endurance: longest endurance (any other ``mode`` is a
    ValueError)."""
    check_mode(mode)
    feasible = result.feasible
    if mode == "target":
        score = jnp.where(feasible, result.total_battery_mass_kg, jnp.inf)
        idx = jnp.argmin(score)
    else:
        score = jnp.where(feasible, result.endurance_h, -jnp.inf)
        idx = jnp.argmax(score)
    return jnp.where(jnp.any(feasible), idx, -1)
