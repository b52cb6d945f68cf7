"""Leading batch axes for functions written on flat batches, and their vmap rule.

physim's physics takes any leading batch axes on every argument (they broadcast like numpy)
and runs them as one flat batch. Under ``jax.vmap`` its ``lax.cond`` branches would become
selects that run both sides and let XLA fuse the whole solver into one chain (minutes to
compile); ``self_batching`` gives such a function a vmap rule that simply moves the mapped
axis in front of the batch axes and calls it again.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from physim.physics.state import PuckState

# trailing (non-batch) ranks of a PuckState's leaves, in field order
STATE_TRAILING = PuckState(pos=2, vel=2, pair_impulse=2, wall_impulse=3)


def flatten_batch(args, trailing):
    """Broadcast every leaf of ``args`` to one batch shape and flatten it to [B, ...].

    trailing: per leaf (tree_leaves order) the rank of its non-batch part.
    Returns (batch shape, args with [B, ...] leaves).
    """
    leaves, tdef = jax.tree_util.tree_flatten(args)
    batch = jnp.broadcast_shapes(*(x.shape[:x.ndim - t] for x, t in zip(leaves, trailing)))
    n = math.prod(batch)
    flat = [jnp.broadcast_to(x, batch + x.shape[x.ndim - t:]).reshape((n,) + x.shape[x.ndim - t:])
            for x, t in zip(leaves, trailing)]
    return batch, jax.tree_util.tree_unflatten(tdef, flat)


def lift(args, batched, trailing):
    """Give each batched leaf singleton axes after the mapped axis 0, so that every leaf's own
    batch axes stay right-aligned with the others' (numpy broadcasting) under the new axis."""
    leaves, tdef = jax.tree_util.tree_flatten(args)
    assert len(leaves) == len(batched) == len(trailing)
    own = [x.ndim - t - int(b) for x, b, t in zip(leaves, batched, trailing)]
    rank = max(own)
    out = [x.reshape(x.shape[:1] + (1,) * (rank - r) + x.shape[1:]) if b else x
           for x, b, r in zip(leaves, batched, own)]
    return jax.tree_util.tree_unflatten(tdef, out)


def self_batching(impl, trailing, mapped_out_axis: int = 0):
    """``impl`` (any leading batch axes on all arguments) with a vmap rule that calls itself.

    trailing: per argument leaf the rank of its non-batch part. The outputs' batch axes
    start at ``mapped_out_axis`` (1 for a time-first trajectory).
    """

    @jax.custom_batching.custom_vmap
    def fn(*args):
        return impl(*args)

    @fn.def_vmap
    def rule(axis_size, in_batched, *args):
        out = fn(*lift(args, jax.tree_util.tree_leaves(in_batched), trailing))
        if mapped_out_axis:
            out = jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, mapped_out_axis, 0), out)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return fn
