"""Pairwise inverse-square forces and the cursor impulse (docs/spec.md, section 1).

Internal layout: every array is per puck (a tuple of four) and of shape [B], the flat batch,
so that XLA vectorises over worlds.
"""

from __future__ import annotations

import jax.numpy as jnp

from physim.physics.config import WorldConfig
from physim.physics.state import N_PUCKS, PAIRS

EPS = 1.1920929e-07  # FLT_EPSILON, as b2_epsilon


def pair_forces(cfg: WorldConfig, px, py, masses, forces):
    """Net force on each puck from the pairwise law.

    px, py: tuples of 4 [B]; masses: tuple of 4 [B]; forces: dict (i, j) -> [B] strength s_ij.
    Returns (fx, fy), tuples of 4 [B]. For a pair with strength s the force on j is
    s * m_i * m_j / max(d, 2 r)^2 along the unit vector from j to i (positive s attracts),
    times ``cfg.force_scale`` where that is not 1 (at 1 no multiply is traced, so the spec's
    world runs exactly the law above).
    """
    dmin2 = jnp.float32(cfg.force_min_distance**2)
    if cfg.force_scale != 1.0:
        scale_s = jnp.float32(cfg.force_scale)
        forces = {p: scale_s * s for p, s in forces.items()}
    fx = [jnp.zeros_like(px[0]) for _ in range(N_PUCKS)]
    fy = [jnp.zeros_like(px[0]) for _ in range(N_PUCKS)]
    for i, j in PAIRS:
        dx = px[i] - px[j]
        dy = py[i] - py[j]
        d2 = dx * dx + dy * dy
        d = jnp.sqrt(d2)
        mag = forces[(i, j)] * masses[i] * masses[j] / jnp.maximum(d2, dmin2)
        # unit vector j -> i; coincident pucks feel no pairwise force
        scale = jnp.where(d > EPS, mag / jnp.where(d > EPS, d, 1.0), 0.0)
        fx[j] = fx[j] + scale * dx
        fy[j] = fy[j] + scale * dy
        fx[i] = fx[i] - scale * dx
        fy[i] = fy[i] - scale * dy
    return tuple(fx), tuple(fy)


def cursor_impulse(cfg: WorldConfig, px, py, cursor_x, cursor_y, controlled, inv_mass, vx, vy):
    """Velocities after the cursor's linear impulse J = gain * (c - p_k) on the controlled puck.

    controlled: tuple of 4 bool [B]; cursor_x, cursor_y: [B]. Box2D's ApplyLinearImpulse adds
    J / m to the velocity at once, before the frame's step.
    """
    gain = jnp.float32(cfg.control_gain)
    out_x, out_y = [], []
    for k in range(N_PUCKS):
        jx = gain * (cursor_x - px[k])
        jy = gain * (cursor_y - py[k])
        out_x.append(jnp.where(controlled[k], vx[k] + inv_mass[k] * jx, vx[k]))
        out_y.append(jnp.where(controlled[k], vy[k] + inv_mass[k] * jy, vy[k]))
    return tuple(out_x), tuple(out_y)
