"""Q-networks of the paper (docs/spec.md, section 5) and the belief-aware network, as flax modules.

:class:`BeliefQNetwork` (model ``belief``) reads the frames + belief observation and scores
actions by their features in the state; its docstring says how. The paper's two map an
observation ``obs`` float32 [..., 640] (the last action's [T=40, 4 pucks, 4
features] flattened in C order, as :class:`physim.env.PhysimEnv` gives it) to Q-values
float32 [..., 645], one per action.

* :class:`MLPQNetwork`: 640 -> 150 -> 250 -> 450 -> 645, ReLU between the layers.
* :class:`RQNetwork`: an LSTM reads the 40 frames (16 features each) in order; its last hidden
  state goes through one linear layer to the 645 Q-values. ``hidden`` = 16 as in the reference.

Inputs are fed raw (speed, direction in [0, 2 pi), x, y), as the paper did, unless
``obs_norm``: then each feature is mapped to about [-1, 1] first by fixed constants of the
world (:func:`normalize_obs`). ``q_init`` is the
initial bias of the output layer (0 as usual; a positive value is optimistic initialisation:
every reward here is >= 0 in expectation, so with zero-initialised Q-values any action the
agent has tried looks better than the 644 it has not, and the greedy policy locks onto it).
"""

from __future__ import annotations

import functools
import math
from typing import Sequence

import chex
import flax.linen as nn
import jax.numpy as jnp

from agents.dqn.factor_features import factor_features
from physim.actions import N_ACTIONS

MODELS = ("mlp", "mlp_target", "rqn", "belief")
"""Model names: the plain MLP (no target network), the MLP with a target network, the RQN
(the paper's three, on the frames), and the belief-aware network (on frames + belief)."""
PAPER_MODELS = ("mlp", "mlp_target", "rqn")

# (shift, scale) per observation feature: speed (m/s; 5 m/s is a fast throw), direction in
# [0, 2 pi), x in [0, 6] m, y in [0, 4] m (the arena of physim.WorldConfig)
_OBS_SHIFT = (0.0, math.pi, 3.0, 2.0)
_OBS_SCALE = (5.0, math.pi, 3.0, 2.0)


def normalize_obs(obs):
    """obs [..., T * 4 * 4] (features last: m, phi, x, y) -> (obs - shift) / scale, same shape.

    Fixed constants, not running statistics: the map is part of the network and stays the
    same in training, evaluation and a restored checkpoint.
    """
    f = len(_OBS_SHIFT)
    x = jnp.reshape(obs, obs.shape[:-1] + (-1, f))
    x = (x - jnp.asarray(_OBS_SHIFT, x.dtype)) / jnp.asarray(_OBS_SCALE, x.dtype)
    return jnp.reshape(x, obs.shape)


class MLPQNetwork(nn.Module):
    """obs [..., D] -> Q [..., n_actions]; hidden layers with ReLU."""

    hidden: Sequence[int] = (150, 250, 450)
    n_actions: int = N_ACTIONS
    q_init: float = 0.0
    obs_norm: bool = False

    @nn.compact
    def __call__(self, obs):
        x = normalize_obs(obs) if self.obs_norm else obs
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.n_actions, bias_init=nn.initializers.constant(self.q_init))(x)


class RQNetwork(nn.Module):
    """obs [..., T * F] (read as [..., T, F]) -> LSTM over T -> last hidden -> Q [..., n_actions]."""

    hidden: int = 16
    n_frames: int = 40
    n_features: int = 16
    n_actions: int = N_ACTIONS
    q_init: float = 0.0
    obs_norm: bool = False

    @nn.compact
    def __call__(self, obs):
        chex.assert_axis_dimension(obs, -1, self.n_frames * self.n_features)
        batch = obs.shape[:-1]
        obs = normalize_obs(obs) if self.obs_norm else obs
        seq = jnp.reshape(obs, (-1, self.n_frames, self.n_features))
        carry, _ = nn.RNN(nn.OptimizedLSTMCell(self.hidden), return_carry=True)(seq)
        _, h = carry  # LSTM carry is (c, h)
        q = nn.Dense(self.n_actions, bias_init=nn.initializers.constant(self.q_init))(h)
        return jnp.reshape(q, batch + (self.n_actions,))


class BeliefQNetwork(nn.Module):
    """obs [..., T * 16 + D_b] (the frames, then the belief summary of
    :mod:`physim.belief_obs`) -> Q [..., n_actions] (or, given ``action`` int [...], the Q of
    that action [...], without scoring the others).

    The belief features (already scaled to about [-1, 1]) and, if ``use_frames``, the
    normalised frames (:func:`normalize_obs`) go through ``hidden`` ReLU layers (the state
    embedding x). Q(s, a) = V(x) + sum over the 4 pucks of g(x, f_puck(s, a)) + sum over the
    6 pairs of g'(x, f_pair(s, a)): one small MLP shared by the pucks and one by the pairs
    (:class:`FactorScorer`), on each factor's features of the action
    (:mod:`agents.dqn.factor_features`: how the action's drag moves that puck or pair, and
    what is still unknown of it). What the network learns of one pair holds for the other
    five, and an action's score comes from its features alone, so a few thousand transitions
    inform all 645 actions.

    Each factor's term is >= 0 and proportional to its entropy (softplus(MLP) times the
    factor's mass or force entropy, its first feature): what an action can reveal about a
    factor is bounded by what is unknown of it, so a known puck or pair adds nothing.
    """

    frames_size: int = 640
    hidden: Sequence[int] = (256, 256)
    use_frames: bool = False
    action_hidden: int = 64
    n_actions: int = N_ACTIONS
    q_init: float = 0.0

    @nn.compact
    def __call__(self, obs, action=None):
        if obs.shape[-1] <= self.frames_size:
            raise ValueError(f"the belief network needs frames + belief features (more than "
                             f"{self.frames_size} inputs), got {obs.shape[-1]}: use "
                             "PhysimEnv(observation='frames+belief')")
        belief = obs[..., self.frames_size:]
        x = belief
        if self.use_frames:
            x = jnp.concatenate([normalize_obs(obs[..., :self.frames_size]), x], axis=-1)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        value = nn.Dense(1, bias_init=nn.initializers.constant(self.q_init))(x)   # [..., 1]
        n_frames = self.frames_size // 16
        scorers = [FactorScorer(self.action_hidden, gate=True, name=f"{n}_scorer")
                   for n in ("puck", "pair")]
        # V broadcast over the actions first, then the factor terms added: the order of the
        # float additions that the reproduction of record ran
        q = value + jnp.zeros(x.shape[:-1] + (self.n_actions,), x.dtype)         # [..., A]
        if action is not None:
            q_a = sum(score(x, f)[..., 0] for f, score in
                      zip(factor_features(belief, n_frames, action), scorers))
            return jnp.take_along_axis(q, jnp.asarray(action)[..., None], -1)[..., 0] + q_a
        return q + sum(score(x, f) for f, score in
                       zip(factor_features(belief, n_frames), scorers))


class FactorScorer(nn.Module):
    """The belief network's share of one kind of factor (pucks or pairs): state embedding
    x [..., W] and per-factor features f [..., A, N, F] -> the sum over the N factors of
    one MLP, shared by all of them, on (W x, U f) [..., A]; with ``gate``, each factor's
    term is softplus(MLP) times its entropy, f[..., 0]."""

    hidden: int = 64
    gate: bool = False

    @nn.compact
    def __call__(self, x, f):
        h = nn.Dense(self.hidden)(x)[..., None, None, :]                # [..., 1, 1, U]
        z = nn.relu(h + nn.Dense(self.hidden, use_bias=False)(f))       # [..., A, N, U]
        z = nn.relu(nn.Dense(self.hidden)(z))
        out = nn.Dense(1)(z)[..., 0]                                    # [..., A, N]
        if self.gate:  # >= 0 and at most in proportion to the factor's entropy, f[..., 0]
            out = nn.softplus(out) * jnp.maximum(f[..., 0], 0.0)
        return jnp.sum(out, -1)                                         # [..., A]


def program_model(model: str) -> str:
    """The model whose network and training program ``model`` shares: "mlp" for "mlp_target"
    (the same network; only where its TD target bootstraps from differs, an argument of the
    program), else ``model`` itself."""
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}: expected one of {MODELS}")
    return "mlp" if model == "mlp_target" else model


def make_network(model: str, rqn_hidden: int = 16, n_frames: int = 40,
                 q_init: float = 0.0, obs_norm: bool = False,
                 belief_hidden: Sequence[int] = (256, 256),
                 belief_frames: bool = False, belief_action_hidden: int = 64) -> nn.Module:
    """The Q-network of a model name in :data:`MODELS` (ValueError otherwise). One instance
    per setting (the same one for "mlp" and "mlp_target"), so its ``apply`` keys compile
    caches."""
    return _make_network(program_model(model), rqn_hidden, n_frames, q_init, obs_norm,
                         tuple(belief_hidden), belief_frames, belief_action_hidden)


@functools.lru_cache(maxsize=None)
def _make_network(model, rqn_hidden, n_frames, q_init, obs_norm, belief_hidden, belief_frames,
                  belief_action_hidden) -> nn.Module:
    if model == "belief":
        return BeliefQNetwork(frames_size=n_frames * 16, hidden=tuple(belief_hidden),
                              use_frames=belief_frames, q_init=q_init,
                              action_hidden=belief_action_hidden)
    if model == "rqn":
        return RQNetwork(hidden=rqn_hidden, n_frames=n_frames, q_init=q_init, obs_norm=obs_norm)
    return MLPQNetwork(q_init=q_init, obs_norm=obs_norm)


def uses_target_network(model: str) -> bool:
    """The plain MLP bootstraps from its own online parameters; the other two use a target copy."""
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}: expected one of {MODELS}")
    return model != "mlp"
