"""The timed workers of benchmarks/run.py: each runs in its own process, calls the engine and
returns a JSON-able dict (the driver starts them as ``run.py --worker NAME ...``).

Every JAX number is an ahead-of-time ``jax.jit(f).lower(...).compile()`` timed on its own, then
the median of repeated calls after a warm-up call. Precision is per process (``JAX_ENABLE_X64``,
set by the driver), so JAX is imported inside the functions, never at module level.
"""

from __future__ import annotations

import resource
import statistics
import time

from params import CONFIG

# ---------------------------------------------------------------------------------------------
# the case and the measuring helpers
# ---------------------------------------------------------------------------------------------


def _setup():
    import jax.numpy as jnp

    from stagedrone_jax.io.builders import build_models, design_from_config
    from stagedrone_jax.io.config import load_config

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

    from stagedrone_jax.system.design import PropDesign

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


def _timed(p, fn, *args, budget_s: float):
    """(compile + run timings, value) of ``fn(*args)``."""
    compiled, compile_s = _aot(fn, *args)
    timing, value = _time(compiled, *args, repeats=p["repeats"], budget_s=budget_s)
    return dict(compile_s=compile_s, **timing), value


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


def _dtype() -> str:
    import jax
    import numpy as np

    return str(np.dtype(jax.numpy.result_type(float)))


def _leaves(tree) -> list[float]:
    import jax

    return [float(x) for x in jax.tree_util.tree_leaves(tree)]


def _max_rel(a, b) -> float:
    return max(abs(x / y - 1.0) for x, y in zip(a, b, strict=True))


def _sweep_fn(shape, max_stages):
    from stagedrone_jax.analyses.design_sweep import sweep_design

    def one(models, design, target_h):
        # checked at the edge, as the package's own pipelines run it (no run-time check)
        return sweep_design(models, design, shape, target_h, max_stages=max_stages, check=False)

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
        dtype=_dtype(),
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


def _objective_gradients(p, design, models, shape, target_h, k: int, sweep_grad: list[float]):
    """One stage count's objective computed on its own, the co-design form: ``target_mode`` at
    I = k + 1 with the I_max-long masked scan (reverse and forward mode), and with a scan of
    exactly I stages (what a caller who wants one stage count's gradient writes)."""
    import jax

    from stagedrone_jax.system.design import with_design
    from stagedrone_jax.system.models import make_propulsion
    from stagedrone_jax.system.staging import target_mode

    def objective(scan_len):
        def f(design, models, target_h):
            m = with_design(models, design, shape)
            return target_mode(
                target_h, k + 1, m.vehicle, make_propulsion(m), scan_len, check=False
            )[0]

        return f

    args = (design, models, target_h)
    masked, exact = objective(p["max_stages"]), objective(k + 1)
    fwd_t, fwd_val = _timed(p, masked, *args, budget_s=5.0)
    rev_t, rev = _timed(p, jax.grad(masked), *args, budget_s=10.0)
    jf_t, jf = _timed(p, jax.jacfwd(masked), *args, budget_s=10.0)  # 4 tangents, no residuals
    efwd_t, efwd_val = _timed(p, exact, *args, budget_s=5.0)
    erev_t, erev = _timed(p, jax.grad(exact), *args, budget_s=10.0)
    rev, jf, erev = _leaves(rev), _leaves(jf), _leaves(erev)
    return dict(
        forward=fwd_t,
        gradient=rev_t,
        value_kg=float(fwd_val),
        gradient_values=rev,
        max_rel_diff_vs_sweep_entry_gradient=_max_rel(rev, sweep_grad),
        ratio=rev_t["run_median_s"] / fwd_t["run_median_s"],
        forward_mode=jf_t,
        forward_mode_ratio=jf_t["run_median_s"] / fwd_t["run_median_s"],
        forward_mode_max_rel_diff_vs_reverse=_max_rel(jf, rev),
        exact=dict(
            forward=efwd_t,
            gradient=erev_t,
            value_rel_diff_vs_masked=abs(float(efwd_val) / float(fwd_val) - 1.0),
            gradient_max_rel_diff_vs_masked=_max_rel(erev, rev),
            ratio=erev_t["run_median_s"] / efwd_t["run_median_s"],
        ),
    )


def worker_main(p, full_sweep: bool = True):
    """Same-work comparison run, one design I=1..max, gradient vs forward (this precision)."""
    import jax
    import numpy as np

    models, design, shape, target_h = _setup()
    out = {}
    # ours on the work of the plain comparison (power curve included)
    cmp_t, res = _timed(
        p, _sweep_fn(shape, p["cmp_stages"]), models, design, target_h, budget_s=5.0
    )
    out["cmp"] = dict(totals=np.asarray(res.total_battery_mass_kg).tolist(), **cmp_t)
    # gradient of one stage count's total pack mass w.r.t. the design vs the forward pass
    M = p["max_stages"]
    k = min(10, M - 1)
    sweep = _sweep_fn(shape, M)

    def mass_k(design, models, target_h):
        return sweep(models, design, target_h).total_battery_mass_kg[k]

    fwd_t, fwd_val = _timed(p, mass_k, design, models, target_h, budget_s=5.0)
    grad_t, g = _timed(p, jax.grad(mass_k), design, models, target_h, budget_s=10.0)
    g = _leaves(g)
    out["grad"] = dict(
        stage_count=k + 1,
        max_stages=M,
        forward_scalar=fwd_t,
        gradient=grad_t,
        value_kg=float(fwd_val),
        gradient_values=g,
        gradient_finite=bool(np.all(np.isfinite(g))),
        ratio_vs_scalar_forward=grad_t["run_median_s"] / fwd_t["run_median_s"],
    )
    if full_sweep:  # --quick skips these compiles and reuses its one-design point
        out["grad"]["objective"] = _objective_gradients(p, design, models, shape, target_h, k, g)
        full_t, _ = _timed(p, sweep, models, design, target_h, budget_s=5.0)
        set_full_sweep(out["grad"], full_t)
    return out


def set_full_sweep(grad: dict, timing: dict):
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


def worker_sharded(p, n_designs: int):
    """``n_designs`` x I = 1..max over every local CPU device (``sharding.sharded_sweep``; the
    driver starts this worker with one forced host device per core)."""
    import jax
    import numpy as np

    from stagedrone_jax.analyses.sharding import _compiled, design_mesh, pad_designs, sharded_sweep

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
        dtype=_dtype(),
        compile_s=compile_s,
        run_median_s=statistics.median(times),
        repeats=len(times),
        per_design_ms=1e3 * statistics.median(times) / n_designs,
        feasible_entries=int(np.sum(np.asarray(out.status)[:n_designs] == 0)),
    )


def worker_profile(p):
    """Where one design's time goes, and the engine's two forms of the staging sweep."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from stagedrone_jax.components.motor import electrical_power_W
    from stagedrone_jax.system.models import make_propulsion
    from stagedrone_jax.system.staging import sweep_target

    models, design, shape, target_h = _setup()
    M = p["max_stages"]
    reps = dict(repeats=p["repeats"], budget_s=p["time_budget_s"])
    prop = jax.jit(make_propulsion)(models)
    thrust = jnp.linspace(5.0, 18.0, M * M)  # one evaluation per scan step of the sweep
    volts = prop.pack.nominal_voltage_V
    pieces = [
        ("full sweep_design", _sweep_fn(shape, M), (models, design, target_h)),
        ("power curve (BEMT samples + fit)", make_propulsion, (models,)),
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
    out = {"max_stages": M, "pieces": rows}
    # the staging piece in the engine's two forms, paired (default) and masked (paired=False),
    # checked against each other: one design, 64 designs (vmap) and compiled memory at 256
    forms = [
        ("staging sweep given the curve: `sweep_target` (paired, default)", True),
        ("staging sweep given the curve: `sweep_target(..., paired=False)` (masked)", False),
    ]
    ref = None
    vrows = []
    for name, paired in forms:

        def fn(e, v, pr, paired=paired):
            return sweep_target(e, v, pr, M, paired=paired)

        compiled, compile_s = _aot(fn, target_h, models.vehicle, prop)
        timing, res = _time(compiled, target_h, models.vehicle, prop, **reps)
        ref = res if ref is None else ref
        tot, ref_tot = np.asarray(res.total_battery_mass_kg), np.asarray(ref.total_battery_mass_kg)
        row = dict(variant=name, compile_s=compile_s, memory=_memory(compiled), **timing)
        row["max_rel_diff_vs_engine"] = float(np.max(np.abs(tot / ref_tot - 1.0)))
        row["status_equal"] = bool(np.array_equal(np.asarray(res.status), np.asarray(ref.status)))
        batched = jax.vmap(fn, (None, None, 0))
        for nb in (256, 64):
            props = jax.tree_util.tree_map(
                lambda x, nb=nb: jnp.broadcast_to(x, (nb,) + jnp.shape(x)), prop
            )
            bc, _ = _aot(batched, target_h, models.vehicle, props)
            if nb == 256:  # compile only
                row["memory_256_designs"] = _memory(bc)
            else:
                t64, _ = _time(bc, target_h, models.vehicle, props, **reps)
                row["run_64_designs_s"] = t64["run_median_s"]
        vrows.append(row)
    out["variants"] = vrows
    return out


def worker_quick(p, tmp: str):
    """--quick: everything of one precision in one process (design-count points included)."""
    import jax

    dt = "float64" if jax.config.jax_enable_x64 else "float32"
    res = worker_main(p, full_sweep=False) if dt == "float64" else {}
    save = {p["batch"]: f"{tmp}/batch_{dt}.npz"}
    res["points"] = [worker_point(p, n, p["max_stages"], save.get(n)) for n in p["designs"]]
    if "grad" in res:
        one = next(r for r in res["points"] if r["designs"] == 1)
        set_full_sweep(
            res["grad"], dict(compile_s=one["compile_s"], run_median_s=one["run_median_s"])
        )
    return res


def dispatch(p, name: str, rest: list[str]):
    """Run the worker ``name`` with its command-line arguments ``rest`` (all strings)."""
    if name == "point":
        return worker_point(p, int(rest[0]), int(rest[1]), rest[2] if len(rest) > 2 else None)
    if name == "sharded":
        return worker_sharded(p, int(rest[0]))
    if name == "quick":
        return worker_quick(p, rest[0])
    return {"main": worker_main, "imax": worker_imax, "profile": worker_profile}[name](p)
