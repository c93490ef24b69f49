"""Figures (needs the optional `plot` extra: `pip install "kerrjax[plot]"`).

Every function draws into a matplotlib axes passed as `ax=` (or, without one, into a new figure
made through `matplotlib.pyplot`, on whatever backend is active) and returns what it drew. None
of them switches the backend: a notebook keeps its own (the `kerrjax` command chooses Agg for
itself).

- Section 1: `constraint_polygon_plot` draws the λ1–λ2 constraint polygon of eq. 11 (the paper's
  Fig. 3; `constraint_polygon_figure` is the same returning its figure); `grasp_plot` draws a
  grasp in 3-D: the object, the contacts, their friction pyramids and the contact forces
  (`kerrjax design` draws its designs with it).
- Section 2: `rolling_scene_plot` draws a rolling finger in the palm frame: its links, the
  fingertip and object surfaces at chosen saved times, and the contact paths of a
  `kerrjax.roll` solution.
- Section 3: `planar_workspace_plot` draws a planar hand workspace with its analytic boundary
  S1/S2/S3 and the fingertip disks; `spatial_workspace_plot` draws a spatial workspace mesh
  coloured by the surfaces S1–S7 of its boundary.
"""

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "ConstraintPolygonArtists",
    "PlanarWorkspaceArtists",
    "RollingSceneArtists",
    "S_COLORS",
    "SpatialWorkspaceArtists",
    "constraint_polygon_figure",
    "constraint_polygon_plot",
    "grasp_plot",
    "planar_workspace_plot",
    "pyplot",
    "rolling_scene_plot",
    "spatial_workspace_plot",
]

# the colours of the boundary pieces: S1/S2/S3 of the planar hands, S1..S7 of the spatial ones
S_COLORS = {
    "S1": "tab:blue",
    "S2": "tab:orange",
    "S3": "tab:green",
    "S4": "tab:red",
    "S5": "tab:purple",
    "S6": "tab:brown",
    "S7": "tab:pink",
}


def pyplot():
    """Import `matplotlib.pyplot` (a clear error if matplotlib is missing); the backend is left
    as it is."""
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError('kerrjax figures need matplotlib: pip install "kerrjax[plot]"') from e
    return plt


def _new_axes(ax, *, projection: str | None = None, figsize=(7, 6)) -> Any:
    """`ax` itself, or the axes of a new pyplot figure (3-D if `projection="3d"`)."""
    if ax is not None:
        return ax
    plt = pyplot()
    return plt.figure(figsize=figsize).add_subplot(projection=projection)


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


@dataclasses.dataclass
class ConstraintPolygonArtists:
    """What `constraint_polygon_plot` drew.

    **Fields:**

    - `ax`: the axes.
    - `region`: the shaded feasible polygon (a `Polygon`), `None` if it has under 3 vertices.
    - `lines`: one `Line2D` per distinct constraint line, in the order of their first row.
    - `lam_star`: the `Line2D` marking λ*, or `None`.
    - `legend`: the legend.
    """

    ax: Any
    region: Any
    lines: list
    lam_star: Any
    legend: Any


def constraint_polygon_plot(
    AN,
    b,
    lam_star=None,
    *,
    labels: Sequence[str] | None = None,
    ax=None,
    xlim=None,
    ylim=None,
    title: str = "Constraint polygon (eq. 11)",
) -> ConstraintPolygonArtists:
    """Draw the λ1–λ2 constraint polygon of eq. 11 (the paper's Fig. 3).

    Every constraint line `(AN)_i λ = b_i` is drawn, the polygon `AN λ >= b` shaded and λ*
    marked. Rows on the same line are drawn once, with their labels joined by " = "; rows whose λ
    coefficients vanish are constant in λ and not drawn.

    **Arguments:**

    - `AN`, `b`: the polygon from `kerrjax.constraint_polygon`, shapes `(r, 2)` and `(r,)`.
    - `lam_star`: optionally, λ* to mark, shape `(2,)`.
    - `labels`: optionally, one label per row.
    - `ax`: a matplotlib axes to draw into; `None` creates a figure with one (through
      `matplotlib.pyplot`, on the active backend: this function never switches it).
    - `xlim`, `ylim`: the axes ranges (default: around the polygon).
    - `title`: the axes title.

    **Returns:**

    A `ConstraintPolygonArtists` (`ax`, `region`, `lines`, `lam_star`, `legend`).

    **Raises:**

    `ValueError` for a wrong shape or number of labels; `ImportError` without matplotlib.
    """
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
    from matplotlib import colormaps

    verts = _polygon_vertices(AN, b)
    if xlim is None or ylim is None:
        ref = verts if len(verts) else np.zeros((1, 2))
        lo, hi = ref.min(0), ref.max(0)
        pad = 0.6 * np.maximum(hi - lo, 1.0)
        xlim = xlim or (lo[0] - pad[0], hi[0] + pad[0])
        ylim = ylim or (lo[1] - pad[1], hi[1] + pad[1])
    ax = _new_axes(ax, figsize=(7.5, 6))
    region = None
    if len(verts) >= 3:
        (region,) = ax.fill(
            verts[:, 0], verts[:, 1], color="tab:green", alpha=0.25, label="feasible λ"
        )
    seen = {}
    cmap = colormaps["tab10"]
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
    star = None
    if lam_star is not None:
        ls = np.asarray(lam_star, float)
        (star,) = ax.plot(*ls, "k*", ms=14, label="λ*")
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel("λ1")
    ax.set_ylabel("λ2")
    ax.set_title(title)
    legend = ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    return ConstraintPolygonArtists(ax, region, list(seen.values()), star, legend)


def constraint_polygon_figure(
    AN,
    b,
    lam_star=None,
    *,
    labels: Sequence[str] | None = None,
    path=None,
    ax=None,
    xlim=None,
    ylim=None,
    title: str = "Constraint polygon (eq. 11)",
):
    """Draw the λ1–λ2 constraint polygon of eq. 11 (the paper's Fig. 3) and return its figure.

    `constraint_polygon_plot`, then optionally saved as a PNG; without `ax` the new figure's
    layout is tightened.

    **Arguments:**

    - `AN`, `b`, `lam_star`, `labels`, `xlim`, `ylim`, `title`: as `constraint_polygon_plot`.
    - `path`: optionally, where to save a PNG (120 dpi).
    - `ax`: a matplotlib axes to draw into; `None` creates a figure (through
      `matplotlib.pyplot`, on the active backend: this function never switches it).

    **Returns:**

    The matplotlib figure drawn into (`ax.figure` when `ax` is given); the artists are
    those of `constraint_polygon_plot`.

    **Raises:**

    `ValueError` for a wrong shape or number of labels; `ImportError` without matplotlib.
    """
    own = ax is None
    art = constraint_polygon_plot(
        AN, b, lam_star, labels=labels, ax=ax, xlim=xlim, ylim=ylim, title=title
    )
    fig = art.ax.figure
    if own:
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


@functools.cache
def _compiled():
    """The plots' two jitted helpers, made once (their compilations are then cached across
    calls that pass the same surfaces, fingers and motions, and shapes)."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    def batched(f, x):
        return jax.vmap(lambda y: jnp.asarray(f(y)))(x)

    def pose(f, x):
        o, r = f(x)
        return jnp.asarray(o), jnp.asarray(r)

    def geometry(fk, tip, obj, motion, theta, ts, tip_uv, obj_uv, uv_tip, uv_obj):
        tip_o, tip_R = jax.vmap(lambda th: pose(fk, th))(theta)
        obj_o, obj_R = jax.vmap(lambda t: pose(motion, t))(ts)
        c = [batched(f, x) for f, x in ((tip, tip_uv), (obj, obj_uv))]
        g = [batched(f, x) for f, x in ((tip, uv_tip), (obj, uv_obj))]
        return tip_o, tip_R, obj_o, obj_R, *c, *g

    return eqx.filter_jit(batched), eqx.filter_jit(geometry)


def _batched(f, x):
    """`f` over the leading axis of `x` as one compiled program (an eager `vmap` compiles
    each operation on its own: many more, and slower, compilations)."""
    return _compiled()[0](f, x)


def _surface_uv(surface, bounds, n: int):
    """A parameter grid `(u, v)` of `n` by `n // 2 + 1` lines over `bounds`, default the
    surface's `domain` with infinite ends replaced by `∓π`."""
    if bounds is None:
        dom = getattr(surface, "domain", None)
        lo, hi = (np.full(2, -np.inf), np.full(2, np.inf)) if dom is None else dom
    else:
        lo, hi = bounds
    lo = np.where(np.isfinite(np.asarray(lo, float)), np.asarray(lo, float), -np.pi)
    hi = np.where(np.isfinite(np.asarray(hi, float)), np.asarray(hi, float), np.pi)
    return np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n // 2 + 1))


def _surface_grid(surface, bounds, n: int = 36):
    u, v = _surface_uv(surface, bounds, n)
    pts = np.asarray(_batched(surface, np.stack([u.ravel(), v.ravel()], axis=1)), dtype=float)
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
    ax = _new_axes(ax, projection="3d")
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


def _equal_3d(ax, pts: np.ndarray) -> None:
    """Equal scales on a 3-D axes, around `pts` `(m, 3)`."""
    lo, hi = pts.min(0), pts.max(0)
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-12)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))


# --- section 2: rolling contact ----------------------------------------------------------------


def _rot_z(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """`exp(w⊗)` in NumPy."""
    t = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if t < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(t) / t * K + (1 - np.cos(t)) / t**2 * (K @ K)


def _link_points(fk, theta: np.ndarray, o_t: np.ndarray) -> np.ndarray:
    """The joint positions of a serial finger at `theta`, palm frame, `(m, 3)`, ending at the
    fingertip origin `o_t`: from the DH parameters of a `DHFinger`, the joint axes' points of
    a `PoEFinger`; for any other `fk` only `o_t`."""
    from ._rolling import DHFinger, PoEFinger

    if isinstance(fk, DHFinger):
        p, R = np.asarray(fk.base_p, float), np.asarray(fk.base_R, float)
        a, al, d, off = (np.asarray(x, float) for x in (fk.a, fk.alpha, fk.d, fk.offset))
        pts = [p]
        for i in range(len(a)):
            R = R @ _rot_z(theta[i] + off[i])
            if d[i]:
                pts.append(p + d[i] * R[:, 2])
            p = p + d[i] * R[:, 2] + a[i] * R[:, 0]
            pts.append(p)
            R = R @ _rot_x(al[i])
    elif isinstance(fk, PoEFinger):
        axes, points = np.asarray(fk.axes, float), np.asarray(fk.points, float)
        p, R = np.zeros(3), np.eye(3)
        pts = []
        for i in range(len(axes)):
            pts.append(p + R @ points[i])
            w = axes[i] * theta[i]
            Ri = _rodrigues(w)
            p, R = p + R @ (points[i] - Ri @ points[i]), R @ Ri
    else:
        pts = []
    pts.append(o_t)
    pts = np.array(pts)
    keep = np.r_[True, np.any(np.abs(np.diff(pts, axis=0)) > 1e-12, axis=1)]
    return pts[keep]  # no zero-length links


@dataclasses.dataclass
class RollingSceneArtists:
    """What `rolling_scene_plot` drew (lists hold one entry per drawn frame).

    **Fields:**

    - `ax`: the 3-D axes.
    - `frames`: the indices of the saved times drawn, shape `(F,)`.
    - `links`: the finger's link polylines (`Line3D`), one per frame.
    - `tip_surfaces`, `obj_surfaces`: the fingertip and object wireframes, one per frame.
    - `contact_path`: the contact point in the palm frame at every (finite) saved time, a
      `Line3D`.
    - `tip_paths`, `obj_paths`: the contact paths on the fingertip and on the object (the
      curves the contact traces on each body, carried by that body's pose at the frame), one
      `Line3D` each per frame.
    - `legend`: the legend.
    """

    ax: Any
    frames: np.ndarray
    links: list
    tip_surfaces: list
    obj_surfaces: list
    contact_path: Any
    tip_paths: list
    obj_paths: list
    legend: Any


def _roll_arrays(solution):
    """`(ts, theta, tip_uv, obj_uv)` of a `RollSolution`, a mapping or a 4-tuple, as NumPy."""
    names = ("ts", "theta", "tip_uv", "obj_uv")
    if isinstance(solution, dict):
        arrs = [solution[n] for n in names]
    elif all(hasattr(solution, n) for n in names):
        arrs = [getattr(solution, n) for n in names]
    elif isinstance(solution, tuple | list) and len(solution) == 4:
        arrs = list(solution)
    else:
        raise ValueError(
            "`solution` must be a `RollSolution` or (ts, theta, tip_uv, obj_uv), got "
            f"{type(solution).__name__}"
        )
    ts, theta, tip_uv, obj_uv = (np.asarray(a, dtype=float) for a in arrs)
    T = ts.shape[0] if ts.ndim == 1 else -1
    if ts.ndim != 1 or theta.ndim != 2 or theta.shape[0] != T:
        raise ValueError(
            "`solution` must hold one trajectory: ts (T,), theta (T, n), tip_uv and obj_uv "
            f"(T, 2) (index a batched solution first), got ts {ts.shape}, theta {theta.shape}"
        )
    if tip_uv.shape != (T, 2) or obj_uv.shape != (T, 2):
        raise ValueError(
            f"`tip_uv` and `obj_uv` must have shape ({T}, 2), got {tip_uv.shape}, {obj_uv.shape}"
        )
    return ts, theta, tip_uv, obj_uv


def _mapped(R: np.ndarray, p: np.ndarray, xyz) -> list[np.ndarray]:
    """Grid coordinates `[x, y, z]` of a body-frame surface mapped by the pose `(R, p)`."""
    pts = np.einsum("ij,jab->iab", R, np.stack(xyz)) + p[:, None, None]
    return [pts[0], pts[1], pts[2]]


def rolling_scene_plot(
    solution,
    fk: Callable,
    tip: Callable,
    obj: Callable,
    motion: Callable,
    *,
    frames: Sequence[int] | None = None,
    ax=None,
    tip_bounds=None,
    obj_bounds=None,
    resolution: int = 24,
) -> RollingSceneArtists:
    """Draw a rolling finger in the palm frame P: its links, the fingertip and the object at
    chosen saved times, and the contact paths of a `kerrjax.roll` solution.

    At each drawn frame `k` the finger's links are drawn at `theta[k]`, the fingertip surface
    carried by `fk(theta[k])` and the object surface by `motion(ts[k])` (wireframes, earlier
    frames fainter), with the contact paths on both bodies (the curves `tip(tip_uv)` and
    `obj(obj_uv)` over all saved times, carried by that frame's poses). The contact point
    itself, `O_t + T_r tip(tip_uv)` at every saved time, is drawn as one curve in P. Saved
    times with non-finite entries (after a stopping event) are left out.

    **Arguments:**

    - `solution`: a `RollSolution` of one trajectory (index a batched one first), or its
      arrays `(ts (T,), theta (T, n), tip_uv (T, 2), obj_uv (T, 2))` as a tuple or a dict.
    - `fk`, `tip`, `obj`, `motion`: as passed to `kerrjax.roll`. The links are drawn from a
      `DHFinger`'s or `PoEFinger`'s parameters; any other `fk` draws only its fingertip
      origin.
    - `frames`: the indices of the saved times to draw the bodies at; default the first and
      the last finite one.
    - `ax`: a matplotlib 3-D axes to draw into; `None` creates a figure with one (through
      `matplotlib.pyplot`, on the active backend: this function never switches it).
    - `tip_bounds`, `obj_bounds`: the surface parameters to draw, `(lower (2,), upper (2,))`;
      default the surface's `domain`, infinite ends replaced by `∓π` (a cylinder's height or a
      plane: pass them).
    - `resolution`: grid lines of each wireframe along its first parameter (half as many
      along the second).

    **Returns:**

    A `RollingSceneArtists` (`ax`, `frames`, `links`, `tip_surfaces`, `obj_surfaces`,
    `contact_path`, `tip_paths`, `obj_paths`, `legend`).

    **Raises:**

    `ValueError` for arrays of the wrong shapes, no finite saved time, or a frame index out of
    range or at a non-finite saved time; `ImportError` without matplotlib.
    """

    ts, theta, tip_uv, obj_uv = _roll_arrays(solution)
    T = ts.shape[0]
    ok = np.isfinite(theta).all(1) & np.isfinite(tip_uv).all(1) & np.isfinite(obj_uv).all(1)
    ok &= np.isfinite(ts)
    if not ok.any():
        raise ValueError("`solution` has no finite saved time to draw")
    good = np.flatnonzero(ok)
    if frames is None:
        idx = np.unique([good[0], good[-1]])
    else:
        idx = np.asarray(frames, dtype=int).reshape(-1)
        if np.any((idx < -T) | (idx >= T)):
            raise ValueError(f"`frames` must be indices into the {T} saved times, got {idx}")
        idx = idx % T
        if not ok[idx].all():
            raise ValueError(f"`frames` {idx[~ok[idx]]} are saved times with non-finite states")
    if int(resolution) != resolution or resolution < 2:
        raise ValueError(f"`resolution` must be an integer >= 2, got {resolution!r}")

    grids = [
        _surface_uv(s, bd, int(resolution)) for s, bd in ((tip, tip_bounds), (obj, obj_bounds))
    ]

    flat = [np.stack([u.ravel(), v.ravel()], axis=1) for u, v in grids]
    # one program (compiled once per fingers, surfaces, motion and shapes, across calls)
    geometry = _compiled()[1]
    out = geometry(fk, tip, obj, motion, theta[good], ts[good], tip_uv[good], obj_uv[good], *flat)
    tip_o, tip_R, obj_o, obj_R, c_tip, c_obj, g_tip, g_obj = (np.asarray(a, float) for a in out)
    contact = tip_o + np.einsum("gij,gj->gi", tip_R, c_tip)  # (G, 3), palm frame
    tip_grid, obj_grid = (
        [g[:, i].reshape(uv[0].shape) for i in range(3)]
        for g, uv in ((g_tip, grids[0]), (g_obj, grids[1]))
    )

    ax = _new_axes(ax, projection="3d", figsize=(7.5, 6.5))
    where = {int(g): j for j, g in enumerate(good)}
    art = RollingSceneArtists(ax, idx, [], [], [], None, [], [], None)
    extent = [contact]
    n = len(idx)
    for m, k in enumerate(idx):
        j = where[int(k)]
        alpha = 0.25 + 0.75 * (m + 1) / n  # the last frame darkest
        last = m == n - 1
        links = _link_points(fk, theta[k], tip_o[j])
        (line,) = ax.plot(
            *links.T, "o-", color="0.2", lw=2.5, ms=4, alpha=alpha, label="finger" if last else None
        )
        art.links.append(line)
        xyz_t = _mapped(tip_R[j], tip_o[j], tip_grid)
        xyz_o = _mapped(obj_R[j], obj_o[j], obj_grid)
        kw = dict(linewidth=0.4, alpha=0.5 * alpha)
        art.tip_surfaces.append(
            ax.plot_wireframe(*xyz_t, color="tab:blue", label="fingertip" if last else None, **kw)
        )
        art.obj_surfaces.append(
            ax.plot_wireframe(*xyz_o, color="0.5", label="object" if last else None, **kw)
        )
        p_t = tip_o[j] + c_tip @ tip_R[j].T
        p_o = obj_o[j] + c_obj @ obj_R[j].T
        (lt,) = ax.plot(
            *p_t.T, color="tab:cyan", lw=1.5, alpha=alpha, label="path on the tip" if last else None
        )
        (lo,) = ax.plot(
            *p_o.T,
            color="tab:orange",
            lw=1.5,
            alpha=alpha,
            label="path on the object" if last else None,
        )
        art.tip_paths.append(lt)
        art.obj_paths.append(lo)
        extent += [links, p_t, p_o] + [
            np.stack([c.ravel() for c in xyz], 1) for xyz in (xyz_t, xyz_o)
        ]
    (art.contact_path,) = ax.plot(*contact.T, color="tab:red", lw=2, label="contact point")
    _equal_3d(ax, np.concatenate(extent))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    art.legend = ax.legend(fontsize=7, loc="upper left")
    return art


# --- section 3: workspaces ---------------------------------------------------------------------


@dataclasses.dataclass
class PlanarWorkspaceArtists:
    """What `planar_workspace_plot` drew.

    **Fields:**

    - `ax`: the axes.
    - `fills`: the shaded regions inside the extracted boundary, one per polyline.
    - `boundary`: the extracted boundary polylines (`Line2D`), one per `workspace.boundary`.
    - `pieces`: the analytic boundary pieces (`Line2D`), one per `workspace.analytic` entry,
      each labelled with its kind (`"S1"`, `"S2"` or `"S3"`); empty without them.
    - `disks`: the fingertip workspace circles (`Line2D`), one per finger (empty without a
      hand).
    - `legend`: the legend, `None` if nothing was labelled.
    """

    ax: Any
    fills: list
    boundary: list
    pieces: list
    disks: list
    legend: Any


def planar_workspace_plot(
    workspace,
    hand=None,
    *,
    ax=None,
    fill: bool = True,
) -> PlanarWorkspaceArtists:
    """Draw a planar hand workspace (paper section 3, Figs. 7-10): the region W, its extracted
    boundary, the analytic boundary pieces coloured and labelled by kind S1/S2/S3, and the
    fingertip workspace disks.

    **Arguments:**

    - `workspace`: a `PlanarWorkspace` from `kerrjax.planar_workspace` (with `analytic=True`
      for the S1/S2/S3 pieces; without them only the extracted boundary is drawn) or
      `kerrjax.general_planar_workspace`.
    - `hand`: optionally the `PlanarHand`, to draw its fingertip workspace circles (radius
      `r_i` about `O_i`, dotted) and their centers; palm frame, length units.
    - `ax`: a matplotlib axes to draw into; `None` creates a figure with one (through
      `matplotlib.pyplot`, on the active backend: this function never switches it).
    - `fill`: shade the inside of the extracted boundary.

    **Returns:**

    A `PlanarWorkspaceArtists` (`ax`, `fills`, `boundary`, `pieces`, `disks`, `legend`).

    **Raises:**

    `ValueError` if an analytic piece's label is not S1, S2 or S3; `ImportError` without
    matplotlib.
    """
    pieces = list(getattr(workspace, "analytic", None) or [])
    for p in pieces:
        if p.label not in ("S1", "S2", "S3"):
            raise ValueError(f"analytic pieces must be labelled S1, S2 or S3, got {p.label!r}")
    ax = _new_axes(ax, figsize=(6.5, 5.5))
    art = PlanarWorkspaceArtists(ax, [], [], [], [], None)
    extent: list[np.ndarray] = [np.zeros((0, 2))]
    if hand is not None:
        c, r = np.asarray(hand.centers, float), np.asarray(hand.radii, float)
        t = np.linspace(0, 2 * np.pi, 200)
        for i in range(len(r)):
            (disk,) = ax.plot(
                c[i, 0] + r[i] * np.cos(t),
                c[i, 1] + r[i] * np.sin(t),
                ":",
                color="0.55",
                lw=1,
                label="fingertip workspaces" if i == 0 else None,
            )
            art.disks.append(disk)
            ax.plot(*c[i], "k+")
            extent.append(np.asarray(disk.get_xydata(), float))
    for j, b in enumerate(workspace.boundary):
        bb = np.concatenate([b, b[:1]])
        if fill:
            (f,) = ax.fill(bb[:, 0], bb[:, 1], color="0.85", zorder=0)
            art.fills.append(f)
        (line,) = ax.plot(
            bb[:, 0],
            bb[:, 1],
            "k-",
            lw=3,
            alpha=0.35,
            label="extracted boundary" if j == 0 else None,
        )
        art.boundary.append(line)
        extent.append(bb)
    for p in pieces:
        pts = np.asarray(p.points, float)
        (line,) = ax.plot(pts[:, 0], pts[:, 1], "-", color=S_COLORS[p.label], lw=1.4, label=p.label)
        art.pieces.append(line)
        extent.append(pts)
    # one legend entry per kind (every piece carries its label)
    handles: dict = {}
    for h in art.disks[:1] + art.boundary[:1] + art.pieces:
        handles.setdefault(h.get_label(), h)
    order = sorted(handles, key=lambda s: (s.startswith("S"), s))
    if handles:
        art.legend = ax.legend([handles[k] for k in order], order, fontsize=7, loc="lower right")
    pts = np.concatenate(extent)
    if len(pts):
        lo, hi = pts.min(0), pts.max(0)
        pad = 0.05 * max(float(np.max(hi - lo)), 1e-12)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return art


@dataclasses.dataclass
class SpatialWorkspaceArtists:
    """What `spatial_workspace_plot` drew.

    **Fields:**

    - `ax`: the 3-D axes.
    - `mesh`: the workspace mesh, a `Poly3DCollection` of one polygon per mesh face.
    - `labels`: the label of each face, `1..7` for S1..S7, shape `(nf,)`, or `None` (one
      colour).
    - `legend`: the legend (one entry per label present), or `None`.
    """

    ax: Any
    mesh: Any
    labels: np.ndarray | None
    legend: Any


def spatial_workspace_plot(
    workspace,
    hand=None,
    *,
    labels=None,
    ax=None,
    alpha: float = 0.35,
    tol: float = 1e-4,
) -> SpatialWorkspaceArtists:
    """Draw a spatial hand workspace (paper section 3, Figs. 11-13): the boundary mesh of
    `kerrjax.spatial_workspace`, each face coloured by the surface S1–S7 it lies on.

    S1–S3 are the faces where one finger's sphere bounds W, S4–S6 where two do (S4: fingers 2
    and 3, S5: 1 and 3, S6: 1 and 2) and S7 where all three do (`kerrjax.spatial_boundary_labels`).

    **Arguments:**

    - `workspace`: a `SpatialWorkspace` (`verts` `(nv, 3)`, `faces` `(nf, 3)`), length units.
    - `hand`: optionally its three-finger `SpatialHand`: the face labels are then computed
      at the face centroids with `kerrjax.spatial_boundary_labels(..., tol=tol)` (this runs
      the margin optimizer on `nf` points). Ignored when `labels` is given.
    - `labels`: optionally the face labels, integers `1..7`, shape `(nf,)`. Without `labels`
      or a three-finger `hand` the mesh is drawn in one colour.
    - `ax`: a matplotlib 3-D axes to draw into; `None` creates a figure with one (through
      `matplotlib.pyplot`, on the active backend: this function never switches it).
    - `alpha`: the faces' opacity.
    - `tol`: the activity tolerance of `spatial_boundary_labels`.

    **Returns:**

    A `SpatialWorkspaceArtists` (`ax`, `mesh`, `labels`, `legend`).

    **Raises:**

    `ValueError` if `labels` has the wrong shape or a value outside `1..7`; `ImportError`
    without matplotlib.
    """
    verts = np.asarray(workspace.verts, float)
    faces = np.asarray(workspace.faces, int)
    nf = faces.shape[0]
    if labels is None and hand is not None and np.asarray(hand.radii).shape[-1] == 3 and nf:
        from ._workspace import spatial_boundary_labels

        labels, _, _ = spatial_boundary_labels(verts[faces].mean(1), hand, tol=tol)
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != (nf,) or (nf and not np.all((labels >= 1) & (labels <= 7))):
            raise ValueError(
                f"`labels` must hold {nf} integers in 1..7 (one per face), got shape {labels.shape}"
            )
        labels = labels.astype(int)
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    ax = _new_axes(ax, projection="3d", figsize=(7, 6))
    if labels is None:
        colors = [to_rgba("tab:gray")] * nf
    else:
        colors = [to_rgba(S_COLORS[f"S{lbl}"]) for lbl in labels]
    mesh = Poly3DCollection(verts[faces], facecolors=colors, edgecolor="none", alpha=alpha)
    ax.add_collection3d(mesh)
    legend = None
    if labels is not None and nf:
        present = np.unique(labels)
        handles = [
            Patch(color=S_COLORS[f"S{lbl}"], alpha=max(alpha, 0.6), label=f"S{lbl}")
            for lbl in present
        ]
        legend = ax.legend(handles=handles, fontsize=7, loc="upper left")
    if len(verts):
        _equal_3d(ax, verts)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    return SpatialWorkspaceArtists(ax, mesh, labels, legend)
