"""A second call with new values must reuse the compiled program: every number a user changes is
an array leaf (cells included), only discretisation sizes and mode switches are static."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax._resources import CONFIGS_DIR
from stagedrone_jax.analyses.case import _evaluate_sweep, evaluate_sweep
from stagedrone_jax.analyses.uncertainty import _log_value_and_grad, elasticities
from stagedrone_jax.components.pack import paper_pack_model
from stagedrone_jax.io.builders import build_models, design_from_config
from stagedrone_jax.io.config import load_config

MAX_STAGES = 6


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIGS_DIR / "paper_7kg.toml")


def _variants(models):
    """The same case with other values everywhere a user would change one."""
    yield eqx.tree_at(lambda m: m.vehicle.takeoff_mass_kg, models, jnp.asarray(7.5, float))
    yield eqx.tree_at(lambda m: m.pack, models, paper_pack_model(4))  # other cells and fit
    yield eqx.tree_at(lambda m: m.rotor.radius_m, models, models.rotor.radius_m * 1.1)
    yield eqx.tree_at(lambda m: m.atmosphere.density_kg_m3, models, jnp.asarray(1.1, float))


def test_evaluate_sweep_compiles_once_for_new_values(cfg):
    models = build_models(cfg)
    counts = jnp.asarray([1, 2])
    first = evaluate_sweep(models, 1.0, counts, mode="target", max_stages=MAX_STAGES)
    size = _evaluate_sweep._cache_size()
    results = [first]
    for m in _variants(models):
        results.append(evaluate_sweep(m, 1.0, counts, mode="target", max_stages=MAX_STAGES))
        assert _evaluate_sweep._cache_size() == size, "a new value retraced evaluate_sweep"
    # the check above can fail: a new static size does compile again
    evaluate_sweep(models, 1.0, counts, mode="target", max_stages=MAX_STAGES + 1)
    assert _evaluate_sweep._cache_size() == size + 1
    # and the variants really are other inputs
    masses = [float(r["total_battery_mass_kg"][1]) for r in results]
    assert len(set(masses)) == len(masses)


def test_cells_is_an_array_that_vmaps():
    packs = [paper_pack_model(c) for c in (3, 4, 6)]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *packs)
    volts = jax.vmap(lambda p: p.nominal_voltage_V)(stacked)
    np.testing.assert_allclose(volts, [11.1, 14.8, 22.2], rtol=1e-14)


def test_sensitivities_compile_once_per_stage_count(cfg):
    models = build_models(cfg)
    design, shape = design_from_config(cfg)
    elasticities(models, design, shape, mode="target", target_h=1.0, n_stages=2)
    size = _log_value_and_grad._cache_size()
    heavier = eqx.tree_at(lambda m: m.vehicle.takeoff_mass_kg, models, jnp.asarray(7.5, float))
    v1, _ = elasticities(heavier, design, shape, mode="target", target_h=1.5, n_stages=2)
    assert _log_value_and_grad._cache_size() == size
    assert np.isfinite(float(v1))
