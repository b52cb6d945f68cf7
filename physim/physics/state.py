"""The world's dynamic state as a pytree."""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
from flax import struct

N_PUCKS = 4
PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))  # puck-puck contacts, in solver order
N_PAIRS = len(PAIRS)
N_WALLS = 4  # bottom, top, left, right


@struct.dataclass
class PuckState:
    """Positions and velocities of the four pucks, plus Box2D's warm-start impulses.

    pos, vel:      [..., 4, 2] float32 (metres, metres per second).
    pair_impulse:  [..., 6, 2] accumulated (normal, tangent) impulse of each puck-puck contact
                   in ``PAIRS`` order, from the last frame; None means a fresh world (zeros).
    wall_impulse:  [..., 4, 4, 2] the same for puck x wall (bottom, top, left, right).

    ``PuckState(pos=..., vel=...)`` is a fresh world, as a new pybox2d world would be.
    """

    pos: jax.Array
    vel: jax.Array
    pair_impulse: Optional[jax.Array] = None
    wall_impulse: Optional[jax.Array] = None

    def with_solver_state(self) -> "PuckState":
        """The same state with explicit zero impulses where they were None (for lax.scan carries)."""
        pos = jnp.asarray(self.pos, jnp.float32)
        batch = pos.shape[:-2]
        # zeros derived from pos, so that they vary over a shard_map axis as pos does
        zero = jnp.zeros_like(pos[..., :1, :1])
        pair = self.pair_impulse
        wall = self.wall_impulse
        if pair is None:
            pair = jnp.broadcast_to(zero, batch + (N_PAIRS, 2))
        if wall is None:
            wall = jnp.broadcast_to(zero[..., None], batch + (N_PUCKS, N_WALLS, 2))
        return self.replace(pos=jnp.asarray(self.pos, jnp.float32),
                            vel=jnp.asarray(self.vel, jnp.float32),
                            pair_impulse=pair, wall_impulse=wall)
