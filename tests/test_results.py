"""throw=True under vmap reports the message of a failing element (`raise_if`)."""

import jax
import jax.numpy as jnp
import pytest
from equinox._enum import EnumerationItem

import kerrjax as kj
from kerrjax._core.results import raise_if


@pytest.mark.parametrize(
    "enum, ok, bad, not_error, expect",
    [
        (kj.GraspResults, "successful", "nonfinite", "impossible", "NaN or inf"),
        (kj.RollResults, "successful", "inconsistent_start", "solver_failed", "violates"),
    ],
)
def test_raise_if_under_vmap_names_the_failing_element(enum, ok, bad, not_error, expect):
    codes = jnp.array([getattr(enum, n)._value for n in (ok, not_error, bad, ok)], jnp.int32)
    # the element with the largest code is not a failure here
    assert int(codes[1]) > int(codes[2])

    def f(c):
        r = EnumerationItem(c, enum)
        failed = (r != getattr(enum, ok)) & (r != getattr(enum, not_error))
        return raise_if(r, jnp.asarray(1.0), failed)

    with pytest.raises(Exception, match=expect):
        jax.block_until_ready(jax.jit(jax.vmap(f))(codes))
    jax.block_until_ready(jax.jit(jax.vmap(f))(codes.at[2].set(0)))  # no failure: no error
