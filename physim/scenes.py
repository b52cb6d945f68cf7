"""Random puck scenes for the fidelity tests and the benchmark (host-side numpy).

A scene is a start state, masses, a force matrix, a controlled puck and a cursor path: the
workload of one rollout. ``random_scenes`` covers what the physics must get right (forces,
control, wall bounces, puck-puck collisions, overlapping starts); ``spread_scenes`` starts
the pucks far apart and slow, for contact-free comparisons.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from physim import actions


class Scenes(NamedTuple):
    """N scenes: pos, vel [N, 4, 2]; masses [N, 4]; forces [N, 4, 4]; obj [N]; path [N, T, 2]."""

    pos: np.ndarray
    vel: np.ndarray
    masses: np.ndarray
    forces: np.ndarray
    obj: np.ndarray
    path: np.ndarray

    @property
    def n(self) -> int:
        return len(self.obj)

    def take(self, idx) -> "Scenes":
        return Scenes(*(np.asarray(a)[idx] for a in self))


def _forces(rng: np.random.Generator, n: int, values=(-3.0, 0.0, 3.0)) -> np.ndarray:
    f = np.zeros((n, 4, 4))
    iu = np.triu_indices(4, 1)
    f[:, iu[0], iu[1]] = rng.choice(values, size=(n, 6))
    return f + np.swapaxes(f, 1, 2)


def _paths(rng: np.random.Generator, n: int, n_frames: int):
    """A random action of the 645 from a random cursor start: (obj [N], path [N, T, 2])."""
    a = rng.integers(0, actions.N_ACTIONS, size=n)
    start = rng.uniform(actions.CURSOR_LOW, actions.CURSOR_HIGH, size=(n, 2))
    obj, path = jax.vmap(lambda ai, c: actions.decode_action(ai, c, n_frames))(
        jnp.asarray(a), jnp.asarray(start, jnp.float32))
    return np.asarray(obj), np.asarray(path, np.float64)


def random_scenes(seed: int, n: int, n_frames: int = 40, speed: float = 3.0) -> Scenes:
    """Pucks anywhere in [0.45, 5.55] x [0.45, 3.55] (overlaps allowed), speeds up to ``speed``
    per axis, masses in {1, 2, 3}, forces in {-3, 0, 3}, a random action on a random puck."""
    rng = np.random.default_rng(seed)
    pos = np.stack([rng.uniform(0.45, 5.55, (n, 4)), rng.uniform(0.45, 3.55, (n, 4))], -1)
    vel = rng.uniform(-speed, speed, (n, 4, 2))
    masses = rng.choice([1.0, 2.0, 3.0], size=(n, 4))
    obj, path = _paths(rng, n, n_frames)
    return Scenes(pos, vel, masses, _forces(rng, n), obj, path)


def spread_scenes(seed: int, n: int, n_frames: int = 40) -> Scenes:
    """One puck per quadrant of the arena, slow, weak forces, gentle control: mostly
    contact-free (callers filter on the reference trajectory to be sure)."""
    rng = np.random.default_rng(seed)
    centres = np.array([[1.5, 1.0], [4.5, 1.0], [1.5, 3.0], [4.5, 3.0]])
    pos = centres + rng.uniform(-0.3, 0.3, (n, 4, 2))
    vel = rng.uniform(-0.6, 0.6, (n, 4, 2))
    masses = rng.choice([1.0, 2.0, 3.0], size=(n, 4))
    forces = _forces(rng, n, values=(-1.0, 0.0, 1.0))
    obj, path = _paths(rng, n, n_frames)
    return Scenes(pos, vel, masses, forces, obj, path)
