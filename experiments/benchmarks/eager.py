"""Benchmark: eager calls of the public entry points against the same call under `jax.jit`.

Issue 19, item 7: after the first call, an eager (notebook) call should take no more than 2× the
jitted one. Each row times the eager call and a `jax.jit` of the same call on the same inputs,
interleaved, best of `--repeats` calls in each of `--rounds` rounds; the ratio is the median of
the rounds' ratios. Both return the whole solution (a jitted call returning one field would
skip the output's pytree, which an eager call cannot).

Calls are `--gap` seconds apart (1 ms, untimed), as calls in a notebook are. Back to back,
XLA:CPU's worker threads stay awake between calls; after any host work, even a 20 µs sleep,
they must be woken, which adds about 120 µs to the next call, jitted or not. For calls of a
fraction of a millisecond that latency, not the library, would set the ratio: an eager call's
host-side checks (about 30 µs for `internal_forces`) let the threads fall asleep, a jitted
call's back-to-back loop does not.

Usage: python experiments/benchmarks/eager.py [--rounds 5] [--repeats 20] [--gap 1e-3]
"""

import argparse
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import kerrjax as kj  # noqa: E402


def cases():
    """(name, eager thunk, jitted thunk) for each entry point, on small built-in problems."""
    out = []

    # roll, the README example
    fk = kj.finger_3r((0.2, 1.0, 0.8))
    tip, obj = kj.Sphere(0.3), kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))
    th0, ut0, ub0 = jnp.array([0.3, 0.6, 1.2]), jnp.array([0.2, 0.1]), jnp.array([2.5, -0.3])
    pose0 = kj.place_object(fk, tip, obj, th0, ut0, ub0)
    motion = kj.SmoothMotion.through(
        pose0,
        ang_amp=jnp.array([[0.3, -0.2, 0.25]]),
        ang_freq=jnp.array([1.7]),
        ang_phase=jnp.array([0.4]),
    )
    y0, ts = jnp.concatenate([th0, ut0, ub0]), jnp.linspace(0, 2, 101)
    opts = dict(steps=kj.RollSteps(rtol=1e-10, atol=1e-12), events=kj.RollEvents(singular_tol=1e-3))

    def roll(fk, tip, obj, motion, y0, ts):
        return kj.roll(fk, tip, obj, motion, y0, ts, **opts)

    args = (fk, tip, obj, motion, y0, ts)
    out.append(("roll (README example)", roll, args))

    ex = kj.paper_example()
    out.append(("internal_forces (paper example)", kj.internal_forces,
                (ex.W, ex.F, ex.A, ex.P)))  # fmt: skip
    out.append(("smoothed_margin (paper example)", lambda *a: kj.smoothed_margin(*a, 0.05),
                (ex.W, ex.F, ex.A, ex.P)))  # fmt: skip

    rng = np.random.default_rng(0)
    G = jnp.asarray(rng.normal(size=(14, 5)))
    c, h = G.T @ jnp.asarray(rng.random(14)), G @ jnp.asarray(rng.normal(size=5)) - 1.0
    out.append(("solve_lp (5 × 14)", kj.solve_lp, (c, G, h)))

    hand = kj.PlanarHand(
        np.array([[0.0, 0], [3, 0]]), np.array([2.0, 2.2]), np.array([[0.0, 0], [1, 0]])
    )
    pts = jnp.asarray(rng.uniform(-1, 4, (10_000, 2)))
    out.append(("planar_workspace_margin (10⁴ points)", kj.planar_workspace_margin, (pts, hand)))
    ring = np.array([[1.0, 0, 0], [-0.5, 0.87, 0], [-0.5, -0.87, 0]])
    shand = kj.SpatialHand(1.5 * ring, np.full(3, 1.2), 0.3 * ring)
    spts = jnp.asarray(rng.uniform(-1, 1, (1_000, 3)))
    out.append(("spatial_workspace_margin (10³ points)", kj.spatial_workspace_margin,
                (spts, shand)))  # fmt: skip
    return out


def best_of(f, args, n, gap):
    b = np.inf
    for _ in range(n):
        time.sleep(gap)  # (not timed: as between two notebook cells)
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        b = min(b, time.perf_counter() - t0)
    return b


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--gap", type=float, default=1e-3, help="seconds of host idle between calls")
    args = ap.parse_args()
    cpu = platform.processor() or platform.machine()
    print(f"# Eager against jitted calls: {cpu}, {os.cpu_count()} cores, jax {jax.__version__}")
    print("| call | eager | jitted | eager / jitted (median of rounds) | ≤ 2× |")
    print("|---|---:|---:|---:|---|")
    for name, f, fargs in cases():
        jf = jax.jit(f)
        jax.block_until_ready(f(*fargs))  # the first calls (compilation) are not timed
        jax.block_until_ready(jf(*fargs))
        ratios, te, tj = [], np.inf, np.inf
        for _ in range(args.rounds):
            e = best_of(f, fargs, args.repeats, args.gap)
            j = best_of(jf, fargs, args.repeats, args.gap)
            ratios.append(e / j)
            te, tj = min(te, e), min(tj, j)
        r = float(np.median(ratios))
        ok = "yes" if r <= 2.0 else "**no**"
        print(f"| {name} | {te * 1e3:.2f} ms | {tj * 1e3:.2f} ms | {r:.2f}× | {ok} |")


if __name__ == "__main__":
    main()
