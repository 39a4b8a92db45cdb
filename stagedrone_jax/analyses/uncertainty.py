"""Monte Carlo uncertainty and gradient sensitivities of the staged-battery sizing.

**Monte Carlo** (:func:`monte_carlo`): each sample draws, with a seeded ``jax.random`` key,

* a motor efficiency factor ``1 + motor_efficiency_rel_std * z`` (efficiency clipped at 1). Kim &
  Son (Drones 2025, 9(9), 616, sec. 3) attribute their 7 % post-detachment power gap to
  "variations in motor efficiency - up to 12.2 % depending on operating conditions as shown in
  Figure 7"; ASSUMPTION: that range read as +-2 sigma, so sigma = 12.2 % / 4 = 3.05 %;
* a mass residual for every pack about the pack model (std = the model's residual std, the paper's
  0.034 / 0.038 / 0.056 kg for 3S / 4S / 6S, sec. 2.2), with a configurable correlation between
  the packs of one design (0 = independent packs, 1 = one common offset); a pack never weighs less
  than half its fitted mass;
* an airfoil drag factor ``1 + cd_rel_std * z`` on every drag coefficient (ASSUMPTION 10 %).

The sample is run through the same batched model (power curve per sample, every stage count
vmapped, samples mapped in batches). Output per stage count: the distribution of the total pack
mass (target mode) or of the endurance (max-endurance mode), the fraction of feasible samples, and
the probability that the stage count meets the target endurance.

**Sensitivities** (:func:`sensitivities`): the normalised derivative d ln(best) / d ln(input) of
the best value (least total pack mass in target mode, longest endurance in max-endurance mode) with
respect to every continuous input, by reverse-mode autodiff at the best stage count I* (the best
over a discrete I is piecewise smooth; at fixed I* its derivative is the derivative of the best as
long as I* does not switch). Implicit differentiation carries it through the BEMT and
max-endurance solves.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from stagedrone_jax.numerics.batching import map_in_batches
from stagedrone_jax.numerics.checks import finite_nonnegative, require
from stagedrone_jax.system.design import with_design
from stagedrone_jax.system.models import Models, make_propulsion
from stagedrone_jax.system.staging import check_mode, check_pack, max_endurance_mode, target_mode

__all__ = [
    "DEFAULT_SPREADS",
    "SENSITIVITY_INPUTS",
    "draw_samples",
    "monte_carlo",
    "monte_carlo_arrays",
    "scale_motor_efficiency",
    "elasticities",
    "rank_by_magnitude",
    "elasticity_function",
    "summarize_monte_carlo",
]

#: Default spreads (see the module docstring for their sources).
DEFAULT_SPREADS = {
    "motor_efficiency_rel_std": 0.122 / 4.0,
    "battery_residual_std_kg": None,  # None = the pack model's residual_std_kg
    "battery_residual_correlation": 0.0,
    "cd_rel_std": 0.10,
}


def scale_motor_efficiency(motor, factor, clip: bool = True):
    """The motor with its efficiency multiplied by ``factor`` (clipped at 1 when ``clip``).

    :class:`EfficiencyTable`: eta * factor; :class:`PowerTable`: power / factor. The DC-circuit
    model has no single efficiency to scale (ValueError)."""
    return motor.with_efficiency_factor(factor, clip)


def draw_samples(key, n_samples: int, max_stages: int, spreads: dict, residual_std_kg: float):
    """Sample arrays: ``motor_factor`` (n,), ``cd_factor`` (n,), ``pack_offset_kg`` (n, I_max)."""
    k_m, k_cd, k_common, k_each = jax.random.split(key, 4)
    std = spreads.get("battery_residual_std_kg")
    std = residual_std_kg if std is None else std
    rho = float(spreads.get("battery_residual_correlation", 0.0))
    z_common = jax.random.normal(k_common, (n_samples, 1))
    z_each = jax.random.normal(k_each, (n_samples, max_stages))
    z = math.sqrt(rho) * z_common + math.sqrt(1.0 - rho) * z_each
    return {
        "motor_factor": 1.0
        + spreads.get("motor_efficiency_rel_std", 0.0) * jax.random.normal(k_m, (n_samples,)),
        "cd_factor": jnp.maximum(
            1.0 + spreads.get("cd_rel_std", 0.0) * jax.random.normal(k_cd, (n_samples,)), 0.05
        ),
        "pack_offset_kg": std * z,
    }


def _sample_models(models: Models, motor_factor, cd_factor) -> Models:
    m = models
    if models.motor.has_efficiency:  # a circuit motor has no spread (checked)
        m = eqx.tree_at(lambda t: t.motor, m, scale_motor_efficiency(m.motor, motor_factor))
    return eqx.tree_at(lambda t: t.polar.cd, m, m.polar.cd * cd_factor)


@functools.partial(jax.jit, static_argnames=("mode", "max_stages", "batch_size"))
def monte_carlo_arrays(
    models: Models, samples, target_h, counts, *, mode: str, max_stages: int, batch_size: int = 16
):
    """(value, status) arrays of shape (n_samples, len(counts)) for the given stage counts.

    value: total pack mass [kg] (target mode) or endurance [h] (max-endurance mode). A ``mode``
    other than "target" / "max_endurance" is a ValueError (at trace time); the values are
    checked by :func:`monte_carlo`, before the compiled call."""
    check_mode(mode)

    def one(sample):
        m = _sample_models(models, sample["motor_factor"], sample["cd_factor"])
        prop = make_propulsion(m)
        off = sample["pack_offset_kg"]
        if mode == "target":
            fn = lambda n: target_mode(  # noqa: E731
                target_h, n, m.vehicle, prop, max_stages, off, check=False
            )
        else:
            fn = lambda n: max_endurance_mode(n, m.vehicle, prop, max_stages, 40, off)  # noqa: E731
        return jax.vmap(fn)(counts)

    return map_in_batches(one, samples, batch_size)


def summarize_monte_carlo(values, status, counts, mode: str, target_min: float | None) -> dict:
    """Per-stage-count statistics of Monte Carlo arrays (plain Python / numpy; None = no data).

    Target mode: quantiles of the total pack mass [kg] over all samples; a sample meets the target
    when it is feasible (packs within the budget). Max-endurance mode: quantiles of the endurance
    [min] over the feasible samples; a sample meets the target when it is feasible and reaches
    ``target_min`` (None: no probability is given)."""
    check_mode(mode)
    values = np.asarray(values, float)
    status = np.asarray(status, int)
    feasible = status == 0
    if mode == "target":
        data = np.where(np.isfinite(values), values, np.nan)
        meets = feasible
    else:
        data = np.where(feasible, values * 60.0, np.nan)
        meets = feasible & (data >= target_min) if target_min is not None else None

    def col(fn):
        out = []
        for j in range(data.shape[1]):
            x = data[:, j]
            x = x[np.isfinite(x)]
            out.append(float(fn(x)) if x.size else None)
        return out

    score = np.where(feasible, values if mode != "target" else -values, -np.inf)
    best = np.where(feasible.any(axis=1), np.argmax(score, axis=1), -1)
    hist: dict[str, int] = {}
    for b in best:
        k = "none" if b < 0 else str(int(np.asarray(counts)[b]))
        hist[k] = hist.get(k, 0) + 1
    return {
        "stage_counts": [int(c) for c in np.asarray(counts)],
        "quantity": "total_battery_mass_kg" if mode == "target" else "endurance_min",
        "mean": col(np.mean),
        "std": col(np.std),
        "p05": col(lambda x: np.percentile(x, 5)),
        "p50": col(np.median),
        "p95": col(lambda x: np.percentile(x, 95)),
        "feasible_fraction": feasible.mean(axis=0).tolist(),
        "p_meets_target": None if meets is None else meets.mean(axis=0).tolist(),
        "target_endurance_min": target_min,
        "best_stage_histogram": dict(sorted(hist.items(), key=lambda kv: (kv[0] == "none", kv))),
    }


def monte_carlo(
    models: Models,
    *,
    mode: str,
    target_h: float,
    max_stages: int,
    n_samples: int,
    seed: int = 0,
    spreads: dict | None = None,
    counts: Sequence[int] | None = None,
    target_min: float | None = None,
    batch_size: int = 16,
    runner=None,
) -> dict:
    """Run and summarise a Monte Carlo (see the module docstring); JSON-ready dict.

    ``runner``: how the compiled program is called, as for
    :func:`stagedrone_jax.analyses.case.evaluate_sweep` (default: directly).

    ``counts`` defaults to every I = 1..max_stages; ``target_min`` to ``target_h`` in minutes in
    target mode. ValueError for a ``mode`` other than "target" / "max_endurance", a ``target_h``
    that is not finite and >= 0 (target mode) or a pack model that cannot describe real packs."""
    check_mode(mode)
    if mode == "target":
        require(target_h, finite_nonnegative, "target_h", "must be finite and >= 0 h")
    check_pack(models.pack)
    spreads = {**DEFAULT_SPREADS, **(spreads or {})}
    if n_samples < 1:
        raise ValueError(f"n_samples = {n_samples}: must be >= 1")
    if spreads["motor_efficiency_rel_std"] > 0.0 and not models.motor.has_efficiency:
        scale_motor_efficiency(models.motor, 1.0)  # raises the explanatory ValueError
    counts = np.arange(1, max_stages + 1) if counts is None else np.asarray(counts)
    samples = draw_samples(
        jax.random.PRNGKey(seed),
        n_samples,
        max_stages,
        spreads,
        float(models.pack.residual_std_kg),
    )
    args = (models, samples, jnp.asarray(target_h, float), jnp.asarray(counts))
    static = dict(mode=mode, max_stages=max_stages, batch_size=min(batch_size, n_samples))
    if runner is None:
        values, status = monte_carlo_arrays(*args, **static)
    else:
        values, status = runner("monte_carlo_arrays", monte_carlo_arrays, args, static)
    if mode == "target" and target_min is None:
        target_min = float(target_h) * 60.0
    out = summarize_monte_carlo(values, status, counts, mode, target_min)
    out.update(
        samples=n_samples,
        seed=seed,
        spreads={
            **spreads,
            "battery_residual_std_kg": spreads["battery_residual_std_kg"]
            if spreads["battery_residual_std_kg"] is not None
            else float(models.pack.residual_std_kg),
        },
    )
    return out


# ------------------------------------------------------------------------------------------
# Sensitivities
# ------------------------------------------------------------------------------------------

#: Inputs of the sensitivity table: name -> what is scaled.
SENSITIVITY_INPUTS = {
    "takeoff_mass_kg": "take-off mass (battery budget fixed: the extra is dry mass)",
    "battery_budget_kg": "battery budget",
    "target_endurance": "target endurance (target mode)",
    "radius_m": "rotor radius",
    "solidity": "rotor solidity",
    "twist_deg": "linear twist",
    "pitch_075_deg": "pitch at 0.75 R",
    "motor_efficiency": "motor efficiency",
    "airfoil_cd": "airfoil drag coefficients",
    "air_density": "air density",
    "pack_a": "pack model a (quadratic)",
    "pack_b": "pack model b (linear)",
    "pack_c": "pack model c (per-pack overhead)",
    "cell_voltage_V": "cell voltage",
    "esc_efficiency": "ESC efficiency",
    "hotel_power_W": "hotel power",
    "pack_hardware_kg": "per-pack release + parachute mass",
    "rack_mass_kg": "rack mass",
    "cell_specific_resistance": "cell resistance (capacity-scaled)",
}


def _apply_scales(models: Models, design, shape, s: dict) -> tuple[Models, object]:
    one = jnp.asarray(1.0)

    def g(name):
        return s.get(name, one)

    m = models
    v = m.vehicle
    m = eqx.tree_at(
        lambda t: (t.vehicle.takeoff_mass_kg, t.vehicle.battery_budget_kg),
        m,
        (v.takeoff_mass_kg * g("takeoff_mass_kg"), v.battery_budget_kg * g("battery_budget_kg")),
    )
    if design is not None:
        d = type(design)(
            radius_m=design.radius_m * g("radius_m"),
            solidity=design.solidity * g("solidity"),
            twist_deg=design.twist_deg * g("twist_deg"),
            pitch_075_deg=design.pitch_075_deg * g("pitch_075_deg"),
        )
        m = with_design(m, d, shape)
    m = eqx.tree_at(
        lambda t: t.motor, m, scale_motor_efficiency(m.motor, g("motor_efficiency"), clip=False)
    )
    m = eqx.tree_at(lambda t: t.polar.cd, m, m.polar.cd * g("airfoil_cd"))
    m = eqx.tree_at(
        lambda t: t.atmosphere.density_kg_m3, m, m.atmosphere.density_kg_m3 * g("air_density")
    )
    p = m.pack
    m = eqx.tree_at(
        lambda t: (t.pack.a_kg_per_mAh2, t.pack.b_kg_per_mAh, t.pack.c_kg, t.pack.cell_voltage_V),
        m,
        (
            p.a_kg_per_mAh2 * g("pack_a"),
            p.b_kg_per_mAh * g("pack_b"),
            p.c_kg * g("pack_c"),
            p.cell_voltage_V * g("cell_voltage_V"),
        ),
    )
    lo = m.losses
    m = eqx.tree_at(
        lambda t: (
            t.losses.esc_efficiency,
            t.losses.hotel_power_W,
            t.losses.release_mass_kg,
            t.losses.parachute_mass_kg,
            t.losses.rack_mass_kg,
            t.losses.cell_specific_resistance_ohm_Ah,
        ),
        m,
        (
            lo.esc_efficiency * g("esc_efficiency"),
            lo.hotel_power_W * g("hotel_power_W"),
            lo.release_mass_kg * g("pack_hardware_kg"),
            lo.parachute_mass_kg * g("pack_hardware_kg"),
            lo.rack_mass_kg * g("rack_mass_kg"),
            lo.cell_specific_resistance_ohm_Ah * g("cell_specific_resistance"),
        ),
    )
    return m, g("target_endurance")


def _inputs_for(models: Models, design, mode: str) -> list[str]:
    check_mode(mode)
    names = []
    lo = models.losses
    skip_zero = {
        "hotel_power_W": float(lo.hotel_power_W),
        "pack_hardware_kg": float(lo.pack_hardware_kg),
        "rack_mass_kg": float(lo.rack_mass_kg),
        "cell_specific_resistance": float(lo.cell_specific_resistance_ohm_Ah),
        "pack_a": float(models.pack.a_kg_per_mAh2),
        "pack_c": float(models.pack.c_kg),
    }
    for name in SENSITIVITY_INPUTS:
        if name == "target_endurance" and mode != "target":
            continue
        if name in ("radius_m", "solidity", "twist_deg", "pitch_075_deg") and design is None:
            continue
        if name == "motor_efficiency" and not models.motor.has_efficiency:
            continue
        if skip_zero.get(name, 1.0) == 0.0:
            continue
        names.append(name)
    return names


def elasticity_function(
    models: Models, design, shape, *, mode: str, target_h, n_stages: int, names=None
):
    """``(f, names)``: ``f(scales)`` = ln(value) of ``n_stages`` uniform stages, with every input
    multiplied by its scale (all 1 = nominal); ``jax.grad(f)`` at ones gives the elasticities."""
    check_mode(mode)
    names = _inputs_for(models, design, mode) if names is None else list(names)

    def f(scales):
        m, s_target = _apply_scales(models, design, shape, scales)
        prop = make_propulsion(m)
        if mode == "target":
            total, _ = target_mode(
                target_h * s_target, n_stages, m.vehicle, prop, n_stages, check=False
            )
            return jnp.log(total)
        e_h, _ = max_endurance_mode(n_stages, m.vehicle, prop, n_stages)
        return jnp.log(e_h)

    return f, names


def rank_by_magnitude(rows: list[tuple]) -> list[tuple]:
    """``rows`` (name, description, elasticity) sorted by |elasticity|, largest first, compared
    to 9 significant digits with ties in input order: several inputs enter the same product
    (motor and ESC efficiency, cell voltage, endurance) and have equal elasticities, which
    rounding-level changes to the model would otherwise reorder in the report."""
    return sorted(rows, key=lambda row: -float(f"{abs(row[2]):.9g}"))


@functools.partial(jax.jit, static_argnames=("mode", "n_stages"))
def _log_value_and_grad(models, design, shape, scales, target_h, *, mode: str, n_stages: int):
    # the inputs are the keys of ``scales``: part of its tree structure, known while tracing
    f, _ = elasticity_function(
        models, design, shape, mode=mode, target_h=target_h, n_stages=n_stages, names=scales
    )
    return jax.value_and_grad(f)(scales)


def elasticities(models: Models, design, shape, *, mode: str, target_h, n_stages: int):
    """(ln value, {input: elasticity}) of ``n_stages`` uniform stages (one compiled program per
    mode and stage count; the inputs that apply are chosen by :func:`elasticity_function`)."""
    names = _inputs_for(models, design, mode)
    scales = {k: jnp.asarray(1.0) for k in names}
    value, grads = _log_value_and_grad(
        models, design, shape, scales, target_h, mode=mode, n_stages=n_stages
    )
    return value, {k: grads[k] for k in names}  # in input order (a pytree dict comes back sorted)
