"""Calibrations that say what they absorb (issue 18): the shipped configs comment every calibrated
motor efficiency with its physical range, the reproduction report labels every figure that equals
the paper by construction and flags the out-of-range calibration, and the M300 rerun on realistic
inputs agrees with a hand calculation."""

import csv
import json
import math
import re
import tomllib

import numpy as np
import pytest
from conftest import REPO

from stagedrone_jax._resources import CONFIGS_DIR
from stagedrone_jax.app import reproduce
from stagedrone_jax.app.calibration_check import (
    REALISTIC_MOTOR_EFFICIENCY,
    PACK_FIXED_MASS_kg,
    realistic_config,
)
from stagedrone_jax.app.case import MOTOR_EFFICIENCY_PEAK

#: DJI TB60 (DJI Matrice 300 RTK specifications): 274 Wh, about 1.35 kg per pack; typed here
#: from the data sheet, not imported from the code under test
TB60_WH, TB60_KG = 274.0, 1.35
#: the paper's W6 fit (Kim & Son 2025, sec. 2.2): mass [kg] = a C^2 + b C + c, C in mAh
W6 = (7e-10, 1.4e-4, 0.033)
V_6S = 6 * 3.7


def _w6_energy_Wh(mass_kg: float) -> float:
    """Energy of one W6 pack of ``mass_kg``: the positive root of the quadratic, by numpy."""
    a, b, c = W6
    roots = np.roots([a, b, c - mass_kg])
    cap = float(max(r.real for r in roots if abs(r.imag) < 1e-9))
    return cap / 1000.0 * V_6S


# ---- configs --------------------------------------------------------------------------------

_LINE = re.compile(r"^\s*efficiency\s*=\s*([-0-9.eE]+)\s*(#.*)?$")


@pytest.mark.parametrize("path", sorted(CONFIGS_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_every_calibrated_efficiency_says_whether_it_is_physical(path):
    text = path.read_text(encoding="utf-8")
    cfg = tomllib.loads(text)
    if cfg.get("motor", {}).get("model", "constant") != "constant":
        pytest.skip("no constant efficiency")
    lines = [m for m in map(_LINE.match, text.splitlines()) if m]
    assert len(lines) == 1, "one efficiency line in [motor]"
    value, comment = float(lines[0].group(1)), lines[0].group(2) or ""
    assert value == cfg["motor"]["efficiency"]
    assert "CALIBRATION" in comment, "the calibrated value carries its comment on its own line"
    if value > MOTOR_EFFICIENCY_PEAK:
        assert "OUTSIDE the physical range" in comment
        assert f"{value:g} > {MOTOR_EFFICIENCY_PEAK:g}" in comment
        assert "absorbs" in comment
    else:
        assert "inside the physical range" in comment
        assert f"<= {MOTOR_EFFICIENCY_PEAK:g}" in comment


def test_m300_comment_numbers_and_the_top_level_copies():
    """The energies the M300 comment quotes are the W6 fit's and the TB60's (recomputed here);
    configs/ at the top of the repository holds the same bytes as the package's configs."""
    text = (CONFIGS_DIR / "m300_payload.toml").read_text(encoding="utf-8")
    w6 = _w6_energy_Wh(2.7)
    assert w6 == pytest.approx(388.85, abs=0.05)
    assert f"{w6:.0f} Wh in 2.7 kg vs {2 * TB60_WH:.0f} Wh in two DJI TB60" in text
    # at a physical 0.85 (W6 packs) the single battery flies 28.8 x 0.85 / 0.9618 = 25.5 min
    shortfall = (1.0 - 0.85 / tomllib.loads(text)["motor"]["efficiency"]) * 100.0
    assert f"{shortfall:.0f} % shortfall against the paper's 28.8 min" in text
    for path in sorted(CONFIGS_DIR.glob("*.toml")):
        assert (REPO / "configs" / path.name).read_bytes() == path.read_bytes(), path.name


# ---- realistic inputs -----------------------------------------------------------------------


def test_realistic_efficiency_lies_in_the_kde_bracket_times_the_esc():
    """0.85 lies between the median and the best KDE peak motor efficiency (recomputed from the
    catalogue's circuit constants) times the 0.95 ESC of the realistic losses."""
    from stagedrone_jax.components.losses import REALISTIC
    from stagedrone_jax.io.catalogue_files import read_kde_cwru_motors

    kde = read_kde_cwru_motors()
    peak = (1.0 - np.sqrt(kde.no_load_current_A * kde.resistance_ohm / 10.0)) ** 2
    esc = REALISTIC["esc_efficiency"]
    assert float(np.median(peak)) * esc <= REALISTIC_MOTOR_EFFICIENCY <= float(peak.max()) * esc


def test_realistic_pack_stores_the_tb60_energy_at_the_tb60_mass():
    from stagedrone_jax.io.builders import build_losses, build_pack
    from stagedrone_jax.io.config import load_config

    cfg = realistic_config(load_config(CONFIGS_DIR / "m300_payload.toml"))
    assert cfg.motor.efficiency == REALISTIC_MOTOR_EFFICIENCY
    pack, hw = build_pack(cfg), float(build_losses(cfg).pack_hardware_kg)
    assert hw == pytest.approx(W6[2], abs=1e-15)  # the per-pack fixed mass is W6's intercept
    cap = pack.capacity_mAh(TB60_KG - hw)
    assert float(pack.energy_Wh(cap)) == pytest.approx(TB60_WH, rel=1e-12)
    # one pack of the whole 2.7 kg budget, by hand: (2.7 - 0.033) kg x 274 / (1.35 - 0.033) Wh/kg
    hand = (2.7 - W6[2]) * TB60_WH / (TB60_KG - W6[2])
    cap = pack.capacity_mAh(2.7 - hw)
    assert float(pack.energy_Wh(cap)) == pytest.approx(hand, rel=1e-12)


# ---- report text on small documents (no sweep) ----------------------------------------------


def _target_doc(single, improvement, best_stages, best_mass, n=3):
    return {
        "mode": "target",
        "stage_counts": list(range(1, n + 1)),
        "total_battery_mass_kg": [best_mass] * n,
        "endurance_min": [single] * n,
        "feasible": [True] * n,
        "infeasible_reason": [None] * n,
        "best": {"stages": best_stages, "total_battery_mass_kg": best_mass},
        "single_battery": {"endurance_min": single},
        "improvement_pct": improvement,
        "target_endurance_min": 100.0,
    }


def _endurance_doc(single, best_stages, best, improvement, n=3):
    return {
        "mode": "max_endurance",
        "inputs": {"battery_budget_kg": 2.7},
        "stage_counts": list(range(1, n + 1)),
        "endurance_min": [single, best, best - 1.0][:n],
        "feasible": [True] * n,
        "best": {"stages": best_stages, "endurance_min": best},
        "single_battery": {"endurance_min": single},
        "improvement_pct": improvement,
        "hover_at_takeoff": {"electrical_power_W": 800.0},
        "warnings": [],
    }


SMALL_DOCS = {
    "paper_7kg": _target_doc(66.0, 127.27, 3, 5.1),
    "paper_15kg": _target_doc(49.5, 122.0, 2, 10.2),
    "paper_25kg": _target_doc(43.1, 127.0, 2, 16.1),
    "m300_payload": _endurance_doc(28.8, 2, 33.4, 16.0),
    "m300_no_payload": _endurance_doc(47.8, 2, 60.0, 25.5),
    "jain2020_verification": {
        "best_stages_detail": [
            {"power_W": 159.0, "pack_mass_kg": 0.19, "capacity_mAh": 2200.0},
            {"power_W": 150.0, "pack_mass_kg": 0.2, "capacity_mAh": 2400.0},
        ],
        "total_battery_mass_kg": [0.39],
    },
}


def _rows(md: str, heading: str) -> dict[str, str]:
    """Table rows of the section that starts with ``heading``: quantity -> the whole row."""
    sec = md.split(heading, 1)[1].split("\n## ", 1)[0]
    return {ln.split("|")[1].strip(): ln for ln in sec.splitlines() if ln.startswith("| ")}


def test_report_labels_every_figure_equal_to_the_paper_by_construction():
    md = reproduce.report_markdown(SMALL_DOCS)
    label = "= paper by construction"
    r7 = _rows(md, "## 7 kg quadrotor")
    assert label in r7["single-battery endurance [min]"]
    assert label in r7["improvement vs single battery [%]"]
    assert label not in r7["optimum stage count"]  # a prediction
    for heading in ("## 15kg quadrotor", "## 25kg quadrotor"):
        rows = _rows(md, heading)
        assert label in rows["improvement [%]"] and label not in rows["optimum stage count"]
    rm = _rows(md, "## DJI M300 RTK")
    assert label in rm["payload: single-battery endurance [min]"]
    assert label not in rm["no payload: single-battery endurance [min]"]  # a prediction
    assert label in _rows(md, "## Verification vs Jain")["hover power at 0.98 kg [W]"]
    labelled = [ln for ln in md.splitlines() if ln.startswith("| ") and label in ln]
    assert len(labelled) == 6  # the six above, and no other row


def test_report_flags_the_out_of_range_calibration_only():
    md = reproduce.report_markdown(SMALL_DOCS)
    sections = {s.split("\n", 1)[0]: s for s in md.split("\n## ")}
    m300 = next(s for h, s in sections.items() if h.startswith("DJI M300"))
    flag = "outside its physical range"
    assert flag in m300 and f"0.9618 > {MOTOR_EFFICIENCY_PEAK:g}" in m300
    # what it absorbs, with the energies recomputed here
    assert f"stores {_w6_energy_Wh(2.7):.0f} Wh under W6" in m300
    assert f"store {2 * TB60_WH:.0f} Wh" in m300
    for h, s in sections.items():
        if h.startswith(("7 kg", "15kg", "25kg", "Verification")):
            assert flag not in s and "inside the physical range" in s, h
    assert "rerun on realistic inputs" not in md  # no rerun documents: no rerun table


def test_report_compares_the_7kg_calibration_with_the_mn7005_table():
    """The motor power the 7 kg calibration implies vs the measured table at the hover thrust
    (the table interpolated here log-log between its two neighbouring points)."""
    doc = dict(SMALL_DOCS["paper_7kg"])
    thrust_N, model_W = 7.0 * 9.80665 / 4, 162.0
    doc["hover_at_takeoff"] = {"thrust_per_rotor_N": thrust_N, "motor_power_per_rotor_W": model_W}
    text = " ".join(reproduce._mn7005_lines(doc))
    path = REPO / "stagedrone_jax" / "data" / "motors" / "tmotor_mn7005_kv230_p24x7.2_6s.csv"
    with path.open() as fh:
        pts = [(float(r["thrust_g"]), float(r["electrical_power_W"])) for r in csv.DictReader(fh)]
    g = thrust_N / 9.80665 * 1000.0
    (t0, p0), (t1, p1) = next(
        (a, b) for a, b in zip(pts, pts[1:], strict=False) if a[0] <= g <= b[0]
    )
    hand = math.exp(
        math.log(p0) + (math.log(p1) - math.log(p0)) * math.log(g / t0) / math.log(t1 / t0)
    )
    shown = float(re.search(r"P24x7\.2 table .*? gives ([0-9.]+) W", text).group(1))
    assert shown == pytest.approx(hand, abs=0.051)
    assert hand == pytest.approx(142.0, abs=1.0)  # the issue's figure
    # and the monotone cubic the motor model uses agrees to well within the table's scatter
    from stagedrone_jax.io.motor_tables import mn7005_power_table

    assert shown == pytest.approx(float(mn7005_power_table().power_at(thrust_N)), rel=0.005)
    one_pack = float(re.search(r"= ([0-9.]+) min", text).group(1))
    assert one_pack == pytest.approx(66.0 * model_W / shown, abs=0.06)


# ---- the rerun itself (sweeps: slow) --------------------------------------------------------


@pytest.mark.slow  # two M300 cases at 3 stages, their reruns and figures: about 30 s
def test_m300_rerun_matches_a_hand_calculation_and_survives_resume(tmp_path, monkeypatch):
    from stagedrone_jax.analyses.case import _evaluate_sweep

    out = tmp_path / "r"
    cases = ["m300_payload", "m300_no_payload"]
    sizes = []
    real_run_case = reproduce.run_case

    def counting(cfg):
        doc = real_run_case(cfg)
        sizes.append((cfg.case.name, _evaluate_sweep._cache_size()))
        return doc

    monkeypatch.setattr(reproduce, "run_case", counting)
    reproduce.reproduce(out, progress=False, cases=cases, max_stages=3, extra_sections=[])
    # each rerun re-executes its case's compiled sweep (same shapes): no new program
    assert [n for n, _ in sizes] == [
        "m300_payload",
        "m300_payload_realistic",
        "m300_no_payload",
        "m300_no_payload_realistic",
    ]
    assert sizes[1][1] == sizes[0][1] and sizes[3][1] == sizes[2][1]

    for name in cases:
        cal = json.loads((out / name / "sweep.json").read_text())
        real = json.loads((out / name / reproduce.RERUN_FILE).read_text())
        p_cal = cal["hover_at_takeoff"]["electrical_power_W"]
        p_real = real["hover_at_takeoff"]["electrical_power_W"]
        # same rotor and hover: the electrical power scales with 1 / efficiency
        assert p_real == pytest.approx(p_cal * 0.9618 / REALISTIC_MOTOR_EFFICIENCY, rel=1e-5)
        # single pack: (budget - fixed mass) x TB60 cell-level Wh/kg x 60 / hover power
        e_real = (2.7 - PACK_FIXED_MASS_kg) * TB60_WH / (TB60_KG - W6[2])
        assert real["single_battery"]["endurance_min"] == pytest.approx(
            e_real * 60.0 / p_real, rel=1e-4
        )
        assert cal["single_battery"]["endurance_min"] == pytest.approx(
            _w6_energy_Wh(2.7) * 60.0 / p_cal, rel=1e-4
        )
        # the best stage count is the longest-flying one of the sweep
        e = real["endurance_min"]
        assert real["best"]["stages"] == real["stage_counts"][int(np.argmax(e))]
    assert cal["single_battery"]["endurance_min"] == pytest.approx(47.8, abs=0.5)

    report = (out / "REPRODUCTION.md").read_text()
    assert "### The M300 cases rerun on realistic inputs" in report
    rows = _rows(report, "### The M300 cases rerun")
    single = json.loads((out / "m300_payload" / reproduce.RERUN_FILE).read_text())
    assert (
        f"{single['single_battery']['endurance_min']:.4g}"
        in rows["payload: single-battery endurance [min]"]
    )

    # a resume reads the reruns back (verified by the manifest) and computes nothing
    def refuse(cfg):
        raise AssertionError(f"ran {cfg.case.name} again")

    monkeypatch.setattr(reproduce, "run_case", refuse)
    reproduce.reproduce(
        out, progress=False, cases=cases, max_stages=3, extra_sections=[], resume=True
    )
    assert (out / "REPRODUCTION.md").read_text() == report


@pytest.mark.parametrize("eta", [0.877, 0.9618])
def test_calibration_section_says_whether_the_config_efficiency_is_physical(eta):
    from stagedrone_jax.app.calibration_report import calibration_markdown

    point = {"status": 0, "thrust_g": 1750.0, "measured_W": 142.0, "residual_pct": 0.5}
    fit = {
        "label": "efficiency only",
        "parameters": {"efficiency": {"value": 0.88, "std": 0.01, "unit": "-"}},
        "fixed": {},
        "correlation": [[1.0]],
        "converged": True,
        "out_of_range": [],
        "points": [point],
        "rms_residual_pct": 0.5,
        "rms_residual_W": 0.7,
        "max_abs_residual_pct": 0.5,
        "n_steps": 5,
    }
    doc = {
        "case": "paper_7kg",
        "table": "builtin",
        "thrust_range_N": [13.8, 46.0],
        "rotor": {
            "radius_m": 0.3048,
            "solidity": 0.07,
            "twist_deg": 25.0,
            "n_blades": 2,
            "root_cutout": 0.15,
            "note": "assumed",
        },
        "nominal_pitch_075_deg": 12.1,
        "fits": [fit],
        "config_comparison": {
            "config_efficiency": eta,
            "hover_thrust_per_rotor_N": 17.16,
            "hover_thrust_per_rotor_g": 1750.0,
            "inside_table": False,
        },
    }
    md = calibration_markdown(doc)
    if eta > MOTOR_EFFICIENCY_PEAK:
        assert f"outside its physical range:** the config's {eta:g} > 0.91" in md
    else:
        assert f"The config's {eta:g} is inside the physical range (<= 0.91" in md
    assert "equals the paper's by construction" in md
