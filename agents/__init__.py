"""agents: the players of the task, one folder per family (``dqn``, ``mouse``, ``planning``),
with what they share here (``evaluation``: playing games with a fixed policy; ``sharding``).
agents imports physim, JAX, flax, optax and brax, never ``experiments``; the shared modules
import no family, and no family imports another.
"""
