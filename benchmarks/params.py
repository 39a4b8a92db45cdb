"""What the benchmarks measure, at which sizes, against which goals (no JAX imported here).

Shared by the driver (run.py), the timed workers (workers.py) and the report (report.py).
"""

from __future__ import annotations

import pathlib

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
CONFIG = REPO / "configs" / "paper_7kg.toml"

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

# The goals of issue 5; they are judged on the full sizes only (1024 designs, I = 1..500).
GOALS = dict(
    single_run_s=10e-3,
    single_compile_s=5.0,
    batch_run_s=2.0,
    batch_designs=1024,
    batch_memory_GB=2.0,
    grad_over_forward=3.0,
    speedup=1e4,
    f32_rel=1e-4,
)

# Floating-point work per design, counted by hand from the code (NOTES.md section 2 has the
# breakdown). A transcendental (exp, log, sin, cos, acos, log10) is counted as 20 flops.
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
