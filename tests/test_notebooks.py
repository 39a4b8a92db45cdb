"""Every notebook in notebooks/ runs top to bottom at a small size, so none of them can rot.

Notebooks are jupytext percent-format ``.py`` files. Each one is executed as a script in a
subprocess with ``STAGEDRONE_NOTEBOOK_SMALL=1`` (each notebook shrinks its own sizes),
``MPLBACKEND=Agg`` and ``STAGEDRONE_NOTEBOOK_OUT`` pointing at a temporary folder (figures never
land in the repository), under a per-notebook timeout. The conversion to ``.ipynb`` with jupytext
is checked too (no kernel is started: the script run already executes every cell).
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.py"))
TIMEOUT_S = 300  # per notebook; the small runs take well under a minute on an idle machine


def test_notebooks_exist():
    assert (REPO / "notebooks" / "paper_reproduction.py") in NOTEBOOKS


# 80 s for the three notebooks, each in a fresh process (slow step: issue 16)
@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_small(path, tmp_path):
    out = tmp_path / "out"
    env = dict(
        os.environ,
        STAGEDRONE_NOTEBOOK_SMALL="1",
        MPLBACKEND="Agg",
        STAGEDRONE_NOTEBOOK_OUT=str(out),
        PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    )
    before = set(REPO.rglob("*.png"))
    proc = subprocess.run(
        [sys.executable, str(path)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert proc.returncode == 0, (
        f"{path.name} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    )
    assert "Traceback" not in proc.stderr
    assert set(REPO.rglob("*.png")) == before, "a notebook wrote figures into the repository"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_valid_jupytext(path, tmp_path):
    jupytext = pytest.importorskip("jupytext")
    nb = jupytext.read(path)
    kinds = {cell.cell_type for cell in nb.cells}
    assert {"markdown", "code"} <= kinds, f"{path.name}: needs markdown and code cells"
    assert nb.cells[0].cell_type == "markdown" or nb.cells[1].cell_type == "markdown"
    target = tmp_path / f"{path.stem}.ipynb"
    jupytext.write(nb, target)
    again = jupytext.read(target)
    assert len(again.cells) == len(nb.cells)
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    compile(code, str(path), "exec")  # the cells together are valid Python


def _cell(path: pathlib.Path, title: str) -> str:
    """The code of the jupytext cell headed ``# %% <title>`` (up to the next ``# %%``)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    start = lines.index(f"# %% {title}") + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("# %%")), len(lines))
    return "\n".join(lines[start:end])


def test_paper_notebook_finds_its_data_in_an_installed_package(tmp_path):
    """Issue 18: after ``pip install .`` the notebook looked for ``tests/data`` inside
    site-packages. Its data cell must find every file in the package alone: run it against a copy
    of the package outside the repository (as site-packages would hold it), from a folder that is
    neither the repository nor the notebook's."""
    import shutil

    site = tmp_path / "site"
    shutil.copytree(
        REPO / "stagedrone_jax",
        site / "stagedrone_jax",
        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"),
    )
    work = tmp_path / "work"
    work.mkdir()
    code = _cell(REPO / "notebooks" / "paper_reproduction.py", "Data files")
    code += (
        "\nimport json, stagedrone_jax"
        "\nprint(json.dumps({'pkg': stagedrone_jax.__file__,"
        " 'files': {k: str(p) for k, p in DATA_FILES.items()}}))"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(site)
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=work, env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    import json

    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert pathlib.Path(got["pkg"]).is_relative_to(site), got["pkg"]  # the copy was imported
    assert got["files"], "the data cell names no files"
    for name, p in got["files"].items():
        assert pathlib.Path(p).is_relative_to(site / "stagedrone_jax"), (name, p)
    src = (REPO / "notebooks" / "paper_reproduction.py").read_text(encoding="utf-8")
    assert '"tests"' not in src and "tests/data" not in src  # no path into the test tree
