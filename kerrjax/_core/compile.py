"""XLA options for kerrjax's own compiled entry points: the same program, compiled faster.

On CPU, XLA's newer fusion code generator ("fusion emitters", on by default in recent jaxlib)
takes about twice as long to compile kerrjax's large programs as the older one, for programs
that run as fast (`experiments/benchmarks/compile_time.py --part 4`, 2-core Xeon, CPU seconds
to compile / run time, default vs this option:

- the spatial margin of 1,000 points: 6.2 / 83 ms vs 2.7 / 71 ms; of 16,384 points
  4.9-6.5 s / 0.90-1.00 s vs 2.7-3.5 s / 0.90-1.10 s (run times within the noise);
- `roll`: 16.1 s / 3.6 ms vs 11.4 s / 4.0 ms;
- `roll_batch` of 256: 57.8 s / 343 ms vs 33.5 s / 318 ms).

So kerrjax's own jits (the eager entry points of `roll`, `roll_batch`, the spatial margin and
its grids, `sharded`) compile with `xla_cpu_use_fusion_emitters=False`. The option is a CPU
code-generation choice (no effect on GPU programs), applies to those programs only (a user's
own `jax.jit` around kerrjax compiles with the user's options), and is used only where this
jaxlib knows it: a jaxlib without it compiles with its defaults.
"""

import functools
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax

from .progress import eager

__all__ = ["fast_compile_options", "fast_jit"]

_FAST = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def fast_compile_options() -> dict[str, Any]:
    """The compiler options of kerrjax's own jits: `{"xla_cpu_use_fusion_emitters": False}`
    where this jaxlib accepts it (checked once, by compiling a one-operation program), else
    `{}`. (XLA rejects an option it does not know, so it is checked rather than assumed.)"""
    try:
        jax.jit(lambda x: x + 1, compiler_options=_FAST).lower(1.0).compile()
    except Exception:  # pragma: no cover - a jaxlib without the option
        return {}
    return dict(_FAST)


class _FastJit:
    """`jax.jit(fn, **kw)` (or `eqx.filter_jit`) with `fast_compile_options` for eager calls,
    made at its first use (so that importing kerrjax starts no JAX backend). Called under a
    trace (a user's `jit`, `vmap`, `grad`) it is the plain jit: JAX takes compiler options only
    on the outermost `jit`, whose options then hold for the whole program."""

    def __init__(self, fn: Callable, filter: bool, key: Any, kw: dict):
        self._fn, self._filter, self._key, self._kw = fn, filter, key, kw
        self._fast: Any = None
        self._plain: Any = None
        functools.update_wrapper(self, fn)

    def _jit(self, options: bool) -> Any:
        wrap: Any = eqx.filter_jit if self._filter else jax.jit
        if options:
            if self._fast is None:
                self._fast = wrap(self._fn, **self._kw, compiler_options=fast_compile_options())
            return self._fast
        if self._plain is None:
            self._plain = wrap(self._fn, **self._kw)
        return self._plain

    def __call__(self, *args, **kwargs):
        if not eager(args, kwargs):
            return self._jit(False)(*args, **kwargs)
        # (a stored program takes arrays only: not with static arguments or equinox's filter)
        if self._key is not None and not kwargs and not self._kw and not self._filter:
            from . import stored  # (it compiles with fast_jit itself)

            if stored.active():  # the `kerrjax` command: a program traced once per machine
                name = getattr(self._fn, "__qualname__", "kernel")
                return stored.stored_call(name, self._fn, *args, key=self._key)
        return self._jit(True)(*args, **kwargs)

    def lower(self, *args, **kwargs):
        return self._jit(True).lower(*args, **kwargs)


def fast_jit(fn: Callable, *, filter: bool = False, key: Any = None, **kw: Any) -> Callable:
    """`jax.jit(fn, **kw)`, or `equinox.filter_jit(fn, **kw)` with `filter=True`, compiled with
    `fast_compile_options()`; for kerrjax's own large programs.

    With a `key` (the static configuration `fn` closes over, e.g. a kernel factory's
    arguments: with kerrjax's source and the argument shapes it must fix the program), an
    eager call of arrays inside a `stored_programs` block (the `kerrjax` command) runs the
    program stored by an earlier process (`stored.py`), traced once per machine; only for a
    plain `jax.jit` of arrays (no `filter`, no other jit options)."""
    return _FastJit(fn, filter, key, kw)
