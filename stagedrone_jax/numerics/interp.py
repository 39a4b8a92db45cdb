"""Interpolation kernels shared by the component models (plain functions: callers jit).

Monotone cubics are interpax's ``"monotonic"`` method (C1, no new extrema between knots).
interpax is imported where a cubic is built: the two-knot tables of most configs never need it,
and its import is a tenth of a second of every command.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from stagedrone_jax.numerics.units import as_float as _f


def monotone_cubic(xq, x, f) -> Array:
    """interpax monotone cubic (C1, no new extrema) on any query shape; xq inside [x0, xn]."""
    import interpax

    xq = _f(xq)
    return interpax.interp1d(xq.ravel(), x, f, method="monotonic").reshape(xq.shape)


def line2(x, f, xq) -> Array:
    """The straight line through two knots ``(x[0], f[0])``, ``(x[1], f[1])``, clamped to the end
    values outside them: what the monotone cubic through two points is (both end slopes equal the
    secant). Plain arithmetic, no spline build or table search, because this runs in every stage
    step of every sweep (benchmarks/NOTES.md, optimisation B). Exactly ``f[0]`` when
    ``f[0] == f[1]``."""
    slope = (f[1] - f[0]) / (x[1] - x[0])
    return f[0] + slope * (jnp.clip(_f(xq), x[0], x[1]) - x[0])


def clamped_interp(x, f, xq) -> Array:
    """Monotone cubic, clamped to the end values outside [x0, xn]; for two knots (e.g. a
    constant efficiency) that cubic is the straight line, evaluated as such (:func:`line2`)."""
    if x.shape[-1] == 2:
        return line2(x, f, xq)
    return monotone_cubic(jnp.clip(_f(xq), x[0], x[-1]), x, f)


def loglog_power(thrust_knots_N, power_knots_W, thrust_N) -> Array:
    """Monotone cubic in log-log, power-law (end-slope) continuation outside, 0 at T <= 0."""
    import interpax

    T = _f(thrust_N)
    lx, ly = jnp.log(thrust_knots_N), jnp.log(power_knots_W)
    pos = T > 0
    lt = jnp.log(jnp.where(pos, T, thrust_knots_N[0]))
    inside = monotone_cubic(jnp.clip(lt, lx[0], lx[-1]), lx, ly)
    ends = jnp.stack([lx[0], lx[-1]])
    s_lo, s_hi = interpax.interp1d(ends, lx, ly, method="monotonic", derivative=1)
    lp = inside + jnp.where(lt < lx[0], s_lo * (lt - lx[0]), 0.0)
    lp = lp + jnp.where(lt > lx[-1], s_hi * (lt - lx[-1]), 0.0)
    return jnp.where(pos, jnp.exp(lp), 0.0)
