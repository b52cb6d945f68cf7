"""What brax 0.14.2's PPO needs from jax 0.10 and no longer finds there.

``brax.training.agents.ppo.train`` (and ``brax.training.pmap``) call
``jax.device_put_replicated``, which jax 0.10.0 removed from its public namespace (its
module ``__getattr__`` now raises AttributeError); the implementation itself is still in
``jax._src.api``. :func:`ensure` puts it back on ``jax`` if it is missing, so that brax's
trainer runs unchanged; nothing else in jax or brax is touched. Importing
:mod:`agents.mouse.ppo` calls it. When brax stops calling it (or jax drops the
implementation), this module has nothing to do, or ``ensure`` raises a clear ImportError.
"""

from __future__ import annotations

import jax


def ensure() -> None:
    """Restore ``jax.device_put_replicated`` from ``jax._src.api`` where jax removed it."""
    try:
        jax.device_put_replicated  # noqa: B018  (present: nothing to do)
        return
    except AttributeError:
        pass
    try:
        from jax._src.api import device_put_replicated
    except ImportError as e:  # pragma: no cover - a jax without the implementation
        raise ImportError("brax's PPO needs jax.device_put_replicated, which this jax "
                          "neither exports nor implements; use a brax that does not call "
                          "it") from e
    jax.device_put_replicated = device_put_replicated
