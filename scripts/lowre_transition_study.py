"""Low-Reynolds treatment, chosen from the rotor data: the transition criterion n_crit.

    python scripts/lowre_transition_study.py [--tables DIR]

Writes docs/lowre_transition.md, docs/figures/lowre_transition_errors.png and the DA4002's
SDA1075 tables at n_crit 9 and at the chosen n_crit that tests/test_lowre_transition.py reads
(tests/data/uiuc_da4002_9x6.75/sda1075_neuralfoil_ncrit*.csv). Needs NeuralFoil (the
``polargen`` extra: ``pip install -e .[polargen]``); the NeuralFoil tables are kept in
``--tables`` (default: a folder under the system's temporary directory) and reused.

What is varied and why. Below Re ~5e4 a free-transition section polar (XFOIL's e^n method, or
NeuralFoil trained on it) carries a long laminar separation bubble whose lift loss grows as Re
falls; how much depends on n_crit, the amplification factor at which the boundary layer is taken
to turn turbulent, which stands for the disturbance level of the flow the blade sees (XFOIL's
documentation, M. Drela, xfoil_doc.txt: 9 for an average wind tunnel, 4-8 for a "dirty" one).
A propeller blade on a static stand works in its own recirculating wake, so the e^9 value is not
obviously right for it. This script analyses each rotor's section with NeuralFoil at n_crit
1..9 and runs the hover BEMT at every measured rpm of four UIUC static tests. Because the rpm sets
the blades' Reynolds numbers, the rpm trend of the thrust error is what n_crit controls; its level
also depends on the section (three of the four use stand-in sections) and on the rest of the
model. So n_crit is chosen by the trend only: the value that makes the thrust error flattest
across the measured rpm range (smallest sum of squared trends), over the rotors whose stations
reach Re 5e4, i.e. run through the laminar-bubble range into attached flow (the APC 4.2x4 never
leaves it: Re <= 2.5e4, mostly below the tables' 1e4, so its trend cannot say where transition
sets in; it is reported, not used), with a leave-one-out check (each rotor's n_crit chosen from
the others). Nothing else is fitted. For scale, Mack's correlation (L. M. Mack, "Transition
prediction and linear stability theory", AGARD CP-224, 1977) ties n_crit to the free-stream
turbulence intensity Tu: n_crit = -8.43 - 2.4 ln(Tu).

Sections (coordinates): SDA1075 for the DA4002 (Deters, Ananda & Selig 2014, AIAA 2014-2151,
Table 4; tests/data/uiuc_da4002_9x6.75/sda1075_coordinates.dat), NACA 4412 (the analytic
4-digit section, standing in for APC's unpublished one, as qprop.c does) for the APC Slow Flyer
10x7 and Thin Electric 16x8, Clark Y (stagedrone_jax/data/polars/clarky_uiuc_coordinates.dat) for
the APC Free Flight 4.2x4. NeuralFoil "xlarge", Mach 0, free transition, alpha -20..20 deg in
0.5 deg steps, 15 log-spaced Re from 1e4 to 1e6, Viterna-Corrigan beyond +-20 deg (as
scripts/make_default_polar.py). Rotors and BEMT settings as in scripts/validate_bemt.py (24
Gauss-Legendre stations, Prandtl tip loss, no swirl, ISA sea level).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import tempfile

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import make_default_polar as mdp  # noqa: E402
import validate_bemt as vb  # noqa: E402  (sets jax_enable_x64)

from stagedrone_jax.aero.bemt import BemtOptions  # noqa: E402
from stagedrone_jax.io import polar_files as polar_io  # noqa: E402
from stagedrone_jax.io.geometry_files import rotor_from_uiuc_file  # noqa: E402

N_CRITS = (9, 8, 7, 6, 5, 4, 3, 2, 1)
RE_GRID = np.geomspace(1.0e4, 1.0e6, 15)
CHOICE_RE_MIN = 5.0e4  # a rotor informs the choice if its stations reach this Re
SDA1075 = vb.DATA / "uiuc_da4002_9x6.75" / "sda1075_coordinates.dat"
OUT_MD = vb.DOCS / "lowre_transition.md"
COMMAND = "python scripts/lowre_transition_study.py"


def naca4_coordinates(code: str = "4412", n_per_side: int = 161) -> np.ndarray:
    """Selig-ordered coordinates of a cambered NACA 4-digit section (unit chord, open trailing
    edge), from the standard mean line and thickness (Abbott & von Doenhoff, Theory of Wing
    Sections, 1959, section 6.4); thickness applied normal to the mean line."""
    m, p, t = int(code[0]) / 100.0, int(code[1]) / 10.0, int(code[2:]) / 100.0
    x = 0.5 * (1.0 - np.cos(np.linspace(0.0, np.pi, n_per_side)))
    poly = 0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1015 * x**4
    yt = 5.0 * t * poly
    fore = x < p
    aft = m / (1 - p) ** 2 * (1 - 2 * p + 2 * p * x - x**2)
    yc = np.where(fore, m / p**2 * (2 * p * x - x**2), aft)
    dyc = np.where(fore, 2 * m / p**2 * (p - x), 2 * m / (1 - p) ** 2 * (p - x))
    th = np.arctan(dyc)
    xu, yu = x - yt * np.sin(th), yc + yt * np.cos(th)
    xl, yl = x + yt * np.sin(th), yc - yt * np.cos(th)
    upper = np.stack([xu[::-1], yu[::-1]], axis=1)
    lower = np.stack([xl[1:], yl[1:]], axis=1)
    return np.concatenate([upper, lower])


SECTIONS = {
    "sda1075": ("SDA1075", lambda: np.loadtxt(SDA1075, skiprows=1)),
    "naca4412": ("NACA 4412", naca4_coordinates),
    "clarky": ("Clark Y", mdp.clarky_coordinates),
}


def table_path(tables: pathlib.Path, section: str, n_crit: float) -> pathlib.Path:
    return tables / f"{section}_ncrit{n_crit:g}.csv"


def write_table(path: pathlib.Path, section: str, n_crit: float) -> None:
    """One project-format polar CSV (re, alpha_deg, cl, cd) of ``section`` at ``n_crit``, made
    as ``make_default_polar.py --coordinates`` makes one (same lines, same header)."""
    from importlib.metadata import version as package_version

    name, coordinates = SECTIONS[section]
    spec = mdp.Section(
        name=name,
        out=path.name,
        coordinates=coordinates,
        coordinates_text=f"{name} coordinates (see {COMMAND})",
        re_grid=RE_GRID,
        n_crit=float(n_crit),
        symmetric=False,
        used_by="docs/lowre_transition.md",
    )
    command = f"{COMMAND} (section {section}, n_crit {n_crit:g})"
    lines = mdp.table_lines(spec, package_version("neuralfoil"), command)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


def rotors() -> list[tuple[vb.StaticRotorCase, str]]:
    """(case, section key) for the four static tests."""
    by_key = {c.key: c for c in vb.validation_rotors()}
    apc = vb.StaticRotorCase(
        key="apcff_4.2x4",
        title="APC Free Flight 4.2x4",
        rotor=rotor_from_uiuc_file(vb.APC / "apcff_4.2x4_geom.txt", radius_m=vb.APC_R, n_blades=2),
        polar=polar_io.load_polar("clarky_xfoil"),
        exp=np.loadtxt(vb.APC / "apcff_4.2x4_static_0615rd.txt", skiprows=1),
        polar_label="Clark Y xflr5 polars (n_crit 7), stand-in",
        own_polar=False,
        about=(),
        gap=None,
    )
    return [
        (by_key["da4002_9x6.75"], "sda1075"),
        (by_key["apcsf_10x7"], "naca4412"),
        (by_key["apce_16x8"], "naca4412"),
        (apc, "clarky"),
    ]


def trend(rpm: np.ndarray, err: np.ndarray) -> float:
    """Change of ``err`` [points] across the measured rpm range, from a least-squares line in
    log10(rpm): the part of the error that depends on the Reynolds number."""
    x = np.log10(rpm)
    slope = np.polyfit(x, err, 1)[0]
    return float(slope * (x.max() - x.min()))


def evaluate(case, polar, opts) -> dict:
    res = vb.static_errors(dataclasses.replace(case, polar=polar), opts)
    return dict(
        ct=float(np.mean(res["dct"])),
        ct_abs=float(np.mean(np.abs(res["dct"]))),
        ct_trend=trend(res["rpm"], res["dct"]),
        cp=float(np.mean(res["dcp"])),
        cp_abs=float(np.mean(np.abs(res["dcp"]))),
        cp_trend=trend(res["rpm"], res["dcp"]),
        dct=res["dct"],
        dcp=res["dcp"],
        rpm=res["rpm"],
        re=res["re"],
        status=res["status"],
    )


def choose(trends: dict[str, dict[float, float]], keys: list[str]) -> float:
    """The n_crit with the smallest sum of squared CT trends over ``keys``."""
    return min(N_CRITS, key=lambda n: sum(trends[k][n] ** 2 for k in keys))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tables", type=pathlib.Path, default=None, help="polar cache folder")
    args = parser.parse_args()
    from importlib.metadata import version as package_version

    tables = args.tables or pathlib.Path(tempfile.gettempdir()) / "stagedrone_lowre_tables"
    tables.mkdir(parents=True, exist_ok=True)
    for section in SECTIONS:
        for n in N_CRITS:
            path = table_path(tables, section, n)
            if not path.exists():
                print(f"NeuralFoil: {SECTIONS[section][0]} at n_crit {n}", flush=True)
                write_table(path, section, n)

    base = BemtOptions()
    snel = BemtOptions(stall_delay=True)
    cases = rotors()
    results: dict[str, dict] = {}
    for case, section in cases:
        r = {"published": evaluate(case, case.polar, base)}
        for n in N_CRITS:
            polar = polar_io.load_polar_csv(table_path(tables, section, n))
            r[n] = evaluate(case, polar, base)
            r[("snel", n)] = evaluate(case, polar, snel)
        r[("snel", "published")] = evaluate(case, case.polar, snel)
        results[case.key] = r
        print(case.key, "done", flush=True)

    keys = [c.key for c, _ in cases if results[c.key]["published"]["re"][1] >= CHOICE_RE_MIN]
    trends = {k: {n: results[k][n]["ct_trend"] for n in N_CRITS} for k in results}
    chosen = choose(trends, keys)
    loo = {k: choose(trends, [j for j in keys if j != k]) for k in keys}
    # the DA4002's tables at n_crit 9 and at the chosen value, for tests/test_lowre_transition.py
    for n in sorted({9, chosen}):
        target = vb.DATA / "uiuc_da4002_9x6.75" / f"sda1075_neuralfoil_ncrit{n}.csv"
        target.write_bytes(table_path(tables, "sda1075", n).read_bytes())
    plot(cases, results, chosen, keys)
    write_markdown(cases, results, chosen, loo, keys, trends, package_version("neuralfoil"))
    print(f"n_crit chosen: {chosen}; leave-one-out: {loo}; wrote {OUT_MD}")


def plot(cases, results, chosen, keys) -> None:
    plt = vb.plt
    fig, axes = plt.subplots(2, len(cases), figsize=(4.2 * len(cases), 7.0), sharex="col")
    cmap = plt.get_cmap("viridis")
    for j, (case, _section) in enumerate(cases):
        r = results[case.key]
        for n in N_CRITS:
            style = dict(color=cmap((n - 1) / 8.0), lw=2.4 if n == chosen else 1.0)
            label = f"n_crit {n}" + (" (chosen)" if n == chosen else "")
            axes[0, j].plot(r[n]["rpm"], r[n]["dct"], label=label, **style)
            axes[1, j].plot(r[n]["rpm"], r[n]["dcp"], **style)
        for k in (0, 1):
            key = "dct" if k == 0 else "dcp"
            axes[k, j].plot(
                r["published"]["rpm"],
                r["published"][key],
                "k--",
                lw=1.2,
                label="published polars" if k == 0 else None,
            )
            axes[k, j].axhline(0.0, color="0.6", lw=0.8)
            axes[k, j].grid(alpha=0.3)
        title = case.title.split(" static")[0].split(" (UIUC")[0]
        if case.key not in keys:
            title += f"\n(not used for the choice: station Re < {CHOICE_RE_MIN:.0e})"
        axes[0, j].set_title(title, fontsize=10)
        axes[1, j].set_xlabel("rotor speed [rpm]")
    axes[0, 0].set_ylabel("thrust error, CT model / measured - 1 [%]")
    axes[1, 0].set_ylabel("power error, CP model / measured - 1 [%]")
    axes[0, 0].legend(fontsize=7, ncol=2, loc="lower right")
    fig.suptitle(
        "Hover BEMT against four UIUC static tests: section polars from NeuralFoil at n_crit 1..9",
        fontsize=11,
    )
    fig.tight_layout()
    vb.FIG.mkdir(parents=True, exist_ok=True)
    fig.savefig(vb.FIG / "lowre_transition_errors.png", dpi=110)
    plt.close(fig)


def _row(label: str, e: dict) -> str:
    return (
        f"| {label} | {e['ct']:+.1f} % | {e['ct_abs']:.1f} % | {e['ct_trend']:+.1f} | "
        f"{e['cp']:+.1f} % | {e['cp_abs']:.1f} % | {e['cp_trend']:+.1f} |"
    )


def mack_tu_percent(n_crit: float) -> float:
    """Free-stream turbulence intensity [%] that Mack's correlation ties to ``n_crit``."""
    return 100.0 * float(np.exp(-(n_crit + 8.43) / 2.4))


def write_markdown(cases, results, chosen, loo, keys, trends, nf_version) -> None:
    lines = [
        "# Low-Reynolds treatment: the transition criterion n_crit, chosen from rotor data",
        "",
        f"Generated by `{COMMAND}` (do not edit by hand; NeuralFoil {nf_version}). The method,",
        "sections and settings are in the script's docstring; the rotors' data and citations in",
        "`tests/data/*/SOURCE.md`. Errors are model / measured - 1. *Trend* is the change of the",
        "error across the measured rpm range (a least-squares line in log rpm), in points: the",
        "part of the error that depends on the blades' Reynolds number, which is what n_crit",
        "moves. Only the trend chooses n_crit; the level also carries the stand-in sections and",
        "the rest of the model.",
        "",
        f"**Chosen: n_crit = {chosen}**: the smallest sum of squared thrust-error trends over"
        f" the rotors whose stations reach Re {CHOICE_RE_MIN:.0e} ({', '.join(keys)}).",
        "Leave-one-out (n_crit chosen from the others): "
        + ", ".join(f"{k} {v}" for k, v in loo.items())
        + ". Mack's correlation puts n_crit "
        + f"{chosen} at a turbulence intensity of {mack_tu_percent(chosen):.2f} % (n_crit 9:"
        + f" {mack_tu_percent(9):.2f} %).",
        "",
        "| n_crit | Tu (Mack) | "
        + " | ".join(f"CT trend {k} [pt]" for k in results)
        + " | sum of squares (choice rotors) |",
        "|---" * (3 + len(results)) + "|",
    ]
    for n in N_CRITS:
        total = sum(trends[k][n] ** 2 for k in keys)
        mark = " **(chosen)**" if n == chosen else ""
        lines.append(
            f"| {n}{mark} | {mack_tu_percent(n):.2f} % | "
            + " | ".join(f"{trends[k][n]:+.1f}" for k in results)
            + f" | {total:.1f} |"
        )
    lines.append("")
    for case, section in cases:
        r = results[case.key]
        lo, hi = r[chosen]["re"]
        lines += [
            f"## {case.title}",
            "",
            f"Section {SECTIONS[section][0]}; published / stand-in polars: {case.polar_label}."
            f" Station Re {lo:.0f}-{hi:.0f} at n_crit {chosen}"
            + (" (below the tables' 1e4 the lookup clamps)." if lo < RE_GRID[0] else "."),
            "",
            "| polars | mean dCT | mean abs dCT | CT trend [pt] | mean dCP | mean abs dCP |"
            " CP trend [pt] |",
            "|---|---|---|---|---|---|---|",
            _row(case.polar_label, r["published"]),
        ]
        for n in N_CRITS:
            label = f"NeuralFoil n_crit {n}" + (" **(chosen)**" if n == chosen else "")
            lines.append(_row(label, r[n]))
        lines += [
            _row(f"{case.polar_label} + Snel stall delay", r[("snel", "published")]),
            _row(f"NeuralFoil n_crit {chosen} + Snel stall delay", r[("snel", chosen)]),
            "",
        ]
    da = results["da4002_9x6.75"]
    lines += [
        "## What it means",
        "",
        "The DA4002 is the one rotor here with its own section, so it is the one issue 15's",
        "target (mean |dCT| <= 8 %, mean |dCP| <= 12 %) is meant for. With NeuralFoil at",
        f"n_crit 9 (its published XFOIL polars' value) it gives mean dCT {da[9]['ct']:+.1f} %,"
        f" dCP {da[9]['cp']:+.1f} %",
        f"(published XFOIL polars: {da['published']['ct']:+.1f} %, {da['published']['cp']:+.1f} %),"
        " an independent check",
        "of those polars. At the chosen n_crit:"
        f" mean |dCT| {da[chosen]['ct_abs']:.1f} %, mean |dCP| {da[chosen]['cp_abs']:.1f} %:"
        + (
            " the thrust target is met"
            if da[chosen]["ct_abs"] <= 8.0
            else " the thrust target is not met"
        )
        + (
            ", the power target is met."
            if da[chosen]["cp_abs"] <= 12.0
            else ", the power target is **not** met."
        ),
        "Earlier transition removes the low-rpm thrust deficit but also the laminar bubble's",
        "drag, so the power, already low, falls further: the power deficit is not a transition",
        "effect. Its candidates (not tested here): surface roughness of the printed and moulded",
        "blades, three-dimensional and hub drag, which a 2-D section polar leaves out.",
        "",
        "How to use it: `python scripts/make_default_polar.py --coordinates FILE --n-crit N`",
        "writes a NeuralFoil table for any section; the packaged `clarky` default stays at",
        "n_crit 7 (changing it would move every new config's results; the lead decides).",
        "",
        "![errors against rpm](figures/lowre_transition_errors.png)",
        "",
    ]
    OUT_MD.write_text("\n".join(lines))


if __name__ == "__main__":
    main()
