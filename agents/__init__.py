"""agents: the DQN agents of the task and the baselines they are measured against.

Networks, replay, exploration, training, presets, evaluation, device sharding and the
observer-driven planner. agents imports physim (the task and its engine), JAX, flax and optax,
but nothing of ``experiments``: the command-line scripts sit on top of it.
"""
