"""Static settings of a curiosity run, and the Q-learner settings it hands to ``agents.dqn``.

:class:`CuriosityConfig` is frozen and hashable (a jit static argument) and round-trips
through JSON (``DIR/config.json``, with ``"kind": "curiosity"`` so that the commands tell it
from a Q-learning run's). It holds three groups of settings:

* the reward (:data:`REWARDS`): ``prediction_error`` or ``learning_progress``
  (:mod:`agents.curiosity.rewards` says what each computes);
* the predictor (:mod:`agents.curiosity.predictor`): its width, the sizes of its per-puck
  and per-pair latents, the prior precision and noise variance of its episode posterior,
  its Adam rate, updates per environment step, the episodes it replays;
* the Q-learner, exactly as :class:`agents.dqn.config.TrainConfig` takes it
  (:meth:`CuriosityConfig.q_config`): the paper's MLP on the agent's input, gamma = 0 (each
  action scored by its own intrinsic reward), replay, epsilon-greedy.

Training episodes last ``episode_actions`` actions: the exact observer does not run in
training (the agent never sees its reward, nor its 95% stopping rule); it only scores the
test games.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from agents.config_json import config_from_json
from agents.dqn.config import TrainConfig, make_config
from physim.conditions import parse_hypotheses
from physim.env import MAX_ACTIONS
from physim.observer import TARGETS

REWARDS = ("prediction_error", "learning_progress")
"""The intrinsic rewards (``train --reward``)."""
KIND = "curiosity"
"""``config.json``'s ``kind`` of a curiosity run."""
MODEL = "curiosity"


def _int_at_least(name, v, low):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
        raise ValueError(f"CuriosityConfig.{name} must be an int >= {low}, got {v!r}")


def _positive(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or v != v:
        raise ValueError(f"CuriosityConfig.{name} must be a number > 0, got {v!r}")


@dataclasses.dataclass(frozen=True)
class CuriosityConfig:
    """The static settings of one curiosity run (module docstring)."""

    task: str = "mass"
    reward: str = "learning_progress"
    episodes: int = 1000
    seed: int = 0
    episode_actions: int = 12  # actions per training episode (no observer: no 95% stop)
    # the predictor
    hidden: int = 32
    mass_latent: int = 2  # latent values per puck
    force_latent: int = 2  # latent values per pair
    gate: bool = True  # scale G by the window's interaction gates (predictor.interaction_gates)
    prior_precision: float = 1.0  # lambda: the latents' prior N(0, 1 / lambda)
    noise_var: float = 4.0  # sigma^2: a window's noise per output (normalised units)
    predictor_lr: float = 1e-3
    predictor_updates: int = 2  # Adam steps of the predictor per environment step
    predictor_batch: int = 8  # replayed episodes per predictor step
    episode_replay: int = 256  # finished episodes the predictor replays
    reward_norm: bool = True  # divide the reward by the running sd of the rewards so far
    # the Q-learner (agents.dqn, model "mlp" on the agent's input)
    n_envs: int = 16
    replay_capacity: int = 20000
    batch_size: int = 64
    updates_per_step: int = 4
    gamma: float = 0.0
    learning_rate: float = 1e-3
    eps_start: float = 0.5
    eps_decay: float = 0.95
    eps_every: int = 20
    eps_min: float = 0.01
    # environment and chunks
    hypotheses: str = "reference"
    n_frames: int = 40
    resync_frames: int = 10
    chunk_episodes: int = 40

    def __post_init__(self):
        if self.task not in TARGETS:
            raise ValueError(f"unknown task {self.task!r}: expected one of {TARGETS}")
        if self.reward not in REWARDS:
            raise ValueError(f"unknown reward {self.reward!r}: expected one of {REWARDS}")
        for name in ("episodes", "hidden", "mass_latent", "force_latent", "predictor_updates",
                     "predictor_batch", "episode_replay", "n_envs", "batch_size",
                     "updates_per_step", "eps_every", "n_frames", "resync_frames",
                     "chunk_episodes", "replay_capacity"):
            _int_at_least(name, getattr(self, name), 1)
        _int_at_least("episode_actions", self.episode_actions, 1)
        if self.episode_actions > MAX_ACTIONS:
            raise ValueError(f"CuriosityConfig.episode_actions must be at most {MAX_ACTIONS}, "
                             f"got {self.episode_actions}")
        for name in ("prior_precision", "noise_var", "predictor_lr", "learning_rate"):
            _positive(name, getattr(self, name))
        if self.n_frames % min(self.resync_frames, self.n_frames):
            raise ValueError("CuriosityConfig.n_frames must be a multiple of resync_frames "
                             f"(the predictor's windows), got {self.n_frames} and "
                             f"{self.resync_frames}")
        parse_hypotheses(self.hypotheses)
        self.q_config  # the Q-learner's settings are valid too

    # what experiments.train prints and reproduce names
    @property
    def model(self) -> str:
        return MODEL

    @property
    def preset(self) -> str:
        return self.reward

    @property
    def window_frames(self) -> int:
        return min(self.resync_frames, self.n_frames)

    @property
    def n_windows(self) -> int:
        """Windows per action: the predictor predicts each action's frames in these."""
        return self.n_frames // self.window_frames

    @property
    def latent_size(self) -> int:
        """D_z: 4 pucks x mass_latent + 6 pairs x force_latent."""
        return 4 * self.mass_latent + 6 * self.force_latent

    @property
    def q_config(self) -> TrainConfig:
        """The Q-learner's settings as ``agents.dqn`` reads them (model "mlp", the ``fast``
        preset's network and replay with this config's values; its task, space and frames
        pick the environment, :func:`agents.dqn.config.make_env`)."""
        return make_config("fast", task=self.task, model="mlp", seed=self.seed,
                           episodes=self.episodes, n_envs=self.n_envs,
                           replay_capacity=self.replay_capacity, batch_size=self.batch_size,
                           updates_per_step=self.updates_per_step, gamma=self.gamma,
                           learning_rate=self.learning_rate, double_q=False,
                           eps_start=self.eps_start, eps_decay=self.eps_decay,
                           eps_every=self.eps_every, eps_min=self.eps_min,
                           hypotheses=self.hypotheses, n_frames=self.n_frames,
                           resync_frames=self.resync_frames,
                           chunk_episodes=self.chunk_episodes)

    @property
    def replay(self) -> bool:
        return True

    def to_json(self) -> str:
        return json.dumps(dict(kind=KIND, **dataclasses.asdict(self)), indent=1,
                          sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "CuriosityConfig":
        fields = json.loads(text)
        if fields.pop("kind", None) != KIND:
            raise ValueError("config.json is not a curiosity run's (no \"kind\": \"curiosity\")")
        return config_from_json(cls, json.dumps(fields))


def is_curiosity_run(run_dir) -> bool:
    """Whether ``run_dir/config.json`` is a curiosity run's."""
    path = Path(run_dir) / "config.json"
    try:
        return json.loads(path.read_text()).get("kind") == KIND
    except (OSError, ValueError, AttributeError):
        return False


def make_env(cfg: CuriosityConfig, split: str = "train"):
    """The run's :class:`physim.env.PhysimEnv` (the paper's frames observation) on ``split``:
    :func:`agents.dqn.config.make_env` of :meth:`CuriosityConfig.q_config`."""
    from agents.dqn.config import make_env as dqn_env

    return dqn_env(cfg.q_config, split)
