"""Features of every action per puck and per pair: what the belief network scores.

The observer's posterior factorises nearly into one mass per puck and one force per pair, and
what an action reveals is roughly a sum over those factors: how much is still unknown about
each, times how hard the action exercises it. Every puck and every pair gets the same
features in the same order, so one small network, shared by all pucks (and one by all pairs),
scores each factor and the network sums them: what it learns about one pair holds for the
other five.

Both come from :func:`agents.dqn.action_rollout.rollout` (the grabbed puck on the cursor path,
the others coasting; 8 points along the action). Per puck k, :data:`N_PUCK_FEATURES` = 10:

* its mass entropy; whether the action grabs it; if so, the cursor's distance from it now and
  at the path's end / 3 (the pull that throws it);
* its mean and largest speed along the action / 5;
* its pairs' mean force entropy; its mean closeness to the others (``c`` below);
* log(1 + the sensitivity of its pairs, summed) / 4; the share of points at which it touches
  another puck (distance < 0.55 m: a collision, which shows the masses).

Per pair q = {i, j} (FORCE_PAIRS order), :data:`N_PAIR_FEATURES` = 10:

* its force entropy h_q; log(1 + S_q) / 4 (the sensitivity of
  :mod:`agents.dqn.action_rollout`) and that times h_q;
* the closeness ``c = sqrt(mean (0.5 / max(d, 0.5))**2)``, the smallest and the mean distance
  / 3, the share of points in contact;
* how many of its pucks the action grabs (0, 1); the mean of the slower puck's speed / 5;
  the mean mass entropy of its two pucks.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from agents.dqn.action_rollout import read_state, rollout
from physim.hypotheses import FORCE_PAIRS

N_PUCK_FEATURES = 10
N_PAIR_FEATURES = 10
_CONTACT = 0.5
_TOUCH = 0.55
_I = np.array([i for i, _ in FORCE_PAIRS])
_J = np.array([j for _, j in FORCE_PAIRS])


def factor_features(belief, n_frames: int = 40, actions=None):
    """belief float32 [..., D_b] -> (pucks [..., A, 4, 10], pairs [..., A, 6, 10]), A = 645,
    or 1 for ``actions`` int [...] (one per row)."""
    cursor, pos, vel, h_mass, h_pair = read_state(belief)
    r = rollout(cursor, pos, vel, n_frames, actions)
    g, path, speed, d, e = r["grabbed"], r["path"], r["speed"], r["d"], r["e"]
    batch_a = speed.shape[:-2]                                           # [..., A]
    g = jnp.broadcast_to(g, batch_a + (4,))
    pull_now = jnp.sqrt(jnp.sum(jnp.square(cursor[..., None, None, :] - pos[..., None, :, :]),
                                -1))                                     # [..., 1, 4]
    pull_end = jnp.sqrt(jnp.sum(jnp.square(path[..., -1:, :] - pos[..., None, :, :]), -1))
    off_diag = jnp.asarray(1.0 - np.eye(4, dtype=np.float32))
    close_pt = jnp.square(_CONTACT / jnp.maximum(d, _CONTACT))           # [..., A, P, 4, 4]
    close = jnp.sqrt(jnp.mean(close_pt, -3))                             # [..., A, 4, 4]
    touch = (d < _TOUCH).astype(jnp.float32) * off_diag                  # [..., A, P, 4, 4]
    s_ij = jnp.mean(e, -3)                                               # [..., A, 4, 4]
    s_sym = (s_ij + jnp.swapaxes(s_ij, -1, -2)) * off_diag
    h_kj = jnp.zeros(h_pair.shape[:-1] + (4, 4), h_pair.dtype)
    h_kj = h_kj.at[..., _I, _J].set(h_pair).at[..., _J, _I].set(h_pair)   # [..., 4, 4]
    pucks = jnp.stack([
        jnp.broadcast_to(h_mass[..., None, :], batch_a + (4,)),
        g,
        g * pull_now / 3.0,
        g * pull_end / 3.0,
        jnp.mean(speed, -2) / 5.0,
        jnp.max(speed, -2) / 5.0,
        jnp.broadcast_to(jnp.sum(h_kj, -1)[..., None, :] / 3.0, batch_a + (4,)),
        jnp.sum(close * off_diag, -1) / 3.0,
        jnp.log1p(jnp.sum(s_sym, -1)) / 4.0,
        jnp.mean(jnp.max(touch, -1), -2),
    ], -1)
    s_q = s_sym[..., _I, _J]                                             # [..., A, 6]
    h_q = jnp.broadcast_to(h_pair[..., None, :], s_q.shape)
    d_q = d[..., _I, _J]                                                 # [..., A, P, 6]
    slow = jnp.minimum(speed[..., _I], speed[..., _J])                   # [..., A, P, 6]
    pairs = jnp.stack([
        h_q,
        jnp.log1p(s_q) / 4.0,
        h_q * jnp.log1p(s_q) / 4.0,
        close[..., _I, _J],
        jnp.min(d_q, -2) / 3.0,
        jnp.mean(d_q, -2) / 3.0,
        jnp.mean((d_q < _TOUCH).astype(jnp.float32), -2),
        g[..., _I] + g[..., _J],
        jnp.mean(slow, -2) / 5.0,
        jnp.broadcast_to((h_mass[..., _I] + h_mass[..., _J])[..., None, :] / 2.0, s_q.shape),
    ], -1)
    return pucks, pairs
