"""Benchmark: wall time of first calls (compilation included), each in a fresh Python process.

What a user waits for the first time a function runs in a new process: tracing, compiling and
solving, import excluded (reported once on its own). Part 1 is the degenerate `smoothed_margin`
and `internal_forces` calls of issue 19, item 2 (target: each returns with its code in ≤ 10 s);
part 2 the first eager call of the main entry points on small built-in problems.

Part 2 runs each entry point twice, in two fresh processes sharing a new persistent
compilation cache (`kj.enable_compilation_cache`): cold, then warm. Part 3 does the same for the
whole `kerrjax paper` command (issue 17, item 4: the second in ≤ 35 % of the first's time).
Part 4 measures the size of the largest programs (roll, roll_batch, the spatial margin): their
equations (all nested jaxprs counted) and the CPU seconds (process time, so that other load on
the machine counts less than in wall time) to trace and lower, and to compile with XLA, with
XLA's default options (as under a user's own `jax.jit`) and with kerrjax's (as its eager entry
points compile, `kerrjax/_core/compile.py`), and the run time of each; run it on two commits to
compare them (issue 17, item 4: "a smaller program computing the same").

Usage: python experiments/benchmarks/compile_time.py [--repeats 1] [--part 1 ... --part 4]
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time

PRELUDE = """
import json, os, time
T_IMPORT = time.perf_counter()
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
import kerrjax as kj
T_IMPORT = time.perf_counter() - T_IMPORT
if os.environ.get("KERRJAX_CACHE_DIR"):
    kj.enable_compilation_cache()

ex = kj.paper_example()
W, F, A, P = ex.W, ex.F, ex.A, ex.P
A_f, P_f = kj.friction_constraints("soft", 0.25, 0.5, num_contacts=2)

def done(out, code=""):
    jax.block_until_ready(out)
    print(json.dumps({"seconds": time.perf_counter() - T0, "import": T_IMPORT, "code": code}))

NAMES = {int(item._value): name for name, item in kj.GraspResults._name_to_item.items()}

def code_of(sol):
    return NAMES[int(sol.result._value)]

T0 = time.perf_counter()
"""

DEGENERATE = {
    "smoothed_margin, ordinary": "s = kj.smoothed_margin(W, F, A, P, 0.05); done(s.d, code_of(s))",
    "smoothed_margin, unbounded polygon": (
        "s = kj.smoothed_margin(W, jnp.zeros(6), A_f, P_f, 0.05); done(s.d, code_of(s))"
    ),
    "smoothed_margin, max_steps=0": (
        "s = kj.smoothed_margin(W, F, A, P, 0.05, max_steps=0); done(s.d, code_of(s))"
    ),
    "smoothed_margin, null_dim=0": (
        "s = kj.smoothed_margin(W, F, A, P, 0.05, null_dim=0); done(s.d, code_of(s))"
    ),
    "smoothed_margin, rank-deficient W under jit": (
        "Wd = W.at[:, 2:4].set(0.0).at[:, 6:8].set(0.0)\n"
        "s = jax.jit(lambda W: kj.smoothed_margin(W, jnp.zeros(6), A, P, 0.05))(Wd)\n"
        "done(s.d, code_of(s))"
    ),
    "smoothed_margin, float32": (
        "f = lambda x: jnp.asarray(x, jnp.float32)\n"
        "s = kj.smoothed_margin(f(W), f(F), f(A), f(P), 0.05); done(s.d, code_of(s))"
    ),
    "smoothed_margin, traced T < 0": (
        "s = jax.jit(lambda T: kj.smoothed_margin(W, F, A, P, T))(-1.0); done(s.d, code_of(s))"
    ),
    "smoothed_margin, throw=True with NaN": (
        "try:\n"
        "    s = kj.smoothed_margin(W, F.at[0].set(jnp.nan), A, P, 0.05, throw=True)\n"
        "    jax.block_until_ready(s.d); done(s.d, 'no error')\n"
        "except Exception as e:\n"
        "    done(jnp.zeros(()), 'raised ' + type(e).__name__)"
    ),
    "internal_forces, NaN in F": (
        "s = kj.internal_forces(W, F.at[0].set(jnp.nan), A, P); done(s.d, code_of(s))"
    ),
}

ENTRY_POINTS = {
    "internal_forces (paper example)": "s = kj.internal_forces(W, F, A, P); done(s.d, code_of(s))",
    "solve_lp (5 variables, 14 rows)": (
        "rng = np.random.default_rng(0); G = rng.normal(size=(14, 5))\n"
        "s = kj.solve_lp(G.T @ rng.random(14), G, G @ rng.normal(size=5) - 1.0)\n"
        "done(s.value, code_of(s))"
    ),
    "force_closure (paper example)": (
        "s = kj.force_closure(ex.positions, ex.frames, 'soft', 0.25, mu_t=0.5); done(s.margin)"
    ),
    "roll (README example)": (
        "fk = kj.finger_3r((0.2, 1.0, 0.8))\n"
        "tip, obj = kj.Sphere(0.3), kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))\n"
        "th0, ut0, ub0 = jnp.array([0.3, 0.6, 1.2]), jnp.array([0.2, 0.1]), "
        "jnp.array([2.5, -0.3])\n"
        "pose0 = kj.place_object(fk, tip, obj, th0, ut0, ub0)\n"
        "motion = kj.SmoothMotion.through(pose0, ang_amp=jnp.array([[0.3, -0.2, 0.25]]),\n"
        "    ang_freq=jnp.array([1.7]), ang_phase=jnp.array([0.4]))\n"
        "y0, ts = jnp.concatenate([th0, ut0, ub0]), jnp.linspace(0, 2, 101)\n"
        "sol = kj.roll(fk, tip, obj, motion, y0, ts, steps=kj.RollSteps(rtol=1e-10, "
        "atol=1e-12), events=kj.RollEvents(singular_tol=1e-3))\n"
        "done(sol.theta, kj.RollResults[sol.result] or 'successful')"
    ),
    "roll_batch (16 starts, jitted)": (
        "fk = kj.finger_3r((0.2, 1.0, 0.8))\n"
        "tip, obj = kj.Sphere(0.3), kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))\n"
        "th0, ut0, ub0 = jnp.array([0.3, 0.6, 1.2]), jnp.array([0.2, 0.1]), "
        "jnp.array([2.5, -0.3])\n"
        "pose0 = kj.place_object(fk, tip, obj, th0, ut0, ub0)\n"
        "amp = jnp.linspace(0.1, 0.4, 16)[:, None, None] * jnp.array([[[1.0, -0.7, 0.8]]])\n"
        "ms = jax.vmap(lambda a: kj.SmoothMotion.through(pose0, ang_amp=a,\n"
        "    ang_freq=jnp.array([1.7]), ang_phase=jnp.array([0.4])))(amp)\n"
        "y0, ts = jnp.concatenate([th0, ut0, ub0]), jnp.linspace(0, 2, 101)\n"
        "run = jax.jit(lambda m, y: kj.roll_batch(fk, tip, obj, m, y, ts))\n"
        "sol = run(ms, y0 + jnp.zeros((16, 1)))\n"
        "ok = int(jnp.sum(sol.result == kj.RollResults.successful))\n"
        "done(sol.theta, f'{ok}/16 successful')"
    ),
    "planar_workspace_margin (1,000 points)": (
        "hand = kj.PlanarHand(np.array([[0.0, 0], [3, 0]]), np.array([2.0, 2.2]),\n"
        "                     np.array([[0.0, 0], [1, 0]]))\n"
        "pts = jnp.asarray(np.random.default_rng(0).uniform(-1, 4, (1000, 2)))\n"
        "done(kj.planar_workspace_margin(pts, hand))"
    ),
    "spatial_workspace_margin (1,000 points)": (
        "c = jnp.array([[1.0, 0, 0], [-0.5, 0.87, 0], [-0.5, -0.87, 0]])\n"
        "hand = kj.SpatialHand(c, jnp.full(3, 1.2), 0.3 * c)\n"
        "pts = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (1000, 3)))\n"
        "done(kj.spatial_workspace_margin(pts, hand))"
    ),
}


def first_call(body: str, timeout: float = 600.0, cache: str | None = None) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    env.pop("KERRJAX_CACHE_DIR", None)
    if cache is not None:  # the persistent compilation cache, in `cache`
        env["KERRJAX_CACHE_DIR"] = cache
    code = PRELUDE + "\n" + textwrap.dedent(body) + "\n"
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=env
        )
    except subprocess.TimeoutExpired:
        return {"seconds": float("inf"), "import": float("nan"), "code": "timed out"}
    if out.returncode != 0:
        return {"seconds": float("nan"), "import": float("nan"), "code": out.stderr[-300:]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def cold_warm(cases: dict) -> list[float]:
    """Each call twice in fresh processes sharing a new persistent cache: cold, then warm."""
    print("\n## Main entry points, first eager call: cold and with the persistent cache")
    print("| call | cold | warm | warm / cold | result |")
    print("|---|---:|---:|---:|---|")
    imports = []
    for name, body in cases.items():
        with tempfile.TemporaryDirectory() as cache:
            cold, warm = first_call(body, cache=cache), first_call(body, cache=cache)
        imports += [cold["import"], warm["import"]]
        ratio = warm["seconds"] / cold["seconds"]
        code = cold["code"] if warm["seconds"] == warm["seconds"] else "warm: " + warm["code"]
        print(f"| {name} | {cold['seconds']:.1f} s | {warm['seconds']:.1f} s | "
              f"{ratio:.0%} | {code} |")  # fmt: skip
    return imports


_CLI = "import sys; from kerrjax._cli import main; sys.exit(main())"


def paper_cold_warm() -> None:
    """`kerrjax paper` twice with a new cache: the whole command's wall time, as a user waits."""
    print("\n## `kerrjax paper`: cold and warm (persistent compilation cache)")
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "KERRJAX_CACHE_DIR": os.path.join(tmp, "xla"), "KERRJAX_CACHE": "1"}
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            out = subprocess.run(
                [sys.executable, "-c", _CLI, "--out", os.path.join(tmp, "out"), "paper"],
                capture_output=True, text=True, env=env, timeout=1200,
            )  # fmt: skip
            times.append(time.perf_counter() - t0)
            if out.returncode != 0:
                print(f"failed: {out.stderr[-300:]}")
                return
    cold, warm = times
    ok = "yes" if warm <= 0.35 * cold else "**no**"
    print("| run | wall time |\n|---|---:|")
    print(f"| cold (empty cache) | {cold:.1f} s |\n| warm | {warm:.1f} s |")
    print(f"\nwarm / cold = {warm / cold:.0%} (target ≤ 35 %: {ok})")


_SIZE = """
import json, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
import kerrjax as kj

def count(j):  # equations, nested jaxprs included
    n = 0
    for e in j.eqns:
        n += 1
        for p in e.params.values():
            for q in p if isinstance(p, (tuple, list)) else (p,):
                if hasattr(q, "jaxpr"):
                    n += count(q.jaxpr)
    return n

fk = kj.finger_3r((0.2, 1.0, 0.8))
tip, obj = kj.Sphere(0.3), kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))
th0, ut0, ub0 = jnp.array([0.3, 0.6, 1.2]), jnp.array([0.2, 0.1]), jnp.array([2.5, -0.3])
pose0 = kj.place_object(fk, tip, obj, th0, ut0, ub0)
m1 = kj.SmoothMotion.through(pose0, ang_amp=jnp.array([[0.3, -0.2, 0.25]]),
    ang_freq=jnp.array([1.7]), ang_phase=jnp.array([0.4]))
y0, ts = jnp.concatenate([th0, ut0, ub0]), jnp.linspace(0, 2, 101)
ms = jax.tree.map(lambda v: jnp.stack([v] * 16), m1)
c = jnp.array([[1.0, 0, 0], [-0.5, 0.87, 0], [-0.5, -0.87, 0]])
hand = kj.SpatialHand(c, jnp.full(3, 1.2), 0.3 * c)
pts = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (1000, 3)))
CASES = {
    "roll": (lambda y: kj.roll(fk, tip, obj, m1, y, ts), (y0,)),
    "roll_batch (16)": (
        lambda m, y: kj.roll_batch(fk, tip, obj, m, y, ts), (ms, y0 + jnp.zeros((16, 1)))
    ),
    "roll_batch (16), compacted": (
        lambda m, y: kj.roll_batch(fk, tip, obj, m, y, ts, compaction=kj.Compaction(min_batch=1)),
        (ms, y0 + jnp.zeros((16, 1))),
    ),
    "spatial_workspace_margin (1,000)": (lambda p: kj.spatial_workspace_margin(p, hand), (pts,)),
}
f, args = CASES[sys.argv[1]]
# XLA's default options, or kerrjax's own (those of its eager entry points: `_core/compile.py`)
from kerrjax._core.compile import fast_compile_options
options = fast_compile_options() if sys.argv[2] == "kerrjax" else {}
c0 = time.process_time()
lowered = jax.jit(f).lower(*args)
c1 = time.process_time()
compiled = lowered.compile(compiler_options=options)
c2 = time.process_time()
jax.block_until_ready(compiled(*args))
runs = []
for _ in range(5):
    t = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    runs.append(time.perf_counter() - t)
eqns = count(jax.make_jaxpr(f)(*args).jaxpr)  # (after: its trace would be reused above)
print(json.dumps({"eqns": eqns, "trace": c1 - c0, "compile": c2 - c1, "run": sorted(runs)[2]}))
"""


_PROGRAMS = (
    "roll",
    "roll_batch (16)",
    "roll_batch (16), compacted",
    "spatial_workspace_margin (1,000)",
)


def program_sizes(repeats: int) -> None:
    """Equations, CPU seconds and run times of the largest programs, each in fresh processes
    (median), compiled with XLA's default options and with kerrjax's (`fast_compile_options`,
    as its eager entry points compile them)."""
    print("\n## Program sizes: equations, CPU seconds to trace + lower and to compile, run time")
    print(
        "| program | equations | trace + lower | compile, XLA defaults | compile, kerrjax's "
        "options | run, defaults | run, kerrjax's |\n|---|---:|---:|---:|---:|---:|---:|"
    )
    for name in _PROGRAMS:
        med = {}
        for options in ("default", "kerrjax"):
            runs = []
            for _ in range(max(repeats, 1)):
                out = subprocess.run(
                    [sys.executable, "-c", _SIZE, name, options], capture_output=True,
                    text=True, timeout=900, env={**os.environ, "JAX_PLATFORMS": "cpu"},
                )  # fmt: skip
                if out.returncode != 0:
                    print(f"| {name} | failed: {out.stderr[-200:]} |")
                    return
                runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
            med[options] = {k: sorted(r[k] for r in runs)[len(runs) // 2] for k in runs[0]}
        d, k = med["default"], med["kerrjax"]
        print(
            f"| {name} | {d['eqns']} | {d['trace']:.1f} s | {d['compile']:.1f} s | "
            f"{k['compile']:.1f} s | {1e3 * d['run']:.1f} ms | {1e3 * k['run']:.1f} ms |"
        )


def table(title: str, cases: dict, repeats: int, target: float | None) -> list[float]:
    print(f"\n## {title}")
    head = "| call | first call | result |" + (f" ≤ {target:g} s |" if target else "")
    print(head)
    print("|---|---:|---|" + ("---|" if target else ""))
    imports = []
    for name, body in cases.items():
        runs = [first_call(body) for _ in range(repeats)]
        best = min(runs, key=lambda r: r["seconds"])
        imports += [r["import"] for r in runs]
        ok = "" if not target else (" yes |" if best["seconds"] <= target else " **no** |")
        print(f"| {name} | {best['seconds']:.1f} s | {best['code']} |{ok}")
    return imports


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=1, help="fresh processes per call (best)")
    ap.add_argument("--part", type=int, choices=(1, 2, 3, 4), action="append", help="tables to run")
    args = ap.parse_args()
    cpu = platform.processor() or platform.machine()
    print(f"# First calls: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}")
    parts, imports = args.part or (1, 2, 3, 4), []
    if 1 in parts:
        imports += table("Degenerate calls (issue 19, item 2)", DEGENERATE, args.repeats, 10.0)
    if 2 in parts:
        imports += cold_warm(ENTRY_POINTS)
    if 3 in parts:
        paper_cold_warm()
    if 4 in parts:
        program_sizes(args.repeats)
    imports = sorted(i for i in imports if i == i)
    if imports:
        print(f"\n`import kerrjax` (with jax): median {imports[len(imports) // 2]:.1f} s")


if __name__ == "__main__":
    main()
