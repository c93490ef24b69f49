"""Exact workspaces of planar two-finger hands with circular fingertip workspaces (paper sec. 3).

Notation (paper, section 3 and fig. 6-9): finger i's fingertip workspace V_i is the disk of radius
r_i about O_i (palm frame). The object touches finger i at the contact point c_i (object frame);
q is a point fixed in the object (default: the center of the contact points). With the object at
angle phi and q at the palm point p, contact i sits at ``p + R(phi) u_i`` with ``u_i = c_i - q``.

For a fixed p every condition ``|p + R(phi) u_i - O_i| <= r_i`` is

    e_i(phi) = r_i^2 - d_i^2 - rho_i^2 + Re(z_i e^{i phi}) >= 0,   z_i = 2 conj(O_i - p) u_i,

(complex numbers for planar vectors; d_i = |u_i|, rho_i = |O_i - p|): a sinusoid in phi. It holds
on an arc of object angles, so p is in the workspace W iff the two arcs overlap. The *margin*

    m(p) = max_phi min_i e_i(phi) / (2 r_i)

is computed in closed form (the maximum of the minimum of two sinusoids is at a peak of one of
them or at one of their two crossings). Each normalized term ``e_i / (2 r_i)`` has the sign of the
distance margin ``r_i - |c_i - O_i|`` and agrees with it to first order at the disk boundary, so
m >= 0 iff p in W and the zero level set of m is the workspace boundary.

Scales: m is homogeneous of degree 1 in length (scale every length of the hand and the points by
s and m scales by s), and e_i squares lengths, so the public functions compute in the hand's own
length unit: a power of two near its largest radius or offset (`_hand_unit`; dividing by a power
of two is exact, so ordinary hands give the same bits as without it). The documented working
range is in docs/design/working-range.md.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._core.safe_math import normalize, pow2_scale, safe_div, safe_norm, safe_sqrt
from .._core.types import Array, ArrayLike, Bool, Float, PRNGKeyArray
from .._core.validation import check_increasing, check_integer, check_positive, check_shape
from .hand import PlanarHand, on_points, outer_box

__all__ = [
    "planar_workspace_member",
    "planar_workspace_margin",
    "planar_orientation_range",
    "planar_workspace_sample",
    "planar_workspace_area_smooth",
]


def _cmul(a, b):
    return jnp.stack(
        [
            a[..., 0] * b[..., 0] - a[..., 1] * b[..., 1],
            a[..., 0] * b[..., 1] + a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _conj(a):
    return jnp.stack([a[..., 0], -a[..., 1]], axis=-1)


def _unit(v):
    """v/|v|, and (1, 0) for the zero vector (finite gradients there)."""
    e0 = jnp.array([1.0, 0.0], v.dtype)
    return jnp.where(safe_norm(v, keepdims=True) > 0, normalize(v), e0)


def safe_arccos(x):
    """`arccos(clip(x, -1, 1))` with a finite gradient at and beyond +-1 (double where)."""
    xc = jnp.clip(x, -1.0, 1.0)
    inner = jnp.abs(xc) < 1
    return jnp.where(inner, jnp.arccos(jnp.where(inner, xc, 0.0)), jnp.where(xc > 0, 0.0, jnp.pi))


def _sinusoids(p, centers, radii, u):
    """Coefficients of the normalized margins m_i(phi) = a_i + Re(z_i e^{i phi}).

    Division by 2 r_i uses max(r_i, tiny) so that a zero radius gives a (very) negative margin
    rather than a NaN.
    """
    w = centers - p  # (2, 2)
    rr = jnp.maximum(radii, jnp.finfo(radii.dtype).tiny ** 0.25)
    a = (radii**2 - jnp.sum(u * u, -1) - jnp.sum(w * w, -1)) / (2 * rr)
    z = 2 * _cmul(_conj(w), u) / (2 * rr)[:, None]
    return a, z


def _eval(a, z, e):
    """m_i at the unit complex number e (both fingers)."""
    return a + z[:, 0] * e[0] - z[:, 1] * e[1]


def _margin_one(p, centers, radii, u):
    a, z = _sinusoids(p, centers, radii, u)
    cands = []
    # Peaks of each sinusoid: e^{i phi} = conj(z_i)/|z_i|.
    for i in range(2):
        e = _unit(_conj(z[i]))
        cands.append(jnp.min(_eval(a, z, e)))
    # Crossings m_1 = m_2: (a1 - a2) + Re(Z e^{i phi}) = 0 with Z = z1 - z2.
    zd = z[0] - z[1]
    nz = safe_norm(zd)
    pos = nz > 0
    c = jnp.where(pos, -(a[0] - a[1]) / jnp.where(pos, nz, 1.0), 2.0)
    ok = pos & (jnp.abs(c) <= 1)
    cc = jnp.clip(c, -1.0, 1.0)
    s = safe_sqrt(1 - cc * cc)
    base = _unit(_conj(zd))
    for sgn in (1.0, -1.0):
        e = _cmul(base, jnp.stack([cc, sgn * s]))
        v = jnp.min(_eval(a, z, e))
        cands.append(jnp.where(ok, v, -jnp.inf))
    return jnp.max(jnp.stack(cands))


def _arcs_one(p, centers, radii, u):
    """Feasible arc of object angles of each finger: (center (2,2) unit complex, half-width (2,),
    nonempty (2,)). Half-width pi means every angle is feasible."""
    a, z = _sinusoids(p, centers, radii, u)
    nz = safe_norm(z)
    pos = nz > 0
    kappa = jnp.where(pos, -a / jnp.where(pos, nz, 1.0), jnp.where(a >= 0, -2.0, 2.0))
    nonempty = kappa <= 1
    half = safe_arccos(kappa)
    center = jax.vmap(lambda zz: _unit(_conj(zz)))(z)
    return center, half, nonempty


def _member_soa(px, py, centers, radii, u):
    """Arc overlap without transcendentals, on flat coordinate arrays (structure of arrays, so
    XLA fuses it into one vectorized loop): with cos h_i = kappa_i (arc half-widths h_i) and
    delta the angle between the arc centers, the arcs overlap iff h1 + h2 >= pi (i.e.
    kappa_1 + kappa_2 <= 0) or cos(delta) >= cos(h1 + h2) = k1 k2 - sqrt(1 - k1^2) sqrt(1 - k2^2).
    """
    rr = jnp.maximum(radii, jnp.finfo(radii.dtype).tiny ** 0.25)
    ks, zs, nzs, poss = [], [], [], []
    for i in range(2):
        wx, wy = centers[i, 0] - px, centers[i, 1] - py
        a = (radii[i] ** 2 - (u[i, 0] ** 2 + u[i, 1] ** 2) - (wx * wx + wy * wy)) / (2 * rr[i])
        # z = 2 conj(w) u / (2 r)
        zr = (wx * u[i, 0] + wy * u[i, 1]) / rr[i]
        zi = (wx * u[i, 1] - wy * u[i, 0]) / rr[i]
        nz2 = zr * zr + zi * zi
        pos = nz2 > 0
        nz = jnp.sqrt(jnp.where(pos, nz2, 1.0))
        kappa = jnp.where(pos, -a / nz, jnp.where(a >= 0, -2.0, 2.0))
        ks.append(kappa)
        zs.append((zr, zi))
        nzs.append(nz)
        poss.append(pos)
    nonempty = (ks[0] <= 1) & (ks[1] <= 1)
    k0, k1 = jnp.clip(ks[0], -1.0, 1.0), jnp.clip(ks[1], -1.0, 1.0)
    s0s1 = jnp.sqrt((1 - k0 * k0) * (1 - k1 * k1))
    both = poss[0] & poss[1]
    dot = zs[0][0] * zs[1][0] + zs[0][1] * zs[1][1]
    cos_delta = jnp.where(both, dot / (nzs[0] * nzs[1]), 1.0)
    return nonempty & ((k0 + k1 <= 0) | (cos_delta >= k0 * k1 - s0s1))


def _margin_soa(px, py, centers, radii, u):
    """`_margin_one` on flat coordinate arrays (structure of arrays): same closed form."""
    rr = jnp.maximum(radii, jnp.finfo(radii.dtype).tiny ** 0.25)
    a, zr, zi, nz = [], [], [], []
    for i in range(2):
        wx, wy = centers[i, 0] - px, centers[i, 1] - py
        a.append(
            (radii[i] ** 2 - (u[i, 0] ** 2 + u[i, 1] ** 2) - (wx * wx + wy * wy)) / (2 * rr[i])
        )
        zr.append((wx * u[i, 0] + wy * u[i, 1]) / rr[i])
        zi.append((wx * u[i, 1] - wy * u[i, 0]) / rr[i])
        n2 = zr[i] * zr[i] + zi[i] * zi[i]
        pos = n2 > 0
        nz.append(jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0))

    def at(er, ei):
        return jnp.minimum(a[0] + zr[0] * er - zi[0] * ei, a[1] + zr[1] * er - zi[1] * ei)

    cands = []
    for i in range(2):
        pos = nz[i] > 0
        er = jnp.where(pos, safe_div(zr[i], nz[i]), 1.0)
        ei = jnp.where(pos, safe_div(-zi[i], nz[i]), 0.0)
        cands.append(at(er, ei))
    Zr, Zi = zr[0] - zr[1], zi[0] - zi[1]
    n2 = Zr * Zr + Zi * Zi
    pos = n2 > 0
    nZ = jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)
    c = jnp.where(pos, safe_div(-(a[0] - a[1]), nZ), 2.0)
    ok = pos & (jnp.abs(c) <= 1)
    cc = jnp.clip(c, -1.0, 1.0)
    s2 = 1 - cc * cc
    sp = s2 > 0
    sn = jnp.where(sp, jnp.sqrt(jnp.where(sp, s2, 1.0)), 0.0)
    br = jnp.where(pos, safe_div(Zr, nZ), 1.0)
    bi = jnp.where(pos, safe_div(-Zi, nZ), 0.0)
    for sg in (1.0, -1.0):
        er = br * cc - bi * sg * sn
        ei = br * sg * sn + bi * cc
        cands.append(jnp.where(ok, at(er, ei), -jnp.inf))
    return jnp.maximum(jnp.maximum(cands[0], cands[1]), jnp.maximum(cands[2], cands[3]))


def _hand_unit(radii, u):
    """The hand's length unit `s`: the power of two of its largest radius or offset component
    (`pow2_scale`, no gradient). Every length of the hand divided by `s` (exact) is below 2, so
    squares of its lengths and of points within 1e150 hand sizes of it neither overflow nor
    underflow. The centers are left out: a hand far from the origin is still a small hand."""
    return pow2_scale(jnp.maximum(jnp.max(jnp.abs(radii)), jnp.max(jnp.abs(u))))


def _in_unit(points, centers, radii, u):
    """`(s, points/s, centers/s, radii/s, u/s)` with `s = _hand_unit(radii, u)`."""
    s = _hand_unit(radii, u)
    k = 1.0 / s  # (a power of two between 2^-1021 and 2^1021: multiplying by it is exact)
    return s, points * k, centers * k, radii * k, u * k


@jax.jit
def _margin_flat(points, centers, radii, u):
    s, p, c, r, uu = _in_unit(points, centers, radii, u)
    return s * _margin_soa(p[..., 0], p[..., 1], c, r, uu)


@jax.jit
def _member_flat(points, centers, radii, u):
    _, p, c, r, uu = _in_unit(points, centers, radii, u)
    return _member_soa(p[..., 0], p[..., 1], c, r, uu)


def _overlap_flat(points, centers, radii, u):
    return _batched(_overlap_one, *_in_unit(points, centers, radii, u)[1:])


def _overlap_one(p, centers, radii, u):
    center, half, nonempty = _arcs_one(p, centers, radii, u)
    prod = _cmul(center[1], _conj(center[0]))
    delta = jnp.arctan2(prod[1], prod[0])
    h1, h2 = half[0], half[1]
    tot = 0.0
    for k in (-1, 0, 1):
        lo = jnp.maximum(-h1, delta + 2 * jnp.pi * k - h2)
        hi = jnp.minimum(h1, delta + 2 * jnp.pi * k + h2)
        tot = tot + jnp.maximum(hi - lo, 0.0)
    return jnp.where(nonempty[0] & nonempty[1], jnp.minimum(tot, 2 * jnp.pi), 0.0)


@functools.cache
def _vjit(fn):
    return jax.jit(jax.vmap(fn, in_axes=(0, None, None, None)))


def _batched(fn, points, centers, radii, u):
    flat = points.reshape(-1, 2)
    out = _vjit(fn)(flat, centers, radii, u)
    return out.reshape(points.shape[:-1])


def planar_workspace_member(
    points: Float[ArrayLike, "*batch 2"], hand: PlanarHand
) -> Bool[Array, "*batch"]:
    """Exact membership of palm points in the total workspace of a planar two-finger hand.

    Paper section 3, planar hands (Figs. 7-10): with `q` at a palm point `p`, the object angles
    that keep contact `i` in its fingertip disk form an arc (the sinusoid `e_i(phi) >= 0` of the
    module docstring); `p` is in the workspace iff the two arcs overlap.

    **Arguments:**

    - `points`: palm positions `p` of `q`, shape `(..., 2)`, any batch shape [length].
    - `hand`: a `PlanarHand`.

    **Returns:**

    A boolean array of shape `points.shape[:-1]`. Degenerate hands (zero radii, coincident
    contacts, `q` at a contact) are handled exactly; nothing is NaN. Computed in the hand's own
    length unit, so the answer does not depend on the scale (working range: as for
    `planar_workspace_margin`).

    **Raises:**

    `ValueError` if `points` is not of shape `(..., 2)`.
    """
    return on_points(_member_flat, points, hand)


def planar_workspace_margin(
    points: Float[ArrayLike, "*batch 2"], hand: PlanarHand
) -> Float[Array, "*batch"]:
    """Signed workspace margin `m(p) = max_phi min_i (r_i^2 - |p + R(phi) u_i - O_i|^2) / (2 r_i)`.

    Paper section 3, planar hands. Closed form (the maximum of the minimum of two sinusoids in
    `phi` is at a peak of one of them or at one of their two crossings), so it is exact,
    jittable and differentiable almost everywhere in the points and in every field of the hand
    (it is a maximum of smooth candidates; its gradient is that of the active candidate).
    `m >= 0` iff the point is in the workspace (up to rounding at the boundary); near the
    boundary `m` agrees to first order with the distance margin `max_phi min_i (r_i - |c_i -
    O_i|)`.

    **Arguments:**

    - `points`: palm positions `p` of `q`, shape `(..., 2)` [length].
    - `hand`: a `PlanarHand`.

    **Returns:**

    The margins, shape `points.shape[:-1]` [length]. Zero radii give a large negative margin,
    never NaN.

    **Working range:**

    `m` is homogeneous of degree 1 in length, and is computed in the hand's own unit `s` (a
    power of two near its largest radius or `|u_i|` component; exact): scaling every length of
    the hand and the points by a power of two scales the margins by it exactly, and by any
    `s` to rounding. So the hand's largest length may be anywhere in `[1e-300, 1e300]`. As at
    unit scale, a radius below about 1e-77 of that length counts as zero (a large negative
    margin), and points farther than about 1e150 hand sizes from the fingertip workspaces get
    `-inf` (their true margin is below -1e150 hand sizes); margins beyond the float64 range
    are `-inf`. Subnormal inputs count as zero (XLA flushes them). See
    docs/design/working-range.md.

    **Raises:**

    `ValueError` if `points` is not of shape `(..., 2)`.
    """
    return on_points(_margin_flat, points, hand)


def planar_orientation_range(
    points: Float[ArrayLike, "*batch 2"], hand: PlanarHand
) -> Float[Array, "*batch"]:
    """Exact measure of the set of feasible object angles with `q` at each of `points`.

    Beyond the paper: its discussion (section 4) asks for the range of orientations at each
    point of the workspace. This is the length of the overlap of the two feasible arcs (it can
    be two pieces). Differentiable where the range is positive.

    **Arguments:**

    - `points`: palm positions `p` of `q`, shape `(..., 2)` [length].
    - `hand`: a `PlanarHand`.

    **Returns:**

    The measures, shape `points.shape[:-1]`, in `[0, 2 pi]` [rad]; 0 outside the workspace.
    Computed in the hand's own length unit (working range: as for `planar_workspace_margin`).

    **Raises:**

    `ValueError` if `points` is not of shape `(..., 2)`.
    """
    return on_points(_overlap_flat, points, hand)


def planar_workspace_sample(
    key: PRNGKeyArray, hand: PlanarHand, n: int
) -> tuple[Float[Array, "n 2"], Float[Array, " n"], Bool[Array, " n"]]:
    """Sample feasible hand configurations and map them to palm positions of `q`.

    Paper section 3, planar hands. Contact 1 is drawn uniformly in its disk; the direction from
    contact 1 to contact 2 is then drawn uniformly on the arc of directions that puts contact 2
    in its disk (the arc is computed exactly, so there is no rejection unless the arc is
    empty). The object angle follows, and so does `q`. Jittable with `n` static;
    differentiable in the hand.

    **Arguments:**

    - `key`: a JAX PRNG key.
    - `hand`: a `PlanarHand`.
    - `n`: the number of samples (static).

    **Returns:**

    `(points, angles, valid)`: the palm positions of `q`, shape `(n, 2)` [length], the object
    angles, shape `(n,)` [rad], and a mask, shape `(n,)`, of the samples whose configuration
    exists (invalid rows are 0). Computed in the hand's own length unit (working range: as for
    `planar_workspace_margin`).

    **Raises:**

    `ValueError` if `n` is not an integer `>= 1`.
    """
    n = check_integer("n", n, 1)
    scale, _, centers, radii, u = _in_unit(
        jnp.zeros((0, 2), hand.radii.dtype), hand.centers, hand.radii, hand.offsets
    )
    k1, k2, k3 = jax.random.split(key, 3)
    dtype = radii.dtype
    rad = radii[0] * jnp.sqrt(jax.random.uniform(k1, (n,), dtype))
    ang = 2 * jnp.pi * jax.random.uniform(k2, (n,), dtype)
    c1 = centers[0] + rad[:, None] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)
    link = u[1] - u[0]
    length = safe_norm(link)
    # Directions t (unit) with |c1 + L t - O2| <= r2: an arc about (O2 - c1), cos >= kappa.
    w = centers[1] - c1
    rho = safe_norm(w)
    num = length**2 + rho**2 - radii[1] ** 2
    den = 2 * length * rho
    pos = den > 0
    kappa = jnp.where(pos, num / jnp.where(pos, den, 1.0), jnp.where(num <= 0, -2.0, 2.0))
    valid = kappa <= 1
    # Invalid rows must not send NaN into the gradient through the masked points.
    half = safe_arccos(kappa)
    base = jnp.arctan2(w[:, 1], w[:, 0])
    t_ang = base + half * (2 * jax.random.uniform(k3, (n,), dtype) - 1)
    # Object rotation maps the body direction of link to t.
    link_ang = jnp.arctan2(link[1], link[0])
    phi = t_ang - link_ang
    rot_u1 = _rotate(u[0], phi)
    pts = c1 - rot_u1
    pts = jnp.where(valid[:, None], pts * scale, 0.0)
    return pts, jnp.where(valid, jnp.mod(phi, 2 * jnp.pi), 0.0), valid


def _rotate(v, phi):
    c, s = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], -1)


# ---------------------------------------------------------------------------------------------
# An independent area reference.


def reference_area(
    hand: PlanarHand,
    n_rows: int = 4000,
    n_cols: int = 2000,
    max_crossings: int = 16,
    bisections: int = 48,
) -> float:
    """Area of W by exact row integration (a reference independent of marching squares).

    For each of `n_rows` horizontal lines (midpoint rule in y) the crossings of the boundary
    are bracketed on `n_cols` samples and located by bisection on the margin to machine
    precision; the row integrand is the total length of the member intervals. The error is that
    of the midpoint rule on a function with square-root end behavior, O(h^1.5).
    """
    centers, radii, u = hand.centers, hand.radii, hand.offsets
    box = outer_box(hand)
    if box is None:
        return 0.0
    lo, hi = box
    hy = (hi[1] - lo[1]) / n_rows
    ys = lo[1] + hy * (np.arange(n_rows) + 0.5)
    xs = np.linspace(lo[0], hi[0], n_cols)
    total = 0.0
    fn = _row_lengths(n_cols, max_crossings, bisections)
    for s in range(0, n_rows, 512):
        total += float(
            jnp.sum(fn(jnp.asarray(ys[s : s + 512]), jnp.asarray(xs), centers, radii, u))
        )
    return total * hy


@functools.cache
def _row_lengths(n_cols, max_crossings, bisections):
    def one_row(y, xs, centers, radii, u):
        def m(x):
            return _margin_soa(x, jnp.broadcast_to(y, x.shape), centers, radii, u)

        vals = m(xs)
        inside = vals >= 0
        change = inside[1:] != inside[:-1]
        (idx,) = jnp.nonzero(change, size=max_crossings, fill_value=n_cols - 2)
        used = jnp.arange(max_crossings) < jnp.sum(change)
        a, b = xs[idx], xs[idx + 1]
        ina = inside[idx]

        def step(_, ab):
            a, b = ab
            mid = 0.5 * (a + b)
            inm = m(mid) >= 0
            same = inm == ina
            return jnp.where(same, mid, a), jnp.where(same, b, mid)

        a, b = jax.lax.fori_loop(0, bisections, step, (a, b))
        root = 0.5 * (a + b)
        # Entering (outside->inside) crossings subtract, leaving crossings add.
        sign = jnp.where(ina, 1.0, -1.0)
        length = jnp.sum(jnp.where(used, sign * root, 0.0))
        # A row that starts inside (cannot happen: the box is padded by the outer disks) or ends
        # inside is closed at the box edge.
        length = length + jnp.where(inside[-1], xs[-1], 0.0) - jnp.where(inside[0], xs[0], 0.0)
        return length

    return jax.jit(jax.vmap(one_row, in_axes=(0, None, None, None, None)))


def planar_workspace_area_smooth(
    hand: PlanarHand,
    *,
    x: Float[ArrayLike, " nx"],
    y: Float[ArrayLike, " ny"],
    temperature: float | Float[ArrayLike, ""] | None = None,
) -> Float[Array, ""]:
    """Smoothed workspace area `sum sigmoid(m / tau) hx hy` over the grid `x` by `y`.

    A differentiable surrogate of the area of the workspace of paper section 3 for hand design
    (`m` is `planar_workspace_margin`): its gradient with respect to every field of the hand is
    smooth. As `tau` and the grid spacing go to 0 it tends to the area. Jittable.

    **Arguments:**

    - `hand`: a `PlanarHand`.
    - `x`, `y`: uniform grid axes covering the workspace, shapes `(nx,)` and `(ny,)`, at
        least 2 points each, strictly increasing [length].
    - `temperature`: `tau > 0` [length]; default the larger grid spacing.

    **Returns:**

    The smoothed area, a scalar [length^2]. NaN if a traced `temperature` (under `jit`,
    `vmap`, `grad`) is not positive and finite (a concrete one raises instead).

    **Raises:**

    `ValueError` if `x` or `y` is not one-dimensional or has fewer than 2 points, if a concrete
    `x` or `y` is not finite and strictly increasing (a grid given high-to-low would give a
    wrong sign or temperature), or if a concrete `temperature` is not finite and `> 0` (0
    gives NaN, a negative one an area larger than the grid).
    """
    centers, radii, u = hand.centers, hand.radii, hand.offsets
    x = check_shape("x", x, (None,)).astype(radii.dtype)
    y = check_shape("y", y, (None,)).astype(radii.dtype)
    check_increasing("x", x)
    check_increasing("y", y)
    hx, hy = x[1] - x[0], y[1] - y[0]
    tau = jnp.maximum(hx, hy) if temperature is None else check_positive("temperature", temperature)
    gx, gy = jnp.meshgrid(x, y, indexing="xy")
    s, g, c, r, uu = _in_unit(jnp.stack([gx, gy], -1), centers, radii, u)
    m = s * _margin_soa(g[..., 0], g[..., 1], c, r, uu)
    area = jnp.sum(jax.nn.sigmoid(m / tau)) * hx * hy
    if temperature is None:
        return area
    tau = jnp.asarray(tau)
    return jnp.where(jnp.isfinite(tau) & (tau > 0), area, jnp.nan)
