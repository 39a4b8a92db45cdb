"""The rewritten inner kernels (benchmarks/NOTES.md section 8) against the forms they replace.

Each fast form is checked against an independent reference written out here: the polar lookup
against the patch-gather + einsum form it replaced, and the division-free stall test against
``ct_over_sigma > limit``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.aero.powercurve import PowerCurve
from stagedrone_jax.components.polar import Polar, _catmull_rom_weights, lookup
from stagedrone_jax.io import polar_files as polar_io

_OFFSETS = np.array([-1, 0, 1, 2], dtype=np.int32)


def _reference_lookup(polar: Polar, alpha_rad, re):
    """The lookup as written before section 8: gather the (2, 4, 4) patch, contract with einsum
    (scalar alpha and Re; vmapped by the caller)."""
    n_a, n_r = polar.n_alpha, polar.n_re
    u = (alpha_rad + jnp.pi) * (n_a / (2.0 * jnp.pi))
    i0 = jnp.floor(u)
    wa = jnp.stack(_catmull_rom_weights(u - i0))
    ia = jnp.mod(i0.astype(jnp.int32) + _OFFSETS, n_a)
    if n_r == 1:
        out = jnp.stack([polar.cl[0], polar.cd[0]])[:, ia] @ wa
        return out[0], out[1]
    v = (jnp.log10(jnp.maximum(re, 1.0)) - polar.log10_re_min) / polar.dlog10_re
    v = jnp.clip(v, 0.0, n_r - 1.0)
    j0 = jnp.clip(jnp.floor(v), 0, n_r - 2)
    wr = jnp.stack(_catmull_rom_weights(v - j0))
    jr = jnp.clip(j0.astype(jnp.int32) + _OFFSETS, 0, n_r - 1)
    patch = jnp.stack([polar.cl, polar.cd])[:, jr[:, None], ia[None, :]]
    out = jnp.einsum("kij,i,j->k", patch, wr, wa)
    return out[0], out[1]


@pytest.fixture(scope="module", params=["naca0012", "naca0012_xfoil", "thin"])
def any_polar(request) -> Polar:
    if request.param == "thin":  # one Reynolds number: the n_re == 1 branch
        return Polar.thin_airfoil(cd0=0.01)
    return polar_io.load_polar(request.param)


def test_lookup_equals_patch_einsum_form(any_polar):
    rng = np.random.default_rng(3)
    n = 4000
    # alpha over more than the full circle (wrap-around) and Re beyond both table ends (clamp)
    alpha = jnp.asarray(rng.uniform(-4.0, 4.0, n))
    re = jnp.asarray(10.0 ** rng.uniform(2.0, 7.5, n))
    cl, cd = jax.jit(lookup)(any_polar, alpha, re)
    cl_ref, cd_ref = jax.jit(jax.vmap(lambda a, r: _reference_lookup(any_polar, a, r)))(alpha, re)
    scale = float(jnp.max(jnp.abs(any_polar.cl)))
    np.testing.assert_allclose(cl, cl_ref, rtol=1e-12, atol=1e-14 * scale)
    np.testing.assert_allclose(cd, cd_ref, rtol=1e-12, atol=1e-14)
    # elementwise over arrays, vmapped over scalars and a plain scalar call agree
    cl_v, cd_v = jax.vmap(lambda a, r: lookup(any_polar, a, r))(alpha, re)
    # (to rounding: XLA may contract multiply-adds differently in the two programs)
    np.testing.assert_allclose(cl_v, cl, rtol=1e-14, atol=1e-15 * scale)
    np.testing.assert_allclose(cd_v, cd, rtol=1e-14, atol=1e-15)
    c0, d0 = lookup(any_polar, alpha[7], re[7])
    assert float(c0) == pytest.approx(float(cl[7]), rel=1e-14, abs=1e-15 * scale)
    assert float(d0) == pytest.approx(float(cd[7]), rel=1e-14, abs=1e-15)


def test_lookup_gradient_matches_reference(any_polar):
    """d(cl, cd)/d alpha and d/d Re of the new form equal the einsum form's (same interpolant)."""
    pts = [(0.05, 8e4), (-0.3, 3e5), (0.35, 2.5e4), (3.1, 1e6)]
    for a, r in pts:
        for k in (0, 1):
            g = jax.grad(lambda x, y, k=k: lookup(any_polar, x, y)[k], argnums=(0, 1))
            g_ref = jax.grad(lambda x, y, k=k: _reference_lookup(any_polar, x, y)[k], (0, 1))
            for got, want in zip(g(a, r), g_ref(a, r), strict=True):
                assert float(got) == pytest.approx(float(want), rel=1e-10, abs=1e-13)


def test_log_space_stall_test_matches_ct_over_sigma():
    curve = PowerCurve(
        log_thrust_lo=jnp.asarray(0.0),
        log_thrust_hi=jnp.asarray(3.0),
        coef_log_power=jnp.zeros(11),
        coef_log_rpm=jnp.zeros(11),
        radius_m=jnp.asarray(0.19),
        density_kg_m3=jnp.asarray(1.225),
        solidity=jnp.asarray(0.08),
        status=jnp.asarray(0, jnp.int32),
    )
    rng = np.random.default_rng(5)
    thrust = jnp.asarray(rng.uniform(1.0, 40.0, 5000))
    rpm = jnp.asarray(rng.uniform(2000.0, 9000.0, 5000))
    limit = 0.12
    loading = curve.ct_over_sigma(thrust, rpm)
    fast = curve.loading_exceeds_log(jnp.log(thrust), jnp.log(rpm), limit)
    clear = jnp.abs(loading / limit - 1.0) > 1e-12  # leave out rounding-level ties
    assert int(jnp.sum(clear)) > 4900
    assert 100 < int(jnp.sum(loading > limit)) < 4900  # both outcomes occur
    np.testing.assert_array_equal(np.asarray(fast)[clear], np.asarray(loading > limit)[clear])
    # no limit: never exceeded
    assert not bool(jnp.any(curve.loading_exceeds_log(jnp.log(thrust), jnp.log(rpm), jnp.inf)))
