"""What a published package needs: one version, an entry point, the type marker, licence, citation.

The version has one source (``pyproject.toml``, read back from the installed metadata); the
command line and ``stagedrone_jax.__version__`` must print the same.
"""

from __future__ import annotations

import importlib.metadata
import pathlib
import re
import subprocess
import sys
import tomllib

import stagedrone_jax

REPO = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = pathlib.Path(stagedrone_jax.__file__).resolve().parent
DOI = "10.3390/drones9090616"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "stagedrone_jax", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )


def _metadata_version() -> str:
    return importlib.metadata.version("stagedrone_jax")


def test_version_flag_prints_metadata_version():
    proc = _run("--version")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"stagedrone {_metadata_version()}"


def test_version_has_one_source():
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    assert _metadata_version() == pyproject["project"]["version"]
    assert stagedrone_jax.__version__ == _metadata_version()


def test_module_help_exits_zero():
    proc = _run("--help")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: stagedrone")
    assert "--version" in proc.stdout


def test_py_typed_marker_exists_and_ships():
    assert (PACKAGE / "py.typed").is_file()
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    assert "py.typed" in pyproject["tool"]["setuptools"]["package-data"]["stagedrone_jax"]


def test_license_is_mit():
    text = (REPO / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License")
    assert "Permission is hereby granted, free of charge" in text


def test_citation_names_the_paper_and_the_version():
    text = (REPO / "CITATION.cff").read_text(encoding="utf-8")
    assert re.search(rf"^\s*doi:\s*{re.escape(DOI)}\s*$", text, re.MULTILINE)
    assert re.search(r"^cff-version:\s*1\.2\.0\s*$", text, re.MULTILINE)
    version = re.search(r"^version:\s*(\S+)\s*$", text, re.MULTILINE)
    assert version is not None and version.group(1).strip("'\"") == _metadata_version()


def _requirements() -> dict[str, str]:
    """{name: specifier} of pyproject's dependencies and test extras (markers ignored)."""
    from packaging.requirements import Requirement

    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    reqs = [
        *pyproject["project"]["dependencies"],
        *pyproject["project"]["optional-dependencies"]["test"],
    ]
    return {Requirement(r).name.lower(): Requirement(r).specifier for r in reqs}


def test_tested_versions_satisfy_the_declared_ranges():
    """constraints/tested.txt (the environment the suite ran in) lies inside pyproject's ranges,
    and pins every direct dependency: a range that excluded the tested JAX, or a dependency
    added without its tested version, fails here."""
    pins = {}
    for line in (REPO / "constraints" / "tested.txt").read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, version = line.split("==")
            pins[name.strip().lower()] = version.strip()
    reqs = _requirements()
    assert set(reqs) <= set(pins), sorted(set(reqs) - set(pins))
    outside = {n: (pins[n], str(s)) for n, s in reqs.items() if pins[n] not in s}
    assert not outside, outside


def test_jax_has_an_upper_bound_that_admits_the_installed_release():
    """JAX 0.x minors break APIs: the range stops at an untested minor and admits the release
    the suite runs on."""
    spec = _requirements()["jax"]
    assert any(s.operator == "<" for s in spec), str(spec)
    assert importlib.metadata.version("jax") in spec
    assert "99.0" not in spec
