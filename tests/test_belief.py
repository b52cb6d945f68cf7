"""The belief-aware observation and the belief agent (model "belief"), at tiny settings."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.dqn import learner, training
from agents.dqn import replay as rb
from agents.dqn.action_features import (N_FEATURES, N_NEAR_FEATURES, N_SENSE_FEATURES,
                                    action_features, n_features)
from agents.dqn.config import TrainConfig, make_config, make_env, training_env
from agents.dqn.networks import make_network
from experiments import evaluate, train
from experiments.runs import read_jsonl
from physim import belief_obs, observer as O
from physim.conditions import draw_conditions
from physim.actions import action_path, decode_action, eased_kind, encode_action
from physim.env import MAX_ACTIONS, PhysimEnv
from physim.hypotheses import FORCE_PAIRS

TINY = ["--model", "belief", "--hypotheses", "small:4x4", "--frames", "10",
        "--chunk-episodes", "2", "--n-envs", "2", "--set", "batch_size=8",
        "--set", "belief_width=32", "--no-progress"]


def _tiny_cfg(task="mass", **kw):
    return make_config("belief", task=task, hypotheses="small:4x4", n_frames=10, n_envs=2,
                       batch_size=8, belief_width=32, chunk_episodes=2, **kw)


@pytest.mark.parametrize("task", ["mass", "force"])
def test_belief_part_equals_posterior_summary(task):
    """obs = [frames | belief]: the frames equal the frames-only env's, and every belief block
    equals what the observer's posterior says, recomputed here by plain sums over hypotheses."""
    cfg = _tiny_cfg(task)
    env, plain = make_env(cfg), make_env(make_config("paper", task=task,
                                                     hypotheses="small:4x4", n_frames=10))
    assert env.observation == "frames+belief" and plain.observation == "frames"
    space = env.space
    m, f = space.n_masses, space.n_forces
    assert env.observation_size == plain.observation_size + belief_obs.belief_size(m, f)
    state, pstate = env.reset_to(3), plain.reset_to(3)
    for a in (7, 123, 644):
        state, pstate = env.step(state, a), plain.step(pstate, a)
    obs = np.asarray(state.obs)
    assert obs.shape == (env.observation_size,)
    np.testing.assert_array_equal(obs[:env.frames_size], np.asarray(pstate.obs))
    b = obs[env.frames_size:]

    summ = O.posterior_summary(state.info["belief"], m, f)
    post = np.asarray(summ["posterior"], np.float64).reshape(m, f)
    p_mass, p_force = post.sum(1), post.sum(0)
    h_mass, h_force = float(summ["mass_entropy"]), float(summ["force_entropy"])
    # per-puck / per-pair marginals by brute force over the hypotheses
    f_mass = np.zeros((4, 3))
    for i in range(m):
        for k in range(4):
            f_mass[k, int(space.masses[i, k]) - 1] += p_mass[i]
    f_force = np.zeros((6, 3))
    for j in range(f):
        for q, (u, v) in enumerate(FORCE_PAIRS):
            f_force[q, int(space.forces[j, u, v]) // 3 + 1] += p_force[j]
    clip = lambda p, n: np.minimum(p * n, belief_obs.MARGINAL_CLIP)  # noqa: E731
    if task == "mass":
        want = [clip(p_mass, m), clip(p_force, f), [h_mass / math.log2(m)],
                [h_force / math.log2(f)], f_mass.ravel(), f_force.ravel()]
    else:
        want = [clip(p_force, f), clip(p_mass, m), [h_force / math.log2(f)],
                [h_mass / math.log2(m)], f_force.ravel(), f_mass.ravel()]
    world = state.info["world"]
    pos, vel = np.asarray(world.pos), np.asarray(world.vel)
    cursor = np.asarray(state.info["cursor"])
    want += [[3 / MAX_ACTIONS], cursor / [3.0, 2.0] - 1.0,
             np.concatenate([pos / [3.0, 2.0] - 1.0, vel / 5.0], -1).ravel()]
    off = cursor[None] - pos
    want += [np.concatenate([off / [3.0, 2.0], np.linalg.norm(off, axis=-1)[:, None] / 3.0],
                            -1).ravel()]
    ent = lambda p: -np.sum(np.where(p > 0, p * np.log2(np.maximum(p, 1e-30)), 0), -1)  # noqa
    want += [ent(f_mass) / np.log2(3), ent(f_force) / np.log2(3)]
    want = np.concatenate([np.asarray(w, np.float64).ravel() for w in want])
    assert b.shape == want.shape
    np.testing.assert_allclose(b, want, atol=2e-5)
    # the marginals really moved away from the prior (the comparison is not vacuous)
    assert np.abs(p_mass - 1 / m).max() > 1e-3


def test_action_scorer_width_is_a_setting():
    """belief_action_hidden sets the width of the per-action scorer (the layers on
    W h + U phi(s, a)), and the network still scores one action as its row of all 645."""
    cfg = _tiny_cfg(belief_action_hidden=24)
    ts = learner.create_train_state(cfg, jax.random.PRNGKey(0), make_env(cfg).observation_size)
    widths = {leaf.shape[-1] for leaf in jax.tree_util.tree_leaves(ts.params) if leaf.ndim == 2}
    assert 24 in widths and 64 not in widths
    obs = jax.random.uniform(jax.random.PRNGKey(1), (3, make_env(cfg).observation_size))
    apply = jax.jit(ts.apply_fn)   # op by op the 645 actions' features take seconds
    q = apply(ts.params, obs)
    a = jnp.array([0, 300, 644])
    np.testing.assert_allclose(apply(ts.params, obs, a), q[jnp.arange(3), a], rtol=1e-5,
                               atol=1e-6)


def test_observation_errors():
    with pytest.raises(ValueError, match="unknown observation"):
        PhysimEnv("mass", observation="pixels")
    with pytest.raises(ValueError, match="belief_head"):
        make_config("belief", belief_head="attention")
    with pytest.raises(ValueError, match="belief_layers"):
        make_config("belief", belief_layers=0)
    with pytest.raises(ValueError, match="belief_action_hidden"):
        make_config("belief", belief_action_hidden=0)
    net = make_network("belief", n_frames=10)
    with pytest.raises(ValueError, match="frames\\+belief"):
        net.init(jax.random.PRNGKey(0), jnp.zeros((160,)))


def test_factored_head_adds_object_and_path_terms():
    """Q of action a = obj + 5 * kind moves with the per-object and per-path heads exactly as
    the flattening says: raising A_obj[2] raises every action with obj 2 by the same amount."""
    net = make_network("belief", n_frames=10, belief_hidden=(16,), belief_head="factored")
    obs = jax.random.normal(jax.random.PRNGKey(1), (200,))
    params = net.init(jax.random.PRNGKey(0), obs)
    names = sorted(params["params"])
    assert len(names) == 5  # trunk, value, joint, object, path heads
    q0 = net.apply(params, obs)
    obj_head = [n for n in names if params["params"][n]["bias"].shape == (5,)][0]
    bumped = jax.tree_util.tree_map(lambda x: x, params)
    bumped["params"][obj_head]["bias"] = params["params"][obj_head]["bias"].at[2].add(1.0)
    d = np.asarray(net.apply(bumped, obs) - q0)
    a = np.arange(645)
    np.testing.assert_allclose(d[a % 5 == 2], 1.0, atol=1e-5)
    np.testing.assert_allclose(d[a % 5 != 2], 0.0, atol=1e-5)


@pytest.mark.parametrize("head,table", [("plain", True), ("factored", True), ("actions", True),
                                        ("near", True), ("near", False), ("sense", False)])
def test_q_of_the_taken_action_equals_its_entry(head, table):
    """net(obs, action) (what the loss uses) is net(obs)[action], for a batch."""
    net = make_network("belief", n_frames=10, belief_hidden=(32,), belief_head=head,
                       belief_table=table)
    env = make_env(_tiny_cfg())
    obs = jax.vmap(env.reset_to)(jnp.arange(6)).obs
    params = jax.jit(net.init)(jax.random.PRNGKey(0), obs[0])
    actions = jnp.asarray([0, 1, 99, 300, 643, 644])
    apply = jax.jit(net.apply)
    q = apply(params, obs)
    assert q.shape == (6, 645)
    np.testing.assert_allclose(apply(params, obs, actions),
                               np.asarray(q)[np.arange(6), np.asarray(actions)], rtol=1e-5,
                               atol=1e-6)


def test_action_features_follow_the_geometry():
    """The features of a grab: its object one-hot, the pull from the path's last point to the
    grabbed puck, the distance from that point to every puck, all as the docstring says."""
    env = make_env(_tiny_cfg())
    state = env.step(env.reset_to(2), 17)           # the cursor has moved off the corner
    b = state.obs[env.frames_size:]
    phi = np.asarray(action_features(b, 10))
    assert phi.shape == (645, N_FEATURES)
    pos = np.asarray(state.info["world"].pos)
    cursor = np.asarray(state.info["cursor"])
    a = encode_action(eased_kind("bounce-out", 2), 3)  # grab puck 3 (index 2)
    _, path = decode_action(a, cursor, 10)
    end = np.asarray(path[-1])
    f = phi[a]
    np.testing.assert_array_equal(f[:5], np.eye(5)[3])
    np.testing.assert_allclose(f[13:15], end / [3, 2] - 1, atol=1e-5)
    np.testing.assert_allclose(f[18:21], [*((end - pos[2]) / [3, 2]),
                                          np.linalg.norm(end - pos[2]) / 3], atol=1e-5)
    np.testing.assert_allclose(f[21:25], np.linalg.norm(end[None] - pos, axis=-1) / 3,
                               atol=1e-5)
    # what is unknown about puck 3: its mass, and its pairs with pucks 1, 2, 4 (0 for itself)
    unknown = np.asarray(b[-10:])
    np.testing.assert_allclose(f[29], unknown[2], atol=1e-6)
    pairs = {(1, 0): 0, (2, 0): 1, (2, 1): 2, (3, 0): 3, (3, 1): 4, (3, 2): 5}
    np.testing.assert_allclose(f[30:34], [unknown[4 + pairs[(2, 0)]], unknown[4 + pairs[(2, 1)]],
                                          0.0, unknown[4 + pairs[(3, 2)]]], atol=1e-6)
    # no puck grabbed: the pull, puck-to-puck and unknown blocks are zero
    assert not np.any(phi[encode_action(eased_kind("bounce-out", 2), 0)][15:21])
    assert not np.any(phi[encode_action(eased_kind("bounce-out", 2), 0)][25:])


def test_proximity_features_follow_the_force_law():
    """The "near" head's block: the first 34 features are the plain ones; the closeness of the
    grabbed puck's path to each other puck is recomputed here from the docstring (the path from
    the puck through the cursor's points at 1/4 .. 1, the others coasting), zero for itself and
    for no grab, and the entropy-weighted block is that closeness times the pair's entropy."""
    env = make_env(_tiny_cfg())
    state = env.step(env.reset_to(2), 17)
    b = state.obs[env.frames_size:]
    phi = np.asarray(action_features(b, 10, proximity=True))
    assert phi.shape == (645, n_features(True)) == (645, N_FEATURES + N_NEAR_FEATURES)
    np.testing.assert_array_equal(phi[:, :N_FEATURES], np.asarray(action_features(b, 10)))
    pos = np.asarray(state.info["world"].pos, np.float64)
    vel = np.asarray(state.info["world"].vel, np.float64)
    cursor = np.asarray(state.info["cursor"])
    a = encode_action(eased_kind("cubic-in-out", 1), 2)  # grab puck 2 (index 1)
    p = np.array([0.25, 0.5, 0.75, 1.0])
    pts = np.concatenate([pos[1][None], np.asarray(action_path(a, cursor, p))])
    t = np.array([0.0, *p])[:, None, None] * (10 / 60.0)
    others = np.clip(pos[None] + vel[None] * t, 0.25, [5.75, 3.75])
    d = np.linalg.norm(pts[:, None] - others, axis=-1)              # [5, 4]
    close = np.sqrt(np.mean((0.5 / np.maximum(d, 0.5)) ** 2, axis=0))
    close[1] = 0.0
    f = phi[a, N_FEATURES:]
    np.testing.assert_allclose(f[:4], close, atol=1e-5)
    unknown = np.asarray(b[-6:])  # pair entropies (1,0), (2,0), (2,1), (3,0), (3,1), (3,2)
    h = np.array([unknown[0], 0.0, unknown[2], unknown[4]])         # pairs of puck index 1
    np.testing.assert_allclose(f[4:8], close * h, atol=1e-5)
    np.testing.assert_allclose(f[8], np.sum(close * h), atol=1e-5)
    assert np.sum(f[:4] > 0) == 3
    assert not np.any(phi[encode_action(eased_kind("cubic-in-out", 1), 0), N_FEATURES:])


def test_sensitivity_features_follow_the_likelihood():
    """The "sense" head's block, recomputed here by loops over pairs and the docstring's 8
    points: the grabbed puck on the cursor path with the path's velocity, the others
    coasting; per ordered pair the turn min(a tau / max(|v_j|, 0.2), pi) and the speed change
    a tau, weighed by the observer's scales. For a grab and for no grab."""
    env = make_env(_tiny_cfg())
    state = env.step(env.reset_to(1), 222)
    b = state.obs[env.frames_size:]
    phi = np.asarray(action_features(b, 10, proximity=True, sensitivity=True))
    assert phi.shape == (645, n_features(True, True)) == (
        645, N_FEATURES + N_NEAR_FEATURES + N_SENSE_FEATURES)
    np.testing.assert_array_equal(phi[:, :N_FEATURES + N_NEAR_FEATURES],
                                  np.asarray(action_features(b, 10, proximity=True)))
    pos = np.asarray(state.info["world"].pos, np.float64)
    vel = np.asarray(state.info["world"].vel, np.float64)
    cursor = np.asarray(state.info["cursor"], np.float64)
    h_pair = np.asarray(b[-6:], np.float64)  # FORCE_PAIRS order
    p = np.arange(1, 9) / 8
    dt = (10 / 60.0) / 8
    for a in (encode_action(eased_kind("quad-out", 2), 3), encode_action(eased_kind("quad-out", 2), 0)):
        k = a % 5 - 1
        x = np.clip(pos[None] + vel[None] * (p * 10 / 60.0)[:, None, None], 0.25, [5.75, 3.75])
        v = np.repeat(vel[None], 8, 0)
        if k >= 0:
            path = np.asarray(action_path(a, cursor, p), np.float64)
            x[:, k] = path
            v[:, k] = np.diff(np.concatenate([cursor[None], path]), axis=0) / dt
        s = np.zeros(len(FORCE_PAIRS))
        for q, (i, j) in enumerate(FORCE_PAIRS):
            for src, dst in ((i, j), (j, i)):
                dv = 6.0 / np.maximum(np.linalg.norm(x[:, src] - x[:, dst], axis=-1), 0.5) ** 2 * 0.1
                turn = np.minimum(dv / np.maximum(np.linalg.norm(v[:, dst], axis=-1), 0.2), np.pi)
                s[q] += np.mean(turn ** 2 / 0.6542066 + dv ** 2 / 0.2758276)
        f = phi[a, N_FEATURES + N_NEAR_FEATURES:]
        np.testing.assert_allclose(f[:6], np.log1p(s) / 4, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(f[6:12], np.log1p(s * h_pair) / 4, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(f[12], np.log1p(np.sum(s * h_pair)) / 4, rtol=1e-4)
    picked = jnp.asarray([[0, 222], [644, 17]])  # the learner's path: the asked actions only
    batch = jnp.stack([jnp.stack([b, b]), jnp.stack([b, b])])
    sub = np.asarray(action_features(batch, 10, True, True, picked))
    assert sub.shape == (2, 2, 1, phi.shape[1])
    np.testing.assert_allclose(sub[..., 0, :], phi[np.asarray(picked)], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="needs proximity"):
        action_features(b, 10, sensitivity=True)


def test_loss_falls_on_a_tiny_configuration():
    """Real transitions from the tiny belief environment: one training chunk of two
    episodes fills the replay buffer (the same compiled program as the CLI runs below);
    150 Adam steps from fresh parameters on those transitions bring the TD loss well below
    its start."""
    cfg = _tiny_cfg(learning_rate=1e-3)
    env = make_env(cfg)
    chunk = training.make_chunk_fn(cfg, env)
    carry, _ = chunk(training.init_carry(cfg, env, jax.random.PRNGKey(0)), jnp.int32(2))
    n = int(carry.replay.size)
    assert n >= 8
    batch = jax.tree_util.tree_map(lambda x: x[:n], carry.replay.data)
    assert float(jnp.std(batch.reward)) > 0.01
    ts = learner.create_train_state(cfg, jax.random.PRNGKey(1), env.observation_size)
    update = jax.jit(lambda ts: learner.update(cfg, ts, batch))
    losses = []
    for _ in range(150):
        ts, loss = update(ts)
        losses.append(float(loss))
    assert losses[-1] < 0.3 * losses[0], (losses[0], losses[-1])


def _train(out, *extra):
    assert train.main(TINY + ["--out", str(out), *extra]) == 0


def test_resume_equals_uninterrupted(tmp_path):
    _train(tmp_path / "a", "--episodes", "4", "--seed", "1")
    rows = read_jsonl(tmp_path / "a" / "metrics.jsonl")
    assert [r["episode"] for r in rows] == list(range(4))
    assert any(r["loss"] is not None for r in rows)
    cfg = json.loads((tmp_path / "a" / "config.json").read_text())
    assert cfg["model"] == "belief" and cfg["preset"] == "belief"
    d = tmp_path / "r"
    _train(d, "--episodes", "2", "--seed", "1")
    assert train.main(["--resume", "--seed", "1", "--episodes", "4", "--out", str(d),
                       "--no-progress"]) == 0
    assert (d / "metrics.jsonl").read_bytes() == (tmp_path / "a" / "metrics.jsonl").read_bytes()
    # the greedy belief policy plays the test games (evaluate restores the run as it is)
    assert evaluate.main(["--run", str(d), "--split", "test"]) == 0
    games = read_jsonl(d / "eval.jsonl")
    assert len(games) == 20 and all(1 <= g["done_step"] <= 24 for g in games)


def test_resume_to_more_episodes_keeps_the_overshoot(tmp_path):
    """With parallel episodes the last chunk can finish more episodes than --episodes asked
    for; they wait in metrics_pending.jsonl, and a resume to a larger --episodes logs them, so
    the log equals an uninterrupted run's (before, those episodes were lost). With seed 10 the
    two parallel episodes that end the run's 8th and 9th episodes end at the same step (a
    scan of seeds 0-10 under the gated preset; seed 5 did it under the near preset).
    (In this file, so that it shares the compiled program of the test above.)"""
    _train(tmp_path / "full", "--episodes", "10", "--seed", "10")
    d = tmp_path / "short"
    _train(d, "--episodes", "8", "--seed", "10")
    assert len(read_jsonl(d / "metrics.jsonl")) == 8
    assert [r["episode"] for r in read_jsonl(d / train.PENDING)] == [8]  # not vacuous
    assert train.main(["--resume", "--episodes", "10", "--seed", "10", "--out", str(d),
                       "--no-progress"]) == 0
    assert (d / "metrics.jsonl").read_bytes() == (tmp_path / "full" / "metrics.jsonl").read_bytes()
    assert not (d / train.PENDING).exists()


@pytest.mark.slow
def test_seeds_equal_single_seed_runs(tmp_path):
    """--seeds 2 (one vmapped program) gives each seed the run it has alone, to float
    tolerance: same conditions, episode lengths and bits, losses within 1e-4 relative."""
    _train(tmp_path / "s", "--episodes", "4", "--seed", "5", "--seeds", "2")
    for s in (5, 6):
        _train(tmp_path / f"one{s}", "--episodes", "4", "--seed", str(s))
        both = read_jsonl(tmp_path / "s" / f"seed_{s}" / "metrics.jsonl")
        alone = read_jsonl(tmp_path / f"one{s}" / "metrics.jsonl")
        assert len(both) == len(alone) == 4
        for x, y in zip(both, alone):
            key = ("condition", "steps", "seed")
            assert [x[k] for k in key] == [y[k] for k in key]
            assert x["target_bits"] == pytest.approx(y["target_bits"], abs=1e-5)
            if y["loss"] is None:
                assert x["loss"] is None
            else:
                assert x["loss"] == pytest.approx(y["loss"], rel=1e-4, abs=1e-7)


def test_without_the_table_an_action_is_scored_by_its_features_alone():
    """belief_table=False: no 645-wide layer; moving the cursor (which changes every
    action's features) changes the scores, and the table needs a features head."""
    net = make_network("belief", n_frames=10, belief_hidden=(32,), belief_head="near",
                       belief_table=False)
    env = make_env(_tiny_cfg())
    obs = env.reset_to(jnp.asarray(0)).obs
    params = net.init(jax.random.PRNGKey(0), obs)
    widths = [leaf.shape[-1] for leaf in jax.tree_util.tree_leaves(params)]
    assert 645 not in widths
    with_table = make_network("belief", n_frames=10, belief_hidden=(32,), belief_head="near")
    assert 645 in [leaf.shape[-1] for leaf in
                   jax.tree_util.tree_leaves(with_table.init(jax.random.PRNGKey(0), obs))]
    q = np.asarray(net.apply(params, obs))
    assert q.shape == (645,) and np.std(q) > 0
    with pytest.raises(ValueError, match="belief_table"):
        make_config("belief", belief_head="factored", belief_table=False)
    with pytest.raises(ValueError, match="per-action table"):
        make_network("belief", n_frames=10, belief_head="plain", belief_table=False).init(
            jax.random.PRNGKey(0), obs)


def test_first_action_usage_errors_exit_2_before_any_compile(tmp_path, capsys):
    from experiments.dev import first_action
    with pytest.raises(SystemExit) as e:
        first_action.main(["--run", str(tmp_path), "--actions", "8"])
    assert e.value.code == 2 and "--actions" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        first_action.main(["--run", str(tmp_path / "nothing")])
    assert e.value.code == 2 and "not a training run" in capsys.readouterr().err


@pytest.mark.slow
def test_first_action_scores_the_greedy_choice_with_the_planner(tmp_path, capsys):
    """experiments.dev.first_action on a tiny run: one row per condition and run, the pick is the
    argmax of the run's Q, gains are entropy drops (>= -1e-5, at most the 2 bits), the best of
    the 16 random actions is their max, and the summary pools the rows."""
    from experiments.dev import first_action
    _train(tmp_path / "a", "--episodes", "2", "--seed", "1")
    out = tmp_path / "first.jsonl"
    assert first_action.main(["--run", str(tmp_path / "a"), "--actions", "16", "--truths", "2",
                              "--out", str(out)]) == 0
    lines = read_jsonl(out)
    rows, summ = lines[:-1], lines[-1]
    assert len(rows) == 20 and summ["rows"] == 20 and summ["task"] == "mass"
    cfg, ts = evaluate.load_train_state(tmp_path / "a")
    env = make_env(cfg, "test")
    for r in rows:
        q = np.asarray(ts.apply_fn(ts.params, env.reset_to(r["condition"]).obs))
        assert r["pick"] == int(np.argmax(q))
        assert r["q_pick"] == pytest.approx(float(q.max()), rel=1e-5, abs=1e-6)
        assert -1e-5 <= r["gain_pick"] <= 2.0 + 1e-5
        # 16 random actions: the best of 16 is their max, at least their mean
        assert r["gain_mean"] <= r["gain_best16"] + 1e-6 and r["gain_best16"] == r["gain_max"]
        assert -1.0 <= r["spearman"] <= 1.0
    assert summ["gain_pick"] == pytest.approx(np.mean([r["gain_pick"] for r in rows]))
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rows"] == 20


def test_drawn_training_conditions_change_the_training_env_only():
    """train_conditions = N: the run trains on N drawn start states (same shapes, so its
    checkpoint restores either way) and is still evaluated on the reference splits."""
    plain, drawn = _tiny_cfg(), _tiny_cfg(train_conditions=100)
    env = training_env(drawn)
    assert env.n_conditions == 100 and training_env(plain) is make_env(plain, "train")
    assert make_env(drawn, "train").n_conditions == 60
    assert make_env(drawn, "test").n_conditions == 20
    assert env.observation_size == make_env(plain, "train").observation_size
    want = draw_conditions(100, env.space)
    np.testing.assert_array_equal(env.conditions.pos, want.pos)
    np.testing.assert_array_equal(env.conditions.masses, want.masses)
    assert TrainConfig.from_json(drawn.to_json()) == drawn
    with pytest.raises(ValueError, match=r"unknown TrainConfig fields \['bogus'\]"):
        TrainConfig.from_json(drawn.to_json()[:-1] + ', "bogus": 1}')
    with pytest.raises(ValueError, match="train_conditions must be an int >= 0"):
        _tiny_cfg(train_conditions=-1)


def _assert_per_remaining_bit(env, data):
    """data: Transitions of taken actions whose reward is per remaining bit: times the
    entropy left in obs (floored at 5% of the prior's) it is the drop to next obs."""
    space = env.space
    h, h_next = (np.asarray(belief_obs.target_entropy_bits(
        o[:, env.frames_size:], space.n_masses, space.n_forces, "force"), np.float64)
        for o in (data.obs, data.next_obs))
    floor = 0.05 * math.log2(space.n_forces)
    np.testing.assert_allclose(np.asarray(data.reward, np.float64) * np.maximum(h, floor),
                               h - h_next, atol=2e-5)
    assert np.any(np.abs(h - h_next) > 1e-2) and np.any(h < math.log2(space.n_forces) - 1e-2)
    return h_next


def test_rewards_per_remaining_bit_are_the_bits_over_the_entropy_left():
    """reward_scale="remaining": a transition's reward (the drop of the target entropy, read
    here from its obs and next obs) divided by the entropy its state had left; refused where
    it would change the greedy policy."""
    env = make_env(_tiny_cfg("force", reward_scale="remaining"))
    states = [env.reset_to(4)]
    for a in (300, 17, 544):
        states.append(env.step(states[-1], a))
    trans = rb.Transitions(obs=jnp.stack([s.obs for s in states[:-1]]),
                           action=jnp.asarray([300, 17, 544], jnp.int32),
                           reward=jnp.stack([s.reward for s in states[1:]]),
                           next_obs=jnp.stack([s.obs for s in states[1:]]),
                           done=jnp.zeros((3,), jnp.float32))
    scaled = training._per_remaining_bit(env, trans)
    np.testing.assert_array_equal(scaled.obs, trans.obs)
    h_next = _assert_per_remaining_bit(env, scaled)
    # the entry read back is the observer's entropy of the force marginal
    summ = O.posterior_summary(states[-1].info["belief"], env.space.n_masses,
                               env.space.n_forces)
    np.testing.assert_allclose(h_next[-1], summ["force_entropy"], rtol=1e-5)
    with pytest.raises(ValueError, match="reward_scale"):
        make_config("fast", reward_scale="remaining")             # gamma 0.5, the frames
    with pytest.raises(ValueError, match="reward_scale"):
        make_config("belief", reward_scale="remaining", gamma=0.5)
    with pytest.raises(ValueError, match="reward_scale"):
        make_config("belief", reward_scale="nats")


@pytest.mark.slow  # minutes: the compile of one training step
def test_the_training_step_stores_rewards_per_remaining_bit():
    cfg = _tiny_cfg("force", reward_scale="remaining")
    env = make_env(cfg)
    step = jax.jit(lambda c: training.env_step(cfg, env, c, training._empty_records(cfg),
                                               jnp.int32(0))[0])
    carry = training.init_carry(cfg, env, jax.random.PRNGKey(3))
    for _ in range(3):  # fewer rows than a batch: no update yet
        carry = step(carry)
    assert int(carry.replay.size) == 6
    _assert_per_remaining_bit(env, jax.tree.map(lambda a: a[:6], carry.replay.data))
