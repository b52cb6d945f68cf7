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

With ``aim="far"`` (the default) it knows nothing of the belief, so it is the mouse
counterpart of a fixed "throw one puck at another" strategy, not of the planner. With
``aim="uncertain"`` it reads the belief summary's "what is still unknown" block (the
observation must be ``"frames+belief"``) and picks what to grab and where to fling it by the
task's property:

* mass task: grab the puck whose mass is least known (its mass marginal's entropy; the
  nearest among near-ties), fling it past the least known of the others;
* force task: grab the nearer puck of the pair whose force is least known, fling it past
  the other; holding k, the partner is the puck j whose pair (k, j) is least known.

docs/mouse.md reports its frames to 95% against random mouse actions and brax's PPO.
"""

from __future__ import annotations

import functools
from typing import Optional

import jax
import jax.numpy as jnp

from agents.mouse.evaluation import MousePolicy
from physim.actions import N_OBJECTS
from physim.hypotheses import FORCE_PAIRS
from physim.mouse import BELIEF_LAYOUT, MAX_CURSOR_SPEED, MOUSE_FEATURES, WINDOW_FRAMES
from physim.observer import TARGETS

# the window's frames [10, 4 pucks, (m, phi, x, y)] open the observation
_FRAMES = WINDOW_FRAMES * 4 * 4
# the mouse features (MOUSE_FEATURES) close it: cursor [2] | held one-hot [5] | reach [2] |
# under [1]
_CURSOR_SCALE = (3.0, 2.0)          # cursor feature = cursor / scale - 1
# "frames+belief": the belief summary's blocks at BELIEF_LAYOUT, among them the entropy left
# per puck (mass, 4: unknown_mass) and per pair (force, 6: unknown_force, FORCE_PAIRS order)
_OBS_WITH_BELIEF = BELIEF_LAYOUT.stop + MOUSE_FEATURES  # 243: MouseEnv("frames+belief")
AIMS = ("far", "uncertain")
# entropies (bits / log2 3) within this of the largest count as tied; the nearest one wins
_TIE = 0.05


def _pair_matrix():
    """float32 [4, 4, 6]: entry (i, j, p) is 1 when pair p of FORCE_PAIRS is {i, j}."""
    m = jnp.zeros((4, 4, len(FORCE_PAIRS)), jnp.float32)
    for p, (i, j) in enumerate(FORCE_PAIRS):
        m = m.at[i, j, p].set(1.0).at[j, i, p].set(1.0)
    return m


def default_settings(aim: str = "far", task: str = "mass") -> tuple[float, float]:
    """(near, past) in metres, chosen on the 60 training conditions (docs/mouse.md): (0.5,
    3.0) for ``aim="far"``; for ``"uncertain"`` (1.2, 6.0) on mass and (1.2, 3.0) on force."""
    if aim not in AIMS:
        raise ValueError(f"aim must be one of {AIMS}, got {aim!r}")
    if task not in TARGETS:
        raise ValueError(f"task must be one of {TARGETS}, got {task!r}")
    if aim == "far":
        return 0.5, 3.0
    return (1.2, 6.0) if task == "mass" else (1.2, 3.0)


def scripted_mouse_policy(near: Optional[float] = None, past: Optional[float] = None,
                          aim: str = "far", task: str = "mass") -> MousePolicy:
    """The controller of the module docstring as a :class:`MousePolicy` (deterministic; the
    key is unused). ``near``, ``past``: metres, >= 0 (None: :func:`default_settings`);
    ``aim``: one of :data:`AIMS`; ``task``: the task's property (it picks the defaults and,
    with ``aim="uncertain"``, the entropies read). ValueError otherwise; with
    ``aim="uncertain"`` an observation without the belief summary raises ValueError when
    traced."""
    d_near, d_past = default_settings(aim, task)
    near = d_near if near is None else float(near)
    past = d_past if past is None else float(past)
    if not (near >= 0 and past >= 0):
        raise ValueError(f"near and past must be >= 0 metres, got {near!r}, {past!r}")
    return MousePolicy(_scripted_act(near, past, aim, task if aim == "uncertain" else "mass"))


def _pick(score, dist):
    """int [...]: the argmax of ``score`` [..., 4] among entries within _TIE of its max,
    the one of least ``dist`` [..., 4]."""
    tied = score >= jnp.max(score, axis=-1, keepdims=True) - _TIE
    return jnp.argmin(jnp.where(tied, dist, jnp.inf), axis=-1)


def _select(index, values):
    """values [..., 4, C] at puck ``index`` [...] -> [..., C]."""
    return jnp.sum(jnp.where(jax.nn.one_hot(index, 4, dtype=bool)[..., None], values, 0.0),
                   axis=-2)


@functools.lru_cache(maxsize=16)
def _scripted_act(near: float, past: float, aim: str, task: str):
    def act(params, key, obs):
        """obs float [..., D] -> action float32 [..., 3]."""
        d = obs.shape[-1]
        if aim == "uncertain" and d != _OBS_WITH_BELIEF:
            raise ValueError(f'aim="uncertain" reads the belief summary: it needs the '
                             f'"frames+belief" observation ({_OBS_WITH_BELIEF} entries), '
                             f'got {d}')
        mouse = obs[..., d - MOUSE_FEATURES:]
        cursor = (mouse[..., 0:2] + 1.0) * jnp.asarray(_CURSOR_SCALE, jnp.float32)
        held = jnp.argmax(mouse[..., 2:2 + N_OBJECTS], axis=-1)        # 0 none, 1..4
        frames = jnp.reshape(obs[..., :_FRAMES], obs.shape[:-1] + (WINDOW_FRAMES, 4, 4))
        pos = frames[..., -1, :, 2:4]                                     # [..., 4, 2]
        # where each puck will be when the next window starts (its last frame's velocity)
        ahead = pos + WINDOW_FRAMES * (pos - frames[..., -2, :, 2:4])
        gap = ahead - cursor[..., None, :]
        gap_len = jnp.linalg.norm(gap, axis=-1)                           # [..., 4]
        k = jnp.clip(held - 1, 0, 3)
        mine = jax.nn.one_hot(k, 4, dtype=bool)
        pk = _select(k, pos)                                              # [..., 2]
        dist = jnp.where(mine, -1.0, jnp.linalg.norm(pos - pk[..., None, :], axis=-1))
        if aim == "far":
            grab_k = jnp.argmin(gap_len, axis=-1)
            partner = jnp.argmax(dist, axis=-1)
        else:
            if task == "mass":
                h = obs[..., BELIEF_LAYOUT.unknown_mass]                  # [..., 4]
                grab_k = _pick(h, gap_len)
                partner = _pick(jnp.where(mine, -jnp.inf, h), -dist)
            else:
                # h_pair[..., i, j]: entropy left of the force between i and j (0 on i = j)
                h_pair = jnp.einsum("...p,ijp->...ij", obs[..., BELIEF_LAYOUT.unknown_force],
                                    _pair_matrix())
                grab_k = _pick(jnp.max(h_pair, axis=-1), gap_len)
                partner = _pick(jnp.where(mine, -jnp.inf, _select(k, h_pair)), -dist)
        onto = _select(grab_k, gap)
        reach = jnp.clip(onto / (WINDOW_FRAMES * MAX_CURSOR_SPEED), -1.0, 1.0)
        pj = _select(partner, pos)
        far = _select(partner, dist[..., None])[..., 0]
        goal = pj + past * (pj - pk) / jnp.maximum(far[..., None], 1e-3)
        fling = jnp.clip((goal - cursor) / (WINDOW_FRAMES * MAX_CURSOR_SPEED), -1.0, 1.0)
        holding = held > 0
        velocity = jnp.where(holding[..., None], fling, reach)
        button = jnp.where(holding & (far < near), -1.0, 1.0)
        return jnp.concatenate([velocity, button[..., None]], axis=-1).astype(jnp.float32)

    return act
