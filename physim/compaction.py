"""Run a batched function only on the worlds that need it (gather, compute, scatter).

Contacts and wall impacts are rare per world; XLA has no sparse loops, so the solver work is
done on a dense buffer of the few worlds that need it, then scattered back.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def on_subset(mask, fn, ops, out, cap: int):
    """``out`` with the worlds where ``mask`` replaced by ``fn``'s results.

    mask: bool [N]; ops: pytree of [N] arrays, the inputs; out: pytree of [N] arrays, what
    the worlds outside ``mask`` get (and the structure of fn's result); fn(ops, valid) gets
    a subset of the worlds and a bool mask of which entries are real (padding must be
    harmless). At most ``cap`` worlds are gathered; if more are in ``mask`` fn runs on all N.
    Nothing runs when ``mask`` is empty. A real branch at top level; a select under vmap.
    """
    n = mask.shape[0]
    tmap = jax.tree_util.tree_map

    def full(_):
        res = fn(ops, mask)
        return tmap(lambda r, o: jnp.where(mask, r, o), res, out)

    def compact(_):
        (idx,) = jnp.nonzero(mask, size=cap, fill_value=n)
        valid = idx < n
        sub = tmap(lambda a: jnp.take(a, idx, axis=0, mode="clip"), ops)
        res = fn(sub, valid)
        return tmap(lambda o, r: o.at[idx].set(r, mode="drop"), out, res)

    def some(_):
        if cap >= n:
            return full(None)
        return jax.lax.cond(jnp.sum(mask) <= cap, compact, full, None)

    return jax.lax.cond(jnp.any(mask), some, lambda _: out, None)
