"""Start conditions: initial puck state plus the true hypothesis (docs/spec.md, section 2).

The reference draws its 60 training and 20 test conditions from the *same* numpy legacy
``RandomState`` that drew the hypotheses, right after the two ``choice()`` calls. Per
condition, in this order:

    X = 5.1 * rand(4) + 0.45,  Y = 3.1 * rand(4) + 0.45   (0.45 added as 0.25 + 0.2, see below),
    VX = uniform(-2, 2, 4),    VY = uniform(-2, 2, 4),
    force_index = randint(32), mass_index = randint(32).

:func:`draw_reference` does both draws in one pass. All containers here are host-side numpy
(read-only float32 / int32 arrays); convert with ``jnp.asarray`` before jitted code. They are
not comparable with ``==`` and not meant as ``jax.jit`` static arguments.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional

import numpy as np

from physim.hypotheses import (N_PUCKS, HypothesisSpace, draw_codes, small_space,
                               space_from_codes)

N_TRAIN = 60
N_TEST = 20
SPLITS = ("train", "test")
_INDEX_LIMIT = 2**31 - 1  # int32; a Condition alone does not know its space's size


def _frozen(x, dtype) -> np.ndarray:
    out = np.array(x, dtype=dtype)
    out.setflags(write=False)
    return out


def _check_index(value: int, n: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{what} must be an int, got {type(value).__name__}")
    if not 0 <= value < n:
        raise ValueError(f"{what} {value} out of range 0..{n - 1}")
    return int(value)


@dataclass(frozen=True, eq=False)
class Condition:
    """One start condition.

    pos: float32 [4, 2] m; vel: float32 [4, 2] m/s;
    mass_index / force_index: the true hypothesis, indices into a HypothesisSpace's
    ``masses`` / ``forces`` (flat index ``mass_index * F + force_index``).
    """

    pos: np.ndarray
    vel: np.ndarray
    mass_index: int
    force_index: int

    def __post_init__(self):
        pos, vel = _frozen(self.pos, np.float32), _frozen(self.vel, np.float32)
        if pos.shape != (N_PUCKS, 2) or vel.shape != (N_PUCKS, 2):
            raise ValueError(f"pos and vel must have shape [4, 2], got {pos.shape} and {vel.shape}")
        object.__setattr__(self, "pos", pos)
        object.__setattr__(self, "vel", vel)
        for name in ("mass_index", "force_index"):
            object.__setattr__(self, name, _check_index(getattr(self, name), _INDEX_LIMIT, name))


@dataclass(frozen=True, eq=False)
class ConditionSet:
    """N stacked conditions with their true masses and forces.

    pos: float32 [N, 4, 2]; vel: float32 [N, 4, 2];
    mass_index, force_index: int32 [N];
    masses: float32 [N, 4] and forces: float32 [N, 4, 4], the true hypothesis of each
    condition (``space.masses[mass_index]``, ``space.forces[force_index]``).
    Build it with :func:`make_condition_set`, which derives masses / forces from a space.
    """

    pos: np.ndarray
    vel: np.ndarray
    mass_index: np.ndarray
    force_index: np.ndarray
    masses: np.ndarray
    forces: np.ndarray

    def __post_init__(self):
        fields = dict(
            pos=_frozen(self.pos, np.float32),
            vel=_frozen(self.vel, np.float32),
            mass_index=_frozen(self.mass_index, np.int32),
            force_index=_frozen(self.force_index, np.int32),
            masses=_frozen(self.masses, np.float32),
            forces=_frozen(self.forces, np.float32),
        )
        n = fields["pos"].shape[0] if fields["pos"].ndim else -1
        expected = dict(
            pos=(n, N_PUCKS, 2), vel=(n, N_PUCKS, 2), mass_index=(n,), force_index=(n,),
            masses=(n, N_PUCKS), forces=(n, N_PUCKS, N_PUCKS),
        )
        for name, arr in fields.items():
            if arr.shape != expected[name]:
                raise ValueError(f"ConditionSet.{name} must have shape {expected[name]}, got {arr.shape}")
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return self.pos.shape[0]

    def condition(self, i: int) -> Condition:
        """Condition i; ValueError unless 0 <= i < N (no negative indexing)."""
        i = _check_index(i, len(self), "condition index")
        return Condition(self.pos[i], self.vel[i], int(self.mass_index[i]), int(self.force_index[i]))

    def hypothesis_index(self, space: HypothesisSpace) -> np.ndarray:
        """int32 [N]: flat hypothesis index of each condition's truth in ``space``."""
        return (self.mass_index * space.n_forces + self.force_index).astype(np.int32)


def make_condition_set(pos, vel, mass_index, force_index, space: HypothesisSpace) -> ConditionSet:
    """Stack conditions [N, 4, 2] / [N] and look up their true masses and forces in ``space``.

    ValueError if an index is outside ``space`` (checked on the host, before any tracing).
    """
    mass_index = np.asarray(mass_index)
    force_index = np.asarray(force_index)
    for name, idx, n in (("mass_index", mass_index, space.n_masses), ("force_index", force_index, space.n_forces)):
        if not np.issubdtype(idx.dtype, np.integer):
            raise TypeError(f"{name} must be integers, got dtype {idx.dtype}")
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise ValueError(f"{name} must lie in 0..{n - 1}, got {idx.min()}..{idx.max()}")
    return ConditionSet(
        pos=pos, vel=vel, mass_index=mass_index, force_index=force_index,
        masses=space.masses[mass_index], forces=space.forces[force_index],
    )


def draw_condition_arrays(rng: np.random.RandomState, n: int, n_mass: int = 32, n_force: int = 32):
    """Draw n conditions with the reference recipe, advancing ``rng``.

    Returns (pos float64 [n, 4, 2], vel float64 [n, 4, 2], mass_index int64 [n],
    force_index int64 [n]), the exact float64 values before any float32 cast.
    """
    pos = np.empty((n, N_PUCKS, 2))
    vel = np.empty((n, N_PUCKS, 2))
    mass_index = np.empty(n, np.int64)
    force_index = np.empty(n, np.int64)
    for k in range(n):
        # "+ 0.45" is evaluated as "+ 0.25 + 0.2" (puck radius, then wall), left to right: the
        # only order that reproduces reference/conditions.json bit for bit in float64
        # (a single "+ 0.45" is 1-2 ulp off for about 7% of the coordinates).
        pos[k, :, 0] = 5.1 * rng.rand(N_PUCKS) + 0.25 + 0.2
        pos[k, :, 1] = 3.1 * rng.rand(N_PUCKS) + 0.25 + 0.2
        vel[k, :, 0] = rng.uniform(-2, 2, N_PUCKS)
        vel[k, :, 1] = rng.uniform(-2, 2, N_PUCKS)
        force_index[k] = rng.randint(n_force)
        mass_index[k] = rng.randint(n_mass)
    return pos, vel, mass_index, force_index


def draw_reference(seed: int = 0) -> tuple[HypothesisSpace, ConditionSet, ConditionSet]:
    """(space, train, test): the reference hypotheses, 60 train and 20 test conditions.

    One ``RandomState(seed)``: hypothesis codes first, then train, then test conditions.
    """
    rng = np.random.RandomState(seed)
    mass_codes, force_codes = draw_codes(rng, 32, 32)
    space = space_from_codes(mass_codes, force_codes)
    train = make_condition_set(*draw_condition_arrays(rng, N_TRAIN), space)
    test = make_condition_set(*draw_condition_arrays(rng, N_TEST), space)
    return space, train, test


def reference_conditions(seed: int = 0) -> tuple[ConditionSet, ConditionSet]:
    """(train [60], test [20]) conditions of ``reference/conditions.json``."""
    _, train, test = draw_reference(seed)
    return train, test


DRAWN_SEED = 1  # the generator of draw_conditions; 0 is the reference's own


def draw_conditions(n: int, space: HypothesisSpace, seed: int = DRAWN_SEED) -> ConditionSet:
    """n fresh conditions with the reference recipe (:func:`draw_condition_arrays`) from
    ``RandomState(seed)``, their truths uniform over ``space``'s masses and forces.

    For start states beyond the reference 60 training conditions, drawn the same way.
    The reference's test conditions come from ``RandomState(0)``; these from any other seed
    share none of them (continuous start positions). ValueError unless n >= 1.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"the number of conditions must be an int >= 1, got {n!r}")
    rng = np.random.RandomState(seed)
    return make_condition_set(*draw_condition_arrays(rng, int(n), space.n_masses,
                                                     space.n_forces), space)


def get_split(name: str, seed: int = 0) -> ConditionSet:
    """The reference "train" or "test" conditions; ValueError for any other name."""
    if name not in SPLITS:
        raise ValueError(f"unknown split {name!r}: expected one of {SPLITS}")
    train, test = reference_conditions(seed)
    return train if name == "train" else test


NAMED_SPACES = ("reference", "bramley2018")
"""Hypothesis-space names besides "small:MxF" and "bramley2018:small:F": the reference space,
and the task of Bramley et al. (2018) (``physim.bramley``: its world, 2,187 hypotheses and
Exp 2's start states)."""


def parse_hypotheses(text: str) -> Optional[tuple[int, int]]:
    """A hypothesis-space name: "small:MxF" -> (M, F); one of :data:`NAMED_SPACES` or
    "bramley2018:small:F" (F a multiple of 3 up to 729: ``physim.bramley.small_space``) ->
    None. ValueError otherwise."""
    if text in NAMED_SPACES or _bramley_small(text) is not None:
        return None
    m = re.fullmatch(r"small:(\d+)x(\d+)", text)
    if not m:
        raise ValueError(f"hypotheses must be 'reference', 'bramley2018', 'small:MxF' or "
                         f"'bramley2018:small:F', got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _bramley_small(text: str) -> Optional[int]:
    """F of "bramley2018:small:F" (ValueError if F is not a multiple of 3 in 3..729), else
    None."""
    m = re.fullmatch(r"bramley2018:small:(\d+)", text)
    if not m:
        return None
    from physim import bramley
    n = int(m.group(1))
    bramley.small_force_codes(n)  # ValueError for a size it cannot have
    return n


def named_split(hypotheses: str, split: str) -> tuple[Optional[HypothesisSpace], ConditionSet]:
    """(space, conditions) of a hypothesis-space name and a split: "reference" -> (None, the
    reference split: an environment's default space); "small:MxF" -> the deterministic M x F
    subset (:func:`physim.hypotheses.small_space`) with the reference start states and their
    truths folded into it (mass index mod M, force index mod F), for tests and quick runs;
    "bramley2018" -> :func:`physim.bramley.space` and its split's start states (whose world
    is :func:`named_world`'s); "bramley2018:small:F" -> :func:`physim.bramley.small_space`
    and the same start states, their truths folded into it keeping both questions' answers
    (:func:`physim.bramley.fold_force_index`)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}: expected one of {SPLITS}")
    if hypotheses == "bramley2018":
        from physim import bramley
        return bramley.space(), bramley.conditions(split).conditions
    n_force = _bramley_small(hypotheses)
    if n_force is not None:
        from physim import bramley
        space = bramley.small_space(n_force)
        cs = bramley.conditions(split).conditions
        return space, make_condition_set(cs.pos, cs.vel, cs.mass_index,
                                         bramley.fold_force_index(cs.force_index, n_force),
                                         space)
    small = parse_hypotheses(hypotheses)
    if small is None:
        return None, get_split(split)
    space = small_space(*small)
    _, train, test = draw_reference()
    conds = train if split == "train" else test
    return space, make_condition_set(conds.pos, conds.vel, conds.mass_index % small[0],
                                     conds.force_index % small[1], space)


def named_world(hypotheses: str):
    """The WorldConfig a hypothesis-space name plays in: ``physim.bramley.WORLD`` for
    "bramley2018" and "bramley2018:small:F", else None (the environment's default world)."""
    parse_hypotheses(hypotheses)
    if hypotheses == "bramley2018" or _bramley_small(hypotheses) is not None:
        from physim import bramley
        return bramley.WORLD
    return None
