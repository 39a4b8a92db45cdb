"""Issue 18: answers that should not be trusted without a look carry a warning in sweep.json and
on the console (the best stage count at the end of the sweep, one pack already meeting the
target, packs outside the pack model's data)."""

import pytest
from conftest import SMALL_CASE_TOML

from stagedrone_jax.app.case import run_case, summary_table
from stagedrone_jax.io.config import load_config


def _run(tmp_path, text):
    path = tmp_path / "case.toml"
    path.write_text(text)
    return run_case(load_config(path))


def test_best_at_the_end_of_the_sweep_is_flagged(tmp_path):
    # the small quad's optimum for 150 min is 11 stages (paper_7kg); a sweep to 8 ends below it
    doc = _run(tmp_path, SMALL_CASE_TOML)
    assert doc["best"]["stages"] == 8
    [edge] = [w for w in doc["warnings"] if "largest swept" in w]
    assert "mission.max_stages" in edge
    assert f"warning: {edge}" in summary_table(doc)


def test_a_target_the_whole_budget_already_meets_reports_no_improvement(tmp_path):
    # 10 min: the whole 5.25 kg budget as one pack flies 66 min; two small packs are lightest,
    # and "improvement" 10 / 66 - 1 = -85 % would be nonsense
    doc = _run(tmp_path, SMALL_CASE_TOML.replace("150.0", "10.0"))
    assert doc["best"]["stages"] == 2 and doc["single_battery"]["endurance_min"] > 10.0
    assert doc["improvement_pct"] is None
    [w] = [w for w in doc["warnings"] if "already flies" in w]
    one, best = doc["total_battery_mass_kg"][0], doc["best"]["total_battery_mass_kg"]
    assert f"weighs {one:.3f} kg, the best (2 packs) {best:.3f} kg" in w and best < one
    [line] = [ln for ln in summary_table(doc).splitlines() if ln.startswith("single battery")]
    assert "improvement" not in line


@pytest.mark.parametrize("target, flagged", [(150.0, True)])
def test_packs_outside_the_fit_data_are_flagged(tmp_path, target, flagged):
    # the paper's 6S fit is taken as valid over 1800-30000 mAh (the droneapp 6S range);
    # 8 stages of 150 min on this quad need packs below 1800 mAh at the end of the flight
    doc = _run(tmp_path, SMALL_CASE_TOML.replace("150.0", f"{target}"))
    rows = doc["best_stages_detail"]
    small = [r for r in rows if r["capacity_mAh"] < 1800.0]
    msgs = [w for w in doc["warnings"] if "outside the pack model's data" in w]
    assert bool(msgs) == flagged == bool(small)
    assert msgs[0].startswith(f"{len(small)} of {len(rows)} packs")


def test_a_radius_unit_slip_is_caught_by_the_disk_loading(tmp_path):
    # 0.30 m typed as 3.0 (a decimal slip): 17 N per rotor over 28 m^2 is 0.6 N/m^2
    doc = _run(tmp_path, SMALL_CASE_TOML.replace("radius_m = 0.30", "radius_m = 3.0"))
    [w] = [w for w in doc["warnings"] if "disk loading" in w]
    assert "check the units" in w and "rotor.radius_m = 3 m" in w
    assert not any("disk loading" in w for w in _run(tmp_path, SMALL_CASE_TOML)["warnings"])


def test_hover_summary_agrees_with_a_direct_bemt_solve(tmp_path):
    """The take-off hover point from the power curve against the BEMT at the same rpm."""
    import jax

    from stagedrone_jax.aero.bemt import hover
    from stagedrone_jax.io.builders import build_models

    path = tmp_path / "case.toml"
    path.write_text(SMALL_CASE_TOML)
    cfg = load_config(path)
    doc = run_case(cfg)
    h = doc["hover_at_takeoff"]
    m = build_models(cfg)
    perf = jax.jit(hover, static_argnames=("check",))(
        m.rotor, m.polar, h["rpm"], m.atmosphere, m.options, check=False
    )
    # the sweep reads the hover point off its fitted power curve (24 BEMT samples); on this
    # Re-dependent default polar the fit is within 0.6 % of a direct solve (measured: 142.07 W
    # at 2797.6 rpm vs 141.26 W at 2792.1 rpm), so the BEMT at the curve's rpm agrees to ~1 %
    assert float(perf.thrust_N) == pytest.approx(h["thrust_per_rotor_N"], rel=1e-2)
    assert float(perf.power_W) == pytest.approx(h["shaft_power_per_rotor_W"], rel=1e-2)
    assert float(perf.FM) == pytest.approx(h["figure_of_merit"], rel=1e-2)
    assert float(perf.tip_mach) == pytest.approx(h["tip_mach"], rel=1e-5)
    # 0.877 motor efficiency (the config): electrical = 4 x shaft / 0.877 at take-off
    assert h["electrical_power_W"] == pytest.approx(
        4 * h["shaft_power_per_rotor_W"] / 0.877, rel=1e-5
    )
    assert h["power_loading_g_per_W"] == pytest.approx(7000.0 / h["electrical_power_W"], rel=1e-5)


def test_stages_below_the_dry_mass_have_no_values(tmp_path):
    """Issue 18: an infeasible plotted design listed negative weights; a stage that would start
    below the dry mass now keeps its times and nulls its masses and powers."""
    doc = _run(tmp_path, SMALL_CASE_TOML)
    i = doc["stage_counts"].index(2)
    assert "below dry mass" in doc["infeasible_reason"][i]
    rows = doc["power_vs_time"]["2"]
    assert rows[0]["weight_kg"] == pytest.approx(7.0)
    assert rows[1]["weight_kg"] is None and rows[1]["power_W"] is None
    assert rows[1]["duration_min"] == pytest.approx(75.0) and "dry mass" in rows[1]["note"]
    for rows in doc["power_vs_time"].values():
        assert all(r["weight_kg"] is None or r["weight_kg"] >= 1.75 - 1e-9 for r in rows)


def test_motor_efficiency_bound_comes_from_the_kde_catalogue(tmp_path):
    """The bound is the best circuit peak efficiency of the copied KDE motors, and a constant
    efficiency above it (the M300 calibration, 0.9618) is flagged while 0.877 is not."""
    import numpy as np

    from stagedrone_jax.app.case import MOTOR_EFFICIENCY_PEAK
    from stagedrone_jax.io.catalogue_files import read_kde_cwru_motors

    kde = read_kde_cwru_motors()
    assert len(kde.name) == 21
    # I0 listed at 10 V; with I0 proportional to speed, eta_max = (1 - sqrt(I0 R / 10 V))^2
    peak = (1.0 - np.sqrt(kde.no_load_current_A * kde.resistance_ohm / 10.0)) ** 2
    assert float(peak.max()) == pytest.approx(MOTOR_EFFICIENCY_PEAK, abs=5e-3)
    high = _run(tmp_path, SMALL_CASE_TOML.replace("efficiency = 0.877", "efficiency = 0.9618"))
    assert any("motor efficiency 0.962" in w for w in high["warnings"])
    assert not any("motor efficiency" in w for w in _run(tmp_path, SMALL_CASE_TOML)["warnings"])


def test_rotor_notices_of_the_power_curve_reach_the_warnings(tmp_path):
    """The BEMT's notice bits (tests/test_rotor_*.py check them station by station) are shown:
    at half the dry weight the small quad's root stations run below the default table's Re."""
    doc = _run(tmp_path, SMALL_CASE_TOML)
    [w] = [w for w in doc["warnings"] if "outside its polar's data" in w]
    assert "Reynolds number below the table" in w
    assert doc["feasible"][doc["stage_counts"].index(doc["best"]["stages"])]  # a notice only


def _fm(thrust_N, shaft_W, radius_m, rho):
    # momentum theory: ideal induced power T^1.5 / sqrt(2 rho A) over the shaft power
    import math

    return thrust_N**1.5 / math.sqrt(2.0 * rho * math.pi * radius_m**2) / shaft_W


def test_takeoff_hover_columns_of_a_fixed_takeoff_sweep(tmp_path):
    """Issue 18: the designer's figures per stage count (CSV) and for the best design (summary),
    recomputed here from their definitions; a constant-efficiency motor knows no current or
    throttle (null, not a made-up number)."""
    import csv
    import io

    from stagedrone_jax.app.case import TAKEOFF_HOVER_COLUMNS, sweep_csv

    doc = _run(tmp_path, SMALL_CASE_TOML)
    cols = doc["takeoff_hover"]
    assert tuple(cols) == TAKEOFF_HOVER_COLUMNS
    assert all(len(v) == len(doc["stage_counts"]) for v in cols.values())
    # fixed take-off: every count hovers at the same 7 kg
    for name, vals in cols.items():
        assert len(set(vals)) == 1, name
    h = doc["hover_at_takeoff"]
    thrust = 7.0 * 9.80665 / 4
    assert h["thrust_per_rotor_N"] == pytest.approx(thrust, rel=1e-5)
    shaft = cols["hover_shaft_power_per_rotor_W"][0]
    assert shaft == pytest.approx(h["shaft_power_per_rotor_W"], rel=1e-5)
    assert cols["hover_rpm"][0] == pytest.approx(h["rpm"], rel=1e-5)
    # ISA sea level (the default atmosphere): 1.225 kg/m^3, 340.29 m/s
    assert cols["hover_figure_of_merit"][0] == pytest.approx(
        _fm(thrust, shaft, 0.30, 1.225), rel=1e-4
    )
    assert cols["hover_tip_mach"][0] == pytest.approx(
        h["rpm"] * 2 * 3.141592653589793 / 60 * 0.30 / 340.294, rel=1e-4
    )
    # constant efficiency 0.877: motor input = shaft / 0.877
    p_m = cols["hover_motor_power_per_rotor_W"][0]
    assert p_m == pytest.approx(shaft / 0.877, rel=1e-5)
    assert cols["hover_motor_W_per_kg"][0] == pytest.approx(4 * p_m / 7.0, rel=1e-5)
    assert cols["hover_motor_g_per_W"][0] == pytest.approx(7000.0 / (4 * p_m), rel=1e-5)
    assert set(cols["hover_motor_current_A"]) == {None} == set(cols["hover_throttle"])
    assert h["motor_current_A"] is None and h["hover_throttle"] is None
    # the best design's whole-vehicle figures (no losses: battery power = 4 x motor input)
    assert h["electrical_power_W"] == pytest.approx(4 * p_m, rel=1e-5)
    assert h["power_per_mass_W_per_kg"] == pytest.approx(h["electrical_power_W"] / 7.0, rel=1e-5)
    assert h["packs_usable_specific_energy_Wh_kg"] == h["packs_specific_energy_Wh_kg"]
    line = [ln for ln in summary_table(doc).splitlines() if ln.startswith("hover at")][0]
    assert "W/kg" in line and "g/W" in line and "motor" not in line.split("electrical")[1]
    rows = list(csv.DictReader(io.StringIO(sweep_csv(doc))))
    assert len(rows) == len(doc["stage_counts"])
    assert float(rows[3]["hover_motor_W_per_kg"]) == cols["hover_motor_W_per_kg"][3]
    assert rows[3]["hover_throttle"] == ""


def test_a_rotor_too_large_for_its_frame_is_a_notice():
    """Issue 18 (rotor-to-frame size): the issue's 9 kg hexacopter with radius_m = 1.9 needs arms
    of 1.9 x 1.1 / sin(30 deg) = 4.18 m; recomputed here from the tube-in-bending law (FAST-UAV /
    Budinger et al. 2020: D = (32 F L / (pi sigma (1 - k^4)))^(1/3), rho 1700 kg/m^3, sigma
    280 MPa / 4, k = 0.9, body 0.347 / 0.14 x arms) the frame weighs about 31 kg, so the
    notice fires; the paper's vehicles pass."""
    import math

    from stagedrone_jax.app.case import frame_size_warning

    arm = 1.9 * 1.1 / math.sin(math.pi / 6)
    f_max = 2.0 * 9.0 * 9.80665 / 6
    d = (32 * f_max * arm / (math.pi * 70e6 * (1 - 0.9**4))) ** (1 / 3)
    arms = 6 * 1700 * math.pi / 4 * d**2 * (1 - 0.81) * arm
    frame = arms * (1 + 0.347 / 0.14)
    text = frame_size_warning(6, 1.9, 9.0)
    assert text is not None and f"{arm:.3g} m" in text and f"{frame:.3g} kg" in text
    for n, r, m in ((4, 0.30, 7.0), (4, 0.267, 9.0), (4, 0.45, 25.0), (6, 0.267, 9.0)):
        assert frame_size_warning(n, r, m) is None, (n, r, m)


def test_the_best_designs_limits_are_reported_with_value_limit_and_activity(tmp_path):
    """Issue 14 item 4: each physical limit of the best design with its value, its limit and
    whether it holds and binds; the values recomputed here from the stage details (tip Mach
    from rpm, C_T/sigma = T / (rho A (Omega R)^2 sigma), C-rate = I / C), the polar's limit
    cl_max / 6 in the range NACA 0012 data give at Re ~ 1e5 (cl_max 0.8-1.6)."""
    import math

    doc = _run(tmp_path, SMALL_CASE_TOML.replace("150.0", "120.0"))
    by = {c["name"]: c for c in doc["constraints"]}
    rows = doc["best_stages_detail"]
    rpm0 = rows[0]["rpm"]
    omega = rpm0 * math.pi / 30
    assert by["tip_mach"]["value"] == pytest.approx(omega * 0.30 / 340.294, rel=1e-4)
    assert by["tip_mach"]["limit"] == 0.6 and by["tip_mach"]["ok"] and not by["tip_mach"]["active"]
    thrust0 = rows[0]["weight_kg"] * 9.80665 / 4
    ct_s = thrust0 / (1.225 * math.pi * 0.09 * (omega * 0.30) ** 2) / 0.07
    assert by["blade_loading_ct_over_sigma"]["value"] == pytest.approx(ct_s, rel=1e-4)
    polar = by["blade_loading_vs_polar_cl_max"]
    cl_max = float(polar["source"].split("cl_max ")[1].split()[0])
    assert 0.8 < cl_max < 1.6 and polar["limit"] == pytest.approx(cl_max / 6, rel=2e-3)
    # no motor limits and no C-rate limit in this config: reported without a limit
    for name in ("battery_current_per_motor_A", "motor_power_W", "pack_c_rate_per_h"):
        assert by[name]["limit"] is None and by[name]["ok"] is None
    c_rate = max(r["power_W"] / 22.2 / (r["capacity_mAh"] / 1000) for r in rows)
    assert by["pack_c_rate_per_h"]["value"] == pytest.approx(c_rate, rel=1e-4)
    cap = by["pack_capacity_min_mAh"]
    assert cap["ok"] == (min(r["capacity_mAh"] for r in rows) >= cap["limit"])
    assert "hover_throttle_max" not in by  # a constant-efficiency motor has no throttle
    assert by["blade_aspect_ratio"]["value"] == pytest.approx(2 * 0.85 / (math.pi * 0.07), rel=1e-4)
    line = [ln for ln in summary_table(doc).splitlines() if ln.startswith("limits")][0]
    assert "checked" in line
