"""Sharded design sweeps (stagedrone_jax.analyses.sharding) equal the single-device sweep (issue 5).

The check runs in a subprocess with four forced host-platform CPU devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=4``, ``JAX_PLATFORMS=cpu``): the device count
is fixed when JAX starts, so it cannot be changed inside the test process. Six designs (not a
multiple of four: exercises the padding) of the paper's 7 kg case, I = 1..40, target mode.
"""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from stagedrone_jax.analyses.sharding import pad_designs
from stagedrone_jax.system.design import PropDesign

REPO = pathlib.Path(__file__).resolve().parents[1]

SCRIPT = r"""
import json, sys
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from stagedrone_jax.io.builders import build_models
from stagedrone_jax.io.config import load_config
from stagedrone_jax.system.design import PropDesign
from stagedrone_jax.io.builders import design_from_config
from stagedrone_jax.analyses.design_sweep import sweep_design
from stagedrone_jax.analyses.sharding import design_mesh, sharded_sweep

cfg = load_config(sys.argv[1])
models = build_models(cfg)
base, shape = design_from_config(cfg)
target_h = cfg.mission.target_endurance_min / 60.0
k = np.linspace(-1.0, 1.0, 6)
designs = PropDesign(
    radius_m=float(base.radius_m) * (1 + 0.08 * k),
    solidity=float(base.solidity) * (1 - 0.1 * k),
    twist_deg=float(base.twist_deg) + 3.0 * k,
    pitch_075_deg=float(base.pitch_075_deg) + 1.5 * k[::-1],
)
mesh = design_mesh()
sharded = sharded_sweep(models, designs, shape, target_h, max_stages=40, mesh=mesh)
glob = sharded_sweep(models, designs, shape, target_h, max_stages=40, mesh=mesh, gather=False)
single = jax.jit(jax.vmap(lambda d: sweep_design(models, d, shape, target_h, max_stages=40)))(
    jax.tree_util.tree_map(jnp.asarray, designs)
)
print(json.dumps(dict(
    n_devices=len(jax.devices()),
    shard_devices=sorted(str(s.device) for s in glob.total_battery_mass_kg.addressable_shards),
    padded_shape=list(glob.total_battery_mass_kg.shape),
    sharded_mass=np.asarray(sharded.total_battery_mass_kg).tolist(),
    single_mass=np.asarray(single.total_battery_mass_kg).tolist(),
    sharded_status=np.asarray(sharded.status).tolist(),
    single_status=np.asarray(single.status).tolist(),
)))
"""


def test_pad_designs_repeats_last_design():
    d = PropDesign(*(np.arange(5.0) + i for i in range(4)))
    padded, n = pad_designs(d, 4)
    assert n == 5 and padded.radius_m.shape == (8,)
    np.testing.assert_array_equal(padded.radius_m, [0, 1, 2, 3, 4, 4, 4, 4])
    same, n2 = pad_designs(d, 5)
    assert n2 == 5 and same.radius_m.shape == (5,)


# 23 s: a two-device process (slow step: issue 16)
@pytest.mark.slow
def test_sharded_sweep_equals_single_device():
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=4",
        JAX_PLATFORMS="cpu",
        JAX_ENABLE_X64="1",
    )
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(REPO / "configs" / "paper_7kg.toml")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["n_devices"] == 4
    assert len(out["shard_devices"]) == 4  # the result really lives on four devices
    assert out["padded_shape"] == [8, 40]  # 6 designs padded to a multiple of 4
    sharded, single = np.array(out["sharded_mass"]), np.array(out["single_mass"])
    assert sharded.shape == single.shape == (6, 40)
    assert np.all(np.isfinite(single)) and np.ptp(single[:, 9]) > 1e-3  # designs differ
    # same program per lane; only the batch size per device differs: equal to rounding
    np.testing.assert_allclose(sharded, single, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(out["sharded_status"], out["single_status"])


MULTIHOST_SCRIPT = r"""
import json, sys
import jax
from stagedrone_jax.analyses.sharding import initialize_multihost
initialize_multihost(f"localhost:{sys.argv[2]}", num_processes=2, process_id=int(sys.argv[1]))
""" + SCRIPT.split("import json, sys\nimport jax\n", 1)[1].replace(
    "cfg = load_config(sys.argv[1])", "cfg = load_config(sys.argv[3])"
).replace(
    "n_devices=len(jax.devices()),",
    "n_devices=len(jax.devices()), n_processes=jax.process_count(), pid=jax.process_index(),",
)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_multihost_sharded_sweep_equals_single_device():
    """Two processes on localhost in one ``jax.distributed`` job (2 forced CPU devices each, CPU
    collectives over gloo): the mesh spans the 4 devices of both, and every process receives the
    whole result, equal to the single-device sweep (the multi-host path, without a second host)."""
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
        JAX_PLATFORMS="cpu",
        JAX_ENABLE_X64="1",
    )
    port = str(_free_port())
    cfg = str(REPO / "configs" / "paper_7kg.toml")
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", MULTIHOST_SCRIPT, str(i), port, cfg],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        for i in range(2)
    ]
    outs = []
    try:
        for p in procs:
            stdout, stderr = p.communicate(timeout=600)
            assert p.returncode == 0, stderr[-3000:]
            outs.append(json.loads(stdout.strip().splitlines()[-1]))
    finally:
        for p in procs:
            p.kill()
    for i, out in enumerate(outs):
        assert out["pid"] == i and out["n_processes"] == 2 and out["n_devices"] == 4
        assert len(out["shard_devices"]) == 2  # each process holds its own 2 shards
        sharded, single = np.array(out["sharded_mass"]), np.array(out["single_mass"])
        assert sharded.shape == single.shape == (6, 40) and np.ptp(single[:, 9]) > 1e-3
        np.testing.assert_allclose(sharded, single, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(out["sharded_status"], out["single_status"])
