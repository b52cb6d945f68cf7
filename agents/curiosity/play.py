"""Games of a curiosity agent: the predictor watches every game, the exact observer scores it.

:func:`play` plays one game per condition, as :func:`agents.evaluation.play` does (the same
loop, :func:`agents.evaluation.play_until_done`, and the same arrays), with the predictor's
episode state carried beside the environment's: after every action the predictor sees its
windows (:func:`agents.curiosity.rewards.observe`), which gives the agent's next input and
both intrinsic rewards, recorded per action beside the observer's target and mismatched
bits. The policies (:data:`POLICIES`):

* ``greedy``: the Q-network's argmax on the frames and the predictor's state;
* ``preplay``: the Q-network's ``proposals`` best actions (645: all of them), each scored by
  the predictor's expected learning progress
  (:func:`agents.curiosity.rewards.expected_progress`), the best played: planning with the
  predictor instead of the observer (the exact observer's version is ``agents.planning``);
* ``random``: uniform actions (the predictor only watches: the reward-fidelity games).

The environment runs the observer as in every evaluation: its rewards score the games and
end them at 95% of the target entropy; no policy reads them.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from physim._brax import State

from agents import evaluation
from agents.curiosity import rewards as R
from agents.curiosity.training import agent_obs
from agents.curiosity.windows import EpisodeWindows, empty_episode
from physim.actions import N_ACTIONS, action_object
from physim.env import MAX_ACTIONS

POLICIES = ("greedy", "preplay", "random")


@struct.dataclass
class GameState:
    """The N games: env (brax State [N]), episode (EpisodeWindows [N], 24 actions), features
    float32 [N, F] (the agent's input besides the frames)."""

    env: State
    episode: EpisodeWindows
    features: jax.Array

    @property
    def done(self):
        return self.env.done


def start(cfg, env, conditions) -> GameState:
    """The games' first state: reset at ``conditions`` int32 [N], the predictor's prior."""
    state = jax.vmap(env.reset_to)(conditions)
    n = conditions.shape[0]
    feats = jax.vmap(lambda c: R.prior_features(cfg, c, 0))(state.pipeline_state.cursor)
    ep = jax.vmap(lambda _: empty_episode(MAX_ACTIONS, cfg.n_windows))(jnp.arange(n))
    return GameState(env=state, episode=ep, features=feats)


def step(cfg, env, pred_params, gs: GameState, action, live) -> tuple[GameState, dict]:
    """One action of every game: the environment's step (observer on where ``live``), the
    predictor's view of it. Returns (the new GameState, the rewards of
    :func:`agents.curiosity.rewards.step_rewards` per game)."""
    nxt = jax.vmap(env.step)(gs.env, action, live)
    out, episode = jax.vmap(lambda ep, last, fr, cur, a: R.observe(cfg, pred_params, ep, last,
                                                                   fr, cur, a))(
        gs.episode, gs.env.info["observation"][:, -1], nxt.info["observation"],
        gs.env.pipeline_state.cursor, action)
    feats = jax.vmap(lambda m, p, c, n: R.agent_features(cfg, m, p, c, n))(
        out["mean"], out["precision"], nxt.pipeline_state.cursor, nxt.pipeline_state.n_actions)
    return GameState(env=nxt, episode=episode, features=feats), out


def _act_fn(cfg, policy: str, proposals: int, apply_fn):
    """act(params, key, gs) -> int32 [N] of a policy; params = (q params, predictor params)."""
    if policy == "random":
        return lambda params, key, gs: evaluation.random_actions(key, gs.features.shape[:1])
    if policy == "greedy":
        return lambda params, key, gs: evaluation.greedy(
            apply_fn(params[0], agent_obs(gs.env.obs, gs.features)))

    def act(params, key, gs):
        q = apply_fn(params[0], agent_obs(gs.env.obs, gs.features))          # [N, 645]
        _, props = jax.lax.top_k(q, proposals)                               # [N, C]
        keys = jax.random.split(key, q.shape[0])

        def one(xs):
            k, ep, last, cur, cand, live = xs

            def choose():
                score = R.expected_progress(cfg, params[1], ep, last, cur, cand, k)
                return cand[jnp.argmax(score)].astype(jnp.int32)

            return jax.lax.cond(live, choose, lambda: jnp.zeros((), jnp.int32))

        return jax.lax.map(one, (keys, gs.episode, gs.env.info["observation"][:, -1],
                                 gs.env.pipeline_state.cursor, props.astype(jnp.int32),
                                 jnp.asarray(gs.env.done) <= 0))

    return act


@functools.lru_cache(maxsize=16)
def _play_fn(cfg, env, policy, proposals, apply_fn):
    act = _act_fn(cfg, policy, proposals, apply_fn)

    @jax.jit
    def curiosity_test_games(params, key, conditions, target_index):
        env_t = env.with_target_index(target_index)
        gs = start(cfg, env_t, conditions)
        n = conditions.shape[0]
        z_i = jnp.zeros((n, MAX_ACTIONS), jnp.int32)
        z_f = jnp.zeros((n, MAX_ACTIONS), jnp.float32)
        buffers = dict(actions=z_i, target_bits=z_f, mismatched_bits=z_f, nearest_start=z_f,
                       nearest_end=z_f, prediction_error=z_f, learning_progress=z_f)

        def stepper(gs, a, live):
            nxt, out = step(cfg, env_t, params[1], gs, a, live)
            return nxt.replace(env=nxt.env.replace(
                metrics=dict(nxt.env.metrics, prediction_error=out["prediction_error"],
                             learning_progress=out["learning_progress"])))

        def record(gs, a, nxt, live):
            obj = action_object(a)
            m = nxt.env.metrics
            return dict(actions=jnp.where(live, a, 0),
                        target_bits=jnp.where(live, nxt.env.reward, 0.0),
                        mismatched_bits=jnp.where(live, m["mismatched_bits"], 0.0),
                        nearest_start=evaluation.nearest_distance(
                            gs.env.pipeline_state.world.pos, obj),
                        nearest_end=evaluation.nearest_distance(
                            nxt.env.pipeline_state.world.pos, obj),
                        prediction_error=jnp.where(live, m["prediction_error"], 0.0),
                        learning_progress=jnp.where(live, m["learning_progress"], 0.0))

        gs = gs.replace(env=gs.env.replace(metrics=dict(
            gs.env.metrics, prediction_error=jnp.zeros((n,), jnp.float32),
            learning_progress=jnp.zeros((n,), jnp.float32))))
        out, done_step = evaluation.play_until_done(gs, key, buffers,
                                                    lambda k, s: act(params, k, s), stepper,
                                                    record)
        solved = jnp.sum(out["target_bits"], axis=1) >= env_t.task_threshold()
        return dict(out, done_step=done_step, solved=solved)

    return curiosity_test_games


def check_policy(policy: str, proposals: int) -> None:
    """ValueError for an unknown policy or proposals outside 1..645 (before any tracing)."""
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}: expected one of {POLICIES}")
    if isinstance(proposals, bool) or not isinstance(proposals, (int, np.integer)) or not (
            1 <= proposals <= N_ACTIONS):
        raise ValueError(f"preplay proposals must be an int in 1..{N_ACTIONS}, got "
                         f"{proposals!r}")


def play(cfg, env, q_ts, pred_params, key, conditions, policy: str = "greedy",
         proposals: int = 8) -> dict:
    """One game per condition index in ``conditions`` (int [N]) on ``env`` (a PhysimEnv:
    its task scores the games) with the curiosity agent of config ``cfg``, Q-network train
    state ``q_ts`` and predictor parameters ``pred_params``. Returns numpy arrays:
    :func:`agents.evaluation.play`'s, plus prediction_error and learning_progress
    float32 [N, 24] (the predictor's rewards of each action; 0 after the end)."""
    check_policy(policy, proposals)
    conditions = evaluation.check_conditions(env, conditions)
    # what the games' program does not depend on is fixed: the seeds of a run share one
    shared = dataclasses.replace(cfg, seed=0, episodes=1, task="mass",
                                 reward="learning_progress")
    fn = _play_fn(shared, env.program_key, policy, int(proposals) if policy == "preplay" else 0,
                  q_ts.apply_fn)
    out = fn((q_ts.params, pred_params), key, jnp.asarray(conditions, jnp.int32),
             env.target_index)
    return {k: np.asarray(v) for k, v in out.items()}


def game_records(games: dict, conditions) -> list[dict]:
    """:func:`agents.evaluation.game_records` with each game's prediction_error and
    learning_progress per action."""
    rows = evaluation.game_records(games, conditions)
    for i, r in enumerate(rows):
        k = r["done_step"]
        for name in ("prediction_error", "learning_progress"):
            r[name] = [float(x) for x in games[name][i, :k]]
    return rows
