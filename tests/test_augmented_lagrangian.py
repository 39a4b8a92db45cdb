"""The co-design's augmented Lagrangian (analyses/codesign/optimizer.py) on problems solved by
hand, and the feasibility tolerance it shares with the sweep's budget check.

Closed form: minimise f = x^2 + y^2 subject to x + y >= 1 (g = 1 - x - y <= 0). KKT:
2x = 2y = lam, x + y = 1, so x = y = 1/2 and lam* = 1. With exact inner minimisation of the
PHR Lagrangian L = f + (mu/2) max(0, lam/mu + g)^2 (active branch, x = y = t):
dL/dt = 4t - 2 (lam + mu (1 - 2t)) = 0 gives t(lam) = (lam + mu) / (2 (1 + mu)), and the update
lam + mu g(t) = lam + mu (1 - lam) / (1 + mu): lam_k - 1 = (lam_0 - 1) (1 + mu)^-k (derived here
by hand, not from the code).
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from stagedrone_jax.analyses.codesign import (
    FEASIBILITY_TOL,
    OptimizerSettings,
    augmented_lagrangian,
    is_feasible,
    multiplier_update,
    phr_terms,
)
from stagedrone_jax.system.staging import FEASIBILITY_RTOL, exceeds_limit

SETTINGS = OptimizerSettings(mu_start=10.0, mu_max=1e4, mu_growth=3.0, violation_ratio=0.5)


def _f(x):
    return jnp.sum(x**2)


def _g(x):
    return jnp.reshape(1.0 - x[0] - x[1], (1,))


def _lagrangian(x, lam, mu):
    return augmented_lagrangian(_f(x), _g(x), lam, mu)


_grad_l = jax.jit(jax.grad(_lagrangian))


def test_exact_inner_minimisation_gives_the_hand_derived_multiplier_recursion():
    mu = 2.0
    lam = jnp.zeros(1)
    v_prev = jnp.inf
    expected = 0.0
    for k in range(12):
        t = (float(lam[0]) + mu) / (2.0 * (1.0 + mu))
        x = jnp.array([t, t])
        # t(lam) really minimises the PHR Lagrangian: its gradient vanishes there
        np.testing.assert_allclose(np.asarray(_grad_l(x, lam, mu)), 0.0, atol=1e-14)
        lam, mu_new, v_prev = multiplier_update(_g(x), lam, mu, v_prev, SETTINGS)
        expected = 1.0 + (0.0 - 1.0) * (1.0 + mu) ** -(k + 1)
        np.testing.assert_allclose(float(lam[0]), expected, rtol=1e-13)
        # the violation falls by 1/(1+mu) = 1/3 < tau = 0.5 each time: mu is never raised
        assert float(mu_new) == mu
    assert abs(float(lam[0]) - 1.0) < 2e-6


@jax.jit
def _adam_al(x0):
    """Adam inner steps, a multiplier update every 20 steps: the optimiser's scheme."""
    opt = optax.adam(optax.cosine_decay_schedule(0.05, 2000, alpha=0.01))
    every = 20

    def step(carry, k):
        x, st, lam, mu, v = carry
        gx = jax.grad(_lagrangian)(x, lam, mu)
        up, st = opt.update(gx, st, x)
        x = optax.apply_updates(x, up)
        lam2, mu2, v2 = multiplier_update(_g(x), lam, mu, v, SETTINGS)
        outer = (k + 1) % every == 0
        return (
            x,
            st,
            jnp.where(outer, lam2, lam),
            jnp.where(outer, mu2, mu),
            jnp.where(outer, v2, v),
        ), None

    init = (x0, opt.init(x0), jnp.zeros(1), jnp.asarray(SETTINGS.mu_start), jnp.asarray(jnp.inf))
    (x, _, lam, mu, _), _ = jax.lax.scan(step, init, jnp.arange(2000))
    return x, lam, mu


def test_adam_inner_solver_converges_to_the_kkt_point_and_multiplier():
    x, lam, mu = _adam_al(jnp.array([2.0, -1.0]))
    np.testing.assert_allclose(np.asarray(x), [0.5, 0.5], atol=1e-3)
    np.testing.assert_allclose(float(lam[0]), 1.0, atol=5e-3)
    assert float(mu) <= SETTINGS.mu_max


def test_inactive_constraints_get_a_zero_multiplier_and_masked_ones_stay_zero():
    lam = jnp.array([0.7, 0.0, 0.0])
    g = jnp.array([-0.5, -1.0, 0.2])  # inactive (was positive), masked (-1), violated
    new, _, v = multiplier_update(g, lam, 10.0, jnp.inf, SETTINGS)
    assert np.asarray(new).tolist() == [0.0, 0.0, pytest.approx(2.0)]
    # V = max(g, -lam/mu): 0.2 from the violated entry, max(-0.5, -0.07) = -0.07 for the first
    assert float(v) == pytest.approx(0.2)
    # the PHR term of a constraint far inside with lam = 0 is exactly 0 (no force)
    assert float(phr_terms(jnp.asarray(-1.0), 0.0, 10.0)) == 0.0


def test_penalty_grows_only_when_the_violation_does_not_fall_enough():
    lam = jnp.zeros(2)
    g = jnp.array([0.1, -1.0])
    _, mu, _ = multiplier_update(g, lam, 10.0, 0.3, SETTINGS)  # 0.1 <= 0.5 * 0.3: kept
    assert float(mu) == 10.0
    _, mu, _ = multiplier_update(g, lam, 10.0, 0.15, SETTINGS)  # 0.1 > 0.075: raised
    assert float(mu) == 30.0
    _, mu, _ = multiplier_update(g, lam, 9e3, 0.0, SETTINGS)  # capped at mu_max
    assert float(mu) == SETTINGS.mu_max
    # a non-finite constraint keeps its multiplier and does not count in V
    new, _, v = multiplier_update(
        jnp.array([jnp.nan, 0.1]), jnp.array([0.4, 0.0]), 10.0, 1.0, SETTINGS
    )
    assert float(new[0]) == 0.4 and float(v) == pytest.approx(0.1)


def test_one_tolerance_for_the_sweep_budget_check_and_the_codesign():
    assert FEASIBILITY_TOL == FEASIBILITY_RTOL == 1e-9
    budget = 4.5
    # the design of issue 14: 4.500000012 kg on a 4.5 kg budget is over it, for both
    assert bool(exceeds_limit(4.500000012, budget))
    assert not bool(is_feasible(jnp.array([-0.1, 4.500000012 / budget - 1.0]), 0))
    for rel in (-1e-3, -1e-12, 0.0, 0.5e-9, 0.9e-9, 1.1e-9, 2e-9, 1e-6):
        total = budget * (1.0 + rel)
        over = bool(exceeds_limit(total, budget))
        assert over == (rel > FEASIBILITY_RTOL)
        assert bool(is_feasible(jnp.array([total / budget - 1.0]), 0)) == (not over)
    # a status bit alone makes a design infeasible
    assert not bool(is_feasible(jnp.array([-0.5]), 1))
