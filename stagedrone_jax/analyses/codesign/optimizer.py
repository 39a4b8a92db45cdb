"""The constrained search: an augmented Lagrangian (Adam inside) over every stage count and
starting point at once, and the grid-search proof (see :mod:`stagedrone_jax.analyses.codesign`)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import Array

from stagedrone_jax.analyses.codesign.problem import (
    STAGE_CONSTRAINTS,
    CodesignProblem,
    Evaluation,
    design_of,
    design_propulsion,
    evaluate_vector,
    evaluate_vector_and_parts,
    evaluate_with,
)
from stagedrone_jax.numerics.batching import map_in_batches

# --------------------------------------------------------------------------------------------
# Optimiser: an augmented Lagrangian with Adam inside, vmapped over (stage count, start)
# --------------------------------------------------------------------------------------------
#
# Why an augmented Lagrangian (and not SLSQP or an interior point): every (stage count, start)
# lane runs in ONE compiled, vmapped program; the method must be a fixed sequence of array
# operations, with no per-lane line search, active-set change or QP solve whose length differs
# between lanes. The augmented Lagrangian needs only gradients of one smooth function per lane,
# so the inner solver can stay optax Adam (step size set per coordinate, insensitive to the
# scale differences between radius, angles and logits; the cosine decay settles the iterate),
# and the multipliers and penalty are per-lane arrays updated by a closed formula. Unlike the
# growing quadratic penalty it replaces, it converges to the constrained optimum with a bounded
# penalty (the multipliers carry the constraint forces), and the multipliers are the KKT
# sensitivities of the objective to each limit.
#
# Form (Nocedal & Wright, Numerical Optimization, 2nd ed., 2006, sec. 17.4, the unconstrained
# formulation for inequality constraints with its multiplier update, and the bound-constrained
# formulation: the box is kept by projection, only the general constraints enter the
# Lagrangian; the Powell-Hestenes-Rockafellar function), for constraints g_j <= 0:
#
#     L(x; lam, mu) = f(x) + sum_j (mu/2) [max(0, lam_j/mu + g_j(x))^2 - (lam_j/mu)^2]
#     every K inner steps: lam_j <- min(max(0, lam_j + mu g_j), lam_max)
#
# and the penalty rule of Birgin & Martinez (Practical Augmented Lagrangian Methods for
# Constrained Optimization, SIAM 2014, Algorithm 4.1): with V_j = max(g_j, -lam_j/mu) (violation
# and complementarity together), mu <- gamma mu only when ||V||_inf > tau ||V_prev||_inf, i.e.
# when the violation did not fall enough; lam_max is their multiplier safeguard.


@dataclasses.dataclass(frozen=True)
class OptimizerSettings:
    """Settings of :func:`optimize` (plain Python; static under jit)."""

    n_starts: int = 3
    n_steps: int = 200
    learning_rate: float = 0.02
    # initial penalty: the normalised objective (~1) and the start's violations (~0.1-1) make
    # the penalty term and the objective the same size at mu ~ 1, the scaling Birgin & Martinez
    # recommend; 10 (the old penalty's start) pushed the lanes of a tip-Mach-limited 7 kg case
    # deep inside and ended 10 % heavier (4.02 vs 3.66 kg, max_tip_mach 0.14, 100 steps); on
    # configs/paper_7kg.toml (8 stages, 100 steps, no constraint active at the end) the best
    # per stage count moves by under 0.6 % between the two, the overall best by 0.03 %
    mu_start: float = 1.0
    mu_max: float = 1e4  # the penalty never grows past this
    mu_growth: float = 3.0  # gamma: factor of a penalty increase
    violation_ratio: float = 0.5  # tau: mu grows unless ||V|| fell to tau x its last value
    multiplier_every: int = 10  # K: inner Adam steps between multiplier updates
    multiplier_max: float = 1e6  # safeguard: multipliers are kept in [0, multiplier_max]
    # the Lagrangian sees g + margin: the iterates settle at g = -margin, inside (and still
    # reported active, ACTIVE_TOL = 1e-3), not oscillating across the limit
    margin: float = 1e-4
    seed: int = 0
    chunk: int = 10  # steps per compiled call (progress and checkpoints in between)


def phr_terms(g, lam, mu):
    """Powell-Hestenes-Rockafellar terms (mu/2) [max(0, lam/mu + g)^2 - (lam/mu)^2] of
    constraints ``g`` <= 0 with multipliers ``lam`` >= 0 and penalty ``mu`` > 0 (elementwise).
    Continuously differentiable; its gradient is max(0, lam + mu g) dg."""
    s = lam / mu
    return 0.5 * mu * (jnp.maximum(0.0, s + g) ** 2 - s**2)


def augmented_lagrangian(f, g, lam, mu):
    """f + sum of :func:`phr_terms` (``g``, ``lam``: same shape; ``mu`` a scalar)."""
    return f + jnp.sum(phr_terms(g, lam, mu))


def multiplier_update(g, lam, mu, v_prev, settings: OptimizerSettings):
    """One outer iteration of the augmented Lagrangian at the inner iterate's constraints ``g``:
    (new multipliers, new penalty, ||V||_inf). Multipliers: lam <- clip(lam + mu g, 0, lam_max);
    penalty: times ``mu_growth`` (at most ``mu_max``) when ||V||_inf > ``violation_ratio`` x
    ``v_prev``, V = max(g, -lam/mu) (Birgin & Martinez 2014, Alg. 4.1). Entries with a
    non-finite g keep their multiplier and do not count in V."""
    ok = jnp.isfinite(g)
    gs = jnp.where(ok, g, 0.0)
    v = jnp.max(jnp.where(ok, jnp.abs(jnp.maximum(gs, -lam / mu)), 0.0))
    lam_new = jnp.where(ok, jnp.clip(lam + mu * gs, 0.0, settings.multiplier_max), lam)
    grow = v > settings.violation_ratio * v_prev
    mu_new = jnp.where(grow, jnp.minimum(mu * settings.mu_growth, settings.mu_max), mu)
    return lam_new, mu_new, v


def n_multipliers(problem: CodesignProblem) -> int:
    """Multipliers per lane: one per stage and per-stage constraint, and the budget."""
    return problem.max_stages * len(STAGE_CONSTRAINTS) + 1


def lane_constraints(problem: CodesignProblem, ev: Evaluation, n_stages, margin=0.0):
    """The constraints the augmented Lagrangian sees, flat (I_max x 7 per-stage entries, then
    the budget), shifted by ``margin``. Stages beyond ``n_stages`` (and the budget in
    max-endurance mode, met by construction) are -1: their multipliers stay 0. The radius limit
    is the box bound, kept by projection."""
    active = jnp.arange(problem.max_stages) < n_stages
    stage = jnp.where(active[:, None], ev.stage_g + margin, -1.0)
    budget = ev.g[-1] + margin if problem.mode == "target" else jnp.asarray(-1.0)
    return jnp.concatenate([stage.reshape(-1), jnp.reshape(budget, (1,))])


def _signed_objective(problem, ev: Evaluation):
    """Minimised quantity, normalised: mass / budget, or -endurance / reference endurance."""
    if problem.mode == "target":
        return ev.objective / problem.objective_scale
    return -ev.objective / problem.objective_scale


def _lane_loss(problem, fixed_design: bool, u, z, n_stages, lam, mu, margin):
    vec = problem.baseline_vector() if fixed_design else box_to_design(problem, u)
    ev = evaluate_vector(problem, vec, z, n_stages)
    obj = _signed_objective(problem, ev)
    c = lane_constraints(problem, ev, n_stages, margin)
    return augmented_lagrangian(obj, c, lam, mu), (obj, ev, c)


def box_to_design(problem: CodesignProblem, u) -> Array:
    """Design vector of box coordinates ``u`` in [0, 1]^n_design (clipped into the box)."""
    lo, hi = problem.lower, problem.upper
    return jnp.clip(lo + u * (hi - lo), lo, hi)


def _optimizer(settings: OptimizerSettings):
    sched = optax.cosine_decay_schedule(settings.learning_rate, settings.n_steps, alpha=0.02)
    return optax.adam(sched)


class OptState(eqx.Module):
    """Optimiser state for all lanes (leading axis = lane); plain arrays, checkpointable."""

    step: Array
    u: Array  # (L, n_design) design in [0, 1] box coordinates
    z: Array  # (L, I_max) allocation logits
    adam: tuple
    best_obj: Array  # (L,) best feasible normalised objective (inf = none yet)
    best_u: Array
    best_z: Array
    lam: Array  # (L, I_max * 7 + 1) multipliers (:func:`lane_constraints` order), >= 0
    mu: Array  # (L,) penalty parameter
    v_prev: Array  # (L,) ||V||_inf at the last multiplier update (inf before the first)


def _lanes(problem: CodesignProblem, n_starts: int):
    counts = np.arange(1, problem.max_stages + 1)
    return np.repeat(counts, n_starts), np.tile(np.arange(n_starts), len(counts))


def initial_state(problem: CodesignProblem, settings: OptimizerSettings, fixed_design: bool):
    n_starts = 1 if fixed_design else settings.n_starts
    n_lane, start = _lanes(problem, n_starts)
    lo, hi = np.asarray(problem.lower), np.asarray(problem.upper)
    base = np.clip((np.asarray(problem.baseline_vector()) - lo) / (hi - lo), 0.0, 1.0)
    rng = np.random.default_rng(settings.seed)
    starts = np.vstack([base[None], rng.uniform(0.1, 0.9, size=(max(n_starts - 1, 0), len(lo)))])
    u = starts[start]
    z = np.zeros((len(n_lane), problem.max_stages))
    params = (jnp.asarray(u), jnp.asarray(z))
    adam = jax.vmap(_optimizer(settings).init)(params)
    L = len(n_lane)
    # every leaf typed as a chunk returns it (no weak types): the first chunk then has the same
    # signature as the rest and one compiled program serves them all (a weakly typed inf here
    # made the first chunk a program of its own, traced and compiled twice per phase)
    dt = jnp.result_type(float)
    return (
        OptState(
            step=jnp.asarray(0, jnp.int32),
            u=params[0],
            z=params[1],
            adam=adam,
            best_obj=jnp.full((L,), jnp.inf, dt),
            best_u=params[0],
            best_z=params[1],
            lam=jnp.zeros((L, n_multipliers(problem)), dt),
            mu=jnp.full((L,), float(settings.mu_start), dt),
            v_prev=jnp.full((L,), jnp.inf, dt),
        ),
        jnp.asarray(n_lane),
    )


def initial_logits(problem: CodesignProblem) -> Array:
    """(I_max, I_max) starting logits per stage count: zeros, the paper's uniform split."""
    return jnp.zeros((problem.max_stages, problem.max_stages))


def _run_chunk_plain(problem, state: OptState, n_lane, *, settings, fixed_design, n_steps):
    opt = _optimizer(settings)
    total = settings.n_steps
    every = max(int(settings.multiplier_every), 1)

    def lane_step(u, z, adam, best_obj, best_u, best_z, lam, mu, v_prev, n, outer):
        (_, (obj, ev, c)), (gu, gz) = jax.value_and_grad(
            lambda uu, zz: _lane_loss(problem, fixed_design, uu, zz, n, lam, mu, settings.margin),
            argnums=(0, 1),
            has_aux=True,
        )(u, z)
        if fixed_design:
            gu = jnp.zeros_like(gu)
        ok = ev.feasible & jnp.isfinite(obj)
        better = ok & (obj < best_obj)
        best_obj = jnp.where(better, obj, best_obj)
        best_u = jnp.where(better, u, best_u)
        best_z = jnp.where(better, z, best_z)
        gu = jnp.where(jnp.isfinite(gu), gu, 0.0)
        gz = jnp.where(jnp.isfinite(gz), gz, 0.0)
        updates, adam = opt.update((gu, gz), adam, (u, z))
        u, z = optax.apply_updates((u, z), updates)
        u = jnp.clip(u, 0.0, 1.0)  # the box: projection (bound-constrained formulation)
        # outer iteration every K steps, at the inner iterate just evaluated
        lam_n, mu_n, v_n = multiplier_update(c, lam, mu, v_prev, settings)
        lam = jnp.where(outer, lam_n, lam)
        mu = jnp.where(outer, mu_n, mu)
        v_prev = jnp.where(outer, v_n, v_prev)
        viol = jnp.max(jnp.maximum(ev.g, 0.0))
        return (u, z, adam, best_obj, best_u, best_z, lam, mu, v_prev), (obj, viol)

    def step(st: OptState, _):
        outer = (st.step + 1) % every == 0
        out, hist = jax.vmap(lane_step, in_axes=(0,) * 9 + (0, None))(
            st.u,
            st.z,
            st.adam,
            st.best_obj,
            st.best_u,
            st.best_z,
            st.lam,
            st.mu,
            st.v_prev,
            n_lane,
            outer,
        )
        new = OptState(st.step + 1, *out)
        # a chunk always has the same length (one compilation); steps past the end are no-ops
        live = st.step < total
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), new, st)
        return new, hist

    return jax.lax.scan(step, state, None, length=n_steps)


_run_chunk = jax.jit(_run_chunk_plain, static_argnames=("settings", "fixed_design", "n_steps"))


def _run_chunk_leaves(problem, state: OptState, n_lane, **static):
    """:func:`_run_chunk_plain` with the new state as the tuple of its leaves (a runner's
    programs return nested tuples and dicts of arrays; the state keeps its structure)."""
    new, hist = _run_chunk_plain(problem, state, n_lane, **static)
    return tuple(jax.tree_util.tree_leaves(new)), hist


def _call_chunk(runner, problem, state: OptState, n_lane, static: dict):
    if runner is None:
        return _run_chunk(problem, state, n_lane, **static)
    leaves, hist = runner("codesign_chunk", _run_chunk_leaves, (problem, state, n_lane), static)
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(state), leaves), hist


class CodesignResult(eqx.Module):
    """Best feasible design per lane and per stage count, and the search history."""

    n_lane: Array  # (L,) stage count of each lane
    best_obj: Array  # (L,) best feasible normalised objective (inf = none)
    best_design: Array  # (L, n_design) design variables
    best_logits: Array  # (L, I_max)
    history_obj: Array  # (steps, L) normalised objective (without penalty)
    history_violation: Array  # (steps, L) largest constraint violation (0 = feasible)
    n_evaluations: int = eqx.field(static=True)  # value-and-gradient evaluations
    fixed_design: bool = eqx.field(static=True)
    multipliers: Array | None = None  # (L, I_max * 7 + 1) final multipliers (lane_constraints)
    penalty: Array | None = None  # (L,) final penalty parameter mu


def optimize(
    problem: CodesignProblem,
    settings: OptimizerSettings = OptimizerSettings(),
    *,
    fixed_design: bool = False,
    state: OptState | None = None,
    history=None,
    callback=None,
    runner=None,
) -> CodesignResult:
    """Co-design every stage count I = 1..I_max at once (vmapped lanes: I x starts).

    Method: an augmented Lagrangian (PHR form, Nocedal & Wright 2006 sec. 17.4) with optax
    Adam as the inner solver and the box kept by projection. Adam, and not a Newton/SQP inner
    step, because all lanes advance together in one compiled program: Adam needs no per-lane line
    search or active-set logic, only the exact JAX gradient of each lane's Lagrangian. Each lane
    carries its own multipliers (one per stage and per-stage constraint, and the budget:
    :func:`lane_constraints`) and penalty, updated every ``settings.multiplier_every`` steps by
    :func:`multiplier_update`; all of it lives in :class:`OptState`, so a resumed run is
    identical to an uninterrupted one. A lane's result is the best iterate that passed
    :func:`~stagedrone_jax.analyses.codesign.problem.is_feasible` (the sweep's tolerance).

    ``fixed_design`` optimises the allocation only (the baseline propeller). ``state`` and
    ``history`` (a pair of lists of (chunk, L) arrays) resume an interrupted run; ``callback(state,
    history)`` is called after every chunk (progress bars, checkpoints) and may raise to stop.
    ``runner``: how each chunk's compiled program is called, ``runner(name, fn, args, static)``
    returning ``fn(*args, **static)`` (e.g. :func:`stagedrone_jax.io.program_cache.call`, which
    keeps the traced program on disk); default: a direct call.
    """
    if state is None:
        state, n_lane = initial_state(problem, settings, fixed_design)
    else:
        n_lane = jnp.asarray(_lanes(problem, 1 if fixed_design else settings.n_starts)[0])
    hist_obj, hist_viol = ([], []) if history is None else history
    static = dict(settings=settings, fixed_design=fixed_design, n_steps=settings.chunk)
    while int(state.step) < settings.n_steps:
        k = min(settings.chunk, settings.n_steps - int(state.step))
        state, (ho, hv) = _call_chunk(runner, problem, state, n_lane, static)
        hist_obj.append(np.asarray(ho)[:k])
        hist_viol.append(np.asarray(hv)[:k])
        if callback is not None:
            callback(state, (hist_obj, hist_viol))
    if fixed_design:
        design = jnp.broadcast_to(problem.baseline_vector(), state.best_u.shape)
    else:
        design = box_to_design(problem, state.best_u)
    return CodesignResult(
        n_lane=n_lane,
        best_obj=state.best_obj,
        best_design=design,
        best_logits=state.best_z,
        history_obj=np.concatenate(hist_obj) if hist_obj else np.zeros((0, len(n_lane))),
        history_violation=np.concatenate(hist_viol) if hist_viol else np.zeros((0, len(n_lane))),
        n_evaluations=int(settings.n_steps * len(n_lane)),
        fixed_design=fixed_design,
        multipliers=state.lam,
        penalty=state.mu,
    )


def best_per_stage_count(result: CodesignResult, max_stages: int):
    """(I_max,) index of the best lane for each stage count (-1 where none was feasible)."""
    obj = np.asarray(result.best_obj)
    n = np.asarray(result.n_lane)
    out = np.full(max_stages, -1)
    for k in range(1, max_stages + 1):
        idx = np.nonzero(n == k)[0]
        j = idx[np.argmin(obj[idx])]
        out[k - 1] = j if np.isfinite(obj[j]) else -1
    return out


def best_lane(result: CodesignResult) -> int:
    """Lane of the best feasible objective overall (-1 when none is feasible)."""
    obj = np.asarray(result.best_obj)
    j = int(np.argmin(obj))
    return j if np.isfinite(obj[j]) else -1


# --------------------------------------------------------------------------------------------
# Grid search over the same space
# --------------------------------------------------------------------------------------------


def simplex_grid(n_stages: int, resolution: int) -> np.ndarray:
    """All allocations with fractions k_i / resolution, k_i >= 1, over ``n_stages`` parts."""
    if n_stages == 1:
        return np.ones((1, 1))
    if resolution < n_stages:
        raise ValueError(
            f"simplex_grid: resolution {resolution} < {n_stages} stages leaves no allocation "
            "with every stage at least one step"
        )
    rows = [
        c
        for c in itertools.product(range(1, resolution), repeat=n_stages - 1)
        if sum(c) < resolution
    ]
    arr = np.asarray(rows, float)
    return np.hstack([arr, resolution - arr.sum(1, keepdims=True)]) / resolution


def allocation_table(max_stages: int, resolution: int = 8, free_up_to: int = 3):
    """(fractions (K, I_max), n_stages (K,)): for I <= ``free_up_to`` a full simplex grid, for
    larger I the single uniform point (a dense grid over many stages is out of reach)."""
    fr, ns = [], []
    for n in range(1, max_stages + 1):
        pts = simplex_grid(n, resolution) if n <= free_up_to else np.full((1, n), 1.0 / n)
        pad = np.zeros((len(pts), max_stages))
        pad[:, :n] = pts
        fr.append(pad)
        ns.append(np.full(len(pts), n))
    return np.vstack(fr), np.concatenate(ns)


def _grid_eval_plain(problem, designs, fractions, n_stages, *, batch):
    def one_design(vec):
        design = design_of(vec)
        vehicle, prop, sized = design_propulsion(problem, vec)

        def one_alloc(frac, n):
            active = jnp.arange(problem.max_stages) < n
            ev = evaluate_with(problem, design, vehicle, prop, frac, active, sized)
            return jnp.where(ev.feasible, _signed_objective(problem, ev), jnp.inf)

        return jax.vmap(one_alloc)(fractions, n_stages)

    # one traced copy of the design's evaluation for every batch (243 = 3^5 designs do not
    # fill batches of 64: jax.lax.map would trace and compile it twice)
    return map_in_batches(one_design, designs, batch)


_grid_eval = jax.jit(_grid_eval_plain, static_argnames=("batch",))


def _grid_eval_dict(problem, designs, fractions, n_stages, *, batch):
    return {"objective": _grid_eval_plain(problem, designs, fractions, n_stages, batch=batch)}


def grid_search(
    problem: CodesignProblem,
    points_per_variable: int = 5,
    *,
    alloc_resolution: int = 8,
    free_alloc_up_to: int = 3,
    batch: int = 64,
    runner=None,
):
    """Dense vmapped grid over the design box x stage counts x allocations (same model, same
    constraints, same feasibility test as :func:`optimize`).

    Returns a dict: best normalised objective, its design vector, stage count and fractions, the
    number of model evaluations (design x allocation points) and of BEMT power-curve builds.
    ``runner``: as for :func:`optimize`.
    """
    levels = [
        np.linspace(float(lo), float(hi), points_per_variable)
        for lo, hi in zip(np.asarray(problem.lower), np.asarray(problem.upper), strict=True)
    ]
    designs = np.array(list(itertools.product(*levels)))
    fractions, n_stages = allocation_table(problem.max_stages, alloc_resolution, free_alloc_up_to)
    args = (problem, jnp.asarray(designs), jnp.asarray(fractions), jnp.asarray(n_stages))
    if runner is None:
        obj = np.asarray(_grid_eval(*args, batch=batch))
    else:
        out = runner("codesign_grid", _grid_eval_dict, args, {"batch": batch})
        obj = np.asarray(out["objective"])
    i, k = np.unravel_index(np.argmin(obj), obj.shape)
    found = bool(np.isfinite(obj[i, k]))
    return dict(
        objective=float(obj[i, k]) if found else math.inf,
        design=designs[i] if found else None,
        n_stages=int(n_stages[k]) if found else None,
        fractions=fractions[k] if found else None,
        n_evaluations=int(obj.size),
        n_power_curves=int(len(designs)),
        objective_table=obj,
        designs=designs,
        alloc_n_stages=n_stages,
    )


def logits_of_fractions(fractions) -> Array:
    """Logits whose masked softmax gives ``fractions`` (zeros where the fraction is 0)."""
    f = jnp.asarray(fractions)
    return jnp.where(f > 0, jnp.log(jnp.where(f > 0, f, 1.0)), 0.0)


# --------------------------------------------------------------------------------------------
# Reporting helpers and the `stagedrone optimize` runner
# --------------------------------------------------------------------------------------------


@jax.jit
def evaluate_lanes(problem, design_vecs, logits, n_stages):
    return jax.vmap(lambda v, z, n: evaluate_vector(problem, v, z, n))(
        design_vecs, logits, n_stages
    )


@jax.jit
def evaluate_lanes_and_parts(problem, design_vecs, logits, n_stages):
    """(:func:`evaluate_lanes`, each lane's sized parts or None) in one program: the report of
    ``stagedrone optimize`` needs both, and the parts sizing (a full-throttle rotor solve) is
    the costliest piece of the program to trace and compile."""
    return jax.vmap(lambda v, z, n: evaluate_vector_and_parts(problem, v, z, n))(
        design_vecs, logits, n_stages
    )
