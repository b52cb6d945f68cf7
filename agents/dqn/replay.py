"""A uniform replay buffer as a pytree (circular, fixed capacity), for the ``fast`` preset.

Written by hand (a few lines) rather than pulling in flashbax: one flat transition buffer
with uniform sampling is all DQN needs here, and it must vmap over seeds and sit in a
checkpoint like every other leaf of the training state.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transitions:
    """A batch of transitions: obs / next_obs float32 [B, D], action int32 [B],
    reward float32 [B] (bits), done float32 [B] (1 = terminal: no bootstrap)."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    done: jax.Array


@struct.dataclass
class ReplayBuffer:
    """data: Transitions [C, ...]; insert: int32 [] next slot; size: int32 [] filled slots."""

    data: Transitions
    insert: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.data.action.shape[0]


def init_replay(capacity: int, obs_size: int) -> ReplayBuffer:
    """An empty buffer of ``capacity`` transitions of observations [obs_size]."""
    z = jnp.zeros
    data = Transitions(obs=z((capacity, obs_size), jnp.float32),
                       action=z((capacity,), jnp.int32), reward=z((capacity,), jnp.float32),
                       next_obs=z((capacity, obs_size), jnp.float32),
                       done=z((capacity,), jnp.float32))
    return ReplayBuffer(data=data, insert=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def add(buf: ReplayBuffer, batch: Transitions) -> ReplayBuffer:
    """Append a batch [B] (B <= capacity), overwriting the oldest entries."""
    cap = buf.capacity
    b = batch.action.shape[0]
    chex.assert_equal(b <= cap, True)
    idx = (buf.insert + jnp.arange(b, dtype=jnp.int32)) % cap
    data = jax.tree.map(lambda d, x: d.at[idx].set(x.astype(d.dtype)), buf.data, batch)
    return ReplayBuffer(data=data, insert=(buf.insert + b) % cap,
                        size=jnp.minimum(buf.size + b, cap))


def sample(buf: ReplayBuffer, key: jax.Array, batch_size: int) -> Transitions:
    """``batch_size`` transitions drawn uniformly (with replacement) from the filled slots."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return jax.tree.map(lambda d: d[idx], buf.data)
