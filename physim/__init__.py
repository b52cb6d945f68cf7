"""physim: active physical inference in a Box2D-faithful puck world, as batched JAX.

The task on the engine: hypotheses, conditions, actions, scenes, the Bayesian observer, the
Brax env. The engine is ``physim.physics``; its WorldConfig, PuckState, step, rollout are
re-exported here. physim imports the engine but nothing of ``agents`` or ``experiments``.
"""

from physim.physics import PAIRS, PuckState, WorldConfig, rollout, step

__all__ = ["WorldConfig", "PuckState", "PAIRS", "step", "rollout"]
