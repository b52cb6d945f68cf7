"""Data-parallel rollouts over all local devices (jax.sharding + shard_map).

On a CPU, XLA runs one program on about one core; forcing several host devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=2``, set before JAX starts) and
splitting the worlds across them uses the others. On accelerators the same code splits the
batch over the chips. Worlds are independent, so no communication is needed.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from physim.physics.config import WorldConfig
from physim.physics.stepper import rollout_flat

AXIS = "worlds"


def world_mesh(devices=None) -> Mesh:
    """A 1-D mesh over the given (default: all local) devices, axis ``worlds``."""
    return Mesh(tuple(devices if devices is not None else jax.local_devices()), (AXIS,))


@functools.lru_cache(maxsize=None)
def _sharded(cfg: WorldConfig, mesh: Mesh):
    def local(*args):
        _, (pos, vel) = rollout_flat(cfg, *args)
        return pos, vel

    return jax.jit(jax.shard_map(local, mesh=mesh, in_specs=P(AXIS),
                                 out_specs=P(None, AXIS)))


def rollout_sharded(cfg: WorldConfig, s, masses, forces, obj, cursor_path, mesh=None):
    """``rollout_flat`` with the world axis split over ``mesh`` (default: all local devices).

    Flat inputs as rollout_flat ([B, ...]); B is padded up to a multiple of the device
    count. Returns the trajectory (pos, vel), each [T, B, 4, 2].
    """
    mesh = mesh or world_mesh()
    n_dev = mesh.devices.size
    n = obj.shape[0]
    pad = (-n) % n_dev
    args = (s.with_solver_state(), masses, forces, obj, cursor_path)
    if pad:
        args = jax.tree_util.tree_map(
            lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)], 0), args)
    args = jax.device_put(args, NamedSharding(mesh, P(AXIS)))
    pos, vel = _sharded(cfg, mesh)(*args)
    if pad:
        pos, vel = pos[:, :n], vel[:, :n]
    return pos, vel
