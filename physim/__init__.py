"""physim: active physical inference in a Box2D-faithful puck world, as batched JAX.

The task on the engine (hypotheses, conditions, actions, observer, Brax env); the engine's
WorldConfig, PuckState, step, rollout are re-exported here, and importing physim turns on the
compile cache (:mod:`physim.compile_cache`; ``$PHYSIM_COMPILE_LOG`` logs each compile). It imports nothing of agents or experiments.
"""

from physim import compile_cache
from physim.physics import PAIRS, PuckState, WorldConfig, rollout, step

import os as _os

compile_cache.enable()
if _os.environ.get("PHYSIM_COMPILE_LOG"):
    compile_cache.log_compiles(_os.environ["PHYSIM_COMPILE_LOG"])

__all__ = ["WorldConfig", "PuckState", "PAIRS", "step", "rollout"]
