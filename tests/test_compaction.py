"""physim.physics.compaction: the positions of a mask's set entries, a buffer at a time."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from physim.physics.compaction import masked_indices


@pytest.mark.parametrize("n,density", [(1, 0.0), (33, 1.0), (1025, 0.5), (32800, 0.02),
                                       (32800, 0.9)])
def test_masked_indices_gives_each_set_entry_once_then_n(n, density):
    cap = 64
    mask = np.random.default_rng(n).uniform(size=n) < density

    @jax.jit
    def buffers(m):
        count, take = masked_indices(m, cap)
        return count, jnp.stack([take(jnp.int32(k * cap)) for k in range(3)])

    count, got = buffers(jnp.asarray(mask))
    got = np.asarray(got).reshape(-1)
    want = np.flatnonzero(mask)
    assert int(count) == len(want)
    real = got[got < n]
    assert len(real) == min(len(want), 3 * cap)  # the first 3 buffers, no slot left empty
    assert len(np.unique(real)) == len(real) and mask[real].all()
    assert (got[len(real):] == n).all()  # then only the end marker
    if len(want) <= 3 * cap:
        assert set(real) == set(want)
