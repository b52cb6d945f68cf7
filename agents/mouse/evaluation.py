"""Playing the free-mouse task's games with a fixed policy, all conditions of a split at once.

The mouse counterpart of :mod:`agents.evaluation`: :func:`play` resets one game per condition
(vmapped) and steps them together, one 10-frame window per step, until every game is done
(at most 96 windows = 960 frames); windows after a game's ``done`` are computed but not
recorded. A :class:`MousePolicy` is ``act(params, key, obs [N, D]) -> float [N, 3]`` and its
parameters; :func:`brax_policy` wraps a policy of brax's ``make_inference_fn`` /
``load_policy``, :func:`random_mouse_policy` draws uniform actions in [-1, 1]^3 from the key.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from agents.evaluation import check_conditions, play_until_done
from physim.mouse import ACTION_SIZE, MAX_WINDOWS, WINDOW_FRAMES, clean_action


class MousePolicy(NamedTuple):
    """``act(params, key, obs) -> float [N, 3]`` (hashable: it keys the compile cache) and
    its ``params`` (any pytree, traced)."""

    act: Callable
    params: Any = None


def _random_act(params, key, obs):
    return jax.random.uniform(key, obs.shape[:-1] + (ACTION_SIZE,), jnp.float32, -1.0, 1.0)


def random_mouse_policy() -> MousePolicy:
    """Uniform actions in [-1, 1]^3, drawn from the step's key (seeded by the play key)."""
    return MousePolicy(_random_act)


def brax_policy(policy: Callable) -> MousePolicy:
    """A brax inference function ``policy(obs, key) -> (actions, extras)`` as a MousePolicy."""
    return MousePolicy(_brax_act(policy))


@functools.lru_cache(maxsize=16)
def _brax_act(policy):
    return lambda params, key, obs: policy(obs, key)[0]


def play(env, policy: MousePolicy, key: jax.Array, conditions) -> dict:
    """Play one game per condition index in ``conditions`` (int [N]) of ``env`` (a
    :class:`physim.mouse.MouseEnv`) with ``policy``.

    Returns numpy arrays: actions float32 [N, 96, 3] (cleaned, as the environment used them),
    held int32 [N, 96] (the puck held in each window, 0 none), cursor float32 [N, 96, 2]
    (where each window ended), target_bits / mismatched_bits float32 [N, 96] (per window;
    zero after the end), done_step int32 [N] (windows played), done_frame int32 [N] (10 x
    done_step: interaction frames until 95% of the target entropy, or 960), solved bool [N].
    """
    conditions = check_conditions(env, conditions)
    out = _play_fn(env, policy.act)(policy.params, key, jnp.asarray(conditions, jnp.int32))
    return {k: np.asarray(v) for k, v in out.items()}


@functools.lru_cache(maxsize=16)
def _play_fn(env, act):
    @jax.jit
    def mouse_test_games(params, key, conditions):
        n = conditions.shape[0]
        state = jax.vmap(env.reset_to)(conditions)
        z_f = jnp.zeros((n, MAX_WINDOWS), jnp.float32)
        buffers = dict(actions=jnp.zeros((n, MAX_WINDOWS, ACTION_SIZE), jnp.float32),
                       held=jnp.zeros((n, MAX_WINDOWS), jnp.int32),
                       cursor=jnp.zeros((n, MAX_WINDOWS, 2), jnp.float32),
                       target_bits=z_f, mismatched_bits=z_f)

        def record(state, a, nxt, live):
            keep = lambda new: jnp.where(live.reshape((n,) + (1,) * (new.ndim - 1)), new, 0)  # noqa: E731
            return dict(actions=keep(a), held=keep(nxt.info["held"]),
                        cursor=keep(nxt.info["cursor"]), target_bits=keep(nxt.reward),
                        mismatched_bits=keep(nxt.metrics["mismatched_bits"]))

        # a mouse step has no ``active``: windows after a game's end are computed, not kept
        out, done_step = play_until_done(
            state, key, buffers, lambda k, s: clean_action(act(params, k, s.obs)),
            lambda s, a, live: jax.vmap(env.step)(s, a), record)
        solved = jnp.sum(out["target_bits"], axis=1) >= jnp.float32(env.done_threshold)
        return dict(out, done_step=done_step, done_frame=done_step * WINDOW_FRAMES,
                    solved=solved)

    return mouse_test_games


def game_records(games: dict, conditions) -> list[dict]:
    """One JSON-ready dict per game: condition, actions ([vx, vy, button] per window, 4
    decimals), held, target_bits, mismatched_bits (lists up to done_step), done_step
    (windows), done_frame (frames), solved. ``experiments.stats`` reads them as it reads the
    discrete games (its ``done_step`` there counts windows)."""
    rows = []
    for i, c in enumerate(np.asarray(conditions)):
        k = int(games["done_step"][i])
        rows.append(dict(condition=int(c),
                         actions=[[round(float(x), 4) for x in a] for a in games["actions"][i, :k]],
                         held=[int(h) for h in games["held"][i, :k]],
                         target_bits=[float(x) for x in games["target_bits"][i, :k]],
                         mismatched_bits=[float(x) for x in games["mismatched_bits"][i, :k]],
                         done_step=k, done_frame=int(games["done_frame"][i]),
                         solved=bool(games["solved"][i])))
    return rows
