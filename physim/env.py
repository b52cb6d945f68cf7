"""The active-learning task as a Brax environment (docs/spec.md, sections 2-4).

:class:`PhysimEnv` is a ``brax.envs.base.Env``. One episode:

* ``reset(rng)``: pick a start condition (fixed, or uniform over the split, drawn from ``rng``),
  run the passive window of T frames (nothing controlled; it gives the first observation and
  does not update the uniform prior), put the cursor at (0, 0). The passive windows of all
  conditions are simulated once per environment, on first use, by the program ``step`` runs
  for one episode, and looked up after that (:func:`passive_table`), so compiled programs
  that reset carry no physics for it.
* ``step(state, action)``: decode the action (0..644) from the cursor, observe it with the
  Bayesian observer (:func:`physim.observer.observe_action`), reward = the drop in entropy of
  the *target* marginal (bits), metrics: ``target_bits`` (the reward) and ``mismatched_bits``
  (the same drop for the other marginal). ``done`` (float32 0 / 1, as brax does) once the
  summed target reward reaches ``0.95 *`` the initial target entropy or after 24 actions.

Observation: ``state.obs`` is float32 [640], the last action's (or the passive window's)
[T=40, 4 pucks, (m, phi in [0, 2 pi), x, y)] flattened in C order; the unflattened [40, 4, 4]
array is ``state.info["observation"]``. With ``observation="frames+belief"`` the observer's
belief summary follows the frames (marginals, entropies, actions taken, cursor, the pucks'
state, the cursor's offset from each puck, the entropy left per puck and pair; layout in
:mod:`physim.belief_obs`): float32 [777] on the reference space.

Where the episode's state lives. Brax's ``AutoResetWrapper`` restores only ``pipeline_state``
and ``obs`` on ``done`` (never ``info``), so everything ``step`` needs is an
:class:`EpisodeState` in ``state.pipeline_state`` and ``step`` reads only from there; ``info``
carries a copy of the same fields after every reset / step (keys below), for reading. After an
auto-reset ``info`` still shows the finished episode until the next step. As usual with that
wrapper, an auto-reset restarts from the *same* first state (same condition) that ``reset``
produced for that batch entry.

``state.info`` keys: ``belief`` (ObserverState), ``log_posterior`` [H], ``world`` (PuckState
with warm-start impulses), ``cursor`` [2], ``frames`` (int32, frames simulated including the
passive window), ``n_actions`` (int32), ``cum_reward`` and ``cum_mismatched`` (float32, bits),
``condition`` (int32 index into the split / condition set), ``true_masses`` [4],
``true_forces`` [4, 4], ``observation`` [40, 4, 4].

Actions. A Python / numpy int outside 0..644 raises ValueError (TypeError for a non-int) before
any tracing; so does a concrete (non-traced) jax integer scalar. A traced action cannot be
checked: it is clipped into 0..644. An action of shape [645] (one-hot or logits, brax's
"action vector") is taken as its argmax. Steps after ``done`` are not blocked (brax
convention: the wrappers reset); they keep observing and counting.

The target as data. Which marginal is the reward (and the belief summary's order and the
stopping threshold) is read in compiled code from ``env.target_index`` (0 mass, 1 force, the
order of :data:`physim.observer.TARGETS`), a value rather than a Python branch, as gymnax
passes ``EnvParams``. ``env.with_target_index(i)`` returns the same environment reading its
target from ``i``, which may be traced: a program jitted with the index as an argument is
then one program for both tasks (the same HLO, so JAX's persistent compilation cache hands
the one a mass job compiled to a force job). Outside such a program nothing changes: the
target is the one the env was made with, and ``env.target`` names it.

Registered as ``"physim_mass"`` and ``"physim_force"``: ``brax.envs.get_environment("physim_mass",
split="test", condition=0)``.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from typing import Optional

from physim._brax import brax  # brax, without mujoco's import-time print
import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct

from physim import belief_obs, expected_gain
from physim import observer as O
from physim.actions import N_ACTIONS, decode_action, validate_action
from physim.conditions import SPLITS, ConditionSet, draw_reference, make_condition_set
from physim.physics.config import WorldConfig
from physim.hypotheses import HypothesisSpace
from physim.physics.state import N_PUCKS, PuckState

MAX_ACTIONS = 24
"""An episode ends after at most this many actions (docs/spec.md, section 4)."""
DONE_FRACTION = 0.95
"""... or once the summed target reward reaches this fraction of the initial target entropy."""


@struct.dataclass
class EpisodeState:
    """Everything ``step`` needs (``state.pipeline_state``); leaves may carry batch axes.

    belief: ObserverState [H]; world: PuckState [4, 2] with impulses; cursor: float32 [2];
    frames, n_actions, condition: int32 []; cum_reward, cum_mismatched: float32 [] (bits);
    true_masses: float32 [4]; true_forces: float32 [4, 4].
    """

    belief: O.ObserverState
    world: PuckState
    cursor: jax.Array
    frames: jax.Array
    n_actions: jax.Array
    cum_reward: jax.Array
    cum_mismatched: jax.Array
    condition: jax.Array
    true_masses: jax.Array
    true_forces: jax.Array


@struct.dataclass
class ResetTable:
    """The state after each condition's passive window: world PuckState [N, 4, 2] with
    warm-start impulses, observation float32 [N, T, 4, 4]."""

    world: PuckState
    observation: jax.Array


def passive_table(cfg_world: WorldConfig, cfg_obs: O.ObserverConfig, space: O.SpaceArrays,
                  pos, vel, masses, forces) -> ResetTable:
    """observe_passive for N conditions: pos, vel [N, 4, 2], masses [N, 4], forces [N, 4, 4]
    -> ResetTable [N]. Concrete arrays only (it runs eagerly, also when called while a
    program is being traced, with the same result bit for bit).

    Each condition runs through the very program that ``env.step`` runs for one episode: the
    observer's pruned program (:func:`physim.observer.simulate_log_likelihood`) with no puck
    controlled and no hypothesis simulated (``active`` False), so that an eager ``reset`` and
    ``step`` compile the physics once between them, and a persistent-cache hit serves both."""
    masses = np.asarray(masses, np.float32)
    forces = np.asarray(forces, np.float32)
    worlds, observations = [], []
    # evaluated now, also inside a trace; not under ensure_compile_time_eval, whose constant
    # folding is part of jit's cache key and moves the physics' rounding (the table would then
    # depend on where it was first needed, and an eager step would compile the program again)
    with jax.core.eval_context():
        path = jnp.zeros((cfg_obs.n_frames, 2), jnp.float32)
        log_prior = O.init_observer(space).log_posterior
        for c in range(np.shape(pos)[0]):
            world = PuckState(pos=jnp.asarray(pos[c], jnp.float32),
                              vel=jnp.asarray(vel[c], jnp.float32))
            final, observation, _ = O.simulate_log_likelihood(
                cfg_world, dataclasses.replace(cfg_obs, prune=True), world, masses[c],
                forces[c], jnp.zeros((), jnp.int32), path, space.masses, space.forces,
                log_prior, active=jnp.zeros((), bool))
            worlds.append(final)
            observations.append(observation)
        stack = lambda *a: jnp.asarray(np.stack([np.asarray(x) for x in a]))  # noqa: E731
        return ResetTable(world=jax.tree_util.tree_map(stack, *worlds),
                          observation=stack(*observations))


def _info(ep: EpisodeState, observation) -> dict:
    return dict(belief=ep.belief, log_posterior=ep.belief.log_posterior, world=ep.world,
                cursor=ep.cursor, frames=ep.frames, n_actions=ep.n_actions,
                cum_reward=ep.cum_reward, cum_mismatched=ep.cum_mismatched,
                condition=ep.condition, true_masses=ep.true_masses,
                true_forces=ep.true_forces, observation=observation)


class PhysimEnv(Env):
    """Infer the pucks' masses or forces by moving them (brax Env; see the module docstring).

    Args:
      target: "mass" or "force" (ValueError otherwise), the property the reward is about.
      split: "train" or "test" (the reference's 60 / 20 conditions); ignored if ``conditions``
        is given.
      condition: int index into the split's conditions (ValueError if out of range), or None
        to draw one uniformly at every ``reset`` from its rng.
      cfg_world: physim.WorldConfig (default WorldConfig()).
      cfg_obs: observer.ObserverConfig (default ObserverConfig(); its n_frames is T).
      space: the HypothesisSpace (default: the reference 32 x 32 of ``draw_reference``).
      conditions: optional ConditionSet to use instead of the split (e.g. for a small space).
        Either way the true masses / forces are looked up in ``space`` from each condition's
        mass_index / force_index (ValueError if they do not fit it), so the truth is always
        one of the hypotheses.
      seed: the reference generator's seed (default 0).
      observation: "frames" (default: the paper's [640] frames) or "frames+belief" (the frames,
        then the observer's belief summary: :mod:`physim.belief_obs` gives the layout).
    """

    def __init__(self, target: str = "mass", split: str = "train",
                 condition: Optional[int] = None, cfg_world: Optional[WorldConfig] = None,
                 cfg_obs: Optional[O.ObserverConfig] = None,
                 space: Optional[HypothesisSpace] = None,
                 conditions: Optional[ConditionSet] = None, seed: int = 0,
                 observation: str = "frames"):
        self._target = O.check_target(target)
        self._observation = belief_obs.check_observation(observation)
        if conditions is None and split not in SPLITS:
            raise ValueError(f"unknown split {split!r}: expected one of {SPLITS}")
        self._cfg_world = WorldConfig() if cfg_world is None else cfg_world
        self._cfg_obs = O.ObserverConfig() if cfg_obs is None else cfg_obs
        if not isinstance(self._cfg_world, WorldConfig):
            raise ValueError(f"cfg_world must be a physim.WorldConfig, got "
                             f"{type(self._cfg_world).__name__}")
        if not isinstance(self._cfg_obs, O.ObserverConfig):
            raise ValueError(f"cfg_obs must be an ObserverConfig, got "
                             f"{type(self._cfg_obs).__name__}")
        if space is None or conditions is None:
            ref_space, train, test = draw_reference(seed)
            space = ref_space if space is None else space
            if conditions is None:
                conditions = train if split == "train" else test
        if not isinstance(space, HypothesisSpace):
            raise ValueError(f"space must be a HypothesisSpace, got {type(space).__name__}")
        if not isinstance(conditions, ConditionSet):
            raise ValueError(f"conditions must be a ConditionSet, got "
                             f"{type(conditions).__name__}")
        # the truth from the env's own space (ValueError if an index does not fit it)
        conditions = make_condition_set(conditions.pos, conditions.vel, conditions.mass_index,
                                        conditions.force_index, space)
        n = len(conditions)
        if n == 0:
            raise ValueError("no conditions")
        if condition is not None:
            if isinstance(condition, (bool, np.bool_)) or not isinstance(
                    condition, (int, np.integer)):
                raise ValueError(f"condition must be an int or None, got {condition!r}")
            if not 0 <= condition < n:
                raise ValueError(f"condition {condition} out of range 0..{n - 1}")
            condition = int(condition)
        self._condition = condition
        self._split = split
        self._space = space
        self._conditions = conditions
        self._arrays = O.space_arrays(space)
        self._n_conditions = n
        self._pos = jnp.asarray(conditions.pos)
        self._vel = jnp.asarray(conditions.vel)
        self._masses = jnp.asarray(conditions.masses)
        self._forces = jnp.asarray(conditions.forces)
        self._h0 = O.initial_entropy(space, target)
        self._threshold = DONE_FRACTION * self._h0
        # both tasks' thresholds, picked by the target index in compiled code
        self._thresholds = tuple(DONE_FRACTION * O.initial_entropy(space, t) for t in O.TARGETS)
        self._target_index = np.int32(O.TARGETS.index(target))
        self._table: Optional[ResetTable] = None
        self._root = self  # the env whose arrays this one shares (program_key)
        self._mass_ind, self._force_ind = belief_obs.factor_indicators(space)

    # --- brax Env interface --------------------------------------------------------------

    @property
    def observation_size(self) -> int:
        """640 = T * 4 pucks * 4 features (T = cfg_obs.n_frames = 40 by default); with
        ``observation="frames+belief"`` plus the belief features (137 on the reference space)."""
        return self.frames_size + (self.belief_size if self._observation != "frames" else 0)

    @property
    def frames_size(self) -> int:
        """T * 4 * 4: the frames part, first in ``obs``."""
        return self._cfg_obs.n_frames * N_PUCKS * 4

    @property
    def belief_size(self) -> int:
        """D_b of :func:`physim.belief_obs.belief_size` (appended to ``obs`` only with
        ``observation="frames+belief"``)."""
        return belief_obs.belief_size(self._space.n_masses, self._space.n_forces)

    @property
    def observation(self) -> str:
        """"frames" or "frames+belief"."""
        return self._observation

    @property
    def action_size(self) -> int:
        """645 discrete actions (docs/spec.md, section 3)."""
        return N_ACTIONS

    @property
    def backend(self) -> str:
        return "jax"

    # --- read-only settings --------------------------------------------------------------

    @property
    def target(self) -> str:
        return self._target

    @property
    def target_index(self) -> np.int32:
        """0 (mass) or 1 (force): the target as a value (module docstring)."""
        return np.int32(O.TARGETS.index(self._target))

    def with_target_index(self, index) -> "PhysimEnv":
        """This environment with its compiled code reading the target from ``index`` (int32 [],
        0 mass or 1 force; typically a tracer: an argument of a jitted program, which is then
        the same program for both tasks). Host-side settings (``target``, ``done_threshold``,
        ``initial_entropy``) still describe the env's own target; compiled code reads
        :meth:`task_threshold`. The reset table is shared, not recomputed. A concrete index
        other than 0 or 1 raises ValueError (a traced one cannot be checked)."""
        if not isinstance(index, jax.core.Tracer):
            arr = np.asarray(index)
            if arr.shape != () or not np.issubdtype(arr.dtype, np.integer) or int(arr) not in (
                    0, 1):
                raise ValueError(f"target index must be 0 (mass) or 1 (force), got {index!r}")
            index = np.int32(arr)
        self._reset_table()
        env = copy.copy(self)
        env._target_index = index
        return env

    def with_target(self, target: str) -> "PhysimEnv":
        """This environment for the other (or the same) task: the same conditions, space,
        arrays and reset table (shared, computed once for both), with ``target``'s host-side
        settings (``target``, ``target_index``, ``initial_entropy``, ``done_threshold``).
        Equal to ``PhysimEnv(target, ...)`` with the same other arguments, and the two share
        :attr:`program_key`, so in-process caches of compiled programs serve both tasks."""
        target = O.check_target(target)
        env = copy.copy(self)
        env._target = target
        env._target_index = np.int32(O.TARGETS.index(target))
        env._h0 = O.initial_entropy(self._space, target)
        env._threshold = DONE_FRACTION * env._h0
        return env

    @property
    def program_key(self) -> "PhysimEnv":
        """What compiled programs that take the target index as an argument depend on: the
        env that this one and its :meth:`with_target` / :meth:`with_target_index` copies
        share their arrays with (a hashable key for in-process program caches)."""
        return self._root

    def _is_force(self):
        """bool []: whether the (possibly traced) target index says force."""
        return jnp.asarray(self._target_index, jnp.int32) == 1

    def task_threshold(self):
        """float32 []: the done threshold of the (possibly traced) target index."""
        return jnp.where(self._is_force(), jnp.float32(self._thresholds[1]),
                         jnp.float32(self._thresholds[0]))

    def task_rewards(self, info: dict):
        """(target reward, mismatched reward) of an observed action's ``info`` (the
        observer's ``reward_mass`` / ``reward_force``), by the target index."""
        force = self._is_force()
        return (jnp.where(force, info["reward_force"], info["reward_mass"]),
                jnp.where(force, info["reward_mass"], info["reward_force"]))

    @property
    def cfg_world(self) -> WorldConfig:
        return self._cfg_world

    @property
    def cfg_obs(self) -> O.ObserverConfig:
        return self._cfg_obs

    @property
    def space(self) -> HypothesisSpace:
        return self._space

    @property
    def conditions(self) -> ConditionSet:
        """The conditions in use, true masses / forces taken from ``space``."""
        return self._conditions

    @property
    def n_conditions(self) -> int:
        return self._n_conditions

    def start_world(self, condition: int) -> PuckState:
        """Condition ``condition``'s start state (pos, vel [4, 2]), before its passive window;
        ValueError unless 0 <= condition < n_conditions."""
        c = self._conditions.condition(condition)
        return PuckState(pos=jnp.asarray(c.pos, jnp.float32), vel=jnp.asarray(c.vel, jnp.float32))

    @property
    def initial_entropy(self) -> float:
        """Entropy of the uniform prior's target marginal, bits (log2 M or log2 F)."""
        return self._h0

    @property
    def done_threshold(self) -> float:
        """0.95 x initial_entropy: the summed target reward that ends an episode."""
        return self._threshold

    # --- dynamics ------------------------------------------------------------------------

    def _flat_obs(self, ep: "EpisodeState", observation):
        frames = jnp.reshape(observation, observation.shape[:-3] + (self.frames_size,)
                             ).astype(jnp.float32)
        if self._observation == "frames":
            return frames
        return jnp.concatenate([frames, self.belief_features(ep)], axis=-1)

    def belief_features(self, ep: "EpisodeState"):
        """The belief summary of episode state(s) ``ep`` [...]: float32 [..., D_b] (the part of
        ``obs`` after the frames with ``observation="frames+belief"``)."""
        return belief_obs.belief_features(
            self._is_force(), ep.belief.log_posterior, self._space.n_masses, self._space.n_forces,
            self._mass_ind, self._force_ind, ep.n_actions, ep.cursor, ep.world.pos,
            ep.world.vel)

    def reset(self, rng: jax.Array) -> State:
        """Pick the condition, run the passive window (no belief update), cursor (0, 0)."""
        if self._condition is None:
            idx = jax.random.randint(rng, (), 0, self._n_conditions, dtype=jnp.int32)
        else:
            idx = jnp.asarray(self._condition, jnp.int32)
        return self.reset_to(idx)

    def reset_to(self, condition) -> State:
        """Like ``reset``, at a given condition: int32 [] index into ``conditions`` (traceable,
        so ``vmap`` over an index array plays several conditions at once; a traced index is
        clipped into range, a Python int out of range raises ValueError)."""
        if isinstance(condition, (int, np.integer)) and not 0 <= condition < self._n_conditions:
            raise ValueError(f"condition {condition} out of range 0..{self._n_conditions - 1}")
        idx = jnp.clip(jnp.asarray(condition, jnp.int32), 0, self._n_conditions - 1)
        masses, forces = self._masses[idx], self._forces[idx]
        table = self._reset_table()
        world = jax.tree_util.tree_map(lambda a: a[idx], table.world)
        observation = table.observation[idx]
        zero_f = jnp.zeros((), jnp.float32)
        ep = EpisodeState(
            belief=O.init_observer(self._arrays), world=world,
            cursor=jnp.zeros((2,), jnp.float32),
            frames=jnp.asarray(self._cfg_obs.n_frames, jnp.int32),
            n_actions=jnp.zeros((), jnp.int32), cum_reward=zero_f, cum_mismatched=zero_f,
            condition=idx, true_masses=masses, true_forces=forces)
        return State(pipeline_state=ep, obs=self._flat_obs(ep, observation), reward=zero_f,
                     done=zero_f, metrics=dict(target_bits=zero_f, mismatched_bits=zero_f),
                     info=_info(ep, observation))

    def _reset_table(self) -> "ResetTable":
        """Every condition's passive window, simulated once per env (on first use) and then
        looked up: a reset depends on its condition alone, so compiled programs that reset
        (training's auto-reset, evaluation) index this table instead of carrying their own
        copy of the physics. Computed eagerly even when first asked for inside a trace."""
        if self._table is None and self._root is not self:
            self._table = self._root._reset_table()  # computed once for the copies too
        if self._table is None:
            self._table = passive_table(self._cfg_world, self._cfg_obs, self._arrays,
                                        self._pos, self._vel, self._masses, self._forces)
        return self._table

    def _action_index(self, action) -> jax.Array:
        if isinstance(action, (int, np.integer, bool, np.bool_)):
            return jnp.asarray(validate_action(action), jnp.int32)
        if isinstance(action, np.ndarray) and action.ndim == 0:
            return jnp.asarray(validate_action(action.item()), jnp.int32)
        a = jnp.asarray(action)
        if a.shape == (N_ACTIONS,):  # an action vector (one-hot / logits): its argmax
            return jnp.argmax(a).astype(jnp.int32)
        if a.shape != ():
            raise ValueError(f"action must be a scalar int or a vector of {N_ACTIONS}, "
                             f"got shape {a.shape}")
        if not jnp.issubdtype(a.dtype, jnp.integer):
            raise TypeError(f"action must be an integer, got dtype {a.dtype}")
        if not isinstance(a, jax.core.Tracer):  # concrete: check it on the host
            return jnp.asarray(validate_action(int(a)), jnp.int32)
        return jnp.clip(a.astype(jnp.int32), 0, N_ACTIONS - 1)  # traced: cannot be checked

    def step(self, state: State, action, active=None) -> State:
        """One action: observe it, reward = drop of the target entropy (bits).

        ``active`` (bool [], optional; not part of brax's API): False skips the hypotheses'
        simulations (the belief is not updated; the returned State is not the action's
        outcome), for loops that step an episode whose result they discard, such as a
        vmapped training chunk's finished seeds or evaluation's finished games. The other
        episodes of a vmapped call are bit for bit as without it."""
        a = self._action_index(action)
        ep: EpisodeState = state.pipeline_state
        obj, path = decode_action(a, ep.cursor, self._cfg_obs.n_frames)
        belief, world, info = O.observe_action(self._cfg_world, self._cfg_obs, self._arrays,
                                               ep.belief, ep.world, ep.true_masses,
                                               ep.true_forces, obj, path, active=active)
        return self._advance(state, path, belief, world, info)

    def step_expected(self, state: State, action, key: jax.Array, n_truths: int = 8):
        """``step`` that also estimates the action's expected reward under the belief before
        it (:mod:`physim.expected_gain`, K = ``n_truths`` truths drawn with ``key``), from the
        observer's own simulations of the action.

        Returns (State, expected target reward float32 [], expected mismatched reward
        float32 [], bits). The State is ``step``'s: the same observation, realized reward,
        belief and ``done`` (float rounding aside with ``prune=False``: this always runs the
        observer's pruned block loop), and the same ``info`` keys, so it can replace ``step``
        in a loop that carries the State (the estimates are not put into ``info``, whose keys
        must not change between ``reset`` and ``step``)."""
        a = self._action_index(action)
        ep: EpisodeState = state.pipeline_state
        obj, path = decode_action(a, ep.cursor, self._cfg_obs.n_frames)
        belief, world, info = expected_gain.observe_action_expected(
            self._cfg_world, self._cfg_obs, self._arrays, ep.belief, ep.world, ep.true_masses,
            ep.true_forces, obj, path, key, n_truths)
        out = self._advance(state, path, belief, world, info)
        expected = self.task_rewards(dict(reward_mass=info["expected_reward_mass"],
                                          reward_force=info["expected_reward_force"]))
        return out, expected[0].astype(jnp.float32), expected[1].astype(jnp.float32)

    def expected_reward(self, state: State, action, key: jax.Array, n_truths: int = 8):
        """The expected target reward of ``action`` from ``state`` (float32 [], bits), without
        taking it: :meth:`step_expected`'s estimate (K = ``n_truths`` truths drawn from the
        belief with ``key``), where the observed world is the one the action would give under
        the episode's true hypothesis. The planner's score of one candidate with sampled
        truths, at the cost of one observer step (one simulation of the alive hypotheses).
        Vmap it over actions to score several in one state (a learner's labels)."""
        a = self._action_index(action)
        ep: EpisodeState = state.pipeline_state
        obj, path = decode_action(a, ep.cursor, self._cfg_obs.n_frames)
        _, _, info = expected_gain.observe_action_expected(
            self._cfg_world, self._cfg_obs, self._arrays, ep.belief, ep.world, ep.true_masses,
            ep.true_forces, obj, path, key, n_truths)
        return self.task_rewards(dict(reward_mass=info["expected_reward_mass"],
                                      reward_force=info["expected_reward_force"]))[0].astype(
            jnp.float32)

    def _advance(self, state: State, path, belief, world, info) -> State:
        """The new State after an observed action (``step``'s bookkeeping)."""
        ep: EpisodeState = state.pipeline_state
        reward, mismatched = self.task_rewards(info)
        reward = reward.astype(jnp.float32)
        mismatched = mismatched.astype(jnp.float32)
        n_actions = ep.n_actions + 1
        ep = ep.replace(belief=belief, world=world, cursor=path[-1],
                        frames=ep.frames + self._cfg_obs.n_frames, n_actions=n_actions,
                        cum_reward=ep.cum_reward + reward,
                        cum_mismatched=ep.cum_mismatched + mismatched)
        done = (ep.cum_reward >= self.task_threshold()) | (n_actions >= MAX_ACTIONS)
        observation = info["observation"]
        new_info = dict(state.info)
        new_info.update(_info(ep, observation))
        metrics = dict(state.metrics)
        metrics.update(target_bits=reward, mismatched_bits=mismatched)
        return state.replace(pipeline_state=ep, obs=self._flat_obs(ep, observation), reward=reward,
                             done=done.astype(jnp.float32), metrics=metrics, info=new_info)


brax.envs.register_environment("physim_mass", functools.partial(PhysimEnv, target="mass"))
brax.envs.register_environment("physim_force", functools.partial(PhysimEnv, target="force"))
