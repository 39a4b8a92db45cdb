"""Readers of measured motor tables, and the T-Motor data shipped with the package.

Data shipped (see ``data/motors/SOURCE.md``): the T-Motor MN7005 KV230 + P24x7.2 6S power table
(:func:`mn7005_power_table`) and T-Motor current fits I = a T^2 + b T
(:func:`current_fit_power_table`). Every reader raises :class:`MotorTableError` naming the file,
the line and the column.
"""

from __future__ import annotations

import csv
import math
import pathlib
import re

import numpy as np

from stagedrone_jax._resources import DATA_DIR
from stagedrone_jax.components.motor import EfficiencyTable, PowerTable
from stagedrone_jax.io.text_files import csv_rows, read_csv_text
from stagedrone_jax.numerics.units import G0

__all__ = [
    "MN7005_POWER_TABLE",
    "TMOTOR_CURRENT_FITS",
    "MotorTableError",
    "current_fit_entries",
    "current_fit_power_table",
    "load_efficiency_table",
    "load_power_table",
    "mn7005_power_table",
]

_DATA = DATA_DIR / "motors"
#: T-Motor MN7005 KV230 + P24x7.2 on 6S: thrust_g, electrical_power_W (20 points).
MN7005_POWER_TABLE = _DATA / "tmotor_mn7005_kv230_p24x7.2_6s.csv"
#: T-Motor current fits I [A] = a T^2 + b T (T in kg) per motor + propeller.
TMOTOR_CURRENT_FITS = _DATA / "tmotor_current_fits.csv"


class MotorTableError(ValueError):
    """A motor table that cannot be read: names the file, the line and the column."""


def _read_table(path, value_cols: dict[str, float], what: str):
    """Read (thrust_N, value) columns; ``value_cols`` maps accepted names to a scale factor."""
    path = pathlib.Path(path)
    text = read_csv_text(path, MotorTableError, what)
    rows = csv_rows(text.splitlines(), path, MotorTableError)
    if not rows:
        raise MotorTableError(f"{path}:1: empty {what} (expected a header line)")
    header = [h.strip() for h in rows[0]]
    lower = [h.lower() for h in header]
    thrust_cols = {"thrust_n": 1.0, "thrust_g": G0 * 1e-3, "thrust_kg": G0}
    i_t = next((lower.index(c) for c in thrust_cols if c in lower), None)
    i_v = next((lower.index(c) for c in value_cols if c in lower), None)
    if i_t is None or i_v is None:
        need = "thrust_N / thrust_g / thrust_kg" if i_t is None else " / ".join(value_cols)
        raise MotorTableError(f"{path}:1: missing column {need} in header {header}")
    t_scale, v_scale = thrust_cols[lower[i_t]], value_cols[lower[i_v]]
    T, V, L = [], [], []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        vals = []
        for i, scale in ((i_t, t_scale), (i_v, v_scale)):
            s = row[i].strip() if i < len(row) else ""
            try:
                v = float(s)
            except ValueError:
                raise MotorTableError(
                    f"{path}:{lineno}: column {header[i]!r}: cannot parse {s!r} as a number"
                ) from None
            if not math.isfinite(v):
                raise MotorTableError(f"{path}:{lineno}: column {header[i]!r}: not finite")
            vals.append(v * scale)
        T.append(vals[0])
        V.append(vals[1])
        L.append(lineno)
    if len(T) < 2:
        raise MotorTableError(f"{path}: {what} needs at least 2 rows, got {len(T)}")
    order = np.argsort(T, kind="stable")
    T, V, L = np.asarray(T)[order], np.asarray(V)[order], np.asarray(L)[order]
    dup = np.nonzero(np.diff(T) <= 0)[0]
    if dup.size:
        j = dup[0]
        raise MotorTableError(
            f"{path}:{L[j + 1]}: column {header[i_t]!r}: thrust repeats line {L[j]}"
        )
    return path, header[i_t], header[i_v], T, V, L


def load_efficiency_table(path, **limits) -> EfficiencyTable:
    """Read an efficiency table CSV: thrust (``thrust_N``, ``thrust_g`` or ``thrust_kg``) and
    ``efficiency`` (fraction) or ``efficiency_pct`` (percent). Rows are sorted by thrust.
    ``limits``: ``max_current_A`` etc. Raises :class:`MotorTableError` naming file and line."""
    path, tcol, vcol, T, eta, L = _read_table(
        path, {"efficiency": 1.0, "efficiency_pct": 0.01}, "motor efficiency table"
    )
    bad = np.nonzero(~((eta > 0) & (eta <= 1)))[0]
    if bad.size:
        raise MotorTableError(f"{path}:{L[bad[0]]}: column {vcol!r}: efficiency not in (0, 1]")
    bad = np.nonzero(~(T >= 0))[0]
    if bad.size:
        raise MotorTableError(
            f"{path}:{L[bad[0]]}: column {tcol!r}: thrust {T[bad[0]]:g} N: expected >= 0"
        )
    return EfficiencyTable(thrust_N=T, efficiency=eta, **limits)


def load_power_table(path, **limits) -> PowerTable:
    """Read a power table CSV: thrust (``thrust_N``, ``thrust_g`` or ``thrust_kg``) and
    ``electrical_power_W`` (or ``power_W``). Rows are sorted by thrust; thrust and power must be
    positive. Raises :class:`MotorTableError` naming file and line."""
    path, tcol, vcol, T, P, L = _read_table(
        path, {"electrical_power_w": 1.0, "power_w": 1.0}, "motor power table"
    )
    for arr, col in ((T, tcol), (P, vcol)):
        bad = np.nonzero(~(arr > 0))[0]
        if bad.size:
            raise MotorTableError(f"{path}:{L[bad[0]]}: column {col!r}: expected > 0")
    return PowerTable(thrust_N=T, power_W=P, **limits)


def mn7005_power_table(**limits) -> PowerTable:
    """T-Motor MN7005 KV230 + P24x7.2 on 6S (20 measured points, 1.41-4.69 kgf per motor).

    ``max_thrust_N`` defaults to the largest tested thrust (4691 g = 46.0 N)."""
    table = load_power_table(MN7005_POWER_TABLE)
    limits.setdefault("max_thrust_N", table.thrust_N[-1])
    return PowerTable(thrust_N=table.thrust_N, power_W=table.power_W, **limits)


def _norm_motor(name: str) -> str:
    s = name.lower().replace("t-motor", "").replace("tmotor", "")
    return re.sub(r"[^a-z0-9.]", "", s)


def current_fit_entries(path=TMOTOR_CURRENT_FITS) -> list[dict]:
    """Rows of the T-Motor current-fit file as dicts (motor, motor_mass_g, cells, propeller,
    a_A_per_kg2, b_A_per_kg, max_thrust_kg)."""
    path = pathlib.Path(path)
    with path.open(encoding="utf-8") as fh:
        out = []
        for lineno, r in enumerate(csv.DictReader(fh), start=2):
            try:
                out.append(
                    {
                        "motor": r["motor"].strip(),
                        "motor_mass_g": float(r["motor_mass_g"]),
                        "cells": int(r["cells"]),
                        "propeller": r["propeller"].strip(),
                        "a_A_per_kg2": float(r["a_A_per_kg2"]),
                        "b_A_per_kg": float(r["b_A_per_kg"]),
                        "max_thrust_kg": float(r["max_thrust_kg"]),
                        "line": lineno,
                    }
                )
            except (KeyError, TypeError, ValueError) as e:
                raise MotorTableError(f"{path}:{lineno}: bad current-fit row ({e!r})") from e
            row = out[-1]
            for col, ok, allowed in (
                ("motor_mass_g", row["motor_mass_g"] > 0, "expected > 0"),
                ("cells", row["cells"] >= 1, "expected a whole number >= 1"),
                ("a_A_per_kg2", math.isfinite(row["a_A_per_kg2"]), "expected a finite number"),
                ("b_A_per_kg", math.isfinite(row["b_A_per_kg"]), "expected a finite number"),
                ("max_thrust_kg", row["max_thrust_kg"] > 0, "expected > 0"),
            ):
                if not (ok and math.isfinite(float(row[col]))):
                    raise MotorTableError(
                        f"{path}:{lineno}: column {col!r} = {row[col]!r}: {allowed}"
                    )
    return out


def current_fit_power_table(
    motor_name: str,
    propeller: str,
    voltage_V: float | None = None,
    *,
    cells: int | None = None,
    n_points: int = 48,
    path=TMOTOR_CURRENT_FITS,
) -> PowerTable:
    """PowerTable from a T-Motor current fit: ``P = V (a T^2 + b T)`` with T per motor in kg.

    Args:
        motor_name: e.g. ``"MN7005 kv230"`` (case, spaces, hyphens and a "T-Motor" prefix are
            ignored in matching).
        propeller: e.g. ``"24x7.2"``.
        voltage_V: supply voltage [V] used to turn current into power; default cells * 3.7 V of the
            test. (The fit is of the current at the test voltage, ~3.7-4.0 V/cell.)
        cells: disambiguates rows of the same motor and propeller tested at several cell counts.
        n_points: thrust samples, geometric from 2 % of the maximum tested thrust to the maximum.
    The table's ``max_thrust_N`` is the file's ``max_thrust_kg`` * g.
    Raises:
        ValueError: no (or an ambiguous) match; the message lists what the file has.
    """
    want = _norm_motor(motor_name)
    rows = current_fit_entries(path)
    same_motor = [r for r in rows if _norm_motor(r["motor"]) == want]
    hits = [r for r in same_motor if r["propeller"].lower() == propeller.strip().lower()]
    if cells is not None:
        hits = [r for r in hits if r["cells"] == cells]
    if not hits:
        have = sorted({(r["propeller"], r["cells"]) for r in same_motor})
        hint = f"; it has (propeller, cells) {have}" if have else "; no such motor"
        raise ValueError(
            f"{path}: no current fit for motor {motor_name!r}, propeller {propeller!r}"
            + (f", {cells} cells" if cells is not None else "")
            + hint
        )
    if len(hits) > 1:
        raise ValueError(
            f"{path}: motor {motor_name!r} with {propeller!r} is tested at cells "
            f"{[r['cells'] for r in hits]}; pass cells="
        )
    r = hits[0]
    V = r["cells"] * 3.7 if voltage_V is None else float(voltage_V)
    t_kg = np.geomspace(0.02 * r["max_thrust_kg"], r["max_thrust_kg"], n_points)
    current = r["a_A_per_kg2"] * t_kg**2 + r["b_A_per_kg"] * t_kg
    return PowerTable(thrust_N=t_kg * G0, power_W=V * current, max_thrust_N=r["max_thrust_kg"] * G0)
