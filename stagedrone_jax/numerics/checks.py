"""Input checks at the public edge (docs/design.md, "Errors at the edges, flags inside").

A value known now (a Python number, a NumPy array, a JAX array outside a transformation) is
checked in Python: :func:`require` raises ``ValueError`` naming the input, the offending value
and what is allowed. A traced value (inside ``jit`` / ``vmap`` / ``grad``) cannot be looked at;
:func:`require` then wraps it in :func:`equinox.error_if`, which raises at run time with the same
description of what is allowed and leaves the value itself unchanged.

A compiled program with such a run-time check holds a host callback, which JAX's persistent
compilation cache does not store. The package's own compiled pipelines (the command line, the
case, sweep, Monte Carlo and co-design programs) therefore check their inputs at their Python
edge and call the public physics functions with ``check=False``.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "check_fields",
    "concrete",
    "describe",
    "finite_nonnegative",
    "finite_positive",
    "is_traced",
    "require",
    "require_ordered",
]

#: an elementwise predicate ``ok(xp, x)``, written once for NumPy and jax.numpy (``xp``)
Predicate = Callable[[object, object], object]


def finite_nonnegative(xp, x):
    return xp.isfinite(x) & (x >= 0)


def finite_positive(xp, x):
    return xp.isfinite(x) & (x > 0)


def is_traced(x) -> bool:
    """True when ``x`` (or any leaf of it) is a tracer: its value is not known now."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def concrete(x) -> np.ndarray | None:
    """``x`` as a NumPy array when its value is known now; None when it is traced (or is not a
    number at all, e.g. a shape placeholder)."""
    if isinstance(x, jax.core.Tracer):
        return None
    if isinstance(
        x, (int, float, list, tuple, np.ndarray, np.generic, jax.Array)
    ) and not isinstance(x, bool):
        try:
            arr = np.asarray(x)
        except (TypeError, ValueError, RuntimeError):  # e.g. a deleted or non-addressable array
            return None
        return arr if arr.dtype.kind in "biuf" else None
    return None


def describe(values: np.ndarray, good: np.ndarray) -> str:
    """The first value that fails a check, with its index when ``values`` is an array."""
    values = np.asarray(values)
    if values.ndim == 0:
        return f"{values.item():g}"
    bad = tuple(int(i) for i in np.argwhere(~np.broadcast_to(good, values.shape))[0])
    index = bad[0] if len(bad) == 1 else bad
    return f"{values[bad].item():g} (at index {index})"


def check_fields(obj, label: str, rules) -> None:
    """Check the fields of a model whose values are known at construction (traced ones are
    skipped): ``rules`` = (field name, predicate on the numpy value, what is allowed); the first
    field that breaks its rule raises ValueError naming ``label``, the field, the offending
    values (:func:`describe`) and what is allowed."""
    for name, ok, allowed in rules:
        v = concrete(getattr(obj, name))
        if v is not None:
            good = np.asarray(ok(v))
            if not good.all():
                raise ValueError(f"{label}: {name} = {describe(v, good)}: {allowed}")


def require(x, ok: Predicate, what: str, allowed: str):
    """Return ``x`` after checking ``ok`` elementwise.

    Args:
        x: the input (scalar or array, concrete or traced).
        ok: ``ok(xp, x)``, True where ``x`` is allowed (``xp`` is numpy or jax.numpy).
        what: the input's name, e.g. ``"endurance_h"``.
        allowed: what is allowed, e.g. ``"must be finite and >= 0"``.
    Raises:
        ValueError: ``x`` is known now and fails (``"<what> = <value>: <allowed>"``). For a
            traced ``x`` the check runs in the compiled code (:func:`equinox.error_if`) and
            raises there.
    """
    arr = concrete(x)
    if arr is not None:
        good = np.asarray(ok(np, arr))
        if not good.all():
            raise ValueError(f"{what} = {describe(arr, good)}: {allowed}")
        return x
    if isinstance(x, jax.core.Tracer):
        return eqx.error_if(x, ~ok(jnp, x), f"{what}: {allowed}")
    return x


def require_ordered(lo, hi, lo_name: str, hi_name: str, unit: str = ""):
    """Return ``hi`` after checking ``lo <= hi`` elementwise (as :func:`require`: ValueError when
    both are known now, a run-time error of the compiled code when either is traced)."""
    lo_c, hi_c = concrete(lo), concrete(hi)
    allowed = f"needs {lo_name} <= {hi_name} (the bounds are reversed)"
    if lo_c is not None and hi_c is not None:
        good = np.asarray(lo_c <= hi_c)
        if not good.all():
            pair = np.broadcast_arrays(lo_c, hi_c)
            raise ValueError(
                f"{lo_name} = {describe(pair[0], good)}{unit} > {hi_name} = "
                f"{describe(pair[1], good)}{unit}: {allowed}"
            )
        return hi
    if is_traced(lo) or is_traced(hi):
        hi_arr = jnp.asarray(hi)
        return eqx.error_if(hi_arr, ~(jnp.asarray(lo) <= hi_arr), f"{hi_name}: {allowed}")
    return hi
