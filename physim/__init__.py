"""physim: active physical inference in a Box2D-faithful puck world, as batched JAX.

The task on the engine (hypotheses, conditions, actions, observer, Brax env); the engine's
WorldConfig, PuckState, step, rollout are re-exported here, and importing physim turns on the
compile cache (:mod:`physim.compile_cache`). It imports nothing of agents or experiments.
"""

from physim import compile_cache
from physim.physics import PAIRS, PuckState, WorldConfig, rollout, step

compile_cache.enable()

__all__ = ["WorldConfig", "PuckState", "PAIRS", "step", "rollout"]
