"""Bounded scalar root finding with implicit differentiation.

Every solve in the package (per-element inflow angle, RPM for a thrust, endurance for a battery
budget) is a scalar root ``f(x, params) = 0`` on a known bracket. We run a fixed number of
Illinois (modified regula falsi) steps inside ``lax.fori_loop`` -- bracket-preserving, derivative
free, superlinear, and with a cost that does not depend on the data, which keeps vmapped lanes in
lock step -- and wrap it in ``jax.lax.custom_root`` so derivatives come from the implicit function
theorem at the converged root (dx/dp = -f_p / f_x), never from back-propagating through the loop.

Why not optimistix: its scalar solvers are Bisection (linear convergence, ~45 steps in float64) and
Newton/Chord (not bracket-safe on the multi-root post-stall residuals the CCBlade users report).
``lax.custom_root`` is JAX's own implicit-differentiation primitive, so nothing here is a
hand-rolled adjoint.
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
from jax import lax


def illinois(f: Callable, lo, hi, n_iter: int, f_lo=None, f_hi=None):
    """Fixed-iteration Illinois root search of ``f`` on [lo, hi] (no derivatives flow through).

    Returns ``(x, bracketed)``; ``bracketed`` is False when f(lo), f(hi) have the same sign, in
    which case x is the end with the smaller |f|. ``f_lo`` / ``f_hi``: f at the ends, when the
    caller has them already.
    """
    lo = jnp.asarray(lo)
    hi = jnp.asarray(hi)
    flo = f(lo) if f_lo is None else f_lo
    fhi = f(hi) if f_hi is None else f_hi
    bracketed = (flo * fhi) <= 0.0

    def body(_, state):
        a, b, fa, fb, side = state
        denom = fb - fa
        safe = jnp.abs(denom) > 0.0
        c = jnp.where(safe, (a * fb - b * fa) / jnp.where(safe, denom, 1.0), 0.5 * (a + b))
        # keep the iterate strictly inside the bracket
        c = jnp.clip(c, jnp.minimum(a, b), jnp.maximum(a, b))
        fc = f(c)
        same_as_b = fc * fb > 0.0
        # replace b (with Illinois halving of fa when b was replaced twice in a row)
        a_new = jnp.where(same_as_b, a, b)
        fa_new = jnp.where(same_as_b, jnp.where(side == -1, 0.5 * fa, fa), fb)
        side_new = jnp.where(same_as_b, -1, 1).astype(jnp.int32)
        b_new = c
        fb_new = fc
        done = fc == 0.0
        a_new = jnp.where(done, c, a_new)
        fa_new = jnp.where(done, fc, fa_new)
        return a_new, b_new, fa_new, fb_new, side_new

    # the side flag starts batched like the bracket (a where on it, folded by XLA): a loop
    # carry that starts unbatched makes vmap batch the loop's body twice
    side = jnp.where(bracketed, 0, 0).astype(jnp.int32)
    state = (lo, hi, flo, fhi, side)
    a, b, fa, fb, _ = lax.fori_loop(0, n_iter, body, state)
    x = jnp.where(jnp.abs(fb) <= jnp.abs(fa), b, a)
    fallback = jnp.where(jnp.abs(flo) <= jnp.abs(fhi), lo, hi)
    return jnp.where(bracketed, x, fallback), bracketed


def bracketed_root(f: Callable, lo, hi, n_iter: int = 30, f_lo=None, f_hi=None):
    """Root of scalar ``f`` (closing over any differentiable parameters) on [lo, hi].

    Differentiable with respect to everything ``f`` closes over, by implicit differentiation.
    Returns ``(x, bracketed)``: ``bracketed`` is False when f has the same sign at both ends.
    ``f_lo`` / ``f_hi``: optional values of f at the ends, used only to start the search (no
    derivatives flow through them).
    """
    f_lo = None if f_lo is None else lax.stop_gradient(f_lo)
    f_hi = None if f_hi is None else lax.stop_gradient(f_hi)

    def solve(g, x0):
        x, ok = illinois(g, lax.stop_gradient(lo), lax.stop_gradient(hi), n_iter, f_lo, f_hi)
        # the bracket flag rides along as aux; a float, since custom_root's JVP cannot carry bool
        return x, ok.astype(x.dtype)

    x, ok = lax.custom_root(f, 0.5 * (lo + hi), solve, scalar_tangent_solve, has_aux=True)
    return x, lax.stop_gradient(ok) > 0.5


def scalar_tangent_solve(g, y):
    """The tangent solve of a scalar ``lax.custom_root``: y / g'(x), 0 where the slope is 0."""
    slope = g(jnp.ones_like(y))
    safe = jnp.abs(slope) > 0.0
    return jnp.where(safe, y / jnp.where(safe, slope, 1.0), 0.0)


__all__ = ["illinois", "bracketed_root", "scalar_tangent_solve"]
