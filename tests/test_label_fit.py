"""The offline label probe (experiments/label_fit.py) and the replay layout it reads
(agents.dqn.training.labelled_groups)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from agents.dqn import replay as rb
from agents.dqn import training
from agents.dqn.config import make_config, make_env
from experiments import label_fit
from physim.actions import N_ACTIONS, N_OBJECTS

E, M, D = 2, 3, 5


def _step_rows(step: int) -> rb.Transitions:
    """One environment step as the training loop adds it: E taken rows, then E x M labelled
    ones; a labelled row's obs holds (step, env), its action and reward (env, j)."""
    obs = [np.full(D, -1.0)] * E  # the taken rows
    act, rew = [99] * E, [-1.0] * E
    for e in range(E):
        for j in range(M):
            obs.append(np.full(D, step * 10.0 + e))
            act.append(e * M + j)
            rew.append(step + 0.1 * (e * M + j))
    obs = jnp.asarray(np.stack(obs), jnp.float32)
    return rb.Transitions(obs=obs, action=jnp.asarray(act, jnp.int32),
                          reward=jnp.asarray(rew, jnp.float32), next_obs=obs,
                          done=jnp.asarray([0.0] * E + [1.0] * (E * M), jnp.float32))


@pytest.mark.parametrize("n_steps", [2, 6])  # 6 steps of 8 rows wrap a buffer of 20
def test_labelled_groups_read_back_the_whole_steps_in_the_buffer(n_steps):
    cfg = make_config("belief", n_envs=E, label_actions=M, replay_capacity=20, batch_size=4)
    buf = rb.init_replay(20, D)
    for s in range(n_steps):
        buf = rb.add(buf, _step_rows(s))
    obs, act, lab = training.labelled_groups(cfg, buf)
    kept = range(n_steps) if n_steps * E * (1 + M) <= 20 else range(n_steps - 20 // 8, n_steps)
    want_obs = [s * 10.0 + e for s in kept for e in range(E)]
    np.testing.assert_array_equal(obs, np.repeat(np.asarray(want_obs, np.float32)[:, None], D, 1))
    np.testing.assert_array_equal(act, np.tile(np.arange(E * M).reshape(E, M), (len(kept), 1)))
    np.testing.assert_allclose(lab, [[s + 0.1 * (e * M + j) for j in range(M)]
                                     for s in kept for e in range(E)], rtol=1e-6)
    with pytest.raises(ValueError, match="label_actions"):
        training.labelled_groups(make_config("belief", n_envs=E), buf)


def test_rank_agreement():
    y = np.array([[0.0, 1.0, 2.0], [3.0, 3.0, 3.0], [1.0, 0.0, 2.0]])
    assert label_fit.rank_agreement(y, y) == pytest.approx(1.0)  # the constant row left out
    assert label_fit.rank_agreement(-y, y) == pytest.approx(-1.0)
    assert np.isnan(label_fit.rank_agreement(y[1:2], y[1:2]))


def test_top_regret_and_the_pull_score():
    """The regret is the best label minus that of the largest q; the pull score is the
    grabbed puck's mass entropy times the cursor's distance from it, 0 for no grab."""
    y = np.array([[0.0, 1.0, 2.0], [3.0, 1.0, 0.0]])
    assert label_fit.top_regret(y, y) == 0.0
    assert label_fit.top_regret(-y, y) == pytest.approx(2.5)
    cfg = make_config("belief", task="mass", hypotheses="small:4x4", n_frames=10)
    env = make_env(cfg, "train")
    state = env.step(env.reset_to(0), 123)
    obs = np.asarray(state.obs)[None]
    grab = [5 * 7 + 1, 5 * 7 + 4, 5 * 7]  # pucks 1 and 4, then no grab
    score = label_fit.pull_score(obs, np.asarray([grab]), env.frames_size, 10)
    b = obs[0, env.frames_size:]
    pos = np.asarray(state.info["world"].pos)
    cursor = np.asarray(state.info["cursor"])
    h_mass = b[-10:-6]
    want = [h_mass[k] * np.linalg.norm(cursor - pos[k]) / 3 for k in (0, 3)] + [0.0]
    np.testing.assert_allclose(score[0], want, rtol=1e-5, atol=1e-6)
    assert want[0] > 0


@pytest.mark.parametrize("loss", label_fit.LOSSES)
def test_a_fresh_network_learns_an_order_that_carries_to_held_out_states(loss):
    """Labels that follow the grabbed puck (an action feature) plus a state's own offset:
    fitted on 48 states, the order holds on 16 others. The `near` head with its table: the
    gated preset's terms vanish for the half of these random states' factors whose entropy
    feature is <= 0."""
    cfg = make_config("belief", task="mass", hypotheses="small:4x4", n_frames=10,
                      belief_width=32, belief_head="near", belief_table=True)
    size = make_env(cfg, "train").observation_size
    rng = np.random.default_rng(0)
    n, k = 64, 8
    obs = rng.uniform(-1.0, 1.0, (n, size)).astype(np.float32)
    actions = rng.integers(0, N_ACTIONS, (n, k)).astype(np.int32)
    labels = (actions % N_OBJECTS + 3.0 * obs[:, :1]).astype(np.float32)
    rows = label_fit.fit(cfg, size, obs, actions, labels, np.arange(16, n), np.arange(16),
                         slice(0, k), steps=300, loss=loss)
    assert [r["step"] for r in rows] == [50, 100, 150, 200, 250, 300]
    assert rows[-1]["held_out"] > 0.8 and rows[-1]["fitted"] > 0.8
    with pytest.raises(ValueError, match="loss"):
        label_fit.fit(cfg, size, obs, actions, labels, np.arange(16, n), np.arange(16),
                      slice(0, k), steps=1, loss="hinge")


def test_bad_arguments_are_refused_before_anything_runs(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(make_config("belief", label_actions=2).to_json())
    for argv, msg in ((["--run", str(tmp_path)], "no config.json"),
                      (["--run", str(run), "--holdout", "1.5"], "--holdout"),
                      (["--run", str(run), "--steps", "0"], "--steps"),
                      (["--run", str(run), "--set", "nonsense=1"], "TrainConfig field"),
                      (["--run", str(run)], "holds no checkpoint")):
        with pytest.raises(SystemExit):
            label_fit.main(argv)
        assert msg in capsys.readouterr().err
