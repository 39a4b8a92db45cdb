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

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text", "save_figure"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path, write: Callable[[IO[bytes]], None]) -> pathlib.Path:
    """Call ``write(fh)`` on a binary temporary file beside ``path``, then rename it to ``path``.

    The folder is created if missing. Returns ``path`` as a :class:`pathlib.Path`."""
    path = pathlib.Path(path)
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
