"""What one action does to the pucks, as the belief network sees it: a cheap picture of its
rollout, for every action at once.

:func:`read_state` reads the cursor, the pucks' state and the entropy left per puck and pair
back from their blocks of the belief features (:func:`physim.belief_obs.belief_features`;
their places: :func:`physim.belief_obs.layout_of_size`).
:func:`rollout` then follows each action at 8 points (frames T/8, 2T/8, .., T): the grabbed
puck on the cursor path with the path's velocity, every other puck coasting on its velocity
(clipped to the arena). At each point it gives what the observer's likelihood (docs/spec.md,
section 4) would see of each ordered pair's force. A force changes a puck's velocity by about
``a tau`` within a resync window (``a = 6 / max(d, 0.5)**2`` m/s^2, the law at s = 3 and masses
2, ``tau`` = 0.1 s), and the likelihood compares speed (scale 0.2758) and direction (scale
0.6542): the direction of a *slow* puck turns by up to pi under a force that barely changes a
fast one's. So per ordered pair (i -> j) ``x = min(a tau / max(|v_j|, 0.2), pi)`` and
``e_ij = x**2 / 0.6542 + (a tau)**2 / 0.2758``. :mod:`agents.dqn.factor_features` turns this
into per-puck and per-pair features.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from physim.actions import N_ACTIONS, N_OBJECTS, action_offsets, clip_cursor
from physim.belief_obs import layout_of_size
from physim.hypotheses import N_PUCKS


_SCALE = np.array([3.0, 2.0], np.float32)
_TABLES: dict = {}

_DT = 1.0 / 60.0
_ARENA_LOW = np.array([0.25, 0.25], np.float32)
_ARENA_HIGH = np.array([5.75, 3.75], np.float32)
_CONTACT = 0.5  # m, two radii: the force law's clamp (docs/spec.md, section 1)
# the sensitivity block: the force law's scale (s = 3, masses 2), the window time, the speed
# floor, the observer's speed and direction scales (docs/spec.md, section 4)
_SENSE_ACC, _SENSE_TAU, _SENSE_MIN_SPEED = 6.0, 0.1, 0.2
_SPEED_SCALE, _ANGLE_SCALE = 0.2758276, 0.6542066
_SENSE_POINTS = 8


def read_state(belief):
    """The cursor, the pucks and what is unknown of them, back in the world's units, from
    the belief features: belief [..., D_b] -> cursor [..., 2] (m), the pucks' positions and
    velocities [..., 4, 2] (m, m/s), the entropy left per puck's mass [..., 4] and per pair's
    force [..., 6] (FORCE_PAIRS order; bits / log2(3)). ValueError if D_b is too small to be
    belief features (:func:`physim.belief_obs.layout_of_size`)."""
    at = layout_of_size(belief.shape[-1])
    scale = jnp.asarray(_SCALE)
    cursor = (belief[..., at.cursor] + 1.0) * scale
    world = belief[..., at.pucks].reshape(belief.shape[:-1] + (N_PUCKS, 4))
    pos = (world[..., :2] + 1.0) * scale
    vel = world[..., 2:] * 5.0
    return cursor, pos, vel, belief[..., at.unknown_mass], belief[..., at.unknown_force]


def _sense_offsets(n_frames: int):
    """The path offsets at frames T/8, 2T/8, .., T [A, 8, 2] (numpy, computed once)."""
    key = ("sense", n_frames)
    if key not in _TABLES:
        with jax.ensure_compile_time_eval():
            p = jnp.arange(1, _SENSE_POINTS + 1, dtype=jnp.float32) / _SENSE_POINTS
            _TABLES[key] = np.asarray(jax.vmap(lambda i: action_offsets(i, p))(
                jnp.arange(N_ACTIONS))).astype(np.float32)
    return _TABLES[key]


def rollout(cursor, pos, vel, n_frames: int = 40, actions=None) -> dict:
    """The sensitivity block's picture of an action, at frames T/8, 2T/8, .., T (P = 8): the
    grabbed puck on the cursor path with the path's velocity, the others coasting on their
    velocity (clipped to the arena). cursor [..., 2], pos / vel [..., 4, 2] (m, m/s) -> a
    dict of float32 arrays (A = 645, or 1 for ``actions`` int [...]):

    * ``grabbed`` [(...,) A, 4]: which puck the action grabs (one-hot, zeros for none);
    * ``path`` [..., A, P, 2]: the cursor (m);
    * ``speed`` [..., A, P, 4] (m/s); ``d`` [..., A, P, 4, 4]: the distance between pucks (m);
    * ``e`` [..., A, P, 4, 4]: ``e_ij`` of the module docstring, what the observer would see
      of the force of i on j at each point.
    """
    off = jnp.asarray(_sense_offsets(n_frames))                          # [A, P, 2]
    obj = np.arange(N_ACTIONS) % N_OBJECTS
    grabbed = jnp.asarray(np.eye(N_OBJECTS, dtype=np.float32)[obj][:, 1:])   # [A, 4]
    if actions is not None:  # [..., 1, P, 2] and [..., 1, 4]
        actions = jnp.asarray(actions)[..., None]
        off, grabbed = off[actions], grabbed[actions]
    t = jnp.arange(1, _SENSE_POINTS + 1, dtype=jnp.float32) * (n_frames * _DT / _SENSE_POINTS)
    coast = jnp.clip(pos[..., None, :, :] + vel[..., None, :, :] * t[:, None, None],
                     jnp.asarray(_ARENA_LOW), jnp.asarray(_ARENA_HIGH))   # [..., P, 4, 2]
    path = clip_cursor(cursor[..., None, None, :] + off)                 # [..., A, P, 2]
    prev = jnp.concatenate([jnp.broadcast_to(cursor[..., None, None, :], path[..., :1, :].shape),
                            path[..., :-1, :]], axis=-2)
    path_v = (path - prev) / (n_frames * _DT / _SENSE_POINTS)            # [..., A, P, 2]
    g = grabbed[..., :, None, :, None]                                   # [(...,) A, 1, 4, 1]
    x = g * path[..., :, :, None, :] + (1.0 - g) * coast[..., None, :, :, :]       # [..., A, P, 4, 2]
    v = g * path_v[..., :, :, None, :] + (1.0 - g) * vel[..., None, None, :, :]
    speed = jnp.sqrt(jnp.sum(jnp.square(v), -1) + 1e-12)                 # [..., A, P, 4]
    d = jnp.sqrt(jnp.sum(jnp.square(x[..., :, None, :] - x[..., None, :, :]), -1) + 1e-12)
    dv = _SENSE_ACC / jnp.square(jnp.maximum(d, _CONTACT)) * _SENSE_TAU  # [..., A, P, 4, 4]
    turn = jnp.minimum(dv / jnp.maximum(speed[..., None, :], _SENSE_MIN_SPEED), jnp.pi)
    e = jnp.square(turn) / _ANGLE_SCALE + jnp.square(dv) / _SPEED_SCALE  # [i, j]: on j from i
    return dict(grabbed=grabbed, path=path, speed=speed, d=d, e=e)
