"""The four-bar O1 C1 C2 O2 of a planar two-finger hand: Grashof class, coupler curve (S3), the
circles S1 and S2, and the analytic workspace boundary trimmed to the pieces that bound W.

Paper section 3, fig. 8-10: S1 (S2) are the circles of radius d_i +- r_i about O_i traced by q
when contact i is on its fingertip boundary U_i and q, C_i, O_i are collinear; S3 is the coupler
curve traced by q when both contacts are on their boundaries, i.e. of the four-bar with ground
O1O2, input crank O1C1 (length r1), coupler C1C2 and output crank O2C2 (length r2).
The paper's figures 8-10 are missing from the text we have; the gallery of `kerrjax workspace`
(`kerrjax/_cli/workspace_demo.py`) reconstructs fig. 10 from the classification described in
the text and footnote 6.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.safe_math import safe_norm, safe_sqrt
from .._core.types import Array, ArrayLike, Bool, Float, Int
from .._core.validation import check_integer, check_nonnegative, check_points, check_range
from .hand import PlanarHand
from .planar import _cmul, _conj, _margin_one, _unit

__all__ = ["GrashofClass", "grashof", "coupler_curve", "coupler_sextic", "analytic_boundary"]

_KIND = ("Grashof", "change point", "non-Grashof")
_LINK = ("ground O1O2", "input crank r1", "coupler C1C2", "output crank r2")
_GRASHOF_NAME = ("double crank (drag link)", "crank-rocker", "double rocker", "rocker-crank")


class GrashofClass(eqx.Module):
    """Grashof classification of the four-bar O1C1C2O2 (paper Fig. 10 and footnote 6).

    **Fields** (all arrays, so the class can be computed under `jit`/`vmap`):

    - `kind`: 0 Grashof (`s + l < p + q`), 1 change point (`s + l = p + q` to relative tolerance
        `rtol`), 2 non-Grashof (`s + l > p + q`: a triple rocker).
    - `shortest`: the index of the shortest link: 0 ground `|O1O2|`, 1 input `r1`, 2 coupler
        `|C1C2|`, 3 output `r2`.
    - `lengths`: the link lengths in that order, shape `(4,)` [length].
    - `excess`: `(s + l) - (p + q)` [length].

    `name()` gives the mechanism's name, e.g. "Grashof crank-rocker (shortest: input crank r1)".
    """

    kind: Int[Array, ""]
    shortest: Int[Array, ""]
    lengths: Float[Array, "4"]
    excess: Float[Array, ""]

    def name(self) -> str:
        kind = int(self.kind)
        s = int(self.shortest)
        if kind == 0:
            return f"Grashof {_GRASHOF_NAME[s]} (shortest: {_LINK[s]})"
        if kind == 1:
            return f"change point (shortest: {_LINK[s]})"
        return f"non-Grashof triple rocker (shortest: {_LINK[s]})"


def grashof(
    ground: Float[ArrayLike, ""],
    input_: Float[ArrayLike, ""],
    coupler: Float[ArrayLike, ""],
    output: Float[ArrayLike, ""],
    rtol: float = 1e-9,
) -> GrashofClass:
    """Grashof classification of a four-bar from its link lengths (paper footnote 6).

    **Arguments:**

    - `ground`, `input_`, `coupler`, `output`: the four link lengths, scalars [length].
    - `rtol`: a linkage with `s + l == p + q` within `rtol` times the sum of the lengths is a
        change-point linkage and gets its own class.

    **Returns:**

    A `GrashofClass`. Ties for the shortest link go to the first in the order ground, input,
    coupler, output.

    **Raises:**

    `ValueError` if a concrete link length is not finite and `>= 0`, or `rtol` is not in
    `[0, 1)` (traced lengths are taken as given).
    """
    check_range("rtol", rtol, 0.0, 1.0, hi_open=True)
    for name, x in (("ground", ground), ("input_", input_), ("coupler", coupler)):
        check_nonnegative(name, x)
    check_nonnegative("output", output)
    lengths = jnp.stack([jnp.asarray(x, float) for x in (ground, input_, coupler, output)])
    srt = jnp.sort(lengths)
    excess = srt[0] + srt[3] - srt[1] - srt[2]
    tol = rtol * jnp.sum(lengths)
    kind = jnp.where(jnp.abs(excess) <= tol, 1, jnp.where(excess < 0, 0, 2))
    return GrashofClass(kind=kind, shortest=jnp.argmin(lengths), lengths=lengths, excess=excess)


def hand_grashof(hand: PlanarHand) -> GrashofClass:
    """The Grashof class of the four-bar O1C1C2O2 of a planar hand (paper Fig. 10): ground
    `|O1O2|`, cranks `r1`, `r2`, coupler `|C1C2|` (see `grashof`)."""
    c, r, u = hand.centers, hand.radii, hand.offsets
    return grashof(safe_norm(c[1] - c[0]), r[0], safe_norm(u[1] - u[0]), r[1])


def _circle_meet(c, L, o, r, sigma):
    """Point X with |X - c| = L and |X - o| = r, branch sigma = +-1; (X, valid)."""
    w = o - c
    dist = safe_norm(w)
    pos = dist > 0
    e = _unit(w)
    a = jnp.where(pos, (L**2 - r**2 + dist**2) / (2 * jnp.where(pos, dist, 1.0)), 0.0)
    h2 = L**2 - a**2
    valid = pos & (h2 >= 0)
    h = safe_sqrt(h2)
    perp = jnp.stack([-e[1], e[0]])
    return c + a * e + sigma * h * perp, valid


def _coupler_point(theta, sigma, which, centers, radii, u):
    """q on S3 with crank ``which`` (0: O1C1, 1: O2C2) at angle theta, assembly branch sigma."""
    i, j = which, 1 - which
    ci = centers[i] + radii[i] * jnp.stack([jnp.cos(theta), jnp.sin(theta)])
    link = u[j] - u[i]
    L = safe_norm(link)
    cj, valid = _circle_meet(ci, L, centers[j], radii[j], sigma)
    # Object rotation taking the body direction of link to cj - ci.
    rot = _cmul(_unit(cj - ci), _conj(_unit(link)))
    qpt = ci - _cmul(rot, u[i])
    return qpt, valid & (L > 0)


def coupler_curve(
    hand: PlanarHand, n: int = 2000, crank: int = 0
) -> tuple[Float[Array, "2 n 2"], Bool[Array, "2 n"], Float[Array, "2 n"]]:
    """The coupler curve S3 traced by `q`, both assembly branches, parametrized by crank angle.

    Paper section 3, Figs. 8-10: S3 is traced by `q` when both contacts are on their fingertip
    boundaries, i.e. by the coupler of the four-bar O1C1C2O2. Jittable with `n` and `crank`
    static, vmappable and differentiable in the hand.

    **Arguments:**

    - `hand`: a `PlanarHand`.
    - `n`: the number of crank angles in `[0, 2 pi)` (static).
    - `crank`: 0 to drive the four-bar by the crank O1C1, 1 by O2C2 (static). Near a limit
        position of one crank the curve is sampled sparsely; sampling by the other crank is
        regular there.

    **Returns:**

    `(points, valid, theta)`: the positions of `q` for branch +1 and -1, shape `(2, n, 2)`
    [length]; masks of the crank angles at which the linkage can be assembled, shape `(2, n)`;
    and the crank angles, shape `(2, n)` [rad].

    **Raises:**

    `ValueError` if `n` is not an integer `>= 1` or `crank` is not 0 or 1.
    """
    n = check_integer("n", n, 1)
    if crank not in (0, 1) or isinstance(crank, bool):
        raise ValueError(f"`crank` must be 0 or 1, got {crank!r}")
    return _coupler_impl(hand.centers, hand.radii, hand.offsets, n, crank)


@functools.partial(jax.jit, static_argnums=(3, 4))
def _coupler_impl(centers, radii, u, n, crank):
    theta = jnp.linspace(0.0, 2 * jnp.pi, n, endpoint=False, dtype=radii.dtype)
    out = []
    for sigma in (1.0, -1.0):
        pts, ok = jax.vmap(lambda t, s=sigma: _coupler_point(t, s, crank, centers, radii, u))(theta)
        out.append((pts, ok))
    pts = jnp.stack([o[0] for o in out])
    ok = jnp.stack([o[1] for o in out])
    return pts, ok, jnp.broadcast_to(theta, (2, n))


def coupler_sextic(
    points: Float[ArrayLike, "*batch 2"], hand: PlanarHand
) -> Float[Array, "*batch"]:
    """The implicit sextic `F(x, y)` of the coupler curve S3; `F = 0` exactly on S3.

    Paper section 3 (S3 of Figs. 8-10). Write the contacts as `C1 = p + R u1`, `C2 = p + R u2`
    with `R = (cos psi, sin psi)` unknown. The two crank conditions `|C_i - O_i|^2 = r_i^2` are
    linear in `(cos psi, sin psi)`: `A_i cos psi + B_i sin psi = K_i`. Eliminating `psi` with
    `cos^2 + sin^2 = 1` gives

        F = (K1 B2 - K2 B1)^2 + (A1 K2 - A2 K1)^2 - (A1 B2 - A2 B1)^2,

    of degree 6 in `(x, y)` (the classical tricircular sextic). An independent cross-check of
    the crank-angle parametrization of `coupler_curve`.

    **Arguments:**

    - `points`: palm points, shape `(..., 2)` [length].
    - `hand`: a `PlanarHand`.

    **Returns:**

    `F` at the points, shape `points.shape[:-1]` [length^8].

    **Raises:**

    `ValueError` if `points` is not of shape `(..., 2)`.
    """
    centers, radii, u = hand.centers, hand.radii, hand.offsets
    points = check_points("points", points, 2)
    p = jnp.asarray(points, radii.dtype)
    coef = []
    for i in range(2):
        w = p - centers[i]  # (..., 2)
        # |w + R u_i|^2 = r_i^2: 2 w.(R u_i) = r^2 - |w|^2 - |u|^2; R u_i = (cos, sin) * u_i.
        A = 2 * (w[..., 0] * u[i, 0] + w[..., 1] * u[i, 1])
        B = 2 * (-w[..., 0] * u[i, 1] + w[..., 1] * u[i, 0])
        K = radii[i] ** 2 - jnp.sum(w * w, -1) - jnp.sum(u[i] ** 2)
        coef.append((A, B, K))
    (A1, B1, K1), (A2, B2, K2) = coef
    return (K1 * B2 - K2 * B1) ** 2 + (A1 * K2 - A2 * K1) ** 2 - (A1 * B2 - A2 * B1) ** 2


class BoundaryPiece(eqx.Module):
    """One piece of the analytic workspace boundary of a planar hand: `label` ("S1", "S2" or
    "S3", paper Figs. 8-10) and `points`, an `(m, 2)` NumPy polyline [length]."""

    label: str = eqx.field(static=True)
    points: np.ndarray


def _runs(mask: np.ndarray, cyclic: bool) -> list[np.ndarray]:
    """Index runs where mask is true (wrapping around when cyclic)."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return []
    if cyclic and mask.all():
        return [np.concatenate([np.arange(len(mask)), [0]])]
    breaks = np.flatnonzero(np.diff(idx) > 1)
    runs = np.split(idx, breaks + 1)
    if cyclic and len(runs) > 1 and mask[0] and mask[-1]:
        runs[0] = np.concatenate([runs[-1], runs[0]])
        runs = runs[:-1]
    return [r for r in runs if len(r) >= 2]


_margin_vec = jax.jit(jax.vmap(_margin_one, in_axes=(0, None, None, None)))


def analytic_boundary(
    hand: PlanarHand, n: int = 4000, tol: float | None = None
) -> list[BoundaryPiece]:
    """The analytic boundary of the workspace W of a planar hand (paper section 3, Figs. 8-10).

    The pieces of S1, S2 (circles of radius `d_i +- r_i` about `O_i`; the inner one only where
    `d_i - r_i > 0`) and S3 (the coupler curve, both branches, both crank parametrizations)
    that really bound W, each labeled "S1", "S2" or "S3". Trimming: every point of S1, S2, S3
    is the position of `q` in some pose with one or two contacts on their boundaries, so it is
    on the boundary of W iff the exact margin there is zero; a sample is kept when `|margin| <=
    tol`. Not jittable (the number and length of the pieces are data dependent); the jittable
    cores are `coupler_curve` (fixed `n` samples with a validity mask) and
    `planar_workspace_margin`.

    **Arguments:**

    - `hand`: a `PlanarHand`.
    - `n`: samples per curve.
    - `tol`: the trimming tolerance [length]; default `max(1e-9, 100 eps)` times the hand's
        size `max r_i + max d_i`.

    **Returns:**

    A list of `BoundaryPiece`s: `label` and `points`, an `(m, 2)` NumPy polyline [length].

    **Raises:**

    `ValueError` if `n` is not an integer `>= 2` or `tol` is not finite and `>= 0`.
    """
    n = check_integer("n", n, 2)
    if tol is not None:
        check_nonnegative("tol", tol)
    centers, radii, u = hand.centers, hand.radii, hand.offsets
    d = np.linalg.norm(np.asarray(u), axis=1)
    scale = float(np.max(np.asarray(radii)) + np.max(d) + 1e-300)
    eps = float(jnp.finfo(radii.dtype).eps)
    tol = max(1e-9, 100 * eps) * scale if tol is None else tol
    pieces: list[BoundaryPiece] = []
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    circ = np.stack([np.cos(t), np.sin(t)], -1)
    for i in range(2):
        ri = float(radii[i])
        for rad in (d[i] + ri, d[i] - ri):
            if rad <= 0:
                continue
            pts = np.asarray(centers[i]) + rad * circ
            m = np.asarray(_margin_vec(jnp.asarray(pts), centers, radii, u))
            for run in _runs(np.abs(m) <= tol, cyclic=True):
                pieces.append(BoundaryPiece(f"S{i + 1}", pts[run]))
    if float(safe_norm(u[1] - u[0])) > 0 and float(jnp.min(radii)) > 0:
        for crank in (0, 1):
            pts, ok, _ = coupler_curve(hand, n=n, crank=crank)
            pts, ok = np.asarray(pts), np.asarray(ok)
            for b in range(2):
                m = np.asarray(_margin_vec(jnp.asarray(pts[b]), centers, radii, u))
                for run in _runs(ok[b] & (np.abs(m) <= tol), cyclic=True):
                    pieces.append(BoundaryPiece("S3", pts[b][run]))
    return pieces
