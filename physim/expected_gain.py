"""The reward an action was *expected* to pay, from the simulations the observer already ran.

The environment's reward for an action is the drop of the target marginal's entropy when the
observation made under the one true hypothesis comes in: one draw of an outcome. Under the
agent's own belief the truth is any hypothesis h with probability p(h), so the action's
expected reward is

    G(a) = sum_h p(h) * [ H_target(p) - H_target(p_{a,h}) ],

the greedy planner's score (:mod:`agents.planning.planner`). A learner regressing on the realized
reward sees one noisy sample of G per transition; this module estimates G for the action that
was taken, from the worlds the observer simulated for it, so that a learner can regress on a
lower-variance target (the same mean: a Rao-Blackwellised reward).

How. The observer simulates every alive hypothesis along the taken action's cursor path, window
by window from the observed start state (:func:`physim.observer.simulate_log_likelihood` with
``features=True`` returns those speeds and directions). K truths t_1..t_K are drawn from the
belief before the action (with replacement, weight 1/K). For each, t_k's simulated windows
stand in for the observation: every alive hypothesis is scored against them with the observer's
own likelihood (the same per-frame errors, variances, beta and pooling; pruned hypotheses get
their episode-and-truth's smallest score, as in the observer), the belief is updated, and the
gain is the drop of the target marginal's entropy. G is the mean over the K truths.

What it approximates:

* Monte Carlo over truths: K draws (``n_truths``), unbiased for the sum over h given the
  windows;
* resync: the observer restarts every hypothesis from the *observed* state at each window.
  Had t_k been the truth, the windows after the first would have started from t_k's own
  state, not the observed one. The first window is exact; the later ones are t_k's worlds
  from the observed starts. For the truth itself (t_k = the true hypothesis) everything is
  exact: its windows are the observation bit for bit, and its gain is the realized reward.

Cost: no physics beyond the observer's (the features are written by its block loop); per
episode K x A x T x 4 squared differences of speeds and of directions (A the alive count).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from physim import observer as O


def sample_truths(key: jax.Array, log_posterior, n_truths: int):
    """K hypotheses drawn from the belief, with replacement: log_posterior [..., H] ->
    int32 [..., K] (each episode from its own key: ``key`` is split over the episodes)."""
    batch = log_posterior.shape[:-1]
    return jax.random.categorical(key, log_posterior, axis=-1,
                                  shape=(n_truths,) + batch).astype(jnp.int32).transpose(
        tuple(range(1, len(batch) + 1)) + (0,))


def truth_log_likelihoods(cfg_obs: O.ObserverConfig, speed, direction, alive, truths):
    """Every hypothesis' log-likelihood had each truth been the world observed.

    speed, direction float32 [..., W, H, R, 4] (the observer's simulated worlds); alive bool
    [..., H]; truths int32 [..., K]. Returns float32 [..., K, H]: for truth t_k, the observer's
    log p(o_{t_k} | h) with o_{t_k} the simulated windows of t_k (0 for h = t_k itself;
    hypotheses not alive get the smallest alive value of their row).
    """
    chex.assert_equal_shape([speed, direction])
    idx = truths[..., None, :, None, None]                               # [..., 1, K, 1, 1]
    t_speed = jnp.take_along_axis(speed, idx, axis=-3)                   # [..., W, K, R, 4]
    t_dir = jnp.take_along_axis(direction, idx, axis=-3)
    # [..., W, K, H, R, 4] differences, summed over the window's frames -> [..., W, K, H, 4]
    d_speed = jnp.square(speed[..., None, :, :, :] - t_speed[..., :, None, :, :])
    d_dir = jnp.square(O.wrap_angle(direction[..., None, :, :, :] - t_dir[..., :, None, :, :]))
    sq_speed = jnp.moveaxis(jnp.sum(d_speed, axis=-2), -4, -3)          # [..., K, W, H, 4]
    sq_dir = jnp.moveaxis(jnp.sum(d_dir, axis=-2), -4, -3)
    log_lik = O.pool_log_likelihood(cfg_obs, sq_speed, sq_dir)           # [..., K, H]
    alive = alive[..., None, :]
    floor = jnp.min(jnp.where(alive, log_lik, jnp.inf), axis=-1, keepdims=True)
    return jnp.where(alive, log_lik, floor)


def truth_gains(log_prior, truth_log_lik, n_masses: int, n_forces: int, mass_entropy,
                force_entropy, force_classes: int = 0):
    """(mass gain [..., K], force gain [..., K]), bits: under each truth, the drop of each
    marginal's entropy that the observer's update would give; from log_prior [..., H],
    truth_log_lik [..., K, H] and the entropies before the action [...]."""
    post = O.update_posterior(log_prior[..., None, :], truth_log_lik)    # [..., K, H]
    log_mass, log_force = O.marginals(post, n_masses, n_forces, force_classes)
    return (mass_entropy[..., None] - O.entropy_bits(log_mass),
            force_entropy[..., None] - O.entropy_bits(log_force))


def observe_action_expected(cfg_world, cfg_obs: O.ObserverConfig, space, obs_state, world_state,
                            true_masses, true_forces, obj, path, key: jax.Array,
                            n_truths: int):
    """:func:`physim.observer.observe_action` that also estimates the action's expected rewards.

    Arguments as there, plus key (a PRNG key for the K truths) and n_truths = K >= 1. The
    belief update, world and rewards are the observer's (the pruned block loop; see
    :func:`physim.observer.simulate_log_likelihood` with ``features``). Returns (new
    ObserverState, world state after the action, info) with info as ``observe_action``'s plus
    ``expected_reward_mass`` and ``expected_reward_force`` [...] (bits, the module docstring's
    G for each marginal) and ``truths`` int32 [..., K].
    """
    if isinstance(n_truths, bool) or not isinstance(n_truths, int) or n_truths < 1:
        raise ValueError(f"n_truths must be an int >= 1, got {n_truths!r}")
    O._check_configs(cfg_world, cfg_obs)
    space = O.space_arrays(space)
    chex.assert_shape(obs_state.log_posterior, (..., space.size))
    chex.assert_shape(path, (..., cfg_obs.n_frames, 2))
    final, observation, log_lik, alive, speed, direction = O.simulate_log_likelihood(
        cfg_world, cfg_obs, world_state, true_masses, true_forces, obj, path, space.masses,
        space.forces, obs_state.log_posterior, features=True)
    new_state, info = O._belief_step(space.n_masses, space.n_forces, obs_state, log_lik,
                                     space.force_classes)
    info["observation"] = observation
    truths = sample_truths(key, obs_state.log_posterior, n_truths)
    t_lik = truth_log_likelihoods(cfg_obs, speed, direction, alive, truths)
    g_mass, g_force = truth_gains(obs_state.log_posterior, t_lik, space.n_masses,
                                  space.n_forces, obs_state.mass_entropy,
                                  obs_state.force_entropy, space.force_classes)
    info.update(expected_reward_mass=jnp.mean(g_mass, -1),
                expected_reward_force=jnp.mean(g_force, -1), truths=truths)
    return new_state, final, info
