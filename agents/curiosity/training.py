"""The compiled training loop of a curiosity agent: acting, the predictor and the Q-learner.

A chunk is one jitted ``lax.while_loop`` over environment steps of E parallel episodes, as
``agents.dqn.training``'s, until ``chunk_episodes`` more episodes have finished. Each step:

1. the agent's input: the normalised frames and the predictor's episode state
   (:func:`agents.curiosity.rewards.agent_features`); epsilon-greedy actions of the
   Q-network (``agents.dqn``'s learner and exploration);
2. ``env.step`` with the observer off (``active`` False: only the true world is simulated;
   the observer's reward is never computed, so the agent cannot see it);
3. the predictor sees the action's windows: both intrinsic rewards
   (:mod:`agents.curiosity.rewards`), the new episode posterior, the windows stored;
4. the reward of ``cfg.reward``, divided by the running standard deviation of the rewards so
   far (ICM and RND do this; ``reward_norm``), goes with the transition into the Q-learner's
   replay and its updates (``agents.dqn.training._learn``, gamma = 0: a contextual bandit);
5. episodes that have taken ``episode_actions`` actions go into the predictor's episode
   replay, write a record, and restart at a fresh training condition; the predictor takes
   ``predictor_updates`` Adam steps on replayed episodes (:func:`predictor.sequential_loss`).

The whole state is one pytree, :class:`Carry`: a checkpoint of it resumes exactly, and
``jax.vmap`` over stacked carries trains several seeds in one program.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from flax import struct
from physim._brax import State

from agents.curiosity import predictor as P
from agents.curiosity import rewards as R
from agents.curiosity.windows import EpisodeWindows, Windows, empty_episode
from agents.dqn import exploration, learner, replay as rb
from agents.dqn import training as dqn_training
from agents.dqn.networks import normalize_obs
from agents.sharding import Layout, abstract


@struct.dataclass
class EpisodeReplay:
    """Finished episodes for the predictor: windows Windows [C, A, W], valid bool [C, A],
    insert, size int32 []."""

    windows: Windows
    valid: jax.Array
    insert: jax.Array
    size: jax.Array


@struct.dataclass
class Carry:
    """The whole training state: q (agents.dqn QTrainState), predictor (PredictorState), env
    (brax State [E]), episode (EpisodeWindows [E]), features float32 [E, F] (the predictor's
    state as the agent reads it), replay (agents.dqn ReplayBuffer), episodes (EpisodeReplay),
    reward_stats float32 [3] (count, mean, M2 of the raw rewards so far), key, n_completed,
    n_steps, and the running episodes' sums [E]."""

    q: learner.QTrainState
    predictor: P.PredictorState
    env: State
    episode: EpisodeWindows
    features: jax.Array
    replay: rb.ReplayBuffer
    episodes: EpisodeReplay
    reward_stats: jax.Array
    key: jax.Array
    n_completed: jax.Array
    n_steps: jax.Array
    loss_sum: jax.Array
    loss_n: jax.Array
    intrinsic_sum: jax.Array
    pred_loss_sum: jax.Array
    pred_loss_n: jax.Array


@struct.dataclass
class Records:
    """Episodes finished in a chunk, each field [R], the first ``n`` in completion order:
    ``agents.dqn.training.Records``' fields (target and mismatched bits NaN: the observer is
    off in training) plus intrinsic (the episode's summed raw reward) and predictor_loss (the
    mean loss of the predictor's updates during the episode)."""

    target_bits: jax.Array
    mismatched_bits: jax.Array
    steps: jax.Array
    loss: jax.Array
    epsilon: jax.Array
    condition: jax.Array
    intrinsic: jax.Array
    predictor_loss: jax.Array
    n: jax.Array


def agent_obs(frames_obs, features):
    """The Q-network's input: the normalised frames [..., 640] and the features [..., F]."""
    return jnp.concatenate([normalize_obs(frames_obs), features], -1)


def obs_size(cfg, env) -> int:
    return env.frames_size + R.feature_size(cfg)


def init_carry(cfg, env, key) -> Carry:
    """A fresh run, everything drawn from ``key``."""
    k_q, k_p, k_env, k_loop = jax.random.split(key, 4)
    e = cfg.n_envs
    qcfg = cfg.q_config
    d = obs_size(cfg, env)
    env_state = jax.vmap(env.reset)(jax.random.split(k_env, e))
    feats = jax.vmap(lambda c: R.prior_features(cfg, c, 0))(env_state.pipeline_state.cursor)
    ep = jax.vmap(lambda _: empty_episode(cfg.episode_actions, cfg.n_windows))(jnp.arange(e))
    store = empty_episode(cfg.episode_actions, cfg.n_windows).windows
    stored = jax.tree.map(lambda a: jnp.zeros((cfg.episode_replay,) + a.shape, a.dtype), store)
    z_i = jnp.zeros((), jnp.int32)
    f_e = jnp.zeros((e,), jnp.float32)
    return Carry(q=learner.create_train_state(qcfg, k_q, d),
                 predictor=P.create_predictor(cfg, k_p), env=env_state, episode=ep,
                 features=feats, replay=rb.init_replay(cfg.replay_capacity, d),
                 episodes=EpisodeReplay(
                     windows=stored,
                     valid=jnp.zeros((cfg.episode_replay, cfg.episode_actions), bool),
                     insert=z_i, size=z_i),
                 reward_stats=jnp.zeros((3,), jnp.float32), key=k_loop, n_completed=z_i,
                 n_steps=z_i, loss_sum=f_e, loss_n=jnp.zeros((e,), jnp.int32),
                 intrinsic_sum=f_e, pred_loss_sum=f_e, pred_loss_n=jnp.zeros((e,), jnp.int32))


def carry_shapes(cfg, env) -> Carry:
    """The Carry's structure as ShapeDtypeStructs (a restore template; computes nothing)."""
    return abstract(jax.eval_shape(lambda k: init_carry(cfg, env, k), jax.random.PRNGKey(0)))


def _empty_records(cfg) -> Records:
    r = cfg.chunk_episodes + cfg.n_envs
    f = jnp.full((r,), jnp.nan, jnp.float32)
    i = jnp.zeros((r,), jnp.int32)
    return Records(target_bits=f, mismatched_bits=f, steps=i, loss=f, epsilon=f, condition=i,
                   intrinsic=f, predictor_loss=f, n=jnp.zeros((), jnp.int32))


def update_stats(stats, x):
    """Running (count, mean, M2) of every value so far, with the batch x [E] added (Chan et
    al.'s parallel update of Welford's)."""
    n, mean, m2 = stats[0], stats[1], stats[2]
    nb = jnp.float32(x.shape[0])
    mb = jnp.mean(x)
    m2b = jnp.sum((x - mb) ** 2)
    tot = n + nb
    delta = mb - mean
    return jnp.stack([tot, mean + delta * nb / tot, m2 + m2b + delta ** 2 * n * nb / tot])


def reward_scale(stats):
    """The running standard deviation of the rewards (1 until two have been seen)."""
    var = stats[2] / jnp.maximum(stats[0] - 1.0, 1.0)
    return jnp.where(stats[0] > 1, jnp.sqrt(var) + 1e-8, 1.0)


def _add_episodes(rep: EpisodeReplay, ep: EpisodeWindows, done) -> EpisodeReplay:
    """The episodes [E] where ``done`` go into the ring (in env order)."""
    cap = rep.valid.shape[0]
    order = jnp.cumsum(done) - 1
    slot = jnp.where(done, (rep.insert + order) % cap, cap)  # cap: out of range, dropped
    put = lambda a, x: a.at[slot].set(x, mode="drop")  # noqa: E731
    k = jnp.sum(done, dtype=jnp.int32)
    return EpisodeReplay(windows=jax.tree.map(put, rep.windows, ep.windows),
                         valid=put(rep.valid, ep.valid), insert=(rep.insert + k) % cap,
                         size=jnp.minimum(rep.size + k, cap))


def _predictor_learn(cfg, ts: P.PredictorState, rep: EpisodeReplay, key):
    """``predictor_updates`` Adam steps on uniformly replayed episodes once one is stored;
    returns (state, mean loss or NaN, updated bool [])."""
    def one(ts, k):
        idx = jax.random.randint(k, (cfg.predictor_batch,), 0, jnp.maximum(rep.size, 1))
        w = jax.tree.map(lambda a: a[idx], rep.windows)
        return P.predictor_update(cfg, ts, w, rep.valid[idx])

    def learn(ts):
        ts, losses = jax.lax.scan(one, ts, jax.random.split(key, cfg.predictor_updates))
        return ts, jnp.mean(losses)

    ready = rep.size > 0
    ts, loss = jax.lax.cond(ready, learn, lambda ts: (ts, jnp.float32(jnp.nan)), ts)
    return ts, loss, ready


def env_step(cfg, env, carry: Carry, rec: Records, chunk_start):
    """One environment step of all E episodes (module docstring). Vmapped over seeds, a seed
    that has its episodes already is stepped too and the step thrown away (``vmap`` of a
    ``while_loop``); its hypotheses are never simulated anyway (the observer is off)."""
    qcfg = cfg.q_config
    e = cfg.n_envs
    key, k_act, k_learn, k_pred, k_reset = jax.random.split(carry.key, 5)
    state = carry.env
    obs = agent_obs(state.obs, carry.features)
    eps = exploration.epsilon(qcfg, carry.n_completed)
    action = exploration.epsilon_greedy(k_act, learner.q_values(carry.q, obs), eps)
    off = jnp.zeros((e,), bool)  # the observer never runs in training
    nxt = jax.vmap(env.step)(state, action, off)
    params = carry.predictor.params
    out, episode = jax.vmap(lambda ep, last, fr, cur, a: R.observe(cfg, params, ep, last, fr,
                                                                   cur, a))(
        carry.episode, state.info["observation"][:, -1], nxt.info["observation"],
        state.pipeline_state.cursor, action)
    raw = out[cfg.reward].astype(jnp.float32)
    stats = update_stats(carry.reward_stats, raw)
    reward = raw / reward_scale(stats) if cfg.reward_norm else raw
    n_actions = nxt.pipeline_state.n_actions
    feats = jax.vmap(lambda m, p, c, n: R.agent_features(cfg, m, p, c, n))(
        out["mean"], out["precision"], nxt.pipeline_state.cursor, n_actions)
    done = n_actions >= cfg.episode_actions
    trans = rb.Transitions(obs=obs, action=action, reward=reward,
                           next_obs=agent_obs(nxt.obs, feats), done=done.astype(jnp.float32))
    q_ts, buf, loss, updated = dqn_training._learn(qcfg, carry.q, carry.replay, trans, k_learn)
    episodes = _add_episodes(carry.episodes, episode, done)
    p_ts, p_loss, p_updated = _predictor_learn(cfg, carry.predictor, episodes, k_pred)

    loss_sum = carry.loss_sum + jnp.where(updated, loss, 0.0)
    loss_n = carry.loss_n + updated.astype(jnp.int32)
    intr = carry.intrinsic_sum + raw
    p_sum = carry.pred_loss_sum + jnp.where(p_updated, p_loss, 0.0)
    p_n = carry.pred_loss_n + p_updated.astype(jnp.int32)
    order = carry.n_completed - chunk_start + jnp.cumsum(done) - 1
    slot = jnp.where(done, order, rec.steps.shape[0])
    put = lambda a, v: a.at[slot].set(v.astype(a.dtype), mode="drop")  # noqa: E731
    mean_of = lambda s, n: jnp.where(n > 0, s / jnp.maximum(n, 1), jnp.nan)  # noqa: E731
    nan = jnp.full((e,), jnp.nan, jnp.float32)
    rec = Records(target_bits=put(rec.target_bits, nan),
                  mismatched_bits=put(rec.mismatched_bits, nan),
                  steps=put(rec.steps, n_actions), loss=put(rec.loss, mean_of(loss_sum, loss_n)),
                  epsilon=put(rec.epsilon, jnp.broadcast_to(eps, (e,))),
                  condition=put(rec.condition, nxt.pipeline_state.condition),
                  intrinsic=put(rec.intrinsic, intr),
                  predictor_loss=put(rec.predictor_loss, mean_of(p_sum, p_n)),
                  n=rec.n + jnp.sum(done, dtype=jnp.int32))

    fresh = jax.vmap(env.reset)(jax.random.split(k_reset, e))
    fresh_feats = jax.vmap(lambda c: R.prior_features(cfg, c, 0))(fresh.pipeline_state.cursor)
    empty = jax.vmap(lambda _: empty_episode(cfg.episode_actions, cfg.n_windows))(jnp.arange(e))
    z = lambda a: jnp.where(done, jnp.zeros_like(a), a)  # noqa: E731
    carry = Carry(q=q_ts, predictor=p_ts, env=dqn_training._select(done, fresh, nxt),
                  episode=dqn_training._select(done, empty, episode),
                  features=dqn_training._select(done, fresh_feats, feats), replay=buf,
                  episodes=episodes, reward_stats=stats, key=key,
                  n_completed=carry.n_completed + jnp.sum(done, dtype=jnp.int32),
                  n_steps=carry.n_steps + 1, loss_sum=z(loss_sum), loss_n=z(loss_n),
                  intrinsic_sum=z(intr), pred_loss_sum=z(p_sum), pred_loss_n=z(p_n))
    return carry, rec


def run_chunk(cfg, env, carry: Carry, target):
    """Step until ``carry.n_completed >= target``; the carry and the chunk's records."""
    start = carry.n_completed

    def cond(c):
        return c[0].n_completed < target

    def body(c):
        return env_step(cfg, env, c[0], c[1], start)

    return jax.lax.while_loop(cond, body, (carry, _empty_records(cfg)))


def make_chunk_fn(cfg, env, n_seeds=None, layout=None):
    """jit(run_chunk), called as ``fn(carry, target)``; ``n_seeds``: vmapped over stacked
    carries. One device only (a curiosity run's layout is the plain one)."""
    if layout is not None and layout.mesh is not None:
        raise ValueError("curiosity runs train on one device (run with --devices 1)")
    shared = _shared(cfg)
    jitted = _chunk_fn(shared, env, n_seeds)
    return lambda carry, target: jitted(carry, target)


def _shared(cfg):
    """The config with what does not enter the program (seed, episodes, task) fixed."""
    return dataclasses.replace(cfg, seed=0, episodes=1, task="mass")


@functools.lru_cache(maxsize=8)
def _chunk_fn(cfg, env, n_seeds):
    fn = lambda carry, target: run_chunk(cfg, env, carry, target)  # noqa: E731
    if n_seeds is not None:
        fn = Layout(vmapped=True).map_seeds(fn)
    return jax.jit(fn)


def greedy_actions(q_ts, frames_obs, features):
    """The trained agent's choice: argmax of the Q-network on its input."""
    from agents.evaluation import greedy
    return greedy(q_ts.apply_fn(q_ts.params, agent_obs(frames_obs, features)))

