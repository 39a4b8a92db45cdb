"""Physical constants, unit factors and the float dtype every model computes in."""

from __future__ import annotations

import math

import jax.numpy as jnp
from jax import Array

G0 = 9.80665  # standard gravity [m/s^2], for gram-force / kilogram-force thrust
RPM_TO_RAD_S = 2.0 * math.pi / 60.0


def as_float(x) -> Array:
    """Float array in the default float dtype (float64 when x64 is enabled)."""
    return jnp.asarray(x, dtype=jnp.result_type(float))
