"""Closure sizing against the paper's fixed take-off sweep, side by side in one run (issue 14).

For each paper target-mode case (I = 1..max_stages of its config, float64 as the command line
runs): compile time and run time (median of repeats) of the fixed-take-off sweep
(``staging.sweep_target``) and the closure sweep (``closure.sweep_closure``) on the same power
curve, their ratio (goal: closure at most 3x), and the whole-process wall time of
``stagedrone sweep`` with ``mission.sizing = "closure"`` on the 7 kg case (persistent cache warm,
the user's view), and the whole-process wall time of ``stagedrone optimize
configs/closure_7kg.toml`` (closure with scaled parts, its own ``[optimize]`` settings), with an
empty compilation cache (compile included: the issue's goal, at most 60 s on 2 cores) and then
warm. Writes ``benchmarks/closure.json`` and ``benchmarks/CLOSURE.md``.

    python benchmarks/closure.py [--repeats N] [--optimize-runs N]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
CASES = ("paper_7kg", "paper_15kg", "paper_25kg")


def _engine(case: str, repeats: int) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from stagedrone_jax.io.builders import build_models
    from stagedrone_jax.io.config import load_config
    from stagedrone_jax.system.closure import sweep_closure
    from stagedrone_jax.system.models import make_propulsion
    from stagedrone_jax.system.staging import sweep_target

    cfg = load_config(REPO / "configs" / f"{case}.toml")
    models = build_models(cfg)
    n = cfg.mission.max_stages
    e_h = cfg.mission.target_endurance_min / 60.0
    prop = jax.jit(make_propulsion)(models)
    veh = models.vehicle
    fns = {
        "fixed_takeoff": jax.jit(
            lambda e, v, p: sweep_target(e, v, p, n, check=False).total_battery_mass_kg
        ),
        "closure": jax.jit(lambda e, v, p: sweep_closure(e, v, p, n).total_battery_mass_kg),
    }
    out = {"max_stages": n}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        compiled = fn.lower(e_h, veh, prop).compile()
        compile_s = time.perf_counter() - t0
        jax.block_until_ready(compiled(e_h, veh, prop))
        runs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(e_h, veh, prop))
            runs.append(time.perf_counter() - t0)
        out[name] = {
            "compile_s": compile_s,
            "run_median_ms": 1e3 * statistics.median(runs),
            "run_min_ms": 1e3 * min(runs),
            "run_max_ms": 1e3 * max(runs),
        }
    out["closure_over_fixed"] = (
        out["closure"]["run_median_ms"] / out["fixed_takeoff"]["run_median_ms"]
    )
    return out


def _cli_wall(repeats: int) -> dict:
    """``stagedrone sweep`` of the 7 kg case with closure sizing, whole process, warm cache."""
    text = (REPO / "configs" / "paper_7kg.toml").read_text()
    text = text.replace('mode = "target"', 'mode = "target"\nsizing = "closure"', 1)
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        cfg = pathlib.Path(tmp) / "closure_7kg.toml"
        cfg.write_text(text)
        for i in range(repeats + 1):  # the first run fills the cache
            t0 = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "stagedrone_jax",
                    "sweep",
                    str(cfg),
                    "--out",
                    f"{tmp}/out{i}",
                ],
                check=True,
                capture_output=True,
                env={**os.environ, "MPLBACKEND": "Agg"},
            )
            walls.append(time.perf_counter() - t0)
    return {
        "first_s": walls[0],
        "warm_median_s": statistics.median(walls[1:]),
        "warm_runs_s": walls[1:],
    }


def _cli_optimize(runs: int) -> dict:
    """``stagedrone optimize configs/closure_7kg.toml``, whole process: first with an empty
    compilation cache (compile included), then ``runs - 1`` more with that cache warm."""
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "MPLBACKEND": "Agg", "STAGEDRONE_CACHE_DIR": f"{tmp}/cache"}
        for i in range(max(runs, 1)):
            t0 = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "stagedrone_jax",
                    "optimize",
                    str(REPO / "configs" / "closure_7kg.toml"),
                    "--out",
                    f"{tmp}/opt{i}",
                    "--no-progress",
                ],
                check=True,
                capture_output=True,
                env=env,
            )
            walls.append(time.perf_counter() - t0)
    return {"cold_s": walls[0], "warm_runs_s": walls[1:]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20, help="timed runs per engine (median)")
    ap.add_argument("--cli-repeats", type=int, default=3, help="warm whole-process runs")
    ap.add_argument(
        "--optimize-runs", type=int, default=2, help="optimize runs (the first one cold)"
    )
    args = ap.parse_args()
    result = {
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        },
        "engine": {case: _engine(case, args.repeats) for case in CASES},
        "cli_sweep_closure_7kg": _cli_wall(args.cli_repeats),
        "cli_optimize_closure_7kg": _cli_optimize(args.optimize_runs),
    }
    (HERE / "closure.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [
        "# Closure sizing vs fixed take-off mass",
        "",
        f"`python benchmarks/closure.py`, {result['machine']['date']}, "
        f"{result['machine']['platform']}, {result['machine']['cpus']} CPUs, float64. "
        "Run time: median of the compiled sweep over I = 1..max_stages; compile apart.",
        "",
        "| case | I max | fixed: compile [s] | fixed: run [ms] | closure: compile [s] | "
        "closure: run [ms] | closure / fixed (goal <= 3) |",
        "|---|---|---|---|---|---|---|",
    ]
    for case, r in result["engine"].items():
        f, c = r["fixed_takeoff"], r["closure"]
        lines.append(
            f"| {case} | {r['max_stages']} | {f['compile_s']:.2f} | {f['run_median_ms']:.2f} | "
            f"{c['compile_s']:.2f} | {c['run_median_ms']:.2f} | {r['closure_over_fixed']:.2f} |"
        )
    w = result["cli_sweep_closure_7kg"]
    lines += [
        "",
        f"`stagedrone sweep` (7 kg, closure sizing), whole process: first run {w['first_s']:.2f} s "
        f"(cache as found), warm median {w['warm_median_s']:.2f} s over "
        f"{len(w['warm_runs_s'])} runs.",
        "",
    ]
    o = result["cli_optimize_closure_7kg"]
    warm = ", ".join(f"{x:.1f} s" for x in o["warm_runs_s"]) or "not run"
    lines += [
        "`stagedrone optimize configs/closure_7kg.toml` (closure, scaled parts, 5 design "
        "variables, 10 stage counts x 2 starts x 150 steps, both phases, a 3^5 grid), whole "
        f"process: empty cache {o['cold_s']:.1f} s (goal <= 60 s, compile included), warm "
        f"cache {warm}.",
        "",
    ]
    (HERE / "CLOSURE.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
