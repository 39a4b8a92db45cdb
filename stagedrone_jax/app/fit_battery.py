"""``stagedrone fit-battery``: fit a pack catalogue, write the models and the Figure 5 plot."""

from __future__ import annotations

import math
import os
import pathlib
from collections.abc import Mapping

import numpy as np

from stagedrone_jax.analyses.pack_fit import MIN_PACKS, Catalogue
from stagedrone_jax.components.pack import PAPER_CELLS, PackMassModel, paper_pack_model
from stagedrone_jax.io.pack_files import (
    CatalogueError,
    fit_catalogue,
    paper_vs_catalogue,
    read_catalogue,
    save_models,
)
from stagedrone_jax.io.writer import deferred_interrupts, save_figure

__all__ = ["fit_battery_command", "format_fit_table", "plot_fit"]


def plot_fit(
    models: Mapping[int, PackMassModel],
    catalogue: Catalogue | str | os.PathLike,
    out_png,
    *,
    reference: Mapping[int, PackMassModel] | None = None,
) -> pathlib.Path:
    """Predicted vs catalogue mass, one subplot per cell count (Kim & Son 2025, Figure 5).

    Each panel: catalogue mass [kg] on x, predicted mass on y, the 1:1 line, and the +-3 sigma band
    (sigma = the model's residual std). ``reference`` models (e.g. the paper's) are overlaid as
    open markers where they exist for that cell count. Uses matplotlib's Agg canvas directly
    (no global backend change). Returns the path written.
    """
    with deferred_interrupts():  # a Ctrl-C inside a C extension's import is an ImportError
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

    cat = catalogue if isinstance(catalogue, Catalogue) else read_catalogue(catalogue)
    keys = [k for k in sorted(models) if np.any(cat.cells == k)]
    if not keys:
        raise ValueError("plot_fit: no cell count in common between the models and the catalogue")
    ncol = min(3, len(keys))
    nrow = math.ceil(len(keys) / ncol)
    fig = Figure(figsize=(4.2 * ncol, 4.0 * nrow), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    for ax, k in zip(axes, keys, strict=False):
        cap, mass = cat.select(k)
        m = models[k]
        pred = np.asarray(m.mass_kg(cap))
        hi = 1.08 * max(mass.max(), pred.max())
        line = np.array([0.0, hi])
        sig = float(m.residual_std_kg)
        if math.isfinite(sig):
            ax.fill_between(line, line - 3 * sig, line + 3 * sig, color="0.85", label="±3σ")
        ax.plot(line, line, "k-", lw=1, label="1:1")
        ax.plot(mass, pred, "o", ms=4, color="C0", label="fit")
        if reference is not None and k in reference:
            ref = np.asarray(reference[k].mass_kg(cap))
            ax.plot(mass, ref, "s", ms=4, mfc="none", color="C3", label="reference")
        r2 = float(m.r2)
        ax.set_title(f"{k}S: n = {len(cap)}, R² = {r2:.3f}, σ = {sig:.3f} kg")
        ax.set_xlim(0, hi)
        ax.set_ylim(0, hi)
        ax.set_aspect("equal")
        ax.set_xlabel("catalogue mass [kg]")
        ax.set_ylabel("predicted mass [kg]")
        ax.legend(loc="upper left", fontsize=8)
    for ax in axes[len(keys) :]:
        ax.set_visible(False)
    out = pathlib.Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, out, dpi=120)


def fit_battery_command(catalogue_path, out_dir) -> dict:
    """``stagedrone fit-battery CATALOG.csv --out DIR``: fit, save JSON and plot, summarise.

    Writes ``out_dir/battery_models.json`` (:func:`save_models`) and ``out_dir/battery_fit.png``
    (:func:`plot_fit`, the paper's fits overlaid where they exist). Returns a JSON-serialisable
    summary: ``catalogue``, ``n_packs`` (rows read), ``n_used``, ``models_json``, ``plot_png``,
    ``warnings`` and ``cells``: {cells: {n, a_kg_per_mAh2, b_kg_per_mAh, c_kg, r2,
    residual_std_kg, capacity_range_mAh, turning_point_mAh (where a fit with a < 0 peaks; None
    for a >= 0), paper_mean_ratio (or None)}}.
    """
    out_dir = pathlib.Path(out_dir)
    fit = fit_catalogue(catalogue_path)
    if not fit:
        raise CatalogueError(
            f"{catalogue_path}: no cell count has {MIN_PACKS} or more packs; nothing to fit"
        )
    json_path = save_models(fit, out_dir / "battery_models.json", note=f"fit on {catalogue_path}")
    paper = {k: paper_pack_model(k) for k in PAPER_CELLS}
    png = plot_fit(fit, fit.catalogue, out_dir / "battery_fit.png", reference=paper)
    cmp = paper_vs_catalogue(fit.catalogue)
    cells = {}
    for k, m in fit.items():
        lo, hi = (float(v) for v in np.asarray(m.capacity_range_mAh))
        cells[k] = {
            "n": fit.info[k]["n_packs"],
            "a_kg_per_mAh2": float(m.a_kg_per_mAh2),
            "b_kg_per_mAh": float(m.b_kg_per_mAh),
            "c_kg": float(m.c_kg),
            "r2": float(m.r2),
            "residual_std_kg": float(m.residual_std_kg),
            "capacity_range_mAh": [lo, hi],
            "turning_point_mAh": (
                float(m.turning_point_mAh) if math.isfinite(float(m.turning_point_mAh)) else None
            ),
            "paper_mean_ratio": cmp[k]["mean_ratio"] if k in cmp else None,
        }
    return {
        "catalogue": str(catalogue_path),
        "n_packs": int(len(fit.catalogue.cells)),
        "n_used": fit.n_used,
        "models_json": str(json_path),
        "plot_png": str(png),
        "warnings": list(fit.warnings),
        "cells": cells,
    }


def format_fit_table(summary: Mapping) -> str:
    """Plain-text table of a :func:`fit_battery_command` summary (one row per cell count)."""
    head = (
        f"{'cells':>5} {'n':>4} {'a [kg/mAh^2]':>13} {'b [kg/mAh]':>11} {'c [kg]':>8} "
        f"{'R^2':>6} {'std [kg]':>8} {'range [mAh]':>15} {'paper/cat':>9}"
    )
    lines = [
        f"catalogue: {summary['catalogue']} ({summary['n_packs']} packs, "
        f"{summary['n_used']} fitted)",
        head,
        "-" * len(head),
    ]
    for k, s in sorted(summary["cells"].items(), key=lambda kv: int(kv[0])):
        lo, hi = s["capacity_range_mAh"]
        ratio = s.get("paper_mean_ratio")
        rtxt = f"{ratio:9.3f}" if ratio is not None else f"{'-':>9}"
        lines.append(
            f"{int(k):>4}S {s['n']:>4} {s['a_kg_per_mAh2']:>13.3e} {s['b_kg_per_mAh']:>11.3e} "
            f"{s['c_kg']:>8.4f} {s['r2']:>6.3f} {s['residual_std_kg']:>8.4f} "
            f"{f'{lo:.0f}-{hi:.0f}':>15} {rtxt}"
        )
    for w in summary.get("warnings", []):
        lines.append(f"warning: {w}")
    if "models_json" in summary:
        lines.append(f"models: {summary['models_json']}")
    if "plot_png" in summary:
        lines.append(f"plot:   {summary['plot_png']}")
    return "\n".join(lines)
