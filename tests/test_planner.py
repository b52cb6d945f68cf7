"""The greedy expected-information-gain planner (agents/planning/planner.py), at tiny settings.

A 4 x 4 hypothesis space and 10-frame actions (with resync every 10 frames: one window),
so that scoring all 645 actions under all 16 truths is one small physics call.
One jitted scorer is shared by the tests (same static settings and shapes: one compile).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents import evaluation
from agents.planning import planner as P
from agents.dqn.config import make_config, make_env
from physim import observer as O
from physim.actions import N_ACTIONS, decode_action, encode_action
from physim.physics.state import PuckState

N_FRAMES = 10
H = 16
EXACT = P.PlannerConfig(top_k=H, n_candidates=N_ACTIONS)  # K = H, every action: no approximation


@pytest.fixture(scope="module")
def env():
    return make_env(make_config("paper", task="mass", hypotheses="small:4x4",
                                n_frames=N_FRAMES), "test")


@functools.lru_cache(maxsize=None)
def _scorer(cfg, cfg_world, cfg_obs, target):
    return jax.jit(lambda space, belief, world, cursor, actions, key: P.expected_gains(
        cfg, cfg_world, cfg_obs, space, target, belief, world, cursor, actions, key))


def score(env, cfg, space, belief, world, cursor, actions, key=0):
    f = _scorer(cfg, env._cfg_world, env._cfg_obs, env.target)
    return f(space, belief, world, jnp.asarray(cursor, jnp.float32),
             jnp.asarray(actions, jnp.int32), jax.random.PRNGKey(key))


def peaked_belief(space, seed):
    """A non-uniform posterior: random log weights with a spread of a few nats."""
    log_weights = np.random.default_rng(seed).normal(0.0, 2.0, space.size)
    return O.belief_from_log_posterior(log_weights, space)


ALL = np.arange(N_ACTIONS)


def test_bad_settings(env):
    with pytest.raises(ValueError, match="exceeds"):
        P.eig_policy(env, top_k=H + 1)
    for kw in (dict(top_k=0), dict(n_candidates=0), dict(n_candidates=N_ACTIONS + 1),
               dict(truths="best"), dict(n_candidates=16, chunk=5), dict(top_k=2.5)):
        with pytest.raises(ValueError):
            P.PlannerConfig(**kw)


def test_gain_never_negative(env):
    space = O.space_arrays(env.space)
    for i, belief in ((0, O.init_observer(space)), (1, peaked_belief(space, 1)),
                      (2, peaked_belief(space, 2))):
        out = score(env, EXACT, space, belief, env.start_world(i), [0.0, 0.0], ALL)
        gain = np.asarray(out["gain"])
        assert gain.shape == (N_ACTIONS,)
        assert np.all(np.isfinite(gain))
        assert gain.min() >= -1e-5, (i, gain.min())
        assert gain.max() > 0.05  # some action is informative
        np.testing.assert_allclose(np.asarray(out["weights"]).sum(), 1.0, atol=1e-5)


def test_still_at_rest_without_forces_gains_nothing(env):
    """Pucks at rest, apart, no forces in any hypothesis, nothing grabbed, cursor still:
    every hypothesis predicts the same (no) motion, so nothing can be learnt."""
    space = O.space_arrays(env.space)
    forceless = space.replace(forces=jnp.zeros_like(space.forces))
    world = PuckState(pos=jnp.array([[1.0, 1.0], [2.5, 1.0], [4.0, 2.5], [5.0, 1.0]]),
                      vel=jnp.zeros((4, 2)))
    belief = peaked_belief(space, 3)
    stay_no_puck = encode_action(0, 0)
    out = score(env, EXACT, forceless, belief, world, [3.0, 2.0], ALL)
    gain = np.asarray(out["gain"])
    assert abs(gain[stay_no_puck]) < 1e-6
    assert np.all(np.abs(gain[::5]) < 1e-6)  # obj 0: the cursor moves, no puck does
    assert gain[1::5].max() > 0.05  # dragging puck 1 does reveal its mass


def test_pair_gain_is_the_observers_reward_and_mean_matches(env):
    """Under each truth the planner's entropy drop is the reward the observer pays, and the
    predicted gain of the chosen action is their mean under the posterior (K = H: every
    hypothesis a truth, so the expectation is exact, no sampling). The observer runs one
    truth at a time: one episode, the physics program of the other tests' eager steps on
    this space (a batch of drawn truths was a program of its own)."""
    space = O.space_arrays(env.space)
    for i, seed in ((0, 4), (3, 5)):
        belief, world = peaked_belief(space, seed), env.start_world(i)
        out = score(env, EXACT, space, belief, world, [0.0, 0.0], ALL)
        best = int(np.argmax(np.asarray(out["gain"])))
        predicted = float(out["gain"][best])
        pair = np.asarray(out["pair_gain"][best])  # [K = H], truths in out["truths"]
        by_truth = dict(zip(np.asarray(out["truths"]).tolist(), pair.tolist()))
        assert sorted(by_truth) == list(range(H))
        obj, path = decode_action(best, jnp.zeros(2), N_FRAMES)
        realised = np.array([float(O.observe_action(
            env._cfg_world, env._cfg_obs, space, belief, world, space.masses[h],
            space.forces[h], obj, path)[2]["reward_mass"]) for h in range(H)])
        np.testing.assert_allclose(realised, [by_truth[h] for h in range(H)], atol=2e-5)
        p = np.exp(np.asarray(belief.log_posterior, np.float64))
        assert abs(p @ realised - predicted) < 1e-4, (p @ realised, predicted)
        assert np.ptp(realised) > 1e-3  # the truths disagree: the mean is not trivial


def test_top_k_weights_and_truths(env):
    space = O.space_arrays(env.space)
    belief = peaked_belief(space, 6)
    cfg = P.PlannerConfig(top_k=3, n_candidates=8)
    idx, w = P.select_truths(cfg, belief.log_posterior, jax.random.PRNGKey(0))
    order = np.argsort(-np.asarray(belief.log_posterior))[:3]
    assert sorted(np.asarray(idx).tolist()) == sorted(order.tolist())
    p = np.exp(np.asarray(belief.log_posterior))[np.asarray(idx)]
    np.testing.assert_allclose(np.asarray(w), p / p.sum(), rtol=1e-5)
    cands = np.asarray(P.candidate_actions(cfg, jax.random.PRNGKey(1)))
    assert len(set(cands.tolist())) == 8 and cands.min() >= 0 and cands.max() < N_ACTIONS


def test_policy_act_skips_finished_games(env):
    """eig_policy's act on two batched games: a live game gets the scorer's best candidate,
    a finished one (state.done) is skipped (action 0)."""
    from brax.envs.base import State
    from physim.env import EpisodeState

    space = O.space_arrays(env.space)
    pol = P.eig_policy(env, top_k=2, n_candidates=4)
    c = env.conditions
    zero = jnp.zeros((2,), jnp.float32)
    ep = EpisodeState(belief=O.init_observer(space, (2,)),
                      world=PuckState(pos=jnp.asarray(c.pos[:2], jnp.float32),
                                      vel=jnp.asarray(c.vel[:2], jnp.float32)),
                      cursor=jnp.zeros((2, 2)), frames=jnp.zeros((2,), jnp.int32),
                      n_actions=jnp.zeros((2,), jnp.int32), cum_reward=zero,
                      cum_mismatched=zero, condition=jnp.arange(2, dtype=jnp.int32),
                      true_masses=jnp.asarray(c.masses[:2]), true_forces=jnp.asarray(c.forces[:2]))
    act = jax.jit(pol.act)
    chosen = []
    for done in ((0.0, 0.0), (0.0, 1.0)):
        state = State(pipeline_state=ep, obs=jnp.zeros((2, env.observation_size)), reward=zero,
                      done=jnp.asarray(done, jnp.float32), metrics={}, info={})
        a = np.asarray(act(pol.params, jax.random.PRNGKey(0), state))
        assert a.shape == (2,) and a.dtype == np.int32
        assert np.all((0 <= a) & (a < N_ACTIONS))
        chosen.append(a)
    assert chosen[1][1] == 0  # finished: skipped
    assert chosen[1][0] == chosen[0][0]  # the live game's choice does not depend on the other


@pytest.mark.slow
def test_policy_plays_games(env):
    """eig_policy through agents.evaluation.play: all games end, bits are the env's."""
    pol = P.eig_policy(env, top_k=2, n_candidates=4)
    games = evaluation.play(env, pol, jax.random.PRNGKey(0), np.arange(2))
    assert games["actions"].shape == (2, 24)
    assert np.all(games["done_step"] >= 1)
    assert np.all(games["target_bits"].sum(1) <= env.initial_entropy + 1e-4)
