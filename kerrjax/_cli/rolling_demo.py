"""Demo of paper section 2 (`kerrjax roll`): a 3R finger rolls its spherical tip on an ellipsoid.

The object follows a smooth prescribed motion for 2 s; `kerrjax.roll` integrates eq. 30 for the
joint angles and both contact paths. Prints the residuals of eqs. 23, 24 and 30 and writes
`rolling.png`: the joint angles over time and the contact paths drawn on the fingertip and on the
object (each in its own body frame).
"""

import dataclasses
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from .._core.progress import ProgressLike
from .._core.results import code_of, result_from_code
from .._core.stored import stored_call
from .._rolling import (
    Ellipsoid,
    RollResults,
    RollSolution,
    RollSteps,
    SmoothMotion,
    Sphere,
    finger_3r,
    place_object,
    roll,
)


def _surfaces():
    """The fingertip and the object (made where used: in float64 once the demo chose it)."""
    return Sphere(0.3), Ellipsoid(jnp.array([0.5, 0.4, 0.3]))


def _trajectory(y0: jax.Array) -> dict:
    """The demo's solve from the start `y0` (joint angles, then tip and object parameters), as
    a dict of arrays: the fields of its `RollSolution` (`result` as its int32 code), so that
    the command can store the program (`_core/stored.py`)."""
    fk, (tip, obj) = finger_3r((0.2, 1.0, 0.8)), _surfaces()
    theta0, tip_uv0, obj_uv0 = y0[:3], y0[3:5], y0[5:]
    pose = place_object(fk, tip, obj, theta0, tip_uv0, obj_uv0, spin=0.3)
    motion = SmoothMotion.through(
        pose,
        lin_amp=jnp.array([[0.06, -0.04, 0.05], [0.02, 0.05, -0.03]]),
        lin_freq=jnp.array([1.3, 2.1]),
        lin_phase=jnp.array([0.2, 1.0]),
        ang_amp=jnp.array([[0.6, -0.4, 0.5], [-0.3, 0.4, 0.2]]),
        ang_freq=jnp.array([1.7, 0.9]),
        ang_phase=jnp.array([0.4, 2.0]),
    )
    ts = jnp.linspace(0.0, 2.0, 201)
    sol = roll(fk, tip, obj, motion, y0, ts, steps=RollSteps(rtol=1e-10, atol=1e-12))
    fields = {f.name: getattr(sol, f.name) for f in dataclasses.fields(sol)}
    return {**fields, "result": code_of(sol.result)}


def _solve():
    y0 = jnp.array([0.3, 0.6, 1.2, 0.2, 0.1, 2.5, -0.3])
    out = stored_call("rolling_demo", _trajectory, y0)
    return *_surfaces(), RollSolution(
        **{**out, "result": result_from_code(out["result"], RollResults)}
    )


def demo(outdir: pathlib.Path, save: bool = False, progress: ProgressLike = "auto") -> None:
    """Run the rolling demo, print residuals and write `outdir / "rolling.png"`.

    **Arguments:**

    - `outdir`: folder for the figure (created if missing).
    - `save`: also write the trajectory as `outdir / "rolling_trajectory.npz"`
      (`kerrjax.io.save_trajectory`).
    - `progress`: `--progress`; not used (one trajectory in one compiled program: no host loop
      to report from).
    """
    enabled = jax.config.read("jax_enable_x64")
    jax.config.update("jax_enable_x64", True)  # the demo's own precision; restored below
    try:
        tip, obj, sol = _solve()
        jax.block_until_ready(sol)
        print(
            "Rolling contact (paper section 2): 3R finger, spherical tip r = 0.3 on an "
            "ellipsoid (0.5, 0.4, 0.3), 2 s of smooth object motion, rtol 1e-10"
        )
        print(
            f"  result: {RollResults[sol.result] or 'successful'}; "
            f"steps: {int(sol.stats['num_steps'])}"
        )
        rows = [
            ("max |eq. 23 residual| (contact points)", jnp.max(sol.contact_residual), ".1e"),
            ("max |eq. 24 residual| (normals)", jnp.max(sol.normal_residual), ".1e"),
            ("max |eq. 30 residual| |M θ̇′ − R V_b|", jnp.max(sol.eq30_residual), ".1e"),
            ("min σ_min(M) along the path", jnp.min(sol.sigma_min), ".3f"),
        ]
        for label, value, fmt in rows:
            print(f"  {label:<40s} {float(value):{fmt}}")
        th = np.asarray(sol.theta)
        print(f"  joint angles at t = 2 s: {np.array2string(th[-1], precision=4)} rad")
        tip_pts = np.asarray(jax.vmap(tip)(sol.tip_uv))
        obj_pts = np.asarray(jax.vmap(obj)(sol.obj_uv))
        arc_t = np.sum(np.linalg.norm(np.diff(tip_pts, axis=0), axis=1))
        arc_o = np.sum(np.linalg.norm(np.diff(obj_pts, axis=0), axis=1))
        print(f"  contact path length on tip / object: {arc_t:.4f} / {arc_o:.4f} (equal: rolling)")
        _figure(pathlib.Path(outdir), np.asarray(sol.ts), th, tip, obj, tip_pts, obj_pts)
        if save:
            from ..io import save_trajectory

            path = save_trajectory(pathlib.Path(outdir) / "rolling_trajectory.npz", sol)
            print(f"  saved {path}")
    finally:
        jax.config.update("jax_enable_x64", enabled)


def _surface_mesh(surface, lon=(-np.pi, np.pi), lat=(-np.pi / 2, np.pi / 2), n=40):
    u, v = np.meshgrid(np.linspace(lon[0], lon[1], n), np.linspace(lat[0], lat[1], n // 2))
    pts = np.asarray(jax.vmap(surface)(jnp.stack([u.ravel(), v.ravel()], axis=1)))
    return [pts[:, i].reshape(u.shape) for i in range(3)]


def _figure(outdir, ts, theta, tip, obj, tip_pts, obj_pts):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(13, 4.2))
    ax = fig.add_subplot(1, 3, 1)
    for i in range(theta.shape[1]):
        ax.plot(ts, theta[:, i], label=f"θ{i + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("joint angle [rad]")
    ax.set_title("joint angles (eq. 30)")
    # explicit legend places: loc="best" searches the data and warns when that takes over 1 s
    # (it did on a loaded machine, for the 3-D surface meshes)
    ax.legend(loc="lower left", fontsize=8)
    for k, (surface, pts, title) in enumerate(
        [
            (tip, tip_pts, "contact path on the fingertip (frame T)"),
            (obj, obj_pts, "contact path on the object (frame B)"),
        ]
    ):
        ax3 = fig.add_subplot(1, 3, k + 2, projection="3d")
        x, y, z = _surface_mesh(surface)
        ax3.plot_surface(x, y, z, alpha=0.25, color="0.6", linewidth=0)
        ax3.plot(pts[:, 0], pts[:, 1], pts[:, 2], color="C3", lw=2)
        ax3.scatter(*pts[0], color="C2", s=25, label="start")
        ax3.scatter(*pts[-1], color="C0", s=25, label="end")
        ax3.set_title(title, fontsize=9)
        ax3.set_box_aspect((np.ptp(x), np.ptp(y), np.ptp(z)))
        mid = pts.mean(axis=0)  # look at the path from outside the body
        ax3.view_init(
            elev=np.degrees(np.arcsin(mid[2] / np.linalg.norm(mid))),
            azim=np.degrees(np.arctan2(mid[1], mid[0])),
        )
        ax3.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path = outdir / "rolling.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"  wrote {path}")
