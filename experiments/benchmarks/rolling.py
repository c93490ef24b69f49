"""Benchmark: batched rolling-contact integration, kerrjax jit(vmap(roll)) vs scipy solve_ivp.

A 3R finger with a spherical tip (r = 0.3) rolls on an ellipsoidal object (0.5, 0.4, 0.3) that
follows random smooth motions for 1 s, from random consistent starts (``place_object``), at rtol
= 1e-8 (atol = 1e-10). kerrjax integrates the whole batch with ``jit(vmap(roll))`` (Dopri8,
events on; ``roll``'s batching rule runs a batch this large as ``roll_batch``: the same steps,
on lanes that narrow as trajectories finish, at the ``--fractions`` of the batch), and, for
reference, the plain lockstep loop (``compaction=None``: every element steps until the slowest
finishes); the peer is
``scipy.integrate.solve_ivp`` (DOP853, same tolerances) looping over a NumPy right-hand side
with hand-derived derivatives (``tests/rolling_numpy.py``), timed on the first ``--n-scipy``
successful trajectories. Starts are drawn away from the elbow singularity (θ₃ ∈ [0.9, 1.9] rad
and σ_min(M) ≥ 0.3 at the start) and the singularity event fires at 0.1; trajectories that still
end with a result code are counted and left out of the comparison.

Two batches are timed in one run:

* ``start-screened``: the first 1,024 candidates with σ_min(M) ≥ 0.3 at the start. About 1 % of
  them still run into the elbow singularity within the second; the event stops them, but they
  take the most steps (up to 18 against a mean of 7); in the lockstep loop every element steps
  until the slowest finishes, so these few set its batch time.
* ``path-screened``: candidates whose whole trajectory stays away from the singularity
  (σ_min(M) ≥ 0.2 at 21 times of a loose pre-run, rtol 1e-5, not timed), as the issue asks
  ("choose benchmark starts away from it").

    python experiments/benchmarks/rolling.py [--n 1024] [--n-scipy 32] [--rounds 5]
                                             [--linear-solve qr] [--fractions 0.6,0.15,0.04]
                                             [--legacy-emitters]

``--legacy-emitters`` compiles with XLA:CPU's classic loop emitters instead of its MLIR fusion
emitters (a per-``jit`` option a user can pass too): compile time about halves, and these
programs ran 8 % (lockstep ``vmap(roll)``) and 19 % (``roll_batch``) faster in interleaved A/B runs
(measured before ``roll`` compacted by default).
"""

import argparse
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import kerrjax as kj  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "tests"))
from rolling_numpy import SmoothMotionNP, make_rhs  # noqa: E402

LENGTHS = (0.2, 1.0, 0.8)
R_TIP = 0.3
AXES = (0.5, 0.4, 0.3)
RTOL, ATOL = 1e-8, 1e-10
K = 2


def cases(n, seed=0, min_sigma=0.3, path_sigma=None):
    """Random consistent starts and random smooth motions, stacked as pytrees.

    Draws 3n candidates and keeps the first n whose eq.-30 matrix has σ_min(M) ≥ ``min_sigma``
    at the start (away from the elbow singularity); with ``path_sigma``, also σ_min(M) ≥
    ``path_sigma`` along the whole trajectory (21 saved times of a loose pre-run).
    """
    n_req, n = n, 3 * n
    rng = np.random.default_rng(seed)
    fk, tip, obj = kj.finger_3r(LENGTHS), kj.Sphere(R_TIP), kj.Ellipsoid(jnp.array(AXES))
    th = np.stack(
        [rng.uniform(-0.5, 0.5, n), rng.uniform(0.3, 0.9, n), rng.uniform(0.9, 1.9, n)], 1
    )
    ut = np.stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n)], 1)
    ub = np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.6, 0.6, n)], 1)
    spin = rng.uniform(-np.pi, np.pi, n)

    @jax.vmap
    def make(th, ut, ub, spin, la, lf, lp, aa, af, ap):
        pose = kj.place_object(fk, tip, obj, th, ut, ub, spin)
        m = kj.SmoothMotion.through(
            pose, lin_amp=la, lin_freq=lf, lin_phase=lp, ang_amp=aa, ang_freq=af, ang_phase=ap
        )
        return jnp.concatenate([th, ut, ub]), m

    y0, motions = make(
        *(jnp.asarray(x) for x in (th, ut, ub, spin)),
        jnp.asarray(0.05 * rng.normal(size=(n, K, 3))),
        jnp.asarray(rng.uniform(0.5, 3.0, (n, K))),
        jnp.asarray(rng.uniform(0, 2 * np.pi, (n, K))),
        jnp.asarray(0.2 * rng.normal(size=(n, K, 3))),
        jnp.asarray(rng.uniform(0.5, 3.0, (n, K))),
        jnp.asarray(rng.uniform(0, 2 * np.pi, (n, K))),
    )
    sig = jax.jit(jax.vmap(lambda y, m: kj.eq30(fk, tip, obj, y, m(0.0), jnp.zeros(6)).sigma_min))
    keep = np.flatnonzero(np.asarray(sig(y0, motions)) >= min_sigma)
    if path_sigma is not None:
        # (only start-screened candidates: one that starts below the event threshold is never
        # stopped by it and would run to max_steps)
        keep = keep[: len(keep) // 8 * 8]
        pre = jax.jit(
            jax.vmap(
                lambda y, m: kj.roll(
                    fk,
                    tip,
                    obj,
                    m,
                    y,
                    jnp.linspace(0.0, 1.0, 21),
                    steps=kj.RollSteps(rtol=1e-5, atol=1e-7),
                    events=kj.RollEvents(singular_tol=0.1),
                )
            )
        )(y0[keep], jax.tree.map(lambda x: x[keep], motions))
        path = np.where(np.isfinite(pre.sigma_min), pre.sigma_min, 0.0).min(axis=1)
        ok = np.asarray(pre.result._value) == kj.RollResults.successful._value
        keep = keep[ok & (path >= path_sigma)]
    keep = keep[:n_req]
    if len(keep) < n_req:
        raise RuntimeError(f"only {len(keep)} of {n} candidate starts are well conditioned")
    return fk, tip, obj, y0[keep], jax.tree.map(lambda x: x[keep], motions)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1024)
    p.add_argument("--n-scipy", type=int, default=32)
    p.add_argument(
        "--rounds",
        type=int,
        default=5,
        help="interleaved kerrjax/scipy timing rounds (median reported)",
    )
    p.add_argument("--linear-solve", default="qr", choices=["direct", "qr"])
    p.add_argument(
        "--fractions",
        default="0.6,0.15,0.04",
        help="Compaction: the levels, as fractions of the batch",
    )
    p.add_argument(
        "--legacy-emitters",
        action="store_true",
        help="compile both with jax.jit(..., compiler_options="
        "{'xla_cpu_use_fusion_emitters': False}) (XLA:CPU's classic loop emitters)",
    )
    p.add_argument(
        "--drift",
        action="store_true",
        help="instead: residual drift over 100 s with and without stabilization",
    )
    a = p.parse_args(argv)
    if a.drift:
        return drift()
    ts = jnp.array([0.0, 1.0])
    print(f"machine: {jax.devices()[0].device_kind}, {a.n} trajectories x 1 s, rtol {RTOL:g}")
    jit_kw = {}
    if a.legacy_emitters:
        jit_kw = {"compiler_options": {"xla_cpu_use_fusion_emitters": False}}
        print(f"jax.jit(..., **{jit_kw})")
    batch = None
    for label, path_sigma in (("start-screened", None), ("path-screened", 0.2)):
        fk, tip, obj, y0, motions = cases(a.n, path_sigma=path_sigma)
        if batch is None:  # one compiled function for both case sets (same shapes)

            def one(y, m, compaction, fk=fk, tip=tip, obj=obj):
                return kj.roll(
                    fk,
                    tip,
                    obj,
                    m,
                    y,
                    ts,
                    steps=kj.RollSteps(rtol=RTOL, atol=ATOL),
                    events=kj.RollEvents(singular_tol=0.1),
                    constraints=kj.RollConstraints(linear_solve=a.linear_solve),
                    compaction=compaction,
                )

            comp = kj.Compaction(fractions=tuple(float(f) for f in a.fractions.split(",")))
            batch = jax.jit(jax.vmap(lambda y, m, comp=comp: one(y, m, comp)), **jit_kw)
            compact = jax.jit(jax.vmap(lambda y, m: one(y, m, None)), **jit_kw)  # lockstep

        print(f"\n== {label} cases ==")
        time_one(a, batch, compact, fk, tip, obj, y0, motions)


def time_one(a, batch, compact, fk, tip, obj, y0, motions):
    """Time kerrjax (vmap(roll), compacting and lockstep) and scipy in interleaved rounds (the
    machine's speed drifts)."""
    t = time.perf_counter()
    sol = jax.block_until_ready(batch(y0, motions))
    first = time.perf_counter() - t
    t = time.perf_counter()
    sol_c = jax.block_until_ready(compact(y0, motions))
    first_c = time.perf_counter() - t
    codes = np.asarray(sol.result._value)
    ok = codes == kj.RollResults.successful._value
    res = np.maximum(np.asarray(sol.contact_residual), np.asarray(sol.normal_residual))
    ok_c = np.asarray(sol_c.result._value) == kj.RollResults.successful._value
    res_c = np.maximum(np.asarray(sol_c.contact_residual), np.asarray(sol_c.normal_residual))

    rhs_dh = ([0.0, LENGTHS[1], LENGTHS[2]], [np.pi / 2, 0, 0], [LENGTHS[0], 0, 0])
    idx = [i for i in range(a.n) if ok[i]][: a.n_scipy]
    rhss = [
        make_rhs(rhs_dh, R_TIP, AXES, SmoothMotionNP(jax.tree.map(lambda x, i=i: x[i], motions)))
        for i in idx
    ]
    diffs, diffs_c, t_jax, t_c, t_sc, ratios, ratios_c = [], [], [], [], [], [], []
    for r in range(a.rounds):
        t = time.perf_counter()
        jax.block_until_ready(batch(y0, motions))
        t_jax.append(time.perf_counter() - t)
        t = time.perf_counter()
        jax.block_until_ready(compact(y0, motions))
        t_c.append(time.perf_counter() - t)
        t = time.perf_counter()
        for i, rhs in zip(idx, rhss, strict=True):
            ref = solve_ivp(
                rhs, (0.0, 1.0), np.asarray(y0[i]), method="DOP853", rtol=RTOL, atol=ATOL
            )
            assert ref.success
            if r == 0:
                diffs.append(np.max(np.abs(ref.y[:, -1] - np.asarray(sol.y_final[i]))))
                diffs_c.append(np.max(np.abs(ref.y[:, -1] - np.asarray(sol_c.y_final[i]))))
        t_sc.append(time.perf_counter() - t)
        ratios.append((t_sc[-1] / len(idx)) / (t_jax[-1] / a.n))
        ratios_c.append((t_sc[-1] / len(idx)) / (t_c[-1] / a.n))
    per_sc = np.median(t_sc) / len(idx)
    steps, steps_c = np.asarray(sol.stats["num_steps"]), np.asarray(sol_c.stats["num_steps"])
    for name, tt, fst, st in (
        (f"jit(vmap(roll)) [Compaction(fractions=({a.fractions}))]", t_jax, first, steps),
        ("jit(vmap(roll, compaction=None)) [lockstep]", t_c, first_c, steps_c),
    ):
        comp = (
            f"compile ≈ {fst - np.median(tt):.1f} s"
            if fst > 2 * np.median(tt)
            else "compiled above"
        )
        print(
            f"kerrjax {name} [linear_solve={a.linear_solve}]: first run {fst:.1f} s "
            f"({comp}), run {np.median(tt):.3f} s (median of "
            f"{a.rounds}; {min(tt):.3f}-{max(tt):.3f}) = "
            f"{1e3 * np.median(tt) / a.n:.3f} ms/trajectory (steps per trajectory: max "
            f"{int(st.max())}, mean {st.mean():.1f})"
        )
    print(
        f"scipy solve_ivp DOP853 loop over {len(idx)}: {np.median(t_sc):.2f} s "
        f"= {1e3 * per_sc:.2f} ms/trajectory (median of {a.rounds}; "
        f"{1e3 * min(t_sc) / len(idx):.1f}-{1e3 * max(t_sc) / len(idx):.1f})"
    )
    for name, rs, tt in (("jit(vmap(roll))", ratios, t_jax), ("lockstep vmap", ratios_c, t_c)):
        # (best rounds: the least noisy estimate of each side's cost on a host whose speed
        # drifts, as timeit recommends; both sides' minimum)
        best = (min(t_sc) / len(idx)) / (min(tt) / a.n)
        print(
            f"ratio scipy / kerrjax {name} per trajectory: median of rounds "
            f"{np.median(rs):.0f}x (rounds: {', '.join(f'{x:.0f}' for x in rs)}); "
            f"best round of each {best:.0f}x"
        )
    names = {
        int(getattr(kj.RollResults, nm)._value): nm
        for nm in (
            "inconsistent_start",
            "singular",
            "chart_pole",
            "joint_limit",
            "left_domain",
            "nonfinite",
            "max_steps_reached",
            "solver_failed",
        )
    }
    other = {names.get(int(c), int(c)): int((codes == c).sum()) for c in np.unique(codes[~ok])}
    print(
        f"successful: {int(ok.sum())}/{a.n}; stopped by events/codes: {other}; lockstep: "
        f"same codes {bool(np.all(np.asarray(sol_c.result._value) == codes))}, same step "
        f"counts {bool(np.array_equal(steps, steps_c))}"
    )
    both = ok & ok_c
    print(
        f"max |state diff| vs scipy at t = 1 s: vmap(roll) {max(diffs):.1e}, lockstep "
        f"{max(diffs_c):.1e}; vmap(roll) vs lockstep over successful "
        f"{np.abs(np.asarray(sol_c.y_final) - np.asarray(sol.y_final))[both].max():.1e}"
    )
    print(
        f"max contact residual (eqs. 23/24) over successful: vmap(roll) {res[ok].max():.1e}, "
        f"lockstep {res_c[ok_c].max():.1e}"
    )


def drift():
    """Eq. 23/24 residual over a 100 s run: plain, drift correction (k = 5 /s), projection."""
    fk, tip, obj, y0, motions = cases(8, seed=1)
    m = jax.tree.map(lambda x: x[0], motions)  # halve the amplitudes, same start pose
    m = kj.SmoothMotion.through(
        m(0.0),
        lin_amp=0.5 * m.lin_amp,
        lin_freq=m.lin_freq,
        lin_phase=m.lin_phase,
        ang_amp=0.5 * m.ang_amp,
        ang_freq=m.ang_freq,
        ang_phase=m.ang_phase,
    )
    ts = jnp.linspace(0.0, 100.0, 101)
    print("residual max(|eq. 23|, |eq. 24|) over 100 s (3R finger, sphere on ellipsoid)")
    print(
        f"{'rtol':>6} {'method':>12} {'result':>10} {'steps':>6} {'at 1 s':>9} {'at 10 s':>9} "
        f"{'at 100 s':>9} {'max':>9}"
    )
    modes = (("plain", 0.0, 0), ("k = 5/s", 5.0, 0), ("project=1", 0.0, 1))
    for rtol in (1e-4, 1e-6, 1e-8, 1e-10):
        for label, k, proj in modes:
            sol = jax.jit(
                lambda y, rtol=rtol, k=k, proj=proj: kj.roll(
                    fk,
                    tip,
                    obj,
                    m,
                    y,
                    ts,
                    steps=kj.RollSteps(rtol=rtol, atol=rtol * 1e-2, max_steps=100_000),
                    constraints=kj.RollConstraints(stabilize=k, project=proj),
                )
            )(y0[0])
            r = np.maximum(np.asarray(sol.contact_residual), np.asarray(sol.normal_residual))
            name = kj.RollResults[sol.result] and "stopped" or "ok"
            print(
                f"{rtol:6.0e} {label:>12} {name:>10} {int(sol.stats['num_steps']):6d} "
                f"{r[1]:9.1e} {r[10]:9.1e} {r[100]:9.1e} {r.max():9.1e}",
                flush=True,
            )


if __name__ == "__main__":
    main()
