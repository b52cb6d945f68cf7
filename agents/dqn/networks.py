"""Q-networks of the paper (SPEC section 5) and the belief-aware network, as flax modules.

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

from agents.dqn.action_features import action_features
from agents.dqn.factor_features import factor_features
from physim.actions import N_ACTIONS
from physim.hypotheses import N_PUCKS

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


BELIEF_HEADS = ("plain", "factored", "actions", "near", "sense", "factors", "gated")
_FEATURE_HEADS = ("actions", "near", "sense", "factors", "gated")


class BeliefQNetwork(nn.Module):
    """obs [..., T * 16 + D_b] (the frames, then the belief summary of
    :mod:`physim.belief_obs`) -> Q [..., n_actions] (or, given ``action`` int [...], the Q of
    that action [...], without scoring the others).

    The belief features (already scaled to about [-1, 1]) and, if ``use_frames``, the
    normalised frames (:func:`normalize_obs`) go through ``hidden`` ReLU layers (the state
    embedding h), then a dueling head Q = V(h) + A(h, a) (Wang et al. 2016) whose advantage is

    * ``"plain"``: one output per action, A = A_joint[a];
    * ``"factored"``: A_joint[a] + A_obj[obj] + A_kind[kind] for a = obj + 5 * kind, so that
      every transition also teaches the value of grabbing that puck (over all 129 paths) and
      of that path (over all 5 objects);
    * ``"actions"`` (default): A_joint[a] + MLP(W h + U phi(a)), where phi(a) are the
      action's geometric features in this state (:mod:`agents.dqn.action_features`: which puck,
      how far the cursor pulls it, where the path ends relative to every puck). Actions that
      do alike score alike, so a few thousand transitions inform all 645 actions;
    * ``"near"``: the same, with the proximity block of the features (``proximity=True``: how
      close the drag brings the grabbed puck to each other puck, times what is unknown about
      that pair's force).
    * ``"sense"``: the ``"near"`` features and the sensitivity block (``sensitivity=True``:
      how much each pair's force would turn or speed up its pucks, slow ones most, as the
      observer's likelihood weighs it).
    * ``"factors"``: the ``"near"`` head plus, per kind of factor, a sum over its members
      of one MLP shared by them (:class:`FactorScorer`): over the 4 pucks on their
      features and over the 6 pairs on theirs (:mod:`agents.dqn.factor_features`). What it
      learns of one pair holds for the other five.

    * ``"gated"``: the ``"factors"`` head's two sums alone (no ``"near"`` scorer), each
      factor's term made >= 0 and proportional to its entropy (softplus(MLP) times the
      factor's mass or force entropy, its first feature): what an action can reveal about a
      factor is bounded by what is unknown of it, so a known pair adds nothing.

    With ``table=False`` the per-action table A_joint is left out (the ``"actions"``,
    ``"near"``, ``"sense"``, ``"factors"`` and ``"gated"`` heads only): Q = V(h) + MLP(W h + U phi(a)), so an action's score comes from
    its features alone. A_joint has a row of weights per action, trained only on the few
    transitions that took that action (about 8 per action in an 800-episode run), and the
    greedy argmax over 645 such rows picks the ones whose noise came out high.

    The advantage is not centred (V and A share a constant), so that the Q of one action
    needs that action alone.
    """

    frames_size: int = 640
    hidden: Sequence[int] = (256, 256)
    use_frames: bool = False
    head: str = "actions"
    action_hidden: int = 64
    n_actions: int = N_ACTIONS
    q_init: float = 0.0
    table: bool = True

    @nn.compact
    def __call__(self, obs, action=None):
        if self.head not in BELIEF_HEADS:
            raise ValueError(f"unknown belief head {self.head!r}: expected one of "
                             f"{BELIEF_HEADS}")
        if not self.table and self.head not in _FEATURE_HEADS:
            raise ValueError(f"the belief head {self.head!r} needs its per-action table: "
                             f"table=False only with the {_FEATURE_HEADS} heads")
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
        if self.table:
            adv = nn.Dense(self.n_actions)(x)                                      # [..., A]
        else:
            adv = jnp.zeros(x.shape[:-1] + (self.n_actions,), x.dtype)
        if self.head == "factored":
            n_obj = N_PUCKS + 1
            a_obj = nn.Dense(n_obj)(x)                                 # [..., 5]
            a_kind = nn.Dense(self.n_actions // n_obj)(x)              # [..., 129]
            # a = obj + 5 * kind: the [kind, obj] grid flattened in C order
            adv = adv + jnp.reshape(a_kind[..., :, None] + a_obj[..., None, :], adv.shape)
        q = value + adv
        if self.head == "gated":  # the factor terms alone, each bounded by what is unknown
            n_frames = self.frames_size // 16
            scorers = [FactorScorer(self.action_hidden, gate=True, name=f"{n}_scorer")
                       for n in ("puck", "pair")]
            if action is not None:
                q_a = sum(score(x, f)[..., 0] for f, score in
                          zip(factor_features(belief, n_frames, action), scorers))
                return jnp.take_along_axis(q, jnp.asarray(action)[..., None], -1)[..., 0] + q_a
            return q + sum(score(x, f) for f, score in
                           zip(factor_features(belief, n_frames), scorers))
        if self.head in _FEATURE_HEADS:
            n_frames = self.frames_size // 16
            near = self.head in ("near", "sense", "factors")
            sense = self.head == "sense"
            h = nn.Dense(self.action_hidden)(x)[..., None, :]           # [..., 1, U]
            feat_layer = nn.Dense(self.action_hidden, use_bias=False)
            out1 = nn.Dense(self.action_hidden)
            out2 = nn.Dense(1)
            if self.head == "factors":
                scorers = [FactorScorer(self.action_hidden, name=f"{n}_scorer")
                           for n in ("puck", "pair")]
            if action is not None:  # one action per row: its features only
                phi = action_features(belief, n_frames, near, sense, action)  # [..., 1, F]
                z = nn.relu(h + feat_layer(phi))
                q_a = out2(nn.relu(out1(z)))[..., 0, 0]
                if self.head == "factors":
                    for f, score in zip(factor_features(belief, n_frames, action), scorers):
                        q_a = q_a + score(x, f)[..., 0]
                return jnp.take_along_axis(q, jnp.asarray(action)[..., None], -1)[..., 0] + q_a
            z = nn.relu(h + feat_layer(action_features(belief, n_frames, near, sense)))  # [..., A, U]
            q = q + out2(nn.relu(out1(z)))[..., 0]
            if self.head == "factors":
                for f, score in zip(factor_features(belief, n_frames), scorers):
                    q = q + score(x, f)
        if action is not None:
            return jnp.take_along_axis(q, jnp.asarray(action)[..., None], -1)[..., 0]
        return q


class FactorScorer(nn.Module):
    """The ``"factors"`` head's share of one kind of factor (pucks or pairs): state embedding
    x [..., W] and per-factor features f [..., A, N, F] -> the sum over the N factors of
    one MLP, shared by all of them, on (W x, U f) [..., A]."""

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
                 belief_frames: bool = False, belief_head: str = "actions",
                 belief_table: bool = True, belief_action_hidden: int = 64) -> nn.Module:
    """The Q-network of a model name in :data:`MODELS` (ValueError otherwise). One instance
    per setting (the same one for "mlp" and "mlp_target"), so its ``apply`` keys compile
    caches."""
    return _make_network(program_model(model), rqn_hidden, n_frames, q_init, obs_norm,
                         tuple(belief_hidden), belief_frames, belief_head, belief_table,
                         belief_action_hidden)


@functools.lru_cache(maxsize=None)
def _make_network(model, rqn_hidden, n_frames, q_init, obs_norm, belief_hidden, belief_frames,
                  belief_head, belief_table, belief_action_hidden) -> nn.Module:
    if model == "belief":
        return BeliefQNetwork(frames_size=n_frames * 16, hidden=tuple(belief_hidden),
                              use_frames=belief_frames, head=belief_head, q_init=q_init,
                              table=belief_table, action_hidden=belief_action_hidden)
    if model == "rqn":
        return RQNetwork(hidden=rqn_hidden, n_frames=n_frames, q_init=q_init, obs_norm=obs_norm)
    return MLPQNetwork(q_init=q_init, obs_norm=obs_norm)


def uses_target_network(model: str) -> bool:
    """The plain MLP bootstraps from its own online parameters; the other two use a target copy."""
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}: expected one of {MODELS}")
    return model != "mlp"
