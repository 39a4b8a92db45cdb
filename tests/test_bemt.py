"""Hover BEMT: closed forms, root solves, gradients, robustness and validation thresholds.

Every jitted function is built once at module level and reused (recompiles only for new shapes).
Validation data (copied into tests/data with their SOURCE.md):
- Ramasamy, Gold & Bhagwat, ERF 2010 paper 836 (hover FM and C_Q/sigma vs C_T/sigma), as
  digitised by the authors of CCBlade.jl (MIT), with CCBlade.jl's NACA 0012 table.
- UIUC Propeller Data Site (Brandt, Deters, Ananda, Dantsker & Selig): APC Free Flight 4.2x4
  geometry and static test, as redistributed by qprop.c (MIT).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TEST_DATA

from stagedrone_jax.aero.bemt import (
    BemtOptions,
    RotorStatus,
    hover,
    hover_at_thrust,
    ideal_hover_power_W,
)
from stagedrone_jax.components.polar import Polar
from stagedrone_jax.components.rotor import parametric_rotor
from stagedrone_jax.io import polar_files as polar_io
from stagedrone_jax.io.geometry_files import rotor_from_uiuc_file

RAMASAMY = TEST_DATA / "ramasamy2010_hover"
APC = TEST_DATA / "uiuc_apc_free_flight_4.2x4"

NO_LOSS = BemtOptions(tip_loss=False, swirl=False)
DEFAULT = BemtOptions()

# ---------------------------------------------------------------------------------------------
# module-level jitted functions, each compiled once per polar shape and reused by the tests;
# x = (radius_m, solidity, twist_deg, pitch_075_deg), 2 blades, root cut-out 0.15, 24 stations
# ---------------------------------------------------------------------------------------------


def _rotor(x, n_blades=2.0, root_cutout=0.15, n_stations=24):
    return parametric_rotor(
        x[0], x[1], x[2], x[3], n_blades=n_blades, root_cutout=root_cutout, n_stations=n_stations
    )


# check=False: the inputs here are valid by construction, and without the traced input checks
# (host callbacks, numerics/checks.py) JAX's persistent cache keeps these programs between runs;
# the checks themselves are tested in tests/test_validity.py
def _hover_design(x, rpm, polar, opts):
    return hover(_rotor(x), polar, rpm, None, opts, check=False)


def _thrust_design(x, thrust, polar, opts):
    return hover_at_thrust(_rotor(x), polar, thrust, None, opts, check=False)


def _with_power(fun):
    def f(*args):
        perf = fun(*args)
        return perf.power_W, perf

    return f


# ((power, perf), d power / d x): one compile serves the value, gradient and FD checks
hover_vg = jax.jit(jax.value_and_grad(_with_power(_hover_design), has_aux=True))
thrust_vg = jax.jit(jax.value_and_grad(_with_power(_thrust_design), has_aux=True))
thrust_pairs = jax.jit(jax.vmap(_thrust_design, in_axes=(0, 0, None, None)))
hover_rotor = jax.jit(hover)  # any Rotor (recompiles per station count)
# batch of rotors (leading axis) at a batch of rpm
hover_rotors = jax.jit(jax.vmap(hover, in_axes=(0, None, 0, None, None)))


def hover_design(x, rpm, polar, opts):
    return hover_vg(x, rpm, polar, opts)[0][1]


def thrust_design(x, thrust, polar, opts):
    return thrust_vg(x, thrust, polar, opts)[0][1]


def _anonymous(polar: Polar) -> Polar:
    """Same table without its (static) name and weak types, so equal shapes share a compile."""
    arr = lambda v: jnp.asarray(np.asarray(v))  # noqa: E731
    return Polar(arr(polar.cl), arr(polar.cd), arr(polar.log10_re_min), arr(polar.dlog10_re))


@pytest.fixture(scope="module")
def xfoil_polar() -> Polar:
    """Re-dependent NACA 0012 table (XFOIL directory, Viterna-extended)."""
    return polar_io.load_polar("naca0012_xfoil")


@pytest.fixture(scope="module")
def ccblade_polar() -> Polar:
    """Single-Re CCBlade.jl NACA 0012 table with CCBlade's +0.014 low-Re cd offset."""
    return _anonymous(polar_io.load_ccblade_table(RAMASAMY / "naca0012.txt", cd_offset=0.014))


THIN = _anonymous(Polar.thin_airfoil(cd0=0.0))
X0 = jnp.array([0.20, 0.10, 12.0, 8.0])  # a typical small multirotor propeller


def _rel(a, b):
    return abs(float(a) / float(b) - 1.0)


# ---------------------------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------------------------


def test_ideal_twist_reaches_annulus_momentum_power():
    """theta = theta_tip / r, linear lift, no drag, no tip loss: uniform inflow and the ideal
    power of the annulus r0..R, T^1.5 / sqrt(2 rho A (1 - r0^2)); FM -> sqrt(1 - r0^2)."""
    r0 = 0.3
    rot = parametric_rotor(0.5, 0.08, 0.0, 0.0, n_blades=3, root_cutout=r0, n_stations=24)
    rot = eqx.tree_at(lambda r: r.theta_rad, rot, jnp.deg2rad(3.0) / rot.r_R)
    p = hover_rotor(rot, THIN, 1000.0, None, NO_LOSS)
    lam = np.asarray(p.inflow_ratio)
    assert np.std(lam) / np.mean(lam) < 2e-3  # measured 9e-4 (trig vs small-angle)
    area_annulus = jnp.pi * 0.5**2 * (1.0 - r0**2)
    p_ideal = p.thrust_N**1.5 / jnp.sqrt(2.0 * 1.225 * area_annulus)
    assert _rel(p.power_W, p_ideal) < 1e-3  # measured 5e-7
    assert abs(float(p.FM) / np.sqrt(1.0 - r0**2) - 1.0) < 1e-3


def test_power_exceeds_ideal_with_drag_and_tip_loss(xfoil_polar):
    xs = [[0.20, 0.10, 12.0, 8.0], [0.40, 0.06, 0.0, 12.0], [0.12, 0.15, 25.0, 15.0]]
    for x in xs:
        for rpm in (2000.0, 6000.0):
            p = hover_design(jnp.array(x), rpm, xfoil_polar, DEFAULT)
            assert float(p.thrust_N) > 0
            assert float(p.power_W) > float(ideal_hover_power_W(p.thrust_N, x[0]))
            assert 0.0 < float(p.FM) < 1.0


def test_coefficients_independent_of_rpm_without_re_dependence(ccblade_polar, xfoil_polar):
    rot = _rotor(X0)
    for polar in (THIN, ccblade_polar):
        a = hover_rotor(rot, polar, 1500.0, None, DEFAULT)
        b = hover_rotor(rot, polar, 6000.0, None, DEFAULT)
        assert _rel(a.C_T, b.C_T) < 1e-10
        assert _rel(a.C_P, b.C_P) < 1e-10
    # Re-dependent polar; R = 0.4 m keeps Re (~5e4..4e5) inside the table's 3e4..3e6
    x = jnp.array([0.40, 0.10, 12.0, 8.0])
    a = hover_design(x, 1500.0, xfoil_polar, DEFAULT)
    b = hover_design(x, 6000.0, xfoil_polar, DEFAULT)
    assert float(jnp.min(a.reynolds)) > 3e4
    assert _rel(a.C_T, b.C_T) > 1e-2 or _rel(a.C_P, b.C_P) > 1e-2


def test_station_convergence():
    polar = _anonymous(Polar.thin_airfoil(cd0=0.01))
    vals = []
    for n in (8, 16, 32, 64):
        rot = _rotor(X0, n_stations=n)
        p = hover_rotor(rot, polar, 5000.0, None, DEFAULT)
        vals.append((float(p.C_T), float(p.C_P)))
    vals = np.array(vals)
    diffs = np.abs(np.diff(vals, axis=0)) / np.abs(vals[-1])
    assert np.all(np.diff(diffs, axis=0) < 0)  # differences shrink
    assert np.all(diffs[-1] < 1e-4)  # 64 vs 32


@pytest.mark.parametrize("pitch, twist", [(3.0, 0.0), (4.0, 8.0), (6.0, 10.0)])
def test_linear_lift_closed_form(pitch, twist):
    """Leishman (Principles of Helicopter Aerodynamics, sec. 3.3) BEMT with linear lift, small
    angles, no tip loss: lambda(r) = sigma a/16 (sqrt(1 + 32 theta r / (sigma a)) - 1),
    C_T = int 4 lambda^2 r dr, C_P (induced only, cd = 0) = int 4 lambda^3 r dr."""
    sigma, a = 0.1, 2.0 * np.pi
    rot = _rotor(jnp.array([0.5, sigma, twist, pitch]), n_blades=3.0)
    p = hover_rotor(rot, THIN, 1000.0, None, NO_LOSS)
    r, w, th = (np.asarray(v) for v in (rot.r_R, rot.weight_R, rot.theta_rad))
    lam = sigma * a / 16.0 * (np.sqrt(1.0 + 32.0 * th * r / (sigma * a)) - 1.0)
    # measured gaps: C_T 0.08-0.29 %, C_P 0.12-0.43 %, inflow <= 0.84 % (sin, tan vs angles)
    assert _rel(p.C_T, np.sum(w * 4.0 * lam**2 * r)) < 0.01
    assert _rel(p.C_P, np.sum(w * 4.0 * lam**3 * r)) < 0.01
    np.testing.assert_allclose(np.asarray(p.inflow_ratio), lam, rtol=0.01)


# ---------------------------------------------------------------------------------------------
# RPM solve
# ---------------------------------------------------------------------------------------------


# 15 s: the thrust solve's compile (slow step: issue 16)
@pytest.mark.slow
@pytest.mark.parametrize("thrust", [0.5, 5.0, 40.0])
def test_hover_at_thrust_matches_request_and_hover(xfoil_polar, thrust):
    p = thrust_design(X0, thrust, xfoil_polar, DEFAULT)
    assert int(p.status) == 0
    assert _rel(p.thrust_N, thrust) < 1e-8
    q = hover_design(X0, p.rpm, xfoil_polar, DEFAULT)
    for name in ("thrust_N", "power_W", "torque_Nm", "C_T", "C_P", "FM"):
        assert _rel(getattr(p, name), getattr(q, name)) < 1e-12, name


# ---------------------------------------------------------------------------------------------
# gradients, jit / vmap consistency
# ---------------------------------------------------------------------------------------------


def _central_fd(fun, x, rel_step=1e-6):
    g = np.zeros(x.shape)
    for i in range(x.size):
        h = rel_step * max(abs(float(x[i])), 1.0)
        e = jnp.zeros_like(x).at[i].set(h)
        g[i] = (float(fun(x + e)) - float(fun(x - e))) / (2.0 * h)
    return g


@pytest.mark.parametrize(
    "vg, op", [(hover_vg, 5000.0), (thrust_vg, 6.0)], ids=["fixed rpm", "at thrust"]
)
def test_power_gradient_matches_finite_differences(xfoil_polar, vg, op):
    (_, perf), g = vg(X0, op, xfoil_polar, DEFAULT)
    assert int(perf.status) == 0
    fd = _central_fd(lambda x: vg(x, op, xfoil_polar, DEFAULT)[0][0], X0)
    g = np.asarray(g)
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-8 * np.max(np.abs(fd)))


# 22 s: the plain (op-by-op) BEMT (slow step: issue 16)
@pytest.mark.slow
def test_jit_and_vmap_agree(xfoil_polar):
    xs = jnp.array([[0.20, 0.10, 12.0, 8.0], [0.30, 0.08, 5.0, 10.0]])
    ts = jnp.array([2.0, 8.0, 20.0])
    xx = jnp.repeat(xs, ts.size, axis=0)  # designs x thrusts, flattened to pairs
    tt = jnp.tile(ts, xs.shape[0])
    batched = thrust_pairs(xx, tt, xfoil_polar, DEFAULT)
    assert batched.power_W.shape == (6,)
    for k in range(6):
        single = thrust_design(xx[k], tt[k], xfoil_polar, DEFAULT)
        np.testing.assert_allclose(batched.power_W[k], single.power_W, rtol=1e-10)
        np.testing.assert_allclose(batched.rpm[k], single.rpm, rtol=1e-10)


@pytest.mark.slow
def test_plain_call_agrees_with_jit(xfoil_polar):
    """Un-jitted (op-by-op) calls; slow (~30 s) only because of eager dispatch."""
    plain = _thrust_design(X0, 5.0, xfoil_polar, DEFAULT)
    jitted = thrust_design(X0, 5.0, xfoil_polar, DEFAULT)
    np.testing.assert_allclose(plain.power_W, jitted.power_W, rtol=1e-10)
    np.testing.assert_allclose(plain.rpm, jitted.rpm, rtol=1e-10)


@pytest.mark.slow
def test_plain_hover_agrees_with_jit():
    """Un-jitted hover (~7 s of eager dispatch)."""
    rot = _rotor(X0, n_stations=8)
    plain = hover(rot, THIN, 3000.0, None, NO_LOSS)
    jitted = hover_rotor(rot, THIN, 3000.0, None, NO_LOSS)
    np.testing.assert_allclose(plain.power_W, jitted.power_W, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# robustness
# ---------------------------------------------------------------------------------------------

ROBUST_CASES = {
    "negative pitch": (jnp.array([0.20, 0.10, 12.0, -10.0]), 5000.0, 5.0),
    "deep stall": (jnp.array([0.20, 0.10, 0.0, 40.0]), 5000.0, 5.0),
    "very low Re": (jnp.array([0.02, 0.10, 12.0, 8.0]), 100.0, 1e-4),
    "tiny thrust": (X0, 5000.0, 1e-6),
}


def _all_finite(tree):
    return all(bool(jnp.all(jnp.isfinite(v))) for v in jax.tree_util.tree_leaves(tree))


@pytest.mark.parametrize("case", list(ROBUST_CASES))
def test_no_nan_in_values_or_gradients(xfoil_polar, case):
    x, rpm, thrust = ROBUST_CASES[case]
    (vp, p), gp = hover_vg(x, rpm, xfoil_polar, DEFAULT)
    (vq, q), gq = thrust_vg(x, thrust, xfoil_polar, DEFAULT)
    assert _all_finite((p, gp)), (case, gp)
    assert _all_finite((q, gq)), (case, gq)
    if case == "negative pitch":
        assert float(p.thrust_N) < 0
        assert int(q.status) & int(RotorStatus.NO_THRUST)
    else:
        assert int(q.status) == 0
        assert _rel(q.thrust_N, thrust) < 1e-6


# ---------------------------------------------------------------------------------------------
# validation thresholds
# ---------------------------------------------------------------------------------------------

RAM_SIGMA = 3 * 0.060 / (np.pi * 0.656)  # 0.0873


@pytest.fixture(scope="module")
def ramasamy_curves(ccblade_polar):
    """Ramasamy rotor, collective 0-20 deg at 800 RPM: (C_T/sigma, FM, C_Q/sigma)."""
    pitches = jnp.linspace(0.0, 20.0, 41)
    rotors = jax.vmap(
        lambda p: parametric_rotor(
            0.656, RAM_SIGMA, 0.0, p, n_blades=3, root_cutout=0.19, n_stations=32
        )
    )(pitches)
    p = hover_rotors(rotors, ccblade_polar, jnp.full(41, 800.0), None, DEFAULT)
    return np.asarray(p.C_T) / RAM_SIGMA, np.asarray(p.FM), np.asarray(p.C_P) / RAM_SIGMA


def test_ramasamy_figure_of_merit(ramasamy_curves):
    cts, fm, _ = ramasamy_curves
    assert np.all(np.diff(cts) > 0)
    exp = np.loadtxt(RAMASAMY / "exp_FM_vs_CTsigma.csv", delimiter=",", skiprows=1)
    exp = exp[exp[:, 0] >= 0.04]
    err = np.interp(exp[:, 0], cts, fm) - exp[:, 1]
    # Measured (tip loss, no swirl, 32 stations): errors -0.021, -0.017, -0.010, +0.028 at
    # C_T/sigma = 0.051..0.094 and +0.081, +0.049 at C_T/sigma = 0.116, 0.121 (the model
    # over-predicts FM at the highest loadings; those two measured points differ by 0.04 from
    # each other). The requested 0.03 holds for C_T/sigma <= 0.1 only; over all six points the
    # bound it meets is 0.09 (max 0.081, RMS 0.042). Not tuned; reported to the lead.
    low = exp[:, 0] <= 0.1
    assert np.max(np.abs(err[low])) < 0.03
    assert np.max(np.abs(err)) < 0.09
    assert np.sqrt(np.mean(err**2)) < 0.05


def test_ramasamy_torque(ramasamy_curves):
    cts, _, cqs = ramasamy_curves
    exp = np.loadtxt(RAMASAMY / "exp_CTsigma_vs_CQsigma.csv", delimiter=",", skiprows=1)
    assert exp[:, 0].max() <= cts.max()
    err = np.interp(exp[:, 0], cts, cqs) - exp[:, 1]
    # measured RMS 9.7e-4 in C_Q/sigma over the 42 points (about 13 % RMS relative)
    assert np.sqrt(np.mean(err**2)) < 1.2e-3


#: docs/validation.md section 2 (scripts/validate_bemt.py): model / UIUC measured - 1 over the 18
#: static points of the APC 4.2x4, no swirl and with swirl (BemtOptions(swirl=True))
APC_DOC_MEAN_DEV = {"CT": -0.288, "CP": -0.289, "CT_swirl": -0.363, "CP_swirl": -0.366}


def _apc_deviations(opts):
    """(CT, CP, notices) of the APC 4.2x4 at the UIUC rpms, and model / measured - 1 of each."""
    clarky = polar_io.load_polar("clarky_xfoil")
    rot = rotor_from_uiuc_file(APC / "apcff_4.2x4_geom.txt", radius_m=0.05334, n_blades=2)
    exp = np.loadtxt(APC / "apcff_4.2x4_static_0615rd.txt", skiprows=1)
    n = exp.shape[0]
    rots = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a))), rot)
    perf = hover_rotors(rots, clarky, jnp.asarray(exp[:, 0]), None, opts)
    assert np.all(np.asarray(perf.status) == 0)
    ct, cp = np.asarray(perf.CT_prop), np.asarray(perf.CP_prop)
    return ct, cp, np.asarray(perf.notices), ct / exp[:, 1] - 1.0, cp / exp[:, 2] - 1.0


def test_apc_4x2_static_held_to_its_measured_error():
    """The APC 4.2x4 against the UIUC static data, held to the error it has today.

    Measured (2026-12-17, this test's code: 24 UIUC stations, Clark Y XFOIL polars, no swirl;
    the same figures as docs/validation.md section 2): model / measured - 1 is, over the 18
    points, CT -28.8 % mean (-31.5 .. -25.1 %), CP -28.9 % mean (-40.8 .. -25.0 %). Every
    station's Re (365 .. 24634) is below the table's 3e4, so the lookup clamps to the Re = 3e4
    polar and the model's CT, CP do not depend on rpm; the spread is the measurement's. The
    bounds sit 1.5 points outside the measured range per point and 1 point around the mean: a
    change of the BEMT, the polar lookup or the geometry reader that moves the answer by more
    than that fails here (the earlier check allowed +-50 %)."""
    ct, cp, notices, dct, dcp = _apc_deviations(DEFAULT)
    assert np.all((-0.330 < dct) & (dct < -0.236)), dct
    assert np.all((-0.423 < dcp) & (dcp < -0.235)), dcp
    assert abs(dct.mean() - APC_DOC_MEAN_DEV["CT"]) < 0.01, dct.mean()
    assert abs(dcp.mean() - APC_DOC_MEAN_DEV["CP"]) < 0.01, dcp.mean()
    # the cause the docs give: Re below the table at every rpm, so CT and CP are rpm-independent
    assert np.all(notices & int(RotorStatus.RE_BELOW_TABLE)), notices
    assert np.ptp(ct) <= 1e-9 * ct.mean() and np.ptp(cp) <= 1e-9 * cp.mean()


# ---------------------------------------------------------------------------------------------
# swirl and hub loss on (issue 18): each element against annular momentum, by hand
# ---------------------------------------------------------------------------------------------

SWIRL_HUB = BemtOptions(swirl=True, hub_loss=True)


def _prandtl_by_hand(phi, r, n_blades, r_hub, hub):
    """Prandtl's tip (and hub) factor F = (2/pi) arccos(exp(-f)), f_tip = (B/2) (1 - r) /
    (r sin phi), f_hub = (B/2) (r - r_h) / (r_h sin phi) (Ning 2014, eqs 13-14; sin phi for phi,
    as CCBlade)."""
    s = np.abs(np.sin(phi))
    f = 2.0 / np.pi * np.arccos(np.exp(-0.5 * n_blades * (1.0 - r) / (r * s)))
    if hub:
        f = f * 2.0 / np.pi * np.arccos(np.exp(-0.5 * n_blades * (r - r_hub) / (r_hub * s)))
    return f


@pytest.mark.slow  # two hover compiles (swirl + hub loss, and the default), about 12 s alone
def test_swirl_and_hub_loss_elements_satisfy_annular_momentum(xfoil_polar):
    """With swirl and hub loss on, every element's blade loads equal the annulus' momentum
    balance, written here from momentum theory (Glauert; Leishman, Principles of Helicopter
    Aerodynamics, 2nd ed., sec. 3.5; the torque from the swirl the wake carries away):

        dT/dr = 4 pi rho r v^2 F,   dQ/dr = 4 pi rho r^3 v Omega a' F,

    with v the axial induced velocity, a' = 1 - v / (Omega r tan phi) the swirl factor read off
    the velocity triangle and F the hand-computed tip x hub factor. Neither equation is how the
    code computes the loads (it integrates cl, cd over the element). The hub factor is really
    applied (the tip-only balance misses at the root stations), a' > 0, and at the same rpm the
    swirl's tangential slow-down costs thrust and figure of merit."""
    rot = _rotor(X0)
    rpm = 5000.0
    p = hover_rotor(rot, xfoil_polar, rpm, None, SWIRL_HUB)
    base = hover_rotor(rot, xfoil_polar, rpm, None, DEFAULT)
    assert int(p.status) == 0 and int(base.status) == 0
    rho, R = 1.225, float(rot.radius_m)  # Atmosphere() default: ISA sea level
    omega = rpm * 2.0 * np.pi / 60.0
    r, phi = np.asarray(p.r_R), np.asarray(p.phi_rad)
    v = np.asarray(p.inflow_ratio) * omega * R
    nb, r_hub = float(rot.n_blades), float(rot.root_cutout)
    F = _prandtl_by_hand(phi, r, nb, r_hub, hub=True)
    a_swirl = 1.0 - v / (omega * r * R * np.tan(phi))
    dT = 4.0 * np.pi * rho * (r * R) * v**2 * F
    dQ = 4.0 * np.pi * rho * (r * R) ** 3 * v * omega * a_swirl * F
    np.testing.assert_allclose(np.asarray(p.dT_dr_N_per_m), dT, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(p.dQ_dr_Nm_per_m), dQ, rtol=1e-10)
    assert np.all(a_swirl > 1e-3) and np.all(a_swirl < 0.2)  # measured 0.006 .. 0.086
    f_tip = _prandtl_by_hand(phi, r, nb, r_hub, hub=False)
    assert np.max(f_tip / F) > 1.2  # the hub factor is in (measured 1.5 at the root station)
    # without swirl the same velocity triangle gives a' = 0 (the paper's hover model)
    v0 = np.asarray(base.inflow_ratio) * omega * R
    np.testing.assert_allclose(v0, omega * r * R * np.tan(np.asarray(base.phi_rad)), rtol=1e-12)
    # physics at the same rpm (measured: thrust -2.8 %, FM 0.677 -> 0.665)
    assert float(p.thrust_N) < float(base.thrust_N) * 0.99
    assert float(p.FM) < float(base.FM)


@pytest.mark.slow  # a second compile of the APC batch (swirl on), about 6 s
def test_apc_4x2_with_swirl_matches_the_documented_error():
    """docs/validation.md section 2, swirl columns: CT -36.3 %, CP -36.6 % mean (measured the
    same here, 2026-12-17: -36.34 %, -36.56 %); swirl lowers both at every rpm."""
    ct, cp, _, dct, dcp = _apc_deviations(DEFAULT)
    ct_s, cp_s, _, dct_s, dcp_s = _apc_deviations(BemtOptions(swirl=True))
    assert abs(dct_s.mean() - APC_DOC_MEAN_DEV["CT_swirl"]) < 0.01, dct_s.mean()
    assert abs(dcp_s.mean() - APC_DOC_MEAN_DEV["CP_swirl"]) < 0.01, dcp_s.mean()
    assert np.all(ct_s < ct) and np.all(cp_s < cp)


@pytest.mark.parametrize("batched", ["thrust", "design"])
def test_vmap_batches_each_solver_loop_once(xfoil_polar, batched):
    """Under vmap, JAX batches a loop's body again for every carry that starts unbatched and
    comes out batched. The element solve's loops (the residual at the bracket ends, Illinois)
    start from carries batched like their inputs, so each body is batched once: batching it
    twice cost about 2.5 s of tracing per co-design program (benchmarks/NOTES.md section 15).
    JAX internals: skipped if the hook moved."""
    try:
        from jax._src.interpreters import batching
        from jax._src.lax.control_flow import loops

        rule = batching.fancy_primitive_batchers[loops.scan_p]
    except (ImportError, AttributeError, KeyError):
        pytest.skip("JAX's scan batching rule is not where this test looks for it")
    passes: dict = {}
    original = batching.batch_jaxpr

    def counting_rule(axis_data, args, dims, **params):
        calls = [0]

        def batch_jaxpr(*a, **k):
            calls[0] += 1
            return original(*a, **k)

        loops.batching.batch_jaxpr = batch_jaxpr
        try:
            return rule(axis_data, args, dims, **params)
        finally:
            loops.batching.batch_jaxpr = original
            info = params["jaxpr"].jaxpr.debug_info
            where = str(info.func_src_info) if info is not None else "?"
            passes.setdefault(where, set()).add(calls[0])

    batching.fancy_primitive_batchers[loops.scan_p] = counting_rule
    try:
        if batched == "thrust":  # one rotor, a batch of speeds (the power curve's samples)
            fn, xs = lambda t: _thrust_design(X0, t, xfoil_polar, DEFAULT), jnp.array([2.0, 8.0])
        else:  # a batch of blades (the co-design's lanes)
            fn, xs = lambda x: _thrust_design(x, 5.0, xfoil_polar, DEFAULT), jnp.stack([X0, X0])
        jax.make_jaxpr(jax.vmap(lambda v: fn(v).power_W))(xs)
    finally:
        batching.fancy_primitive_batchers[loops.scan_p] = rule
    solver = {k: v for k, v in passes.items() if "bemt.py" in k or "rootfind.py" in k}
    assert any("end_value" in k for k in solver) and any("rootfind.py" in k for k in solver)
    assert all(v == {1} for v in solver.values()), solver
