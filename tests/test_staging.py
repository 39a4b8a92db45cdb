"""Staged-battery sizing recursion (stagedrone_jax.system.staging) and its power curve.

One small case, close to the paper's 7 kg quad (Kim & Son 2025; R 0.30 m, solidity 0.07, twist
25 deg, 75 % battery share): pitch at 0.75 R of 12 deg, 12 blade stations, the single-Re CCBlade
NACA 0012 table, a constant 80 % motor efficiency and the paper's 6S pack model. Every function
is jitted once at module level and reused (compile time dominates this file).
"""

import types

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.aero.bemt import hover_at_thrust
from stagedrone_jax.aero.powercurve import power_curve
from stagedrone_jax.components.motor import EfficiencyTable
from stagedrone_jax.components.pack import paper_pack_model
from stagedrone_jax.components.polar import Polar
from stagedrone_jax.components.rotor import parametric_rotor
from stagedrone_jax.io.polar_files import load_polar
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.staging import (
    REASONS,
    StageStatus,
    SweepResult,
    best_index,
    max_endurance_mode,
    reason_text,
    run_stages,
    single_battery_endurance_h,
    sweep_max_endurance,
    sweep_target,
    target_mode,
    uniform_durations,
)
from stagedrone_jax.system.vehicle import Propulsion, Vehicle

N_STAGES = 12  # stage vector length used throughout (small: fast to compile and run)
PAD_STAGES = 40  # a longer vector for the padding check
MASS, BUDGET, N_ROT = 7.0, 5.25, 4.0
RADIUS, SOLIDITY, TWIST, PITCH = 0.30, 0.07, 25.0, 12.0
N_ST = 12
ETA = 0.8
# thrust range of every power curve here: half the dry weight to 105 % of a 7.5 kg take-off
T_LO = 0.5 * (MASS - BUDGET) * G0 / N_ROT
T_HI = 1.05 * 7.5 * G0 / N_ROT
# paper W6 = 7e-10 x^2 + 1.4e-4 x + 0.033 (x in mAh), V = 6 * 3.7 V
W6 = (7e-10, 1.4e-4, 0.033)
V6 = 6 * 3.7


def _f64(x):
    return jnp.asarray(x, jnp.float64)


def _vehicle(mass=MASS, budget=BUDGET):
    return Vehicle(_f64(mass), _f64(budget), _f64(N_ROT))


def _rotor(radius=RADIUS, pitch=PITCH):
    return parametric_rotor(radius, SOLIDITY, TWIST, pitch, n_stations=N_ST)


# ---- jitted once, reused ------------------------------------------------------------------------

_curve = jax.jit(lambda rotor, polar: power_curve(rotor, polar, T_LO, T_HI))
_direct = jax.jit(hover_at_thrust)  # one thrust per call (vmapped compiles ~1.5x slower)
_run = jax.jit(run_stages)
_target = jax.jit(target_mode, static_argnums=4)
_target_vmap = jax.jit(jax.vmap(target_mode, in_axes=(0, 0, None, None, None)), static_argnums=4)
_single = jax.jit(single_battery_endurance_h)
_maxe = jax.jit(max_endurance_mode, static_argnums=3)
_sweep_t = jax.jit(sweep_target, static_argnums=3)
_sweep_e = jax.jit(sweep_max_endurance, static_argnums=2)
_best_target = jax.jit(lambda r: best_index(r, "target"))


def _design_total(radius, pitch, endurance, polar, vehicle, motor, pack):
    """Total pack mass at 5 stages for a rotor built (and its curve fitted) inside."""
    curve = power_curve(_rotor(radius, pitch), polar, T_LO, T_HI)
    total, _ = target_mode(endurance, 5, vehicle, Propulsion(curve, motor, pack), N_STAGES)
    return total


def _design_emax(radius, budget, polar, motor, pack):
    """Max endurance at 3 stages for a rotor built inside, as a function of the budget too."""
    curve = power_curve(_rotor(radius), polar, T_LO, T_HI)
    e_h, _ = max_endurance_mode(3, _vehicle(budget=budget), Propulsion(curve, motor, pack), 12)
    return e_h


# value and gradient in one compile (finite differences use the value)
_design_total_vg = jax.jit(jax.value_and_grad(_design_total, argnums=(0, 1, 2)))
_design_emax_vg = jax.jit(jax.value_and_grad(_design_emax, argnums=(0, 1)))


def _design_total_j(*args):
    return _design_total_vg(*args)[0]


def _design_emax_j(*args):
    return _design_emax_vg(*args)[0]


_dtotal_dE = jax.grad(lambda e, n, veh, prop: target_mode(e, n, veh, prop, N_STAGES)[0])
_dtotal_dE_j = jax.jit(_dtotal_dE)
_dtotal_dE_vmap = jax.jit(jax.vmap(_dtotal_dE, in_axes=(0, None, None, None)))


@pytest.fixture(scope="module")
def case():
    polar = load_polar("naca0012_ccblade")
    rotor = _rotor()
    curve = _curve(rotor, polar)
    motor = EfficiencyTable.constant(ETA)
    pack = paper_pack_model(6)
    prop = Propulsion(curve=curve, motor=motor, pack=pack)
    assert int(curve.status) == 0
    return types.SimpleNamespace(
        polar=polar, rotor=rotor, curve=curve, motor=motor, pack=pack, prop=prop, veh=_vehicle()
    )


@pytest.fixture(scope="module")
def emax(case):
    """Max-endurance sweep of the base case, I = 1..N_STAGES."""
    res = _sweep_e(case.veh, case.prop, N_STAGES)
    assert np.all(np.asarray(res.status) == 0)
    return res


def _rel(a, b):
    return abs(float(a) - float(b)) / abs(float(b))


def _cfd(f, x, h):
    return (float(f(x + h)) - float(f(x - h))) / (2.0 * h)


# ---- bookkeeping --------------------------------------------------------------------------------


def test_energy_bookkeeping(case):
    """Per-stage detail of an uneven allocation, recomputed by hand (eqs 1-4)."""
    dur = np.zeros(N_STAGES)
    dur[:5] = [0.6, 0.4, 0.5, 0.3, 0.2]
    active = jnp.asarray(np.arange(N_STAGES) < 5)
    d, total, status = _run(_f64(dur), active, case.veh, case.prop)
    assert int(status) == 0
    w, t, ps, pe = (
        np.asarray(x) for x in (d.weight_kg, d.thrust_N, d.shaft_power_W, d.electrical_power_W)
    )
    cap, pack, du = np.asarray(d.capacity_mAh), np.asarray(d.pack_mass_kg), np.asarray(d.duration_h)
    np.testing.assert_allclose(du.sum(), 2.0, rtol=1e-14)
    np.testing.assert_array_equal(du[5:], 0.0)
    np.testing.assert_array_equal(pack[5:], 0.0)
    np.testing.assert_allclose(w[0], MASS, rtol=1e-15)
    np.testing.assert_allclose(w[1:], w[:-1] - pack[:-1], rtol=1e-13)
    np.testing.assert_allclose(w[-1] - pack[-1], MASS - pack.sum(), rtol=1e-13)
    np.testing.assert_allclose(float(total), pack.sum(), rtol=1e-13)
    np.testing.assert_allclose(t, w * G0 / N_ROT, rtol=1e-13)
    np.testing.assert_allclose(pe, ps * N_ROT / ETA, rtol=1e-12)
    np.testing.assert_allclose(cap, 1000.0 * pe * du / V6, rtol=1e-12)
    a, b, c = W6
    np.testing.assert_allclose(pack[:5], a * cap[:5] ** 2 + b * cap[:5] + c, rtol=1e-12)
    # the shaft power per rotor is the power curve's at that thrust
    np.testing.assert_allclose(ps, np.asarray(case.curve(d.thrust_N)[0]), rtol=1e-13)
    # uniform durations: E/I on the first I stages, zero beyond (eq 3)
    u, on = uniform_durations(3.0, 4, N_STAGES)
    np.testing.assert_allclose(np.asarray(u)[:4], 0.75, rtol=1e-15)
    assert np.asarray(on).sum() == 4 and float(np.asarray(u)[4:].sum()) == 0.0


def test_single_stage_equals_single_battery_formula(case):
    e1, s1 = _single(case.veh, case.prop)
    assert int(s1) == 0
    # by hand (eq 1): C = W6^-1(budget), E = C V / (1000 P_elec)
    a, b, c = W6
    cap = (-b + np.sqrt(b * b + 4 * a * (BUDGET - c))) / (2 * a)
    p_shaft = float(case.curve(MASS * G0 / N_ROT)[0])
    np.testing.assert_allclose(float(e1), cap * V6 / (1000.0 * p_shaft * N_ROT / ETA), rtol=1e-10)
    e, s = _maxe(1, case.veh, case.prop, N_STAGES)
    assert int(s) == 0
    assert _rel(e, e1) < 1e-9
    total, st = _target(e1, 1, case.veh, case.prop, N_STAGES)
    assert _rel(total, BUDGET) < 1e-12
    assert int(st) & ~int(StageStatus.BUDGET_EXCEEDED) == 0


# ---- power curve ---------------------------------------------------------------------------------


def _polar_like(name, like):
    """``name``'s polar on the Re grid of ``like`` (rows repeated when ``name`` has one Re), so
    both share one compiled curve and direct solve."""
    p = load_polar(name)
    if p.n_re == 1:
        cl, cd = (jnp.tile(x, (like.n_re, 1)) for x in (p.cl, p.cd))
        p = Polar(cl, cd, like.log10_re_min, like.dlog10_re)
    assert p.cl.shape == like.cl.shape
    return p


# With the Re-dependent default table (NeuralFoil NACA 0012) the BEMT itself is only piecewise
# smooth: at Re ~ 1e5 the section stalls abruptly (cl 0.98 -> 0.72 between alpha 10.5 and 11.5 deg)
# and the inboard stations of the 25 deg washout blade operate right at that edge, so as RPM rises
# the inflow root of a station jumps from the stalled to the attached branch (a fold: the stalled
# root ceases to exist; a scan-outward root selection moves the jumps by < 1 % in RPM, so this is
# not solver path dependence). P(T) then has small jumps that no smooth fit reproduces. The
# Chebyshev fit smooths them: measured 0.3 % typical and 1.5 % at the worst jump for the 7 kg
# config, and here (pitch 12 deg) median 0.4 %, worst 2.1 % at the lowest thrusts (below the
# dry-mass hover thrust); local cubic interpolation on the same 24 samples was no better at the
# jumps (1.3 % vs 1.5 %). We test the
# fit to rounding where the model is smooth (Re-independent polar) and bound the smoothing error
# where it is not; docs/validation.md records the numbers.
FIT_TOL = {"naca0012_ccblade": (1e-6, 1e-6), "naca0012": (3e-2, 5e-3)}  # (max, median) relative


# 11 s: a direct rpm solve per stage (slow step: issue 16)
@pytest.mark.slow
@pytest.mark.parametrize("polar_name", ["naca0012_ccblade", "naca0012"])
def test_power_curve_matches_direct_rpm_solve(case, polar_name):
    re_polar = load_polar("naca0012")
    assert re_polar.n_re > 1  # the Re-dependent table
    polar = _polar_like(polar_name, re_polar)
    curve = _curve(case.rotor, polar)
    assert int(curve.status) == 0
    lo, hi = (float(x) for x in curve.thrust_range_N)
    assert lo <= T_LO and hi >= T_HI
    thrust = jnp.geomspace(T_LO, T_HI, 9)
    perf = jax.tree_util.tree_map(
        lambda *x: jnp.stack(x), *[_direct(case.rotor, polar, t) for t in thrust]
    )
    assert np.all(np.asarray(perf.status) == 0)
    np.testing.assert_allclose(np.asarray(perf.thrust_N), np.asarray(thrust), rtol=1e-9)
    p, rpm, ok = curve(thrust)
    assert np.all(np.asarray(ok))
    tol_max, tol_med = FIT_TOL[polar_name]
    for fit, direct in ((p, perf.power_W), (rpm, perf.rpm)):
        err = np.abs(np.asarray(fit) / np.asarray(direct) - 1.0)
        assert err.max() <= tol_max and np.median(err) <= tol_med, (polar_name, err)
    # outside the sampled range: flagged, not extrapolated
    _, _, ok_out = curve(jnp.array([0.0, 0.5 * lo, 2.0 * hi]))
    assert not np.any(np.asarray(ok_out))


# ---- batching ------------------------------------------------------------------------------------


def test_batched_sweep_equals_single_runs_and_padding(case):
    e = 2.5
    sw = _sweep_t(e, case.veh, case.prop, N_STAGES)
    np.testing.assert_array_equal(np.asarray(sw.stage_counts), np.arange(1, N_STAGES + 1))
    np.testing.assert_allclose(np.asarray(sw.endurance_h), e)
    for k in range(N_STAGES):
        t, s = _target(e, k + 1, case.veh, case.prop, N_STAGES)
        tp, sp = _target(e, k + 1, case.veh, case.prop, PAD_STAGES)
        assert _rel(sw.total_battery_mass_kg[k], t) < 1e-13, k
        assert _rel(tp, t) < 1e-13, k
        assert int(sw.status[k]) == int(s) == int(sp), k
    # max endurance: the batched lanes are the lanes run alone
    for n in (1, 7, N_STAGES):
        e_n, s_n = _maxe(n, case.veh, case.prop, N_STAGES)
        res = _sweep_e(case.veh, case.prop, N_STAGES)
        assert _rel(res.endurance_h[n - 1], e_n) < 1e-12 and int(s_n) == 0


def test_jit_vmap_plain_agree(case):
    es = _f64([1.0, 2.0, 3.0])
    n = jnp.asarray(4)
    plain = float(target_mode(es[1], n, case.veh, case.prop, N_STAGES)[0])
    jitted = [_target(e, n, case.veh, case.prop, N_STAGES)[0] for e in es]
    vm, _ = _target_vmap(es, jnp.full(3, 4), case.veh, case.prop, N_STAGES)
    assert _rel(jitted[1], plain) < 1e-13
    np.testing.assert_allclose(np.asarray(vm), np.asarray(jitted), rtol=1e-13)
    g_jit = [_dtotal_dE_j(e, n, case.veh, case.prop) for e in es]
    g_vm = _dtotal_dE_vmap(es, n, case.veh, case.prop)
    np.testing.assert_allclose(np.asarray(g_vm), np.asarray(g_jit), rtol=1e-12)
    assert np.all(np.asarray(g_vm) > 0)


def test_modes_consistent(case, emax):
    e = emax.endurance_h
    np.testing.assert_allclose(np.asarray(emax.total_battery_mass_kg), BUDGET)
    total, status = _target_vmap(e, emax.stage_counts, case.veh, case.prop, N_STAGES)
    np.testing.assert_allclose(np.asarray(total), BUDGET, rtol=1e-8)
    # at the root the budget is met: nothing but (round-off) BUDGET_EXCEEDED may be set
    assert np.all(np.asarray(status) & ~int(StageStatus.BUDGET_EXCEEDED) == 0)


# ---- physics -------------------------------------------------------------------------------------


def test_monotonic_physics(case, emax):
    # more endurance needs more battery (at every stage count)
    es = jnp.linspace(0.5, 3.0, 6)
    for n in (1, 3, 8):
        tot, _ = _target_vmap(es, jnp.full(6, n), case.veh, case.prop, N_STAGES)
        assert np.all(np.diff(np.asarray(tot)) > 0), n
    # more thrust needs more shaft power and RPM
    p, rpm, _ = case.curve(jnp.geomspace(T_LO, T_HI, 20))
    assert np.all(np.diff(np.asarray(p)) > 0) and np.all(np.diff(np.asarray(rpm)) > 0)
    # a heavier vehicle needs more (electrical) power and more battery for the same mission
    dur, on = uniform_durations(2.0, 4, N_STAGES)
    light, tl, _ = _run(dur, on, case.veh, case.prop)
    heavy, th, _ = _run(dur, on, _vehicle(mass=7.5), case.prop)
    assert float(heavy.electrical_power_W[0]) > float(light.electrical_power_W[0])
    assert float(th) > float(tl)
    # power falls as packs are dropped
    assert np.all(np.diff(np.asarray(light.electrical_power_W)[:4]) < 0)
    # staging pays on this battery-heavy vehicle: I = 2 needs less battery than I = 1
    sw = _sweep_t(2.0, case.veh, case.prop, N_STAGES)
    m = np.asarray(sw.total_battery_mass_kg)
    assert m[1] < m[0]
    assert int(sw.status[0]) == int(StageStatus.BUDGET_EXCEEDED) and int(sw.status[1]) == 0
    # ... and lets it fly longer than one pack; the pack overheads make it peak, then fall
    e = np.asarray(emax.endurance_h)
    assert e[1] > e[0]
    k = int(np.argmax(e))
    assert 0 < k < N_STAGES - 1
    assert np.all(np.diff(e[: k + 1]) > 0)


# ---- infeasibility -------------------------------------------------------------------------------


def test_budget_exceeded_and_reason(case):
    tiny = _vehicle(budget=0.3)
    total, status = _target(2.0, 1, tiny, case.prop, N_STAGES)
    assert float(total) > 0.3
    assert int(status) == int(StageStatus.BUDGET_EXCEEDED)
    assert reason_text(int(status)) == "battery budget exceeded"
    # with more stages the vehicle would also fly below its dry mass before the last drop
    _, status3 = _target(2.0, 3, tiny, case.prop, N_STAGES)
    assert int(status3) == int(StageStatus.BUDGET_EXCEEDED | StageStatus.BELOW_DRY_MASS)
    sw = _sweep_t(2.0, tiny, case.prop, N_STAGES)
    assert np.all(np.asarray(sw.status) & int(StageStatus.BUDGET_EXCEEDED))
    assert np.all(np.isfinite(np.asarray(sw.total_battery_mass_kg)))
    assert int(_best_target(sw)) == -1


def test_no_solution_when_pack_overheads_exceed_budget(case):
    # 6S intercept c = 0.033 kg: with a 0.3 kg budget, I >= 10 packs weigh more than the budget
    # even when empty
    small = _vehicle(budget=0.3)
    res = _sweep_e(small, case.prop, N_STAGES)
    st, e = np.asarray(res.status), np.asarray(res.endurance_h)
    assert np.all(np.isfinite(e))
    counts = np.arange(1, N_STAGES + 1)
    over = counts * W6[2] > 0.3
    assert over.any() and (~over).any()
    assert np.all(st[over] & int(StageStatus.NO_SOLUTION))
    np.testing.assert_array_equal(e[over], 0.0)
    assert np.all(st[~over] == 0) and np.all(e[~over] > 0)
    assert "pack overhead alone exceeds the budget" in reason_text(int(st[-1]))
    # the feasible lanes are the lanes computed alone
    for n in (1, 5, 9):
        e_n, s_n = _maxe(n, small, case.prop, N_STAGES)
        assert int(s_n) == 0 and _rel(e[n - 1], e_n) < 1e-12


def test_motor_limit(case):
    hover_thrust = MASS * G0 / N_ROT
    weak = eqx.tree_at(
        lambda p: p.motor, case.prop, EfficiencyTable.constant(ETA, max_thrust_N=10.0)
    )
    assert 10.0 < hover_thrust
    total, status = _target(1.0, 2, case.veh, weak, N_STAGES)
    assert np.isfinite(float(total))
    assert int(status) & int(StageStatus.MOTOR_LIMIT)
    assert "motor limit exceeded" in reason_text(int(status))
    _, s1 = _single(case.veh, weak)
    assert int(s1) & int(StageStatus.MOTOR_LIMIT)
    # a limit above the hover thrust is not flagged
    strong = eqx.tree_at(
        lambda p: p.motor, case.prop, EfficiencyTable.constant(ETA, max_thrust_N=1.01 * T_HI)
    )
    assert int(_target(1.0, 2, case.veh, strong, N_STAGES)[1]) == 0
    # the limit flags; it does not change the numbers
    assert _rel(total, _target(1.0, 2, case.veh, case.prop, N_STAGES)[0]) < 1e-14


def test_reason_text_combines_bits():
    both = StageStatus.BUDGET_EXCEEDED | StageStatus.MOTOR_LIMIT
    assert reason_text(both) == "battery budget exceeded; motor limit exceeded"
    assert reason_text(np.int32(both | StageStatus.STALL)) == (
        "battery budget exceeded; motor limit exceeded; rotor stall (blade loading above limit)"
    )
    assert reason_text(0) == ""
    bits = [b for b in StageStatus if int(b)]  # every bit (OK = 0 is none); one bit each and
    # the texts one to one: tests/test_issue18_coverage.py
    every = reason_text(sum(int(b) for b in bits))
    assert every.count("; ") == len(bits) - 1  # every bit has its own text
    assert len(set(REASONS.values())) == len(bits)
    assert reason_text(int(StageStatus.NO_ROTOR_THRUST)) == "rotor makes no thrust"


def test_infeasible_lane_keeps_neighbours_finite(case):
    # E = 2.5 h: I = 1, 2 exceed the budget and the rest fit; gradients stay finite too
    sw = _sweep_t(2.5, case.veh, case.prop, N_STAGES)
    st = np.asarray(sw.status)
    assert st[0] and st[1] and np.all(st[2:] == 0)
    assert np.all(np.isfinite(np.asarray(sw.total_battery_mass_kg)))
    g = _dtotal_dE_vmap(_f64([0.5, 2.5, 50.0]), jnp.asarray(1), case.veh, case.prop)
    assert np.all(np.isfinite(np.asarray(g)))


# ---- gradients -----------------------------------------------------------------------------------


# 7 s (slow step: issue 16)
@pytest.mark.slow
def test_gradients_total_mass_vs_finite_differences(case):
    args = (case.polar, case.veh, case.motor, case.pack)
    r, p, e = _f64(RADIUS), _f64(PITCH), _f64(2.0)
    g_r, g_p, g_e = (float(x) for x in _design_total_vg(r, p, e, *args)[1])
    fd_e = _cfd(lambda x: _design_total_j(r, p, x, *args), e, 1e-4)
    fd_r = _cfd(lambda x: _design_total_j(x, p, e, *args), r, 1e-5)
    fd_p = _cfd(lambda x: _design_total_j(r, x, e, *args), p, 1e-3)
    assert g_e > 0 and _rel(g_e, fd_e) < 1e-5, (g_e, fd_e)
    assert _rel(g_r, fd_r) < 1e-5, (g_r, fd_r)
    assert _rel(g_p, fd_p) < 1e-5, (g_p, fd_p)
    # the design gradient in E is the fixed-curve one
    g_fixed = float(_dtotal_dE_j(e, jnp.asarray(5), case.veh, case.prop))
    assert _rel(g_e, g_fixed) < 1e-10


# 8 s (slow step: issue 16)
@pytest.mark.slow
def test_gradients_max_endurance_vs_finite_differences(case):
    args = (case.polar, case.motor, case.pack)
    r, b = _f64(RADIUS), _f64(BUDGET)
    g_r, g_b = (float(x) for x in _design_emax_vg(r, b, *args)[1])
    fd_b = _cfd(lambda x: _design_emax_j(r, x, *args), b, 1e-4)
    fd_r = _cfd(lambda x: _design_emax_j(x, b, *args), r, 1e-5)
    assert g_b > 0 and _rel(g_b, fd_b) < 1e-5, (g_b, fd_b)
    assert _rel(g_r, fd_r) < 1e-5, (g_r, fd_r)


# ---- best index ----------------------------------------------------------------------------------


def test_best_index_target(case):
    sw = _sweep_t(2.5, case.veh, case.prop, N_STAGES)
    m, ok = np.asarray(sw.total_battery_mass_kg), np.asarray(sw.feasible)
    k = int(_best_target(sw))
    assert ok[k] and m[k] == m[ok].min()
    assert 1 < k < N_STAGES - 1  # an interior optimum for this case
    # an infeasible lane with the least mass is skipped
    counts = jnp.arange(1, 5)
    fake = SweepResult(
        counts,
        _f64([3.0, 1.0, 2.0, 2.5]),
        _f64([1.0] * 4),
        jnp.array([0, int(StageStatus.MOTOR_LIMIT), 0, 0], jnp.int32),
    )
    assert int(best_index(fake, "target")) == 2
    none = SweepResult(counts, fake.total_battery_mass_kg, fake.endurance_h, jnp.full(4, 1))
    assert int(best_index(none, "target")) == -1
    assert int(best_index(none, "max_endurance")) == -1
    assert int(best_index(fake, "max_endurance")) == 0


_sweep_t_form = jax.jit(sweep_target, static_argnums=3, static_argnames="paired")


def _sum_sweep(e, mass, prop, max_stages, paired):
    veh = Vehicle(mass, _f64(BUDGET), _f64(N_ROT))
    res = sweep_target(e, veh, prop, max_stages, paired=paired)
    weights = jnp.linspace(1.0, 2.0, max_stages)
    return jnp.sum(jnp.where(res.status == 0, res.total_battery_mass_kg, 0.0) * weights)


_sum_sweep_grad = jax.jit(jax.grad(_sum_sweep, argnums=(0, 1)), static_argnums=(3, 4))


# 18 s for the two (slow step: issue 16)
@pytest.mark.slow
@pytest.mark.parametrize("max_stages", [1, 7])  # (even I_max: the sweep tests above, 12)
def test_paired_sweep_equals_masked_sweep(case, max_stages):
    """The paired target sweep (two stage counts per scan) gives the masked form's totals and
    status bits for odd and even I_max, with losses, pack offsets and infeasible lanes."""
    from stagedrone_jax.components.losses import REALISTIC, Losses

    lossy = eqx.tree_at(lambda p: p.losses, case.prop, Losses.from_values(**REALISTIC))
    offsets = jnp.asarray(np.random.default_rng(max_stages).normal(0.0, 0.03, max_stages))
    # 1.5 h: feasible lanes and budget-exceeded ones side by side
    for prop, off in ((case.prop, None), (lossy, offsets)):
        for e in (1.5, 2.5):
            pa = _sweep_t_form(e, case.veh, prop, max_stages, off, paired=True)
            ma = _sweep_t_form(e, case.veh, prop, max_stages, off, paired=False)
            np.testing.assert_allclose(
                np.asarray(pa.total_battery_mass_kg), np.asarray(ma.total_battery_mass_kg), 1e-13
            )
            np.testing.assert_array_equal(np.asarray(pa.status), np.asarray(ma.status))
            np.testing.assert_array_equal(np.asarray(pa.stage_counts), np.arange(1, max_stages + 1))
    statuses = np.asarray(_sweep_t_form(2.5, case.veh, case.prop, max_stages, None).status)
    if max_stages > 1:
        assert (statuses == 0).any() and (statuses != 0).any()  # both kinds of lane covered
    g_pa = _sum_sweep_grad(_f64(2.5), _f64(MASS), case.prop, max_stages, True)
    g_ma = _sum_sweep_grad(_f64(2.5), _f64(MASS), case.prop, max_stages, False)
    np.testing.assert_allclose(np.asarray(g_pa), np.asarray(g_ma), rtol=1e-12)
    assert all(np.isfinite(np.asarray(g_pa)))


def test_fit_solve_matches_lapack_and_power_curve_has_no_lapack_call(case):
    """The fit's unrolled Cholesky solve equals LAPACK's, value and gradient, and the power curve
    traces to no LAPACK factorisation (a batched getrf deadlocked the CPU runtime; NOTES.md)."""
    import re

    from stagedrone_jax.aero.powercurve import _cheb_vander, _spd_solve

    rng = np.random.default_rng(3)
    u = jnp.asarray(np.sort(rng.uniform(-1.0, 1.0, 24)))
    rhs = jnp.asarray(rng.normal(size=(24, 2)))

    def fit(u, solve):
        V = _cheb_vander(u, 10)
        return solve(V.T @ V + 1e-12 * jnp.eye(11), V.T @ rhs)

    def value_and_grad(solve):  # jitted: eager dispatch of the unrolled solve is slow
        return jax.jit(jax.value_and_grad(lambda u: jnp.sum(fit(u, solve) ** 2)))(u)

    ours, ref = jax.jit(fit, static_argnums=1)(u, _spd_solve), fit(u, jnp.linalg.solve)
    np.testing.assert_allclose(np.asarray(ours), np.asarray(ref), rtol=1e-10, atol=1e-12)
    (_, g_ours), (_, g_ref) = value_and_grad(_spd_solve), value_and_grad(jnp.linalg.solve)
    np.testing.assert_allclose(np.asarray(g_ours), np.asarray(g_ref), rtol=1e-8, atol=1e-10)
    text = str(jax.make_jaxpr(lambda r: power_curve(r, case.polar, T_LO, T_HI))(case.rotor))
    linalg = "lu|cholesky|qr|geqrf|svd|eigh|triangular_solve|custom_linear_solve"
    found = re.findall(rf"= ({linalg})[\[ ]", text)  # primitive applications, not var names
    assert not found, found


def test_pack_fit_past_its_peak_or_beyond_any_chemistry_is_infeasible(case):
    """Issue 18: a catalogue fit with a < 0 used past its turning point (the fit says a bigger
    pack weighs less), and a pack storing more Wh/kg than LiPo can, are reasons, not answers."""
    from stagedrone_jax.components.pack import PackMassModel

    # peak at C* = -b / (2a) = 20000 mAh, 1.4 kg (about 317 Wh/kg there at 22.2 V)
    a, b = -3.5e-9, 1.4e-4
    bent = PackMassModel(a, b, 0.0, cells=6)
    assert float(bent.turning_point_mAh) == pytest.approx(20000.0)
    prop = eqx.tree_at(lambda p: p.pack, case.prop, bent)
    _, st_one = _target(2.5, 1, case.veh, prop, N_STAGES)  # one 150-min pack: past the peak
    assert int(st_one) & int(StageStatus.PACK_FIT_PAST_PEAK)
    _, st_many = _target(0.5, 12, case.veh, prop, N_STAGES)  # twelve small packs: below it
    assert not int(st_many) & int(StageStatus.PACK_FIT_PAST_PEAK)
    # a linear fit at 4 g per Ah on 6S: 22.2 Wh / 0.04 kg = 555 Wh/kg, beyond any LiPo pack
    light = eqx.tree_at(lambda p: p.pack, case.prop, PackMassModel(0.0, 4e-5, 0.0, cells=6))
    _, st = _target(0.5, 4, case.veh, light, N_STAGES)
    assert int(st) & int(StageStatus.PACK_IMPLAUSIBLE)
    _, st_paper = _target(0.5, 4, case.veh, case.prop, N_STAGES)  # the paper's W6 fit: neither
    assert not int(st_paper) & int(StageStatus.PACK_IMPLAUSIBLE | StageStatus.PACK_FIT_PAST_PEAK)
