"""Programs stored across processes: traced and lowered once per machine, not once per process.

JAX's persistent compilation cache (`cache.py`) skips XLA's compile in a later process, but not
JAX's own tracing and lowering, which it needs to compute the cache key. For the largest
programs that is most of a warm run: the rolling demo's solve traces and lowers for about 6 s
of its 7 s, then loads its compiled program from the cache in well under one. `stored_call`
keeps such a program as a serialized `jax.export.Exported` (StableHLO), so that a later process
deserializes it (milliseconds) and compiles it from the persistent cache, without tracing.

Used by the `kerrjax` command for its own fixed programs (`with stored_programs(folder):`);
outside that block, or wherever a program cannot be stored, `stored_call` is `jax.jit(fn)(*args)`
(with kerrjax's compiler options, `compile.py`).
A stored program is found again only by a process with the same kerrjax source, the same
versions of jax, jaxlib, equinox and diffrax, the same `jax_enable_x64` and equinox error mode,
the same backend and the same argument shapes and dtypes (all in its file name): a changed
program is traced again, never run stale.
"""

import contextlib
import functools
import hashlib
import importlib.metadata
import os
import pathlib
import tempfile
from collections.abc import Callable, Iterator
from typing import Any

import jax
import numpy as np

from .compile import fast_jit

__all__ = ["active", "stored_call", "stored_programs"]

_FOLDER: list[pathlib.Path] = []  # the folder of the innermost `stored_programs` block
_LOADED: dict[str, Callable] = {}  # this process's programs, by file name
_UNSTORABLE: set[str] = set()  # programs that failed to export in this process (not retried)


def active() -> bool:
    """Whether a `stored_programs` block is active."""
    return bool(_FOLDER)


@contextlib.contextmanager
def stored_programs(folder: str | os.PathLike) -> Iterator[pathlib.Path]:
    """Within the block, `stored_call` keeps its programs in `folder` (created). The source
    digest is taken on entering the block (the source a later edit or upgrade cannot change
    under a running process's programs); where kerrjax's source files cannot be read (a zipped
    install) nothing is stored."""
    path = pathlib.Path(folder)
    if not _source_digest():
        yield path
        return
    _FOLDER.append(path)
    try:
        yield path
    finally:
        _FOLDER.pop()


@functools.cache
def _source_digest() -> str:
    """A digest of kerrjax's own source and of the versions that change a traced program (""
    where the source files are not found)."""
    h = hashlib.sha256()
    root = pathlib.Path(__file__).resolve().parents[1]
    files = sorted(root.rglob("*.py"))
    if not files:  # pragma: no cover - a zipped or frozen install
        return ""
    for f in files:
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    for dist in ("jax", "jaxlib", "equinox", "diffrax", "lineax", "optimistix", "numpy"):
        try:
            h.update(f"{dist}={importlib.metadata.version(dist)};".encode())
        except importlib.metadata.PackageNotFoundError:  # pragma: no cover
            h.update(f"{dist}=?;".encode())
    return h.hexdigest()


def _file_name(name: str, args: tuple, key: Any = None) -> str:
    h = hashlib.sha256(_source_digest().encode())
    errors = getattr(importlib.import_module("equinox._errors"), "EQX_ON_ERROR", None)
    h.update(repr((name, key, jax.config.read("jax_enable_x64"), errors)).encode())
    h.update(jax.default_backend().encode())
    for a in args:
        h.update(f"{np.shape(a)}{jax.numpy.result_type(a)};".encode())
    stem = "".join(c if c.isalnum() or c in "_-" else "_" for c in name)[:60]
    return f"{stem}-{h.hexdigest()[:32]}.jaxexport"


def _export(fn: Callable, args: tuple, path: pathlib.Path) -> Callable:
    from jax import export

    try:  # fails for code that cannot be stored (a host callback)
        exported = export.export(jax.jit(fn))(*args)
        data = exported.serialize()
    except ImportError:  # no flatbuffers: nothing is stored, nothing remembered
        raise
    except Exception:
        _write(_unstorable(path), b"")  # so that later processes do not export it again
        raise
    _write(path, data)
    return fast_jit(exported.call)


def _unstorable(path: pathlib.Path) -> pathlib.Path:
    return path.with_suffix(".unstorable")


def _write(path: pathlib.Path, data: bytes | bytearray) -> None:
    """`data` into `path`, whole or not at all (also with two processes at once); not written
    where the folder cannot be (the programs are an optimization only)."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def _load(path: pathlib.Path) -> Callable | None:
    from jax import export

    try:
        exported = export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # missing, unreadable or damaged: traced again and rewritten
        return None
    return fast_jit(exported.call)


def stored_call(name: str, fn: Callable[..., Any], *args: Any, key: Any = None) -> Any:
    """`jax.jit(fn)(*args)`, from a stored program where a `stored_programs` block is active.

    **Arguments:**

    - `name`: the program's name (part of its file name; one name per `fn`).
    - `fn`: a function of arrays returning arrays in tuples, lists and dicts (the containers
      a stored program can hold: no other pytree nodes, such as equinox modules). Its
      closure's constants are part of the program, so they must come from kerrjax's source
      (the file name covers that source, not values computed at run time: pass those as
      `args`).
    - `*args`: arrays.
    - `key`: what else fixes the program, beyond kerrjax's source and the arguments' shapes
      (the static configuration a kernel factory closes over, e.g. its `MarginOptimizer`);
      its `repr` is part of the file name.

    **Returns:**

    `fn(*args)`, compiled (with kerrjax's compiler options, `fast_jit`). Where the program
    cannot be stored or loaded (no active block, a
    host callback in it, a read-only folder, a damaged file, `flatbuffers` not installed) it is
    traced and compiled as `fast_jit(fn)` would; the answer is the same.
    """
    if not _FOLDER:
        return fast_jit(fn)(*args)
    path = _FOLDER[-1] / _file_name(name, args, key)
    if str(path) in _UNSTORABLE or _unstorable(path).exists():
        return fast_jit(fn)(*args)
    program = _LOADED.get(str(path)) or _load(path)
    if program is None:
        try:
            program = _export(fn, args, path)
        except Exception:  # e.g. a host callback, or no flatbuffers: not storable
            _UNSTORABLE.add(str(path))
            return fast_jit(fn)(*args)
    _LOADED[str(path)] = program
    return program(*args)
