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
local pitch and deep stall still give one well-defined root.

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
from stagedrone_jax.components.polar import Polar, lookup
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


class RotorStatus(enum.IntFlag):
    """Bit flags returned next to values (batched code never raises)."""

    OK = 0
    INFLOW_NOT_BRACKETED = 1
    NO_THRUST = 2
    RPM_NOT_BRACKETED = 4
    NOT_MONOTONE = 8  # power curve only: thrust does not rise with rpm over the sampled range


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
    status: Array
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


def _element(theta, r, chord_R, n_blades, root_cutout, re_scale, polar: Polar, opts: BemtOptions):
    """Solve one blade element; returns its nondimensional loads and diagnostics."""
    sigma_r = n_blades * chord_R / jnp.pi

    def aero(phi):
        F = prandtl_factor(phi, r, n_blades, root_cutout, opts.tip_loss, opts.hub_loss)
        c = jnp.cos(phi)
        s = jnp.sin(phi)
        alpha = theta - phi
        # local speed; Re only needs it approximately inside the residual (a' from no-swirl)
        u_over = r / jnp.maximum(c, 1e-6)
        cl, cd = lookup(polar, alpha, re_scale * u_over)
        cn = cl * c - cd * s
        ct = cl * s + cd * c
        return F, c, s, alpha, cl, cd, cn, ct

    def residual(phi):
        F, c, s, _, _, _, cn, _ = aero(phi)
        return 4.0 * F * r * s * jnp.abs(s) - 0.5 * sigma_r * cn

    hi_ang = jnp.pi / 2 - 1e-3
    # the residual at 0+ (which side the root is on) and at both far ends, by one copy of the
    # residual in a 3-step loop instead of three copies (compile time: benchmarks/NOTES.md 8)
    ends = jnp.asarray([_EPS_ANGLE, -hi_ang, hi_ang], theta.dtype)

    def end_value(k, g):
        return g.at[k].set(residual(ends[k]))

    g_eps, g_neg, g_pos = jax.lax.stop_gradient(
        jax.lax.fori_loop(0, 3, end_value, jnp.zeros(3, theta.dtype))
    )
    positive = g_eps < 0.0
    lo = jnp.where(positive, _EPS_ANGLE, -hi_ang)
    hi = jnp.where(positive, hi_ang, _EPS_ANGLE)
    g_lo = jnp.where(positive, g_eps, g_neg)
    g_hi = jnp.where(positive, g_pos, g_eps)
    phi, ok = bracketed_root(residual, lo, hi, opts.n_iter, g_lo, g_hi)
    F, c, s, alpha, cl, cd, cn, ct = aero(phi)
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
        ok=ok,
    )


def checked_radius(rotor: Rotor) -> Rotor:
    """``rotor`` after checking that its radius is finite and > 0 (ValueError when known now,
    a run-time error of the compiled code when traced)."""
    radius = require(rotor.radius_m, finite_positive, "radius_m", "must be finite and > 0 m")
    if radius is rotor.radius_m:
        return rotor
    return eqx.tree_at(lambda r: r.radius_m, rotor, radius)


def hover(
    rotor: Rotor,
    polar: Polar,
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

    def one(theta, r, c, rs):
        return _element(theta, r, c, rotor.n_blades, rotor.root_cutout, rs, polar, opts)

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
    polar: Polar,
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
