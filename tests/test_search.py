"""Proposal and search (agents/planning/search.py), on a 4 x 4 space with 10-frame actions.

The scorer is checked against the EIG planner's (agents/planning/planner.py), which the planner's
tests check against the observer's own rewards: over the M most probable hypotheses the
search's gain is the planner's on a belief that holds only those M.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.planning import planner as P
from agents.planning import search as S
from agents.dqn.config import make_config, make_env
from physim import observer as O
from physim.actions import N_ACTIONS

N_FRAMES = 10
# actions that grab each puck, and two that grab none
ACTIONS = np.array([1, 2, 3, 4, 6, 7, 8, 9, 0, 5, 11, 13, 14, 16, 17, 19], np.int32)


@pytest.fixture(scope="module")
def env():
    return make_env(make_config("paper", task="mass", hypotheses="small:4x4",
                                n_frames=N_FRAMES), "test")


@functools.lru_cache(maxsize=None)
def _subset(cfg, cfg_world, cfg_obs):
    return jax.jit(lambda space, force, belief, world, actions, key: S.subset_gains(
        cfg, cfg_world, cfg_obs, space, force, belief, world, jnp.zeros(2), actions, key))


@functools.lru_cache(maxsize=None)
def _planner(cfg, cfg_world, cfg_obs):
    return jax.jit(lambda space, force, belief, world, actions, key: P.expected_gains(
        cfg, cfg_world, cfg_obs, space, force, belief, world, jnp.zeros(2), actions, key))


# one program each for all the tests (the target is traced)
PLANNER = P.PlannerConfig(top_k=1, n_candidates=16)
SUBSET = S.SearchConfig(proposals=4, hypotheses=5, top_k=1)


@pytest.mark.parametrize("target", ["mass", "force"])
def test_subset_is_the_most_probable_and_scored_alone(env, target):
    """With M < H the sub-space is the M most probable hypotheses, and the gain is the
    planner's on a belief that holds only them (the others at a log weight of -1e9, which
    the observer's pruning never simulates), with the same truth (the same tie-breaking key),
    on either target (a traced flag, one program). M = H is the case of no hypothesis left
    out (subset_gains has no branch for it), so this is also the whole space's check."""
    space = O.space_arrays(env.space)
    lp = np.random.default_rng(2).normal(0.0, 1.0, space.size)
    m = SUBSET.hypotheses
    top = np.argsort(-lp)[:m]
    key = jax.random.PRNGKey(0)
    force = jnp.asarray(target == "force")
    mine = _subset(SUBSET, env._cfg_world, env._cfg_obs)(
        space, force, O.belief_from_log_posterior(lp, space), env.start_world(1),
        jnp.asarray(ACTIONS), key)
    assert np.asarray(mine["hypotheses"]).tolist() == top.tolist()
    only = np.full(space.size, -1e9)
    only[top] = lp[top]
    theirs = _planner(PLANNER, env._cfg_world, env._cfg_obs)(
        space, force, O.belief_from_log_posterior(only, space), env.start_world(1),
        jnp.asarray(ACTIONS), key)
    np.testing.assert_allclose(np.asarray(mine["weights"]), np.asarray(theirs["weights"]),
                               rtol=1e-6)
    np.testing.assert_allclose(np.asarray(mine["gain"]), np.asarray(theirs["gain"]), atol=2e-5)
    assert np.ptp(np.asarray(mine["gain"])) > 1e-3  # the actions differ: a real comparison


def fixed_q(params, obs):
    """A stand-in Q-network: the same scores ``params`` [645] for every observation."""
    return jnp.broadcast_to(params, obs.shape[:-1] + params.shape)


@pytest.mark.slow
def test_policy_plays_the_best_proposal_and_skips_finished_games(env):
    """The policy simulates the network's N best actions and plays the one of largest gain
    (here the planner's own score of them, the search's over the whole 4 x 4 space); a
    finished game is skipped (action 0)."""
    q = np.full(N_ACTIONS, -1.0, np.float32)
    q[ACTIONS[:4]] = [4.0, 3.0, 2.0, 1.0]  # the network's four best, in order
    state = jax.tree_util.tree_map(lambda *x: jnp.stack(x), env.reset_to(0), env.reset_to(1))
    key = jax.random.PRNGKey(0)
    ep = state.pipeline_state
    space = O.space_arrays(env.space)
    one = lambda tree, i: jax.tree_util.tree_map(lambda x: x[i], tree)
    # all 16 scored in one call of the tests' program; each action's score is its own
    gains = [np.asarray(_planner(PLANNER, env._cfg_world, env._cfg_obs)(
        space, jnp.asarray(False), one(ep.belief, i), one(ep.world, i), jnp.asarray(ACTIONS),
        k)["gain"])[:4] for i, k in enumerate(jax.random.split(key, 2))]
    assert all(np.ptp(g) > 1e-3 for g in gains)
    pol = S.search_policy(env, fixed_q, jnp.asarray(q), proposals=4)
    assert pol.act is S.search_policy(env, fixed_q, jnp.zeros(N_ACTIONS), proposals=4).act
    act = jax.jit(pol.act)
    for done in ((0.0, 0.0), (0.0, 1.0)):
        a = np.asarray(act(pol.params, key, state.replace(done=jnp.asarray(done, jnp.float32))))
        assert a.dtype == np.int32 and a.shape == (2,)
        for i in range(2):
            assert a[i] == (0 if done[i] else ACTIONS[int(np.argmax(gains[i]))])


def test_bad_settings(env):
    for kw in (dict(proposals=0), dict(proposals=N_ACTIONS + 1), dict(hypotheses=0),
               dict(top_k=3, hypotheses=2), dict(proposals=2.0)):
        with pytest.raises(ValueError):
            S.SearchConfig(**kw)
    assert S.SearchConfig(hypotheses=64).on_space(16).hypotheses == 16
    with pytest.raises(ValueError):
        S.SearchConfig(hypotheses=64, top_k=20).on_space(16)


def test_cli_usage_errors(tmp_path, capsys):
    """evaluate and decision_cost refuse bad --search settings before building anything."""
    from experiments import decision_cost, evaluate

    cases = [(evaluate, ["--model", "random", "--task", "mass", "--out", str(tmp_path),
                         "--search", "4"]),
             (evaluate, ["--run", str(tmp_path), "--search", "0"]),
             (evaluate, ["--run", str(tmp_path), "--search", "4", "--search-hypotheses", "0"]),
             (decision_cost, ["--task", "mass", "--search", "0"]),
             (decision_cost, ["--task", "mass", "--search", "700"])]
    for module, argv in cases:
        with pytest.raises(SystemExit) as e:
            module.main(argv)
        assert e.value.code == 2
        assert "--search" in capsys.readouterr().err
