"""The input and output edge under attack (issue 17): two runs on one --out, the manifest that
--resume checks, temporary files left by kill -9, Ctrl-C anywhere, and config files a hostile
user might write (a byte order mark, relative paths, control characters, huge values)."""

from __future__ import annotations

import contextlib
import gc
import hashlib
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time

import pytest
from conftest import REPO
from conftest import SMALL_CASE_TOML as SMALL

from stagedrone_jax.cli import main
from stagedrone_jax.io import writer
from stagedrone_jax.io.config import ConfigError, load_config
from stagedrone_jax.io.config.toml_out import config_sha256, config_to_toml

POLAR_FILE = REPO / "stagedrone_jax" / "data" / "polars" / "naca0012_ccblade.txt"

#: a second process that holds the lock on a folder until its stdin closes
HOLDER = (
    "import sys\n"
    "from stagedrone_jax.io.writer import OutputLock\n"
    "with OutputLock(sys.argv[1], 'holder-test'):\n"
    "    print('locked', flush=True)\n"
    "    sys.stdin.read()\n"
)


def _holder(folder):
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(folder)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "locked"
    return proc


@pytest.fixture
def small_cfg(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


# ---- 1. two runs on one --out ----------------------------------------------------------------


@pytest.mark.parametrize("command", ["sweep", "reproduce", "optimize", "fit-battery"])
def test_a_second_run_on_a_locked_folder_exits_2_naming_the_other(
    command, small_cfg, tmp_path, capsys
):
    out = tmp_path / "out"
    other = _holder(out)
    try:
        argv = {
            "sweep": ["sweep", str(small_cfg)],
            "reproduce": ["reproduce", "--no-progress", "--cases-only"],
            "optimize": ["optimize", str(small_cfg), "--no-progress"],
            "fit-battery": [
                "fit-battery",
                str(REPO / "stagedrone_jax" / "data" / "batteries" / "lipo_packs_droneapp.csv"),
            ],
        }[command]
        assert main([*argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert str(out) in err and f"pid {other.pid}" in err and "another stagedrone run" in err
        assert sorted(p.name for p in out.iterdir()) == [writer.LOCK_NAME]  # nothing written
    finally:
        other.stdin.close()
        other.wait(10)
    assert not out.exists()  # the holder made the folder and removed it: nothing in it


def test_a_lock_left_by_a_killed_run_does_not_block(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    other = _holder(out)
    other.kill()  # SIGKILL: no cleanup, the lock file stays
    other.wait(10)
    other.stdout.close()
    other.stdin.close()
    assert (out / writer.LOCK_NAME).is_file()
    with writer.OutputLock(out, "test") as lock:
        assert f"pid {os.getpid()}" in (out / writer.LOCK_NAME).read_text()
        assert lock.removed_temps == []
    assert not (out / writer.LOCK_NAME).exists() and out.is_dir()


def test_lock_refuses_a_file_and_an_unwritable_folder(tmp_path):
    afile = tmp_path / "f"
    afile.write_text("keep")
    with pytest.raises(writer.OutputError, match="not a folder"), writer.OutputLock(afile):
        pass
    assert afile.read_text() == "keep"
    blocked = tmp_path / "blocked"
    (blocked / writer.LOCK_NAME).mkdir(parents=True)  # the lock cannot be opened: refused
    with pytest.raises(writer.OutputError, match="cannot write in this folder"):
        with writer.OutputLock(blocked):
            pass
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):  # root writes anyway
            pytest.skip("running as root")
        with pytest.raises(writer.OutputError, match="cannot write"), writer.OutputLock(ro):
            pass
    finally:
        ro.chmod(0o700)
    assert afile.read_text() == "keep"


# ---- 2 + 3. manifest and leftover temporary files (the sweep one: tests/test_writer.py) ----


def test_an_interrupted_force_rerun_leaves_no_manifest_over_a_mixed_set(
    small_cfg, tmp_path, monkeypatch
):
    """The manifest of the old set goes before anything of it is replaced: a run killed half
    way leaves a set without a manifest (visibly unverified), never one whose manifest lies."""
    from stagedrone_jax.app import case as case_app

    out = tmp_path / "o"
    out.mkdir()
    (out / "sweep.json").write_text("{}")
    (out / "power_vs_time.png").write_bytes(b"old case")
    writer.write_manifest(out, "sweep", "0" * 64, ["sweep.json", "power_vs_time.png"])

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(case_app, "run_case", interrupted)
    assert main(["sweep", str(small_cfg), "--out", str(out), "--force"]) == 130
    assert not (out / "manifest.json").exists()
    assert (out / "power_vs_time.png").read_bytes() == b"old case"
    assert not (out / writer.LOCK_NAME).exists()


def test_remove_leftover_temps_only_takes_the_writers_names(tmp_path):
    deep = tmp_path / "case" / "sections"
    deep.mkdir(parents=True)
    ours = [tmp_path / ".a.json.stagedrone-tmp-abc.tmp", deep / ".b.md.stagedrone-tmp-x_1.tmp"]
    keep = [tmp_path / ".a.json.stagedrone-tmp-abc.tmp.bak", tmp_path / "a.stagedrone-tmp-a.tmp"]
    for p in ours + keep:
        p.write_text("x")
    assert writer.remove_leftover_temps(tmp_path) == sorted(ours)
    assert all(p.exists() for p in keep) and not any(p.exists() for p in ours)
    # the writer's own temporary names are of that form
    seen = []
    writer.atomic_write(tmp_path / "z.txt", lambda fh: seen.extend(os.listdir(tmp_path)))
    assert any(writer._TEMP_RE.match(n) for n in seen)


@pytest.mark.slow  # three small cases compiled and run: about 6 s on an idle 2-core machine
def test_reproduce_resume_recomputes_an_output_it_did_not_write(tmp_path, capsys, monkeypatch):
    """Another case's sweep.json copied into a finished case's folder is not reported as that
    case's result: the manifest's hash does not match, so --resume runs the case again."""
    from stagedrone_jax.app import reproduce

    cases = ["paper_7kg", "jain2020_verification"]
    monkeypatch.setattr(reproduce, "CASES", cases)
    calls = []
    real_run_case = reproduce.run_case
    monkeypatch.setattr(
        reproduce, "run_case", lambda cfg: calls.append(cfg.case.name) or real_run_case(cfg)
    )
    out = tmp_path / "r"
    small = ["--max-stages", "3", "--no-progress", "--cases-only"]
    assert main(["reproduce", "--out", str(out), *small]) == 0
    own = (out / "paper_7kg" / "sweep.json").read_bytes()
    report = (out / "REPRODUCTION.md").read_bytes()
    shutil.copy(out / "jain2020_verification" / "sweep.json", out / "paper_7kg" / "sweep.json")
    capsys.readouterr()
    calls.clear()
    assert main(["reproduce", "--out", str(out), "--resume", *small]) == 0
    err = capsys.readouterr().err
    assert calls == ["paper_7kg"]  # only the tampered case ran again
    assert "paper_7kg" in err and "not trusted" in err and "running paper_7kg again" in err
    assert (out / "paper_7kg" / "sweep.json").read_bytes() == own
    assert (out / "REPRODUCTION.md").read_bytes() == report
    man = json.loads((out / "manifest.json").read_text())
    assert man["files"]["paper_7kg/sweep.json"]["sha256"] == hashlib.sha256(own).hexdigest()
    assert "REPRODUCTION.md" in man["files"]


def test_optimize_resume_never_overwrites_outputs_it_cannot_verify(small_cfg, tmp_path, capsys):
    out = tmp_path / "opt"
    out.mkdir()
    other_doc = {"case": "someone else", "objective": "endurance_min", "sense": "maximise"}
    (out / "optimize.json").write_text(json.dumps({**other_doc, "optimizer_beats_grid": True}))
    (out / "optimized.toml").write_text("# mine\n")
    argv = ["optimize", str(small_cfg), "--out", str(out), "--resume", "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "no optimize_checkpoint.npz" in err and "--force" in err and "manifest" in err
    assert (out / "optimized.toml").read_text() == "# mine\n"
    # the same files listed by a manifest of this config: trusted, nothing redone
    writer.write_manifest(
        out, "optimize", config_sha256(load_config(small_cfg)), ["optimize.json", "optimized.toml"]
    )
    assert main(argv) == 0
    assert "verified" in capsys.readouterr().err
    assert (out / "optimized.toml").read_text() == "# mine\n"


@pytest.mark.parametrize("damage", ["truncated", "wrong shape", "missing array", "text"])
def test_a_damaged_optimize_checkpoint_is_exit_2_before_any_work(
    damage, small_cfg, tmp_path, monkeypatch, capsys
):
    import numpy as np

    from stagedrone_jax.app import optimize as optimize_app

    def no_grid(*args, **kwargs):  # the checks come first: no computation may start
        raise AssertionError("the grid search ran on a damaged checkpoint")

    monkeypatch.setattr(optimize_app, "grid_search", no_grid)
    out = tmp_path / "o"
    out.mkdir()
    ck = out / optimize_app.CHECKPOINT_NAME
    fp = optimize_app._fingerprint(load_config(small_cfg))
    good = {
        "fingerprint": np.asarray(fp),
        "grid_objective": np.asarray(1.0),
        "grid_design": np.ones(4),
        "grid_n_stages": np.asarray(2),
        "grid_fractions": np.ones(8) / 8,
        "grid_n_evaluations": np.asarray(10),
        "grid_n_power_curves": np.asarray(1),
    }
    if damage == "wrong shape":
        good["grid_design"] = np.ones(3)
    elif damage == "missing array":
        del good["grid_fractions"]
    np.savez(ck, **good)
    if damage == "truncated":
        ck.write_bytes(ck.read_bytes()[:100])
    elif damage == "text":
        ck.write_text("not an archive")
    argv = ["optimize", str(small_cfg), "--out", str(out), "--resume", "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert str(ck) in err and "--force" in err and "report it" not in err
    words = {"wrong shape": "grid_design has shape (3,)", "missing array": "grid_fractions is"}
    assert words.get(damage, "cannot read the checkpoint") in err


@pytest.mark.parametrize(
    "edit", [{"completed": 5}, {"completed": [1]}, {"config_sha256": []}, {"settings": "x"}]
)
def test_a_damaged_reproduce_checkpoint_is_exit_2(edit, tmp_path, capsys):
    from stagedrone_jax.app import reproduce

    out = tmp_path / "r"
    out.mkdir()
    ck = {"format": reproduce.CHECKPOINT_FORMAT, "completed": [], "settings": {}, **edit}
    (out / reproduce.CHECKPOINT).write_text(json.dumps(ck))
    assert main(["reproduce", "--out", str(out), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "damaged checkpoint" in err and next(iter(edit)) in err and "report it" not in err


# ---- 4. Ctrl-C -------------------------------------------------------------------------------


def _sigint_here():
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(10000):  # the Python-level handler runs in here
        pass


@pytest.mark.parametrize("where", ["__del__", "weakref callback", "gc callback"])
def test_a_ctrl_c_in_a_finaliser_or_callback_still_ends_with_130(where, monkeypatch, capsys):
    """A SIGINT that lands in a finaliser or a callback (as in JAX's garbage-collection
    callback) is "Exception ignored" by Python and lost; here it stays pending, is raised at
    the next safe point, and the run ends with 130 (not 0), one line, no traceback."""
    import weakref

    import stagedrone_jax.cli as cli

    class Finalised:
        def __del__(self):
            _sigint_here()

    class Target:
        pass

    reached = []

    def command(args):
        if where == "__del__":
            Finalised()  # collected at once: the signal lands in __del__
        elif where == "gc callback":  # like JAX's _xla_gc_callback

            def on_gc(phase, info):
                if phase == "start":
                    _sigint_here()

            gc.callbacks.append(on_gc)
            try:
                gc.collect()
            finally:
                gc.callbacks.remove(on_gc)
        else:
            target = Target()
            ref = weakref.ref(target, lambda r: _sigint_here())
            del target  # the callback runs here; an exception there would be swallowed
            assert ref() is None
        reached.append("after the callback")  # the run goes on to a safe point ...
        writer.raise_if_interrupted()  # ... where the interrupt is raised
        reached.append("after the safe point")
        return 0

    monkeypatch.setattr(cli, "cmd_init", command)
    # the handler the process had (Python's default, or SIG_IGN where the suite was started in
    # the background by a shell without job control) must be the one put back
    before = signal.getsignal(signal.SIGINT)
    assert cli.main(["init", "x.toml"]) == 130
    err = capsys.readouterr().err
    assert reached == ["after the callback"]
    assert "interrupted" in err and "Exception ignored" not in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert signal.getsignal(signal.SIGINT) is before  # put back


def test_an_interrupted_optimize_prints_the_exact_resume_command(
    small_cfg, tmp_path, monkeypatch, capsys
):
    import shlex

    from stagedrone_jax.app import optimize as optimize_app

    def interrupted(cfg, out, *, resume, progress):
        (out / optimize_app.CHECKPOINT_NAME).write_bytes(b"saved")  # as after a chunk
        raise KeyboardInterrupt

    monkeypatch.setattr(optimize_app, "run_optimize", interrupted)
    out = tmp_path / "o p"  # a space: the command must quote it
    argv = ["--no-cache", "optimize", str(small_cfg), "--out", str(out), "--no-progress"]
    assert main(argv) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "checkpoint.npz is saved" in err[0]
    resume = shlex.split(err[0].split("continue with: ", 1)[1])
    assert resume == [
        "stagedrone",
        "--no-cache",
        "optimize",
        str(small_cfg),
        "--out",
        str(out),
        "--resume",
        "--no-progress",
    ]
    assert not (out / writer.LOCK_NAME).exists()


def test_deferred_interrupts_raise_at_the_end_of_the_block():
    restore = writer.install_interrupt_handler()
    try:
        reached = []
        with pytest.raises(KeyboardInterrupt):
            with writer.deferred_interrupts():
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(10000):
                    pass
                reached.append("end of block")  # not cut in the middle
        assert reached == ["end of block"] and writer.interrupt_requested()
    finally:
        restore()


def test_a_third_ctrl_c_while_stopping_exits_at_once():
    """Stopping (a checkpoint being written) cannot be cut short by a second Ctrl-C, but a
    third ends the process at once with 130: every file is atomic, nothing half-written."""
    child = (
        "import os, signal, sys, time\n"
        "from stagedrone_jax.io import writer\n"
        "writer.install_interrupt_handler()\n"
        "with writer.deferred_interrupts(raise_after=False):\n"
        "    for k in range(3):\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "        time.sleep(0.05)\n"
        "        print('survived', k + 1, flush=True)\n"
        "print('not reached', flush=True)\n"
    )
    run = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=60)
    assert run.returncode == 130
    assert run.stdout.split("\n")[:2] == ["survived 1", "survived 2"]
    assert "not reached" not in run.stdout and "three times" in run.stderr


#: runs the command line in a child that says when it is about to call main: a SIGINT before
#: that lands in the interpreter's own start-up (site.py), which no program can handle
READY_DRIVER = (
    "import sys\n"
    "from stagedrone_jax.cli import run\n"
    "print('ready', file=sys.stderr, flush=True)\n"
    "run()\n"  # the real entry point: its end ignores a late Ctrl-C
)


def test_a_command_that_ends_the_process_leaves_ctrl_c_ignored_not_default(tmp_path):
    """The random-moment test found a complete reproduce ended by signal -2: its SIGINT came
    after main had put Python's default handler back, whose KeyboardInterrupt nobody caught.
    The entry point (``exiting=True``) leaves SIGINT ignored instead, set in the one call that
    removes the command's handler; an in-process caller gets its own handler back."""
    out = tmp_path / "o"
    before = signal.getsignal(signal.SIGINT)
    try:
        assert main(["init", str(out / "a.toml")], exiting=True) == 0
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
    assert main(["init", str(out / "b.toml")]) == 0
    assert signal.getsignal(signal.SIGINT) is before


@pytest.mark.slow
@pytest.mark.parametrize("delay_s", [0.02, 0.3, 1.0, 2.5])
def test_sigint_at_any_moment_of_a_sweep_exits_130_without_traceback(delay_s, small_cfg, tmp_path):
    """SIGINT during imports, compilation or the run: exit 130, one line, no traceback."""
    out = tmp_path / "o"
    proc = subprocess.Popen(
        [sys.executable, "-c", READY_DRIVER, "sweep", str(small_cfg), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr.readline().strip() == "ready"
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    if proc.returncode == 0:  # finished before the signal (a fast machine)
        assert (out / "manifest.json").is_file()
        return
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "Exception ignored" not in stderr
    assert len([ln for ln in stderr.splitlines() if "interrupted" in ln]) == 1, stderr
    assert not (out / "manifest.json").exists()  # an interrupted set carries no manifest
    assert not (out / writer.LOCK_NAME).exists()


@pytest.mark.slow
def test_sigint_during_reproduce_checkpoints_and_prints_the_exact_resume_command(tmp_path):
    """After the first case, SIGINT: exit 130, the checkpoint lists it, and the printed command
    (with the run's options) finishes the run with outputs identical to an uninterrupted one."""
    out = tmp_path / "r"
    opts = ["--max-stages", "3", "--cases-only", "--no-progress"]
    driver = (
        "import sys\n"
        "from stagedrone_jax.app import reproduce\n"
        "reproduce.CASES[:] = ['paper_7kg', 'jain2020_verification', 'm300_payload']\n"
        "from stagedrone_jax.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    cmd = [sys.executable, "-c", driver, "reproduce", "--out", str(out), *opts]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ck = out / "checkpoint.json"
    deadline = time.time() + 120
    while time.time() < deadline:
        try:
            if json.loads(ck.read_text())["completed"]:
                break
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    state = json.loads(ck.read_text())
    assert state["completed"] and state["complete"] is False
    line = [ln for ln in stderr.splitlines() if "continue with:" in ln]
    assert len(line) == 1
    resume = line[0].split("continue with: ", 1)[1].split()
    assert resume[:2] == ["stagedrone", "reproduce"]
    assert "--resume" in resume and all(o in resume for o in opts)
    assert resume[resume.index("--out") + 1] == str(out)
    again = subprocess.run(
        [sys.executable, "-c", driver, *resume[1:]], capture_output=True, text=True
    )
    assert again.returncode == 0, again.stderr
    fresh = tmp_path / "fresh"
    full = subprocess.run(
        [sys.executable, "-c", driver, "reproduce", "--out", str(fresh), *opts],
        capture_output=True,
        text=True,
    )
    assert full.returncode == 0, full.stderr
    for rel in ("REPRODUCTION.md", "paper_7kg/sweep.json", "m300_payload/sweep.json"):
        assert (fresh / rel).read_bytes() == (out / rel).read_bytes(), rel


# ---- 5. config and file edge cases -----------------------------------------------------------


def _load_text(tmp_path, text, name="c.toml"):
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8"))
    return load_config(path)


def test_a_byte_order_mark_is_accepted(tmp_path):
    cfg = _load_text(tmp_path, "\ufeff" + SMALL)
    assert cfg.case.name == "small_quad" and cfg.mission.max_stages == 8


@pytest.mark.parametrize(
    ("old", "new", "key", "words"),
    [
        ("max_stages = 8", "max_stages = " + "9" * 5000, "mission.max_stages", "digits"),
        (
            "plot_stages = [1, 2]",
            "plot_stages = " + "[" * 3000 + "]" * 3000,
            "mission.plot_stages",
            "nested",
        ),
        (
            'name = "small_quad"',
            'name = "' + "x" * 100_000 + '"',
            "case.name",
            "100000 characters; allowed at most 200",
        ),
    ],
)
def test_huge_values_are_a_config_error_naming_the_key(tmp_path, old, new, key, words):
    with pytest.raises(ConfigError) as info:
        _load_text(tmp_path, SMALL.replace(old, new))
    assert info.value.key == key and key in str(info.value) and words in str(info.value)
    assert len(str(info.value)) < 500  # the value is not echoed whole


def test_a_relative_path_found_only_in_the_working_folder_is_refused(tmp_path, monkeypatch):
    """Relative paths resolve against the config's folder, as documented; a file that only
    the working folder has is refused with a message saying so, never used silently."""
    cfg_dir = tmp_path / "cfgs"
    cfg_dir.mkdir()
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(POLAR_FILE, work / "mypolar")
    monkeypatch.chdir(work)
    text = SMALL.replace('airfoil = "naca0012"', 'airfoil = "mypolar"')
    with pytest.raises(ConfigError) as info:
        _load_text(cfg_dir, text)
    msg = str(info.value)
    assert info.value.key == "rotor.airfoil"
    assert "relative to the config file" in msg and str(work / "mypolar") in msg
    shutil.copy(work / "mypolar", cfg_dir / "mypolar")  # beside the config: found there
    assert _load_text(cfg_dir, text).rotor.airfoil == str((cfg_dir / "mypolar").resolve())


def test_control_characters_in_paths_and_names_survive_the_toml_round_trip(tmp_path):
    odd = tmp_path / "a\nb\tc\x01d"  # a folder name with a newline, a tab and a control char
    odd.mkdir()
    shutil.copy(POLAR_FILE, odd / "p.txt")
    text = SMALL.replace('airfoil = "naca0012"', 'airfoil = "p.txt"').replace(
        'name = "small_quad"', 'name = "quad\\nwith \\"quotes\\" and \\\\ backslash"'
    )
    cfg = _load_text(odd, text)
    written = config_to_toml(cfg)
    assert "\nb" not in written.split("\n", 1)[0]  # the header comment stays one line
    again = _load_text(tmp_path, written, "round.toml")
    assert again.rotor.airfoil == cfg.rotor.airfoil == str(odd / "p.txt")
    assert again.case.name == cfg.case.name == 'quad\nwith "quotes" and \\ backslash'
    assert config_to_toml(again).split("\n", 1)[1] == written.split("\n", 1)[1]


#: a small optimize case: a few checkpoints, both phases (allocation only, then co-design)
OPTIMIZE_TOML = SMALL + (
    "\n[optimize]\nmax_stages = 3\nn_starts = 2\nn_steps = 30\ncheckpoint_every = 5\n"
    "grid_points = 3\n"
)
OPTIMIZE_OUTPUTS = ("optimize.json", "optimized.toml", "convergence.png", "manifest.json")


#: reproduce on three cases, capped: a checkpoint after each
REPRODUCE_DRIVER = (
    "import sys\n"
    "from stagedrone_jax.app import reproduce\n"
    "reproduce.CASES[:] = ['paper_7kg', 'jain2020_verification', 'm300_payload']\n"
    "from stagedrone_jax.cli import run\n"
    "print('ready', file=sys.stderr, flush=True)\n"
    "run()\n"  # the real entry point: its end ignores a late Ctrl-C
)


def _files(folder) -> dict[str, bytes]:
    """Every file under ``folder`` but the checkpoint (its bookkeeping is not an output)."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name not in ("checkpoint.json", "optimize_checkpoint.npz")
    }


def _interrupt_at_random_moments_and_resume(tmp_path, driver, argv, command, report):
    """Run ``argv`` (with ``--out DIR`` appended) once uninterrupted, then three times with a
    SIGINT at seeded random fractions of that run's wall time, each finished by the command
    it prints: exit 130 without a traceback, and every output byte-identical to the
    uninterrupted run's (figures and manifest included); ``report``, the command's main output,
    is never vouched for by the manifest of an interrupted set. Returns how many runs the
    signal hit and the moments."""
    import random
    import shlex

    def start(out):
        proc = subprocess.Popen(
            [sys.executable, "-c", driver, *argv, "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert proc.stderr.readline().strip() == "ready"
        return proc

    # two uninterrupted runs: the first fills the compilation cache, so the moments are drawn
    # from the second's (warm) wall time, that of the runs interrupted below; drawn from a cold
    # run's, most of them fell after a warm run had finished (CI, 2 loaded cores)
    for name in ("ref_cold", "ref"):
        ref = tmp_path / name
        t0 = time.monotonic()
        proc = start(ref)
        _, err = proc.communicate(timeout=600)
        wall_s = time.monotonic() - t0
        assert proc.returncode == 0, err
    expected = _files(ref)
    assert _files(tmp_path / "ref_cold") == expected
    rng = random.Random(20261217)  # fixed: a failure can be rerun; the moments still spread
    delays = sorted(rng.uniform(0.05, 0.95) * wall_s for _ in range(3))
    interrupted = 0
    for i, delay_s in enumerate(delays):
        out = tmp_path / f"run{i}"
        proc = start(out)
        time.sleep(delay_s)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=600)
        if proc.returncode == 0:  # finished before the signal: nothing to resume
            assert _files(out) == expected
            continue
        interrupted += 1
        assert proc.returncode == 130, (delay_s, err)
        assert "Traceback" not in err and "Exception ignored" not in err, err
        line = [ln for ln in err.splitlines() if "continue with: " in ln]
        if "interrupted after the run was complete" in err:  # while it released the folder
            assert not line, err
            assert _files(out) == expected, delay_s
            continue
        manifest = out / "manifest.json"  # an interrupted set claims at most its finished parts
        claims = json.loads(manifest.read_text())["files"] if manifest.exists() else {}
        assert report not in claims, claims
        assert len(line) == 1, err
        resume = shlex.split(line[0].split("continue with: ", 1)[1])
        assert resume[:2] == ["stagedrone", command], resume
        # before the run wrote anything the command as given continues it; after, --resume
        assert "--resume" in resume or "before this run wrote anything" in line[0], line
        again = subprocess.run(
            [sys.executable, "-c", driver, *resume[1:]],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert again.returncode == 0, (delay_s, again.stderr)
        got = _files(out)
        assert sorted(got) == sorted(expected), delay_s
        for name, data in expected.items():
            assert got[name] == data, (delay_s, name)
    return interrupted, delays


@pytest.mark.slow  # seven optimize runs in fresh processes: about 2-3 minutes idle
def test_sigint_at_random_moments_of_optimize_resumes_byte_identically(tmp_path):
    """Issue 17 done-when: Ctrl-C at a random moment (imports, compilation, grid search, a chunk
    of steps, a checkpoint write, the outputs) ends in exit 130, and the printed command
    finishes the run with every output byte-identical to an uninterrupted run's."""
    cfg = tmp_path / "opt.toml"
    cfg.write_text(OPTIMIZE_TOML)
    argv = ["optimize", str(cfg), "--no-progress"]
    hit, delays = _interrupt_at_random_moments_and_resume(
        tmp_path, READY_DRIVER, argv, "optimize", "optimize.json"
    )
    assert hit >= 2, delays  # the moments fall inside the run, not after it


@pytest.mark.slow  # seven capped reproduce runs in fresh processes: about 3 minutes idle
def test_sigint_at_random_moments_of_reproduce_resumes_byte_identically(tmp_path):
    """The same for `reproduce` (three cases, a checkpoint after each): the resumed report and
    every case's outputs are byte-identical to an uninterrupted run's."""
    argv = ["reproduce", "--max-stages", "3", "--cases-only", "--no-progress"]
    hit, delays = _interrupt_at_random_moments_and_resume(
        tmp_path, REPRODUCE_DRIVER, argv, "reproduce", "REPRODUCTION.md"
    )
    assert hit >= 2, delays


@pytest.mark.parametrize("command", ["reproduce", "optimize"])
def test_ctrl_c_before_the_run_prints_the_command_as_given(
    command, small_cfg, tmp_path, monkeypatch, capsys
):
    """CI's random-moment test found optimize ended by a Ctrl-C in its imports with exit 130 and
    no command to continue (the generic 'interrupted' line). Before the run has written
    anything the command as it was given continues it: without --resume (reproduce refuses a
    --resume with no checkpoint), with --force where it was given."""
    from stagedrone_jax import cli

    def ctrl_c_in_the_imports(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_setup_jax", ctrl_c_in_the_imports)
    out = tmp_path / "o"
    first = [command, *([str(small_cfg)] if command == "optimize" else []), "--out", str(out)]
    for extra in ([], ["--force"]):
        assert main([*first, "--no-progress", *extra]) == 130
        err = capsys.readouterr().err
        line = [ln for ln in err.splitlines() if "continue with: " in ln]
        assert len(line) == 1 and "before this run wrote anything" in line[0], err
        again = shlex.split(line[0].split("continue with: ", 1)[1])
        assert again == ["stagedrone", *first, *extra, "--no-progress"], again
        assert not out.exists()


@pytest.mark.parametrize("command", ["reproduce", "optimize"])
def test_ctrl_c_as_a_complete_run_releases_its_folder_says_it_is_complete(
    command, small_cfg, tmp_path, monkeypatch, capsys
):
    """A Ctrl-C after the run returned (here: while the folder's lock is released) ends in exit
    130 with a line saying every output is written, not a command that would redo the run."""
    from stagedrone_jax import cli
    from stagedrone_jax.app import optimize as optimize_app
    from stagedrone_jax.app import reproduce as reproduce_app

    out = tmp_path / "o"
    if command == "reproduce":
        monkeypatch.setattr(reproduce_app, "reproduce", lambda folder, **kw: folder / "R.md")
        argv = ["reproduce", "--cases-only", "--no-progress"]
    else:
        doc = {"objective": "endurance_min", "optimizer_beats_grid": True}
        monkeypatch.setattr(optimize_app, "run_optimize", lambda *a, **kw: doc)
        argv = ["optimize", str(small_cfg), "--no-progress"]

    @contextlib.contextmanager
    def lock_released_by_ctrl_c(folder, name):
        yield
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(cli, "_locked_out", lock_released_by_ctrl_c)
    assert main([*argv, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "interrupted after the run was complete" in err, err
    assert "continue with" not in err and "Traceback" not in err, err


@pytest.mark.parametrize("command", ["reproduce", "optimize"])
def test_an_error_a_ctrl_c_caused_still_prints_the_resume_command(
    command, small_cfg, tmp_path, monkeypatch, capsys
):
    """A SIGINT that lands inside a C extension's import (matplotlib's, at the first figure)
    surfaces as 'ImportError: initialization failed' with the interrupt flag set (found by the
    random-moment test): it is an interrupt, exit 130 with the resume command, not exit 2."""
    from stagedrone_jax.app import optimize as optimize_app
    from stagedrone_jax.app import reproduce as reproduce_app

    def import_cut_by_ctrl_c(*args, **kwargs):
        with writer.deferred_interrupts(raise_after=False):
            os.kill(os.getpid(), signal.SIGINT)  # the flag is set, nothing raised here
        raise ImportError("initialization failed")

    out = tmp_path / "o"
    if command == "reproduce":
        monkeypatch.setattr(reproduce_app, "reproduce", import_cut_by_ctrl_c)
        argv = ["reproduce", "--cases-only", "--no-progress"]
    else:
        monkeypatch.setattr(optimize_app, "run_optimize", import_cut_by_ctrl_c)
        argv = ["optimize", str(small_cfg), "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "continue with: " in err and "--resume" in err, err
    assert "ImportError" not in err and "error:" not in err, err
