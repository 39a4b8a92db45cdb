"""Figures of a case: power vs time, the stage-count sweep, Monte Carlo bands.

matplotlib is imported on first use, and only its object-oriented core (a ``Figure`` on an Agg
canvas, no pyplot, no global state, no display): a command that writes no figure never pays for
it, and one that does skips pyplot's import.
"""

from __future__ import annotations

import pathlib

import numpy as np

from stagedrone_jax.io.writer import deferred_interrupts, save_figure

__all__ = ["case_figures", "new_figure", "plot_case", "plot_uncertainty"]


def new_figure(nrows: int = 1, ncols: int = 1, **subplots_kw):
    """(figure, axes) on an Agg canvas, like ``pyplot.subplots`` (``figsize`` etc. accepted)."""
    with deferred_interrupts():  # a Ctrl-C inside a C extension's import is an ImportError
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

    fig_kw = {k: subplots_kw.pop(k) for k in ("figsize", "dpi", "layout") if k in subplots_kw}
    fig = Figure(**fig_kw)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **subplots_kw)


def _save(fig, path: pathlib.Path) -> pathlib.Path:
    return save_figure(fig, path, dpi=110, bbox_inches="tight")


def plot_case(doc, out_dir) -> list[pathlib.Path]:
    """Required power vs time for the plotted stage counts (paper Figs 9, 12, 13) and total
    battery mass vs stage count (Fig 10), and the Monte Carlo bands where the document has
    them. Written atomically (temp file + rename)."""
    out_dir = pathlib.Path(out_dir)
    return [draw(doc, out_dir) for draw in case_figures(doc)]


def case_figures(doc) -> list:
    """The figures :func:`plot_case` draws, in order, as functions ``draw(doc, out_dir) ->
    path``: each draws and writes one figure and shares nothing with the others, so they can be
    drawn in any order or at once (the figure worker draws them in parallel)."""
    draws = [_power_vs_time, _battery_mass_vs_stages]
    if doc.get("uncertainty"):
        draws.append(_uncertainty_bands)
    return draws


def _power_vs_time(doc, out_dir: pathlib.Path) -> pathlib.Path:
    fig, ax = new_figure(figsize=(7, 4.2))
    best = doc["best"]["stages"]
    curves = dict(doc["power_vs_time"])
    if best and str(best) not in curves:  # the answer is always drawn
        curves[str(best)] = doc["best_stages_detail"]
    counts_list = doc["stage_counts"]

    def feasible(n: str) -> bool:
        return int(n) in counts_list and bool(doc["feasible"][counts_list.index(int(n))])

    for j, (n, rows) in enumerate(sorted(curves.items(), key=lambda kv: int(kv[0]))):
        t, p = [], []
        for row in rows:
            if row["duration_min"] is None or row["power_W"] is None:
                continue
            t += [row["start_min"], row["start_min"] + row["duration_min"]]
            p += [row["power_W"], row["power_W"]]
        if not t:
            continue
        label = f"{n} stage{'s' if n != '1' else ''}"
        style = {"color": f"C{j % 10}", "lw": 1.3}
        if n == str(best):
            label += " (best)"
            style["lw"] = 2.6
        elif not feasible(n):
            label += " (infeasible)"
            style.update(ls="--", lw=1.0, alpha=0.6)
        ax.plot(t, p, label=label, **style)
    ax.set_xlabel("flight time [min]")
    ax.set_ylabel("required electrical power [W]")
    ax.set_title(f"{doc['case']}: required power vs time")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, out_dir / "power_vs_time.png")


def _battery_mass_vs_stages(doc, out_dir: pathlib.Path) -> pathlib.Path:
    fig, ax = new_figure(figsize=(7, 4.2))
    counts = np.asarray(doc["stage_counts"])
    feas = np.asarray(doc["feasible"])
    if doc["mode"] == "max_endurance":
        y = np.array([np.nan if v is None else v for v in doc["endurance_min"]], float)
        ax.set_ylabel("max endurance [min]")
    else:
        y = np.array([np.nan if v is None else v for v in doc["total_battery_mass_kg"]], float)
        ax.set_ylabel("total battery mass [kg]")
        ax.axhline(doc["inputs"]["battery_budget_kg"], color="k", ls="--", lw=1, label="budget")
    ax.plot(counts, y, color="C0", lw=1.2)
    ax.plot(counts[~feas], y[~feas], "x", color="C3", ms=3, label="infeasible")
    if doc["best"]["stages"]:
        b = doc["best"]["stages"]
        ax.plot([b], [y[counts.tolist().index(b)]], "o", color="C2", label=f"best: {b} stages")
    if doc["mode"] != "max_endurance":
        # a runaway tail (hundreds of kg at large I) would flatten the region that matters, near
        # the budget: the axis stops at 4 x the budget and the counts beyond it are marked
        top = 4.0 * doc["inputs"]["battery_budget_kg"]
        off = np.isfinite(y) & (y > top)
        if off.any():
            ax.set_ylim(0.0, top)
            ax.plot(
                counts[off],
                np.full(off.sum(), 0.985 * top),
                "^",
                color="C3",
                ms=4,
                label=f"off scale (up to {np.nanmax(y):.3g} kg)",
            )
    ax.set_xscale("log")
    ax.set_xlabel("number of battery stages I")
    ax.set_title(f"{doc['case']}: stage-count sweep")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return _save(fig, out_dir / "battery_mass_vs_stages.png")


def _uncertainty_bands(doc, out_dir: pathlib.Path) -> pathlib.Path:
    mc = doc["uncertainty"]
    key = "endurance_min" if mc["quantity"] == "endurance_min" else "total_battery_mass_kg"
    idx = {c: i for i, c in enumerate(doc["stage_counts"])}
    nominal = {
        "counts": mc["stage_counts"],
        "values": [
            np.nan if doc[key][idx[c]] is None else doc[key][idx[c]] for c in mc["stage_counts"]
        ],
    }
    return plot_uncertainty(mc, nominal, doc["case"], out_dir / "uncertainty_bands.png")


def plot_uncertainty(mc: dict, nominal: dict | None, title: str, path) -> object:
    """Median and 5-95 % band of the Monte Carlo quantity vs stage count, with the probability
    of meeting the target on a second axis. Written atomically."""
    counts = np.asarray(mc["stage_counts"])

    def arr(key):
        return np.array([np.nan if v is None else v for v in mc[key]], float)

    fig, ax = new_figure(figsize=(7, 4.2))
    ax.fill_between(counts, arr("p05"), arr("p95"), color="C0", alpha=0.25, label="5-95 %")
    ax.plot(counts, arr("p50"), color="C0", lw=1.4, label="median")
    if nominal is not None:
        ax.plot(nominal["counts"], nominal["values"], "k--", lw=1, label="nominal")
    label = (
        "total battery mass [kg]"
        if mc["quantity"] == "total_battery_mass_kg"
        else ("max endurance [min]")
    )
    ax.set_ylabel(label)
    ax.set_xlabel("number of battery stages I")
    if counts.max() > 20:
        ax.set_xscale("log")
    ax.grid(alpha=0.3, which="both")
    if mc.get("p_meets_target") is not None:
        ax2 = ax.twinx()
        ax2.plot(counts, mc["p_meets_target"], color="C3", lw=1.2, label="P(meets target)")
        ax2.set_ylim(-0.02, 1.02)
        ax2.set_ylabel("P(meets target)", color="C3")
        ax2.legend(loc="lower right")
    ax.legend(loc="upper left")
    ax.set_title(f"{title}: Monte Carlo, {mc['samples']} samples")
    out = save_figure(fig, path, dpi=110, bbox_inches="tight")
    return out
