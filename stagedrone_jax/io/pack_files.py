"""Pack catalogue files (CSV) and pack model files (JSON).

:func:`read_catalogue` reads the catalogue layouts people have; :func:`fit_catalogue` and
:func:`paper_vs_catalogue` are the file-level front ends of :mod:`stagedrone_jax.analyses.pack_fit`;
:func:`save_models` / :func:`load_models` write and read fitted models for ``battery.model``.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import warnings
from collections.abc import Iterable, Mapping

import numpy as np

from stagedrone_jax._resources import DATA_DIR
from stagedrone_jax.analyses.pack_fit import Catalogue, CatalogueFit, fit_packs, paper_vs_packs
from stagedrone_jax.components.pack import CELL_VOLTAGE_V, CHEMISTRIES, PackMassModel
from stagedrone_jax.io.text_files import csv_rows, read_csv_text
from stagedrone_jax.io.writer import atomic_write_text

__all__ = [
    "DRONEAPP_CATALOGUE",
    "CatalogueError",
    "fit_catalogue",
    "load_models",
    "paper_vs_catalogue",
    "read_catalogue",
    "save_models",
]

#: The 187-pack droneapp catalogue shipped with the package (see data/batteries/SOURCE.md).
DRONEAPP_CATALOGUE = DATA_DIR / "batteries" / "lipo_packs_droneapp.csv"


class CatalogueError(ValueError):
    """A battery catalogue that cannot be read: names the file, the line and the column."""


_CAP_COLS = ("capacity_mah",)
_MASS_COLS = {"weight_g": 1e-3, "mass_g": 1e-3, "mass_kg": 1.0, "weight_kg": 1.0}
_CELL_COLS = ("cells",)
_VOLT_COLS = ("voltage_v",)

#: Largest capacity [mAh] and mass [kg] a catalogue row may give: far above any multirotor pack
#: (the shipped catalogue's largest is a 240 Ah, 4.8 kg single cell), so a value beyond is a unit
#: slip or a typo, and refused (a capacity of 1e200 mAh overflowed the fit and hung LAPACK).
MAX_CATALOGUE_CAPACITY_mAh = 1e6
MAX_CATALOGUE_MASS_kg = 1000.0
#: Largest cell count (in series) a catalogue row may give: multirotor packs go to 12S-24S (and
#: a config's battery.cells to 24); far more is a typo (1e300 cells overflowed the int array)
MAX_CATALOGUE_CELLS = 100


def read_catalogue(csv_path) -> Catalogue:
    """Read a pack catalogue.

    Accepted layouts (column names case-insensitive, extra columns ignored):

    * droneapp style, ``;``-separated: ``Voltage_V``, ``Capacity_mAh``, ``Weight_g``;
    * ``,``-separated: ``cells`` (or ``voltage_V``), ``capacity_mAh``, ``mass_g`` (or ``mass_kg``).

    The delimiter is the one of ``;`` / ``,`` found in the header. Without a ``cells`` column the
    cell count is ``round(voltage_V / 3.7)``. Blank lines are skipped.

    Raises:
        CatalogueError: missing file or column, or a row whose value cannot be parsed or is not
            positive, or a capacity above :data:`MAX_CATALOGUE_CAPACITY_mAh` (1e6 mAh) or a mass
            above :data:`MAX_CATALOGUE_MASS_kg` (1000 kg) or a cell count above
            :data:`MAX_CATALOGUE_CELLS` (100), or a file that is not UTF-8 CSV text; the message
            names the file, the line
            and the column.
    """
    path = pathlib.Path(csv_path)
    text = read_csv_text(path, CatalogueError, "battery catalogue")
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise CatalogueError(f"{path}:1: empty battery catalogue (expected a header line)")
    delim = ";" if lines[0].count(";") >= lines[0].count(",") and ";" in lines[0] else ","
    rows = csv_rows(lines, path, CatalogueError, delim)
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
        if cap > MAX_CATALOGUE_CAPACITY_mAh:
            raise CatalogueError(
                f"{path}:{lineno}: column {header[i_cap]!r}: capacity {row[i_cap].strip()} mAh "
                f"is above {MAX_CATALOGUE_CAPACITY_mAh:g} mAh "
                f"({MAX_CATALOGUE_CAPACITY_mAh / 1000:g} Ah), more than any pack; a unit slip?"
            )
        mass = value(row, i_mass, lineno) * mass_scale
        if mass > MAX_CATALOGUE_MASS_kg:
            raise CatalogueError(
                f"{path}:{lineno}: column {header[i_mass]!r}: mass {row[i_mass].strip()} "
                f"({mass:g} kg) is above {MAX_CATALOGUE_MASS_kg:g} kg, more than any pack; "
                "a unit slip?"
            )
        if i_cells is not None:
            n = value(row, i_cells, lineno)
            if n != round(n):
                raise CatalogueError(
                    f"{path}:{lineno}: column {header[i_cells]!r}: expected an integer, got {n!r}"
                )
            n = int(round(n))
        else:
            n = round(value(row, i_volt, lineno) / CELL_VOLTAGE_V)
            if n < 1:
                raise CatalogueError(
                    f"{path}:{lineno}: column {header[i_volt]!r}: voltage below one cell"
                )
        if n > MAX_CATALOGUE_CELLS:
            col = header[i_cells if i_cells is not None else i_volt]
            raise CatalogueError(
                f"{path}:{lineno}: column {col!r}: {n:g} cells in series is above "
                f"{MAX_CATALOGUE_CELLS}, more than any pack; a typo?"
            )
        n = int(n)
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


def fit_catalogue(csv_path, *, cells: int | Iterable[int] | None = None) -> CatalogueFit:
    """Fit ``mass_kg = a C^2 + b C + c`` per cell count on a catalogue file
    (:func:`~stagedrone_jax.analyses.pack_fit.fit_packs` on :func:`read_catalogue`).

    Raises:
        CatalogueError: unreadable catalogue (file, line, column named).
    """
    return fit_packs(read_catalogue(csv_path), cells=cells)


def paper_vs_catalogue(catalogue: Catalogue | str | os.PathLike) -> dict[int, dict]:
    """:func:`~stagedrone_jax.analyses.pack_fit.paper_vs_packs` on a catalogue or its file."""
    cat = catalogue if isinstance(catalogue, Catalogue) else read_catalogue(catalogue)
    return paper_vs_packs(cat)


_FORMAT = "stagedrone_jax.battery.PackMassModel"  # the file format's name, kept stable


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(float(x)) else None


def _model_to_json(m: PackMassModel, info: Mapping) -> dict:
    lo, hi = (float(v) for v in np.asarray(m.capacity_range_mAh))
    # Written for the reader (not read back: it follows from a and b): where a fit with a < 0
    # peaks; null for a >= 0.
    turn = _finite_or_none(float(m.turning_point_mAh))
    return {
        "cells": int(m.cells),
        "a_kg_per_mAh2": float(m.a_kg_per_mAh2),
        "b_kg_per_mAh": float(m.b_kg_per_mAh),
        "c_kg": float(m.c_kg),
        "cell_voltage_V": float(m.cell_voltage_V),
        # JSON has no inf/NaN: an unbounded end or an unknown statistic is written as null.
        "capacity_range_mAh": [_finite_or_none(lo), _finite_or_none(hi)],
        "turning_point_mAh": turn,
        "chemistry": m.chemistry,
        "residual_std_kg": _finite_or_none(m.residual_std_kg),
        "r2": _finite_or_none(m.r2),
        "n_packs": int(info.get("n_packs", 0)),
        "source": str(info.get("source", "")),
    }


def save_models(
    models: Mapping[int, PackMassModel],
    path,
    *,
    note: str = "",
    info: Mapping[int, Mapping] | None = None,
) -> pathlib.Path:
    """Write pack mass models to a standard JSON file (atomically).

    The file is ``{"format": ..., "version": 1, "note": ..., "models": {"6": {...}, ...}}``;
    non-finite numbers are written as ``null``. ``info`` (cells -> ``source``, ``n_packs``) says
    where each model came from; a :class:`~stagedrone_jax.analyses.pack_fit.CatalogueFit` carries
    its own. Returns the path written.
    """
    if info is None:
        info = getattr(models, "info", {})
    path = pathlib.Path(path)
    doc = {
        "format": _FORMAT,
        "version": 1,
        "note": note,
        "models": {
            str(int(k)): _model_to_json(m, info.get(k, {})) for k, m in sorted(models.items())
        },
    }
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)
    return path


def _field(d: Mapping, name: str, where: str, *, default=None, rule=None, allowed=""):
    """One number of a model entry: finite (null -> ``default`` where one is given), and
    ``rule(value)`` True; ValueError naming the file, the model, the field and the value."""
    if name not in d:
        if default is None:
            raise ValueError(f"{where}: missing field {name!r}")
        return default
    x = d[name]
    if x is None and default is not None:
        return default
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"{where}: {name} = {x!r}: expected a number")
    try:
        v = float(x)
    except OverflowError:  # an integer with hundreds of digits
        v = math.inf
    if not math.isfinite(v) or (rule is not None and not rule(v)):
        need = f"must be finite{', ' + allowed if allowed else ''}"
        raise ValueError(f"{where}: {name} = {x!r}: {need}")
    return v


def load_models(path) -> dict[int, PackMassModel]:
    """Read models written by :func:`save_models` (cells -> :class:`PackMassModel`).

    Every number must be finite (``null`` only where :func:`save_models` writes it: an
    unbounded capacity end, an unknown residual std or R^2); the capacity range is a pair
    ``[low, high]`` with 0 <= low <= high; the cell count a whole number >= 1 equal to the
    entry's key; ``chemistry`` one of :data:`~stagedrone_jax.components.pack.CHEMISTRIES`
    (``"LiPo"`` where absent). A file written before the capacity range was stored (an entry
    without ``capacity_range_mAh``) loads with the range unknown, ``(0, inf)``, and a
    ``UserWarning`` naming the file and the entry: such a model cannot say when it is used
    outside its data (refit the catalogue with ``stagedrone fit-battery`` to store it).

    Whether a model describes real packs (b > 0, c >= 0, mass increasing) is
    checked where it is used (:func:`stagedrone_jax.components.pack.pack_model_problem`): a fit
    of a cell count with few packs may not, and is still a result of ``fit-battery``.

    Raises:
        ValueError: not such a file, or a model entry lacks a field or has a value that is not
            allowed (file, entry, field and value named).
    """
    path = pathlib.Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:  # also: not UTF-8, bad JSON, a 5000-digit integer
        raise ValueError(f"{path}: cannot read battery model JSON ({e})") from e
    except RecursionError:  # arrays or objects nested thousands deep
        raise ValueError(
            f"{path}: cannot read battery model JSON (nested too deep to be a model file)"
        ) from None
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT or "models" not in doc:
        raise ValueError(f"{path}: not a battery model file (expected format {_FORMAT!r})")
    if not isinstance(doc["models"], dict):
        raise ValueError(
            f"{path}: 'models' must be an object of cell count -> model, got "
            f"{type(doc['models']).__name__}"
        )

    out = {}
    for key, d in doc["models"].items():
        where = f"{path}: model {key!r}"
        if not isinstance(d, dict):
            raise ValueError(f"{where}: expected an object of fields, got {d!r}")
        try:
            key_cells = int(key)
        except ValueError:
            raise ValueError(f"{where}: the key must be a cell count (a whole number)") from None
        if "capacity_range_mAh" not in d:
            warnings.warn(
                f"{where}: no capacity_range_mAh (a file from before it was stored): the range "
                "of the data is unknown, so use outside it cannot be flagged; refit the "
                "catalogue with `stagedrone fit-battery` to store it",
                UserWarning,
                stacklevel=2,
            )
        rng = d.get("capacity_range_mAh", [None, None])
        if not isinstance(rng, list) or len(rng) != 2:
            raise ValueError(
                f"{where}: capacity_range_mAh = {rng!r}: expected [low, high] (null = unbounded)"
            )
        ends = {"low": rng[0], "high": rng[1]}
        lo = _field(
            ends,
            "low",
            where + ": capacity_range_mAh",
            default=0.0,
            rule=lambda v: v >= 0,
            allowed=">= 0 mAh",
        )
        hi = _field(
            ends,
            "high",
            where + ": capacity_range_mAh",
            default=math.inf,
            rule=lambda v, lo=lo: v >= lo,
            allowed=f">= the low end {lo:g} mAh",
        )
        cells = d.get("cells", key_cells)
        if isinstance(cells, bool) or not isinstance(cells, (int, float, str)):
            raise ValueError(f"{where}: cells = {cells!r}: expected a whole number >= 1")
        try:
            cells_f = float(cells)
        except (ValueError, OverflowError):
            cells_f = math.nan
        if not (math.isfinite(cells_f) and cells_f >= 1 and cells_f == round(cells_f)):
            raise ValueError(f"{where}: cells = {cells!r}: expected a whole number >= 1")
        if int(cells_f) != key_cells:
            raise ValueError(f"{path}: model {key!r} has cells = {int(cells_f)}")
        chemistry = d.get("chemistry", "LiPo")
        if chemistry not in CHEMISTRIES:
            raise ValueError(
                f"{where}: chemistry = {chemistry!r}: allowed "
                f"{', '.join(repr(c) for c in CHEMISTRIES)}"
            )
        m = PackMassModel(
            a_kg_per_mAh2=_field(d, "a_kg_per_mAh2", where),
            b_kg_per_mAh=_field(d, "b_kg_per_mAh", where),
            c_kg=_field(d, "c_kg", where),
            cell_voltage_V=_field(
                d,
                "cell_voltage_V",
                where,
                default=CELL_VOLTAGE_V,
                rule=lambda v: v > 0,
                allowed="> 0 V",
            ),
            capacity_range_mAh=(lo, hi),
            residual_std_kg=_field(
                d,
                "residual_std_kg",
                where,
                default=math.nan,
                rule=lambda v: v >= 0,
                allowed=">= 0 kg",
            ),
            r2=_field(d, "r2", where, default=math.nan),
            cells=int(cells_f),
            chemistry=chemistry,
        )
        out[key_cells] = m
    return out
