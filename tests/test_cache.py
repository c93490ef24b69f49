"""The persistent compilation cache (issue 17, item 4): where it lives, how it is switched off,
and that a second process loads what the first compiled."""

import json
import os
import pathlib
import subprocess
import sys

import equinox as eqx
import jax

import kerrjax as kj
from kerrjax._cli.main import _parse


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("KERRJAX_CACHE", raising=False)
    monkeypatch.setenv("KERRJAX_CACHE_DIR", str(tmp_path / "c"))
    assert kj.compilation_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("KERRJAX_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    if sys.platform.startswith("linux"):
        assert kj.compilation_cache_dir() == tmp_path / "xdg" / "kerrjax" / "xla"
    for off in ("0", "off", "False", "no"):
        monkeypatch.setenv("KERRJAX_CACHE", off)
        assert kj.compilation_cache_dir() is None
        assert kj.enable_compilation_cache() is None  # off: no JAX configuration changed


def test_cli_accepts_no_cache_before_and_after_the_command():
    assert _parse(["--no-cache", "paper"]).no_cache
    assert _parse(["roll", "--no-cache"]).no_cache
    assert not _parse(["workspace"]).no_cache


_CHILD = """
import json, sys, time
import jax, jax.numpy as jnp
import equinox as eqx
import jax

import kerrjax as kj
where = kj.enable_compilation_cache(sys.argv[1], min_compile_time=0.0)
f = jax.jit(lambda x: jnp.sin(x) @ jnp.cos(x).T + jnp.linalg.norm(x))
t = time.perf_counter()
f(jnp.ones((40, 40))).block_until_ready()
print(json.dumps({"where": str(where), "seconds": time.perf_counter() - t}))
"""


def _child(path):
    env = {k: v for k, v in os.environ.items() if k != "KERRJAX_CACHE"}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, timeout=120,
        env={**env, "JAX_PLATFORMS": "cpu"},
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_the_first_ones_programs(tmp_path):
    cache = tmp_path / "xla"
    first = _child(cache)
    assert first["where"] == str(cache)
    entries = sorted(p.name for p in cache.iterdir() if not p.name.startswith("."))
    assert entries, "the first process stored nothing"
    _child(cache)
    # the second process found the program: nothing new was stored
    assert sorted(p.name for p in cache.iterdir() if not p.name.startswith(".")) == entries


def test_an_unwritable_cache_is_not_an_error(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert kj.enable_compilation_cache(blocker / "xla") is None
    assert isinstance(kj.compilation_cache_dir(), pathlib.Path | None)


def test_the_command_makes_equinox_checks_cacheable_for_its_run_only(monkeypatch):
    """`kerrjax` runs equinox's checks (diffrax's own argument checks) as NaN instead of host
    callbacks, which JAX's persistent cache never stores, and restores equinox afterwards; a
    user's `EQX_ON_ERROR` is left alone."""
    import equinox._errors as errors

    from kerrjax._cli.main import _cacheable_checks

    monkeypatch.delenv("EQX_ON_ERROR", raising=False)
    assert errors.EQX_ON_ERROR == "raise"
    with _cacheable_checks():
        assert errors.EQX_ON_ERROR == "nan"
        # a diffrax check under jit is now a select, not a callback
        hlo = jax.jit(lambda x: eqx.error_if(x, x < 0, "negative")).lower(1.0).as_text()
        assert "callback" not in hlo
    assert errors.EQX_ON_ERROR == "raise"
    assert "callback" in jax.jit(lambda x: eqx.error_if(x, x < 0, "no")).lower(1.0).as_text()
    monkeypatch.setenv("EQX_ON_ERROR", "raise")
    with _cacheable_checks():
        assert errors.EQX_ON_ERROR == "raise"
