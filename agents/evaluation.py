"""Playing test (or training) games with a fixed policy, all conditions of a split at once.

:func:`play` resets one episode per condition (vmapped) and steps them together until every
one is done (at most 24 actions); after an episode's ``done`` its steps simulate no
hypotheses (``PhysimEnv.step``'s ``active``) and are not recorded. A :class:`Policy` is an action function and its parameters; :func:`greedy_policy`
(a trained Q-network, no exploration) and :func:`random_policy` (the baseline) make them.
Compiled programs are cached per (environment, action function), so evaluating several runs
of one model compiles once. :func:`play_until_done` is the loop itself, for any environment
whose games step together and record per step.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from physim.actions import N_ACTIONS, action_object
from physim.env import MAX_ACTIONS
from physim.physics.state import N_PUCKS


def greedy(q: jax.Array) -> jax.Array:
    """q float32 [..., A] -> int32 [...]: the best action (lowest index on ties)."""
    return jnp.argmax(q, axis=-1).astype(jnp.int32)


def random_actions(key: jax.Array, shape=()) -> jax.Array:
    """int32 [shape]: actions drawn uniformly from 0..644 (the random baseline)."""
    return jax.random.randint(key, shape, 0, N_ACTIONS, dtype=jnp.int32)


class Policy(NamedTuple):
    """``act(params, key, state) -> int32 [N]`` where ``state`` is the environment's brax
    State of the N games (``state.obs`` [N, D]; planners read ``state.pipeline_state``); a
    hashable function (it keys the compile cache) and its ``params`` (any pytree, traced)."""

    act: Callable
    params: Any = None


@functools.lru_cache(maxsize=None)
def _greedy_act(apply_fn):
    return lambda params, key, state: greedy(apply_fn(params, state.obs))


def greedy_policy(apply_fn, params) -> Policy:
    """argmax_a Q(obs, a) of a network (``apply_fn``, e.g. ``module.apply``) at ``params``."""
    return Policy(_greedy_act(apply_fn), params)


def _random_act(params, key, state):
    return random_actions(key, state.obs.shape[:-1])


def random_policy() -> Policy:
    """Uniform over the 645 actions."""
    return Policy(_random_act)


def play(env, policy: Policy, key: jax.Array, conditions) -> dict:
    """Play one game per condition index in ``conditions`` (int [N]) with ``policy``.

    Returns numpy arrays: actions int32 [N, 24], target_bits / mismatched_bits float32 [N, 24]
    (per action; zero after the end), done_step int32 [N] (actions taken when the episode
    ended), solved bool [N] (the target reward reached the threshold), and nearest_start /
    nearest_end float32 [N, 24]: the distance (m, centre to centre) from the controlled puck to
    its nearest other puck in the true world at the start and at the end of each action (NaN
    when the action controls no puck; the paper's "distance to the closest object").
    """
    conditions = check_conditions(env, conditions)
    # keyed on the env's program key: both tasks' envs share the jitted program in-process
    out = _play_fn(env.program_key, policy.act)(policy.params, key, jnp.asarray(conditions, jnp.int32),
                                    env.target_index)
    return {k: np.asarray(v) for k, v in out.items()}


def check_conditions(env, conditions) -> np.ndarray:
    """``conditions`` as a numpy int array [N] of ``env``'s condition indices (ValueError if
    it is not 1-D integers in 0..n_conditions - 1), checked before anything is jitted."""
    conditions = np.asarray(conditions)
    if conditions.ndim != 1 or not np.issubdtype(conditions.dtype, np.integer):
        raise ValueError("conditions must be a 1-D integer array")
    if conditions.size and (conditions.min() < 0 or conditions.max() >= env.n_conditions):
        raise ValueError(f"conditions must lie in 0..{env.n_conditions - 1}")
    return conditions


@functools.lru_cache(maxsize=32)
def _play_fn(env, act):
    @jax.jit
    def test_games(params, key, conditions, target_index):
        # the target index is an argument: both tasks play one program (a policy that reads
        # no target itself, e.g. a network or random, compiles once for mass and force)
        env_t = env.with_target_index(target_index)
        n = conditions.shape[0]
        state = jax.vmap(env_t.reset_to)(conditions)
        z_i = jnp.zeros((n, MAX_ACTIONS), jnp.int32)
        z_f = jnp.zeros((n, MAX_ACTIONS), jnp.float32)
        buffers = dict(actions=z_i, target_bits=z_f, mismatched_bits=z_f, nearest_start=z_f,
                       nearest_end=z_f)

        def record(state, a, nxt, live):
            obj = action_object(a)
            return dict(
                actions=jnp.where(live, a, 0),
                target_bits=jnp.where(live, nxt.reward, 0.0),
                mismatched_bits=jnp.where(live, nxt.metrics["mismatched_bits"], 0.0),
                nearest_start=nearest_distance(state.pipeline_state.world.pos, obj),
                nearest_end=nearest_distance(nxt.pipeline_state.world.pos, obj))

        out, done_step = play_until_done(state, key, buffers,
                                         lambda k, s: act(params, k, s),
                                         jax.vmap(env_t.step), record)
        solved = jnp.sum(out["target_bits"], axis=1) >= env_t.task_threshold()
        return dict(out, done_step=done_step, solved=solved)

    return test_games


def play_until_done(state, key, buffers: dict, act: Callable, step: Callable,
                    record: Callable):
    """Step N games together until every one is done or the buffers are full (traceable: the
    loop of a jitted program; a ``lax.while_loop``).

    ``state``: the N games' first brax State (leaves [N, ...]); ``buffers``: a dict of
    [N, T, ...] arrays (what a step that never ran leaves; T, the most steps). Each step
    splits ``key`` (``key, k = split(key)``), takes ``a = act(k, state)``, then
    ``nxt = step(state, a, live)`` (``live`` bool [N]: the games not yet done) and writes
    each entry of ``record(state, a, nxt, live)`` (a dict of [N, ...] arrays, the buffers'
    keys) into its buffer's step column; a game is done after the step whose ``nxt.done``
    is set. Returns (the buffers, done_step int32 [N]: the steps each game played, T for
    one never done)."""
    n, max_steps = jax.tree.leaves(buffers)[0].shape[:2]
    init = (state, key, jnp.zeros((), jnp.int32), jnp.zeros((n,), bool), buffers,
            jnp.full((n,), max_steps, jnp.int32))

    def cond(c):
        return (c[2] < max_steps) & ~jnp.all(c[3])

    def body(c):
        state, key, t, ended, bufs, done_step = c
        key, k = jax.random.split(key)
        a = act(k, state)
        live = ~ended
        nxt = step(state, a, live)
        rows = record(state, a, nxt, live)
        bufs = {name: buf.at[:, t].set(rows[name]) for name, buf in bufs.items()}
        now = live & (nxt.done > 0)
        done_step = jnp.where(now, t + 1, done_step)
        return nxt, key, t + 1, ended | now, bufs, done_step

    out = jax.lax.while_loop(cond, body, init)
    return out[4], out[5]


def nearest_distance(pos, obj):
    """Distance from puck ``obj - 1`` to its nearest other puck (NaN where obj = 0).

    pos float [N, 4, 2], obj int [N] in 0..4 -> float32 [N]."""
    d = jnp.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)  # [N, 4, 4]
    d = jnp.where(jnp.eye(N_PUCKS, dtype=bool), jnp.inf, d)
    row = jnp.take_along_axis(d, jnp.clip(obj - 1, 0, N_PUCKS - 1)[:, None, None], axis=1)
    return jnp.where(obj > 0, jnp.min(row[:, 0], axis=-1), jnp.nan).astype(jnp.float32)


def _floats(xs) -> list:
    """JSON-ready floats; NaN becomes None (JSON has no NaN)."""
    return [None if np.isnan(x) else float(x) for x in xs]


def game_records(games: dict, conditions) -> list[dict]:
    """One JSON-ready dict per game: condition, actions, target_bits, mismatched_bits,
    nearest_start, nearest_end (lists up to done_step; None for actions without a puck),
    done_step, solved."""
    rows = []
    for i, c in enumerate(np.asarray(conditions)):
        k = int(games["done_step"][i])
        rows.append(dict(condition=int(c), actions=[int(a) for a in games["actions"][i, :k]],
                         target_bits=_floats(games["target_bits"][i, :k]),
                         mismatched_bits=_floats(games["mismatched_bits"][i, :k]),
                         nearest_start=_floats(games["nearest_start"][i, :k]),
                         nearest_end=_floats(games["nearest_end"][i, :k]),
                         done_step=k, solved=bool(games["solved"][i])))
    return rows
