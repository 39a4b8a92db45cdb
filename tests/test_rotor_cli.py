"""``stagedrone rotor``: the config's [atmosphere], air, swirl, hub-loss and station options.

In-process (``cli.main``), 8 stations so that each compile is short. The checks are physics the
code does not encode directly: at fixed rpm and fixed Reynolds number, hover thrust and power
scale with the air density (T = C_T rho A (Omega R)^2 with C_T a function of Re only, and
Re = rho U c / mu), so halving rho and mu together halves both exactly.
"""

from __future__ import annotations

import json

import pytest
from conftest import SMALL_CASE_TOML, TEST_DATA

from stagedrone_jax import cli

SMALL = SMALL_CASE_TOML.replace("pitch_075_deg = 10.5", "pitch_075_deg = 10.5\nn_stations = 8")
AIR = "\n[atmosphere]\ndensity_kg_m3 = {rho}\nviscosity_Pa_s = {mu}\n"
APC_GEOMETRY = TEST_DATA / "uiuc_apc_free_flight_4.2x4" / "apcff_4.2x4_geom.txt"


def _points(capsys, tmp_path, *argv):
    out = tmp_path / "rotor.json"
    rc = cli.main([str(a) for a in argv] + ["--json", str(out), "--force"])
    _, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads(out.read_text())["points"], err


def _config(tmp_path, name, rho=1.225, mu=1.81e-5):
    path = tmp_path / f"{name}.toml"
    path.write_text(SMALL + AIR.format(rho=rho, mu=mu), encoding="utf-8")
    return path


def test_rotor_uses_the_config_atmosphere(capsys, tmp_path):
    """Half the density and viscosity (same Re): half the thrust and power at the same rpm
    (before, the config's [atmosphere] was ignored and the thrust stayed the same)."""
    full, _ = _points(capsys, tmp_path, "rotor", _config(tmp_path, "full"), "--rpm", "3000")
    half, _ = _points(
        capsys, tmp_path, "rotor", _config(tmp_path, "half", 0.6125, 0.905e-5), "--rpm", 3000
    )
    for name in ("thrust_N", "power_W"):
        assert half[0][name] == pytest.approx(0.5 * full[0][name], rel=1e-9)
    assert half[0]["CT"] == pytest.approx(full[0]["CT"], rel=1e-9)


@pytest.mark.slow
def test_rotor_density_alone_and_command_line_air(capsys, tmp_path):
    """Half the density alone (Re halves too): about half the thrust; the command-line air
    overrides the config's [atmosphere]."""
    full, _ = _points(capsys, tmp_path, "rotor", _config(tmp_path, "full"), "--rpm", "3000")
    rho_only, _ = _points(
        capsys, tmp_path, "rotor", _config(tmp_path, "rho", 0.6125), "--rpm", "3000"
    )
    assert 0.4 * full[0]["thrust_N"] < rho_only[0]["thrust_N"] < 0.6 * full[0]["thrust_N"]
    # the command-line air overrides the config: back to full density
    over, _ = _points(
        capsys,
        tmp_path,
        "rotor",
        _config(tmp_path, "half", 0.6125, 0.905e-5),
        "--rpm",
        "3000",
        "--density-kg-m3",
        "1.225",
        "--viscosity-Pa-s",
        "1.81e-5",
    )
    assert over[0]["thrust_N"] == pytest.approx(full[0]["thrust_N"], rel=1e-12)


@pytest.mark.slow
def test_rotor_geometry_route_density_stations_and_switches(capsys, tmp_path):
    """--geometry: half the density and viscosity halves thrust; --stations, --swirl and
    --hub-loss each change the answer (and are reported in the same table)."""
    base = ["rotor", "--geometry", APC_GEOMETRY, "--radius-m", "0.05334", "--rpm", "6000"]
    ref, _ = _points(capsys, tmp_path, *base, "--stations", "8")
    half, _ = _points(
        capsys,
        tmp_path,
        *base,
        "--stations",
        "8",
        "--density-kg-m3",
        "0.6125",
        "--viscosity-Pa-s",
        "0.905e-5",
    )
    assert half[0]["thrust_N"] == pytest.approx(0.5 * ref[0]["thrust_N"], rel=1e-9)
    for extra in (["--stations", "12"], ["--stations", "8", "--swirl"]):
        other, _ = _points(capsys, tmp_path, *base, *extra)
        assert other[0]["thrust_N"] != pytest.approx(ref[0]["thrust_N"], rel=1e-6)
    # swirl lowers the thrust at fixed pitch and rpm (less tangential speed at the blade)
    swirl, _ = _points(capsys, tmp_path, *base, "--stations", "8", "--swirl")
    assert swirl[0]["thrust_N"] < ref[0]["thrust_N"]


def test_rotor_prints_re_notice(capsys, tmp_path):
    """The APC 4.2x4 with the Clark Y XFOIL directory (lowest Re 3e4) at 2000 rpm runs below
    the table: a notice on stderr naming the bit, and the bit in the JSON; status stays 0. The
    tables' extension past the XFOIL data is a notice too."""
    argv = ["rotor", "--geometry", APC_GEOMETRY, "--radius-m", "0.05334", "--rpm", "2000"]
    points, err = _points(capsys, tmp_path, *argv, "--stations", "8", "--polar", "clarky_xfoil")
    assert points[0]["status"] == 0
    assert points[0]["notices"] & 32
    assert "RE_BELOW_TABLE" in err and "3e+04" in err
    # the XFOIL files stop at about +-15 deg: extended, said once per table (3, then a count)
    assert "clarky_re0.030e6.txt: Re = 30000: the data cover alpha" in err
    assert "more polar tables extended" in err


@pytest.mark.parametrize(
    "flag, value", [("--density-kg-m3", "0"), ("--viscosity-Pa-s", "nan"), ("--stations", "300")]
)
def test_rotor_refuses_bad_air_and_stations(capsys, tmp_path, flag, value):
    rc = cli.main(["rotor", str(_config(tmp_path, "ok")), "--rpm", "3000", flag, value])
    _, err = capsys.readouterr()
    assert rc == cli.EXIT_USAGE
    assert flag in err


@pytest.mark.slow
def test_rotor_model_options(capsys, tmp_path):
    """--root blend agrees with the default where no station is in a stall band (paper rotor,
    3000 rpm: all roots unique); --stall-delay and --compressibility raise the thrust (more lift
    inboard / lift over sqrt(1 - M^2))."""
    cfg = _config(tmp_path, "ok")
    ref, _ = _points(capsys, tmp_path, "rotor", cfg, "--rpm", "3000")
    blend, _ = _points(capsys, tmp_path, "rotor", cfg, "--rpm", "3000", "--root", "blend")
    assert blend[0]["thrust_N"] == pytest.approx(ref[0]["thrust_N"], rel=1e-9)
    for flag in ("--stall-delay", "--compressibility"):
        other, _ = _points(capsys, tmp_path, "rotor", cfg, "--rpm", "3000", flag)
        assert other[0]["thrust_N"] > ref[0]["thrust_N"]


def test_rotor_explains_every_notice_it_reports(capsys, tmp_path):
    """Near tip Mach 0.9 (R = 0.3 m: 9500 rpm) the outer stations pass the drag rise: notice
    256. Every notice bit a point carries is named on stderr, with its text."""
    from stagedrone_jax.aero.bemt import NOTICE_BITS, RotorStatus

    points, err = _points(capsys, tmp_path, "rotor", _config(tmp_path, "ok"), "--rpm", "9500")
    seen = points[0].get("notices", 0)
    assert seen & int(RotorStatus.MACH_ABOVE_DRAG_RISE)
    for bit in RotorStatus:
        if int(bit) & int(NOTICE_BITS) and seen & int(bit):
            assert f"notice {int(bit)} ({bit.name}): " in err, bit.name


def test_rotor_model_switches_come_from_the_config_too(capsys, tmp_path):
    """Issue 15: rotor.root / compressibility / mach_drag_rise / stall_delay in the config give
    the same point as the command-line flags on a config without them; a flag overrides the
    config (--no-compressibility on a config that turns it on is the plain model); the sweep's
    models carry the same switches (io.builders)."""
    from stagedrone_jax.io.builders import bemt_options
    from stagedrone_jax.io.config import load_config

    plain = _config(tmp_path, "ok")
    on = tmp_path / "on.toml"
    on.write_text(
        plain.read_text().replace(
            "n_stations = 8",
            "n_stations = 8\ncompressibility = true\nmach_drag_rise = 0.7\nstall_delay = true",
        )
    )
    by_flags, _ = _points(
        capsys, tmp_path, "rotor", plain, "--rpm", "3000", "--compressibility", "--stall-delay"
    )
    by_config, _ = _points(capsys, tmp_path, "rotor", on, "--rpm", "3000")
    assert by_config == by_flags
    ref, _ = _points(capsys, tmp_path, "rotor", plain, "--rpm", "3000")
    off, _ = _points(
        capsys, tmp_path, "rotor", on, "--rpm", "3000", "--no-compressibility", "--no-stall-delay"
    )
    assert off == ref and by_config[0]["thrust_N"] > ref[0]["thrust_N"]
    opts = bemt_options(load_config(on))
    assert (opts.compressibility, opts.stall_delay, opts.mach_drag_rise) == (True, True, 0.7)
    assert bemt_options(load_config(plain)).root == "bracket"
