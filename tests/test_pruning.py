"""The observer's pruning (ObserverConfig.prune): the same rewards and marginals as the full
computation, prune=False is the full computation, and a pruned hypothesis never rises.

Small shapes only (4 x 4 hypotheses, one episode), so that the few programs compile quickly;
the reference space's test games are compared by ``experiments/dev/prune_benchmark.py``.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import physim
from physim import observer as O
from physim.actions import N_ACTIONS, decode_action
from physim.conditions import get_split
from physim.hypotheses import small_space

CFG = physim.WorldConfig()
SPACE = small_space(4, 4, seed=0)  # H = 16
ARRAYS = O.space_arrays(SPACE)
TEST = get_split("test")
# (test condition, true mass index, true force index)
CONDITIONS = [(0, 1, 2), (3, 3, 0), (7, 0, 3)]
N_ACTIONS_PER_GAME = 6


def _play(cfg_obs, cond, actions):
    """Observe ``actions`` one by one (E = 1): list of (belief before, belief after, info)."""
    k, mi, fi = cond
    st = O.init_observer(ARRAYS)
    ws = physim.PuckState(pos=jnp.asarray(TEST.pos[k]), vel=jnp.asarray(TEST.vel[k]))
    tm, tf = jnp.asarray(SPACE.masses[mi]), jnp.asarray(SPACE.forces[fi])
    cursor = jnp.zeros(2, jnp.float32)
    out = []
    for a in actions:
        obj, path = decode_action(a, cursor, cfg_obs.n_frames)
        cursor = path[-1]
        new, ws, info = O.observe_action(CFG, cfg_obs, ARRAYS, st, ws, tm, tf, obj, path)
        out.append((st, new, jax.tree_util.tree_map(np.asarray, info)))
        st = new
    return out


def _actions(i):
    return [int(a) for a in np.random.RandomState(40 + i).randint(N_ACTIONS,
                                                                   size=N_ACTIONS_PER_GAME)]


@functools.lru_cache(maxsize=None)
def _games(prune: bool, resync_frames: int = 10):
    cfg_obs = O.ObserverConfig(prune=prune, resync_frames=resync_frames)
    return [_play(cfg_obs, c, _actions(i)) for i, c in enumerate(CONDITIONS)]


def _marginals(log_posterior):
    lm, lf = O.marginals(jnp.asarray(log_posterior), SPACE.n_masses, SPACE.n_forces)
    return np.exp(np.asarray(lm, np.float64)), np.exp(np.asarray(lf, np.float64))


# 15: the last window is shorter (two more programs to compile, about 90 s: marked slow)
@pytest.mark.parametrize("resync_frames", [10, pytest.param(15, marks=pytest.mark.slow)])
def test_pruned_equals_full(resync_frames):
    n_pruned = 0
    for cond, pruned, full in zip(CONDITIONS, _games(True, resync_frames),
                                  _games(False, resync_frames)):
        h_true = SPACE.flat_index(cond[1], cond[2])
        for (old, p_new, p_info), (_, f_new, f_info) in zip(pruned, full):
            n_pruned += int(np.sum(~np.asarray(O._alive(old.log_posterior))))
            for key in ("reward_mass", "reward_force"):
                assert abs(float(p_info[key]) - float(f_info[key])) <= 1e-5, key
            for p_m, f_m in zip(_marginals(p_new.log_posterior),
                                _marginals(f_new.log_posterior)):
                assert 0.5 * np.abs(p_m - f_m).sum() <= 1e-6
            np.testing.assert_allclose(p_info["observation"], f_info["observation"],
                                       atol=1e-5)
            assert p_info["log_likelihood"][h_true] == 0.0  # the truth is reproduced exactly
            alive = np.asarray(O._alive(old.log_posterior))
            np.testing.assert_allclose(p_info["log_likelihood"][alive],
                                       f_info["log_likelihood"][alive], rtol=1e-5, atol=1e-4)
    assert n_pruned > 20  # the games did prune: most of the 16 hypotheses, most actions


def test_prune_false_is_the_full_computation():
    """prune=False simulates every hypothesis: its log-likelihoods are those of
    simulate_windows + pool_log_likelihood, also for the hypotheses far behind (which
    pruning gives the floor of the simulated ones instead)."""
    cfg_full, cfg_pruned = O.ObserverConfig(prune=False), O.ObserverConfig()
    k, mi, fi = CONDITIONS[0]
    _, old, _ = _games(False)[0][2]  # the belief after three actions: several far behind
    far = ~np.asarray(O._alive(old.log_posterior))
    assert far.sum() >= 3
    ws = physim.PuckState(pos=jnp.asarray(TEST.pos[k]), vel=jnp.asarray(TEST.vel[k]))
    tm, tf = jnp.asarray(SPACE.masses[mi]), jnp.asarray(SPACE.forces[fi])
    obj, path = decode_action(417, jnp.zeros(2), cfg_full.n_frames)
    _, _, sq_speed, sq_angle = O.simulate_windows(CFG, cfg_full, ws, tm, tf, obj, path,
                                                  ARRAYS.masses, ARRAYS.forces)
    want = np.asarray(O.pool_log_likelihood(cfg_full, sq_speed, sq_angle))
    _, _, info = O.observe_action(CFG, cfg_full, ARRAYS, old, ws, tm, tf, obj, path)
    np.testing.assert_allclose(info["log_likelihood"], want, rtol=1e-6)
    _, _, info_p = O.observe_action(CFG, cfg_pruned, ARRAYS, old, ws, tm, tf, obj, path)
    ll_p = np.asarray(info_p["log_likelihood"])
    np.testing.assert_allclose(ll_p[~far], want[~far], rtol=1e-5, atol=1e-4)
    np.testing.assert_array_equal(ll_p[far], ll_p[~far].min())
    assert not np.allclose(ll_p[far], want[far])  # pruning did change them


def test_inactive_episodes_simulate_nothing_and_change_nothing_else():
    """observe_action's ``active``: an inactive episode's hypotheses are not simulated
    (log-likelihood 0, the posterior as it was); the other episodes of the same call are
    bit for bit what they are without it. The same with prune=False."""
    befores = [_games(True)[i][2][0] for i in range(len(CONDITIONS))]  # beliefs after 2 actions
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    belief = stack(befores)
    ws = stack([physim.PuckState(pos=jnp.asarray(TEST.pos[k]), vel=jnp.asarray(TEST.vel[k]))
                for k, _, _ in CONDITIONS])
    tm = jnp.stack([jnp.asarray(SPACE.masses[mi]) for _, mi, _ in CONDITIONS])
    tf = jnp.stack([jnp.asarray(SPACE.forces[fi]) for _, _, fi in CONDITIONS])
    obj, path = decode_action(417, jnp.zeros(2), O.ObserverConfig().n_frames)
    obj, path = jnp.stack([obj] * 3), jnp.stack([path] * 3)
    active = jnp.asarray([True, False, True])
    for cfg_obs in (O.ObserverConfig(), O.ObserverConfig(prune=False)):
        # all active, given as an array: the same compiled program as the call below
        new_all, w_all, info_all = O.observe_action(CFG, cfg_obs, ARRAYS, belief, ws, tm, tf,
                                                    obj, path, active=jnp.ones(3, bool))
        new, w, info = O.observe_action(CFG, cfg_obs, ARRAYS, belief, ws, tm, tf, obj, path,
                                        active=active)
        ll = np.asarray(info["log_likelihood"])
        assert np.all(ll[1] == 0.0)
        assert np.any(np.asarray(info_all["log_likelihood"])[1] < -1.0)  # it would have moved
        np.testing.assert_allclose(new.log_posterior[1], belief.log_posterior[1], atol=1e-5)
        for a, b in zip(jax.tree_util.tree_leaves((new, info)),
                        jax.tree_util.tree_leaves((new_all, info_all))):
            np.testing.assert_array_equal(np.asarray(a)[[0, 2]], np.asarray(b)[[0, 2]])
        for a, b in zip(jax.tree_util.tree_leaves(w), jax.tree_util.tree_leaves(w_all)):
            np.testing.assert_array_equal(a, b)  # the observed worlds still move


def test_pruned_hypothesis_never_rises():
    checked = 0
    for game in _games(True):
        ever = np.zeros(SPACE.size, bool)
        for old, new, info in game:
            lp_old = np.asarray(old.log_posterior, np.float64)
            lp_new = np.asarray(new.log_posterior, np.float64)
            pruned = lp_old < lp_old.max() - O.PRUNE_MARGIN
            np.testing.assert_array_equal(pruned, ~np.asarray(O._alive(old.log_posterior)))
            assert np.all(pruned[ever])  # once pruned, pruned for good
            ever |= pruned
            ll = info["log_likelihood"]
            if pruned.any():
                assert np.all(ll[pruned] == ll[~pruned].min())
            # neither in absolute terms nor relative to the most probable hypothesis
            tol = 1e-6 * np.abs(lp_old) + 1e-6  # float32 rounding of values of -1e3
            assert np.all(lp_new[pruned] <= lp_old[pruned] + tol[pruned])
            gap_old, gap_new = lp_old.max() - lp_old, lp_new.max() - lp_new
            assert np.all(gap_new[pruned] >= gap_old[pruned] - tol[pruned])
            checked += int(pruned.sum())
    assert checked > 20


def test_prune_config():
    assert O.ObserverConfig().prune is True
    assert O.ObserverConfig(prune=False) != O.ObserverConfig()
    with pytest.raises(ValueError, match="prune"):
        O.ObserverConfig(prune="yes")
    # the bounds of PRUNE_MARGIN's docstring at H = 1,024: total variation 1.5 (H - 1) e^-m
    # under 1e-6, a reward (two marginal entropies, 32 cells) within 1e-5 bits
    tv = 1.5 * 1023 * np.exp(-O.PRUNE_MARGIN)
    bits = tv * np.log2(31) + tv * np.log2(1 / tv) - (1 - tv) * np.log2(1 - tv)
    assert tv < 1e-6 and 2 * bits < 1e-5
