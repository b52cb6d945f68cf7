"""Input checks run in plain Python before anything is traced (clear ValueErrors)."""

from __future__ import annotations

import jax
import numpy as np


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _shape(name, x):
    try:
        return tuple(np.shape(x))
    except Exception as e:  # pragma: no cover - exotic inputs
        raise ValueError(f"{name}: cannot read a shape from {type(x).__name__}") from e


def check_inputs(cfg, s, masses, forces, obj, cursor, path: bool):
    """Validate shapes always and values when they are concrete (not tracers).

    Raises ValueError naming the argument, the expected shape and what was given.
    """
    from physim.physics.config import WorldConfig
    from physim.physics.state import PuckState

    if not isinstance(cfg, WorldConfig):
        raise ValueError(f"cfg must be a physim.WorldConfig, got {type(cfg).__name__}")
    if not isinstance(s, PuckState):
        raise ValueError(f"s must be a physim.PuckState, got {type(s).__name__}")
    for name, x in (("s.pos", s.pos), ("s.vel", s.vel)):
        shp = _shape(name, x)
        if shp[-2:] != (4, 2):
            raise ValueError(f"{name} must have shape [..., 4, 2], got {list(shp)}")
    shp = _shape("masses", masses)
    if shp[-1:] != (4,):
        raise ValueError(f"masses must have shape [..., 4], got {list(shp)}")
    shp = _shape("forces", forces)
    if shp[-2:] != (4, 4):
        raise ValueError(f"forces must have shape [..., 4, 4], got {list(shp)}")
    if np.issubdtype(np.asarray(obj).dtype if _is_concrete(obj) else obj.dtype, np.floating):
        raise ValueError("obj must be an integer (0 = no puck, 1..4 = that puck)")
    shp = _shape("cursor_path" if path else "cursor", cursor)
    if path:
        if len(shp) < 2 or shp[-1] != 2 or shp[-2] < 1:
            raise ValueError(f"cursor_path must have shape [..., T, 2] with T >= 1, got {list(shp)}")
    elif shp[-1:] != (2,):
        raise ValueError(f"cursor must have shape [..., 2], got {list(shp)}")
    try:
        shapes = [_shape("s.pos", s.pos)[:-2], _shape("masses", masses)[:-1],
                  _shape("forces", forces)[:-2], _shape("obj", obj),
                  _shape("cursor", cursor)[:-2 if path else -1]]
        np.broadcast_shapes(*shapes)
    except ValueError as e:
        raise ValueError(f"leading batch axes do not broadcast: {shapes}") from e

    if _is_concrete(obj):
        o = np.asarray(obj)
        if o.size and (o.min() < 0 or o.max() > 4):
            raise ValueError(f"obj must be in 0..4 (0 = no puck), got values in "
                             f"[{o.min()}, {o.max()}]")
    if _is_concrete(forces):
        f = np.asarray(forces, np.float64)
        if not np.all(np.isfinite(f)):
            raise ValueError("forces must be finite")
        if not np.allclose(f, np.swapaxes(f, -1, -2), atol=1e-6):
            raise ValueError("forces must be symmetric: forces[..., i, j] == forces[..., j, i]")
        if np.any(np.diagonal(f, axis1=-2, axis2=-1) != 0):
            raise ValueError("forces must have a zero diagonal (no puck acts on itself)")
    if _is_concrete(masses):
        m = np.asarray(masses, np.float64)
        if not np.all(np.isfinite(m)) or np.any(m <= 0):
            raise ValueError("masses must be finite and positive")
    for name, x in (("s.pos", s.pos), ("s.vel", s.vel), ("cursor", cursor)):
        if _is_concrete(x) and not np.all(np.isfinite(np.asarray(x))):
            raise ValueError(f"{name} must be finite")
