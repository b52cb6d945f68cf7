"""Run a batched function only on the worlds that need it (gather, compute, scatter).

Contacts and wall impacts are rare per world; XLA has no sparse loops, so the solver work is
done on dense buffers of the few worlds that need it, then scattered back.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_ROW = 32


def prefix_count(mask):
    """Inclusive running count of ``mask`` [N] as int32 [N].

    jnp.cumsum lowers to a log-depth scan of dozens of small XLA ops on CPU; counting within
    rows of 32 with a triangular matrix, and across rows by the same count of the row totals
    (recursively), takes a few matrix products of about 32 N multiply-adds in all, exact in
    float32 for N < 2**24.
    """
    return _running_sum(mask.astype(jnp.float32)).astype(jnp.int32)


def _running_sum(x):
    """Inclusive running sum of float32 [N] with integer values."""
    n = x.shape[0]
    rows = -(-n // _ROW)
    m = jnp.pad(x, (0, rows * _ROW - n)).reshape(rows, _ROW)
    within = m @ jnp.triu(jnp.ones((_ROW, _ROW), jnp.float32))
    if rows > 1:
        totals = within[:, -1]
        within = within + (_running_sum(totals) - totals)[:, None]
    return within.reshape(-1)[:n]


# Up to this many worlds, a mask that needs more than one buffer of ``cap`` is solved on the
# whole batch in one pass instead (``on_subset``).
DENSE_MAX = 4096


def on_subset(mask, fn, ops, out, cap: int, dense_max: int = DENSE_MAX):
    """``out`` with the worlds where ``mask`` replaced by ``fn``'s results.

    mask: bool [N]; ops: pytree of [N, ...] arrays, the inputs; out: pytree of [N, ...]
    arrays, what the worlds outside ``mask`` get (and the structure of fn's result);
    fn(ops, valid) gets ``cap`` of the worlds (or all N) and a bool mask of which are real
    (padding / unmasked entries must be harmless; their results are dropped).

    Small batches (N <= dense_max, e.g. one observer episode of 1,025 worlds, whose
    hypotheses restart together and mostly touch together) take one branch of a switch:
    nothing, one gathered buffer of ``cap``, or fn on all N worlds; several passes of
    ``cap`` cost more there than one pass over the whole batch, since the solver's fixed
    cost per pass (its many small branches) dominates. Larger batches use ``_on_subset_loop``,
    where buffers of ``cap`` stay in cache.
    """
    n = mask.shape[0]
    if n > dense_max or cap >= n:
        return _on_subset_loop(mask, fn, ops, out, cap)
    count = jnp.sum(mask.astype(jnp.int32))
    branches = [lambda ops, out: out,
                lambda ops, out: _gathered(mask, fn, ops, out, cap),
                lambda ops, out: _whole(mask, fn, ops, out)]
    index = (count > 0).astype(jnp.int32) + (count > cap).astype(jnp.int32)
    return jax.lax.switch(index, branches, ops, out)


def _gathered(mask, fn, ops, out, cap: int):
    """One buffer of ``cap`` worlds (count(mask) <= cap): gather, fn, scatter."""
    n = mask.shape[0]
    tmap = jax.tree_util.tree_map
    slot = jnp.where(mask, prefix_count(mask) - 1, cap)
    idx = jnp.full((cap + 1,), n, jnp.int32).at[slot].set(
        jnp.arange(n, dtype=jnp.int32), mode="drop")[:cap]
    sub = tmap(lambda a: jnp.take(a, idx, axis=0, mode="clip"), ops)
    res = fn(sub, idx < n)
    return tmap(lambda o, r: o.at[idx].set(r, mode="drop"), out, res)


def _whole(mask, fn, ops, out):
    """fn on all worlds, its results kept where ``mask``."""
    res = fn(ops, mask)
    return jax.tree_util.tree_map(
        lambda o, r: jnp.where(mask.reshape(mask.shape + (1,) * (r.ndim - 1)), r, o), out, res)


def _on_subset_loop(mask, fn, ops, out, cap: int):
    """on_subset for any N: the masked worlds are taken ``cap`` at a time in a
    ``lax.while_loop`` (never when the mask is empty).

    Only [cap]-sized buffers cross the loop's boundary besides ``out``, which is updated in
    place: a ``lax.cond`` that passed the whole batch through its untaken branch made XLA copy
    every array, every frame.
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
