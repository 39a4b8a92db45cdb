"""Performance benchmarks (issue 5): the batched engine against the plain NumPy way, side by side.

    python benchmarks/run.py            # full run, ~5-8 min on an idle 2-core machine
    python benchmarks/run.py --quick    # small sizes, < 1 min (smoke test)
    python benchmarks/run.py --out DIR  # where RESULTS.md, results.json, scaling.png go
    python benchmarks/run.py --render results.json --out DIR  # RESULTS.md (+ goal table) again

Case: the paper's 7 kg quad (configs/paper_7kg.toml), target mode, 24 blade stations, the
Re-dependent NACA 0012 table. Measured (sizes and goals in params.py, workers in workers.py):

1. plain vs ours on the same work, I = 1..40 (quick: 1..3): benchmarks/plain_numpy.py (Python
   loops, a direct BEMT RPM solve per stage; scalar and station-vectorised) against
   ``sweep_design``. The scalar baseline is timed on a prefix of the stage counts and
   extrapolated by its per-stage cost; extrapolated numbers are labelled.
2. ours: one design I = 1..500; 1024 designs (vmap); time vs I_max and vs design count; memory;
   float64 and float32 (separate processes: x64 is process-wide) and their difference; the batch
   again sharded over one forced CPU device per core (``sharded_sweep``).
3. one gradient vs one forward (one stage count's pack mass w.r.t. the four design variables).
4. where the time goes, and ``sweep_target``'s paired form against its masked form.

This process only orchestrates: every JAX number comes from a worker subprocess
(``run.py --worker NAME ...``). Writes RESULTS.md (report.py), results.json and scaling.png.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

from params import CONFIG, FULL, GOALS, HERE, PEAK_GFLOPS_PER_CORE, QUICK, REPO, op_count

sys.path.insert(0, str(REPO))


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
    """The plain NumPy baseline, timed in this process (no JAX in it)."""
    import plain_numpy as pn

    case, target_h = pn.case_from_config(CONFIG)
    res = {}
    n = p["cmp_stages"]
    for label, hover, n_max in (
        ("vector", pn.hover_vector, n),
        ("scalar", pn.hover_scalar, p["scalar_stages"]),
    ):
        t0 = time.perf_counter()
        totals, _ = pn.sweep_target(case, target_h, range(1, n_max + 1), hover=hover)
        dt = time.perf_counter() - t0
        per_stage = dt / (n_max * (n_max + 1) // 2)
        res[label] = dict(
            measured_stage_counts=n_max,
            measured_s=dt,
            per_stage_s=per_stage,
            totals=totals.tolist(),
            cmp_s=per_stage * n * (n + 1) / 2,
            cmp_extrapolated=n_max < n,
            i500_s_extrapolated=per_stage * 500 * 501 / 2,
        )
        print(f"  plain {label}: I = 1..{n_max} in {dt:.1f} s", flush=True)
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


def _collect_points(out, dt, rows, B):
    out["designs"][dt] = rows
    out["single"][dt] = next(r for r in rows if r["designs"] == 1)
    out["batch"][dt] = next(r for r in rows if r["designs"] == B)


def _failed(out, what: str, exc: Exception, **where):
    # recorded, not fatal: one worker hung in a futex wait (no CPU) at 4096 designs once on
    # jax 0.10.2 (NOTES.md section 6); the other points still make the report
    print(f"  {what}: FAILED ({exc})", flush=True)
    out.setdefault("failed_points", []).append(dict(**where, error=str(exc)[:300]))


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
                _failed(out, f"point {n} designs {dt}", exc, designs=n, dtype=dt)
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
            _failed(out, f"sharded {dt}", exc, designs=p["batch"], dtype=dt, sharded=True)


def _quick(p, out, tmp):
    """--quick: one process per precision, no profile, no sharding."""
    B = p["batch"]
    out["single"], out["batch"], out["designs"], out["imax"] = {}, {}, {}, {}
    r64 = _run_worker("quick", True, True, tmp)
    r32 = _run_worker("quick", True, False, tmp)
    out["main"] = {"float64": {k: v for k, v in r64.items() if k != "points"}}
    _collect_points(out, "float64", r64["points"], B)
    _collect_points(out, "float32", r32["points"], B)
    out["imax"]["float64"] = [r for r in r64["points"] if r["designs"] == 1]
    out["f32_vs_f64"] = _f32_vs_f64(f"{tmp}/batch_float64.npz", f"{tmp}/batch_float32.npz")


def _summarise(p, out):
    """The derived figures: the plain-vs-ours comparison and the operation count."""
    cmp64 = out["main"]["float64"]["cmp"]
    ours, compile_s = cmp64["run_median_s"], cmp64["compile_s"]
    pl = out["plain"]
    out["comparison"] = dict(
        ours_run_s=ours,
        ours_compile_s=compile_s,
        ours_totals=cmp64["totals"],
        speedup_vs_scalar=pl["scalar"]["cmp_s"] / ours,
        speedup_vs_vector=pl["vector"]["cmp_s"] / ours,
        speedup_incl_compile_vs_scalar=pl["scalar"]["cmp_s"] / (ours + compile_s),
        speedup_incl_compile_vs_vector=pl["vector"]["cmp_s"] / (ours + compile_s),
        scalar_extrapolated=pl["scalar"]["cmp_extrapolated"],
        max_rel_diff_direct_vs_ours=max(
            abs(a / b - 1.0) for a, b in zip(pl["vector"]["totals"], cmp64["totals"], strict=True)
        ),
    )
    s64 = out["single"]["float64"]
    if p["max_stages"] == 500 and "run_median_s" in s64:
        out["comparison"]["speedup_i500_vs_scalar"] = (
            pl["scalar"]["i500_s_extrapolated"] / s64["run_median_s"]
        )
    ops = op_count(p["max_stages"])
    ops["peak_GFLOPs"] = PEAK_GFLOPS_PER_CORE * (out["machine"]["cpu_count"] or 1)
    ops["floor_one_design_at_peak_s"] = ops["total"] / (ops["peak_GFLOPs"] * 1e9)
    for key in ("single", "batch"):
        r = out[key]["float64"]
        if "run_median_s" in r:
            ops[f"{key}_achieved_GFLOPs"] = r["designs"] * ops["total"] / r["run_median_s"] / 1e9
    out["op_count"] = ops


def _write(out: dict, folder, plot: bool, cli_latency=None):
    """results.json, RESULTS.md (+ scaling.png) in ``folder``; RESULTS.md also shows
    ``cli_latency`` (default: folder/cli_latency.json, next to results.json) when it exists."""
    import report

    from stagedrone_jax.io.serialize import dumps_json
    from stagedrone_jax.io.writer import atomic_write_text

    out["goal_table"] = report.evaluate_goals(out)
    folder.mkdir(parents=True, exist_ok=True)
    if plot:
        report.plot(out, folder / "scaling.png")
    atomic_write_text(folder / "results.json", dumps_json(report.clean(out)))
    cli = folder / "cli_latency.json" if cli_latency is None else cli_latency
    atomic_write_text(folder / "RESULTS.md", report.markdown(out, cli_latency=cli))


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
        cli = args.render.parent / "cli_latency.json"  # next to the results.json rendered
        _write(json.loads(args.render.read_text()), args.out, plot=False, cli_latency=cli)
        return
    p = QUICK if args.quick else FULL
    if args.worker:
        import workers

        name, *rest = args.worker
        print(json.dumps(workers.dispatch(p, name, rest)))
        return
    t_start = time.perf_counter()
    out = dict(machine=_machine(args.quick), params=dict(p), goals=GOALS)
    print(f"benchmark ({out['machine']['mode']}) on {out['machine']['cpu_model']}", flush=True)
    _plain(p, out)
    with tempfile.TemporaryDirectory() as tmp:
        (_quick if args.quick else _full)(p, out, tmp)
    out["grad"] = {dt: r["grad"] for dt, r in out["main"].items()}
    _summarise(p, out)
    out["machine"]["loadavg_end"] = list(os.getloadavg())
    out["wall_s"] = time.perf_counter() - t_start
    _write(out, args.out, plot=True)
    print(f"wrote {args.out / 'RESULTS.md'}, results.json, scaling.png in {out['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
