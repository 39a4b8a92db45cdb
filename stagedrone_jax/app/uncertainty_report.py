"""Report section and case-level front ends of the uncertainty analysis: Monte Carlo bands and
ranked sensitivities for each paper case."""

from __future__ import annotations

import math
import pathlib
from collections.abc import Sequence

import equinox as eqx
import numpy as np

from stagedrone_jax._resources import CONFIGS_DIR, PAPER_CASES
from stagedrone_jax.analyses.case import to_numpy
from stagedrone_jax.analyses.uncertainty import (
    DEFAULT_SPREADS,
    SENSITIVITY_INPUTS,
    elasticities,
    monte_carlo,
    rank_by_magnitude,
)
from stagedrone_jax.app.case import stored_sweep
from stagedrone_jax.app.plots import plot_uncertainty
from stagedrone_jax.io.builders import build_models, design_from_config
from stagedrone_jax.io.config import load_config
from stagedrone_jax.system.models import Models

__all__ = ["sensitivities", "uncertainty_report_markdown"]


def sensitivities(cfg, models: Models | None = None, *, max_stages: int | None = None) -> dict:
    """Ranked elasticities d ln(best) / d ln(input) of a case at its best stage count.

    Returns ``{"stages": I*, "quantity": ..., "best": value, "rows": [(name, description,
    elasticity), ...]}`` sorted by |elasticity| (largest first); ``stages`` is None when no
    stage count is feasible (then ``rows`` is empty)."""
    models = build_models(cfg) if models is None else models
    mission = cfg.mission
    mode = mission.mode
    n_max = max_stages or mission.max_stages
    target_h = (mission.target_endurance_min or 0.0) / 60.0
    r = to_numpy(
        stored_sweep(
            models,
            target_h,
            np.asarray([1]),
            mode=mode,
            max_stages=n_max,
        )
    )
    bi = int(r["best_index"])
    quantity = "total_battery_mass_kg" if mode == "target" else "endurance_min"
    if bi < 0:
        return {"stages": None, "quantity": quantity, "best": None, "rows": []}
    n_star = int(r["stage_counts"][bi])
    try:
        design, shape = design_from_config(cfg)
    except ValueError:
        design, shape = None, None
    value, grads = elasticities(
        models, design, shape, mode=mode, target_h=target_h, n_stages=n_star
    )
    rows = rank_by_magnitude([(k, SENSITIVITY_INPUTS[k], float(g)) for k, g in grads.items()])
    best = float(np.exp(value)) * (60.0 if mode != "target" else 1.0)
    return {"stages": n_star, "quantity": quantity, "best": best, "rows": rows}


def _report_counts(max_stages: int, best: int | None) -> list[int]:
    base = [1, 2, 3, 4, 5, 6, 8, 10, 13, 16, 20, 25, 30, 40, 50, 70, 100, 150, 200, 300, 500]
    picks = {c for c in base if c <= max_stages} | ({best} if best else set())
    return sorted(picks)


def uncertainty_report_markdown(
    cases: Sequence[str] | None = None,
    *,
    n_samples: int = 64,
    seed: int = 0,
    max_stages: int | None = None,
    config_dir=None,
    losses=None,
    figure_dir=None,
    figure_link_prefix: str = "",
) -> str:
    """Markdown section: Monte Carlo bands and ranked sensitivities for each paper case.

    All numbers are computed here. ``losses``: optional
    :class:`~stagedrone_jax.components.losses.Losses`
    applied to every case (default: the paper's model). ``figure_dir``: where to write one
    ``<case>_uncertainty.png`` per case (None: no figures); each is linked as
    ``figure_link_prefix + file name`` (a path relative to where the Markdown will live).
    The Monte Carlo runs on a subset of stage counts (1..13 densely, then log-spaced, plus the
    nominal best)."""
    cases = PAPER_CASES if cases is None else cases
    cdir = CONFIGS_DIR if config_dir is None else config_dir
    sp = DEFAULT_SPREADS
    lines = [
        "## Uncertainty and sensitivity",
        "",
        f"Monte Carlo with {n_samples} samples (seed {seed}) through the batched model: motor "
        f"efficiency x (1 + {sp['motor_efficiency_rel_std']:.4f} z) (the paper's 'up to 12.2 %' "
        "read as +-2 sigma, ASSUMPTION), every pack's mass + (fit residual std) z (the paper's "
        f"0.034-0.056 kg; packs independent), airfoil drag x (1 + {sp['cd_rel_std']:.2f} z) "
        "(ASSUMPTION). Quantiles are over samples; target mode: total pack mass of every sample, "
        "max-endurance mode: endurance of the feasible samples. P(meets): target mode, the packs "
        "fit the budget; max-endurance mode, the endurance reaches the nominal best.",
        "",
    ]
    for case in cases:
        cfg = load_config(f"{cdir}/{case}.toml")
        models = build_models(cfg)
        if losses is not None:
            models = eqx.tree_at(lambda m: m.losses, models, losses)
        mission = cfg.mission
        n = max_stages or mission.max_stages
        target_h = (mission.target_endurance_min or 0.0) / 60.0
        r = to_numpy(
            stored_sweep(
                models,
                target_h,
                np.asarray([1]),
                mode=mission.mode,
                max_stages=n,
            )
        )
        bi = int(r["best_index"])
        best = int(r["stage_counts"][bi]) if bi >= 0 else None
        counts = _report_counts(n, best)
        if mission.mode == "target":
            nominal_vals = r["total_battery_mass_kg"]
            target_min = mission.target_endurance_min
        else:
            nominal_vals = r["endurance_h"] * 60.0
            target_min = float(nominal_vals[bi]) if bi >= 0 else None
        mc = monte_carlo(
            models,
            mode=mission.mode,
            target_h=target_h,
            max_stages=n,
            n_samples=n_samples,
            seed=seed,
            counts=counts,
            target_min=target_min,
        )
        unit = "kg" if mission.mode == "target" else "min"
        what = "total pack mass" if mission.mode == "target" else "endurance"
        lines += [
            f"### {case} ({mission.mode}; nominal best I = {best})",
            "",
            f"| I | nominal {what} [{unit}] | median | 5 % | 95 % | feasible | P(meets) |",
            "|---|---|---|---|---|---|---|",
        ]
        for j, c in enumerate(mc["stage_counts"]):
            nom = float(nominal_vals[c - 1])

            def f(v, unit=unit):
                return "-" if v is None else f"{v:.3f}" if unit == "kg" else f"{v:.1f}"

            pm = mc["p_meets_target"]
            lines.append(
                f"| {c} | {f(nom if math.isfinite(nom) else None)} | {f(mc['p50'][j])} | "
                f"{f(mc['p05'][j])} | {f(mc['p95'][j])} | {mc['feasible_fraction'][j]:.2f} | "
                f"{'-' if pm is None else f'{pm[j]:.2f}'} |"
            )
        hist = ", ".join(f"{k}: {v}" for k, v in mc["best_stage_histogram"].items())
        lines += ["", f"Best stage count over the samples (I: count): {hist}.", ""]
        if figure_dir is not None:
            path = pathlib.Path(figure_dir) / f"{case}_uncertainty.png"
            nominal = {"counts": np.asarray(counts), "values": nominal_vals[np.asarray(counts) - 1]}
            plot_uncertainty(mc, nominal, case, path)
            lines += [f"![{case} uncertainty]({figure_link_prefix}{path.name})", ""]
        sens = sensitivities(cfg, models, max_stages=n)
        if sens["stages"] is None:
            lines += ["No feasible stage count: no sensitivities.", ""]
            continue
        lines += [
            f"Sensitivities at I* = {sens['stages']} (d ln {what} / d ln input):",
            "",
            "| rank | input | elasticity |",
            "|---|---|---|",
        ]
        for k, (name, desc, e) in enumerate(sens["rows"], 1):
            lines.append(f"| {k} | {desc} (`{name}`) | {e:+.3f} |")
        lines.append("")
    return "\n".join(lines)
