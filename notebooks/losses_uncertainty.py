# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Beyond the paper: realistic losses, uncertainty bands and sensitivities
#
# Kim & Son (Drones 2025, 9(9), 616) size staged-battery multirotors without ESC losses,
# battery voltage sag, C-rate limits, depth of discharge, landing reserve, release/parachute
# hardware or avionics power. This notebook takes their 7 kg quad (configs/paper_7kg.toml) and
#
# 1. adds a realistic set of those options (`stagedrone_jax.components.losses.REALISTIC`, sources in
#    `REALISTIC_SOURCES`) and compares the stage-count sweep with the paper's model;
# 2. runs a Monte Carlo over motor efficiency, pack-mass residuals and airfoil drag;
# 3. ranks the normalised sensitivities d ln(best) / d ln(input).
#
# Set `STAGEDRONE_NOTEBOOK_SMALL=1` for a quick run (coarse blade, few stage counts, few samples).

# %%
import os
import pathlib
import tempfile

import jax

jax.config.update("jax_enable_x64", True)

from stagedrone_jax.io.compile_cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()  # compiled programs are reused by the next run (folder: see docs)

import equinox as eqx  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stagedrone_jax.analyses.case import evaluate_sweep, to_numpy  # noqa: E402
from stagedrone_jax.analyses.uncertainty import monte_carlo  # noqa: E402
from stagedrone_jax.app.uncertainty_report import sensitivities  # noqa: E402
from stagedrone_jax.components.losses import REALISTIC, REALISTIC_SOURCES, Losses  # noqa: E402
from stagedrone_jax.io.builders import build_models  # noqa: E402
from stagedrone_jax.io.config import load_config  # noqa: E402

SMALL = os.environ.get("STAGEDRONE_NOTEBOOK_SMALL") == "1"
MAX_STAGES = 10 if SMALL else 100
SAMPLES = 8 if SMALL else 128
OUT = pathlib.Path(
    os.environ.get("STAGEDRONE_NOTEBOOK_OUT", pathlib.Path(tempfile.gettempdir()) / "stagedrone")
)
CONFIG = pathlib.Path(__file__).resolve().parents[1] / "stagedrone_jax" / "configs"

cfg = load_config(CONFIG / "paper_7kg.toml")
if SMALL:
    import dataclasses

    cfg = dataclasses.replace(cfg, rotor=dataclasses.replace(cfg.rotor, n_stations=10))
    cfg = dataclasses.replace(
        cfg, mission=dataclasses.replace(cfg.mission, max_stages=MAX_STAGES, plot_stages=(1,))
    )
paper = build_models(cfg)
realistic = eqx.tree_at(lambda m: m.losses, paper, Losses.from_values(**REALISTIC))
target_h = cfg.mission.target_endurance_min / 60.0

# %% [markdown]
# ## 1. The realistic option set and what it does to the sweep

# %%
for key, value in REALISTIC.items():
    print(f"{key:34s} {value:8g}   {REALISTIC_SOURCES[key][:70]}...")

runs = {}
for label, models in (("paper model", paper), ("realistic losses", realistic)):
    r = to_numpy(
        evaluate_sweep(models, target_h, np.asarray([1]), mode="target", max_stages=MAX_STAGES)
    )
    runs[label] = r
    bi = int(r["best_index"])
    best = (
        "none feasible"
        if bi < 0
        else (f"I = {bi + 1}, {r['total_battery_mass_kg'][bi]:.3f} kg of packs")
    )
    print(f"{label:18s} best: {best}; single battery {60 * r['single_endurance_h']:.1f} min")

fig, ax = plt.subplots(figsize=(7, 4))
for label, r in runs.items():
    counts = np.asarray(r["stage_counts"])
    ax.plot(counts, r["total_battery_mass_kg"], label=label)
    bad = np.asarray(r["status"]) != 0
    ax.plot(counts[bad], np.asarray(r["total_battery_mass_kg"])[bad], "x", color="C3", ms=3)
ax.axhline(float(paper.vehicle.battery_budget_kg), color="k", ls="--", lw=1, label="budget")
ax.set_xscale("log")
ax.set_xlabel("number of battery stages I")
ax.set_ylabel("packs + per-pack hardware [kg]")
ax.set_title(f"paper_7kg, {cfg.mission.target_endurance_min:g} min target")
ax.legend()
OUT.mkdir(parents=True, exist_ok=True)
fig.savefig(OUT / "losses_sweep.png", dpi=100, bbox_inches="tight")
plt.close(fig)

# %% [markdown]
# ## 2. Monte Carlo bands (paper model)
#
# Motor efficiency spread (the paper's "up to 12.2 %" read as +-2 sigma), every pack's mass
# residual about the W6 fit (0.056 kg), airfoil drag +-10 % (1 sigma).

# %%
mc = monte_carlo(
    paper,
    mode="target",
    target_h=target_h,
    max_stages=MAX_STAGES,
    n_samples=SAMPLES,
    seed=0,
)
counts = np.asarray(mc["stage_counts"])
p05, p50, p95 = (
    np.array([np.nan if v is None else v for v in mc[k]]) for k in ("p05", "p50", "p95")
)
for c, lo, med, hi, p in zip(counts, p05, p50, p95, mc["p_meets_target"], strict=True):
    if c in (1, 2, 5, 8, 10, 13, 20, 50, 100):
        print(f"I = {c:3d}: {med:6.3f} kg [{lo:6.3f}, {hi:6.3f}]  P(meets target) = {p:.2f}")
print("best stage count over the samples:", mc["best_stage_histogram"])

fig, ax = plt.subplots(figsize=(7, 4))
ax.fill_between(counts, p05, p95, alpha=0.3, label="5-95 %")
ax.plot(counts, p50, label="median")
ax.set_xscale("log")
ax.set_xlabel("number of battery stages I")
ax.set_ylabel("total battery mass [kg]")
ax2 = ax.twinx()
ax2.plot(counts, mc["p_meets_target"], color="C3", label="P(meets target)")
ax2.set_ylim(0, 1)
ax.legend(loc="upper left")
fig.savefig(OUT / "uncertainty_bands.png", dpi=100, bbox_inches="tight")
plt.close(fig)

# %% [markdown]
# ## 3. Which inputs matter: normalised sensitivities at the best stage count

# %%
for label, models in (("paper model", paper), ("realistic losses", realistic)):
    sens = sensitivities(cfg, models, max_stages=MAX_STAGES)
    print(f"\n{label}: I* = {sens['stages']}, best {sens['quantity']} = {sens['best']}")
    for name, desc, e in sens["rows"][:8]:
        print(f"  {e:+7.3f}  {desc} ({name})")
