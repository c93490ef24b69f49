"""Figures (needs the optional `plot` extra: `pip install "kerrjax[plot]"`).

Section 1: `constraint_polygon_figure` draws the λ1–λ2 constraint polygon of eq. 11 (the
paper's Fig. 3).
"""

from collections.abc import Sequence

import numpy as np

__all__ = ["constraint_polygon_figure", "pyplot"]


def pyplot():
    """Import matplotlib's pyplot on the non-interactive Agg backend (clear error if missing)."""
    try:
        import matplotlib
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError('kerrjax figures need matplotlib: pip install "kerrjax[plot]"') from e
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _polygon_vertices(G, h):
    """Vertices (counter-clockwise) of {x in R²: G x >= h}, by brute force over row pairs."""
    pts = []
    m = len(h)
    for i in range(m):
        for j in range(i + 1, m):
            M = G[[i, j]]
            if abs(np.linalg.det(M)) < 1e-12:
                continue
            x = np.linalg.solve(M, h[[i, j]])
            if np.all(G @ x >= h - 1e-9 * (1 + np.abs(h))):
                pts.append(x)
    if not pts:
        return np.zeros((0, 2))
    pts = np.unique(np.round(np.array(pts), 12), axis=0)
    c = pts.mean(0)
    order = np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))
    return pts[order]


def constraint_polygon_figure(
    AN,
    b,
    lam_star=None,
    *,
    labels: Sequence[str] | None = None,
    path=None,
    xlim=None,
    ylim=None,
    title: str = "Constraint polygon (eq. 11)",
):
    """Draw the λ1–λ2 constraint polygon of eq. 11 (the paper's Fig. 3).

    Every constraint line `(AN)_i λ = b_i` is drawn, the polygon `AN λ >= b` shaded and λ*
    marked. Rows on the same line are drawn once, with their labels joined by " = "; rows whose λ
    coefficients vanish are constant in λ and not drawn.

    **Arguments:**

    - `AN`, `b`: the polygon from `kerrjax.constraint_polygon`, shapes `(r, 2)` and `(r,)`.
    - `lam_star`: optionally, λ* to mark, shape `(2,)`.
    - `labels`: optionally, one label per row.
    - `path`: optionally, where to save a PNG.
    - `xlim`, `ylim`: the axes ranges (default: around the polygon).
    - `title`: the figure title.

    **Returns:**

    The matplotlib figure.

    **Raises:**

    `ValueError` for a wrong shape or number of labels; `ImportError` without matplotlib.
    """
    plt = pyplot()
    AN = np.asarray(AN, float)
    b = np.asarray(b, float)
    if AN.ndim != 2 or AN.shape[1] != 2:
        raise ValueError(f"`AN` must have shape (r, 2) for a λ1–λ2 figure, got {AN.shape}")
    if b.shape != (AN.shape[0],):
        raise ValueError(f"`b` must have shape ({AN.shape[0]},) to match `AN`, got {b.shape}")
    if labels is not None and len(labels) != AN.shape[0]:
        raise ValueError(
            f"`labels` must hold {AN.shape[0]} labels (one per row), got {len(labels)}"
        )
    verts = _polygon_vertices(AN, b)
    if xlim is None or ylim is None:
        ref = verts if len(verts) else np.zeros((1, 2))
        lo, hi = ref.min(0), ref.max(0)
        pad = 0.6 * np.maximum(hi - lo, 1.0)
        xlim = xlim or (lo[0] - pad[0], hi[0] + pad[0])
        ylim = ylim or (lo[1] - pad[1], hi[1] + pad[1])
    fig, ax = plt.subplots(figsize=(7.5, 6))
    if len(verts) >= 3:
        ax.fill(verts[:, 0], verts[:, 1], color="tab:green", alpha=0.25, label="feasible λ")
    seen = {}
    cmap = plt.get_cmap("tab10")
    styles = ["-", "--", "-.", ":"]
    t = np.linspace(-1.0, 1.0, 2)
    span = 4.0 * max(xlim[1] - xlim[0], ylim[1] - ylim[0])
    for i, (g, hi_) in enumerate(zip(AN, b)):
        ng = np.linalg.norm(g)
        if ng < 1e-12:
            continue
        key = tuple(np.round(np.r_[g, hi_] / ng, 9))
        lab = labels[i] if labels is not None else f"row {i}"
        if key in seen:  # the same line (and side): one curve, both labels in the legend
            seen[key].set_label(f"{seen[key].get_label()} = {lab}")
            continue
        x0 = g * hi_ / ng**2
        d = np.array([-g[1], g[0]]) / ng
        line = x0[:, None] + np.outer(d, t * span)
        k = len(seen)
        (seen[key],) = ax.plot(
            line[0], line[1], color=cmap(k % 10), ls=styles[(k // 10) % 4], lw=1.4, label=lab
        )
    if lam_star is not None:
        ls = np.asarray(lam_star, float)
        ax.plot(*ls, "k*", ms=14, label="λ*")
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel("λ1")
    ax.set_ylabel("λ2")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
