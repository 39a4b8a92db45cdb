"""The sweep's figures drawn in a second process (app.figure_worker): the same bytes as drawn
in-process, and the in-process drawing whenever the worker cannot do it."""

import os
import pathlib
import signal
import sys
import time

import pytest
from conftest import SMALL_CASE_TOML

from stagedrone_jax.app import figure_worker
from stagedrone_jax.app.case import run_case
from stagedrone_jax.app.figure_worker import FigureWorker
from stagedrone_jax.app.plots import plot_case
from stagedrone_jax.io.config import load_config
from stagedrone_jax.io.serialize import dumps_json


@pytest.fixture(scope="module")
def doc(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "small.toml"
    path.write_text(SMALL_CASE_TOML)
    return run_case(load_config(path))


@pytest.fixture(scope="module")
def drawn_here(doc, tmp_path_factory):
    out = tmp_path_factory.mktemp("here")
    return {p.name: p.read_bytes() for p in plot_case(doc, out)}


def _files(folder: pathlib.Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _not_here(*args, **kwargs):
    raise AssertionError("drawn in the command's process, not by the worker")


def test_worker_draws_the_same_bytes(doc, drawn_here, tmp_path, monkeypatch):
    monkeypatch.setattr(figure_worker.plots, "plot_case", _not_here)
    with FigureWorker(start=True) as worker:
        assert worker._proc is not None  # it did start: the test is of the worker
        written = worker.plot_case(doc, dumps_json(doc), tmp_path)
    assert [p.name for p in written] == ["power_vs_time.png", "battery_mass_vs_stages.png"]
    assert all(p.parent == tmp_path for p in written)
    assert _files(tmp_path) == drawn_here  # no temporary files left either


def test_worker_that_cannot_start_draws_here(doc, drawn_here, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "executable", str(tmp_path / "no-such-python"))
    worker = FigureWorker(start=True)
    assert worker._proc is None
    written = worker.plot_case(doc, dumps_json(doc), tmp_path / "out")
    assert {p.name: p.read_bytes() for p in written} == drawn_here


def test_worker_that_fails_draws_here(doc, drawn_here, tmp_path):
    worker = FigureWorker(start=True)
    worker._proc.kill()  # a worker that died before the request (a crash, the OOM killer)
    worker._proc.wait()
    written = worker.plot_case(doc, dumps_json(doc), tmp_path)
    assert {p.name: p.read_bytes() for p in written} == drawn_here


@pytest.mark.slow
def test_worker_error_comes_back_with_its_traceback(tmp_path):
    """A document the plots cannot draw: the worker fails, the figures are drawn here, and here
    the same error is raised (not hidden behind the worker)."""
    bad = {"best": {"stages": 1}}
    with FigureWorker(start=True) as worker, pytest.raises(KeyError):
        worker.plot_case(bad, dumps_json(bad), tmp_path)


def test_unused_worker_writes_nothing_and_exits(tmp_path):
    worker = FigureWorker(start=True)
    proc = worker._proc
    worker.close()
    assert proc.poll() is not None  # stopped, not left behind
    assert list(tmp_path.iterdir()) == []


def _ignores_sigint(pid: int) -> bool:
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigIgn:"):
            return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
    return False


@pytest.mark.slow
@pytest.mark.skipif(not pathlib.Path("/proc/self/status").is_file(), reason="needs /proc")
def test_worker_ignores_ctrl_c(doc, drawn_here, tmp_path, monkeypatch):
    """The command decides what a Ctrl-C means: the worker is in its own process group (a
    terminal's Ctrl-C does not reach it) and ignores SIGINT sent to it, and draws when asked."""
    monkeypatch.setattr(figure_worker.plots, "plot_case", _not_here)
    with FigureWorker(start=True) as worker:
        pid = worker._proc.pid
        assert os.getpgid(pid) != os.getpgid(0)
        deadline = time.monotonic() + 60.0
        while not _ignores_sigint(pid):  # its first statement; the interpreter starts first
            assert time.monotonic() < deadline and worker._proc.poll() is None
            time.sleep(0.01)
        os.kill(pid, signal.SIGINT)
        written = worker.plot_case(doc, dumps_json(doc), tmp_path)
    assert {p.name: p.read_bytes() for p in written} == drawn_here


@pytest.mark.parametrize("value", ["off", " FALSE ", "0"])
def test_switched_off(monkeypatch, value):
    """The same values as every other STAGEDRONE_* switch (compile_cache.switched_off)."""
    monkeypatch.setenv("STAGEDRONE_FIGURE_WORKER", value)
    assert FigureWorker(start=True)._proc is None


def test_not_started_where_matplotlib_is_loaded(drawn_here):
    """A process that has drawn before (main() called again, as the tests do) draws itself:
    quicker than a second process importing matplotlib."""
    import matplotlib  # noqa: F401  (loaded by drawn_here already)

    assert FigureWorker()._proc is None
    assert FigureWorker(start=False)._proc is None


def test_started_in_a_fresh_process():
    """The command line's case: no matplotlib yet, so the worker starts."""
    import subprocess

    code = (
        "from stagedrone_jax.app.figure_worker import FigureWorker; "
        "w = FigureWorker(); print(w._proc is not None); w.close()"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.split() == ["True"], out.stderr


def test_worker_does_not_import_jax():
    """The worker starts before the command imports JAX; importing it too would double the
    start-up work instead of sharing it."""
    import subprocess

    code = (
        "import sys, stagedrone_jax.app.figure_worker as w; "
        "print('jax' in sys.modules, 'matplotlib' in sys.modules)"
    )
    env = {**os.environ, "PYTHONPATH": str(pathlib.Path(figure_worker.__file__).parents[2])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.stdout.split() == ["False", "False"], out.stderr


#: run in a fresh process (no JAX, so no threads to fork): figures drawn by forked copies
_AT_ONCE_DRIVER = r"""
import json, os, pathlib, sys
from stagedrone_jax.app import figure_worker

out = pathlib.Path(sys.argv[1])
parent = os.getpid()


def drawer(name, fail_in_copy=False, fail_here=False):
    def draw(doc, out_dir):
        if fail_in_copy and os.getpid() != parent:
            raise RuntimeError("copy fails")
        if fail_here and os.getpid() == parent:
            raise KeyError(name)
        path = out_dir / name
        path.write_text(f"{name} by {'worker' if os.getpid() == parent else 'copy'}")
        return path
    return draw


case = sys.argv[2]
if case == "order":
    draws = [drawer("a"), drawer("b"), drawer("c")]
elif case == "copy_fails":
    draws = [drawer("a"), drawer("b", fail_in_copy=True), drawer("c")]
else:
    draws = [drawer("a", fail_here=True), drawer("b"), drawer("c")]
try:
    written = figure_worker._draw_at_once(draws, {}, out)
except KeyError as exc:
    written = [f"raised KeyError {exc}"]
try:
    os.waitpid(-1, os.WNOHANG)
    left = "copies left"
except ChildProcessError:
    left = "no copies left"
print(json.dumps({"written": [str(p) for p in written], "left": left}))
"""


def _at_once(tmp_path, case):
    import json
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(pathlib.Path(figure_worker.__file__).parents[2])}
    out = subprocess.run(
        [sys.executable, "-c", _AT_ONCE_DRIVER, str(tmp_path), case],
        capture_output=True,
        text=True,
        env=env,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="drawn one after another without fork")
def test_figures_drawn_at_once_come_back_in_order(tmp_path):
    """All but the first figure are drawn by forked copies; the paths come back in the order
    drawn one after another would give, and every copy is waited for."""
    got = _at_once(tmp_path, "order")
    assert got["written"] == [str(tmp_path / n) for n in "abc"]
    assert got["left"] == "no copies left"
    assert [(tmp_path / n).read_text() for n in "abc"] == [
        "a by worker",
        "b by copy",
        "c by copy",
    ]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="drawn one after another without fork")
def test_a_figure_whose_copy_fails_is_drawn_by_the_worker(tmp_path):
    got = _at_once(tmp_path, "copy_fails")
    assert got["written"] == [str(tmp_path / n) for n in "abc"]
    assert (tmp_path / "b").read_text() == "b by worker"
    assert (tmp_path / "c").read_text() == "c by copy"


@pytest.mark.skipif(not hasattr(os, "fork"), reason="drawn one after another without fork")
def test_an_error_drawing_here_is_raised_after_the_copies_end(tmp_path):
    """The worker's own figure fails: its error is raised (the command then draws in-process
    and raises it there), and no forked copy outlives the call."""
    got = _at_once(tmp_path, "first_fails")
    assert got["written"] == ["raised KeyError 'a'"]
    assert got["left"] == "no copies left"
    assert (tmp_path / "b").read_text() == "b by copy"  # the copies finished first


@pytest.mark.skipif(os.name != "posix", reason="process groups")
def test_stopping_a_worker_stops_what_it_forked(tmp_path):
    """A worker stopped mid-draw (a Ctrl-C in the command, a timeout) takes its forked copies
    with it: nothing writes a figure after the command has gone on."""
    import subprocess

    marker = tmp_path / "child.pid"
    code = (
        "import os, time, pathlib\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"
        "    time.sleep(60); os._exit(0)\n"
        f"pathlib.Path({str(marker)!r}).write_text(str(pid))\n"
        "time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    deadline = time.monotonic() + 30.0
    while not marker.is_file() or not marker.read_text():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.01)
    child = int(marker.read_text())
    figure_worker._kill(proc)
    proc.wait(timeout=10)
    deadline = time.monotonic() + 10.0
    while pathlib.Path(f"/proc/{child}").exists() and _state(child) != "Z":
        assert time.monotonic() < deadline, "the forked copy outlived the worker"
        time.sleep(0.01)


def _state(pid: int) -> str:
    try:
        return pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "gone"
