"""Traced programs kept on disk, so a repeated command skips Python tracing as well as XLA.

The persistent compilation cache (:mod:`.compile_cache`) saves the XLA compile, but a command
still traces its program in Python first, and tracing the sweep (the BEMT inside the power
curve, the staging scans) takes longer than everything else a warm ``stagedrone sweep`` does.
:func:`call` keeps the traced program as a serialized ``jax.export`` artefact (StableHLO) in
``<compilation cache>/programs/`` and, on the next run with the same key, calls the
deserialized program instead of tracing; its compile is then a compilation-cache hit.

The key is a SHA-256 of everything that decides the traced program: the program's name and
static arguments, the structure of the arguments (the PyTree definition, which includes the
static fields of the model modules) and the shape and dtype of every array, the source of every
module of this package, the JAX and jaxlib versions, the backend, and the JAX flags that change
tracing (x64, rank promotion, matmul precision). A changed source file or JAX release is a new
key, never a stale program.

Safety, as for the compilation cache: an entry is only ever added (written to a temporary file,
then renamed); an entry that cannot be read or does not fit the call is ignored with a one-line
notice and the program is traced again. With the cache off (``STAGEDRONE_CACHE_DIR=off``,
``--no-cache``) nothing here runs. Results are byte-identical either way (tested:
tests/test_compile_cache.py).

Outputs must be nested dicts and tuples of arrays (the caller converts modules to tuples of
their fields and back, which keeps the leaves in the order ``jax.jit`` returns them, so the
compiled program is the same one): those rebuild from the list of their key paths, stored beside
the program, with no pickle.

``quick_compile=True`` compiles a program with LLVM's optimisation off (XLA's CPU backend at
optimisation level 0), for programs that run for milliseconds, so that their compile is what a
user waits for: a target-mode sweep of one design compiles in 64-80 % of the time and runs
2-3x longer (paper_7kg 4.1 -> 3.3 s and 11.6 -> 30.6 ms; benchmarks/NOTES.md section 14). Its
values differ from the optimised program's in the last bits (at most 7e-14 relative over the
shipped configs); it is the same program with and without a folder, so results stay
byte-identical either way.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import pathlib
import re
import sys

from stagedrone_jax.io.writer import atomic_write_bytes

__all__ = ["call", "folder", "set_folder"]

_FOLDER: pathlib.Path | None = None
_LOADED: dict[tuple, tuple] = {}  # (key, quick) -> (jitted program call, out paths, uses LAPACK)
_MAGIC = b"stagedrone-program-v1\n"
#: XLA compiler options of a ``quick_compile`` program (the persistent compilation cache keys
#: executables by their options, so the two kinds never share an entry)
QUICK_COMPILE_OPTIONS = {"xla_backend_optimization_level": 0}


def _options(quick: bool) -> dict | None:
    return dict(QUICK_COMPILE_OPTIONS) if quick else None


def set_folder(path: pathlib.Path | None) -> None:
    """Where programs are kept (None: off). :func:`~.compile_cache.enable_compilation_cache`
    sets it to ``<its folder>/programs``."""
    global _FOLDER
    _FOLDER = None if path is None else pathlib.Path(path)


def folder() -> pathlib.Path | None:
    return _FOLDER


@functools.cache
def _source_digest() -> str:
    """SHA-256 over the package's Python sources (path and bytes of each, sorted)."""
    root = pathlib.Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _aval(x):
    import jax

    typeof = getattr(jax, "typeof", None)  # jax >= 0.6; before: the core function
    return typeof(x) if typeof is not None else jax.core.get_aval(x)


def _key(name: str, static: dict, treedef, leaves) -> str:
    import jax
    import jaxlib

    parts = {
        "name": name,
        "static": sorted((k, repr(v)) for k, v in static.items()),
        "tree": str(treedef),
        "leaves": [repr(_aval(x)) for x in leaves],  # shape, dtype and weak type
        "source": _source_digest(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "backend": jax.default_backend(),
        "devices": jax.device_count(),
        "flags": [
            bool(jax.config.jax_enable_x64),
            str(jax.config.jax_numpy_rank_promotion),
            str(jax.config.jax_default_matmul_precision),
        ],
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def _flatten_out(tree, prefix=()):
    """[(path, array)] of nested dicts (keys sorted, as JAX flattens them) and tuples (in
    order) of arrays: the leaves in the order ``jax.jit`` itself would return them."""
    if isinstance(tree, dict):
        out = []
        for k in sorted(tree):
            if not isinstance(k, str):
                raise TypeError(f"program output key {k!r}: must be a string")
            out += _flatten_out(tree[k], (*prefix, k))
        return out
    if isinstance(tree, tuple):
        out = []
        for i, v in enumerate(tree):
            out += _flatten_out(v, (*prefix, i))
        return out
    return [(prefix, tree)]


def _unflatten_out(paths, values):
    """The nested dicts and tuples back from :func:`_flatten_out`'s paths and the values."""
    root: dict = {}
    for path, v in zip(paths, values, strict=True):
        node = root
        keys = ("", *path)
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = v

    def build(node):
        if not isinstance(node, dict):
            return node
        if node and all(isinstance(k, int) for k in node):
            return tuple(build(node[i]) for i in range(len(node)))
        return {k: build(v) for k, v in node.items()}

    return build(root[""])


def _notice(text: str) -> None:
    print(f"stagedrone: notice: {text}", file=sys.stderr)


def _load(path: pathlib.Path, n_in: int, quick: bool = False):
    import jax

    blob = path.read_bytes()
    if not blob.startswith(_MAGIC):
        raise ValueError("not a program file")
    head, _, body = blob[len(_MAGIC) :].partition(b"\n")
    meta = json.loads(head)
    # a flatbuffer is not self-checking: a cut or damaged one could deserialize to another program
    if hashlib.sha256(body).hexdigest() != meta["sha256"]:
        raise ValueError("damaged (checksum mismatch)")
    paths = [tuple(p) for p in meta["out_paths"]]
    exported = jax.export.deserialize(bytearray(body))
    if len(exported.in_avals) != n_in or len(exported.out_avals) != len(paths):
        raise ValueError("program does not fit the call")
    jitted = jax.jit(exported.call, compiler_options=_options(quick))
    return jitted, paths, bool(meta.get("lapack", True))


#: a call of an external kernel in a module's text (``stablehlo.custom_call @lapack_dgetrf_ffi``,
#: or the older ``call_target_name = "..."``); names in debug locations do not count
_CUSTOM_CALL = re.compile(r"stablehlo\.custom_call\b|\bcall_target_name\s*=")


def _uses_lapack(exported) -> bool:
    """Whether the program may call LAPACK (a linear solve, an eigenvalue routine): any call
    of an external kernel counts, LAPACK's or another's, since running a LAPACK call without
    JAX's set-up crashes the process (tested)."""
    return _CUSTOM_CALL.search(exported.mlir_module()) is not None


@contextlib.contextmanager
def _lowered_without_lapack(uses_lapack: bool):
    """Calling a deserialized program on the CPU first sets up JAX's LAPACK kernels, which
    imports SciPy's linear algebra (half a second, most of a warm sweep's program load) even
    for a program that never calls them: skipped for a program that calls no external kernel
    at all (the sweep's), done as JAX does for any other."""
    from jax._src.export import _export  # private; without the function: as JAX does

    setup = getattr(_export, "_ensure_backends_initialized", None)
    if uses_lapack or setup is None:
        yield
        return
    _export._ensure_backends_initialized = lambda platforms: None
    try:
        yield
    finally:
        _export._ensure_backends_initialized = setup


def _run(hit, leaves):
    jitted, paths, uses_lapack = hit
    with _lowered_without_lapack(uses_lapack):
        return _unflatten_out(paths, jitted(*_committed(leaves)))


def _committed(leaves):
    """The arguments placed on the default device, committed there as a stored program's own
    outputs are. ``jax.jit`` lowers a program again for committed arguments after uncommitted
    ones, and the module it lowers then is another entry of the compilation cache: a loop that
    feeds a program its own outputs (the co-design's chunks) compiled it twice, and the second
    compile of a cold closure_7kg optimize took 11-26 s per phase. Arguments already committed
    are passed as they are."""
    import jax

    device = jax.devices()[0]
    return [
        x if isinstance(x, jax.Array) and x.committed else jax.device_put(x, device) for x in leaves
    ]


def _store(path: pathlib.Path, body: bytes, paths, uses_lapack: bool) -> None:
    meta = {
        "lapack": uses_lapack,
        "out_paths": [list(p) for p in paths],
        "sha256": hashlib.sha256(body).hexdigest(),
    }
    # atomic: another run may write the same key at the same time (the same content)
    atomic_write_bytes(path, _MAGIC + json.dumps(meta).encode() + b"\n" + body)


_JITTED: dict = {}  # (fn, constants digest, static names, quick) -> jax.jit of fn, constants in


def _constants_digest(consts) -> str:
    """SHA-256 of the constants' structure and of every leaf's dtype, shape and bytes."""
    import jax
    import numpy as np

    leaves, treedef = jax.tree_util.tree_flatten(consts)
    h = hashlib.sha256(str(treedef).encode())
    for x in leaves:
        a = np.asarray(x)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _jitted(fn, consts, digest, static_names, quick: bool):
    import jax

    key = (fn, digest, static_names, quick)
    if key not in _JITTED:
        _JITTED[key] = jax.jit(
            functools.partial(fn, *consts),
            static_argnames=static_names,
            compiler_options=_options(quick),
        )
    return _JITTED[key]


def call(
    name: str,
    fn,
    args: tuple,
    static: dict,
    consts: tuple = (),
    *,
    quick_compile: bool = False,
):
    """``fn(*args, **static)`` compiled, through the program kept on disk for this key when
    there is one; without a folder, ``jax.jit(fn)`` as usual.

    ``fn`` is jit-able and returns nested dicts and tuples of arrays; ``static``: hashable
    keyword arguments; ``name`` names the program in the key and the file name (one name per
    ``fn``); ``consts``: leading arguments of ``fn`` taken as constants of the program (closed
    over, as a caller's ``jax.jit(lambda ...)`` would, so XLA folds them), keyed by their
    bytes; ``quick_compile``: compiled with :data:`QUICK_COMPILE_OPTIONS` (see the module
    docstring), with and without a folder."""
    import jax

    digest = _constants_digest(consts) if consts else ""
    if _FOLDER is None:
        return _jitted(fn, consts, digest, tuple(sorted(static)), quick_compile)(*args, **static)
    leaves, treedef = jax.tree_util.tree_flatten(args)
    key = _key(name, {**static, "constants": digest}, treedef, leaves)
    hit = _LOADED.get((key, quick_compile))
    path = _FOLDER / f"{name}-{key[:32]}.prog"
    if hit is None and path.is_file():
        try:
            hit = _load(path, len(leaves), quick_compile)
        except Exception as exc:  # damaged, half-written, another version's: trace again
            _notice(f"a stored program could not be used ({path.name}: {exc}); tracing again")
    if hit is not None:
        _LOADED[key, quick_compile] = hit
        return _run(hit, leaves)
    paths_box: list = []

    def flat(*lv):
        out = fn(*consts, *jax.tree_util.tree_unflatten(treedef, lv), **static)
        items = _flatten_out(out)
        paths_box[:] = [p for p, _ in items]
        return [v for _, v in items]

    try:
        exported = jax.export.export(jax.jit(flat))(*leaves)
    except Exception as exc:  # noqa: BLE001 - e.g. a primitive export cannot serialize
        _notice(f"{name}: no stored program ({type(exc).__name__}: {exc}); compiled as usual")
        return _jitted(fn, consts, digest, tuple(sorted(static)), quick_compile)(*args, **static)
    paths = list(paths_box)
    uses_lapack = _uses_lapack(exported)
    try:
        body = bytes(exported.serialize())
        _store(path, body, paths, uses_lapack)
        # called as a later run will call it, deserialized from the stored bytes: the module
        # it lowers to then is the one a later run compiles, so that run finds its executable
        # in the compilation cache (calling ``exported`` itself lowers to a module that differs
        # from it, and the second run of a command compiled everything once more)
        exported = jax.export.deserialize(bytearray(body))
    except (ImportError, ValueError) as exc:  # no flatbuffers; OutputError (a ValueError)
        _notice(f"a traced program could not be stored ({exc}); the next run traces again")
    jitted = jax.jit(exported.call, compiler_options=_options(quick_compile))
    _LOADED[key, quick_compile] = hit = (jitted, paths, uses_lapack)
    return _run(hit, leaves)
