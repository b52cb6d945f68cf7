"""Free-mouse control: the active-inference task with a continuous action.

In Bramley et al. (2018) people moved the mouse freely and grabbed the puck under it; the
discrete task (:mod:`physim.env`) turns that into 645 eased 40-frame paths. :class:`MouseEnv`
is the continuous version, a ``brax.envs.base.Env`` that brax's own trainers (PPO, SAC) and
any continuous-control agent can play unchanged. Registered as ``"physim_mass_mouse"`` and
``"physim_force_mouse"``.

One step is one observer window: ``WINDOW_FRAMES`` = 10 frames, 1/6 s. The action is float32
[3] in [-1, 1]^3 (NaN -> 0, then clipped; see :func:`clean_action`):

* ``action[:2]``: the cursor's velocity (x, y), times :data:`MAX_CURSOR_SPEED` metres per
  frame. That scale is the largest per-frame, per-axis cursor step over all frames of all 645
  discrete actions (0.3747 m / frame, elastic easing's y), so every frame-to-frame move of the
  discrete set is reachable. Within a window the velocity is constant: frame t = 0..9 puts the
  cursor at ``clip(cursor + (t + 1) * v)`` (the discrete task's cursor box), and the next
  window starts where this one ended.
* ``action[2]``: the button. Positive: keep holding the held puck, or, holding none, grab the
  puck whose centre is within one radius of the cursor at the window's start (the nearest if
  two are); none there: nothing is held. Zero or negative: release. A held puck is pulled by
  the same cursor impulse as a discrete action's puck (the physics' ``obj``), for the whole
  window, however far the cursor moves.

The 10 frames are observed exactly as a discrete action's frames (one
:func:`physim.observer.observe_action` call with ``ObserverConfig(n_frames=10)``): the
observer's windows are 10 frames (resync every 1/6 s), so four mouse windows that move as a
discrete action does give the same posterior as that action.

Episode. ``reset`` is the discrete task's (:meth:`physim.env.PhysimEnv.reset_to`: the
condition, its 40-frame passive window, no belief update); the cursor starts at (0.25, 0.25)
(the discrete task's (0, 0), clipped into the box), nothing held. Reward: the drop of the
target marginal's entropy over the window, bits. ``done`` once the summed target reward
reaches 0.95 x the initial entropy, or after ``MAX_WINDOWS`` = 96 windows = 960 frames (the
discrete task's 24 actions x 40 frames). Interaction frames, ``done_frame`` = 10 x windows,
count from the end of the passive window.

Observation, float32 [D] (D = 160 + 73 + 10 = 243 with ``observation="frames+belief"``,
the default, on every hypothesis space; 170 with ``"frames"``):

    [the window's frames [10, 4, 4] flattened (the passive window's last 10 at reset)
     | the belief summary of :mod:`physim.belief_obs` without its first M + F entries, the two
       marginals scaled by their size ("frames+belief" only): entropies, per-puck and
       per-pair factor marginals, actions taken (windows / 4, discrete-action equivalents,
       so 1 is 960 frames), cursor, pucks, cursor offsets, entropy left per puck and pair.
       The factor marginals carry what a policy can use of the marginals in a layout that
       does not depend on the space, so a policy trained on one space plays on another
     | cursor (x / 3 - 1, y / 2 - 1) | held puck one-hot [5] (0 = none, 1..4)
     | reach [2]: the velocity action that puts the cursor on the nearest puck's centre in
       one window, (puck - cursor) / (10 x MAX_CURSOR_SPEED), clipped to [-1, 1]
     | under [1]: 1 if a puck's centre is within one radius of the cursor (the button
       would grab it), else 0]

The last block (the "mouse features") makes the task Markov in what the agent controls
(without it the frames say neither where the cursor is nor what is held) and states the
control problem in the action's own units; reach and under are functions of the cursor
and the pucks' positions, which the belief summary also holds, but a policy needs no
nonlinear detour to read them (docs/mouse.md: why).

Auto-reset. As in :mod:`physim.env`, everything ``step`` needs is a :class:`MouseState` in
``state.pipeline_state``, so brax's ``AutoResetWrapper`` restores a fresh episode (uniform
belief, no windows, nothing held, the same condition as that batch entry's reset); brax's
PPO redraws conditions with ``num_resets_per_eval``. Steps after ``done`` are not blocked.

Actions from Python: anything whose shape is not (3,) raises ValueError before tracing (a
traced action's shape is static and checked too); values cannot be checked under a trace,
so NaN and out-of-range entries are cleaned, never rejected.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Optional

from physim._brax import brax  # brax, without mujoco's import-time print
import chex
import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct

from physim import belief_obs, observer as O
from physim.actions import (DEFAULT_FRAMES, N_ACTIONS, N_OBJECTS, action_offsets, clip_cursor,
                            progress)
from physim.conditions import ConditionSet
from physim.env import MAX_ACTIONS, EpisodeState, PhysimEnv
from physim.hypotheses import HypothesisSpace
from physim.physics.config import WorldConfig
from physim.physics.state import N_PUCKS

WINDOW_FRAMES = 10
"""Frames per step: one observer window, 1/6 s."""
MAX_WINDOWS = MAX_ACTIONS * DEFAULT_FRAMES // WINDOW_FRAMES
"""96 windows = 960 frames, the discrete task's 24 actions x 40 frames."""
ACTION_SIZE = 3
"""(vx, vy, button)."""
MOUSE_FEATURES = 2 + N_OBJECTS + 3
"""The observation's last block: cursor [2], held puck one-hot [5], the velocity action that
reaches the nearest puck in one window [2], whether a puck is under the cursor [1]."""
BELIEF_LAYOUT = belief_obs.belief_layout(0, 0, start=WINDOW_FRAMES * N_PUCKS * 4)
"""Where the belief blocks lie in the "frames+belief" observation, on every space: the
summary without its two marginals (``marginals`` is empty), after the 160 frames entries;
the mouse features follow at ``BELIEF_LAYOUT.stop`` (233)."""


def _max_cursor_speed() -> float:
    """The largest |dx| or |dy| of one frame over all frames of all 645 actions (m / frame)."""
    p = progress(DEFAULT_FRAMES)
    offs = np.stack([np.asarray(action_offsets(a, p)) for a in range(0, N_ACTIONS, N_OBJECTS)])
    offs = np.concatenate([np.zeros_like(offs[:, :1]), offs], axis=1)  # from the start cursor
    return float(np.abs(np.diff(offs, axis=1)).max())


MAX_CURSOR_SPEED = _max_cursor_speed()
"""Metres per frame at |action| = 1 on an axis (0.3747: elastic easing's steepest frame)."""


@struct.dataclass
class MouseState:
    """Everything ``step`` needs (``state.pipeline_state``); leaves may carry batch axes.

    episode: the discrete task's EpisodeState (its ``cursor`` is the mouse cursor [2], its
    ``n_actions`` counts windows, its ``frames`` include the passive window's 40);
    held: int32 [] (0 = nothing held, k = puck k).
    """

    episode: EpisodeState
    held: jax.Array


def clean_action(action) -> jax.Array:
    """float [..., 3] -> float32 [..., 3] in [-1, 1]: NaN -> 0 (so a NaN button releases),
    +-inf -> +-1, everything clipped into [-1, 1]. Traceable."""
    a = jnp.asarray(action, jnp.float32)
    return jnp.clip(jnp.nan_to_num(a, nan=0.0, posinf=1.0, neginf=-1.0), -1.0, 1.0)


def check_action(action) -> None:
    """Host-side: ValueError unless ``action`` has shape (3,) and a numeric dtype."""
    shape = tuple(np.shape(action))
    if shape != (ACTION_SIZE,):
        raise ValueError(f"a mouse action is a vector of {ACTION_SIZE} floats (vx, vy, "
                         f"button), got shape {shape}")
    dtype = action.dtype if hasattr(action, "dtype") else np.asarray(action).dtype
    if not (jnp.issubdtype(dtype, jnp.floating) or jnp.issubdtype(dtype, jnp.integer)):
        raise ValueError(f"a mouse action must be numeric, got dtype {dtype}")


def window_path(cursor, velocity, n_frames: int = WINDOW_FRAMES) -> jax.Array:
    """Cursor points of one window: cursor [..., 2], velocity [..., 2] (m / frame) ->
    float32 [..., T, 2], frame t at ``clip(cursor + (t + 1) * velocity)``."""
    steps = jnp.arange(1, n_frames + 1, dtype=jnp.float32)[:, None]  # [T, 1]
    return clip_cursor(cursor[..., None, :] + steps * velocity[..., None, :])


def grab(held, button, cursor, pos, radius: float) -> jax.Array:
    """The puck held during the window: int32 [...].

    held int [...] (before), button float [...], cursor [..., 2], pos [..., 4, 2]: button > 0
    keeps a held puck or grabs the nearest puck within ``radius`` of the cursor (0 if none);
    button <= 0 releases."""
    dist = jnp.linalg.norm(pos - cursor[..., None, :], axis=-1)  # [..., 4]
    nearest = jnp.argmin(dist, axis=-1).astype(jnp.int32)
    under = jnp.min(dist, axis=-1) <= radius
    picked = jnp.where(under, nearest + 1, 0)
    return jnp.where(button > 0, jnp.where(held > 0, held, picked), 0).astype(jnp.int32)


class MouseEnv(Env):
    """The task with a continuous mouse action (brax Env; see the module docstring).

    Args as :class:`physim.env.PhysimEnv` (target, split, condition, cfg_world, space,
    conditions, seed, observation; default observation "frames+belief"), and
    cfg_obs: the observer's settings; its ``n_frames`` is replaced by 10 (one window per
    step) and its ``resync_frames`` must be 10 (ValueError otherwise), so that a step is one
    observer window.
    """

    def __init__(self, target: str = "mass", split: str = "train",
                 condition: Optional[int] = None, cfg_world: Optional[WorldConfig] = None,
                 cfg_obs: Optional[O.ObserverConfig] = None,
                 space: Optional[HypothesisSpace] = None,
                 conditions: Optional[ConditionSet] = None, seed: int = 0,
                 observation: str = "frames+belief"):
        cfg_obs = O.ObserverConfig() if cfg_obs is None else cfg_obs
        if not isinstance(cfg_obs, O.ObserverConfig):
            raise ValueError(f"cfg_obs must be an ObserverConfig, got {type(cfg_obs).__name__}")
        if cfg_obs.resync_frames != WINDOW_FRAMES:
            raise ValueError(f"the mouse task steps one observer window: cfg_obs.resync_frames "
                             f"must be {WINDOW_FRAMES}, got {cfg_obs.resync_frames}")
        # the discrete task gives the conditions, the passive window and the reset
        self._base = PhysimEnv(target, split=split, condition=condition, cfg_world=cfg_world,
                               cfg_obs=dataclasses.replace(cfg_obs, n_frames=DEFAULT_FRAMES),
                               space=space, conditions=conditions, seed=seed,
                               observation=observation)
        self._cfg_obs = dataclasses.replace(cfg_obs, n_frames=WINDOW_FRAMES)
        self._arrays = O.space_arrays(self._base.space)
        self._n_marginals = self._base.space.n_masses + self._base.space.n_forces

    # --- brax Env interface --------------------------------------------------------------

    @property
    def observation_size(self) -> int:
        """243 with "frames+belief" on every space: 160 frames + 73 belief features (the
        summary less its M + F marginals) + 10 mouse features; 170 with "frames"."""
        belief = self.belief_size if self.observation != "frames" else 0
        return self.frames_size + belief + MOUSE_FEATURES

    @property
    def belief_size(self) -> int:
        """73: the belief summary of :mod:`physim.belief_obs` without its first M + F entries
        (the two scaled marginals), the same on every hypothesis space."""
        return self._base.belief_size - self._n_marginals

    @property
    def frames_size(self) -> int:
        """10 * 4 * 4: the frames part, first in ``obs``."""
        return WINDOW_FRAMES * N_PUCKS * 4

    @property
    def action_size(self) -> int:
        """3: (vx, vy, button), each in [-1, 1]."""
        return ACTION_SIZE

    @property
    def backend(self) -> str:
        return "jax"

    # --- read-only settings --------------------------------------------------------------

    @property
    def target(self) -> str:
        return self._base.target

    @property
    def observation(self) -> str:
        return self._base.observation

    @property
    def cfg_world(self) -> WorldConfig:
        return self._base.cfg_world

    @property
    def cfg_obs(self) -> O.ObserverConfig:
        """The observer's settings for one window (n_frames = 10)."""
        return self._cfg_obs

    @property
    def space(self) -> HypothesisSpace:
        return self._base.space

    @property
    def conditions(self) -> ConditionSet:
        return self._base.conditions

    @property
    def n_conditions(self) -> int:
        return self._base.n_conditions

    @property
    def initial_entropy(self) -> float:
        return self._base.initial_entropy

    @property
    def done_threshold(self) -> float:
        """0.95 x initial_entropy (bits)."""
        return self._base.done_threshold

    @property
    def discrete(self) -> PhysimEnv:
        """The discrete task on the same conditions (it gives resets and the passive window)."""
        return self._base

    # --- dynamics ------------------------------------------------------------------------

    def _obs(self, ms: MouseState, frames) -> jax.Array:
        """frames [..., 10, 4, 4] -> float32 [..., D] (module docstring)."""
        ep = ms.episode
        flat = jnp.reshape(frames, frames.shape[:-3] + (self.frames_size,)).astype(jnp.float32)
        parts = [flat]
        if self.observation != "frames":
            # the discrete task's summary, "actions taken" in discrete-action equivalents,
            # without its two space-sized marginals (the layout is the same on every space)
            equiv = ep.n_actions.astype(jnp.float32) / (DEFAULT_FRAMES // WINDOW_FRAMES)
            summary = self._base.belief_features(ep.replace(n_actions=equiv))
            parts.append(summary[..., self._n_marginals:])
        scale = jnp.asarray([3.0, 2.0], jnp.float32)
        offset = ep.world.pos - ep.cursor[..., None, :]                 # [..., 4, 2]
        dist = jnp.linalg.norm(offset, axis=-1)                          # [..., 4]
        k = jnp.argmin(dist, axis=-1)
        nearest = jnp.take_along_axis(offset, k[..., None, None], axis=-2)[..., 0, :]
        reach = jnp.clip(nearest / jnp.float32(WINDOW_FRAMES * MAX_CURSOR_SPEED), -1.0, 1.0)
        under = (jnp.min(dist, axis=-1) <= self.cfg_world.radius).astype(jnp.float32)
        parts += [ep.cursor / scale - 1.0, jax.nn.one_hot(ms.held, N_OBJECTS, dtype=jnp.float32),
                  reach, under[..., None]]
        return jnp.concatenate(parts, axis=-1)

    def _info(self, ms: MouseState, frames) -> dict:
        ep = ms.episode
        return dict(belief=ep.belief, log_posterior=ep.belief.log_posterior, world=ep.world,
                    cursor=ep.cursor, held=ms.held, frames=ep.frames, windows=ep.n_actions,
                    done_frame=ep.n_actions * WINDOW_FRAMES, cum_reward=ep.cum_reward,
                    cum_mismatched=ep.cum_mismatched, condition=ep.condition,
                    true_masses=ep.true_masses, true_forces=ep.true_forces,
                    observation=frames)

    def reset(self, rng: jax.Array) -> State:
        """The discrete task's reset (condition from ``rng`` unless fixed); cursor (0.25, 0.25),
        nothing held."""
        return self._from_discrete(self._base.reset(rng))

    def reset_to(self, condition) -> State:
        """Like ``reset``, at condition index ``condition`` (int32 [], traceable; a Python int
        out of range raises ValueError)."""
        return self._from_discrete(self._base.reset_to(condition))

    def _from_discrete(self, base: State) -> State:
        """The mouse task's first state from the discrete task's reset ``base``."""
        ep = base.pipeline_state
        ep = ep.replace(cursor=clip_cursor(ep.cursor))
        ms = MouseState(episode=ep, held=jnp.zeros_like(ep.n_actions))
        frames = base.info["observation"][..., -WINDOW_FRAMES:, :, :]
        zero = jnp.zeros_like(base.reward)
        return State(pipeline_state=ms, obs=self._obs(ms, frames), reward=zero, done=zero,
                     metrics=dict(target_bits=zero, mismatched_bits=zero, holding=zero),
                     info=self._info(ms, frames))

    def step(self, state: State, action) -> State:
        """One window: grab / hold / release, move the cursor, observe the 10 frames."""
        if not isinstance(action, jax.core.Tracer):
            check_action(action)
        elif action.shape != (ACTION_SIZE,):
            raise ValueError(f"a mouse action is a vector of {ACTION_SIZE} floats, got shape "
                             f"{action.shape} (vmap over episodes instead of batching here)")
        a = clean_action(action)
        ms: MouseState = state.pipeline_state
        ep = ms.episode
        chex.assert_shape(ep.cursor, (2,))
        held = grab(ms.held, a[2], ep.cursor, ep.world.pos, self.cfg_world.radius)
        path = window_path(ep.cursor, a[:2] * jnp.float32(MAX_CURSOR_SPEED))
        belief, world, info = O.observe_action(self.cfg_world, self._cfg_obs, self._arrays,
                                               ep.belief, ep.world, ep.true_masses,
                                               ep.true_forces, held, path)
        reward, mismatched = O.target_rewards(info, self.target)
        reward = reward.astype(jnp.float32)
        mismatched = mismatched.astype(jnp.float32)
        windows = ep.n_actions + 1
        ep = ep.replace(belief=belief, world=world, cursor=path[-1],
                        frames=ep.frames + WINDOW_FRAMES, n_actions=windows,
                        cum_reward=ep.cum_reward + reward,
                        cum_mismatched=ep.cum_mismatched + mismatched)
        ms = MouseState(episode=ep, held=held)
        done = (ep.cum_reward >= jnp.float32(self.done_threshold)) | (windows >= MAX_WINDOWS)
        frames = info["observation"]
        new_info = dict(state.info)
        new_info.update(self._info(ms, frames))
        metrics = dict(state.metrics)
        metrics.update(target_bits=reward, mismatched_bits=mismatched,
                       holding=(held > 0).astype(jnp.float32))
        return state.replace(pipeline_state=ms, obs=self._obs(ms, frames), reward=reward,
                             done=done.astype(jnp.float32), metrics=metrics, info=new_info)


brax.envs.register_environment("physim_mass_mouse", functools.partial(MouseEnv, target="mass"))
brax.envs.register_environment("physim_force_mouse",
                               functools.partial(MouseEnv, target="force"))
