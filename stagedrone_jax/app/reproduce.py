"""``stagedrone reproduce``: run every paper case and write REPRODUCTION.md (paper vs ours).

Nothing is lost on Ctrl-C. After each case its outputs (``<case>/sweep.json``, ``sweep.csv``,
figures; each file written atomically) are complete, and only then is the case added to
``checkpoint.json`` (also written atomically). An interrupted run leaves that checkpoint, the
finished cases' outputs and a partial REPRODUCTION.md marked INCOMPLETE;
``stagedrone reproduce --resume`` reads the finished cases back from their ``sweep.json`` and
runs only the rest. A finished case is rerun when its config changed since (the checkpoint keeps
each config's SHA-256) or its outputs are not as ``manifest.json`` lists them: the manifest,
rewritten after each step, holds every output's size and SHA-256 and the hash of the config and
settings that made it, so a ``sweep.json`` copied in from elsewhere, edited or half-written is
run again (with a line saying so), never reported.

The cases of :data:`REALISTIC_RERUNS` (the M300, whose calibrated motor efficiency is outside
its physical range) are also run on realistic inputs
(:func:`~stagedrone_jax.app.calibration_check.realistic_config`) right after the case, which
re-executes its compiled sweep (same shapes); the result, ``<case>/realistic_rerun.json``, is one
of the case's outputs (manifest, resume) and is reported beside the calibrated run.

Extra report sections (co-design, losses, uncertainty, ...) plug in through
:data:`EXTRA_SECTIONS`: callables ``fn(docs, out_dir) -> str`` (Markdown) that receive the
per-case documents (``docs[case_name]`` is the ``sweep.json`` dict) and the output folder. Each
one's text is cached under ``sections/<name>.md`` and listed in the checkpoint, so a resumed run
does not redo it. Wiring one in is one line, e.g.
``EXTRA_SECTIONS.append(codesign.reproduction_section)``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib
import sys
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

from stagedrone_jax._resources import CONFIGS_DIR
from stagedrone_jax.app.calibration_check import (
    M300_MAX_FLIGHT_TIME_MIN,
    REALISTIC_MOTOR_EFFICIENCY,
    TB60_SOURCE,
    PACK_FIXED_MASS_kg,
    REALISTIC_CELL_SPECIFIC_ENERGY_Wh_kg,
    TB60_ENERGY_Wh,
    TB60_MASS_kg,
    efficiency_flag,
    efficiency_range_text,
    realistic_config,
    single_pack_energy_Wh,
)
from stagedrone_jax.app.case import run_case, write_sweep_outputs
from stagedrone_jax.io.builders import constant_efficiency
from stagedrone_jax.io.config import load_config
from stagedrone_jax.io.motor_tables import MN7005_POWER_TABLE
from stagedrone_jax.io.serialize import dumps_json
from stagedrone_jax.io.writer import (
    atomic_write_text,
    deferred_interrupts,
    raise_if_interrupted,
    read_manifest,
    remove_manifest,
    verify_output,
    write_manifest,
)
from stagedrone_jax.numerics.units import G0

CONFIG_DIR = CONFIGS_DIR
CASES = [
    "paper_7kg",
    "paper_15kg",
    "paper_25kg",
    "m300_payload",
    "m300_no_payload",
    "jain2020_verification",
]
CHECKPOINT = "checkpoint.json"
REPORT = "REPRODUCTION.md"
REALISTIC_RERUNS = ("m300_payload", "m300_no_payload")
"""Cases rerun on realistic inputs beside the calibrated run
(:func:`~stagedrone_jax.app.calibration_check.realistic_config`): same array shapes, so the rerun
re-executes the case's compiled sweep. Its document is ``<case>/realistic_rerun.json``."""
RERUN_FILE = "realistic_rerun.json"
CHECKPOINT_FORMAT = "stagedrone-reproduce-checkpoint/1"

Section = Callable[[dict, pathlib.Path], str]
EXTRA_SECTIONS: list[Section] = []
"""Report sections added by other modules (see the module docstring); run after the paper cases."""


def _losses_section(docs, out_dir, *, max_stages=None) -> str:
    from stagedrone_jax.app.losses_report import losses_report_markdown

    return losses_report_markdown(max_stages=max_stages)


def _closure_section(docs, out_dir, *, max_stages=None) -> str:
    from stagedrone_jax.app.closure_report import closure_report_markdown

    return closure_report_markdown(max_stages=max_stages)


def _parts_section(docs, out_dir, *, max_stages=None) -> str:
    from stagedrone_jax.app.closure_report import parts_report_markdown

    return parts_report_markdown(max_stages=max_stages)


def _uncertainty_section(docs, out_dir, *, max_stages=None) -> str:
    from stagedrone_jax.app.uncertainty_report import uncertainty_report_markdown

    fig_dir = pathlib.Path(out_dir) / "sections"
    fig_dir.mkdir(parents=True, exist_ok=True)
    return uncertainty_report_markdown(
        n_samples=32, max_stages=max_stages, figure_dir=fig_dir, figure_link_prefix="sections/"
    )


def _codesign_section(docs, out_dir, *, max_stages=None) -> str:
    from stagedrone_jax.app.codesign_report import codesign_report_markdown

    overrides = dict(max_stages=16, n_starts=2, n_steps=150, grid_points=4)
    if max_stages is not None:
        overrides["max_stages"] = min(16, max_stages)
    return codesign_report_markdown(out_dir=pathlib.Path(out_dir) / "codesign", **overrides)


def _calibration_section(docs, out_dir, *, max_stages=None) -> str:
    from stagedrone_jax.app.calibration_report import calibration_report_markdown

    return calibration_report_markdown()


STANDARD_SECTIONS: dict[str, tuple[Callable, str]] = {
    "losses": (_losses_section, "realistic losses and hardware (about 40 s)"),
    "closure": (_closure_section, "fixed take-off mass vs closure sizing (about 10 s)"),
    "parts": (_parts_section, "dry mass split into scaled parts; the paper's motors (about 1 min)"),
    "uncertainty": (_uncertainty_section, "Monte Carlo bands and sensitivities (about 3 min)"),
    "codesign": (_codesign_section, "co-design and free allocation per case (about 5-10 min)"),
    "calibration": (_calibration_section, "gradient fit to the MN7005 motor table (about 4 min)"),
}
DEFAULT_SECTIONS = ("losses", "closure")
"""Sections a plain ``stagedrone reproduce`` writes; ``--full`` writes all of
:data:`STANDARD_SECTIONS` (the committed docs/REPRODUCTION.md is a ``--full`` run)."""


def standard_sections(names: Sequence[str], max_stages: int | None = None) -> list[Section]:
    """The named :data:`STANDARD_SECTIONS` as report sections for :func:`reproduce`."""
    out = []
    for name in names:
        fn, _ = STANDARD_SECTIONS[name]

        def section(docs, out_dir, fn=fn):
            return fn(docs, out_dir, max_stages=max_stages)

        section.section_name = name
        out.append(section)
    return out


class ReproduceError(ValueError):
    """A problem with the output folder or its checkpoint (printed without traceback, exit 2)."""


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _gap(paper, ours) -> str:
    if isinstance(paper, (int, float)) and isinstance(ours, (int, float)) and paper:
        return f"{(ours - paper) / abs(paper) * 100:+.1f} %"
    return ""


def _row(what, paper, ours, goal=""):
    return f"| {what} | {_fmt(paper)} | {_fmt(ours)} | {_gap(paper, ours)} | {goal} |"


def _at(values, i):
    """values[i] or None when the sweep is shorter (reduced max_stages)."""
    return values[i] if 0 <= i < len(values) else None


TABLE_HEAD = ["| quantity | paper | ours | gap | goal |", "|---|---|---|---|---|"]

BY_CONSTRUCTION = "**= paper by construction**"
"""The goal-column label of a row whose "ours" equals the paper because a calibrated or derived
input was chosen to make it so (a calibration target, not a prediction)."""


class _M300Paper(NamedTuple):
    label: str
    single_min: float  # single-battery endurance [min]
    stages: int  # the optimum stage count
    best_min: float  # endurance at the optimum [min]
    gain_pct: float  # improvement over the single battery [%]


#: the paper's M300 figures (Kim & Son 2025, sec. 3.3), per case
M300_PAPER = {
    "m300_payload": _M300Paper("payload", 28.8, 2, 32.4, 12.5),
    "m300_no_payload": _M300Paper("no payload", 48.0, 3, 56.0, 16.7),
}


def _config(name: str):
    """The shipped config of case ``name`` (what the report says about its calibration)."""
    return load_config(CONFIG_DIR / f"{name}.toml")


def _mn7005_measured_W(thrust_N: float) -> float | None:
    """Electrical power [W] of the measured MN7005 KV230 + P24x7.2 table at ``thrust_N`` per
    motor, interpolated log-log between its neighbouring points (numpy: a report figure, no JAX
    dispatch); None outside the table."""
    data = np.loadtxt(MN7005_POWER_TABLE, delimiter=",", skiprows=1, ndmin=2)
    t_N, p_W = data[:, 0] * G0 / 1000.0, data[:, 1]
    if not t_N[0] <= thrust_N <= t_N[-1]:
        return None
    return float(np.exp(np.interp(np.log(thrust_N), np.log(t_N), np.log(p_W))))


def _mn7005_lines(doc) -> list[str]:
    """What the 7 kg calibration implies per motor against the measured MN7005 table (the
    paper's motor) at the case's hover thrust; nothing when the document lacks the hover figures
    or the thrust is outside the table."""
    hover = doc.get("hover_at_takeoff") or {}
    p_model = hover.get("motor_power_per_rotor_W")
    thrust = hover.get("thrust_per_rotor_N")
    single = (doc.get("single_battery") or {}).get("endurance_min")
    if p_model is None or thrust is None or single is None:
        return []
    p_meas = _mn7005_measured_W(thrust)
    if p_meas is None:
        return []
    return [
        f"At the 7 kg hover ({thrust:.2f} N per rotor) the calibrated model draws "
        f"{p_model:.1f} W per motor; the measured T-Motor MN7005 KV230 + P24x7.2 table (the "
        "paper's motor, stagedrone_jax/data/motors; log-log between its points) gives "
        f"{p_meas:.1f} W "
        f"({(p_model / p_meas - 1) * 100:+.1f} %). At the measured power one pack would fly "
        f"{single:.1f} x {p_model:.1f} / {p_meas:.1f} = {single * p_model / p_meas:.1f} min: the "
        "calibration absorbs that gap too (the assumed blade of our rotor, the W6 pack fit; "
        "the table's propeller is a P24x7.2, not the paper's rotor). The calibration section "
        "(`--full`) fits the table.",
        "",
    ]


# --------------------------------------------------------------------------------------------
# Report sections, one per paper case (each needs the cases it names)
# --------------------------------------------------------------------------------------------


def _section_7kg(docs, reruns=None) -> list[str]:
    d = docs["paper_7kg"]
    counts = d["stage_counts"]
    mass = d["total_battery_mass_kg"]
    feas = d["feasible"]
    reasons = d["infeasible_reason"]
    largest_feasible = max((c for c, f in zip(counts, feas, strict=True) if f), default=None)
    best_mass = d["best"]["total_battery_mass_kg"]
    best_stages = d["best"]["stages"]
    md = [
        "## 7 kg quadrotor (sec. 3.1), target 150 min",
        "",
        *TABLE_HEAD,
        _row(
            "single-battery endurance [min]",
            66.0,
            d["single_battery"]["endurance_min"],
            f"{BY_CONSTRUCTION} (motor efficiency calibrated to the paper's 66 min)",
        ),
        _row("optimum stage count", 13, best_stages, "within 3 stages"),
        _row("total battery mass at optimum [kg]", 5.11, best_mass, "within 3 %"),
        _row(
            "improvement vs single battery [%]",
            127.3,
            d["improvement_pct"],
            f"{BY_CONSTRUCTION}: the paper's 150 min target over our single battery, calibrated "
            "to 66 min",
        ),
        _row(
            "mean pack mass at optimum [kg]",
            0.39,
            best_mass / best_stages if best_mass is not None and best_stages else None,
            "",
        ),
        _row("total mass at I = 100 [kg]", None, _at(mass, 99), "paper: meets target"),
        _row("total mass at I = 500 [kg]", None, _at(mass, 499), "paper: fails"),
        _row("largest feasible I", 100, largest_feasible, ""),
        "",
        efficiency_range_text(_config("paper_7kg")),
        "",
        *_mn7005_lines(d),
    ]
    if len(counts) >= 500:
        md += [
            f"I = 100: {reasons[99] or 'feasible'}; I = 500: {reasons[499] or 'feasible'}.",
            "",
            "Why I = 100 cannot meet the target with the paper's own W6 fit: its intercept is",
            "0.033 kg per pack, so 100 packs carry 3.3 kg of capacity-independent mass before any",
            "energy is stored, out of a 5.25 kg budget; the energy for 150 min needs more than the",
            "remaining 1.95 kg. The paper's statement that 100 stages meet the target is therefore",
            "inconsistent with its equations as printed; we report what the equations give.",
            "",
        ]
    else:
        md += [f"(Reduced sweep: I = 1..{len(counts)} only.)", ""]
    return md


def _near_best(doc, rel: float) -> str:
    """'a..b': the stage counts whose value is within ``rel`` of the best (flatness)."""
    best = doc["best"]
    key = "total_battery_mass_kg" if doc["mode"] == "target" else "endurance_min"
    ref = best.get(key) if best else None
    if ref is None:
        return "-"
    near = [
        c
        for c, v, f in zip(doc["stage_counts"], doc[key], doc["feasible"], strict=True)
        if f and v is not None and abs(v - ref) <= rel * abs(ref)
    ]
    return f"{min(near)}..{max(near)}" if near else "-"


def _section_heavy(name, paper_mass, paper_stages, gain):
    def section(docs, reruns=None) -> list[str]:
        d = docs[name]
        return [
            f"## {name.split('_')[1]} quadrotor (sec. 3.2)",
            "",
            "E_target is not stated in the paper; it is derived as (1 + reported gain) x our",
            f"single-battery endurance = {d['target_endurance_min']} min.",
            "",
            *TABLE_HEAD,
            _row("optimum stage count", paper_stages, d["best"]["stages"], "within 4 stages"),
            _row(
                "total battery mass at optimum [kg]",
                paper_mass,
                d["best"]["total_battery_mass_kg"],
                "reported",
            ),
            _row("improvement [%]", gain, d["improvement_pct"], f"{BY_CONSTRUCTION} of E_target"),
            _row(
                "single-battery endurance [min]",
                None,
                d["single_battery"]["endurance_min"],
                "not reported",
            ),
            _row(
                "total mass at the paper's stage count [kg]",
                paper_mass,
                _at(d["total_battery_mass_kg"], paper_stages - 1),
                "",
            ),
            _row("stage counts within 0.5 % of our optimum", None, _near_best(d, 0.005), ""),
            "",
            "The optimum is very flat: every stage count in the range above needs less than",
            "0.5 % more battery than the best one, so the optimum's location is ill-conditioned.",
            "Our smaller total mass means a lower required power at this weight. The likely cause",
            "cannot be checked, because the paper's MN7005 tables are unpublished: we reuse the",
            "7 kg motor calibration (efficiency 0.877), while a real motor is less efficient",
            "near the top of its thrust range, where these heavier vehicles hover.",
            "",
            efficiency_range_text(_config(name)),
            "",
        ]

    return section


def _section_m300(docs, reruns=None) -> list[str]:
    dp, dn = docs["m300_payload"], docs["m300_no_payload"]
    pp, pn = M300_PAPER["m300_payload"], M300_PAPER["m300_no_payload"]
    md = [
        "## DJI M300 RTK (sec. 3.3), 2.7 kg of batteries, max-endurance mode",
        "",
        *TABLE_HEAD,
        _row(
            "payload: single-battery endurance [min]",
            pp.single_min,
            dp["single_battery"]["endurance_min"],
            f"{BY_CONSTRUCTION} (motor efficiency calibrated to it)",
        ),
        _row("payload: best stage count", pp.stages, dp["best"]["stages"], ""),
        _row("payload: best endurance [min]", pp.best_min, dp["best"]["endurance_min"], ""),
        _row("payload: improvement [%]", pp.gain_pct, dp["improvement_pct"], ""),
        _row(
            "no payload: single-battery endurance [min]",
            pn.single_min,
            dn["single_battery"]["endurance_min"],
            "prediction (same motor calibration)",
        ),
        _row("no payload: best stage count", pn.stages, dn["best"]["stages"], ""),
        _row("no payload: best endurance [min]", pn.best_min, dn["best"]["endurance_min"], ""),
        _row("no payload: improvement [%]", pn.gain_pct, dn["improvement_pct"], ""),
        _row(
            f"payload: endurance at {pp.stages} stages [min]",
            pp.best_min,
            _at(dp["endurance_min"], pp.stages - 1),
            "paper's optimum",
        ),
        _row(
            f"no payload: endurance at {pn.stages} stages [min]",
            pn.best_min,
            _at(dn["endurance_min"], pn.stages - 1),
            "paper's optimum",
        ),
        _row("payload: stage counts within 2 % of our best", None, _near_best(dp, 0.02), ""),
        _row("no payload: stage counts within 2 % of our best", None, _near_best(dn, 0.02), ""),
        "",
        "Our optima have more stages than the paper's, and the endurance curves are flat near",
        "them. The stage count trades the fixed mass each pack carries against the weight",
        "dropped. In the W6 fit that fixed mass is its intercept, 0.033 kg per pack.",
        "`scripts/pack_overhead_for_paper_optimum.py` adds a per-pack hardware mass",
        "(`[losses] release_mass_kg`) and finds the smallest one that moves our optimum to the",
        "paper's count: 0.10 kg with the payload and 0.06 kg without. The paper's M300 packs",
        "(TB60 class, with casing and BMS) plausibly carry that much; the paper does not state",
        "its M300 pack model.",
        "",
        "Benefit with payload smaller than without: "
        + ("yes" if (dp["improvement_pct"] or 0) < (dn["improvement_pct"] or 0) else "NO")
        + ".",
        "",
    ]
    cfg = _config("m300_payload")
    e_paper = single_pack_energy_Wh(cfg, dp["inputs"]["battery_budget_kg"])
    flag = efficiency_flag(cfg)
    budget = dp["inputs"]["battery_budget_kg"]
    eta = constant_efficiency(cfg.motor)
    single_cal = dp["single_battery"]["endurance_min"] or 0.0
    if flag is not None:
        md += [
            flag + f" Here it closes the gap between our model at a physical efficiency "
            f"({REALISTIC_MOTOR_EFFICIENCY:g}: {single_cal * REALISTIC_MOTOR_EFFICIENCY / eta:.1f}"
            f" min) and the paper's {pp.single_min:g} min on the paper's W6 pack fit, whose "
            f"packs are weak: one {budget:g} kg pack stores {e_paper:.0f} Wh under W6, where two "
            f"DJI TB60 packs of the same {2 * TB60_MASS_kg:g} kg store {2 * TB60_ENERGY_Wh:.0f} "
            f"Wh ({TB60_SOURCE}). The rerun below puts both inputs at physical values.",
            "",
        ]
    else:
        md += [efficiency_range_text(cfg), ""]
    md += _m300_realistic(docs, reruns or {}, e_paper)
    return md


def _row3(what, paper, calibrated, realistic, note=""):
    """A row of the realistic-rerun table: paper, calibrated run, rerun, rerun vs paper."""
    cells = f"{_fmt(paper)} | {_fmt(calibrated)} | {_fmt(realistic)} | {_gap(paper, realistic)}"
    return f"| {what} | {cells} | {note} |"


def _m300_realistic(docs, reruns, e_paper_Wh) -> list[str]:
    """The M300 cases rerun on realistic inputs, beside the calibrated runs, and what the
    calibration absorbed (numbers from the documents; nothing when no rerun is there)."""
    runs = [(n, docs[n], reruns[n]) for n in REALISTIC_RERUNS if n in reruns and n in docs]
    if not runs:
        return []
    budget = docs[runs[0][0]]["inputs"]["battery_budget_kg"]
    cfg = _config(runs[0][0])
    eta_cal = constant_efficiency(cfg.motor)
    e_real = single_pack_energy_Wh(realistic_config(cfg), budget)
    md = [
        "### The M300 cases rerun on realistic inputs",
        "",
        "Same vehicle, rotor, masses and sweep; two inputs changed (`stagedrone_jax.app."
        "calibration_check.realistic_config`; the rerun's full output is "
        f"`<case>/{RERUN_FILE}`):",
        "",
        f"- motor+ESC efficiency {REALISTIC_MOTOR_EFFICIENCY:g} instead of {eta_cal:g}: the 21 KDE "
        "drone motors peak at 0.82-0.91 (median 0.88), times the realistic 0.95 ESC that is "
        "0.84-0.86 at the motors' peaks, and a hover point sits at or below the peak;",
        "- packs of the DJI TB60's specific energy instead of the W6 fit: pack mass = "
        f"{PACK_FIXED_MASS_kg:g} kg (the W6 fit's per-pack intercept, kept so a stage costs the "
        "same fixed mass as in the paper) + energy / "
        f"{REALISTIC_CELL_SPECIFIC_ENERGY_Wh_kg:.1f} Wh/kg, so that a pack of the TB60's "
        f"{TB60_MASS_kg:g} kg stores its {TB60_ENERGY_Wh:g} Wh. One {budget:g} kg pack: "
        f"{e_real:.0f} Wh (W6: {e_paper_Wh:.0f} Wh; two TB60: {2 * TB60_ENERGY_Wh:.0f} Wh).",
        "",
        "| quantity | paper | calibrated (ours) | realistic inputs | realistic vs paper | note |",
        "|---|---|---|---|---|---|",
    ]
    for name, d, r in runs:
        label, p_single, p_stages, p_best, p_gain = M300_PAPER[name]
        md += [
            _row3(
                f"{label}: single-battery endurance [min]",
                p_single,
                d["single_battery"]["endurance_min"],
                r["single_battery"]["endurance_min"],
                "calibrated: " + BY_CONSTRUCTION if name == "m300_payload" else "",
            ),
            _row3(f"{label}: best stage count", p_stages, d["best"]["stages"], r["best"]["stages"]),
            _row3(
                f"{label}: best endurance [min]",
                p_best,
                d["best"]["endurance_min"],
                r["best"]["endurance_min"],
            ),
            _row3(f"{label}: improvement [%]", p_gain, d["improvement_pct"], r["improvement_pct"]),
            _row3(
                f"{label}: hover electrical power at take-off [W]",
                None,
                (d.get("hover_at_takeoff") or {}).get("electrical_power_W"),
                (r.get("hover_at_takeoff") or {}).get("electrical_power_W"),
            ),
        ]
    md.append("")
    name, d, r = runs[0]
    cal, real = d["single_battery"]["endurance_min"], r["single_battery"]["endurance_min"]
    if cal and real:
        f_energy = e_real / e_paper_Wh
        f_eta = REALISTIC_MOTOR_EFFICIENCY / eta_cal
        p_single = M300_PAPER[name].single_min
        md += [
            f"What the calibration absorbed ({M300_PAPER[name].label}). At one hover power, "
            "endurance is "
            "energy x efficiency / shaft power, so the rerun's single battery is the calibrated "
            f"one x {f_energy:.3f} (pack energy {e_real:.0f} / {e_paper_Wh:.0f} Wh) x "
            f"{f_eta:.3f} (efficiency {REALISTIC_MOTOR_EFFICIENCY:g} / {eta_cal:g}) = "
            f"{cal * f_energy * f_eta:.1f} min; the rerun gives {real:.1f} min. With the physical "
            f"efficiency alone (still the W6 packs) one pack would fly {cal * f_eta:.1f} min, "
            f"{(cal * f_eta / p_single - 1) * 100:+.0f} % against the paper's {p_single:g} min: "
            f"that shortfall is what the calibrated {eta_cal:g} makes up (our rotor and a "
            "constant efficiency against the paper's unpublished motor tables). The larger "
            f"error is the W6 fit itself: its packs store {(1 - 1 / f_energy) * 100:.0f} % less "
            "energy than TB60-class packs of the same mass, and with those our model flies "
            f"{(real / p_single - 1) * 100:+.0f} % against the paper's figure.",
            "",
        ]
    if "m300_no_payload" in reruns:
        rn = reruns["m300_no_payload"]["single_battery"]["endurance_min"]
        p_no = M300_PAPER["m300_no_payload"].single_min
        if rn:
            md += [
                f"Without payload the realistic single battery flies {rn:.1f} min against DJI's "
                f"published {M300_MAX_FLIGHT_TIME_MIN:g} min maximum flight time of the M300 RTK "
                f"with two TB60 ({(rn / M300_MAX_FLIGHT_TIME_MIN - 1) * 100:+.0f} %; like the "
                "paper, the rerun flies every pack to empty, with no reserve and no ESC, "
                f"avionics or voltage-drop losses beyond the 0.85); the paper's own {p_no:g} min, "
                f"on its W6 packs, is {(p_no / M300_MAX_FLIGHT_TIME_MIN - 1) * 100:+.0f} % against "
                "DJI's figure.",
                "",
            ]
    warn = [f"{n}: {w}" for n, _, r in runs for w in r.get("warnings", [])]
    if warn:
        md += ["Warnings of the rerun:", "", *[f"- {w}" for w in warn], ""]
    return md


def _section_jain(docs, reruns=None) -> list[str]:
    dj = docs["jain2020_verification"]
    st = dj["best_stages_detail"]

    def pack(i, key):
        return st[i][key] if i < len(st) else None

    return [
        "## Verification vs Jain et al. 2020 (sec. 2.3)",
        "",
        *TABLE_HEAD,
        _row(
            "hover power at 0.98 kg [W]",
            159.0,
            pack(0, "power_W"),
            f"{BY_CONSTRUCTION} (motor efficiency calibrated to it)",
        ),
        _row("pack 1 mass [kg]", 0.187, pack(0, "pack_mass_kg"), "within 5 %"),
        _row("pack 2 mass [kg]", 0.201, pack(1, "pack_mass_kg"), "within 5 %"),
        _row("pack 1 capacity [mAh]", 2200.0, pack(0, "capacity_mAh"), ""),
        _row("pack 2 capacity [mAh]", 2400.0, pack(1, "capacity_mAh"), ""),
        _row("total, paper's model [kg]", 0.388, dj["total_battery_mass_kg"][0], ""),
        _row(
            "total vs Jain 2020 experiment (2 x 0.19) [kg]",
            0.38,
            dj["total_battery_mass_kg"][0],
            "within 3 %",
        ),
        "",
        "Our packs come straight from the paper's W3 fit at the capacity eq. 2 gives; the paper's",
        "0.187 kg for 2.2 Ah is lighter than its own W3 at 2.2 Ah (0.194 kg), so part of the gap",
        "is in the paper's arithmetic.",
        "",
        efficiency_range_text(_config("jain2020_verification")),
        "",
    ]


CASE_SECTIONS: list[tuple[tuple[str, ...], Callable[[dict], list[str]]]] = [
    (("paper_7kg",), _section_7kg),
    (("paper_15kg",), _section_heavy("paper_15kg", 11.11, 20, 122.0)),
    (("paper_25kg",), _section_heavy("paper_25kg", 18.65, 27, 127.0)),
    (("m300_payload", "m300_no_payload"), _section_m300),
    (("jain2020_verification",), _section_jain),
]

KNOWN_DIFFERENCES = [
    "## Known model differences",
    "",
    "- Airfoil data: the paper's RANS NACA 0012 polars are unpublished; we use a NeuralFoil",
    "  NACA 0012 table (docs/polars.md).",
    "- Motor: the paper's thrust-dependent efficiency tables are unpublished; a constant",
    "  efficiency is calibrated once per vehicle (values in the configs, each with a comment on",
    "  whether it is inside the physical range; the M300's is not, and its section reruns the",
    "  case on realistic inputs).",
    "- Pitch, blade count and root cut-out are not given; one rule (best hover FM at take-off)",
    "  is applied to every case.",
    "",
]


def report_markdown(
    docs: dict,
    *,
    missing: Sequence[str] = (),
    extra: Sequence[str] = (),
    reruns: dict | None = None,
) -> str:
    """REPRODUCTION.md from the per-case documents; sections whose cases are absent are skipped
    and, when ``missing`` is non-empty, the report is marked INCOMPLETE. ``reruns``: the
    realistic-input documents of :data:`REALISTIC_RERUNS` (by case name), shown beside their
    cases."""
    md = [
        "# Reproduction of Kim & Son (2025), Drones 9(9) 616",
        "",
        "Generated by `stagedrone reproduce`. Each case's inputs, assumptions and the one",
        "calibration it uses are in `configs/<case>.toml` (written by",
        "`scripts/calibrate_cases.py`). Per-case outputs (sweep.json, sweep.csv, figures) are in",
        "the sub-folders. Gap = (ours - paper) / paper.",
        "",
        f"A goal of {BY_CONSTRUCTION} marks a calibration target: there our figure equals the",
        "paper's because a calibrated or derived input was chosen to make it so, not because the",
        "model predicts it. Each section says whether its calibrated value is inside its physical",
        "range and flags it when it is not.",
        "",
    ]
    if missing:
        md += [
            f"**INCOMPLETE**: the run was interrupted; not yet run: {', '.join(missing)}.",
            "Continue with `stagedrone reproduce --resume` and the same `--out` and options (the "
            "interrupted run printed the exact command).",
            "",
        ]
    for needs, section in CASE_SECTIONS:
        if all(n in docs for n in needs):
            md += section(docs, reruns or {})
    md += KNOWN_DIFFERENCES
    for text in extra:
        md += [text.rstrip("\n"), ""]
    return "\n".join(md) + "\n"


# --------------------------------------------------------------------------------------------
# Checkpoint
# --------------------------------------------------------------------------------------------


def _config_digest(name: str) -> str:
    return hashlib.sha256((CONFIG_DIR / f"{name}.toml").read_bytes()).hexdigest()


def _section_name(fn: Section) -> str:
    return str(getattr(fn, "section_name", getattr(fn, "__name__", "section")))


def read_checkpoint(out_dir) -> dict | None:
    """The checkpoint in ``out_dir`` (None when there is none).

    Raises:
        ReproduceError: the file exists but is not a checkpoint.
    """
    path = pathlib.Path(out_dir) / CHECKPOINT
    if not path.exists():
        return None
    try:
        ck = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ReproduceError(f"{path}: not a readable checkpoint ({exc})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ReproduceError(f"{path}: not a reproduce checkpoint (format {CHECKPOINT_FORMAT!r})")
    for key, ok, what in (
        ("completed", _str_list, "a list of case names"),
        ("completed_sections", _str_list, "a list of section names"),
        ("config_sha256", _str_dict, "a table of case name -> SHA-256"),
        ("settings", lambda v: isinstance(v, dict), "a table of settings"),
    ):
        if key in ck and not ok(ck[key]):
            raise ReproduceError(
                f"{path}: damaged checkpoint: {key!r} is not {what}; start again with --force"
            )
    return ck


def _str_list(v) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


def _str_dict(v) -> bool:
    return isinstance(v, dict) and all(isinstance(x, str) for x in v.values())


def _load_doc(out_dir: pathlib.Path, name: str, file: str = "sweep.json") -> dict | None:
    try:
        return json.loads((out_dir / name / file).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None


def _case_config(name: str, max_stages: int | None):
    """Case ``name``'s config, its sweep capped at ``max_stages`` (None: the config's own)."""
    cfg = load_config(CONFIG_DIR / f"{name}.toml")
    if max_stages is not None and max_stages < cfg.mission.max_stages:
        mission = dataclasses.replace(
            cfg.mission,
            max_stages=max_stages,
            plot_stages=tuple(s for s in cfg.mission.plot_stages if s <= max_stages) or (1,),
        )
        cfg = dataclasses.replace(cfg, mission=mission)
    return cfg


def _sha256_json(obj) -> str:
    return hashlib.sha256(dumps_json(obj).encode("utf-8")).hexdigest()


def _case_files(manifest: dict | None, name: str) -> list[str]:
    """The outputs ``manifest`` lists for case ``name`` (``name/...``)."""
    if manifest is None:
        return []
    return sorted(f for f in manifest["files"] if f.startswith(f"{name}/"))


def _untrusted_reason(out_dir, manifest, name: str, case_hash: str) -> str | None:
    """Why the outputs of finished case ``name`` cannot be trusted (None: all verified)."""
    files = _case_files(manifest, name)
    if f"{name}/sweep.json" not in files:
        files = [f"{name}/sweep.json", *files]
    for rel in files:
        reason = verify_output(out_dir, manifest, rel, case_hash)
        if reason:
            return f"{rel}: {reason}"
    return None


def reproduce(
    out_dir,
    progress: bool = True,
    *,
    cases: Sequence[str] | None = None,
    resume: bool = False,
    max_stages: int | None = None,
    extra_sections: Sequence[Section] | None = None,
) -> pathlib.Path:
    """Run the paper cases into ``out_dir`` and write REPRODUCTION.md; returns its path.

    Args:
        out_dir: output folder (created). The caller checks it may be written (``--force``).
        progress: show a progress bar.
        cases: subset of :data:`CASES` (default all), in this order.
        resume: continue from ``out_dir/checkpoint.json``: finished cases are read back.
        max_stages: cap every case's ``mission.max_stages`` (quick runs; the default is the
            configs' own values). Part of the checkpoint: a resume must use the same value.
        extra_sections: report sections after the paper cases (default :data:`EXTRA_SECTIONS`).
    Raises:
        ReproduceError: ``resume`` without a usable checkpoint, or a checkpoint made with other
            settings; an unknown case name.
        KeyboardInterrupt: re-raised after the checkpoint and a partial report are written.
    """
    out_dir = pathlib.Path(out_dir)
    cases = list(CASES if cases is None else cases)
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        raise ReproduceError(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
    sections = list(EXTRA_SECTIONS if extra_sections is None else extra_sections)
    settings = {"max_stages": max_stages, "sections": [_section_name(f) for f in sections]}
    digests = {name: _config_digest(name) for name in cases}
    # the manifest's config hashes: a case's outputs depend on its config and max_stages, the
    # report and its sections on every case and the settings
    case_hash = {
        n: _sha256_json({"config": d, "max_stages": max_stages}) for n, d in digests.items()
    }
    run_hash = _sha256_json({"configs": digests, "settings": settings})
    docs: dict[str, dict] = {}
    reruns: dict[str, dict] = {}  # REALISTIC_RERUNS: the case on realistic inputs
    files: dict[str, list[str]] = {}  # case (or "sections", REPORT) -> its outputs, relative
    done_sections: dict[str, str] = {}
    if resume:
        ck = read_checkpoint(out_dir)
        if ck is None:
            raise ReproduceError(
                f"{out_dir / CHECKPOINT}: no checkpoint to resume from; run without --resume"
            )
        if ck.get("settings") != settings:
            raise ReproduceError(
                f"{out_dir / CHECKPOINT}: made with settings {ck.get('settings')}, this run has "
                f"{settings}; resume with the same options or start again with --force"
            )
        old = ck.get("config_sha256", {})
        manifest = read_manifest(out_dir)
        for name in ck.get("completed", []):
            if name in digests and old.get(name) == digests[name]:
                reason = _untrusted_reason(out_dir, manifest, name, case_hash[name])
                doc = _load_doc(out_dir, name) if reason is None else None
                if doc is not None:
                    docs[name] = doc
                    files[name] = _case_files(manifest, name)
                    if f"{name}/{RERUN_FILE}" in files[name]:  # verified with the case
                        rerun = _load_doc(out_dir, name, RERUN_FILE)
                        if rerun is not None:
                            reruns[name] = rerun
                else:
                    print(
                        f"{out_dir / name}: not trusted ({reason or 'sweep.json unreadable'}); "
                        f"running {name} again",
                        file=sys.stderr,
                    )
        for name in ck.get("completed_sections", []):
            rel = f"sections/{name}.md"
            reason = verify_output(out_dir, manifest, rel, run_hash)
            if reason is not None:
                print(f"{out_dir / rel}: not trusted ({reason}); redoing it", file=sys.stderr)
                continue
            try:
                done_sections[name] = (out_dir / rel).read_text("utf-8")
                files.setdefault("sections", []).append(rel)
            except OSError:
                pass
    else:
        remove_manifest(out_dir)  # outputs of an earlier run are about to be replaced
    out_dir.mkdir(parents=True, exist_ok=True)

    def save_manifest() -> None:
        names = sorted({f for case in files for f in files[case]})
        per_file = {f: case_hash[c] for c in files if c in case_hash for f in files[c]}
        write_manifest(
            out_dir, "reproduce", run_hash, names, file_config_sha256=per_file, settings=settings
        )

    def save_checkpoint(complete: bool) -> None:
        ck = {
            "format": CHECKPOINT_FORMAT,
            "cases": cases,
            "completed": [c for c in cases if c in docs],
            "completed_sections": [n for n in done_sections],
            "config_sha256": digests,
            "settings": settings,
            "complete": complete,
        }
        atomic_write_text(out_dir / CHECKPOINT, dumps_json(ck))

    def run_rerun(name: str, cfg) -> None:
        """The case on realistic inputs: the same shapes, so its compiled sweep re-executes."""
        rerun = run_case(realistic_config(cfg))
        atomic_write_text(out_dir / name / RERUN_FILE, dumps_json(rerun))
        with deferred_interrupts():
            reruns[name] = rerun
            files[name] = sorted({*files[name], f"{name}/{RERUN_FILE}"})
            save_checkpoint(False)
            save_manifest()

    todo = [c for c in cases if c not in docs]
    save_checkpoint(False)
    try:
        for name in tqdm(todo, desc="paper cases", disable=not progress, unit="case"):
            cfg = _case_config(name, max_stages)
            doc = run_case(cfg)
            written = write_sweep_outputs(doc, out_dir / name)
            with deferred_interrupts():  # checkpoint and manifest agree, then a Ctrl-C
                docs[name] = doc  # only now is the case complete on disk
                files[name] = [f"{name}/{pathlib.Path(p).name}" for p in written]
                save_checkpoint(False)
                save_manifest()
            if name in REALISTIC_RERUNS:
                run_rerun(name, cfg)
        for name in cases:  # a resumed case whose rerun is not on disk (an older output set)
            if name in REALISTIC_RERUNS and name in docs and name not in reruns:
                run_rerun(name, _case_config(name, max_stages))
        for fn in sections:
            name = _section_name(fn)
            if name in done_sections:
                continue
            if progress:
                print(f"report section: {name} ...", file=sys.stderr, flush=True)
            text = fn(docs, out_dir)
            raise_if_interrupted()
            with deferred_interrupts():
                atomic_write_text(out_dir / "sections" / f"{name}.md", text)
                done_sections[name] = text
                files.setdefault("sections", []).append(f"sections/{name}.md")
                save_checkpoint(False)
                save_manifest()
    except KeyboardInterrupt:
        with deferred_interrupts(raise_after=False):  # a second Ctrl-C cannot cut this short
            missing = [c for c in cases if c not in docs]
            atomic_write_text(
                out_dir / REPORT,
                report_markdown(docs, missing=missing or ["report sections"], reruns=reruns),
            )
            save_checkpoint(False)
            save_manifest()
        raise
    extra = [done_sections[_section_name(fn)] for fn in sections]
    path = out_dir / REPORT
    with deferred_interrupts(raise_after=False):
        atomic_write_text(path, report_markdown(docs, extra=extra, reruns=reruns))
        save_checkpoint(True)
        files[REPORT] = [REPORT]
        save_manifest()  # last: the manifest of the finished set
    return path
