"""Air properties the rotor model needs."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array

__all__ = ["Atmosphere"]


class Atmosphere(eqx.Module):
    """Air properties (ISA sea level by default)."""

    density_kg_m3: Array = eqx.field(default_factory=lambda: jnp.asarray(1.225))
    viscosity_Pa_s: Array = eqx.field(default_factory=lambda: jnp.asarray(1.81e-5))
    speed_of_sound_m_s: Array = eqx.field(default_factory=lambda: jnp.asarray(340.3))
