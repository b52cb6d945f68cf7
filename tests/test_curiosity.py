"""The curiosity agents (agents.curiosity): the predictor learns real dynamics, learning
progress is 0 where nothing is revealed, the rewards match a plain-numpy recomputation, the
training CLI resumes exactly, and bad settings fail before anything is compiled."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.curiosity import predictor as P
from agents.curiosity import rewards as R
from agents.curiosity.config import CuriosityConfig
from agents.curiosity.episodes import random_episodes
from agents.curiosity.play import check_policy
from agents.curiosity.windows import (Windows, action_windows, add_action, empty_episode)
from experiments import train
from physim.actions import decode_action

CFG = CuriosityConfig(n_frames=20, resync_frames=10, hidden=16)
TINY = ["--reward", "learning_progress", "--hypotheses", "small:4x4", "--frames", "20",
        "--n-envs", "2", "--chunk-episodes", "2", "--no-progress", "--checkpoint-every", "0",
        "--set", "episode_actions=3", "--set", "replay_capacity=64", "--set", "batch_size=8",
        "--set", "updates_per_step=1", "--set", "episode_replay=4", "--set",
        "predictor_batch=2", "--set", "hidden=8"]


def real_episodes(n_episodes: int, n_actions: int, seed: int, cfg=CFG):
    return random_episodes(cfg, n_episodes, n_actions, seed)


@pytest.fixture(scope="module")
def trained():
    """A predictor trained on 24 episodes of 4 actions, and 8 other episodes held out."""
    w, _ = real_episodes(32, 4, seed=0)
    train_w = jax.tree.map(lambda a: a[:24], w)
    held = jax.tree.map(lambda a: a[24:], w)
    valid = jnp.ones((24, 4), bool)
    ts = P.create_predictor(CFG, jax.random.PRNGKey(0))
    net = P.net_of(CFG)
    loss = jax.jit(lambda p, w: P.sequential_loss(CFG, net, p, w, jnp.ones(w.held.shape[:2],
                                                                         bool)))
    before = float(loss(ts.params, held))
    step = jax.jit(lambda ts, w, v: P.predictor_update(CFG, ts, w, v))
    for _ in range(150):
        ts, _ = step(ts, train_w, valid)
    return ts, held, before, float(loss(ts.params, held))


def test_predictor_loss_falls_on_real_transitions(trained):
    """Trained on some episodes of the real world, the predictor predicts others better than
    at its start (coasting pucks): the loss of each action's windows given the episode's
    earlier actions falls."""
    _, _, before, after = trained
    assert np.isfinite(before) and after < 0.7 * before, (before, after)


def test_learning_progress_is_zero_where_nothing_is_revealed(trained):
    """An action whose windows carry no evidence about the latent (G = 0) leaves the
    posterior where it was: learning progress exactly 0, whatever its residual; and after
    real actions, an action that reveals nothing (pucks at rest far apart, nothing held, no
    force between them) has learning progress near 0, far below the real actions'."""
    rng = np.random.default_rng(1)
    n, w, d = 8, CFG.n_windows, CFG.latent_size
    r_old = jnp.asarray(rng.normal(size=(n, 16)), jnp.float32)
    g_old = jnp.asarray(rng.normal(size=(n, 16, d)), jnp.float32)
    m_old = jnp.asarray(rng.random(n) < 0.7)
    out = R.episode_rewards(CFG, r_old, g_old, m_old,
                            jnp.asarray(rng.normal(size=(w, 16)), jnp.float32),
                            jnp.zeros((w, 16, d), jnp.float32))
    assert float(out["learning_progress"]) == 0.0
    assert float(out["prediction_error"]) > 0.0

    ts, held, _, _ = trained
    ep = empty_episode(6, w)
    progress = []
    for k in range(3):  # three real actions of a held-out episode
        new = jax.tree.map(lambda a: a[0, k], held)
        progress.append(float(R.step_rewards(CFG, ts.params, ep, new)["learning_progress"]))
        ep = add_action(ep, new)
    rest = jnp.asarray([[0.5, 0.5, 0.0, 0.0], [5.5, 0.5, 0.0, 0.0], [0.5, 3.5, 0.0, 0.0],
                        [5.5, 3.5, 0.0, 0.0]], jnp.float32)
    still = Windows(start=jnp.broadcast_to(rest, (w, 4, 4)), end=jnp.broadcast_to(rest, (w, 4, 4)),
                    cursor=jnp.broadcast_to(jnp.asarray([3.0, 2.0]), (w, 3, 2)),
                    held=jnp.zeros((w,), jnp.int32))
    null = float(R.step_rewards(CFG, ts.params, ep, still)["learning_progress"])
    assert min(progress) > 0
    assert abs(null) < 0.05 * np.mean(progress), (null, progress)


def _np_windows(last, frames, cursor, path, obj, wf):
    """action_windows in numpy."""
    def states(f):
        return np.stack([f[..., 2], f[..., 3], f[..., 0] * np.cos(f[..., 1]),
                         f[..., 0] * np.sin(f[..., 1])], -1)
    s = states(np.concatenate([last[None], frames]))
    track = np.concatenate([cursor[None], path])
    first = np.arange(frames.shape[0] // wf) * wf
    return (s[first], s[first + wf], np.stack([track[first], track[first + wf // 2],
                                               track[first + wf]], 1),
            np.full(first.shape, obj))


def _np_targets(start, end, tau):
    dpos = (end[..., :2] - start[..., :2] - start[..., 2:] * tau) / P.POS_SCALE
    dvel = (end[..., 2:] - start[..., 2:]) / P.VEL_SCALE
    return np.concatenate([dpos, dvel], -1).reshape(start.shape[:-2] + (16,))


def test_rewards_match_a_numpy_recomputation(trained):
    """Three real actions of one episode: windows, targets, the posterior before and after
    each action and both rewards, recomputed in numpy (the network's b and G taken from it,
    evaluated on the numpy-built windows), agree with agents.curiosity.rewards."""
    ts, _, _, _ = trained
    _, steps = real_episodes(1, 3, seed=5)
    cfg = CFG
    net = P.net_of(cfg)
    tau = cfg.window_frames / 60.0
    lam, s2 = cfg.prior_precision, cfg.noise_var
    ep = empty_episode(4, cfg.n_windows)
    r_all, g_all = [], []
    for last, frames, cursor, a in steps:
        last, frames, cursor, a = last[0], frames[0], cursor[0], a[0]
        out, ep = R.observe(cfg, ts.params, ep, last, frames, cursor, a)
        obj, path = decode_action(a, cursor, cfg.n_frames)
        st, en, cu, he = _np_windows(np.asarray(last), np.asarray(frames), np.asarray(cursor),
                                     np.asarray(path), int(obj), cfg.window_frames)
        b, g = net.apply(ts.params, Windows(start=jnp.asarray(st), end=jnp.asarray(en),
                                            cursor=jnp.asarray(cu), held=jnp.asarray(he)))
        r = _np_targets(st, en, tau) - np.asarray(b, np.float64)
        g = np.asarray(g, np.float64)
        old_r = np.concatenate(r_all) if r_all else np.zeros((0, 16))
        old_g = np.concatenate(g_all) if g_all else np.zeros((0, 16, cfg.latent_size))

        def post(rs, gs):
            p = lam * np.eye(cfg.latent_size) + np.einsum("nod,noe->de", gs, gs) / s2
            return np.linalg.solve(p, np.einsum("nod,no->d", gs, rs) / s2), p

        z0, _ = post(old_r, old_g)
        z1, p1 = post(np.concatenate([old_r, r]), np.concatenate([old_g, g]))
        loss = lambda rs, gs, z: np.mean((rs - gs @ z) ** 2, -1)  # noqa: E731
        pe = np.mean(loss(r, g, z0))
        lp = (np.sum(loss(old_r, old_g, z0) - loss(old_r, old_g, z1))
              + np.sum(loss(r, g, z0) - loss(r, g, z1))) / cfg.n_windows
        np.testing.assert_allclose(float(out["prediction_error"]), pe, rtol=2e-4, atol=1e-6)
        np.testing.assert_allclose(float(out["learning_progress"]), lp, rtol=2e-3, atol=1e-5)
        np.testing.assert_allclose(np.asarray(out["mean"]), z1, rtol=2e-3, atol=1e-5)
        feats = np.asarray(R.agent_features(cfg, out["mean"], out["precision"], path[-1], 1))
        np.testing.assert_allclose(feats[cfg.latent_size:2 * cfg.latent_size],
                                   np.log(np.diag(np.linalg.inv(p1)) * lam), rtol=1e-3,
                                   atol=1e-5)
        r_all.append(r)
        g_all.append(g)
    assert lp > 0 and pe > 0


def test_resume_is_exact(tmp_path):
    """A curiosity run stopped after 2 episodes and resumed to 6 writes the same metrics, byte
    for byte, as the uninterrupted run (the same seed gives the same run), with the
    intrinsic reward and the predictor's loss in every row and no observer bits."""
    full, part = tmp_path / "full", tmp_path / "part"
    assert train.main(TINY + ["--episodes", "6", "--out", str(full)]) == 0
    assert train.main(TINY + ["--episodes", "2", "--out", str(part)]) == 0
    assert train.main(["--resume", "--episodes", "6", "--out", str(part), "--no-progress"]) == 0
    text = (full / "metrics.jsonl").read_text()
    assert (part / "metrics.jsonl").read_text() == text
    rows = [json.loads(line) for line in text.splitlines()]
    assert len(rows) == 6 and all(r["target_bits"] is None and r["steps"] == 3 for r in rows)
    assert all(np.isfinite(r["intrinsic"]) for r in rows)
    assert json.loads((full / "config.json").read_text())["kind"] == "curiosity"


@pytest.mark.parametrize("bad, message", [
    (dict(reward="surprise"), "unknown reward"),
    (dict(episode_actions=25), "at most 24"),
    (dict(noise_var=0.0), "noise_var"),
    (dict(n_frames=25), "multiple of resync_frames"),
])
def test_bad_config_fails_at_once(bad, message):
    with pytest.raises(ValueError, match=message):
        CuriosityConfig(**bad)


def test_cli_usage_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        train.main(["--reward", "learning_progress", "--model", "mlp", "--out", str(tmp_path)])
    assert e.value.code == 2 and "--reward" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        train.main(["--reward", "prediction_error", "--set", "hidden=x", "--out",
                    str(tmp_path)])
    assert e.value.code == 2
    with pytest.raises(ValueError, match="proposals"):
        check_policy("preplay", 0)


def test_config_round_trips():
    cfg = dataclasses.replace(CFG, reward="prediction_error", seed=4)
    assert CuriosityConfig.from_json(cfg.to_json()) == cfg
    with pytest.raises(ValueError, match="curiosity"):
        CuriosityConfig.from_json(json.dumps({"task": "mass"}))
