"""A hand-written controller for the free-mouse task: a yardstick for learned mouse agents.

What it does, every window, from the observation alone (so it plays any
:class:`physim.mouse.MouseEnv` observation layout: the window's frames come first and the
10 mouse features last in both ``"frames"`` and ``"frames+belief"``):

* holding nothing: move onto the puck nearest to where it will be when the next window
  starts (its last frame's velocity carried on for one window; the ``reach`` feature, led),
  button down, so that the next window starts on it and grabs it;
* holding puck k: move the cursor, at most at full speed, to a point ``past`` metres beyond
  the puck farthest from k, on the line from k through it, button down: k is dragged and
  flung across the box towards that puck (a collision or a close pass: mass or force
  evidence);
* once k's centre is within ``near`` metres of that puck: release (button -1), and start over.

It knows nothing of the belief, so it is the mouse counterpart of a fixed "throw one puck at
another" strategy, not of the planner. docs/mouse.md reports its frames to 95% against
random mouse actions and brax's PPO.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from agents.mouse_evaluation import MousePolicy
from physim.actions import N_OBJECTS
from physim.mouse import MAX_CURSOR_SPEED, MOUSE_FEATURES, WINDOW_FRAMES

# the window's frames [10, 4 pucks, (m, phi, x, y)] open the observation
_FRAMES = WINDOW_FRAMES * 4 * 4
# the mouse features (MOUSE_FEATURES) close it: cursor [2] | held one-hot [5] | reach [2] |
# under [1]
_CURSOR_SCALE = (3.0, 2.0)          # cursor feature = cursor / scale - 1


def scripted_mouse_policy(near: float = 0.5, past: float = 3.0) -> MousePolicy:
    """The controller of the module docstring as a :class:`MousePolicy` (deterministic; the
    key is unused). ``near``, ``past``: metres, >= 0 (ValueError otherwise)."""
    near, past = float(near), float(past)
    if not (near >= 0 and past >= 0):
        raise ValueError(f"near and past must be >= 0 metres, got {near!r}, {past!r}")
    return MousePolicy(_scripted_act(near, past))


@functools.lru_cache(maxsize=16)
def _scripted_act(near: float, past: float):
    def act(params, key, obs):
        """obs float [..., D] -> action float32 [..., 3]."""
        mouse = obs[..., obs.shape[-1] - MOUSE_FEATURES:]
        cursor = (mouse[..., 0:2] + 1.0) * jnp.asarray(_CURSOR_SCALE, jnp.float32)
        held = jnp.argmax(mouse[..., 2:2 + N_OBJECTS], axis=-1)        # 0 none, 1..4
        frames = jnp.reshape(obs[..., :_FRAMES], obs.shape[:-1] + (WINDOW_FRAMES, 4, 4))
        pos = frames[..., -1, :, 2:4]                                     # [..., 4, 2]
        # where each puck will be when the next window starts (its last frame's velocity)
        ahead = pos + WINDOW_FRAMES * (pos - frames[..., -2, :, 2:4])
        gap = ahead - cursor[..., None, :]
        near_k = jnp.argmin(jnp.linalg.norm(gap, axis=-1), axis=-1)
        onto = jnp.sum(jnp.where(jax.nn.one_hot(near_k, 4, dtype=bool)[..., None], gap, 0.0),
                       axis=-2)
        reach = jnp.clip(onto / (WINDOW_FRAMES * MAX_CURSOR_SPEED), -1.0, 1.0)
        k = jnp.clip(held - 1, 0, 3)
        mine = jax.nn.one_hot(k, 4, dtype=bool)
        pk = jnp.sum(jnp.where(mine[..., None], pos, 0.0), axis=-2)      # [..., 2]
        dist = jnp.where(mine, -1.0, jnp.linalg.norm(pos - pk[..., None, :], axis=-1))
        far = jnp.max(dist, axis=-1)
        pj = jnp.sum(jnp.where(jax.nn.one_hot(jnp.argmax(dist, axis=-1), 4, dtype=bool)[..., None],
                               pos, 0.0), axis=-2)
        goal = pj + past * (pj - pk) / jnp.maximum(far[..., None], 1e-3)
        fling = jnp.clip((goal - cursor) / (WINDOW_FRAMES * MAX_CURSOR_SPEED), -1.0, 1.0)
        holding = held > 0
        velocity = jnp.where(holding[..., None], fling, reach)
        button = jnp.where(holding & (far < near), -1.0, 1.0)
        return jnp.concatenate([velocity, button[..., None]], axis=-1).astype(jnp.float32)

    return act
