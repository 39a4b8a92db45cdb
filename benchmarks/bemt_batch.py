"""Benchmark one batched hover-BEMT pass: designs x operating points, float64 and float32.

    python benchmarks/bemt_batch.py           # 1024 designs x 64 RPM, and hover_at_thrust 64 x 16
    python benchmarks/bemt_batch.py --quick   # 64 designs x 8 RPM, hover_at_thrust 16 x 4

Designs are a full grid over radius, solidity, twist and pitch (parametric_rotor, 24 stations,
NACA 0012 XFOIL directory polar, tip loss, no swirl). ``hover`` runs as jit(vmap(vmap(hover)))
over designs x RPM; ``hover_at_thrust`` (RPM solved for each thrust) on a smaller batch.
Timings: compile = first call (incl. compile) minus the steady median; steady = median of 5
calls. Each precision runs in its own process (JAX_ENABLE_X64=1 / 0). Writes
benchmarks/bemt_results.json.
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
import time

import jax
import jax.numpy as jnp
import numpy as np

from stagedrone_jax.aero.bemt import BemtOptions, hover, hover_at_thrust
from stagedrone_jax.components.rotor import parametric_rotor
from stagedrone_jax.io import polar_files as polar_io

OUT = pathlib.Path(__file__).resolve().parent / "bemt_results.json"
OPTS = BemtOptions()


def design_grid(n_per_axis: tuple[int, int, int, int]) -> np.ndarray:
    radius = np.linspace(0.1, 0.4, n_per_axis[0])
    solidity = np.linspace(0.05, 0.15, n_per_axis[1])
    twist = np.linspace(0.0, 25.0, n_per_axis[2])
    pitch = np.linspace(5.0, 15.0, n_per_axis[3])
    g = np.meshgrid(radius, solidity, twist, pitch, indexing="ij")
    return np.stack([a.ravel() for a in g], -1)


def _rotor(x):
    return parametric_rotor(x[0], x[1], x[2], x[3], n_blades=2, root_cutout=0.15, n_stations=24)


def _hover(x, rpm, polar):
    return hover(_rotor(x), polar, rpm, None, OPTS, check=False).power_W


def _thrust(x, t, polar):
    return hover_at_thrust(_rotor(x), polar, t, None, OPTS).power_W


hover_grid = jax.jit(jax.vmap(jax.vmap(_hover, (None, 0, None)), (0, None, None)))
thrust_grid = jax.jit(jax.vmap(jax.vmap(_thrust, (None, 0, None)), (0, None, None)))


def time_call(fn, *args, repeats=5):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    steady = statistics.median(times)
    out = np.asarray(out)
    return dict(
        first_call_s=first,
        compile_s=first - steady,
        steady_median_s=steady,
        finite_frac=float(np.mean(np.isfinite(out))),
        out_dtype=out.dtype.name,
    )


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def run_dtype(quick: bool) -> list[dict]:
    """Time both kernels in this process's precision (x64 on = float64, off = float32)."""
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    if quick:
        grid, n_rpm, grid_t, n_thrust = (2, 2, 4, 4), 8, (2, 2, 2, 2), 4
    else:
        grid, n_rpm, grid_t, n_thrust = (4, 4, 8, 8), 64, (2, 2, 4, 4), 16
    polar = polar_io.load_polar("naca0012_xfoil")  # arrays follow the x64 setting
    cases = (
        ("hover jit(vmap(vmap)) designs x rpm", hover_grid, grid, np.geomspace(2e3, 8e3, n_rpm)),
        (
            "hover_at_thrust jit(vmap(vmap)) designs x thrust",
            thrust_grid,
            grid_t,
            np.geomspace(1.0, 30.0, n_thrust),
        ),
    )
    results = []
    for kind, fn, g, ops in cases:
        xs = jnp.asarray(design_grid(g), dtype)
        ops = jnp.asarray(ops, dtype)
        r = time_call(fn, xs, ops, polar)
        n_eval = int(xs.shape[0] * ops.shape[0])
        r.update(
            kind=kind,
            dtype=r.pop("out_dtype"),
            designs=int(xs.shape[0]),
            points=int(ops.shape[0]),
            evaluations=n_eval,
            us_per_evaluation=1e6 * r["steady_median_s"] / n_eval,
        )
        print(json.dumps(r), flush=True)
        results.append(r)
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    ap.add_argument("--out", type=pathlib.Path, default=OUT)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:  # one precision, results as JSON on the last stdout line
        print(json.dumps(run_dtype(args.quick)))
        return
    results = []
    for x64 in ("1", "0"):  # separate processes: x64 is a process-wide switch
        cmd = [sys.executable, __file__, "--worker"] + (["--quick"] if args.quick else [])
        env = dict(os.environ, JAX_ENABLE_X64=x64)
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
        print("".join(proc.stdout.splitlines(keepends=True)[:-1]), end="", flush=True)
        results += json.loads(proc.stdout.strip().splitlines()[-1])
    payload = dict(
        mode="quick" if args.quick else "full",
        cpu_model=cpu_model(),
        cpu_count=os.cpu_count(),
        sched_affinity=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        jax_version=jax.__version__,
        backend=jax.default_backend(),
        devices=[str(d) for d in jax.devices()],
        python=platform.python_version(),
        n_stations=24,
        n_iter=OPTS.n_iter,
        polar="naca0012_xfoil (12 Re, 720 alpha)",
        repeats=5,
        results=results,
    )
    args.out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
