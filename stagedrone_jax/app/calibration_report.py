"""Report section: the calibration of a paper case's motor/rotor against the measured MN7005
power table, with the fitted values, their uncertainty and what they absorb."""

from __future__ import annotations

import math
import pathlib

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from stagedrone_jax._resources import CONFIGS_DIR
from stagedrone_jax.analyses.calibration import (
    DEFAULT_FITS,
    PARAMETERS,
    PROP_24IN_RADIUS_M,
    fit,
    nominal_pitch_deg,
    predict_jit,
    synthetic_power,
    with_values,
)
from stagedrone_jax.app.case import MOTOR_EFFICIENCY_PEAK
from stagedrone_jax.components.motor import PowerTable
from stagedrone_jax.io.builders import build_models
from stagedrone_jax.io.config import Config, load_config
from stagedrone_jax.io.motor_tables import load_power_table, mn7005_power_table
from stagedrone_jax.io.problem_builders import calibration_model_from_config
from stagedrone_jax.numerics.units import G0

#: Supply voltage of the MN7005 test [V]: 6S; the data README compares the table with the
#: current fits "taken at 24 V" (data/motors/SOURCE.md).
MN7005_TEST_VOLTAGE_V = 24.0


def _load_table(table):
    if table is None or table == "builtin":
        return mn7005_power_table(), "builtin: T-Motor MN7005 KV230 + P24x7.2, 6S (20 points)"
    if isinstance(table, PowerTable):
        return table, "PowerTable"
    return load_power_table(table), str(table)


def calibration_document(
    cfg,
    table=None,
    *,
    fits=DEFAULT_FITS,
    radius_m=PROP_24IN_RADIUS_M,
    voltage_V=MN7005_TEST_VOLTAGE_V,
    recovery: bool = True,
) -> dict:
    """Run the calibration fits of ``cfg``'s rotor against a measured power table (``table``:
    None / "builtin" = the MN7005 table, a CSV path, or a :class:`PowerTable`) and return a
    JSON-ready document: every fit (values, standard errors, correlation, per-point residuals,
    RMS), the comparison with the config's constant efficiency at the config's hover thrust,
    and (``recovery``) a synthetic-data check that the first fit recovers known values."""
    tab, source = _load_table(table)
    T, P = tab.thrust_N, tab.power_W
    doc = {
        "case": cfg.case.name,
        "table": source,
        "n_points": int(T.shape[0]),
        "thrust_range_N": [float(T[0]), float(T[-1])],
        "residual": "ln(P_model / P_measured); standard errors from (J^T J)^-1 s^2",
        "rotor": {
            "radius_m": float(radius_m if radius_m is not None else cfg.rotor.radius_m),
            "solidity": cfg.rotor.solidity,
            "twist_deg": cfg.rotor.twist_deg,
            "n_blades": cfg.rotor.n_blades,
            "root_cutout": cfg.rotor.root_cutout,
            "airfoil": cfg.rotor.airfoil,
            "note": "solidity, twist, blade count, root cut-out and airfoil from the config "
            "(assumptions for the test propeller, not measured)",
        },
        "nominal_pitch_075_deg": nominal_pitch_deg(),
        "fits": [],
    }
    results = []
    for label, motor, names, fixed in fits:
        m = calibration_model_from_config(cfg, motor=motor, radius_m=radius_m)
        if voltage_V is not None:
            m = eqx.tree_at(lambda mm: mm.voltage_V, m, jnp.asarray(voltage_V, float))
        if fixed:
            m = with_values(m, list(fixed), [fixed[k] for k in fixed])
        f = fit(m, T, P, names, label=label)
        results.append((m, f))
        d = f.to_dict()
        d["fixed"] = dict(fixed)
        doc["fits"].append(d)
    # comparison with the config's constant efficiency at its own hover thrust per rotor
    models = build_models(cfg)
    hover_T = float(models.vehicle.takeoff_mass_kg) * G0 / float(models.vehicle.n_rotors)
    inside = float(T[0]) <= hover_T <= float(T[-1])
    th = jnp.asarray([hover_T])
    cfg_model = calibration_model_from_config(cfg, motor="constant", radius_m=None)
    p_cfg, rpm_cfg, _ = predict_jit(cfg_model, th)
    p_shaft_cfg = float(p_cfg[0]) * float(cfg_model.efficiency)
    cmp = {
        "hover_thrust_per_rotor_N": hover_T,
        "hover_thrust_per_rotor_g": hover_T / G0 * 1e3,
        "inside_table": inside,
        "config_radius_m": cfg.rotor.radius_m,
        "measured_W": float(tab.power_at(hover_T)) if inside else None,
        "config_efficiency": float(cfg_model.efficiency),
        "config_model_W": float(p_cfg[0]),
        "config_rotor_shaft_W": p_shaft_cfg,
        "config_rotor_implied_efficiency": p_shaft_cfg / float(tab.power_at(hover_T))
        if inside
        else None,
        "fitted": [],
    }
    for m, f in results:
        pf, _, _ = predict_jit(with_values(m, f.names, [f.values[n] for n in f.names]), th)
        cmp["fitted"].append({"label": f.label, "model_W": float(pf[0])})
    doc["config_comparison"] = cmp
    if recovery:
        label, motor, names, fixed = fits[0]
        m, f0 = results[0]
        true = [f0.values[n] for n in names]
        synth = synthetic_power(m, names, true, T)
        start = {n: PARAMETERS[n].default for n in names}
        fr = fit(m, T, synth, names, start=start, label=f"synthetic: {label}")
        doc["synthetic_recovery"] = {
            "label": label,
            "true": dict(zip(names, true, strict=True)),
            "start": start,
            "recovered": fr.values,
            "abs_error": {n: abs(fr.values[n] - t) for n, t in zip(names, true, strict=True)},
            "rms_residual_pct": fr.rms_pct,
            "converged": fr.converged,
        }
    return doc


def _pm(v, s, digits=4):
    if s is None or not math.isfinite(s):
        return f"{v:.{digits}g}"
    return f"{v:.{digits}g} +- {s:.2g}"


def calibration_markdown(doc: dict) -> str:
    """Markdown for a :func:`calibration_document` (every number from the document)."""
    out = [
        "## Calibration to measured motor data (gradient-based least squares; beyond the paper)",
        "",
        f"Generated by `stagedrone_jax.app.calibration_report.calibration_report_markdown` (config "
        f"`{doc['case']}`). Data: {doc['table']}, thrust {doc['thrust_range_N'][0]:.1f}-"
        f"{doc['thrust_range_N'][1]:.1f} N per motor, electrical power only (no RPM column). "
        f"Model: parametric rotor R = {doc['rotor']['radius_m']:.4f} m (24 in), solidity "
        f"{doc['rotor']['solidity']}, twist {doc['rotor']['twist_deg']} deg, "
        f"{doc['rotor']['n_blades']} blades, root cut-out {doc['rotor']['root_cutout']} "
        f"({doc['rotor']['note']}), hover BEMT at the RPM of each measured thrust, then the motor. "
        "Fitted by optimistix Levenberg-Marquardt on r = ln(P_model / P_measured), Jacobian by "
        "forward-mode autodiff through the implicit (custom_root) solves; +- is one standard "
        "error from (J^T J)^-1 s^2, which assumes independent errors: the residuals below are "
        "mostly a trend (model form), so read it as identifiability, not a confidence interval.",
        "",
        f"The P24x7.2's nominal geometric pitch at 0.75 R is atan(7.2 in / (2 pi 0.75 x 12 in)) "
        f"= {doc['nominal_pitch_075_deg']:.2f} deg (for comparison only; a catalogue pitch is "
        "not the chord-line pitch of our blade model).",
        "",
        "| fit | fitted values (+- 1 s.e.) | RMS residual | max abs residual | largest |corr| "
        "| steps | valid |",
        "|---|---|---|---|---|---|---|",
    ]
    for f in doc["fits"]:
        vals = ", ".join(
            f"{n} {_pm(p['value'], p['std'])}" + ("" if p["unit"] == "-" else f" {p['unit']}")
            for n, p in f["parameters"].items()
        )
        if f["fixed"]:
            vals += " (fixed: " + ", ".join(f"{k} = {v}" for k, v in f["fixed"].items()) + ")"
        corr = np.asarray([[np.nan if v is None else v for v in row] for row in f["correlation"]])
        off = np.abs(corr[~np.eye(len(corr), dtype=bool)]) if len(corr) > 1 else np.zeros(1)
        flags = []
        if not f["converged"]:
            flags.append("not converged")
        if f["out_of_range"]:
            flags.append("outside valid range: " + ", ".join(f["out_of_range"]))
        if any(p["status"] for p in f["points"]):
            n_bad = sum(1 for p in f["points"] if p["status"])
            flags.append(f"{n_bad} points flagged (status bits)")
        out.append(
            f"| {f['label']} | {vals} | {f['rms_residual_pct']:.2f} % "
            f"({f['rms_residual_W']:.1f} W) | {f['max_abs_residual_pct']:.2f} % | "
            f"{np.nanmax(off):.3f} | {f['n_steps']} | {'; '.join(flags) or 'yes'} |"
        )
    f0 = doc["fits"][0]
    out += [
        "",
        "Per-point residuals of the fits (P_model / P_measured - 1, %):",
        "",
        "| thrust [g] | measured [W] | " + " | ".join(f["label"] for f in doc["fits"]) + " |",
        "|---|---|" + "---|" * len(doc["fits"]),
    ]
    for i, pt in enumerate(f0["points"]):
        out.append(
            f"| {pt['thrust_g']:.0f} | {pt['measured_W']:.0f} | "
            + " | ".join(f"{f['points'][i]['residual_pct']:+.2f}" for f in doc["fits"])
            + " |"
        )
    c = doc["config_comparison"]
    out += [
        "",
        f"Against the config's constant motor efficiency ({c['config_efficiency']}, calibrated "
        "so that the single-battery endurance is the paper's figure, scripts/calibrate_cases.py):"
        f" at the case's hover thrust {c['hover_thrust_per_rotor_N']:.2f} N "
        f"({c['hover_thrust_per_rotor_g']:.0f} g) per rotor"
        + (
            f", the table measures {c['measured_W']:.1f} W per motor; the config's model "
            f"(its own R = {c['config_radius_m']} m rotor / {c['config_efficiency']}) gives "
            f"{c['config_model_W']:.1f} W, i.e. its rotor's shaft power "
            f"{c['config_rotor_shaft_W']:.1f} W implies an efficiency of "
            f"{c['config_rotor_implied_efficiency']:.3f} against the measured table; the fits give "
            + ", ".join(f"{x['model_W']:.1f} W ({x['label']})" for x in c["fitted"])
            + "."
            if c["inside_table"]
            else " (outside the table's thrust range: no measured comparison)."
        ),
        "",
        (
            f"The config's {c['config_efficiency']:g} is inside the physical range (<= "
            f"{MOTOR_EFFICIENCY_PEAK:g}, the best peak efficiency of the 21 KDE drone motors of "
            "data/catalogues/kde_cwru); the single-battery endurance it gives equals the paper's "
            "by construction."
            if c["config_efficiency"] <= MOTOR_EFFICIENCY_PEAK
            else f"**Calibrated value outside its physical range:** the config's "
            f"{c['config_efficiency']:g} > {MOTOR_EFFICIENCY_PEAK:g}, the best peak efficiency "
            "of the 21 KDE drone motors of data/catalogues/kde_cwru: no motor reaches it; the "
            "single-battery endurance it gives equals the paper's by construction."
        ),
    ]
    eta_fits = [f for f in doc["fits"] if "efficiency" in f["parameters"] and f["converged"]]
    if eta_fits:
        e = eta_fits[0]["parameters"]["efficiency"]
        out += [
            "",
            f"Fitted constant efficiency ({eta_fits[0]['label']}): {_pm(e['value'], e['std'])} "
            f"vs the config's {c['config_efficiency']} "
            f"({100 * (e['value'] / c['config_efficiency'] - 1):+.1f} %). The config value "
            "absorbs every other gap to the paper's endurance (pack model, polar), the fitted one "
            "only the gap between our BEMT of an assumed blade and this measured table.",
        ]
    if "synthetic_recovery" in doc:
        s = doc["synthetic_recovery"]
        out += [
            "",
            f"Synthetic check ({s['label']}): power generated by our own model with "
            + ", ".join(f"{k} = {v:.6g}" for k, v in s["true"].items())
            + ", fitted from "
            + ", ".join(f"{k} = {v:.4g}" for k, v in s["start"].items())
            + ": recovered "
            + ", ".join(f"{k} = {v:.6g}" for k, v in s["recovered"].items())
            + " (abs. errors "
            + ", ".join(f"{v:.1e}" for v in s["abs_error"].values())
            + f"; RMS residual {s['rms_residual_pct']:.1e} %)."
            + (
                ""
                if s["rms_residual_pct"] < 1e-3
                else " Not recovered from this start: the BEMT power is only piecewise smooth "
                "in pitch (jumps of a few % within 0.2 deg; module notes), so the fit stops in "
                "a spurious local minimum. Inputs that do not move the blade (efficiency, "
                "circuit R, I0) are recovered from far starts (tests/test_calibrate.py)."
            ),
        ]
    out.append("")
    return "\n".join(out)


def calibration_report_markdown(config="paper_7kg", table=None, **kwargs) -> str:
    """The "Calibration" section of REPRODUCTION.md, every number measured now: the
    :data:`DEFAULT_FITS` of ``config`` (a builtin case name, a path or a Config) against
    ``table`` (None = the MN7005 table). ``kwargs`` go to :func:`calibration_document`."""
    if not isinstance(config, Config):
        p = pathlib.Path(config)
        if not p.suffix:
            p = CONFIGS_DIR / f"{config}.toml"
        config = load_config(p)
    return calibration_markdown(calibration_document(config, table, **kwargs))
