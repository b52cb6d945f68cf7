"""The free-mouse task (physim.mouse), brax's training wrappers on it, and brax's PPO run
end to end through experiments.train_mouse / evaluate. Small spaces throughout."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from physim._brax import brax
from agents.mouse.ppo import MousePPOConfig, is_mouse_run, make_env
from agents.mouse.scripted import scripted_mouse_policy
from physim import observer as O
from physim.actions import encode_action
from physim.env import DONE_FRACTION
from physim.mouse import (ACTION_SIZE, MAX_CURSOR_SPEED, MAX_WINDOWS, WINDOW_FRAMES, MouseEnv,
                          clean_action, grab, window_path)

SMALL = "small:4x4"


@pytest.fixture(scope="module")
def env() -> MouseEnv:
    """The mass task on a 4 x 4 space, test split, without pruning (one physics program per
    step: a quicker compile; the semantics tested here do not depend on it)."""
    small = make_env(MousePPOConfig(task="mass", hypotheses=SMALL), "test")
    return MouseEnv("mass", split="test", cfg_obs=O.ObserverConfig(prune=False),
                    space=small.space, conditions=small.conditions)


@pytest.fixture(scope="module")
def step(env):
    return jax.jit(env.step)


def _at(state, cursor, held=0):
    """``state`` with the mouse cursor at ``cursor`` and ``held`` held."""
    ms = state.pipeline_state
    ms = ms.replace(episode=ms.episode.replace(cursor=jnp.asarray(cursor, jnp.float32)),
                    held=jnp.asarray(held, jnp.int32))
    return state.replace(pipeline_state=ms)


def test_registered_with_brax_and_sizes():
    e = brax.envs.get_environment("physim_force_mouse", split="test", condition=0)
    assert isinstance(e, MouseEnv) and e.target == "force"
    assert e.action_size == ACTION_SIZE == 3
    assert e.observation_size == 160 + 73 + 10 == 243
    assert MouseEnv("mass", observation="frames").observation_size == 170
    # the scale: the steepest per-frame step of the 645 eased paths (elastic easing's y)
    assert MAX_CURSOR_SPEED == pytest.approx(0.37468, abs=1e-4)
    with pytest.raises(ValueError, match="resync_frames"):
        MouseEnv("mass", cfg_obs=O.ObserverConfig(resync_frames=5))


def test_reset_is_the_discrete_reset(env):
    s = env.reset_to(3)
    base = env.discrete.reset_to(3)
    assert s.obs.shape == (env.observation_size,)
    np.testing.assert_array_equal(np.asarray(s.info["observation"]),
                                  np.asarray(base.info["observation"])[-10:])
    np.testing.assert_array_equal(np.asarray(s.info["world"].pos),
                                  np.asarray(base.info["world"].pos))
    np.testing.assert_array_equal(np.asarray(s.info["cursor"]), [0.25, 0.25])
    assert int(s.info["held"]) == 0 and int(s.info["windows"]) == 0
    assert env.observation_size == 243  # the same layout as on the reference space
    assert np.all(np.asarray(s.obs)[-8:-3] == [1, 0, 0, 0, 0])  # nothing held


def test_wrong_shape_raises_before_tracing(env, step):
    s = env.reset_to(0)
    for bad in ([0.1, 0.2], np.zeros(4), np.zeros((1, 3)), 0.5, jnp.zeros((3, 1))):
        with pytest.raises(ValueError, match="vector of 3"):
            env.step(s, bad)
    with pytest.raises(ValueError, match="vector of 3"):
        step(s, jnp.zeros((2,)))  # traced: the shape is still checked
    with pytest.raises(ValueError, match="numeric"):
        env.step(s, np.array(["a", "b", "c"]))


def test_nan_and_out_of_range_are_clipped(env, step):
    np.testing.assert_array_equal(
        np.asarray(clean_action(jnp.array([jnp.nan, 7.0, -jnp.inf]))), [0.0, 1.0, -1.0])
    s = env.reset_to(1)
    a = step(s, jnp.array([jnp.nan, 5.0, -jnp.inf]))
    b = step(s, jnp.array([0.0, 1.0, -1.0]))
    np.testing.assert_array_equal(np.asarray(a.obs), np.asarray(b.obs))
    assert np.isfinite(np.asarray(a.obs)).all()
    # y at full speed for 10 frames from 0.25, clipped at the box's top edge 3.75
    np.testing.assert_allclose(np.asarray(a.info["cursor"]), [0.25, 3.75])
    c = step(s, jnp.array([0.5, 0.0, 0.0]))  # half speed in x, button 0 = released
    np.testing.assert_allclose(np.asarray(c.info["cursor"]),
                               [0.25 + 10 * 0.5 * MAX_CURSOR_SPEED, 0.25], rtol=1e-6)
    assert int(c.info["held"]) == 0


def test_grab_hold_release(env, step):
    s = env.reset_to(2)
    pos = np.asarray(s.info["world"].pos)
    # button up over puck 3 grabs nothing; button down grabs it (within one radius)
    over = pos[2] + np.array([0.1, -0.1])
    s1 = step(_at(s, over), jnp.array([0.0, 0.0, -1.0]))
    assert int(s1.info["held"]) == 0
    # the mouse features: the action that reaches the nearest puck, and whether one is under
    p1, c1 = np.asarray(s1.info["world"].pos), np.asarray(s1.info["cursor"])
    d1 = np.linalg.norm(p1 - c1, axis=1)
    reach = np.clip((p1[np.argmin(d1)] - c1) / (10 * MAX_CURSOR_SPEED), -1, 1)
    np.testing.assert_allclose(np.asarray(s1.obs)[-3:-1], reach, atol=1e-6)
    assert float(s1.obs[-1]) == float(d1.min() <= env.cfg_world.radius)
    s1 = step(_at(s, over), jnp.array([0.3, 0.0, 1.0]))
    assert int(s1.info["held"]) == 3
    assert np.asarray(s1.obs)[-8:-3].tolist() == [0, 0, 0, 1, 0]
    # held while the button stays down, even far from the puck; released when it goes up
    s2 = step(s1, jnp.array([-1.0, 1.0, 0.2]))
    assert int(s2.info["held"]) == 3
    s3 = step(s2, jnp.array([0.0, 0.0, -0.01]))
    assert int(s3.info["held"]) == 0
    # nothing within a radius: nothing grabbed
    far = pos[2] + np.array([0.26, 0.0])
    if np.min(np.linalg.norm(pos - far, axis=1)) > env.cfg_world.radius:
        assert int(step(_at(s, far), jnp.array([0.0, 0.0, 1.0])).info["held"]) == 0
    # the pure rule: nearest of two under the cursor, an already held puck kept
    p = jnp.array([[1.0, 1.0], [1.3, 1.0], [3.0, 3.0], [4.0, 1.0]])
    assert int(grab(0, 1.0, jnp.array([1.2, 1.0]), p, 0.25)) == 2
    assert int(grab(4, 1.0, jnp.array([1.2, 1.0]), p, 0.25)) == 4
    assert int(grab(4, -1.0, jnp.array([1.2, 1.0]), p, 0.25)) == 0


def test_scripted_controller_grabs_flings_and_releases(env, step):
    """agents.mouse.scripted: onto the nearest puck (where it will be), grab it, fling it at
    the farthest one (button down), release once it is within ``near`` of it."""
    act = scripted_mouse_policy(near=0.5, past=3.0).act
    s = env.reset_to(2)
    a0 = np.asarray(act(None, None, s.obs))
    reach = np.asarray(s.obs)[-3:-1]          # the feature: onto the nearest puck, not led
    cosine = float(a0[:2] @ reach) / (np.linalg.norm(a0[:2]) * np.linalg.norm(reach))
    assert cosine > 0.8       # about the same way (this puck moves little in one window)
    assert a0[2] == 1.0 and int(s.info["held"]) == 0
    s2 = s
    for _ in range(2):          # onto the nearest puck (led), then the button grabs it
        s2 = step(s2, act(None, None, s2.obs))
        if int(s2.info["held"]):
            break
    k = int(s2.info["held"])
    assert k > 0
    # holding k: towards the point 3 m past the farthest puck j, button down
    pos = np.asarray(s2.obs)[144:160].reshape(4, 4)[:, 2:4]
    d = np.linalg.norm(pos - pos[k - 1], axis=1)
    j = int(np.argmax(d))
    goal = pos[j] + 3.0 * (pos[j] - pos[k - 1]) / d[j]
    want = np.clip((goal - np.asarray(s2.info["cursor"])) / (10 * MAX_CURSOR_SPEED), -1, 1)
    a2 = np.asarray(act(None, None, s2.obs))
    np.testing.assert_allclose(a2, [*want, 1.0], atol=1e-5)
    # every other puck within 0.5 m of the held one: release
    obs = np.asarray(s2.obs).copy()
    frame = obs[144:160].reshape(4, 4)
    frame[:, 2:4] = pos[k - 1] + np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.3], [0.2, 0.2]])
    frame[k - 1, 2:4] = pos[k - 1]
    obs[144:160] = frame.ravel()
    assert float(act(None, None, jnp.asarray(obs))[2]) == -1.0
    with pytest.raises(ValueError, match="near and past"):
        scripted_mouse_policy(near=-1.0)


def _with(obs, unknown=None, held=None):
    """A copy of a "frames+belief" mouse observation [243] with its "what is still unknown"
    block [10] (obs[223:233]: mass per puck, force per pair) and its held one-hot replaced."""
    obs = np.asarray(obs).copy()
    if unknown is not None:
        obs[223:233] = unknown
    if held is not None:
        obs[235:240] = np.eye(5)[held]
    return jnp.asarray(obs)


def _toward(obs, point):
    """The controller's velocity onto ``point`` [2] from the cursor of ``obs``."""
    cursor = (np.asarray(obs)[233:235] + 1.0) * np.array([3.0, 2.0])
    return np.clip((point - cursor) / (10 * MAX_CURSOR_SPEED), -1, 1)


def test_uncertain_aim_picks_the_pucks_by_the_belief(env):
    """aim="uncertain": the puck (pair) whose mass (force) is least known is grabbed, and
    the held puck is flung past the least known other (its least known partner); with
    "frames" alone it refuses. The defaults are the task's (default_settings)."""
    from agents.mouse.scripted import default_settings

    s = env.reset_to(2)
    frames = np.asarray(s.obs)[:160].reshape(10, 4, 4)
    pos, ahead = frames[-1, :, 2:4], frames[-1, :, 2:4] + 10 * (frames[-1] - frames[-2])[:, 2:4]
    cursor = (np.asarray(s.obs)[233:235] + 1.0) * np.array([3.0, 2.0])
    mass = scripted_mouse_policy(aim="uncertain", task="mass").act
    force = scripted_mouse_policy(aim="uncertain", task="force").act
    near, past = default_settings("uncertain", "mass")
    # mass: puck 1 is the least known (not the nearest, unless it happens to be)
    free = _with(s.obs, unknown=[0.1, 0.9, 0.2, 0.0] + [0.5] * 6, held=0)
    np.testing.assert_allclose(np.asarray(mass(None, None, free)),
                               [*_toward(free, ahead[1]), 1.0], atol=1e-5)
    held = _with(free, held=2)              # holding puck 1: fling past puck 2 (0.2 > 0.1)
    unit = (pos[2] - pos[1]) / np.linalg.norm(pos[2] - pos[1])
    a = np.asarray(mass(None, None, held))
    np.testing.assert_allclose(a[:2], _toward(held, pos[2] + past * unit), atol=1e-5)
    assert a[2] == (1.0 if np.linalg.norm(pos[2] - pos[1]) >= near else -1.0)
    # force: pair (2, 1) is the least known; grab whichever of 1 and 2 will be nearer
    free = _with(s.obs, unknown=[0.9] * 4 + [0.0, 0.1, 0.8, 0.0, 0.3, 0.0], held=0)
    k = 1 if np.linalg.norm(ahead[1] - cursor) < np.linalg.norm(ahead[2] - cursor) else 2
    np.testing.assert_allclose(np.asarray(force(None, None, free)),
                               [*_toward(free, ahead[k]), 1.0], atol=1e-5)
    held = _with(free, held=2)              # holding puck 1: its least known pair is (2, 1)
    _, past = default_settings("uncertain", "force")
    a = np.asarray(force(None, None, held))
    np.testing.assert_allclose(a[:2], _toward(held, pos[2] + past * unit), atol=1e-5)
    held = _with(free, held=4)              # holding puck 3: (3, 1) at 0.3 beats (3, 0), (3, 2)
    unit3 = (pos[1] - pos[3]) / np.linalg.norm(pos[1] - pos[3])
    a = np.asarray(force(None, None, held))
    np.testing.assert_allclose(a[:2], _toward(held, pos[1] + past * unit3), atol=1e-5)
    # the far aim ignores the block: the same action whatever it says
    far = scripted_mouse_policy().act
    np.testing.assert_array_equal(np.asarray(far(None, None, free)),
                                  np.asarray(far(None, None, _with(free, unknown=np.zeros(10)))))
    with pytest.raises(ValueError, match="frames\\+belief"):
        mass(None, None, jnp.zeros(170))
    with pytest.raises(ValueError, match="aim must be one of"):
        scripted_mouse_policy(aim="nearest")
    assert default_settings() == (0.5, 3.0)


def test_four_windows_observe_as_one_action(env, step):
    """Four windows along a discrete action's path give that action's belief: the mouse
    task is the discrete one at a finer clock."""
    base = env.discrete
    s = env.reset_to(4)
    pos = np.asarray(s.info["world"].pos)
    start = pos[0] + np.array([0.05, 0.0])  # over puck 1
    d = base.reset_to(4)
    d = d.replace(pipeline_state=d.pipeline_state.replace(cursor=jnp.asarray(start, jnp.float32)))
    d = base.step(d, encode_action(3, 1))  # "right, puck 1": 1 m in +x over 40 frames
    m = _at(s, start)
    v = 1.0 / 40 / MAX_CURSOR_SPEED  # 0.025 m per frame, as the discrete path
    for _ in range(4):
        m = step(m, jnp.array([v, 0.0, 1.0]))
    assert int(m.info["held"]) == 1 and int(m.info["windows"]) == 4
    assert int(m.info["done_frame"]) == 40
    np.testing.assert_allclose(np.asarray(m.info["cursor"]), np.asarray(d.info["cursor"]),
                               atol=1e-5)
    np.testing.assert_allclose(np.asarray(m.info["world"].pos), np.asarray(d.info["world"].pos),
                               atol=1e-4)
    assert float(m.info["cum_reward"]) == pytest.approx(float(d.info["cum_reward"]), abs=1e-3)
    assert float(d.info["cum_reward"]) > 0.1  # the check is not about a belief that stayed put


def test_window_path_and_limits():
    path = window_path(jnp.array([1.0, 1.0]), jnp.array([0.1, -0.2]))
    assert path.shape == (10, 2)
    np.testing.assert_allclose(np.asarray(path[0]), [1.1, 0.8], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(path[-1]), [2.0, 0.25], rtol=1e-6)  # y clipped
    # an episode is the discrete task's 24 actions x 40 frames: 96 windows, 960 frames
    assert MAX_WINDOWS == 96 and MAX_WINDOWS * WINDOW_FRAMES == 960


def test_brax_training_wrappers_and_auto_reset(env):
    """brax.envs.training.wrap (vmap, episode, auto-reset) runs the environment, and the
    auto-reset after ``done`` gives a fresh episode."""
    wrapped = brax.envs.training.wrap(env, episode_length=3)
    assert isinstance(wrapped, brax.envs.training.AutoResetWrapper)
    s0 = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    assert s0.obs.shape == (2, env.observation_size)
    step = jax.jit(wrapped.step)
    a = jnp.array([[0.3, 0.2, 1.0], [-0.4, 0.1, -1.0]])
    s = s0
    for t in range(3):
        s = step(s, a)
        assert s.obs.shape == (2, env.observation_size)
        assert np.asarray(s.done).tolist() == ([0.0, 0.0] if t < 2 else [1.0, 1.0])
    # the episode wrapper ended both games (episode_length 3): auto-reset restored the start
    ms = s.pipeline_state
    assert np.asarray(ms.episode.n_actions).tolist() == [0, 0]
    assert np.asarray(ms.held).tolist() == [0, 0]
    np.testing.assert_array_equal(np.asarray(ms.episode.cum_reward), [0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(ms.episode.belief.log_posterior),
                                  np.asarray(s0.pipeline_state.episode.belief.log_posterior))
    np.testing.assert_array_equal(np.asarray(s.obs), np.asarray(s0.obs))
    assert np.asarray(s.info["episode_metrics"]["length"]).tolist() == [3.0, 3.0]
    s = step(s, a)  # and the next step plays on from there: its first window
    assert np.asarray(s.pipeline_state.episode.n_actions).tolist() == [1, 1]
    assert np.asarray(s.info["steps"]).tolist() == [1.0, 1.0]


def test_env_done_at_95_percent(env, step):
    """``done`` comes from the environment itself once 95% of the target entropy is found
    (here: a puck grabbed and swung), and the auto-reset wrapper resets on it."""
    s = env.reset_to(0)
    pos = np.asarray(s.info["world"].pos)
    s = _at(s, pos[1])
    for t in range(MAX_WINDOWS):
        s = step(s, jnp.array([np.cos(t), np.sin(t), 1.0]))
        if float(s.done):
            break
    assert float(s.done) == 1.0
    assert DONE_FRACTION == 0.95
    assert env.done_threshold == pytest.approx(0.95 * env.initial_entropy)
    assert float(s.info["cum_reward"]) >= env.done_threshold or int(s.info["windows"]) == 96
    assert int(s.info["done_frame"]) == 10 * int(s.info["windows"]) <= 960


def test_networks_clip_normalised_inputs():
    """A feature that never varied in training (std at brax's floor of 1e-6) cannot blow the
    policy up later: the normalised inputs are clipped to +-obs_clip."""
    from brax.training.acme import running_statistics

    from agents.mouse.ppo import network_factory

    key = jax.random.PRNGKey(0)
    norm = running_statistics.init_state(jax.ShapeDtypeStruct((6,), jnp.float32))
    norm = norm.replace(std=norm.std.at[2].set(1e-6))
    obs = jnp.array([[0.1, -0.2, 0.0, 0.3, 0.5, -0.4]])
    out = {}
    for clip in (5.0, 0.0):
        net = network_factory(MousePPOConfig(obs_clip=clip, obs_min_std=0.0, residual=""))(
            6, 3, preprocess_observations_fn=running_statistics.normalize)
        params = net.policy_network.init(key)
        f = lambda o: net.policy_network.apply(norm, params, o)  # noqa: E731
        out[clip] = (f(obs), f(obs.at[0, 2].set(0.03)), f(obs.at[0, 2].set(5e-6)))
    clipped, raw = out[5.0], out[0.0]
    # 0.03 / 1e-6 = 3e4 normalised: clipped to 5, the same as an input that normalises to 5
    np.testing.assert_allclose(np.asarray(clipped[1]), np.asarray(clipped[2]), rtol=1e-5)
    assert float(jnp.max(jnp.abs(clipped[1] - clipped[0]))) < 10.0
    assert float(jnp.max(jnp.abs(raw[1] - raw[0]))) > 100.0  # what the clip prevents
    assert MousePPOConfig.from_json('{"task": "mass"}').obs_clip == 0.0  # older runs: unclipped
    with pytest.raises(ValueError, match=r"unknown MousePPOConfig fields \['bogus'\]"):
        MousePPOConfig.from_json('{"task": "mass", "bogus": 1}')


def test_residual_policy_starts_at_the_scripted_controller(env):
    """residual="scripted": the first policy's mean is atanh(0.95 x agents.mouse.scripted's
    action) plus a small MLP output (its head at 0.01 x brax's init), its std about 0.31."""
    from brax.training.acme import running_statistics

    from agents.mouse.ppo import RESIDUAL_STD_OFFSET, network_factory

    norm = running_statistics.init_state(
        jax.ShapeDtypeStruct((env.observation_size,), jnp.float32))
    obs = jnp.stack([env.reset_to(c).obs for c in range(4)])
    want = np.arctanh(0.95 * np.asarray(scripted_mouse_policy().act(None, None, obs)))
    uncertain = scripted_mouse_policy(aim="uncertain", task="force").act(None, None, obs)
    heads = {}
    for residual in ("scripted", "scripted_uncertain", ""):
        net = network_factory(MousePPOConfig(task="force", residual=residual))(
            env.observation_size, 3, preprocess_observations_fn=running_statistics.normalize)
        params = net.policy_network.init(jax.random.PRNGKey(0))
        heads[residual] = np.asarray(net.policy_network.apply(norm, params, obs))
    res, plain = heads["scripted"], heads[""]
    assert np.max(np.abs(res[:, :3] - want)) < 0.1
    # "scripted_uncertain": around the belief-aimed controller of the run's task
    assert np.max(np.abs(heads["scripted_uncertain"][:, :3]
                         - np.arctanh(0.95 * np.asarray(uncertain)))) < 0.1
    with pytest.raises(ValueError, match="needs"):
        MousePPOConfig(residual="scripted_uncertain", observation="frames")
    assert np.max(np.abs(plain[:, :3] - want)) > 0.5          # what the MLP alone gives
    np.testing.assert_allclose(res[:, 3:], RESIDUAL_STD_OFFSET, atol=0.1)
    with pytest.raises(ValueError, match="residual must be one of"):
        MousePPOConfig(residual="planner")
    assert MousePPOConfig.from_json('{"task": "mass"}').residual == ""  # older runs
    assert MousePPOConfig().residual == "scripted_uncertain"            # the default


def test_physical_residual_inputs_hide_the_belief_block_from_the_mlp(env):
    """residual_inputs="physical": the residual's MLP does not see the space-dependent
    belief entries (entropies, factor marginals, actions taken, entropy left), which are fed
    as the normaliser's mean; it still sees the frames, the pucks and the mouse features,
    and the controller still reads the whole observation."""
    from brax.training.acme import running_statistics

    from agents.mouse.ppo import network_factory, physical_inputs

    keep = physical_inputs()
    assert keep.shape == (env.observation_size,) and int(keep.sum()) == 200
    d = env.observation_size
    assert keep[:160].all() and keep[d - 10:].all() and not keep[d - 20:d - 10].any()
    obs = jnp.stack([env.reset_to(c).obs for c in range(3)])
    norm = running_statistics.update(
        running_statistics.init_state(jax.ShapeDtypeStruct((d,), jnp.float32)),
        jnp.concatenate([obs, obs + 0.1]))
    controller = scripted_mouse_policy(aim="uncertain", task="force").act
    mlp = {}
    for inputs in ("all", "physical"):
        net = network_factory(MousePPOConfig(task="force", residual_inputs=inputs))(
            d, 3, preprocess_observations_fn=running_statistics.normalize)
        params = net.policy_network.init(jax.random.PRNGKey(0))
        params["params"] = jax.tree.map(lambda w: 100.0 * w, params["params"])  # MLP matters

        def correction(o):  # the MLP's part of the mean
            mean = net.policy_network.apply(norm, params, o)[:, :3]
            return np.asarray(mean - jnp.arctanh(0.95 * controller(None, None, o)))

        base = correction(obs)
        hidden = int(np.flatnonzero(~keep)[5])                  # a factor marginal
        seen = int(np.flatnonzero(keep)[170])                   # a puck's coordinate
        mlp[inputs] = [np.max(np.abs(correction(obs.at[:, i].add(0.3)) - base))
                       for i in (hidden, seen)]
    assert mlp["physical"][0] == 0.0 and mlp["physical"][1] > 1e-3
    assert mlp["all"][0] > 1e-3                                 # what the mask removes
    assert MousePPOConfig.from_json('{"task": "mass"}').residual_inputs == "all"  # older
    # the default resolves on creation: "physical" for a residual on frames+belief
    assert MousePPOConfig().residual_inputs == "physical"
    assert MousePPOConfig(residual="").residual_inputs == "all"
    assert MousePPOConfig(residual="scripted", observation="frames").residual_inputs == "all"
    for cfg in (MousePPOConfig(), MousePPOConfig(residual=""),
                MousePPOConfig(residual_inputs="all")):
        assert MousePPOConfig.from_json(cfg.to_json()) == cfg
    with pytest.raises(ValueError, match="needs a residual"):
        MousePPOConfig(residual="", residual_inputs="physical")
    with pytest.raises(ValueError, match="residual_inputs must be one of"):
        MousePPOConfig(residual_inputs="belief")


def test_networks_feed_unvaried_inputs_as_zero():
    """An input whose running std is at most obs_min_std (it never varied in training, where
    it normalised to 0) is fed as 0 whatever its value; the others pass as normalised."""
    from brax.training.acme import running_statistics

    from agents.mouse.ppo import network_factory

    norm = running_statistics.init_state(jax.ShapeDtypeStruct((6,), jnp.float32))
    norm = norm.replace(mean=norm.mean.at[2].set(0.25), std=norm.std.at[2].set(1e-6))
    obs = jnp.array([[0.1, -0.2, 0.7, 0.3, 0.5, -0.4]])
    outs = {}
    for min_std in (1e-4, 0.0):
        net = network_factory(MousePPOConfig(obs_clip=0.0, obs_min_std=min_std, residual=""))(
            6, 3, preprocess_observations_fn=running_statistics.normalize)
        params = net.policy_network.init(jax.random.PRNGKey(0))
        outs[min_std] = [net.policy_network.apply(norm, params, o)
                         for o in (obs, obs.at[0, 2].set(0.25), obs.at[0, 2].set(-3.0))]
    # with the floor the input's value does not matter: the same output as at its training value
    for o in outs[1e-4][1:]:
        np.testing.assert_array_equal(np.asarray(o), np.asarray(outs[1e-4][1]))
    np.testing.assert_array_equal(np.asarray(outs[1e-4][1]), np.asarray(outs[0.0][1]))
    # without it, 0.45 / 1e-6 reaches the network
    assert float(jnp.max(jnp.abs(outs[0.0][0] - outs[0.0][1]))) > 100.0
    assert MousePPOConfig.from_json('{"task": "mass"}').obs_min_std == 0.0  # older runs
    assert MousePPOConfig().obs_min_std == 1e-4
    with pytest.raises(ValueError, match="obs_min_std"):
        MousePPOConfig(obs_min_std=-1.0)


def _tiny(tmp_path, task="mass"):
    return ["--task", task, "--hypotheses", SMALL, "--set", f"eval_hypotheses={SMALL}",
            "--episodes", "1", "--seed", "0",
            "--out", str(tmp_path), "--no-progress", "--set", "num_envs=4",
            "--set", "unroll_length=4", "--set", "batch_size=4", "--set", "num_minibatches=2",
            "--set", "num_evals=2", "--set", "policy_layers=8", "--set", "value_layers=8"]


@pytest.mark.slow  # about 2.5 min on one core: three compiles of the physics
def test_train_mouse_runs_brax_ppo_and_evaluate_plays_it(tmp_path, capsys):
    """brax's PPO (imported, unchanged) trains a tiny run; evaluate plays it and random mouse
    actions; both write done_frame."""
    from brax.training.agents.ppo import train as ppo_train

    from experiments import evaluate, train_mouse

    assert train_mouse.ppo_train is ppo_train
    run = tmp_path / "run"
    assert train_mouse.main(_tiny(run)) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["steps"] == 96 and summary["task"] == "mass"
    cfg = MousePPOConfig.from_json((run / "config.json").read_text())
    assert cfg.num_timesteps == 96 and cfg.hypotheses == SMALL and is_mouse_run(run)
    assert cfg.residual == "scripted_uncertain"      # the default: PPO around the controller
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if r["kind"] == "episode"] == [32, 64, 96]
    assert all("episode/policy_loss" in r for r in rows if r["kind"] == "episode")
    assert [r["step"] for r in rows if r["kind"] == "training"] == [96]
    ckpt = sorted((run / "checkpoint").iterdir())
    assert [p.name for p in ckpt] == ["000000000096"]
    assert (ckpt[0] / "ppo_network_config.json").is_file()

    assert evaluate.main(["--run", str(run), "--split", "test"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["model"] == "mouse_ppo" and out["games"] == 20
    games = [json.loads(line) for line in (run / "eval.jsonl").read_text().splitlines()]
    assert len(games) == 20
    for g in games:
        assert g["done_frame"] == 10 * g["done_step"] <= 960
        assert len(g["target_bits"]) == len(g["actions"]) == len(g["held"]) == g["done_step"]
        assert all(len(a) == 3 and all(-1 <= x <= 1 for x in a) for a in g["actions"])
        if g["solved"]:  # 95% of log2(4) = 2 bits, or the game ran out of frames
            assert sum(g["target_bits"]) >= 0.95 * 2.0 - 1e-4
        else:
            assert g["done_frame"] == 960 and sum(g["target_bits"]) < 0.95 * 2.0 + 1e-4

    rnd = tmp_path / "random"
    assert evaluate.main(["--model", "random_mouse", "--task", "mass", "--hypotheses", SMALL,
                          "--seed", "1", "--out", str(rnd)]) == 0
    capsys.readouterr()
    r_games = [json.loads(line) for line in (rnd / "eval.jsonl").read_text().splitlines()]
    assert len(r_games) == 20 and all(g["done_frame"] == 10 * g["done_step"] for g in r_games)
    # seeded: the same seed plays the same actions
    assert evaluate.main(["--model", "random_mouse", "--task", "mass", "--hypotheses", SMALL,
                          "--seed", "1", "--out", str(tmp_path / "again")]) == 0
    again = [json.loads(line) for line in (tmp_path / "again" / "eval.jsonl").read_text()
             .splitlines()]
    assert again == r_games


def test_train_mouse_usage_errors(tmp_path, capsys):
    from experiments import train_mouse

    for bad in (["--episodes", "0"], ["--set", "num_envs=3"], ["--set", "kind=x"],
                ["--set", "nope=1"], ["--episodes", "1", "--timesteps", "5"],
                ["--set", "residual=", "--set", "residual_inputs=physical"]):
        with pytest.raises(SystemExit) as e:
            train_mouse.main(["--out", str(tmp_path / "x")] + bad)
        assert e.value.code == 2
        assert not (tmp_path / "x").exists()  # nothing written: the next try may use it
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:  # an unwritable --out: one line, nothing else
        train_mouse.main(["--out", "/proc/physim-test-out/run"])
    assert e.value.code == 2
    cap = capsys.readouterr()
    assert cap.out == "" and len(cap.err.strip().splitlines()) == 1
    assert "cannot write there" in cap.err
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "config.json").write_text("{}")
    with pytest.raises(SystemExit):
        train_mouse.main(["--out", str(tmp_path / "taken")])
    capsys.readouterr()
    with pytest.raises(ValueError, match="multiple of num_envs"):
        MousePPOConfig(num_envs=3)
    with pytest.raises(ValueError, match="task"):
        MousePPOConfig(task="mouse")
    with pytest.raises(ValueError, match="different worlds"):  # trained in one, played in another
        MousePPOConfig(hypotheses="bramley2018:small:21")
    assert MousePPOConfig(hypotheses="bramley2018:small:21",
                          eval_hypotheses="bramley2018").hypotheses == "bramley2018:small:21"
    from experiments import evaluate
    with pytest.raises(SystemExit) as e:  # a negative release distance, before anything runs
        evaluate.main(["--model", "scripted_mouse", "--task", "mass", "--near", "-1",
                       "--out", str(tmp_path / "s")])
    assert e.value.code == 2
    assert "--near / --past" in capsys.readouterr().err
