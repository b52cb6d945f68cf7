"""agents/: networks, epsilon schedule, the DQN update, the target copy, the training loop.

Tiny settings throughout (4 x 4 hypotheses, 10 frames per action) so the programs run in
seconds; compiling them dominates.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.dqn import learner, exploration, training
from agents.dqn import replay as rb
from agents.dqn.config import TrainConfig, make_config, make_env
from agents.dqn.networks import MLPQNetwork, RQNetwork, make_network, uses_target_network

TINY = dict(hypotheses="small:4x4", n_frames=10, chunk_episodes=1)


def test_network_shapes_and_sizes():
    x = jnp.zeros((3, 640))
    mlp = make_network("mlp")
    p = mlp.init(jax.random.PRNGKey(0), x[0])
    assert mlp.apply(p, x).shape == (3, 645) and mlp.apply(p, x[0]).shape == (645,)
    # 640 -> 150 -> 250 -> 450 -> 645 with biases
    n = sum(a * b + b for a, b in [(640, 150), (150, 250), (250, 450), (450, 645)])
    assert sum(leaf.size for leaf in jax.tree.leaves(p)) == n
    assert isinstance(mlp, MLPQNetwork) and isinstance(make_network("rqn"), RQNetwork)
    rqn = make_network("rqn", rqn_hidden=16)
    p = rqn.init(jax.random.PRNGKey(0), x[0])
    q = rqn.apply(p, jax.random.normal(jax.random.PRNGKey(1), (2, 5, 640)))
    assert q.shape == (2, 5, 645) and bool(jnp.all(jnp.isfinite(q)))
    # LSTM(16) over 16 inputs: 4 gates x (16 x 16 input + 16 x 16 hidden + 16 bias); 16 -> 645
    assert sum(leaf.size for leaf in jax.tree.leaves(p)) == 4 * (16 * 16 + 16 * 16 + 16) + 16 * 645 + 645
    with pytest.raises(ValueError, match="unknown model"):
        make_network("cnn")
    assert not uses_target_network("mlp") and uses_target_network("mlp_target")
    assert uses_target_network("rqn")


def test_optimistic_initialisation():
    """q_init is the output bias: with zero input the MLP's hidden layers are zero."""
    mlp = make_network("mlp", q_init=5.0)
    p = mlp.init(jax.random.PRNGKey(0), jnp.zeros(640))
    np.testing.assert_allclose(mlp.apply(p, jnp.zeros(640)), np.full(645, 5.0))
    rqn = make_network("rqn", q_init=5.0)
    p = rqn.init(jax.random.PRNGKey(0), jnp.zeros(640))
    np.testing.assert_allclose(p["params"]["Dense_0"]["bias"], np.full(645, 5.0))


def test_obs_norm_maps_each_feature_of_the_arena_to_unit_range():
    """obs_norm: per puck and frame, (m, phi, x, y) -> (m / 5, phi / pi - 1, x / 3 - 1, y / 2 - 1);
    a network with it equals the same parameters applied to the normalised observation."""
    from agents.dqn.networks import normalize_obs
    feats = jnp.array([5.0, 2 * np.pi, 6.0, 4.0])  # fast, full turn, top-right corner
    obs = jnp.tile(feats, 160)  # [640]: 40 frames x 4 pucks x 4 features
    np.testing.assert_allclose(normalize_obs(obs), np.ones(640), rtol=1e-6)
    np.testing.assert_allclose(normalize_obs(jnp.tile(jnp.array([0.0, 0.0, 0.0, 0.0]), 160)),
                               np.tile([0.0, -1.0, -1.0, -1.0], 160), rtol=1e-6)
    x = jax.random.uniform(jax.random.PRNGKey(0), (3, 640), maxval=4.0)
    for model in ("mlp", "rqn"):
        raw, normed = make_network(model), make_network(model, obs_norm=True)
        p = raw.init(jax.random.PRNGKey(1), x[0])
        np.testing.assert_allclose(normed.apply(p, x), raw.apply(p, normalize_obs(x)), rtol=1e-6)
        assert not np.allclose(normed.apply(p, x), raw.apply(p, x))


def test_rqn_reads_frames_in_order():
    """Reversing the 40 frames changes the RQN's output (it is recurrent), not the shape."""
    rqn = make_network("rqn")
    x = jax.random.normal(jax.random.PRNGKey(0), (640,))
    p = rqn.init(jax.random.PRNGKey(1), x)
    rev = x.reshape(40, 16)[::-1].reshape(640)
    assert not np.allclose(rqn.apply(p, x), rqn.apply(p, rev))


def test_epsilon_schedule():
    cfg = TrainConfig()
    n = np.arange(0, 3000)
    got = np.asarray(exploration.epsilon(cfg, n))
    want = np.maximum(0.01, 0.5 * 0.95 ** (n // 20)).astype(np.float32)
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert got[0] == got[19] == np.float32(0.5) and got[20] == np.float32(0.475)
    assert got[-1] == np.float32(0.01)


def test_epsilon_greedy_rates():
    q = jnp.zeros((20000, 645)).at[:, 7].set(1.0)
    for eps in (0.0, 0.3, 1.0):
        a = np.asarray(exploration.epsilon_greedy(jax.random.PRNGKey(0), q, eps))
        greedy_share = np.mean(a == 7)
        assert abs(greedy_share - ((1 - eps) + eps / 645)) < 0.02
        assert a.min() >= 0 and a.max() < 645


def _transitions(n, key):
    """Transitions of random actions in the tiny environment, one from each of n conditions'
    first state. Eager steps: their physics is the observer's own compiled program, the
    one every eager step on this space runs (a jit of the vmapped reset and step compiled
    a program of its own, about 30 s)."""
    cfg = make_config("paper", **TINY)
    env = make_env(cfg)
    actions = np.asarray(exploration.random_actions(key, (n,)))
    rows = []
    for i, a in enumerate(actions):
        s = env.reset_to(i % env.n_conditions)
        s2 = env.step(s, int(a))
        rows.append(rb.Transitions(obs=s.obs, action=jnp.int32(a), reward=s2.reward,
                                   next_obs=s2.obs, done=s2.done))
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *rows)


def test_loss_falls_on_a_fixed_batch():
    """Adam on a batch of real transitions with the target frozen drives the TD loss down."""
    batch = _transitions(16, jax.random.PRNGKey(0))
    for model in ("mlp_target", "rqn"):
        cfg = make_config("paper", model=model, learning_rate=1e-3, **TINY)
        ts = learner.create_train_state(cfg, jax.random.PRNGKey(1), 160)
        step = jax.jit(lambda ts: learner.update(cfg, ts, batch))
        losses = []
        for _ in range(150):
            ts, loss = step(ts)
            losses.append(float(loss))
        assert losses[-1] < 0.2 * losses[0], (model, losses[0], losses[-1])


def test_td_target_terminal_and_double_q():
    """The TD target: no bootstrap when done; double Q picks a* with the online network."""
    cfg = make_config("paper", model="mlp_target", gamma=0.5)
    net = make_network("mlp")
    params = net.init(jax.random.PRNGKey(0), jnp.zeros(640))
    boot = net.init(jax.random.PRNGKey(1), jnp.zeros(640))
    obs = jax.random.normal(jax.random.PRNGKey(2), (2, 640))
    nxt = jax.random.normal(jax.random.PRNGKey(3), (2, 640))
    batch = rb.Transitions(obs=obs, action=jnp.array([3, 5]), reward=jnp.array([1.0, 2.0]),
                           next_obs=nxt, done=jnp.array([0.0, 1.0]))
    q = net.apply(params, obs)[jnp.arange(2), jnp.array([3, 5])]
    qb = net.apply(boot, nxt)
    want = np.mean((np.array([1.0 + 0.5 * qb[0].max(), 2.0]) - q) ** 2)
    np.testing.assert_allclose(learner.td_loss(cfg, params, boot, net.apply, batch), want, rtol=1e-5)
    cfg2 = dataclasses.replace(cfg, double_q=True)
    a_star = int(jnp.argmax(net.apply(params, nxt[0])))
    want2 = np.mean((np.array([1.0 + 0.5 * qb[0, a_star], 2.0]) - q) ** 2)
    np.testing.assert_allclose(learner.td_loss(cfg2, params, boot, net.apply, batch), want2, rtol=1e-5)


def test_replay_is_circular():
    buf = rb.init_replay(5, 2)
    for i in range(3):
        t = rb.Transitions(obs=jnp.full((3, 2), i, jnp.float32), action=jnp.arange(3) + 10 * i,
                           reward=jnp.zeros(3), next_obs=jnp.zeros((3, 2)), done=jnp.zeros(3))
        buf = rb.add(buf, t)
    assert int(buf.size) == 5 and int(buf.insert) == 4
    # slots: 0..2 <- step 0, 3,4,0 <- step 1, 1,2,3 <- step 2
    np.testing.assert_array_equal(buf.data.action, [12, 20, 21, 22, 11])
    s = rb.sample(buf, jax.random.PRNGKey(0), 1000)
    assert set(np.asarray(s.action).tolist()) == {11, 12, 20, 21, 22}


def test_plain_mlp_bootstraps_from_online_params():
    cfg = make_config("paper", model="mlp", **TINY)
    ts = learner.create_train_state(cfg, jax.random.PRNGKey(0), 160)
    ts = ts.replace(target_params=jax.tree.map(jnp.zeros_like, ts.params))
    assert learner.bootstrap_params(cfg, ts) is ts.params
    cfg_t = dataclasses.replace(cfg, model="mlp_target")
    assert learner.bootstrap_params(cfg_t, ts) is ts.target_params


@pytest.mark.slow
def test_chunk_records_and_counts():
    """A chunk of the parallel preset: records in completion order, steps and bits sane."""
    cfg = make_config("fast", n_envs=2, batch_size=4, replay_capacity=64, updates_per_step=2,
                      **dict(TINY, chunk_episodes=3))
    env = make_env(cfg)
    carry = training.init_carry(cfg, env, jax.random.PRNGKey(0))
    carry, rec = training.make_chunk_fn(cfg, env)(carry, jnp.int32(3))
    n = int(rec.n)
    assert 3 <= n <= 4 and int(carry.n_completed) == n
    steps = np.asarray(rec.steps[:n])
    assert np.all((steps >= 1) & (steps <= 24))
    bits = np.asarray(rec.target_bits[:n])
    # an episode ends at 24 actions or once 0.95 of the 2 bits are found
    assert np.all((steps == 24) | (bits >= 0.95 * 2.0 - 1e-6))
    assert int(carry.replay.size) == min(64, 2 * int(carry.n_steps))
    assert np.all(np.isnan(np.asarray(rec.target_bits[n:])))


def test_nearest_distance_to_the_controlled_puck():
    from agents.evaluation import nearest_distance

    pos = jnp.array([[[0.0, 0.0], [3.0, 0.0], [0.0, 1.0], [5.0, 4.0]]] * 3)
    d = np.asarray(nearest_distance(pos, jnp.array([1, 4, 0])))
    # puck 1's nearest is puck 3 (1 m); puck 4's is puck 2 (sqrt(4 + 16)); no puck: NaN
    np.testing.assert_allclose(d[:2], [1.0, np.sqrt(20.0)], rtol=1e-6)
    assert np.isnan(d[2])


def test_both_tasks_lower_to_one_chunk_and_one_play_program():
    """The task is an argument of the training chunk and of the evaluation program, not a
    constant, and so is where the TD target bootstraps from: a mass and a force run, and
    the plain MLP and MLP + target, lower to the same program text, so a later job loads
    what an earlier one compiled from JAX's persistent cache (experiments.reproduce)."""
    from agents import evaluation

    chunks, plays, keys = {}, {}, set()
    misses = training._chunk_fn.cache_info().misses
    for task, model in (("mass", "mlp_target"), ("force", "mlp_target"), ("mass", "mlp")):
        cfg = make_config("fast", task=task, model=model, n_envs=2, batch_size=4,
                          replay_capacity=64, **TINY)
        env = make_env(cfg)
        keys.add(id(env.program_key))
        carry = training.init_carry(cfg, env, jax.random.PRNGKey(0))
        chunks[task, model] = training.make_chunk_fn(cfg, env).lower(
            carry, np.int32(1)).as_text()
        test_env = make_env(cfg, "test")
        plays[task, model] = evaluation._play_fn(test_env, evaluation.random_policy().act).lower(
            None, jax.random.PRNGKey(0), jnp.arange(3, dtype=jnp.int32),
            test_env.target_index).as_text()
    assert len(set(chunks.values())) == 1
    # in one process the three runs share the jitted function itself (one trace and lowering)
    assert len(keys) == 1 and training._chunk_fn.cache_info().misses - misses <= 1
    assert plays["mass", "mlp_target"] == plays["force", "mlp_target"]
