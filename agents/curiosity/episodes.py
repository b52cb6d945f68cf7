"""Episodes of random actions in the true world, simulated by physim's engine alone (no
observer, no environment): data for measuring and testing the predictor."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from agents.curiosity.windows import action_windows
from physim.actions import decode_action
from physim.conditions import draw_reference
from physim.observer import observation_features
from physim.physics.config import WorldConfig
from physim.physics.state import PuckState
from physim.physics.stepper import rollout


def random_episodes(cfg, n_episodes: int, n_actions: int, seed: int, hold_only: bool = True):
    """``n_episodes`` episodes of ``n_actions`` random actions from the reference training
    conditions' start states and true masses and forces (``hold_only``: actions that hold a
    puck). Returns (Windows [E, A, W], the steps: a list per action of (last frame [E, 4, 4],
    frames [E, T, 4, 4], cursor [E, 2], action [E]))."""
    _, conditions, _ = draw_reference(0)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(conditions), n_episodes)
    pos = jnp.asarray(conditions.pos[idx], jnp.float32)
    vel = jnp.asarray(conditions.vel[idx], jnp.float32)
    masses = jnp.asarray(conditions.masses[idx], jnp.float32)
    forces = jnp.asarray(conditions.forces[idx], jnp.float32)
    last = observation_features(pos, vel)
    cursor = jnp.zeros((n_episodes, 2), jnp.float32)
    wins, steps = [], []
    for _ in range(n_actions):
        obj = rng.integers(1 if hold_only else 0, 5, n_episodes)
        a = jnp.asarray(rng.integers(0, 129, n_episodes) * 5 + obj, jnp.int32)
        objs, path = jax.vmap(lambda a, c: decode_action(a, c, cfg.n_frames))(a, cursor)
        traj = rollout(WorldConfig(), PuckState(pos=pos, vel=vel), masses, forces, objs, path)
        frames = jnp.moveaxis(observation_features(traj.pos, traj.vel), 0, 1)   # [E, T, 4, 4]
        wins.append(jax.vmap(lambda l, f, c, a: action_windows(l, f, c, a, cfg.window_frames))(
            last, frames, cursor, a))
        steps.append((last, frames, cursor, a))
        last, cursor = frames[:, -1], path[:, -1]
        pos, vel = traj.pos[-1], traj.vel[-1]
    return jax.tree.map(lambda *xs: jnp.stack(xs, 1), *wins), steps
