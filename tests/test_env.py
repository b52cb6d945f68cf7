"""physim.env.PhysimEnv, the task as a brax environment (docs/spec.md, sections 2-4).

Compilation dominates (about 10 s per distinct physics program on a 2-core CPU), so most
tests share one small space (4 x 4 hypotheses) and a few compiled programs: eager single
episodes, brax's training wrappers (jit of vmap over 2 episodes), and the reference
32 x 32 space (eager, single episode).
"""

import math

import brax.envs
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training

from physim import observer as O
from physim import trace_cache
from physim.conditions import get_split, make_condition_set
from physim.env import MAX_ACTIONS, EpisodeState, PhysimEnv
from physim.hypotheses import small_space
from physim.physics.state import PuckState

SPACE = small_space(4, 4, seed=0)  # H = 16, initial entropy 2 bits for either target
TEST = get_split("test")
# three small conditions: reference start states, true hypotheses inside SPACE
CONDS = make_condition_set(TEST.pos[:3], TEST.vel[:3], [0, 2, 3], [1, 3, 0], SPACE)


@pytest.fixture(scope="module")
def env():
    return PhysimEnv("mass", space=SPACE, conditions=CONDS, condition=0)


@pytest.fixture(scope="module")
def rollout(env):
    """An eager episode with a fixed action sequence: (states after reset and each step)."""
    states = [env.reset(jax.random.PRNGKey(0))]
    rng = np.random.default_rng(1)
    while not bool(states[-1].done):
        states.append(env.step(states[-1], int(rng.integers(env.action_size))))
    return states


def test_sizes_and_reset(env, rollout):
    assert env.observation_size == 640 and env.action_size == 645 and env.backend == "jax"
    s = rollout[0]
    assert isinstance(s, brax.envs.base.State)
    assert s.obs.shape == (640,) and s.obs.dtype == jnp.float32
    assert s.reward.shape == () and s.reward.dtype == jnp.float32
    assert s.done.shape == () and s.done.dtype == jnp.float32 and float(s.done) == 0.0
    assert s.info["observation"].shape == (40, 4, 4)
    np.testing.assert_array_equal(s.obs, s.info["observation"].reshape(640))
    assert isinstance(s.pipeline_state, EpisodeState)
    assert isinstance(s.info["world"], PuckState)
    # passive window: no prior update, cursor at the origin, condition 0's truth
    np.testing.assert_allclose(s.info["log_posterior"], np.full(16, -math.log(16)), rtol=1e-6)
    np.testing.assert_array_equal(s.info["cursor"], [0.0, 0.0])
    assert int(s.info["frames"]) == 40 and int(s.info["n_actions"]) == 0
    assert int(s.info["condition"]) == 0
    np.testing.assert_array_equal(s.info["true_masses"], SPACE.masses[0])
    np.testing.assert_array_equal(s.info["true_forces"], SPACE.forces[1])
    assert float(s.metrics["target_bits"]) == 0.0 and float(s.metrics["mismatched_bits"]) == 0.0
    # the passive window moved the world: it is not the start state any more
    np.testing.assert_array_equal(env.start_world(0).pos, CONDS.pos[0])
    np.testing.assert_array_equal(env.start_world(0).vel, CONDS.vel[0])
    assert not np.allclose(s.info["world"].pos, env.start_world(0).pos)


def test_reset_is_the_passive_window_from_a_table():
    """reset_to looks its condition up in a table of passive windows, simulated once per env
    (even when first asked for inside jit): it equals observe_passive on that condition."""
    fresh = PhysimEnv("force", space=SPACE, conditions=CONDS)  # no table yet
    assert fresh._table is None
    states = jax.jit(jax.vmap(fresh.reset_to))(jnp.arange(3))
    assert fresh._table is not None and not isinstance(fresh._table.observation,
                                                       jax.core.Tracer)
    for c in range(3):
        ws, obs = O.observe_passive(fresh.cfg_world, fresh.cfg_obs,
                                    PuckState(pos=CONDS.pos[c], vel=CONDS.vel[c]),
                                    CONDS.masses[c], CONDS.forces[c])
        # the table runs the conditions as one batch: equal up to float32 rounding
        np.testing.assert_allclose(states.info["observation"][c], obs, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(states.info["world"].pos[c], ws.pos, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(states.info["world"].vel[c], ws.vel, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(states.info["world"].pair_impulse[c], ws.pair_impulse,
                                   rtol=1e-6, atol=1e-6)
        assert int(states.info["condition"][c]) == c
    # the same table serves reset outside jit, bit for bit
    one = fresh.reset(jax.random.PRNGKey(0))
    k = int(one.info["condition"])
    np.testing.assert_array_equal(one.obs, states.obs[k])
    # another env of the same settings, its table first needed outside any trace, gets the
    # same windows bit for bit
    other = PhysimEnv("mass", space=SPACE, conditions=CONDS)
    np.testing.assert_array_equal(other.reset_to(2).obs, states.obs[2])


def test_reference_reset_table_does_not_depend_on_where_it_is_built():
    """On the reference space, whose passive windows hold collisions (where float rounding
    grows), a table first needed inside jit and one built outside any trace are the same bit
    for bit, and both are observe_passive up to float32 rounding."""
    traced_env, eager_env = PhysimEnv("mass", split="test"), PhysimEnv("mass", split="test")
    traced = jax.jit(lambda: traced_env.reset_to(0).info["observation"])()
    eager = eager_env.reset_to(0)
    np.testing.assert_array_equal(traced, eager.info["observation"])
    c = eager_env.conditions
    ws, obs = O.observe_passive(eager_env.cfg_world, eager_env.cfg_obs,
                                PuckState(pos=c.pos[0], vel=c.vel[0]),
                                eager.info["true_masses"], eager.info["true_forces"])
    np.testing.assert_allclose(eager.info["observation"], obs, rtol=0, atol=1e-5)
    np.testing.assert_allclose(eager.info["world"].pos, ws.pos, rtol=0, atol=1e-5)


def test_reset_and_step_trace_one_physics_program(monkeypatch):
    """An eager reset builds its table with the very program an eager step of one episode
    runs: in settings no other test uses, reset and a step trace the observer's pruned
    physics once between them, or not at all where an earlier process kept the traced
    program (physim.trace_cache), and they compile or load it once."""
    traces = []
    real = O._pruned_one_kernel
    monkeypatch.setattr(O, "_pruned_one_kernel",
                        lambda *a, **k: traces.append(1) or real(*a, **k))
    cfg_obs = O.ObserverConfig(resync_frames=8)  # 5 windows of 8 frames: a program of its own
    env = PhysimEnv("mass", space=SPACE, conditions=CONDS, cfg_obs=cfg_obs)
    kept = set(trace_cache._LOADED)
    first = env.reset_to(1)
    programs = set(trace_cache._LOADED) - kept
    if trace_cache.folder() is None:
        assert len(traces) == 1 and not programs
    else:  # the one program is kept on disk: traced once, or loaded from an earlier run
        assert len(programs) == 1 and len(traces) <= 1
    n = len(traces)
    after = env.step(first, 7)
    assert len(traces) == n and set(trace_cache._LOADED) - kept == programs
    assert not np.array_equal(after.obs, first.obs)


def test_step_shapes_posterior_and_rewards(env, rollout):
    h0 = env.initial_entropy
    assert h0 == pytest.approx(2.0)
    for k, s in enumerate(rollout[1:], start=1):
        assert s.obs.shape == (640,) and s.obs.dtype == jnp.float32
        assert s.reward.dtype == jnp.float32 and s.done.dtype == jnp.float32
        assert int(s.info["n_actions"]) == k and int(s.info["frames"]) == 40 * (k + 1)
        post = np.exp(np.asarray(s.info["log_posterior"], np.float64))
        assert post.sum() == pytest.approx(1.0, abs=1e-5)
        summ = O.posterior_summary(s.info["belief"], SPACE.n_masses, SPACE.n_forces)
        # cumulative reward = drop of the target (mass) entropy from its initial value
        assert float(s.info["cum_reward"]) == pytest.approx(
            h0 - float(summ["mass_entropy"]), abs=1e-4)
        assert float(s.info["cum_mismatched"]) == pytest.approx(
            h0 - float(summ["force_entropy"]), abs=1e-4)
        assert float(s.reward) == float(s.metrics["target_bits"])
        # the cursor is the last path point, inside the clipping box
        c = np.asarray(s.info["cursor"])
        assert 0.25 <= c[0] <= 5.75 and 0.25 <= c[1] <= 3.75
    rewards = sum(float(s.reward) for s in rollout[1:])
    assert rewards == pytest.approx(float(rollout[-1].info["cum_reward"]), abs=1e-4)


def test_done_rule(env, rollout):
    last = rollout[-1]
    n = int(last.info["n_actions"])
    assert 1 <= n <= MAX_ACTIONS
    assert all(float(s.done) == 0.0 for s in rollout[:-1])
    reached = float(last.info["cum_reward"]) >= env.done_threshold
    assert reached or n == MAX_ACTIONS
    assert env.done_threshold == pytest.approx(0.95 * 2.0)
    # the 24-action limit, whatever the reward
    s = rollout[0]
    ep = s.pipeline_state.replace(n_actions=jnp.int32(MAX_ACTIONS - 1),
                                  cum_reward=jnp.float32(-100.0))
    out = env.step(s.replace(pipeline_state=ep), 0)
    assert float(out.done) == 1.0 and int(out.info["n_actions"]) == MAX_ACTIONS


def test_vmap_and_brax_training_wrappers():
    # training.wrap = VmapWrapper (vmap of reset over a batch of rngs, vmap of step) +
    # EpisodeWrapper + AutoResetWrapper; jitted, as brax's trainers run it
    env = PhysimEnv("force", space=SPACE, conditions=CONDS)  # condition drawn at reset
    wrapped = training.wrap(env, episode_length=24, action_repeat=1)
    reset, step = jax.jit(wrapped.reset), jax.jit(wrapped.step)
    s = reset(jax.random.split(jax.random.PRNGKey(3), 2))
    assert s.obs.shape == (2, 640) and s.reward.shape == (2,) and s.done.shape == (2,)
    assert s.info["log_posterior"].shape == (2, 16)
    idx = np.asarray(s.info["condition"])
    assert ((0 <= idx) & (idx < 3)).all()
    np.testing.assert_array_equal(s.info["true_forces"], SPACE.forces[CONDS.force_index[idx]])
    # the jitted, vmapped step is the eager step of each episode
    first = step(s, jnp.asarray([618, 3], jnp.int32))
    for i, a in enumerate((618, 3)):
        one = jax.tree_util.tree_map(lambda x: x[i], s)
        eager = env.step(one, a)
        np.testing.assert_allclose(first.obs[i], eager.obs, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(first.reward[i], eager.reward, atol=1e-5)
        np.testing.assert_allclose(first.info["log_posterior"][i], eager.info["log_posterior"],
                                   atol=1e-4)
        assert int(first.info["n_actions"][i]) == int(eager.info["n_actions"]) == 1
    assert not np.allclose(first.obs[0], first.obs[1])  # two different episodes
    any_done = np.zeros(2, bool)
    for a in ([618, 3], [5, 640], [1, 2]):
        s = step(s, jnp.asarray(a, jnp.int32))
        any_done |= np.asarray(s.done) > 0
        assert s.obs.shape == (2, 640) and s.obs.dtype == jnp.float32
        np.testing.assert_allclose(
            np.exp(np.asarray(s.info["log_posterior"], np.float64)).sum(-1), 1.0, atol=1e-5)
    assert s.reward.shape == (2,) and s.reward.dtype == jnp.float32
    for i in range(2):  # an episode that ended early was auto-reset (its step count restarts)
        if not any_done[i]:
            assert int(s.info["steps"][i]) == 3 and int(s.pipeline_state.n_actions[i]) == 3
    assert set(s.metrics) >= {"target_bits", "mismatched_bits"}
    # auto-reset: push episode 0 to its last action; it ends and restarts from the first state
    ep = s.pipeline_state
    ep = ep.replace(n_actions=ep.n_actions.at[0].set(MAX_ACTIONS - 1),
                    cum_reward=ep.cum_reward.at[0].set(-100.0))
    s = step(s.replace(pipeline_state=ep), jnp.asarray([0, 0], jnp.int32))
    assert float(s.done[0]) == 1.0
    assert int(s.pipeline_state.n_actions[0]) == 0  # restored for the next episode
    assert float(s.pipeline_state.cum_reward[0]) == 0.0
    np.testing.assert_array_equal(s.obs[0], s.info["first_obs"][0])


def test_registration():
    e = brax.envs.get_environment("physim_mass", space=SPACE, conditions=CONDS, condition=1)
    assert isinstance(e, PhysimEnv) and e.target == "mass"
    f = brax.envs.get_environment("physim_force", space=SPACE, conditions=CONDS)
    assert isinstance(f, PhysimEnv) and f.target == "force"


def test_bad_input(env, rollout):
    with pytest.raises(ValueError):
        PhysimEnv("size", space=SPACE, conditions=CONDS)
    with pytest.raises(ValueError):
        PhysimEnv("mass", split="val")
    with pytest.raises(ValueError):
        PhysimEnv("mass", split="test", condition=20)
    with pytest.raises(ValueError):
        PhysimEnv("mass", space=SPACE, conditions=CONDS, condition=-1)
    with pytest.raises(ValueError):  # a truth outside the space
        PhysimEnv("mass", space=small_space(2, 2), conditions=CONDS)
    for bad in (3, -1):
        with pytest.raises(ValueError):
            env.start_world(bad)
    s = rollout[0]
    for bad in (645, -1, np.int64(700), jnp.int32(645)):
        with pytest.raises(ValueError):
            env.step(s, bad)
    with pytest.raises(TypeError):
        env.step(s, 1.5)


def test_reference_space_random_episode():
    # the README snippet (random policy, test condition 0, reference 32 x 32 space)
    import jax, numpy as np
    import physim.env  # noqa: F401  (registers "physim_mass" and "physim_force")
    from brax import envs
    env = envs.get_environment("physim_mass", split="test", condition=0)
    state, rng = env.reset(jax.random.PRNGKey(0)), np.random.default_rng(0)
    while not state.done:
        state = env.step(state, int(rng.integers(env.action_size)))
    print(int(state.info["n_actions"]), float(state.info["cum_reward"]), env.done_threshold)
    # checks
    assert state.obs.shape == (640,) and state.info["log_posterior"].shape == (1024,)
    assert env.initial_entropy == pytest.approx(5.0)
    n = int(state.info["n_actions"])
    assert 1 <= n <= MAX_ACTIONS
    assert float(state.info["cum_reward"]) >= env.done_threshold or n == MAX_ACTIONS
    np.testing.assert_allclose(np.exp(np.asarray(state.info["log_posterior"], np.float64)).sum(),
                               1.0, atol=1e-5)
    np.testing.assert_array_equal(state.info["true_masses"],
                                  env.space.masses[TEST.mass_index[0]])


def test_target_index_is_an_argument_one_program_for_both_tasks():
    """``with_target_index(i)`` with a traced ``i``: the mass env then steps as the force env
    does for i = 1 (reward, mismatched bits, belief summary order, stopping threshold), and
    the program it lowers to is the same text for a mass and a force env (so JAX's
    persistent cache compiles it once for both tasks). 2 x 8 hypotheses: the two tasks'
    thresholds and belief layouts differ, and the eager steps run the physics program of the
    module's 4 x 4 space (H = 16 either way)."""
    space = small_space(2, 8, seed=0)
    conds = make_condition_set(TEST.pos[:2], TEST.vel[:2], [0, 1], [1, 3], space)
    envs = {t: PhysimEnv(t, space=space, conditions=conds, condition=0,
                         observation="frames+belief") for t in O.TARGETS}
    assert [int(envs[t].target_index) for t in O.TARGETS] == [0, 1]
    assert envs["mass"].done_threshold != envs["force"].done_threshold
    s0 = envs["mass"].reset_to(0)
    shared = {t: jax.jit(lambda s, a, i, e=e: e.with_target_index(i).step(s, a))
              for t, e in envs.items()}
    a = jnp.int32(618)
    # the references step eagerly: both tasks' eager steps share one compiled physics
    # program (the observer's), where a jit of each env's step would compile two
    for i, t in enumerate(O.TARGETS):
        got = shared["mass"](s0, a, np.int32(i))
        want = envs[t].step(envs[t].reset_to(0), a)
        np.testing.assert_allclose(got.reward, want.reward, atol=1e-6)
        np.testing.assert_allclose(got.metrics["mismatched_bits"],
                                   want.metrics["mismatched_bits"], atol=1e-6)
        np.testing.assert_allclose(got.obs, want.obs, atol=1e-6)
        assert float(envs["mass"].with_target_index(np.int32(i)).task_threshold()) == \
            pytest.approx(envs[t].done_threshold)
    # the reward differs between the two indices (else the test shows nothing)
    assert float(shared["mass"](s0, a, np.int32(0)).reward) != \
        float(shared["mass"](s0, a, np.int32(1)).reward)
    for bad in (2, -1, "force", np.zeros(2, np.int32)):
        with pytest.raises((ValueError, TypeError)):
            envs["mass"].with_target_index(bad)
    text = {t: shared[t].lower(s0, a, np.int32(0)).as_text() for t in O.TARGETS}
    assert text["mass"] == text["force"]
    # with_target: the mass env re-targeted is the force env (host settings and steps), and
    # shares the mass env's reset table and program key
    force = envs["mass"].with_target("force")
    for attr in ("target", "target_index", "initial_entropy", "done_threshold"):
        assert getattr(force, attr) == getattr(envs["force"], attr), attr
    assert force.program_key is envs["mass"].program_key is not envs["force"].program_key
    assert force._reset_table() is envs["mass"]._reset_table()
    got = force.step(force.reset_to(0), a)
    want = envs["force"].step(envs["force"].reset_to(0), a)
    np.testing.assert_allclose(got.reward, want.reward, atol=1e-6)
    np.testing.assert_allclose(got.obs, want.obs, atol=1e-6)
    with pytest.raises(ValueError):
        envs["mass"].with_target("speed")
