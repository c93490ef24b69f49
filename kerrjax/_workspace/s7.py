"""The surface S7 of a spatial three-finger workspace, from the mechanism of the paper's Fig. 13.

Paper, section 3: S7 "is formed when all three of the fingertips move on their respective
workspace boundaries ... S7 can be formed by the equivalent mechanism shown in figure 13, where
each joint is a spherical joint. When q lies on S7, it will only be able to move locally with
two degrees of freedom. This defines a singular condition for the mechanism".

The mechanism: three links O_i C_i of lengths r_i (spherical joints at O_i and C_i) carry the
object, a rigid body holding C_1, C_2, C_3 and q. With the object at rotation R and q at p, link
i is ``s_i = p + v_i - O_i`` (``v_i = R u_i``), and the loop closes when ``|s_i| = r_i`` for all
i: for each R, p is where three spheres (centers ``O_i - v_i``, radii r_i) meet, so the mechanism
has three degrees of freedom (R) and two assemblies (the two trilateration points).

Singular condition. A motion (dp, dw) (dw the object's angular velocity) keeps the loop closed
iff ``s_i . (dp + dw x v_i) = 0``, i.e. ``s_i . dp + dw . (v_i x s_i) = 0`` for i = 1, 2, 3.
The map from the 3-dimensional space of such motions to dp loses rank iff some dw != 0 is
allowed with dp = 0, i.e. iff

    D = det[v_1 x s_1, v_2 x s_2, v_3 x s_3] = 0

(the moments of the three link lines about q are linearly dependent: some axis through q meets
all three link lines, and the object can turn about it with q fixed). S7 is the set of p with
D = 0 on the closed mechanism. Where S7 bounds W, the dependency ``sum_i mu_i (v_i x s_i) = 0``
has all mu_i of one sign (they are the KKT multipliers of the margin divided by r_i) and
``-sum_i mu_i s_i`` is the inward normal (the direction of the margin's gradient in p, which is
``-sum_i lam_i s_i / r_i``); each S7 point is in W (its configuration is feasible), and on the
boundary of W iff the margin vanishes there.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._core.compile import fast_jit
from .._core.rotations import rotation_grid
from .._core.rotations import so3_exp as exp
from .._core.safe_math import safe_div, safe_norm
from .._core.types import Array, ArrayLike, Bool, Float
from .._core.validation import check_integer, check_rotation
from .hand import SpatialHand, require_fingers

__all__ = ["s7_mechanism", "s7_surface"]


def s7_mechanism(
    R: Float[ArrayLike, "3 3"], hand: SpatialHand
) -> tuple[Float[Array, "2 3"], Bool[Array, "2"], Float[Array, "2"], Float[Array, "2 3"]]:
    """The Fig. 13 mechanism of paper section 3 at the object rotation `R`.

    Three links `O_i C_i` of lengths `r_i` with spherical joints carry the object; for each
    rotation `q` is where three spheres meet (see the module docstring). Specific to three
    fingers. Jittable and vmappable; no NaN (degenerate triangles give `ok = False`).

    **Arguments:**

    - `R`: the object rotation, shape `(3, 3)`.
    - `hand`: a three-finger `SpatialHand`.

    **Returns:**

    `(p, ok, D, mu)`: the two assemblies of `q`, shape `(2, 3)` [length] (trilateration of
    the spheres of radii `r_i` about `O_i - R u_i`, sign +1 and -1 of the normal of their
    centers' plane); whether each exists, shape `(2,)`; the normalized singularity function
    `det[v_i x s_i] / prod_i (|v_i| r_i)`, shape `(2,)`; and the unit null vector `mu` of the
    moment matrix (its dependency coefficients; meaningful where `D = 0`), shape `(2, 3)`.

    **Raises:**

    `ValueError` unless the hand has three fingers, if `R` is not of shape `(3, 3)`, or if a
    concrete `R` is not a rotation (orthonormal to 1e-6, det +1; a traced one is taken as
    given).
    """
    require_fingers(hand, 3, "the Fig. 13 mechanism")
    R = check_rotation("R", R)
    return _mechanism(R, hand.centers, hand.radii, hand.offsets)


def _mechanism(R, centers, radii, u):
    v = u @ R.T
    a = centers - v
    e1 = a[1] - a[0]
    d = safe_norm(e1)
    ex = safe_div(e1, d)
    w3 = a[2] - a[0]
    i = jnp.dot(ex, w3)
    ey_raw = w3 - i * ex
    j = safe_norm(ey_raw)
    ey = safe_div(ey_raw, j)
    ez = jnp.cross(ex, ey)
    x = safe_div(radii[0] ** 2 - radii[1] ** 2 + d**2, 2 * d)
    y = safe_div(radii[0] ** 2 - radii[2] ** 2 + i**2 + j**2, 2 * j) - safe_div(i, j) * x
    z2 = radii[0] ** 2 - x**2 - y**2
    ok1 = (d > 0) & (j > 0) & (z2 >= 0)
    z = jnp.sqrt(jnp.where(z2 > 0, z2, 0.0))
    base = a[0] + x * ex + y * ey
    ps = jnp.stack([base + z * ez, base - z * ez])
    ok = jnp.stack([ok1, ok1])

    def sing(p):
        s = p + v - centers
        m = jnp.cross(v, s)  # rows: moments of the link lines about q
        scale = jnp.prod(safe_norm(v) * radii)
        D = safe_div(jnp.linalg.det(m), scale)
        # Null vector of m^T (sum_i mu_i m_i = 0): the cross product of two columns of the
        # cofactor structure; take the largest of the three candidates.
        cands = jnp.stack(
            [jnp.cross(m[:, 0], m[:, 1]), jnp.cross(m[:, 0], m[:, 2]), jnp.cross(m[:, 1], m[:, 2])]
        )
        best = cands[jnp.argmax(jnp.sum(cands**2, -1))]
        mu = safe_div(best, safe_norm(best))
        return D, mu

    D, mu = jax.vmap(sing)(ps)
    return ps, ok, D, mu


@functools.cache
def _s7_roots(n_rot, n_t, bisections):
    rots = rotation_grid(n_rot)
    half = (8 * np.pi**2 / n_rot) ** (1 / 3)
    ts = np.linspace(-half, half, n_t)
    axes = np.eye(3)

    def on_line(R0, axis, centers, radii, u):
        def at(t):
            return _mechanism(exp(t * axis) @ R0, centers, radii, u)

        _, ok, D, _ = jax.vmap(at)(jnp.asarray(ts, radii.dtype))  # (n_t, 2)
        change = ok[1:] & ok[:-1] & (jnp.sign(D[1:]) != jnp.sign(D[:-1]))  # (n_t - 1, 2)
        lo = jnp.broadcast_to(jnp.asarray(ts[:-1], radii.dtype)[:, None], change.shape)
        hi = jnp.broadcast_to(jnp.asarray(ts[1:], radii.dtype)[:, None], change.shape)
        br = jnp.broadcast_to(jnp.arange(2), change.shape)
        d_lo = D[:-1]

        def bis(_, st):
            lo, hi, d_lo = st
            mid = 0.5 * (lo + hi)
            dm = jax.vmap(jax.vmap(lambda t, b: at(t)[2][b]))(mid, br)
            left = jnp.sign(dm) == jnp.sign(d_lo)
            return jnp.where(left, mid, lo), jnp.where(left, hi, mid), jnp.where(left, dm, d_lo)

        lo, hi, _ = jax.lax.fori_loop(0, bisections, bis, (lo, hi, d_lo))
        t = 0.5 * (lo + hi)

        def out(t, b):
            R = exp(t * axis) @ R0
            ps, okk, D, mu = _mechanism(R, centers, radii, u)
            return ps[b], okk[b], D[b], mu[b], R

        p, okr, D, mu, R = jax.vmap(jax.vmap(out))(t, br)
        return p, change & okr, D, mu, R

    def run(centers, radii, u):
        f = jax.vmap(
            jax.vmap(on_line, in_axes=(None, 0, None, None, None)),
            in_axes=(0, None, None, None, None),
        )
        return f(jnp.asarray(rots, radii.dtype), jnp.asarray(axes, radii.dtype), centers, radii, u)

    # (the factory's arguments fix the program: the command stores it, see fast_jit)
    return fast_jit(run, key=("s7_roots", n_rot, n_t, bisections))


def s7_surface(
    hand: SpatialHand,
    *,
    n_rotations: int = 4096,
    n_t: int = 12,
    bisections: int = 48,
) -> dict[str, np.ndarray]:
    """Points of the surface S7 of paper section 3, derived from the Fig. 13 mechanism (see
    the module docstring); specific to three fingers.

    The rotation space is scanned along short segments `exp(t a) R_k` (`n_rotations`
    super-Fibonacci rotations `R_k`, the three coordinate axes `a`, `n_t` samples over one
    seed spacing either side), on both assemblies; every sign change of the singularity
    function `D` is bisected to rounding. Independent of the margin optimizer. Not jittable
    (the number of points is data dependent); the jittable core is `s7_mechanism`.

    **Arguments:**

    - `hand`: a three-finger `SpatialHand`.
    - `n_rotations`, `n_t`, `bisections`: the scan (static).

    **Returns:**

    A dict of NumPy arrays: `points`, shape `(m, 3)`, positions of `q` on S7 [length]; `R`,
    shape `(m, 3, 3)`, the object rotations; `D`, shape `(m,)`, the residual singularity
    function; `mu`, shape `(m, 3)`, the unit dependency coefficients of the link moments (sign
    fixed by the largest component); `normal`, shape `(m, 3)`, the unit vector
    `-sum_i mu_i s_i` (the inward normal of the workspace where S7 bounds it).

    **Raises:**

    `ValueError` unless the hand has three fingers, or if `n_rotations`, `n_t` or `bisections`
    is not an integer `>= 1`.
    """
    require_fingers(hand, 3, "the surface S7 of Fig. 13")
    n_rotations = check_integer("n_rotations", n_rotations, 1)
    n_t = check_integer("n_t", n_t, 1)
    bisections = check_integer("bisections", bisections, 1)
    centers, radii, u = hand.centers, hand.radii, hand.offsets
    p, ok, D, mu, R = (
        np.asarray(a) for a in _s7_roots(n_rotations, n_t, bisections)(centers, radii, u)
    )
    ok = ok.reshape(-1)
    p, D, mu, R = (a.reshape(-1, *a.shape[4:])[ok] for a in (p, D, mu, R))
    v = np.einsum("nab,ib->nia", R, np.asarray(u))
    s = p[:, None, :] + v - np.asarray(centers)[None]
    sign = np.sign(mu[np.arange(len(mu)), np.argmax(np.abs(mu), 1)])[:, None]
    mu = mu * sign
    normal = -np.einsum("ni,nia->na", mu, s)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    return dict(points=p, R=R, D=D, mu=mu, normal=normal)
