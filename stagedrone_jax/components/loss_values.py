"""The realistic loss and hardware option set, in config units (the ``[losses]`` keys), with the
source and status of every value. Plain data (no JAX), so the starter config can use it without
importing the models; :mod:`stagedrone_jax.components.losses` re-exports both names."""

from __future__ import annotations

__all__ = ["REALISTIC", "REALISTIC_SOURCES"]

# ------------------------------------------------------------------------------------------
# Realistic option set (for the reproduction report and the notebook)
# ------------------------------------------------------------------------------------------

#: A realistic set of options in config units (the ``[losses]`` keys). Sources and the status of
#: each value are in :data:`REALISTIC_SOURCES` (status words: SOURCED = the value is a figure
#: in the cited text; DERIVED = computed from cited figures; PARTLY SOURCED = part of the value
#: is cited, the rest assumed; ASSUMPTION = nothing verifiable found). The full table, with the
#: quoted figures and the confidence of each value, is docs/realistic_losses.md.
REALISTIC: dict[str, float] = {
    "esc_efficiency": 0.95,
    "cell_specific_resistance_mOhm_Ah": 15.0,
    "max_c_rate": 25.0,
    "usable_fraction": 0.85,
    "reserve_min": 2.0,
    "release_mass_kg": 0.015,
    "parachute_mass_kg": 0.05,
    "rack_mass_kg": 0.10,
    "hotel_power_W": 15.0,
}

REALISTIC_SOURCES: dict[str, str] = {
    "esc_efficiency": (
        "SOURCED (range) 0.95: the ESC efficiency default of the SizingLab FAST-UAV sizing tool "
        "(github.com/SizingLab/FAST-UAV, src/fastuav/data/problem_inputs_DJI_M600.xml: esc "
        "efficiency reference 0.95; the model itself is marked 'TODO: find a model'). ESC "
        "efficiency measured on a hover stand at 12 V rises with load from 0.913 to 0.965 "
        "(github.com/fsaemi/evpy, evpy/ex_motor_esc_data.txt, Texas A&M), so 0.95 is in the "
        "upper half of the measured range; evpy's controller loss model with its default "
        "parameters gives 0.93 at 60 % throttle. See docs/realistic_losses.md."
    ),
    "cell_specific_resistance_mOhm_Ah": (
        "DERIVED 15 mOhm Ah per cell: PX4's default BAT_V_LOAD_DROP is 0.3 V per cell between a "
        "5C and a 20-25C load (github.com/PX4/PX4-Autopilot, src/lib/battery/module.yaml), i.e. "
        "R x capacity = 0.3 V / 15-20 C = 15-20 mOhm Ah; we take the low end. Hobby "
        "measurements give 1-4 mOhm for new high-capacity cells (rchelicopterfun.com/"
        "lipo-internal-resistance.html; 5-20 mOhm Ah at 5 Ah). A flight-matched 6S 6 Ah pack in "
        "fsaemi/evpy (evpy/ex_intg_mdl.py, Rcell = 13 mOhm) is 78 mOhm Ah: aged or low-rate packs "
        "can be several times worse."
    ),
    "max_c_rate": (
        "SOURCED 25 C: the median (and mode, 92 of 187 packs; also the median of the 86 packs of "
        "5 Ah or more) continuous discharge rating of the SizingLab droneapp LiPo catalogue "
        "shipped in stagedrone_jax/data/batteries (Apache-2.0); manufacturer C ratings are known "
        "to be optimistic."
    ),
    "usable_fraction": (
        "SOURCED 0.85: PX4's default low-battery threshold BAT_LOW_THR = 0.15 of capacity "
        "remaining (github.com/PX4/PX4-Autopilot, src/lib/battery/battery_params.c). More "
        "conservative sizing tools use 0.8: FAST-UAV's DoD max reference 0.8 (same file as the "
        "ESC value) and Cmin = 0.2 Cbat in github.com/JARC99/multicopter-sizing-scripts "
        "(multicopter_perf_eval/multicopter_perf_eval.py)."
    ),
    "reserve_min": (
        "DERIVED 2 min: a descent from the 400 ft (121.9 m) AGL ceiling of 14 CFR 107.51(b) with "
        "ArduCopter's default landing profile (WPNAV_SPEED_DN 150 cm/s down to 10 m, then "
        "LAND_SPEED 50 cm/s; github.com/ArduPilot/ardupilot, libraries/AC_WPNav/AC_WPNav.h and "
        "ArduCopter/config.h) takes 75 s + 20 s = 95 s; 2 min adds 25 s to position. No "
        "drone-specific energy reserve rule was found (crewed VFR rotorcraft: 20 min, "
        "14 CFR 91.151(b))."
    ),
    "release_mass_kg": (
        "PARTLY SOURCED 15 g per pack: the TowerPro SG90 micro servo that drives a latch weighs "
        "9 g (datasheet figure, repeated e.g. in the Smarthon servo docs, smarthon-docs "
        "readthedocs: 'Weight: 9g'); ASSUMPTION: 6 g for the latch pin, bracket and lead."
    ),
    "parachute_mass_kg": (
        "DERIVED 50 g per pack (no datasheet of a pack-size drone parachute found): a ripstop "
        "cross chute of 1.86 m2 weighs 167 g with lines and hardware (rocketryonline.com "
        "Astrobee chute specs, Cd 0.85), 90 g/m2, so a 5 m/s descent of a 0.6-1.3 kg pack needs "
        "40-90 g; ParaZero quotes its parachute at 5 % of the recovered mass (cnet.com news on "
        "the SafeAir system: 30-65 g). We take the low end of both."
    ),
    "rack_mass_kg": (
        "ASSUMPTION 100 g: the rack that holds the packs (stays on the vehicle); searched "
        "battery trays, mounts and drop racks, no mass figure found."
    ),
    "hotel_power_W": (
        "SOURCED (upper bound) 15 W: the Emlid Edge drone controller draws at most 3 A at 5 V "
        "with full load on its peripheral ports, 0.4-0.7 A on its own (github.com/emlid/"
        "emlid-docs, docs/autopilots/edge/specs/electrical.md); a Cube Orange adds 1.2 W to a "
        "companion board (github.com/lukaspalkovic/DCS_wiki, DroneCore.Pilot-Power-supply.md). "
        "A camera payload or companion computer can add 5-20 W more."
    ),
}
