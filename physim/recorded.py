"""The observer over recorded frames: score what a player saw, not what physim would simulate.

The environments' observer (``physim.observer``) simulates the observed world itself. A
recorded game (a person in the browser, the authors' recordings, another engine) already
holds the observation, so here every window's hypotheses start from the *recorded* state at
the window's start, follow the recorded controls (the held puck and the cursor, frame by
frame), and are compared with the recorded velocities by the same likelihood (docs/spec.md,
section 4: speeds and directions, ``ObserverConfig`` beta and variances, product or mean
pooling per window).

Windows: window w covers the steps from frame ``w * R`` to ``w * R + R`` (R =
``cfg_obs.resync_frames``), so a game of T frames has ``W = (T - 1) // R`` full windows; the
steps after the last full window are not scored. A recorded state carries no solver
warm-start impulses, so each window's worlds start fresh (zero impulses), as a new pybox2d
world would.

The posterior starts uniform and multiplies in each window's likelihood: after w windows it
is the log-softmax of the summed log-likelihoods of windows 1..w. No pruning: the record need
not come from physim's stepper, so the truth need not score exactly 0 (see "Pruning" in
``physim.observer``).

Public API: :func:`window_log_likelihoods` (jitted; batched over windows and hypotheses),
:func:`score_log` (a GameLog in, a :class:`RecordedScore` out) and :func:`world_preset` (the
world and hypothesis space a GameLog's ``world`` names).
"""

from __future__ import annotations

import dataclasses
import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np

from physim import bramley
from physim import observer as O
from physim.gamelog import GameLog
from physim.hypotheses import HypothesisSpace, reference_space
from physim.physics.config import WorldConfig
from physim.physics.state import N_PUCKS, PuckState
from physim.physics.stepper import rollout_flat

WORLDS = ("paper", bramley.NAME)
"""The world presets a GameLog may name: physim's (the paper's) and Bramley et al.'s."""


def world_preset(name: str) -> tuple[WorldConfig, HypothesisSpace]:
    """(WorldConfig, hypothesis space) of a world preset: "paper" -> the default world and the
    reference 1,024 hypotheses; "bramley2018" -> ``physim.bramley.WORLD`` and its 2,187.
    ValueError for any other name."""
    if name == "paper":
        return WorldConfig(), reference_space()
    if name == bramley.NAME:
        return bramley.WORLD, bramley.space()
    raise ValueError(f"unknown world preset {name!r}: expected one of {WORLDS}")


WINDOWS_PER_CALL = 8
"""Windows simulated together in one physics call (with all H hypotheses each): 8 x 2,187 =
17,496 worlds for the Bramley space. Results do not depend on it."""


def _chunk_errors(cfg: WorldConfig, start_pos, start_vel, held, cursor, obs_vel, hyp_masses,
                  hyp_forces):
    """C windows x H hypotheses. start_pos, start_vel [C, 4, 2]; held int32 [C, R];
    cursor [C, R, 2]; obs_vel [C, R, 4, 2]; hyp_masses [H, 4]; hyp_forces [H, 4, 4].
    Returns (sq_speed, sq_angle), each [C, H, 4]: the window sums over frames of the squared
    speed and wrapped direction differences."""
    c, r = held.shape
    h = hyp_masses.shape[0]
    rep = lambda a: jnp.broadcast_to(a[:, None], (c, h) + a.shape[1:]).reshape(  # noqa: E731
        (c * h,) + a.shape[1:])
    tile = lambda a: jnp.broadcast_to(a[None], (c,) + a.shape).reshape(  # noqa: E731
        (c * h,) + a.shape[1:])
    world = PuckState(pos=rep(start_pos), vel=rep(start_vel))
    _, (_, vel) = rollout_flat(cfg, world, tile(hyp_masses), tile(hyp_forces), rep(held),
                               rep(cursor))
    m, phi = O.speed_direction(vel.reshape(r, c, h, N_PUCKS, 2))  # [R, C, H, 4]
    m_obs, phi_obs = O.speed_direction(jnp.swapaxes(obs_vel, 0, 1))  # [R, C, 4]
    d_speed = jnp.square(m - m_obs[:, :, None])
    d_angle = jnp.square(O.wrap_angle(phi - phi_obs[:, :, None]))
    return jnp.sum(d_speed, 0), jnp.sum(d_angle, 0)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _window_log_likelihoods(cfg_world: WorldConfig, cfg_obs: O.ObserverConfig, pos, vel, held,
                            cursor, hyp_masses, hyp_forces):
    r = cfg_obs.resync_frames
    n_win = (pos.shape[0] - 1) // r
    n_call = -(-n_win // WINDOWS_PER_CALL)
    n_pad = n_call * WINDOWS_PER_CALL
    starts = jnp.minimum(jnp.arange(n_pad) * r, (n_win - 1) * r)  # padding repeats the last
    steps = starts[:, None] + jnp.arange(r)  # [n_pad, R]
    args = (pos[starts], vel[starts], held[steps], cursor[steps], vel[steps + 1])
    chunks = jax.tree_util.tree_map(
        lambda a: a.reshape((n_call, WINDOWS_PER_CALL) + a.shape[1:]), args)
    sq_speed, sq_angle = jax.lax.map(
        lambda a: _chunk_errors(cfg_world, *a, hyp_masses, hyp_forces), chunks)
    shape = lambda a: a.reshape((n_pad,) + a.shape[2:])[:n_win]  # noqa: E731
    # pool each window on its own: [W, 1, H, 4] -> [W, H]
    return O.pool_log_likelihood(cfg_obs, shape(sq_speed)[:, None], shape(sq_angle)[:, None])


def window_log_likelihoods(cfg_world: WorldConfig, cfg_obs: O.ObserverConfig,
                           space: HypothesisSpace, pos, vel, held, cursor) -> jax.Array:
    """Log-likelihood of every hypothesis in every window of a recorded game.

    pos, vel: [T, 4, 2] recorded frames; held: int [T] (0 none, k = puck k) and cursor
    [T, 2]: the controls of the step from frame t to t + 1 (NaN cursor entries are allowed
    where nothing is held). Returns float32 [W, H], W = (T - 1) // resync_frames.
    """
    pos = np.asarray(pos, np.float32)
    vel = np.asarray(vel, np.float32)
    held = np.asarray(held, np.int32)
    cursor = np.asarray(cursor, np.float32)
    t = pos.shape[0]
    chex.assert_shape([pos, vel], (t, N_PUCKS, 2))
    chex.assert_shape(held, (t,))
    chex.assert_shape(cursor, (t, 2))
    if held.min() < 0 or held.max() > N_PUCKS:
        raise ValueError(f"held must lie in 0..{N_PUCKS}, got {held.min()}..{held.max()}")
    if np.any(~np.isfinite(cursor[held > 0])):
        raise ValueError("cursor must be finite on every frame where a puck is held")
    if (t - 1) // cfg_obs.resync_frames < 1:
        raise ValueError(f"a recorded game needs more than {cfg_obs.resync_frames} frames "
                         f"(one window), got {t}")
    cursor = np.where(np.isfinite(cursor), cursor, 0.0).astype(np.float32)
    arrays = O.space_arrays(space)
    return _window_log_likelihoods(cfg_world, cfg_obs, jnp.asarray(pos), jnp.asarray(vel),
                                   jnp.asarray(held), jnp.asarray(cursor), arrays.masses,
                                   arrays.forces)


@dataclasses.dataclass(frozen=True, eq=False)
class RecordedScore:
    """The observer's belief over a recorded game, window by window (host-side numpy).

    log_likelihood: float32 [W, H]; log_posterior: float32 [W + 1, H] (row 0 the uniform
    prior, row w after w windows); frames: int [W + 1], the frame each row stands at
    (w * R); truth: int, the true hypothesis's flat index (-1 when the truth is not in the
    space).
    """

    log_likelihood: np.ndarray
    log_posterior: np.ndarray
    frames: np.ndarray
    truth: int

    def mass_force_marginals(self, space: HypothesisSpace):
        """(log mass marginal [W + 1, M], log force marginal [W + 1, F], or [W + 1, C] with
        force classes)."""
        lm, lf = O.space_marginals(jnp.asarray(self.log_posterior), space)
        return np.asarray(lm), np.asarray(lf)


def truth_index(space: HypothesisSpace, masses, forces) -> int:
    """The flat index of (masses [4], forces [4, 4]) in ``space``, or -1 if absent."""
    mi = np.flatnonzero(np.all(space.masses == np.asarray(masses, np.float32), axis=1))
    fi = np.flatnonzero(np.all(space.forces == np.asarray(forces, np.float32), axis=(1, 2)))
    if not (mi.size and fi.size):
        return -1
    return int(space.flat_index(mi[0], fi[0]))


def score_log(cfg_world: WorldConfig, cfg_obs: O.ObserverConfig, space: HypothesisSpace,
              log: GameLog) -> RecordedScore:
    """Score one recorded game: the belief after every window of its frames."""
    if not isinstance(log, GameLog):
        raise ValueError(f"score_log needs a physim.gamelog.GameLog, got {type(log).__name__}")
    ll = window_log_likelihoods(cfg_world, cfg_obs, space, log.pos, log.vel, log.held,
                                log.cursor)
    h = ll.shape[1]
    cum = jnp.concatenate([jnp.zeros((1, h), jnp.float32), jnp.cumsum(ll, 0)], 0)
    lp = jax.nn.log_softmax(cum, axis=-1)
    frames = np.arange(ll.shape[0] + 1) * cfg_obs.resync_frames
    return RecordedScore(log_likelihood=np.asarray(ll), log_posterior=np.asarray(lp),
                         frames=frames, truth=truth_index(space, log.masses, log.forces))
