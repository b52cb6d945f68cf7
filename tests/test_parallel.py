"""physim.physics.parallel: rollouts split over forced host devices equal the single-device ones."""

import json
import os
import subprocess
import sys

SCRIPT = r"""
import json, jax, jax.numpy as jnp, numpy as np, physim
from physim.physics.parallel import rollout_sharded
from physim.scenes import random_scenes
from physim.physics.stepper import rollout_flat
sc = random_scenes(seed=7, n=9, n_frames=8)  # 9 worlds on 2 devices: padded to 10
s = physim.PuckState(pos=jnp.asarray(sc.pos, jnp.float32), vel=jnp.asarray(sc.vel, jnp.float32))
args = (s, jnp.asarray(sc.masses, jnp.float32), jnp.asarray(sc.forces, jnp.float32),
        jnp.asarray(sc.obj, jnp.int32), jnp.asarray(sc.path, jnp.float32))
pos, vel = rollout_sharded(physim.WorldConfig(), *args)
ref = jax.jit(lambda *a: rollout_flat(physim.WorldConfig(), *a)[1][0])(*args)
print(json.dumps({"devices": jax.device_count(), "max_diff": float(np.abs(np.asarray(pos) - np.asarray(ref)).max()),
                  "shape": list(pos.shape)}))
"""


def _run(n_devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={n_devices}")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_two_host_devices_match_one():
    res = _run(2)
    assert res["devices"] == 2
    assert res["shape"] == [8, 9, 4, 2]
    assert res["max_diff"] <= 1e-6


def test_sharded_input_is_split_across_devices():
    script = r"""
import jax, jax.numpy as jnp
from jax.sharding import NamedSharding, PartitionSpec as P
from physim.physics.parallel import AXIS, world_mesh
mesh = world_mesh()
x = jax.device_put(jnp.zeros((8, 4, 2)), NamedSharding(mesh, P(AXIS)))
print(len({s.device for s in x.addressable_shards}), x.addressable_shards[0].data.shape[0])
"""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["2", "4"]
