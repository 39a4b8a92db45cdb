"""Shaft power and RPM of a fixed-pitch rotor as smooth functions of thrust.

The staging recursion asks one question hundreds of thousands of times per design: "what shaft
power (and RPM) does this rotor need to hover at thrust T?". Solving RPM by BEMT at every stage
is exact but costs ~10 BEMT passes per stage. Instead we run BEMT once at ``n_samples`` RPMs
spanning the thrust range (one vmapped pass, no RPM solve), and fit ln P and ln RPM as Chebyshev
series in ln T by least squares. For hover ln P(ln T) is nearly linear (slope 1.5 at constant FM),
so a degree-10 series reproduces the direct RPM solve to rounding for Re-independent polars
(tested in tests/test_staging.py against :func:`stagedrone_jax.aero.bemt.hover_at_thrust`).
With the Re-dependent default polar the BEMT itself is only piecewise smooth: the low-Re
NeuralFoil section stalls abruptly, and inboard stations operating at that edge jump from the
stalled to the attached inflow root as RPM rises (a fold of the BEMT residual, not solver path
dependence). The least-squares fit smooths those jumps: typically 0.3 % from the direct solve, up
to 1.5-2 % next to a jump (measured in tests/test_staging.py; docs/validation.md). The fit is a pure
function of the BEMT samples, so gradients with respect to the design flow through it exactly.
Those steps go with ``BemtOptions(root="blend")`` (continuous through the stall band; off by
default so that the paper cases keep their numbers; docs/validation.md section 6).

Status: ``status`` ORs the samples' failure bits (INFLOW_NOT_BRACKETED, NOT_CONVERGED), plus
NO_THRUST and NOT_MONOTONE of the fit; ``notices`` ORs the samples' notice bits (RE_BELOW_TABLE,
RE_ABOVE_TABLE, ALPHA_OUTSIDE_DATA) over the samples inside the requested thrust range (the
fit also samples 25 % beyond it in rpm).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from stagedrone_jax.aero.bemt import BemtOptions, RotorStatus, checked_radius, hover
from stagedrone_jax.components.atmosphere import Atmosphere
from stagedrone_jax.components.polar import AbstractPolar
from stagedrone_jax.components.rotor import Rotor
from stagedrone_jax.numerics.checks import finite_positive, require, require_ordered

CT_MIN = 1e-8  # thrust coefficient below which a rotor counts as making no thrust (flying
# rotors have C_T ~ 1e-3 to 2e-2; 1e-8 is far below any of them and far above rounding)


class PowerCurve(eqx.Module):
    """ln(shaft power) and ln(RPM) as Chebyshev series in ln(thrust) on [ln T_lo, ln T_hi]."""

    log_thrust_lo: Array
    log_thrust_hi: Array
    coef_log_power: Array
    coef_log_rpm: Array
    radius_m: Array
    density_kg_m3: Array
    solidity: Array
    status: Array  # RotorStatus failure flags (FAILURE_BITS, NO_THRUST) from the samples
    #: RotorStatus notice bits (NOTICE_BITS: Re or alpha outside the polar's data) of the
    #: samples whose thrust lies in the requested range; kept out of ``status`` because they
    #: flag numbers to show with a warning, not a failed rotor model
    notices: Array = eqx.field(default=0)

    @property
    def thrust_range_N(self):
        return jnp.exp(self.log_thrust_lo), jnp.exp(self.log_thrust_hi)

    def log_eval(self, thrust_N):
        """(ln thrust, ln shaft power [W], ln rpm, in_range) at ``thrust_N``: the series before
        the exponentials (the stage step tests the blade loading in logs and needs no rpm)."""
        t = jnp.asarray(thrust_N)
        safe_t = jnp.where(t > 0, t, 1.0)
        x = jnp.log(safe_t)
        lo, hi = self.log_thrust_lo, self.log_thrust_hi
        in_range = (t > 0) & (x >= lo - 1e-9) & (x <= hi + 1e-9)
        # one reciprocal per curve instead of a division per query (divisions are the costly
        # arithmetic in the stage step: benchmarks/NOTES.md section 8)
        u = jnp.clip((2.0 * x - (lo + hi)) * (1.0 / (hi - lo)), -1.0, 1.0)
        return x, chebval(u, self.coef_log_power), chebval(u, self.coef_log_rpm), in_range

    def __call__(self, thrust_N):
        """(shaft power [W], rpm, in_range) at ``thrust_N``; outside the sampled range the series
        is evaluated at the nearest end and ``in_range`` is False."""
        _, log_p, log_n, in_range = self.log_eval(thrust_N)
        return jnp.exp(log_p), jnp.exp(log_n), in_range

    def _loading_scale(self, rpm):
        """rho A (Omega R)^2 sigma: the thrust at C_T / sigma = 1 [N]."""
        v_tip = rpm * (2.0 * jnp.pi / 60.0) * self.radius_m
        q = self.density_kg_m3 * jnp.pi * self.radius_m**2 * v_tip**2
        return q * self.solidity

    def ct_over_sigma(self, thrust_N, rpm):
        """Blade loading C_T / sigma at a thrust and RPM."""
        return thrust_N / self._loading_scale(rpm)

    def loading_exceeds_log(self, log_thrust, log_rpm, limit):
        """``ct_over_sigma(T, rpm) > limit`` (``limit`` > 0, inf = none) from ln T and ln rpm
        (:meth:`log_eval`), as ln T - 2 ln rpm > ln(limit * rho A (Omega R / rpm)^2 sigma): no
        division and no rpm (tests/test_kernels.py)."""
        return log_thrust - 2.0 * log_rpm > jnp.log(limit * self._loading_scale(1.0))


def chebval(u, coef):
    """Clenshaw evaluation of sum_k coef[k] T_k(u)."""
    b1 = jnp.zeros_like(u)
    b2 = jnp.zeros_like(u)
    for c in coef[:0:-1]:
        b1, b2 = 2.0 * u * b1 - b2 + c, b1
    return u * b1 - b2 + coef[0]


def _cheb_vander(u, degree: int):
    cols = [jnp.ones_like(u), u]
    for _ in range(2, degree + 1):
        cols.append(2.0 * u * cols[-1] - cols[-2])
    return jnp.stack(cols[: degree + 1], axis=-1)


def _spd_solve(A, B):
    """Solve ``A X = B`` for a small symmetric positive-definite ``A`` (n, n) by a Cholesky
    factorisation in plain array operations, each of its three sweeps one bounded loop.

    Used instead of ``jnp.linalg.solve`` for the (degree+1)^2 normal equations of the fit: under
    ``vmap`` over designs that becomes a batched LAPACK ``getrf`` custom call whose parallel batch
    map deadlocked the jaxlib 0.10.2 CPU runtime on this 2-core machine (two CPU devices, 512+
    designs; one device, 4096 designs: every pool thread waiting in ``ParallelBatchMap``,
    benchmarks/NOTES.md). n = 11 here: ~n^3/6 multiply-adds, negligible next to the BEMT. Loops
    rather than the 3 n unrolled steps of differently shaped slices, which XLA compiled for
    1.3-1.6 s (0.5 s as loops); the terms a step does not use are masked to zero."""
    n = A.shape[-1]
    idx = jnp.arange(n)

    def factor(j, L):  # column j of L; the columns from j on are still zero
        col = A[:, j] - jnp.where(idx < j, L, 0.0) @ jnp.where(idx < j, L[j], 0.0)
        return L.at[:, j].set(jnp.where(idx >= j, col / jnp.sqrt(col[j]), 0.0))

    L = jax.lax.fori_loop(0, n, factor, jnp.zeros_like(A))

    def forward(j, Y):  # L Y = B
        return Y.at[j].set((Y[j] - jnp.where(idx < j, L[j], 0.0) @ Y) / L[j, j])

    def back(k, X):  # L^T X = Y
        j = n - 1 - k
        return X.at[j].set((X[j] - jnp.where(idx > j, L[:, j], 0.0) @ X) / L[j, j])

    Y = jax.lax.fori_loop(0, n, forward, jnp.asarray(B))
    return jax.lax.fori_loop(0, n, back, Y)


def power_curve(
    rotor: Rotor,
    polar: AbstractPolar,
    thrust_lo_N,
    thrust_hi_N,
    atmosphere: Atmosphere | None = None,
    options: BemtOptions | None = None,
    *,
    n_samples: int = 24,
    degree: int = 10,
    check: bool = True,
) -> PowerCurve:
    """Sample hover BEMT over RPM so that the thrusts cover [thrust_lo_N, thrust_hi_N] and fit.

    The RPM span comes from C_T at a reference tip speed (C_T depends on RPM only through Re),
    widened by 25 % each way; RPM samples are Chebyshev-distributed in ln(RPM).

    ``check`` (default): the bounds must be finite with 0 < thrust_lo_N <= thrust_hi_N, and the
    radius finite and > 0 (ValueError for values known now, a run-time error of the compiled code
    for traced ones; :mod:`stagedrone_jax.numerics.checks`). ``check=False`` is for callers that
    checked at their own edge.
    """
    if check:
        rotor = checked_radius(rotor)
        thrust_lo_N = require(thrust_lo_N, finite_positive, "thrust_lo_N", "must be finite, > 0 N")
        thrust_hi_N = require(thrust_hi_N, finite_positive, "thrust_hi_N", "must be finite, > 0 N")
        thrust_hi_N = require_ordered(thrust_lo_N, thrust_hi_N, "thrust_lo_N", "thrust_hi_N", " N")
    atm = Atmosphere() if atmosphere is None else atmosphere
    dtype = rotor.radius_m.dtype
    rpm_ref = 150.0 / rotor.radius_m * 60.0 / (2.0 * jnp.pi)
    ref = hover(rotor, polar, rpm_ref, atm, options, check=False)
    # A rotor whose C_T is below CT_MIN makes no thrust (e.g. a symmetric section at zero pitch
    # gives C_T ~ 1e-100 from rounding): flagged NO_THRUST with a benign, zero-gradient curve.
    lifts = ref.C_T > CT_MIN
    ct_ref = jnp.where(lifts, ref.C_T, 1.0)

    def rpm_for(t):
        omega = jnp.sqrt(t / (atm.density_kg_m3 * jnp.pi * rotor.radius_m**4 * ct_ref))
        return omega * 60.0 / (2.0 * jnp.pi)

    x_lo = jnp.log(rpm_for(jnp.asarray(thrust_lo_N, dtype)) / 1.25)
    x_hi = jnp.log(rpm_for(jnp.asarray(thrust_hi_N, dtype)) * 1.25)
    # no stop_gradient on the span: the fit is not exact where the BEMT has stall steps, so
    # where the samples sit matters, and the span moves with the design (AD must see that)
    k = jnp.arange(n_samples, dtype=dtype)
    nodes = -jnp.cos(jnp.pi * (k + 0.5) / n_samples)  # Chebyshev nodes in (-1, 1), ascending
    rpms = jnp.exp(0.5 * (x_lo + x_hi) + 0.5 * (x_hi - x_lo) * nodes)
    perf = jax.vmap(lambda n: hover(rotor, polar, n, atm, options, check=False))(rpms)
    thrust = perf.thrust_N
    good = (thrust > 0) & (perf.power_W > 0)
    monotone = jnp.all(jnp.diff(thrust) > 0)
    ok = jnp.all(good) & monotone & lifts
    # where not ok, fit a placeholder P ~ T^1.5 on unit thrusts (double where: finite gradients)
    fallback_t = jnp.exp(k / n_samples)
    safe_t = jnp.where(ok, jnp.where(good, thrust, 1.0), fallback_t)
    safe_p = jnp.where(ok, jnp.where(good, perf.power_W, 1.0), fallback_t**1.5)
    lt = jnp.log(safe_t)
    lo = lt[0]
    hi = jnp.where(ok, lt[-1], lt[0] + 1.0)
    u = jnp.clip((2.0 * lt - (lo + hi)) / (hi - lo), -1.0, 1.0)
    V = _cheb_vander(u, degree)
    gram = V.T @ V + 1e-12 * jnp.eye(degree + 1, dtype=dtype)
    coef_p, coef_n = _spd_solve(gram, V.T @ jnp.stack([jnp.log(safe_p), jnp.log(rpms)], -1)).T
    # each failure its own bit, so that a design is reported infeasible for the right reason
    status = jnp.bitwise_or.reduce(perf.status)
    t_lo = jnp.asarray(thrust_lo_N, dtype)
    t_hi = jnp.asarray(thrust_hi_N, dtype)
    inside = (thrust >= t_lo * (1.0 - 1e-9)) & (thrust <= t_hi * (1.0 + 1e-9))
    notices = jnp.bitwise_or.reduce(jnp.where(inside, perf.notices, 0))
    status = status | jnp.where(lifts & jnp.all(good), 0, int(RotorStatus.NO_THRUST))
    status = status | jnp.where(monotone, 0, int(RotorStatus.NOT_MONOTONE))
    return PowerCurve(
        log_thrust_lo=lo,
        log_thrust_hi=hi,
        coef_log_power=coef_p,
        coef_log_rpm=coef_n,
        radius_m=rotor.radius_m,
        density_kg_m3=jnp.asarray(atm.density_kg_m3, dtype),
        solidity=rotor.solidity,
        status=status.astype(jnp.int32),
        notices=notices.astype(jnp.int32),
    )
