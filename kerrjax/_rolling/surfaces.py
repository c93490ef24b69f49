"""Parametrized surfaces for rolling contact (paper section 2, the functions `c(α, β)`).

A surface is any callable `c(u) -> (3,)` of a parameter vector `u` of shape `(2,)`, written
in the frame of the body that carries it (T for a fingertip, B for the object). Everything else is
derived by automatic differentiation -- nobody writes a surface derivative by hand:

* `J_c = jax.jacfwd(c)` (3 × 2), the tangent vectors `∂₁c, ∂₂c` as columns;
* the unit normal `n = normalize(∂₁c × ∂₂c)` -- **orientation convention**: the normal follows
  the right-hand rule of the parameter order (first parameter, then second). Every built-in
  surface is parametrized so that this normal points *outward* (out of the solid). Use
  `flipped` to reverse the orientation of a surface (it swaps the two parameters);
* `J_n = jax.jacfwd(n)` (3 × 2).

The paper's object normal `B_n` in eqs. 24 and 29 is the *inward* normal; `roll`
takes the outward-oriented object surface and negates its normal itself.

The built-in surfaces are small `equinox.Module` callables, so their dimensions are pytree leaves:
`jax.vmap`/`jax.grad` over a radius work without recompiling. Each has a `domain` attribute,
`(lower, upper)` bounds of the two parameters (`±inf` where unbounded), which
`roll` watches (the "left the parameter domain" result).
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.rotations import cos_sin
from .._core.safe_math import normalize, safe_norm
from .._core.types import Array, ArrayLike, Float
from .._core.validation import check_box, check_positive

__all__ = [
    "SurfaceFrame",
    "surface_frame",
    "surface_normal",
    "flipped",
    "chart_quality",
    "Plane",
    "Sphere",
    "Ellipsoid",
    "Cylinder",
    "Torus",
    "Superellipsoid",
]

_INF = float("inf")


class SurfaceFrame(eqx.Module):
    """A surface's local geometry at one parameter value (all in the body frame).

    **Fields:**

    - `c`: contact point `c(u)`, shape `(3,)`, length units.
    - `J_c`: tangent Jacobian `∂c/∂u`, shape `(3, 2)`.
    - `n`: unit normal `normalize(∂₁c × ∂₂c)`, shape `(3,)` (outward for built-ins).
    - `J_n`: normal Jacobian `∂n/∂u`, shape `(3, 2)`.
    """

    c: Float[Array, "3"]
    J_c: Float[Array, "3 2"]
    n: Float[Array, "3"]
    J_n: Float[Array, "3 2"]


def _check_u(u, name="u"):
    u = jnp.asarray(u)
    if u.shape != (2,):
        raise ValueError(f"`{name}` must have shape (2,) (two surface parameters), got {u.shape}")
    return u


def _call_surface(surface, u):
    c = jnp.asarray(surface(u))
    if c.shape != (3,):
        raise ValueError(
            f"`surface(u)` must return a point of shape (3,), got shape {c.shape} from {surface!r}"
        )
    return c


def surface_frame(surface: Callable, u: Float[ArrayLike, "2"]) -> SurfaceFrame:
    """Point, tangents, unit normal and normal Jacobian of `surface` at `u` (all autodiff).

    **Arguments:**

    - `surface`: callable `c(u) -> (3,)`.
    - `u`: surface parameters, shape `(2,)`.

    **Returns:**

    A `SurfaceFrame`. At a chart pole (`∂₁c × ∂₂c = 0`) the normal is returned as 0 with
    finite derivatives; `chart_quality` detects this.

    **Raises:**

    `ValueError` if `u` is not shape `(2,)` or the surface does not return shape `(3,)`.
    """
    u = _check_u(u)

    def normal_aux(u):
        jc = jax.jacfwd(lambda v: _call_surface(surface, v))(u)
        c = _call_surface(surface, u)
        n = normalize(jnp.cross(jc[:, 0], jc[:, 1]))
        return n, (c, jc, n)

    jn, (c, jc, n) = jax.jacfwd(normal_aux, has_aux=True)(u)
    return SurfaceFrame(c=c, J_c=jc, n=n, J_n=jn)


def surface_normal(surface: Callable) -> Callable:
    """The unit-normal function `n(u) = normalize(∂₁c × ∂₂c)` of `surface` (shape `(3,)`)."""

    def n(u):
        u = _check_u(u)
        jc = jax.jacfwd(lambda v: _call_surface(surface, v))(u)
        return normalize(jnp.cross(jc[:, 0], jc[:, 1]))

    return n


class _Flipped(eqx.Module):
    surface: Callable

    def __call__(self, u):
        u = jnp.asarray(u)
        return self.surface(jnp.stack([u[1], u[0]]))

    @property
    def domain(self):
        dom = getattr(self.surface, "domain", None)
        if dom is None:
            return None
        lo, hi = dom
        return (jnp.stack([lo[1], lo[0]]), jnp.stack([hi[1], hi[0]]))


def flipped(surface: Callable) -> Callable:
    """`surface` with reversed normal orientation, by swapping its two parameters.

    The flipped surface's parameters are `(u₂, u₁)` of the original: `flipped(c)(u) ==
    c(u[::-1])`, so `∂₁ × ∂₂` and hence the derived normal change sign.
    """
    return _Flipped(surface)


def chart_quality(j_c: Float[ArrayLike, "3 2"]) -> Float[Array, ""]:
    """Squared ratio `(σ_min / σ_max)²` of the tangent Jacobian, in `[0, 1]`.

    0 at a chart pole (e.g. a sphere at latitude ±π/2, where `∂₁c = 0`), 1 for an orthonormal
    (conformal) parametrization. Closed form from the 2 × 2 Gram matrix; finite gradients.
    """
    g = jnp.asarray(j_c).T @ jnp.asarray(j_c)
    tr = g[0, 0] + g[1, 1]
    det = g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0]
    disc = safe_norm(jnp.stack([g[0, 0] - g[1, 1], 2.0 * g[0, 1]]))
    lmax = 0.5 * (tr + disc)
    lmin = det / jnp.where(lmax > 0, lmax, 1.0)
    return jnp.where(lmax > 0, lmin / jnp.where(lmax > 0, lmax, 1.0), 0.0)


def _arr(x):
    # surface dimensions are always arrays (pytree leaves), so a float radius and a traced one
    # give the same pytree structure: no recompilation between them
    return jnp.asarray(x, dtype=float)


def _field(default):
    return eqx.field(converter=_arr, default=default)


def _bounds(lo, hi):
    return (jnp.asarray(lo, dtype=float), jnp.asarray(hi, dtype=float))


def _check_dims(owner: str, **dims) -> None:
    """`ValueError` naming `owner.name` unless each concrete dimension is finite and `> 0`
    (a negative radius would turn the surface inside out, with its normal pointing into the
    solid; a zero one has no normal). Traced dimensions are taken as given."""
    for name, value in dims.items():
        check_positive(f"{owner}.{name}", value)


def _check_patch(owner: str, lower, upper) -> None:
    """When concrete, `lower <= upper` entrywise (NaN failing). (No shape checks here: a
    stacked surface, with a batch axis on its fields, is a valid pytree for `vmap`.)"""
    check_box(f"{owner}.lower", lower, f"{owner}.upper", upper, strict=False)


class Plane(eqx.Module):
    """The plane `z = 0`: `c(u) = (u₁, u₂, 0)`, normal `+e_z` (the solid is `z < 0`)."""

    def __call__(self, u):
        u = jnp.asarray(u)
        return jnp.stack([u[0], u[1], jnp.zeros_like(u[0])])

    @property
    def domain(self):
        return _bounds([-_INF, -_INF], [_INF, _INF])


class Sphere(eqx.Module):
    """Sphere of `radius` about the origin; `u = (longitude, latitude)` in radians.

    `c(u) = r (cos u₁ cos u₂, sin u₁ cos u₂, sin u₂)`; outward normal. Chart poles at latitude
    `±π/2` (domain of the latitude: the open interval `(-π/2, π/2)`). `lower`/`upper`
    restrict the domain to a patch, e.g. a hemispherical fingertip cap.

    **Raises:**

    `ValueError` if a concrete `radius` is not finite and `> 0`, or concrete `lower`/`upper`
    have `lower > upper` somewhere (traced values are taken as given).
    """

    radius: Float[ArrayLike, ""] = _field(1.0)
    lower: Float[ArrayLike, "2"] = _field((-_INF, -jnp.pi / 2))
    upper: Float[ArrayLike, "2"] = _field((_INF, jnp.pi / 2))

    def __check_init__(self):
        _check_dims("Sphere", radius=self.radius)
        _check_patch("Sphere", self.lower, self.upper)

    def __call__(self, u):
        u = jnp.asarray(u)
        (c0, cl), (s0, sl) = cos_sin(u)
        return self.radius * jnp.stack([c0 * cl, s0 * cl, sl])

    @property
    def domain(self):
        return _bounds(self.lower, self.upper)


class Ellipsoid(eqx.Module):
    """Ellipsoid with semi-axes `(a, b, c)` along x, y, z; `u = (longitude, latitude)`.

    `c(u) = (a cos u₁ cos u₂, b sin u₁ cos u₂, c sin u₂)`; outward normal; poles at `±π/2`.
    `lower`/`upper` bound the parameter domain as for `Sphere`.

    **Raises:**

    `ValueError` if a concrete semi-axis is not finite and `> 0`, or concrete `lower`/`upper`
    have `lower > upper` somewhere.
    """

    semi_axes: Float[ArrayLike, "3"] = _field((1.0, 1.0, 1.0))
    lower: Float[ArrayLike, "2"] = _field((-_INF, -jnp.pi / 2))
    upper: Float[ArrayLike, "2"] = _field((_INF, jnp.pi / 2))

    def __check_init__(self):
        _check_dims("Ellipsoid", semi_axes=self.semi_axes)
        _check_patch("Ellipsoid", self.lower, self.upper)

    def __call__(self, u):
        u = jnp.asarray(u)
        ax = jnp.asarray(self.semi_axes)
        (c0, cl), (s0, sl) = cos_sin(u)
        return ax * jnp.stack([c0 * cl, s0 * cl, sl])

    @property
    def domain(self):
        return _bounds(self.lower, self.upper)


class Cylinder(eqx.Module):
    """Circular cylinder of `radius` about the z axis; `u = (angle, height)`; outward normal.

    `c(u) = (r cos u₁, r sin u₁, u₂)`.

    **Raises:**

    `ValueError` if a concrete `radius` is not finite and `> 0`.
    """

    radius: Float[ArrayLike, ""] = _field(1.0)

    def __check_init__(self):
        _check_dims("Cylinder", radius=self.radius)

    def __call__(self, u):
        u = jnp.asarray(u)
        return jnp.stack(
            [self.radius * jnp.cos(u[0]), self.radius * jnp.sin(u[0]), u[1] * jnp.ones(())]
        )

    @property
    def domain(self):
        return _bounds([-_INF, -_INF], [_INF, _INF])


class Torus(eqx.Module):
    """Torus about the z axis (tube center radius `major`, tube radius `minor`); outward normal.

    `u = (angle about z, angle around the tube)`:
    `c(u) = ((R + r cos u₂) cos u₁, (R + r cos u₂) sin u₁, r sin u₂)`.

    **Raises:**

    `ValueError` if a concrete `major` or `minor` is not finite and `> 0`.
    """

    major: Float[ArrayLike, ""] = _field(2.0)
    minor: Float[ArrayLike, ""] = _field(1.0)

    def __check_init__(self):
        _check_dims("Torus", major=self.major, minor=self.minor)

    def __call__(self, u):
        u = jnp.asarray(u)
        rho = self.major + self.minor * jnp.cos(u[1])
        return jnp.stack([rho * jnp.cos(u[0]), rho * jnp.sin(u[0]), self.minor * jnp.sin(u[1])])

    @property
    def domain(self):
        return _bounds([-_INF, -_INF], [_INF, _INF])


def _spow(x, e):
    # Signed power sign(x)|x|^e, finite in value and gradient at x = 0 for e >= 1.
    ax = jnp.abs(x)
    zero = ax == 0
    return jnp.where(zero, 0.0, jnp.sign(x) * jnp.where(zero, 1.0, ax) ** e)


class Superellipsoid(eqx.Module):
    """Superellipsoid (Barr): `u = (longitude, latitude)`, semi-axes `(a, b, c)`.

    `c(u) = (a C(u₂)^ε₁ C(u₁)^ε₂, b C(u₂)^ε₁ S(u₁)^ε₂, c S(u₂)^ε₁)` with signed powers
    `C(x)^e = sign(cos x)|cos x|^e`, `S` likewise. `ε = 1` gives the ellipsoid; `ε < 1`
    is boxier, `ε > 1` pinched. Outward normal. The chart is smooth (and the autodiff normal
    finite) away from the poles and, for `ε < 1`, away from the lines where a cosine or sine
    vanishes, where the power has an infinite derivative: keep contacts inside an octant.

    **Raises:**

    `ValueError` if a concrete semi-axis, `eps1` or `eps2` is not finite and `> 0`.
    """

    semi_axes: Float[ArrayLike, "3"] = _field((1.0, 1.0, 1.0))
    eps1: Float[ArrayLike, ""] = _field(1.0)
    eps2: Float[ArrayLike, ""] = _field(1.0)

    def __check_init__(self):
        _check_dims("Superellipsoid", semi_axes=self.semi_axes, eps1=self.eps1, eps2=self.eps2)

    def __call__(self, u):
        u = jnp.asarray(u)
        ax = jnp.asarray(self.semi_axes)
        cl = _spow(jnp.cos(u[1]), self.eps1)
        return ax * jnp.stack(
            [
                cl * _spow(jnp.cos(u[0]), self.eps2),
                cl * _spow(jnp.sin(u[0]), self.eps2),
                _spow(jnp.sin(u[1]), self.eps1),
            ]
        )

    @property
    def domain(self):
        return _bounds([-_INF, -jnp.pi / 2], [_INF, jnp.pi / 2])
