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
   0.3 % typical), and a pack mass grows slightly faster than its capacity, so the pack-mass
   difference is bounded by 3 % here; the measured value is reported in benchmarks/RESULTS.md.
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
    models, case, target_h, prop = setup
    ours = np.asarray(
        _sweep(jnp.asarray(target_h), models.vehicle, prop, N_MAX).total_battery_mass_kg
    )
    plain, _ = pn.sweep_target(case, target_h, range(1, N_MAX + 1), hover=pn.hover_vector)
    rel = np.abs(plain / ours - 1.0)
    assert np.all(rel < 3e-2), rel  # power-curve smoothing error, see the module docstring
    assert np.all(rel > 1e-6), rel  # and it is a real (fit) difference, not the same code path
