"""The one output writer: every file the package writes goes through :func:`atomic_write`.

A file is written to a temporary file in the same folder, flushed to disk (fsync) and renamed
over the target, so a reader never sees half a file and an interrupted run leaves the old file
intact. The result gets the permissions a plain ``open()`` would give (0666 less the umask), not
the 0600 of a temporary file. Temporary files are named ``.NAME.stagedrone-tmp-XXXX.tmp``, so
one left by a killed process is recognised and removed by the next run into the folder
(:func:`remove_leftover_temps`, done under the folder's lock).

An output folder is written by one run at a time: :class:`OutputLock` holds an exclusive
``flock`` on ``OUT/.stagedrone.lock`` for the run (a lock of a killed process is released by the
kernel, so a stale lock file never blocks). ``OUT/manifest.json``, written last
(:func:`write_manifest`), lists every output of the run with its size and SHA-256 and the hash of
the config that made it, so a mixed or stale output set is detected and ``--resume`` verifies an
output (:func:`verify_output`) before trusting it.

Ctrl-C (:func:`install_interrupt_handler`): the first SIGINT raises :class:`KeyboardInterrupt`
at once, except inside a deferred block (:func:`deferred_interrupts`: imports, checkpoint
writes), where it is raised when the block ends, and inside a ``__del__`` or a garbage-collection
callback (JAX has one), where Python would print "Exception ignored" and go on as if nothing
happened: there it stays pending and is raised at the next safe point
(:func:`raise_if_interrupted`, called between units of work). One swallowed anywhere else (a
weakref callback, say) is not printed and stays pending too; the command line then still ends
with exit code 130. A third SIGINT while stopping exits at once (every file is atomic, so that
loses at most the file being written, never the old one).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pathlib
import re
import signal
import stat
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import IO

__all__ = [
    "LOCK_NAME",
    "MANIFEST_NAME",
    "OutputError",
    "OutputLock",
    "OutputLocked",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "deferred_interrupts",
    "file_sha256",
    "install_interrupt_handler",
    "interrupt_requested",
    "raise_if_interrupted",
    "read_manifest",
    "remove_leftover_temps",
    "remove_manifest",
    "save_figure",
    "verify_output",
    "write_manifest",
]

#: what marks the writer's temporary files: ``.NAME.stagedrone-tmp-XXXXXXXX.tmp``
TEMP_MARK = ".stagedrone-tmp-"
_TEMP_RE = re.compile(r"^\..+" + re.escape(TEMP_MARK) + r"[A-Za-z0-9_]+\.tmp$")
LOCK_NAME = ".stagedrone.lock"
MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "stagedrone-manifest/1"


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
    :class:`OutputError` when ``path`` names something other than a regular file, or when the
    system refuses the write (a full disk, a read-only folder: the message names the path and
    the reason; the old file, if any, is left as it was)."""
    path = check_replaceable(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.name}{TEMP_MARK}", suffix=".tmp"
        )
    except OSError as exc:
        raise _write_error(path, exc) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise _write_error(path, exc) from exc
        raise
    return path


def _write_error(path: pathlib.Path, exc: OSError) -> OutputError:
    kept = "the file there is unchanged" if path.is_file() else "nothing was written there"
    return OutputError(f"{path}: cannot write it ({exc.strerror or exc}); {kept}")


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


# --------------------------------------------------------------------------------------------
# Leftover temporary files
# --------------------------------------------------------------------------------------------


def remove_leftover_temps(out_dir, depth: int = 3) -> list[pathlib.Path]:
    """Remove the writer's temporary files (``.NAME.stagedrone-tmp-XXXX.tmp``) that a killed
    process left in ``out_dir`` and its sub-folders (``depth`` levels, links not followed).

    Call it only while holding the folder's :class:`OutputLock` (a running writer's temporary
    file is not a leftover). Returns the removed paths."""
    removed: list[pathlib.Path] = []

    def walk(folder, level):
        try:
            entries = list(os.scandir(folder))
        except OSError:
            return
        for e in entries:
            if e.is_file(follow_symlinks=False) and _TEMP_RE.match(e.name):
                with contextlib.suppress(OSError):
                    os.unlink(e.path)
                    removed.append(pathlib.Path(e.path))
            elif level < depth and e.is_dir(follow_symlinks=False):
                walk(e.path, level + 1)

    walk(out_dir, 0)
    return sorted(removed)


# --------------------------------------------------------------------------------------------
# One run per output folder
# --------------------------------------------------------------------------------------------


class OutputLocked(OutputError):
    """The output folder is being written by another run (names the folder and that run)."""


class OutputLock:
    """An exclusive, non-blocking lock on an output folder for the length of a run.

    ``with OutputLock(out, "sweep"):`` creates ``out`` if needed (refusing a path that is not a
    folder), takes ``flock`` on ``out/.stagedrone.lock`` (raising :class:`OutputLocked`, naming
    the other run, when it is held), writes this run's pid and command into it, and removes the
    writer's leftover temporary files (listed in :attr:`removed_temps`). On exit the lock file
    is removed, and so is the folder if this lock created it and nothing was written there.

    The kernel drops a ``flock`` when its process dies, so a lock file left by a killed run
    never blocks. After taking the lock the file's inode is compared with the path's, so a
    run that opened the file just before its holder removed it tries again instead of holding
    a lock on a deleted file."""

    def __init__(self, out_dir, command: str = "") -> None:
        self.out_dir = pathlib.Path(out_dir)
        self.command = command
        self.path = self.out_dir / LOCK_NAME
        self.removed_temps: list[pathlib.Path] = []
        self.created_dir = False
        self.warning: str | None = None
        self._fd: int | None = None

    def __enter__(self) -> OutputLock:
        with deferred_interrupts():
            self._acquire()
        return self

    def __exit__(self, *exc) -> None:
        with deferred_interrupts(raise_after=False):
            self.release()

    def _acquire(self) -> None:
        try:
            import fcntl
        except ImportError:  # not a POSIX system
            fcntl = None
        out = self.out_dir
        if os.path.lexists(out) and not out.is_dir():
            raise OutputError(f"--out {out}: exists and is not a folder (nothing was written)")
        if not out.exists():
            try:
                out.mkdir(parents=True)
                self.created_dir = True
            except FileExistsError:
                pass
            except OSError as exc:
                raise OutputError(
                    f"--out {out}: cannot create the folder ({exc.strerror or exc})"
                ) from None
        for _ in range(50):
            try:
                fd = os.open(
                    self.path,
                    os.O_RDWR
                    | os.O_CREAT
                    | getattr(os, "O_CLOEXEC", 0)
                    | getattr(os, "O_NOFOLLOW", 0),
                    0o644,
                )
            except OSError as exc:
                self._drop_created_dir()
                raise OutputError(
                    f"--out {out}: cannot write in this folder ({exc.strerror or exc}); "
                    "nothing was written"
                ) from None
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_nlink > 1:
                # a hard link (O_NOFOLLOW stops only a symbolic one): the lock's text would
                # overwrite the linked file
                os.close(fd)
                self._drop_created_dir()
                raise OutputError(
                    f"--out {out}: {self.path.name} is not a plain file of its own (a hard link "
                    "or a special file); remove it (nothing was written)"
                )
            try:
                if fcntl is None:
                    raise OSError("no flock on this system")
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                self._drop_created_dir()
                raise OutputLocked(
                    f"--out {out}: another stagedrone run is writing to this folder "
                    f"({holder}); wait for it to end or use another --out (nothing was written)"
                ) from None
            except OSError as exc:  # a file system without locks: go on, but say so
                self.warning = (
                    f"{out}: cannot lock the folder ({exc.strerror or exc}); two runs into it "
                    "at once would mix their outputs"
                )
                self._fd = fd
                break
            try:
                same = os.stat(self.path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._fd = fd
                break
            os.close(fd)  # its holder removed it between our open and our lock: again
        else:  # pragma: no cover - 50 lost races in a row
            raise OutputLocked(f"--out {out}: could not take the folder's lock; try again")
        stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        info = f"pid {os.getpid()}, stagedrone {self.command}, started {stamp}\n".encode()
        with contextlib.suppress(OSError):
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, info, 0)
        self.removed_temps = remove_leftover_temps(out)

    def _drop_created_dir(self) -> None:
        if self.created_dir:
            with contextlib.suppress(OSError):
                self.out_dir.rmdir()  # only when empty
            self.created_dir = False

    def release(self) -> None:
        """Remove the lock file and drop the lock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)  # while still holding it (see the class docstring)
        os.close(self._fd)
        self._fd = None
        self._drop_created_dir()


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 300, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    return text.splitlines()[0] if text else "process not known"


# --------------------------------------------------------------------------------------------
# The manifest of an output set
# --------------------------------------------------------------------------------------------


def file_sha256(path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("stagedrone_jax")
    except PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def _relative_name(out_dir: pathlib.Path, name) -> str:
    p = pathlib.Path(name)
    if p.is_absolute() or p.is_relative_to(out_dir):
        p = p.relative_to(out_dir)
    return p.as_posix()


def write_manifest(
    out_dir,
    command: str,
    config_sha256: str | None,
    names: Iterable,
    *,
    file_config_sha256: Mapping[str, str] | None = None,
    settings: Mapping | None = None,
) -> pathlib.Path:
    """Write ``out_dir/manifest.json`` (atomically; call it after the last output).

    Args:
        out_dir: the output folder.
        command: the command that made the outputs (``"sweep"``, ``"reproduce"``, ...).
        config_sha256: hash of the inputs that determine the outputs (config and options).
        names: the outputs, as paths inside ``out_dir`` or relative to it (sub-folders allowed).
        file_config_sha256: per-output config hash where outputs come from different configs
            (``reproduce``: one per case); the top-level hash applies to the others.
        settings: options of the run worth recording (JSON types).
    The document has no time stamp, so that reruns stay byte-identical."""
    out_dir = pathlib.Path(out_dir)
    per_file = dict(file_config_sha256 or {})
    files = {}
    for name in names:
        rel = _relative_name(out_dir, name)
        path = out_dir / rel
        entry = {"size_bytes": path.stat().st_size, "sha256": file_sha256(path)}
        if rel in per_file:
            entry["config_sha256"] = per_file[rel]
        files[rel] = entry
    doc = {
        "format": MANIFEST_FORMAT,
        "command": command,
        "config_sha256": config_sha256,
        "package_version": _package_version(),
        "files": dict(sorted(files.items())),
    }
    if settings is not None:
        doc["settings"] = dict(settings)
    text = json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"
    return atomic_write_text(out_dir / MANIFEST_NAME, text)


def read_manifest(out_dir) -> dict | None:
    """``out_dir/manifest.json`` as a dict, or None when it is missing or not a manifest."""
    try:
        doc = json.loads((pathlib.Path(out_dir) / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not (
        isinstance(doc, dict)
        and doc.get("format") == MANIFEST_FORMAT
        and isinstance(doc.get("files"), dict)
    ):
        return None
    return doc


def remove_manifest(out_dir) -> None:
    """Remove ``out_dir/manifest.json`` (before a run starts replacing the outputs it lists, so
    that an interrupted run leaves a set without a manifest, not a manifest that lies)."""
    path = pathlib.Path(out_dir) / MANIFEST_NAME
    if path.is_file() and not path.is_symlink():
        path.unlink()


def verify_output(out_dir, manifest: dict | None, name, config_sha256: str | None) -> str | None:
    """None when ``out_dir/name`` is as ``manifest`` lists it and was made from the config with
    hash ``config_sha256``; otherwise the reason it cannot be trusted (for a message)."""
    out_dir = pathlib.Path(out_dir)
    rel = _relative_name(out_dir, name)
    if manifest is None:
        return f"{MANIFEST_NAME} is missing or unreadable"
    entry = manifest["files"].get(rel)
    if not isinstance(entry, dict):
        return f"{MANIFEST_NAME} does not list it"
    made_from = entry.get("config_sha256", manifest.get("config_sha256"))
    if made_from != config_sha256:
        return f"{MANIFEST_NAME} lists it as made from another config"
    path = out_dir / rel
    try:
        if not path.is_file() or path.is_symlink():
            return "it is missing"
        if path.stat().st_size != entry.get("size_bytes") or file_sha256(path) != entry.get(
            "sha256"
        ):
            return f"its contents are not those {MANIFEST_NAME} records"
    except OSError as exc:
        return f"it cannot be read ({exc.strerror or exc})"
    return None


# --------------------------------------------------------------------------------------------
# Ctrl-C
# --------------------------------------------------------------------------------------------


class _InterruptState:
    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.count = 0  # SIGINTs received
        self.requested = False  # a SIGINT came: the run must end with exit code 130
        self.raised = False  # a KeyboardInterrupt for it is on its way up
        self.defer = 0  # depth of deferred_interrupts blocks


_STATE = _InterruptState()


def _in_finaliser(frame) -> bool:
    """Whether ``frame`` runs inside a ``__del__`` or a garbage-collection callback (JAX has
    one), where a raised exception is only printed as "Exception ignored" and lost."""
    import gc

    codes = {getattr(getattr(cb, "__func__", cb), "__code__", None) for cb in gc.callbacks}
    while frame is not None:
        if frame.f_code.co_name == "__del__" or frame.f_code in codes:
            return True
        frame = frame.f_back
    return False


def _on_sigint(signum, frame) -> None:
    st = _STATE
    st.count += 1
    st.requested = True
    if st.defer > 0 or st.raised:
        if st.count >= 3:
            os.write(2, b"stagedrone: interrupted three times; stopping now\n")
            os._exit(130)
        return
    if _in_finaliser(frame):  # pending: raised at the next safe point
        return
    st.raised = True
    raise KeyboardInterrupt


def _unraisable(hook):
    def unraisablehook(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            _STATE.raised = False  # swallowed by a callback: still pending, raised later
            return
        hook(unraisable)

    return unraisablehook


def install_interrupt_handler() -> Callable[[], None]:
    """Handle SIGINT as described in the module docstring; returns a function that puts the
    previous handlers back. Only from the main thread (a no-op elsewhere)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    _STATE.reset()
    old_handler = signal.signal(signal.SIGINT, _on_sigint)
    old_hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(old_hook)

    def restore(sigint=None) -> None:
        """``sigint``: the SIGINT disposition to leave (default: the previous handler). Set in
        one call, so no moment is left in which a Ctrl-C finds Python's default handler."""
        signal.signal(signal.SIGINT, old_handler if sigint is None else sigint)
        sys.unraisablehook = old_hook

    return restore


def interrupt_requested() -> bool:
    """Whether a SIGINT came since :func:`install_interrupt_handler`."""
    return _STATE.requested


def raise_if_interrupted() -> None:
    """A safe point: raise the pending :class:`KeyboardInterrupt` of a SIGINT that a callback
    swallowed (or that came inside a deferred block)."""
    if _STATE.requested and not _STATE.raised and _STATE.defer == 0:
        _STATE.raised = True
        raise KeyboardInterrupt


@contextlib.contextmanager
def deferred_interrupts(raise_after: bool = True) -> Iterator[None]:
    """Inside the block a SIGINT only sets the flag; at its end the pending interrupt is raised
    (``raise_after``), so imports and checkpoint writes are never cut in the middle."""
    _STATE.defer += 1
    try:
        yield
    finally:
        _STATE.defer -= 1
    if raise_after:
        raise_if_interrupted()
