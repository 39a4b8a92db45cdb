"""The plain NumPy baseline of benchmarks/ computes what the engine computes (issue 5).

The speed comparison in benchmarks/run.py is only meaningful if the plain code does the same
work and gets the same numbers. Checked on the paper's 7 kg case (configs/paper_7kg.toml):

1. hover BEMT at fixed RPM: same equations, same fixed-count Illinois iterations and brackets, so
   the plain scalar loop, the plain station-vectorised code and ``bemt.hover`` agree to rounding
   (rtol 1e-12: only summation order differs);
2. RPM solved for a thrust: plain vs ``bemt.hover_at_thrust``, rtol 1e-10 (ten Illinois steps on a
   smooth residual, rounding amplified by the root's condition number);
3. the staging recursion: the plain loop fed our power curve (evaluated with NumPy's Chebyshev
   routine) equals ``staging.sweep_target`` to rtol 1e-11;
4. the plain *direct* sweep (an RPM solve per stage, the plain way) against our engine, which
   replaces that solve with a Chebyshev power-curve fit: the fit smooths the small jumps of the
   Re-dependent BEMT (powercurve.py docstring: up to 1.5-2 % in shaft power next to a jump,
   0.3 % typical). The pack-mass difference is predicted from the curve's error measured at the
   plain sweep's own stage thrusts, times the pack model's elasticity (exact to 1e-4 for one
   stage, a bound for more); the measured value is reported in benchmarks/RESULTS.md.
"""

import math
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.aero.bemt import hover, hover_at_thrust
from stagedrone_jax.io.builders import build_models
from stagedrone_jax.io.config import load_config
from stagedrone_jax.system.models import make_propulsion
from stagedrone_jax.system.staging import sweep_target

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
import plain_numpy as pn  # noqa: E402

CONFIG = REPO / "configs" / "paper_7kg.toml"
N_MAX = 3  # stage counts I = 1..3 (6 direct RPM solves with the vectorised plain BEMT)

_hover = jax.jit(hover)
_hover_at_thrust = jax.jit(hover_at_thrust)
_prop = jax.jit(make_propulsion)
_sweep = jax.jit(sweep_target, static_argnums=3)


@pytest.fixture(scope="module")
def setup():
    models = build_models(load_config(CONFIG))
    case, target_h = pn.case_from_config(CONFIG)
    return models, case, target_h, _prop(models)


def _rel(a, b):
    return abs(float(a) / float(b) - 1.0)


def test_case_inputs_match_models(setup):
    models, case, _, _ = setup
    np.testing.assert_allclose(case.r_R, np.asarray(models.rotor.r_R), rtol=1e-15)
    np.testing.assert_allclose(case.chord_R, np.asarray(models.rotor.chord_R), rtol=1e-14)
    np.testing.assert_allclose(case.theta_rad, np.asarray(models.rotor.theta_rad), rtol=1e-14)
    assert _rel(case.solidity, models.rotor.solidity) < 1e-14
    assert _rel(case.battery_budget_kg, models.vehicle.battery_budget_kg) < 1e-15


@pytest.mark.parametrize("rpm", [1800.0, 3200.0, 4800.0])
def test_plain_hover_equals_engine(setup, rpm):
    models, case, _, _ = setup
    ref = _hover(models.rotor, models.polar, rpm, models.atmosphere, models.options)
    for plain in (pn.hover_scalar, pn.hover_vector):
        thrust, power, _ = plain(case, rpm)
        assert _rel(thrust, ref.thrust_N) < 1e-12, plain.__name__
        assert _rel(power, ref.power_W) < 1e-12, plain.__name__


@pytest.mark.parametrize("thrust_N", [6.0, 14.0])
def test_plain_rpm_solve_equals_engine(setup, thrust_N):
    models, case, _, _ = setup
    ref = _hover_at_thrust(models.rotor, models.polar, thrust_N, models.atmosphere, models.options)
    power, rpm = pn.hover_at_thrust(case, thrust_N, pn.hover_vector)
    assert _rel(rpm, ref.rpm) < 1e-10
    assert _rel(power, ref.power_W) < 1e-10
    assert _rel(ref.thrust_N, thrust_N) < 1e-9  # the solve converged at all


def _curve_numpy(prop):
    """Our fitted power curve as a plain function (NumPy Chebyshev evaluation)."""
    c = prop.curve
    lo, hi = float(c.log_thrust_lo), float(c.log_thrust_hi)
    cp, cn = np.asarray(c.coef_log_power), np.asarray(c.coef_log_rpm)

    def shaft_power(thrust_N):
        u = min(max((2.0 * math.log(thrust_N) - (lo + hi)) / (hi - lo), -1.0), 1.0)
        return (
            math.exp(np.polynomial.chebyshev.chebval(u, cp)),
            math.exp(np.polynomial.chebyshev.chebval(u, cn)),
        )

    return shaft_power


def test_plain_recursion_with_our_curve_equals_engine(setup):
    models, case, target_h, prop = setup
    ours = _sweep(jnp.asarray(target_h), models.vehicle, prop, 12)
    totals, feasible = pn.sweep_target(case, target_h, range(1, 13), _curve_numpy(prop))
    np.testing.assert_allclose(totals, np.asarray(ours.total_battery_mass_kg), rtol=1e-11)
    np.testing.assert_array_equal(feasible, np.asarray(ours.status) == 0)
    assert feasible.any() and not feasible.all()  # both outcomes are exercised


def test_plain_direct_sweep_close_to_engine(setup):
    """The direct sweep differs from the engine by exactly what the curve fit's own error predicts.

    The only difference between the plain direct sweep and the engine is the shaft power of each
    stage: a BEMT RPM solve there, the Chebyshev power curve here (the previous test shows the
    recursion itself agrees to 1e-11). So the difference is measured independently of the
    recursion: ``e_i = P_bemt(T_i) / P_curve(T_i) - 1`` at the plain sweep's own stage thrusts
    T_i, with the plain BEMT. Propagated through the pack model m = a C^2 + b C + c (C
    proportional to P) at first order, a power error e changes a pack mass by eta e, with
    eta = d ln m / d ln C = (2 a C^2 + b C) / m the pack model's elasticity. Hence:

    - I = 1 (no weight feedback): ``M_direct / M_engine - 1 = eta e`` up to second-order terms
      (eta (eta - 1) e^2 / 2, about 4e-6 here). Measured (paper_7kg, 2026-12-17): e = -0.577 %,
      eta = 1.263, difference -0.728 %, predicted to 2e-6; checked to 1 % of the prediction
      (it asserts no error size, so a better fit still passes), so a wrong power, pack model or
      RPM solve in either code breaks it;
    - I > 1: the total's error is the packs' errors eta_i e_i weighted by m_i / M, less what a
      heavier early pack saves on the later, lighter stages (the opposite sign), so
      ``|M_direct / M_engine - 1| <= max eta * max |e|`` (times 1.1 for second-order terms;
      measured 0.32 % and 0.09 % against bounds of 0.73 % and 0.70 % for I = 2, 3);
    - each e_i stays inside the curve's documented accuracy, 2 % next to a Re jump
      (powercurve.py docstring), which is what justifies the 3e-2 bound on the totals.
    """
    models, case, target_h, prop = setup
    ours = np.asarray(
        _sweep(jnp.asarray(target_h), models.vehicle, prop, N_MAX).total_battery_mass_kg
    )
    curve = _curve_numpy(prop)
    a, b = case.pack_a_kg_per_mAh2, case.pack_b_kg_per_mAh
    for n_stages in range(1, N_MAX + 1):
        total, _, rows = pn.run_stages(
            case, [target_h / n_stages] * n_stages, hover=pn.hover_vector
        )
        rel = total / ours[n_stages - 1] - 1.0
        # rows: (weight, thrust, p_shaft, rpm, capacity, pack) of the plain direct solve
        err = np.array([p_shaft / curve(thrust)[0] - 1.0 for _, thrust, p_shaft, *_ in rows])
        eta = np.array([(2.0 * a * c * c + b * c) / m for *_, c, m in rows])
        assert np.all(np.abs(err) < 2e-2), err  # the curve's documented accuracy
        assert abs(rel) < 3e-2, rel
        if n_stages == 1:  # to 1 % of the predicted difference (measured 0.03 %)
            predicted = eta[0] * err[0]
            assert abs(rel - predicted) <= 1e-2 * abs(predicted) + 1e-8, (rel, predicted)
        else:
            assert abs(rel) <= 1.1 * eta.max() * np.abs(err).max(), (rel, eta, err)
