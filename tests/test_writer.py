"""The one output writer: atomic, normal permissions, and never replaces what is not a regular
file (a rename swaps whatever a path names: a device, a folder, a link)."""

from __future__ import annotations

import os
import stat

import pytest

from stagedrone_jax.cli import main
from stagedrone_jax.io.writer import OutputError, atomic_write_bytes, atomic_write_text


def test_writes_and_replaces_a_regular_file(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    atomic_write_text(target, "one\n")
    atomic_write_text(target, "two\n")
    assert target.read_text() == "two\n"
    assert sorted(p.name for p in target.parent.iterdir()) == ["a.txt"]


def test_permissions_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        path = atomic_write_bytes(tmp_path / "b.bin", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # not the 0600 of a temporary file


@pytest.mark.parametrize("kind", ["device", "folder", "symlink", "fifo"])
def test_refuses_what_is_not_a_regular_file(tmp_path, kind):
    if kind == "device":
        target = "/dev/null"
    elif kind == "folder":
        target = tmp_path / "d"
        target.mkdir()
    elif kind == "symlink":
        real = tmp_path / "real.txt"
        real.write_text("keep")
        target = tmp_path / "link.txt"
        os.symlink(real, target)
    else:
        target = tmp_path / "pipe"
        os.mkfifo(target)
    with pytest.raises(OutputError, match="refusing to replace"):
        atomic_write_text(target, "new")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_rotor_json_needs_force_and_never_replaces_a_device(tmp_path, capsys):
    cfg = os.path.join(os.path.dirname(__file__), "..", "configs", "paper_7kg.toml")
    out = tmp_path / "r.json"
    out.write_text("mine")
    assert main(["rotor", cfg, "--rpm", "3000", "--json", str(out)]) == 2
    assert out.read_text() == "mine"
    assert "--force" in capsys.readouterr().err
    assert main(["rotor", cfg, "--rpm", "3000", "--json", "/dev/null", "--force"]) == 2
    assert "not a regular file" in capsys.readouterr().err
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert main(["rotor", cfg, "--rpm", "3000", "--json", str(out), "--force"]) == 0
    assert '"points"' in out.read_text()
