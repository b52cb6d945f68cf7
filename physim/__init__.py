"""physim: active physical inference in a Box2D-faithful puck world, as batched JAX.

The engine lives in ``physim.physics``; its public names are re-exported here (SPEC sections 1
and 7): ``WorldConfig``, ``PuckState``, ``step``, ``rollout``. The task built on it sits beside:
hypotheses, conditions, actions, scenes, the Bayesian observer and the Brax env. physim may
import the engine, JAX, numpy, flax and brax, but nothing of ``agents`` or ``experiments``.
"""

from physim.physics import PAIRS, PuckState, WorldConfig, rollout, step

__all__ = ["WorldConfig", "PuckState", "PAIRS", "step", "rollout"]
