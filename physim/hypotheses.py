"""Hypothesis spaces: sets of mass vectors and pairwise-force matrices (docs/spec.md, section 2).

A hypothesis w is one (mass vector, force matrix) pair. A :class:`HypothesisSpace` holds
``M`` mass vectors and ``F`` force matrices; its ``M * F`` hypotheses are the full cross
product, flattened with

    h = mass_index * F + force_index,        mass_index = h // F, force_index = h % F.

Codes. Every mass vector in {1, 2, 3}^4 has a code in 0..80 and every force matrix with
entries in {-3, 0, 3} (symmetric, zero diagonal) a code in 0..728. A code is written as
base-3 digits, most significant first:

* mass code (4 digits d0 d1 d2 d3): ``masses[k] = d_k + 1``;
* force code (6 digits d0..d5): ``3 * (d_k - 1)`` goes to the lower-triangle entries
  [1,0], [2,0], [2,1], [3,0], [3,1], [3,2] (in that digit order) and is mirrored.

Everything here is host-side numpy data (float32 arrays, read-only). The dataclasses hold
numpy arrays, so they are neither comparable with ``==`` nor meaningful as ``jax.jit``
static arguments: callers convert ``space.flat_masses()`` etc. with ``jnp.asarray`` and pass
the arrays as ordinary (traced) arguments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_PUCKS = 4
N_MASS_CODES = 3**4  # 81
N_FORCE_CODES = 3**6  # 729

# Lower-triangle entries filled by the force-code digits, most significant digit first.
FORCE_PAIRS: tuple[tuple[int, int], ...] = ((1, 0), (2, 0), (2, 1), (3, 0), (3, 1), (3, 2))


def _digits(code: np.ndarray, n_digits: int) -> np.ndarray:
    """Base-3 digits, most significant first: int [...] -> int [..., n_digits]."""
    powers = 3 ** np.arange(n_digits - 1, -1, -1)
    return (code[..., None] // powers) % 3


def _check_codes(code, n_codes: int, what: str) -> np.ndarray:
    code = np.asarray(code)
    if not np.issubdtype(code.dtype, np.integer):
        raise TypeError(f"{what} codes must be integers, got dtype {code.dtype}")
    if code.size and (code.min() < 0 or code.max() >= n_codes):
        raise ValueError(f"{what} codes must lie in 0..{n_codes - 1}, got {code.min()}..{code.max()}")
    return code.astype(np.int64)


def mass_from_code(code) -> np.ndarray:
    """Mass vectors of mass codes: int [...] in 0..80 -> float32 [..., 4] with entries in {1, 2, 3}."""
    code = _check_codes(code, N_MASS_CODES, "mass")
    return (_digits(code, N_PUCKS) + 1).astype(np.float32)


def forces_from_code(code) -> np.ndarray:
    """Force matrices of force codes: int [...] in 0..728 -> float32 [..., 4, 4].

    Symmetric, zero diagonal, entries in {-3, 0, 3}.
    """
    code = _check_codes(code, N_FORCE_CODES, "force")
    values = 3.0 * (_digits(code, len(FORCE_PAIRS)) - 1)  # [..., 6]
    out = np.zeros(code.shape + (N_PUCKS, N_PUCKS), np.float32)
    for k, (i, j) in enumerate(FORCE_PAIRS):
        out[..., i, j] = values[..., k]
        out[..., j, i] = values[..., k]
    return out


def code_from_mass(masses) -> np.ndarray:
    """Inverse of :func:`mass_from_code`: float [..., 4] with entries in {1, 2, 3} -> int64 [...]."""
    masses = np.asarray(masses)
    digits = np.rint(masses).astype(np.int64) - 1
    if masses.shape[-1:] != (N_PUCKS,) or np.any(digits != masses - 1) or np.any((digits < 0) | (digits > 2)):
        raise ValueError("masses must have shape [..., 4] with entries in {1, 2, 3}")
    return digits @ (3 ** np.arange(N_PUCKS - 1, -1, -1))


def code_from_forces(forces) -> np.ndarray:
    """Inverse of :func:`forces_from_code`: float [..., 4, 4] -> int64 [...].

    Raises ValueError unless every matrix is symmetric with zero diagonal and entries in {-3, 0, 3}.
    """
    forces = np.asarray(forces)
    if forces.shape[-2:] != (N_PUCKS, N_PUCKS):
        raise ValueError(f"forces must have shape [..., 4, 4], got {forces.shape}")
    lower = np.stack([forces[..., i, j] for i, j in FORCE_PAIRS], axis=-1)  # [..., 6]
    digits = np.rint(lower / 3.0).astype(np.int64) + 1
    code = digits @ (3 ** np.arange(len(FORCE_PAIRS) - 1, -1, -1))
    if np.any((digits < 0) | (digits > 2)) or not np.array_equal(forces_from_code(code), forces):
        raise ValueError("forces must be symmetric, zero on the diagonal, entries in {-3, 0, 3}")
    return code


@dataclass(frozen=True, eq=False)
class HypothesisSpace:
    """M mass vectors x F force matrices; hypothesis h = mass_index * F + force_index.

    Fields (host-side numpy, stored as read-only float32):
      masses: [M, 4] kg.
      forces: [F, 4, 4], symmetric with zero diagonal.
      force_classes: C, the answers of the force question; 0 (default) means one per force
        matrix (C = F). With C > 0 the force matrices fall into C contiguous classes of F / C
        (class of force index f = f // (F / C)), and the force marginal is over the classes
        (e.g. the A-B force of physim.bramley: repel, none, attract).

    Not hashable by value and not comparable with ``==`` (it holds arrays): pass
    ``jnp.asarray(space.flat_masses())`` and friends into jitted code, not the space itself.
    """

    masses: np.ndarray
    forces: np.ndarray
    force_classes: int = 0

    def __post_init__(self):
        masses = np.array(self.masses, dtype=np.float32)
        forces = np.array(self.forces, dtype=np.float32)
        if masses.ndim != 2 or masses.shape[1] != N_PUCKS or masses.shape[0] == 0:
            raise ValueError(f"masses must have shape [M, 4] with M >= 1, got {masses.shape}")
        if forces.ndim != 3 or forces.shape[1:] != (N_PUCKS, N_PUCKS) or forces.shape[0] == 0:
            raise ValueError(f"forces must have shape [F, 4, 4] with F >= 1, got {forces.shape}")
        c = self.force_classes
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c < 0 or (
                c and forces.shape[0] % c):
            raise ValueError(f"force_classes must be 0 or a divisor of F = {forces.shape[0]}, "
                             f"got {c!r}")
        object.__setattr__(self, "force_classes", int(c))
        masses.setflags(write=False)
        forces.setflags(write=False)
        object.__setattr__(self, "masses", masses)
        object.__setattr__(self, "forces", forces)

    @property
    def n_masses(self) -> int:
        """M."""
        return self.masses.shape[0]

    @property
    def n_forces(self) -> int:
        """F."""
        return self.forces.shape[0]

    @property
    def size(self) -> int:
        """H = M * F."""
        return self.n_masses * self.n_forces

    @property
    def n_force_classes(self) -> int:
        """C: the size of the force marginal (F unless force_classes groups the matrices)."""
        return self.force_classes or self.n_forces

    @property
    def mass_codes(self) -> np.ndarray:
        """int64 [M]; ValueError if a mass vector is not in {1, 2, 3}^4."""
        return code_from_mass(self.masses)

    @property
    def force_codes(self) -> np.ndarray:
        """int64 [F]; ValueError if a force matrix is not a valid code."""
        return code_from_forces(self.forces)

    def flat_index(self, mass_index, force_index):
        """h = mass_index * F + force_index (works on ints and integer arrays)."""
        return mass_index * self.n_forces + force_index

    def split_index(self, h):
        """(mass_index, force_index) = (h // F, h % F)."""
        return h // self.n_forces, h % self.n_forces

    def flat_masses(self) -> np.ndarray:
        """float32 [H, 4]: row h is masses[h // F]."""
        return np.repeat(self.masses, self.n_forces, axis=0)

    def flat_forces(self) -> np.ndarray:
        """float32 [H, 4, 4]: row h is forces[h % F]."""
        return np.tile(self.forces, (self.n_masses, 1, 1))

    def flat(self) -> tuple[np.ndarray, np.ndarray]:
        """(flat_masses [H, 4], flat_forces [H, 4, 4])."""
        return self.flat_masses(), self.flat_forces()


def space_from_codes(mass_codes, force_codes) -> HypothesisSpace:
    """The space whose mass vectors / force matrices are the given codes, in the given order."""
    return HypothesisSpace(masses=mass_from_code(mass_codes), forces=forces_from_code(force_codes))


def draw_codes(rng: np.random.RandomState, n_mass: int, n_force: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference draw: ``rng.choice(81, n_mass, replace=False)`` then ``rng.choice(729, n_force, ...)``.

    Advances ``rng`` (a numpy legacy ``RandomState``); the reference conditions are drawn from
    the same generator right after this call (see ``physim.conditions.draw_reference``).
    Returns (mass_codes int64 [n_mass], force_codes int64 [n_force]), in draw order.
    """
    if not 1 <= n_mass <= N_MASS_CODES:
        raise ValueError(f"n_mass must be in 1..{N_MASS_CODES}, got {n_mass}")
    if not 1 <= n_force <= N_FORCE_CODES:
        raise ValueError(f"n_force must be in 1..{N_FORCE_CODES}, got {n_force}")
    mass_codes = rng.choice(N_MASS_CODES, n_mass, replace=False)
    force_codes = rng.choice(N_FORCE_CODES, n_force, replace=False)
    return mass_codes.astype(np.int64), force_codes.astype(np.int64)


def small_space(n_mass: int, n_force: int, seed: int = 0) -> HypothesisSpace:
    """A deterministic subset of n_mass mass codes x n_force force codes, drawn as the reference.

    ``small_space(32, 32, 0)`` is exactly :func:`reference_space`.
    """
    return space_from_codes(*draw_codes(np.random.RandomState(seed), n_mass, n_force))


def reference_space(seed: int = 0) -> HypothesisSpace:
    """The reference 32 x 32 = 1,024 hypotheses (``reference/hypotheses.json``)."""
    return small_space(32, 32, seed)


def full_space() -> HypothesisSpace:
    """All 81 mass vectors x 729 force matrices (59,049 hypotheses), in code order."""
    return space_from_codes(np.arange(N_MASS_CODES), np.arange(N_FORCE_CODES))
