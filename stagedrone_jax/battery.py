"""Battery pack mass vs capacity: the paper's quadratic fits, catalogue fitting, JSON and plots.

Kim & Son (Drones 2025, 9(9), 616, section 2.2, Figures 4-6) model the mass of a commercial
lithium-polymer pack as a quadratic in its capacity, one fit per cell count (3S, 4S, 6S), because
the non-energy parts of a pack (wiring, balance board, casing) do not shrink with capacity:

    W6 = 7e-10 x^2 + 1.4e-4 x + 0.033      (R^2 0.996, residual std 0.056 kg)
    W4 = 1.8e-9 x^2 + 10e-5 x + 0.012      (R^2 0.97,  residual std 0.038 kg)
    W3 = 1.5e-9 x^2 + 8e-5 x + 0.011       (R^2 0.96,  residual std 0.034 kg)

with x the capacity in mAh and W in kg, fitted on 249 packs from online marketplaces (the catalogue
itself is not published). The comparison model of Jain et al. (2020), the earlier two-pack
experiment, is a constant specific energy of 130 Wh/kg (:func:`energy_density_pack_model`).

:func:`fit_catalogue` refits the same model on any catalogue; the package ships the 187-pack
SizingLab/droneapp catalogue (:data:`DRONEAPP_CATALOGUE`, see ``data/batteries/SOURCE.md``).

Paper vs this catalogue (measured; asserted in tests/test_battery.py): averaged over the catalogue
packs of each cell count, the paper's fit predicts packs heavier than their catalogue mass by

    3S: +18.5 % (33 packs)    4S: +17.1 % (31 packs)    6S: +11.3 % (34 packs)

(mean of predicted/catalogue mass - 1; the median ratios are 1.168 / 1.144 / 1.080). On these packs
the paper's fits reach R^2 of only 0.73 / 0.29 / 0.80, and the catalogue's own quadratic fits are
slightly *concave* (a < 0: 3S -6.7e-10, 4S -4.1e-10, 6S -3.7e-10 kg/mAh^2) where the paper's are
convex, so the gap grows with capacity (4S: paper/catalogue fit 1.08 at 2000 mAh, 1.40 at
10000 mAh). Note also that the published W4 predicts 0.927 kg for a 4S 8000 mAh pack, while the
paper says the 130 Wh/kg model (0.911 kg at 14.8 V) *over*estimates that pack by 56.49 %
(i.e. ~0.58 kg): the published 4S coefficients (notably ``10e-5``) are inconsistent with that
statement, and we use them as printed.

All mass functions are pure JAX and differentiable; :meth:`PackMassModel.capacity_mAh` is the
exact inverse of :meth:`PackMassModel.mass_kg` (stable quadratic root), used by the sizing
recursion C_i -> W_battery,i and its inverse.
"""

from __future__ import annotations

import csv
import json
import math
import os
import pathlib
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

__all__ = [
    "CELL_VOLTAGE_V",
    "DRONEAPP_CATALOGUE",
    "PAPER_SOURCE",
    "Catalogue",
    "CatalogueError",
    "CatalogueFit",
    "PackMassModel",
    "energy_density_pack_model",
    "fit_battery_command",
    "fit_catalogue",
    "format_fit_table",
    "load_models",
    "paper_pack_model",
    "paper_vs_catalogue",
    "plot_fit",
    "read_catalogue",
    "save_models",
]

#: Nominal LiPo cell voltage [V] (the usual 3.7 V/cell rating; the paper's V in eqs 1-2 is the
#: nominal pack voltage, cells * 3.7 V). Also used to infer the cell count from a pack voltage.
CELL_VOLTAGE_V = 3.7

#: The 187-pack droneapp catalogue shipped with the package (see data/batteries/SOURCE.md).
DRONEAPP_CATALOGUE = (
    pathlib.Path(__file__).resolve().parent / "data" / "batteries" / ("lipo_packs_droneapp.csv")
)

PAPER_SOURCE = (
    "Kim & Son, Drones 2025, 9(9), 616, sec. 2.2: quadratic fit on 249 commercial LiPo packs"
)

#: The paper's coefficients (a [kg/mAh^2], b [kg/mAh], c [kg], R^2, residual std [kg]).
_PAPER_FITS = {
    3: (1.5e-9, 8e-5, 0.011, 0.96, 0.034),
    4: (1.8e-9, 10e-5, 0.012, 0.97, 0.038),
    6: (7e-10, 1.4e-4, 0.033, 0.996, 0.056),
}
#: The paper does not give the capacity range of its catalogue. ASSUMPTION: the range of the
#: droneapp catalogue for the same cell count (3S 450-8000, 4S 870-22000, 6S 1800-30000 mAh).
_PAPER_RANGES_mAh = {3: (450.0, 8000.0), 4: (870.0, 22000.0), 6: (1800.0, 30000.0)}

_MIN_PACKS = 4  # a quadratic (3 parameters) needs at least one residual degree of freedom


def _f(x) -> Array:
    """Float array in the default float dtype (float64 when x64 is enabled)."""
    return jnp.asarray(x, dtype=jnp.result_type(float))


@jax.jit
def _quad_mass(a, b, c, capacity_mAh) -> Array:
    C = _f(capacity_mAh)
    return (a * C + b) * C + c


@jax.jit
def _quad_inverse(a, b, c, mass_kg) -> Array:
    """Stable root of a C^2 + b C = m - c (see PackMassModel.capacity_mAh)."""
    d = _f(mass_kg) - c
    pos = d > 0
    d_pos = jnp.where(pos, d, 0.0)
    disc = b * b + 4.0 * a * d_pos
    real = disc > 0
    sq = jnp.sqrt(jnp.where(real, disc, 1.0))
    den = b + sq
    ok = pos & real & (den > 0)
    root = 2.0 * d_pos / jnp.where(ok, den, 1.0)
    a_safe = jnp.where(a < 0, a, -1.0)
    vertex = jnp.where(a < 0, -b / (2.0 * a_safe), 0.0)
    return jnp.where(ok, root, jnp.where(pos, vertex, 0.0))


class PackMassModel(eqx.Module):
    """Pack mass as a quadratic in capacity: ``mass_kg = a*C^2 + b*C + c`` with C in mAh.

    Attributes:
        a_kg_per_mAh2: quadratic coefficient a [kg/mAh^2].
        b_kg_per_mAh: linear coefficient b [kg/mAh] (> 0 for any sane fit).
        c_kg: intercept c [kg]: the capacity-independent mass (wiring, board, case).
        cell_voltage_V: nominal cell voltage [V] (3.7 V for LiPo).
        capacity_range_mAh: (2,) catalogue capacity range [mAh] the fit is valid on.
        residual_std_kg: residual standard deviation of the fit [kg].
        r2: coefficient of determination of the fit on its catalogue.
        cells: cells in series (static).
        source: where the coefficients come from (static).
        n_packs: number of packs the fit used (static; 0 when unknown).

    The polynomial is evaluated as is outside ``capacity_range_mAh`` (no clamping); check the range
    in the caller if extrapolation matters.
    """

    a_kg_per_mAh2: Array = eqx.field(converter=_f)
    b_kg_per_mAh: Array = eqx.field(converter=_f)
    c_kg: Array = eqx.field(converter=_f)
    cell_voltage_V: Array = eqx.field(converter=_f)
    capacity_range_mAh: Array = eqx.field(converter=_f)
    residual_std_kg: Array = eqx.field(converter=_f)
    r2: Array = eqx.field(converter=_f)
    cells: int = eqx.field(static=True, default=6)
    source: str = eqx.field(static=True, default="")
    n_packs: int = eqx.field(static=True, default=0)

    @property
    def nominal_voltage_V(self) -> Array:
        """Nominal pack voltage [V] = cells * cell_voltage_V."""
        return self.cells * self.cell_voltage_V

    def mass_kg(self, capacity_mAh) -> Array:
        """Pack mass [kg] at capacity ``capacity_mAh`` [mAh] (broadcasts)."""
        return _quad_mass(self.a_kg_per_mAh2, self.b_kg_per_mAh, self.c_kg, capacity_mAh)

    def capacity_mAh(self, mass_kg) -> Array:
        """Capacity [mAh] of a pack of mass ``mass_kg`` [kg]: the exact inverse of :meth:`mass_kg`.

        Solves ``a C^2 + b C - d = 0`` with ``d = mass - c`` through the cancellation-free root
        ``C = 2 d / (b + sqrt(b^2 + 4 a d))`` (exact also for ``a = 0``). Returns 0 for
        ``mass <= c`` with zero (finite) gradient. For a fit with ``a < 0`` and a mass beyond the
        parabola's maximum, returns the capacity at the maximum, ``-b / (2 a)``.
        """
        return _quad_inverse(self.a_kg_per_mAh2, self.b_kg_per_mAh, self.c_kg, mass_kg)

    def energy_Wh(self, capacity_mAh) -> Array:
        """Nominal stored energy [Wh] of a pack of ``capacity_mAh`` [mAh]."""
        return _f(capacity_mAh) * 1e-3 * self.nominal_voltage_V

    def specific_energy_Wh_per_kg(self, capacity_mAh) -> Array:
        """Pack-level specific energy [Wh/kg] at ``capacity_mAh`` [mAh]."""
        return self.energy_Wh(capacity_mAh) / self.mass_kg(capacity_mAh)


def paper_pack_model(cells: int) -> PackMassModel:
    """The paper's fitted pack mass model W3, W4 or W6 (Kim & Son 2025, sec. 2.2).

    Args:
        cells: 3, 4 or 6 (the cell counts the paper fits).
    Raises:
        ValueError: for any other cell count.
    The capacity range is an assumption (the paper does not give it): the droneapp catalogue's range
    for the same cell count.
    """
    if cells not in _PAPER_FITS:
        raise ValueError(
            f"the paper gives pack mass fits for cells in {sorted(_PAPER_FITS)} only, got {cells!r}"
        )
    a, b, c, r2, std = _PAPER_FITS[cells]
    return PackMassModel(
        a_kg_per_mAh2=a,
        b_kg_per_mAh=b,
        c_kg=c,
        cell_voltage_V=CELL_VOLTAGE_V,
        capacity_range_mAh=_PAPER_RANGES_mAh[cells],
        residual_std_kg=std,
        r2=r2,
        cells=cells,
        source=f"{PAPER_SOURCE}, W{cells}",
        n_packs=0,
    )


def energy_density_pack_model(
    wh_per_kg: float = 130.0, *, cells: int, cell_voltage_V: float = CELL_VOLTAGE_V
) -> PackMassModel:
    """Constant specific energy model of Jain et al. (2020): ``mass = C/1000 * V / wh_per_kg``.

    The comparison model of Kim & Son (2025, Figure 6; 130 Wh/kg): linear, no intercept, so
    ``a = 0``, ``b = cells * cell_voltage_V / (1000 * wh_per_kg)`` [kg/mAh], ``c = 0``. R^2 and
    residual std are unknown (NaN); the capacity range is unbounded.
    """
    b = cells * cell_voltage_V / (1000.0 * wh_per_kg)
    return PackMassModel(
        a_kg_per_mAh2=0.0,
        b_kg_per_mAh=b,
        c_kg=0.0,
        cell_voltage_V=cell_voltage_V,
        capacity_range_mAh=(0.0, math.inf),
        residual_std_kg=math.nan,
        r2=math.nan,
        cells=cells,
        source=(
            f"constant specific energy {wh_per_kg:g} Wh/kg (Jain et al. 2020, as compared in "
            "Kim & Son 2025, Figure 6)"
        ),
        n_packs=0,
    )


# --------------------------------------------------------------------------------------------
# Catalogue reading and fitting
# --------------------------------------------------------------------------------------------


class CatalogueError(ValueError):
    """A battery catalogue that cannot be read: names the file, the line and the column."""


@dataclass(frozen=True)
class Catalogue:
    """Packs read from a catalogue CSV (numpy arrays, one entry per pack).

    Attributes:
        path: the file read.
        cells: (n,) int cells in series.
        capacity_mAh: (n,) capacity [mAh].
        mass_kg: (n,) pack mass [kg].
        lines: (n,) line number of each pack in the file (1 = header).
    """

    path: str
    cells: np.ndarray
    capacity_mAh: np.ndarray
    mass_kg: np.ndarray
    lines: np.ndarray

    def select(self, cells: int) -> tuple[np.ndarray, np.ndarray]:
        """(capacity_mAh, mass_kg) of the packs with ``cells`` cells."""
        m = self.cells == cells
        return self.capacity_mAh[m], self.mass_kg[m]


_CAP_COLS = ("capacity_mah",)
_MASS_COLS = {"weight_g": 1e-3, "mass_g": 1e-3, "mass_kg": 1.0, "weight_kg": 1.0}
_CELL_COLS = ("cells",)
_VOLT_COLS = ("voltage_v",)


def read_catalogue(csv_path) -> Catalogue:
    """Read a pack catalogue.

    Accepted layouts (column names case-insensitive, extra columns ignored):

    * droneapp style, ``;``-separated: ``Voltage_V``, ``Capacity_mAh``, ``Weight_g``;
    * ``,``-separated: ``cells`` (or ``voltage_V``), ``capacity_mAh``, ``mass_g`` (or ``mass_kg``).

    The delimiter is the one of ``;`` / ``,`` found in the header. Without a ``cells`` column the
    cell count is ``round(voltage_V / 3.7)``. Blank lines are skipped.

    Raises:
        CatalogueError: missing file or column, or a row whose value cannot be parsed or is not
            positive; the message names the file, the line and the column.
    """
    path = pathlib.Path(csv_path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise CatalogueError(f"{path}: cannot read battery catalogue ({e})") from e
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise CatalogueError(f"{path}:1: empty battery catalogue (expected a header line)")
    delim = ";" if lines[0].count(";") >= lines[0].count(",") and ";" in lines[0] else ","
    rows = list(csv.reader(lines, delimiter=delim))
    header = [h.strip() for h in rows[0]]
    lower = [h.lower() for h in header]

    def find(names) -> int | None:
        for n in names:
            if n in lower:
                return lower.index(n)
        return None

    i_cap = find(_CAP_COLS)
    i_mass = find(tuple(_MASS_COLS))
    i_cells = find(_CELL_COLS)
    i_volt = find(_VOLT_COLS)
    missing = []
    if i_cap is None:
        missing.append("capacity_mAh")
    if i_mass is None:
        missing.append("Weight_g / mass_g / mass_kg")
    if i_cells is None and i_volt is None:
        missing.append("cells / Voltage_V")
    if missing:
        raise CatalogueError(
            f"{path}:1: missing column(s) {', '.join(missing)} in header {header} "
            "(expected Voltage_V;Capacity_mAh;Weight_g or cells,capacity_mAh,mass_g)"
        )
    mass_scale = _MASS_COLS[lower[i_mass]]

    def value(row, i, lineno) -> float:
        name = header[i]
        if i >= len(row) or not row[i].strip():
            raise CatalogueError(f"{path}:{lineno}: column {name!r}: missing value")
        s = row[i].strip()
        try:
            v = float(s)
        except ValueError:
            raise CatalogueError(
                f"{path}:{lineno}: column {name!r}: cannot parse {s!r} as a number"
            ) from None
        if not (math.isfinite(v) and v > 0):
            raise CatalogueError(f"{path}:{lineno}: column {name!r}: expected > 0, got {s!r}")
        return v

    cells, caps, masses, linenos = [], [], [], []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        cap = value(row, i_cap, lineno)
        mass = value(row, i_mass, lineno) * mass_scale
        if i_cells is not None:
            n = value(row, i_cells, lineno)
            if n != round(n):
                raise CatalogueError(
                    f"{path}:{lineno}: column {header[i_cells]!r}: expected an integer, got {n!r}"
                )
            n = int(round(n))
        else:
            n = int(round(value(row, i_volt, lineno) / CELL_VOLTAGE_V))
            if n < 1:
                raise CatalogueError(
                    f"{path}:{lineno}: column {header[i_volt]!r}: voltage below one cell"
                )
        cells.append(n)
        caps.append(cap)
        masses.append(mass)
        linenos.append(lineno)
    if not caps:
        raise CatalogueError(f"{path}: no packs in battery catalogue")
    return Catalogue(
        path=str(path),
        cells=np.asarray(cells, dtype=int),
        capacity_mAh=np.asarray(caps, dtype=float),
        mass_kg=np.asarray(masses, dtype=float),
        lines=np.asarray(linenos, dtype=int),
    )


class CatalogueFit(dict):
    """``dict[int, PackMassModel]`` (cells -> model) returned by :func:`fit_catalogue`.

    Extra attributes: ``warnings`` (list of str: skipped cell counts), ``catalogue``
    (the :class:`Catalogue` read) and ``n_used`` (packs that went into the fits).
    """

    def __init__(self, models, *, warnings: list[str], catalogue: Catalogue):
        super().__init__(models)
        self.warnings = list(warnings)
        self.catalogue = catalogue
        self.n_used = sum(m.n_packs for m in self.values())


def _fit_quadratic(cap_mAh: np.ndarray, mass_kg: np.ndarray):
    """Least-squares quadratic mass(capacity); returns (a, b, c, r2, residual_std_kg)."""
    x = cap_mAh / 1000.0  # Ah: keeps the normal equations well conditioned
    A = np.stack([x * x, x, np.ones_like(x)], axis=1)
    (a_ah, b_ah, c), *_ = np.linalg.lstsq(A, mass_kg, rcond=None)
    resid = mass_kg - A @ np.array([a_ah, b_ah, c])
    ss_res = float(resid @ resid)
    ss_tot = float(((mass_kg - mass_kg.mean()) ** 2).sum())
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0
    std = math.sqrt(ss_res / (len(x) - 3))
    return a_ah * 1e-6, b_ah * 1e-3, float(c), r2, std


def fit_catalogue(csv_path, *, cells: int | Iterable[int] | None = None) -> CatalogueFit:
    """Fit ``mass_kg = a C^2 + b C + c`` per cell count on a catalogue (numpy least squares).

    Args:
        csv_path: a catalogue file (layouts: :func:`read_catalogue`).
        cells: a cell count or several to fit; ``None`` fits every cell count present.
    Returns:
        :class:`CatalogueFit`: cells -> :class:`PackMassModel` (with R^2, residual standard
        deviation ``sqrt(SS_res / (n - 3))`` [kg], the catalogue capacity range and ``n_packs``),
        sorted by cell count. Cell counts with fewer than 4 packs are skipped, with a line in
        ``.warnings``; so is a fit whose mass is not increasing over its capacity range.
    Raises:
        CatalogueError: unreadable catalogue (file, line, column named).
    """
    cat = read_catalogue(csv_path)
    present = sorted(set(cat.cells.tolist()))
    if cells is None:
        wanted = present
    elif isinstance(cells, int | np.integer):
        wanted = [int(cells)]
    else:
        wanted = sorted({int(c) for c in cells})
    models, warns = {}, []
    for n in wanted:
        cap, mass = cat.select(n)
        if len(cap) < _MIN_PACKS:
            warns.append(
                f"{n}S: {len(cap)} pack(s) in {cat.path}, fewer than {_MIN_PACKS}; not fitted"
            )
            continue
        a, b, c, r2, std = _fit_quadratic(cap, mass)
        lo, hi = float(cap.min()), float(cap.max())
        if min(2 * a * lo + b, 2 * a * hi + b) <= 0:
            warns.append(
                f"{n}S: fitted mass is not increasing over {lo:.0f}-{hi:.0f} mAh "
                f"({len(cap)} packs); use with care"
            )
        models[n] = PackMassModel(
            a_kg_per_mAh2=a,
            b_kg_per_mAh=b,
            c_kg=c,
            cell_voltage_V=CELL_VOLTAGE_V,
            capacity_range_mAh=(float(cap.min()), float(cap.max())),
            residual_std_kg=std,
            r2=r2,
            cells=n,
            source=f"quadratic least-squares fit on {len(cap)} {n}S packs of {cat.path}",
            n_packs=len(cap),
        )
    return CatalogueFit(models, warnings=warns, catalogue=cat)


def paper_vs_catalogue(catalogue: Catalogue | str | os.PathLike) -> dict[int, dict]:
    """Compare the paper's fits with a catalogue's packs, per cell count the paper fits.

    Returns cells -> {``n``, ``mean_ratio``, ``median_ratio`` (predicted / catalogue mass),
    ``r2`` (of the paper's fit on these packs)} for the cell counts 3, 4, 6 present.
    """
    cat = catalogue if isinstance(catalogue, Catalogue) else read_catalogue(catalogue)
    out = {}
    for n in sorted(_PAPER_FITS):
        cap, mass = cat.select(n)
        if len(cap) == 0:
            continue
        pred = np.asarray(paper_pack_model(n).mass_kg(cap))
        ratio = pred / mass
        ss_tot = float(((mass - mass.mean()) ** 2).sum())
        r2 = 1.0 - float(((mass - pred) ** 2).sum()) / ss_tot if ss_tot > 0 else float("nan")
        out[n] = {
            "n": int(len(cap)),
            "mean_ratio": float(ratio.mean()),
            "median_ratio": float(np.median(ratio)),
            "r2": r2,
        }
    return out


# --------------------------------------------------------------------------------------------
# JSON
# --------------------------------------------------------------------------------------------

_FORMAT = "stagedrone_jax.battery.PackMassModel"


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(float(x)) else None


def _model_to_json(m: PackMassModel) -> dict:
    lo, hi = (float(v) for v in np.asarray(m.capacity_range_mAh))
    return {
        "cells": m.cells,
        "a_kg_per_mAh2": float(m.a_kg_per_mAh2),
        "b_kg_per_mAh": float(m.b_kg_per_mAh),
        "c_kg": float(m.c_kg),
        "cell_voltage_V": float(m.cell_voltage_V),
        # JSON has no inf/NaN: an unbounded end or an unknown statistic is written as null.
        "capacity_range_mAh": [_finite_or_none(lo), _finite_or_none(hi)],
        "residual_std_kg": _finite_or_none(m.residual_std_kg),
        "r2": _finite_or_none(m.r2),
        "n_packs": m.n_packs,
        "source": m.source,
    }


def save_models(models: Mapping[int, PackMassModel], path, *, note: str = "") -> pathlib.Path:
    """Write pack mass models to a standard JSON file (atomically: temp file + ``os.replace``).

    The file is ``{"format": ..., "version": 1, "note": ..., "models": {"6": {...}, ...}}``;
    non-finite numbers are written as ``null``. Returns the path written.
    """
    path = pathlib.Path(path)
    doc = {
        "format": _FORMAT,
        "version": 1,
        "note": note,
        "models": {str(int(k)): _model_to_json(m) for k, m in sorted(models.items())},
    }
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_models(path) -> dict[int, PackMassModel]:
    """Read models written by :func:`save_models` (cells -> :class:`PackMassModel`).

    Raises:
        ValueError: not such a file, or a model entry lacks a field (file and entry named).
    """
    path = pathlib.Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: cannot read battery model JSON ({e})") from e
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT or "models" not in doc:
        raise ValueError(f"{path}: not a battery model file (expected format {_FORMAT!r})")

    def num(x, default):
        return default if x is None else float(x)

    out = {}
    for key, d in doc["models"].items():
        try:
            lo, hi = d["capacity_range_mAh"]
            m = PackMassModel(
                a_kg_per_mAh2=float(d["a_kg_per_mAh2"]),
                b_kg_per_mAh=float(d["b_kg_per_mAh"]),
                c_kg=float(d["c_kg"]),
                cell_voltage_V=num(d.get("cell_voltage_V"), CELL_VOLTAGE_V),
                capacity_range_mAh=(num(lo, 0.0), num(hi, math.inf)),
                residual_std_kg=num(d.get("residual_std_kg"), math.nan),
                r2=num(d.get("r2"), math.nan),
                cells=int(d.get("cells", key)),
                source=str(d.get("source", "")),
                n_packs=int(d.get("n_packs", 0)),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: model {key!r}: bad or missing field ({e!r})") from e
        if m.cells != int(key):
            raise ValueError(f"{path}: model {key!r} has cells = {m.cells}")
        out[m.cells] = m
    return out


# --------------------------------------------------------------------------------------------
# Plot (the paper's Figure 5) and the CLI command
# --------------------------------------------------------------------------------------------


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
    fig.savefig(out, dpi=120)
    return out


def fit_battery_command(catalogue_path, out_dir) -> dict:
    """``stagedrone fit-battery CATALOG.csv --out DIR``: fit, save JSON and plot, summarise.

    Writes ``out_dir/battery_models.json`` (:func:`save_models`) and ``out_dir/battery_fit.png``
    (:func:`plot_fit`, the paper's fits overlaid where they exist). Returns a JSON-serialisable
    summary: ``catalogue``, ``n_packs`` (rows read), ``n_used``, ``models_json``, ``plot_png``,
    ``warnings`` and ``cells``: {cells: {n, a_kg_per_mAh2, b_kg_per_mAh, c_kg, r2,
    residual_std_kg, capacity_range_mAh, paper_mean_ratio (or None)}}.
    """
    out_dir = pathlib.Path(out_dir)
    fit = fit_catalogue(catalogue_path)
    if not fit:
        raise CatalogueError(
            f"{catalogue_path}: no cell count has {_MIN_PACKS} or more packs; nothing to fit"
        )
    json_path = save_models(fit, out_dir / "battery_models.json", note=f"fit on {catalogue_path}")
    paper = {k: paper_pack_model(k) for k in _PAPER_FITS}
    png = plot_fit(fit, fit.catalogue, out_dir / "battery_fit.png", reference=paper)
    cmp = paper_vs_catalogue(fit.catalogue)
    cells = {}
    for k, m in fit.items():
        lo, hi = (float(v) for v in np.asarray(m.capacity_range_mAh))
        cells[k] = {
            "n": m.n_packs,
            "a_kg_per_mAh2": float(m.a_kg_per_mAh2),
            "b_kg_per_mAh": float(m.b_kg_per_mAh),
            "c_kg": float(m.c_kg),
            "r2": float(m.r2),
            "residual_std_kg": float(m.residual_std_kg),
            "capacity_range_mAh": [lo, hi],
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
