"""The chunked vmap used by the batching rules: same answer as vmap, whatever the chunking."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kerrjax._core.batching import chunked_vmap


def _f(x, y, none):
    assert none is None
    return {"s": jnp.sum(x * y["a"]), "v": x * 2.0 + y["b"], "i": jnp.argmax(x)}


@pytest.mark.parametrize("size, chunk", [(70, 32), (64, 32), (33, 32), (10, 32), (5, 1)])
def test_chunked_vmap_equals_vmap(size, chunk):
    rng = np.random.default_rng(size)
    x = jnp.asarray(rng.normal(size=(size, 3)))
    y = {"a": jnp.asarray(rng.normal(size=(size, 3))), "b": jnp.asarray(rng.normal(size=(size,)))}
    want = jax.vmap(_f)(x, y, None)
    got = jax.jit(lambda x, y: chunked_vmap(_f, (x, y, None), size, chunk))(x, y)
    for k in want:
        assert got[k].shape == want[k].shape and got[k].dtype == want[k].dtype
        np.testing.assert_array_equal(got[k], want[k])
