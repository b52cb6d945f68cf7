"""The windows a predictor predicts, cut from an action's frames, and an episode's store of them.

An action's T frames (40) split into W windows of ``window_frames`` frames (10, the observer's
resync window; W = 4). A :class:`Windows` entry is one window of the true world as the agent
saw it: the four pucks' state (x, y, vx, vy) at the window's start (the frame before its
first; for the first window, the last frame of the previous observation) and at its end (its
last frame), the cursor at the window's start, middle and end, and the held puck (0 none,
1..4, the action's). Velocities come from the frames' (speed, direction):
``v = m (cos phi, sin phi)``.

:class:`EpisodeWindows` holds the windows of an episode's actions so far, ``capacity``
actions of W windows each, with the count of actions stored: what the predictor's episode
posterior is fitted to (:mod:`agents.curiosity.rewards`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from physim.actions import decode_action
from physim.physics.state import N_PUCKS


@struct.dataclass
class Windows:
    """start, end float32 [..., 4, 4] (x, y, vx, vy per puck); cursor float32 [..., 3, 2]
    (start, middle, end of the window); held int32 [...] (0: none, k: puck k)."""

    start: jax.Array
    end: jax.Array
    cursor: jax.Array
    held: jax.Array


def frame_states(frames) -> jax.Array:
    """Observation frames [..., 4, 4] (m, phi, x, y) -> puck states [..., 4, 4] (x, y, vx, vy)."""
    m, phi = frames[..., 0], frames[..., 1]
    return jnp.stack([frames[..., 2], frames[..., 3], m * jnp.cos(phi), m * jnp.sin(phi)], -1)


def action_windows(last_frame, frames, cursor, action, window_frames: int) -> Windows:
    """The windows of one action: ``last_frame`` [4, 4] (the frame before the action, from the
    previous observation), ``frames`` [T, 4, 4] (the action's observation), ``cursor`` [2]
    (where the action starts), ``action`` int32 [] -> Windows [W] (W = T / window_frames)."""
    n_frames = frames.shape[0]
    n_win = n_frames // window_frames
    obj, path = decode_action(action, cursor, n_frames)
    states = frame_states(jnp.concatenate([last_frame[None], frames], 0))      # [T + 1, 4, 4]
    track = jnp.concatenate([jnp.asarray(cursor, jnp.float32)[None], path], 0)  # [T + 1, 2]
    first = jnp.arange(n_win) * window_frames
    last = first + window_frames
    mid = first + window_frames // 2
    return Windows(start=states[first], end=states[last],
                   cursor=jnp.stack([track[first], track[mid], track[last]], 1),
                   held=jnp.broadcast_to(obj, (n_win,)).astype(jnp.int32))


@struct.dataclass
class EpisodeWindows:
    """windows: Windows [capacity, W]; n: int32 [] (actions stored, the first n rows)."""

    windows: Windows
    n: jax.Array

    @property
    def capacity(self) -> int:
        return self.windows.held.shape[-2]

    @property
    def valid(self) -> jax.Array:
        """bool [..., capacity]: the rows that hold an action."""
        return jnp.arange(self.capacity) < self.n[..., None]


def empty_episode(capacity: int, n_windows: int) -> EpisodeWindows:
    z = jnp.zeros
    w = Windows(start=z((capacity, n_windows, N_PUCKS, 4), jnp.float32),
                end=z((capacity, n_windows, N_PUCKS, 4), jnp.float32),
                cursor=z((capacity, n_windows, 3, 2), jnp.float32),
                held=z((capacity, n_windows), jnp.int32))
    return EpisodeWindows(windows=w, n=jnp.zeros((), jnp.int32))


def add_action(ep: EpisodeWindows, new: Windows) -> EpisodeWindows:
    """``ep`` with an action's windows [W] in row n (dropped when the episode is full)."""
    put = lambda a, x: a.at[ep.n].set(x, mode="drop")  # noqa: E731
    return EpisodeWindows(windows=jax.tree.map(put, ep.windows, new),
                          n=jnp.minimum(ep.n + 1, ep.capacity))
