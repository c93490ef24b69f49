"""Benchmark: grasp design, kerrjax `design_grasp` against scipy `minimize` on HiGHS margins.

The problem: three soft contacts on the ellipsoid (1.0, 0.8, 0.6) (`kj.Ellipsoid`, u =
(longitude, latitude)), μ = 0.5, μ_t = 0.1, normal forces at most f_max = 2, and three task
wrenches the grasp must hold: gravity (weight 1 along -z), a lateral push of 0.5 along x and a
twist of 0.1 about z. The design variables are the six surface parameters; the objective is
`grasp_quality` (the worst euclidean max-min margin of eq. 14 over the tasks, 4-facet pyramid)
minus `design_grasp`'s separation penalty, 10 · f_max · Σ relu(1 - |x_i - x_j| / 0.5)², in
`design_grasp`'s parameter box (longitude in [-π, π], latitude within 0.05 of the poles).

The peer is what a user would write today: the quality in NumPy (the ellipsoid chart and its
tangents by hand, W, an SVD null space) with each task's LP solved by scipy's HiGHS (`linprog`),
and `scipy.optimize.minimize` from each start in turn, SLSQP with finite differences (jac=None)
and Nelder–Mead, both with the box as bounds. Its best-so-far objective is recorded after every
function evaluation against the wall time since it started. kerrjax runs `design_grasp` on the
same starts (`uv_init`, S starts in lockstep under vmap, Adam with a cosine-decayed step); its
best-so-far quality at step t is taken from `all_history` (the quality of every start at every
step) at the time (t + 1) / steps of its run (a point on that curve is not a call a user can
make: the answer comes when the call returns, so the whole call's time is printed too).
`design_grasp` runs once per learning rate of `--learning-rate` (default its own default 0.05,
and 0.1). The first call of each (compilation) is timed apart; run times are the median of
interleaved rounds (the `design_grasp` calls, then a share of each peer's starts). Before
timing, the NumPy/HiGHS objective is checked against `kj.grasp_quality` (and `design_grasp`'s
penalty) on random designs.

Usage: python experiments/benchmarks/grasp_design.py [--starts 64] [--peer-starts N]
[--steps 150] [--learning-rate 0.05,0.1] [--rounds 4] [--check 40] [--seed 0]
(`--peer-starts N` runs the peers on the first N starts only, and extrapolates their total time.)
"""

import argparse
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.optimize import linprog, minimize  # noqa: E402

import kerrjax as kj  # noqa: E402
from kerrjax._grasp.design import _separation_violation  # noqa: E402

SEMI_AXES = np.array([1.0, 0.8, 0.6])
MU, MU_T, F_MAX = 0.5, 0.1, 2.0
K_CONTACTS, FACETS = 3, 4
MIN_SEPARATION, PENALTY = 0.5, 10.0
TASKS = np.array(
    [
        [0.0, 0.0, -1.0, 0.0, 0.0, 0.0],  # gravity, weight 1
        [0.5, 0.0, 0.0, 0.0, 0.0, 0.0],  # lateral push along x
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.1],  # twist about z
    ]
)
SURFACE = kj.Ellipsoid(tuple(SEMI_AXES))
RTOL = 10.0 * 12 * np.finfo(float).eps  # kerrjax's rank / tiny-row tolerance for a 6 x 12 W


def parameter_box(margin=0.05):
    """design_grasp's default box: the surface's domain shrunk by `margin`, angles in [-π, π]."""
    lo, hi = (np.asarray(b, dtype=float) for b in SURFACE.domain)
    lo = np.where(np.isfinite(lo), lo + margin, -np.pi)
    hi = np.where(np.isfinite(hi), hi - margin, np.pi)
    return lo, hi


# ---- the peer: an independent NumPy implementation, HiGHS for the LPs


def contacts_np(uv):
    """Points and frames (columns t_x = ∂₁c/|∂₁c|, t_y = n × t_x, inward n) on the ellipsoid."""
    c1, s1 = np.cos(uv[:, 0]), np.sin(uv[:, 0])
    c2, s2 = np.cos(uv[:, 1]), np.sin(uv[:, 1])
    p = SEMI_AXES * np.stack([c1 * c2, s1 * c2, s2], axis=1)
    d1 = SEMI_AXES * np.stack([-s1 * c2, c1 * c2, np.zeros_like(c1)], axis=1)
    d2 = SEMI_AXES * np.stack([-c1 * s2, -s1 * s2, c2], axis=1)
    n = -np.cross(d1, d2)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    tx = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
    return p, np.stack([tx, np.cross(n, tx), n], axis=2)


def grasp_matrix_np(p, R):
    """Soft contacts: columns (t_x, p × t_x), (t_y, p × t_y), (n, p × n), (0, n) per contact."""
    cols = []
    for i in range(len(p)):
        for a in range(3):
            cols.append(np.r_[R[i, :, a], np.cross(p[i], R[i, :, a])])
        cols.append(np.r_[np.zeros(3), R[i, :, 2]])
    return np.array(cols).T


def constraints_np(k):
    """A C >= P: per contact c_n >= 0, the 4 inscribed pyramid facets, the 2 torsion rows; then
    -c_n >= -f_max per contact."""
    n = 4 * k
    rows, rhs = [], []
    for i in range(k):
        x, y, z, t = 4 * i, 4 * i + 1, 4 * i + 2, 4 * i + 3
        r = np.zeros(n)
        r[z] = 1.0
        rows.append(r)
        for j in range(FACETS):
            phi = 2 * np.pi * j / FACETS
            r = np.zeros(n)
            r[x], r[y], r[z] = -np.cos(phi), -np.sin(phi), MU * np.cos(np.pi / FACETS)
            rows.append(r)
        for sign in (1.0, -1.0):
            r = np.zeros(n)
            r[t], r[z] = sign, MU_T
            rows.append(r)
    rhs = [0.0] * len(rows)
    for i in range(k):
        r = np.zeros(n)
        r[4 * i + 2] = -1.0
        rows.append(r)
        rhs.append(-F_MAX)
    return np.array(rows), np.array(rhs)


A_NP, P_NP = constraints_np(K_CONTACTS)


class PeerObjective:
    """The penalized quality of a flattened uv, with counters and a best-so-far trace."""

    def __init__(self, lo, hi):
        self.lo, self.hi = np.tile(lo, K_CONTACTS), np.tile(hi, K_CONTACTS)
        self.evals, self.lp_time, self.elapsed = 0, 0.0, 0.0
        self.best, self.trace = -np.inf, []  # trace: (peer wall time, best objective so far)
        self.t_start = None

    def margin(self, W, F):
        """Eq. 14, euclidean rows: max d s.t. (AN)_i λ - (P - A C_p)_i >= d |(AN)_i|."""
        U, sv, Vt = np.linalg.svd(W)
        rank = int(np.sum(sv > RTOL * sv[0]))
        N = Vt[rank:].T
        C_p = -np.linalg.pinv(W) @ F
        AN, b = A_NP @ N, P_NP - A_NP @ C_p
        nrm = np.linalg.norm(AN, axis=1)
        scale = np.where(nrm > RTOL * (1.0 + nrm.max()), nrm, 1.0)  # rows free of λ keep 1
        G = np.hstack([AN, -scale[:, None]])
        c = np.zeros(G.shape[1])
        c[-1] = -1.0
        t0 = time.perf_counter()
        r = linprog(c, A_ub=-G, b_ub=-b, bounds=[(None, None)] * G.shape[1], method="highs")
        self.lp_time += time.perf_counter() - t0
        return -r.fun if r.status == 0 else -np.inf

    def quality(self, uv):
        p, R = contacts_np(uv)
        W = grasp_matrix_np(p, R)
        return min(self.margin(W, F) for F in TASKS), p

    def objective(self, x):
        uv = np.clip(x, self.lo, self.hi).reshape(K_CONTACTS, 2)
        q, p = self.quality(uv)
        i, j = np.triu_indices(K_CONTACTS, 1)
        dist = np.linalg.norm(p[i] - p[j], axis=1)
        sep = np.sum(np.maximum(1.0 - dist / MIN_SEPARATION, 0.0) ** 2)
        return q - PENALTY * F_MAX * sep

    def __call__(self, x):  # what scipy minimizes
        f = self.objective(x)
        self.evals += 1
        if f > self.best:
            self.best = f
            self.trace.append((self.elapsed + time.perf_counter() - self.t_start, f))
        return -f

    def run(self, method, starts):
        bounds = list(zip(self.lo, self.hi))
        self.t_start = time.perf_counter()
        for uv in starts:
            minimize(self, uv.ravel(), method=method, bounds=bounds)
        self.elapsed += time.perf_counter() - self.t_start

    def time_to(self, value):
        """The peer time at which the best-so-far first reached `value`."""
        return next(t for t, f in self.trace if f >= value)


# ---- kerrjax


def timed_design(uv0, steps, learning_rate):
    t0 = time.perf_counter()
    out = kj.design_grasp(
        SURFACE, "soft", TASKS, n_contacts=K_CONTACTS, mu=MU, mu_t=MU_T, f_max=F_MAX,
        key=jax.random.PRNGKey(0), uv_init=uv0, steps=steps, learning_rate=learning_rate,
        min_separation=MIN_SEPARATION, penalty=PENALTY, facets=FACETS, distance="euclidean",
        return_all=True,
    )  # fmt: skip
    out = jax.block_until_ready(out)
    return out, time.perf_counter() - t0


def check_objective(lo, hi, n, rng):
    """max |NumPy/HiGHS - kerrjax| of the quality and of the penalized objective."""
    peer = PeerObjective(lo, hi)
    quality = jax.jit(
        lambda uv: kj.grasp_quality(
            *kj.surface_contacts(SURFACE, uv), "soft", TASKS, mu=MU, mu_t=MU_T, f_max=F_MAX,
            facets=FACETS, distance="euclidean",
        ).quality
    )  # fmt: skip
    penalty = jax.jit(
        lambda uv: _separation_violation(kj.surface_contacts(SURFACE, uv)[0], MIN_SEPARATION)
    )
    dq = dobj = 0.0
    for i in range(n):
        uv = lo + (hi - lo) * rng.uniform(size=(K_CONTACTS, 2))
        if i % 4 == 0:  # some designs with two contacts closer than the separation
            uv[1] = uv[0] + rng.uniform(-0.2, 0.2, size=2)
            uv = np.clip(uv, lo, hi)
        q_kj = float(quality(uv))
        obj_kj = q_kj - PENALTY * F_MAX * float(penalty(uv))
        dq = max(dq, abs(peer.quality(uv)[0] - q_kj))
        dobj = max(dobj, abs(peer.objective(uv.ravel()) - obj_kj))
    return dq, dobj


def gradient_cost(batch: int, rounds: int, rng) -> None:
    """grasp_quality's gradient under vmap against its forward solve, per design (issue 15:
    at most 3x), on `batch` random designs of the benchmark's problem."""
    import time

    import jax.numpy as jnp

    lo, hi = parameter_box()
    uv = jnp.asarray(lo + (hi - lo) * rng.uniform(size=(batch, K_CONTACTS, 2)))

    def quality(u):
        P, R = kj.surface_contacts(SURFACE, u)
        return kj.grasp_quality(
            P, R, "soft", TASKS, mu=MU, mu_t=MU_T, f_max=F_MAX, facets=FACETS
        ).quality

    fns = {
        "forward": jax.jit(jax.vmap(quality)),
        "gradient": jax.jit(jax.vmap(jax.grad(quality))),
        "value and gradient": jax.jit(jax.vmap(jax.value_and_grad(quality))),
    }
    for fn in fns.values():
        jax.block_until_ready(fn(uv))
    times = {k: [] for k in fns}
    for _ in range(rounds):  # interleaved
        for k, fn in fns.items():
            t = time.perf_counter()
            jax.block_until_ready(fn(uv))
            times[k].append(time.perf_counter() - t)
    base = np.median(times["forward"])
    print(f"grasp_quality under vmap, {batch} designs, {len(TASKS)} tasks (median of {rounds}):")
    for k, v in times.items():
        t = np.median(v)
        print(f"  {k:20s} {t / batch * 1e6:8.1f} us/design  {t / base:5.2f}x the forward solve")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gradient-only", action="store_true", help="only the gradient's cost")
    ap.add_argument("--batch", type=int, default=1024, help="designs for the gradient's cost")
    ap.add_argument("--starts", type=int, default=64)
    ap.add_argument("--peer-starts", type=int, default=None, help="peer on the first N only")
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument(
        "--learning-rate", default="0.05,0.1", help="design_grasp's, comma-separated: one run each"
    )
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--check", type=int, default=40, help="designs for the objective check")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rates = [float(r) for r in args.learning_rate.split(",")]
    gradient_cost(args.batch, 7, np.random.default_rng(args.seed + 2))
    if args.gradient_only:
        return

    lo, hi = parameter_box()
    rng = np.random.default_rng(args.seed)
    S = args.starts
    uv0 = lo + (hi - lo) * rng.uniform(size=(S, K_CONTACTS, 2))
    n_peer = S if args.peer_starts is None else min(args.peer_starts, S)
    dq, dobj = check_objective(lo, hi, args.check, np.random.default_rng(args.seed + 1))

    first = {lr: timed_design(uv0, args.steps, lr)[1] for lr in rates}
    peers = {"SLSQP": PeerObjective(lo, hi), "Nelder-Mead": PeerObjective(lo, hi)}
    t_kj, sols = {lr: [] for lr in rates}, {}
    # Interleaved rounds: the design_grasp calls, then a share of each peer's starts, so that
    # both are timed at the same machine speed (a shared VM drifts by tens of percent).
    for part in np.array_split(np.arange(n_peer), args.rounds):
        for lr in rates:
            sols[lr], t = timed_design(uv0, args.steps, lr)
            t_kj[lr].append(t)
        for method, peer in peers.items():
            peer.run(method, uv0[part])

    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
        f"jax {jax.__version__} ({jax.default_backend()}), scipy {scipy.__version__}"
    )
    print(
        f"problem: 3 soft contacts on ellipsoid {tuple(SEMI_AXES.tolist())}, mu={MU}, "
        f"mu_t={MU_T}, f_max={F_MAX}, {len(TASKS)} tasks, min separation {MIN_SEPARATION}; "
        f"{S} starts (seed {args.seed}), peers on {n_peer}"
    )
    print(
        f"objective check on {args.check} random designs: max |q_HiGHS - q_kerrjax| = {dq:.1e}, "
        f"max |objective difference| (with the penalty) = {dobj:.1e}"
    )
    ext = "*" if n_peer < S else ""
    print(
        f"{'peer':22s}{'best':>10s}{'reached at':>12s}{'total':>10s}{'evals':>8s}{'ms/eval':>9s}"
        f"{'in linprog':>11s}"
    )
    for method, peer in peers.items():
        total = peer.elapsed * (S / n_peer)
        print(
            f"{'scipy ' + method:22s}{peer.best:10.6f}{peer.time_to(peer.best):11.2f}s"
            f"{total:9.1f}s{ext}{peer.evals:8d}{peer.elapsed / peer.evals * 1e3:9.2f}"
            f"{peer.lp_time / peer.elapsed:10.0%}"
        )
    if n_peer < S:
        print(
            f"* extrapolated: the peers ran the first {n_peer} of {S} starts ({S / n_peer:.1f}x "
            f"their measured time); their best over all {S} starts is not known"
        )
    tol = 1e-9
    for lr in rates:
        sol, ts = sols[lr], t_kj[lr]
        run = float(np.median(ts))
        hist = np.asarray(sol.all_history)  # (S, steps): every start's quality at every step
        curve = np.maximum.accumulate(hist.max(axis=0))
        t_curve = (np.arange(args.steps) + 1) / args.steps * run
        q_kj = float(sol.quality)
        all_q, all_feas = np.asarray(sol.all_quality), np.asarray(sol.all_feasible)
        # the curve is the iterates' quality (unpenalized); the kept designs are penalized-best
        kept = int(np.sum(hist.max(axis=1) <= all_q + 1e-12))
        print(
            f"kerrjax design_grasp, steps={args.steps}, learning_rate={lr}: best {q_kj:.6f} "
            f"(feasible {bool(sol.feasible)}, start {int(sol.start)}); run {run:.3f} s (median "
            f"of {len(ts)}: {', '.join(f'{t:.3f}' for t in ts)}), "
            f"{run / (S * args.steps) * 1e3:.3f} ms per start-step, compile "
            f"{first[lr] - run:.1f} s (first call {first[lr]:.1f} s)"
        )
        print(
            f"  best start at step 0: {curve[0]:.6f}; history max <= kept design's quality in "
            f"{kept} of {S} starts; {int(all_feas.sum())} of {S} kept designs feasible"
        )
        for method, peer in peers.items():
            best, t_best = peer.best, peer.time_to(peer.best)
            hit = np.nonzero(curve >= best - tol)[0]
            if hit.size:
                t_k, where = float(t_curve[hit[0]]), f"after {hit[0] + 1} steps"
                # the start that gets there first, and the design it keeps
                s = int(np.argmax(hist[:, hit[0]] >= best - tol))
                where += (
                    f", start {s}, which keeps a design of quality {all_q[s]:.6f}, "
                    f"{'feasible' if all_feas[s] else 'INFEASIBLE'}"
                )
            elif q_kj >= best - tol:
                t_k, where = run, "end of run"
            else:
                t_k, where = np.inf, "never"
            verdict = "at least as good as" if q_kj >= best - tol else "WORSE than"
            print(
                f"  vs {method}: reaches the peer's best {best:.6f} at {t_k:.4f} s ({where}), "
                f"the peer at {t_best:.2f} s: {t_best / t_k:.0f}x sooner (target 100x; with the "
                f"rounds' fastest and slowest call {t_best / t_k * run / min(ts):.0f}x, "
                f"{t_best / t_k * run / max(ts):.0f}x); own best "
                f"{verdict} the peer's ({q_kj - best:+.2e}); whole run {t_best / run:.0f}x sooner"
            )


if __name__ == "__main__":
    main()
