"""Cost of one gradient relative to one forward evaluation (issue 4 done-when: <= 3x).

Measures, for the paper's 7 kg case (configs/paper_7kg.toml) at I_max = 500, median wall time of:
  forward      sweep_design(...).total_battery_mass_kg[10]    (all 500 stage counts)
  grad_sweep   jax.grad of the same (reverse mode through the vmapped 500 x 500 scan)
  forward_one  the same stage count alone (codesign.battery_mass_at_target, I = 11)
  grad_one     jax.grad of forward_one (reverse)
  jacfwd_one   jax.jacfwd of forward_one over the 4 design variables
and writes benchmarks/grad_cost.json. Run: python benchmarks/grad_cost.py [--repeats N]
"""

import argparse
import json
import pathlib
import platform
import time

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

from stagedrone_jax.analyses import codesign as cd  # noqa: E402
from stagedrone_jax.analyses.design_sweep import sweep_design  # noqa: E402
from stagedrone_jax.io.builders import build_models, design_from_config  # noqa: E402
from stagedrone_jax.io.config import load_config  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _time(f, *args, repeats):
    jax.block_until_ready(f(*args))
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t)
    return sorted(ts)[len(ts) // 2]


def measure(max_stages=500, repeats=7):
    cfg = load_config(ROOT / "configs" / "paper_7kg.toml")
    models = build_models(cfg)
    design, shape = design_from_config(cfg)
    target_h = cfg.mission.target_endurance_min / 60.0
    vec = cd.design_vector(design)
    z = jnp.zeros(max_stages)

    def sweep_f(v):
        res = sweep_design(
            models, cd.design_of(v), shape, target_h, max_stages=max_stages, check=False
        )
        return res.total_battery_mass_kg[10]

    def one_f(v):
        return cd.battery_mass_at_target(models, shape, cd.design_of(v), z, 11, target_h)

    fns = {
        "forward": jax.jit(sweep_f),
        "grad_sweep": jax.jit(jax.grad(sweep_f)),
        "forward_one": jax.jit(one_f),
        "grad_one": jax.jit(jax.grad(one_f)),
        "jacfwd_one": jax.jit(jax.jacfwd(one_f)),
    }
    t = {k: _time(f, vec, repeats=repeats) * 1e3 for k, f in fns.items()}
    return {
        "case": "paper_7kg",
        "max_stages": max_stages,
        "times_ms": {k: round(v, 3) for k, v in t.items()},
        "ratio_grad_sweep_vs_forward": round(t["grad_sweep"] / t["forward"], 3),
        "ratio_grad_one_vs_forward_one": round(t["grad_one"] / t["forward_one"], 3),
        "ratio_jacfwd_one_vs_forward_one": round(t["jacfwd_one"] / t["forward_one"], 3),
        "ratio_grad_one_vs_forward": round(t["grad_one"] / t["forward"], 3),
        "goal": "gradient <= 3x forward",
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--max-stages", type=int, default=500)
    args = ap.parse_args()
    res = measure(args.max_stages, args.repeats)
    print(json.dumps(res, indent=2))
    out = ROOT / "benchmarks" / "grad_cost.json"
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")
