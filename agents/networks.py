"""Q-networks of the paper (SPEC section 5), as flax modules.

Both map an observation ``obs`` float32 [..., 640] (the last action's [T=40, 4 pucks, 4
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

from physim.actions import N_ACTIONS

MODELS = ("mlp", "mlp_target", "rqn")
"""Model names: the plain MLP (no target network), the MLP with a target network, the RQN."""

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


@functools.lru_cache(maxsize=None)
def make_network(model: str, rqn_hidden: int = 16, n_frames: int = 40,
                 q_init: float = 0.0, obs_norm: bool = False) -> nn.Module:
    """The Q-network of a model name in :data:`MODELS` (ValueError otherwise). One instance
    per setting, so its ``apply`` keys compile caches."""
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}: expected one of {MODELS}")
    if model == "rqn":
        return RQNetwork(hidden=rqn_hidden, n_frames=n_frames, q_init=q_init, obs_norm=obs_norm)
    return MLPQNetwork(q_init=q_init, obs_norm=obs_norm)


def uses_target_network(model: str) -> bool:
    """The plain MLP bootstraps from its own online parameters; the other two use a target copy."""
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}: expected one of {MODELS}")
    return model != "mlp"
