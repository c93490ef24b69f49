"""Test configuration: every test runs in float64 (the library itself never flips this).

The suite's time is mostly XLA compilation of many small programs, each run a few times on tiny
inputs, so the tests compile with XLA:CPU's cheapest settings: LLVM at -O0 without its expensive
passes, and the classic loop emitters instead of the MLIR fusion emitters. Measured on the whole
suite (2 workers, 2-core Xeon VM): the fusion emitters alone cost two thirds of the compile time
(1,060 s of CPU against 360 s) and the suite ran in 14:26 with them, 7:15 without. The programs
compute the same results up to rounding. The flags are probed once in a subprocess (XLA aborts on a
flag it does not know), falling back to fewer flags on a jaxlib without one; a caller's own
``XLA_FLAGS`` win. pytest-xdist workers inherit the probed value.

``KERRJAX_COMPILE_LOG=PREFIX`` writes, per process, every XLA compilation with its test and its
time to ``PREFIX.<pid>`` (to find the tests that compile most).
"""

import os
import subprocess
import sys

_FAST_COMPILE = (  # the first set this jaxlib accepts
    "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
    " --xla_cpu_use_fusion_emitters=false",
    "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true",
    "",
)


def _accepted(flags):
    probe = subprocess.run(
        [sys.executable, "-c", "import jax; jax.jit(lambda x: x + 1)(1.0).block_until_ready()"],
        env={**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"},
        capture_output=True,
    )
    return probe.returncode == 0


# The CLI enables JAX's persistent compilation cache for its process; in-process CLI tests
# would then store every later test's programs in the user's cache: off, unless a test asks.
os.environ.setdefault("KERRJAX_CACHE", "0")

if "XLA_FLAGS" not in os.environ:
    os.environ["XLA_FLAGS"] = next(f for f in _FAST_COMPILE if not f or _accepted(f))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

if os.environ.get("KERRJAX_COMPILE_LOG"):
    import logging

    class _CompileLog(logging.Handler):
        def __init__(self, path):
            super().__init__()
            self.path = path

        def emit(self, record):
            msg = record.getMessage()
            if msg.startswith("Finished XLA compilation"):
                test = os.environ.get("PYTEST_CURRENT_TEST", "(collection)").split(" ")[0]
                with open(self.path, "a") as f:
                    f.write(f"{test} | {msg}\n")

    _logger = logging.getLogger("jax._src.dispatch")
    _logger.addHandler(_CompileLog(f"{os.environ['KERRJAX_COMPILE_LOG']}.{os.getpid()}"))
    _logger.setLevel(logging.DEBUG)
    jax.config.update("jax_log_compiles", True)
