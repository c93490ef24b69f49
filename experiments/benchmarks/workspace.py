"""Benchmark for paper section 3 (issue 4): planar workspace area and membership throughput,
spatial workspace volume. One run prints kerrjax and its peers side by side with ratios.

    /work/venv/bin/python experiments/benchmarks/workspace.py [--quick]

(a) planar: kerrjax grid + marching squares area against an exact row-integration reference
    (bisection on the closed-form margin, 16000 rows), beside Monte Carlo sampling of 10^6
    configurations + a shapely concave hull (numpy only, independent of kerrjax); and membership
    tests per second, kerrjax (jit) against a numpy implementation of the same arc test.
(b) spatial: volume at 64^3 against 128^3 (cells along the longest side), with wall time; the
    smoothed volume against the temperature and the grid.
(c) --big N: one spatial workspace on a grid of at least N points (default 10^7) through the
    chunked path, with wall time and peak memory (ru_maxrss). Run alone: it takes minutes.
Timings are wall clock after a warm-up run (compilation excluded, reported separately).
"""

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import kerrjax as kj  # noqa: E402
from kerrjax._workspace.planar import reference_area  # noqa: E402

# Planar hand: Grashof double rocker (its boundary has S1, S2 and S3 pieces and four corners).
CENTERS = np.array([[0.0, 0.0], [3.0, 0.0]])
RADII = np.array([2.0, 2.2])
CONTACTS = np.array([[0.0, 0.0], [1.0, 0.0]])
HAND = kj.PlanarHand(CENTERS, RADII, CONTACTS)


def spatial_hand():
    """The symmetric three-finger hand of (b) and (c)."""
    ang = np.arange(3) * 2 * np.pi / 3
    return kj.SpatialHand(
        np.stack([1.5 * np.cos(ang), 1.5 * np.sin(ang), 0 * ang], 1),
        np.ones(3),
        np.stack([np.cos(ang), np.sin(ang), 0 * ang], 1),
    )


def timed(fn, *a, repeat=3, **kw):
    t0 = time.perf_counter()
    out = fn(*a, **kw)
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*a, **kw)
        best = min(best, time.perf_counter() - t0)
    return out, best, first


def numpy_member(points, centers, radii, contacts):
    """The arc-overlap test in numpy (the peer)."""
    u = contacts - contacts.mean(0)
    w = centers[None] - points[:, None, :]  # (n, 2, 2)
    a = radii**2 - np.sum(u * u, -1) - np.sum(w * w, -1)
    # z = 2 conj(w) u
    zr = 2 * (w[..., 0] * u[:, 0] + w[..., 1] * u[:, 1])
    zi = 2 * (w[..., 0] * u[:, 1] - w[..., 1] * u[:, 0])
    nz = np.hypot(zr, zi)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(nz > 0, -a / nz, np.where(a >= 0, -2.0, 2.0))
    half = np.arccos(np.clip(kappa, -1, 1))
    center = np.arctan2(-zi, zr)
    delta = np.abs(np.angle(np.exp(1j * (center[:, 0] - center[:, 1]))))
    return (kappa[:, 0] <= 1) & (kappa[:, 1] <= 1) & (delta <= half[:, 0] + half[:, 1])


def monte_carlo_area(n, seed=0, ratio=0.02):
    """Peer: sample n configurations (contact 1 uniform in its disk, object angle uniform), keep
    those with contact 2 in its disk, and take the area of a shapely concave hull of q."""
    import shapely

    rng = np.random.default_rng(seed)
    u = CONTACTS - CONTACTS.mean(0)
    rad = RADII[0] * np.sqrt(rng.uniform(size=n))
    ang = rng.uniform(0, 2 * np.pi, n)
    c1 = CENTERS[0] + rad[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    phi = rng.uniform(0, 2 * np.pi, n)
    c, s = np.cos(phi), np.sin(phi)
    q = c1 - np.stack([c * u[0, 0] - s * u[0, 1], s * u[0, 0] + c * u[0, 1]], 1)
    c2 = q + np.stack([c * u[1, 0] - s * u[1, 1], s * u[1, 0] + c * u[1, 1]], 1)
    ok = np.linalg.norm(c2 - CENTERS[1], axis=1) <= RADII[1]
    hull = shapely.concave_hull(shapely.MultiPoint(q[ok]), ratio=ratio)
    return hull.area, int(ok.sum())


def planar(quick):
    print("(a) planar workspace area, double-rocker hand (machine: 2-core x86_64 CPU, shared)")
    t0 = time.perf_counter()
    n_rows = 8000 if quick else 64000
    ref = reference_area(HAND, n_rows=n_rows, n_cols=2000)
    t_ref = time.perf_counter() - t0
    ref2 = reference_area(HAND, n_rows=n_rows // 4, n_cols=2000)
    # Midpoint rule with square-root end behavior: error ~ rows^-1.5, so a quarter of the rows
    # is ~8x worse; (ref - ref2) / 7 estimates the reference's own error.
    print(
        f"    exact reference area {ref:.10f} ({n_rows} rows, {t_ref:.1f} s); estimated "
        f"reference error {abs(ref - ref2) / 7 / ref:.1e} (relative)"
    )
    rows = []
    for res in (128, 256, 384, 512, 768, 1024):
        W, t, first = timed(kj.planar_workspace, HAND, resolution=res, repeat=1 if quick else 3)
        rows.append((res, W.area, abs(W.area - ref) / ref, t, first))
    print(f"    {'method':34s} {'area':>14s} {'rel. error':>11s} {'time [s]':>9s}")
    for res, a, e, t, first in rows:
        print(
            f"    {'kerrjax grid ' + str(res) + '^2 + contour':34s} {a:14.10f} {e:11.2e} "
            f"{t:9.3f}   (first call {first:.2f} s)"
        )
    n_mc = 200_000 if quick else 1_000_000
    mc = []
    for ratio in (0.1, 0.2, 0.4):
        t0 = time.perf_counter()
        a_mc, kept = monte_carlo_area(n_mc, ratio=ratio)
        t = time.perf_counter() - t0
        mc.append((abs(a_mc - ref) / ref, t))
        print(
            f"    {f'MC {n_mc} configs + concave hull {ratio}':34s} {a_mc:14.10f} "
            f"{mc[-1][0]:11.2e} {t:9.3f}   ({kept} accepted)"
        )
    e_mc, t_mc = min(mc)
    within = [r for r in rows if r[3] <= 1.0]
    best = min(within, key=lambda r: r[2]) if within else rows[0]
    print(
        f"    best kerrjax within 1 s: {best[0]}^2, error {best[2]:.2e} in {best[3]:.3f} s "
        f"(target <= 1e-4 in <= 1 s)"
    )
    eq = [r for r in rows if r[3] <= t_mc]
    if eq:
        r = min(eq, key=lambda r: r[2])
        print(
            f"    at equal time (<= {t_mc:.2f} s): kerrjax error {r[2]:.2e} vs best Monte "
            f"Carlo {e_mc:.2e}: {e_mc / r[2]:.0f}x smaller (target >= 100x)"
        )
    # Membership throughput.
    n = 1_000_000 if quick else 4_000_000
    pts = np.random.default_rng(0).uniform([-2.5, -2.5], [5.5, 2.5], (n, 2))
    member = jax.jit(kj.planar_workspace_member)
    dpts = jax.device_put(pts)
    _, t_kj, _ = timed(lambda: member(dpts, HAND).block_until_ready())
    _, t_np, _ = timed(numpy_member, pts, CENTERS, RADII, CONTACTS)
    agree = np.mean(np.asarray(member(pts, HAND)) == numpy_member(pts, CENTERS, RADII, CONTACTS))
    print(
        f"    membership ({n} points, float64): kerrjax {n / t_kj / 1e6:.1f} M points/s, numpy "
        f"{n / t_np / 1e6:.1f} M points/s: {t_np / t_kj:.1f}x (target >= 10x); answers agree "
        f"on {agree:.6%}"
    )


def spatial(quick):
    print("(b) spatial workspace volume, symmetric three-finger hand")
    hand = spatial_hand()
    res_list = (32, 64) if quick else (64, 128)
    out = []
    for res in res_list:
        t0 = time.perf_counter()
        W = kj.spatial_workspace(hand, resolution=res, chunk=65536)
        out.append((res, W.volume, time.perf_counter() - t0, W.n_exact, W.margin.size))
    for res, v, t, ne, nt in out:
        print(
            f"    kerrjax {res}^3: volume {v:.6f} in {t:6.1f} s ({ne} of {nt} grid points "
            f"optimized over SO(3))"
        )
    (r0, v0, t0_, _, _), (r1, v1, t1_, _, _) = out
    print(
        f"    {r0}^3 vs {r1}^3: relative difference {abs(v0 - v1) / v1:.2%} "
        f"(target 1 %); total {t0_ + t1_:.1f} s (target <= 60 s)"
    )


def smoothed(quick):
    print(
        "(b') smoothed spatial volume sum sigmoid(M / tau) h^3 (same hand) against the 128^3 mesh"
    )
    hand = spatial_hand()
    ref = kj.spatial_workspace(hand, resolution=64 if quick else 128, chunk=65536).volume
    print(f"    reference (mesh) volume {ref:.6f}")
    cols = ("tau = h", "h/2", "h/4", "h/8", "voxels")
    print(f"    {'grid':>6s} " + " ".join(f"{c:>10s}" for c in cols) + "  (relative error)")
    for res in (16, 32) if quick else (16, 32, 48):
        W = kj.spatial_workspace(hand, resolution=res, chunk=65536)
        x, y, z = (jax.numpy.asarray(a) for a in (W.x, W.y, W.z))
        h = float(W.x[1] - W.x[0])
        f = jax.jit(
            lambda tau, x=x, y=y, z=z: kj.spatial_workspace_volume_smooth(
                hand, x=x, y=y, z=z, temperature=tau
            )
        )
        vals = [float(f(h / k)) for k in (1, 2, 4, 8)] + [float(W.member.sum() * h**3)]
        print(f"    {res:>4d}^3 " + " ".join(f"{v / ref - 1:10.2e}" for v in vals))


def big(n_points):
    import resource

    hand = spatial_hand()
    # The grid box is about 0.65 x 0.55 x 1 of the longest side: pick the resolution from it.
    W0 = kj.spatial_workspace(hand, resolution=32, chunk=65536)
    shape = np.array(W0.margin.shape) - 4
    res = 32
    while np.prod(shape / 32 * res + 5) < n_points:
        res += 4
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    W = kj.spatial_workspace(hand, resolution=res, chunk=65536)
    t = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"(c) spatial workspace at resolution {res}: grid {W.margin.shape} = {W.margin.size:,} "
        f"points, {W.n_exact:,} optimized over SO(3) (the rest are > 2 sqrt(3) h outside by "
        f"the shell bound), volume {W.volume:.6f}, {len(W.faces):,} triangles"
    )
    print(
        f"    wall {t:.1f} s ({W.n_exact / t:,.0f} optimized points/s incl. shell bound and "
        f"marching cubes); peak RSS {rss:.0f} MiB (before the call {rss0:.0f} MiB)"
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--big",
        type=float,
        default=None,
        metavar="N",
        help="only run (c): one spatial workspace with at least N grid points",
    )
    args = ap.parse_args()
    if args.big is not None:
        big(int(args.big))
    else:
        planar(args.quick)
        spatial(args.quick)
        smoothed(args.quick)
