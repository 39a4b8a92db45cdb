"""Calibration: fit unknown model inputs to measured motor + propeller data, by exact gradients.

The same derivatives that drive the co-design (:mod:`stagedrone_jax.analyses.codesign`) fit inputs
that
nobody states -- the blade pitch at 0.75 R, a motor efficiency, a section-drag offset, or the
winding resistance and no-load current of the motor circuit -- to measured electrical power vs
thrust (e.g. the T-Motor MN7005 KV230 + P24x7.2 test table, :func:`~stagedrone_jax.components.motor.
mn7005_power_table`, 20 points, 1.41-4.69 kgf per motor; the table has no RPM column).

Model of one measured point (thrust T_i per motor): the parametric rotor of the table's propeller
(:func:`~stagedrone_jax.system.design.rotor_of`; the 24 in propeller has R = 0.3048 m; solidity,
twist, blade count and root cut-out are those of the config, by default ``paper_7kg``: stated
ASSUMPTIONS, not measured), the hover BEMT at the RPM that gives T_i
(:func:`~stagedrone_jax.aero.bemt.hover_at_thrust`: a bracketed RPM root around bracketed
per-element
inflow roots), then the motor: a constant efficiency ``P_e = P_shaft / eta`` (exactly
:class:`~stagedrone_jax.components.motor.EfficiencyTable` ``.constant``) or the DC circuit
(:class:`~stagedrone_jax.components.motor.CircuitMotor`, Kv from the motor's name).

Fit: least squares on the log ratio r_i = ln(P_model(T_i) / P_measured(T_i)) (relative errors,
so the 105 W and the 670 W points weigh alike), solved by optimistix's Levenberg-Marquardt.
Why optimistix: it is a JAX-native Gauss-Newton family solver that builds the Jacobian of the
residual vector with JAX autodiff (forward mode, one JVP per unknown), and forward mode goes
through every converged solve of the model by the implicit function theorem
(``lax.custom_root`` in :mod:`stagedrone_jax.numerics.rootfind`), so the fit uses the model's exact
derivatives rather than finite differences of a noisy iterative solver; the whole fit is one
jitted function (no host round trips per step) and LM's damping copes with the strongly
correlated unknowns (pitch trades against efficiency). The unknowns are scaled to O(1) for the
solver (:data:`PARAMETERS` ``scale``).

Uncertainty: the covariance ``(J^T J)^-1 s^2`` with J = dr/dp at the solution (physical units)
and s^2 = sum(r^2) / (n - p), i.e. assuming independent, equal relative errors. The residuals of
a real table are mostly model-form error (a trend, not noise), so treat the standard errors as a
statement of how well the data pin each unknown down locally, not as a confidence interval.

Known limitation (measured): the hover BEMT power at a fixed thrust is only piecewise smooth
in pitch: e.g. at 38.6 N with R = 0.3048 m, solidity 0.07, twist 25 deg, pitch 11.6 -> 12.0 deg
changes P_shaft from 444.0 to 459.2 W (+3.4 %) while its neighbours move < 0.5 % (RPM root
converged, status 0; likely the per-element inflow root switching between roots on stalled,
low-Re inboard stations). The Jacobian is exact on each smooth piece (checked against central
differences), but a fit in pitch has spurious local minima: start it near the answer, or fit
inputs that do not move the blade (efficiency, circuit R and I0), which recover from far starts.
Power alone barely separates pitch from a constant efficiency (correlation ~ -0.98).

Public: :func:`model_from_config`, :func:`predict`, :func:`residuals`, :func:`fit`,
:func:`synthetic_power`, :class:`CalibrationModel`, :class:`CalibrationFit`,
:func:`calibration_document` (``stagedrone calibrate``) and
:func:`calibration_report_markdown` (the reproduction report's section).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax import Array

from stagedrone_jax.aero.bemt import BemtOptions, hover_at_thrust
from stagedrone_jax.components.atmosphere import Atmosphere
from stagedrone_jax.components.motor import CircuitMotor
from stagedrone_jax.components.polar import AbstractPolar
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.design import BladeShape, PropDesign, rotor_of

__all__ = [
    "DEFAULT_FITS",
    "PARAMETERS",
    "PROP_24IN_RADIUS_M",
    "CalibrationFit",
    "CalibrationModel",
    "ParameterSpec",
    "fit",
    "nominal_pitch_deg",
    "predict",
    "residuals",
    "synthetic_power",
]

#: Radius of a 24 in propeller (T-Motor P24x7.2): 12 in = 0.3048 m.
PROP_24IN_RADIUS_M = 12 * 0.0254
#: Geometric pitch of the P24x7.2 (7.2 in per revolution, from its name) [m].
PROP_24X72_PITCH_M = 7.2 * 0.0254
#: Speed constant of the MN7005 KV230 [rpm/V] (from the motor's name, T-Motor data sheet).
MN7005_KV_RPM_PER_V = 230.0
#: The constant motor efficiency the paper-case configs calibrate (paper_7kg, paper_15kg,
#: paper_25kg: single-battery endurance = the paper's 66 min; scripts/calibrate_cases.py).
CONFIG_EFFICIENCY_7KG = 0.877


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One calibratable input: unit, the config key it maps to, a solver scale, a start value
    when the config gives none, and the physically valid range (checked after the fit)."""

    unit: str
    config_key: str
    scale: float
    default: float
    valid: tuple[float, float]
    motor: str  # "any", "constant" or "circuit": which motor model uses it


#: Unknowns :func:`fit` can calibrate (name -> spec).
PARAMETERS: dict[str, ParameterSpec] = {
    "pitch_075_deg": ParameterSpec("deg", "rotor.pitch_075_deg", 10.0, 10.0, (-10, 40), "any"),
    "twist_deg": ParameterSpec("deg", "rotor.twist_deg", 10.0, 25.0, (-10.0, 50.0), "any"),
    "solidity": ParameterSpec("-", "rotor.solidity", 0.1, 0.07, (0.005, 0.5), "any"),
    "cd_offset": ParameterSpec("-", "rotor.cd_offset", 0.01, 0.0, (-0.05, 0.1), "any"),
    "efficiency": ParameterSpec("-", "motor.efficiency", 1.0, 0.85, (0.05, 1.0), "constant"),
    "resistance_ohm": ParameterSpec(
        "ohm", "motor.resistance_ohm", 0.1, 0.1, (0.0, 10.0), "circuit"
    ),
    "no_load_current_A": ParameterSpec(
        "A", "motor.no_load_current_A", 1.0, 0.5, (0.0, 50.0), "circuit"
    ),
}

#: The fits the report runs: (label, motor model, unknowns, inputs held fixed).
DEFAULT_FITS = (
    ("pitch + efficiency", "constant", ("pitch_075_deg", "efficiency"), {}),
    (
        "pitch + efficiency + drag offset",
        "constant",
        ("pitch_075_deg", "efficiency", "cd_offset"),
        {},
    ),
    (
        "pitch + circuit R, I0 (Kv 230)",
        "circuit",
        ("pitch_075_deg", "resistance_ohm", "no_load_current_A"),
        {},
    ),
    (
        "pitch + circuit R (Kv 230, I0 = 0)",
        "circuit",
        ("pitch_075_deg", "resistance_ohm"),
        {"no_load_current_A": 0.0},
    ),
)


def nominal_pitch_deg(pitch_m=PROP_24X72_PITCH_M, radius_m=PROP_24IN_RADIUS_M, r_R=0.75):
    """Blade angle [deg] of a helix of geometric pitch ``pitch_m`` at r = ``r_R`` R:
    atan(p / (2 pi r)) (7.26 deg for the 24x7.2 at 0.75 R)."""
    return math.degrees(math.atan(pitch_m / (2.0 * math.pi * r_R * radius_m)))


# --------------------------------------------------------------------------------------------
# Model
# --------------------------------------------------------------------------------------------


class CalibrationModel(eqx.Module):
    """The model a calibration fits: propeller + BEMT + motor, with every input an array.

    Attributes:
        design: propeller (radius [m], solidity, linear twist [deg], pitch at 0.75 R [deg]).
        shape: fixed blade details (blade count, root cut-out, taper, stations).
        polar: section polar (its own drag; ``cd_offset`` is added on top).
        atmosphere, options: air and BEMT switches.
        cd_offset: drag coefficient added to every section [-].
        efficiency: constant motor efficiency P_shaft / P_elec [-] (motor "constant").
        kv_rpm_per_V, resistance_ohm, no_load_current_A: DC circuit (motor "circuit").
        voltage_V: supply voltage [V] (circuit: a required terminal voltage above it is flagged).
        motor: "constant" or "circuit" (static).
    """

    design: PropDesign
    shape: BladeShape
    polar: AbstractPolar
    atmosphere: Atmosphere
    options: BemtOptions
    cd_offset: Array
    efficiency: Array
    kv_rpm_per_V: Array
    resistance_ohm: Array
    no_load_current_A: Array
    voltage_V: Array
    motor: str = eqx.field(static=True, default="constant")


def _get(model: CalibrationModel, name: str):
    if name in ("pitch_075_deg", "twist_deg", "solidity", "radius_m"):
        return getattr(model.design, name)
    return getattr(model, name)


def with_values(model: CalibrationModel, names, values) -> CalibrationModel:
    """``model`` with the inputs ``names`` set to ``values`` (a sequence or a (p,) array)."""
    for k, name in enumerate(names):
        v = jnp.asarray(values[k], float)
        if name in ("pitch_075_deg", "twist_deg", "solidity", "radius_m"):
            model = eqx.tree_at(lambda m, n=name: getattr(m.design, n), model, v)
        else:
            model = eqx.tree_at(lambda m, n=name: getattr(m, n), model, v)
    return model


def values_of(model: CalibrationModel, names) -> Array:
    """(p,) current values of the inputs ``names``."""
    return jnp.stack([jnp.asarray(_get(model, n), float) for n in names])


def predict(model: CalibrationModel, thrust_N):
    """(electrical power [W], rpm, status) per motor at each thrust ``thrust_N`` [N] (1-D).

    status: the BEMT's :class:`~stagedrone_jax.aero.bemt.RotorStatus` bits, plus 8 where the circuit
    motor needs a terminal voltage above ``voltage_V``. Pure: jit / vmap / differentiate it."""
    rotor = rotor_of(model.design, model.shape)
    polar = model.polar.with_cd_offset(model.cd_offset)
    thrust_N = jnp.asarray(thrust_N, float)
    perf = jax.vmap(
        lambda t: hover_at_thrust(rotor, polar, t, model.atmosphere, model.options, check=False)
    )(thrust_N)
    status = perf.status
    if model.motor == "constant":
        power = perf.power_W / model.efficiency  # == EfficiencyTable.constant(eta)
    else:
        circ = CircuitMotor(
            kv_rpm_per_V=model.kv_rpm_per_V,
            resistance_ohm=model.resistance_ohm,
            no_load_current_A=model.no_load_current_A,
        )
        _, v_motor, power = circ.operating_point(perf.power_W, perf.rpm)
        status = status | jnp.where(v_motor > model.voltage_V, 8, 0).astype(status.dtype)
    return power, perf.rpm, status


def residuals(model: CalibrationModel, thrust_N, power_W) -> Array:
    """ln(P_model / P_measured) at each point (double-where: finite where P_model <= 0)."""
    p, _, _ = predict(model, thrust_N)
    ok = p > 0
    return jnp.where(ok, jnp.log(jnp.where(ok, p, 1.0)), -30.0) - jnp.log(power_W)


def synthetic_power(
    model: CalibrationModel, names, true_values, thrust_N, *, noise_pct: float = 0.0, seed: int = 0
) -> np.ndarray:
    """Electrical power [W] our own model predicts with ``names`` = ``true_values``, times
    (1 + noise) with independent normal relative noise of ``noise_pct`` % (fixed ``seed``)."""
    p, _, _ = predict_jit(with_values(model, names, true_values), jnp.asarray(thrust_N, float))
    p = np.asarray(p)
    if noise_pct:
        p = p * (1.0 + 0.01 * noise_pct * np.random.default_rng(seed).standard_normal(p.shape))
    return p


predict_jit = jax.jit(predict)


# --------------------------------------------------------------------------------------------
# Fit
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class CalibrationFit:
    """Result of :func:`fit` (numpy / Python values; units in :data:`PARAMETERS`).

    ``values`` and ``std`` are keyed by parameter name; ``correlation`` is (p, p) in ``names``
    order; per-point arrays follow the data order. ``residual_pct`` = 100 (P_model/P_meas - 1),
    ``residual_W`` = P_model - P_meas; ``rms_log`` = sqrt(mean r^2) of the fitted log residuals
    and ``s_log`` = sqrt(sum r^2 / (n - p)) the residual scale used in the covariance."""

    label: str
    motor: str
    names: tuple[str, ...]
    start: dict
    values: dict
    std: dict
    covariance: np.ndarray
    correlation: np.ndarray
    thrust_N: np.ndarray
    measured_W: np.ndarray
    predicted_W: np.ndarray
    rpm: np.ndarray
    status: np.ndarray
    residual_W: np.ndarray
    residual_pct: np.ndarray
    rms_W: float
    rms_pct: float
    max_abs_pct: float
    rms_log: float
    s_log: float
    n_points: int
    n_steps: int
    converged: bool
    jacobian: np.ndarray
    condition_number: float
    out_of_range: tuple[str, ...]

    @property
    def ok(self) -> bool:
        """Converged, every point solved (status 0) and every value physically valid."""
        return self.converged and not np.any(self.status) and not self.out_of_range

    def to_dict(self) -> dict:
        """JSON-ready dict (no NaN: non-finite numbers become None)."""

        def num(x):
            x = float(x)
            return x if math.isfinite(x) else None

        return {
            "label": self.label,
            "motor": self.motor,
            "parameters": {
                n: {
                    "value": num(self.values[n]),
                    "std": num(self.std[n]),
                    "start": num(self.start[n]),
                    "unit": PARAMETERS[n].unit,
                    "config_key": PARAMETERS[n].config_key,
                }
                for n in self.names
            },
            "correlation": [[num(v) for v in row] for row in self.correlation],
            "condition_number_JtJ": num(self.condition_number),
            "rms_residual_pct": num(self.rms_pct),
            "rms_residual_W": num(self.rms_W),
            "max_abs_residual_pct": num(self.max_abs_pct),
            "residual_scale_log": num(self.s_log),
            "n_points": self.n_points,
            "n_steps": self.n_steps,
            "converged": self.converged,
            "out_of_range": list(self.out_of_range),
            "ok": self.ok,
            "points": [
                {
                    "thrust_N": num(t),
                    "thrust_g": num(t / G0 * 1e3),
                    "measured_W": num(pm),
                    "predicted_W": num(pp),
                    "residual_W": num(rw),
                    "residual_pct": num(rp),
                    "rpm": num(r),
                    "status": int(s),
                }
                for t, pm, pp, rw, rp, r, s in zip(
                    self.thrust_N,
                    self.measured_W,
                    self.predicted_W,
                    self.residual_W,
                    self.residual_pct,
                    self.rpm,
                    self.status,
                    strict=True,
                )
            ],
        }


@functools.partial(jax.jit, static_argnames=("names", "max_steps"))
def _solve(model, thrust_N, power_W, x0, scales, names, max_steps, rtol, atol):
    """LM on the scaled unknowns x = p / scale; returns the solution and, at it, the residuals,
    their Jacobian dr/dp in physical units (forward mode through the implicit solves), the
    prediction and the solver's step count and result."""

    def fn(x, _):
        return residuals(with_values(model, names, x * scales), thrust_N, power_W)

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    sol = optx.least_squares(fn, solver, x0, max_steps=max_steps, throw=False)
    p = sol.value * scales

    def r_of_p(pp):
        return residuals(with_values(model, names, pp), thrust_N, power_W)

    jac = jax.jacfwd(r_of_p)(p)
    pred, rpm, status = predict(with_values(model, names, p), thrust_N)
    ok = sol.result == optx.RESULTS.successful
    return p, r_of_p(p), jac, pred, rpm, status, sol.stats["num_steps"], ok


def fit(
    model: CalibrationModel,
    thrust_N,
    power_W,
    names=("pitch_075_deg", "efficiency"),
    *,
    start=None,
    label: str = "",
    max_steps: int = 200,
    rtol: float = 1e-8,
    atol: float = 1e-8,
) -> CalibrationFit:
    """Fit the inputs ``names`` of ``model`` to measured electrical power per motor.

    Args:
        model: :class:`CalibrationModel` (its current values are the start, unless ``start``).
        thrust_N, power_W: (n,) measured thrust per motor [N] and electrical power [W], n > p.
        names: unknowns, keys of :data:`PARAMETERS` valid for ``model.motor``.
        start: optional {name: start value}.
        max_steps, rtol, atol: Levenberg-Marquardt limits (optimistix, on x = p / scale).
    Returns:
        :class:`CalibrationFit` with values, standard errors from (J^T J)^-1 s^2, correlation,
        per-point residuals, RMS residual, solver status. Never raises on a failed fit: see
        ``converged``, ``status`` and ``out_of_range``.
    """
    names = tuple(names)
    for n in names:
        if n not in PARAMETERS:
            raise ValueError(f"unknown calibration parameter {n!r}; allowed: {sorted(PARAMETERS)}")
        if PARAMETERS[n].motor not in ("any", model.motor):
            raise ValueError(
                f"parameter {n!r} needs motor {PARAMETERS[n].motor!r}, "
                f"the model has {model.motor!r}"
            )
    if len(set(names)) != len(names):
        raise ValueError(f"repeated parameter in {names}")
    T = jnp.asarray(thrust_N, float)
    P = jnp.asarray(power_W, float)
    if T.ndim != 1 or T.shape != P.shape:
        raise ValueError(
            f"thrust_N and power_W must be 1-D of equal length, got {T.shape}, {P.shape}"
        )
    n, k = int(T.shape[0]), len(names)
    if n <= k:
        raise ValueError(f"{k} unknowns need more than {k} points, got {n}")
    if start:
        model = with_values(model, list(start), [start[s] for s in start])
    p0 = values_of(model, names)
    scales = jnp.asarray([PARAMETERS[s].scale for s in names], float)
    p, r, J, pred, rpm, status, steps, ok = _solve(
        model, T, P, p0 / scales, scales, names, int(max_steps), float(rtol), float(atol)
    )
    p, r, J = np.asarray(p), np.asarray(r), np.asarray(J)
    pred, Pm = np.asarray(pred), np.asarray(P)
    s2 = float(r @ r) / (n - k)
    jtj = J.T @ J
    try:
        cov = np.linalg.inv(jtj) * s2
        cond = float(np.linalg.cond(jtj))
    except np.linalg.LinAlgError:
        cov = np.full((k, k), np.nan)
        cond = math.inf
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    res_pct = 100.0 * (pred / Pm - 1.0)
    out_of_range = tuple(
        nm
        for nm, v in zip(names, p, strict=True)
        if not (PARAMETERS[nm].valid[0] <= v <= PARAMETERS[nm].valid[1])
    )
    return CalibrationFit(
        label=label or " + ".join(names),
        motor=model.motor,
        names=names,
        start={nm: float(v) for nm, v in zip(names, np.asarray(p0), strict=True)},
        values={nm: float(v) for nm, v in zip(names, p, strict=True)},
        std={nm: float(v) for nm, v in zip(names, std, strict=True)},
        covariance=cov,
        correlation=corr,
        thrust_N=np.asarray(T),
        measured_W=Pm,
        predicted_W=pred,
        rpm=np.asarray(rpm),
        status=np.asarray(status),
        residual_W=pred - Pm,
        residual_pct=res_pct,
        rms_W=float(np.sqrt(np.mean((pred - Pm) ** 2))),
        rms_pct=float(np.sqrt(np.mean(res_pct**2))),
        max_abs_pct=float(np.max(np.abs(res_pct))),
        rms_log=float(np.sqrt(np.mean(r**2))),
        s_log=math.sqrt(s2),
        n_points=n,
        n_steps=int(steps),
        converged=bool(ok),
        jacobian=J,
        condition_number=cond,
        out_of_range=out_of_range,
    )


# --------------------------------------------------------------------------------------------
# Documents: `stagedrone calibrate` and the reproduction report
# --------------------------------------------------------------------------------------------
