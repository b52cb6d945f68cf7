"""The Bayesian observer (docs/spec.md, section 4): physim.observer against a slow numpy reference,
and its invariants (normalisation, the true hypothesis never loses mass, rewards are entropy
drops, nothing is learnt from nothing), pooling, vmap over episodes, bad input.

Compilation dominates the run time (about 10 s per distinct physics batch shape on a 2-core
CPU), so the tests share a few shapes: 4 x 4 hypotheses (17 worlds per call), the same under
jit(vmap) with 2 episodes, the passive window (1 world), and the reference 32 x 32 space.
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import logsumexp

import physim
from physim import observer as O
from physim.actions import N_ACTIONS, decode_action
from physim.conditions import get_split
from physim.hypotheses import HypothesisSpace, reference_space, small_space

CFG = physim.WorldConfig()
OBS = O.ObserverConfig()
SPACE = small_space(4, 4, seed=0)  # H = 16
TEST = get_split("test")


def _condition(k, mass_index, force_index):
    """Start state of reference test condition k with a true hypothesis inside SPACE."""
    return dict(pos=TEST.pos[k], vel=TEST.vel[k], mi=mass_index, fi=force_index)


CONDITIONS = [_condition(0, 1, 2), _condition(3, 3, 0), _condition(7, 0, 3)]


def _actions(seed, n):
    return [int(a) for a in np.random.RandomState(seed).randint(N_ACTIONS, size=n)]


def run_episode(cfg_obs, space, cond, actions, passive=False):
    """Observe ``actions`` one by one (E = 1). Returns (passive observation or None, history
    of (state before, state after, info))."""
    arrays = O.space_arrays(space)
    st = O.init_observer(arrays)
    ws = physim.PuckState(pos=jnp.asarray(cond["pos"]), vel=jnp.asarray(cond["vel"]))
    tm = jnp.asarray(space.masses[cond["mi"]])
    tf = jnp.asarray(space.forces[cond["fi"]])
    first = None
    if passive:
        ws, first = O.observe_passive(CFG, cfg_obs, ws, tm, tf)
    cursor = jnp.zeros(2, jnp.float32)
    history = []
    for a in actions:
        obj, path = decode_action(a, cursor, cfg_obs.n_frames)
        cursor = path[-1]
        new, ws, info = O.observe_action(CFG, cfg_obs, arrays, st, ws, tm, tf, obj, path)
        history.append((st, new, jax.tree_util.tree_map(np.asarray, info)))
        st = new
    return first, history


@functools.lru_cache(maxsize=None)
def _episodes(pooling):
    cfg = O.ObserverConfig(pooling=pooling)
    return [run_episode(cfg, SPACE, c, _actions(10 + i, 8))[1] for i, c in enumerate(CONDITIONS)]


# --- numpy reference -----------------------------------------------------------------------


def _np_features(vel):
    vel = np.asarray(vel, np.float64)
    return np.hypot(vel[..., 0], vel[..., 1]), np.arctan2(vel[..., 1], vel[..., 0])


def _np_entropy_bits(p):
    p = p[p > 0]
    return float(-np.sum(p * np.log2(p)))


def _np_marginal_entropies(log_post, n_masses, n_forces):
    p = np.exp(np.asarray(log_post, np.float64) - logsumexp(log_post)).reshape(n_masses, n_forces)
    return _np_entropy_bits(p.sum(1)), _np_entropy_bits(p.sum(0))


def numpy_reference(cfg_obs, space, cond, actions):
    """The observer written out plainly: one hypothesis at a time, one frame at a time
    (physim.step is the physics), float64 likelihoods, both poolings.

    Returns dict: passive (the passive window's observed [m, phi, x, y]), and per action the
    log-likelihoods under "product" and "mean" [H], the posteriors [H] and marginal
    entropies (bits) under each pooling."""
    T, R = cfg_obs.n_frames, cfg_obs.resync_frames
    beta, vs, va = cfg_obs.beta, cfg_obs.var_speed, cfg_obs.var_angle
    hm, hf = space.flat_masses(), space.flat_forces()
    H, M, F = space.size, space.n_masses, space.n_forces
    tm, tf = space.masses[cond["mi"]], space.forces[cond["fi"]]
    s = physim.PuckState(pos=jnp.asarray(cond["pos"]), vel=jnp.asarray(cond["vel"]))
    passive = []
    for t in range(T):  # the passive window: nothing controlled, prior untouched
        s = physim.step(CFG, s, tm, tf, 0, np.zeros(2, np.float32))
        m, phi = _np_features(s.vel)
        passive.append(np.stack([m, np.mod(phi, 2 * np.pi), *np.asarray(s.pos, np.float64).T], -1))
    out = dict(passive=np.stack(passive), steps=[])
    log_post = {p: np.full(H, -math.log(H)) for p in O.POOLINGS}
    cursor = jnp.zeros(2, jnp.float32)
    for a in actions:
        obj, path = decode_action(a, cursor, T)
        cursor = path[-1]
        obj, path = int(obj), np.asarray(path)
        windows = [range(w, min(w + R, T)) for w in range(0, T, R)]
        err = np.zeros((len(windows), H, 4))  # per window, hypothesis and puck: sum of e[t, k]
        for w, frames in enumerate(windows):
            start = s  # the observed state, warm-start impulses included
            observed = []
            for t in frames:
                s = physim.step(CFG, s, tm, tf, obj, path[t])
                observed.append(_np_features(s.vel))
            for h in range(H):
                x = start
                for j, t in enumerate(frames):
                    x = physim.step(CFG, x, hm[h], hf[h], obj, path[t])
                    m, phi = _np_features(x.vel)
                    m_o, phi_o = observed[j]
                    dphi = np.arctan2(np.sin(phi - phi_o), np.cos(phi - phi_o))
                    err[w, h] += (m - m_o) ** 2 / vs + dphi**2 / va
        per_puck = -0.5 * beta * err
        log_lik = dict(product=per_puck.sum(axis=(0, 2)),
                       mean=(logsumexp(per_puck, axis=2) - math.log(4)).sum(axis=0))
        step = dict(log_lik=log_lik, posterior={}, entropies={})
        for p in O.POOLINGS:
            lp = log_post[p] + log_lik[p]
            log_post[p] = lp - logsumexp(lp)
            step["posterior"][p] = np.exp(log_post[p])
            step["entropies"][p] = _np_marginal_entropies(log_post[p], M, F)
        out["steps"].append(step)
    return out


def test_observer_matches_numpy_reference():
    cond = CONDITIONS[0]
    actions = [1, 233, 417]  # puck 1 up, then two eased throws (pucks 3 and 2)
    ref = numpy_reference(OBS, SPACE, cond, actions)
    for pooling in O.POOLINGS:
        first, history = run_episode(O.ObserverConfig(pooling=pooling), SPACE, cond, actions,
                                     passive=True)
        obs = np.asarray(first, np.float64)
        np.testing.assert_allclose(obs[..., [0, 2, 3]], ref["passive"][..., [0, 2, 3]], atol=1e-4)
        dphi = obs[..., 1] - ref["passive"][..., 1]
        np.testing.assert_allclose(np.arctan2(np.sin(dphi), np.cos(dphi)), 0.0, atol=1e-3)
        for (_, new, info), step in zip(history, ref["steps"]):
            np.testing.assert_allclose(info["log_likelihood"], step["log_lik"][pooling],
                                       rtol=1e-3, atol=1e-3)
            np.testing.assert_allclose(np.exp(np.asarray(new.log_posterior)),
                                       step["posterior"][pooling], atol=1e-4)
            h_mass, h_force = step["entropies"][pooling]
            assert abs(float(new.mass_entropy) - h_mass) < 1e-4
            assert abs(float(new.force_entropy) - h_force) < 1e-4
            assert abs(float(info["mass_entropy"]) - h_mass) < 1e-4
    # the actions were informative, and the two poolings differ
    last = ref["steps"][-1]["entropies"]
    assert last["product"][0] < math.log2(4) - 0.1
    assert not np.allclose(last["product"], last["mean"], atol=1e-3)


# --- invariants -----------------------------------------------------------------------------


@pytest.mark.parametrize("pooling", O.POOLINGS)
def test_posterior_normalised_and_true_hypothesis_never_loses(pooling):
    for cond, history in zip(CONDITIONS, _episodes(pooling)):
        h_true = SPACE.flat_index(cond["mi"], cond["fi"])
        for old, new, info in history:
            p_old = np.exp(np.asarray(old.log_posterior, np.float64))
            p_new = np.exp(np.asarray(new.log_posterior, np.float64))
            assert abs(p_new.sum() - 1.0) < 1e-5
            assert info["log_likelihood"].shape == (SPACE.size,)
            assert info["observation"].shape == (OBS.n_frames, 4, 4)
            # noise-free data: the truth is reproduced exactly, its likelihood is the largest
            assert info["log_likelihood"][h_true] == 0.0
            assert np.all(info["log_likelihood"] <= 0.0)
            assert p_new[h_true] >= p_old[h_true] * (1 - 1e-5)
        assert int(history[-1][1].n_updates) == len(history)


def test_rewards_are_entropy_drops():
    for history in _episodes("product"):
        for old, new, info in history:
            before = _np_marginal_entropies(old.log_posterior, SPACE.n_masses, SPACE.n_forces)
            after = _np_marginal_entropies(new.log_posterior, SPACE.n_masses, SPACE.n_forces)
            drop = dict(mass=before[0] - after[0], force=before[1] - after[1])
            for target, other in (("mass", "force"), ("force", "mass")):
                reward, mismatched = O.target_rewards(info, target)
                assert abs(float(reward) - drop[target]) < 1e-5
                assert abs(float(mismatched) - drop[other]) < 1e-5


def test_observation_features():
    history = _episodes("product")[0]
    obs = history[0][2]["observation"]
    assert np.all(obs[..., 0] >= 0.0)
    assert np.all((obs[..., 1] >= 0.0) & (obs[..., 1] < 2 * np.pi))
    lo, hi = 0.2, 5.8
    assert np.all((obs[..., 2] > lo) & (obs[..., 2] < hi))
    assert obs.dtype == np.float32
    np.testing.assert_array_equal(np.asarray(O.wrap_angle(jnp.float32(0.0))), 0.0)
    d = jnp.array([np.pi, -np.pi, 3 * np.pi / 2, -3 * np.pi / 2, 0.1], jnp.float32)
    w = np.asarray(O.wrap_angle(d))
    assert np.all((w > -np.pi - 1e-6) & (w <= np.pi + 1e-6))
    np.testing.assert_allclose(np.cos(w), np.cos(np.asarray(d)), atol=1e-6)


def test_staying_still_in_a_forceless_world_gives_zero_reward():
    # 4 mass vectors x 4 (identical, zero) force matrices: at rest and untouched, every
    # hypothesis predicts what is observed (nothing moves), so nothing is learnt.
    space = HypothesisSpace(masses=SPACE.masses, forces=np.zeros((4, 4, 4), np.float32))
    cond = dict(pos=np.array([[1.0, 1.0], [2.5, 1.2], [4.0, 2.8], [1.5, 3.0]], np.float32),
                vel=np.zeros((4, 2), np.float32), mi=2, fi=0)
    _, history = run_episode(OBS, space, cond, [0, 0])
    for old, new, info in history:
        assert abs(float(info["reward_mass"])) <= 1e-6
        assert abs(float(info["reward_force"])) <= 1e-6
        np.testing.assert_array_equal(info["log_likelihood"], 0.0)
        np.testing.assert_allclose(np.asarray(new.log_posterior), -math.log(16), atol=1e-6)
        np.testing.assert_array_equal(info["observation"][..., 0], 0.0)


def test_vmap_over_episodes_equals_loop():
    arrays = O.space_arrays(SPACE)
    conds = CONDITIONS[:2]
    actions = [_actions(20 + i, 3) for i in range(2)]
    loops = [run_episode(OBS, SPACE, c, a)[1] for c, a in zip(conds, actions)]

    step = jax.jit(jax.vmap(functools.partial(O.observe_action, CFG, OBS, arrays)))
    st = O.init_observer(arrays, batch_shape=(2,))
    ws = physim.PuckState(pos=jnp.asarray(np.stack([c["pos"] for c in conds])),
                          vel=jnp.asarray(np.stack([c["vel"] for c in conds]))
                          ).with_solver_state()  # one pytree structure: one compilation
    tm = jnp.asarray(np.stack([SPACE.masses[c["mi"]] for c in conds]))
    tf = jnp.asarray(np.stack([SPACE.forces[c["fi"]] for c in conds]))
    cursor = jnp.zeros((2, 2), jnp.float32)
    for t in range(3):
        obj, path = jax.vmap(decode_action)(jnp.array([a[t] for a in actions]), cursor)
        cursor = path[:, -1]
        st, ws, info = step(st, ws, tm, tf, obj, path)
        for e in range(2):
            _, want, want_info = loops[e][t]
            np.testing.assert_allclose(np.asarray(st.log_posterior[e]),
                                       np.asarray(want.log_posterior), atol=1e-5)
            for key in ("log_likelihood", "observation", "reward_mass", "reward_force"):
                np.testing.assert_allclose(np.asarray(info[key][e]), want_info[key], atol=1e-5,
                                           err_msg=key)


def test_reference_space_two_actions():
    space = reference_space()
    k = 0
    cond = dict(pos=TEST.pos[k], vel=TEST.vel[k], mi=int(TEST.mass_index[k]),
                fi=int(TEST.force_index[k]))
    h_true = space.flat_index(cond["mi"], cond["fi"])
    _, history = run_episode(OBS, space, cond, [233, 417])
    assert float(history[0][0].mass_entropy) == pytest.approx(5.0, abs=1e-5)
    assert O.initial_entropy(space, "force") == 5.0
    for old, new, info in history:
        lp = np.asarray(new.log_posterior, np.float64)
        assert lp.shape == (1024,)
        assert abs(np.exp(lp).sum() - 1.0) < 1e-5
        assert info["log_likelihood"][h_true] == 0.0
        assert lp[h_true] >= float(old.log_posterior[h_true]) - 1e-5
        before = _np_marginal_entropies(old.log_posterior, 32, 32)
        after = _np_marginal_entropies(lp, 32, 32)
        assert abs(float(info["reward_mass"]) - (before[0] - after[0])) < 1e-4
        assert abs(float(info["reward_force"]) - (before[1] - after[1])) < 1e-4
        summary = O.posterior_summary(new, 32, 32)
        assert summary["log_mass_marginal"].shape == (32,)
        assert summary["log_force_marginal"].shape == (32,)
    assert sum(float(i["reward_mass"]) for _, _, i in history) > 0.0


# --- configuration and bad input ----------------------------------------------------------------


def test_belief_from_log_posterior():
    """Any offset of the log weights gives the same normalised belief; zeros give the prior."""
    arrays = O.space_arrays(SPACE)
    prior = O.init_observer(arrays)
    zero = O.belief_from_log_posterior(np.full(arrays.size, 3.0), SPACE)
    np.testing.assert_allclose(zero.log_posterior, prior.log_posterior, rtol=1e-6)
    np.testing.assert_allclose([zero.mass_entropy, zero.force_entropy],
                               [prior.mass_entropy, prior.force_entropy], rtol=1e-6)
    lw = np.random.default_rng(0).normal(0.0, 2.0, (3, arrays.size))
    a, b = O.belief_from_log_posterior(lw, arrays), O.belief_from_log_posterior(lw - 5.0, arrays)
    np.testing.assert_allclose(np.exp(a.log_posterior).sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(a.log_posterior, b.log_posterior, atol=1e-5)
    lm, _ = O.marginals(a.log_posterior, arrays.n_masses, arrays.n_forces)
    np.testing.assert_allclose(a.mass_entropy, O.entropy_bits(lm), rtol=1e-6)
    assert a.mass_entropy.shape == (3,) and int(a.n_updates.sum()) == 0
    assert float(a.mass_entropy.min()) < 2.0 - 1e-3  # peaked: not the 2-bit prior
    with pytest.raises(ValueError, match="16 hypotheses"):
        O.belief_from_log_posterior(np.zeros(15), SPACE)


def test_config_validation():
    with pytest.raises(ValueError, match="pooling"):
        O.ObserverConfig(pooling="median")
    with pytest.raises(ValueError, match="resync_frames"):
        O.ObserverConfig(resync_frames=0)
    with pytest.raises(ValueError, match="var_speed"):
        O.ObserverConfig(var_speed=0.0)
    assert O.ObserverConfig(resync_frames=40).n_windows == 1
    assert O.ObserverConfig(resync_frames=15).n_windows == 3
    assert hash(O.ObserverConfig()) == hash(O.ObserverConfig())


def test_unknown_target_and_bad_input():
    info = dict(reward_mass=jnp.float32(1.0), reward_force=jnp.float32(2.0))
    assert O.target_rewards(info, "force") == (2.0, 1.0)
    for bad in ("masses", "Mass", None):
        with pytest.raises(ValueError, match="target"):
            O.target_rewards(info, bad)
        with pytest.raises(ValueError, match="target"):
            O.check_target(bad)
    arrays = O.space_arrays(SPACE)
    st = O.init_observer(arrays)
    ws = physim.PuckState(pos=jnp.asarray(TEST.pos[0]), vel=jnp.asarray(TEST.vel[0]))
    tm, tf = jnp.asarray(SPACE.masses[0]), jnp.asarray(SPACE.forces[0])
    short = jnp.ones((10, 2), jnp.float32)  # T must be cfg_obs.n_frames
    with pytest.raises(AssertionError):
        O.observe_action(CFG, OBS, arrays, st, ws, tm, tf, 1, short)
    with pytest.raises(ValueError, match="obj"):
        O.observe_action(CFG, OBS, arrays, st, ws, tm, tf, 7, jnp.ones((40, 2)))
    with pytest.raises(ValueError, match="ObserverConfig"):
        O.observe_action(CFG, CFG, arrays, st, ws, tm, tf, 1, jnp.ones((40, 2)))
    with pytest.raises(AssertionError):
        O.observe_action(CFG, OBS, O.space_arrays(small_space(2, 2)), st, ws, tm, tf, 1,
                         jnp.ones((40, 2)))
