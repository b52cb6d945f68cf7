"""The Bayesian observer (docs/spec.md, section 4): likelihoods, posterior, marginals, entropies, rewards.

For one action of T frames the observed (true) world is simulated continuously; every
``resync_frames`` frames each hypothesis w restarts from the *observed* state at the start of
that window, warm-start impulses included, and follows the same cursor path. Hence the true
hypothesis reproduces the observation bit for bit and gets the largest possible likelihood
(log-likelihood 0). Per frame t and puck k the simulated and observed velocities are compared
through speed m = |v| and direction phi = atan2(vy, vx):

    e[t, k] = (m_sim - m_obs)^2 / var_speed + wrap(phi_sim - phi_obs)^2 / var_angle,

with wrap() into (-pi, pi]. With W windows (W = ceil(T / resync_frames)) and frames t in
window w:

* ``pooling="product"`` (paper Eq. 1, default):
      log p(o | w) = -(beta / 2) * sum_{t, k} e[t, k];
* ``pooling="mean"`` (the reference averaged per-puck likelihoods):
      log p(o | w) = sum_w log( (1/4) sum_k exp(-(beta / 2) * sum_{t in w} e[t, k]) ),
  i.e. per window the mean over pucks of each puck's likelihood over that window, windows
  multiplied. With ``resync_frames >= n_frames`` (one window, the reference's setting) this is
  exactly the reference's per-action mean of per-puck likelihoods.

The posterior over the H = M * F hypotheses (flat index h = mass_index * F + force_index) is
kept in log space and renormalised after every action (log-softmax). Marginals are taken with
logsumexp over the [M, F] reshaped posterior; entropies are in bits. The reward of an action is
the drop of the target marginal's entropy; the same drop of the other marginal is the
"mismatched" reward. Both are computed on every action; :func:`target_rewards` picks them.

Physics cost: one batched ``rollout_flat`` call per window covers, for every episode, the
observed world (row 0) and all H hypotheses (rows 1..H) together, i.e. E * (H + 1) worlds.
The windows run in a ``lax.scan``. Every array argument may carry leading episode axes (they
broadcast); under ``jax.vmap`` the physics uses its own batching rule (the batched call again,
as ``physim.stepper`` does) so that vmapping over episodes stays one flat physics batch with
real branches.

Pruning (``ObserverConfig.prune``, on by default; ``prune=False`` is the full computation).
An action simulates only the hypotheses whose log posterior is within ``PRUNE_MARGIN`` = 24
nats of the largest; the others keep a log posterior that cannot rise again. Why this is
exact: the observed world is simulated by this same stepper, and every hypothesis restarts
from the observed state at each window, so the true hypothesis reproduces the observation bit
for bit and scores log-likelihood 0, while every other score is <= 0 (a negative sum of
squares; with ``pooling="mean"`` the log of a mean of numbers <= 1). By induction the truth
always holds the largest log posterior (the uniform prior ties everything), so the gap
max - log p(h) of any hypothesis can only grow, and one more than the margin behind stays
behind for good, holding under e^-24 of the most probable one's mass. Pruned hypotheses get the smallest
log-likelihood among their episode's simulated ones, which keeps them at or below where they
were, both relative to the maximum (the truth gains 0, they gain <= 0) and in absolute terms
after renormalisation (log Z >= that floor). Exact and pruned posteriors then agree on the
alive hypotheses up to the normaliser, and differ on the pruned ones by less than their mass:
total variation (hence of each marginal) <= 1.5 (H - 1) e^-24 = 5.8e-8 for H = 1,024, a
reward's difference < 3.5e-6 bits (see PRUNE_MARGIN); float32 rounding of the features (ulps of a speed) dominates what is
measured (docs/observer.md). A truth that is itself pruned can only arise in the
planner, for a truth drawn from the top K of a belief with fewer than K alive: its weight is
under e^-24 and its pair's gain is not exact.

When it does not hold. With ``pooling="mean"`` the argument still holds, but the likelihood
is flat (a window costs at most log 4 nats if one puck is matched), so gaps grow slowly and
pruning saves little. If observations came from another engine (pybox2d, real data, noise)
or the truth were not one of the hypotheses, no hypothesis would score exactly 0, the
maximum could move, and a hypothesis 24 nats behind could catch up: pruning would then be
an approximation; use ``prune=False``. Within physim the observed world is always this
stepper's, and the environment's truth is always one of the hypotheses.

How it runs (:func:`_pruned_flat`). One ``lax.while_loop`` runs blocks of B worlds of
R frames each (B: the E observed worlds plus up to ``PRUNE_BLOCK_WORLDS`` = 512 hypotheses'
worlds, :func:`_one_kernel_block`), through one physics call site, so each program holds the
physics once. The first W blocks carry the observed worlds' windows one after another; every
(episode, window, alive hypothesis) is one independent world of R frames from that window's
observed start, placed in the first block that knows that start, and the loop runs only as
many blocks as the alive worlds fill (at least W), so a vmapped step (training's E episodes,
evaluation's games, the planner's truths x candidates) shrinks with the sum of its episodes'
alive counts, not with the largest. Alive hypotheses get the full computation's
log-likelihoods up to float rounding (same physics per world; the same sums). When the
windows do not tile the action (T not a multiple of R) the observed worlds run first, alone,
and the hypotheses in blocks after them (two copies of the physics).

Public API:

* :class:`ObserverConfig` (frozen, static), :class:`SpaceArrays` (hypotheses as arrays),
  :class:`ObserverState` (posterior and cached entropies);
* :func:`space_arrays`, :func:`init_observer`, :func:`observe_passive`, :func:`observe_action`,
  :func:`target_rewards`, :func:`check_target`; :data:`PRUNE_MARGIN`;
* building blocks: :func:`speed_direction`, :func:`wrap_angle`, :func:`observation_features`,
  :func:`simulate_windows`, :func:`simulate_log_likelihood`, :func:`pool_log_likelihood`,
  :func:`update_posterior`, :func:`marginals`, :func:`entropy_bits`, :func:`posterior_summary`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Union

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from physim.physics.batching import STATE_TRAILING, flatten_batch, self_batching
from physim.physics.config import WorldConfig
from physim.hypotheses import HypothesisSpace
from physim import trace_cache
from physim.physics.state import N_PUCKS, PuckState
from physim.physics.stepper import rollout_flat
from physim.physics.validation import check_inputs

POOLINGS = ("product", "mean")
TARGETS = ("mass", "force")
TWO_PI = 2.0 * math.pi
LN2 = math.log(2.0)


# --- configuration and state ----------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ObserverConfig:
    """Static settings of the observer (docs/spec.md, section 4). Hashable: a jit static argument.

    resync_frames: hypotheses restart from the observed state every this many frames
        (10 = 1/6 s, paper footnote 3; >= n_frames gives one window per action, the reference).
    beta: likelihood scale (1/50).
    var_speed, var_angle: the variances sigma_m^2 and sigma_phi^2 of Eq. 1.
    pooling: "product" (paper Eq. 1) or "mean" (reference; see the module docstring).
    n_frames: frames per action, T.
    prune: simulate only the hypotheses within :data:`PRUNE_MARGIN` nats of the most
        probable one (default; see "Pruning" in the module docstring); False simulates all H
        every action, the full computation, for comparison.
    """

    resync_frames: int = 10
    beta: float = 1.0 / 50.0
    var_speed: float = 0.2758276
    var_angle: float = 0.6542066
    pooling: str = "product"
    n_frames: int = 40
    prune: bool = True

    def __post_init__(self):
        if not isinstance(self.prune, (bool, np.bool_)):
            raise ValueError(f"ObserverConfig.prune must be a bool, got {self.prune!r}")
        if self.pooling not in POOLINGS:
            raise ValueError(f"ObserverConfig.pooling must be one of {POOLINGS}, "
                             f"got {self.pooling!r}")
        for name in ("resync_frames", "n_frames"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"ObserverConfig.{name} must be an int >= 1, got {v!r}")
        if not (math.isfinite(self.beta) and self.beta >= 0):
            raise ValueError(f"ObserverConfig.beta must be finite and >= 0, got {self.beta!r}")
        for name in ("var_speed", "var_angle"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ObserverConfig.{name} must be finite and > 0, got {v!r}")

    @property
    def window_frames(self) -> int:
        """Frames per window: min(resync_frames, n_frames)."""
        return min(self.resync_frames, self.n_frames)

    @property
    def n_windows(self) -> int:
        """W = ceil(n_frames / window_frames); the last window is shorter if it does not divide."""
        return -(-self.n_frames // self.window_frames)


@struct.dataclass
class SpaceArrays:
    """A HypothesisSpace as device arrays (a pytree; M and F are static).

    masses: float32 [H, 4] (row h = space.masses[h // F]); forces: float32 [H, 4, 4]
    (row h = space.forces[h % F]); n_masses = M, n_forces = F, H = M * F; force_classes:
    as HypothesisSpace.force_classes (0: the force marginal is over the F matrices).
    """

    masses: jax.Array
    forces: jax.Array
    n_masses: int = struct.field(pytree_node=False)
    n_forces: int = struct.field(pytree_node=False)
    force_classes: int = struct.field(pytree_node=False, default=0)

    @property
    def size(self) -> int:
        """H = M * F."""
        return self.n_masses * self.n_forces


@struct.dataclass
class ObserverState:
    """The observer's belief, for one episode (or any leading episode axes [...]).

    log_posterior: float32 [..., H], normalised (logsumexp over H is 0).
    mass_entropy, force_entropy: float32 [...], entropies of the two marginals, bits
        (cached: the next action's rewards are drops from these).
    n_updates: int32 [...], actions observed so far (the passive window does not count).
    """

    log_posterior: jax.Array
    mass_entropy: jax.Array
    force_entropy: jax.Array
    n_updates: jax.Array


def space_arrays(space: Union[HypothesisSpace, SpaceArrays]) -> SpaceArrays:
    """The flat hypothesis arrays of ``space`` (h = mass_index * F + force_index)."""
    if isinstance(space, SpaceArrays):
        return space
    if not isinstance(space, HypothesisSpace):
        raise ValueError(f"space must be a HypothesisSpace or SpaceArrays, "
                         f"got {type(space).__name__}")
    return SpaceArrays(masses=jnp.asarray(space.flat_masses(), jnp.float32),
                       forces=jnp.asarray(space.flat_forces(), jnp.float32),
                       n_masses=space.n_masses, n_forces=space.n_forces,
                       force_classes=space.force_classes)


def init_observer(space: Union[HypothesisSpace, SpaceArrays], batch_shape=()) -> ObserverState:
    """Uniform prior over the H hypotheses, with leading ``batch_shape`` episode axes."""
    arrays = space_arrays(space)
    batch_shape = tuple(batch_shape)
    h = arrays.size
    lp = jnp.full(batch_shape + (h,), -math.log(h), jnp.float32)
    return _summarise(lp, arrays.n_masses, arrays.n_forces, jnp.zeros(batch_shape, jnp.int32),
                      arrays.force_classes)


def belief_from_log_posterior(log_posterior, space: Union[HypothesisSpace, SpaceArrays]
                              ) -> ObserverState:
    """The belief with log weights ``log_posterior`` [..., H] (any finite offsets; they are
    normalised by a log-softmax) and its marginal entropies, as if after no update: for
    asking what a policy or the planner would do in a belief of one's choosing."""
    arrays = space_arrays(space)
    lp = jax.nn.log_softmax(jnp.asarray(log_posterior, jnp.float32), axis=-1)
    if lp.shape[-1:] != (arrays.size,):
        raise ValueError(f"log_posterior must end in the space's {arrays.size} hypotheses, "
                         f"got shape {lp.shape}")
    return _summarise(lp, arrays.n_masses, arrays.n_forces, jnp.zeros(lp.shape[:-1], jnp.int32),
                      arrays.force_classes)


# --- features ----------------------------------------------------------------------------


def speed_direction(vel):
    """Speed m = |v| and direction phi = atan2(vy, vx) in (-pi, pi]: [..., 2] -> ([...], [...])."""
    vx, vy = vel[..., 0], vel[..., 1]
    return jnp.sqrt(vx * vx + vy * vy), jnp.arctan2(vy, vx)


def wrap_angle(d):
    """Angles wrapped into (-pi, pi] (0 stays exactly 0): [...] -> [...]."""
    pi = jnp.float32(math.pi)
    return pi - jnp.mod(pi - d, jnp.float32(TWO_PI))


def observation_features(pos, vel):
    """The agent's observation: pos, vel [..., 4, 2] -> [..., 4, 4], per puck
    [m, phi in [0, 2 pi), x, y]."""
    m, phi = speed_direction(vel)
    two_pi = jnp.float32(TWO_PI)
    phi = jnp.where(phi < 0, phi + two_pi, phi)
    phi = jnp.where(phi >= two_pi, 0.0, phi)  # -tiny + 2 pi rounds to 2 pi in float32
    return jnp.concatenate([m[..., None], phi[..., None], pos], axis=-1)


# --- physics: all windows of one action -----------------------------------------------------

# The physics of many episodes runs in blocks of whole episodes of at most this many worlds
# (at least one episode), one block after another: with the reference space, one episode
# (1,025 worlds) per block. Results do not depend on it. Per world, a vmapped step over 16
# episodes in one block was slower than one episode alone; per-episode blocks keep each
# block's contacts few and alike (the hypotheses of an episode restart from the same state),
# which the contact solver's branches and on_subset's single pass exploit.
OBSERVER_BLOCK_WORLDS = 2048


def _simulate_flat(cfg: WorldConfig, window: int, world: PuckState, true_masses, true_forces,
                   obj, path, hyp_masses, hyp_forces):
    """Flat episodes: world [E, 4, 2] (impulses [E, ...]), true_masses [E, 4], true_forces
    [E, 4, 4], obj int32 [E], path [E, T, 2], hyp_masses [E, H, 4], hyp_forces [E, H, 4, 4].

    Returns (final world [E] with impulses, observation [E, T, 4, 4], sq_speed [E, W, H, 4],
    sq_angle [E, W, H, 4]): per window and puck the sums over the window's frames of
    (m_sim - m_obs)^2 and wrap(phi_sim - phi_obs)^2.
    """
    e, h = hyp_masses.shape[:2]
    g = h + 1  # row 0 of each episode: the observed world; rows 1..H: the hypotheses
    n_frames = path.shape[1]
    masses = jnp.concatenate([true_masses[:, None], hyp_masses], 1).reshape(e * g, N_PUCKS)
    forces = jnp.concatenate([true_forces[:, None], hyp_forces], 1).reshape(
        e * g, N_PUCKS, N_PUCKS)
    objs = jnp.broadcast_to(obj[:, None], (e, g)).reshape(e * g)

    def spread(a):  # [E, ...] -> [E * G, ...]: every row of an episode gets the same value
        return jnp.broadcast_to(a[:, None], (e, g) + a.shape[1:]).reshape((e * g,) + a.shape[1:])

    # blocks of whole episodes, about OBSERVER_BLOCK_WORLDS worlds each (see its comment)
    blk = max(1, min(cfg.block_size, OBSERVER_BLOCK_WORLDS) // g) * g
    cfg_run = dataclasses.replace(cfg, block_size=blk)

    def run_window(s_obs: PuckState, pw):  # pw [E, R, 2]
        r = pw.shape[1]
        final, (pos, vel) = rollout_flat(cfg_run, jax.tree_util.tree_map(spread, s_obs), masses,
                                         forces, objs, spread(pw))
        pos = pos.reshape(r, e, g, N_PUCKS, 2)
        vel = vel.reshape(r, e, g, N_PUCKS, 2)
        s_next = jax.tree_util.tree_map(lambda a: a.reshape((e, g) + a.shape[1:])[:, 0], final)
        sq_speed, sq_angle = _window_errors(vel)
        return s_next, (pos[:, :, 0], vel[:, :, 0], sq_speed, sq_angle)

    n_full, rest = divmod(n_frames, window)
    paths = path[:, :n_full * window].reshape(e, n_full, window, 2).swapaxes(0, 1)
    s, (pos, vel, sq_speed, sq_angle) = jax.lax.scan(run_window, world, paths)
    # [W, R, E, 4, 2] -> [E, W * R, 4, 2]; [W, E, H, 4] -> [E, W, H, 4]
    pos = jnp.moveaxis(pos, 2, 0).reshape(e, n_full * window, N_PUCKS, 2)
    vel = jnp.moveaxis(vel, 2, 0).reshape(e, n_full * window, N_PUCKS, 2)
    sq_speed, sq_angle = jnp.swapaxes(sq_speed, 0, 1), jnp.swapaxes(sq_angle, 0, 1)
    if rest:
        s, (p2, v2, ss2, sa2) = run_window(s, path[:, n_full * window:])
        pos = jnp.concatenate([pos, jnp.swapaxes(p2, 0, 1)], 1)
        vel = jnp.concatenate([vel, jnp.swapaxes(v2, 0, 1)], 1)
        sq_speed = jnp.concatenate([sq_speed, ss2[:, None]], 1)
        sq_angle = jnp.concatenate([sq_angle, sa2[:, None]], 1)
    return s, observation_features(pos, vel), sq_speed, sq_angle


def _window_errors(vel):
    """Per hypothesis and puck, the window's sums over frames of (m_sim - m_obs)^2 and
    wrap(phi_sim - phi_obs)^2: vel [R, E, G, 4, 2] (row 0 of G observed) -> [E, H, 4] x 2.

    The frames are summed one after another by an unrolled chain of adds, so that XLA fuses
    features, differences and sums into one loop; ``jnp.sum`` over the leading axis ran as
    separate, slow reduction kernels on CPU (a window of 16 episodes: 67 vs 111 ms, median,
    loaded 2-core machine). The two differ by float rounding only (relative 3e-7).
    """
    m, phi = speed_direction(vel)  # [R, E, G, 4]
    d_speed = jnp.square(m[:, :, 1:] - m[:, :, :1])
    d_angle = jnp.square(wrap_angle(phi[:, :, 1:] - phi[:, :, :1]))
    sq_speed = functools.reduce(jnp.add, [d_speed[r] for r in range(vel.shape[0])])
    sq_angle = functools.reduce(jnp.add, [d_angle[r] for r in range(vel.shape[0])])
    return sq_speed, sq_angle


# trailing (non-episode) ranks of the inputs, in argument order (PuckState leaves in field order)
_IN_TRAILING = (STATE_TRAILING, 1, 2, 0, 2, 2, 3)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _simulate_any(cfg: WorldConfig, window: int, world, true_masses, true_forces, obj, path,
                  hyp_masses, hyp_forces):
    """_simulate_flat for any leading episode axes (numpy broadcasting between arguments)."""
    args = (world, true_masses, true_forces, obj, path, hyp_masses, hyp_forces)
    batch, flat = flatten_batch(args, jax.tree_util.tree_leaves(_IN_TRAILING))
    out = _simulate_flat(cfg, window, *flat)
    return jax.tree_util.tree_map(lambda a: a.reshape(batch + a.shape[1:]), out)


@functools.lru_cache(maxsize=None)
def _simulate_fn(cfg: WorldConfig, window: int):
    """_simulate_any with a vmap rule: a vmapped call is the same call with one more episode
    axis (a plain vmap would turn the physics' lax.cond branches into selects: slow to compile
    and to run)."""
    return self_batching(functools.partial(_simulate_any, cfg, window),
                         jax.tree_util.tree_leaves(_IN_TRAILING))


def simulate_windows(cfg_world: WorldConfig, cfg_obs: ObserverConfig, world_state: PuckState,
                     true_masses, true_forces, obj, path, hyp_masses, hyp_forces):
    """The physics of one action for the observed world and all hypotheses (traceable).

    world_state: PuckState [..., 4, 2] (warm-start impulses used if present); true_masses
    [..., 4]; true_forces [..., 4, 4]; obj int [...]; path [..., T, 2] with T = cfg_obs.n_frames;
    hyp_masses [..., H, 4]; hyp_forces [..., H, 4, 4]. Leading axes broadcast.

    Returns (world state after the T frames [...] with impulses, observation [..., T, 4, 4],
    sq_speed [..., W, H, 4], sq_angle [..., W, H, 4]), see :func:`_simulate_flat`.
    """
    args = (world_state.with_solver_state(), jnp.asarray(true_masses, jnp.float32),
            jnp.asarray(true_forces, jnp.float32), jnp.asarray(obj, jnp.int32),
            jnp.asarray(path, jnp.float32), jnp.asarray(hyp_masses, jnp.float32),
            jnp.asarray(hyp_forces, jnp.float32))
    return _simulate_fn(cfg_world, cfg_obs.window_frames)(*args)


# --- pruning: only the hypotheses that can still matter --------------------------------------

PRUNE_MARGIN = 24.0
"""Nats: with ``ObserverConfig.prune`` an action simulates only the hypotheses whose log
posterior is within this margin of the largest. A hypothesis further behind holds less than
e^-24 = 3.8e-11 of the most probable one's mass, all of them together (at most H - 1 = 1,023)
less than 3.9e-8. The pruned and full posteriors then differ by at most 1.5 x that in total
variation (5.8e-8, so does each marginal: the requirement is 1e-6), and a marginal's entropy
(32 cells) by at most T log2(31) + h2(T) = 1.8e-6 bits (Fannes-Audenaert, T the total
variation), a reward, the difference of two entropies, by 3.5e-6 bits (requirement 1e-5).
The smallest margin meeting both at H = 1,024 is 22.9 nats; 20 nats would not guarantee
them. Each nat more costs 1.2-1.5% more of the simulations under random play."""

PRUNE_BLOCK_WORLDS = 512
"""Hypothesis worlds per physics call of the pruned path (its static buffer capacity). It does
not change results (each world is independent of the others in its block); 512 ran a
24-episode step 7-10% faster than 1,024 and 256 on one core (docs/observer.md)."""


def _observed_windows(cfg: WorldConfig, window: int, world: PuckState, true_masses, true_forces,
                      obj, path):
    """The observed worlds alone, window by window: world [E, 4, 2] (impulses [E, ...]) ...
    path [E, T, 2]. Returns (final world [E], window starts PuckState [W, E, ...] (the state
    each window's hypotheses restart from, impulses included), pos, vel [E, T, 4, 2])."""
    e, n_frames = path.shape[:2]
    if e == 1:  # XLA compiles a batch of one world differently: float rounding would differ
        two = lambda a: jnp.concatenate([a, a], 0)  # noqa: E731
        final, starts, pos, vel = _observed_windows(
            cfg, window, jax.tree_util.tree_map(two, world), two(true_masses),
            two(true_forces), two(obj), two(path))
        return jax.tree_util.tree_map(lambda a: a[:1], final), jax.tree_util.tree_map(
            lambda a: a[:, :1], starts), pos[:1], vel[:1]
    cfg_run = dataclasses.replace(cfg, block_size=e)
    n_full, rest = divmod(n_frames, window)

    def run_window(s: PuckState, pw):  # pw [E, R, 2]
        final, (pos, vel) = rollout_flat(cfg_run, s, true_masses, true_forces, obj, pw)
        return final, (s, pos, vel)  # pos, vel [R, E, 4, 2]

    paths = path[:, :n_full * window].reshape(e, n_full, window, 2).swapaxes(0, 1)
    s, (starts, pos, vel) = jax.lax.scan(run_window, world, paths)
    # [W, R, E, 4, 2] -> [E, W * R, 4, 2]
    pos = jnp.moveaxis(pos, 2, 0).reshape(e, n_full * window, N_PUCKS, 2)
    vel = jnp.moveaxis(vel, 2, 0).reshape(e, n_full * window, N_PUCKS, 2)
    if rest:
        start = s
        s, (_, p2, v2) = run_window(s, path[:, n_full * window:])
        starts = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]], 0),
                                        starts, start)
        pos = jnp.concatenate([pos, jnp.swapaxes(p2, 0, 1)], 1)
        vel = jnp.concatenate([vel, jnp.swapaxes(v2, 0, 1)], 1)
    return s, starts, pos, vel


def _one_kernel_block(e: int, h: int) -> int:
    """The block size B of :func:`_pruned_one_kernel` for E episodes of H hypotheses: the E
    observed worlds and up to ``PRUNE_BLOCK_WORLDS`` hypotheses' worlds, each part rounded
    up to a multiple of 16 worlds."""
    r16 = lambda x: 16 * -(-x // 16)  # noqa: E731
    return r16(e) + min(PRUNE_BLOCK_WORLDS, r16(e * h))


def _pruned_one_kernel(cfg: WorldConfig, window: int, world: PuckState, true_masses,
                       true_forces, obj, path, hyp_masses, hyp_forces, log_prior, active,
                       features: bool = False):
    """:func:`_pruned_flat` when the windows tile the action (T = W * R): the observed worlds
    and the hypotheses' worlds share one physics call site, so the program holds one copy of
    the physics.

    One ``lax.while_loop`` runs blocks of B worlds (:func:`_one_kernel_block`), each one
    ``rollout_flat`` of R frames. Block j < W starts with the E
    observed worlds' window j, from the state window j - 1 left (the input world for j = 0);
    the rest of its rows, and every row of the blocks after the W-th, are (episode, window,
    alive hypothesis) worlds of R frames from that window's observed start. A window's
    hypotheses are placed in window order, none in a block before its own window's (whose
    observed start is not known until then); a hypothesis in the block of its own window
    reads that block's observed velocities. The loop runs max(W, the blocks the alive worlds
    fill) blocks. Every world is independent of the others in its block, so where a world
    runs does not change what it computes."""
    e, h = hyp_masses.shape[:2]
    n_frames = path.shape[1]
    n_windows = n_frames // window
    blk = _one_kernel_block(e, h)
    cap0 = blk - e  # hypothesis rows in each of the first W blocks
    path_w = path.reshape(e, n_windows, window, 2)

    alive = _alive(log_prior) & active[:, None]  # [E, H]
    n = e * n_windows * h  # hypothesis worlds, [E, W, H] order
    n_alive = jnp.sum(alive, dtype=jnp.int32)  # per window (the same in every window)
    rank = jnp.cumsum(alive.reshape(-1), dtype=jnp.int32) - 1  # [E * H], e-major
    # first position of each window in the hypotheses' slot order: positions p < W * cap0 lie
    # in blocks p // cap0 (after their E observed rows), later ones fill whole blocks
    first = jnp.asarray([w * cap0 for w in range(n_windows)], jnp.int32)
    starts_at = [jnp.int32(0)]
    for w in range(1, n_windows):
        starts_at.append(jnp.maximum(starts_at[-1] + n_alive, first[w]))
    starts_at = jnp.stack(starts_at)  # [W]
    pos_in = starts_at[None, :, None] + rank.reshape(e, 1, h)  # [E, W, H]
    head = n_windows * cap0
    block_of = jnp.where(pos_in < head, pos_in // max(cap0, 1),
                         n_windows + (pos_in - head) // blk)
    lane = jnp.where(pos_in < head, e + pos_in % max(cap0, 1), (pos_in - head) % blk)
    n_blocks = n_windows + -(-n // blk)  # static capacity (all alive, no gaps needed)
    rows = jnp.broadcast_to(alive[:, None, :], (e, n_windows, h)).reshape(n)
    slot = (block_of * blk + lane).reshape(n)
    order = jnp.full((n_blocks * blk,), n, jnp.int32).at[jnp.where(rows, slot, n_blocks * blk)
                                                         ].set(jnp.arange(n, dtype=jnp.int32),
                                                               mode="drop")
    last = starts_at[-1] + n_alive - 1  # the last alive position (-1 if none)
    last_block = jnp.where(last < head, last // max(cap0, 1), n_windows + (last - head) // blk)
    run_blocks = jnp.maximum(n_windows, jnp.where(n_alive > 0, last_block + 1, 0))
    cfg_blk = dataclasses.replace(cfg, block_size=blk)
    lanes = jnp.arange(blk, dtype=jnp.int32)
    obs_lane = lanes < e

    def body(carry):
        k, starts, obs_vel, obs_pos, final, sq_speed, sq_angle = carry[:7]
        idx = jax.lax.dynamic_slice(order, (k * blk,), (blk,))
        is_obs = obs_lane & (k < n_windows)
        i = jnp.minimum(idx, n - 1)  # padding reads a real row; its results are dropped
        ei, wi, hi = i // (n_windows * h), (i // h) % n_windows, i % h
        ei = jnp.where(is_obs, jnp.minimum(lanes, e - 1), ei)
        wi = jnp.where(is_obs, jnp.minimum(k, n_windows - 1), wi)
        s0 = jax.tree_util.tree_map(lambda a: a[wi, ei], starts)
        pick = lambda o, hyp: jnp.where(  # noqa: E731
            is_obs.reshape((blk,) + (1,) * (o.ndim - 1)), o, hyp)
        masses = pick(true_masses[ei], hyp_masses[ei, hi])
        forces = pick(true_forces[ei], hyp_forces[ei, hi])
        # the block's inputs as plain arrays: without the barrier XLA fuses their gathers
        # and selects into the physics' own loops
        s0, masses, forces, o, pw = jax.lax.optimization_barrier(
            (s0, masses, forces, obj[ei], path_w[ei, wi]))
        fin, (p, v) = rollout_flat(cfg_blk, s0, masses, forces, o, pw, pos_lanes=e)
        # the observed worlds' window k: its velocities, and the next window's start
        def record(bufs):
            starts, obs_vel, obs_pos, final = bufs
            nxt = jax.tree_util.tree_map(lambda a: a[:e], fin)
            kn = jnp.minimum(k + 1, n_windows - 1)
            starts = jax.tree_util.tree_map(
                lambda buf, x: buf.at[kn].set(jnp.where(k + 1 < n_windows, x, buf[kn])),
                starts, nxt)
            final = jax.tree_util.tree_map(
                lambda buf, x: jnp.where(k == n_windows - 1, x, buf), final, nxt)
            return (starts, obs_vel.at[k].set(v[:, :e]), obs_pos.at[k].set(p), final)

        starts, obs_vel, obs_pos, final = jax.lax.cond(
            k < n_windows, record, lambda b: b, (starts, obs_vel, obs_pos, final))
        m, phi = speed_direction(v)  # [R, B, 4]
        m_o, phi_o = speed_direction(jnp.moveaxis(obs_vel[wi, :, ei], 1, 0))
        d_speed = jnp.square(m - m_o)
        d_angle = jnp.square(wrap_angle(phi - phi_o))
        # frames summed one after another, as _window_errors does
        ss = functools.reduce(jnp.add, [d_speed[r] for r in range(window)])
        sa = functools.reduce(jnp.add, [d_angle[r] for r in range(window)])
        out = (k + 1, starts, obs_vel, obs_pos, final, sq_speed.at[idx].set(ss, mode="drop"),
               sq_angle.at[idx].set(sa, mode="drop"))
        if features:
            put = lambda buf, x: buf.at[idx].set(jnp.swapaxes(x, 0, 1), mode="drop")  # noqa: E731
            out += (put(carry[7], m), put(carry[8], phi))
        return out

    world = world.with_solver_state()
    starts0 = jax.tree_util.tree_map(
        lambda a: jnp.broadcast_to(a[None], (n_windows,) + a.shape), world)
    zeros = jnp.zeros((n, N_PUCKS), jnp.float32)
    obs0 = jnp.zeros((n_windows, window, e, N_PUCKS, 2), jnp.float32)
    init = (jnp.int32(0), starts0, obs0, obs0, world, zeros, zeros)
    if features:
        init += (jnp.zeros((n, window, N_PUCKS), jnp.float32),) * 2
    res = jax.lax.while_loop(lambda c: c[0] < run_blocks, body, init)
    # [W, R, E, 4, 2] -> [E, T, 4, 2]
    pos = jnp.moveaxis(res[3], 2, 0).reshape(e, n_frames, N_PUCKS, 2)
    vel = jnp.moveaxis(res[2], 2, 0).reshape(e, n_frames, N_PUCKS, 2)
    shape = (e, n_windows, h, N_PUCKS)
    out = (res[4], observation_features(pos, vel), res[5].reshape(shape),
           res[6].reshape(shape), alive)
    if features:
        fshape = (e, n_windows, h, window, N_PUCKS)
        out += (res[7].reshape(fshape), res[8].reshape(fshape))
    return out


def _alive(log_prior):
    """bool [..., H]: the hypotheses within PRUNE_MARGIN nats of the largest log posterior."""
    top = jnp.max(log_prior, axis=-1, keepdims=True)
    return log_prior >= top - jnp.float32(PRUNE_MARGIN)


def _pruned_flat(cfg: WorldConfig, window: int, world: PuckState, true_masses,
                 true_forces, obj, path, hyp_masses, hyp_forces, log_prior, active,
                 features: bool = False):
    """Flat episodes as in :func:`_simulate_flat`, plus log_prior [E, H] (normalised or not)
    and active bool [E] (an inactive episode simulates no hypothesis).

    Returns (final world [E] with impulses, observation [E, T, 4, 4], sq_speed and sq_angle
    [E, W, H, 4] (zeros where not simulated), alive bool [E, H]; the simulated ones). Alive
    hypotheses get the sums of the full computation up to float rounding (same physics per
    world, same features, same order of the sums; a block's other worlds can move the last
    bits); :func:`_pruned_log_likelihood` makes them
    log-likelihoods. The likelihood's settings are not arguments, so every ObserverConfig
    with the same windows shares this program. With ``features`` also (speed, direction)
    float32 [E, W, H, R, 4] x 2: each alive hypothesis' simulated speeds and directions per
    window and frame (zeros for pruned hypotheses and for frames past T); the rest of the
    computation is unchanged.

    Layout: when the W windows tile the action, :func:`_pruned_one_kernel` (one physics call
    site for the observed worlds and the hypotheses). Otherwise the E observed worlds run
    first, alone (W windows; the state at each window's start is kept), and then every
    (episode, window, alive hypothesis) is one world of R frames from that window's observed
    start, ``PRUNE_BLOCK_WORLDS`` at a time, in a ``lax.while_loop`` that runs only as many
    blocks as there are alive worlds; errors are scattered back into [E, W, H, 4] buffers.
    """
    e, h = hyp_masses.shape[:2]
    n_frames = path.shape[1]
    if n_frames % window == 0:
        return _pruned_one_kernel(cfg, window, world, true_masses, true_forces, obj, path,
                                  hyp_masses, hyp_forces, log_prior, active, features)
    n_windows = -(-n_frames // window)
    final, starts, pos, vel = _observed_windows(cfg, window, world, true_masses, true_forces,
                                                obj, path)
    observation = observation_features(pos, vel)

    # the last window may be shorter: pad to W * R frames; frames past T do not count (the
    # physics is causal, so the frames before them are unchanged)
    pad = n_windows * window - n_frames
    if pad:
        path = jnp.concatenate([path, jnp.repeat(path[:, -1:], pad, 1)], 1)
        vel = jnp.concatenate([vel, jnp.repeat(vel[:, -1:], pad, 1)], 1)
    path_w = path.reshape(e, n_windows, window, 2)
    vel_w = vel.reshape(e, n_windows, window, N_PUCKS, 2)
    lengths = jnp.asarray([min(window, n_frames - w * window) for w in range(n_windows)],
                          jnp.int32)

    alive = _alive(log_prior) & active[:, None]  # [E, H]
    n = e * n_windows * h
    rows = jnp.broadcast_to(alive[:, None, :], (e, n_windows, h)).reshape(n)
    blk = max(2, min(PRUNE_BLOCK_WORLDS, n))  # not one world: see _observed_windows
    n_blocks = -(-n // blk)
    count = jnp.sum(rows, dtype=jnp.int32)
    slot = jnp.cumsum(rows, dtype=jnp.int32) - 1
    order = jnp.full((n_blocks * blk,), n, jnp.int32).at[jnp.where(rows, slot, n_blocks * blk)
                                                         ].set(jnp.arange(n, dtype=jnp.int32),
                                                               mode="drop")
    cfg_blk = dataclasses.replace(cfg, block_size=blk)

    def body(carry):
        k, sq_speed, sq_angle = carry[:3]
        idx = jax.lax.dynamic_slice(order, (k * blk,), (blk,))
        i = jnp.minimum(idx, n - 1)  # padding reads a real row; its results are dropped
        ei, wi, hi = i // (n_windows * h), (i // h) % n_windows, i % h
        s0 = jax.tree_util.tree_map(lambda a: a[wi, ei], starts)
        _, (_, v) = rollout_flat(cfg_blk, s0, hyp_masses[ei, hi], hyp_forces[ei, hi], obj[ei],
                                 path_w[ei, wi])  # v [R, B, 4, 2]
        m, phi = speed_direction(v)  # [R, B, 4]
        m_o, phi_o = speed_direction(jnp.moveaxis(vel_w[ei, wi], 1, 0))
        counted = (jnp.arange(window)[:, None] < lengths[wi][None, :])[..., None]  # [R, B, 1]
        d_speed = jnp.where(counted, jnp.square(m - m_o), 0.0)
        d_angle = jnp.where(counted, jnp.square(wrap_angle(phi - phi_o)), 0.0)
        # frames summed one after another, as _window_errors does (adding zeros is exact)
        ss = functools.reduce(jnp.add, [d_speed[r] for r in range(window)])
        sa = functools.reduce(jnp.add, [d_angle[r] for r in range(window)])
        out = (k + 1, sq_speed.at[idx].set(ss, mode="drop"),
               sq_angle.at[idx].set(sa, mode="drop"))
        if features:
            put = lambda buf, x: buf.at[idx].set(  # noqa: E731
                jnp.swapaxes(jnp.where(counted, x, 0.0), 0, 1), mode="drop")
            out += (put(carry[3], m), put(carry[4], phi))
        return out

    zeros = jnp.zeros((n, N_PUCKS), jnp.float32)
    init = (jnp.int32(0), zeros, zeros)
    if features:
        init += (jnp.zeros((n, window, N_PUCKS), jnp.float32),) * 2
    res = jax.lax.while_loop(lambda c: c[0] * blk < count, body, init)
    shape = (e, n_windows, h, N_PUCKS)
    out = (final, observation, res[1].reshape(shape), res[2].reshape(shape), alive)
    if features:
        fshape = (e, n_windows, h, window, N_PUCKS)
        out += (res[3].reshape(fshape), res[4].reshape(fshape))
    return out


_PRUNED_TRAILING = _IN_TRAILING + (1, 0)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _pruned_any(cfg: WorldConfig, window: int, features: bool, world, true_masses,
                true_forces, obj, path, hyp_masses, hyp_forces, log_prior, active):
    """_pruned_flat for any leading episode axes (numpy broadcasting between arguments)."""
    args = (world, true_masses, true_forces, obj, path, hyp_masses, hyp_forces, log_prior,
            active)
    batch, flat = flatten_batch(args, jax.tree_util.tree_leaves(_PRUNED_TRAILING))
    out = _pruned_flat(cfg, window, *flat, features=features)
    return jax.tree_util.tree_map(lambda a: a.reshape(batch + a.shape[1:]), out)


@functools.lru_cache(maxsize=None)
def _pruned_fn(cfg: WorldConfig, window: int, features: bool = False):
    """_pruned_any with the vmap rule of :func:`_simulate_fn` (a vmapped call is the same call
    with one more episode axis, so the alive count and the block loop span all episodes)."""
    return self_batching(functools.partial(_pruned_any, cfg, window, features),
                         jax.tree_util.tree_leaves(_PRUNED_TRAILING))


def _pruned_log_likelihood(cfg_obs: ObserverConfig, sq_speed, sq_angle, alive, active):
    """Log-likelihoods [..., H] of the pruned path's sums (sq_* [..., W, H, 4], alive
    [..., H], active [...] or []): pooled as the full path pools them for the alive
    hypotheses; a pruned one gets the smallest of its episode's alive ones; an inactive
    episode gets 0 for all."""
    log_lik = pool_log_likelihood(cfg_obs, sq_speed, sq_angle)
    floor = jnp.min(jnp.where(alive, log_lik, jnp.inf), axis=-1, keepdims=True)
    return jnp.where(jnp.asarray(active)[..., None], jnp.where(alive, log_lik, floor), 0.0)


_pruned_log_likelihood_jit = jax.jit(_pruned_log_likelihood, static_argnums=0)


def simulate_log_likelihood(cfg_world: WorldConfig, cfg_obs: ObserverConfig,
                            world_state: PuckState, true_masses, true_forces, obj, path,
                            hyp_masses, hyp_forces, log_prior, features: bool = False,
                            active=None):
    """The physics and log-likelihoods of one action (traceable), pruned if ``cfg_obs.prune``.

    Arguments as :func:`simulate_windows`, plus log_prior [..., H], the log posterior before
    the action (it decides which hypotheses are simulated). Returns (world state after the T
    frames [...] with impulses, observation [..., T, 4, 4], log-likelihood [..., H]).

    With ``prune=False`` this is :func:`simulate_windows` and :func:`pool_log_likelihood`.
    With ``prune=True`` the hypotheses more than :data:`PRUNE_MARGIN` nats behind the largest
    entry of ``log_prior`` are not simulated; they get the smallest log-likelihood among the
    simulated ones of their episode, which keeps them at or below where they were, both
    relative to the most probable hypothesis and, after renormalisation, in absolute terms
    (see "Pruning" in the module docstring).

    ``features=True`` (static) also returns, after those three, what the hypotheses' worlds
    did: alive bool [..., H] (the simulated ones) and their speeds and directions, float32
    [..., W, H, R, 4] each (R = window frames; zeros where not simulated or past T), for
    :mod:`physim.expected_gain`. It always runs the pruned block loop; with ``prune=False``
    every hypothesis counts as alive there (log-likelihoods equal the full path's up to float
    rounding).

    ``active`` (bool [...], default all): an episode where it is False simulates no hypothesis
    and gets log-likelihood 0 for all of them (its belief stays as it was); its observed world
    still moves. For loops that step episodes whose results they then discard (a vmapped
    training chunk's seeds that have reached their target, evaluation's finished games): the
    other episodes' results are bit for bit the same (every hypothesis world is independent
    of the others in its block). The full path (``prune=False``) computes them all and
    discards the inactive ones' log-likelihoods.
    """
    if features:
        if jnp.shape(hyp_masses)[-2] == 0:
            raise ValueError("features=True needs at least one hypothesis")
        if not cfg_obs.prune:
            log_prior = jnp.zeros(jnp.shape(log_prior), jnp.float32)
    elif not cfg_obs.prune or jnp.shape(hyp_masses)[-2] == 0:
        final, observation, sq_speed, sq_angle = simulate_windows(
            cfg_world, cfg_obs, world_state, true_masses, true_forces, obj, path, hyp_masses,
            hyp_forces)
        log_lik = _pool_jit(cfg_obs, sq_speed, sq_angle)
        if active is not None:
            log_lik = jnp.where(jnp.asarray(active, bool)[..., None], log_lik, 0.0)
        return final, observation, log_lik
    active = jnp.ones((), bool) if active is None else jnp.asarray(active, bool)
    args = (world_state.with_solver_state(), jnp.asarray(true_masses, jnp.float32),
            jnp.asarray(true_forces, jnp.float32), jnp.asarray(obj, jnp.int32),
            jnp.asarray(path, jnp.float32), jnp.asarray(hyp_masses, jnp.float32),
            jnp.asarray(hyp_forces, jnp.float32), jnp.asarray(log_prior, jnp.float32), active)
    statics = (cfg_world, cfg_obs.window_frames, features)
    # an eager call runs the program kept on disk by an earlier process, untraced
    final, observation, sq_speed, sq_angle, alive, *per_frame = trace_cache.call(
        "_pruned_any", _pruned_fn(*statics), args, statics)
    log_lik = _pruned_log_likelihood_jit(cfg_obs, sq_speed, sq_angle, alive, active)
    if features:
        return (final, observation, log_lik, alive, *per_frame)
    return final, observation, log_lik


# --- likelihood, posterior, entropies -----------------------------------------------------


def pool_log_likelihood(cfg_obs: ObserverConfig, sq_speed, sq_angle):
    """Log-likelihood of each hypothesis from the window sums: [..., W, H, 4] x 2 -> [..., H]."""
    per_puck = -0.5 * jnp.float32(cfg_obs.beta) * (sq_speed / jnp.float32(cfg_obs.var_speed)
                                                   + sq_angle / jnp.float32(cfg_obs.var_angle))
    if cfg_obs.pooling == "product":
        return jnp.sum(per_puck, axis=(-3, -1))
    # "mean": per window, log of the mean over pucks of the per-puck likelihood
    per_window = jax.nn.logsumexp(per_puck, axis=-1) - jnp.float32(math.log(N_PUCKS))
    return jnp.sum(per_window, axis=-2)


_pool_jit = jax.jit(pool_log_likelihood, static_argnums=0)


def update_posterior(log_posterior, log_likelihood):
    """Bayes in log space, renormalised: [..., H] x [..., H] -> [..., H]."""
    return jax.nn.log_softmax(log_posterior + log_likelihood, axis=-1)


def entropy_bits(log_p, axis=-1):
    """Shannon entropy in bits of a normalised log-distribution (0 log 0 = 0)."""
    p = jnp.exp(log_p)
    return -jnp.sum(jnp.where(p > 0, p * log_p, 0.0), axis=axis) / jnp.float32(LN2)


def marginals(log_posterior, n_masses: int, n_forces: int, force_classes: int = 0):
    """(log mass marginal [..., M], log force marginal [..., F]) of a log posterior [..., M * F].

    With ``force_classes`` = C > 0 the force marginal is over C contiguous classes of force
    matrices instead, [..., C] (see ``HypothesisSpace.force_classes``). Each is renormalised
    (log-softmax), so it is a distribution to float precision.
    """
    if force_classes and force_classes != n_forces:
        grid = log_posterior.reshape(log_posterior.shape[:-1] + (
            n_masses, force_classes, n_forces // force_classes))
        log_mass = jax.nn.log_softmax(jax.nn.logsumexp(grid, axis=(-2, -1)), axis=-1)
        log_force = jax.nn.log_softmax(jax.nn.logsumexp(grid, axis=(-3, -1)), axis=-1)
        return log_mass, log_force
    grid = log_posterior.reshape(log_posterior.shape[:-1] + (n_masses, n_forces))
    log_mass = jax.nn.log_softmax(jax.nn.logsumexp(grid, axis=-1), axis=-1)
    log_force = jax.nn.log_softmax(jax.nn.logsumexp(grid, axis=-2), axis=-1)
    return log_mass, log_force


def space_marginals(log_posterior, space: Union[HypothesisSpace, SpaceArrays]):
    """:func:`marginals` with the sizes and force classes of ``space``."""
    return marginals(log_posterior, space.n_masses, space.n_forces, space.force_classes)


def _summarise(log_posterior, n_masses, n_forces, n_updates, force_classes=0) -> ObserverState:
    log_mass, log_force = marginals(log_posterior, n_masses, n_forces, force_classes)
    return ObserverState(log_posterior=log_posterior, mass_entropy=entropy_bits(log_mass),
                         force_entropy=entropy_bits(log_force), n_updates=n_updates)


def posterior_summary(obs_state: ObserverState, n_masses: int, n_forces: int,
                      force_classes: int = 0) -> dict:
    """posterior [..., H], log marginals [..., M] / [..., F] (or [..., C] with
    ``force_classes``) and their entropies (bits)."""
    log_mass, log_force = marginals(obs_state.log_posterior, n_masses, n_forces, force_classes)
    return dict(posterior=jnp.exp(obs_state.log_posterior), log_mass_marginal=log_mass,
                log_force_marginal=log_force, mass_entropy=entropy_bits(log_mass),
                force_entropy=entropy_bits(log_force))


@functools.partial(jax.jit, static_argnums=(0, 1, 4))
def _belief_step(n_masses: int, n_forces: int, obs_state, log_lik, force_classes: int = 0):
    new = _summarise(update_posterior(obs_state.log_posterior, log_lik), n_masses, n_forces,
                     obs_state.n_updates + 1, force_classes)
    info = dict(
        log_likelihood=log_lik,
        mass_entropy=new.mass_entropy,
        force_entropy=new.force_entropy,
        reward_mass=obs_state.mass_entropy - new.mass_entropy,
        reward_force=obs_state.force_entropy - new.force_entropy,
    )
    return new, info


# --- the public steps ----------------------------------------------------------------------


def _check_configs(cfg_world, cfg_obs):
    if not isinstance(cfg_world, WorldConfig):
        raise ValueError(f"cfg_world must be a physim.WorldConfig, got {type(cfg_world).__name__}")
    if not isinstance(cfg_obs, ObserverConfig):
        raise ValueError(f"cfg_obs must be an ObserverConfig, got {type(cfg_obs).__name__}")


def observe_action(cfg_world: WorldConfig, cfg_obs: ObserverConfig, space: SpaceArrays,
                   obs_state: ObserverState, world_state: PuckState, true_masses, true_forces,
                   obj, path, active=None):
    """Observe one action and update the belief. Pure and traceable (jit with static configs).

    space: SpaceArrays (H = M * F); obs_state: ObserverState [..., H]; world_state: the true
    world now, PuckState [..., 4, 2] (its warm-start impulses are used, if any);
    true_masses [..., 4], true_forces [..., 4, 4]: the true hypothesis; obj int [...] (0 none,
    k = puck k); path [..., T, 2] with T = cfg_obs.n_frames. Leading episode axes broadcast;
    ``jax.vmap`` over episodes works too.

    Returns (new ObserverState, world state after the action [...] with impulses, info) with
    info: log_likelihood [..., H] (with ``cfg_obs.prune``, the hypotheses more than
    PRUNE_MARGIN nats behind were not simulated and show their episode's smallest simulated
    value), observation [..., T, 4, 4] ([m, phi in [0, 2 pi), x, y] per frame and puck),
    mass_entropy / force_entropy [...] (after, bits), reward_mass / reward_force [...]
    (entropy drops of the mass / force marginal; see target_rewards).

    ``active`` (bool [...], default all): where False nothing but the observed world is
    simulated and the log-likelihood is 0 (see :func:`simulate_log_likelihood`), for steps
    whose results the caller discards.
    """
    _check_configs(cfg_world, cfg_obs)
    space = space_arrays(space)
    if not isinstance(obs_state, ObserverState):
        raise ValueError(f"obs_state must be an ObserverState, got {type(obs_state).__name__}")
    check_inputs(cfg_world, world_state, true_masses, true_forces, obj, path, path=True)
    chex.assert_shape(space.masses, (space.size, N_PUCKS))
    chex.assert_shape(space.forces, (space.size, N_PUCKS, N_PUCKS))
    chex.assert_shape(obs_state.log_posterior, (..., space.size))
    chex.assert_shape(path, (..., cfg_obs.n_frames, 2))
    final, observation, log_lik = simulate_log_likelihood(
        cfg_world, cfg_obs, world_state, true_masses, true_forces, obj, path, space.masses,
        space.forces, obs_state.log_posterior, active=active)
    new_state, info = _belief_step(space.n_masses, space.n_forces, obs_state, log_lik,
                                   space.force_classes)
    info["observation"] = observation
    return new_state, final, info


def observe_passive(cfg_world: WorldConfig, cfg_obs: ObserverConfig, world_state: PuckState,
                    true_masses, true_forces):
    """The passive window that starts an episode: T frames with no puck controlled.

    It gives the first observation and does not touch the belief (as in the reference).
    world_state [..., 4, 2], true_masses [..., 4], true_forces [..., 4, 4]. Returns (world
    state after the T frames [...] with impulses, observation [..., T, 4, 4]).
    """
    _check_configs(cfg_world, cfg_obs)
    true_masses = jnp.asarray(true_masses, jnp.float32)
    true_forces = jnp.asarray(true_forces, jnp.float32)
    path = jnp.zeros((cfg_obs.n_frames, 2), jnp.float32)  # irrelevant: nothing is controlled
    check_inputs(cfg_world, world_state, true_masses, true_forces, 0, path, path=True)
    no_masses = jnp.zeros((0, N_PUCKS), jnp.float32)
    no_forces = jnp.zeros((0, N_PUCKS, N_PUCKS), jnp.float32)
    final, observation, _, _ = simulate_windows(cfg_world, cfg_obs, world_state, true_masses,
                                                true_forces, 0, path, no_masses, no_forces)
    return final, observation


def check_target(target: str) -> str:
    """Host-side: the target property, "mass" or "force"; ValueError otherwise."""
    if not isinstance(target, str) or target not in TARGETS:
        raise ValueError(f"unknown target {target!r}: expected one of {TARGETS}")
    return target


def target_rewards(info: dict, target: str):
    """(reward, mismatched reward) of an action for ``target`` ("mass" or "force")."""
    check_target(target)
    other = "force" if target == "mass" else "mass"
    return info[f"reward_{target}"], info[f"reward_{other}"]


def initial_entropy(space: Union[HypothesisSpace, SpaceArrays], target: str) -> float:
    """Entropy of the uniform prior's target marginal, bits: log2(M), or log2(F) (log2(C) with
    force classes)."""
    check_target(target)
    arrays = space_arrays(space)
    n_force = arrays.force_classes or arrays.n_forces
    return math.log2(arrays.n_masses if target == "mass" else n_force)
