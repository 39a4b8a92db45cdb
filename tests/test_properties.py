"""Property-based tests (hypothesis) over the declared config domain: no NaNs, physics holds.

Every input is drawn inside the range the config schema declares for it
(:data:`stagedrone_jax.io.config.FIELDS` min/max/inclusive), so whatever a user can write in a
valid config is covered, absurd vehicles included. For every draw:

- outputs (pack masses, endurances, powers, RPMs, FM) and the gradient of the total pack mass
  with respect to every continuous input are finite, feasible or not;
- the figure of merit is in [0, 1); BEMT power is at least the ideal momentum-theory power;
- shaft power increases with thrust (weight) along the fitted power curve and from stage to stage;
- stage durations sum to the endurance; the final weight is the take-off weight minus the packs;
- a longer endurance needs more battery (and d mass / d endurance > 0);
- in a batched evaluation a bad design is flagged and its neighbours are bit-for-bit the values
  they have next to a benign design (checked for every draw).

Speed: one function of a flat float64 design vector (outputs and the gradient) is vmapped over a
batch of three designs [BASE, x, BASE] and compiled once (a program kept on disk); hypothesis
then only calls it. Small sizes (10 stations, 6 stages), derandomized, modest example counts.
(Plain/jit/vmap agreement of the same functions is tested in tests/test_staging.py.)
"""

from __future__ import annotations

import hashlib
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stagedrone_jax.aero.bemt import BemtOptions, hover, ideal_hover_power_W
from stagedrone_jax.components.atmosphere import Atmosphere
from stagedrone_jax.components.motor import EfficiencyTable
from stagedrone_jax.components.pack import _PAPER_FITS, PackMassModel
from stagedrone_jax.components.rotor import parametric_rotor
from stagedrone_jax.io import program_cache
from stagedrone_jax.io.config import FIELDS
from stagedrone_jax.io.polar_files import load_polar
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.models import Models, make_propulsion
from stagedrone_jax.system.staging import (
    StageStatus,
    max_endurance_mode,
    run_stages,
    single_battery_endurance_h,
    sweep_target,
    uniform_durations,
)
from stagedrone_jax.system.vehicle import Vehicle

N_STATIONS = 10
N_STAGES = 6
N_DETAIL = 4  # stage count whose per-stage details are checked
N_GRID = 16  # thrusts along the power curve for the monotonicity check

# Inputs drawn, as (section.key); all continuous except the three integer keys.
KEYS = [
    "vehicle.takeoff_mass_kg",
    "vehicle.battery_fraction",
    "vehicle.n_rotors",
    "rotor.radius_m",
    "rotor.n_blades",
    "rotor.solidity",
    "rotor.twist_deg",
    "rotor.pitch_075_deg",
    "rotor.root_cutout",
    "rotor.taper_ratio",
    "rotor.cd_offset",
    "atmosphere.density_kg_m3",
    "atmosphere.viscosity_Pa_s",
    "atmosphere.speed_of_sound_m_s",
    "motor.efficiency",
    "battery.cell_voltage_V",
    "mission.target_endurance_min",
    "battery.cells",
]
IDX = {k.split(".")[1]: i for i, k in enumerate(KEYS)}
CONTINUOUS = [i for i, k in enumerate(KEYS) if k.split(".")[1] not in ("cells",)]
_FIELD = {f.dotted: f for f in FIELDS}
PAPER_CELLS = (3, 4, 6)  # battery.model = 'paper' allows these only (config cross-check)
_FITS = jnp.asarray([_PAPER_FITS[c][:3] for c in PAPER_CELLS])

POLAR = load_polar("naca0012")  # the paper's section (Re-dependent NeuralFoil table)


def _strategy(dotted: str):
    f = _FIELD[dotted]
    if dotted == "battery.cells":
        return st.sampled_from(PAPER_CELLS).map(float)
    if f.type == "int":
        return st.integers(int(f.min), int(f.max)).map(float)
    assert f.min is not None and f.max is not None, dotted
    return st.floats(
        f.min,
        f.max,
        exclude_min=not f.min_inclusive,
        exclude_max=not f.max_inclusive,
        allow_nan=False,
        allow_subnormal=False,
    )


DESIGNS = st.tuples(*[_strategy(k) for k in KEYS]).map(lambda t: np.asarray(t, np.float64))

# A reasonable design (the paper's 7 kg quad) used as the batch neighbour.
BASE = np.array(
    [7.0, 0.75, 4, 0.30, 2, 0.07, 25.0, 10.5, 0.15, 1.0, 0.0, 1.225, 1.81e-5, 340.3]
    + [0.877, 3.7, 100.0, 6],
    np.float64,
)


def _pack(cells, cell_voltage_V):
    fit = _FITS[jnp.argmin(jnp.abs(jnp.asarray(PAPER_CELLS) - cells))]
    # the cell count is an array leaf, drawn and batched like every other input
    return PackMassModel(
        a_kg_per_mAh2=fit[0],
        b_kg_per_mAh=fit[1],
        c_kg=fit[2],
        cell_voltage_V=cell_voltage_V,
        capacity_range_mAh=jnp.array([0.0, 1e6]),
        residual_std_kg=0.0,
        r2=1.0,
        cells=cells,
    )


def _models(x, polar):
    p = {k.split(".")[1]: x[i] for i, k in enumerate(KEYS)}
    rotor = parametric_rotor(
        p["radius_m"],
        p["solidity"],
        p["twist_deg"],
        p["pitch_075_deg"],
        n_blades=p["n_blades"],
        root_cutout=p["root_cutout"],
        taper_ratio=p["taper_ratio"],
        n_stations=N_STATIONS,
    )
    mass = p["takeoff_mass_kg"]
    return Models(
        rotor=rotor,
        polar=polar.with_cd_offset(p["cd_offset"]),
        atmosphere=Atmosphere(p["density_kg_m3"], p["viscosity_Pa_s"], p["speed_of_sound_m_s"]),
        options=BemtOptions(),
        vehicle=Vehicle(mass, p["battery_fraction"] * mass, p["n_rotors"]),
        motor=EfficiencyTable.constant(p["efficiency"]),
        pack=_pack(p["cells"], p["cell_voltage_V"]),
    ), p["target_endurance_min"] / 60.0


def _outputs(x, polar):
    """Every checked quantity for one design vector (forward only). ``check=False`` throughout:
    the draws lie inside the schema, and without the traced input checks (host callbacks) the
    persistent compilation cache can keep the program, as for the package's own pipelines
    (numerics/checks.py)."""
    models, e_h = _models(x, polar)
    veh = models.vehicle
    prop = make_propulsion(models)
    sweep = sweep_target(e_h, veh, prop, N_STAGES, check=False)
    longer = sweep_target(1.1 * e_h, veh, prop, N_STAGES, check=False)
    dur, active = uniform_durations(e_h, N_DETAIL, N_STAGES)
    detail, total, status = run_stages(dur, active, veh, prop, check=False)
    e1, s1 = single_battery_endurance_h(veh, prop)
    e_max, s_max = max_endurance_mode(3, veh, prop, N_STAGES, n_iter=30)
    # hover BEMT at the take-off RPM the power curve gives
    t_hover = veh.takeoff_mass_kg * G0 / veh.n_rotors
    _, rpm_hover, _ = prop.curve(t_hover)
    perf = hover(models.rotor, models.polar, rpm_hover, models.atmosphere, check=False)
    lo, hi = prop.curve.log_thrust_lo, prop.curve.log_thrust_hi
    grid_t = jnp.exp(jnp.linspace(lo, hi, N_GRID))
    grid_p, grid_rpm, _ = prop.curve(grid_t)
    return dict(
        total=sweep.total_battery_mass_kg,
        status=sweep.status,
        total_longer=longer.total_battery_mass_kg,
        detail_total=total,
        detail_status=status,
        duration_h=detail.duration_h,
        weight_kg=detail.weight_kg,
        pack_mass_kg=detail.pack_mass_kg,
        shaft_power_W=detail.shaft_power_W,
        electrical_power_W=detail.electrical_power_W,
        capacity_mAh=detail.capacity_mAh,
        rpm=detail.rpm,
        single_endurance_h=e1,
        single_status=s1,
        max_endurance_h=e_max,
        max_endurance_status=s_max,
        hover_FM=perf.FM,
        hover_power_W=perf.power_W,
        hover_thrust_N=perf.thrust_N,
        hover_ideal_W=ideal_hover_power_W(
            perf.thrust_N, models.rotor.radius_m, models.atmosphere.density_kg_m3
        ),
        hover_status=perf.status,
        curve_status=prop.curve.status,
        grid_power_W=grid_p,
        grid_rpm=grid_rpm,
        endurance_h=e_h,
        takeoff_mass_kg=veh.takeoff_mass_kg,
    )


def _total_mass(x, polar):
    """Total pack mass [kg] at N_DETAIL stages: the quantity whose gradient is checked."""
    models, e_h = _models(x, polar)
    dur, active = uniform_durations(e_h, N_DETAIL, N_STAGES)
    return run_stages(dur, active, models.vehicle, make_propulsion(models), check=False)[1]


def _with_grad(x, polar):
    out = _outputs(x, polar)
    out["grad"] = jax.grad(_total_mass)(x, polar)
    return out


def _batch_program(polar, xs):
    """The one compiled function: a batch of three designs [BASE, x, BASE] (vmapped), so every
    example also checks that the middle design does not poison its neighbours."""
    return jax.vmap(_with_grad, in_axes=(0, None))(xs, polar)


# Traced once per version of this file and of the package (whose sources the key holds; the
# polar is a constant keyed by its bytes), then kept on disk as the command line keeps its
# programs (io/program_cache): tracing it takes about 10 s, loading it well under one.
_PROGRAM = "test_properties-" + hashlib.sha256(pathlib.Path(__file__).read_bytes()).hexdigest()[:16]

PROPS = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def _np(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


def _batch(x):
    xs = jnp.asarray(np.stack([BASE, x, BASE]))
    return _np(program_cache.call(_PROGRAM, _batch_program, (xs,), {}, consts=(POLAR,)))


_REFERENCE = None


def _reference():
    global _REFERENCE
    if _REFERENCE is None:
        ref = _batch(BASE)
        _REFERENCE = {k: v[0] for k, v in ref.items()}
    return _REFERENCE


def _eval(x):
    """Outputs for design ``x`` (middle lane), after checking the neighbour lanes are exactly
    what they are next to a benign design."""
    batch = _batch(x)
    ref = _reference()
    for name, value in ref.items():
        for lane in (0, 2):
            np.testing.assert_array_equal(
                batch[name][lane], value, err_msg=f"{name}, lane {lane}, next to {_describe(x)}"
            )
    return {k: v[1] for k, v in batch.items()}


def _describe(x) -> str:
    return ", ".join(f"{k}={v:.6g}" for k, v in zip(KEYS, np.asarray(x), strict=True))


# ---- the tests -------------------------------------------------------------------------------


def test_strategies_stay_inside_the_schema():
    """The drawn domain is the schema's: bounds come from FIELDS, nothing narrower."""
    for k in KEYS:
        f = _FIELD[k]
        assert f.min is not None and f.max is not None, k
    assert BASE.shape == (len(KEYS),)


# 36 s: gradients of the batched model under hypothesis (slow step: issue 16)
@pytest.mark.slow
@PROPS
@given(DESIGNS)
def test_outputs_and_gradients_finite(x):
    out = _eval(x)
    for name, value in out.items():
        assert np.all(np.isfinite(value)), f"{name} not finite at {_describe(x)}: {value}"
    g = out["grad"][CONTINUOUS]
    assert np.all(np.isfinite(g)), _describe(x)


@PROPS
@given(DESIGNS)
def test_figure_of_merit_below_one_and_power_above_ideal(x):
    out = _eval(x)
    assert 0.0 <= out["hover_FM"] < 1.0, _describe(x)
    if out["hover_thrust_N"] > 0:
        assert out["hover_power_W"] >= out["hover_ideal_W"] * (1.0 - 1e-12), _describe(x)


@PROPS
@given(DESIGNS)
def test_power_increases_with_weight(x):
    out = _eval(x)
    if out["curve_status"] != 0:
        return  # a rotor that makes no thrust: flagged, no curve to check
    assert np.all(np.diff(out["grid_power_W"]) > 0), _describe(x)
    assert np.all(np.diff(out["grid_rpm"]) > 0), _describe(x)
    # stage by stage the vehicle gets lighter and needs less power (while the stage thrusts are
    # inside the fitted range; outside it the run is flagged THRUST_OUT_OF_RANGE)
    w = out["weight_kg"][:N_DETAIL]
    p = out["shaft_power_W"][:N_DETAIL]
    assert np.all(np.diff(w) <= 0)
    if not out["detail_status"] & (StageStatus.THRUST_OUT_OF_RANGE | StageStatus.BELOW_DRY_MASS):
        assert np.all(np.diff(p)[np.diff(w) < 0] < 0), _describe(x)


@PROPS
@given(DESIGNS)
def test_stage_bookkeeping(x):
    out = _eval(x)
    dur = out["duration_h"]
    assert math.isclose(dur.sum(), out["endurance_h"], rel_tol=1e-12), _describe(x)
    assert np.all(dur[N_DETAIL:] == 0) and np.all(out["pack_mass_kg"][N_DETAIL:] == 0)
    w0 = out["takeoff_mass_kg"]
    packs = out["pack_mass_kg"]
    # the weight of stage i is the take-off weight minus the packs dropped before it
    np.testing.assert_allclose(
        out["weight_kg"], w0 - np.concatenate([[0.0], np.cumsum(packs)[:-1]]), rtol=1e-12
    )
    final = out["weight_kg"][N_DETAIL - 1] - packs[N_DETAIL - 1]
    assert math.isclose(final, w0 - out["detail_total"], rel_tol=1e-12, abs_tol=1e-12)
    assert math.isclose(out["detail_total"], packs.sum(), rel_tol=1e-12)
    # the batched sweep agrees with the single run at the same stage count
    assert math.isclose(out["total"][N_DETAIL - 1], out["detail_total"], rel_tol=1e-12)
    # eq 2: capacity = 1000 P t / V (P whole vehicle), zero beyond the stage count
    assert np.all(out["capacity_mAh"] >= 0)


@PROPS
@given(DESIGNS)
def test_more_endurance_needs_more_battery(x):
    out = _eval(x)
    if out["curve_status"] != 0:
        # the rotor model failed (e.g. no thrust at zero pitch: NO_THRUST | NOT_MONOTONE |
        # NOT_CONVERGED): flagged, and its values carry no physics to check; finiteness of
        # those values is test_outputs_and_gradients_finite's
        assert np.all(out["status"] != 0), _describe(x)
        return
    assert np.all(out["total_longer"] > out["total"]), _describe(x)
    d_total_d_e = out["grad"][IDX["target_endurance_min"]]
    assert d_total_d_e > 0, _describe(x)


def test_bad_point_in_batch_is_flagged_and_does_not_poison_neighbours():
    """Pitch -30 deg with +60 deg twist makes no thrust: every stage count is flagged, values
    stay finite, and the feasible neighbours are bit-for-bit what they are without it (every
    hypothesis example above checks the same for its draw, see _eval)."""
    bad = BASE.copy()
    bad[IDX["pitch_075_deg"]] = -30.0
    bad[IDX["twist_deg"]] = 60.0
    out = _eval(bad)
    assert out["curve_status"] != 0
    assert np.all(out["status"] != 0)
    assert out["single_status"] != 0 and out["max_endurance_status"] != 0
    for name, value in out.items():
        assert np.all(np.isfinite(value)), name
    ref = _reference()
    assert ref["curve_status"] == 0 and np.any(ref["status"] == 0)
