"""Closure sizing: the take-off mass each stage count needs, solved from the dry mass up.

The paper's target mode (:func:`~stagedrone_jax.system.staging.sweep_target`) fixes the take-off
mass at its maximum and flies whatever battery budget the packs do not use as ballast. A vehicle
that closes carries exactly its packs: W_1 = W_dry + sum_i m_i(W_i), where the packs are the
ones the recursion sizes on the way down (Kim & Son 2025, eqs 1-4).

The recursion runs backwards. The vehicle ends the mission at its dry mass (W_{I+1} = W_dry, the
last pack dropped); stage i starts at the weight W_i that solves

    W_i - m(W_i) = W_{i+1}        m(W) = the pack stage i needs when it starts at W

one scalar equation per stage, solved by Newton's method from the left (m is convex in W, since
hover power grows like W^1.5, so the residual is concave and Newton from below is monotone), and
differentiated implicitly (``lax.custom_root``: dW_i/dp = -g_p / g_W, never through the loop).
The take-off mass is W_1. No outer iteration: every stage count costs one pass of I stage solves,
and the sweep pairs counts a and I_max - a in one scan as the fixed-take-off sweep does.

Status: the stage bits of :func:`~stagedrone_jax.system.staging.stage_step`, BUDGET_EXCEEDED when
W_1 is above the maximum take-off mass (the battery budget is that maximum less the dry mass), and
NOT_CLOSED when a stage's solve does not converge (its residual is checked, not assumed) or no
weight up to the cap closes (dm/dW >= 1: the pack grows faster than the weight it lifts).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from stagedrone_jax.components.losses import effective_vehicle
from stagedrone_jax.numerics.rootfind import scalar_tangent_solve
from stagedrone_jax.numerics.status import bit_unless
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.staging import (
    StageStatus,
    SweepResult,
    check_pack,
    finish_status,
    stage_step,
)
from stagedrone_jax.system.vehicle import Propulsion, Vehicle

__all__ = ["NEWTON_STEPS", "closure_stages", "sweep_closure"]

#: Most residual evaluations per stage solve (the solve stops earlier where it has converged).
#: A stage that has not converged by then is NOT_CLOSED: its residual is checked, not assumed.
NEWTON_STEPS = 12

#: the weight cap of each stage solve, as a multiple of the maximum take-off mass: past it the
#: power curve is extrapolated (its range ends at 1.05 x the maximum), so a root there is not
#: trusted and the stage is NOT_CLOSED.
_CAP = 1.05


def _tolerance(dtype) -> float:
    # relative residual accepted as converged: ~1e-12 in float64, ~6e-6 in float32
    return float(jnp.finfo(dtype).eps) ** 0.75


#: a solve also stops after an evaluation whose Newton step s is small enough that the error
#: left after taking it, |m''| s^2 / (2 g') (Newton's quadratic term), is below this fraction of
#: the tolerance, with a safety factor of 4 on m''. m'' is measured: the finite difference of
#: dm/dW between this evaluation and the previous stage's last one (the non-last stages of a
#: lane share one pack function m(W); only W_next changes). Where no such point exists (a
#: lane's last two stages, pack offsets) only the step test applies.
_PREDICTED_FRACTION = 1e-3


def _growth_guess(w_next, m_guess):
    """W0 = w_next + m_guess (1 + m_guess / w_next)^1.5: hover power grows about as W^1.5, so
    from the next stage's pack ``m_guess`` this starts close to the root and, the residual being
    concave (m convex in W), on its left."""
    return w_next + m_guess * (1.0 + m_guess / w_next) ** 1.5


def _solve_stage(
    w_next, w_guess, w_known, slope_known, t_h, is_last, offset, veh, prop, has_offsets, w_cap
):
    """(W, pack mass, status, converged, W evaluated last, dm/dW there) of one stage: the start
    weight W with W - m(W) = ``w_next``, its pack m = W - w_next and the stage's status bits.

    ``w_guess`` [kg]: the starting point (:func:`_growth_guess`, or an extrapolation of the
    lane's previous roots). ``w_known`` [kg], ``slope_known``: a weight where dm/dW of this
    same pack function is known, or nan where none is; it only enables the predicted-error
    stop (``_PREDICTED_FRACTION``). Newton from either side is monotone after at most one step
    (g concave), and most stages converge in one or two evaluations."""

    def evaluate(w):
        _, out = stage_step(w, t_h, True, is_last, offset, veh, prop, G0, has_offsets)
        return w - out.pack_mass_kg - w_next, out.status

    def residual(w):
        return evaluate(w)[0]

    def solve(f, w0):
        tol = _tolerance(w0.dtype)

        # Newton until a step is within tolerance (the residual then is of the order of the
        # step squared), or its predicted remaining error is far below it, at most
        # NEWTON_STEPS evaluations. A while loop, so that the many easy stages do not pay for
        # the few hard ones; vmapped, it runs while any lane is unconverged, and converged or
        # hopeless lanes stay put. The loop carries the residual and its slope only: the
        # status bits are evaluated once, after it, at the weight evaluated last (the bits the
        # loop would have kept), so that the jvp in the loop does not carry them.
        def cond(state):
            i, _, stop, _, _, _ = state
            return (i < NEWTON_STEPS) & ~stop

        def body(state):
            i, w, _, _, _, _ = state
            g, dg = jax.jvp(residual, (w,), (jnp.ones_like(w),))
            ok = dg > 0.0
            step = jnp.where(ok, -g / jnp.where(ok, dg, 1.0), 0.0)
            w_new = jnp.clip(w + step, w_next, w_cap)
            # m'' from this slope and the one known at w_known (nan where none: never true)
            dw = w - w_known
            c4 = 4.0 * jnp.abs(((1.0 - dg) - slope_known) / jnp.where(dw != 0.0, dw, jnp.nan))
            predicted = c4 * step * step <= (2.0 * _PREDICTED_FRACTION * tol) * dg * jnp.abs(w)
            small = (jnp.abs(step) <= tol * jnp.abs(w)) | predicted
            done = small & ok & (w_new < w_cap)
            # hopeless: the pack grows faster than the weight (dg <= 0), or the root lies past
            # the cap; stopping there keeps infeasible lanes from holding the batch up
            hopeless = ~ok | ((w >= w_cap) & (g < 0.0))
            w_out = jnp.where(hopeless, w, w_new)
            return i + 1, w_out, done | hopeless, done, w, 1.0 - dg

        no = jnp.zeros(jnp.shape(w0), bool)
        init = (0, w0, no, no, w0, jnp.zeros_like(w0))
        _, w, _, converged, w_eval, slope = jax.lax.while_loop(cond, body, init)
        status = evaluate(w_eval)[1]
        # custom_root's aux must be floats: the flag and the status bits (< 2^24, exact)
        aux = jnp.stack([converged.astype(w.dtype), status.astype(w.dtype), w_eval, slope])
        return w, aux

    w0 = jnp.clip(jax.lax.stop_gradient(w_guess), w_next, w_cap)
    w, aux = jax.lax.custom_root(residual, w0, solve, scalar_tangent_solve, has_aux=True)
    aux = jax.lax.stop_gradient(aux)
    converged = aux[0] > 0.5
    status = aux[1].astype(jnp.int32) | bit_unless(converged, StageStatus.NOT_CLOSED)
    return w, w - w_next, status, converged, aux[2], aux[3]


def closure_stages(durations_h, n_stages, vehicle: Vehicle, prop: Propulsion, pack_offset_kg=None):
    """Take-off mass [kg], total pack mass [kg] and status of ``n_stages`` stages flown for
    ``durations_h`` (a (max_stages,) vector whose first ``n_stages`` entries are used, in flight
    order), closed from the dry mass ``vehicle.dry_mass_kg`` up.

    ``vehicle.takeoff_mass_kg`` is the maximum take-off mass (feasible only at or below it).
    The masked reference form: every position of the vector is a scan step, positions past
    ``n_stages`` leave the weight unchanged. :func:`sweep_closure` is the paired, batched form."""
    veh = effective_vehicle(vehicle, prop.losses)
    n = jnp.shape(durations_h)[0]
    has_offsets = pack_offset_kg is not None
    offsets = jnp.zeros((n,)) if pack_offset_kg is None else jnp.asarray(pack_offset_kg)
    w_cap = jax.lax.stop_gradient(_CAP * veh.takeoff_mass_kg)
    dry = veh.dry_mass_kg
    zero = jnp.zeros_like(dry * durations_h[0])

    def step(carry, j):  # j = n-1 .. 0, flight position
        w, m_prev, tot, st = carry
        on = j < n_stages
        w_new, m, s, *_ = _solve_stage(
            w,
            _growth_guess(w, m_prev),
            jnp.nan,
            0.0,
            durations_h[j],
            j == n_stages - 1,
            offsets[j],
            veh,
            prop,
            has_offsets,
            w_cap,
        )
        return (
            jnp.where(on, w_new, w),
            jnp.where(on, m, m_prev),
            tot + jnp.where(on, m, 0.0),
            st | jnp.where(on, s, jnp.int32(0)),
        ), None

    init = (dry + zero, zero, zero, jnp.zeros((), jnp.int32))
    (w1, _, total, st), _ = jax.lax.scan(step, init, jnp.arange(n - 1, -1, -1))
    return w1, total, finish_status(st, total, veh, prop)


#: stages of each lane's second count (lane B) solved ahead of the paired scan, from the dry
#: mass up, so that its start costs the scan one evaluation per stage instead of a full solve
_PRESOLVED = 5

#: roots a lane remembers: its next root is guessed by the polynomial through the last
#: _HISTORY of them (of degree _HISTORY - 1; lower while fewer are known)
_HISTORY = 6


def _extrapolate(hist, order: int):
    """The next value of a smooth sequence from its last ``order`` values (``hist[0]`` the
    newest), by the polynomial of degree ``order - 1`` through them: sum_j (-1)^(j+1)
    C(order, j) hist[j-1]."""
    out = 0.0
    for j in range(1, order + 1):
        out = out + ((-1) ** (j + 1) * math.comb(order, j)) * hist[j - 1]
    return out


def _paired_closure(endurance_h, veh, prop, max_stages: int, pack_offset_kg=None):
    """(takeoff, total, status) for I = 1..max_stages: counts a and M - a share one scan of M
    stage solves (as :func:`~stagedrone_jax.system.staging.sweep_target` pairs them).

    Vmapped, each scan step's Newton loop runs until its slowest lane has converged, so the
    cost is set by the worst starting guess in the batch. Two things keep it near one
    evaluation per stage: (1) lane B's first ``_PRESOLVED`` stages, which start from the dry
    mass with no previous pack to guess from, are solved ahead of the scan for all lanes at
    once and the scan starts there; (2) past its first stages a lane guesses W_i by polynomial
    extrapolation of its previous roots (degree up to ``_HISTORY - 1``, from three roots on;
    all non-last stages of a lane solve the same equation, only W_next changes), and m'' from
    its previous two stages lets a solve stop as
    soon as the error left after its last Newton step is predicted to be far below the
    tolerance. The roots are those of the plain solve to rounding (same equation, same
    tolerance or tighter)."""
    M = max_stages
    dry = veh.dry_mass_kg
    w_cap = jax.lax.stop_gradient(_CAP * veh.takeoff_mass_kg)
    has_offsets = pack_offset_kg is not None
    offsets = jnp.zeros((M,)) if pack_offset_kg is None else jnp.asarray(pack_offset_kg)
    zero = jnp.zeros_like(dry * endurance_h)
    nan = jnp.full_like(zero, jnp.nan)
    n_pre = min(_PRESOLVED, M)

    def pair(na, nb):
        t_a = endurance_h / jnp.maximum(na, 1)
        t_b = endurance_h / nb

        def pre_step(carry, back):
            w, m_prev = carry
            pos = jnp.maximum(nb - 1 - back, 0)
            w_new, m, *_ = _solve_stage(
                w,
                _growth_guess(w, m_prev),
                nan,
                zero,
                t_b,
                back == 0,
                offsets[pos],
                veh,
                prop,
                has_offsets,
                w_cap,
            )
            return (w_new, m), w_new

        _, guess_b = jax.lax.scan(pre_step, (dry + zero, zero), jnp.arange(n_pre))
        guess_b = jax.lax.stop_gradient(guess_b)

        def step(carry, k):
            # lane A: steps k < na, its stages last to first; lane B: the rest. Where lane B
            # starts, lane A's results are parked and the running values restart from dry.
            w, m_prev, tot, st, w_a, tot_a, st_a, hist, nh, we1, d1 = carry
            start_b = k == na
            w_a = jnp.where(start_b, w, w_a)
            tot_a = jnp.where(start_b, tot, tot_a)
            st_a = jnp.where(start_b, st, st_a)
            w = jnp.where(start_b, dry + zero, w)
            m_prev = jnp.where(start_b, zero, m_prev)
            tot = jnp.where(start_b, zero, tot)
            st = jnp.where(start_b, jnp.int32(0), st)
            nh = jnp.where(start_b, 0, nh)
            in_a = k < na
            back = jnp.where(in_a, k, k - na)  # 0 = the lane's last stage
            pos = jnp.where(in_a, na - 1 - back, nb - 1 - back)  # flight position
            t_h = jnp.where(in_a, t_a, t_b)
            # the starting guess: presolved (lane B's first stages), else the polynomial through
            # the lane's last roots (up to _HISTORY of them, at least three), else the growth
            # rule
            w0 = _growth_guess(w, m_prev)
            for order in range(3, _HISTORY + 1):
                w0 = jnp.where(nh >= order, _extrapolate(hist, order), w0)
            pre = ~in_a & (back < n_pre)
            w0 = jnp.where(pre, guess_b[jnp.clip(back, 0, n_pre - 1)], w0)
            # the previous stage's last evaluation: a point of the same m(W) with its slope
            # (none for the lane's first two stages, nor with pack offsets: each position's
            # pack then differs)
            known = (nh >= 1) & (back > 0) & (not has_offsets)
            w_known = jnp.where(known, we1, jnp.nan)
            w_new, m, s, _, w_eval, slope = _solve_stage(
                w, w0, w_known, d1, t_h, back == 0, offsets[pos], veh, prop, has_offsets, w_cap
            )
            # only the non-last stages (one equation per lane phase) feed the history
            push = back > 0
            newest = jax.lax.stop_gradient(w_new)[None]
            hist = jnp.where(push, jnp.concatenate([newest, hist[:-1]]), hist)
            nh = jnp.where(push, nh + 1, nh)
            we1 = jnp.where(push, w_eval, we1)
            d1 = jnp.where(push, slope, d1)
            carry = (w_new, m, tot + m, st | s, w_a, tot_a, st_a, hist, nh, we1, d1)
            return carry, None

        none = jnp.zeros((), jnp.int32)
        hist0 = jnp.zeros((_HISTORY,), zero.dtype) + zero
        init = (dry + zero, zero, zero, none, dry + zero, zero, none, hist0, none)
        init = init + (zero, zero)
        out, _ = jax.lax.scan(step, init, jnp.arange(M))
        w_b, _, tot_b, st_b, w_a, tot_a, st_a = out[:7]
        return w_a, tot_a, st_a, w_b, tot_b, st_b

    a = jnp.arange(0, M // 2 + 1)
    b = M - a
    w_a, tot_a, st_a, w_b, tot_b, st_b = jax.vmap(pair)(a, b)

    def scatter(vb, va, dtype):
        return jnp.zeros((M,), dtype).at[b - 1].set(vb).at[a[1:] - 1].set(va[1:])

    takeoff = scatter(w_b, w_a, w_b.dtype)
    total = scatter(tot_b, tot_a, tot_b.dtype)
    stage_status = scatter(st_b, st_a, jnp.int32)
    return takeoff, total, finish_status(stage_status, total, veh, prop)


def sweep_closure(
    endurance_h, vehicle: Vehicle, prop: Propulsion, max_stages: int, pack_offset_kg=None
) -> SweepResult:
    """Closure sizing for every I = 1..max_stages in one pass, uniform stages t = E / I (eq 3).

    ``vehicle.takeoff_mass_kg`` is the maximum take-off mass and ``vehicle.dry_mass_kg`` the
    mass without packs; the result's ``takeoff_mass_kg`` is the closed W_1 of each I (the cap
    where it does not close). Inputs are not checked here (the public edge,
    :func:`~stagedrone_jax.analyses.case.evaluate_sweep`, checks them); a pack model known
    now must describe real packs (ValueError)."""
    check_pack(prop.pack)
    veh = effective_vehicle(vehicle, prop.losses)
    counts = jnp.arange(1, max_stages + 1)
    takeoff, total, status = _paired_closure(endurance_h, veh, prop, max_stages, pack_offset_kg)
    endurance = jnp.full(total.shape, endurance_h)
    return SweepResult(counts, total, endurance, status, takeoff_mass_kg=takeoff)
