"""The belief-aware observation: what the observer knows, as features an agent can read.

The paper's agents see only the last action's 40 frames (``observation="frames"``,
float32 [640]), so they cannot tell how much they already know. ``PhysimEnv(observation=
"frames+belief")`` appends the summary built here to those frames:

    obs = [frames (640, raw as in the paper) | belief features (D_b)]

Belief features, in this order (all float32, each about in [-1, 1] or [0, 1]):

===================================  =====  ================================================
block                                size   values
===================================  =====  ================================================
target marginal                      M|F    probabilities times the marginal's size (1 at
                                            the uniform prior), clipped at 4
mismatched marginal                  F|M    the same for the other property
target, mismatched entropy           2      bits / log2(size): 1 at the prior, 0 when known
target factor marginals              12|18  mass task: P(m_k = 1, 2, 3) per puck k [4 x 3];
                                            force task: P(f_ij = -3, 0, 3) per pair
                                            (1,0), (2,0), (2,1), (3,0), (3,1), (3,2) [6 x 3]
mismatched factor marginals          18|12  the same for the other property
actions taken                        1      n / 24
cursor                               2      (x / 3 - 1, y / 2 - 1)
pucks at the end of the last action  16     per puck (x / 3 - 1, y / 2 - 1, vx / 5, vy / 5)
cursor relative to each puck         12     per puck ((cx - x) / 3, (cy - y) / 2, distance / 3)
what is still unknown, per puck and  10     entropy of each puck's mass marginal, then of each
pair                                        pair's force marginal (pairs as above), bits /
                                            log2(3); always mass first, whatever the target
===================================  =====  ================================================

So D_b = M + F + 2 + 30 + 1 + 2 + 16 + 12 + 10 = 137 on the reference space (M = F = 32), and
``obs`` has 777 entries. The last 41 entries (from "actions taken" on) have the same layout on
every space and task, so a network can read them without knowing M, F or the target. "Target" is the task's property (mass for ``physim_mass``). The factor
marginals are fixed linear maps of the 32-way marginals, and the cursor's offsets are
differences of other entries (they add nothing a network could not compute), but they name
what an experiment acts on: the per-puck and per-pair uncertainty, and how hard grabbing each
puck pulls it (the cursor's impulse grows with its distance to the puck; with random play, an
action that grabs a puck more than 3 m from the cursor found about 2.5 times the share of the
remaining entropy of one within 1 m).
They count the spec's values only ({1, 2, 3} kg, {-3, 0, 3}): a custom space with other values
gets zeros there. The marginals are scaled by their size so that a spread posterior does not
look like all zeros; the clip keeps a concentrated one within range.

Where each block lies: :func:`belief_layout` (for M and F, and a start along the axis, such as
after an observation's frames) and :func:`layout_of_size` (for D_b alone) give a
:class:`BeliefLayout` of named slices, so that readers of the features name the block they
read instead of counting entries.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from physim.hypotheses import FORCE_PAIRS, N_PUCKS, HypothesisSpace
from physim.observer import entropy_bits, marginals

OBSERVATIONS = ("frames", "frames+belief")
"""``PhysimEnv(observation=...)``: the paper's frames, or the frames and the belief summary."""

MASS_VALUES = (1.0, 2.0, 3.0)
FORCE_VALUES = (-3.0, 0.0, 3.0)
MARGINAL_CLIP = 4.0
MAX_ACTIONS_SCALE = 24.0  # physim.env.MAX_ACTIONS (not imported: env imports this module)


def check_observation(observation: str) -> str:
    """Host-side: one of :data:`OBSERVATIONS`; ValueError otherwise."""
    if not isinstance(observation, str) or observation not in OBSERVATIONS:
        raise ValueError(f"unknown observation {observation!r}: expected one of {OBSERVATIONS}")
    return observation


def factor_indicators(space: HypothesisSpace) -> tuple[np.ndarray, np.ndarray]:
    """(mass [M, 12], force [F, 18]) float32 one-hots: row i marks, for each puck (pair), which
    of the spec's values mass vector (force matrix) i has. A marginal [M] times the first is
    the per-puck marginal [12] = [4 pucks x 3 values]."""
    masses = np.asarray(space.masses)
    mass = (masses[:, :, None] == np.asarray(MASS_VALUES)[None, None]).reshape(len(masses), -1)
    forces = np.asarray(space.forces)
    pairs = np.stack([forces[:, i, j] for i, j in FORCE_PAIRS], axis=1)  # [F, 6]
    force = (pairs[:, :, None] == np.asarray(FORCE_VALUES)[None, None]).reshape(len(forces), -1)
    return mass.astype(np.float32), force.astype(np.float32)


@dataclasses.dataclass(frozen=True)
class BeliefLayout:
    """Where each block of the belief features lies along their axis: one slice per block, in
    the module docstring's order. The first three blocks come target first (the task's
    property, then the mismatched one); from ``actions_taken`` on the blocks have the same
    size on every space and task."""

    marginals: slice         # M + F: the target's scaled marginal, then the mismatched one's
    entropies: slice         # 2: the target's entropy, then the mismatched one's
    factor_marginals: slice  # 30: the target's factor marginals, then the mismatched one's
    actions_taken: slice     # 1
    cursor: slice            # 2: (x, y)
    pucks: slice             # 16: per puck (x, y, vx, vy)
    cursor_offsets: slice    # 12: per puck (dx, dy, distance)
    unknown_mass: slice      # 4: the entropy left of each puck's mass
    unknown_force: slice     # 6: the entropy left of each pair's force (FORCE_PAIRS order)

    @property
    def unknown(self) -> slice:
        """"What is still unknown": unknown_mass [4], then unknown_force [6]."""
        return slice(self.unknown_mass.start, self.unknown_force.stop)

    @property
    def stop(self) -> int:
        """Where the features end (D_b for a layout that starts at 0)."""
        return self.unknown_force.stop


def belief_layout(n_masses: int, n_forces: int, start: int = 0) -> BeliefLayout:
    """The layout of the belief features of an M x F space, starting at ``start`` along the
    axis (640 in a "frames+belief" observation of 40 frames). M = F = 0 is the layout of the
    features without their two marginals (what :mod:`physim.mouse`'s observation holds).
    ValueError unless M, F and ``start`` are ints >= 0."""
    for name, v in (("n_masses", n_masses), ("n_forces", n_forces), ("start", start)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"belief_layout: {name} must be an int >= 0, got {v!r}")
    n_pairs = len(FORCE_PAIRS)
    sizes = dict(marginals=n_masses + n_forces, entropies=2,
                 factor_marginals=(N_PUCKS + n_pairs) * 3, actions_taken=1, cursor=2,
                 pucks=N_PUCKS * 4, cursor_offsets=N_PUCKS * 3, unknown_mass=N_PUCKS,
                 unknown_force=n_pairs)
    slices, at = {}, int(start)
    for field in dataclasses.fields(BeliefLayout):
        slices[field.name] = slice(at, at + sizes[field.name])
        at += sizes[field.name]
    return BeliefLayout(**slices)


def layout_of_size(size: int) -> BeliefLayout:
    """The layout of belief features [..., size] (D_b) from their size alone: the blocks' places
    depend on M + F only (``marginals`` is then both marginals as one block). ValueError if
    ``size`` is smaller than the features without their marginals (73)."""
    bare = belief_layout(0, 0).stop
    if size < bare:
        raise ValueError(f"belief features have at least {bare} entries, got {size}")
    return belief_layout(0, int(size) - bare)


def belief_size(n_masses: int, n_forces: int) -> int:
    """D_b, the number of belief features (137 for the reference 32 x 32 space)."""
    return belief_layout(n_masses, n_forces).stop


def belief_features(target, log_posterior, n_masses: int, n_forces: int, mass_ind,
                    force_ind, n_actions, cursor, pos, vel):
    """The belief summary (module docstring) of one or many episodes.

    target: "mass" or "force", or a bool array (True: force) that broadcasts against the
    batch (``PhysimEnv`` passes its target index this way, so that one compiled program
    serves both tasks); log_posterior float32 [..., H]; mass_ind [M, 12], force_ind [F, 18] (factor_indicators);
    n_actions int [...]; cursor [..., 2]; pos, vel [..., 4, 2] (the true world now).
    Returns float32 [..., D_b].
    """
    log_mass, log_force = marginals(log_posterior, n_masses, n_forces)
    p_mass, p_force = jnp.exp(log_mass), jnp.exp(log_force)
    h_mass = entropy_bits(log_mass) / jnp.float32(max(math.log2(n_masses), 1e-6))
    h_force = entropy_bits(log_force) / jnp.float32(max(math.log2(n_forces), 1e-6))
    f_mass = p_mass @ jnp.asarray(mass_ind)      # [..., 12]
    f_force = p_force @ jnp.asarray(force_ind)   # [..., 18]
    s_mass = jnp.minimum(p_mass * n_masses, MARGINAL_CLIP)
    s_force = jnp.minimum(p_force * n_forces, MARGINAL_CLIP)
    mass_first = [s_mass, s_force, h_mass[..., None], h_force[..., None], f_mass, f_force]
    force_first = [s_force, s_mass, h_force[..., None], h_mass[..., None], f_force, f_mass]
    if isinstance(target, str):
        blocks = [_concat(mass_first if target == "mass" else force_first)]
    else:  # a (traced) bool: both orders have D_b - 41 entries; pick one
        blocks = [jnp.where(jnp.asarray(target)[..., None], _concat(force_first),
                            _concat(mass_first))]
    scale_xy = jnp.asarray([3.0, 2.0], jnp.float32)
    batch = pos.shape[:-2]
    world = jnp.concatenate([pos / scale_xy - 1.0, vel / 5.0], axis=-1).reshape(
        batch + (N_PUCKS * 4,))
    offset = cursor[..., None, :] - pos                              # [..., 4, 2]
    dist = jnp.sqrt(jnp.sum(jnp.square(offset), axis=-1, keepdims=True))
    rel = jnp.concatenate([offset / scale_xy, dist / 3.0], axis=-1).reshape(
        batch + (N_PUCKS * 3,))
    def factor_entropy(f, n):  # [..., n * 3] probabilities -> [..., n] entropies / log2(3)
        p = f.reshape(f.shape[:-1] + (n, 3))
        h = -jnp.sum(jnp.where(p > 0, p * jnp.log2(jnp.maximum(p, 1e-30)), 0.0), axis=-1)
        return h / jnp.float32(math.log2(3.0))

    unknown = [factor_entropy(f_mass, N_PUCKS), factor_entropy(f_force, len(FORCE_PAIRS))]
    blocks += [jnp.asarray(n_actions, jnp.float32)[..., None] / MAX_ACTIONS_SCALE,
               cursor / scale_xy - 1.0, world, rel, *unknown]
    return _concat(blocks)


def _concat(blocks):
    return jnp.concatenate([jnp.asarray(b, jnp.float32) for b in blocks], axis=-1)
