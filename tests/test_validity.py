"""Impossible inputs are errors, not results: each case of the "input edge" issue is refused
with a message naming the file / line / column or the argument / field, the value and what is
allowed.

Command-line cases run ``cli.main([...])`` in-process (exit code 2, the message on stderr, no
traceback); API cases check the ValueError of a value known now and, where a public function
takes a traced value, the run-time error of the compiled code. Two hypothesis tests feed the
polar CSV and blade geometry readers garbage and extreme numbers: nothing but the reader's own
error may come out, and what is accepted is physical.
"""

from __future__ import annotations

import json
import math
import pathlib
import tempfile
import tomllib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SMALL_CASE_TOML as SMALL
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stagedrone_jax import cli
from stagedrone_jax.aero.bemt import hover
from stagedrone_jax.aero.powercurve import PowerCurve, power_curve
from stagedrone_jax.analyses import uncertainty
from stagedrone_jax.analyses.case import evaluate_sweep
from stagedrone_jax.analyses.design_sweep import sweep_design
from stagedrone_jax.analyses.sharding import sharded_sweep
from stagedrone_jax.components.motor import EfficiencyTable
from stagedrone_jax.components.pack import PackMassModel, paper_pack_model
from stagedrone_jax.components.polar import Polar
from stagedrone_jax.components.rotor import parametric_rotor
from stagedrone_jax.io.builders import build_models
from stagedrone_jax.io.config import parse_config
from stagedrone_jax.io.geometry_files import (
    GeometryFileError,
    read_uiuc_geometry,
    rotor_from_uiuc_file,
)
from stagedrone_jax.io.pack_files import load_models
from stagedrone_jax.io.polar_files import PolarFileError, load_polar, load_polar_csv
from stagedrone_jax.system.staging import SweepResult, best_index, run_stages, sweep_target
from stagedrone_jax.system.vehicle import Propulsion, Vehicle

#: how the run-time check of a compiled call (equinox.error_if under jax.jit) reaches the caller:
#: jaxlib reports the failed host callback as a JaxRuntimeError or, for a call it runs
#: synchronously, as a ValueError; either way the message carries the check's text
RUNTIME_CHECK = (jax.errors.JaxRuntimeError, ValueError)

GEOMETRY = "r/R c/R beta\n0.15 0.20 38.0\n0.40 0.18 30.0\n0.70 0.15 20.0\n1.00 0.10 12.0\n"


def _run(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _refused(rc, err, *needles):
    assert rc == 2, err
    assert "Traceback" not in err
    assert "error:" in err
    for needle in needles:
        assert needle in err, (needle, err)


def _write(path: pathlib.Path, text: str) -> pathlib.Path:
    path.write_text(text, encoding="utf-8")
    return path


def _polar_csv_rows(cd_at=None, cd_value=None):
    """Full-circle rows of a valid single-Re project CSV (alpha every 10 deg)."""
    rows = []
    for k, a in enumerate(range(-180, 181, 10)):
        cl = 0.8 * math.sin(math.radians(2 * a))
        cd = 0.01 + 1.2 * math.sin(math.radians(a)) ** 2
        if k == cd_at:
            cd = cd_value
        rows.append(f"100000,{a},{cl:.6f},{cd:.6f}")
    return rows


def _polar_csv(path, rows):
    return _write(path, "# test polar\nre,alpha_deg,cl,cd\n" + "\n".join(rows) + "\n")


def _rotor_cmd(tmp_path, polar_path, *extra):
    geo = _write(tmp_path / "blade.txt", GEOMETRY)
    return ("rotor", "--geometry", geo, "--radius-m", "0.1", "--polar", polar_path, *extra)


# ---- pack models ---------------------------------------------------------------------------


def _pack_json(path, **fields):
    model = {
        "cells": 6,
        "a_kg_per_mAh2": 7e-10,
        "b_kg_per_mAh": 1.4e-4,
        "c_kg": 0.033,
        "cell_voltage_V": 3.7,
        "capacity_range_mAh": [1800.0, 30000.0],
        "residual_std_kg": 0.05,
        "r2": 0.99,
    }
    model.update(fields)
    doc = {"format": "stagedrone_jax.battery.PackMassModel", "version": 1, "models": {"6": model}}
    # allow_nan: a hand-edited file may hold the non-standard NaN token
    return _write(path, json.dumps(doc, allow_nan=True))


def _sweep_with_pack(tmp_path, capsys, pack_path):
    cfg = _write(
        tmp_path / "c.toml",
        SMALL.replace("cells = 6\n", f'cells = 6\nmodel = "{pack_path.name}"\n'),
    )
    return _run(capsys, "sweep", cfg, "--out", tmp_path / "out")


def test_pack_json_with_negative_constant_term_is_refused(tmp_path, capsys):
    rc, _, err = _sweep_with_pack(tmp_path, capsys, _pack_json(tmp_path / "p.json", c_kg=-0.5))
    _refused(rc, err, "battery.model", "p.json", "model '6'", "c_kg = -0.5", ">= 0")
    assert not (tmp_path / "out" / "sweep.json").exists()


@pytest.mark.parametrize(
    "fields, needle",
    [
        ({"b_kg_per_mAh": -1e-4}, "b_kg_per_mAh = -0.0001: the linear term must be > 0"),
        ({"a_kg_per_mAh2": -1e-8}, "the mass must increase with capacity"),  # falls by 30000
        ({"a_kg_per_mAh2": -1e-12, "capacity_range_mAh": [0, None]}, "must increase"),  # unbounded
    ],
)
def test_pack_json_of_a_mass_not_increasing_with_capacity_is_refused(
    tmp_path, capsys, fields, needle
):
    rc, _, err = _sweep_with_pack(tmp_path, capsys, _pack_json(tmp_path / "p.json", **fields))
    _refused(rc, err, "battery.model", "p.json", needle)


def test_pack_model_with_negative_constant_term_is_refused_by_the_api():
    bad = eqx.tree_at(lambda p: p.c_kg, paper_pack_model(6), jnp.asarray(-0.5))
    prop = Propulsion(curve=_flat_curve(), motor=EfficiencyTable.constant(0.8), pack=bad)
    veh = Vehicle(jnp.asarray(7.0), jnp.asarray(5.0), jnp.asarray(4.0))
    with pytest.raises(ValueError, match=r"c_kg = -0\.5: .*>= 0"):
        sweep_target(1.0, veh, prop, 4)


def test_pack_json_with_nan_coefficient_is_refused(tmp_path, capsys):
    path = _pack_json(tmp_path / "p.json", b_kg_per_mAh=math.nan)
    with pytest.raises(ValueError, match=r"p\.json: model '6': b_kg_per_mAh = nan: must be finite"):
        load_models(path)
    rc, _, err = _sweep_with_pack(tmp_path, capsys, path)
    _refused(rc, err, "p.json", "b_kg_per_mAh = nan", "finite")
    with pytest.raises(ValueError, match="PackMassModel: b_kg_per_mAh = nan: must be finite"):
        PackMassModel(7e-10, math.nan, 0.033, 3.7, (0.0, 1e4), 0.05, 0.99, cells=6)


@pytest.mark.parametrize(
    "fields, needle",
    [
        ({"capacity_range_mAh": [1800.0, 30000.0, 5.0]}, "expected [low, high]"),
        ({"a_kg_per_mAh2": [7e-10, 1e-9]}, "a_kg_per_mAh2 = [7e-10, 1e-09]: expected a number"),
        ({"capacity_range_mAh": [3000.0, 1000.0]}, ">= the low end 3000"),
    ],
)
def test_pack_json_of_wrong_shape_is_refused(tmp_path, capsys, fields, needle):
    path = _pack_json(tmp_path / "p.json", **fields)
    with pytest.raises(ValueError, match="p.json: model '6'") as info:
        load_models(path)
    assert needle in str(info.value)
    rc, _, err = _sweep_with_pack(tmp_path, capsys, path)
    _refused(rc, err, "battery.model", needle)


def test_pack_json_models_not_an_object_is_refused(tmp_path):
    path = _write(
        tmp_path / "p.json",
        json.dumps({"format": "stagedrone_jax.battery.PackMassModel", "models": [1]}),
    )
    with pytest.raises(ValueError, match="'models' must be an object"):
        load_models(path)


# ---- polars --------------------------------------------------------------------------------


def test_polar_file_with_negative_drag_is_refused(tmp_path, capsys):
    polar = _polar_csv(tmp_path / "foil.csv", _polar_csv_rows(cd_at=18, cd_value=-0.02))
    with pytest.raises(PolarFileError, match=r"foil\.csv:21: column 'cd' = -0\.02: .*0 <= cd"):
        load_polar(polar)
    rc, _, err = _run(capsys, *_rotor_cmd(tmp_path, polar, "--rpm", "3000"))
    _refused(rc, err, "foil.csv:21", "column 'cd' = -0.02", "negative drag")


def test_polar_with_negative_drag_is_refused_by_the_api():
    a = np.linspace(-180.0, 180.0, 37)
    cd = np.full_like(a, -0.01)  # negative drag: figure of merit above 1
    with pytest.raises(ValueError, match=r"Polar: cd = -0\.01 .*>= 0"):
        Polar.from_samples(a, [1e5], 0.5 * np.sin(np.radians(2 * a)), cd)


def test_polar_file_with_header_only_is_refused(tmp_path, capsys):
    polar = _write(tmp_path / "empty.csv", "# nothing\nre,alpha_deg,cl,cd\n")
    rc, _, err = _run(capsys, *_rotor_cmd(tmp_path, polar, "--rpm", "3000"))
    _refused(rc, err, "empty.csv:2", "no data rows")


def test_polar_file_of_nan_values_is_refused(tmp_path, capsys):
    polar = _polar_csv(tmp_path / "nan.csv", ["nan,nan,nan,nan"] * 5)
    rc, _, err = _run(capsys, *_rotor_cmd(tmp_path, polar, "--rpm", "3000"))
    _refused(rc, err, "nan.csv:3", "column 'alpha_deg' = nan", "finite")


@pytest.mark.parametrize(
    "row, needle",
    [
        ("100000,0,1e308,0.01", "column 'cl' = 1e+308: must be finite, |cl| <= 10"),
        ("100000,0,0.1,1e308", "column 'cd' = 1e+308"),
        (
            "1e308,0,0.1,0.01",
            "column 're' = 1e+308: Reynolds number must be finite, 0 < Re <= 1e+09",
        ),
        ("100000,1e308,0.1,0.01", "column 'alpha_deg' = 1e+308: must be finite, within -180..180"),
    ],
)
def test_polar_file_with_extreme_values_is_refused(tmp_path, capsys, row, needle):
    rows = _polar_csv_rows()
    rows.insert(3, row)
    polar = _polar_csv(tmp_path / "huge.csv", rows)
    rc, _, err = _run(capsys, *_rotor_cmd(tmp_path, polar, "--rpm", "3000"))
    _refused(rc, err, "huge.csv:6", needle)


def test_polar_file_short_of_the_full_circle_is_refused(tmp_path):
    polar = _polar_csv(
        tmp_path / "part.csv", [r for r in _polar_csv_rows() if "100000,-1" not in r]
    )
    with pytest.raises(PolarFileError, match=r"part\.csv: Re = 100000: alpha_deg spans"):
        load_polar_csv(polar)


# ---- blade geometry ------------------------------------------------------------------------


@pytest.mark.parametrize("chord", ["-0.1", "nan", "0"])
def test_geometry_with_bad_chord_names_the_chord_column(tmp_path, capsys, chord):
    geo = _write(tmp_path / "g.txt", GEOMETRY.replace("0.40 0.18", f"0.40 {chord}"))
    rc, _, err = _run(capsys, "rotor", "--geometry", geo, "--radius-m", "0.1", "--rpm", "3000")
    _refused(rc, err, "g.txt, line 3", f"column c/R = {float(chord):g}", "0 < c/R <= 1")
    assert "r/R =" not in err  # the chord, not the radius column, is named
    with pytest.raises(GeometryFileError, match="column c/R"):
        read_uiuc_geometry(geo)


# ---- the rotor command ---------------------------------------------------------------------


def test_rotor_rpm_beyond_tip_mach_1_is_refused(tmp_path, capsys):
    geo = _write(tmp_path / "g.txt", GEOMETRY)
    argv = ["rotor", "--geometry", geo, "--radius-m", "0.1", "--rpm", "3000,1e9"]
    rc, out, err = _run(capsys, *argv)
    _refused(rc, err, "--rpm 1e+09", "tip Mach", "allowed: tip Mach", "< 1", "speed of sound 340.3")
    assert out == ""


def test_rotor_thrust_beyond_tip_mach_1_is_refused(tmp_path, capsys):
    geo = _write(tmp_path / "g.txt", GEOMETRY)
    argv = ["rotor", "--geometry", geo, "--radius-m", "0.1", "--thrust-N", "1e9"]
    rc, out, err = _run(capsys, *argv)
    _refused(rc, err, "--thrust-N 1e+09", "tip Mach", "N at tip Mach 1")
    assert "rotor:" not in out  # no table of results


def test_rotor_with_zero_blades_is_refused(tmp_path, capsys):
    geo = _write(tmp_path / "g.txt", GEOMETRY)
    rc, _, err = _run(
        capsys, "rotor", "--geometry", geo, "--radius-m", "0.1", "--blades", "0", "--rpm", "3000"
    )
    _refused(rc, err, "--blades", "whole number >= 1", "got 0")
    with pytest.raises(ValueError, match="n_blades = 0: must be a whole number >= 1"):
        rotor_from_uiuc_file(geo, radius_m=0.1, n_blades=0)


def test_rotor_with_nan_collective_is_refused(tmp_path, capsys):
    geo = _write(tmp_path / "g.txt", GEOMETRY)
    argv = ["rotor", "--geometry", geo, "--radius-m", "0.1", "--rpm", "3000"]
    rc, out, err = _run(capsys, *argv, "--collective-deg", "nan")
    _refused(rc, err, "--collective-deg nan", "finite")
    assert out == ""


# ---- the Python API ------------------------------------------------------------------------


def _flat_curve(radius_m=0.3) -> PowerCurve:
    """A power curve of P = 100 W, 3000 rpm over 1..1000 N (no BEMT: cheap to build)."""
    coef = lambda c0: jnp.zeros(11).at[0].set(c0)  # noqa: E731
    return PowerCurve(
        log_thrust_lo=jnp.log(1.0),
        log_thrust_hi=jnp.log(1000.0),
        coef_log_power=coef(jnp.log(100.0)),
        coef_log_rpm=coef(jnp.log(3000.0)),
        radius_m=jnp.asarray(radius_m),
        density_kg_m3=jnp.asarray(1.225),
        solidity=jnp.asarray(0.07),
        status=jnp.asarray(0, jnp.int32),
    )


def _vehicle_prop():
    veh = Vehicle(jnp.asarray(7.0), jnp.asarray(5.0), jnp.asarray(4.0))
    prop = Propulsion(_flat_curve(), EfficiencyTable.constant(0.8), paper_pack_model(6))
    return veh, prop


@pytest.mark.parametrize("endurance_h", [math.nan, -0.5, math.inf])
def test_sweep_target_refuses_impossible_endurance(endurance_h):
    veh, prop = _vehicle_prop()
    with pytest.raises(ValueError, match=r"endurance_h = (nan|-0\.5|inf): must be finite and >= 0"):
        sweep_target(endurance_h, veh, prop, 4)


def test_sweep_target_refuses_nan_endurance_inside_jit():
    veh, prop = _vehicle_prop()
    run = jax.jit(lambda e: sweep_target(e, veh, prop, 2).total_battery_mass_kg)
    assert np.all(np.isfinite(run(1.0)))  # a valid endurance runs
    with pytest.raises(RUNTIME_CHECK, match="endurance_h: must be finite and >= 0"):
        jax.block_until_ready(run(math.nan))


def test_run_stages_refuses_impossible_durations():
    veh, prop = _vehicle_prop()
    active = np.array([True, True, False])
    with pytest.raises(ValueError, match=r"durations_h = nan \(at index 1\)"):
        run_stages(np.array([0.5, math.nan, 0.0]), active, veh, prop)
    with pytest.raises(ValueError, match=r"durations_h = -0\.5 \(at index 0\)"):
        run_stages(np.array([-0.5, 0.5, 0.0]), active, veh, prop)
    # inside jit the same check runs in the compiled code; an inactive stage's duration is
    # ignored, so it is not checked
    run = jax.jit(lambda d: run_stages(d, active, veh, prop, details=False)[1])
    assert np.isfinite(float(run(np.array([0.5, 0.5, math.nan]))))
    with pytest.raises(RUNTIME_CHECK, match="every active stage needs a finite"):
        jax.block_until_ready(run(np.array([0.5, math.nan, 0.0])))


def test_hover_refuses_negative_rpm_and_radius():
    rotor = parametric_rotor(0.3, 0.07, 25.0, 10.5, n_stations=6)
    polar = Polar.thin_airfoil(cd0=0.01)
    with pytest.raises(ValueError, match=r"rpm = -3000: must be finite and >= 0"):
        hover(rotor, polar, -3000.0)
    with pytest.raises(ValueError, match=r"Rotor: radius_m = -0\.3: must be finite and > 0"):
        parametric_rotor(-0.3, 0.07, 25.0, 10.5, n_stations=6)
    flipped = eqx.tree_at(lambda r: r.radius_m, rotor, jnp.asarray(-0.3))
    with pytest.raises(ValueError, match=r"radius_m = -0\.3: must be finite and > 0"):
        hover(flipped, polar, 3000.0)
    run = jax.jit(lambda n: hover(rotor, polar, n).power_W)
    assert float(run(3000.0)) > 0
    with pytest.raises(RUNTIME_CHECK, match="rpm: must be finite and >= 0"):
        jax.block_until_ready(run(-3000.0))


def test_power_curve_refuses_reversed_thrust_bounds():
    rotor = parametric_rotor(0.3, 0.07, 25.0, 10.5, n_stations=6)
    with pytest.raises(ValueError, match=r"thrust_lo_N = 20 N > thrust_hi_N = 5 N: .*reversed"):
        power_curve(rotor, Polar.thin_airfoil(cd0=0.01), 20.0, 5.0)
    with pytest.raises(ValueError, match=r"thrust_lo_N = -1: must be finite, > 0"):
        power_curve(rotor, Polar.thin_airfoil(cd0=0.01), -1.0, 5.0)


@pytest.fixture(scope="module")
def models():
    return build_models(parse_config(tomllib.loads(SMALL), source="validity.toml"))


def _mode_calls(models):
    ones = jnp.ones(2)
    sweep = SweepResult(jnp.arange(1, 3), ones, ones, jnp.zeros(2, jnp.int32))
    design = None
    return {
        "evaluate_sweep": lambda m: evaluate_sweep(
            models, 1.0, np.asarray([1]), mode=m, max_stages=8
        ),
        "best_index": lambda m: best_index(sweep, m),
        "sweep_design": lambda m: sweep_design(models, design, None, 1.0, mode=m, max_stages=2),
        "sharded_sweep": lambda m: sharded_sweep(models, design, None, 1.0, mode=m, max_stages=2),
        "monte_carlo": lambda m: uncertainty.monte_carlo(
            models, mode=m, target_h=1.0, max_stages=2, n_samples=2
        ),
        "monte_carlo_arrays": lambda m: uncertainty.monte_carlo_arrays(
            models, None, 1.0, jnp.arange(1, 3), mode=m, max_stages=2
        ),
        "summarize_monte_carlo": lambda m: uncertainty.summarize_monte_carlo(
            np.ones((2, 2)), np.zeros((2, 2)), [1, 2], m, None
        ),
        "elasticity_function": lambda m: uncertainty.elasticity_function(
            models, None, None, mode=m, target_h=1.0, n_stages=2
        ),
    }


@pytest.mark.parametrize(
    "name",
    [
        "evaluate_sweep",
        "best_index",
        "sweep_design",
        "sharded_sweep",
        "monte_carlo",
        "monte_carlo_arrays",
        "summarize_monte_carlo",
        "elasticity_function",
    ],
)
def test_misspelt_mode_is_refused(models, name):
    call = _mode_calls(models)[name]
    with pytest.raises(ValueError, match="mode = 'tagret': allowed 'target' or 'max_endurance'"):
        call("tagret")


@pytest.mark.parametrize("counts", [[0], [1, 9], [-1], [1.5]])
def test_evaluate_sweep_refuses_plot_counts_outside_the_sweep(models, counts):
    with pytest.raises(
        ValueError, match=r"plot_counts = .*whole numbers in 1\.\.max_stages = 1\.\.8"
    ):
        evaluate_sweep(models, 1.0, np.asarray(counts), mode="target", max_stages=8)


@pytest.mark.parametrize("target_h", [math.nan, -1.0])
def test_evaluate_sweep_refuses_impossible_target(models, target_h):
    with pytest.raises(ValueError, match="target_h = .*: must be finite and >= 0"):
        evaluate_sweep(models, target_h, np.asarray([1]), mode="target", max_stages=8)


# ---- hypothesis: garbage into the readers --------------------------------------------------

_NUMBER_TEXT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["1e308", "-1e308", "1e999", "nan", "inf", "-inf", "0", "-0", "1e-320"]),
    st.integers(-(10**30), 10**30).map(str),
    st.floats(-200, 200).map(lambda v: f"{v:.3f}"),
)
_TOKEN = st.one_of(
    _NUMBER_TEXT,
    st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=6),
    st.just(""),
)


def _with_tmp_file(content: bytes, name: str, fn):
    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / name
        path.write_bytes(content)
        return fn(path)


def _sometimes(draw, p_true: float) -> bool:
    """True with probability about ``p_true`` (in tenths; hypothesis favours the ends of a range
    and the first choice of a list, so the likelier answer is listed first)."""
    k = round(10 * p_true)
    choices = [True] * k + [False] * (10 - k)
    return draw(st.sampled_from(choices if k >= 5 else choices[::-1]))


@st.composite
def _polar_csv_text(draw):
    if _sometimes(draw, 0.6):  # a valid full-circle file (1-3 Re) with a few cells replaced
        rows = []
        for re in draw(st.lists(st.sampled_from([5e4, 1e5, 1e6]), min_size=1, max_size=3)):
            rows += [[f"{re:g}", *r.split(",")[1:]] for r in _polar_csv_rows()]
        for _ in range(draw(st.integers(0, 2))):
            i = draw(st.integers(0, len(rows) - 1))
            rows[i][draw(st.integers(0, 3))] = draw(
                _NUMBER_TEXT if _sometimes(draw, 0.7) else _TOKEN
            )
    else:  # rows of random tokens
        rows = draw(st.lists(st.lists(_TOKEN, max_size=6), max_size=12))
    header = "re,alpha_deg,cl,cd"
    if _sometimes(draw, 0.2):
        header = draw(st.sampled_from(["re,alpha_deg,cl", "alpha,cl,cd", ""]))
    body = "\n".join(",".join(r) for r in rows)
    junk = draw(st.binary(max_size=8)) if _sometimes(draw, 0.2) else b""
    return (f"# polar\n{header}\n{body}\n").encode("utf-8", "surrogatepass") + junk


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_polar_csv_text())
def test_polar_csv_reader_raises_only_its_own_error(content):
    def load(path):
        try:
            polar = load_polar_csv(path, n_alpha=72)
        except PolarFileError as exc:
            assert str(exc).startswith(str(path))
            return
        cl, cd = np.asarray(polar.cl), np.asarray(polar.cd)
        assert np.all(np.isfinite(cl)) and np.all(np.abs(cl) <= 10.0)
        assert np.all(np.isfinite(cd)) and np.all(cd >= 0) and np.all(cd <= 10.0)

    _with_tmp_file(content, "p.csv", load)


@st.composite
def _geometry_text(draw):
    if _sometimes(draw, 0.5):  # stations of a plausible blade, some values extreme
        n = draw(st.integers(3, 8))
        r = sorted(draw(st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n, unique=True)))

        def value(lo, hi, odd):
            return draw(st.sampled_from(odd) if _sometimes(draw, 0.1) else st.floats(lo, hi))

        rows = [
            [
                repr(ri),
                repr(value(1e-3, 0.4, [math.nan, -0.1, 0.0, 1e308])),
                repr(value(-60.0, 60.0, [math.nan, math.inf, 1e308])),
            ]
            for ri in r
        ]
    else:
        rows = draw(
            st.lists(st.lists(_TOKEN, max_size=4), max_size=8)
            | st.lists(
                st.tuples(
                    st.floats(-0.5, 1.5) | st.sampled_from([math.nan, math.inf, 1e308]),
                    st.floats(-1.0, 2.0) | st.sampled_from([math.nan, -math.inf, 1e308]),
                    st.floats(-200.0, 200.0) | st.sampled_from([math.nan, math.inf]),
                ).map(lambda t: [repr(v) for v in t]),
                max_size=8,
            )
        )
    header = draw(st.sampled_from(["r/R c/R beta", "", "0.1 0.1 0.1"]))
    body = "\n".join(" ".join(r) for r in rows)
    junk = draw(st.binary(max_size=8)) if _sometimes(draw, 0.2) else b""
    return (f"{header}\n{body}\n").encode("utf-8", "surrogatepass") + junk


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_geometry_text())
def test_geometry_reader_raises_only_its_own_error(content):
    def read(path):
        try:
            r, c, b = read_uiuc_geometry(path)
        except GeometryFileError as exc:
            assert str(exc).startswith(str(path))
            return
        assert np.all(np.isfinite(r) & (r >= 0) & (r <= 1.0 + 1e-9)) and np.all(np.diff(r) > 0)
        assert np.all(np.isfinite(c) & (c > 0) & (c <= 1.0))
        assert np.all(np.isfinite(b) & (np.abs(b) <= 90.0))
        rotor_from_uiuc_file(path, radius_m=0.1, n_stations=6)  # an accepted file builds a rotor

    _with_tmp_file(content, "g.txt", read)
