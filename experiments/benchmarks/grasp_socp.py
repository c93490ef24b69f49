"""Benchmark: exact-cone margins and Ferrari–Canny ε, kerrjax batched against Clarabel and Qhull.

Part 1, exact friction cones. 10,000 random grasps, each three soft fingers on a unit sphere with
a random 3-joint revolute finger per contact (hand Jacobian 12 x 9): the max-min margin of eqs.
12–15 with one exact Coulomb cone per finger (`internal_forces(..., cones=friction_cones(...))`),
the linear rows being eq. 5 (3), the torsion limits of eq. 8 (6) and the joint-torque limits of
eq. 9 (18). Over the 6-dimensional null space that is a second-order cone program in 7
variables with 27 linear rows and three 3-dimensional cones. Peers, on the same data: Clarabel's
own Python API in a loop (the same program, built in numpy with an SVD null space, the build
timed with the solve), and cvxpy + Clarabel (one parametrized problem in C and d, re-solved with
new parameter values; timed on a subset). Ratios are medians of interleaved rounds.

Part 2, Ferrari–Canny ε (L1, K = 8 pyramid edges, plus the soft fingers' torsion primitives) of
the same grasps: `jit(vmap(ferrari_canny))` against a loop of `ferrari_canny_exact` (Qhull).

Usage: python experiments/benchmarks/grasp_socp.py [--n 10000] [--cvxpy 300] [--eps 2000]
[--qhull 500] [--rounds 5]
"""

import argparse
import os
import platform
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import clarabel  # noqa: E402
import cvxpy as cp  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

import kerrjax as kj  # noqa: E402

CONE_INDEX = kj.friction_cones("soft", 0.5, num_contacts=3).index


def make_grasp(key):
    """One random 3-soft-finger grasp; returns (W, F, A, P, mu, positions, frames, mu_t)."""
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
        kj.friction_constraints("soft", mu, mu_t, num_contacts=3, pyramid=False),
        kj.torque_constraints(J, -tau, tau),
    )
    F = jax.random.normal(ks[7], (6,))
    return W, F, A, P, mu, p, frames, mu_t


def clarabel_margin(W, F, A, P, mu):
    """The same cone program through Clarabel's API: x = (λ, d), min -d."""
    _, sv, Vt = np.linalg.svd(W)
    N = Vt[int(np.sum(sv > 1e-10 * sv[0])) :].T
    C_p = -np.linalg.pinv(W) @ F
    m = N.shape[1]
    AN, b = A @ N, P - A @ C_p
    rows = [np.hstack([AN, -np.ones((len(b), 1))])]
    rhs = [b]
    for j, (ix, iy, i_n) in enumerate(CONE_INDEX):
        rows.append(np.vstack([np.r_[mu[j] * N[i_n], -1.0], np.r_[N[ix], 0.0], np.r_[N[iy], 0.0]]))
        rhs.append(-np.array([mu[j] * C_p[i_n], C_p[ix], C_p[iy]]))
    G, h = np.vstack(rows), np.concatenate(rhs)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    cones = [clarabel.NonnegativeConeT(len(b))] + [clarabel.SecondOrderConeT(3)] * 3
    q = np.zeros(m + 1)
    q[-1] = -1.0
    solver = clarabel.DefaultSolver(
        sp.csc_matrix((m + 1, m + 1)), q, sp.csc_matrix(-G), -h, cones, settings
    )
    out = solver.solve()
    if out.status == clarabel.SolverStatus.DualInfeasible:
        return np.inf
    return -out.obj_val if out.status in (
        clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved
    ) else np.nan  # fmt: skip


class CvxpyMargin:
    """max d s.t. W C + F = 0, A C - P >= d, μ c_n - ‖c_t‖ >= d: parametrized once."""

    def __init__(self, n, r):
        self.W, self.F = cp.Parameter((6, n)), cp.Parameter(6)
        self.A, self.P = cp.Parameter((r, n)), cp.Parameter(r)
        self.mu = cp.Parameter(3, nonneg=True)
        C, self.d = cp.Variable(n), cp.Variable()
        cons = [self.W @ C + self.F == 0, self.A @ C - self.P >= self.d]
        for j, (ix, iy, i_n) in enumerate(CONE_INDEX):
            cons.append(cp.SOC(self.mu[j] * C[i_n] - self.d, cp.hstack([C[ix], C[iy]])))
        self.problem = cp.Problem(cp.Maximize(self.d), cons)

    def __call__(self, W, F, A, P, mu):
        self.W.value, self.F.value, self.A.value, self.P.value, self.mu.value = W, F, A, P, mu
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.problem.solve(solver=cp.CLARABEL)
        return self.d.value if self.problem.status.startswith("optimal") else np.inf


def timed(fn, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--cvxpy", type=int, default=300)
    ap.add_argument("--eps", type=int, default=2_000)
    ap.add_argument("--qhull", type=int, default=500)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()

    keys = jax.random.split(jax.random.PRNGKey(0), args.n)
    W, F, A, P, mu, pos, frames, mu_t = jax.block_until_ready(jax.jit(jax.vmap(make_grasp))(keys))
    n = args.n

    # ---- part 1: exact-cone margins
    solve = jax.jit(
        jax.vmap(
            lambda W, F, A, P, mu: kj.internal_forces(
                W, F, A, P, cones=kj.friction_cones("soft", mu, num_contacts=3), null_dim=6
            )
        )
    )
    sol, first = timed(solve, W, F, A, P, mu)
    grad = jax.jit(
        jax.vmap(
            jax.grad(
                lambda W, F, A, P, mu: (
                    kj.internal_forces(
                        W, F, A, P, cones=kj.friction_cones("soft", mu, num_contacts=3), null_dim=6
                    ).d
                ),
                argnums=(0, 3, 4),
            )
        )
    )
    ng = min(n, 2_000)
    sub = (W[:ng], F[:ng], A[:ng], P[:ng], mu[:ng])
    jax.block_until_ready(grad(*sub))
    g, t_grad = timed(grad, *sub)
    t_grad /= ng

    Wn, Fn, An, Pn, mun = (np.asarray(x) for x in (W, F, A, P, mu))
    ref = CvxpyMargin(Wn.shape[2], An.shape[1])
    d_cl, d_cv = [], []
    t_k, t_cl, t_cv, r_cl, r_cv = [], 0.0, 0.0, [], []
    parts = np.array_split(np.arange(n), args.rounds)
    cv_parts = np.array_split(np.arange(min(args.cvxpy, n)), args.rounds)
    for part, cv_part in zip(parts, cv_parts):
        _, tk = timed(solve, W, F, A, P, mu)
        t_k.append(tk / n)
        t0 = time.perf_counter()
        d_cl += [clarabel_margin(Wn[i], Fn[i], An[i], Pn[i], mun[i]) for i in part]
        dt = time.perf_counter() - t0
        t_cl += dt
        r_cl.append(dt / len(part) / t_k[-1])
        t0 = time.perf_counter()
        d_cv += [ref(Wn[i], Fn[i], An[i], Pn[i], mun[i]) for i in cv_part]
        dt = time.perf_counter() - t0
        t_cv += dt
        r_cv.append(dt / len(cv_part) / t_k[-1])
    t_kj = min(t_k)
    compile_s = first - t_kj * n
    d = np.asarray(sol.d)
    d_cl, d_cv = np.array(d_cl), np.array(d_cv)
    fin = np.isfinite(d_cl) & np.isfinite(d)
    err_cl = np.abs(d - d_cl)[fin]
    fin_cv = np.isfinite(d_cv) & np.isfinite(d[: len(d_cv)])
    err_cv = np.abs(d[: len(d_cv)] - d_cv)[fin_cv]
    res = np.asarray(sol.result._value)
    names = ("successful", "impossible", "unbounded", "max_steps_reached", "nonfinite")
    codes = {k: int((res == getattr(kj.GraspResults, k)._value).sum()) for k in names}
    codes = {k: v for k, v in codes.items() if v}
    steps = np.asarray(sol.lp.stats["num_steps"])
    nan_count = int(
        sum(np.isnan(np.asarray(x)).sum() for x in (sol.d, sol.lam, sol.C, sol.margins))
        + sum(np.isnan(np.asarray(x)).sum() for x in g)
    )

    # ---- part 2: Ferrari–Canny ε
    ne = min(args.eps, n)
    fc = jax.jit(jax.vmap(lambda p, R, mu, mu_t: kj.ferrari_canny(p, R, "soft", mu, mu_t=mu_t)))
    eps_sol, first_e = timed(fc, pos[:ne], frames[:ne], mu[:ne], mu_t[:ne])
    _, t_e = timed(fc, pos[:ne], frames[:ne], mu[:ne], mu_t[:ne])
    t_e /= ne
    nq = min(args.qhull, ne)
    pn, Rn, mtn = (np.asarray(x) for x in (pos, frames, mu_t))
    t0 = time.perf_counter()
    eps_ref = np.array(
        [kj.ferrari_canny_exact(pn[i], Rn[i], "soft", mun[i], mu_t=mtn[i])[0] for i in range(nq)]
    )
    t_q = (time.perf_counter() - t0) / nq
    eps = np.asarray(eps_sol.epsilon)
    err_e = np.max(np.abs(eps[:nq] - eps_ref))

    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
        f"jax {jax.__version__} ({jax.default_backend()}), clarabel {clarabel.__version__}, "
        f"cvxpy {cp.__version__}"
    )
    print(f"part 1: {n} grasps, SOCP of 7 variables, 27 linear rows + 3 cones of size 3")
    print(f"{'':34s}{'per grasp':>12s}{'per s':>10s}")
    print(f"{'kerrjax jit(vmap(internal_forces))':34s}{t_kj * 1e6:10.1f}us{1 / t_kj:10.0f}")
    print(f"{'Clarabel Python API loop':34s}{t_cl / n * 1e6:10.1f}us{n / t_cl:10.0f}")
    print(f"{'cvxpy + Clarabel loop':34s}{t_cv / len(d_cv) * 1e6:10.1f}us{len(d_cv) / t_cv:10.0f}")
    print(f"{'kerrjax grad of d* (W, P, mu)':34s}{t_grad * 1e6:10.1f}us")
    fmt = lambda r: ", ".join(f"{x:.0f}" for x in r)  # noqa: E731
    print(f"ratio Clarabel/kerrjax: median {np.median(r_cl):.0f}x (rounds {fmt(r_cl)})")
    print(f"ratio cvxpy+Clarabel/kerrjax: median {np.median(r_cv):.0f}x (rounds {fmt(r_cv)})")
    print(f"compile time: {compile_s:.1f} s")
    print(
        f"max |d* - d*_Clarabel| = {err_cl.max():.2e} over {fin.sum()} finite "
        f"(unbounded agree: {bool(np.all(np.isinf(d_cl) == np.isinf(d)))}); "
        f"max |d* - d*_cvxpy| = {err_cv.max():.2e} over {fin_cv.sum()}"
    )
    print(f"result codes: {codes}; IPM steps mean {steps.mean():.1f}, max {steps.max()}")
    print(f"NaN count (d, lam, C, margins, grads): {nan_count}")
    print(f"part 2: Ferrari-Canny eps (L1, K = 8), {ne} grasps, Qhull on {nq}")
    print(f"  kerrjax jit(vmap(ferrari_canny)): {t_e * 1e6:.1f} us per grasp")
    print(f"  ferrari_canny_exact (Qhull) loop: {t_q * 1e6:.1f} us per grasp")
    print(f"  ratio {t_q / t_e:.1f}x; compile {first_e - t_e * ne:.1f} s")
    inside = int(np.sum(eps_ref > 0))
    print(f"  max |eps - eps_Qhull| = {err_e:.2e} ({inside} of {nq} force closure)")


if __name__ == "__main__":
    main()
