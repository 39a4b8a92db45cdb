"""Test-wide settings: float64 everywhere (gradient checks against finite differences need it),
and the persistent compilation cache the command line uses, so that programs compiled by one
test process (the suite, a CLI subprocess, a notebook) are loaded by the next."""

import os
import pathlib

import jax

jax.config.update("jax_enable_x64", True)

from stagedrone_jax.io.compile_cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()

REPO = pathlib.Path(__file__).resolve().parents[1]
TEST_DATA = REPO / "tests" / "data"
os.environ.setdefault("MPLBACKEND", "Agg")
