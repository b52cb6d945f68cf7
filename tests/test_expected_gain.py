"""The expected reward of the taken action (physim/expected_gain.py, PhysimEnv.step_expected).

A 4 x 4 hypothesis space and 10-frame actions with resync every 10 frames: one window, where
the estimate has no approximation but the Monte Carlo over truths, so enumerating every
hypothesis as a truth must give the exact expected gain of that action (the greedy planner's
score: each hypothesis simulated as the world and the observer's update over all of them).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.dqn.config import make_config, make_env
from physim import expected_gain as G
from physim import observer as O
from physim.actions import decode_action

N_FRAMES = 10
H = 16


ACTIONS = (0, 203, 451)


@pytest.fixture(scope="module")
def env():
    return make_env(make_config("belief", task="mass", hypotheses="small:4x4",
                                n_frames=N_FRAMES), "test")


@pytest.fixture(scope="module")
def scored(env):
    """After one action (a non-uniform belief): the observer's simulations of ACTIONS with
    their features, and the exact gains: gain[a, t], the reward ``env.step`` pays for action
    a had hypothesis t been the truth (what the planner computes, agents/planning/planner.py), and
    G[a] = sum_t p(t) gain[a, t]. Run eagerly: each physics program compiles once."""
    state = env.step(env.reset_to(1), 7)
    ep = state.pipeline_state
    space = O.space_arrays(env.space)
    actions = jnp.asarray(ACTIONS, jnp.int32)

    def simulate(a):
        obj, path = decode_action(a, ep.cursor, N_FRAMES)
        return O.simulate_log_likelihood(env.cfg_world, env.cfg_obs, ep.world, ep.true_masses,
                                         ep.true_forces, obj, path, space.masses,
                                         space.forces, ep.belief.log_posterior, features=True)

    def reward(t, a):
        as_truth = ep.replace(true_masses=space.masses[t], true_forces=space.forces[t])
        return env.step(state.replace(pipeline_state=as_truth), a).reward

    gain = jax.vmap(lambda a: jax.vmap(lambda t: reward(t, a))(jnp.arange(H)))(actions)
    weights = jnp.exp(ep.belief.log_posterior)
    return state, jax.vmap(simulate)(actions), gain, jnp.sum(gain * weights, -1)


@pytest.mark.slow  # the fixture compiles three physics programs: 150 s
def test_the_true_hypothesis_as_truth_reproduces_the_observers_likelihood(env, scored):
    state, (_, _, log_lik, alive, speed, direction), _, _ = scored
    ep = state.pipeline_state
    shape = (len(ACTIONS), env.cfg_obs.n_windows, H, env.cfg_obs.window_frames, 4)
    assert speed.shape == direction.shape == shape
    c = env.conditions
    truth = int(c.mass_index[1]) * 4 + int(c.force_index[1])
    assert np.all(np.asarray(log_lik[:, truth]) > -1e-9)  # the truth scores 0 (float rounding)
    rows = jax.vmap(lambda s, d, a: G.truth_log_likelihoods(
        env.cfg_obs, s, d, a, jnp.array([truth])))(speed, direction, alive)   # [3, 1, H]
    np.testing.assert_allclose(np.asarray(rows[:, 0]), np.asarray(log_lik), rtol=1e-5,
                               atol=1e-4)
    # and the observer's own update from that row is the realized reward
    g_mass, _ = G.truth_gains(ep.belief.log_posterior, rows, 4, 4, ep.belief.mass_entropy,
                               ep.belief.force_entropy)
    realized = [float(env.step(state, a).reward) for a in ACTIONS]
    np.testing.assert_allclose(np.asarray(g_mass[:, 0]), realized, atol=1e-5)


@pytest.mark.slow
def test_every_hypothesis_as_truth_gives_the_exact_expected_gain(env, scored):
    state, (_, _, _, alive, speed, direction), gain, exact = scored
    ep = state.pipeline_state
    rows = jax.vmap(lambda s, d, a: G.truth_log_likelihoods(
        env.cfg_obs, s, d, a, jnp.arange(H)))(speed, direction, alive)      # [3, H, H]
    g_mass, _ = G.truth_gains(ep.belief.log_posterior, rows, 4, 4, ep.belief.mass_entropy,
                              ep.belief.force_entropy)
    np.testing.assert_allclose(np.asarray(g_mass), np.asarray(gain), atol=2e-5)
    # weighted by the belief, the action's expected gain
    expected = np.sum(np.asarray(g_mass) * np.exp(np.asarray(ep.belief.log_posterior)), -1)
    np.testing.assert_allclose(expected, np.asarray(exact), atol=2e-5)
    assert np.max(np.abs(expected)) > 1e-2  # some action is informative: not vacuous


@pytest.mark.slow  # 95 s, two physics compiles; the option is off by default
def test_step_expected_keeps_the_step_and_estimates_a_gain(env):
    state = env.step(env.reset_to(1), 7)
    plain = env.step(state, ACTIONS[2])
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    nxt, e_target, e_other = jax.vmap(lambda k: env.step_expected(state, ACTIONS[2], k, 64)
                                      )(keys)
    assert jax.tree_util.tree_structure(plain) == jax.tree_util.tree_structure(
        jax.tree_util.tree_map(lambda x: x[0], nxt))
    for a, b in zip(jax.tree_util.tree_leaves(plain), jax.tree_util.tree_leaves(nxt)):
        np.testing.assert_allclose(np.broadcast_to(np.asarray(a), np.shape(b)), np.asarray(b),
                                   rtol=1e-5, atol=1e-5)
    ep = state.pipeline_state
    for e, h in ((e_target, ep.belief.mass_entropy), (e_other, ep.belief.force_entropy)):
        e = np.asarray(e)
        assert np.all(e > -1e-5) and np.all(e <= float(h) + 1e-5)  # a drop of what is left
    assert float(e_target[0]) != float(e_target[1])  # the keys draw different truths
    # the same estimate without taking the action
    e_only = jax.vmap(lambda k: env.expected_reward(state, ACTIONS[2], k, 64))(keys)
    np.testing.assert_allclose(np.asarray(e_only), np.asarray(e_target), rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_the_expected_gain_estimate_approaches_the_exact_one(env, scored):
    state, _, _, exact = scored
    keys = jax.random.split(jax.random.PRNGKey(3), len(ACTIONS))
    _, e_target, _ = jax.vmap(lambda k: env.step_expected(state, ACTIONS[2], k, 256))(keys)
    # 3 x 256 truths drawn from the belief: the mean approaches the exact expectation
    assert abs(float(np.mean(e_target)) - float(exact[2])) < 0.1 * float(exact[2]) + 1e-3


def test_sample_truths_follow_the_belief():
    lp = jnp.log(jnp.array([[0.7, 0.3, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]], jnp.float32))
    t = np.asarray(G.sample_truths(jax.random.PRNGKey(0), lp, 2000))
    assert t.shape == (2, 2000)
    assert set(np.unique(t[0])) == {0, 1} and abs(np.mean(t[0] == 0) - 0.7) < 0.05
    assert np.all(t[1] == 3)


def test_bad_truth_counts_are_refused():
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="n_truths"):  # before anything is traced
            G.observe_action_expected(None, None, None, None, None, None, None, 0, None,
                                      jax.random.PRNGKey(0), bad)
