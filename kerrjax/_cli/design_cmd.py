"""`kerrjax design FILE`: contacts on an object surface that best hold a set of task wrenches.

Reads the problem (`design_file`), runs `kerrjax.design_grasp`, prints the design and writes
`design.png` (`kerrjax.plot.grasp_plot`: the object, the contacts, their friction pyramids and
the contact forces of the worst task).
"""

import importlib.metadata
import os
import pathlib
import subprocess
import sys
import time
from typing import Any

import numpy as np

from .._core.progress import ProgressLike
from .._grasp.grasp_file import GraspFileError
from .design_file import DesignSpec, load_design

__all__ = ["run_design"]

_ARTICLE = {"ellipsoid": "an"}

# XLA:CPU's cheapest compile settings, most first (the test suite's, see tests/conftest.py).
_FAST_COMPILE = (
    "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
    " --xla_cpu_use_fusion_emitters=false",
    "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true",
)


def _fast_compile() -> None:
    """For `kerrjax design`, whose time is mostly XLA compilation (the shipped example on a busy
    2-core machine: 23 s instead of 57 s, of which the optimization itself 3 s instead of 2): set
    `XLA_FLAGS` to the cheapest compile settings this jaxlib accepts. Left alone where the user
    set `XLA_FLAGS` (even to ""), where a backend is already running (flags are read when it
    starts), or where an accelerator plugin is installed. XLA aborts on a flag it does not know,
    so each set is first tried in a subprocess."""
    if "XLA_FLAGS" in os.environ:
        return
    try:
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            return
    except (ImportError, AttributeError):  # pragma: no cover - another jax: play safe
        return
    plugins = ("jax-cuda", "jax_cuda", "jax-rocm", "jax_rocm", "libtpu")
    for dist in importlib.metadata.distributions():
        if (dist.metadata["Name"] or "").lower().startswith(plugins):
            return
    for flags in _FAST_COMPILE:
        probe = subprocess.run(
            [sys.executable, "-c", "import jax; jax.jit(lambda x: x + 1)(1.0).block_until_ready()"],
            env={**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"},
            capture_output=True,
        )
        if probe.returncode == 0:
            os.environ["XLA_FLAGS"] = flags
            return


def _build(spec: DesignSpec):
    """The surface, hand, parameter box and initial pose of a spec (`GraspFileError` where the
    spec does not fit the surface)."""
    import jax.numpy as jnp

    import kerrjax as kj

    cls = {
        "sphere": kj.Sphere,
        "ellipsoid": kj.Ellipsoid,
        "superellipsoid": kj.Superellipsoid,
        "cylinder": kj.Cylinder,
        "torus": kj.Torus,
    }[spec.surface_kind]
    surface = cls(**{k: jnp.asarray(v, dtype=float) for k, v in spec.surface_params.items()})
    bounds = None  # design_grasp's own box: the domain (angles free to wrap around)
    if spec.lower is not None or spec.upper is not None:
        lo, hi = _default_box(surface)
        lo = lo if spec.lower is None else spec.lower
        hi = hi if spec.upper is None else spec.upper
        if not np.all(lo < hi):
            raise GraspFileError(
                "object.lower" if spec.lower is not None else "object.upper",
                f"< the upper bound in both entries (box {lo.tolist()} to {hi.tolist()})",
            )
        bounds = (lo, hi)
    hand = pose = None
    if spec.hand_centers is not None:
        hand = kj.SpatialHand(
            jnp.asarray(spec.hand_centers),
            jnp.asarray(spec.hand_radii),
            jnp.zeros((spec.count, 3)),  # not used: the design's contacts take their place
        )
        R = np.eye(3) if spec.rotation is None else spec.rotation
        p = np.zeros(3) if spec.position is None else spec.position
        pose = (jnp.asarray(R), jnp.asarray(p))
    return surface, hand, bounds, pose


def _default_box(surface, margin: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """The surface's domain, shrunk by `margin` at finite ends, with infinite ends at `∓π`
    (the default box of `design_grasp`, for a file that bounds one side only)."""
    lo, hi = (np.asarray(b, dtype=float) for b in surface.domain)
    return (
        np.where(np.isfinite(lo), lo + margin, -np.pi),
        np.where(np.isfinite(hi), hi - margin, np.pi),
    )


def _fmt_vec(a, digits: int = 4) -> str:
    return "[" + " ".join(f"{x:{digits + 4}.{digits}f}" for x in np.asarray(a, float)) + "]"


def _describe(spec: DesignSpec) -> str:
    params = ", ".join(
        f"{k} {np.array2string(np.asarray(v), precision=4)}" for k, v in spec.surface_params.items()
    )
    models = sorted(set(spec.model))
    tasks = f"{len(spec.task_names)} task(s)" if spec.tasks is not None else "force closure"
    return (
        f"{spec.count} {'/'.join(models)} contacts on {_ARTICLE.get(spec.surface_kind, 'a')} "
        f"{spec.surface_kind} ({params}); {tasks}; {spec.starts} starts x {spec.steps} steps"
        + ("; with a hand of fingertip balls" if spec.hand_centers is not None else "")
    )


def run_design(path: str, outdir: str | pathlib.Path, progress: ProgressLike = "auto") -> int:
    """Run `kerrjax design FILE`: print the design and write `outdir / "design.png"`.

    **Arguments:**

    - `path`: the design file (JSON or TOML, the format of `design_file`).
    - `outdir`: the folder for the figure (created, and checked writable, once the file is
        valid and before anything is computed).
    - `progress`: `design_grasp`'s option (`--progress`: "auto", True or False).

    **Returns:**

    The exit status: 0 for a feasible design that holds every task (quality >= 0), 1 for one
    that does not, 2 for a malformed file (one line on stderr naming the key) or an unusable
    `outdir` (one line saying why).
    """
    import jax

    from .main import CommandError, prepare_out, printable

    shown = printable(str(path))
    try:
        spec = load_design(path)  # plain Python: no JAX backend started yet
    except GraspFileError as e:
        print(f"kerrjax design: {shown}: {e}", file=sys.stderr)
        return 2
    try:
        outdir = prepare_out(str(outdir))
    except CommandError as e:
        print(f"kerrjax design: {e}", file=sys.stderr)
        return 2
    _fast_compile()
    try:
        surface, hand, bounds, pose = _build(spec)
    except (GraspFileError, ValueError) as e:
        print(f"kerrjax design: {shown}: {e}", file=sys.stderr)
        return 2
    import kerrjax as kj

    options: dict[str, Any] = dict(
        mu=spec.mu,
        mu_t=spec.mu_t,
        f_max=spec.f_max,
        facets=spec.facets,
        cone=spec.cone,
        distance=spec.distance,
        hand=hand,
    )
    t0 = time.perf_counter()
    try:
        design = kj.design_grasp(
            surface,
            spec.model,
            spec.tasks,
            n_contacts=spec.count,
            key=jax.random.key(spec.seed),
            n_starts=spec.starts,
            steps=spec.steps,
            learning_rate=spec.learning_rate,
            min_separation=spec.min_separation,
            bounds=bounds,
            object_pose=pose,
            optimize_pose=spec.optimize_pose if hand is not None else None,
            penalty=spec.penalty,
            progress=progress,
            **options,
        )
        design = jax.block_until_ready(design)
    except ValueError as e:  # what the library still rejects: before anything is optimized
        print(f"kerrjax design: {shown}: {e}", file=sys.stderr)
        return 2
    runtime = time.perf_counter() - t0
    # the forces of every task at the design (and the hand's reach), for the printout and figure
    q = kj.grasp_quality(
        design.positions, design.frames, spec.model, spec.tasks, object_pose=design.object_pose,
        **options,
    )  # fmt: skip
    names = spec.task_names or ("force closure (F = 0)",)
    worst = int(q.worst)
    quality = float(design.quality)
    feasible = bool(design.feasible)
    print(f"kerrjax design: {_describe(spec)}")
    print(f"best start: index {int(design.start)} of {spec.starts}")
    print(f"quality = {quality:.10g}  ({spec.distance} margin of the worst task: {names[worst]})")
    print(
        "feasible:",
        "yes" if feasible else "no",
        f"(contacts >= {spec.min_separation:g} apart"
        + (", inside the fingertip balls)" if hand is not None else ")"),
    )
    print(f"{'contact':>7s} {'u':>14s} {'v':>14s}  {'position':<27s}  inward normal")
    uv, pos, nrm = np.asarray(design.uv), np.asarray(design.positions), np.asarray(design.frames)
    for i in range(spec.count):
        print(
            f"{i:7d} {uv[i, 0]:14.10f} {uv[i, 1]:14.10f}  {_fmt_vec(pos[i])}  "
            f"{_fmt_vec(nrm[i, :, 2])}"
        )
    if hand is not None:
        R, p = (np.asarray(a) for a in design.object_pose)
        print("object pose in the palm: R =", np.array2string(R, precision=4).replace("\n", ""))
        print("                         p =", _fmt_vec(p))
        print("reach violation per contact:", _fmt_vec(q.reach_violation, 6))
    print(f"{'task':>4s} {'d':>12s}  result  name")
    for j, name in enumerate(names):
        msg = kj.GraspResults[jax.tree.map(lambda a, j=j: a[j], q.result)] or "successful"
        print(f"{j:4d} {float(q.d[j]):12.6f}  {msg}  {name}")
    print(f"runtime: {runtime:.1f} s (design_grasp, compilation included)")
    _figure(outdir, spec, surface, bounds, design, q, hand, names[worst])
    return 0 if feasible and quality >= 0 else 1


def _figure(outdir, spec, surface, bounds, design, q, hand, worst_name) -> None:
    try:
        from matplotlib.figure import Figure
    except ImportError:  # pragma: no cover - depends on the environment
        print("(matplotlib missing: no figure; pip install 'kerrjax[plot]')")
        return
    from ..plot import grasp_plot

    outdir.mkdir(parents=True, exist_ok=True)
    # no pyplot and no backend: a bare Figure renders with Agg when saved
    fig = Figure(figsize=(7.5, 7))
    ax = fig.add_subplot(projection="3d")
    lo, hi = _default_box(surface, margin=0.0)  # the whole object
    if spec.surface_kind == "cylinder":  # its height: the box, and wherever the contacts are
        v = np.asarray(design.uv)[:, 1]
        box = (lo, hi) if bounds is None else bounds
        lo[1], hi[1] = min(box[0][1], v.min()), max(box[1][1], v.max())
    worst = int(q.worst)
    assert q.forces is not None
    artists = grasp_plot(
        design.positions,
        design.frames,
        mu=spec.mu,
        forces=np.asarray(q.forces.C[worst]),
        model=spec.model,
        surface=surface,
        bounds=(lo, hi),
        ax=ax,
        facets=spec.facets if spec.cone == "pyramid" else 24,
    )
    if hand is not None:  # the fingertip balls, seen from the object's frame
        R, p = (np.asarray(a) for a in design.object_pose)
        t, s = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
        ball = np.stack([np.cos(t) * np.sin(s), np.sin(t) * np.sin(s), np.cos(s)])
        box = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()])  # (3, 2)
        for c, r in zip(np.asarray(hand.centers), np.asarray(hand.radii)):
            pts = np.einsum("ji,jab->iab", R, c[:, None, None] + r * ball - p[:, None, None])
            # 3-D axes do not clip: draw the part of each ball inside the box only
            inside = np.all((pts >= box[:, :1, None]) & (pts <= box[:, 1:, None]), axis=0)
            ax.plot_wireframe(*np.where(inside, pts, np.nan), color="tab:green", lw=0.4, alpha=0.4)
        ax.plot([], [], color="tab:green", lw=0.4, label="fingertip workspaces")
    ax.set_title(
        f"kerrjax design: quality {float(design.quality):.4g}\n"
        f"forces of the worst task ({worst_name})",
        fontsize=10,
    )
    assert artists
    ax.legend(fontsize=8, loc="upper left")
    path = outdir / "design.png"
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")
