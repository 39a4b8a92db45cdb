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

Each model is a final subclass of :class:`AbstractMotor` and computes its own electrical power
(:meth:`AbstractMotor.power_and_flag`); :func:`electrical_power_W` adds the current / power /
thrust limit flag common to all. Each model also declares what its power depends on
(``uses_shaft_power``, ``uses_rpm``), so that a design method can refuse a model that ignores the
propeller, and whether it has a full-throttle torque-speed line
(:meth:`AbstractMotor.full_throttle_reason`). Units: thrust per motor [N], power per motor
[W], rpm [1/min], voltage [V] (the nominal pack voltage; battery current = P_elec / V, i.e. an
ideal ESC, as in the paper, which ignores ESC losses).

The readers of measured tables (and the shipped T-Motor data) are in
:mod:`stagedrone_jax.io.motor_tables`.
"""

from __future__ import annotations

import abc
import math
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jax import Array

from stagedrone_jax.numerics.interp import clamped_interp, loglog_power
from stagedrone_jax.numerics.units import RPM_TO_RAD_S
from stagedrone_jax.numerics.units import as_float as _f

__all__ = [
    "AbstractMotor",
    "CircuitMotor",
    "EfficiencyTable",
    "Motor",
    "NO_CIRCUIT",
    "PowerTable",
    "electrical_power_W",
    "limits_exceeded",
    "motor_efficiency",
]


def _limit_field():
    return eqx.field(default=math.inf, converter=_f)


#: what :meth:`AbstractMotor.full_throttle_reason` says for a model without a circuit
NO_CIRCUIT = "no circuit"


def _torque_circuit(kv_si, resistance_ohm, no_load_current_A, torque_Nm, omega):
    """(current [A], terminal voltage [V]) of the DC motor circuit delivering ``torque_Nm``
    [N m] at ``omega`` [rad/s]: I = Q Kv_SI + I0, V_m = I R + omega / Kv_SI (back-EMF 0 at
    omega <= 0). The one place the circuit's forward equations are written."""
    current = torque_Nm * kv_si + no_load_current_A
    back_emf = jnp.where(omega > 0, omega, 0.0) / kv_si
    return current, current * resistance_ohm + back_emf


def _circuit(kv_rpm_per_V, resistance_ohm, no_load_current_A, shaft_power_W, rpm):
    """(current [A], terminal voltage [V], electrical power [W]) of the DC motor circuit."""
    kv_si = kv_rpm_per_V * RPM_TO_RAD_S
    omega = _f(rpm) * RPM_TO_RAD_S
    turning = omega > 0
    torque = jnp.where(turning, _f(shaft_power_W) / jnp.where(turning, omega, 1.0), 0.0)
    current, voltage = _torque_circuit(kv_si, resistance_ohm, no_load_current_A, torque, omega)
    return current, voltage, voltage * current


class AbstractMotor(eqx.Module):
    """Shaft power per motor -> electrical power per motor, with limits.

    Subclasses are final (equinox's abstract/final pattern) and say what their power depends on:
    ``uses_shaft_power`` is False for a model that ignores the rotor's shaft power (a measured
    power table, which already contains its own propeller), ``uses_rpm`` is True for a model that
    needs the rotor speed (the circuit model). Every model carries the limits ``max_current_A``,
    ``max_power_W`` and ``max_thrust_N`` (inf = none), checked by :func:`limits_exceeded`.
    A model says itself whether it has a full-throttle torque-speed line
    (:meth:`full_throttle_reason`: by default it has none, :class:`CircuitMotor` overrides it
    and the ``full_throttle_*`` line methods).
    """

    uses_shaft_power: eqx.AbstractClassVar[bool]
    uses_rpm: eqx.AbstractClassVar[bool]
    has_efficiency: eqx.AbstractClassVar[bool]  # one efficiency that a spread can scale

    @abc.abstractmethod
    def power_and_flag(self, shaft_power_W, thrust_N, rpm, voltage_V) -> tuple[Array, Array]:
        """(electrical power per motor [W], a model-specific limit flag)."""

    @abc.abstractmethod
    def with_efficiency_factor(self, factor, clip: bool = True) -> AbstractMotor:
        """This motor with its efficiency multiplied by ``factor`` (at most 1 when ``clip``).

        Raises ValueError for a model that has no single efficiency to scale."""

    def implied_efficiency_exceeds_one(
        self, shaft_power_W, thrust_N, rpm=None, voltage_V=None
    ) -> Array:
        """True where this motor's electrical power is below the rotor's shaft power, i.e. where
        the motor would deliver more power than it draws (efficiency P_shaft / P_elec > 1).

        A motor cannot do that, so where it is True the rotor model and the motor model disagree:
        typically a measured :class:`PowerTable` (which ignores the shaft power) used with a
        rotor geometry or polar that needs more power than the tested propeller did (issue 18:
        a BEMT shaft power of 262 W against a table's 214 W, 1.22), or an efficiency scaled past
        1 (``with_efficiency_factor(..., clip=False)``). Pure JAX; broadcasts; jit / vmap safe.

        Args:
            shaft_power_W: rotor shaft power per motor [W].
            thrust_N: thrust per motor [N].
            rpm: rotor speed [rpm]; required for a model that uses it (:class:`CircuitMotor`),
                ignored by the others.
            voltage_V: supply voltage [V] (unused by the power itself; default inf).
        Returns:
            bool array: ``P_shaft > 0`` and ``P_shaft > P_elec (1 + 1e-9)`` (an efficiency of
            exactly 1 within rounding is not flagged; False where P_elec is NaN).
        Raises:
            TypeError: ``rpm`` left out for a model that needs it.
        """
        if rpm is None:
            if self.uses_rpm:
                raise TypeError(
                    f"{type(self).__name__}.implied_efficiency_exceeds_one needs rpm (the "
                    "electrical power of this model depends on the rotor speed)"
                )
            rpm = 0.0
        voltage_V = jnp.inf if voltage_V is None else voltage_V
        power, _ = self.power_and_flag(shaft_power_W, thrust_N, rpm, voltage_V)
        shaft = _f(shaft_power_W)
        return (shaft > 0) & (shaft > power * (1.0 + 1e-9))

    # Full throttle: the ESC passes the whole supply voltage to the motor (V_m = V). Only a
    # model with a torque-speed line at a given voltage (the circuit) has such a point; the
    # others say why not, and their line methods raise.

    def full_throttle_reason(self, voltage_V) -> str | None:
        """Why this motor has no full-throttle torque-speed line at ``voltage_V`` [V], or None
        when it has one (then :meth:`full_throttle_torque_Nm`, :meth:`full_throttle_current_A`
        and :meth:`full_throttle_no_load_rpm` apply). Python-side (not traceable): reads the
        motor's parameters as floats.

        The default is :data:`NO_CIRCUIT` (``"no circuit"``): a table model (efficiency or
        power vs thrust) has no torque-speed line, so no full throttle; :class:`CircuitMotor`
        overrides it."""
        return NO_CIRCUIT

    def full_throttle_torque_Nm(self, voltage_V, rpm) -> Array:
        """Shaft torque [N m] the motor delivers at ``rpm`` with ``voltage_V`` [V] across it.
        Raises NotImplementedError for a model without full throttle
        (:meth:`full_throttle_reason`)."""
        raise NotImplementedError(f"{type(self).__name__} has no full throttle ({NO_CIRCUIT})")

    def full_throttle_current_A(self, voltage_V, rpm) -> Array:
        """Motor current [A] at ``rpm`` with ``voltage_V`` [V] across it. Raises
        NotImplementedError for a model without full throttle (:meth:`full_throttle_reason`)."""
        raise NotImplementedError(f"{type(self).__name__} has no full throttle ({NO_CIRCUIT})")

    def full_throttle_no_load_rpm(self, voltage_V) -> Array:
        """Speed [rpm] at which the full-throttle torque falls to 0. Raises
        NotImplementedError for a model without full throttle (:meth:`full_throttle_reason`)."""
        raise NotImplementedError(f"{type(self).__name__} has no full throttle ({NO_CIRCUIT})")


class EfficiencyTable(AbstractMotor):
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
    uses_shaft_power: ClassVar[bool] = True
    uses_rpm: ClassVar[bool] = False
    has_efficiency: ClassVar[bool] = True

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
        return clamped_interp(self.thrust_N, self.efficiency, thrust_N)

    def power_and_flag(self, shaft_power_W, thrust_N, rpm, voltage_V):
        power = _f(shaft_power_W) / self.efficiency_at(thrust_N)
        return power, jnp.zeros(jnp.shape(power), dtype=bool)

    def with_efficiency_factor(self, factor, clip: bool = True) -> EfficiencyTable:
        eff = self.efficiency * factor
        return eqx.tree_at(lambda m: m.efficiency, self, jnp.minimum(eff, 1.0) if clip else eff)


class PowerTable(AbstractMotor):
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
    uses_shaft_power: ClassVar[bool] = False  # the table already contains its propeller
    uses_rpm: ClassVar[bool] = False
    has_efficiency: ClassVar[bool] = True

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
        return loglog_power(self.thrust_N, self.power_W, thrust_N)

    def implied_efficiency(self, shaft_power_W, thrust_N) -> Array:
        """Efficiency P_shaft / P_table(T) that a shaft power model implies for this table.

        With a BEMT shaft power of the *same* propeller this is the motor (+ ESC) efficiency;
        values above 1 flag a rotor model that needs more power than the test measured.
        """
        P = self.power_at(thrust_N)
        return _f(shaft_power_W) / jnp.where(P > 0, P, 1.0) * (P > 0)

    def power_and_flag(self, shaft_power_W, thrust_N, rpm, voltage_V):
        power = self.power_at(thrust_N)
        return power, jnp.zeros(jnp.shape(power), dtype=bool)

    def with_efficiency_factor(self, factor, clip: bool = True) -> PowerTable:
        return eqx.tree_at(lambda m: m.power_W, self, self.power_W / factor)


class CircuitMotor(AbstractMotor):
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
    uses_shaft_power: ClassVar[bool] = True
    uses_rpm: ClassVar[bool] = True
    has_efficiency: ClassVar[bool] = False

    @property
    def kv_SI(self) -> Array:
        """Speed constant [rad/s per V]."""
        return self.kv_rpm_per_V * RPM_TO_RAD_S

    def operating_point(self, shaft_power_W, rpm) -> tuple[Array, Array, Array]:
        """(motor current [A], motor terminal voltage [V], electrical power [W]) per motor."""
        return _circuit(
            self.kv_rpm_per_V, self.resistance_ohm, self.no_load_current_A, shaft_power_W, rpm
        )

    def back_emf_V(self, rpm) -> Array:
        """Back-EMF [V] at ``rpm``."""
        return jnp.maximum(_f(rpm), 0.0) * RPM_TO_RAD_S / self.kv_SI

    def voltage_for_torque_V(self, torque_Nm, rpm) -> Array:
        """Terminal voltage [V] the motor needs to deliver shaft torque ``torque_Nm`` [N m] at
        ``rpm``: V_m = omega / Kv_SI + R (Q Kv_SI + I0) = omega Kt + R (Q / Kt + I0) with the
        torque constant Kt = 1 / Kv_SI (the circuit of :meth:`operating_point` in torque
        rather than shaft power; back-EMF 0 at rpm <= 0). A design that sizes the winding for a
        pack voltage solves ``voltage_for_torque_V(Q, rpm) = V`` (components/scaling.py
        ``full_throttle_kv_rpm_per_V``). Pure JAX; broadcasts; differentiable in every field."""
        _, voltage = _torque_circuit(
            self.kv_SI,
            self.resistance_ohm,
            self.no_load_current_A,
            _f(torque_Nm),
            _f(rpm) * RPM_TO_RAD_S,
        )
        return voltage

    def full_throttle_reason(self, voltage_V) -> str | None:
        """None where the circuit has a finite full-throttle point at ``voltage_V`` [V]
        (R > 0, Kv > 0 and I0 R < V: the motor then delivers torque from stall up to its
        no-load speed), else the reason (a string naming Kv, R, I0 and V)."""
        volts = float(voltage_V)
        res = float(self.resistance_ohm)
        i0 = float(self.no_load_current_A)
        kv = float(self.kv_rpm_per_V)
        if not (res > 0 and kv > 0 and volts > i0 * res):
            return (
                f"the circuit (Kv {kv:g} rpm/V, R {res:g} ohm, I0 {i0:g} A) at {volts:g} V has "
                "no finite full-throttle point (R <= 0, or I0 R >= V)"
            )
        return None

    def full_throttle_current_A(self, voltage_V, rpm) -> Array:
        """Motor current [A] with the whole ``voltage_V`` [V] across the motor at ``rpm``:
        the circuit V = omega / Kv_SI + I R solved for I = (V - omega / Kv_SI) / R (back-EMF 0
        at rpm <= 0); it falls linearly with speed. Pure JAX; broadcasts."""
        return (_f(voltage_V) - self.back_emf_V(rpm)) / self.resistance_ohm

    def full_throttle_torque_Nm(self, voltage_V, rpm) -> Array:
        """Shaft torque [N m] with the whole ``voltage_V`` [V] across the motor at ``rpm``:
        I = Q Kv_SI + I0 solved for Q = (I - I0) / Kv_SI with the current of
        :meth:`full_throttle_current_A`; it falls linearly from the stall torque to 0 at
        :meth:`full_throttle_no_load_rpm`. Pure JAX; broadcasts."""
        return (self.full_throttle_current_A(voltage_V, rpm) - self.no_load_current_A) / (
            self.kv_SI
        )

    def full_throttle_no_load_rpm(self, voltage_V) -> Array:
        """No-load speed [rpm] at ``voltage_V`` [V], where the full-throttle torque is 0
        (I = I0): Kv (V - I0 R). Pure JAX; broadcasts."""
        return (_f(voltage_V) - self.no_load_current_A * self.resistance_ohm) * self.kv_rpm_per_V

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

    def power_and_flag(self, shaft_power_W, thrust_N, rpm, voltage_V):
        _, v_motor, power = self.operating_point(shaft_power_W, rpm)
        return power, v_motor > _f(voltage_V)

    def with_efficiency_factor(self, factor, clip: bool = True) -> CircuitMotor:
        raise ValueError(
            "a motor efficiency spread needs motor.model 'constant', 'efficiency_table' or "
            "'power_table' (the circuit model has no single efficiency to scale); set "
            "uncertainty.motor_efficiency_rel_std = 0"
        )


Motor = AbstractMotor  # any motor model (kept as the name used in type hints)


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
        motor: any :class:`AbstractMotor`.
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
    if not isinstance(motor, AbstractMotor):  # a clear error, not an AttributeError below
        raise TypeError(f"electrical_power_W: {type(motor).__name__} is not an AbstractMotor")
    power, extra = motor.power_and_flag(shaft_power_W, thrust_N, rpm, voltage_V)
    power = jnp.broadcast_to(
        power, jnp.broadcast_shapes(jnp.shape(power), jnp.shape(thrust_N), jnp.shape(voltage_V))
    )
    flag = limits_exceeded(motor, power, thrust_N, voltage_V) | extra
    return power, flag


def motor_efficiency(motor: Motor, shaft_power_W, thrust_N, rpm, voltage_V) -> Array:
    """P_shaft / P_elec for any motor model (0 where P_elec is 0)."""
    P, _ = electrical_power_W(motor, shaft_power_W, thrust_N, rpm, voltage_V)
    return _f(shaft_power_W) / jnp.where(P > 0, P, 1.0) * (P > 0)
