"""Polar readers, Viterna extension and the packaged tables (stagedrone_jax.io.polar_files).

Reference data (copied into stagedrone_jax/data/polars with citations in SOURCE.md):
XFOIL/xflr5 NACA 0012 (n_crit 6) and Clark Y (n_crit 7) polars from pavanandrea/qprop.c (MIT);
the CCBlade.jl NACA 0012 table used for the Ramasamy et al. (ERF 2010) hover rotor.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.components.polar import Polar
from stagedrone_jax.io.polar_files import (
    BUILTIN_POLARS,
    DATA_DIR,
    PolarFileError,
    default_polar,
    load_ccblade_table,
    load_polar,
    read_ccblade_table,
    read_xfoil_polar,
    viterna_extend,
)

XFOIL_NACA = DATA_DIR / "xfoil_naca0012_ncrit6"
XFOIL_CLARKY = DATA_DIR / "xfoil_clarky_ncrit7"
CCBLADE = DATA_DIR / "naca0012_ccblade.txt"
NACA_RE1E5 = XFOIL_NACA / "naca0012_re0.100e6.txt"


def _jit_lookup(polar: Polar):
    """Jitted (cl, cd) for arrays of alpha [rad] and Re (eager lookups are slow to dispatch)."""
    return jax.jit(jax.vmap(lambda a, r: polar(a, r)))


# ---------------------------------------------------------------- readers


def test_read_xfoil_spot_values():
    re, a, cl, cd = read_xfoil_polar(NACA_RE1E5)
    assert re == pytest.approx(1.0e5)
    # raw text: first row " -15.000  -0.7003   0.16546 ...", last row "  15.000   0.7014   0.16564"
    assert (a[0], cl[0], cd[0]) == (-15.0, -0.7003, 0.16546)
    assert (a[-1], cl[-1], cd[-1]) == (15.0, 0.7014, 0.16564)
    # "-14.500  -0.6999   0.15487", then -14.0 is missing (non-converged) in the file
    assert (a[1], cl[1], cd[1]) == (-14.5, -0.6999, 0.15487)
    assert a[2] == -13.5
    assert a.size == cl.size == cd.size == 72 - 11 - 2  # 72 lines: 11 header, 2 blank at end
    re3, a3, _, _ = read_xfoil_polar(XFOIL_CLARKY / "clarky_re0.030e6.txt")
    assert re3 == pytest.approx(3.0e4)
    assert a3[0] == -15.0 and a3[-1] == 14.0


def test_read_xfoil_all_packaged_files_match_file_names():
    files = sorted(XFOIL_NACA.glob("*.txt")) + sorted(XFOIL_CLARKY.glob("*.txt"))
    assert len(files) == 22
    for f in files:
        re, a, cl, cd = read_xfoil_polar(f)
        mantissa = float(f.stem.split("_re")[1].removesuffix("e6"))
        assert re == pytest.approx(mantissa * 1e6)
        assert a.size > 40 and np.all(np.isfinite(cl)) and np.all(cd > 0)


def test_xfoil_line_endings(tmp_path):
    raw = NACA_RE1E5.read_bytes()
    assert b"\r\n" in raw  # the packaged files are CRLF already
    lf = tmp_path / "lf_re0.100e6.txt"
    lf.write_bytes(raw.replace(b"\r\n", b"\n"))
    crlf = tmp_path / "crlf_re0.100e6.txt"
    crlf.write_bytes(raw.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n"))
    ref = read_xfoil_polar(NACA_RE1E5)
    for path in (lf, crlf):
        got = read_xfoil_polar(path)
        assert got[0] == ref[0]
        for x, y in zip(got[1:], ref[1:], strict=True):
            np.testing.assert_array_equal(x, y)


def test_ccblade_crlf(tmp_path):
    crlf = tmp_path / "table.txt"
    crlf.write_bytes(CCBLADE.read_bytes().replace(b"\n", b"\r\n"))
    for x, y in zip(read_ccblade_table(crlf), read_ccblade_table(CCBLADE), strict=True):
        np.testing.assert_array_equal(x, y)


def test_malformed_xfoil_names_file_and_line(tmp_path):
    lines = NACA_RE1E5.read_text().splitlines()
    # line 20 (1-based) is a data row; corrupt it
    assert lines[19].split()[0] == "-10.500"
    lines[19] = " -10.500  -1.00x5   0.03806"
    bad = tmp_path / "broken_re0.100e6.txt"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(PolarFileError, match=r"broken_re0\.100e6\.txt:20:") as info:
        read_xfoil_polar(bad)
    assert isinstance(info.value, ValueError) and info.value.line == 20

    short = tmp_path / "short.txt"
    short.write_text("\n".join(NACA_RE1E5.read_text().splitlines()[:13] + [" 1.0 0.1"]) + "\n")
    with pytest.raises(PolarFileError, match=r"short\.txt:14:"):
        read_xfoil_polar(short)

    no_header = tmp_path / "junk.txt"
    no_header.write_text("just some text\n1 2 3\n")
    with pytest.raises(PolarFileError, match="junk.txt"):
        read_xfoil_polar(no_header)


def test_malformed_ccblade_names_file_and_line(tmp_path):
    lines = CCBLADE.read_text().splitlines()
    lines[9] = "1.0 abc 0.01 0.0"
    bad = tmp_path / "bad_table.txt"
    bad.write_text("\n".join(lines))
    with pytest.raises(PolarFileError, match=r"bad_table\.txt:10:"):
        read_ccblade_table(bad)


def test_read_ccblade_spot_values():
    re, a, cl, cd = read_ccblade_table(CCBLADE)
    assert re == 0.0
    assert (a[0], cl[0], cd[0]) == (-180.0, 0.0, 0.001)
    assert a[1] == pytest.approx(-178.73214285714283)
    assert cl[1] == pytest.approx(0.0625186574158734)
    assert (a[-1], cl[-1], cd[-1]) == (180.0, 0.0, 0.001)
    assert a.size == 226
    p = load_ccblade_table(CCBLADE, cd_offset=0.014)
    base = load_ccblade_table(CCBLADE)
    np.testing.assert_allclose(p.cd - base.cd, 0.014)
    k = int(np.argmin(np.abs(a - (-10.0))))
    cl_k, cd_k = _jit_lookup(base)(jnp.deg2rad(a[k : k + 1]), jnp.array([1e5]))
    assert float(cl_k[0]) == pytest.approx(cl[k], abs=2e-3)
    assert float(cd_k[0]) == pytest.approx(cd[k], rel=1e-2)


# ---------------------------------------------------------------- Viterna


def test_viterna_spans_circle_and_is_continuous():
    _, a, cl, cd = read_xfoil_polar(NACA_RE1E5)
    a_f, cl_f, cd_f = viterna_extend(a, cl, cd, step_deg=0.05)
    assert a_f[0] == -180.0 and a_f[-1] == 180.0
    assert np.all(np.diff(a_f) > 0)
    assert cl_f[0] == pytest.approx(cl_f[-1], abs=1e-12)
    assert cd_f[0] == pytest.approx(cd_f[-1], abs=1e-12)
    # input points are kept
    inside = (a_f >= a.min()) & (a_f <= a.max())
    np.testing.assert_array_equal(a_f[inside], a)
    np.testing.assert_array_equal(cl_f[inside], cl)
    # every step touching the extension (the joins at +-15 deg included) is small: no jumps at
    # the joins, +-90, +-(180 - 15) deg or +-180 deg
    out = ~inside
    d_cl = np.abs(np.diff(cl_f))
    d_cd = np.abs(np.diff(cd_f))
    steps = out[:-1] | out[1:]
    assert d_cl[steps].max() < 0.01 and d_cd[steps].max() < 0.01
    # cd_max at +-90 deg and cl ~ 0 there
    for a90 in (-90.0, 90.0):
        k = int(np.argmin(np.abs(a_f - a90)))
        assert cd_f[k] == pytest.approx(1.29, abs=1e-3)
        assert abs(cl_f[k]) < 0.01
    assert np.all(cd_f > 0)


def test_viterna_irregular_unsorted_duplicates():
    a = np.array([10.0, -5.0, 0.0, 5.0, 5.0, np.nan, -10.0, 2.5])
    cl = 0.1 * np.nan_to_num(a)
    cl[4] = 0.6  # duplicate alpha 5 -> averaged with 0.5
    cd = 0.01 + 1e-4 * np.nan_to_num(a) ** 2
    a_f, cl_f, cd_f = viterna_extend(a, cl, cd, aspect_ratio=5.0)
    assert np.all(np.diff(a_f) > 0)
    assert cl_f[a_f == 5.0] == pytest.approx(0.55)
    assert np.max(cd_f) == pytest.approx(1.11 + 0.018 * 5.0, abs=1e-3)
    Polar.from_samples(a_f, [1e5], cl_f, cd_f)  # accepted as a full-circle sample set
    with pytest.raises(ValueError):
        viterna_extend([0.0, 5.0], [0.0, 0.5], [0.01, 0.01])  # no negative side


def test_viterna_cambered_negative_side_continuous():
    _, a, cl, cd = read_xfoil_polar(XFOIL_CLARKY / "clarky_re0.200e6.txt")
    a_f, cl_f, cd_f = viterna_extend(a, cl, cd, step_deg=0.05)
    k0 = int(np.nonzero(a_f == a.min())[0][0])
    assert abs(cl_f[k0 - 1] - cl_f[k0]) < 0.01 and abs(cd_f[k0 - 1] - cd_f[k0]) < 0.01
    assert np.abs(np.diff(cl_f[:k0])).max() < 0.01


# ---------------------------------------------------------------- built polars


@pytest.mark.parametrize(
    ("spec", "folder"), [("naca0012_xfoil", XFOIL_NACA), ("clarky_xfoil", XFOIL_CLARKY)]
)
def test_directory_polar_reproduces_xfoil_points(spec, folder):
    polar = load_polar(spec)
    assert polar.re_range[0] == pytest.approx(3e4)
    data = [read_xfoil_polar(f) for f in sorted(folder.glob("*.txt"))]
    a_all = np.concatenate([d[1] for d in data])
    re_all = np.concatenate([np.full(d[1].size, d[0]) for d in data])
    cl_all, cd_all = (np.asarray(x) for x in _jit_lookup(polar)(jnp.deg2rad(a_all), re_all))
    for re, _, cl, cd in data:
        sel = re_all == re
        c_l, c_d = cl_all[sel], cd_all[sel]
        f = f"Re {re:g}"
        err_cl = np.abs(c_l - cl)
        err_cd = np.abs(c_d / cd - 1.0)
        assert err_cl.max() < 0.05, f
        assert np.median(err_cl) < 0.005, f
        assert err_cd.max() < 0.10, f
        assert np.median(err_cd) < 0.01, f


def test_load_polar_specs(tmp_path):
    for name in BUILTIN_POLARS:
        assert isinstance(load_polar(name), Polar)
    assert load_polar("naca0012") is default_polar()
    single = load_polar(NACA_RE1E5)  # single XFOIL file
    assert single.n_re == 1 and single.n_alpha == 720
    table = load_polar(str(CCBLADE))
    np.testing.assert_allclose(table.cl, load_polar("naca0012_ccblade").cl)
    assert load_polar(XFOIL_CLARKY).n_re == 19
    with pytest.raises(ValueError, match="naca0012_ccblade"):
        load_polar("naca9999")
    with pytest.raises(ValueError, match="clarky_xfoil"):
        load_polar(str(tmp_path / "missing.txt"))


def test_default_polar_lift_slope_re1e6():
    p = default_polar()
    cl_a = jax.jit(jax.grad(lambda a: p(a, 1.0e6)[0]))
    slope_per_deg = float(cl_a(0.0)) * np.pi / 180.0
    thin = 2.0 * np.pi * np.pi / 180.0  # 0.1097 / deg
    assert slope_per_deg == pytest.approx(thin, rel=0.10)
    secant = float(_jit_lookup(p)(jnp.deg2rad(jnp.array([4.0])), jnp.array([1e6]))[0][0]) / 4.0
    assert secant == pytest.approx(thin, rel=0.10)


def test_default_polar_cd0_vs_xfoil():
    """NeuralFoil (n_crit 9) vs XFOIL (n_crit 6) NACA 0012 minimum drag; see docs/polars.md."""
    look = _jit_lookup(default_polar())
    for f, re in [("0.100", 1e5), ("0.300", 3e5), ("1.000", 1e6)]:
        _, a, _, cd = read_xfoil_polar(XFOIL_NACA / f"naca0012_re{f}e6.txt")
        cd_xfoil = float(cd[a == 0.0][0])
        cd_nf = float(look(jnp.zeros(1), jnp.array([re]))[1][0])
        print(f"Re {re:.0e}: cd(0) NeuralFoil table {cd_nf:.5f}, XFOIL {cd_xfoil:.5f}")
        assert 0.5 < cd_nf / cd_xfoil < 2.0


def test_default_polar_symmetric_and_positive():
    p = default_polar()
    a = jnp.linspace(-jnp.pi, jnp.pi, 721)
    cl, cd = _jit_lookup(p)(a, jnp.full_like(a, 2e5))
    np.testing.assert_allclose(cl, -cl[::-1], atol=1e-6)
    assert float(cd.min()) > 0.0
    assert float(cd.max()) == pytest.approx(1.29, abs=0.02)


@pytest.mark.parametrize("spec", ["naca0012", "naca0012_xfoil", "naca0012_ccblade"])
def test_lookup_and_gradient_finite(spec):
    p = load_polar(spec)
    alpha = jnp.linspace(-jnp.pi, jnp.pi, 721)
    re = jnp.geomspace(1e2, 1e8, 13)
    aa, rr = (x.ravel() for x in jnp.meshgrid(alpha, re))

    @jax.jit
    def f(a, r):
        cl, cd = p(a, r)
        g_cl, g_cd = jax.grad(lambda x: p(x, r)[0])(a), jax.grad(lambda x: p(x, r)[1])(a)
        return cl, cd, g_cl, g_cd

    for x in jax.vmap(f)(aa, rr):
        assert bool(jnp.all(jnp.isfinite(x)))
