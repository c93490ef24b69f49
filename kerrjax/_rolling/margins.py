"""The event margins of `roll`: signed distances that cross zero at each stopping event."""

from collections.abc import Callable

import jax.numpy as jnp

from .._core.types import Array, Float
from .eq30 import Kinematics
from .surfaces import chart_quality

__all__ = ["MARGINS", "PRIORITY", "domain_margin", "joint_margin", "pole_margin"]

# the margins in the order `_Solve.margins` stacks them, named as their `RollResults` items
MARGINS = ("singular", "chart_pole", "joint_limit", "left_domain")
# which margin is reported when several are crossed: the most specific cause first (a chart
# pole also makes M singular): chart_pole, left_domain, joint_limit, singular
PRIORITY = (1, 3, 2, 0)

_BIG = 1e30  # the margin of an unbounded side


def _bounded_margin(x: Array, lo, hi) -> Float[Array, ""]:
    """The smallest distance of `x` to the finite entries of the bounds `lo`/`hi` (`None`: no
    bound)."""
    m = jnp.asarray(_BIG)
    if lo is not None:
        lo = jnp.asarray(lo)
        m = jnp.minimum(m, jnp.min(jnp.where(jnp.isfinite(lo), x - lo, _BIG)))
    if hi is not None:
        hi = jnp.asarray(hi)
        m = jnp.minimum(m, jnp.min(jnp.where(jnp.isfinite(hi), hi - x, _BIG)))
    return m


def domain_margin(surface: Callable, u: Float[Array, "2"]) -> Float[Array, ""]:
    """The distance of `u` to the edge of `surface.domain` (`inf` without a domain)."""
    dom = getattr(surface, "domain", None)
    if dom is None:
        return jnp.asarray(jnp.inf)
    return _bounded_margin(u, *dom)


def joint_margin(fk: Callable, theta: Float[Array, " n"]) -> Float[Array, ""]:
    """The distance of `theta` to the joint limits `fk.lower`/`fk.upper`."""
    return _bounded_margin(theta, getattr(fk, "lower", None), getattr(fk, "upper", None))


def pole_margin(k: Kinematics) -> Float[Array, ""]:
    """Signed chart quality of the two surfaces, the smaller of the two.

    `(σ_min/σ_max)²` of each body's `J_c`, signed by `∂₁c × ∂₂c` against the *other* body's
    (continuous) contact normal. It crosses zero -- so an event fires -- even when one step
    carries the contact straight over a pole, where the unsigned quality would dip to zero and
    recover between two step ends.
    """
    cross_t = k.t_r @ jnp.cross(k.tip.J_c[:, 0], k.tip.J_c[:, 1])
    cross_b = k.b_r @ jnp.cross(k.obj.J_c[:, 0], k.obj.J_c[:, 1])  # outward-oriented
    sign_t = jnp.where(jnp.dot(cross_t, k.n_b) >= 0, 1.0, -1.0)
    sign_b = jnp.where(jnp.dot(cross_b, -k.n_t) >= 0, 1.0, -1.0)
    return jnp.minimum(sign_t * chart_quality(k.tip.J_c), sign_b * chart_quality(k.obj.J_c))
