"""The belief-aware observation and the belief agent (model "belief"), at tiny settings."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.dqn import learner, training
from agents.dqn.config import make_config, make_env
from agents.dqn.networks import make_network
from experiments import evaluate, train
from experiments.runs import read_jsonl
from physim import belief_obs, observer as O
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
    # belief_obs's layout names those blocks
    at = belief_obs.belief_layout(m, f)
    assert at.stop == b.size and belief_obs.layout_of_size(b.size).stop == b.size
    h_target = h_mass / math.log2(m) if task == "mass" else h_force / math.log2(f)
    np.testing.assert_allclose(b[at.entropies][0], h_target, atol=2e-5)
    np.testing.assert_allclose(b[at.actions_taken], [3 / MAX_ACTIONS], atol=2e-5)
    np.testing.assert_allclose(b[at.cursor], cursor / [3.0, 2.0] - 1.0, atol=2e-5)
    np.testing.assert_allclose(b[at.pucks].reshape(4, 4)[:, 2:], vel / 5.0, atol=2e-5)
    np.testing.assert_allclose(b[at.unknown_mass], ent(f_mass) / np.log2(3), atol=2e-5)
    np.testing.assert_allclose(b[at.unknown_force], ent(f_force) / np.log2(3), atol=2e-5)


def test_action_scorer_width_is_a_setting():
    """belief_action_hidden sets the width of the per-puck and per-pair scorers, and the
    network still scores one action as its row of all 645."""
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
    with pytest.raises(ValueError, match="belief_layers"):
        make_config("belief", belief_layers=0)
    with pytest.raises(ValueError, match="belief_action_hidden"):
        make_config("belief", belief_action_hidden=0)
    net = make_network("belief", n_frames=10)
    with pytest.raises(ValueError, match="frames\\+belief"):
        net.init(jax.random.PRNGKey(0), jnp.zeros((160,)))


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
