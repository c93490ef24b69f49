"""Progress of long host-side loops (issue 17): the `progress=` option of the functions that run
for more than a few seconds in ordinary use.

Progress is reported only from host-side Python loops (chunks of a grid, segments of an
optimizer's steps), never from inside `jit` (no `jax.debug.callback`): under a trace it is off.
The bar is tqdm's (`tqdm.auto`: a text bar in a terminal, a widget in a notebook), a small, well
kept runtime dependency (`tqdm>=4.60`), imported only when a bar is shown.

The option, documented the same in every function that takes it:

- `"auto"` (the default): a tqdm bar when the call is eager (not under a trace) and standard
  error is a terminal or the call runs in a Jupyter kernel; else nothing (test output and piped
  logs stay clean).
- `True`: a tqdm bar (on standard error) whenever the call is eager.
- `False` or `None`: nothing.
- a callable: called as `progress(done, total)` after each piece of work, with `done`
  increasing up to `total`, when the call is eager.
"""

import sys
from collections.abc import Callable
from typing import Any, Literal, TypeAlias

import jax
import jax.numpy as jnp

from .validation import is_traced

__all__ = ["ProgressLike", "check_progress", "eager", "progress_bar", "reports"]

ProgressLike: TypeAlias = bool | Callable[[int, int], Any] | Literal["auto"] | None


def check_progress(progress) -> ProgressLike:
    """`progress` if it is a valid value of the option, else `ValueError` naming it."""
    if progress is None or isinstance(progress, bool) or callable(progress):
        return progress
    if isinstance(progress, str) and progress == "auto":
        return progress
    raise ValueError(
        f'`progress` must be "auto", True, False, None or a callable (done, total), '
        f"got {progress!r}"
    )


def eager(*trees) -> bool:
    """Whether the call runs eagerly: no leaf of `trees` is a tracer and no `jit` trace is open
    (under `jit` even a new constant is a tracer)."""
    if any(is_traced(v) for v in jax.tree.leaves(trees)):
        return False
    return not is_traced(jnp.zeros(()))


def _interactive() -> bool:
    """Standard error is a terminal, or a Jupyter kernel runs this."""
    ipython = sys.modules.get("IPython")
    if ipython is not None:
        shell = ipython.get_ipython()  # pyright: ignore[reportAttributeAccessIssue]
        if shell is not None and getattr(shell, "kernel", None) is not None:
            return True
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # (a replaced or closed stream)
        return False


class _Progress:
    """A context manager with `update(k)` (k more pieces done) and `add_total(n)` (n more
    pieces to do): a tqdm bar, a user callable or nothing."""

    def __init__(self, kind: str, total: int, desc: str, unit: str, callback=None):
        self.kind, self.total, self.done, self.callback = kind, int(total), 0, callback
        self.bar = None
        if kind == "bar":
            from tqdm.auto import tqdm  # (lazily: only when a bar is shown)

            self.bar = tqdm(total=self.total, desc=desc, unit=unit, dynamic_ncols=True)

    def add_total(self, n: int) -> None:
        self.total += int(n)
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.refresh()

    def update(self, k: int) -> None:
        self.done += int(k)
        if self.bar is not None:
            self.bar.update(int(k))
        elif self.callback is not None:
            self.callback(self.done, self.total)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
        return False


def reports(progress: ProgressLike) -> bool:
    """Whether `progress` (checked) reports anything in an eager call."""
    if progress is None or progress is False:
        return False
    if isinstance(progress, str):  # "auto"
        return _interactive()
    return True


def progress_bar(
    progress: ProgressLike, total: int, desc: str, *, unit: str = "it", traced: bool = False
) -> _Progress:
    """The progress reporter of a host-side loop of `total` pieces (`add_total` adds more).

    **Arguments:**

    - `progress`: the option (`check_progress`): `"auto"`, `True`, `False`/`None` or a
        callable `(done, total)`.
    - `total`: the pieces known so far.
    - `desc`: the bar's label; `unit`: what a piece is.
    - `traced`: the call runs under a trace (then nothing is reported).

    **Returns:**

    A context manager with `update(k)` and `add_total(n)`.
    """
    progress = check_progress(progress)
    if traced or not reports(progress):
        return _Progress("off", total, desc, unit)
    if progress is True or isinstance(progress, str):
        return _Progress("bar", total, desc, unit)
    return _Progress("callback", total, desc, unit, callback=progress)
