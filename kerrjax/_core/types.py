"""The few type aliases kerrjax uses in its public annotations (shapes live in the annotations)."""

from jaxtyping import Array, ArrayLike, Bool, Float, Int, PRNGKeyArray, Shaped

__all__ = ["Array", "ArrayLike", "Bool", "Float", "Int", "PRNGKeyArray", "Shaped"]
