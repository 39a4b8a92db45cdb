"""The one output writer: every file the package writes goes through :func:`atomic_write`.

A file is written to a temporary file in the same folder, flushed to disk (fsync) and renamed
over the target, so a reader never sees half a file and an interrupted run leaves the old file
intact. The result gets the permissions a plain ``open()`` would give (0666 less the umask), not
the 0600 of a temporary file.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import tempfile
from collections.abc import Callable
from typing import IO

__all__ = ["OutputError", "atomic_write", "atomic_write_bytes", "atomic_write_text", "save_figure"]


class OutputError(ValueError):
    """An output path that must not be written (names the path and why)."""


def check_replaceable(path) -> pathlib.Path:
    """``path`` as a Path, after checking that writing it replaces at most a regular file.

    A rename swaps whatever the path names, so a device (``/dev/null``), a folder, a pipe or a
    symbolic link there is refused rather than replaced."""
    path = pathlib.Path(path)
    if os.path.lexists(path) and not (path.is_file() and not path.is_symlink()):
        kind = (
            "a symbolic link"
            if path.is_symlink()
            else ("a folder" if path.is_dir() else "not a regular file")
        )
        raise OutputError(f"{path}: is {kind}; refusing to replace it (nothing was written)")
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path, write: Callable[[IO[bytes]], None]) -> pathlib.Path:
    """Call ``write(fh)`` on a binary temporary file beside ``path``, then rename it to ``path``.

    The folder is created if missing. Returns ``path`` as a :class:`pathlib.Path`. Raises
    :class:`OutputError` when ``path`` names something other than a regular file."""
    path = check_replaceable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_bytes(path, data: bytes) -> pathlib.Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda fh: fh.write(data))


def atomic_write_text(path, text: str) -> pathlib.Path:
    """Write ``text`` to ``path`` atomically, UTF-8, newlines as given."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def save_figure(fig, path, **savefig_kwargs) -> pathlib.Path:
    """Save a matplotlib figure atomically (format from the file's extension)."""
    path = pathlib.Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    return atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, **savefig_kwargs))
