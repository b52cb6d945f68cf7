"""A Bayes-optimal experimenter: the greedy expected-information-gain (EIG) planner.

What it computes. In an episode state with posterior p over the H hypotheses, the planner
scores a candidate action a by its expected drop in entropy of the *target* marginal:

    G(a) = sum_h p(h) * [ H_target(p) - H_target(p_{a,h}) ],

where p_{a,h} is the posterior the Bayesian observer would hold after action a if hypothesis h
were the truth: the true world is simulated under h from the current world state (warm-start
impulses included) along a's cursor path, and *all* H hypotheses are scored against it with
the observer's own update (same resync windows, likelihood and pooling: the physics is
``physim.observer.simulate_log_likelihood`` and the update is ``update_posterior`` /
``marginals`` / ``entropy_bits``, exactly what ``observe_action`` does, pruning included: with
``ObserverConfig.prune`` (the default) only the hypotheses within ``PRUNE_MARGIN`` nats of the
most probable one are simulated, for every candidate and truth).
So ``H_target(p) - H_target(p_{a,h})`` is, bit for bit up to float reassociation, the reward
the environment would pay for a if h were the truth (the tests check this). The planner plays
argmax_a G(a): greedy (one step ahead), not a multi-step plan.

What it approximates (PlannerConfig):

* top-K truncation (``top_k``, ``truths="top"``): the sum over h runs over the K hypotheses of
  largest posterior mass, weighted by their posterior renormalised over those K (ties, e.g.
  the uniform prior, broken at random with the key). K = H is exact.
  ``truths="sample"`` instead draws K truths from the posterior (with replacement, weight 1/K):
  an unbiased Monte Carlo estimate, the same truths for every candidate (common random numbers).
* a candidate subset (``n_candidates`` = C): C distinct actions drawn uniformly at random (per
  game and step, from the key) out of the 645; C = 645 scores every action.
* greedy one-step lookahead, as said; and the observer's likelihood is the spec's pseudo-
  likelihood (observations are deterministic given the truth), so G is not a Shannon mutual
  information and is not provably >= 0; measured, it is (the exact G over 6 states x 645
  actions below was >= 0.0034 bits; the tests check >= -1e-5 on a 4 x 4 space).

Measured error, against K = H and all 645 actions (``python -m experiments.dev.planner_error
--hypotheses small:8x8 --task mass --frames 40``: H = 64, 40-frame actions,
resync 10, 3 test conditions x {0, 2} random warm-up actions = 6 states, 50 draws each of the
truth tie-breaks / samples and candidate subsets; the exact best gain averages 1.375 bits).
abs_err = mean over actions of |G_K - G|; regret = G(exact best of 645) - G(chosen); bits:

    truths  K   C=8 regret  C=16 regret  C=32 regret  C=645 regret   abs_err
    top     1   0.185       0.130        0.142        0.136          0.233
    top     2   0.176       0.121        0.111        0.088          0.155
    top     4   0.139       0.104        0.082        0.058          0.097
    top     8   0.138       0.085        0.065        0.030          0.062
    top     16  0.120       0.070        0.047        0.017          0.040
    sample  4   0.144       0.102        0.088        0.071          0.120
    sample  16  0.116       0.075        0.061        0.031          0.060

At the default (top, K = 4, C = 16) the chosen action's exact gain is 0.104 bits (7.6%) below
the best action's, and the planner over-predicts the chosen action's gain by 0.107 bits (a
max over noisy estimates). "top" has the smaller abs_err at every K; in regret the two are
within noise of each other (0.104 vs 0.102 at K = 4, C = 16). On the reference space (H = 1,024)
K = 4 covers a far smaller share of a spread posterior (the first steps), so the truncation
error there is larger than these small-space figures; K = H is unaffordable there to measure
it. Cost decides the default: on the 2-core CPU the 20 test games of a task (reference space,
40 frames, compile included) took 386 s and 186 s (mass, two runs, identical results) and 300 s
(force) at K = 4, C = 16, the machine shared (load 5-12). Those games (seed 0): mass 3.75
actions to 95% (random 10.0; Welch p = 1.4e-4), force 4.3 (random 9.15; p = 4.3e-5), every game
solved, 4.90 / 4.91 target bits per game.

Cost. One call costs C * K * (H + 1) world-rollouts of T frames (each (candidate, truth)
pair is one observer episode of H + 1 worlds), or C * K * (1 + A) with pruning, A the
hypotheses alive in the current belief (a pruned truth, possible only when fewer than K are
alive, carries a weight under e^-24 and its pair's gain is not exact). Candidates are
scored ``chunk`` at a time (``lax.map``) to bound memory; under ``jax.vmap`` over games the
physics stays one flat batch (physim's custom vmap rule). :func:`eig_policy` by default plans
the batched games one after another and skips finished ones (``lax.cond``), so a game that is
done costs nothing while the slowest one plays on (``skip_done=False``: vmapped over all
games).

Devices. :func:`eig_policy` splits the candidate axis over the local devices
(:func:`agents.sharding.planner_mesh`: the largest number d of devices that divides the
candidates per physics call, ``chunk`` or C; d = 1: the plain program): each device scores
C / d candidates, simulating their K x (H + 1) worlds (``shard_map``, the rest of the game
state replicated); the argmax over the gathered gains is the one-device computation. The
gains equal the one-device ones to float tolerance (the tests play the same games).
``expected_gains`` / ``plan`` take the same ``mesh`` (default None: unsharded).

Public API: :class:`PlannerConfig`, :func:`select_truths`, :func:`candidate_actions`,
:func:`expected_gains` (the per-game scorer, traceable), :func:`plan` (per game: the chosen
action), :func:`eig_policy` (an ``agents.evaluation.Policy`` over batched games),
``experiments.dev.planner_error`` (the table above).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jax.sharding import PartitionSpec as P

from agents import sharding
from agents.evaluation import Policy
from physim import observer as O
from physim.actions import N_ACTIONS, decode_action
from physim.physics.config import WorldConfig
from physim.physics.state import N_PUCKS, PuckState

TRUTH_MODES = ("top", "sample")


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static settings of the EIG planner (hashable: a jit static argument).

    top_k: K, truths per candidate (1..H; K = H with "top" is the exact expectation).
    n_candidates: C, actions scored per step (1..645; 645 = all, otherwise a random subset).
    truths: "top" (the K most probable hypotheses, renormalised weights) or "sample" (K draws
        from the posterior, weights 1/K).
    chunk: candidates per physics call (0 = all C at once); C must be a multiple of it.
    """

    top_k: int = 4
    n_candidates: int = 16
    truths: str = "top"
    chunk: int = 0

    def __post_init__(self):
        for name in ("top_k", "n_candidates", "chunk"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"PlannerConfig.{name} must be an int, got {v!r}")
        if self.top_k < 1:
            raise ValueError(f"PlannerConfig.top_k must be >= 1, got {self.top_k}")
        if not 1 <= self.n_candidates <= N_ACTIONS:
            raise ValueError(f"PlannerConfig.n_candidates must lie in 1..{N_ACTIONS}, "
                             f"got {self.n_candidates}")
        if self.truths not in TRUTH_MODES:
            raise ValueError(f"PlannerConfig.truths must be one of {TRUTH_MODES}, "
                             f"got {self.truths!r}")
        if self.chunk < 0 or (self.chunk and self.n_candidates % self.chunk):
            raise ValueError(f"PlannerConfig.chunk must be 0 or divide n_candidates "
                             f"({self.n_candidates}), got {self.chunk}")

    def check_space(self, n_hypotheses: int) -> None:
        """ValueError if K does not fit a space of ``n_hypotheses``."""
        if self.top_k > n_hypotheses:
            raise ValueError(f"PlannerConfig.top_k = {self.top_k} exceeds the number of "
                             f"hypotheses H = {n_hypotheses}")


def select_truths(cfg: PlannerConfig, log_posterior, key):
    """The K truths and their weights: log_posterior [H] -> (int32 [K], float32 [K], sum 1).

    "top": the K largest posterior entries (ties broken at random by a jitter far below any
    real difference: uniform in [0, 1e-4) nats), weights = their posterior renormalised.
    "sample": K independent draws from the posterior, weights 1/K.
    """
    chex.assert_rank(log_posterior, 1)
    k = cfg.top_k
    if cfg.truths == "sample":
        idx = jax.random.categorical(key, log_posterior, shape=(k,)).astype(jnp.int32)
        return idx, jnp.full((k,), 1.0 / k, jnp.float32)
    jitter = jax.random.uniform(key, log_posterior.shape, jnp.float32, 0.0, 1e-4)
    _, idx = jax.lax.top_k(log_posterior + jitter, k)
    return idx.astype(jnp.int32), jax.nn.softmax(log_posterior[idx])


def candidate_actions(cfg: PlannerConfig, key):
    """int32 [C]: all 645 actions in order if C = 645, else C distinct ones drawn uniformly."""
    if cfg.n_candidates == N_ACTIONS:
        return jnp.arange(N_ACTIONS, dtype=jnp.int32)
    return jax.random.choice(key, N_ACTIONS, (cfg.n_candidates,), replace=False).astype(
        jnp.int32)


def _by_target(target, mass, force):
    """``mass`` or ``force`` by ``target``: "mass" / "force" (static), or a bool array (True:
    force; traced, so that one compiled planner serves both tasks)."""
    if isinstance(target, str):
        return mass if target == "mass" else force
    return jnp.where(target, force, mass)


def _entropy_now(belief: O.ObserverState, target):
    return _by_target(target, belief.mass_entropy, belief.force_entropy)


def _pair_gains(cfg_world, cfg_obs, space: O.SpaceArrays, target, belief, world, cursor,
                actions, truths, mesh=None):
    """Entropy drops [C, K] of candidate actions [C] under truths int32 [K] (no weighting);
    ``mesh``: each of its devices scores C / d of the candidates (``shard_map``: the physics'
    batch-wide predicates and compaction stay on the device)."""
    if mesh is not None and actions.shape[0] % mesh.devices.size == 0:
        static = target if isinstance(target, str) else None  # a traced target goes in whole
        local = lambda sp, b, w, c, a, t, tg: _pair_gains(cfg_world, cfg_obs, sp,
                                                          static or tg, b, w, c, a, t)
        split, whole = P(sharding.AXIS), P()
        return jax.shard_map(local, mesh=mesh, in_specs=(whole, whole, whole, whole, split,
                                                          whole, whole),
                             out_specs=split, check_vma=False)(
            space, belief, world, cursor, actions, truths,
            jnp.zeros((), bool) if static else target)
    obj, path = jax.vmap(lambda a: decode_action(a, cursor, cfg_obs.n_frames))(actions)
    true_m = space.masses[truths][None]  # [1, K, 4]
    true_f = space.forces[truths][None]  # [1, K, 4, 4]
    # pruned as the observer prunes (cfg_obs.prune): the hypotheses far behind in the current
    # belief are not simulated, for every candidate and truth alike
    _, _, log_lik = O.simulate_log_likelihood(
        cfg_world, cfg_obs, world, true_m, true_f, obj[:, None], path[:, None],
        space.masses, space.forces, belief.log_posterior)  # [C, K, H]
    new_lp = O.update_posterior(belief.log_posterior, log_lik)
    log_mass, log_force = O.space_marginals(new_lp, space)
    if isinstance(target, str):  # static: only the target's entropy
        after = O.entropy_bits(log_mass if target == "mass" else log_force)  # [C, K]
    else:
        after = _by_target(target, O.entropy_bits(log_mass), O.entropy_bits(log_force))
    return _entropy_now(belief, target) - after


def expected_gains(cfg: PlannerConfig, cfg_world: WorldConfig, cfg_obs: O.ObserverConfig,
                   space: O.SpaceArrays, target: str, belief: O.ObserverState,
                   world: PuckState, cursor, actions, key, mesh=None) -> dict:
    """Score candidate actions of one game (traceable; vmap it over games).

    belief: ObserverState [H]; world: PuckState [4, 2] (impulses used if present); cursor
    float32 [2]; actions int32 [C] (C a multiple of cfg.chunk if set); key: PRNG key (truth
    selection). Configs are static; target is "mass" / "force" (static) or a bool [] (True:
    force; traced, :class:`PlannerParams`). mesh: a 1-D
    ``physim.parallel.world_mesh`` to split the candidates of each physics call over (None:
    one device; ignored where its size does not divide them).

    Returns dict: gain float32 [C] (expected entropy drop of the target marginal, bits),
    pair_gain float32 [C, K] (the drop under each truth), truths int32 [K], weights float32 [K].
    """
    if isinstance(target, str):
        O.check_target(target)
    cfg.check_space(space.size)
    chex.assert_shape(belief.log_posterior, (space.size,))
    chex.assert_shape(world.pos, (N_PUCKS, 2))
    chex.assert_shape(cursor, (2,))
    chex.assert_rank(actions, 1)
    truths, weights = select_truths(cfg, belief.log_posterior, key)
    score = functools.partial(_pair_gains, cfg_world, cfg_obs, space, target, belief, world,
                              cursor, truths=truths, mesh=mesh)
    c = actions.shape[0]
    if cfg.chunk and cfg.chunk < c:
        if c % cfg.chunk:
            raise ValueError(f"{c} candidates are not a multiple of chunk {cfg.chunk}")
        pair = jax.lax.map(score, actions.reshape(c // cfg.chunk, cfg.chunk))
        pair = pair.reshape(c, cfg.top_k)
    else:
        pair = score(actions)
    chex.assert_shape(pair, (c, cfg.top_k))
    return dict(gain=pair @ weights, pair_gain=pair, truths=truths, weights=weights)


def plan(cfg: PlannerConfig, cfg_world: WorldConfig, cfg_obs: O.ObserverConfig,
         space: O.SpaceArrays, target: str, belief: O.ObserverState, world: PuckState,
         cursor, key, mesh=None) -> dict:
    """One game's choice (traceable): draw the candidates, score them, take the best
    (``mesh``: as in :func:`expected_gains`).

    Returns dict: action int32 [] (argmax of gain; lowest candidate position on ties),
    predicted_gain float32 [], candidates int32 [C], gain float32 [C], truths, weights.
    """
    k_cand, k_truth = jax.random.split(key)
    cands = candidate_actions(cfg, k_cand)
    out = expected_gains(cfg, cfg_world, cfg_obs, space, target, belief, world, cursor, cands,
                         k_truth, mesh)
    best = jnp.argmax(out["gain"])
    return dict(action=cands[best], predicted_gain=out["gain"][best], candidates=cands,
                gain=out["gain"], truths=out["truths"], weights=out["weights"])


class PlannerParams(NamedTuple):
    """The planner policy's ``params``: the hypothesis arrays and its target (bool []: True
    for force), traced, so that its compiled program is the same for both tasks."""

    space: O.SpaceArrays
    force: jax.Array


@functools.lru_cache(maxsize=32)
def _eig_act(cfg: PlannerConfig, cfg_world, cfg_obs, skip_done: bool, mesh=None):
    def act(params: PlannerParams, key, state):
        """Games one after another (lax.map), each skipped (action 0) once ``state.done``:
        finished games cost nothing while the others play on."""
        space, target = params
        ep = state.pipeline_state
        n = ep.cursor.shape[0]
        chex.assert_shape(ep.belief.log_posterior, (n, space.size))
        keys = jax.random.split(key, n)
        if not skip_done:  # every game, vmapped (one flat physics batch)
            choose = lambda k, b, w, c: plan(cfg, cfg_world, cfg_obs, space, target, b, w, c,
                                             k, mesh)["action"].astype(jnp.int32)
            return jax.vmap(choose)(keys, ep.belief, ep.world, ep.cursor)
        live = jnp.asarray(state.done) <= 0

        def one(xs):
            k, belief, world, cursor, is_live = xs
            choose = lambda: plan(cfg, cfg_world, cfg_obs, space, target, belief, world,
                                  cursor, k, mesh)["action"].astype(jnp.int32)
            return jax.lax.cond(is_live, choose, lambda: jnp.zeros((), jnp.int32))

        return jax.lax.map(one, (keys, ep.belief, ep.world, ep.cursor, live))

    return act


def eig_policy(env, top_k: int = 4, n_candidates: int = 16, truths: str = "top",
               chunk: int = 0, skip_done: bool = True, devices=None) -> Policy:
    """The greedy EIG planner for ``env`` (a physim.env.PhysimEnv) as an evaluation Policy.

    ``act(params, key, state) -> int32 [N]`` plans each of the N batched games. With
    ``skip_done`` (default) the games run one after another (``lax.map``) and those already
    done (``state.done``) are skipped by a ``lax.cond`` (action 0, which
    ``agents.evaluation.play`` does not record), so finished games cost nothing; without it
    the scorer is vmapped over all games (one flat physics batch, done games included).
    params: :class:`PlannerParams` (the hypothesis arrays and the env's target). ``devices``: split each physics call's candidates
    over them (default: all local devices; the rule is :func:`agents.sharding.planner_mesh`;
    pass one device for the plain program).
    ValueError for bad settings (e.g. top_k > H).
    """
    cfg = PlannerConfig(top_k=top_k, n_candidates=n_candidates, truths=truths, chunk=chunk)
    space = O.space_arrays(env.space)
    cfg.check_space(space.size)
    # PhysimEnv keeps its configs private; the planner must simulate exactly as it does
    mesh = sharding.planner_mesh(cfg.chunk or cfg.n_candidates, devices)
    return Policy(_eig_act(cfg, env.cfg_world, env.cfg_obs, bool(skip_done), mesh),
                  PlannerParams(space, jnp.asarray(env.target == "force")))
