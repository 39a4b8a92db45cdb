"""Test-wide settings: float64 everywhere (gradient checks against finite differences need it)."""

import os
import pathlib

import jax

jax.config.update("jax_enable_x64", True)

REPO = pathlib.Path(__file__).resolve().parents[1]
TEST_DATA = REPO / "tests" / "data"
os.environ.setdefault("MPLBACKEND", "Agg")
