"""Degenerate calls come back, quickly, with a code or a clear error (issue 19, item 2).

Each case runs in its own Python process under a wall-clock guard, so that a hang (a loop that
does not end, a compilation that does not finish) fails its test instead of stalling the suite.
The guard is generous (the suite shares 2 cores between 2 workers); the first call's own time is
printed by the child and asserted loosely, the compile budget itself is measured in
`experiments/benchmarks/` (no timing assertions in tests beyond the hang guard).
"""

import json
import os
import subprocess
import sys
import textwrap

import pytest
from grasp_refs import SHAPE_ERRORS

GUARD_S = 120

PRELUDE = """
import json, time
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
import kerrjax as kj

ex = kj.paper_example()
W, F, A, P = ex.W, ex.F, ex.A, ex.P
A_f, P_f = kj.friction_constraints("soft", 0.25, 0.5, num_contacts=2)

def report(sol):
    jax.block_until_ready(sol.d)
    print(json.dumps({"d": float(sol.d), "code": kj.GraspResults[sol.result] or "successful",
                      "name": str(sol.result), "seconds": time.perf_counter() - T0}))

T0 = time.perf_counter()
"""

CASES = {
    # an unbounded polygon: the soft minimum has no maximizer
    "unbounded": ("report(kj.smoothed_margin(W, jnp.zeros(6), A_f, P_f, 0.05))", "unbounded"),
    "no_steps": (
        "report(kj.smoothed_margin(W, F, A, P, 0.05, max_steps=0))",
        "maximum number of steps",
    ),
    "null_dim_0": ("report(kj.smoothed_margin(W, F, A, P, 0.05, null_dim=0))", "null space"),
    "rank_deficient_jit": (
        "Wd = W.at[:, 2:4].set(0.0).at[:, 6:8].set(0.0)\n"
        "report(jax.jit(lambda W: kj.smoothed_margin(W, jnp.zeros(6), A, P, 0.05))(Wd))",
        "null space",
    ),
    "float32": (
        "f = lambda x: jnp.asarray(x, jnp.float32)\n"
        "report(kj.smoothed_margin(f(W), f(F), f(A), f(P), 0.05))",
        "successful",
    ),
    "traced_negative_temperature": (
        "report(jax.jit(lambda T: kj.smoothed_margin(W, F, A, P, T))(-1.0))",
        "temperature",
    ),
    "internal_forces_nan": (
        "report(kj.internal_forces(W, F.at[0].set(jnp.nan), A, P))",
        "NaN",
    ),
}


def _run(body: str) -> subprocess.CompletedProcess:
    code = PRELUDE + "\n" + textwrap.dedent(body) + "\n"
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    try:
        return subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=GUARD_S,
            env=env,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        pytest.fail(f"did not return within {GUARD_S} s")


@pytest.mark.parametrize("case", sorted(CASES))
def test_degenerate_call_returns_a_code(case):
    body, expect = CASES[case]
    out = _run(body)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert expect.lower() in res["code"].lower(), res
    assert res["d"] == res["d"], res  # never NaN
    assert res["seconds"] < GUARD_S


# Bad values raise at trace time (no loop, nothing to guard): in-process.
def test_bad_solver_options_raise_clearly():
    import jax.numpy as jnp

    import kerrjax as kj

    ex = kj.paper_example()
    W, F, A, P = ex.W, ex.F, ex.A, ex.P
    with pytest.raises(ValueError, match="`max_steps` must be an integer >= 0"):
        kj.smoothed_margin(W, F, A, P, 0.05, max_steps=-3)
    with pytest.raises(ValueError, match="`temperature` must be"):
        kj.smoothed_margin(W, F, A, P, 0.0)
    with pytest.raises(ValueError, match="`tol` must be"):
        kj.internal_forces(W, F, A, P, tol=0.5)
    with pytest.raises(SHAPE_ERRORS, match="max_steps"):  # the annotation's check, or ours
        kj.internal_forces(W, F, A, P, max_steps=2.5)
    with pytest.raises(ValueError, match="`max_steps` must be"):
        kj.solve_lp(jnp.ones(2), -jnp.eye(2), jnp.zeros(2), max_steps=-1)
    with pytest.raises(ValueError, match="`tol` must be"):
        kj.solve_socp(jnp.ones(2), -jnp.eye(2), jnp.zeros(2), kj.Cones(2, ()), tol=float("nan"))
