"""numerics.batching.map_in_batches: jax.lax.map's results, with the mapped function traced once
whatever the batch size (the grid search and the Monte Carlo map in batches)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.numerics.batching import map_in_batches


def _counted():
    traces = []

    def f(x):
        traces.append(1)  # runs once per trace, not per element
        return {"a": jnp.sin(x["u"]) * jnp.log1p(x["v"]), "b": (x["u"] + 1.0, jnp.sum(x["v"]))}

    return f, traces


def _xs(n):
    return {
        "u": jnp.linspace(0.1, 2.0, n),
        "v": jnp.arange(n * 3, dtype=float).reshape(n, 3) / 7.0,
    }


@pytest.mark.parametrize("n, batch", [(10, 4), (12, 4), (3, 4), (243, 64)])
def test_same_results_as_lax_map_and_one_trace(n, batch):
    f, traces = _counted()
    ours = jax.jit(lambda xs: map_in_batches(f, xs, batch))(_xs(n))
    assert len(traces) == 1
    g, ref_traces = _counted()
    ref = jax.jit(lambda xs: jax.lax.map(g, xs, batch_size=batch))(_xs(n))
    # the check above can fail: lax.map traces twice when the batch leaves a remainder
    assert len(ref_traces) == (2 if n > batch and n % batch else 1)
    la, ta = jax.tree_util.tree_flatten(ours)
    lb, tb = jax.tree_util.tree_flatten(ref)
    assert ta == tb
    for a, b in zip(la, lb, strict=True):
        assert a.shape == b.shape and a.shape[0] == n
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
