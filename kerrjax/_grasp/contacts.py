"""Contact models and contact frames (paper section 1, eq. 1 and the soft-finger example).

A contact model fixes which components of the fingertip wrench a contact transmits, in the
paper's component order:

| model            | components | meaning                                               |
|------------------|------------|-------------------------------------------------------|
| `"frictionless"` | 1          | `(c_normal,)`                                         |
| `"point"`        | 3          | `(c_x, c_y, c_normal)`: point contact with friction   |
| `"soft"`         | 4          | `(c_x, c_y, c_normal, c_torsion)`: soft finger        |

Models are static (they fix array shapes): pass one string for every contact or a sequence with
one string per contact.
"""

from collections.abc import Sequence

import jax.numpy as jnp

from .._core.safe_math import pow2_scale
from .._core.types import Array, ArrayLike, Float
from .._core.validation import check_shape

__all__ = ["CONTACT_MODELS", "contact_frame", "contact_models", "contact_slices"]

#: Number of wrench components each contact model transmits.
CONTACT_MODELS: dict[str, int] = {"frictionless": 1, "point": 3, "soft": 4}

_ALIASES = {
    "hard": "point",
    "pcwf": "point",
    "sf": "soft",
    "soft_finger": "soft",
    "fpc": "frictionless",
}


def contact_models(model: str | Sequence[str], num_contacts: int) -> tuple[str, ...]:
    """Normalize `model` (one name or one per contact) to a tuple of canonical names.

    **Raises:**

    `ValueError` for an unknown name or a sequence of the wrong length.
    """
    if not isinstance(model, str) and not isinstance(model, Sequence):
        raise ValueError(
            f"`model` must be a contact model name or a sequence of them, got {model!r}"
        )
    names = (model,) * num_contacts if isinstance(model, str) else tuple(model)
    if len(names) != num_contacts:
        raise ValueError(
            f"`model` must be one contact model or {num_contacts} (one per contact), "
            f"got {len(names)}"
        )
    out = []
    for name in names:
        if not isinstance(name, str):
            raise ValueError(
                f"`model` must hold contact model names, one of {sorted(CONTACT_MODELS)}, "
                f"got {name!r}"
            )
        canon = _ALIASES.get(str(name).lower(), str(name).lower())
        if canon not in CONTACT_MODELS:
            raise ValueError(
                f"`model` must name a known contact model, one of {sorted(CONTACT_MODELS)}, "
                f"got {name!r}"
            )
        out.append(canon)
    return tuple(out)


#: Which columns of a contact frame `(t_x, t_y, n)` carry a force component, per model (a soft
#: finger adds its torsion about n after these).
FORCE_AXES: dict[str, tuple[int, ...]] = {
    "frictionless": (2,),
    "point": (0, 1, 2),
    "soft": (0, 1, 2),
}


def num_components(models: Sequence[str]) -> int:
    """Length n of the stacked contact vector C."""
    return sum(CONTACT_MODELS[m] for m in models)


def normal_index(name: str, start: int) -> int:
    """Index in C of the normal component of a contact whose components begin at `start`."""
    return start if name == "frictionless" else start + 2


def contact_slices(models: Sequence[str]) -> list[tuple[int, int]]:
    """`(start, stop)` of each contact's components in the stacked contact vector C."""
    out, start = [], 0
    for name in models:
        out.append((start, start + CONTACT_MODELS[name]))
        start += CONTACT_MODELS[name]
    return out


def contact_frame(normal: Float[ArrayLike, "3"]) -> Float[Array, "3 3"]:
    """A right-handed contact frame `(t_x, t_y, n)` (as columns) from an inward normal.

    The choice of tangents matters: the paper's 4-plane pyramid (eq. 7) and the k-facet pyramids
    are inscribed in the cone along the tangent axes, so rotating (t_x, t_y) about n changes the
    friction rows and so d* (in the paper example by up to 40 % between 0 and π/4; the exact cone
    does not change). The frame switches from e_x to e_z where `|n_x|` crosses 0.9, so d* and its
    gradient jump there: for gradient-based design over normals near that switch, build the frames
    yourself with tangents that vary smoothly along your path.

    **Arguments:**

    - `normal`: the inward surface normal, shape `(3,)` (it need not be unit).

    **Returns:**

    A rotation, shape `(3, 3)`, whose third column is `normal / |normal|`. The first column is the
    unit projection of whichever of e_x, e_z is least aligned with n (a fixed, documented choice),
    and `t_y = n × t_x`. NaN-free, also in its gradient; a zero normal gives the identity frame.

    **Working range:**

    Any finite normal whose largest component is a normal float64, about `2.2e-308` to
    `1.8e308` in magnitude: the normal is first divided by a power of two near its largest
    component (`kerrjax._core.safe_math.pow2_scale`; exact, so ordinary normals give the same
    bits as without it), and only then squared. Smaller normals (subnormal numbers, which XLA
    flushes to zero) give the identity frame, as a zero normal does; a NaN or inf component gives
    NaN. See docs/design/working-range.md.

    **Raises:**

    `ValueError` for a wrong shape.
    """
    n = check_shape("normal", normal, (3,))
    n = n / pow2_scale(n)  # (its largest component in [1, 2): n² neither overflows nor underflows)
    sq = jnp.sum(n**2)
    ok = sq > 0
    n = jnp.where(ok, n, jnp.array([0.0, 0.0, 1.0], n.dtype))
    n = n / jnp.sqrt(jnp.where(ok, sq, 1.0))
    ref = jnp.where(
        jnp.abs(n[0]) < 0.9,
        jnp.array([1.0, 0.0, 0.0], n.dtype),
        jnp.array([0.0, 0.0, 1.0], n.dtype),
    )
    tx = ref - jnp.dot(ref, n) * n
    tx = tx / jnp.linalg.norm(tx)
    ty = jnp.cross(n, tx)
    return jnp.stack([tx, ty, n], axis=1)
