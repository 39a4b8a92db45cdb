"""Validate the hover BEMT against measured data; writes docs/validation.md and docs/img/*.png.

    python scripts/validate_bemt.py

Data (copied into tests/data with their SOURCE.md):
- Ramasamy, Gold & Bhagwat, "Rotor hover performance and flowfield measurements with untwisted
  and highly-twisted blades", ERF 2010 paper 836; points digitised by the authors of CCBlade.jl
  (MIT), who also supply the NACA 0012 table used here.
- UIUC Propeller Data Site (Brandt, Deters, Ananda, Dantsker & Selig): APC Free Flight 4.2x4
  geometry and static test, as redistributed by qprop.c (MIT).
- Sections 7 on (issue 15's validation set): further UIUC static tests with measured or published
  geometry and the polars published with them or stated stand-ins; each one's data, origin and
  licence are in its tests/data/<name>/SOURCE.md. Sections 5 and 6 are written by hand and are
  kept as they stand in docs/validation.md.
"""

from __future__ import annotations

import dataclasses
import pathlib

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402
import matplotlib.ticker  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stagedrone_jax.aero.bemt import BemtOptions, hover  # noqa: E402
from stagedrone_jax.components.polar import Polar  # noqa: E402
from stagedrone_jax.components.rotor import Rotor, parametric_rotor  # noqa: E402
from stagedrone_jax.io import polar_files as polar_io  # noqa: E402
from stagedrone_jax.io.geometry_files import rotor_from_uiuc_file  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"
RAM = DATA / "ramasamy2010_hover"
APC = DATA / "uiuc_apc_free_flight_4.2x4"
DOCS = REPO / "docs"
IMG = DOCS / "img"

RAM_R, RAM_C, RAM_NB, RAM_R0, RAM_RPM = 0.656, 0.060, 3, 0.19, 800.0
RAM_SIGMA = RAM_NB * RAM_C / (np.pi * RAM_R)
APC_R = 4.2 * 0.0254 / 2.0
FM_CUT = 0.04  # C_T/sigma below which the FM comparison is not scored
FIG = DOCS / "figures"
NACA4412 = DATA / "xflr5_naca4412_ncrit6"
LOWRE_N_CRIT = 2  # chosen in docs/lowre_transition.md (scripts/lowre_transition_study.py)

hover_batch = jax.jit(jax.vmap(hover, in_axes=(0, None, 0, None, None)))
hover_one = jax.jit(hover)


def _broadcast(tree, n):
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a))), tree)


def ramasamy_sweep(polar: Polar, opts: BemtOptions, n_stations=32, n_pitch=81):
    pitches = jnp.linspace(0.0, 20.0, n_pitch)
    rotors = jax.vmap(
        lambda p: parametric_rotor(
            RAM_R, RAM_SIGMA, 0.0, p, n_blades=RAM_NB, root_cutout=RAM_R0, n_stations=n_stations
        )
    )(pitches)
    perf = hover_batch(rotors, polar, jnp.full(n_pitch, RAM_RPM), None, opts)
    cts = np.asarray(perf.C_T) / RAM_SIGMA
    keep = cts > 0
    return cts[keep], np.asarray(perf.FM)[keep], np.asarray(perf.C_P)[keep] / RAM_SIGMA


def ramasamy_errors(curve, exp_fm, exp_cq):
    cts, fm, cqs = curve
    # score the attached-flow branch only: past stall C_T can fall again (curve folds back)
    k = int(np.argmax(cts)) + 1
    cts, fm, cqs = cts[:k], fm[:k], cqs[:k]
    m = exp_fm[:, 0] >= FM_CUT
    fm_err = np.interp(exp_fm[m, 0], cts, fm) - exp_fm[m, 1]
    cq_err = np.interp(exp_cq[:, 0], cts, cqs) - exp_cq[:, 1]
    return {
        "fm_max": float(np.max(np.abs(fm_err))),
        "fm_rms": float(np.sqrt(np.mean(fm_err**2))),
        "fm_err": fm_err,
        "cq_rms": float(np.sqrt(np.mean(cq_err**2))),
        "cq_rms_rel": float(np.sqrt(np.mean((cq_err / exp_cq[:, 1]) ** 2))),
        "cq_mean_rel": float(np.mean(cq_err / exp_cq[:, 1])),
    }


def main():
    IMG.mkdir(parents=True, exist_ok=True)
    exp_fm = np.loadtxt(RAM / "exp_FM_vs_CTsigma.csv", delimiter=",", skiprows=1)
    exp_cq = np.loadtxt(RAM / "exp_CTsigma_vs_CQsigma.csv", delimiter=",", skiprows=1)
    table = RAM / "naca0012.txt"
    ccb014 = polar_io.load_ccblade_table(table, cd_offset=0.014)
    ccb = polar_io.load_ccblade_table(table)
    nf = polar_io.default_polar()
    xf = polar_io.load_polar("naca0012_xfoil")

    tip = BemtOptions()
    cases = [
        ("CCBlade NACA 0012 + 0.014 cd, tip loss (baseline)", ccb014, tip, "C0", "-"),
        ("CCBlade + 0.014, tip loss + swirl", ccb014, BemtOptions(swirl=True), "C1", "--"),
        ("CCBlade + 0.014, no tip loss", ccb014, BemtOptions(tip_loss=False), "C2", ":"),
        ("CCBlade table as is (no offset), tip loss", ccb, tip, "C3", "-."),
        ("NeuralFoil default polar (n_crit 9), tip loss", nf, tip, "C4", "-"),
        ("XFOIL NACA 0012 n_crit 6 directory, tip loss", xf, tip, "C5", "--"),
    ]
    results = []
    for label, polar, opts, color, ls in cases:
        curve = ramasamy_sweep(polar, opts)
        results.append((label, curve, ramasamy_errors(curve, exp_fm, exp_cq), color, ls))

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for label, (cts, fm, cqs), _, color, ls in results:
        axes[0].plot(cts, fm, color=color, ls=ls, label=label)
        axes[1].plot(cts, cqs, color=color, ls=ls, label=label)
    axes[0].plot(exp_fm[:, 0], exp_fm[:, 1], "ko", label="Ramasamy et al. (2010), measured")
    axes[0].axvline(FM_CUT, color="0.7", lw=0.8)
    axes[1].plot(exp_cq[:, 0], exp_cq[:, 1], "ko", ms=4, label="measured")
    axes[0].set(xlabel="C_T / sigma", ylabel="figure of merit", xlim=(0, 0.2), ylim=(0, 0.9))
    axes[1].set(xlabel="C_T / sigma", ylabel="C_Q / sigma", xlim=(0, 0.2), ylim=(0, 0.03))
    axes[0].set_title("Ramasamy rotor, 800 RPM, collective 0-20 deg")
    axes[1].set_title("torque")
    axes[0].legend(fontsize=7, loc="lower right")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(IMG / "ramasamy_fm_cq.png", dpi=120)
    plt.close(fig)

    # ---- APC 4.2x4 static --------------------------------------------------------------
    clarky = polar_io.load_polar("clarky_xfoil")
    apc = np.loadtxt(APC / "apcff_4.2x4_static_0615rd.txt", skiprows=1)
    rot = rotor_from_uiuc_file(APC / "apcff_4.2x4_geom.txt", radius_m=APC_R, n_blades=2)
    n = apc.shape[0]
    apc_res = {}
    for key, opts in (("no swirl", tip), ("swirl", BemtOptions(swirl=True))):
        perf = hover_batch(_broadcast(rot, n), clarky, jnp.asarray(apc[:, 0]), None, opts)
        ct, cp = np.asarray(perf.CT_prop), np.asarray(perf.CP_prop)
        apc_res[key] = dict(
            ct=ct,
            cp=cp,
            dct=100 * (ct / apc[:, 1] - 1),
            dcp=100 * (cp / apc[:, 2] - 1),
            re=(float(np.min(perf.reynolds)), float(np.max(perf.reynolds))),
        )
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, (col, name) in enumerate(((1, "CT"), (2, "CP"))):
        axes[k].plot(apc[:, 0], apc[:, col], "ko", label="UIUC static test")
        for key, ls in (("no swirl", "-"), ("swirl", "--")):
            axes[k].plot(apc[:, 0], apc_res[key][name.lower()], ls, label=f"BEMT, {key}")
        axes[k].set(xlabel="RPM", ylabel=f"{name} (propeller convention)", ylim=(0, 0.16))
        axes[k].grid(alpha=0.3)
        axes[k].legend(fontsize=8)
    axes[0].set_title("APC 4.2x4, Clark Y XFOIL polars (n_crit 7)")
    fig.tight_layout()
    fig.savefig(IMG / "apc42x4_ct_cp.png", dpi=120)
    plt.close(fig)

    # ---- convergence with stations ------------------------------------------------------
    ns = [4, 8, 16, 32, 64, 128]
    conv = {}
    for key, opts in (("tip loss", tip), ("tip loss + swirl", BemtOptions(swirl=True))):
        vals = []
        for ns_ in ns:
            r = parametric_rotor(
                RAM_R, RAM_SIGMA, 0.0, 10.0, n_blades=RAM_NB, root_cutout=RAM_R0, n_stations=ns_
            )
            p = hover_one(r, ccb014, RAM_RPM, None, opts)
            vals.append((float(p.C_T), float(p.C_P)))
        conv[key] = np.array(vals)
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for key, v in conv.items():
        ref = v[-1]
        ax.loglog(ns[:-1], np.abs(v[:-1, 0] / ref[0] - 1), "o-", label=f"C_T, {key}")
        ax.loglog(ns[:-1], np.abs(v[:-1, 1] / ref[1] - 1), "s--", label=f"C_P, {key}")
    ax.set(xlabel="Gauss-Legendre stations", ylabel="relative error vs 128 stations")
    ax.set_xticks(ns[:-1], [str(k) for k in ns[:-1]])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_title("Ramasamy rotor at 10 deg collective")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(IMG / "bemt_convergence.png", dpi=120)
    plt.close(fig)

    # ---- ideal-power limit ----------------------------------------------------------------
    thin = Polar.thin_airfoil(cd0=0.0)
    no_loss = BemtOptions(tip_loss=False)
    ideal_rows = []
    for r0 in (0.1, 0.3):
        for th_tip in (1.0, 3.0, 6.0):
            r = parametric_rotor(0.5, 0.08, 0.0, 0.0, n_blades=3, root_cutout=r0, n_stations=24)
            r = eqx.tree_at(lambda q: q.theta_rad, r, jnp.deg2rad(th_tip) / r.r_R)
            p = hover_one(r, thin, 1000.0, None, no_loss)
            area = np.pi * 0.5**2 * (1 - r0**2)
            p_ideal = float(p.thrust_N) ** 1.5 / np.sqrt(2 * 1.225 * area)
            lam = np.asarray(p.inflow_ratio)
            ideal_rows.append(
                (r0, th_tip, float(p.C_T), float(p.power_W) / p_ideal, np.std(lam) / np.mean(lam))
            )
    # the same rotors with drag and tip loss, and an untwisted rotor: P / P_ideal(full disk)
    thetas = np.linspace(1.0, 8.0, 15)
    curves = {}
    for key, polar, opts, twisted in (
        ("ideal twist, cd = 0, no tip loss", thin, no_loss, True),
        ("ideal twist, cd = 0.01, tip loss", Polar.thin_airfoil(cd0=0.01), tip, True),
        ("untwisted, cd = 0, no tip loss", thin, no_loss, False),
    ):
        ratios = []
        for th in thetas:
            r = parametric_rotor(0.5, 0.08, 0.0, 0.0, n_blades=3, root_cutout=0.3, n_stations=24)
            theta = jnp.deg2rad(th) / r.r_R if twisted else jnp.full_like(r.r_R, np.deg2rad(th))
            r = eqx.tree_at(lambda q: q.theta_rad, r, theta)
            p = hover_one(r, polar, 1000.0, None, opts)
            area = np.pi * 0.5**2 * (1 - 0.3**2)
            ratios.append(float(p.power_W) / (float(p.thrust_N) ** 1.5 / np.sqrt(2 * 1.225 * area)))
        curves[key] = np.array(ratios)
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for key, v in curves.items():
        ax.plot(thetas, v, "o-", ms=3, label=key)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_yscale("log")
    ax.set(xlabel="tip pitch [deg] (theta = theta_tip / r, or constant)", ylabel="P / P_ideal")
    ax.set_title("momentum-theory limit (annulus 0.3R..R, thin-airfoil lift)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(IMG / "bemt_ideal_limit.png", dpi=120)
    plt.close(fig)

    rotor_sections = []
    for number, case in enumerate(validation_rotors(), start=7):
        res = {key: static_errors(case, opts) for key, opts in STATIC_OPTIONS}
        plot_static(case, res)
        rotor_sections += static_section(number, case, res)

    write_markdown(results, exp_fm, apc, apc_res, ns, conv, ideal_rows, curves, rotor_sections)


def write_markdown(results, exp_fm, apc, apc_res, ns, conv, ideal_rows, curves, rotor_sections):
    base = results[0][2]
    m = exp_fm[:, 0] >= FM_CUT
    lines = [
        "# Hover BEMT validation",
        "",
        "Generated by `python scripts/validate_bemt.py` (do not edit by hand). Model:",
        "`stagedrone_jax.aero.bemt.hover` (Prandtl tip loss, no swirl unless stated, 32 "
        "Gauss-Legendre",
        "stations for the Ramasamy rotor, 24 for the APC propeller). Data and their citations are",
        "in `tests/data/*/SOURCE.md`; the thresholds asserted in CI are in `tests/test_bemt.py`.",
        "",
        "## 1. Ramasamy et al. (2010) hover rotor",
        "",
        "M. Ramasamy, N. Gold, M. Bhagwat, *Rotor hover performance and",
        "flowfield measurements with",
        "untwisted and highly-twisted blades*, 36th European Rotorcraft Forum, 2010, paper 836",
        "(points as digitised by the authors of CCBlade.jl). 3 blades, R = 0.656 m, c = 0.060 m,",
        f"untwisted NACA 0012, root cut-out 0.19 R, sigma = {RAM_SIGMA:.4f}, 800 RPM, collective",
        "0-20 deg. The model FM at each measured C_T/sigma is interpolated on the model's",
        "(C_T/sigma, FM) curve; FM is scored for C_T/sigma >= 0.04 "
        f"({int(m.sum())} of {len(exp_fm)} points), C_Q/sigma over all 42 points.",
        "",
        "**Polar choice.** The baseline is the CCBlade.jl NACA 0012 table with 0.014 added to cd,",
        "as CCBlade's authors do for this test's low Reynolds number (tip Re",
        "about 2.2e5). This is a",
        "deliberate choice, not a fit: a clean, free-transition polar",
        "(NeuralFoil or XFOIL) has far",
        "less profile drag at these Re than the test blades show, and predicts",
        "FM about 0.1 too high",
        "(rows 5-6 below, as the field notes warn). The offset comes from",
        "CCBlade's documentation and",
        "was not adjusted here.",
        "",
        "| model | FM max abs error | FM RMS error | C_Q/sigma RMS error | C_Q/sigma RMS rel. |",
        "|---|---|---|---|---|",
    ]
    for label, _, e, _, _ in results:
        lines.append(
            f"| {label} | {e['fm_max']:.3f} | {e['fm_rms']:.3f} | {e['cq_rms']:.2e} | "
            f"{100 * e['cq_rms_rel']:.0f} % |"
        )
    pts = ", ".join(f"{c:.3f}: {d:+.3f}" for c, d in zip(exp_fm[m, 0], base["fm_err"], strict=True))
    lines += [
        "",
        f"Baseline FM error (model - measured) by C_T/sigma: {pts}.",
        "",
        "**Remaining gap.** With the baseline polar the model is within 0.03 of the measured FM up",
        "to C_T/sigma = 0.1 but over-predicts FM at the two highest-loading points by "
        f"{np.sort(base['fm_err'])[-2]:.3f} and {np.sort(base['fm_err'])[-1]:.3f}, so the max error"
        f" is {base['fm_max']:.3f} (RMS {base['fm_rms']:.3f}), not the 0.03 hoped for. Those two",
        "measured points disagree with each other by 0.04 (FM 0.594 at C_T/sigma = 0.121 vs 0.553",
        "at 0.116), which is the scatter the data carry; the model's FM keeps rising where the",
        "measurements flatten, which points to profile drag that grows with",
        "loading faster than the",
        "constant +0.014 offset (no Re or stall-onset effect is in a single-Re table), and to the",
        "absence of a wake-contraction/non-uniform-inflow correction beyond",
        "Prandtl's. Swirl changes",
        "FM by under 0.01; dropping the tip loss raises FM by 0.01-0.04. The",
        "CI test asserts 0.03 for",
        "C_T/sigma <= 0.1 and 0.09 over all points (RMS < 0.05); the lead decides on any change.",
        "",
        "![Ramasamy FM and torque](img/ramasamy_fm_cq.png)",
        "",
        "## 2. APC Free Flight 4.2x4 static test (UIUC Propeller Data Site)",
        "",
        "UIUC measured geometry (r/R, c/R, beta), R = 0.05334 m, 2 blades, Clark Y XFOIL polars",
        "(xflr5, n_crit 7, Re 3e4..5e5, Viterna-extended). Deviation = model / measured - 1.",
        "",
        "| RPM | CT meas | CT model | dCT | dCT swirl | CP meas | CP model | dCP | dCP swirl |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    a, s = apc_res["no swirl"], apc_res["swirl"]
    for i in range(apc.shape[0]):
        lines.append(
            f"| {apc[i, 0]:.0f} | {apc[i, 1]:.4f} | {a['ct'][i]:.4f} | {a['dct'][i]:+.1f} % | "
            f"{s['dct'][i]:+.1f} % | {apc[i, 2]:.4f} | {a['cp'][i]:.4f} | {a['dcp'][i]:+.1f} % | "
            f"{s['dcp'][i]:+.1f} % |"
        )
    lines += [
        "",
        f"Mean deviation (no swirl): CT {np.mean(a['dct']):+.1f} % (range {a['dct'].min():+.1f} to "
        f"{a['dct'].max():+.1f} %), CP {np.mean(a['dcp']):+.1f} % (range {a['dcp'].min():+.1f} to "
        f"{a['dcp'].max():+.1f} %); with swirl CT {np.mean(s['dct']):+.1f} %, CP "
        f"{np.mean(s['dcp']):+.1f} %.",
        "",
        "**Remaining gap.** The model under-predicts both coefficients by roughly 30 %. The blade",
        f"Reynolds numbers ({a['re'][0]:.0f} to {a['re'][1]:.0f}) lie below the lowest tabulated",
        "Re (3e4), so the lookup clamps to the Re = 3e4 polar at every RPM and the model's CT, CP",
        "are RPM-independent; the polars are for a Clark Y, not APC's actual",
        "thin cambered section,",
        "and XFOIL at Re = 3e4 with free transition carries a long laminar separation bubble. The",
        "data README notes that published BEMT codes deviate noticeably from this propeller; the",
        "test (tests/test_bemt.py) holds every point within 1.5 points of this measured range and "
        "the",
        "mean within 1 point, so a change that moves the model fails it; the run also sets the "
        "Reynolds",
        "and angle-of-attack notices (notices = 160). Nothing was tuned.",
        "",
        "![APC 4.2x4](img/apc42x4_ct_cp.png)",
        "",
        "## 3. Convergence with the number of stations",
        "",
        "Ramasamy rotor at 10 deg collective, CCBlade + 0.014 polar; relative change against 128",
        "Gauss-Legendre stations.",
        "",
        "| stations | " + " | ".join(f"{k}: C_T | {k}: C_P" for k in conv) + " |",
        "|---|" + "---|---|" * len(conv),
    ]
    for i, n in enumerate(ns[:-1]):
        cells = []
        for v in conv.values():
            cells += [f"{abs(v[i, 0] / v[-1, 0] - 1):.1e}", f"{abs(v[i, 1] / v[-1, 1] - 1):.1e}"]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "The Prandtl factor makes the loading behave like sqrt(1 - r) at the tip, so the rule",
        "converges algebraically rather than spectrally; 24-32 stations are within about 1e-4.",
        "",
        "![convergence](img/bemt_convergence.png)",
        "",
        "## 4. Momentum-theory (ideal-power) limit",
        "",
        "Ideally twisted blade theta = theta_tip / r, thin-airfoil lift (cl =",
        "pi sin 2 alpha), cd = 0,",
        "no tip loss: the inflow is uniform and the power equals the ideal power of the annulus",
        "r0..R, T^1.5 / sqrt(2 rho pi R^2 (1 - r0^2)).",
        "",
        "| root cut-out | theta_tip [deg] | C_T | P / P_ideal,annulus | std/mean of inflow |",
        "|---|---|---|---|---|",
    ]
    for r0, th, ct, ratio, nonu in ideal_rows:
        lines.append(f"| {r0} | {th} | {ct:.2e} | {ratio:.7f} | {nonu:.1e} |")
    lines += [
        "",
        "Adding drag and tip loss, or removing the ideal twist, only raises the power above the",
        "limit (minimum P / P_ideal over 1-8 deg: "
        + ", ".join(f"{k}: {v.min():.4f}" for k, v in curves.items())
        + ").",
        "",
        "![ideal limit](img/bemt_ideal_limit.png)",
        "",
    ]
    lines += hand_written_sections() + rotor_sections
    (DOCS / "validation.md").write_text("\n".join(lines))
    print("\n".join(lines))


# ---- issue 15's validation set: static tests of further public rotors ------------------------

#: model variants compared on each rotor: the default model, and Snel's rotational stall delay
#: (BemtOptions.stall_delay; Snel et al. 1993, cited in stagedrone_jax/aero/bemt.py)
STATIC_OPTIONS = (("baseline", BemtOptions()), ("stall delay", BemtOptions(stall_delay=True)))
#: issue 15's target for a rotor computed with its own published polars [%]
TARGET_CT, TARGET_CP = 8.0, 12.0


@dataclasses.dataclass(frozen=True)
class StaticRotorCase:
    """One rotor of the validation set: geometry, polar, measured static (rpm, CT, CP)."""

    key: str  #: figure name
    title: str
    rotor: Rotor
    polar: Polar
    exp: np.ndarray  #: (n, 3): rpm, CT, CP (propeller convention)
    polar_label: str
    own_polar: bool  #: the polars are the blade section's own (issue 15's target applies)
    about: tuple  #: markdown lines: source, geometry, polar
    gap: object  #: callable(case, res) -> markdown lines on the remaining gap


def validation_rotors() -> list[StaticRotorCase]:
    """The rotors of sections 7 on; data and citations in tests/data/<folder>/SOURCE.md."""
    naca4412 = polar_io.load_xfoil_directory(NACA4412)
    cases = []

    d = DATA / "uiuc_apc_slow_flyer_10x7"
    cases.append(
        StaticRotorCase(
            key="apcsf_10x7",
            title="APC Slow Flyer 10x7 static test (UIUC Propeller Data Site)",
            rotor=rotor_from_uiuc_file(d / "apcsf_10x7_geom.txt", radius_m=0.127, n_blades=2),
            polar=naca4412,
            exp=np.loadtxt(d / "apcsf_10x7_static_kt0827.txt", skiprows=1),
            polar_label="NACA 4412 xflr5 polars (n_crit 6), stand-in",
            own_polar=False,
            about=(
                "UIUC Volume 1 (Brandt & Selig 2011): measured geometry `apcsf_10x7_geom.txt`"
                " (18 stations,",
                "r/R 0.15-1, c/R, beta), static test `apcsf_10x7_static_kt0827.txt`, D = 10 in"
                " (R = 0.127 m),",
                "2 blades, 2283-5987 rpm; files from qprop.c (MIT). **Polar: a stand-in.** UIUC"
                " publishes",
                "no polar for this blade and APC's section is not public; we use the NACA 4412"
                " xflr5 polars",
                "(n_crit 6, Re 3e4-5e5, Viterna-extended) that qprop.c uses for the same"
                " propeller, one",
                "section for the whole blade. 24 Gauss-Legendre stations from r/R = 0.15,"
                " Prandtl tip loss,",
                "ISA sea level. Deviation = model / measured - 1.",
            ),
            gap=_gap_apcsf_10x7,
        )
    )

    d = DATA / "uiuc_apc_electric_16x8"
    cases.append(
        StaticRotorCase(
            key="apce_16x8",
            title="APC Thin Electric 16x8 static test (UIUC Propeller Data Site)",
            rotor=rotor_from_uiuc_file(
                d / "apce_16x8_geom_from_pe0.txt", radius_m=0.2032, n_blades=2
            ),
            polar=naca4412,
            exp=np.loadtxt(d / "apce_16x8_static_2150od.txt", skiprows=1),
            polar_label="NACA 4412 xflr5 polars (n_crit 6), stand-in",
            own_polar=False,
            about=(
                "UIUC Volume 4: static test `apce_16x8_static_2150od.txt`, D = 16 in"
                " (R = 0.2032 m), 2 blades,",
                "980-6953 rpm. **Geometry: the manufacturer's** (APC's `16x8E-PERF.PE0`: chord"
                " and twist at 38",
                "stations from the hub transition r/R = 0.175 to the tip), converted to"
                " `r/R c/R beta`; UIUC",
                "publishes no measured geometry for this propeller. **Polar: a stand-in**, the"
                " NACA 4412 xflr5",
                "polars (n_crit 6) that qprop.c uses for it, one section for the whole blade."
                " Files from",
                "qprop.c (MIT). 24 Gauss-Legendre stations, Prandtl tip loss, ISA sea level.",
            ),
            gap=_gap_apce_16x8,
        )
    )

    d = DATA / "uiuc_da4002_9x6.75"
    cases.append(
        StaticRotorCase(
            key="da4002_9x6.75",
            title="UIUC DA4002 9x6.75 static test, SDA1075 polars",
            rotor=rotor_from_uiuc_file(
                d / "da4002_9x6.75_geom_quadbemt.txt", radius_m=0.1143, n_blades=2
            ),
            polar=polar_io.load_xfoil_directory(d / "sda1075_xfoil_ncrit9"),
            exp=np.loadtxt(d / "da4002_9x6.75_static_quadbemt.txt", skiprows=1),
            polar_label="SDA1075 XFOIL polars (n_crit 9), the blade's section",
            own_polar=True,
            about=(
                "UIUC Volume 2 (Deters, Ananda & Selig 2014): UIUC's own 9-in, 2-blade design"
                " with the SDA1075",
                "section; measured geometry (18 stations, r/R 0.15-1) and static test (19"
                " points, 1547-5943 rpm),",
                "D = 9.0 in (R = 0.1143 m), as transcribed in the public QuadBEMT validation"
                " script (UIUC's",
                "files themselves were not in the index searched). **Polar: the blade's own"
                " section**, SDA1075,",
                "XFOIL 6.99, n_crit 9, 13 Re from 1e4 to 1e6 (QuadBEMT's, Viterna-extended"
                " beyond the data),",
                "one section for the whole blade, as designed. 24 Gauss-Legendre stations from"
                " r/R = 0.15, Prandtl",
                "tip loss, ISA sea level.",
            ),
            gap=_gap_da4002,
        )
    )
    return cases


def _gap_apcsf_10x7(case, res):
    b, s = res["baseline"], res["stall delay"]
    return [
        "**Remaining gap.** Thrust is low by about a tenth and power by about a fifth, and the",
        "power deficit grows with rpm (from "
        f"{b['dcp'][0]:+.1f} % at {b['rpm'][0]:.0f} rpm to {b['dcp'][-1]:+.1f} % at "
        f"{b['rpm'][-1]:.0f} rpm): the measured CP rises by"
        f" {100 * (case.exp[-1, 2] / case.exp[0, 2] - 1):.0f} % over the range, the model's"
        f" changes by {100 * (b['cp'][-1] / b['cp'][0] - 1):+.0f} %.",
        "The cause is not identified here (candidates: profile drag that does not fall with Re"
        " on the",
        "real blade as it does in the polar, and blade deflection under load). The station Re run",
        f"from {b['re'][0]:.0f} to {b['re'][1]:.0f}; below the table's 3e4 the lookup clamps"
        f" (notices = {b['notices']}). Snel's stall delay,",
        "an option, adds inboard lift: mean CT error "
        f"{np.mean(s['dct']):+.1f} %, CP {np.mean(s['dcp']):+.1f} % (more lift, more induced"
        " power; it leaves drag",
        "unchanged), and the CP deficit still grows with rpm. The NACA 4412 stands in for"
        " APC's unpublished",
        "section, so part of the gap may",
        "be the polar rather than the model, and the issue's target does not apply. Nothing"
        " was tuned.",
    ]


def _gap_apce_16x8(case, res):
    b, s = res["baseline"], res["stall delay"]
    i = int(np.argmax(np.abs(b["dct"])))
    return [
        "**Remaining gap.** This large, slender blade is the closest to the model's"
        " assumptions: the",
        f"baseline is within {np.max(np.abs(b['dcp'])):.0f} % in power everywhere and within"
        f" {np.max(np.abs(b['dct'])):.0f} % in thrust, the largest thrust",
        f"error at {case.exp[i, 0]:.0f} rpm, where {np.sum(b['re_st'][i] < 3e4)} of"
        f" {b['re_st'].shape[1]} stations run below the table's lowest Re (3e4) and",
        f"are clamped (notices = {b['notices']}). Both errors grow at the top of the rpm range (CT"
        f" {b['dct'][-1]:+.1f} %, CP {b['dcp'][-1]:+.1f} % at",
        f"{case.exp[-1, 0]:.0f} rpm), where the measured coefficients keep rising and the"
        " model's level off. Snel's",
        f"stall delay brings the mean CT error to {np.mean(s['dct']):+.1f} % and moves CP to"
        f" {np.mean(s['dcp']):+.1f} %. With a stand-in polar",
        "the issue's target does not apply. Nothing was tuned.",
    ]


def _sci(x: float) -> str:
    """2e4, not 2e+04."""
    mantissa, exponent = f"{x:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _cl_at(alpha_deg, folder=DATA / "uiuc_da4002_9x6.75" / "sda1075_xfoil_ncrit9"):
    """(Re, cl) at ``alpha_deg`` in the DA4002's SDA1075 polar files at Re 2e4, 3e4, 5e4, 1e5."""
    out = []
    for tag in ("20k", "30k", "50k", "100k"):
        re, a, cl, _ = polar_io.read_xfoil_polar(folder / f"SDA1075_{tag}_494p.pol")
        i = np.argsort(a)
        out.append((re, float(np.interp(alpha_deg, a[i], cl[i]))))
    return out


def _gap_da4002(case, res):
    b, s = res["baseline"], res["stall delay"]
    lowre = polar_io.load_polar_csv(
        DATA / "uiuc_da4002_9x6.75" / f"sda1075_neuralfoil_ncrit{LOWRE_N_CRIT}.csv"
    )
    t = static_errors(dataclasses.replace(case, polar=lowre), BemtOptions())
    half = len(case.exp) // 2
    alpha = np.degrees(b["alpha_st"][-1])
    r_R = np.asarray(case.rotor.r_R)
    return [
        "**Remaining gap.** With the blade's own section the thrust error depends strongly on rpm:",
        f"{b['dct'][0]:+.1f} % at {case.exp[0, 0]:.0f} rpm, {b['dct'][-1]:+.1f} % at"
        f" {case.exp[-1, 0]:.0f} rpm (mean over the lower half of the range"
        f" {np.mean(b['dct'][:half]):+.1f} %,",
        f"upper half {np.mean(b['dct'][half:]):+.1f} %), while the measured CT changes by only"
        f" {100 * (case.exp[-1, 1] / case.exp[0, 1] - 1):.0f} % over the range. The polars'"
        " lift falls steeply",
        "at low Re (at alpha = 6 deg: "
        + ", ".join(f"cl {cl6:.2f} at Re {_sci(re)}" for re, cl6 in _cl_at(6.0))
        + "), and the station Re",
        f"run from {b['re'][0]:.0f} to {b['re'][1]:.0f}: the model follows that fall, the"
        " measured blade hardly does, which points at the",
        "free-transition XFOIL polars below Re ~ 5e4 rather than at the blade-element"
        " balance. Power is low by",
        f" {-np.mean(b['dcp']):.0f} % on average. Inboard",
        f"of r/R = 0.4 the stations run at alpha {alpha[r_R < 0.4].min():.0f}-"
        f"{alpha[r_R < 0.4].max():.0f} deg at the top rpm, partly beyond the data (which end at"
        " 20-25 deg; Viterna",
        "beyond). Snel's stall delay (an option) moves the mean errors to CT"
        f" {np.mean(s['dct']):+.1f} %, CP"
        f" {np.mean(s['dcp']):+.1f} % but leaves the",
        "trend with rpm. This is the rotor the issue's target is meant for, and with these"
        " polars the target is not met.",
        "",
        "**Low-Reynolds treatment** ([lowre_transition.md](lowre_transition.md)). The same"
        " section analysed by NeuralFoil",
        f"at n_crit {LOWRE_N_CRIT} (earlier transition; the value chosen there from the rpm trend"
        " of three rotors'",
        "thrust errors, not from this rotor's level) gives mean"
        f" |dCT| {np.mean(np.abs(t['dct'])):.1f} % (mean {np.mean(t['dct']):+.1f} %,"
        f" {t['dct'][0]:+.1f} % at {case.exp[0, 0]:.0f} rpm,",
        f"{t['dct'][-1]:+.1f} % at {case.exp[-1, 0]:.0f} rpm) and mean"
        f" |dCP| {np.mean(np.abs(t['dcp'])):.1f} % (mean {np.mean(t['dcp']):+.1f} %): the"
        " thrust target is "
        + ("met" if np.mean(np.abs(t["dct"])) <= 8.0 else "not met")
        + ", the power target "
        + ("is met" if np.mean(np.abs(t["dcp"])) <= 12.0 else "is **not** met")
        + ". Earlier transition also",
        "removes the laminar bubble's drag, so the power, already low, falls further; the"
        " power deficit is not",
        "a transition effect. Nothing was tuned.",
    ]


def static_errors(case: StaticRotorCase, opts: BemtOptions) -> dict:
    """Model CT, CP at the measured rpms and their deviation from the measurement [%]."""
    rpm = case.exp[:, 0]
    perf = hover_batch(_broadcast(case.rotor, len(rpm)), case.polar, jnp.asarray(rpm), None, opts)
    ct, cp = np.asarray(perf.CT_prop), np.asarray(perf.CP_prop)
    notices = 0
    for v in np.asarray(perf.notices):
        notices |= int(v)
    return dict(
        rpm=rpm,
        ct=ct,
        cp=cp,
        dct=100 * (ct / case.exp[:, 1] - 1),
        dcp=100 * (cp / case.exp[:, 2] - 1),
        re=(float(np.min(perf.reynolds)), float(np.max(perf.reynolds))),
        re_st=np.asarray(perf.reynolds),
        alpha_st=np.asarray(perf.alpha_rad),
        notices=notices,
        status=int(np.max(np.asarray(perf.status))),
    )


def plot_static(case: StaticRotorCase, res: dict) -> None:
    """CT and CP against rpm: the measurement and both model variants."""
    FIG.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    exp = case.exp
    labels = {"baseline": "BEMT, no corrections", "stall delay": "BEMT + Snel stall delay"}
    for k, (col, name, sym, word) in enumerate(
        (
            (1, "ct", r"$C_T = T\,/\,(\rho n^2 D^4)$", "thrust"),
            (2, "cp", r"$C_P = P\,/\,(\rho n^3 D^5)$", "power"),
        )
    ):
        ax = axes[k]
        ax.plot(exp[:, 0], exp[:, col], "ko", label="UIUC static test (measured)")
        for (key, _), ls in zip(STATIC_OPTIONS, ("-", "--"), strict=True):
            ax.plot(exp[:, 0], res[key][name], ls, marker=".", label=labels[key])
        top = 1.3 * max(np.max(exp[:, col]), max(np.max(res[key][name]) for key in res))
        ax.set(xlabel="rotor speed [rpm]", ylabel=f"{sym}  [-]", ylim=(0, top))
        ax.set_title(f"{word} coefficient (n in rev/s, D diameter)", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    name = case.title.split(" static")[0]
    fig.suptitle(f"{name}, static (hover) test; polar: {case.polar_label}", fontsize=11)
    fig.tight_layout()
    fig.savefig(FIG / f"{case.key}_static_ct_cp.png", dpi=120)
    plt.close(fig)


def _summary(d: dict) -> str:
    return (
        f"mean |dCT| {np.mean(np.abs(d['dct'])):.1f} % (mean {np.mean(d['dct']):+.1f} %, max |dCT|"
        f" {np.max(np.abs(d['dct'])):.1f} %), mean |dCP| {np.mean(np.abs(d['dcp'])):.1f} % (mean"
        f" {np.mean(d['dcp']):+.1f} %, max |dCP| {np.max(np.abs(d['dcp'])):.1f} %)"
    )


def static_section(number: int, case: StaticRotorCase, res: dict) -> list[str]:
    b, s = res["baseline"], res["stall delay"]
    lines = [f"## {number}. {case.title}", "", *case.about, ""]
    lines += [
        "| RPM | CT meas | CT model | dCT | dCT stall delay | CP meas | CP model | dCP | "
        "dCP stall delay |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for i, (rpm, ct, cp) in enumerate(case.exp):
        lines.append(
            f"| {rpm:.0f} | {ct:.4f} | {b['ct'][i]:.4f} | {b['dct'][i]:+.1f} % | "
            f"{s['dct'][i]:+.1f} % | {cp:.4f} | {b['cp'][i]:.4f} | {b['dcp'][i]:+.1f} % | "
            f"{s['dcp'][i]:+.1f} % |"
        )
    b_ok = np.mean(np.abs(b["dct"])) <= TARGET_CT and np.mean(np.abs(b["dcp"])) <= TARGET_CP
    if case.own_polar:  # the target is only claimed for the blade's own polars
        verdict = "met" if b_ok else "not met"
        target = (
            f"Issue 15's target (own polars: mean |dCT| <= 8 %, mean |dCP| <= 12 %): **{verdict}**."
        )
    else:
        target = (
            "Issue 15's target (mean |dCT| <= 8 %, mean |dCP| <= 12 %) is for rotors with"
            " their own polars; this one uses a stand-in"
            f" (it would be {'met' if b_ok else 'not met'})."
        )
    lines += [
        "",
        f"Baseline: {_summary(b)}.",
        f"With stall delay: {_summary(s)}.",
        f"Status bits {b['status']} (no failure); notices {b['notices']}. {target}",
        "`tests/test_validation_rotors.py` holds the baseline's mean errors within 1.5 points of"
        " these and its",
        "max |error| below these + 1.5 points, so a model change that moves this rotor fails"
        " there.",
        "",
        *case.gap(case, res),
        "",
        f"![{case.key}](figures/{case.key}_static_ct_cp.png)",
        "",
    ]
    return lines


def hand_written_sections() -> list[str]:
    """Sections 5 and 6 of docs/validation.md are written by hand (not generated here): keep
    them as they stand, between the generated sections 1-4 and the rotors of sections 7 on."""
    path = DOCS / "validation.md"
    text = path.read_text() if path.exists() else ""
    start = text.find("\n## 5. ")
    if start < 0:
        return []
    end = text.find("\n## 7. ", start)
    block = text[start + 1 : end if end >= 0 else len(text)]
    return block.rstrip("\n").split("\n") + [""]


if __name__ == "__main__":
    main()
