"""The per-puck and per-pair features the belief network scores, recomputed by loops over
pucks and pairs, and the network's sums over factors."""

import jax
import jax.numpy as jnp
import numpy as np

from agents.dqn.config import make_config, make_env
from agents.dqn.factor_features import N_PAIR_FEATURES, N_PUCK_FEATURES, factor_features
from agents.dqn.networks import FactorScorer, make_network
from physim.actions import action_path, eased_kind, encode_action
from physim.hypotheses import FORCE_PAIRS

# jitted: op by op, the 645 actions' rollouts take seconds per call (the tests' cost)
_factors = jax.jit(factor_features, static_argnums=1)


def _state():
    cfg = make_config("belief", task="force", hypotheses="small:4x4", n_frames=10, n_envs=2,
                      batch_size=8, belief_width=32, chunk_episodes=2)
    env = make_env(cfg)
    state = env.step(env.step(env.reset_to(1), 222), 48)
    return env, state, state.obs[env.frames_size:]


def test_factor_features_follow_the_docstring():
    """For a grab and for no grab: the 8 points of the grabbed puck on the cursor path and the
    others coasting, then per puck and per pair the features in the docstring's order, with
    the sensitivity S_q of agents.dqn.action_rollout recomputed from its formula."""
    env, state, b = _state()
    pucks, pairs = (np.asarray(x) for x in _factors(b, 10))
    assert pucks.shape == (645, 4, N_PUCK_FEATURES) and pairs.shape == (645, 6, N_PAIR_FEATURES)
    pos = np.asarray(state.info["world"].pos, np.float64)
    vel = np.asarray(state.info["world"].vel, np.float64)
    cursor = np.asarray(state.info["cursor"], np.float64)
    h_mass, h_pair = np.asarray(b[-10:-6], np.float64), np.asarray(b[-6:], np.float64)
    p = np.arange(1, 9) / 8
    dt = (10 / 60.0) / 8
    for a in (encode_action(eased_kind("quad-out", 2), 3), encode_action(eased_kind("linear", 1), 0)):
        k = a % 5 - 1
        x = np.clip(pos[None] + vel[None] * (p * 10 / 60.0)[:, None, None], 0.25, [5.75, 3.75])
        v = np.repeat(vel[None], 8, 0)
        path = np.asarray(action_path(a, cursor, p), np.float64)
        if k >= 0:
            x[:, k] = path
            v[:, k] = np.diff(np.concatenate([cursor[None], path]), axis=0) / dt
        speed = np.linalg.norm(v, axis=-1)                                  # [8, 4]
        d = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1)             # [8, 4, 4]
        close = np.sqrt(np.mean((0.5 / np.maximum(d, 0.5)) ** 2, axis=0))
        # what the likelihood would see of each ordered pair's force (i on j), per point
        dv = 6.0 / np.maximum(d, 0.5) ** 2 * 0.1                            # [8, 4, 4]
        turn = np.minimum(dv / np.maximum(speed[:, None, :], 0.2), np.pi)
        e = turn ** 2 / 0.6542066 + dv ** 2 / 0.2758276
        s_q = [np.mean(e[:, i, j] + e[:, j, i]) for i, j in FORCE_PAIRS]
        for q, (i, j) in enumerate(FORCE_PAIRS):
            dq = d[:, i, j]
            want = [h_pair[q], np.log1p(s_q[q]) / 4, h_pair[q] * np.log1p(s_q[q]) / 4,
                    close[i, j], dq.min() / 3, dq.mean() / 3, np.mean(dq < 0.55),
                    float(k in (i, j)), np.mean(np.minimum(speed[:, i], speed[:, j])) / 5,
                    (h_mass[i] + h_mass[j]) / 2]
            np.testing.assert_allclose(pairs[a, q], want, rtol=1e-4, atol=1e-5)
        for m in range(4):
            others = [o for o in range(4) if o != m]
            grab = float(m == k)
            pair_s = sum(s_q[q] for q, pr in enumerate(FORCE_PAIRS) if m in pr)
            want = [h_mass[m], grab, grab * np.linalg.norm(cursor - pos[m]) / 3,
                    grab * np.linalg.norm(path[-1] - pos[m]) / 3,
                    speed[:, m].mean() / 5, speed[:, m].max() / 5,
                    sum(h_pair[q] for q, pr in enumerate(FORCE_PAIRS) if m in pr) / 3,
                    close[m, others].sum() / 3, np.log1p(pair_s) / 4,
                    np.mean(np.any(d[:, m, others] < 0.55, axis=-1))]
            np.testing.assert_allclose(pucks[a, m], want, rtol=1e-4, atol=1e-5)
    picked = jnp.asarray([[0, 222], [644, 17]])  # the learner's path: the asked actions only
    batch = jnp.stack([jnp.stack([b, b]), jnp.stack([b, b])])
    sub_k, sub_q = (np.asarray(x) for x in _factors(batch, 10, picked))
    assert sub_k.shape == (2, 2, 1, 4, N_PUCK_FEATURES)
    np.testing.assert_allclose(sub_k[..., 0, :, :], pucks[np.asarray(picked)], rtol=1e-5,
                               atol=1e-6)
    np.testing.assert_allclose(sub_q[..., 0, :, :], pairs[np.asarray(picked)], rtol=1e-5,
                               atol=1e-6)


def test_the_network_sums_one_scorer_over_the_pucks_and_one_over_the_pairs():
    """The belief network adds one MLP per kind of factor shared by all its members:
    relabelling the pucks permutes the per-factor terms and leaves their sum alone, and
    net(obs, action) equals net(obs)[action]."""
    env, state, b = _state()
    net = make_network("belief", n_frames=10, belief_hidden=(32,))
    obs = jnp.stack([state.obs, env.reset_to(0).obs])
    params = jax.jit(net.init)(jax.random.PRNGKey(0), obs[0])
    assert {"puck_scorer", "pair_scorer"} <= set(params["params"])
    apply = jax.jit(net.apply)
    q = np.asarray(apply(params, obs))
    actions = jnp.asarray([3, 640])
    np.testing.assert_allclose(apply(params, obs, actions), q[[0, 1], [3, 640]],
                               rtol=1e-5, atol=1e-6)
    # one scorer alone: a sum over the factor axis of one shared MLP, so the order of the
    # factors does not matter but every factor's features do
    pk, pq = _factors(b, 10)
    for f in (pk, pq):
        scorer = FactorScorer(16)
        x = jnp.linspace(-1.0, 1.0, 32)
        sp = scorer.init(jax.random.PRNGKey(1), x, f)
        t = np.asarray(scorer.apply(sp, x, f))
        assert t.shape == (645,) and np.std(t) > 0
        np.testing.assert_allclose(scorer.apply(sp, x, f[:, ::-1]), t, rtol=1e-5, atol=1e-5)
        each = [np.asarray(scorer.apply(sp, x, f[:, n:n + 1])) for n in range(f.shape[1])]
        np.testing.assert_allclose(np.sum(each, 0), t, rtol=1e-4, atol=1e-5)
        bumped = f.at[:, 0, 0].add(1.0)
        assert np.max(np.abs(np.asarray(scorer.apply(sp, x, bumped)) - t)) > 1e-4


def test_a_gated_factor_adds_nothing_once_it_is_known():
    """FactorScorer(gate=True) (the belief network's): each factor's term is >= 0 and scales
    with its entropy (the first feature), so a known factor adds 0; the network is V plus the
    two sums."""
    env, state, b = _state()
    _, pq = _factors(b, 10)
    scorer = FactorScorer(16, gate=True)
    x = jnp.linspace(-1.0, 1.0, 32)
    sp = scorer.init(jax.random.PRNGKey(2), x, pq)
    each = np.stack([np.asarray(scorer.apply(sp, x, pq[:, n:n + 1])) for n in range(6)], -1)
    assert np.all(each >= 0) and np.all(each[:, np.asarray(pq[0, :, 0]) > 0.05].max(0) > 0)
    known = pq.at[:, 2, 0].set(0.0)
    np.testing.assert_allclose(scorer.apply(sp, x, known[:, 2:3]), 0.0, atol=1e-7)
    net = make_network("belief", n_frames=10, belief_hidden=(32,))
    params = jax.jit(net.init)(jax.random.PRNGKey(0), state.obs)
    assert set(params["params"]) == {"Dense_0", "Dense_1", "puck_scorer", "pair_scorer"}
    apply = jax.jit(net.apply)
    q = np.asarray(apply(params, state.obs))
    np.testing.assert_allclose(apply(params, state.obs, jnp.asarray(17)), q[17], rtol=1e-5)
