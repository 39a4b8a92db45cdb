"""Report section: the paper cases with the paper's model and with realistic losses, side by
side."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import equinox as eqx
import numpy as np

from stagedrone_jax._resources import CONFIGS_DIR, PAPER_CASES
from stagedrone_jax.analyses.case import to_numpy
from stagedrone_jax.app.case import stored_sweep
from stagedrone_jax.components.losses import REALISTIC, REALISTIC_SOURCES, Losses
from stagedrone_jax.io.builders import build_models
from stagedrone_jax.io.config import load_config

__all__ = ["losses_report_markdown"]


def _case_summary(models, cfg, max_stages):
    m = cfg.mission
    target_h = (m.target_endurance_min or 0.0) / 60.0
    r = to_numpy(
        stored_sweep(
            models,
            target_h,
            np.asarray([1]),
            mode=m.mode,
            max_stages=max_stages,
        )
    )
    bi = int(r["best_index"])
    e1 = float(r["single_endurance_h"]) * 60.0
    out = {"single_min": e1 if int(r["single_status"]) == 0 else None, "best": None}
    if bi >= 0:
        best_e = target_h * 60.0 if m.mode == "target" else float(r["endurance_h"][bi]) * 60.0
        out["best"] = {
            "stages": int(r["stage_counts"][bi]),
            "mass_kg": float(r["total_battery_mass_kg"][bi]),
            "endurance_min": best_e,
            "gain_pct": (best_e / e1 - 1.0) * 100.0 if out["single_min"] else None,
        }
    out["emax"] = None
    if m.mode == "target":  # also: the longest endurance the budget buys, and at which I
        r = to_numpy(
            stored_sweep(
                models,
                0.0,
                np.asarray([1]),
                mode="max_endurance",
                max_stages=max_stages,
            )
        )
        bi = int(r["best_index"])
        if bi >= 0:
            out["emax"] = (float(r["endurance_h"][bi]) * 60.0, int(r["stage_counts"][bi]))
    elif out["best"] is not None:
        out["emax"] = (out["best"]["endurance_min"], out["best"]["stages"])
    return out


def losses_report_markdown(
    cases: Sequence[str] = PAPER_CASES,
    options: Mapping[str, float] | None = None,
    *,
    config_dir=None,
    max_stages: int | None = None,
) -> str:
    """Markdown section: optimum stage count and gain per paper case, losses off vs on.

    Every number is computed here (paper model, then the same case with ``options``, default
    :data:`REALISTIC`). ``max_stages`` overrides the configs' sweep length (smaller = faster).
    """
    options = dict(REALISTIC if options is None else options)
    lossy = Losses.from_values(**options)
    cdir = CONFIGS_DIR if config_dir is None else config_dir
    lines = [
        "## Realistic losses and hardware",
        "",
        "The paper's model ignores ESC losses, battery voltage sag, C-rate limits, depth of "
        "discharge, a landing reserve, the release/parachute hardware per pack and avionics power. "
        "The same cases with the option set below (config section `[losses]`):",
        "",
        "| option | value | source |",
        "|---|---|---|",
    ]
    for k, v in options.items():
        lines.append(f"| `{k}` | {v:g} | {REALISTIC_SOURCES.get(k, 'user value')} |")
    lines += [
        "",
        "| case | mode | best I (paper model) | best I (losses) | value (paper model) | "
        "value (losses) | single battery [min] paper / losses | gain [%] paper / losses | "
        "max endurance [min] (at I) paper / losses |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def fmt(x, spec):
        return "-" if x is None else format(x, spec)

    for case in cases:
        cfg = load_config(f"{cdir}/{case}.toml")
        base = build_models(cfg)
        n = max_stages or cfg.mission.max_stages
        off = _case_summary(base, cfg, n)
        on = _case_summary(eqx.tree_at(lambda m: m.losses, base, lossy), cfg, n)
        target = cfg.mission.mode == "target"

        def value(s, target=target):
            if s["best"] is None:
                return "none feasible"
            if target:
                return f"{s['best']['mass_kg']:.3f} kg"
            return f"{s['best']['endurance_min']:.1f} min"

        def stages(s):
            return "none" if s["best"] is None else str(s["best"]["stages"])

        def gain(s):
            return None if s["best"] is None else s["best"]["gain_pct"]

        def emax(s):
            return "-" if s["emax"] is None else f"{s['emax'][0]:.1f} ({s['emax'][1]})"

        lines.append(
            f"| {case} | {cfg.mission.mode} | {stages(off)} | {stages(on)} | {value(off)} | "
            f"{value(on)} | {fmt(off['single_min'], '.1f')} / {fmt(on['single_min'], '.1f')} | "
            f"{fmt(gain(off), '.0f')} / {fmt(gain(on), '.0f')} | {emax(off)} / {emax(on)} |"
        )
    lines += [
        "",
        "Value: least total pack mass (packs + per-pack hardware) meeting the target (target "
        "mode) or the longest endurance for the budget (max-endurance mode). Gain: endurance of "
        "the best staged design over the single battery of the same budget, under the same "
        "model. Max endurance: the longest hover the battery budget buys with any stage count "
        "(for target-mode cases too, where the paper's target may be out of reach with losses). "
        "The C-rate limit is a minimum stage duration (C-rate = usable fraction / stage "
        f"duration), so at {options.get('max_c_rate', math.inf):g} C no stage may be shorter than "
        f"{60.0 * options.get('usable_fraction', 1.0) / options.get('max_c_rate', math.inf):.1f} "
        "min.",
        "",
    ]
    return "\n".join(lines)
