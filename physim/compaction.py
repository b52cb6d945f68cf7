"""Run a batched function only on the worlds that need it (gather, compute, scatter).

Contacts and wall impacts are rare per world; XLA has no sparse loops, so the solver work is
done on dense buffers of the few worlds that need it, then scattered back.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_ROW = 128


def prefix_count(mask):
    """Inclusive running count of ``mask`` [N] as int32 [N].

    jnp.cumsum lowers to a log-depth scan of dozens of small XLA ops on CPU; counting within
    rows of 128 and across rows with triangular matrices takes three, exact in float32 for
    N < 2**24.
    """
    n = mask.shape[0]
    rows = -(-n // _ROW)
    m = jnp.pad(mask.astype(jnp.float32), (0, rows * _ROW - n)).reshape(rows, _ROW)
    within = m @ jnp.triu(jnp.ones((_ROW, _ROW), jnp.float32))
    before = within[:, -1] @ jnp.triu(jnp.ones((rows, rows), jnp.float32), 1)
    return (within + before[:, None]).reshape(-1)[:n].astype(jnp.int32)


def on_subset(mask, fn, ops, out, cap: int):
    """``out`` with the worlds where ``mask`` replaced by ``fn``'s results.

    mask: bool [N]; ops: pytree of [N, ...] arrays, the inputs; out: pytree of [N, ...]
    arrays, what the worlds outside ``mask`` get (and the structure of fn's result);
    fn(ops, valid) gets ``cap`` of the worlds and a bool [cap] mask of which are real
    (padding entries must be harmless; their results are dropped).

    The masked worlds are taken ``cap`` at a time in a ``lax.while_loop`` (usually once,
    never when the mask is empty). Only [cap]-sized buffers cross the loop's boundary
    besides ``out``, which is updated in place: a ``lax.cond`` that passed the whole batch
    through its untaken branch made XLA copy every array, every frame.
    """
    n = mask.shape[0]
    tmap = jax.tree_util.tree_map
    count = jnp.sum(mask.astype(jnp.int32))
    slot = jnp.where(mask, prefix_count(mask) - 1, n + cap)
    order = jnp.full((n + cap,), n, jnp.int32).at[slot].set(
        jnp.arange(n, dtype=jnp.int32), mode="drop")

    def body(carry):
        k, out = carry
        idx = jax.lax.dynamic_slice(order, (k * cap,), (cap,))
        sub = tmap(lambda a: jnp.take(a, idx, axis=0, mode="clip"), ops)
        res = fn(sub, idx < n)
        return k + 1, tmap(lambda o, r: o.at[idx].set(r, mode="drop"), out, res)

    _, out = jax.lax.while_loop(lambda c: c[0] * cap < count, body, (jnp.int32(0), out))
    return out
