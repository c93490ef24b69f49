"""``kerrjax workspace``: the paper's Fig. 10 gallery (reconstructed), an orientation-workspace map
and a picture of a spatial workspace.

The figures of the paper are missing from the text we have; the gallery reconstructs Fig. 10 from
the classification the text describes (Grashof or not, which link is shortest, inner circles of
S1/S2 or not), one hand per type, each with the analytic S1/S2/S3 drawn over the boundary
extracted by marching squares.
"""

import pathlib
import time

import numpy as np

from .._core.progress import ProgressLike
from .._workspace import PlanarHand, SpatialHand

# (title, centers, radii, contacts, q): one hand per topological type of Fig. 10.
GALLERY = [
    ("double crank", [[0.0, 0], [1, 0]], [2.0, 2.2], [[0.0, 0], [2.5, 0]], None),
    ("crank-rocker", [[0.0, 0], [3, 0]], [1.0, 2.2], [[0.0, 0], [2.5, 0]], None),
    ("double rocker", [[0.0, 0], [3, 0]], [2.0, 2.2], [[0.0, 0], [1, 0]], None),
    ("rocker-crank", [[0.0, 0], [3, 0]], [2.2, 1.0], [[0.0, 0], [2.5, 0]], None),
    ("change point (parallelogram)", [[-1.0, 0], [1, 0]], [1.0, 1.0], [[-1.0, 0], [1, 0]], None),
    ("triple rocker", [[0.0, 0], [3, 0]], [1.2, 1.4], [[0.0, 0], [2.5, 0]], None),
    ("triple rocker, inner circles", [[0.0, 0], [3.5, 0]], [1.0, 1.2], [[0.0, 0], [3, 0]], None),
    (
        "double crank, inner circles (hole)",
        [[-0.4, 0], [0.4, 0]],
        [1.0, 1.0],
        [[-0.5, 0], [0.5, 0]],
        [0.0, 1.5],
    ),
]

_COLORS = {"S1": "tab:blue", "S2": "tab:green", "S3": "tab:red"}

ANG = np.arange(3) * 2 * np.pi / 3


def spatial_hand() -> SpatialHand:
    """The symmetric three-finger hand of the spatial figures."""
    return SpatialHand(
        np.stack([1.5 * np.cos(ANG), 1.5 * np.sin(ANG), 0 * ANG], 1),
        np.array([1.0, 1.0, 1.0]),
        np.stack([np.cos(ANG), np.sin(ANG), 0 * ANG], 1),
    )


def gallery_hand(i: int) -> tuple[str, PlanarHand]:
    """The title and hand of the `i`-th entry of the Fig. 10 gallery."""
    title, c, r, k, q = GALLERY[i]
    return title, PlanarHand(
        np.array(c), np.array(r), np.array(k), None if q is None else np.array(q)
    )


def gallery(outdir: pathlib.Path, resolution: int = 256, save: bool = False) -> list[dict]:
    """Draw the Fig. 10 gallery into `outdir`; one row of results per hand (with `save`, each
    hand's boundary and S1-S3 pieces also as `workspace_fig10_<i>.csv`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._workspace import planar_workspace

    rows = []
    fig, axes = plt.subplots(2, 4, figsize=(16, 8.5))
    for i, ax in enumerate(axes.ravel()):
        title, hand = gallery_hand(i)
        c, r = np.asarray(hand.centers), np.asarray(hand.radii)
        W = planar_workspace(hand, resolution=resolution, analytic=True)
        assert W.grashof is not None and W.analytic is not None  # disk hands have both
        if save:
            from ..io import save_polylines

            save_polylines(outdir / f"workspace_fig10_{i}.csv", W)
        rows.append(
            dict(
                type=title,
                grashof=W.grashof.name(),
                area=W.area,
                perimeter=W.perimeter,
                loops=len(W.boundary),
                labels="".join(sorted({p.label[-1] for p in W.analytic})),
            )
        )
        t = np.linspace(0, 2 * np.pi, 200)
        for i in range(2):
            ax.plot(c[i, 0] + r[i] * np.cos(t), c[i, 1] + r[i] * np.sin(t), ":", c="0.6", lw=1)
            ax.plot(*c[i], "k+")
        for b in W.boundary:
            bb = np.concatenate([b, b[:1]])
            ax.fill(bb[:, 0], bb[:, 1], color="0.85", zorder=0)
            ax.plot(bb[:, 0], bb[:, 1], "k-", lw=3, alpha=0.35)
        seen = set()
        for p in W.analytic:
            ax.plot(
                p.points[:, 0],
                p.points[:, 1],
                "-",
                c=_COLORS[p.label],
                lw=1.2,
                label=None if p.label in seen else p.label,
            )
            seen.add(p.label)
        ax.set_aspect("equal")
        ax.set_title(f"{title}\n{W.grashof.name()}\narea {W.area:.4f}", fontsize=8)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(
        "Workspaces of planar two-finger hands (Kerr & Roth fig. 10, reconstructed): "
        "grey = extracted W, colors = analytic S1/S2/S3 trimmed to the boundary"
    )
    fig.tight_layout()
    fig.savefig(outdir / "workspace_fig10_gallery.png", dpi=110)
    plt.close(fig)
    return rows


def orientation_map(outdir: pathlib.Path) -> dict:
    """Draw the planar and spatial orientation maps into `outdir`; return their summary."""
    import matplotlib

    matplotlib.use("Agg")
    import jax.numpy as jnp
    import matplotlib.pyplot as plt

    from .._workspace import planar_dexterous_workspace, spatial_orientation_range

    title, hand = gallery_hand(2)
    D = planar_dexterous_workspace(hand, min_range=0.0, resolution=200)
    levels = [0.5, 1.0, 2.0, 3.0]
    areas = {
        lv: planar_dexterous_workspace(hand, min_range=lv, resolution=200).area for lv in levels
    }
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(17, 5.2))
    rng = np.where(D.orientation_range > 0, D.orientation_range, np.nan)
    im = a1.imshow(
        np.degrees(rng), origin="lower", extent=(D.x[0], D.x[-1], D.y[0], D.y[-1]), cmap="viridis"
    )
    a1.contour(D.x, D.y, D.orientation_range, levels=levels, colors="w", linewidths=0.8)
    for b in D.boundary:
        a1.plot(*np.concatenate([b, b[:1]]).T, "k-", lw=1)
    fig.colorbar(im, ax=a1, label="feasible object angles [deg] (exact)")
    a1.set_title(
        f"planar {title}: orientation range; white: dexterous W at "
        f"{', '.join(str(x) for x in levels)} rad",
        fontsize=8,
    )
    a1.set_aspect("equal")
    # Spatial: slice z = 0 of the symmetric three-finger hand.
    xs = np.linspace(-0.75, 1.3, 33)
    ys = np.linspace(-0.9, 0.9, 29)
    g = np.stack(np.meshgrid(xs, ys, [0.0], indexing="xy"), -1).reshape(-1, 3)
    frac, mrng, m = (
        np.asarray(a).reshape(len(ys), len(xs))
        for a in spatial_orientation_range(jnp.asarray(g), spatial_hand(), n_angles=60)
    )
    ext = (xs[0], xs[-1], ys[0], ys[-1])
    im2 = a2.imshow(np.where(m >= 0, frac, np.nan), origin="lower", extent=ext, cmap="magma")
    a2.contour(xs, ys, m, levels=[0.0], colors="k")
    fig.colorbar(im2, ax=a2, label="feasible fraction of SO(3)")
    a2.set_title("spatial 3-finger hand, slice z = 0: feasible fraction of SO(3)", fontsize=8)
    im3 = a3.imshow(
        np.where(m >= 0, np.degrees(mrng), np.nan), origin="lower", extent=ext, cmap="cividis"
    )
    a3.contour(xs, ys, m, levels=[0.0], colors="k")
    a3.contour(xs, ys, mrng, levels=[np.radians(20)], colors="w")
    fig.colorbar(im3, ax=a3, label="smallest range about any axis [deg]")
    a3.set_title("spatial: min range about any axis; white: dexterous W (20 deg)", fontsize=8)
    for a in (a2, a3):
        a.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(outdir / "workspace_orientation.png", dpi=110)
    plt.close(fig)
    return dict(
        total_area=D.area,
        dexterous_areas=areas,
        spatial_max_fraction=float(np.max(frac)),
        spatial_max_min_range_deg=float(np.degrees(np.max(mrng))),
    )


def spatial_picture(
    outdir: pathlib.Path,
    resolution: int = 32,
    save: bool = False,
    progress: ProgressLike = "auto",
) -> dict:
    """Draw the spatial workspace with its S1-S7 labels into `outdir`; return its summary (with
    `save`, the labelled mesh also as `workspace_spatial.ply`, where trimesh is installed;
    `progress`: `spatial_workspace`'s option)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .._workspace import spatial_boundary_labels, spatial_workspace

    hand = spatial_hand()
    t0 = time.perf_counter()
    W = spatial_workspace(hand, resolution=resolution, progress=progress)
    dt = time.perf_counter() - t0
    labels, _, _ = spatial_boundary_labels(W.verts[W.faces].mean(1), hand, tol=1e-4)
    if save:
        _save_mesh(outdir / "workspace_spatial.ply", W, labels)
    cmap = plt.get_cmap("tab10")
    colors = [cmap(int(lbl) - 1) for lbl in labels]
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    tris = W.verts[W.faces]
    ax.add_collection3d(Poly3DCollection(tris, facecolors=colors, edgecolor="none", alpha=0.35))
    # S7 from the Fig. 13 mechanism (independent of the optimizer): black where it touches the
    # boundary of W (margin 0), grey where it runs inside W.
    from .._workspace import s7_surface, spatial_workspace_margin

    s7 = s7_surface(hand, n_rotations=2048)["points"]
    m7 = np.asarray(spatial_workspace_margin(s7, hand))
    touch = np.abs(m7) < 1e-9
    ax.scatter(*s7[~touch].T, s=1, c="0.6", depthshade=False)
    ax.scatter(*s7[touch].T, s=6, c="k", depthshade=False)
    lo, hi = W.verts.min(0), W.verts.max(0)
    mid, half = 0.5 * (lo + hi), 0.5 * np.max(hi - lo)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_title(
        f"spatial 3-finger workspace, volume {W.volume:.4f}\n"
        "color: S1..S7 from the active contacts at the optimal rotation\n"
        "dots: S7 from the Fig. 13 mechanism (black: on the boundary, grey: inside)",
        fontsize=8,
    )
    counts = np.bincount(labels, minlength=8)[1:]
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.bar([f"S{i}" for i in range(1, 8)], counts, color=[cmap(i) for i in range(7)])
    ax2.set_ylabel("boundary triangles")
    ax2.set_title(
        "S1-S3: one contact on its sphere; S4-S6: two (revolved coupler curves); S7: all three",
        fontsize=8,
    )
    fig.tight_layout()
    fig.savefig(outdir / "workspace_spatial.png", dpi=110)
    plt.close(fig)
    return dict(
        volume=W.volume,
        seconds=dt,
        resolution=resolution,
        s7_points=len(s7),
        s7_touching=int(touch.sum()),
        faces_per_surface={f"S{i + 1}": int(n) for i, n in enumerate(counts)},
    )


def non_circular(outdir: pathlib.Path) -> dict:
    """A hand of two planar 2R fingers with joint limits (item 7), and the circular check."""
    import matplotlib

    matplotlib.use("Agg")
    import jax
    import jax.numpy as jnp
    import matplotlib.pyplot as plt

    from .._workspace import (
        disk_margin,
        general_planar_workspace,
        planar_workspace,
        two_link_finger,
    )

    lim = [
        (np.array([-0.3, 1.8]), np.array([0.2, 2.2])),
        (np.array([1.3, 3.4]), np.array([-2.2, -0.2])),
    ]
    bases = [np.array([0.0, 0.0]), np.array([2.5, 0.0])]
    fingers = [
        two_link_finger(b, np.array([1.2, 0.9]), *lm) for b, lm in zip(bases, lim, strict=True)
    ]
    contacts = np.array([[0.0, 0.0], [0.8, 0.0]])
    box = (np.array([-1.0, -1.0]), np.array([3.5, 3.0]))
    H = general_planar_workspace(
        [f[0] for f in fingers], contacts, box=box, resolution=120, n_angles=240
    )
    # The circular case through the general route against the exact section-1 answer.
    _, hand = gallery_hand(2)
    c, r = hand.centers, hand.radii
    exact = planar_workspace(hand, resolution=256).area
    gen = general_planar_workspace(
        [disk_margin(c[0], r[0]), disk_margin(c[1], r[1])],
        hand.contacts,
        box=(np.array([-2.5, -3.0]), np.array([5.5, 3.0])),
        resolution=120,
        n_angles=240,
    ).area
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    rng = np.random.default_rng(0)
    for (_m, fk), (l1, l2), col in zip(fingers, lim, ("tab:blue", "tab:green"), strict=True):
        th = np.stack([rng.uniform(l1[0], l1[1], 4000), rng.uniform(min(l2), max(l2), 4000)], -1)
        pts = np.asarray(jax.vmap(fk)(jnp.asarray(th)))
        ax.plot(pts[:, 0], pts[:, 1], ".", ms=1, c=col, alpha=0.3)
    for b in H.boundary:
        bb = np.concatenate([b, b[:1]])
        ax.fill(bb[:, 0], bb[:, 1], color="0.6", alpha=0.6)
        ax.plot(bb[:, 0], bb[:, 1], "k-", lw=1)
    ax.set_aspect("equal")
    ax.set_title(
        f"two 2R fingers with joint limits (dots: sampled fingertip reach)\n"
        f"total workspace of q (grey), area {H.area:.4f}",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(outdir / "workspace_two_link_hand.png", dpi=110)
    plt.close(fig)
    return dict(area=H.area, circular_general=gen, circular_exact=exact)


def _save_mesh(path: pathlib.Path, W, labels) -> None:
    from ..io import save_mesh

    try:
        save_mesh(path, W, labels=np.asarray(labels))
    except ImportError:  # the mesh formats need the io extra; the CSV files do not
        print(f"(trimesh missing: {path.name} not written; pip install 'kerrjax[io]')")


def demo(outdir: pathlib.Path, save: bool = False, progress: ProgressLike = "auto") -> None:
    """Print the workspace results and write the section-3 figures into ``outdir``:
    ``workspace_fig10_gallery.png``, ``workspace_orientation.png``, ``workspace_spatial.png``
    and ``workspace_two_link_hand.png``; with ``save`` also the data: each gallery hand's
    boundary (``workspace_fig10_<i>.csv``) and the labelled spatial mesh
    (``workspace_spatial.ply``). ``progress``: the spatial workspace's bar (``--progress``)."""
    outdir = pathlib.Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    print("Section 3: hand workspaces")
    print(f"{'type':36s} {'four-bar':50s} {'area':>8s} {'perim':>8s} loops  S-labels")
    for row in gallery(outdir, save=save):
        print(
            f"{row['type']:36s} {row['grashof']:50s} {row['area']:8.4f} "
            f"{row['perimeter']:8.4f} {row['loops']:5d}  {row['labels']}"
        )
    o = orientation_map(outdir)
    print(
        f"orientation: total area {o['total_area']:.4f}; dexterous areas "
        + ", ".join(f">= {k} rad: {v:.4f}" for k, v in o["dexterous_areas"].items())
    )
    print(
        f"spatial slice: max feasible SO(3) fraction {o['spatial_max_fraction']:.4f}, "
        f"max min-range {o['spatial_max_min_range_deg']:.1f} deg"
    )
    nc = non_circular(outdir)
    print(
        f"two 2R fingers with joint limits: workspace area {nc['area']:.4f}; circular hand via "
        f"the general (sampled-angle) route {nc['circular_general']:.4f} vs exact "
        f"{nc['circular_exact']:.4f}"
    )
    s = spatial_picture(outdir, save=save, progress=progress)
    print(
        f"spatial workspace ({s['resolution']}^3 grid): volume {s['volume']:.4f} in "
        f"{s['seconds']:.1f} s; boundary triangles per surface {s['faces_per_surface']}"
    )
    print(f"figures written to {outdir} in {time.perf_counter() - t0:.1f} s")
