"""Command-line latency: each ``stagedrone`` command timed as a whole process, as a user sees it.

    python benchmarks/cli_latency.py                     # 3 repeats, every command (~15-25 min)
    python benchmarks/cli_latency.py --quick             # 1 repeat, no reproduce (~3-4 min)
    python benchmarks/cli_latency.py --repeats 5 --only sweep_paper_7kg rotor
    python benchmarks/cli_latency.py --out /tmp/lat.json  # default: benchmarks/cli_latency.json
    python benchmarks/cli_latency.py --render /tmp/lat.json  # the table again, no measuring

Per command, ``/usr/bin/time``-style accounting of the child process (``os.wait4``: wall time,
user + sys CPU time, peak RSS), one child at a time, in two cache states:

- cold: a fresh, empty ``STAGEDRONE_CACHE_DIR`` for every run (a first-time user: every
  program is compiled, and written to the cache);
- warm: one folder per command, filled by one untimed warm-up run (a repeated command).

The second sweep config is also run against a cache warmed only by the first config's sweep
(``warm_other``: does one compiled program serve another config of the same shapes?).

What the engine needs is measured apart, in-process (``--no-engine`` skips it):
``evaluate_sweep`` for the first sweep config, ``lower`` + ``compile`` vs the compiled run, with
no cache and with a cache that an untimed run of the same worker filled (the command's own
warm cache would not serve it: the command compiles its stored program, whose module is not
this direct lowering's). Writes the JSON atomically and prints a Markdown table;
``benchmarks/report.py`` puts a short form of it into RESULTS.md (``run.py --render``).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import pathlib
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
DEFAULT_OUT = HERE / "cli_latency.json"
SWEEP_CONFIGS = ("paper_7kg", "paper_15kg")  # the second: same shapes, other numbers

# the goals of the issue, judged on the median wall time of the named command and cache state
GOALS = (
    ("sweep_paper_7kg", "warm", 2.5, "repeated `stagedrone sweep` of a shipped config"),
    ("sweep_paper_15kg", "warm", 2.5, "repeated `stagedrone sweep` of a shipped config"),
    ("sweep_paper_7kg", "cold", 7.0, "first `stagedrone sweep` (empty cache)"),
    ("sweep_paper_15kg", "cold", 7.0, "first `stagedrone sweep` (empty cache)"),
    ("reproduce", "warm", 25.0, "`stagedrone reproduce` (standard sections)"),
    ("rotor", "warm", 2.5, "`stagedrone rotor CONFIG --rpm 3000`"),
)

# [optimize] of the small co-design case: seconds, not minutes
SMALL_OPTIMIZE = """
[optimize]
max_stages = 4
n_starts = 1
n_steps = 20
checkpoint_every = 20
grid_points = 2
grid_alloc_resolution = 3  # at least the stages the grid splits freely (3): 2 is refused
compare_allocation = false
"""


# ---------------------------------------------------------------------------------------------
# one child process
# ---------------------------------------------------------------------------------------------


def _stagedrone() -> list[str]:
    """The installed console script next to this interpreter, else ``python -m``."""
    exe = shutil.which("stagedrone", path=str(pathlib.Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "stagedrone_jax"]


def time_child(argv: list[str], env: dict, cwd, timeout: float) -> dict:
    """Run ``argv`` to completion; wall, CPU and peak RSS of that child (and its children)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, env=env, cwd=cwd, stdout=out, stderr=err)
        timer = threading.Timer(timeout, proc.kill)
        timer.start()
        try:
            _, status, ru = os.wait4(proc.pid, 0)
        finally:
            timer.cancel()
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)  # Popen must not wait again
        err.seek(0)
        stderr = err.read().decode(errors="replace")
    res = dict(
        wall_s=wall,
        user_s=ru.ru_utime,
        sys_s=ru.ru_stime,
        cpu_s=ru.ru_utime + ru.ru_stime,
        rss_MB=ru.ru_maxrss / 1024.0,  # Linux: kilobytes
        rc=proc.returncode,
        load1_at_start=load,
    )
    if proc.returncode != 0:
        res["stderr_tail"] = stderr[-2000:]
    return res


def source_stamp() -> str:
    """Fingerprint (path, mtime, size) of the package's sources and configs: the cache keys
    hold the traced code, so an edit between the warm-up and a warm run makes it a cold run."""
    h = hashlib.sha1()
    pkg = REPO / "stagedrone_jax"
    for f in sorted([*pkg.rglob("*.py"), *pkg.rglob("*.toml")]):
        st = f.stat()
        h.update(f"{f.relative_to(pkg)}:{st.st_mtime_ns}:{st.st_size};".encode())
    return h.hexdigest()


def _stats(runs: list[dict]) -> dict:
    ok = [r for r in runs if r["rc"] == 0]
    out = dict(runs=runs, failed=len(runs) - len(ok))
    for k in ("wall_s", "cpu_s", "rss_MB"):
        v = [r[k] for r in ok]
        if v:
            out[k] = dict(median=statistics.median(v), min=min(v), max=max(v))
    return out


# ---------------------------------------------------------------------------------------------
# the commands
# ---------------------------------------------------------------------------------------------


def commands(tmp: pathlib.Path, quick: bool) -> list[dict]:
    """(name, shown command line, argv, whether the cache matters) of every timed command."""
    sd = _stagedrone()
    small = tmp / "optimize_small.toml"
    small.write_text((REPO / "configs" / "paper_7kg.toml").read_text() + SMALL_OPTIMIZE)
    cmds = [
        dict(
            name="import",
            shown='python -c "import stagedrone_jax"',
            argv=[sys.executable, "-c", "import stagedrone_jax"],
            cache=False,
        ),
        dict(
            name="import_sweep",
            shown='python -c "import stagedrone_jax.app.case"  (jax + what sweep imports)',
            argv=[sys.executable, "-c", "import stagedrone_jax.cli, stagedrone_jax.app.case"],
            cache=False,
        ),
        dict(name="version", shown="stagedrone --version", argv=[*sd, "--version"], cache=False),
    ]
    for cfg in SWEEP_CONFIGS:
        out = tmp / f"out_sweep_{cfg}"
        cmds.append(
            dict(
                name=f"sweep_{cfg}",
                shown=f"stagedrone sweep configs/{cfg}.toml --out TMP --force",
                argv=[*sd, "sweep", f"configs/{cfg}.toml", "--out", str(out), "--force"],
                cache=True,
            )
        )
    cmds.append(
        dict(
            name="rotor",
            shown="stagedrone rotor configs/paper_7kg.toml --rpm 3000",
            argv=[*sd, "rotor", "configs/paper_7kg.toml", "--rpm", "3000"],
            cache=True,
        )
    )
    cmds.append(
        dict(
            name="optimize_small",
            shown="stagedrone optimize SMALL.toml --out TMP --force --no-progress "
            "(paper_7kg, [optimize] max_stages 4, 1 start, 20 steps, grid 2^4)",
            argv=[*sd, "optimize", str(small), "--out", str(tmp / "out_opt"), "--force"]
            + ["--no-progress"],
            cache=True,
        )
    )
    if not quick:
        cmds.append(
            dict(
                name="reproduce",
                shown="stagedrone reproduce --out TMP --force --no-progress",
                argv=[*sd, "reproduce", "--out", str(tmp / "out_rep"), "--force", "--no-progress"],
                cache=True,
            )
        )
    return cmds


def measure(cmds, repeats: int, tmp: pathlib.Path, timeout: float, log=print) -> dict:
    """Every command: ``repeats`` cold and warm runs, interleaved (the load drifts)."""
    base_env = dict(os.environ)
    base_env.pop("STAGEDRONE_CACHE_DIR", None)
    res = {}
    counter = iter(range(10**6))

    def run(c, cache_dir, label):
        env = dict(base_env, STAGEDRONE_CACHE_DIR=str(cache_dir))
        r = time_child(c["argv"], env, REPO, timeout)
        flag = "" if r["rc"] == 0 else f"  FAILED rc={r['rc']}"
        log(
            f"  {c['name']:<16} {label:<11} wall {r['wall_s']:6.2f} s  cpu {r['cpu_s']:6.2f} s  "
            f"rss {r['rss_MB']:5.0f} MB{flag}",
            flush=True,
        )
        return r

    def fresh():
        d = tmp / f"cache_{next(counter)}"
        d.mkdir()
        return d

    def check(entry, stamp, what):
        if source_stamp() != stamp:
            entry["sources_changed"] = True
            log(
                f"  WARNING: package sources changed while timing {what}: its warm runs may "
                "have compiled again (not a warm-cache figure)",
                flush=True,
            )

    warm_dirs = {}
    for c in cmds:
        entry = dict(command=c["shown"], cache_matters=c["cache"])
        stamp = source_stamp()
        if not c["cache"]:
            entry["any"] = _stats([run(c, fresh(), "(no cache)") for _ in range(repeats)])
            res[c["name"]] = entry
            continue
        warm = warm_dirs[c["name"]] = fresh()
        run(c, warm, "warm-up")
        cold_runs, warm_runs = [], []
        for _ in range(repeats):
            cold_runs.append(run(c, fresh(), "cold"))
            warm_runs.append(run(c, warm, "warm"))
        entry["cold"], entry["warm"] = _stats(cold_runs), _stats(warm_runs)
        entry["warm_cache_entries"] = len(list(warm.iterdir()))
        entry["warm_cache_MB"] = sum(f.stat().st_size for f in warm.iterdir()) / 1e6
        check(entry, stamp, c["name"])
        res[c["name"]] = entry
    # the second sweep config against a cache warmed by the first config only. Restored in
    # place, not copied elsewhere: JAX 0.10's cache key holds the folder's path (through
    # xla_gpu_per_fusion_autotune_cache_dir), so a copied cache is a cold one.
    first, second = (f"sweep_{c}" for c in SWEEP_CONFIGS)
    if first in warm_dirs and second in res:
        c = next(c for c in cmds if c["name"] == second)
        folder, snapshot = warm_dirs[first], tmp / "snapshot_first_sweep"
        shutil.copytree(folder, snapshot)
        runs, stamp = [], source_stamp()
        for _ in range(repeats):
            shutil.rmtree(folder)
            shutil.copytree(snapshot, folder)
            runs.append(run(c, folder, f"warm:{SWEEP_CONFIGS[0]}"))
        res[second]["warm_other"] = _stats(runs)
        check(res[second]["warm_other"], stamp, f"{second} with {first}'s cache")
        res[second]["warm_other_from"] = first
    return res, warm_dirs


# ---------------------------------------------------------------------------------------------
# the engine, in-process (a worker subprocess: fresh JAX state)
# ---------------------------------------------------------------------------------------------


def engine_worker(config: str, cache: str | None, repeats: int) -> dict:
    """``evaluate_sweep`` of one config as ``run_case`` calls it: import, config + models,
    lower, compile (from the cache when ``cache`` is a warm folder), first call, run median."""
    t0 = time.perf_counter()
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from stagedrone_jax.analyses.case import lower_evaluate_sweep, to_numpy
    from stagedrone_jax.io.builders import build_models
    from stagedrone_jax.io.config import load_config

    t1 = time.perf_counter()
    if cache:
        from stagedrone_jax.io.compile_cache import enable_compilation_cache

        enable_compilation_cache(cache)
    cfg = load_config(REPO / "configs" / f"{config}.toml")
    models = build_models(cfg)
    m = cfg.mission
    target_h = (m.target_endurance_min or 0.0) / 60.0
    plot = np.asarray([s for s in m.plot_stages if 1 <= s <= m.max_stages] or [1])
    jax.block_until_ready(models)
    t2 = time.perf_counter()
    lowered = lower_evaluate_sweep(models, target_h, plot, mode=m.mode, max_stages=m.max_stages)
    t3 = time.perf_counter()
    compiled = lowered.compile()
    t4 = time.perf_counter()
    jax.block_until_ready(compiled(models, target_h, plot))
    t5 = time.perf_counter()
    runs = []
    for _ in range(repeats):
        s = time.perf_counter()
        jax.block_until_ready(compiled(models, target_h, plot))
        runs.append(time.perf_counter() - s)
    s = time.perf_counter()
    to_numpy(compiled(models, target_h, plot))
    t_np = time.perf_counter() - s
    return dict(
        config=f"configs/{config}.toml",
        cache="warm" if cache else "off",
        max_stages=m.max_stages,
        import_s=t1 - t0,
        config_and_models_s=t2 - t1,
        lower_s=t3 - t2,
        compile_s=t4 - t3,
        first_call_s=t5 - t4,
        run_median_s=statistics.median(runs),
        run_min_s=min(runs),
        run_plus_to_numpy_s=t_np,
        repeats=repeats,
    )


def engine(config: str, tmp: pathlib.Path, timeout: float, log=print) -> dict:
    out = {}
    warm = tmp / "engine_cache"
    env = dict(os.environ)
    env.pop("STAGEDRONE_CACHE_DIR", None)

    def worker(cache):
        argv = [sys.executable, __file__, "--engine-worker", config]
        if cache:
            argv += ["--engine-cache", str(cache)]
        return subprocess.run(
            argv, env=env, cwd=REPO, capture_output=True, text=True, timeout=timeout
        )

    for label, cache in (("no_cache", None), ("warm_cache", warm)):
        if cache is not None:
            worker(cache)  # untimed: fills the cache with this very program
        p = worker(cache)
        if p.returncode != 0:
            log(f"  engine {config} {label}: FAILED\n{p.stderr[-2000:]}", flush=True)
            out[label] = dict(error=p.stderr[-500:])
            continue
        r = out[label] = json.loads(p.stdout.strip().splitlines()[-1])
        log(
            f"  engine {config} {label}: import {r['import_s']:.2f} s, config+models "
            f"{r['config_and_models_s']:.2f} s, lower {r['lower_s']:.2f} s, compile "
            f"{r['compile_s']:.2f} s, run {r['run_median_s'] * 1e3:.2f} ms",
            flush=True,
        )
    return out


# ---------------------------------------------------------------------------------------------
# machine, goals, table
# ---------------------------------------------------------------------------------------------


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        from importlib.metadata import version

        jax_v, jaxlib_v = version("jax"), version("jaxlib")
        pkg_v = version("stagedrone_jax")
    except Exception:  # noqa: BLE001 - informational only
        jax_v = jaxlib_v = pkg_v = "unknown"
    return dict(
        date_utc=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        cpu_model=cpu,
        cpu_count=os.cpu_count(),
        sched_affinity=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        python=platform.python_version(),
        jax=jax_v,
        jaxlib=jaxlib_v,
        stagedrone_jax=pkg_v,
        platform=platform.platform(),
        jax_platforms=os.environ.get("JAX_PLATFORMS"),
        loadavg_start=list(os.getloadavg()),
    )


def _wall(res: dict, name: str, state: str):
    return res.get(name, {}).get(state, {}).get("wall_s", {}).get("median")


def evaluate_goals(res: dict) -> list[dict]:
    rows = []
    for name, state, target, what in GOALS:
        w = _wall(res, name, state)
        rows.append(
            dict(
                goal=f"{what}: {name}, {state} cache",
                command=name,
                state=state,
                target_s=target,
                measured_s=w,
                met=None if w is None else w <= target,
            )
        )
    return rows


def _f(s) -> str:
    return "-" if s is None else (f"{s * 1e3:.1f} ms" if s < 1 else f"{s:.2f} s")


def _spread(st: dict | None, key: str, unit: str = "s") -> str:
    if not st or key not in st:
        return "failed" if st else "-"
    v = st[key]
    d = 0 if unit == "MB" else 2
    if f"{v['min']:.{d}f}" == f"{v['max']:.{d}f}":
        return f"{v['median']:.{d}f}"
    return f"{v['median']:.{d}f} ({v['min']:.{d}f}-{v['max']:.{d}f})"


def markdown(doc: dict) -> str:
    m, p, res = doc["machine"], doc["params"], doc["commands"]
    busy = m["loadavg_start"][0] > 0.5 * (m["cpu_count"] or 1)
    L = [
        "# stagedrone command latency (whole process, as a user waits for it)",
        "",
        f"- {m['date_utc']}; `python benchmarks/cli_latency.py"
        f"{' --quick' if p['quick'] else ''} --repeats {p['repeats']}`, {doc['wall_s']:.0f} s",
        f"- {m['cpu_model']}, {m['cpu_count']} cores; load {m['loadavg_start'][0]:.2f} at start,"
        f" {m['loadavg_end'][0]:.2f} at end" + (" - **busy: pessimistic**" if busy else ""),
        f"- Python {m['python']}, JAX {m['jax']} / jaxlib {m['jaxlib']}, stagedrone_jax "
        f"{m['stagedrone_jax']}",
        f"- median (min-max) of {p['repeats']} run(s); wall and CPU (user + sys) in s, peak RSS "
        "in MB; cold = fresh empty `STAGEDRONE_CACHE_DIR` per run, warm = same folder after one "
        "untimed warm-up",
        "",
        "| command | warm: wall | warm: CPU | warm: RSS | cold: wall | cold: CPU | cold: RSS |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in (res[n] for n in doc.get("order", list(res))):  # JSON keys come back sorted
        w = e.get("warm", e.get("any"))
        c = e.get("cold")
        cold = (
            f"{_spread(c, 'wall_s')} | {_spread(c, 'cpu_s')} | {_spread(c, 'rss_MB', 'MB')}"
            if c
            else "same (no compile) | |"
        )
        edited = " (**sources edited meanwhile: warm figure invalid**)" * e.get(
            "sources_changed", False
        )
        L.append(
            f"| `{e['command']}`{edited} | {_spread(w, 'wall_s')} | {_spread(w, 'cpu_s')} | "
            f"{_spread(w, 'rss_MB', 'MB')} | {cold} |"
        )
        if "warm_other" in e:
            o = e["warm_other"]
            L.append(
                f"| ... same, cache warmed by `{e['warm_other_from']}` only"
                + " (**sources edited meanwhile: invalid**)" * o.get("sources_changed", False)
                + " | "
                f"{_spread(o, 'wall_s')} | {_spread(o, 'cpu_s')} | {_spread(o, 'rss_MB', 'MB')}"
                " | | | |"
            )
    L.append("")
    eng = doc.get("engine") or {}
    if eng:
        L += [
            f"Engine, in-process (`evaluate_sweep`, `{next(iter(eng.values()))['config']}`):",
            "",
            "| cache | import | config + models | lower | compile | first call | run (median) |",
            "|---|---|---|---|---|---|---|",
        ]
        for label, r in eng.items():
            if "error" in r:
                L.append(f"| {label} | failed | | | | | |")
                continue
            L.append(
                f"| {r['cache']} | {_f(r['import_s'])} | {_f(r['config_and_models_s'])} | "
                f"{_f(r['lower_s'])} | {_f(r['compile_s'])} | {_f(r['first_call_s'])} | "
                f"{_f(r['run_median_s'])} |"
            )
        L.append("")
    L += ["Goals (median wall):", "", "| goal | target | measured | |", "|---|---|---|---|"]
    for g in doc["goals"]:
        met = "not measured" if g["met"] is None else ("met" if g["met"] else "**missed**")
        L.append(f"| {g['goal']} | <= {g['target_s']:g} s | {_f(g['measured_s'])} | {met} |")
    return "\n".join(L) + "\n"


def _out_path(p: pathlib.Path) -> pathlib.Path:
    return p if p.suffix == ".json" else p / "cli_latency.json"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=None, help="timed runs per state [3]")
    ap.add_argument("--quick", action="store_true", help="1 repeat, no reproduce")
    ap.add_argument(
        "--out",
        type=pathlib.Path,
        default=DEFAULT_OUT,
        help="JSON file, or a folder for cli_latency.json [benchmarks/cli_latency.json]",
    )
    ap.add_argument("--only", nargs="+", metavar="NAME", help="only these commands (by name)")
    ap.add_argument("--no-engine", action="store_true", help="skip the in-process engine timing")
    ap.add_argument("--timeout", type=float, default=900.0, help="per run, seconds [900]")
    ap.add_argument(
        "--render", type=pathlib.Path, metavar="JSON", help="only print the table of this JSON"
    )
    ap.add_argument("--engine-worker", help=argparse.SUPPRESS)
    ap.add_argument("--engine-cache", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.engine_worker:
        print(json.dumps(engine_worker(args.engine_worker, args.engine_cache, repeats=5)))
        return 0
    if args.render:
        print(markdown(json.loads(args.render.read_text())), end="")
        return 0
    repeats = args.repeats or (1 if args.quick else 3)
    t0 = time.perf_counter()
    doc = dict(
        machine=machine(),
        params=dict(repeats=repeats, quick=args.quick, timeout_s=args.timeout),
    )
    m = doc["machine"]
    m["source_stamp"] = source_stamp()
    print(f"cli latency on {m['cpu_model']}, load {m['loadavg_start'][0]:.2f}", flush=True)
    with tempfile.TemporaryDirectory(prefix="stagedrone_cli_latency_") as tmp:
        tmp = pathlib.Path(tmp)
        cmds = commands(tmp, args.quick)
        if args.only:
            unknown = set(args.only) - {c["name"] for c in cmds}
            if unknown:
                ap.error(f"unknown command name(s) {sorted(unknown)}; {[c['name'] for c in cmds]}")
            cmds = [c for c in cmds if c["name"] in args.only]
        doc["commands"], warm_dirs = measure(cmds, repeats, tmp, args.timeout)
        doc["order"] = [c["name"] for c in cmds]
        first = SWEEP_CONFIGS[0]
        if not args.no_engine and f"sweep_{first}" in doc["commands"]:
            doc["engine"] = engine(first, tmp, args.timeout)
    m["loadavg_end"] = list(os.getloadavg())
    m["sources_changed_during_run"] = source_stamp() != m["source_stamp"]
    doc["goals"] = evaluate_goals(doc["commands"])
    doc["wall_s"] = time.perf_counter() - t0
    sys.path.insert(0, str(REPO))
    from stagedrone_jax.io.serialize import dumps_json
    from stagedrone_jax.io.writer import atomic_write_text

    out = _out_path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, dumps_json(doc))
    print()
    print(markdown(doc))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
