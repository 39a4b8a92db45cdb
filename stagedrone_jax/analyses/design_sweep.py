"""One propeller design -> every stage count: the plain pure function design sweeps vmap."""

from __future__ import annotations

from stagedrone_jax.system.design import BladeShape, PropDesign, with_design
from stagedrone_jax.system.models import Models, make_propulsion
from stagedrone_jax.system.staging import (
    SweepResult,
    check_mode,
    sweep_max_endurance,
    sweep_target,
)

__all__ = ["sweep_design"]


def sweep_design(
    models: Models,
    design: PropDesign,
    shape: BladeShape,
    target_h=None,
    *,
    mode: str = "target",
    max_stages: int = 500,
    check: bool = True,
) -> SweepResult:
    """Every stage count I = 1..max_stages for one design (plain pure function: vmap/grad it).

    ``mode`` is "target" (needs ``target_h`` [h]; total pack mass per I) or "max_endurance"
    (anything else is a ValueError). ``check``: as for
    :func:`~stagedrone_jax.system.staging.sweep_target` (``target_h`` finite and >= 0)."""
    check_mode(mode)
    if mode == "target" and target_h is None:
        raise ValueError("target mode needs target_h")
    m = with_design(models, design, shape)
    prop = make_propulsion(m)
    if mode == "target":
        return sweep_target(target_h, m.vehicle, prop, max_stages, check=check)
    return sweep_max_endurance(m.vehicle, prop, max_stages)
