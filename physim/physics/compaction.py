"""Run a batched function only on the worlds that need it (gather, compute, scatter).

Contacts and wall impacts are rare per world; XLA has no sparse loops, so the solver work is
done on dense buffers of the few worlds that need it, then scattered back.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

_WORD = 32


def masked_indices(mask, cap: int):
    """The positions of ``mask``'s set entries, ``cap`` at a time: returns (count, take),
    where take(start) is int32 [cap], the positions of set entries start .. start + cap - 1
    (in a fixed order, each once), N past the last one.

    The mask [N] is packed into W = N / 32 words, word w holding entries w, w + W, w + 2W,
    ... (so that packing is elementwise over words: a reduction along the minor axis does
    not vectorise on CPU). A slot finds its word by a binary search over the words' running
    counts and its bit by counting the word's lower bits. The only whole-batch work is the
    packing; the rest runs on W words and ``cap`` slots. A running count over all N entries
    and a scatter of N positions, the usual way, cost several percent of a frame on CPU.
    """
    n = mask.shape[0]
    words = -(-n // _WORD)
    if words == 0:
        return jnp.int32(0), lambda start: jnp.full((cap,), n, jnp.int32)
    m = jnp.pad(mask, (0, words * _WORD - n)).reshape(_WORD, words)
    packed = functools.reduce(jnp.bitwise_or, [
        jnp.where(m[j], jnp.uint32(1 << j), jnp.uint32(0)) for j in range(_WORD)])  # [W]
    per_word = jax.lax.population_count(packed).astype(jnp.int32)
    upto = jnp.cumsum(per_word)  # inclusive running count, [W]
    count = upto[-1]
    low = jnp.asarray(np.array([(2 << p) - 1 for p in range(_WORD)], np.uint64).astype(np.uint32))

    def take(start):
        slot = start + jnp.arange(cap, dtype=jnp.int32)
        w = jnp.clip(jnp.searchsorted(upto, slot, side="right"),
                     0, words - 1).astype(jnp.int32)
        k = slot - (upto[w] - per_word[w])  # the slot is the k-th set bit of its word
        below = jax.lax.population_count(packed[w][:, None] & low[None, :]).astype(jnp.int32)
        bit = jnp.sum((below <= k[:, None]).astype(jnp.int32), axis=1)
        return jnp.where(slot < count, bit * words + w, n).astype(jnp.int32)

    return count, take


# Up to this many worlds a batch counts as small: its buffers of ``cap`` are larger
# fractions of it (physim.physics.stepper._multi_cap, physim.physics.toi).
DENSE_MAX = 4096


def on_subset(mask, fn, ops, out, cap: int):
    """``out`` with the worlds where ``mask`` replaced by ``fn``'s results.

    mask: bool [N]; ops: pytree of [N, ...] arrays, the inputs; out: pytree of [N, ...]
    arrays, what the worlds outside ``mask`` get (and the structure of fn's result);
    fn(ops, valid) gets ``cap`` of the worlds and a bool [cap] mask of which are real
    (padding entries must be harmless; their results are dropped). The masked worlds are
    taken ``cap`` at a time in a ``lax.while_loop`` (no pass when the mask is empty).

    One loop for every batch size, so ``fn`` is compiled once: a separate path for small
    batches would put the general contact solver twice in every frame's program.
    """
    return _on_subset_loop(mask, fn, ops, out, cap)


def _on_subset_loop(mask, fn, ops, out, cap: int):
    """on_subset for any N: the masked worlds are taken ``cap`` at a time in a
    ``lax.while_loop`` (never when the mask is empty).

    Only [cap]-sized buffers cross the loop's boundary besides ``out``, which is updated in
    place: a ``lax.cond`` that passed the whole batch through its untaken branch made XLA copy
    every array, every frame.
    """
    n = mask.shape[0]
    tmap = jax.tree_util.tree_map
    count, take = masked_indices(mask, cap)
    # An input that is also an initial output (the same array) is read from the loop's
    # own copy of that output: each world is gathered once and scattered once, so its
    # entries there are still the inputs when they are read, and XLA need not copy the
    # input aside before the loop starts updating it in place.
    op_leaves, op_tree = jax.tree_util.tree_flatten(ops)
    out_leaves = jax.tree_util.tree_leaves(out)
    alias = [next((i for i, o in enumerate(out_leaves) if o is a), None) for a in op_leaves]

    def body(carry):
        k, out = carry
        idx = take(k * cap)
        cur = jax.tree_util.tree_leaves(out)
        src = [a if i is None else cur[i] for a, i in zip(op_leaves, alias)]
        sub = [jnp.take(a, idx, axis=0, mode="clip") for a in src]
        res = fn(jax.tree_util.tree_unflatten(op_tree, sub), idx < n)
        return k + 1, tmap(lambda o, r: o.at[idx].set(r, mode="drop"), out, res)

    _, out = jax.lax.while_loop(lambda c: c[0] * cap < count, body, (jnp.int32(0), out))
    return out
