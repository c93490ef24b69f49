"""The base result enumeration of kerrjax, and the helpers that turn codes into results.

Every solver returns its outcome as an item of an enumeration that extends `RESULTS` by
inheritance (as diffrax's `RESULTS` extends optimistix's): `GraspResults` (section 1),
`RollResults` (section 2), `WorkspaceResults` (section 3). `Enum[sol.result]` is the
human-readable message of a result; `result_message(sol.result)` finds the enumeration itself.
"""

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

__all__ = ["RESULTS", "code_of", "raise_if", "result_from_code", "result_message"]


class RESULTS(eqx.Enumeration):
    """The outcomes that every kerrjax solver shares; each section's enumeration extends it.

    - `successful`: the answer is valid.
    - `nonfinite`: a NaN or inf appeared in the inputs or the iterates.
    - `max_steps_reached`: an iteration limit was reached before convergence.
    """

    successful = ""
    nonfinite = "A non-finite value (NaN or inf) appeared in the inputs or the iterates."
    max_steps_reached = "The solver reached its maximum number of steps before converging."


def result_from_code(code, enumeration: type[eqx.Enumeration]):
    """Wrap an int32 code array (indices into `enumeration`, any equinox enumeration: kerrjax's
    or diffrax's) as an item of `enumeration`."""
    successful = enumeration.successful  # pyright: ignore[reportAttributeAccessIssue] (any enum)
    return eqx.tree_at(lambda r: r._value, successful, jnp.asarray(code, jnp.int32))


def code_of(result) -> Any:
    """The int32 code array of a result item: `result_from_code`'s inverse (e.g. to return
    from a program that must hold arrays only, as a stored one, `_core/stored.py`)."""
    return jax.tree_util.tree_leaves(result)[0]


def result_message(result) -> str:
    """The message of a result item of any kerrjax enumeration (`""` for `successful`; under
    `vmap`, an array of messages as a string)."""
    return result._enumeration[result]


def raise_if(result, x, failed):
    """`result.error_if(x, failed)` (the `throw=True` option) whose message, under `vmap`,
    is that of a failing element: equinox reports the largest code across the batch, which
    would otherwise be any element's (e.g. `impossible`, not an error, beside a `nonfinite`
    one). Codes of elements that did not fail are masked to `successful` (code 0)."""
    enum = result._enumeration
    return enum.where(failed, result, enum.successful).error_if(x, failed)
