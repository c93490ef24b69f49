"""The hands of section 3: fingertip workspaces (balls) and the contacts they hold.

A hand of section 3 is what the paper fixes before it asks for a workspace: finger i's fingertip
workspace `V_i` (a disk or ball of radius `r_i` about `O_i`, palm frame), the contact point
`c_i` where finger i touches the object (object frame), and the object point `q` whose palm
positions make up the workspace (paper, section 3: "the workspace of the hand is defined as the
set of positions of a point q fixed in the object"). `q` is part of the hand, not a query: moving
it changes the shape of the workspace, not only where it is. The query points of the section-3
functions are palm positions `p` of `q`.

Both hands are `eqx.Module`s, hence pytrees: `jax.jit`, `jax.vmap` (over a batch of hands built
inside the mapped function, or a stacked hand) and `jax.grad` with respect to any field work.
Shapes are checked when a hand is built, not when it is unflattened by a transformation.
"""

import equinox as eqx
import jax.numpy as jnp

from .._core.types import Array, ArrayLike, Float
from .._core.validation import check_shape

__all__ = ["PlanarHand", "SpatialHand"]


def _build(
    centers: ArrayLike,
    radii: ArrayLike,
    contacts: ArrayLike,
    q: ArrayLike | None,
    n: int | None,
    dim: int,
    min_fingers: int,
) -> tuple[Array, Array, Array, Array]:
    """The four fields, shape-checked and promoted to one floating dtype."""
    centers = check_shape("centers", centers, (n, dim))
    m = centers.shape[0]
    if m < min_fingers:
        raise ValueError(f"`centers` must have at least {min_fingers} rows, got {centers.shape}")
    radii = check_shape("radii", radii, (m,))
    contacts = check_shape("contacts", contacts, (m, dim))
    q = jnp.mean(contacts, axis=0) if q is None else check_shape("q", q, (dim,))
    dtype = jnp.result_type(centers, radii, contacts, q, float)
    return (
        centers.astype(dtype),
        radii.astype(dtype),
        contacts.astype(dtype),
        jnp.asarray(q).astype(dtype),
    )


class PlanarHand(eqx.Module):
    """A planar two-finger hand with circular fingertip workspaces (paper section 3, Figs. 6-10).

    **Arguments:**

    - `centers`: the centers `O_i` of the fingertip workspaces, shape `(2, 2)`, palm frame
        [length].
    - `radii`: their radii `r_i >= 0`, shape `(2,)` [length].
    - `contacts`: the contact points `c_i` in the object frame, shape `(2, 2)` [length].
    - `q`: the object point whose palm positions form the workspace, shape `(2,)`, object frame
        [length]; default (`None`) the center of the contacts.

    Integer inputs are promoted to the default floating dtype; all four fields share one dtype.
    `offsets` is `contacts - q` (the paper's `u_i`, object frame).

    **Raises:**

    `ValueError` naming the field if a shape is wrong, e.g. "`radii` must have shape (2,),
    got (2, 3)".
    """

    centers: Float[Array, "2 2"]
    radii: Float[Array, "2"]
    contacts: Float[Array, "2 2"]
    q: Float[Array, "2"]

    def __init__(
        self,
        centers: ArrayLike,
        radii: ArrayLike,
        contacts: ArrayLike,
        q: ArrayLike | None = None,
    ):
        self.centers, self.radii, self.contacts, self.q = _build(
            centers, radii, contacts, q, n=2, dim=2, min_fingers=2
        )

    @property
    def offsets(self) -> Float[Array, "2 2"]:
        """`u_i = c_i - q`, shape `(2, 2)`, object frame [length]."""
        return self.contacts - self.q


class SpatialHand(eqx.Module):
    """A spatial hand of `n >= 2` fingers with spherical fingertip workspaces (paper section 3,
    Figs. 11-13, which draw `n = 3`).

    **Arguments:**

    - `centers`: the centers `O_i` of the fingertip workspaces, shape `(n, 3)`, palm frame
        [length].
    - `radii`: their radii `r_i >= 0`, shape `(n,)` [length].
    - `contacts`: the contact points `c_i` in the object frame, shape `(n, 3)` [length].
    - `q`: the object point whose palm positions form the workspace, shape `(3,)`, object frame
        [length]; default (`None`) the center of the contacts.

    The number of fingers `n` is static (it fixes shapes). Integer inputs are promoted to the
    default floating dtype; all four fields share one dtype. `offsets` is `contacts - q`.

    **Raises:**

    `ValueError` naming the field if a shape is wrong or `n < 2`, e.g. "`radii` must have
    shape (3,), got (2, 3)".
    """

    centers: Float[Array, "n 3"]
    radii: Float[Array, " n"]
    contacts: Float[Array, "n 3"]
    q: Float[Array, "3"]

    def __init__(
        self,
        centers: ArrayLike,
        radii: ArrayLike,
        contacts: ArrayLike,
        q: ArrayLike | None = None,
    ):
        self.centers, self.radii, self.contacts, self.q = _build(
            centers, radii, contacts, q, n=None, dim=3, min_fingers=2
        )

    @property
    def n_fingers(self) -> int:
        """The number of fingers `n` (static)."""
        return self.radii.shape[-1]

    @property
    def offsets(self) -> Float[Array, "n 3"]:
        """`u_i = c_i - q`, shape `(n, 3)`, object frame [length]."""
        return self.contacts - self.q


def require_fingers(hand: SpatialHand, n: int, what: str) -> None:
    """`ValueError` unless `hand` has `n` fingers (for the 3-finger constructions of the paper)."""
    if hand.n_fingers != n:
        raise ValueError(
            f"`hand` must have {n} fingers for {what}, got {hand.n_fingers} "
            f"(`centers` of shape {tuple(hand.centers.shape)})"
        )
