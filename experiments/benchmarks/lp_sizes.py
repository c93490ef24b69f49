"""Benchmark: compile and solve times of the LP kernels as the problem grows, against HiGHS.

Three tables (issue 19, item 3):

1. **Crossover.** The normal-equation factorization of the interior-point method is unrolled
   (one elementwise operation over the batch per scalar operation) up to `_UNROLL_MAX` = 8
   variables and a `lax.fori_loop` over the columns above. Both are timed here on the same
   vmapped batch of random LPs (n variables, 3n rows), forcing each path: compile time (first
   call minus second) and time per LP. The unrolled program grows as n³, the looped one not.
2. **Many contacts.** `internal_forces` on k soft-finger contacts (4k unknowns, 8k rows: the
   pyramid, torsion and normal-force limits) for k = 5 … 50: first call (compile and solve) and
   later calls, against HiGHS on the same eq. 14 (SVD null space, built in NumPy; its time
   includes the build), with d* compared.
3. **Dense LPs.** `solve_lp` on random bounded LPs of n variables and 2n rows up to 500 × 1,000,
   first call and later calls of both methods, against HiGHS, with the optimal values compared.

Usage: python experiments/benchmarks/lp_sizes.py [--quick] [--part 1 --part 2 --part 3]
"""

import argparse
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from scipy.optimize import linprog  # noqa: E402

import kerrjax as kj  # noqa: E402
from kerrjax._core import linalg  # noqa: E402


def random_lp(rng, n, m):
    """A bounded, feasible LP `min cᵀx s.t. G x >= h` and a strictly feasible x₀: h below G x₀,
    c in the cone of the rows."""
    G = rng.normal(size=(m, n))
    x = rng.normal(size=n)
    h = G @ x - rng.random(m)
    c = G.T @ rng.random(m)
    return c, G, h, x


def highs_lp(c, G, h):
    r = linprog(c, A_ub=-G, b_ub=-h, bounds=[(None, None)] * len(c), method="highs")
    return r.fun if r.status == 0 else np.nan


def timed(f, *args, repeats=3):
    """(first call, best later call) wall times in seconds, and the last result."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    first = time.perf_counter() - t0
    later = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(f(*args))
        later.append(time.perf_counter() - t0)
    return first, min(later), out


def crossover(sizes, batch):
    print(f"\n## 1. Crossover: unrolled against looped factorization ({batch} LPs per call, ipm)")
    print("| n | rows | unrolled compile | looped compile | unrolled / LP | looped / LP |")
    print("|---:|---:|---:|---:|---:|---:|")
    rng = np.random.default_rng(0)
    default = linalg._UNROLL_MAX
    for n in sizes:
        lps = [random_lp(rng, n, 3 * n)[:3] for _ in range(batch)]
        c, G, h = (np.stack(v) for v in zip(*lps))
        row = []
        for unroll in (10**6, 0):
            jax.clear_caches()
            linalg._UNROLL_MAX = unroll
            solve = jax.jit(jax.vmap(lambda c, G, h: kj.solve_lp(c, G, h, method="ipm").value))
            first, later, value = timed(solve, c, G, h)
            row.append((first - later, later / batch, value))
        linalg._UNROLL_MAX = default
        assert np.allclose(row[0][2], row[1][2], rtol=1e-8), "the two paths disagree"
        (cu, tu, _), (cl, tl, _) = row
        print(
            f"| {n} | {3 * n} | {cu:.1f} s | {cl:.1f} s | {tu * 1e6:.0f} µs | {tl * 1e6:.0f} µs |"
        )
    jax.clear_caches()


def soft_grasp(k, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    frames = np.stack([np.asarray(kj.contact_frame(-v)) for v in u])
    W = np.asarray(kj.grasp_matrix(u, frames, "soft"))
    A, P = kj.stack_constraints(
        kj.friction_constraints("soft", 0.5, 0.2, num_contacts=k),
        kj.normal_force_limits("soft", 10.0, num_contacts=k),
    )
    F = rng.normal(size=6)
    return W, F, np.asarray(A), np.asarray(P)


def highs_margin(W, F, A, P):
    _, sv, Vt = np.linalg.svd(W)
    N = Vt[int(np.sum(sv > 1e-10 * sv[0])) :].T
    C_p = -np.linalg.pinv(W) @ F
    AN, b = A @ N, P - A @ C_p
    G = np.hstack([AN, -np.ones((len(b), 1))])
    c = np.zeros(G.shape[1])
    c[-1] = -1.0
    return -highs_lp(c, G, b)


def many_contacts(ks):
    print("\n## 2. internal_forces on k soft contacts (one grasp per call)")
    print(
        "| k | unknowns × rows | first call | later call | HiGHS | HiGHS / kerrjax "
        "| abs. d* − HiGHS |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for k in ks:
        W, F, A, P = soft_grasp(k)
        jax.clear_caches()
        first, later, sol = timed(lambda *a: kj.internal_forces(*a).d, W, F, A, P)
        t0 = time.perf_counter()
        ref = highs_margin(W, F, A, P)
        t_h = time.perf_counter() - t0
        print(
            f"| {k} | {W.shape[1]} × {A.shape[0]} | {first:.1f} s | {later * 1e3:.1f} ms | "
            f"{t_h * 1e3:.1f} ms | {t_h / later:.1f}× | {abs(float(sol) - ref):.1e} |"
        )


def dense(sizes):
    print("\n## 3. Dense LPs, solve_lp (one LP per call)")
    print("| n × rows | method | first call | later call | HiGHS | HiGHS / kerrjax | rel. error |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    rng = np.random.default_rng(1)
    for n in sizes:
        c, G, h, x_feasible = random_lp(rng, n, 2 * n)
        t0 = time.perf_counter()
        ref = highs_lp(c, G, h)
        t_h = time.perf_counter() - t0
        for method in ("ipm", "active_set"):
            jax.clear_caches()
            x0 = x_feasible if method == "active_set" else None

            def solve(c, G, h, x0=x0, method=method):
                return kj.solve_lp(c, G, h, x0=x0, method=method).value

            first, later, value = timed(solve, c, G, h, repeats=2)
            err = abs(float(value) - ref) / abs(ref)
            print(
                f"| {n} × {2 * n} | {method} | {first:.1f} s | {later:.2f} s | {t_h:.2f} s | "
                f"{t_h / later:.2f}× | {err:.1e} |"
            )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="small sizes only (a smoke run)")
    ap.add_argument("--part", type=int, choices=(1, 2, 3), action="append", help="tables to run")
    args = ap.parse_args()
    cpu = platform.processor() or platform.machine()
    print(f"# LP sizes: {cpu}, {os.cpu_count()} cores, jax {jax.__version__}")
    if args.quick:
        crossover((8, 20), 64)
        many_contacts((5, 10))
        dense((50,))
        return
    parts = args.part or (1, 2, 3)
    if 1 in parts:  # (the unrolled program at 40 variables did not compile in 8 minutes)
        crossover((8, 12, 16, 20, 24, 32), 256)
    if 2 in parts:
        many_contacts((5, 10, 20, 30, 50))
    if 3 in parts:
        dense((100, 200, 500))


if __name__ == "__main__":
    main()
