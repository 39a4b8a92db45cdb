"""How much fixed mass per pack would move our M300 optimum to the paper's stage count?

The paper's M300 optima (2 stages with payload, 3 without; Kim & Son 2025, sec. 3.3) are fewer
stages than our model gives (5 and 6). The stage count trades the per-pack fixed mass (the W6
intercept, 0.033 kg) against the weight dropped. This script adds a per-pack hardware mass
(the ``[losses] release_mass_kg`` option: dropped with each pack) and reports the smallest one
that puts our optimum at the paper's count.
Run: ``python scripts/pack_overhead_for_paper_optimum.py``.
"""

from __future__ import annotations

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402

from stagedrone_jax.analyses.case import evaluate_sweep, to_numpy  # noqa: E402
from stagedrone_jax.app.reproduce import CONFIG_DIR  # noqa: E402
from stagedrone_jax.components.losses import Losses  # noqa: E402
from stagedrone_jax.io.builders import build_models  # noqa: E402
from stagedrone_jax.io.config import load_config  # noqa: E402

PAPER_BEST = {"m300_payload": 2, "m300_no_payload": 3}


def best_with_overhead(models, overhead_kg: float, max_stages: int = 20) -> int:
    m = eqx.tree_at(lambda x: x.losses, models, Losses.from_values(release_mass_kg=overhead_kg))
    r = to_numpy(
        evaluate_sweep(m, 0.0, np.asarray([1]), mode="max_endurance", max_stages=max_stages)
    )
    return int(r["stage_counts"][int(r["best_index"])])


def main() -> None:
    for case, paper in PAPER_BEST.items():
        models = build_models(load_config(CONFIG_DIR / f"{case}.toml"))
        grid = np.round(np.arange(0.0, 0.61, 0.01), 3)
        bests = [best_with_overhead(models, float(x)) for x in grid]
        hit = [float(x) for x, b in zip(grid, bests, strict=True) if b <= paper]
        print(
            f"{case}: our optimum {bests[0]} stages; paper {paper}; smallest extra mass per pack "
            f"giving <= {paper} stages: {hit[0] if hit else 'none up to 0.6'} kg"
        )


if __name__ == "__main__":
    main()
