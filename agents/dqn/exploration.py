"""The epsilon schedule and epsilon-greedy (greedy and uniform random are :mod:`agents.evaluation`'s).

Epsilon (docs/spec.md, section 5): ``max(eps_min, eps_start * eps_decay ** (n // eps_every))`` where
``n`` counts completed training episodes: 0.5, multiplied by 0.95 every 20 episodes, floor 0.01.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from agents.evaluation import greedy, random_actions


def epsilon(cfg, n_completed) -> jax.Array:
    """float32 []: the exploration rate after ``n_completed`` episodes (int or int32 [...])."""
    k = (jnp.asarray(n_completed, jnp.int32) // cfg.eps_every).astype(jnp.float32)
    eps = jnp.float32(cfg.eps_start) * jnp.float32(cfg.eps_decay) ** k
    return jnp.maximum(eps, jnp.float32(cfg.eps_min))


def epsilon_greedy(key: jax.Array, q: jax.Array, eps) -> jax.Array:
    """q [..., A] -> int32 [...]: with probability eps a uniform action, else the greedy one."""
    k_explore, k_action = jax.random.split(key)
    explore = jax.random.uniform(k_explore, q.shape[:-1]) < eps
    return jnp.where(explore, random_actions(k_action, q.shape[:-1]), greedy(q))
