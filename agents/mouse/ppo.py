"""brax's PPO on the free-mouse task: its settings, networks and trained policies.

The trainer is ``brax.training.agents.ppo.train.train``, imported and called unchanged
(:func:`ppo_kwargs` gives its keyword arguments); the networks are brax's
``ppo_networks.make_ppo_networks`` with the layer sizes of :class:`MousePPOConfig`
(:func:`network_factory`). A run's checkpoint is brax's own (``brax.training.agents.ppo.
checkpoint``: the normaliser, policy and value parameters and ``ppo_network_config.json``),
and :func:`load_policy` reads its parameters back with brax's ``checkpoint.load``.

:class:`MousePPOConfig` is frozen and round-trips through JSON (``DIR/config.json``). The
defaults (docs/mouse.md has the measurements behind them): 64 parallel games, unrolls of 16
windows, 4 minibatches of 64 unrolls (4,096 windows per update, 4 passes), Adam 3e-4,
entropy cost 1e-3, gamma 0.95 per window, GAE 0.95, observation normalisation with the
normalised inputs clipped to +-5 (``obs_clip``), policy and value MLPs of 64 x 64, 1,572,864
windows (384 updates, 12 epochs), and a residual policy (``residual="scripted_uncertain"``:
the policy's mean starts at :mod:`agents.mouse.scripted`'s belief-aimed controller and PPO
learns a correction; ``residual=""`` is brax's MLP alone). The run trains on the
``small:8x8`` hypothesis space (``hypotheses``) and is evaluated on the reference space
(``eval_hypotheses``): a window of the 65-world observer costs a sixth of the 1,025-world
one, so the 15-minute budget holds 1.6 M windows instead of 200 k, and on the reference
space PPO had not learned in 200 k (docs/mouse.md); the mouse observation's layout is the
same on every space (:mod:`physim.mouse`), so the policy plays there unchanged.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Callable

import jax.numpy as jnp
import numpy as np

from physim._brax import brax  # noqa: F401  (brax, without mujoco's import-time print)
from brax.training import networks as brax_networks, types
from brax.training.acme import running_statistics
from brax.training.agents.ppo import checkpoint as ppo_checkpoint
from brax.training.agents.ppo import networks as ppo_networks

from agents.mouse import scripted as mouse_scripted, ppo_compat
from agents.config_json import config_from_json
from physim.conditions import SPLITS, named_split, named_world, parse_hypotheses
from physim.mouse import BELIEF_LAYOUT, MAX_WINDOWS, MOUSE_FEATURES, MouseEnv
from physim.observer import TARGETS

ppo_compat.ensure()  # brax's PPO calls jax.device_put_replicated (gone in jax 0.10)


RUN_KIND = "mouse_ppo"


def is_mouse_run(run_dir: Path) -> bool:
    """Whether ``run_dir/config.json`` is a mouse PPO run's (its ``kind``)."""
    path = Path(run_dir) / "config.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("kind") == RUN_KIND


RESIDUALS = ("", "scripted", "scripted_uncertain")
# with residual="scripted": added to the std's pre-softplus output, so the initial std before
# tanh is about softplus(-1) = 0.31 instead of softplus(0) = 0.69 (brax's tanh_normal)
RESIDUAL_STD_OFFSET = -1.0
RESIDUAL_INPUTS = ("all", "physical")
# MousePPOConfig.residual_inputs's default: "physical" where a residual policy reads the
# "frames+belief" observation, "all" otherwise (resolved on creation; config.json holds it)
AUTO = "auto"


def physical_inputs() -> np.ndarray:
    """bool [243]: the entries of the "frames+belief" mouse observation whose meaning and
    distribution do not depend on the hypothesis space (``residual_inputs="physical"``): the
    frames [160], the cursor [2], the pucks [16], the cursor's offsets [12] and the mouse
    features [10]; not the target and mismatched entropies [2], the factor marginals [30],
    the actions taken [1] or the entropy left per puck and pair [10] (physim.belief_obs's
    blocks, in its order; their places: physim.mouse.BELIEF_LAYOUT)."""
    at = BELIEF_LAYOUT
    keep = np.ones(at.stop + MOUSE_FEATURES, bool)
    for block in (at.entropies, at.factor_marginals, at.actions_taken, at.unknown):
        keep[block] = False
    return keep


def _check_residual(residual: str, residual_inputs: str = "all", observation=None,
                    inputs: tuple = RESIDUAL_INPUTS) -> None:
    """ValueError unless ``residual`` is one of RESIDUALS and ``residual_inputs`` one of
    ``inputs``, a value other than "all" going with a residual policy. Where the run's
    ``observation`` is given (None: not known here), residual_inputs other than "all" and
    ``residual="scripted_uncertain"`` also need it to be "frames+belief"."""
    if residual not in RESIDUALS:
        raise ValueError(f"residual must be one of {RESIDUALS}, got {residual!r}")
    if residual_inputs not in inputs:
        raise ValueError(f"residual_inputs must be one of {inputs}, got {residual_inputs!r}")
    belief = observation in (None, "frames+belief")
    if residual_inputs != "all" and (not residual or not belief):
        got = f"residual={residual!r}" + ("" if observation is None
                                          else f", observation={observation!r}")
        raise ValueError(f'residual_inputs={residual_inputs!r} masks the belief summary of a '
                         'residual policy: it needs a residual and observation="frames+belief" '
                         f'(got {got})')
    if residual == "scripted_uncertain" and not belief:
        raise ValueError('residual="scripted_uncertain" reads the belief summary: it needs '
                         f'observation="frames+belief", got {observation!r} (residual='
                         '"" or "scripted" for a policy without it)')


@dataclasses.dataclass(frozen=True)
class MousePPOConfig:
    """Settings of one PPO run on the mouse task (``DIR/config.json``). Checked on creation
    (ValueError), before anything is built or jitted."""

    task: str = "mass"
    seed: int = 0
    kind: str = RUN_KIND           # marks a mouse run's config.json (is_mouse_run)
    num_timesteps: int = 1_572_864  # environment steps (windows) in all; 384 updates
    num_envs: int = 64
    unroll_length: int = 16
    batch_size: int = 64           # unrolls per minibatch
    num_minibatches: int = 4
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-3
    discounting: float = 0.95
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    max_grad_norm: float = 1.0
    normalize_observations: bool = True
    # normalised observations are clipped to [-obs_clip, obs_clip] (0: not clipped) inside
    # the networks: a feature that never varied in training (std 1e-6) cannot blow up later
    obs_clip: float = 5.0
    # inputs whose running standard deviation is at most obs_min_std (brax floors it at 1e-6)
    # never varied in training: they are fed as 0, the value they always had there, so that
    # a policy trained on a small space ignores them on the reference space (0: not applied)
    obs_min_std: float = 1e-4
    policy_layers: tuple = (64, 64)
    init_noise_std: float = 1.0    # the policy's initial std before tanh (brax's default 1)
    value_layers: tuple = (64, 64)
    num_evals: int = 13            # brax's epochs + 1 (12 epochs of 32 updates); checkpoints
    # redraw every game's condition after each epoch (brax's auto-reset keeps it)
    num_resets_per_eval: int = 1
    hypotheses: str = "small:8x8"  # the space trained on: "reference" or "small:MxF"
    eval_hypotheses: str = "reference"  # the space evaluate plays the run on
    observation: str = "frames+belief"
    # "scripted": the policy's pre-tanh action mean is agents.mouse.scripted's action (atanh
    # of 0.95 x it) plus the MLP's output, and its std starts lower (a residual policy);
    # "scripted_uncertain": the same around the controller with aim="uncertain" (it picks
    # the pucks by the belief; needs observation "frames+belief"), at the task's defaults;
    # "": the MLP alone (brax's make_ppo_networks as it is)
    residual: str = "scripted_uncertain"
    # what the residual's MLP reads (the controller and the value network always read all):
    # "all" the whole observation; "physical" the frames, the cursor, the pucks, the cursor's
    # offsets and the mouse features, without the entries whose distribution depends on the
    # hypothesis space (entropies, factor marginals, actions taken, entropy left), which are
    # fed as the normaliser's mean (0 after normalisation); see physical_inputs. "auto" (the
    # default) resolves on creation to "physical" where there is a residual and the
    # "frames+belief" observation, else to "all"; runs from before the field read as "all"
    residual_inputs: str = AUTO

    def __post_init__(self):
        if self.residual_inputs == AUTO:
            object.__setattr__(self, "residual_inputs", "physical" if self.residual and (
                self.observation == "frames+belief") else "all")
        _check_residual(self.residual, self.residual_inputs, self.observation,
                        inputs=RESIDUAL_INPUTS + (AUTO,))
        if self.kind != RUN_KIND:
            raise ValueError(f"MousePPOConfig.kind must be {RUN_KIND!r}, got {self.kind!r}")
        if self.task not in TARGETS:
            raise ValueError(f"task must be one of {TARGETS}, got {self.task!r}")
        parse_hypotheses(self.hypotheses)
        parse_hypotheses(self.eval_hypotheses)
        if named_world(self.hypotheses) != named_world(self.eval_hypotheses):
            raise ValueError(f"hypotheses {self.hypotheses!r} and eval_hypotheses "
                             f"{self.eval_hypotheses!r} play in different worlds: a run is "
                             f"evaluated in the world it trained in (e.g. eval_hypotheses="
                             f"bramley2018 for a bramley2018 space)")
        object.__setattr__(self, "policy_layers", tuple(int(x) for x in self.policy_layers))
        object.__setattr__(self, "value_layers", tuple(int(x) for x in self.value_layers))
        for name in ("num_timesteps", "num_envs", "unroll_length", "batch_size",
                     "num_minibatches", "num_updates_per_batch", "num_evals"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"MousePPOConfig.{name} must be an int >= 1, got {v!r}")
        if self.num_resets_per_eval < 0:
            raise ValueError("MousePPOConfig.num_resets_per_eval must be >= 0")
        if (self.batch_size * self.num_minibatches) % self.num_envs:
            raise ValueError(f"batch_size x num_minibatches ({self.batch_size} x "
                             f"{self.num_minibatches}) must be a multiple of num_envs "
                             f"({self.num_envs}), as brax's PPO requires")
        if not 0.0 <= self.discounting <= 1.0 or not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError("discounting and gae_lambda must lie in [0, 1]")
        if not self.obs_clip >= 0:
            raise ValueError(f"obs_clip must be >= 0, got {self.obs_clip!r}")
        if not self.obs_min_std >= 0:
            raise ValueError(f"obs_min_std must be >= 0, got {self.obs_min_std!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate!r}")
        if not self.policy_layers or not self.value_layers or min(
                self.policy_layers + self.value_layers) < 1:
            raise ValueError("policy_layers and value_layers need at least one layer >= 1")

    @property
    def steps_per_update(self) -> int:
        """Windows collected per PPO update: batch_size x num_minibatches x unroll_length."""
        return self.batch_size * self.num_minibatches * self.unroll_length

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "MousePPOConfig":
        # runs from before these fields trained unclipped, fed every input as normalised, had
        # no residual and fed the residual's MLP every input
        return config_from_json(cls, text, defaults=dict(obs_clip=0.0, obs_min_std=0.0,
                                                         residual="", residual_inputs="all"))


def make_env(cfg: MousePPOConfig, split: str = "train") -> MouseEnv:
    """The mouse task a run trains on (on ``cfg.hypotheses``); its conditions and hypothesis
    space are the discrete task's for the same ``hypotheses`` (agents.dqn.config.make_env)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}: expected one of {SPLITS}")
    return _make_env(cfg.task, cfg.hypotheses, split, cfg.observation)


def make_eval_env(cfg: MousePPOConfig, split: str = "test") -> MouseEnv:
    """The mouse task a run is evaluated on: ``cfg.eval_hypotheses`` (the reference space
    unless set). The observation's layout does not depend on the space, so a policy trained
    on a small space plays here."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}: expected one of {SPLITS}")
    return _make_env(cfg.task, cfg.eval_hypotheses, split, cfg.observation)


@functools.lru_cache(maxsize=8)
def _make_env(task: str, hypotheses: str, split: str, observation: str) -> MouseEnv:
    space, conditions = named_split(hypotheses, split)
    cfg_world = named_world(hypotheses)
    if space is None:
        return MouseEnv(task, split=split, observation=observation, cfg_world=cfg_world)
    return MouseEnv(task, split=split, space=space, conditions=conditions,
                    observation=observation, cfg_world=cfg_world)


def network_factory(cfg: MousePPOConfig) -> Callable:
    """brax's ``make_ppo_networks`` with the run's layer sizes and initial noise, its inputs
    clipped after brax's normalisation (:func:`clipped_ppo_networks`); a partial, so that
    brax's checkpoint records the settings in ``ppo_network_config.json``."""
    clip = cfg.obs_clip if cfg.normalize_observations else 0.0
    min_std = cfg.obs_min_std if cfg.normalize_observations else 0.0
    return functools.partial(clipped_ppo_networks, obs_clip=clip, obs_min_std=min_std,
                             policy_hidden_layer_sizes=cfg.policy_layers,
                             value_hidden_layer_sizes=cfg.value_layers,
                             init_noise_std=cfg.init_noise_std, residual=cfg.residual,
                             residual_task=cfg.task, residual_inputs=cfg.residual_inputs)


def clipped_ppo_networks(observation_size, action_size,
                         preprocess_observations_fn=types.identity_observation_preprocessor,
                         obs_clip: float = 0.0, obs_min_std: float = 0.0,
                         policy_hidden_layer_sizes=(32,) * 4,
                         value_hidden_layer_sizes=(256,) * 5, init_noise_std: float = 1.0,
                         residual: str = "", residual_task: str = "mass",
                         residual_inputs: str = "all"):
    """``ppo_networks.make_ppo_networks`` whose preprocessing (brax's running normalisation,
    as ``ppo.train`` passes it) is followed by a clip to [-obs_clip, obs_clip] (0: none),
    as brax's ``running_statistics.normalize(max_abs_value=...)`` would do, and by zeroing
    the inputs whose running std (``params.std``, the normaliser's state) is at most
    ``obs_min_std`` (0: none): in training they were constant, so normalised to 0 there. The
    other arguments are ``make_ppo_networks``'s (their defaults too), named here so that
    brax's checkpoint records them. ``residual`` and ``residual_inputs``: as
    :class:`MousePPOConfig`'s, with the controller's task ``residual_task``."""
    _check_residual(residual, residual_inputs)
    if obs_clip > 0 or obs_min_std > 0:
        inner = preprocess_observations_fn

        def preprocess_observations_fn(obs, params):
            x = inner(obs, params)
            if obs_clip > 0:
                x = jnp.clip(x, -obs_clip, obs_clip)
            if obs_min_std > 0:
                x = jnp.where(params.std > obs_min_std, x, 0.0)
            return x

    nets = ppo_networks.make_ppo_networks(
        observation_size, action_size, preprocess_observations_fn=preprocess_observations_fn,
        policy_hidden_layer_sizes=policy_hidden_layer_sizes,
        value_hidden_layer_sizes=value_hidden_layer_sizes, init_noise_std=init_noise_std)
    if residual:
        aim = "uncertain" if residual == "scripted_uncertain" else "far"
        controller = mouse_scripted.scripted_mouse_policy(aim=aim, task=residual_task)
        keep = None
        if residual_inputs == "physical":
            keep = physical_inputs()
            if int(np.prod(observation_size)) != keep.size:  # brax passes an int or a shape
                raise ValueError(f'residual_inputs="physical" needs the {keep.size}-entry '
                                 f'"frames+belief" observation, got {observation_size}')
        nets = nets.replace(policy_network=_scripted_residual(nets.policy_network, controller,
                                                              keep))
    return nets


def _scripted_residual(policy_network, controller, keep=None):
    """brax's policy network whose output [..., 6] (pre-tanh mean [3] | std before softplus
    [3]) gets atanh(0.95 x ``controller``'s action) added to its mean and
    RESIDUAL_STD_OFFSET to its std, and whose last layer starts at 0.01 x brax's init: the
    MLP learns a correction to agents.mouse.scripted, which reads the raw observation
    (before brax's normalisation). ``keep`` (bool [D] or None): the MLP reads only those
    entries; the others are replaced by the normaliser's running mean (0 when not
    normalising), so they reach it as 0."""
    act = controller.act
    base = policy_network.apply

    def apply(processor_params, policy_params, obs):
        seen = obs
        if keep is not None:
            fill = getattr(processor_params, "mean", None)
            fill = jnp.zeros_like(obs) if fill is None else jnp.broadcast_to(fill, obs.shape)
            seen = jnp.where(jnp.asarray(keep), obs, fill)
        out = base(processor_params, policy_params, seen)
        mean = jnp.arctanh(0.95 * act(None, None, obs))
        shift = jnp.concatenate([mean, jnp.full_like(mean, RESIDUAL_STD_OFFSET)], axis=-1)
        return out + shift

    def init(key):
        # the last layer's kernel scaled by 0.01 (as PPO implementations do for the policy's
        # head), so that the first policy is the controller plus small noise
        params = policy_network.init(key)
        layers = params["params"]
        last = max(layers, key=lambda name: int(name.rsplit("_", 1)[-1]))
        head = dict(layers[last], kernel=0.01 * layers[last]["kernel"])
        return {**params, "params": {**layers, last: head}}

    return brax_networks.FeedForwardNetwork(init=init, apply=apply)


def ppo_kwargs(cfg: MousePPOConfig) -> dict:
    """Keyword arguments of ``brax.training.agents.ppo.train.train`` for ``cfg`` (all but the
    environment, callbacks and checkpoint path). Brax's evaluator is off (``run_evals``
    False: its games would cost as many windows as training); the progress callback gets
    brax's training metrics instead (``log_training_metrics``, the finished episodes' mean
    return and length, every update)."""
    return dict(num_timesteps=cfg.num_timesteps, num_envs=cfg.num_envs,
                episode_length=MAX_WINDOWS, unroll_length=cfg.unroll_length,
                batch_size=cfg.batch_size, num_minibatches=cfg.num_minibatches,
                num_updates_per_batch=cfg.num_updates_per_batch,
                learning_rate=cfg.learning_rate, entropy_cost=cfg.entropy_cost,
                discounting=cfg.discounting, gae_lambda=cfg.gae_lambda,
                clipping_epsilon=cfg.clipping_epsilon, max_grad_norm=cfg.max_grad_norm,
                normalize_observations=cfg.normalize_observations,
                network_factory=network_factory(cfg), seed=cfg.seed, num_evals=cfg.num_evals,
                num_resets_per_eval=cfg.num_resets_per_eval, run_evals=False,
                log_training_metrics=True, training_metrics_steps=cfg.steps_per_update)


def latest_checkpoint(run_dir: Path) -> Path:
    """The newest of brax's checkpoint folders in ``run_dir/checkpoint`` (FileNotFoundError
    if there is none)."""
    steps = sorted(p for p in (Path(run_dir) / "checkpoint").glob("[0-9]" * 12) if p.is_dir())
    if not steps:
        raise FileNotFoundError(f"{run_dir}/checkpoint holds no brax checkpoint")
    return steps[-1].absolute()


def load_policy(run_dir: Path, deterministic: bool = True, obs_clip=None, obs_min_std=None):
    """(MousePPOConfig, policy) of the run in ``run_dir``, from its latest checkpoint;
    ``policy(obs [N, D], key) -> (actions [N, 3], extras)`` (deterministic: the squashed
    mean, as brax's ``deterministic_eval``).

    The parameters are read by brax's ``ppo.checkpoint.load``; the network is rebuilt from
    the run's config.json with :func:`network_factory`, and the policy made by brax's
    ``make_inference_fn``. (brax 0.14.2's own ``load_policy`` cannot read the
    ``ppo_network_config.json`` it writes for ``make_ppo_networks``: it looks up the
    ``mean_kernel_init_fn`` it saved as null among its initialisers, a KeyError.)
    ``obs_clip`` and ``obs_min_std`` (floats) play the run with that clip or floor instead
    of the ones it trained with (the returned config says which were used)."""
    cfg = MousePPOConfig.from_json((Path(run_dir) / "config.json").read_text())
    if obs_clip is not None:
        cfg = dataclasses.replace(cfg, obs_clip=float(obs_clip))
    if obs_min_std is not None:
        cfg = dataclasses.replace(cfg, obs_min_std=float(obs_min_std))
    params = ppo_checkpoint.load(latest_checkpoint(run_dir))
    env = make_eval_env(cfg, "test")
    normalize = running_statistics.normalize if cfg.normalize_observations else (
        lambda x, y: x)
    network = network_factory(cfg)(env.observation_size, env.action_size,
                                   preprocess_observations_fn=normalize)
    make_policy = ppo_networks.make_inference_fn(network)
    return cfg, make_policy(tuple(params), deterministic=deterministic)
