"""The paper's Fig. 2 grasp as a design case: how far `kerrjax.design_grasp` raises its margin
under the paper's own constraints.

Run: `python experiments/designs/paper_fig2.py [--out DIR]` (about half a minute on 2 cores,
mostly compilation). It prints d* before and after and writes `DIR/paper_fig2_design.png`.

**Reconstructed, not in the paper's text.** The paper gives W, F, μ, μ_t and the torque limits
but no object shape and no hand beyond "fingers constrained to move in the plane of the paper".
Here (as in `kerrjax.paper_example`) the object is the unit sphere through the two contacts
`(0, ∓1, 0)`, and the hand is the reconstructed pair of planar 2R fingers: revolute joints about
`+e_x` through `(0, ∓2, -1)` and `(0, ∓1.5, -0.5)`. The design keeps:

* the task: the paper's F = (0, 1, 1, 0, 0, 0);
* friction: the paper's four planes (eq. 7, μ = 0.25) and torsion (eq. 8, μ_t = 0.5);
* eq. 9's torque limits |τ| <= 5, with 𝒥 recomputed at the moved contacts from the same joints
  (`grasp_quality(..., joints=...)`: the joints stay where the reconstruction puts them, a
  first-order model of the fingers);
* the contacts in the fingers' plane (x = 0): a sphere chart whose equator is the y–z circle,
  latitude held at 0, so each contact moves along that circle;
* the paper's margin (`distance="paper"`) and no crushing limit (f_max = 1000, inactive).
"""

import argparse
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import kerrjax as kj
import kerrjax.plot

jax.config.update("jax_enable_x64", True)

# e_x -> e_z, e_z -> -e_x: the sphere's equator becomes the y–z circle (the fingers' plane)
_M = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def plane_sphere(u):
    """The unit sphere, charted so that latitude 0 is the circle x = 0 (outward normal)."""
    return jnp.asarray(_M) @ kj.Sphere(1.0)(u)


UV_PAPER = np.array([[-np.pi / 2, 0.0], [np.pi / 2, 0.0]])  # contacts (0, -1, 0), (0, 1, 0)
BOUNDS = (np.array([-np.pi, -1e-9]), np.array([np.pi, 1e-9]))


def constraints(ex):
    return dict(
        mu=ex.mu, mu_t=ex.mu_t, f_max=1e3, facets=None, distance="paper", tau_max=ex.tau_max,
        joints=(ex.joint_points, ex.joint_axes),
    )  # fmt: skip


def starts(n: int, seed: int = 0) -> np.ndarray:
    """The paper's contacts and `n - 1` starts spread about them along the circle."""
    rng = np.random.default_rng(seed)
    uv = UV_PAPER[None] + np.zeros((n, 2, 2))
    uv[1:, :, 0] += rng.normal(0.0, 0.5, (n - 1, 2))
    return uv


def run(out: pathlib.Path, n_starts: int = 32, steps: int = 300) -> dict:
    ex = kj.paper_example()
    kw = constraints(ex)
    paper = kj.internal_forces(ex.W, ex.F, ex.A, ex.P)
    P0, R0 = kj.surface_contacts(plane_sphere, UV_PAPER)
    before = kj.grasp_quality(P0, R0, "soft", ex.F[None], **kw)
    t0 = time.perf_counter()
    des = kj.design_grasp(
        plane_sphere, "soft", ex.F[None], n_contacts=2, key=jax.random.key(0),
        uv_init=starts(n_starts), steps=steps, min_separation=0.5, bounds=BOUNDS, **kw,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    after = kj.grasp_quality(des.positions, des.frames, "soft", ex.F[None], **kw)
    print(f"paper's grasp (internal_forces on the paper's W, A, P): d* = {float(paper.d):.4f}")
    print(
        f"the same grasp charted on the sphere (grasp_quality):  d* = {float(before.quality):.4f}"
    )
    print(f"designed ({n_starts} starts x {steps} steps, {wall:.1f} s with compilation):")
    print(f"  d* = {float(after.quality):.4f} ({float(after.quality) / float(paper.d):.2f}x)")
    for i, p in enumerate(np.asarray(des.positions)):
        ang = np.degrees(np.arctan2(p[2], p[1]))
        print(f"  contact {i + 1}: ({p[0]:+.4f}, {p[1]:+.4f}, {p[2]:+.4f}), {ang:+.1f} deg in y-z")
    _figure(out, ex, (P0, R0, before), (des.positions, des.frames, after))
    return dict(paper=float(paper.d), before=float(before.quality), after=float(after.quality))


def _figure(out: pathlib.Path, ex, before, after) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.8))
    for col, (title, (P, R, q)) in enumerate(
        [("the paper's Fig. 2 grasp", before), ("designed", after)]
    ):
        ax = fig.add_subplot(1, 2, col + 1, projection="3d")
        C = q.forces.C[q.worst]
        kerrjax.plot.grasp_plot(P, R, mu=ex.mu, forces=C, model="soft", surface=plane_sphere,
                           ax=ax, facets=None, scale=0.6)  # fmt: skip
        jp = np.asarray(ex.joint_points).reshape(-1, 3)
        ax.scatter(jp[:, 0], jp[:, 1], jp[:, 2], color="k", marker="s", s=18)
        ax.set_title(f"{title}: d* = {float(q.quality):.3f}")
        ax.view_init(elev=0, azim=0)  # look along -x: the fingers' plane
    fig.suptitle("Fig. 2 as a design case (μ = 0.25, μ_t = 0.5, |τ| ≤ 5, F = (0, 1, 1, 0, 0, 0))")
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "paper_fig2_design.png", dpi=110)
    print(f"figure: {out / 'paper_fig2_design.png'}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="kerrjax-out", type=pathlib.Path)
    parser.add_argument("--starts", default=32, type=int)
    parser.add_argument("--steps", default=300, type=int)
    a = parser.parse_args()
    run(a.out, a.starts, a.steps)
