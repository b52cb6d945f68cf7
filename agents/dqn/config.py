"""Static settings of a training run (SPEC section 5) and the named presets.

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
  :class:`agents.dqn.networks.BeliefQNetwork` with the per-puck and per-pair head ``"gated"``
  and no per-action table) on
  ``PhysimEnv(observation="frames+belief")``; 16 parallel episodes, the ``fast`` replay,
  8 minibatch updates per environment step, Adam 1e-3 and gamma = 0: each action
  is scored by its own expected information gain (a contextual bandit, as the greedy planner
  scores it), which needs no next-state evaluation. The models default to their preset
  (:func:`default_preset`).

Epsilon and the target copy count *completed* episodes over all parallel episodes (with one
episode at a time that is the spec's "every 20 games").

The environment: ``hypotheses`` "reference" (the 32 x 32 space and the reference conditions)
or "small:MxF" (a deterministic M x F subset, :func:`physim.hypotheses.small_space`, with the
reference start states and their truths folded into it, for tests); ``n_frames`` frames per
action (40; fewer only for tests).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import re
from typing import Optional

import numpy as np

from agents.dqn.networks import BELIEF_HEADS, MODELS
from physim.observer import TARGETS

PRESETS = ("paper", "fast", "belief")
REWARD_TARGETS = ("realized", "expected")
REWARD_SCALES = ("bits", "remaining")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    task: str = "mass"
    model: str = "rqn"
    preset: str = "paper"
    episodes: int = 1000
    seed: int = 0
    # learner
    gamma: float = 0.99
    learning_rate: float = 1e-4
    double_q: bool = False
    rqn_hidden: int = 16
    q_init: float = 0.0
    obs_norm: bool = False  # scale the observation's features to about [-1, 1] (networks)
    # the belief network (model "belief"): width and depth of its trunk, and whether it
    # reads the frames besides the belief summary
    belief_width: int = 256
    belief_layers: int = 2
    belief_frames: bool = False
    belief_head: str = "actions"  # agents.dqn.networks.BELIEF_HEADS
    # the per-action advantage table A_joint (False: the "actions" / "near" / "sense" /
    # "factors" head scores an action by its features alone; agents.dqn.networks.BeliefQNetwork)
    belief_table: bool = True
    # width of the per-action scorer of the "actions" / "near" / "sense" / "factors" heads
    # (the MLP on W h + U phi(s, a), and the "factors" head's per-factor MLPs)
    belief_action_hidden: int = 64
    # what the learner regresses on: "realized" (the environment's reward) or "expected"
    # (the taken action's expected reward under the belief before it, from K =
    # expected_truths truths drawn from that belief: physim.expected_gain); the episode's
    # stopping rule and its records use the realized reward either way
    reward_target: str = "realized"
    # the learner's reward units: "bits" (as the environment gives them) or "remaining"
    # (bits / the target entropy left before the action, at least 5% of the prior's): with
    # gamma = 0 the greedy action is the same, but the squared error weighs a late state's
    # order of actions as much as a first state's (model "belief", gamma = 0 only)
    reward_scale: str = "bits"
    expected_truths: int = 8
    # labelled actions: per episode and step, this many more actions drawn uniformly go into
    # the replay with their expected reward under the belief (PhysimEnv.expected_reward,
    # expected_truths truths), none of them taken: contrasts between actions in one state
    # (what the greedy argmax needs) that the agent's own one action per state does not
    # give. Each costs one more observer step. Needs gamma = 0 and replay.
    label_actions: int = 0
    # how labelled actions are scored: 0 = as above; M > 0 = the search's score
    # (agents.planning.search.subset_gains): all of a state's labelled actions simulated at once over
    # its M most probable hypotheses, the most probable as the truth, so a label costs
    # M + 1 worlds instead of the alive hypotheses (the search plays with that score)
    label_hypotheses: int = 0
    # N > 0: the first N of each state's label_actions are the network's own N best actions
    # by Q (the acting network's), the rest drawn uniformly: the search's proposals, so the
    # labels correct the scores where the greedy argmax looks (search distillation)
    label_top: int = 0
    # training start states: 0 = the spec's 60 training conditions; N > 0 = N conditions
    # drawn with the reference recipe from another generator
    # (physim.conditions.draw_conditions), so that a learner cannot fit its first decisions
    # to 60 fixed start states. Evaluation splits are the reference's either way.
    train_conditions: int = 0
    # exploration and target network, in completed episodes
    eps_start: float = 0.5
    eps_decay: float = 0.95
    eps_every: int = 20
    eps_min: float = 0.01
    target_every: int = 20
    # data: parallel episodes, replay (0 = online: learn from the step's own transitions)
    n_envs: int = 1
    replay_capacity: int = 0
    batch_size: int = 1
    updates_per_step: int = 1
    # environment
    hypotheses: str = "reference"
    n_frames: int = 40
    resync_frames: int = 10
    # episodes per compiled chunk (a tqdm tick, a metrics flush and a checkpoint each)
    chunk_episodes: int = 20

    def __post_init__(self):
        if self.task not in TARGETS:
            raise ValueError(f"unknown task {self.task!r}: expected one of {TARGETS}")
        if self.model not in MODELS:
            raise ValueError(f"unknown model {self.model!r}: expected one of {MODELS}")
        if self.preset not in PRESETS + ("custom",):
            raise ValueError(f"unknown preset {self.preset!r}: expected one of {PRESETS}")
        for name in ("episodes", "n_envs", "batch_size", "updates_per_step", "eps_every",
                     "target_every", "n_frames", "resync_frames", "chunk_episodes",
                     "rqn_hidden", "belief_width", "belief_layers", "expected_truths",
                     "belief_action_hidden"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"TrainConfig.{name} must be an int >= 1, got {v!r}")
        if self.belief_head not in BELIEF_HEADS:
            raise ValueError(f"unknown belief_head {self.belief_head!r}: expected one of "
                             f"{BELIEF_HEADS}")
        if not self.belief_table and self.belief_head not in ("actions", "near", "sense",
                                                              "factors", "gated"):
            raise ValueError("belief_table=False needs belief_head 'actions', 'near', "
                             "'sense', 'factors' or 'gated', got "
                             f"{self.belief_head!r}")
        if self.reward_target not in REWARD_TARGETS:
            raise ValueError(f"unknown reward_target {self.reward_target!r}: expected one of "
                             f"{REWARD_TARGETS}")
        if self.reward_scale not in REWARD_SCALES:
            raise ValueError(f"unknown reward_scale {self.reward_scale!r}: expected one of "
                             f"{REWARD_SCALES}")
        if self.reward_scale != "bits" and (self.model != "belief" or self.gamma != 0):
            raise ValueError(f"reward_scale={self.reward_scale!r} reads the belief "
                             "observation and keeps the greedy action only for a bandit: it "
                             f"needs model 'belief' and gamma = 0, got {self.model!r}, "
                             f"gamma = {self.gamma}")
        v = self.label_actions
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"label_actions must be an int >= 0, got {self.label_actions!r}")
        if self.label_actions and (self.gamma != 0 or not self.replay):
            raise ValueError("label_actions needs gamma = 0 (a labelled action has no next "
                             "state) and a replay buffer (replay_capacity > 0)")
        if self.label_hypotheses and not self.label_actions:
            raise ValueError("label_hypotheses scores labelled actions: it needs "
                             "label_actions > 0")
        v = self.label_top
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not (
                0 <= v <= self.label_actions):
            raise ValueError("label_top must be an int in [0, label_actions = "
                             f"{self.label_actions}], got {self.label_top!r}")
        for name in ("replay_capacity", "train_conditions", "label_hypotheses"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"TrainConfig.{name} must be an int >= 0, got {v!r}")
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
        return config_from_json(cls, text)


def config_from_json(cls, text: str, defaults: Optional[dict] = None):
    """``cls(**fields)`` of a run's config.json text, refusing fields ``cls`` does not have
    (ValueError); ``defaults`` fill fields that older runs did not write."""
    fields = {**(defaults or {}), **json.loads(text)}
    unknown = set(fields) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"config.json has unknown {cls.__name__} fields {sorted(unknown)}")
    return cls(**fields)


_PRESET_FIELDS = {
    "paper": dict(n_envs=1, replay_capacity=0, batch_size=1, updates_per_step=1,
                  double_q=False, chunk_episodes=20),
    "fast": dict(n_envs=8, replay_capacity=20000, batch_size=64, updates_per_step=4,
                 double_q=True, gamma=0.5, chunk_episodes=40),
    "belief": dict(model="belief", n_envs=16, replay_capacity=20000, batch_size=64,
                   updates_per_step=8, double_q=True, gamma=0.0, learning_rate=1e-3,
                   belief_head="gated", belief_table=False, chunk_episodes=40),
}


_PRESET_EPISODES = {"paper": 1000, "fast": 1000, "belief": 800}


def default_episodes(preset: str) -> int:
    """Training episodes when none are asked for: the spec's 1,000 for "paper" and "fast";
    the tuned budget for "belief" (README, "Which agent to use")."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}: expected one of {PRESETS}")
    return _PRESET_EPISODES[preset]


def default_preset(model: str) -> str:
    """The preset a model trains with when none is named: "belief" for the belief network,
    "paper" for the paper's three."""
    return "belief" if model == "belief" else "paper"


def make_config(preset: str = "paper", **overrides) -> TrainConfig:
    """The preset's TrainConfig with ``overrides`` (any field) applied on top."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}: expected one of {PRESETS}")
    fields = dict(_PRESET_FIELDS[preset])
    fields.update(overrides)
    return TrainConfig(preset=preset, **fields)


def parse_hypotheses(text: str) -> Optional[tuple[int, int]]:
    """"reference" -> None; "small:MxF" -> (M, F) (ValueError otherwise)."""
    if text == "reference":
        return None
    m = re.fullmatch(r"small:(\d+)x(\d+)", text)
    if not m:
        raise ValueError(f"hypotheses must be 'reference' or 'small:MxF', got {text!r}")
    return int(m.group(1)), int(m.group(2))


def make_env(cfg: TrainConfig, split: str = "train", condition: Optional[int] = None):
    """The :class:`physim.env.PhysimEnv` of a run on the reference ``split`` (its 60 "train"
    or 20 "test" conditions): what it is evaluated on, and trained on unless
    ``cfg.train_conditions`` asks for drawn start states (:func:`training_env`).

    Cached on the fields that matter, so that runs of one process share an environment and
    with it their compiled programs."""
    return _make_env(cfg.task, cfg.hypotheses, cfg.n_frames, cfg.resync_frames, split,
                     condition, observation_of(cfg.model), 0)


def training_env(cfg: TrainConfig):
    """The environment a run trains on: ``make_env(cfg, "train")``, or with
    ``cfg.train_conditions = N > 0`` the same task over N drawn conditions
    (:func:`physim.conditions.draw_conditions`). Observation and action shapes are the
    same either way, so a checkpoint restores with either."""
    if cfg.train_conditions == 0:
        return make_env(cfg, "train")
    return _make_env(cfg.task, cfg.hypotheses, cfg.n_frames, cfg.resync_frames, "train",
                     None, observation_of(cfg.model), cfg.train_conditions)


def observation_of(model: str) -> str:
    """The environment observation a model reads: "frames+belief" for "belief", else the
    paper's "frames"."""
    return "frames+belief" if model == "belief" else "frames"


@functools.lru_cache(maxsize=16)
def _make_env(task, hypotheses, n_frames, resync_frames, split, condition, observation,
              drawn):  # every argument positional: one cache entry per setting
    from physim.conditions import draw_conditions, draw_reference, make_condition_set
    from physim.env import PhysimEnv
    from physim.hypotheses import small_space
    from physim.observer import ObserverConfig

    from physim.conditions import SPLITS
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}: expected one of {SPLITS}")
    cfg_obs = ObserverConfig(n_frames=n_frames, resync_frames=resync_frames)
    small = parse_hypotheses(hypotheses)
    if task != TARGETS[0]:  # the other task: the first one's env, re-targeted (it shares
        # its arrays, reset table and in-process compiled programs)
        return _make_env(TARGETS[0], hypotheses, n_frames, resync_frames, split, condition,
                         observation, drawn).with_target(task)
    if drawn:
        space = draw_reference()[0] if small is None else small_space(*small)
        return PhysimEnv(task, split=split, condition=condition, cfg_obs=cfg_obs, space=space,
                         conditions=draw_conditions(drawn, space), observation=observation)
    if small is None:
        return PhysimEnv(task, split=split, condition=condition, cfg_obs=cfg_obs,
                         observation=observation)
    space = small_space(*small)
    _, train, test = draw_reference()
    conds = train if split == "train" else test
    conds = make_condition_set(conds.pos, conds.vel, conds.mass_index % small[0],
                               conds.force_index % small[1], space)
    return PhysimEnv(task, split=split, condition=condition, cfg_obs=cfg_obs, space=space,
                     conditions=conds, observation=observation)
