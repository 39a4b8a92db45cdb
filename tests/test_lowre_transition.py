"""Issue 15's low-Reynolds treatment: the section polar's transition criterion n_crit.

docs/lowre_transition.md (``scripts/lowre_transition_study.py``) analyses each validation rotor's
section with NeuralFoil at n_crit 1..9 and chooses n_crit = 2 from the rpm trend of the thrust
error of three UIUC static tests. These tests hold what that study rests on against data we did
not write: the SDA1075 coordinates (Deters, Ananda & Selig 2014, Table 4) analysed by NeuralFoil
at XFOIL's e^9 value reproduce the XFOIL polars published with the DA4002 (QuadBEMT's), and the
DA4002's measured static thrust and power (UIUC Propeller Data Site) at the chosen n_crit.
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
from stagedrone_jax.io.geometry_files import rotor_from_geometry_file

DA4002 = TEST_DATA / "uiuc_da4002_9x6.75"
CHOSEN_N_CRIT = 2  # docs/lowre_transition.md


def _table(n_crit):
    return polar_io.load_polar_csv(DA4002 / f"sda1075_neuralfoil_ncrit{n_crit}.csv")


def test_sda1075_coordinates_are_a_closed_selig_section():
    """The copied coordinates: Selig order (upper surface from the trailing edge to the leading
    edge, then the lower surface back), unit chord, upper above lower along the chord."""
    xy = np.loadtxt(DA4002 / "sda1075_coordinates.dat", skiprows=1)
    assert xy.shape == (61, 2)
    i = int(np.argmin(xy[:, 0]))
    upper, lower = xy[: i + 1][::-1], xy[i:]
    assert xy[0, 0] == pytest.approx(1.0, abs=1e-3) and xy[-1, 0] == pytest.approx(1.0, abs=1e-3)
    assert xy[i, 0] == pytest.approx(0.0, abs=1e-3)
    assert np.all(np.diff(upper[:, 0]) > 0) and np.all(np.diff(lower[:, 0]) > 0)
    x = np.linspace(0.02, 0.98, 49)
    assert np.all(np.interp(x, upper[:, 0], upper[:, 1]) > np.interp(x, lower[:, 0], lower[:, 1]))


@pytest.mark.parametrize(
    "re_name, re", [("50k", 5e4), ("100k", 1e5), ("250k", 2.5e5), ("500k", 5e5)]
)
def test_neuralfoil_at_ncrit9_reproduces_the_published_xfoil_polars(re_name, re):
    """Above the laminar-bubble range (Re >= 5e4), alpha 0..8 deg: the n_crit 9 table, read as the
    BEMT reads it, agrees with XFOIL 6.99's polars of the same section at the same n_crit within
    0.04 in cl and 10 % in cd. A wrong section, a wrong n_crit or a broken table reader fails."""
    _, alpha_deg, cl_x, cd_x = polar_io.read_xfoil_polar(
        DA4002 / "sda1075_xfoil_ncrit9" / f"SDA1075_{re_name}_494p.pol"
    )
    keep = (alpha_deg >= 0.0) & (alpha_deg <= 8.0)
    cl, cd = _table(9)(jnp.deg2rad(jnp.asarray(alpha_deg[keep])), re)
    np.testing.assert_allclose(np.asarray(cl), cl_x[keep], atol=0.04)
    np.testing.assert_allclose(np.asarray(cd), cd_x[keep], rtol=0.10)


def test_lower_ncrit_removes_the_low_reynolds_lift_collapse():
    """At Re 2e4, alpha 6 deg the e^9 table has lost most of its lift (XFOIL's published polar:
    cl 0.31 against 0.86 at Re 1e5); at the chosen n_crit the loss is mostly gone. This is the
    mechanism the study relies on, read from the tables the BEMT uses."""
    a = jnp.deg2rad(6.0)
    cl9_low = float(_table(9)(a, 2e4)[0])
    cl9_high = float(_table(9)(a, 1e5)[0])
    cl_low = float(_table(CHOSEN_N_CRIT)(a, 2e4)[0])
    _, alpha_deg, cl_x, _ = polar_io.read_xfoil_polar(
        DA4002 / "sda1075_xfoil_ncrit9" / "SDA1075_20k_494p.pol"
    )
    order = np.argsort(alpha_deg)  # the file is not in alpha order
    cl_x6 = float(np.interp(6.0, alpha_deg[order], cl_x[order]))
    assert cl9_low == pytest.approx(cl_x6, abs=0.05)
    assert cl9_low < 0.5 * cl9_high
    assert cl_low > 0.8 * cl9_high


_hover_batch = jax.jit(jax.vmap(hover, in_axes=(0, None, 0, None, None)))


def _errors(n_crit):
    rotor = rotor_from_geometry_file(
        DA4002 / "da4002_9x6.75_geom_quadbemt.txt", radius_m=0.1143, n_blades=2
    )
    exp = np.loadtxt(DA4002 / "da4002_9x6.75_static_quadbemt.txt", skiprows=1)
    n = exp.shape[0]
    rotors = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a))), rotor)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", polar_io.PolarExtendedWarning)
        polar = _table(n_crit)
    perf = _hover_batch(rotors, polar, jnp.asarray(exp[:, 0]), None, BemtOptions())
    assert np.all(np.asarray(perf.status) == 0), np.asarray(perf.status)
    dct = 100 * (np.asarray(perf.CT_prop) / exp[:, 1] - 1)
    dcp = 100 * (np.asarray(perf.CP_prop) / exp[:, 2] - 1)
    x = np.log10(exp[:, 0])
    trend = np.polyfit(x, dct, 1)[0] * (x.max() - x.min())
    return dct, dcp, trend


@pytest.mark.slow  # one compile of the batched hover (about 6 s on this machine), two runs
def test_da4002_at_the_chosen_ncrit_against_its_static_test():
    """The DA4002 with its own section at n_crit 9 and at the chosen n_crit, against UIUC's
    measured static CT and CP. At e^9 the thrust error changes by about 35 points across the
    rpm range (the low-Re lift collapse the blade does not show); at the chosen n_crit the trend
    is under 10 points and the mean |dCT| meets issue 15's 8 %. The power is not met: mean dCP
    is held at the study's -21.6 % within 1.5 points, so a change that moves it fails here and
    docs/lowre_transition.md must be regenerated with it."""
    dct9, _, trend9 = _errors(9)
    dct, dcp, trend = _errors(CHOSEN_N_CRIT)
    assert trend9 > 25.0, trend9
    assert abs(trend) < 10.0, trend
    assert np.mean(np.abs(dct)) <= 8.0, np.mean(np.abs(dct))
    assert np.mean(np.abs(dct)) < 0.5 * np.mean(np.abs(dct9))
    assert abs(np.mean(dcp) - (-21.6)) <= 1.5, np.mean(dcp)
