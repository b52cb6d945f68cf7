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

    A ``lax.cond`` with ``fn`` as both branches, on a predicate XLA cannot fold (the first
    float operand's first element equals itself), so it is correct whichever branch runs.
    Inside each branch XLA still fuses every result separately: give ``fn`` few results per
    long chain. Under a user's ``jax.vmap`` the cond becomes a select of two equal values.
    """
    leaves = [x for x in jax.tree_util.tree_leaves(operands)
              if jnp.issubdtype(x.dtype, jnp.floating) and x.size]
    if not leaves:
        raise ValueError("materialize: needs a non-empty float operand")
    v = leaves[0].reshape(-1)[0]
    return jax.lax.cond(v == v, fn, fn, *operands)
