"""Hover blade-element momentum theory (BEMT) with Prandtl tip loss and tabulated polars.

Model (Kim & Son 2025, eqs 5-9; Leishman, *Principles of Helicopter Aerodynamics*, ch. 3;
Ning 2014 for the one-unknown residual). At each station r (r/R) with local solidity
sigma_r = N_b c / (pi R) and inflow angle phi, annular momentum (with Prandtl factor F) and the
blade element give the same thrust when

    g(phi) = 4 F r sin(phi) |sin(phi)| - (sigma_r / 2) (cl cos(phi) - cd sin(phi)) = 0,
    alpha = theta - phi,   cl, cd = polar(alpha, Re),

which holds with or without swirl (swirl only rescales the local velocity). The paper's closed
form (eq 9) is the linear-lift, small-angle case of the same balance; with nonlinear tabulated
polars we solve g per element on a bracket (see :mod:`stagedrone_jax.numerics.rootfind`). The
bracket is
(0, pi/2) when the element makes positive lift at phi = 0 and (-pi/2, 0) otherwise, so negative
local pitch and deep stall still give one well-defined root. Where an abrupt stall gives an
element three roots (a fold, over a narrow band of pitch or rpm), ``BemtOptions.root`` says
which: the one Illinois reaches (default, unchanged results; it jumps where the stalled pair
appears), the outermost (attached) one, or a continuous blend of the two (docs/validation.md
section 6). The residual where the search stops is checked: NOT_CONVERGED when it is not ~0.

Status: ``status`` holds failure bits (:data:`FAILURE_BITS`, plus NO_THRUST); ``notices`` holds
bits for numbers computed outside the polar's data (Re or alpha outside the table, Mach above
the drag rise; :data:`NOTICE_BITS`), to be shown, not treated as infeasible. Optional
corrections, all off by default: Prandtl-Glauert compressibility and Snel rotational stall delay
(:class:`BemtOptions`).

Loads, with U the local speed over Omega R:  dC_T = (sigma_r/2) U^2 (cl cos phi - cd sin phi) dr,
dC_Q = (sigma_r/2) U^2 (cl sin phi + cd cos phi) r dr; U = r (1 - a') / cos(phi), and a' = 0
without swirl (the paper's and Leishman's hover model; default) or, with ``swirl=True``, from the
angular-momentum balance a'/(1-a') = sigma_r (cl sin + cd cos) / (8 F r |sin phi| cos phi), as in
CCBlade. Reynolds number Re = rho U Omega R c / mu.

Conventions: rotorcraft C_T = T / (rho pi R^2 (Omega R)^2),
C_P = C_Q = P / (rho pi R^2 (Omega R)^3);
propeller CT = T / (rho n^2 D^4), CP = P / (rho n^3 D^5) with n in rev/s (C_T = 4 CT / pi^3,
C_P = 4 CP / pi^4); FM = C_T^1.5 / (sqrt(2) C_P).
"""

from __future__ import annotations

import enum

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from stagedrone_jax.components.atmosphere import Atmosphere
from stagedrone_jax.components.polar import AbstractPolar
from stagedrone_jax.components.rotor import Rotor
from stagedrone_jax.numerics.checks import finite_nonnegative, finite_positive, require
from stagedrone_jax.numerics.rootfind import bracketed_root

_EPS_ANGLE = 1e-6


class BemtOptions(eqx.Module):
    """Model switches and discretisation (all static)."""

    tip_loss: bool = eqx.field(static=True, default=True)
    hub_loss: bool = eqx.field(static=True, default=False)
    swirl: bool = eqx.field(static=True, default=False)
    n_iter: int = eqx.field(static=True, default=24)
    #: which inflow root where the residual has several (a station at an abrupt stall edge):
    #: ``"bracket"`` (default, today's results) the one Illinois reaches from the whole bracket;
    #: ``"outermost"`` the root farthest from phi = 0 (the attached-flow branch: largest inflow,
    #: smallest |alpha|) found by scanning ``n_scan`` points first, so the same branch is kept on
    #: both sides of the edge where the stalled pair of roots appears (docs/validation.md 6).
    root: str = eqx.field(static=True, default="bracket")  # or "outermost", "blend"
    n_scan: int = eqx.field(static=True, default=256)
    #: Prandtl-Glauert compressibility (Glauert 1928): cl / sqrt(1 - M^2) with M the element's
    #: Mach number, valid below the section's drag-rise Mach; M is capped at ``mach_drag_rise``
    #: (a user bound, default 0.7; set it from the section's data) and stations above it carry
    #: the MACH_ABOVE_DRAG_RISE notice. Drag unchanged. Off by default (today's results).
    compressibility: bool = eqx.field(static=True, default=False)
    mach_drag_rise: float = eqx.field(static=True, default=0.7)
    #: Snel rotational stall delay (Snel, Houwink, Bosschers, Piers, van Bussel & Bruining,
    #: "Sectional prediction of 3-D effects for stalled flow on rotating blades and comparison
    #: with measurements", European Community Wind Energy Conference, Luebeck 1993, 395-399):
    #: cl_3D = cl_2D + 3 (c/r)^2 (cl_lin - cl_2D), cl_lin = m (alpha - alpha_0) with m, alpha_0
    #: from a least-squares line through the table over -5..5 deg at the station's Re, and the
    #: correction tapered above ``stall_delay_alpha_max_deg`` as AirfoilPrep.py does
    #: (WISDEM/AirfoilPreppy ``correction3D``: ((90 - |alpha|) / (90 - alpha_max))^2, none
    #: beyond 90 deg; mirrored here to negative alpha). Lift only. Off by default.
    stall_delay: bool = eqx.field(static=True, default=False)
    stall_delay_alpha_max_deg: float = eqx.field(static=True, default=30.0)

    def __check_init__(self):
        if self.root not in ROOT_CHOICES:
            raise ValueError(f"BemtOptions.root = {self.root!r}: allowed {', '.join(ROOT_CHOICES)}")
        if self.n_scan < 2:
            raise ValueError(f"BemtOptions.n_scan = {self.n_scan}: allowed >= 2")
        if not 0.0 < self.mach_drag_rise < 1.0:
            raise ValueError(f"BemtOptions.mach_drag_rise = {self.mach_drag_rise}: allowed (0, 1)")
        if not 0.0 < self.stall_delay_alpha_max_deg < 90.0:
            raise ValueError(
                f"BemtOptions.stall_delay_alpha_max_deg = {self.stall_delay_alpha_max_deg}: "
                "allowed (0, 90)"
            )


ROOT_CHOICES = ("bracket", "outermost", "blend")

#: |residual| at the returned inflow root above RESIDUAL_RTOL times the size of its two terms
#: (momentum 4 F r sin^2 phi and blade element sigma_r cn / 2) sets NOT_CONVERGED. Illinois in
#: float64 ends at ~1e-16 relative where it converges; 1e-6 catches a search that stopped on a
#: kink or a step of the polar. In float32 the terms themselves carry ~1e-6 of rounding (the
#: polar lookup, the trigonometry), so there the bound is sqrt(eps) = 3.5e-4
#: (:func:`_residual_rtol`): at 1e-6 every float32 sweep of the paper case was flagged.
RESIDUAL_RTOL = 1e-6


def _residual_rtol(dtype) -> float:
    return max(RESIDUAL_RTOL, float(jnp.finfo(dtype).eps) ** 0.5)


class RotorStatus(enum.IntFlag):
    """Bit flags returned next to values (batched code never raises)."""

    OK = 0
    INFLOW_NOT_BRACKETED = 1
    NO_THRUST = 2
    RPM_NOT_BRACKETED = 4
    NOT_MONOTONE = 8  # power curve only: thrust does not rise with rpm over the sampled range
    #: the residual at a station's returned inflow root exceeds RESIDUAL_RTOL of its terms (the
    #: implicit gradient assumes a root: not trusted there). A model failure, like bits 1 and 4.
    NOT_CONVERGED = 16
    #: notices (in ``RotorPerformance.notices`` / ``PowerCurve.notices``, never in ``status``:
    #: the numbers are computed, but outside the polar table's data): a station's
    #: Reynolds number below / above the table's range (the lookup clamps it to the edge), and
    #: a station's angle of attack outside the range the polar's data cover (the table there
    #: is an extension, e.g. Viterna; ``Polar.alpha_data_lo_rad`` .. ``alpha_data_hi_rad``).
    RE_BELOW_TABLE = 32
    RE_ABOVE_TABLE = 64
    ALPHA_OUTSIDE_DATA = 128
    #: a station's Mach number above ``BemtOptions.mach_drag_rise`` (incompressible elements
    #: and subsonic polars do not hold there; with ``compressibility`` the factor is capped)
    MACH_ABOVE_DRAG_RISE = 256


#: bits that mean the rotor model failed (the design cannot be trusted at all), against the
#: notice bits (a number computed outside the data, to be shown, not an infeasibility)
FAILURE_BITS = int(
    RotorStatus.INFLOW_NOT_BRACKETED
    | RotorStatus.RPM_NOT_BRACKETED
    | RotorStatus.NOT_MONOTONE
    | RotorStatus.NOT_CONVERGED
)
NOTICE_BITS = int(
    RotorStatus.RE_BELOW_TABLE
    | RotorStatus.RE_ABOVE_TABLE
    | RotorStatus.ALPHA_OUTSIDE_DATA
    | RotorStatus.MACH_ABOVE_DRAG_RISE
)
#: what each notice bit means, for every report that names one (sweep warnings, ``rotor``)
NOTICE_TEXT = {
    RotorStatus.RE_BELOW_TABLE: "Reynolds number below the table (clamped to its lowest Re)",
    RotorStatus.RE_ABOVE_TABLE: "Reynolds number above the table (clamped to its highest Re)",
    RotorStatus.ALPHA_OUTSIDE_DATA: "angle of attack outside the polar's data (extrapolated)",
    RotorStatus.MACH_ABOVE_DRAG_RISE: "section Mach number above the drag rise",
}


class RotorPerformance(eqx.Module):
    """Hover performance of one rotor at one operating point (fields broadcast over batches)."""

    rpm: Array
    thrust_N: Array
    torque_Nm: Array
    power_W: Array
    C_T: Array
    C_P: Array
    CT_prop: Array
    CP_prop: Array
    FM: Array
    tip_mach: Array
    status: Array  # RotorStatus failure bits (0: the model solved)
    #: RotorStatus notice bits (NOTICE_BITS): a station's Re or alpha outside the polar's data
    notices: Array
    # per-station loads, shape (..., n_stations)
    r_R: Array
    phi_rad: Array
    alpha_rad: Array
    cl: Array
    cd: Array
    reynolds: Array
    inflow_ratio: Array
    dT_dr_N_per_m: Array
    dQ_dr_Nm_per_m: Array


def _safe_abs_floor(x, floor):
    ax = jnp.abs(x)
    return jnp.where(ax > floor, ax, floor)


def prandtl_factor(phi, r, n_blades, root_cutout, tip_loss: bool, hub_loss: bool):
    """Prandtl tip (and optionally hub) loss factor, F = (2/pi) arccos(exp(-f)) (paper eqs 7-8,
    with sin(phi) in place of phi as in Ning 2014). Finite with finite gradients everywhere."""
    s = _safe_abs_floor(jnp.sin(phi), 1e-9)
    F = jnp.ones_like(phi)
    one = jnp.asarray(1.0, phi.dtype)
    eps = 10 * jnp.finfo(phi.dtype).eps
    if tip_loss:
        f = 0.5 * n_blades * (1.0 - r) / (r * s)
        e = jnp.clip(jnp.exp(-f), 0.0, one - eps)
        F = F * (2.0 / jnp.pi) * jnp.arccos(e)
    if hub_loss:
        rh = jnp.maximum(root_cutout, 1e-3)
        f = 0.5 * n_blades * (r - rh) / (rh * s)
        e = jnp.clip(jnp.exp(-f), 0.0, one - eps)
        F = F * (2.0 / jnp.pi) * jnp.arccos(e)
    return jnp.maximum(F, 1e-6)


def _element(
    theta,
    r,
    chord_R,
    n_blades,
    root_cutout,
    re_scale,
    polar: AbstractPolar,
    opts: BemtOptions,
    mach_scale=None,
):
    """Solve one blade element; returns its nondimensional loads and diagnostics.

    ``mach_scale``: tip speed over speed of sound (only read with ``opts.compressibility``)."""
    sigma_r = n_blades * chord_R / jnp.pi
    if opts.stall_delay:
        slope, alpha0 = _lift_line(polar, re_scale * r, r)
        f_snel = 3.0 * (chord_R / r) ** 2
        alpha_max = jnp.deg2rad(opts.stall_delay_alpha_max_deg)

    def aero(phi):
        F = prandtl_factor(phi, r, n_blades, root_cutout, opts.tip_loss, opts.hub_loss)
        c = jnp.cos(phi)
        s = jnp.sin(phi)
        alpha = theta - phi
        # local speed; Re only needs it approximately inside the residual (a' from no-swirl)
        u_over = r / jnp.maximum(c, 1e-6)
        cl, cd = polar.at_station(alpha, re_scale * u_over, r)
        if opts.stall_delay:
            a = jnp.abs(jnp.mod(alpha + jnp.pi, 2.0 * jnp.pi) - jnp.pi)
            taper = jnp.where(
                a <= alpha_max,
                1.0,
                jnp.where(a <= jnp.pi / 2, ((jnp.pi / 2 - a) / (jnp.pi / 2 - alpha_max)) ** 2, 0.0),
            )
            cl = cl + f_snel * (slope * (alpha - alpha0) - cl) * taper
        if opts.compressibility:
            mach = jnp.minimum(mach_scale * u_over, opts.mach_drag_rise)
            cl = cl / jnp.sqrt(1.0 - mach**2)
        cn = cl * c - cd * s
        ct = cl * s + cd * c
        return F, c, s, alpha, cl, cd, cn, ct

    def residual(phi):
        F, c, s, _, _, _, cn, _ = aero(phi)
        return 4.0 * F * r * s * jnp.abs(s) - 0.5 * sigma_r * cn

    hi_ang = jnp.pi / 2 - 1e-3
    # the residual at 0+ (which side the root is on) and at both far ends, by one copy of the
    # residual in a 3-step loop instead of three copies (compile time: benchmarks/NOTES.md 8).
    # The zeros it starts from are batched like the blade angle and the speed (a where on
    # them, folded by XLA): a loop carry that starts unbatched makes vmap batch the loop's
    # body, the whole residual, twice (tests/test_bemt.py)
    ends = jnp.asarray([_EPS_ANGLE, -hi_ang, hi_ang], theta.dtype)

    def end_value(k, g):
        return g.at[k].set(residual(ends[k]))

    batched_like = (theta == theta) & (re_scale == re_scale)
    start = jnp.broadcast_to(jnp.where(batched_like, 0.0, 0.0), (3,)).astype(theta.dtype)
    g_eps, g_neg, g_pos = jax.lax.stop_gradient(jax.lax.fori_loop(0, 3, end_value, start))
    positive = g_eps < 0.0
    lo = jnp.where(positive, _EPS_ANGLE, -hi_ang)
    hi = jnp.where(positive, hi_ang, _EPS_ANGLE)
    g_lo = jnp.where(positive, g_eps, g_neg)
    g_hi = jnp.where(positive, g_pos, g_eps)
    if opts.root == "bracket":
        phi, ok = bracketed_root(residual, lo, hi, opts.n_iter, g_lo, g_hi)
        return _loads(phi, aero, r, sigma_r, re_scale, opts) | dict(ok=ok)
    cells = _scan_brackets(residual, lo, hi, g_lo, g_hi, positive, opts.n_scan)
    phi_out, ok = _root_in(residual, cells["outer"], opts.n_iter)
    out = _loads(phi_out, aero, r, sigma_r, re_scale, opts) | dict(ok=ok)
    if opts.root == "outermost":
        return out
    # "blend": inside a stall band (three roots: inner = stalled, middle, outer = attached) a
    # convex blend of the outer and inner solutions with weight w = (phi_mid - phi_in) /
    # (phi_out - phi_in) on the inner one: w = 0 where the stalled pair appears (phi_mid =
    # phi_in) and w = 1 where the attached pair vanishes (phi_mid = phi_out), so every output
    # is continuous across both folds (docs/validation.md section 6).
    phi_in, ok_in = _root_in(residual, cells["inner"], opts.n_iter)
    phi_mid, ok_mid = _root_in(residual, cells["middle"], opts.n_iter)
    inner = _loads(phi_in, aero, r, sigma_r, re_scale, opts)
    three = cells["three"] & ok_in & ok_mid
    span = jnp.where(three, phi_out - phi_in, 1.0)
    w = jnp.where(three, jnp.clip((phi_mid - phi_in) / span, 0.0, 1.0), 0.0)
    fields = ("dCT", "dCQ", "phi", "alpha", "cl", "cd", "re", "inflow", "re_lookup")
    blended = {k: (1.0 - w) * out[k] + w * inner[k] for k in fields}
    blended["converged"] = out["converged"] & jnp.where(three, inner["converged"], True)
    return blended | dict(ok=ok)


def _lift_line(polar: AbstractPolar, re, r_R):
    """(slope per rad, zero-lift angle [rad]) of a least-squares line through the table's lift
    over alpha = -5..5 deg (11 points) at Reynolds number ``re`` and station ``r_R`` (the
    station's blended section): the linear region, as AirfoilPrep.py's ``correction3D``
    (alpha_linear_min/max = -5, 5 deg). No gradient."""
    a = jnp.deg2rad(jnp.linspace(-5.0, 5.0, 11))
    cl, _ = polar.at_station(
        a, jnp.full_like(a, jax.lax.stop_gradient(re)), jax.lax.stop_gradient(r_R)
    )
    a_mean = jnp.mean(a)
    slope = jnp.sum((a - a_mean) * (cl - jnp.mean(cl))) / jnp.sum((a - a_mean) ** 2)
    slope = jnp.where(jnp.abs(slope) > 1e-6, slope, 1e-6)
    alpha0 = a_mean - jnp.mean(cl) / slope
    return jax.lax.stop_gradient(slope), jax.lax.stop_gradient(alpha0)


def _root_in(residual, cell, n_iter: int):
    """:func:`bracketed_root` of ``residual`` on ``cell`` = (a, b, g(a), g(b))."""
    a, b, g_a, g_b = cell
    return bracketed_root(residual, a, b, n_iter, g_a, g_b)


def _loads(phi, aero, r, sigma_r, re_scale, opts: BemtOptions) -> dict:
    """Loads and diagnostics of one element at inflow angle ``phi`` (a root of its residual)."""
    F, c, s, alpha, cl, cd, cn, ct = aero(phi)
    # converged: the residual where the search stopped, against the size of its two terms
    momentum = 4.0 * F * r * s * jnp.abs(s)
    blade = 0.5 * sigma_r * cn
    tol = _residual_rtol(phi.dtype) * (jnp.abs(momentum) + jnp.abs(blade))
    tol = tol + 1e3 * jnp.finfo(phi.dtype).tiny
    converged = jax.lax.stop_gradient(jnp.abs(momentum - blade) <= tol)
    if opts.swirl:
        kappa = sigma_r * ct / (8.0 * F * r * _safe_abs_floor(s, 1e-6) * jnp.maximum(c, 1e-6))
        kappa = jnp.maximum(kappa, 0.0)
        a_prime = kappa / (1.0 + kappa)
    else:
        a_prime = jnp.zeros_like(phi)
    u_t = r * (1.0 - a_prime)
    U = u_t / jnp.maximum(c, 1e-6)
    dCT = 0.5 * sigma_r * U**2 * cn
    dCQ = 0.5 * sigma_r * U**2 * ct * r
    return dict(
        dCT=dCT,
        dCQ=dCQ,
        phi=phi,
        alpha=alpha,
        cl=cl,
        cd=cd,
        re=re_scale * U,
        inflow=u_t * jnp.tan(phi),
        converged=converged,
        re_lookup=jax.lax.stop_gradient(re_scale * r / jnp.maximum(c, 1e-6)),
    )


def _scan_brackets(residual, lo, hi, g_lo, g_hi, positive, n_scan: int) -> dict:
    """Sub-brackets of [lo, hi] around the outer, inner and middle roots, from the residual at
    ``n_scan`` points spaced quadratically away from phi = 0 (ends included; 0.18 deg apart
    near phi = 6 deg with 256 points, where hovering stations stall; no derivatives flow
    through the scan).

    In both branches of :func:`_element` the residual is < 0 at ``lo`` and > 0 at ``hi``;
    walking out from phi = 0 (h = +-residual, < 0 at phi = 0) the roots alternate between
    up-crossings (h: - to +) and down-crossings. ``outer``: the last up-crossing (farthest from
    phi = 0: the attached-flow branch, smallest |alpha|); ``inner``: the first up-crossing (the
    stalled branch); ``middle``: the last down-crossing; ``three``: a down-crossing exists.
    Each bracket is (a, b, g(a), g(b)). Roots closer together than the scan spacing are not
    told apart. Without any sign change the whole bracket is returned (INFLOW_NOT_BRACKETED
    follows from the root search)."""
    near = jnp.where(positive, lo, hi)  # the end at phi = 0+ or 0-
    far = jnp.where(positive, hi, lo)
    g_near = jnp.where(positive, g_lo, g_hi)
    g_far = jnp.where(positive, g_hi, g_lo)
    t = jnp.linspace(0.0, 1.0, n_scan, dtype=lo.dtype)
    x = near + (far - near) * t**2
    g = jax.lax.stop_gradient(jax.vmap(residual)(x))
    g = g.at[0].set(g_near).at[-1].set(g_far)
    h = jnp.where(positive, g, -g)
    up = (h[:-1] < 0.0) & (h[1:] >= 0.0)
    down = (h[:-1] >= 0.0) & (h[1:] < 0.0)
    cell = jnp.arange(n_scan - 1)
    k_out = jnp.max(jnp.where(up, cell, -1))
    k_in = jnp.min(jnp.where(up, cell, n_scan))
    k_mid = jnp.max(jnp.where(down, cell, -1))
    any_up = k_out >= 0

    def bracket(k):
        k = jnp.clip(k, 0, n_scan - 2)
        return (
            jnp.where(any_up, x[k], lo),
            jnp.where(any_up, x[k + 1], hi),
            jnp.where(any_up, g[k], g_lo),
            jnp.where(any_up, g[k + 1], g_hi),
        )

    return dict(
        outer=bracket(k_out),
        inner=bracket(k_in),
        middle=bracket(jnp.where(k_mid >= 0, k_mid, k_out)),
        three=any_up & (k_mid >= 0),
    )


def table_range_status(polar: AbstractPolar, alpha_rad, re, r_R=None) -> Array:
    """RE_BELOW_TABLE / RE_ABOVE_TABLE / ALPHA_OUTSIDE_DATA bits (int32 scalar) for stations
    at ``alpha_rad``, Reynolds number ``re`` and r/R ``r_R`` (read by a sectioned polar only,
    where each station is judged by the sections it blends; default r/R = 0, the root): Re
    outside the table's range (clamped by the lookup; a single-Re table counts as
    Re-independent and sets neither), alpha outside the range its data cover
    (:attr:`Polar.alpha_data_lo_rad` .. ``alpha_data_hi_rad``; the full circle unless a reader
    extended partial data). Notices only; no gradient."""
    r_R = jnp.zeros(()) if r_R is None else r_R
    below, above, outside = polar.range_flags(alpha_rad, re, r_R)
    status = jnp.zeros((), jnp.int32)
    status = status | jnp.where(jnp.any(below), int(RotorStatus.RE_BELOW_TABLE), 0)
    status = status | jnp.where(jnp.any(above), int(RotorStatus.RE_ABOVE_TABLE), 0)
    status = status | jnp.where(jnp.any(outside), int(RotorStatus.ALPHA_OUTSIDE_DATA), 0)
    return status.astype(jnp.int32)


def checked_radius(rotor: Rotor) -> Rotor:
    """``rotor`` after checking that its radius is finite and > 0 (ValueError when known now,
    a run-time error of the compiled code when traced)."""
    radius = require(rotor.radius_m, finite_positive, "radius_m", "must be finite and > 0 m")
    if radius is rotor.radius_m:
        return rotor
    return eqx.tree_at(lambda r: r.radius_m, rotor, radius)


def hover(
    rotor: Rotor,
    polar: AbstractPolar,
    rpm,
    atmosphere: Atmosphere | None = None,
    options: BemtOptions | None = None,
    *,
    check: bool = True,
) -> RotorPerformance:
    """Hover performance of ``rotor`` at ``rpm`` (scalar; vmap for batches).

    ``check`` (default): ``rpm`` must be finite and >= 0 and the radius finite and > 0
    (ValueError for values known now, a run-time error of the compiled code for traced ones;
    :mod:`stagedrone_jax.numerics.checks`). ``check=False`` is for callers that checked at
    their own edge."""
    if check:
        rotor = checked_radius(rotor)
        rpm = require(rpm, finite_nonnegative, "rpm", "must be finite and >= 0 rev/min")
    atm = Atmosphere() if atmosphere is None else atmosphere
    opts = BemtOptions() if options is None else options
    rpm = jnp.asarray(rpm, rotor.radius_m.dtype)
    omega = rpm * (2.0 * jnp.pi / 60.0)
    R = rotor.radius_m
    rho = atm.density_kg_m3
    re_scale = rho * omega * R * (rotor.chord_R * R) / atm.viscosity_Pa_s  # (n,)

    mach_scale = omega * R / atm.speed_of_sound_m_s if opts.compressibility else None

    def one(theta, r, c, rs):
        return _element(theta, r, c, rotor.n_blades, rotor.root_cutout, rs, polar, opts, mach_scale)

    el = jax.vmap(one)(rotor.theta_rad, rotor.r_R, rotor.chord_R, re_scale)
    C_T = jnp.sum(rotor.weight_R * el["dCT"])
    C_P = jnp.sum(rotor.weight_R * el["dCQ"])
    area = jnp.pi * R**2
    v_tip = omega * R
    q = rho * area * v_tip**2
    thrust = C_T * q
    torque = C_P * q * R
    power = torque * omega
    good = (C_T > 0) & (C_P > 0)
    C_T_safe = jnp.where(good, C_T, 1.0)
    C_P_safe = jnp.where(good, C_P, 1.0)
    FM = jnp.where(good, C_T_safe**1.5 / (jnp.sqrt(2.0) * C_P_safe), 0.0)
    status = jnp.where(jnp.all(el["ok"]), 0, int(RotorStatus.INFLOW_NOT_BRACKETED))
    status = status | jnp.where(C_T > 0, 0, int(RotorStatus.NO_THRUST))
    status = status | jnp.where(jnp.all(el["converged"]), 0, int(RotorStatus.NOT_CONVERGED))
    notices = table_range_status(polar, el["alpha"], el["re_lookup"], rotor.r_R)
    # the element Mach numbers, from the local speed the loads use (U = r (1 - a') / cos phi)
    pos = re_scale > 0
    u_local = jnp.where(pos, el["re"] / jnp.where(pos, re_scale, 1.0), 0.0)  # U over Omega R
    mach_max = jnp.max(u_local) * omega * R / atm.speed_of_sound_m_s
    over = jax.lax.stop_gradient(mach_max) > opts.mach_drag_rise
    notices = notices | jnp.where(over, int(RotorStatus.MACH_ABOVE_DRAG_RISE), 0)
    return RotorPerformance(
        rpm=rpm,
        thrust_N=thrust,
        torque_Nm=torque,
        power_W=power,
        C_T=C_T,
        C_P=C_P,
        CT_prop=C_T * jnp.pi**3 / 4.0,
        CP_prop=C_P * jnp.pi**4 / 4.0,
        FM=FM,
        tip_mach=v_tip / atm.speed_of_sound_m_s,
        status=status.astype(jnp.int32),
        notices=notices,
        r_R=rotor.r_R,
        phi_rad=el["phi"],
        alpha_rad=el["alpha"],
        cl=el["cl"],
        cd=el["cd"],
        reynolds=el["re"],
        inflow_ratio=el["inflow"],
        dT_dr_N_per_m=q * el["dCT"] / R,
        dQ_dr_Nm_per_m=q * el["dCQ"],
    )


def hover_at_thrust(
    rotor: Rotor,
    polar: AbstractPolar,
    thrust_N,
    atmosphere: Atmosphere | None = None,
    options: BemtOptions | None = None,
    *,
    rpm_guess=None,
    n_iter_rpm: int = 10,
    check: bool = True,
) -> RotorPerformance:
    """Hover performance at the RPM that makes ``thrust_N`` (fixed pitch; RPM solved).

    The RPM root is bracketed in log(RPM) around the estimate from C_T at ``rpm_guess`` (default:
    a tip speed of 150 m/s); C_T varies with RPM only through Re, so a factor-2 bracket on RPM is
    ample. Differentiable by implicit differentiation. ``status`` gains NO_THRUST when the rotor
    makes no positive thrust, RPM_NOT_BRACKETED if the bracket fails. ``check`` as for
    :func:`hover` (``thrust_N`` finite and >= 0).
    """
    if check:
        rotor = checked_radius(rotor)
        thrust_N = require(thrust_N, finite_nonnegative, "thrust_N", "must be finite and >= 0 N")
    atm = Atmosphere() if atmosphere is None else atmosphere
    dtype = rotor.radius_m.dtype
    thrust_N = jnp.asarray(thrust_N, dtype)
    if rpm_guess is None:
        rpm_guess = 150.0 / rotor.radius_m * 60.0 / (2.0 * jnp.pi)
    ref = hover(rotor, polar, rpm_guess, atm, options, check=False)
    thrust_safe = jnp.maximum(thrust_N, 1e-12)
    ct_ref = jnp.where(ref.C_T > 0, ref.C_T, 1.0)
    omega_est = jnp.sqrt(thrust_safe / (atm.density_kg_m3 * jnp.pi * rotor.radius_m**4 * ct_ref))
    x_est = jnp.log(omega_est * 60.0 / (2.0 * jnp.pi))
    x_est = jax.lax.stop_gradient(x_est)

    def residual(x):
        t = hover(rotor, polar, jnp.exp(x), atm, options, check=False).thrust_N
        return t / thrust_safe - 1.0

    x, ok = bracketed_root(residual, x_est - 0.7, x_est + 0.7, n_iter_rpm)
    perf = hover(rotor, polar, jnp.exp(x), atm, options, check=False)
    status = perf.status | jnp.where(ok, 0, int(RotorStatus.RPM_NOT_BRACKETED))
    status = status | jnp.where(ref.C_T > 0, 0, int(RotorStatus.NO_THRUST))
    return eqx.tree_at(lambda p: p.status, perf, status.astype(jnp.int32))


def ideal_hover_power_W(thrust_N, radius_m, density_kg_m3=1.225):
    """Momentum-theory ideal hover power T^1.5 / sqrt(2 rho A)."""
    thrust_N = jnp.maximum(jnp.asarray(thrust_N), 0.0)
    return thrust_N**1.5 / jnp.sqrt(2.0 * density_kg_m3 * jnp.pi * radius_m**2)
