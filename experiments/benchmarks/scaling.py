"""Benchmark: throughput of kerrjax's batches on 1 and 2 devices, in float32 and float64.

Three batches, each run as `jax.jit(fn)` on one device and as `kj.sharded(fn)` on a 1-D mesh of
D devices (`XLA_FLAGS=--xla_force_host_platform_device_count=D` on the CPU: each device is one
stream of work on the machine's cores):

- **LP**: `jax.vmap(kj.internal_forces)` on N random three-soft-finger grasps (39 rows, 7 LP
  variables; the grasps of `grasp_lp.py`);
- **roll**: `jax.vmap(kj.roll)` on B trajectories of the README's finger on an ellipsoid, each
  with its own motion amplitude (1 s, rtol 1e-6 and a start check of 1e-5: tolerances float32
  can meet);
- **spatial margin**: `kj.spatial_workspace_margin` on M palm points of a three-finger hand.

Each (devices, dtype) runs in its own process (the device count and the default dtype are
fixed when JAX starts). The table gives items per second (best of 5 after a warm-up), the
speed-up of D devices over one, and for float32 the largest difference from float64 on the
same inputs. Where JAX sees a GPU (run the same script on a GPU machine), the GPU rows come
from its devices instead of host CPU devices.

Usage: python experiments/benchmarks/scaling.py [--devices 1 2] [--n-lp 8192] [--n-roll 256]
       [--n-points 4096]
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def worker(args):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={args.devices}"
    )
    import jax

    sys.path.insert(0, HERE)
    from grasp_lp import make_grasp  # (it turns float64 on: set the precision after it)

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    import jax.numpy as jnp
    import numpy as np

    import kerrjax as kj

    devices = jax.devices()[: args.devices]
    mesh = jax.make_mesh((args.devices,), ("batch",), devices=devices)

    def timed(fn, *xs):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*xs))
        first = time.perf_counter() - t0
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*xs))
            best = min(best, time.perf_counter() - t0)
        return out, best, first - best

    def wrap(fn, in_axes):
        return jax.jit(fn) if args.devices == 1 else kj.sharded(fn, mesh, in_axes=in_axes)

    rows, saved = [], {}
    # LP batch
    # (the grasps are drawn once, in float64, and shared: jax.random draws other numbers in
    # float32, so each precision must read the same file)
    if not os.path.exists(args.inputs):
        keys = jax.random.split(jax.random.PRNGKey(0), args.n_lp)
        np.savez(args.inputs, *jax.jit(jax.vmap(make_grasp))(keys))
    with np.load(args.inputs) as z:
        grasps = tuple(jnp.asarray(z[f"arr_{i}"]) for i in range(4))
    sol, t, c = timed(wrap(jax.vmap(kj.internal_forces), 0), *grasps)
    rows.append(("LP", args.n_lp, t, c))
    saved["LP"] = np.asarray(sol.d)
    # roll batch
    fk = kj.finger_3r((0.2, 1.0, 0.8))
    tip, obj = kj.Sphere(0.3), kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))
    th0, ut0, ub0 = jnp.array([0.3, 0.6, 1.2]), jnp.array([0.2, 0.1]), jnp.array([2.5, -0.3])
    pose0 = kj.place_object(fk, tip, obj, th0, ut0, ub0)
    amps = jnp.linspace(0.05, 0.35, args.n_roll)[:, None, None] * jnp.array([[[1.0, -0.6, 0.8]]])
    motions = jax.vmap(
        lambda a: kj.SmoothMotion.through(
            pose0, ang_amp=a, ang_freq=jnp.array([1.7]), ang_phase=jnp.array([0.4])
        )
    )(amps)
    y0 = jnp.broadcast_to(jnp.concatenate([th0, ut0, ub0]), (args.n_roll, 7))
    ts = jnp.linspace(0.0, 1.0, 11)
    steps = kj.RollSteps(rtol=1e-6, atol=1e-8)
    # (a start check float32 can pass: the default 1e-8 is below a float32 start's residual)
    loose = kj.RollConstraints(start_tol=1e-5)
    roll = jax.vmap(lambda m, y: kj.roll(fk, tip, obj, m, y, ts, steps=steps, constraints=loose))
    sol, t, c = timed(wrap(roll, 0), motions, y0)
    rows.append(("roll", args.n_roll, t, c))
    saved["roll"] = np.asarray(sol.theta)
    saved["roll_ok"] = np.asarray(sol.result._value) == 0
    # spatial margin grid
    a = 2 * np.pi * np.arange(3) / 3
    ring = np.stack([np.cos(a), np.sin(a), 0 * a], 1)
    hand = kj.SpatialHand(1.5 * ring, np.ones(3), ring)
    pts = jnp.asarray(np.random.default_rng(0).uniform(-0.8, 0.8, (args.n_points, 3)))
    margin = wrap(lambda p: kj.spatial_workspace_margin(p, hand), 0)
    out, t, c = timed(margin, pts)
    rows.append(("spatial margin", args.n_points, t, c))
    saved["spatial margin"] = np.asarray(out)
    np.savez(args.save, **saved)
    print(
        json.dumps(
            {
                "backend": jax.default_backend(),
                "dtype": str(jnp.asarray(1.0).dtype),
                "device": str(devices[0].device_kind),
                "rows": [
                    {"name": n, "size": s, "rate": s / t, "compile": c} for n, s, t, c in rows
                ],
            }
        )
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--n-lp", type=int, default=8192)
    ap.add_argument("--n-roll", type=int, default=256)
    ap.add_argument("--n-points", type=int, default=4096)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--dtype", default="float64", help=argparse.SUPPRESS)
    ap.add_argument("--save", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--inputs", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        args.devices = args.devices[0]
        return worker(args)

    tmp = tempfile.mkdtemp()
    results = {}
    for dtype in ("float64", "float32"):
        for d in args.devices:
            save = os.path.join(tmp, f"{dtype}-{d}.npz")
            cmd = [sys.executable, __file__, "--worker", "--devices", str(d), "--dtype", dtype]
            cmd += ["--n-lp", str(args.n_lp), "--n-roll", str(args.n_roll)]
            cmd += ["--n-points", str(args.n_points), "--save", save]
            cmd += ["--inputs", os.path.join(tmp, "grasps.npz")]
            env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
            run = subprocess.run(cmd, capture_output=True, text=True, env=env)
            if run.returncode:
                sys.exit(f"worker {dtype} x{d} failed:\n{run.stderr[-4000:]}")
            line = [x for x in run.stdout.splitlines() if x.startswith("{")][-1]
            results[dtype, d] = json.loads(line)
            assert results[dtype, d]["dtype"] == dtype, results[dtype, d]["dtype"]
            print(f"  ran {dtype} on {d} device(s)", file=sys.stderr, flush=True)

    import numpy as np

    first = results["float64", args.devices[0]]
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"backend {first['backend']} ({first['device']})"
    )
    print(
        f"{'batch':16} {'dtype':8} "
        + " ".join(f"{f'{d} dev /s':>12}" for d in args.devices)
        + f" {'speed-up':>9} {'compile s':>10} {'f32 err median/max':>19}"
    )
    ref = np.load(os.path.join(tmp, f"float64-{args.devices[0]}.npz"))
    notes = []
    for i, row in enumerate(first["rows"]):
        for dtype in ("float64", "float32"):
            rates = [results[dtype, d]["rows"][i]["rate"] for d in args.devices]
            comp = results[dtype, args.devices[-1]]["rows"][i]["compile"]
            err = ""
            if dtype == "float32":
                got = np.load(os.path.join(tmp, f"float32-{args.devices[0]}.npz"))
                name = row["name"]
                a, b = np.asarray(got[name], float), np.asarray(ref[name], float)
                if name == "roll":  # (trajectories both precisions finished)
                    ok = got["roll_ok"] & ref["roll_ok"]
                    notes.append(
                        f"roll float32: {int(got['roll_ok'].sum())} of {len(ok)} trajectories "
                        f"successful (float64: {int(ref['roll_ok'].sum())})"
                    )
                    a, b = a[ok], b[ok]
                both = np.isfinite(a) & np.isfinite(b)
                d = np.zeros(1)
                if len(a):
                    d = np.where(both, np.abs(a - b), 0.0).reshape(len(a), -1).max(-1)
                if name == "LP":
                    same = np.isfinite(a) == np.isfinite(b)
                    notes.append(
                        f"LP float32: |d* - d*_64| median {np.median(d):.1e}, 99th percentile "
                        f"{np.percentile(d, 99):.1e}, max {d.max():.1e}; finite/infinite verdict "
                        f"differs on {int((~same).sum())} of {len(a)}"
                    )
                err = f"{np.median(d):.1e}/{d.max():.1e}"
            print(
                f"{row['name']:16} {dtype:8} "
                + " ".join(f"{r:12.0f}" for r in rates)
                + f" {rates[-1] / rates[0]:8.2f}x {comp:10.1f} {err:>19}"
            )
    for note in notes:
        print(note)


if __name__ == "__main__":
    main()
