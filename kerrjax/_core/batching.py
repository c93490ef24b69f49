"""Run a vmapped function over a large batch one cache-sized chunk at a time.

`chunked_vmap` loops over chunks of the batch and writes each chunk's outputs into the result
in place; it never pads or concatenates the batch. Why the section-1 batching rules chunk the
whole pipeline is in the design notes on the LP kernels (docs/design/lp-kernels.md).
"""

import jax
import jax.numpy as jnp

__all__ = ["chunked_vmap"]


def chunked_vmap(fn, args, axis_size: int, chunk: int):
    """`jax.vmap(fn)(*args)`, computed `chunk` elements at a time.

    **Arguments:**

    - `fn`: the function to map; it must treat the elements independently, as any vmapped
      function does.
    - `args`: a tuple of pytrees whose leaves all have a leading axis of size `axis_size`.
    - `axis_size`: the batch size.
    - `chunk`: the number of elements per chunk.

    **Returns:**

    What `jax.vmap(fn)(*args)` returns. The chunks are `[i·chunk, (i+1)·chunk)`; the last one is
    shifted back to end at `axis_size` (it overlaps the one before, whose elements are then
    computed twice and written twice with the same values), so no padding is needed.
    """
    if chunk >= axis_size:
        return jax.vmap(fn)(*args)
    k = -(-axis_size // chunk)

    def take(start):
        return jax.tree.map(lambda v: jax.lax.dynamic_slice_in_dim(v, start, chunk), args)

    out_shape = jax.eval_shape(jax.vmap(fn), *take(0))
    out = jax.tree.map(lambda s: jnp.zeros((axis_size, *s.shape[1:]), s.dtype), out_shape)

    def body(i, out):
        start = jnp.minimum(i * chunk, axis_size - chunk)
        res = jax.vmap(fn)(*take(start))
        return jax.tree.map(
            lambda o, r: jax.lax.dynamic_update_slice_in_dim(o, r, start, 0), out, res
        )

    return jax.lax.fori_loop(0, k, body, out)
