"""The DQN learner (paper Eq. 5/6, docs/spec.md, section 5): TD loss, Adam update, hard target copy.

Loss: mean over the batch of the squared TD error
``(r + gamma * (1 - done) * Q_target(s', a*) - Q(s, a))^2`` with ``a* = argmax_a' Q_target(s',
a')`` (``double_q``: ``a* = argmax_a' Q(s', a')`` from the online network). With gamma = 0 the
target is the reward alone and the next state is not evaluated (the same loss, cheaper). The plain MLP has no
target network: its ``target_params`` are never used, the bootstrap comes from the online
parameters (through ``stop_gradient``), as the paper's first model does.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct
from flax.training import train_state

from agents.dqn.networks import make_network, uses_target_network
from agents.dqn.replay import Transitions


class QTrainState(train_state.TrainState):
    """flax TrainState (step, apply_fn, params, tx, opt_state) plus the target copy."""

    target_params: Any = struct.field(pytree_node=True, default=None)


@functools.lru_cache(maxsize=None)
def _adam(learning_rate: float) -> optax.GradientTransformation:
    """One optimizer object per rate: it is static pytree metadata of the train state, so a
    fresh one per run would change the treedef and recompile the training loop."""
    return optax.adam(learning_rate)


def create_train_state(cfg, key: jax.Array, obs_size: int) -> QTrainState:
    """Fresh parameters (from ``key``), Adam(cfg.learning_rate), target = online copy."""
    net = make_network(cfg.model, cfg.rqn_hidden, cfg.n_frames, cfg.q_init, cfg.obs_norm,
                       (cfg.belief_width,) * cfg.belief_layers, cfg.belief_frames,
                       cfg.belief_action_hidden)
    # jitted: op by op, the belief heads' init scores all 645 actions' features eagerly
    # (10.7 s for the gated preset's network against 1.2 s jitted, bit for bit the same
    # parameters; 2.0 against 0.8 s for the RQN)
    params = jax.jit(net.init)(key, jnp.zeros((obs_size,), jnp.float32))
    ts = QTrainState.create(apply_fn=net.apply, params=params, tx=_adam(cfg.learning_rate),
                            target_params=params)
    # flax starts the step count as a Python int (a weakly typed argument to jit); as an
    # int32 array it has the type it has after an update and after a checkpoint restore, so
    # a fresh run, its later chunks and a resumed run share one compiled program (in one
    # process and through JAX's persistent compilation cache)
    return ts.replace(step=jnp.zeros((), jnp.int32))


def bootstrap_params(cfg, ts: QTrainState):
    """The parameters the TD target is computed with (online ones for the plain MLP)."""
    return ts.target_params if uses_target_network(cfg.model) else ts.params


def td_loss(cfg, params, boot_params, apply_fn, batch: Transitions) -> jax.Array:
    """float32 []: mean squared TD error of ``batch`` [B] under ``params``."""
    if cfg.model == "belief":  # scores the taken action alone (agents.dqn.networks)
        q_sa = apply_fn(params, batch.obs, batch.action)              # [B]
    else:
        q = apply_fn(params, batch.obs)                               # [B, A]
        q_sa = jnp.take_along_axis(q, batch.action[:, None], axis=-1)[:, 0]
    if cfg.gamma == 0:  # a bandit target: the next state is not needed
        return jnp.mean(jnp.square(jax.lax.stop_gradient(batch.reward) - q_sa))
    q_next_boot = apply_fn(boot_params, batch.next_obs)               # [B, A]
    if cfg.double_q:
        a_star = jnp.argmax(apply_fn(params, batch.next_obs), axis=-1)
    else:
        a_star = jnp.argmax(q_next_boot, axis=-1)
    q_next = jnp.take_along_axis(q_next_boot, a_star[:, None], axis=-1)[:, 0]
    target = batch.reward + cfg.gamma * (1.0 - batch.done) * q_next
    target = jax.lax.stop_gradient(target)
    return jnp.mean(jnp.square(target - q_sa))


def update(cfg, ts: QTrainState, batch: Transitions,
           online_boot=None) -> tuple[QTrainState, jax.Array]:
    """One Adam step on ``batch``; returns (new state, the loss before the step).
    ``online_boot``: None (the model decides, :func:`bootstrap_params`) or a bool [],
    possibly traced: bootstrap from the online parameters where it holds, else from the
    target copy (the same values as the static choice; the plain MLP and MLP + target then
    compile one training program)."""
    if online_boot is None:
        boot = bootstrap_params(cfg, ts)
    else:
        boot = jax.tree.map(lambda t, p: jnp.where(online_boot, p, t), ts.target_params,
                            ts.params)
    boot = jax.lax.stop_gradient(boot)
    loss, grads = jax.value_and_grad(td_loss, argnums=1)(cfg, ts.params, boot, ts.apply_fn,
                                                         batch)
    return ts.apply_gradients(grads=grads), loss


def copy_target(ts: QTrainState, do_copy) -> QTrainState:
    """Hard copy online -> target where ``do_copy`` (bool []) holds."""
    target = jax.tree.map(lambda t, p: jnp.where(do_copy, p, t), ts.target_params, ts.params)
    return ts.replace(target_params=target)


def q_values(ts: QTrainState, obs: jax.Array) -> jax.Array:
    """obs [..., D] -> Q [..., A] from the online parameters."""
    return ts.apply_fn(ts.params, obs)
