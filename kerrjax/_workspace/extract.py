"""Boundary extraction on grids: marching squares for planar workspaces (paper section 3)."""

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._core.validation import check_integer
from .fourbar import BoundaryPiece, GrashofClass, analytic_boundary, hand_grashof
from .hand import PlanarHand, outer_box
from .planar import _margin_flat
from .polylines import polyline_length, shoelace
from .results import WorkspaceResults, workspace_result

__all__ = ["PlanarWorkspace", "planar_workspace", "contour_region", "grid_axes"]


class PlanarWorkspace(eqx.Module):
    """A planar hand workspace extracted on a grid (paper section 3, Figs. 7-10).

    **Fields:**

    - `area`: the area of W [length^2] (shoelace formula over the closed boundary polylines;
        holes subtract).
    - `perimeter`: the total length of the boundary polylines [length].
    - `boundary`: a list of closed `(m, 2)` polylines, outer boundaries counter-clockwise,
        holes clockwise [length].
    - `x`, `y`: the grid axes, shapes `(nx,)` and `(ny,)` [length].
    - `margin`: the field that was contoured, shape `(ny, nx)` (row = y); its zero level set is
        the boundary.
    - `grashof`: the `GrashofClass` of the hand's four-bar (`None` for general hands).
    - `analytic`: the labeled analytic boundary pieces S1/S2/S3 (`None` unless requested).
    - `inner_circles`: shape `(2,)`, whether S1/S2 have an inner circle (`d_i - r_i > 0`;
        `None` for general hands).
    - `result`: a `WorkspaceResults`: `successful`, `empty` or `open_boundary`.
    """

    area: float
    perimeter: float
    boundary: list[np.ndarray]
    x: np.ndarray
    y: np.ndarray
    margin: np.ndarray
    grashof: GrashofClass | None
    analytic: list[BoundaryPiece] | None
    inner_circles: np.ndarray | None
    result: WorkspaceResults


def grid_axes(lo, hi, resolution: int, padding: int):
    """Square-cell grid axes covering `[lo, hi]` with `resolution` cells along the longer side
    plus `padding` cells on every side; returns `(axes, h)`."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    h = float(np.max(hi - lo)) / resolution
    axes = []
    for k in range(len(lo)):
        n = int(np.ceil((hi[k] - lo[k]) / h - 1e-9))
        mid = 0.5 * (lo[k] + hi[k])
        half = 0.5 * n * h + padding * h
        axes.append(np.linspace(mid - half, mid + half, n + 2 * padding + 1))
    return axes, h


def contour_region(field: np.ndarray, x: np.ndarray, y: np.ndarray):
    """Closed zero-level polylines of `field` `(ny, nx)` (positive inside), their total signed
    area and length. Returns `(polylines, area, perimeter, all_closed)`."""
    from skimage import measure

    contours = measure.find_contours(np.asarray(field, float), 0.0, positive_orientation="high")
    hx, hy = x[1] - x[0], y[1] - y[0]
    polys, area, perim, closed = [], 0.0, 0.0, True
    for c in contours:
        pts = np.stack([x[0] + c[:, 1] * hx, y[0] + c[:, 0] * hy], -1)
        if np.linalg.norm(pts[0] - pts[-1]) > 1e-12 * (1 + np.abs(pts).max()):
            closed = False
        else:
            pts = pts[:-1]
        if len(pts) < 3:
            continue
        # skimage's (row, col) orientation is mirrored by the (x, y) swap: flip to make outer
        # boundaries counter-clockwise in (x, y).
        pts = pts[::-1]
        polys.append(pts)
        area += shoelace(pts)
        perim += polyline_length(pts)
    return polys, area, perim, closed


_CHUNK = 1 << 16


def planar_margin_grid(x, y, hand: PlanarHand) -> np.ndarray:
    """Exact margin on the grid `(ny, nx)`, in fixed-size chunks (one compilation for all
    grids)."""
    centers, radii, u = hand.centers, hand.radii, hand.offsets
    gx, gy = np.meshgrid(np.asarray(x), np.asarray(y), indexing="xy")
    flat = np.stack([gx.ravel(), gy.ravel()], -1)
    out = np.empty(len(flat))
    for s in range(0, len(flat), _CHUNK):
        blk = flat[s : s + _CHUNK]
        size = _CHUNK if len(flat) > _CHUNK else max(256, 1 << int(np.ceil(np.log2(len(blk)))))
        pad = np.concatenate([blk, np.repeat(blk[:1], size - len(blk), 0)])
        out[s : s + len(blk)] = np.asarray(
            _margin_flat(jnp.asarray(pad, radii.dtype), centers, radii, u)
        )[: len(blk)]
    return out.reshape(gx.shape)


def planar_workspace(
    hand: PlanarHand,
    *,
    resolution: int = 512,
    padding: int = 2,
    analytic: bool = False,
    analytic_samples: int = 4000,
) -> PlanarWorkspace:
    """The total workspace of a planar two-finger hand with circular fingertip workspaces.

    Paper section 3, Figs. 7-10. The exact margin (`planar_workspace_margin`) is evaluated on a
    square grid that covers the intersection of the outer disks (radius `d_i + r_i` about
    `O_i`), padded by `padding` cells so that every contour closes; marching squares with
    linear sub-cell interpolation (scikit-image) gives the boundary polylines, the shoelace
    formula the area (second-order accurate in the cell size) and the polyline lengths the
    perimeter. Not jittable (contour extraction is data dependent); the jittable,
    differentiable pieces are `planar_workspace_margin` and `planar_workspace_area_smooth`.

    **Arguments:**

    - `hand`: a `PlanarHand`.
    - `resolution`: grid cells along the longer side of the box.
    - `padding`: extra cells on every side, at least 1 (so that contours close).
    - `analytic`: also compute the trimmed analytic boundary S1/S2/S3 (`analytic_boundary`).
    - `analytic_samples`: samples per analytic curve.

    **Returns:**

    A `PlanarWorkspace`. Its `result` is `WorkspaceResults.empty` for an empty workspace (area
    0, no boundary) and `WorkspaceResults.open_boundary` if a contour did not close.

    **Raises:**

    `ValueError` if `resolution` is not an integer `>= 1`, `padding` not an integer `>= 1`
    (so that contours close) or `analytic_samples` not an integer `>= 2`.
    """
    resolution = check_integer("resolution", resolution, 1)
    padding = check_integer("padding", padding, 1)
    if analytic:
        analytic_samples = check_integer("analytic_samples", analytic_samples, 2)
    g = hand_grashof(hand)
    d = np.linalg.norm(np.asarray(hand.offsets), axis=1)
    inner = d - np.asarray(hand.radii) > 0
    box = outer_box(hand)
    if box is None:
        z = np.zeros(0)
        analytic_none = [] if analytic else None
        return PlanarWorkspace(
            0.0, 0.0, [], z, z, np.zeros((0, 0)), g, analytic_none, inner, workspace_result(False)
        )
    (x, y), _ = grid_axes(box[0], box[1], resolution, padding)
    field = planar_margin_grid(x, y, hand)
    polys, area, perim, closed = contour_region(field, x, y)
    pieces = analytic_boundary(hand, n=analytic_samples) if analytic else None
    result = workspace_result(bool(polys), closed)
    return PlanarWorkspace(area, perim, polys, x, y, field, g, pieces, inner, result)


def general_workspace_grid(margin_fn: Callable, lo, hi, resolution: int = 256, padding: int = 2):
    """Contour any planar margin field `margin_fn(points (..., 2)) -> (...)` on a grid."""
    (x, y), _ = grid_axes(lo, hi, resolution, padding)
    grid = jnp.stack(jnp.meshgrid(jnp.asarray(x), jnp.asarray(y), indexing="xy"), -1)
    field = np.asarray(margin_fn(grid))
    polys, area, perim, closed = contour_region(field, x, y)
    return x, y, field, polys, area, perim, closed
