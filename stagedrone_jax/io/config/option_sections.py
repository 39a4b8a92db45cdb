"""The optional sections: ``[calibration]``, ``[losses]``, ``[uncertainty]`` and ``[optimize]``.

Every key has a default (the losses default to off: the paper's model), declared once with
:func:`~.schema.key` like the keys of :mod:`.case_sections`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .schema import key

__all__ = ["CalibrationConfig", "LossesConfig", "UncertaintyConfig", "OptimizeConfig"]


@dataclass(frozen=True)
class CalibrationConfig:
    """``[calibration]``: documentation of calibrations made in the config."""

    note: str = key(
        "",
        doc=(
            "Free text documenting any calibration made in this config (e.g. pitch chosen to match "
            "a reported endurance)."
        ),
    )


@dataclass(frozen=True)
class LossesConfig:
    """``[losses]``: loss and hardware options (defaults = off = the paper's model)."""

    esc_efficiency: float = key(
        1.0,
        unit="-",
        doc=(
            "Constant ESC efficiency: battery power = motor electrical power / esc_efficiency. "
            "Realistic ~0.95 (FAST-UAV default; measured 0.91-0.97 vs load; see "
            "docs/realistic_losses.md)."
        ),
        min=0.0,
        max=1.0,
        min_inclusive=False,
    )
    esc_load_fraction: tuple[float, ...] | None = key(
        None,
        unit="-",
        doc=(
            "Knots of an ESC efficiency table: motor current / esc_rated_current_A (strictly "
            "increasing; give with esc_efficiency_table and esc_rated_current_A)."
        ),
        min=0.0,
    )
    esc_efficiency_table: tuple[float, ...] | None = key(
        None,
        unit="-",
        doc=(
            "ESC efficiency at each esc_load_fraction knot (monotone cubic between knots, clamped "
            "outside); replaces esc_efficiency."
        ),
        min=0.0,
        max=1.0,
        min_inclusive=False,
    )
    esc_rated_current_A: float | None = key(
        None,
        unit="A",
        doc="Rated continuous ESC current per motor, the load reference of the ESC table.",
        min=0.0,
        min_inclusive=False,
    )
    cell_resistance_mOhm: float = key(
        0.0,
        unit="mOhm",
        doc=(
            "Fixed internal resistance per cell (pack: times cells); the terminal voltage sags "
            "with current, I = (V - sqrt(V^2 - 4 R P)) / (2 R)."
        ),
        min=0.0,
        max=1000.0,
    )
    cell_specific_resistance_mOhm_Ah: float = key(
        0.0,
        unit="mOhm*Ah",
        doc=(
            "Capacity-scaled internal resistance per cell: a cell of C Ah has this / C mOhm "
            "(realistic ~15, derived from PX4's 0.3 V per-cell load drop; see "
            "docs/realistic_losses.md)."
        ),
        min=0.0,
        max=10000.0,
    )
    max_c_rate: float | None = key(
        None,
        unit="1/h",
        doc=(
            "Maximum continuous discharge rate (battery current / capacity); a stage above it is "
            "infeasible. Absent = no limit. Realistic 25 (median rating of the shipped droneapp "
            "LiPo catalogue)."
        ),
        min=0.0,
        min_inclusive=False,
    )
    usable_fraction: float = key(
        1.0,
        unit="-",
        doc="Usable fraction of every pack's rated capacity (depth of discharge).",
        min=0.0,
        max=1.0,
        min_inclusive=False,
    )
    reserve_min: float = key(
        0.0,
        unit="min",
        doc="Landing reserve carried by the last pack: minutes of hover at the last stage's power.",
        min=0.0,
        max=600.0,
    )
    reserve_fraction: float = key(
        0.0,
        unit="-",
        doc="Landing reserve: fraction of the last pack's usable capacity left at landing.",
        min=0.0,
        max=1.0,
        max_inclusive=False,
    )
    release_mass_kg: float = key(
        0.0,
        unit="kg",
        doc="Release mechanism mass per pack (counted as pack mass, dropped with the pack).",
        min=0.0,
        max=100.0,
    )
    parachute_mass_kg: float = key(
        0.0,
        unit="kg",
        doc="Parachute mass per pack (counted as pack mass, dropped with the pack).",
        min=0.0,
        max=100.0,
    )
    rack_mass_kg: float = key(
        0.0,
        unit="kg",
        doc=(
            "Pack rack mass that stays on the vehicle; it comes out of the battery budget "
            "(take-off mass fixed), so it reduces what is left for packs and raises the final "
            "(dry) mass."
        ),
        min=0.0,
        range_note="< the battery budget",
    )
    hotel_power_W: float = key(
        0.0,
        unit="W",
        doc="Avionics + payload electrical load of the whole vehicle, added to the battery power.",
        min=0.0,
        max=1e5,
    )


@dataclass(frozen=True)
class UncertaintyConfig:
    """``[uncertainty]``: Monte Carlo settings (samples = 0: none)."""

    samples: int = key(
        0,
        unit="-",
        doc="Monte Carlo samples (0 = none; `stagedrone sweep --samples N` overrides).",
        min=0,
        max=100000,
    )
    seed: int = key(
        0,
        unit="-",
        doc="Seed of the jax.random generator (`--seed` overrides).",
        min=0,
        max=2**31 - 1,
    )
    motor_efficiency_rel_std: float = key(
        0.0305,
        unit="-",
        doc=(
            "Relative standard deviation of the motor efficiency (normal, clipped so eta <= 1). "
            "The paper reports motor efficiency varying by up to 12.2 % (sec. 3, Fig. 7); "
            "ASSUMPTION: that range read as +-2 sigma, sigma = 12.2 % / 4."
        ),
        min=0.0,
        max=0.5,
    )
    battery_residual_std_kg: float | None = key(
        None,
        unit="kg",
        doc=(
            "Standard deviation of each pack's mass about the pack model (absent = the model's "
            "residual std: the paper's 0.034 / 0.038 / 0.056 kg for 3S / 4S / 6S)."
        ),
        min=0.0,
        max=10.0,
    )
    battery_residual_correlation: float = key(
        0.0,
        unit="-",
        doc=(
            "Correlation of the pack-mass residuals between the packs of one design (0 = each pack "
            "independent, 1 = one common offset, e.g. one product line)."
        ),
        min=0.0,
        max=1.0,
    )
    cd_rel_std: float = key(
        0.1,
        unit="-",
        doc=(
            "Relative standard deviation of the airfoil drag (every cd scaled by one factor per "
            "sample). ASSUMPTION: 10 %, the order of the spread between polar sources for one "
            "airfoil at rotor Reynolds numbers."
        ),
        min=0.0,
        max=1.0,
    )
    target_endurance_min: float | None = key(
        None,
        unit="min",
        doc=(
            "Endurance a design must reach to count as meeting the target (max-endurance mode; "
            "target mode uses mission.target_endurance_min)."
        ),
        min=0.0,
        min_inclusive=False,
    )


@dataclass(frozen=True)
class OptimizeConfig:
    """``[optimize]``: co-design settings (see :mod:`stagedrone_jax.analyses.codesign`)."""

    max_stages: int = key(
        16,
        unit="-",
        doc="Co-design every stage count I = 1..max_stages in one batched run.",
        min=1,
        max=200,
    )
    n_starts: int = key(3, unit="-", doc="Starting points per stage count.", min=1, max=64)
    n_steps: int = key(200, unit="-", doc="Optimiser (optax Adam) steps.", min=1, max=100000)
    learning_rate: float = key(
        0.02,
        unit="-",
        doc="Adam peak learning rate (design in box coordinates [0, 1], cosine decay).",
        min=0.0,
        max=1.0,
        min_inclusive=False,
    )
    seed: int = key(0, unit="-", doc="Seed of the random starting points.", min=0, max=2**31 - 1)
    checkpoint_every: int = key(
        10,
        unit="-",
        doc="Steps between atomic checkpoints (and progress updates).",
        min=1,
        max=100000,
    )
    max_radius_m: float | None = key(
        None,
        unit="m",
        doc="Frame limit on the rotor radius (absent = the config's rotor.radius_m).",
        min=0.01,
        max=10.0,
        min_inclusive=False,
    )
    min_radius_m: float | None = key(
        None,
        unit="m",
        doc="Smallest radius searched (absent = half the frame limit).",
        min=0.01,
        max=10.0,
        min_inclusive=False,
        range_note="< max_radius_m",
    )
    min_takeoff_mass_kg: float | None = key(
        None,
        unit="kg",
        doc=(
            "Closure with scaled parts: the lightest maximum take-off mass the parts may be "
            "sized for (a design variable; its upper bound is vehicle.takeoff_mass_kg). Absent "
            "= vehicle.payload_kg + vehicle.other_kg (nothing lighter carries them)."
        ),
        min=0.0,
        max=100000.0,
        min_inclusive=False,
        range_note="< vehicle.takeoff_mass_kg",
    )
    solidity_range: tuple[float, ...] = key(
        (0.03, 0.25), unit="-", doc="Solidity bounds [low, high].", min=0.005, max=0.5
    )
    twist_range_deg: tuple[float, ...] = key(
        (0.0, 40.0),
        unit="deg",
        doc="Linear twist (washout) bounds [low, high].",
        min=-60.0,
        max=60.0,
    )
    pitch_range_deg: tuple[float, ...] = key(
        (4.0, 25.0), unit="deg", doc="Pitch at 0.75 R bounds [low, high].", min=-30.0, max=60.0
    )
    max_tip_mach: float = key(
        0.6,
        unit="-",
        doc="Tip Mach number limit at every stage.",
        min=0.05,
        max=1.5,
        min_inclusive=False,
    )
    grid_points: int = key(
        5,
        unit="-",
        doc="Grid search: levels per design variable (the grid has grid_points^4 designs).",
        min=2,
        max=40,
    )
    grid_alloc_resolution: int = key(
        8,
        unit="-",
        doc=(
            "Grid search: allocation fractions in steps of 1/resolution (full simplex grid for up "
            "to 3 stages, the uniform split beyond; every stage gets at least one step, so at "
            "least 3)."
        ),
        min=3,
        max=64,
    )
    compare_allocation: bool = key(
        True,
        doc=(
            "Also optimise the allocation alone for the config's propeller (what free allocation "
            "gains over the uniform split)."
        ),
    )
