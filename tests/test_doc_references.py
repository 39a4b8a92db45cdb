"""Every dotted ``stagedrone_jax.x.y`` reference in the package, the docs and the README names
something that exists, so the layer map and the docstrings cannot drift from the code."""

from __future__ import annotations

import importlib
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: a file format's name, kept as written in files users already have
NOT_CODE = {"stagedrone_jax.battery.PackMassModel"}
REF = re.compile(r"stagedrone_jax(?:\.[A-Za-z_]\w*)+")


def _resolves(ref: str) -> bool:
    parts = ref.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for p in parts[i:]:
                obj = getattr(obj, p)
        except AttributeError:
            return False
        return True
    return False


def _files():
    yield from (ROOT / "stagedrone_jax").rglob("*.py")
    yield from (ROOT / "docs").glob("*.md")
    yield ROOT / "README.md"


def test_dotted_references_resolve():
    bad = []
    for path in _files():
        for m in REF.finditer(path.read_text(encoding="utf-8")):
            ref = m.group(0)
            if ref in NOT_CODE or ref.endswith((".py", ".toml", ".csv", ".md")):
                continue
            if not _resolves(ref):
                bad.append(f"{path.relative_to(ROOT)}: {ref}")
    assert not bad, "references to nothing:\n" + "\n".join(sorted(set(bad)))


def test_resolver_can_fail():
    assert _resolves("stagedrone_jax.system.staging.sweep_target")
    assert not _resolves("stagedrone_jax.staging.sweep_target")  # the old flat layout
    assert not _resolves("stagedrone_jax.system.staging.no_such_name")
