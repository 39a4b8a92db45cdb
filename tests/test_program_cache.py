"""Traced programs kept on disk (io/program_cache.py): the same answer as a plain jit, a new key
for anything that changes the program, and a damaged or foreign file is never trusted.

Small functions only (each compile is milliseconds); the whole sweep through the stored program
is tests/test_compile_cache.py (subprocesses, byte-identical outputs)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.io import program_cache as pc


def _model(x, scale, *, power: int):
    return {"y": (scale * jnp.sin(x)) ** power, "parts": (x + 1.0, {"n": jnp.sum(x)})}


def _with_table(table, x):
    return {"y": jnp.interp(x, table[0], table[1])}


@pytest.fixture
def folder(tmp_path):
    before = pc.folder()
    pc.set_folder(tmp_path / "programs")
    pc._LOADED.clear()
    yield tmp_path / "programs"
    pc.set_folder(before)
    pc._LOADED.clear()


def _same(a, b):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for u, v in zip(la, lb, strict=True):
        assert np.asarray(u).dtype == np.asarray(v).dtype
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


def test_flatten_round_trip_keeps_dicts_and_tuples():
    tree = {"b": (1, 2, {"z": 3, "a": 4}), "a": 5}
    items = pc._flatten_out(tree)
    assert [p for p, _ in items] == [("a",), ("b", 0), ("b", 1), ("b", 2, "a"), ("b", 2, "z")]
    assert pc._unflatten_out([p for p, _ in items], [v for _, v in items]) == tree


def test_stored_program_gives_the_plain_jit_answer_and_is_reused(folder, capsys):
    x = jnp.linspace(0.0, 1.0, 7)
    args, static = (x, 2.5), {"power": 3}
    plain = jax.jit(_model, static_argnames=("power",))(*args, **static)
    first = pc.call("model", _model, args, static)  # traced, exported and stored
    [stored] = list(folder.iterdir())
    assert stored.name.startswith("model-") and stored.suffix == ".prog"
    pc._LOADED.clear()  # as a new process: read back from the file
    second = pc.call("model", _model, args, static)
    _same(first, plain)
    _same(second, plain)
    assert "notice" not in capsys.readouterr().err
    assert len(list(folder.iterdir())) == 1  # the second call added nothing


def test_a_program_fed_its_own_outputs_compiles_once(folder):
    """A stored program's outputs are committed to the device; called again with them (a loop
    over chunks) it must reuse its compiled executable, not lower and compile a second one."""

    def step(x, n):
        return {"x": 0.5 * x + n, "n": n + 1.0}

    state = {"x": jnp.linspace(0.0, 1.0, 5), "n": jnp.zeros(())}  # uncommitted, as made
    plain = state
    for _ in range(3):
        state = pc.call("step", step, (state["x"], state["n"]), {})
        plain = jax.jit(step)(plain["x"], plain["n"])
    [(jitted, _, _)] = pc._LOADED.values()
    assert jitted._cache_size() == 1
    _same(state, plain)


def test_every_part_of_the_key_makes_a_new_program(folder, monkeypatch):
    x = jnp.linspace(0.0, 1.0, 7)
    pc.call("model", _model, (x, 2.5), {"power": 3})
    pc.call("model", _model, (x, 2.5), {"power": 2})  # a static argument
    pc.call("model", _model, (jnp.linspace(0.0, 1.0, 8), 2.5), {"power": 3})  # a shape
    pc.call("model", _model, (x.astype(jnp.float32), 2.5), {"power": 3})  # a dtype
    pc.call("model", _model, (x, np.float64(2.5)), {"power": 3})  # weak vs strong type
    monkeypatch.setattr(pc, "_source_digest", lambda: "an edited source")
    pc.call("model", _model, (x, 2.5), {"power": 3})  # the package's source
    assert len(list(folder.iterdir())) == 6


def test_constants_are_part_of_the_program_and_of_the_key(folder):
    t1 = (jnp.array([0.0, 1.0]), jnp.array([0.0, 10.0]))
    t2 = (jnp.array([0.0, 1.0]), jnp.array([0.0, 20.0]))
    x = jnp.asarray(0.25)
    a = pc.call("table", _with_table, (x,), {}, (t1,))
    b = pc.call("table", _with_table, (x,), {}, (t2,))
    assert float(a["y"]) == 2.5 and float(b["y"]) == 5.0
    assert len(list(folder.iterdir())) == 2
    # a constant is folded into the program: one input, not three
    pc._LOADED.clear()
    jitted, _, _ = pc._load(next(iter(folder.iterdir())), 1)
    assert jitted is not None


@pytest.mark.parametrize(
    "damage",
    [
        lambda b: b[: len(b) // 2],  # cut short (a run killed while writing)
        lambda b: b[:-40] + b"\x00" * 40,  # garbage inside the program
        lambda b: b"not a program at all",
    ],
)
def test_a_damaged_program_is_never_trusted(folder, capsys, damage):
    x = jnp.linspace(0.0, 1.0, 7)
    good = pc.call("model", _model, (x, 2.5), {"power": 3})
    [path] = list(folder.iterdir())
    path.write_bytes(damage(path.read_bytes()))
    pc._LOADED.clear()
    again = pc.call("model", _model, (x, 2.5), {"power": 3})
    _same(again, good)
    assert "a stored program could not be used" in capsys.readouterr().err
    pc._LOADED.clear()  # and it was stored anew
    pc.call("model", _model, (x, 2.5), {"power": 3})
    assert "notice" not in capsys.readouterr().err


def test_off_is_a_plain_jit_and_writes_nothing(tmp_path):
    before = pc.folder()
    pc.set_folder(None)
    try:
        x = jnp.linspace(0.0, 1.0, 7)
        out = pc.call("model", _model, (x, 2.5), {"power": 3})
        _same(out, jax.jit(_model, static_argnames=("power",))(x, 2.5, power=3))
    finally:
        pc.set_folder(before)
    assert not any(tmp_path.iterdir())


def _quick_model(x, scale, *, power: int):  # its own function: a jit cache of its own
    return _model(x, scale, power=power)


@pytest.mark.parametrize("stored", [True, False])
def test_quick_compile_passes_its_options_stored_or_not(tmp_path, monkeypatch, stored):
    """``quick_compile`` compiles with QUICK_COMPILE_OPTIONS on both paths (an option XLA does not
    know makes that compile fail, and only that one), and its values are the optimised ones to
    rounding."""
    before = pc.folder()
    pc.set_folder(tmp_path / "programs" if stored else None)
    pc._LOADED.clear()
    pc._JITTED.clear()
    try:
        x = jnp.linspace(0.0, 1.0, 7)
        args, static = (x, 2.5), {"power": 3}
        plain = pc.call("quick_model", _quick_model, args, static)
        quick = pc.call("quick_model", _quick_model, args, static, quick_compile=True)
        leaves = jax.tree_util.tree_leaves
        for u, v in zip(leaves(quick), leaves(plain), strict=True):
            np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=1e-12, atol=0)
        pc._LOADED.clear()
        pc._JITTED.clear()
        monkeypatch.setattr(pc, "QUICK_COMPILE_OPTIONS", {"xla_no_such_option": 1})
        pc.call("quick_model", _quick_model, args, static)  # not quick: not affected
        with pytest.raises(Exception, match="xla_no_such_option"):
            pc.call("quick_model", _quick_model, args, static, quick_compile=True)
    finally:
        pc.set_folder(before)
        pc._LOADED.clear()
        pc._JITTED.clear()


def test_quick_compile_gives_the_same_bits_with_and_without_a_folder(tmp_path):
    x = jnp.linspace(0.0, 1.0, 7)
    before = pc.folder()
    outs = []
    try:
        for f in (None, tmp_path / "programs", tmp_path / "programs"):  # off, stored, loaded
            pc.set_folder(f)
            pc._LOADED.clear()
            outs.append(pc.call("model", _model, (x, 2.5), {"power": 3}, quick_compile=True))
    finally:
        pc.set_folder(before)
        pc._LOADED.clear()
    _same(outs[0], outs[1])
    _same(outs[0], outs[2])


def _solve(a, b):
    return {"x": jnp.linalg.solve(a, b)}


def test_lapack_flag_marks_programs_that_call_lapack(folder):
    """The stored flag that lets a program skip JAX's LAPACK set-up: set for a linear solve,
    not for elementwise work (checked on what is stored, not on the function; this test's own
    name, which says "lapack", is in both modules' debug locations)."""
    import json

    a = jnp.array([[3.0, 1.0], [1.0, 2.0]])
    b = jnp.array([9.0, 8.0])
    x = pc.call("solve", _solve, (a, b), {})["x"]
    np.testing.assert_allclose(np.asarray(x), [2.0, 3.0], rtol=1e-12)  # 3*2+3 = 9, 2+2*3 = 8
    pc.call("model", _model, (jnp.linspace(0.0, 1.0, 5), 2.0), {"power": 2})

    def flag(prefix):
        [p] = [p for p in folder.iterdir() if p.name.startswith(prefix)]
        head = p.read_bytes()[len(pc._MAGIC) :].partition(b"\n")[0]
        return json.loads(head)["lapack"]

    assert flag("solve-") is True
    assert flag("model-") is False


_LAPACK_CHILD = """
import json, sys
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from stagedrone_jax.io import program_cache as pc
sys.path.insert(0, sys.argv[2])
import test_program_cache as t
pc.set_folder(sys.argv[1])
out = {}
y = pc.call("model", t._model, (jnp.linspace(0.0, 1.0, 5), 2.0), {"power": 2})
out["model"] = np.asarray(y["y"]).tolist()
out["scipy_after_model"] = "scipy.linalg" in sys.modules
x = pc.call("solve", t._solve, (jnp.array([[3.0, 1.0], [1.0, 2.0]]), jnp.array([9.0, 8.0])), {})
out["solve"] = np.asarray(x["x"]).tolist()
print(json.dumps(out))
"""


@pytest.mark.slow
def test_stored_programs_run_in_a_new_process_with_and_without_lapack(tmp_path):
    """In a fresh process (LAPACK not yet set up): a stored elementwise program loads without
    SciPy's linear algebra, and a stored linear solve still gets its kernels and the right
    answer. The first process stores, the second loads."""
    import json
    import pathlib
    import subprocess
    import sys

    here = str(pathlib.Path(__file__).parent)
    runs = [
        json.loads(
            subprocess.run(
                [sys.executable, "-c", _LAPACK_CHILD, str(tmp_path), here],
                capture_output=True,
                text=True,
                check=True,
            ).stdout.splitlines()[-1]
        )
        for _ in range(2)
    ]
    assert len(list(tmp_path.glob("*.prog"))) == 2
    for run in runs:
        np.testing.assert_allclose(run["solve"], [2.0, 3.0], rtol=1e-12)
        expected = ((2.0 * np.sin(np.linspace(0.0, 1.0, 5))) ** 2).tolist()
        np.testing.assert_allclose(run["model"], expected, rtol=1e-14)
    assert runs[1]["scipy_after_model"] is False  # loaded, not traced: no LAPACK set-up


class _Called(Exception):
    pass


def _spy(calls):
    def fake(name, fn, args, static, consts=(), *, quick_compile=False):
        calls.append((name, quick_compile))
        raise _Called

    return fake


def test_the_commands_sweep_is_compiled_quickly_and_the_rotor_points_are_not(monkeypatch):
    """The commands' target-mode sweep of one design (app.case.stored_sweep) asks for
    ``quick_compile``, the max-endurance sweep (an allocation solve per stage count) does not.
    ``stagedrone rotor`` does not: its JSON carries every digit, which the unoptimised program
    changes in the last ones (about 1e-15), and a rotor point compiles quickly anyway."""
    from stagedrone_jax import cli
    from stagedrone_jax._resources import CONFIGS_DIR
    from stagedrone_jax.app import case
    from stagedrone_jax.io.builders import build_models
    from stagedrone_jax.io.config import load_config

    calls: list = []
    monkeypatch.setattr(pc, "call", _spy(calls))
    cfg = load_config(CONFIGS_DIR / "paper_7kg.toml")
    models = build_models(cfg)
    with pytest.raises(_Called):
        case.stored_sweep(models, 1.0, np.asarray([1]), mode="target", max_stages=3)
    with pytest.raises(_Called):  # runs for 0.3-1 s: compiled as usual
        case.stored_sweep(models, 0.0, np.asarray([1]), mode="max_endurance", max_stages=3)
    # the command reports the spy's exception as an internal error, after the call is recorded
    assert cli.main(["rotor", str(CONFIGS_DIR / "paper_7kg.toml"), "--rpm", "3000"]) != 0
    assert calls == [("evaluate_sweep", True), ("evaluate_sweep", False), ("rotor_at_rpm", False)]
