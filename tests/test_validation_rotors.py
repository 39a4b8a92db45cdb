"""Issue 15's validation set: further public rotors' static tests, each held to its own error.

Each rotor is computed as in ``scripts/validate_bemt.py`` (docs/validation.md, sections 7 on:
measured or published geometry, 24 Gauss-Legendre stations, Prandtl tip loss, no swirl, ISA sea
level, default ``BemtOptions``) and compared with the measured static CT, CP at every measured
rpm. The bounds below are the errors measured when the section was written (model / measured - 1,
in %): the mean signed error must stay within MARGIN of it, and the largest |error| may not grow
by more than MARGIN. So a change to the model that moves these rotors by more than 1.5 points,
for better or worse, fails here and the documented numbers must be regenerated with it.

Data and their citations: tests/data/<folder>/SOURCE.md (UIUC Propeller Data Site, Brandt,
Deters, Ananda, Dantsker & Selig; polars as stated there).
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TEST_DATA

from stagedrone_jax.aero.bemt import BemtOptions, hover
from stagedrone_jax.io import polar_files as polar_io
from stagedrone_jax.io.geometry_files import (
    read_apc_pe0,
    read_geometry_file,
    read_uiuc_geometry,
    rotor_from_geometry_file,
)

MARGIN = 1.5  # percentage points

NACA4412 = TEST_DATA / "xflr5_naca4412_ncrit6"
APCSF_10X7 = TEST_DATA / "uiuc_apc_slow_flyer_10x7"
APCE_16X8 = TEST_DATA / "uiuc_apc_electric_16x8"
DA4002 = TEST_DATA / "uiuc_da4002_9x6.75"

#: the rotors: geometry file, radius [m], blades, static file, polar folder, and the errors in %
#: measured for docs/validation.md (mean signed dCT, max |dCT|, mean signed dCP, max |dCP|)
ROTORS = {
    "apcsf_10x7": dict(
        geom=APCSF_10X7 / "apcsf_10x7_geom.txt",
        radius_m=0.127,
        n_blades=2,
        static=APCSF_10X7 / "apcsf_10x7_static_kt0827.txt",
        polar=NACA4412,
        measured=dict(ct_mean=-10.8, ct_max=16.4, cp_mean=-21.8, cp_max=28.3),
    ),
    "apce_16x8": dict(
        geom=APCE_16X8 / "16x8E-PERF.PE0",  # APC's own file (radius and blades checked too)
        radius_m=0.2032,
        n_blades=2,
        static=APCE_16X8 / "apce_16x8_static_2150od.txt",
        polar=NACA4412,
        measured=dict(ct_mean=-6.9, ct_max=14.0, cp_mean=-2.1, cp_max=11.0),
    ),
    # the one rotor here with its own section's polars: issue 15's target (mean |dCT| <= 8 %,
    # mean |dCP| <= 12 %) is not met; these bounds hold today's error, they do not endorse it
    "da4002_9x6.75": dict(
        geom=DA4002 / "da4002_9x6.75_geom_quadbemt.txt",
        radius_m=0.1143,
        n_blades=2,
        static=DA4002 / "da4002_9x6.75_static_quadbemt.txt",
        polar=DA4002 / "sda1075_xfoil_ncrit9",
        measured=dict(ct_mean=-14.3, ct_max=30.4, cp_mean=-13.6, cp_max=19.7),
    ),
}

#: one compiled batch, reused for every rotor with the same station count and polar shape
_hover_batch = jax.jit(jax.vmap(hover, in_axes=(0, None, 0, None, None)))


def _polar(folder):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", polar_io.PolarExtendedWarning)
        return polar_io.load_xfoil_directory(folder)


def _deviations(case):
    rotor = rotor_from_geometry_file(
        case["geom"], radius_m=case["radius_m"], n_blades=case["n_blades"]
    )
    exp = np.loadtxt(case["static"], skiprows=1)
    n = exp.shape[0]
    rotors = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a))), rotor)
    perf = _hover_batch(rotors, _polar(case["polar"]), jnp.asarray(exp[:, 0]), None, BemtOptions())
    dct = 100 * (np.asarray(perf.CT_prop) / exp[:, 1] - 1)
    dcp = 100 * (np.asarray(perf.CP_prop) / exp[:, 2] - 1)
    return perf, dct, dcp


@pytest.mark.slow  # one compile of the batched hover per rotor, about 6 s each on this machine
@pytest.mark.parametrize("name", sorted(ROTORS))
def test_static_rotor_held_to_its_measured_error(name):
    case = ROTORS[name]
    perf, dct, dcp = _deviations(case)
    m = case["measured"]
    # no failure bit at any rpm (bracketed, converged, thrust > 0); notices are allowed
    assert np.all(np.asarray(perf.status) == 0), np.asarray(perf.status)
    assert np.all(np.isfinite(dct)) and np.all(np.isfinite(dcp))
    assert abs(dct.mean() - m["ct_mean"]) <= MARGIN, (name, dct.mean())
    assert abs(dcp.mean() - m["cp_mean"]) <= MARGIN, (name, dcp.mean())
    assert np.max(np.abs(dct)) <= m["ct_max"] + MARGIN, (name, np.abs(dct).max())
    assert np.max(np.abs(dcp)) <= m["cp_max"] + MARGIN, (name, np.abs(dcp).max())


@pytest.mark.parametrize("name", sorted(ROTORS))
def test_validation_data_files_are_what_the_sources_say(name):
    """Cheap checks of the copied files (no model): the geometry reads with the project's reader,
    the static table has rpm rising and coefficients in the range a propeller has."""
    case = ROTORS[name]
    r, c, beta = read_geometry_file(case["geom"])[:3]
    assert r[0] < 0.3 and r[-1] == pytest.approx(1.0, abs=1e-9)
    assert np.all(c > 0) and np.all((beta > 0) & (beta < 60))
    exp = np.loadtxt(case["static"], skiprows=1)
    assert exp.shape[1] == 3 and exp.shape[0] >= 8
    assert np.all(np.diff(exp[:, 0]) > 0)
    assert np.all((exp[:, 1] > 0.02) & (exp[:, 1] < 0.3))
    assert np.all((exp[:, 2] > 0.01) & (exp[:, 2] < 0.2))
    polars = [f for f in case["polar"].iterdir() if f.suffix in (".txt", ".pol")]
    assert len(polars) >= 5


def test_apc_16x8_geometry_is_the_pe0_table():
    """APC's PE0 file read by the project's reader is the 16 in, 2-blade rotor of its RADIUS:
    and BLADES: lines, and the hand conversion to the UIUC format kept beside it
    (``apce_16x8_geom_from_pe0.txt``, r/R = station / radius, c/R = chord / radius, beta =
    twist, 5 decimals; used by scripts/validate_bemt.py) is the same table at every one of its
    38 stations."""
    g = read_apc_pe0(APCE_16X8 / "16x8E-PERF.PE0")
    assert (g.radius_m, g.n_blades, g.r_R.size) == (8.0 * 0.0254, 2, 38)
    assert ROTORS["apce_16x8"]["radius_m"] == pytest.approx(g.radius_m)
    r, c, beta = read_uiuc_geometry(APCE_16X8 / "apce_16x8_geom_from_pe0.txt")
    np.testing.assert_allclose(r, g.r_R, atol=1e-5)
    np.testing.assert_allclose(c, g.chord_R, atol=1e-5)
    np.testing.assert_allclose(beta, g.beta_deg, atol=1e-4)
