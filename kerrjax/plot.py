"""Figures (needs the optional `plot` extra: `pip install "kerrjax[plot]"`).

Section 1: `constraint_polygon_figure` draws the λ1–λ2 constraint polygon of eq. 11 (the
paper's Fig. 3); `grasp_plot` draws a grasp in 3-D: the object, the contacts, their friction
pyramids and the contact forces (`kerrjax design` draws its designs with it).
"""

from collections.abc import Sequence

import numpy as np

__all__ = ["constraint_polygon_figure", "grasp_plot", "pyplot"]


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


def _pyramid_edges(mu: float, facets: int | None) -> np.ndarray:
    """Unit-height edge directions `(K, 3)` in contact coordinates `(t_x, t_y, n)` of the
    pyramid that `friction_constraints(..., facets=facets)` admits."""
    if facets is None:  # eq. 7: |c_x| <= μ c_n and |c_y| <= μ c_n, a square about the cone
        phi = np.pi / 4 + np.arange(4) * np.pi / 2
        rad = mu * np.sqrt(2.0)
    else:  # the K-facet pyramid inscribed in the cone: its edges lie on the cone
        K = int(facets)
        phi = 2 * np.pi * (np.arange(K) + 0.5) / K
        rad = mu
    return np.stack([rad * np.cos(phi), rad * np.sin(phi), np.ones_like(phi)], axis=1)


def _contact_forces(forces, model, k: int) -> np.ndarray:
    """Force vectors `(k, 3)` in contact coordinates from the stacked components C."""
    from ._grasp.contacts import CONTACT_MODELS, contact_models

    C = np.asarray(forces, dtype=float)
    if model is None:
        by_size = {k * m: name for name, m in CONTACT_MODELS.items()}
        if C.shape[0] not in by_size:
            raise ValueError(
                f"`forces` must have {sorted(by_size)} entries for {k} contacts of one model "
                f"(else pass `model`), got shape {C.shape}"
            )
        model = by_size[C.shape[0]]
    models = contact_models(model, k)
    n = sum(CONTACT_MODELS[m] for m in models)
    if C.shape != (n,):
        raise ValueError(f"`forces` must have shape ({n},) for the models {models}, got {C.shape}")
    out = np.zeros((k, 3))
    start = 0
    for i, name in enumerate(models):
        if name == "frictionless":
            out[i, 2] = C[start]
        else:  # (c_x, c_y, c_n[, c_torsion])
            out[i] = C[start : start + 3]
        start += CONTACT_MODELS[name]
    return out


def _surface_grid(surface, bounds, n: int = 36):
    import jax
    import jax.numpy as jnp

    if bounds is None:
        dom = getattr(surface, "domain", None)
        lo, hi = (np.full(2, -np.inf), np.full(2, np.inf)) if dom is None else dom
    else:
        lo, hi = bounds
    lo = np.where(np.isfinite(np.asarray(lo, float)), np.asarray(lo, float), -np.pi)
    hi = np.where(np.isfinite(np.asarray(hi, float)), np.asarray(hi, float), np.pi)
    u, v = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n // 2 + 1))
    uv = jnp.asarray(np.stack([u.ravel(), v.ravel()], axis=1))
    pts = np.asarray(jax.vmap(lambda x: jnp.asarray(surface(x)))(uv), dtype=float)
    return [pts[:, i].reshape(u.shape) for i in range(3)]


def grasp_plot(
    positions,
    frames,
    *,
    mu,
    forces=None,
    model=None,
    surface=None,
    bounds=None,
    ax=None,
    scale: float | None = None,
    facets: int | None = 4,
) -> list:
    """Draw a grasp in 3-D: the object, the contacts, their friction pyramids and forces.

    Each contact is a dot labelled with its index. Its friction pyramid (the one that
    `kerrjax.friction_constraints(..., facets=facets)` admits) is drawn outside the object:
    apex at the contact, axis along the outward normal `-n`, height `scale`; it is the pyramid
    reflected through the contact, so that a finger's force, drawn as an arrow from outside
    that ends at the contact, lies inside it exactly when it satisfies friction. Forces are
    the force part `f = t_x c_x + t_y c_y + n c_n` of each contact's components (a soft
    finger's torsion is not drawn); the largest is drawn `scale` long, the others in
    proportion.

    **Arguments:**

    - `positions`: the contact points, shape `(k, 3)` (e.g. from `kerrjax.surface_contacts`).
    - `frames`: the contact frames, columns `(t_x, t_y, n)` with `n` the inward normal,
      shape `(k, 3, 3)`.
    - `mu`: the friction coefficient, a scalar or one per contact (`(k,)`).
    - `forces`: optionally the stacked contact components C (`(n,)`, e.g.
      `grasp_quality(...).forces.C[worst]`), or force vectors in the frame of `positions`,
      shape `(k, 3)`.
    - `model`: the contact model(s) of a stacked C, one name or one per contact; default: the
      single model whose size matches C.
    - `surface`: optionally the object surface `c(u) -> (3,)`, drawn as a wireframe.
    - `bounds`: the surface parameters to draw, `(lower (2,), upper (2,))`; default the
      surface's `domain`, infinite ends replaced by `∓π` (a cylinder's height: pass it).
    - `ax`: a matplotlib 3-D axes to draw into; `None` creates a figure with one (through
      `matplotlib.pyplot`, on whatever backend is active: this function never switches it).
    - `scale`: the height of the pyramids and length of the largest force (length units);
      default a quarter of the drawing's extent.
    - `facets`: the pyramid's facets, `None` for eq. 7's four planes; a large number (24)
      draws the exact cone.

    **Returns:**

    The list of matplotlib artists drawn (surface, contacts, labels, pyramids, forces); the
    axes is `artists[0].axes`.

    **Raises:**

    `ValueError` for wrong shapes, `mu < 0`, `facets < 3`, or forces that fit no model;
    `ImportError` without matplotlib.
    """
    positions = np.asarray(positions, dtype=float)
    frames = np.asarray(frames, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3 or positions.shape[0] == 0:
        raise ValueError(f"`positions` must have shape (k, 3) with k >= 1, got {positions.shape}")
    k = positions.shape[0]
    if frames.shape != (k, 3, 3):
        raise ValueError(f"`frames` must have shape ({k}, 3, 3), got {frames.shape}")
    mu = np.asarray(mu, dtype=float)
    mu = np.full((k,), float(mu)) if mu.ndim == 0 else mu
    if mu.shape != (k,) or not np.all(mu >= 0):
        raise ValueError(f"`mu` must be a number or {k} numbers, each >= 0, got {mu.tolist()}")
    if facets is not None and (int(facets) != facets or facets < 3):
        raise ValueError(f"`facets` must be an integer >= 3 or None, got {facets!r}")
    f = None
    if forces is not None:
        arr = np.asarray(forces, dtype=float)
        if arr.ndim == 2:
            if arr.shape != (k, 3):
                raise ValueError(f"`forces` must have shape (n,) or ({k}, 3), got {arr.shape}")
            f = arr
        else:
            f = np.einsum("kij,kj->ki", frames, _contact_forces(arr, model, k))
    if ax is None:
        import matplotlib.pyplot as plt

        ax = plt.figure(figsize=(7, 6)).add_subplot(projection="3d")
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    artists: list = []
    extent_pts = [positions]
    if surface is not None:
        x, y, z = _surface_grid(surface, bounds)
        artists.append(
            ax.plot_wireframe(x, y, z, color="0.55", linewidth=0.4, alpha=0.6, label="object")
        )
        extent_pts.append(np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1))
    allpts = np.concatenate(extent_pts)
    extent = float(np.max(np.ptp(allpts, axis=0))) if len(allpts) > 1 else 1.0
    scale = 0.25 * (extent or 1.0) if scale is None else float(scale)
    artists.append(
        ax.scatter(*positions.T, color="k", s=25, depthshade=False, label="contacts", zorder=5)
    )
    for i, p in enumerate(positions):
        x, y, z = p - 0.4 * scale * frames[i, :, 2]
        artists.append(ax.text(x, y, z, str(i), fontsize=9))
    faces = []
    for i in range(k):
        # pyramid edges in contact coordinates, mapped to the outward side of contact i
        tips = positions[i] - scale * (_pyramid_edges(mu[i], facets) @ frames[i].T)
        faces += [[positions[i], tips[j], tips[(j + 1) % len(tips)]] for j in range(len(tips))]
        faces.append(list(tips))
    pyr = Poly3DCollection(faces, facecolor="tab:blue", edgecolor="tab:blue", alpha=0.15, lw=0.5)
    pyr.set_label("friction pyramids")
    ax.add_collection3d(pyr)
    artists.append(pyr)
    if f is not None:
        fmax = float(np.max(np.linalg.norm(f, axis=1)))
        vec = f * (scale / fmax) if fmax > 0 else f
        tails = positions - vec
        artists.append(
            ax.quiver(*tails.T, *vec.T, color="tab:red", linewidth=1.8, label="contact forces")
        )
    lo, hi = allpts.min(0), allpts.max(0)
    pad = np.full(3, 1.05 * scale)
    lo, hi = lo - pad, hi + pad
    mid, half = (lo + hi) / 2, np.max(hi - lo) / 2
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    return artists
