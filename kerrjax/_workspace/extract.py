"""Boundary extraction on grids: marching squares for planar workspaces (paper section 3)."""

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._core.types import Array, Float
from .fourbar import BoundaryPiece, GrashofClass, analytic_boundary, hand_grashof
from .planar import _margin_flat, bounding_box, prepare_hand
from .polylines import polyline_length, shoelace
from .results import WorkspaceResults

__all__ = ["PlanarWorkspace", "planar_workspace", "contour_region", "grid_axes"]


class PlanarWorkspace(eqx.Module):
    """A planar hand workspace extracted on a grid.

    Fields:
        area: area of W [length^2] (shoelace over the closed boundary polylines; holes subtract).
        perimeter: total length of the boundary polylines [length].
        boundary: list of closed (m, 2) polylines (outer boundaries counter-clockwise, holes
            clockwise) [length].
        x, y: (nx,), (ny,) grid coordinates [length]; ``margin`` is (ny, nx), row = y.
        margin: the field that was contoured (its zero level set is the boundary).
        grashof: :class:`GrashofClass` of the hand's four-bar (None for general hands).
        analytic: labeled analytic boundary pieces S1/S2/S3 (None unless requested).
        inner_circles: (2,) whether S1/S2 have an inner circle (d_i - r_i > 0).
        result: :class:`WorkspaceResults` code (successful, empty, open_boundary).
    """

    area: float
    perimeter: float
    boundary: list
    x: np.ndarray
    y: np.ndarray
    margin: np.ndarray
    grashof: GrashofClass | None
    analytic: list | None
    inner_circles: np.ndarray | None
    result: WorkspaceResults


def grid_axes(lo, hi, resolution: int, padding: int):
    """Square-cell grid axes covering [lo, hi] with ``resolution`` cells along the longer side
    plus ``padding`` cells on every side."""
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
    """Closed zero-level polylines of ``field`` (ny, nx) (positive inside), their total signed
    area and length. Returns (polylines, area, perimeter, all_closed)."""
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


_flat_margin = _margin_flat
_CHUNK = 1 << 16


def planar_margin_grid(x, y, centers, radii, u) -> np.ndarray:
    """Exact margin on the grid (ny, nx), in fixed-size chunks (one compilation for all grids)."""
    gx, gy = np.meshgrid(np.asarray(x), np.asarray(y), indexing="xy")
    flat = np.stack([gx.ravel(), gy.ravel()], -1)
    out = np.empty(len(flat))
    for s in range(0, len(flat), _CHUNK):
        blk = flat[s : s + _CHUNK]
        size = _CHUNK if len(flat) > _CHUNK else max(256, 1 << int(np.ceil(np.log2(len(blk)))))
        pad = np.concatenate([blk, np.repeat(blk[:1], size - len(blk), 0)])
        out[s : s + len(blk)] = np.asarray(
            _flat_margin(jnp.asarray(pad, radii.dtype), centers, radii, u)
        )[: len(blk)]
    return out.reshape(gx.shape)


def planar_workspace(
    centers: Float[Array, "2 2"],
    radii: Float[Array, "2"],
    contacts: Float[Array, "2 2"],
    q: Float[Array, "2"] | None = None,
    *,
    resolution: int = 512,
    padding: int = 2,
    analytic: bool = False,
    analytic_samples: int = 4000,
) -> PlanarWorkspace:
    """Total workspace of a planar two-finger hand with circular fingertip workspaces.

    Paper section 3 (figs. 7-10). The exact margin (see ``planar_workspace_margin``) is evaluated
    on a square grid that covers the intersection of the outer disks (radius d_i + r_i about
    O_i), padded by ``padding`` cells so that every contour closes; marching squares with linear
    sub-cell interpolation (scikit-image) gives the boundary polylines, the shoelace formula the
    area (second-order accurate in the cell size) and the polyline lengths the perimeter.

    Arguments:
        centers: (2, 2) fingertip-workspace centers O_i [length].
        radii: (2,) fingertip-workspace radii r_i [length].
        contacts: (2, 2) contact points in the object frame [length].
        q: (2,) tracked object point [length]; default the center of the contacts.
        resolution: grid cells along the longer side of the box.
        padding: extra cells on every side (>= 1 so that contours close).
        analytic: also compute the trimmed analytic boundary S1/S2/S3 (``analytic_boundary``).
        analytic_samples: samples per analytic curve.

    Returns:
        :class:`PlanarWorkspace`. An empty workspace gives area 0, no boundary and
        ``result == WorkspaceResults.empty``. Not jittable (contour extraction is data dependent); the
        jittable, differentiable pieces are the margin and ``planar_workspace_area_smooth``.
    """
    centers, radii, u = prepare_hand(centers, radii, contacts, q)
    if padding < 1:
        raise ValueError("`padding` must be >= 1 so that contours close")
    g = hand_grashof(centers, radii, u, jnp.zeros(2))
    d = np.linalg.norm(np.asarray(u), axis=1)
    inner = d - np.asarray(radii) > 0
    box = bounding_box(centers, radii, u)
    empty = PlanarWorkspace(
        0.0,
        0.0,
        [],
        np.zeros(0),
        np.zeros(0),
        np.zeros((0, 0)),
        g,
        [] if analytic else None,
        inner,
        WorkspaceResults.empty,
    )
    if box is None:
        return empty
    (x, y), _ = grid_axes(box[0], box[1], resolution, padding)
    field = planar_margin_grid(x, y, centers, radii, u)
    polys, area, perim, closed = contour_region(field, x, y)
    pieces = None
    if analytic:
        pieces = analytic_boundary(centers, radii, u, jnp.zeros(2), n=analytic_samples)
    if not polys:
        result = WorkspaceResults.empty
    elif not closed:
        result = WorkspaceResults.open_boundary
    else:
        result = WorkspaceResults.successful
    return PlanarWorkspace(area, perim, polys, x, y, field, g, pieces, inner, result)


def general_workspace_grid(margin_fn: Callable, lo, hi, resolution: int = 256, padding: int = 2):
    """Contour any planar margin field ``margin_fn(points (..., 2)) -> (...)`` on a grid."""
    (x, y), _ = grid_axes(lo, hi, resolution, padding)
    grid = jnp.stack(jnp.meshgrid(jnp.asarray(x), jnp.asarray(y), indexing="xy"), -1)
    field = np.asarray(margin_fn(grid))
    polys, area, perim, closed = contour_region(field, x, y)
    return x, y, field, polys, area, perim, closed


BoundaryPiece = BoundaryPiece
