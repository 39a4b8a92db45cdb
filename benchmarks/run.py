"""Performance benchmarks (issue 5): the batched engine against the plain NumPy way, side by side.

    python benchmarks/run.py            # full run, ~5-8 min on an idle 2-core machine
    python benchmarks/run.py --quick    # small sizes, < 1 min (smoke test)
    python benchmarks/run.py --out DIR  # where RESULTS.md, results.json, scaling.png go

Case: the paper's 7 kg quad (configs/paper_7kg.toml), target mode, 24 blade stations, the
Re-dependent NACA 0012 table. What is measured (every JAX number: ahead-of-time
``jax.jit(f).lower(...).compile()`` timed on its own, then the median of repeated calls):

1. plain vs ours on the same work, I = 1..40 (quick: 1..3): the plain baseline
   (benchmarks/plain_numpy.py: Python loops over stage counts and stages, a direct BEMT RPM solve
   per stage; scalar station loop, and a station-vectorised NumPy variant) against
   ``design.sweep_design`` (power curve + every stage count in one compiled pass). The scalar
   baseline is timed on a prefix of the stage counts and extrapolated by its per-stage cost
   (every stage does the same fixed-iteration work); extrapolated numbers are labelled.
2. ours: one design I = 1..500; 1024 designs x I = 1..500 (vmap over designs); time vs I_max
   (50..1000) and vs design count (1..4096); peak memory (XLA's compiled memory analysis and the
   process's ru_maxrss, one subprocess per design count); float64 and float32 (separate
   processes: x64 is process-wide) and their relative difference.
3. one gradient (of one stage count's pack mass w.r.t. the four design variables) vs one forward:
   the value on its own (``target_mode``, the co-design form) and one entry of the whole sweep.
5. the batch point again sharded over one forced CPU device per core (``sharding.sharded_sweep``).
4. where the time goes (power curve vs staging scan vs the per-stage lookups), an operation count
   per design, and the measured effect of the optimisations proposed in benchmarks/NOTES.md.

Writes RESULTS.md, results.json (atomically) and scaling.png. The machine (CPU model, cores,
load average, JAX version) is recorded: timings on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import pathlib
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
CONFIG = REPO / "configs" / "paper_7kg.toml"
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(HERE))

FULL = dict(
    cmp_stages=40,
    scalar_stages=8,  # scalar plain baseline timed on I = 1..8 (36 stages), extrapolated to 1..40
    max_stages=500,
    imax=[50, 100, 200, 500, 1000],
    designs=[1, 4, 16, 64, 256, 1024, 4096],
    batch=1024,
    repeats=5,
    time_budget_s=25.0,  # per measured point: fewer repeats when one call is slow
    mem_limit_GB=5.0,  # do not run a point whose compiled temp memory exceeds this
)
QUICK = dict(  # one process per precision, no profile: compile time dominates
    cmp_stages=3,
    scalar_stages=2,
    max_stages=50,
    imax=[50],
    designs=[1, 8],
    batch=8,
    repeats=3,
    time_budget_s=5.0,
    mem_limit_GB=2.0,
)

GOALS = dict(
    single_run_s=10e-3,
    single_compile_s=5.0,
    batch_run_s=2.0,
    batch_memory_GB=2.0,
    grad_over_forward=3.0,
    speedup=1e4,
    f32_rel=1e-4,
)


# ---------------------------------------------------------------------------------------------
# helpers that run inside a worker (JAX imported lazily, after the x64 switch is set)
# ---------------------------------------------------------------------------------------------


def _setup():
    import jax.numpy as jnp

    from stagedrone_jax.builders import build_models
    from stagedrone_jax.config import load_config
    from stagedrone_jax.design import design_from_config

    cfg = load_config(CONFIG)
    models = build_models(cfg)
    design, shape = design_from_config(cfg)
    target_h = jnp.asarray(cfg.mission.target_endurance_min / 60.0, jnp.result_type(float))
    return models, design, shape, target_h


def _design_batch(base, n: int):
    """``n`` designs: the config's first, then uniform random perturbations (seed 0): radius and
    solidity +-15 %, twist +-5 deg, pitch +-2 deg. Identical in every worker."""
    import jax.numpy as jnp
    import numpy as np

    from stagedrone_jax.design import PropDesign

    rng = np.random.default_rng(0)
    u = rng.uniform(-1.0, 1.0, (max(n, 1), 4))
    u[0] = 0.0
    b = [float(x) for x in (base.radius_m, base.solidity, base.twist_deg, base.pitch_075_deg)]
    cols = (
        b[0] * (1 + 0.15 * u[:n, 0]),
        b[1] * (1 + 0.15 * u[:n, 1]),
        b[2] + 5.0 * u[:n, 2],
        b[3] + 2.0 * u[:n, 3],
    )
    dt = jnp.result_type(float)
    return PropDesign(*(jnp.asarray(c, dt) for c in cols))


def _aot(fn, *args):
    """(compiled, lower+compile seconds) by ahead-of-time compilation."""
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t0


def _time(compiled, *args, repeats: int, budget_s: float):
    """Median and min of repeated calls after one warm-up call (fewer repeats if slow; a single
    call when one call alone exceeds ``budget_s``: compilation is already done ahead of time)."""
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    first = time.perf_counter() - t0
    if first > budget_s:  # one call exceeds the budget: it is the measurement (no warm-up)
        return dict(run_median_s=first, run_min_s=first, repeats=1), out
    n = max(1, min(repeats, int(budget_s / max(first, 1e-9))))
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return dict(run_median_s=statistics.median(times), run_min_s=min(times), repeats=n), out


def _memory(compiled) -> dict:
    try:
        m = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - not every backend reports it
        return {}
    keys = ("temp_size_in_bytes", "argument_size_in_bytes", "output_size_in_bytes")
    out = {k.replace("_size_in_bytes", "_MB"): getattr(m, k, 0) / 1e6 for k in keys}
    out["total_MB"] = sum(out.values())
    return out


def _flops(compiled):
    try:
        ca = compiled.cost_analysis()
        ca = ca[0] if isinstance(ca, (list, tuple)) else ca
        return float(ca.get("flops", float("nan")))
    except Exception:  # noqa: BLE001
        return float("nan")


def _rss_MB() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def _sweep_fn(shape, max_stages):
    from stagedrone_jax.design import sweep_design

    def one(models, design, target_h):
        return sweep_design(models, design, shape, target_h, max_stages=max_stages)

    return one


# ---------------------------------------------------------------------------------------------
# workers
# ---------------------------------------------------------------------------------------------


def worker_point(p, n_designs: int, max_stages: int, save: str | None):
    """One (design count, I_max) point in this process's precision; memory from a fresh process."""
    import jax
    import numpy as np

    rss0 = _rss_MB()
    models, base, shape, target_h = _setup()
    one = _sweep_fn(shape, max_stages)
    if n_designs == 1:
        fn, design = one, base
    else:
        fn, design = jax.vmap(one, (None, 0, None)), _design_batch(base, n_designs)
    compiled, compile_s = _aot(fn, models, design, target_h)
    mem = _memory(compiled)
    res = dict(
        designs=n_designs,
        max_stages=max_stages,
        dtype=str(np.dtype(jax.numpy.result_type(float))),
        compile_s=compile_s,
        memory=mem,
        rss_before_MB=rss0,
    )
    if mem.get("temp_MB", 0.0) > 1e3 * p["mem_limit_GB"]:
        res["skipped"] = f"compiled temp memory {mem['temp_MB'] / 1e3:.1f} GB > limit"
        return res
    timing, out = _time(
        compiled, models, design, target_h, repeats=p["repeats"], budget_s=p["time_budget_s"]
    )
    res.update(timing)
    res["rss_peak_MB"] = _rss_MB()
    res["per_design_ms"] = 1e3 * res["run_median_s"] / n_designs
    res["stage_steps_per_s"] = n_designs * max_stages**2 / res["run_median_s"]
    if save:
        np.savez(
            save,
            total=np.asarray(out.total_battery_mass_kg, np.float64),
            status=np.asarray(out.status),
        )
    return res


def worker_main(p, full_sweep: bool = True):
    """Same-work comparison run, one design I=1..max, gradient vs forward (this precision)."""
    import jax
    import numpy as np

    models, design, shape, target_h = _setup()
    out = {}
    # ours on the work of the plain comparison (power curve included)
    compiled, compile_s = _aot(_sweep_fn(shape, p["cmp_stages"]), models, design, target_h)
    timing, res = _time(compiled, models, design, target_h, repeats=p["repeats"], budget_s=5.0)
    out["cmp"] = dict(
        compile_s=compile_s, totals=np.asarray(res.total_battery_mass_kg).tolist(), **timing
    )
    # gradient of one stage count's total pack mass w.r.t. the design vs the forward pass
    M = p["max_stages"]
    k = min(10, M - 1)
    sweep = _sweep_fn(shape, M)

    def mass_k(design, models, target_h):
        return sweep(models, design, target_h).total_battery_mass_kg[k]

    fwd_c, fwd_compile = _aot(mass_k, design, models, target_h)
    fwd_t, fwd_val = _time(fwd_c, design, models, target_h, repeats=p["repeats"], budget_s=5.0)
    grad_c, grad_compile = _aot(jax.grad(mass_k), design, models, target_h)
    grad_t, g = _time(grad_c, design, models, target_h, repeats=p["repeats"], budget_s=10.0)
    out["grad"] = dict(
        stage_count=k + 1,
        max_stages=M,
        forward_scalar=dict(compile_s=fwd_compile, **fwd_t),
        gradient=dict(compile_s=grad_compile, **grad_t),
        value_kg=float(fwd_val),
        gradient_values=[float(x) for x in jax.tree_util.tree_leaves(g)],
        gradient_finite=bool(all(np.isfinite(x) for x in jax.tree_util.tree_leaves(g))),
    )
    out["grad"]["ratio_vs_scalar_forward"] = grad_t["run_median_s"] / fwd_t["run_median_s"]
    # the co-design form: one stage count's objective on its own (target_mode, the I_max-long
    # masked scan codesign.py differentiates), not one entry picked out of the whole sweep
    if full_sweep:  # (skipped by --quick: two more compiles)
        from stagedrone_jax.api import make_propulsion
        from stagedrone_jax.design import with_design
        from stagedrone_jax.staging import target_mode

        def objective(design, models, target_h):
            m = with_design(models, design, shape)
            return target_mode(target_h, k + 1, m.vehicle, make_propulsion(m), M)[0]

        args = (design, models, target_h)

        def timed(fn, budget_s):
            compiled, compile_s = _aot(fn, *args)
            timing, value = _time(compiled, *args, repeats=p["repeats"], budget_s=budget_s)
            return dict(compile_s=compile_s, **timing), value

        def leaves(tree):
            return [float(x) for x in jax.tree_util.tree_leaves(tree)]

        ofwd_t, ofwd_val = timed(objective, 5.0)
        ograd_t, og = timed(jax.grad(objective), 10.0)
        og_leaves = leaves(og)
        # forward mode: 4 design variables -> one jvp with 4 tangents (no stored scan residuals)
        fgrad_t, fg = timed(jax.jacfwd(objective), 10.0)
        fg_leaves = leaves(fg)

        # the same value with a scan of exactly I stages (no masked padding): what a caller who
        # wants one stage count's gradient writes (max_stages = I)
        def objective_exact(design, models, target_h):
            m = with_design(models, design, shape)
            return target_mode(target_h, k + 1, m.vehicle, make_propulsion(m), k + 1)[0]

        efwd_t, efwd_val = timed(objective_exact, 5.0)
        egrad_t, eg = timed(jax.grad(objective_exact), 10.0)
        eg_leaves = leaves(eg)
        out["grad"]["objective"] = dict(
            forward=ofwd_t,
            gradient=ograd_t,
            value_kg=float(ofwd_val),
            gradient_values=og_leaves,
            max_rel_diff_vs_sweep_entry_gradient=max(
                abs(a / b - 1.0)
                for a, b in zip(og_leaves, out["grad"]["gradient_values"], strict=True)
            ),
            ratio=ograd_t["run_median_s"] / ofwd_t["run_median_s"],
            forward_mode=fgrad_t,
            forward_mode_ratio=fgrad_t["run_median_s"] / ofwd_t["run_median_s"],
            forward_mode_max_rel_diff_vs_reverse=max(
                abs(a / b - 1.0) for a, b in zip(fg_leaves, og_leaves, strict=True)
            ),
            exact=dict(
                forward=efwd_t,
                gradient=egrad_t,
                value_rel_diff_vs_masked=abs(float(efwd_val) / float(ofwd_val) - 1.0),
                gradient_max_rel_diff_vs_masked=max(
                    abs(a / b - 1.0) for a, b in zip(eg_leaves, og_leaves, strict=True)
                ),
                ratio=egrad_t["run_median_s"] / efwd_t["run_median_s"],
            ),
        )
    if full_sweep:  # (--quick reuses its one-design point instead of compiling it again)
        full_c, full_compile = _aot(sweep, models, design, target_h)
        full_t, _ = _time(full_c, models, design, target_h, repeats=p["repeats"], budget_s=5.0)
        _set_full_sweep(out["grad"], dict(compile_s=full_compile, **full_t))
    return out


def _set_full_sweep(grad: dict, timing: dict):
    grad["forward_full_sweep"] = timing
    grad["ratio_vs_full_sweep"] = grad["gradient"]["run_median_s"] / timing["run_median_s"]


def worker_imax(p):
    """Time of one design's sweep vs the largest stage count I_max."""
    models, design, shape, target_h = _setup()
    rows = []
    for M in p["imax"]:
        compiled, compile_s = _aot(_sweep_fn(shape, M), models, design, target_h)
        timing, _ = _time(
            compiled, models, design, target_h, repeats=p["repeats"], budget_s=p["time_budget_s"]
        )
        rows.append(dict(max_stages=M, compile_s=compile_s, memory=_memory(compiled), **timing))
    return rows


def _variant_sweep_target(endurance_h, vehicle, prop, max_stages, *, carry, fast_motor, paired):
    """The staging sweep with the optimisations of NOTES.md (losses off only).

    carry: running total/status in the scan carry instead of stacking every stage's output (A,
    applied to the engine; ``carry=False`` reproduces the engine before it);
    fast_motor: a constant-efficiency motor table evaluated by linear interpolation (identical for
    two equal knots) instead of interpax's monotone cubic; paired: stage counts I and I_max - I
    share one scan of length I_max (no masked, inactive stages: half the steps). B and C are in
    the engine since session 3; these re-implementations are the record and the control."""
    import jax
    import jax.numpy as jnp

    from stagedrone_jax.motor import EfficiencyTable, electrical_power_W, limits_exceeded
    from stagedrone_jax.staging import G0, StageStatus, SweepResult

    n_rot = vehicle.n_rotors
    volts = prop.pack.nominal_voltage_V
    dry = vehicle.dry_mass_kg
    w0 = jnp.asarray(vehicle.takeoff_mass_kg)

    def stage(weight, t_h, on):
        thrust = weight * G0 / n_rot
        shaft, rpm, in_range = prop.curve(thrust)
        if fast_motor and isinstance(prop.motor, EfficiencyTable):
            p_elec = shaft / jnp.interp(thrust, prop.motor.thrust_N, prop.motor.efficiency)
            limit = limits_exceeded(prop.motor, p_elec, thrust, volts)
        else:
            p_elec, limit = electrical_power_W(prop.motor, shaft, thrust, rpm, volts)
        capacity = jnp.where(on, 1000.0 * p_elec * t_h * n_rot / volts, 0.0)
        pack = jnp.where(on, prop.pack.mass_kg(capacity), 0.0)
        stall = prop.curve.ct_over_sigma(thrust, rpm) > vehicle.stall_ct_over_sigma
        status = (
            jnp.where(limit, int(StageStatus.MOTOR_LIMIT), 0)
            | jnp.where(stall, int(StageStatus.STALL), 0)
            | jnp.where(in_range, 0, int(StageStatus.THRUST_OUT_OF_RANGE))
            | jnp.where(weight < dry - 1e-9, int(StageStatus.BELOW_DRY_MASS), 0)
        )
        return pack, jnp.where(on, status, 0).astype(jnp.int32)

    def finish(total, status):
        status = status | jnp.where(
            total > vehicle.battery_budget_kg * (1.0 + 1e-9), int(StageStatus.BUDGET_EXCEEDED), 0
        )
        return status | (prop.curve.status != 0) * int(StageStatus.THRUST_OUT_OF_RANGE)

    counts = jnp.arange(1, max_stages + 1)
    zero = jnp.zeros_like(w0 * endurance_h)
    if not paired:

        def one(n):
            idx = jnp.arange(max_stages)
            on = idx < n
            dur = jnp.where(on, endurance_h / n, 0.0)
            if carry:

                def step(c, xs):
                    w, tot, st = c
                    pack, s = stage(w, *xs)
                    return (w - pack, tot + pack, st | s), None

                (_, tot, st), _ = jax.lax.scan(step, (w0, zero, jnp.int32(0)), (dur, on))
            else:

                def step(w, xs):
                    pack, s = stage(w, *xs)
                    return w - pack, (pack, s)

                _, (packs, ss) = jax.lax.scan(step, w0, (dur, on))
                tot, st = jnp.sum(packs), jnp.bitwise_or.reduce(ss)
            return tot, finish(tot, st)

        total, status = jax.vmap(one)(counts)
    else:
        M = max_stages
        a = jnp.arange(0, M // 2 + 1)  # lane A: a stages (a = 0 is empty), lane B: M - a
        b = M - a

        def pair(na, nb):
            ta = endurance_h / jnp.maximum(na, 1)
            tb = endurance_h / nb

            def step(c, k):
                w, tot_a, st_a, tot_b, st_b = c
                in_a = k < na
                w = jnp.where(k == na, w0, w)  # lane B starts from take-off mass
                pack, s = stage(w, jnp.where(in_a, ta, tb), True)
                c = (
                    w - pack,
                    tot_a + jnp.where(in_a, pack, 0.0),
                    st_a | jnp.where(in_a, s, 0),
                    tot_b + jnp.where(in_a, 0.0, pack),
                    st_b | jnp.where(in_a, 0, s),
                )
                return c, None

            init = (w0, zero, jnp.int32(0), zero, jnp.int32(0))
            (_, tot_a, st_a, tot_b, st_b), _ = jax.lax.scan(step, init, jnp.arange(M))
            return tot_a, finish(tot_a, st_a), tot_b, finish(tot_b, st_b)

        tot_a, st_a, tot_b, st_b = jax.vmap(pair)(a, b)
        total = jnp.zeros(M, tot_b.dtype).at[b - 1].set(tot_b).at[a[1:] - 1].set(tot_a[1:])
        status = jnp.zeros(M, jnp.int32).at[b - 1].set(st_b).at[a[1:] - 1].set(st_a[1:])
    return SweepResult(counts, total, jnp.full(total.shape, endurance_h), status)


def worker_sharded(p, n_designs: int):
    """``n_designs`` x I = 1..max over every local CPU device (``sharding.sharded_sweep``; the
    orchestrator starts this worker with one forced host device per core)."""
    import jax
    import numpy as np

    from stagedrone_jax.sharding import _compiled, design_mesh, pad_designs, sharded_sweep

    models, base, shape, target_h = _setup()
    designs = _design_batch(base, n_designs)
    mesh = design_mesh()
    M = p["max_stages"]
    padded, _ = pad_designs(designs, mesh.devices.size)
    t0 = time.perf_counter()
    _compiled(mesh, "target", M).lower(models, padded, shape, target_h).compile()
    compile_s = time.perf_counter() - t0

    def run():
        out = sharded_sweep(models, designs, shape, target_h, max_stages=M, gather=False)
        jax.block_until_ready(out)
        return out

    out = run()  # warm-up (and jit cache fill)
    times = []
    t_end = time.perf_counter() + p["time_budget_s"]
    for _ in range(p["repeats"]):
        t0 = time.perf_counter()
        out = run()
        times.append(time.perf_counter() - t0)
        if time.perf_counter() > t_end:
            break
    return dict(
        designs=n_designs,
        devices=int(mesh.devices.size),
        dtype=str(np.dtype(jax.numpy.result_type(float))),
        compile_s=compile_s,
        run_median_s=statistics.median(times),
        repeats=len(times),
        per_design_ms=1e3 * statistics.median(times) / n_designs,
        feasible_entries=int(np.sum(np.asarray(out.status)[:n_designs] == 0)),
    )


def worker_profile(p):
    """Where one design's time goes, an operation count, and the proposed optimisations."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from stagedrone_jax.api import make_propulsion
    from stagedrone_jax.motor import electrical_power_W
    from stagedrone_jax.staging import sweep_target

    models, design, shape, target_h = _setup()
    M = p["max_stages"]
    reps = dict(repeats=p["repeats"], budget_s=p["time_budget_s"])
    prop = jax.jit(make_propulsion)(models)
    out = {"max_stages": M}
    pieces = [
        ("full sweep_design", _sweep_fn(shape, M), (models, design, target_h)),
        ("power curve (BEMT samples + fit)", make_propulsion, (models,)),
        (
            "staging sweep (given the curve)",
            lambda e, v, pr: sweep_target(e, v, pr, M),
            (target_h, models.vehicle, prop),
        ),
    ]
    thrust = jnp.linspace(5.0, 18.0, M * M)  # one evaluation per scan step of the sweep
    volts = prop.pack.nominal_voltage_V
    pieces += [
        (f"  curve P(T), rpm(T) x {M * M}", lambda t, pr: pr.curve(t), (thrust, prop)),
        (
            f"  motor electrical_power_W x {M * M}",
            lambda t, pr: electrical_power_W(pr.motor, t, t, t, volts),
            (thrust, prop),
        ),
        (f"  pack mass_kg x {M * M}", lambda t, pr: pr.pack.mass_kg(1e3 * t), (thrust, prop)),
    ]
    rows = []
    for name, fn, args in pieces:
        compiled, compile_s = _aot(fn, *args)
        timing, _ = _time(compiled, *args, **reps)
        rows.append(
            dict(
                piece=name,
                compile_s=compile_s,
                xla_flops=_flops(compiled),
                memory=_memory(compiled),
                **timing,
            )
        )
    out["pieces"] = rows
    # proposed optimisations of the staging sweep (NOTES.md), checked against the engine
    ref = jax.jit(lambda e, v, pr: sweep_target(e, v, pr, M))(target_h, models.vehicle, prop)
    ref_total = np.asarray(ref.total_battery_mass_kg)
    variants = [
        ("engine sweep_target (A, B, C applied)", None),
        ("engine, masked form: sweep_target(..., paired=False) (A, B)", "masked"),
        (
            "before A: stacked scan outputs (the engine until 2026-12-14)",
            dict(carry=False, fast_motor=False, paired=False),
        ),
        (
            "A, re-implemented here (control: must equal the engine)",
            dict(carry=True, fast_motor=False, paired=False),
        ),
        ("B: A + constant motor by linear interp", dict(carry=True, fast_motor=True, paired=False)),
        (
            "C: B + paired stage counts (no masked stages)",
            dict(carry=True, fast_motor=True, paired=True),
        ),
    ]
    vrows = []
    for name, kw in variants:
        if kw is None:
            fn = lambda e, v, pr: sweep_target(e, v, pr, M)  # noqa: E731
        elif kw == "masked":
            fn = lambda e, v, pr: sweep_target(e, v, pr, M, paired=False)  # noqa: E731
        else:
            fn = lambda e, v, pr, kw=kw: _variant_sweep_target(e, v, pr, M, **kw)  # noqa: E731
        compiled, compile_s = _aot(fn, target_h, models.vehicle, prop)
        timing, res = _time(compiled, target_h, models.vehicle, prop, **reps)
        tot = np.asarray(res.total_battery_mass_kg)
        row = dict(variant=name, compile_s=compile_s, memory=_memory(compiled), **timing)
        row["max_rel_diff_vs_engine"] = float(np.max(np.abs(tot / ref_total - 1.0)))
        row["status_equal"] = bool(np.array_equal(np.asarray(res.status), np.asarray(ref.status)))
        # the same variant vmapped over designs: memory at 256 (compile only), time at 64
        batched = jax.vmap(fn, (None, None, 0))
        for nb in (256, 64):
            props = jax.tree_util.tree_map(
                lambda x, nb=nb: jnp.broadcast_to(x, (nb,) + jnp.shape(x)), prop
            )
            bc, _ = _aot(batched, target_h, models.vehicle, props)
            if nb == 256:
                row["memory_256_designs"] = _memory(bc)
            else:
                t64, _ = _time(bc, target_h, models.vehicle, props, **reps)
                row["run_64_designs_s"] = t64["run_median_s"]
        vrows.append(row)
    out["variants"] = vrows
    return out


# Floating-point work per design, counted by hand from the code (NOTES.md has the breakdown).
# A transcendental (exp, log, sin, cos, acos, log10) is counted as 20 flops (the cost of a
# vectorised polynomial approximation).
FLOPS_PER_STAGE_STEP = 240  # staging scan step: thrust, Chebyshev P/rpm, motor, pack, status
FLOPS_PER_RESIDUAL = 300  # BEMT element residual: Prandtl F, bicubic polar lookup, Illinois step
PEAK_GFLOPS_PER_CORE = 2.6 * 32  # 2.6 GHz x AVX-512 (2 FMA units x 8 doubles x 2)


def op_count(max_stages: int, n_stations: int = 24, n_samples: int = 24, n_iter: int = 24):
    """Hand count of the floating-point work of one design's sweep (flops)."""
    bemt = (n_samples + 1) * n_stations * (n_iter + 4) * FLOPS_PER_RESIDUAL
    staging = max_stages**2 * FLOPS_PER_STAGE_STEP
    useful = max_stages * (max_stages + 1) // 2 * FLOPS_PER_STAGE_STEP
    return dict(
        bemt_power_curve=bemt,
        staging_scan=staging,
        staging_active_stages_only=useful,
        total=bemt + staging,
    )


def worker_quick(p, tmp: str):
    """--quick: everything of one precision in one process (design-count points included)."""
    import jax

    dt = "float64" if jax.config.jax_enable_x64 else "float32"
    res = worker_main(p, full_sweep=False) if dt == "float64" else {}
    save = {p["batch"]: f"{tmp}/batch_{dt}.npz"}
    res["points"] = [worker_point(p, n, p["max_stages"], save.get(n)) for n in p["designs"]]
    if "grad" in res:
        one = next(r for r in res["points"] if r["designs"] == 1)
        _set_full_sweep(
            res["grad"], dict(compile_s=one["compile_s"], run_median_s=one["run_median_s"])
        )
    return res


WORKERS = {
    "point": worker_point,
    "main": worker_main,
    "imax": worker_imax,
    "profile": worker_profile,
    "quick": worker_quick,
    "sharded": worker_sharded,
}


# ---------------------------------------------------------------------------------------------
# orchestration (no JAX computation in this process)
# ---------------------------------------------------------------------------------------------


def _run_worker(name, quick, x64, *extra, timeout=900, devices=None):
    env = dict(os.environ, JAX_ENABLE_X64="1" if x64 else "0", JAX_PLATFORMS="cpu")
    if devices:
        flags = env.get("XLA_FLAGS", "")
        env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, __file__, "--worker", name, *map(str, extra)]
    if quick:
        cmd.append("--quick")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, cwd=REPO)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr[-4000:])
        raise RuntimeError(f"worker {name} {extra} failed (exit {proc.returncode})")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    print(
        f"  worker {name} {' '.join(map(str, extra))} x64={x64}: {time.perf_counter() - t0:.1f} s",
        flush=True,
    )
    return res


def _plain(p, out: dict):
    import plain_numpy as pn

    case, target_h = pn.case_from_config(CONFIG)
    res = {}
    for label, hover, n_max in (
        ("vector", pn.hover_vector, p["cmp_stages"]),
        ("scalar", pn.hover_scalar, p["scalar_stages"]),
    ):
        t0 = time.perf_counter()
        totals, _ = pn.sweep_target(case, target_h, range(1, n_max + 1), hover=hover)
        dt = time.perf_counter() - t0
        stages = n_max * (n_max + 1) // 2
        res[label] = dict(
            measured_stage_counts=n_max,
            measured_s=dt,
            per_stage_s=dt / stages,
            totals=totals.tolist(),
        )
        print(f"  plain {label}: I = 1..{n_max} in {dt:.1f} s", flush=True)
    for r in res.values():
        n = p["cmp_stages"]
        r["cmp_s"] = r["per_stage_s"] * n * (n + 1) / 2
        r["cmp_extrapolated"] = r["measured_stage_counts"] < n
        r["i500_s_extrapolated"] = r["per_stage_s"] * 500 * 501 / 2
    out["plain"] = res


def _machine(quick: bool) -> dict:
    import jax
    import jaxlib

    cpu = platform.processor() or "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return dict(
        date_utc=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        mode="quick" if quick else "full",
        cpu_model=cpu,
        cpu_count=os.cpu_count(),
        sched_affinity=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        jax=jax.__version__,
        jaxlib=jaxlib.__version__,
        python=platform.python_version(),
        platform=platform.platform(),
        backend="cpu",
        loadavg_start=list(os.getloadavg()),
        case=str(CONFIG.relative_to(REPO)),
    )


def _f32_vs_f64(d64: str, d32: str) -> dict:
    import numpy as np

    a, b = np.load(d64), np.load(d32)
    t64, t32 = a["total"], b["total"]
    same = a["status"] == b["status"]
    both = same & np.isfinite(t64) & np.isfinite(t32) & (np.abs(t64) > 0)
    rel = np.abs(t32[both] / t64[both] - 1.0)
    feas = both & (a["status"] == 0)
    rel_f = np.abs(t32[feas] / t64[feas] - 1.0)
    return dict(
        entries=int(t64.size),
        status_mismatch_fraction=float(1.0 - same.mean()),
        max_rel_all=float(rel.max()) if rel.size else None,
        median_rel_all=float(np.median(rel)) if rel.size else None,
        max_rel_feasible=float(rel_f.max()) if rel_f.size else None,
        feasible_entries=int(feas.sum()),
    )


def _plot(out: dict, path: pathlib.Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    rows = out["imax"]["float64"]
    ax1.loglog(
        [r["max_stages"] for r in rows],
        [1e3 * r["run_median_s"] for r in rows],
        "o-",
        label="float64",
    )
    if out["imax"].get("float32"):
        rows = out["imax"]["float32"]
        ax1.loglog(
            [r["max_stages"] for r in rows],
            [1e3 * r["run_median_s"] for r in rows],
            "s--",
            label="float32",
        )
    ax1.set_xlabel("I_max (stage counts 1..I_max)")
    ax1.set_ylabel("run time, one design [ms]")
    ax1.set_title("time vs I_max (cost ~ I_max^2 scan steps)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend()
    for key, mk in (("float64", "o-"), ("float32", "s--")):
        rows = [r for r in out["designs"].get(key, []) if "run_median_s" in r]
        if rows:
            ax2.loglog(
                [r["designs"] for r in rows], [r["run_median_s"] for r in rows], mk, label=key
            )
    ax2.axhline(GOALS["batch_run_s"], color="r", lw=0.8, label="goal: 1024 designs in 2 s")
    ax2.set_xlabel(f"designs (vmap), I = 1..{out['params']['max_stages']}")
    ax2.set_ylabel("run time [s]")
    ax2.set_title("time vs design count")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend()
    fig.suptitle(
        f"{out['machine']['cpu_model']}, {out['machine']['cpu_count']} cores, "
        f"JAX {out['machine']['jax']} ({out['machine']['date_utc'][:10]})",
        fontsize=9,
    )
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def _clean(x):
    """JSON-safe copy: non-finite floats -> None (standard JSON has no NaN/Infinity)."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _fmt_s(s):
    if s is None or (isinstance(s, float) and not math.isfinite(s)):
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.0f} us"
    if s < 1.0:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def _goal(ok) -> str:
    return "n/a" if ok is None else ("met" if ok else "**missed**")


def _evaluate_goals(out: dict) -> list[tuple]:
    p = out["params"]
    full = p["max_stages"] == 500
    s64 = out["single"]["float64"]
    b64 = out["batch"]["float64"]
    g = out["grad"]["float64"]
    cmp = out["comparison"]
    M, B = p["max_stages"], p["batch"]
    rows = [
        (
            f"one design I=1..{M}: run",
            "<= 10 ms",
            _fmt_s(s64.get("run_median_s")),
            s64.get("run_median_s", math.inf) <= GOALS["single_run_s"] if full else None,
        ),
        (
            f"one design I=1..{M}: compile",
            "<= 5 s",
            _fmt_s(s64.get("compile_s")),
            s64.get("compile_s", math.inf) <= GOALS["single_compile_s"] if full else None,
        ),
    ]
    if "run_median_s" in b64:
        # every configuration measured on this machine: {1 device, all cores} x {f64, f32}
        configs = [(f"{dt}, 1 device", out["batch"].get(dt, {})) for dt in ("float64", "float32")]
        configs += [
            (f"{dt}, {r['devices']} CPU devices (sharded)", r)
            for dt, r in out.get("sharded", {}).items()
        ]
        configs = [(label, r["run_median_s"]) for label, r in configs if "run_median_s" in r]
        best_label, run_b = min(configs, key=lambda c: c[1])
        mem_b = (
            max(
                b64["memory"].get("total_MB", 0.0),
                b64.get("rss_peak_MB", 0.0) - b64.get("rss_before_MB", 0.0),
            )
            / 1e3
        )
        rows.append(
            (
                f"{B} designs x I=1..{M}: run",
                "<= 2 s",
                "; ".join(f"{_fmt_s(t)} ({label})" for label, t in configs)
                + f" - judged on the best: {best_label}",
                run_b <= GOALS["batch_run_s"] if full else None,
            )
        )
    else:
        mem_b = b64["memory"].get("total_MB", 0.0) / 1e3
        rows.append(
            (
                f"{B} designs x I=1..{M}: run",
                "<= 2 s",
                "not run: " + b64.get("skipped", "?"),
                False if full else None,
            )
        )
    rows.append(
        (
            f"{B} designs x I=1..{M}: memory peak",
            "<= 2 GB",
            f"{mem_b:.2f} GB",
            mem_b <= GOALS["batch_memory_GB"] if full else None,
        )
    )
    obj = g.get("objective")
    if obj:
        fwd_mode = obj.get("forward_mode_ratio", math.inf)
        exact = obj.get("exact", {}).get("ratio", math.inf)
        measured = (
            f"one stage count's objective: {exact:.1f}x reverse mode with a scan of exactly I "
            f"stages; with the I_max-long masked scan of the co-design: {obj['ratio']:.1f}x "
            f"reverse, {fwd_mode:.1f}x forward mode (jacfwd, 4 design variables); "
            f"{g['ratio_vs_scalar_forward']:.1f}x for one entry picked out of the whole sweep "
            f"(reverse mode replays every lane), {g['ratio_vs_full_sweep']:.1f}x of the full sweep"
        )
        ok = min(obj["ratio"], fwd_mode, exact) <= GOALS["grad_over_forward"]
    else:  # results.json from before the objective measurement
        measured = (
            f"{g['ratio_vs_scalar_forward']:.1f}x (vs the full sweep: "
            f"{g['ratio_vs_full_sweep']:.1f}x)"
        )
        ok = g["ratio_vs_scalar_forward"] <= GOALS["grad_over_forward"]
    rows.append(("one gradient / one forward", "<= 3x", measured, ok if full else None))
    rows.append(
        (
            f"speed-up vs plain, I=1..{p['cmp_stages']}",
            ">= 10,000x",
            f"{cmp['speedup_vs_scalar']:,.0f}x scalar"
            f"{' (extrapolated plain time)' if cmp['scalar_extrapolated'] else ''}; "
            f"{cmp['speedup_vs_vector']:,.0f}x vectorised",
            (cmp["speedup_vs_scalar"] >= GOALS["speedup"]) if full else None,
        )
    )
    f = out["f32_vs_f64"]
    worst = f.get("max_rel_feasible")
    rows.append(
        (
            "float32 vs float64, total pack mass",
            "<= 1e-4 rel",
            "-"
            if worst is None
            else f"{worst:.1e} max over feasible entries (goal judged here); "
            f"{f['max_rel_all']:.1e} over all entries incl. infeasible; "
            f"{f['status_mismatch_fraction']:.1%} of statuses differ",
            None if worst is None else worst <= GOALS["f32_rel"],
        )
    )
    return rows


def _markdown(out: dict) -> str:
    m, p = out["machine"], out["params"]
    L = [
        "# Benchmarks (issue 5): batched engine vs the plain NumPy way",
        "",
        f"Generated by `python benchmarks/run.py{' --quick' if m['mode'] == 'quick' else ''}` "
        f"on {m['date_utc']} ({m['mode']} mode). Case `{m['case']}` (target mode, 24 stations, "
        "NeuralFoil NACA 0012 table).",
        "",
        f"Machine: {m['cpu_model']}, {m['cpu_count']} cores (affinity {m['sched_affinity']}), "
        f"Python {m['python']}, JAX {m['jax']} / jaxlib {m['jaxlib']}, CPU backend. "
        f"Load average at start {m['loadavg_start'][0]:.2f}, at end {m['loadavg_end'][0]:.2f}"
        " (1 min; the end figure includes this benchmark's own worker processes, which use up to"
        " every core)"
        + (
            " - **the machine was busy when this run started; timings are noisy and pessimistic**."
            if m["loadavg_start"][0] > 1.0
            else "."
        ),
        "",
        "Timings: ahead-of-time compile (`jax.jit(f).lower(...).compile()`) reported separately;"
        " run time = median of repeated calls after a warm-up call (a single call, no warm-up, when"
        " one call takes longer than the per-point budget). Float64 unless stated.",
        "",
        "## Goals",
        "",
        "| goal | target | measured | |",
        "|---|---|---|---|",
    ]
    for name, target, measured, ok in _evaluate_goals(out):
        L.append(f"| {name} | {target} | {measured} | {_goal(ok)} |")
    c = out["comparison"]
    pl = out["plain"]
    n = p["cmp_stages"]
    L += [
        "",
        f"## Plain vs ours, same work: I = 1..{n} ({n * (n + 1) // 2} stages), one design",
        "",
        "| implementation | time | per stage | notes |",
        "|---|---|---|---|",
        f"| plain NumPy, scalar station loop | {_fmt_s(pl['scalar']['cmp_s'])} | "
        f"{_fmt_s(pl['scalar']['per_stage_s'])} | "
        + (
            f"**extrapolated** from I = 1..{pl['scalar']['measured_stage_counts']} "
            f"({_fmt_s(pl['scalar']['measured_s'])} measured) by per-stage cost"
            if pl["scalar"]["cmp_extrapolated"]
            else "measured"
        )
        + " |",
        f"| plain NumPy, stations vectorised | {_fmt_s(pl['vector']['cmp_s'])} | "
        f"{_fmt_s(pl['vector']['per_stage_s'])} | measured |",
        f"| ours, `sweep_design` (power curve + all I), run | {_fmt_s(c['ours_run_s'])} | "
        f"{_fmt_s(c['ours_run_s'] / (n * (n + 1) / 2))} | compile {_fmt_s(c['ours_compile_s'])}"
        " once |",
        "",
        f"Speed-up (run): **{c['speedup_vs_scalar']:,.0f}x** vs the scalar plain loop, "
        f"**{c['speedup_vs_vector']:,.0f}x** vs the vectorised one; including our compile "
        f"time: {c['speedup_incl_compile_vs_scalar']:,.3g}x / "
        f"{c['speedup_incl_compile_vs_vector']:,.3g}x.",
        "",
        f"I = 1..500 (**extrapolated** plain: per-stage cost x 125,250 stages): plain scalar "
        f"{pl['scalar']['i500_s_extrapolated'] / 3600:.1f} h, vectorised "
        f"{pl['vector']['i500_s_extrapolated'] / 3600:.1f} h; ours (measured) "
        f"{_fmt_s(out['single']['float64'].get('run_median_s'))}"
        + (f" -> {c['speedup_i500_vs_scalar']:,.0f}x." if c.get("speedup_i500_vs_scalar") else "."),
        "",
        "Same numbers? The plain BEMT equals ours to rounding (tests/test_benchmark_baseline.py:"
        " 1e-12 at fixed RPM, 1e-10 for the RPM solve; the plain recursion fed our power curve "
        "equals `sweep_target` to 1e-11). The plain *direct* sweep differs from the engine by "
        "the power-curve fit's smoothing error (the fit replaces the per-stage RPM solve):",
        "",
        "| I | plain direct [kg] | ours [kg] | rel. diff |",
        "|---|---|---|---|",
    ]
    for i, (a, b) in enumerate(zip(pl["vector"]["totals"], c["ours_totals"], strict=False)):
        if i < 5 or i == n - 1 or (i + 1) % 10 == 0:
            L.append(f"| {i + 1} | {a:.4f} | {b:.4f} | {a / b - 1:+.2e} |")
    L += [
        f"\nmax |rel. diff| over I = 1..{n}: {c['max_rel_diff_direct_vs_ours']:.2e}.",
        "",
        "## Ours",
        "",
        "| what | dtype | compile | run (median) | memory (XLA temp+args+out) | RSS peak |",
        "|---|---|---|---|---|---|",
    ]
    for key, label in (
        ("single", f"one design, I = 1..{p['max_stages']}"),
        ("batch", f"{p['batch']} designs x I = 1..{p['max_stages']}"),
    ):
        for dt in ("float64", "float32"):
            r = out[key].get(dt)
            if not r:
                continue
            run = _fmt_s(r.get("run_median_s")) if "run_median_s" in r else r.get("skipped")
            rss = f"{r['rss_peak_MB']:.0f} MB" if "rss_peak_MB" in r else "-"
            L.append(
                f"| {label} | {dt} | {_fmt_s(r['compile_s'])} | {run} | "
                f"{r['memory'].get('total_MB', float('nan')):.1f} MB | {rss} |"
            )
    g = out["grad"]
    L += [
        "",
        "### One gradient vs one forward",
        "",
        f"d(total pack mass at I = {g['float64']['stage_count']}) / d(radius, solidity, twist,"
        f" pitch), I_max = {g['float64']['max_stages']}, reverse mode "
        "(implicit differentiation through every root solve).",
        "",
        "| dtype | forward (that one value) | gradient | ratio | forward (full sweep) | "
        "ratio | grad compile |",
        "|---|---|---|---|---|---|---|",
    ]
    for dt, r in g.items():
        L.append(
            f"| {dt} | {_fmt_s(r['forward_scalar']['run_median_s'])} | "
            f"{_fmt_s(r['gradient']['run_median_s'])} | "
            f"{r['ratio_vs_scalar_forward']:.1f}x | "
            f"{_fmt_s(r['forward_full_sweep']['run_median_s'])} | "
            f"{r['ratio_vs_full_sweep']:.1f}x | {_fmt_s(r['gradient']['compile_s'])} |"
        )
    if any("objective" in r for r in g.values()):
        L += [
            "",
            "The co-design form (`codesign.py`): the same value computed on its own, "
            f"`target_mode` at I = {g['float64']['stage_count']} (an I_max-long masked scan),"
            " so the reverse pass replays one lane instead of the whole sweep:",
            "",
            "| dtype | forward | gradient (reverse) | ratio | grad compile | gradient vs "
            "sweep-entry gradient | jacfwd (4 variables) | ratio | jacfwd vs reverse |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for dt, r in g.items():
            o = r.get("objective")
            if o:
                L.append(
                    f"| {dt} | {_fmt_s(o['forward']['run_median_s'])} | "
                    f"{_fmt_s(o['gradient']['run_median_s'])} | {o['ratio']:.1f}x | "
                    f"{_fmt_s(o['gradient']['compile_s'])} | "
                    f"{o['max_rel_diff_vs_sweep_entry_gradient']:.1e} | "
                    + (
                        f"{_fmt_s(o['forward_mode']['run_median_s'])} | "
                        f"{o['forward_mode_ratio']:.1f}x | "
                        f"{o['forward_mode_max_rel_diff_vs_reverse']:.1e} |"
                        if "forward_mode" in o
                        else "- | - | - |"
                    )
                )
    ex = [(dt, r["objective"]["exact"]) for dt, r in g.items() if "exact" in r.get("objective", {})]
    if ex:
        L += [
            "",
            "The same value with a scan of exactly I stages (`target_mode(..., max_stages=I)`, no "
            "masked padding to replay):",
            "",
            "| dtype | forward | gradient (reverse) | ratio | value vs masked | "
            "gradient vs masked |",
            "|---|---|---|---|---|---|",
        ]
        for dt, e in ex:
            L.append(
                f"| {dt} | {_fmt_s(e['forward']['run_median_s'])} | "
                f"{_fmt_s(e['gradient']['run_median_s'])} | {e['ratio']:.1f}x | "
                f"{e['value_rel_diff_vs_masked']:.1e} | "
                f"{e['gradient_max_rel_diff_vs_masked']:.1e} |"
            )
    if (HERE / "grad_cost.py").exists():
        L.append("\nA finer study of the gradient cost is in benchmarks/grad_cost.py (issue 4).")
    L += [
        "",
        "### Time vs I_max (one design)",
        "",
        "| I_max | dtype | compile | run | XLA memory |",
        "|---|---|---|---|---|",
    ]
    for dt, rows in out["imax"].items():
        for r in rows:
            L.append(
                f"| {r['max_stages']} | {dt} | {_fmt_s(r['compile_s'])} | "
                f"{_fmt_s(r['run_median_s'])} | {r['memory'].get('total_MB', 0):.1f} MB |"
            )
    fresh = "one fresh process per row" if m["mode"] == "full" else "one process (quick)"
    L += [
        "",
        f"### Time vs design count (I = 1..{p['max_stages']}; {fresh})",
        "",
        "| designs | dtype | compile | run | per design | XLA memory | RSS peak |",
        "|---|---|---|---|---|---|---|",
    ]
    for dt, rows in out["designs"].items():
        for r in rows:
            if "run_median_s" in r:
                L.append(
                    f"| {r['designs']} | {dt} | {_fmt_s(r['compile_s'])} | "
                    f"{_fmt_s(r['run_median_s'])} | {r['per_design_ms']:.2f} ms | "
                    f"{r['memory'].get('total_MB', 0):.0f} MB | {r['rss_peak_MB']:.0f} MB |"
                )
            else:
                L.append(
                    f"| {r['designs']} | {dt} | {_fmt_s(r['compile_s'])} | not run: "
                    f"{r['skipped']} | - | {r['memory'].get('total_MB', 0):.0f} MB | - |"
                )
    if out.get("sharded"):
        L += [
            "",
            f"Sharded over one forced CPU device per core (`sharding.sharded_sweep`, "
            f"`XLA_FLAGS=--xla_force_host_platform_device_count=N`), {p['batch']} designs:",
            "",
            "| dtype | devices | compile | run | per design |",
            "|---|---|---|---|---|",
        ]
        for dt, r in out["sharded"].items():
            L.append(
                f"| {dt} | {r['devices']} | {_fmt_s(r['compile_s'])} | "
                f"{_fmt_s(r['run_median_s'])} | {r['per_design_ms']:.2f} ms |"
            )
    if out.get("failed_points"):
        L += ["", "Failed points (recorded, not fatal):", ""]
        L += [f"- {f}" for f in out["failed_points"]]
    L += ["", "![scaling](scaling.png)", ""]
    f = out["f32_vs_f64"]
    L += [
        "### float32 vs float64",
        "",
        f"Same {p['batch']} designs x I = 1..{p['max_stages']} ({f['entries']} totals): "
        f"statuses differ for {f['status_mismatch_fraction']:.2%}; where both agree, max "
        f"relative difference of the total pack mass {f['max_rel_all']:.2e} (median "
        f"{f['median_rel_all']:.1e}); over the {f['feasible_entries']} feasible entries "
        f"{f['max_rel_feasible']:.2e}."
        if f.get("max_rel_all") is not None
        else "-",
        "",
    ]
    o = out["op_count"]
    peak = PEAK_GFLOPS_PER_CORE * (m["cpu_count"] or 1)
    L += [
        "## Floating-point work per design (hand count, see NOTES.md)",
        "",
        f"BEMT power curve {o['bemt_power_curve'] / 1e6:.1f} MFLOP + staging scan "
        f"{o['staging_scan'] / 1e6:.1f} MFLOP ({o['staging_active_stages_only'] / 1e6:.1f} MFLOP "
        f"in active stages; the rest is masked padding) = {o['total'] / 1e6:.1f} MFLOP for "
        f"I = 1..{p['max_stages']}. At the nominal peak of this CPU ({peak:.0f} GFLOP/s: "
        f"{m['cpu_count']} cores x 2.6 GHz x 32 double flops/cycle) that is "
        f"{_fmt_s(o['floor_one_design_at_peak_s'])} per design; achieved: "
        + ", ".join(
            f"{o[k]:.2f} GFLOP/s ({label})"
            for k, label in (
                ("single_achieved_GFLOPs", "one design"),
                ("batch_achieved_GFLOPs", f"{p['batch']} designs"),
            )
            if k in o
        )
        + ".",
        "",
    ]
    prof = out.get("profile")
    if prof:
        L += [
            "## Where the time goes (one design, float64)",
            "",
            "| piece | run | compile | XLA flops (loop bodies once) |",
            "|---|---|---|---|",
        ]
        for r in prof["pieces"]:
            L.append(
                f"| {r['piece']} | {_fmt_s(r['run_median_s'])} | {_fmt_s(r['compile_s'])} |"
                f" {r['xla_flops']:.3g} |"
            )
        L += [
            "",
            "Optimisations of the staging sweep (A, B and C are applied to the engine; the "
            "re-implementations here are the record of each step, all checked against the "
            "engine; see NOTES.md):",
            "",
            "| variant | run, 1 design | run, 64 designs | max rel. diff vs engine | "
            "status equal | XLA memory, 256 designs |",
            "|---|---|---|---|---|---|",
        ]
        for r in prof["variants"]:
            L.append(
                f"| {r['variant']} | {_fmt_s(r['run_median_s'])} | "
                f"{_fmt_s(r.get('run_64_designs_s'))} | "
                f"{r['max_rel_diff_vs_engine']:.1e} | {r['status_equal']} | "
                f"{r['memory_256_designs'].get('total_MB', 0):.0f} MB |"
            )
    L += ["", f"Benchmark wall time: {out['wall_s']:.0f} s.", ""]
    return "\n".join(L)


def _collect_points(out, dt, rows, B):
    out["designs"][dt] = rows
    out["single"][dt] = next(r for r in rows if r["designs"] == 1)
    out["batch"][dt] = next(r for r in rows if r["designs"] == B)


def _full(p, out, tmp):
    """Full mode: a fresh process per design count (clean ru_maxrss), profile included."""
    M, B = p["max_stages"], p["batch"]
    out["main"] = {"float64": _run_worker("main", False, True)}
    out["main"]["float32"] = _run_worker("main", False, False)
    out["single"], out["batch"], out["designs"], out["imax"] = {}, {}, {}, {}
    for x64, dt in ((True, "float64"), (False, "float32")):
        counts = p["designs"] if x64 else sorted({1, B})
        save = {B: f"{tmp}/batch_{dt}.npz"}
        rows = []
        for n in counts:
            try:
                rows.append(_run_worker("point", False, x64, n, M, save.get(n, ""), timeout=420))
            except (RuntimeError, subprocess.TimeoutExpired) as exc:
                # recorded, not fatal: one worker hung in a futex wait (no CPU) at 4096 designs
                # once on jax 0.10.2; the other points still make the report
                print(f"  point {n} designs {dt}: FAILED ({exc})", flush=True)
                out.setdefault("failed_points", []).append(
                    dict(designs=n, dtype=dt, error=str(exc)[:300])
                )
        _collect_points(out, dt, rows, B)
    out["imax"]["float64"] = _run_worker("imax", False, True)
    _sharded(p, out, quick=False)
    try:
        out["f32_vs_f64"] = _f32_vs_f64(f"{tmp}/batch_float64.npz", f"{tmp}/batch_float32.npz")
    except OSError:  # the batch point was skipped (memory limit)
        out["f32_vs_f64"] = {}
    out["profile"] = _run_worker("profile", False, True)


def _sharded(p, out, quick: bool):
    """The batch point again over one forced CPU device per core (both cores busy)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    out["sharded"] = {}
    if (cores or 1) < 2:
        return
    for x64, dt in ((True, "float64"), (False, "float32")):
        try:
            out["sharded"][dt] = _run_worker(
                "sharded", quick, x64, p["batch"], timeout=420, devices=cores
            )
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            print(f"  sharded {dt}: FAILED ({exc})", flush=True)
            out.setdefault("failed_points", []).append(
                dict(designs=p["batch"], dtype=dt, sharded=True, error=str(exc)[:300])
            )


def _quick(p, out, tmp):
    """--quick: one process per precision, no profile."""
    B = p["batch"]
    out["single"], out["batch"], out["designs"], out["imax"] = {}, {}, {}, {}
    r64 = _run_worker("quick", True, True, tmp)
    r32 = _run_worker("quick", True, False, tmp)
    out["main"] = {"float64": {k: v for k, v in r64.items() if k != "points"}}
    _collect_points(out, "float64", r64["points"], B)
    _collect_points(out, "float32", r32["points"], B)
    out["imax"]["float64"] = [
        dict(r, max_stages=r["max_stages"]) for r in r64["points"] if r["designs"] == 1
    ]
    out["f32_vs_f64"] = _f32_vs_f64(f"{tmp}/batch_float64.npz", f"{tmp}/batch_float32.npz")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (< 1 min)")
    ap.add_argument("--out", type=pathlib.Path, default=HERE, help="output folder")
    ap.add_argument("--worker", nargs="+", help=argparse.SUPPRESS)
    ap.add_argument(
        "--render", type=pathlib.Path, help="only re-write RESULTS.md from this results.json"
    )
    args = ap.parse_args()
    if args.render:
        from stagedrone_jax.results import atomic_write_text, dumps_json

        out = json.loads(args.render.read_text())
        out["goal_table"] = [
            dict(goal=g, target=t, measured=m, met=ok) for g, t, m, ok in _evaluate_goals(out)
        ]
        atomic_write_text(args.out / "results.json", dumps_json(_clean(out)))
        atomic_write_text(args.out / "RESULTS.md", _markdown(out))
        return
    p = QUICK if args.quick else FULL
    if args.worker:
        name, *rest = args.worker
        if name == "point":
            res = worker_point(p, int(rest[0]), int(rest[1]), rest[2] if len(rest) > 2 else None)
        elif name == "sharded":
            res = worker_sharded(p, int(rest[0]))
        elif name == "quick":
            res = worker_quick(p, rest[0])
        else:
            res = WORKERS[name](p)
        print(json.dumps(res))
        return
    from stagedrone_jax.results import atomic_write_text, dumps_json

    t_start = time.perf_counter()
    out = dict(machine=_machine(args.quick), params=dict(p), goals=GOALS)
    print(f"benchmark ({out['machine']['mode']}) on {out['machine']['cpu_model']}", flush=True)
    _plain(p, out)
    M = p["max_stages"]
    with tempfile.TemporaryDirectory() as tmp:
        if args.quick:
            _quick(p, out, tmp)
        else:
            _full(p, out, tmp)
    out["grad"] = {dt: r["grad"] for dt, r in out["main"].items()}
    cmp64 = out["main"]["float64"]["cmp"]
    ours = cmp64["run_median_s"]
    pl = out["plain"]
    totals_plain, totals_ours = pl["vector"]["totals"], cmp64["totals"]
    out["comparison"] = dict(
        ours_run_s=ours,
        ours_compile_s=cmp64["compile_s"],
        ours_totals=totals_ours,
        speedup_vs_scalar=pl["scalar"]["cmp_s"] / ours,
        speedup_vs_vector=pl["vector"]["cmp_s"] / ours,
        speedup_incl_compile_vs_scalar=pl["scalar"]["cmp_s"] / (ours + cmp64["compile_s"]),
        speedup_incl_compile_vs_vector=pl["vector"]["cmp_s"] / (ours + cmp64["compile_s"]),
        scalar_extrapolated=pl["scalar"]["cmp_extrapolated"],
        max_rel_diff_direct_vs_ours=max(
            abs(a / b - 1.0) for a, b in zip(totals_plain, totals_ours, strict=False)
        ),
    )
    s64 = out["single"]["float64"]
    if M == 500 and "run_median_s" in s64:
        out["comparison"]["speedup_i500_vs_scalar"] = (
            pl["scalar"]["i500_s_extrapolated"] / s64["run_median_s"]
        )
    ops = op_count(M)
    n_cores = out["machine"]["cpu_count"] or 1
    ops["floor_one_design_at_peak_s"] = ops["total"] / (PEAK_GFLOPS_PER_CORE * 1e9 * n_cores)
    for key in ("single", "batch"):
        r = out[key]["float64"]
        if "run_median_s" in r:
            ops[f"{key}_achieved_GFLOPs"] = r["designs"] * ops["total"] / r["run_median_s"] / 1e9
    out["op_count"] = ops
    out["machine"]["loadavg_end"] = list(os.getloadavg())
    out["wall_s"] = time.perf_counter() - t_start
    out["goal_table"] = [
        dict(goal=g, target=t, measured=m, met=ok) for g, t, m, ok in _evaluate_goals(out)
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    _plot(out, args.out / "scaling.png")
    atomic_write_text(args.out / "results.json", dumps_json(_clean(out)))
    atomic_write_text(args.out / "RESULTS.md", _markdown(out))
    print(f"wrote {args.out / 'RESULTS.md'}, results.json, scaling.png in {out['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
