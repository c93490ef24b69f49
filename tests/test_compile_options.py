"""kerrjax's own jits compile with its compiler options (issue 17, item 4: the same program,
compiled about twice as fast on CPU); the answers are those of a plain `jax.jit`."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

import kerrjax as kj
from kerrjax._core import compile as kc


def test_the_options_are_checked_against_this_jaxlib(monkeypatch):
    assert kc.fast_compile_options() == {"xla_cpu_use_fusion_emitters": False}
    kc.fast_compile_options.cache_clear()
    monkeypatch.setattr(kc, "_FAST", {"xla_no_such_option_in_any_jaxlib": False})
    try:
        assert kc.fast_compile_options() == {}  # rejected by XLA: compile with its defaults
        f = kc.fast_jit(lambda x: 2 * x)
        assert float(f(jnp.asarray(1.5))) == 3.0
    finally:
        kc.fast_compile_options.cache_clear()


def test_fast_jit_is_jit_with_the_options():
    f = kc.fast_jit(lambda x, n: jnp.sin(x) * n, static_argnums=(1,))
    x = jnp.linspace(0.0, 1.0, 5)
    np.testing.assert_allclose(f(x, 3), 3 * np.sin(x), rtol=1e-15)
    assert "sin" in f.lower(x, 3).as_text()
    g = kc.fast_jit(lambda t: {"a": t[0] + t[1]}, filter=True)  # equinox.filter_jit
    assert float(g((jnp.asarray(1.0), 2.0))["a"]) == 3.0


def test_the_spatial_margin_is_plain_jits():
    """The margin compiled with kerrjax's options equals the same function under a plain
    `jax.jit` (default options: the fusion emitters on)."""
    c = jnp.array([[1.0, 0, 0], [-0.5, 0.87, 0], [-0.5, -0.87, 0]])
    hand = kj.SpatialHand(c, jnp.full(3, 1.2), 0.3 * c)
    pts = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, (16, 3)))
    fast = kj.spatial_workspace_margin(pts, hand)
    plain = jax.jit(
        lambda p: jax.vmap(lambda q: kj.spatial_workspace_margin(q, hand))(p),
        compiler_options={"xla_cpu_use_fusion_emitters": True},
    )(pts)
    np.testing.assert_allclose(fast, plain, rtol=1e-12, atol=1e-14)
    # under a user's jit with the points as constants (no tracer among the arguments)
    const = jax.jit(lambda: kj.spatial_workspace_margin(pts, hand))()
    np.testing.assert_allclose(const, plain, rtol=1e-12, atol=1e-14)


def test_importing_kerrjax_starts_no_backend():
    code = (
        "import kerrjax\nfrom jax._src import xla_bridge\n"
        "print(xla_bridge.backends_are_initialized())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-1000:]
    assert out.stdout.strip().splitlines()[-1] == "False"
