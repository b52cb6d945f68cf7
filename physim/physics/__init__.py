"""physim.physics: the engine, a Box2D-faithful step of four circular pucks in a walled box.

Its modules are the world constants, the state, forces, contacts, time of impact, the
batched step and rollout, its vmap rule, device sharding and the pybox2d reference twin.
It may import only JAX, numpy, flax and itself: nothing of the task in physim/ above it.
"""

from physim.physics.config import WorldConfig
from physim.physics.state import PAIRS, PuckState
from physim.physics.stepper import rollout, step

__all__ = ["WorldConfig", "PuckState", "PAIRS", "step", "rollout"]
