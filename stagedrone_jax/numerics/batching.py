"""A function mapped over a leading axis in batches of a fixed size, traced once.

``jax.lax.map(f, xs, batch_size=b)`` runs the full batches as a scan over ``vmap(f)`` and the
``n mod b`` elements left over as a second ``vmap(f)``: when ``b`` does not divide ``n``, ``f`` is
traced twice and XLA compiles both copies. :func:`map_in_batches` pads the axis with copies of
the first element instead, so one copy serves every batch (at the cost of evaluating the padding),
and returns the first ``n`` results.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def map_in_batches(f, xs, batch_size: int):
    """``jax.lax.map(f, xs, batch_size=batch_size)`` with ``f`` traced once: the leading axis of
    every leaf of ``xs`` (all the same length n) is padded to a multiple of ``batch_size`` with
    copies of element 0, and the results are cut back to n. Each element's result is the one
    ``lax.map`` gives (elementwise work; tests/test_batching.py). ``n <= batch_size`` is one
    ``vmap`` with no padding."""
    leaves = jax.tree_util.tree_leaves(xs)
    n = leaves[0].shape[0]
    pad = (-n) % batch_size if n > batch_size else 0
    if pad:
        xs = jax.tree_util.tree_map(
            lambda x: jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])]), xs
        )
    out = jax.lax.map(f, xs, batch_size=batch_size)
    return jax.tree_util.tree_map(lambda y: y[:n], out) if pad else out
