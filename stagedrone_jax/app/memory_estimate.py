"""How much memory a run will need, known before it starts; a run that cannot fit is refused.

Issue 17: allowed sizes (``mission.max_stages = 2000`` with ``--samples 100000``; a 40-point
optimiser grid at 200 stages) ran out of memory or aborted, after minutes of work and with no
word of why. :func:`estimate_memory` computes, from a loaded
:class:`~stagedrone_jax.io.config.Config` and the command's size arguments only (no JAX, no
NumPy, no model is built: it is cheap), an upper-ish bound of the peak resident memory of the
command, term by term (which array, which key or argument drives it), compares it with the
memory available now (:func:`available_memory_bytes`) and raises :class:`MemoryEstimateError`
when it exceeds ``fraction`` (80 %) of it, naming the driving key or argument and what to
reduce.

Model of the peak (bytes; 8 per float64, 4 per int32 status flag):

* ``BASELINE_BYTES``: the Python process with JAX, jaxlib, matplotlib, the compiled programs and
  the default polar, independent of the sizes below.
* sweep, per stage count and stage: the staging recursion keeps running sums only
  (``system/staging.py``, ``details=False``), so the sweep itself is O(max_stages) per array; the
  bound keeps a ``SWEEP_STAGE_ARRAYS`` x max_stages^2 x 8 term (the vmapped pair scan's per-lane
  inputs, XLA temporaries) times the number of designs evaluated together.
* Monte Carlo (``analyses/uncertainty.py``): ``MC_FIXED_BYTES`` (its compiled program, the
  per-sample power curves, the figure), the draws (samples x max_stages pack residuals),
  the (samples x stage counts) value and status arrays on the device and their NumPy copies
  and derived arrays in ``summarize_monte_carlo`` (float64 values, int64 status, masks,
  ``np.where`` results, scores): ``MC_ARRAYS`` x samples x max_stages x 8; plus the per-batch
  temporaries of the mapped model, ``MC_BATCH`` samples at a time, each with every stage count
  and stage: ``MC_BATCH`` x max_stages^2 x 8 x ``MC_BATCH_ARRAYS``.
* optimize, fixed: ``OPTIMIZE_FIXED_BYTES`` (the grid and gradient-step programs).
* optimize grid search (``analyses/codesign/optimizer.py`` ``grid_search``): the design table
  (grid_points^4 x 4 floats, also as a Python list of tuples while it is built, about
  ``PY_TUPLE_BYTES`` each), the objective table (grid_points^4 x allocations, twice: device array
  and NumPy copy) and the per-batch temporaries (64 designs x allocations x max_stages x
  ``GRID_STAGE_ARRAYS``); the allocations are the full simplex grid for 1..3 stages plus one
  uniform split per larger count, as ``allocation_table`` builds them.
* optimize lanes (max_stages x n_starts, vmapped, with gradients): per lane the BEMT power
  curve's forward values kept for the backward pass (24 RPM samples x n_stations x
  ``BEMT_ARRAYS``) and the per-stage arrays (max_stages x ``LANE_STAGE_ARRAYS``).

Calibration (measured on this project's 2-core CI container, jax/jaxlib 0.10.2 CPU, float64;
peak resident set = ``ru_maxrss`` of a ``stagedrone --no-cache sweep`` child process started
from ``resource.getrusage(RUSAGE_CHILDREN)``, configs/paper_7kg.toml with only
``mission.max_stages`` and ``plot_stages`` changed; estimate = :func:`estimate_memory` for the
same arguments):

==========  =========  =============  ==========  =====
max_stages  --samples  measured peak  estimate    ratio
==========  =========  =============  ==========  =====
1           0          672 MiB        800 MiB     1.19
100         0          727 MiB        801 MiB     1.10
500         0          759 MiB        808 MiB     1.06
1000        0          734 MiB        831 MiB     1.13
2000        0          759 MiB        922 MiB     1.22
100         1000       1040 MiB       1312 MiB    1.26
100         10000      869 MiB        1367 MiB    1.57
500         1000       1257 MiB       1373 MiB    1.09
1000        1000       1149 MiB       1518 MiB    1.32
2000        200        1149 MiB       1940 MiB    1.69
300         30000      1227 MiB       1868 MiB    1.52
150         100000     1542 MiB       2224 MiB    1.44
==========  =========  =============  ==========  =====

So the sweep's memory does not grow measurably with max_stages (running sums), and a Monte
Carlo adds a fixed ~300-500 MiB (its own compiled program, the figure) and then grows with
samples x max_stages (the largest measured, 1.5e7 values per array, grew by about 4 float64
arrays' worth over the smaller Monte Carlo runs; the estimate counts 8). The run-to-run spread
of the peak is about +-150 MiB (XLA's compile-time allocations), so the estimate keeps a margin
over every measured peak. At ``max_stages = 2000`` and ``--samples 100000`` (2e8 values per
array) it is 13.8 GiB, refused on a machine with less than 17.2 GiB free.

The optimize terms are not calibrated by measurement at size (a 40-point
grid takes hours on 2 cores); they are the array sizes above counted from the code, each at
least once, plus a fixed part from one small run: ``stagedrone --no-cache optimize`` on
configs/paper_7kg.toml with ``[optimize] max_stages = 16, grid_points = 8, n_steps = 10,
n_starts = 2, compare_allocation = false`` peaked at 1194 MiB (estimate 1418 MiB, ratio 1.19).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # annotations only: this module imports nothing heavy
    from stagedrone_jax.io.config import Config

__all__ = [
    "MemoryEstimate",
    "MemoryEstimateError",
    "MemoryTerm",
    "available_memory_bytes",
    "estimate_memory",
    "format_bytes",
]

MiB = 1024**2
GiB = 1024**3
F64 = 8  # bytes per float64 (the CLI runs float64)

#: the process with JAX, matplotlib, compiled programs and polar data, whatever the sizes
#: (measured 672..759 MiB for sweeps of 1..2000 stages without Monte Carlo; see the table)
BASELINE_BYTES = 800 * MiB
#: sweep: float64 arrays of max_stages^2 (upper bound; measured growth is within the baseline)
SWEEP_STAGE_ARRAYS = 4
#: Monte Carlo, whatever the sizes: its own compiled program, per-sample power curves and the
#: uncertainty figure (measured 869..1257 MiB with Monte Carlo against 672..759 MiB without)
MC_FIXED_BYTES = 500 * MiB
#: Monte Carlo: float64-sized arrays of samples x max_stages alive together at the peak
#: (counted from the code: draws 8 B, values 8 B, status 4 B on the device; NumPy status as
#: int64, np.where data, score and the negated values 8 B each, masks 1 B: about 7)
MC_ARRAYS = 8
#: Monte Carlo: samples mapped together (analyses.uncertainty.monte_carlo batch_size)
MC_BATCH = 16
#: Monte Carlo: float64 arrays of max_stages^2 per sample of a batch (not seen in the
#: measurements: kept as a margin for XLA temporaries)
MC_BATCH_ARRAYS = 1
#: optimize, whatever the sizes: its compiled programs (grid search, gradient steps, checkpoint
#: I/O) beyond the baseline (measured 1194 MiB for a small optimize run, see the table)
OPTIMIZE_FIXED_BYTES = 600 * MiB
#: optimize: bytes of one 4-tuple of floats in the Python list the grid is built from
PY_TUPLE_BYTES = 4 * 24 + 72
#: optimize grid search: designs per batch (analyses.codesign.optimizer.grid_search batch)
GRID_BATCH = 64
#: optimize grid search: float64 arrays of max_stages per (design, allocation) of a batch
GRID_STAGE_ARRAYS = 16
#: RPM samples of one BEMT power curve (aero.powercurve): one per design, per Monte Carlo
#: sample of a batch, per optimiser lane
CURVE_RPMS = 24
#: float64 arrays per (RPM sample, station) of a power curve (the inflow solve's values,
#: kept for the backward pass where there is one)
BEMT_ARRAYS = 64
#: optimize: float64 arrays of max_stages per lane (fractions, Adam moments, gradients, ...)
LANE_STAGE_ARRAYS = 32
#: share of the available memory a run may plan to use
DEFAULT_FRACTION = 0.8


def format_bytes(n: float) -> str:
    """``n`` bytes as MiB below 1 GiB, else GiB."""
    return f"{n / MiB:.0f} MiB" if n < GiB else f"{n / GiB:.1f} GiB"


@dataclass(frozen=True)
class MemoryTerm:
    """One part of the estimate: what it is, the key or argument that sizes it, its bytes, and
    what to reduce to shrink it."""

    what: str
    driver: str
    bytes: int
    advice: str


@dataclass(frozen=True)
class MemoryEstimate:
    """The estimated peak resident memory of one command, by term, and the memory it was
    compared with (None: not known on this system, nothing was refused)."""

    command: str
    terms: tuple[MemoryTerm, ...]
    available_bytes: int | None
    fraction: float = DEFAULT_FRACTION

    @property
    def total_bytes(self) -> int:
        return sum(t.bytes for t in self.terms)

    @property
    def largest(self) -> MemoryTerm:
        """The size-driven term that dominates (the baseline is never the one to reduce)."""
        sized = [t for t in self.terms if t.driver] or list(self.terms)
        return max(sized, key=lambda t: t.bytes)

    @property
    def fits(self) -> bool:
        return self.available_bytes is None or self.total_bytes <= (
            self.fraction * self.available_bytes
        )

    def text(self) -> str:
        parts = ", ".join(f"{t.what} {format_bytes(t.bytes)}" for t in self.terms if t.bytes >= MiB)
        return f"{self.command}: estimated peak memory {format_bytes(self.total_bytes)} ({parts})"


class MemoryEstimateError(Exception):
    """A run that would need more than ``fraction`` of the available memory, refused before it
    starts. Carries the estimate, the available memory, the key or argument that drives it and
    what to reduce; ``str()`` is one message ready for the command line (exit 2)."""

    def __init__(self, estimate: MemoryEstimate) -> None:
        self.estimate = estimate
        self.estimate_bytes = estimate.total_bytes
        self.available_bytes = estimate.available_bytes
        self.limit_bytes = int(estimate.fraction * (estimate.available_bytes or 0))
        term = estimate.largest
        self.key = term.driver
        self.advice = term.advice
        super().__init__(
            f"{estimate.command}: this run needs about {format_bytes(self.estimate_bytes)} of "
            f"memory (estimated before starting), more than {estimate.fraction:.0%} of the "
            f"{format_bytes(self.available_bytes or 0)} available now "
            f"({format_bytes(self.limit_bytes)}); most of it is {term.what} "
            f"({format_bytes(term.bytes)}), driven by {term.driver}: {term.advice} "
            "(nothing was run)"
        )


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024  # kB
    except (OSError, ValueError, IndexError):
        return None
    return None


def _cgroup_room() -> int | None:
    """What a cgroup v2 memory limit leaves (limit - current use), None without a limit."""
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as f:
            limit = f.read().strip()
        if limit == "max":
            return None
        with open("/sys/fs/cgroup/memory.current", encoding="ascii") as f:
            current = int(f.read().strip())
        return max(int(limit) - current, 0)
    except (OSError, ValueError):
        return None


def available_memory_bytes() -> int | None:
    """Memory a new run can use now [bytes]: ``MemAvailable`` of /proc/meminfo where present
    (free plus reclaimable cache), else the physical memory (``SC_PHYS_PAGES`` x
    ``SC_PAGE_SIZE``); the smaller of that and what a cgroup v2 limit leaves. None when none of
    them can be read."""
    found = _meminfo_available()
    if found is None:
        try:
            found = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, ValueError, OSError):
            found = None
    room = _cgroup_room()
    if room is not None:
        found = room if found is None else min(found, room)
    return found


def _allocations(max_stages: int, resolution: int, free_up_to: int = 3) -> int:
    """Rows of ``allocation_table``: C(resolution - 1, n - 1) simplex points (every stage at
    least one step) for n <= free_up_to, one uniform split for each larger n."""
    total = 0
    for n in range(1, max_stages + 1):
        total += math.comb(resolution - 1, n - 1) if n <= free_up_to else 1
    return total


def _sweep_terms(
    max_stages: int,
    samples: int,
    n_designs: int,
    n_stations: int,
    key_stages: str,
    key_samples: str,
) -> list[MemoryTerm]:
    # one BEMT power curve per design (per sample of a Monte Carlo batch): RPM samples x stations
    curves = n_designs + (min(MC_BATCH, samples) if samples > 0 else 0)
    terms = [
        MemoryTerm(
            "the BEMT power curves",
            f"rotor.n_stations = {n_stations}",
            curves * CURVE_RPMS * n_stations * BEMT_ARRAYS * F64,
            "reduce rotor.n_stations",
        ),
        MemoryTerm(
            "the stage sweep",
            key_stages if n_designs == 1 else f"{key_stages} and the number of designs",
            n_designs * SWEEP_STAGE_ARRAYS * max_stages**2 * F64,
            f"reduce {key_stages}" + ("" if n_designs == 1 else " or the number of designs"),
        ),
    ]
    if samples > 0:
        terms.append(
            MemoryTerm(
                "the Monte Carlo arrays (samples x stage counts)",
                f"{key_samples} = {samples} with {key_stages} = {max_stages}",
                MC_FIXED_BYTES
                + MC_ARRAYS * samples * max_stages * F64
                + min(MC_BATCH, samples) * MC_BATCH_ARRAYS * max_stages**2 * F64,
                f"reduce {key_samples} (the Monte Carlo memory is proportional to samples x "
                f"{key_stages.split('.')[-1].lstrip('-').replace('-', '_')})",
            )
        )
    return terms


def estimate_memory(
    cfg: Config,
    command: str = "sweep",
    *,
    samples: int | None = None,
    max_stages: int | None = None,
    n_designs: int = 1,
    available_bytes: int | None = -1,
    fraction: float = DEFAULT_FRACTION,
) -> MemoryEstimate:
    """Estimate the peak memory of ``command`` for ``cfg``; refuse it when it cannot fit.

    Args:
        cfg: the loaded config (its ``mission.max_stages``, ``rotor.n_stations``,
            ``uncertainty.samples`` and ``[optimize]`` sizes are read; nothing else).
        command: ``"sweep"`` (also what ``reproduce`` runs per case) or ``"optimize"``.
        samples: sweep's ``--samples`` (None: the config's ``uncertainty.samples``).
        max_stages: a cap on the stage count (``reproduce --max-stages``; None: the config's).
        n_designs: designs evaluated together in one call (the Python API's design sweeps).
        available_bytes: the memory to compare with; -1 (default) reads it now
            (:func:`available_memory_bytes`), None compares with nothing (never raises).
        fraction: the share of ``available_bytes`` a run may plan to use (default 0.8).

    Returns:
        the :class:`MemoryEstimate` (``total_bytes``, ``terms``, ``available_bytes``).

    Raises:
        MemoryEstimateError: the estimate exceeds ``fraction`` x ``available_bytes``; the message
            names the estimate, the available memory, the driving key or argument and what to
            reduce.
        ValueError: an unknown ``command`` or a negative size.
    """
    if available_bytes == -1:
        available_bytes = available_memory_bytes()
    terms = [
        MemoryTerm("the program itself (JAX, plotting, compiled code)", "", BASELINE_BYTES, "")
    ]
    if command == "sweep":
        if max_stages is None:
            m, key_m = cfg.mission.max_stages, "mission.max_stages"
        else:
            m, key_m = min(max_stages, cfg.mission.max_stages), "--max-stages"
        if samples is None:
            s, key_s = cfg.uncertainty.samples, "uncertainty.samples"
        else:
            s, key_s = samples, "--samples"
        if m < 1 or s < 0 or n_designs < 1:
            raise ValueError(f"sizes must be >= 1 (samples >= 0): {m=}, {s=}, {n_designs=}")
        terms += _sweep_terms(m, s, n_designs, cfg.rotor.n_stations, key_m, key_s)
    elif command == "optimize":
        o = cfg.optimize
        m, g, n_st = o.max_stages, o.grid_points, cfg.rotor.n_stations
        n_designs_grid = g**4
        n_alloc = _allocations(m, o.grid_alloc_resolution)
        key_g = f"optimize.grid_points = {g} ({n_designs_grid:,} designs)"
        terms.append(MemoryTerm("the optimiser's compiled programs", "", OPTIMIZE_FIXED_BYTES, ""))
        terms.append(
            MemoryTerm(
                "the grid search tables (designs x allocations)",
                key_g,
                n_designs_grid * (PY_TUPLE_BYTES + 2 * 4 * F64)
                + 2 * n_designs_grid * n_alloc * F64
                + min(GRID_BATCH, n_designs_grid) * n_alloc * m * GRID_STAGE_ARRAYS * F64,
                "reduce optimize.grid_points (the grid has grid_points^4 designs, each "
                f"with {n_alloc} allocations at optimize.max_stages = {m})",
            )
        )
        lanes = m * o.n_starts
        terms.append(
            MemoryTerm(
                "the optimiser lanes (stage counts x starts, with gradients)",
                f"optimize.max_stages = {m} x optimize.n_starts = {o.n_starts} "
                f"with rotor.n_stations = {n_st}",
                lanes * (CURVE_RPMS * n_st * BEMT_ARRAYS + m * LANE_STAGE_ARRAYS) * F64,
                "reduce optimize.n_starts, optimize.max_stages or rotor.n_stations",
            )
        )
    else:
        raise ValueError(f"command = {command!r}: expected 'sweep' or 'optimize'")
    est = MemoryEstimate(command, tuple(terms), available_bytes, fraction)
    if not est.fits:
        raise MemoryEstimateError(est)
    return est
