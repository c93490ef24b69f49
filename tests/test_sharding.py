"""Batched entry points sharded over 4 host CPU devices give the one-device answers and keep
their outputs sharded (tests/sharding_checks.py, run in subprocesses: the device count is fixed
when JAX starts); and the multi-process recipe of experiments/distributed/ matches one process.
"""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHECKS = os.path.join(ROOT, "tests", "sharding_checks.py")
SWEEP = os.path.join(ROOT, "experiments", "distributed", "grasp_sweep.py")


def _env():
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    env["PYTHONWARNINGS"] = "ignore"  # (the subprocess's own warnings are not the test's)
    return env


@pytest.fixture(scope="module", params=["grasp", "rolling", "workspace"])
def records(request):
    """The JSON lines of one section's checks."""
    run = subprocess.run(
        [sys.executable, CHECKS, request.param],
        capture_output=True,
        text=True,
        timeout=900,
        env=_env(),
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]


def test_sharded_batches_match_one_device_and_stay_sharded(records):
    assert records
    for rec in records:
        where = f"{rec['name']} ({rec['mode']})"
        if rec["mode"] == "explicit_error":
            # roll under jax.vmap over an explicitly sharded batch: a clear error naming the
            # two ways that work (both checked in the same section)
            assert rec["error"] and "kj.sharded" in rec["error"], where
            continue
        if rec["mode"] == "error":  # an uneven split is refused, with the fix
            assert rec["error"] and "multiple of the 4 shards" in rec["error"], where
            continue
        if rec["mode"] == "grad":
            assert rec["diff"] <= 1e-12, where
            continue
        if rec["mode"] == "grid":
            assert rec["diff"] <= 1e-12, where
            assert abs(rec["volume"][0] - rec["volume"][1]) <= 1e-12, where
            continue
        if "diff_local" in rec:
            # the same program as each device runs, on one device: equal to rounding; the
            # whole batch at once rounds differently inside the integration or the interior-point
            # iterations (~1e-11)
            assert rec["diff_local"] <= 1e-12, where
            assert rec["diff"] <= 1e-9, where
        else:
            assert rec["diff"] <= 1e-12, where
        # every output is split along its batch axis over the mesh axis: nothing gathered
        axis = "'batch'" if rec["mode"] == "explicit" else "'b'"
        assert rec["specs"] and all(s.startswith(f"P({axis}") for s in rec["specs"]), where
        if rec["mode"] == "explicit":
            assert rec["collectives"] == [], where


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_process_grasp_sweep_matches_one_process(tmp_path):
    """The recipe as 2 processes of 2 CPU devices over the loopback address; each writes the
    shards its devices hold, the merge assembles them, and one process of one device computes
    the same sweep."""
    n, env = 64, _env()
    two, one = tmp_path / "two", tmp_path / "one"
    coordinator = f"127.0.0.1:{_free_port()}"
    common = ["run", "--n", str(n), "--processes", "2", "--coordinator", coordinator]
    procs = [
        subprocess.Popen(
            [sys.executable, SWEEP, *common, "--out", str(two), "--process-id", str(k)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for k in range(2)
    ]
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-3000:]
        assert "2 devices of 4" in out
    assert len(list(two.glob("shard-*.npz"))) == 2
    merge = [sys.executable, SWEEP, "merge", str(two)]
    subprocess.run(merge, check=True, env=env, timeout=120, capture_output=True)
    single = [sys.executable, SWEEP, "run", "--n", str(n), "--local-devices", "1"]
    run = subprocess.run(
        [*single, "--out", str(one)], env=env, timeout=600, capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr[-3000:]
    subprocess.run(
        [sys.executable, SWEEP, "merge", str(one)],
        check=True,
        env=env,
        timeout=120,
        capture_output=True,
    )
    a, b = np.load(two / "merged.npz"), np.load(one / "merged.npz")
    assert set(a.files) == {"d", "C", "lam", "result"}
    np.testing.assert_array_equal(a["result"], b["result"])
    finite = np.isfinite(b["d"])
    assert finite.sum() > n // 2  # (most random grasps have a finite margin)
    np.testing.assert_array_equal(np.isfinite(a["d"]), finite)
    for k in ("d", "C", "lam"):
        np.testing.assert_allclose(a[k], b[k], rtol=0, atol=1e-12, equal_nan=True)


def test_sharded_helper_on_one_device_and_its_errors():
    """In this process (one device): the helper on a one-device mesh equals the plain call,
    under jit, vmap-free batching and grad; bad arguments get clear errors."""
    import jax
    import jax.numpy as jnp

    import kerrjax as kj

    mesh = jax.make_mesh((1,), ("batch",), devices=jax.devices()[:1])
    f = jax.vmap(lambda x, s: jnp.sin(x) * s, in_axes=(0, None))
    x = jnp.linspace(0.0, 1.0, 6)
    g = kj.sharded(f, mesh, in_axes=(0, None))
    np.testing.assert_allclose(g(x, 2.0), f(x, 2.0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(jax.jit(g)(x, 2.0), f(x, 2.0), rtol=0, atol=1e-15)
    grad = jax.grad(lambda x: jnp.sum(g(x, 2.0)))(x)
    np.testing.assert_allclose(grad, 2.0 * jnp.cos(x), rtol=0, atol=1e-14)
    with pytest.raises(TypeError, match="mesh"):  # (ours, or the runtime type checker's)
        kj.sharded(f, mesh="cpu")  # pyright: ignore[reportArgumentType]
    with pytest.raises(ValueError, match="`axis` must name"):
        kj.sharded(f, mesh, axis="model")
    with pytest.raises(ValueError, match="`in_axes` must have one entry"):
        kj.sharded(f, mesh, in_axes=(0, None, None))(x, 2.0)
    with pytest.raises(ValueError, match="one leading"):
        kj.sharded(jax.vmap(lambda a, b: a * b), mesh)(x, x[:3])
