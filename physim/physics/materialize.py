"""Computing a set of values once, into buffers, inside a compiled frame.

XLA on CPU fuses every consumer of an elementwise chain into its own loop and recomputes the
whole chain there: a value used by 40 outputs is computed 40 times (``HloInstruction``s that
XLA counts as cheap, such as add, multiply and select, are duplicated into every fusion;
only divisions, square roots and the like are kept apart). ``lax.optimization_barrier`` does
not stop this: the CPU pipeline removes barriers before fusion. A ``lax.cond`` does: its
results are the outputs of a separate computation, stored once.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def materialize(fn, *operands):
    """``fn(*operands)``, with each result computed once and stored.

    A ``lax.cond`` on a predicate that is always true but that XLA cannot fold (bit 0 set in
    ``x | 1`` for an element x of the first operand); the other branch, never taken, returns
    zeros, so that ``fn`` is compiled once. Inside the branch XLA still fuses every result
    separately: give ``fn`` few results per long chain. Were XLA ever to fold the predicate,
    the results would stay the same, only computed as if ``fn`` were inlined.
    """
    if not any(x.size for x in jax.tree_util.tree_leaves(operands)):
        raise ValueError("materialize: needs a non-empty operand")
    bits = _witness_bits(operands)
    shapes = jax.eval_shape(fn, *operands)

    def never(*ops):
        # zeros made from an operand, so that they vary over a shard_map axis as it does
        zero = _witness_bits(ops) & 0
        return jax.tree_util.tree_map(
            lambda s: jnp.broadcast_to(zero.astype(s.dtype), s.shape), shapes)

    return jax.lax.cond((bits | 1) != 0, fn, never, *operands)


def _witness_bits(operands):
    """The first element of the first non-empty operand as int32 bits."""
    v = next(x for x in jax.tree_util.tree_leaves(operands) if x.size).reshape(-1)[0]
    if v.dtype.itemsize == 4:
        return jax.lax.bitcast_convert_type(v, jnp.int32)
    return v.astype(jnp.int32)
