"""Features of every action in a state: what the action's cursor path does to the pucks.

The 645 actions are not 645 unrelated arms: action a = obj + 5 * kind grabs puck ``obj`` (or
none) and drags the cursor along the path of ``kind`` from where it is. What an action can
reveal follows from that geometry: the cursor's impulse on the grabbed puck grows with the
cursor's distance from it (SPEC section 1), so a far grab throws the puck (mass shows in how
fast it goes), and where the puck is dragged decides which other pucks it passes (the forces
between them show). :func:`action_features` writes this down for all actions at once, from the
belief observation's cursor and puck state (the last entries of
:func:`physim.belief_obs.belief_features`), so a Q-network can score an action by its effect and
generalise between actions that do alike, instead of learning each of 645 outputs from its own
few samples.

Per action (float32, about in [-1, 1]), :data:`N_FEATURES` = 34:

* object one-hot (5);
* the path's offsets from the cursor at progress 1/4, 1/2, 3/4 and 1, before clipping (8): its
  direction and easing profile;
* the path's clipped end point, (x / 3 - 1, y / 2 - 1) (2);
* for the grabbed puck (zeros when none): cursor minus puck at the path's first and last point,
  (dx / 3, dy / 2) and distance / 3 for each (6);
* distance / 3 from the path's end point to each puck (4);
* distance / 3 from the grabbed puck to each puck (4; zeros when none);
* what is still unknown about the grabbed puck: its mass entropy (1) and the force entropy of
  its pair with each puck (4; zeros for itself and when none), bits / log2(3).

With ``proximity=True`` (the belief network's ``"near"`` head), :data:`N_NEAR_FEATURES` = 9
more, for the force task: a pair's force is ``s m_i m_j / d**2`` (SPEC section 1), so what a
drag reveals about the pair (grabbed puck k, puck j) grows with how close it brings them and
for how long. The grabbed puck is taken to follow the cursor path (progress 0, 1/4, .., 1) and
every other puck to coast on its current velocity (clipped to the arena); per other puck j,
the closeness ``c_j = sqrt(mean over the 5 points of (0.5 / max(d, 0.5))**2)`` (1 at
contact, 1/4 at 2 m; the root keeps typical values away from 0):

* c_j (4; zeros for j = k and when nothing is grabbed);
* c_j times the force entropy of the pair {k, j} (4), and their sum (1).

With ``sensitivity=True`` as well (the ``"sense"`` head), :data:`N_SENSE_FEATURES` = 13 more:
what the observer's likelihood (SPEC section 4) would see of each pair's force. A force
changes a puck's velocity by about ``a tau`` within a resync window (``a = 6 / max(d, 0.5)**2``
m/s^2, the law at s = 3 and masses 2, ``tau`` = 0.1 s), and the likelihood compares speed
(scale 0.2758) and direction (scale 0.6542): the direction of a *slow* puck turns by up to pi
under a force that barely changes a fast one's, so the same closeness says far more about the
pair when one of its pucks moves slowly. At 8 points along the action (frames 5, 10, .., 40),
the grabbed puck on the cursor path with the path's velocity, the others coasting as above,
per ordered pair (i -> j) ``x = min(a tau / max(|v_j|, 0.2), pi)`` and
``e_ij = x**2 / 0.6542 + (a tau)**2 / 0.2758``; per pair q = {i, j}, ``S_q`` = the mean over
the points of ``e_ij + e_ji``:

* log(1 + S_q) / 4 (6, in FORCE_PAIRS order);
* the same times the pair's force entropy (6), and log(1 + sum_q S_q h_q) / 4 (1).

Unlike the blocks above it counts every pair, grabbed or not: grabbing a puck changes its
speed, and with it how much the pairs of that puck show. On the force task's first states
(24 training conditions, 64 random actions each, gains from 16 truths), the rank
correlation of ``sum_q S_q`` with the planner's expected gain is 0.42 per state, against at
most 0.26 for any single feature above (docs/agents.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from physim.actions import N_ACTIONS, N_OBJECTS, action_offsets, clip_cursor
from physim.hypotheses import FORCE_PAIRS, N_PUCKS

N_FEATURES = 34
N_NEAR_FEATURES = 9
N_SENSE_FEATURES = 13
TAIL = 1 + 2 + N_PUCKS * 4 + N_PUCKS * 3 + N_PUCKS + len(FORCE_PAIRS)
"""The belief observation's last entries this reads: actions taken, cursor, the pucks' state,
the cursor's offset from each puck, the entropy left per puck and pair (physim.belief_obs)."""

# PAIR_OF[k, j]: the index in FORCE_PAIRS of the pair {k, j} (-1 on the diagonal)
PAIR_OF = -np.ones((N_PUCKS, N_PUCKS), np.int64)
for _q, (_i, _j) in enumerate(FORCE_PAIRS):
    PAIR_OF[_i, _j] = PAIR_OF[_j, _i] = _q

_SCALE = np.array([3.0, 2.0], np.float32)


def _static_tables(n_frames: int):
    """Per action: object one-hot [A, 5], offsets at 4 progress points [A, 4, 2], first-frame
    offset [A, 2] (numpy, computed once)."""
    a = jnp.arange(N_ACTIONS)
    p = jnp.asarray([0.25, 0.5, 0.75, 1.0], jnp.float32)
    first = jnp.asarray([1.0 / n_frames], jnp.float32)
    # vmapped over the actions, eagerly: op by op as one action at a time would run (the same
    # values), but one dispatch per op instead of 645 (31 s -> 4 s on the 2-core CPU)
    offsets = np.asarray(jax.vmap(lambda i: action_offsets(i, p))(a))
    first_off = np.asarray(jax.vmap(lambda i: action_offsets(i, first)[0])(a))
    onehot = np.eye(N_OBJECTS, dtype=np.float32)[np.asarray(a) % N_OBJECTS]
    return onehot, offsets.astype(np.float32), first_off.astype(np.float32)


_TABLES: dict = {}


def tables(n_frames: int = 40):
    """The static per-action tables for T = ``n_frames``, computed once (eagerly, even when
    first asked for inside a trace)."""
    if n_frames not in _TABLES:
        with jax.ensure_compile_time_eval():
            _TABLES[n_frames] = _static_tables(n_frames)
    return _TABLES[n_frames]


def n_features(proximity: bool = False, sensitivity: bool = False) -> int:
    """Features per action: 34, 43 with the proximity block, 56 with the sensitivity block
    as well."""
    return N_FEATURES + (N_NEAR_FEATURES if proximity else 0) + (
        N_SENSE_FEATURES if sensitivity else 0)


_DT = 1.0 / 60.0
_ARENA_LOW = np.array([0.25, 0.25], np.float32)
_ARENA_HIGH = np.array([5.75, 3.75], np.float32)
_CONTACT = 0.5  # m, two radii: the force law's clamp (SPEC section 1)
# the sensitivity block: the force law's scale (s = 3, masses 2), the window time, the speed
# floor, the observer's speed and direction scales (SPEC section 4)
_SENSE_ACC, _SENSE_TAU, _SENSE_MIN_SPEED = 6.0, 0.1, 0.2
_SPEED_SCALE, _ANGLE_SCALE = 0.2758276, 0.6542066
_SENSE_POINTS = 8


def action_features(belief, n_frames: int = 40, proximity: bool = False,
                    sensitivity: bool = False, actions=None):
    """belief float32 [..., D_b] (the belief part of the observation) -> [..., 645, F],
    F = :func:`n_features` (proximity, sensitivity) (34, 43 or 56; sensitivity needs
    proximity). With ``actions`` int [...] (one per row): the features of those actions
    only, [..., 1, F]; the sensitivity block, by far the costliest, is then computed for
    them alone (what the learner's loss needs)."""
    if sensitivity and not proximity:
        raise ValueError("the sensitivity block comes after the proximity block: "
                         "sensitivity=True needs proximity=True")
    onehot, offsets, first_off = (jnp.asarray(t) for t in tables(n_frames))
    batch = belief.shape[:-1]
    scale = jnp.asarray(_SCALE)
    cursor, pos, vel, h_mass, h_pair = read_state(belief)
    # per puck k: its pair entropies with each puck j, [..., 4, 4] (0 on the diagonal)
    pair_idx = jnp.asarray(np.maximum(PAIR_OF, 0))
    h_kj = jnp.where(jnp.asarray(PAIR_OF >= 0), h_pair[..., pair_idx], 0.0)
    end = clip_cursor(cursor[..., None, :] + offsets[:, -1])             # [..., A, 2]
    start = clip_cursor(cursor[..., None, :] + first_off)                # [..., A, 2]
    obj = jnp.asarray(np.arange(N_ACTIONS) % N_OBJECTS)
    grabbed = onehot[:, 1:]                                              # [A, 4]
    p_k = jnp.einsum("ak,...kd->...ad", grabbed, pos)                    # [..., A, 2]
    has = (obj > 0).astype(jnp.float32)[:, None]                         # [A, 1]

    def pull(c):
        d = c - p_k
        dist = jnp.sqrt(jnp.sum(jnp.square(d), -1, keepdims=True))
        return jnp.concatenate([d / scale, dist / 3.0], -1) * has

    def dists(x):  # [..., A, 2] -> distance to each puck [..., A, 4]
        return jnp.sqrt(jnp.sum(jnp.square(x[..., :, None, :] - pos[..., None, :, :]), -1) + 1e-12)

    shape = batch + (N_ACTIONS,)
    unknown_k = jnp.concatenate([h_mass[..., :, None], h_kj], -1)      # [..., 4, 5]
    feats = [jnp.broadcast_to(onehot, shape + (N_OBJECTS,)),
             jnp.broadcast_to(offsets.reshape(N_ACTIONS, 8), shape + (8,)),
             end / scale - 1.0, pull(start), pull(end), dists(end) / 3.0,
             dists(p_k) / 3.0 * has, jnp.einsum("ak,...kf->...af", grabbed, unknown_k)]
    if proximity:
        prog = jnp.asarray([0.0, 0.25, 0.5, 0.75, 1.0], jnp.float32)     # [P]
        # the grabbed puck along the cursor path: its start, then the path points [..., A, P, 2]
        path = clip_cursor(cursor[..., None, None, :] + offsets)
        path = jnp.concatenate([jnp.broadcast_to(p_k[..., None, :], path.shape[:-2] + (1, 2)),
                                path], axis=-2)
        # the others coasting [..., P, 4, 2]
        t = prog[:, None, None] * (n_frames * _DT)
        others = jnp.clip(pos[..., None, :, :] + vel[..., None, :, :] * t,
                          jnp.asarray(_ARENA_LOW), jnp.asarray(_ARENA_HIGH))
        d = jnp.sqrt(jnp.sum(jnp.square(path[..., :, :, None, :] - others[..., None, :, :, :]),
                             -1) + 1e-12)                                 # [..., A, P, 4]
        close = jnp.sqrt(jnp.mean(jnp.square(_CONTACT / jnp.maximum(d, _CONTACT)), axis=-2))
        close = close * has * (1.0 - grabbed)  # zero for the grabbed puck itself and for none
        h_near = close * jnp.einsum("ak,...kj->...aj", grabbed, h_kj)
        feats += [close, h_near, jnp.sum(h_near, -1, keepdims=True)]
    out = jnp.concatenate(feats, axis=-1)
    if actions is not None:
        out = jnp.take_along_axis(out, jnp.asarray(actions)[..., None, None], axis=-2)
    if sensitivity:
        s_q = _pair_sensitivity(cursor, pos, vel, n_frames, actions)       # [..., A or 1, 6]
        s_h = s_q * h_pair[..., None, :]
        out = jnp.concatenate([out, jnp.log1p(s_q) / 4.0, jnp.log1p(s_h) / 4.0,
                               jnp.log1p(jnp.sum(s_h, -1, keepdims=True)) / 4.0], axis=-1)
    return out


def read_state(belief):
    """The belief observation's last :data:`TAIL` entries, back in the world's units:
    belief [..., D_b] -> cursor [..., 2] (m), the pucks' positions and velocities
    [..., 4, 2] (m, m/s), the entropy left per puck's mass [..., 4] and per pair's force
    [..., 6] (FORCE_PAIRS order; bits / log2(3))."""
    tail = belief[..., -TAIL:]
    scale = jnp.asarray(_SCALE)
    cursor = (tail[..., 1:3] + 1.0) * scale
    world = tail[..., 3:3 + N_PUCKS * 4].reshape(belief.shape[:-1] + (N_PUCKS, 4))
    pos = (world[..., :2] + 1.0) * scale
    vel = world[..., 2:] * 5.0
    unknown = tail[..., 3 + N_PUCKS * 7:]
    return cursor, pos, vel, unknown[..., :N_PUCKS], unknown[..., N_PUCKS:]


def _sense_offsets(n_frames: int):
    """The path offsets at frames T/8, 2T/8, .., T [A, 8, 2] (numpy, computed once)."""
    key = ("sense", n_frames)
    if key not in _TABLES:
        with jax.ensure_compile_time_eval():
            p = jnp.arange(1, _SENSE_POINTS + 1, dtype=jnp.float32) / _SENSE_POINTS
            _TABLES[key] = np.asarray(jax.vmap(lambda i: action_offsets(i, p))(
                jnp.arange(N_ACTIONS))).astype(np.float32)
    return _TABLES[key]


def _pair_sensitivity(cursor, pos, vel, n_frames, actions=None):
    """S_q of the module docstring: cursor [..., 2], pos / vel [..., 4, 2] (m, m/s) ->
    float32 [..., 645, 6], or [..., 1, 6] for ``actions`` int [...]."""
    e = jnp.mean(rollout(cursor, pos, vel, n_frames, actions)["e"], axis=-3)   # [..., A, 4, 4]
    i_idx = np.array([i for i, _ in FORCE_PAIRS])
    j_idx = np.array([j for _, j in FORCE_PAIRS])
    return e[..., i_idx, j_idx] + e[..., j_idx, i_idx]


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
