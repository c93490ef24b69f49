"""Benchmark: 10,000 random grasps, kerrjax jit(vmap(internal_forces)) against a loop of HiGHS.

kerrjax runs its default method (the active-set kernel, with the interior-point method as
fallback); the interior-point method alone is timed too.

Each grasp: three soft fingers on a unit sphere (random contact points, inward normals), a random
3-joint revolute finger per contact (hand Jacobian 12 x 9), random μ, μ_t, torque limits and
external wrench: 21 friction rows + 18 torque rows = 39 constraint rows, a 6-dimensional null
space, so the LP of eq. 14 has 7 variables. Both solvers get the same (W, F, A, P); HiGHS solves
eq. 14 built in numpy (SVD null space) and its time includes that build.

Usage: python experiments/benchmarks/grasp_lp.py [--n 10000] [--highs N]
"""

import argparse
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import linprog  # noqa: E402

import kerrjax as kj  # noqa: E402
from kerrjax._core.results import result_from_code  # noqa: E402


def make_grasp(key):
    """One random 3-soft-finger grasp on the unit sphere; returns (W, F, A, P)."""
    ks = jax.random.split(key, 8)
    p = jax.random.normal(ks[0], (3, 3))
    p = p / jnp.linalg.norm(p, axis=1, keepdims=True)
    frames = jax.vmap(kj.contact_frame)(-p)
    W = kj.grasp_matrix(p, frames, "soft")
    joints = p[:, None, :] * (1.0 + jax.random.uniform(ks[1], (3, 3, 1), minval=0.5, maxval=2.0))
    joints = joints + 0.5 * jax.random.normal(ks[2], (3, 3, 3))
    axes = jax.random.normal(ks[3], (3, 3, 3))
    axes = axes / jnp.linalg.norm(axes, axis=-1, keepdims=True)
    J = kj.hand_jacobian(p, frames, "soft", joints, axes)
    mu = jax.random.uniform(ks[4], (3,), minval=0.2, maxval=0.8)
    mu_t = jax.random.uniform(ks[5], (3,), minval=0.05, maxval=0.3)
    tau = jax.random.uniform(ks[6], (9,), minval=2.0, maxval=10.0)
    A, P = kj.stack_constraints(
        kj.friction_constraints("soft", mu, mu_t, num_contacts=3),
        kj.torque_constraints(J, -tau, tau),
    )
    F = jax.random.normal(ks[7], (6,))
    return W, F, A, P


def highs_margin(W, F, A, P):
    _, sv, Vt = np.linalg.svd(W)
    rank = int(np.sum(sv > 1e-10 * sv[0]))
    N = Vt[rank:].T
    C_p = -np.linalg.pinv(W) @ F
    AN, b = A @ N, P - A @ C_p
    G = np.hstack([AN, -np.ones((len(b), 1))])
    c = np.zeros(G.shape[1])
    c[-1] = -1.0
    r = linprog(c, A_ub=-G, b_ub=-b, bounds=[(None, None)] * G.shape[1], method="highs")
    if r.status == 3:
        return np.inf
    return -r.fun if r.status == 0 else np.nan


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--highs", type=int, default=None, help="HiGHS instances (default: all)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    keys = jax.random.split(jax.random.PRNGKey(0), args.n)
    W, F, A, P = jax.block_until_ready(jax.jit(jax.vmap(make_grasp))(keys))

    solve = jax.jit(jax.vmap(lambda W, F, A, P: kj.internal_forces(W, F, A, P)))
    t0 = time.perf_counter()
    sol = jax.block_until_ready(solve(W, F, A, P))
    first = time.perf_counter() - t0
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        sol = jax.block_until_ready(solve(W, F, A, P))
        times.append(time.perf_counter() - t0)
    t_kj = min(times) / args.n
    compile_s = first - min(times)

    ipm = jax.jit(jax.vmap(lambda W, F, A, P: kj.internal_forces(W, F, A, P, method="ipm")))
    sol_ipm = jax.block_until_ready(ipm(W, F, A, P))
    t0 = time.perf_counter()
    sol_ipm = jax.block_until_ready(ipm(W, F, A, P))
    t_ipm = (time.perf_counter() - t0) / args.n

    poly = jax.jit(jax.vmap(kj.constraint_polygon))
    jax.block_until_ready(poly(W, F, A, P))
    t0 = time.perf_counter()
    jax.block_until_ready(poly(W, F, A, P))
    t_poly = (time.perf_counter() - t0) / args.n

    grad = jax.jit(jax.vmap(jax.grad(lambda W, F, A, P: kj.internal_forces(W, F, A, P).d, (0, 3))))
    ng = min(args.n, 2_000)
    jax.block_until_ready(grad(W[:ng], F[:ng], A[:ng], P[:ng]))
    t0 = time.perf_counter()
    g = jax.block_until_ready(grad(W[:ng], F[:ng], A[:ng], P[:ng]))
    t_grad = (time.perf_counter() - t0) / ng

    Wn, Fn, An, Pn = (np.asarray(x) for x in (W, F, A, P))
    nh = args.n if args.highs is None else min(args.highs, args.n)
    # Interleaved rounds: each times one kerrjax batch and then a slice of the HiGHS loop, so
    # that the ratio of a round compares the two at the same machine speed (on a shared VM the
    # speed drifts by tens of percent between minutes; a ratio of two separate timings drifts
    # with it). The ratio reported is the median over rounds.
    d_ref, t_h, t_k = [], 0.0, []
    ratios = []
    for part in np.array_split(np.arange(nh), args.repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(solve(W, F, A, P))
        t_k.append((time.perf_counter() - t0) / args.n)
        t0 = time.perf_counter()
        d_ref += [highs_margin(Wn[i], Fn[i], An[i], Pn[i]) for i in part]
        dt = time.perf_counter() - t0
        t_h += dt
        ratios.append(dt / len(part) / t_k[-1])
    d_ref = np.array(d_ref)
    t_highs = t_h / nh
    t_kj = min(t_kj, min(t_k))

    d = np.asarray(sol.d)
    res = np.asarray(sol.result._value)
    both_finite = np.isfinite(d_ref) & np.isfinite(d[:nh])
    same_inf = np.isinf(d_ref) == np.isinf(d[:nh])
    dd = np.abs(d[:nh] - d_ref)[both_finite]
    nan_count = int(
        sum(np.isnan(np.asarray(x)).sum() for x in (sol.d, sol.lam, sol.C, sol.margins))
        + sum(np.isnan(np.asarray(x)).sum() for x in g)
    )
    codes = {
        kj.GraspResults[result_from_code(c, kj.GraspResults)] or "successful": int((res == c).sum())
        for c in np.unique(res)
    }
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
        f"jax {jax.__version__} ({jax.default_backend()})"
    )
    print(f"instances: {args.n} grasps, 39 rows x 7 LP variables; HiGHS timed on {nh}")
    print(f"{'':24s}{'per LP':>12s}{'LPs/s':>12s}")
    print(f"{'kerrjax jit(vmap)':24s}{t_kj * 1e6:10.1f}us{1 / t_kj:12.0f}")
    print(f"{'  of which N, C_p, AN':24s}{t_poly * 1e6:10.1f}us")
    print(f"{'kerrjax, method=ipm':24s}{t_ipm * 1e6:10.1f}us{1 / t_ipm:12.0f}")
    print(f"{'scipy HiGHS loop':24s}{t_highs * 1e6:10.1f}us{1 / t_highs:12.0f}")
    print(f"{'kerrjax grad of d*':24s}{t_grad * 1e6:10.1f}us{1 / t_grad:12.0f}")
    print(
        f"speed-up (HiGHS time / kerrjax time): {t_highs / t_kj:.0f}x overall; per interleaved "
        f"round: median {np.median(ratios):.0f}x (rounds: "
        f"{', '.join(f'{r:.0f}' for r in ratios)})"
    )
    print(f"compile time: {compile_s:.2f} s (first call {first:.2f} s)")
    print(
        f"max |d* - d*_HiGHS|: {dd.max():.2e} (over {both_finite.sum()} finite); "
        f"unbounded agree: {bool(same_inf.all())}"
    )
    print(f"NaN count (d, lam, C, margins, grads): {nan_count}")
    print(f"result codes: {codes}")
    print(f"max |d*(active_set) - d*(ipm)|: {np.max(np.abs(d - np.asarray(sol_ipm.d))):.2e}")
    print(
        f"pivots (active set): mean {np.asarray(sol.lp.stats['num_steps']).mean():.1f}, "
        f"max {np.asarray(sol.lp.stats['num_steps']).max()}"
    )


if __name__ == "__main__":
    main()
