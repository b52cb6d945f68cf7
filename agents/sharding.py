"""Data-parallel training and planning over devices (and hosts) with ``jax.sharding``.

One jitted program over the 1-D mesh of :func:`physim.parallel.world_mesh` (axis
``worlds``): the inputs are placed with a ``NamedSharding``, ``with_sharding_constraint``
pins the loop-carried state and XLA's GSPMD partitions the learner and the bookkeeping
(inserting the collectives), while the physics runs per device under ``shard_map`` (its
solver's batch-wide predicates and compaction must not become cross-device collectives;
as in ``physim.parallel.rollout_sharded``). The computation is the single-device one (same
random numbers: keys are replicated and ``jax_threefry_partitionable`` makes draws
independent of the layout), so the metrics agree with a one-device run to float tolerance
(reductions such as the loss mean and the gradient become cross-device sums, which may
reassociate).

What is sharded (:func:`training_layout`):

* ``envs``: the parallel-episode axis E of the training carry (the environment state and the
  running losses) and the learner's minibatch (so the gradient is averaged across devices);
  the parameters, optimizer state, replay buffer, key and counters are replicated. New
  transitions are all-gathered into the replicated buffer, sampling draws the same indices
  on every device, each device takes its slice of the batch.
* ``seeds``: with ``--seeds K`` (vmapped runs), the seed axis of every carry leaf; each
  device runs the whole loop for its seeds (``shard_map``: no communication inside).

The rule. For an axis of size n on D devices, d = the largest divisor of n with d <= D
devices are used (the first d of ``jax.devices()``); d = 1 is the plain single-device program
(no mesh, nothing changes: ``n_envs = 1`` without ``--seeds``, the paper preset, always
runs this way). With
vmapped seeds the axis giving the larger d is sharded, seeds on a tie (no communication).
Nothing is padded: padding would add episodes and change the run. With several processes
(``jax.distributed``) every device must take part: if d < the global device count the state
is replicated over all devices instead (correct, every device computing the same thing).

The planner (:mod:`agents.planning.planner`) shards its candidate actions the same way
(:func:`planner_mesh`): d = the largest divisor of the candidates per physics call.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from physim.physics.parallel import AXIS, world_mesh

LAYOUTS = ("envs", "seeds")
# Carry fields whose leaves carry the parallel-episode axis E (first, after a seed axis)
ENV_FIELDS = ("env", "loss_sum", "loss_n")


def largest_divisor(n: int, limit: int) -> int:
    """The largest d <= limit that divides n (>= 1)."""
    return max(d for d in range(1, max(1, min(n, limit)) + 1) if n % d == 0)


def _devices(devices: Optional[Sequence] = None) -> list:
    return list(jax.devices() if devices is None else devices)


def axis_mesh(size: int, devices: Optional[Sequence] = None) -> tuple[Optional[Mesh], int]:
    """(mesh, d) for splitting an axis of ``size`` by the rule above; (None, 1) for one device.

    In a multi-process run a d that leaves devices out gives a replicated mesh over all of
    them (d = 1 returned with the mesh)."""
    devs = _devices(devices)
    d = largest_divisor(size, len(devs))
    if jax.process_count() > 1:
        if d < len(devs):
            return world_mesh(devs), 1
        return world_mesh(devs), d
    if d == 1:
        return None, 1
    return world_mesh(devs[:d]), d


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where the training carry lives. mesh None: one device, no sharding (the plain
    program). axis: "envs", "seeds" or None (replicated over the mesh). vmapped: the carry
    has a leading seed axis. Hashable (it keys the compiled-program cache)."""

    mesh: Optional[Mesh] = None
    axis: Optional[str] = None
    vmapped: bool = False

    @property
    def n_devices(self) -> int:
        return 1 if self.mesh is None else int(self.mesh.devices.size)

    @property
    def sharded(self) -> bool:
        return self.mesh is not None and self.axis is not None

    def describe(self) -> dict:
        return dict(devices=self.n_devices, axis=self.axis,
                    platform=jax.devices()[0].platform, processes=jax.process_count())

    # -- shardings -----------------------------------------------------------------------
    def replicated(self) -> Optional[NamedSharding]:
        return None if self.mesh is None else NamedSharding(self.mesh, P())

    def split(self, axis_index: int) -> NamedSharding:
        """Split array axis ``axis_index`` over the mesh, the rest replicated."""
        return NamedSharding(self.mesh, P(*([None] * axis_index), AXIS))

    def carry_shardings(self, carry) -> Any:
        """A pytree of NamedSharding matching ``carry`` (arrays or ShapeDtypeStructs); None
        for the plain single-device layout."""
        if self.mesh is None:
            return None
        if self.axis == "seeds":
            return jax.tree.map(lambda _: self.split(0), carry)
        rep = self.replicated()
        if self.axis is None:
            return jax.tree.map(lambda _: rep, carry)
        e_axis = 1 if self.vmapped else 0
        fields = {f.name: getattr(carry, f.name) for f in dataclasses.fields(carry)}
        out = {name: jax.tree.map(lambda _: self.split(e_axis) if name in ENV_FIELDS else rep,
                                  value)
               for name, value in fields.items()}
        return carry.replace(**out)

    def map_envs(self, fn):
        """``jax.vmap(fn)`` over the E axis of every argument. In the envs layout each device
        maps its own slice (``shard_map``): the physics' batch-wide predicates and
        compaction stay on the device (left to GSPMD they become cross-device collectives
        in every solver iteration)."""
        f = jax.vmap(fn)
        if self.axis != "envs":
            return f
        return jax.shard_map(f, mesh=self.mesh, in_specs=P(AXIS), out_specs=P(AXIS),
                             check_vma=False)

    def map_seeds(self, fn):
        """``fn(carry, target)`` vmapped over stacked carries; in the seeds layout each
        device runs its own seeds' loop (``shard_map``, no communication inside)."""
        f = jax.vmap(fn, in_axes=(0, None))
        if self.axis != "seeds":
            return f
        return jax.shard_map(f, mesh=self.mesh, in_specs=(P(AXIS), P()), out_specs=P(AXIS),
                             check_vma=False)

    def constrain_carry(self, carry):
        """Inside the (unvmapped) loop body: pin the carry's layout (envs layout only; under
        ``vmap`` the seed axis is added as replicated)."""
        if self.axis != "envs":
            return carry
        one = dataclasses.replace(self, vmapped=False)
        return jax.lax.with_sharding_constraint(carry, one.carry_shardings(carry))

    def constrain_batch(self, tree):
        """A learner batch [B, ...]: split B over the mesh if it divides (envs layout)."""
        if self.axis != "envs":
            return tree
        b = jax.tree.leaves(tree)[0].shape[0]
        if b % self.n_devices:
            return self.constrain_replicated(tree)
        return jax.lax.with_sharding_constraint(tree, jax.tree.map(lambda _: self.split(0),
                                                                   tree))

    def constrain_replicated(self, tree):
        if self.axis != "envs":
            return tree
        rep = self.replicated()
        return jax.lax.with_sharding_constraint(tree, jax.tree.map(lambda _: rep, tree))


def training_layout(n_envs: int, n_seeds: Optional[int] = None,
                    devices: Optional[Sequence] = None) -> Layout:
    """The layout of a training carry (module docstring: the rule)."""
    mesh_e, d_e = axis_mesh(n_envs, devices)
    vmapped = n_seeds is not None
    if vmapped:
        mesh_s, d_s = axis_mesh(n_seeds, devices)
        if d_s > 1 and d_s >= d_e:
            return Layout(mesh_s, "seeds", True)
    if d_e > 1:
        return Layout(mesh_e, "envs", vmapped)
    if mesh_e is not None:  # multi-process, nothing divides: replicated on all devices
        return Layout(mesh_e, None, vmapped)
    return Layout(None, None, vmapped)


def put(tree, shardings):
    """Place ``tree`` with ``shardings`` (None: unchanged). Several processes: a host value
    (every process holds the same one: the carry is built from the seed on each) gives each
    process's devices their slices; an array already spread over processes is resharded by
    a jitted identity."""
    if shardings is None:
        return tree
    if jax.process_count() == 1:
        return jax.device_put(tree, shardings)

    def one(x, s):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return x if x.sharding == s else jax.jit(lambda a: a, out_shardings=s)(x)
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, s, lambda idx: host[idx])
    return jax.tree.map(one, tree, shardings)


def abstract(tree, shardings=None):
    """ShapeDtypeStructs of ``tree`` carrying ``shardings`` (None: all on the default device):
    an orbax restore template. Every leaf names its sharding, so a checkpoint saved on other
    devices (say two, restored on one) restores into it; without one, orbax refuses with
    "Topology mismatch"."""
    if shardings is None:
        one = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        shardings = jax.tree.map(lambda _: one, tree)
    return jax.tree.map(lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s),
                        tree, shardings)


def fetch(x) -> np.ndarray:
    """A (possibly sharded, possibly multi-process) array as numpy on every process."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable and not x.is_fully_replicated:
        from jax.experimental import multihost_utils
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def leaf_layout(x) -> dict:
    """Where an array lives: sharding spec, devices, the shape of one shard (for tests)."""
    s = x.sharding
    return dict(type=type(s).__name__, spec=str(getattr(s, "spec", None)),
                n_devices=len(s.device_set), shape=list(x.shape),
                shard_shape=list(s.shard_shape(x.shape)))


def planner_mesh(n: int, devices: Optional[Sequence] = None) -> Optional[Mesh]:
    """The mesh the planner splits ``n`` candidates per physics call over (None: one
    device); single-process only (a planner call is not a multi-host program)."""
    if jax.process_count() > 1:
        return None
    mesh, d = axis_mesh(n, jax.local_devices() if devices is None else devices)
    return mesh if d > 1 else None
