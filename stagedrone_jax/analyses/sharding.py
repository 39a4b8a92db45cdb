"""Design sweeps sharded over every device: one host's GPUs/CPUs, or many hosts.

A design sweep is embarrassingly parallel over designs, so scale-out is data parallelism on the
design axis with JAX's own machinery (no home-made scheduler):

- :func:`design_mesh` makes a 1-D :class:`jax.sharding.Mesh` named ``"designs"`` over
  ``jax.devices()`` (all devices of all processes once :func:`initialize_multihost` ran);
- :func:`sharded_sweep` pads the batch of :class:`~stagedrone_jax.system.design.PropDesign` to a
  multiple
  of the device count (repeating the last design; the padding is dropped from the result), places
  it with ``NamedSharding(mesh, P("designs"))``, replicates the models, and runs one
  ``jit(vmap(sweep_design))`` whose outputs are sharded the same way. XLA's SPMD partitioner
  gives every device its slice; there is no communication inside the sweep.

Single host, several GPUs (or CPU "devices" for testing)::

    XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_PLATFORMS=cpu python my_sweep.py

Several hosts: run the *same* script on every host, calling :func:`initialize_multihost` first
(coordinator address, process count and id come from arguments or from the cluster environment:
SLURM, Open MPI and Cloud TPU are detected by ``jax.distributed.initialize``). Every process
builds the same design batch; each one computes only its devices' shards, and
:func:`sharded_sweep` gathers the full result on every process (``gather=False`` keeps the global,
sharded ``jax.Array``).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from stagedrone_jax.analyses.design_sweep import sweep_design
from stagedrone_jax.numerics.checks import finite_nonnegative, require
from stagedrone_jax.system.design import BladeShape, PropDesign
from stagedrone_jax.system.models import Models
from stagedrone_jax.system.staging import SweepResult, check_mode, check_pack

AXIS = "designs"

__all__ = [
    "AXIS",
    "design_mesh",
    "initialize_multihost",
    "pad_designs",
    "sharded_sweep",
]


def initialize_multihost(
    coordinator_address: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    **kwargs,
) -> None:
    """Join a multi-host JAX job (call once per process, before any other JAX call).

    A thin, documented wrapper of :func:`jax.distributed.initialize`: pass the coordinator's
    ``"host:port"`` (process 0's address), the number of processes and this process's id, or
    leave them ``None`` where a cluster manager (SLURM, Open MPI, Cloud TPU) provides them.
    Afterwards ``jax.devices()`` lists the devices of every host and :func:`design_mesh` spans
    them all. Example, two hosts with 8 GPUs each::

        # on host 0 and on host 1 (process_id=1), the same command otherwise
        initialize_multihost("10.0.0.1:1234", num_processes=2, process_id=0)
        result = sharded_sweep(models, designs, shape, target_h, max_stages=500)
    """
    jax.distributed.initialize(
        coordinator_address=coordinator_address,
        num_processes=num_processes,
        process_id=process_id,
        **kwargs,
    )


def design_mesh(devices=None) -> Mesh:
    """A 1-D mesh with axis ``"designs"`` over ``devices`` (default: all devices, all hosts)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.asarray(devices), (AXIS,))


def _batch_size(design: PropDesign) -> int:
    sizes = {int(np.shape(x)[0]) for x in jax.tree_util.tree_leaves(design)}
    if len(sizes) != 1 or not all(np.ndim(x) == 1 for x in jax.tree_util.tree_leaves(design)):
        raise ValueError("sharded_sweep: every PropDesign field must be 1-D of one batch size")
    return sizes.pop()


def pad_designs(design: PropDesign, multiple: int) -> tuple[PropDesign, int]:
    """(``design`` padded to a multiple of ``multiple`` by repeating its last entry, true size).

    Repeating a real design (rather than zeros) keeps the padded lanes physical, so they can
    never raise, poison a reduction or slow a solve; they are dropped from the result."""
    n = _batch_size(design)
    n_pad = -n % multiple

    def pad(x):
        x = np.asarray(x)
        return np.concatenate([x, np.repeat(x[-1:], n_pad, axis=0)]) if n_pad else x

    return jax.tree_util.tree_map(pad, design), n


def _put(tree, sharding):
    """Every array leaf as a global jax.Array with ``sharding`` (multi-host safe: each process
    supplies the slices of its own devices from the same host value)."""

    def put(x):
        if not eqx.is_array_like(x):
            return x
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, sharding, lambda idx: host[idx])

    return jax.tree_util.tree_map(put, tree)


@functools.lru_cache(maxsize=32)
def _compiled(mesh: Mesh, mode: str, max_stages: int):
    batched = NamedSharding(mesh, P(AXIS))

    def run(models, design, shape, target_h):
        return jax.vmap(
            lambda d: sweep_design(
                models, d, shape, target_h, mode=mode, max_stages=max_stages, check=False
            )
        )(design)

    return jax.jit(run, out_shardings=batched)


def sharded_sweep(
    models: Models,
    design: PropDesign,
    shape: BladeShape,
    target_h=None,
    *,
    mode: str = "target",
    max_stages: int = 500,
    mesh: Mesh | None = None,
    gather: bool = True,
) -> SweepResult:
    """:func:`~stagedrone_jax.analyses.design_sweep.sweep_design` for a batch of designs, sharded
    over ``mesh``.

    Args:
        models: the case (its rotor is replaced by each design's).
        design: a :class:`PropDesign` whose fields are 1-D arrays of one batch size n.
        shape, target_h, mode, max_stages: as for :func:`sweep_design` (``target_h`` [h]).
        mesh: default :func:`design_mesh` over all devices.
        gather: return NumPy arrays of the first n designs on every process (default), or the
            padded global sharded ``jax.Array`` result (``gather=False``; its leading size is n
            rounded up to a multiple of the device count).
    Returns:
        A :class:`SweepResult` with a leading design axis (n, max_stages).
    """
    check_mode(mode)
    if mode == "target":
        if target_h is None:
            raise ValueError("target mode needs target_h")
        require(target_h, finite_nonnegative, "target_h", "must be finite and >= 0 h")
    check_pack(models.pack)
    mesh = design_mesh() if mesh is None else mesh
    padded, n = pad_designs(design, mesh.devices.size)
    replicated = NamedSharding(mesh, P())
    batched = NamedSharding(mesh, P(AXIS))
    dtype = jnp.result_type(float)
    target = jnp.asarray(0.0 if target_h is None else target_h, dtype)
    args = (
        _put(models, replicated),
        _put(jax.tree_util.tree_map(lambda x: x.astype(dtype), padded), batched),
        _put(shape, replicated),
        _put(target, replicated),
    )
    out = _compiled(mesh, mode, max_stages)(*args)
    if not gather:
        return out
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        out = multihost_utils.process_allgather(out, tiled=True)
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], out)
