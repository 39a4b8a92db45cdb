"""The propeller design variables as a PyTree, and the map from a design to its rotor.

A :class:`PropDesign` holds the four continuous variables a co-design or a design sweep changes
(radius, solidity, linear twist, pitch at 0.75 R). The blade details a designer does not vary
(blade count, root cut-out, taper, number of radial stations) live in :class:`BladeShape`.
:func:`stagedrone_jax.analyses.design_sweep.sweep_design` is the plain pure function from one
design to every stage count; :func:`stagedrone_jax.io.builders.design_from_config` reads a
config's rotor as a design.
"""

from __future__ import annotations

import equinox as eqx
from jax import Array

from stagedrone_jax.components.rotor import Rotor, parametric_rotor
from stagedrone_jax.system.models import Models


class PropDesign(eqx.Module):
    """Continuous propeller design variables (arrays; a leading axis makes a batch).

    Attributes:
        radius_m: rotor radius R [m].
        solidity: thrust-weighted solidity sigma = N_b c / (pi R) [-].
        twist_deg: linear twist, root-to-tip washout [deg].
        pitch_075_deg: blade pitch at r = 0.75 R [deg].
    """

    radius_m: Array
    solidity: Array
    twist_deg: Array
    pitch_075_deg: Array


class BladeShape(eqx.Module):
    """Blade details held fixed while the design varies."""

    n_blades: Array
    root_cutout: Array
    taper_ratio: Array
    n_stations: int = eqx.field(static=True, default=24)


def rotor_of(design: PropDesign, shape: BladeShape) -> Rotor:
    """The :class:`Rotor` for one design (pure JAX, differentiable in every design variable)."""
    return parametric_rotor(
        design.radius_m,
        design.solidity,
        design.twist_deg,
        design.pitch_075_deg,
        n_blades=shape.n_blades,
        root_cutout=shape.root_cutout,
        taper_ratio=shape.taper_ratio,
        n_stations=shape.n_stations,
    )


def with_design(models: Models, design: PropDesign, shape: BladeShape) -> Models:
    """``models`` with its rotor replaced by the one of ``design``."""
    return eqx.tree_at(lambda m: m.rotor, models, rotor_of(design, shape))
