"""The one place where configuration meets physics: :class:`Config` -> model Modules."""

from __future__ import annotations

import pathlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from stagedrone_jax.aero.bemt import BemtOptions, RotorStatus
from stagedrone_jax.components import motor as motor_mod
from stagedrone_jax.components import pack as battery_mod
from stagedrone_jax.components.atmosphere import Atmosphere
from stagedrone_jax.components.losses import Losses
from stagedrone_jax.components.polar import AbstractPolar, Polar, SectionedPolar
from stagedrone_jax.components.rotor import Rotor, parametric_rotor
from stagedrone_jax.io import motor_tables, pack_files
from stagedrone_jax.io.config import Config, ConfigError
from stagedrone_jax.io.config.case_sections import MAX_SECTIONS
from stagedrone_jax.io.geometry_files import rotor_from_geometry_file
from stagedrone_jax.io.polar_files import load_polar
from stagedrone_jax.system.design import BladeShape, PropDesign
from stagedrone_jax.system.models import Models
from stagedrone_jax.system.parts import PartsModel, SizedParts, size_parts
from stagedrone_jax.system.vehicle import Vehicle

BUILTIN_MOTOR_TABLES = {
    "tmotor_mn7005_kv230_p24x7.2_6s": motor_tables.mn7005_power_table,
}


def _err(cfg: Config, key: str, message: str) -> ConfigError:
    return ConfigError(str(cfg.source_path or "<config>"), key, message)


#: one compiled program for the blade's arrays: eagerly, its 20 or so array operations were
#: each dispatched (and looked up in the compilation cache) on their own
_parametric_rotor = jax.jit(parametric_rotor, static_argnames="n_stations")


def build_rotor(cfg: Config) -> Rotor:
    r = cfg.rotor
    if r.geometry_file:
        return rotor_from_geometry_file(
            r.geometry_file, radius_m=r.radius_m, n_blades=r.n_blades, n_stations=r.n_stations
        )
    return _parametric_rotor(
        r.radius_m,
        r.solidity,
        r.twist_deg,
        r.pitch_075_deg,
        root_pitch_deg=r.root_pitch_deg,
        n_blades=r.n_blades,
        root_cutout=r.root_cutout,
        taper_ratio=r.taper_ratio,
        n_stations=r.n_stations,
    )


def _section_specs(cfg: Config) -> list[tuple[str, float | None, str]]:
    """[(config key of the airfoil, r/R or None, airfoil spec)] of the blade's sections:
    ``rotor.section_K_*`` when given (checked: in pairs, numbered from 1 without gaps, r/R
    strictly increasing; each r/R's range [0, 1] is the schema's), else ``rotor.airfoil``."""
    r = cfg.rotor
    given = []
    for k in range(1, MAX_SECTIONS + 1):
        pos = getattr(r, f"section_{k}_r_over_R")
        foil = getattr(r, f"section_{k}_airfoil")
        if pos is None and foil is None:
            continue
        if pos is None or foil is None:
            have, missing = ("airfoil", "r_over_R") if pos is None else ("r_over_R", "airfoil")
            raise _err(
                cfg,
                f"rotor.section_{k}_{missing}",
                f"rotor.section_{k}_{have} is given but rotor.section_{k}_{missing} is "
                f"missing: a section needs both its r/R and its airfoil",
            )
        given.append((k, pos, foil))
    if not given:
        return [("rotor.airfoil", None, r.airfoil)]
    numbers = [k for k, _, _ in given]
    if numbers != list(range(1, len(given) + 1)):
        first_gap = next(n for n, k in enumerate(numbers, start=1) if n != k)
        raise _err(
            cfg,
            f"rotor.section_{numbers[first_gap - 1]}_r_over_R",
            f"rotor sections are numbered {numbers}: number them 1, 2, ... without gaps "
            f"(rotor.section_{first_gap}_* is missing)",
        )
    for (k0, p0, _), (k1, p1, _) in zip(given, given[1:], strict=False):
        if not p1 > p0:
            raise _err(
                cfg,
                f"rotor.section_{k1}_r_over_R",
                f"rotor.section_{k1}_r_over_R = {p1:g} is out of range: allowed "
                f"(rotor.section_{k0}_r_over_R = {p0:g}, 1] (section r/R strictly increasing "
                "from root to tip)",
            )
    return [(f"rotor.section_{k}_airfoil", pos, foil) for k, pos, foil in given]


def _one_polar(cfg: Config, key: str, spec: str) -> Polar:
    """The polar ``spec`` of config key ``key``, with ``rotor.cd_offset`` applied."""
    try:
        polar = load_polar(spec)
    except ValueError as exc:  # includes PolarFileError
        raise _err(cfg, key, f"{key} = {spec!r}: {exc}") from None
    if cfg.rotor.cd_offset:
        lowest = float(np.min(np.asarray(polar.cd)))
        if lowest + cfg.rotor.cd_offset < 0:
            raise _err(
                cfg,
                "rotor.cd_offset",
                f"rotor.cd_offset = {cfg.rotor.cd_offset:g}: makes the drag of polar "
                f"{spec!r} negative (its smallest cd is {lowest:g}); allowed: "
                f">= {-lowest:g} for this polar",
            )
        polar = polar.with_cd_offset(cfg.rotor.cd_offset)
    return polar


def build_polar(cfg: Config) -> AbstractPolar:
    """The blade's section polar: ``rotor.airfoil`` (or one ``rotor.section_1_*``) as a
    :class:`Polar`, exactly as before sections existed; two or more ``rotor.section_K_*`` as a
    :class:`SectionedPolar` blended linearly in r/R between the sections (each section's
    airfoil is anything ``rotor.airfoil`` accepts; ``rotor.cd_offset`` applies to every one)."""
    specs = _section_specs(cfg)
    polars = [_one_polar(cfg, key, spec) for key, _, spec in specs]
    if len(polars) == 1:
        return polars[0]
    return SectionedPolar.from_polars([pos for _, pos, _ in specs], polars)


def constant_efficiency(motor) -> float:
    """The constant efficiency a ``[motor]`` section asks for: ``efficiency x
    efficiency_scale``, at most 1 (the value :func:`build_motor` builds the model with)."""
    return min(motor.efficiency * motor.efficiency_scale, 1.0)


def build_motor(cfg: Config) -> motor_mod.Motor:
    m = cfg.motor
    limits = {
        k: v
        for k, v in (
            ("max_current_A", m.max_current_A),
            ("max_power_W", m.max_power_W),
            ("max_thrust_N", m.max_thrust_N),
        )
        if v is not None
    }
    scale = m.efficiency_scale
    if m.model == "constant":
        return motor_mod.EfficiencyTable.constant(constant_efficiency(m), **limits)
    if m.model == "circuit":
        return motor_mod.CircuitMotor(
            kv_rpm_per_V=m.kv_rpm_per_V,
            resistance_ohm=m.resistance_ohm,
            no_load_current_A=m.no_load_current_A,
            **limits,
        )
    try:
        if m.model == "power_table":
            if m.table_file in BUILTIN_MOTOR_TABLES:
                table = BUILTIN_MOTOR_TABLES[m.table_file](**limits)
            else:
                table = motor_tables.load_power_table(m.table_file, **limits)
            if scale != 1.0:
                table = motor_mod.PowerTable(
                    thrust_N=table.thrust_N,
                    power_W=table.power_W / scale,
                    max_current_A=table.max_current_A,
                    max_power_W=table.max_power_W,
                    max_thrust_N=table.max_thrust_N,
                )
            return table
        if not pathlib.Path(m.table_file).is_file():
            raise ValueError(f"no such file; builtin tables: {', '.join(BUILTIN_MOTOR_TABLES)}")
        table = motor_tables.load_efficiency_table(m.table_file, **limits)
        return motor_mod.EfficiencyTable(
            thrust_N=table.thrust_N,
            efficiency=jnp.minimum(table.efficiency * scale, 1.0),
            max_current_A=table.max_current_A,
            max_power_W=table.max_power_W,
            max_thrust_N=table.max_thrust_N,
        )
    except (ValueError, OSError) as exc:
        raise _err(cfg, "motor.table_file", f"motor.table_file = {m.table_file!r}: {exc}") from None


def build_pack(cfg: Config) -> battery_mod.PackMassModel:
    b = cfg.battery
    if b.model == "paper":
        pack = battery_mod.paper_pack_model(b.cells)
    elif b.model == "energy_density":
        # the mass follows from the energy at the config's own cell voltage (not 3.7 V/cell)
        pack = battery_mod.energy_density_pack_model(
            b.energy_density_Wh_kg, cells=b.cells, cell_voltage_V=b.cell_voltage_V
        )
    else:
        try:
            models = pack_files.load_models(b.model)
        except (ValueError, OSError) as exc:
            raise _err(cfg, "battery.model", f"battery.model = {b.model!r}: {exc}") from None
        if b.cells not in models:
            raise _err(
                cfg,
                "battery.cells",
                f"battery.cells = {b.cells}: the fitted file {b.model} has models for "
                f"{sorted(models)} cells only",
            )
        pack = models[b.cells]
        problem = battery_mod.pack_model_problem(pack)
        if problem is not None:
            raise _err(
                cfg,
                "battery.model",
                f"battery.model = {b.model!r}: model '{b.cells}': {problem}",
            )
    return eqx.tree_at(lambda p: p.cell_voltage_V, pack, jnp.asarray(b.cell_voltage_V, float))


def build_losses(cfg: Config) -> Losses:
    """The ``[losses]`` section as a :class:`~stagedrone_jax.components.losses.Losses` (all off by
    default)."""
    lo = getattr(cfg, "losses", None)
    if lo is None:
        return Losses.off()
    try:
        return Losses.from_values(
            esc_efficiency=lo.esc_efficiency,
            esc_load_fraction=lo.esc_load_fraction,
            esc_efficiency_table=lo.esc_efficiency_table,
            esc_rated_current_A=lo.esc_rated_current_A,
            cell_resistance_mOhm=lo.cell_resistance_mOhm,
            cell_specific_resistance_mOhm_Ah=lo.cell_specific_resistance_mOhm_Ah,
            max_c_rate=lo.max_c_rate,
            usable_fraction=lo.usable_fraction,
            reserve_min=lo.reserve_min,
            reserve_fraction=lo.reserve_fraction,
            release_mass_kg=lo.release_mass_kg,
            parachute_mass_kg=lo.parachute_mass_kg,
            rack_mass_kg=lo.rack_mass_kg,
            hotel_power_W=lo.hotel_power_W,
        )
    except ValueError as exc:
        raise _err(cfg, "losses.esc_efficiency_table", f"[losses]: {exc}") from None


#: compiled once per process (a config build sizes one vehicle)
_size_parts = jax.jit(size_parts)


def build_models(cfg: Config) -> Models:
    """Turn a validated config into the model PyTrees."""
    return build_models_and_parts(cfg)[0]


def bemt_options(cfg: Config) -> BemtOptions:
    """The rotor model's switches from ``[rotor]`` (tip and hub loss, swirl, the root choice,
    compressibility and stall delay)."""
    r = cfg.rotor
    return BemtOptions(
        tip_loss=r.tip_loss,
        hub_loss=r.hub_loss,
        swirl=r.swirl,
        root=r.root,
        compressibility=r.compressibility,
        mach_drag_rise=r.mach_drag_rise,
        stall_delay=r.stall_delay,
    )


def build_models_and_parts(cfg: Config) -> tuple[Models, SizedParts | None]:
    """The model PyTrees and, with ``vehicle.parts = 'scaled'``, the parts sized for the
    take-off mass (their masses make the dry mass, their motor is ``motor.model = 'scaled'``);
    ``None`` for given parts. ConfigError when the parts cannot be sized (the rotor cannot make
    the full-throttle thrust) or outweigh the take-off mass."""
    v = cfg.vehicle
    a = cfg.atmosphere
    rotor = build_rotor(cfg)
    polar = build_polar(cfg)
    atmosphere = Atmosphere(
        jnp.asarray(a.density_kg_m3, float),
        jnp.asarray(a.viscosity_Pa_s, float),
        jnp.asarray(a.speed_of_sound_m_s, float),
    )
    options = bemt_options(cfg)
    pack = build_pack(cfg)
    sized = None
    if v.parts == "scaled":
        sized, dry = _build_parts(cfg, rotor, polar, atmosphere, options, pack)
        budget = v.takeoff_mass_kg - dry
    else:
        budget = v.battery_budget
    motor = sized.motor.circuit if cfg.motor.model == "scaled" else build_motor(cfg)
    models = Models(
        rotor=rotor,
        polar=polar,
        atmosphere=atmosphere,
        options=options,
        vehicle=Vehicle(
            takeoff_mass_kg=jnp.asarray(v.takeoff_mass_kg, float),
            battery_budget_kg=jnp.asarray(budget, float),
            n_rotors=jnp.asarray(float(v.n_rotors)),
        ),
        motor=motor,
        pack=pack,
        losses=build_losses(cfg),
    )
    return models, sized


def _build_parts(cfg, rotor, polar, atmosphere, options, pack) -> tuple[SizedParts, float]:
    """The parts sized for the config's take-off mass and the dry mass they make [kg]."""
    v = cfg.vehicle
    parts = PartsModel.default(thrust_to_weight=v.thrust_to_weight)
    sized = _size_parts(
        parts,
        rotor,
        polar,
        v.takeoff_mass_kg,
        float(v.n_rotors),
        pack.nominal_voltage_V,
        atmosphere,
        options,
    )
    failed = int(sized.rotor_status) & int(RotorStatus.NO_THRUST | RotorStatus.RPM_NOT_BRACKETED)
    if failed:
        raise _err(
            cfg,
            "vehicle.thrust_to_weight",
            f"vehicle.parts = 'scaled': the rotor cannot make the full-throttle thrust "
            f"{v.thrust_to_weight:g} x the take-off weight ({float(sized.thrust_max_N):.4g} N "
            f"per rotor; rotor status {failed}): lower vehicle.thrust_to_weight or enlarge the "
            "rotor",
        )
    if not bool(sized.winding_converged):
        raise _err(
            cfg,
            "vehicle.thrust_to_weight",
            f"vehicle.parts = 'scaled': no motor winding drives the full-throttle torque "
            f"{float(sized.torque_max_Nm):.4g} N m at {float(sized.rpm_max):.5g} rpm from "
            f"{float(pack.nominal_voltage_V):.4g} V: lower vehicle.thrust_to_weight or raise "
            "battery.cells",
        )
    dry = v.payload_kg + v.other_kg + float(sized.parts_kg)
    if not dry < v.takeoff_mass_kg:
        raise _err(
            cfg,
            "vehicle.takeoff_mass_kg",
            f"vehicle.parts = 'scaled': payload {v.payload_kg:g} kg + other {v.other_kg:g} kg + "
            f"sized parts {float(sized.parts_kg):.4g} kg (motors {float(sized.motors_kg):.3g}, "
            f"ESCs {float(sized.escs_kg):.3g}, blades {float(sized.blades_kg):.3g}, frame "
            f"{float(sized.frame_kg):.3g}) = {dry:.4g} kg leave nothing for batteries below "
            f"vehicle.takeoff_mass_kg = {v.takeoff_mass_kg:g} kg",
        )
    return sized, dry


def design_from_config(cfg: Config) -> tuple[PropDesign, BladeShape]:
    """The parametric rotor of a config as (design, shape). Root pitch is converted to 0.75 R."""
    r = cfg.rotor
    if r.geometry_file:
        raise ValueError(
            "design variables apply to parametric rotors only (rotor.geometry_file is set)"
        )
    pitch = r.pitch_075_deg
    if pitch is None:
        pitch = r.root_pitch_deg - r.twist_deg * (0.75 - r.root_cutout) / (1.0 - r.root_cutout)
    design = PropDesign(
        radius_m=jnp.asarray(r.radius_m, float),
        solidity=jnp.asarray(r.solidity, float),
        twist_deg=jnp.asarray(r.twist_deg, float),
        pitch_075_deg=jnp.asarray(pitch, float),
    )
    shape = BladeShape(
        n_blades=jnp.asarray(float(r.n_blades)),
        root_cutout=jnp.asarray(r.root_cutout, float),
        taper_ratio=jnp.asarray(r.taper_ratio, float),
        n_stations=r.n_stations,
    )
    return design, shape


def build_spreads(cfg) -> dict:
    """The spreads of a config's ``[uncertainty]`` section."""
    u = cfg.uncertainty
    return {
        "motor_efficiency_rel_std": u.motor_efficiency_rel_std,
        "battery_residual_std_kg": u.battery_residual_std_kg,
        "battery_residual_correlation": u.battery_residual_correlation,
        "cd_rel_std": u.cd_rel_std,
    }
