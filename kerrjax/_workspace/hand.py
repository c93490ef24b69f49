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

from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.types import Array, ArrayLike, Float
from .._core.validation import check_nonnegative, check_points, check_shape

__all__ = ["PlanarHand", "SpatialHand"]


class _Hand(eqx.Module):
    """The fields and constructor that `PlanarHand` and `SpatialHand` share: `n` fingers in
    `dim` dimensions, with `n` fixed by the class (`_n_fingers`, `None` for any `n >= 2`) and
    `dim` by `_dim`. The four fields are shape-checked and promoted to one floating dtype; concrete
    radii must be finite and `>= 0` (traced ones, a hand built under `jit`/`vmap`, are taken as
    given)."""

    centers: Float[Array, "n dim"]
    radii: Float[Array, " n"]
    contacts: Float[Array, "n dim"]
    q: Float[Array, " dim"]

    _n_fingers: ClassVar[int | None]
    _dim: ClassVar[int]

    def __init__(
        self,
        centers: ArrayLike,
        radii: ArrayLike,
        contacts: ArrayLike,
        q: ArrayLike | None = None,
    ):
        dim = self._dim
        centers = check_shape("centers", centers, (self._n_fingers, dim))
        m = centers.shape[0]
        if m < 2:
            raise ValueError(f"`centers` must have at least 2 rows, got {centers.shape}")
        radii = check_nonnegative("radii", check_shape("radii", radii, (m,)))
        contacts = check_shape("contacts", contacts, (m, dim))
        q = jnp.mean(contacts, axis=0) if q is None else check_shape("q", q, (dim,))
        dtype = jnp.result_type(centers, radii, contacts, q, float)
        self.centers = centers.astype(dtype)
        self.radii = radii.astype(dtype)
        self.contacts = contacts.astype(dtype)
        self.q = jnp.asarray(q).astype(dtype)

    @property
    def offsets(self) -> Float[Array, "n dim"]:
        """`u_i = c_i - q`, shape `(n, dim)`, object frame [length]."""
        return self.contacts - self.q


class PlanarHand(_Hand):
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
    got (2, 3)", or if a concrete radius is negative, NaN or infinite ("`radii` must be finite
    and >= 0, got [-1.0, 1.0]"; a hand built from traced radii, under `jit` or `vmap`, is taken
    as given: a negative traced radius gives meaningless answers).
    """

    _n_fingers = 2
    _dim = 2
    __init__ = _Hand.__init__  # the shared constructor (not a dataclass one: for pyright)


class SpatialHand(_Hand):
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
    shape (3,), got (2, 3)", or if a concrete radius is negative, NaN or infinite ("`radii`
    must be finite and >= 0"; traced radii, a hand built under `jit` or `vmap`, are taken as
    given).
    """

    _n_fingers = None
    _dim = 3
    __init__ = _Hand.__init__  # the shared constructor (not a dataclass one: for pyright)

    @property
    def n_fingers(self) -> int:
        """The number of fingers `n` (static)."""
        return self.radii.shape[-1]


def require_fingers(hand: SpatialHand, n: int, what: str) -> None:
    """`ValueError` unless `hand` has `n` fingers (for the 3-finger constructions of the paper)."""
    if hand.n_fingers != n:
        raise ValueError(
            f"`hand` must have {n} fingers for {what}, got {hand.n_fingers} "
            f"(`centers` of shape {tuple(hand.centers.shape)})"
        )


def outer_box(hand: PlanarHand | SpatialHand) -> tuple[np.ndarray, np.ndarray] | None:
    """The axis-aligned box of the intersection of the outer disks or balls (radius
    `d_i + r_i` about `O_i`, `d_i = |u_i|`; paper: the outer boundaries of S1-S3), which
    contains the workspace, as NumPy `(lo, hi)`; `None` if they do not meet."""
    c = np.asarray(hand.centers)
    outer = np.linalg.norm(np.asarray(hand.offsets), axis=1) + np.asarray(hand.radii)
    lo = np.max(c - outer[:, None], axis=0)
    hi = np.min(c + outer[:, None], axis=0)
    if np.any(hi <= lo):
        return None
    return lo, hi


def on_points(
    fn: Callable, points: ArrayLike, hand: PlanarHand | SpatialHand, *, flatten: bool = False
):
    """`fn(points, centers, radii, offsets)` on palm points checked to shape `(..., dim)`
    (`ValueError` naming `points` if not) in the hand's dtype. With `flatten`, `fn` gets them as
    `(m, dim)` and each of its outputs is reshaped to `points.shape[:-1]`."""
    dim = hand.centers.shape[-1]
    points = check_points("points", points, dim).astype(hand.radii.dtype)
    if not flatten:
        return fn(points, hand.centers, hand.radii, hand.offsets)
    out = fn(points.reshape(-1, dim), hand.centers, hand.radii, hand.offsets)
    return jax.tree.map(lambda a: a.reshape(points.shape[:-1]), out)
