"""The one compiled training loop: E parallel episodes, acting and learning in ``lax`` loops.

A *chunk* is one jitted call: a ``lax.while_loop`` over environment steps that runs until the
count of completed episodes reaches a target (``chunk_episodes`` more than at its start).
Each step, for all E episodes at once (the environment is vmapped):

1. epsilon-greedy actions from the online Q-network (epsilon from completed episodes);
2. ``env.step``; the transitions (obs, action, reward, next obs, done);
3. learning: without replay one Adam step on the step's E transitions (``paper``: E = 1, one
   online transition per update); with replay, add them and take ``updates_per_step`` Adam
   steps on uniform minibatches once the buffer holds one batch;
4. finished episodes write a record (target / mismatched bits, steps, mean loss, epsilon,
   condition) into the chunk's record buffer, in completion order, and restart at a fresh
   condition drawn uniformly from the training split;
5. a hard target copy whenever the completed count crosses a multiple of ``target_every``.

Python only loops over chunks (progress bar, metrics, checkpoint). Everything the loop needs
is one pytree, :class:`Carry`, so a checkpoint is the carry and resuming continues the same
computation. ``jax.vmap`` of a chunk over stacked carries trains several seeds in one program.

Data parallel (:mod:`agents.sharding`): given a :class:`agents.sharding.Layout` the chunk is
jitted with the carry's shardings (E axis, or the seed axis, split over the devices). E axis:
the loop body pins them with ``with_sharding_constraint``, ``env.step`` / ``env.reset`` run
per device (``shard_map``), the learner's minibatch is split (gradients averaged by XLA)
and the replay buffer stays replicated. Seed axis: each device runs its seeds' loop
(``shard_map``). One device: the plain program, unchanged.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Optional

import chex
import jax
import jax.numpy as jnp
import numpy as np
from physim._brax import State  # brax's, without mujoco's import-time print
from flax import struct

from agents.dqn import exploration, learner, replay as rb
from agents.sharding import Layout, abstract
from agents.dqn.learner import QTrainState
from agents.dqn.networks import program_model, uses_target_network

RECORD_FIELDS = ("target_bits", "mismatched_bits", "steps", "loss", "epsilon", "condition")


@struct.dataclass
class Carry:
    """The whole training state. ts: QTrainState; env: brax State [E]; replay: ReplayBuffer or
    None; key: PRNG key; n_completed, n_steps: int32 [] (episodes finished, env steps taken);
    loss_sum: float32 [E], loss_n: int32 [E] (the running episodes' losses)."""

    ts: QTrainState
    env: State
    replay: Optional[rb.ReplayBuffer]
    key: jax.Array
    n_completed: jax.Array
    n_steps: jax.Array
    loss_sum: jax.Array
    loss_n: jax.Array


@struct.dataclass
class Records:
    """Episodes finished in a chunk: each field [R] (R = chunk_episodes + n_envs), the first
    ``n`` filled in completion order; loss is NaN for an episode without updates."""

    target_bits: jax.Array
    mismatched_bits: jax.Array
    steps: jax.Array
    loss: jax.Array
    epsilon: jax.Array
    condition: jax.Array
    n: jax.Array


def init_carry(cfg, env, key: jax.Array) -> Carry:
    """A fresh run: parameters, E reset episodes and the loop key, all from ``key``."""
    k_params, k_env, k_loop = jax.random.split(key, 3)
    ts = learner.create_train_state(cfg, k_params, env.observation_size)
    env_state = jax.vmap(env.reset)(jax.random.split(k_env, cfg.n_envs))
    buf = rb.init_replay(cfg.replay_capacity, env.observation_size) if cfg.replay else None
    e = cfg.n_envs
    return Carry(ts=ts, env=env_state, replay=buf, key=k_loop,
                 n_completed=jnp.zeros((), jnp.int32), n_steps=jnp.zeros((), jnp.int32),
                 loss_sum=jnp.zeros((e,), jnp.float32), loss_n=jnp.zeros((e,), jnp.int32))


def carry_shapes(cfg, env) -> Carry:
    """The Carry's structure with ShapeDtypeStruct leaves on the default device (a restore
    template: a checkpoint saved on any devices, e.g. a two-device run's, restores into it;
    computes nothing)."""
    return abstract(jax.eval_shape(lambda k: init_carry(cfg, env, k), jax.random.PRNGKey(0)))


def _empty_records(cfg) -> Records:
    r = cfg.chunk_episodes + cfg.n_envs
    f = jnp.full((r,), jnp.nan, jnp.float32)
    i = jnp.zeros((r,), jnp.int32)
    return Records(target_bits=f, mismatched_bits=f, steps=i, loss=f, epsilon=f, condition=i,
                   n=jnp.zeros((), jnp.int32))


def _learn(cfg, ts: QTrainState, buf, trans: rb.Transitions, key, layout: Layout = Layout(),
           online_boot=None):
    """One step's learning; returns (ts, buf, loss float32 [], updated bool []).
    ``online_boot``: as in :func:`agents.dqn.learner.update`."""
    if not cfg.replay:
        ts, loss = learner.update(cfg, ts, layout.constrain_batch(trans), online_boot)
        return ts, buf, loss, jnp.bool_(True)
    # the step's transitions gathered onto every device: the buffer stays replicated
    buf = rb.add(buf, layout.constrain_replicated(trans))
    ready = buf.size >= cfg.batch_size

    def one(ts, k):
        batch = layout.constrain_batch(rb.sample(buf, k, cfg.batch_size))
        return learner.update(cfg, ts, batch, online_boot)

    def learn(ts):
        ts, losses = jax.lax.scan(one, ts, jax.random.split(key, cfg.updates_per_step))
        return ts, jnp.mean(losses)

    ts, loss = jax.lax.cond(ready, learn, lambda ts: (ts, jnp.float32(jnp.nan)), ts)
    return ts, buf, loss, ready


def _select(mask, new, old):
    """Per-episode select over a pytree with leading [E] axes."""
    def pick(n, o):
        m = jnp.reshape(mask, mask.shape + (1,) * (n.ndim - mask.ndim))
        return jnp.where(m, n, o)
    return jax.tree.map(pick, new, old)


def env_step(cfg, env, carry: Carry, rec: Records, chunk_start,
             layout: Layout = Layout(), online_boot=None, active=None) -> tuple[Carry, Records]:
    """One environment step of all E episodes, with learning and bookkeeping
    (``online_boot``: as in :func:`agents.dqn.learner.update`; ``active`` bool []: False when the
    caller discards this step, so the environment simulates no hypotheses; see
    :func:`run_chunk`)."""
    key, k_act, k_learn, k_reset = jax.random.split(carry.key, 4)
    state = carry.env
    obs = state.obs                                                  # [E, D]
    eps = exploration.epsilon(cfg, carry.n_completed)
    q = learner.q_values(carry.ts, obs)                                  # [E, A]
    action = exploration.epsilon_greedy(k_act, q, eps)               # [E]
    if active is None:
        nxt = layout.map_envs(env.step)(state, action)
    else:
        nxt = layout.map_envs(env.step)(state, action,
                                        jnp.broadcast_to(active, (cfg.n_envs,)))
    trans = rb.Transitions(obs=obs, action=action, reward=nxt.reward, next_obs=nxt.obs,
                           done=nxt.done)
    ts, buf, loss, updated = _learn(cfg, carry.ts, carry.replay, trans, k_learn, layout,
                                    online_boot)
    loss_sum = carry.loss_sum + jnp.where(updated, loss, 0.0)
    loss_n = carry.loss_n + updated.astype(jnp.int32)

    # finished episodes: records in completion order (env index breaks ties)
    done = nxt.done > 0                                              # [E]
    order = carry.n_completed - chunk_start + jnp.cumsum(done) - 1
    slot = jnp.where(done, order, rec.target_bits.shape[0])          # out of range: dropped
    mean_loss = jnp.where(loss_n > 0, loss_sum / jnp.maximum(loss_n, 1), jnp.nan)
    put = lambda a, v: a.at[slot].set(v.astype(a.dtype), mode="drop")
    rec = Records(target_bits=put(rec.target_bits, nxt.info["cum_reward"]),
                  mismatched_bits=put(rec.mismatched_bits, nxt.info["cum_mismatched"]),
                  steps=put(rec.steps, nxt.info["n_actions"]),
                  loss=put(rec.loss, mean_loss),
                  epsilon=put(rec.epsilon, jnp.broadcast_to(eps, done.shape)),
                  condition=put(rec.condition, nxt.info["condition"]),
                  n=rec.n + jnp.sum(done, dtype=jnp.int32))
    n_completed = carry.n_completed + jnp.sum(done, dtype=jnp.int32)
    every = cfg.target_every
    ts = learner.copy_target(ts, n_completed // every > carry.n_completed // every)

    fresh = layout.map_envs(env.reset)(jax.random.split(k_reset, cfg.n_envs))
    new_env = _select(done, fresh, nxt)
    carry = Carry(ts=ts, env=new_env, replay=buf, key=key, n_completed=n_completed,
                  n_steps=carry.n_steps + 1, loss_sum=jnp.where(done, 0.0, loss_sum),
                  loss_n=jnp.where(done, 0, loss_n))
    return layout.constrain_carry(carry), rec


def run_chunk(cfg, env, carry: Carry, target, layout: Layout = Layout(),
              online_boot=None) -> tuple[Carry, Records]:
    """Step until ``carry.n_completed >= target`` (int32 []); the chunk's records
    (``online_boot``: as in :func:`agents.dqn.learner.update`).

    Vmapped over seeds (``make_chunk_fn(n_seeds=K)``), the loop runs until the last seed is
    there, and a seed that is there already is stepped too and its step thrown away (how
    ``vmap`` batches a ``while_loop``). Its episodes' hypotheses are not simulated
    (``active``: about 7-9% of a ``fast`` 3-seed run's environment steps); the others' results
    are bit for bit the same."""
    chex.assert_shape(carry.loss_sum, (cfg.n_envs,))
    start = carry.n_completed

    def cond(c):
        return c[0].n_completed < target

    def body(c):
        return env_step(cfg, env, c[0], c[1], start, layout, online_boot, cond(c))

    return jax.lax.while_loop(cond, body, (carry, _empty_records(cfg)))


def make_chunk_fn(cfg, env, n_seeds: Optional[int] = None, layout: Optional[Layout] = None):
    """jit(run_chunk) for this config and environment, called as ``fn(carry, target)``
    (``fn.lower(carry, target)`` lowers it);
    ``n_seeds``: vmapped over stacked carries (seed axis first) with one shared target;
    ``layout``: the carry's device layout
    (:func:`agents.sharding.training_layout`; default one device). Cached: the seed and the
    episode count do not enter the program, so runs that differ only in those share one
    compile, and so do the two tasks (the env's target index is an argument of the program)
    and the plain MLP and MLP + target (where the TD target bootstraps from is one too). In
    one process such runs share the jitted function itself (no tracing, lowering or cache
    lookup again), given envs with one :attr:`physim.env.PhysimEnv.program_key` (both tasks'
    :func:`agents.dqn.config.make_env`)."""
    layout = Layout(vmapped=n_seeds is not None) if layout is None else layout
    if layout.vmapped != (n_seeds is not None):
        raise ValueError("layout.vmapped must match n_seeds")
    shared = dataclasses.replace(cfg, seed=0, episodes=1, task="mass",
                                 model=program_model(cfg.model))
    jitted = _chunk_fn(shared, env.program_key, n_seeds, layout)
    args = lambda target: (target, env.target_index,  # noqa: E731
                           np.bool_(not uses_target_network(cfg.model)))
    place = _commit if layout.mesh is None else (lambda carry: carry)
    call = lambda carry, target: jitted(place(carry), args(target))  # noqa: E731
    call.lower = lambda carry, target: jitted.lower(place(carry), args(target))
    return call


def _commit(carry):
    """The carry's uncommitted arrays (a fresh :func:`init_carry`'s) committed to the device
    they are on, nothing moved. A committed argument lowers to another program than an
    uncommitted one (its sharding is part of the program), and ``experiments.train``
    commits its carry, as a restored checkpoint and every chunk's output are: so a carry
    built by hand and the CLI's share one compiled program (measured: two compiles of
    about 25 s each on a 4 x 4 space before this)."""
    def one(x):
        if isinstance(x, jax.Array) and not isinstance(x, jax.core.Tracer) \
                and not x.committed:
            return jax.device_put(x, next(iter(x.devices())))
        return x
    return jax.tree.map(one, carry)


@functools.lru_cache(maxsize=16)
def _chunk_fn(cfg, env, n_seeds, layout):
    # the env's target index and where the TD target bootstraps from are arguments, not
    # constants: the two tasks, and the plain MLP and MLP + target, compile one program
    def training_chunk(carry, args):  # the name the compile log shows
        return run_chunk(cfg, env.with_target_index(args[1]), carry, args[0], layout, args[2])

    fn = training_chunk
    if n_seeds is not None:
        fn = layout.map_seeds(fn)
    if layout.mesh is None:
        return jax.jit(fn)
    shapes = carry_shapes(cfg, env)
    if n_seeds is not None:
        shapes = jax.tree.map(
            lambda s: jax.ShapeDtypeStruct((n_seeds,) + s.shape, s.dtype), shapes)
    carry_sh = layout.carry_shardings(shapes)
    rep = layout.replicated()  # records come back whole, on every device
    return jax.jit(fn, in_shardings=(carry_sh, rep), out_shardings=(carry_sh, rep))
