"""agents.mouse: agents of the free-mouse task: brax's PPO and its compatibility shim, the
scripted controller, and the games' evaluation.
It imports physim and the shared modules of ``agents`` (evaluation, sharding), never
``agents.dqn``, ``agents.planning`` or ``experiments``.
"""
