"""experiments.render: drawing on synthetic numpy data (no compiled program), the writers, the
command line at tiny settings (4 x 4 hypotheses, 10 frames per action: one compile for the
gif and the mp4 together) and its usage errors."""

import json

import imageio.v2 as imageio_v2
import imageio.v3 as iio
import numpy as np
import pytest

from experiments import render
from physim.actions import encode_action

DPI = 40  # small frames keep the tests quick
pytestmark = pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # ffmpeg readers
TINY = ["--hypotheses", "small:4x4", "--frames", "10", "--dpi", str(DPI), "--every", "5"]


def synthetic_game(n_actions=3, n_frames=8, m=5, f=6, done=True) -> render.Game:
    """A made-up game: pucks drifting, a cursor path, marginals sharpening on the truth."""
    rng = np.random.default_rng(0)
    start = np.array([[1.0, 1.0], [2.0, 3.0], [4.0, 1.0], [5.0, 3.0]])
    steps = rng.normal(0, 0.05, ((n_actions + 1) * n_frames, 4, 2))
    pos = (start + np.cumsum(steps, 0)).reshape(n_actions + 1, n_frames, 4, 2)
    cursor = 2.0 + np.cumsum(rng.normal(0, 0.1, (n_actions + 1, n_frames, 2)), 1)
    cursor[0] = np.nan
    sharp = np.linspace(0, 3, n_actions + 1)[:, None]
    mass = np.exp(sharp * (np.arange(m) == 2)); mass /= mass.sum(1, keepdims=True)
    force = np.exp(sharp * (np.arange(f) == 4)); force /= force.sum(1, keepdims=True)
    ent = lambda p: -(p * np.log2(p)).sum(1)
    forces = np.zeros((4, 4))
    forces[0, 1] = forces[1, 0] = 3.0
    forces[2, 3] = forces[3, 2] = -3.0
    return render.Game(
        task="mass", split="test", condition=0, policy="synthetic", pos=pos, cursor=cursor,
        obj=np.array([0] + [1 + i % 4 for i in range(n_actions)]),
        actions=np.array([encode_action(3, 1 + i % 4) for i in range(n_actions)]),
        mass_marginal=mass, force_marginal=force, mass_entropy=ent(mass),
        force_entropy=ent(force), target_bits=ent(mass)[0] - ent(mass),
        true_masses=np.array([1.0, 2.0, 3.0, 1.0]), true_forces=forces, true_mass_index=2,
        true_force_index=4, space_masses=rng.integers(1, 4, (m, 4)).astype(float),
        initial_entropy=float(np.log2(m)), done=done)


def test_frame_schedule_ends_every_segment_on_its_last_frame():
    assert render.frame_schedule(2, 10, 4) == [(0, 3), (0, 7), (0, 9), (1, 3), (1, 7), (1, 9)]
    assert render.frame_schedule(1, 8, 4) == [(0, 3), (0, 7)]
    assert render.frame_schedule(1, 3, 5) == [(0, 2)]


def test_draw_frame_on_synthetic_data():
    game = synthetic_game()
    drawer = render.Drawer(DPI)
    h, w = render.frame_size(DPI)
    w_left, _ = render._panel_widths(DPI)
    a = render.draw_frame(game, 1, 3, drawer)
    assert a.shape == (h, w, 3) and a.dtype == np.uint8 and h % 2 == 0 and w % 2 == 0
    b = render.draw_frame(game, 1, 5, drawer)
    # the pucks moved: the arena differs; the belief did not update: the bars are the same
    assert not np.array_equal(a[:, :w_left], b[:, :w_left])
    assert np.array_equal(a[:, w_left:], b[:, w_left:])
    # on the action's last frame the belief updates: the bars change
    c = render.draw_frame(game, 1, game.n_frames - 1, drawer)
    assert not np.array_equal(b[:, w_left:], c[:, w_left:])
    # the true hypothesis' bar is drawn in the highlight colour
    orange = np.array([int(render.TRUE_COLOUR[i:i + 2], 16) for i in (1, 3, 5)])
    assert (np.abs(c[:, w_left:].astype(int) - orange).sum(-1) < 30).sum() > 20
    # a fresh drawer gives the same pixels (no state leaks between frames)
    assert np.array_equal(render.draw_frame(game, 1, 5, dpi=DPI), b)
    # the passive window (no cursor) draws too
    assert render.draw_frame(game, 0, 2, drawer).shape == (h, w, 3)


@pytest.mark.parametrize("ext", [".gif", ".mp4"])
def test_write_video_synthetic(tmp_path, ext):
    game = synthetic_game()
    out = tmp_path / f"g{ext}"
    n = render.write_video(out, render.render_frames(game, every=2, dpi=DPI, hold=2), fps=10)
    assert n == 4 * 4 + 2
    frames = iio.imread(out, index=None)
    assert frames.shape[1:] == render.frame_size(DPI) + (3,)
    assert len(frames) == n if ext == ".mp4" else len(frames) > 1
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temp file left
    with pytest.raises(ValueError):
        render.write_video(tmp_path / "g.avi", iter([]), fps=10)


def _count_colour(img, hex_colour, tol=40):
    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(img.astype(int) - rgb).sum(-1) < tol).sum())


def test_gif_palette_keeps_the_colours_of_later_frames(tmp_path):
    """The gif's one palette comes from the first frame, where the true bar is a sliver of a
    uniform prior: the highlight colour must still survive to the last frame's tall bar."""
    game = synthetic_game(m=32, f=32)
    game.mass_marginal[-1] = np.eye(32)[2]
    out = tmp_path / "g.gif"
    render.write_video(out, render.render_frames(game, every=4, dpi=60), fps=10)
    last = iio.imread(out, index=None)[-1]
    drawn = render.draw_frame(game, game.n_actions, game.n_frames - 1, dpi=60)
    assert _count_colour(last, render.TRUE_COLOUR) > 0.8 * _count_colour(drawn, render.TRUE_COLOUR)


def _run(argv, capsys):
    assert render.main(argv) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_render_random_game_gif_and_mp4(tmp_path, capsys):
    """One tiny game per format; the second render reuses the first one's compiled programs."""
    for ext in (".gif", ".mp4"):
        out = tmp_path / f"game{ext}"
        info = _run(["--model", "random", "--task", "mass", "--condition", "1", "--seed", "2",
                     "--out", str(out), *TINY], capsys)
        assert out.exists() and info["bytes"] == out.stat().st_size > 0
        assert 1 <= info["actions"] <= 24
        assert info["done"] == (info["target_bits"] >= 0.95 * 2.0) or info["actions"] == 24
        # 2 frames per segment (every 5th of 10), the passive window, then 1 s held at 15 fps
        assert info["frames"] == 2 * (info["actions"] + 1) + 15
        frames = iio.imread(out, index=None)
        assert frames.shape[1:] == render.frame_size(DPI) + (3,)
        assert len(frames) > 1
        if ext == ".mp4":
            assert len(frames) == info["frames"]
            assert imageio_v2.get_reader(out).get_meta_data()["fps"] == 15
    assert sorted(p.name for p in tmp_path.iterdir()) == ["game.gif", "game.mp4"]


def test_render_scripted_mouse_game(tmp_path, capsys):
    """--model scripted_mouse draws the belief-aimed controller's game, one segment per
    10-frame window, and the game is the one experiments.evaluate's player records."""
    import jax

    from agents.mouse import evaluation as mouse_evaluation
    from agents.mouse.ppo import MousePPOConfig, make_eval_env
    from agents.mouse.scripted import AIMS, scripted_mouse_policy

    out = tmp_path / "mouse.gif"
    info = _run(["--model", "scripted_mouse", "--aim", "uncertain", "--task", "force",
                 "--hypotheses", "small:4x4", "--condition", "3", "--dpi", str(DPI),
                 "--every", "5", "--out", str(out)], capsys)
    assert out.exists() and info["bytes"] == out.stat().st_size > 0
    assert info["policy"] == "scripted mouse (aim uncertain)"
    aim = next(a for a in render._parser()._actions if a.dest == "aim")
    assert tuple(aim.choices) == AIMS and aim.default == "far"
    env = make_eval_env(MousePPOConfig(task="force", hypotheses="small:4x4",
                                       eval_hypotheses="small:4x4"), "test")
    played = mouse_evaluation.play(env, scripted_mouse_policy(aim="uncertain", task="force"),
                                   jax.random.PRNGKey(0), np.array([3]))
    assert info["actions"] == int(played["done_step"][0])
    assert info["done"] == bool(played["solved"][0])


def test_play_game_matches_the_evaluation(tmp_path):
    """The rendered game is the game agents.evaluation plays (same policy key handling aside):
    the beliefs start uniform, the bits add up and the positions are the observations'."""
    from agents.dqn.config import make_config, make_env
    from agents.evaluation import random_policy
    import jax

    cfg = make_config("paper", task="mass", hypotheses="small:4x4", n_frames=10)
    env = make_env(cfg, "test")
    game = render.play_game(env, random_policy(), 1, jax.random.PRNGKey(2), split="test")
    a = game.n_actions
    assert game.pos.shape == (a + 1, 10, 4, 2) and game.cursor.shape == (a + 1, 10, 2)
    assert np.isnan(game.cursor[0]).all() and not np.isnan(game.cursor[1:]).any()
    np.testing.assert_allclose(game.mass_marginal[0], 0.25, rtol=1e-6)
    np.testing.assert_allclose(game.mass_marginal.sum(1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(game.mass_entropy[0], 2.0, rtol=1e-6)
    np.testing.assert_allclose(game.target_bits, game.mass_entropy[0] - game.mass_entropy,
                               atol=1e-4)
    assert list(game.obj[1:]) == [int(x) % 5 for x in game.actions]
    assert game.true_mass_index == int(env.conditions.mass_index[1])


BAD = [
    ["--model", "random", "--task", "mass", "--run", "RUN", "--condition", "0"],
    ["--condition", "0"],
    ["--model", "random", "--condition", "0"],
    ["--model", "random", "--task", "mass", "--condition", "20"],
    ["--model", "random", "--task", "mass", "--condition", "-1"],
    ["--model", "random_mouse", "--task", "mass", "--condition", "20"],
    ["--model", "scripted_mouse", "--condition", "0"],
    ["--model", "scripted_mouse", "--task", "mass", "--aim", "nearest", "--condition", "0"],
    ["--model", "random", "--task", "mass", "--condition", "0", "--split", "train",
     "--hypotheses", "small:9"],
    ["--run", "no/such/run", "--condition", "0"],
    ["--run", "RUN", "--task", "mass", "--condition", "0"],
    ["--run", "RUN", "--condition", "0"],  # a config but no checkpoint
    ["--model", "random", "--task", "mass", "--condition", "0", "--fps", "0"],
]


@pytest.mark.parametrize("argv", BAD)
def test_usage_errors_exit_2_before_any_compile(argv, tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    out = tmp_path / "x.gif"
    monkeypatch.setattr(render, "play_game", lambda *a, **k: pytest.fail("played a game"))
    # and before any environment is built (a reference env's reset table takes seconds)
    import agents.dqn.config
    import agents.mouse.ppo
    monkeypatch.setattr(agents.dqn.config, "make_env", lambda *a, **k: pytest.fail("built an env"))
    monkeypatch.setattr(agents.mouse.ppo, "make_eval_env",
                        lambda *a, **k: pytest.fail("built an env"))
    argv = [str(run) if a == "RUN" else a for a in argv]
    with pytest.raises(SystemExit) as e:
        render.main(argv + ["--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("python -m experiments.render: error:")
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


@pytest.mark.parametrize("name", ["x.avi", "x"])
def test_unknown_extension_exits_2(name, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        render.main(["--model", "random", "--task", "mass", "--condition", "0", "--out", name])
    assert e.value.code == 2
    assert "error:" in capsys.readouterr().err.strip().splitlines()[-1]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_render_a_trained_run(tmp_path, capsys):
    """A run trained at the tiny settings, rendered greedily (training compiles: slow)."""
    from experiments import train

    run = tmp_path / "run"
    assert train.main(["--model", "rqn", "--hypotheses", "small:4x4", "--frames", "10",
                       "--chunk-episodes", "2", "--set", "target_every=2", "--no-progress",
                       "--episodes", "2", "--out", str(run)]) == 0
    capsys.readouterr()
    out = tmp_path / "greedy.mp4"
    info = _run(["--run", str(run), "--condition", "0", "--out", str(out), "--dpi", str(DPI)],
                capsys)
    assert info["policy"] == "rqn (greedy)" and out.exists()
    assert len(iio.imread(out, index=None)) == info["frames"]
