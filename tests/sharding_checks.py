"""Sharded batches against one device, run in a subprocess with several host CPU devices.

`python tests/sharding_checks.py SECTION` (SECTION: grasp, rolling or workspace) sets
`XLA_FLAGS=--xla_force_host_platform_device_count=4` before JAX starts, runs each batched entry
point of that section on one device and sharded over a 1-D mesh of the 4 devices, and prints
one JSON line per check: the largest difference from the one-device answer, the output's
`PartitionSpec`, and the collectives in the compiled program (a gather would show there).
`tests/test_sharding.py` runs it and asserts on the lines. Two ways of sharding are checked:

- `explicit`: `jax.jit(batched_fn)` on inputs put on an explicit-axis mesh (`jax.make_mesh`'s
  default), the plain JAX pattern;
- `helper`: `kj.sharded(batched_fn, mesh)` on an auto-axis mesh, the documented helper.
"""

import functools
import json
import os
import sys

os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import AxisType, NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

import kerrjax as kj  # noqa: E402
from kerrjax._core.compile import fast_jit  # noqa: E402

COLLECTIVES = ("all-gather", "all-reduce", "all-to-all", "collective-permute", "reduce-scatter")
EXPLICIT = jax.make_mesh((4,), ("batch",), axis_types=(AxisType.Explicit,))
AUTO = jax.make_mesh((4,), ("b",), axis_types=(AxisType.Auto,))


def _diff(a, b) -> float:
    """Largest difference over every array leaf (NaN where both are NaN counts as equal); inf
    where the trees or shapes differ (the leaf is printed to stderr)."""
    la = dict(jax.tree_util.tree_leaves_with_path(a))
    lb = dict(jax.tree_util.tree_leaves_with_path(b))
    if la.keys() != lb.keys():
        print("leaves differ:", la.keys() ^ lb.keys(), file=sys.stderr)
        return float("inf")
    worst = 0.0
    for path, x in la.items():
        x, y = np.asarray(x), np.asarray(lb[path])
        if x.shape != y.shape:
            print("shapes differ:", jax.tree_util.keystr(path), x.shape, y.shape, file=sys.stderr)
            return float("inf")
        if x.dtype == bool or np.issubdtype(x.dtype, np.integer):
            worst = max(worst, float(np.any(x != y)) * np.inf)
            continue
        same = (x == y) | (np.isnan(x) & np.isnan(y))
        d = np.where(same, 0.0, np.abs(x - y))
        worst = max(worst, float(np.max(d, initial=0.0)))
    return worst


def _specs(out) -> list:
    leaves = jax.tree_util.tree_leaves_with_path(out)
    for path, x in leaves:
        if isinstance(x, jax.Array) and x.size and x.sharding.spec == P():
            print("replicated:", jax.tree_util.keystr(path), x.shape, file=sys.stderr)
    # (an empty leaf has no layout)
    return sorted({str(x.sharding.spec) for _, x in leaves if isinstance(x, jax.Array) and x.size})


def _collectives(jitted, *args) -> list:
    text = jitted.lower(*args).compile().as_text()
    return [c for c in COLLECTIVES if c in text]


def _quarters(fn, args, in_axes, jit=jax.jit):
    """`fn` on one device, run on each quarter of the batch (the elements each of the 4 devices
    gets) and concatenated; compiled by `jit` (kerrjax's `fast_jit` for what `kj.sharded`
    runs, which compiles with kerrjax's options)."""

    def quarter(v, k):
        q = v.shape[0] // 4
        return v[k * q : (k + 1) * q]

    parts = []
    for k in range(4):
        part = [
            jax.tree.map(functools.partial(quarter, k=k), a) if ax == 0 else a
            for a, ax in zip(args, in_axes)
        ]
        parts.append(jit(fn)(*part))
    return jax.tree.map(lambda *v: np.concatenate(v) if np.ndim(v[0]) else v[0], *parts)


def check(name, fn, args, in_axes=None, explicit_ok=True, helper=True, ref=None, local=None):
    """One entry point, batched over the leading axis of the `in_axes`-0 arguments, against its
    one-device answer `ref` (computed if not given). With `explicit_ok=False` the explicit-mesh
    pattern is expected to raise kerrjax's `ValueError`; `helper=False` skips `kj.sharded`.
    `local=True` (or a precomputed answer) also compares with one device run on each device's
    quarter of the batch (`diff_local`): for an ODE whose rounding depends on the batch width."""
    in_axes = (0,) * len(args) if in_axes is None else in_axes
    if ref is None:
        ref = jax.block_until_ready(jax.jit(fn)(*args))
    if local is True:
        local = _quarters(fn, args, in_axes)

    def record(mode, out, local=local):
        rec = {"name": name, "mode": mode, "diff": _diff(out, ref), "specs": _specs(out)}
        if local is not None:
            rec["diff_local"] = _diff(out, local)
        return rec

    sh = NamedSharding(EXPLICIT, P("batch"))
    placed = [
        jax.tree.map(lambda v: jax.device_put(v, sh) if eqx.is_array(v) else v, a) if ax == 0 else a
        for a, ax in zip(args, in_axes)
    ]
    dyn, static = eqx.partition(placed, eqx.is_array)
    explicit = jax.jit(lambda dyn: fn(*eqx.combine(dyn, static)))
    if explicit_ok:
        out = explicit(dyn)
        rec = record("explicit", out)
        rec["collectives"] = _collectives(explicit, dyn)
    else:
        try:
            explicit(dyn)
            rec = {"name": name, "mode": "explicit_error", "error": None}
        except ValueError as e:
            rec = {"name": name, "mode": "explicit_error", "error": str(e).splitlines()[0]}
    print(json.dumps(rec), flush=True)
    if helper:
        out = kj.sharded(fn, AUTO, in_axes=tuple(in_axes))(*args)
        # (against the quarters compiled as kj.sharded compiles them: with kerrjax's options)
        fast = None if local is None else _quarters(fn, args, in_axes, fast_jit)
        rec = record("helper", out, fast)
        print(json.dumps(rec), flush=True)
    return ref, local


def grasp():
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "experiments", "benchmarks"))
    from grasp_lp import make_grasp

    n = 64
    W, F, A, Pm = jax.jit(jax.vmap(make_grasp))(jax.random.split(jax.random.PRNGKey(0), n))
    check("internal_forces", jax.vmap(kj.internal_forces), (W, F, A, Pm))
    check(
        "internal_forces_ipm",
        jax.vmap(lambda *a: kj.internal_forces(*a, method="ipm")),
        (W, F, A, Pm),
    )
    check("null_space", jax.vmap(kj.null_space), (W,))
    rng = np.random.default_rng(0)
    # bounded, feasible LPs: random rows G x >= h through a strictly feasible x0, and a box
    # |x_j| <= 2 about it
    c = rng.normal(size=(n, 5))
    x0 = rng.uniform(-0.5, 0.5, size=(n, 5))
    Gr = rng.normal(size=(n, 12, 5))
    hr = np.einsum("bij,bj->bi", Gr, x0) - rng.uniform(0.1, 1.0, size=(n, 12))
    box = np.concatenate([np.eye(5), -np.eye(5)])
    G = np.concatenate([Gr, np.broadcast_to(box, (n, 10, 5))], 1)
    h = np.concatenate([hr, np.full((n, 10), -2.0)], 1)
    # (an interior-point path: its rounding, and so its last digits, depend on the batch width
    # since the equilibration; compared exactly with each device's quarter run alone)
    check("solve_lp", jax.vmap(lambda c, G, h: kj.solve_lp(c, G, h)), (c, G, h), local=True)
    try:  # a batch that does not split evenly over the 4 devices
        kj.sharded(jax.vmap(kj.internal_forces), AUTO)(W[:6], F[:6], A[:6], Pm[:6])
        error = None
    except ValueError as e:
        error = str(e)
    print(json.dumps({"name": "uneven_batch", "mode": "error", "error": error}), flush=True)


def rolling():
    fk = kj.finger_3r((0.2, 1.0, 0.8))
    tip, obj = kj.Sphere(0.3), kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))
    th0, ut0, ub0 = jnp.array([0.3, 0.6, 1.2]), jnp.array([0.2, 0.1]), jnp.array([2.5, -0.3])
    pose0 = kj.place_object(fk, tip, obj, th0, ut0, ub0)
    B = 8
    amps = jnp.linspace(0.1, 0.4, B)[:, None, None] * jnp.array([[[1.0, -0.6, 0.8]]])
    motions = jax.vmap(
        lambda a: kj.SmoothMotion.through(
            pose0, ang_amp=a, ang_freq=jnp.array([1.7]), ang_phase=jnp.array([0.4])
        )
    )(amps)
    y0 = jnp.broadcast_to(jnp.concatenate([th0, ut0, ub0]), (B, 7))
    ts = jnp.linspace(0.0, 0.4, 5)
    steps = kj.RollSteps(rtol=1e-8, atol=1e-10)
    compaction = kj.Compaction(fractions=(0.5,), min_width=1, min_batch=2)
    roll = jax.vmap(
        lambda m, y: kj.roll(fk, tip, obj, m, y, ts, steps=steps, compaction=compaction)
    )
    # (diffrax cannot trace a vmapped solve whose batch is sharded on explicit mesh axes: roll
    # says so and names kj.sharded / roll_batch, which both work)
    # (diffrax's steps round differently at different batch widths, and the integration
    # amplifies that to ~1e-11 here: the sharded answer is also compared with one device run on
    # each device's quarter, the same program it runs)
    ref, local = check("roll", roll, (motions, y0), explicit_ok=False, local=True)
    batch = lambda m, y: kj.roll_batch(  # noqa: E731
        fk, tip, obj, m, y, ts, in_axes=(None, None, None, 0), steps=steps, compaction=compaction
    )
    # (the same steps as roll's batching rule, so roll's answer is the reference; the helper
    # wraps roll_batch exactly as it wraps roll, so it is not compiled again)
    check("roll_batch", batch, (motions, y0), helper=False, ref=ref, local=local)


def workspace():
    B = 8
    planar = kj.PlanarHand(
        centers=np.array([[0.0, 0], [3, 0]]),
        radii=np.array([2.0, 2.2]),
        contacts=np.array([[0.0, 0], [1, 0]]),
    )
    pts = np.random.default_rng(1).uniform(-1, 4, size=(64, 2))
    check("planar_margin_points", lambda p: kj.planar_workspace_margin(p, planar), (pts,))
    hands = jax.vmap(lambda s: kj.PlanarHand(planar.centers, s * planar.radii, planar.contacts))(
        jnp.linspace(0.8, 1.2, B)
    )
    check(
        "planar_margin_hands",
        jax.vmap(lambda h: kj.planar_workspace_margin(jnp.asarray(pts[:4]), h)),
        (hands,),
    )
    # gradients through the helper: per device, then summed over the batch
    loss = lambda p: jnp.sum(kj.planar_workspace_margin(p, planar) ** 2)  # noqa: E731
    g_one = jax.grad(loss)(jnp.asarray(pts))
    g_sharded = jax.grad(
        lambda p: jnp.sum(kj.sharded(lambda q: kj.planar_workspace_margin(q, planar) ** 2, AUTO)(p))
    )(jnp.asarray(pts))
    rec = {"name": "planar_margin_grad", "mode": "grad", "diff": _diff(g_sharded, g_one)}
    print(json.dumps(rec), flush=True)
    x, y = np.linspace(-2, 5, 24), np.linspace(-3, 3, 20)
    check(
        "planar_area_smooth",
        jax.vmap(lambda h: kj.planar_workspace_area_smooth(h, x=x, y=y)),
        (hands,),
    )
    a = 2 * np.pi * np.arange(3) / 3
    ring = np.stack([np.cos(a), np.sin(a), 0 * a], 1)
    spatial = kj.SpatialHand(1.5 * ring, np.ones(3), ring)
    opt = kj.MarginOptimizer(n_seeds=16, n_starts=2)
    pts3 = np.random.default_rng(2).uniform(-0.8, 0.8, size=(32, 3))
    check(
        "spatial_margin_points",
        lambda p: kj.spatial_workspace_margin(p, spatial, optimizer=opt),
        (pts3,),
    )
    shands = jax.vmap(lambda s: kj.SpatialHand(spatial.centers, s * spatial.radii, ring))(
        jnp.linspace(0.9, 1.1, B)
    )
    g = np.linspace(-1.0, 1.0, 4)
    check(
        "spatial_volume_smooth",
        jax.vmap(lambda h: kj.spatial_workspace_volume_smooth(h, x=g, y=g, z=g, optimizer=opt)),
        (shands,),
    )
    one = kj.spatial_workspace(spatial, resolution=12, optimizer=opt, mesh=None)
    devs = jax.make_mesh((4,), ("batch",), axis_types=(AxisType.Explicit,))
    four = kj.spatial_workspace(spatial, resolution=12, optimizer=opt, mesh=devs)
    rec = {
        "name": "spatial_workspace",
        "mode": "grid",
        "diff": _diff(four.margin, one.margin),
        "volume": [one.volume, four.volume],
    }
    print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    assert jax.device_count() == 4, jax.devices()
    {"grasp": grasp, "rolling": rolling, "workspace": workspace}[sys.argv[1]]()
