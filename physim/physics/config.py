"""Static world settings: one frozen dataclass, hashable, passed to jit as a static argument."""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """Constants of the puck world (docs/spec.md, section 1). Defaults reproduce the paper's Box2D scene.

    Every field is static: changing one recompiles. Lengths in metres, time in seconds.
    """

    width: float = 6.0
    height: float = 4.0
    wall_half_thickness: float = 0.2  # walls are boxes centred on the edges
    radius: float = 0.25  # puck radius
    dt: float = 1.0 / 60.0
    velocity_iterations: int = 3
    position_iterations: int = 3
    linear_damping: float = 0.05  # free puck
    control_damping: float = 10.0  # the controlled puck, for that frame
    restitution: float = 0.98
    friction: float = 0.05
    control_strength: float = 0.2  # impulse J = strength / (pi r^2) * (cursor - p)
    # The pairwise law's constant: the force on j is force_scale * s_ij * m_i m_j / d^2.
    # 1 is the spec's law. Worlds whose masses are Box2D densities (mass = density * pi r^2,
    # as in Bramley et al. 2018) are this law with masses = densities and force_scale = pi r^2
    # (physim.bramley.WORLD).
    force_scale: float = 1.0
    # Box2D 2.3 settings (b2Settings.h) that the solver needs.
    polygon_radius: float = 0.01  # skin of polygon shapes (the walls): 2 * linear_slop
    linear_slop: float = 0.005
    baumgarte: float = 0.2
    toi_baumgarte: float = 0.75
    max_linear_correction: float = 0.2
    max_translation: float = 2.0  # metres per frame
    velocity_threshold: float = 1.0  # restitution only above this approach speed
    toi_position_iterations: int = 20
    # How many puck-wall time-of-impact events one puck may have in a frame. Box2D allows up
    # to 9 per contact; two cover a corner bounce, and more never occurred in our scenes.
    max_toi_events: int = 2
    # Performance only (results do not depend on it): rollouts run the batch in blocks of this
    # many worlds, one after another; within a block, the worlds that touch something are
    # gathered for the contact solver. Larger was faster on a 2-core CPU (README, Speed).
    block_size: int = 32768

    @property
    def control_gain(self) -> float:
        """Impulse per metre of cursor offset (N s / m): 0.2 / (pi * r^2)."""
        return self.control_strength / (math.pi * self.radius**2)

    @property
    def force_min_distance(self) -> float:
        """Deviation from the reference: the inverse-square law clamps d below at 2 r."""
        return 2.0 * self.radius

    @property
    def interior(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the free interior: the wall faces."""
        t = self.wall_half_thickness
        return (t, self.width - t, t, self.height - t)

    def __post_init__(self):
        if self.radius <= 0 or self.dt <= 0:
            raise ValueError("WorldConfig: radius and dt must be positive")
        if self.velocity_iterations < 1 or self.position_iterations < 1:
            raise ValueError("WorldConfig: solver iteration counts must be >= 1")
        if self.block_size < 1:
            raise ValueError("WorldConfig: block_size must be >= 1")
        if not (math.isfinite(self.force_scale) and self.force_scale > 0):
            raise ValueError(f"WorldConfig: force_scale must be positive and finite, got {self.force_scale}")
        if self.max_toi_events < 0:
            raise ValueError("WorldConfig: max_toi_events must be >= 0")
