"""Proposal and search: a trained Q-network proposes, a small simulation chooses.

The belief network's order over the 645 actions carries signal, but it scores each action
less well than the planner, which simulates it (docs/agents.md). The search policy keeps the
network as the *proposal* and lets a cheap version of the planner's score choose among the
network's few best actions:

1. Q(s, .) of the network; its ``proposals`` (N) largest actions are the candidates.
2. The ``hypotheses`` (M) most probable hypotheses of the current belief (ties broken at
   random, as the planner breaks them) form a sub-space; their posterior is renormalised
   over it.
3. Each candidate is simulated by the observer (its resync windows and likelihood, no
   pruning) with the ``top_k`` (K) most probable of them as the truth, scoring the M
   hypotheses; the score is the expected drop of the target marginal's entropy *over the
   sub-space* (``agents.planning.planner``'s gain with H replaced by the M hypotheses).
4. The candidate of largest score is played.

Cost per decision: N x K x (M + 1) worlds of T frames, against the planner's C x K x
(A + 1) (A alive hypotheses, up to 1,024): at the defaults N = 8, K = 1, M = 32, 264 worlds
against up to 65,600. With M = H the score is the planner's own gain of those candidates
(up to the planner's pruning, far below float precision; the tests check it).

Public API: :class:`SearchConfig`, :func:`subset_gains` (one game's scores, traceable),
:func:`search_policy` (an ``agents.evaluation.Policy`` over batched games).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from agents.evaluation import Policy
from physim import observer as O
from physim.actions import N_ACTIONS, decode_action
from physim.physics.config import WorldConfig
from physim.physics.state import N_PUCKS, PuckState


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """Static settings of the search (hashable: a jit static argument).

    proposals: N, the network's top actions that are simulated (1..645).
    hypotheses: M, the most probable hypotheses simulated for each (a space of H < M
        hypotheses simulates all H: :meth:`on_space`).
    top_k: K, truths among those M (1..M).
    """

    proposals: int = 8
    hypotheses: int = 32
    top_k: int = 1

    def __post_init__(self):
        for name in ("proposals", "hypotheses", "top_k"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"SearchConfig.{name} must be an int >= 1, got {v!r}")
        if self.proposals > N_ACTIONS:
            raise ValueError(f"SearchConfig.proposals must be at most {N_ACTIONS}, "
                             f"got {self.proposals}")
        if self.top_k > self.hypotheses:
            raise ValueError(f"SearchConfig.top_k ({self.top_k}) exceeds hypotheses "
                             f"({self.hypotheses})")

    def on_space(self, n_hypotheses: int) -> "SearchConfig":
        """This config with M at most ``n_hypotheses`` (ValueError if K does not fit)."""
        if self.top_k > n_hypotheses:
            raise ValueError(f"SearchConfig.top_k = {self.top_k} exceeds the number of "
                             f"hypotheses H = {n_hypotheses}")
        return dataclasses.replace(self, hypotheses=min(self.hypotheses, n_hypotheses))


def _target_entropy(log_p_full, space: O.SpaceArrays, force):
    log_mass, log_force = O.space_marginals(log_p_full, space)
    return jnp.where(force, O.entropy_bits(log_force), O.entropy_bits(log_mass))


def subset_gains(cfg: SearchConfig, cfg_world: WorldConfig, cfg_obs: O.ObserverConfig,
                 space: O.SpaceArrays, force, belief: O.ObserverState, world: PuckState,
                 cursor, actions, key) -> dict:
    """Scores of candidate actions of one game over the M most probable hypotheses.

    force: bool [] (True: the force task; traced, so both tasks share one program); belief:
    ObserverState [H]; world: PuckState [4, 2]; cursor float32 [2]; actions int32 [C]; key:
    the tie-breaking jitter. Returns dict: gain float32 [C] (bits, over the sub-space),
    hypotheses int32 [M] (the sub-space, most probable first), weights float32 [K].
    """
    if cfg.hypotheses > space.size:
        raise ValueError(f"SearchConfig.hypotheses = {cfg.hypotheses} exceeds H = "
                         f"{space.size} (use cfg.on_space(H))")
    chex.assert_shape(belief.log_posterior, (space.size,))
    chex.assert_shape(world.pos, (N_PUCKS, 2))
    chex.assert_rank(actions, 1)
    lp = belief.log_posterior
    jitter = jax.random.uniform(key, lp.shape, jnp.float32, 0.0, 1e-4)
    _, idx = jax.lax.top_k(lp + jitter, cfg.hypotheses)  # [M], most probable first
    sub_lp = jax.nn.log_softmax(lp[idx])  # [M]
    k = cfg.top_k
    weights = jax.nn.softmax(sub_lp[:k])  # [K]
    masses, forces = space.masses[idx], space.forces[idx]  # [M, 4], [M, 4, 4]
    obj, path = jax.vmap(lambda a: decode_action(a, cursor, cfg_obs.n_frames))(actions)
    full_cfg = dataclasses.replace(cfg_obs, prune=False)  # exactly the M given
    _, _, log_lik = O.simulate_log_likelihood(
        cfg_world, full_cfg, world, masses[None, :k], forces[None, :k], obj[:, None],
        path[:, None], masses, forces, sub_lp)  # [C, K, M]
    new_lp = O.update_posterior(sub_lp, log_lik)
    scatter = lambda sub: jnp.full(sub.shape[:-1] + (space.size,), -jnp.inf,
                                   jnp.float32).at[..., idx].set(sub)
    before = _target_entropy(scatter(sub_lp), space, force)
    after = _target_entropy(scatter(new_lp), space, force)  # [C, K]
    return dict(gain=(before - after) @ weights, hypotheses=idx.astype(jnp.int32),
                weights=weights)


class SearchParams(NamedTuple):
    """The search policy's ``params``: the network's parameters, the hypothesis arrays and
    the target (bool []: True for force), all traced."""

    network: Any
    space: O.SpaceArrays
    force: jax.Array


@functools.lru_cache(maxsize=32)
def _search_act(cfg: SearchConfig, cfg_world, cfg_obs, apply_fn: Callable):
    def act(params: SearchParams, key, state):
        """Each game's N proposals scored one game after another (lax.map); games already
        done (``state.done``) are skipped (action 0)."""
        q = apply_fn(params.network, state.obs)  # [G, 645]
        _, props = jax.lax.top_k(q, cfg.proposals)  # [G, N]
        ep = state.pipeline_state
        g = q.shape[0]
        keys = jax.random.split(key, g)
        live = jnp.asarray(state.done) <= 0

        def one(xs):
            k, belief, world, cursor, cand, is_live = xs

            def choose():
                gain = subset_gains(cfg, cfg_world, cfg_obs, params.space, params.force,
                                    belief, world, cursor, cand, k)["gain"]
                return cand[jnp.argmax(gain)].astype(jnp.int32)

            return jax.lax.cond(is_live, choose, lambda: jnp.zeros((), jnp.int32))

        return jax.lax.map(one, (keys, ep.belief, ep.world, ep.cursor,
                                 props.astype(jnp.int32), live))

    return act


def search_policy(env, apply_fn, network_params, proposals: int = SearchConfig.proposals,
                  hypotheses: int = SearchConfig.hypotheses,
                  top_k: int = SearchConfig.top_k) -> Policy:
    """The search policy on ``env`` (a physim.env.PhysimEnv) for a Q-network ``apply_fn``
    (e.g. a trained belief run's ``ts.apply_fn``) at ``network_params``.

    M is at most the space's H (:meth:`SearchConfig.on_space`). ValueError for bad settings
    (e.g. proposals < 1, or top_k > H), before anything is traced.
    """
    space = O.space_arrays(env.space)
    cfg = SearchConfig(proposals=proposals, hypotheses=hypotheses,
                       top_k=top_k).on_space(space.size)
    return Policy(_search_act(cfg, env.cfg_world, env.cfg_obs, apply_fn),
                  SearchParams(network_params, space, jnp.asarray(env.target == "force")))
