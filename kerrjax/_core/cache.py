"""Compile once per machine: JAX's persistent compilation cache in a user cache directory.

Most of the time of a first call is XLA compilation (seconds to a minute per program; see
`experiments/benchmarks/compile_time.py`). JAX can keep compiled programs on disk and reuse them
in a later process that compiles the same program with the same jaxlib, flags and device. The
`kerrjax` command enables that for itself; in Python it is one call, never made on import (the
library does not change global JAX configuration by itself).
"""

import os
import pathlib
import sys

import jax

__all__ = ["compilation_cache_dir", "enable_compilation_cache"]

_OFF = ("0", "off", "false", "no")


def compilation_cache_dir() -> pathlib.Path | None:
    """The directory `enable_compilation_cache` uses by default, or `None` if switched off.

    `KERRJAX_CACHE=0` (or `off`, `false`, `no`) switches it off; `KERRJAX_CACHE_DIR` names it;
    otherwise it is the platform's user cache directory: `$XDG_CACHE_HOME/kerrjax/xla` (default
    `~/.cache/kerrjax/xla`) on Linux, `~/Library/Caches/kerrjax/xla` on macOS,
    `%LOCALAPPDATA%\\kerrjax\\xla` on Windows.
    """
    if os.environ.get("KERRJAX_CACHE", "").strip().lower() in _OFF:
        return None
    if os.environ.get("KERRJAX_CACHE_DIR"):
        return pathlib.Path(os.environ["KERRJAX_CACHE_DIR"]).expanduser()
    if sys.platform == "darwin":
        base = pathlib.Path.home() / "Library" / "Caches"
    elif sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        base = pathlib.Path(os.environ["LOCALAPPDATA"])
    else:
        base = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache")
    return base / "kerrjax" / "xla"


def enable_compilation_cache(
    path: str | os.PathLike | None = None, *, min_compile_time: float = 0.5
) -> pathlib.Path | None:
    """Turn on JAX's persistent compilation cache for this process, in `path`.

    A program compiled once (in any process on this machine, with the same jaxlib, XLA flags and
    device) is then loaded from disk instead of compiled again: a second `kerrjax paper` takes a
    fraction of the first's time (`experiments/benchmarks/compile_time.py`).

    **Arguments:**

    - `path`: the cache directory (created); default `compilation_cache_dir()`.
    - `min_compile_time`: programs that compile faster than this many seconds are not stored
      (JAX's `jax_persistent_cache_min_compile_time_secs`; its default is 1 s).

    **Returns:**

    The directory used, or `None` where the cache stays off: `KERRJAX_CACHE=0` (with no `path`),
    or a directory that cannot be created or written (the cache is an optimization: a read-only
    home directory is not an error).

    This sets global JAX configuration (`jax_compilation_cache_dir` and the two thresholds), as
    `jax.config.update` does; call it once, at the start of a script or notebook.
    """
    where = pathlib.Path(path).expanduser() if path is not None else compilation_cache_dir()
    if where is None:
        return None
    try:
        where.mkdir(parents=True, exist_ok=True)
        probe = where / ".kerrjax-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(where))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return where
