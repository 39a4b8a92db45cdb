"""The persistent compilation cache: on by default, movable and switchable by environment,
and never a cause of a different result, even with damaged entries."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

from stagedrone_jax._resources import CONFIGS_DIR
from stagedrone_jax.io.compile_cache import ENV_VAR, cache_dir_from_env

OUTPUTS = ("sweep.json", "sweep.csv")


def test_cache_folder_from_environment(tmp_path):
    assert cache_dir_from_env({ENV_VAR: str(tmp_path / "c")}) == tmp_path / "c"
    for off in ("off", "OFF", "0", "none", "false"):
        assert cache_dir_from_env({ENV_VAR: off}) is None
    assert cache_dir_from_env({"XDG_CACHE_HOME": str(tmp_path)}) == (
        tmp_path / "stagedrone_jax" / "jax"
    )
    home = cache_dir_from_env({"HOME": str(tmp_path)})
    assert home is not None and home.parts[-3:] == (".cache", "stagedrone_jax", "jax")


def _sweep(cfg: pathlib.Path, out: pathlib.Path, cache, *extra):
    env = {k: v for k, v in os.environ.items() if k != ENV_VAR}
    env[ENV_VAR] = str(cache)
    proc = subprocess.run(
        [sys.executable, "-m", "stagedrone_jax", *extra, "sweep", str(cfg), "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return {name: (out / name).read_bytes() for name in OUTPUTS}, proc.stderr


@pytest.fixture(scope="module")
def small_config(tmp_path_factory):
    text = (CONFIGS_DIR / "paper_7kg.toml").read_text()
    text = text.replace("max_stages = 500", "max_stages = 12").replace(
        "plot_stages = [1, 2, 13, 100, 500]", "plot_stages = [1, 2, 12]"
    )
    path = tmp_path_factory.mktemp("cfg") / "small.toml"
    path.write_text(text)
    return path


# 57 s: four sweeps in fresh processes (slow step: issue 16)
@pytest.mark.slow
def test_results_identical_cold_warm_damaged_and_off(small_config, tmp_path):
    cache = tmp_path / "cache"
    cold, _ = _sweep(small_config, tmp_path / "cold", cache)
    entries = [p for p in cache.rglob("*") if p.is_file()]
    assert entries, "the sweep wrote no cache entry"
    # the traced program is kept too (io/program_cache.py), so the warm run does not trace
    assert [p.name.split("-")[0] for p in (cache / "programs").iterdir()] == ["evaluate_sweep"]
    warm, err = _sweep(small_config, tmp_path / "warm", cache)
    assert warm == cold and "notice" not in err
    for p in entries:  # damage every entry: half of it, then garbage
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2] + b"\x00garbage")
    damaged, err = _sweep(small_config, tmp_path / "damaged", cache)
    assert damaged == cold
    assert "damaged compilation-cache entry was ignored" in err
    assert "a stored program could not be used" in err
    again, err = _sweep(small_config, tmp_path / "again", cache)  # the program was stored anew
    assert again == cold and "program could not be used" not in err
    off, _ = _sweep(small_config, tmp_path / "off", "off")
    assert off == cold
    nocache, _ = _sweep(small_config, tmp_path / "flag", tmp_path / "unused", "--no-cache")
    assert nocache == cold and not (tmp_path / "unused").exists()


def test_program_store_has_its_own_switch(tmp_path):
    """STAGEDRONE_PROGRAM_CACHE=off keeps the compilation cache and drops the stored traced
    programs (for A/B timing); the default keeps both in one folder."""
    code = (
        "from stagedrone_jax.io.compile_cache import enable_compilation_cache\n"
        "from stagedrone_jax.io import program_cache\n"
        "print(enable_compilation_cache(), program_cache.folder())\n"
    )
    for switch, programs in (("off", "None"), ("", str(tmp_path / "c" / "programs"))):
        env = {**os.environ, ENV_VAR: str(tmp_path / "c"), "STAGEDRONE_PROGRAM_CACHE": switch}
        proc = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.split() == [str(tmp_path / "c"), programs]
