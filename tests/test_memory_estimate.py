"""The memory estimate that refuses a run before it starts (issue 17, app/memory_estimate.py).

Checked against: the measured peak resident memory of `stagedrone sweep` runs (the table in the
module docstring, measured with ru_maxrss of a child process; copied here as data, not computed
by the code), the array sizes the code must hold at least (draws, values and status flags of a
Monte Carlo: 8 + 8 + 4 bytes per sample and stage count; the grid search's objective table),
and the issue's two examples that ran out of memory.
"""

from __future__ import annotations

import dataclasses
import pathlib
import subprocess
import sys

import pytest

from stagedrone_jax._resources import CONFIGS_DIR
from stagedrone_jax.app.memory_estimate import (
    GiB,
    MemoryEstimateError,
    MiB,
    available_memory_bytes,
    estimate_memory,
)
from stagedrone_jax.io.config import load_config

REPO = pathlib.Path(__file__).resolve().parents[1]
CFG = load_config(REPO / "configs" / "paper_7kg.toml")
#: plenty: nothing is refused (the growth tests compare totals)
HUGE = 1 << 50

#: (mission.max_stages, --samples, measured peak RSS [MiB]) of `stagedrone --no-cache sweep`
#: on configs/paper_7kg.toml (max_stages and plot_stages edited), 2-core container, jax 0.10.2
#: CPU, float64; ru_maxrss of the child process (see app/memory_estimate.py's table)
MEASURED_PEAK_MiB = [
    (1, 0, 672.0),
    (100, 0, 726.5),
    (500, 0, 759.2),
    (1000, 0, 733.8),
    (2000, 0, 758.8),
    (100, 1000, 1040.0),
    (100, 10000, 869.4),
    (500, 1000, 1257.1),
    (1000, 1000, 1148.6),
    (2000, 200, 1149.3),
    (300, 30000, 1227.3),
    (150, 100000, 1542.4),
]


def _cfg(mission_stages=None, **optimize):
    """The 7 kg case with mission.max_stages and/or [optimize] keys replaced."""
    cfg = CFG
    if mission_stages is not None:
        cfg = dataclasses.replace(
            cfg,
            mission=dataclasses.replace(cfg.mission, max_stages=mission_stages, plot_stages=(1,)),
        )
    if optimize:
        cfg = dataclasses.replace(cfg, optimize=dataclasses.replace(cfg.optimize, **optimize))
    return cfg


def _total(cfg, command="sweep", **kw):
    return estimate_memory(cfg, command, available_bytes=HUGE, **kw).total_bytes


@pytest.mark.parametrize("max_stages, samples, peak_mib", MEASURED_PEAK_MiB)
def test_estimate_bounds_the_measured_peak(max_stages, samples, peak_mib):
    """An upper-ish bound: never below a measured peak, and not absurdly above it."""
    est = _total(_cfg(max_stages), samples=samples) / MiB
    assert est >= peak_mib
    assert est <= 3.0 * peak_mib


def test_optimize_estimate_bounds_the_measured_peak():
    """`stagedrone --no-cache optimize` with a small [optimize] (grid 8, 16 stages, 10 steps,
    2 starts, no allocation-only run) peaked at 1194 MiB (ru_maxrss of the child process)."""
    cfg = _cfg(max_stages=16, grid_points=8, n_steps=10, n_starts=2, compare_allocation=False)
    est = _total(cfg, "optimize") / MiB
    assert 1194.0 <= est <= 3.0 * 1194.0


def test_monte_carlo_term_grows_with_samples_and_stages():
    base = _total(_cfg(500), samples=0)
    by_samples = [_total(_cfg(500), samples=s) for s in (1000, 10000, 100000)]
    assert base < by_samples[0] < by_samples[1] < by_samples[2]
    # at least the arrays the Monte Carlo must hold: draws (float64), values (float64) and
    # status (int32) per sample and stage count
    for s, total in zip((1000, 10000, 100000), by_samples, strict=True):
        assert total - base >= s * 500 * (8 + 8 + 4)
    # proportional to samples once the per-sample part dominates (within the fixed part)
    growth = (by_samples[2] - by_samples[1]) / (by_samples[1] - by_samples[0])
    assert growth == pytest.approx(10.0, rel=0.05)
    by_stages = [_total(_cfg(m), samples=10000) for m in (100, 1000, 2000)]
    assert by_stages[0] < by_stages[1] < by_stages[2]


def test_sweep_grows_with_stages_and_designs():
    assert _total(_cfg(100)) < _total(_cfg(1000)) < _total(_cfg(2000))
    assert _total(_cfg(1000), n_designs=10) > _total(_cfg(1000), n_designs=1)
    fine = dataclasses.replace(CFG, rotor=dataclasses.replace(CFG.rotor, n_stations=256))
    assert _total(CFG, samples=1000) < _total(fine, samples=1000)
    # reproduce --max-stages caps the config's stage count
    assert _total(_cfg(2000), max_stages=100) == _total(_cfg(100))


def test_optimize_grows_with_grid_stages_starts_and_stations():
    def grid_term(points):
        est = estimate_memory(_cfg(grid_points=points), "optimize", available_bytes=HUGE)
        (term,) = [t for t in est.terms if t.driver.startswith("optimize.grid_points")]
        return term.bytes

    # the grid has grid_points^4 designs: 16 x more at 40 than at 20 (the per-batch part, the
    # same for both, is small beside the tables there)
    assert grid_term(40) > 12 * grid_term(20) > 12 * grid_term(10) > grid_term(5)
    assert _total(_cfg(max_stages=50), "optimize") < _total(_cfg(max_stages=200), "optimize")
    assert _total(_cfg(n_starts=1), "optimize") < _total(_cfg(n_starts=64), "optimize")
    fine = dataclasses.replace(CFG, rotor=dataclasses.replace(CFG.rotor, n_stations=256))
    assert _total(CFG, "optimize") < _total(fine, "optimize")
    # the objective table alone: 40^4 designs x 226 allocations (1 + 7 + 21 for 1..3 stages
    # at resolution 8, one each for 4..200) in float64
    big = _total(_cfg(grid_points=40, max_stages=200, grid_alloc_resolution=8), "optimize")
    assert big >= 40**4 * 226 * 8


def test_issue_examples_are_refused_naming_the_key():
    """The issue's two runs that ran out of memory, on machines with 16 GiB and 8 GiB free."""
    with pytest.raises(MemoryEstimateError) as info:
        estimate_memory(_cfg(2000), "sweep", samples=100000, available_bytes=16 * GiB)
    err = info.value
    assert "--samples" in err.key and "max_stages" in err.key
    assert err.estimate_bytes > 0.8 * 16 * GiB and err.available_bytes == 16 * GiB
    text = str(err)
    assert "GiB" in text and "--samples" in text and "reduce" in text
    assert "16.0 GiB" in text  # the available memory is stated

    # (8 GiB here: the grid's objective table alone is 40^4 x 226 x 8 B = 4.3 GiB, held twice)
    with pytest.raises(MemoryEstimateError) as info:
        estimate_memory(_cfg(max_stages=200, grid_points=40), "optimize", available_bytes=8 * GiB)
    assert info.value.key.startswith("optimize.grid_points")
    assert "optimize.grid_points" in str(info.value)

    # the config's own uncertainty.samples is named when --samples is not given
    cfg = dataclasses.replace(
        _cfg(2000), uncertainty=dataclasses.replace(CFG.uncertainty, samples=100000)
    )
    with pytest.raises(MemoryEstimateError) as info:
        estimate_memory(cfg, "sweep", available_bytes=16 * GiB)
    assert "uncertainty.samples" in info.value.key


def test_small_runs_pass():
    est = estimate_memory(CFG, "sweep", samples=1000, available_bytes=4 * GiB)
    assert est.fits and est.total_bytes < 0.8 * 4 * GiB
    est = estimate_memory(CFG, "optimize", available_bytes=4 * GiB)  # the default [optimize]
    assert est.fits
    # nothing to compare with: never refused
    assert estimate_memory(_cfg(2000), samples=100000, available_bytes=None).fits


def test_fraction_is_the_threshold():
    total = _total(CFG, samples=1000)
    estimate_memory(CFG, samples=1000, available_bytes=int(total / 0.8) + 1)
    with pytest.raises(MemoryEstimateError):
        estimate_memory(CFG, samples=1000, available_bytes=int(total / 0.8) - 1)


def test_bad_arguments():
    with pytest.raises(ValueError, match="command"):
        estimate_memory(CFG, "rotor", available_bytes=HUGE)
    with pytest.raises(ValueError):
        estimate_memory(CFG, samples=-1, available_bytes=HUGE)


def test_available_memory_is_plausible():
    avail = available_memory_bytes()
    if avail is None:
        pytest.skip("no /proc/meminfo, sysconf or cgroup memory here")
    import os

    physical = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert 0 < avail <= physical


def test_cheap_and_free_of_jax():
    """Loading a config and estimating imports neither JAX nor NumPy (it runs before them)."""
    code = (
        "import sys, time\n"
        "from stagedrone_jax.io.config import load_config\n"
        "from stagedrone_jax.app.memory_estimate import estimate_memory\n"
        f"cfg = load_config({str(REPO / 'configs' / 'paper_7kg.toml')!r})\n"
        "t = time.perf_counter()\n"
        "for _ in range(100): estimate_memory(cfg, 'optimize'); estimate_memory(cfg, samples=9)\n"
        "print(time.perf_counter() - t)\n"
        "bad = [m for m in ('jax', 'jaxlib', 'numpy', 'equinox') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_the_command_line_refuses_before_it_creates_anything(tmp_path, capsys, monkeypatch):
    """`stagedrone sweep` with a run that cannot fit: exit 2 naming the size that drives it,
    before the output folder exists (the estimate runs before the lock and any import of the
    models)."""
    from stagedrone_jax import cli
    from stagedrone_jax.app import memory_estimate

    monkeypatch.setattr(memory_estimate, "available_memory_bytes", lambda: 1024**3)  # 1 GiB
    cfg = tmp_path / "case.toml"
    cfg.write_text((CONFIGS_DIR / "paper_7kg.toml").read_text())
    out = tmp_path / "out"
    rc = cli.main(["sweep", str(cfg), "--out", str(out), "--samples", "100000"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert "--samples" in err and "GiB" in err and "nothing was run" in err
    assert not out.exists()
