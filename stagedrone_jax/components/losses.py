"""Loss and hardware options the paper leaves out, as one PyTree: :class:`Losses`.

Kim & Son (Drones 2025, 9(9), 616) state that their model "does not explicitly incorporate ... ESC
efficiency degradation, motor performance variations due to temperature rise, and battery voltage
drop associated with C-rate dynamics" (sec. 3), and that a real detachment needs "parachutes and
physical separation devices" (sec. 4). Every option below is off in :meth:`Losses.off`, which
reproduces the paper's recursion exactly (bit for bit; tests/test_losses.py checks it):

* **ESC efficiency** ``eta_esc`` (constant, or a table vs motor current fraction
  ``I_motor / esc_rated_current_A`` with ``I_motor = P_motor / V_nominal``): the battery supplies
  ``P_motor / eta_esc`` per motor.
* **Hotel power** [W]: avionics and payload electrical load, added to the battery power.
* **Battery under load**: open-circuit voltage V (nominal, cells x cell voltage) and a pack
  resistance, so the battery current for a load P solves ``P = (V - I R) I``:
  ``I = 2 P / (V + sqrt(V^2 - 4 R P))`` (the cancellation-free form of
  ``(V - sqrt(V^2 - 4RP)) / 2R``; infeasible where ``V^2 < 4 R P``, flagged with
  :attr:`~stagedrone_jax.system.staging.StageStatus.BATTERY_POWER_LIMIT`). The resistance has a
  fixed
  part (``cell_resistance_ohm`` per cell, times cells) and a part that scales inversely with the
  pack capacity (``cell_specific_resistance_ohm_Ah`` / capacity [Ah] per cell, the way cells of one
  chemistry and construction scale). For a stage of duration t the capacity drawn is ``I t``, so
  the C-rate is ``I / C = usable / t`` and the capacity-scaled drop is closed form,
  ``cells * rho * usable / t``. The delivered energy per Ah therefore falls at high C-rate.
* **Maximum continuous C-rate** (``I / capacity_Ah`` [1/h]): above it a stage is infeasible
  (:attr:`~stagedrone_jax.system.staging.StageStatus.C_RATE_EXCEEDED`). Since ``C-rate = usable /
  t``,
  this is a minimum stage duration: it caps the useful stage count at ``E C_max / usable``.
* **Usable fraction** (depth of discharge) of every pack, and a **landing reserve** on the last
  pack: ``reserve_h`` of hover at the last stage's power plus a fraction ``reserve_fraction`` of
  the last pack's usable capacity left at landing.
* **Per-pack hardware**: release mechanism + parachute mass, added to every pack and dropped with
  it (it counts against the battery budget). **Rack mass**: fixed mass that stays on the vehicle.
  DECISION: as in the paper, the take-off mass and the battery budget are fixed inputs; the rack is
  part of the battery budget (it is battery-carrying hardware), so it reduces what is available for
  packs and their hardware, and raises the mass left after the last drop by the same amount
  (:func:`effective_vehicle`: budget - rack, dry mass + rack).

The realistic values used in the reproduction report (:data:`REALISTIC`) are listed with their
sources in :data:`REALISTIC_SOURCES`; those we could not verify against a primary source are marked
ASSUMPTION there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
from jax import Array

from stagedrone_jax.components.loss_values import REALISTIC, REALISTIC_SOURCES
from stagedrone_jax.numerics.interp import clamped_interp
from stagedrone_jax.numerics.units import as_float as _f

__all__ = [
    "Losses",
    "REALISTIC",
    "REALISTIC_SOURCES",
    "effective_vehicle",
    "stage_battery",
    "single_pack_battery",
]


class Losses(eqx.Module):
    """Loss and hardware options (arrays, so they vmap and differentiate; all off = the paper).

    Attributes:
        esc_load_fraction: (n,) increasing knots of the ESC load, motor current / rated current.
        esc_efficiency: (n,) ESC efficiency at the knots (0 < eta <= 1); a constant efficiency is
            a table with equal values (exactly that value is used, no interpolation).
        esc_rated_current_A: rated (continuous) ESC current per motor [A] that defines the load.
        cell_resistance_ohm: fixed internal resistance per cell [ohm] (pack: times cells).
        cell_specific_resistance_ohm_Ah: capacity-scaled resistance per cell [ohm Ah]: a cell of
            capacity C [Ah] has resistance this / C.
        max_c_rate_per_h: maximum continuous discharge rate I / C [1/h] (inf = none).
        usable_fraction: usable fraction of every pack's rated capacity (depth of discharge).
        reserve_h: landing reserve, hours of hover at the last stage's power, on the last pack.
        reserve_fraction: fraction of the last pack's usable capacity left at landing.
        release_mass_kg: release mechanism mass per pack [kg] (dropped with the pack).
        parachute_mass_kg: parachute mass per pack [kg] (dropped with the pack).
        rack_mass_kg: fixed pack-rack mass that stays on the vehicle [kg] (from the budget).
        hotel_power_W: avionics + payload electrical load of the whole vehicle [W].
    """

    esc_load_fraction: Array = eqx.field(converter=_f)
    esc_efficiency: Array = eqx.field(converter=_f)
    esc_rated_current_A: Array = eqx.field(converter=_f)
    cell_resistance_ohm: Array = eqx.field(converter=_f)
    cell_specific_resistance_ohm_Ah: Array = eqx.field(converter=_f)
    max_c_rate_per_h: Array = eqx.field(converter=_f)
    usable_fraction: Array = eqx.field(converter=_f)
    reserve_h: Array = eqx.field(converter=_f)
    reserve_fraction: Array = eqx.field(converter=_f)
    release_mass_kg: Array = eqx.field(converter=_f)
    parachute_mass_kg: Array = eqx.field(converter=_f)
    rack_mass_kg: Array = eqx.field(converter=_f)
    hotel_power_W: Array = eqx.field(converter=_f)

    @staticmethod
    def off() -> Losses:
        """Every option off: the paper's model exactly."""
        return Losses.from_values()

    @staticmethod
    def from_values(
        *,
        esc_efficiency: float = 1.0,
        esc_load_fraction: Sequence[float] | None = None,
        esc_efficiency_table: Sequence[float] | None = None,
        esc_rated_current_A: float | None = None,
        cell_resistance_mOhm: float = 0.0,
        cell_specific_resistance_mOhm_Ah: float = 0.0,
        max_c_rate: float | None = None,
        usable_fraction: float = 1.0,
        reserve_min: float = 0.0,
        reserve_fraction: float = 0.0,
        release_mass_kg: float = 0.0,
        parachute_mass_kg: float = 0.0,
        rack_mass_kg: float = 0.0,
        hotel_power_W: float = 0.0,
    ) -> Losses:
        """Build from values in config units (mOhm, minutes; ``None`` = no limit / no table).

        A table (``esc_load_fraction`` with ``esc_efficiency_table`` and ``esc_rated_current_A``)
        replaces the constant ``esc_efficiency``.
        """
        if esc_efficiency_table is not None:
            if esc_load_fraction is None or esc_rated_current_A is None:
                raise ValueError(
                    "an ESC efficiency table needs esc_load_fraction and esc_rated_current_A"
                )
            knots = [float(v) for v in esc_load_fraction]
            eff = [float(v) for v in esc_efficiency_table]
            if len(knots) != len(eff) or len(knots) < 2:
                raise ValueError("esc_load_fraction and esc_efficiency_table: equal lengths >= 2")
            if any(b <= a for a, b in zip(knots, knots[1:], strict=False)):
                raise ValueError("esc_load_fraction must be strictly increasing")
            rated = float(esc_rated_current_A)
        else:
            knots, eff, rated = [0.0, 1.0], [float(esc_efficiency)] * 2, 1.0
        return Losses(
            esc_load_fraction=knots,
            esc_efficiency=eff,
            esc_rated_current_A=rated,
            cell_resistance_ohm=cell_resistance_mOhm * 1e-3,
            cell_specific_resistance_ohm_Ah=cell_specific_resistance_mOhm_Ah * 1e-3,
            max_c_rate_per_h=math.inf if max_c_rate is None else max_c_rate,
            usable_fraction=usable_fraction,
            reserve_h=reserve_min / 60.0,
            reserve_fraction=reserve_fraction,
            release_mass_kg=release_mass_kg,
            parachute_mass_kg=parachute_mass_kg,
            rack_mass_kg=rack_mass_kg,
            hotel_power_W=hotel_power_W,
        )

    @property
    def pack_hardware_kg(self) -> Array:
        """Mass added to (and dropped with) every pack [kg]: release mechanism + parachute."""
        return self.release_mass_kg + self.parachute_mass_kg

    def esc_efficiency_at(self, motor_current_A) -> Array:
        """ESC efficiency at a motor current [A] (monotone C1 cubic in the load, clamped)."""
        const = jnp.all(self.esc_efficiency == self.esc_efficiency[0])
        load = _f(motor_current_A) * (1.0 / self.esc_rated_current_A)
        table = clamped_interp(self.esc_load_fraction, self.esc_efficiency, load)
        return jnp.where(const, self.esc_efficiency[0], table)

    def battery_power_per_rotor_W(self, motor_power_W, n_rotors, volts) -> Array:
        """Battery power per rotor [W]: motor power / eta_esc + a share of the hotel power."""
        eta = self.esc_efficiency_at(motor_power_W * (1.0 / volts))
        return motor_power_W / eta + self.hotel_power_W / n_rotors


def effective_vehicle(vehicle, losses: Losses):
    """The vehicle with the rack taken out of the battery budget (budget - rack, dry + rack)."""
    return eqx.tree_at(
        lambda v: v.battery_budget_kg, vehicle, vehicle.battery_budget_kg - losses.rack_mass_kg
    )


def _terminal_voltage(v_open, r_pack, power_W):
    """(terminal voltage [V], ok) for a load ``power_W`` on a source ``v_open`` with ``r_pack``.

    V_t = (V + sqrt(V^2 - 4 R P)) / 2, so that I = P / V_t solves P = (V - I R) I; ok is False
    where V <= 0 or V^2 < 4 R P (then V_t falls back to V, finite, and the caller flags it)."""
    disc = v_open * v_open - 4.0 * r_pack * power_W
    ok = (v_open > 0) & (disc >= 0)
    root = jnp.sqrt(jnp.where(ok, disc, 1.0))
    return jnp.where(ok, 0.5 * (v_open + root), jnp.where(v_open > 0, v_open, 1.0)), ok


def stage_battery(losses: Losses, motor_power_W, duration_h, is_last, n_rotors, volts, cells):
    """Rated pack capacity for one stage and the battery state.

    Args:
        motor_power_W: electrical power per motor [W] (the motor model's output).
        duration_h: stage duration [h] (0 for an inactive stage).
        is_last: bool, the stage whose pack carries the landing reserve.
        n_rotors, volts, cells: rotor count, nominal pack voltage [V], cells in series.
    Returns:
        dict with ``capacity_mAh`` (rated), ``battery_power_W`` (whole vehicle),
        ``terminal_voltage_V``, ``current_A``, ``c_rate_per_h``, ``power_ok``, ``c_rate_ok``.
    With every option off this is exactly the paper's ``C = 1000 P t M_n / V`` (eq 2).
    """
    p_rotor = losses.battery_power_per_rotor_W(motor_power_W, n_rotors, volts)
    t_eff = duration_h + jnp.where(is_last, losses.reserve_h, 0.0)
    # the two usable fractions and their reciprocals are per-vehicle scalars: selecting between
    # them keeps divisions (the costly arithmetic of the stage step) out of the per-stage work
    frac_all = losses.usable_fraction
    frac_last = losses.usable_fraction * (1.0 - losses.reserve_fraction)
    frac = jnp.where(is_last, frac_last, frac_all)
    inv_frac = jnp.where(is_last, 1.0 / frac_last, 1.0 / frac_all)
    timed = t_eff > 0
    t_safe = jnp.where(timed, t_eff, 1.0)
    # capacity-scaled resistance: drop = I * cells * rho / C_Ah = cells * rho * frac / t_eff
    scaled_drop = jnp.where(
        timed, cells * losses.cell_specific_resistance_ohm_Ah * frac / t_safe, 0.0
    )
    v_open = volts - scaled_drop
    power = p_rotor * n_rotors
    v_term, power_ok = _terminal_voltage(v_open, cells * losses.cell_resistance_ohm, power)
    inv_v = 1.0 / v_term
    capacity = (1000.0 * p_rotor * t_eff * n_rotors) * inv_v * inv_frac
    current = power * inv_v
    cap_ah = capacity * 1e-3
    c_rate = jnp.where(cap_ah > 0, current / jnp.where(cap_ah > 0, cap_ah, 1.0), 0.0)
    # the pack is sized to last t_eff at this current, so I / C_Ah = frac / t_eff whatever the
    # power: the limit test needs no division (c_rate above is the same value, for reports)
    return dict(
        capacity_mAh=capacity,
        battery_power_W=power,
        terminal_voltage_V=v_term,
        current_A=current,
        c_rate_per_h=c_rate,
        power_ok=power_ok | ~timed,
        c_rate_ok=(frac <= losses.max_c_rate_per_h * t_eff) | ~timed,
    )


def single_pack_battery(losses: Losses, capacity_mAh, motor_power_W, n_rotors, volts, cells):
    """Hover endurance [h] of one pack of ``capacity_mAh`` at a constant motor power (eq 1).

    Returns (endurance_h, power_ok, c_rate_ok). The capacity-scaled resistance is known here
    (R = cells * (r + rho / C_Ah)); usable fraction, reserve fraction and reserve time apply."""
    p_rotor = losses.battery_power_per_rotor_W(motor_power_W, n_rotors, volts)
    cap_ah = capacity_mAh * 1e-3
    has = cap_ah > 0
    r_scaled = jnp.where(
        has, losses.cell_specific_resistance_ohm_Ah / jnp.where(has, cap_ah, 1.0), 0.0
    )
    power = p_rotor * n_rotors
    v_term, power_ok = _terminal_voltage(
        volts, cells * (losses.cell_resistance_ohm + r_scaled), power
    )
    usable = losses.usable_fraction * (1.0 - losses.reserve_fraction)
    endurance = (capacity_mAh * usable) * v_term / (1000.0 * p_rotor * n_rotors) - losses.reserve_h
    current = power / v_term
    c_rate = jnp.where(has, current / jnp.where(has, cap_ah, 1.0), jnp.inf)
    return endurance, power_ok, c_rate <= losses.max_c_rate_per_h
