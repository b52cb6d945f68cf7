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
from physim.actions import N_ACTIONS, decode_action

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
    a had hypothesis t been the truth (what the planner computes, agents/planner.py), and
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
    # the same estimate without taking the action (a learner's labels, label_actions)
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


@pytest.mark.slow  # 120 s, the compile of a training chunk with the features program
def test_training_on_expected_rewards_runs_and_is_reproducible():
    from agents.dqn import training
    cfg = make_config("belief", task="mass", hypotheses="small:4x4", n_frames=N_FRAMES,
                      reward_target="expected", expected_truths=4, n_envs=2, batch_size=8,
                      updates_per_step=1, chunk_episodes=3, replay_capacity=64)
    env = make_env(cfg)
    fn = training.make_chunk_fn(cfg, env)
    runs = []
    for _ in range(2):
        carry = training.init_carry(cfg, env, jax.random.PRNGKey(5))
        carry, rec = fn(carry, jnp.int32(3))
        runs.append((carry, rec))
    (c1, r1), (c2, r2) = runs
    assert int(r1.n) >= 3
    n = int(r1.n)
    assert np.all(np.isfinite(np.asarray(r1.target_bits[:n])))
    for a, b in zip(jax.tree_util.tree_leaves(c1.ts.params), jax.tree_util.tree_leaves(c2.ts.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the replay holds the estimates, not the realized rewards
    size = int(c1.replay.size)
    assert size > 0 and np.all(np.isfinite(np.asarray(c1.replay.data.reward[:size])))


def test_unknown_reward_target_is_refused():
    with pytest.raises(ValueError, match="reward_target"):
        make_config("belief", reward_target="imagined")


@pytest.mark.slow  # 150 s, the compile of a training chunk that also scores labelled actions
def test_labelled_actions_enter_the_replay_with_their_expected_reward():
    """label_actions = 2: each step adds the E taken transitions and 2 E untaken ones,
    labelled with their expected reward (done = 1); the run is reproducible."""
    from agents.dqn import training
    cfg = make_config("belief", task="force", hypotheses="small:4x4", n_frames=N_FRAMES,
                      label_actions=2, expected_truths=4, n_envs=2, batch_size=8,
                      updates_per_step=1, chunk_episodes=2, replay_capacity=256)
    env = make_env(cfg)
    fn = training.make_chunk_fn(cfg, env)
    carries = [fn(training.init_carry(cfg, env, jax.random.PRNGKey(5)), jnp.int32(2))[0]
               for _ in range(2)]
    c = carries[0]
    size, steps = int(c.replay.size), int(c.n_steps)
    assert size == steps * cfg.n_envs * 3
    data = jax.tree_util.tree_map(lambda a: np.asarray(a[:size]), c.replay.data)
    labelled = np.concatenate([np.arange(k * 6 + 2, k * 6 + 6) for k in range(steps)])
    assert np.all(data.done[labelled] == 1.0)
    h0 = env.initial_entropy
    # estimates of a drop of what is left (one draw of K truths may raise the entropy a
    # little: the estimate can be slightly negative), different from action to action
    lab = data.reward[labelled]
    assert np.all(np.isfinite(lab)) and np.all(np.abs(lab) <= h0 + 1e-5)
    assert np.mean(lab) > 0 and np.unique(lab).size > lab.size // 2
    # a labelled row's observation is its step's own (the state it was scored in)
    np.testing.assert_array_equal(data.obs[2], data.obs[0])
    np.testing.assert_array_equal(data.obs[4], data.obs[1])
    for a, b in zip(jax.tree_util.tree_leaves(c), jax.tree_util.tree_leaves(carries[1])):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_labelled_actions_need_a_bandit_learner_with_replay():
    make_config("belief", label_actions=3)  # the belief preset: gamma 0, replay
    with pytest.raises(ValueError, match="label_actions"):
        make_config("fast", model="belief", label_actions=1)  # gamma 0.5
    with pytest.raises(ValueError, match="label_actions"):
        make_config("belief", label_actions=1, replay_capacity=0, batch_size=16)
    for bad in (-1, True, 1.5):
        with pytest.raises(ValueError, match="label_actions"):
            make_config("belief", label_actions=bad)
