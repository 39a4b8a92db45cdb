"""Issue 17 audit: the cases its text names that no other test covered (or covered only weakly).

The audit table (case -> test) is in the helper's report; this file holds one test for each case
that was MISSING there. Every check here runs before any compiled program (config loading,
argument checks, the output writer, the lock, readers; one ``fit-battery`` fit, about 1 s),
except the two marked ``slow``: a
fresh process that calls ``sweep_target`` un-jitted in float64 (the jax 0.10.2 crash the issue
names) and a rotor point whose coefficients are 0/0 (the BEMT is compiled). Three defects the
audit found are fixed and tested here: a ``manifest.json`` in ``--out`` now needs ``--force``,
a resumed ``optimize`` is memory-checked too, and a hard-linked lock file is refused.
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import stat
import subprocess
import sys
import tomllib

import pytest
from conftest import REPO
from conftest import SMALL_CASE_TOML as SMALL

from stagedrone_jax.cli import main
from stagedrone_jax.io import writer
from stagedrone_jax.io.config import ConfigError, load_config

CATALOGUE = REPO / "stagedrone_jax" / "data" / "batteries" / "lipo_packs_droneapp.csv"
GEOMETRY = REPO / "stagedrone_jax" / "data" / "catalogues" / "apcff_4.2x4_geom.txt"
PAPER_7KG = REPO / "configs" / "paper_7kg.toml"


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _clean_exit_2(rc, err, *needles):
    """Exit 2 with the CLI's own one-line message: no traceback, not the last-resort
    "please report it" line (that one means an exception nobody anticipated)."""
    assert rc == 2, err
    assert "Traceback" not in err and "please report it" not in err, err
    assert err.startswith("stagedrone: error: "), err
    for needle in needles:
        assert needle in err, (needle, err)


@pytest.fixture
def small_cfg(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


# ---- crashes: payload_kg read before its check ---------------------------------------------


@pytest.mark.parametrize("value", ["-1.0", "nan", "inf", '"heavy"', "true", "[1.0]", "1e400"])
@pytest.mark.parametrize("budget", ["battery_fraction = 0.75", "battery_budget_kg = 5.0"])
def test_a_bad_payload_is_a_config_error_naming_the_key(tmp_path, value, budget):
    """Issue 17: `payload_kg` negative, NaN or a string was read (compared with the dry mass)
    before its own check and escaped as a TypeError traceback. Both budget forms reach the
    dry-mass rule."""
    text = SMALL.replace("battery_fraction = 0.75", f"{budget}\npayload_kg = {value}")
    path = tmp_path / "payload.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == "vehicle.payload_kg"
    assert str(path) in str(info.value) and "vehicle.payload_kg" in str(info.value)


def test_a_bad_payload_with_scaled_parts_is_a_config_error(tmp_path):
    text = (
        SMALL.replace(
            "battery_fraction = 0.75", 'parts = "scaled"\npayload_kg = nan\nother_kg = 0.3'
        )
        .replace("efficiency = 0.877", 'model = "scaled"')
        .replace("[mission]", '[mission]\nsizing = "closure"')
    )
    path = tmp_path / "scaled.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == "vehicle.payload_kg"


def test_a_bad_payload_through_the_command_line_is_exit_2(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        SMALL.replace("battery_fraction = 0.75", 'battery_fraction = 0.75\npayload_kg = "x"')
    )
    out = tmp_path / "never"
    rc, _, err = _run(capsys, "sweep", cfg, "--out", out)
    _clean_exit_2(rc, err, str(cfg), "vehicle.payload_kg")
    assert not out.exists()


# ---- crashes: an allocation grid empty for small stage counts ------------------------------


@pytest.mark.parametrize("max_stages", [1, 2, 3, 4])
@pytest.mark.parametrize("resolution", [3, 4, 8])
def test_the_allocation_table_is_never_empty(max_stages, resolution):
    """Every stage count 1..max_stages has at least one allocation, each a partition of the
    budget (fractions sum to 1, every active stage at least 1/resolution, inactive ones 0).
    Counted by hand: I = 1 has one point, I = 2 has resolution - 1, I = 3 has
    (resolution - 1)(resolution - 2) / 2, I >= 4 the uniform split 1/I only."""
    from stagedrone_jax.analyses.codesign.optimizer import allocation_table

    fractions, n_stages = allocation_table(max_stages, resolution)
    expected = {1: 1, 2: resolution - 1, 3: (resolution - 1) * (resolution - 2) // 2}
    for n in range(1, max_stages + 1):
        rows = fractions[n_stages == n]
        assert len(rows) == expected.get(n, 1), (n, len(rows))
        assert abs(rows.sum(axis=1) - 1.0).max() < 1e-12
        smallest = 1.0 / resolution if n <= 3 else 1.0 / n  # beyond 3 stages: uniform
        assert (rows[:, :n] >= smallest - 1e-12).all() and (rows[:, n:] == 0).all()


# ---- data loss: no command replaces a non-regular file or overwrites without --force -------


@pytest.mark.parametrize("command", ["sweep", "optimize", "fit-battery", "reproduce"])
def test_out_naming_a_device_is_refused(command, small_cfg, capsys):
    """`--out /dev/null` (as root, the issue's data-loss case for --json): exit 2, nothing
    replaced, the device still a device."""
    argv = {
        "sweep": ["sweep", small_cfg],
        "optimize": ["optimize", small_cfg, "--no-progress"],
        "fit-battery": ["fit-battery", CATALOGUE],
        "reproduce": ["reproduce", "--no-progress", "--cases-only"],
    }[command]
    rc, _, err = _run(capsys, *argv, "--out", "/dev/null")
    _clean_exit_2(rc, err, "/dev/null", "not a folder")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


@pytest.mark.parametrize("kind", ["device", "symlink", "folder"])
def test_init_never_replaces_what_is_not_a_regular_file(kind, tmp_path, capsys):
    """`init PATH --force` goes through the same writer: a device, a symbolic link (whose
    target must stay as it was) or a folder is refused with exit 2."""
    real = tmp_path / "real.toml"
    real.write_text("# mine\n")
    if kind == "device":
        target = "/dev/null"
    elif kind == "symlink":
        target = tmp_path / "link.toml"
        os.symlink(real, target)
    else:
        target = tmp_path / "folder.toml"
        target.mkdir()
    rc, _, err = _run(capsys, "init", target, "--force")
    _clean_exit_2(rc, err, str(target), "refusing to replace")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert real.read_text() == "# mine\n"
    if kind == "symlink":
        assert os.path.islink(target)
    if kind == "folder":
        assert target.is_dir()


def test_init_does_not_overwrite_without_force(tmp_path, capsys):
    target = tmp_path / "mine.toml"
    target.write_text("# mine\n")
    rc, _, err = _run(capsys, "init", target)
    _clean_exit_2(rc, err, str(target), "--force")
    assert target.read_text() == "# mine\n"


def test_fit_battery_refuses_when_only_its_figure_exists(tmp_path, capsys):
    """Issue 17: figures count as outputs; with only `battery_fit.png` in --out (no models
    file), `fit-battery` without --force must not replace it."""
    out = tmp_path / "fit"
    out.mkdir()
    (out / "battery_fit.png").write_bytes(b"my figure")
    rc, _, err = _run(capsys, "fit-battery", CATALOGUE, "--out", out)
    _clean_exit_2(rc, err, "battery_fit.png", "--force")
    assert (out / "battery_fit.png").read_bytes() == b"my figure"
    assert sorted(p.name for p in out.iterdir()) == ["battery_fit.png"]


def test_fit_battery_force_never_replaces_a_symlinked_output(tmp_path, capsys):
    """--force allows overwriting a regular file, never replacing a link by a file (the
    atomic rename would swap the link, or through a root-owned link, a system file)."""
    out = tmp_path / "fit"
    out.mkdir()
    real = tmp_path / "elsewhere.json"
    real.write_text("keep")
    os.symlink(real, out / "battery_models.json")
    rc, _, err = _run(capsys, "fit-battery", CATALOGUE, "--out", out, "--force")
    _clean_exit_2(rc, err, "battery_models.json", "symbolic link", "refusing to replace")
    assert os.path.islink(out / "battery_models.json") and real.read_text() == "keep"
    assert not (out / "manifest.json").exists()  # no claim over a set that was not written


def test_two_locks_on_one_folder_in_one_process_exclude_each_other(tmp_path):
    """Two runs started together on one --out: the second lock fails (flock is per open file,
    so this holds within one process as between two)."""
    out = tmp_path / "o"
    with writer.OutputLock(out, "sweep"):
        with pytest.raises(writer.OutputLocked, match=f"pid {os.getpid()}"):
            with writer.OutputLock(out, "sweep"):
                pass
    with writer.OutputLock(out, "sweep"):  # released: free again
        pass


@pytest.mark.parametrize("command", ["sweep", "fit-battery"])
def test_a_manifest_json_already_in_out_needs_force(
    command, small_cfg, tmp_path, monkeypatch, capsys
):
    from stagedrone_jax.app import case as case_app
    from stagedrone_jax.app import fit_battery as fit_app

    def no_run(*args, **kwargs):
        raise AssertionError("the run started over a manifest.json it may not replace")

    monkeypatch.setattr(case_app, "run_case", no_run)
    monkeypatch.setattr(fit_app, "fit_battery_command", no_run)
    out = tmp_path / "o"
    out.mkdir()
    (out / "manifest.json").write_text('{"mine": true}\n')
    argv = ["sweep", small_cfg] if command == "sweep" else ["fit-battery", CATALOGUE]
    rc, _, err = _run(capsys, *argv, "--out", out)
    assert (out / "manifest.json").is_file(), "the manifest.json in --out was deleted"
    assert (out / "manifest.json").read_text() == '{"mine": true}\n'
    _clean_exit_2(rc, err, "manifest.json", "--force")


def test_a_hard_linked_lock_file_does_not_overwrite_the_linked_file(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    victim = tmp_path / "precious.txt"
    victim.write_text("precious\n")
    os.link(victim, out / writer.LOCK_NAME)
    try:
        with writer.OutputLock(out, "sweep"):
            pass
    except writer.OutputError:
        pass  # refusing the folder is as good as leaving the file alone
    assert victim.read_text() == "precious\n"


# ---- data loss: fsync, permissions, argument checks before the folder ----------------------


def test_the_text_writer_flushes_to_disk_before_the_rename(tmp_path, monkeypatch):
    """Issue 17: the text writer never called fsync. The data must reach the disk before the
    rename makes it visible (else a crash leaves an empty file under the final name)."""
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.fstat(fd).st_size))
        return real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", os.path.basename(dst)))
        return real_replace(src, dst)

    monkeypatch.setattr(writer.os, "fsync", fsync)
    monkeypatch.setattr(writer.os, "replace", replace)
    writer.atomic_write_text(tmp_path / "a.txt", "hello\n")
    assert events[:2] == [("fsync", 6), ("replace", "a.txt")]


def test_a_command_writes_with_normal_permissions(tmp_path, capsys):
    """Issue 17: every output was mode 0600 whatever the umask. Through a command (`init`),
    under umask 022 the file is 0644 as any other program's."""
    old = os.umask(0o022)
    try:
        rc, _, err = _run(capsys, "init", tmp_path / "c.toml")
    finally:
        os.umask(old)
    assert rc == 0, err
    assert stat.S_IMODE((tmp_path / "c.toml").stat().st_mode) == 0o644


@pytest.mark.parametrize(
    "argv",
    [
        ["optimize", "{cfg}", "--out", "{out}", "--resume", "--force"],
        ["reproduce", "--out", "{out}", "--resume", "--force"],
        ["reproduce", "--out", "{out}", "--resume"],  # no checkpoint to resume from
        ["sweep", "{cfg}", "--out", "{out}", "--seed=-1"],
    ],
)
def test_refused_arguments_create_no_output_folder(argv, small_cfg, tmp_path, capsys):
    out = tmp_path / "never"
    rc, _, err = _run(capsys, *[a.format(cfg=small_cfg, out=out) for a in argv])
    _clean_exit_2(rc, err)
    assert not out.exists()


# ---- crashes: --out a read-only folder, a full disk ----------------------------------------


def test_an_unwritable_out_is_refused_before_any_computation(
    small_cfg, tmp_path, monkeypatch, capsys
):
    """Issue 17: a read-only --out failed after the whole computation. The lock is written
    first, so the refusal comes before the run; simulated here with EACCES on the lock's open,
    since tests/test_io_edge.py's real read-only folder is skipped when running as root."""
    from stagedrone_jax.app import case as case_app

    def no_run(*args, **kwargs):
        raise AssertionError("the sweep ran although --out cannot be written")

    monkeypatch.setattr(case_app, "run_case", no_run)
    real_open = os.open

    def open_(path, flags, *args, **kwargs):
        if os.path.basename(path) == writer.LOCK_NAME:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), path)
        return real_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(writer.os, "open", open_)
    out = tmp_path / "ro"
    out.mkdir()
    rc, _, err = _run(capsys, "sweep", small_cfg, "--out", out)
    _clean_exit_2(rc, err, str(out), "cannot write", "Permission denied")


def test_a_full_disk_through_the_command_line_is_exit_2(tmp_path, monkeypatch, capsys):
    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(writer.os, "fsync", full)
    target = tmp_path / "c.toml"
    rc, _, err = _run(capsys, "init", target)
    _clean_exit_2(rc, err, str(target), "No space left on device")
    assert list(tmp_path.iterdir()) == []  # no temporary file, no half file


# ---- crashes: infinite or NaN values on their way into JSON --------------------------------


def test_non_finite_numbers_become_null_not_a_crash():
    """`num` is the conversion every output document uses: NaN and infinities become JSON
    null (an infeasible result is a reason, never a NaN token or a ValueError at the end)."""
    from stagedrone_jax.io.serialize import dumps_json, num

    assert [num(v) for v in (math.nan, math.inf, -math.inf)] == [None, None, None]
    assert num(1.23456789) == 1.23457
    text = dumps_json({"a": num(math.nan), "b": num(2.0)})
    assert json.loads(text) == {"a": None, "b": 2.0}
    with pytest.raises(ValueError, match="JSON compliant"):  # a raw NaN is never written
        dumps_json({"x": math.nan})


@pytest.mark.slow  # compiles the BEMT at one rpm: 1.8 s on an idle machine, more under load
def test_rotor_json_at_a_vanishing_rpm_is_standard_json_or_a_clear_refusal(tmp_path, capsys):
    """At 1e-300 rpm the rotor coefficients are 0/0: the points must reach --json as standard
    JSON (null, never NaN), or the point be refused with the CLI's own message; never the
    last-resort 'please report it' line of a ValueError from the JSON encoder."""
    out = tmp_path / "r.json"
    rc, _, err = _run(
        capsys,
        "rotor",
        "--geometry",
        GEOMETRY,
        "--radius-m",
        "0.3",
        "--rpm",
        "1e-300",
        "--json",
        out,
    )
    assert "please report it" not in err and "Traceback" not in err, err
    if rc == 2:
        _clean_exit_2(rc, err, "rpm")
        return
    assert rc == 0, err

    def bad(token):
        raise ValueError(f"non-standard JSON token {token}")

    json.loads(out.read_text(), parse_constant=bad)


# ---- impossible inputs: the exact rotor command, with a CONFIG ---------------------


@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--rpm", "1e9"], ["--rpm 1e+09", "tip Mach"]),
        (["--rpm", "3000", "--collective-deg", "nan"], ["--collective-deg nan", "finite"]),
        (["--rpm", "3000", "--stations", "3"], ["--stations = 3", "4..256"]),
        (["--rpm", "3000", "--density-kg-m3", "nan"], ["--density-kg-m3 = nan"]),
    ],
)
def test_rotor_with_a_config_refuses_impossible_points(extra, needles, tmp_path, capsys):
    """tests/test_validity.py checks these on the --geometry route; the issue's command was
    `rotor CONFIG ...` (the config's rotor and polar): the same refusals, no table, no file."""
    out = tmp_path / "r.json"
    rc, stdout, err = _run(capsys, "rotor", PAPER_7KG, *extra, "--json", out)
    _clean_exit_2(rc, err, *needles)
    assert "rotor:" not in stdout and not out.exists()


def test_rotor_blades_zero_is_refused_with_a_config_too(capsys):
    rc, _, err = _run(capsys, "rotor", PAPER_7KG, "--rpm", "3000", "--blades", "0")
    assert rc == 2 and "whole number >= 1" in err and "Traceback" not in err


# ---- memory: a run that cannot fit is refused before it starts, resumed or not -------------

_HUGE_GRID = "\n[optimize]\nmax_stages = 200\ngrid_points = 40\n"


def _huge_optimize(tmp_path, monkeypatch):
    from stagedrone_jax.app import memory_estimate
    from stagedrone_jax.app import optimize as optimize_app

    def no_run(*args, **kwargs):
        raise AssertionError("the optimiser started a run the estimate should refuse")

    monkeypatch.setattr(memory_estimate, "available_memory_bytes", lambda: 1024**3)  # 1 GiB
    monkeypatch.setattr(optimize_app, "run_optimize", no_run)
    cfg = tmp_path / "huge.toml"
    cfg.write_text(PAPER_7KG.read_text() + _HUGE_GRID)
    return cfg


def test_an_optimize_grid_that_cannot_fit_is_refused(tmp_path, monkeypatch, capsys):
    """Issue 17: a 40-point optimiser grid at 200 stages ran out of memory with no estimate."""
    cfg = _huge_optimize(tmp_path, monkeypatch)
    out = tmp_path / "o"
    rc, _, err = _run(capsys, "optimize", cfg, "--out", out, "--no-progress")
    _clean_exit_2(rc, err, "optimize.grid_points", "GiB")
    assert not out.exists()


def test_an_optimize_resume_without_a_checkpoint_is_memory_checked_too(
    tmp_path, monkeypatch, capsys
):
    cfg = _huge_optimize(tmp_path, monkeypatch)
    out = tmp_path / "o"
    rc, _, err = _run(capsys, "optimize", cfg, "--out", out, "--resume", "--no-progress")
    _clean_exit_2(rc, err, "optimize.grid_points", "GiB")


# ---- unpinned dependencies -----------------------------------------------------------------


def test_every_dependency_has_a_tested_version():
    """Issue 17: a file of tested versions. Every runtime and test dependency of
    pyproject.toml is pinned exactly in constraints/tested.txt, jax and jaxlib together."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    wanted = list(project["dependencies"]) + list(project["optional-dependencies"]["test"])
    names = {re.match(r"[A-Za-z0-9_.-]+", d).group(0).lower() for d in wanted}
    pins = {}
    for line in (REPO / "constraints" / "tested.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, sep, version = line.partition("==")
            assert sep and re.fullmatch(r"[0-9][0-9A-Za-z.+-]*", version), line
            pins[name.strip().lower()] = version
    assert names <= set(pins), names - set(pins)
    assert pins["jax"] == pins["jaxlib"]


EAGER_SWEEP = """
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
from stagedrone_jax.aero.powercurve import PowerCurve
from stagedrone_jax.components.motor import EfficiencyTable
from stagedrone_jax.components.pack import paper_pack_model
from stagedrone_jax.system.staging import sweep_target
from stagedrone_jax.system.vehicle import Propulsion, Vehicle

coef = lambda c0: jnp.zeros(11).at[0].set(c0)
curve = PowerCurve(
    log_thrust_lo=jnp.log(1.0), log_thrust_hi=jnp.log(1000.0),
    coef_log_power=coef(jnp.log(100.0)), coef_log_rpm=coef(jnp.log(3000.0)),
    radius_m=jnp.asarray(0.3), density_kg_m3=jnp.asarray(1.225),
    solidity=jnp.asarray(0.07), status=jnp.asarray(0, jnp.int32),
)
veh = Vehicle(jnp.asarray(7.0), jnp.asarray(5.0), jnp.asarray(4.0))
prop = Propulsion(curve, EfficiencyTable.constant(0.8), paper_pack_model(6))
plain = sweep_target(1.0, veh, prop, 4)
jitted = jax.jit(sweep_target, static_argnums=3)(1.0, veh, prop, 4)
assert plain.status.dtype == jnp.int32, plain.status.dtype
np.testing.assert_array_equal(np.asarray(plain.status), np.asarray(jitted.status))
np.testing.assert_allclose(
    np.asarray(plain.total_battery_mass_kg), np.asarray(jitted.total_battery_mass_kg), rtol=1e-12
)
print("ok", int((np.asarray(plain.status) == 0).sum()))
"""


@pytest.mark.slow  # a fresh process imports JAX and runs the sweep eagerly: 7.4 s idle
def test_an_unjitted_float64_sweep_target_runs_and_matches_jit():
    """Issue 17: `sweep_target` without jit under float64 segfaulted on jax 0.10.2 (the tested
    version, constraints/tested.txt). In a fresh process (a crash is a signal exit code, not a
    test failure in this one) it must finish and agree with the jitted call."""
    run = subprocess.run(
        [sys.executable, "-c", EAGER_SWEEP], capture_output=True, text=True, timeout=300, cwd=REPO
    )
    assert run.returncode == 0, (run.returncode, run.stderr[-2000:])
    assert run.stdout.startswith("ok ")
