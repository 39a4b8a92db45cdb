"""RESULTS.md and scaling.png from the benchmark results (the dict written as results.json).

The report says, per goal, the target, what was measured and whether it is met, on which machine
and when; then one table of engine figures, one of the scaling runs and the plain-vs-ours
comparison. Explanations of the numbers live in NOTES.md, not here.
"""

from __future__ import annotations

import json
import math
import pathlib

from params import GOALS, PEAK_GFLOPS_PER_CORE

DTYPES = ("float64", "float32")


def clean(x):
    """JSON-safe copy: non-finite floats -> None (standard JSON has no NaN/Infinity)."""
    if isinstance(x, dict):
        return {k: clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def fmt_s(s):
    if s is None or (isinstance(s, float) and not math.isfinite(s)):
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.0f} us"
    if s < 1.0:
        return f"{s * 1e3:.2f} ms"
    if s < 3600.0:
        return f"{s:.2f} s"
    return f"{s / 3600:.1f} h"


def _mb(mem: dict | None) -> str:
    if not mem or "total_MB" not in mem:
        return "-"
    return f"{mem['total_MB']:.{1 if mem['total_MB'] >= 1 else 2}f} MB"


def _rel(x) -> str:
    return "0" if x == 0 else f"{x:.0e}"


def _judged(out: dict) -> bool:
    """Goals are judged on the full sizes only."""
    return out["params"]["max_stages"] == 500 and out["params"]["batch"] == GOALS["batch_designs"]


# ---------------------------------------------------------------------------------------------
# goals
# ---------------------------------------------------------------------------------------------


def _batch_configs(out: dict) -> list[tuple[str, float]]:
    """(label, run time) of every measured configuration of the batch point."""
    configs = [(f"{dt}, 1 device", out["batch"].get(dt, {})) for dt in DTYPES]
    configs += [(f"{dt}, {r['devices']} devices", r) for dt, r in out.get("sharded", {}).items()]
    return [(label, r["run_median_s"]) for label, r in configs if "run_median_s" in r]


def _gradient_forms(g: dict) -> list[tuple[str, float]]:
    """(form, gradient / forward) of the gradient forms the goal is judged on: one stage count's
    objective on its own (``target_mode``) where measured, else the entry picked from the sweep
    (--quick)."""
    obj = g.get("objective")
    forms = [] if obj else [("sweep entry, reverse", g["ratio_vs_scalar_forward"])]
    if obj:
        forms.append(("target_mode masked scan, reverse", obj["ratio"]))
        if "forward_mode_ratio" in obj:
            forms.append(("target_mode masked scan, jacfwd", obj["forward_mode_ratio"]))
        if "exact" in obj:
            forms.append(("target_mode exact scan, reverse", obj["exact"]["ratio"]))
    return forms


def evaluate_goals(out: dict) -> list[dict]:
    """The goal table: one dict (goal, target, measured, met) per goal; met is None when the run
    was not at the goal's sizes (--quick)."""
    p, judged = out["params"], _judged(out)
    M, B = p["max_stages"], p["batch"]
    s64, b64 = out["single"]["float64"], out["batch"]["float64"]
    rows = []

    def add(goal, target, measured, ok, always=False):
        met = ok if (judged or always) else None
        rows.append(dict(goal=goal, target=target, measured=measured, met=met))

    run1, c1 = s64.get("run_median_s", math.inf), s64.get("compile_s", math.inf)
    add(f"one design I=1..{M}: run", "<= 10 ms", fmt_s(run1), run1 <= GOALS["single_run_s"])
    add(f"one design I=1..{M}: compile", "<= 5 s", fmt_s(c1), c1 <= GOALS["single_compile_s"])
    configs = _batch_configs(out)
    if configs:
        label, run_b = min(configs, key=lambda c: c[1])
        measured, ok = f"{fmt_s(run_b)} (best: {label})", run_b <= GOALS["batch_run_s"]
    else:
        measured, ok = "not run: " + b64.get("skipped", "?"), False
    add(f"{B} designs x I=1..{M}: run", "<= 2 s", measured, ok)
    rss = b64.get("rss_peak_MB", 0.0) - b64.get("rss_before_MB", 0.0)
    mem_b = max(b64["memory"].get("total_MB", 0.0), rss) / 1e3
    ok = mem_b <= GOALS["batch_memory_GB"]
    add(f"{B} designs x I=1..{M}: memory peak", "<= 2 GB", f"{mem_b:.3g} GB", ok)
    label, ratio = min(_gradient_forms(out["grad"]["float64"]), key=lambda f: f[1])
    ok = ratio <= GOALS["grad_over_forward"]
    add("one gradient / one forward", "<= 3x", f"{ratio:.1f}x ({label})", ok)
    cmp = out["comparison"]
    extra = " (plain time extrapolated)" if cmp["scalar_extrapolated"] else ""
    measured = (
        f"{cmp['speedup_vs_scalar']:,.0f}x scalar{extra}; "
        f"{cmp['speedup_vs_vector']:,.0f}x vectorised"
    )
    ok = cmp["speedup_vs_scalar"] >= GOALS["speedup"]
    add(f"speed-up vs plain, I=1..{p['cmp_stages']}", ">= 10,000x", measured, ok)
    worst = out["f32_vs_f64"].get("max_rel_feasible")
    measured = "-" if worst is None else f"{worst:.1e} (feasible entries)"
    ok = None if worst is None else worst <= GOALS["f32_rel"]
    add("float32 vs float64, total pack mass", "<= 1e-4 rel", measured, ok, always=True)
    return rows


# ---------------------------------------------------------------------------------------------
# RESULTS.md
# ---------------------------------------------------------------------------------------------


def _header(out: dict) -> list[str]:
    m = out["machine"]
    quick = m["mode"] == "quick"
    busy = m["loadavg_start"][0] > 1.0
    end = m.get("loadavg_end", [float("nan")])[0]
    return [
        "# Benchmarks: batched engine vs plain NumPy",
        "",
        f"- date: {m['date_utc']}; `python benchmarks/run.py{' --quick' if quick else ''}` "
        f"({m['mode']} mode{', goals not judged' if quick else ''}), {out['wall_s']:.0f} s",
        f"- machine: {m['cpu_model']}, {m['cpu_count']} cores (affinity {m['sched_affinity']}),"
        f" load {m['loadavg_start'][0]:.2f} at start, {end:.2f} at end"
        + (" - **busy at start: timings pessimistic**" if busy else ""),
        f"- software: Python {m['python']}, JAX {m['jax']} / jaxlib {m['jaxlib']}, CPU backend",
        f"- case: `{m['case']}`, target mode; float64 unless stated; compile = "
        "`jax.jit(f).lower(...).compile()`, run = median of repeats after a warm-up call",
        "",
    ]


def _goal_table(out: dict) -> list[str]:
    L = ["## Goals", "", "| goal | target | measured | met |", "|---|---|---|---|"]
    for r in evaluate_goals(out):
        met = "n/a" if r["met"] is None else ("met" if r["met"] else "**missed**")
        L.append(f"| {r['goal']} | {r['target']} | {r['measured']} | {met} |")
    return L + [""]


def _engine_rows(out: dict) -> list[tuple]:
    """(what, dtype, compile [s], run [s], memory, note) rows of the engine table."""
    p, m = out["params"], out["machine"]
    ops = out.get("op_count", {})
    peak = ops.get("peak_GFLOPs", PEAK_GFLOPS_PER_CORE * (m["cpu_count"] or 1))
    M, B = p["max_stages"], p["batch"]
    rows = []

    def add(what, dt, timing, mem="-", note=""):
        rows.append((what, dt, timing.get("compile_s"), timing.get("run_median_s"), mem, note))

    for key, what in (("single", "1 design"), ("batch", f"{B} designs (vmap)")):
        for dt in DTYPES:
            r = out[key].get(dt)
            if not r:
                continue
            mem = _mb(r["memory"])
            if "rss_peak_MB" in r:
                mem += f"; {r['rss_peak_MB']:.0f} MB"
            note = r.get("skipped", "")
            gf = ops.get(f"{key}_achieved_GFLOPs")
            if dt == "float64" and gf:
                note = f"{gf:.1f} GFLOP/s by the hand count (peak {peak:.0f})"
            add(f"`sweep_design`, {what}, I = 1..{M}", dt, r, mem, note)
    for dt in DTYPES:
        g = out["grad"].get(dt)
        if not g:
            continue
        k = g["stage_count"]
        ratios = f"{g['ratio_vs_scalar_forward']:.1f}x forward"
        if "ratio_vs_full_sweep" in g:
            ratios += f", {g['ratio_vs_full_sweep']:.1f}x full sweep"
        add(f"mass at I = {k} picked from the sweep: forward", dt, g["forward_scalar"])
        add("  its gradient (reverse, 4 design variables)", dt, g["gradient"], note=ratios)
        o = g.get("objective")
        if not o:
            continue
        vs_entry = o["max_rel_diff_vs_sweep_entry_gradient"]
        add(f"`target_mode` I = {k}, masked scan of {M}: forward", dt, o["forward"])
        add(
            "  gradient (reverse)",
            dt,
            o["gradient"],
            note=f"{o['ratio']:.1f}x forward; vs sweep-entry gradient {_rel(vs_entry)}",
        )
        if "forward_mode" in o:
            vs_rev = o["forward_mode_max_rel_diff_vs_reverse"]
            add(
                "  gradient (jacfwd)",
                dt,
                o["forward_mode"],
                note=f"{o['forward_mode_ratio']:.1f}x forward; vs reverse {_rel(vs_rev)}",
            )
        e = o.get("exact")
        if e:
            vs_m = e["gradient_max_rel_diff_vs_masked"]
            add(
                f"`target_mode` I = {k}, scan of {k}: forward",
                dt,
                e["forward"],
                note=f"value vs masked {_rel(e['value_rel_diff_vs_masked'])}",
            )
            add(
                "  gradient (reverse)",
                dt,
                e["gradient"],
                note=f"{e['ratio']:.1f}x forward; vs masked {_rel(vs_m)}",
            )
    prof = out.get("profile") or {}
    pieces = prof.get("pieces", [])
    for r in [r for r in pieces if not r["piece"].startswith(" ")]:  # the whole and its parts
        add(f"profile: {r['piece']}", "float64", r, _mb(r.get("memory")))
    for i, r in enumerate(prof.get("variants", [])):  # the first is the engine's default form
        note = f"64 designs: {fmt_s(r.get('run_64_designs_s'))}"
        if i:
            status = "equal" if r["status_equal"] else "**differ**"
            note += f"; vs default: totals {_rel(r['max_rel_diff_vs_engine'])}, statuses {status}"
        mem = f"{_mb(r.get('memory'))} (256 designs: {_mb(r.get('memory_256_designs'))})"
        add(f"profile: {r['variant']}", "float64", r, mem, note)
    for r in [r for r in pieces if r["piece"].startswith(" ")]:  # lookups inside a stage step
        add(f"profile: in a stage step, {r['piece'].strip()}", "float64", r, _mb(r.get("memory")))
    return rows


def _engine_table(out: dict) -> list[str]:
    L = [
        "## Engine",
        "",
        "| what | dtype | compile | run | memory: XLA; RSS peak | note |",
        "|---|---|---|---|---|---|",
    ]
    for what, dt, c, r, mem, note in _engine_rows(out):
        L.append(f"| {what} | {dt} | {fmt_s(c)} | {fmt_s(r)} | {mem} | {note} |")
    return L + [""]


def _scaling_table(out: dict) -> list[str]:
    M = out["params"]["max_stages"]
    L = [
        "## Scaling",
        "",
        "| series | I_max | designs | devices | dtype | compile | run | per design | "
        "XLA memory | RSS peak |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def row(series, dt, r, designs=1, devices=1):
        ran = "run_median_s" in r
        run = fmt_s(r["run_median_s"]) if ran else f"not run: {r.get('skipped', '?')}"
        per = fmt_s(r["run_median_s"] / designs) if ran else "-"
        rss = f"{r['rss_peak_MB']:.0f} MB" if "rss_peak_MB" in r else "-"
        L.append(
            f"| {series} | {r.get('max_stages', M)} | {designs} | {devices} | {dt} | "
            f"{fmt_s(r['compile_s'])} | {run} | {per} | {_mb(r.get('memory'))} | {rss} |"
        )

    for dt in DTYPES:
        for r in out["imax"].get(dt, []):
            if r not in out["designs"].get(dt, []):  # --quick: the same points as below
                row("vs I_max", dt, r)
    for dt in DTYPES:
        for r in out["designs"].get(dt, []):
            row("vs designs (vmap)", dt, r, r["designs"])
    for dt in DTYPES:
        r = out.get("sharded", {}).get(dt)
        if r:
            row("`sharded_sweep`", dt, r, r["designs"], r["devices"])
    L.append("")
    failed = out.get("failed_points", [])
    L += [f"- failed point (not fatal): {f}" for f in failed] + ([""] if failed else [])
    return L + ["![scaling](scaling.png)", ""]


def _plain_table(out: dict) -> list[str]:
    p, pl, c = out["params"], out["plain"], out["comparison"]
    n, M = p["cmp_stages"], p["max_stages"]
    ours_M = out["single"]["float64"].get("run_median_s")
    stages_M = M * (M + 1) / 2
    L = [
        f"## Plain NumPy vs ours, one design, same work ({n * (n + 1) // 2} stages for I = 1..{n})",
        "",
        f"| implementation | I = 1..{n} | per stage | I = 1..{M} | ours faster, I = 1..{n} | "
        f"ours faster, I = 1..{M} |",
        "|---|---|---|---|---|---|",
    ]
    for key, label in (("scalar", "plain, scalar station loop"), ("vector", "plain, vectorised")):
        r = pl[key]
        t_M = r["per_stage_s"] * stages_M
        ext = f" (extrapolated from I = 1..{r['measured_stage_counts']})"
        L.append(
            f"| {label} | {fmt_s(r['cmp_s'])}{ext if r['cmp_extrapolated'] else ''} | "
            f"{fmt_s(r['per_stage_s'])} | {fmt_s(t_M)} (extrapolated) | "
            f"{r['cmp_s'] / c['ours_run_s']:,.0f}x | "
            + (f"{t_M / ours_M:,.0f}x |" if ours_M else "- |")
        )
    L += [
        f"| ours, `sweep_design` (+ {fmt_s(c['ours_compile_s'])} compile once) | "
        f"{fmt_s(c['ours_run_s'])} | {fmt_s(c['ours_run_s'] / (n * (n + 1) / 2))} | "
        f"{fmt_s(ours_M)} | - | - |",
        "",
        f"Including our compile: {c['speedup_incl_compile_vs_scalar']:,.3g}x scalar, "
        f"{c['speedup_incl_compile_vs_vector']:,.3g}x vectorised. Totals, plain direct vs ours:"
        f" max |rel. diff| {c['max_rel_diff_direct_vs_ours']:.1e} over I = 1..{n} (the power-curve"
        " fit replaces the per-stage RPM solve; tests/test_benchmark_baseline.py checks the rest "
        "to rounding).",
        "",
    ]
    return L


CLI_ROWS = (  # (cli_latency.py name, shown, whether the one-design engine figure applies)
    ("sweep_paper_7kg", "`stagedrone sweep configs/paper_7kg.toml`", True),
    ("sweep_paper_15kg", "`stagedrone sweep configs/paper_15kg.toml`", True),
    ("rotor", "`stagedrone rotor configs/paper_7kg.toml --rpm 3000`", False),
    ("reproduce", "`stagedrone reproduce` (standard sections)", False),
    ("optimize_small", "`stagedrone optimize` (small case: 4 stages, 20 steps)", False),
    ("import_sweep", "`import stagedrone_jax.app.case` (the import floor)", False),
)


def _cli_wall(entry: dict, state: str) -> str:
    st = entry.get(state) or entry.get("any") or {}
    w = st.get("wall_s")
    if not w:
        return "failed" if st else "-"
    spread = "" if w["min"] == w["max"] else f" ({fmt_s(w['min'])}-{fmt_s(w['max'])})"
    return fmt_s(w["median"]) + spread


def cli_latency_table(out: dict, path) -> list[str]:
    """Engine time beside the user's wall time: "command | engine run (compiled) | whole
    process, warm cache | whole process, cold cache", from ``path`` (cli_latency.json, written
    by cli_latency.py) when it exists; nothing otherwise. Engine figures: the one-design
    I = 1..I_max run and compile of this results.json."""
    path = pathlib.Path(path)
    if not path.is_file():
        return []
    cli = json.loads(path.read_text())
    res, cm = cli["commands"], cli["machine"]
    s64 = out["single"]["float64"]
    M = out["params"]["max_stages"]
    engine = (
        f"{fmt_s(s64.get('run_median_s'))} (+ {fmt_s(s64.get('compile_s'))} compile), "
        f"one design, I = 1..{M}"
    )
    L = [
        "## Engine time vs the whole command",
        "",
        f"Whole process = wall time of the command as a user runs it (`{path.name}`, "
        f"`python benchmarks/cli_latency.py{' --quick' if cli['params']['quick'] else ''}`, "
        f"{cli['params']['repeats']} run(s), median (min-max); {cm['date_utc']}, load "
        f"{cm['loadavg_start'][0]:.2f} at start). Warm cache = the persistent compilation cache "
        "already holds the command's programs; cold = an empty cache folder.",
        "",
        "| command | engine run (compiled) | whole process, warm cache | "
        "whole process, cold cache |",
        "|---|---|---|---|",
    ]
    for name, shown, has_engine in CLI_ROWS:
        if name not in res:
            continue
        e = res[name]
        cold = _cli_wall(e, "cold") if "cold" in e else "same (no compile)"
        warm = _cli_wall(e, "warm") + " (sources edited meanwhile: invalid)" * e.get(
            "sources_changed", False
        )
        L.append(f"| {shown} | {engine if has_engine else '-'} | {warm} | {cold} |")
    e15 = res.get("sweep_paper_15kg", {})
    other = e15.get("warm_other", {}).get("wall_s")
    warm, cold = (e15.get(k, {}).get("wall_s", {}).get("median") for k in ("warm", "cold"))
    if other and warm and cold and not e15["warm_other"].get("sources_changed"):
        served = abs(other["median"] - warm) < abs(other["median"] - cold)
        L += [
            "",
            f"`sweep configs/paper_15kg.toml` with a cache warmed by paper_7kg only: "
            f"{fmt_s(other['median'])} - "
            + (
                "served by paper_7kg's programs (same shapes, other numbers)."
                if served
                else "compiled again: paper_7kg's programs do not serve it."
            ),
        ]
    eng = cli.get("engine") or {}
    nc, wc = eng.get("no_cache", {}), eng.get("warm_cache", {})
    if "compile_s" in nc:
        warm = (
            f", {fmt_s(wc['compile_s'])} from a cache its own earlier run filled"
            if "compile_s" in wc
            else ""
        )
        L += [
            "",
            f"Inside the command (`evaluate_sweep`, {nc['config']}, in-process, same run): "
            f"imports {fmt_s(nc['import_s'])}, config + models {fmt_s(nc['config_and_models_s'])},"
            f" trace + lower {fmt_s(nc['lower_s'])} (not cached), compile "
            f"{fmt_s(nc['compile_s'])}{warm}, run {fmt_s(nc['run_median_s'])}. This is the "
            "library's program, optimised; the commands compile a target-mode sweep with XLA's "
            "optimisation off, which compiles in 64-80 % of the time and runs 2-3x longer "
            "(benchmarks/NOTES.md section 14).",
        ]
    return L + [""]


def markdown(out: dict, cli_latency=None) -> str:
    """RESULTS.md; ``cli_latency``: the path of a cli_latency.json to add beside the engine."""
    L = _header(out) + _goal_table(out)
    if cli_latency is not None:
        L += cli_latency_table(out, cli_latency)
    L += _engine_table(out) + _scaling_table(out)
    return "\n".join(L + _plain_table(out))


# ---------------------------------------------------------------------------------------------
# scaling.png
# ---------------------------------------------------------------------------------------------


def _seconds_axis(ax):
    """Log axis in seconds with readable labels (1 ms, 10 ms, 1 s) instead of 10^x."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda s, _: fmt_s(s).replace(".00", "")))
    ax.yaxis.set_minor_formatter(NullFormatter())


def _count_axis(ax, ticks):
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator

    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(lambda x, _: f"{x:g}")
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())


def _line(style: dict, n_points: int) -> dict:
    """A series of two points is drawn as markers only (nothing was measured between them)."""
    return style if n_points > 2 else dict(style, ls="none")


def plot(out: dict, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from stagedrone_jax.io.writer import save_figure

    m, p = out["machine"], out["params"]
    style = {
        "float64": dict(marker="o", ls="-", color="C0"),
        "float32": dict(marker="s", ls="--", color="C1"),
    }
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    imax_ticks, design_ticks = set(), set()
    for dt in DTYPES:
        rows = [r for r in out["imax"].get(dt, []) if "run_median_s" in r]
        if not rows:
            continue
        x, t = [r["max_stages"] for r in rows], [r["run_median_s"] for r in rows]
        imax_ticks.update(x)
        ax1.loglog(x, t, label=dt, **_line(style[dt], len(x)))
    for dt in DTYPES:
        rows = [r for r in out["designs"].get(dt, []) if "run_median_s" in r]
        if not rows:
            continue
        x, t = [r["designs"] for r in rows], [r["run_median_s"] for r in rows]
        design_ticks.update(x)
        ax2.loglog(x, t, label=f"{dt}, 1 device (vmap)", **_line(style[dt], len(x)))
    for dt in DTYPES:
        r = out.get("sharded", {}).get(dt)
        if r:
            label = f"{dt}, {r['devices']} devices (sharded)"
            kw = dict(marker="^", ls="none", ms=9, mfc="none", mew=1.5, color=style[dt]["color"])
            ax2.loglog([r["designs"]], [r["run_median_s"]], label=label, **kw)
    if _judged(out):
        n, t = GOALS["batch_designs"], GOALS["batch_run_s"]
        label = f"goal: {n} designs in <= {t:g} s"
        ax2.hlines(t, n / 1.6, n * 1.6, color="red", lw=2, zorder=1, label=label)
    ax1.set(xlabel="I_max (stage counts 1..I_max)", ylabel="run time, one design")
    ax1.set_title("one design: time vs I_max")
    ax2.set(xlabel=f"designs, I = 1..{p['max_stages']}", ylabel="run time")
    ax2.set_title("time vs design count")
    for ax, ticks in ((ax1, imax_ticks), (ax2, design_ticks)):
        _seconds_axis(ax)
        if ticks:
            _count_axis(ax, sorted(ticks))
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    quick = ", --quick: small sizes" if m["mode"] == "quick" else ""
    fig.suptitle(
        f"{m['cpu_model']}, {m['cpu_count']} cores, JAX {m['jax']}, CPU "
        f"({m['date_utc'][:10]}{quick})",
        fontsize=9,
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
