"""A command's figures drawn in a second process, started before the first one imports JAX.

Importing matplotlib and drawing the two figures of ``stagedrone sweep`` takes about as long as
everything else a warm sweep does after importing JAX (both are single-threaded Python work).
:class:`FigureWorker` starts ``python -m stagedrone_jax.app.figure_worker`` at the start of the
command: it imports matplotlib on the other core while this process imports JAX and computes,
draws a made-up sweep's figures into a temporary folder (matplotlib's first-use work: the
mathtext parser, fonts, text caches), then waits for the document on its standard input and
draws from the same JSON text that becomes ``sweep.json``: the figures at once, all but the
first in forked copies of itself (the command waits idle meanwhile). The figures are the ones
:func:`~.plots.plot_case` draws in-process, byte for byte (tested), written atomically.

Nothing depends on the worker: if it cannot start, dies or answers anything but the list of
the files it wrote, the figures are drawn here as before (a worker that raised gives the same
error here, with its traceback). The worker runs in its own process group and ignores Ctrl-C:
the command decides, and stops it by closing the pipe or killing it. A command that ends
without asking for figures closes the pipe, and the worker exits without writing anything.
``STAGEDRONE_FIGURE_WORKER=off`` (or any value :func:`~stagedrone_jax.io.compile_cache.switched_off`
accepts) draws in the command's own process.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys

from stagedrone_jax.app import plots  # matplotlib itself only when a figure is made
from stagedrone_jax.io.compile_cache import switched_off

__all__ = ["FigureWorker"]

#: the worker's start: Ctrl-C ignored before anything is imported
_BOOT = (
    "import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "import runpy; runpy.run_module('stagedrone_jax.app.figure_worker', run_name='__main__')"
)

#: longest wait for the worker's figures before drawing them here instead
_TIMEOUT_S = 600.0


class FigureWorker:
    """A started worker process (or none, when it could not start): use as a context manager,
    which stops it on the way out."""

    def __init__(self, start: bool | None = None) -> None:
        """``start``: None starts the worker unless this process has imported matplotlib
        already (then drawing here is quicker than a second process importing it: the case of
        ``main()`` called again in one process, as the tests do); True always, False never."""
        self._proc: subprocess.Popen | None = None
        if switched_off(os.environ.get("STAGEDRONE_FIGURE_WORKER")):
            return
        if start is False or (start is None and "matplotlib" in sys.modules):
            return
        env = dict(os.environ)
        # the worker imports this very copy of the package (a worktree, PYTHONPATH, a venv)
        root = str(pathlib.Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _BOOT],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                env=env,
                text=True,
                encoding="utf-8",
                # its own process group: a Ctrl-C in the terminal is the command's to handle
                start_new_session=os.name == "posix",
            )
        except OSError:
            self._proc = None

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the worker if it is still running (it has written nothing unless asked)."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if proc.poll() is None:
            _kill(proc)
        try:
            proc.communicate(timeout=10.0)
        except (OSError, ValueError, subprocess.TimeoutExpired):
            pass

    def plot_case(self, doc: dict, doc_json: str, out_dir) -> list[pathlib.Path]:
        """:func:`~.plots.plot_case` of ``doc`` into ``out_dir``; ``doc_json`` is ``doc`` as
        :func:`~stagedrone_jax.io.serialize.dumps_json` writes it (what the worker reads)."""
        out_dir = pathlib.Path(out_dir)
        names = self._ask({"job": "plot_case", "out_dir": str(out_dir.resolve())}, doc_json)
        if names is None:
            return plots.plot_case(doc, out_dir)
        return [out_dir / n for n in names]

    def _ask(self, request: dict, payload: str) -> list[str] | None:
        proc, self._proc = self._proc, None
        if proc is None:
            return None
        try:
            stdout, _ = proc.communicate(json.dumps(request) + "\n" + payload, timeout=_TIMEOUT_S)
        except (OSError, ValueError, subprocess.TimeoutExpired):
            _kill(proc)
            proc.communicate()
            return None
        if proc.returncode != 0:
            return None
        try:
            names = json.loads(stdout.strip().splitlines()[-1])["written"]
        except (ValueError, IndexError, KeyError, TypeError):
            return None
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            return None
        return names


def _kill(proc: subprocess.Popen) -> None:
    """Kill a running worker and the copies it forked to draw (its process group: it leads its
    own session on POSIX), so that no figure is written after the command has gone on."""
    if os.name == "posix":
        try:
            os.killpg(proc.pid, signal.SIGKILL)
            return
        except OSError:
            pass
    proc.kill()


def _warm_up() -> None:
    """Draw and save a made-up sweep's figures, thrown away, while the command computes.

    Half of drawing the real ones is first-use work that does not depend on the numbers:
    matplotlib's imports, the mathtext parser built for the log axis' tick labels (0.17 s),
    font and glyph loading, the text-size caches. Done here, ahead of the request, it leaves
    only the drawing itself for the command to wait on. Caches do not change what is drawn:
    the figures are byte-identical to those drawn in a fresh process (tested)."""
    import tempfile

    counts = list(range(1, 501))
    rows = [
        {"start_min": 10.0 * k, "duration_min": 10.0, "power_W": 600.0 - 20.0 * k} for k in range(3)
    ]
    doc = {
        "case": "warm-up",
        "mode": "target",
        "best": {"stages": 3},
        "stage_counts": counts,
        "feasible": [2 <= c <= 20 for c in counts],
        "total_battery_mass_kg": [None if c == 1 else 5.0 + 0.02 * c for c in counts],
        "inputs": {"battery_budget_kg": 5.25},
        "power_vs_time": {"1": rows[:1], "2": rows[:2]},
        "best_stages_detail": rows,
    }
    with tempfile.TemporaryDirectory(prefix="stagedrone-figure-warm-up-") as tmp:
        plots.plot_case(doc, pathlib.Path(tmp))


def _draw_at_once(draws: list, doc: dict, out_dir: pathlib.Path) -> list[pathlib.Path]:
    """``[draw(doc, out_dir) for draw in draws]``, all but the first drawn by forked copies of
    this process at the same time (the command waits idle meanwhile, so both cores are free).

    A copy shares the warm-up's caches and draws what this process would, byte for byte, and
    answers with the path it wrote through a pipe. One that fails is drawn again here, so an
    error is raised here, with its traceback. Without ``os.fork`` (Windows) they are drawn one
    after another."""
    if not hasattr(os, "fork") or len(draws) < 2:
        return [draw(doc, out_dir) for draw in draws]
    forked = []
    for draw in draws[1:]:
        read_end, write_end = os.pipe()
        pid = os.fork()
        if pid == 0:  # the copy: draw one figure, answer, leave without Python's shutdown
            code = 1
            try:
                os.close(read_end)
                path = draw(doc, out_dir)
                with os.fdopen(write_end, "wb") as answer:
                    answer.write(os.fsencode(path))
                code = 0
            finally:
                os._exit(code)
        os.close(write_end)
        forked.append((pid, read_end))
    try:
        first = draws[0](doc, out_dir)
    finally:  # the copies are waited for even when this one failed: none outlives the worker
        answers = [_answer(pid, read_end) for pid, read_end in forked]
    return [first] + [
        path if path is not None else draw(doc, out_dir)
        for draw, path in zip(draws[1:], answers, strict=True)
    ]


def _answer(pid: int, read_end: int) -> pathlib.Path | None:
    """The path a forked copy wrote, or None if it failed."""
    with os.fdopen(read_end, "rb") as answer:
        text = answer.read()
    _, status = os.waitpid(pid, 0)
    ok = os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0 and text
    return pathlib.Path(os.fsdecode(text)) if ok else None


def _serve() -> int:
    """The worker: import matplotlib now, then draw what the first line of standard input asks
    for (nothing on an empty input)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _warm_up()
    head = sys.stdin.readline()
    if not head.strip():
        return 0
    request = json.loads(head)
    doc = json.loads(sys.stdin.read())
    if request["job"] != "plot_case":
        raise ValueError(f"unknown job {request['job']!r}")
    out_dir = pathlib.Path(request["out_dir"])
    written = _draw_at_once(plots.case_figures(doc), doc, out_dir)
    print(json.dumps({"written": [str(p.relative_to(out_dir)) for p in written]}))
    return 0


if __name__ == "__main__":
    code = _serve()
    # the figures are written and closed and the answer is printed: Python's own shutdown
    # (freeing matplotlib's objects one by one, a tenth of a second or more) is what the
    # command would wait for next, since it reads the answer up to the end of the pipe
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
