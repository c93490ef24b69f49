"""Plain-NumPy polyline helpers of section 3: signed area, length, point-to-segment distance."""

import numpy as np


def shoelace(poly: np.ndarray) -> float:
    """Signed area of a closed polyline (first point may or may not be repeated)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def polyline_length(poly: np.ndarray, closed: bool = True) -> float:
    p = np.concatenate([poly, poly[:1]]) if closed else poly
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def point_segment_distance(points: np.ndarray, polylines: list[np.ndarray]) -> np.ndarray:
    """Distance of each of ``points`` (n, d) to the union of the segments of ``polylines``.

    NaN rows in a polyline break it (no segment across them). Plain numpy, chunked.
    """
    segs_a, segs_b = [], []
    for pl in polylines:
        a, b = pl[:-1], pl[1:]
        ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
        segs_a.append(a[ok])
        segs_b.append(b[ok])
    a = np.concatenate(segs_a)
    b = np.concatenate(segs_b)
    ab = b - a
    ab2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    out = np.empty(len(points))
    step = max(1, int(2e6 // max(len(a), 1)))
    for s in range(0, len(points), step):
        p = points[s : s + step, None, :]
        t = np.clip(np.sum((p - a) * ab, axis=-1) / ab2, 0.0, 1.0)
        proj = a + t[..., None] * ab
        out[s : s + step] = np.min(np.linalg.norm(p - proj, axis=-1), axis=1)
    return out
