"""Static settings of a training run (docs/spec.md, section 5) and the named presets.

:class:`TrainConfig` is frozen and hashable (a jit static argument) and round-trips through
JSON (``DIR/config.json``). Three presets:

* ``paper``: exactly the spec. One episode at a time (``n_envs = 1``), one online update per
  transition on that transition alone (no replay), Adam 1e-4, gamma 0.99, epsilon 0.5 x 0.95
  every 20 episodes (floor 0.01), hard target copy every 20 episodes.
* ``fast``: 8 parallel episodes, a 20,000-transition replay buffer, 4 minibatch updates
  (64 transitions) per environment step, double Q-learning and gamma = 0.5. Same schedules,
  counted in completed episodes. Why gamma 0.5: an episode ends once 95% of the target
  entropy is found, so the undiscounted return of *every* action is the entropy still left;
  with gamma = 0.99 all Q-values converge to about the same number and only the 1% discount
  per step rewards an informative action. With 0.5 the immediate information gain dominates
  the value, which is what separates actions (see docs/agents.md for the measurements).
* ``belief``: the belief-aware network (model ``belief``,
  :class:`agents.dqn.networks.BeliefQNetwork`: per-puck and per-pair scores of each action)
  on ``PhysimEnv(observation="frames+belief")``; 16 parallel episodes, the ``fast`` replay,
  8 minibatch updates per environment step, Adam 1e-3, gamma = 0 and 800 episodes: each
  action is scored by its own expected information gain (a contextual bandit, as the greedy
  planner scores it), which needs no next-state evaluation.

A model trains with its own preset unless another is named (:func:`default_preset`), and a
field left out takes the preset's value: ``TrainConfig(model="belief")`` is the ``belief``
preset, ``TrainConfig()`` the ``paper`` preset's RQN.

Epsilon and the target copy count *completed* episodes over all parallel episodes (with one
episode at a time that is the spec's "every 20 games").

The environment: ``hypotheses`` "reference" (the 32 x 32 space and the reference conditions),
"bramley2018" (the human study's task, ``physim.bramley``: its world, space and Exp 2's start
states, split by participant) or "small:MxF" (a deterministic M x F subset,
:func:`physim.hypotheses.small_space`, with the reference start states and their truths
folded into it, for tests); ``n_frames`` frames per action (40; fewer only for tests).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from typing import Optional

import numpy as np

from agents.dqn.networks import MODELS
from agents.config_json import config_from_json
from physim.conditions import named_split, named_world, parse_hypotheses
from physim.observer import TARGETS

PRESETS = ("paper", "fast", "belief")

# Each preset's settings; a field a preset does not name has the dataclass default (the
# spec's, docs/spec.md section 5). A TrainConfig field left at None takes its preset's value.
_PRESET_FIELDS = {
    "paper": dict(episodes=1000, n_envs=1, replay_capacity=0, batch_size=1,
                  updates_per_step=1, double_q=False, gamma=0.99, learning_rate=1e-4,
                  chunk_episodes=20),
    "fast": dict(episodes=1000, n_envs=8, replay_capacity=20000, batch_size=64,
                 updates_per_step=4, double_q=True, gamma=0.5, learning_rate=1e-4,
                 chunk_episodes=40),
    "belief": dict(episodes=800, n_envs=16, replay_capacity=20000, batch_size=64,
                   updates_per_step=8, double_q=True, gamma=0.0, learning_rate=1e-3,
                   chunk_episodes=40),
}

# Options that earlier versions wrote into config.json, with the value that left them off
# (for the belief network's head: its one head; None: meant nothing alone): a run that had
# them off loads (the field is dropped), one that used them is refused. The head fields mean
# nothing for the other models.
_REMOVED_FIELDS = {"belief_head": "gated", "belief_table": False, "label_actions": 0,
                   "label_hypotheses": 0, "label_top": 0, "reward_target": "realized",
                   "reward_scale": "bits", "expected_truths": None, "train_conditions": 0}
_BELIEF_ONLY = ("belief_head", "belief_table")


def _int_at_least(name: str, v, low: int) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
        raise ValueError(f"TrainConfig.{name} must be an int >= {low}, got {v!r}")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The static settings of one training run. ``preset`` and ``model`` default to each
    other's ("belief" <-> "belief", else "paper" and "rqn"); every field that is None (the
    default of the fields in :data:`_PRESET_FIELDS`) takes the preset's value, so
    ``TrainConfig(model="belief")`` is the belief preset."""

    task: str = "mass"
    model: Optional[str] = None
    preset: Optional[str] = None
    episodes: Optional[int] = None
    seed: int = 0
    # learner
    gamma: Optional[float] = None
    learning_rate: Optional[float] = None
    double_q: Optional[bool] = None
    rqn_hidden: int = 16
    q_init: float = 0.0
    obs_norm: bool = False  # scale the observation's features to about [-1, 1] (networks)
    # the belief network (model "belief"): width and depth of its trunk, whether it reads
    # the frames besides the belief summary, and the width of its per-puck and per-pair
    # scorers (agents.dqn.networks.BeliefQNetwork)
    belief_width: int = 256
    belief_layers: int = 2
    belief_frames: bool = False
    belief_action_hidden: int = 64
    # exploration and target network, in completed episodes
    eps_start: float = 0.5
    eps_decay: float = 0.95
    eps_every: int = 20
    eps_min: float = 0.01
    target_every: int = 20
    # data: parallel episodes, replay (0 = online: learn from the step's own transitions)
    n_envs: Optional[int] = None
    replay_capacity: Optional[int] = None
    batch_size: Optional[int] = None
    updates_per_step: Optional[int] = None
    # environment
    hypotheses: str = "reference"
    n_frames: int = 40
    resync_frames: int = 10
    # episodes per compiled chunk (a tqdm tick, a metrics flush and a checkpoint each)
    chunk_episodes: Optional[int] = None

    def __post_init__(self):
        if self.task not in TARGETS:
            raise ValueError(f"unknown task {self.task!r}: expected one of {TARGETS}")
        model = self.model if self.model is not None else (
            "belief" if self.preset == "belief" else "rqn")
        if model not in MODELS:
            raise ValueError(f"unknown model {model!r}: expected one of {MODELS}")
        preset = self.preset if self.preset is not None else default_preset(model)
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}: expected one of {PRESETS}")
        object.__setattr__(self, "model", model)
        object.__setattr__(self, "preset", preset)
        for name, value in _PRESET_FIELDS[preset].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        for name in ("episodes", "n_envs", "batch_size", "updates_per_step", "eps_every",
                     "target_every", "n_frames", "resync_frames", "chunk_episodes",
                     "rqn_hidden", "belief_width", "belief_layers", "belief_action_hidden"):
            _int_at_least(name, getattr(self, name), 1)
        _int_at_least("replay_capacity", self.replay_capacity, 0)
        if self.replay_capacity == 0 and self.batch_size != self.n_envs:
            raise ValueError("without replay the batch is the step's n_envs transitions: "
                             f"batch_size must equal n_envs ({self.n_envs}), got {self.batch_size}")
        if 0 < self.replay_capacity < max(self.batch_size, self.n_envs):
            raise ValueError("replay_capacity must hold at least one batch and one step")
        parse_hypotheses(self.hypotheses)

    @property
    def replay(self) -> bool:
        return self.replay_capacity > 0

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=1, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "TrainConfig":
        fields = json.loads(text)
        for name, off in _REMOVED_FIELDS.items():
            if name not in fields:
                continue
            value = fields.pop(name)
            if name in _BELIEF_ONLY and fields.get("model") != "belief":
                continue
            if off is not None and value != off:
                raise ValueError(f"config.json sets {name}, an option physim no longer has: "
                                 "the run needs the version of physim that trained it")
        return config_from_json(cls, json.dumps(fields))


def default_episodes(preset: str) -> int:
    """Training episodes when none are asked for: the spec's 1,000 for "paper" and "fast";
    800 for "belief"."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}: expected one of {PRESETS}")
    return _PRESET_FIELDS[preset]["episodes"]


def default_preset(model: str) -> str:
    """The preset a model trains with when none is named: "belief" for the belief network,
    "paper" for the paper's three."""
    return "belief" if model == "belief" else "paper"


def make_config(preset: str = "paper", **overrides) -> TrainConfig:
    """The preset's TrainConfig with ``overrides`` (any field) applied on top."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}: expected one of {PRESETS}")
    return TrainConfig(preset=preset, **overrides)


def make_env(cfg: TrainConfig, split: str = "train", condition: Optional[int] = None):
    """The :class:`physim.env.PhysimEnv` of a run on the reference ``split`` (its 60 "train"
    or 20 "test" conditions): what it trains on ("train") and is evaluated on.

    Cached on the fields that matter, so that runs of one process share an environment and
    with it their compiled programs."""
    return _make_env(cfg.task, cfg.hypotheses, cfg.n_frames, cfg.resync_frames, split,
                     condition, observation_of(cfg.model))


def observation_of(model: str) -> str:
    """The environment observation a model reads: "frames+belief" for "belief", else the
    paper's "frames"."""
    return "frames+belief" if model == "belief" else "frames"


@functools.lru_cache(maxsize=16)
def _make_env(task, hypotheses, n_frames, resync_frames, split, condition, observation):
    # every argument positional: one cache entry per setting
    from physim.env import PhysimEnv
    from physim.observer import ObserverConfig

    if task != TARGETS[0]:  # the other task: the first one's env, re-targeted (it shares
        # its arrays, reset table and in-process compiled programs)
        return _make_env(TARGETS[0], hypotheses, n_frames, resync_frames, split, condition,
                         observation).with_target(task)
    space, conditions = named_split(hypotheses, split)
    cfg_obs = ObserverConfig(n_frames=n_frames, resync_frames=resync_frames)
    cfg_world = named_world(hypotheses)
    if space is None:
        return PhysimEnv(task, split=split, condition=condition, cfg_obs=cfg_obs,
                         observation=observation, cfg_world=cfg_world)
    return PhysimEnv(task, split=split, condition=condition, cfg_obs=cfg_obs, space=space,
                     conditions=conditions, observation=observation, cfg_world=cfg_world)
