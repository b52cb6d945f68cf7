"""The intrinsic rewards, computed from the predictor alone, and the agent's view of it.

Notation (:mod:`agents.curiosity.predictor`): each window w has a residual r_w = y_w - b_w
[16] and a latent map G_w [16, D]; the episode's windows so far give the latent's posterior
N(z, P^-1), P = lambda I + sum_w G_w^T G_w / sigma^2, z = P^-1 sum_w G_w^T r_w / sigma^2.
An action adds its W windows. With z- the posterior mean before the action (its earlier
windows) and z+ after it (those and the action's), the loss of a window under z is
``l_w(z) = mean over the 16 outputs of (r_w - G_w z)^2``, and

* ``prediction_error`` (Pathak et al. 2017) = mean over the action's W windows of
  l_w(z-): how badly the predictor, knowing what the episode showed before, predicted what
  the action produced;
* ``learning_progress`` (Oudeyer et al. 2007) = (1 / W) sum over the probe windows P of
  [l_w(z-) - l_w(z+)], P = every window of the episode so far, the action's included: how
  much better the predictor predicts the episode's own dynamics for having seen the action.
  An action whose windows carry no evidence about the latent (G_w = 0, say nothing moved
  and nothing interacts) leaves z+ = z-, so its progress is 0.

Both are computed with the predictor's current weights for every window (the weights change
between steps). The agent's input besides the frames is the predictor's episode state after
the last action (:func:`agent_features`): z, log(lambda x the posterior variances), the
cursor and the actions taken. :func:`expected_progress` is preplay's score of an action it
has not taken: the mean learning progress over outcomes drawn from the predictor itself.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from agents.curiosity import predictor as P
from agents.curiosity.windows import (EpisodeWindows, Windows, action_windows, add_action,
                                      frame_states)
from physim.env import MAX_ACTIONS


def _loss(r, g, z):
    """l_w(z) [..., N] for r [..., N, 16], g [..., N, 16, D], z [D]."""
    return jnp.mean((r - jnp.einsum("...nod,d->...no", g, z)) ** 2, -1)


def episode_rewards(cfg, r_old, g_old, m_old, r_new, g_new) -> dict:
    """Both rewards of one action (module docstring) from the residuals and latent maps of the
    episode's stored windows (r_old [N, 16], g_old [N, 16, D], m_old bool [N]: which hold an
    action) and of the action's (r_new [W, 16], g_new [W, 16, D]).

    Returns dict: prediction_error, learning_progress float32 []; mean z+ [D] and precision
    P+ [D, D] (the posterior after the action)."""
    prec_o, lin_o = P.window_stats(g_old, r_old, m_old, cfg.noise_var)
    prec_n, lin_n = P.window_stats(g_new, r_new, jnp.ones(r_new.shape[:-1], bool),
                                   cfg.noise_var)
    z_before, _ = P.posterior(prec_o, lin_o, cfg.prior_precision)
    z_after, p_after = P.posterior(prec_o + prec_n, lin_o + lin_n, cfg.prior_precision)
    w = r_new.shape[0]
    pe = jnp.mean(_loss(r_new, g_new, z_before))
    drop_old = (_loss(r_old, g_old, z_before) - _loss(r_old, g_old, z_after)) * m_old
    drop_new = _loss(r_new, g_new, z_before) - _loss(r_new, g_new, z_after)
    lp = (jnp.sum(drop_old) + jnp.sum(drop_new)) / w
    return dict(prediction_error=pe, learning_progress=lp, mean=z_after, precision=p_after)


def agent_features(cfg, mean, precision, cursor, n_actions) -> jax.Array:
    """The predictor's state as the agent reads it: float32 [2 D + 3] = z, log(lambda x
    diag(P^-1)) (0 under the prior, negative as the latent is learned), cursor / (6, 4),
    actions taken / 24."""
    var = jnp.diagonal(jnp.linalg.inv(precision), axis1=-2, axis2=-1)
    return jnp.concatenate([mean, jnp.log(var * cfg.prior_precision),
                            cursor / jnp.asarray([6.0, 4.0], jnp.float32),
                            jnp.asarray(n_actions, jnp.float32)[..., None] / MAX_ACTIONS], -1)


def prior_features(cfg, cursor, n_actions) -> jax.Array:
    """:func:`agent_features` of an episode with no windows yet (the prior)."""
    d = cfg.latent_size
    return agent_features(cfg, jnp.zeros((d,), jnp.float32),
                          cfg.prior_precision * jnp.eye(d, dtype=jnp.float32), cursor, n_actions)


def feature_size(cfg) -> int:
    return 2 * cfg.latent_size + 3


def step_rewards(cfg, params, episode: EpisodeWindows, new: Windows) -> dict:
    """:func:`episode_rewards` of one episode (unbatched) under predictor ``params``: the
    stored windows and the action's windows [W] through the network first."""
    net = P.net_of(cfg)
    tau = cfg.window_frames / 60.0
    flat = jax.tree.map(lambda a: jnp.reshape(a, (-1,) + a.shape[2:]), episode.windows)
    r_old, g_old = P.residuals(net, params, flat, tau)
    m_old = jnp.repeat(episode.valid, cfg.n_windows)
    r_new, g_new = P.residuals(net, params, new, tau)
    return episode_rewards(cfg, r_old, g_old, m_old, r_new, g_new)


def observe(cfg, params, episode: EpisodeWindows, last_frame, frames, cursor, action):
    """One action seen by the predictor (unbatched): its windows scored and stored.
    Returns (rewards dict of :func:`step_rewards`, the episode with the action's windows)."""
    new = action_windows(last_frame, frames, cursor, action, cfg.window_frames)
    out = step_rewards(cfg, params, episode, new)
    return out, add_action(episode, new)


def predicted_windows(cfg, params, mean, last_frame, cursor, action) -> Windows:
    """The windows of an action not taken, as the predictor expects them: each window starts
    where the predictor's mean (latent at ``mean``) ends the one before; the first starts at
    ``last_frame`` (the current true state). Their ``end`` is the mean prediction."""
    net = P.net_of(cfg)
    tau = cfg.window_frames / 60.0
    n = cfg.n_frames
    fake = jnp.zeros((n, last_frame.shape[0], 4), jnp.float32)
    w = action_windows(last_frame, fake, cursor, action, cfg.window_frames)   # cursor, held
    start = frame_states(last_frame)
    starts, ends = [], []
    for k in range(cfg.n_windows):
        wk = Windows(start=start, end=start, cursor=w.cursor[k], held=w.held[k])
        b, g = net.apply(params, wk)
        end = P.end_state(wk, b + g @ mean, tau)
        starts.append(start)
        ends.append(end)
        start = end
    return Windows(start=jnp.stack(starts), end=jnp.stack(ends), cursor=w.cursor, held=w.held)


def expected_progress(cfg, params, episode: EpisodeWindows, last_frame, cursor, actions,
                      key, n_samples: int = 8):
    """Preplay's score of candidate ``actions`` int32 [C] in one game: for each, the
    predictor's windows of it (:func:`predicted_windows`), then ``n_samples`` outcomes
    y = b + G z + noise with z drawn from the episode posterior and noise ~ N(0, sigma^2 I),
    each scored by :func:`episode_rewards`'s learning progress; float32 [C], their mean."""
    net = P.net_of(cfg)
    tau = cfg.window_frames / 60.0
    flat = jax.tree.map(lambda a: jnp.reshape(a, (-1,) + a.shape[2:]), episode.windows)
    r_old, g_old = P.residuals(net, params, flat, tau)
    m_old = jnp.repeat(episode.valid, cfg.n_windows)
    prec, lin = P.window_stats(g_old, r_old, m_old, cfg.noise_var)
    mean, p = P.posterior(prec, lin, cfg.prior_precision)
    chol = jnp.linalg.cholesky(p)

    def one(a, k):
        w = predicted_windows(cfg, params, mean, last_frame, cursor, a)
        b, g = net.apply(params, w)                                   # [W, 16], [W, 16, D]
        k_z, k_e = jax.random.split(k)
        eps_z = jax.random.normal(k_z, (n_samples, mean.shape[0]))
        z = mean + jax.scipy.linalg.solve_triangular(chol, eps_z.T, lower=True,
                                                     trans="T").T   # [S, D] ~ N(mean, P^-1)
        noise = jax.random.normal(k_e, (n_samples,) + b.shape) * jnp.sqrt(cfg.noise_var)
        y = b + jnp.einsum("wod,sd->swo", g, z) + noise              # [S, W, 16]
        lp = jax.vmap(lambda ys: episode_rewards(cfg, r_old, g_old, m_old, ys - b,
                                                 g)["learning_progress"])(y)
        return jnp.mean(lp)

    return jax.vmap(one)(actions, jax.random.split(key, actions.shape[0]))
