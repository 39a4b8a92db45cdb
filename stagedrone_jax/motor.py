"""Motor models: shaft power -> electrical power, behind one function.

Kim & Son (Drones 2025, 9(9), 616, sec. 2.1, eq. 2) divide the rotor shaft power by a motor
efficiency ``eta_motor(T)`` read from a thrust-indexed lookup table built from manufacturer data.
Three interchangeable models are offered here:

* :class:`EfficiencyTable` - the paper's approach: eta(T) by monotone cubic interpolation,
  ``P_elec = P_shaft / eta(T)``;
* :class:`PowerTable` - a measured electrical power vs thrust table of one motor + propeller pair
  (it already contains the propeller, so the BEMT shaft power is ignored): ``P_elec = P(T)``;
* :class:`CircuitMotor` - the first-order DC equivalent circuit (Kv, winding resistance R,
  no-load current I0).

:func:`electrical_power_W` dispatches on the (static) model type and also returns a flag for
current / power / thrust limits. Units: thrust per motor [N], power per motor [W], rpm [1/min],
voltage [V] (the nominal pack voltage; battery current = P_elec / V, i.e. an ideal ESC, as in the
paper, which ignores ESC losses).

Data shipped (see ``data/motors/SOURCE.md``): the T-Motor MN7005 KV230 + P24x7.2 6S power table
(:func:`mn7005_power_table`) and T-Motor current fits I = a T^2 + b T
(:func:`current_fit_power_table`).
"""

from __future__ import annotations

import csv
import math
import pathlib
import re

import equinox as eqx
import interpax
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

__all__ = [
    "G0",
    "MN7005_POWER_TABLE",
    "TMOTOR_CURRENT_FITS",
    "CircuitMotor",
    "EfficiencyTable",
    "MotorTableError",
    "PowerTable",
    "current_fit_entries",
    "current_fit_power_table",
    "electrical_power_W",
    "limits_exceeded",
    "load_efficiency_table",
    "load_power_table",
    "mn7005_power_table",
    "motor_efficiency",
]

G0 = 9.80665  # standard gravity [m/s^2], for gram-force / kilogram-force thrust

_DATA = pathlib.Path(__file__).resolve().parent / "data" / "motors"
#: T-Motor MN7005 KV230 + P24x7.2 on 6S: thrust_g, electrical_power_W (20 points).
MN7005_POWER_TABLE = _DATA / "tmotor_mn7005_kv230_p24x7.2_6s.csv"
#: T-Motor current fits I [A] = a T^2 + b T (T in kg) per motor + propeller.
TMOTOR_CURRENT_FITS = _DATA / "tmotor_current_fits.csv"

_RPM_TO_RAD_S = 2.0 * math.pi / 60.0


def _f(x) -> Array:
    """Float array in the default float dtype (float64 when x64 is enabled)."""
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _limit_field():
    return eqx.field(default=math.inf, converter=_f)


@jax.jit
def _interp(xq, x, f) -> Array:
    """interpax monotone cubic (C1, no new extrema) on any query shape; xq inside [x0, xn]."""
    xq = _f(xq)
    return interpax.interp1d(xq.ravel(), x, f, method="monotonic").reshape(xq.shape)


def _line2(x, f, xq) -> Array:
    """The straight line through two knots ``(x[0], f[0])``, ``(x[1], f[1])``, clamped to the end
    values outside them: what the monotone cubic through two points is (both end slopes equal the
    secant). Plain arithmetic, no spline build or table search: this runs in every stage step of
    every sweep (benchmarks/NOTES.md, optimisation B). Exactly ``f[0]`` when ``f[0] == f[1]``."""
    slope = (f[1] - f[0]) / (x[1] - x[0])
    return f[0] + slope * (jnp.clip(_f(xq), x[0], x[1]) - x[0])


@jax.jit
def _clamped_interp(x, f, xq) -> Array:
    """Monotone cubic, clamped to the end values outside [x0, xn]; for two knots (e.g. a
    constant efficiency) that cubic is the straight line, evaluated as such (:func:`_line2`)."""
    if x.shape[-1] == 2:
        return _line2(x, f, xq)
    return _interp(jnp.clip(_f(xq), x[0], x[-1]), x, f)


@jax.jit
def _loglog_power(thrust_knots_N, power_knots_W, thrust_N) -> Array:
    """Monotone cubic in log-log, power-law (end-slope) continuation outside, 0 at T <= 0."""
    T = _f(thrust_N)
    lx, ly = jnp.log(thrust_knots_N), jnp.log(power_knots_W)
    pos = T > 0
    lt = jnp.log(jnp.where(pos, T, thrust_knots_N[0]))
    inside = _interp(jnp.clip(lt, lx[0], lx[-1]), lx, ly)
    ends = jnp.stack([lx[0], lx[-1]])
    s_lo, s_hi = interpax.interp1d(ends, lx, ly, method="monotonic", derivative=1)
    lp = inside + jnp.where(lt < lx[0], s_lo * (lt - lx[0]), 0.0)
    lp = lp + jnp.where(lt > lx[-1], s_hi * (lt - lx[-1]), 0.0)
    return jnp.where(pos, jnp.exp(lp), 0.0)


@jax.jit
def _circuit(kv_rpm_per_V, resistance_ohm, no_load_current_A, shaft_power_W, rpm):
    """(current [A], terminal voltage [V], electrical power [W]) of the DC motor circuit."""
    kv_si = kv_rpm_per_V * _RPM_TO_RAD_S
    omega = _f(rpm) * _RPM_TO_RAD_S
    turning = omega > 0
    torque = jnp.where(turning, _f(shaft_power_W) / jnp.where(turning, omega, 1.0), 0.0)
    current = torque * kv_si + no_load_current_A
    back_emf = jnp.where(turning, omega, 0.0) / kv_si
    voltage = current * resistance_ohm + back_emf
    return current, voltage, voltage * current


class EfficiencyTable(eqx.Module):
    """Motor efficiency vs thrust per motor (the paper's lookup table).

    Attributes:
        thrust_N: (n,) strictly increasing thrust knots per motor [N].
        efficiency: (n,) motor efficiency P_shaft / P_elec at the knots (0 < eta <= 1).
        max_current_A, max_power_W, max_thrust_N: limits (inf = none).
    eta(T) is a C1 monotonicity-preserving cubic (interpax ``"monotonic"``: no new extrema between
    knots), clamped to the end values outside the knots (zero slope there).
    """

    thrust_N: Array = eqx.field(converter=_f)
    efficiency: Array = eqx.field(converter=_f)
    max_current_A: Array = _limit_field()
    max_power_W: Array = _limit_field()
    max_thrust_N: Array = _limit_field()

    def __check_init__(self):
        if self.thrust_N.ndim != 1 or self.thrust_N.shape != self.efficiency.shape:
            raise ValueError(
                "EfficiencyTable: thrust_N and efficiency must be 1-D of equal length, got "
                f"{self.thrust_N.shape} and {self.efficiency.shape}"
            )
        if self.thrust_N.shape[0] < 2:
            raise ValueError("EfficiencyTable: need at least 2 knots")

    @staticmethod
    def constant(eta, **limits) -> EfficiencyTable:
        """A thrust-independent efficiency ``eta`` (two equal knots at 0 and 1 N, clamped)."""
        eta = _f(eta)
        return EfficiencyTable(
            thrust_N=jnp.array([0.0, 1.0]), efficiency=jnp.stack([eta, eta]), **limits
        )

    def efficiency_at(self, thrust_N) -> Array:
        """Motor efficiency at thrust ``thrust_N`` [N] per motor (broadcasts)."""
        return _clamped_interp(self.thrust_N, self.efficiency, thrust_N)


class PowerTable(eqx.Module):
    """Measured electrical power vs thrust per motor of one motor + propeller pair.

    Attributes:
        thrust_N: (n,) strictly increasing, positive thrust knots per motor [N].
        power_W: (n,) positive electrical power per motor at the knots [W].
        max_current_A, max_power_W, max_thrust_N: limits (inf = none).
    P(T) is a monotone cubic in log P vs log T (power laws are straight lines there), continued
    beyond the knots as the power law with the end slope (C1), and P(0) = 0.
    """

    thrust_N: Array = eqx.field(converter=_f)
    power_W: Array = eqx.field(converter=_f)
    max_current_A: Array = _limit_field()
    max_power_W: Array = _limit_field()
    max_thrust_N: Array = _limit_field()

    def __check_init__(self):
        if self.thrust_N.ndim != 1 or self.thrust_N.shape != self.power_W.shape:
            raise ValueError(
                "PowerTable: thrust_N and power_W must be 1-D of equal length, got "
                f"{self.thrust_N.shape} and {self.power_W.shape}"
            )
        if self.thrust_N.shape[0] < 2:
            raise ValueError("PowerTable: need at least 2 knots")

    def power_at(self, thrust_N) -> Array:
        """Electrical power [W] per motor at thrust ``thrust_N`` [N] per motor (broadcasts)."""
        return _loglog_power(self.thrust_N, self.power_W, thrust_N)

    def implied_efficiency(self, shaft_power_W, thrust_N) -> Array:
        """Efficiency P_shaft / P_table(T) that a shaft power model implies for this table.

        With a BEMT shaft power of the *same* propeller this is the motor (+ ESC) efficiency;
        values above 1 flag a rotor model that needs more power than the test measured.
        """
        P = self.power_at(thrust_N)
        return _f(shaft_power_W) / jnp.where(P > 0, P, 1.0) * (P > 0)


class CircuitMotor(eqx.Module):
    """First-order brushless DC motor equivalent circuit.

    Attributes:
        kv_rpm_per_V: speed constant Kv [rpm/V].
        resistance_ohm: winding (phase-to-phase) resistance R [ohm].
        no_load_current_A: no-load current I0 [A] (iron + friction losses, taken constant).
        max_current_A, max_power_W, max_thrust_N: limits (inf = none).

    With omega = rpm * 2 pi / 60 and Kv_SI = Kv * 2 pi / 60 [rad/s/V] (torque constant
    Kt = 1 / Kv_SI [N m/A]): Q = P_shaft / omega, I = Q Kv_SI + I0, V_m = I R + omega / Kv_SI,
    P_elec = V_m I = P_shaft + I^2 R + (omega / Kv_SI) I0.
    At rpm <= 0 the torque is taken as 0 (I = I0, V_m = I0 R).
    """

    kv_rpm_per_V: Array = eqx.field(converter=_f)
    resistance_ohm: Array = eqx.field(converter=_f)
    no_load_current_A: Array = eqx.field(converter=_f)
    max_current_A: Array = _limit_field()
    max_power_W: Array = _limit_field()
    max_thrust_N: Array = _limit_field()

    @property
    def kv_SI(self) -> Array:
        """Speed constant [rad/s per V]."""
        return self.kv_rpm_per_V * _RPM_TO_RAD_S

    def operating_point(self, shaft_power_W, rpm) -> tuple[Array, Array, Array]:
        """(motor current [A], motor terminal voltage [V], electrical power [W]) per motor."""
        return _circuit(
            self.kv_rpm_per_V, self.resistance_ohm, self.no_load_current_A, shaft_power_W, rpm
        )

    def back_emf_V(self, rpm) -> Array:
        """Back-EMF [V] at ``rpm``."""
        return jnp.maximum(_f(rpm), 0.0) * _RPM_TO_RAD_S / self.kv_SI

    def efficiency(self, shaft_power_W, rpm) -> Array:
        """Motor efficiency P_shaft / P_elec (0 where P_elec is 0)."""
        _, _, P = self.operating_point(shaft_power_W, rpm)
        return _f(shaft_power_W) / jnp.where(P > 0, P, 1.0) * (P > 0)

    def efficiency_table(self, thrust_N, shaft_power_W, rpm) -> EfficiencyTable:
        """Tabulate this motor's efficiency along a rotor's operating line.

        Args:
            thrust_N, shaft_power_W, rpm: (n,) samples of the rotor's thrust [N], shaft power [W]
                and rpm (e.g. a BEMT sweep), thrust strictly increasing.
        Returns an :class:`EfficiencyTable` with the same limits as this motor.
        """
        eta = self.efficiency(shaft_power_W, rpm)
        return EfficiencyTable(
            thrust_N=thrust_N,
            efficiency=eta,
            max_current_A=self.max_current_A,
            max_power_W=self.max_power_W,
            max_thrust_N=self.max_thrust_N,
        )


Motor = EfficiencyTable | PowerTable | CircuitMotor


def limits_exceeded(motor: Motor, power_W, thrust_N, voltage_V) -> Array:
    """True where battery current ``power_W / voltage_V`` [A], ``power_W`` [W] or ``thrust_N`` [N]
    exceed the motor's ``max_current_A``, ``max_power_W`` or ``max_thrust_N``."""
    P, T, V = _f(power_W), _f(thrust_N), _f(voltage_V)
    current = P * (1.0 / jnp.where(V > 0, V, 1.0))
    return (
        (current > motor.max_current_A)
        | (P > motor.max_power_W)
        | (T > motor.max_thrust_N)
        | ~(V > 0)
    )


def electrical_power_W(motor: Motor, shaft_power_W, thrust_N, rpm, voltage_V):
    """Electrical power per motor and a limit flag, for any motor model.

    Args:
        motor: an :class:`EfficiencyTable`, :class:`PowerTable` or :class:`CircuitMotor`.
        shaft_power_W: rotor shaft power per motor [W] (ignored by :class:`PowerTable`).
        thrust_N: thrust per motor [N] (ignored by :class:`CircuitMotor` except for the limit).
        rpm: rotor speed [rpm] (used by :class:`CircuitMotor` only).
        voltage_V: supply (nominal pack) voltage [V].
    Returns:
        (power_W, limit_flag): electrical power per motor [W] and a bool array, True where a limit
        is exceeded (battery current P / V above ``max_current_A``, P above ``max_power_W``, thrust
        above ``max_thrust_N``, or V <= 0; for :class:`CircuitMotor` also a required terminal
        voltage above ``voltage_V``). All inputs broadcast.
    """
    if isinstance(motor, EfficiencyTable):
        eta = motor.efficiency_at(thrust_N)
        power = _f(shaft_power_W) / eta
        extra = jnp.zeros(jnp.shape(power), dtype=bool)
    elif isinstance(motor, PowerTable):
        power = motor.power_at(thrust_N)
        extra = jnp.zeros(jnp.shape(power), dtype=bool)
    elif isinstance(motor, CircuitMotor):
        _, v_motor, power = motor.operating_point(shaft_power_W, rpm)
        extra = v_motor > _f(voltage_V)
    else:
        raise TypeError(f"electrical_power_W: unknown motor model {type(motor).__name__}")
    power = jnp.broadcast_to(
        power, jnp.broadcast_shapes(jnp.shape(power), jnp.shape(thrust_N), jnp.shape(voltage_V))
    )
    flag = limits_exceeded(motor, power, thrust_N, voltage_V) | extra
    return power, flag


def motor_efficiency(motor: Motor, shaft_power_W, thrust_N, rpm, voltage_V) -> Array:
    """P_shaft / P_elec for any motor model (0 where P_elec is 0)."""
    P, _ = electrical_power_W(motor, shaft_power_W, thrust_N, rpm, voltage_V)
    return _f(shaft_power_W) / jnp.where(P > 0, P, 1.0) * (P > 0)


# --------------------------------------------------------------------------------------------
# Loaders
# --------------------------------------------------------------------------------------------


class MotorTableError(ValueError):
    """A motor table that cannot be read: names the file, the line and the column."""


def _read_table(path, value_cols: dict[str, float], what: str):
    """Read (thrust_N, value) columns; ``value_cols`` maps accepted names to a scale factor."""
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise MotorTableError(f"{path}: cannot read {what} ({e})") from e
    rows = list(csv.reader(text.splitlines()))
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
    path, _, vcol, T, eta, L = _read_table(
        path, {"efficiency": 1.0, "efficiency_pct": 0.01}, "motor efficiency table"
    )
    bad = np.nonzero(~((eta > 0) & (eta <= 1)))[0]
    if bad.size:
        raise MotorTableError(f"{path}:{L[bad[0]]}: column {vcol!r}: efficiency not in (0, 1]")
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
