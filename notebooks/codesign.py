# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Co-designing the propeller and the battery stages, with exact gradients
#
# Kim & Son (*Drones* 2025, 9(9), 616, https://doi.org/10.3390/drones9090616) sweep the number
# of battery stages for **one** hand-picked propeller and split the endurance **evenly** between
# the packs ("to isolate effects", paper eq 3). This notebook goes one step further with
# `stagedrone_jax.analyses.codesign`, on the paper's 7 kg quadrotor (`configs/paper_7kg.toml`):
#
# 1. the case, its baseline (the paper's) propeller and the constraints a designer imposes;
# 2. exact gradients of the objectives with respect to radius, solidity, twist, pitch, the
#    battery budget and the per-stage allocation, one set checked against central finite
#    differences;
# 3. the batched optimisation: every stage count at once, several starting points each (optax
#    Adam on a penalised objective, vmapped over lanes = stage count x start);
# 4. the constraints of the optimum, and which are active;
# 5. the proof: a dense grid search of the same space, with the model-evaluation counts;
# 6. free allocation vs the paper's uniform split;
# 7. the optimised propeller vs the paper's;
# 8. the same from the command line (`stagedrone optimize`), confirmed by `stagedrone sweep` on
#    the written `optimized.toml`.
#
# Every number printed below is computed by the code above it. Run it top to bottom with
# `python notebooks/codesign.py`, or open it in Jupyter
# (`jupytext --to notebook notebooks/codesign.py`). With `STAGEDRONE_NOTEBOOK_SMALL=1` it runs at
# a small size (coarse blade, 6 stage counts, few optimiser steps, a 3-point grid; see the next
# cell); the test suite runs it that way. Figures and command outputs go to
# `STAGEDRONE_NOTEBOOK_OUT` (default: a fresh temporary folder), never into the repository.

# %%
import dataclasses
import json
import os
import pathlib
import tempfile

import jax

jax.config.update("jax_enable_x64", True)

from stagedrone_jax.io.compile_cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()  # compiled programs are reused by the next run (folder: see docs)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

if "MPLBACKEND" not in os.environ:
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stagedrone_jax.analyses import codesign as cd  # noqa: E402
from stagedrone_jax.app import optimize as optimize_app  # noqa: E402
from stagedrone_jax.app.reproduce import CONFIG_DIR  # noqa: E402
from stagedrone_jax.cli import main as stagedrone  # noqa: E402
from stagedrone_jax.io.config import config_to_toml, load_config  # noqa: E402
from stagedrone_jax.io.problem_builders import problem_from_config  # noqa: E402
from stagedrone_jax.system.design import PropDesign, rotor_of  # noqa: E402

SMALL = os.environ.get("STAGEDRONE_NOTEBOOK_SMALL", "") not in ("", "0")
OUT = pathlib.Path(
    os.environ.get("STAGEDRONE_NOTEBOOK_OUT") or tempfile.mkdtemp(prefix="stagedrone_nb_")
)
OUT.mkdir(parents=True, exist_ok=True)

cfg = load_config(CONFIG_DIR / "paper_7kg.toml")
if SMALL:
    # Small run: 8 blade stations (24 in the config), stage counts 1..6, 2 starts per stage
    # count, 60 Adam steps (with a larger step size), a 3-point-per-variable grid. With at most
    # 6 stages the paper's propeller cannot meet the paper's 150 min on its battery budget (the
    # full run's baseline table shows how many stages that takes), so the small run asks for
    # 120 min instead.
    TARGET_MIN = 120.0
    SIZES = dict(
        max_stages=6,
        n_starts=2,
        n_steps=60,
        learning_rate=0.08,
        checkpoint_every=10,
        grid_points=3,
    )
    N_STATIONS = 8
else:
    TARGET_MIN = cfg.mission.target_endurance_min  # the paper's 150 min
    SIZES = dict(max_stages=16, n_starts=3, n_steps=200, checkpoint_every=10, grid_points=5)
    N_STATIONS = cfg.rotor.n_stations
cfg = dataclasses.replace(
    cfg,
    rotor=dataclasses.replace(cfg.rotor, n_stations=N_STATIONS),
    mission=dataclasses.replace(
        cfg.mission, target_endurance_min=TARGET_MIN, max_stages=20, plot_stages=(1, 2)
    ),
    optimize=dataclasses.replace(cfg.optimize, **SIZES),
)
print(f"small run: {SMALL}; outputs -> {OUT}")
print(f"[optimize] settings: {dataclasses.asdict(cfg.optimize)}")


def save(fig, name):
    path = OUT / name
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    print(f"saved {path}")


def kg(entry):
    """Total pack mass [kg] of a feasible entry, else None."""
    return entry["total_battery_mass_kg"] if entry["feasible"] else None


def fmt(x, spec=".4f"):
    return "-" if x is None else format(x, spec)


# %% [markdown]
# ## 1. The case, the paper's propeller and the constraints
#
# Paper sec. 3.1: a 7 kg quadrotor with 75 % of its take-off mass in batteries (a 5.25 kg
# budget), R = 0.30 m, solidity 0.07, 25 deg linear twist; the pitch, blade count and root
# cut-out are assumptions of our config (marked there). `problem_from_config` turns the config
# and its `[optimize]` section into a `CodesignProblem`: the models, the blade details that are
# *not* designed (blade count, root cut-out, taper), the design box, and the limits. The frame
# limit on the radius defaults to the paper's radius, so the optimiser may shrink the rotor but
# not grow it.
#
# The objective in target mode is the total pack mass needed for the target endurance (less is
# better; it must also fit the budget). The baseline is the paper's propeller with the uniform
# split, for every stage count, judged by exactly the same constraints.

# %%
problem = problem_from_config(cfg)
I_MAX = problem.max_stages
COUNTS = np.arange(1, I_MAX + 1)
veh = problem.models.vehicle
print(
    f"take-off {float(veh.takeoff_mass_kg):g} kg, dry {float(veh.dry_mass_kg):g} kg, "
    f"budget {float(veh.battery_budget_kg):g} kg, target {float(problem.target_h) * 60:g} min"
)
print(f"{'variable':<14} {'paper':>8} {'lower':>8} {'upper':>8}")
base_vec = np.asarray(cd.design_vector(problem.baseline))
motor = problem.models.motor
for i, name in enumerate(cd.DESIGN_NAMES):
    lo, hi = float(problem.lower[i]), float(problem.upper[i])
    print(f"{name:<14} {base_vec[i]:>8.4g} {lo:>8.4g} {hi:>8.4g}")
print(
    f"limits: tip Mach <= {float(problem.max_tip_mach):g}, C_T/sigma <= "
    f"{float(veh.stall_ct_over_sigma):g}, motor current <= {float(motor.max_current_A):g} A, "
    f"power <= {float(motor.max_power_W):g} W, thrust <= {float(motor.max_thrust_N):g} N "
    "(inf = no limit set), pack capacity in "
    f"{np.asarray(problem.models.pack.capacity_range_mAh).round(0).tolist()} mAh"
)

uniform = np.zeros((I_MAX, I_MAX))  # zero logits = the paper's uniform split (eq 3)
baseline, b_best = optimize_app.phase_entries(
    problem, np.tile(base_vec, (I_MAX, 1)), uniform, COUNTS
)
print(f"\n{'I':>3} {'packs [kg]':>10}  {'feasible':<8} reason / active constraints")
for e in baseline:
    why = e["status_reason"] or ", ".join(e["active_constraints"])
    print(f"{e['stages']:>3} {e['total_battery_mass_kg']:>10.4f}  {e['feasible']!s:<8} {why}")
assert b_best >= 0, "the paper's propeller should meet the target at some stage count"
BASE = baseline[b_best]
print(f"baseline best: I = {BASE['stages']}, {BASE['total_battery_mass_kg']:.4f} kg of packs")

# %% [markdown]
# ## 2. Exact gradients, checked against finite differences
#
# The three objectives are plain pure functions of the design, the budget and the allocation
# logits (durations = target x `softmax(logits)` over the I active stages):
#
# - `battery_mass_at_target`: total pack mass [kg] for the target endurance;
# - `endurance_at_budget`: the longest endurance [h] whose packs weigh exactly the budget (a
#   bracketed root on the endurance, differentiated implicitly);
# - `takeoff_mass_for_target`: the self-consistent take-off mass [kg] for the fixed dry mass (the
#   lower root of W = dry + packs(W), differentiated implicitly through `lax.custom_root`).
#
# Every converged inner solve (element inflow, the RPM for a thrust, the endurance root, the
# weight fixed point) is differentiated by the implicit function theorem, not by unrolling
# iterations. Below: the gradient at the paper's propeller, the baseline's best stage count and
# a non-uniform split, by reverse-mode AD, against float64 central differences of the same
# function (one compiled, vmapped value-and-gradient call evaluates the whole stencil). The small
# run checks the pack mass at the target (the objective of this case); the full run checks all
# three (`tests/test_codesign.py` checks all three in every test run). The take-off mass keeps
# the dry mass fixed, so it has no budget input (its budget derivative is 0).

# %%
N_GRAD = BASE["stages"]
Z0 = jnp.zeros(I_MAX).at[:N_GRAD].set(jnp.linspace(0.2, -0.2, N_GRAD))  # a non-uniform split
P0 = jnp.concatenate([cd.design_vector(problem.baseline), veh.battery_budget_kg[None], Z0])
P_NAMES = [*cd.DESIGN_NAMES, "budget_kg", *(f"logit_{k + 1}" for k in range(I_MAX))]
M, S, T_H = problem.models, problem.shape, problem.target_h


def _args(p):
    return PropDesign(p[0], p[1], p[2], p[3]), p[4], p[5:]  # design, budget [kg], logits


def packs_kg(p):
    d, budget, z = _args(p)
    return cd.battery_mass_at_target(M, S, d, z, N_GRAD, T_H, budget)


def endurance_h(p):
    d, budget, z = _args(p)
    return cd.endurance_at_budget(M, S, d, z, N_GRAD, budget)


def takeoff_kg(p):
    d, _, z = _args(p)
    return cd.takeoff_mass_for_target(M, S, d, z, N_GRAD, T_H)[0]


OBJECTIVES = [packs_kg] if SMALL else [packs_kg, endurance_h, takeoff_kg]
steps = 1e-5 * jnp.maximum(jnp.abs(P0), 1.0)
stencil = jnp.concatenate([P0[None], P0 + jnp.diag(steps), P0 - jnp.diag(steps)])
n_p, n_used = P0.size, 5 + N_GRAD  # logits beyond the stage count are unused
worst = 0.0
for f in OBJECTIVES:
    vals, grads = (np.asarray(a) for a in jax.jit(jax.vmap(jax.value_and_grad(f)))(stencil))
    ad = grads[0]  # the gradient at p0
    fd = (vals[1 : n_p + 1] - vals[n_p + 1 :]) / (2 * np.asarray(steps))
    scale = np.abs(fd[:n_used]).max()
    err = np.abs(ad - fd) / np.maximum(np.abs(fd), 1e-6 * scale)
    worst = max(worst, float(err[:n_used].max()))
    print(f"\n{f.__name__} at p0 = {vals[0]:.6g}")
    print(f"{'variable':<14} {'AD':>14} {'central FD':>14} {'rel. diff':>10}")
    for j in range(n_used):
        print(f"{P_NAMES[j]:<14} {ad[j]:>14.7g} {fd[j]:>14.7g} {err[j]:>10.1e}")
    assert np.all(np.isfinite(ad)) and np.all(ad[n_used:] == 0.0)  # unused stages: no gradient
    if f is packs_kg:
        GRAD, MASS0 = ad, float(vals[0])
print(f"\nlargest relative AD-vs-FD difference: {worst:.1e}")
assert worst < 1e-3

# %% [markdown]
# Read as elasticities (d ln packs / d ln x), the gradient tells the designer which way to move
# and how much each variable matters. A logit's gradient says which stage should get more of the
# endurance: the split is not optimal wherever they differ.

# %%
for j, name in enumerate(P_NAMES[:5]):
    print(f"d ln(packs) / d ln({name:<13}) = {GRAD[j] * float(P0[j]) / MASS0:+.4f}")
print("d packs / d logit:", np.round(GRAD[5 : 5 + N_GRAD], 5).tolist(), "kg")

# %% [markdown]
# ## 3. The batched optimisation: every stage count at once
#
# One lane per (stage count I, starting point): the first start is the paper's propeller, the
# others are random points in the box; every lane starts from the uniform split. Each step
# evaluates value and gradient of an augmented Lagrangian (objective + multiplier and penalty
# terms of the constraints) for all lanes in one vmapped, compiled call; the multipliers are
# updated every few steps, the penalty is raised only where the violation stalls, and the
# design is kept inside its box by projection. A lane's result is the best *strictly feasible*
# iterate it visited (the same feasibility test as the grid search below).

# %%
o = cfg.optimize
settings = cd.OptimizerSettings(
    n_starts=o.n_starts,
    n_steps=o.n_steps,
    learning_rate=o.learning_rate,
    seed=o.seed,
    chunk=o.checkpoint_every,
)
res = cd.optimize(problem, settings)
lanes = np.asarray(res.n_lane)
print(f"{len(lanes)} lanes ({I_MAX} stage counts x {settings.n_starts} starts), {o.n_steps} steps")
best_obj = np.asarray(res.best_obj)
print(f"{'I':>3}" + "".join(f"{f'start {s}':>11}" for s in range(settings.n_starts)) + "  [kg]")
for k in COUNTS:
    row = [optimize_app.natural_objective(problem, v) for v in best_obj[lanes == k]]
    print(f"{k:>3}" + "".join(f"{v:>11.4f}" if np.isfinite(v) else f"{'-':>11}" for v in row))

design_vecs, logits = optimize_app.per_stage_best(problem, res)
codesign, c_best = optimize_app.phase_entries(problem, design_vecs, logits, COUNTS)
assert c_best >= 0
OPT = codesign[c_best]
print(f"co-design best: I = {OPT['stages']}, {OPT['total_battery_mass_kg']:.4f} kg of packs")

hist = np.vectorize(lambda v: optimize_app.natural_objective(problem, v))(res.history_obj)
fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
for j in range(hist.shape[1]):
    c = plt.cm.viridis((lanes[j] - 1) / max(I_MAX - 1, 1))
    ax1.plot(hist[:, j], color=c, lw=0.9, alpha=0.8)
    ax2.semilogy(np.maximum(res.history_violation[:, j], 1e-8), color=c, lw=0.9, alpha=0.8)
ax1.axhline(BASE["total_battery_mass_kg"], color="k", ls="--", lw=1, label="baseline best")
ax1.axhline(float(veh.battery_budget_kg), color="C3", ls=":", lw=1, label="budget")
top = 1.15 * max(float(veh.battery_budget_kg), BASE["total_battery_mass_kg"])
ax1.set_ylim(0.95 * np.nanmin(hist), top)  # lanes that never fit the budget run off the top
ax1.set(ylabel="total pack mass [kg]", title="every lane (colour = stage count I)")
ax1.legend(fontsize=8)
ax2.set(xlabel="optimizer step", ylabel="largest constraint violation\n(0 drawn at 1e-8)")
for ax in (ax1, ax2):
    ax.grid(alpha=0.3, which="both")
save(fig, "codesign_convergence.png")

# %% [markdown]
# ## 4. The constraints at the optimum, and which are active
#
# Each constraint is normalised as g = value / limit - 1 (g <= 0 holds); one counts as active
# within 0.1 % of its limit. A design variable at an end of its box is reported too: a radius at
# its upper bound means the frame limit binds.

# %%
print(f"co-design, I = {OPT['stages']}:")
print(f"{'constraint':<18} {'value':>10} {'limit':>10} {'g':>10}  active")
for name, c in OPT["constraints"].items():
    flag = "ACTIVE" if c["active"] else ""
    value, limit = fmt(c["value"], ".4g"), fmt(c["limit"], ".4g")  # no limit set: "-"
    print(f"{name:<18} {value:>10} {limit:>10} {c['g']:>10.2e}  {flag}")
assert not any(c["violated"] for c in OPT["constraints"].values())
print("design variables at a bound:", {k: v for k, v in OPT["design_at_bound"].items() if v})
opt_vec = np.asarray([OPT["design"][k] for k in cd.DESIGN_NAMES])
frac = (opt_vec - np.asarray(problem.lower)) / np.asarray(problem.upper - problem.lower)
print("position in the box (0 = lower, 1 = upper):")
for name, x in zip(cd.DESIGN_NAMES, frac, strict=True):
    print(f"  {name:<14} {x:.3f}")
print("baseline active constraints:", BASE["active_constraints"])

# %% [markdown]
# ## 5. Proof: a dense grid search of the same space
#
# `grid_search` evaluates the same model with the same constraints and feasibility test on a
# grid: `grid_points` levels per design variable, every stage count, and for I <= 3 the whole
# allocation simplex at resolution 1/8 (the uniform split only beyond; a dense simplex over
# many stages is out of reach, which is the point of gradients). The grid builds one BEMT power
# curve per design and reuses it for every allocation. The optimiser must be at least as good
# as the best grid point.

# %%
grid = cd.grid_search(problem, o.grid_points, alloc_resolution=o.grid_alloc_resolution)
grid_kg = optimize_app.natural_objective(problem, grid["objective"])
print(
    f"grid: {o.grid_points}^4 = {grid['n_power_curves']} designs x "
    f"{grid['n_evaluations'] // grid['n_power_curves']} allocations = {grid['n_evaluations']} "
    "model evaluations"
)
print(f"optimizer: {res.n_evaluations} value-and-gradient evaluations ({len(lanes)} lanes)")
print(
    f"grid best: I = {grid['n_stages']}, {grid_kg:.4f} kg; "
    f"optimizer: I = {OPT['stages']}, {OPT['total_battery_mass_kg']:.4f} kg"
)
gap_pct = (OPT["total_battery_mass_kg"] - grid_kg) / grid_kg * 100
print(
    f"optimizer vs grid: {gap_pct:+.3f} % "
    f"({'meets or beats' if gap_pct <= 0 else 'WORSE THAN'} the grid)"
)
table = np.asarray(grid["objective_table"])
alloc_n = np.asarray(grid["alloc_n_stages"])
print(f"\n{'I':>3} {'grid [kg]':>10} {'optimizer [kg]':>15}")
for k in COUNTS:
    g = optimize_app.natural_objective(problem, table[:, alloc_n == k].min())
    print(f"{k:>3} {fmt(None if np.isnan(g) else g):>10} {fmt(kg(codesign[k - 1])):>15}")

per_design = table.min(axis=1)
ok = np.isfinite(per_design)
fig, ax = plt.subplots(figsize=(6.5, 4))
sc = ax.scatter(
    grid["designs"][ok, 0],
    [optimize_app.natural_objective(problem, v) for v in per_design[ok]],
    c=grid["designs"][ok, 1],
    cmap="plasma",
    s=18,
)
fig.colorbar(sc, label="solidity [-]")
ax.plot(OPT["design"]["radius_m"], OPT["total_battery_mass_kg"], "k*", ms=14, label="optimizer")
ax.plot(base_vec[0], BASE["total_battery_mass_kg"], "C3s", label="paper propeller")
ax.set(xlabel="radius [m]", ylabel="total pack mass [kg]", title="feasible grid designs")
ax.grid(alpha=0.3)
ax.legend(fontsize=8)
save(fig, "codesign_grid.png")

# %% [markdown]
# ## 6. Free allocation vs the paper's uniform split
#
# The paper gives every stage the same duration. Keeping the paper's propeller and optimising
# only the split (`fixed_design=True`) isolates what the allocation alone is worth; the
# co-design then adds the propeller on top.

# %%
res_alloc = cd.optimize(problem, settings, fixed_design=True)
dv_a, z_a = optimize_app.per_stage_best(problem, res_alloc)
free, f_best = optimize_app.phase_entries(problem, dv_a, z_a, COUNTS)
print(f"{'I':>3} {'uniform [kg]':>13} {'free [kg]':>10} {'co-design [kg]':>15}")
for b, f, c in zip(baseline, free, codesign, strict=True):
    print(f"{b['stages']:>3} {fmt(kg(b)):>13} {fmt(kg(f)):>10} {fmt(kg(c)):>15}")
FREE = free[f_best] if f_best >= 0 else None
if FREE is not None:
    gain_alloc = (BASE["total_battery_mass_kg"] - FREE["total_battery_mass_kg"]) / BASE[
        "total_battery_mass_kg"
    ]
    gain_prop = (FREE["total_battery_mass_kg"] - OPT["total_battery_mass_kg"]) / FREE[
        "total_battery_mass_kg"
    ]
    print(f"free allocation saves {gain_alloc * 100:.2f} % of pack mass over the uniform split")
    print(f"the co-designed propeller saves a further {gain_prop * 100:.2f} %")

show = [("uniform, paper prop", BASE), ("co-design", OPT)]
if FREE is not None:
    show.insert(1, ("free split, paper prop", FREE))
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8))
width = 0.8 / len(show)
for i, (label, e) in enumerate(show):
    x = np.arange(1, e["stages"] + 1) + (i - (len(show) - 1) / 2) * width
    ax1.bar(x, e["durations_min"], width, label=f"{label} (I = {e['stages']})")
    ax2.bar(x, e["pack_mass_kg"], width, label=label)
ax1.set(xlabel="stage (pack dropped at its end)", ylabel="stage duration [min]")
ax2.set(xlabel="stage", ylabel="pack mass [kg]")
ax1.legend(fontsize=8)
for ax in (ax1, ax2):
    ax.grid(alpha=0.3, axis="y")
fig.suptitle("Stage durations and pack masses: uniform vs free allocation")
save(fig, "codesign_allocation.png")
for _, e in show:
    assert abs(sum(e["durations_min"]) - TARGET_MIN) < 1e-6  # every split flies the target

# %% [markdown]
# ## 7. The optimised propeller vs the paper's
#
# The blade is linear in chord (taper fixed) and in pitch (the twist is root-to-tip washout);
# the plots show chord and pitch along the blade of both propellers, at their own radius.

# %%
print(f"{'':<18} {'paper':>9} {'co-design':>10}")
for i, name in enumerate(cd.DESIGN_NAMES):
    print(f"{name:<18} {base_vec[i]:>9.4g} {opt_vec[i]:>10.4g}")
for name, key in (("tip Mach", "tip_mach"), ("C_T/sigma", "blade_loading")):
    print(
        f"{name:<18} {BASE['constraints'][key]['value']:>9.4g} "
        f"{OPT['constraints'][key]['value']:>10.4g}"
    )
print(f"{'stages':<18} {BASE['stages']:>9} {OPT['stages']:>10}")
print(
    f"{'packs [kg]':<18} {BASE['total_battery_mass_kg']:>9.4f} "
    f"{OPT['total_battery_mass_kg']:>10.4f}"
)

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8))
for label, vec, c in (("paper", base_vec, "C3"), ("co-design", opt_vec, "C0")):
    rot = rotor_of(cd.design_of(jnp.asarray(vec)), problem.shape)
    r_m = np.asarray(rot.r_R) * vec[0]
    ax1.plot(r_m, np.asarray(rot.chord_R) * vec[0] * 1000, "o-", color=c, ms=3, label=label)
    ax2.plot(r_m, np.rad2deg(np.asarray(rot.theta_rad)), "o-", color=c, ms=3, label=label)
ax1.set(xlabel="radius r [m]", ylabel="chord [mm]", title="chord")
ax2.set(xlabel="radius r [m]", ylabel="geometric pitch [deg]", title="pitch")
for ax in (ax1, ax2):
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
fig.suptitle(f"Paper propeller vs co-designed propeller ({cfg.case.name})")
save(fig, "codesign_propeller.png")

# %% [markdown]
# ## 8. The same from the command line
#
# Everything above, in one command (settings from the config's `[optimize]` section; a progress
# bar shows the objective and the constraint violation; a checkpoint is written atomically every
# `checkpoint_every` steps, and `--resume` continues an interrupted run):
#
# ```bash
# stagedrone optimize configs/paper_7kg.toml --out opt
# stagedrone sweep opt/optimized.toml --out opt/sweep
# ```
#
# It writes `optimize.json` (`baseline`, `free_allocation`, `optimized`, `grid_best`, evaluation
# counts, gains), `convergence.png` and `optimized.toml`: the config with the optimised propeller
# and the optimised stage durations (`mission.durations_min`), which `stagedrone sweep` evaluates
# independently. We run both here on the notebook's config, in-process (`stagedrone_jax.cli.main`
# is the `stagedrone` entry point), so the compiled functions above are reused.

# %%
case_toml = OUT / "codesign_case.toml"
case_toml.write_text(config_to_toml(cfg))
opt_dir = OUT / "optimize"
rc = stagedrone(["optimize", str(case_toml), "--out", str(opt_dir), "--force", "--no-progress"])
assert rc == 0
doc = json.loads((opt_dir / "optimize.json").read_text())
print(json.dumps(doc["evaluations"], indent=1))
print("gains [%]:", doc["gains_pct"])
# the command computed exactly what the walk-through did
assert doc["optimized"]["stages"] == OPT["stages"]
assert np.isclose(doc["optimized"]["total_battery_mass_kg"], OPT["total_battery_mass_kg"], 1e-9)
assert np.isclose(doc["grid_best"]["total_battery_mass_kg"], grid_kg, 1e-6)

# %%
sweep_dir = OUT / "sweep"
rc = stagedrone(["sweep", str(opt_dir / "optimized.toml"), "--out", str(sweep_dir), "--force"])
assert rc == 0
sweep = json.loads((sweep_dir / "sweep.json").read_text())
confirmed = sweep["total_battery_mass_kg"][0]
print(
    f"stagedrone sweep on optimized.toml: I = {sweep['stage_counts'][0]}, {confirmed:.6f} kg, "
    f"feasible {sweep['feasible'][0]}; optimize.json: "
    f"{doc['optimized']['total_battery_mass_kg']:.6f} kg"
)
assert sweep["feasible"] == [True] and sweep["stage_counts"] == [doc["optimized"]["stages"]]
assert np.isclose(confirmed, doc["optimized"]["total_battery_mass_kg"], rtol=2e-6)

# %% [markdown]
# ## What this shows, and its limits
#
# - The gradients are exact (they match central differences to the printed precision); what one
#   costs relative to one forward evaluation is measured by `benchmarks/grad_cost.py`. The
#   evaluation counts above compare the optimiser's value-and-gradient calls with the grid's
#   model evaluations for the same space.
# - The small run (`STAGEDRONE_NOTEBOOK_SMALL=1`) takes few steps; the printed comparison with
#   the grid says honestly whether that was enough. At full size (150 min, 16 stage counts, 200
#   steps, a 5-point grid) the same cells give the case of `REPRODUCTION.md`'s co-design table.
# - The model is the paper's hover model: no forward flight, no blade mass, structural or noise
#   limits, and a constant motor efficiency (calibrated once to the paper's single-battery
#   endurance) that does not penalise the high torque of a slow, wide-chord rotor. Watch the
#   design's position in its box (section 4): a variable pushed to an edge means the box, not
#   the physics, sets the answer. A co-designed propeller is only as good as those models and
#   the constraints imposed; add motor limits (`[motor]` max current / power / thrust) or
#   narrow `[optimize]` ranges to encode what the hardware allows.
