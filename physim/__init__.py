"""physim: active physical inference in a Box2D-faithful puck world, as batched JAX.

Physics (SPEC sections 1 and 7): ``WorldConfig``, ``PuckState``, ``step``, ``rollout``.
"""

from physim.config import WorldConfig
from physim.state import PAIRS, PuckState
from physim.stepper import rollout, step

__all__ = ["WorldConfig", "PuckState", "PAIRS", "step", "rollout"]
